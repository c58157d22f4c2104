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
//! Confidence is `exp(−spread / spread_scale_mm)`, where spread is the mean distance (over the
//! sparse points) between each regression's result and the average. Tracking is lost when
//! confidence falls below `min_confidence` or the state leaves the trained range (a weight
//! outside [−0.5, 1.5], or a rotation or translation beyond `range_factor` × the trained shake
//! range); that frame is reported with `tracking = false` and the next frame starts again from
//! neutral at identity, as the first frame does.

use std::sync::Arc;

use glam::{Quat, Vec3};
use rayon::prelude::*;

use crate::dataset::ShapeMetric;
use crate::imgproc::Views;
use crate::regress::Model;
use crate::regress::cascade::normalize_quat;
use crate::regress::runtime::{FastModel, Work};
use crate::state::FaceState;
use crate::{Error, Result};

/// Online tracking settings; the paper's le = lT = 10.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackSettings {
    pub le: usize,
    pub lt: usize,
    /// Spread (mm) at which confidence is 1/e.
    pub spread_scale_mm: f32,
    /// Below this confidence tracking is lost.
    pub min_confidence: f32,
    /// Rotation/translation beyond this multiple of the trained ranges loses tracking.
    pub range_factor: f32,
}

impl Default for TrackSettings {
    fn default() -> Self {
        TrackSettings {
            le: 10,
            lt: 10,
            spread_scale_mm: 3.0,
            min_confidence: 0.15,
            range_factor: 3.0,
        }
    }
}

/// One frame's result.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackResult {
    pub state: FaceState,
    pub confidence: f32,
    /// False when tracking was lost on this frame (the next frame re-initialises).
    pub tracking: bool,
    /// Spread of the regressions, mm.
    pub spread_mm: f32,
}

/// The online tracker. Buffers are allocated once; a frame allocates nothing in the steady
/// state.
pub struct Tracker {
    model: Arc<Model>,
    fast: FastModel,
    level: u32,
    settings: TrackSettings,
    prev: Option<FaceState>,
    views: Views,
    pyr_scratch: Vec<u8>,
    states: Vec<Vec<f32>>,
    work: Vec<Work>,
    order: Vec<(f32, usize)>,
    mean: Vec<f32>,
}

impl Tracker {
    pub fn new(model: Arc<Model>, settings: TrackSettings) -> Result<Self> {
        if settings.le + settings.lt == 0 {
            return Err(Error::invalid("tracking", "le + lT must be at least 1"));
        }
        let fast = FastModel::new(&model);
        let n = settings.le.min(model.expressions.len()) + settings.lt.min(model.transforms.len());
        let dim = model.dim();
        let threads = rayon::current_num_threads().max(1);
        Ok(Tracker {
            work: (0..threads).map(|_| fast.work()).collect(),
            fast,
            level: model.settings.sample_level,
            settings,
            prev: None,
            views: Views::default(),
            pyr_scratch: Vec::new(),
            states: vec![vec![0.0; dim]; n.max(1)],
            order: Vec::new(),
            mean: vec![0.0; dim],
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

    /// Forgets the previous solution: the next frame starts from neutral at identity.
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// Tracks one full-resolution stacked frame (views × width × height bytes, GRAY8).
    pub fn track_frame(&mut self, frame: &[u8]) -> Result<TrackResult> {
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
        let mut views = std::mem::take(&mut self.views);
        views.downsample_from(frame, w, h, c, self.level, &mut self.pyr_scratch);
        let r = self.track_views(&views);
        self.views = views;
        Ok(r)
    }

    /// Tracks a frame already at the model's sampling level.
    pub fn track_views(&mut self, views: &Views) -> TrackResult {
        let model = &*self.model;
        let b = model.blendshapes.len();
        let prev = self.prev.clone().unwrap_or_else(|| FaceState::neutral(b));
        let metric: &ShapeMetric = &model.metric;
        // Seeds.
        let le = self.settings.le.min(model.expressions.len());
        let lt = self.settings.lt.min(model.transforms.len());
        let mut k = 0;
        self.order.clear();
        self.order.extend(
            model
                .expressions
                .iter()
                .enumerate()
                .map(|(i, e)| (metric.expression_distance(&prev.weights, e), i)),
        );
        self.order
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, i) in self.order.iter().take(le) {
            let s = &mut self.states[k];
            s[..b].copy_from_slice(&model.expressions[i]);
            s[b..b + 4].copy_from_slice(&prev.rotation.to_array());
            s[b + 4..b + 7].copy_from_slice(&prev.translation.to_array());
            k += 1;
        }
        self.order.clear();
        self.order
            .extend(model.transforms.iter().enumerate().map(|(i, (q, t))| {
                (
                    metric.transform_distance(
                        prev.rotation,
                        prev.translation,
                        Quat::from_array(*q),
                        Vec3::from_array(*t),
                    ),
                    i,
                )
            }));
        self.order
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, i) in self.order.iter().take(lt) {
            let s = &mut self.states[k];
            s[..b].copy_from_slice(&prev.weights);
            let (q, t) = model.transforms[i];
            s[b..b + 4].copy_from_slice(&q);
            s[b + 4..b + 7].copy_from_slice(&t);
            k += 1;
        }
        let n = k;
        // Regressions in parallel: one batch per thread, each run stage by stage.
        let fast = &self.fast;
        let per = n.div_ceil(self.work.len());
        self.states[..n]
            .par_chunks_mut(per)
            .zip(self.work.par_iter_mut())
            .for_each(|(batch, work)| fast.run_batch(views, batch, work));
        // Fusion.
        self.mean.iter_mut().for_each(|v| *v = 0.0);
        let q0 = Quat::from_slice(&self.states[0][b..b + 4]);
        for s in &self.states[..n] {
            let sign = if Quat::from_slice(&s[b..b + 4]).dot(q0) < 0.0 {
                -1.0
            } else {
                1.0
            };
            for (i, (m, &v)) in self.mean.iter_mut().zip(s.iter()).enumerate() {
                let v = if (b..b + 4).contains(&i) { sign * v } else { v };
                *m += v / n as f32;
            }
        }
        normalize_quat(&mut self.mean);
        let state = FaceState::from_flat(&self.mean);
        let spread = self.states[..n]
            .iter()
            .map(|s| metric.state_distance(&FaceState::from_flat(s), &state))
            .sum::<f32>()
            / n as f32;
        let confidence = (-spread / self.settings.spread_scale_mm).exp();
        let tracking = confidence >= self.settings.min_confidence && self.in_range(&state);
        self.prev = if tracking { Some(state.clone()) } else { None };
        TrackResult {
            state,
            confidence,
            tracking,
            spread_mm: spread,
        }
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
