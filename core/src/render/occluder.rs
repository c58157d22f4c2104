//! Occluders in front of the face: a hand, a boom microphone, a lock of hair.
//!
//! Each is a set of capsules (segments with a radius, mm), drawn after the face by ray
//! casting every pixel of their projected bounds against them and keeping the hit where it
//! is nearer than the rendered surface. They are Lambertian (their own albedo), lit by the
//! frame's lighting, so every camera sees the same occluder consistently. Placement follows
//! the rig's 68 landmarks where it has them, else fractions of the sample region's bounds:
//! - `hand`: a palm and four fingers resting on the subject's left cheek and jaw, moving
//!   with the head;
//! - `microphone`: a boom microphone on the helmet (fixed in the camera rig), its head
//!   in front of the subject's right mouth corner, its boom going back to the helmet's side;
//! - `hair`: 24 strands hanging from the hairline over the forehead and the subject's left
//!   eye, 2 mm above the skin, moving with the head.
//!
//! `scale` multiplies every size (lengths, radii, spreads; for hair the strand count too).

use std::fmt;
use std::str::FromStr;

use glam::{Mat3, Vec2, Vec3};

use crate::camera::{Camera, Pose};
use crate::rig::Rig;
use crate::rng::Rng;
use crate::{Error, Result};

/// The kinds of occluder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OccluderKind {
    Hand,
    Microphone,
    Hair,
}

impl FromStr for OccluderKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "hand" => Ok(OccluderKind::Hand),
            "microphone" => Ok(OccluderKind::Microphone),
            "hair" => Ok(OccluderKind::Hair),
            _ => Err(Error::invalid(
                "render option occluder",
                format!("{s:?}: expected hand, microphone or hair"),
            )),
        }
    }
}

impl fmt::Display for OccluderKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            OccluderKind::Hand => "hand",
            OccluderKind::Microphone => "microphone",
            OccluderKind::Hair => "hair",
        })
    }
}

/// A segment with a radius: every point within `radius` of `[a, b]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    pub a: Vec3,
    pub b: Vec3,
    /// mm.
    pub radius: f32,
    /// Linear albedo.
    pub albedo: f32,
}

/// An occluder's capsules: those that move with the head (head space) and those fixed in
/// the camera rig (rig space).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OccluderShape {
    pub head: Vec<Capsule>,
    pub rig: Vec<Capsule>,
}

/// Face anchors on the neutral (head space, mm).
struct Anchors {
    mouth_right: Vec3,
    jaw_left: Vec3,
    eye_left: Vec3,
    top: f32,
    brow: f32,
    face_width: f32,
    center_x: f32,
}

/// The frontmost sample-region vertex near `(x, y)` (within a tenth of the face width,
/// else the nearest in x, y).
fn surface_at(rig: &Rig, x: f32, y: f32) -> Vec3 {
    let (lo, hi) = rig.sample_region_bounds();
    let r = 0.05 * (hi.x - lo.x).max(1.0);
    let neutral = rig.neutral();
    let pts = rig.sample_region().iter().map(|&i| neutral[i as usize]);
    let near = pts
        .clone()
        .filter(|p| (p.x - x).abs() < r && (p.y - y).abs() < r)
        .max_by(|a, b| a.z.total_cmp(&b.z));
    near.or_else(|| {
        pts.min_by(|a, b| {
            Vec2::new(a.x - x, a.y - y)
                .length_squared()
                .total_cmp(&Vec2::new(b.x - x, b.y - y).length_squared())
        })
    })
    .unwrap_or(Vec3::new(x, y, hi.z))
}

fn anchors(rig: &Rig) -> Anchors {
    let (lo, hi) = rig.sample_region_bounds();
    let (w, h) = (hi.x - lo.x, hi.y - lo.y);
    let cx = 0.5 * (lo.x + hi.x);
    let at = |fx: f32, fy: f32| surface_at(rig, lo.x + fx * w, lo.y + fy * h);
    let lm = rig.landmarks().filter(|l| l.len() >= 68);
    let n = rig.neutral();
    match lm {
        Some(l) => {
            let p = |i: usize| n[l[i] as usize];
            // Multi-PIE order; which side is the subject's left (+X) is read from the points.
            let (right_corner, _) = if p(48).x < p(54).x {
                (p(48), p(54))
            } else {
                (p(54), p(48))
            };
            let jaw = if p(11).x > p(5).x { p(11) } else { p(5) };
            let eye_l: Vec3 = if p(42).x > p(36).x {
                (42..48).map(p).sum::<Vec3>() / 6.0
            } else {
                (36..42).map(p).sum::<Vec3>() / 6.0
            };
            let brow = (17..27).map(|i| p(i).y).fold(f32::MIN, f32::max);
            Anchors {
                mouth_right: right_corner,
                jaw_left: jaw,
                eye_left: eye_l,
                top: hi.y,
                brow,
                face_width: w,
                center_x: cx,
            }
        }
        None => Anchors {
            mouth_right: at(0.36, 0.22),
            jaw_left: at(0.78, 0.18),
            eye_left: at(0.68, 0.58),
            top: hi.y,
            brow: lo.y + 0.7 * h,
            face_width: w,
            center_x: cx,
        },
    }
}

impl OccluderShape {
    /// The occluder `kind` at `scale` for `rig`.
    pub fn new(rig: &Rig, kind: OccluderKind, scale: f32) -> Self {
        let a = anchors(rig);
        // Sizes are for a 140 mm wide face, scaled to this rig's.
        let k = a.face_width / 140.0 * scale;
        let mut shape = OccluderShape::default();
        match kind {
            OccluderKind::Hand => {
                const SKIN: f32 = 0.22;
                // The palm on the jaw, four fingers side by side up over the cheek toward
                // the eye, just above the skin.
                let palm_r = 20.0 * k;
                let up = (a.eye_left - a.jaw_left).normalize_or(Vec3::Y);
                let side = Vec3::new(up.y, -up.x, 0.0).normalize_or(Vec3::X);
                let palm = a.jaw_left + Vec3::new(2.0 * k, -8.0 * k, palm_r + 2.0 * k);
                shape.head.push(Capsule {
                    a: palm - side * 18.0 * k,
                    b: palm + side * 18.0 * k,
                    radius: palm_r,
                    albedo: SKIN,
                });
                let finger_r = 7.5 * k;
                for f in 0..4 {
                    let off = (f as f32 - 1.5) * 2.05 * finger_r;
                    let base = palm + side * off + up * (0.6 * palm_r);
                    let len = (58.0 - 7.0 * (f as f32 - 1.2).abs()) * k;
                    let tip = base + up * len;
                    let surf = surface_at(rig, tip.x, tip.y);
                    shape.head.push(Capsule {
                        a: base,
                        b: Vec3::new(tip.x, tip.y, surf.z + finger_r + 2.0 * k),
                        radius: finger_r,
                        albedo: SKIN,
                    });
                }
            }
            OccluderKind::Microphone => {
                // Mic head in front of the right mouth corner, the boom back to the helmet.
                let c = a.mouth_right + Vec3::new(-6.0 * k, -4.0 * k, 16.0 * k);
                let end = c + Vec3::new(-26.0 * k, 0.0, -2.0 * k);
                shape.rig.push(Capsule {
                    a: c,
                    b: end,
                    radius: 8.0 * k,
                    albedo: 0.05,
                });
                let helmet = Vec3::new(
                    a.center_x - 0.75 * a.face_width,
                    c.y + 10.0 * k,
                    c.z - 70.0 * k,
                );
                shape.rig.push(Capsule {
                    a: end,
                    b: helmet,
                    radius: 2.5 * k,
                    albedo: 0.08,
                });
            }
            OccluderKind::Hair => {
                const HAIR: f32 = 0.04;
                let mut rng = Rng::new(0x4A12);
                let strands = (24.0 * scale).round().max(1.0) as usize;
                let x0 = a.center_x - 0.05 * a.face_width;
                let x1 = a.eye_left.x + 0.12 * a.face_width;
                for _ in 0..strands {
                    let x = rng.range(x0, x1);
                    let length = rng.range(0.6, 1.0) * (a.top - a.eye_left.y + 8.0 * k);
                    let sway = rng.range(0.0, 0.35);
                    let mut prev = None;
                    for s in 0..=5 {
                        let t = s as f32 / 5.0;
                        let y = a.top - t * length;
                        let px = x + sway * t * t * 20.0 * k;
                        let lift = if y > a.brow { 2.0 } else { 3.5 } * k.max(0.5);
                        let p = Vec3::new(px, y, surface_at(rig, px, y).z + lift);
                        if let Some(q) = prev {
                            shape.head.push(Capsule {
                                a: q,
                                b: p,
                                radius: 0.6 * k.max(0.5),
                                albedo: HAIR,
                            });
                        }
                        prev = Some(p);
                    }
                }
            }
        }
        shape
    }
}

/// Ray (from the origin, unit direction `d`) against a capsule: the nearest hit distance in
/// front of the origin. The capsule lies inside the infinite cylinder about its axis, so a
/// ray that misses that misses it; otherwise the entry point is the nearest of the cylinder
/// body's hit (between the end planes) and the two end spheres' hits.
#[inline]
fn hit(d: Vec3, c: &Capsule) -> Option<f32> {
    let (pa, pb, r) = (c.a, c.b, c.radius);
    let ba = pb - pa;
    let oa = -pa;
    let baba = ba.dot(ba);
    let bard = ba.dot(d);
    let baoa = ba.dot(oa);
    let a = baba - bard * bard;
    let b = baba * d.dot(oa) - baoa * bard;
    let cc = baba * oa.dot(oa) - baoa * baoa - r * r * baba;
    let h = b * b - a * cc;
    if h < 0.0 {
        return None;
    }
    let mut best: Option<f32> = None;
    if a > 1e-9 {
        let t = (-b - h.sqrt()) / a;
        let y = baoa + t * bard;
        if t > 0.0 && y > 0.0 && y < baba {
            best = Some(t);
        }
    }
    for centre in [pa, pb] {
        let oc = -centre;
        let b = d.dot(oc);
        let h = b * b - (oc.dot(oc) - r * r);
        if h > 0.0 {
            let t = -b - h.sqrt();
            if t > 0.0 && best.is_none_or(|x| t < x) {
                best = Some(t);
            }
        }
    }
    best
}

/// The outward normal of a capsule at its surface point `p`.
#[inline]
fn normal(c: &Capsule, p: Vec3) -> Vec3 {
    let ba = c.b - c.a;
    let t = ((p - c.a).dot(ba) / ba.length_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (c.a + ba * t)).normalize_or(Vec3::Z)
}

/// Capsules of one view in camera space, with their pixel bounds.
pub(crate) struct ViewCapsule {
    cap: Capsule,
    /// Inclusive pixel bounds.
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

/// Transforms `shape` into camera space (head capsules through `head`), keeping those in
/// front of the camera with their pixel bounds in a `w × h` image.
pub(crate) fn view_capsules(
    shape: &OccluderShape,
    head: &Pose,
    cam: &Camera,
    out: &mut Vec<ViewCapsule>,
) {
    out.clear();
    let (w, h) = (
        cam.intrinsics.width as usize,
        cam.intrinsics.height as usize,
    );
    let to_cam_head = cam.pose.compose(head);
    let k = &cam.intrinsics;
    let caps = shape
        .head
        .iter()
        .map(|c| (c, &to_cam_head))
        .chain(shape.rig.iter().map(|c| (c, &cam.pose)));
    for (c, pose) in caps {
        let cap = Capsule {
            a: pose.apply(c.a),
            b: pose.apply(c.b),
            ..*c
        };
        // bounds from points on the segment, padded by the projected radius
        let mut b = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        let mut ok = true;
        for s in 0..=8 {
            let p = cap.a.lerp(cap.b, s as f32 / 8.0);
            if p.z <= cap.radius + 1.0 {
                ok = false;
                break;
            }
            let Some(px) = k.project(p) else {
                ok = false;
                break;
            };
            // the radius seen at this depth, with a margin for distortion
            let pad = 1.3 * cap.radius * k.fx.max(k.fy) / (p.z - cap.radius) + 2.0;
            b = (
                b.0.min(px.x - pad),
                b.1.min(px.y - pad),
                b.2.max(px.x + pad),
                b.3.max(px.y + pad),
            );
        }
        if !ok || b.2 < 0.0 || b.3 < 0.0 || b.0 > (w - 1) as f32 || b.1 > (h - 1) as f32 {
            continue;
        }
        out.push(ViewCapsule {
            cap,
            x0: b.0.max(0.0) as usize,
            y0: b.1.max(0.0) as usize,
            x1: (b.2.min((w - 1) as f32)) as usize,
            y1: (b.3.min((h - 1) as f32)) as usize,
        });
    }
}

/// Draws the capsules over a shaded view: where a capsule is hit nearer than the surface
/// (`depth` holds 1/z, 0 = empty), `color` becomes its albedo × `irradiance(rig normal)`.
/// Returns the pixel bounds drawn (x0, y0, x1, y1 exclusive) and the number of pixels of
/// the surface it hid.
pub(crate) fn draw(
    caps: &[ViewCapsule],
    cam: &Camera,
    depth: &[f32],
    color: &mut [f32],
    irradiance: &dyn Fn(Vec3) -> f32,
) -> (Option<(usize, usize, usize, usize)>, usize) {
    let w = cam.intrinsics.width as usize;
    let k = &cam.intrinsics;
    let to_rig: Mat3 = cam.pose.rotation.transpose();
    let mut bounds: Option<(usize, usize, usize, usize)> = None;
    let mut hidden = 0;
    if caps.is_empty() {
        return (None, 0);
    }
    let (x0, y0, x1, y1) = caps
        .iter()
        .fold((usize::MAX, usize::MAX, 0, 0), |(a, b, c, d), v| {
            (a.min(v.x0), b.min(v.y0), c.max(v.x1), d.max(v.y1))
        });
    for y in y0..=y1 {
        for x in x0..=x1 {
            let mut best: Option<(f32, &Capsule, Vec3)> = None;
            let mut dir = None;
            for v in caps {
                if x < v.x0 || x > v.x1 || y < v.y0 || y > v.y1 {
                    continue;
                }
                let d = *dir.get_or_insert_with(|| {
                    let n = k.unproject(Vec2::new(x as f32, y as f32));
                    Vec3::new(n.x, n.y, 1.0).normalize()
                });
                if let Some(t) = hit(d, &v.cap)
                    && best.is_none_or(|b| t < b.0)
                {
                    best = Some((t, &v.cap, d));
                }
            }
            let Some((t, cap, d)) = best else { continue };
            let p = d * t;
            let i = y * w + x;
            let surface = depth[i];
            if surface > 0.0 && 1.0 / p.z <= surface {
                continue; // behind the face
            }
            if surface > 0.0 {
                hidden += 1;
            }
            let n = to_rig * normal(cap, p);
            color[i] = cap.albedo * irradiance(n);
            bounds = Some(match bounds {
                None => (x, y, x + 1, y + 1),
                Some((a, b, c, e)) => (a.min(x), b.min(y), c.max(x + 1), e.max(y + 1)),
            });
        }
    }
    (bounds, hidden)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_hit_capsules_where_they_are() {
        let c = Capsule {
            a: Vec3::new(-10.0, 0.0, 100.0),
            b: Vec3::new(10.0, 0.0, 100.0),
            radius: 5.0,
            albedo: 1.0,
        };
        // straight ahead: the cylinder's front at z = 95
        let t = hit(Vec3::Z, &c).unwrap();
        assert!((t - 95.0).abs() < 1e-3, "{t}");
        // toward the end cap at x = 10 + 4
        let d = Vec3::new(12.0, 0.0, 100.0).normalize();
        let t = hit(d, &c).unwrap();
        let p = d * t;
        assert!(((p - c.b).length() - 5.0).abs() < 1e-3, "{p}");
        let n = normal(&c, p);
        assert!(
            n.x > 0.0 && n.z < 0.0 && (n.length() - 1.0).abs() < 1e-5,
            "{n}"
        );
        // misses: above the radius, beyond the cap
        assert!(hit(Vec3::new(0.0, 6.0, 100.0).normalize(), &c).is_none());
        assert!(hit(Vec3::new(16.0, 0.0, 100.0).normalize(), &c).is_none());
        // a capsule behind the camera is never hit
        let back = Capsule {
            a: Vec3::new(-10.0, 0.0, -100.0),
            b: Vec3::new(10.0, 0.0, -100.0),
            ..c
        };
        assert!(hit(Vec3::Z, &back).is_none());
    }
}
