//! `ferncap bench`: tracking speed of a model, ms per frame.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::Args;
use ferncap_core::regress::model_file;
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::{DeformedMesh, Rig};
use ferncap_core::track::Tracker;

use super::{CliResult, args};

#[derive(Args)]
pub struct BenchArgs {
    /// Model file from `ferncap train`.
    #[arg(long)]
    model: PathBuf,
    /// Rig to render test frames with (default: the one the model was trained on).
    #[arg(long)]
    rig: Option<String>,
    /// Distinct frames rendered for the benchmark (1 to 100000).
    #[arg(long, default_value_t = 120, allow_negative_numbers = true, value_parser = args::count(1usize, 100_000))]
    frames: usize,
    /// Times the frames are tracked in order (the first is a warm-up and not counted; 2 to
    /// 1000). `--passes` is the tracker's cascade passes, as in `ferncap eval`.
    #[arg(long, default_value_t = 4, allow_negative_numbers = true, value_parser = args::count(2usize, 1000))]
    pub(crate) repeats: usize,
    /// The tracking settings, as `ferncap eval` takes them (defaults: what fernregress
    /// tracks with).
    #[command(flatten)]
    pub(crate) track: super::eval::TrackArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[(((sorted.len() - 1) as f64) * p).round() as usize]
}

pub fn run(a: BenchArgs) -> CliResult {
    let model = Arc::new(model_file::load(&a.model)?);
    let rig = Rig::load(a.rig.as_deref().unwrap_or(&model.rig_source))?;
    let perf = super::eval::performance("seed=1", a.frames.max(1), &model)?
        .for_rig(&rig.blendshape_names())?;
    let cams = &model.cameras;
    let (w, h) = cams.view_size();
    let len = (w * h) as usize * cams.len();
    let light = Lighting::load("studio")?;
    let mut frames = vec![0u8; len * perf.len()];
    let (mut r, mut mesh) = (Renderer::new(), DeformedMesh::default());
    for (i, out) in frames.chunks_mut(len).enumerate() {
        let s = perf.state(i);
        rig.deform(&s.weights, &mut mesh);
        r.render(
            &rig,
            &mesh,
            &s.pose(),
            cams,
            &light,
            &RenderSettings::default(),
            i as u64,
            out,
        );
    }
    let mut tracker = Tracker::new(model.clone(), a.track.settings())?;
    let mut times = Vec::with_capacity(perf.len() * a.repeats);
    for pass in 0..a.repeats.max(2) {
        tracker.reset();
        for f in frames.chunks(len) {
            let t = Instant::now();
            let res = tracker.track_frame(f)?;
            let dt = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(res);
            if pass > 0 {
                times.push(dt);
            }
        }
    }
    times.sort_by(f64::total_cmp);
    let median = percentile(&times, 0.5);
    let p95 = percentile(&times, 0.95);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let v = serde_json::json!({
        "model": a.model.display().to_string(),
        "cameras": cams.name,
        "views": cams.len(),
        "view_size": [w, h],
        "threads": rayon::current_num_threads(),
        "regressions": tracker.regressions(),
        "le": a.track.le,
        "lt": a.track.lt,
        "cascade_passes": a.track.passes,
        "stages": model.settings.stages,
        "ferns": model.settings.ferns,
        "points": model.settings.points,
        "frames_timed": times.len(),
        "ms_median": median,
        "ms_p95": p95,
        "ms_mean": mean,
        "fps_median": 1e3 / median,
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        outln!(
            "{} views, {} threads, {} regressions: median {:.3} ms, p95 {:.3} ms, mean {:.3} ms per frame ({:.0} fps)",
            cams.len(),
            rayon::current_num_threads(),
            tracker.regressions(),
            median,
            p95,
            mean,
            1e3 / median
        );
    }
    Ok(())
}
