//! `ferncap eval`: track a test performance, or footage with its truth, and measure the
//! error against the truth.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;
use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::Design;
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::eval::{FrameSource, ImageFolder, RenderedFrames, evaluate_frames};
use ferncap_core::filter::{FilterMethod, FilterSettings, OneEuro};
use ferncap_core::regress::{Model, model_file};
use ferncap_core::render::{Lighting, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::track::{Fusion, TrackSettings};

use super::train::bar;
use super::{CliResult, args};

#[derive(Args)]
pub struct EvalArgs {
    /// Model file from `ferncap train`.
    #[arg(long)]
    model: PathBuf,
    /// A performance file (JSON), `seed=N` (camera shake), `depth=N` (depth motion), `rom`
    /// (range of motion: every blendshape 0 → 1 → 0 in turn) or `holds` (every blendshape
    /// held at 0.3 and 0.7, static).
    #[arg(long, default_value = "seed=1")]
    performance: String,
    /// Rig to render (default: the one the model was trained on).
    #[arg(long)]
    rig: Option<String>,
    /// Light of the performance: a preset or probe (default: the performance's own).
    #[arg(long)]
    light: Option<String>,
    /// Frames of a generated performance (a number), or footage to score against --truth: a
    /// recording (Matroska/FFV1 of stacked GRAY8 views, as the record template writes, or
    /// any video GStreamer decodes) or a folder of images (NNNNNN.png stacked views, or
    /// NNNNNN_V.png one per view).
    #[arg(long, default_value = "830")]
    frames: Frames,
    /// The truth of --frames footage: a state file (JSON lines of states, one per frame, as
    /// `ferncap performance export` writes).
    #[arg(long)]
    truth: Option<PathBuf>,
    /// The cameras the frames were taken with, where they are not the model's (as many
    /// views): tracking samples through them.
    #[arg(long)]
    cameras: Option<String>,
    /// Rendered frames: what real capture adds, `key=value,…` (see the README).
    #[arg(long, default_value = "")]
    render_options: String,
    /// Rendered frames: render through these cameras, not the ones tracking uses (a
    /// calibration error).
    #[arg(long)]
    render_cameras: Option<String>,
    #[command(flatten)]
    track: TrackArgs,
    #[command(flatten)]
    filter: FilterArgs,
    /// Track every blendshape, ignoring the model's observability (unobserved blendshapes
    /// are otherwise held at 0).
    #[arg(long)]
    all_blendshapes: bool,
    /// Write the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write the per-frame errors as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the performance (JSON) here, so it can be re-rendered.
    #[arg(long)]
    write_performance: Option<PathBuf>,
    /// Draw true against estimated weight over time, one small panel per blendshape, to
    /// this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print only the summary lines, not the per-blendshape table.
    #[arg(long)]
    brief: bool,
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        eval: EvalArgs,
    }

    /// With no options, eval tracks with core's defaults (written once, in
    /// [`TrackSettings::DEFAULT`] and [`FilterSettings`]).
    #[test]
    fn defaults_are_cores() {
        let cli = Cli::try_parse_from(["eval", "--model", "m.ferns"]).unwrap();
        assert_eq!(cli.eval.track.settings(), TrackSettings::default());
        assert_eq!(
            cli.eval.filter.settings().unwrap(),
            FilterSettings::default()
        );
        let cli = Cli::try_parse_from(["eval", "--model", "m", "--fusion", "median"]).unwrap();
        assert_eq!(cli.eval.track.settings().fusion, Fusion::Median);
        assert!(Cli::try_parse_from(["eval", "--model", "m", "--fusion", "mode"]).is_err());
    }
}

/// `--frames`: a frame count, or footage.
#[derive(Clone, Debug)]
pub enum Frames {
    Count(usize),
    Footage(PathBuf),
}

impl std::str::FromStr for Frames {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.is_empty() {
            return Err("expected a frame count or a recording or folder".into());
        }
        Ok(match s.parse::<usize>() {
            Ok(n) => Frames::Count(n),
            Err(_) => Frames::Footage(PathBuf::from(s)),
        })
    }
}

/// The tracker's settings, shared by `eval`, `bench` and `experiment robustness` / `loss` (defaults: core's
/// [`TrackSettings::DEFAULT`]).
#[derive(Args, Clone, Debug)]
pub struct TrackArgs {
    /// le: expression seeds per frame (0 to 1000).
    #[arg(long, default_value_t = TrackSettings::DEFAULT.le, allow_negative_numbers = true, value_parser = args::count(0usize, 1000))]
    pub le: usize,
    /// lT: transform seeds per frame (0 to 1000).
    #[arg(long, default_value_t = TrackSettings::DEFAULT.lt, allow_negative_numbers = true, value_parser = args::count(0usize, 1000))]
    pub lt: usize,
    /// Fusion of the regressions: mean (the paper's) or median.
    #[arg(long, default_value_t = TrackSettings::DEFAULT.fusion)]
    pub fusion: Fusion,
    /// Refinement regressions from the fused state (0: the paper's single pass).
    #[arg(long, default_value_t = TrackSettings::DEFAULT.refine)]
    pub refine: usize,
    /// Cascade passes of every regression (1: the paper's).
    #[arg(long, default_value_t = TrackSettings::DEFAULT.passes)]
    pub passes: usize,
    /// The cascade stage (0-based) the passes after the first start at (0: the whole cascade).
    #[arg(long, default_value_t = TrackSettings::DEFAULT.later_passes_from)]
    pub later_passes_from: usize,
    /// Stream raw weights, without shrinking each by the model's noise floor.
    #[arg(long)]
    pub no_noise_floor: bool,
    /// The noise gate's τ as a multiple of each blendshape's measured floor (higher: fewer
    /// spurious weights, small real ones read 0 more often).
    #[arg(long, default_value_t = TrackSettings::DEFAULT.noise_floor_scale)]
    pub noise_floor_scale: f32,
    /// Stream eyeWide and gaze as regressed under a closed eyelid, instead of no eyeWide and
    /// the gaze held from while the eye was open.
    #[arg(long)]
    pub no_closed_eyes: bool,
    /// Score every view whole in the appearance check, so that a hand over one camera's
    /// view loses tracking, instead of scoring that view over its visible part.
    #[arg(long)]
    pub no_partial_occlusion: bool,
    /// The paper's fusion: the rig transform over every regression as it converged,
    /// instead of from the expression seeds, which start at the previous pose.
    #[arg(long)]
    pub pose_from_all_seeds: bool,
}

impl TrackArgs {
    /// The tracking settings of the options.
    pub fn settings(&self) -> TrackSettings {
        TrackSettings {
            le: self.le,
            lt: self.lt,
            fusion: self.fusion,
            refine: self.refine,
            passes: self.passes,
            later_passes_from: self.later_passes_from,
            noise_floor: !self.no_noise_floor,
            noise_floor_scale: self.noise_floor_scale,
            closed_eyes: !self.no_closed_eyes,
            partial_occlusion: !self.no_partial_occlusion,
            pose_from_expression_seeds: !self.pose_from_all_seeds,
            ..TrackSettings::default()
        }
    }
}

/// The temporal filter, shared by `eval` and `experiment`.
#[derive(Args, Clone, Debug)]
pub struct FilterArgs {
    /// Temporal filter: adaptive (One Euro on the weights, constant acceleration on the pose; the
    /// default), one-euro (adaptive low-pass on all), gaussian (the paper's half-Gaussian and
    /// bilateral filter) or off.
    #[arg(long, default_value_t = FilterSettings::default().method)]
    pub filter: FilterMethod,
    /// gaussian: σt, frames.
    #[arg(long, default_value_t = FilterSettings::default().sigma_t)]
    pub sigma_t: f32,
    /// gaussian: σv of the blend weights.
    #[arg(long, default_value_t = FilterSettings::default().sigma_v)]
    pub sigma_v: f32,
    /// one-euro: cutoff of the blend weights when still, Hz.
    #[arg(long, default_value_t = FilterSettings::default().weights.min_cutoff_hz)]
    pub weights_cutoff: f32,
    /// one-euro: cutoff added per weight/s of speed, Hz.
    #[arg(long, default_value_t = FilterSettings::default().weights.beta)]
    pub weights_beta: f32,
    /// one-euro: cutoff of the translation when still, Hz.
    #[arg(long, default_value_t = FilterSettings::default().translation.min_cutoff_hz)]
    pub translation_cutoff: f32,
    /// one-euro: cutoff added per mm/s of translation speed, Hz.
    #[arg(long, default_value_t = FilterSettings::default().translation.beta)]
    pub translation_beta: f32,
    /// one-euro: cutoff of the rotation when still, Hz.
    #[arg(long, default_value_t = FilterSettings::default().rotation.min_cutoff_hz)]
    pub rotation_cutoff: f32,
    /// one-euro: cutoff added per rad/s of rotation speed, Hz.
    #[arg(long, default_value_t = FilterSettings::default().rotation.beta)]
    pub rotation_beta: f32,
    /// adaptive: position gain α of the pose filter on the translation, in (0, 1].
    #[arg(long, default_value_t = FilterSettings::default().translation_gain)]
    pub translation_gain: f32,
    /// adaptive: position gain α of the pose filter on the rotation, in (0, 1].
    #[arg(long, default_value_t = FilterSettings::default().rotation_gain)]
    pub rotation_gain: f32,
    /// adaptive: a constant-velocity pose filter (α-β) instead of the default
    /// constant-acceleration one (α-β-γ).
    #[arg(long)]
    pub constant_velocity: bool,
    /// adaptive: position gain α of the pose filter's second stage, which filters the
    /// first's output, in (0, 1] (1: one stage).
    #[arg(long, default_value_t = FilterSettings::default().pose_second_gain)]
    pub pose_second_gain: f32,
}

impl FilterArgs {
    pub fn settings(&self) -> Result<FilterSettings, Box<dyn std::error::Error>> {
        let d = FilterSettings::default();
        let s = FilterSettings {
            method: self.filter,
            sigma_t: self.sigma_t,
            sigma_v: self.sigma_v,
            weights: OneEuro {
                min_cutoff_hz: self.weights_cutoff,
                beta: self.weights_beta,
                ..d.weights
            },
            translation: OneEuro {
                min_cutoff_hz: self.translation_cutoff,
                beta: self.translation_beta,
                ..d.translation
            },
            rotation: OneEuro {
                min_cutoff_hz: self.rotation_cutoff,
                beta: self.rotation_beta,
                ..d.rotation
            },
            translation_gain: self.translation_gain,
            rotation_gain: self.rotation_gain,
            acceleration: !self.constant_velocity,
            pose_second_gain: self.pose_second_gain,
            ..d
        };
        s.validate()?;
        Ok(s)
    }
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
    let mut model = model_file::load(&a.model)?;
    if a.all_blendshapes {
        model.observability.clear();
    }
    let rig_spec = a.rig.clone().unwrap_or_else(|| model.rig_source.clone());
    let rig = Rig::load(&rig_spec).map_err(|e| {
        format!(
            "{e} (the model was trained on rig {:?}; give it with --rig)",
            model.rig_source
        )
    })?;
    if let Some(spec) = &a.cameras {
        let cams = CameraRig::load(spec, rig.face_center())
            .and_then(|c| c.validate().map(|_| c))
            .map_err(|e| format!("--cameras: {e}"))?;
        if cams.len() != model.cameras.len() {
            return Err(format!(
                "--cameras {spec}: {} cameras, but the model was trained for {}",
                cams.len(),
                model.cameras.len()
            )
            .into());
        }
        model.cameras = cams;
    }
    let model = Arc::new(model);
    let track = a.track.settings();
    let mut filter = a.filter.settings()?;
    let names = rig.blendshape_names();
    let r = match (&a.frames, &a.truth) {
        (Frames::Footage(path), Some(truth)) => {
            let truth = Performance::load_truth(truth, &names, "(footage)")?;
            filter.fps = truth.fps;
            let mut source: Box<dyn FrameSource> = if path.is_dir() {
                Box::new(ImageFolder::open(path, &model.cameras)?)
            } else {
                Box::new(super::frames::DecodedFrames::open(path, &model.cameras)?)
            };
            let pb = bar(truth.len() as u64, "eval");
            let r = evaluate_frames(
                model.clone(),
                &rig,
                &truth,
                &mut *source,
                track,
                filter,
                &|d, _| pb.set_position(d as u64),
            )?;
            pb.finish();
            r
        }
        (Frames::Footage(p), None) => {
            return Err(format!(
                "--frames {}: footage needs its truth (--truth states.jsonl)",
                p.display()
            )
            .into());
        }
        (Frames::Count(_), Some(_)) => {
            return Err(
                "--truth scores footage: give the recording or folder with --frames".into(),
            );
        }
        (Frames::Count(n), None) => {
            let perf = performance(&a.performance, *n, &model)?;
            if let Some(p) = &a.write_performance {
                std::fs::write(p, perf.to_json()).map_err(|e| format!("{}: {e}", p.display()))?;
            }
            let light = Lighting::load(a.light.as_deref().unwrap_or(&perf.light))?;
            let settings: RenderSettings = a
                .render_options
                .parse()
                .map_err(|e| format!("--render-options: {e}"))?;
            let cams = match &a.render_cameras {
                Some(spec) => CameraRig::load(spec, rig.face_center())?,
                None => model.cameras.clone(),
            };
            if cams.len() != model.cameras.len() || cams.view_size() != model.cameras.view_size() {
                return Err("--render-cameras must have the model's views and view size".into());
            }
            let perf = perf.for_rig(&names)?;
            let lights = [light];
            let mut source = RenderedFrames::new(&rig, &perf, &cams, &lights, &settings)?;
            let pb = bar(perf.len() as u64, "eval");
            let r = evaluate_frames(
                model.clone(),
                &rig,
                &perf,
                &mut source,
                track,
                filter,
                &|d, _| pb.set_position(d as u64),
            )?;
            pb.finish();
            r
        }
    };
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&r)?)
            .map_err(|e| format!("{}: {e}", p.display()))?;
    }
    if let Some(p) = &a.csv {
        std::fs::write(p, r.csv()).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    outln!(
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
    let lag = ferncap_core::filter::lag(filter);
    outln!(
        "filtered ({}; lag in frames: step {:.1} / {:.1}, ramp {:.1} / {:.1} for weights / translation): mean {:.3} mm, jitter {:.3} mm; lost {} frames, {} partially occluded; tracking {:.2} ms/frame; weight error {:.3} (rest {:.3})",
        filter.method,
        lag.step_weight,
        lag.step_translation,
        lag.ramp_weight,
        lag.ramp_translation,
        r.filtered.mean_mm,
        r.filtered.jitter_mm,
        r.lost_frames,
        r.occluded_frames,
        r.track_ms,
        r.raw.weight_mae,
        r.rest.weight_mae
    );
    outln!(
        "confidence: mean {:.3}; Spearman ρ with the per-frame error {} (−1: confidence falls as the error rises)",
        r.confidence.mean,
        opt(r.confidence.spearman_error, 3)
    );
    print_weights(&r, a.brief);
    if let Some(p) = &a.plot {
        super::plot::weights_over_time(
            p,
            &format!(
                "{} on {}: true (grey) and estimated (red) weights",
                r.performance, r.cameras
            ),
            &r.weight_frames,
        )?;
        outln!("wrote {}", p.display());
    }
    Ok(())
}

fn opt(v: Option<f32>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

/// The weight scores as an animator reads them: a summary line per kind, then a table.
pub fn print_weights(r: &ferncap_core::eval::EvalReport, brief: bool) {
    let (w, f, rest) = (&r.weights, &r.filtered_weights, &r.rest_weights);
    outln!(
        "weights: MAE {:.4} (rest {:.4}, ratio {:.2}), spurious {:.3}, neutral sum {}{}, lowest r {}; filtered: MAE {:.4}, spurious {:.3}",
        w.mae,
        rest.mae,
        if rest.mae > 0.0 {
            w.mae / rest.mae
        } else {
            0.0
        },
        w.spurious,
        opt(w.neutral_sum, 3),
        match w.neutral_frames {
            0 => String::new(),
            1 => " (1 frame)".into(),
            n => format!(" ({n} frames)"),
        },
        opt(w.min_pearson, 3),
        f.mae,
        f.spurious
    );
    if let Some(g) = &r.gaze_deg {
        outln!(
            "gaze: mean error {:.2}° (filtered {:.2}°, rest {:.2}°); {:.2}° over the {} frames looking off centre",
            g.raw,
            g.filtered,
            g.rest,
            g.raw_off_centre,
            g.off_centre_frames
        );
    }
    if let Some(h) = &w.holds {
        outln!(
            "holds: held error {:.3}, spurious {:.3}, others' sum {:.3}, neutral sum {}",
            h.held_error,
            h.spurious,
            h.others_sum,
            opt(h.neutral_sum, 3)
        );
    }
    if brief {
        return;
    }
    if let Some(h) = &w.holds {
        outln!(
            "{:<18} {:>6} {:>8} {:>9} {:<18} {:>7}",
            "held",
            "value",
            "reading",
            "spurious",
            "(on)",
            "others"
        );
        for x in &h.readings {
            outln!(
                "{:<18} {:>6.2} {:>8.3} {:>9.3} {:<18} {:>7.3}",
                x.name,
                x.value,
                x.reading,
                x.spurious,
                x.spurious_name,
                x.others_sum
            );
        }
        return;
    }
    outln!(
        "{:<18} {:>7} {:>7} {:>6} {:>8} {:>8}",
        "blendshape",
        "MAE",
        "r",
        "peak",
        "reading",
        "at rest"
    );
    for s in &w.per_blendshape {
        outln!(
            "{:<18} {:>7.4} {:>7} {:>6} {:>8} {:>8}",
            s.name,
            s.mae,
            opt(s.pearson, 3),
            opt(s.peak, 2),
            opt(s.peak_reading, 3),
            opt(s.at_rest, 3)
        );
    }
}
