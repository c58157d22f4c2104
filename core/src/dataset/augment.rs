//! Training-sample augmentation (§4.1.3).
//!
//! Each training pair (I_n, Ŝ_n) yields M/N samples (I_n, Ŝ_n, S_m) with initial states:
//! - `me` expression states (a_m, r̂_n, t̂_n): the me closest *distinct* expressions of the
//!   training set to â_n, including â_n itself, by the sum of 3D distances over the sparse
//!   points ([`ShapeMetric`]). When the set holds expressions that tracking never seeds
//!   from (the lit design's sampled combinations), [`SEED_EXPRESSION_SHARE`] of the me are
//!   first the closest of the seed expressions
//!   ([`crate::dataset::design::TrainingSet::seed_expressions`]), then the rest the closest
//!   of all not yet chosen. Without that, a set of mostly combinations starts nearly every
//!   pair from combinations, the cascade learns few of the moves it makes online from the
//!   seeds, and ict-actor-b's reading of a full jawOpen fell to 0.78;
//! - 6·mr rotation states: r̂_n composed with ±k·sr about each rig axis, k = 1..mr;
//! - 6·mt translation states: t̂_n ± k·st along each rig axis, k = 1..mt.
//!
//! So M = (me + 6·mr + 6·mt)·N. Duplicated expressions (the same expression under several
//! illuminations) are counted once when finding neighbours, so the me neighbours really are me
//! different shapes.
//!
//! Weight noise (ferncap's, off in the paper's settings): every other initial state also gets
//! `noise_shapes` random blendshapes moved by U[−noise_max, noise_max] (clamped to [0, 1]).
//! The paper's initial states are clean training expressions, but online every regression
//! after the first frame starts from the previous solution, whose weights carry small
//! errors on many blendshapes. A regressor that never saw such states has learnt no pull back
//! towards zero for them: frame after frame, weights the images barely constrain (eyelids,
//! gaze) random-walk upward. Noisy initial states teach the regressor to remove them.

use glam::{Quat, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::ShapeMetric;
use crate::state::FaceState;

/// Augmentation settings; the paper's are me = 20, mr = mt = 2, sr = 1°, st = 1.5 mm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Augmentation {
    pub me: usize,
    pub mr: usize,
    pub mt: usize,
    /// Rotation step, degrees.
    pub sr_deg: f32,
    /// Translation step, mm.
    pub st_mm: f32,
    /// Weight noise: blendshapes perturbed in every other initial state (0: none, the paper).
    #[serde(default)]
    pub noise_shapes: usize,
    /// Weight noise: largest perturbation of a weight.
    #[serde(default)]
    pub noise_max: f32,
}

impl Default for Augmentation {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl Augmentation {
    /// The defaults (the paper's me, mr, mt, sr and st, ferncap's weight noise), the one
    /// place they are written.
    pub const DEFAULT: Augmentation = Augmentation {
        me: 20,
        mr: 2,
        mt: 2,
        sr_deg: 1.0,
        st_mm: 1.5,
        noise_shapes: 8,
        noise_max: 0.3,
    };
    /// The most expression seeds per pair (me).
    pub const MAX_ME: usize = 1000;
    /// The most rotation or translation steps per direction (mr, mt).
    pub const MAX_STEPS: usize = 100;
    /// The largest rotation step sr, degrees.
    pub const MAX_SR_DEG: f32 = 45.0;
    /// The largest translation step st, mm.
    pub const MAX_ST_MM: f32 = 100.0;

    /// Checks the counts and steps (ranges as ferntrain's properties; steps finite and ≥ 0).
    /// The most blendshapes weight noise perturbs per initial state.
    pub const MAX_NOISE_SHAPES: usize = 64;

    pub fn validate(&self) -> crate::Result<()> {
        let bad = |m: String| Err(crate::Error::invalid("augmentation", m));
        if self.me > Self::MAX_ME {
            return bad(format!("me must be 0..={}, got {}", Self::MAX_ME, self.me));
        }
        for (name, v) in [("mr", self.mr), ("mt", self.mt)] {
            if v > Self::MAX_STEPS {
                return bad(format!("{name} must be 0..={}, got {v}", Self::MAX_STEPS));
            }
        }
        for (name, v, max) in [
            ("sr (degrees)", self.sr_deg, Self::MAX_SR_DEG),
            ("st (mm)", self.st_mm, Self::MAX_ST_MM),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return bad(format!("{name} must be in [0, {max}], got {v}"));
            }
        }
        if self.noise_shapes > Self::MAX_NOISE_SHAPES {
            return bad(format!(
                "noise shapes must be 0..={}, got {}",
                Self::MAX_NOISE_SHAPES,
                self.noise_shapes
            ));
        }
        if !(self.noise_max.is_finite() && (0.0..=1.0).contains(&self.noise_max)) {
            return bad(format!(
                "noise max must be in [0, 1], got {}",
                self.noise_max
            ));
        }
        Ok(())
    }

    /// Samples per training pair: me + 6·mr + 6·mt (me limited by the distinct expressions).
    pub fn per_pair(&self, distinct_expressions: usize) -> usize {
        self.me.min(distinct_expressions) + 6 * self.mr + 6 * self.mt
    }
}

/// The share of each pair's `me` initial expressions drawn from the seed expressions when
/// the training set holds expressions that are not seeds: 5 of the paper's 20 (README,
/// "Training that transfers", stops 28 and 29; the lit design at NI 10 and a combination
/// share of 0.75). With none, ict-actor-b's `rom` read a full jawOpen at 0.78 and 0.7 held at
/// 0.58; with all of them it read 0.999, but `seed=1` scored 0.166 mm against 0.142; with
/// half, the suite lost most of what NI 10 had gained; with a quarter, the jaw reads 1.000 /
/// 0.992 at training seeds 1 / 2 and the suite keeps the gain.
pub const SEED_EXPRESSION_SHARE: f32 = 0.25;

/// One training sample: a pair index and an initial state.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub pair: usize,
    pub init: FaceState,
}

/// The distinct expressions among `states` (first occurrence order).
pub fn distinct_expressions(states: &[FaceState]) -> Vec<Vec<f32>> {
    distinct_with_index(states).0
}

/// The distinct expressions among `states` (first occurrence order), and the index of each
/// state's expression among them.
fn distinct_with_index(states: &[FaceState]) -> (Vec<Vec<f32>>, Vec<usize>) {
    let mut out: Vec<Vec<f32>> = Vec::new();
    let mut index = Vec::with_capacity(states.len());
    for s in states {
        match out.iter().position(|e| *e == s.weights) {
            Some(i) => index.push(i),
            None => {
                index.push(out.len());
                out.push(s.weights.clone());
            }
        }
    }
    (out, index)
}

/// Indices of the `k` expressions of `pool` closest to `a` (closest first).
pub fn nearest_expressions(
    metric: &ShapeMetric,
    pool: &[Vec<f32>],
    a: &[f32],
    k: usize,
) -> Vec<usize> {
    let mut d: Vec<(f32, usize)> = pool
        .iter()
        .enumerate()
        .map(|(i, e)| (metric.expression_distance(a, e), i))
        .collect();
    d.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    d.into_iter().take(k).map(|x| x.1).collect()
}

/// All augmented samples for the training pairs `states`; `seeds`: the distinct expressions
/// tracking seeds from (all of the set's when every one is a seed); `seed` drives the weight
/// noise.
pub fn augment(
    states: &[FaceState],
    seeds: &[Vec<f32>],
    metric: &ShapeMetric,
    aug: &Augmentation,
    seed: u64,
) -> Vec<Sample> {
    let mut out = clean_samples(states, seeds, metric, aug);
    if aug.noise_shapes > 0 && aug.noise_max > 0.0 {
        let mut rng = crate::rng::Rng::new(seed ^ 0x0090_15E5);
        for s in out.iter_mut().skip(1).step_by(2) {
            let b = s.init.weights.len();
            for j in rng.distinct(b, aug.noise_shapes.min(b)) {
                let w = &mut s.init.weights[j];
                *w = (*w + rng.symmetric(aug.noise_max)).clamp(0.0, 1.0);
            }
        }
    }
    out
}

/// The paper's initial states (no weight noise). The me expressions depend on the pair's
/// expression alone, so they are found once per distinct expression, in parallel (a search
/// of every distinct expression for each: quadratic in the set, serial it took 10 s of the
/// built-in actor's training at NI = 14); the samples are the same, in the same order.
fn clean_samples(
    states: &[FaceState],
    seeds: &[Vec<f32>],
    metric: &ShapeMetric,
    aug: &Augmentation,
) -> Vec<Sample> {
    let (all, expression) = distinct_with_index(states);
    let me = aug.me.min(all.len());
    // every expression a seed: the paper's me closest, in the order they always were
    let me_seed = if all.iter().all(|e| seeds.contains(e)) {
        0
    } else {
        ((me as f32 * SEED_EXPRESSION_SHARE).round() as usize).min(seeds.len())
    };
    // per distinct expression, its me initial expressions
    let initial: Vec<Vec<&Vec<f32>>> = all
        .par_iter()
        .map(|a| {
            let mut chosen: Vec<&Vec<f32>> = nearest_expressions(metric, seeds, a, me_seed)
                .into_iter()
                .map(|i| &seeds[i])
                .collect();
            for i in nearest_expressions(metric, &all, a, me) {
                if chosen.len() >= me {
                    break;
                }
                if !chosen.contains(&&all[i]) {
                    chosen.push(&all[i]);
                }
            }
            chosen
        })
        .collect();
    let axes = [Vec3::X, Vec3::Y, Vec3::Z];
    let mut out = Vec::with_capacity(states.len() * aug.per_pair(all.len()));
    for (n, s) in states.iter().enumerate() {
        for &w in &initial[expression[n]] {
            out.push(Sample {
                pair: n,
                init: FaceState {
                    weights: w.clone(),
                    ..s.clone()
                },
            });
        }
        for axis in axes {
            for k in 1..=aug.mr {
                for sign in [1.0f32, -1.0] {
                    let dq = Quat::from_axis_angle(axis, sign * k as f32 * aug.sr_deg.to_radians());
                    out.push(Sample {
                        pair: n,
                        init: FaceState {
                            rotation: (dq * s.rotation).normalize(),
                            ..s.clone()
                        },
                    });
                }
            }
        }
        for axis in axes {
            for k in 1..=aug.mt {
                for sign in [1.0f32, -1.0] {
                    let t = s.translation + axis * (sign * k as f32 * aug.st_mm);
                    out.push(Sample {
                        pair: n,
                        init: FaceState {
                            translation: t,
                            ..s.clone()
                        },
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metric(b: usize) -> ShapeMetric {
        // one point per blendshape direction, so distances are easy to predict
        let mut deltas = Vec::new();
        for v in 0..3 {
            for j in 0..b {
                deltas.push(if j % 3 == v {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.0; 3]
                });
            }
        }
        ShapeMetric {
            points: vec![[0.0; 3]; 3],
            deltas,
            blendshapes: b,
        }
    }

    #[test]
    fn counts_match_the_formula() {
        let b = 5;
        let mut states = vec![FaceState::neutral(b)];
        for j in 0..b {
            let mut s = FaceState::neutral(b);
            s.weights[j] = 1.0;
            states.push(s);
        }
        // the same expressions again (a second illumination): not new neighbours
        states.extend(states.clone());
        let aug = Augmentation {
            me: 4,
            mr: 2,
            mt: 3,
            sr_deg: 1.0,
            st_mm: 1.5,
            // the neighbours themselves, without the weight noise on top
            noise_shapes: 0,
            ..Augmentation::default()
        };
        let samples = augment(&states, &distinct_expressions(&states), &metric(b), &aug, 1);
        assert_eq!(samples.len(), (4 + 6 * 2 + 6 * 3) * states.len());
        // expression neighbours of a pair are distinct, and include the pair's own expression
        for (n, st) in states.iter().enumerate() {
            let e: Vec<&Vec<f32>> = samples
                .iter()
                .filter(|s| s.pair == n)
                .take(4)
                .map(|s| &s.init.weights)
                .collect();
            assert!(e.contains(&&st.weights));
            for i in 0..e.len() {
                for k in i + 1..e.len() {
                    assert_ne!(e[i], e[k], "pair {n} has duplicate neighbours");
                }
            }
        }
        // rotation states differ from the truth by k·sr
        let rot: Vec<&Sample> = samples
            .iter()
            .filter(|s| s.pair == 0 && s.init.rotation != Quat::IDENTITY)
            .collect();
        assert_eq!(rot.len(), 12);
        let max_angle = rot
            .iter()
            .map(|s| s.init.rotation.angle_between(Quat::IDENTITY).to_degrees())
            .fold(0.0, f32::max);
        assert!((max_angle - 2.0).abs() < 1e-3);
        let trans: Vec<&Sample> = samples
            .iter()
            .filter(|s| s.pair == 0 && s.init.translation != Vec3::ZERO)
            .collect();
        assert_eq!(trans.len(), 18);
        let max_t = trans
            .iter()
            .map(|s| s.init.translation.length())
            .fold(0.0, f32::max);
        assert!((max_t - 4.5).abs() < 1e-4);
    }

    #[test]
    fn a_share_of_the_initial_expressions_are_seeds_when_some_targets_are_not() {
        // seeds: neutral and each blendshape at 1; the targets also hold combinations near
        // them (as the lit design's sampled combinations), which tracking never seeds from
        // (three blendshapes: one metric point each)
        let b = 3;
        let mut seeds = vec![FaceState::neutral(b)];
        for j in 0..b {
            let mut s = FaceState::neutral(b);
            s.weights[j] = 1.0;
            seeds.push(s);
        }
        let mut states = seeds.clone();
        for j in 0..b {
            let mut s = FaceState::neutral(b);
            s.weights[j] = 0.75;
            s.weights[(j + 1) % b] = 0.25;
            states.push(s);
            let mut s = FaceState::neutral(b);
            s.weights[j] = 0.5;
            s.weights[(j + 1) % b] = 0.5;
            states.push(s);
        }
        let pool = distinct_expressions(&seeds);
        let aug = Augmentation {
            me: 8,
            mr: 0,
            mt: 0,
            noise_shapes: 0,
            ..Augmentation::default()
        };
        // the share's seeds first: 2 of 8 at a quarter
        let k = (8.0 * SEED_EXPRESSION_SHARE).round() as usize;
        assert!(
            (1..4).contains(&k),
            "the test needs 1 to 3 seeds first, not {k}"
        );
        let m = metric(b);
        let samples = augment(&states, &pool, &m, &aug, 1);
        assert_eq!(samples.len(), 8 * states.len());
        let all = distinct_expressions(&states);
        for (n, st) in states.iter().enumerate() {
            let init: Vec<&Vec<f32>> = samples
                .iter()
                .filter(|s| s.pair == n)
                .map(|s| &s.init.weights)
                .collect();
            // the k closest seeds first ...
            let near_seeds: Vec<&Vec<f32>> = nearest_expressions(&m, &pool, &st.weights, k)
                .into_iter()
                .map(|i| &pool[i])
                .collect();
            assert_eq!(init[..k], near_seeds[..], "pair {n}");
            // ... then the closest of all not yet chosen, the pair's own expression among
            // them when it is not a seed
            let rest: Vec<&Vec<f32>> = nearest_expressions(&m, &all, &st.weights, all.len())
                .into_iter()
                .map(|i| &all[i])
                .filter(|e| !near_seeds.contains(e))
                .take(8 - k)
                .collect();
            assert_eq!(init[k..], rest[..], "pair {n}");
            assert!(
                init.contains(&&st.weights),
                "pair {n} does not start from itself"
            );
            for i in 0..init.len() {
                for j in i + 1..init.len() {
                    assert_ne!(init[i], init[j], "pair {n} has duplicate initial states");
                }
            }
        }
        // a combination's closest seed is the shape it is mostly made of
        let first = samples
            .iter()
            .find(|s| s.pair == seeds.len())
            .expect("sample");
        assert_eq!(first.init.weights, seeds[1].weights);
        // every expression a seed: the me closest of all, the pair's own first
        let own = augment(&states, &all, &m, &aug, 1);
        for (n, st) in states.iter().enumerate() {
            let init: Vec<usize> = own
                .iter()
                .filter(|s| s.pair == n)
                .map(|s| {
                    all.iter()
                        .position(|e| *e == s.init.weights)
                        .expect("in the set")
                })
                .collect();
            assert_eq!(
                init,
                nearest_expressions(&m, &all, &st.weights, 8),
                "pair {n}"
            );
        }
    }

    #[test]
    fn me_is_limited_by_distinct_expressions() {
        let states = vec![FaceState::neutral(3); 4];
        let aug = Augmentation {
            me: 20,
            mr: 0,
            mt: 0,
            sr_deg: 1.0,
            st_mm: 1.0,
            ..Augmentation::default()
        };
        assert_eq!(
            augment(&states, &distinct_expressions(&states), &metric(3), &aug, 1).len(),
            4
        );
    }
}
