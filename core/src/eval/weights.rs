//! Blend-weight metrics: what an animation tool receives, scored the way an animator sees it.
//!
//! The mean vertex error hides small regions (eyelids, gaze, lip edges), so a run's weights
//! are scored on their own, per blendshape and overall:
//! - per blendshape: the mean absolute error, the Pearson correlation with the truth (where the
//!   truth varies), and the reading at the held peak (the mean estimate over the frames where
//!   the truth holds its largest value);
//! - overall: the weight MAE over all frames and blendshapes; the *spurious* weight, the mean
//!   per frame of the largest estimated weight whose truth is 0 (what lights up on an avatar
//!   although the actor did not move it); the *neutral sum*, the mean over frames whose truth
//!   is all zero of the sum of the estimated weights;
//! - on performances made of static holds (segments whose truth is constant, as in `holds`),
//!   each hold is read as the mean estimate over its frames 5–19
//!   ([`crate::dataset::performance::HOLD_AVERAGE`]): the held error |reading − value| of the
//!   held blendshape, the largest other reading (spurious) and the sum of the others.
//!
//! Weights are unitless, in [0, 1].

use serde::{Deserialize, Serialize};

use crate::dataset::performance::HOLD_AVERAGE;

/// A truth below this is "zero" (performances write exact zeros).
const ZERO: f32 = 1e-6;
/// A blendshape's peak must reach this for a peak reading.
const MIN_PEAK: f32 = 0.05;

/// Scores of one blendshape over a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BlendshapeScore {
    pub name: String,
    pub mae: f32,
    /// Pearson r of the estimate with the truth; `None` where either does not vary.
    pub pearson: Option<f32>,
    /// The truth's largest value in the run, when it reaches 0.05.
    pub peak: Option<f32>,
    /// The mean estimate over the frames where the truth is at its peak.
    pub peak_reading: Option<f32>,
    /// The mean estimate over the frames whose truth is all zero (the rest face); `None`
    /// without such frames. The blendshapes' readings at rest sum to the neutral sum.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_rest: Option<f32>,
}

/// One static hold of one blendshape.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HoldReading {
    pub name: String,
    pub value: f32,
    /// Mean estimate of the held blendshape over the hold's frames 5–19.
    pub reading: f32,
    /// The largest mean estimate among the other blendshapes, and its name.
    pub spurious: f32,
    pub spurious_name: String,
    /// Sum of the other blendshapes' mean estimates.
    pub others_sum: f32,
}

/// The holds of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HoldsSummary {
    /// Mean |reading − value| over the holds.
    pub held_error: f32,
    /// Mean over the holds of the largest other reading.
    pub spurious: f32,
    /// Mean over the holds of the sum of the other readings.
    pub others_sum: f32,
    /// Sum of the readings of the neutral hold (all truths zero), when the run has one.
    pub neutral_sum: Option<f32>,
    pub readings: Vec<HoldReading>,
}

/// The weight scores of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WeightSummary {
    /// Mean absolute error over all frames and blendshapes.
    pub mae: f32,
    /// Mean per frame of the largest estimate whose truth is 0.
    pub spurious: f32,
    /// Mean over frames whose truth is all zero of the estimates' sum; `None` without such
    /// frames.
    pub neutral_sum: Option<f32>,
    /// How many frames the neutral sum is over (`seed=N` performances have one, frame 0: read
    /// the neutral hold of `holds` for the rest face).
    #[serde(default)]
    pub neutral_frames: usize,
    /// The lowest Pearson r among the blendshapes that have one.
    pub min_pearson: Option<f32>,
    pub per_blendshape: Vec<BlendshapeScore>,
    /// Present when the run is made of static holds (segments with a constant truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holds: Option<HoldsSummary>,
}

/// Per-frame weights of a run, frame-major (`[frame][blendshape]`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WeightFrames {
    pub names: Vec<String>,
    pub truth: Vec<f32>,
    pub estimate: Vec<f32>,
}

impl WeightFrames {
    pub fn new(names: Vec<String>) -> Self {
        WeightFrames {
            names,
            ..Default::default()
        }
    }

    pub fn frames(&self) -> usize {
        self.truth.len() / self.names.len().max(1)
    }

    /// Appends one frame (both slices have one weight per blendshape).
    pub fn push(&mut self, truth: &[f32], estimate: &[f32]) {
        self.truth.extend_from_slice(truth);
        self.estimate.extend_from_slice(estimate);
    }

    fn truth_of(&self, f: usize) -> &[f32] {
        let b = self.names.len();
        &self.truth[f * b..(f + 1) * b]
    }
    fn estimate_of(&self, f: usize) -> &[f32] {
        let b = self.names.len();
        &self.estimate[f * b..(f + 1) * b]
    }

    /// Blendshape `j`'s series over the frames.
    pub fn series(&self, j: usize) -> (Vec<f32>, Vec<f32>) {
        let b = self.names.len();
        (
            self.truth.iter().skip(j).step_by(b).copied().collect(),
            self.estimate.iter().skip(j).step_by(b).copied().collect(),
        )
    }

    /// The scores; `segments` are the first frames of a run's segments (see
    /// [`crate::dataset::performance::Performance::segments`]).
    pub fn summary(&self, segments: &[usize]) -> WeightSummary {
        let b = self.names.len();
        let n = self.frames();
        if b == 0 || n == 0 {
            return WeightSummary::default();
        }
        let mut abs_sum = 0f64;
        let mut spurious = 0f64;
        // per blendshape, the sum of its estimates over the all-zero frames
        let (mut at_rest, mut neutral_n) = (vec![0f64; b], 0usize);
        for f in 0..n {
            let (t, e) = (self.truth_of(f), self.estimate_of(f));
            let mut top = 0f32;
            for (tv, ev) in t.iter().zip(e) {
                abs_sum += (tv - ev).abs() as f64;
                if tv.abs() < ZERO {
                    top = top.max(*ev);
                }
            }
            spurious += top as f64;
            if t.iter().all(|v| v.abs() < ZERO) {
                neutral_n += 1;
                for (r, ev) in at_rest.iter_mut().zip(e) {
                    *r += *ev as f64;
                }
            }
        }
        let per_blendshape: Vec<BlendshapeScore> = (0..b)
            .map(|j| {
                let (t, e) = self.series(j);
                BlendshapeScore {
                    at_rest: (neutral_n > 0).then(|| (at_rest[j] / neutral_n as f64) as f32),
                    ..shape_score(&self.names[j], &t, &e)
                }
            })
            .collect();
        let min_pearson = per_blendshape
            .iter()
            .filter_map(|s| s.pearson)
            .min_by(f32::total_cmp);
        WeightSummary {
            mae: (abs_sum / (n * b) as f64) as f32,
            spurious: (spurious / n as f64) as f32,
            neutral_sum: (neutral_n > 0)
                .then(|| (at_rest.iter().sum::<f64>() / neutral_n as f64) as f32),
            neutral_frames: neutral_n,
            min_pearson,
            per_blendshape,
            holds: self.holds(segments),
        }
    }

    /// Hold readings, when every segment holds a constant truth.
    fn holds(&self, segments: &[usize]) -> Option<HoldsSummary> {
        let b = self.names.len();
        let n = self.frames();
        if segments.is_empty() {
            return None;
        }
        let mut readings = Vec::new();
        let mut neutral_sum = None;
        for (k, &start) in segments.iter().enumerate() {
            let end = segments.get(k + 1).copied().unwrap_or(n).min(n);
            let first = self.truth_of(start);
            if (start..end).any(|f| self.truth_of(f) != first) {
                return None;
            }
            let frames: Vec<usize> = (start + HOLD_AVERAGE.start..start + HOLD_AVERAGE.end)
                .filter(|&f| f < end)
                .collect();
            if frames.is_empty() {
                continue;
            }
            let mean: Vec<f32> = (0..b)
                .map(|j| {
                    frames.iter().map(|&f| self.estimate_of(f)[j]).sum::<f32>()
                        / frames.len() as f32
                })
                .collect();
            let active: Vec<usize> = (0..b).filter(|&j| first[j].abs() >= ZERO).collect();
            match active.as_slice() {
                [] => neutral_sum = Some(mean.iter().sum()),
                [j] => {
                    let (mut top, mut top_name, mut others) = (0f32, String::new(), 0f32);
                    for (i, &m) in mean.iter().enumerate() {
                        if i != *j {
                            others += m;
                            if m > top || top_name.is_empty() {
                                top = m;
                                top_name = self.names[i].clone();
                            }
                        }
                    }
                    readings.push(HoldReading {
                        name: self.names[*j].clone(),
                        value: first[*j],
                        reading: mean[*j],
                        spurious: top,
                        spurious_name: top_name,
                        others_sum: others,
                    });
                }
                _ => {}
            }
        }
        let k = readings.len().max(1) as f32;
        Some(HoldsSummary {
            held_error: readings
                .iter()
                .map(|r| (r.reading - r.value).abs())
                .sum::<f32>()
                / k,
            spurious: readings.iter().map(|r| r.spurious).sum::<f32>() / k,
            others_sum: readings.iter().map(|r| r.others_sum).sum::<f32>() / k,
            neutral_sum,
            readings,
        })
    }
}

/// MAE, Pearson r and peak reading of one blendshape's series.
fn shape_score(name: &str, t: &[f32], e: &[f32]) -> BlendshapeScore {
    let n = t.len().max(1) as f64;
    let mae = t
        .iter()
        .zip(e)
        .map(|(a, b)| (a - b).abs() as f64)
        .sum::<f64>()
        / n;
    let peak = t.iter().copied().fold(0f32, f32::max);
    let (peak, peak_reading) = if peak >= MIN_PEAK {
        let at: Vec<f32> = t
            .iter()
            .zip(e)
            .filter(|(tv, _)| **tv >= peak - 1e-4)
            .map(|(_, ev)| *ev)
            .collect();
        (
            Some(peak),
            Some(at.iter().sum::<f32>() / at.len().max(1) as f32),
        )
    } else {
        (None, None)
    };
    BlendshapeScore {
        name: name.to_string(),
        mae: mae as f32,
        pearson: pearson(t, e),
        peak,
        peak_reading,
        at_rest: None,
    }
}

/// Pearson's r; `None` when either series is constant.
pub fn pearson(a: &[f32], b: &[f32]) -> Option<f32> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let ma = a[..n].iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let mb = b[..n].iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let (mut sab, mut saa, mut sbb) = (0f64, 0f64, 0f64);
    for (x, y) in a[..n].iter().zip(&b[..n]) {
        let (dx, dy) = (*x as f64 - ma, *y as f64 - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa < 1e-12 || sbb < 1e-12 {
        return None;
    }
    Some((sab / (saa * sbb).sqrt()) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("s{i}")).collect()
    }

    #[test]
    fn known_answers_on_a_hand_made_run() {
        // three blendshapes, four frames; truth: s0 ramps, s1 and s2 stay zero.
        let mut w = WeightFrames::new(names(3));
        w.push(&[0.0, 0.0, 0.0], &[0.1, 0.0, 0.2]);
        w.push(&[0.5, 0.0, 0.0], &[0.4, 0.3, 0.0]);
        w.push(&[1.0, 0.0, 0.0], &[0.8, 0.0, 0.1]);
        w.push(&[1.0, 0.0, 0.0], &[0.9, 0.0, 0.0]);
        let s = w.summary(&[]);
        // |errors|: frame 0: .1+0+.2, 1: .1+.3+0, 2: .2+0+.1, 3: .1 → 1.1 over 12
        assert!((s.mae - 1.1 / 12.0).abs() < 1e-6, "{}", s.mae);
        // largest estimate with zero truth: 0.2, 0.3, 0.1, 0.0 → mean 0.15
        assert!((s.spurious - 0.15).abs() < 1e-6, "{}", s.spurious);
        // only frame 0 is neutral: sum 0.3
        assert!((s.neutral_sum.unwrap() - 0.3).abs() < 1e-6);
        assert_eq!(s.neutral_frames, 1);
        // and its readings at rest, per blendshape, are frame 0's estimates
        let at_rest: Vec<f32> = s
            .per_blendshape
            .iter()
            .map(|b| b.at_rest.unwrap())
            .collect();
        assert_eq!(at_rest, [0.1, 0.0, 0.2]);
        let s0 = &s.per_blendshape[0];
        // .1 + .1 + .2 + .1 over 4 frames
        assert!((s0.mae - 0.125).abs() < 1e-6, "{}", s0.mae);
        // peak 1.0 held on frames 2 and 3: reading (0.8 + 0.9) / 2
        assert_eq!(s0.peak, Some(1.0));
        assert!((s0.peak_reading.unwrap() - 0.85).abs() < 1e-6);
        let r = s0.pearson.unwrap();
        let expect = pearson(&[0.0, 0.5, 1.0, 1.0], &[0.1, 0.4, 0.8, 0.9]).unwrap();
        // r = 0.525 / √(0.6875 · 0.41)
        assert!(
            (r - expect).abs() < 1e-6 && (r - 0.9889).abs() < 1e-3,
            "{r}"
        );
        // s1: the truth never varies → no r, no peak
        assert_eq!(s.per_blendshape[1].pearson, None);
        assert_eq!(s.per_blendshape[1].peak, None);
        assert_eq!(s.min_pearson, Some(r));
        assert!(s.holds.is_none());
    }

    #[test]
    fn pearson_of_known_series() {
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]).unwrap() - 1.0).abs() < 1e-6);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-6);
        assert_eq!(pearson(&[1.0, 1.0], &[0.0, 1.0]), None);
    }

    #[test]
    fn holds_read_frames_5_to_19() {
        // two segments of 20 frames: neutral, then s1 held at 0.7
        let mut w = WeightFrames::new(names(3));
        for f in 0..20 {
            // frames before 5 are ignored: make them wild
            let e = if f < 5 { 0.9 } else { 0.05 };
            w.push(&[0.0, 0.0, 0.0], &[e, 0.0, 0.0]);
        }
        for f in 0..20 {
            let e = if f < 5 {
                [0.9, 0.0, 0.9]
            } else {
                [0.1, 0.6, 0.02]
            };
            w.push(&[0.0, 0.7, 0.0], &e);
        }
        let h = w.summary(&[0, 20]).holds.unwrap();
        assert!((h.neutral_sum.unwrap() - 0.05).abs() < 1e-6);
        assert_eq!(h.readings.len(), 1);
        let r = &h.readings[0];
        assert_eq!((r.name.as_str(), r.value), ("s1", 0.7));
        assert!((r.reading - 0.6).abs() < 1e-6);
        assert!((r.spurious - 0.1).abs() < 1e-6 && r.spurious_name == "s0");
        assert!((r.others_sum - 0.12).abs() < 1e-6);
        assert!((h.held_error - 0.1).abs() < 1e-6);
        // a segment whose truth changes is not a hold
        let mut v = w.clone();
        v.truth[3 * 25 + 1] = 0.5;
        assert!(v.summary(&[0, 20]).holds.is_none());
    }
}
