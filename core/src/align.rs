//! The actor's head placement in the camera rig (alignment), from frames of a neutral face.
//!
//! A regressor is trained around a nominal head placement (the rig transform T = identity)
//! within a shake range (by default ±3°, ±4 mm lateral, ±8 mm depth). A real actor in a real
//! helmet sits wherever the helmet puts them. [`align`] finds the head pose P (head → camera
//! rig: a head point x is at `R x + t`, mm) that best explains a few seconds of neutral face,
//! and [`aligned_rig`] moves the camera rig so that P becomes its identity: each camera's
//! rig → camera transform becomes `E_c ∘ P`, so training on the aligned rig centres its shake
//! range on where the head really is.
//!
//! The method is analysis by synthesis with the renderer in the loop:
//!
//! 1. The frames are averaged (noise falls with their number) and reduced, in floating point,
//!    to a box pyramid ([`crate::imgproc`]'s geometry: a full-resolution pixel p lies at
//!    `(p + 0.5) / 2^L − 0.5` at level L).
//! 2. The neutral rig is rendered through cameras scaled to level L − `supersample` and box
//!    reduced to level L, so that a sub-pixel change of pose changes the image smoothly. The
//!    comparison is, per view, the normalised cross-correlation (NCC) between render and
//!    observation over the pixels the face fully covers in the render, so an unknown exposure,
//!    gain or black level does not matter and the background is never compared. Both images
//!    are high-passed first (minus a 7×7 box blur), so that slow shading differences, from a
//!    stage light placed elsewhere than the renders', weigh less than the face's features.
//! 3. A coarse search at the top level: a grid over translation, then a pattern search over
//!    all six parameters with halving steps.
//! 4. Levenberg–Marquardt on the normalised residuals at each finer level, with central
//!    finite differences (the render is not differentiated) and the mask fixed per iteration.
//!
//! Parameters are a rotation about the face centre c (the neutral sample region's centroid)
//! and the displacement of that centre: `x ↦ R (x − c) + c + d`, so that rotation and
//! translation are nearly uncorrelated; the result is returned as the rig transform
//! (R, d + c − R c). The residual reported per view is the RMS difference in 8-bit levels
//! between the observation and the render (not high-passed) after a least-squares gain and
//! offset.

use glam::{EulerRot, Mat3, Quat, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraRig, Pose};
use crate::regress::ShakeRange;
use crate::render::{Lighting, RenderSettings, Renderer, Sensor};
use crate::rig::{DeformedMesh, Rig};
use crate::{Error, Result};

/// Alignment settings; the defaults suit 1280×720 helmet cameras at about 200 mm.
#[derive(Clone, Debug, PartialEq)]
pub struct AlignSettings {
    /// Pyramid level of the coarse search and the first refinement.
    pub coarse_level: u32,
    /// Finest pyramid level refined (the result's precision).
    pub fine_level: u32,
    /// Renders are made this many levels finer than compared (2: 4×4 supersampling).
    pub supersample: u32,
    /// Translation grid of the coarse search: ± this many mm (in steps of `grid_step_mm`).
    pub search_translation_mm: f32,
    pub grid_step_mm: f32,
    /// Largest rotation step of the pattern search, degrees.
    pub search_rotation_deg: f32,
    /// Levenberg–Marquardt iterations per level, at most.
    pub iterations: usize,
    /// At most this many frames are averaged (evenly spaced).
    pub max_frames: usize,
    /// Radius (pixels at the compared level) of the box blur subtracted from render and
    /// observation before comparing them, so that slow shading differences (a light from
    /// elsewhere than the renders') weigh less than the face's features; 0 compares the
    /// images as they are.
    pub highpass_px: u32,
    /// Also refine the cameras ([`CameraCorrection`]): every camera but the first turned
    /// about its own centre, and every camera's focal length scaled. The first camera's turn
    /// is not separable from the head's pose, so the head pose found absorbs it: the aligned
    /// rig ([`AlignReport::refined_rig`]) is the one that explains the frames with the neutral
    /// head at its nominal placement. The corrections are not unique (a focal scale trades
    /// against the head's depth, a turn of the second camera against the head's rotation and
    /// the first camera's), so read the rig as a whole, not each number, as what was found.
    pub refine_cameras: bool,
}

impl Default for AlignSettings {
    fn default() -> Self {
        AlignSettings {
            coarse_level: 4,
            fine_level: 2,
            supersample: 2,
            search_translation_mm: 12.0,
            grid_step_mm: 4.0,
            search_rotation_deg: 6.0,
            iterations: 12,
            max_frames: 120,
            highpass_px: 3,
            refine_cameras: false,
        }
    }
}

impl AlignSettings {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::invalid("align settings", m.to_string()));
        if self.fine_level > self.coarse_level || self.coarse_level > 6 {
            return bad("levels must satisfy fine ≤ coarse ≤ 6");
        }
        if self.supersample > 3 {
            return bad("supersample must be ≤ 3");
        }
        if !(self.search_translation_mm >= 0.0
            && self.grid_step_mm > 0.0
            && self.search_rotation_deg > 0.0)
        {
            return bad("search ranges must be positive");
        }
        if self.search_translation_mm / self.grid_step_mm > 10.0 {
            return bad("the translation grid has more than 21 steps per axis");
        }
        if self.max_frames == 0 {
            return bad("max_frames must be ≥ 1");
        }
        Ok(())
    }
}

/// What [`align`] found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignReport {
    /// The head pose in the camera rig (the rig transform): quaternion (x, y, z, w).
    pub rotation: [f32; 4],
    /// Its rotation as XYZ Euler angles, degrees (as `ferncap render --rotation-deg` takes).
    pub rotation_deg: [f32; 3],
    /// Its translation, mm.
    pub translation_mm: [f32; 3],
    /// Rotation angle from the nominal placement, degrees.
    pub angle_deg: f32,
    /// Displacement of the face centre from its nominal place, mm.
    pub face_offset_mm: f32,
    /// Per view at the finest level: NCC between render and observation (1 = identical).
    pub ncc: Vec<f32>,
    /// Per view: RMS residual in 8-bit levels after a least-squares gain and offset.
    pub residual_dn: Vec<f32>,
    /// Frames averaged.
    pub frames: usize,
    /// Renders made.
    pub renders: usize,
    /// Per camera, when the cameras were refined ([`AlignSettings::refine_cameras`]): what
    /// the frames say differs from the calibration. Empty otherwise.
    #[serde(default)]
    pub camera_corrections: Vec<CameraCorrection>,
}

/// A camera as the frames show it, against its calibration: turned about its own centre and
/// with its focal lengths scaled (the principal point and distortion are kept).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraCorrection {
    pub name: String,
    /// The turn, applied in the camera's frame after its rig → camera transform (x_cam' =
    /// R x_cam): quaternion (x, y, z, w).
    pub turn: [f32; 4],
    /// The turn as a rotation vector in the camera's frame (x right, y down, z forward),
    /// degrees.
    pub turn_deg: [f32; 3],
    /// Its angle, degrees.
    pub angle_deg: f32,
    /// fx and fy are multiplied by this.
    pub focal_scale: f32,
}

impl CameraCorrection {
    /// `c` corrected.
    pub fn apply(&self, c: &Camera) -> Camera {
        let turn = Quat::from_array(self.turn).normalize();
        let mut k = c.intrinsics;
        k.fx *= self.focal_scale;
        k.fy *= self.focal_scale;
        Camera {
            pose: Pose::from_quat(turn, Vec3::ZERO).compose(&c.pose),
            intrinsics: k,
            ..c.clone()
        }
    }
}

impl AlignReport {
    /// `cams` with [`Self::camera_corrections`] applied (`cams` as it is when there are none).
    pub fn refined_cameras(&self, cams: &CameraRig) -> CameraRig {
        if self.camera_corrections.is_empty() {
            return cams.clone();
        }
        corrected(
            cams,
            &self.camera_corrections,
            format!("{}-refined", cams.name),
        )
    }

    /// The camera rig to train and track with: `cams` refined, then moved so that the pose
    /// found is its nominal placement ([`aligned_rig`]).
    pub fn refined_rig(&self, cams: &CameraRig) -> CameraRig {
        aligned_rig(&self.refined_cameras(cams), &self.pose())
    }

    /// The pose found (head → rig).
    pub fn pose(&self) -> Pose {
        Pose::from_quat(
            Quat::from_array(self.rotation).normalize(),
            Vec3::from_array(self.translation_mm),
        )
    }

    /// Where the pose sits in a trained range (1 = at its edge): see [`range_fraction`].
    pub fn range_fraction(&self, shake: &ShakeRange, depth_axis: Vec3) -> f32 {
        range_fraction(&self.pose(), shake, depth_axis)
    }
}

/// Where a head pose (the rig transform) sits in a trained range: the largest of |Euler angle
/// about each axis| over the rotation range, and the translation's components along the two
/// lateral axes and the depth axis over theirs. Training samples each of these uniformly
/// within its range ([`crate::dataset::design::Design::sample_transform`]), so this is 1 at
/// the edge of what the regressor saw.
pub fn range_fraction(pose: &Pose, shake: &ShakeRange, depth_axis: Vec3) -> f32 {
    let q = Quat::from_mat3(&pose.rotation);
    let (a, b, c) = q.to_euler(EulerRot::XYZ);
    let rot = a.abs().max(b.abs()).max(c.abs()).to_degrees() / shake.rotation_deg.max(0.1);
    let t = pose.translation;
    let (e1, e2) = depth_axis.any_orthonormal_pair();
    let lateral = t.dot(e1).abs().max(t.dot(e2).abs());
    rot.max(lateral / shake.lateral_mm.max(0.1))
        .max(t.dot(depth_axis).abs() / shake.depth_mm.max(0.1))
}

/// The camera rig moved so that `pose` (the head's pose in `cams`) is its nominal placement:
/// every camera's rig → camera transform becomes `E_c ∘ pose`.
pub fn aligned_rig(cams: &CameraRig, pose: &Pose) -> CameraRig {
    CameraRig {
        name: format!("{}-aligned", cams.name),
        cameras: cams
            .cameras
            .iter()
            .map(|c| Camera {
                pose: c.pose.compose(pose),
                ..c.clone()
            })
            .collect(),
    }
}

/// The head pose in `from` that `to`'s nominal placement corresponds to, when `to` is `from`
/// moved by [`aligned_rig`] (`E_to = E_from ∘ A` for every camera). Errors when the rigs
/// differ in anything but such a common move (more than 0.01 mm or 0.01°).
pub fn rig_offset(from: &CameraRig, to: &CameraRig) -> Result<Pose> {
    if from.len() != to.len() || from.is_empty() {
        return Err(Error::camera(
            &to.name,
            format!(
                "has {} cameras, {} has {}: not an aligned copy",
                to.len(),
                from.name,
                from.len()
            ),
        ));
    }
    let first = from.cameras[0].pose.inverse().compose(&to.cameras[0].pose);
    for (a, b) in from.cameras.iter().zip(&to.cameras) {
        let o = a.pose.inverse().compose(&b.pose);
        // Matrix entries, not a quaternion angle: acos near 1 in f32 cannot resolve 0.01°.
        let dr = (o.rotation - first.rotation)
            .to_cols_array()
            .iter()
            .fold(0.0f32, |m, v| m.max(v.abs()));
        let dt = (o.translation - first.translation).length();
        if dr > 0.01f32.to_radians() || dt > 0.01 || a.intrinsics != b.intrinsics {
            return Err(Error::camera(
                &to.name,
                format!(
                    "camera {:?} is not camera {:?} of {} moved with the others",
                    b.name, a.name, from.name
                ),
            ));
        }
    }
    Ok(first)
}

/// One view at one pyramid level, floating point.
#[derive(Clone, Debug, Default)]
struct Plane {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl Plane {
    /// 2×2 box average (odd trailing row/column dropped, as [`crate::imgproc::half`]).
    fn half(&self) -> Plane {
        let (w, h) = ((self.w / 2).max(1), (self.h / 2).max(1));
        if self.w < 2 || self.h < 2 {
            return self.clone();
        }
        let mut data = vec![0.0; w * h];
        for (y, row) in data.chunks_mut(w).enumerate() {
            let r0 = &self.data[2 * y * self.w..];
            let r1 = &self.data[(2 * y + 1) * self.w..];
            for (x, o) in row.iter_mut().enumerate() {
                *o = 0.25 * (r0[2 * x] + r0[2 * x + 1] + r1[2 * x] + r1[2 * x + 1]);
            }
        }
        Plane { w, h, data }
    }

    fn down(mut self, levels: u32) -> Plane {
        for _ in 0..levels {
            self = self.half();
        }
        self
    }

    /// The plane minus its (2r + 1)² box blur (edges clamped); itself for r = 0.
    fn highpass(self, r: u32) -> Plane {
        if r == 0 {
            return self;
        }
        let (w, h, r) = (self.w, self.h, r as isize);
        let blur_1d = |src: &[f32], n: usize, stride: usize, count: usize, step: usize| {
            let mut out = vec![0.0; src.len()];
            for k in 0..count {
                let base = k * step;
                for i in 0..n as isize {
                    let mut acc = 0.0;
                    for d in -r..=r {
                        let j = (i + d).clamp(0, n as isize - 1) as usize;
                        acc += src[base + j * stride];
                    }
                    out[base + i as usize * stride] = acc / (2 * r + 1) as f32;
                }
            }
            out
        };
        let rows = blur_1d(&self.data, w, 1, h, w);
        let blur = blur_1d(&rows, h, w, w, 1);
        Plane {
            w,
            h,
            data: self.data.iter().zip(&blur).map(|(a, b)| a - b).collect(),
        }
    }
}

/// A camera at pyramid level `level` (same lens, pixels 2^level times larger).
fn level_camera(c: &Camera, level: u32) -> Camera {
    let s = (1u32 << level) as f32;
    let mut k = c.intrinsics;
    let (mut w, mut h) = (k.width, k.height);
    for _ in 0..level {
        w = (w / 2).max(1);
        h = (h / 2).max(1);
    }
    k.width = w;
    k.height = h;
    k.fx /= s;
    k.fy /= s;
    k.cx = (k.cx + 0.5) / s - 0.5;
    k.cy = (k.cy + 0.5) / s - 0.5;
    Camera {
        intrinsics: k,
        ..c.clone()
    }
}

/// `cams` scaled to pyramid level `level` ([`level_camera`]).
fn rig_at_level(cams: &CameraRig, level: u32) -> CameraRig {
    CameraRig {
        name: cams.name.clone(),
        cameras: cams
            .cameras
            .iter()
            .map(|c| level_camera(c, level))
            .collect(),
    }
}

/// `cams` with `corrections` applied, camera by camera, named `name`.
fn corrected(cams: &CameraRig, corrections: &[CameraCorrection], name: String) -> CameraRig {
    CameraRig {
        name,
        cameras: cams
            .cameras
            .iter()
            .zip(corrections)
            .map(|(c, k)| k.apply(c))
            .collect(),
    }
}

/// The optimisation variables: rotation about the face centre and its displacement, and,
/// when the cameras are refined, each camera's turn and focal scale.
#[derive(Clone, Debug, PartialEq)]
struct Params {
    rotation: Quat,
    /// Displacement of the face centre, mm.
    offset: Vec3,
    /// Per camera, its turn in its own frame (the first stays the identity); empty when the
    /// cameras are not refined.
    turns: Vec<Quat>,
    /// Per camera, its focal scale; empty when the cameras are not refined.
    focal: Vec<f64>,
}

/// Central-difference step and convergence threshold of each kind of variable, per unit of
/// the level's scale (2^level / 4).
const STEP_DEG: f64 = 0.1;
const STEP_MM: f64 = 0.15;
/// Focal steps are in percent.
const STEP_FOCAL_PCT: f64 = 0.1;

impl Params {
    fn pose(&self, c: Vec3) -> Pose {
        let r = Mat3::from_quat(self.rotation);
        Pose::new(r, self.offset + c - r * c)
    }

    /// Variables: 6, plus 3 per camera after the first and 1 per camera when refining.
    fn len(&self) -> usize {
        6 + 3 * self.turns.len().saturating_sub(1) + self.focal.len()
    }

    /// The kind of variable `i` is: 0 a rotation (degrees), 1 a translation (mm), 2 a focal
    /// scale (percent).
    fn kind(&self, i: usize) -> usize {
        if i < 3 {
            0
        } else if i < 6 {
            1
        } else if i < 6 + 3 * self.turns.len().saturating_sub(1) {
            0
        } else {
            2
        }
    }

    /// Applies a step: `d[0..3]` a rotation vector in degrees (rig frame), `d[3..6]` mm, then
    /// (when refining, and `d` is that long) a rotation vector in degrees per camera after the
    /// first (its own frame) and a focal change in percent per camera.
    fn step(&self, d: &[f64]) -> Params {
        let deg = std::f32::consts::PI / 180.0;
        let w = Vec3::new(d[0] as f32, d[1] as f32, d[2] as f32) * deg;
        let mut next = Params {
            rotation: (Quat::from_scaled_axis(w) * self.rotation).normalize(),
            offset: self.offset + Vec3::new(d[3] as f32, d[4] as f32, d[5] as f32),
            turns: self.turns.clone(),
            focal: self.focal.clone(),
        };
        if d.len() > 6 {
            let extra = self.turns.len().saturating_sub(1);
            for (k, t) in next.turns.iter_mut().skip(1).enumerate() {
                let v = &d[6 + 3 * k..9 + 3 * k];
                let w = Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32) * deg;
                *t = (Quat::from_scaled_axis(w) * *t).normalize();
            }
            for (k, f) in next.focal.iter_mut().enumerate() {
                *f *= 1.0 + d[6 + 3 * extra + k] / 100.0;
            }
        }
        next
    }

    fn corrections(&self, cams: &CameraRig) -> Vec<CameraCorrection> {
        self.turns
            .iter()
            .zip(&self.focal)
            .zip(&cams.cameras)
            .map(|((t, &f), c)| {
                let v = t.to_scaled_axis();
                CameraCorrection {
                    name: c.name.clone(),
                    turn: t.to_array(),
                    turn_deg: (v * (180.0 / std::f32::consts::PI)).to_array(),
                    angle_deg: t.angle_between(Quat::IDENTITY).to_degrees(),
                    focal_scale: f as f32,
                }
            })
            .collect()
    }
}

/// Renders the neutral rig at poses and compares it with the observation, at one level.
struct Level<'a> {
    rig: &'a Rig,
    mesh: &'a DeformedMesh,
    lighting: &'a Lighting,
    settings: RenderSettings,
    /// Cameras at full resolution, as calibrated.
    cams: CameraRig,
    /// The pyramid level rendered at.
    render_level: u32,
    /// `cams` at the render level: what is rendered through when the cameras are not refined.
    level_cams: CameraRig,
    supersample: u32,
    highpass: u32,
    observed: Vec<Plane>,
    face_center: Vec3,
}

/// A render reduced to the comparison level, with its full-coverage mask.
struct Rendered {
    views: Vec<Plane>,
    masks: Vec<Vec<bool>>,
}

impl Level<'_> {
    fn render(&self, p: &Params, renderer: &mut Renderer, buf: &mut Vec<u8>) -> Rendered {
        let refined;
        let cams = if p.turns.is_empty() {
            &self.level_cams
        } else {
            refined = rig_at_level(
                &corrected(&self.cams, &p.corrections(&self.cams), String::new()),
                self.render_level,
            );
            &refined
        };
        let (w, h) = cams.view_size();
        let n = (w * h) as usize;
        buf.resize(n * cams.len(), 0);
        renderer.render(
            self.rig,
            self.mesh,
            &p.pose(self.face_center),
            cams,
            self.lighting,
            &self.settings,
            0,
            buf,
        );
        let mut views = Vec::with_capacity(self.cams.len());
        let mut masks = Vec::with_capacity(self.cams.len());
        for (c, view) in renderer.views().iter().enumerate() {
            let img = Plane {
                w: w as usize,
                h: h as usize,
                data: buf[c * n..(c + 1) * n].iter().map(|&v| v as f32).collect(),
            };
            let cov = Plane {
                w: w as usize,
                h: h as usize,
                data: view
                    .depth()
                    .iter()
                    .map(|&d| if d > 0.0 { 1.0 } else { 0.0 })
                    .collect(),
            };
            views.push(img.down(self.supersample).highpass(self.highpass));
            masks.push(
                cov.down(self.supersample)
                    .data
                    .iter()
                    .map(|&v| v > 0.999)
                    .collect(),
            );
        }
        Rendered { views, masks }
    }

    /// Normalised residuals (observation − render, each zero-mean, unit-variance over the
    /// mask, divided by √count) of every view, concatenated; Σ r² = Σ_views 2 (1 − NCC).
    /// `None` when a view has too few masked pixels or no contrast.
    fn residuals(&self, r: &Rendered, masks: &[Vec<bool>], out: &mut Vec<f64>) -> Option<()> {
        out.clear();
        for ((s, o), m) in r.views.iter().zip(&self.observed).zip(masks) {
            let mm = moments(s, o, m)?;
            let (ss, so) = (mm.vs.sqrt(), mm.vo.sqrt());
            let k = 1.0 / (mm.n as f64).sqrt();
            for ((&a, &b), &keep) in s.data.iter().zip(&o.data).zip(m) {
                if keep {
                    out.push(k * ((b as f64 - mm.mo) / so - (a as f64 - mm.ms) / ss));
                }
            }
        }
        Some(())
    }

    /// Mean NCC over views, each over the render's own mask (the coarse search's score).
    fn score(&self, r: &Rendered) -> f64 {
        let mut total = 0.0;
        for ((s, o), m) in r.views.iter().zip(&self.observed).zip(&r.masks) {
            total += ncc(s, o, m).unwrap_or(-1.0);
        }
        total / r.views.len().max(1) as f64
    }
}

/// Means and variances of a render s and an observation o over a mask.
struct Moments {
    ms: f64,
    vs: f64,
    mo: f64,
    vo: f64,
    n: usize,
}

/// [`Moments`] over the mask; `None` with fewer than 50 pixels or no contrast.
fn moments(s: &Plane, o: &Plane, m: &[bool]) -> Option<Moments> {
    let (mut n, mut ss, mut so, mut ss2, mut so2) = (0usize, 0.0, 0.0, 0.0, 0.0);
    for ((&a, &b), &keep) in s.data.iter().zip(&o.data).zip(m) {
        if keep {
            let (a, b) = (a as f64, b as f64);
            n += 1;
            ss += a;
            so += b;
            ss2 += a * a;
            so2 += b * b;
        }
    }
    if n < 50 {
        return None;
    }
    let nf = n as f64;
    let (ms, mo) = (ss / nf, so / nf);
    let (vs, vo) = (ss2 / nf - ms * ms, so2 / nf - mo * mo);
    if !(vs > 1e-6 && vo > 1e-6) {
        return None;
    }
    Some(Moments { ms, vs, mo, vo, n })
}

fn ncc(s: &Plane, o: &Plane, m: &[bool]) -> Option<f64> {
    let mm = moments(s, o, m)?;
    let mut c = 0.0;
    for ((&a, &b), &keep) in s.data.iter().zip(&o.data).zip(m) {
        if keep {
            c += (a as f64 - mm.ms) * (b as f64 - mm.mo);
        }
    }
    Some(c / mm.n as f64 / (mm.vs * mm.vo).sqrt())
}

/// RMS of observation − (gain · render + offset), least squares over the mask, in DN.
fn residual_dn(s: &Plane, o: &Plane, m: &[bool]) -> Option<f32> {
    let vo = moments(s, o, m)?.vo;
    let r = ncc(s, o, m)?;
    // the residual variance of the regression of o on s is vo (1 − r²)
    Some((vo * (1.0 - r * r)).max(0.0).sqrt() as f32)
}

/// Mean of `frames` (stacked GRAY8, `views` views of `w × h`), per view, at full resolution.
fn mean_views(frames: &[&[u8]], w: usize, h: usize, views: usize) -> Vec<Plane> {
    let n = w * h;
    (0..views)
        .into_par_iter()
        .map(|c| {
            let mut acc = vec![0u32; n];
            for f in frames {
                for (a, &v) in acc.iter_mut().zip(&f[c * n..(c + 1) * n]) {
                    *a += v as u32;
                }
            }
            let k = 1.0 / frames.len() as f32;
            Plane {
                w,
                h,
                data: acc.iter().map(|&a| a as f32 * k).collect(),
            }
        })
        .collect()
}

/// Estimates the head pose in `cams` from `frames` of a neutral face (stacked GRAY8 frames of
/// the rig's views at full resolution), rendering `rig` under `lighting`. `start` is the
/// initial guess (identity: the nominal placement).
pub fn align(
    rig: &Rig,
    cams: &CameraRig,
    frames: &[&[u8]],
    lighting: &Lighting,
    settings: &AlignSettings,
    start: &Pose,
) -> Result<AlignReport> {
    settings.validate()?;
    cams.validate()?;
    let (w, h) = cams.view_size();
    let (w, h, views) = (w as usize, h as usize, cams.len());
    if frames.is_empty() {
        return Err(Error::invalid("align", "no frames"));
    }
    for (i, f) in frames.iter().enumerate() {
        if f.len() != w * h * views {
            return Err(Error::invalid(
                "align",
                format!(
                    "frame {i} has {} bytes; the camera rig {:?} needs {views} views of {w}×{h} ({} bytes)",
                    f.len(),
                    cams.name,
                    w * h * views
                ),
            ));
        }
    }
    let step = frames.len().div_ceil(settings.max_frames);
    let used: Vec<&[u8]> = frames.iter().step_by(step).copied().collect();
    let full = mean_views(&used, w, h, views);
    let mesh = rig.deformed(&vec![0.0; rig.blendshape_count()]);
    let face_center = rig.face_center();
    let base = RenderSettings::default();
    let make_level = |level: u32, highpass: u32| -> Level<'_> {
        let rl = level.saturating_sub(settings.supersample);
        let scale = (1u32 << rl) as f32;
        Level {
            rig,
            mesh: &mesh,
            lighting,
            settings: RenderSettings {
                sensor: Sensor {
                    noise: 0.0,
                    blur: base.sensor.blur / scale,
                    ..base.sensor
                },
                ..base
            },
            cams: cams.clone(),
            render_level: rl,
            level_cams: rig_at_level(cams, rl),
            supersample: level - rl,
            highpass,
            observed: full
                .iter()
                .map(|p| p.clone().down(level).highpass(highpass))
                .collect(),
            face_center,
        }
    };
    let start_r = Mat3::from_cols(
        start.rotation.x_axis.normalize(),
        start.rotation.y_axis.normalize(),
        start.rotation.z_axis.normalize(),
    );
    let start_q = Quat::from_mat3(&start_r).normalize();
    let (turns, focal) = if settings.refine_cameras {
        (vec![Quat::IDENTITY; views], vec![1.0; views])
    } else {
        (Vec::new(), Vec::new())
    };
    let mut p = Params {
        rotation: start_q,
        offset: start.apply(face_center) - face_center,
        turns,
        focal,
    };
    let mut renders = 0usize;
    let mut renderer = Renderer::new();
    let mut buf = Vec::new();

    // 3. Coarse search at the top level.
    let top = make_level(settings.coarse_level, settings.highpass_px);
    let mut eval = |lv: &Level<'_>, q: &Params, renders: &mut usize| -> f64 {
        *renders += 1;
        lv.score(&lv.render(q, &mut renderer, &mut buf))
    };
    let mut best = eval(&top, &p, &mut renders);
    let k = (settings.search_translation_mm / settings.grid_step_mm).round() as i32;
    let centre = p.clone();
    for i in -k..=k {
        for j in -k..=k {
            for l in -k..=k {
                let d = [
                    0.0,
                    0.0,
                    0.0,
                    (i as f32 * settings.grid_step_mm) as f64,
                    (j as f32 * settings.grid_step_mm) as f64,
                    (l as f32 * settings.grid_step_mm) as f64,
                ];
                let q = centre.step(&d);
                let s = eval(&top, &q, &mut renders);
                if s > best {
                    best = s;
                    p = q;
                }
            }
        }
    }
    let (mut sr, mut st) = (
        settings.search_rotation_deg as f64,
        (settings.grid_step_mm * 0.5) as f64,
    );
    let min_st = 0.25 * (1u32 << settings.coarse_level) as f64 / 4.0;
    while sr >= 0.7 || st >= min_st {
        let mut improved = false;
        for axis in 0..6 {
            for sign in [-1.0, 1.0] {
                let mut d = [0.0; 6];
                d[axis] = sign * if axis < 3 { sr } else { st };
                let q = p.step(&d);
                let s = eval(&top, &q, &mut renders);
                if s > best {
                    best = s;
                    p = q;
                    improved = true;
                }
            }
        }
        if !improved {
            sr *= 0.5;
            st *= 0.5;
        }
    }

    // 4. Levenberg–Marquardt, coarse to fine.
    let n = p.len();
    let mut r0 = Vec::new();
    let mut r1 = Vec::new();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); n];
    for level in (settings.fine_level..=settings.coarse_level).rev() {
        let lv = make_level(level, settings.highpass_px);
        let scale = (1u32 << level) as f64 / 4.0;
        // Central-difference steps: a quarter of a level-2 pixel at 200 mm ≈ 0.35 mm.
        let steps = [STEP_DEG * scale, STEP_MM * scale, STEP_FOCAL_PCT * scale];
        let mut lambda = 1e-3;
        for _ in 0..settings.iterations {
            renders += 1;
            let base_render = lv.render(&p, &mut renderer, &mut buf);
            let masks = base_render.masks.clone();
            if lv.residuals(&base_render, &masks, &mut r0).is_none() {
                return Err(Error::invalid(
                    "align",
                    "the face is not in view at the current pose: check the camera rig, or the \
                     frames (a neutral face, lit)",
                ));
            }
            let cost0: f64 = r0.iter().map(|v| v * v).sum();
            let mut ok = true;
            let mut d = vec![0.0; n];
            for (axis, col) in cols.iter_mut().enumerate() {
                let h = steps[p.kind(axis)];
                d.fill(0.0);
                d[axis] = h;
                renders += 2;
                let plus = lv.render(&p.step(&d), &mut renderer, &mut buf);
                d[axis] = -h;
                let minus = lv.render(&p.step(&d), &mut renderer, &mut buf);
                if lv.residuals(&plus, &masks, &mut r1).is_none() {
                    ok = false;
                    break;
                }
                col.clear();
                col.extend_from_slice(&r1);
                if lv.residuals(&minus, &masks, &mut r1).is_none() {
                    ok = false;
                    break;
                }
                for (c, m) in col.iter_mut().zip(&r1) {
                    *c = (*c - m) / (2.0 * h);
                }
            }
            if !ok {
                break;
            }
            let mut jtj = vec![0.0; n * n];
            let mut jtr = vec![0.0; n];
            for a in 0..n {
                for b in a..n {
                    let v: f64 = cols[a].iter().zip(&cols[b]).map(|(x, y)| x * y).sum();
                    jtj[a * n + b] = v;
                    jtj[b * n + a] = v;
                }
                jtr[a] = -cols[a].iter().zip(&r0).map(|(x, y)| x * y).sum::<f64>();
            }
            let mut accepted = false;
            for _ in 0..6 {
                let mut a = jtj.clone();
                for i in 0..n {
                    a[i * n + i] += lambda * jtj[i * n + i].max(1e-9);
                }
                let Some(d) = crate::linalg::solve(a, jtr.clone()) else {
                    lambda *= 10.0;
                    continue;
                };
                let q = p.step(&d);
                renders += 1;
                let rq = lv.render(&q, &mut renderer, &mut buf);
                let cost = lv
                    .residuals(&rq, &masks, &mut r1)
                    .map(|_| r1.iter().map(|v| v * v).sum::<f64>());
                if let Some(c) = cost
                    && c < cost0
                {
                    p = q;
                    lambda = (lambda / 3.0).max(1e-7);
                    accepted = true;
                    if d.iter().all(|v| v.abs() < 0.005 * scale) {
                        lambda = -1.0; // converged
                    }
                    break;
                }
                lambda *= 4.0;
            }
            if !accepted || lambda < 0.0 {
                break;
            }
        }
    }

    // The result and how well it explains the frames (the images as they are, at the finest
    // level).
    let lv = make_level(settings.fine_level, 0);
    renders += 1;
    let fin = lv.render(&p, &mut renderer, &mut buf);
    let mut nccs = Vec::with_capacity(views);
    let mut dn = Vec::with_capacity(views);
    for ((s, o), m) in fin.views.iter().zip(&lv.observed).zip(&fin.masks) {
        nccs.push(ncc(s, o, m).unwrap_or(f64::NAN) as f32);
        dn.push(residual_dn(s, o, m).unwrap_or(f32::NAN));
    }
    let pose = p.pose(face_center);
    let q = p.rotation;
    let (a, b, c) = q.to_euler(EulerRot::XYZ);
    Ok(AlignReport {
        rotation: q.to_array(),
        rotation_deg: [a.to_degrees(), b.to_degrees(), c.to_degrees()],
        translation_mm: pose.translation.to_array(),
        angle_deg: q.angle_between(Quat::IDENTITY).to_degrees(),
        face_offset_mm: p.offset.length(),
        ncc: nccs,
        residual_dn: dn,
        frames: used.len(),
        renders,
        camera_corrections: p.corrections(cams),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    #[test]
    fn level_cameras_follow_the_pyramid_geometry() {
        let cams = CameraRig::load("helmet-wide", Vec3::new(0.0, 0.0, 90.0)).unwrap();
        let c = &cams.cameras[0];
        let l2 = level_camera(c, 2);
        assert_eq!((l2.intrinsics.width, l2.intrinsics.height), (320, 180));
        // a point's level-2 pixel is its full-resolution pixel mapped by (p + 0.5) / 4 − 0.5
        let x = Vec3::new(10.0, -20.0, 95.0);
        let p0 = c.project(x).unwrap();
        let p2 = l2.project(x).unwrap();
        assert!(((p0.x + 0.5) / 4.0 - 0.5 - p2.x).abs() < 1e-3);
        assert!(((p0.y + 0.5) / 4.0 - 0.5 - p2.y).abs() < 1e-3);
        let k = Intrinsics::pinhole(1279, 719, 500.0);
        let odd = level_camera(
            &Camera {
                intrinsics: k,
                ..c.clone()
            },
            1,
        );
        assert_eq!((odd.intrinsics.width, odd.intrinsics.height), (639, 359));
    }

    #[test]
    fn aligned_rigs_and_offsets_round_trip() {
        let cams = CameraRig::load("helmet-wide", Vec3::new(0.0, 0.0, 90.0)).unwrap();
        let p = Pose::from_quat(
            Quat::from_euler(EulerRot::XYZ, 0.05, -0.08, 0.02),
            Vec3::new(3.0, -7.0, 5.0),
        );
        let a = aligned_rig(&cams, &p);
        a.validate().unwrap();
        // the head at p in the nominal rig is the head at identity in the aligned one
        let x = Vec3::new(12.0, 30.0, 100.0);
        let seen = cams.cameras[1].project(p.apply(x)).unwrap();
        let seen_aligned = a.cameras[1].project(x).unwrap();
        assert!((seen - seen_aligned).length() < 1e-3);
        let back = rig_offset(&cams, &a).unwrap();
        assert!((back.translation - p.translation).length() < 1e-3);
        assert!((back.rotation - p.rotation).abs_diff_eq(Mat3::ZERO, 1e-5));
        // a rig that is not a common move of the other is refused
        let mut bent = a.clone();
        bent.cameras[1].pose.translation.x += 1.0;
        assert!(rig_offset(&cams, &bent).is_err());
    }

    #[test]
    fn range_fraction_is_one_at_the_edge() {
        let sh = ShakeRange {
            rotation_deg: 3.0,
            lateral_mm: 4.0,
            depth_mm: 8.0,
        };
        let z = Vec3::NEG_Z;
        let at = |q: Quat, t: Vec3| range_fraction(&Pose::from_quat(q, t), &sh, z);
        assert!(at(Quat::IDENTITY, Vec3::ZERO) < 1e-6);
        assert!((at(Quat::from_rotation_y(3f32.to_radians()), Vec3::ZERO) - 1.0).abs() < 1e-3);
        assert!((at(Quat::IDENTITY, Vec3::new(0.0, -4.0, 0.0)) - 1.0).abs() < 1e-5);
        assert!((at(Quat::IDENTITY, Vec3::new(4.0, 0.0, 0.0)) - 1.0).abs() < 1e-5);
        assert!((at(Quat::IDENTITY, Vec3::new(0.0, 0.0, 8.0)) - 1.0).abs() < 1e-5);
        assert!((at(Quat::IDENTITY, Vec3::new(2.0, 0.0, 4.0)) - 0.5).abs() < 1e-5);
    }
}

#[cfg(test)]
mod recovery {
    use super::*;

    /// A low-resolution helmet (320×180 views) and the default actor, with the head 10 mm
    /// and 6° off nominal: beyond the ±3°, ±4 mm lateral range a regressor is trained in.
    #[test]
    fn recovers_an_offset_head_from_neutral_frames() {
        let rig = Rig::default_actor();
        let full = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
        let cams = CameraRig {
            name: "small".into(),
            ..rig_at_level(&full, 2)
        };
        let truth = Pose::from_quat(
            Quat::from_euler(
                EulerRot::XYZ,
                4f32.to_radians(),
                -3.5f32.to_radians(),
                2.5f32.to_radians(),
            ),
            Vec3::new(6.0, -5.0, 6.0),
        );
        let light = Lighting::load("studio").unwrap();
        let mesh = rig.deformed(&vec![0.0; rig.blendshape_count()]);
        let settings = RenderSettings {
            sensor: Sensor {
                blur: 0.3,
                ..Sensor::default()
            },
            ..RenderSettings::default()
        };
        let (w, h) = cams.view_size();
        let mut r = Renderer::new();
        let frames: Vec<Vec<u8>> = (0..3)
            .map(|seed| {
                let mut f = vec![0u8; (w * h) as usize * cams.len()];
                r.render(&rig, &mesh, &truth, &cams, &light, &settings, seed, &mut f);
                f
            })
            .collect();
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let s = AlignSettings {
            coarse_level: 2,
            fine_level: 0,
            supersample: 1,
            ..AlignSettings::default()
        };
        let rep = align(&rig, &cams, &refs, &light, &s, &Pose::IDENTITY).unwrap();
        let got = rep.pose();
        let dr = Quat::from_mat3(&got.rotation)
            .angle_between(Quat::from_mat3(&truth.rotation))
            .to_degrees();
        let dt = (got.translation - truth.translation).length();
        eprintln!("recovered within {dr:.3}° and {dt:.3} mm: {rep:?}");
        assert!(
            dr < 0.5 && dt < 1.0,
            "rotation error {dr}°, translation error {dt} mm: {rep:?}"
        );
        assert!(rep.ncc.iter().all(|&c| c > 0.99), "{:?}", rep.ncc);
        // frames lit from the side, the renders from the front: the high-pass keeps the pose
        let side = Lighting::load("side-left").unwrap();
        let mut f = vec![0u8; (w * h) as usize * cams.len()];
        r.render(&rig, &mesh, &truth, &cams, &side, &settings, 9, &mut f);
        let rep = align(&rig, &cams, &[&f], &light, &s, &Pose::IDENTITY).unwrap();
        let got = rep.pose();
        let dr = Quat::from_mat3(&got.rotation)
            .angle_between(Quat::from_mat3(&truth.rotation))
            .to_degrees();
        let dt = (got.translation - truth.translation).length();
        eprintln!(
            "side light: recovered within {dr:.3}° and {dt:.3} mm, NCC {:?}",
            rep.ncc
        );
        assert!(dr < 1.0 && dt < 2.0, "side light: {dr}°, {dt} mm");
        // and a wrong frame size is refused with the sizes
        let e = align(&rig, &cams, &[&frames[0][1..]], &light, &s, &Pose::IDENTITY).unwrap_err();
        assert!(e.to_string().contains("320×180"), "{e}");
    }
}

#[cfg(test)]
mod camera_refinement {
    use super::*;

    /// How far (pixels, mean over the neutral sample region and the views) `a` images the
    /// neutral head at its nominal placement from where `b` images it at `head`.
    fn reprojection_px(rig: &Rig, a: &CameraRig, b: &CameraRig, head: &Pose) -> f32 {
        let (mut sum, mut n) = (0.0, 0);
        for (ca, cb) in a.cameras.iter().zip(&b.cameras) {
            for &v in rig.sample_region().iter().step_by(7) {
                let x = rig.neutral()[v as usize];
                if let (Some(p), Some(q)) = (ca.project(x), cb.project(head.apply(x))) {
                    sum += (p - q).length();
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f32
    }

    /// Neutral frames through cameras that differ from the calibration by `turn` (camera
    /// `turned`, about its own centre) and a focal scale, with the head at `head` (helmet-wide
    /// at 1280×720, one frame): the refined, aligned rig must image the neutral head within
    /// 0.6 px of where those cameras do, and clearly closer than the calibration and the
    /// plain alignment. The corrections themselves are not asserted: a focal scale trades
    /// against the head's depth and the turns against its rotation (see
    /// [`AlignSettings::refine_cameras`]); the rig as a whole is what the frames determine.
    fn check(turned: usize, turn: Quat, focal: f32, head: Pose) {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
        let mut taken = cams.clone();
        for (i, c) in taken.cameras.iter_mut().enumerate() {
            let k = CameraCorrection {
                name: c.name.clone(),
                turn: if i == turned { turn } else { Quat::IDENTITY }.to_array(),
                turn_deg: [0.0; 3],
                angle_deg: 0.0,
                focal_scale: focal,
            };
            *c = k.apply(c);
        }
        let light = Lighting::load("studio").unwrap();
        let mesh = rig.deformed(&vec![0.0; rig.blendshape_count()]);
        let (w, h) = cams.view_size();
        let mut f = vec![0u8; (w * h) as usize * cams.len()];
        Renderer::new().render(
            &rig,
            &mesh,
            &head,
            &taken,
            &light,
            &RenderSettings::default(),
            3,
            &mut f,
        );
        let base = AlignSettings::default();
        let plain = align(&rig, &cams, &[&f], &light, &base, &Pose::IDENTITY).unwrap();
        assert!(plain.camera_corrections.is_empty());
        let refine = AlignSettings {
            refine_cameras: true,
            ..base
        };
        let rep = align(&rig, &cams, &[&f], &light, &refine, &Pose::IDENTITY).unwrap();
        let stale = reprojection_px(&rig, &cams, &taken, &head);
        let before = reprojection_px(&rig, &plain.refined_rig(&cams), &taken, &head);
        let after = reprojection_px(&rig, &rep.refined_rig(&cams), &taken, &head);
        eprintln!(
            "camera {turned} turned {:.2}°, focal ×{focal}: reprojection {stale:.3} px stale, {before:.3} px aligned, \
             {after:.3} px refined; {:?}",
            turn.angle_between(Quat::IDENTITY).to_degrees(),
            rep.camera_corrections
        );
        assert!(after < 0.6, "refined rig off by {after} px");
        assert!(
            stale > 4.0 * after,
            "{stale} px as calibrated, {after} refined"
        );
        assert!(
            before > 1.5 * after,
            "{before} px aligned only, {after} refined"
        );
    }

    #[test]
    fn a_second_camera_turned_and_longer_focal_lengths_are_explained() {
        check(
            1,
            Quat::from_euler(EulerRot::XYZ, 0.2f32.to_radians(), 0.5f32.to_radians(), 0.0),
            1.01,
            Pose::from_quat(
                Quat::from_rotation_y(1f32.to_radians()),
                Vec3::new(1.0, -2.0, 2.0),
            ),
        );
    }

    #[test]
    fn a_turn_of_the_first_camera_is_absorbed_by_the_head_pose() {
        check(
            0,
            Quat::from_rotation_y(0.5f32.to_radians()),
            1.0,
            Pose::IDENTITY,
        );
    }
}
