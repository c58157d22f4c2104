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

use rayon::prelude::*;
use wide::f32x8;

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

/// `out[r * D + d] = Cov(ρ_r, y_d)` for every row r, with the projections `ys` already
/// centred (so Cov = mean(ρ_r · y_d)). Parallel over rows, 8-wide SIMD over samples.
pub fn covariances(rows: Rows<'_>, ys: &[Vec<f32>], out: &mut Vec<f32>) {
    let d = ys.len();
    let m = rows.m;
    out.resize(rows.count() * d, 0.0);
    let inv = 1.0 / m.max(1) as f32;
    out.par_chunks_mut(d).enumerate().for_each(|(r, o)| {
        let row = rows.row(r);
        let chunks = m / 8;
        for (k, y) in ys.iter().enumerate() {
            let mut acc = f32x8::splat(0.0);
            for i in 0..chunks {
                let a = f32x8::new(row[i * 8..i * 8 + 8].try_into().unwrap_or([0.0; 8]));
                let b = f32x8::new(y[i * 8..i * 8 + 8].try_into().unwrap_or([0.0; 8]));
                acc = a.mul_add(b, acc);
            }
            let mut s = acc.reduce_add();
            for i in chunks * 8..m {
                s += row[i] * y[i];
            }
            o[k] = s * inv;
        }
    });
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
        covariances(rows, &ys, &mut cov);
        let i = best(&cands, &vp, &cov, 0, 1, var_y[0], &[]).unwrap();
        assert_eq!((cands[i].u, cands[i].s), (7, 23));
        // excluding it, the next best is a pair sharing one of the planted rows
        let j = best(&cands, &vp, &cov, 0, 1, var_y[0], &[i]).unwrap();
        assert!(cands[j].u == 7 || cands[j].s == 23 || cands[j].u == 23 || cands[j].s == 7);
        // the covariance kernel matches a plain computation
        let plain: f32 = (0..m).map(|k| data[3 * m + k] * ys[0][k]).sum::<f32>() / m as f32;
        assert!((cov[3] - plain).abs() < 1e-2 * plain.abs().max(1.0));
    }
}
