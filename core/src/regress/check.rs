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
//!
//! # Partial occlusion
//!
//! A hand on the cheek, a boom microphone or hair hides a region of one view. Scored whole,
//! that view fits poorly: a hand over a quarter of one view of ict-actor-b (the robustness
//! suite's `occlusion hand`) scores 0.58–0.68, so every frame was lost, although the
//! regressions tracked those frames to 1.6 × the clean error; and after
//! [`crate::track::TrackSettings::reseed_frames`] lost frames in a row each restart from
//! neutral put a spike in the track (up to 1.5 mm on the restarted frame). So where exactly
//! one view of several fits below [`OCCLUSION_BELOW`] while every other view fits at least
//! that well, that view is scored over its visible part. Its points fall into an
//! [`OCCLUSION_GRID`] × [`OCCLUSION_GRID`] grid over their neutral head-frame x and y; the
//! cell the fit explains worst (the largest mean squared residual) is left out and the view
//! refitted, again and again, up to [`OCCLUSION_MAX_SHARE`] of its points. Where what is left
//! fits at least [`OCCLUSION_FIT`], as well as a clean view, the view scores that correlation
//! less [`OCCLUSION_PENALTY`] × the share left out (the best over the steps), and
//! [`CheckScore::occluded`] is that share. The hand's view: 0.99 once 45 % of its points are
//! left out, so 0.83–0.86, confidence about 0.6, and no frame lost.
//!
//! What it does not pass: another camera rig's frames fit poorly in every view, and their
//! misfit is spread over the face (one view's rest fits 0.90 at 40 % left out, 0.95 at 50 %);
//! a covered (black) camera does not vary; a mono rig has no other view to vouch for the
//! face; and a flat occluder over the middle of every view hides both.

use serde::{Deserialize, Serialize};

use super::Stage;
use super::cascade::appearance_in;
use crate::camera::Camera;
use crate::imgproc::{Intensity, Plane, Views};

/// Points the appearance check samples.
pub const CHECK_POINTS: usize = 256;

/// Partial occlusion is tried for a view whose fit over every point it sees is below this
/// (the confidence ramp's top, [`crate::track::APPEARANCE_GOOD`]), while every other view
/// fits at least this well.
pub const OCCLUSION_BELOW: f32 = 0.9;

/// Cells along each axis of the grid that partial occlusion leaves out whole.
pub const OCCLUSION_GRID: usize = 4;

/// The largest share of a view's points that partial occlusion leaves out.
pub const OCCLUSION_MAX_SHARE: f32 = 0.5;

/// The correlation the rest of the view must reach once the hidden cells are left out: a
/// clean view's (a face's median 0.996, its 1 % quantile 0.97 on the robustness suite's
/// production model). Another camera rig's views, whose errors are spread over the face,
/// reach about 0.9 at 40 % left out.
pub const OCCLUSION_FIT: f32 = 0.95;

/// A partially occluded view scores its visible part's correlation less this × the share
/// left out: a hand over 45 % of one view's points scores about 0.84 (confidence 0.6)
/// against a clean view's 0.99.
pub const OCCLUSION_PENALTY: f32 = 0.35;

/// The check's score and, where one view was scored over its visible part, the share of
/// that view's points left out as hidden (0 otherwise).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CheckScore {
    /// In [0, 1]: the lowest view's correlation, or a partially occluded view's score.
    pub score: f32,
    /// In [0, OCCLUSION_MAX_SHARE].
    pub occluded: f32,
}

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
    /// the plain views) against template `e`'s (of [`Self::expressions`]) relit template:
    /// the lowest per-camera correlation with the best relit template (module
    /// documentation), in [0, 1]; 0 for a camera whose samples or template do not vary, or
    /// that sees fewer than 6 points. A check without normals (the unit tests build some)
    /// scores the plain correlation with the template. With `partial`, one view of several
    /// that fits poorly while the others fit well is scored over its visible part (module
    /// documentation, "Partial occlusion").
    pub fn score(&self, g: &[f32], e: usize, cams: usize, partial: bool) -> CheckScore {
        let u = self.points.points;
        let t = &self.templates[e * u * cams..(e + 1) * u * cams];
        let normals = self.normals.get(e * u * 3..(e + 1) * u * 3);
        // the lowest view, how many views fit below OCCLUSION_BELOW (and the last of them),
        // and the lowest of the views at or above it
        let mut worst = f32::INFINITY;
        let (mut below, mut poor) = (0usize, None);
        let mut others = f32::INFINITY;
        for c in 0..cams {
            let Some(f) = self.fit_view(g, t, normals, c, cams, None) else {
                continue;
            };
            worst = worst.min(f.r);
            if f.r < OCCLUSION_BELOW {
                below += 1;
                poor = Some((c, f));
            } else {
                others = others.min(f.r);
            }
        }
        if !worst.is_finite() {
            return CheckScore::default();
        }
        let whole = CheckScore {
            score: worst,
            occluded: 0.0,
        };
        match poor {
            Some((c, f)) if partial && below == 1 && others.is_finite() => {
                let p = self.partial_view(g, t, normals, c, cams, f);
                if p.score > worst {
                    CheckScore {
                        score: p.score.min(others),
                        occluded: p.occluded,
                    }
                } else {
                    whole
                }
            }
            _ => whole,
        }
    }

    /// Camera `c`'s score over its visible part, from its fit over every point it sees
    /// (`full`): the cells of [`OCCLUSION_GRID`] whose points the fit explains worst are
    /// left out one at a time, each time refitted, up to [`OCCLUSION_MAX_SHARE`] of the
    /// points; a fit of the rest of at least [`OCCLUSION_FIT`] scores its correlation less
    /// [`OCCLUSION_PENALTY`] × the share left out. The best such score, or `full`'s.
    fn partial_view(
        &self,
        g: &[f32],
        t: &[f32],
        normals: Option<&[f32]>,
        c: usize,
        cams: usize,
        full: Fit,
    ) -> CheckScore {
        const CELLS: usize = OCCLUSION_GRID * OCCLUSION_GRID;
        let grid = Grid::new(&self.points, c);
        let mut best = CheckScore {
            score: full.r,
            occluded: 0.0,
        };
        let (mut removed, mut hidden, mut fit) = (0u32, 0usize, full);
        loop {
            let (mut ssr, mut count) = ([0f64; CELLS], [0usize; CELLS]);
            for k in 0..self.points.points {
                let Some(cell) = grid.cell(&self.points, k) else {
                    continue;
                };
                if removed & (1 << cell) == 0 {
                    let r = fit.residual(g, t, normals, k, c, cams);
                    ssr[cell] += r * r;
                    count[cell] += 1;
                }
            }
            // the cell with the largest mean squared residual
            let Some(cell) = (0..CELLS)
                .filter(|&i| count[i] > 0)
                .max_by(|&a, &b| (ssr[a] / count[a] as f64).total_cmp(&(ssr[b] / count[b] as f64)))
            else {
                break;
            };
            if (hidden + count[cell]) as f32 > OCCLUSION_MAX_SHARE * full.n as f32 {
                break;
            }
            removed |= 1 << cell;
            hidden += count[cell];
            let Some(f) = self.fit_view(g, t, normals, c, cams, Some((&grid, removed))) else {
                break;
            };
            fit = f;
            let share = hidden as f32 / full.n as f32;
            let score = fit.r - OCCLUSION_PENALTY * share;
            if fit.r >= OCCLUSION_FIT && score > best.score {
                best = CheckScore {
                    score,
                    occluded: share,
                };
            }
        }
        best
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
        partial: bool,
        pos: &mut Vec<f32>,
        g: &mut Vec<f32>,
    ) -> CheckScore {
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
        self.score(g, e, cams.len(), partial)
    }

    /// The relit fit of camera `c`'s samples over the points it sees, less those in the
    /// cells of `removed` (a grid and a bit mask of its cells); None with fewer than K + 2
    /// points.
    #[allow(clippy::too_many_arguments)]
    fn fit_view(
        &self,
        g: &[f32],
        t: &[f32],
        normals: Option<&[f32]>,
        c: usize,
        cams: usize,
        removed: Option<(&Grid, u32)>,
    ) -> Option<Fit> {
        let u = self.points.points;
        // Sums for the least-squares fit of g by x = (t, t·nx, t·ny, t·nz) and a constant.
        let (mut n, mut sy, mut syy) = (0f64, 0f64, 0f64);
        let (mut sx, mut sxy, mut sxx) = ([0f64; K], [0f64; K], [[0f64; K]; K]);
        for k in 0..u {
            if self.points.visibility[k] & (1 << c) == 0 {
                continue;
            }
            if let Some((grid, mask)) = removed
                && grid
                    .cell(&self.points, k)
                    .is_some_and(|cell| mask & (1 << cell) != 0)
            {
                continue;
            }
            let y = g[k * cams + c] as f64;
            let x = regressors(t, normals, k, c, cams);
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
            return None;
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
        let (r, beta) = if vy > 1e-9 && vt > 1e-9 {
            relit_fit(a, bv, vy)
        } else {
            (0.0, [0.0; K])
        };
        let c0 = sy / n - (0..K).map(|i| beta[i] * sx[i] / n).sum::<f64>();
        Some(Fit {
            r,
            beta,
            c0,
            n: n as usize,
        })
    }
}

/// The relit templates' shapes: the template and the template times each normal component.
const K: usize = 4;

/// The least-squares fit of the samples by the relit templates, from the centred normal
/// equations `a β = b` and the samples' centred sum of squares `vy`: its correlation with
/// the samples R, in [0, 1], and β. Directions the points cannot tell apart (a flat patch's
/// constant normal, or no normals at all) are dropped by a small ridge, which also keeps `a`
/// positive definite.
fn relit_fit(a: [[f64; K]; K], b: [f64; K], vy: f64) -> (f32, [f64; K]) {
    let trace: f64 = (0..K).map(|i| a[i][i]).sum();
    // `a` is symmetric: its rows are its columns
    let m = glam::DMat4::from_cols_array_2d(&a)
        + glam::DMat4::from_diagonal(glam::DVec4::splat(1e-6 * trace.max(1e-12)));
    let b = glam::DVec4::from_array(b);
    let beta = m.inverse() * b;
    // explained sum of squares β·b
    let explained = beta.dot(b);
    if !explained.is_finite() || !beta.is_finite() {
        return (0.0, [0.0; K]);
    }
    (
        (explained / vy).clamp(0.0, 1.0).sqrt() as f32,
        beta.to_array(),
    )
}

/// One view's relit fit: its correlation R with the samples, the coefficients of the relit
/// templates and the constant, and the points it is over.
#[derive(Clone, Copy, Debug)]
struct Fit {
    r: f32,
    beta: [f64; K],
    c0: f64,
    n: usize,
}

impl Fit {
    /// Point `k`'s sample in camera `c` less the fit's value there.
    fn residual(
        &self,
        g: &[f32],
        t: &[f32],
        normals: Option<&[f32]>,
        k: usize,
        c: usize,
        cams: usize,
    ) -> f64 {
        let x = regressors(t, normals, k, c, cams);
        g[k * cams + c] as f64 - self.c0 - (0..K).map(|i| self.beta[i] * x[i]).sum::<f64>()
    }
}

/// Point `k`'s relit templates in camera `c`: t, t·nₓ, t·n_y, t·n_z.
fn regressors(t: &[f32], normals: Option<&[f32]>, k: usize, c: usize, cams: usize) -> [f64; K] {
    let tv = t[k * cams + c] as f64;
    let n = normals.map_or([0.0; 3], |nm| {
        [nm[3 * k] as f64, nm[3 * k + 1] as f64, nm[3 * k + 2] as f64]
    });
    [tv, tv * n[0], tv * n[1], tv * n[2]]
}

/// The [`OCCLUSION_GRID`]² cells over the neutral head-frame x and y of the points one camera
/// sees (its bounding box split evenly), which partial occlusion leaves out whole: a hand or
/// a microphone hides a region, not scattered points.
struct Grid {
    c: usize,
    x0: f32,
    y0: f32,
    /// Cells per mm along x and y.
    sx: f32,
    sy: f32,
}

impl Grid {
    fn new(points: &Stage, c: usize) -> Self {
        let u = points.points;
        let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for k in (0..u).filter(|&k| points.visibility[k] & (1 << c) != 0) {
            let (x, y) = (points.pos0[k], points.pos0[u + k]);
            (x0, x1) = (x0.min(x), x1.max(x));
            (y0, y1) = (y0.min(y), y1.max(y));
        }
        let n = OCCLUSION_GRID as f32;
        Grid {
            c,
            x0,
            y0,
            sx: n / (x1 - x0).max(1e-3),
            sy: n / (y1 - y0).max(1e-3),
        }
    }

    /// Point `k`'s cell, `None` where camera `c` does not see it.
    fn cell(&self, points: &Stage, k: usize) -> Option<usize> {
        if points.visibility[k] & (1 << self.c) == 0 {
            return None;
        }
        let u = points.points;
        let at =
            |v: f32, v0: f32, s: f32| (((v - v0) * s).max(0.0) as usize).min(OCCLUSION_GRID - 1);
        Some(
            at(points.pos0[k], self.x0, self.sx)
                + OCCLUSION_GRID * at(points.pos0[u + k], self.y0, self.sy),
        )
    }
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
        assert!((check.score(&g, 0, 2, true).score - 1.0).abs() < 1e-4);
        // camera 1 shows something else: the worst camera decides
        let other = [5.0, 1.0, 7.0, 2.0, 8.0, 3.0, 4.0, 6.0];
        let g: Vec<f32> = (0..8).flat_map(|k| [2.0 * t0[k] + 5.0, other[k]]).collect();
        let s = check.score(&g, 0, 2, true).score;
        assert!(s < 0.5, "{s}");
        // a constant (black) view scores 0
        let g = [0.0; 16];
        assert_eq!(check.score(&g, 0, 2, true).score, 0.0);
    }

    #[test]
    fn a_smooth_change_of_light_keeps_the_score_and_noise_does_not_reach_it() {
        let u = 128;
        let mut rng = crate::rng::Rng::new(7);
        // normals spread over a hemisphere facing the camera, an albedo texture, shading
        // under the training light from the upper left
        let normals = facing_normals(&mut rng, u, 0.7);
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
        let (relit, ncc) = (
            check.score(&g, 0, 1, true).score,
            plain.score(&g, 0, 1, true).score,
        );
        // (a light from the other side, with attached shadows: beyond first order, so not 1)
        assert!(relit > 0.75, "relit {relit} (plain NCC {ncc})");
        assert!(relit > ncc + 0.3, "relit {relit}, plain NCC {ncc}");
        // the template itself scores 1
        assert!((check.score(&t, 0, 1, true).score - 1.0).abs() < 1e-4);
        // noise stays far below the loss threshold: about √(4/128) = 0.18
        let mut worst = 0f32;
        for _ in 0..20 {
            let g: Vec<f32> = (0..u).map(|_| rng.range(0.0, 255.0)).collect();
            worst = worst.max(check.score(&g, 0, 1, true).score.abs());
        }
        assert!(worst < 0.4, "noise scores {worst}");
    }

    /// `u` unit normals (`[u][3]`) spread over a hemisphere facing the camera: x and y drawn
    /// in ±`spread`, z towards the camera.
    fn facing_normals(rng: &mut crate::rng::Rng, u: usize, spread: f32) -> Vec<f32> {
        (0..u)
            .flat_map(|_| {
                let (x, y) = (rng.symmetric(spread), rng.symmetric(spread));
                let z = (1.0f32 - x * x - y * y).max(0.05).sqrt();
                let l = (x * x + y * y + z * z).sqrt();
                [x / l, y / l, z / l]
            })
            .collect()
    }

    /// A stage of `side`² points on a grid 10 mm apart in head-frame x and y, seen by
    /// cameras `vis`.
    fn grid_stage(side: usize, vis: u8) -> Stage {
        let u = side * side;
        let mut pos0 = vec![0.0; 3 * u];
        for k in 0..u {
            pos0[k] = (k % side) as f32 * 10.0;
            pos0[u + k] = (k / side) as f32 * 10.0;
        }
        Stage {
            pos0,
            ..stage(u, vis)
        }
    }

    /// Two views of a textured 12 × 12 grid: view 0 as the template under another gain and
    /// offset; view 1 likewise except at the points `hide` picks, which show a bright
    /// occluder with a little texture of its own.
    fn occluded_views(hide: impl Fn(usize, f32, f32) -> bool) -> (AppearanceCheck, Vec<f32>) {
        let side = 12;
        let u = side * side;
        let mut rng = crate::rng::Rng::new(11);
        let normals = facing_normals(&mut rng, u, 0.6);
        let templates: Vec<f32> = (0..2 * u).map(|_| rng.range(40.0, 140.0)).collect();
        let check = AppearanceCheck {
            points: grid_stage(side, 0b11),
            expressions: vec![0],
            templates: templates.clone(),
            normals,
        };
        let mut g = vec![0.0; 2 * u];
        for k in 0..u {
            let (x, y) = (check.points.pos0[k], check.points.pos0[u + k]);
            g[2 * k] = 2.0 * templates[2 * k] + 5.0;
            g[2 * k + 1] = if hide(k, x, y) {
                200.0 + rng.symmetric(3.0)
            } else {
                1.5 * templates[2 * k + 1] - 3.0
            };
        }
        (check, g)
    }

    #[test]
    fn a_region_hidden_in_one_view_lowers_the_score_without_losing_the_face() {
        // a quarter of view 1 hidden: x and y below 55 mm, four of the grid's 16 cells
        let (check, g) = occluded_views(|_, x, y| x < 55.0 && y < 55.0);
        let whole = check.score(&g, 0, 2, false);
        assert!(whole.score < 0.75, "whole {whole:?}");
        assert_eq!(whole.occluded, 0.0);
        let part = check.score(&g, 0, 2, true);
        // the rest fits exactly: 1 − 0.35 × 0.25
        let want = 1.0 - OCCLUSION_PENALTY * 0.25;
        assert!((part.score - want).abs() < 0.01, "{part:?}, want {want}");
        assert!((part.occluded - 0.25).abs() < 1e-6, "{part:?}");
        // below a clean view's 1, well above the confidence ramp's foot (0.75)
        assert!(part.score > 0.8 && part.score < 0.95, "{part:?}");
        // with both views hidden alike there is no clean view to vouch for the face
        let (check2, mut g2) = occluded_views(|_, x, y| x < 55.0 && y < 55.0);
        for k in 0..144 {
            let (x, y) = (check2.points.pos0[k], check2.points.pos0[144 + k]);
            if x < 55.0 && y < 55.0 {
                g2[2 * k] = 200.0;
            }
        }
        assert_eq!(
            check2.score(&g2, 0, 2, true),
            check2.score(&g2, 0, 2, false)
        );
        // a mono view of the hidden camera alone: nothing vouches for it either
        let mono = AppearanceCheck {
            points: grid_stage(12, 0b1),
            expressions: vec![0],
            templates: (0..144).map(|k| check.templates[2 * k + 1]).collect(),
            normals: check.normals.clone(),
        };
        let g1: Vec<f32> = (0..144).map(|k| g[2 * k + 1]).collect();
        assert_eq!(mono.score(&g1, 0, 1, true), mono.score(&g1, 0, 1, false));
    }

    #[test]
    fn misfits_spread_over_the_view_are_not_taken_for_an_occluder() {
        // a quarter of view 1's points, scattered over the whole view, show something else
        let (check, g) = occluded_views(|k, _, _| (k.wrapping_mul(2_654_435_761) >> 7) % 4 == 0);
        let whole = check.score(&g, 0, 2, false);
        assert!(whole.score < 0.75, "{whole:?}");
        assert_eq!(check.score(&g, 0, 2, true), whole);
        // and a view that fits well everywhere is scored whole
        let (check, g) = occluded_views(|_, _, _| false);
        let s = check.score(&g, 0, 2, true);
        assert!((s.score - 1.0).abs() < 1e-4 && s.occluded == 0.0, "{s:?}");
    }
}
