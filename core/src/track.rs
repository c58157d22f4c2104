//! Online tracking (§4.2).
//!
//! Every frame, several regressions run from different initial states derived from the
//! previous solution S̃ = (ã, r̃, t̃): le expression seeds (a_l, r̃, t̃) with the training
//! expressions closest to ã, and lT transform seeds (ã, r_l, t_l) with the training transforms
//! closest to (r̃, t̃), both by the sparse-point distances of [`ShapeMetric`]. Seeding from
//! training states every frame keeps solutions in the trained space (a single regression from
//! the previous frame drifts). The results are averaged per variable (quaternions sign-aligned
//! first) and renormalised.
//!
//! Blendshapes the model lists as unobserved ([`crate::regress::observe`]) are held at 0 in
//! every seed and in the output: the cameras cannot see them, so they would stream noise.
//!
//! # Confidence and loss of tracking
//!
//! The regressions always return a face, whatever they are shown, and on a black frame, noise
//! or a test pattern they still agree fairly well: the spread alone cannot tell a face from no
//! face. Confidence is the least of three terms, each in [0, 1]:
//! - agreement: `exp(−spread / spread_scale_mm)`, where spread is the mean distance (mm, over
//!   the sparse points) between each regression's result and the fused state;
//! - appearance: the appearance check's score ([`crate::regress::check`]: the lowest
//!   per-camera correlation of what the cameras show at the tracked state with the training
//!   template of a nearby expression, relit for the stage light; the best of the
//!   [`CHECK_TEMPLATES`] nearest) through a linear ramp, 0 at or below `appearance_lost`
//!   and 1 at or above `appearance_good`. A face that is not there, or not where the state says (the
//!   wrong camera rig, a covered camera), correlates poorly in at least one view. One view
//!   that fits poorly while the others fit well is scored over its visible part
//!   ([`TrackSettings::partial_occlusion`], the check's "Partial occlusion"): a hand over
//!   one cheek lowers the confidence, [`TrackResult::occluded`] says how much of the view it
//!   hides, and the frames are still tracked;
//! - freshness: 0 while a view is frozen, 1 otherwise. A stalled camera repeats its last frame
//!   (multicamsync does exactly that), and a repeated view correlates perfectly with the face
//!   it showed. [`Tracker::track_frame`] compares each view with the previous frame on a
//!   strided sample of [`FROZEN_STRIDE`]: a view whose mean absolute difference stays within
//!   `frozen_tolerance_dn` for `frozen_frames` consecutive frames is frozen. A live sensor
//!   never repeats a frame: its read noise alone moves the mean absolute difference by more
//!   than 1 DN.
//!
//! A frame is good when its confidence is at least `min_confidence` and the state is in the
//! trained range (every weight in [−0.5, 1.5], the rotation and translation within
//! `range_factor` × the trained shake range). A frame that is not good is reported with
//! `tracking = false`. Its state still seeds the next frame while it is in the trained range:
//! a light the training never saw, or an occluder the check cannot see past, lowers
//! confidence without making the solution wrong, and starting every such frame from neutral had doubled
//! the error under new light (README, the robustness suite). A state out of range, or a run
//! of [`TrackSettings::reseed_frames`] lost frames, starts the next frame from neutral at
//! identity, as the first frame does: recovery is automatic. After a loss, `tracking` comes back only after
//! `recover_frames` consecutive good frames (hysteresis: one lucky frame in a run of noise is
//! not a face); the tracker keeps its solution from those frames, so it is converged when it
//! reports again. The first frame after [`Tracker::new`] or [`Tracker::reset`] needs no such
//! run.

use std::sync::Arc;

use glam::{Quat, Vec3};
use rayon::prelude::*;
use wide::f32x8;

use crate::closed_eyes::ClosedEyes;
use crate::imgproc::{PyramidScratch, Sampling, Views};
use crate::regress::Model;
use crate::regress::cascade::normalize_quat;
use crate::regress::runtime::{FastModel, Work};
use crate::state::{FaceState, Flat};
use crate::{Error, Result};

/// How the regressions' results are fused into one state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fusion {
    /// The paper's per-variable mean.
    Mean,
    /// The per-variable median (the rotation quaternion keeps the sign-aligned mean): a
    /// regression that did not converge from a distant seed cannot pull the result.
    Median,
}

named_enum!(Fusion, "fusion", "mean" => Mean, "median" => Median);

/// Expression seeds le and transform seeds lT per frame. The paper's are 10 each; ferncap
/// runs every regression twice ([`TrackSettings::passes`] = 2, the second from the second
/// stage), so 5 + 5 costs 13/14 of the paper's cascade evaluations and reads closer to the
/// truth (the fused mean of unconverged regressions is biased; see the README's weight
/// measurements).
pub const DEFAULT_SEEDS: usize = 5;
/// Cascade passes per regression by default.
pub const DEFAULT_PASSES: usize = 2;
/// Default [`TrackSettings::later_passes_from`]: the second pass skips the first stage. The
/// first stage is trained on the augmentation's largest residuals, and on a state the first
/// pass brought close it undoes part of that pass: on ict-actor-b, started at the truth of a
/// hold of eyeWide_R 0.64 with eyeLookDown_R 0.81, the first stage alone took them to 0.50 and
/// 0.68. Measured on the default design (training seeds 1 / 2, README "Training that
/// transfers"), against the whole cascade again: `seed=1` 0.118 / 0.114 mm against 0.122 /
/// 0.123, weight MAE 0.0041 / 0.0040 against 0.0046 / 0.0045, `rom`'s lowest r 0.989 / 0.992
/// against 0.985 / 0.986, the studio probe's `seed=1` 0.139 / 0.134 mm against 0.147 / 0.139;
/// on the robustness suite at five seeds all rows but calibration lower at every seed, their
/// weight MAE lower at four and equal at one; and a pass of six stages instead of seven.
pub const LATER_PASSES_FROM: usize = 1;

/// Default [`TrackSettings::check_templates`]: the appearance check scores a frame against
/// the templates of this many training expressions nearest the tracked one (sum of
/// sparse-point distances), and keeps the best.
/// A performance combines shapes, and its nearest template holds one: with the nearest alone,
/// a 12-frame hold of eyeWide_L 0.8 + mouthClose 0.9 + mouthDimple_L 0.4 under the studio
/// probe scored 0.76–0.77 and was flagged lost although tracked to 0.2 mm (README, "Loss of
/// tracking"). Over the next nearest, no face scores much higher: the loss experiment's
/// other-rig frames at most 0.694 against 0.693.
pub const CHECK_TEMPLATES: usize = 3;

/// Default [`TrackSettings::appearance_lost`].
pub const APPEARANCE_LOST: f32 = 0.75;
/// Default [`TrackSettings::appearance_good`].
pub const APPEARANCE_GOOD: f32 = 0.9;
/// Default [`TrackSettings::noise_floor_scale`]: the gate is 1.35 × the floor the model
/// measured. The floors are measured on static validation holds tracked from a fresh start;
/// a performance tracked frame after frame reads more noise than that, most of all under a
/// light the training never saw. At stop 27 (1.25 against 1.0, the default design,
/// ict-actor-b, training seeds 1 / 2; README, "Weights an animator sees"): the largest
/// spurious weight of `seed=1` 0.044 / 0.050 against 0.053 / 0.060, of `rom` 0.008 / 0.008
/// against 0.013 / 0.013, under the studio probe 0.087 / 0.076 against 0.106 / 0.095; the
/// weight MAE and the held error the same to within 0.001, the mean vertex error of `seed=1`
/// 0.149 / 0.156 mm against 0.142 / 0.153 (small true weights read 0 more often). Since stop
/// 34 the holds are tracked with the second pass from the second stage
/// ([`LATER_PASSES_FROM`]) and read cleaner: the floors' mean fell from 0.039 to 0.036, a
/// performance's noise did not fall as much, and at 1.25 more of it came through. Against
/// 1.25 on the new floors, seeds 1 / 2: the spurious weight of `seed=1` 0.041 / 0.028 against
/// 0.044 / 0.032, of `rom` 0.0046 / 0.0037 against 0.0060 / 0.0050, `seed=1` 0.117 / 0.114 mm
/// against 0.115 / 0.113; on the robustness suite (five seeds) the spurious weight of the
/// rows 0.027 / 0.024 / 0.023 / 0.035 / 0.027 against 0.033 / 0.030 / 0.027 / 0.041 / 0.032,
/// the clean run 0.123 / 0.112 / 0.130 / 0.122 / 0.127 mm against 0.119 / 0.109 / 0.124 /
/// 0.118 / 0.122. 1.45 took the spurious weight lower again (0.022 / 0.019 / 0.019 / 0.030 /
/// 0.023) but the clean run over stop 33's at every seed (0.126 / 0.115 / 0.134 / 0.127 /
/// 0.128 mm against 0.122 / 0.114 / 0.125 / 0.124 / 0.127).
pub const NOISE_FLOOR_SCALE: f32 = 1.35;
/// Stride, in pixels, of the sample of each view that frozen-view detection compares with
/// the previous frame (a prime, so that the sample walks across columns: 15,100 pixels of a
/// 1280×720 view).
pub const FROZEN_STRIDE: usize = 61;

/// Online tracking settings (the paper's: le = lT = 10, one pass).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackSettings {
    pub le: usize,
    pub lt: usize,
    /// Spread (mm) at which the agreement term of confidence is 1/e.
    pub spread_scale_mm: f32,
    /// Below this confidence tracking is lost.
    pub min_confidence: f32,
    /// Appearance score (the relit correlation of [`crate::regress::check`]) at or below
    /// which the appearance term of confidence is 0. Chosen from measurements (README, "Loss
    /// of tracking"): a face scores above 0.86 on every frame, under its training light and
    /// under the eight light probes; a frame with no face scores below 0.5, another actor's
    /// face below 0.75.
    pub appearance_lost: f32,
    /// Appearance score at or above which the appearance term is 1 (a linear ramp from
    /// `appearance_lost`). With the default `min_confidence`, tracking needs a score of
    /// `appearance_lost + min_confidence × (appearance_good − appearance_lost)`.
    pub appearance_good: f32,
    /// The appearance check keeps the best score over the templates of this many training
    /// expressions nearest the tracked one ([`CHECK_TEMPLATES`]; 0 or 1: the nearest alone).
    pub check_templates: usize,
    /// Consecutive repeats after which a view is frozen (0: never; for synthetic input
    /// without sensor noise, where a still face repeats exactly).
    pub frozen_frames: usize,
    /// Mean absolute difference (DN, over the strided sample) from the previous frame at or
    /// below which a view counts as a repeat: 0 is bit-identical; a live sensor's read noise
    /// alone gives more than 1 DN.
    pub frozen_tolerance_dn: f32,
    /// After a loss, consecutive good frames before `tracking` is reported again.
    pub recover_frames: usize,
    /// A lost frame whose state is in the trained range seeds the next frame, as a good one
    /// does; after this many lost frames in a row the next starts from neutral at identity
    /// instead (so a solution stuck in a wrong state is let go). 0: never.
    pub reseed_frames: usize,
    /// Rotation/translation beyond this multiple of the trained ranges loses tracking.
    pub range_factor: f32,
    /// The frames were undistorted upstream (the `undistort` element): sample them through
    /// the cameras' pinhole models instead of the calibrated lens distortion the model was
    /// trained with.
    pub undistorted_input: bool,
    /// Clamp the fused blend weights to [0, 1] (the range of the training expressions and of
    /// ARKit-style consumers). Never applied mid-cascade, only to the final fused state.
    pub clamp_weights: bool,
    pub fusion: Fusion,
    /// Take the rig transform from the le expression seeds, which start at the previous
    /// solution's pose. The lT transform seeds start at training transforms, up to the shake
    /// range away, and their poses converge less far: on the default design's `seed=1`
    /// (ict-actor-b), fusing the transform over every regression as it converged left
    /// 0.067° / 0.072° of rotation error (training seeds 1 / 2), against 0.034° / 0.038°
    /// fused over the expression seeds alone and 0.030° / 0.034° as below (README, "Measured
    /// performance"). What the transform seeds add is their weights, started at the previous
    /// solution's. With two or more
    /// [`passes`](Self::passes), every transform seed starts its later passes at the
    /// expression seeds' mean pose after the first, and both the weights and the transform
    /// are fused over every regression; with one pass, the weights over every regression and
    /// the transform over the expression seeds. A frame without a previous solution (the
    /// first, or after a reset) or after a lost frame fuses every regression as the paper
    /// does: while the face is gone the expression seeds' pose drifts, and the transform
    /// seeds bring it back (`frames_without_a_face_lose_tracking_and_a_face_brings_it_back`
    /// lost the returning face for five frames without that). False: the paper's.
    pub pose_from_expression_seeds: bool,
    /// Cascade passes of every regression, each from the previous pass's result (1: the
    /// paper's).
    pub passes: usize,
    /// The stage (0-based) every pass after the first starts at: 0 runs the whole cascade
    /// again; k skips the first k stages, which were trained for the large residuals of a
    /// start far from the face and move a state that is already close away from it.
    pub later_passes_from: usize,
    /// Regressions run again from the fused state, each refining the previous one (0: the
    /// paper's single pass).
    pub refine: usize,
    /// Gate every output weight by the model's measured noise floor τ ([`noise_gate`]:
    /// 0 up to τ, unchanged from 2τ; [`crate::regress::observe`]), so a shape the actor
    /// does not make reads 0 instead of the regression's noise. False: raw weights.
    pub noise_floor: bool,
    /// The gate's τ is this multiple of the floor the model measured (≥ 0;
    /// [`NOISE_FLOOR_SCALE`]): higher streams fewer spurious weights and reads small real
    /// ones as 0 more often.
    pub noise_floor_scale: f32,
    /// Under a closed eyelid, stream no eyeWide and hold the eye's gaze where it was while
    /// open ([`crate::closed_eyes`]): the cameras cannot see either. False: the weights as
    /// regressed.
    pub closed_eyes: bool,
    /// The appearance check scores one view that fits poorly, while the others fit well,
    /// over its visible part, so a hand over one camera's view lowers the confidence
    /// instead of losing tracking ([`crate::regress::check`], "Partial occlusion"). False:
    /// every view whole, as before.
    pub partial_occlusion: bool,
}

impl Default for TrackSettings {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl TrackSettings {
    /// The defaults, the one place they are written: fernregress's properties and
    /// `ferncap eval`'s options read them.
    pub const DEFAULT: TrackSettings = TrackSettings {
        le: DEFAULT_SEEDS,
        lt: DEFAULT_SEEDS,
        spread_scale_mm: 3.0,
        min_confidence: 0.15,
        appearance_lost: APPEARANCE_LOST,
        appearance_good: APPEARANCE_GOOD,
        check_templates: CHECK_TEMPLATES,
        frozen_frames: 3,
        frozen_tolerance_dn: 0.1,
        recover_frames: 3,
        reseed_frames: 15,
        range_factor: 3.0,
        undistorted_input: false,
        clamp_weights: true,
        fusion: Fusion::Mean,
        pose_from_expression_seeds: true,
        passes: DEFAULT_PASSES,
        later_passes_from: LATER_PASSES_FROM,
        refine: 0,
        noise_floor: true,
        noise_floor_scale: NOISE_FLOOR_SCALE,
        closed_eyes: true,
        partial_occlusion: true,
    };
}

/// One frame's result.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackResult {
    pub state: FaceState,
    /// In [0, 1]: the least of the agreement, appearance and freshness terms (module doc).
    pub confidence: f32,
    /// False when tracking was lost on this frame (the next frame re-initialises), or is
    /// not yet back after a loss (`recover_frames`).
    pub tracking: bool,
    /// A view repeated its pixels for `frozen_frames` frames (confidence 0).
    pub frozen: bool,
    /// Spread of the regressions, mm.
    pub spread_mm: f32,
    /// The appearance check's score ([`crate::regress::check`]): the lowest per-camera
    /// correlation, in [−1, 1], of what the cameras show at the tracked state with the
    /// training template of the nearest training expression; for a partially occluded
    /// view, its visible part's score ([`crate::regress::check`], "Partial occlusion").
    pub appearance: f32,
    /// The share of one view's check points the appearance check left out as not matching
    /// the face, in [0, 0.5]; 0 when every view was scored whole. A hand over one cheek
    /// leaves out about 45 %; a light far from the training's can leave out a region it
    /// shades beyond the relit templates (10–15 %, on 4 % of the frames under the studio
    /// probe).
    pub occluded: f32,
}

/// The online tracker. Buffers are allocated once; a frame allocates nothing in the steady
/// state.
pub struct Tracker {
    model: Arc<Model>,
    fast: FastModel,
    /// Where the model reads intensities: level, smoothing and local normalisation
    /// ([`crate::regress::TrainSettings::sampling`]).
    sampling: Sampling,
    settings: TrackSettings,
    /// The previous solution; meaningful only while `has_prev`.
    prev: FaceState,
    has_prev: bool,
    /// Neutral at identity: the seed of a first frame or a frame after a reset.
    neutral: FaceState,
    /// The latest frame's result, overwritten in place by every frame.
    result: TrackResult,
    views: Views,
    pyr_scratch: PyramidScratch,
    states: Vec<Vec<f32>>,
    work: Vec<Work>,
    order: Vec<(f32, usize)>,
    mean: Vec<f32>,
    /// Median fusion: one variable's values across the regressions.
    column: Vec<f32>,
    /// Refinement: the state regressed again from the fused one.
    refined: Vec<Vec<f32>>,
    seeds: SeedTables,
    /// Blendshapes the model lists as unobserved: held at 0 in every seed and in the output.
    unobserved: Vec<usize>,
    /// The cameras the appearance check projects through (pinhole for undistorted input),
    /// and its scratch: deformed points and samples.
    check_cams: Vec<crate::camera::Camera>,
    check_pos: Vec<f32>,
    check_g: Vec<f32>,
    frozen: FrozenViews,
    recovery: Recovery,
    /// Consecutive lost frames since the last good one or re-initialisation.
    lost_run: usize,
    /// The closed-eye rule ([`TrackSettings::closed_eyes`]).
    closed_eyes: ClosedEyes,
}

/// Recovery hysteresis: after a loss, `tracking` comes back only after a run of good frames.
#[derive(Clone, Copy, Debug, Default)]
struct Recovery {
    /// Lost since the last reported tracking frame.
    recovering: bool,
    /// Consecutive good frames so far.
    good_run: usize,
}

impl Recovery {
    /// Whether a frame that is `good` (or not) is reported with `tracking = true`: a good
    /// frame is, unless it follows a loss and is not yet the `needed`-th good frame in a row.
    fn update(&mut self, good: bool, needed: usize) -> bool {
        self.good_run = if good { self.good_run + 1 } else { 0 };
        let tracking = good && (!self.recovering || self.good_run >= needed);
        if tracking {
            self.recovering = false;
        } else if !good {
            self.recovering = true;
        }
        tracking
    }
}

/// Frozen-view detection: a strided sample of every view of the previous frame, and how
/// many consecutive frames each view has repeated.
struct FrozenViews {
    /// `[view][k]`: pixel `k × FROZEN_STRIDE` of each view.
    samples: Vec<u8>,
    per_view: usize,
    repeats: Vec<usize>,
    /// `samples` holds a frame.
    primed: bool,
}

impl FrozenViews {
    fn new(pixels_per_view: usize, views: usize) -> Self {
        let per_view = pixels_per_view.div_ceil(FROZEN_STRIDE);
        FrozenViews {
            samples: vec![0; per_view * views],
            per_view,
            repeats: vec![0; views],
            primed: false,
        }
    }

    fn reset(&mut self) {
        self.primed = false;
        self.repeats.iter_mut().for_each(|r| *r = 0);
    }

    /// Compares each view of `frame` (views of `pixels` bytes, stacked) with the previous
    /// frame and stores its sample. Returns the most consecutive repeats of any view.
    fn update(&mut self, frame: &[u8], pixels: usize, tolerance_dn: f32) -> usize {
        let n = self.per_view;
        let mut most = 0;
        for (v, (prev, repeats)) in self
            .samples
            .chunks_exact_mut(n)
            .zip(self.repeats.iter_mut())
            .enumerate()
        {
            let view = &frame[v * pixels..(v + 1) * pixels];
            let mut sad = 0u64;
            for (p, &x) in prev.iter_mut().zip(view.iter().step_by(FROZEN_STRIDE)) {
                sad += u64::from(p.abs_diff(x));
                *p = x;
            }
            let same = self.primed && sad as f64 <= f64::from(tolerance_dn) * n as f64;
            *repeats = if same { *repeats + 1 } else { 0 };
            most = most.max(*repeats);
        }
        self.primed = true;
        most
    }
}

/// Precomputed sparse-point tables that make seeding and the spread cheap per frame.
struct SeedTables {
    /// Metric deltas `[v][j]`.
    deltas: Vec<Vec3>,
    /// Neutral metric points.
    points: Vec<Vec3>,
    /// Metric points padded to a multiple of 8 (the padding zero in every table below).
    vp: usize,
    /// Displacement Δ_v e of every expression e tracking seeds from and checks against (the
    /// appearance check's, in its order), `[e][axis][v]` (`vp` per axis).
    expr: Vec<f32>,
    /// Metric points moved by every training transform, `[t][axis][v]`.
    xform: Vec<f32>,
    /// Scratch: the displacement of an expression and the moved points, `[axis][v]`.
    disp: Vec<f32>,
    moved: Vec<f32>,
    /// Rig-space metric points of each regression (spread), `[r][v]` for the first
    /// `SPREAD_POINTS` points, and of the mean.
    spread_pts: Vec<Vec3>,
}

/// Metric points used for the spread (confidence).
const SPREAD_POINTS: usize = 24;

impl SeedTables {
    fn new(model: &Model, regressions: usize) -> Self {
        let m = &model.metric;
        let b = m.blendshapes;
        let v = m.points.len();
        let deltas: Vec<Vec3> = m.deltas.iter().map(|d| Vec3::from_array(*d)).collect();
        let points: Vec<Vec3> = m.points.iter().map(|p| Vec3::from_array(*p)).collect();
        let vp = v.div_ceil(8) * 8;
        let mut expr = vec![0f32; model.check.expressions.len() * 3 * vp];
        for (&e, out) in model.check.expressions.iter().zip(expr.chunks_mut(3 * vp)) {
            displacement_soa(&deltas, b, &model.expressions[e as usize], v, out);
        }
        let mut xform = vec![0f32; model.transforms.len() * 3 * vp];
        for ((q, t), out) in model.transforms.iter().zip(xform.chunks_mut(3 * vp)) {
            let (q, t) = (Quat::from_array(*q), Vec3::from_array(*t));
            moved_soa(&points, q, t, out);
        }
        SeedTables {
            deltas,
            points,
            vp,
            expr,
            xform,
            disp: vec![0.0; 3 * vp],
            moved: vec![0.0; 3 * vp],
            spread_pts: vec![Vec3::ZERO; (regressions + 1) * SPREAD_POINTS.min(v)],
        }
    }

    /// Ranks the tables' expressions (the appearance check's, by template index) by the sum
    /// of sparse-point distances of their displacements from that of `weights` (`b`
    /// blendshapes, `v` metric points): the `k` nearest first in `order` ([`nearest_first`]).
    fn rank_expressions(
        &mut self,
        weights: &[f32],
        b: usize,
        v: usize,
        k: usize,
        order: &mut Vec<(f32, usize)>,
    ) {
        let vp = self.vp;
        displacement_soa(&self.deltas, b, weights, v, &mut self.disp);
        order.clear();
        order.extend(
            (self.expr.chunks(3 * vp).enumerate())
                .map(|(t, ex)| (sum_distances(&self.disp, ex, vp), t)),
        );
        nearest_first(order, k);
    }
}

/// The displacement of `v` metric points under weights `a` (`deltas[v][j]`, `b` blendshapes)
/// into `out`, `[axis][v]` with `out.len() / 3` per axis (the rest left as it is).
fn displacement_soa(deltas: &[Vec3], b: usize, a: &[f32], v: usize, out: &mut [f32]) {
    let vp = out.len() / 3;
    for vi in 0..v {
        let mut d = Vec3::ZERO;
        for (j, &w) in a.iter().enumerate().take(b) {
            if w != 0.0 {
                d += w * deltas[vi * b + j];
            }
        }
        out[vi] = d.x;
        out[vp + vi] = d.y;
        out[2 * vp + vi] = d.z;
    }
}

/// `passes` cascade passes of every regression in `states`, in parallel: one batch per
/// thread (per `work` entry), each run stage by stage from the previous pass's result.
fn run_passes(
    fast: &FastModel,
    views: &Views,
    states: &mut [Vec<f32>],
    work: &mut [Work],
    passes: usize,
    first: usize,
) {
    let per = states.len().div_ceil(work.len().max(1)).max(1);
    states
        .par_chunks_mut(per)
        .zip(work.par_iter_mut())
        .for_each(|(batch, work)| {
            for _ in 0..passes {
                fast.run_batch_from(views, batch, work, first)
            }
        });
}

/// The mean rig transform of flat states (blend weights `..b`, then the rotation quaternion
/// x, y, z, w and the translation in mm), each quaternion sign-aligned with the first
/// state's before averaging and the mean normalised.
fn mean_pose(states: &[Vec<f32>], b: usize) -> [f32; 7] {
    let mut pose = [0f32; 7];
    let Some(first) = states.first() else {
        return pose;
    };
    let q0 = Quat::from_slice(&first[b..b + 4]);
    let inv = 1.0 / states.len() as f32;
    for s in states {
        let sign = if Quat::from_slice(&s[b..b + 4]).dot(q0) < 0.0 {
            -1.0
        } else {
            1.0
        };
        for (i, (p, &v)) in pose.iter_mut().zip(&s[b..b + 7]).enumerate() {
            let v = if i < 4 { sign * v } else { v };
            *p += v * inv;
        }
    }
    let q = Quat::from_slice(&pose[..4]).normalize();
    pose[..4].copy_from_slice(&q.to_array());
    pose
}

/// `points` moved by the rig transform (q, t) into `out`, `[axis][v]` as
/// [`displacement_soa`].
fn moved_soa(points: &[Vec3], q: Quat, t: Vec3, out: &mut [f32]) {
    let vp = out.len() / 3;
    for (vi, p) in points.iter().enumerate() {
        let m = q * *p + t;
        out[vi] = m.x;
        out[vp + vi] = m.y;
        out[2 * vp + vi] = m.z;
    }
}

/// Σ_v |a_v − c_v| over two `[axis][v]` tables of `vp` (a multiple of 8) points per axis,
/// eight points at a time (the zero padding adds nothing).
fn sum_distances(a: &[f32], c: &[f32], vp: usize) -> f32 {
    let load = |s: &[f32], i: usize| f32x8::new(s[i..i + 8].try_into().unwrap_or([0.0; 8]));
    let mut acc = f32x8::splat(0.0);
    for i in (0..vp).step_by(8) {
        let dx = load(a, i) - load(c, i);
        let dy = load(a, vp + i) - load(c, vp + i);
        let dz = load(a, 2 * vp + i) - load(c, 2 * vp + i);
        acc += dx.mul_add(dx, dy.mul_add(dy, dz * dz)).sqrt();
    }
    acc.reduce_add()
}

/// Keeps the `k` smallest of `order` (distance, index) first, in increasing order (ties by
/// index), without sorting the rest.
fn nearest_first(order: &mut [(f32, usize)], k: usize) {
    let cmp = |a: &(f32, usize), c: &(f32, usize)| a.0.total_cmp(&c.0).then(a.1.cmp(&c.1));
    let k = k.min(order.len());
    if k == 0 {
        return;
    }
    if k < order.len() {
        order.select_nth_unstable_by(k - 1, cmp);
    }
    order[..k].sort_unstable_by(cmp);
}

/// A frame's confidence (see the module doc): the least of the agreement term of `spread_mm`,
/// the appearance ramp of the check's score `appearance`, and 0 when a view is `frozen`.
pub fn confidence(settings: &TrackSettings, spread_mm: f32, appearance: f32, frozen: bool) -> f32 {
    if frozen {
        return 0.0;
    }
    let agreement = (-spread_mm / settings.spread_scale_mm).exp();
    let span = settings.appearance_good - settings.appearance_lost;
    let look = if span > 0.0 {
        ((appearance - settings.appearance_lost) / span).clamp(0.0, 1.0)
    } else if appearance >= settings.appearance_good {
        1.0
    } else {
        0.0
    };
    if agreement.is_nan() || look.is_nan() {
        // A diverged regression: the caller sees a non-finite confidence.
        return f32::NAN;
    }
    agreement.min(look)
}

/// Rig-space positions of the first `k` metric points under a flat state.
fn st_rig_points(points: &[Vec3], deltas: &[Vec3], s: &[f32], k: usize, out: &mut [Vec3]) {
    let f = Flat(s);
    let b = f.weights().len();
    let (q, t) = (f.rotation(), f.translation());
    for (vi, o) in out.iter_mut().enumerate().take(k) {
        let mut p = points[vi];
        for (j, &w) in f.weights().iter().enumerate() {
            p += w * deltas[vi * b + j];
        }
        *o = q * p + t;
    }
}

impl Tracker {
    pub fn new(model: Arc<Model>, settings: TrackSettings) -> Result<Self> {
        if settings.le + settings.lt == 0 {
            return Err(Error::invalid("tracking", "le + lT must be at least 1"));
        }
        let (lost, good) = (settings.appearance_lost, settings.appearance_good);
        if !(lost.is_finite() && good.is_finite() && lost <= good) {
            return Err(Error::invalid(
                "tracking",
                format!(
                    "the appearance levels must be finite with lost ≤ good (lost {lost}, good {good})"
                ),
            ));
        }
        for (what, v) in [
            (
                "the frozen-view tolerance must be a finite DN ≥ 0",
                settings.frozen_tolerance_dn,
            ),
            (
                "the noise-floor scale must be finite and ≥ 0",
                settings.noise_floor_scale,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid("tracking", format!("{what}, not {v}")));
            }
        }
        let mut check_cams = model.cameras.cameras.clone();
        let fast = if settings.undistorted_input {
            let mut pinhole = (*model).clone();
            for c in pinhole.cameras.cameras.iter_mut().chain(&mut check_cams) {
                c.intrinsics.distortion = [0.0; 5];
            }
            FastModel::new(&pinhole)
        } else {
            FastModel::new(&model)
        };
        let n = settings.le.min(model.check.expressions.len())
            + settings.lt.min(model.transforms.len());
        let dim = model.dim();
        let threads = rayon::current_num_threads().max(1);
        Ok(Tracker {
            work: (0..threads)
                .map(|_| fast.work_for(n.div_ceil(threads)))
                .collect(),
            fast,
            sampling: model.settings.sampling(),
            settings,
            prev: FaceState::neutral(model.blendshapes.len()),
            has_prev: false,
            neutral: FaceState::neutral(model.blendshapes.len()),
            result: TrackResult {
                state: FaceState::neutral(model.blendshapes.len()),
                confidence: 0.0,
                tracking: false,
                spread_mm: 0.0,
                appearance: 0.0,
                occluded: 0.0,
                frozen: false,
            },
            views: Views::default(),
            pyr_scratch: PyramidScratch::default(),
            seeds: SeedTables::new(&model, n.max(1)),
            states: vec![vec![0.0; dim]; n.max(1)],
            order: Vec::new(),
            mean: vec![0.0; dim],
            column: Vec::with_capacity(n.max(1)),
            refined: vec![vec![0.0; dim]],
            unobserved: (0..model.blendshapes.len())
                .filter(|&j| !model.observed(j))
                .collect(),
            check_cams,
            check_pos: Vec::with_capacity(3 * model.check.points.points),
            check_g: Vec::with_capacity(model.check.points.points * model.views()),
            frozen: {
                let (w, h) = model.cameras.view_size();
                FrozenViews::new(w as usize * h as usize, model.views())
            },
            recovery: Recovery::default(),
            lost_run: 0,
            closed_eyes: ClosedEyes::new(&model.blendshapes),
            model,
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn settings(&self) -> TrackSettings {
        self.settings
    }

    /// Regressions run per frame (le + lT, limited by the training states).
    pub fn regressions(&self) -> usize {
        self.states.len()
    }

    /// The final flat states of the latest frame's regressions, before fusion (for
    /// diagnostics and tests).
    pub fn regression_states(&self) -> &[Vec<f32>] {
        &self.states
    }

    /// Forgets the previous solution and frames: the next frame is tracked as a fresh
    /// tracker's first (from neutral at identity, no frozen-view or recovery history).
    pub fn reset(&mut self) {
        self.has_prev = false;
        self.recovery = Recovery::default();
        self.frozen.reset();
        self.lost_run = 0;
        self.closed_eyes.reset();
    }

    /// Tracks one full-resolution stacked frame (views × width × height bytes, GRAY8).
    ///
    /// The result lives in the tracker and is overwritten by the next frame; clone it to
    /// keep it. In the steady state a frame allocates nothing.
    pub fn track_frame(&mut self, frame: &[u8]) -> Result<&TrackResult> {
        let (w, h) = self.model.cameras.view_size();
        let (w, h) = (w as usize, h as usize);
        let c = self.model.views();
        if frame.len() < w * h * c {
            return Err(Error::invalid(
                "frame",
                format!(
                    "has {} bytes; the model needs {c} views of {w}×{h}",
                    frame.len()
                ),
            ));
        }
        let repeats = self
            .frozen
            .update(frame, w * h, self.settings.frozen_tolerance_dn);
        let frozen = self.settings.frozen_frames > 0 && repeats >= self.settings.frozen_frames;
        let mut views = std::mem::take(&mut self.views);
        views.downsample_from(frame, w, h, c, self.sampling, &mut self.pyr_scratch);
        self.track(&views, frozen);
        self.views = views;
        Ok(&self.result)
    }

    /// Tracks a frame already at the model's sampling level, smoothed and locally normalised
    /// as the model says, with the views before normalisation in [`Views::plain`] for the
    /// appearance check ([`crate::regress::TrainSettings::sampling`];
    /// [`Views::downsample_from`] builds both; see [`Self::track_frame`]).
    /// Views given this way are not checked for freezing (that needs the full-resolution
    /// frames, with their sensor noise).
    pub fn track_views(&mut self, views: &Views) -> &TrackResult {
        self.track(views, false)
    }

    fn track(&mut self, views: &Views, frozen: bool) -> &TrackResult {
        let model = &*self.model;
        let b = model.blendshapes.len();
        let prev = if self.has_prev {
            &self.prev
        } else {
            &self.neutral
        };
        let nv = model.metric.points.len();
        let st = &mut self.seeds;
        // Seeds: the le nearest training expressions shown under the stage light (sum of
        // sparse-point distances; the appearance check's, so not the lit design's sampled
        // combinations, which are training targets only: seeded from them too, the built-in
        // actor's `rom` went 7 mm wrong on some frames) ...
        let le = self.settings.le.min(model.check.expressions.len());
        let lt = self.settings.lt.min(model.transforms.len());
        st.rank_expressions(&prev.weights, b, nv, le, &mut self.order);
        let mut k = 0;
        for &(_, t) in self.order.iter().take(le) {
            let s = &mut self.states[k];
            s[..b].copy_from_slice(&model.expressions[model.check.expressions[t] as usize]);
            s[b..b + 4].copy_from_slice(&prev.rotation.to_array());
            s[b + 4..b + 7].copy_from_slice(&prev.translation.to_array());
            k += 1;
        }
        let expression_seeds = k;
        // ... and the lT nearest training transforms.
        let vp = st.vp;
        moved_soa(&st.points, prev.rotation, prev.translation, &mut st.moved);
        self.order.clear();
        self.order.extend(
            st.xform
                .chunks(3 * vp)
                .enumerate()
                .map(|(t, xt)| (sum_distances(&st.moved, xt, vp), t)),
        );
        nearest_first(&mut self.order, lt);
        for &(_, i) in self.order.iter().take(lt) {
            let s = &mut self.states[k];
            s[..b].copy_from_slice(&prev.weights);
            let (q, t) = model.transforms[i];
            s[b..b + 4].copy_from_slice(&q);
            s[b + 4..b + 7].copy_from_slice(&t);
            k += 1;
        }
        let n = k;
        // The rig transform from the expression seeds where they start at a previous good
        // solution's pose (TrackSettings::pose_from_expression_seeds). After a lost frame
        // the transform seeds keep their own poses, as in the paper, so that they can pull
        // a pose that drifted while the face was gone back into the trained range.
        let from_expression = self.settings.pose_from_expression_seeds
            && self.has_prev
            && self.lost_run == 0
            && expression_seeds > 0
            && expression_seeds < n;
        for s in &mut self.states[..n] {
            for &j in &self.unobserved {
                s[j] = 0.0;
            }
        }
        // Regressions in parallel: one batch per thread, each run stage by stage.
        let passes = self.settings.passes.max(1);
        let (states, work, fast) = (&mut self.states[..n], &mut self.work[..], &self.fast);
        run_passes(fast, views, states, work, 1, 0);
        if passes > 1 {
            if from_expression {
                let pose = mean_pose(&states[..expression_seeds], b);
                for s in &mut states[expression_seeds..] {
                    s[b..b + 7].copy_from_slice(&pose);
                }
            }
            let later = self.settings.later_passes_from;
            run_passes(fast, views, states, work, passes - 1, later);
        }
        // With one pass the transform seeds' poses are left out of the fusion.
        let pose_n = if from_expression && passes == 1 {
            expression_seeds
        } else {
            n
        };
        // Fusion: per-variable mean, quaternions sign-aligned first; the weights over every
        // regression, the rig transform over the first pose_n.
        self.mean.iter_mut().for_each(|v| *v = 0.0);
        let q0 = Quat::from_slice(&self.states[0][b..b + 4]);
        for (r, s) in self.states[..n].iter().enumerate() {
            let sign = if Quat::from_slice(&s[b..b + 4]).dot(q0) < 0.0 {
                -1.0
            } else {
                1.0
            };
            for (m, &v) in self.mean[..b].iter_mut().zip(&s[..b]) {
                *m += v / n as f32;
            }
            if r < pose_n {
                for (i, (m, &v)) in self.mean[b..].iter_mut().zip(&s[b..]).enumerate() {
                    let v = if i < 4 { sign * v } else { v };
                    *m += v / pose_n as f32;
                }
            }
        }
        if self.settings.fusion == Fusion::Median {
            for i in (0..b).chain(b + 4..b + 7) {
                let count = if i < b { n } else { pose_n };
                self.column.clear();
                self.column
                    .extend(self.states[..count].iter().map(|s| s[i]));
                self.column.sort_by(f32::total_cmp);
                let h = self.column.len() / 2;
                self.mean[i] = if self.column.len() % 2 == 1 {
                    self.column[h]
                } else {
                    0.5 * (self.column[h - 1] + self.column[h])
                };
            }
        }
        normalize_quat(&mut self.mean);
        for _ in 0..self.settings.refine {
            self.refined[0].copy_from_slice(&self.mean);
            for &j in &self.unobserved {
                self.refined[0][j] = 0.0;
            }
            self.fast
                .run_batch(views, &mut self.refined[..1], &mut self.work[0]);
            self.mean.copy_from_slice(&self.refined[0]);
        }
        for &j in &self.unobserved {
            self.mean[j] = 0.0;
        }
        if self.settings.clamp_weights {
            self.mean[..b]
                .iter_mut()
                .for_each(|w| *w = w.clamp(0.0, 1.0));
        }
        if self.settings.noise_floor {
            for (w, o) in self.mean[..b].iter_mut().zip(&self.model.observability) {
                *w = noise_gate(*w, o.floor * self.settings.noise_floor_scale);
            }
        }
        // Spread: mean distance of each regression's sparse points from the mean's.
        let kp = SPREAD_POINTS.min(nv);
        let st = &mut self.seeds;
        let (mean_pts, reg_pts) = st.spread_pts.split_at_mut(kp);
        st_rig_points(&st.points, &st.deltas, &self.mean, kp, mean_pts);
        let mut spread = 0.0;
        for (r, s) in self.states[..n].iter().enumerate() {
            let pts = &mut reg_pts[r * kp..(r + 1) * kp];
            st_rig_points(&st.points, &st.deltas, s, kp, pts);
            spread += pts
                .iter()
                .zip(mean_pts.iter())
                .map(|(a, c)| (*a - *c).length())
                .sum::<f32>()
                / kp.max(1) as f32;
        }
        let spread = spread / n as f32;
        // Appearance check against the templates of the `check_templates` nearest training
        // expressions that have one.
        let kt = self.settings.check_templates.max(1);
        st.rank_expressions(&self.mean[..b], b, nv, kt, &mut self.order);
        let nearest = self.order.first().map_or(0, |&(_, e)| e);
        let partial = self.settings.partial_occlusion;
        let mut check = model.check.check(
            &self.check_cams,
            self.sampling.level,
            model.settings.intensity,
            &self.mean,
            views,
            nearest,
            partial,
            &mut self.check_pos,
            &mut self.check_g,
        );
        // the same samples against the next nearest templates: the best fit counts
        for &(_, e) in self.order.iter().take(kt).skip(1) {
            let other = model
                .check
                .score(&self.check_g, e, self.check_cams.len(), partial);
            if other.score > check.score {
                check = other;
            }
        }
        let appearance = check.score;
        if self.settings.closed_eyes {
            self.closed_eyes.apply(&mut self.mean[..b]);
        }
        self.result.state.set_from_flat(&self.mean);
        let confidence = confidence(&self.settings, spread, appearance, frozen);
        let good = confidence >= self.settings.min_confidence && self.in_range(&self.result.state);
        let tracking = self.recovery.update(good, self.settings.recover_frames);
        self.result.confidence = confidence;
        self.result.tracking = tracking;
        self.result.spread_mm = spread;
        self.result.appearance = appearance;
        self.result.occluded = check.occluded;
        self.result.frozen = frozen;
        // A good frame seeds the next one even while recovery is being confirmed. A lost
        // frame does too while its state is in the trained range (a new light or a hand
        // lowers confidence but not the solution); out of range, or after `reseed_frames`
        // lost frames in a row, the next frame starts from neutral.
        self.lost_run = if good { 0 } else { self.lost_run + 1 };
        let reseed_due =
            self.settings.reseed_frames > 0 && self.lost_run >= self.settings.reseed_frames;
        if reseed_due {
            self.lost_run = 0;
        }
        let keep = good || (!reseed_due && self.in_range(&self.result.state));
        self.has_prev = keep;
        if keep {
            self.prev.clone_from(&self.result.state);
        }
        &self.result
    }

    fn in_range(&self, s: &FaceState) -> bool {
        let sh = self.model.shake;
        let f = self.settings.range_factor;
        let angle = s.rotation.angle_between(Quat::IDENTITY).to_degrees();
        let max_t = (2.0 * sh.lateral_mm.powi(2) + sh.depth_mm.powi(2)).sqrt();
        s.weights.iter().all(|w| (-0.5..=1.5).contains(w))
            && angle <= f * sh.rotation_deg.max(0.5) * 3f32.sqrt()
            && s.translation.length() <= f * max_t.max(1.0)
    }
}

/// Weight `w` through the noise floor `tau`: 0 up to τ, `w` itself from 2τ, and between
/// them `w · smoothstep((w − τ) / τ)`, which is continuous with a continuous slope and
/// monotonic. Readings within the noise go to 0; a real expression of 2τ or more streams
/// unchanged (unlike a soft threshold, which lowers every weight by τ).
#[inline]
pub fn noise_gate(w: f32, tau: f32) -> f32 {
    if tau <= 0.0 || w >= 2.0 * tau {
        w
    } else if w <= tau {
        0.0
    } else {
        let x = (w - tau) / tau;
        w * x * x * (3.0 - 2.0 * x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mean pose sign-aligns each quaternion with the first (q and −q are one rotation),
    /// normalises the mean and averages the translations; the weights are not read.
    #[test]
    fn the_mean_pose_aligns_quaternion_signs() {
        let b = 2;
        let state = |w: f32, q: Quat, t: [f32; 3]| {
            let mut s = vec![w, w];
            s.extend_from_slice(&q.to_array());
            s.extend_from_slice(&t);
            s
        };
        let (qa, qb) = (Quat::from_rotation_y(0.02), Quat::from_rotation_y(0.04));
        let states = vec![
            state(0.1, qa, [1.0, 2.0, 3.0]),
            state(0.9, -qb, [3.0, 4.0, 5.0]),
        ];
        let pose = mean_pose(&states, b);
        let q = Quat::from_slice(&pose[..4]);
        assert!((q.length() - 1.0).abs() < 1e-6);
        let want = Quat::from_rotation_y(0.03);
        assert!(q.dot(want).abs() > 1.0 - 1e-7, "{q:?} against {want:?}");
        assert_eq!(&pose[4..], &[2.0, 3.0, 4.0]);
        assert_eq!(mean_pose(&[], b), [0.0; 7]);
    }

    /// The seed tables' SIMD distances and partial selection give what the plain sums and a
    /// full sort give.
    #[test]
    fn seed_distances_and_the_nearest_first_match_the_plain_definitions() {
        let mut rng = crate::rng::Rng::new(3);
        for v in [1usize, 7, 8, 13, 128] {
            let vp = v.div_ceil(8) * 8;
            let pts = |rng: &mut crate::rng::Rng| -> Vec<Vec3> {
                (0..v)
                    .map(|_| Vec3::new(rng.symmetric(9.0), rng.symmetric(9.0), rng.symmetric(9.0)))
                    .collect()
            };
            let (a, c) = (pts(&mut rng), pts(&mut rng));
            let q = Quat::from_rotation_y(0.3);
            let t = Vec3::new(1.0, -2.0, 3.0);
            let (mut sa, mut sc) = (vec![0f32; 3 * vp], vec![0f32; 3 * vp]);
            moved_soa(&a, Quat::IDENTITY, Vec3::ZERO, &mut sa);
            moved_soa(&c, q, t, &mut sc);
            let plain: f32 = a
                .iter()
                .zip(&c)
                .map(|(a, c)| (*a - (q * *c + t)).length())
                .sum();
            let simd = sum_distances(&sa, &sc, vp);
            assert!(
                (simd - plain).abs() <= 1e-5 * plain,
                "{v}: {simd} against {plain}"
            );
            // displacements: weights times the deltas `[v][j]`
            let deltas = pts(&mut rng);
            let mut d = vec![0f32; 3 * vp];
            displacement_soa(&deltas, 1, &[0.5], v, &mut d);
            assert!(d[v..vp].iter().all(|x| *x == 0.0), "padding");
            assert_eq!(d[0], 0.5 * deltas[0].x);
            assert_eq!(d[vp], 0.5 * deltas[0].y);
        }
        // the k nearest, in order, ties by index, as a full sort puts them
        let mut order: Vec<(f32, usize)> = (0..50).map(|i| (((i * 37) % 11) as f32, i)).collect();
        let mut sorted = order.clone();
        sorted.sort_by(|a, c| a.0.total_cmp(&c.0).then(a.1.cmp(&c.1)));
        for k in [0, 1, 5, 49, 50, 60] {
            let mut o = order.clone();
            nearest_first(&mut o, k);
            let k = k.min(50);
            assert_eq!(o[..k], sorted[..k], "k = {k}");
        }
        nearest_first(&mut order[..0], 3);
    }

    #[test]
    fn noise_gate_zeroes_the_noise_and_keeps_real_weights() {
        let tau = 0.1;
        assert_eq!(noise_gate(0.05, tau), 0.0);
        assert_eq!(noise_gate(0.1, tau), 0.0);
        // continuous at τ and at 2τ, unchanged above
        assert!(noise_gate(0.1001, tau) < 1e-4);
        assert!((noise_gate(0.1999, tau) - 0.1999).abs() < 1e-4);
        assert_eq!(noise_gate(0.2, tau), 0.2);
        assert_eq!(noise_gate(0.7, tau), 0.7);
        assert!((noise_gate(0.15, tau) - 0.075).abs() < 1e-6);
        // monotonic
        let mut last = 0.0;
        for k in 0..=1000 {
            let g = noise_gate(k as f32 / 1000.0, tau);
            assert!(g >= last, "{k}");
            last = g;
        }
        // no floor: unchanged
        assert_eq!(noise_gate(0.03, 0.0), 0.03);
    }

    #[test]
    fn confidence_is_the_least_of_agreement_appearance_and_freshness() {
        let s = TrackSettings::default();
        let (lost, good) = (s.appearance_lost, s.appearance_good);
        // a perfect face: agreement 1, appearance 1
        assert_eq!(confidence(&s, 0.0, 0.99, false), 1.0);
        // frozen: 0 whatever else
        assert_eq!(confidence(&s, 0.0, 0.99, true), 0.0);
        // the appearance ramp: 0 at or below `lost`, 1 at or above `good`, linear between
        assert_eq!(confidence(&s, 0.0, lost, false), 0.0);
        assert_eq!(confidence(&s, 0.0, -0.3, false), 0.0);
        assert_eq!(confidence(&s, 0.0, good, false), 1.0);
        let mid = confidence(&s, 0.0, 0.5 * (lost + good), false);
        assert!((mid - 0.5).abs() < 1e-6, "{mid}");
        // the agreement term: exp(−spread / scale) when it is the lower
        let c = confidence(&s, s.spread_scale_mm, 0.99, false);
        assert!((c - (-1f32).exp()).abs() < 1e-6, "{c}");
        // … and the appearance term when that is
        let c = confidence(&s, 1.0, lost + 0.03, false);
        assert!((c - 0.03 / (good - lost)).abs() < 1e-5, "{c}");
        // tracking needs a score ≥ lost + min_confidence × (good − lost)
        let edge = lost + s.min_confidence * (good - lost);
        assert!(confidence(&s, 0.0, edge + 1e-4, false) >= s.min_confidence);
        assert!(confidence(&s, 0.0, edge - 1e-4, false) < s.min_confidence);
        // a diverged regression is not a number, not a confident 0 or 1
        assert!(confidence(&s, f32::NAN, 0.99, false).is_nan());
        assert!(confidence(&s, 0.0, f32::NAN, false).is_nan());
        // lost = good: a step at `good`
        let step = TrackSettings {
            appearance_lost: 0.7,
            appearance_good: 0.7,
            ..s
        };
        assert_eq!(confidence(&step, 0.0, 0.7, false), 1.0);
        assert_eq!(confidence(&step, 0.0, 0.69, false), 0.0);
    }

    #[test]
    fn tracking_comes_back_after_a_run_of_good_frames() {
        let mut r = Recovery::default();
        // a fresh tracker reports its first good frame at once
        assert!(r.update(true, 3));
        assert!(r.update(true, 3));
        // lost on the first bad frame
        assert!(!r.update(false, 3));
        assert!(!r.update(false, 3));
        // two good frames are not enough, and a bad one starts the count again
        assert!(!r.update(true, 3));
        assert!(!r.update(true, 3));
        assert!(!r.update(false, 3));
        assert!(!r.update(true, 3));
        assert!(!r.update(true, 3));
        // the third good frame in a row is reported, and every good one after it
        assert!(r.update(true, 3));
        assert!(r.update(true, 3));
        // recover_frames 0 or 1: at once
        for needed in [0, 1] {
            let mut r = Recovery::default();
            assert!(!r.update(false, needed));
            assert!(r.update(true, needed));
        }
    }

    #[test]
    fn a_view_that_repeats_its_pixels_is_counted_per_view() {
        let (w, h) = (64usize, 48usize);
        let px = w * h;
        let mut f = FrozenViews::new(px, 2);
        let noisy = |seed: u32| -> Vec<u8> {
            (0..px as u32)
                .map(|i| {
                    // a 32-bit integer hash of (pixel, seed)
                    let mut x = i.wrapping_mul(2_654_435_761) ^ seed.wrapping_mul(0x9E37_79B9);
                    x ^= x >> 15;
                    x = x.wrapping_mul(0x2C1B_3C6D);
                    x ^= x >> 12;
                    (x >> 24) as u8
                })
                .collect()
        };
        let stack = |a: &[u8], b: &[u8]| [a, b].concat();
        let still = noisy(7);
        // the first frame has nothing to compare with
        assert_eq!(f.update(&stack(&still, &noisy(0)), px, 0.1), 0);
        // view 0 repeats, view 1 changes: 1, 2, 3 repeats
        for k in 1..=3 {
            assert_eq!(f.update(&stack(&still, &noisy(k)), px, 0.1), k as usize);
            assert_eq!(f.repeats, vec![k as usize, 0]);
        }
        // a change of one DN on every pixel is within a 1 DN tolerance, not within 0.1
        let plus_one: Vec<u8> = still.iter().map(|v| v.saturating_add(1)).collect();
        assert_eq!(f.update(&stack(&plus_one, &noisy(9)), px, 1.0), 4);
        assert_eq!(f.update(&stack(&still, &noisy(10)), px, 0.1), 0);
        // a reset forgets the previous frame
        f.update(&stack(&still, &noisy(11)), px, 0.1);
        f.reset();
        assert_eq!(f.update(&stack(&still, &noisy(11)), px, 0.1), 0);
        assert_eq!(f.update(&stack(&still, &noisy(11)), px, 0.1), 1);
        assert_eq!(f.repeats, vec![1, 1]);
    }
}
