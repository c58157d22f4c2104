//! The neutral skin surface: a radial function around [`CENTER`] over the angular domain
//! (U, V), built from a few smooth-blended solids (cranium, jaw, neck) plus a relief of compact
//! bumps and ridges (nose, lips, brows, cheeks, chin...). Eyelids wrap spheres around the
//! eyeballs.
//!
//! Domain units: U = 100·azimuth, V = 100·elevation (radians) seen from [`CENTER`]; on the
//! face one unit is about 1 mm.

use glam::{Vec2, Vec3};

use super::math::{
    bell, bell2, exit_cylinder_y, exit_ellipsoid, exit_plane, smax, smin, smoothstep,
};

/// Origin of the radial parametrisation, inside the head.
pub(super) const CENTER: Vec3 = Vec3::new(0.0, -10.0, 5.0);
/// Half the U range: azimuth π.
pub(super) const U_MAX: f32 = 100.0 * std::f32::consts::PI;
/// Half the V range: elevation π/2.
pub(super) const V_MAX: f32 = 50.0 * std::f32::consts::PI;

/// Eyeball radius, mm.
pub(super) const EYE_RADIUS: f32 = 12.5;
/// Eyelids wrap this sphere around the eyeball centre (eyeball + lid thickness).
pub(super) const LID_RADIUS: f32 = EYE_RADIUS + 1.1;
/// Lid margins are tucked onto this sphere, just inside the eyeball, so no gap shows.
pub(super) const MARGIN_RADIUS: f32 = EYE_RADIUS - 0.25;
/// Iris radius on the eyeball, mm.
pub(super) const IRIS_RADIUS: f32 = 6.0;

/// Unit direction of domain point (u, v) from [`CENTER`].
#[inline]
pub(super) fn dir(u: f32, v: f32) -> Vec3 {
    let (st, ct) = (u * 0.01).sin_cos();
    let (se, ce) = (v * 0.01).sin_cos();
    Vec3::new(ce * st, se, ce * ct)
}

/// Domain coordinates of a point (inverse of [`dir`]).
pub(super) fn domain(p: Vec3) -> Vec2 {
    let d = p - CENTER;
    let u = 100.0 * d.x.atan2(d.z);
    let v = 100.0 * (d.y / d.length()).clamp(-1.0, 1.0).asin();
    Vec2::new(u, v)
}

/// An elliptical bump in the domain (mirrored to both sides when `mirror`).
#[derive(Clone, Copy)]
struct Bump {
    c: Vec2,
    r: Vec2,
    amp: f32,
}

/// A capsule ridge in the domain: amplitude interpolated from `a0` at `p0` to `a1` at `p1`.
#[derive(Clone, Copy)]
struct Ridge {
    p0: Vec2,
    p1: Vec2,
    r: f32,
    a0: f32,
    a1: f32,
}

impl Ridge {
    #[inline]
    fn eval(&self, p: Vec2) -> f32 {
        let ab = self.p1 - self.p0;
        let t = ((p - self.p0).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
        let d = p - (self.p0 + t * ab);
        let w = bell(d.length_squared() / (self.r * self.r));
        if w == 0.0 {
            0.0
        } else {
            w * (self.a0 + (self.a1 - self.a0) * t)
        }
    }
}

/// Where the anatomical features are, in mm and domain units. Everything the mesh, texture,
/// blendshapes and landmarks need to agree on lives here.
pub(super) struct Anatomy {
    /// Left eyeball centre (+X); the right one is its mirror.
    pub eye: Vec3,
    /// Domain V of the left eye fissure's centre line.
    pub eye_v_mid: f32,
    /// Stomion (mouth slit) domain V and mouth-corner U (before snapping).
    pub mouth_v: f32,
    pub mouth_u: f32,
    /// Nose landmarks in the domain (V): nasion, tip, subnasale.
    pub nose_v_nasion: f32,
    pub nose_v_tip: f32,
    pub nose_v_sub: f32,
    /// Jaw hinge (axis along X through this point).
    pub hinge: Vec3,
    bumps: Vec<Bump>,
    ridges: Vec<Ridge>,
}

/// Cranium ellipsoid.
const CRANIUM_C: Vec3 = Vec3::new(0.0, 30.0, 8.0);
const CRANIUM_R: Vec3 = Vec3::new(75.0, 100.0, 100.0);
/// Jaw: vertical elliptic cylinder, cut below by the tilted jaw-line plane and above by a plane.
const JAW_C: Vec2 = Vec2::new(0.0, 25.0);
const JAW_R: Vec2 = Vec2::new(60.0, 85.0);
/// The jaw's upper part is rounded off by this ellipsoid, which merges into the cranium.
const JAW_CAP_C: Vec3 = Vec3::new(0.0, -45.0, 15.0);
const JAW_CAP_R: Vec3 = Vec3::new(62.0, 80.0, 100.0);
/// Soft tissue under the chin, filling the corner between jaw and neck (contains [`CENTER`],
/// like every solid here, so each has a well-defined radial exit).
const SUBMENTAL_C: Vec3 = Vec3::new(0.0, -10.0, 15.0);
const SUBMENTAL_R: Vec3 = Vec3::new(42.0, 102.0, 85.0);
/// Cheek masses (left; mirrored): broaden the mid-face with a flat front and full sides.
const CHEEK_C: Vec3 = Vec3::new(28.0, -15.0, 42.0);
const CHEEK_R: Vec3 = Vec3::new(40.0, 45.0, 56.0);
/// Neck: vertical elliptic cylinder from y = −175 up into the head.
const NECK_C: Vec2 = Vec2::new(0.0, -10.0);
const NECK_R: Vec2 = Vec2::new(55.0, 56.0);
const NECK_BOTTOM: f32 = -175.0;

/// The jaw line: plane y + 0.3 z = −73.6 (menton at (y −103, z 98), gonion at (−77, 10)).
fn jaw_plane() -> (Vec3, f32) {
    let n = Vec3::new(0.0, -1.0, -0.3);
    let len = n.length();
    (n / len, 73.6 / len)
}

impl Anatomy {
    pub(super) fn new() -> Self {
        let eye = Vec3::new(32.5, 17.0, 87.5);
        let d = |x: f32, y: f32, z: f32| domain(Vec3::new(x, y, z));
        let apex = domain(eye + Vec3::new(0.0, 0.0, EYE_RADIUS));
        let eye_v_mid = domain(eye + Vec3::new(0.0, -0.6, EYE_RADIUS)).y;
        let mouth_v = d(0.0, -52.0, 113.0).y;
        let mouth_u = d(23.5, -53.0, 102.0).x;
        let nose_v_nasion = d(0.0, 27.0, 112.0).y;
        let nose_v_tip = d(0.0, -22.0, 131.0).y;
        let nose_v_sub = d(0.0, -33.0, 113.0).y;

        let mut bumps = Vec::new();
        let mut ridges = Vec::new();
        let mut bump = |c: Vec2, r: Vec2, amp: f32, mirror: bool| {
            bumps.push(Bump { c, r, amp });
            if mirror {
                bumps.push(Bump {
                    c: Vec2::new(-c.x, c.y),
                    r,
                    amp,
                });
            }
        };
        // Forehead and brow.
        bump(d(24.0, 74.0, 100.0), Vec2::new(30.0, 28.0), 6.0, true);
        bump(d(0.0, 70.0, 104.0), Vec2::new(26.0, 26.0), 4.0, false);
        bump(d(0.0, 37.0, 113.0), Vec2::new(12.0, 8.0), 2.0, false);
        // Eye sockets.
        bump(apex, Vec2::new(19.0, 14.0), -1.0, true);
        bump(apex + Vec2::new(0.0, 8.0), Vec2::new(15.0, 6.5), -2.5, true);
        // Parietal breadth.
        bump(d(58.0, 88.0, 0.0), Vec2::new(45.0, 42.0), 8.0, true);
        // Temples.
        bump(d(60.0, 35.0, 55.0), Vec2::new(16.0, 16.0), -1.5, true);
        // Cheekbones.
        bump(d(46.0, 6.0, 88.0), Vec2::new(26.0, 18.0), 2.5, true);

        // Chin.
        bump(d(0.0, -87.0, 110.0), Vec2::new(15.0, 12.0), 3.0, false);
        // Nose tip and alae.
        bump(
            Vec2::new(0.0, nose_v_tip + 1.0),
            Vec2::new(7.0, 6.0),
            2.0,
            false,
        );
        bump(
            Vec2::new(12.0, nose_v_sub + 5.0),
            Vec2::new(10.0, 7.5),
            4.8,
            true,
        );
        let mut ridge = |p0: Vec2, p1: Vec2, r: f32, a0: f32, a1: f32| {
            ridges.push(Ridge { p0, p1, r, a0, a1 });
            ridges.push(Ridge {
                p0: Vec2::new(-p0.x, p0.y),
                p1: Vec2::new(-p1.x, p1.y),
                r,
                a0,
                a1,
            });
        };
        // Brow ridge.
        ridge(d(8.0, 37.0, 112.0), d(50.0, 35.0, 95.0), 11.0, 2.6, 1.5);
        // Nasolabial fold (a crease).
        ridge(
            d(16.0, -28.0, 110.0),
            d(29.0, -58.0, 100.0),
            3.0,
            -1.2,
            -0.6,
        );
        // Zygomatic arch.
        ridge(d(52.0, 8.0, 78.0), d(66.0, 5.0, 40.0), 11.0, 1.5, 0.8);
        // Mentolabial sulcus (one ridge across the midline).
        ridges.push(Ridge {
            p0: Vec2::new(-14.0, mouth_v - 17.0),
            p1: Vec2::new(14.0, mouth_v - 17.0),
            r: 8.5,
            a0: -2.2,
            a1: -2.2,
        });
        // The orbicularis mound: the mouth region bulges over the dental arch, so the
        // corners sit back from the lips' centre.
        bumps.push(Bump {
            c: Vec2::new(0.0, mouth_v - 2.0),
            r: Vec2::new(34.0, 24.0),
            amp: 4.0,
        });

        Anatomy {
            eye,
            eye_v_mid,
            mouth_v,
            mouth_u,
            nose_v_nasion,
            nose_v_tip,
            nose_v_sub,
            hinge: Vec3::new(0.0, -2.0, 0.0),
            bumps,
            ridges,
        }
    }

    /// Centre of the eyeball on `side` (+1 left / +X, −1 right).
    pub(super) fn eye_center(&self, side: f32) -> Vec3 {
        Vec3::new(side * self.eye.x, self.eye.y, self.eye.z)
    }

    /// Point of the smooth base solids (no relief) at domain (u, v).
    pub(super) fn base_point(&self, u: f32, v: f32) -> Vec3 {
        let d = dir(u, v);
        CENTER + self.base_radius(d) * d
    }

    /// Radial distance of the base solids along unit direction `d`.
    fn base_radius(&self, d: Vec3) -> f32 {
        let o = CENTER;
        let cranium = exit_ellipsoid(o, d, CRANIUM_C, CRANIUM_R);
        let (jn, jk) = jaw_plane();
        let jaw = smin(
            smin(
                exit_cylinder_y(o, d, JAW_C, JAW_R),
                exit_plane(o, d, jn, jk),
                10.0,
            ),
            exit_ellipsoid(o, d, JAW_CAP_C, JAW_CAP_R),
            8.0,
        );
        let submental = exit_ellipsoid(o, d, SUBMENTAL_C, SUBMENTAL_R);
        let cheeks = exit_ellipsoid(o, d, CHEEK_C, CHEEK_R).max(exit_ellipsoid(
            o,
            d,
            Vec3::new(-CHEEK_C.x, CHEEK_C.y, CHEEK_C.z),
            CHEEK_R,
        ));
        let neck = smin(
            smin(
                exit_cylinder_y(o, d, NECK_C, NECK_R),
                exit_plane(o, d, Vec3::NEG_Y, -NECK_BOTTOM),
                4.0,
            ),
            exit_plane(o, d, Vec3::Y, 0.0),
            10.0,
        );
        let face = smax(smax(cranium, jaw, 12.0), cheeks, 10.0);
        smax(smax(face, submental, 8.0), neck, 16.0)
    }

    /// The nose relief (radial mm) at domain point `p`.
    fn nose(&self, p: Vec2) -> f32 {
        let (vn, vt, vs) = (self.nose_v_nasion, self.nose_v_tip, self.nose_v_sub);
        if p.y > vn + 6.0 || p.y < vs - 1.0 || p.x.abs() > 16.0 {
            return 0.0;
        }
        let (h, w) = if p.y >= vt {
            let t = ((vn - p.y) / (vn - vt)).clamp(0.0, 1.0);
            let top = smoothstep(vn + 6.0, vn, p.y);
            (top * (2.5 + 17.5 * t.powf(1.5)), 9.0 + 3.5 * t)
        } else {
            let q = ((vt - p.y) / (vt - vs)).clamp(0.0, 1.0);
            (20.0 * (1.0 - q * q) * (1.0 + 0.6 * q), 11.5 - 2.5 * q)
        };
        let x = p.x / w;
        if x.abs() >= 1.0 {
            0.0
        } else {
            h * (1.0 - x * x).powi(2)
        }
    }

    /// The lips' relief (radial mm) at domain point `p`.
    fn lips(&self, p: Vec2) -> f32 {
        let s = p.x / self.mouth_u;
        if s.abs() > 1.3 {
            return 0.0;
        }
        let dv = p.y - self.mouth_v;
        let taper = (1.0 - (s * s).min(1.0)).powf(1.1);
        let wide = bell(s * s / 1.69);
        let groove = -1.6 * bell(dv * dv / 4.0) * wide;
        let fullness = if dv >= 0.0 {
            // Upper lip with a central tubercle.
            let tubercle = 0.9 * bell((p.x / 6.0).powi(2)) * bell(((dv - 2.5) / 3.5).powi(2));
            3.4 * bell((dv - 3.4) * (dv - 3.4) / 22.0) * taper + tubercle
        } else {
            3.6 * bell((dv + 4.8) * (dv + 4.8) / 40.0) * taper
        };
        // The corners sit a little deeper (modiolus).
        let modiolus = -1.5 * bell(((s.abs() - 1.05) / 0.25).powi(2) + (dv / 5.0).powi(2));
        groove + fullness + modiolus
    }

    /// Radial distance of the skin (without the eyelid wrap) at domain point (u, v).
    pub(super) fn radius(&self, u: f32, v: f32) -> f32 {
        let d = dir(u, v);
        let p = Vec2::new(u, v);
        let mut r = self.base_radius(d);
        for b in &self.bumps {
            r += b.amp * bell2(p - b.c, b.r);
        }
        for g in &self.ridges {
            r += g.eval(p);
        }
        r + self.nose(p) + self.lips(p)
    }

    /// Skin point before the eyelid wrap.
    pub(super) fn raw_point(&self, u: f32, v: f32) -> Vec3 {
        CENTER + self.radius(u, v) * dir(u, v)
    }

    /// Skin point at domain (u, v): the raw surface, pushed out over the eyeballs.
    pub(super) fn point(&self, u: f32, v: f32) -> Vec3 {
        let mut p = self.raw_point(u, v);
        for side in [1.0, -1.0] {
            let e = self.eye_center(side);
            let q = p - e;
            let dist = q.length();
            if dist < LID_RADIUS + 5.0 && dist > 1e-3 {
                p = e + q * (smax(dist, LID_RADIUS, 5.0) / dist);
            }
        }
        p
    }
}
