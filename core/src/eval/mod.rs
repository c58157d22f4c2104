//! Error metrics and evaluation on test performances (§6.2).
//!
//! The per-frame error is the mean distance, over the sample-region vertices, between the
//! estimated and the true mesh in rig space (R x + t), in mm: the paper's per-frame mean
//! vertex error. Rotation error is the angle between the two rotations; translation error is
//! split into its component along the camera rig's depth axis and the lateral rest. Jitter is
//! the mean magnitude of the second temporal difference of the per-vertex error vectors
//! (est − true), mm: what a viewer sees as shaking. The rest pose (neutral at identity every
//! frame) gives every error a scale.
//!
//! The weights an animation tool receives are scored on their own ([`weights`]): per
//! blendshape MAE, correlation and held-peak reading, the largest spurious weight, the
//! neutral-frame sum, and hold readings on static holds. Per-frame confidence is scored
//! against per-frame error ([`confidence`]).
//!
//! The frames come from a [`FrameSource`] ([`frames`]): ferncap's own renders
//! ([`evaluate`]), or any footage with a truth ([`evaluate_frames`]); the scoring is the same.

pub mod confidence;
pub mod frames;
pub mod weights;

use std::sync::Arc;
use std::time::Instant;

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraRig;
use crate::dataset::performance::Performance;
use crate::filter::{FilterSettings, TemporalFilter};
use crate::regress::Model;
use crate::render::{Lighting, RenderSettings};
use crate::rig::Rig;
use crate::state::FaceState;
use crate::track::{TrackSettings, Tracker};
use crate::{Error, Result};
pub use confidence::ConfidenceSummary;
pub use frames::{FrameSource, ImageFolder, RenderedFrames};
pub use weights::{WeightFrames, WeightSummary};

/// Deforms only the sample-region vertices (or another subset), fast, into rig space.
pub struct RegionDeformer {
    base: Vec<Vec3>,
    /// `[j][r]`.
    deltas: Vec<Vec3>,
    count: usize,
}

impl RegionDeformer {
    /// The deformer of the rig's sample region.
    pub fn new(rig: &Rig) -> Self {
        Self::of_vertices(rig, rig.sample_region())
    }

    /// The deformer of `vertices` (rig vertex indices), in that order.
    pub fn of_vertices(rig: &Rig, vertices: &[u32]) -> Self {
        let base = vertices
            .iter()
            .map(|&v| rig.neutral()[v as usize])
            .collect();
        let mut deltas = Vec::with_capacity(vertices.len() * rig.blendshape_count());
        for b in rig.blendshapes() {
            let dense = b.to_dense(rig.vertex_count());
            deltas.extend(vertices.iter().map(|&v| dense[v as usize]));
        }
        RegionDeformer {
            base,
            deltas,
            count: vertices.len(),
        }
    }

    /// Blendshape `j`'s delta at vertex `k` of the deformer (head frame, mm).
    #[inline]
    pub fn delta(&self, j: usize, k: usize) -> Vec3 {
        self.deltas[j * self.count + k]
    }

    /// The deformer's vertices of `s` in rig space.
    pub fn positions(&self, s: &FaceState, out: &mut Vec<Vec3>) {
        out.clear();
        out.extend_from_slice(&self.base);
        for (j, &w) in s.weights.iter().enumerate() {
            if w != 0.0 {
                for (p, d) in out
                    .iter_mut()
                    .zip(&self.deltas[j * self.count..(j + 1) * self.count])
                {
                    *p += w * *d;
                }
            }
        }
        for p in out.iter_mut() {
            *p = s.rotation * *p + s.translation;
        }
    }
}

/// Errors of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameError {
    pub vertex_mm: f32,
    /// Mean absolute blend-weight error.
    pub weight_mae: f32,
    pub rotation_deg: f32,
    pub depth_mm: f32,
    pub lateral_mm: f32,
}

pub fn frame_error(
    est: &[Vec3],
    truth: &[Vec3],
    e: &FaceState,
    t: &FaceState,
    depth_axis: Vec3,
) -> FrameError {
    let vertex_mm = est
        .iter()
        .zip(truth)
        .map(|(a, b)| (*a - *b).length())
        .sum::<f32>()
        / est.len().max(1) as f32;
    let dt = e.translation - t.translation;
    let depth = dt.dot(depth_axis);
    let nb = e.weights.len().max(1) as f32;
    let weight_mae = e
        .weights
        .iter()
        .zip(&t.weights)
        .map(|(a, b)| (a - b).abs())
        .sum::<f32>()
        / nb;
    FrameError {
        vertex_mm,
        weight_mae,
        rotation_deg: e.rotation.angle_between(t.rotation).to_degrees(),
        depth_mm: depth.abs(),
        lateral_mm: (dt - depth * depth_axis).length(),
    }
}

/// Summary statistics of a sequence of frame errors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub frames: usize,
    pub mean_mm: f32,
    pub median_mm: f32,
    pub p95_mm: f32,
    /// Mean rotation error, degrees.
    pub rotation_deg: f32,
    /// Mean depth-translation error, mm.
    pub depth_mm: f32,
    /// Mean lateral-translation error, mm.
    pub lateral_mm: f32,
    /// Mean |second temporal difference| of the per-vertex error, mm.
    pub jitter_mm: f32,
    /// Mean absolute blend-weight error (what an animation tool receives).
    #[serde(default)]
    pub weight_mae: f32,
}

fn percentile(sorted: &[f32], p: f32) -> f32 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f32 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Accumulates frame errors and jitter.
#[derive(Default)]
pub struct Accumulator {
    errors: Vec<FrameError>,
    /// The last two per-vertex error fields, for the second difference.
    prev: [Vec<Vec3>; 2],
    jitter_sum: f64,
    jitter_n: usize,
}

impl Accumulator {
    pub fn push(
        &mut self,
        est: &[Vec3],
        truth: &[Vec3],
        e: &FaceState,
        t: &FaceState,
        depth_axis: Vec3,
    ) -> FrameError {
        let fe = frame_error(est, truth, e, t, depth_axis);
        self.errors.push(fe);
        let d: Vec<Vec3> = est.iter().zip(truth).map(|(a, b)| *a - *b).collect();
        if !self.prev[0].is_empty() && !self.prev[1].is_empty() {
            let j: f32 = d
                .iter()
                .zip(&self.prev[0])
                .zip(&self.prev[1])
                .map(|((a, b), c)| (*a - 2.0 * *b + *c).length())
                .sum::<f32>()
                / d.len().max(1) as f32;
            self.jitter_sum += j as f64;
            self.jitter_n += 1;
        }
        self.prev.swap(0, 1);
        self.prev[0] = d;
        fe
    }

    pub fn summary(&self) -> Summary {
        let n = self.errors.len();
        let mut v: Vec<f32> = self.errors.iter().map(|e| e.vertex_mm).collect();
        v.sort_by(f32::total_cmp);
        let mean =
            |f: fn(&FrameError) -> f32| self.errors.iter().map(f).sum::<f32>() / n.max(1) as f32;
        Summary {
            frames: n,
            mean_mm: mean(|e| e.vertex_mm),
            median_mm: percentile(&v, 0.5),
            p95_mm: percentile(&v, 0.95),
            rotation_deg: mean(|e| e.rotation_deg),
            depth_mm: mean(|e| e.depth_mm),
            lateral_mm: mean(|e| e.lateral_mm),
            jitter_mm: if self.jitter_n > 0 {
                (self.jitter_sum / self.jitter_n as f64) as f32
            } else {
                0.0
            },
            weight_mae: mean(|e| e.weight_mae),
        }
    }

    pub fn errors(&self) -> &[FrameError] {
        &self.errors
    }
}

/// Mean gaze errors, degrees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GazeErrors {
    pub raw: f32,
    pub filtered: f32,
    pub rest: f32,
    /// Raw, over the frames whose true gaze is off centre (any eyeLook weight ≥ 0.1).
    pub raw_off_centre: f32,
    pub off_centre_frames: usize,
}

/// One row of the per-frame CSV.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRow {
    pub frame: usize,
    pub raw_mm: f32,
    pub filtered_mm: f32,
    pub rest_mm: f32,
    pub rotation_deg: f32,
    pub depth_mm: f32,
    pub lateral_mm: f32,
    pub confidence: f32,
    /// The appearance check's score ([`crate::track::TrackResult::appearance`]).
    pub appearance: f32,
    /// The share of one view's check points found hidden
    /// ([`crate::track::TrackResult::occluded`]).
    #[serde(default)]
    pub occluded: f32,
    pub tracking: bool,
}

/// The result of evaluating a model on a performance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub performance: String,
    pub cameras: String,
    /// Raw tracking (before the temporal filter).
    #[serde(flatten)]
    pub raw: Summary,
    pub rest_mean_mm: f32,
    /// raw mean / rest mean.
    pub ratio_to_rest: f32,
    pub filtered: Summary,
    pub rest: Summary,
    /// Frames on which tracking was lost.
    pub lost_frames: usize,
    /// Frames on which the appearance check scored one view over its visible part (a hand,
    /// a microphone; [`crate::track::TrackResult::occluded`] > 0).
    #[serde(default)]
    pub occluded_frames: usize,
    /// Mean tracking time per frame in this run (pyramid + regressions), ms.
    pub track_ms: f64,
    /// Weight scores of the raw and the filtered states.
    #[serde(default)]
    pub weights: WeightSummary,
    #[serde(default)]
    pub filtered_weights: WeightSummary,
    /// Weight scores of the rest pose (all zero): the scale of the weight errors.
    #[serde(default)]
    pub rest_weights: WeightSummary,
    /// Mean gaze error (degrees, the angle between true and estimated gaze directions, both
    /// eyes) of the raw, filtered and rest states, for rigs with a gaze model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gaze_deg: Option<GazeErrors>,
    /// Mean confidence, and its rank correlation with the raw per-frame error.
    #[serde(default)]
    pub confidence: ConfidenceSummary,
    #[serde(skip)]
    pub per_frame: Vec<FrameRow>,
    /// Per-frame true, raw and filtered weights (for plots).
    #[serde(skip)]
    pub weight_frames: WeightFrames,
    #[serde(skip)]
    pub filtered_weight_frames: WeightFrames,
}

impl EvalReport {
    /// The per-frame CSV, with a header.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "frame,raw_mm,filtered_mm,rest_mm,rotation_deg,depth_mm,lateral_mm,confidence,appearance,occluded,tracking\n",
        );
        for r in &self.per_frame {
            s.push_str(&format!(
                "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{}\n",
                r.frame,
                r.raw_mm,
                r.filtered_mm,
                r.rest_mm,
                r.rotation_deg,
                r.depth_mm,
                r.lateral_mm,
                r.confidence,
                r.appearance,
                r.occluded,
                r.tracking
            ));
        }
        s
    }
}

/// The smallest gaze angle of a gaze shape at weight 1, radians.
fn ferncap_gaze_min_rad() -> f32 {
    use crate::rig::gaze;
    gaze::HORIZONTAL_DEG
        .min(gaze::UP_DEG)
        .min(gaze::DOWN_DEG)
        .to_radians()
}

/// Renders a performance through the model's cameras and tracks it, frame by frame.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    model: Arc<Model>,
    rig: &Rig,
    perf: &Performance,
    lighting: &Lighting,
    render: &RenderSettings,
    track: TrackSettings,
    filter: FilterSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<EvalReport> {
    check_rig(&model, rig)?;
    let perf = perf.for_rig(&rig.blendshape_names())?;
    let cams = model.cameras.clone();
    let mut frames =
        RenderedFrames::new(rig, &perf, &cams, std::slice::from_ref(lighting), render)?;
    evaluate_frames(model, rig, &perf, &mut frames, track, filter, progress)
}

fn check_rig(model: &Model, rig: &Rig) -> Result<()> {
    if model.blendshapes != rig.blendshape_names() {
        return Err(Error::invalid(
            "evaluation",
            format!(
                "the model was trained on rig {:?}, whose blendshapes differ from {:?}",
                model.rig_name,
                rig.name()
            ),
        ));
    }
    Ok(())
}

/// Tracks the frames of `source` through the model's cameras and scores them against
/// `truth` (frame i against truth state i; tracking restarts at each of its segments).
pub fn evaluate_frames(
    model: Arc<Model>,
    rig: &Rig,
    truth: &Performance,
    source: &mut dyn FrameSource,
    track: TrackSettings,
    filter: FilterSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<EvalReport> {
    check_rig(&model, rig)?;
    if let Some(n) = source.frame_count()
        && n != truth.len()
    {
        return Err(Error::invalid(
            "evaluation",
            format!(
                "{n} frames against a truth of {} states: they must be as many",
                truth.len()
            ),
        ));
    }
    let perf = truth.for_rig(&rig.blendshape_names())?;
    let cams: CameraRig = model.cameras.clone();
    let (w, h) = cams.view_size();
    let frame_len = (w * h) as usize * cams.len();
    let depth_axis = cams.depth_axis();
    let mut tracker = Tracker::new(model.clone(), track)?;
    let mut filt = TemporalFilter::new(filter);
    let region = RegionDeformer::new(rig);
    let (mut acc_raw, mut acc_filt, mut acc_rest) = (
        Accumulator::default(),
        Accumulator::default(),
        Accumulator::default(),
    );
    let rest_state = FaceState::neutral(rig.blendshape_count());
    let (mut p_true, mut p_est, mut p_filt, mut p_rest) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut rows = Vec::with_capacity(perf.len());
    let names = rig.blendshape_names();
    let (mut w_raw, mut w_filt, mut w_rest) = (
        WeightFrames::new(names.clone()),
        WeightFrames::new(names.clone()),
        WeightFrames::new(names),
    );
    let (mut lost, mut occluded) = (0, 0);
    let gaze = rig.gaze().cloned();
    let mut gz = GazeErrors::default();
    let mut track_time = 0.0;
    let batch = 16;
    let mut frames = vec![0u8; frame_len * batch];
    for start in (0..perf.len()).step_by(batch) {
        let end = (start + batch).min(perf.len());
        source.fill(start, frame_len, &mut frames[..(end - start) * frame_len])?;
        for i in start..end {
            let truth = perf.state(i);
            if perf.starts_segment(i) {
                tracker.reset();
                filt.reset();
            }
            let t0 = Instant::now();
            let res = tracker
                .track_frame(&frames[(i - start) * frame_len..(i - start + 1) * frame_len])?;
            track_time += t0.elapsed().as_secs_f64();
            if !res.tracking {
                lost += 1;
                filt.reset();
            }
            occluded += (res.occluded > 0.0) as usize;
            let filtered = filt.push(&res.state).clone();
            region.positions(&truth, &mut p_true);
            region.positions(&res.state, &mut p_est);
            region.positions(&filtered, &mut p_filt);
            region.positions(&rest_state, &mut p_rest);
            let fe = acc_raw.push(&p_est, &p_true, &res.state, &truth, depth_axis);
            let ff = acc_filt.push(&p_filt, &p_true, &filtered, &truth, depth_axis);
            let fr = acc_rest.push(&p_rest, &p_true, &rest_state, &truth, depth_axis);
            w_raw.push(&truth.weights, &res.state.weights);
            w_filt.push(&truth.weights, &filtered.weights);
            w_rest.push(&truth.weights, &rest_state.weights);
            if let Some(g) = &gaze {
                let e = g.error_deg(&res.state.weights, &truth.weights);
                gz.raw += e;
                gz.filtered += g.error_deg(&filtered.weights, &truth.weights);
                gz.rest += g.error_deg(&rest_state.weights, &truth.weights);
                let (l, r) = g.angles(&truth.weights);
                if [l.yaw, l.pitch, r.yaw, r.pitch]
                    .iter()
                    .any(|a| a.abs() >= 0.1 * ferncap_gaze_min_rad())
                {
                    gz.raw_off_centre += e;
                    gz.off_centre_frames += 1;
                }
            }
            rows.push(FrameRow {
                frame: i,
                raw_mm: fe.vertex_mm,
                filtered_mm: ff.vertex_mm,
                rest_mm: fr.vertex_mm,
                rotation_deg: fe.rotation_deg,
                depth_mm: fe.depth_mm,
                lateral_mm: fe.lateral_mm,
                confidence: res.confidence,
                appearance: res.appearance,
                occluded: res.occluded,
                tracking: res.tracking,
            });
        }
        progress(end, perf.len());
    }
    source.finish(perf.len())?;
    let raw = acc_raw.summary();
    let rest = acc_rest.summary();
    let _ = Quat::IDENTITY;
    let confidence: Vec<f32> = rows.iter().map(|r| r.confidence).collect();
    let error: Vec<f32> = rows.iter().map(|r| r.raw_mm).collect();
    Ok(EvalReport {
        confidence: ConfidenceSummary::new(&confidence, &error),
        performance: perf.name.clone(),
        cameras: cams.name.clone(),
        raw,
        rest_mean_mm: rest.mean_mm,
        ratio_to_rest: if rest.mean_mm > 0.0 {
            raw.mean_mm / rest.mean_mm
        } else {
            0.0
        },
        filtered: acc_filt.summary(),
        rest,
        lost_frames: lost,
        occluded_frames: occluded,
        track_ms: 1e3 * track_time / perf.len().max(1) as f64,
        gaze_deg: gaze.map(|_| {
            let n = perf.len().max(1) as f32;
            GazeErrors {
                raw: gz.raw / n,
                filtered: gz.filtered / n,
                rest: gz.rest / n,
                raw_off_centre: gz.raw_off_centre / gz.off_centre_frames.max(1) as f32,
                off_centre_frames: gz.off_centre_frames,
            }
        }),
        weights: w_raw.summary(&perf.segments),
        filtered_weights: w_filt.summary(&perf.segments),
        rest_weights: w_rest.summary(&perf.segments),
        per_frame: rows,
        weight_frames: w_raw,
        filtered_weight_frames: w_filt,
    })
}
