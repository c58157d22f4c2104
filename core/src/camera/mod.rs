//! Cameras: pinhole intrinsics with Brown–Conrady distortion, rig→camera extrinsics, camera
//! rigs, presets and calibration files.
//!
//! Conventions:
//! - Camera space is OpenCV's: x right, y down, z forward (into the scene), mm.
//! - Pixel coordinates are OpenCV's: the centre of pixel (i, j) is at (i, j); the image spans
//!   [−0.5, w − 0.5] × [−0.5, h − 0.5].
//! - Distortion is OpenCV's five-coefficient model [k1, k2, p1, p2, k3], applied to normalised
//!   coordinates (x, y) = (X/Z, Y/Z): radial 1 + k1 r² + k2 r⁴ + k3 r⁶ and tangential p1, p2.
//! - A camera's pose `E_c` maps rig space to camera space: `X_c = R x + t` (mm). With the rig
//!   transform T = (r, t) of the face state, a head point x is imaged at
//!   `P_c(E_c(R(r) x + t))`.

mod calib;
mod presets;

use glam::{Mat3, Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

pub use calib::{OpenCvCamera, load_intrinsics, parse_opencv, to_opencv_yaml};
pub use presets::PRESETS;

use crate::{Error, Result};

/// Pinhole intrinsics with OpenCV Brown–Conrady distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal lengths, pixels.
    pub fx: f32,
    pub fy: f32,
    /// Principal point, pixels (OpenCV convention).
    pub cx: f32,
    pub cy: f32,
    /// [k1, k2, p1, p2, k3].
    #[serde(default)]
    pub distortion: [f32; 5],
}

impl Intrinsics {
    /// A distortion-free camera with the given horizontal focal length, square pixels and the
    /// principal point at the image centre.
    pub fn pinhole(width: u32, height: u32, f: f32) -> Self {
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx: (width as f32 - 1.0) * 0.5,
            cy: (height as f32 - 1.0) * 0.5,
            distortion: [0.0; 5],
        }
    }

    /// The largest side of a view, pixels.
    pub const MAX_SIDE: u32 = 8192;
    /// The most pixels in a view (4096 × 4096; a 4K or 5K cinema camera fits). Frames, renders
    /// and training sets are allocated from the view size, so it is capped.
    pub const MAX_PIXELS: u64 = 1 << 24;
    /// Focal lengths, principal points and distortion coefficients must be this small.
    const MAX_PARAMETER: f32 = 1.0e6;

    /// Checks that the numbers describe a usable camera.
    pub fn validate(&self, what: &str) -> Result<()> {
        let err = |m: String| Err(Error::camera(what, m));
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 || w > Self::MAX_SIDE || h > Self::MAX_SIDE {
            return err(format!(
                "image size {w}×{h} must be between 1 and {} pixels on a side",
                Self::MAX_SIDE
            ));
        }
        if u64::from(w) * u64::from(h) > Self::MAX_PIXELS {
            return err(format!(
                "image size {w}×{h} has more than the {} pixels a view may have",
                Self::MAX_PIXELS
            ));
        }
        let bounded = |v: f32| v.is_finite() && v.abs() <= Self::MAX_PARAMETER;
        if !(bounded(self.fx) && bounded(self.fy) && self.fx > 0.0 && self.fy > 0.0) {
            return err(format!(
                "focal lengths fx, fy must be positive and at most {} pixels",
                Self::MAX_PARAMETER
            ));
        }
        if !(bounded(self.cx) && bounded(self.cy)) {
            return err("principal point is not finite or implausibly far out".into());
        }
        if !self.distortion.iter().all(|&d| bounded(d)) {
            return err("distortion coefficients are not finite or implausibly large".into());
        }
        Ok(())
    }

    /// True when any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// The same camera without distortion (its pinhole model).
    pub fn without_distortion(&self) -> Self {
        Intrinsics {
            distortion: [0.0; 5],
            ..*self
        }
    }

    /// Applies distortion to normalised coordinates.
    #[inline]
    pub fn distort_normalized(&self, p: Vec2) -> Vec2 {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vec2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of [`Self::distort_normalized`] at `p`, as columns (∂/∂x, ∂/∂y).
    fn distort_jacobian(&self, p: Vec2) -> (Vec2, Vec2) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // d radial / d r2
        let dxdx = radial + x * dradial * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
        let dxdy = x * dradial * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
        let dydx = y * dradial * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
        let dydy = radial + y * dradial * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
        (Vec2::new(dxdx, dydx), Vec2::new(dxdy, dydy))
    }

    /// Inverts [`Self::distort_normalized`] by Newton iteration (at most 20 steps; stops at
    /// 1e-7 in normalised units, far below 0.001 px for any real lens).
    pub fn undistort_normalized(&self, d: Vec2) -> Vec2 {
        if !self.has_distortion() {
            return d;
        }
        let mut p = d;
        for _ in 0..20 {
            let f = self.distort_normalized(p) - d;
            if f.length_squared() < 1e-14 {
                break;
            }
            let (c0, c1) = self.distort_jacobian(p);
            let det = c0.x * c1.y - c1.x * c0.y;
            if det.abs() < 1e-12 {
                break;
            }
            let step = Vec2::new(c1.y * f.x - c1.x * f.y, -c0.y * f.x + c0.x * f.y) / det;
            p -= step;
        }
        p
    }

    /// Normalised coordinates → pixel (no distortion applied).
    #[inline]
    pub fn to_pixel(&self, n: Vec2) -> Vec2 {
        Vec2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy)
    }

    /// Pixel → normalised coordinates (no distortion removed).
    #[inline]
    pub fn from_pixel(&self, px: Vec2) -> Vec2 {
        Vec2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy)
    }

    /// Projects a camera-space point (mm) to a distorted pixel. `None` behind or on the
    /// camera plane.
    #[inline]
    pub fn project(&self, pc: Vec3) -> Option<Vec2> {
        if pc.z <= 1e-3 {
            return None;
        }
        let n = Vec2::new(pc.x / pc.z, pc.y / pc.z);
        Some(self.to_pixel(self.distort_normalized(n)))
    }

    /// Distorted pixel → undistorted normalised coordinates (the ray direction (x, y, 1)).
    pub fn unproject(&self, px: Vec2) -> Vec2 {
        self.undistort_normalized(self.from_pixel(px))
    }

    /// Distorted pixel → the pixel where an ideal pinhole camera with the same K sees it.
    pub fn undistort_pixel(&self, px: Vec2) -> Vec2 {
        self.to_pixel(self.unproject(px))
    }

    /// True when the pixel lies inside the image.
    #[inline]
    pub fn contains(&self, px: Vec2) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < self.width as f32 - 0.5
            && px.y < self.height as f32 - 0.5
    }
}

/// A rigid transform `x ↦ R x + t` (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub rotation: Mat3,
    pub translation: Vec3,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };

    pub fn new(rotation: Mat3, translation: Vec3) -> Self {
        Pose {
            rotation,
            translation,
        }
    }

    pub fn from_quat(q: Quat, translation: Vec3) -> Self {
        Pose {
            rotation: Mat3::from_quat(q),
            translation,
        }
    }

    #[inline]
    pub fn apply(&self, x: Vec3) -> Vec3 {
        self.rotation * x + self.translation
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// A camera pose (rig→camera) for a camera at `eye` (rig space, mm) looking at `target`,
    /// with image "down" as close to `down` as possible.
    pub fn look_at(eye: Vec3, target: Vec3, down: Vec3) -> Result<Pose> {
        let z = (target - eye).normalize_or_zero();
        let x = down.cross(z).normalize_or_zero();
        if z == Vec3::ZERO || x == Vec3::ZERO {
            return Err(Error::camera(
                "look-at",
                "eye, target and down direction are degenerate",
            ));
        }
        let y = z.cross(x);
        let rotation = Mat3::from_cols(x, y, z).transpose();
        Ok(Pose {
            rotation,
            translation: -(rotation * eye),
        })
    }

    /// The camera centre in rig space, for a rig→camera pose.
    pub fn center(&self) -> Vec3 {
        self.inverse().translation
    }

    /// Checks for a proper rotation (orthonormal, det +1, within 1e-3).
    pub fn validate(&self, what: &str) -> Result<()> {
        let r = self.rotation;
        let rtr = r.transpose() * r;
        let off = (rtr - Mat3::IDENTITY)
            .to_cols_array()
            .iter()
            .map(|v| v.abs())
            .fold(0.0, f32::max);
        if !r.is_finite() || !self.translation.is_finite() {
            return Err(Error::camera(what, "pose is not finite"));
        }
        if self.translation.abs().max_element() > crate::limits::MAX_COORD_MM {
            return Err(Error::camera(
                what,
                format!(
                    "pose translation {:?} mm is implausibly far (beyond ±{} mm)",
                    self.translation.to_array(),
                    crate::limits::MAX_COORD_MM
                ),
            ));
        }
        if off > 1e-3 || (r.determinant() - 1.0).abs() > 1e-3 {
            return Err(Error::camera(
                what,
                "pose rotation is not a proper rotation matrix (orthonormal, determinant +1)",
            ));
        }
        Ok(())
    }
}

/// JSON form of a pose: rows of the rig→camera rotation matrix and the translation in mm.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct PoseJson {
    /// Row-major 3×3 rotation, rig → camera.
    rotation: [[f32; 3]; 3],
    translation_mm: [f32; 3],
}

impl Serialize for Pose {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let r = self.rotation.transpose().to_cols_array_2d(); // rows
        PoseJson {
            rotation: r,
            translation_mm: self.translation.to_array(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Pose {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let j = PoseJson::deserialize(d)?;
        Ok(Pose {
            rotation: Mat3::from_cols_array_2d(&j.rotation).transpose(),
            translation: Vec3::from_array(j.translation_mm),
        })
    }
}

/// One calibrated camera of a rig. In JSON its intrinsic fields sit beside `name` and
/// `pose`: `{"name", "width", "height", "fx", "fy", "cx", "cy", "distortion", "pose"}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "CameraFields", into = "CameraFields")]
pub struct Camera {
    pub name: String,
    pub intrinsics: Intrinsics,
    /// Rig → camera transform E_c.
    pub pose: Pose,
}

/// The serialised form of a [`Camera`] (flat fields, so binary formats work too).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct CameraFields {
    name: String,
    width: u32,
    height: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    #[serde(default)]
    distortion: [f32; 5],
    pose: Pose,
}

impl From<CameraFields> for Camera {
    fn from(c: CameraFields) -> Self {
        Camera {
            name: c.name,
            intrinsics: Intrinsics {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: c.distortion,
            },
            pose: c.pose,
        }
    }
}

impl From<Camera> for CameraFields {
    fn from(c: Camera) -> Self {
        let k = c.intrinsics;
        CameraFields {
            name: c.name,
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            distortion: k.distortion,
            pose: c.pose,
        }
    }
}

impl Camera {
    /// Projects a rig-space point to a distorted pixel of this camera.
    #[inline]
    pub fn project(&self, x: Vec3) -> Option<Vec2> {
        self.intrinsics.project(self.pose.apply(x))
    }

    /// The camera centre in rig space, mm.
    pub fn center(&self) -> Vec3 {
        self.pose.center()
    }
}

/// A set of calibrated cameras. Their frames are stacked top to bottom in this order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraRig {
    pub name: String,
    pub cameras: Vec<Camera>,
}

impl CameraRig {
    /// Checks every camera; all views must have the same size (they are stacked).
    /// The most cameras in a rig.
    pub const MAX_CAMERAS: usize = 16;

    pub fn validate(&self) -> Result<()> {
        if self.cameras.is_empty() {
            return Err(Error::camera(&self.name, "has no cameras"));
        }
        if self.cameras.len() > Self::MAX_CAMERAS {
            return Err(Error::camera(
                &self.name,
                format!(
                    "has {} cameras; at most {} are supported",
                    self.cameras.len(),
                    Self::MAX_CAMERAS
                ),
            ));
        }
        let first = &self.cameras[0].intrinsics;
        for c in &self.cameras {
            let what = format!("{} camera {:?}", self.name, c.name);
            c.intrinsics.validate(&what)?;
            c.pose.validate(&what)?;
            if (c.intrinsics.width, c.intrinsics.height) != (first.width, first.height) {
                return Err(Error::camera(
                    &what,
                    format!(
                        "is {}×{} but the first camera is {}×{}; every view of a rig must have the same size",
                        c.intrinsics.width, c.intrinsics.height, first.width, first.height
                    ),
                ));
            }
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.cameras.len()
    }
    pub fn is_empty(&self) -> bool {
        self.cameras.is_empty()
    }
    /// Size of one view, pixels.
    pub fn view_size(&self) -> (u32, u32) {
        self.cameras
            .first()
            .map(|c| (c.intrinsics.width, c.intrinsics.height))
            .unwrap_or((0, 0))
    }

    /// The rig's depth axis in rig space: the mean viewing direction of its cameras, pointing
    /// away from the cameras (unit vector). For the helmet presets this is −Z. When the
    /// cameras face each other (the ±90° oblique rig) the mean vanishes and the axis is −Z,
    /// the viewing direction of a frontal camera.
    pub fn depth_axis(&self) -> Vec3 {
        let s: Vec3 = self
            .cameras
            .iter()
            .map(|c| c.pose.rotation.transpose() * Vec3::Z)
            .sum();
        if s.length() < 0.1 * self.cameras.len().max(1) as f32 {
            Vec3::NEG_Z
        } else {
            s.normalize()
        }
    }

    /// Parses camera-rig JSON. A camera may give `"calibration": "file"` (an OpenCV
    /// FileStorage file, resolved relative to `base_dir`) instead of its intrinsic fields.
    pub fn from_json(text: &str, what: &str, base_dir: Option<&std::path::Path>) -> Result<Self> {
        calib::rig_from_json(text, what, base_dir)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Loads a camera rig: a preset name, a camera-rig JSON file, or one or more OpenCV
    /// FileStorage files (YAML or JSON) separated by commas, each with a pose.
    /// `face_center` (rig space, mm) is where presets aim; see [`crate::rig::Rig::face_center`].
    pub fn load(spec: &str, face_center: Vec3) -> Result<Self> {
        if let Some(p) = presets::preset(spec, face_center) {
            return p;
        }
        calib::load_rig_file(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Intrinsics {
        Intrinsics {
            width: 1280,
            height: 720,
            fx: 560.0,
            fy: 560.0,
            cx: 639.5,
            cy: 359.5,
            distortion: [-0.08, 0.02, 0.0005, -0.0004, 0.001],
        }
    }

    #[test]
    fn project_then_undistort_round_trip() {
        let k = cam();
        let mut worst = 0.0f32;
        for j in 0..=20 {
            for i in 0..=20 {
                let px = Vec2::new(i as f32 / 20.0 * 1279.0, j as f32 / 20.0 * 719.0);
                // pixel -> ray -> 3D point at 200 mm -> project: back to the same pixel
                let n = k.unproject(px);
                let p = Vec3::new(n.x, n.y, 1.0) * 200.0;
                let back = k.project(p).unwrap();
                worst = worst.max((back - px).length());
            }
        }
        assert!(worst < 0.01, "round trip error {worst} px");
    }

    #[test]
    fn newton_matches_forward_model() {
        let k = cam();
        let n = Vec2::new(0.7, -0.45);
        let d = k.distort_normalized(n);
        assert!((k.undistort_normalized(d) - n).length() < 1e-5);
        // no distortion is the identity
        let p = k.without_distortion();
        assert_eq!(p.undistort_normalized(d), d);
    }

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let eye = Vec3::new(0.0, 0.0, 300.0);
        let pose = Pose::look_at(eye, Vec3::ZERO, Vec3::NEG_Y).unwrap();
        let c = pose.apply(Vec3::ZERO);
        assert!(c.x.abs() < 1e-4 && c.y.abs() < 1e-4 && (c.z - 300.0).abs() < 1e-3);
        // subject's left (+X) appears on the image right, +Y up appears up (smaller v)
        assert!(pose.apply(Vec3::X).x > 0.0);
        assert!(pose.apply(Vec3::Y).y < 0.0);
        assert!((pose.center() - eye).length() < 1e-3);
        pose.validate("t").unwrap();
    }

    #[test]
    fn pose_json_round_trip() {
        let p = Pose::from_quat(Quat::from_rotation_y(0.3), Vec3::new(1.0, 2.0, 3.0));
        let s = serde_json::to_string(&p).unwrap();
        let q: Pose = serde_json::from_str(&s).unwrap();
        assert!((q.rotation - p.rotation).abs_diff_eq(Mat3::ZERO, 1e-6));
        assert_eq!(q.translation, p.translation);
    }
}

/// A per-pixel lookup table that undistorts a view: for each pixel of the pinhole (distortion
/// free, same K) image, the distorted source pixel to sample. Build once per caps.
#[derive(Clone, Debug)]
pub struct UndistortMap {
    pub width: u32,
    pub height: u32,
    /// Source x, y for each destination pixel, row-major.
    pub source: Vec<[f32; 2]>,
}

impl Intrinsics {
    /// The remap table from this camera's distorted image to its pinhole image.
    pub fn undistort_map(&self) -> UndistortMap {
        let mut source = Vec::with_capacity(self.width as usize * self.height as usize);
        for v in 0..self.height {
            for u in 0..self.width {
                let n = self.from_pixel(Vec2::new(u as f32, v as f32));
                let s = self.to_pixel(self.distort_normalized(n));
                source.push([s.x, s.y]);
            }
        }
        UndistortMap {
            width: self.width,
            height: self.height,
            source,
        }
    }
}

impl UndistortMap {
    /// Remaps one GRAY8 view (`width × height`, row stride `stride`) with bilinear lookup.
    /// Pixels whose source falls outside the image become 0.
    pub fn apply(&self, src: &[u8], stride: usize, dst: &mut [u8], dst_stride: usize) {
        let (w, h) = (self.width as usize, self.height as usize);
        for y in 0..h {
            let row = &mut dst[y * dst_stride..y * dst_stride + w];
            for (x, out) in row.iter_mut().enumerate() {
                let [sx, sy] = self.source[y * w + x];
                *out = bilinear_u8(src, stride, w, h, sx, sy).unwrap_or(0);
            }
        }
    }
}

/// Bilinear sample of a GRAY8 image at pixel coordinates (OpenCV convention), `None` outside.
#[inline]
pub fn bilinear_u8(img: &[u8], stride: usize, w: usize, h: usize, x: f32, y: f32) -> Option<u8> {
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32) {
        return None;
    }
    let x0 = (x as usize).min(w.saturating_sub(2));
    let y0 = (y as usize).min(h.saturating_sub(2));
    let fx = x - x0 as f32;
    let fy = y - y0 as f32;
    let at = |xx: usize, yy: usize| img[yy.min(h - 1) * stride + xx.min(w - 1)] as f32;
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
    let bot = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
    Some((top * (1.0 - fy) + bot * fy + 0.5) as u8)
}
