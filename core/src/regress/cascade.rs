//! Running a cascade (Eq. 2 at test time): from an initial state, each stage samples the
//! appearance vector g at its points under the current state, and its ferns add their bin
//! outputs (Eq. 4).
//!
//! [`Compiled`] is the model rearranged for speed: hyperplanes padded to every camera (zero
//! coefficients for cameras a feature does not use), so evaluating a feature is branch-free.

use glam::{Mat3, Quat, Vec2, Vec3};

use super::{Model, Stage};
use crate::camera::Camera;
use crate::imgproc::{Intensity, Plane, Views, sample, to_level};
use crate::state::{Flat, flat_quat_mut};

/// A stage's ferns, flattened.
#[derive(Clone, Debug)]
pub struct CompiledStage {
    /// Point indices of each feature (F·D).
    pub fu: Vec<u32>,
    pub fs: Vec<u32>,
    /// `(C + 1)` coefficients per feature: one per camera, bias last.
    pub planes: Vec<f32>,
}

/// A model prepared for evaluation.
#[derive(Clone, Debug)]
pub struct Compiled {
    pub stages: Vec<CompiledStage>,
    pub cams: usize,
    pub depth: usize,
    pub ferns: usize,
    pub dim: usize,
    pub level: u32,
    pub intensity: Intensity,
}

impl Compiled {
    pub fn new(model: &Model) -> Self {
        let c = model.views();
        let stages = model
            .stages
            .iter()
            .map(|s| {
                let mut fu = Vec::with_capacity(s.features.len());
                let mut fs = Vec::with_capacity(s.features.len());
                let mut planes = Vec::with_capacity(s.features.len() * (c + 1));
                for f in &s.features {
                    fu.push(f.u as u32);
                    fs.push(f.s as u32);
                    let mut k = 0;
                    for cam in 0..c {
                        if f.cams & (1 << cam) != 0 {
                            planes.push(f.plane[k]);
                            k += 1;
                        } else {
                            planes.push(0.0);
                        }
                    }
                    planes.push(f.plane[k]);
                }
                CompiledStage { fu, fs, planes }
            })
            .collect();
        Compiled {
            stages,
            cams: c,
            depth: model.settings.depth,
            ferns: model.settings.ferns,
            dim: model.dim(),
            level: model.settings.sample_level,
            intensity: model.settings.intensity,
        }
    }
}

/// Deforms a stage's points by weights `a` into `pos` (SoA, 3·U).
pub fn deform_points(stage: &Stage, a: &[f32], pos: &mut Vec<f32>) {
    let n = 3 * stage.points;
    pos.clear();
    pos.extend_from_slice(&stage.pos0);
    for (j, &w) in a.iter().enumerate() {
        if w != 0.0 {
            let d = &stage.deltas[j * n..(j + 1) * n];
            for (p, &dd) in pos.iter_mut().zip(d) {
                *p += w * dd;
            }
        }
    }
}

/// The appearance vector g (`[u][c]`, 0 where a point is not visible in a camera) of `stage`
/// under the flat state `state`, sampled from `views` at pyramid level `level`, as the ferns
/// read them.
#[allow(clippy::too_many_arguments)]
pub fn appearance(
    stage: &Stage,
    cams: &[Camera],
    level: u32,
    intensity: Intensity,
    state: &[f32],
    views: &Views,
    pos: &mut Vec<f32>,
    g: &mut [f32],
) {
    appearance_in(
        stage,
        cams,
        level,
        intensity,
        state,
        views,
        Plane::Features,
        pos,
        g,
    )
}

/// [`appearance`] sampled from `plane` of `views`: the appearance check reads
/// [`Plane::Plain`], the views before local normalisation.
#[allow(clippy::too_many_arguments)]
pub fn appearance_in(
    stage: &Stage,
    cams: &[Camera],
    level: u32,
    intensity: Intensity,
    state: &[f32],
    views: &Views,
    plane: Plane,
    pos: &mut Vec<f32>,
    g: &mut [f32],
) {
    let f = Flat(state);
    deform_points(stage, f.weights(), pos);
    let (q, t) = (f.rotation(), f.translation());
    let u_count = stage.points;
    let nc = cams.len();
    let (w, h) = (views.width, views.height);
    let r = Mat3::from_quat(q);
    for (c, cam) in cams.iter().enumerate() {
        // head → camera for rig transform (q, t); no allocation (this runs per frame)
        let (m, tr) = (
            &(cam.pose.rotation * r),
            &(cam.pose.rotation * t + cam.pose.translation),
        );
        let img = views.plane(c, plane);
        let (mul, add) = crate::imgproc::view_affine(intensity, img, w, h);
        let k = &cam.intrinsics;
        for u in 0..u_count {
            let out = &mut g[u * nc + c];
            if stage.visibility[u] & (1 << c) == 0 {
                *out = 0.0;
                continue;
            }
            let p = Vec3::new(pos[u], pos[u_count + u], pos[2 * u_count + u]);
            let x = *m * p + *tr;
            let z = x.z.max(1e-3);
            let px = k.to_pixel(k.distort_normalized(Vec2::new(x.x / z, x.y / z)));
            let v = intensity.map(sample(
                img,
                w,
                h,
                to_level(px.x, level),
                to_level(px.y, level),
            ));
            *out = mul.mul_add(v, add);
        }
    }
}

/// Feature `i` (fern f's split d is `i = f·D + d`) of a compiled stage for appearance `g`:
/// the signed distance of its intensity differences from the split hyperplane (> 0: bit set).
#[inline]
pub fn feature_value(cs: &CompiledStage, i: usize, nc: usize, g: &[f32]) -> f32 {
    let (u, s) = (cs.fu[i] as usize, cs.fs[i] as usize);
    let h = &cs.planes[i * (nc + 1)..(i + 1) * (nc + 1)];
    let mut v = h[nc];
    for c in 0..nc {
        v += h[c] * (g[u * nc + c] - g[s * nc + c]);
    }
    v
}

/// The bin index of fern `f` of a compiled stage for appearance `g`.
#[inline]
pub fn fern_bin(cs: &CompiledStage, f: usize, depth: usize, nc: usize, g: &[f32]) -> usize {
    let mut bin = 0usize;
    for d in 0..depth {
        bin |= ((feature_value(cs, f * depth + d, nc, g) > 0.0) as usize) << d;
    }
    bin
}

/// Adds the stage's regression output for appearance `g` to `state` (Eq. 4, all ferns).
pub fn apply_stage(
    stage: &Stage,
    cs: &CompiledStage,
    comp: &Compiled,
    g: &[f32],
    state: &mut [f32],
) {
    let p = comp.dim;
    let nbins = 1 << comp.depth;
    for f in 0..comp.ferns {
        let bin = fern_bin(cs, f, comp.depth, comp.cams, g);
        let out = &stage.bins[(f * nbins + bin) * p..(f * nbins + bin + 1) * p];
        for (s, &o) in state.iter_mut().zip(out) {
            *s += o;
        }
    }
}

/// Renormalises the quaternion part of a flat state.
pub fn normalize_quat(state: &mut [f32]) {
    let v = Flat(state).quat();
    let q = Quat::from_xyzw(v[0], v[1], v[2], v[3]);
    let n = q.length();
    let q = if n > 1e-6 { q / n } else { Quat::IDENTITY };
    flat_quat_mut(state).copy_from_slice(&q.to_array());
}

/// Scratch space for [`run`].
#[derive(Default, Clone, Debug)]
pub struct Scratch {
    pub pos: Vec<f32>,
    pub g: Vec<f32>,
}

/// Runs the whole cascade from `state` (flat, updated in place) on `views`.
pub fn run(
    model: &Model,
    comp: &Compiled,
    views: &Views,
    state: &mut [f32],
    scratch: &mut Scratch,
) {
    for (stage, cs) in model.stages.iter().zip(&comp.stages) {
        scratch.g.resize(stage.points * comp.cams, 0.0);
        appearance(
            stage,
            &model.cameras.cameras,
            comp.level,
            comp.intensity,
            state,
            views,
            &mut scratch.pos,
            &mut scratch.g,
        );
        apply_stage(stage, cs, comp, &scratch.g, state);
        normalize_quat(state);
    }
}
