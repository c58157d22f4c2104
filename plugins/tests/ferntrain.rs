//! ferntrain: a real `rigrender ! ferntrain` training graph, and bad input under
//! gst_check::Harness.

use std::path::PathBuf;
use std::sync::Once;

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::augment::Augmentation;
use ferncap_core::dataset::design::{Design, DesignKind, render_training_set};
use ferncap_core::regress::train::train;
use ferncap_core::regress::{Selection, ShakeRange, Split, TrainSettings, model_file};
use ferncap_core::render::RenderSettings;
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use gst::prelude::*;
use gst_check::Harness;
use gstferncap::common::{self, TrainDoneInfo, TrainProgressInfo};

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ferntrain-{}-{name}", std::process::id()))
}

#[test]
fn a_rendered_design_trains_a_model() {
    init();
    let location = temp("e2e.ferns");
    let pipeline = gst::parse::launch(&format!(
        "rigrender design=basic viewpoints=4 ! ferntrain name=train location={} stages=2 \
         ferns=10 points=200 selection=foreshortening split=random noise-shapes=4 \
         noise-max=0.2 beta-balance=0.5 eye-fraction=0.2 motion-fraction=0.4 intensity=log",
        location.display()
    ))
    .unwrap()
    .downcast::<gst::Pipeline>()
    .unwrap();
    let bus = pipeline.bus().unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let mut progress = Vec::new();
    let mut done = None;
    let mut eos = false;
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(300)) {
        match msg.view() {
            gst::MessageView::Element(e) => {
                let s = e.structure().unwrap();
                if let Some(p) = TrainProgressInfo::from_structure(s) {
                    assert!(done.is_none(), "progress after done");
                    progress.push(p);
                } else if let Some(d) = TrainDoneInfo::from_structure(s) {
                    done = Some(d);
                }
            }
            gst::MessageView::Eos(_) => {
                eos = true;
                break;
            }
            gst::MessageView::Error(e) => panic!("{} ({:?})", e.error(), e.debug()),
            _ => {}
        }
    }
    let trainer = pipeline.by_name("train").unwrap();
    // 79 training pairs (the neutral, 37 blendshapes at 1 and at 0.5, 4 viewpoints), then the
    // held-out validation renders: two neutral faces and every blendshape at two weights.
    let blendshapes = Rig::load("default").unwrap().blendshape_names().len() as u64;
    assert_eq!(trainer.property::<u64>("frames"), 79 + 2 + 2 * blendshapes);
    pipeline.set_state(gst::State::Null).unwrap();
    assert!(eos, "no EOS");

    // Progress: from 0 to 1, in order, in range, ending once at 1.
    assert!(!progress.is_empty());
    assert_eq!(progress[0].fraction, 0.0);
    assert_eq!(progress.last().unwrap().fraction, 1.0);
    assert_eq!(progress.iter().filter(|p| p.fraction >= 1.0).count(), 1);
    for w in progress.windows(2) {
        assert!(w[1].fraction >= w[0].fraction, "{progress:?}");
    }
    for p in &progress {
        assert_eq!((p.stages, p.ferns), (2, 10));
        assert!(p.stage < p.stages && p.fern <= p.ferns, "{p:?}");
    }
    let done = done.expect("a ferntrain-done message");
    assert_eq!(done.location, location.display().to_string());
    assert_eq!(done.pairs, 79);
    assert!(done.samples > done.pairs);
    assert!(done.seconds > 0.0 && done.error_mm.is_finite());

    let model = model_file::load(&location).unwrap();
    std::fs::remove_file(&location).ok();
    let rig = Rig::load("default").unwrap();
    assert_eq!(model.cameras.len(), 2);
    assert_eq!(model.cameras.name, "helmet-wide");
    assert_eq!(model.blendshapes, rig.blendshape_names());
    assert_eq!(model.rig_source, "default");
    assert_eq!(model.stages.len(), 2);
    assert_eq!(model.settings.ferns, 10);
    assert_eq!(model.settings.points, 200);
    assert_eq!(model.report.pairs, 79);
    // Observability was measured on the validation renders, one entry per blendshape.
    assert_eq!(model.observability.len(), model.blendshapes.len());
    assert!(model.observability.iter().all(|o| o.pearson.is_finite()));
    assert_eq!(model.report.samples as u64, done.samples);
    let shake = ShakeRange {
        rotation_deg: 3.0,
        lateral_mm: 4.0,
        depth_mm: 8.0,
    };
    assert_eq!(model.shake, shake);

    // The graph trains exactly the model `ferncap train` trains: same pairs, same settings.
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let mut design = Design::new(DesignKind::Basic);
    design.viewpoints = 4;
    let settings = TrainSettings {
        stages: 2,
        ferns: 10,
        points: 200,
        selection: Selection::Foreshortening,
        split: Split::Random,
        beta_balance: 0.5,
        eye_fraction: 0.2,
        motion_fraction: 0.4,
        intensity: ferncap_core::imgproc::Intensity::Log,
        augmentation: Augmentation {
            noise_shapes: 4,
            noise_max: 0.2,
            ..Augmentation::DEFAULT
        },
        ..TrainSettings::default()
    };
    assert_eq!(
        model.settings, settings,
        "every property reaches the settings"
    );
    let set = render_training_set(
        &rig,
        &cams,
        &design,
        &RenderSettings::default(),
        settings.sampling(),
        &|_, _| {},
    )
    .unwrap();
    let direct = train(&rig, &cams, &set, &settings, shake, &|_| {}).unwrap();
    // Equal up to float rounding: the truth meta's record → state renormalises each rotation.
    assert_eq!(direct.cameras, model.cameras);
    assert_eq!(direct.report.samples, model.report.samples);
    let (a, b) = (&direct.report.stage_error_mm, &model.report.stage_error_mm);
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4),
        "stage errors {a:?} vs {b:?}"
    );
    for (sa, sb) in direct.stages.iter().zip(&model.stages) {
        assert_eq!(sa.pos0, sb.pos0, "same sample points");
        let picks = |s: &ferncap_core::regress::Stage| -> Vec<(u16, u16, u8)> {
            s.features.iter().map(|f| (f.u, f.s, f.cams)).collect()
        };
        assert_eq!(picks(sa), picks(sb), "same features");
    }
}

/// A harnessed ferntrain with `props`, started, with the caps `caps`.
struct Sink {
    h: Harness,
    bus: gst::Bus,
}

impl Sink {
    fn new(props: &[(&str, &str)], caps: &str) -> Sink {
        init();
        // Configured before the harness starts it (it would not start without location).
        let el = gst::ElementFactory::make("ferntrain").build().unwrap();
        let bus = gst::Bus::new();
        el.set_bus(Some(&bus));
        for (k, v) in props {
            el.set_property_from_str(k, v);
        }
        let mut h = Harness::with_element(&el, Some("sink"), None);
        assert!(h.push_event(gst::event::StreamStart::new("ferntrain-test")));
        h.set_src_caps_str(caps);
        Sink { h, bus }
    }

    /// The first error's message and debug text.
    fn error(&self) -> String {
        let msg = self
            .bus
            .iter()
            .find(|m| m.type_() == gst::MessageType::Error)
            .expect("an error message");
        let gst::MessageView::Error(e) = msg.view() else {
            unreachable!()
        };
        format!("{} | {}", e.error(), e.debug().unwrap_or_default())
    }
}

const MONO_CAPS: &str = "video/x-raw,format=GRAY8,width=1280,height=720,framerate=60/1";

fn frame(len: usize, truth: bool) -> gst::Buffer {
    let mut b = gst::Buffer::from_mut_slice(vec![40u8; len]);
    if truth {
        let names = Rig::load("default").unwrap().blendshape_names();
        let rec = StateRecord::new(0, None, &names, &FaceState::neutral(names.len()), 1.0, true);
        common::set_truth(b.get_mut().unwrap(), &rec).unwrap();
    }
    b
}

fn fallback(location: &std::path::Path) -> Vec<(&'static str, String)> {
    vec![
        ("location", location.display().to_string()),
        ("rig", "default".into()),
        ("cameras", "mono-front".into()),
    ]
}

fn props<'a>(v: &'a [(&'static str, String)]) -> Vec<(&'static str, &'a str)> {
    v.iter().map(|(k, v)| (*k, v.as_str())).collect()
}

#[test]
fn a_frame_without_truth_is_an_element_error() {
    let location = temp("notruth.ferns");
    let p = fallback(&location);
    let mut s = Sink::new(&props(&p), MONO_CAPS);
    assert_eq!(
        s.h.push(frame(1280 * 720, false)),
        Err(gst::FlowError::Error)
    );
    let err = s.error();
    assert!(
        err.contains(
            "frame 0 has no ground-truth meta: ferntrain needs frames from rigrender or \
             another source of true states"
        ),
        "{err}"
    );
    assert!(!location.exists());
}

#[test]
fn frames_that_do_not_fit_the_camera_rig_are_errors() {
    let location = temp("size.ferns");
    let p = fallback(&location);
    let mut s = Sink::new(
        &props(&p),
        "video/x-raw,format=GRAY8,width=640,height=360,framerate=60/1",
    );
    assert_eq!(s.h.push(frame(640 * 360, true)), Err(gst::FlowError::Error));
    let err = s.error();
    assert!(
        err.contains("640×360") && err.contains("1280×720") && err.contains("mono-front"),
        "{err}"
    );

    // Right size, but the caps count other views than the camera rig has.
    let mut s = Sink::new(
        &props(&p),
        "video/x-raw,format=GRAY8,width=1280,height=720,framerate=60/1,ferncap-views=3",
    );
    assert_eq!(
        s.h.push(frame(1280 * 720, true)),
        Err(gst::FlowError::Error)
    );
    let err = s.error();
    assert!(
        err.contains("3 views") && err.contains("1 cameras"),
        "{err}"
    );

    // A truth for another rig does not fit.
    let mut s = Sink::new(&props(&p), MONO_CAPS);
    let mut b = gst::Buffer::from_mut_slice(vec![0u8; 1280 * 720]);
    let rec = StateRecord::new(
        0,
        None,
        &["someOtherShape".to_string()],
        &FaceState::neutral(1),
        1.0,
        true,
    );
    common::set_truth(b.get_mut().unwrap(), &rec).unwrap();
    assert_eq!(s.h.push(b), Err(gst::FlowError::Error));
    let err = s.error();
    assert!(err.contains("does not fit the rig"), "{err}");
}

#[test]
fn eos_without_frames_is_an_error() {
    let location = temp("empty.ferns");
    let p = fallback(&location);
    let mut s = Sink::new(&props(&p), MONO_CAPS);
    assert!(!s.h.push_event(gst::event::Eos::new()));
    let err = s.error();
    assert!(err.contains("EOS before any frame"), "{err}");
    assert!(!location.exists());
}

#[test]
fn frames_without_any_rig_information_are_an_error() {
    let location = temp("norig.ferns");
    let loc = location.display().to_string();
    let mut s = Sink::new(&[("location", &loc)], MONO_CAPS);
    assert_eq!(
        s.h.push(frame(1280 * 720, true)),
        Err(gst::FlowError::Error)
    );
    let err = s.error();
    assert!(
        err.contains("no ferncap-rig event") && err.contains("rig and cameras properties are"),
        "{err}"
    );
    // Half the fallback is not enough either, and the message names what is missing.
    let mut s = Sink::new(&[("location", &loc), ("cameras", "mono-front")], MONO_CAPS);
    assert_eq!(
        s.h.push(frame(1280 * 720, true)),
        Err(gst::FlowError::Error)
    );
    let err = s.error();
    assert!(err.contains("the rig property is not set"), "{err}");
}

#[test]
fn bad_settings_fail_at_start() {
    init();
    let start_error = |props: &[(&str, &str)]| -> String {
        let el = gst::ElementFactory::make("ferntrain").build().unwrap();
        let bus = gst::Bus::new();
        el.set_bus(Some(&bus));
        for (k, v) in props {
            el.set_property_from_str(k, v);
        }
        assert!(el.set_state(gst::State::Paused).is_err());
        let msg = bus
            .iter()
            .find(|m| m.type_() == gst::MessageType::Error)
            .expect("an error message");
        let gst::MessageView::Error(e) = msg.view() else {
            unreachable!()
        };
        el.set_state(gst::State::Null).unwrap();
        e.error().to_string()
    };
    assert!(start_error(&[]).contains("needs location"));
    let err = start_error(&[("location", "/nonexistent-dir/x.ferns")]);
    assert!(err.contains("/nonexistent-dir"), "{err}");
    let loc = temp("settings.ferns").display().to_string();
    let err = start_error(&[("location", &loc), ("me", "0"), ("mr", "0"), ("mt", "0")]);
    assert!(err.contains("no samples"), "{err}");
}

#[test]
fn properties_have_the_paper_defaults() {
    init();
    let el = gst::ElementFactory::make("ferntrain").build().unwrap();
    assert_eq!(el.property::<u32>("stages"), 7);
    assert_eq!(el.property::<u32>("ferns"), 200);
    assert_eq!(el.property::<u32>("depth"), 5);
    assert_eq!(el.property::<u32>("points"), 1200);
    // not the paper's: ferncap samples at level 1, smoothed at radius 2 (README, "Sampling
    // level")
    assert_eq!(el.property::<u32>("level"), 1);
    assert_eq!(el.property::<u32>("smoothing"), 2);
    assert_eq!(el.property::<u32>("me"), 20);
    assert_eq!(el.property::<u32>("mr"), 2);
    assert_eq!(el.property::<u32>("mt"), 2);
    assert_eq!(el.property::<f64>("sr"), 1.0);
    assert_eq!(el.property::<f64>("st"), 1.5);
    assert_eq!(el.property::<u64>("seed"), 1);
    assert!(
        !el.property::<bool>("sync"),
        "trains as fast as frames come"
    );
    let nick = |el: &gst::Element, name: &str| {
        let v = el.property_value(name);
        gst::glib::EnumValue::from_value(&v).map(|(_, e)| e.nick().to_string())
    };
    for (name, default, other) in [
        ("features", "multiview", "stacked"),
        ("selection", "multiple", "foreshortening"),
        ("split", "correlated", "random"),
    ] {
        assert_eq!(nick(&el, name).as_deref(), Some(default), "{name}");
        el.set_property_from_str(name, other);
        assert_eq!(nick(&el, name).as_deref(), Some(other), "{name}");
    }
    for p in el.list_properties() {
        if p.owner_type() == el.type_() {
            assert!(
                p.blurb().is_some_and(|b| b.len() > 20),
                "{} has no description",
                p.name()
            );
        }
    }
}

#[test]
fn padded_rows_are_collected() {
    init();
    let rig = Rig::load("default").unwrap();
    let mut cams = ferncap_core::camera::CameraRig::load("mono-front", rig.face_center()).unwrap();
    cams.cameras[0].intrinsics.width = 642;
    cams.cameras[0].intrinsics.cx = 320.5;
    let json = temp("odd.json");
    std::fs::write(&json, cams.to_json()).unwrap();
    let location = temp("odd.ferns");
    let (loc, js) = (location.display().to_string(), json.display().to_string());
    let mut s = Sink::new(
        &[("location", &loc), ("rig", "default"), ("cameras", &js)],
        "video/x-raw,format=GRAY8,width=642,height=720,framerate=60/1",
    );
    assert_eq!(s.h.push(frame(644 * 720, true)), Ok(gst::FlowSuccess::Ok));
    assert_eq!(s.h.element().unwrap().property::<u64>("frames"), 1);
    // Tightly packed frames of that width are too short for GRAY8 caps.
    assert_eq!(s.h.push(frame(642 * 720, true)), Err(gst::FlowError::Error));
    std::fs::remove_file(&json).ok();
    let err = s.error();
    assert!(err.contains("frame 1 has 462240 bytes"), "{err}");
}
