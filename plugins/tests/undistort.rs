//! undistort: passthrough, geometry of the remap, calibration checks, metas and timestamps.

use std::path::PathBuf;
use std::sync::Once;

use ferncap_core::camera::{Camera, CameraRig, Intrinsics, Pose, to_opencv_yaml};
use ferncap_core::state::StateRecord;
use glam::Vec2;
use gst::prelude::*;
use gst_base::prelude::*;
use gst_check::Harness;
use gstferncap::common;

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

/// A scratch directory for one test's calibration files, removed when the test ends.
struct Scratch(PathBuf);

impl Scratch {
    fn new(test: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("ferncap-undistort-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn cameras(cams: &[Intrinsics]) -> Vec<Camera> {
    cams.iter()
        .enumerate()
        .map(|(i, k)| Camera {
            name: format!("cam{i}"),
            intrinsics: *k,
            pose: Pose::IDENTITY,
        })
        .collect()
}

/// A camera-rig JSON file with these views.
fn rig_file(dir: &Scratch, cams: &[Intrinsics]) -> String {
    let rig = CameraRig {
        name: "test rig".into(),
        cameras: cameras(cams),
    };
    let path = dir.path("rig.json");
    std::fs::write(&path, rig.to_json()).unwrap();
    path.display().to_string()
}

/// One OpenCV FileStorage YAML file per view, comma-separated.
fn opencv_files(dir: &Scratch, cams: &[Intrinsics]) -> String {
    cameras(cams)
        .iter()
        .map(|c| {
            let path = dir.path(&format!("{}.yaml", c.name));
            std::fs::write(&path, to_opencv_yaml(c)).unwrap();
            path.display().to_string()
        })
        .collect::<Vec<_>>()
        .join(",")
}

fn barrel(w: u32, h: u32) -> Intrinsics {
    Intrinsics {
        distortion: [-0.22, 0.05, 0.0, 0.0, 0.0],
        ..Intrinsics::pinhole(w, h, 120.0)
    }
}

fn pincushion(w: u32, h: u32) -> Intrinsics {
    Intrinsics {
        cx: w as f32 * 0.5 + 3.0,
        cy: h as f32 * 0.5 - 2.0,
        fy: 125.0,
        distortion: [0.3, -0.02, 0.002, -0.003, 0.0],
        ..Intrinsics::pinhole(w, h, 120.0)
    }
}

fn stacked_caps(w: u32, view_h: u32, views: Option<u32>, total_views: u32) -> gst::Caps {
    let mut b = gst::Caps::builder("video/x-raw")
        .field("format", "GRAY8")
        .field("width", w as i32)
        .field("height", (view_h * total_views) as i32)
        .field("framerate", gst::Fraction::new(30, 1));
    if let Some(v) = views {
        b = b.field(common::VIEWS_FIELD, v as i32);
    }
    b.build()
}

fn info_of(caps: &gst::Caps) -> gst_video::VideoInfo {
    gst_video::VideoInfo::from_caps(caps).unwrap()
}

/// A stacked frame drawn per pixel by `f(view, x, y)`.
fn draw(
    info: &gst_video::VideoInfo,
    view_h: u32,
    f: impl Fn(usize, u32, u32) -> u8,
) -> gst::Buffer {
    let stride = info.stride()[0] as usize;
    let mut data = vec![0u8; info.size()];
    for row in 0..info.height() {
        let (k, y) = ((row / view_h) as usize, row % view_h);
        for x in 0..info.width() {
            data[row as usize * stride + x as usize] = f(k, x, y);
        }
    }
    gst::Buffer::from_mut_slice(data)
}

/// Reads pixel (x, y) of view k.
fn pixels(
    buf: &gst::Buffer,
    info: &gst_video::VideoInfo,
    view_h: u32,
) -> impl Fn(usize, u32, u32) -> u8 {
    let stride = info.stride()[0] as usize;
    let map = buf.map_readable().unwrap();
    let data = map.as_slice().to_vec();
    move |k, x, y| data[(k * view_h as usize + y as usize) * stride + x as usize]
}

fn element(calibration: &str) -> (gst::Element, gst::Bus) {
    init();
    let el = gst::ElementFactory::make("undistort")
        .property("calibration", calibration)
        .build()
        .unwrap();
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    (el, bus)
}

fn error_text(bus: &gst::Bus, el: &gst::Element) -> String {
    let msg = bus
        .timed_pop_filtered(gst::ClockTime::from_seconds(5), &[gst::MessageType::Error])
        .expect("an error message on the bus");
    assert_eq!(msg.src(), Some(el.upcast_ref::<gst::Object>()));
    let gst::MessageView::Error(e) = msg.view() else {
        unreachable!()
    };
    e.error().to_string()
}

#[test]
fn zero_distortion_is_passthrough() {
    let cams = [
        Intrinsics::pinhole(32, 24, 30.0),
        Intrinsics::pinhole(32, 24, 40.0),
    ];
    let dir = Scratch::new("passthrough");
    let (el, _bus) = element(&rig_file(&dir, &cams));
    let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
    let caps = stacked_caps(32, 24, Some(2), 2);
    h.set_src_caps(caps.clone());
    let input = draw(&info_of(&caps), 24, |k, x, y| (k as u32 * 50 + x + y) as u8);
    let out = h.push_and_pull(input.clone()).unwrap();
    assert!(
        el.downcast_ref::<gst_base::BaseTransform>()
            .unwrap()
            .is_passthrough()
    );
    assert_eq!(
        out.as_ptr(),
        input.as_ptr(),
        "the very same buffer comes out"
    );
}

/// Blobs drawn at distorted pixels appear, after undistortion, at the pixels
/// `Intrinsics::undistort_pixel` predicts, in each view with its own distortion.
#[test]
fn distorted_points_move_to_their_undistorted_location() {
    let (w, vh) = (160u32, 120u32);
    let cams = [barrel(w, vh), pincushion(w, vh)];
    let points = [
        Vec2::new(20.0, 15.0),
        Vec2::new(140.0, 104.0),
        Vec2::new(25.0, 100.0),
        Vec2::new(130.0, 22.0),
        Vec2::new(80.0, 60.0),
    ];
    let dir = Scratch::new("points");
    for views_field in [Some(2), None] {
        let (el, _bus) = element(&rig_file(&dir, &cams));
        let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
        let caps = stacked_caps(w, vh, views_field, 2);
        let info = info_of(&caps);
        h.set_src_caps(caps);
        let sigma2 = 1.3f32 * 1.3;
        let input = draw(&info, vh, |_, x, y| {
            let q = Vec2::new(x as f32, y as f32);
            let v: f32 = points
                .iter()
                .map(|p| 255.0 * (-(q - *p).length_squared() / (2.0 * sigma2)).exp())
                .sum();
            v.min(255.0) as u8
        });
        let out = h.push_and_pull(input).unwrap();
        assert!(
            !el.downcast_ref::<gst_base::BaseTransform>()
                .unwrap()
                .is_passthrough()
        );
        let px = pixels(&out, &info, vh);
        for (k, cam) in cams.iter().enumerate() {
            for p in points {
                let expected = cam.undistort_pixel(p);
                // Intensity-weighted centroid in a window around the expected location.
                let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
                let (ex, ey) = (expected.x.round() as i32, expected.y.round() as i32);
                for y in (ey - 5)..=(ey + 5) {
                    for x in (ex - 5)..=(ex + 5) {
                        if x < 0 || y < 0 || x >= w as i32 || y >= vh as i32 {
                            continue;
                        }
                        let v = f64::from(px(k, x as u32, y as u32));
                        sw += v;
                        sx += v * f64::from(x);
                        sy += v * f64::from(y);
                    }
                }
                assert!(sw > 500.0, "view {k}: no blob near {expected} (from {p})");
                let centroid = Vec2::new((sx / sw) as f32, (sy / sw) as f32);
                let err = (centroid - expected).length();
                assert!(
                    err < 0.35,
                    "view {k}: point {p} should move to {expected}, found {centroid} ({err:.3} px)"
                );
                // At the image centre (view 0) the point stays; elsewhere it really moves.
                if (p - Vec2::new(80.0, 60.0)).length() > 1.0 {
                    assert!(
                        (expected - p).length() > 2.0,
                        "view {k}: test point {p} barely moves ({expected})"
                    );
                    let at_p = px(k, p.x as u32, p.y as u32);
                    assert!(
                        at_p < 128,
                        "view {k}: blob still at its distorted place {p}"
                    );
                }
            }
        }
    }
}

/// The element's fixed-point lookup matches the core's float remap within one grey level.
#[test]
fn matches_core_remap_and_reads_opencv_files() {
    let (w, vh) = (96u32, 72u32);
    let cams = [pincushion(w, vh), barrel(w, vh)];
    let dir = Scratch::new("opencv");
    let (el, _bus) = element(&opencv_files(&dir, &cams));
    let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
    // No ferncap-views: the views are counted from the calibration's view height.
    let caps = stacked_caps(w, vh, None, 2);
    let info = info_of(&caps);
    h.set_src_caps(caps);
    let pattern = |k: usize, x: u32, y: u32| {
        (((x / 6 + y / 6 + k as u32) % 2) * 180 + (x * 7 + y * 3) % 60) as u8
    };
    let out = h.push_and_pull(draw(&info, vh, pattern)).unwrap();
    let px = pixels(&out, &info, vh);
    let mut worst = 0i32;
    for (k, cam) in cams.iter().enumerate() {
        let view: Vec<u8> = (0..vh)
            .flat_map(|y| (0..w).map(move |x| pattern(k, x, y)))
            .collect();
        let mut expected = vec![0u8; (w * vh) as usize];
        cam.undistort_map()
            .apply(&view, w as usize, &mut expected, w as usize);
        for y in 0..vh {
            for x in 0..w {
                let d = i32::from(px(k, x, y)) - i32::from(expected[(y * w + x) as usize]);
                worst = worst.max(d.abs());
            }
        }
    }
    assert!(
        worst <= 1,
        "differs from the core remap by {worst} grey levels"
    );
}

#[test]
fn wrong_view_count_or_size_is_an_error() {
    let cams = [barrel(32, 24), barrel(32, 24)];
    let dir = Scratch::new("mismatch");
    let rig = rig_file(&dir, &cams);
    let cases = [
        (stacked_caps(32, 24, Some(1), 1), "1 views"),
        (stacked_caps(32, 24, None, 3), "3 views"),
        (stacked_caps(40, 24, Some(2), 2), "32x24"),
        (stacked_caps(32, 20, None, 2), "not a stack"),
    ];
    for (caps, needle) in cases {
        let (el, bus) = element(&rig);
        let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
        h.set_src_caps(caps.clone());
        let info = info_of(&caps);
        let res = h.push(gst::Buffer::from_mut_slice(vec![0u8; info.size()]));
        assert_eq!(res, Err(gst::FlowError::NotNegotiated), "{caps}");
        let text = error_text(&bus, &el);
        assert!(text.contains(needle), "{caps}: {text:?} lacks {needle:?}");
        assert!(h.try_pull().is_none());
    }
}

#[test]
fn missing_or_corrupt_calibration_is_an_error() {
    let dir = Scratch::new("corrupt");
    let corrupt = dir.path("corrupt.json");
    std::fs::write(&corrupt, "{ \"cameras\": [ { \"name\": 3 ").unwrap();
    let bad_yaml = dir.path("bad.yaml");
    std::fs::write(&bad_yaml, "%YAML:1.0\n---\nimage_width: 10\n").unwrap();
    let missing = dir.path("does-not-exist.json");
    let cases = [
        (None, "No calibration".to_string()),
        (
            Some(missing.display().to_string()),
            missing.display().to_string(),
        ),
        (
            Some(corrupt.display().to_string()),
            corrupt.display().to_string(),
        ),
        (
            Some(bad_yaml.display().to_string()),
            bad_yaml.display().to_string(),
        ),
    ];
    for (spec, needle) in cases {
        init();
        let el = gst::ElementFactory::make("undistort").build().unwrap();
        if let Some(s) = &spec {
            el.set_property("calibration", s.as_str());
        }
        let bus = gst::Bus::new();
        el.set_bus(Some(&bus));
        assert!(el.set_state(gst::State::Paused).is_err(), "{spec:?}");
        let text = error_text(&bus, &el);
        assert!(text.contains(&needle), "{spec:?}: {text:?}");
        el.set_state(gst::State::Null).unwrap();
    }
}

#[test]
fn timestamps_and_metas_survive() {
    let cams = [barrel(32, 24), pincushion(32, 24)];
    let dir = Scratch::new("metas");
    let (el, _bus) = element(&rig_file(&dir, &cams));
    let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
    let caps = stacked_caps(32, 24, Some(2), 2);
    let info = info_of(&caps);
    h.set_src_caps(caps);
    let truth = StateRecord {
        frame: 7,
        pts_ns: Some(40_000_000),
        timecode: None,
        weights: vec![("jawOpen".into(), 0.5)],
        rotation: [0.0, 0.0, 0.0, 1.0],
        translation_mm: [0.0, -3.0, 12.5],
        confidence: 1.0,
        tracking: true,
    };
    let mut input = draw(&info, 24, |_, x, _| x as u8 * 8);
    {
        let b = input.get_mut().unwrap();
        b.set_pts(gst::ClockTime::from_mseconds(40));
        b.set_dts(gst::ClockTime::from_mseconds(39));
        b.set_duration(gst::ClockTime::from_nseconds(33_333_333));
        b.set_offset(7);
        b.set_flags(gst::BufferFlags::DISCONT);
        common::set_truth(b, &truth).unwrap();
    }
    let out = h.push_and_pull(input.clone()).unwrap();
    assert_ne!(out.as_ptr(), input.as_ptr(), "remapped into a new buffer");
    assert_eq!(out.pts(), Some(gst::ClockTime::from_mseconds(40)));
    assert_eq!(out.dts(), Some(gst::ClockTime::from_mseconds(39)));
    assert_eq!(
        out.duration(),
        Some(gst::ClockTime::from_nseconds(33_333_333))
    );
    assert_eq!(out.offset(), 7);
    assert!(out.flags().contains(gst::BufferFlags::DISCONT));
    assert_eq!(common::truth(&out).expect("truth meta").unwrap(), truth);
    let in_map = input.map_readable().unwrap();
    let out_map = out.map_readable().unwrap();
    assert_ne!(
        in_map.as_slice(),
        out_map.as_slice(),
        "pixels were remapped"
    );
}
