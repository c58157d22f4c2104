//! The director's preview: the tracked rig drawn over the camera views, a digital-double inset
//! from a virtual camera, and a small HUD.
//!
//! Input: stacked GRAY8 views (camera order, top to bottom) and a face state. Output: the same
//! layout in 4-byte colour (`RGBx`/`BGRx`/`RGBA`/`BGRA`), so any video sink can show it.
//!
//! * Each view gets the rig projected through its camera ([`crate::camera::Camera`], lens
//!   distortion included unless the frames were undistorted upstream): the 68 landmarks and
//!   their contours ([`Draw::Landmarks`]), plus a sparse wireframe of the sample region
//!   ([`Draw::Mesh`]), or the rig rendered by [`crate::render::ViewRenderer`] and blended over
//!   the view with alpha ([`Draw::Shaded`], as in the paper's Fig. 9; a full render per view,
//!   so much slower).
//! * The inset shows the digital double from a virtual camera turned `inset_yaw` about the
//!   head's vertical axis (90° = the actor's left profile), at the tracked expression, in the
//!   top-right corner of the first view: its landmark contours and wireframe, or with
//!   [`Draw::Shaded`] the rig rendered by [`crate::render::ViewRenderer`] (a full deformation
//!   and render; the README's faceoverlay figures).
//! * The HUD (top-left of the first view): frame, timecode, confidence, tracking state, fps,
//!   in a built-in 5×7 pixel font.
//!
//! Landmarks and wireframe deform only their own vertices (a per-vertex table of the
//! blendshape deltas that move them), so a frame costs a few hundred projections, not a
//! full deformation. Nothing is allocated per frame once the first frame is drawn.

use glam::{Mat3, Quat, Vec2, Vec3};
use rayon::prelude::*;

use crate::camera::{Camera, CameraRig, Intrinsics, Pose};
use crate::render::{Lighting, RenderSettings, Sensor, ViewRenderer, shade_vertices};
use crate::rig::{DeformedMesh, Rig};
use crate::state::FaceState;
use crate::{Error, Result};

/// What is drawn over each view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Draw {
    /// The 68 landmarks and their contours (jaw, brows, nose, eyes, lips).
    Landmarks,
    /// Landmarks and a sparse wireframe of the sample region.
    Mesh,
    /// The rig rendered through the camera and blended over the view (alpha 0.5).
    Shaded,
}

/// Channel order of the 4-byte output pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelOrder {
    /// R, G, B, then x/alpha.
    Rgbx,
    /// B, G, R, then x/alpha.
    Bgrx,
}

/// Preview settings.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewSettings {
    pub draw: Draw,
    /// The views were undistorted upstream: project with the pinhole models.
    pub undistorted: bool,
    /// Side of the square inset, pixels; 0: no inset.
    pub inset_size: u32,
    /// Yaw of the inset's virtual camera about the head's vertical axis, degrees
    /// (0: frontal, 90: the actor's left profile).
    pub inset_yaw_deg: f32,
    pub hud: bool,
}

impl Default for PreviewSettings {
    fn default() -> Self {
        PreviewSettings {
            draw: Draw::Landmarks,
            undistorted: false,
            inset_size: 0,
            inset_yaw_deg: 90.0,
            hud: true,
        }
    }
}

/// What the HUD shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Hud {
    pub frame: Option<u64>,
    pub timecode: Option<String>,
    pub confidence: Option<f32>,
    pub tracking: Option<bool>,
    pub fps: Option<f32>,
}

/// Colours, RGB.
pub const LANDMARK_RGB: [u8; 3] = [255, 230, 0];
pub const CONTOUR_RGB: [u8; 3] = [0, 220, 90];
pub const MESH_RGB: [u8; 3] = [0, 170, 255];
pub const LOST_RGB: [u8; 3] = [255, 60, 40];
pub const HUD_RGB: [u8; 3] = [255, 255, 255];

/// Half-size of a landmark marker (a (2r+1)² square), pixels.
pub const LANDMARK_RADIUS: i32 = 2;

/// The contours of the 68 Multi-PIE landmarks: (first, last, closed).
const CONTOURS: [(usize, usize, bool); 9] = [
    (0, 16, false),
    (17, 21, false),
    (22, 26, false),
    (27, 30, false),
    (31, 35, false),
    (36, 41, true),
    (42, 47, true),
    (48, 59, true),
    (60, 67, true),
];

/// The vertices the overlay deforms, with their blendshape deltas (CSR).
struct Sparse {
    vertices: Vec<u32>,
    neutral: Vec<Vec3>,
    start: Vec<u32>,
    shape: Vec<u32>,
    delta: Vec<Vec3>,
}

impl Sparse {
    fn new(rig: &Rig, vertices: Vec<u32>) -> Self {
        let mut per: Vec<Vec<(u32, Vec3)>> = vec![Vec::new(); vertices.len()];
        for (j, b) in rig.blendshapes().iter().enumerate() {
            for (k, v) in vertices.iter().enumerate() {
                if let Ok(p) = b.indices.binary_search(v) {
                    per[k].push((j as u32, b.deltas[p]));
                }
            }
        }
        let mut start = vec![0u32];
        let (mut shape, mut delta) = (Vec::new(), Vec::new());
        for p in per {
            for (j, d) in p {
                shape.push(j);
                delta.push(d);
            }
            start.push(shape.len() as u32);
        }
        Sparse {
            neutral: vertices
                .iter()
                .map(|&v| rig.neutral()[v as usize])
                .collect(),
            vertices,
            start,
            shape,
            delta,
        }
    }

    fn deform(&self, weights: &[f32], out: &mut Vec<Vec3>) {
        out.clear();
        for k in 0..self.vertices.len() {
            let mut p = self.neutral[k];
            for i in self.start[k] as usize..self.start[k + 1] as usize {
                if let Some(w) = weights.get(self.shape[i] as usize) {
                    p += *w * self.delta[i];
                }
            }
            out.push(p);
        }
    }
}

/// The preview drawer for one rig and camera rig. Reuse it across frames.
pub struct Preview {
    rig: Rig,
    cameras: CameraRig,
    settings: PreviewSettings,
    /// Landmarks (first 68 entries of `sparse`, when the rig has them) and the wireframe's.
    sparse: Sparse,
    landmarks: usize,
    edges: Vec<[u32; 2]>,
    positions: Vec<Vec3>,
    projected: Vec<Option<Vec2>>,
    inset_px: Vec<Option<Vec2>>,
    inset: Option<Inset>,
    shaded: Vec<ViewRenderer>,
    mesh: DeformedMesh,
    shade: Vec<f32>,
    lighting: Lighting,
    render_settings: RenderSettings,
}

struct Inset {
    camera: Camera,
    view: ViewRenderer,
    gray: Vec<u8>,
}

impl Preview {
    pub fn new(rig: Rig, cameras: CameraRig, settings: PreviewSettings) -> Result<Self> {
        cameras.validate()?;
        let mut vertices: Vec<u32> = rig.landmarks().map(<[u32]>::to_vec).unwrap_or_default();
        let landmarks = vertices.len();
        let mut edges = Vec::new();
        if settings.draw == Draw::Mesh || landmarks == 0 {
            // Every 20th sample-region triangle: a sparse wireframe.
            let tris = rig.triangles();
            let mut index = std::collections::HashMap::new();
            for &t in rig.sample_triangles().iter().step_by(20) {
                let t = tris[t as usize];
                let mut k = [0u32; 3];
                for (slot, &v) in k.iter_mut().zip(&t) {
                    *slot = *index.entry(v).or_insert_with(|| {
                        vertices.push(v);
                        (vertices.len() - 1) as u32
                    });
                }
                edges.extend([[k[0], k[1]], [k[1], k[2]], [k[2], k[0]]]);
            }
        }
        let inset = (settings.inset_size > 0)
            .then(|| Self::inset_camera(&rig, &settings))
            .transpose()?;
        let n = vertices.len();
        Ok(Preview {
            sparse: Sparse::new(&rig, vertices),
            landmarks,
            edges,
            positions: Vec::with_capacity(n),
            projected: Vec::with_capacity(n),
            inset_px: Vec::with_capacity(n),
            inset,
            shaded: Vec::new(),
            mesh: DeformedMesh::default(),
            shade: Vec::new(),
            lighting: Lighting::load("studio")?,
            render_settings: RenderSettings {
                sensor: Sensor {
                    noise: 0.0,
                    blur: 0.0,
                    ..Sensor::default()
                },
                background: 0.0,
                ..RenderSettings::default()
            },
            rig,
            cameras,
            settings,
        })
    }

    /// A virtual camera looking at the face centre from `inset_yaw` about the head's +Y axis,
    /// framing the sample region.
    fn inset_camera(rig: &Rig, s: &PreviewSettings) -> Result<Inset> {
        if !(s.inset_yaw_deg.is_finite()) {
            return Err(Error::invalid("inset yaw", "must be finite"));
        }
        let size = s.inset_size.clamp(16, 4096);
        let c = rig.face_center();
        let (lo, hi) = rig.sample_region_bounds();
        let radius = ((hi - lo).length() * 0.5).max(1.0);
        let dir = Quat::from_rotation_y(s.inset_yaw_deg.to_radians()) * Vec3::Z;
        let dist = radius * 4.0;
        let pose = Pose::look_at(c + dir * dist, c, Vec3::NEG_Y)?;
        // The face's diameter fills 80 % of the inset.
        let f = 0.8 * size as f32 * dist / (2.0 * radius);
        Ok(Inset {
            camera: Camera {
                name: "inset".into(),
                intrinsics: Intrinsics::pinhole(size, size, f),
                pose,
            },
            view: ViewRenderer::new(),
            gray: vec![0; (size * size) as usize],
        })
    }

    pub fn cameras(&self) -> &CameraRig {
        &self.cameras
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The output size: the input's stacked layout.
    pub fn size(&self) -> (usize, usize) {
        let (w, h) = self.cameras.view_size();
        (w as usize, h as usize * self.cameras.len())
    }

    fn intrinsics(&self, cam: &Camera) -> Intrinsics {
        if self.settings.undistorted {
            cam.intrinsics.without_distortion()
        } else {
            cam.intrinsics
        }
    }

    /// The pixel (in its own view) of each landmark of `state` in camera `c`, `None` behind
    /// the camera. Empty when the rig has no landmarks.
    pub fn landmark_pixels(&mut self, state: &FaceState, c: usize) -> Vec<Option<Vec2>> {
        self.project(state, c);
        self.projected[..self.landmarks].to_vec()
    }

    fn project(&mut self, state: &FaceState, c: usize) {
        if c == 0 || self.positions.is_empty() {
            self.sparse.deform(&state.weights, &mut self.positions);
        }
        let cam = &self.cameras.cameras[c];
        let k = self.intrinsics(cam);
        let full = cam.pose.compose(&state.pose());
        self.projected.clear();
        self.projected
            .extend(self.positions.iter().map(|&p| k.project(full.apply(p))));
    }

    /// Draws one frame: `views` are the stacked GRAY8 views (`stride` bytes per row), `out`
    /// the 4-byte output (`out_stride` bytes per row). Without a state, only the views and the
    /// HUD are drawn.
    #[allow(clippy::too_many_arguments)]
    pub fn draw(
        &mut self,
        views: &[u8],
        stride: usize,
        state: Option<&FaceState>,
        hud: &Hud,
        order: PixelOrder,
        out: &mut [u8],
        out_stride: usize,
    ) -> Result<()> {
        let (w, h) = self.size();
        if views.len() < stride * (h - 1) + w || out.len() < out_stride * (h - 1) + 4 * w {
            return Err(Error::invalid(
                "preview frame",
                format!("buffers too small for {w}×{h}"),
            ));
        }
        gray_to_rgbx(views, stride, w, h, out, out_stride);
        let (vw, vh) = self.cameras.view_size();
        let (vw, vh) = (vw as usize, vh as usize);
        let lost = state.is_some() && hud.tracking == Some(false);
        if let Some(state) = state {
            if self.settings.draw == Draw::Shaded {
                self.draw_shaded(state, out, out_stride, order)?;
            }
            for c in 0..self.cameras.len() {
                self.project(state, c);
                let mut canvas = Canvas {
                    data: &mut out[c * vh * out_stride..],
                    stride: out_stride,
                    w: vw,
                    h: vh,
                    order,
                };
                for e in &self.edges {
                    if let (Some(a), Some(b)) =
                        (self.projected[e[0] as usize], self.projected[e[1] as usize])
                    {
                        canvas.line(a, b, MESH_RGB);
                    }
                }
                let colour = if lost { LOST_RGB } else { CONTOUR_RGB };
                draw_contours(&mut canvas, &self.projected, self.landmarks, colour);
                for p in self.projected[..self.landmarks].iter().flatten() {
                    canvas.dot(*p, LANDMARK_RADIUS, LANDMARK_RGB);
                }
            }
            if self.inset.is_some() {
                self.draw_inset(state, out, out_stride, order, vw);
            }
        }
        if self.settings.hud {
            let mut canvas = Canvas {
                data: out,
                stride: out_stride,
                w: vw,
                h: vh,
                order,
            };
            draw_hud(&mut canvas, hud);
        }
        Ok(())
    }

    fn draw_inset(
        &mut self,
        state: &FaceState,
        out: &mut [u8],
        out_stride: usize,
        order: PixelOrder,
        vw: usize,
    ) {
        let shaded = self.settings.draw == Draw::Shaded;
        let Some(inset) = self.inset.as_mut() else {
            return;
        };
        let size = inset.camera.intrinsics.width as usize;
        if shaded {
            // The mesh draw_shaded deformed for this frame, with the head at identity.
            let _ = state;
            shade_vertices(&self.mesh, Mat3::IDENTITY, &self.lighting, &mut self.shade);
            inset.view.render(
                &self.rig,
                &self.mesh,
                &Pose::IDENTITY,
                &self.shade,
                &inset.camera,
                &self.render_settings,
                0,
                &mut inset.gray,
            );
        } else {
            inset.gray.fill(0);
        }
        let x0 = vw.saturating_sub(size + 8);
        let y0 = 8;
        let (r, g, b) = match order {
            PixelOrder::Rgbx => (0, 1, 2),
            PixelOrder::Bgrx => (2, 1, 0),
        };
        for y in 0..size {
            let Some(row) = out.get_mut((y0 + y) * out_stride..) else {
                break;
            };
            for x in 0..size.min(vw - x0) {
                let v = inset.gray[y * size + x];
                // A dark blue backdrop where the rig is not.
                let (pr, pg, pb) = if v == 0 { (10, 20, 40) } else { (v, v, v) };
                let o = 4 * (x0 + x);
                row[o + r] = pr;
                row[o + g] = pg;
                row[o + b] = pb;
            }
        }
        let mut canvas = Canvas {
            data: &mut out[..],
            stride: out_stride,
            w: vw,
            h: y0 + size + 1,
            order,
        };
        let (a, b2) = (
            Vec2::new(x0 as f32 - 1.0, y0 as f32 - 1.0),
            Vec2::new((x0 + size) as f32, (y0 + size) as f32),
        );
        canvas.line(a, Vec2::new(b2.x, a.y), HUD_RGB);
        canvas.line(Vec2::new(b2.x, a.y), b2, HUD_RGB);
        canvas.line(b2, Vec2::new(a.x, b2.y), HUD_RGB);
        canvas.line(Vec2::new(a.x, b2.y), a, HUD_RGB);
        if !shaded {
            // The digital double as its landmark contours and wireframe, seen from the inset
            // camera (this frame's deformed vertices, head at identity).
            let k = inset.camera.intrinsics;
            let pose = inset.camera.pose;
            let off = Vec2::new(x0 as f32, y0 as f32);
            self.inset_px.clear();
            self.inset_px.extend(
                self.positions
                    .iter()
                    .map(|&p| k.project(pose.apply(p)).map(|q| q + off)),
            );
            let mut canvas = Canvas {
                data: &mut out[..],
                stride: out_stride,
                w: x0 + size,
                h: y0 + size,
                order,
            };
            for e in &self.edges {
                if let (Some(a), Some(b)) =
                    (self.inset_px[e[0] as usize], self.inset_px[e[1] as usize])
                {
                    canvas.line(a, b, MESH_RGB);
                }
            }
            draw_contours(&mut canvas, &self.inset_px, self.landmarks, CONTOUR_RGB);
            for p in self.inset_px[..self.landmarks].iter().flatten() {
                canvas.dot(*p, 1, LANDMARK_RGB);
            }
        }
    }

    fn draw_shaded(
        &mut self,
        state: &FaceState,
        out: &mut [u8],
        out_stride: usize,
        order: PixelOrder,
    ) -> Result<()> {
        self.rig.deform(&state.weights, &mut self.mesh);
        let head = state.pose();
        shade_vertices(&self.mesh, head.rotation, &self.lighting, &mut self.shade);
        let (vw, vh) = self.cameras.view_size();
        let (vw, vh) = (vw as usize, vh as usize);
        self.shaded
            .resize_with(self.cameras.len(), ViewRenderer::new);
        let cams: Vec<Camera> = self
            .cameras
            .cameras
            .iter()
            .map(|c| Camera {
                intrinsics: self.intrinsics(c),
                ..c.clone()
            })
            .collect();
        let (rig, mesh, shade, settings) =
            (&self.rig, &self.mesh, &self.shade, &self.render_settings);
        let mut scratch = vec![0u8; vw * vh];
        for (c, (view, cam)) in self.shaded.iter_mut().zip(&cams).enumerate() {
            view.render(rig, mesh, &head, shade, cam, settings, 0, &mut scratch);
            let depth = view.depth();
            let (r, g, b) = match order {
                PixelOrder::Rgbx => (0, 1, 2),
                PixelOrder::Bgrx => (2, 1, 0),
            };
            out[c * vh * out_stride..]
                .par_chunks_mut(out_stride)
                .take(vh)
                .enumerate()
                .for_each(|(y, row)| {
                    for x in 0..vw {
                        if depth[y * vw + x] > 0.0 {
                            let v = scratch[y * vw + x] as u16;
                            let o = 4 * x;
                            // Alpha 0.5, tinted toward the mesh colour.
                            row[o + r] = ((row[o + r] as u16 + v) / 2) as u8;
                            row[o + g] = ((row[o + g] as u16 + v) / 2) as u8;
                            row[o + b] = ((row[o + b] as u16 + (v / 2 + 127)) / 2) as u8;
                        }
                    }
                });
        }
        Ok(())
    }
}

/// The landmark contours, when the rig has the 68 landmarks.
fn draw_contours(canvas: &mut Canvas, px: &[Option<Vec2>], landmarks: usize, rgb: [u8; 3]) {
    if landmarks != 68 {
        return;
    }
    for (a, b, closed) in CONTOURS {
        for i in a..b {
            if let (Some(p), Some(q)) = (px[i], px[i + 1]) {
                canvas.line(p, q, rgb);
            }
        }
        if closed && let (Some(p), Some(q)) = (px[b], px[a]) {
            canvas.line(p, q, rgb);
        }
    }
}

/// GRAY8 → 4-byte grey with opaque alpha, rows in parallel.
fn gray_to_rgbx(src: &[u8], stride: usize, w: usize, h: usize, out: &mut [u8], out_stride: usize) {
    out.par_chunks_mut(out_stride)
        .take(h)
        .enumerate()
        .for_each(|(y, row)| {
            let s = &src[y * stride..y * stride + w];
            let px: &mut [u32] = bytemuck::cast_slice_mut(&mut row[..4 * w]);
            for (p, &g) in px.iter_mut().zip(s) {
                *p = (g as u32 * 0x0001_0101) | 0xff00_0000;
            }
        });
}

/// A view of the output to draw into.
struct Canvas<'a> {
    data: &'a mut [u8],
    stride: usize,
    w: usize,
    h: usize,
    order: PixelOrder,
}

impl Canvas<'_> {
    #[inline]
    fn put(&mut self, x: i32, y: i32, rgb: [u8; 3]) {
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= self.h {
            return;
        }
        let o = y as usize * self.stride + 4 * x as usize;
        if let Some(p) = self.data.get_mut(o..o + 3) {
            match self.order {
                PixelOrder::Rgbx => p.copy_from_slice(&rgb),
                PixelOrder::Bgrx => p.copy_from_slice(&[rgb[2], rgb[1], rgb[0]]),
            }
        }
    }

    fn dot(&mut self, p: Vec2, r: i32, rgb: [u8; 3]) {
        let (cx, cy) = (p.x.round() as i32, p.y.round() as i32);
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                self.put(x, y, rgb);
            }
        }
    }

    /// A 1-pixel line (DDA); skipped when it is absurdly long (a vertex behind the lens).
    fn line(&mut self, a: Vec2, b: Vec2, rgb: [u8; 3]) {
        let d = b - a;
        let n = d.x.abs().max(d.y.abs()).ceil();
        if !n.is_finite() || n > 4.0 * (self.w + self.h) as f32 {
            return;
        }
        let steps = n as i32;
        for i in 0..=steps {
            let p = if steps == 0 {
                a
            } else {
                a + d * (i as f32 / steps as f32)
            };
            self.put(p.x.round() as i32, p.y.round() as i32, rgb);
        }
    }

    fn text(&mut self, x: i32, y: i32, s: &str, scale: i32, rgb: [u8; 3]) {
        let mut cx = x;
        for ch in s.chars() {
            if let Some(g) = glyph(ch.to_ascii_uppercase()) {
                for (row, bits) in g.iter().enumerate() {
                    for col in 0..5 {
                        if bits & (0x10 >> col) != 0 {
                            for dy in 0..scale {
                                for dx in 0..scale {
                                    self.put(
                                        cx + col * scale + dx,
                                        y + row as i32 * scale + dy,
                                        rgb,
                                    );
                                }
                            }
                        }
                    }
                }
            }
            cx += 6 * scale;
        }
    }

    fn darken(&mut self, x0: usize, y0: usize, x1: usize, y1: usize) {
        for y in y0..y1.min(self.h) {
            for x in x0..x1.min(self.w) {
                let o = y * self.stride + 4 * x;
                if let Some(p) = self.data.get_mut(o..o + 3) {
                    for v in p {
                        *v /= 3;
                    }
                }
            }
        }
    }
}

fn draw_hud(c: &mut Canvas, hud: &Hud) {
    let scale = 2;
    let lines = [
        format!(
            "FRAME {}",
            hud.frame.map_or("-".to_string(), |f| f.to_string())
        ),
        format!("TC {}", hud.timecode.as_deref().unwrap_or("--:--:--:--")),
        format!(
            "CONF {}",
            hud.confidence
                .map_or("-".to_string(), |v| format!("{v:.2}"))
        ),
        match hud.tracking {
            Some(true) => "TRACKING".to_string(),
            Some(false) => "LOST".to_string(),
            None => "NO STATE".to_string(),
        },
        format!(
            "FPS {}",
            hud.fps.map_or("-".to_string(), |v| format!("{v:.1}"))
        ),
    ];
    let width = lines.iter().map(|l| l.len()).max().unwrap_or(0) * 6 * scale as usize + 12;
    c.darken(4, 4, 4 + width, 4 + lines.len() * 9 * scale as usize + 8);
    for (i, l) in lines.iter().enumerate() {
        let rgb = if i == 3 && hud.tracking != Some(true) {
            LOST_RGB
        } else {
            HUD_RGB
        };
        c.text(10, 10 + i as i32 * 9 * scale, l, scale, rgb);
    }
}

/// A 5×7 glyph: 7 rows, 5 bits each (bit 4 is the left column).
fn glyph(c: char) -> Option<[u8; 7]> {
    Some(match c {
        '0' => [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e],
        '1' => [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e],
        '2' => [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f],
        '3' => [0x1e, 0x01, 0x01, 0x0e, 0x01, 0x01, 0x1e],
        '4' => [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02],
        '5' => [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e],
        '6' => [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e],
        '7' => [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e],
        '9' => [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c],
        'A' => [0x0e, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11],
        'C' => [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e],
        'E' => [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x1f],
        'F' => [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x10],
        'G' => [0x0e, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0f],
        'I' => [0x0e, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1f],
        'M' => [0x11, 0x1b, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x11],
        'O' => [0x0e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e],
        'P' => [0x1e, 0x11, 0x11, 0x1e, 0x10, 0x10, 0x10],
        'R' => [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11],
        'S' => [0x0f, 0x10, 0x10, 0x0e, 0x01, 0x01, 0x1e],
        'T' => [0x1f, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        '-' => [0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00],
        ':' => [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x0c, 0x00],
        ';' => [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x04, 0x08],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c],
        '/' => [0x01, 0x02, 0x02, 0x04, 0x08, 0x08, 0x10],
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn landmarks_land_where_the_camera_projects_them_and_the_rest_is_the_view() {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
        let mut p = Preview::new(rig.clone(), cams.clone(), PreviewSettings::default()).unwrap();
        let (w, h) = p.size();
        let views: Vec<u8> = (0..w * h).map(|i| (i % 97) as u8).collect();
        let mut out = vec![0u8; 4 * w * h];
        let state = FaceState::neutral(rig.blendshape_count());
        let hud = Hud {
            tracking: Some(true),
            ..Default::default()
        };
        p.draw(
            &views,
            w,
            Some(&state),
            &hud,
            PixelOrder::Rgbx,
            &mut out,
            4 * w,
        )
        .unwrap();
        let (_, vh) = cams.view_size();
        let lm = rig.landmarks().unwrap();
        for c in 0..cams.len() {
            let px = p.landmark_pixels(&state, c);
            for (k, q) in px.iter().enumerate() {
                let q = q.unwrap();
                // Core's own camera projection of the neutral landmark vertex.
                let want = cams.cameras[c]
                    .project(rig.neutral()[lm[k] as usize])
                    .unwrap();
                assert!((q - want).length() < 1e-3);
                let (x, y) = (q.x.round() as usize, q.y.round() as usize + c * vh as usize);
                assert_eq!(out[4 * (y * w + x)..4 * (y * w + x) + 3], LANDMARK_RGB);
            }
        }
        // Far from the face and the HUD the output is the view in grey.
        let (x, y) = (w - 3, h - 3);
        let g = views[y * w + x];
        assert_eq!(out[4 * (y * w + x)..4 * (y * w + x) + 4], [g, g, g, 255]);
    }
}
