//! `ferncap experiment`: the paper's experiments, with a JSON summary and PNG plots.

use std::path::PathBuf;

use clap::Args;
use ferncap_core::experiment::{Experiment, ExperimentProgress, run as run_experiment, summarize};
use ferncap_core::rig::Rig;
use indicatif::ProgressBar;

use super::plot::{Series, error_per_frame};
use super::train::{DesignArgs, RegressorArgs};
use super::{CliResult, args};

#[derive(Args)]
pub struct ExperimentArgs {
    /// mono-vs-stereo (Fig. 5), baselines (Fig. 8), features (multi-view vs stacked),
    /// robustness (a model on perturbed renders) or loss (the loss-of-tracking detector:
    /// false-positive rate and ROC area over face and no-face frames).
    name: String,
    #[command(flatten)]
    pub(crate) robustness: super::robustness::RobustnessArgs,
    /// Rig: a .glb/.gltf file, or `default`.
    #[arg(long, default_value = "default")]
    rig: String,
    /// Training seeds (results are means over them).
    #[arg(long, value_delimiter = ',', default_values_t = [1u64, 2])]
    seeds: Vec<u64>,
    /// Frames per test performance (1 to 1000000).
    #[arg(long, default_value_t = 830, allow_negative_numbers = true, value_parser = args::count(1usize, 1_000_000))]
    frames: usize,
    #[command(flatten)]
    design: DesignArgs,
    #[command(flatten)]
    regressor: RegressorArgs,
    /// Output folder for summary.json, runs.json, per-frame CSVs and plots.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// loss: the camera rig of the other-rig negatives (same view count and size).
    #[arg(long, default_value = "helmet-narrow")]
    other_cameras: String,
}

/// `ferncap experiment loss`: the loss-of-tracking detector (see `ferncap_core::loss`).
fn run_loss(a: &ExperimentArgs) -> CliResult {
    use std::sync::Arc;
    // --model, --performance and the tracking flags (--le, --lt, …) are shared with
    // `robustness` (its flags).
    let path = match a.robustness.model.as_slice() {
        [p] => p,
        [] => return Err("experiment loss needs --model MODEL (from ferncap train)".into()),
        _ => return Err("experiment loss measures one model: give one --model".into()),
    };
    let model = Arc::new(ferncap_core::regress::model_file::load(path)?);
    let rig_spec = if a.rig == "default" && model.rig_source != "default" {
        model.rig_source.clone()
    } else {
        a.rig.clone()
    };
    let rig = Rig::load(&rig_spec)?;
    let frames = a.frames.min(830);
    let perf = super::eval::performance(&a.robustness.performance, frames, &model)?;
    let lighting = ferncap_core::render::Lighting::load(&perf.light)?;
    let other = ferncap_core::camera::CameraRig::load(&a.other_cameras, rig.face_center())?;
    let pb = ProgressBar::new_spinner();
    pb.set_message("tracking face and no-face frames");
    let r = ferncap_core::loss::run(
        model,
        &rig,
        &perf,
        &lighting,
        &other,
        a.robustness.track.settings(),
    )?;
    pb.finish_and_clear();
    let dir = a
        .out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("experiments/loss"));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&r)?)
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    outln!(
        "loss detector (threshold {:.2}): ROC area {:.3}; false positives {:.1} % of no-face frames; {:.1} % of face frames tracked",
        r.threshold,
        r.roc_auc,
        100.0 * r.false_positive_rate,
        100.0 * r.true_positive_rate
    );
    outln!(
        "{:<10} {:>6} {:>10} {:>40} {:>9} {:>7} {:>9}",
        "frames",
        "count",
        "confidence",
        "appearance NCC: min  1 %  median  99 %  max",
        "tracking",
        "lost at",
        "recovered"
    );
    let frame_no = |v: Option<usize>| v.map_or("-".to_string(), |v| v.to_string());
    for c in std::iter::once(&r.positives).chain(&r.negatives) {
        let q = c.appearance_quantiles;
        outln!(
            "{:<10} {:>6} {:>10.3} {:>10.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>8.1}% {:>7} {:>9}",
            c.class,
            c.frames,
            c.mean_confidence,
            q[0],
            q[1],
            q[2],
            q[3],
            q[4],
            100.0 * c.tracking_rate,
            frame_no(c.lost_at),
            frame_no(c.recovered_after)
        );
    }
    outln!(
        "lost at: the first frame of the {}-frame run reported lost (0-based; the first {} are not \
         scored); recovered: face frames after the run until tracking",
        ferncap_core::loss::NEGATIVE_FRAMES,
        ferncap_core::loss::SETTLE_FRAMES
    );
    outln!("wrote {}", dir.join("summary.json").display());
    Ok(())
}

pub fn run(a: ExperimentArgs) -> CliResult {
    if a.name == "robustness" {
        return super::robustness::run(&a.robustness, a.frames, &a.design.light, a.out_dir);
    }
    if a.name == "loss" {
        return run_loss(&a);
    }
    let rig = Rig::load(&a.rig)?;
    let design = a.design.design(1)?;
    let exp = Experiment::new(&a.name, &a.regressor.settings(1), &design)?;
    let dir = a
        .out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("experiments/{}", a.name)));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let pb = ProgressBar::new_spinner();
    let runs = run_experiment(
        &exp,
        &rig,
        &a.seeds,
        a.frames,
        &a.design.light,
        &|p| match p {
            ExperimentProgress::Training { variant, seed } => {
                pb.set_message(format!("training {variant} (seed {seed})"))
            }
            ExperimentProgress::Evaluating {
                variant,
                seed,
                performance,
                frame,
                frames,
            } => pb.set_message(format!(
                "evaluating {variant} (seed {seed}) on {performance}: {frame}/{frames}"
            )),
        },
    )?;
    pb.finish_and_clear();
    let summary = summarize(&exp, &runs);
    let json = serde_json::json!({
        "experiment": exp.name,
        "rig": rig.name(),
        "seeds": a.seeds,
        "frames": a.frames,
        "settings": exp.variants.first().map(|v| &v.settings),
        "design": design,
        "summary": summary,
    });
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    std::fs::write(dir.join("runs.json"), serde_json::to_string_pretty(&runs)?)?;
    for (pi, perf) in exp.performances.iter().enumerate() {
        let first = a.seeds.first().copied().unwrap_or(1);
        let mut series: Vec<Series> = Vec::new();
        let mut rest = None;
        for r in runs.iter().filter(|r| r.seed == first) {
            if let Some(rep) = r.reports.get(pi) {
                std::fs::write(
                    dir.join(format!(
                        "{}-{}-seed{}.csv",
                        r.variant,
                        perf.replace('=', ""),
                        r.seed
                    )),
                    rep.csv(),
                )?;
                series.push(Series {
                    label: &r.variant,
                    values: rep.per_frame.iter().map(|f| f.raw_mm).collect(),
                });
                rest.get_or_insert_with(|| {
                    rep.per_frame
                        .iter()
                        .map(|f| f.rest_mm)
                        .collect::<Vec<f32>>()
                });
            }
        }
        if let Some(rv) = rest {
            series.push(Series {
                label: "rest pose",
                values: rv,
            });
        }
        let png = dir.join(format!("{}-{}.png", exp.name, perf.replace('=', "")));
        error_per_frame(
            &png,
            &format!("{} on {} ({}, seed {first})", exp.name, perf, rig.name()),
            &series,
        )?;
    }
    outln!(
        "{:<10} {:<9} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8} {:>9} {:>8} {:>8}",
        "variant",
        "perf",
        "mean",
        "rest",
        "ratio",
        "rot°",
        "depth",
        "jitter",
        "filt mean",
        "filt jit",
        "train s"
    );
    for s in &summary {
        outln!(
            "{:<10} {:<9} {:>8.3} {:>8.3} {:>7.3} {:>8.3} {:>8.3} {:>8.3} {:>9.3} {:>8.3} {:>8.1}",
            s.variant,
            s.performance,
            s.mean_mm,
            s.rest_mean_mm,
            s.ratio_to_rest,
            s.rotation_deg,
            s.depth_mm,
            s.jitter_mm,
            s.filtered_mean_mm,
            s.filtered_jitter_mm,
            s.train_seconds
        );
    }
    outln!("wrote {}", dir.display());
    Ok(())
}
