//! The multi-view cascaded fern regressor (§4.1).
//!
//! A [`Model`] is a cascade of T [`Stage`]s (Eqs. 1–2). Each stage owns U sample points on the
//! rig surface (with their blendshape deltas, visibility and foreshortening, precomputed on the
//! neutral at identity) and F random ferns of depth D (Eqs. 3–4). A fern reads D
//! multi-dimensional features: the intensity differences δ′ between two sample points in every
//! camera that sees both, split by a hyperplane (Eq. 5); its 2^D bins hold state increments
//! learnt with shrinkage ω = M/2^D (Eq. 6).
//!
//! Two parts depart from the paper as printed, by default, because they measured better:
//! how multi-view candidates are scored ([`Selection`]) and how their split hyperplanes are
//! drawn ([`Split`]). Both printed rules remain settings; the README's table of multi-view
//! features, as printed, and the stacked 1-D baseline has the measurements.
//!
//! The state vector is `[a.., qx, qy, qz, qw, tx, ty, tz]` (see [`crate::state::FaceState`]).
//! Quaternion components are regressed like any other variable and renormalised after every
//! stage.
//!
//! - [`train`]: training (feature selection by correlation, Eq. 7).
//! - [`cascade`]: running a cascade from an initial state on a multi-view frame.
//! - [`model_file`]: the `.ferns` file format.
//! - [`validate`]: the field-by-field checks of a loaded model.

pub mod cascade;
pub mod check;
pub mod hyperplane;
pub mod model_file;
pub mod observe;
pub mod points;
pub mod runtime;
pub mod select;
pub mod train;
pub mod validate;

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

impl std::fmt::Display for FeatureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FeatureKind::Multiview => "multiview",
            FeatureKind::Stacked => "stacked",
        })
    }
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

/// How multi-view candidates are scored for a fern (§4.1.2). Both reduce to Eq. 7 on the
/// stacked baseline, whose features have one dimension.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// The paper as printed: each point's appearance is projected with its foreshortening
    /// vector, ρ_u = α_u · g_u, and a pair is scored by corr(y, ρ_u − ρ_s) (Eq. 7). Two
    /// flaws show in the measurements: α_u ≠ α_s, so ρ_u − ρ_s is not a projection of the
    /// difference δ′ the split reads (even a one-camera pair is scored on α_u g_u − α_s g_s);
    /// and the weighted sum over cameras cancels what the views disagree on, which is where
    /// the depth cue lies (a depth error slides the two side views' samples over the skin in
    /// opposite directions).
    Foreshortening,
    /// ferncap's default: the multiple correlation of y with δ′, the correlation with its
    /// best linear projection, R² = cᵀ Σ⁻¹ c / Var(y) with c = Cov(δ′, y) and Σ = Cov(δ′)
    /// (a ridge of 10⁻⁶ of the trace keeps near-identical views invertible). On a one-camera
    /// pair it is Eq. 7's |corr| of the difference itself. Σ⁻¹ is precomputed per stage and c
    /// comes from per-camera covariances, so the ESR trick still applies.
    Multiple,
}

/// How a multi-view feature's split hyperplane is drawn (§4.1.1). One-camera features get
/// the standard random fern threshold either way (a random training sample's value).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Eq. 5 as printed: the hyperplane through |C′| random training samples. Its normal
    /// points in a random direction of the |C′|-dimensional feature space, unrelated to
    /// why the feature was selected.
    Random,
    /// ferncap's default: the normal is the direction that made the feature win the
    /// selection, w = Σ⁻¹ c (the least-squares direction of y on δ′ for the fern level's
    /// projection y), and the hyperplane passes through one random training sample, as a
    /// 1-D fern's threshold does. Still a hyperplane over all |C′| views, never a fixed
    /// projection: w differs per feature and per fern.
    Correlated,
}

named_enum!(Selection, "selection", "multiple" => Multiple, "foreshortening" => Foreshortening);
named_enum!(Split, "split", "correlated" => Correlated, "random" => Random);

/// Training settings. Defaults are the paper's: T = 7, F = 200, D = 5, U = 1200, me = 20,
/// mr = mt = 2, sr = 1°, st = 1.5 mm, 10 mm pair radius; the sampling level, the selection
/// and the split are ferncap's own (`Selection::Foreshortening` with `Split::Random` is the
/// paper as printed).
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
    /// it). The default is 1, smoothed there ([`Self::smoothing`]). Level 2 (the default until
    /// stop 22) read eyelids and lip edges that are only a few pixels wide at level 3 (README,
    /// "Sampling level": held weights 0.031 against 0.057, `seed=1` 0.224 against 0.380 mm on
    /// ict-actor-b). Coarser levels are smoother and suit small training sets (`basic` with
    /// few viewpoints).
    pub sample_level: u32,
    /// Binomial smoothing radius at the sampling level ([`crate::imgproc::Sampling`]; 0 to
    /// 3, 0 none). The default, level 1 smoothed at radius 2 (σ = 1 level pixel, 2 full-size
    /// pixels), took the production design's clean `seed=1` error on ict-actor-b from 0.221
    /// mm (level 2, unsmoothed) to 0.168 mm, and 0.195 to 0.145 mm at training seed 2
    /// (README, "Training that transfers"); unsmoothed, level 1 reads blur and noise badly.
    pub smoothing: u32,
    /// Local normalisation radius at the sampling level, level pixels, a multiple of
    /// [`crate::imgproc::LOCAL_NORM_BLOCK`] ([`crate::imgproc::local_normalise`]; 0: none):
    /// every intensity divided by its local mean over a box of side 2r + 4, so that the
    /// shading a stage light the training never saw brings cancels. Off by default: on the
    /// production design at radius 16 it lowers the robustness suite's light rows (and, in a
    /// prototype that also drew the albedo contrast twice as wide and divided by at least 32
    /// DN, nearly every row at five training seeds), but on the default design more weights
    /// light up that the actor did not move (`seed=1` spurious 0.064 / 0.068, the prototype
    /// 0.072 / 0.076, against 0.053 / 0.065 at seeds 1 / 2), and the gaze error rises
    /// (README, "Training that transfers").
    pub local_norm: u32,
    pub features: FeatureKind,
    /// ω = shrinkage · M / 2^D (Eq. 6 uses 1).
    pub shrinkage: f32,
    /// A point counts as visible in a camera only when its foreshortening cosine is at least
    /// this (grazing views give unstable intensities).
    pub min_foreshortening: f32,
    /// |V|: sparse points for expression and transform similarity.
    pub metric_points: usize,
    /// Scoring of multi-view candidates; see [`Selection`].
    pub selection: Selection,
    /// Multi-view split hyperplanes; see [`Split`].
    pub split: Split,
    /// γ of [`points::balanced_beta`]: 0 weighs the residual's variables by the mesh motion
    /// they cause (the paper's β), 1 by their own spread in training (every variable counts
    /// equally).
    pub beta_balance: f32,
    /// Fraction of each stage's U points drawn on the eyeballs (iris, sclera), so the ferns
    /// can see gaze; used only for rigs with a gaze model ([`crate::rig::gaze`]).
    pub eye_fraction: f32,
    /// Fraction of each stage's U points drawn by blendshape motion rather than by area
    /// ([`points::SurfaceSampler`]): density ∝ area · Σ_j |B_j − B0| / (shape j's total),
    /// so every blendshape gets the same share of these points where it moves, and shapes
    /// of small regions (eyelids, lip edges) are not left with a few points. 0: the paper's
    /// uniform sampling by area. The default 0.3 took the held-weight error on ict-actor-b
    /// from 0.031 to 0.024 and `seed=1` from 0.220 to 0.204 mm (README, "Weights an animator
    /// sees").
    pub motion_fraction: f32,
    /// How sampled intensities become feature values ([`crate::imgproc::Intensity`]):
    /// `linear` (the paper's intensity differences) or `log` (log ratios, unchanged by a
    /// common gain).
    pub intensity: crate::imgproc::Intensity,
    pub seed: u64,
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl TrainSettings {
    /// The defaults, the one place they are written: `ferncap train`'s options and
    /// ferntrain's properties read them.
    pub const DEFAULT: TrainSettings = TrainSettings {
        stages: 7,
        ferns: 200,
        depth: 5,
        points: 1200,
        pair_radius_mm: 10.0,
        augmentation: Augmentation::DEFAULT,
        sample_level: 1,
        smoothing: 2,
        local_norm: 0,
        features: FeatureKind::Multiview,
        shrinkage: 1.0,
        min_foreshortening: 0.1,
        metric_points: 128,
        selection: Selection::Multiple,
        split: Split::Correlated,
        beta_balance: 1.0,
        eye_fraction: 0.1,
        motion_fraction: 0.3,
        intensity: crate::imgproc::Intensity::Linear,
        seed: 1,
    };
}

impl TrainSettings {
    /// Where the regressor reads intensities: the sampling level, its smoothing and its
    /// local normalisation.
    pub fn sampling(&self) -> crate::imgproc::Sampling {
        crate::imgproc::Sampling {
            level: self.sample_level,
            smoothing: self.smoothing,
            local_norm: self.local_norm,
        }
    }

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
        if !(self.pair_radius_mm.is_finite()
            && self.pair_radius_mm > 0.0
            && self.pair_radius_mm <= 1000.0)
        {
            return bad(format!(
                "pair radius must be in (0, 1000] mm, got {}",
                self.pair_radius_mm
            ));
        }
        if self.sample_level > 6 {
            return bad(format!(
                "sample level must be 0..=6, got {}",
                self.sample_level
            ));
        }
        if self.smoothing > crate::imgproc::Sampling::MAX_SMOOTHING {
            return bad(format!(
                "smoothing must be 0..={}, got {}",
                crate::imgproc::Sampling::MAX_SMOOTHING,
                self.smoothing
            ));
        }
        let block = crate::imgproc::LOCAL_NORM_BLOCK as u32;
        if self.local_norm > crate::imgproc::Sampling::MAX_LOCAL_NORM
            || !self.local_norm.is_multiple_of(block)
        {
            return bad(format!(
                "local normalisation radius must be a multiple of {block} (the mean is taken \
                 over blocks of {block} × {block} level pixels) from 0 to {}, got {}",
                crate::imgproc::Sampling::MAX_LOCAL_NORM,
                self.local_norm
            ));
        }
        if !(0.0..=1.0).contains(&self.beta_balance) {
            return bad(format!(
                "beta balance must be in [0, 1], got {}",
                self.beta_balance
            ));
        }
        if !(0.0..=0.5).contains(&self.eye_fraction) {
            return bad(format!(
                "eye fraction must be in [0, 0.5], got {}",
                self.eye_fraction
            ));
        }
        if !(0.0..=1.0).contains(&self.motion_fraction)
            || self.eye_fraction + self.motion_fraction > 1.0
        {
            return bad(format!(
                "motion fraction must be in [0, 1] and, with the eye fraction, at most 1; got {}",
                self.motion_fraction
            ));
        }
        if !(self.shrinkage.is_finite() && self.shrinkage >= 0.0) {
            return bad("shrinkage must be finite and ≥ 0".into());
        }
        if self.metric_points == 0 || self.metric_points > 1 << 16 {
            return bad(format!(
                "metric points must be 1..=65536, got {}",
                self.metric_points
            ));
        }
        if !(0.0..1.0).contains(&self.min_foreshortening) {
            return bad(format!(
                "minimum foreshortening must be in [0, 1), got {}",
                self.min_foreshortening
            ));
        }
        let a = &self.augmentation;
        a.validate()?;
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

impl ShakeRange {
    /// The default ranges (± 3°, ± 4 mm lateral, ± 8 mm depth), the one place they are
    /// written: [`crate::dataset::design::Design::new`], `ferncap train`'s options and
    /// rigrender's and ferntrain's properties read them.
    pub const DEFAULT: ShakeRange = ShakeRange {
        rotation_deg: 3.0,
        lateral_mm: 4.0,
        depth_mm: 8.0,
    };
}

impl Default for ShakeRange {
    fn default() -> Self {
        Self::DEFAULT
    }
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
    /// Per blendshape, how well the cameras see it (measured after training on renders not
    /// in the training set; empty when not measured: every blendshape is tracked).
    pub observability: Vec<observe::Observability>,
    /// The appearance check's points and per-expression templates (confidence and loss of
    /// tracking, [`check`]).
    pub check: check::AppearanceCheck,
}

impl Model {
    /// Whether blendshape `j` is tracked: observed, or observability not measured.
    pub fn observed(&self, j: usize) -> bool {
        self.observability.get(j).is_none_or(|o| o.observed)
    }

    /// P = |B| + 7.
    pub fn dim(&self) -> usize {
        self.blendshapes.len() + 7
    }
    pub fn views(&self) -> usize {
        self.cameras.len()
    }
}

#[cfg(test)]
mod names_tests {
    use super::*;
    use crate::dataset::design::DesignKind;
    use crate::imgproc::Intensity;
    use crate::track::Fusion;

    /// Every option enum prints the name it parses from (the CLI's and the elements' nicks).
    #[test]
    fn enum_names_round_trip() {
        fn check<T>(all: &[T])
        where
            T: std::fmt::Display + std::str::FromStr + PartialEq + std::fmt::Debug,
            <T as std::str::FromStr>::Err: std::fmt::Debug,
        {
            for v in all {
                assert_eq!(&v.to_string().parse::<T>().unwrap(), v);
            }
            assert!("no-such-name".parse::<T>().is_err());
        }
        check(&[Selection::Multiple, Selection::Foreshortening]);
        check(&[Split::Correlated, Split::Random]);
        check(&[FeatureKind::Multiview, FeatureKind::Stacked]);
        check(&[Fusion::Mean, Fusion::Median]);
        check(&[DesignKind::Basic, DesignKind::Lit, DesignKind::Extended]);
        check(&[Intensity::Linear, Intensity::Log, Intensity::Normalized]);
    }
}
