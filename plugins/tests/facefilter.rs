//! facefilter under gst_check::Harness: state lines in, filtered state lines out.

use std::sync::Once;

use ferncap_core::state::StateRecord;
use glam::Quat;
use gst::prelude::*;
use gst_check::Harness;
use gstferncap::common;

const CAPS: &str = "application/x-ferncap-state";
const NAMES: [&str; 3] = ["jawOpen", "eyeBlink_L", "mouthSmile_R"];

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

fn record(frame: u64, weights: [f32; 3], tx: f32, tracking: bool) -> StateRecord {
    StateRecord {
        frame,
        pts_ns: Some(frame * 1000),
        timecode: None,
        weights: NAMES
            .iter()
            .zip(weights)
            .map(|(n, w)| (n.to_string(), w))
            .collect(),
        rotation: Quat::from_rotation_y(0.1).to_array(),
        translation_mm: [tx, -2.0, 3.0],
        confidence: 0.75,
        tracking,
    }
}

struct Rig {
    h: Harness,
    bus: gst::Bus,
}

fn rig(props: &[(&str, &str)]) -> Rig {
    init();
    let el = gst::ElementFactory::make("facefilter").build().unwrap();
    for (k, v) in props {
        el.set_property_from_str(k, v);
    }
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
    assert!(h.push_event(gst::event::StreamStart::new("facefilter-test")));
    h.set_src_caps_str(CAPS);
    Rig { h, bus }
}

impl Rig {
    fn push_buffer(&mut self, b: gst::Buffer) -> Result<gst::FlowSuccess, gst::FlowError> {
        self.h.push(b)
    }

    /// Pushes a record (PTS = frame / 60 s) and pulls the filtered one.
    fn filter(&mut self, rec: &StateRecord) -> (gst::Buffer, StateRecord) {
        self.filter_with(rec, gst::BufferFlags::empty())
    }

    fn filter_with(
        &mut self,
        rec: &StateRecord,
        flags: gst::BufferFlags,
    ) -> (gst::Buffer, StateRecord) {
        let mut b = gst::Buffer::from_slice(rec.to_line().into_bytes());
        {
            let b = b.get_mut().unwrap();
            b.set_pts(gst::ClockTime::from_nseconds(rec.frame * 16_666_667));
            b.set_flags(flags);
        }
        assert_eq!(self.push_buffer(b), Ok(gst::FlowSuccess::Ok));
        let out = self.h.pull().unwrap();
        let map = out.map_readable().unwrap();
        let text = std::str::from_utf8(map.as_slice()).unwrap().to_string();
        drop(map);
        assert!(text.ends_with('\n') && text.trim().lines().count() == 1);
        (out, StateRecord::from_line(&text).unwrap())
    }

    fn errors(&self) -> Vec<String> {
        self.bus
            .iter()
            .filter_map(|m| match m.view() {
                gst::MessageView::Error(e) => Some(format!(
                    "{} | {}",
                    e.error(),
                    e.debug().map(|d| d.to_string()).unwrap_or_default()
                )),
                _ => None,
            })
            .collect()
    }
}

fn w(rec: &StateRecord, i: usize) -> f32 {
    rec.weights[i].1
}

fn variance(v: &[f32]) -> f32 {
    let m = v.iter().sum::<f32>() / v.len() as f32;
    v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / v.len() as f32
}

#[test]
fn defaults_and_descriptions() {
    init();
    let el = gst::ElementFactory::make("facefilter").build().unwrap();
    assert!((el.property::<f32>("sigma-t") - 3.5).abs() < 1e-6);
    assert!((el.property::<f32>("sigma-v") - 0.05).abs() < 1e-6);
    let factory = el.factory().unwrap();
    let desc = factory.description();
    assert!(
        desc.contains("bilateral") && desc.contains("head pose"),
        "{desc}"
    );
    for name in ["sigma-t", "sigma-v"] {
        let p = el.find_property(name).unwrap();
        assert!(p.blurb().unwrap_or_default().len() > 40, "{name}");
    }
}

#[test]
fn constant_input_passes_unchanged_with_its_fields() {
    let mut r = rig(&[]);
    for f in 0..12 {
        let input = record(f, [0.4, 0.1, 0.9], 5.0, true);
        let (b, out) = r.filter(&input);
        assert_eq!(b.pts(), Some(gst::ClockTime::from_nseconds(f * 16_666_667)));
        assert_eq!(out.frame, f);
        assert_eq!(out.pts_ns, Some(f * 1000));
        assert_eq!(out.confidence, 0.75);
        assert!(out.tracking);
        assert_eq!(out.names(), input.names());
        for i in 0..3 {
            assert!((w(&out, i) - w(&input, i)).abs() < 1e-6);
        }
        for (a, b) in out.rotation.iter().zip(&input.rotation) {
            assert!((a - b).abs() < 1e-6);
        }
        for (a, b) in out.translation_mm.iter().zip(&input.translation_mm) {
            assert!((a - b).abs() < 1e-4);
        }
    }
    assert!(r.errors().is_empty());
}

#[test]
fn alternating_jitter_is_reduced() {
    let mut r = rig(&[]);
    let (mut inw, mut outw, mut intx, mut outtx) = (vec![], vec![], vec![], vec![]);
    for f in 0..40 {
        let j = if f % 2 == 0 { 0.02 } else { -0.02 };
        let input = record(f, [0.5 + j, 0.2, 0.2], 1.0 + 20.0 * j, true);
        let (_, out) = r.filter(&input);
        if f >= 12 {
            inw.push(w(&input, 0));
            outw.push(w(&out, 0));
            intx.push(input.translation_mm[0]);
            outtx.push(out.translation_mm[0]);
        }
    }
    let (vi, vo) = (variance(&inw), variance(&outw));
    assert!(vo < 0.25 * vi, "weight jitter variance {vi} → {vo}");
    let (ti, to) = (variance(&intx), variance(&outtx));
    assert!(to < 0.25 * ti, "translation jitter variance {ti} → {to}");
}

#[test]
fn a_step_larger_than_sigma_v_passes_within_a_frame() {
    let mut r = rig(&[("method", "gaussian")]);
    for f in 0..15 {
        r.filter(&record(f, [0.0, 0.3, 0.3], 0.0, true));
    }
    let (_, out) = r.filter(&record(15, [0.8, 0.3, 0.3], 0.0, true));
    assert!(
        w(&out, 0) > 0.78,
        "step followed immediately: {}",
        w(&out, 0)
    );
    // The head pose is smoothed causally: a 10 mm jump is only partly followed.
    let (_, out) = r.filter(&record(16, [0.8, 0.3, 0.3], 10.0, true));
    let tx = out.translation_mm[0];
    assert!(tx > 0.5 && tx < 5.0, "{tx}");
}

/// 15 steady frames at tx = 0, then a frame at tx = 10 (`flags`, `tracking`): with a reset
/// it comes out unfiltered.
fn jump_after_history(r: &mut Rig, tracking: bool, flags: gst::BufferFlags) -> f32 {
    for f in 0..15 {
        r.filter(&record(f, [0.2, 0.2, 0.2], 0.0, true));
    }
    let (_, out) = r.filter_with(&record(15, [0.2, 0.2, 0.2], 10.0, tracking), flags);
    out.translation_mm[0]
}

#[test]
fn the_filter_restarts_on_lost_tracking_discont_flush_and_new_names() {
    let none = gst::BufferFlags::empty();
    // Baseline: without a reset the jump is smoothed.
    let tx = jump_after_history(&mut rig(&[]), true, none);
    assert!(tx < 5.0, "{tx}");
    // tracking=false: the filter restarts on that frame (and it is copied through).
    let mut r = rig(&[]);
    let tx = jump_after_history(&mut r, false, none);
    assert!((tx - 10.0).abs() < 1e-4, "{tx}");
    let (_, out) = r.filter(&record(16, [0.2, 0.2, 0.2], 10.0, true));
    assert!((out.translation_mm[0] - 10.0).abs() < 1e-4);
    // DISCONT.
    let tx = jump_after_history(&mut rig(&[]), true, gst::BufferFlags::DISCONT);
    assert!((tx - 10.0).abs() < 1e-4, "{tx}");
    // FLUSH_STOP.
    let mut r = rig(&[]);
    for f in 0..15 {
        r.filter(&record(f, [0.2, 0.2, 0.2], 0.0, true));
    }
    assert!(r.h.push_event(gst::event::FlushStart::new()));
    assert!(r.h.push_event(gst::event::FlushStop::new(true)));
    let segment = gst::FormattedSegment::<gst::ClockTime>::new();
    assert!(r.h.push_event(gst::event::Segment::new(&segment)));
    let (_, out) = r.filter(&record(15, [0.2, 0.2, 0.2], 10.0, true));
    assert!((out.translation_mm[0] - 10.0).abs() < 1e-4);
    // Same number of blendshapes, other names.
    let mut r = rig(&[]);
    for f in 0..15 {
        r.filter(&record(f, [0.2, 0.2, 0.2], 0.0, true));
    }
    let mut other = record(15, [0.2, 0.2, 0.2], 10.0, true);
    other.weights[1].0 = "browDown_L".into();
    let (_, out) = r.filter(&other);
    assert!((out.translation_mm[0] - 10.0).abs() < 1e-4);
    assert_eq!(out.names(), other.names());
}

#[test]
fn sigma_t_zero_passes_everything_through() {
    let mut r = rig(&[("method", "gaussian"), ("sigma-t", "0")]);
    for f in 0..6 {
        let j = if f % 2 == 0 { 0.02 } else { -0.02 };
        let input = record(f, [0.5 + j, 0.2, 0.2], 10.0 * j, true);
        let (_, out) = r.filter(&input);
        assert!((w(&out, 0) - w(&input, 0)).abs() < 1e-6);
        assert!((out.translation_mm[0] - input.translation_mm[0]).abs() < 1e-5);
    }
}

#[test]
fn one_euro_follows_a_step_faster_than_the_gaussian_and_off_passes_through() {
    // The default method (One Euro on the weights, constant velocity on the pose) follows a
    // step in the translation further in one frame than the paper's half-Gaussian does.
    let step = |props: &[(&str, &str)]| {
        let mut r = rig(props);
        for f in 0..15 {
            r.filter(&record(f, [0.0, 0.3, 0.3], 0.0, true));
        }
        let (_, out) = r.filter(&record(15, [0.8, 0.3, 0.3], 10.0, true));
        (w(&out, 0), out.translation_mm[0])
    };
    let (we, te) = step(&[]);
    let (_, tg) = step(&[("method", "gaussian")]);
    assert!(te > tg && te < 10.0, "one-euro {te}, gaussian {tg}");
    assert!(we > 0.3 && we < 0.8, "{we}");
    let (wo, to) = step(&[("method", "off")]);
    assert!((wo - 0.8).abs() < 1e-6 && (to - 10.0).abs() < 1e-5);
    // a higher speed coefficient follows the step further
    let (wb, _) = step(&[("weights-beta", "50")]);
    assert!(wb > we, "{wb} vs {we}");
}

#[test]
fn the_adaptive_default_follows_a_moving_head_without_trailing() {
    // A head moving at 1 mm per frame: the default pose filter predicts the
    // motion, the One Euro low-pass trails it; translation-gain=1 with pose-second-gain=1
    // passes it unfiltered.
    let ramp = |props: &[(&str, &str)]| {
        let mut r = rig(props);
        let mut last = 0.0;
        for f in 0..40 {
            let (_, out) = r.filter(&record(f, [0.2, 0.2, 0.2], f as f32, true));
            last = out.translation_mm[0];
        }
        39.0 - last
    };
    let adaptive = ramp(&[]);
    let euro = ramp(&[("method", "one-euro")]);
    assert!(adaptive.abs() < 0.25, "adaptive trails by {adaptive} mm");
    assert!(
        euro > 2.0 * adaptive.abs() + 0.1,
        "one-euro {euro}, adaptive {adaptive}"
    );
    let unfiltered = ramp(&[("translation-gain", "1"), ("pose-second-gain", "1")]);
    assert!(unfiltered.abs() < 1e-4, "{unfiltered}");
    // A head speeding up (x = 0.02 f² mm): the default acceleration model keeps up, the
    // constant-velocity filter (pose-acceleration=false) trails by a steady bias.
    let speeding = |props: &[(&str, &str)]| {
        let mut r = rig(props);
        let mut err = 0.0;
        for f in 0..120 {
            let x = 0.02 * (f * f) as f32;
            let (_, out) = r.filter(&record(f, [0.2, 0.2, 0.2], x, true));
            err = x - out.translation_mm[0];
        }
        err
    };
    let ca = speeding(&[]);
    let cv = speeding(&[("pose-acceleration", "false")]);
    assert!(
        ca.abs() < 0.02 && cv > 0.1,
        "acceleration {ca}, constant velocity {cv}"
    );
}

#[test]
fn the_truth_meta_and_timestamps_stay() {
    let mut r = rig(&[]);
    let truth = record(0, [1.0, 0.0, 0.0], 0.0, true);
    let mut b =
        gst::Buffer::from_slice(record(0, [0.5, 0.0, 0.0], 0.0, true).to_line().into_bytes());
    {
        let b = b.get_mut().unwrap();
        b.set_pts(gst::ClockTime::from_mseconds(40));
        b.set_duration(gst::ClockTime::from_mseconds(33));
        common::set_truth(b, &truth).unwrap();
    }
    r.push_buffer(b).unwrap();
    let out = r.h.pull().unwrap();
    assert_eq!(out.pts(), Some(gst::ClockTime::from_mseconds(40)));
    assert_eq!(out.duration(), Some(gst::ClockTime::from_mseconds(33)));
    assert_eq!(common::truth(&out).unwrap().unwrap(), truth);
}

#[test]
fn a_bad_buffer_is_an_error_quoting_it() {
    let mut r = rig(&[]);
    r.filter(&record(0, [0.2, 0.2, 0.2], 0.0, true));
    let bad = gst::Buffer::from_slice(b"{\"frame\": 1, \"weights\": oops}\n".to_vec());
    assert_eq!(r.push_buffer(bad), Err(gst::FlowError::Error));
    let errs = r.errors();
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(
        errs[0].contains("not a valid face state line") && errs[0].contains("oops"),
        "{errs:?}"
    );
}
