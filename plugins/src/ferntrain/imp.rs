//! `ferntrain` implementation: settings, collecting frames with their truth, training at EOS.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{LazyLock, Mutex};
use std::time::{Duration, Instant};

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::TrainingSet;
use ferncap_core::regress::observe;
use ferncap_core::regress::train::{TrainProgress, train_cancellable};
use ferncap_core::regress::{ShakeRange, TrainSettings, model_file};
use ferncap_core::rig::Rig;
use ferncap_core::track::TrackSettings;
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::prelude::*;
use gst_video::prelude::*;

use super::{FeatureIntensity, FeatureSelection, FeatureSplit, Features};
use crate::common::{self, RigInfo, TrainDoneInfo, TrainProgressInfo, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "ferntrain",
        gst::DebugColorFlags::empty(),
        Some("ferncap regressor trainer"),
    )
});

// The property defaults are core's ([`TrainSettings::DEFAULT`], [`ShakeRange::DEFAULT`]),
// written nowhere else (tests/defaults.rs checks every one).
const CORE: TrainSettings = TrainSettings::DEFAULT;
const DEFAULT_STAGES: u32 = CORE.stages as u32;
const DEFAULT_FERNS: u32 = CORE.ferns as u32;
const DEFAULT_DEPTH: u32 = CORE.depth as u32;
const DEFAULT_POINTS: u32 = CORE.points as u32;
const DEFAULT_LEVEL: u32 = CORE.sample_level;
const DEFAULT_SMOOTHING: u32 = CORE.smoothing;
const DEFAULT_LOCAL_NORM: u32 = CORE.local_norm;
const DEFAULT_FEATURES: Features = Features::of(CORE.features);
const DEFAULT_SELECTION: FeatureSelection = FeatureSelection::of(CORE.selection);
const DEFAULT_SPLIT: FeatureSplit = FeatureSplit::of(CORE.split);
const DEFAULT_ME: u32 = CORE.augmentation.me as u32;
const DEFAULT_MR: u32 = CORE.augmentation.mr as u32;
const DEFAULT_MT: u32 = CORE.augmentation.mt as u32;
const DEFAULT_SR: f64 = CORE.augmentation.sr_deg as f64;
const DEFAULT_ST: f64 = CORE.augmentation.st_mm as f64;
const DEFAULT_PAIR_RADIUS: f64 = CORE.pair_radius_mm as f64;
const DEFAULT_NOISE_SHAPES: u32 = CORE.augmentation.noise_shapes as u32;
const DEFAULT_NOISE_MAX: f64 = CORE.augmentation.noise_max as f64;
const DEFAULT_BETA_BALANCE: f64 = CORE.beta_balance as f64;
const DEFAULT_EYE_FRACTION: f64 = CORE.eye_fraction as f64;
const DEFAULT_MOTION_FRACTION: f64 = CORE.motion_fraction as f64;
const DEFAULT_INTENSITY: FeatureIntensity = FeatureIntensity::of(CORE.intensity);
const DEFAULT_SEED: u64 = CORE.seed;
const DEFAULT_ROTATION_DEG: f64 = ShakeRange::DEFAULT.rotation_deg as f64;
const DEFAULT_LATERAL_MM: f64 = ShakeRange::DEFAULT.lateral_mm as f64;
const DEFAULT_DEPTH_MM: f64 = ShakeRange::DEFAULT.depth_mm as f64;
const DEFAULT_ALLOW_PARTIAL: bool = false;
/// Progress messages are at least this far apart (the first and the last always go out).
const PROGRESS_INTERVAL: Duration = Duration::from_millis(100);

#[derive(Debug, Clone)]
struct Settings {
    location: Option<PathBuf>,
    stages: u32,
    ferns: u32,
    depth: u32,
    points: u32,
    level: u32,
    smoothing: u32,
    local_norm: u32,
    features: Features,
    selection: FeatureSelection,
    split: FeatureSplit,
    me: u32,
    mr: u32,
    mt: u32,
    sr: f64,
    st: f64,
    pair_radius: f64,
    noise_shapes: u32,
    noise_max: f64,
    beta_balance: f64,
    eye_fraction: f64,
    motion_fraction: f64,
    intensity: FeatureIntensity,
    seed: u64,
    rig: Option<String>,
    cameras: Option<String>,
    rotation_deg: f64,
    lateral_mm: f64,
    depth_mm: f64,
    allow_partial: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            location: None,
            stages: DEFAULT_STAGES,
            ferns: DEFAULT_FERNS,
            depth: DEFAULT_DEPTH,
            points: DEFAULT_POINTS,
            level: DEFAULT_LEVEL,
            smoothing: DEFAULT_SMOOTHING,
            local_norm: DEFAULT_LOCAL_NORM,
            features: DEFAULT_FEATURES,
            selection: DEFAULT_SELECTION,
            split: DEFAULT_SPLIT,
            me: DEFAULT_ME,
            mr: DEFAULT_MR,
            mt: DEFAULT_MT,
            sr: DEFAULT_SR,
            st: DEFAULT_ST,
            pair_radius: DEFAULT_PAIR_RADIUS,
            noise_shapes: DEFAULT_NOISE_SHAPES,
            noise_max: DEFAULT_NOISE_MAX,
            beta_balance: DEFAULT_BETA_BALANCE,
            eye_fraction: DEFAULT_EYE_FRACTION,
            motion_fraction: DEFAULT_MOTION_FRACTION,
            intensity: DEFAULT_INTENSITY,
            seed: DEFAULT_SEED,
            rig: None,
            cameras: None,
            rotation_deg: DEFAULT_ROTATION_DEG,
            lateral_mm: DEFAULT_LATERAL_MM,
            depth_mm: DEFAULT_DEPTH_MM,
            allow_partial: DEFAULT_ALLOW_PARTIAL,
        }
    }
}

impl Settings {
    /// The core training settings (as `ferncap train` builds them).
    fn train_settings(&self) -> TrainSettings {
        let mut s = TrainSettings {
            stages: self.stages as usize,
            ferns: self.ferns as usize,
            depth: self.depth as usize,
            points: self.points as usize,
            sample_level: self.level,
            smoothing: self.smoothing,
            local_norm: self.local_norm,
            features: self.features.into(),
            selection: self.selection.into(),
            split: self.split.into(),
            pair_radius_mm: self.pair_radius as f32,
            beta_balance: self.beta_balance as f32,
            eye_fraction: self.eye_fraction as f32,
            motion_fraction: self.motion_fraction as f32,
            intensity: self.intensity.into(),
            seed: self.seed,
            ..TrainSettings::default()
        };
        s.augmentation.noise_shapes = self.noise_shapes as usize;
        s.augmentation.noise_max = self.noise_max as f32;
        s.augmentation.me = self.me as usize;
        s.augmentation.mr = self.mr as usize;
        s.augmentation.mt = self.mt as usize;
        s.augmentation.sr_deg = self.sr as f32;
        s.augmentation.st_mm = self.st as f32;
        s
    }
}

/// The rig and cameras frames are collected for, and the frames so far.
struct Collect {
    rig: Rig,
    cams: CameraRig,
    names: Vec<String>,
    shake: ShakeRange,
    /// Where the rig came from, for messages.
    origin: String,
    /// The event it was set up from, if any (a later, different one is an error).
    info: Option<RigInfo>,
    set: TrainingSet,
    /// Held-out validation renders (flagged in their truth meta), for observability.
    validation: TrainingSet,
}

/// Everything that exists between `start()` and `stop()`.
struct Started {
    location: PathBuf,
    train: TrainSettings,
    settings: Settings,
    /// The latest `ferncap-rig` event.
    event: Option<RigInfo>,
    /// The negotiated frames, and their view count when the caps say.
    info: Option<gst_video::VideoInfo>,
    caps_views: Option<u32>,
    collect: Option<Collect>,
    /// Frames received (collected) so far.
    frames: u64,
    /// Tightly packed frame for inputs with padded rows.
    scratch: Vec<u8>,
}

#[derive(Default)]
pub struct FernTrain {
    settings: Mutex<Settings>,
    state: Mutex<Option<Started>>,
    frames: AtomicU64,
    /// Set by `unlock()` (a flush or a state change away from PAUSED while training runs at
    /// EOS), cleared by `unlock_stop()` and `start()`: training checks it after every fern.
    cancel: AtomicBool,
}

#[glib::object_subclass]
impl ObjectSubclass for FernTrain {
    const NAME: &'static str = "GstFerncapFernTrain";
    type Type = super::FernTrain;
    type ParentType = gst_base::BaseSink;
}

fn uint(name: &str, nick: &str, blurb: &str, min: u32, max: u32, default: u32) -> glib::ParamSpec {
    glib::ParamSpecUInt::builder(name)
        .nick(nick)
        .blurb(blurb)
        .minimum(min)
        .maximum(max)
        .default_value(default)
        .mutable_ready()
        .build()
}

fn double(
    name: &str,
    nick: &str,
    blurb: &str,
    min: f64,
    max: f64,
    default: f64,
) -> glib::ParamSpec {
    glib::ParamSpecDouble::builder(name)
        .nick(nick)
        .blurb(blurb)
        .minimum(min)
        .maximum(max)
        .default_value(default)
        .mutable_ready()
        .build()
}

impl ObjectImpl for FernTrain {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("location")
                    .nick("Model file")
                    .blurb(
                        "The .ferns model file to write at EOS (required; its folder must \
                         exist; an existing file is replaced only once training succeeds)",
                    )
                    .mutable_ready()
                    .build(),
                uint(
                    "stages",
                    "Stages",
                    "T: cascade stages, each refining the state estimate of the previous one (the paper uses 7)",
                    1,
                    64,
                    DEFAULT_STAGES,
                ),
                uint(
                    "ferns",
                    "Ferns",
                    "F: random ferns per stage, whose bin outputs add up to the stage's state increment",
                    1,
                    10_000,
                    DEFAULT_FERNS,
                ),
                uint(
                    "depth",
                    "Fern depth",
                    "D: features per fern (each fern has 2^D bins)",
                    1,
                    12,
                    DEFAULT_DEPTH,
                ),
                uint(
                    "points",
                    "Sample points",
                    "U: sample points on the rig surface per stage",
                    2,
                    65_535,
                    DEFAULT_POINTS,
                ),
                uint(
                    "level",
                    "Sampling level",
                    "Pyramid level at which intensities are sampled (0: full resolution, each \
                     level halves it); frames are stored at this level as they arrive",
                    0,
                    6,
                    DEFAULT_LEVEL,
                ),
                uint(
                    "smoothing",
                    "Smoothing",
                    "Binomial smoothing radius at the sampling level (0: none; 1, 2, 3: the 3-, \
                     5- and 7-tap binomials, σ = 0.71, 1.0 and 1.22 level pixels); frames are \
                     stored smoothed, and the model tells the tracker to smooth alike",
                    0,
                    ferncap_core::imgproc::Sampling::MAX_SMOOTHING,
                    DEFAULT_SMOOTHING,
                ),
                uint(
                    "local-norm",
                    "Local normalisation",
                    "Local normalisation radius at the sampling level, level pixels (0: none; \
                     a multiple of 4): every intensity is divided by its local mean over a box \
                     of side 2r + 4, so that shading from a light the training never saw \
                     cancels; frames are \
                     stored normalised (and as they were, for the appearance check), and the \
                     model tells the tracker to normalise alike",
                    0,
                    ferncap_core::imgproc::Sampling::MAX_LOCAL_NORM,
                    DEFAULT_LOCAL_NORM,
                ),
                glib::ParamSpecEnum::builder_with_default("features", DEFAULT_FEATURES)
                    .nick("Features")
                    .blurb(
                        "Features the ferns read: multiview (the paper's multi-dimensional \
                         point-pair differences across cameras) or stacked (the 1-D baseline)",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("selection", DEFAULT_SELECTION)
                    .nick("Selection")
                    .blurb(
                        "How multi-view candidate features are scored: multiple (the multiple \
                         correlation of the residual projection with every view's difference) \
                         or foreshortening (Eq. 7 on the foreshortening-weighted sum, the paper \
                         as printed)",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("split", DEFAULT_SPLIT)
                    .nick("Split")
                    .blurb(
                        "How multi-view split hyperplanes are drawn: correlated (along the \
                         direction that won the selection, through one random sample) or \
                         random (through as many random samples as the feature has views, \
                         Eq. 5 as printed)",
                    )
                    .mutable_ready()
                    .build(),
                uint(
                    "me",
                    "Expression seeds",
                    "me: augmented samples per pair initialised from the closest training \
                     expressions",
                    0,
                    1000,
                    DEFAULT_ME,
                ),
                uint(
                    "mr",
                    "Rotation steps",
                    "mr: augmented samples per pair at rotations of 1..mr steps of sr in each direction",
                    0,
                    100,
                    DEFAULT_MR,
                ),
                uint(
                    "mt",
                    "Translation steps",
                    "mt: augmented samples per pair at translations of 1..mt steps of st in each direction",
                    0,
                    100,
                    DEFAULT_MT,
                ),
                double(
                    "sr",
                    "Rotation step",
                    "sr: rotation step of the augmented samples, degrees",
                    0.0,
                    45.0,
                    DEFAULT_SR,
                ),
                double(
                    "st",
                    "Translation step",
                    "st: translation step of the augmented samples, mm",
                    0.0,
                    100.0,
                    DEFAULT_ST,
                ),
                double(
                    "pair-radius",
                    "Pair radius",
                    "Feature point pairs lie within this distance on the neutral face, mm",
                    0.1,
                    1000.0,
                    DEFAULT_PAIR_RADIUS,
                ),
                uint(
                    "noise-shapes",
                    "Weight-noise shapes",
                    "Blendshapes perturbed in every other initial training state, so the \
                     regressor learns to remove small weight errors (0: none, the paper)",
                    0,
                    ferncap_core::dataset::augment::Augmentation::MAX_NOISE_SHAPES as u32,
                    DEFAULT_NOISE_SHAPES,
                ),
                double(
                    "noise-max",
                    "Weight-noise amplitude",
                    "Largest perturbation of a weight by the weight noise",
                    0.0,
                    1.0,
                    DEFAULT_NOISE_MAX,
                ),
                double(
                    "beta-balance",
                    "β balance",
                    "γ: 0 weighs the residual's variables by the mesh motion they cause (the \
                     paper's β), 1 by their own spread in training (every blend weight counts \
                     alike)",
                    0.0,
                    1.0,
                    DEFAULT_BETA_BALANCE,
                ),
                double(
                    "eye-fraction",
                    "Eyeball point fraction",
                    "Fraction of each stage's sample points drawn on the eyeballs, for gaze \
                     (rigs with eyeball meshes)",
                    0.0,
                    0.5,
                    DEFAULT_EYE_FRACTION,
                ),
                double(
                    "motion-fraction",
                    "Motion-weighted point fraction",
                    "Fraction of each stage's sample points drawn by blendshape motion instead \
                     of by area, so every blendshape gets an equal share where it moves \
                     (eyelids, lip edges); with the eye fraction at most 1",
                    0.0,
                    1.0,
                    DEFAULT_MOTION_FRACTION,
                ),
                glib::ParamSpecEnum::builder_with_default("intensity", DEFAULT_INTENSITY)
                    .nick("Feature intensity")
                    .blurb("How sampled intensities become feature values")
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt64::builder("seed")
                    .nick("Seed")
                    .blurb("Seed of the regressor's randomness (sample points, features)")
                    .default_value(DEFAULT_SEED)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("rig")
                    .nick("Rig (fallback)")
                    .blurb(
                        "Rig the frames show, default or a glTF file, used only when the \
                         stream has no ferncap-rig event (rigrender sends one); needs cameras \
                         too",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("cameras")
                    .nick("Camera rig (fallback)")
                    .blurb(
                        "Camera rig the frames were taken with (a preset, a camera-rig JSON \
                         or OpenCV calibration files), used only when the stream has no \
                         ferncap-rig event; needs rig too",
                    )
                    .mutable_ready()
                    .build(),
                double(
                    "rotation-deg",
                    "Rotation shake range (fallback)",
                    "Rotation shake range the frames cover, ± degrees, used only without a \
                     ferncap-rig event",
                    0.0,
                    45.0,
                    DEFAULT_ROTATION_DEG,
                ),
                double(
                    "lateral-mm",
                    "Lateral shake range (fallback)",
                    "Lateral translation shake range the frames cover, ± mm, used only \
                     without a ferncap-rig event",
                    0.0,
                    100.0,
                    DEFAULT_LATERAL_MM,
                ),
                double(
                    "depth-mm",
                    "Depth shake range (fallback)",
                    "Depth translation range the frames cover, ± mm, used only without a \
                     ferncap-rig event",
                    0.0,
                    100.0,
                    DEFAULT_DEPTH_MM,
                ),
                glib::ParamSpecBoolean::builder("allow-partial")
                    .nick("Allow a partial training set")
                    .blurb(
                        "Train even when the stream ends (EOS) before every frame its \
                         ferncap-rig event announced has arrived, e.g. after an interrupt; the \
                         ferntrain-done message then says partial=true. By default such an \
                         early end is an error and no model is written (an existing file stays)",
                    )
                    .default_value(DEFAULT_ALLOW_PARTIAL)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt64::builder("frames")
                    .nick("Frames collected")
                    .blurb("Frames collected since the element started: training pairs and held-out validation renders together")
                    .read_only()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut s = lock(&self.settings);
        // The values are type-checked by GObject before they reach here.
        let string = || {
            value
                .get::<Option<String>>()
                .ok()
                .flatten()
                .filter(|s| !s.trim().is_empty())
        };
        match pspec.name() {
            "location" => s.location = string().map(PathBuf::from),
            "stages" => s.stages = value.get().unwrap_or(DEFAULT_STAGES),
            "ferns" => s.ferns = value.get().unwrap_or(DEFAULT_FERNS),
            "depth" => s.depth = value.get().unwrap_or(DEFAULT_DEPTH),
            "points" => s.points = value.get().unwrap_or(DEFAULT_POINTS),
            "level" => s.level = value.get().unwrap_or(DEFAULT_LEVEL),
            "smoothing" => s.smoothing = value.get().unwrap_or(DEFAULT_SMOOTHING),
            "local-norm" => s.local_norm = value.get().unwrap_or(DEFAULT_LOCAL_NORM),
            "features" => s.features = value.get().unwrap_or(DEFAULT_FEATURES),
            "selection" => s.selection = value.get().unwrap_or(DEFAULT_SELECTION),
            "split" => s.split = value.get().unwrap_or(DEFAULT_SPLIT),
            "me" => s.me = value.get().unwrap_or(DEFAULT_ME),
            "mr" => s.mr = value.get().unwrap_or(DEFAULT_MR),
            "mt" => s.mt = value.get().unwrap_or(DEFAULT_MT),
            "sr" => s.sr = value.get().unwrap_or(DEFAULT_SR),
            "st" => s.st = value.get().unwrap_or(DEFAULT_ST),
            "pair-radius" => s.pair_radius = value.get().unwrap_or(DEFAULT_PAIR_RADIUS),
            "noise-shapes" => s.noise_shapes = value.get().unwrap_or(DEFAULT_NOISE_SHAPES),
            "noise-max" => s.noise_max = value.get().unwrap_or(DEFAULT_NOISE_MAX),
            "beta-balance" => s.beta_balance = value.get().unwrap_or(DEFAULT_BETA_BALANCE),
            "eye-fraction" => s.eye_fraction = value.get().unwrap_or(DEFAULT_EYE_FRACTION),
            "motion-fraction" => s.motion_fraction = value.get().unwrap_or(DEFAULT_MOTION_FRACTION),
            "intensity" => s.intensity = value.get().unwrap_or(DEFAULT_INTENSITY),
            "seed" => s.seed = value.get().unwrap_or(DEFAULT_SEED),
            "rig" => s.rig = string(),
            "cameras" => s.cameras = string(),
            "rotation-deg" => s.rotation_deg = value.get().unwrap_or(DEFAULT_ROTATION_DEG),
            "lateral-mm" => s.lateral_mm = value.get().unwrap_or(DEFAULT_LATERAL_MM),
            "depth-mm" => s.depth_mm = value.get().unwrap_or(DEFAULT_DEPTH_MM),
            "allow-partial" => s.allow_partial = value.get().unwrap_or(DEFAULT_ALLOW_PARTIAL),
            other => {
                gst::warning!(CAT, imp = self, "no writable property {other:?}");
                return;
            }
        }
        gst::info!(CAT, imp = self, "{}: {:?}", pspec.name(), value);
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        if pspec.name() == "frames" {
            return self.frames.load(Ordering::Relaxed).to_value();
        }
        let s = lock(&self.settings);
        match pspec.name() {
            "location" => common::path_to_value(s.location.as_deref()),
            "stages" => s.stages.to_value(),
            "ferns" => s.ferns.to_value(),
            "depth" => s.depth.to_value(),
            "points" => s.points.to_value(),
            "level" => s.level.to_value(),
            "smoothing" => s.smoothing.to_value(),
            "local-norm" => s.local_norm.to_value(),
            "features" => s.features.to_value(),
            "selection" => s.selection.to_value(),
            "split" => s.split.to_value(),
            "me" => s.me.to_value(),
            "mr" => s.mr.to_value(),
            "mt" => s.mt.to_value(),
            "sr" => s.sr.to_value(),
            "st" => s.st.to_value(),
            "pair-radius" => s.pair_radius.to_value(),
            "noise-shapes" => s.noise_shapes.to_value(),
            "noise-max" => s.noise_max.to_value(),
            "beta-balance" => s.beta_balance.to_value(),
            "eye-fraction" => s.eye_fraction.to_value(),
            "motion-fraction" => s.motion_fraction.to_value(),
            "intensity" => s.intensity.to_value(),
            "seed" => s.seed.to_value(),
            "rig" => s.rig.to_value(),
            "cameras" => s.cameras.to_value(),
            "rotation-deg" => s.rotation_deg.to_value(),
            "lateral-mm" => s.lateral_mm.to_value(),
            "depth-mm" => s.depth_mm.to_value(),
            "allow-partial" => s.allow_partial.to_value(),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        // Offline: take frames as fast as they come, whatever their timestamps.
        self.obj().set_sync(false);
    }
}

impl GstObjectImpl for FernTrain {}

impl ElementImpl for FernTrain {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap regressor trainer",
                "Sink/Video",
                "Collects stacked multi-view GRAY8 frames with their ground-truth face states \
                 (from rigrender), trains the actor's multi-view fern regressor at EOS, \
                 posting ferntrain-progress messages, and writes the .ferns model file \
                 (sync=false by default)",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let caps = common::gray8_caps();
            match gst::PadTemplate::new(
                "sink",
                gst::PadDirection::Sink,
                gst::PadPresence::Always,
                &caps,
            ) {
                Ok(t) => vec![t],
                Err(e) => {
                    gst::error!(CAT, "cannot create the sink pad template: {e}");
                    Vec::new()
                }
            }
        });
        PAD_TEMPLATES.as_ref()
    }
}

/// Why a frame cannot be used: the message of the element error.
struct Refusal {
    kind: gst::StreamError,
    message: String,
}

impl Refusal {
    fn format(message: String) -> Self {
        Refusal {
            kind: gst::StreamError::Format,
            message,
        }
    }
    fn failed(message: String) -> Self {
        Refusal {
            kind: gst::StreamError::Failed,
            message,
        }
    }
}

impl FernTrain {
    fn refuse(&self, r: Refusal) -> gst::FlowError {
        gst::element_imp_error!(self, r.kind, ("{}", r.message));
        gst::FlowError::Error
    }

    /// The rig, cameras and shake ranges for the first frame: from the event, else from the
    /// fallback properties.
    fn setup(&self, st: &Started) -> Result<Collect, Refusal> {
        let s = &st.settings;
        let (rig, cams, shake, origin, info) = if let Some(info) = &st.event {
            if s.rig.is_some() || s.cameras.is_some() {
                gst::warning!(
                    CAT,
                    imp = self,
                    "the stream's ferncap-rig event names the rig ({}) and cameras: the rig \
                     and cameras properties are ignored",
                    info.rig
                );
            }
            let rig = Rig::load(&info.rig).map_err(|e| {
                Refusal::failed(format!(
                    "cannot load the rig {:?} named by the ferncap-rig event: {e}",
                    info.rig
                ))
            })?;
            if rig.blendshape_names() != info.blendshapes {
                return Err(Refusal::format(format!(
                    "the rig {:?} loaded here has other blendshapes than the ferncap-rig event \
                     lists ({} here, {} in the event)",
                    info.rig,
                    rig.blendshape_count(),
                    info.blendshapes.len()
                )));
            }
            let cams = info
                .camera_rig()
                .map_err(|e| Refusal::format(format!("unusable ferncap-rig event: {e}")))?;
            let origin = format!("ferncap-rig event ({})", info.source);
            (rig, cams, info.shake, origin, Some(info.clone()))
        } else {
            let missing: Vec<&str> = [("rig", &s.rig), ("cameras", &s.cameras)]
                .iter()
                .filter(|(_, v)| v.is_none())
                .map(|(k, _)| *k)
                .collect();
            if !missing.is_empty() {
                return Err(Refusal::failed(format!(
                    "ferntrain does not know the rig and cameras of frame 0: the stream has no \
                     ferncap-rig event (rigrender sends one) and the {} propert{} {} not set; \
                     set rig=… and cameras=… for frames from another source",
                    missing.join(" and "),
                    if missing.len() > 1 { "ies" } else { "y" },
                    if missing.len() > 1 { "are" } else { "is" },
                )));
            }
            let spec = s.rig.as_deref().unwrap_or_default();
            let rig = Rig::load(spec)
                .map_err(|e| Refusal::failed(format!("cannot load rig {spec:?}: {e}")))?;
            let cspec = s.cameras.as_deref().unwrap_or_default();
            let cams = CameraRig::load(cspec, rig.face_center())
                .map_err(|e| Refusal::failed(format!("cannot load cameras {cspec:?}: {e}")))?;
            let shake = ShakeRange {
                rotation_deg: s.rotation_deg as f32,
                lateral_mm: s.lateral_mm as f32,
                depth_mm: s.depth_mm as f32,
            };
            (
                rig,
                cams,
                shake,
                "rig and cameras properties".to_string(),
                None,
            )
        };
        cams.validate()
            .map_err(|e| Refusal::format(format!("unusable camera rig: {e}")))?;
        let (w, h) = cams.view_size();
        let names = rig.blendshape_names();
        gst::info!(
            CAT,
            imp = self,
            "collecting frames of {} ({} blendshapes) through {} ({} views of {}×{}), from the \
             {}; shake ±{}°, ±{} mm lateral, ±{} mm depth",
            rig.name(),
            names.len(),
            cams.name,
            cams.len(),
            w,
            h,
            origin,
            shake.rotation_deg,
            shake.lateral_mm,
            shake.depth_mm
        );
        Ok(Collect {
            set: TrainingSet::new(st.train.sampling(), w as usize, h as usize),
            validation: TrainingSet::new(st.train.sampling(), w as usize, h as usize),
            rig,
            cams,
            names,
            shake,
            origin,
            info,
        })
    }

    /// Checks and stores one frame.
    fn collect(&self, st: &mut Started, buffer: &gst::Buffer) -> Result<(), Refusal> {
        let n = st.frames;
        let Some(info) = st.info.clone() else {
            return Err(Refusal::format(format!(
                "frame {n} arrived before any caps"
            )));
        };
        if st.collect.is_none() {
            st.collect = Some(self.setup(st)?);
        }
        let Some(c) = st.collect.as_mut() else {
            return Err(Refusal::failed("no rig to collect frames for".into()));
        };

        let (vw, vh) = c.cams.view_size();
        let views = c.cams.len();
        let expect_h = vh as u64 * views as u64;
        if info.width() != vw || info.height() as u64 != expect_h {
            return Err(Refusal::format(format!(
                "frame {n} is {}×{}, but the camera rig {} ({}) stacks {} views of {}×{} into \
                 {}×{}",
                info.width(),
                info.height(),
                c.cams.name,
                c.origin,
                views,
                vw,
                vh,
                vw,
                expect_h
            )));
        }
        if let Some(v) = st.caps_views
            && v as usize != views
        {
            return Err(Refusal::format(format!(
                "the caps say {v} views ({}={v}) but the camera rig {} has {views} cameras",
                common::VIEWS_FIELD,
                c.cams.name
            )));
        }

        let record = match common::truth(buffer) {
            None => {
                return Err(Refusal::format(format!(
                    "frame {n} has no ground-truth meta: ferntrain needs frames from rigrender \
                     or another source of true states"
                )));
            }
            Some(Err(e)) => {
                return Err(Refusal::format(format!(
                    "frame {n} has an unreadable ground-truth meta: {e}"
                )));
            }
            Some(Ok(r)) => r,
        };
        let state = record.state(&c.names).map_err(|e| {
            Refusal::format(format!(
                "the true state of frame {n} does not fit the rig {}: {e}",
                c.rig.name()
            ))
        })?;

        if buffer.size() < info.size() {
            return Err(Refusal::format(format!(
                "frame {n} has {} bytes, too few for a {}×{} GRAY8 frame ({} bytes with rows \
                 of {} bytes)",
                buffer.size(),
                info.width(),
                info.height(),
                info.size(),
                info.stride()[0]
            )));
        }
        let frame = gst_video::VideoFrameRef::from_buffer_ref_readable(buffer.as_ref(), &info)
            .map_err(|_| Refusal::failed(format!("cannot map frame {n}")))?;
        let data = frame
            .plane_data(0)
            .map_err(|e| Refusal::failed(format!("cannot read frame {n}: {e}")))?;
        let stride = usize::try_from(frame.plane_stride()[0]).unwrap_or(0);
        let (w, rows) = (vw as usize, expect_h as usize);
        let tight: &[u8] = if stride == w {
            data
        } else {
            st.scratch.resize(w * rows, 0);
            for (dst, src) in st.scratch.chunks_mut(w).zip(data.chunks(stride.max(1))) {
                let k = w.min(src.len());
                dst[..k].copy_from_slice(&src[..k]);
            }
            &st.scratch
        };
        let flags = common::truth_flags(buffer);
        let target = if flags.validation {
            &mut c.validation
        } else {
            &mut c.set
        };
        target
            .push_frame(tight, views, state, !flags.drawn_light)
            .map_err(|e| Refusal::format(format!("frame {n}: {e}")))?;
        st.frames += 1;
        self.frames.store(st.frames, Ordering::Relaxed);
        gst::trace!(
            CAT,
            imp = self,
            "collected frame {n} (PTS {})",
            buffer.pts().display()
        );
        Ok(())
    }

    /// A `ferncap-rig` event: remembered for the first frame; a different rig later is an
    /// error.
    fn rig_event(&self, info: Result<RigInfo, String>) -> bool {
        let info = match info {
            Ok(i) => i,
            Err(e) => {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Format,
                    ("Unusable ferncap-rig event: {}", e)
                );
                return false;
            }
        };
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            return true;
        };
        if let Some(c) = &st.collect {
            let same = c.info.as_ref().is_some_and(|old| {
                old.rig == info.rig
                    && old.cameras == info.cameras
                    && old.blendshapes == info.blendshapes
                    && old.shake == info.shake
            });
            if !same {
                let frames = st.frames;
                let origin = c.origin.clone();
                drop(guard);
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Format,
                    (
                        "The rig or cameras changed after {} frames: a new ferncap-rig event \
                         ({}) differs from the {}; one model is trained for one rig",
                        frames,
                        info.source,
                        origin
                    )
                );
                return false;
            }
        }
        gst::debug!(
            CAT,
            imp = self,
            "ferncap-rig event: rig {}, {}",
            info.rig,
            info.source
        );
        st.event = Some(info);
        true
    }

    /// Logs a training stopped by a flush or state change `t0` after it began.
    fn log_cancelled(&self, t0: Instant, location: &std::path::Path) {
        gst::info!(
            CAT,
            imp = self,
            "training cancelled after {:.1} s (flush or state change): no model written, {} \
             is unchanged",
            t0.elapsed().as_secs_f64(),
            location.display()
        );
    }

    /// EOS: trains and writes the model. Errors are posted here.
    fn finish(&self) -> bool {
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            return true;
        };
        let Some(c) = st.collect.take().filter(|c| !c.set.is_empty()) else {
            drop(guard);
            gst::element_imp_error!(
                self,
                gst::StreamError::Failed,
                ("ferntrain got EOS before any frame: there is nothing to train on")
            );
            return false;
        };
        let location = st.location.clone();
        let settings = st.train.clone();
        let allow_partial = st.settings.allow_partial;
        let collected = st.frames;
        drop(guard);

        // An EOS before every announced frame arrived (an interrupted render): a model of
        // that partial set would silently be a worse model.
        let expected = c.info.as_ref().and_then(|i| i.frames);
        let partial = expected.is_some_and(|n| collected < n);
        if let (true, Some(n)) = (partial, expected) {
            if !allow_partial {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Failed,
                    (
                        "The stream ended after {} of the {} frames its ferncap-rig event \
                         announced: no model written ({} is unchanged)",
                        collected,
                        n,
                        location.display()
                    ),
                    [
                        "An EOS before the end of the design (an interrupted render?). Set \
                         allow-partial=true to train on the {} frames collected",
                        collected
                    ]
                );
                return false;
            }
            gst::element_imp_warning!(
                self,
                gst::StreamError::Failed,
                (
                    "Training on a partial set: {} of the {} announced frames (allow-partial)",
                    collected,
                    n
                )
            );
        }

        gst::info!(
            CAT,
            imp = self,
            "training on {} pairs: T = {}, F = {}, D = {}, U = {}, level {} (smoothing {}, local normalisation {})",
            c.set.len(),
            settings.stages,
            settings.ferns,
            settings.depth,
            settings.points,
            settings.sample_level,
            settings.smoothing,
            settings.local_norm
        );
        let t0 = Instant::now();
        let last = Mutex::new(None::<(Instant, f64)>);
        let progress = |p: TrainProgress| {
            if self.cancel.load(Ordering::Acquire) {
                return ControlFlow::Break(());
            }
            self.progress(&p, &last);
            ControlFlow::Continue(())
        };
        let model = match train_cancellable(&c.rig, &c.cams, &c.set, &settings, c.shake, &progress)
        {
            Ok(m) => m,
            Err(ferncap_core::Error::Cancelled) => {
                self.log_cancelled(t0, &location);
                return false;
            }
            Err(e) => {
                gst::element_imp_error!(
                    self,
                    gst::LibraryError::Failed,
                    ("Training failed: {}", e),
                    [
                        "{} pairs of {} through {}",
                        c.set.len(),
                        c.rig.name(),
                        c.cams.name
                    ]
                );
                return false;
            }
        };
        let mut model = model;
        if c.validation.is_empty() {
            gst::warning!(
                CAT,
                imp = self,
                "no validation renders in the stream: observability not measured, every \
                 blendshape will be tracked"
            );
        } else {
            match observe::measure(
                &model,
                &c.validation.states,
                &c.validation.images,
                TrackSettings::default(),
            ) {
                Ok(o) => {
                    let unobserved: Vec<&str> = o
                        .iter()
                        .filter(|o| !o.observed)
                        .map(|o| o.name.as_str())
                        .collect();
                    gst::info!(
                        CAT,
                        imp = self,
                        "observability on {} validation renders: unobserved {:?}",
                        c.validation.len(),
                        unobserved
                    );
                    model.observability = o;
                }
                Err(e) => {
                    gst::element_imp_error!(
                        self,
                        gst::LibraryError::Failed,
                        ("Measuring observability failed: {}", e)
                    );
                    return false;
                }
            }
        }
        // a flush or state change during the observability measurement cancels too: the
        // file is written only by a run nobody stopped
        if self.cancel.load(Ordering::Acquire) {
            self.log_cancelled(t0, &location);
            return false;
        }
        if let Err(e) = model_file::save(&model, &location) {
            gst::element_imp_error!(
                self,
                gst::ResourceError::Write,
                ("Cannot write the model file {}: {}", location.display(), e)
            );
            return false;
        }
        let seconds = t0.elapsed().as_secs_f64();
        let done = TrainDoneInfo::of_model(&model, &location, seconds, partial);
        gst::info!(
            CAT,
            imp = self,
            "trained in {:.1} s: N = {} pairs, M = {} samples, stage errors {:?} mm; wrote {}",
            seconds,
            done.pairs,
            done.samples,
            model.report.stage_error_mm,
            done.location
        );
        let obj = self.obj();
        let msg = gst::message::Element::builder(done.to_structure())
            .src(&*obj)
            .build();
        if obj.post_message(msg).is_err() {
            gst::warning!(CAT, imp = self, "cannot post the ferntrain-done message");
        }
        true
    }

    /// Posts a progress message unless one went out less than [`PROGRESS_INTERVAL`] ago (the
    /// first and the last always go out).
    fn progress(&self, p: &TrainProgress, last: &Mutex<Option<(Instant, f64)>>) {
        let stages = p.stages.max(1);
        let end = p.stage >= stages;
        let clamp = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        let info = TrainProgressInfo {
            stage: clamp(if end { stages - 1 } else { p.stage }),
            stages: clamp(stages),
            fern: clamp(if end { p.ferns } else { p.fern }),
            ferns: clamp(p.ferns),
            fraction: if end {
                1.0
            } else {
                p.fraction().clamp(0.0, 1.0)
            },
        };
        {
            let mut last = lock(last);
            let skip = match *last {
                // The end is reported once, however it was reached.
                Some((_, f)) if end => f >= 1.0,
                Some((t, _)) => t.elapsed() < PROGRESS_INTERVAL,
                None => false,
            };
            if skip {
                return;
            }
            *last = Some((Instant::now(), info.fraction));
        }
        gst::debug!(
            CAT,
            imp = self,
            "stage {}/{}, fern {}/{}",
            info.stage + 1,
            info.stages,
            info.fern,
            info.ferns
        );
        let obj = self.obj();
        let msg = gst::message::Element::builder(info.to_structure())
            .src(&*obj)
            .build();
        let _ = obj.post_message(msg);
    }
}

impl BaseSinkImpl for FernTrain {
    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let Some(location) = settings.location.clone() else {
            return Err(gst::error_msg!(
                gst::ResourceError::NotFound,
                ("ferntrain needs location: the .ferns model file to write")
            ));
        };
        if let Some(dir) = location.parent().filter(|d| !d.as_os_str().is_empty())
            && !dir.is_dir()
        {
            return Err(gst::error_msg!(
                gst::ResourceError::OpenWrite,
                (
                    "Cannot write the model file {}: the folder {} does not exist",
                    location.display(),
                    dir.display()
                )
            ));
        }
        let train = settings.train_settings();
        train
            .validate()
            .map_err(|e| gst::error_msg!(gst::ResourceError::Settings, ("{}", e)))?;
        self.frames.store(0, Ordering::Relaxed);
        self.cancel.store(false, Ordering::Release);
        gst::info!(CAT, imp = self, "will write {}", location.display());
        *lock(&self.state) = Some(Started {
            location,
            train,
            settings,
            event: None,
            info: None,
            caps_views: None,
            collect: None,
            frames: 0,
            scratch: Vec::new(),
        });
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        if let Some(st) = lock(&self.state).take() {
            gst::info!(CAT, imp = self, "stopped after {} frames", st.frames);
        }
        Ok(())
    }

    /// A flush or a state change away from PAUSED: training (at EOS, in the streaming
    /// thread) stops within a fern and writes nothing.
    fn unlock(&self) -> Result<(), gst::ErrorMessage> {
        gst::debug!(CAT, imp = self, "unlock: cancelling any training");
        self.cancel.store(true, Ordering::Release);
        Ok(())
    }

    fn unlock_stop(&self) -> Result<(), gst::ErrorMessage> {
        self.cancel.store(false, Ordering::Release);
        Ok(())
    }

    fn set_caps(&self, caps: &gst::Caps) -> Result<(), gst::LoggableError> {
        let info = gst_video::VideoInfo::from_caps(caps)
            .map_err(|_| gst::loggable_error!(CAT, "cannot parse the caps {}", caps))?;
        let views = caps.structure(0).and_then(common::views_from_caps);
        gst::debug!(CAT, imp = self, "caps {caps}: views {views:?}");
        let mut guard = lock(&self.state);
        if let Some(st) = guard.as_mut() {
            st.info = Some(info);
            st.caps_views = views;
        }
        Ok(())
    }

    fn event(&self, event: gst::Event) -> bool {
        if let Some(info) = RigInfo::from_event(&event) {
            if !self.rig_event(info) {
                return false;
            }
        } else if event.type_() == gst::EventType::Eos && !self.finish() {
            return false;
        }
        self.parent_event(event)
    }

    fn render(&self, buffer: &gst::Buffer) -> Result<gst::FlowSuccess, gst::FlowError> {
        if buffer.size() == 0 && buffer.flags().contains(gst::BufferFlags::GAP) {
            gst::trace!(CAT, imp = self, "skipping an empty gap buffer");
            return Ok(gst::FlowSuccess::Ok);
        }
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            drop(guard);
            gst::element_imp_error!(self, gst::CoreError::Failed, ("Not started"));
            return Err(gst::FlowError::Error);
        };
        let res = self.collect(st, buffer);
        drop(guard);
        match res {
            Ok(()) => Ok(gst::FlowSuccess::Ok),
            Err(r) => Err(self.refuse(r)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The element's default settings train exactly as core's defaults do.
    #[test]
    fn default_settings_are_cores() {
        assert_eq!(
            Settings::default().train_settings(),
            TrainSettings::default()
        );
    }
}
