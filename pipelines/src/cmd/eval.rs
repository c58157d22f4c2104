//! `ferncap eval`: track a test performance and measure the error against the truth.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;
use ferncap_core::dataset::design::Design;
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::eval::evaluate;
use ferncap_core::filter::FilterSettings;
use ferncap_core::regress::{Model, model_file};
use ferncap_core::render::{Lighting, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::track::TrackSettings;

use super::train::bar;
use super::{CliResult, args};

#[derive(Args)]
pub struct EvalArgs {
    /// Model file from `ferncap train`.
    #[arg(long)]
    model: PathBuf,
    /// A performance file (JSON), `seed=N` (camera shake) or `depth=N` (depth motion).
    #[arg(long, default_value = "seed=1")]
    performance: String,
    /// Rig to render (default: the one the model was trained on).
    #[arg(long)]
    rig: Option<String>,
    /// Light of the performance: a preset or probe (default: the performance's own).
    #[arg(long)]
    light: Option<String>,
    /// Frames of a generated performance (1 to 1000000).
    #[arg(long, default_value_t = 830, allow_negative_numbers = true, value_parser = args::count(1usize, 1_000_000))]
    frames: usize,
    /// le: expression seeds per frame (0 to 1000).
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = args::count(0usize, 1000))]
    le: usize,
    /// lT: transform seeds per frame (0 to 1000).
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = args::count(0usize, 1000))]
    lt: usize,
    /// σt of the temporal filter, frames (0 to 30; 0 turns it off).
    #[arg(long, default_value_t = 3.5, allow_negative_numbers = true, value_parser = args::number(0.0, 30.0))]
    sigma_t: f32,
    /// σv of the temporal filter (0 to 10).
    #[arg(long, default_value_t = 0.05, allow_negative_numbers = true, value_parser = args::number(0.0, 10.0))]
    sigma_v: f32,
    /// Write the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write the per-frame errors as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the performance (JSON) here, so it can be re-rendered.
    #[arg(long)]
    write_performance: Option<PathBuf>,
}

/// The model's design shake ranges as a design (for generating in-range performances).
fn design_of(model: &Model) -> Design {
    let mut d = Design::new(ferncap_core::dataset::design::DesignKind::Basic);
    d.rotation_deg = model.shake.rotation_deg;
    d.lateral_mm = model.shake.lateral_mm;
    d.depth_mm = model.shake.depth_mm;
    d
}

/// Loads `spec`: a performance file, or a generated `seed=N` / `depth=N`.
pub fn performance(
    spec: &str,
    frames: usize,
    model: &Model,
) -> Result<Performance, Box<dyn std::error::Error>> {
    match PerformanceSpec::parse(spec) {
        Some(mut s) => {
            s.frames = frames;
            Ok(Performance::generate(
                &s,
                &model.blendshapes,
                &design_of(model),
                model.cameras.depth_axis(),
            ))
        }
        None => Ok(Performance::load(std::path::Path::new(spec))?),
    }
}

pub fn run(a: EvalArgs) -> CliResult {
    let model = Arc::new(model_file::load(&a.model)?);
    let rig_spec = a.rig.clone().unwrap_or_else(|| model.rig_source.clone());
    let rig = Rig::load(&rig_spec).map_err(|e| {
        format!(
            "{e} (the model was trained on rig {:?}; give it with --rig)",
            model.rig_source
        )
    })?;
    let perf = performance(&a.performance, a.frames, &model)?;
    if let Some(p) = &a.write_performance {
        std::fs::write(p, perf.to_json()).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    let light = Lighting::load(a.light.as_deref().unwrap_or(&perf.light))?;
    let track = TrackSettings {
        le: a.le,
        lt: a.lt,
        ..TrackSettings::default()
    };
    let filter = FilterSettings {
        sigma_t: a.sigma_t,
        sigma_v: a.sigma_v,
    };
    let pb = bar(perf.len() as u64, "eval");
    let r = evaluate(
        model.clone(),
        &rig,
        &perf,
        &light,
        &RenderSettings::default(),
        track,
        filter,
        &|d, _| pb.set_position(d as u64),
    )?;
    pb.finish();
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&r)?)
            .map_err(|e| format!("{}: {e}", p.display()))?;
    }
    if let Some(p) = &a.csv {
        std::fs::write(p, r.csv()).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    println!(
        "{} on {} ({} frames): mean {:.3} mm (rest {:.3} mm, ratio {:.3}), median {:.3}, p95 {:.3}; rotation {:.3}°, depth {:.3} mm, lateral {:.3} mm; jitter {:.3} mm",
        r.performance,
        r.cameras,
        r.raw.frames,
        r.raw.mean_mm,
        r.rest_mean_mm,
        r.ratio_to_rest,
        r.raw.median_mm,
        r.raw.p95_mm,
        r.raw.rotation_deg,
        r.raw.depth_mm,
        r.raw.lateral_mm,
        r.raw.jitter_mm
    );
    println!(
        "filtered (σt {}, σv {}): mean {:.3} mm, jitter {:.3} mm; lost {} frames; tracking {:.2} ms/frame; weight error {:.3} (rest {:.3})",
        a.sigma_t,
        a.sigma_v,
        r.filtered.mean_mm,
        r.filtered.jitter_mm,
        r.lost_frames,
        r.track_ms,
        r.raw.weight_mae,
        r.rest.weight_mae
    );
    Ok(())
}
