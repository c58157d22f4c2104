//! The temporal filter of §4.2: a causal half-Gaussian on the rig transform and a bilateral
//! filter on the blend weights.
//!
//! Over the last K = ⌈3σt⌉ frames (k = 0 is the current one), the transform is the average of
//! past transforms with weights exp(−k²/2σt²) (quaternions sign-aligned with the current one,
//! then renormalised). Each blend weight a_j is averaged with weights
//! exp(−k²/2σt²) · exp(−(a_j(0) − a_j(k))²/2σv²), so large changes pass through quickly and
//! small jitter is smoothed. The filter only looks back, so it adds no latency beyond its own
//! smoothing. σt is in frames; the paper uses σt = 3.5 and σv = 0.05.

use glam::{Quat, Vec3};

use crate::state::FaceState;

/// Filter settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSettings {
    /// Temporal standard deviation, frames.
    pub sigma_t: f32,
    /// Blend-weight range standard deviation.
    pub sigma_v: f32,
}

impl Default for FilterSettings {
    fn default() -> Self {
        FilterSettings {
            sigma_t: 3.5,
            sigma_v: 0.05,
        }
    }
}

/// The causal temporal filter. History is a fixed ring of reused states: no allocation per
/// frame once it has filled, including after a reset.
#[derive(Clone, Debug)]
pub struct TemporalFilter {
    settings: FilterSettings,
    /// Most recent first.
    history: std::collections::VecDeque<FaceState>,
    /// States freed by a reset, reused as the history refills.
    spare: Vec<FaceState>,
    time_weights: Vec<f32>,
    out: FaceState,
}

impl TemporalFilter {
    pub fn new(settings: FilterSettings) -> Self {
        let sigma = settings.sigma_t.max(0.0);
        let k = if sigma > 0.0 {
            (3.0 * sigma).ceil() as usize
        } else {
            0
        };
        let time_weights = (0..=k)
            .map(|i| {
                if sigma > 0.0 {
                    (-((i * i) as f32) / (2.0 * sigma * sigma)).exp()
                } else {
                    1.0
                }
            })
            .collect();
        TemporalFilter {
            settings,
            history: std::collections::VecDeque::with_capacity(k + 2),
            spare: Vec::with_capacity(k + 2),
            time_weights,
            out: FaceState::neutral(0),
        }
    }

    pub fn settings(&self) -> FilterSettings {
        self.settings
    }

    /// Forgets the history (after a loss of tracking, the filter restarts).
    pub fn reset(&mut self) {
        self.spare.extend(self.history.drain(..));
    }

    /// Filters the next state.
    pub fn push(&mut self, s: &FaceState) -> &FaceState {
        if self
            .history
            .front()
            .is_some_and(|h| h.weights.len() != s.weights.len())
        {
            self.reset();
        }
        if self.history.is_empty() {
            // First frame (or the first after a reset): make the whole ring at once, so the
            // frames that refill it allocate nothing.
            while self.spare.len() < self.time_weights.len() {
                self.spare.push(s.clone());
            }
        }
        // The oldest state once the ring is full, a spare one while it fills.
        let reused = if self.history.len() == self.time_weights.len() {
            self.history.pop_back()
        } else {
            self.spare.pop()
        };
        let mut slot = reused.unwrap_or_else(|| s.clone());
        slot.clone_from(s);
        self.history.push_front(slot);
        let cur = &self.history[0];
        // transform: half-Gaussian
        let (mut q, mut t, mut wsum) = (Quat::from_xyzw(0.0, 0.0, 0.0, 0.0), Vec3::ZERO, 0.0);
        for (h, &w) in self.history.iter().zip(&self.time_weights) {
            let hq = if h.rotation.dot(cur.rotation) < 0.0 {
                -h.rotation
            } else {
                h.rotation
            };
            q += hq * w;
            t += h.translation * w;
            wsum += w;
        }
        self.out.rotation = q.normalize();
        self.out.translation = t / wsum;
        // weights: bilateral
        let nb = cur.weights.len();
        self.out.weights.resize(nb, 0.0);
        let inv2v = 1.0 / (2.0 * self.settings.sigma_v.max(1e-6).powi(2));
        for j in 0..nb {
            let a0 = cur.weights[j];
            let (mut acc, mut ws) = (0.0, 0.0);
            for (h, &w) in self.history.iter().zip(&self.time_weights) {
                let d = h.weights[j] - a0;
                let wt = w * (-d * d * inv2v).exp();
                acc += wt * h.weights[j];
                ws += wt;
            }
            self.out.weights[j] = acc / ws;
        }
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(a: f32, tx: f32) -> FaceState {
        FaceState {
            weights: vec![a],
            rotation: Quat::IDENTITY,
            translation: Vec3::new(tx, 0.0, 0.0),
        }
    }

    #[test]
    fn constant_input_passes_unchanged() {
        let mut f = TemporalFilter::new(FilterSettings::default());
        for _ in 0..20 {
            let o = f.push(&state(0.4, 2.0)).clone();
            assert!((o.weights[0] - 0.4).abs() < 1e-6 && (o.translation.x - 2.0).abs() < 1e-5);
        }
    }

    #[test]
    fn jitter_is_smoothed_but_steps_pass() {
        let mut f = TemporalFilter::new(FilterSettings::default());
        // small alternating jitter on a weight and a translation
        let mut out = Vec::new();
        for i in 0..40 {
            let j = if i % 2 == 0 { 0.01 } else { -0.01 };
            out.push(f.push(&state(0.5 + j, 1.0 + 10.0 * j)).clone());
        }
        let last = &out[39];
        assert!((last.weights[0] - 0.5).abs() < 0.004, "{}", last.weights[0]);
        assert!(
            (last.translation.x - 1.0).abs() < 0.04,
            "{}",
            last.translation.x
        );
        // a large step in a weight (≫ σv) is followed immediately
        let o = f.push(&state(1.0, 1.0)).clone();
        assert!(o.weights[0] > 0.95, "{}", o.weights[0]);
        // the transform is causal: it moves toward a step only gradually
        let mut f = TemporalFilter::new(FilterSettings::default());
        for _ in 0..20 {
            f.push(&state(0.0, 0.0));
        }
        let o = f.push(&state(0.0, 10.0)).clone();
        assert!(
            o.translation.x > 0.5 && o.translation.x < 5.0,
            "{}",
            o.translation.x
        );
    }
}
