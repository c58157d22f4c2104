//! Split hyperplanes of multi-dimensional ferns (Eq. 5).
//!
//! A feature of dimension k = |C′| splits samples by `[δ′ᵀ 1] h > 0`. The hyperplane h passes
//! through k training samples: `[Q 1] h = 0`, where the rows of Q are those samples' feature
//! vectors. h spans the null space of the k × (k+1) matrix A = [Q 1]; its components are the
//! signed maximal minors `h_j = (−1)^j det(A without column j)` (a generalised cross
//! product), which is exact and needs no SVD. h is scaled so that its normal part (the first
//! k components) has unit length. In one dimension this is the standard random fern
//! threshold: h = (1, −q), i.e. δ > q.
//!
//! [`correlated`] is ferncap's default split for |C′| > 1 ([`super::Split::Correlated`]): the
//! normal is the least-squares direction Σ⁻¹ c of the fern level's residual projection y on
//! δ′, and the hyperplane passes through one random sample.

/// Determinant of a square row-major matrix of size `n` (≤ 9) by Gaussian elimination with
/// partial pivoting, in f64.
fn det(m: &mut [f64], n: usize) -> f64 {
    let mut d = 1.0;
    for c in 0..n {
        let p = (c..n)
            .max_by(|&a, &b| m[a * n + c].abs().total_cmp(&m[b * n + c].abs()))
            .unwrap_or(c);
        if m[p * n + c] == 0.0 {
            return 0.0;
        }
        if p != c {
            for k in 0..n {
                m.swap(p * n + k, c * n + k);
            }
            d = -d;
        }
        let piv = m[c * n + c];
        d *= piv;
        for r in c + 1..n {
            let f = m[r * n + c] / piv;
            if f != 0.0 {
                for k in c..n {
                    m[r * n + k] -= f * m[c * n + k];
                }
            }
        }
    }
    d
}

/// The hyperplane through the k points `rows` (each of length k), as k + 1 coefficients with
/// a unit normal, or `None` when the points are degenerate (not in general position).
pub fn through_points(rows: &[&[f32]]) -> Option<Vec<f32>> {
    let k = rows.len();
    if k == 0 || k > 8 || rows.iter().any(|r| r.len() != k) {
        return None;
    }
    let mut h = vec![0f64; k + 1];
    let mut minor = vec![0f64; k * k];
    for (j, hj) in h.iter_mut().enumerate() {
        // A without column j; A's last column is all ones.
        for (r, row) in rows.iter().enumerate() {
            let mut c2 = 0;
            for c in 0..=k {
                if c == j {
                    continue;
                }
                minor[r * k + c2] = if c == k { 1.0 } else { row[c] as f64 };
                c2 += 1;
            }
        }
        let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
        *hj = sign * det(&mut minor, k);
    }
    let norm = h[..k].iter().map(|v| v * v).sum::<f64>().sqrt();
    let scale = rows
        .iter()
        .flat_map(|r| r.iter())
        .map(|v| v.abs() as f64)
        .fold(1.0, f64::max);
    if !(norm > 1e-9 * scale.powi(k as i32 - 1)) || !norm.is_finite() {
        return None;
    }
    Some(h.iter().map(|v| (v / norm) as f32).collect())
}

/// Which side of hyperplane `h` (k + 1 values) the feature vector `x` (k values) is on.
#[inline]
pub fn side(h: &[f32], x: &[f32]) -> bool {
    let k = x.len();
    let mut s = h[k];
    for i in 0..k {
        s += h[i] * x[i];
    }
    s > 0.0
}

/// Inverts a symmetric positive definite k × k matrix (row-major, overwritten) by
/// Gauss–Jordan with partial pivoting; `None` when it is singular.
pub fn invert(a: &mut [f64], k: usize) -> Option<Vec<f64>> {
    let mut inv = vec![0f64; k * k];
    for i in 0..k {
        inv[i * k + i] = 1.0;
    }
    for c in 0..k {
        let p = (c..k).max_by(|&x, &y| a[x * k + c].abs().total_cmp(&a[y * k + c].abs()))?;
        if !(a[p * k + c].abs() > 1e-300) {
            return None;
        }
        if p != c {
            for j in 0..k {
                a.swap(p * k + j, c * k + j);
                inv.swap(p * k + j, c * k + j);
            }
        }
        let piv = a[c * k + c];
        for j in 0..k {
            a[c * k + j] /= piv;
            inv[c * k + j] /= piv;
        }
        for r in 0..k {
            let f = a[r * k + c];
            if r != c && f != 0.0 {
                for j in 0..k {
                    a[r * k + j] -= f * a[c * k + j];
                    inv[r * k + j] -= f * inv[c * k + j];
                }
            }
        }
    }
    Some(inv)
}

/// Relative ridge added to a feature covariance's diagonal (times its trace) before
/// inverting, so that two nearly identical views stay well conditioned.
pub const RIDGE: f64 = 1e-6;

/// Σ⁻¹ from accumulated sums over n samples of a k-dimensional vector x: `sum[i]` = Σ xᵢ and
/// `sq[i·k + l]` = Σ xᵢ x_l for l ≥ i, with the [`RIDGE`] on the diagonal; `None` when x has
/// no variance.
pub fn inverse_from_sums(sum: &[f64], sq: &[f64], n: f64, k: usize) -> Option<Vec<f64>> {
    let mut cov = vec![0f64; k * k];
    for i in 0..k {
        for l in i..k {
            let v = sq[i * k + l] / n - (sum[i] / n) * (sum[l] / n);
            cov[i * k + l] = v;
            cov[l * k + i] = v;
        }
    }
    let trace: f64 = (0..k).map(|i| cov[i * k + i]).sum();
    if !(trace > 1e-12) || !trace.is_finite() {
        return None;
    }
    for i in 0..k {
        cov[i * k + i] += RIDGE * trace;
    }
    invert(&mut cov, k)
}

/// The covariance of the k-dimensional feature vectors `values` (`[m][k]`), with the
/// [`RIDGE`] on its diagonal, inverted; `None` when the feature has no variance.
pub fn inverse_covariance(values: &[f32], k: usize) -> Option<Vec<f64>> {
    let m = values.len() / k.max(1);
    if m == 0 || k == 0 {
        return None;
    }
    let mut sum = vec![0f64; k];
    let mut sq = vec![0f64; k * k];
    for x in values.chunks_exact(k) {
        for i in 0..k {
            sum[i] += x[i] as f64;
            for l in i..k {
                sq[i * k + l] += x[i] as f64 * x[l] as f64;
            }
        }
    }
    inverse_from_sums(&sum, &sq, m as f64, k)
}

/// The correlated split of a k-dimensional feature (`values`, `[m][k]`) for the centred
/// residual projection `y` (length m): normal w = Σ⁻¹ c with c = Cov(δ′, y), scaled to unit
/// length, through the sample `pick`. `None` when the feature has no variance or does not
/// covary with y.
pub fn correlated(values: &[f32], k: usize, y: &[f32], pick: usize) -> Option<Vec<f32>> {
    let m = y.len();
    if k == 0 || values.len() != m * k || pick >= m {
        return None;
    }
    let inv = inverse_covariance(values, k)?;
    let mut c = vec![0f64; k];
    for (x, &yj) in values.chunks_exact(k).zip(y) {
        for i in 0..k {
            c[i] += x[i] as f64 * yj as f64;
        }
    }
    let w: Vec<f64> = (0..k)
        .map(|i| (0..k).map(|l| inv[i * k + l] * c[l]).sum::<f64>())
        .collect();
    let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(norm > 0.0) || !norm.is_finite() {
        return None;
    }
    let x = &values[pick * k..(pick + 1) * k];
    let mut h: Vec<f32> = w.iter().map(|v| (v / norm) as f32).collect();
    let offset = -h.iter().zip(x).map(|(a, b)| a * b).sum::<f32>();
    h.push(offset);
    Some(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_dimension_is_a_threshold() {
        let h = through_points(&[&[3.0]]).unwrap();
        assert_eq!(h.len(), 2);
        assert!((h[0] - 1.0).abs() < 1e-6 && (h[1] + 3.0).abs() < 1e-6);
        assert!(side(&h, &[3.5]));
        assert!(!side(&h, &[2.5]));
    }

    #[test]
    fn two_dimensions_is_the_line_through_two_points() {
        // points (0, 1) and (2, 3): the line y = x + 1
        let h = through_points(&[&[0.0, 1.0], &[2.0, 3.0]]).unwrap();
        for p in [[0.0f32, 1.0], [2.0, 3.0], [-5.0, -4.0]] {
            let v = h[0] * p[0] + h[1] * p[1] + h[2];
            assert!(v.abs() < 1e-5, "{p:?} not on the line: {v}");
        }
        // normal is unit length and the two half planes are separated
        assert!(((h[0] * h[0] + h[1] * h[1]).sqrt() - 1.0).abs() < 1e-6);
        assert_ne!(side(&h, &[0.0, 5.0]), side(&h, &[0.0, -5.0]));
        // identical points are degenerate
        assert!(through_points(&[&[1.0, 1.0], &[1.0, 1.0]]).is_none());
    }

    #[test]
    fn three_dimensions_is_the_plane_through_three_points() {
        let pts: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let rows: Vec<&[f32]> = pts.iter().map(|p| &p[..]).collect();
        let h = through_points(&rows).unwrap();
        // x + y + z = 1, normal (1,1,1)/√3
        for p in &pts {
            assert!((h[0] * p[0] + h[1] * p[1] + h[2] * p[2] + h[3]).abs() < 1e-5);
        }
        let n = 1.0 / 3f32.sqrt();
        assert!(
            (h[0].abs() - n).abs() < 1e-5
                && (h[1] - h[0]).abs() < 1e-6
                && (h[2] - h[0]).abs() < 1e-6
        );
        assert!((h[3].abs() - n).abs() < 1e-5);
        assert_ne!(side(&h, &[0.0, 0.0, 0.0]), side(&h, &[1.0, 1.0, 1.0]));
        // collinear points are degenerate
        assert!(through_points(&[&[0.0, 0.0, 0.0], &[1.0, 1.0, 1.0], &[2.0, 2.0, 2.0]]).is_none());
    }

    #[test]
    fn correlated_split_follows_what_the_views_disagree_on() {
        // Two views that agree up to noise, δ₂ = δ₁ + ε; y depends only on the disagreement
        // δ₂ − δ₁. A sum (foreshortening) projection cannot see it; the correlated split's
        // normal is ±(−1, 1)/√2 and splits y into two clearly different halves.
        let mut rng = crate::rng::Rng::new(3);
        let m = 4000;
        let mut values = Vec::with_capacity(2 * m);
        let mut y = Vec::with_capacity(m);
        for _ in 0..m {
            let a = rng.normal() * 10.0;
            let e = rng.normal();
            values.extend([a, a + e]);
            y.push(e + 0.1 * rng.normal());
        }
        let my = y.iter().sum::<f32>() / m as f32;
        y.iter_mut().for_each(|v| *v -= my);
        let h = correlated(&values, 2, &y, 17).unwrap();
        let n = std::f32::consts::FRAC_1_SQRT_2;
        assert!((h[0] + n).abs() < 0.02 && (h[1] - n).abs() < 0.02, "{h:?}");
        // through the picked sample
        let x = &values[34..36];
        assert!((h[0] * x[0] + h[1] * x[1] + h[2]).abs() < 1e-3);
        // one dimension: the standard threshold at the picked sample's value
        let one: Vec<f32> = values.iter().step_by(2).copied().collect();
        let h1 = correlated(&one, 1, &y, 5).unwrap();
        assert!((h1[0].abs() - 1.0).abs() < 1e-6 && (h1[0] * one[5] + h1[1]).abs() < 1e-4);
        // a constant feature has no split
        assert!(correlated(&vec![1.0; 2 * m], 2, &y, 0).is_none());
    }

    #[test]
    fn inverse_of_a_known_matrix() {
        let mut a = vec![4.0, 1.0, 1.0, 3.0];
        let inv = invert(&mut a, 2).unwrap();
        // [[4,1],[1,3]]⁻¹ = [[3,−1],[−1,4]] / 11
        let want = [3.0 / 11.0, -1.0 / 11.0, -1.0 / 11.0, 4.0 / 11.0];
        assert!(inv.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12));
        assert!(invert(&mut [1.0, 2.0, 2.0, 4.0], 2).is_none());
    }
}
