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
    /// Cumulative motion-weighted area of the sample-region triangles
    /// ([`Self::sample`]'s `motion_count`).
    motion_cdf: Vec<f32>,
    /// Cumulative area of the eyeball triangles (gaze), and the triangles.
    eye_cdf: Vec<f32>,
    eye_tris: Vec<u32>,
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
    /// Per point, the rig vertices of its triangle and its barycentric weights there (to
    /// interpolate what the positions and deltas do not carry, such as normals).
    pub corners: Vec<([u32; 3], [f32; 3])>,
}

impl StagePoints {
    /// The unit surface normals at the points (head frame) of `rig` under `weights`.
    pub fn normals(&self, rig: &Rig, weights: &[f32]) -> Vec<Vec3> {
        let m = rig.deformed(weights);
        self.corners
            .iter()
            .map(|(v, w)| {
                (0..3)
                    .map(|k| w[k] * m.normals[v[k] as usize])
                    .sum::<Vec3>()
                    .normalize_or_zero()
            })
            .collect()
    }
}

impl<'a> SurfaceSampler<'a> {
    pub fn new(rig: &'a Rig, cams: &CameraRig) -> Self {
        let neutral = rig.deformed(&[]);
        let dense: Vec<Vec<Vec3>> = rig
            .blendshapes()
            .iter()
            .map(|b| b.to_dense(rig.vertex_count()))
            .collect();
        let p = rig.neutral();
        let cumulative = |tris: &[u32]| -> Vec<f32> {
            let mut acc = 0.0;
            tris.iter()
                .map(|&t| {
                    let [a, b, c] = rig.triangles()[t as usize];
                    acc += 0.5
                        * (p[b as usize] - p[a as usize])
                            .cross(p[c as usize] - p[a as usize])
                            .length();
                    acc
                })
                .collect()
        };
        let cdf = cumulative(rig.sample_triangles());
        let motion_cdf = motion_cumulative(rig, &dense, &cdf);
        let eye_tris = if rig.gaze().is_some() {
            rig.eye_triangles().to_vec()
        } else {
            Vec::new()
        };
        let eye_cdf = cumulative(&eye_tris);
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
            motion_cdf,
            eye_cdf,
            eye_tris,
            views,
        }
    }

    /// Whether the rig has eyeball meshes to sample gaze from.
    pub fn has_eyes(&self) -> bool {
        self.eye_cdf.last().is_some_and(|&a| a > 0.0)
    }

    /// Draws `count` points visible (α ≥ `min_cos`) in at least one of `cams`: `eye_count` of
    /// them on the eyeballs (when the rig has a gaze model), then `motion_count` on the
    /// sample region by blendshape motion (density ∝ area · Σ_j |B_j − B0| / shape j's
    /// total, so each blendshape draws an equal share where it moves), the rest on the
    /// sample region by area.
    pub fn sample(
        &self,
        cams: &CameraRig,
        count: usize,
        eye_count: usize,
        motion_count: usize,
        min_cos: f32,
        rng: &mut Rng,
    ) -> Result<StagePoints> {
        let eye_count = if self.has_eyes() {
            eye_count.min(count)
        } else {
            0
        };
        let mut out = StagePoints::default();
        self.draw(
            cams,
            &self.eye_tris,
            &self.eye_cdf,
            eye_count,
            min_cos,
            rng,
            &mut out,
        )?;
        if self.motion_cdf.last().is_some_and(|&a| a > 0.0) {
            self.draw(
                cams,
                self.rig.sample_triangles(),
                &self.motion_cdf,
                (eye_count + motion_count).min(count),
                min_cos,
                rng,
                &mut out,
            )?;
        }
        self.draw(
            cams,
            self.rig.sample_triangles(),
            &self.cdf,
            count,
            min_cos,
            rng,
            &mut out,
        )?;
        Ok(out)
    }

    /// Draws points from `tris` (cumulative areas `cdf`) into `out` until it holds `count`.
    #[allow(clippy::too_many_arguments)]
    fn draw(
        &self,
        cams: &CameraRig,
        tris: &[u32],
        cdf: &[f32],
        count: usize,
        min_cos: f32,
        rng: &mut Rng,
        out: &mut StagePoints,
    ) -> Result<()> {
        if out.pos0.len() >= count {
            return Ok(());
        }
        let total = *cdf.last().unwrap_or(&0.0);
        if total <= 0.0 {
            return Err(Error::rig(self.rig.name(), "sample region has no area"));
        }
        let nc = cams.len();
        let start = out.pos0.len();
        let mut attempts = 0usize;
        while out.pos0.len() < count {
            attempts += 1;
            if attempts > 200 * count + 10_000 {
                return Err(Error::invalid(
                    "sample points",
                    format!(
                        "only {} of {} points of the sample region are visible to the cameras",
                        out.pos0.len() - start,
                        count - start
                    ),
                ));
            }
            let r = rng.f32() * total;
            let k = cdf.partition_point(|&c| c < r).min(tris.len() - 1);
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
            out.corners.push(([a, b, c].map(|i| i as u32), w));
        }
        Ok(())
    }
}

/// Cumulative motion-weighted area of the sample-region triangles: triangle t weighs
/// area_t · Σ_j m_j(t) / Σ_t' area_t' m_j(t'), where m_j(t) is the mean displacement of
/// blendshape j at t's corners (mm). Each blendshape that moves the region contributes the
/// same total, spread over where it moves. `area_cdf` is the cumulative area of the same
/// triangles. Empty where no blendshape moves the region.
fn motion_cumulative(rig: &Rig, dense: &[Vec<Vec3>], area_cdf: &[f32]) -> Vec<f32> {
    let tris = rig.sample_triangles();
    let area: Vec<f32> = area_cdf
        .iter()
        .scan(0.0, |prev, &c| {
            let a = c - *prev;
            *prev = c;
            Some(a)
        })
        .collect();
    let mut weight = vec![0f64; tris.len()];
    for d in dense {
        let m: Vec<f64> = tris
            .iter()
            .map(|&t| {
                let [a, b, c] = rig.triangles()[t as usize].map(|i| i as usize);
                ((d[a].length() + d[b].length() + d[c].length()) / 3.0) as f64
            })
            .collect();
        let total: f64 = m.iter().zip(&area).map(|(m, &a)| m * a as f64).sum();
        if total <= 1e-12 {
            continue;
        }
        for ((w, m), &a) in weight.iter_mut().zip(&m).zip(&area) {
            *w += m * a as f64 / total;
        }
    }
    if weight.iter().all(|&w| w <= 0.0) {
        return Vec::new();
    }
    let mut acc = 0f64;
    weight
        .iter()
        .map(|w| {
            acc += w;
            acc as f32
        })
        .collect()
}

/// β (Eq. 7): how much a unit step of each state variable moves the mesh, as the mean
/// displacement over the sample-region vertices (mm), normalised to sum 1. Blend weight j:
/// |B_j − B0|. Quaternion x, y, z: the first-order motion of a unit step at identity,
/// |2 e_i × x|; w: 0 (at identity a step in w only rescales the quaternion, which is then
/// renormalised). Translations: 1.
pub fn beta(rig: &Rig) -> Vec<f32> {
    let mut beta = mesh_beta(rig);
    let s: f32 = beta.iter().sum();
    if s > 0.0 {
        beta.iter_mut().for_each(|b| *b /= s);
    }
    beta
}

/// [`beta`] before normalisation: mm of mean vertex motion per unit of each variable.
fn mesh_beta(rig: &Rig) -> Vec<f32> {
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
    beta
}

/// β balanced between the mesh's view and the residuals' own spread:
/// β_k ∝ β_mesh,k^(1−γ) · σ_k^(−γ), normalised to sum 1, where σ_k is the standard deviation
/// of variable k's residual over the initial training samples (`residuals`, flat `[m][P]`).
///
/// γ = 0 is the paper's [`beta`]: a variable counts by how far it moves the mesh, so the
/// random projections of Eq. 7 are dominated by the jaw, the mouth and the pose, and the
/// residuals of blendshapes that move few vertices (eyelids, gaze, brows) are almost never
/// what a fern's features are chosen for: their bin outputs are noise. γ = 1 whitens: every
/// variable contributes equally to the projection's variance, as every weight counts equally
/// to an animator. The quaternion's w stays 0 (a step in w only rescales the quaternion).
pub fn balanced_beta(rig: &Rig, residuals: &[f32], dim: usize, gamma: f32) -> Vec<f32> {
    let mesh = mesh_beta(rig);
    if gamma <= 0.0 || residuals.is_empty() {
        return beta(rig);
    }
    let m = residuals.len() / dim;
    let mut sd = vec![0f64; dim];
    for k in 0..dim {
        let (mut s, mut s2) = (0f64, 0f64);
        for r in residuals.chunks_exact(dim) {
            s += r[k] as f64;
            s2 += (r[k] as f64).powi(2);
        }
        let mean = s / m.max(1) as f64;
        sd[k] = (s2 / m.max(1) as f64 - mean * mean).max(0.0).sqrt();
    }
    // a variable that never varies in training gets the smallest spread of the others
    let floor = sd
        .iter()
        .copied()
        .filter(|&v| v > 1e-9)
        .fold(f64::INFINITY, f64::min);
    let floor = if floor.is_finite() { floor } else { 1.0 };
    let mut beta: Vec<f32> = mesh
        .iter()
        .zip(&sd)
        .map(|(&b, &s)| {
            if b <= 0.0 {
                0.0
            } else {
                (b.powf(1.0 - gamma) as f64 * s.max(floor).powf(-gamma as f64)) as f32
            }
        })
        .collect();
    let s: f32 = beta.iter().sum();
    if s > 0.0 {
        beta.iter_mut().for_each(|b| *b /= s);
    }
    beta
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points drawn by motion crowd where small-region shapes move: the eyelids' share of
    /// them is over twice their share of the area (2.9 × on the built-in actor).
    #[test]
    fn motion_weighted_points_cover_small_regions() {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).expect("cameras");
        let sampler = SurfaceSampler::new(&rig, &cams);
        let blink = rig.blendshape_index("eyeBlink_L").expect("eyeBlink_L");
        let share = |motion: usize| {
            let mut rng = Rng::new(7);
            let pts = sampler
                .sample(&cams, 3000, 0, motion, 0.1, &mut rng)
                .expect("points");
            assert_eq!(pts.pos0.len(), 3000);
            let moving = pts
                .deltas
                .iter()
                .filter(|d| d[blink].length() > 0.5)
                .count();
            moving as f32 / pts.pos0.len() as f32
        };
        let (uniform, weighted) = (share(0), share(3000));
        assert!(uniform > 0.0, "some uniform points on the lid");
        assert!(
            weighted > 2.0 * uniform,
            "eyelid share: by area {uniform:.4}, by motion {weighted:.4}"
        );
        // a mixed draw lies between
        let mixed = share(1000);
        assert!(
            mixed > uniform && mixed < weighted,
            "{uniform} {mixed} {weighted}"
        );
    }
}
