//! Training data (§5) and test data (§6.2).
//!
//! - [`design`]: the [E×I, V] training-set designs and rendering them.
//! - [`augment`]: training-sample augmentation (§4.1.3).
//! - [`performance`]: keyframed test performances.
//! - [`variation`]: per-pair appearance variation of a training set.
//! - [`ShapeMetric`]: the expression and transform similarity of §4.1.3 / §4.2.

pub mod augment;
pub mod design;
pub mod performance;
pub mod variation;

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::rig::Rig;
use crate::rng::Rng;

/// Sparse sample points V with their blendshape deltas, for fast shape comparisons: the
/// distance between two expressions is the sum over V of the 3D distances between the points
/// deformed by each (mm); between two transforms, the sum of distances between the neutral
/// points moved by each.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ShapeMetric {
    /// Neutral positions, mm.
    pub points: Vec<[f32; 3]>,
    /// `deltas[v * B + j]`: displacement of point v by blendshape j at weight 1, mm.
    pub deltas: Vec<[f32; 3]>,
    pub blendshapes: usize,
}

impl ShapeMetric {
    /// `count` distinct sample-region vertices, drawn with `seed`.
    pub fn new(rig: &Rig, count: usize, seed: u64) -> Self {
        let region = rig.sample_region();
        let mut rng = Rng::new(seed);
        let picks = rng.distinct(region.len(), count);
        let b = rig.blendshape_count();
        let dense: Vec<Vec<Vec3>> = rig
            .blendshapes()
            .iter()
            .map(|s| s.to_dense(rig.vertex_count()))
            .collect();
        let mut points = Vec::with_capacity(picks.len());
        let mut deltas = Vec::with_capacity(picks.len() * b);
        for &p in &picks {
            let v = region[p] as usize;
            points.push(rig.neutral()[v].to_array());
            for d in &dense {
                deltas.push(d[v].to_array());
            }
        }
        ShapeMetric {
            points,
            deltas,
            blendshapes: b,
        }
    }

    /// Sum over V of |Δ_v (a − b)|, mm.
    pub fn expression_distance(&self, a: &[f32], b: &[f32]) -> f32 {
        let nb = self.blendshapes;
        let mut total = 0.0;
        for v in 0..self.points.len() {
            let mut d = Vec3::ZERO;
            for j in 0..nb {
                let w = a[j] - b[j];
                if w != 0.0 {
                    d += w * Vec3::from_array(self.deltas[v * nb + j]);
                }
            }
            total += d.length();
        }
        total
    }

    /// Sum over V of |(R1 x + t1) − (R2 x + t2)|, mm.
    pub fn transform_distance(&self, r1: Quat, t1: Vec3, r2: Quat, t2: Vec3) -> f32 {
        self.points
            .iter()
            .map(|p| {
                let x = Vec3::from_array(*p);
                ((r1 * x + t1) - (r2 * x + t2)).length()
            })
            .sum()
    }

    /// Mean per-point distance between two full states (expression and transform), mm.
    pub fn state_distance(&self, a: &crate::state::FaceState, b: &crate::state::FaceState) -> f32 {
        let nb = self.blendshapes;
        let mut total = 0.0;
        for v in 0..self.points.len() {
            let mut pa = Vec3::from_array(self.points[v]);
            let mut pb = pa;
            for j in 0..nb {
                let d = Vec3::from_array(self.deltas[v * nb + j]);
                pa += a.weights[j] * d;
                pb += b.weights[j] * d;
            }
            total +=
                ((a.rotation * pa + a.translation) - (b.rotation * pb + b.translation)).length();
        }
        total / self.points.len().max(1) as f32
    }
}
