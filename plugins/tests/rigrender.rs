//! rigrender in real pipelines: `rigrender … ! fakesink`, with a probe recording every event
//! and buffer that reaches the sink, in order.

use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::{Design, DesignKind, render_training_set};
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::regress::ShakeRange;
use ferncap_core::render::RenderSettings;
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use gst::prelude::*;
use gstferncap::common::{self, RigInfo};

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

/// The default actor, loaded once.
fn rig() -> &'static Rig {
    static RIG: std::sync::OnceLock<Rig> = std::sync::OnceLock::new();
    RIG.get_or_init(|| Rig::load("default").unwrap())
}

/// What reached the sink, in order.
#[derive(Debug)]
enum Item {
    Event(gst::Event),
    Buffer(gst::Buffer),
}

struct Run {
    items: Vec<Item>,
    caps: Option<gst::Caps>,
    eos: bool,
    /// The first error message on the bus: (message, debug).
    error: Option<(String, String)>,
    wall: Duration,
}

impl Run {
    fn buffers(&self) -> Vec<&gst::Buffer> {
        self.items
            .iter()
            .filter_map(|i| match i {
                Item::Buffer(b) => Some(b),
                Item::Event(_) => None,
            })
            .collect()
    }

    fn truths(&self) -> Vec<StateRecord> {
        self.buffers()
            .iter()
            .enumerate()
            .map(|(i, b)| {
                common::truth(b)
                    .unwrap_or_else(|| panic!("buffer {i} has no truth meta"))
                    .unwrap()
            })
            .collect()
    }

    fn caps_field<T: for<'a> gst::glib::value::FromValue<'a> + 'static>(&self, f: &str) -> T {
        self.caps
            .as_ref()
            .expect("caps")
            .structure(0)
            .unwrap()
            .get::<T>(f)
            .unwrap()
    }

    fn data(&self, i: usize) -> Vec<u8> {
        self.buffers()[i]
            .map_readable()
            .unwrap()
            .as_slice()
            .to_vec()
    }

    fn ok(self) -> Self {
        if let Some((m, d)) = &self.error {
            panic!("pipeline error: {m} ({d})");
        }
        assert!(self.eos, "no EOS");
        self
    }
}

/// Runs `rigrender {props} ! fakesink` to EOS or error.
fn run_with(props: &str, sink: &str) -> Run {
    init();
    let pipeline = gst::parse::launch(&format!("rigrender name=src {props} ! {sink} name=sink"))
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let items = Arc::new(Mutex::new(Vec::new()));
    let sinkpad = pipeline
        .by_name("sink")
        .unwrap()
        .static_pad("sink")
        .unwrap();
    {
        let items = items.clone();
        sinkpad.add_probe(
            gst::PadProbeType::BUFFER | gst::PadProbeType::EVENT_DOWNSTREAM,
            move |_, info| {
                match &info.data {
                    Some(gst::PadProbeData::Buffer(b)) => {
                        items.lock().unwrap().push(Item::Buffer(b.clone()))
                    }
                    Some(gst::PadProbeData::Event(e)) => {
                        items.lock().unwrap().push(Item::Event(e.clone()))
                    }
                    _ => {}
                }
                gst::PadProbeReturn::Ok
            },
        );
    }
    let t0 = Instant::now();
    let bus = pipeline.bus().unwrap();
    let _ = pipeline.set_state(gst::State::Playing);
    let mut eos = false;
    let mut error = None;
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(120)) {
        match msg.view() {
            gst::MessageView::Eos(_) => {
                eos = true;
                break;
            }
            gst::MessageView::Error(e) => {
                error = Some((
                    e.error().to_string(),
                    e.debug().map(|d| d.to_string()).unwrap_or_default(),
                ));
                break;
            }
            _ => {}
        }
    }
    let wall = t0.elapsed();
    let caps = sinkpad.current_caps();
    pipeline.set_state(gst::State::Null).unwrap();
    let items = std::mem::take(&mut *items.lock().unwrap());
    Run {
        items,
        caps,
        eos,
        error,
        wall,
    }
}

fn run(props: &str) -> Run {
    run_with(props, "fakesink sync=false")
}

/// The version GStreamer records for the plugin is the one `ferncap` compares an installed
/// plugin's with.
#[test]
fn the_registered_version_is_plugin_version() {
    init();
    let p = gst::Registry::get().find_plugin("ferncap").unwrap();
    assert_eq!(p.version(), gstferncap::PLUGIN_VERSION);
}

#[test]
fn caps_describe_the_stacked_views() {
    for (cams, views) in [("mono-front", 1), ("helmet-wide", 2)] {
        let r = run(&format!("cameras={cams} weights=jawOpen=0.5 num-buffers=1")).ok();
        assert_eq!(r.caps_field::<String>("format"), "GRAY8");
        assert_eq!(r.caps_field::<i32>("width"), 1280, "{cams}");
        assert_eq!(r.caps_field::<i32>("height"), 720 * views, "{cams}");
        assert_eq!(r.caps_field::<i32>(common::VIEWS_FIELD), views, "{cams}");
        assert_eq!(
            r.caps_field::<gst::Fraction>("framerate"),
            gst::Fraction::new(60, 1)
        );
        assert_eq!(r.buffers().len(), 1);
        assert_eq!(r.buffers()[0].size(), 1280 * 720 * views as usize);
    }
    let r = run("cameras=mono-front weights=jawOpen=0.5 num-buffers=2 framerate=25/1").ok();
    assert_eq!(
        r.caps_field::<gst::Fraction>("framerate"),
        gst::Fraction::new(25, 1)
    );
    let b = r.buffers();
    assert_eq!(b[1].pts(), Some(gst::ClockTime::from_mseconds(40)));
    assert_eq!(b[1].duration(), Some(gst::ClockTime::from_mseconds(40)));
}

/// Fraction of pixels that differ from the frame's corner (background) by more than 24.
fn face_fraction(img: &[u8]) -> f64 {
    let bg = img[0] as i32;
    img.iter().filter(|&&v| (v as i32 - bg).abs() > 24).count() as f64 / img.len() as f64
}

#[test]
fn weights_mode_renders_the_pose_with_its_truth() {
    let open = run("cameras=mono-front weights=jawOpen=1.0,eyeBlink_L=0.5 num-buffers=3").ok();
    let neutral = run("cameras=mono-front weights=neutral num-buffers=1").ok();
    let again = run("cameras=mono-front weights=neutral num-buffers=1").ok();
    assert_eq!(open.buffers().len(), 3, "runs until num-buffers");

    // The face covers part of the view, not all of it; the background is dim and flat.
    let img = neutral.data(0);
    let f = face_fraction(&img);
    assert!((0.05..0.9).contains(&f), "face covers {f:.3} of the view");
    assert!(img[0] < 70, "background {}", img[0]);
    // Deterministic; and another pose is another image.
    assert_eq!(img, again.data(0));
    let other = open.data(0);
    let differing = img
        .iter()
        .zip(&other)
        .filter(|(a, b)| (**a as i32 - **b as i32).abs() > 10)
        .count();
    assert!(differing > 2000, "jawOpen changes only {differing} pixels");

    // Every buffer carries the requested weights, its index and its PTS.
    let names = rig().blendshape_names();
    for (i, rec) in open.truths().iter().enumerate() {
        assert_eq!(rec.frame, i as u64);
        assert_eq!(rec.names(), names);
        assert_eq!(rec.pts_ns, open.buffers()[i].pts().map(|t| t.nseconds()));
        for (n, v) in &rec.weights {
            let want = match n.as_str() {
                "jawOpen" => 1.0,
                "eyeBlink_L" => 0.5,
                _ => 0.0,
            };
            assert_eq!(*v, want, "{n}");
        }
        assert_eq!(rec.rotation, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(rec.translation_mm, [0.0; 3]);
        assert_eq!((rec.confidence, rec.tracking), (1.0, true));
    }
    assert!(neutral.truths()[0].weights.iter().all(|(_, v)| *v == 0.0));
}

fn assert_state_eq(got: &FaceState, want: &FaceState, what: &str) {
    assert_eq!(got.weights.len(), want.weights.len(), "{what}");
    for (a, b) in got.weights.iter().zip(&want.weights) {
        assert!((a - b).abs() < 1e-6, "{what}: weights {a} vs {b}");
    }
    assert!(
        got.rotation.dot(want.rotation).abs() > 1.0 - 1e-6,
        "{what}: rotation {:?} vs {:?}",
        got.rotation,
        want.rotation
    );
    assert!(
        (got.translation - want.translation).length() < 1e-4,
        "{what}: translation {:?} vs {:?}",
        got.translation,
        want.translation
    );
}

/// `design`'s training set through `cams`, as `ferncap train --direct` renders it (level 0).
fn training_set(design: &Design, cams: &CameraRig) -> ferncap_core::dataset::design::TrainingSet {
    render_training_set(
        rig(),
        cams,
        design,
        &RenderSettings::default(),
        ferncap_core::imgproc::Sampling::level(0),
        &|_, _| {},
    )
    .unwrap()
}

/// Asserts that `r`'s first frames are `set`'s images, pixel for pixel.
fn assert_frames_are(r: &Run, set: &ferncap_core::dataset::design::TrainingSet, what: &str) {
    for (i, img) in set.images.iter().enumerate() {
        assert!(r.data(i) == img.data, "pair {i} differs from {what}");
    }
}

#[test]
fn design_mode_emits_every_pair_then_eos() {
    let r = run("design=basic viewpoints=4 cameras=mono-front").ok();
    let rig = rig();
    let cams = CameraRig::load("mono-front", rig.face_center()).unwrap();
    let mut design = Design::new(DesignKind::Basic);
    design.viewpoints = 4;
    let pairs = design.pairs(rig, &cams).unwrap();
    // the neutral, each of 37 blendshapes at 1 and at 0.5 (the default steps), 4 viewpoints
    assert_eq!(pairs.len(), 1 + 2 * 37 + 4);
    // The pairs, then the held-out validation renders (flagged), for ferntrain's observability.
    let validation = ferncap_core::regress::observe::validation_states(
        rig.blendshape_names().len(),
        &design,
        cams.depth_axis(),
    );
    assert_eq!(r.buffers().len(), pairs.len() + validation.len());
    for (i, b) in r.buffers().iter().enumerate() {
        let flags = common::truth_flags(b);
        assert_eq!(flags.validation, i >= pairs.len(), "frame {i}");
        assert_eq!(
            flags.drawn_light,
            pairs.get(i).is_some_and(|p| p.1 != 0),
            "frame {i}"
        );
    }
    let names = rig.blendshape_names();
    for (i, (rec, (want, _))) in r.truths().iter().zip(&pairs).enumerate() {
        assert_eq!(rec.frame, i as u64);
        assert_state_eq(&rec.state(&names).unwrap(), want, &format!("pair {i}"));
        let b = r.buffers()[i];
        assert_eq!(b.offset(), i as u64);
        assert_eq!(b.offset_end(), i as u64 + 1);
        assert_eq!(
            b.pts(),
            Some(gst::ClockTime::from_nseconds(i as u64 * 1_000_000_000 / 60))
        );
    }
    // The very frames `ferncap train` renders for this design: same pairs, lights and noise.
    assert_frames_are(&r, &training_set(&design, &cams), "render_training_set");
    // The viewpoint pairs are shaken: not at the identity.
    assert!(r.truths()[76].translation_mm != [0.0; 3]);
    // EOS is the last thing the sink saw.
    assert!(matches!(r.items.last(), Some(Item::Event(e)) if e.type_() == gst::EventType::Eos));
}

#[test]
fn varied_design_renders_what_ferncap_train_renders() {
    let plain = run("design=basic viewpoints=2 validation=false cameras=mono-front").ok();
    let r = run("design=basic viewpoints=2 validation=false variation=1 cameras=mono-front").ok();
    let rig = rig();
    let cams = CameraRig::load("mono-front", rig.face_center()).unwrap();
    let mut design = Design::new(DesignKind::Basic);
    design.viewpoints = 2;
    design.variation = 1.0;
    let set = training_set(&design, &cams);
    assert_eq!(r.buffers().len(), set.images.len());
    assert_frames_are(&r, &set, "render_training_set (varied)");
    let changed = (0..set.images.len())
        .filter(|&i| r.data(i) != plain.data(i))
        .count();
    // every pair's exposure, albedo and noise are drawn anew
    assert_eq!(changed, set.images.len(), "only {changed} pairs vary");
}

#[test]
fn lit_design_renders_each_expression_under_each_illumination() {
    let r = run("design=lit illuminations=2 viewpoints=0 validation=false cameras=mono-front").ok();
    // 75 expressions (the neutral, 37 blendshapes at 1 and at 0.5) under 2 illuminations
    assert_eq!(r.buffers().len(), 2 * 75);
    // Pair 0 and pair 75 are the neutral under two illuminations.
    let t = r.truths();
    assert_eq!(t[0].weights, t[75].weights);
    let (a, b) = (r.data(0), r.data(75));
    let differing = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert!(differing > a.len() / 20, "{differing} pixels differ");
}

/// The validation renders of a lit design: rigrender's (the element graph's) are
/// `render_validation_set`'s (`ferncap train --direct`'s), the stage-light half and the
/// drawn-light half alike, and the two halves differ.
#[test]
fn lit_validation_renders_are_what_ferncap_train_renders() {
    let r = run("design=lit illuminations=2 viewpoints=0 cameras=mono-front").ok();
    let rig = rig();
    let cams = CameraRig::load("mono-front", rig.face_center()).unwrap();
    let mut design = Design::new(DesignKind::Lit);
    design.illuminations = 2;
    design.viewpoints = 0;
    let val = ferncap_core::dataset::design::render_validation_set(
        rig,
        &cams,
        &design,
        &RenderSettings::default(),
        ferncap_core::imgproc::Sampling::level(0),
    )
    .unwrap();
    let first = r.buffers().len() - val.images.len();
    assert_eq!(first, 2 * 75, "the pairs, then the validation renders");
    for (v, img) in val.images.iter().enumerate() {
        assert!(
            r.data(first + v) == img.data,
            "validation render {v} differs"
        );
    }
    let n = val.images.len() / 2;
    assert_eq!(val.states[0], val.states[n]);
    assert!(
        val.images[0].data != val.images[n].data,
        "the same light twice"
    );
}

#[test]
fn lit_design_renders_its_first_block_under_the_stage_light() {
    let props = "design=lit illuminations=2 viewpoints=0 validation=false cameras=mono-front \
                 lights=overhead";
    let staged = run(&format!("{props} stage-light=dim")).ok();
    let plain = run(props).ok();
    let rig = rig();
    let cams = CameraRig::load("mono-front", rig.face_center()).unwrap();
    let mut design = Design::new(DesignKind::Lit);
    design.illuminations = 2;
    design.viewpoints = 0;
    design.light = "dim".into();
    design.light_pool = vec!["overhead".into()];
    let set = training_set(&design, &cams);
    assert_eq!(staged.buffers().len(), set.images.len());
    assert_frames_are(
        &staged,
        &set,
        "render_training_set with the stage light dim",
    );
    // the first block is lit by the stage light, the second by the pool as before
    assert!(
        staged.data(0) != plain.data(0),
        "the stage light changed nothing"
    );
    assert!(staged.data(75) == plain.data(75));
}

#[test]
fn performance_mode_renders_the_generated_performance() {
    let r = run("performance=seed=1 frames=10 cameras=mono-front").ok();
    let rig = rig();
    let cams = CameraRig::load("mono-front", rig.face_center()).unwrap();
    let names = rig.blendshape_names();
    let mut spec = PerformanceSpec::parse("seed=1").unwrap();
    spec.frames = 10;
    let perf = Performance::generate(
        &spec,
        &names,
        &Design::new(DesignKind::Basic),
        cams.depth_axis(),
    );
    assert_eq!(r.buffers().len(), 10);
    assert_eq!(
        r.caps_field::<gst::Fraction>("framerate"),
        gst::Fraction::new(60, 1)
    );
    let mut last = None;
    for (i, rec) in r.truths().iter().enumerate() {
        let pts = r.buffers()[i].pts().unwrap();
        assert!(last.is_none_or(|l| pts > l), "PTS increase");
        assert_eq!(pts.nseconds(), i as u64 * 1_000_000_000 / 60);
        last = Some(pts);
        assert_state_eq(
            &rec.state(&names).unwrap(),
            &perf.state(i),
            &format!("frame {i}"),
        );
    }

    // The same performance from a file, cut to 4 frames, plays the same states.
    let path = std::env::temp_dir().join(format!("rigrender-perf-{}.json", std::process::id()));
    std::fs::write(&path, perf.to_json()).unwrap();
    let f = run(&format!(
        "performance={} frames=4 cameras=mono-front",
        path.display()
    ))
    .ok();
    std::fs::remove_file(&path).ok();
    assert_eq!(f.buffers().len(), 4);
    for (i, rec) in f.truths().iter().enumerate() {
        assert_state_eq(&rec.state(&names).unwrap(), &perf.state(i), "from file");
    }
    assert_eq!(f.data(3), r.data(3), "same frame, same noise");
}

#[test]
fn the_rig_event_comes_before_the_first_buffer() {
    let r = run("design=basic viewpoints=2 rotation-deg=2.5").ok();
    let pos = |pred: &dyn Fn(&Item) -> bool| r.items.iter().position(pred);
    let rig_ev = pos(&|i| matches!(i, Item::Event(e) if RigInfo::from_event(e).is_some()))
        .expect("a ferncap-rig event");
    let segment =
        pos(&|i| matches!(i, Item::Event(e) if e.type_() == gst::EventType::Segment)).unwrap();
    let first_buffer = pos(&|i| matches!(i, Item::Buffer(_))).unwrap();
    assert!(segment < rig_ev && rig_ev < first_buffer, "{:?}", r.items);
    let Item::Event(ev) = &r.items[rig_ev] else {
        unreachable!()
    };
    assert!(ev.is_sticky());
    let info = RigInfo::from_event(ev).unwrap().unwrap();
    let rig = rig();
    assert_eq!(info.rig, "default");
    assert_eq!(info.blendshapes, rig.blendshape_names());
    assert_eq!(
        info.shake,
        ShakeRange {
            rotation_deg: 2.5,
            lateral_mm: 4.0,
            depth_mm: 8.0
        }
    );
    // 75 expressions (with the default steps) and 2 viewpoints, then 2 neutral and 2 per
    // blendshape validation renders.
    let validation = 2 + 2 * rig.blendshape_names().len() as u64;
    assert_eq!(info.frames, Some(75 + 2 + validation));
    assert_eq!(info.source, "design=basic");
    let cams = info.camera_rig().unwrap();
    assert_eq!(
        cams,
        CameraRig::load("helmet-wide", rig.face_center()).unwrap()
    );
    // Only one, and the design's shake is the event's.
    assert_eq!(
        r.items
            .iter()
            .filter(|i| matches!(i, Item::Event(e) if RigInfo::from_event(e).is_some()))
            .count(),
        1
    );
    let shaken = r.truths()[39].clone();
    let angle = glam::Quat::from_array(shaken.rotation).angle_between(glam::Quat::IDENTITY);
    assert!(angle.to_degrees() <= 2.5 * 3f32.sqrt() + 1e-3);

    // Weights mode announces num-buffers as its length.
    let w = run("cameras=mono-front weights=jawOpen=1 num-buffers=2").ok();
    let info = w
        .items
        .iter()
        .find_map(|i| match i {
            Item::Event(e) => RigInfo::from_event(e),
            _ => None,
        })
        .unwrap()
        .unwrap();
    assert_eq!(info.frames, Some(2));
    assert_eq!(info.source, "weights=jawOpen=1");
}

#[test]
fn bad_properties_are_errors_on_the_bus() {
    let cases = [
        ("", "needs one of design, performance or weights"),
        ("design=basic weights=jawOpen=1", "one thing at a time"),
        (
            "performance=seed=1 weights=jawOpen=1 design=lit",
            "one thing at a time",
        ),
        ("rig=/nonexistent/actor.glb weights=jawOpen=1", "actor.glb"),
        ("cameras=no-such-preset weights=jawOpen=1", "no-such-preset"),
        ("weights=notAShape=1", "notAShape"),
        ("weights=jawOpen=abc", "not a number"),
        ("weights=jawOpen", "not name=value"),
        ("design=bogus", "expected basic, lit or extended"),
        ("lights=no-such-light weights=jawOpen=1", "no-such-light"),
        ("design=basic lights=studio,flat", "only design=lit"),
        ("design=basic illuminations=3", "only the lit design"),
        ("design=basic steps=jawOpen", "name:steps"),
        (
            "design=basic stage-light=dim",
            "stage-light applies to design=lit",
        ),
        ("design=lit stage-light=dim,studio", "is not one light"),
        ("design=lit stage-light=nolight", "nolight"),
        ("design=basic steps=noShape:3", "noShape"),
        ("performance=seed=x", "neither a performance JSON file"),
        (
            "performance=/nonexistent/take.json",
            "neither a performance",
        ),
    ];
    for (props, want) in cases {
        let r = run(props);
        let (msg, debug) = r
            .error
            .as_ref()
            .unwrap_or_else(|| panic!("{props:?}: no error"));
        assert!(
            msg.contains(want),
            "{props:?}: error {msg:?} ({debug}) does not say {want:?}"
        );
        assert!(r.buffers().is_empty(), "{props:?}");
    }
}

#[test]
fn live_mode_paces_frames_on_the_clock() {
    init();
    let r = run_with(
        "is-live=true cameras=mono-front weights=jawOpen=0.3 framerate=10/1 num-buffers=4",
        "fakesink sync=true",
    )
    .ok();
    let b = r.buffers();
    assert_eq!(b.len(), 4);
    let step = gst::ClockTime::from_mseconds(100);
    let pts: Vec<_> = b.iter().map(|b| b.pts().unwrap()).collect();
    for w in pts.windows(2) {
        let d = w[1] - w[0];
        assert!(
            d >= step && d.nseconds() % step.nseconds() == 0,
            "PTS {pts:?} are not on the 100 ms grid"
        );
    }
    assert!(b.iter().all(|b| b.duration() == Some(step)));
    // Four frames at 10 fps take about 0.4 s: the source waited for the clock.
    assert!(r.wall >= Duration::from_millis(350), "{:?}", r.wall);

    // A live source reports one frame of latency.
    let pipeline = gst::parse::launch(
        "rigrender name=src is-live=true cameras=mono-front weights=jawOpen=0.3 \
         framerate=10/1 ! fakesink",
    )
    .unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let (res, _, _) = pipeline.state(gst::ClockTime::from_seconds(30));
    assert!(res.is_ok());
    let src = pipeline
        .downcast_ref::<gst::Bin>()
        .unwrap()
        .by_name("src")
        .unwrap();
    let mut q = gst::query::Latency::new();
    assert!(src.static_pad("src").unwrap().query(&mut q));
    let (live, min, _) = q.result();
    assert!(live);
    assert_eq!(min, step);
    pipeline.set_state(gst::State::Null).unwrap();
}

/// A one-camera rig 642 pixels wide: GRAY8 rows are then padded to 644 bytes.
fn odd_width_rig(path: &std::path::Path) -> CameraRig {
    let mut cams = CameraRig::load("mono-front", rig().face_center()).unwrap();
    cams.name = "odd".into();
    let k = &mut cams.cameras[0].intrinsics;
    k.width = 642;
    k.cx = 320.5;
    std::fs::write(path, cams.to_json()).unwrap();
    cams
}

#[test]
fn odd_widths_are_padded_to_the_gstreamer_stride() {
    let path = std::env::temp_dir().join(format!("rigrender-odd-{}.json", std::process::id()));
    let cams = odd_width_rig(&path);
    let r = run(&format!(
        "cameras={} weights=jawOpen=0.5 num-buffers=1",
        path.display()
    ))
    .ok();
    std::fs::remove_file(&path).ok();
    assert_eq!(r.caps_field::<i32>("width"), 642);
    let data = r.data(0);
    assert_eq!(data.len(), 644 * 720);

    // Each row holds the tightly rendered row.
    let rig = rig();
    let weights = rig.parse_weights("jawOpen=0.5").unwrap();
    let mesh = rig.deformed(&weights);
    let mut tight = vec![0u8; 642 * 720];
    ferncap_core::render::Renderer::new().render(
        rig,
        &mesh,
        &FaceState::neutral(weights.len()).pose(),
        &cams,
        &ferncap_core::render::Lighting::load("studio").unwrap(),
        &RenderSettings::default(),
        1u64.wrapping_mul(7919),
        &mut tight,
    );
    for (y, row) in tight.chunks(642).enumerate() {
        assert!(data[y * 644..y * 644 + 642] == *row, "row {y}");
    }
}
