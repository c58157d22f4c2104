//! What oscsink sends while tracking is lost (`on-loss`).
//!
//! A state with `tracking = false` carries whatever the regressions made of a frame without
//! a usable face (see `ferncap_core::track`): streaming it would drive the character with
//! garbage. [`LossHold`] rewrites the weights and the head pose of such states before they
//! are encoded; the frame number, times, confidence and tracking flag stay the frame's own
//! (raw's `/ferncap/frame` still says `F`).
//!
//! * `hold`: the weights and pose last sent are sent again until tracking is back; then the
//!   live state is sent at once.
//! * `ease`: the pose is held, and the weights ease from the values last sent to 0 (the
//!   rig's neutral) over `ease-time` seconds; on recovery, weights and pose ease from what
//!   was last sent to the live state over as long as the loss lasted, at most `ease-time`.
//!   The character neither freezes in a stale expression through a long loss nor jumps
//!   when tracking resumes, and a dropout of a few frames costs a few frames (3 frames lost
//!   at 60 fps move the weights 0.3 % toward neutral with `ease-time` 1 s, and 3 frames
//!   bring them back). A loss during the ease
//!   back starts from what was last sent, so nothing jumps either.
//! * `pass`: every state is sent as it is.
//!
//! Easing is a smoothstep `3s² − 2s³` of `s` = the time since the change / `ease-time` (0 to
//! 1), on the frames' own times (PTS, else the arrival clock), so that a replayed take eases
//! the same as live. The rotation is interpolated by slerp.
//!
//! Before the first tracked state, "last sent" is the neutral at identity. A change of the
//! blendshape list starts again from there.

use glam::{Quat, Vec3};

use super::OnLoss;
use ferncap_core::state::StateRecord;

/// What was last sent, and the transition in progress.
#[derive(Debug, Clone)]
pub struct LossHold {
    mode: OnLoss,
    /// Seconds, ≥ 0.
    ease_s: f64,
    /// The current transition's length, seconds.
    duration: f64,
    /// The weights, rotation and translation (mm) last sent.
    weights: Vec<f32>,
    rotation: Quat,
    translation: Vec3,
    /// The state a transition started from, when it started (seconds), and whether it runs
    /// toward neutral (loss) or toward the live state (recovery).
    from_weights: Vec<f32>,
    from_rotation: Quat,
    from_translation: Vec3,
    since: f64,
    lost: bool,
    easing_in: bool,
}

fn smoothstep(s: f64) -> f32 {
    let s = s.clamp(0.0, 1.0);
    (s * s * (3.0 - 2.0 * s)) as f32
}

impl LossHold {
    pub fn new(mode: OnLoss, ease_s: f64) -> Self {
        LossHold {
            mode,
            ease_s: if ease_s.is_finite() {
                ease_s.max(0.0)
            } else {
                0.0
            },
            duration: 0.0,
            weights: Vec::new(),
            rotation: Quat::IDENTITY,
            translation: Vec3::ZERO,
            from_weights: Vec::new(),
            from_rotation: Quat::IDENTITY,
            from_translation: Vec3::ZERO,
            since: 0.0,
            lost: false,
            easing_in: false,
        }
    }

    /// Whether the last state given to [`Self::apply`] was sent in place of a lost one.
    pub fn holding(&self) -> bool {
        self.lost
    }

    /// The transition's progress at `now_s`, 0 to 1.
    fn progress(&self, now_s: f64) -> f32 {
        if self.duration <= 0.0 {
            return 1.0;
        }
        smoothstep((now_s - self.since).max(0.0) / self.duration)
    }

    fn start_transition(&mut self, now_s: f64) {
        self.from_weights.clone_from(&self.weights);
        self.from_rotation = self.rotation;
        self.from_translation = self.translation;
        self.since = now_s;
    }

    /// Rewrites `rec` (the frame at `now_s` seconds) into what is sent, and remembers it.
    pub fn apply(&mut self, rec: &mut StateRecord, now_s: f64) {
        if self.mode == OnLoss::Pass {
            return;
        }
        if self.weights.len() != rec.weights.len() {
            // First frame, or a new blendshape list: "last sent" is the neutral.
            self.weights.clear();
            self.weights.resize(rec.weights.len(), 0.0);
            self.rotation = Quat::IDENTITY;
            self.translation = Vec3::ZERO;
            self.lost = false;
            self.easing_in = false;
        }
        if !rec.tracking {
            if !self.lost {
                self.lost = true;
                self.easing_in = false;
                self.start_transition(now_s);
                self.duration = self.ease_s;
            }
            if self.mode == OnLoss::Ease {
                let k = 1.0 - self.progress(now_s);
                for (w, f) in self.weights.iter_mut().zip(&self.from_weights) {
                    *w = f * k;
                }
            }
            // The pose stays what was last sent, in both modes.
        } else {
            let live_q = Quat::from_array(rec.rotation);
            let live_q = if live_q.is_finite() && live_q.length_squared() > 0.0 {
                live_q.normalize()
            } else {
                // Left for the encoder to refuse with the frame number.
                self.lost = false;
                self.easing_in = false;
                return;
            };
            let live_t = Vec3::from_array(rec.translation_mm);
            if self.lost {
                self.lost = false;
                // Back over as long as the loss lasted, at most ease-time.
                self.duration = self.ease_s.min((now_s - self.since).max(0.0));
                self.easing_in = self.mode == OnLoss::Ease && self.duration > 0.0;
                self.start_transition(now_s);
            }
            let s = if self.easing_in {
                self.progress(now_s)
            } else {
                1.0
            };
            if s >= 1.0 {
                self.easing_in = false;
            }
            if s >= 1.0 {
                for (w, (_, live)) in self.weights.iter_mut().zip(&rec.weights) {
                    *w = *live;
                }
            } else {
                for ((w, f), (_, live)) in self
                    .weights
                    .iter_mut()
                    .zip(&self.from_weights)
                    .zip(&rec.weights)
                {
                    *w = f + s * (live - f);
                }
            }
            let from_q = if self.from_rotation.dot(live_q) < 0.0 {
                -self.from_rotation
            } else {
                self.from_rotation
            };
            (self.rotation, self.translation) = if s >= 1.0 {
                (live_q, live_t)
            } else {
                (
                    from_q.slerp(live_q, s),
                    self.from_translation.lerp(live_t, s),
                )
            };
            if s >= 1.0 {
                // Send the live values bit for bit.
                return;
            }
        }
        for ((_, v), w) in rec.weights.iter_mut().zip(&self.weights) {
            *v = *w;
        }
        rec.rotation = self.rotation.to_array();
        rec.translation_mm = self.translation.to_array();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(w: f32, yaw_deg: f32, tracking: bool) -> StateRecord {
        StateRecord {
            frame: 0,
            pts_ns: None,
            timecode: None,
            weights: vec![("a".into(), w), ("b".into(), 2.0 * w)],
            rotation: Quat::from_rotation_y(yaw_deg.to_radians()).to_array(),
            translation_mm: [w, 0.0, 0.0],
            confidence: 0.5,
            tracking,
        }
    }

    fn run(h: &mut LossHold, w: f32, yaw: f32, tracking: bool, t: f64) -> StateRecord {
        let mut r = rec(w, yaw, tracking);
        h.apply(&mut r, t);
        r
    }

    #[test]
    fn hold_repeats_the_last_sent_state_and_resumes_at_once() {
        let mut h = LossHold::new(OnLoss::Hold, 1.0);
        let good = run(&mut h, 0.4, 10.0, true, 0.0);
        assert_eq!(
            good,
            rec(0.4, 10.0, true),
            "a tracked state is sent as it is"
        );
        for t in [0.1, 5.0] {
            let held = run(&mut h, 0.9, -20.0, false, t);
            assert!(!held.tracking && h.holding());
            assert_eq!(held.weights, rec(0.4, 10.0, true).weights);
            assert_eq!(held.translation_mm, [0.4, 0.0, 0.0]);
            let q = Quat::from_array(held.rotation);
            assert!(q.angle_between(Quat::from_rotation_y(10f32.to_radians())) < 1e-5);
        }
        assert_eq!(run(&mut h, 0.7, 5.0, true, 5.1), rec(0.7, 5.0, true));
        assert!(!h.holding());
    }

    #[test]
    fn ease_goes_to_neutral_weights_with_the_pose_held_then_eases_back() {
        let mut h = LossHold::new(OnLoss::Ease, 1.0);
        run(&mut h, 0.4, 10.0, true, 0.0);
        // Loss at t = 1: weights fall along the smoothstep, the pose stays.
        let w = |r: &StateRecord| r.weights[0].1;
        let at = |h: &mut LossHold, t: f64| run(h, 0.9, -20.0, false, t);
        assert!((w(&at(&mut h, 1.0)) - 0.4).abs() < 1e-6);
        let half = at(&mut h, 1.5);
        assert!((w(&half) - 0.2).abs() < 1e-6, "{half:?}");
        assert!((half.weights[1].1 - 0.4).abs() < 1e-6);
        assert_eq!(half.translation_mm, [0.4, 0.0, 0.0]);
        let quarter = at(&mut h, 1.25);
        assert!((w(&quarter) - 0.4 * (1.0 - 0.15625)).abs() < 1e-6);
        assert_eq!(w(&at(&mut h, 2.0)), 0.0);
        assert_eq!(w(&at(&mut h, 9.0)), 0.0);
        // Recovery at t = 10: from neutral weights and the held pose to the live state.
        let first = run(&mut h, 0.8, 30.0, true, 10.0);
        assert!(first.tracking && !h.holding());
        assert_eq!(w(&first), 0.0);
        assert_eq!(first.translation_mm, [0.4, 0.0, 0.0]);
        let mid = run(&mut h, 0.8, 30.0, true, 10.5);
        assert!((w(&mid) - 0.4).abs() < 1e-6);
        assert!((mid.translation_mm[0] - 0.6).abs() < 1e-6);
        let yaw = Quat::from_array(mid.rotation)
            .angle_between(Quat::from_rotation_y(10f32.to_radians()))
            .to_degrees();
        assert!((yaw - 10.0).abs() < 1e-3, "half way from 10° to 30°: {yaw}");
        // Done: the live state bit for bit.
        assert_eq!(run(&mut h, 0.8, 30.0, true, 11.0), rec(0.8, 30.0, true));
        assert_eq!(run(&mut h, 0.3, 0.0, true, 11.1), rec(0.3, 0.0, true));
    }

    #[test]
    fn a_loss_while_easing_back_starts_from_what_was_sent() {
        let mut h = LossHold::new(OnLoss::Ease, 1.0);
        run(&mut h, 0.0, 0.0, true, 0.0);
        run(&mut h, 0.0, 0.0, false, 0.1);
        run(&mut h, 1.0, 0.0, true, 1.1);
        let sent = run(&mut h, 1.0, 0.0, true, 1.6).weights[0].1;
        assert!((sent - 0.5).abs() < 1e-6);
        let lost = run(&mut h, 1.0, 0.0, false, 1.6);
        assert!((lost.weights[0].1 - sent).abs() < 1e-6, "no jump");
    }

    #[test]
    fn a_short_dropout_eases_back_as_fast_as_it_came() {
        // 3 frames at 60 fps lost: 0.3 % toward neutral, and back over 3 frames.
        let mut h = LossHold::new(OnLoss::Ease, 1.0);
        let dt = 1.0 / 60.0;
        run(&mut h, 1.0, 0.0, true, 0.0);
        let mut last = 1.0;
        for k in 1..=3 {
            last = run(&mut h, 1.0, 0.0, false, k as f64 * dt).weights[0].1;
        }
        assert!((last - (1.0 - smoothstep(2.0 * dt))).abs() < 1e-6);
        assert!(last > 0.99, "{last}");
        // the loss lasted 3 frames (from the first lost frame to the first tracked one)
        let back = run(&mut h, 1.0, 0.0, true, 4.0 * dt).weights[0].1;
        assert!((back - last).abs() < 1e-6);
        assert_eq!(run(&mut h, 0.5, 0.0, true, 7.0 * dt), rec(0.5, 0.0, true));
    }

    #[test]
    fn pass_sends_everything_and_lost_first_frames_send_neutral() {
        let mut p = LossHold::new(OnLoss::Pass, 1.0);
        assert_eq!(run(&mut p, 0.9, 20.0, false, 0.0), rec(0.9, 20.0, false));
        let mut h = LossHold::new(OnLoss::Hold, 1.0);
        let r = run(&mut h, 0.9, 20.0, false, 0.0);
        assert_eq!(r.weights, vec![("a".into(), 0.0), ("b".into(), 0.0)]);
        assert_eq!(r.rotation, Quat::IDENTITY.to_array());
        assert_eq!(r.translation_mm, [0.0; 3]);
        // ease-time 0 goes to neutral at once
        let mut e = LossHold::new(OnLoss::Ease, 0.0);
        run(&mut e, 0.9, 0.0, true, 0.0);
        assert_eq!(run(&mut e, 0.9, 0.0, false, 0.0).weights[0].1, 0.0);
        assert_eq!(run(&mut e, 0.5, 0.0, true, 0.0), rec(0.5, 0.0, true));
    }
}
