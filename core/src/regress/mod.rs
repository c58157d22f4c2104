//! The multi-view cascaded fern regressor (§4.1).
//!
//! A [`Model`] is a cascade of T [`Stage`]s (Eqs. 1–2). Each stage owns U sample points on the
//! rig surface (with their blendshape deltas, visibility and foreshortening, precomputed on the
//! neutral at identity) and F random ferns of depth D (Eqs. 3–4). A fern reads D
//! multi-dimensional features: the intensity differences δ′ between two sample points in every
//! camera that sees both, split by a hyperplane (Eq. 5); its 2^D bins hold state increments
//! learnt with shrinkage ω = M/2^D (Eq. 6).
//!
//! The state vector is `[a.., qx, qy, qz, qw, tx, ty, tz]` (see [`crate::state::FaceState`]).
//! Quaternion components are regressed like any other variable and renormalised after every
//! stage.
//!
//! - [`train`]: training (feature selection by correlation, Eq. 7).
//! - [`cascade`]: running a cascade from an initial state on a multi-view frame.
//! - [`model_file`]: the `.ferns` file format.

pub mod cascade;
pub mod hyperplane;
pub mod model_file;
pub mod points;
pub mod runtime;
pub mod select;
pub mod train;

use serde::{Deserialize, Serialize};

use crate::camera::CameraRig;
use crate::dataset::ShapeMetric;
use crate::dataset::augment::Augmentation;
use crate::{Error, Result};

/// Which features the ferns use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureKind {
    /// The paper's multi-dimensional features: a point pair with the same visibility, one
    /// dimension per camera that sees both; split by a hyperplane.
    Multiview,
    /// The baseline of §4.1.1: one-dimensional pixel differences from single cameras, the
    /// pool stacked over all cameras (the same point pairs as `Multiview`, once per camera
    /// that sees them); ordinary 1-D ferns.
    Stacked,
}

impl std::str::FromStr for FeatureKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "multiview" | "multi-view" | "md" => Ok(FeatureKind::Multiview),
            "stacked" | "1d" => Ok(FeatureKind::Stacked),
            _ => Err(Error::invalid(
                "features",
                format!("{s:?}: expected multiview or stacked"),
            )),
        }
    }
}

/// Training settings. Defaults are the paper's: T = 7, F = 200, D = 5, U = 1200, me = 20,
/// mr = mt = 2, sr = 1°, st = 1.5 mm, 10 mm pair radius; the sampling level is ferncap's own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSettings {
    /// T: cascade stages.
    pub stages: usize,
    /// F: ferns per stage.
    pub ferns: usize,
    /// D: fern depth (features per fern).
    pub depth: usize,
    /// U: sample points per stage.
    pub points: usize,
    /// Point pairs are candidates only within this 3D distance on the neutral, mm.
    pub pair_radius_mm: f32,
    pub augmentation: Augmentation,
    /// Pyramid level at which intensities are sampled (0 = full resolution; each level halves
    /// it). Features are more stable on the smoothed, smaller images: on ict-generic,
    /// helmet-wide, basic (training seeds 1 and 2, `seed=1`), the mean error over the rest
    /// pose's measured 0.36 (level 0), 0.32 (1), 0.24 (2), 0.19 (3) and 0.19 (4). The default
    /// is 3, which keeps twice level 4's detail for rigs that see the face smaller.
    pub sample_level: u32,
    pub features: FeatureKind,
    /// ω = shrinkage · M / 2^D (Eq. 6 uses 1).
    pub shrinkage: f32,
    /// A point counts as visible in a camera only when its foreshortening cosine is at least
    /// this (grazing views give unstable intensities).
    pub min_foreshortening: f32,
    /// |V|: sparse points for expression and transform similarity.
    pub metric_points: usize,
    /// When > 0, a multi-dimensional split hyperplane (through |C′| random samples, Eq. 5)
    /// is redrawn until its normal lies within this angle (degrees) of the feature's
    /// foreshortening vector α_u. 0 accepts any hyperplane (the paper's method, and the
    /// default). Measured on ict-generic, helmet-wide, basic, training seed 1, `seed=1`:
    /// 0° 0.771 mm, 45° 0.772 mm, 20° 0.787 mm — no gain, so it stays off.
    #[serde(default)]
    pub plane_cone_deg: f32,
    pub seed: u64,
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            stages: 7,
            ferns: 200,
            depth: 5,
            points: 1200,
            pair_radius_mm: 10.0,
            augmentation: Augmentation::default(),
            sample_level: 3,
            features: FeatureKind::Multiview,
            shrinkage: 1.0,
            min_foreshortening: 0.1,
            metric_points: 128,
            plane_cone_deg: 0.0,
            seed: 1,
        }
    }
}

impl TrainSettings {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::invalid("training settings", m));
        if self.stages == 0 || self.stages > 64 {
            return bad(format!("stages must be 1..=64, got {}", self.stages));
        }
        if self.ferns == 0 || self.ferns > 10_000 {
            return bad(format!("ferns must be 1..=10000, got {}", self.ferns));
        }
        if self.depth == 0 || self.depth > 12 {
            return bad(format!("depth must be 1..=12, got {}", self.depth));
        }
        if self.points < 2 || self.points > 65_535 {
            return bad(format!("points must be 2..=65535, got {}", self.points));
        }
        if !(self.pair_radius_mm > 0.0) {
            return bad("pair radius must be positive".into());
        }
        if self.sample_level > 6 {
            return bad(format!(
                "sample level must be 0..=6, got {}",
                self.sample_level
            ));
        }
        if !(self.shrinkage >= 0.0) {
            return bad("shrinkage must be ≥ 0".into());
        }
        let a = &self.augmentation;
        if a.me == 0 && a.mr == 0 && a.mt == 0 {
            return bad("augmentation makes no samples (me = mr = mt = 0)".into());
        }
        Ok(())
    }
}

/// One feature of a fern: points `u`, `s`, the cameras (bit mask) whose differences it reads,
/// and the hyperplane (|cams| + 1 coefficients, cameras in increasing order, bias last).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    pub u: u16,
    pub s: u16,
    pub cams: u8,
    pub plane: Vec<f32>,
}

/// One cascade stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// U.
    pub points: usize,
    /// Neutral positions, SoA: x[0..U], y[0..U], z[0..U], mm.
    pub pos0: Vec<f32>,
    /// Blendshape deltas, `[j][axis][u]`, mm at weight 1.
    pub deltas: Vec<f32>,
    /// Per point, the cameras (bit mask) that see it on the neutral at identity.
    pub visibility: Vec<u8>,
    /// Per point and camera (`[u][c]`), the foreshortening cosine α (0 where not visible).
    pub foreshortening: Vec<f32>,
    /// F·D features, fern after fern.
    pub features: Vec<Feature>,
    /// F·2^D·P bin outputs, fern after fern.
    pub bins: Vec<f32>,
}

/// Rig transform shake ranges the model was trained for.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShakeRange {
    pub rotation_deg: f32,
    pub lateral_mm: f32,
    pub depth_mm: f32,
}

/// Figures from training, kept in the model for reports.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// N.
    pub pairs: usize,
    /// M.
    pub samples: usize,
    /// Seconds spent training (rendering excluded).
    pub seconds: f64,
    /// Mean sparse-point distance between sample states and targets before stage 1 and after
    /// every stage, mm.
    pub stage_error_mm: Vec<f32>,
    /// Candidate feature pool size of each stage.
    pub pool_sizes: Vec<usize>,
}

/// A trained, self-contained regressor: everything tracking needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Model {
    pub rig_name: String,
    /// How the rig was given at training (`default` or a file path), so evaluation can find it.
    pub rig_source: String,
    pub blendshapes: Vec<String>,
    pub cameras: CameraRig,
    pub settings: TrainSettings,
    pub shake: ShakeRange,
    /// β: the per-variable weights of the random projections (Eq. 7), normalised to sum 1.
    pub beta: Vec<f32>,
    /// Sparse points V for seeding.
    pub metric: ShapeMetric,
    /// The distinct training expressions (seeds).
    pub expressions: Vec<Vec<f32>>,
    /// The distinct training transforms: quaternion (x, y, z, w) and translation, mm.
    pub transforms: Vec<([f32; 4], [f32; 3])>,
    pub stages: Vec<Stage>,
    pub report: TrainReport,
}

impl Model {
    /// P = |B| + 7.
    pub fn dim(&self) -> usize {
        self.blendshapes.len() + 7
    }
    pub fn views(&self) -> usize {
        self.cameras.len()
    }

    /// Checks internal consistency (after loading a file).
    pub fn validate(&self) -> Result<()> {
        let err = |m: String| Err(Error::model("file", m));
        let b = self.blendshapes.len();
        let p = self.dim();
        let c = self.cameras.len();
        self.cameras.validate()?;
        if c == 0 || c > 8 {
            return err(format!("has {c} cameras; 1 to 8 are supported"));
        }
        if self.beta.len() != p {
            return err("β has the wrong length".into());
        }
        if self.metric.blendshapes != b || self.metric.deltas.len() != self.metric.points.len() * b
        {
            return err("seeding points do not match the blendshapes".into());
        }
        if self.expressions.iter().any(|e| e.len() != b)
            || self.expressions.is_empty()
            || self.transforms.is_empty()
        {
            return err("seed states do not match the blendshapes".into());
        }
        let nbins = 1usize << self.settings.depth;
        for (t, s) in self.stages.iter().enumerate() {
            let u = s.points;
            let ok = s.pos0.len() == 3 * u
                && s.deltas.len() == 3 * u * b
                && s.visibility.len() == u
                && s.foreshortening.len() == u * c
                && s.features.len() == self.settings.ferns * self.settings.depth
                && s.bins.len() == self.settings.ferns * nbins * p
                && s.features.iter().all(|f| {
                    (f.u as usize) < u
                        && (f.s as usize) < u
                        && f.cams != 0
                        && (f.cams as u32) < (1 << c)
                        && f.plane.len() == f.cams.count_ones() as usize + 1
                })
                && s.pos0
                    .iter()
                    .chain(&s.deltas)
                    .chain(&s.bins)
                    .all(|v| v.is_finite());
            if !ok {
                return err(format!("stage {t} is inconsistent"));
            }
        }
        if self.stages.len() != self.settings.stages {
            return err("stage count does not match the settings".into());
        }
        Ok(())
    }
}
