//! `ferncap experiment robustness`: models on test renders perturbed the way real capture
//! differs from the training renderer ([`ferncap_core::robustness`]), a table per model.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;
use ferncap_core::filter::FilterSettings;
use ferncap_core::regress::model_file;
use ferncap_core::render::{Lighting, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::robustness::{self, SuiteRow};
use ferncap_core::track::TrackSettings;
use indicatif::ProgressBar;

use super::CliResult;

/// The flags of `experiment robustness` (the others ignore them).
#[derive(Args, Clone, Debug)]
pub struct RobustnessArgs {
    /// robustness: the models to test, comma separated (variants side by side: train them
    /// with `ferncap train`, its --design and --render-options).
    #[arg(long, value_delimiter = ',')]
    model: Vec<PathBuf>,
    /// robustness: the test performance (`seed=N`, `depth=N`, `rom`, `holds` or a file).
    #[arg(long, default_value = "seed=1")]
    performance: String,
    /// robustness: only these perturbations, comma separated (specular, subsurface, light,
    /// moving light, exposure, response, vignetting, defocus, motion blur, noise, jpeg,
    /// albedo, occlusion, calibration); the clean run is always made.
    #[arg(long, default_value = "")]
    only: String,
    /// robustness: the clean run's render options (`key=value,…`), which every perturbation
    /// starts from.
    #[arg(long, default_value = "")]
    clean_options: String,
}

/// One model's suite.
#[derive(serde::Serialize)]
struct ModelSuite {
    model: String,
    rig: String,
    cameras: String,
    performance: String,
    frames: usize,
    light: String,
    clean_options: String,
    rows: Vec<SuiteRow>,
}

pub fn run(a: &RobustnessArgs, frames: usize, light: &str, out_dir: Option<PathBuf>) -> CliResult {
    if a.model.is_empty() {
        return Err(
            "experiment robustness needs --model M (several: --model a.ferns,b.ferns)".into(),
        );
    }
    let clean: RenderSettings = a
        .clean_options
        .parse()
        .map_err(|e| format!("--clean-options: {e}"))?;
    let dir = out_dir.unwrap_or_else(|| PathBuf::from("experiments/robustness"));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let lighting = Lighting::load(light)?;
    let suite = robustness::select(robustness::default_suite(light, &clean), &a.only)?;
    let mut all = Vec::new();
    for path in &a.model {
        let model = Arc::new(model_file::load(path)?);
        let rig = Rig::load(&model.rig_source).map_err(|e| {
            format!(
                "{e} (the model {} was trained on rig {:?})",
                path.display(),
                model.rig_source
            )
        })?;
        let perf = super::eval::performance(&a.performance, frames, &model)?;
        let pb = ProgressBar::new_spinner();
        let rows = robustness::run(
            model.clone(),
            &rig,
            &perf,
            &lighting,
            &clean,
            &suite,
            TrackSettings::default(),
            FilterSettings::default(),
            &|k, n, f, total| {
                pb.set_message(format!(
                    "{}: {} {} ({}/{n}): frame {f}/{total}",
                    path.display(),
                    suite[k].name,
                    suite[k].parameter,
                    k + 1
                ))
            },
        )?;
        pb.finish_and_clear();
        println!(
            "{} ({} on {}), {} frames of {} under {light}{}:",
            path.display(),
            rig.name(),
            model.cameras.name,
            perf.len(),
            perf.name,
            if a.clean_options.is_empty() {
                String::new()
            } else {
                format!(", clean render options {clean}")
            }
        );
        println!("{}", robustness::table(&rows));
        all.push(ModelSuite {
            model: path.display().to_string(),
            rig: rig.name().to_string(),
            cameras: model.cameras.name.clone(),
            performance: perf.name.clone(),
            frames: perf.len(),
            light: light.to_string(),
            clean_options: clean.to_string(),
            rows,
        });
    }
    let md: String = all
        .iter()
        .map(|m| {
            format!(
                "{} ({})\n\n{}\n",
                m.model,
                m.rig,
                robustness::table(&m.rows)
            )
        })
        .collect();
    std::fs::write(dir.join("robustness.md"), md)?;
    std::fs::write(
        dir.join("robustness.json"),
        serde_json::to_string_pretty(&all)?,
    )?;
    println!("wrote {}", dir.join("robustness.json").display());
    Ok(())
}
