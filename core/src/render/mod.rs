//! A CPU renderer for synthetic training and test images (§5).
//!
//! Lambertian shading with per-vertex SH9 irradiance ([`light`]), mip-mapped albedo textures,
//! glTF `MASK` alpha, back-face culling, lens distortion and a sensor model ([`sensor`]).
//! Output is GRAY8, one view per camera, stacked top to bottom in camera order.
//!
//! A frame is rendered in three steps: deform the rig ([`crate::rig::Rig::deform`]), shade its
//! vertices once for all views ([`shade_vertices`]), then rasterise every view
//! ([`ViewRenderer::render`]; [`Renderer`] does the views in parallel with rayon).
//!
//! The head transform `head` is the rig transform T of the face state: a head point x is
//! seen at `E_c(R x + t)`. Lights live in rig space.

pub mod light;
pub mod occluder;
pub mod options;
mod raster;
pub mod sensor;

use glam::{Mat3, Vec3};
use rayon::prelude::*;

pub use light::{Environment, KeyLight, LIGHT_PRESETS, Lighting};
pub use occluder::{OccluderKind, OccluderShape};
pub use options::{Albedo, MotionBlur, Occluder, Specular};
pub use sensor::Sensor;

use crate::camera::{Camera, CameraRig, Pose};
use crate::rig::{DeformedMesh, Rig};
use raster::{Bounds, Raster, ScreenVert};

/// Everything about a render that is not the scene: the sensor, the background, and the
/// options of [`options`] (what real capture adds), every one off by default.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    pub sensor: Sensor,
    /// Linear radiance of empty pixels (a dim, flat background).
    pub background: f32,
    /// A specular lobe on the skin.
    pub specular: Option<Specular>,
    /// Subsurface-like softening of the irradiance, degrees (0: none).
    pub subsurface_deg: f32,
    /// Albedo gain and contrast (makeup, sweat).
    pub albedo: Option<Albedo>,
    /// An occluder in front of the face.
    pub occluder: Option<Occluder>,
    /// Defocus: radius of a uniform disc PSF, pixels (0: none).
    pub defocus_px: f32,
    pub motion_blur: Option<MotionBlur>,
    /// Relative light loss at the farthest image corner (0: none).
    pub vignetting: f32,
    /// Camera response `DN = 255 x^(1/γ)`; `None`: the sRGB curve.
    pub gamma: Option<f32>,
    /// Each view JPEG-compressed at this quality and decoded.
    pub jpeg_quality: Option<u8>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            sensor: Sensor::default(),
            background: 0.04,
            specular: None,
            subsurface_deg: 0.0,
            albedo: None,
            occluder: None,
            defocus_px: 0.0,
            motion_blur: None,
            vignetting: 0.0,
            gamma: None,
            jpeg_quality: None,
        }
    }
}

/// GGX specular radiance for unit normal `n`, view `v` and light `l` of irradiance `e`
/// (Schlick Fresnel, Smith–Schlick shadowing with k = α/2).
#[inline]
fn ggx(n: Vec3, v: Vec3, l: Vec3, e: f32, sp: &Specular) -> f32 {
    let nl = n.dot(l);
    let nv = n.dot(v);
    if nl <= 0.0 || nv <= 0.0 || e <= 0.0 {
        return 0.0;
    }
    let h = (l + v).normalize_or_zero();
    let nh = n.dot(h).max(0.0);
    let a = sp.roughness * sp.roughness;
    let a2 = a * a;
    let q = nh * nh * (a2 - 1.0) + 1.0;
    let d = a2 / (std::f32::consts::PI * q * q);
    let f = sp.f0 + (1.0 - sp.f0) * (1.0 - v.dot(h).clamp(0.0, 1.0)).powi(5);
    let k = a / 2.0;
    let g = (nl / (nl * (1.0 - k) + k)) * (nv / (nv * (1.0 - k) + k));
    // BRDF D F G / (4 nl nv) times the irradiance e nl
    e * d * f * g / (4.0 * nv)
}

/// Per-vertex irradiance of a deformed mesh under `lighting`, with the head rotated by
/// `head_rotation` (normals are rotated into rig space, where the lights are).
pub fn shade_vertices(
    mesh: &DeformedMesh,
    head_rotation: Mat3,
    lighting: &Lighting,
    out: &mut Vec<f32>,
) {
    out.resize(mesh.normals.len(), 0.0);
    // normals go head → rig (head_rotation), then rig → environment (inverse light rotation)
    let inv = Mat3::from_quat(lighting.rotation.inverse());
    out.par_chunks_mut(4096)
        .zip(mesh.normals.par_chunks(4096))
        .for_each(|(o, n)| {
            for (s, n) in o.iter_mut().zip(n) {
                *s = lighting.irradiance_with(inv, head_rotation * *n);
            }
        });
}

/// Scratch buffers for rendering one view; reuse it across frames (no allocation once sized).
#[derive(Default)]
pub struct ViewRenderer {
    width: usize,
    height: usize,
    raster: Raster,
    color: Vec<f32>,
    tmp: Vec<f32>,
    verts: Vec<ScreenVert>,
    /// Pixels touched by the previous render (the rest still holds the background).
    dirty: Option<Bounds>,
    background: f32,
    covered: Bounds,
    /// The options' buffers, untouched while they are off.
    extra: Extra,
}

/// Buffers of the render options ([`options`]).
#[derive(Default)]
struct Extra {
    /// Per-vertex specular radiance of this view.
    specular: Vec<f32>,
    /// The radiance through the image-space optics.
    optics: Vec<f32>,
    optics_tmp: Vec<f32>,
    disc_tmp: Vec<f64>,
    /// The response table of `gamma`, for the gamma it was made for.
    gamma: Option<(f32, Box<[f32; 4097]>)>,
    jpeg: Vec<u8>,
    /// The occluder of the last render, for the rig it was made for.
    occluder: Option<(String, Occluder, OccluderShape)>,
    capsules: Vec<occluder::ViewCapsule>,
    /// Last render: face pixels, and those the occluder hid.
    face_pixels: usize,
    occluded_pixels: usize,
}

impl ViewRenderer {
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare(&mut self, cam: &Camera, background: f32) {
        let (w, h) = (
            cam.intrinsics.width as usize,
            cam.intrinsics.height as usize,
        );
        if (w, h) != (self.width, self.height)
            || self.background != background
            || self.dirty.is_none()
        {
            self.width = w;
            self.height = h;
            self.raster.resize(w, h);
            self.color.clear();
            self.color.resize(w * h, background);
            self.background = background;
        } else if let Some(b) = self.dirty
            && !b.is_empty()
        {
            // Blur spreads a few pixels past the covered area: clear with a margin.
            let (x0, y0, x1, y1) = (
                b.x0.saturating_sub(8),
                b.y0.saturating_sub(8),
                (b.x1 + 8).min(w),
                (b.y1 + 8).min(h),
            );
            for y in y0..y1 {
                self.color[y * w + x0..y * w + x1].fill(background);
            }
            self.raster.clear(&Bounds { x0, y0, x1, y1 });
        }
        self.raster.setups.clear();
        self.dirty = Some(Bounds::EMPTY);
        self.covered = Bounds::EMPTY;
    }

    fn project(&mut self, mesh: &DeformedMesh, head: &Pose, cam: &Camera) {
        let full = cam.pose.compose(head);
        self.verts
            .resize(mesh.positions.len(), ScreenVert::default());
        let k = &cam.intrinsics;
        for (v, &p) in self.verts.iter_mut().zip(&mesh.positions) {
            let c = full.apply(p);
            *v = match k.project(c) {
                Some(px) => ScreenVert {
                    px,
                    iz: 1.0 / c.z,
                    cam: c,
                },
                None => ScreenVert {
                    px: glam::Vec2::ZERO,
                    iz: 0.0,
                    cam: c,
                },
            };
        }
    }

    fn visibility(&mut self, rig: &Rig) {
        let bounds = self.raster.visibility(rig, &self.verts);
        self.covered = bounds;
        self.dirty = Some(bounds);
    }

    /// Renders one view of the deformed `mesh` to GRAY8 `out` (`width × height` bytes).
    /// `shade` comes from [`shade_vertices`]; `seed` drives the sensor noise. The options
    /// that need the light (specular, occluders) see the flat environment here: give the
    /// frame's lighting with [`Self::render_lit`].
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        rig: &Rig,
        mesh: &DeformedMesh,
        head: &Pose,
        shade: &[f32],
        cam: &Camera,
        settings: &RenderSettings,
        seed: u64,
        out: &mut [u8],
    ) {
        self.render_lit(rig, mesh, head, shade, None, cam, settings, seed, out);
    }

    /// [`Self::render`] with the frame's `lighting`, which the specular lobe and the
    /// occluders are lit by.
    #[allow(clippy::too_many_arguments)]
    pub fn render_lit(
        &mut self,
        rig: &Rig,
        mesh: &DeformedMesh,
        head: &Pose,
        shade: &[f32],
        lighting: Option<&Lighting>,
        cam: &Camera,
        settings: &RenderSettings,
        seed: u64,
        out: &mut [u8],
    ) {
        self.prepare(cam, settings.background);
        self.project(mesh, head, cam);
        self.visibility(rig);
        if !self.covered.is_empty() {
            if settings.specular.is_some() || settings.albedo.is_some() {
                if let Some(sp) = &settings.specular {
                    self.specular(mesh, head, cam, lighting, sp);
                }
                let extras = raster::Extras {
                    specular: settings.specular.map(|_| self.extra.specular.as_slice()),
                    albedo: settings.albedo,
                };
                self.raster.shade_with(
                    rig,
                    &self.verts,
                    shade,
                    &extras,
                    &self.covered,
                    &mut self.color,
                );
            } else {
                self.raster
                    .shade(rig, &self.verts, shade, &self.covered, &mut self.color);
            }
        }
        if let Some(o) = settings.occluder {
            self.occlude(rig, head, cam, lighting, o);
        }
        let taps = sensor::gaussian_taps(settings.sensor.blur);
        if !self.covered.is_empty() {
            let b = self.covered;
            sensor::blur_region(
                &mut self.color,
                &mut self.tmp,
                self.width,
                self.height,
                (b.x0, b.y0, b.x1, b.y1),
                &taps,
            );
        }
        if settings.has_optics() {
            self.optics(cam, settings, taps.len() / 2 + 1);
        }
        self.encode(settings, seed, out);
        if let Some(q) = settings.jpeg_quality {
            self.jpeg(q, &mut out[..self.width * self.height]);
        }
    }

    /// Per-vertex specular radiance of this view into `extra.specular`.
    fn specular(
        &mut self,
        mesh: &DeformedMesh,
        head: &Pose,
        cam: &Camera,
        lighting: Option<&Lighting>,
        sp: &Specular,
    ) {
        let lights = lighting
            .map(Lighting::specular_lights)
            .unwrap_or([(Vec3::Y, 0.0); 2]);
        // the environment's radiance, blurred by the lobe: SH band l × exp(−l(l+1)α²/2)
        let a = sp.roughness * sp.roughness;
        let g = |l: f32| (-l * (l + 1.0) * a * a / 2.0).exp();
        let env = lighting.map(|l| {
            let mut c = l.environment.sh;
            for (i, v) in c.iter_mut().enumerate() {
                *v *= l.intensity
                    * [
                        1.0,
                        g(1.0),
                        g(1.0),
                        g(1.0),
                        g(2.0),
                        g(2.0),
                        g(2.0),
                        g(2.0),
                        g(2.0),
                    ][i];
            }
            (Mat3::from_quat(l.rotation.inverse()), c)
        });
        let eye = cam.center();
        let spec = &mut self.extra.specular;
        spec.resize(mesh.positions.len(), 0.0);
        for ((o, &p), &n) in spec.iter_mut().zip(&mesh.positions).zip(&mesh.normals) {
            let p = head.apply(p);
            let n = (head.rotation * n).normalize_or_zero();
            let v = (eye - p).normalize_or_zero();
            let direct: f32 = lights.iter().map(|&(l, e)| ggx(n, v, l, e, sp)).sum();
            let reflected = match &env {
                Some((inv, c)) => {
                    let nv = n.dot(v);
                    if nv > 0.0 {
                        let r = *inv * (2.0 * nv * n - v);
                        let y = light::sh9_basis(r);
                        let radiance: f32 = (0..9).map(|i| c[i] * y[i]).sum();
                        let f = sp.f0 + (1.0 - sp.f0) * (1.0 - nv).powi(5);
                        f * radiance.max(0.0)
                    } else {
                        0.0
                    }
                }
                None => 0.0,
            };
            *o = direct + reflected;
        }
    }

    /// Draws the occluder over the shaded view and grows the covered bounds by it.
    fn occlude(
        &mut self,
        rig: &Rig,
        head: &Pose,
        cam: &Camera,
        lighting: Option<&Lighting>,
        o: Occluder,
    ) {
        let fresh = match &self.extra.occluder {
            Some((name, occ, _)) => name != rig.name() || *occ != o,
            None => true,
        };
        if fresh {
            let shape = OccluderShape::new(rig, o.kind, o.scale);
            self.extra.occluder = Some((rig.name().to_string(), o, shape));
        }
        let Some((_, _, shape)) = &self.extra.occluder else {
            return;
        };
        occluder::view_capsules(shape, head, cam, &mut self.extra.capsules);
        let flat = Lighting::new(Environment {
            name: String::new(),
            sh: [
                1.0 / (std::f32::consts::PI * 0.282_095),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        });
        let light = lighting.unwrap_or(&flat);
        let inv = Mat3::from_quat(light.rotation.inverse());
        let (drawn, hidden) = occluder::draw(
            &self.extra.capsules,
            cam,
            &self.raster.depth,
            &mut self.color,
            &|n| light.irradiance_with(inv, n),
        );
        let b = self.covered;
        self.extra.face_pixels = if b.is_empty() {
            0
        } else {
            (b.y0..b.y1)
                .map(|y| {
                    self.raster.depth[y * self.width + b.x0..y * self.width + b.x1]
                        .iter()
                        .filter(|&&d| d > 0.0)
                        .count()
                })
                .sum()
        };
        self.extra.occluded_pixels = hidden;
        if let Some((x0, y0, x1, y1)) = drawn {
            self.covered.add(x0, y0, x1, y1);
            self.dirty = Some(self.covered);
        }
    }

    /// Defocus, motion blur and vignetting of the radiance into `extra.optics`.
    fn optics(&mut self, cam: &Camera, settings: &RenderSettings, margin: usize) {
        let (w, h) = (self.width, self.height);
        let e = &mut self.extra;
        e.optics.clear();
        e.optics.extend_from_slice(&self.color);
        let b = self.covered;
        if !b.is_empty() {
            let mut rect = (
                b.x0.saturating_sub(margin),
                b.y0.saturating_sub(margin),
                (b.x1 + margin).min(w),
                (b.y1 + margin).min(h),
            );
            if settings.defocus_px > 0.0 {
                sensor::disc_blur(
                    &mut e.optics,
                    &mut e.disc_tmp,
                    w,
                    h,
                    rect,
                    settings.defocus_px,
                );
                let r = settings.defocus_px as usize;
                rect = (
                    rect.0.saturating_sub(r),
                    rect.1.saturating_sub(r),
                    (rect.2 + r).min(w),
                    (rect.3 + r).min(h),
                );
            }
            if let Some(m) = settings.motion_blur {
                sensor::motion_blur(
                    &mut e.optics,
                    &mut e.optics_tmp,
                    w,
                    h,
                    rect,
                    m.length_px,
                    m.angle_deg.to_radians(),
                );
            }
        }
        if settings.vignetting > 0.0 {
            let k = &cam.intrinsics;
            sensor::vignette(&mut e.optics, w, h, k.cx, k.cy, settings.vignetting);
        }
    }

    /// Sensor encoding; outside the blurred covered area the radiance is the background
    /// (unless the optics ran: then every pixel is encoded from their radiance).
    fn encode(&mut self, settings: &RenderSettings, seed: u64, out: &mut [u8]) {
        let r = sensor::gaussian_taps(settings.sensor.blur).len() / 2 + 1;
        let b = self.covered;
        let region = if settings.has_optics() {
            None
        } else if b.is_empty() {
            Some((0, 0, 0, 0, self.width, settings.background))
        } else {
            let (x0, y0) = (b.x0.saturating_sub(r), b.y0.saturating_sub(r));
            let (x1, y1) = ((b.x1 + r).min(self.width), (b.y1 + r).min(self.height));
            Some((x0, y0, x1, y1, self.width, settings.background))
        };
        let radiance = if settings.has_optics() {
            &self.extra.optics
        } else {
            &self.color
        };
        let out = &mut out[..self.width * self.height];
        match settings.gamma {
            None => settings.sensor.encode_region(radiance, region, seed, out),
            Some(g) => {
                if self.extra.gamma.as_ref().is_none_or(|(v, _)| *v != g) {
                    self.extra.gamma = Some((g, sensor::gamma_table(g)));
                }
                if let Some((_, t)) = &self.extra.gamma {
                    settings
                        .sensor
                        .encode_region_with(t, radiance, region, seed, out);
                }
            }
        }
    }

    /// JPEG round trip of the encoded view. An encoder error (which a GRAY8 view of a valid
    /// size cannot cause) leaves the view uncompressed.
    fn jpeg(&mut self, quality: u8, view: &mut [u8]) {
        let (w, h) = (self.width, self.height);
        if sensor::jpeg_compress(view, w, h, quality, &mut self.extra.jpeg).is_ok() {
            let _ = sensor::jpeg_decompress(&self.extra.jpeg, view);
        }
    }

    /// Of the last render with an occluder: the face pixels (where the mesh is seen, before
    /// the occluder) and how many of them the occluder hid.
    pub fn occlusion(&self) -> (usize, usize) {
        (self.extra.face_pixels, self.extra.occluded_pixels)
    }

    /// Renders depth only (1/z per pixel, 0 where empty), for visibility.
    pub fn render_depth(&mut self, rig: &Rig, mesh: &DeformedMesh, head: &Pose, cam: &Camera) {
        self.prepare(cam, self.background);
        self.project(mesh, head, cam);
        self.visibility(rig);
    }

    /// The depth buffer of the last render: 1/z (mm⁻¹) per pixel, 0 where empty.
    pub fn depth(&self) -> &[f32] {
        &self.raster.depth
    }

    /// Linear radiance of the last shaded render, before the sensor.
    pub fn radiance(&self) -> &[f32] {
        &self.color
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

/// Renders every view of a camera rig into a stacked GRAY8 frame, views in parallel.
#[derive(Default)]
pub struct Renderer {
    views: Vec<ViewRenderer>,
    shade: Vec<f32>,
}

impl Renderer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders all views into `out` (`views × width × height` bytes, stacked top to bottom).
    /// View `c` uses noise seed `seed + c`.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        rig: &Rig,
        mesh: &DeformedMesh,
        head: &Pose,
        cameras: &CameraRig,
        lighting: &Lighting,
        settings: &RenderSettings,
        seed: u64,
        out: &mut [u8],
    ) {
        if settings.subsurface_deg > 0.0 {
            let soft = lighting.softened(settings.subsurface_deg.to_radians());
            shade_vertices(mesh, head.rotation, &soft, &mut self.shade);
        } else {
            shade_vertices(mesh, head.rotation, lighting, &mut self.shade);
        }
        let (w, h) = cameras.view_size();
        let n = (w * h) as usize;
        self.views.resize_with(cameras.len(), ViewRenderer::new);
        let shade = &self.shade;
        self.views
            .par_iter_mut()
            .zip(out.par_chunks_mut(n))
            .zip(cameras.cameras.par_iter())
            .enumerate()
            .for_each(|(c, ((view, out), cam))| {
                view.render_lit(
                    rig,
                    mesh,
                    head,
                    shade,
                    Some(lighting),
                    cam,
                    settings,
                    seed.wrapping_add(c as u64),
                    out,
                );
            });
    }

    /// The per-view renderers of the last frame (depth buffers for visibility).
    pub fn views(&self) -> &[ViewRenderer] {
        &self.views
    }
}

/// Per-point visibility and foreshortening in one camera (§4.1.1).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointVisibility {
    pub visible: Vec<bool>,
    /// Cosine between the surface normal and the reversed viewing ray; 0 where not visible.
    pub foreshortening: Vec<f32>,
}

/// Visibility of head-space points (with normals) in `cam`, against the depth buffer of a
/// view rendered with the same `head` transform. A point is visible when it faces the
/// camera, projects at least 2 px inside the image, and is no more than
/// `1 mm + 0.5 %` of its depth behind the rendered surface there.
pub fn point_visibility(
    points: &[Vec3],
    normals: &[Vec3],
    head: &Pose,
    cam: &Camera,
    view: &ViewRenderer,
) -> PointVisibility {
    let full = cam.pose.compose(head);
    let (w, h) = view.size();
    let k = &cam.intrinsics;
    let mut out = PointVisibility {
        visible: vec![false; points.len()],
        foreshortening: vec![0.0; points.len()],
    };
    for (i, (&p, &n)) in points.iter().zip(normals).enumerate() {
        let c = full.apply(p);
        let nc = full.rotation * n;
        let cos = nc.dot(-c.normalize_or_zero());
        if cos <= 0.0 {
            continue;
        }
        let Some(px) = k.project(c) else { continue };
        if px.x < 2.0 || px.y < 2.0 || px.x > w as f32 - 3.0 || px.y > h as f32 - 3.0 {
            continue;
        }
        let (x, y) = ((px.x + 0.5) as usize, (px.y + 0.5) as usize);
        // nearest rendered surface in a 3×3 neighbourhood (edges of thin parts)
        let mut zmin = f32::INFINITY;
        for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
            for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                let d = view.depth()[yy * w + xx];
                if d > 0.0 {
                    zmin = zmin.min(1.0 / d);
                }
            }
        }
        if c.z <= zmin + 1.0 + 0.005 * c.z {
            out.visible[i] = true;
            out.foreshortening[i] = cos;
        }
    }
    out
}

/// Visibility of every vertex of `mesh` in every camera, from a depth-only render of each.
pub fn vertex_visibility(
    rig: &Rig,
    mesh: &DeformedMesh,
    head: &Pose,
    cameras: &CameraRig,
) -> Vec<PointVisibility> {
    cameras
        .cameras
        .par_iter()
        .map(|cam| {
            let mut view = ViewRenderer::new();
            view.render_depth(rig, mesh, head, cam);
            point_visibility(&mesh.positions, &mesh.normals, head, cam, &view)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::rig::{Blendshape, Material, Primitive, RigParts, SampleRegionSource};
    use glam::Vec2;

    /// A square facing +Z at z = 0, 100 mm wide, with two triangles.
    fn square() -> Rig {
        let positions = vec![
            Vec3::new(-50.0, -50.0, 0.0),
            Vec3::new(50.0, -50.0, 0.0),
            Vec3::new(50.0, 50.0, 0.0),
            Vec3::new(-50.0, 50.0, 0.0),
        ];
        Rig::from_parts(RigParts {
            name: "square".into(),
            uvs: vec![
                Vec2::new(0.0, 1.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(0.0, 0.0),
            ],
            positions,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            primitives: vec![Primitive {
                name: "p".into(),
                first_triangle: 0,
                triangle_count: 2,
                material: 0,
            }],
            materials: vec![Material::plain("m", [0.5; 3])],
            blendshapes: vec![Blendshape::from_dense("b", &[Vec3::ZERO; 4])],
            sample_region: vec![0, 1, 2, 3],
            sample_region_source: SampleRegionSource::BuiltIn,
            landmarks: None,
        })
        .unwrap()
    }

    fn front_camera(dist: f32) -> Camera {
        Camera {
            name: "c".into(),
            intrinsics: Intrinsics::pinhole(200, 200, 200.0),
            pose: Pose::look_at(Vec3::new(0.0, 0.0, dist), Vec3::ZERO, Vec3::NEG_Y).unwrap(),
        }
    }

    #[test]
    fn square_covers_the_projected_area_and_is_culled_from_behind() {
        let rig = square();
        let mesh = rig.deformed(&[]);
        let light = Lighting::load("flat").unwrap();
        let settings = RenderSettings {
            sensor: Sensor {
                exposure: 1.0,
                gain: 1.0,
                noise: 0.0,
                blur: 0.0,
            },
            background: 0.0,
            ..RenderSettings::default()
        };
        let mut r = Renderer::new();
        let rig_cams = CameraRig {
            name: "t".into(),
            cameras: vec![front_camera(200.0)],
        };
        let mut out = vec![0u8; 200 * 200];
        r.render(
            &rig,
            &mesh,
            &Pose::IDENTITY,
            &rig_cams,
            &light,
            &settings,
            0,
            &mut out,
        );
        // 100 mm at 200 mm with f = 200 px → 100 px square
        let lit = out.iter().filter(|&&v| v > 0).count();
        assert!((lit as i32 - 100 * 100).abs() < 500, "lit {lit}");
        // albedo 0.5 × irradiance 1 → linear 0.5 → sRGB ≈ 188
        assert!(
            (out[100 * 200 + 100] as i32 - 188).abs() <= 2,
            "{}",
            out[100 * 200 + 100]
        );
        // seen from behind, a single-sided square is culled
        let back = CameraRig {
            name: "t".into(),
            cameras: vec![Camera {
                pose: Pose::look_at(Vec3::new(0.0, 0.0, -200.0), Vec3::ZERO, Vec3::NEG_Y).unwrap(),
                ..front_camera(200.0)
            }],
        };
        r.render(
            &rig,
            &mesh,
            &Pose::IDENTITY,
            &back,
            &light,
            &settings,
            0,
            &mut out,
        );
        assert!(out.iter().all(|&v| v == 0));
    }

    #[test]
    fn visibility_and_foreshortening() {
        let rig = square();
        let mesh = rig.deformed(&[]);
        let cams = CameraRig {
            name: "t".into(),
            cameras: vec![front_camera(200.0)],
        };
        let pts = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -10.0),
            Vec3::new(40.0, 0.0, 0.0),
        ];
        let normals = vec![Vec3::Z; 3];
        let mut view = ViewRenderer::new();
        view.render_depth(&rig, &mesh, &Pose::IDENTITY, &cams.cameras[0]);
        let v = point_visibility(&pts, &normals, &Pose::IDENTITY, &cams.cameras[0], &view);
        assert_eq!(v.visible, vec![true, false, true]);
        assert!((v.foreshortening[0] - 1.0).abs() < 1e-5);
        let expect = 200.0 / (200.0f32 * 200.0 + 40.0 * 40.0).sqrt();
        assert!((v.foreshortening[2] - expect).abs() < 1e-4);
    }
}
