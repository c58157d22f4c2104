//! Mesh construction: the head grid (with eye holes and the lip slit), inner-lip strips, ears,
//! eyeballs, mouth cavity and teeth.

use glam::{Vec2, Vec3};

use super::math::{bell, smoothstep};
use super::surface::{
    Anatomy, CENTER, EYE_RADIUS, IRIS_RADIUS, MARGIN_RADIUS, U_MAX, V_MAX, domain,
};

/// Fraction of the texture height used by the head grid; the rest holds lips and ears.
pub(super) const MAIN_V: f32 = 0.875;
/// Steps of each inner-lip strip, from the slit into the mouth.
pub(super) const STRIP_STEPS: usize = 4;
/// Depth of the inner-lip strips at the mouth centre, mm.
const STRIP_DEPTH: f32 = 6.5;
/// Offset of the lower-lip copy of each slit vertex (keeps the two lips' normals apart).
const SLIT_SPLIT: f32 = 0.002;

/// Which part of the model a vertex belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Part {
    /// The head grid: scalp, face, neck.
    Head,
    /// Inner (mucosa) strip of the upper / lower lip.
    LipUpper,
    LipLower,
    Ear,
    Cavity,
    TeethUpper,
    TeethLower,
    Sclera,
    Iris,
}

/// Per-vertex bookkeeping used by the texture, blendshapes and landmarks.
#[derive(Clone, Copy, Debug)]
pub(super) struct VInfo {
    pub part: Part,
    /// Domain coordinates (U, warped V) of head vertices; lip strips carry their slit
    /// vertex's; ears their local (back, up) coordinates in mm.
    pub dom: Vec2,
    /// Head: grid row. Lip strips: step (0 at the slit).
    pub row: u16,
    /// Head and lip strips: grid column.
    pub col: u16,
    /// Head slit vertex belonging to the lower lip.
    pub lower: bool,
    /// +1 left (+X), −1 right, 0 midline or not sided.
    pub side: i8,
    /// Head: nearly isometric surface coordinates (mm) for texture noise.
    pub nc: Vec2,
}

impl VInfo {
    fn new(part: Part) -> Self {
        VInfo {
            part,
            dom: Vec2::ZERO,
            row: 0,
            col: 0,
            lower: false,
            side: 0,
            nc: Vec2::ZERO,
        }
    }
}

/// The left eye's fissure. Its margins are defined on the eyeball (angles about the eyeball
/// centre: azimuth ψ toward the outer side, elevation β), one margin vertex per grid column;
/// the two margin rows of the grid are warped in V to meet them, with a smooth falloff. The
/// right eye is the mirror (evaluated at |U|).
#[derive(Clone, Debug)]
pub(super) struct EyeWarp {
    /// Left eyeball centre.
    pub e: Vec3,
    /// Column U of the inner and outer canthus.
    pub u_in: f32,
    pub u_out: f32,
    /// Unwarped V of the two margin rows.
    pub v_up0: f32,
    pub v_lo0: f32,
}

const EYE_FALLOFF_UP: f32 = 12.0;
const EYE_FALLOFF_LO: f32 = 11.0;
/// Fissure shape (radians): upper and lower margin elevation at the centre, canthal tilt per
/// unit s, half the gap left at the canthi, and the canthi's azimuths.
const BETA_UP: f32 = 0.34;
const BETA_LO: f32 = 0.40;
const TILT: f32 = 0.07;
const CORNER: f32 = 0.026;
const PSI_IN: f32 = -1.15;
const PSI_OUT: f32 = 1.49;

/// Unit direction from the left eyeball centre at azimuth `psi` (toward +X) and elevation
/// `beta`.
#[inline]
pub(super) fn eye_dir(psi: f32, beta: f32) -> Vec3 {
    let (sp, cp) = psi.sin_cos();
    let (sb, cb) = beta.sin_cos();
    Vec3::new(sp * cb, sb, cp * cb)
}

impl EyeWarp {
    fn new(e: Vec3, cols: &[f32], v_up0: f32, v_lo0: f32) -> Self {
        let snap = |psi: f32, s: f32| {
            let target = domain(
                e + MARGIN_RADIUS
                    * eye_dir(psi, 0.5 * (Self::beta(s, true) + Self::beta(s, false))),
            )
            .x;
            cols[nearest(cols, target)]
        };
        EyeWarp {
            e,
            u_in: snap(PSI_IN, -1.0),
            u_out: snap(PSI_OUT, 1.0),
            v_up0,
            v_lo0,
        }
    }
    /// Position across the fissure at |u|: −1 inner canthus, +1 outer.
    #[inline]
    pub(super) fn s(&self, u: f32) -> f32 {
        let mid = 0.5 * (self.u_in + self.u_out);
        (u.abs() - mid) / (0.5 * (self.u_out - self.u_in))
    }
    fn open_up(s: f32) -> f32 {
        let q = (1.0 - s * s).max(0.0);
        q.powf(0.8) * (1.0 - 0.15 * s)
    }
    fn open_lo(s: f32) -> f32 {
        let q = (1.0 - s * s).max(0.0);
        q.powf(0.9) * (1.0 + 0.15 * s)
    }
    /// Margin elevation on the eyeball at fissure position `s` (|s| ≤ 1).
    pub(super) fn beta(s: f32, upper: bool) -> f32 {
        if upper {
            TILT * s + CORNER + (BETA_UP - CORNER) * Self::open_up(s)
        } else {
            TILT * s - CORNER - (BETA_LO - CORNER) * Self::open_lo(s)
        }
    }
    /// The margin point (left eye) in column U `u`: on the margin sphere at the fissure's
    /// elevation, at the azimuth whose direction from [`CENTER`] has that U.
    pub(super) fn margin_point(&self, u: f32, upper: bool) -> Vec3 {
        let s = self.s(u).clamp(-1.0, 1.0);
        let beta = Self::beta(s, upper);
        let target = u.abs();
        let (mut lo, mut hi) = (-1.3f32, 1.54f32);
        for _ in 0..28 {
            let mid = 0.5 * (lo + hi);
            if domain(self.e + MARGIN_RADIUS * eye_dir(mid, beta)).x < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        self.e + MARGIN_RADIUS * eye_dir(0.5 * (lo + hi), beta)
    }
    /// V warp of the upper (`upper`) or lower margin row at column U `u`.
    pub(super) fn delta(&self, u: f32, upper: bool) -> f32 {
        let s = self.s(u);
        let v0 = if upper { self.v_up0 } else { self.v_lo0 };
        if s.abs() <= 1.0 {
            domain(self.margin_point(u, upper)).y - v0
        } else {
            let edge = if s > 0.0 { self.u_out } else { self.u_in };
            (domain(self.margin_point(edge, upper)).y - v0) * (1.0 - smoothstep(1.0, 1.6, s.abs()))
        }
    }
    /// Warped V of the upper margin at column U `u`.
    pub(super) fn margin_up(&self, u: f32) -> f32 {
        self.v_up0 + self.delta(u, true)
    }
    /// Warped V of the lower margin at column U `u`.
    pub(super) fn margin_lo(&self, u: f32) -> f32 {
        self.v_lo0 + self.delta(u, false)
    }
    /// Warped V of a grid vertex at V `v`, given its column's margin-row warps.
    fn warp(&self, v: f32, upper: bool, delta: (f32, f32)) -> f32 {
        if upper {
            v + delta.0 * (1.0 - smoothstep(0.0, EYE_FALLOFF_UP, v - self.v_up0))
        } else {
            v + delta.1 * (1.0 - smoothstep(0.0, EYE_FALLOFF_LO, self.v_lo0 - v))
        }
    }
}

/// The head grid's layout.
#[derive(Clone, Debug)]
pub(super) struct Grid {
    /// U of each column (symmetric; first and last are the seam at ±π).
    pub cols: Vec<f32>,
    /// V of each row, top pole first (unwarped).
    pub rows: Vec<f32>,
    /// Vertex of (row, col) (upper copy on the slit).
    pub idx: Vec<u32>,
    /// Lower-lip copy of slit vertices per column (`u32::MAX` outside the slit interior).
    pub lower: Vec<u32>,
    /// Column of U = 0.
    pub c_mid: usize,
    /// Upper-margin row of the eye fissures (the lower margin is the next row).
    pub je: usize,
    /// Left eye fissure columns: inner and outer canthus.
    pub eye_cols: (usize, usize),
    /// Slit row and the left mouth-corner column (the right one is its mirror).
    pub jm: usize,
    pub mouth_col: usize,
    pub eye: EyeWarp,
}

impl Grid {
    pub(super) fn ncol(&self) -> usize {
        self.cols.len()
    }
    pub(super) fn nrow(&self) -> usize {
        self.rows.len()
    }
    #[inline]
    pub(super) fn at(&self, r: usize, c: usize) -> u32 {
        self.idx[r * self.cols.len() + c]
    }
    pub(super) fn mirror_col(&self, c: usize) -> usize {
        self.cols.len() - 1 - c
    }
    /// Whether column `c` is strictly inside the mouth slit.
    pub(super) fn in_slit(&self, c: usize) -> bool {
        let m = self.mouth_col - self.c_mid;
        c > self.c_mid - m && c < self.c_mid + m
    }
    /// Whether the quad of row `r`, column `c` (to `c + 1`) lies in an eye fissure.
    fn in_eye_hole(&self, r: usize, c: usize) -> bool {
        if r != self.je {
            return false;
        }
        let (a, b) = self.eye_cols;
        (c >= a && c < b) || (c >= self.mirror_col(b) && c < self.mirror_col(a))
    }
    /// Whether vertex (r, c) is on an eyelid margin, and the eye's side.
    pub(super) fn margin_side(&self, r: usize, c: usize) -> Option<f32> {
        if r != self.je && r != self.je + 1 {
            return None;
        }
        let (a, b) = self.eye_cols;
        if c >= a && c <= b {
            Some(1.0)
        } else if c >= self.mirror_col(b) && c <= self.mirror_col(a) {
            Some(-1.0)
        } else {
            None
        }
    }
}

/// Where the ear sits and how it is shaped (left ear; the right is mirrored).
#[derive(Clone, Debug)]
pub(super) struct EarFrame {
    pub origin: Vec3,
    /// Posterior, up and lateral (outward) axes.
    pub back: Vec3,
    pub up: Vec3,
    pub normal: Vec3,
}

pub(super) const EAR_HALF_H: f32 = 31.0;
pub(super) const EAR_HALF_W: f32 = 16.0;
pub(super) const EAR_RINGS: usize = 10;
pub(super) const EAR_SEGS: usize = 40;

/// Ear outline at polar angle `phi` (0 = posterior, π/2 = top), local (back, up) in mm.
pub(super) fn ear_outline(rho: f32, phi: f32) -> Vec2 {
    let (s, c) = phi.sin_cos();
    let w = EAR_HALF_W * (1.0 + 0.18 * s);
    Vec2::new(rho * w * c, rho * EAR_HALF_H * s)
}

/// Height of the ear's outer (lateral) face above its plane at local `q`, polar (rho, phi).
pub(super) fn ear_outer(q: Vec2, rho: f32, phi: f32) -> f32 {
    let edge = (1.0 - rho.powi(6)).max(0.0).sqrt();
    let front = bell(((phi - std::f32::consts::PI) / 1.3).powi(2));
    let helix = (1.0 - 0.85 * front) * bell(((rho - 0.84) / 0.17).powi(2));
    let upper_back = smoothstep(-0.8, 0.3, phi.sin() + 0.6 * phi.cos());
    let antihelix = upper_back * bell(((rho - 0.56) / 0.16).powi(2));
    let concha = bell(((q.x + 3.0) / 8.5).powi(2) + ((q.y + 3.0) / 10.0).powi(2));
    let tragus = bell(((q.x + 12.5) / 3.5).powi(2) + ((q.y + 4.0) / 5.0).powi(2));
    edge * (1.3 + 2.4 * helix + 1.4 * antihelix + 2.5 * tragus - 3.6 * concha)
}

/// Depth of the ear's inner (medial) face below its plane.
pub(super) fn ear_inner(rho: f32) -> f32 {
    let edge = (1.0 - rho.powi(6)).max(0.0).sqrt();
    -edge * (1.3 + 5.0 * (1.0 - rho * rho))
}

impl EarFrame {
    pub(super) fn point(&self, q: Vec2, h: f32) -> Vec3 {
        self.origin + q.x * self.back + q.y * self.up + h * self.normal
    }
}

/// Named ranges of the skin texture (u0, v0, u1, v1).
pub(super) const UV_LIP_UPPER: [f32; 4] = [0.02, 0.885, 0.23, 0.925];
pub(super) const UV_LIP_LOWER: [f32; 4] = [0.02, 0.94, 0.23, 0.98];
/// Ear outer and inner faces, left then right.
pub(super) const UV_EARS: [[f32; 4]; 4] = [
    [0.26, 0.88, 0.44, 1.0],
    [0.44, 0.88, 0.62, 1.0],
    [0.64, 0.88, 0.82, 1.0],
    [0.82, 0.88, 1.0, 1.0],
];

/// Maps ear-local (back, up) to a UV box: up along u, back along v.
pub(super) fn ear_uv(q: Vec2, bx: [f32; 4]) -> Vec2 {
    let fu = (q.y / (EAR_HALF_H * 1.02) + 1.0) * 0.5;
    let fv = (q.x / (EAR_HALF_W * 1.22) + 1.0) * 0.5;
    Vec2::new(bx[0] + fu * (bx[2] - bx[0]), bx[1] + fv * (bx[3] - bx[1]))
}

/// A contiguous triangle run.
#[derive(Clone, Debug)]
pub(super) struct Prim {
    pub name: &'static str,
    pub first: u32,
    pub count: u32,
}

/// The whole neutral model.
pub(super) struct Model {
    pub pos: Vec<Vec3>,
    pub uv: Vec<Vec2>,
    pub info: Vec<VInfo>,
    pub tris: Vec<[u32; 3]>,
    pub prims: Vec<Prim>,
    pub grid: Grid,
    /// Slit point on the midline (neutral).
    pub stomion: Vec3,
    /// Left mouth corner.
    pub mouth_corner: Vec3,
}

/// Spacing-driven sample positions from `a` to `b` (inclusive), approximately `spacing(x)`
/// apart.
fn spaced(a: f32, b: f32, spacing: impl Fn(f32) -> f32) -> Vec<f32> {
    const FINE: usize = 4000;
    let step = (b - a) / FINE as f32;
    let mut acc = Vec::with_capacity(FINE + 1);
    acc.push(0.0f32);
    for i in 0..FINE {
        let x = a + (i as f32 + 0.5) * step;
        let last = acc[i];
        acc.push(last + step / spacing(x));
    }
    let total = acc[FINE];
    let n = (total.round() as usize).max(1);
    let mut out = Vec::with_capacity(n + 1);
    let mut j = 0;
    for k in 0..=n {
        let target = total * k as f32 / n as f32;
        while j + 1 < FINE && acc[j + 1] < target {
            j += 1;
        }
        let f = ((target - acc[j]) / (acc[j + 1] - acc[j]).max(1e-12)).clamp(0.0, 1.0);
        out.push(a + (j as f32 + f) * step);
    }
    out[0] = a;
    out[n] = b;
    out
}

/// Piecewise-linear interpolation through `(x, y)` knots (x increasing).
fn knots(x: f32, k: &[(f32, f32)]) -> f32 {
    if x <= k[0].0 {
        return k[0].1;
    }
    for w in k.windows(2) {
        if x <= w[1].0 {
            let t = (x - w[0].0) / (w[1].0 - w[0].0);
            return w[0].1 + t * (w[1].1 - w[0].1);
        }
    }
    k[k.len() - 1].1
}

fn column_spacing(u: f32) -> f32 {
    knots(
        u.abs(),
        &[
            (0.0, 1.5),
            (42.0, 1.5),
            (75.0, 2.1),
            (115.0, 3.4),
            (160.0, 7.5),
            (320.0, 12.0),
        ],
    )
}

fn row_spacing(v: f32) -> f32 {
    knots(
        v,
        &[
            (-160.0, 8.0),
            (-110.0, 4.0),
            (-95.0, 2.6),
            (-80.0, 1.9),
            (-55.0, 1.45),
            (45.0, 1.45),
            (60.0, 1.55),
            (92.0, 1.9),
            (110.0, 4.6),
            (160.0, 10.0),
        ],
    )
}

fn nearest(values: &[f32], x: f32) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if (v - x).abs() < (values[best] - x).abs() {
            best = i;
        }
    }
    best
}

struct Builder {
    pos: Vec<Vec3>,
    uv: Vec<Vec2>,
    info: Vec<VInfo>,
    tris: Vec<[u32; 3]>,
}

impl Builder {
    fn vertex(&mut self, p: Vec3, uv: Vec2, info: VInfo) -> u32 {
        self.pos.push(p);
        self.uv.push(uv);
        self.info.push(info);
        (self.pos.len() - 1) as u32
    }

    /// Adds a triangle unless it is degenerate (repeated vertex or position).
    fn tri(&mut self, a: u32, b: u32, c: u32) {
        let (pa, pb, pc) = (
            self.pos[a as usize],
            self.pos[b as usize],
            self.pos[c as usize],
        );
        if a == b || b == c || a == c || pa == pb || pb == pc || pa == pc {
            return;
        }
        self.tris.push([a, b, c]);
    }

    /// A grid quad seen from outside: `tl tr` on top, `bl br` below, columns left to right.
    fn quad(&mut self, tl: u32, tr: u32, bl: u32, br: u32, diag_tlbr: bool) {
        if diag_tlbr {
            self.tri(tl, bl, br);
            self.tri(tl, br, tr);
        } else {
            self.tri(tl, bl, tr);
            self.tri(tr, bl, br);
        }
    }
}

/// Builds the whole neutral model.
pub(super) fn build(a: &Anatomy) -> Model {
    let mut b = Builder {
        pos: Vec::new(),
        uv: Vec::new(),
        info: Vec::new(),
        tris: Vec::new(),
    };

    // ---- Layout -------------------------------------------------------------------------
    let half = spaced(0.0, U_MAX, column_spacing);
    let n = half.len() - 1;
    let mut cols: Vec<f32> = half.iter().rev().map(|u| -u).collect();
    cols.extend_from_slice(&half[1..]);
    let c_mid = n;
    let ncol = cols.len();
    let mut rows = spaced(-V_MAX, V_MAX, row_spacing);
    rows.reverse();
    let nrow = rows.len();

    let je = (0..nrow - 1)
        .find(|&r| rows[r] >= a.eye_v_mid && rows[r + 1] < a.eye_v_mid)
        .unwrap_or(nrow / 3);
    let eye = EyeWarp::new(a.eye, &cols, rows[je], rows[je + 1]);
    let ci_in = nearest(&cols, eye.u_in).max(c_mid + 2);
    let ci_out = nearest(&cols, eye.u_out).max(ci_in + 4);
    let jm = nearest(&rows, a.mouth_v);
    let mouth_col = nearest(&cols, a.mouth_u).max(c_mid + 3);
    let mut grid = Grid {
        cols,
        rows,
        idx: vec![0; nrow * ncol],
        lower: vec![u32::MAX; ncol],
        c_mid,
        je,
        eye_cols: (ci_in, ci_out),
        jm,
        mouth_col,
        eye,
    };

    // ---- Head grid vertices -------------------------------------------------------------
    // Left half (and the midline) computed; the right half mirrored exactly.
    let top = CENTER + a.radius(0.0, V_MAX) * Vec3::Y;
    let bottom = CENTER + a.radius(0.0, -V_MAX) * Vec3::NEG_Y;
    let mut half_pos = vec![Vec3::ZERO; nrow * (n + 1)];
    let mut half_vw = vec![0.0f32; nrow * (n + 1)];
    let col_delta: Vec<(f32, f32)> = (0..=n)
        .map(|k| {
            let u = grid.cols[c_mid + k];
            if grid.eye.s(u).abs() < 1.7 {
                (grid.eye.delta(u, true), grid.eye.delta(u, false))
            } else {
                (0.0, 0.0)
            }
        })
        .collect();
    for r in 0..nrow {
        for k in 0..=n {
            let c = c_mid + k;
            let u = grid.cols[c];
            let v = grid.rows[r];
            let vw = grid.eye.warp(v, r <= je, col_delta[k]);
            let mut p = if r == 0 {
                top
            } else if r == nrow - 1 {
                bottom
            } else if grid.margin_side(r, c).is_some() {
                grid.eye.margin_point(u, r == je)
            } else {
                a.point(u, vw)
            };
            if k == 0 || k == n {
                p.x = 0.0;
            }
            half_pos[r * (n + 1) + k] = p;
            half_vw[r * (n + 1) + k] = vw;
        }
    }
    for r in 0..nrow {
        for c in 0..ncol {
            let (k, mirrored) = if c >= c_mid {
                (c - c_mid, false)
            } else {
                (c_mid - c, true)
            };
            let mut p = half_pos[r * (n + 1) + k];
            if mirrored {
                p.x = -p.x;
            }
            let u = grid.cols[c];
            let side = if c > c_mid {
                1
            } else if c < c_mid {
                -1
            } else {
                0
            };
            let info = VInfo {
                part: Part::Head,
                dom: Vec2::new(u, half_vw[r * (n + 1) + k]),
                row: r as u16,
                col: c as u16,
                lower: false,
                side,
                nc: Vec2::ZERO,
            };
            let uv = Vec2::new(
                c as f32 / (ncol - 1) as f32,
                r as f32 / (nrow - 1) as f32 * MAIN_V,
            );
            grid.idx[r * ncol + c] = b.vertex(p, uv, info);
        }
    }
    // Noise coordinates, measured on the smooth base solids (so the nose, lips and other
    // relief do not shear them): horizontal radius × azimuth, and arc length down the column.
    for c in 0..ncol {
        let mut s = 0.0;
        let mut prev = Vec3::ZERO;
        for r in 0..nrow {
            let i = grid.at(r, c) as usize;
            let pb = a.base_point(grid.cols[c], b.info[i].dom.y);
            if r > 0 {
                s += (pb - prev).length();
            }
            prev = pb;
            let q = pb - CENTER;
            let rho = (q.x * q.x + q.z * q.z).sqrt();
            b.info[i].nc = Vec2::new(rho * grid.cols[c] * 0.01, -s);
        }
    }
    // Lower-lip copies of the slit interior.
    for c in 0..ncol {
        if grid.in_slit(c) {
            let up = grid.at(jm, c) as usize;
            let mut info = b.info[up];
            info.lower = true;
            let p = b.pos[up] - Vec3::new(0.0, SLIT_SPLIT, 0.0);
            let uv = b.uv[up];
            grid.lower[c] = b.vertex(p, uv, info);
        }
    }
    // Head grid triangles.
    for r in 0..nrow - 1 {
        for c in 0..ncol - 1 {
            if grid.in_eye_hole(r, c) {
                continue;
            }
            let mut tl = grid.at(r, c);
            let mut tr = grid.at(r, c + 1);
            if r == jm {
                if grid.in_slit(c) {
                    tl = grid.lower[c];
                }
                if grid.in_slit(c + 1) {
                    tr = grid.lower[c + 1];
                }
            }
            let bl = grid.at(r + 1, c);
            let br = grid.at(r + 1, c + 1);
            b.quad(tl, tr, bl, br, c >= c_mid);
        }
    }

    // ---- Inner lip strips ---------------------------------------------------------------
    let m = mouth_col - c_mid;
    let (c0, c1) = (c_mid - m, c_mid + m);
    let mouth_u = grid.cols[c1];
    for (si, part) in [Part::LipUpper, Part::LipLower].into_iter().enumerate() {
        let uvbox = if si == 0 { UV_LIP_UPPER } else { UV_LIP_LOWER };
        let sign = if si == 0 { 1.0 } else { -1.0 };
        let mut steps: Vec<Vec<u32>> = Vec::with_capacity(STRIP_STEPS + 1);
        for k in 0..=STRIP_STEPS {
            let t = k as f32 / STRIP_STEPS as f32;
            let mut row = Vec::with_capacity(c1 - c0 + 1);
            for c in c0..=c1 {
                if k > 0 && (c == c0 || c == c1) {
                    row.push(steps[0][c - c0]);
                    continue;
                }
                let slit = if si == 1 && grid.in_slit(c) {
                    grid.lower[c]
                } else {
                    grid.at(jm, c)
                };
                let ps = b.pos[slit as usize];
                let s = grid.cols[c] / mouth_u;
                let taper = (1.0 - s * s).max(0.0).sqrt();
                let inward = -(ps - CENTER).normalize();
                let dy = sign * (3.0 * t * t - (std::f32::consts::PI * t).sin());
                let p = ps + taper * (STRIP_DEPTH * t * inward + dy * Vec3::Y);
                let mut info = b.info[slit as usize];
                info.part = part;
                info.row = k as u16;
                let fu = (c - c0) as f32 / (c1 - c0) as f32;
                let uv = Vec2::new(
                    uvbox[0] + fu * (uvbox[2] - uvbox[0]),
                    uvbox[1] + t * (uvbox[3] - uvbox[1]),
                );
                row.push(b.vertex(p, uv, info));
            }
            steps.push(row);
        }
        for k in 0..STRIP_STEPS {
            for j in 0..(c1 - c0) {
                let diag = c0 + j >= c_mid;
                if si == 0 {
                    b.quad(
                        steps[k][j],
                        steps[k][j + 1],
                        steps[k + 1][j],
                        steps[k + 1][j + 1],
                        diag,
                    );
                } else {
                    b.quad(
                        steps[k + 1][j],
                        steps[k + 1][j + 1],
                        steps[k][j],
                        steps[k][j + 1],
                        diag,
                    );
                }
            }
        }
    }

    // ---- Ears ---------------------------------------------------------------------------
    let ear = ear_frame(a);
    add_ear(&mut b, &ear, 1.0);
    add_ear(&mut b, &ear, -1.0);
    let skin_tris = b.tris.len() as u32;

    // ---- Mouth cavity -------------------------------------------------------------------
    let stomion = b.pos[grid.at(jm, c_mid) as usize];
    let mouth_corner = b.pos[grid.at(jm, c1) as usize];
    let cav_c = Vec3::new(0.0, stomion.y - 4.0, 78.0);
    let cav_r = Vec3::new(25.0, 18.0, 31.0);
    let rings: Vec<f32> = (0..=12)
        .map(|k| std::f32::consts::PI * k as f32 / 12.0)
        .collect();
    uv_sphere(&mut b, &rings, 24, true, Part::Cavity, 0, |al, be, _| {
        cav_c + cav_r * Vec3::new(al.sin() * be.cos(), al.sin() * be.sin(), al.cos())
    });
    let cavity_tris = b.tris.len() as u32 - skin_tris;

    // ---- Teeth --------------------------------------------------------------------------
    let t0 = b.tris.len() as u32;
    let zf = stomion.z - 8.5;
    add_teeth(
        &mut b,
        Part::TeethUpper,
        TeethSpec {
            front_z: zf,
            curve: 0.036,
            half_span: 25.0,
            top: stomion.y + 9.0,
            bottom: stomion.y - 1.3,
            thickness: 5.5,
            widths: &[8.5, 6.5, 7.5, 7.0, 7.0, 10.0],
            upper: true,
        },
    );
    add_teeth(
        &mut b,
        Part::TeethLower,
        TeethSpec {
            front_z: zf - 2.6,
            curve: 0.04,
            half_span: 23.0,
            top: stomion.y - 2.3,
            bottom: stomion.y - 11.0,
            thickness: 5.0,
            widths: &[5.5, 6.0, 7.0, 7.0, 7.0, 11.0],
            upper: false,
        },
    );
    let teeth_tris = b.tris.len() as u32 - t0;

    // ---- Eyeballs -----------------------------------------------------------------------
    let alpha_iris = (IRIS_RADIUS / EYE_RADIUS).asin();
    let t1 = b.tris.len() as u32;
    let sclera_rings: Vec<f32> = (0..=14)
        .map(|k| alpha_iris + (std::f32::consts::PI - alpha_iris) * k as f32 / 14.0)
        .collect();
    for side in [1.0f32, -1.0] {
        let e = a.eye_center(side);
        uv_sphere(
            &mut b,
            &sclera_rings,
            32,
            false,
            Part::Sclera,
            side as i8,
            |al, be, _| {
                e + EYE_RADIUS * Vec3::new(al.sin() * be.cos(), al.sin() * be.sin(), al.cos())
            },
        );
    }
    let sclera_tris = b.tris.len() as u32 - t1;
    let t2 = b.tris.len() as u32;
    let iris_rings: Vec<f32> = (0..=6).map(|k| alpha_iris * k as f32 / 6.0).collect();
    for side in [1.0f32, -1.0] {
        let e = a.eye_center(side);
        uv_sphere(
            &mut b,
            &iris_rings,
            32,
            false,
            Part::Iris,
            side as i8,
            |al, be, _| {
                let f = al / alpha_iris;
                let bulge = 0.35 * (1.0 - f * f);
                e + (EYE_RADIUS + bulge)
                    * Vec3::new(al.sin() * be.cos(), al.sin() * be.sin(), al.cos())
            },
        );
    }
    // Iris UVs: polar projection into the iris texture.
    for i in 0..b.pos.len() {
        if b.info[i].part == Part::Iris {
            let side = b.info[i].side as f32;
            let q = b.pos[i] - a.eye_center(side);
            let al = (q.z / q.length()).clamp(-1.0, 1.0).acos();
            let f = (al / alpha_iris).min(1.0);
            let be = q.y.atan2(q.x);
            b.uv[i] = Vec2::new(0.5 + 0.5 * f * be.cos(), 0.5 + 0.5 * f * be.sin());
        }
    }
    let iris_tris = b.tris.len() as u32 - t2;

    let prims = vec![
        Prim {
            name: "skin",
            first: 0,
            count: skin_tris,
        },
        Prim {
            name: "mouth_interior",
            first: skin_tris,
            count: cavity_tris,
        },
        Prim {
            name: "teeth",
            first: t0,
            count: teeth_tris,
        },
        Prim {
            name: "sclera",
            first: t1,
            count: sclera_tris,
        },
        Prim {
            name: "iris",
            first: t2,
            count: iris_tris,
        },
    ];
    Model {
        pos: b.pos,
        uv: b.uv,
        info: b.info,
        tris: b.tris,
        prims,
        grid,
        stomion,
        mouth_corner,
    }
}

/// A UV sphere over polar angles `rings` (first and/or last may be 0 or π: poles) and `segs`
/// segments; outward-facing unless `inward`.
fn uv_sphere(
    b: &mut Builder,
    rings: &[f32],
    segs: usize,
    inward: bool,
    part: Part,
    side: i8,
    f: impl Fn(f32, f32, usize) -> Vec3,
) {
    let mut ring_idx: Vec<Vec<u32>> = Vec::with_capacity(rings.len());
    for (k, &al) in rings.iter().enumerate() {
        let pole = al.abs() < 1e-6 || (al - std::f32::consts::PI).abs() < 1e-6;
        let mut row = Vec::with_capacity(segs);
        if pole {
            let mut info = VInfo::new(part);
            info.side = side;
            let v = b.vertex(f(al, 0.0, k), Vec2::splat(0.5), info);
            row = vec![v; segs];
        } else {
            for m in 0..segs {
                let be = std::f32::consts::TAU * m as f32 / segs as f32;
                let mut info = VInfo::new(part);
                info.side = side;
                row.push(b.vertex(f(al, be, k), Vec2::splat(0.5), info));
            }
        }
        ring_idx.push(row);
    }
    for k in 0..rings.len() - 1 {
        for m in 0..segs {
            let m1 = (m + 1) % segs;
            let (i0, o0, o1, i1) = (
                ring_idx[k][m],
                ring_idx[k + 1][m],
                ring_idx[k + 1][m1],
                ring_idx[k][m1],
            );
            if inward {
                b.tri(i0, o1, o0);
                b.tri(i0, i1, o1);
            } else {
                b.tri(i0, o0, o1);
                b.tri(i0, o1, i1);
            }
        }
    }
}

struct TeethSpec {
    front_z: f32,
    curve: f32,
    half_span: f32,
    top: f32,
    bottom: f32,
    thickness: f32,
    /// Tooth widths from the midline outward, mm.
    widths: &'static [f32],
    upper: bool,
}

/// A dental arch: a tube of rectangular section swept along z = front − curve·x², with
/// notches between teeth.
fn add_teeth(b: &mut Builder, part: Part, t: TeethSpec) {
    const SEGS: usize = 90;
    // Arc length from the midline at each sample.
    let xs: Vec<f32> = (0..=SEGS)
        .map(|i| -t.half_span + 2.0 * t.half_span * i as f32 / SEGS as f32)
        .collect();
    let arc = |x: f32| {
        // ∫ sqrt(1 + (2 c x)²) dx from 0, numerically.
        let steps = 40;
        let h = x.abs() / steps as f32;
        (0..steps)
            .map(|i| (1.0 + (2.0 * t.curve * (i as f32 + 0.5) * h).powi(2)).sqrt() * h)
            .sum::<f32>()
    };
    let mut bounds = vec![0.0f32];
    let mut acc = 0.0;
    for w in t.widths {
        acc += w;
        bounds.push(acc);
    }
    let mut loops: Vec<[u32; 4]> = Vec::with_capacity(SEGS + 1);
    for &x in &xs {
        let s = arc(x);
        let notch = bounds
            .iter()
            .map(|&bd| bell(((s - bd) / 1.1).powi(2)))
            .fold(0.0f32, f32::max);
        let z = t.front_z - t.curve * x * x;
        let n_out = Vec3::new(2.0 * t.curve * x, 0.0, 1.0).normalize();
        let front = Vec3::new(x, 0.0, z) - 0.5 * notch * n_out;
        let back = Vec3::new(x, 0.0, z) - t.thickness * n_out;
        let (edge, root) = if t.upper {
            (t.bottom + 1.0 * notch, t.top)
        } else {
            (t.top - 1.0 * notch, t.bottom)
        };
        let (top_y, bot_y) = if t.upper { (root, edge) } else { (edge, root) };
        let info = VInfo::new(part);
        let ft = b.vertex(front + Vec3::Y * top_y, Vec2::ZERO, info);
        let fb = b.vertex(front + Vec3::Y * bot_y, Vec2::ZERO, info);
        let bb = b.vertex(back + Vec3::Y * bot_y, Vec2::ZERO, info);
        let bt = b.vertex(back + Vec3::Y * top_y, Vec2::ZERO, info);
        loops.push([ft, fb, bb, bt]);
    }
    for i in 0..SEGS {
        for j in 0..4 {
            let j1 = (j + 1) % 4;
            let (tl, bl, tr, br) = (loops[i][j], loops[i][j1], loops[i + 1][j], loops[i + 1][j1]);
            b.tri(tl, bl, br);
            b.tri(tl, br, tr);
        }
    }
}

/// Places the left ear on the side of the head.
fn ear_frame(a: &Anatomy) -> EarFrame {
    let probe = super::surface::domain(Vec3::new(70.0, -6.0, -2.0));
    let s = a.point(probe.x, probe.y);
    let outward = (s - Vec3::new(0.0, s.y, 0.0)).normalize();
    let tilt = 0.26f32;
    let flare = 0.55f32;
    let up = Vec3::new(0.0, tilt.cos(), -tilt.sin());
    let back0 = Vec3::new(flare.sin(), 0.0, -flare.cos());
    let back = (back0 - up * back0.dot(up)).normalize();
    let normal = back.cross(up).normalize();
    EarFrame {
        origin: s + 2.5 * outward + 2.0 * back,
        back,
        up,
        normal,
    }
}

/// Adds one ear (side +1 left, −1 right: mirrored with reversed winding).
fn add_ear(b: &mut Builder, f: &EarFrame, side: f32) {
    let mirror = |p: Vec3| {
        if side > 0.0 {
            p
        } else {
            Vec3::new(-p.x, p.y, p.z)
        }
    };
    let boxes = if side > 0.0 {
        [UV_EARS[0], UV_EARS[1]]
    } else {
        [UV_EARS[2], UV_EARS[3]]
    };
    for (face, bx) in boxes.into_iter().enumerate() {
        let outer = face == 0;
        let mut info = VInfo::new(Part::Ear);
        info.side = side as i8;
        let h0 = if outer {
            ear_outer(Vec2::ZERO, 0.0, 0.0)
        } else {
            ear_inner(0.0)
        };
        let center = b.vertex(
            mirror(f.point(Vec2::ZERO, h0)),
            ear_uv(Vec2::ZERO, bx),
            info,
        );
        let mut rings: Vec<Vec<u32>> = Vec::with_capacity(EAR_RINGS);
        for k in 1..=EAR_RINGS {
            let rho = k as f32 / EAR_RINGS as f32;
            let mut row = Vec::with_capacity(EAR_SEGS);
            for m in 0..EAR_SEGS {
                let phi = std::f32::consts::TAU * m as f32 / EAR_SEGS as f32;
                let q = ear_outline(rho, phi);
                let h = if outer {
                    ear_outer(q, rho, phi)
                } else {
                    ear_inner(rho)
                };
                let mut vi = info;
                vi.dom = q;
                vi.row = k as u16;
                vi.col = face as u16;
                row.push(b.vertex(mirror(f.point(q, h)), ear_uv(q, bx), vi));
            }
            rings.push(row);
        }
        // Outer face winds counter-clockwise seen along +normal; inner face the reverse; the
        // mirrored ear reverses both.
        let flip = outer != (side > 0.0);
        let tri = |b: &mut Builder, x: u32, y: u32, z: u32| {
            if flip { b.tri(x, z, y) } else { b.tri(x, y, z) }
        };
        for m in 0..EAR_SEGS {
            let m1 = (m + 1) % EAR_SEGS;
            tri(b, center, rings[0][m], rings[0][m1]);
        }
        for k in 0..EAR_RINGS - 1 {
            for m in 0..EAR_SEGS {
                let m1 = (m + 1) % EAR_SEGS;
                tri(b, rings[k][m], rings[k + 1][m], rings[k + 1][m1]);
                tri(b, rings[k][m], rings[k + 1][m1], rings[k][m1]);
            }
        }
    }
}
