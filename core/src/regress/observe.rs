//! Observability: how well each blendshape can be seen from the camera rig, measured at
//! training time on renders not in the training set, and stored in the model.
//!
//! The validation states ([`validation_states`]) hold every blendshape alone at 0.5 and at 1.0
//! under a rig transform drawn within half the trained shake range, plus two neutral
//! faces; the renderer draws them with sensor noise seeds the training set never used, under
//! the stage light and, for a design with drawn lights, once more under those
//! ([`crate::dataset::design::validation_lighting`]), so that the noise floors hold the noise
//! of other lights as well as the stage's. Each
//! one is tracked as a static hold from a fresh start (neutral at identity), as
//! `rigrender weights=…` would stream it, over [`SETTLE_FRAMES`] frames, and the last estimate
//! is kept. For blendshape j:
//! - `response`: the mean estimate of j where j is at 1.0, minus its mean estimate where j is
//!   0 (the other validation frames);
//! - `pearson`: the correlation of j's estimate with its truth over all validation frames;
//! - `observed`: response ≥ [`MIN_RESPONSE`] and r ≥ [`MIN_PEARSON`];
//! - `floor`: the regression's noise floor for j, the [`FLOOR_QUANTILE`] quantile of j's
//!   estimate (clamped to [0, 1]) over the validation frames where j's truth is 0: what j
//!   reads when it is not there (its noise, and what other shapes leak into it).
//!
//! Tracking gates each output weight by its floor τ ([`crate::track::noise_gate`],
//! `TrackSettings::noise_floor`): readings within the noise go to 0, readings of 2τ or more
//! stream unchanged, with a smooth knee between.
//!
//! A blendshape the cameras cannot see (its motion falls outside what the sample points and
//! views can resolve) would only ever stream the regression's noise: tracking holds it at 0
//! and the model lists it as unobserved (`ferncap model info`).

use std::sync::Arc;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::Model;
use crate::dataset::design::Design;
use crate::imgproc::Views;
use crate::rng::Rng;
use crate::state::FaceState;
use crate::track::{TrackSettings, Tracker};
use crate::{Error, Result};

/// Frames a validation hold is tracked for before it is read.
pub const SETTLE_FRAMES: usize = 8;
/// The least response (estimate at 1 minus estimate at 0) of an observed blendshape.
pub const MIN_RESPONSE: f32 = 0.4;
/// The least correlation with the truth of an observed blendshape.
pub const MIN_PEARSON: f32 = 0.7;
/// The quantile of a blendshape's absent readings taken as its noise floor.
pub const FLOOR_QUANTILE: f32 = 0.95;
/// The weights every blendshape is validated at.
pub const VALIDATION_WEIGHTS: [f32; 2] = [0.5, 1.0];

/// One blendshape's observability.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observability {
    pub name: String,
    /// Mean estimate at weight 1 minus mean estimate at weight 0.
    pub response: f32,
    /// Correlation of the estimate with the truth over the validation frames.
    pub pearson: f32,
    pub observed: bool,
    /// Noise floor τ, weight units ([`FLOOR_QUANTILE`] of the estimate where the truth is 0).
    pub floor: f32,
}

/// The validation states of `design` for `blendshapes` blendshapes: two neutral faces, then
/// every blendshape at each of [`VALIDATION_WEIGHTS`], each under a rig transform within half
/// the design's shake ranges (`depth_axis`: the camera rig's).
pub fn validation_states(blendshapes: usize, design: &Design, depth_axis: Vec3) -> Vec<FaceState> {
    let mut half = design.clone();
    half.rotation_deg *= 0.5;
    half.lateral_mm *= 0.5;
    half.depth_mm *= 0.5;
    let mut rng = Rng::new(design.seed ^ 0x00B5_E4FE);
    let mut out = Vec::with_capacity(2 + blendshapes * VALIDATION_WEIGHTS.len());
    let mut push = |weights: Vec<f32>, rng: &mut Rng| {
        let (rotation, translation) = half.sample_transform(rng, depth_axis);
        out.push(FaceState {
            weights,
            rotation,
            translation,
        });
    };
    for _ in 0..2 {
        push(vec![0.0; blendshapes], &mut rng);
    }
    for j in 0..blendshapes {
        for &v in &VALIDATION_WEIGHTS {
            let mut w = vec![0.0; blendshapes];
            w[j] = v;
            push(w, &mut rng);
        }
    }
    // A design with drawn lights validates every state twice: under the stage light, then
    // under the drawn lights in turn ([`crate::dataset::design::validation_lighting`]), so
    // the noise floors hold the noise of other lights too.
    if design.illuminations > 1 {
        let again = out.clone();
        out.extend(again);
    }
    out
}

/// Measures every blendshape's observability on validation frames (states and their views
/// at the model's sampling level), tracking with `track` settings but without the model's
/// stored observability (every blendshape free).
pub fn measure(
    model: &Model,
    states: &[FaceState],
    views: &[Views],
    track: TrackSettings,
) -> Result<Vec<Observability>> {
    let b = model.blendshapes.len();
    if states.len() != views.len() || states.is_empty() {
        return Err(Error::invalid(
            "observability",
            format!(
                "needs one view set per validation state ({} states, {} view sets)",
                states.len(),
                views.len()
            ),
        ));
    }
    if let Some(s) = states.iter().find(|s| s.weights.len() != b) {
        return Err(Error::invalid(
            "observability",
            format!(
                "a validation state has {} weights for {b} blendshapes",
                s.weights.len()
            ),
        ));
    }
    let mut free = model.clone();
    free.observability.clear();
    let mut tracker = Tracker::new(Arc::new(free), track)?;
    let mut est = Vec::with_capacity(states.len());
    for v in views {
        tracker.reset();
        let mut last = Vec::new();
        for _ in 0..SETTLE_FRAMES {
            last.clone_from(&tracker.track_views(v).state.weights);
        }
        est.push(last);
    }
    Ok(score(&model.blendshapes, states, &est))
}

/// Scores estimates against validation truths (see the module doc).
pub fn score(names: &[String], truth: &[FaceState], est: &[Vec<f32>]) -> Vec<Observability> {
    (0..names.len())
        .map(|j| {
            let t: Vec<f32> = truth.iter().map(|s| s.weights[j]).collect();
            let e: Vec<f32> = est.iter().map(|w| w[j]).collect();
            let mean_where = |f: &dyn Fn(f32) -> bool| {
                let v: Vec<f32> = t
                    .iter()
                    .zip(&e)
                    .filter(|(tv, _)| f(**tv))
                    .map(|(_, ev)| *ev)
                    .collect();
                v.iter().sum::<f32>() / v.len().max(1) as f32
            };
            let response = mean_where(&|v| v >= 0.999) - mean_where(&|v| v.abs() < 1e-6);
            let pearson = crate::eval::weights::pearson(&t, &e).unwrap_or(0.0);
            let mut absent: Vec<f32> = t
                .iter()
                .zip(&e)
                .filter(|(tv, _)| tv.abs() < 1e-6)
                .map(|(_, ev)| ev.clamp(0.0, 1.0))
                .collect();
            absent.sort_by(f32::total_cmp);
            let floor = if absent.is_empty() {
                0.0
            } else {
                let k = ((absent.len() - 1) as f32 * FLOOR_QUANTILE).round() as usize;
                absent[k.min(absent.len() - 1)]
            };
            Observability {
                name: names[j].clone(),
                response,
                pearson,
                observed: response >= MIN_RESPONSE && pearson >= MIN_PEARSON,
                floor,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::design::DesignKind;

    #[test]
    fn validation_states_cover_every_shape() {
        let d = Design::new(DesignKind::Basic);
        let s = validation_states(4, &d, Vec3::NEG_Z);
        assert_eq!(s.len(), 2 + 4 * 2);
        for j in 0..4 {
            for v in VALIDATION_WEIGHTS {
                assert!(s.iter().any(|st| st.weights[j] == v
                    && st.weights.iter().filter(|w| **w != 0.0).count() == 1));
            }
        }
        for st in &s {
            assert!(st.rotation.angle_between(glam::Quat::IDENTITY).to_degrees() <= 1.5 * 3.0);
            assert!(st.translation.length() <= 0.5 * (2.0 * 16.0f32 + 64.0).sqrt() + 1e-3);
        }
    }

    #[test]
    fn a_lit_design_validates_each_state_under_the_stage_light_and_a_drawn_one() {
        use crate::dataset::design::validation_lighting;
        let d = Design::new(DesignKind::Lit);
        assert!(d.illuminations > 1);
        let s = validation_states(4, &d, Vec3::NEG_Z);
        let n = 2 + 4 * 2;
        assert_eq!(s.len(), 2 * n);
        assert_eq!(s[..n], s[n..], "the second half repeats the states");
        // first half under the stage light, the second under drawn lights in turn
        let lights: Vec<usize> = (0..2 * n)
            .map(|v| validation_lighting(v, 2 * n, 30))
            .collect();
        assert!(lights[..n].iter().all(|&l| l == 0));
        assert_eq!(lights[n..].to_vec(), (1..=n).collect::<Vec<_>>());
        assert_eq!(validation_lighting(n + 40, 2 * n, 30), 1 + 40 % 29);
        // one lighting (basic): every render under it
        assert!((0..n).all(|v| validation_lighting(v, n, 1) == 0));
    }

    #[test]
    fn a_shape_that_never_responds_is_unobserved() {
        let names: Vec<String> = vec!["seen".into(), "unseen".into()];
        let d = Design::new(DesignKind::Basic);
        let truth = validation_states(2, &d, Vec3::NEG_Z);
        // the estimate follows shape 0 and returns noise for shape 1
        let est: Vec<Vec<f32>> = truth
            .iter()
            .enumerate()
            .map(|(i, s)| vec![0.9 * s.weights[0], 0.1 * ((i % 3) as f32)])
            .collect();
        let o = score(&names, &truth, &est);
        assert!(o[0].observed && (o[0].response - 0.9).abs() < 1e-5 && o[0].pearson > 0.99);
        assert!(!o[1].observed && o[1].response.abs() < 0.2, "{:?}", o[1]);
        // floors: shape 0 reads exactly 0 where absent; shape 1's absent readings are
        // 0, 0.1 and 0.2 in turn, so its 95 % quantile is 0.2
        assert_eq!(o[0].floor, 0.0);
        assert!((o[1].floor - 0.2).abs() < 1e-6, "{}", o[1].floor);
    }
}
