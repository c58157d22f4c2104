//! What a closed eye cannot show: eyeWide and gaze under a blink.
//!
//! When an eyelid is closed the cameras see neither the eyeball nor how wide the lid would
//! open. The regressions then keep whatever those weights were seeded with, and the solution
//! carries them from frame to frame: on ict-actor-b's `rom` a full blink of the right eye
//! streamed eyeWide_R at 0.35–0.47 and eyeLookIn_R at 0.3–0.46 for the whole hold (README,
//! "Closed eyes"). An avatar then opens its eye or turns its eyeball behind a closed lid.
//!
//! So, per eye, with closure g = smoothstep((blink − [`CLOSING`]) / ([`CLOSED`] − [`CLOSING`])):
//! - eyeWide becomes (1 − g) · eyeWide: a closed lid is not a wide one;
//! - each eyeLook* weight becomes (1 − g) · w + g · h, where h is its value on the latest
//!   frame with the eye open (g = 0; 0 after a reset): the eyes keep the direction they had
//!   through a blink, which is what an animator expects.
//!
//! The shapes are found by their ARKit names (`eyeBlink_L`, `eyeWide_L`, `eyeLookUp_L`,
//! `eyeLookDown_L`, `eyeLookIn_L`, `eyeLookOut_L`, and `_R`); an eye whose blink shape the rig
//! does not have is left alone.

/// Blink weight at which the eye starts to count as closing.
pub const CLOSING: f32 = 0.6;
/// Blink weight from which the eye counts as closed.
pub const CLOSED: f32 = 0.9;

const GAZE: [&str; 4] = ["eyeLookUp", "eyeLookDown", "eyeLookIn", "eyeLookOut"];

#[derive(Clone, Debug)]
struct Eye {
    blink: usize,
    wide: Option<usize>,
    /// The eyeLook* shapes the rig has, and their values while the eye was last open.
    gaze: Vec<usize>,
    held: Vec<f32>,
}

/// The closed-eye rule for one rig's blendshapes; see the module doc.
#[derive(Clone, Debug, Default)]
pub struct ClosedEyes {
    eyes: Vec<Eye>,
}

impl ClosedEyes {
    /// The rule for blendshapes named `names` (the model's order).
    pub fn new(names: &[String]) -> Self {
        let find = |n: String| names.iter().position(|x| *x == n);
        let eyes = ["L", "R"]
            .iter()
            .filter_map(|side| {
                let blink = find(format!("eyeBlink_{side}"))?;
                let gaze: Vec<usize> = GAZE
                    .iter()
                    .filter_map(|g| find(format!("{g}_{side}")))
                    .collect();
                Some(Eye {
                    blink,
                    wide: find(format!("eyeWide_{side}")),
                    held: vec![0.0; gaze.len()],
                    gaze,
                })
            })
            .collect();
        ClosedEyes { eyes }
    }

    /// Whether the rig has any eye the rule applies to.
    pub fn is_active(&self) -> bool {
        !self.eyes.is_empty()
    }

    /// Forgets the held gaze (a new take or a lost face): it is 0 until an open eye is seen.
    pub fn reset(&mut self) {
        for e in &mut self.eyes {
            e.held.iter_mut().for_each(|h| *h = 0.0);
        }
    }

    /// Applies the rule to one frame's blend weights, in place.
    pub fn apply(&mut self, weights: &mut [f32]) {
        for e in &mut self.eyes {
            let Some(&blink) = weights.get(e.blink) else {
                continue;
            };
            let g = closure(blink);
            if g <= 0.0 {
                for (h, &j) in e.held.iter_mut().zip(&e.gaze) {
                    *h = weights.get(j).copied().unwrap_or(0.0);
                }
                continue;
            }
            if let Some(w) = e.wide.and_then(|j| weights.get_mut(j)) {
                *w *= 1.0 - g;
            }
            for (&h, &j) in e.held.iter().zip(&e.gaze) {
                if let Some(w) = weights.get_mut(j) {
                    *w = (1.0 - g) * *w + g * h;
                }
            }
        }
    }
}

/// How closed an eye with blink weight `blink` counts: 0 up to [`CLOSING`], 1 from
/// [`CLOSED`], smoothstep between.
pub fn closure(blink: f32) -> f32 {
    let x = ((blink - CLOSING) / (CLOSED - CLOSING)).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        [
            "jawOpen",
            "eyeBlink_L",
            "eyeWide_L",
            "eyeLookIn_L",
            "eyeLookUp_L",
            "eyeBlink_R",
            "eyeWide_R",
            "eyeLookIn_R",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }

    #[test]
    fn closure_ramps_from_closing_to_closed() {
        assert_eq!(closure(0.0), 0.0);
        assert_eq!(closure(CLOSING), 0.0);
        assert_eq!(closure(CLOSED), 1.0);
        assert_eq!(closure(1.2), 1.0);
        assert!((closure(0.5 * (CLOSING + CLOSED)) - 0.5).abs() < 1e-6);
        let mut last = 0.0;
        for k in 0..=100 {
            let g = closure(k as f32 / 100.0);
            assert!(g >= last);
            last = g;
        }
    }

    #[test]
    fn an_open_eye_is_untouched() {
        let mut rule = ClosedEyes::new(&names());
        assert!(rule.is_active());
        let w0 = vec![0.7, 0.5, 0.4, 0.3, 0.2, 0.0, 1.0, 0.6];
        let mut w = w0.clone();
        rule.apply(&mut w);
        assert_eq!(w, w0);
    }

    #[test]
    fn a_closed_eye_is_not_wide_and_keeps_its_gaze() {
        let mut rule = ClosedEyes::new(&names());
        // open: left looks in at 0.3, up at 0.2
        let mut w = vec![0.0, 0.0, 0.0, 0.3, 0.2, 0.0, 0.0, 0.0];
        rule.apply(&mut w);
        // closed left eye, with leaked wide and gaze; the right eye half closed
        let mut w = vec![0.7, 1.0, 0.4, 0.45, 0.0, 0.75, 0.4, 0.3];
        rule.apply(&mut w);
        assert_eq!(w[0], 0.7, "other shapes untouched");
        assert_eq!(w[1], 1.0, "the blink itself untouched");
        assert_eq!(w[2], 0.0, "no wide under a closed lid");
        assert!(
            (w[3] - 0.3).abs() < 1e-6 && (w[4] - 0.2).abs() < 1e-6,
            "{w:?}"
        );
        // right: g = 0.5, held gaze 0 (never seen open with gaze)
        assert!(
            (w[6] - 0.2).abs() < 1e-6 && (w[7] - 0.15).abs() < 1e-6,
            "{w:?}"
        );
        // the held gaze is not updated while closed
        let mut w = vec![0.0, 1.0, 0.0, 0.9, 0.9, 0.0, 0.0, 0.0];
        rule.apply(&mut w);
        assert!((w[3] - 0.3).abs() < 1e-6 && (w[4] - 0.2).abs() < 1e-6);
        // a reset forgets it
        rule.reset();
        let mut w = vec![0.0, 1.0, 0.0, 0.9, 0.9, 0.0, 0.0, 0.0];
        rule.apply(&mut w);
        assert_eq!((w[3], w[4]), (0.0, 0.0));
    }

    #[test]
    fn rigs_without_arkit_eyes_are_left_alone() {
        let names: Vec<String> = ["jawOpen", "smile", "eyeWide_L"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut rule = ClosedEyes::new(&names);
        assert!(!rule.is_active());
        let mut w = vec![0.5, 0.5, 0.5];
        rule.apply(&mut w);
        assert_eq!(w, vec![0.5, 0.5, 0.5]);
    }
}
