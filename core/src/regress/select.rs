//! Correlation-based feature selection (§4.1.2, Eq. 7).
//!
//! The residuals are projected to 1-D, y = (Ŝ − S)·υ with υ uniform in [−1, 1] per variable
//! times β. Each candidate feature (a point pair) is projected to 1-D too: for the
//! multi-view features with the foreshortening vector, ρ_u = α_u · g_u; for the stacked
//! baseline, ρ is the single camera's intensity. The score of a pair is the correlation
//!
//! corr(y, ρ_u − ρ_s) = (Cov(y, ρ_u) − Cov(y, ρ_s)) / sqrt(Var(y) · Var(ρ_u − ρ_s)),
//!
//! where Cov(y, ρ_u) is computed once per projection for every point (the trick of Cao et
//! al.), and Var(ρ_u − ρ_s) once per stage for every candidate pair. Choices where the paper
//! is terse: the denominator takes the square root (Pearson's correlation; Eq. 7 as printed
//! omits it, which would favour low-variance pairs), and candidates are ranked by the
//! absolute correlation, since a fern's split works as well on either sign.
//!
//! That is [`super::Selection::Foreshortening`]. ferncap's default,
//! [`super::Selection::Multiple`], scores a multi-view pair by its multiple correlation
//! ([`best_multi`]) over per-camera rows instead.

use rayon::prelude::*;
use wide::{f32x8, i32x8, u16x8};

/// A candidate feature: two rows of the ρ matrix, the points they belong to, and the cameras
/// whose differences the feature uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Candidate {
    pub ru: u32,
    pub rs: u32,
    pub u: u16,
    pub s: u16,
    pub cams: u8,
}

/// Rows of M values each (one row per projected point appearance, over all samples).
#[derive(Clone, Copy)]
pub struct Rows<'a> {
    pub data: &'a [f32],
    pub m: usize,
}

impl<'a> Rows<'a> {
    #[inline]
    pub fn row(&self, r: usize) -> &'a [f32] {
        &self.data[r * self.m..(r + 1) * self.m]
    }
    pub fn count(&self) -> usize {
        self.data.len() / self.m.max(1)
    }
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

/// Var(ρ_u − ρ_s) of every candidate.
pub fn pair_variances(rows: Rows<'_>, cands: &[Candidate]) -> Vec<f32> {
    cands
        .par_iter()
        .map(|c| {
            let (a, b) = (rows.row(c.ru as usize), rows.row(c.rs as usize));
            let mut s = 0f64;
            let mut s2 = 0f64;
            for (x, y) in a.iter().zip(b) {
                let d = (x - y) as f64;
                s += d;
                s2 += d * d;
            }
            let n = a.len().max(1) as f64;
            ((s2 / n) - (s / n).powi(2)).max(0.0) as f32
        })
        .collect()
}

/// Centres each projection in place and returns its variance.
pub fn center(ys: &mut [Vec<f32>]) -> Vec<f32> {
    ys.iter_mut()
        .map(|y| {
            let m = mean(y) as f32;
            y.iter_mut().for_each(|v| *v -= m);
            (y.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>() / y.len().max(1) as f64) as f32
        })
        .collect()
}

/// Rows of M samples stored as 16-bit codes: value = lo + step · code, with lo and step per
/// row (the row's minimum and range / 65535), so a value is off by at most step / 2: for
/// intensities in DN, about 0.002 DN per 255 DN of range. Feature selection reads the
/// covariances from these (half the memory traffic of f32 rows, which is what the kernel
/// waits on: the built-in actor's 2400 × 69 080 rows at NI = 14 are 663 MB as f32, read once
/// per fern); the splits and the pair inverses read the f32 rows.
pub struct QuantizedRows {
    codes: Vec<u16>,
    lo: Vec<f32>,
    step: Vec<f32>,
    m: usize,
}

impl QuantizedRows {
    /// Quantizes every row of `rows`; rows whose `used` entry is false are left at code 0
    /// (the covariances skip them). A constant row has step 0 and reads back exactly.
    pub fn new(rows: Rows<'_>, used: Option<&[bool]>) -> Self {
        let (n, m) = (rows.count(), rows.m);
        let mut codes = vec![0u16; n * m];
        let mut lo = vec![0f32; n];
        let mut step = vec![0f32; n];
        codes
            .par_chunks_mut(m.max(1))
            .zip(lo.par_iter_mut().zip(step.par_iter_mut()))
            .enumerate()
            .for_each(|(r, (q, (lo, step)))| {
                if used.is_some_and(|u| !u[r]) {
                    return;
                }
                let row = rows.row(r);
                let (min, max) = row
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                        (a.min(v), b.max(v))
                    });
                if !(min.is_finite() && max.is_finite()) {
                    return;
                }
                *lo = min;
                *step = (max - min) / u16::MAX as f32;
                if *step > 0.0 {
                    let inv = 1.0 / *step;
                    for (c, &v) in q.iter_mut().zip(row) {
                        *c = ((v - min) * inv).round() as u16;
                    }
                }
            });
        QuantizedRows { codes, lo, step, m }
    }

    /// The value of row `r` at sample `i` as stored.
    pub fn value(&self, r: usize, i: usize) -> f32 {
        self.lo[r] + self.step[r] * self.codes[r * self.m + i] as f32
    }
}

/// What [`covariances`] reads: rows of M samples, each 8 at a time as f32 lanes.
pub trait CovarianceRows: Sync {
    type Elem: Copy + Sync;
    fn m(&self) -> usize;
    fn count(&self) -> usize;
    fn row_of(&self, r: usize) -> &[Self::Elem];
    /// Samples `v[..8]` as f32 lanes.
    fn load8(v: &[Self::Elem]) -> f32x8;
    fn one(v: Self::Elem) -> f32;
    /// Cov(ρ_r, y) from the row's dot product with y and Σ y.
    fn finish(&self, r: usize, dot: f32, sum_y: f32, inv_m: f32) -> f32;
}

impl CovarianceRows for Rows<'_> {
    type Elem = f32;
    fn m(&self) -> usize {
        self.m
    }
    fn count(&self) -> usize {
        Rows::count(self)
    }
    fn row_of(&self, r: usize) -> &[f32] {
        self.row(r)
    }
    #[inline(always)]
    fn load8(v: &[f32]) -> f32x8 {
        f32x8::new(lanes(v))
    }
    #[inline(always)]
    fn one(v: f32) -> f32 {
        v
    }
    fn finish(&self, _r: usize, dot: f32, _sum_y: f32, inv_m: f32) -> f32 {
        dot * inv_m
    }
}

impl CovarianceRows for QuantizedRows {
    type Elem = u16;
    fn m(&self) -> usize {
        self.m
    }
    fn count(&self) -> usize {
        self.lo.len()
    }
    fn row_of(&self, r: usize) -> &[u16] {
        &self.codes[r * self.m..(r + 1) * self.m]
    }
    #[inline(always)]
    fn load8(v: &[u16]) -> f32x8 {
        let q: [u16; 8] = v[..8].try_into().unwrap_or([0; 8]);
        f32x8::from_i32x8(i32x8::from_u16x8(u16x8::new(q)))
    }
    #[inline(always)]
    fn one(v: u16) -> f32 {
        v as f32
    }
    fn finish(&self, r: usize, dot: f32, sum_y: f32, inv_m: f32) -> f32 {
        (self.step[r] * dot + self.lo[r] * sum_y) * inv_m
    }
}

/// `out[r * D + d] = Cov(ρ_r, y_d)` for every row r, with the projections `ys` already
/// centred (so Cov = mean(ρ_r · y_d)). Parallel over blocks of [`ROW_BLOCK`] rows, 8-wide
/// SIMD over samples, up to [`FUSED`] projections per pass over a row ([`dots`]), the samples
/// in blocks of [`SAMPLE_BLOCK`] so that the projections' block stays in L1 while the block's
/// rows read it. Rows whose `used` entry is false (a point in a camera that does not see it,
/// which no candidate reads) are skipped and left at zero; `None` computes every row. Each
/// covariance is summed in the same order whatever the blocks and the number of projections.
pub fn covariances<R: CovarianceRows>(
    rows: &R,
    ys: &[Vec<f32>],
    used: Option<&[bool]>,
    out: &mut Vec<f32>,
) {
    let d = ys.len();
    let m = rows.m();
    out.resize(rows.count() * d, 0.0);
    if d == 0 {
        return;
    }
    let inv = 1.0 / m.max(1) as f32;
    let sum_y: Vec<f32> = ys
        .iter()
        .map(|y| y.iter().map(|&v| v as f64).sum::<f64>() as f32)
        .collect();
    out.par_chunks_mut(d * ROW_BLOCK)
        .enumerate()
        .for_each(|(b, o)| {
            let first = b * ROW_BLOCK;
            let block: Vec<usize> = (first..first + o.len() / d)
                .filter(|&r| used.is_none_or(|u| u[r]))
                .collect();
            o.iter_mut().for_each(|v| *v = 0.0);
            for (g, y) in ys.chunks(FUSED).enumerate() {
                let k0 = g * FUSED;
                match y.len() {
                    1 => dots::<R, 1>(rows, &block, y, first, k0, d, o),
                    2 => dots::<R, 2>(rows, &block, y, first, k0, d, o),
                    3 => dots::<R, 3>(rows, &block, y, first, k0, d, o),
                    4 => dots::<R, 4>(rows, &block, y, first, k0, d, o),
                    5 => dots::<R, 5>(rows, &block, y, first, k0, d, o),
                    6 => dots::<R, 6>(rows, &block, y, first, k0, d, o),
                    7 => dots::<R, 7>(rows, &block, y, first, k0, d, o),
                    _ => dots::<R, 8>(rows, &block, y, first, k0, d, o),
                }
            }
            for &r in &block {
                for k in 0..d {
                    let v = &mut o[(r - first) * d + k];
                    *v = rows.finish(r, *v, sum_y[k], inv);
                }
            }
        });
}

/// The most projections [`covariances`] reads a row for in one pass: each has its own
/// accumulator, so their FMA chains overlap (one projection at a time waited out every FMA's
/// latency: 36 % of the built-in actor's training, stop 29).
pub const FUSED: usize = 8;

/// Rows per task of [`covariances`].
pub const ROW_BLOCK: usize = 8;

/// Samples per block of [`covariances`] (a multiple of 8): 8 projections' block is 32 KiB.
pub const SAMPLE_BLOCK: usize = 1024;

/// For the N projections `ys` (projections k0.. of D), `out[(r − first)·D + k0 + k] =
/// Σ_i row_r[i] · ys[k][i]` for every row r of `block`. Each sum is accumulated in the same
/// order as a dot product of its own (8 lanes, then the tail), so the result depends neither
/// on N nor on the blocks.
#[inline]
fn dots<R: CovarianceRows, const N: usize>(
    rows: &R,
    block: &[usize],
    ys: &[Vec<f32>],
    first: usize,
    k0: usize,
    d: usize,
    out: &mut [f32],
) {
    let m = rows.m();
    let ys: [&[f32]; N] = std::array::from_fn(|k| &ys[k][..m]);
    let chunks = m / 8;
    let mut acc = [[f32x8::splat(0.0); N]; ROW_BLOCK];
    for c0 in (0..chunks).step_by(SAMPLE_BLOCK / 8) {
        let c1 = (c0 + SAMPLE_BLOCK / 8).min(chunks);
        for (a, &r) in acc.iter_mut().zip(block) {
            let row = rows.row_of(r);
            let mut s = *a;
            for i in c0..c1 {
                let x = R::load8(&row[i * 8..]);
                for k in 0..N {
                    s[k] = x.mul_add(f32x8::new(lanes(&ys[k][i * 8..])), s[k]);
                }
            }
            *a = s;
        }
    }
    for (a, &r) in acc.iter().zip(block) {
        let row = rows.row_of(r);
        for k in 0..N {
            let mut s = a[k].reduce_add();
            for i in chunks * 8..m {
                s += R::one(row[i]) * ys[k][i];
            }
            out[(r - first) * d + k0 + k] = s;
        }
    }
}

/// The first 8 values of `v` (at least 8 long).
#[inline(always)]
fn lanes(v: &[f32]) -> [f32; 8] {
    v[..8].try_into().unwrap_or([0.0; 8])
}

/// The candidate with the highest |corr| with projection `d`, skipping `exclude`d indices
/// and candidates without variance.
pub fn best(
    cands: &[Candidate],
    var_pair: &[f32],
    cov: &[f32],
    d: usize,
    depth: usize,
    var_y: f32,
    exclude: &[usize],
) -> Option<usize> {
    if !(var_y > 0.0) {
        return None;
    }
    let mut best: Option<(f32, usize)> = None;
    for (i, c) in cands.iter().enumerate() {
        let v = var_pair[i];
        if !(v > 1e-9) || exclude.contains(&i) {
            continue;
        }
        let num = cov[c.ru as usize * depth + d] - cov[c.rs as usize * depth + d];
        let corr = (num / (var_y * v).sqrt()).abs();
        if best.is_none_or(|(b, _)| corr > b) {
            best = Some((corr, i));
        }
    }
    best.map(|b| b.1)
}

/// The inverse covariance Σ⁻¹ of every candidate's difference vector δ′ (k × k, row-major,
/// k = its camera count) and the per-camera rows δ′ reads, for [`best_multi`].
pub struct PairInverses {
    /// Per candidate: start of its inverse in `data` and of its rows in `rows`; its k.
    index: Vec<(u32, u32, u8)>,
    data: Vec<f32>,
    /// Rows `u·C + c` and `s·C + c` of each of the candidate's cameras, interleaved.
    rows: Vec<u32>,
}

/// Computes Σ⁻¹ of δ′ = (g_u,c − g_s,c) over the candidate's cameras c, for every candidate,
/// with [`super::hyperplane::RIDGE`] on the diagonal. `g` has one row per point and camera
/// (`u·C + c`). A candidate whose δ′ has no variance gets k = 0 and is never selected.
pub fn pair_inverses(g: Rows<'_>, cands: &[Candidate], nc: usize) -> PairInverses {
    let m = g.m;
    let per: Vec<(Vec<f32>, Vec<u32>)> = cands
        .par_iter()
        .map(|c| {
            let cams: Vec<usize> = (0..nc).filter(|&k| c.cams & (1 << k) != 0).collect();
            let k = cams.len().min(8);
            let rows: Vec<u32> = cams[..k]
                .iter()
                .flat_map(|&cam| {
                    [
                        (c.u as usize * nc + cam) as u32,
                        (c.s as usize * nc + cam) as u32,
                    ]
                })
                .collect();
            let (ra, rb): (Vec<&[f32]>, Vec<&[f32]>) = rows
                .chunks_exact(2)
                .map(|r| (g.row(r[0] as usize), g.row(r[1] as usize)))
                .unzip();
            let mut sum = [0f64; 8];
            let mut sq = [0f64; 64];
            let mut dv = [0f64; 8];
            for j in 0..m {
                for i in 0..k {
                    dv[i] = (ra[i][j] - rb[i][j]) as f64;
                    sum[i] += dv[i];
                }
                for i in 0..k {
                    for l in i..k {
                        sq[i * k + l] += dv[i] * dv[l];
                    }
                }
            }
            match super::hyperplane::inverse_from_sums(&sum[..k], &sq, m.max(1) as f64, k) {
                Some(inv) => (inv.iter().map(|&v| v as f32).collect(), rows),
                None => (Vec::new(), Vec::new()),
            }
        })
        .collect();
    let mut out = PairInverses {
        index: Vec::with_capacity(cands.len()),
        data: Vec::new(),
        rows: Vec::new(),
    };
    for (inv, rows) in per {
        out.index.push((
            out.data.len() as u32,
            out.rows.len() as u32,
            (rows.len() / 2) as u8,
        ));
        out.data.extend(inv);
        out.rows.extend(rows);
    }
    out
}

/// The candidate with the highest multiple correlation R with projection `d`:
/// R² = cᵀ Σ⁻¹ c / Var(y_d), with c_i = Cov(y, g_u,cᵢ) − Cov(y, g_s,cᵢ) over the candidate's
/// cameras, the correlation of y with the best linear projection of δ′. For a one-camera
/// pair it is |corr| of Eq. 7 without any projection. `cov` is [`covariances`] over the
/// per-camera rows.
pub fn best_multi(
    inv: &PairInverses,
    cov: &[f32],
    d: usize,
    depth: usize,
    var_y: f32,
    exclude: &[usize],
) -> Option<usize> {
    if !(var_y > 0.0) {
        return None;
    }
    let mut best: Option<(f32, usize)> = None;
    let mut cv = [0f32; 8];
    let at = |r: u32| cov[r as usize * depth + d];
    for (i, &(o, ro, k)) in inv.index.iter().enumerate() {
        let (o, ro, k) = (o as usize, ro as usize, k as usize);
        let rows = &inv.rows[ro..ro + 2 * k];
        let a = &inv.data[o..o + k * k];
        let r2 = match k {
            0 => continue,
            1 => {
                let c = at(rows[0]) - at(rows[1]);
                a[0] * c * c
            }
            2 => {
                let (c0, c1) = (at(rows[0]) - at(rows[1]), at(rows[2]) - at(rows[3]));
                a[0] * c0 * c0 + (a[1] + a[2]) * c0 * c1 + a[3] * c1 * c1
            }
            _ => {
                for x in 0..k {
                    cv[x] = at(rows[2 * x]) - at(rows[2 * x + 1]);
                }
                let mut r2 = 0f32;
                for x in 0..k {
                    let row: f32 = (0..k).map(|y| a[x * k + y] * cv[y]).sum();
                    r2 += cv[x] * row;
                }
                r2
            }
        };
        if best.is_none_or(|(b, _)| r2 > b) && !exclude.contains(&i) {
            best = Some((r2, i));
        }
    }
    best.map(|b| b.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn correlation_ranking_recovers_a_planted_feature() {
        // 40 rows of random appearance over 500 samples; the residual projection y is the
        // difference of rows 7 and 23 plus a little noise. Every pair of rows is a candidate.
        let (r, m) = (40, 500);
        let mut rng = Rng::new(5);
        let data: Vec<f32> = (0..r * m).map(|_| rng.range(0.0, 255.0)).collect();
        let rows = Rows { data: &data, m };
        let mut y: Vec<f32> = (0..m)
            .map(|i| 0.01 * (data[7 * m + i] - data[23 * m + i]) + rng.normal() * 0.2)
            .collect();
        let mut cands = Vec::new();
        for a in 0..r {
            for b in a + 1..r {
                cands.push(Candidate {
                    ru: a as u32,
                    rs: b as u32,
                    u: a as u16,
                    s: b as u16,
                    cams: 1,
                });
            }
        }
        let vp = pair_variances(rows, &cands);
        let mut ys = vec![std::mem::take(&mut y)];
        let var_y = center(&mut ys);
        let mut cov = Vec::new();
        covariances(&rows, &ys, None, &mut cov);
        let i = best(&cands, &vp, &cov, 0, 1, var_y[0], &[]).unwrap();
        assert_eq!((cands[i].u, cands[i].s), (7, 23));
        // excluding it, the next best is a pair sharing one of the planted rows
        let j = best(&cands, &vp, &cov, 0, 1, var_y[0], &[i]).unwrap();
        assert!(cands[j].u == 7 || cands[j].s == 23 || cands[j].u == 23 || cands[j].s == 7);
        // the covariance kernel matches a plain computation
        let plain: f32 = (0..m).map(|k| data[3 * m + k] * ys[0][k]).sum::<f32>() / m as f32;
        assert!((cov[3] - plain).abs() < 1e-2 * plain.abs().max(1.0));
    }

    #[test]
    fn fused_covariances_equal_one_row_and_projection_at_a_time_bit_for_bit() {
        // 19 rows (two blocks of ROW_BLOCK and a part) over 2 203 samples (two sample
        // blocks, a part and a tail: not a multiple of 8), some rows unused; 1 to 19
        // projections (one to three passes of FUSED). Each covariance must be exactly what
        // the row alone and the projection alone give, so neither fusing nor blocking
        // changes a trained model
        let (r, m) = (19, 2 * SAMPLE_BLOCK + 155);
        let mut rng = Rng::new(11);
        let data: Vec<f32> = (0..r * m).map(|_| rng.range(0.0, 255.0)).collect();
        let rows = Rows { data: &data, m };
        let used: Vec<bool> = (0..r).map(|i| !matches!(i, 1 | 2 | 9 | 16)).collect();
        for d in [1, 2, 5, FUSED, FUSED + 3, 2 * FUSED + 3] {
            let ys: Vec<Vec<f32>> = (0..d)
                .map(|_| (0..m).map(|_| rng.normal()).collect())
                .collect();
            let mut cov = Vec::new();
            covariances(&rows, &ys, Some(&used), &mut cov);
            assert_eq!(cov.len(), r * d);
            for row in 0..r {
                let alone = Rows {
                    data: rows.row(row),
                    m,
                };
                for (k, y) in ys.iter().enumerate() {
                    let got = cov[row * d + k];
                    if !used[row] {
                        assert_eq!(got, 0.0, "unused row {row}");
                        continue;
                    }
                    let mut one = Vec::new();
                    covariances(&alone, std::slice::from_ref(y), None, &mut one);
                    assert_eq!(
                        got.to_bits(),
                        one[0].to_bits(),
                        "row {row}, projection {k} of {d}"
                    );
                    // and it is the covariance
                    let plain = (0..m).map(|i| data[row * m + i] * y[i]).sum::<f32>() / m as f32;
                    assert!((got - plain).abs() < 1e-3 * plain.abs().max(1.0));
                }
            }
        }
    }

    #[test]
    fn quantized_rows_read_back_within_half_a_step_and_give_the_covariances() {
        // 19 rows over 2 203 samples in DN, one constant and one unused; the 16-bit rows'
        // covariances against the f32 rows' (the values off by at most step / 2)
        let (r, m) = (19, 2 * SAMPLE_BLOCK + 155);
        let mut rng = Rng::new(5);
        let mut data: Vec<f32> = (0..r * m).map(|_| rng.range(0.0, 255.0)).collect();
        data[4 * m..5 * m].iter_mut().for_each(|v| *v = 17.25);
        let rows = Rows { data: &data, m };
        let used: Vec<bool> = (0..r).map(|i| i != 11).collect();
        let q = QuantizedRows::new(rows, Some(&used));
        for row in (0..r).filter(|&i| used[i]) {
            let max_err = (0..m)
                .map(|i| (q.value(row, i) - data[row * m + i]).abs())
                .fold(0f32, f32::max);
            // step = range / 65535 ≤ 255 / 65535; half of it, and f32 rounding
            assert!(
                max_err <= 0.5 * 255.0 / 65535.0 + 1e-4,
                "row {row}: {max_err}"
            );
        }
        assert_eq!(q.value(4, 7), 17.25, "a constant row reads back exactly");
        // projections with a mean of 0.5 (the row minimum's term matters) and centred ones
        let mut ys: Vec<Vec<f32>> = (0..5)
            .map(|_| (0..m).map(|_| 0.5 + rng.normal()).collect())
            .collect();
        for centred in [false, true] {
            if centred {
                center(&mut ys);
            }
            let (mut exact, mut coded) = (Vec::new(), Vec::new());
            covariances(&rows, &ys, Some(&used), &mut exact);
            covariances(&q, &ys, Some(&used), &mut coded);
            for (i, (a, b)) in exact.iter().zip(&coded).enumerate() {
                // the code errors are uniform within ±step / 2 and independent of y: their
                // mean product with y ~ step / √12 / √M ≈ 3e-5, plus f32 summation
                assert!(
                    (a - b).abs() < 3e-4,
                    "row {}, projection {}: {a} vs {b} (centred: {centred})",
                    i / 5,
                    i % 5
                );
            }
            assert!(
                coded[11 * 5..12 * 5].iter().all(|&v| v == 0.0),
                "the unused row"
            );
            if centred {
                // the constant row's covariance with centred projections is ~0
                assert!(coded[4 * 5..5 * 5].iter().all(|v| v.abs() < 1e-4));
            }
        }
    }

    #[test]
    fn multiple_correlation_finds_what_the_views_disagree_on() {
        // 30 points seen by two cameras that agree up to a small per-point disagreement e;
        // y is the disagreement of points 7 and 23. The foreshortening projection (a sum over
        // the views) buries it under the shared texture; the multiple correlation finds it.
        let (np, m, nc) = (30, 600, 2);
        let mut rng = Rng::new(11);
        let mut g = vec![0f32; np * nc * m];
        let mut e = vec![0f32; np * m];
        for u in 0..np {
            for j in 0..m {
                let t = rng.range(0.0, 255.0);
                e[u * m + j] = rng.normal();
                g[(u * nc) * m + j] = t;
                g[(u * nc + 1) * m + j] = t + e[u * m + j];
            }
        }
        let mut ys = vec![
            (0..m)
                .map(|j| e[7 * m + j] - e[23 * m + j] + 0.1 * rng.normal())
                .collect::<Vec<f32>>(),
        ];
        let var_y = center(&mut ys)[0];
        let mut md = Vec::new();
        for a in 0..np {
            for b in a + 1..np {
                md.push(Candidate {
                    ru: a as u32,
                    rs: b as u32,
                    u: a as u16,
                    s: b as u16,
                    cams: 0b11,
                });
            }
        }
        let g_rows = Rows { data: &g, m };
        let inv = pair_inverses(g_rows, &md, nc);
        let mut cov = Vec::new();
        covariances(&g_rows, &ys, None, &mut cov);
        let i = best_multi(&inv, &cov, 0, 1, var_y, &[]).unwrap();
        assert_eq!((md[i].u, md[i].s), (7, 23));
        // the foreshortening projection (α = 1 in both views) does not rank it first
        let rho: Vec<f32> = (0..np)
            .flat_map(|u| (0..m).map(move |j| (u, j)))
            .map(|(u, j)| g[(u * nc) * m + j] + g[(u * nc + 1) * m + j])
            .collect();
        let rho_rows = Rows { data: &rho, m };
        let vp = pair_variances(rho_rows, &md);
        let mut cov1 = Vec::new();
        covariances(&rho_rows, &ys, None, &mut cov1);
        let j = best(&md, &vp, &cov1, 0, 1, var_y, &[]).unwrap();
        assert_ne!((md[j].u, md[j].s), (7, 23));
        // skipped rows stay zero and do not change the used ones
        let used: Vec<bool> = (0..np * nc).map(|r| r % 3 != 0).collect();
        let mut cov2 = Vec::new();
        covariances(&g_rows, &ys, Some(&used), &mut cov2);
        for r in 0..np * nc {
            assert_eq!(cov2[r], if used[r] { cov[r] } else { 0.0 });
        }
    }

    #[test]
    fn multiple_correlation_of_one_camera_is_pearson() {
        // For one-camera pairs R equals |corr| of the difference, so both rankings agree.
        let (r, m) = (20, 400);
        let mut rng = Rng::new(2);
        let data: Vec<f32> = (0..r * m).map(|_| rng.range(0.0, 255.0)).collect();
        let rows = Rows { data: &data, m };
        let mut ys = vec![
            (0..m)
                .map(|i| 0.02 * (data[3 * m + i] - data[12 * m + i]) + rng.normal())
                .collect::<Vec<f32>>(),
        ];
        let var_y = center(&mut ys)[0];
        let mut cands = Vec::new();
        for a in 0..r {
            for b in a + 1..r {
                cands.push(Candidate {
                    ru: a as u32,
                    rs: b as u32,
                    u: a as u16,
                    s: b as u16,
                    cams: 1,
                });
            }
        }
        let mut cov = Vec::new();
        covariances(&rows, &ys, None, &mut cov);
        let inv = pair_inverses(rows, &cands, 1);
        let vp = pair_variances(rows, &cands);
        let a = best_multi(&inv, &cov, 0, 1, var_y, &[]).unwrap();
        let b = best(&cands, &vp, &cov, 0, 1, var_y, &[]).unwrap();
        assert_eq!(a, b);
        assert_eq!((cands[a].u, cands[a].s), (3, 12));
    }
}
