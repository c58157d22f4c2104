//! The rasteriser: a visibility pass (z-buffer of 1/z and triangle ids) followed by a
//! deferred shading pass that shades every covered pixel once, with perspective-correct
//! attributes, mip-mapped bilinear texturing and glTF `MASK` alpha.
//!
//! Vertices are projected through the full lens model (distortion included) and triangles
//! are rasterised with straight edges in the distorted image. Rig triangles are a few pixels
//! across, so the curvature a lens gives an edge within one triangle is far below a pixel.
//! Pixel centres are at integer coordinates (OpenCV). The depth buffer holds 1/z (0 = empty).
//!
//! The visibility loop is branch-free over each bounding-box row (select, not branch), so it
//! vectorises; the hidden mouth interior, teeth and back faces cost little.

use glam::{Vec2, Vec3};
use wide::{f32x8, u32x8};

use crate::rig::{AlphaMode, Material, Rig, TEXEL_SCALE, TextureLevel};

/// A vertex after projection.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ScreenVert {
    /// Distorted pixel position.
    pub px: Vec2,
    /// 1/z in camera space (mm⁻¹); 0 when the vertex is behind the camera.
    pub iz: f32,
    /// Camera-space position, mm (for back-face culling).
    pub cam: Vec3,
}

/// Covered pixel bounds (inclusive min, exclusive max), or empty.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Bounds {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds::EMPTY
    }
}

impl Bounds {
    pub const EMPTY: Bounds = Bounds {
        x0: usize::MAX,
        y0: usize::MAX,
        x1: 0,
        y1: 0,
    };
    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }
    pub(crate) fn add(&mut self, x0: usize, y0: usize, x1: usize, y1: usize) {
        self.x0 = self.x0.min(x0);
        self.y0 = self.y0.min(y0);
        self.x1 = self.x1.max(x1);
        self.y1 = self.y1.max(y1);
    }
}

/// `x.ceil()` for |x| < 2³¹ without a libm call (baseline x86-64 has no rounding instruction).
#[inline(always)]
fn ceil(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i < x { i + 1.0 } else { i }
}

/// `x.floor()` for |x| < 2³¹, see [`ceil`].
#[inline(always)]
fn floor(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i > x { i - 1.0 } else { i }
}

/// Bilinear sample of a mip level at UV (u, v), clamped to the edge; returns (luma, alpha).
#[inline(always)]
fn sample(level: &TextureLevel, u: f32, v: f32, with_alpha: bool) -> (f32, f32) {
    let w = level.width as usize;
    let h = level.height as usize;
    let x = (u * level.width as f32 - 0.5).clamp(0.0, (w - 1) as f32);
    let y = (v * level.height as f32 - 0.5).clamp(0.0, (h - 1) as f32);
    let x0 = x as usize;
    let y0 = y as usize;
    let dx = usize::from(x0 + 1 < w);
    let dy = if y0 + 1 < h { w } else { 0 };
    let fx = x - x0 as f32;
    let fy = y - y0 as f32;
    let i = y0 * w + x0;
    let lerp2 = |l: &[u16]| -> f32 {
        let q = &l[i..i + dy + dx + 1];
        let (q00, q01, q10, q11) = (q[0] as f32, q[dx] as f32, q[dy] as f32, q[dy + dx] as f32);
        let top = q00 + fx * (q01 - q00);
        let bot = q10 + fx * (q11 - q10);
        (top + fy * (bot - top)) * (1.0 / TEXEL_SCALE)
    };
    let luma = lerp2(&level.luma);
    let alpha = if with_alpha {
        level.alpha.as_deref().map(lerp2).unwrap_or(1.0)
    } else {
        1.0
    };
    (luma, alpha)
}

/// Bilinear luminance at texel coordinates (x, y) (texel centres at integers), clamped to the
/// edge. The level must be at least 2×2. Written for the shading loop: one bounds check.
#[inline(always)]
fn sample_texel(level: &TextureLevel, x: f32, y: f32) -> f32 {
    let w = level.width as usize;
    let x = x.max(0.0).min(level.width as f32 - 1.001);
    let y = y.max(0.0).min(level.height as f32 - 1.001);
    let (xi, yi) = (x as usize, y as usize);
    let (fx, fy) = (x - xi as f32, y - yi as f32);
    let i = yi * w + xi;
    let q = &level.luma[i..i + w + 2];
    let (q00, q01, q10, q11) = (q[0] as f32, q[1] as f32, q[w] as f32, q[w + 1] as f32);
    let top = q00 + fx * (q01 - q00);
    let bot = q10 + fx * (q11 - q10);
    (top + fy * (bot - top)) * (1.0 / TEXEL_SCALE)
}

/// What the shading pass needs of a triangle that won pixels: its barycentric planes
/// `l0 = a0 x + b0 y + c0`, `l1 = a1 x + b1 y + c1` (l2 = 1 − l0 − l1), vertices, material and
/// mip level.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TriSetup {
    l0: [f32; 3],
    l1: [f32; 3],
    verts: [u32; 3],
    material: u16,
    level: u16,
}

/// Per-view raster buffers.
#[derive(Default)]
pub(crate) struct Raster {
    pub width: usize,
    pub height: usize,
    /// 1/z per pixel, 0 = empty.
    pub depth: Vec<f32>,
    /// Index into `setups` of the triangle seen at each pixel (valid where depth > 0).
    pub id: Vec<u32>,
    pub setups: Vec<TriSetup>,
    shade_tris: Vec<ShadeTri>,
    /// Coarse depth grid (see [`Raster::visibility`]); empty while the first primitive draws.
    hiz: Vec<f32>,
    hiz_w: usize,
}

/// Tile size of the coarse depth grid.
const HIZ: usize = 8;

/// Triangle setup shared by all passes: culling, bounding box and barycentric planes.
struct Setup {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
    /// (a, b, c) of the three barycentric planes.
    e: [[f32; 3]; 3],
}

#[inline(always)]
fn setup(
    a: &ScreenVert,
    b: &ScreenVert,
    c: &ScreenVert,
    cull: bool,
    w: usize,
    h: usize,
) -> Option<Setup> {
    if a.iz <= 0.0 || b.iz <= 0.0 || c.iz <= 0.0 {
        return None;
    }
    if cull && (b.cam - a.cam).cross(c.cam - a.cam).dot(a.cam) >= 0.0 {
        return None;
    }
    let area = (b.px - a.px).perp_dot(c.px - a.px);
    if area.abs() < 1e-6 {
        return None;
    }
    // Clamp before rounding so that far-off vertices cannot overflow the integer casts.
    let (wf, hf) = ((w - 1) as f32, (h - 1) as f32);
    let minx = ceil(a.px.x.min(b.px.x).min(c.px.x).max(0.0));
    let maxx = floor(a.px.x.max(b.px.x).max(c.px.x).min(wf));
    let miny = ceil(a.px.y.min(b.px.y).min(c.px.y).max(0.0));
    let maxy = floor(a.px.y.max(b.px.y).max(c.px.y).min(hf));
    if minx > maxx || miny > maxy {
        return None;
    }
    let inv = 1.0 / area;
    let edge = |p: Vec2, q: Vec2| {
        [
            (p.y - q.y) * inv,
            (q.x - p.x) * inv,
            (p.x * q.y - q.x * p.y) * inv,
        ]
    };
    Some(Setup {
        x0: minx as usize,
        x1: maxx as usize,
        y0: miny as usize,
        y1: maxy as usize,
        e: [edge(b.px, c.px), edge(c.px, a.px), edge(a.px, b.px)],
    })
}

/// Mip level for a triangle: round(½ log2(texels per pixel)), from the float's exponent.
#[inline(always)]
fn mip_level(material: &Material, uvs: &[Vec2], tri: &[u32; 3], e: &[[f32; 3]; 3]) -> u16 {
    let Some(t) = material.texture.as_deref() else {
        return 0;
    };
    if uvs.is_empty() {
        return 0;
    }
    let s = Vec2::new(t.width() as f32, t.height() as f32);
    let (uv0, uv1, uv2) = (
        uvs[tri[0] as usize] * s,
        uvs[tri[1] as usize] * s,
        uvs[tri[2] as usize] * s,
    );
    // |1/area| = |a0 b1 − a1 b0| of the barycentric planes
    let inv_area = (e[0][0] * e[1][1] - e[1][0] * e[0][1]).abs();
    let ratio = (uv1 - uv0).perp_dot(uv2 - uv0).abs() * inv_area;
    let l = if ratio > 1.0 {
        (((ratio.to_bits() >> 23) as i32 - 127 + 1) / 2).max(0) as usize
    } else {
        0
    };
    l.min(t.levels.len() - 1) as u16
}

impl Raster {
    pub fn resize(&mut self, w: usize, h: usize) {
        self.width = w;
        self.height = h;
        self.depth.clear();
        self.depth.resize(w * h, 0.0);
        self.id.clear();
        self.id.resize(w * h, 0);
    }

    /// Clears the depth buffer within `b`.
    pub fn clear(&mut self, b: &Bounds) {
        let w = self.width;
        for y in b.y0..b.y1.min(self.height) {
            self.depth[y * w + b.x0..y * w + b.x1.min(w)].fill(0.0);
        }
        self.setups.clear();
    }

    /// Visibility pass over every primitive of the rig; returns the covered bounds.
    ///
    /// After the first primitive (the skin, in practice) a coarse depth grid is built, and a
    /// later triangle is skipped when it lies behind every 8×8 tile its bounding box
    /// touches: the mouth interior and teeth behind closed lips cost almost nothing.
    pub fn visibility(&mut self, rig: &Rig, verts: &[ScreenVert]) -> Bounds {
        let mut bounds = Bounds::EMPTY;
        self.hiz.clear();
        for (pi, prim) in rig.primitives().iter().enumerate() {
            if pi == 1 {
                self.build_hiz(&bounds);
            }
            let tris = &rig.triangles()[prim.first_triangle as usize
                ..(prim.first_triangle + prim.triangle_count) as usize];
            let material = &rig.materials()[prim.material as usize];
            let masked = !matches!(material.alpha_mode, AlphaMode::Opaque)
                && material.texture.is_some()
                && !rig.uvs().is_empty();
            if masked {
                self.draw_masked(
                    tris,
                    verts,
                    rig.uvs(),
                    material,
                    prim.material as u16,
                    &mut bounds,
                );
            } else {
                draw_opaque(
                    self,
                    tris,
                    verts,
                    rig.uvs(),
                    material,
                    prim.material as u16,
                    &mut bounds,
                );
            }
        }
        bounds
    }

    /// Builds the 8×8-tile grid of the farthest depth (minimum 1/z) within `b`.
    fn build_hiz(&mut self, b: &Bounds) {
        let (w, h) = (self.width, self.height);
        self.hiz_w = w.div_ceil(HIZ);
        let th = h.div_ceil(HIZ);
        self.hiz.clear();
        self.hiz.resize(self.hiz_w * th, 0.0);
        if b.is_empty() {
            return;
        }
        for ty in b.y0 / HIZ..b.y1.div_ceil(HIZ) {
            for tx in b.x0 / HIZ..b.x1.div_ceil(HIZ) {
                let (x0, x1) = (tx * HIZ, ((tx + 1) * HIZ).min(w));
                let mut m = f32::INFINITY;
                for y in ty * HIZ..((ty + 1) * HIZ).min(h) {
                    m = self.depth[y * w + x0..y * w + x1]
                        .iter()
                        .fold(m, |a, &d| a.min(d));
                }
                self.hiz[ty * self.hiz_w + tx] = m;
            }
        }
    }

    /// True when a triangle whose nearest point has 1/z = `near_iz` is behind everything in
    /// the tiles of its bounding box.
    #[inline]
    fn occluded(&self, s: &Setup, near_iz: f32) -> bool {
        if self.hiz.is_empty() {
            return false;
        }
        for ty in s.y0 / HIZ..=s.y1 / HIZ {
            let row = &self.hiz[ty * self.hiz_w + s.x0 / HIZ..=ty * self.hiz_w + s.x1 / HIZ];
            if row.iter().any(|&m| m <= near_iz) {
                return false;
            }
        }
        true
    }

    /// Alpha-masked triangles: each covered pixel samples texture alpha before it wins.
    fn draw_masked(
        &mut self,
        tris: &[[u32; 3]],
        verts: &[ScreenVert],
        uvs: &[Vec2],
        material: &Material,
        mat: u16,
        bounds: &mut Bounds,
    ) {
        let (w, h) = (self.width, self.height);
        let cutoff = match material.alpha_mode {
            AlphaMode::Mask { cutoff } => cutoff,
            _ => 0.5,
        };
        let Some(tex) = material.texture.as_deref() else {
            return;
        };
        let base_alpha = material.base_color[3];
        for tri in tris {
            let (a, b, c) = (
                &verts[tri[0] as usize],
                &verts[tri[1] as usize],
                &verts[tri[2] as usize],
            );
            let Some(s) = setup(a, b, c, !material.double_sided, w, h) else {
                continue;
            };
            if self.occluded(&s, a.iz.max(b.iz).max(c.iz)) {
                continue;
            }
            let level = mip_level(material, uvs, tri, &s.e);
            let lv = &tex.levels[level as usize];
            let id = self.setups.len() as u32;
            let (uv0, uv1, uv2) = (
                uvs[tri[0] as usize],
                uvs[tri[1] as usize],
                uvs[tri[2] as usize],
            );
            let mut drew = false;
            for y in s.y0..=s.y1 {
                for x in s.x0..=s.x1 {
                    let (xf, yf) = (x as f32, y as f32);
                    let l0 = s.e[0][0] * xf + s.e[0][1] * yf + s.e[0][2];
                    let l1 = s.e[1][0] * xf + s.e[1][1] * yf + s.e[1][2];
                    let l2 = s.e[2][0] * xf + s.e[2][1] * yf + s.e[2][2];
                    if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                        continue;
                    }
                    let iz = l0 * a.iz + l1 * b.iz + l2 * c.iz;
                    let p = y * w + x;
                    if iz <= self.depth[p] {
                        continue;
                    }
                    let z = 1.0 / iz;
                    let uv = (uv0 * (l0 * a.iz) + uv1 * (l1 * b.iz) + uv2 * (l2 * c.iz)) * z;
                    let (_, alpha) = sample(lv, uv.x, uv.y, true);
                    if alpha * base_alpha >= cutoff {
                        self.depth[p] = iz;
                        self.id[p] = id;
                        drew = true;
                    }
                }
            }
            if drew {
                bounds.add(s.x0, s.y0, s.x1 + 1, s.y1 + 1);
                self.setups.push(TriSetup {
                    l0: s.e[0],
                    l1: s.e[1],
                    verts: *tri,
                    material: mat,
                    level,
                });
            }
        }
    }

    /// Shading pass: radiance of every covered pixel within `b` into `color`
    /// (`albedo × base colour × interpolated irradiance`), perspective-correct.
    ///
    /// With barycentric planes l_i and 1/z per vertex, `q_i = l_i / z_i` is linear in the
    /// pixel position, so 1/z = Σ q_i and the numerators Σ q_i a_i of every perspective-correct
    /// attribute a are planes: a pixel costs four plane evaluations and one division.
    pub fn shade(
        &mut self,
        rig: &Rig,
        verts: &[ScreenVert],
        shade: &[f32],
        b: &Bounds,
        color: &mut [f32],
    ) {
        self.shade_with(rig, verts, shade, &Extras::default(), b, color);
    }

    /// [`Self::shade`] with the skin options: an albedo change and an additive per-vertex
    /// specular radiance (interpolated perspective-correctly, not multiplied by albedo).
    /// With neither, the same arithmetic as [`Self::shade`].
    pub fn shade_with(
        &mut self,
        rig: &Rig,
        verts: &[ScreenVert],
        shade: &[f32],
        extras: &Extras<'_>,
        b: &Bounds,
        color: &mut [f32],
    ) {
        let uvs = rig.uvs();
        let materials = rig.materials();
        let mut levels: Vec<&TextureLevel> = Vec::new();
        let mut level_of = std::collections::HashMap::new();
        self.shade_tris.clear();
        for t in &self.setups {
            let [i0, i1, i2] = t.verts.map(|i| i as usize);
            let m = &materials[t.material as usize];
            // The fast sampler needs a level of at least 2×2.
            let tex_level = m.texture.as_deref().filter(|_| !uvs.is_empty()).map(|tex| {
                let last = tex
                    .levels
                    .iter()
                    .rposition(|l| l.width >= 2 && l.height >= 2)
                    .unwrap_or(0);
                &tex.levels[(t.level as usize).min(last)]
            });
            let tex = match tex_level {
                Some(lv) if lv.width >= 2 && lv.height >= 2 => {
                    let key = (t.material, t.level);
                    *level_of.entry(key).or_insert_with(|| {
                        levels.push(lv);
                        levels.len() as u32 - 1
                    })
                }
                _ => u32::MAX,
            };
            // texel coordinates of each vertex (centres at integers)
            let (tw, th) = tex_level
                .map(|l| (l.width as f32, l.height as f32))
                .unwrap_or((1.0, 1.0));
            let iz = [verts[i0].iz, verts[i1].iz, verts[i2].iz];
            // q_i planes: l0 iz0, l1 iz1, (1 − l0 − l1) iz2
            let l2 = [
                -t.l0[0] - t.l1[0],
                -t.l0[1] - t.l1[1],
                1.0 - t.l0[2] - t.l1[2],
            ];
            let q = [
                t.l0.map(|c| c * iz[0]),
                t.l1.map(|c| c * iz[1]),
                l2.map(|c| c * iz[2]),
            ];
            let plane = |a: [f32; 3]| -> [f32; 3] {
                [0, 1, 2].map(|k| q[0][k] * a[0] + q[1][k] * a[1] + q[2][k] * a[2])
            };
            let uv = |i: usize| {
                if tex != u32::MAX {
                    uvs[i] * Vec2::new(tw, th) - Vec2::splat(0.5)
                } else {
                    Vec2::ZERO
                }
            };
            let base = m.base_luma();
            let spec = match extras.specular {
                Some(sp) => plane([sp[i0], sp[i1], sp[i2]]),
                None => [0.0; 3],
            };
            // albedo a' = gain (μ + c (a − μ)) = A a + B, μ the texture's mean (its last
            // mip level); untextured a = μ = 1
            let affine = extras.albedo.map(|al| {
                let mu = m
                    .texture
                    .as_deref()
                    .filter(|_| tex != u32::MAX)
                    .and_then(|t| t.levels.last())
                    .map(|l| l.luma_at(0))
                    .unwrap_or(1.0);
                (al.gain * al.contrast, al.gain * mu * (1.0 - al.contrast))
            });
            self.shade_tris.push(ShadeTri {
                d: plane([1.0, 1.0, 1.0]),
                s: plane([shade[i0] * base, shade[i1] * base, shade[i2] * base]),
                u: plane([uv(i0).x, uv(i1).x, uv(i2).x]),
                v: plane([uv(i0).y, uv(i1).y, uv(i2).y]),
                p: spec,
                affine: affine.unwrap_or((1.0, 0.0)),
                tex,
            });
        }
        let w = self.width;
        if extras.specular.is_some() || extras.albedo.is_some() {
            self.shade_pixels_with_extras(&levels, b, color);
            return;
        }
        for y in b.y0..b.y1 {
            let yf = y as f32;
            let row = y * w;
            let depth = &self.depth[row + b.x0..row + b.x1];
            let ids = &self.id[row + b.x0..row + b.x1];
            let out = &mut color[row + b.x0..row + b.x1];
            for (k, ((&d, &id), o)) in depth.iter().zip(ids).zip(out.iter_mut()).enumerate() {
                if d <= 0.0 {
                    continue;
                }
                let t = &self.shade_tris[id as usize];
                let xf = (b.x0 + k) as f32;
                let ev = |p: &[f32; 3]| p[0] * xf + p[1] * yf + p[2];
                let z = 1.0 / ev(&t.d);
                let s = ev(&t.s) * z;
                *o = if t.tex != u32::MAX {
                    s * sample_texel(levels[t.tex as usize], ev(&t.u) * z, ev(&t.v) * z)
                } else {
                    s
                };
            }
        }
    }
}

impl Raster {
    /// The shading loop of [`Raster::shade_with`] when the albedo changes or a specular
    /// term is added: `s (A a + B) + p` per pixel.
    fn shade_pixels_with_extras(&self, levels: &[&TextureLevel], b: &Bounds, color: &mut [f32]) {
        let w = self.width;
        for y in b.y0..b.y1 {
            let yf = y as f32;
            let row = y * w;
            let depth = &self.depth[row + b.x0..row + b.x1];
            let ids = &self.id[row + b.x0..row + b.x1];
            let out = &mut color[row + b.x0..row + b.x1];
            for (k, ((&d, &id), o)) in depth.iter().zip(ids).zip(out.iter_mut()).enumerate() {
                if d <= 0.0 {
                    continue;
                }
                let t = &self.shade_tris[id as usize];
                let xf = (b.x0 + k) as f32;
                let ev = |p: &[f32; 3]| p[0] * xf + p[1] * yf + p[2];
                let z = 1.0 / ev(&t.d);
                let s = ev(&t.s) * z;
                let a = if t.tex != u32::MAX {
                    sample_texel(levels[t.tex as usize], ev(&t.u) * z, ev(&t.v) * z)
                } else {
                    1.0
                };
                *o = s * (t.affine.0 * a + t.affine.1) + ev(&t.p) * z;
            }
        }
    }
}

/// The skin options of a shading pass ([`Raster::shade_with`]).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Extras<'a> {
    /// Per-vertex specular radiance.
    pub specular: Option<&'a [f32]>,
    pub albedo: Option<super::options::Albedo>,
}

/// Per winning triangle, the planes the shading loop evaluates: 1/z, and the
/// perspective numerators of irradiance × base colour, u and v (and of the specular
/// radiance, with the albedo's affine change, when those options are on).
#[derive(Clone, Copy, Debug)]
pub(crate) struct ShadeTri {
    d: [f32; 3],
    s: [f32; 3],
    u: [f32; 3],
    v: [f32; 3],
    p: [f32; 3],
    affine: (f32, f32),
    /// Index of the texture level to sample, or `u32::MAX` when untextured.
    tex: u32,
}

/// Opaque triangles: the visibility loop, 8 pixels of a bounding-box row at a time.
fn draw_opaque(
    r: &mut Raster,
    tris: &[[u32; 3]],
    verts: &[ScreenVert],
    uvs: &[Vec2],
    material: &Material,
    mat: u16,
    bounds: &mut Bounds,
) {
    let (w, h) = (r.width, r.height);
    let cull = !material.double_sided;
    let lanes = f32x8::new([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    let zero = f32x8::splat(0.0);
    for tri in tris {
        let (a, b, c) = (
            &verts[tri[0] as usize],
            &verts[tri[1] as usize],
            &verts[tri[2] as usize],
        );
        let Some(s) = setup(a, b, c, cull, w, h) else {
            continue;
        };
        if r.occluded(&s, a.iz.max(b.iz).max(c.iz)) {
            continue;
        }
        let id = u32x8::splat(r.setups.len() as u32);
        let e = &s.e;
        // 1/z plane
        let za = e[0][0] * a.iz + e[1][0] * b.iz + e[2][0] * c.iz;
        let zb = e[0][1] * a.iz + e[1][1] * b.iz + e[2][1] * c.iz;
        let zc = e[0][2] * a.iz + e[1][2] * b.iz + e[2][2] * c.iz;
        let (a0, a1, a2, az) = (
            f32x8::splat(e[0][0]),
            f32x8::splat(e[1][0]),
            f32x8::splat(e[2][0]),
            f32x8::splat(za),
        );
        let mut won = false;
        let n = s.x1 - s.x0 + 1;
        for y in s.y0..=s.y1 {
            let yf = y as f32;
            let row = y * w + s.x0;
            let mut k = 0;
            while k < n {
                let xf = (s.x0 + k) as f32;
                let l0 = f32x8::splat(e[0][0] * xf + e[0][1] * yf + e[0][2]) + a0 * lanes;
                let l1 = f32x8::splat(e[1][0] * xf + e[1][1] * yf + e[1][2]) + a1 * lanes;
                let l2 = f32x8::splat(e[2][0] * xf + e[2][1] * yf + e[2][2]) + a2 * lanes;
                let iz = f32x8::splat(za * xf + zb * yf + zc) + az * lanes;
                let cnt = (n - k).min(8);
                let p = row + k;
                let valid = lanes.simd_lt(f32x8::splat(cnt as f32));
                if p + 8 <= r.depth.len() {
                    // Full-width load and store: lanes past the row keep their values.
                    let d = f32x8::new(r.depth[p..p + 8].try_into().unwrap_or([0.0; 8]));
                    let hit = l0.min(l1).min(l2).simd_ge(zero) & iz.simd_gt(d) & valid;
                    if hit.any() {
                        won = true;
                        let old: [u32; 8] = r.id[p..p + 8].try_into().unwrap_or([0; 8]);
                        let hm: u32x8 = bytemuck::cast(hit);
                        r.depth[p..p + 8].copy_from_slice(&hit.bitselect(iz, d).to_array());
                        r.id[p..p + 8]
                            .copy_from_slice(&hm.bitselect(id, u32x8::new(old)).to_array());
                    }
                } else {
                    // The last pixels of the buffer: element-wise (slice copies of a few
                    // floats become libc calls that cost more than the loop).
                    let mut dbuf = [0f32; 8];
                    let mut ibuf = [0u32; 8];
                    #[allow(clippy::manual_memcpy)]
                    for q in 0..cnt {
                        dbuf[q] = r.depth[p + q];
                        ibuf[q] = r.id[p + q];
                    }
                    let d = f32x8::new(dbuf);
                    let hit = l0.min(l1).min(l2).simd_ge(zero) & iz.simd_gt(d) & valid;
                    if hit.any() {
                        won = true;
                        let hm: u32x8 = bytemuck::cast(hit);
                        let nd = hit.bitselect(iz, d).to_array();
                        let ni = hm.bitselect(id, u32x8::new(ibuf)).to_array();
                        #[allow(clippy::manual_memcpy)]
                        for q in 0..cnt {
                            r.depth[p + q] = nd[q];
                            r.id[p + q] = ni[q];
                        }
                    }
                }
                k += 8;
            }
        }
        if won {
            bounds.add(s.x0, s.y0, s.x1 + 1, s.y1 + 1);
            let level = mip_level(material, uvs, tri, &s.e);
            r.setups.push(TriSetup {
                l0: s.e[0],
                l1: s.e[1],
                verts: *tri,
                material: mat,
                level,
            });
        }
    }
}
