//! `ferncap model info MODEL`: what a trained model holds and what training measured.

use std::path::PathBuf;

use clap::Subcommand;
use ferncap_core::regress::model_file;

use super::CliResult;

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Print a model's rig, cameras, training settings and report, and how well each
    /// blendshape can be seen from the camera rig (observability).
    Info {
        /// A model file from `ferncap train`.
        file: PathBuf,
        /// Print as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: ModelCommand) -> CliResult {
    match cmd {
        ModelCommand::Info { file, json } => {
            let m = model_file::load(&file)?;
            let unobserved: Vec<&str> = m
                .observability
                .iter()
                .filter(|o| !o.observed)
                .map(|o| o.name.as_str())
                .collect();
            if json {
                let v = serde_json::json!({
                    "rig": m.rig_name,
                    "rig_source": m.rig_source,
                    "cameras": m.cameras.name,
                    "views": m.views(),
                    "blendshapes": m.blendshapes,
                    "settings": m.settings,
                    "shake": m.shake,
                    "report": m.report,
                    "observability": m.observability,
                    "unobserved": unobserved,
                });
                outln!("{}", serde_json::to_string_pretty(&v)?);
                return Ok(());
            }
            let s = &m.settings;
            let (w, h) = m.cameras.view_size();
            outln!("model         {}", file.display());
            outln!("rig           {} ({})", m.rig_name, m.rig_source);
            outln!(
                "cameras       {} ({} views of {w}×{h})",
                m.cameras.name,
                m.views()
            );
            outln!(
                "regressor     T = {}, F = {}, D = {}, U = {}, level {} (smoothing {}, local normalisation {}), {:?} features, {:?} selection, {:?} split, β balance {}, {} intensity",
                s.stages,
                s.ferns,
                s.depth,
                s.points,
                s.sample_level,
                s.smoothing,
                s.local_norm,
                s.features,
                s.selection,
                s.split,
                s.beta_balance,
                s.intensity
            );
            outln!(
                "points        {:.0} % on the eyeballs, {:.0} % by blendshape motion, the rest by area",
                100.0 * s.eye_fraction,
                100.0 * s.motion_fraction
            );
            let a = &s.augmentation;
            outln!(
                "augmentation  me = {}, mr = {}, mt = {}, sr = {}°, st = {} mm, weight noise {} × ±{}",
                a.me,
                a.mr,
                a.mt,
                a.sr_deg,
                a.st_mm,
                a.noise_shapes,
                a.noise_max
            );
            outln!(
                "trained for   ±{}° rotation, ±{} mm lateral, ±{} mm depth",
                m.shake.rotation_deg,
                m.shake.lateral_mm,
                m.shake.depth_mm
            );
            outln!(
                "training      N = {} pairs, M = {} samples, {:.1} s; sparse-point error by stage (mm): {}",
                m.report.pairs,
                m.report.samples,
                m.report.seconds,
                m.report
                    .stage_error_mm
                    .iter()
                    .map(|e| format!("{e:.2}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            if m.observability.is_empty() {
                outln!("observability not measured: every blendshape is tracked");
                return Ok(());
            }
            outln!(
                "observability measured on {} held validation renders; {} of {} blendshapes observed{}",
                2 + 2 * m.blendshapes.len(),
                m.blendshapes.len() - unobserved.len(),
                m.blendshapes.len(),
                if unobserved.is_empty() {
                    String::new()
                } else {
                    format!("; unobserved (streamed as 0): {}", unobserved.join(", "))
                }
            );
            outln!(
                "{:<18} {:>9} {:>8} {:>7}  observed",
                "blendshape",
                "response",
                "r",
                "floor"
            );
            for o in &m.observability {
                outln!(
                    "{:<18} {:>9.3} {:>8.3} {:>7.3}  {}",
                    o.name,
                    o.response,
                    o.pearson,
                    o.floor,
                    if o.observed { "yes" } else { "NO" }
                );
            }
            Ok(())
        }
    }
}
