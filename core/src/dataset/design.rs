//! Training-set designs [E×I, V] (§5, Table 1) and their rendering.
//!
//! A design samples three axes: expressions E (the neutral, every blendshape at weight 1,
//! optional stepped weights and sampled combinations), illuminations I and rig transforms V
//! (random shake around identity). Every expression is rendered in NI blocks at the identity
//! transform (NE·NI pairs); then NV pairs each combine one sampled transform with an
//! expression (cycling through E) under the stage light. So N = NE·NI + NV.
//!
//! The first block is lit by the design's light as given (the stage's own light). In the lit
//! design, each pair of the other NI − 1 blocks is lit by its own light drawn from a pool of
//! environments (light probes or built-in presets) under a random rotation and intensity
//! ([`Design::lightings`]). The paper lights a whole block with one illumination; drawing
//! per pair covers NE·(NI − 1) lights for the same renders, and keeping the stage light
//! keeps the clean accuracy of the basic design (measured in the README, "Training that
//! transfers").
//!
//! Choices where the paper is silent: the viewpoint pairs cycle through the expressions
//! (rather than all being neutral) so transform corrections are learnt across expressions;
//! transforms are drawn uniformly within the shake ranges, with depth (along the camera
//! rig's mean viewing direction) and lateral translation ranges set separately.

use std::path::PathBuf;

use glam::{Quat, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::CameraRig;
use crate::imgproc::{PyramidScratch, Sampling, Views};
use crate::render::{Lighting, RenderSettings, Renderer};
use crate::rig::Rig;
use crate::rng::Rng;
use crate::state::FaceState;

/// The designs' stepped weights by default: every blendshape also at 0.5, so the training
/// set holds partial expressions as well as the extremes (held shapes read closer to their
/// value; measured in the README). `none` or an empty list: the paper's extremes only.
pub const DEFAULT_STEPS: &str = "*:2";

/// The design `ferncap train` uses by default: the production design, robust to the stage's
/// light (README, the robustness suite).
pub const DEFAULT_KIND: DesignKind = DesignKind::Lit;

/// The lit design's illuminations by default (the production design; README, "Training that
/// transfers"). 14 since stop 30 (10 at stop 29, 6 before), with [`LIT_COMBINATION_SHARE`]
/// 0.75 and a quarter of each pair's initial expressions from the seeds
/// ([`crate::dataset::augment::SEED_EXPRESSION_SHARE`]): 1570 pairs for ict-actor-b against
/// 1142 at 10, and 99–142 s to train stereo on the 2-core development machine over training
/// seeds 1 to 5 (75–91 s at 10), after stop 30's 16-bit selection rows
/// ([`crate::regress::select::QuantizedRows`]). The suite at seeds 1 to 5, the same trainer:
/// all rows but calibration 0.173 / 0.169 / 0.189 / 0.180 / 0.192 mm against 0.177 / 0.176
/// / 0.216 / 0.186 / 0.196 at 10; their weight MAE 0.0063 / 0.0071 / 0.0076 / 0.0084 /
/// 0.0084 against 0.0083 / 0.0081 / 0.0081 / 0.0083 / 0.0081; the unseen studio probe 0.197
/// / 0.179 / 0.195 / 0.183 / 0.192 mm against 0.210 / 0.195 / 0.196 / 0.208 / 0.227.
pub const LIT_ILLUMINATIONS: usize = 14;
/// The lit design's per-pair appearance variation by default ([`super::variation`]).
pub const LIT_VARIATION: f32 = 0.5;
/// The lit design's share of drawn lights that mix two environments ([`Design::light_mix`]):
/// none, an option. At 0.5 on the robustness suite's design (ict-actor-b, seeds 1–5, studio
/// probe held out; README, "Training that transfers") the clean run, the rows and their
/// weight MAE were lower at every seed and the unseen studio probe lower in millimetres at
/// four (its ratio 1.21–1.31 × against 1.12–1.45 ×); on the default design (seeds 1 / 2) one
/// seed was better nearly everywhere and the other streamed more spurious weight (`seed=1`
/// 0.049 against 0.028, `rom` 0.009 against 0.004).
pub const LIT_LIGHT_MIX: f32 = 0.0;
/// The share of the lit design's drawn-light pairs whose expression is a sampled combination
/// by default ([`Design::combination_share`]). Stop 25 measured 0.5 on the robustness suite
/// (README, "Training that transfers") at training seeds 1 to 5 against none: all rows but
/// calibration 0.191 / 0.171 / 0.222 / 0.197 / 0.226 mm against 0.215 / 0.187 / 0.223 /
/// 0.213 / 0.243, their weight MAE 0.0087 / 0.0082 / 0.0074 / 0.0094 / 0.0107 against
/// 0.0097 / 0.0085 / 0.0088 / 0.0096 / 0.0109. 0.75 since stop 29, with
/// [`LIT_ILLUMINATIONS`] 10, now 14 ([`LIT_ILLUMINATIONS`] has the figures).
pub const LIT_COMBINATION_SHARE: f32 = 0.75;

/// Parses stepped weights, `name:steps,…` (`jawOpen:4` adds jawOpen at 0.25, 0.5 and 0.75;
/// `*` steps every blendshape; `none` or empty: no steps).
pub fn parse_steps(spec: &str) -> Result<Vec<(String, usize)>> {
    let mut out = Vec::new();
    if spec.trim() == "none" {
        return Ok(out);
    }
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let bad = |m: String| Error::invalid("design steps", m);
        let (name, n) = item
            .split_once(':')
            .ok_or_else(|| bad(format!("{item:?} is not name:steps (e.g. jawOpen:4)")))?;
        let n: usize = n
            .trim()
            .parse()
            .ok()
            .filter(|n| (1..=1000).contains(n))
            .ok_or_else(|| bad(format!("{n:?} in {item:?} is not a count 1..=1000")))?;
        out.push((name.trim().to_string(), n));
    }
    Ok(out)
}
use crate::{Error, Result};

/// Named designs mirroring Table 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DesignKind {
    /// NI = 1 (HelmetRigBasic).
    Basic,
    /// NI illuminations (HelmetRigA / StaticRigSynth).
    Lit,
    /// Basic plus NC sampled blendshape combinations (as HelmetRigB extends its shapes).
    Extended,
}

impl std::fmt::Display for DesignKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DesignKind::Basic => "basic",
            DesignKind::Lit => "lit",
            DesignKind::Extended => "extended",
        })
    }
}

impl std::str::FromStr for DesignKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "basic" => Ok(DesignKind::Basic),
            "lit" => Ok(DesignKind::Lit),
            "extended" => Ok(DesignKind::Extended),
            _ => Err(Error::invalid(
                "design",
                format!("{s:?}: expected basic, lit or extended"),
            )),
        }
    }
}

/// A training-set design. Sizes default per kind; all are settable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Design {
    pub kind: DesignKind,
    /// NI: illuminations (1 for basic and extended).
    pub illuminations: usize,
    /// NV: sampled rig transforms.
    pub viewpoints: usize,
    /// NC: sampled blendshape combinations (extended only).
    pub combinations: usize,
    /// The share of the lit design's drawn-light pairs (blocks 2 to NI) whose expression is
    /// a sampled combination of 2 to 4 blendshapes at weights ¼, ½, ¾ or 1 (as the extended
    /// design samples them) instead of the block's own expression; drawn per pair. The
    /// stage-light block and the viewpoint pairs keep the expressions E. The paper repeats
    /// E in every illumination block; a performance combines shapes, and on the same number
    /// of renders the combinations taught the ferns what E alone did not (measured in
    /// [`LIT_COMBINATION_SHARE`]). Lit only; 0: the paper's [E×I, V].
    #[serde(default)]
    pub combination_share: f32,
    /// Extra expressions stepping one weight between 0 and 1: (name, steps) adds
    /// weights 1/steps, 2/steps, … (steps−1)/steps of that blendshape (`*`: of every one).
    pub steps: Vec<(String, usize)>,
    /// Rotation shake range, ± degrees about each axis.
    pub rotation_deg: f32,
    /// Lateral translation shake range, ± mm.
    pub lateral_mm: f32,
    /// Depth translation range (along the rig's depth axis), ± mm.
    pub depth_mm: f32,
    /// The illumination of basic/extended sets and of the viewpoint pairs: a light preset or
    /// probe file.
    pub light: String,
    /// Environments the lit design draws from: presets or probe files. Empty = the built-in
    /// presets (but `flat`) and the light probes in the shared assets when present.
    pub light_pool: Vec<String>,
    /// Per-pair appearance variation strength in [0, 1] ([`super::variation`]): every
    /// training pair rendered with its own skin, camera response, optics, compression and
    /// occluder around the render settings. 0: every pair with the
    /// same settings (the paper's set).
    #[serde(default)]
    pub variation: f32,
    /// Lit design: the share, 0–1, of the drawn lights that are a mix of two pool
    /// environments, each under its own random rotation, weighted w and 1 − w with w in
    /// [0.3, 0.7] ([`crate::render::light::Environment::mix`]), instead of one. A stage lit
    /// from several sides at once (a key and a fill, two soft boxes) has a light no single
    /// probe shows: little band-1 shading and much band-2. 0: one environment each.
    #[serde(default)]
    pub light_mix: f32,
    pub seed: u64,
}

impl Design {
    /// The shake range this design samples its rig transforms in (the trained range that
    /// tracking checks states against).
    pub fn shake(&self) -> crate::regress::ShakeRange {
        crate::regress::ShakeRange {
            rotation_deg: self.rotation_deg,
            lateral_mm: self.lateral_mm,
            depth_mm: self.depth_mm,
        }
    }

    /// The defaults of a kind: basic NV = 72; lit NI = [`LIT_ILLUMINATIONS`] with appearance
    /// variation [`LIT_VARIATION`] (the production design); extended NC = 100.
    pub fn new(kind: DesignKind) -> Self {
        Design {
            kind,
            illuminations: if kind == DesignKind::Lit {
                LIT_ILLUMINATIONS
            } else {
                1
            },
            viewpoints: 72,
            combinations: if kind == DesignKind::Extended { 100 } else { 0 },
            combination_share: if kind == DesignKind::Lit {
                LIT_COMBINATION_SHARE
            } else {
                0.0
            },
            steps: parse_steps(DEFAULT_STEPS).unwrap_or_default(),
            rotation_deg: crate::regress::ShakeRange::DEFAULT.rotation_deg,
            lateral_mm: crate::regress::ShakeRange::DEFAULT.lateral_mm,
            depth_mm: crate::regress::ShakeRange::DEFAULT.depth_mm,
            light: "studio".into(),
            light_pool: Vec::new(),
            variation: if kind == DesignKind::Lit {
                LIT_VARIATION
            } else {
                0.0
            },
            light_mix: if kind == DesignKind::Lit {
                LIT_LIGHT_MIX
            } else {
                0.0
            },
            seed: 1,
        }
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::invalid("design", m.to_string()));
        if self.illuminations == 0 {
            return bad("needs at least one illumination");
        }
        if self.kind != DesignKind::Lit && self.illuminations != 1 {
            return bad("only the lit design has several illuminations");
        }
        if !(self.rotation_deg >= 0.0 && self.lateral_mm >= 0.0 && self.depth_mm >= 0.0) {
            return bad("shake ranges must be ≥ 0");
        }
        if !(0.0..=super::variation::MAX_STRENGTH).contains(&self.variation) {
            return bad("the appearance variation must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.light_mix) {
            return bad("the light mix share must be in [0, 1]");
        }
        if self.kind != DesignKind::Lit && self.light_mix > 0.0 {
            return bad("a light mix needs the lit design (the others render one light)");
        }
        if !(0.0..=1.0).contains(&self.combination_share) {
            return bad("the combination share must be in [0, 1]");
        }
        if self.kind != DesignKind::Lit && self.combination_share > 0.0 {
            return bad(
                "only the lit design draws combinations for its drawn-light pairs (the extended design adds NC of its own)",
            );
        }
        if self.rotation_deg > 45.0 || self.lateral_mm > 100.0 || self.depth_mm > 100.0 {
            return bad(
                "shake ranges are implausibly large (rotation ≤ 45°, translation ≤ 100 mm)",
            );
        }
        Ok(())
    }

    /// Training pair `i`'s render settings, for a pair under lighting `lighting` (its index
    /// in [`Self::lightings`]): `base` varied at this design's strength ([`super::variation`]).
    /// In the lit design the stage-light pairs (the first block and the viewpoint pairs) keep
    /// `base`: they are the basic set, and the varied blocks under drawn lights teach the
    /// robustness (held shapes read closer to their value: measured in the README).
    pub fn pair_settings(
        &self,
        base: &RenderSettings,
        i: usize,
        lighting: usize,
    ) -> RenderSettings {
        if self.kind == DesignKind::Lit && lighting == 0 {
            return *base;
        }
        super::variation::pair_settings(base, self.variation, self.seed, i)
    }

    /// The expressions E (neutral first).
    pub fn expressions(&self, rig: &Rig) -> Result<Vec<Vec<f32>>> {
        let b = rig.blendshape_count();
        let mut out = vec![vec![0.0; b]];
        for j in 0..b {
            let mut w = vec![0.0; b];
            w[j] = 1.0;
            out.push(w);
        }
        for (name, n) in &self.steps {
            let shapes: Vec<usize> = if name == "*" {
                (0..b).collect()
            } else {
                vec![rig.blendshape_index(name).ok_or_else(|| {
                    Error::invalid(
                        "design steps",
                        format!("the rig has no blendshape {name:?}"),
                    )
                })?]
            };
            for j in shapes {
                for k in 1..*n {
                    let mut w = vec![0.0; b];
                    w[j] = k as f32 / *n as f32;
                    out.push(w);
                }
            }
        }
        if self.kind == DesignKind::Extended {
            let mut rng = Rng::new(self.seed ^ 0xC0_4B_1E);
            for _ in 0..self.combinations {
                out.push(sample_combination(&mut rng, b));
            }
        }
        Ok(out)
    }

    /// The environments the lit design draws from: the design's pool, else the built-in
    /// presets (but `flat`) and the light probes of the shared assets when present.
    pub fn pool(&self) -> Vec<String> {
        if !self.light_pool.is_empty() {
            return self.light_pool.clone();
        }
        let mut out: Vec<String> = crate::render::LIGHT_PRESETS
            .iter()
            .map(|p| p.0.to_string())
            .filter(|n| n != "flat")
            .collect();
        if let Some(dir) = crate::assets::find("lightprobes") {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
                .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
                .unwrap_or_default();
            files.retain(|p| p.extension().is_some_and(|e| e == "exr" || e == "hdr"));
            files.sort();
            out.extend(files.iter().map(|p| p.display().to_string()));
        }
        out
    }

    /// The stage light: the design's light as given (no rotation, intensity 1), lighting 0 of
    /// [`Self::lightings`].
    pub fn stage_lighting(&self) -> Result<Lighting> {
        Lighting::load(&self.light)
    }

    /// The lightings the pairs of [`Self::pairs`] index. The first is the design's light as
    /// given (no rotation, intensity 1): the stage's own light, under which the basic and
    /// extended sets and every viewpoint pair are rendered. A lit design adds one lighting
    /// per pair of its other NI − 1 expression blocks, each drawn on its own: an environment
    /// from the pool under a random rotation about the vertical (full turn) and tilt (±20°),
    /// at an intensity in [0.6, 1.4]. So a lit set of NE expressions holds every expression
    /// under the stage light and under NI − 1 different lights, and NE·(NI − 1) distinct
    /// lights in all.
    pub fn lightings(&self, rig: &Rig) -> Result<Vec<Lighting>> {
        let nominal = self.stage_lighting()?;
        if self.illuminations == 1 {
            return Ok(vec![nominal]);
        }
        let drawn = (self.illuminations - 1) * self.expressions(rig)?.len();
        let pool = self.pool();
        let loaded: Vec<Lighting> = pool
            .iter()
            .map(|p| Lighting::load(p))
            .collect::<Result<_>>()?;
        let mut rng = Rng::new(self.seed ^ 0x11_6B_75);
        let mut out = Vec::with_capacity(1 + drawn);
        out.push(nominal);
        // a drawn light's turn: a full turn about the vertical, a tilt of up to ±20°
        let turn = |rng: &mut Rng| {
            Quat::from_rotation_y(rng.range(0.0, std::f32::consts::TAU))
                * Quat::from_rotation_x(rng.symmetric(20f32.to_radians()))
        };
        for _ in 0..drawn {
            let mut l = loaded[rng.below(loaded.len())].clone();
            l.rotation = turn(&mut rng);
            l.intensity = rng.range(0.6, 1.4);
            // (no draw at a share of 0, so that the lights of a design without mixes are
            // those of before)
            if self.light_mix > 0.0 && rng.f32() < self.light_mix {
                let other = &loaded[rng.below(loaded.len())];
                let other_turn = turn(&mut rng);
                let w = rng.range(0.3, 0.7);
                let name = format!("{} + {}", l.environment.name, other.environment.name);
                l.environment = crate::render::light::Environment::mix(
                    &name,
                    &[
                        (&l.environment, l.rotation, w),
                        (&other.environment, other_turn, 1.0 - w),
                    ],
                )?;
                l.rotation = Quat::IDENTITY;
            }
            out.push(l);
        }
        Ok(out)
    }

    /// A random rig transform within the shake ranges; `depth_axis` is the rig's depth axis.
    pub fn sample_transform(&self, rng: &mut Rng, depth_axis: Vec3) -> (Quat, Vec3) {
        let r = self.rotation_deg.to_radians();
        let q = Quat::from_euler(
            glam::EulerRot::XYZ,
            rng.symmetric(r),
            rng.symmetric(r),
            rng.symmetric(r),
        );
        let (e1, e2) = depth_axis.any_orthonormal_pair();
        let t = e1 * rng.symmetric(self.lateral_mm)
            + e2 * rng.symmetric(self.lateral_mm)
            + depth_axis * rng.symmetric(self.depth_mm);
        (q, t)
    }

    /// Every training pair's state and illumination index, in render order: the blocks of
    /// the expressions E (a [`Self::combination_share`] of the drawn-light blocks' pairs
    /// replaced by sampled combinations), then the viewpoint pairs.
    pub fn pairs(&self, rig: &Rig, cams: &CameraRig) -> Result<Vec<(FaceState, usize)>> {
        self.validate()?;
        let exprs = self.expressions(rig)?;
        let b = rig.blendshape_count();
        let mut pairs = Vec::with_capacity(exprs.len() * self.illuminations + self.viewpoints);
        // Every pair draws whether it is a combination, and the combination, so that the
        // share does not shift which combinations the others get.
        let mut crng = Rng::new(self.seed ^ 0xC0_4B_1F);
        for block in 0..self.illuminations {
            for (k, e) in exprs.iter().enumerate() {
                let combine = crng.f32() < self.combination_share;
                let combination = sample_combination(&mut crng, b);
                let e = if combine && block > 0 {
                    &combination
                } else {
                    e
                };
                // the stage light, then one drawn lighting per pair ([`Self::lightings`])
                let li = if block == 0 {
                    0
                } else {
                    1 + (block - 1) * exprs.len() + k
                };
                pairs.push((
                    FaceState {
                        weights: e.clone(),
                        rotation: Quat::IDENTITY,
                        translation: Vec3::ZERO,
                    },
                    li,
                ));
            }
        }
        let mut rng = Rng::new(self.seed ^ 0x7_1E_4F);
        let axis = cams.depth_axis();
        for i in 0..self.viewpoints {
            let (q, t) = self.sample_transform(&mut rng, axis);
            pairs.push((
                FaceState {
                    weights: exprs[i % exprs.len()].clone(),
                    rotation: q,
                    translation: t,
                },
                0,
            ));
        }
        Ok(pairs)
    }
}

/// A sampled blendshape combination of `b` blendshapes: 2 to 4 distinct ones, each at ¼, ½,
/// ¾ or 1.
fn sample_combination(rng: &mut Rng, b: usize) -> Vec<f32> {
    let k = 2 + rng.below(3);
    let mut w = vec![0.0; b];
    for j in rng.distinct(b, k) {
        w[j] = (1 + rng.below(4)) as f32 / 4.0;
    }
    w
}

/// Rendered training pairs (I_n, Ŝ_n), stored at the regressor's sampling level.
#[derive(Clone, Debug, Default)]
pub struct TrainingSet {
    /// The true state of each pair, rotations of unit length.
    pub states: Vec<FaceState>,
    /// Per pair, whether it was rendered under the stage light as given (a design's first
    /// block and its viewpoint pairs), not under a drawn light. The appearance check keeps a
    /// template for the expressions the set shows under the stage light
    /// ([`crate::regress::check`]).
    pub stage_light: Vec<bool>,
    /// One stacked set of views per pair, at `sampling`'s level, smoothed and normalised as
    /// it says.
    pub images: Vec<Views>,
    pub sampling: Sampling,
    /// Full-resolution view size, pixels.
    pub full_width: usize,
    pub full_height: usize,
}

impl TrainingSet {
    pub fn new(sampling: Sampling, full_width: usize, full_height: usize) -> Self {
        TrainingSet {
            states: vec![],
            stage_light: vec![],
            images: vec![],
            sampling,
            full_width,
            full_height,
        }
    }

    /// Whether pair `i` shows an expression tracking seeds from: rendered under the stage
    /// light, or any pair when none is marked (a stream that does not say). The sampled
    /// combinations, rendered under drawn lights only, are training targets, not seeds.
    pub fn is_seed_pair(&self, i: usize) -> bool {
        !self.stage_light.iter().any(|&s| s) || self.stage_light.get(i).copied().unwrap_or(false)
    }

    /// The distinct expressions of the seed pairs ([`Self::is_seed_pair`]), first occurrence
    /// order: the tracker's expression seeds, and the pool of the training samples' initial
    /// expressions ([`super::augment`]).
    pub fn seed_expressions(&self) -> Vec<Vec<f32>> {
        let seeds: Vec<FaceState> = (0..self.states.len())
            .filter(|&i| self.is_seed_pair(i))
            .map(|i| self.states[i].clone())
            .collect();
        super::augment::distinct_expressions(&seeds)
    }

    /// Adds one full-resolution stacked frame with its true state; `stage_light`: rendered
    /// under the stage light ([`Self::stage_light`]).
    pub fn push_frame(
        &mut self,
        frame: &[u8],
        views: usize,
        state: FaceState,
        stage_light: bool,
    ) -> Result<()> {
        let need = self.full_width * self.full_height * views;
        if frame.len() < need {
            return Err(Error::invalid(
                "training frame",
                format!("has {} bytes, expected {need}", frame.len()),
            ));
        }
        let mut v = Views::default();
        let mut scratch = PyramidScratch::default();
        v.downsample_from(
            frame,
            self.full_width,
            self.full_height,
            views,
            self.sampling,
            &mut scratch,
        );
        self.images.push(v);
        self.states.push(state);
        self.stage_light.push(stage_light);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// Renders a design's pairs through `cams` (in parallel) and keeps them as `sampling` reads them.
/// `progress(done, total)` is called as pairs finish.
pub fn render_training_set(
    rig: &Rig,
    cams: &CameraRig,
    design: &Design,
    settings: &RenderSettings,
    sampling: Sampling,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<TrainingSet> {
    let pairs = design.pairs(rig, cams)?;
    let lightings = design.lightings(rig)?;
    let (w, h) = cams.view_size();
    let images = render_views(
        rig,
        cams,
        &pairs,
        &lightings,
        |i| design.pair_settings(settings, i, pairs[i].1),
        sampling,
        |i| training_seed(design.seed, i),
        progress,
    );
    Ok(TrainingSet {
        stage_light: pairs.iter().map(|p| p.1 == 0).collect(),
        states: truth_states(pairs),
        images,
        sampling,
        full_width: w as usize,
        full_height: h as usize,
    })
}

/// The rendered pairs' states as training reads them: with unit rotation quaternions, as the
/// truth rigrender attaches to each frame carries them to ferntrain
/// ([`crate::state::StateRecord::state`] normalises). A viewpoint's rotation from Euler angles
/// is an ulp or two off unit length, and training on it as drawn gave another model than the
/// element graph's.
fn truth_states(pairs: Vec<(FaceState, usize)>) -> Vec<FaceState> {
    pairs
        .into_iter()
        .map(|(mut s, _)| {
            s.rotation = s.rotation.normalize();
            s
        })
        .collect()
}

/// Renders the validation states of a design ([`crate::regress::observe::validation_states`])
/// under the lights [`validation_lighting`] gives them (the stage light; for a design with
/// drawn lights, its second half under those), with sensor noise seeds the training set does
/// not use.
pub fn render_validation_set(
    rig: &Rig,
    cams: &CameraRig,
    design: &Design,
    settings: &RenderSettings,
    sampling: Sampling,
) -> Result<TrainingSet> {
    let states = crate::regress::observe::validation_states(
        rig.blendshape_count(),
        design,
        cams.depth_axis(),
    );
    // the stage light alone for a design without drawn lights
    let lightings = design.lightings(rig)?;
    let n = states.len();
    let pairs: Vec<(FaceState, usize)> = states
        .into_iter()
        .enumerate()
        .map(|(v, s)| (s, validation_lighting(v, n, lightings.len())))
        .collect();
    let (w, h) = cams.view_size();
    let images = render_views(
        rig,
        cams,
        &pairs,
        &lightings,
        |_| *settings,
        sampling,
        |i| validation_seed(design.seed, i),
        &|_, _| {},
    );
    Ok(TrainingSet {
        stage_light: pairs.iter().map(|p| p.1 == 0).collect(),
        states: truth_states(pairs),
        images,
        sampling,
        full_width: w as usize,
        full_height: h as usize,
    })
}

/// The lighting (an index into [`Design::lightings`], `lightings` of them) validation render
/// `v` of `count` is drawn under: the first half of a design with drawn lights, and every
/// render of one without, under the stage light (0); the second half under the drawn lights
/// in turn.
pub fn validation_lighting(v: usize, count: usize, lightings: usize) -> usize {
    if lightings <= 1 || v < count / 2 {
        0
    } else {
        1 + (v - count / 2) % (lightings - 1)
    }
}

/// The sensor-noise seed of training pair `i` of a design seeded `design_seed`.
pub fn training_seed(design_seed: u64, i: usize) -> u64 {
    design_seed
        .wrapping_mul(7919)
        .wrapping_add((i as u64).wrapping_mul(31))
}

/// The sensor-noise seed of validation frame `i` (training pairs use [`training_seed`]).
pub fn validation_seed(design_seed: u64, i: usize) -> u64 {
    design_seed
        .wrapping_mul(104_729)
        .wrapping_add(0x7A11_0000 + i as u64 * 37)
}

/// Renders `(state, lighting index)` pairs in parallel into views as `sampling` reads them; `seed(i)` is
/// frame i's sensor-noise seed, `appearance(i)` its render settings.
#[allow(clippy::too_many_arguments)]
fn render_views(
    rig: &Rig,
    cams: &CameraRig,
    pairs: &[(FaceState, usize)],
    lightings: &[Lighting],
    appearance: impl Fn(usize) -> RenderSettings + Sync,
    sampling: Sampling,
    seed: impl Fn(usize) -> u64 + Sync,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Views> {
    let (w, h) = cams.view_size();
    let total = pairs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    pairs
        .par_iter()
        .enumerate()
        .map_init(
            || {
                (
                    Renderer::new(),
                    crate::rig::DeformedMesh::default(),
                    vec![0u8; (w * h) as usize * cams.len()],
                    PyramidScratch::default(),
                )
            },
            |(renderer, mesh, frame, scratch), (i, (state, li))| {
                rig.deform(&state.weights, mesh);
                let settings = appearance(i);
                renderer.render(
                    rig,
                    mesh,
                    &state.pose(),
                    cams,
                    &lightings[*li],
                    &settings,
                    seed(i),
                    frame,
                );
                let mut v = Views::default();
                v.downsample_from(frame, w as usize, h as usize, cams.len(), sampling, scratch);
                progress(
                    done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                    total,
                );
                v
            },
        )
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_seed_expressions_are_the_stage_light_pairs() {
        let b = 3;
        let mut one = FaceState::neutral(b);
        one.weights[0] = 1.0;
        let mut combo = FaceState::neutral(b);
        combo.weights[1] = 0.5;
        combo.weights[2] = 0.25;
        let mut set = TrainingSet::new(Sampling::level(1), 8, 8);
        set.states = vec![
            FaceState::neutral(b),
            one.clone(),
            combo.clone(),
            one.clone(),
        ];
        // the combination under a drawn light only; `one` under both
        set.stage_light = vec![true, false, false, true];
        assert!(set.is_seed_pair(0) && !set.is_seed_pair(1) && !set.is_seed_pair(2));
        assert_eq!(
            set.seed_expressions(),
            vec![FaceState::neutral(b).weights, one.weights.clone()]
        );
        // a set that marks no pair: every expression is a seed
        set.stage_light = vec![false; 4];
        assert!((0..4).all(|i| set.is_seed_pair(i)));
        assert_eq!(set.seed_expressions().len(), 3);
        set.stage_light.clear();
        assert_eq!(set.seed_expressions().len(), 3);
    }

    #[test]
    fn a_share_of_the_drawn_light_pairs_render_sampled_combinations() {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("mono-front", rig.face_center()).expect("preset");
        let b = rig.blendshape_count();
        let mut d = Design::new(DesignKind::Lit);
        assert_eq!(d.combination_share, LIT_COMBINATION_SHARE);
        d.illuminations = 5;
        d.viewpoints = 6;
        let exprs = d.expressions(&rig).expect("expressions");
        let ne = exprs.len();
        let pairs_at = |share: f32| {
            let d = Design {
                combination_share: share,
                ..d.clone()
            };
            d.pairs(&rig, &cams).expect("pairs")
        };
        // share 0: every block repeats the expressions (the paper's [E×I, V])
        let none = pairs_at(0.0);
        for (i, p) in none[..5 * ne].iter().enumerate() {
            assert_eq!(p.0.weights, exprs[i % ne], "pair {i}");
        }
        for share in [0.5, 1.0] {
            let pairs = pairs_at(share);
            assert_eq!(pairs.len(), none.len(), "the same number of renders");
            // the stage-light block, the viewpoint pairs and every lighting index unchanged
            assert_eq!(pairs[..ne], none[..ne]);
            assert_eq!(pairs[5 * ne..], none[5 * ne..]);
            assert!(pairs.iter().zip(&none).all(|(a, c)| a.1 == c.1));
            let mut combined = 0;
            for (i, p) in pairs[ne..5 * ne].iter().enumerate() {
                if p.0.weights == exprs[i % ne] {
                    continue;
                }
                combined += 1;
                // 2 to 4 blendshapes at 1/4, 1/2, 3/4 or 1
                let on: Vec<f32> = p.0.weights.iter().copied().filter(|&w| w != 0.0).collect();
                assert!((2..=4).contains(&on.len()), "pair {i}: {on:?}");
                assert!(
                    on.iter().all(|w| [0.25, 0.5, 0.75, 1.0].contains(w)),
                    "pair {i}: {on:?}"
                );
                assert_eq!(p.0.weights.len(), b);
            }
            let frac = combined as f32 / (4 * ne) as f32;
            assert!((frac - share).abs() < 0.1, "share {share}: {frac}");
            // drawn from the seed alone
            assert_eq!(pairs, pairs_at(share));
        }
        // the pairs that stay expressions at 0.5 are the same at any share below theirs,
        // and so are the combinations drawn: one share does not shift the others' draws
        let (half, all) = (pairs_at(0.5), pairs_at(1.0));
        for (i, (h, a)) in half[ne..5 * ne].iter().zip(&all[ne..5 * ne]).enumerate() {
            if h.0.weights != exprs[i % ne] {
                assert_eq!(h.0.weights, a.0.weights, "pair {i}");
            }
        }
        let other = Design {
            seed: 2,
            combination_share: 1.0,
            ..d.clone()
        };
        assert_ne!(other.pairs(&rig, &cams).expect("pairs")[ne..], all[ne..]);
        // only the lit design draws them, and only a share in [0, 1]
        assert_lit_share_validated(&d, |d, v| d.combination_share = v);
    }

    #[test]
    fn a_light_mix_share_draws_that_share_of_two_environment_lights() {
        let rig = Rig::default_actor();
        let mut d = Design::new(DesignKind::Lit);
        d.illuminations = 5;
        d.light_pool = vec!["overhead".into(), "side-left".into(), "dim".into()];
        d.light_mix = 0.0;
        let single = d.lightings(&rig).expect("lightings");
        d.light_mix = 0.5;
        let mixed = d.lightings(&rig).expect("lightings");
        assert_eq!(single.len(), mixed.len());
        assert_eq!(single[0], mixed[0], "the stage light is never mixed");
        let is_mix = |l: &Lighting| l.environment.name.contains(" + ");
        let n = mixed[1..].iter().filter(|l| is_mix(l)).count();
        let share = n as f32 / (mixed.len() - 1) as f32;
        assert!((0.35..=0.65).contains(&share), "{n} of {}", mixed.len() - 1);
        for l in mixed[1..].iter().filter(|l| is_mix(l)) {
            // the turns are baked into the environment, normalised like every other
            assert_eq!(l.rotation, Quat::IDENTITY);
            assert!((0.6..=1.4).contains(&l.intensity));
            let mean = l.environment.mean_irradiance();
            assert!((mean - 1.0).abs() < 1e-4, "{mean}");
        }
        assert!(single[1..].iter().all(|l| !is_mix(l)));
        // a share of 1 mixes every drawn light; out of range or on another design: an error
        d.light_mix = 1.0;
        assert!(
            d.lightings(&rig).expect("lightings")[1..]
                .iter()
                .all(is_mix)
        );
        assert_lit_share_validated(&d, |d, v| d.light_mix = v);
    }

    /// A lit design's share set by `set`: out of [0, 1] (NaN included) it does not validate,
    /// and the basic design, whose default share is 0, does not validate with one.
    fn assert_lit_share_validated(lit: &Design, set: impl Fn(&mut Design, f32)) {
        for bad in [-0.1, 1.1, f32::NAN] {
            let mut d = lit.clone();
            set(&mut d, bad);
            assert!(d.validate().is_err(), "{bad}");
        }
        let mut basic = Design::new(DesignKind::Basic);
        assert!(basic.validate().is_ok());
        set(&mut basic, 0.0);
        assert_eq!(
            basic,
            Design::new(DesignKind::Basic),
            "the basic design's share is 0"
        );
        set(&mut basic, 0.5);
        assert!(basic.validate().is_err());
    }

    #[test]
    fn lit_pairs_keep_the_stage_light_and_draw_one_light_each_beyond_it() {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("mono-front", rig.face_center()).expect("preset");
        let mut d = Design::new(DesignKind::Lit);
        d.light_mix = 0.0;
        d.illuminations = 3;
        d.viewpoints = 4;
        d.light_pool = vec!["overhead".into(), "side-left".into(), "dim".into()];
        let ne = d.expressions(&rig).expect("expressions").len();
        let lights = d.lightings(&rig).expect("lightings");
        assert_eq!(lights.len(), 1 + 2 * ne);
        // the stage light as given
        let stage = Lighting::load("studio").expect("studio");
        assert_eq!(lights[0], stage);
        // every drawn light comes from the pool, rotated, at an intensity in [0.6, 1.4]
        let names: Vec<String> = d.light_pool.clone();
        for l in &lights[1..] {
            assert!(
                names.contains(&l.environment.name),
                "{}",
                l.environment.name
            );
            assert!((0.6..=1.4).contains(&l.intensity));
            assert!(l.rotation.angle_between(Quat::IDENTITY) > 0.0);
        }
        // and all three pool entries are drawn
        for n in &names {
            assert!(lights[1..].iter().any(|l| &l.environment.name == n), "{n}");
        }
        let pairs = d.pairs(&rig, &cams).expect("pairs");
        assert_eq!(pairs.len(), 3 * ne + 4);
        // block 0 and the viewpoint pairs under the stage light; the other blocks each under
        // a light of its own
        assert!(pairs[..ne].iter().all(|p| p.1 == 0));
        assert!(pairs[3 * ne..].iter().all(|p| p.1 == 0));
        let mut drawn: Vec<usize> = pairs[ne..3 * ne].iter().map(|p| p.1).collect();
        drawn.sort();
        assert_eq!(drawn, (1..1 + 2 * ne).collect::<Vec<_>>());
        // the stage-light pairs keep the base settings; the drawn-light pairs vary
        let base = RenderSettings::default();
        for (i, p) in pairs.iter().enumerate() {
            let varied = d.pair_settings(&base, i, p.1) != base;
            assert_eq!(varied, p.1 != 0, "pair {i}");
        }
        // basic: the stage light alone
        let b = Design::new(DesignKind::Basic);
        assert_eq!(b.lightings(&rig).expect("basic"), vec![stage]);
    }
}
