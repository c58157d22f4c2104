//! The 37 expression blendshapes. Each is a dense delta field evaluated from the neutral
//! positions and the per-vertex bookkeeping, with compactly supported falloffs so that shapes
//! are sparse and exactly zero away from their region:
//!
//! - jaw shapes rotate / slide the lower face, lower lip, lower teeth and the cavity floor as
//!   a linear-blend-skinned bone about a hinge near the ears;
//! - eyelid shapes rotate lid vertices about the eyeball centre (so lids slide over the eyeball
//!   instead of cutting through it);
//! - mouth, cheek, nose and brow shapes are smooth displacement fields around anatomical
//!   anchors, with lips split into upper and lower sides at the slit.

use glam::{Vec2, Vec3};

use super::math::{bell, bell2, bell3, rot_x, rot_y, smoothstep};
use super::mesh::{Model, Part, VInfo};
use super::surface::{Anatomy, CENTER};
use super::texture::Features;
use crate::rig::Blendshape;

/// The names in the order the rig stores them.
pub(super) const NAMES: [&str; 37] = [
    "jawOpen",
    "jawForward",
    "jawLeft",
    "jawRight",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthLeft",
    "mouthRight",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthStretch_L",
    "mouthStretch_R",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthUpperUp_L",
    "mouthUpperUp_R",
    "mouthLowerDown_L",
    "mouthLowerDown_R",
    "mouthPress_L",
    "mouthPress_R",
    "cheekPuff",
    "noseSneer_L",
    "noseSneer_R",
    "eyeBlink_L",
    "eyeBlink_R",
    "eyeWide_L",
    "eyeWide_R",
    "eyeSquint_L",
    "eyeSquint_R",
    "browDown_L",
    "browDown_R",
    "browInnerUp",
    "browOuterUp_L",
    "browOuterUp_R",
];

/// jawOpen: hinge rotation (radians) and the forward slide of the condyles (mm).
const JAW_OPEN_ANGLE: f32 = 0.32;
const JAW_OPEN_SLIDE: Vec3 = Vec3::new(0.0, -5.0, 14.0);
/// jawLeft / jawRight: yaw of the jaw (radians).
const JAW_YAW: f32 = 0.08;

/// Shared per-vertex quantities.
struct Ctx<'a> {
    m: &'a Model,
    a: &'a Anatomy,
    f: Features,
    /// Weight of the jaw "bone" per vertex.
    jaw: Vec<f32>,
    /// Lip side per vertex: +1 upper lip side, −1 lower, 0 neither (by slit and copies).
    lip_side: Vec<f32>,
    /// Per left-eye column (indexed by grid column): upper and lower lid closing angles.
    blink: Vec<(f32, f32)>,
    /// Per grid column, at |U|: warped V of the upper and lower eyelid margins, and the
    /// eyebrow's centre line V and parameter t.
    columns: Vec<ColumnInfo>,
    corner: Vec3,
    stomion: Vec3,
}

#[derive(Clone, Copy, Default)]
struct ColumnInfo {
    margin_up: f32,
    margin_lo: f32,
    brow_v: f32,
    brow_t: f32,
}

/// Smooth side guard: 1 on the `side` half, 0 on the other, blended across the midline.
#[inline]
fn guard(x: f32, side: f32, width: f32) -> f32 {
    smoothstep(-width, width, side * x)
}

/// Unit vector along the surface (approximately: normal taken as the radial direction from
/// the centre of the parametrisation) closest to `v`.
#[inline]
fn along_surface(p: Vec3, v: Vec3) -> Vec3 {
    let n = (p - CENTER).normalize_or(Vec3::Z);
    (v - n * v.dot(n)).normalize_or(Vec3::ZERO) * v.length()
}

/// Elevation of `p` about the X axis through `e`.
#[inline]
fn elevation(p: Vec3, e: Vec3) -> f32 {
    (p.y - e.y).atan2(p.z - e.z)
}

impl<'a> Ctx<'a> {
    fn new(m: &'a Model, a: &'a Anatomy) -> Self {
        let f = Features::new(m, a);
        let g = &m.grid;
        let n = m.pos.len();
        let corner = m.mouth_corner;
        let stomion = m.stomion;
        let mut lip_side = vec![0.0; n];
        for (i, info) in m.info.iter().enumerate() {
            lip_side[i] = match info.part {
                Part::LipUpper => 1.0,
                Part::LipLower => -1.0,
                Part::Head if info.dom.x.abs() < f.mouth_u * 1.35 => {
                    if info.row as usize == g.jm {
                        if info.lower {
                            -1.0
                        } else if g.in_slit(info.col as usize) {
                            1.0
                        } else {
                            0.0
                        }
                    } else if (info.row as usize) < g.jm {
                        1.0
                    } else {
                        -1.0
                    }
                }
                _ => 0.0,
            };
        }
        let columns = g
            .cols
            .iter()
            .map(|&u| {
                let near = g.eye.s(u).abs() < 1.7;
                let (brow_v, _, brow_t) = f.brow(u);
                ColumnInfo {
                    margin_up: if near {
                        g.eye.margin_up(u.abs())
                    } else {
                        g.eye.v_up0
                    },
                    margin_lo: if near {
                        g.eye.margin_lo(u.abs())
                    } else {
                        g.eye.v_lo0
                    },
                    brow_v,
                    brow_t,
                }
            })
            .collect();
        let mut ctx = Ctx {
            m,
            a,
            f,
            jaw: Vec::new(),
            lip_side,
            blink: Vec::new(),
            columns,
            corner,
            stomion,
        };
        ctx.jaw = (0..n).map(|i| ctx.jaw_weight(i)).collect();
        ctx.blink = (0..g.ncol()).map(|c| ctx.blink_angles(c)).collect();
        ctx
    }

    /// Skinning weight of the jaw.
    fn jaw_weight(&self, i: usize) -> f32 {
        let p = self.m.pos[i];
        let info = &self.m.info[i];
        let h = self.a.hinge;
        match info.part {
            Part::TeethUpper => 0.0,
            Part::TeethLower => 1.0,
            Part::LipUpper | Part::LipLower => {
                let s = info.dom.x / self.f.mouth_u;
                let corner = 0.45 * smoothstep(0.35, 1.0, s.abs());
                if info.part == Part::LipLower {
                    1.0 - corner
                } else {
                    corner
                }
            }
            Part::Cavity => smoothstep(self.stomion.y + 5.0, self.stomion.y - 7.0, p.y),
            Part::Head => {
                let g = &self.m.grid;
                // Along the slit the lips separate fully in the middle and less toward the
                // corners, which rounds the opening.
                let s = info.dom.x / self.f.mouth_u;
                let corner = 0.45 * smoothstep(0.35, 1.0, s.abs());
                let on_slit = info.row as usize == g.jm && g.in_slit(info.col as usize);
                let side = self.lip_side[i];
                if on_slit {
                    return if info.lower { 1.0 - corner } else { corner };
                }
                // Height above the plane through the hinge axis and the mouth corners.
                let rel = Vec2::new(p.y - h.y, p.z - h.z);
                let rc = Vec2::new(self.corner.y - h.y, self.corner.z - h.z);
                let ang = rel.y.atan2(-rel.x) - rc.y.atan2(-rc.x);
                let height = ang * rel.length();
                let beyond =
                    (p.x.abs() - self.corner.x).max(0.0) + 0.3 * (self.corner.z - p.z).max(0.0);
                let band = 1.2 + 0.8 * beyond;
                let mut w = 1.0 - smoothstep(-band, band, height);
                if s.abs() < 1.0 && side != 0.0 {
                    let slit_w = if side < 0.0 { 1.0 - corner } else { corner };
                    let near = smoothstep(0.0, 8.0, (info.dom.y - self.f.mouth_v).abs());
                    w = slit_w + (w - slit_w) * near;
                }
                // Fade out under the chin into the neck, and behind the hinge.
                let below = -p.y - 0.3 * p.z - 73.6;
                w *= 1.0 - smoothstep(0.0, 24.0, below);
                w *= smoothstep(h.z - 22.0, h.z + 6.0, p.z);
                w
            }
            _ => 0.0,
        }
    }

    /// Upper and lower lid closing angles (radians) for grid column `c` (left eye). The lids
    /// close until their outer surfaces meet (the margins themselves are tucked inside the
    /// eyeball and cross behind the closed seam).
    fn blink_angles(&self, c: usize) -> (f32, f32) {
        let g = &self.m.grid;
        let ew = &g.eye;
        let u = g.cols[c];
        let s = ew.s(u);
        if u <= 0.0 || s.abs() > 1.35 {
            return (0.0, 0.0);
        }
        let (ci_in, ci_out) = g.eye_cols;
        let cc = c.clamp(ci_in, ci_out);
        let e = ew.e;
        let gu = elevation(self.m.pos[g.at(g.je - 1, cc) as usize], e);
        let gl = elevation(self.m.pos[g.at(g.je + 2, cc) as usize], e);
        let meet = gl + 0.22 * (gu - gl);
        let fade = 1.0 - smoothstep(1.0, 1.35, s.abs());
        let over = 0.004;
        (
            (gu - meet + over).max(0.0) * fade,
            (meet - gl + over).max(0.0) * fade,
        )
    }

    /// The rigid jaw motion of `p` for jawOpen (before weighting).
    fn jaw_open_motion(&self, p: Vec3) -> Vec3 {
        rot_x(p, self.a.hinge, JAW_OPEN_ANGLE) + JAW_OPEN_SLIDE - p
    }

    /// Weights of the left lids at a head vertex: (upper-lid weight, lower-lid weight).
    fn lid_weights(&self, info: &VInfo) -> (f32, f32) {
        let g = &self.m.grid;
        if info.part != Part::Head || info.dom.x <= 0.0 {
            return (0.0, 0.0);
        }
        let u = info.dom.x;
        if g.eye.s(u).abs() > 1.35 {
            return (0.0, 0.0);
        }
        let v = info.dom.y;
        let col = &self.columns[info.col as usize];
        if (info.row as usize) <= g.je {
            let dv = v - col.margin_up;
            (1.0 - smoothstep(2.5, 11.0, dv), 0.0)
        } else {
            let dv = col.margin_lo - v;
            (0.0, 1.0 - smoothstep(1.5, 8.0, dv))
        }
    }

    /// Mouth-region mask in the domain (1 on the lips, fading over the surrounding skin).
    fn mouth_mask(&self, info: &VInfo, ru: f32, rv: f32) -> f32 {
        let d = Vec2::new(info.dom.x, info.dom.y - self.f.mouth_v);
        bell2(d, Vec2::new(self.f.mouth_u * ru, rv))
    }

    /// Whether a vertex takes part in face-surface shapes (skin of the face and inner lips).
    fn is_face(info: &VInfo) -> bool {
        matches!(info.part, Part::Head | Part::LipUpper | Part::LipLower)
    }
}

/// Mirrors a point or delta across the X = 0 plane.
#[inline]
fn mx(v: Vec3) -> Vec3 {
    Vec3::new(-v.x, v.y, v.z)
}

/// Builds all blendshapes, in [`NAMES`] order.
pub(super) fn build(m: &Model, a: &Anatomy) -> Vec<Blendshape> {
    let ctx = Ctx::new(m, a);
    NAMES.iter().map(|name| shape(&ctx, name)).collect()
}

fn shape(c: &Ctx, name: &str) -> Blendshape {
    let n = c.m.pos.len();
    let mut dense = vec![Vec3::ZERO; n];
    let (base, side) = match name.strip_suffix("_L") {
        Some(b) => (b, 1.0),
        None => match name.strip_suffix("_R") {
            Some(b) => (b, -1.0),
            None => (name, 0.0),
        },
    };
    for (i, d) in dense.iter_mut().enumerate() {
        let info = &c.m.info[i];
        let p = c.m.pos[i];
        let v = if side != 0.0 {
            // Evaluate the left-side shape on the mirrored vertex, then mirror back.
            let q = if side > 0.0 { p } else { mx(p) };
            let mut mi = *info;
            mi.dom.x *= side;
            let dl = sided(c, base, i, q, &mi);
            if side > 0.0 { dl } else { mx(dl) }
        } else {
            symmetric(c, base, i, p, info)
        };
        *d = v;
    }
    Blendshape::from_dense(name, &dense)
}

/// Shapes without a side.
fn symmetric(c: &Ctx, name: &str, i: usize, p: Vec3, info: &VInfo) -> Vec3 {
    let w = c.jaw[i];
    let ls = c.lip_side[i];
    match name {
        "jawOpen" => {
            if w == 0.0 {
                return Vec3::ZERO;
            }
            w * c.jaw_open_motion(p)
        }
        "jawForward" => w * Vec3::new(0.0, 0.0, 5.5),
        "jawLeft" | "jawRight" => {
            if w == 0.0 {
                return Vec3::ZERO;
            }
            let s = if name == "jawLeft" { 1.0 } else { -1.0 };
            let pivot = Vec3::new(0.0, c.a.hinge.y, c.a.hinge.z - 10.0);
            w * (rot_y(p, pivot, s * JAW_YAW) - p)
        }
        "mouthClose" => {
            if ls >= 0.0 || !Ctx::is_face(info) {
                return Vec3::ZERO;
            }
            let d = info.dom;
            let s = d.x / c.f.mouth_u;
            let across = 1.0 - smoothstep(0.75, 1.2, s.abs());
            let depth = c.f.mouth_v - d.y;
            let lm = if info.part == Part::LipLower {
                1.0
            } else {
                1.0 - smoothstep(5.0, 17.0, depth)
            };
            -0.95 * across * lm * w * c.jaw_open_motion(p)
        }
        "mouthFunnel" | "mouthPucker" => {
            if !Ctx::is_face(info) {
                return Vec3::ZERO;
            }
            let d = info.dom;
            let funnel = name == "mouthFunnel";
            let mask = c.mouth_mask(info, 1.45, 17.0);
            if mask == 0.0 {
                return Vec3::ZERO;
            }
            let s = (d.x / c.f.mouth_u).clamp(-1.0, 1.0);
            let lips = 1.0 - smoothstep(3.0, 13.0, (d.y - c.f.mouth_v).abs());
            let fwd = if funnel { 5.5 } else { 7.5 } * mask * (0.4 + 0.6 * lips);
            let inward = if funnel { -0.2 } else { -0.3 } * p.x * mask;
            let mut delta = Vec3::new(inward, 0.0, fwd);
            if funnel {
                let open = (1.0 - s * s).max(0.0).sqrt()
                    * (1.0 - smoothstep(2.0, 12.0, (d.y - c.f.mouth_v).abs()));
                let dir = if ls > 0.0 {
                    2.6
                } else if ls < 0.0 {
                    -3.6
                } else {
                    0.0
                };
                delta.y += dir * open;
            } else {
                delta.y += -0.18 * (p.y - c.stomion.y) * mask * lips;
            }
            delta
        }
        "mouthRollLower" | "mouthRollUpper" => {
            let lower = name == "mouthRollLower";
            if !Ctx::is_face(info) || (lower && ls >= 0.0) || (!lower && ls <= 0.0) {
                return Vec3::ZERO;
            }
            let d = info.dom;
            let s = d.x / c.f.mouth_u;
            let across = (1.0 - (s * s).min(1.0)).powf(0.5) * (1.0 - smoothstep(0.9, 1.2, s.abs()));
            let depth = (d.y - c.f.mouth_v).abs();
            let strip = matches!(info.part, Part::LipUpper | Part::LipLower);
            let wv = if strip {
                1.0
            } else if lower {
                1.0 - smoothstep(8.0, 17.0, depth)
            } else {
                1.0 - smoothstep(7.0, 15.0, depth)
            };
            let weight = across * wv;
            if weight == 0.0 {
                return Vec3::ZERO;
            }
            let g = &c.m.grid;
            let col = (info.col as usize).clamp(g.c_mid - (g.mouth_col - g.c_mid), g.mouth_col);
            let slit = c.m.pos[g.at(g.jm, col) as usize];
            let pivot = Vec3::new(p.x, slit.y, slit.z - 1.5);
            let ang = if lower { 0.7 } else { -0.6 };
            weight * (rot_x(p, pivot, ang) - p)
        }
        "mouthLeft" | "mouthRight" => {
            if !Ctx::is_face(info) {
                return Vec3::ZERO;
            }
            let s = if name == "mouthLeft" { 1.0 } else { -1.0 };
            let mask = c.mouth_mask(info, 1.8, 22.0);
            if mask == 0.0 {
                return Vec3::ZERO;
            }
            mask * along_surface(p, Vec3::new(6.5 * s, 0.0, 0.0))
        }
        "cheekPuff" => {
            if info.part != Part::Head && info.part != Part::LipUpper && info.part != Part::LipLower
            {
                return Vec3::ZERO;
            }
            let q = Vec3::new(p.x.abs(), p.y, p.z);
            let mask = bell3(
                q - Vec3::new(42.0, -42.0, 80.0),
                Vec3::new(27.0, 25.0, 30.0),
            );
            if mask == 0.0 {
                return Vec3::ZERO;
            }
            let out = Vec3::new(p.x, 0.0, (p.z - 35.0).max(0.0)).normalize_or(Vec3::X);
            mask * 7.5 * out
        }
        "browInnerUp" => {
            let (wb, _) = brow_mask(c, info, p);
            if wb == 0.0 {
                return Vec3::ZERO;
            }
            let u = info.dom.x.abs();
            let across = bell(((u - 12.0) / 26.0).powi(2));
            wb * across * along_surface(p, Vec3::new(0.0, 7.0, 0.0))
        }
        _ => Vec3::ZERO,
    }
}

/// The brow region's vertical weight and the brow parameter t (0 inner, 1 outer) for a head
/// vertex (using |U|).
fn brow_mask(c: &Ctx, info: &VInfo, _p: Vec3) -> (f32, f32) {
    if info.part != Part::Head {
        return (0.0, 0.0);
    }
    let v = info.dom.y;
    let col = &c.columns[info.col as usize];
    let (bv, t) = (col.brow_v, col.brow_t);
    if !(-1.2..=1.6).contains(&t) {
        return (0.0, t);
    }
    // Full weight from the brow's centre line up, fading to nothing at the lid margin below
    // (slowly enough that a lowered brow compresses the lid skin without folding it).
    let lower_ref = col.margin_up + 1.0;
    let w = if v >= bv + 4.0 {
        1.0 - smoothstep(bv + 4.0, bv + 30.0, v)
    } else if v >= bv + 1.0 {
        1.0
    } else {
        smoothstep(lower_ref, bv + 1.0, v)
    };
    if (info.row as usize) > c.m.grid.je {
        return (0.0, t);
    }
    (w, t)
}

/// Left-side shapes (evaluated on mirrored geometry for the right side).
fn sided(c: &Ctx, name: &str, i: usize, p: Vec3, info: &VInfo) -> Vec3 {
    let ls = c.lip_side[i];
    let corner = c.corner;
    let face = Ctx::is_face(info);
    match name {
        "mouthSmile" => {
            if !face {
                return Vec3::ZERO;
            }
            let g = guard(p.x, 1.0, 6.0);
            let mc = bell3(p - corner, Vec3::new(27.0, 20.0, 22.0));
            let mk = bell3(
                p - Vec3::new(36.0, -16.0, 96.0),
                Vec3::new(22.0, 20.0, 20.0),
            );
            let (_, lo) = c.lid_weights(info);
            let mut d =
                g * (mc * Vec3::new(5.5, 6.5, -5.0) + mk * Vec3::new(1.0, 3.2, 1.5) * (1.0 - lo));
            if lo > 0.0 {
                d += lid_rotation(c, info, p, 0.0, -0.08 * lo);
            }
            d
        }
        "mouthFrown" => {
            if !face {
                return Vec3::ZERO;
            }
            let g = guard(p.x, 1.0, 6.0);
            let mc = bell3(p - corner, Vec3::new(24.0, 20.0, 22.0));
            let md = bell3(
                p - Vec3::new(14.0, -64.0, 108.0),
                Vec3::new(16.0, 12.0, 14.0),
            );
            g * (mc * Vec3::new(1.5, -5.5, -1.0) + md * Vec3::new(0.0, -1.5, 0.0))
        }
        "mouthStretch" => {
            if !face {
                return Vec3::ZERO;
            }
            let g = guard(p.x, 1.0, 6.0);
            let mc = bell3(p - corner, Vec3::new(30.0, 24.0, 24.0));
            g * mc * Vec3::new(6.0, -3.5, -2.5)
        }
        "mouthUpperUp" | "mouthLowerDown" => {
            let up = name == "mouthUpperUp";
            if !face || (up && ls <= 0.0) || (!up && ls >= 0.0) {
                return Vec3::ZERO;
            }
            let d = info.dom;
            let across = bell(((d.x - 10.0) / 19.0).powi(2)) * guard(d.x, 1.0, 8.0);
            let depth = (d.y - c.f.mouth_v).abs();
            let strip = matches!(info.part, Part::LipUpper | Part::LipLower);
            let wv = if strip {
                1.0
            } else if up {
                1.0 - smoothstep(7.0, 17.0, depth)
            } else {
                1.0 - smoothstep(9.0, 21.0, depth)
            };
            let wgt = across * wv;
            if up {
                wgt * Vec3::new(0.6, 4.5, 1.0)
            } else {
                wgt * Vec3::new(0.4, -4.5, 0.6)
            }
        }
        "mouthPress" => {
            if !face || ls == 0.0 {
                return Vec3::ZERO;
            }
            let d = info.dom;
            let across = bell(((d.x - 8.0) / 17.0).powi(2)) * guard(d.x, 1.0, 8.0);
            let strip = matches!(info.part, Part::LipUpper | Part::LipLower);
            let depth = if strip {
                0.0
            } else {
                (d.y - c.f.mouth_v).abs()
            };
            let squeeze = if ls > 0.0 {
                -1.6 * bell(((depth - 4.0) / 4.0).powi(2))
            } else {
                1.7 * bell(((depth - 4.5) / 4.5).powi(2))
            };
            let back = bell3(
                p - Vec3::new(8.0, c.stomion.y, c.stomion.z),
                Vec3::new(20.0, 10.0, 12.0),
            );
            across * Vec3::new(0.0, squeeze, 0.0)
                + guard(d.x, 1.0, 8.0) * back * Vec3::new(0.0, 0.0, -1.3)
        }
        "noseSneer" => {
            if info.part != Part::Head {
                return Vec3::ZERO;
            }
            let g = guard(p.x, 1.0, 3.0);
            let ms = bell3(
                p - Vec3::new(13.0, -20.0, 112.0),
                Vec3::new(13.0, 17.0, 16.0),
            );
            let ml = bell3(
                p - Vec3::new(12.0, -38.0, 112.0),
                Vec3::new(12.0, 8.0, 12.0),
            );
            let lip = if ls > 0.0 || c.m.info[i].dom.y > c.f.mouth_v {
                1.0
            } else {
                0.0
            };
            g * (ms * Vec3::new(0.6, 3.6, -0.8) + ml * lip * Vec3::new(0.0, 1.4, 0.0))
        }
        "eyeBlink" => lid_rotation_scaled(c, info, p, 1.0, 1.0),
        "eyeWide" => {
            let (up, lo) = c.lid_weights(info);
            if up == 0.0 && lo == 0.0 {
                return brow_raise(c, info, p, 1.5);
            }
            lid_rotation(c, info, p, -0.2 * up, 0.06 * lo) + brow_raise(c, info, p, 1.5)
        }
        "eyeSquint" => {
            let (up, lo) = c.lid_weights(info);
            let mut d = Vec3::ZERO;
            if up > 0.0 || lo > 0.0 {
                d += lid_rotation(c, info, p, 0.08 * up, -0.2 * lo);
            }
            if info.part == Part::Head && info.dom.x > 0.0 {
                let mk = bell3(p - Vec3::new(34.0, 1.0, 97.0), Vec3::new(17.0, 9.0, 12.0));
                d += mk * (1.0 - lo) * Vec3::new(0.0, 2.0, 0.5);
            }
            d
        }
        "browDown" => {
            let (wb, t) = brow_mask(c, info, p);
            if wb == 0.0 || info.dom.x < -6.0 {
                return Vec3::ZERO;
            }
            let across = smoothstep(-0.2, 0.2, t)
                * (1.0 - smoothstep(0.95, 1.35, t))
                * (1.15 - 0.35 * t.clamp(0.0, 1.0));
            wb * across * Vec3::new(-1.6 * (1.0 - t.clamp(0.0, 1.0)), -5.5, 0.8)
        }
        "browOuterUp" => {
            let (wb, t) = brow_mask(c, info, p);
            if wb == 0.0 || info.dom.x < 0.0 {
                return Vec3::ZERO;
            }
            let across = smoothstep(0.3, 0.75, t) * (1.0 - smoothstep(1.05, 1.45, t));
            wb * across * along_surface(p, Vec3::new(0.0, 6.0, 0.0))
        }
        _ => Vec3::ZERO,
    }
}

/// Brow lift used by eyeWide (left side only).
fn brow_raise(c: &Ctx, info: &VInfo, p: Vec3, amount: f32) -> Vec3 {
    let (wb, t) = brow_mask(c, info, p);
    if wb == 0.0 || info.dom.x < 0.0 {
        return Vec3::ZERO;
    }
    let across = smoothstep(-0.2, 0.1, t) * (1.0 - smoothstep(1.0, 1.3, t));
    wb * across * Vec3::new(0.0, amount, 0.0)
}

/// Blink: lids rotated to meet by their per-column closing angles, scaled.
fn lid_rotation_scaled(c: &Ctx, info: &VInfo, p: Vec3, up_scale: f32, lo_scale: f32) -> Vec3 {
    let (wu, wl) = c.lid_weights(info);
    if wu == 0.0 && wl == 0.0 {
        return Vec3::ZERO;
    }
    let col = info.col as usize;
    // Mirrored vertices (right side) carry a negated U; use the left column's angles.
    let col = if info.dom.x >= 0.0 && c.m.grid.cols[col] < 0.0 {
        c.m.grid.mirror_col(col)
    } else {
        col
    };
    let (au, al) = c.blink[col];
    let e = c.m.grid.eye.e;
    let ang = up_scale * au * wu - lo_scale * al * wl;
    rot_x(p, e, ang) - p
}

/// Lid rotation by explicit angles (radians; positive moves the lid down), already weighted
/// by the lid weights; tapered to nothing at the canthi so the corners stay closed.
fn lid_rotation(c: &Ctx, info: &VInfo, p: Vec3, up: f32, lo: f32) -> Vec3 {
    let s = c.m.grid.eye.s(info.dom.x.abs());
    let taper = (1.0 - s * s).max(0.0).sqrt();
    let e = c.m.grid.eye.e;
    rot_x(p, e, (up + lo) * taper) - p
}
