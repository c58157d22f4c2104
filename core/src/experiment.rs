//! The paper's experiments (§6.2), reproduced: each trains regressors for several variants
//! (camera rigs, feature kinds) over several training seeds and evaluates every one on the
//! same test performances.
//!
//! - `mono-vs-stereo` (Fig. 5): mono-front against helmet-wide stereo, `basic` design, on a
//!   shake performance (`seed=N`) and a depth performance (`depth=N`).
//! - `baselines` (Fig. 8): helmet-narrow, helmet-wide and helmet-oblique, on two shake
//!   performances (`seed=1`, `seed=2`).
//! - `features` (§4.1.1): multi-dimensional ferns (ferncap's selection and split, and the
//!   paper's as printed, [`crate::regress::Selection`]) against the stacked 1-D baseline, on
//!   helmet-wide, on the same two shake performances and a depth performance.

use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::camera::CameraRig;
use crate::dataset::design::{Design, DesignKind, render_training_set};
use crate::dataset::performance::{Performance, PerformanceSpec};
use crate::eval::{EvalReport, evaluate};
use crate::filter::FilterSettings;
use crate::regress::train::train;
use crate::regress::{FeatureKind, Selection, Split, TrainSettings};
use crate::render::{Lighting, RenderSettings};
use crate::rig::Rig;
use crate::track::TrackSettings;
use crate::{Error, Result};

/// One thing compared in an experiment.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Variant {
    pub label: String,
    pub cameras: String,
    pub design: Design,
    pub settings: TrainSettings,
}

/// An experiment: variants × test performances.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Experiment {
    pub name: String,
    pub variants: Vec<Variant>,
    /// Performance specs (`seed=N`, `depth=N`).
    pub performances: Vec<String>,
}

/// Names of the experiments.
pub const EXPERIMENTS: &[&str] = &["mono-vs-stereo", "baselines", "features"];

impl Experiment {
    /// The experiment `name` with `settings` as the training settings of every variant.
    pub fn new(name: &str, settings: &TrainSettings, design: &Design) -> Result<Self> {
        let v = |label: &str, cams: &str, features: FeatureKind| Variant {
            label: label.into(),
            cameras: cams.into(),
            design: design.clone(),
            settings: TrainSettings {
                features,
                ..settings.clone()
            },
        };
        let md = FeatureKind::Multiview;
        let (variants, performances) = match name {
            "mono-vs-stereo" => (
                vec![v("mono", "mono-front", md), v("stereo", "helmet-wide", md)],
                vec!["seed=1".into(), "depth=1".into()],
            ),
            "baselines" => (
                vec![
                    v("narrow", "helmet-narrow", md),
                    v("wide", "helmet-wide", md),
                    v("oblique", "helmet-oblique", md),
                ],
                vec!["seed=1".into(), "seed=2".into()],
            ),
            "features" => (
                vec![
                    v("multiview", "helmet-wide", md),
                    Variant {
                        label: "multiview-as-printed".into(),
                        settings: TrainSettings {
                            selection: Selection::Foreshortening,
                            split: Split::Random,
                            ..settings.clone()
                        },
                        ..v("", "helmet-wide", md)
                    },
                    v("stacked", "helmet-wide", FeatureKind::Stacked),
                ],
                vec!["seed=1".into(), "seed=2".into(), "depth=1".into()],
            ),
            _ => {
                return Err(Error::invalid(
                    "experiment",
                    format!("{name:?}: expected one of {}", EXPERIMENTS.join(", ")),
                ));
            }
        };
        Ok(Experiment {
            name: name.into(),
            variants,
            performances,
        })
    }
}

/// One trained variant (one training seed) and its evaluations.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Run {
    pub variant: String,
    pub cameras: String,
    pub seed: u64,
    pub render_seconds: f64,
    pub train_seconds: f64,
    pub pairs: usize,
    pub samples: usize,
    /// One report per performance, in the experiment's order.
    pub reports: Vec<EvalReport>,
}

/// Progress of an experiment, for a progress display.
#[derive(Clone, Debug)]
pub enum ExperimentProgress {
    Training {
        variant: String,
        seed: u64,
    },
    Evaluating {
        variant: String,
        seed: u64,
        performance: String,
        frame: usize,
        frames: usize,
    },
}

/// Runs every variant for every seed; frames per performance as given.
pub fn run(
    exp: &Experiment,
    rig: &Rig,
    seeds: &[u64],
    frames: usize,
    light: &str,
    progress: &(dyn Fn(ExperimentProgress) + Sync),
) -> Result<Vec<Run>> {
    let lighting = Lighting::load(light)?;
    let render = RenderSettings::default();
    let mut runs = Vec::new();
    for v in &exp.variants {
        let cams = CameraRig::load(&v.cameras, rig.face_center())?;
        for &seed in seeds {
            progress(ExperimentProgress::Training {
                variant: v.label.clone(),
                seed,
            });
            let design = Design {
                seed,
                ..v.design.clone()
            };
            let settings = TrainSettings {
                seed,
                ..v.settings.clone()
            };
            let t0 = Instant::now();
            let set = render_training_set(
                rig,
                &cams,
                &design,
                &render,
                settings.sampling(),
                &|_, _| {},
            )?;
            let render_seconds = t0.elapsed().as_secs_f64();
            let shake = design.shake();
            let t1 = Instant::now();
            let model = Arc::new(train(rig, &cams, &set, &settings, shake, &|_| {})?);
            let train_seconds = t1.elapsed().as_secs_f64();
            drop(set);
            let mut reports = Vec::new();
            for p in &exp.performances {
                let mut spec = PerformanceSpec::parse(p)
                    .ok_or_else(|| Error::invalid("performance", p.clone()))?;
                spec.frames = frames;
                let perf = Performance::generate(
                    &spec,
                    &rig.blendshape_names(),
                    &design,
                    cams.depth_axis(),
                );
                let cb = |frame: usize, n: usize| {
                    progress(ExperimentProgress::Evaluating {
                        variant: v.label.clone(),
                        seed,
                        performance: p.clone(),
                        frame,
                        frames: n,
                    })
                };
                reports.push(evaluate(
                    model.clone(),
                    rig,
                    &perf,
                    &lighting,
                    &render,
                    TrackSettings::default(),
                    FilterSettings::default(),
                    &cb,
                )?);
            }
            runs.push(Run {
                variant: v.label.clone(),
                cameras: v.cameras.clone(),
                seed,
                render_seconds,
                train_seconds,
                pairs: model.report.pairs,
                samples: model.report.samples,
                reports,
            });
        }
    }
    Ok(runs)
}

/// Means over seeds of one variant on one performance.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct VariantSummary {
    pub variant: String,
    pub performance: String,
    pub seeds: usize,
    pub mean_mm: f32,
    pub rest_mean_mm: f32,
    pub ratio_to_rest: f32,
    pub median_mm: f32,
    pub p95_mm: f32,
    pub rotation_deg: f32,
    pub depth_mm: f32,
    pub lateral_mm: f32,
    pub jitter_mm: f32,
    pub filtered_mean_mm: f32,
    pub filtered_jitter_mm: f32,
    pub train_seconds: f64,
    pub track_ms: f64,
}

/// Averages runs over seeds, per variant and performance.
pub fn summarize(exp: &Experiment, runs: &[Run]) -> Vec<VariantSummary> {
    let mut out = Vec::new();
    for v in &exp.variants {
        for (pi, p) in exp.performances.iter().enumerate() {
            let rs: Vec<(&Run, &EvalReport)> = runs
                .iter()
                .filter(|r| r.variant == v.label)
                .filter_map(|r| r.reports.get(pi).map(|e| (r, e)))
                .collect();
            if rs.is_empty() {
                continue;
            }
            let n = rs.len() as f32;
            let avg =
                |f: &dyn Fn(&EvalReport) -> f32| rs.iter().map(|(_, e)| f(e)).sum::<f32>() / n;
            out.push(VariantSummary {
                variant: v.label.clone(),
                performance: p.clone(),
                seeds: rs.len(),
                mean_mm: avg(&|e| e.raw.mean_mm),
                rest_mean_mm: avg(&|e| e.rest_mean_mm),
                ratio_to_rest: avg(&|e| e.ratio_to_rest),
                median_mm: avg(&|e| e.raw.median_mm),
                p95_mm: avg(&|e| e.raw.p95_mm),
                rotation_deg: avg(&|e| e.raw.rotation_deg),
                depth_mm: avg(&|e| e.raw.depth_mm),
                lateral_mm: avg(&|e| e.raw.lateral_mm),
                jitter_mm: avg(&|e| e.raw.jitter_mm),
                filtered_mean_mm: avg(&|e| e.filtered.mean_mm),
                filtered_jitter_mm: avg(&|e| e.filtered.jitter_mm),
                train_seconds: rs.iter().map(|(r, _)| r.train_seconds).sum::<f64>() / n as f64,
                track_ms: rs.iter().map(|(_, e)| e.track_ms).sum::<f64>() / n as f64,
            });
        }
    }
    out
}

/// The default design of the experiments (basic, as in Figs. 5 and 8).
pub fn default_design() -> Design {
    Design::new(DesignKind::Basic)
}
