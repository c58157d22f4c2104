//! `facefilter`: temporal filtering of the face-state stream.
//!
//! A BaseTransform on `application/x-ferncap-state` (one [`StateRecord`] JSON line per
//! buffer), in place: each buffer's line is replaced by the filtered state, and its
//! timestamps, flags and metas (the ground-truth meta included) stay. The filter is
//! [`TemporalFilter`], chosen by `method`: `adaptive` (default), a One Euro low-pass per
//! blend weight and a constant-acceleration α-β-γ filter on the translation and the rotation
//! in two stages (`translation-gain`, `rotation-gain`: the first stage's α;
//! `pose-second-gain`: the second's, 1 for one stage; `pose-acceleration=false`: constant
//! velocity, α-β); `one-euro`, an adaptive low-pass per
//! blend weight, on the translation and on the rotation, whose cutoff rises with speed, so
//! jitter is smoothed when still and fast changes are followed without trailing (time from
//! the buffers' PTS, in whole frames at the caps' frame rate); `gaussian`, the paper's (§4.2): causal, over the last ⌈3σt⌉ frames, a
//! half-Gaussian on the head pose and a bilateral filter on each blend weight; or `off`.
//! `frame`, `pts_ns`, `confidence` and `tracking` are copied unchanged.
//!
//! The history is forgotten (the filter restarts from the current frame) on a frame with
//! `tracking=false` (the tracker re-initialised), on FLUSH_STOP, on a DISCONT buffer, when the
//! blendshape names change, and when any setting changes. A buffer that is not a valid state
//! line (at most 1 MiB) is an element error quoting the start of its text, or, with
//! `skip-bad-lines=true` (a live feed), dropped and counted in `bad-lines` with a warning at
//! most once a second; empty GAP buffers pass through untouched.
//!
//! ```text
//! gst-launch-1.0 … ! fernregress model=actor.ferns ! facefilter method=adaptive ! oscsink
//! ```
//!
//! [`StateRecord`]: ferncap_core::state::StateRecord
//! [`TemporalFilter`]: ferncap_core::filter::TemporalFilter

use gst::glib;
use gst::prelude::*;

mod imp;

/// Which temporal filter `facefilter` runs ([`ferncap_core::filter::FilterMethod`]).
#[derive(Debug, Default, Eq, PartialEq, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapFilterMethod")]
pub enum Method {
    /// One Euro on the blend weights, a constant-acceleration (α-β-γ) filter on the head pose.
    #[default]
    #[enum_value(
        name = "Adaptive: One Euro on the blend weights, an alpha-beta-gamma filter on the head \
                pose in two stages (translation-gain, rotation-gain, pose-second-gain, \
                pose-acceleration), which follows a moving head without trailing",
        nick = "adaptive"
    )]
    Adaptive = 3,
    /// The One Euro adaptive low-pass: smooth when still, opens with speed (no trailing).
    #[enum_value(
        name = "One Euro adaptive low-pass: smooths jitter when still, follows fast changes \
                without trailing (Casiez et al. 2012)",
        nick = "one-euro"
    )]
    OneEuro = 0,
    /// The paper's causal half-Gaussian and bilateral filter.
    #[enum_value(
        name = "The paper's filter: causal half-Gaussian on the head pose (sigma-t), bilateral \
                on the blend weights (sigma-v); trails fast changes by about 0.8 sigma-t frames",
        nick = "gaussian"
    )]
    Gaussian = 1,
    /// No filtering.
    #[enum_value(name = "No filtering: states pass unchanged", nick = "off")]
    Off = 2,
}

impl From<Method> for ferncap_core::filter::FilterMethod {
    fn from(m: Method) -> Self {
        match m {
            Method::Adaptive => ferncap_core::filter::FilterMethod::Adaptive,
            Method::OneEuro => ferncap_core::filter::FilterMethod::OneEuro,
            Method::Gaussian => ferncap_core::filter::FilterMethod::Gaussian,
            Method::Off => ferncap_core::filter::FilterMethod::Off,
        }
    }
}

glib::wrapper! {
    /// The `facefilter` element.
    pub struct FaceFilter(ObjectSubclass<imp::FaceFilter>)
        @extends gst_base::BaseTransform, gst::Element, gst::Object;
}

/// Registers `facefilter` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "facefilter",
        gst::Rank::NONE,
        FaceFilter::static_type(),
    )
}
