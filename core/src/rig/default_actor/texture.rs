//! Procedural albedo: skin tone with mottling, freckles and pores at several scales, brows,
//! lash lines, lips, nostrils, stubble and short hair, evaluated per texel from the texel's
//! surface point (found through the head grid) and converted to linear luminance.

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use super::math::{Noise, bell, bell2, hash2, ifloor, smoothstep};
use super::mesh::{
    EAR_HALF_H, EAR_HALF_W, MAIN_V, Model, UV_EARS, UV_LIP_LOWER, UV_LIP_UPPER, ear_outline,
};
use super::surface::{Anatomy, domain};
use crate::rig::{LUMA, Texture};

/// Skin texture size (square).
pub(super) const SKIN_SIZE: usize = 1024;
/// Iris texture size (square).
const IRIS_SIZE: usize = 128;

/// Linear RGB.
type Rgb = Vec3;

const SKIN: Rgb = Vec3::new(0.56, 0.37, 0.29);
const LIP: Rgb = Vec3::new(0.42, 0.17, 0.16);
const MUCOSA: Rgb = Vec3::new(0.36, 0.11, 0.11);
const HAIR: Rgb = Vec3::new(0.055, 0.04, 0.032);
const BROW: Rgb = Vec3::new(0.07, 0.05, 0.04);

fn luma(c: Rgb) -> f32 {
    LUMA[0] * c.x + LUMA[1] * c.y + LUMA[2] * c.z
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

/// Face-feature geometry in the domain, shared with landmarks and blendshapes.
pub(super) struct Features {
    pub mouth_v: f32,
    pub mouth_u: f32,
    pub eye_v: f32,
    pub brow_u_in: f32,
    pub brow_u_out: f32,
    pub nose_v_sub: f32,
    pub nose_v_tip: f32,
}

impl Features {
    pub(super) fn new(m: &Model, a: &Anatomy) -> Self {
        let g = &m.grid;
        Features {
            mouth_v: g.rows[g.jm],
            mouth_u: g.cols[g.mouth_col],
            eye_v: a.eye_v_mid,
            brow_u_in: domain(Vec3::new(9.0, 33.0, 111.0)).x,
            brow_u_out: domain(Vec3::new(54.0, 31.0, 88.0)).x,
            nose_v_sub: a.nose_v_sub,
            nose_v_tip: a.nose_v_tip,
        }
    }

    /// Eyebrow centre line V at |u| and its half-thickness; `t` along the brow (0 inner).
    pub(super) fn brow(&self, u: f32) -> (f32, f32, f32) {
        let t = (u.abs() - self.brow_u_in) / (self.brow_u_out - self.brow_u_in);
        let tc = t.clamp(0.0, 1.0);
        let v = self.eye_v + 13.5 + 3.0 * (std::f32::consts::PI * tc.powf(0.8)).sin() - 2.5 * tc;
        let half = 5.0 - 2.6 * tc;
        (v, half, t)
    }

    /// Height of the upper vermilion border above the slit at u (0 beyond the corners).
    pub(super) fn lip_upper(&self, u: f32) -> f32 {
        let s = u / self.mouth_u;
        if s.abs() >= 1.0 {
            return 0.0;
        }
        let bow = -1.5 * bell((u / 3.0).powi(2)) + 0.7 * bell(((u.abs() - 6.0) / 4.0).powi(2));
        (7.2 + bow) * (1.0 - s * s).powf(0.6)
    }

    /// Depth of the lower vermilion border below the slit at u.
    pub(super) fn lip_lower(&self, u: f32) -> f32 {
        let s = u / self.mouth_u;
        if s.abs() >= 1.0 {
            return 0.0;
        }
        9.0 * (1.0 - s * s).powf(0.8)
    }

    /// Hairline V at u (hair above).
    pub(super) fn hairline(&self, u: f32) -> f32 {
        knots(
            u.abs(),
            &[
                (0.0, 89.0),
                (20.0, 91.0),
                (38.0, 92.0),
                (55.0, 83.0),
                (75.0, 66.0),
                (95.0, 48.0),
                (112.0, 32.0),
                (122.0, 6.0),
                (134.0, 2.0),
                (146.0, 20.0),
                (166.0, 30.0),
                (190.0, 16.0),
                (205.0, -15.0),
                (240.0, -45.0),
                (320.0, -55.0),
            ],
        )
    }
}

/// Multi-octave mottling in [-1, 1]-ish, weights per octave.
#[inline]
fn fbm(nz: &Noise, p: Vec2, scales: &[(f32, f32)], seed: u32) -> f32 {
    let mut s = 0.0;
    for (k, &(scale, w)) in scales.iter().enumerate() {
        s += w * nz.sample(p, scale, seed.wrapping_add(k as u32 * 13));
    }
    s
}

/// Sparse round spots, at most one per lattice cell of `cell` size, fitting inside it:
/// darkness in [0, 1].
#[inline]
fn spots(p: Vec2, cell: f32, prob: f32, rmin: f32, rmax: f32, seed: u32) -> f32 {
    let q = p / cell;
    let (ix, iy) = (ifloor(q.x), ifloor(q.y));
    if hash2(ix, iy, seed) > prob {
        return 0.0;
    }
    let h =
        super::math::hash(ix as u32 ^ (iy as u32).rotate_left(16) ^ seed.wrapping_mul(0x9e37_79b9));
    let f = |k: u32| ((h >> k) & 0xff) as f32 / 255.0;
    let r = (rmin + (rmax - rmin) * f(0)) / cell;
    let jx = r + (1.0 - 2.0 * r) * f(8);
    let jy = r + (1.0 - 2.0 * r) * f(16);
    let d = Vec2::new(q.x - ix as f32 - jx, q.y - iy as f32 - jy);
    let d2 = d.length_squared() / (r * r);
    if d2 >= 1.0 {
        0.0
    } else {
        (0.5 + 0.5 * f(24)) * bell(d2)
    }
}

/// Everything about a texel column that depends on U only (texels of one column share U).
#[derive(Clone, Copy, Default)]
struct Column {
    u: f32,
    au: f32,
    hairline: f32,
    brow_v: f32,
    brow_half: f32,
    brow_t: f32,
    lip_up: f32,
    lip_lo: f32,
    eye_s: f32,
    margin_up: f32,
    margin_lo: f32,
    cheek_line: f32,
}

impl Column {
    fn new(f: &Features, m: &Model, u: f32) -> Self {
        let g = &m.grid;
        let au = u.abs();
        let (brow_v, brow_half, brow_t) = f.brow(u);
        let eye_s = g.eye.s(u);
        let near_eye = eye_s.abs() < 1.2;
        Column {
            u,
            au,
            hairline: f.hairline(u),
            brow_v,
            brow_half,
            brow_t,
            lip_up: f.lip_upper(u),
            lip_lo: f.lip_lower(u),
            eye_s,
            margin_up: if near_eye { g.eye.margin_up(u) } else { 0.0 },
            margin_lo: if near_eye { g.eye.margin_lo(u) } else { 0.0 },
            cheek_line: knots(
                au,
                &[
                    (0.0, f.nose_v_sub - 1.0),
                    (20.0, f.nose_v_sub - 4.0),
                    (45.0, -26.0),
                    (90.0, -12.0),
                    (125.0, 4.0),
                    (140.0, 4.0),
                ],
            ),
        }
    }
}

/// The smooth part of the skin colour, evaluated on a coarse lattice and upsampled.
#[derive(Clone, Copy, Default)]
struct Coarse {
    /// Skin tone with mottling (≥ 3 mm), redness and periorbital shading.
    base: Rgb,
    /// Hair coverage, beard area, freckle density, and a mid-scale noise value.
    hair: f32,
    beard: f32,
    freckle: f32,
    o8: f32,
}

impl Coarse {
    fn lerp(self, o: Coarse, t: f32) -> Coarse {
        Coarse {
            base: self.base.lerp(o.base, t),
            hair: self.hair + (o.hair - self.hair) * t,
            beard: self.beard + (o.beard - self.beard) * t,
            freckle: self.freckle + (o.freckle - self.freckle) * t,
            o8: self.o8 + (o.o8 - self.o8) * t,
        }
    }
}

/// The smooth colour terms at domain `d`, noise coordinates `n`.
fn head_coarse(nz: &Noise, f: &Features, col: &Column, d: Vec2, n: Vec2) -> Coarse {
    let (u, v) = (col.u, d.y);
    let au = col.au;
    let hv = col.hairline + 2.5 * nz.sample(n, 4.0, 61);
    let hair = smoothstep(hv - 1.5, hv + 4.0, v);
    let o8 = nz.sample(n, 8.0, 23);
    let mottle = 0.07 * nz.sample(n, 22.0, 11) + 0.06 * o8 + 0.055 * nz.sample(n, 3.2, 13);
    let mut c = SKIN * (1.0 + mottle);
    // Redness: cheeks, nose tip, blotches; slightly paler forehead.
    let cheeks = bell2(Vec2::new(au - 40.0, v + 8.0), Vec2::new(24.0, 20.0));
    let nose_tip = bell2(Vec2::new(u, v - f.nose_v_tip), Vec2::new(12.0, 10.0));
    let red = 0.5 * cheeks + 0.6 * nose_tip + 0.3 * o8.max(0.0);
    c *= Vec3::new(1.0 + 0.05 * red, 1.0 - 0.1 * red, 1.0 - 0.08 * red);
    let forehead = smoothstep(40.0, 60.0, v) * (1.0 - smoothstep(70.0, 110.0, au));
    c *= 1.0 + 0.04 * forehead;
    // Periorbital darkening.
    let es = col.eye_s;
    if es.abs() < 2.2 && (v - f.eye_v).abs() < 26.0 {
        let rings = bell2(
            Vec2::new(es, (v - f.eye_v + 1.0) / 9.0),
            Vec2::new(1.5, 1.6),
        );
        c *= 1.0 - 0.1 * rings;
        let under = bell2(
            Vec2::new(es, (v - (f.eye_v - 8.5)) / 3.5),
            Vec2::new(1.3, 1.0),
        );
        c *= Vec3::new(1.0 - 0.08 * under, 1.0 - 0.12 * under, 1.0 - 0.06 * under);
    }
    // Alar crease.
    let alar = bell2(
        Vec2::new(au - 17.0, v - (f.nose_v_sub + 4.0)),
        Vec2::new(2.2, 6.0),
    );
    c *= 1.0 - 0.12 * alar;
    // Beard area of the lower face and neck top.
    let beard_top = 1.0 - smoothstep(col.cheek_line - 8.0, col.cheek_line + 1.0, v);
    let beard = beard_top * smoothstep(-118.0, -95.0, v) * (1.0 - smoothstep(120.0, 140.0, au));
    let freckle = 0.3 + 0.7 * bell2(Vec2::new(au - 22.0, v - 2.0), Vec2::new(40.0, 28.0));
    Coarse {
        base: c,
        hair,
        beard,
        freckle,
        o8,
    }
}

/// Skin colour at a head-grid point: the upsampled smooth part `cs` plus fine detail.
fn head_colour(nz: &Noise, f: &Features, col: &Column, d: Vec2, n: Vec2, cs: &Coarse) -> Rgb {
    let (u, v) = (col.u, d.y);
    let au = col.au;
    let strands = || 0.75 + 0.25 * nz.sample(Vec2::new(n.x * 1.3, n.y * 0.4), 0.6, 3);
    if cs.hair >= 0.999 {
        return HAIR * strands() * (0.9 + 0.2 * cs.o8);
    }
    // Pores and fine mottling; they fade under the jaw, where texels stretch along the neck.
    let fine = 1.0 - smoothstep(-100.0, -115.0, v);
    let pores = 0.04 * nz.sample(n, 1.3, 29) + 0.03 * nz.sample(n, 0.55, 42);
    let mut c = cs.base * (1.0 + fine * pores);

    // Freckles and moles at several scales; denser over the nose and cheeks.
    let fr = spots(n, 3.2, 0.45 * cs.freckle, 0.45, 1.2, 31);
    let fr2 = spots(n, 9.0, 0.25, 1.2, 2.4, 37);
    let mole = spots(n, 38.0, 0.12, 1.0, 1.8, 41);
    c *= (1.0 - 0.28 * fr - 0.18 * fr2) * (1.0 - 0.55 * mole);

    // Lash lines, lid crease and caruncle.
    let es = col.eye_s;
    if es.abs() < 1.15 && (v - f.eye_v).abs() < 16.0 {
        let across = 1.0 - smoothstep(0.85, 1.15, es.abs());
        let (mu, ml) = (col.margin_up, col.margin_lo);
        // Upper lash line (thick, darker toward the outer corner), lower lash line.
        let du = v - mu;
        let upper = bell(((du - 0.8) / 2.2).powi(2)) * across * (0.85 + 0.15 * es.max(0.0));
        let dl = ml - v;
        let lower = 0.6 * bell(((dl - 0.3) / 1.1).powi(2)) * across;
        let crease = 0.25 * bell(((du - 6.5) / 1.6).powi(2)) * across;
        c *= 1.0 - 0.92 * upper.max(lower) - crease;
        let car = bell2(
            Vec2::new(es + 1.0, v - 0.5 * (mu + ml)),
            Vec2::new(0.18, 2.0),
        );
        c = c.lerp(Vec3::new(0.5, 0.22, 0.22), 0.6 * car);
    }

    // Eyebrows: dense hair strokes over a soft band.
    let (bv, bh, bt) = (col.brow_v, col.brow_half, col.brow_t);
    if (-0.15..1.1).contains(&bt) && (v - bv).abs() < bh + 2.0 {
        let ends = smoothstep(-0.15, 0.05, bt) * (1.0 - smoothstep(0.9, 1.1, bt));
        let band = 1.0 - smoothstep(bh - 1.4, bh + 1.2, (v - bv).abs());
        // Strokes run outward and slightly up: noise stretched along the strokes.
        let stroke = Vec2::new(au * 0.35 + (v - bv) * 0.6, (v - bv) * 1.6 - au * 0.25);
        let hairs = 0.55 + 0.45 * nz.sample(stroke, 0.55, 53).abs().sqrt();
        let density = ends * band * hairs * (1.0 - 0.25 * bt.clamp(0.0, 1.0));
        c = c.lerp(BROW, (0.95 * density).clamp(0.0, 1.0));
    }

    // Hair (short crop) above the hairline, thinning over a soft edge.
    if cs.hair > 0.0 {
        let scalp = c * (1.0 - (cs.hair * 4.0).min(1.0) * (0.4 - 0.15 * nz.sample(n, 0.35, 7)));
        let hc = HAIR * strands() * (0.9 + 0.2 * cs.o8);
        // Sparse hairs at the edge; full coverage (matching the hair-only path) at 1.
        let sparse = 1.0 - 0.6 * (1.0 - cs.hair) * (0.5 + 0.5 * nz.sample(n, 0.4, 9));
        c = scalp.lerp(hc, (cs.hair * sparse).clamp(0.0, 1.0));
    }

    // Lips: vermilion between the borders, with vertical lines.
    let dv = v - f.mouth_v;
    let near_lips = au < f.mouth_u * 1.1 && dv.abs() < 14.0;
    if near_lips {
        let (top, bot) = (col.lip_up, col.lip_lo);
        let inside = if dv >= 0.0 {
            1.0 - smoothstep(top - 0.7, top + 0.5, dv)
        } else {
            1.0 - smoothstep(bot - 0.9, bot + 0.6, -dv)
        };
        let corner = 1.0 - smoothstep(0.8, 1.0, au / f.mouth_u);
        let amount = inside * corner;
        if amount > 0.0 {
            let lines = 0.97 + 0.03 * (u * 3.1 + 2.0 * nz.sample(n, 2.5, 15)).sin();
            let shade = 1.0 + 0.08 * nz.sample(n, 1.5, 17) - 0.12 * bell((dv / 1.6).powi(2));
            c = c.lerp(LIP * lines * shade, amount);
        }
        // The white roll at the upper border, slightly lighter.
        let roll = bell(((dv - top - 0.6) / 0.8).powi(2)) * corner;
        c *= 1.0 + 0.06 * roll;
    }

    // Nostrils: dark openings either side of the columella, on the nose's underside.
    let nv = f.nose_v_sub + 3.2;
    if (v - nv).abs() < 6.0 && au < 16.0 {
        let nost = bell2(Vec2::new(au - 6.3, v - nv), Vec2::new(4.0, 2.6));
        let nost_shadow = bell2(Vec2::new(au - 6.0, v - nv), Vec2::new(6.5, 4.2));
        c *= (1.0 - 0.85 * nost - 0.25 * nost_shadow).max(0.05);
    }

    // Stubble: fine follicle dots over the beard area, sparing the lips.
    let mut beard = cs.beard;
    if near_lips && dv > -col.lip_lo - 1.0 && dv < col.lip_up + 0.8 {
        beard = 0.0;
    }
    if beard > 0.0 {
        let dots = spots(n, 1.0, 0.55, 0.22, 0.4, 89);
        let shade = 0.6 + 0.4 * cs.o8;
        c *= 1.0 - beard * (0.12 * shade + 0.25 * dots);
        c *= Vec3::new(1.0 - 0.04 * beard, 1.0 - 0.02 * beard, 1.0);
    }

    // Faint forehead lines.
    if v > 45.0 && v < 80.0 && au < 55.0 {
        let line = (v * 0.9 + 1.5 * nz.sample(n, 12.0, 21)).sin();
        let w = smoothstep(45.0, 55.0, v)
            * (1.0 - smoothstep(70.0, 80.0, v))
            * (1.0 - smoothstep(35.0, 55.0, au));
        c *= 1.0 - 0.03 * w * bell(((line - 1.0) / 0.4).powi(2));
    }
    c
}

/// Colour of the ears' faces: `q` local (back, up) mm, `rho` outline-normalised radius.
fn ear_colour(nz: &Noise, q: Vec2, rho: f32, side: f32) -> Rgb {
    let d = q + Vec2::new(500.0 * side, 300.0);
    let mut c = SKIN * (1.0 + fbm(nz, d, &[(6.0, 0.07), (1.5, 0.05)], 13));
    let redness = 0.4 + 0.6 * smoothstep(0.6, 1.0, rho);
    c *= Vec3::new(
        1.0 + 0.06 * redness,
        1.0 - 0.12 * redness,
        1.0 - 0.1 * redness,
    );
    let concha = bell(((q.x + 3.0) / 7.5).powi(2) + ((q.y + 3.0) / 9.0).powi(2));
    c *= 1.0 - 0.25 * concha;
    let canal = bell(((q.x + 7.0) / 3.0).powi(2) + ((q.y + 2.0) / 3.5).powi(2));
    c *= 1.0 - 0.7 * canal;
    c
}

/// The skin texture (linear luminance, `SKIN_SIZE`²).
pub(super) fn skin(m: &Model, a: &Anatomy) -> crate::Result<Texture> {
    let f = Features::new(m, a);
    let g = &m.grid;
    let (ncol, nrow) = (g.ncol(), g.nrow());
    let main_rows = (SKIN_SIZE as f32 * MAIN_V).round() as usize;
    let mut luma_buf = vec![0.0f32; SKIN_SIZE * SKIN_SIZE];
    let fallback = luma(SKIN);
    let nz = Noise::new(0x5eed);
    let columns: Vec<(usize, f32, Column)> = (0..SKIN_SIZE)
        .map(|x| {
            let cf = ((x as f32 + 0.5) / SKIN_SIZE as f32 * (ncol - 1) as f32)
                .clamp(0.0, (ncol - 1) as f32 - 1e-3);
            let c0 = cf as usize;
            let tc = cf - c0 as f32;
            let u = g.cols[c0] + tc * (g.cols[c0 + 1] - g.cols[c0]);
            (c0, tc, Column::new(&f, m, u))
        })
        .collect();
    // Domain and noise coordinates at texel position (x, y) of the head grid's region.
    let grid_at = |xf: f32, yf: f32| -> (Vec2, Vec2) {
        let rf = ((yf / SKIN_SIZE as f32 / MAIN_V) * (nrow - 1) as f32)
            .clamp(0.0, (nrow - 1) as f32 - 1e-3);
        let cf = (xf / SKIN_SIZE as f32 * (ncol - 1) as f32).clamp(0.0, (ncol - 1) as f32 - 1e-3);
        let (r0, c0) = (rf as usize, cf as usize);
        let (tr, tc) = (rf - r0 as f32, cf - c0 as f32);
        let ids = [
            g.at(r0, c0),
            g.at(r0, c0 + 1),
            g.at(r0 + 1, c0),
            g.at(r0 + 1, c0 + 1),
        ];
        let w = [
            (1.0 - tr) * (1.0 - tc),
            (1.0 - tr) * tc,
            tr * (1.0 - tc),
            tr * tc,
        ];
        let mut d = Vec2::ZERO;
        let mut n = Vec2::ZERO;
        for k in 0..4 {
            let info = &m.info[ids[k] as usize];
            d += w[k] * info.dom;
            n += w[k] * info.nc;
        }
        (d, n)
    };
    // Coarse mottling (features of 3 mm and up) on a 4× coarser lattice, upsampled.
    const CS: usize = 4;
    let (cw, ch) = (SKIN_SIZE / CS, main_rows.div_ceil(CS));
    let mut coarse = vec![Coarse::default(); cw * ch];
    coarse.par_chunks_mut(cw).enumerate().for_each(|(cy, row)| {
        for (cx, out) in row.iter_mut().enumerate() {
            let x = cx * CS + CS / 2;
            let (d, n) = grid_at(x as f32, (cy * CS) as f32 + 0.5 * CS as f32);
            *out = head_coarse(&nz, &f, &columns[x].2, d, n);
        }
    });
    let coarse_at = |x: usize, y: usize| -> Coarse {
        let fx = ((x as f32 + 0.5) / CS as f32 - 0.5).clamp(0.0, (cw - 1) as f32);
        let fy = ((y as f32 + 0.5) / CS as f32 - 0.5).clamp(0.0, (ch - 1) as f32);
        let (x0, y0) = (fx as usize, fy as usize);
        let (x1, y1) = ((x0 + 1).min(cw - 1), (y0 + 1).min(ch - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let top = coarse[y0 * cw + x0].lerp(coarse[y0 * cw + x1], tx);
        let bot = coarse[y1 * cw + x0].lerp(coarse[y1 * cw + x1], tx);
        top.lerp(bot, ty)
    };
    luma_buf
        .par_chunks_mut(SKIN_SIZE)
        .enumerate()
        .for_each(|(y, row)| {
            let fy = (y as f32 + 0.5) / SKIN_SIZE as f32;
            if y < main_rows {
                for (x, (out, (_, _, col))) in row.iter_mut().zip(&columns).enumerate() {
                    let (d, n) = grid_at(x as f32 + 0.5, y as f32 + 0.5);
                    *out = luma(head_colour(&nz, &f, col, d, n, &coarse_at(x, y)));
                }
            } else {
                for (x, out) in row.iter_mut().enumerate() {
                    let fx = (x as f32 + 0.5) / SKIN_SIZE as f32;
                    *out = fallback;
                    for (k, bx) in [UV_LIP_UPPER, UV_LIP_LOWER].iter().enumerate() {
                        if fx >= bx[0] && fx <= bx[2] && fy >= bx[1] - 0.004 && fy <= bx[3] + 0.004
                        {
                            let t = ((fy - bx[1]) / (bx[3] - bx[1])).clamp(0.0, 1.0);
                            let q = Vec2::new(fx * 400.0, fy * 400.0 + 50.0 * k as f32);
                            let n = fbm(&nz, q, &[(4.0, 0.06), (1.5, 0.05)], 107);
                            let col = LIP.lerp(MUCOSA, smoothstep(0.1, 0.6, t))
                                * (1.0 + n)
                                * (1.0 - 0.35 * t);
                            *out = luma(col);
                        }
                    }
                    for (k, bx) in UV_EARS.iter().enumerate() {
                        if fx >= bx[0] && fx < bx[2] && fy >= bx[1] && fy <= bx[3] {
                            let fu = (fx - bx[0]) / (bx[2] - bx[0]);
                            let fv = (fy - bx[1]) / (bx[3] - bx[1]);
                            let q = Vec2::new(
                                (2.0 * fv - 1.0) * EAR_HALF_W * 1.22,
                                (2.0 * fu - 1.0) * EAR_HALF_H * 1.02,
                            );
                            let phi = (q.y / EAR_HALF_H).atan2(q.x / EAR_HALF_W);
                            let w = ear_outline(1.0, phi);
                            let rho = (q.length() / w.length().max(1e-3)).min(1.5);
                            let side = if k < 2 { 1.0 } else { -1.0 };
                            let outer = k % 2 == 0;
                            let mut col = ear_colour(&nz, q, rho, side);
                            if !outer {
                                col *= 0.97;
                            }
                            *out = luma(col);
                        }
                    }
                }
            }
        });
    Texture::from_luma(
        "default_skin",
        SKIN_SIZE as u32,
        SKIN_SIZE as u32,
        luma_buf,
        None,
    )
}

/// The iris texture: radial fibres, a lighter collarette, dark limbal ring, black pupil.
pub(super) fn iris() -> crate::Result<Texture> {
    let nz = Noise::new(0x1415);
    let n = IRIS_SIZE;
    let mut buf = vec![0.0f32; n * n];
    for (i, out) in buf.iter_mut().enumerate() {
        let (x, y) = ((i % n) as f32 + 0.5, (i / n) as f32 + 0.5);
        let q = Vec2::new(x / n as f32 * 2.0 - 1.0, y / n as f32 * 2.0 - 1.0);
        let r = q.length();
        let ang = q.y.atan2(q.x);
        let fibres = nz.sample(Vec2::new(ang * 18.0, r * 3.0), 1.0, 5) * 0.5
            + nz.sample(Vec2::new(ang * 40.0, r * 6.0), 1.0, 7) * 0.3;
        let collarette = bell(((r - 0.55) / 0.08).powi(2));
        let mut l = 0.14 * (1.0 + 0.45 * fibres) + 0.07 * collarette;
        l *= 1.0 - 0.6 * smoothstep(0.82, 0.97, r);
        let pupil = 1.0 - smoothstep(0.33, 0.37, r);
        l = l * (1.0 - pupil) + 0.008 * pupil;
        *out = l.max(0.004);
    }
    Texture::from_luma("default_iris", n as u32, n as u32, buf, None)
}
