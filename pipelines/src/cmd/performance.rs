//! `ferncap performance export`: a test performance as a truth state file, so that any
//! renderer can render it and `ferncap eval --frames … --truth …` can score the result.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::{Design, DesignKind};
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::regress::model_file;
use ferncap_core::rig::Rig;

use super::CliResult;

#[derive(Subcommand)]
pub enum PerformanceCommand {
    /// Write a performance as truth states (JSON lines, one state per frame).
    Export(ExportArgs),
}

/// Which performance, for which rig and cameras: shared by `performance export` and
/// `render --performance`.
#[derive(Args, Clone, Debug)]
pub struct PerformanceArgs {
    /// Rig: a .glb/.gltf file, or `default` (default: the model's, else `default`).
    #[arg(long)]
    pub rig: Option<String>,
    /// Camera rig whose depth axis a generated performance moves along (default: the
    /// model's, else helmet-wide).
    #[arg(long)]
    pub cameras: Option<String>,
    /// A model: its rig, cameras and trained shake ranges, as `ferncap eval` generates
    /// performances for it.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Frames of a generated performance.
    #[arg(long, default_value_t = 830)]
    pub frames: usize,
    /// The trained rotation range, ± degrees (without --model; as `ferncap train`).
    #[arg(long, default_value_t = Design::new(DesignKind::Basic).rotation_deg)]
    pub rotation_deg: f32,
    /// The trained lateral range, ± mm (without --model).
    #[arg(long, default_value_t = Design::new(DesignKind::Basic).lateral_mm)]
    pub lateral_mm: f32,
    /// The trained depth range, ± mm (without --model).
    #[arg(long, default_value_t = Design::new(DesignKind::Basic).depth_mm)]
    pub depth_mm: f32,
}

impl PerformanceArgs {
    /// The defaults of the flags.
    pub fn defaults() -> Self {
        let d = Design::new(DesignKind::Basic);
        PerformanceArgs {
            rig: None,
            cameras: None,
            model: None,
            frames: 830,
            rotation_deg: d.rotation_deg,
            lateral_mm: d.lateral_mm,
            depth_mm: d.depth_mm,
        }
    }

    /// The rig, the cameras and the performance `spec` (`seed=N`, `depth=N`, `rom`, `holds`
    /// or a performance JSON file), for the rig's blendshapes.
    pub fn load(
        &self,
        spec: &str,
    ) -> Result<(Rig, CameraRig, Performance), Box<dyn std::error::Error>> {
        let model = self
            .model
            .as_ref()
            .map(|p| model_file::load(p))
            .transpose()?;
        let rig_spec = self
            .rig
            .clone()
            .or_else(|| model.as_ref().map(|m| m.rig_source.clone()))
            .unwrap_or_else(|| "default".into());
        let rig = Rig::load(&rig_spec)?;
        let cams = match (&self.cameras, &model) {
            (Some(c), _) => CameraRig::load(c, rig.face_center())?,
            (None, Some(m)) => m.cameras.clone(),
            (None, None) => CameraRig::load("helmet-wide", rig.face_center())?,
        };
        let mut design = Design::new(DesignKind::Basic);
        match &model {
            Some(m) => {
                design.rotation_deg = m.shake.rotation_deg;
                design.lateral_mm = m.shake.lateral_mm;
                design.depth_mm = m.shake.depth_mm;
            }
            None => {
                design.rotation_deg = self.rotation_deg;
                design.lateral_mm = self.lateral_mm;
                design.depth_mm = self.depth_mm;
                design.validate()?;
            }
        }
        let perf = match PerformanceSpec::parse(spec) {
            Some(mut s) => {
                s.frames = self.frames;
                Performance::generate(&s, &rig.blendshape_names(), &design, cams.depth_axis())
            }
            None => Performance::load(std::path::Path::new(spec))
                .map_err(|e| {
                    format!(
                        "{e} (a performance is seed=N, depth=N, rom, holds or a performance \
                         JSON file)"
                    )
                })?
                .for_rig(&rig.blendshape_names())?,
        };
        Ok((rig, cams, perf))
    }
}

#[derive(Args)]
pub struct ExportArgs {
    /// `seed=N` (camera shake), `depth=N` (depth motion), `rom`, `holds`, or a performance
    /// JSON file.
    performance: String,
    #[command(flatten)]
    source: PerformanceArgs,
    /// Output state file (JSON lines).
    #[arg(long, default_value = "truth.jsonl")]
    out: PathBuf,
}

pub fn run(c: PerformanceCommand) -> CliResult {
    match c {
        PerformanceCommand::Export(a) => export(a),
    }
}

fn export(a: ExportArgs) -> CliResult {
    let (rig, cams, perf) = a.source.load(&a.performance)?;
    perf.save_truth(&a.out)?;
    outln!(
        "wrote {}: {} ({} frames at {} fps, {} blendshapes of {}, tracked as {} run(s); cameras {})",
        a.out.display(),
        perf.name,
        perf.len(),
        perf.fps,
        perf.blendshapes.len(),
        rig.name(),
        perf.segments.len().max(1),
        cams.name
    );
    Ok(())
}
