//! Loss of tracking as a detector: how well the tracker's confidence separates frames that
//! show the actor's face as the model expects it from frames that do not.
//!
//! Positive frames are a test performance rendered through the model's cameras. Negative
//! frames are what a stage feeds a tracker when something is wrong, each a run of
//! [`NEGATIVE_FRAMES`] frames that starts from a tracked face (so the tracker carries a good
//! state into them, as live):
//! - `black`, `white`: a covered or blown-out camera;
//! - `noise`: uniform noise (no signal);
//! - `bars`: a test pattern (vertical bars and a checkerboard);
//! - `other-rig`: the face through another camera rig (helmet-narrow into a helmet-wide
//!   model, or the reverse);
//! - `frozen`: the last view repeats one old frame while the face moves on;
//! - `occluded`: a large flat occluder over the middle of every view (a hand, a mic).
//!
//! The first [`SETTLE_FRAMES`] frames of each negative run are not scored: a detector is
//! allowed a few frames to notice. After each run the face comes back for up to
//! [`RECOVERY_FRAMES`] frames, to measure how soon tracking recovers (those frames are not
//! scored either).
//!
//! Reported: per class, the mean confidence, the distribution of the appearance check's NCC
//! (min, 1st percentile, median, 99th percentile, max), the fraction of frames still
//! reported as `tracking = true` (the false positives at the tracker's threshold), the frame
//! of the run on which tracking was first reported lost and the frames the face then took to
//! be tracked again; over all, the ROC area of the confidence (positives against every
//! negative class) and the false-positive and true-positive rates at the threshold.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::camera::CameraRig;
use crate::dataset::performance::Performance;
use crate::regress::Model;
use crate::render::{Lighting, RenderSettings, Renderer};
use crate::rig::{DeformedMesh, Rig};
use crate::rng::Rng;
use crate::track::{TrackSettings, Tracker};
use crate::{Error, Result};

/// Frames of each negative run.
pub const NEGATIVE_FRAMES: usize = 30;
/// Frames at the start of a negative run that are not scored.
pub const SETTLE_FRAMES: usize = 3;
/// Face frames after a negative run in which tracking must come back.
pub const RECOVERY_FRAMES: usize = 30;
/// The negative classes.
pub const CLASSES: [&str; 7] = [
    "black",
    "white",
    "noise",
    "bars",
    "other-rig",
    "frozen",
    "occluded",
];

/// One class's figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassReport {
    pub class: String,
    pub frames: usize,
    pub mean_confidence: f32,
    pub mean_appearance: f32,
    /// The appearance NCC of the scored frames: min, 1st percentile, median, 99th
    /// percentile, max.
    pub appearance_quantiles: [f32; 5],
    /// Fraction of scored frames with `tracking = true`.
    pub tracking_rate: f32,
    /// Negative runs: the first frame of the run (0-based) reported with `tracking = false`;
    /// `None` when tracking was never lost.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lost_at: Option<usize>,
    /// Negative runs: face frames after the run until one is reported with `tracking =
    /// true` (1: the first); `None` when it did not recover within [`RECOVERY_FRAMES`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recovered_after: Option<usize>,
    #[serde(skip)]
    appearances: Vec<f32>,
}

/// The detector's figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossReport {
    pub threshold: f32,
    pub positives: ClassReport,
    pub negatives: Vec<ClassReport>,
    /// Area under the ROC curve of the confidence.
    pub roc_auc: f32,
    /// Over all negative frames: the fraction reported as tracking.
    pub false_positive_rate: f32,
    /// Over the positive frames: the fraction reported as tracking.
    pub true_positive_rate: f32,
    /// (confidence, is-positive) of every scored frame, for plots.
    #[serde(skip)]
    pub scores: Vec<(f32, bool)>,
}

/// Area under the ROC curve: the probability that a random positive scores above a random
/// negative (ties count half).
pub fn roc_auc(scores: &[(f32, bool)]) -> f32 {
    let mut s: Vec<(f32, bool)> = scores.to_vec();
    s.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (np, nn) = (
        s.iter().filter(|x| x.1).count() as f64,
        s.iter().filter(|x| !x.1).count() as f64,
    );
    if np == 0.0 || nn == 0.0 {
        return f32::NAN;
    }
    // rank sum of the positives, average ranks for ties
    let mut rank_sum = 0f64;
    let mut i = 0;
    while i < s.len() {
        let mut j = i;
        while j < s.len() && s[j].0 == s[i].0 {
            j += 1;
        }
        let avg = (i + j + 1) as f64 / 2.0;
        rank_sum += avg * s[i..j].iter().filter(|x| x.1).count() as f64;
        i = j;
    }
    ((rank_sum - np * (np + 1.0) / 2.0) / (np * nn)) as f32
}

/// Runs the detector experiment: `perf` (positives, rendered under `lighting`) and every
/// negative class; `other_cams` renders the other-rig class.
pub fn run(
    model: Arc<Model>,
    rig: &Rig,
    perf: &Performance,
    lighting: &Lighting,
    other_cams: &CameraRig,
    track: TrackSettings,
) -> Result<LossReport> {
    if model.blendshapes != rig.blendshape_names() {
        return Err(Error::invalid(
            "loss experiment",
            "the model was trained on another rig",
        ));
    }
    let cams = model.cameras.clone();
    if other_cams.view_size() != cams.view_size() || other_cams.len() != cams.len() {
        return Err(Error::invalid(
            "loss experiment",
            format!(
                "the other camera rig {} must have the model's view count and size",
                other_cams.name
            ),
        ));
    }
    let perf = perf.for_rig(&rig.blendshape_names())?;
    let (w, h) = cams.view_size();
    let (w, h) = (w as usize, h as usize);
    let len = w * h * cams.len();
    let mut renderer = Renderer::new();
    let mut mesh = DeformedMesh::default();
    let settings = RenderSettings::default();
    let mut render = |i: usize, through: &CameraRig, out: &mut Vec<u8>| {
        out.resize(len, 0);
        let s = perf.state(i % perf.len());
        rig.deform(&s.weights, &mut mesh);
        renderer.render(
            rig,
            &mesh,
            &s.pose(),
            through,
            lighting,
            &settings,
            0x5EED_0000 + i as u64 * 7,
            out,
        );
    };
    let mut tracker = Tracker::new(model.clone(), track)?;
    let threshold = track.min_confidence;
    let mut scores = Vec::new();
    let mut frame = Vec::new();
    let mut report = LossReport {
        threshold,
        ..Default::default()
    };
    // positives: the whole performance, tracked in order
    let mut pos = ClassReport {
        class: "face".into(),
        ..Default::default()
    };
    for i in 0..perf.len() {
        render(i, &cams, &mut frame);
        let r = tracker.track_frame(&frame)?;
        if i >= SETTLE_FRAMES {
            add(&mut pos, r.confidence, r.appearance, r.tracking);
            scores.push((r.confidence, true));
        }
    }
    finish(&mut pos);
    // negatives: each run starts after a few good frames at a different place
    let mut rng = Rng::new(0x1055);
    let mut frozen = Vec::new();
    for (k, class) in CLASSES.iter().enumerate() {
        let start = (k * 97) % perf.len().max(1);
        tracker.reset();
        for i in start..start + 10 {
            render(i, &cams, &mut frame);
            tracker.track_frame(&frame)?;
        }
        let mut rep = ClassReport {
            class: class.to_string(),
            ..Default::default()
        };
        let mut lost_at = None;
        for f in 0..NEGATIVE_FRAMES {
            let i = start + 10 + f;
            match *class {
                "black" => frame.iter_mut().for_each(|p| *p = 0),
                "white" => frame.iter_mut().for_each(|p| *p = 255),
                "noise" => frame
                    .iter_mut()
                    .for_each(|p| *p = (rng.next_u64() >> 56) as u8),
                "bars" => bars(&mut frame, w, h, cams.len()),
                "other-rig" => render(i, other_cams, &mut frame),
                "frozen" => {
                    render(i, &cams, &mut frame);
                    let last = (cams.len() - 1) * w * h;
                    if f == 0 {
                        frozen = frame[last..].to_vec();
                    }
                    frame[last..].copy_from_slice(&frozen);
                }
                _ => {
                    render(i, &cams, &mut frame);
                    occlude(&mut frame, w, h, cams.len(), &mut rng);
                }
            }
            let r = tracker.track_frame(&frame)?;
            if !r.tracking && lost_at.is_none() {
                lost_at = Some(f);
            }
            if f >= SETTLE_FRAMES {
                add(&mut rep, r.confidence, r.appearance, r.tracking);
                scores.push((r.confidence, false));
            }
        }
        rep.lost_at = lost_at;
        for k in 0..RECOVERY_FRAMES {
            render(start + 10 + NEGATIVE_FRAMES + k, &cams, &mut frame);
            if tracker.track_frame(&frame)?.tracking {
                rep.recovered_after = Some(k + 1);
                break;
            }
        }
        finish(&mut rep);
        report.negatives.push(rep);
    }
    let negatives: usize = report.negatives.iter().map(|r| r.frames).sum();
    report.false_positive_rate = report
        .negatives
        .iter()
        .map(|r| r.tracking_rate * r.frames as f32)
        .sum::<f32>()
        / negatives.max(1) as f32;
    report.true_positive_rate = pos.tracking_rate;
    report.positives = pos;
    report.roc_auc = roc_auc(&scores);
    report.scores = scores;
    Ok(report)
}

fn add(r: &mut ClassReport, confidence: f32, appearance: f32, tracking: bool) {
    r.frames += 1;
    r.mean_confidence += confidence;
    r.mean_appearance += appearance;
    r.appearances.push(appearance);
    r.tracking_rate += tracking as u8 as f32;
}

fn finish(r: &mut ClassReport) {
    let n = r.frames.max(1) as f32;
    r.mean_confidence /= n;
    r.mean_appearance /= n;
    r.tracking_rate /= n;
    r.appearances.sort_by(f32::total_cmp);
    r.appearance_quantiles = [0.0, 0.01, 0.5, 0.99, 1.0].map(|q| quantile(&r.appearances, q));
}

/// The `q` quantile of sorted `v` (linear between ranks); NaN when empty.
pub fn quantile(v: &[f32], q: f32) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f32;
    let (i, f) = (x.floor() as usize, x.fract());
    let j = (i + 1).min(v.len() - 1);
    v[i] + f * (v[j] - v[i])
}

/// Vertical grey bars over the top half of each view, a checkerboard below.
fn bars(frame: &mut [u8], w: usize, h: usize, views: usize) {
    for v in 0..views {
        for y in 0..h {
            for x in 0..w {
                let val = if y < h / 2 {
                    (x * 8 / w.max(1)) as u32 * 255 / 7
                } else if ((x / 40) + (y / 40)) % 2 == 0 {
                    235
                } else {
                    16
                };
                frame[(v * h + y) * w + x] = val as u8;
            }
        }
    }
}

/// A flat occluder (mid grey with slight noise) over the middle 60 % × 60 % of each view.
fn occlude(frame: &mut [u8], w: usize, h: usize, views: usize, rng: &mut Rng) {
    for v in 0..views {
        for y in h / 5..h * 4 / 5 {
            for x in w / 5..w * 4 / 5 {
                frame[(v * h + y) * w + x] = 110 + (rng.next_u64() >> 60) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roc_area_of_known_scores() {
        // perfectly separated
        let s = [(0.9, true), (0.8, true), (0.1, false), (0.2, false)];
        assert!((roc_auc(&s) - 1.0).abs() < 1e-6);
        // reversed
        let s = [(0.1, true), (0.2, true), (0.9, false), (0.8, false)];
        assert!(roc_auc(&s).abs() < 1e-6);
        // all tied: one half
        let s = [(0.5, true), (0.5, false), (0.5, true), (0.5, false)];
        assert!((roc_auc(&s) - 0.5).abs() < 1e-6);
        // one of four pairs misordered
        let s = [(0.9, true), (0.3, true), (0.5, false), (0.1, false)];
        assert!((roc_auc(&s) - 0.75).abs() < 1e-6);
        assert!(roc_auc(&[(0.5, true)]).is_nan());
    }

    #[test]
    fn quantiles_interpolate_between_ranks() {
        let v = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 0.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert_eq!(quantile(&v, 0.5), 2.0);
        assert!((quantile(&v, 0.01) - 0.04).abs() < 1e-6);
        assert_eq!(quantile(&[7.0], 0.99), 7.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
