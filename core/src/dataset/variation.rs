//! Per-pair appearance variation of a training set: every training pair rendered with its own
//! skin, camera response, optics, compression and occluder, drawn at random around the
//! design's render settings (domain randomisation).
//!
//! The paper trains on one clean renderer and relies on the illumination axis alone to cover
//! the stage (§5). Real cameras add what that renderer never makes (specular skin, another
//! response curve, blur, compression, makeup, a hand in front of the face;
//! [`crate::robustness`] measures each). Drawing those per pair teaches the ferns
//! features that survive them; the truth of each pair is unchanged, so nothing else of
//! training changes.
//!
//! `strength` s ∈ [0, 1] scales every range (0: every pair rendered with the base settings,
//! bit for bit the paper's set). At s = 1, per pair, independently:
//!
//! | what | drawn |
//! |---|---|
//! | exposure | × 2^U(−1, 1) (±1 stop) |
//! | camera response | with p = 0.5, γ ∈ U(1.6, 2.8) instead of the sRGB curve |
//! | albedo | gain U(0.75, 1.25), contrast U(0.5, 1.5) |
//! | specular | with p = 0.6, F0 U(0.02, 0.05), roughness U(0.25, 0.65) |
//! | subsurface | U(0°, 25°) |
//! | optical blur | σ + U(0, 0.8) px |
//! | defocus | with p = 0.25, disc radius U(0.5, 3) px |
//! | motion blur | with p = 0.25, U(1, 16) px in a random direction |
//! | vignetting | U(0, 0.4) |
//! | read noise | U(1, 3) × the base σ |
//! | JPEG | with p = 0.3, quality U(40, 95) |
//! | occluder | with p = [`OCCLUDER_PROBABILITY`], a hand, microphone or hair at scale U(0.7, 1.2) |
//!
//! Calibration error is not drawn. Turning each pair's cameras by up to 0.5° (and focal
//! lengths by 1 %) was tried: on ict-actor-b, helmet-wide, `basic` at strength 1, it raised the
//! clean `seed=1` error from 0.368 to 0.570 mm (depth error 0.092 → 0.168 mm), and a lit
//! design trained with it still scored a 0.5° camera rotation at 2.1 × its clean error.
//! A probability p is scaled to s·p, a range's distance from "no change" to s × it. Pairs
//! draw from `seed` and their index alone, so the training renderer and rigrender's
//! `design` stream (which ferntrain trains from) render the same frames.

use crate::render::{Albedo, MotionBlur, Occluder, OccluderKind, RenderSettings, Specular};
use crate::rng::Rng;

/// The largest variation strength.
pub const MAX_STRENGTH: f32 = 1.0;

/// The probability of an occluder at full strength (0.25 of the varied pairs at the production
/// design's strength 0.5). Measured on the robustness suite, training seeds 1 and 2 (README,
/// "Training that transfers"): against 0.15, the hand over a quarter of one view went 0.509 /
/// 0.490 → 0.395 / 0.443 mm, the microphone 1.28 / 1.53 → 1.13 / 1.17 × clean and hair
/// 1.43 / 1.52 → 1.17 / 1.32 ×; the clean run 0.213 / 0.198 → 0.221 / 0.195 mm.
pub const OCCLUDER_PROBABILITY: f32 = 0.5;

/// The stream of pair `i`'s draws.
fn rng(seed: u64, i: usize) -> Rng {
    Rng::new(seed ^ 0x5EED_A77E_0000_0000).fork(i as u64)
}

/// Whether an event of probability `p` (at full strength) happens at strength `s`.
fn chance(r: &mut Rng, s: f32, p: f32) -> bool {
    r.f32() < s * p
}

/// Pair `i`'s render settings: `base` varied at `strength` (see the module documentation).
/// Strength 0 returns `base` unchanged.
pub fn pair_settings(base: &RenderSettings, strength: f32, seed: u64, i: usize) -> RenderSettings {
    let s = strength.clamp(0.0, MAX_STRENGTH);
    let mut out = *base;
    if s <= 0.0 {
        return out;
    }
    let mut r = rng(seed, i);
    // Every draw is made whether or not it is used, so one option's probability does not
    // shift the others' values.
    let stops = r.symmetric(1.0) * s;
    let (gamma_on, gamma) = (chance(&mut r, s, 0.5), r.range(1.6, 2.8));
    let gain = 1.0 + r.symmetric(0.25) * s;
    let contrast = 1.0 + r.symmetric(0.5) * s;
    let (spec_on, f0, rough) = (
        chance(&mut r, s, 0.6),
        r.range(0.02, 0.05),
        r.range(0.25, 0.65),
    );
    let subsurface = r.range(0.0, 25.0) * s;
    let blur = r.range(0.0, 0.8) * s;
    let (defocus_on, defocus) = (chance(&mut r, s, 0.25), r.range(0.5, 3.0));
    let (motion_on, motion, angle) = (
        chance(&mut r, s, 0.25),
        r.range(1.0, 16.0),
        r.range(0.0, 180.0),
    );
    let vignetting = r.range(0.0, 0.4) * s;
    let noise = 1.0 + r.range(0.0, 2.0) * s;
    let (jpeg_on, quality) = (chance(&mut r, s, 0.3), r.range(40.0, 95.0));
    let (occ_on, occ_kind, occ_scale) = (
        chance(&mut r, s, OCCLUDER_PROBABILITY),
        r.below(3),
        r.range(0.7, 1.2),
    );

    out.sensor.exposure *= stops.exp2();
    if gamma_on && out.gamma.is_none() {
        out.gamma = Some(gamma);
    }
    let a = out.albedo.unwrap_or(Albedo {
        gain: 1.0,
        contrast: 1.0,
    });
    out.albedo = Some(Albedo {
        gain: a.gain * gain,
        contrast: a.contrast * contrast,
    });
    if spec_on && out.specular.is_none() {
        out.specular = Some(Specular {
            f0,
            roughness: rough,
        });
    }
    out.subsurface_deg = (out.subsurface_deg + subsurface).min(90.0);
    out.sensor.blur = (out.sensor.blur + blur).min(8.0);
    if defocus_on {
        out.defocus_px = (out.defocus_px + defocus).min(32.0);
    }
    if motion_on && out.motion_blur.is_none() {
        out.motion_blur = Some(MotionBlur {
            length_px: motion,
            angle_deg: angle,
        });
    }
    out.vignetting = (out.vignetting + vignetting).min(0.9);
    out.sensor.noise = (out.sensor.noise * noise).min(64.0);
    if jpeg_on && out.jpeg_quality.is_none() {
        out.jpeg_quality = Some(quality.round() as u8);
    }
    if occ_on && out.occluder.is_none() {
        let kind = [
            OccluderKind::Hand,
            OccluderKind::Microphone,
            OccluderKind::Hair,
        ][occ_kind];
        out.occluder = Some(Occluder {
            kind,
            scale: occ_scale,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strength_zero_is_the_base_and_draws_are_per_pair() {
        let base = RenderSettings::default();
        assert_eq!(pair_settings(&base, 0.0, 7, 3), base);
        let a = pair_settings(&base, 1.0, 7, 3);
        assert_eq!(a, pair_settings(&base, 1.0, 7, 3), "deterministic");
        assert_ne!(a, pair_settings(&base, 1.0, 7, 4), "per pair");
        assert_ne!(a, pair_settings(&base, 1.0, 8, 3), "per seed");
        a.validate().unwrap();
    }

    #[test]
    fn draws_stay_in_their_documented_ranges() {
        let base = RenderSettings::default();
        let n = 2000;
        let (mut jpeg, mut occ, mut spec) = (0, 0, 0);
        for i in 0..n {
            let v = pair_settings(&base, 1.0, 1, i);
            v.validate().unwrap();
            let stops = (v.sensor.exposure / base.sensor.exposure).log2();
            assert!((-1.0..=1.0).contains(&stops), "{stops}");
            let a = v.albedo.unwrap();
            assert!((0.75..=1.25).contains(&a.gain) && (0.5..=1.5).contains(&a.contrast));
            assert!((0.0..=25.0).contains(&v.subsurface_deg));
            assert!(v.sensor.noise >= base.sensor.noise && v.sensor.noise <= 3.0 * 1.5 + 1e-4);
            if let Some(q) = v.jpeg_quality {
                assert!((40..=95).contains(&q));
                jpeg += 1;
            }
            occ += v.occluder.is_some() as usize;
            spec += v.specular.is_some() as usize;
        }
        // probabilities 0.3, OCCLUDER_PROBABILITY and 0.6 within sampling error
        let f = |k: usize| k as f32 / n as f32;
        assert!((f(jpeg) - 0.3).abs() < 0.04, "{}", f(jpeg));
        assert!((f(occ) - OCCLUDER_PROBABILITY).abs() < 0.04, "{}", f(occ));
        assert!((f(spec) - 0.6).abs() < 0.04, "{}", f(spec));
        // half strength halves the probabilities and the ranges
        let half: Vec<_> = (0..n).map(|i| pair_settings(&base, 0.5, 1, i)).collect();
        let occ_half = half.iter().filter(|v| v.occluder.is_some()).count();
        assert!(
            (f(occ_half) - OCCLUDER_PROBABILITY / 2.0).abs() < 0.035,
            "{}",
            f(occ_half)
        );
        assert!(half.iter().all(|v| {
            let st = (v.sensor.exposure / base.sensor.exposure).log2();
            (-0.5..=0.5).contains(&st)
        }));
    }
}
