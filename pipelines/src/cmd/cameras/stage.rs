//! Choosing a capture mode for every camera of a helmet and writing the stage launch line.
//!
//! Every camera must deliver the calibration's view size (the intrinsics belong to that sensor
//! mode: a scaled or cropped mode would break them) at one frame rate shared by all cameras,
//! or multicamsync would repeat frames. Per camera the formats are tried in this order:
//! `GREY` (already GRAY8: no conversion), raw YUV (`YUYV`, `UYVY`, `NV12`, `YU12`: converted
//! by videoconvert), `MJPG` (decoded by jpegdec, then converted: lossy, and costly). The rate
//! is the one asked for, else, among the rates every camera offers at the size, the one at
//! which the cameras need the least conversion (GREY before raw YUV before MJPG, summed over
//! the cameras), the highest of those. multicamsync's
//! timeout is 1.5 frame periods past a frame's expected arrival (25 ms at 60 fps).

use std::collections::BTreeSet;
use std::fmt::Write as _;

use super::model::{DeviceInfo, Interval};

/// A camera's chosen mode.
#[derive(Clone, Debug, PartialEq)]
pub struct Mode {
    pub device: String,
    pub fourcc: String,
    pub width: u32,
    pub height: u32,
    pub interval: Interval,
    /// `extra-controls` for v4l2src: (control name, value).
    pub controls: Vec<(String, i64)>,
}

/// Formats the tools can turn into GRAY8, best first, with their caps and the elements
/// that convert them.
const FORMATS: &[(&str, &str, &str)] = &[
    ("GREY", "video/x-raw,format=GRAY8", ""),
    (
        "YUYV",
        "video/x-raw,format=YUY2",
        " ! videoconvert ! video/x-raw,format=GRAY8",
    ),
    (
        "UYVY",
        "video/x-raw,format=UYVY",
        " ! videoconvert ! video/x-raw,format=GRAY8",
    ),
    (
        "NV12",
        "video/x-raw,format=NV12",
        " ! videoconvert ! video/x-raw,format=GRAY8",
    ),
    (
        "YU12",
        "video/x-raw,format=I420",
        " ! videoconvert ! video/x-raw,format=GRAY8",
    ),
    (
        "MJPG",
        "image/jpeg",
        " ! jpegdec ! videoconvert ! video/x-raw,format=GRAY8",
    ),
];

/// The rates (reduced intervals) `d` offers at `w × h` in a usable format.
fn rates(d: &DeviceInfo, w: u32, h: u32) -> BTreeSet<(u32, u32)> {
    let mut out = BTreeSet::new();
    for f in &d.formats {
        if !FORMATS.iter().any(|(cc, _, _)| *cc == f.fourcc) {
            continue;
        }
        for s in f.sizes.iter().filter(|s| (s.width, s.height) == (w, h)) {
            for i in &s.intervals {
                let r = i.reduced();
                out.insert((r.num, r.den));
            }
        }
    }
    out
}

fn rate_list(r: &BTreeSet<(u32, u32)>) -> String {
    let mut v: Vec<Interval> = r.iter().map(|&(num, den)| Interval { num, den }).collect();
    v.sort_by(|a, b| b.fps().total_cmp(&a.fps()));
    v.iter().map(|i| i.label()).collect::<Vec<_>>().join(", ")
}

/// The best format `d` offers at `w × h` and `interval` (the first of [`FORMATS`]): its
/// conversion cost (GREY 0, raw YUV 1, MJPG 2) and fourcc.
fn best_format(
    d: &DeviceInfo,
    w: u32,
    h: u32,
    interval: Interval,
) -> Option<(usize, &'static str)> {
    FORMATS.iter().find_map(|(cc, _, _)| {
        d.formats
            .iter()
            .any(|f| {
                f.fourcc == *cc
                    && f.sizes.iter().any(|s| {
                        (s.width, s.height) == (w, h)
                            && s.intervals.iter().any(|i| i.reduced() == interval)
                    })
            })
            .then_some((
                match *cc {
                    "GREY" => 0,
                    "MJPG" => 2,
                    _ => 1,
                },
                *cc,
            ))
    })
}

/// Chooses every camera's mode at `w × h`: a rate they all share (`fps` if given) and each
/// camera's best format at it. Refuses, with the reason, cameras that lack the size or
/// cannot share a rate.
pub fn choose(
    devices: &[DeviceInfo],
    w: u32,
    h: u32,
    fps: Option<f64>,
) -> Result<Vec<Mode>, String> {
    if devices.is_empty() {
        return Err("no cameras given".into());
    }
    let per: Vec<BTreeSet<(u32, u32)>> = devices.iter().map(|d| rates(d, w, h)).collect();
    for (d, r) in devices.iter().zip(&per) {
        if r.is_empty() {
            let sizes: BTreeSet<String> = d
                .formats
                .iter()
                .flat_map(|f| f.sizes.iter().map(|s| format!("{}×{}", s.width, s.height)))
                .collect();
            return Err(format!(
                "{} offers no {w}×{h} mode in a format ferncap can use (GREY, YUYV, UYVY, NV12, \
                 YU12, MJPG); it has {}. The calibration is for {w}×{h}: calibrate the camera \
                 in a mode it has",
                d.label(),
                if sizes.is_empty() {
                    "no frame sizes".to_string()
                } else {
                    sizes.into_iter().collect::<Vec<_>>().join(", ")
                }
            ));
        }
    }
    let common: BTreeSet<(u32, u32)> = per.iter().skip(1).fold(per[0].clone(), |acc, r| {
        acc.intersection(r).copied().collect()
    });
    if common.is_empty() {
        let mut why = format!("the cameras cannot share a frame rate at {w}×{h}:");
        for (d, r) in devices.iter().zip(&per) {
            let _ = write!(why, " {} offers {};", d.label(), rate_list(r));
        }
        why.pop();
        why.push_str(
            ". multicamsync needs one rate for all cameras (or it repeats frames): use cameras \
             with a common rate",
        );
        return Err(why);
    }
    let pick = match fps {
        Some(f) => common
            .iter()
            .copied()
            .find(|&(num, den)| (Interval { num, den }.fps() - f).abs() < 0.01)
            .ok_or_else(|| {
                format!(
                    "--fps {f}: not a rate every camera offers at {w}×{h}; they share {}",
                    rate_list(&common)
                )
            })?,
        None => common
            .iter()
            .copied()
            .max_by(|a, b| {
                let key = |r: &(u32, u32)| {
                    let i = Interval { num: r.0, den: r.1 };
                    let cost: usize = devices
                        .iter()
                        .map(|d| best_format(d, w, h, i).map_or(99, |(k, _)| k))
                        .sum();
                    (std::cmp::Reverse(cost), i.fps())
                };
                let (ka, kb) = (key(a), key(b));
                ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
            })
            .ok_or("no common rate")?,
    };
    let interval = Interval {
        num: pick.0,
        den: pick.1,
    };
    let mut modes = Vec::with_capacity(devices.len());
    for d in devices {
        let fourcc = best_format(d, w, h, interval)
            .map(|(_, cc)| cc)
            .ok_or_else(|| format!("{}: no format at the common rate", d.label()))?;
        modes.push(Mode {
            device: d.path.clone(),
            fourcc: fourcc.to_string(),
            width: w,
            height: h,
            interval,
            controls: Vec::new(),
        });
    }
    Ok(modes)
}

/// multicamsync's timeout for a rate: 1.5 frame periods, ns.
pub fn timeout_ns(interval: Interval) -> u64 {
    let i = interval.reduced();
    (i.num as u64 * 3_000_000_000).div_ceil(2 * i.den.max(1) as u64)
}

/// The stage launch template (for `ferncap run FILE`): cameras → multicamsync → undistort →
/// fernregress → facefilter → oscsink, with `{model}`, `{host}` and `{port}` placeholders.
pub fn launch(modes: &[Mode], calibration: &str) -> String {
    let mut s = String::new();
    let Some(first) = modes.first() else {
        return s;
    };
    let _ = writeln!(
        s,
        "# Stage capture written by `ferncap cameras stage`: {} camera(s), {}×{} at {}.\n\
         # Run it with `ferncap run THIS_FILE model=actor.ferns` (the model trained for the\n\
         # calibration {calibration}).",
        modes.len(),
        first.width,
        first.height,
        first.interval.label()
    );
    let _ = writeln!(
        s,
        "multicamsync name=sync timeout={}\n  ! undistort calibration={calibration}\n  ! fernregress model={{model=actor.ferns}} undistorted=true\n  ! facefilter\n  ! oscsink host={{host=127.0.0.1}} port={{port=39539}} protocol=vmc",
        timeout_ns(first.interval)
    );
    for (i, m) in modes.iter().enumerate() {
        let (_, caps, convert) = FORMATS
            .iter()
            .find(|(cc, _, _)| *cc == m.fourcc)
            .copied()
            .unwrap_or((
                "",
                "video/x-raw",
                " ! videoconvert ! video/x-raw,format=GRAY8",
            ));
        let controls = if m.controls.is_empty() {
            String::new()
        } else {
            let list: Vec<String> = m.controls.iter().map(|(n, v)| format!("{n}={v}")).collect();
            format!(" extra-controls=\"c,{}\"", list.join(","))
        };
        let _ = writeln!(
            s,
            "v4l2src device={} do-timestamp=true{controls}\n  ! {caps},width={},height={},framerate={}{convert}\n  ! queue max-size-buffers=2 leaky=downstream ! sync.sink_{i}",
            m.device,
            m.width,
            m.height,
            m.interval.caps_rate()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::cameras::ctl_text::parse;

    fn fixture(name: &str) -> DeviceInfo {
        let path = format!("{}/fixtures/v4l2/{name}", env!("CARGO_MANIFEST_DIR"));
        let mut d = parse(&std::fs::read_to_string(&path).unwrap(), &path).unwrap();
        d.path = format!("/dev/{}", name.trim_end_matches(".txt"));
        d
    }

    #[test]
    fn a_common_rate_and_gray8_only_where_needed() {
        let (l, r) = (fixture("ov9281-left.txt"), fixture("ov9281-right.txt"));
        // two mono cameras: GREY at 60 fps, no conversion
        let m = choose(&[l.clone(), r.clone()], 1280, 720, None).unwrap();
        assert!(m.iter().all(|m| m.fourcc == "GREY"), "{m:?}");
        assert_eq!(m[0].interval, Interval { num: 1, den: 60 });
        // 120 fps only as MJPG: asked for, it is decoded
        let m = choose(&[l.clone(), r], 1280, 720, Some(120.0)).unwrap();
        assert!(m.iter().all(|m| m.fourcc == "MJPG"));
        // with a C920 the common rate is 30 fps: GREY on the mono camera, MJPG on the C920
        // (its YUYV has only 10 and 7.5 fps at 1280×720)
        let c = fixture("c920.txt");
        let m = choose(&[l.clone(), c.clone()], 1280, 720, None).unwrap();
        assert_eq!(m[0].interval, Interval { num: 1, den: 30 });
        assert_eq!(
            (m[0].fourcc.as_str(), m[1].fourcc.as_str()),
            ("GREY", "MJPG")
        );
        let text = launch(&m, "helmet.json");
        assert!(text.contains("timeout=50000000"), "{text}");
        assert!(text.contains("device=/dev/ov9281-left do-timestamp=true\n  ! video/x-raw,format=GRAY8,width=1280,height=720,framerate=30/1\n  ! queue"), "{text}");
        assert!(text.contains("image/jpeg,width=1280,height=720,framerate=30/1 ! jpegdec ! videoconvert ! video/x-raw,format=GRAY8"), "{text}");
        assert!(text.contains("sync.sink_1") && text.contains("undistort calibration=helmet.json"));
        // the filled template parses as a launch line
        let filled = crate::launch::fill(&text, &Default::default()).unwrap();
        assert!(
            filled.starts_with("multicamsync name=sync timeout=50000000 ! undistort"),
            "{filled}"
        );
        // a rate they do not share is refused with what they share
        let e = choose(&[l, c], 1280, 720, Some(60.0)).unwrap_err();
        assert!(e.contains("they share 30 fps"), "{e}");
    }

    #[test]
    fn cameras_that_cannot_share_a_rate_are_refused_with_the_reason() {
        let e = choose(
            &[fixture("ov9281-left.txt"), fixture("pal-capture.txt")],
            1280,
            720,
            None,
        )
        .unwrap_err();
        assert!(e.contains("cannot share a frame rate at 1280×720"), "{e}");
        assert!(
            e.contains(
                "/dev/ov9281-left (Arducam OV9281 USB Camera: Ardu) offers 120 fps, 60 fps, 30 fps"
            ),
            "{e}"
        );
        assert!(
            e.contains("/dev/pal-capture (USB Video: USB Video) offers 50 fps, 25 fps"),
            "{e}"
        );
        let e = choose(&[fixture("c920.txt")], 1920, 1080, None).unwrap_err();
        assert!(
            e.contains("no 1920×1080 mode") && e.contains("1280×720, 640×480"),
            "{e}"
        );
        assert_eq!(timeout_ns(Interval { num: 1, den: 60 }), 25_000_000);
        assert_eq!(
            timeout_ns(Interval {
                num: 1001,
                den: 60000
            }),
            25_025_000
        );
    }

    #[test]
    fn extra_controls_are_written_for_v4l2src() {
        let mut m = choose(&[fixture("c920.txt")], 1280, 720, None).unwrap();
        m[0].controls = vec![
            ("auto_exposure".into(), 1),
            ("exposure_time_absolute".into(), 120),
        ];
        let text = launch(&m, "h.json");
        assert!(
            text.contains("extra-controls=\"c,auto_exposure=1,exposure_time_absolute=120\""),
            "{text}"
        );
    }
}
