//! The appearance check: does the tracked state explain the images?
//!
//! The regression always returns a state, whatever it is shown: a black frame, noise, a
//! test pattern or the wrong camera rig all come out as some face, and the spread of the
//! regressions barely moves. The check compares what the cameras see at the tracked state
//! with what the training images showed there.
//!
//! At training, [`CHECK_POINTS`] points are drawn on the rig's surface like a stage's
//! sample points (visible on the neutral). For every distinct training expression, each
//! point's feature value (intensity, after the model's [`crate::imgproc::Intensity`] map)
//! in each camera is averaged over the training images of that expression, sampled at their
//! true states: a template of what the face looks like there.
//!
//! Online, the points are deformed by the tracked weights, moved by the tracked rig
//! transform, projected and sampled, and compared with the template of the training
//! expression nearest the tracked one: per camera, the normalised cross-correlation (NCC)
//! over the points that camera sees. The score is the lowest over the cameras, so one
//! frozen, covered or misplaced view is enough to lower it. NCC ignores a gain and an offset
//! of the whole view (exposure, light strength); a face that is not there, or not where the
//! state says, scores near 0.

use serde::{Deserialize, Serialize};

use super::Stage;
use super::cascade::appearance;
use crate::camera::Camera;
use crate::imgproc::{Intensity, Views};

/// Points the appearance check samples.
pub const CHECK_POINTS: usize = 256;

/// The check's points and templates, stored in the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AppearanceCheck {
    /// The points, as a stage without ferns.
    pub points: Stage,
    /// Templates `[e][u][c]`, one per distinct training expression (the model's
    /// `expressions` order); 0 where a point is not visible in a camera.
    pub templates: Vec<f32>,
}

impl AppearanceCheck {
    /// Templates per expression from training images: `samples` yields (expression index,
    /// true flat state, views) for every training pair.
    pub fn build<'a>(
        points: Stage,
        cams: &[Camera],
        level: u32,
        intensity: Intensity,
        expressions: usize,
        samples: impl Iterator<Item = (usize, &'a [f32], &'a Views)>,
    ) -> Self {
        let nc = cams.len();
        let width = points.points * nc;
        let mut sum = vec![0f64; expressions * width];
        let mut count = vec![0usize; expressions];
        let (mut pos, mut g) = (Vec::new(), vec![0f32; width]);
        for (e, state, views) in samples {
            if e >= expressions {
                continue;
            }
            appearance(
                &points, cams, level, intensity, state, views, &mut pos, &mut g,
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
        AppearanceCheck { points, templates }
    }

    pub fn expressions(&self, cams: usize) -> usize {
        self.templates.len() / (self.points.points * cams).max(1)
    }

    /// The check's score for appearance `g` (`[u][c]`, as [`appearance`] samples it) against
    /// expression `e`'s template: the lowest per-camera NCC, in [−1, 1] (0 for a camera whose
    /// samples or template do not vary).
    pub fn score(&self, g: &[f32], e: usize, cams: usize) -> f32 {
        let u = self.points.points;
        let t = &self.templates[e * u * cams..(e + 1) * u * cams];
        let mut worst = f32::INFINITY;
        for c in 0..cams {
            let (mut n, mut sg, mut st, mut sgg, mut stt, mut sgt) =
                (0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
            for k in 0..u {
                if self.points.visibility[k] & (1 << c) == 0 {
                    continue;
                }
                let (a, b) = (g[k * cams + c] as f64, t[k * cams + c] as f64);
                n += 1.0;
                sg += a;
                st += b;
                sgg += a * a;
                stt += b * b;
                sgt += a * b;
            }
            if n < 2.0 {
                continue;
            }
            let vg = sgg - sg * sg / n;
            let vt = stt - st * st / n;
            let cov = sgt - sg * st / n;
            let ncc = if vg > 1e-9 && vt > 1e-9 {
                (cov / (vg * vt).sqrt()) as f32
            } else {
                0.0
            };
            worst = worst.min(ncc);
        }
        if worst.is_finite() { worst } else { 0.0 }
    }

    /// Samples the check's points under flat `state` from `views` into `g`, and scores them
    /// against expression `e` (see [`Self::score`]).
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
        appearance(&self.points, cams, level, intensity, state, views, pos, g);
        self.score(g, e, cams.len())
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
    fn ncc_ignores_gain_and_offset_and_takes_the_worst_camera() {
        let check = AppearanceCheck {
            points: stage(4, 0b11),
            // one expression, cameras interleaved: [u][c]
            templates: vec![10.0, 1.0, 20.0, 2.0, 30.0, 3.0, 40.0, 4.0],
        };
        // camera 0: 2·t + 5 (NCC 1); camera 1: reversed (NCC −1)
        let g = [25.0, 4.0, 45.0, 3.0, 65.0, 2.0, 85.0, 1.0];
        assert!((check.score(&g, 0, 2) + 1.0).abs() < 1e-5);
        let g = [25.0, 1.0, 45.0, 2.0, 65.0, 3.0, 85.0, 4.0];
        assert!((check.score(&g, 0, 2) - 1.0).abs() < 1e-5);
        // a constant (black) view scores 0
        let g = [0.0; 8];
        assert_eq!(check.score(&g, 0, 2), 0.0);
    }
}
