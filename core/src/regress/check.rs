//! The appearance check: does the tracked state explain the images?
//!
//! The regression always returns a state, whatever it is shown: a black frame, noise, a
//! test pattern or the wrong camera rig all come out as some face, and the spread of the
//! regressions barely moves. The check compares what the cameras see at the tracked state
//! with what the training images showed there.
//!
//! The check reads the views before local normalisation ([`crate::imgproc::Plane::Plain`]):
//! its relit templates model the shading that normalisation removes, and a normalised view
//! keeps too little of it for an occluder or a misplaced face to stand out.
//!
//! At training, [`CHECK_POINTS`] points are drawn on the rig's surface like a stage's
//! sample points (visible on the neutral). For every distinct training expression the set
//! shows under the stage light, each point's feature value (intensity, after the model's
//! [`crate::imgproc::Intensity`] map) in each camera is averaged over the training images of
//! that expression rendered under the stage light (a lit design's first block and its
//! viewpoint pairs), sampled at their true states: a template of what the face looks like
//! there. The lit design's sampled combinations, each rendered once under a drawn light with
//! its own appearance variation (an occluder, blur, specular skin), get no template: one such
//! render is a poor template, and with them the nearest template of a performance was often
//! one, so that frames under a new light were flagged lost (108 of 830 under the studio
//! probe, against 9 with templates for the stage-light expressions alone).
//!
//! Nor do the drawn-light renders of those expressions enter their templates. Averaged in,
//! the few left once half the drawn-light pairs were combinations (about half of NI − 1 per
//! expression, each with its own appearance variation) made templates that the relit fit
//! matched unevenly: under the studio probe the check's score stopped following the error
//! (Spearman ρ of confidence with the per-frame error −0.29 over the robustness suite's 150
//! frames), where templates from the stage-light renders alone give −0.91 (README, "Loss of
//! tracking"). A set that marks no pair as lit by the stage light templates every pair.
//!
//! The template alone holds the training light. A stage light the training never saw
//! changes the shading of the whole face, and a plain correlation with the template falls
//! with it: before the relighting, a lit design's template (then the mean over its
//! illuminations) matched no one light well, and a face under a new probe scored below the
//! loss threshold on every frame. So
//! the template is relit before it is compared. Each point also stores the rig's unit
//! surface normal n there, per expression. To first order, a smooth change of light
//! multiplies the shading of a point by a linear function of its normal, a + b·n (the
//! constant and linear spherical harmonics of irradiance). The relit templates of a camera
//! are therefore the span of t, t·nₓ, t·n_y and t·n_z, plus a constant for the intensity
//! offset. The span does not depend on the frame the normals are written in, so the tracked
//! rotation does not enter.
//!
//! Online, the points are deformed by the tracked weights, moved by the tracked rig
//! transform, projected and sampled, and compared with the template of the training
//! expression nearest the tracked one. Per camera, over the points that camera sees, the
//! samples are fitted by least squares with the relit templates. The score is the
//! correlation of the samples with the fit (the multiple correlation R, which is the
//! normalised cross-correlation with the best relit template, in [0, 1]; a light from the
//! other side can make the best relit template anticorrelate with the template itself, so
//! the sign says nothing). The score is the lowest over the cameras, so one frozen, covered
//! or misplaced view is enough to lower it.
//! It ignores a gain and an offset of the whole view (exposure, light strength) and a
//! smooth change of light; a face that is not there, or not where the state says, scores
//! near 0: with k = 4 fitted shapes and n points, samples of pure noise score about
//! √(k / n), 0.18 for the 128 points a camera typically sees.

use serde::{Deserialize, Serialize};

use super::Stage;
use super::cascade::appearance_in;
use crate::camera::Camera;
use crate::imgproc::{Intensity, Plane, Views};

/// Points the appearance check samples.
pub const CHECK_POINTS: usize = 256;

/// The check's points and templates, stored in the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AppearanceCheck {
    /// The points, as a stage without ferns.
    pub points: Stage,
    /// The training expression (an index into the model's `expressions`) of each template:
    /// the expressions the set shows under the stage light, which are also the ones tracking
    /// seeds from ([`crate::track`]).
    pub expressions: Vec<u32>,
    /// Templates `[e][u][c]`, one per entry of [`Self::expressions`]; 0 where a point is not
    /// visible in a camera.
    pub templates: Vec<f32>,
    /// Unit surface normals `[e][u][axis]` at the points under each template's expression
    /// (head frame), which relight the templates.
    pub normals: Vec<f32>,
}

impl AppearanceCheck {
    /// Templates of `expressions` (training expression indices) from training images:
    /// `samples` yields (expression index, true flat state, views) for every pair a template
    /// averages (the trainer passes the stage-light pairs), and pairs of other expressions
    /// are skipped. `normals` are the points' unit normals
    /// `[e][u][axis]` under each of `expressions`.
    pub fn build<'a>(
        points: Stage,
        normals: Vec<f32>,
        cams: &[Camera],
        level: u32,
        intensity: Intensity,
        expressions: Vec<u32>,
        samples: impl Iterator<Item = (usize, &'a [f32], &'a Views)>,
    ) -> Self {
        let nc = cams.len();
        let width = points.points * nc;
        let n = expressions.len();
        let mut slot = vec![
            usize::MAX;
            expressions
                .iter()
                .map(|&e| e as usize + 1)
                .max()
                .unwrap_or(0)
        ];
        for (k, &e) in expressions.iter().enumerate() {
            slot[e as usize] = k;
        }
        let mut sum = vec![0f64; n * width];
        let mut count = vec![0usize; n];
        let (mut pos, mut g) = (Vec::new(), vec![0f32; width]);
        for (e, state, views) in samples {
            let Some(&e) = slot.get(e).filter(|&&k| k < n) else {
                continue;
            };
            appearance_in(
                &points,
                cams,
                level,
                intensity,
                state,
                views,
                Plane::Plain,
                &mut pos,
                &mut g,
            );
            for (s, &v) in sum[e * width..(e + 1) * width].iter_mut().zip(&g) {
                *s += v as f64;
            }
            count[e] += 1;
        }
        let templates = sum
            .chunks(width)
            .zip(&count)
            .flat_map(|(s, &n)| s.iter().map(move |&v| (v / n.max(1) as f64) as f32))
            .collect();
        AppearanceCheck {
            points,
            expressions,
            templates,
            normals,
        }
    }

    /// The check's score for appearance `g` (`[u][c]`, as [`appearance_in`] samples it from
    /// the plain views) against template `e`'s (of [`Self::expressions`]) relit template: the lowest per-camera correlation with the best
    /// relit template (module documentation), in [0, 1]; 0 for a camera whose samples or
    /// template do not vary, or that sees fewer than 6 points. A check without normals (the
    /// unit tests build some) scores the plain correlation with the template.
    pub fn score(&self, g: &[f32], e: usize, cams: usize) -> f32 {
        let u = self.points.points;
        let t = &self.templates[e * u * cams..(e + 1) * u * cams];
        let normals = self.normals.get(e * u * 3..(e + 1) * u * 3);
        let mut worst = f32::INFINITY;
        for c in 0..cams {
            // Sums for the least-squares fit of g by x = (t, t·nx, t·ny, t·nz) and a constant.
            let (mut n, mut sy, mut syy) = (0f64, 0f64, 0f64);
            let (mut sx, mut sxy, mut sxx) = ([0f64; K], [0f64; K], [[0f64; K]; K]);
            for k in 0..u {
                if self.points.visibility[k] & (1 << c) == 0 {
                    continue;
                }
                let (y, tv) = (g[k * cams + c] as f64, t[k * cams + c] as f64);
                let nr = normals.map_or([0.0; 3], |nm| {
                    [nm[3 * k] as f64, nm[3 * k + 1] as f64, nm[3 * k + 2] as f64]
                });
                let x = [tv, tv * nr[0], tv * nr[1], tv * nr[2]];
                n += 1.0;
                sy += y;
                syy += y * y;
                for i in 0..K {
                    sx[i] += x[i];
                    sxy[i] += x[i] * y;
                    for j in 0..=i {
                        sxx[i][j] += x[i] * x[j];
                    }
                }
            }
            if n < (K + 2) as f64 {
                continue;
            }
            // centred (the constant absorbs the offset)
            let vy = syy - sy * sy / n;
            let mut a = [[0f64; K]; K];
            let mut bv = [0f64; K];
            for i in 0..K {
                bv[i] = sxy[i] - sx[i] * sy / n;
                for j in 0..=i {
                    a[i][j] = sxx[i][j] - sx[i] * sx[j] / n;
                    a[j][i] = a[i][j];
                }
            }
            let vt = a[0][0];
            let r = if vy > 1e-9 && vt > 1e-9 {
                relit_correlation(a, bv, vy)
            } else {
                0.0
            };
            worst = worst.min(r);
        }
        if worst.is_finite() { worst } else { 0.0 }
    }

    /// Samples the check's points under flat `state` from `views` into `g`, and scores them
    /// against template `e` (see [`Self::score`]).
    #[allow(clippy::too_many_arguments)]
    pub fn check(
        &self,
        cams: &[Camera],
        level: u32,
        intensity: Intensity,
        state: &[f32],
        views: &Views,
        e: usize,
        pos: &mut Vec<f32>,
        g: &mut Vec<f32>,
    ) -> f32 {
        g.resize(self.points.points * cams.len(), 0.0);
        appearance_in(
            &self.points,
            cams,
            level,
            intensity,
            state,
            views,
            Plane::Plain,
            pos,
            g,
        );
        self.score(g, e, cams.len())
    }
}

/// The relit templates' shapes: the template and the template times each normal component.
const K: usize = 4;

/// The correlation of the samples with their least-squares fit by the relit templates, from
/// the centred normal equations `a β = b` and the samples' centred sum of squares `vy`: R,
/// in [0, 1]. Directions the points cannot tell apart (a flat patch's constant normal, or no
/// normals at all) are dropped by a small ridge, which also keeps `a` positive definite.
fn relit_correlation(a: [[f64; K]; K], b: [f64; K], vy: f64) -> f32 {
    let trace: f64 = (0..K).map(|i| a[i][i]).sum();
    // `a` is symmetric: its rows are its columns
    let m = glam::DMat4::from_cols_array_2d(&a)
        + glam::DMat4::from_diagonal(glam::DVec4::splat(1e-6 * trace.max(1e-12)));
    let b = glam::DVec4::from_array(b);
    // explained sum of squares β·b
    let explained = (m.inverse() * b).dot(b);
    if !explained.is_finite() {
        return 0.0;
    }
    (explained / vy).clamp(0.0, 1.0).sqrt() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stage(points: usize, vis: u8) -> Stage {
        Stage {
            points,
            pos0: vec![0.0; 3 * points],
            deltas: Vec::new(),
            visibility: vec![vis; points],
            foreshortening: vec![1.0; points * 2],
            features: Vec::new(),
            bins: Vec::new(),
        }
    }

    #[test]
    fn the_score_ignores_gain_and_offset_and_takes_the_worst_camera() {
        // one expression, 8 points, cameras interleaved: [u][c]; camera 1 sees a flat patch
        let t0 = [10.0, 25.0, 20.0, 60.0, 30.0, 15.0, 40.0, 50.0];
        let t1 = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let templates: Vec<f32> = (0..8).flat_map(|k| [t0[k], t1[k]]).collect();
        let check = AppearanceCheck {
            points: stage(8, 0b11),
            expressions: vec![0],
            templates,
            normals: [0.0, 0.0, 1.0].repeat(8),
        };
        // camera 0: 2·t + 5; camera 1: 3·t − 1 (both 1)
        let g: Vec<f32> = (0..8)
            .flat_map(|k| [2.0 * t0[k] + 5.0, 3.0 * t1[k] - 1.0])
            .collect();
        assert!((check.score(&g, 0, 2) - 1.0).abs() < 1e-4);
        // camera 1 shows something else: the worst camera decides
        let other = [5.0, 1.0, 7.0, 2.0, 8.0, 3.0, 4.0, 6.0];
        let g: Vec<f32> = (0..8).flat_map(|k| [2.0 * t0[k] + 5.0, other[k]]).collect();
        let s = check.score(&g, 0, 2);
        assert!(s < 0.5, "{s}");
        // a constant (black) view scores 0
        let g = [0.0; 16];
        assert_eq!(check.score(&g, 0, 2), 0.0);
    }

    #[test]
    fn a_smooth_change_of_light_keeps_the_score_and_noise_does_not_reach_it() {
        let u = 128;
        let mut rng = crate::rng::Rng::new(7);
        // normals spread over a hemisphere facing the camera, an albedo texture, shading
        // under the training light from the upper left
        let normals: Vec<f32> = (0..u)
            .flat_map(|_| {
                let (x, y) = (rng.symmetric(0.7), rng.symmetric(0.7));
                let z = (1.0f32 - x * x - y * y).max(0.05).sqrt();
                let l = (x * x + y * y + z * z).sqrt();
                [x / l, y / l, z / l]
            })
            .collect();
        let albedo: Vec<f32> = (0..u).map(|_| rng.range(0.4, 0.9)).collect();
        let shade = |k: usize, l: [f32; 3], amb: f32| {
            let n = &normals[3 * k..3 * k + 3];
            amb + (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0)
        };
        let t: Vec<f32> = (0..u)
            .map(|k| 100.0 * albedo[k] * shade(k, [-0.5, 0.5, 0.7], 0.3))
            .collect();
        let check = AppearanceCheck {
            points: stage(u, 0b1),
            expressions: vec![0],
            templates: t.clone(),
            normals: normals.clone(),
        };
        let plain = AppearanceCheck {
            normals: Vec::new(),
            ..check.clone()
        };
        // the same face lit from the lower right, brighter, with an offset
        let g: Vec<f32> = (0..u)
            .map(|k| 10.0 + 140.0 * albedo[k] * shade(k, [0.6, -0.4, 0.7], 0.4))
            .collect();
        let (relit, ncc) = (check.score(&g, 0, 1), plain.score(&g, 0, 1));
        // (a light from the other side, with attached shadows: beyond first order, so not 1)
        assert!(relit > 0.75, "relit {relit} (plain NCC {ncc})");
        assert!(relit > ncc + 0.3, "relit {relit}, plain NCC {ncc}");
        // the template itself scores 1
        assert!((check.score(&t, 0, 1) - 1.0).abs() < 1e-4);
        // noise stays far below the loss threshold: about √(4/128) = 0.18
        let mut worst = 0f32;
        for _ in 0..20 {
            let g: Vec<f32> = (0..u).map(|_| rng.range(0.0, 255.0)).collect();
            worst = worst.max(check.score(&g, 0, 1).abs());
        }
        assert!(worst < 0.4, "noise scores {worst}");
    }
}
