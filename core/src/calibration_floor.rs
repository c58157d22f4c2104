//! The calibration floor: how close any tracker can come when the frames were taken through
//! other cameras than the ones it tracks with (a focal length 1 % off, a camera turned by
//! 0.5°).
//!
//! For one frame, the floor state is the face state (head pose and blend weights in [0, 1])
//! whose sample-region vertices, projected through the tracking cameras, land closest (least
//! squares, in pixels) to where the true vertices land through the cameras that took the
//! frame: no pose and weights explain the views better. Its vertex error against the truth
//! is what an ideal tracker that fits the face's geometry to every view alike would score.
//! It is not a strict lower bound (a tracker that happened to trust the unperturbed view more
//! could land closer to the truth), but a target below it asks a tracker to beat the best
//! geometric explanation of the frames. The fit uses [`FIT_VERTICES`] of the region's
//! vertices and ignores occlusion.
//!
//! The fit is damped Gauss–Newton (Levenberg–Marquardt) from the truth: a rotation vector
//! left-multiplied onto the rotation (radians), the translation (mm) and the weights, which are
//! clamped to [0, 1] after every step. Units: mm, radians, pixels.

use glam::{Quat, Vec3};

use crate::camera::CameraRig;
use crate::dataset::performance::Performance;
use crate::eval::{Accumulator, RegionDeformer, Summary};
use crate::rig::Rig;
use crate::state::FaceState;

/// Region vertices the fit uses, evenly spaced through the sample region.
pub const FIT_VERTICES: usize = 400;
const ITERATIONS: usize = 20;
/// Finite-difference step of the projection's derivative, mm.
const EPS_MM: f32 = 1e-3;

/// The rig's linear model on the fit's vertices: [`FIT_VERTICES`] of the sample region,
/// evenly spaced.
pub struct FloorModel {
    deformer: RegionDeformer,
    blendshapes: usize,
}

impl FloorModel {
    pub fn new(rig: &Rig) -> Self {
        let region = rig.sample_region();
        let step = (region.len() / FIT_VERTICES).max(1);
        let picked: Vec<u32> = region.iter().step_by(step).copied().collect();
        FloorModel {
            deformer: RegionDeformer::of_vertices(rig, &picked),
            blendshapes: rig.blendshape_count(),
        }
    }

    /// Fit vertices of `s` in rig space.
    fn positions(&self, s: &FaceState, out: &mut Vec<Vec3>) {
        self.deformer.positions(s, out);
    }
}

/// One observation: fit vertex `k` seen by camera `c` at `target` (pixels).
struct Obs {
    k: usize,
    c: usize,
    target: glam::Vec2,
}

/// The floor state of one frame whose truth is `truth`, taken through `taken_with` and
/// tracked through `tracked_with` (the same views in the same order).
pub fn floor_state(
    m: &FloorModel,
    truth: &FaceState,
    tracked_with: &CameraRig,
    taken_with: &CameraRig,
) -> FaceState {
    let obs = observations(m, truth, tracked_with, taken_with);
    fit(m, truth.clone(), &obs, tracked_with)
}

/// Where each fit vertex of `truth` lands through `taken_with` (pixels), for the vertices
/// that both camera rigs project.
fn observations(
    m: &FloorModel,
    truth: &FaceState,
    tracked_with: &CameraRig,
    taken_with: &CameraRig,
) -> Vec<Obs> {
    let mut pts = Vec::new();
    m.positions(truth, &mut pts);
    let mut obs = Vec::new();
    for (c, (cam, taken)) in tracked_with
        .cameras
        .iter()
        .zip(&taken_with.cameras)
        .enumerate()
    {
        for (k, &x) in pts.iter().enumerate() {
            if let (Some(target), Some(_)) = (taken.project(x), cam.project(x)) {
                obs.push(Obs { k, c, target });
            }
        }
    }
    obs
}

/// Sum of squared reprojection errors of `s`, px², and the vertices it used.
fn cost(m: &FloorModel, s: &FaceState, obs: &[Obs], cams: &CameraRig, pts: &mut Vec<Vec3>) -> f64 {
    m.positions(s, pts);
    obs.iter()
        .map(|o| match cams.cameras[o.c].project(pts[o.k]) {
            Some(p) => (p - o.target).length_squared() as f64,
            None => 1e6,
        })
        .sum()
}

fn fit(m: &FloorModel, start: FaceState, obs: &[Obs], cams: &CameraRig) -> FaceState {
    let b = m.blendshapes;
    let n = 6 + b;
    let mut s = start;
    let mut pts = Vec::new();
    let mut cur = cost(m, &s, obs, cams, &mut pts);
    let mut lambda = 1e-3;
    let mut row = vec![0f64; n];
    for _ in 0..ITERATIONS {
        m.positions(&s, &mut pts);
        let mut jtj = vec![0f64; n * n];
        let mut jtr = vec![0f64; n];
        for o in obs {
            let cam = &cams.cameras[o.c];
            let x = pts[o.k];
            let Some(p) = cam.project(x) else { continue };
            let r = p - o.target;
            // dπ/dX by central differences, one column per axis
            let mut jp = [glam::Vec2::ZERO; 3];
            for (a, col) in jp.iter_mut().enumerate() {
                let mut e = Vec3::ZERO;
                e[a] = EPS_MM;
                if let (Some(u), Some(v)) = (cam.project(x + e), cam.project(x - e)) {
                    *col = (u - v) / (2.0 * EPS_MM);
                }
            }
            let d = |v: Vec3| jp[0] * v.x + jp[1] * v.y + jp[2] * v.z;
            let y = x - s.translation;
            for axis in 0..2 {
                let comp = |g: glam::Vec2| if axis == 0 { g.x } else { g.y } as f64;
                for i in 0..3 {
                    let mut e = Vec3::ZERO;
                    e[i] = 1.0;
                    row[i] = comp(d(e.cross(y)));
                    row[3 + i] = comp(d(e));
                }
                for j in 0..b {
                    row[6 + j] = comp(d(s.rotation * m.deformer.delta(j, o.k)));
                }
                let res = comp(r);
                for u in 0..n {
                    if row[u] == 0.0 {
                        continue;
                    }
                    jtr[u] += row[u] * res;
                    for v in u..n {
                        jtj[u * n + v] += row[u] * row[v];
                    }
                }
            }
        }
        for u in 0..n {
            for v in 0..u {
                jtj[u * n + v] = jtj[v * n + u];
            }
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj.clone();
            for u in 0..n {
                a[u * n + u] += lambda * jtj[u * n + u].max(1e-9) + 1e-12;
            }
            let Some(delta) = crate::linalg::solve(a, jtr.iter().map(|v| -v).collect()) else {
                lambda *= 10.0;
                continue;
            };
            let mut t = s.clone();
            let w = Vec3::new(delta[0] as f32, delta[1] as f32, delta[2] as f32);
            t.rotation = (Quat::from_scaled_axis(w) * s.rotation).normalize();
            t.translation += Vec3::new(delta[3] as f32, delta[4] as f32, delta[5] as f32);
            for (j, x) in t.weights.iter_mut().enumerate().take(b) {
                *x = (*x + delta[6 + j] as f32).clamp(0.0, 1.0);
            }
            let c = cost(m, &t, obs, cams, &mut pts);
            if c < cur {
                let done = cur - c < 1e-9 * cur.max(1e-12);
                s = t;
                cur = c;
                lambda = (lambda * 0.3).max(1e-9);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    s
}

/// The floor over a performance: every frame's floor state scored against its truth as
/// `ferncap eval` scores a tracker (mean vertex error over the sample region, depth error).
pub fn over_performance(
    rig: &Rig,
    perf: &Performance,
    tracked_with: &CameraRig,
    taken_with: &CameraRig,
) -> Summary {
    let m = FloorModel::new(rig);
    let region = RegionDeformer::new(rig);
    let depth_axis = tracked_with.depth_axis();
    let mut acc = Accumulator::default();
    let (mut pt, mut pe) = (Vec::new(), Vec::new());
    for i in 0..perf.len() {
        let truth = perf.state(i);
        let est = floor_state(&m, &truth, tracked_with, taken_with);
        region.positions(&truth, &mut pt);
        region.positions(&est, &mut pe);
        acc.push(&pe, &pt, &est, &truth, depth_axis);
    }
    acc.summary()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Pose;

    fn setup() -> (Rig, CameraRig, FaceState) {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).expect("cameras");
        let mut truth = FaceState::neutral(rig.blendshape_count());
        truth.weights[rig.blendshape_index("jawOpen").expect("jawOpen")] = 0.4;
        truth.rotation = Quat::from_rotation_y(0.02);
        truth.translation = Vec3::new(0.5, -0.3, 1.0);
        (rig, cams, truth)
    }

    fn err(rig: &Rig, a: &FaceState, b: &FaceState) -> f32 {
        let r = RegionDeformer::new(rig);
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        r.positions(a, &mut pa);
        r.positions(b, &mut pb);
        pa.iter()
            .zip(&pb)
            .map(|(x, y)| (*x - *y).length())
            .sum::<f32>()
            / pa.len() as f32
    }

    /// With the right cameras the fit finds the truth from a wrong start.
    #[test]
    fn the_fit_recovers_the_truth_with_the_right_cameras() {
        let (rig, cams, truth) = setup();
        let m = FloorModel::new(&rig);
        let obs = observations(&m, &truth, &cams, &cams);
        let mut start = truth.clone();
        start.rotation = Quat::from_rotation_x(0.015) * start.rotation;
        start.translation += Vec3::new(1.0, 0.5, -1.5);
        start.weights[rig.blendshape_index("jawOpen").expect("jawOpen")] = 0.25;
        start.weights[0] = 0.2;
        let before = err(&rig, &start, &truth);
        let got = fit(&m, start, &obs, &cams);
        let after = err(&rig, &got, &truth);
        assert!(before > 1.0, "a wrong start: {before} mm");
        assert!(after < 0.01, "converged to {after} mm (from {before} mm)");
        // and from the truth it stays there
        let same = floor_state(&m, &truth, &cams, &cams);
        assert!(err(&rig, &same, &truth) < 1e-3);
    }

    /// A turned camera leaves a floor: the best state reprojects better than the truth does,
    /// and it is not the truth.
    #[test]
    fn a_turned_camera_has_a_floor_above_zero() {
        let (rig, cams, truth) = setup();
        let mut taken = cams.clone();
        let r = Pose::from_quat(Quat::from_rotation_y(0.5f32.to_radians()), Vec3::ZERO);
        taken.cameras[0].pose = r.compose(&taken.cameras[0].pose);
        let m = FloorModel::new(&rig);
        let est = floor_state(&m, &truth, &cams, &taken);
        let e = err(&rig, &est, &truth);
        assert!(e > 0.05, "floor {e} mm");
        // the fit lowered the reprojection error of the truth itself
        let obs = observations(&m, &truth, &cams, &taken);
        let mut pts = Vec::new();
        let (c_truth, c_floor) = (
            cost(&m, &truth, &obs, &cams, &mut pts),
            cost(&m, &est, &obs, &cams, &mut pts),
        );
        assert!(
            c_floor < 0.5 * c_truth,
            "{c_floor} px² against {c_truth} px²"
        );
    }
}
