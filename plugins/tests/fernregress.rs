//! fernregress under gst_check::Harness and in pipelines, with a tiny stereo model of the
//! built-in default actor trained once per test binary.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Once, OnceLock};
use std::time::{Duration, Instant};

use ferncap_core::camera::CameraRig;
use ferncap_core::regress::{Model, TrainSettings, model_file};
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use ferncap_core::test_support::{basic_design, train_small};
use ferncap_core::track::{TrackSettings, Tracker};
use gst::prelude::*;
use gst_check::Harness;
use gstferncap::common;

const FRAME_NS: u64 = 33_333_333;

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

fn rig() -> &'static Rig {
    static RIG: OnceLock<Rig> = OnceLock::new();
    RIG.get_or_init(Rig::default_actor)
}

/// A tiny stereo (`helmet-wide`, 2 × 1280×720) model, trained in-process and saved once.
struct Fixture {
    model: Arc<Model>,
    path: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let rig = rig();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
        let settings = TrainSettings {
            stages: 2,
            ferns: 10,
            points: 200,
            ..TrainSettings::default()
        };
        let (_, model) = train_small(rig, &cams, &basic_design(8), &settings).unwrap();
        // Cargo's scratch folder for integration tests: overwritten by every run.
        let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fernregress-test-model.ferns");
        model_file::save(&model, &path).unwrap();
        Fixture {
            model: Arc::new(model),
            path,
        }
    })
}

/// Renders the default actor with `weights` (by name) at identity: a stacked stereo frame.
fn render(weights: &[(&str, f32)], seed: u64) -> (Vec<u8>, FaceState) {
    let model = &fixture().model;
    let rig = rig();
    let mut state = FaceState::neutral(rig.blendshape_count());
    for (name, w) in weights {
        state.weights[rig.blendshape_index(name).unwrap()] = *w;
    }
    let (w, h) = model.cameras.view_size();
    let mut out = vec![0u8; (w * h) as usize * model.cameras.len()];
    Renderer::new().render(
        rig,
        &rig.deformed(&state.weights),
        &state.pose(),
        &model.cameras,
        &Lighting::load("studio").unwrap(),
        &RenderSettings::default(),
        seed,
        &mut out,
    );
    (out, state)
}

fn frames() -> &'static [(Vec<u8>, FaceState)] {
    static FRAMES: OnceLock<Vec<(Vec<u8>, FaceState)>> = OnceLock::new();
    FRAMES.get_or_init(|| {
        vec![
            render(&[], 1),
            render(&[("jawOpen", 0.8)], 2),
            render(&[("jawOpen", 0.4), ("eyeBlink_L", 0.6)], 3),
        ]
    })
}

fn stereo_caps() -> String {
    let (w, h) = fixture().model.cameras.view_size();
    format!(
        "video/x-raw,format=GRAY8,width={w},height={},framerate=30/1",
        h * 2
    )
}

/// A frame buffer with PTS `i` × 33 ms, duration 33 ms, and the true state as meta.
fn frame_buffer(frame: &(Vec<u8>, FaceState), i: u64) -> gst::Buffer {
    let mut b = gst::Buffer::from_slice(frame.0.clone());
    {
        let b = b.get_mut().unwrap();
        b.set_pts(gst::ClockTime::from_nseconds(i * FRAME_NS));
        b.set_duration(gst::ClockTime::from_nseconds(FRAME_NS));
        let truth = StateRecord::new(
            i,
            Some(i * FRAME_NS),
            &fixture().model.blendshapes,
            &frame.1,
            1.0,
            true,
        );
        common::set_truth(b, &truth).unwrap();
    }
    b
}

fn element(props: &[(&str, &str)]) -> (gst::Element, gst::Bus) {
    init();
    let el = gst::ElementFactory::make("fernregress")
        .property("model", fixture().path.to_str().unwrap())
        // The harness reports a live upstream: never drop in these tests unless asked to.
        .property_from_str("leaky", "block")
        .build()
        .unwrap();
    for (k, v) in props {
        el.set_property_from_str(k, v);
    }
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    (el, bus)
}

/// A playing harness around a fernregress with `props`, after stream-start (no caps yet).
fn harness(props: &[(&str, &str)]) -> (Harness, gst::Bus) {
    let (el, bus) = element(props);
    let mut h = Harness::with_element(&el, Some("sink"), Some("src"));
    assert!(h.push_event(gst::event::StreamStart::new("fernregress-test")));
    (h, bus)
}

fn negotiated(props: &[(&str, &str)]) -> (Harness, gst::Bus) {
    let (mut h, bus) = harness(props);
    h.set_src_caps_str(&stereo_caps());
    (h, bus)
}

fn pull_record(h: &mut Harness) -> (gst::Buffer, StateRecord) {
    let b = h.pull().expect("a state buffer");
    let map = b.map_readable().unwrap();
    let text = std::str::from_utf8(map.as_slice()).unwrap().to_string();
    drop(map);
    assert!(
        text.ends_with('\n') && text.trim().lines().count() == 1,
        "{text:?}"
    );
    let rec = StateRecord::from_line(&text).unwrap();
    (b, rec)
}

fn errors(bus: &gst::Bus) -> Vec<String> {
    bus.iter()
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

fn weight(rec: &StateRecord, name: &str) -> f32 {
    rec.weights.iter().find(|(n, _)| n == name).unwrap().1
}

fn max_weight_diff(rec: &StateRecord, state: &FaceState) -> f32 {
    rec.weights
        .iter()
        .zip(&state.weights)
        .map(|((_, a), b)| (a - b).abs())
        .fold(0.0, f32::max)
}

#[test]
fn defaults_and_descriptions() {
    init();
    let el = gst::ElementFactory::make("fernregress").build().unwrap();
    assert_eq!(el.property::<Option<String>>("model"), None);
    assert_eq!(el.property::<Option<String>>("cameras"), None);
    // tracking's defaults, from core
    let seeds = ferncap_core::track::DEFAULT_SEEDS as u32;
    assert_eq!(el.property::<u32>("expression-seeds"), seeds);
    assert_eq!(el.property::<u32>("transform-seeds"), seeds);
    assert!((el.property::<f32>("min-confidence") - 0.15).abs() < 1e-6);
    assert_eq!(el.property::<u64>("processing-latency"), 5_000_000);
    assert_eq!(el.property::<u32>("queue-size"), 2);
    let v = el.property_value("leaky");
    assert_eq!(
        gst::glib::EnumValue::from_value(&v).unwrap().1.nick(),
        "auto"
    );
    for name in ["frames", "lost", "dropped"] {
        assert_eq!(el.property::<u64>(name), 0);
    }
    assert_eq!(el.property::<f64>("mean-ms"), 0.0);

    let factory = el.factory().unwrap();
    let desc = factory.description();
    assert!(
        desc.contains("fern regressor") && desc.contains("state"),
        "{desc}"
    );
    for p in el.list_properties() {
        if ["name", "parent"].contains(&p.name()) {
            continue;
        }
        let blurb = p.blurb().unwrap_or_default();
        assert!(blurb.len() > 40, "{}: {blurb:?}", p.name());
    }
    assert!(
        !el.find_property("dropped")
            .unwrap()
            .flags()
            .contains(gst::glib::ParamFlags::WRITABLE)
    );
    let sig = gst::glib::subclass::SignalId::lookup("reset", el.type_()).expect("reset signal");
    assert!(sig.query().flags().contains(gst::glib::SignalFlags::ACTION));
}

#[test]
fn one_state_line_per_frame_with_names_pts_and_truth() {
    let fx = fixture();
    let (mut h, bus) = negotiated(&[]);
    for (i, f) in frames().iter().enumerate() {
        assert_eq!(h.push(frame_buffer(f, i as u64)), Ok(gst::FlowSuccess::Ok));
    }
    for (i, f) in frames().iter().enumerate() {
        let (b, rec) = pull_record(&mut h);
        let i = i as u64;
        assert_eq!(rec.frame, i);
        assert_eq!(rec.pts_ns, Some(i * FRAME_NS));
        assert_eq!(b.pts(), Some(gst::ClockTime::from_nseconds(i * FRAME_NS)));
        assert_eq!(b.duration(), Some(gst::ClockTime::from_nseconds(FRAME_NS)));
        assert_eq!(rec.names(), fx.model.blendshapes);
        assert!(rec.weights.iter().all(|(_, v)| v.is_finite()));
        assert!(
            rec.rotation
                .iter()
                .chain(&rec.translation_mm)
                .all(|v| v.is_finite())
        );
        let qn: f32 = rec.rotation.iter().map(|v| v * v).sum();
        assert!((qn - 1.0).abs() < 1e-3, "{:?}", rec.rotation);
        assert!((0.0..=1.0).contains(&rec.confidence));
        // The truth meta travels with the state.
        let truth = common::truth(&b).expect("truth meta").unwrap();
        assert_eq!(truth.frame, i);
        let truth = truth.state(&fx.model.blendshapes).unwrap();
        assert_eq!(truth.weights, f.1.weights);
    }
    assert!(h.try_pull().is_none(), "exactly one output per frame");
    let caps = h.sinkpad().unwrap().current_caps().expect("output caps");
    assert_eq!(caps.structure(0).unwrap().name(), common::STATE_CAPS);
    let el = h.element().unwrap();
    assert_eq!(el.property::<u64>("frames"), 3);
    assert_eq!(el.property::<u64>("dropped"), 0);
    let ms = el.property::<f64>("mean-ms");
    assert!(ms > 0.0 && ms < 1000.0, "{ms}");
    assert!(errors(&bus).is_empty());

    // EOS goes through the queue after the states.
    assert!(h.push_event(gst::event::Eos::new()));
    let mut saw_eos = false;
    for _ in 0..20 {
        match h.pull_event() {
            Ok(e) if e.type_() == gst::EventType::Eos => {
                saw_eos = true;
                break;
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    assert!(saw_eos);
}

#[test]
fn the_views_field_is_checked_when_present() {
    let (w, h2) = {
        let (w, h) = fixture().model.cameras.view_size();
        (w, h * 2)
    };
    let (mut h, bus) = harness(&[]);
    let ok = gst::Caps::builder("video/x-raw")
        .field("format", "GRAY8")
        .field("width", w as i32)
        .field("height", h2 as i32)
        .field("framerate", gst::Fraction::new(30, 1))
        .field(common::VIEWS_FIELD, 2i32)
        .build();
    assert!(h.push_event(gst::event::Caps::new(&ok)));
    let segment = gst::FormattedSegment::<gst::ClockTime>::new();
    assert!(h.push_event(gst::event::Segment::new(&segment)));
    h.push(frame_buffer(&frames()[0], 0)).unwrap();
    assert_eq!(pull_record(&mut h).1.frame, 0);
    assert!(errors(&bus).is_empty());

    let (mut h, bus) = harness(&[]);
    let three = gst::Caps::builder("video/x-raw")
        .field("format", "GRAY8")
        .field("width", w as i32)
        .field("height", h2 as i32)
        .field("framerate", gst::Fraction::new(30, 1))
        .field(common::VIEWS_FIELD, 3i32)
        .build();
    // (The harness reports a refused sticky event as stored: check the bus and the data flow.)
    h.push_event(gst::event::Caps::new(&three));
    h.push_event(gst::event::Segment::new(&segment));
    let errs = errors(&bus);
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(
        errs[0].contains("expects 2 views") && errs[0].contains("3 views"),
        "{errs:?}"
    );
    let frame = gst::Buffer::from_slice(vec![0u8; (w * h2) as usize]);
    assert_eq!(h.push(frame), Err(gst::FlowError::NotNegotiated));
}

#[test]
fn mismatching_frames_are_an_error_saying_what_the_model_expects() {
    let (w, vh) = fixture().model.cameras.view_size();
    let path = fixture().path.display().to_string();
    // A mono frame into the stereo model, then a wrong width.
    for (fw, fh) in [(w, vh), (w / 2, vh * 2)] {
        let (mut h, bus) = harness(&[]);
        let caps = gst::Caps::builder("video/x-raw")
            .field("format", "GRAY8")
            .field("width", fw as i32)
            .field("height", fh as i32)
            .field("framerate", gst::Fraction::new(30, 1))
            .build();
        h.push_event(gst::event::Caps::new(&caps));
        let segment = gst::FormattedSegment::<gst::ClockTime>::new();
        h.push_event(gst::event::Segment::new(&segment));
        let errs = errors(&bus);
        assert_eq!(errs.len(), 1, "{errs:?}");
        let e = &errs[0];
        assert!(e.contains(&path), "{e}");
        assert!(
            e.contains(&format!(
                "expects 2 views of {w}×{vh}, stacked as {w}×{}",
                vh * 2
            )),
            "{e}"
        );
        assert!(e.contains(&format!("got {fw}×{fh} frames")), "{e}");
        let buf = gst::Buffer::from_slice(vec![0u8; (fw * fh) as usize]);
        assert_eq!(h.push(buf), Err(gst::FlowError::NotNegotiated));
        assert_eq!(h.element().unwrap().property::<u64>("frames"), 0);
    }
}

#[test]
fn a_source_negotiates_the_model_size_or_fails_clearly() {
    init();
    let path = fixture().path.display().to_string();
    let run = |launch: &str| -> (Option<String>, u64) {
        let p = gst::parse::launch(launch)
            .unwrap()
            .downcast::<gst::Pipeline>()
            .unwrap();
        let r = p.by_name("r").unwrap();
        p.set_state(gst::State::Playing).unwrap();
        let bus = p.bus().unwrap();
        let msg = bus
            .timed_pop_filtered(
                gst::ClockTime::from_seconds(60),
                &[gst::MessageType::Eos, gst::MessageType::Error],
            )
            .expect("EOS or error");
        let err = match msg.view() {
            gst::MessageView::Error(e) => Some(format!(
                "{} from {:?}",
                e.error(),
                msg.src().map(|s| s.name())
            )),
            _ => None,
        };
        let frames = r.property::<u64>("frames");
        p.set_state(gst::State::Null).unwrap();
        (err, frames)
    };
    // The caps query offers the model's size first: the test source picks it.
    let (err, frames) = run(&format!(
        "videotestsrc num-buffers=2 pattern=black ! video/x-raw,format=GRAY8 ! \
         fernregress name=r model={path} ! fakesink"
    ));
    assert_eq!(err, None);
    assert_eq!(frames, 2);
    // A fixed wrong size is refused by fernregress itself, with the model's expectation.
    let (err, frames) = run(&format!(
        "videotestsrc num-buffers=2 ! video/x-raw,format=GRAY8,width=320,height=240 ! \
         fernregress name=r model={path} ! fakesink"
    ));
    let err = err.expect("an error");
    assert!(
        err.contains("expects 2 views") && err.contains("\"r\""),
        "{err}"
    );
    assert_eq!(frames, 0);
}

#[test]
fn a_missing_or_corrupt_model_is_an_error_naming_the_file() {
    init();
    let dir = std::env::temp_dir();
    let missing = dir.join(format!(
        "ferncap-no-such-model-{}.ferns",
        std::process::id()
    ));
    let garbage = dir.join(format!(
        "ferncap-garbage-model-{}.ferns",
        std::process::id()
    ));
    std::fs::write(&garbage, b"this is not a model, just some text\n").unwrap();
    let mut corrupt = std::fs::read(&fixture().path).unwrap();
    let k = corrupt.len() / 2;
    corrupt[k] ^= 0x5a;
    let corrupt_path = dir.join(format!(
        "ferncap-corrupt-model-{}.ferns",
        std::process::id()
    ));
    std::fs::write(&corrupt_path, &corrupt).unwrap();

    let start = |model: Option<&Path>| -> String {
        let el = gst::ElementFactory::make("fernregress").build().unwrap();
        if let Some(m) = model {
            el.set_property("model", m.to_str().unwrap());
        }
        let bus = gst::Bus::new();
        el.set_bus(Some(&bus));
        assert!(el.set_state(gst::State::Paused).is_err());
        el.set_state(gst::State::Null).unwrap();
        let errs = errors(&bus);
        assert_eq!(errs.len(), 1, "{errs:?}");
        errs[0].clone()
    };
    let e = start(Some(&missing));
    assert!(
        e.contains(&missing.display().to_string()) && e.contains("not found"),
        "{e}"
    );
    let e = start(Some(&garbage));
    assert!(
        e.contains(&garbage.display().to_string()) && e.contains("not a ferncap model"),
        "{e}"
    );
    let e = start(Some(&corrupt_path));
    assert!(
        e.contains(&corrupt_path.display().to_string()) && e.contains("corrupt"),
        "{e}"
    );
    let e = start(None);
    assert!(e.contains("model property"), "{e}");
    std::fs::remove_file(&garbage).ok();
    std::fs::remove_file(&corrupt_path).ok();
}

#[test]
fn reset_and_flush_restart_tracking_from_neutral() {
    let fx = fixture();
    let (a, b) = (&frames()[1], &frames()[2]);
    let mut fresh = Tracker::new(fx.model.clone(), TrackSettings::default()).unwrap();
    let from_scratch = fresh.track_frame(&b.0).unwrap();

    let (mut h, bus) = negotiated(&[]);
    let el = h.element().unwrap();
    // Without a reset, B is tracked from A's solution.
    h.push(frame_buffer(a, 0)).unwrap();
    h.push(frame_buffer(a, 1)).unwrap();
    h.push(frame_buffer(b, 2)).unwrap();
    for _ in 0..2 {
        pull_record(&mut h);
    }
    let (_, continued) = pull_record(&mut h);
    // After a reset, B is tracked exactly as a fresh tracker tracks it.
    h.push(frame_buffer(a, 3)).unwrap();
    el.emit_by_name::<()>("reset", &[]);
    h.push(frame_buffer(b, 4)).unwrap();
    pull_record(&mut h);
    let (_, after_reset) = pull_record(&mut h);
    assert!(
        max_weight_diff(&after_reset, &from_scratch.state) < 1e-6,
        "{after_reset:?} vs {from_scratch:?}"
    );
    assert_eq!(after_reset.tracking, from_scratch.tracking);
    assert!((after_reset.confidence - from_scratch.confidence).abs() < 1e-6);
    assert!(
        max_weight_diff(&continued, &from_scratch.state) > 1e-4,
        "tracking from A's solution should differ from tracking from neutral"
    );
    // A flush (a seek) restarts from neutral too.
    h.push(frame_buffer(a, 5)).unwrap();
    pull_record(&mut h);
    assert!(h.push_event(gst::event::FlushStart::new()));
    assert!(h.push_event(gst::event::FlushStop::new(true)));
    let segment = gst::FormattedSegment::<gst::ClockTime>::new();
    assert!(h.push_event(gst::event::Segment::new(&segment)));
    h.push(frame_buffer(b, 6)).unwrap();
    let (_, after_flush) = pull_record(&mut h);
    assert!(max_weight_diff(&after_flush, &from_scratch.state) < 1e-6);
    assert!(errors(&bus).is_empty());
}

#[test]
fn jaw_open_is_estimated_higher_on_an_open_jaw() {
    let (mut h, _bus) = negotiated(&[]);
    let el = h.element().unwrap();
    let mut estimate = |f: &(Vec<u8>, FaceState), base: u64| -> StateRecord {
        el.emit_by_name::<()>("reset", &[]);
        let mut last = None;
        for i in 0..3 {
            h.push(frame_buffer(f, base + i)).unwrap();
            last = Some(pull_record(&mut h).1);
        }
        last.unwrap()
    };
    let neutral = estimate(&frames()[0], 0);
    let open = estimate(&frames()[1], 10);
    let (jn, jo) = (weight(&neutral, "jawOpen"), weight(&open, "jawOpen"));
    println!("jawOpen: neutral frame {jn:.3}, jawOpen=0.8 frame {jo:.3}");
    // A 2-stage, 10-fern model: the direction and a clear margin, not the exact value.
    assert!(jo > jn + 0.2, "jawOpen estimates: neutral {jn}, open {jo}");
    assert!(jn < 0.2, "{jn}");
}

#[test]
fn latency_adds_the_processing_budget_to_upstream() {
    let (mut h, _bus) = negotiated(&[("processing-latency", "7000000")]);
    h.set_upstream_latency(gst::ClockTime::from_mseconds(10));
    assert_eq!(h.query_latency(), Some(gst::ClockTime::from_mseconds(17)));
    h.element()
        .unwrap()
        .set_property("processing-latency", 12_000_000u64);
    assert_eq!(h.query_latency(), Some(gst::ClockTime::from_mseconds(22)));
}

/// Runs `launch` (with a fernregress called `r` and a fakesink called `sink`) to EOS: the
/// arrival times of frames at fernregress, the states delivered, and the element.
fn run_timed(launch: &str) -> (Vec<Instant>, u64, gst::Element, Vec<gst::Message>) {
    init();
    let p = gst::parse::launch(launch)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let r = p.by_name("r").unwrap();
    let arrivals = Arc::new(Mutex::new(Vec::new()));
    let a = arrivals.clone();
    r.static_pad("sink")
        .unwrap()
        .add_probe(gst::PadProbeType::BUFFER, move |_, _| {
            a.lock().unwrap().push(Instant::now());
            gst::PadProbeReturn::Ok
        });
    let delivered = Arc::new(Mutex::new(0u64));
    let d = delivered.clone();
    p.by_name("sink")
        .unwrap()
        .static_pad("sink")
        .unwrap()
        .add_probe(gst::PadProbeType::BUFFER, move |_, _| {
            *d.lock().unwrap() += 1;
            gst::PadProbeReturn::Ok
        });
    p.set_state(gst::State::Playing).unwrap();
    let bus = p.bus().unwrap();
    let mut msgs = Vec::new();
    loop {
        let m = bus
            .timed_pop(gst::ClockTime::from_seconds(60))
            .expect("the pipeline ends");
        let end = matches!(
            m.view(),
            gst::MessageView::Eos(_) | gst::MessageView::Error(_)
        );
        msgs.push(m);
        if end {
            break;
        }
    }
    p.set_state(gst::State::Null).unwrap();
    let arrivals = arrivals.lock().unwrap().clone();
    let delivered = *delivered.lock().unwrap();
    (arrivals, delivered, r, msgs)
}

#[test]
fn a_slow_live_feed_does_not_slow_a_live_upstream() {
    let path = fixture().path.display().to_string();
    let caps = stereo_caps().replace("framerate=30/1", "framerate=50/1");
    // 40 frames at 50 fps (0.8 s) into an OSC feed that takes 100 ms per state (4 s):
    // oscsink asks for the newest state only, so leaky=auto drops.
    let (arrivals, delivered, r, msgs) = run_timed(&format!(
        "videotestsrc is-live=true num-buffers=40 pattern=black ! {caps} ! \
         fernregress name=r model={path} ! identity sleep-time=100000 ! \
         oscsink name=sink sync=false host=127.0.0.1 port=9"
    ));
    assert!(
        msgs.iter()
            .all(|m| !matches!(m.view(), gst::MessageView::Error(_))),
        "{msgs:?}"
    );
    assert_eq!(arrivals.len(), 40);
    let span = arrivals[39].duration_since(arrivals[0]);
    println!(
        "40 frames arrived in {span:?}, {delivered} states delivered, {} dropped, {:.2} ms per frame",
        r.property::<u64>("dropped"),
        r.property::<f64>("mean-ms")
    );
    assert!(
        span < Duration::from_millis(2000),
        "upstream was slowed down: 40 frames took {span:?}"
    );
    assert_eq!(r.property::<u64>("frames"), 40);
    let dropped = r.property::<u64>("dropped");
    assert!(dropped > 0);
    assert_eq!(delivered + dropped, 40);
    assert!(
        msgs.iter()
            .any(|m| matches!(m.view(), gst::MessageView::Warning(w)
            if w.error().to_string().contains("slower than the cameras"))),
        "one warning about the drops"
    );
}

#[test]
fn a_take_from_a_live_upstream_gets_every_state_through_a_slow_consumer() {
    let path = fixture().path.display().to_string();
    let caps = stereo_caps().replace("framerate=30/1", "framerate=50/1");
    // The same live frames into a file-like consumer (it does not ask for the newest state
    // only), alone and beside an OSC feed behind a tee: leaky=auto blocks, nothing is lost.
    for tail in [
        "identity sleep-time=30000 ! fakesink name=sink sync=false",
        "tee name=t t. ! queue ! oscsink sync=false host=127.0.0.1 port=9 \
         t. ! queue ! identity sleep-time=30000 ! fakesink name=sink sync=false",
    ] {
        let (arrivals, delivered, r, msgs) = run_timed(&format!(
            "videotestsrc is-live=true num-buffers=40 pattern=black ! {caps} ! \
             fernregress name=r model={path} ! {tail}"
        ));
        assert!(
            msgs.iter()
                .all(|m| !matches!(m.view(), gst::MessageView::Error(_))),
            "{msgs:?}"
        );
        assert_eq!(arrivals.len(), 40, "{tail}");
        assert_eq!(r.property::<u64>("dropped"), 0, "{tail}");
        assert_eq!(delivered, 40, "{tail}");
    }
}

#[test]
fn a_file_upstream_gets_every_state_even_through_a_slow_consumer() {
    let path = fixture().path.display().to_string();
    // Not live: leaky=auto blocks instead of dropping.
    let (arrivals, delivered, r, msgs) = run_timed(&format!(
        "videotestsrc num-buffers=8 pattern=black ! {} ! fernregress name=r model={path} ! \
         identity sleep-time=50000 ! fakesink name=sink sync=false",
        stereo_caps()
    ));
    assert!(
        msgs.iter()
            .all(|m| !matches!(m.view(), gst::MessageView::Error(_))),
        "{msgs:?}"
    );
    assert_eq!(arrivals.len(), 8);
    assert_eq!(delivered, 8);
    assert_eq!(r.property::<u64>("dropped"), 0);
    // Upstream waited for the consumer (50 ms a state): frame 7 entered once frame 2 had
    // been delivered, about 200 ms in.
    let span = arrivals[7].duration_since(arrivals[0]);
    assert!(span >= Duration::from_millis(150), "{span:?}");
}

#[test]
fn padded_rows_from_a_video_meta_are_tracked_like_packed_rows() {
    let fx = fixture();
    let (mut h, bus) = negotiated(&[]);
    let (w, vh) = fx.model.cameras.view_size();
    let (w, rows, stride) = (w as usize, vh as usize * 2, w as usize + 64);
    let frame = &frames()[1];
    let mut padded = vec![0x55u8; stride * rows];
    for r in 0..rows {
        padded[r * stride..r * stride + w].copy_from_slice(&frame.0[r * w..(r + 1) * w]);
    }
    let mut b = gst::Buffer::from_slice(padded);
    {
        let b = b.get_mut().unwrap();
        b.set_pts(gst::ClockTime::ZERO);
        gst_video::VideoMeta::add_full(
            b,
            gst_video::VideoFrameFlags::empty(),
            gst_video::VideoFormat::Gray8,
            w as u32,
            rows as u32,
            &[0],
            &[stride as i32],
        )
        .unwrap();
    }
    h.push(b).unwrap();
    let (_, from_padded) = pull_record(&mut h);
    let mut fresh = Tracker::new(fx.model.clone(), TrackSettings::default()).unwrap();
    let packed = fresh.track_frame(&frame.0).unwrap();
    assert!(max_weight_diff(&from_padded, &packed.state) < 1e-6);
    assert!(errors(&bus).is_empty());
}

#[test]
fn the_element_adds_little_to_the_tracking_time() {
    init();
    let path = fixture().path.display().to_string();
    let p = gst::parse::launch(&format!(
        "videotestsrc num-buffers=60 pattern=black ! {} ! fernregress name=r model={path} \
         leaky=block ! fakesink name=sink sync=false",
        stereo_caps()
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let r = p.by_name("r").unwrap();
    // Time from a frame entering fernregress to its state reaching the sink, by PTS.
    let entered = Arc::new(Mutex::new(std::collections::HashMap::new()));
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let e = entered.clone();
    r.static_pad("sink")
        .unwrap()
        .add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            if let Some(pts) = info.buffer().and_then(|b| b.pts()) {
                e.lock().unwrap().insert(pts, Instant::now());
            }
            gst::PadProbeReturn::Ok
        });
    let (e, l) = (entered.clone(), latencies.clone());
    p.by_name("sink")
        .unwrap()
        .static_pad("sink")
        .unwrap()
        .add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            if let Some(t0) = info
                .buffer()
                .and_then(|b| b.pts())
                .and_then(|pts| e.lock().unwrap().get(&pts).copied())
            {
                l.lock().unwrap().push(t0.elapsed().as_secs_f64() * 1e3);
            }
            gst::PadProbeReturn::Ok
        });
    p.set_state(gst::State::Playing).unwrap();
    let msg = p
        .bus()
        .unwrap()
        .timed_pop_filtered(
            gst::ClockTime::from_seconds(60),
            &[gst::MessageType::Eos, gst::MessageType::Error],
        )
        .unwrap();
    assert!(matches!(msg.view(), gst::MessageView::Eos(_)), "{msg:?}");
    let track_ms = r.property::<f64>("mean-ms");
    p.set_state(gst::State::Null).unwrap();
    let mut l = latencies.lock().unwrap().clone();
    assert_eq!(l.len(), 60);
    l.sort_by(f64::total_cmp);
    let median = l[30];
    println!("per-frame latency: median {median:.2} ms, tracking {track_ms:.2} ms");
    assert!(
        median < track_ms + 2.0,
        "frame → state took {median:.2} ms for {track_ms:.2} ms of tracking"
    );
}

#[test]
fn states_carry_the_frames_timecode_meta_else_the_clock_timecode() {
    let (mut h, _bus) = negotiated(&[("timecode-start", "10:00:00:00")]);
    let f = &frames()[0];
    // Frame 0: no meta → the clock at the stream's 30 fps; frame 1: a meta at 25 fps wins.
    assert_eq!(h.push(frame_buffer(f, 0)), Ok(gst::FlowSuccess::Ok));
    let mut b = frame_buffer(f, 31);
    {
        let tc = gst_video::VideoTimeCode::new(
            gst::Fraction::new(25, 1),
            None,
            gst_video::VideoTimeCodeFlags::empty(),
            1,
            2,
            3,
            4,
            0,
        );
        let tc: gst_video::ValidVideoTimeCode = tc.try_into().unwrap();
        gst_video::VideoTimeCodeMeta::add(b.get_mut().unwrap(), &tc);
    }
    assert_eq!(h.push(b), Ok(gst::FlowSuccess::Ok));
    assert_eq!(h.push(frame_buffer(f, 45)), Ok(gst::FlowSuccess::Ok));
    let tcs: Vec<String> = (0..3)
        .map(|_| pull_record(&mut h).1.timecode.unwrap().to_string())
        .collect();
    // 45 frames of 33.3 ms = 1.5 s at 30 fps.
    assert_eq!(tcs, ["10:00:00:00", "01:02:03:04", "10:00:01:15"]);
    // A start the rate cannot have fails the negotiation with the property's name.
    let (mut h, bus) = harness(&[("timecode-start", "00:00:00:45")]);
    h.set_src_caps_str(&stereo_caps());
    let _ = h.push(frame_buffer(f, 0));
    assert!(
        errors(&bus).iter().any(|e| e.contains("timecode-start")),
        "{:?}",
        errors(&bus)
    );
}

/// The neutral face, rendered with a different sensor-noise seed each frame (as a live camera
/// gives it: never the same pixels twice).
fn still_face() -> &'static [(Vec<u8>, FaceState)] {
    static FRAMES: OnceLock<Vec<(Vec<u8>, FaceState)>> = OnceLock::new();
    FRAMES.get_or_init(|| (0..6).map(|k| render(&[], 100 + k)).collect())
}

#[test]
fn frames_without_a_face_lose_tracking_and_a_face_brings_it_back() {
    let (mut h, bus) = negotiated(&[]);
    let len = still_face()[0].0.len();
    let truth = FaceState::neutral(rig().blendshape_count());
    let mut rng = 0x2545_F491_4F6C_DD1Du64;
    let mut noise = || -> Vec<u8> {
        (0..len)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                (rng >> 56) as u8
            })
            .collect()
    };
    let mut feed: Vec<(&str, Vec<u8>)> = vec![];
    feed.extend(still_face()[..3].iter().map(|f| ("face", f.0.clone())));
    feed.extend((0..5).map(|_| ("black", vec![0u8; len])));
    feed.extend((0..5).map(|_| ("noise", noise())));
    feed.extend(still_face().iter().map(|f| ("face again", f.0.clone())));
    let mut got = vec![];
    for (i, (what, pixels)) in feed.into_iter().enumerate() {
        h.push(frame_buffer(&(pixels, truth.clone()), i as u64))
            .unwrap();
        let (_, rec) = pull_record(&mut h);
        println!(
            "{i} {what}: tracking {} confidence {:.3}",
            rec.tracking, rec.confidence
        );
        got.push((what, rec.tracking, rec.confidence));
    }
    assert!(got[..3].iter().all(|g| g.1), "a face is tracked: {got:?}");
    // black and noise: lost within a few frames (the first, here) and never back
    let no_face = &got[3..13];
    let first_lost = no_face.iter().position(|g| !g.1).expect("tracking is lost");
    assert!(
        first_lost <= 2,
        "lost only at no-face frame {first_lost}: {got:?}"
    );
    assert!(
        no_face[first_lost..].iter().all(|g| !g.1 && g.2 < 0.15),
        "{got:?}"
    );
    // the face again: back by itself within a few frames (3 good frames in a row), and it
    // stays
    let again = &got[13..];
    let back = again.iter().position(|g| g.1).expect("tracking comes back");
    assert!(back <= 3, "back only at face frame {back}: {got:?}");
    assert!(again[back..].iter().all(|g| g.1), "{got:?}");
    assert!(errors(&bus).is_empty());
}

#[test]
fn timecode_take_labels_frames_by_timestamp_and_bad_takes_fail_the_start() {
    use ferncap_core::timecode::{Rate, Timecode};
    let dir = std::env::temp_dir();
    let take = dir.join(format!("ferncap-tc-take-{}.jsonl", std::process::id()));
    // A live take at 30 fps whose camera timecode jumps after its second state, with its
    // timestamps rounded to milliseconds (as Matroska stores them for the recording).
    let rate = Rate::new(30, 1).unwrap();
    let tc = |s: &str| Timecode::parse(s, rate).unwrap();
    let live: String = [
        (0u64, "09:00:00:00"),
        (1, "09:00:00:01"),
        (2, "14:30:00:10"),
    ]
    .iter()
    .map(|&(i, t)| {
        let mut r = StateRecord::new(
            i,
            Some(i * FRAME_NS),
            &fixture().model.blendshapes,
            &FaceState::neutral(fixture().model.blendshapes.len()),
            1.0,
            true,
        );
        r.timecode = Some(tc(t));
        r.to_line()
    })
    .collect();
    std::fs::write(&take, &live).unwrap();
    let path = take.to_str().unwrap();
    let (mut h, bus) = negotiated(&[("timecode-take", path), ("timecode-start", "10:00:00:00")]);
    let f = &frames()[0];
    let at_ms = |i: u64| {
        let mut b = frame_buffer(f, i);
        b.get_mut().unwrap().set_pts(gst::ClockTime::from_mseconds(
            (i * FRAME_NS).div_ceil(1_000_000),
        ));
        b
    };
    // frames 0–2 find their state; frame 4 has none (labelled from frame 2's, 2 frames on);
    // a frame's own meta still wins
    for i in [0, 1, 2, 4] {
        assert_eq!(h.push(at_ms(i)), Ok(gst::FlowSuccess::Ok));
    }
    let mut b = at_ms(5);
    let meta: gst_video::ValidVideoTimeCode = gst_video::VideoTimeCode::new(
        gst::Fraction::new(30, 1),
        None,
        gst_video::VideoTimeCodeFlags::empty(),
        1,
        2,
        3,
        4,
        0,
    )
    .try_into()
    .unwrap();
    gst_video::VideoTimeCodeMeta::add(b.get_mut().unwrap(), &meta);
    assert_eq!(h.push(b), Ok(gst::FlowSuccess::Ok));
    let tcs: Vec<String> = (0..5)
        .map(|_| pull_record(&mut h).1.timecode.unwrap().to_string())
        .collect();
    assert_eq!(
        tcs,
        [
            "09:00:00:00",
            "09:00:00:01",
            "14:30:00:10",
            "14:30:00:12",
            "01:02:03:04"
        ]
    );
    let warnings: Vec<String> = bus
        .iter()
        .filter_map(|m| match m.view() {
            gst::MessageView::Warning(w) => Some(w.error().to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("Frame 3"), "{warnings:?}");
    drop(h);

    // A take without timecodes, or a missing one, fails the start naming the file.
    let start_error = |value: &str| -> String {
        let (el, bus) = element(&[("timecode-take", value)]);
        assert!(el.set_state(gst::State::Paused).is_err());
        el.set_state(gst::State::Null).unwrap();
        errors(&bus).join("\n")
    };
    let bare = dir.join(format!("ferncap-tc-bare-{}.jsonl", std::process::id()));
    let no_tc: String = live
        .lines()
        .map(|l| {
            let mut r = StateRecord::from_line(l).unwrap();
            r.timecode = None;
            r.to_line()
        })
        .collect();
    std::fs::write(&bare, no_tc).unwrap();
    let e = start_error(bare.to_str().unwrap());
    assert!(
        e.contains("timecode-take") && e.contains("line 1") && e.contains("no timecode"),
        "{e}"
    );
    let e = start_error("/nonexistent/live.jsonl");
    assert!(e.contains("/nonexistent/live.jsonl"), "{e}");
    let _ = std::fs::remove_file(&take);
    let _ = std::fs::remove_file(&bare);
}

#[test]
fn the_cameras_property_tracks_with_another_camera_rig() {
    use ferncap_core::camera::Pose;
    use glam::{Quat, Vec3};
    let fx = fixture();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let write = |name: &str, cams: &CameraRig| {
        let p = dir.join(name);
        std::fs::write(&p, cams.to_json()).unwrap();
        p.to_str().unwrap().to_string()
    };
    let same = write("fernregress-same-cameras.json", &fx.model.cameras);
    let mut turned = fx.model.cameras.clone();
    turned.cameras[1].pose = Pose::from_quat(Quat::from_rotation_y(1f32.to_radians()), Vec3::ZERO)
        .compose(&turned.cameras[1].pose);
    let turned = write("fernregress-turned-cameras.json", &turned);
    let mut mono = fx.model.cameras.clone();
    mono.cameras.truncate(1);
    let mono = write("fernregress-mono-cameras.json", &mono);

    let track = |props: &[(&str, &str)]| -> StateRecord {
        let (mut h, bus) = negotiated(props);
        h.push(frame_buffer(&frames()[1], 0)).unwrap();
        let (_, rec) = pull_record(&mut h);
        assert!(errors(&bus).is_empty());
        rec
    };
    let diff = |a: &StateRecord, b: &StateRecord| {
        a.weights
            .iter()
            .zip(&b.weights)
            .map(|((_, x), (_, y))| (x - y).abs())
            .fold(0.0, f32::max)
    };
    let own = track(&[]);
    assert!(diff(&own, &track(&[("cameras", &same)])) < 1e-6);
    assert!(diff(&own, &track(&[("cameras", &turned)])) > 1e-4);

    let refused = |cameras: &str| -> String {
        let (el, bus) = element(&[("cameras", cameras)]);
        assert_eq!(
            el.property::<Option<String>>("cameras").as_deref(),
            Some(cameras)
        );
        assert!(el.set_state(gst::State::Paused).is_err());
        el.set_state(gst::State::Null).unwrap();
        let errs = errors(&bus);
        assert_eq!(errs.len(), 1, "{errs:?}");
        errs[0].clone()
    };
    let e = refused(&mono);
    assert!(e.contains("views 1280×720, but the model"), "{e}");
    let e = refused("helmet-wide");
    assert!(e.contains("a preset"), "{e}");
    let e = refused("/no/such/cameras.json");
    assert!(
        e.contains("/no/such/cameras.json") && e.contains("no such file"),
        "{e}"
    );
}
