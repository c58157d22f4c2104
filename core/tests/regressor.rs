//! End-to-end regressor tests on the built-in default actor: training, the model file, the
//! fast runtime against the reference cascade, and tracking accuracy against the rest pose.

use std::sync::{Arc, OnceLock};

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::Design;
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::eval::evaluate;
use ferncap_core::filter::FilterSettings;
use ferncap_core::imgproc::Views;
use ferncap_core::regress::cascade::{Compiled, Scratch, run};
use ferncap_core::regress::runtime::FastModel;
use ferncap_core::regress::{Model, TrainSettings, model_file};
use ferncap_core::render::{Lighting, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::state::FaceState;
use ferncap_core::test_support::{basic_design, train_small};
use ferncap_core::track::TrackSettings;

fn rig() -> &'static Rig {
    static RIG: OnceLock<Rig> = OnceLock::new();
    RIG.get_or_init(Rig::default_actor)
}

fn small_design() -> Design {
    basic_design(24)
}

fn small_settings() -> TrainSettings {
    TrainSettings {
        stages: 5,
        ferns: 60,
        points: 500,
        ..TrainSettings::default()
    }
}

/// A small stereo model of the default actor, trained once for all tests.
fn model() -> Arc<Model> {
    static MODEL: OnceLock<Arc<Model>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let rig = rig();
            let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
            let d = small_design();
            let s = small_settings();
            Arc::new(train_small(rig, &cams, &d, &s).unwrap().1)
        })
        .clone()
}

#[test]
fn training_reduces_the_error_every_stage_and_counts_match() {
    let m = model();
    let e = &m.report.stage_error_mm;
    assert_eq!(e.len(), m.settings.stages + 1);
    assert!(
        e.windows(2).all(|w| w[1] < w[0]),
        "training error must fall every stage: {e:?}"
    );
    assert!(e.last().unwrap() < &(0.5 * e[0]));
    // M = (me + 6 mr + 6 mt) · N with the paper's me = 20, mr = mt = 2
    assert_eq!(m.report.samples, (20 + 12 + 12) * m.report.pairs);
    // the neutral, every blendshape at 1 and at 0.5 (the default steps), 24 viewpoints
    assert_eq!(m.report.pairs, 2 * rig().blendshape_count() + 1 + 24);
}

#[test]
fn model_file_round_trip_and_rejection() {
    let m = model();
    let bytes = model_file::to_bytes(&m).unwrap();
    let back = model_file::from_bytes(&bytes, "t").unwrap();
    assert_eq!(*m, back);
    // truncated
    for cut in [0, 5, 20, bytes.len() / 2, bytes.len() - 1] {
        let e = model_file::from_bytes(&bytes[..cut], "t")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("truncated") || e.contains("not a ferncap model"),
            "{cut}: {e}"
        );
    }
    // corrupt payload
    let mut c = bytes.clone();
    let k = c.len() / 3;
    c[k] ^= 0xff;
    assert!(
        model_file::from_bytes(&c, "t")
            .unwrap_err()
            .to_string()
            .contains("corrupt")
    );
    // foreign file
    assert!(
        model_file::from_bytes(b"PK\x03\x04 this is a zip file, not a model", "t")
            .unwrap_err()
            .to_string()
            .contains("not a ferncap model")
    );
    // newer version
    let mut n = bytes.clone();
    n[8..12].copy_from_slice(&99u32.to_le_bytes());
    assert!(
        model_file::from_bytes(&n, "t")
            .unwrap_err()
            .to_string()
            .contains("newer")
    );
    // older version (format 1, before the selection and split rules were stored)
    let mut o = bytes.clone();
    o[8..12].copy_from_slice(&1u32.to_le_bytes());
    let e = model_file::from_bytes(&o, "t").unwrap_err().to_string();
    assert!(e.contains("older") && e.contains("retrain"), "{e}");
    // save and load through a file
    let p = std::env::temp_dir().join(format!("ferncap-test-{}.ferns", std::process::id()));
    model_file::save(&m, &p).unwrap();
    assert_eq!(model_file::load(&p).unwrap(), *m);
    std::fs::remove_file(&p).ok();
}

#[test]
fn fast_runtime_matches_the_reference_cascade() {
    let m = model();
    let rig = rig();
    let cams = &m.cameras;
    let (w, h) = cams.view_size();
    let mut frame = vec![0u8; (w * h) as usize * cams.len()];
    let mut truth = FaceState::neutral(rig.blendshape_count());
    truth.weights[rig.blendshape_index("jawOpen").unwrap()] = 0.5;
    truth.translation.x = 1.0;
    let mesh = rig.deformed(&truth.weights);
    let mut r = ferncap_core::render::Renderer::new();
    r.render(
        rig,
        &mesh,
        &truth.pose(),
        cams,
        &Lighting::load("studio").unwrap(),
        &RenderSettings::default(),
        3,
        &mut frame,
    );
    let mut views = Views::default();
    views.downsample_from(
        &frame,
        w as usize,
        h as usize,
        cams.len(),
        m.settings.sample_level,
        &mut Vec::new(),
    );
    let comp = Compiled::new(&m);
    let fast = FastModel::new(&m);
    let mut states: Vec<Vec<f32>> = m
        .expressions
        .iter()
        .take(4)
        .map(|e| {
            let mut s = vec![0.0; m.dim()];
            FaceState {
                weights: e.clone(),
                rotation: glam::Quat::from_rotation_y(0.01),
                translation: glam::Vec3::new(0.5, 0.0, -1.0),
            }
            .to_flat(&mut s);
            s
        })
        .collect();
    let mut reference = states.clone();
    let mut scratch = Scratch::default();
    for s in &mut reference {
        run(&m, &comp, &views, s, &mut scratch);
    }
    let mut work = fast.work_for(states.len());
    fast.run_batch(&views, &mut states, &mut work);
    // The fast runtime stores bin outputs as i16 (1/65534 of each fern's largest output), and
    // a fern compares features to thresholds, so a last-digit difference can flip one bin:
    // results agree closely, not bitwise.
    for (a, b) in states.iter().zip(&reference) {
        let diffs: Vec<f32> = a.iter().zip(b).map(|(x, y)| (x - y).abs()).collect();
        let max = diffs.iter().cloned().fold(0.0, f32::max);
        let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
        println!("fast vs reference: max {max}, mean {mean}");
        assert!(
            max < 1e-3 && mean < 1e-4,
            "fast and reference cascades differ: max {max}, mean {mean}"
        );
    }
    // the regressions did something
    assert!(
        states
            .iter()
            .zip(&reference)
            .all(|(a, _)| a.iter().any(|v| v.abs() > 1e-6))
    );
}

#[test]
fn regressor_beats_the_rest_pose_on_a_test_performance() {
    let m = model();
    let rig = rig();
    let mut spec = PerformanceSpec::parse("seed=7").unwrap();
    spec.frames = 150;
    let perf = Performance::generate(
        &spec,
        &rig.blendshape_names(),
        &small_design(),
        m.cameras.depth_axis(),
    );
    let r = evaluate(
        m.clone(),
        rig,
        &perf,
        &Lighting::load("studio").unwrap(),
        &RenderSettings::default(),
        TrackSettings::default(),
        FilterSettings::default(),
        &|_, _| {},
    )
    .unwrap();
    println!(
        "raw {:.3} mm, rest {:.3} mm, ratio {:.3}, filtered {:.3}, jitter {:.3} → {:.3}",
        r.raw.mean_mm,
        r.rest_mean_mm,
        r.ratio_to_rest,
        r.filtered.mean_mm,
        r.raw.jitter_mm,
        r.filtered.jitter_mm
    );
    assert_eq!(r.raw.frames, 150);
    assert!(
        r.ratio_to_rest < 0.6,
        "the regressor must beat the rest pose clearly: ratio {}",
        r.ratio_to_rest
    );
    assert!(
        r.filtered.jitter_mm < r.raw.jitter_mm,
        "the temporal filter must lower jitter"
    );
    assert_eq!(r.lost_frames, 0);
    assert_eq!(r.per_frame.len(), 150);
}
