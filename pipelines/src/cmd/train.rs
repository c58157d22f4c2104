//! `ferncap train`: render an actor's training set and train its regressor.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::{
    Design, DesignKind, render_training_set, render_validation_set,
};
use ferncap_core::regress::model_file;
use ferncap_core::regress::train::train_cancellable;
use ferncap_core::regress::{FeatureKind, Selection, ShakeRange, Split, TrainSettings};
use ferncap_core::render::RenderSettings;
use ferncap_core::rig::Rig;
use indicatif::{ProgressBar, ProgressStyle};

use super::{CliResult, Interrupted, args};
use ferncap_core::dataset::augment::Augmentation;

/// The training-set design, shared by `train` and `experiment`.
#[derive(Args, Clone, Debug)]
pub struct DesignArgs {
    /// Training-set design: basic (NI = 1), lit (NI illuminations) or extended (basic plus
    /// sampled blendshape combinations).
    #[arg(long, default_value_t = ferncap_core::dataset::design::DEFAULT_KIND)]
    pub design: DesignKind,
    /// NI: illuminations of the lit design (default 14; 1 to 10000).
    #[arg(long, allow_negative_numbers = true, value_parser = args::count(1usize, 10_000))]
    pub illuminations: Option<usize>,
    /// NV: sampled rig transforms (default 72; 0 to 1000000).
    #[arg(long, allow_negative_numbers = true, value_parser = args::count(0usize, 1_000_000))]
    pub viewpoints: Option<usize>,
    /// NC: blendshape combinations of the extended design (default 100; 0 to 1000000).
    #[arg(long, allow_negative_numbers = true, value_parser = args::count(0usize, 1_000_000))]
    pub combinations: Option<usize>,
    /// Stepped weights, `name:steps,…` (jawOpen:4 adds jawOpen at 0.25, 0.5, 0.75; `*`:
    /// every blendshape; `none`: the extremes only).
    #[arg(long, default_value = ferncap_core::dataset::design::DEFAULT_STEPS)]
    pub steps: String,
    /// Rotation shake range, ± degrees (0 to 45).
    #[arg(long, default_value_t = ShakeRange::DEFAULT.rotation_deg, allow_negative_numbers = true, value_parser = args::number(0.0, 45.0))]
    pub rotation_deg: f32,
    /// Lateral translation shake range, ± mm (0 to 100).
    #[arg(long, default_value_t = ShakeRange::DEFAULT.lateral_mm, allow_negative_numbers = true, value_parser = args::number(0.0, 100.0))]
    pub lateral_mm: f32,
    /// Depth translation range along the rig's viewing axis, ± mm (0 to 100).
    #[arg(long, default_value_t = ShakeRange::DEFAULT.depth_mm, allow_negative_numbers = true, value_parser = args::number(0.0, 100.0))]
    pub depth_mm: f32,
    /// The stage light: a preset or an .exr/.hdr probe (basic and extended render under it
    /// alone; lit renders every expression under it and under NI − 1 lights from the pool).
    #[arg(long, default_value = "studio")]
    pub light: String,
    /// Environments for the lit design, comma separated (default: the built-in presets but
    /// flat, and the shared light probes when present). The stage light is --light.
    #[arg(long, default_value = "")]
    pub light_pool: String,
    /// What the training renderer adds, `key=value,…` (specular, subsurface, albedo-gain,
    /// occluder, defocus, motion, vignetting, gamma, jpeg, exposure, noise, …; see the
    /// README). Default: none, the paper's Lambertian renders.
    #[arg(long, default_value = "")]
    pub render_options: String,
    /// Per-pair appearance variation, 0 to 1: each training pair rendered with its own
    /// exposure, camera response, skin, blur, noise, JPEG and occluder around
    /// --render-options (0: none, the paper's set; default: the design's own, lit 0.5,
    /// basic and extended 0).
    #[arg(long, allow_negative_numbers = true, value_parser = args::number(0.0, 1.0))]
    pub variation: Option<f32>,
    /// Lit design: the share of the drawn-light pairs (blocks 2 to NI) whose expression is a
    /// sampled combination of 2 to 4 blendshapes instead of the block's own, 0 to 1 (0: every
    /// block repeats the expressions, as the paper; default: the lit design's 0.75).
    #[arg(long, allow_negative_numbers = true, value_parser = args::number(0.0, 1.0))]
    pub combination_share: Option<f32>,
    /// Lit design: the share of the drawn lights that mix two pool environments, each
    /// turned its own way, 0 to 1 (a stage lit from several sides at once; default: the lit
    /// design's).
    #[arg(long, allow_negative_numbers = true, value_parser = args::number(0.0, 1.0))]
    pub light_mix: Option<f32>,
}

impl DesignArgs {
    /// The training renderer's settings (`--render-options`).
    pub fn render_settings(&self) -> Result<RenderSettings, Box<dyn std::error::Error>> {
        self.render_options
            .parse()
            .map_err(|e| format!("--render-options: {e}").into())
    }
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
        d.steps = ferncap_core::dataset::design::parse_steps(&self.steps)
            .map_err(|e| format!("--steps: {e}"))?;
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
        if let Some(v) = self.variation {
            d.variation = v;
        }
        if let Some(v) = self.combination_share {
            d.combination_share = v;
        }
        if let Some(v) = self.light_mix {
            d.light_mix = v;
        }
        d.validate()?;
        Ok(d)
    }
}

/// Regressor settings, shared by `train` and `experiment`. Defaults are the paper's.
#[derive(Args, Clone, Debug)]
pub struct RegressorArgs {
    /// T: cascade stages (1 to 64).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.stages, allow_negative_numbers = true, value_parser = args::count(1usize, 64))]
    pub stages: usize,
    /// F: ferns per stage (1 to 10000).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.ferns, allow_negative_numbers = true, value_parser = args::count(1usize, 10_000))]
    pub ferns: usize,
    /// D: fern depth (1 to 12).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.depth, allow_negative_numbers = true, value_parser = args::count(1usize, 12))]
    pub depth: usize,
    /// U: sample points per stage (2 to 65535).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.points, allow_negative_numbers = true, value_parser = args::count(2usize, 65_535))]
    pub points: usize,
    /// Pyramid level at which intensities are sampled (0 = full resolution; 0 to 6).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.sample_level, allow_negative_numbers = true, value_parser = args::count(0u32, 6))]
    pub level: u32,
    /// Binomial smoothing radius at the sampling level (0 none; 1, 2, 3: σ = 0.71, 1.0, 1.22
    /// level pixels); stored in the model, so tracking smooths alike.
    #[arg(long, default_value_t = TrainSettings::DEFAULT.smoothing, allow_negative_numbers = true, value_parser = args::count(0u32, ferncap_core::imgproc::Sampling::MAX_SMOOTHING))]
    pub smoothing: u32,
    /// Local normalisation radius at the sampling level, level pixels (0 none; a multiple of
    /// 4, to 64): every intensity divided by its local mean over a box of side 2r + 4, so
    /// that shading from a light the training never saw cancels; stored in the model, so
    /// tracking normalises alike. The appearance check reads the views before normalisation.
    #[arg(long, default_value_t = TrainSettings::DEFAULT.local_norm, allow_negative_numbers = true, value_parser = args::count(0u32, ferncap_core::imgproc::Sampling::MAX_LOCAL_NORM))]
    pub local_norm: u32,
    /// Features: multiview (the paper's) or stacked (the 1-D baseline).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.features)]
    pub features: FeatureKind,
    /// me: closest expressions per training pair (0 to 1000).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.augmentation.me, allow_negative_numbers = true, value_parser = args::count(0usize, Augmentation::MAX_ME))]
    pub me: usize,
    /// mr: rotation steps per direction (0 to 100).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.augmentation.mr, allow_negative_numbers = true, value_parser = args::count(0usize, Augmentation::MAX_STEPS))]
    pub mr: usize,
    /// mt: translation steps per direction (0 to 100).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.augmentation.mt, allow_negative_numbers = true, value_parser = args::count(0usize, Augmentation::MAX_STEPS))]
    pub mt: usize,
    /// sr: rotation step, degrees (0 to 45).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.augmentation.sr_deg, allow_negative_numbers = true, value_parser = args::number(0.0, Augmentation::MAX_SR_DEG))]
    pub sr_deg: f32,
    /// st: translation step, mm (0 to 100).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.augmentation.st_mm, allow_negative_numbers = true, value_parser = args::number(0.0, Augmentation::MAX_ST_MM))]
    pub st_mm: f32,
    /// Feature pairs lie within this distance on the neutral, mm (0.1 to 1000).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.pair_radius_mm, allow_negative_numbers = true, value_parser = args::number(0.1, 1000.0))]
    pub pair_radius_mm: f32,
    /// Multi-view candidate scoring: multiple (the multiple correlation of the residual
    /// projection with all views' differences; ferncap's default) or foreshortening (Eq. 7 on
    /// the α-weighted sum, the paper as printed).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.selection)]
    pub selection: Selection,
    /// Multi-view split hyperplanes: correlated (along the direction that won the selection,
    /// through one random sample; ferncap's default) or random (through |C′| random samples,
    /// Eq. 5 as printed).
    #[arg(long, default_value_t = TrainSettings::DEFAULT.split)]
    pub split: Split,
    /// β balance γ in [0, 1]: 0 weighs the residual's variables by the mesh motion they cause
    /// (the paper's β), 1 by their own spread in training (every blend weight counts alike).
    #[arg(long, default_value_t = TrainSettings::default().beta_balance, allow_negative_numbers = true, value_parser = args::number(0.0, 1.0))]
    pub beta_balance: f32,
    /// Weight noise: blendshapes perturbed in every other initial training state (0: none,
    /// the paper), so the regressor learns to remove small weight errors.
    #[arg(long, default_value_t = TrainSettings::default().augmentation.noise_shapes, allow_negative_numbers = true, value_parser = args::count(0usize, Augmentation::MAX_NOISE_SHAPES))]
    pub noise_shapes: usize,
    /// Weight noise: largest perturbation of a weight.
    #[arg(long, default_value_t = TrainSettings::default().augmentation.noise_max, allow_negative_numbers = true, value_parser = args::number(0.0, 1.0))]
    pub noise_max: f32,
    /// Fraction of each stage's sample points drawn on the eyeballs, for gaze (rigs with
    /// eyeball meshes and eyeLook* shapes).
    #[arg(long, default_value_t = TrainSettings::default().eye_fraction, allow_negative_numbers = true, value_parser = args::number(0.0, 0.5))]
    pub eye_fraction: f32,
    /// Fraction of each stage's sample points drawn by blendshape motion instead of by area
    /// (every blendshape gets an equal share of them where it moves: eyelids, lip edges).
    #[arg(long, default_value_t = TrainSettings::default().motion_fraction, allow_negative_numbers = true, value_parser = args::number(0.0, 1.0))]
    pub motion_fraction: f32,
    /// Feature values: linear (the paper's intensity differences) or log (log ratios,
    /// unchanged by a common gain: exposure, light strength).
    #[arg(long, default_value_t = TrainSettings::default().intensity)]
    pub intensity: ferncap_core::imgproc::Intensity,
}

impl RegressorArgs {
    pub fn settings(&self, seed: u64) -> TrainSettings {
        let mut s = TrainSettings {
            stages: self.stages,
            ferns: self.ferns,
            depth: self.depth,
            points: self.points,
            sample_level: self.level,
            smoothing: self.smoothing,
            local_norm: self.local_norm,
            features: self.features,
            pair_radius_mm: self.pair_radius_mm,
            selection: self.selection,
            split: self.split,
            beta_balance: self.beta_balance,
            eye_fraction: self.eye_fraction,
            motion_fraction: self.motion_fraction,
            intensity: self.intensity,
            seed,
            ..TrainSettings::default()
        };
        s.augmentation.me = self.me;
        s.augmentation.mr = self.mr;
        s.augmentation.mt = self.mt;
        s.augmentation.sr_deg = self.sr_deg;
        s.augmentation.st_mm = self.st_mm;
        s.augmentation.noise_shapes = self.noise_shapes;
        s.augmentation.noise_max = self.noise_max;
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
    #[arg(long, default_value_t = TrainSettings::DEFAULT.seed)]
    seed: u64,
    /// Output model file.
    #[arg(long, default_value = "actor.ferns")]
    out: PathBuf,
    /// Print a JSON report instead of text.
    #[arg(long)]
    json: bool,
    /// Train in-process without the element graph (same result; for profiling).
    #[arg(long)]
    direct: bool,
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

/// One line on stderr when a phase of training starts, for logs (the progress bars draw only
/// on a terminal).
fn phase(what: &str) {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        eprintln!("ferncap train: {what}");
    }
}

/// Refuses a job whose training set would not fit in memory, before hours of rendering: the
/// stored frames (at the sampling level) and the two appearance matrices of a stage (samples
/// × points × views, f32).
fn check_memory(pairs: u64, cams: &CameraRig, s: &TrainSettings) -> Result<(), String> {
    let (w, h) = cams.view_size();
    let shrink = 1u64 << (2 * s.sample_level);
    let frame = (u64::from(w) * u64::from(h) * cams.len() as u64).div_ceil(shrink);
    let a = &s.augmentation;
    let per_pair = (a.me + 6 * a.mr + 6 * a.mt) as u64;
    let samples = pairs.saturating_mul(per_pair);
    let rows = (s.points * cams.len()) as u64;
    let need = pairs
        .saturating_mul(frame)
        .saturating_add(samples.saturating_mul(rows).saturating_mul(8));
    let have = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map_or(16 << 30, |kb| kb * 1024);
    if need > have {
        return Err(format!(
            "this training set needs about {:.1} GB of memory ({pairs} pairs, {samples} \
             samples of {} points in {} views) and the machine has {:.1} GB: lower \
             --viewpoints, --combinations, --illuminations, --points or --me/--mr/--mt",
            need as f64 / 1e9,
            s.points,
            cams.len(),
            have as f64 / 1e9
        ));
    }
    Ok(())
}

/// A training job: the element graph `rigrender design=… ! ferntrain location=…`.
pub struct TrainJob<'a> {
    pub rig: &'a str,
    pub cameras: &'a str,
    pub design: Design,
    pub settings: TrainSettings,
    pub out: &'a std::path::Path,
    /// rigrender's render-options (empty: none).
    pub render_options: String,
}

/// What the training graph reported.
pub struct TrainOutcome {
    pub pairs: u64,
    pub samples: u64,
    pub train_seconds: f64,
    pub total_seconds: f64,
}

/// The graph's source: `rigrender` set to render `job`'s design.
fn training_source(job: &TrainJob<'_>) -> Result<gst::Element, Box<dyn std::error::Error>> {
    use gst::prelude::*;
    super::run::init_gst()?;
    let d = &job.design;
    let src = gst::ElementFactory::make("rigrender").build()?;
    let steps: Vec<String> = d.steps.iter().map(|(n, k)| format!("{n}:{k}")).collect();
    let lights = if d.kind == DesignKind::Lit && !d.light_pool.is_empty() {
        d.light_pool.join(",")
    } else {
        d.light.clone()
    };
    for (k, v) in [
        ("rig", job.rig.to_string()),
        ("cameras", job.cameras.to_string()),
        ("design", d.kind.to_string()),
        ("viewpoints", d.viewpoints.to_string()),
        ("seed", d.seed.to_string()),
        ("rotation-deg", d.rotation_deg.to_string()),
        ("lateral-mm", d.lateral_mm.to_string()),
        ("depth-mm", d.depth_mm.to_string()),
        ("variation", d.variation.to_string()),
    ] {
        src.set_property_from_str(k, &v);
    }
    if d.kind == DesignKind::Lit {
        src.set_property_from_str("illuminations", &d.illuminations.to_string());
        src.set_property_from_str("combination-share", &d.combination_share.to_string());
        src.set_property_from_str("light-mix", &d.light_mix.to_string());
    }
    if d.kind == DesignKind::Extended {
        src.set_property_from_str("combinations", &d.combinations.to_string());
    }
    // Always set: rigrender's own default (*:2) would replace an empty list.
    src.set_property_from_str(
        "steps",
        &if steps.is_empty() {
            "none".to_string()
        } else {
            steps.join(",")
        },
    );
    if !job.render_options.is_empty() {
        src.set_property("render-options", &job.render_options);
    }
    // A lit design's stage light (its first block's): rigrender's `lights` is its pool.
    if d.kind == DesignKind::Lit && d.light != "studio" {
        src.set_property("stage-light", &d.light);
    }
    if !(d.kind != DesignKind::Lit && d.light == "studio"
        || d.kind == DesignKind::Lit && d.light_pool.is_empty())
    {
        src.set_property_from_str("lights", &lights);
    }
    Ok(src)
}

/// Runs the offline element graph (rigrender ! ferntrain) with progress bars: rendering from
/// ferntrain's frame count, training from its `ferntrain-progress` messages.
pub fn train_job(job: &TrainJob<'_>) -> Result<TrainOutcome, Box<dyn std::error::Error>> {
    use gst::prelude::*;
    use gstferncap::common::{TrainDoneInfo, TrainProgressInfo};
    // (training_source initialises GStreamer)
    let src = training_source(job)?;
    let s = &job.settings;
    let sink = gst::ElementFactory::make("ferntrain").build()?;
    let a = &s.augmentation;
    for (k, v) in [
        ("location", job.out.display().to_string()),
        ("stages", s.stages.to_string()),
        ("ferns", s.ferns.to_string()),
        ("depth", s.depth.to_string()),
        ("points", s.points.to_string()),
        ("level", s.sample_level.to_string()),
        ("smoothing", s.smoothing.to_string()),
        ("local-norm", s.local_norm.to_string()),
        ("features", s.features.to_string()),
        ("selection", s.selection.to_string()),
        ("split", s.split.to_string()),
        ("me", a.me.to_string()),
        ("mr", a.mr.to_string()),
        ("mt", a.mt.to_string()),
        ("sr", a.sr_deg.to_string()),
        ("st", a.st_mm.to_string()),
        ("pair-radius", s.pair_radius_mm.to_string()),
        ("noise-shapes", a.noise_shapes.to_string()),
        ("noise-max", a.noise_max.to_string()),
        ("beta-balance", s.beta_balance.to_string()),
        ("eye-fraction", s.eye_fraction.to_string()),
        ("motion-fraction", s.motion_fraction.to_string()),
        ("intensity", s.intensity.to_string()),
        ("seed", s.seed.to_string()),
    ] {
        sink.set_property_from_str(k, &v);
    }
    let pipeline = gst::Pipeline::new();
    pipeline.add_many([&src, &sink])?;
    src.link(&sink)?;
    let rig = Rig::load(job.rig)?;
    let cams = CameraRig::load(job.cameras, rig.face_center())?;
    let pairs = job.design.pairs(&rig, &cams)?.len() as u64;
    check_memory(pairs, &cams, s)?;
    let render_bar = bar(pairs, "render");
    let train_bar = bar((s.stages * s.ferns) as u64, "train");
    train_bar.set_position(0);
    let t0 = Instant::now();
    // What the model file was before: ferntrain writes it at the very end, and an interrupt
    // in that window stops the pipeline before its done message is read.
    let before = file_stamp(job.out);
    let mut done: Option<TrainDoneInfo> = None;
    let mut rendering = true;
    let mut rendered = 0;
    phase(&format!("rendering {pairs} training pairs"));
    // An interrupt cancels (the pipeline goes to NULL, which stops ferntrain's training):
    // the model file is written only by a training that completes on the whole set.
    let result = super::run::run_pipeline_with(
        &pipeline,
        super::run::OnInterrupt::Cancel,
        std::time::Duration::from_secs(3600),
        |msg| {
            if rendering {
                rendered = sink.property::<u64>("frames").min(pairs);
                render_bar.set_position(rendered);
            }
            if let Some(msg) = msg
                && let gst::MessageView::Element(e) = msg.view()
                && let Some(st) = e.structure()
            {
                if let Some(p) = TrainProgressInfo::from_structure(st) {
                    if rendering {
                        rendering = false;
                        render_bar.finish();
                        phase(&format!(
                            "training on {pairs} pairs (T = {}, F = {})",
                            s.stages, s.ferns
                        ));
                    }
                    train_bar
                        .set_position((p.fraction * (s.stages * s.ferns) as f64).round() as u64);
                } else if let Some(d) = TrainDoneInfo::from_structure(st) {
                    done = Some(d);
                }
            }
        },
    );
    // An interrupt after the model was written, before its done message was read: the
    // (atomically replaced) file is a whole new model, and the run succeeded.
    if matches!(&result, Err(e) if e.downcast_ref::<Interrupted>().is_some())
        && done.is_none()
        && file_stamp(job.out) != before
        && let Ok(m) = model_file::load(job.out)
    {
        done = Some(TrainDoneInfo::of_model(
            &m,
            job.out,
            t0.elapsed().as_secs_f64(),
            false,
        ));
    }
    match result {
        // A model that was written before the interrupt took effect is complete.
        Err(e) if e.downcast_ref::<Interrupted>().is_some() && done.is_none() => {
            let what = if rendering {
                format!("while rendering ({rendered} of {pairs} pairs)")
            } else {
                "while training".to_string()
            };
            return Err(Interrupted(format!(
                "training cancelled {what}: no model written, {} is unchanged",
                job.out.display()
            ))
            .into());
        }
        Err(e) if done.is_none() => return Err(e),
        _ => {}
    }
    train_bar.finish();
    let d = done.ok_or("ferntrain finished without reporting a model")?;
    phase(&format!("wrote {}", d.location));
    Ok(TrainOutcome {
        pairs: d.pairs,
        samples: d.samples,
        train_seconds: d.seconds,
        total_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The modification time and length of `path`, or `None` where it does not exist.
fn file_stamp(path: &std::path::Path) -> Option<(std::time::SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

/// Trains `design` with the default regressor settings: used by `ferncap demo`.
pub fn train_graph(
    rig: &str,
    cameras: &str,
    design: Design,
    out: &std::path::Path,
) -> Result<TrainOutcome, Box<dyn std::error::Error>> {
    let job = TrainJob {
        rig,
        cameras,
        design,
        settings: TrainSettings::default(),
        out,
        render_options: String::new(),
    };
    train_job(&job)
}

pub fn run(a: TrainArgs) -> CliResult {
    let design = a.design.design(a.seed)?;
    let settings = a.regressor.settings(a.seed);
    settings.validate()?;
    let render = a.design.render_settings()?;
    if a.direct {
        return run_direct(a, design, settings, render);
    }
    let job = TrainJob {
        rig: &a.rig,
        cameras: &a.cameras,
        design,
        settings,
        out: &a.out,
        render_options: render.to_string(),
    };
    let o = train_job(&job)?;
    let size = std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0);
    let report = serde_json::json!({
        "model": a.out.display().to_string(),
        "rig": a.rig,
        "cameras": a.cameras,
        "design": job.design.kind,
        "render_options": job.render_options,
        "pairs": o.pairs,
        "samples": o.samples,
        "render_seconds": o.total_seconds - o.train_seconds,
        "train_seconds": o.train_seconds,
        "total_seconds": o.total_seconds,
        "bytes": size,
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        outln!(
            "trained {} on {}: N = {} pairs, M = {} samples; {:.1} s in all ({:.1} s training); wrote {} ({:.1} MB)",
            a.rig,
            a.cameras,
            o.pairs,
            o.samples,
            o.total_seconds,
            o.train_seconds,
            a.out.display(),
            size as f64 / 1e6
        );
    }
    Ok(())
}

/// `--direct`: the same in-process, without GStreamer (render, then train).
fn run_direct(
    a: TrainArgs,
    design: Design,
    settings: TrainSettings,
    render: RenderSettings,
) -> CliResult {
    let rig = Rig::load(&a.rig)?;
    let cams = CameraRig::load(&a.cameras, rig.face_center())?;
    let t0 = Instant::now();
    let pairs = design.pairs(&rig, &cams)?.len();
    check_memory(pairs as u64, &cams, &settings)?;
    // An interrupt stops training (the renders finish first: they are short) and nothing is
    // written.
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        super::run::on_interrupt(move || flag.store(true, std::sync::atomic::Ordering::SeqCst))?;
    }
    let pb = bar(pairs as u64, "render");
    let set = render_training_set(
        &rig,
        &cams,
        &design,
        &render,
        settings.sampling(),
        &|d, _| pb.set_position(d as u64),
    )?;
    pb.finish();
    let render_s = t0.elapsed().as_secs_f64();
    let shake = design.shake();
    let total = (settings.stages * settings.ferns) as u64;
    let pb = bar(total, "train");
    let t1 = Instant::now();
    let cancelled = || interrupted.load(std::sync::atomic::Ordering::SeqCst);
    if cancelled() {
        return Err(Interrupted(format!(
            "stopped after rendering: no model written, {} is unchanged",
            a.out.display()
        ))
        .into());
    }
    let model = match train_cancellable(&rig, &cams, &set, &settings, shake, &|p| {
        pb.set_position((p.stage * p.ferns + p.fern) as u64);
        if cancelled() {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    }) {
        Ok(m) => m,
        Err(ferncap_core::Error::Cancelled) => {
            return Err(Interrupted(format!(
                "training cancelled: no model written, {} is unchanged",
                a.out.display()
            ))
            .into());
        }
        Err(e) => return Err(e.into()),
    };
    pb.finish();
    let train_s = t1.elapsed().as_secs_f64();
    let mut model = model;
    let val = render_validation_set(&rig, &cams, &design, &render, settings.sampling())?;
    model.observability = ferncap_core::regress::observe::measure(
        &model,
        &val.states,
        &val.images,
        ferncap_core::track::TrackSettings::default(),
    )?;
    if cancelled() {
        return Err(Interrupted(format!(
            "training cancelled while measuring observability: no model written, {} is \
             unchanged",
            a.out.display()
        ))
        .into());
    }
    model_file::save(&model, &a.out)?;
    let size = std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0);
    let report = serde_json::json!({
        "model": a.out.display().to_string(),
        "rig": rig.name(),
        "cameras": cams.name,
        "design": design.kind,
        "render_options": render.to_string(),
        "pairs": model.report.pairs,
        "samples": model.report.samples,
        "render_seconds": render_s,
        "train_seconds": train_s,
        "total_seconds": render_s + train_s,
        "stage_error_mm": model.report.stage_error_mm,
        "bytes": size,
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        outln!(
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use gst::prelude::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        train: TrainArgs,
    }

    /// The range of a numeric property of `factory`.
    fn range(factory: &str, property: &str) -> (f64, f64) {
        let el = gst::ElementFactory::make(factory).build().unwrap();
        let p = el.find_property(property).unwrap();
        if let Some(p) = p.downcast_ref::<gst::glib::ParamSpecUInt>() {
            (p.minimum() as f64, p.maximum() as f64)
        } else if let Some(p) = p.downcast_ref::<gst::glib::ParamSpecInt>() {
            (p.minimum() as f64, p.maximum() as f64)
        } else if let Some(p) = p.downcast_ref::<gst::glib::ParamSpecDouble>() {
            (p.minimum(), p.maximum())
        } else {
            panic!("{factory}.{property} is not numeric")
        }
    }

    /// Every numeric `ferncap train` option that becomes an element property accepts exactly
    /// that property's range, so the graph never gets a value it would panic on.
    #[test]
    fn train_options_have_the_ranges_of_the_element_properties() {
        super::super::run::init_gst().unwrap();
        let parses = |opt: &str, v: f64| {
            let v = if v.fract() == 0.0 && v.abs() < 1e15 {
                format!("{}", v as i64)
            } else {
                format!("{v}")
            };
            Cli::try_parse_from(["t", opt, &v]).is_ok()
        };
        // (option, element, property, integer); illuminations and combinations use 0 and -1
        // as "the design's default" in the element, which the options express by absence.
        for (opt, factory, prop, int) in [
            ("--stages", "ferntrain", "stages", true),
            ("--ferns", "ferntrain", "ferns", true),
            ("--depth", "ferntrain", "depth", true),
            ("--points", "ferntrain", "points", true),
            ("--level", "ferntrain", "level", true),
            ("--me", "ferntrain", "me", true),
            ("--mr", "ferntrain", "mr", true),
            ("--mt", "ferntrain", "mt", true),
            ("--sr-deg", "ferntrain", "sr", false),
            ("--st-mm", "ferntrain", "st", false),
            ("--pair-radius-mm", "ferntrain", "pair-radius", false),
            ("--noise-shapes", "ferntrain", "noise-shapes", true),
            ("--noise-max", "ferntrain", "noise-max", false),
            ("--beta-balance", "ferntrain", "beta-balance", false),
            ("--eye-fraction", "ferntrain", "eye-fraction", false),
            ("--motion-fraction", "ferntrain", "motion-fraction", false),
            ("--smoothing", "ferntrain", "smoothing", true),
            ("--local-norm", "ferntrain", "local-norm", true),
            ("--viewpoints", "rigrender", "viewpoints", true),
            ("--rotation-deg", "rigrender", "rotation-deg", false),
            ("--lateral-mm", "rigrender", "lateral-mm", false),
            ("--depth-mm", "rigrender", "depth-mm", false),
        ] {
            let (lo, hi) = range(factory, prop);
            assert!(parses(opt, lo) && parses(opt, hi), "{opt}: {lo}..{hi}");
            let step = if int { 1.0 } else { hi.abs().max(1.0) * 1e-3 };
            assert!(!parses(opt, hi + step), "{opt} accepts {}", hi + step);
            assert!(!parses(opt, lo - step), "{opt} accepts {}", lo - step);
        }
        let (_, hi) = range("rigrender", "illuminations");
        assert!(parses("--illuminations", hi) && !parses("--illuminations", hi + 1.0));
        let (_, hi) = range("rigrender", "combinations");
        assert!(parses("--combinations", hi) && !parses("--combinations", hi + 1.0));
        for opt in ["--sr-deg", "--st-mm", "--rotation-deg", "--pair-radius-mm"] {
            for bad in ["NaN", "inf", "-inf"] {
                assert!(Cli::try_parse_from(["t", opt, bad]).is_err(), "{opt} {bad}");
            }
        }
    }

    /// With no options, `ferncap train` trains with core's defaults ([`TrainSettings`],
    /// [`Design::new`]), which are written nowhere else.
    #[test]
    fn defaults_are_cores() {
        let cli = Cli::try_parse_from(["train"]).unwrap();
        let a = &cli.train;
        assert_eq!(a.seed, TrainSettings::default().seed);
        assert_eq!(a.regressor.settings(a.seed), TrainSettings::default());
        let mut want = Design::new(ferncap_core::dataset::design::DEFAULT_KIND);
        assert_eq!(want.kind, DesignKind::Lit, "the production design");
        want.seed = a.seed;
        assert_eq!(a.design.design(a.seed).unwrap(), want);
    }

    /// The graph renders a lit design's first block under `--light` (it used to be studio
    /// whatever `--light` said), and its pool under `--light-pool`.
    #[test]
    fn the_graph_takes_the_lit_designs_stage_light() {
        let source = |args: &[&str]| {
            let cli = Cli::try_parse_from(args).unwrap();
            let a = &cli.train;
            let job = TrainJob {
                rig: &a.rig,
                cameras: &a.cameras,
                design: a.design.design(a.seed).unwrap(),
                settings: a.regressor.settings(a.seed),
                out: &a.out,
                render_options: String::new(),
            };
            let src = training_source(&job).unwrap();
            (
                src.property::<Option<String>>("stage-light"),
                src.property::<Option<String>>("lights"),
            )
        };
        assert_eq!(
            source(&[
                "train",
                "--light",
                "dim",
                "--light-pool",
                "overhead,side-left"
            ]),
            (Some("dim".into()), Some("overhead,side-left".into()))
        );
        assert_eq!(
            source(&["train", "--light", "dim"]),
            (Some("dim".into()), None)
        );
        // the default stage light is rigrender's own
        assert_eq!(source(&["train"]), (None, None));
        // basic renders under its one light, from `lights`
        assert_eq!(
            source(&["train", "--design", "basic", "--light", "dim"]),
            (None, Some("dim".into()))
        );
    }
}
