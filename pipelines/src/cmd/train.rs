//! `ferncap train`: render an actor's training set and train its regressor.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::{Design, DesignKind, render_training_set};
use ferncap_core::regress::model_file;
use ferncap_core::regress::train::train;
use ferncap_core::regress::{FeatureKind, ShakeRange, TrainSettings};
use ferncap_core::render::RenderSettings;
use ferncap_core::rig::Rig;
use indicatif::{ProgressBar, ProgressStyle};

use super::CliResult;

/// The training-set design, shared by `train` and `experiment`.
#[derive(Args, Clone, Debug)]
pub struct DesignArgs {
    /// Training-set design: basic (NI = 1), lit (NI illuminations) or extended (basic plus
    /// sampled blendshape combinations).
    #[arg(long, default_value = "basic")]
    pub design: DesignKind,
    /// NI: illuminations of the lit design (default 20).
    #[arg(long)]
    pub illuminations: Option<usize>,
    /// NV: sampled rig transforms (default 72).
    #[arg(long)]
    pub viewpoints: Option<usize>,
    /// NC: blendshape combinations of the extended design (default 100).
    #[arg(long)]
    pub combinations: Option<usize>,
    /// Stepped weights, `name:steps,…` (jawOpen:4 adds jawOpen at 0.25, 0.5, 0.75).
    #[arg(long, default_value = "")]
    pub steps: String,
    /// Rotation shake range, ± degrees.
    #[arg(long, default_value_t = 3.0)]
    pub rotation_deg: f32,
    /// Lateral translation shake range, ± mm.
    #[arg(long, default_value_t = 4.0)]
    pub lateral_mm: f32,
    /// Depth translation range along the rig's viewing axis, ± mm.
    #[arg(long, default_value_t = 8.0)]
    pub depth_mm: f32,
    /// Light of basic/extended sets: a preset or an .exr/.hdr probe.
    #[arg(long, default_value = "studio")]
    pub light: String,
    /// Environments for the lit design, comma separated (default: the shared light probes
    /// when present, else the built-in presets).
    #[arg(long, default_value = "")]
    pub light_pool: String,
}

impl DesignArgs {
    pub fn design(&self, seed: u64) -> Result<Design, Box<dyn std::error::Error>> {
        let mut d = Design::new(self.design);
        if let Some(n) = self.illuminations {
            d.illuminations = n;
        }
        if let Some(n) = self.viewpoints {
            d.viewpoints = n;
        }
        if let Some(n) = self.combinations {
            d.combinations = n;
        }
        for item in self
            .steps
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
        {
            let (name, n) = item
                .split_once(':')
                .ok_or_else(|| format!("--steps: {item:?} is not name:steps"))?;
            let n: usize = n
                .parse()
                .map_err(|_| format!("--steps: {n:?} is not a count"))?;
            d.steps.push((name.to_string(), n));
        }
        d.rotation_deg = self.rotation_deg;
        d.lateral_mm = self.lateral_mm;
        d.depth_mm = self.depth_mm;
        d.light = self.light.clone();
        d.light_pool = self
            .light_pool
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect();
        d.seed = seed;
        d.validate()?;
        Ok(d)
    }
}

/// Regressor settings, shared by `train` and `experiment`. Defaults are the paper's.
#[derive(Args, Clone, Debug)]
pub struct RegressorArgs {
    /// T: cascade stages.
    #[arg(long, default_value_t = 7)]
    pub stages: usize,
    /// F: ferns per stage.
    #[arg(long, default_value_t = 200)]
    pub ferns: usize,
    /// D: fern depth.
    #[arg(long, default_value_t = 5)]
    pub depth: usize,
    /// U: sample points per stage.
    #[arg(long, default_value_t = 1200)]
    pub points: usize,
    /// Pyramid level at which intensities are sampled (0 = full resolution).
    #[arg(long, default_value_t = 2)]
    pub level: u32,
    /// Features: multiview (the paper's) or stacked (the 1-D baseline).
    #[arg(long, default_value = "multiview")]
    pub features: FeatureKind,
    /// me: closest expressions per training pair.
    #[arg(long, default_value_t = 20)]
    pub me: usize,
    /// mr: rotation steps per direction.
    #[arg(long, default_value_t = 2)]
    pub mr: usize,
    /// mt: translation steps per direction.
    #[arg(long, default_value_t = 2)]
    pub mt: usize,
    /// sr: rotation step, degrees.
    #[arg(long, default_value_t = 1.0)]
    pub sr_deg: f32,
    /// st: translation step, mm.
    #[arg(long, default_value_t = 1.5)]
    pub st_mm: f32,
    /// Feature pairs lie within this distance on the neutral, mm.
    #[arg(long, default_value_t = 10.0)]
    pub pair_radius_mm: f32,
}

impl RegressorArgs {
    pub fn settings(&self, seed: u64) -> TrainSettings {
        let mut s = TrainSettings {
            stages: self.stages,
            ferns: self.ferns,
            depth: self.depth,
            points: self.points,
            sample_level: self.level,
            features: self.features,
            pair_radius_mm: self.pair_radius_mm,
            seed,
            ..TrainSettings::default()
        };
        s.augmentation.me = self.me;
        s.augmentation.mr = self.mr;
        s.augmentation.mt = self.mt;
        s.augmentation.sr_deg = self.sr_deg;
        s.augmentation.st_mm = self.st_mm;
        s
    }
}

#[derive(Args)]
pub struct TrainArgs {
    /// Rig: a .glb/.gltf file, or `default` for the built-in actor.
    #[arg(long, default_value = "default")]
    rig: String,
    /// Camera rig: a preset, a camera-rig JSON, or comma-separated OpenCV calibrations.
    #[arg(long, default_value = "helmet-wide")]
    cameras: String,
    #[command(flatten)]
    design: DesignArgs,
    #[command(flatten)]
    regressor: RegressorArgs,
    /// Seed of the training set and of the regressor's randomness.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output model file.
    #[arg(long, default_value = "actor.ferns")]
    out: PathBuf,
    /// Print a JSON report instead of text.
    #[arg(long)]
    json: bool,
}

pub fn bar(len: u64, msg: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}

pub fn run(a: TrainArgs) -> CliResult {
    let rig = Rig::load(&a.rig)?;
    let cams = CameraRig::load(&a.cameras, rig.face_center())?;
    let design = a.design.design(a.seed)?;
    let settings = a.regressor.settings(a.seed);
    settings.validate()?;
    let t0 = Instant::now();
    let pairs = design.pairs(&rig, &cams)?.len();
    let pb = bar(pairs as u64, "render");
    let set = render_training_set(
        &rig,
        &cams,
        &design,
        &RenderSettings::default(),
        settings.sample_level,
        &|d, _| pb.set_position(d as u64),
    )?;
    pb.finish();
    let render_s = t0.elapsed().as_secs_f64();
    let shake = ShakeRange {
        rotation_deg: design.rotation_deg,
        lateral_mm: design.lateral_mm,
        depth_mm: design.depth_mm,
    };
    let total = (settings.stages * settings.ferns) as u64;
    let pb = bar(total, "train");
    let t1 = Instant::now();
    let model = train(&rig, &cams, &set, &settings, shake, &|p| {
        pb.set_position((p.stage * p.ferns + p.fern) as u64)
    })?;
    pb.finish();
    let train_s = t1.elapsed().as_secs_f64();
    model_file::save(&model, &a.out)?;
    let size = std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0);
    let report = serde_json::json!({
        "model": a.out.display().to_string(),
        "rig": rig.name(),
        "cameras": cams.name,
        "design": design.kind,
        "pairs": model.report.pairs,
        "samples": model.report.samples,
        "render_seconds": render_s,
        "train_seconds": train_s,
        "total_seconds": render_s + train_s,
        "stage_error_mm": model.report.stage_error_mm,
        "bytes": size,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "trained {} on {} ({} views): N = {} pairs, M = {} samples; render {:.1} s + train {:.1} s = {:.1} s; wrote {} ({:.1} MB)",
            rig.name(),
            cams.name,
            cams.len(),
            model.report.pairs,
            model.report.samples,
            render_s,
            train_s,
            render_s + train_s,
            a.out.display(),
            size as f64 / 1e6
        );
    }
    Ok(())
}
