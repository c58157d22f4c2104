//! Quick experiment: render a design, train, evaluate. Args: rig cams T F U level frames [features] [design]
#![allow(clippy::field_reassign_with_default)]
use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::{Design, render_training_set};
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::eval::evaluate;
use ferncap_core::filter::FilterSettings;
use ferncap_core::regress::{TrainSettings, train::train};
use ferncap_core::render::{Lighting, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::track::TrackSettings;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rig = Rig::load(&a[1]).unwrap();
    let cams = CameraRig::load(&a[2], rig.face_center()).unwrap();
    let mut s = TrainSettings::default();
    s.stages = a[3].parse().unwrap();
    s.ferns = a[4].parse().unwrap();
    s.points = a[5].parse().unwrap();
    s.sample_level = a[6].parse().unwrap();
    let frames: usize = a[7].parse().unwrap();
    if let Some(f) = a.get(8) {
        s.features = f.parse().unwrap();
    }
    let kind = a
        .get(9)
        .map(|k| k.parse().unwrap())
        .unwrap_or(ferncap_core::dataset::design::DesignKind::Basic);
    let perf_spec = a.get(10).cloned().unwrap_or("seed=1".into());
    let design = Design::new(kind);
    let t0 = Instant::now();
    let set = render_training_set(
        &rig,
        &cams,
        &design,
        &RenderSettings::default(),
        s.sampling(),
        &|_, _| {},
    )
    .unwrap();
    let t_render = t0.elapsed().as_secs_f64();
    let shake = design.shake();
    let t1 = Instant::now();
    let model = train(&rig, &cams, &set, &s, shake, &|_| {}).unwrap();
    let t_train = t1.elapsed().as_secs_f64();
    println!(
        "pairs {} samples {} render {:.1}s train {:.1}s stage errors {:?} pools {:?}",
        model.report.pairs,
        model.report.samples,
        t_render,
        t_train,
        model.report.stage_error_mm,
        model.report.pool_sizes
    );
    let mut spec = PerformanceSpec::parse(&perf_spec).unwrap();
    spec.frames = frames;
    let perf = Performance::generate(&spec, &rig.blendshape_names(), &design, cams.depth_axis());
    let light = Lighting::load("studio").unwrap();
    let t2 = Instant::now();
    let r = evaluate(
        Arc::new(model),
        &rig,
        &perf,
        &light,
        &RenderSettings::default(),
        TrackSettings::default(),
        FilterSettings::default(),
        &|_, _| {},
    )
    .unwrap();
    println!(
        "eval {:.1}s: mean {:.3} median {:.3} p95 {:.3} rest {:.3} ratio {:.3} rot {:.3} depth {:.3} lat {:.3} jitter {:.3} | filtered mean {:.3} jitter {:.3} | lost {} track {:.2} ms",
        t2.elapsed().as_secs_f64(),
        r.raw.mean_mm,
        r.raw.median_mm,
        r.raw.p95_mm,
        r.rest_mean_mm,
        r.ratio_to_rest,
        r.raw.rotation_deg,
        r.raw.depth_mm,
        r.raw.lateral_mm,
        r.raw.jitter_mm,
        r.filtered.mean_mm,
        r.filtered.jitter_mm,
        r.lost_frames,
        r.track_ms
    );
}
