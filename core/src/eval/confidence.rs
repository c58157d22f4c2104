//! Does confidence know? Per-frame confidence scored against per-frame error.
//!
//! A confidence that knows falls as the error rises: its Spearman rank correlation with the
//! per-frame vertex error is negative, −1 at best (every frame with a lower confidence has a
//! larger error), 0 when confidence says nothing about the error. Ranks are used so that the
//! score does not depend on how confidence is scaled.

use serde::{Deserialize, Serialize};

/// Confidence over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceSummary {
    /// Mean per-frame confidence, in [0, 1].
    pub mean: f32,
    /// Spearman rank correlation between per-frame confidence and per-frame raw vertex error
    /// (−1: confidence falls exactly as error rises; `None` when either is constant).
    pub spearman_error: Option<f32>,
}

impl ConfidenceSummary {
    pub fn new(confidence: &[f32], error: &[f32]) -> Self {
        ConfidenceSummary {
            mean: confidence.iter().sum::<f32>() / confidence.len().max(1) as f32,
            spearman_error: spearman(confidence, error),
        }
    }
}

/// Ranks from 1, ties given their mean rank.
fn ranks(v: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && v[order[j]] == v[order[i]] {
            j += 1;
        }
        let mean = (i + j + 1) as f64 / 2.0;
        for &k in &order[i..j] {
            r[k] = mean;
        }
        i = j;
    }
    r
}

/// Spearman's ρ of two equally long series (the Pearson correlation of their ranks, ties
/// at mean rank); `None` for fewer than two pairs or a constant series.
pub fn spearman(a: &[f32], b: &[f32]) -> Option<f32> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let (ra, rb) = (ranks(&a[..n]), ranks(&b[..n]));
    let m = (n as f64 + 1.0) / 2.0;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - m) * (y - m);
        saa += (x - m) * (x - m);
        sbb += (y - m) * (y - m);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return None;
    }
    Some((sab / (saa * sbb).sqrt()) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_is_a_rank_correlation() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        // any increasing transform gives 1, any decreasing −1
        let b: Vec<f32> = a.iter().map(|x: &f32| x.exp()).collect();
        assert!((spearman(&a, &b).unwrap() - 1.0).abs() < 1e-6);
        let c: Vec<f32> = a.iter().map(|x| 1.0 / x).collect();
        assert!((spearman(&a, &c).unwrap() + 1.0).abs() < 1e-6);
        // without ties ρ = 1 − 6 Σd² / (n(n² − 1)); here the rank differences are 0, ±1
        let d = [1.0, 3.0, 2.0, 5.0, 4.0];
        let expect = 1.0 - 6.0 * 4.0 / (5.0 * 24.0);
        assert!((spearman(&a, &d).unwrap() - expect).abs() < 1e-6);
        // ties take their mean rank: [1, 2.5, 2.5, 4] against [1, 2, 3, 4]
        let t = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((t - 0.948_683).abs() < 1e-5, "{t}");
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(spearman(&[1.0], &[1.0]), None);
        let s = ConfidenceSummary::new(&[0.5, 1.0], &[2.0, 1.0]);
        assert_eq!(s.mean, 0.75);
        assert!((s.spearman_error.unwrap() + 1.0).abs() < 1e-6);
    }
}
