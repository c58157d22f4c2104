//! `ferntrain`: trains an actor's multi-view fern regressor from a stream of rendered frames
//! with their true states, and writes the model file.
//!
//! A BaseSink on stacked GRAY8 frames (`video/x-raw, format=GRAY8, width=W, height=views·H`).
//! Each frame must carry the ground-truth meta ([`crate::common::truth`]); it is downsampled on
//! arrival to the sampling pyramid `level` ([`TrainingSet::push_frame`]), so memory stays at a
//! sixteenth of the frames' at the default level. At EOS the regressor is trained (in the
//! streaming thread, so EOS reaches the bus only after the model is written) and saved to
//! `location`. A frame without truth, a frame whose size does not match the camera rig, an
//! EOS without frames, and training or write failures are element errors.
//!
//! Nothing is lost by stopping early. The model file is written only when training completes,
//! to a temporary file in the same folder that is renamed over `location`, so an existing
//! model is replaced by a complete one or not at all. An EOS before every frame the
//! `ferncap-rig` event announced has arrived (an interrupted render) is an error and writes
//! nothing, unless `allow-partial=true` (then `ferntrain-done` says `partial=true`). Training
//! is cancellable: a flush or a state change out of PAUSED while it runs (`BaseSink::unlock`)
//! stops it within one fern, and nothing is written.
//!
//! The rig, the camera rig and the shake ranges come from the sticky `ferncap-rig` event that
//! rigrender sends ([`crate::common::RigInfo`]); without one, from the `rig`, `cameras` and
//! shake-range properties.
//!
//! While training it posts element messages `ferntrain-progress` (`stage`, `stages`, `fern`,
//! `ferns`, `fraction`), at most about ten a second, then one `ferntrain-done` (`location`,
//! `pairs`, `samples`, `seconds`, `error-mm`, `partial`); see
//! [`crate::common::TrainProgressInfo`] and [`crate::common::TrainDoneInfo`].
//!
//! ```text
//! gst-launch-1.0 rigrender design=basic ! ferntrain location=actor.ferns
//! gst-launch-1.0 rigrender design=lit cameras=static-stereo ! ferntrain location=stage.ferns stages=5
//! ```
//!
//! [`TrainingSet::push_frame`]: ferncap_core::dataset::design::TrainingSet::push_frame

use ferncap_core::imgproc::Intensity;
use ferncap_core::regress::{FeatureKind, Selection, Split};
use gst::glib;
use gst::prelude::*;

mod imp;

/// Which features the ferns read.
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapFeatures")]
pub enum Features {
    /// The paper's multi-dimensional features.
    #[default]
    #[enum_value(
        name = "Multi-view: a point pair's intensity differences in every camera that sees both, split by a hyperplane (the paper's)",
        nick = "multiview"
    )]
    Multiview = 0,
    /// The 1-D baseline.
    #[enum_value(
        name = "Stacked: one-dimensional pixel differences from single cameras, pooled over the cameras (the baseline)",
        nick = "stacked"
    )]
    Stacked = 1,
}

impl Features {
    /// The element's value of core's.
    pub(crate) const fn of(v: FeatureKind) -> Self {
        match v {
            FeatureKind::Multiview => Features::Multiview,
            FeatureKind::Stacked => Features::Stacked,
        }
    }
}

impl From<Features> for FeatureKind {
    fn from(f: Features) -> Self {
        match f {
            Features::Multiview => FeatureKind::Multiview,
            Features::Stacked => FeatureKind::Stacked,
        }
    }
}

/// How sampled intensities become feature values ([`Intensity`]).
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapIntensity")]
pub enum FeatureIntensity {
    #[default]
    #[enum_value(name = "Linear: intensity differences (the paper's)", nick = "linear")]
    Linear = 0,
    #[enum_value(
        name = "Log: log-intensity differences, unchanged by a common gain (exposure, light strength)",
        nick = "log"
    )]
    Log = 1,
    #[enum_value(
        name = "Normalized: differences in units of each view's own spread, unchanged by a gain and an offset of that camera",
        nick = "normalized"
    )]
    Normalized = 2,
}

impl FeatureIntensity {
    /// The element's value of core's.
    pub(crate) const fn of(v: Intensity) -> Self {
        match v {
            Intensity::Linear => FeatureIntensity::Linear,
            Intensity::Log => FeatureIntensity::Log,
            Intensity::Normalized => FeatureIntensity::Normalized,
        }
    }
}

impl From<FeatureIntensity> for Intensity {
    fn from(v: FeatureIntensity) -> Self {
        match v {
            FeatureIntensity::Linear => Intensity::Linear,
            FeatureIntensity::Log => Intensity::Log,
            FeatureIntensity::Normalized => Intensity::Normalized,
        }
    }
}

/// How multi-view candidate features are scored ([`Selection`]).
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapSelection")]
pub enum FeatureSelection {
    #[default]
    #[enum_value(
        name = "Multiple: the multiple correlation of the residual projection with all views' differences (ferncap's default)",
        nick = "multiple"
    )]
    Multiple = 0,
    #[enum_value(
        name = "Foreshortening: correlation with the foreshortening-weighted sum over the views (Eq. 7, the paper as printed)",
        nick = "foreshortening"
    )]
    Foreshortening = 1,
}

impl FeatureSelection {
    /// The element's value of core's.
    pub(crate) const fn of(v: Selection) -> Self {
        match v {
            Selection::Multiple => FeatureSelection::Multiple,
            Selection::Foreshortening => FeatureSelection::Foreshortening,
        }
    }
}

impl From<FeatureSelection> for Selection {
    fn from(s: FeatureSelection) -> Self {
        match s {
            FeatureSelection::Multiple => Selection::Multiple,
            FeatureSelection::Foreshortening => Selection::Foreshortening,
        }
    }
}

/// How multi-view split hyperplanes are drawn ([`Split`]).
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapSplit")]
pub enum FeatureSplit {
    #[default]
    #[enum_value(
        name = "Correlated: along the direction that won the selection, through one random sample (ferncap's default)",
        nick = "correlated"
    )]
    Correlated = 0,
    #[enum_value(
        name = "Random: through as many random training samples as the feature has views (Eq. 5, the paper as printed)",
        nick = "random"
    )]
    Random = 1,
}

impl FeatureSplit {
    /// The element's value of core's.
    pub(crate) const fn of(v: Split) -> Self {
        match v {
            Split::Correlated => FeatureSplit::Correlated,
            Split::Random => FeatureSplit::Random,
        }
    }
}

impl From<FeatureSplit> for Split {
    fn from(s: FeatureSplit) -> Self {
        match s {
            FeatureSplit::Correlated => Split::Correlated,
            FeatureSplit::Random => Split::Random,
        }
    }
}

glib::wrapper! {
    /// The `ferntrain` element.
    pub struct FernTrain(ObjectSubclass<imp::FernTrain>)
        @extends gst_base::BaseSink, gst::Element, gst::Object;
}

/// Registers `ferntrain` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    Features::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    FeatureSelection::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    FeatureSplit::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    gst::Element::register(
        Some(plugin),
        "ferntrain",
        gst::Rank::NONE,
        FernTrain::static_type(),
    )
}
