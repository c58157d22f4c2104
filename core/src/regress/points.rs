//! Sample points (§4.1.1): U points per stage, uniformly distributed by area over the rig's
//! sample region, each visible in at least one camera on the neutral at the identity
//! transform. For each point: its neutral position and blendshape deltas (barycentric
//! interpolation of the triangle's vertices), its visibility mask and its foreshortening
//! vector α (the cosine between the surface normal and the reversed viewing ray per camera,
//! zero where not visible).

use glam::Vec3;

use crate::camera::{CameraRig, Pose};
use crate::render::{ViewRenderer, point_visibility};
use crate::rig::{DeformedMesh, Rig};
use crate::rng::Rng;
use crate::{Error, Result};

/// What point sampling needs of a rig, computed once per training.
pub struct SurfaceSampler<'a> {
    rig: &'a Rig,
    neutral: DeformedMesh,
    /// Dense deltas per blendshape.
    dense: Vec<Vec<Vec3>>,
    /// Cumulative area of the sample-region triangles.
    cdf: Vec<f32>,
    /// Depth renders of the neutral at identity, one per camera.
    views: Vec<ViewRenderer>,
}

/// Sampled points of one stage.
#[derive(Clone, Debug, Default)]
pub struct StagePoints {
    pub pos0: Vec<Vec3>,
    /// `[u][j]`.
    pub deltas: Vec<Vec<Vec3>>,
    pub visibility: Vec<u8>,
    /// `[u][c]`.
    pub foreshortening: Vec<f32>,
}

impl<'a> SurfaceSampler<'a> {
    pub fn new(rig: &'a Rig, cams: &CameraRig) -> Self {
        let neutral = rig.deformed(&[]);
        let dense = rig
            .blendshapes()
            .iter()
            .map(|b| b.to_dense(rig.vertex_count()))
            .collect();
        let p = rig.neutral();
        let mut acc = 0.0;
        let cdf = rig
            .sample_triangles()
            .iter()
            .map(|&t| {
                let [a, b, c] = rig.triangles()[t as usize];
                acc += 0.5
                    * (p[b as usize] - p[a as usize])
                        .cross(p[c as usize] - p[a as usize])
                        .length();
                acc
            })
            .collect();
        let views = cams
            .cameras
            .iter()
            .map(|cam| {
                let mut v = ViewRenderer::new();
                v.render_depth(rig, &neutral, &Pose::IDENTITY, cam);
                v
            })
            .collect();
        SurfaceSampler {
            rig,
            neutral,
            dense,
            cdf,
            views,
        }
    }

    /// Draws `count` points visible (α ≥ `min_cos`) in at least one of `cams`.
    pub fn sample(
        &self,
        cams: &CameraRig,
        count: usize,
        min_cos: f32,
        rng: &mut Rng,
    ) -> Result<StagePoints> {
        let total = *self.cdf.last().unwrap_or(&0.0);
        if total <= 0.0 {
            return Err(Error::rig(self.rig.name(), "sample region has no area"));
        }
        let tris = self.rig.sample_triangles();
        let nc = cams.len();
        let mut out = StagePoints::default();
        let mut attempts = 0usize;
        while out.pos0.len() < count {
            attempts += 1;
            if attempts > 200 * count + 10_000 {
                return Err(Error::invalid(
                    "sample points",
                    format!(
                        "only {} of {count} points of the sample region are visible to the cameras",
                        out.pos0.len()
                    ),
                ));
            }
            let r = rng.f32() * total;
            let k = self.cdf.partition_point(|&c| c < r).min(tris.len() - 1);
            let [a, b, c] = self.rig.triangles()[tris[k] as usize].map(|i| i as usize);
            let (r1, r2) = (rng.f32().sqrt(), rng.f32());
            let w = [1.0 - r1, r1 * (1.0 - r2), r1 * r2];
            let m = &self.neutral;
            let p = w[0] * m.positions[a] + w[1] * m.positions[b] + w[2] * m.positions[c];
            let n = (w[0] * m.normals[a] + w[1] * m.normals[b] + w[2] * m.normals[c])
                .normalize_or_zero();
            let mut mask = 0u8;
            let mut alpha = vec![0f32; nc];
            for (ci, (cam, view)) in cams.cameras.iter().zip(&self.views).enumerate() {
                let v = point_visibility(&[p], &[n], &Pose::IDENTITY, cam, view);
                if v.visible[0] && v.foreshortening[0] >= min_cos {
                    mask |= 1 << ci;
                    alpha[ci] = v.foreshortening[0];
                }
            }
            if mask == 0 {
                continue;
            }
            out.pos0.push(p);
            out.deltas.push(
                self.dense
                    .iter()
                    .map(|d| w[0] * d[a] + w[1] * d[b] + w[2] * d[c])
                    .collect(),
            );
            out.visibility.push(mask);
            out.foreshortening.extend(alpha);
        }
        Ok(out)
    }
}

/// β (Eq. 7): how much a unit step of each state variable moves the mesh, as the mean
/// displacement over the sample-region vertices (mm), normalised to sum 1. Blend weight j:
/// |B_j − B0|. Quaternion x, y, z: the first-order motion of a unit step at identity,
/// |2 e_i × x|; w: 0 (at identity a step in w only rescales the quaternion, which is then
/// renormalised). Translations: 1.
pub fn beta(rig: &Rig) -> Vec<f32> {
    let region = rig.sample_region();
    let n = region.len().max(1) as f32;
    let mut beta: Vec<f32> = rig
        .blendshapes()
        .iter()
        .map(|b| {
            let dense = b.to_dense(rig.vertex_count());
            region
                .iter()
                .map(|&v| dense[v as usize].length())
                .sum::<f32>()
                / n
        })
        .collect();
    for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
        beta.push(
            region
                .iter()
                .map(|&v| (2.0 * axis.cross(rig.neutral()[v as usize])).length())
                .sum::<f32>()
                / n,
        );
    }
    beta.push(0.0);
    beta.extend([1.0, 1.0, 1.0]);
    let s: f32 = beta.iter().sum();
    if s > 0.0 {
        beta.iter_mut().for_each(|b| *b /= s);
    }
    beta
}
