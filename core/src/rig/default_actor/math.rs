//! Small numeric helpers: smooth step functions, compact bumps, smooth min/max, ray exits and
//! integer-hash value noise (deterministic, no RNG state).

use glam::{Vec2, Vec3};

/// Hermite smooth step from 0 at `e0` to 1 at `e1`.
#[inline]
pub(super) fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Compactly supported C² bump of a squared normalised distance: 1 at 0, 0 from 1 on.
#[inline]
pub(super) fn bell(q2: f32) -> f32 {
    if q2 >= 1.0 {
        0.0
    } else {
        let t = 1.0 - q2;
        t * t * t
    }
}

/// `bell` of an elliptical distance `(d.x / r.x)² + (d.y / r.y)²`.
#[inline]
pub(super) fn bell2(d: Vec2, r: Vec2) -> f32 {
    let q = d / r;
    bell(q.dot(q))
}

/// `bell` of a 3-D elliptical distance.
#[inline]
pub(super) fn bell3(d: Vec3, r: Vec3) -> f32 {
    let q = d / r;
    bell(q.dot(q))
}

/// Polynomial smooth minimum with blend width `k` (mm).
#[inline]
pub(super) fn smin(a: f32, b: f32, k: f32) -> f32 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

/// Polynomial smooth maximum with blend width `k` (mm).
#[inline]
pub(super) fn smax(a: f32, b: f32, k: f32) -> f32 {
    -smin(-a, -b, k)
}

/// Distance along unit ray `o + t d` to where it leaves the ellipsoid (`o` inside).
pub(super) fn exit_ellipsoid(o: Vec3, d: Vec3, center: Vec3, radii: Vec3) -> f32 {
    let oc = (o - center) / radii;
    let dd = d / radii;
    let a = dd.dot(dd);
    let b = oc.dot(dd);
    let c = oc.dot(oc) - 1.0;
    let disc = (b * b - a * c).max(0.0);
    (-b + disc.sqrt()) / a
}

/// Distance to where the ray leaves the vertical elliptic cylinder (axis along Y through
/// `center` = (x, z)); a huge value for vertical rays.
pub(super) fn exit_cylinder_y(o: Vec3, d: Vec3, center: Vec2, radii: Vec2) -> f32 {
    let ox = (o.x - center.x) / radii.x;
    let oz = (o.z - center.y) / radii.y;
    let dx = d.x / radii.x;
    let dz = d.z / radii.y;
    let a = dx * dx + dz * dz;
    if a < 1e-9 {
        return 1e4;
    }
    let b = ox * dx + oz * dz;
    let c = ox * ox + oz * oz - 1.0;
    let disc = (b * b - a * c).max(0.0);
    ((-b + disc.sqrt()) / a).min(1e4)
}

/// Distance to where the ray crosses the plane `n·p = k` leaving the half-space `n·p < k`.
pub(super) fn exit_plane(o: Vec3, d: Vec3, n: Vec3, k: f32) -> f32 {
    let nd = n.dot(d);
    if nd <= 1e-6 {
        1e4
    } else {
        ((k - n.dot(o)) / nd).clamp(0.0, 1e4)
    }
}

/// Rotates `p` about the axis through `pivot` along +X by `angle` (radians, right-handed).
#[inline]
pub(super) fn rot_x(p: Vec3, pivot: Vec3, angle: f32) -> Vec3 {
    let (s, c) = angle.sin_cos();
    let q = p - pivot;
    pivot + Vec3::new(q.x, q.y * c - q.z * s, q.y * s + q.z * c)
}

/// Rotates `p` about the axis through `pivot` along +Y by `angle` (radians, right-handed).
#[inline]
pub(super) fn rot_y(p: Vec3, pivot: Vec3, angle: f32) -> Vec3 {
    let (s, c) = angle.sin_cos();
    let q = p - pivot;
    pivot + Vec3::new(q.x * c + q.z * s, q.y, -q.x * s + q.z * c)
}

/// Floor to an integer without a libm call (baseline x86-64 has no rounding instruction).
#[inline(always)]
pub(super) fn ifloor(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

/// 32-bit integer hash (lowbias32).
#[inline]
pub(super) fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of a lattice point and seed, in [0, 1).
#[inline]
pub(super) fn hash2(ix: i32, iy: i32, seed: u32) -> f32 {
    let h = hash(
        (ix as u32).wrapping_mul(0x8da6_b343)
            ^ (iy as u32).wrapping_mul(0xd816_3841)
            ^ seed.wrapping_mul(0xcb1a_b31f),
    );
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Tileable value noise from a 256 × 256 lattice of hashed values: a table lookup instead of
/// hashing per sample (the texture evaluates a million texels).
pub(super) struct Noise {
    /// 256 × 256 lattice values, indexed `(y & 255) << 8 | (x & 255)`.
    table: Box<[f32; 65536]>,
    /// Per-seed lattice rotation (cos, sin) and offset.
    frames: [[f32; 4]; 64],
}

impl Noise {
    pub(super) fn new(seed: u32) -> Self {
        let mut table = Box::new([0.0f32; 65536]);
        for (i, t) in table.iter_mut().enumerate() {
            *t = 2.0 * hash2((i & 255) as i32, (i >> 8) as i32, seed) - 1.0;
        }
        let mut frames = [[0.0f32; 4]; 64];
        for (k, f) in frames.iter_mut().enumerate() {
            let a = k as f32 * 0.618_034 * std::f32::consts::TAU;
            *f = [a.cos(), a.sin(), 37.1 * k as f32, -71.3 * k as f32];
        }
        Noise { table, frames }
    }

    /// Noise in [-1, 1] with unit lattice spacing.
    #[inline(always)]
    pub(super) fn at(&self, x: f32, y: f32) -> f32 {
        let (fx, fy) = (ifloor(x), ifloor(y));
        let tx = x - fx as f32;
        let ty = y - fy as f32;
        let sx = tx * tx * (3.0 - 2.0 * tx);
        let sy = ty * ty * (3.0 - 2.0 * ty);
        let (ix, iy) = (fx as u32, fy as u32);
        let idx = |x: u32, y: u32| (((y & 255) << 8) | (x & 255)) as usize;
        let t = &self.table;
        let (a, b) = (t[idx(ix, iy)], t[idx(ix.wrapping_add(1), iy)]);
        let (c, d) = (
            t[idx(ix, iy.wrapping_add(1))],
            t[idx(ix.wrapping_add(1), iy.wrapping_add(1))],
        );
        let top = a + (b - a) * sx;
        let bot = c + (d - c) * sx;
        top + (bot - top) * sy
    }

    /// Noise with feature size `scale` (lattice spacing, units of `p`); `seed` rotates and
    /// offsets the lattice so that octaves and layers are independent.
    #[inline(always)]
    pub(super) fn sample(&self, p: Vec2, scale: f32, seed: u32) -> f32 {
        let [c, s, ox, oy] = self.frames[(seed & 63) as usize];
        let inv = 1.0 / scale;
        self.at(
            (c * p.x - s * p.y) * inv + ox,
            (s * p.x + c * p.y) * inv + oy,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_min_max_bounds() {
        assert!((smin(1.0, 5.0, 1.0) - 1.0).abs() < 1e-6);
        assert!((smax(1.0, 5.0, 1.0) - 5.0).abs() < 1e-6);
        assert!(smin(2.0, 2.0, 1.0) < 2.0);
        assert!(smax(2.0, 2.0, 1.0) > 2.0);
    }

    #[test]
    fn ray_exits() {
        let o = Vec3::ZERO;
        let t = exit_ellipsoid(o, Vec3::X, Vec3::ZERO, Vec3::new(3.0, 4.0, 5.0));
        assert!((t - 3.0).abs() < 1e-5);
        let t = exit_cylinder_y(o, Vec3::Z, Vec2::ZERO, Vec2::new(2.0, 7.0));
        assert!((t - 7.0).abs() < 1e-5);
        assert!((exit_plane(o, Vec3::Y, Vec3::Y, 4.0) - 4.0).abs() < 1e-6);
    }

    #[test]
    fn noise_in_range() {
        let n = Noise::new(3);
        for i in 0..1000 {
            let v = n.sample(Vec2::new(i as f32 * 0.37, i as f32 * -0.71), 1.3, i);
            assert!((-1.0..=1.0).contains(&v));
        }
    }

    #[test]
    fn rotations() {
        let p = rot_x(
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::ZERO,
            std::f32::consts::FRAC_PI_2,
        );
        assert!((p - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
        let p = rot_y(
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::ZERO,
            std::f32::consts::FRAC_PI_2,
        );
        assert!((p - Vec3::new(1.0, 0.0, 0.0)).length() < 1e-6);
    }
}
