//! The cascade, rearranged for real-time tracking.
//!
//! [`cascade`](super::cascade) is the reference implementation (training uses it); this is the
//! same computation laid out for speed, and a test holds the two to the same results:
//! - each stage keeps only the sample points its ferns read ("the deformation of only the
//!   points a stage uses"), in structure-of-arrays form padded to 8 lanes;
//! - deformation, projection with lens distortion and bilinear sampling run 8 points at a time
//!   (AVX2 through `wide`), every camera sampled branch-free (a feature's hyperplane has zero
//!   coefficients for cameras it does not use);
//! - [`FastModel::run_batch`] runs several regressions stage by stage, so a stage's data is
//!   loaded into cache once for all of them.

use glam::{Mat3, Quat, Vec3};
use wide::{f32x8, i16x8, i32x8};

use super::Model;
use super::cascade::normalize_quat;
use crate::imgproc::Views;

/// One stage, compacted to the points its ferns use.
#[derive(Clone, Debug)]
pub struct FastStage {
    /// Points used, padded to a multiple of 8.
    np: usize,
    /// Per camera, the range of points (multiples of 8) read in it: only these are projected
    /// into that camera (others keep stale values, which meet zero coefficients).
    ranges: Vec<(usize, usize)>,
    /// `[axis][np]`.
    pos0: Vec<f32>,
    /// Sparse deltas per chunk of 8 points: the blendshapes that move any point of chunk k
    /// are `dj[ds[k]..ds[k + 1]]`, each with a `[axis][8]` block in `dv`.
    ds: Vec<u32>,
    dj: Vec<u16>,
    dv: Vec<f32>,
    /// Local point indices of each feature.
    fu: Vec<u32>,
    fs: Vec<u32>,
    /// `(C + 1)` coefficients per feature.
    planes: Vec<f32>,
    /// Bin outputs quantised to i16 per state variable (`bins_q[f][bin][k]`, value = q ·
    /// `scale[k]`): half the bytes of f32, so a frame's random bin reads stay in cache. The
    /// error is at most half a step, 1/65534 of the stage's largest output for that variable.
    bins_q: Vec<i16>,
    scale: Vec<f32>,
    /// P rounded up to a multiple of 8, the stride of `bins_q` rows.
    pstride: usize,
}

/// Camera intrinsics folded with the pyramid level, and the rig → camera pose.
#[derive(Clone, Copy, Debug)]
struct LevelCam {
    rot: Mat3,
    trans: Vec3,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    dist: [f32; 5],
}

/// A model prepared for tracking.
#[derive(Clone, Debug)]
pub struct FastModel {
    stages: Vec<FastStage>,
    /// The log table when features are log intensities.
    log: Option<&'static [f32]>,
    /// How sampled intensities become features (for the per-view affine map).
    intensity: crate::imgproc::Intensity,
    cams: Vec<LevelCam>,
    blendshapes: usize,
    dim: usize,
    depth: usize,
    ferns: usize,
    max_np: usize,
}

/// Per-thread scratch for [`FastModel::run_batch`].
#[derive(Clone, Debug, Default)]
pub struct Work {
    pos: Vec<f32>,
    /// Lane-interleaved appearance of a group of eight regressions, `[c][u][lane]`.
    gt: Vec<f32>,
    /// Bin index per regression and fern.
    bins: Vec<u16>,
    /// Per regression, the sum of its bin outputs in a stage (P padded to 8).
    acc: Vec<f32>,
    /// Weights of a group of regressions, transposed.
    wt: Vec<f32>,
    /// Per camera, the affine map of the sampled values ([`crate::imgproc::view_affine`]).
    affine: Vec<(f32, f32)>,
}

impl FastModel {
    pub fn new(model: &Model) -> Self {
        let nc = model.views();
        let b = model.blendshapes.len();
        let s = (1u32 << model.settings.sample_level) as f32;
        let cams = model
            .cameras
            .cameras
            .iter()
            .map(|c| {
                let k = &c.intrinsics;
                LevelCam {
                    rot: c.pose.rotation,
                    trans: c.pose.translation,
                    fx: k.fx / s,
                    fy: k.fy / s,
                    cx: (k.cx + 0.5) / s - 0.5,
                    cy: (k.cy + 0.5) / s - 0.5,
                    dist: k.distortion,
                }
            })
            .collect();
        let mut max_np = 0;
        let stages = model
            .stages
            .iter()
            .map(|st| {
                let u = st.points;
                let mut local = vec![u32::MAX; u];
                let mut used = Vec::new();
                // the cameras each point is read in
                let mut read_in = vec![0u8; u];
                for f in &st.features {
                    read_in[f.u as usize] |= f.cams;
                    read_in[f.s as usize] |= f.cams;
                }
                for f in &st.features {
                    for p in [f.u as usize, f.s as usize] {
                        if local[p] == u32::MAX {
                            local[p] = 0;
                            used.push(p);
                        }
                    }
                }
                // Spatial order (Morton code of 8 mm cells in x, y): blendshapes are local, so
                // chunks of nearby points share few of them and the sparse deltas stay short.
                let key = |p: usize| -> u64 {
                    let cell = |v: f32| ((v / 8.0 + 512.0).clamp(0.0, 1023.0)) as u64;
                    let (x, y) = (cell(st.pos0[p]), cell(st.pos0[u + p]));
                    (0..10)
                        .map(|i| (((x >> i) & 1) << (2 * i)) | (((y >> i) & 1) << (2 * i + 1)))
                        .sum()
                };
                // Grouped by the cameras they are read in, ordered so that every camera's points
                // are one contiguous range when there are two cameras (only 0, both, only 1):
                // each camera projects only its range. Then spatially.
                let class = |m: u8| -> u32 {
                    if nc == 2 {
                        [3, 0, 2, 1][m as usize & 3]
                    } else {
                        m as u32
                    }
                };
                used.sort_by_key(|&p| (class(read_in[p]), key(p), p));
                for (l, &p) in used.iter().enumerate() {
                    local[p] = l as u32;
                }
                let np = used.len().div_ceil(8) * 8;
                max_np = max_np.max(np);
                // each camera's range of points, widened to whole groups of 8
                let ranges: Vec<(usize, usize)> = (0..nc)
                    .map(|c| {
                        let idx: Vec<usize> = used
                            .iter()
                            .enumerate()
                            .filter(|(_, p)| read_in[**p] & (1 << c) != 0)
                            .map(|(l, _)| l)
                            .collect();
                        match (idx.first(), idx.last()) {
                            (Some(&a), Some(&b)) => (a / 8 * 8, (b / 8 + 1) * 8),
                            _ => (0, 0),
                        }
                    })
                    .collect();
                let mut pos0 = vec![0f32; 3 * np];
                for (l, &p) in used.iter().enumerate() {
                    for a in 0..3 {
                        pos0[a * np + l] = st.pos0[a * u + p];
                    }
                }
                // padding lanes sit at the first used point, so they project inside the image
                for l in used.len()..np {
                    for a in 0..3 {
                        pos0[a * np + l] = pos0[a * np];
                    }
                }
                let (mut ds, mut dj, mut dv) = (vec![0u32], Vec::new(), Vec::new());
                for k in 0..np / 8 {
                    for j in 0..b {
                        let mut block = [0f32; 24];
                        let mut any = false;
                        for l in 0..8 {
                            if let Some(&p) = used.get(k * 8 + l) {
                                for a in 0..3 {
                                    let d = st.deltas[(j * 3 + a) * u + p];
                                    block[a * 8 + l] = d;
                                    any |= d != 0.0;
                                }
                            }
                        }
                        if any {
                            dj.push(j as u16);
                            dv.extend_from_slice(&block);
                        }
                    }
                    ds.push(dj.len() as u32);
                }
                let mut planes = Vec::with_capacity(st.features.len() * (nc + 1));
                for f in &st.features {
                    let mut k = 0;
                    for cam in 0..nc {
                        if f.cams & (1 << cam) != 0 {
                            planes.push(f.plane[k]);
                            k += 1;
                        } else {
                            planes.push(0.0);
                        }
                    }
                    planes.push(f.plane[k]);
                }
                let p = model.dim();
                let nbins = 1usize << model.settings.depth;
                let pstride = p.div_ceil(8) * 8;
                let mut bins_q =
                    vec![0i16; st.features.len() / model.settings.depth.max(1) * nbins * pstride];
                let mut scale = vec![1f32; pstride];
                for (k, sc) in scale.iter_mut().enumerate().take(p) {
                    let max = st
                        .bins
                        .iter()
                        .skip(k)
                        .step_by(p)
                        .fold(0f32, |m, v| m.max(v.abs()));
                    if max > 0.0 {
                        *sc = max / 32767.0;
                    }
                }
                for f in 0..model.settings.ferns {
                    for b in 0..nbins {
                        for k in 0..p {
                            let v = st.bins[(f * nbins + b) * p + k] / scale[k];
                            bins_q[(f * nbins + b) * pstride + k] =
                                v.round().clamp(-32767.0, 32767.0) as i16;
                        }
                    }
                }
                FastStage {
                    np,
                    ranges,
                    pos0,
                    ds,
                    dj,
                    dv,
                    fu: st.features.iter().map(|f| local[f.u as usize]).collect(),
                    fs: st.features.iter().map(|f| local[f.s as usize]).collect(),
                    planes,
                    bins_q,
                    scale,
                    pstride,
                }
            })
            .collect();
        FastModel {
            stages,
            log: (model.settings.intensity == crate::imgproc::Intensity::Log)
                .then(crate::imgproc::log_table),
            intensity: model.settings.intensity,
            cams,
            blendshapes: b,
            dim: model.dim(),
            depth: model.settings.depth,
            ferns: model.settings.ferns,
            max_np,
        }
    }

    /// Points actually evaluated per stage (padded), for reports.
    pub fn points_per_stage(&self) -> Vec<usize> {
        self.stages.iter().map(|s| s.np).collect()
    }

    /// Scratch for batches of up to `batch` regressions.
    pub fn work_for(&self, batch: usize) -> Work {
        Work {
            pos: vec![0.0; 3 * self.max_np * batch.max(1)],
            gt: vec![0.0; self.cams.len() * self.max_np * 8],
            bins: vec![0; batch.max(1) * self.ferns],
            acc: vec![0.0; batch.max(1) * self.dim.div_ceil(8) * 8],
            wt: vec![0.0; 4 * self.blendshapes],
            affine: vec![(1.0, 0.0); self.cams.len()],
        }
    }

    /// Runs the cascade for every state in `states` (flat, updated in place), stage by stage.
    ///
    /// Per stage, every regression first finds its bin in every fern; then the bin outputs
    /// are added fern by fern across the regressions, so a fern's block of outputs is read
    /// from memory once for the whole batch (nearby states mostly land in the same bins).
    pub fn run_batch(&self, views: &Views, states: &mut [Vec<f32>], work: &mut Work) {
        self.run_batch_from(views, states, work, 0)
    }

    /// [`Self::run_batch`] from stage `first` (0-based) on: the stages before it are skipped.
    pub fn run_batch_from(
        &self,
        views: &Views,
        states: &mut [Vec<f32>],
        work: &mut Work,
        first: usize,
    ) {
        let b = self.blendshapes;
        let nc = self.cams.len();
        let nbins = 1usize << self.depth;
        let n = states.len();
        if work.pos.len() < 3 * self.max_np * n
            || work.gt.len() < nc * self.max_np * 8
            || work.bins.len() < n * self.ferns
            || work.acc.len() < n * self.dim.div_ceil(8) * 8
            || work.affine.len() < nc
        {
            *work = self.work_for(n);
        }
        for (c, a) in work.affine.iter_mut().enumerate().take(nc) {
            *a = crate::imgproc::view_affine(
                self.intensity,
                views.view(c),
                views.width,
                views.height,
            );
        }
        for st in &self.stages[first.min(self.stages.len())..] {
            let np = st.np;
            // deform every regression's points: pos = pos0 + Σ_j a_j Δ_j, four regressions
            // at a time so each sparse delta block is loaded once for all four
            let n = states.len();
            let mut g0 = 0;
            while g0 < n {
                let gn = (n - g0).min(4);
                let group = &states[g0..g0 + gn];
                let pos = &mut work.pos[g0 * 3 * np..(g0 + gn) * 3 * np];
                if work.wt.len() < 4 * b {
                    work.wt.resize(4 * b, 0.0);
                }
                match gn {
                    4 => deform_group::<4>(st, group, b, &mut work.wt, pos),
                    3 => deform_group::<3>(st, group, b, &mut work.wt, pos),
                    2 => deform_group::<2>(st, group, b, &mut work.wt, pos),
                    _ => deform_group::<1>(st, group, b, &mut work.wt, pos),
                }
                g0 += gn;
            }
            // Project and sample, then find every fern's bin, eight regressions at a time: the
            // appearance is stored lane-interleaved (`gt[c][u][lane]`), so one SIMD pass over
            // the features evaluates eight regressions.
            let mut g0 = 0;
            while g0 < n {
                let gn = (n - g0).min(8);
                for lane in 0..gn {
                    let r = g0 + lane;
                    let state = &states[r];
                    let pos = &work.pos[r * 3 * np..(r + 1) * 3 * np];
                    let q = Quat::from_xyzw(state[b], state[b + 1], state[b + 2], state[b + 3])
                        .normalize();
                    let t = Vec3::new(state[b + 4], state[b + 5], state[b + 6]);
                    let rot = Mat3::from_quat(q);
                    for (c, cam) in self.cams.iter().enumerate() {
                        let m = cam.rot * rot;
                        let tr = cam.rot * t + cam.trans;
                        let out = &mut work.gt[c * np * 8..(c + 1) * np * 8];
                        project_sample(
                            pos,
                            np,
                            st.ranges[c],
                            m,
                            tr,
                            cam,
                            views.view(c),
                            views.width,
                            views.height,
                            self.log,
                            work.affine[c],
                            out,
                            lane,
                        );
                    }
                }
                let gt = &work.gt[..nc * np * 8];
                for f in 0..self.ferns {
                    let mut bins = i32x8::splat(0);
                    for d in 0..self.depth {
                        let i = f * self.depth + d;
                        let (u, s) = (st.fu[i] as usize, st.fs[i] as usize);
                        let h = &st.planes[i * (nc + 1)..(i + 1) * (nc + 1)];
                        let mut v = f32x8::splat(h[nc]);
                        for (c, &hc) in h[..nc].iter().enumerate() {
                            let gu = load8(&gt[(c * np + u) * 8..]);
                            let gs = load8(&gt[(c * np + s) * 8..]);
                            v = f32x8::splat(hc).mul_add(gu - gs, v);
                        }
                        let bit: i32x8 = bytemuck::cast(v.simd_gt(f32x8::splat(0.0)));
                        bins |= (bit & i32x8::splat(1)) << d as i32;
                    }
                    for (lane, &bin) in bins.to_array().iter().enumerate().take(gn) {
                        work.bins[(g0 + lane) * self.ferns + f] = bin as u16;
                    }
                }
                g0 += gn;
            }
            // bin outputs, fern by fern across the batch, dequantised 8 at a time into an
            // f32 accumulator per regression
            let ps = st.pstride;
            for (r, acc) in work.acc.chunks_mut(ps).take(states.len()).enumerate() {
                let bins = &work.bins[r * self.ferns..(r + 1) * self.ferns];
                let rows = bins
                    .iter()
                    .enumerate()
                    .map(|(f, &bin)| (f * nbins + bin as usize) * ps);
                match ps / 8 {
                    1 => accumulate::<1>(&st.bins_q, rows, acc),
                    2 => accumulate::<2>(&st.bins_q, rows, acc),
                    3 => accumulate::<3>(&st.bins_q, rows, acc),
                    4 => accumulate::<4>(&st.bins_q, rows, acc),
                    5 => accumulate::<5>(&st.bins_q, rows, acc),
                    6 => accumulate::<6>(&st.bins_q, rows, acc),
                    7 => accumulate::<7>(&st.bins_q, rows, acc),
                    8 => accumulate::<8>(&st.bins_q, rows, acc),
                    9 => accumulate::<9>(&st.bins_q, rows, acc),
                    10 => accumulate::<10>(&st.bins_q, rows, acc),
                    11 => accumulate::<11>(&st.bins_q, rows, acc),
                    12 => accumulate::<12>(&st.bins_q, rows, acc),
                    _ => accumulate_any(&st.bins_q, rows, acc),
                }
            }
            // the sums are in quantisation steps: scale once per variable
            for (state, acc) in states.iter_mut().zip(work.acc.chunks(ps)) {
                for ((s, a), sc) in state.iter_mut().zip(acc).zip(&st.scale) {
                    *s += a * sc;
                }
            }
            for state in states.iter_mut() {
                normalize_quat(state);
            }
        }
    }
}

/// Sums the i16 bin rows starting at `rows` (each `8·C` long) into `out`, keeping the
/// running sums in registers.
#[inline(always)]
fn accumulate<const C: usize>(bins: &[i16], rows: impl Iterator<Item = usize>, out: &mut [f32]) {
    let mut acc = [f32x8::splat(0.0); C];
    for start in rows {
        let row = &bins[start..start + 8 * C];
        for (k, a) in acc.iter_mut().enumerate() {
            let q: [i16; 8] = row[k * 8..k * 8 + 8].try_into().unwrap_or([0; 8]);
            *a += f32x8::from_i32x8(i32x8::from_i16x8(i16x8::new(q)));
        }
    }
    for (k, a) in acc.iter().enumerate() {
        out[k * 8..k * 8 + 8].copy_from_slice(&a.to_array());
    }
}

/// [`accumulate`] for rows of any length (a multiple of 8), through memory.
fn accumulate_any(bins: &[i16], rows: impl Iterator<Item = usize>, out: &mut [f32]) {
    out.fill(0.0);
    let n = out.len();
    for start in rows {
        for (o, &q) in out.iter_mut().zip(&bins[start..start + n]) {
            *o += q as f32;
        }
    }
}

/// Deforms the stage's points for `G` regressions at once into `pos` (`G` blocks of
/// `[axis][np]`).
fn deform_group<const G: usize>(
    st: &FastStage,
    group: &[Vec<f32>],
    b: usize,
    wt: &mut [f32],
    pos: &mut [f32],
) {
    let np = st.np;
    // weights transposed: wt[j·G + r]
    for (r, s) in group.iter().enumerate().take(G) {
        for j in 0..b {
            wt[j * G + r] = s[j];
        }
    }
    for k in 0..np / 8 {
        let base = [
            load8(&st.pos0[k * 8..]),
            load8(&st.pos0[np + k * 8..]),
            load8(&st.pos0[2 * np + k * 8..]),
        ];
        let mut acc = [base; G];
        for e in st.ds[k] as usize..st.ds[k + 1] as usize {
            let d = &st.dv[e * 24..e * 24 + 24];
            let (dx, dy, dz) = (load8(d), load8(&d[8..]), load8(&d[16..]));
            let j = st.dj[e] as usize;
            let wj = &wt[j * G..j * G + G];
            for r in 0..G {
                let wr = f32x8::splat(wj[r]);
                acc[r][0] = wr.mul_add(dx, acc[r][0]);
                acc[r][1] = wr.mul_add(dy, acc[r][1]);
                acc[r][2] = wr.mul_add(dz, acc[r][2]);
            }
        }
        for (r, a) in acc.iter().enumerate() {
            let o = r * 3 * np;
            pos[o + k * 8..o + k * 8 + 8].copy_from_slice(&a[0].to_array());
            pos[o + np + k * 8..o + np + k * 8 + 8].copy_from_slice(&a[1].to_array());
            pos[o + 2 * np + k * 8..o + 2 * np + k * 8 + 8].copy_from_slice(&a[2].to_array());
        }
    }
}

#[inline(always)]
fn load8(s: &[f32]) -> f32x8 {
    f32x8::new(s[..8].try_into().unwrap_or([0.0; 8]))
}

/// Transforms, projects (with distortion, at the pyramid level) and bilinearly samples `np`
/// SoA points, 8 at a time, writing point u's value to `out[u * 8 + lane]`.
#[allow(clippy::too_many_arguments)]
fn project_sample(
    pos: &[f32],
    np: usize,
    range: (usize, usize),
    m: Mat3,
    t: Vec3,
    k: &LevelCam,
    img: &[u8],
    w: usize,
    h: usize,
    log: Option<&[f32]>,
    (mul, add): (f32, f32),
    out: &mut [f32],
    lane: usize,
) {
    let sp = f32x8::splat;
    let (m00, m01, m02) = (sp(m.x_axis.x), sp(m.y_axis.x), sp(m.z_axis.x));
    let (m10, m11, m12) = (sp(m.x_axis.y), sp(m.y_axis.y), sp(m.z_axis.y));
    let (m20, m21, m22) = (sp(m.x_axis.z), sp(m.y_axis.z), sp(m.z_axis.z));
    let (tx, ty, tz) = (sp(t.x), sp(t.y), sp(t.z));
    let [k1, k2, p1, p2, k3] = k.dist.map(sp);
    let (fx, fy, cx, cy) = (sp(k.fx), sp(k.fy), sp(k.cx), sp(k.cy));
    let (xmax, ymax) = (sp(w as f32 - 1.001), sp(h as f32 - 1.001));
    let (zero, one, two, eps) = (sp(0.0), sp(1.0), sp(2.0), sp(1e-3));
    let load = |s: &[f32]| f32x8::new(s[..8].try_into().unwrap_or([0.0; 8]));
    for i in (range.0..range.1).step_by(8) {
        let (px, py, pz) = (
            load(&pos[i..]),
            load(&pos[np + i..]),
            load(&pos[2 * np + i..]),
        );
        let x = m00.mul_add(px, m01.mul_add(py, m02.mul_add(pz, tx)));
        let y = m10.mul_add(px, m11.mul_add(py, m12.mul_add(pz, ty)));
        let z = m20
            .mul_add(px, m21.mul_add(py, m22.mul_add(pz, tz)))
            .max(eps);
        let iz = one / z;
        let (xn, yn) = (x * iz, y * iz);
        let r2 = xn * xn + yn * yn;
        let radial = one + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xy = xn * yn;
        let xd = xn * radial + two * p1 * xy + p2 * (r2 + two * xn * xn);
        let yd = yn * radial + p1 * (r2 + two * yn * yn) + two * p2 * xy;
        let u = fx.mul_add(xd, cx).max(zero).min(xmax);
        let v = fy.mul_add(yd, cy).max(zero).min(ymax);
        let ui: i32x8 = u.trunc_int();
        let vi: i32x8 = v.trunc_int();
        let fu = u - f32x8::from_i32x8(ui);
        let fv = v - f32x8::from_i32x8(vi);
        let (ua, va) = (ui.to_array(), vi.to_array());
        let (mut a, mut b, mut c, mut d) = ([0f32; 8], [0f32; 8], [0f32; 8], [0f32; 8]);
        for l in 0..8 {
            let idx = va[l] as usize * w + ua[l] as usize;
            let q = &img[idx..idx + w + 2];
            a[l] = q[0] as f32;
            b[l] = q[1] as f32;
            c[l] = q[w] as f32;
            d[l] = q[w + 1] as f32;
        }
        let (a, b, c, d) = (f32x8::new(a), f32x8::new(b), f32x8::new(c), f32x8::new(d));
        let top = fu.mul_add(b - a, a);
        let bot = fu.mul_add(d - c, c);
        let val = fv.mul_add(bot - top, top).to_array();
        match log {
            None => {
                for (l, v) in val.iter().enumerate() {
                    out[(i + l) * 8 + lane] = mul.mul_add(*v, add);
                }
            }
            Some(table) => {
                for (l, v) in val.iter().enumerate() {
                    out[(i + l) * 8 + lane] = table[crate::imgproc::log_index(*v)];
                }
            }
        }
    }
}
