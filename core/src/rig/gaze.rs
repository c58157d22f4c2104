//! Gaze: the eyeballs' rotation, tied to the ARKit-style `eyeLook*` blendshapes.
//!
//! Rigs such as ICT-FaceKit model the eyes as meshes of their own (sclera, iris) and leave
//! them still in every blendshape: their `eyeLook*` shapes move only the eyelids, and an
//! application is expected to turn the eyeballs itself. A tracker that must see gaze has to
//! render and regress it, so ferncap gives such rigs the eyeball rotation the ARKit names
//! mean: at weight 1, `eyeLookOut_L` turns the left eye (the subject's left, +X) outward by
//! [`HORIZONTAL_DEG`], `eyeLookIn_L` inward, `eyeLookUp_*` up by [`UP_DEG`], `eyeLookDown_*`
//! down by [`DOWN_DEG`] (and mirrored for the right eye). The rotation of each shape at
//! weight 1 is added to that shape as linear deltas of the eye's vertices about the eyeball's
//! centre (a sphere fitted to its sclera), so deformation stays linear in the weights; at an
//! intermediate weight the eyeball follows the chord, which is within r·(1 − cos(θ/2))
//! (0.4 mm at 30°) of the arc.
//!
//! Gaze angles of a state follow from its weights: yaw (toward +X, the subject's left) and
//! pitch (up) per eye, [`Gaze::angles`]; [`Gaze::direction`] is the unit gaze vector in head
//! space (rest: +Z) and [`Gaze::rotation`] the eyeball's rotation. Head space: right-handed,
//! +Y up, the face looks toward +Z; angles in radians.

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use super::{Blendshape, RigParts};

/// Eyeball rotation of `eyeLookIn_*` / `eyeLookOut_*` at weight 1, degrees.
pub const HORIZONTAL_DEG: f32 = 30.0;
/// Eyeball rotation of `eyeLookUp_*` at weight 1, degrees.
pub const UP_DEG: f32 = 25.0;
/// Eyeball rotation of `eyeLookDown_*` at weight 1, degrees.
pub const DOWN_DEG: f32 = 30.0;

/// A blendshape that moves an eye's vertices less than this (mm) leaves the eyeball still.
const STILL_MM: f32 = 0.01;

/// Which eye.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Eye {
    /// The subject's left eye (+X).
    Left,
    Right,
}

/// The blendshape indices of one eye's gaze shapes (`None` where the rig lacks one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GazeShapes {
    pub look_in: Option<usize>,
    pub look_out: Option<usize>,
    pub look_up: Option<usize>,
    pub look_down: Option<usize>,
}

impl GazeShapes {
    /// Finds `eyeLook{In,Out,Up,Down}_{L,R}` among `names`.
    pub fn find(names: &[String], eye: Eye) -> Self {
        let side = match eye {
            Eye::Left => "_L",
            Eye::Right => "_R",
        };
        let find = |dir: &str| {
            let want = format!("eyeLook{dir}{side}");
            names.iter().position(|n| *n == want)
        };
        GazeShapes {
            look_in: find("In"),
            look_out: find("Out"),
            look_up: find("Up"),
            look_down: find("Down"),
        }
    }

    fn any(&self) -> bool {
        self.look_in.is_some()
            || self.look_out.is_some()
            || self.look_up.is_some()
            || self.look_down.is_some()
    }
}

/// A rig's gaze model: per eye, its eyeball centre and radius (mm, head space) and gaze
/// shapes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gaze {
    pub left: EyeModel,
    pub right: EyeModel,
    /// True when ferncap added the eyeball rotation to the gaze shapes (the rig's own shapes
    /// left the eyeballs still).
    pub added: bool,
}

/// One eye.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EyeModel {
    pub centre: [f32; 3],
    pub radius_mm: f32,
    pub shapes: GazeShapes,
}

/// Yaw (toward +X) and pitch (up) of one eye, radians.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GazeAngles {
    pub yaw: f32,
    pub pitch: f32,
}

impl Gaze {
    /// Gaze angles of both eyes (left, right) from blend weights in the rig's order.
    pub fn angles(&self, weights: &[f32]) -> (GazeAngles, GazeAngles) {
        (
            eye_angles(&self.left.shapes, Eye::Left, weights),
            eye_angles(&self.right.shapes, Eye::Right, weights),
        )
    }

    /// The mean angle (degrees) between the gaze directions of `a` and `b` over both eyes.
    pub fn error_deg(&self, a: &[f32], b: &[f32]) -> f32 {
        let (al, ar) = self.angles(a);
        let (bl, br) = self.angles(b);
        let ang = |x: GazeAngles, y: GazeAngles| {
            direction(x)
                .dot(direction(y))
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        };
        0.5 * (ang(al, bl) + ang(ar, br))
    }
}

/// Gaze angles of one eye from the weights.
pub fn eye_angles(s: &GazeShapes, eye: Eye, weights: &[f32]) -> GazeAngles {
    let w = |i: Option<usize>| i.and_then(|i| weights.get(i)).copied().unwrap_or(0.0);
    let (h, up, down) = (
        HORIZONTAL_DEG.to_radians(),
        UP_DEG.to_radians(),
        DOWN_DEG.to_radians(),
    );
    // outward is +X for the left eye, −X for the right
    let outward = match eye {
        Eye::Left => 1.0,
        Eye::Right => -1.0,
    };
    GazeAngles {
        yaw: outward * h * (w(s.look_out) - w(s.look_in)),
        pitch: up * w(s.look_up) - down * w(s.look_down),
    }
}

/// The eyeball's rotation for gaze angles: yaw about +Y, then pitch about the turned X
/// axis, so that the rest gaze +Z points along [`direction`].
pub fn rotation(a: GazeAngles) -> Quat {
    Quat::from_rotation_y(a.yaw) * Quat::from_rotation_x(-a.pitch)
}

/// The unit gaze direction in head space (rest: +Z).
pub fn direction(a: GazeAngles) -> Vec3 {
    rotation(a) * Vec3::Z
}

/// Whether a primitive or material name is an eyeball part (not eyelids or lashes).
pub fn is_eyeball(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    ["iris", "sclera", "cornea", "pupil", "eyeball"]
        .iter()
        .any(|k| n.contains(k))
}

/// The eyeball vertices of a rig, split into left (+X) and right, and of those the sclera's.
fn eye_vertices(parts: &RigParts) -> [(Vec<u32>, Vec<u32>); 2] {
    let n = parts.positions.len();
    let mut kind = vec![0u8; n]; // 1 = eyeball, 2 = sclera
    for p in &parts.primitives {
        let mat = &parts.materials[p.material as usize].name;
        if !(is_eyeball(&p.name) || is_eyeball(mat)) {
            continue;
        }
        let sclera = p.name.to_ascii_lowercase().contains("sclera")
            || mat.to_ascii_lowercase().contains("sclera");
        for t in &parts.triangles
            [p.first_triangle as usize..(p.first_triangle + p.triangle_count) as usize]
        {
            for &v in t {
                let k = &mut kind[v as usize];
                *k = (*k).max(if sclera { 2 } else { 1 });
            }
        }
    }
    let mut out: [(Vec<u32>, Vec<u32>); 2] = Default::default();
    for (v, &k) in kind.iter().enumerate() {
        if k == 0 {
            continue;
        }
        let side = if parts.positions[v].x >= 0.0 { 0 } else { 1 };
        out[side].0.push(v as u32);
        if k == 2 {
            out[side].1.push(v as u32);
        }
    }
    out
}

/// Least-squares sphere through `pts`: (centre, radius), or `None` when degenerate.
pub fn fit_sphere(pts: &[Vec3]) -> Option<(Vec3, f32)> {
    if pts.len() < 4 {
        return None;
    }
    // |p|² = 2 c·p + (r² − |c|²): linear in (c, k); normal equations, 4×4
    let mean = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
    let mut a = [[0f64; 5]; 4];
    for p in pts {
        let q = *p - mean;
        let row = [2.0 * q.x as f64, 2.0 * q.y as f64, 2.0 * q.z as f64, 1.0];
        let rhs = q.length_squared() as f64;
        for i in 0..4 {
            for j in 0..4 {
                a[i][j] += row[i] * row[j];
            }
            a[i][4] += row[i] * rhs;
        }
    }
    // Gauss–Jordan with partial pivoting
    for c in 0..4 {
        let piv = (c..4).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-9 {
            return None;
        }
        a.swap(c, piv);
        for r in 0..4 {
            if r != c {
                let f = a[r][c] / a[c][c];
                let pivot_row = a[c];
                for (x, p) in a[r][c..].iter_mut().zip(&pivot_row[c..]) {
                    *x -= f * p;
                }
            }
        }
    }
    let x: Vec<f64> = (0..4).map(|i| a[i][4] / a[i][i]).collect();
    let c = Vec3::new(x[0] as f32, x[1] as f32, x[2] as f32);
    let r2 = x[3] + (c.length_squared() as f64);
    (r2 > 0.0 && r2.is_finite()).then(|| (c + mean, r2.sqrt() as f32))
}

/// Finds the rig's eyes and, where its gaze shapes leave the eyeballs still, adds the
/// eyeball rotation to them (see the module doc). `None` when the rig has no eyeball meshes
/// on both sides or no gaze shapes.
pub fn add_eye_rotation(parts: &mut RigParts) -> Option<Gaze> {
    let names: Vec<String> = parts.blendshapes.iter().map(|b| b.name.clone()).collect();
    let sides = eye_vertices(parts);
    let mut eyes = Vec::with_capacity(2);
    for (k, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
        let (all, sclera) = &sides[k];
        let shapes = GazeShapes::find(&names, eye);
        if all.is_empty() || !shapes.any() {
            return None;
        }
        let fit_on = if sclera.len() >= 4 { sclera } else { all };
        let pts: Vec<Vec3> = fit_on
            .iter()
            .map(|&v| parts.positions[v as usize])
            .collect();
        let (centre, radius) = fit_sphere(&pts)?;
        eyes.push((eye, all.clone(), centre, radius, shapes));
    }
    // add rotation deltas only where every gaze shape leaves that eye still
    let mut added = false;
    for (eye, verts, centre, _, shapes) in &eyes {
        let gaze_shapes: Vec<usize> = [
            shapes.look_in,
            shapes.look_out,
            shapes.look_up,
            shapes.look_down,
        ]
        .into_iter()
        .flatten()
        .collect();
        let moves = gaze_shapes.iter().any(|&j| {
            let b = &parts.blendshapes[j];
            verts.iter().any(|v| {
                b.indices
                    .binary_search(v)
                    .is_ok_and(|i| b.deltas[i].length() > STILL_MM)
            })
        });
        if moves {
            continue;
        }
        for j in gaze_shapes {
            let mut w = vec![0.0; names.len()];
            w[j] = 1.0;
            let r = rotation(eye_angles(shapes, *eye, &w));
            let deltas: Vec<(u32, Vec3)> = verts
                .iter()
                .map(|&v| {
                    let p = parts.positions[v as usize];
                    (v, r * (p - *centre) + *centre - p)
                })
                .collect();
            merge_deltas(&mut parts.blendshapes[j], &deltas);
            added = true;
        }
    }
    let model = |e: &(Eye, Vec<u32>, Vec3, f32, GazeShapes)| EyeModel {
        centre: e.2.to_array(),
        radius_mm: e.3,
        shapes: e.4,
    };
    Some(Gaze {
        left: model(&eyes[0]),
        right: model(&eyes[1]),
        added,
    })
}

/// Adds `extra` (vertex, delta) to a sparse blendshape, keeping its indices sorted.
fn merge_deltas(b: &mut Blendshape, extra: &[(u32, Vec3)]) {
    let mut all: Vec<(u32, Vec3)> = b
        .indices
        .iter()
        .copied()
        .zip(b.deltas.iter().copied())
        .collect();
    all.extend_from_slice(extra);
    all.sort_by_key(|e| e.0);
    let mut merged: Vec<(u32, Vec3)> = Vec::with_capacity(all.len());
    for (v, d) in all {
        match merged.last_mut() {
            Some(last) if last.0 == v => last.1 += d,
            _ => merged.push((v, d)),
        }
    }
    b.indices = merged.iter().map(|e| e.0).collect();
    b.deltas = merged.iter().map(|e| e.1).collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_follow_the_arkit_names() {
        let names: Vec<String> = [
            "eyeLookIn_L",
            "eyeLookOut_L",
            "eyeLookUp_L",
            "eyeLookDown_L",
            "eyeLookIn_R",
            "eyeLookOut_R",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let l = GazeShapes::find(&names, Eye::Left);
        let r = GazeShapes::find(&names, Eye::Right);
        let one = |j: usize| {
            let mut w = vec![0.0; names.len()];
            w[j] = 1.0;
            w
        };
        // the left eye looking out turns toward +X, the right eye looking out toward −X
        let d = direction(eye_angles(&l, Eye::Left, &one(1)));
        assert!(d.x > 0.4 && d.z > 0.8, "{d:?}");
        let d = direction(eye_angles(&r, Eye::Right, &one(5)));
        assert!(d.x < -0.4, "{d:?}");
        // in is the opposite of out; up looks toward +Y, down toward −Y
        let d = direction(eye_angles(&l, Eye::Left, &one(0)));
        assert!(d.x < -0.4);
        let d = direction(eye_angles(&l, Eye::Left, &one(2)));
        assert!(d.y > 0.35 && d.x.abs() < 1e-6, "{d:?}");
        let d = direction(eye_angles(&l, Eye::Left, &one(3)));
        assert!(d.y < -0.4);
        let a = direction(eye_angles(&l, Eye::Left, &one(1)));
        assert!((a.angle_between(Vec3::Z).to_degrees() - HORIZONTAL_DEG).abs() < 1e-3);
    }

    #[test]
    fn sphere_fit_recovers_a_sphere() {
        let c = Vec3::new(30.0, 40.0, 20.0);
        let pts: Vec<Vec3> = (0..200)
            .map(|i| {
                let (t, p) = (i as f32 * 0.37, i as f32 * 1.13);
                c + 12.0 * Vec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
            })
            .collect();
        let (fc, r) = fit_sphere(&pts).unwrap();
        assert!(
            (fc - c).length() < 1e-3 && (r - 12.0).abs() < 1e-3,
            "{fc:?} {r}"
        );
        assert!(fit_sphere(&pts[..3]).is_none());
    }
}
