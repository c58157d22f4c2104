//! Split hyperplanes of multi-dimensional ferns (Eq. 5).
//!
//! A feature of dimension k = |C′| splits samples by `[δ′ᵀ 1] h > 0`. The hyperplane h passes
//! through k training samples: `[Q 1] h = 0`, where the rows of Q are those samples' feature
//! vectors. h spans the null space of the k × (k+1) matrix A = [Q 1]; its components are the
//! signed maximal minors `h_j = (−1)^j det(A without column j)` (a generalised cross
//! product), which is exact and needs no SVD. h is scaled so that its normal part (the first
//! k components) has unit length. In one dimension this is the standard random fern
//! threshold: h = (1, −q), i.e. δ > q.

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
}
