//! Temporal filters on the tracked face state: the paper's (§4.2, last paragraph) and an
//! adaptive low-pass that does not trail.
//!
//! [`FilterMethod::Gaussian`], the paper's: over the last K = ⌈3σt⌉ frames (k = 0 is the
//! current one), the transform is the average of past transforms with weights exp(−k²/2σt²)
//! (quaternions sign-aligned with the current one, then renormalised). Each blend weight a_j
//! is averaged with weights exp(−k²/2σt²) · exp(−(a_j(0) − a_j(k))²/2σv²), so large changes
//! pass through quickly and small jitter is smoothed. σt is in frames; the paper uses σt = 3.5
//! and σv = 0.05. Being causal, the half-Gaussian trails: on a ramp its transform lags by the
//! mean age of its weights, σt·√(2/π) ≈ 2.8 frames at σt = 3.5.
//!
//! [`FilterMethod::Adaptive`] (the default): the One Euro filter on every blend weight, and a
//! constant-acceleration filter on the head pose.
//! - The One Euro filter (Casiez, Roussel and Vogel, CHI 2012) is a first-order low-pass
//!   whose cutoff rises with the signal's speed: fc = min_cutoff + β·|ẋ|, with ẋ itself
//!   low-passed at `d_cutoff`. Held still, it smooths at `min_cutoff`; moving, its cutoff
//!   opens and the lag shrinks. Expressions hold, then change: that suits it.
//! - The pose moves all the time (helmet shake, head motion), so any low-pass trails it. The
//!   constant-velocity filter (an α-β filter, the steady state of a constant-velocity Kalman
//!   filter) predicts x + v·dt, then corrects position by α and velocity by β/dt times the
//!   residual, with β = α²/(2 − α) (Benedict–Bordner); it follows a steady motion without lag
//!   and averages the tracker's jitter. It runs on the translation (mm) and on the rotation
//!   quaternion (sign-aligned, renormalised).
//! - By default the pose filter also models acceleration (an α-β-γ filter, the steady state
//!   of a constant-acceleration Kalman filter, with β and γ of a critically damped filter):
//!   head motion is smooth, and a constant-velocity filter trails every change of speed by a
//!   bias of about a·dt²·(1 − α)/β. On ict-actor-b (`seed=1`) that lag is what the filter
//!   cost in mean error: at the same jitter (0.37 × raw) the acceleration model's mean error
//!   is 1.03 × raw against 1.09 × (README, "Weights an animator can trust").
//!   `acceleration = false` keeps the constant-velocity filter.
//! - The pose filter runs in two stages by default: a second α-β-γ filter, with its own
//!   state and gain ([`FilterSettings::pose_second_gain`]), filters the first's output. Each
//!   stage follows a steady acceleration without lag, so the cascade does too, and its
//!   response falls off twice as steeply above the head's motion: at the same jitter, less
//!   lag than one stage. On ict-actor-b's default design (`seed=1`, training seeds 1 / 2)
//!   one stage at α = 0.39 cost 1.30 / 1.28 × the raw mean error at 0.355 / 0.354 × its
//!   jitter; two stages at 0.5 and 0.75 cost 1.07 / 1.06 × at 0.342 / 0.340 × (README, "The
//!   filter"). A second gain of 1 is one stage.
//!
//! Time comes from the frames' timestamps where known, else from `fps`.
//!
//! [`FilterMethod::OneEuro`]: the One Euro filter on everything, the translation (speed
//! |ṫ|, mm/s) and the rotation (rad/s) included.
//!
//! [`FilterMethod::Off`] passes states through.
//!
//! [`lag`] measures a filter's lag on a step and on a ramp.

use glam::{Quat, Vec3, Vec4};
use serde::{Deserialize, Serialize};

use crate::state::FaceState;
use crate::{Error, Result};

/// Which temporal filter runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterMethod {
    /// One Euro on the weights, constant velocity on the pose.
    Adaptive,
    /// The paper's: a causal half-Gaussian on the transform, bilateral on the weights.
    Gaussian,
    /// The One Euro adaptive low-pass.
    OneEuro,
    /// No filtering.
    Off,
}

impl std::fmt::Display for FilterMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FilterMethod::Adaptive => "adaptive",
            FilterMethod::Gaussian => "gaussian",
            FilterMethod::OneEuro => "one-euro",
            FilterMethod::Off => "off",
        })
    }
}

impl std::str::FromStr for FilterMethod {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "adaptive" => Ok(FilterMethod::Adaptive),
            "gaussian" | "paper" => Ok(FilterMethod::Gaussian),
            "one-euro" | "oneeuro" | "1euro" => Ok(FilterMethod::OneEuro),
            "off" | "none" => Ok(FilterMethod::Off),
            _ => Err(Error::invalid(
                "filter method",
                format!("{s:?}: expected adaptive, one-euro, gaussian or off"),
            )),
        }
    }
}

/// One Euro parameters of one channel group.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OneEuro {
    /// Cutoff when still, Hz.
    pub min_cutoff_hz: f32,
    /// Cutoff added per unit of speed (Hz per unit/s: per weight/s, mm/s or rad/s).
    pub beta: f32,
    /// Cutoff of the speed estimate, Hz.
    pub d_cutoff_hz: f32,
}

/// Filter settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSettings {
    pub method: FilterMethod,
    /// Gaussian: temporal standard deviation, frames.
    pub sigma_t: f32,
    /// Gaussian: blend-weight range standard deviation.
    pub sigma_v: f32,
    /// One Euro on each blend weight (speed in weight per second).
    pub weights: OneEuro,
    /// One Euro on the translation (speed in mm/s).
    pub translation: OneEuro,
    /// One Euro on the rotation (speed in rad/s).
    pub rotation: OneEuro,
    /// Adaptive: the constant-velocity filter's position gain α on the translation and on
    /// the rotation, in (0, 1] (1: no smoothing).
    pub translation_gain: f32,
    pub rotation_gain: f32,
    /// Adaptive: the pose filter models acceleration too (an α-β-γ filter: no lag on a
    /// steady acceleration); false: constant velocity (α-β).
    pub acceleration: bool,
    /// Adaptive: the position gain α of the pose filter's second stage, in (0, 1], on the
    /// translation and the rotation alike: the same filter, with its own state, run on the
    /// first stage's output (see the module documentation). 1: one stage.
    pub pose_second_gain: f32,
    /// Frame rate assumed when frames carry no timestamps, Hz.
    pub fps: f32,
}

/// The One Euro defaults, measured on ict-actor-b (see the README).
pub const ONE_EURO_WEIGHTS: OneEuro = OneEuro {
    min_cutoff_hz: 2.0,
    beta: 10.0,
    d_cutoff_hz: 1.0,
};
pub const ONE_EURO_TRANSLATION: OneEuro = OneEuro {
    min_cutoff_hz: 2.0,
    beta: 0.1,
    d_cutoff_hz: 1.0,
};
pub const ONE_EURO_ROTATION: OneEuro = OneEuro {
    min_cutoff_hz: 2.0,
    beta: 4.0,
    d_cutoff_hz: 1.0,
};

/// The pose filter's position gain α, measured on ict-actor-b with the acceleration model
/// and two stages (see the README, "The filter"; 0.39 with one stage until stop 33).
pub const POSE_GAIN: f32 = 0.5;

/// The position gain α of the pose filter's second stage (see [`POSE_GAIN`]).
pub const POSE_SECOND_GAIN: f32 = 0.75;

impl Default for FilterSettings {
    fn default() -> Self {
        FilterSettings {
            method: FilterMethod::Adaptive,
            translation_gain: POSE_GAIN,
            rotation_gain: POSE_GAIN,
            acceleration: true,
            pose_second_gain: POSE_SECOND_GAIN,
            sigma_t: 3.5,
            sigma_v: 0.05,
            weights: ONE_EURO_WEIGHTS,
            translation: ONE_EURO_TRANSLATION,
            rotation: ONE_EURO_ROTATION,
            fps: 60.0,
        }
    }
}

impl FilterSettings {
    /// The paper's filter with its σt and σv.
    pub fn paper() -> Self {
        FilterSettings {
            method: FilterMethod::Gaussian,
            ..FilterSettings::default()
        }
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::invalid("filter settings", m));
        if !(self.sigma_t >= 0.0 && self.sigma_t <= 1000.0) {
            return bad(format!(
                "sigma-t must be in [0, 1000] frames, got {}",
                self.sigma_t
            ));
        }
        if !(self.sigma_v >= 0.0 && self.sigma_v.is_finite()) {
            return bad(format!("sigma-v must be ≥ 0, got {}", self.sigma_v));
        }
        for (what, g) in [
            ("translation gain", self.translation_gain),
            ("rotation gain", self.rotation_gain),
            ("pose second gain", self.pose_second_gain),
        ] {
            if !(g > 0.0 && g <= 1.0) {
                return bad(format!("{what} must be in (0, 1], got {g}"));
            }
        }
        if !(self.fps > 0.0 && self.fps <= 10_000.0) {
            return bad(format!("fps must be in (0, 10000], got {}", self.fps));
        }
        for (what, e) in [
            ("weights", self.weights),
            ("translation", self.translation),
            ("rotation", self.rotation),
        ] {
            let positive = |v: f32| v > 0.0 && v.is_finite();
            let ok = positive(e.min_cutoff_hz)
                && positive(e.d_cutoff_hz)
                && e.beta >= 0.0
                && e.beta.is_finite();
            if !ok {
                return bad(format!(
                    "{what}: One Euro cutoffs must be positive and beta ≥ 0, got {e:?}"
                ));
            }
        }
        Ok(())
    }
}

/// α of a first-order low-pass with cutoff `fc` Hz at time step `dt` s.
#[inline]
fn alpha(fc: f32, dt: f32) -> f32 {
    let tau = 1.0 / (std::f32::consts::TAU * fc);
    1.0 / (1.0 + tau / dt)
}

/// One Euro state of a scalar channel.
#[derive(Clone, Copy, Debug, Default)]
struct Euro1 {
    x: f32,
    dx: f32,
}

impl Euro1 {
    fn step(&mut self, x: f32, dt: f32, p: &OneEuro) -> f32 {
        let dx = (x - self.x) / dt;
        self.dx += alpha(p.d_cutoff_hz, dt) * (dx - self.dx);
        let fc = p.min_cutoff_hz + p.beta * self.dx.abs();
        self.x += alpha(fc, dt) * (x - self.x);
        self.x
    }
}

/// The One Euro filter of a whole state (and the constant-velocity pose of `Adaptive`).
#[derive(Clone, Debug, Default)]
struct EuroState {
    weights: Vec<Euro1>,
    t: Vec3,
    dt_speed: f32,
    q: Vec4,
    dq_speed: f32,
    /// Adaptive: the pose filter's two stages (the second unused at a second gain of 1).
    pose: [PoseStage; 2],
}

/// One stage of the adaptive pose filter: position, velocity and acceleration of the
/// translation (mm, mm/s, mm/s²) and of the rotation quaternion (per second, per second²).
#[derive(Clone, Copy, Debug, Default)]
struct PoseStage {
    t: Vec3,
    vt: Vec3,
    at: Vec3,
    q: Vec4,
    vq: Vec4,
    aq: Vec4,
}

impl PoseStage {
    /// A stage at rest at the pose `(t, q)`.
    fn at_rest(t: Vec3, q: Vec4) -> Self {
        PoseStage {
            t,
            q,
            ..PoseStage::default()
        }
    }

    /// Filters the pose `(t, q)` (q sign-aligned here with the stage's quaternion) with
    /// position gains `gt` and `gq`, into the stage's pose.
    fn step(&mut self, t: Vec3, q: Vec4, gt: f32, gq: f32, acceleration: bool, dt: f32) {
        alpha_beta(
            &mut self.t,
            &mut self.vt,
            acceleration.then_some(&mut self.at),
            t,
            gt,
            dt,
        );
        let q = if q.dot(self.q) < 0.0 { -q } else { q };
        alpha_beta(
            &mut self.q,
            &mut self.vq,
            acceleration.then_some(&mut self.aq),
            q,
            gq,
            dt,
        );
        self.q = self.q.normalize_or(Vec4::W);
    }
}

/// One α-β step: predict `x + v·dt`, correct by the residual to `z`. With an acceleration
/// `acc`, one α-β-γ step: predict `x + v·dt + a·dt²/2`, correct all three, with β and γ
/// from α as for a critically damped filter (β = 2(2 − α) − 4√(1 − α), γ = β²/2α).
#[inline]
fn alpha_beta<V>(x: &mut V, v: &mut V, acc: Option<&mut V>, z: V, alpha: f32, dt: f32)
where
    V: Copy
        + std::ops::Add<Output = V>
        + std::ops::Sub<Output = V>
        + std::ops::Mul<f32, Output = V>,
{
    if let Some(a) = acc {
        let beta = 2.0 * (2.0 - alpha) - 4.0 * (1.0 - alpha).sqrt();
        let gamma = beta * beta / (2.0 * alpha);
        let pred = *x + *v * dt + *a * (0.5 * dt * dt);
        let r = z - pred;
        *x = pred + r * alpha;
        *v = *v + *a * dt + r * (beta / dt);
        *a = *a + r * (2.0 * gamma / (dt * dt));
        return;
    }
    let beta = alpha * alpha / (2.0 - alpha);
    let pred = *x + *v * dt;
    let r = z - pred;
    *x = pred + r * alpha;
    *v = *v + r * (beta / dt);
}

/// The temporal filter. History is a fixed ring of reused states: no allocation per frame
/// once it has filled, including after a reset.
#[derive(Clone, Debug)]
pub struct TemporalFilter {
    settings: FilterSettings,
    /// Gaussian: most recent first.
    history: std::collections::VecDeque<FaceState>,
    /// States freed by a reset, reused as the history refills.
    spare: Vec<FaceState>,
    time_weights: Vec<f32>,
    euro: EuroState,
    /// One Euro: a state has been filtered since the last reset.
    primed: bool,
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
            euro: EuroState::default(),
            primed: false,
            out: FaceState::neutral(0),
        }
    }

    pub fn settings(&self) -> FilterSettings {
        self.settings
    }

    /// Forgets the history (after a loss of tracking, the filter restarts).
    pub fn reset(&mut self) {
        self.spare.extend(self.history.drain(..));
        self.primed = false;
    }

    /// Filters the next state, one frame period (1 / `fps`) after the previous one.
    pub fn push(&mut self, s: &FaceState) -> &FaceState {
        self.push_after(s, None)
    }

    /// Filters the next state, `dt` seconds after the previous one (`None`: one frame
    /// period). The One Euro filter uses the time; the Gaussian counts frames.
    pub fn push_after(&mut self, s: &FaceState, dt: Option<f32>) -> &FaceState {
        match self.settings.method {
            FilterMethod::Gaussian => self.push_gaussian(s),
            FilterMethod::OneEuro | FilterMethod::Adaptive => {
                let dt = dt
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .unwrap_or(1.0 / self.settings.fps);
                self.push_euro(s, dt)
            }
            FilterMethod::Off => {
                self.out.clone_from(s);
                &self.out
            }
        }
    }

    fn push_euro(&mut self, s: &FaceState, dt: f32) -> &FaceState {
        let st = &self.settings;
        let e = &mut self.euro;
        if !self.primed || e.weights.len() != s.weights.len() {
            e.weights.clear();
            e.weights
                .extend(s.weights.iter().map(|&x| Euro1 { x, dx: 0.0 }));
            e.t = s.translation;
            e.dt_speed = 0.0;
            e.q = Vec4::from(s.rotation);
            e.dq_speed = 0.0;
            e.pose = [PoseStage::at_rest(e.t, e.q); 2];
            self.primed = true;
            self.out.clone_from(s);
            return &self.out;
        }
        self.out.weights.resize(s.weights.len(), 0.0);
        for ((f, &x), o) in e
            .weights
            .iter_mut()
            .zip(&s.weights)
            .zip(&mut self.out.weights)
        {
            *o = f.step(x, dt, &st.weights);
        }
        if st.method == FilterMethod::Adaptive {
            let (gt, gq) = (st.translation_gain, st.rotation_gain);
            let (t, q) = (s.translation, Vec4::from(s.rotation));
            e.pose[0].step(t, q, gt, gq, st.acceleration, dt);
            let [first, second] = &mut e.pose;
            // A second gain of 1 is a pass-through: skipped, so that one stage is bit for
            // bit the filter of before.
            let out = if st.pose_second_gain < 1.0 {
                let g = st.pose_second_gain;
                second.step(first.t, first.q, g, g, st.acceleration, dt);
                second
            } else {
                first
            };
            self.out.translation = out.t;
            self.out.rotation = Quat::from_vec4(out.q);
            return &self.out;
        }
        // translation: one cutoff from the speed of the whole vector
        let p = &st.translation;
        let speed = (s.translation - e.t).length() / dt;
        e.dt_speed += alpha(p.d_cutoff_hz, dt) * (speed - e.dt_speed);
        let a = alpha(p.min_cutoff_hz + p.beta * e.dt_speed, dt);
        e.t += a * (s.translation - e.t);
        self.out.translation = e.t;
        // rotation: the quaternion, sign-aligned with the filtered one, renormalised
        let p = &st.rotation;
        let mut q = Vec4::from(s.rotation);
        if q.dot(e.q) < 0.0 {
            q = -q;
        }
        // angular speed ≈ 2 |Δq| / dt for small steps
        let speed = 2.0 * (q - e.q).length() / dt;
        e.dq_speed += alpha(p.d_cutoff_hz, dt) * (speed - e.dq_speed);
        let a = alpha(p.min_cutoff_hz + p.beta * e.dq_speed, dt);
        e.q = (e.q + a * (q - e.q)).normalize_or(Vec4::W);
        self.out.rotation = Quat::from_vec4(e.q);
        &self.out
    }

    fn push_gaussian(&mut self, s: &FaceState) -> &FaceState {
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

/// A filter's lag, in frames, on a blend weight and on the translation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Lag {
    /// Frames after a step 0 → 1 (weight) or 0 → 5 mm until the output is past half of it.
    pub step_weight: f32,
    pub step_translation: f32,
    /// Frames the output trails a steady ramp (weight 0 → 1 over 30 frames; translation
    /// 5 mm over 30 frames), measured at the ramp's end: (input − output) / slope.
    pub ramp_weight: f32,
    pub ramp_translation: f32,
}

/// Measures `settings`' lag on a step and on a ramp (at its `fps`, one blendshape).
pub fn lag(settings: FilterSettings) -> Lag {
    let state = |a: f32, t: f32| FaceState {
        weights: vec![a],
        rotation: Quat::IDENTITY,
        translation: Vec3::new(t, 0.0, 0.0),
    };
    let mut f = TemporalFilter::new(settings);
    for _ in 0..60 {
        f.push(&state(0.0, 0.0));
    }
    let (mut sw, mut st) = (None, None);
    for k in 0..120 {
        let o = f.push(&state(1.0, 5.0));
        if sw.is_none() && o.weights[0] >= 0.5 {
            sw = Some(k as f32);
        }
        if st.is_none() && o.translation.x >= 2.5 {
            st = Some(k as f32);
        }
    }
    let mut f = TemporalFilter::new(settings);
    for _ in 0..60 {
        f.push(&state(0.0, 0.0));
    }
    let n = 30;
    let mut last = (0.0, 0.0);
    for k in 1..=n {
        let x = k as f32 / n as f32;
        let o = f.push(&state(x, 5.0 * x));
        last = (o.weights[0], o.translation.x);
    }
    let slope = 1.0 / n as f32;
    Lag {
        step_weight: sw.unwrap_or(f32::INFINITY),
        step_translation: st.unwrap_or(f32::INFINITY),
        ramp_weight: (1.0 - last.0) / slope,
        ramp_translation: (5.0 - last.1) / (5.0 * slope),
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
        let mut f = TemporalFilter::new(FilterSettings::paper());
        for _ in 0..20 {
            let o = f.push(&state(0.4, 2.0)).clone();
            assert!((o.weights[0] - 0.4).abs() < 1e-6 && (o.translation.x - 2.0).abs() < 1e-5);
        }
    }

    #[test]
    fn jitter_is_smoothed_but_steps_pass() {
        let mut f = TemporalFilter::new(FilterSettings::paper());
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
        let mut f = TemporalFilter::new(FilterSettings::paper());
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

    fn euro(min_cutoff_hz: f32, beta: f32) -> FilterSettings {
        let e = OneEuro {
            min_cutoff_hz,
            beta,
            d_cutoff_hz: 1.0,
        };
        FilterSettings {
            method: FilterMethod::OneEuro,
            weights: e,
            translation: e,
            rotation: e,
            fps: 60.0,
            ..FilterSettings::default()
        }
    }

    #[test]
    fn one_euro_without_beta_is_a_first_order_low_pass_with_known_lag() {
        let s = euro(3.0, 0.0);
        let a = alpha(3.0, 1.0 / 60.0);
        let mut f = TemporalFilter::new(s);
        f.push(&state(0.0, 0.0));
        // step: y_k = 1 − (1 − α)^(k+1)
        for k in 0..10 {
            let o = f.push(&state(1.0, 0.0)).clone();
            let expect = 1.0 - (1.0 - a).powi(k + 1);
            assert!(
                (o.weights[0] - expect).abs() < 1e-5,
                "{k}: {}",
                o.weights[0]
            );
        }
        // a ramp settles (1 − α) / α frames behind; half a step is reached after
        // ⌈ln 0.5 / ln(1 − α)⌉ − 1 frames
        let l = lag(s);
        let ramp = (1.0 - a) / a;
        assert!(
            (l.ramp_weight - ramp).abs() < 0.05 * ramp,
            "{l:?} vs {ramp}"
        );
        assert!((l.ramp_translation - ramp).abs() < 0.05 * ramp, "{l:?}");
        let half = ((0.5f32).ln() / (1.0 - a).ln()).ceil() - 1.0;
        assert_eq!(l.step_weight, half, "{l:?}");
        assert_eq!(l.step_translation, half, "{l:?}");
    }

    #[test]
    fn speed_opens_the_cutoff_and_the_gaussian_trails_by_its_mean_age() {
        let slow = lag(euro(2.0, 0.0));
        let adaptive = lag(euro(2.0, 20.0));
        assert!(
            adaptive.ramp_weight < 0.5 * slow.ramp_weight,
            "{adaptive:?} {slow:?}"
        );
        assert!(adaptive.step_weight <= slow.step_weight);
        // the half-Gaussian's transform lags a ramp by the mean age of its weights
        let p = FilterSettings::paper();
        let k = (3.0 * p.sigma_t).ceil() as usize;
        let w: Vec<f32> = (0..=k)
            .map(|i| (-((i * i) as f32) / (2.0 * p.sigma_t * p.sigma_t)).exp())
            .collect();
        let age =
            w.iter().enumerate().map(|(i, w)| i as f32 * w).sum::<f32>() / w.iter().sum::<f32>();
        let l = lag(p);
        assert!((l.ramp_translation - age).abs() < 0.01, "{l:?} vs {age}");
        // off passes everything at once
        let off = lag(FilterSettings {
            method: FilterMethod::Off,
            ..p
        });
        assert_eq!((off.step_weight, off.ramp_weight), (0.0, 0.0));
    }

    #[test]
    fn one_euro_reduces_jitter_on_noise() {
        // a still weight and translation under white noise (deterministic LCG)
        let mut seed = 12345u64;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let mut f = TemporalFilter::new(FilterSettings::default());
        let (mut raw, mut out) = (Vec::new(), Vec::new());
        for _ in 0..600 {
            let s = state(0.5 + 0.02 * noise(), 1.0 + 0.2 * noise());
            raw.push((s.weights[0], s.translation.x));
            let o = f.push(&s);
            out.push((o.weights[0], o.translation.x));
        }
        let jitter = |v: &[(f32, f32)], pick: fn(&(f32, f32)) -> f32| {
            v.windows(3)
                .skip(10)
                .map(|w| (pick(&w[2]) - 2.0 * pick(&w[1]) + pick(&w[0])).abs())
                .sum::<f32>()
        };
        let rw = jitter(&out, |p| p.0) / jitter(&raw, |p| p.0);
        let rt = jitter(&out, |p| p.1) / jitter(&raw, |p| p.1);
        assert!(rw < 0.35 && rt < 0.35, "jitter ratios {rw} {rt}");
        // and a reset restarts from the next state
        f.reset();
        let o = f.push(&state(0.9, 3.0)).clone();
        assert_eq!((o.weights[0], o.translation.x), (0.9, 3.0));
        assert!(FilterSettings::default().validate().is_ok());
        assert!(euro(0.0, 1.0).validate().is_err());
        assert_eq!(
            "one-euro".parse::<FilterMethod>().unwrap(),
            FilterMethod::OneEuro
        );
        assert!("bogus".parse::<FilterMethod>().is_err());
    }

    #[test]
    fn the_acceleration_model_follows_a_steady_acceleration_that_constant_velocity_trails() {
        // x = a t² / 2, a = 100 mm/s², at 60 fps
        let (a, dt) = (100.0f32, 1.0 / 60.0);
        let run = |acceleration: bool, second: f32| {
            let mut f = TemporalFilter::new(FilterSettings {
                acceleration,
                pose_second_gain: second,
                ..FilterSettings::default()
            });
            let mut err = 0.0;
            for i in 0..240 {
                let t = i as f32 * dt;
                let x = 0.5 * a * t * t;
                err = x - f.push(&state(0.0, x)).translation.x;
            }
            err
        };
        // the constant-velocity filter's steady bias a·dt²·(1 − α)/β, β = α²/(2 − α)
        let bias = |alpha: f32| a * dt * dt * (1.0 - alpha) / (alpha * alpha / (2.0 - alpha));
        let cv = run(false, 1.0);
        let one = bias(POSE_GAIN);
        assert!((cv - one).abs() < 0.05 * one, "{cv} against {one}");
        // two stages: the second sees the first's output, the acceleration lagged by a
        // constant, and adds its own bias
        let two = bias(POSE_GAIN) + bias(POSE_SECOND_GAIN);
        let cv2 = run(false, POSE_SECOND_GAIN);
        assert!((cv2 - two).abs() < 0.05 * two, "{cv2} against {two}");
        for second in [1.0, POSE_SECOND_GAIN] {
            let ca = run(true, second);
            assert!(ca.abs() < 0.01 * one, "{ca}");
        }
    }

    #[test]
    fn two_pose_stages_trail_a_moving_head_less_than_one_at_no_more_jitter() {
        // The pose filter is linear, so its error on a tracked head is the sum of what it does
        // to the motion (lag) and to the tracker's noise (jitter), measured apart here. The
        // motion: a head wobbling as the test performances do, three sines of 0.13 to 1.2 Hz,
        // 3 mm in all (the default shake range's 2.1° at a 100 mm lever arm); the noise:
        // white, σ = 0.06 mm, on a still head. At 60 fps; after a second of settling.
        let mut seed = 7u64;
        let mut noise = || {
            // the sum of four uniforms: near Gaussian, σ = 1
            (0..4)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
                })
                .sum::<f32>()
                * 3f32.sqrt()
        };
        let wobble = |i: usize| {
            let (t, tau) = (i as f32 / 60.0, std::f32::consts::TAU);
            3.0 * (0.5 * (tau * 0.13 * t + 0.4).sin()
                + 0.3 * (tau * 0.55 * t + 2.0).sin()
                + 0.2 * (tau * 1.2 * t + 5.0).sin())
        };
        let motion: Vec<f32> = (0..1800).map(wobble).collect();
        let noisy: Vec<f32> = (0..1800).map(|_| 1.0 + 0.06 * noise()).collect();
        // mean |filtered − input| on the motion; mean |second difference| on the noise
        let score = |settings: FilterSettings| {
            let filtered = |xs: &[f32]| -> Vec<f32> {
                let mut f = TemporalFilter::new(settings);
                xs.iter()
                    .map(|&x| f.push(&state(0.5, x)).translation.x)
                    .collect()
            };
            let lag = filtered(&motion)
                .iter()
                .zip(&motion)
                .skip(60)
                .map(|(a, b)| (a - b).abs())
                .sum::<f32>()
                / (motion.len() - 60) as f32;
            let jitter = |v: &[f32]| {
                v.windows(3)
                    .skip(60)
                    .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
                    .sum::<f32>()
            };
            (lag, jitter(&filtered(&noisy)) / jitter(&noisy))
        };
        let one = score(FilterSettings {
            translation_gain: 0.39,
            pose_second_gain: 1.0,
            ..FilterSettings::default()
        });
        let two = score(FilterSettings::default());
        assert_eq!(FilterSettings::default().pose_second_gain, POSE_SECOND_GAIN);
        assert!(
            two.1 <= one.1,
            "jitter × raw: two stages {two:?}, one {one:?}"
        );
        assert!(
            two.0 < 0.5 * one.0,
            "lag, mm: two stages {two:?}, one {one:?}"
        );
        // a second gain of 1 is one stage, bit for bit
        let mut a = TemporalFilter::new(FilterSettings {
            pose_second_gain: 1.0,
            ..FilterSettings::default()
        });
        let tracked = |i: usize| motion[i] + noisy[i] - 1.0;
        let mut stage = PoseStage::at_rest(Vec3::new(tracked(0), 0.0, 0.0), Vec4::W);
        for i in 0..100 {
            let s = state(0.5, tracked(i));
            if i > 0 {
                stage.step(
                    s.translation,
                    Vec4::W,
                    POSE_GAIN,
                    POSE_GAIN,
                    true,
                    1.0 / 60.0,
                );
            }
            assert_eq!(a.push(&s).translation, stage.t, "frame {i}");
        }
        assert!(
            FilterSettings {
                pose_second_gain: 0.0,
                ..FilterSettings::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn adaptive_follows_a_pose_ramp_without_lag_and_smooths_pose_noise() {
        let adaptive = FilterSettings::default();
        assert_eq!(adaptive.method, FilterMethod::Adaptive);
        let l = lag(adaptive);
        // a constant velocity is predicted: no steady lag on the ramp
        assert!(l.ramp_translation.abs() < 0.5, "{l:?}");
        let euro = lag(FilterSettings {
            method: FilterMethod::OneEuro,
            ..adaptive
        });
        assert!(euro.ramp_translation > 1.0, "{euro:?}");
        // noise on a still pose: the jitter (second differences) drops
        let mut seed = 99u64;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let mut f = TemporalFilter::new(adaptive);
        let (mut raw, mut out) = (Vec::new(), Vec::new());
        for _ in 0..600 {
            let s = state(0.5, 1.0 + 0.2 * noise());
            raw.push(s.translation.x);
            out.push(f.push(&s).translation.x);
        }
        let jitter = |v: &[f32]| {
            v.windows(3)
                .skip(10)
                .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
                .sum::<f32>()
        };
        let r = jitter(&out) / jitter(&raw);
        assert!(r < 0.6, "jitter ratio {r}");
        assert!(
            FilterSettings {
                translation_gain: 0.0,
                ..adaptive
            }
            .validate()
            .is_err()
        );
    }
}
