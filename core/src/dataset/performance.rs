//! Test performances (§6.2): keyframed, random, sparse blendshape combinations that no
//! training set contains, with camera shake.
//!
//! Every 20–50 frames a keyframe picks 2–4 blendshapes with weights in [0.2, 1.0]; frames in
//! between ease (smoothstep) from one keyframe to the next. Motion is smooth: a sum of three
//! sinusoids per degree of freedom, 0.1–1.2 Hz, with random phases.
//! - `seed=N`: camera shake within 70 % of the trained ranges (rotation, lateral and depth);
//! - `depth=N`: the head moving mostly along the rig's depth axis (up to ±6 mm), with small
//!   lateral (±0.8 mm) and rotational (±0.4°) motion, where a single camera is ill-posed
//!   (§6.3.1).
//!
//! - `rom` (or `rom=N`): range of motion, as actors perform it on set for calibration. Every
//!   blendshape in turn ramps 0 → 1 (12 frames, eased), holds at 1 (12 frames), ramps back to
//!   0 (12 frames) and rests at neutral (6 frames), under mild camera shake (35 % of the
//!   trained ranges; N seeds the shake);
//! - `holds`: static holds at the identity transform, as `rigrender weights=NAME=V` makes
//!   them: the neutral face, then every blendshape at 0.3 and at 0.7, 20 frames each. Each
//!   hold is a segment of its own (tracking restarts from neutral at its first frame), so it
//!   reads like a separate run; [`HOLD_AVERAGE`] are the frames a hold is read over.
//!
//! 830 frames at 60 fps by default (`rom` and `holds` have the length their blendshapes
//! give), constant illumination. A performance can be written to and read from JSON, so the
//! same one can be re-rendered.
//!
//! A performance is also a *truth*: a state file (JSON lines of [`StateRecord`], the take
//! format) with one state per frame, so that any renderer can render it and any footage can
//! be scored against one ([`Performance::truth_records`], [`Performance::load_truth`]). In a
//! truth, `frame` counts from 0, `pts_ns` is `frame / fps` in ns, `confidence` is 1, and
//! `tracking` is true except on the first frame of each segment of a performance made of
//! separate runs (`holds`): there it is false, and evaluation restarts tracking from neutral.

use std::path::Path;

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use super::design::Design;
use crate::rng::Rng;
use crate::state::{FaceState, StateRecord};
use crate::{Error, Result};

/// The two kinds of motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    Shake,
    Depth,
    /// Range of motion: every blendshape in turn, 0 → 1 → 0.
    Rom,
    /// Static holds of every blendshape at 0.3 and 0.7.
    Holds,
}

/// The weights every blendshape is held at in a `holds` performance.
pub const HOLD_VALUES: [f32; 2] = [0.3, 0.7];
/// Frames per hold in a `holds` performance.
pub const HOLD_FRAMES: usize = 20;
/// The frames of a hold (from its start) that a reading averages: 5–19, after tracking has
/// settled from neutral.
pub const HOLD_AVERAGE: std::ops::Range<usize> = 5..20;
/// Frames of one blendshape in a `rom` performance: ramp up, hold, ramp down, rest.
const ROM_PHASES: [usize; 4] = [12, 12, 12, 6];

/// One frame of a performance file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerformanceFrame {
    pub weights: Vec<f32>,
    /// Quaternion (x, y, z, w).
    pub rotation: [f32; 4],
    pub translation_mm: [f32; 3],
}

/// A test performance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Performance {
    pub name: String,
    pub fps: f32,
    /// The light it is rendered under (a preset or probe file).
    pub light: String,
    pub blendshapes: Vec<String>,
    pub frames: Vec<PerformanceFrame>,
    /// First frames of segments that are tracked as separate runs: tracking restarts from
    /// neutral at each (empty: one continuous run).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<usize>,
}

/// How to generate a random performance.
#[derive(Clone, Debug)]
pub struct PerformanceSpec {
    pub seed: u64,
    pub motion: Motion,
    pub frames: usize,
    pub fps: f32,
    pub light: String,
}

impl PerformanceSpec {
    /// Parses `seed=N`, `depth=N`, `rom`, `rom=N` or `holds`.
    pub fn parse(spec: &str) -> Option<Self> {
        let spec = spec.trim();
        let (kind, n) = match spec {
            "rom" => ("rom", "1"),
            "holds" => ("holds", "0"),
            _ => spec.split_once('=')?,
        };
        let seed: u64 = n.trim().parse().ok()?;
        let motion = match kind.trim() {
            "seed" => Motion::Shake,
            "depth" => Motion::Depth,
            "rom" => Motion::Rom,
            "holds" => Motion::Holds,
            _ => return None,
        };
        Some(PerformanceSpec {
            seed,
            motion,
            frames: 830,
            fps: 60.0,
            light: "studio".into(),
        })
    }
}

fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Smooth random motion in [−1, 1]: three sinusoids with random frequencies and phases.
struct Wobble {
    terms: [(f32, f32, f32); 3],
}

impl Wobble {
    fn new(rng: &mut Rng) -> Self {
        let mut terms = [(0.0, 0.0, 0.0); 3];
        for t in &mut terms {
            *t = (
                rng.range(0.1, 1.2),
                rng.range(0.0, std::f32::consts::TAU),
                rng.range(0.3, 1.0),
            );
        }
        Wobble { terms }
    }
    fn at(&self, seconds: f32) -> f32 {
        let norm: f32 = self.terms.iter().map(|t| t.2).sum();
        self.terms
            .iter()
            .map(|(f, p, a)| a * (std::f32::consts::TAU * f * seconds + p).sin())
            .sum::<f32>()
            / norm
    }
}

impl Performance {
    /// A random performance for a rig with `names` blendshapes, trained with `design`'s
    /// shake ranges, on a camera rig whose depth axis is `depth_axis`.
    pub fn generate(
        spec: &PerformanceSpec,
        names: &[String],
        design: &Design,
        depth_axis: Vec3,
    ) -> Self {
        match spec.motion {
            Motion::Rom => return Self::rom(spec, names, design, depth_axis),
            Motion::Holds => return Self::holds(spec, names),
            Motion::Shake | Motion::Depth => {}
        }
        let b = names.len();
        let mut rng = Rng::new(spec.seed.wrapping_mul(0x9E37_79B9).wrapping_add(17));
        // keyframes
        let mut keys: Vec<(usize, Vec<f32>)> = vec![(0, vec![0.0; b])];
        let mut f = 0;
        while f < spec.frames {
            f += 20 + rng.below(31);
            let mut w = vec![0.0; b];
            let k = 2 + rng.below(3);
            for j in rng.distinct(b, k.min(b)) {
                w[j] = rng.range(0.2, 1.0);
            }
            keys.push((f, w));
        }
        let wob: Vec<Wobble> = (0..6).map(|_| Wobble::new(&mut rng)).collect();
        let (e1, e2) = depth_axis.any_orthonormal_pair();
        let (rot, lat, dep) = match spec.motion {
            Motion::Shake | Motion::Rom | Motion::Holds => (
                0.7 * design.rotation_deg.to_radians(),
                0.7 * design.lateral_mm,
                0.7 * design.depth_mm.min(design.lateral_mm.max(1.0) * 2.0),
            ),
            Motion::Depth => (0.4f32.to_radians(), 0.8, 6.0),
        };
        let mut frames = Vec::with_capacity(spec.frames);
        let mut ki = 0;
        for i in 0..spec.frames {
            while ki + 1 < keys.len() && keys[ki + 1].0 <= i {
                ki += 1;
            }
            let (f0, w0) = &keys[ki];
            let (f1, w1) = &keys[(ki + 1).min(keys.len() - 1)];
            let s = if f1 > f0 {
                smoothstep((i - f0) as f32 / (f1 - f0) as f32)
            } else {
                0.0
            };
            let weights: Vec<f32> = w0.iter().zip(w1).map(|(a, b)| a + s * (b - a)).collect();
            let t = i as f32 / spec.fps;
            let q = Quat::from_euler(
                glam::EulerRot::XYZ,
                rot * wob[0].at(t),
                rot * wob[1].at(t),
                rot * wob[2].at(t),
            );
            let tr = e1 * (lat * wob[3].at(t))
                + e2 * (lat * wob[4].at(t))
                + depth_axis * (dep * wob[5].at(t));
            frames.push(PerformanceFrame {
                weights,
                rotation: q.to_array(),
                translation_mm: tr.to_array(),
            });
        }
        let kind = match spec.motion {
            Motion::Depth => "depth",
            _ => "seed",
        };
        Performance {
            name: format!("{kind}={}", spec.seed),
            fps: spec.fps,
            light: spec.light.clone(),
            blendshapes: names.to_vec(),
            frames,
            segments: Vec::new(),
        }
    }

    /// The `rom` performance: every blendshape in turn 0 → 1 → 0 (see the module doc), under
    /// camera shake within 35 % of `design`'s ranges.
    fn rom(spec: &PerformanceSpec, names: &[String], design: &Design, depth_axis: Vec3) -> Self {
        let b = names.len();
        let mut rng = Rng::new(spec.seed.wrapping_mul(0x5851_F42D).wrapping_add(29));
        let wob: Vec<Wobble> = (0..6).map(|_| Wobble::new(&mut rng)).collect();
        let (e1, e2) = depth_axis.any_orthonormal_pair();
        let (rot, lat, dep) = (
            0.35 * design.rotation_deg.to_radians(),
            0.35 * design.lateral_mm,
            0.35 * design.depth_mm.min(design.lateral_mm.max(1.0) * 2.0),
        );
        let [up, hold, down, rest] = ROM_PHASES;
        let per = up + hold + down + rest;
        let mut frames = Vec::with_capacity(b * per);
        for j in 0..b {
            for k in 0..per {
                let v = if k < up {
                    smoothstep((k + 1) as f32 / up as f32)
                } else if k < up + hold {
                    1.0
                } else if k < up + hold + down {
                    1.0 - smoothstep((k + 1 - up - hold) as f32 / down as f32)
                } else {
                    0.0
                };
                let mut weights = vec![0.0; b];
                weights[j] = v;
                let t = frames.len() as f32 / spec.fps;
                let q = Quat::from_euler(
                    glam::EulerRot::XYZ,
                    rot * wob[0].at(t),
                    rot * wob[1].at(t),
                    rot * wob[2].at(t),
                );
                let tr = e1 * (lat * wob[3].at(t))
                    + e2 * (lat * wob[4].at(t))
                    + depth_axis * (dep * wob[5].at(t));
                frames.push(PerformanceFrame {
                    weights,
                    rotation: q.to_array(),
                    translation_mm: tr.to_array(),
                });
            }
        }
        Performance {
            name: if spec.seed == 1 {
                "rom".into()
            } else {
                format!("rom={}", spec.seed)
            },
            fps: spec.fps,
            light: spec.light.clone(),
            blendshapes: names.to_vec(),
            frames,
            segments: Vec::new(),
        }
    }

    /// The `holds` performance: neutral, then every blendshape at each of [`HOLD_VALUES`],
    /// [`HOLD_FRAMES`] static frames each at the identity transform, one segment per hold.
    fn holds(spec: &PerformanceSpec, names: &[String]) -> Self {
        let b = names.len();
        let mut frames = Vec::with_capacity((1 + b * HOLD_VALUES.len()) * HOLD_FRAMES);
        let mut segments = Vec::with_capacity(1 + b * HOLD_VALUES.len());
        let mut hold = |weights: Vec<f32>| {
            segments.push(frames.len());
            for _ in 0..HOLD_FRAMES {
                frames.push(PerformanceFrame {
                    weights: weights.clone(),
                    rotation: Quat::IDENTITY.to_array(),
                    translation_mm: [0.0; 3],
                });
            }
        };
        hold(vec![0.0; b]);
        for j in 0..b {
            for &v in &HOLD_VALUES {
                let mut w = vec![0.0; b];
                w[j] = v;
                hold(w);
            }
        }
        Performance {
            name: "holds".into(),
            fps: spec.fps,
            light: spec.light.clone(),
            blendshapes: names.to_vec(),
            frames,
            segments,
        }
    }

    /// Whether tracking restarts at frame `i` (the first frame of a segment).
    pub fn starts_segment(&self, i: usize) -> bool {
        self.segments.binary_search(&i).is_ok()
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The state of frame `i`.
    pub fn state(&self, i: usize) -> FaceState {
        let f = &self.frames[i];
        FaceState {
            weights: f.weights.clone(),
            rotation: Quat::from_array(f.rotation).normalize(),
            translation: Vec3::from_array(f.translation_mm),
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Reads a performance file (a regular file of at most [`crate::limits::MAX_RIG_BYTES`])
    /// and checks it.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::limits::read_text(path, crate::limits::MAX_RIG_BYTES, "performance")?;
        let p: Performance = serde_json::from_str(&text).map_err(|e| {
            Error::invalid(
                path.display().to_string(),
                format!("not a performance file: {e}"),
            )
        })?;
        p.validate()
            .map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))?;
        Ok(p)
    }

    pub fn validate(&self) -> Result<()> {
        let b = self.blendshapes.len();
        if self.segments.windows(2).any(|w| w[0] >= w[1])
            || self
                .segments
                .last()
                .is_some_and(|&s| s >= self.frames.len())
        {
            return Err(Error::invalid(
                "performance",
                "segments must be increasing frame indices within the performance",
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(Error::invalid("performance", "fps must be positive"));
        }
        for (i, f) in self.frames.iter().enumerate() {
            if f.weights.len() != b {
                return Err(Error::invalid(
                    "performance",
                    format!(
                        "frame {i} has {} weights for {b} blendshapes",
                        f.weights.len()
                    ),
                ));
            }
            if f.weights
                .iter()
                .chain(&f.rotation)
                .chain(&f.translation_mm)
                .any(|v| !v.is_finite())
            {
                return Err(Error::invalid(
                    "performance",
                    format!("frame {i} has a non-finite value"),
                ));
            }
            let max = crate::limits::MAX_COORD_MM;
            if f.translation_mm.iter().any(|v| v.abs() > max)
                || f.weights.iter().any(|v| v.abs() > 1e3)
            {
                return Err(Error::invalid(
                    "performance",
                    format!(
                        "frame {i} has a translation beyond ±{max} mm or a weight beyond ±1000"
                    ),
                ));
            }
            if Quat::from_array(f.rotation).length() < 1e-3 {
                return Err(Error::invalid(
                    "performance",
                    format!("frame {i} has a zero rotation quaternion"),
                ));
            }
        }
        Ok(())
    }

    /// The performance as truth states, one per frame (see the module documentation).
    pub fn truth_records(&self) -> Vec<StateRecord> {
        let ns_per_frame = 1e9 / self.fps as f64;
        (0..self.len())
            .map(|i| {
                let f = &self.frames[i];
                StateRecord {
                    frame: i as u64,
                    pts_ns: Some((i as f64 * ns_per_frame).round() as u64),
                    timecode: None,
                    weights: self
                        .blendshapes
                        .iter()
                        .cloned()
                        .zip(f.weights.iter().copied())
                        .collect(),
                    rotation: f.rotation,
                    translation_mm: f.translation_mm,
                    confidence: 1.0,
                    tracking: !self.starts_segment(i),
                }
            })
            .collect()
    }

    /// A truth from state records (in frame order) for a rig with blendshape `names`: every
    /// record must give every one of them, and no other. `light` is the light it is said to
    /// be rendered under (a state file has none). The frame rate comes from `pts_ns` (60 fps
    /// without); records with `tracking: false` start segments.
    pub fn from_truth(
        name: &str,
        records: &[StateRecord],
        names: &[String],
        light: &str,
    ) -> Result<Self> {
        if records.is_empty() {
            return Err(Error::invalid(format!("truth {name}"), "has no states"));
        }
        let mut frames = Vec::with_capacity(records.len());
        let mut segments = Vec::new();
        for (i, r) in records.iter().enumerate() {
            if let Some((extra, _)) = r.weights.iter().find(|(n, _)| !names.contains(n)) {
                return Err(Error::invalid(
                    format!("truth {name}"),
                    format!(
                        "state {i} (frame {}) has blendshape {extra:?}, which the rig does not",
                        r.frame
                    ),
                ));
            }
            let s = r
                .state(names)
                .map_err(|e| Error::invalid(format!("truth {name}"), e.to_string()))?;
            frames.push(PerformanceFrame {
                weights: s.weights,
                rotation: r.rotation,
                translation_mm: r.translation_mm,
            });
            if !r.tracking {
                segments.push(i);
            }
        }
        let fps = match (records[0].pts_ns, records[records.len() - 1].pts_ns) {
            (Some(a), Some(b)) if b > a => {
                ((records.len() - 1) as f64 * 1e9 / (b - a) as f64) as f32
            }
            _ => 60.0,
        };
        let p = Performance {
            name: name.to_string(),
            fps,
            light: light.to_string(),
            blendshapes: names.to_vec(),
            frames,
            segments,
        };
        p.validate()
            .map_err(|e| Error::invalid(format!("truth {name}"), e.to_string()))?;
        Ok(p)
    }

    /// Reads a truth state file ([`Self::from_truth`]), checking every line as a take is
    /// checked ([`crate::take::TakeReader`]). The performance is named after the file.
    pub fn load_truth(path: &Path, names: &[String], light: &str) -> Result<Self> {
        let mut reader = crate::take::TakeReader::open(path)?;
        let mut records = Vec::new();
        while let Some(r) = reader.next_record()? {
            records.push(r);
        }
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        Self::from_truth(&name, &records, names, light)
            .map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))
    }

    /// Writes the truth state file of this performance.
    pub fn save_truth(&self, path: &Path) -> Result<()> {
        let text: String = self.truth_records().iter().map(|r| r.to_line()).collect();
        std::fs::write(path, text).map_err(|e| Error::io(path, e))
    }

    /// Weights re-ordered for a rig with blendshape `names`: every performance blendshape must
    /// exist in the rig.
    pub fn for_rig(&self, names: &[String]) -> Result<Performance> {
        let map: Vec<usize> = self
            .blendshapes
            .iter()
            .map(|n| {
                names.iter().position(|m| m == n).ok_or_else(|| {
                    Error::invalid("performance", format!("blendshape {n:?} is not in the rig"))
                })
            })
            .collect::<Result<_>>()?;
        let mut p = self.clone();
        p.blendshapes = names.to_vec();
        for f in &mut p.frames {
            let mut w = vec![0.0; names.len()];
            for (k, &j) in map.iter().enumerate() {
                w[j] = f.weights[k];
            }
            f.weights = w;
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::design::DesignKind;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("b{i}")).collect()
    }

    #[test]
    fn performances_are_sparse_smooth_and_in_range() {
        let d = Design::new(DesignKind::Basic);
        let p = Performance::generate(
            &PerformanceSpec::parse("seed=3").unwrap(),
            &names(30),
            &d,
            Vec3::NEG_Z,
        );
        assert_eq!(p.len(), 830);
        let mut max_active = 0;
        for (i, f) in p.frames.iter().enumerate() {
            let q = Quat::from_array(f.rotation);
            assert!(q.angle_between(Quat::IDENTITY).to_degrees() < 3.0 * 3f32.sqrt());
            let t = Vec3::from_array(f.translation_mm);
            assert!(
                t.z.abs() <= 5.7 && t.x.abs() <= 2.9 && t.y.abs() <= 2.9,
                "{t:?}"
            );
            if i > 0 {
                let prev = Vec3::from_array(p.frames[i - 1].translation_mm);
                assert!((t - prev).length() < 0.5, "motion is smooth");
            }
            max_active = max_active.max(f.weights.iter().filter(|w| **w > 0.0).count());
            assert!(f.weights.iter().all(|w| (0.0..=1.0).contains(w)));
        }
        assert!((2..=8).contains(&max_active));
        // reproducible, and JSON round trip
        let again = Performance::generate(
            &PerformanceSpec::parse("seed=3").unwrap(),
            &names(30),
            &d,
            Vec3::NEG_Z,
        );
        assert_eq!(p, again);
        let back: Performance = serde_json::from_str(&p.to_json()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn depth_motion_is_mostly_along_the_axis() {
        let d = Design::new(DesignKind::Basic);
        let p = Performance::generate(
            &PerformanceSpec::parse("depth=1").unwrap(),
            &names(10),
            &d,
            Vec3::NEG_Z,
        );
        let (mut depth, mut lat) = (0.0f32, 0.0f32);
        for f in &p.frames {
            depth = depth.max(f.translation_mm[2].abs());
            lat = lat.max(f.translation_mm[0].abs().max(f.translation_mm[1].abs()));
        }
        assert!(
            depth > 3.0 && depth <= 6.0 && lat < 1.0,
            "depth {depth} lateral {lat}"
        );
        assert!(PerformanceSpec::parse("bogus=1").is_none());
    }

    #[test]
    fn truths_round_trip_with_their_segments() {
        let d = Design::new(DesignKind::Basic);
        let n = names(5);
        for spec in ["seed=2", "holds"] {
            let mut spec = PerformanceSpec::parse(spec).unwrap();
            spec.frames = 90;
            let p = Performance::generate(&spec, &n, &d, Vec3::NEG_Z);
            let recs = p.truth_records();
            assert_eq!(recs.len(), p.len());
            assert_eq!(recs[1].pts_ns, Some(16_666_667));
            let mut back = Performance::from_truth(&p.name, &recs, &n, &p.light).unwrap();
            assert!((back.fps - 60.0).abs() < 1e-4, "{}", back.fps);
            back.fps = p.fps;
            assert_eq!(back, p);
            // through a file, the rig's blendshapes in another order
            let path = std::env::temp_dir().join(format!(
                "ferncap-truth-{}-{}.jsonl",
                std::process::id(),
                p.name
            ));
            p.save_truth(&path).unwrap();
            let rev: Vec<String> = n.iter().rev().cloned().collect();
            let q = Performance::load_truth(&path, &rev, "studio").unwrap();
            assert_eq!(q.state(7).weights[0], p.state(7).weights[4]);
            assert_eq!(q.segments, p.segments);
            // a rig without one of the truth's blendshapes, or with one it lacks
            let e = Performance::load_truth(&path, &n[..4], "studio").unwrap_err();
            assert!(e.to_string().contains("\"b4\""), "{e}");
            let mut more = n.clone();
            more.push("extra".into());
            let e = Performance::load_truth(&path, &more, "studio").unwrap_err();
            assert!(e.to_string().contains("extra"), "{e}");
            let _ = std::fs::remove_file(&path);
        }
        assert_eq!(
            PerformanceSpec::parse("holds")
                .map(|s| Performance::generate(&s, &n, &d, Vec3::NEG_Z))
                .unwrap()
                .truth_records()
                .iter()
                .filter(|r| !r.tracking)
                .count(),
            1 + 5 * HOLD_VALUES.len()
        );
    }

    #[test]
    fn bad_files_are_rejected() {
        let d = Design::new(DesignKind::Basic);
        let mut p = Performance::generate(
            &PerformanceSpec::parse("seed=1").unwrap(),
            &names(4),
            &d,
            Vec3::NEG_Z,
        );
        p.frames[3].weights.pop();
        assert!(p.validate().is_err());
        p.frames[3].weights.push(f32::NAN);
        assert!(p.validate().is_err());
    }
}
