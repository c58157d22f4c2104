//! `facefilter`: the temporal filter of §4.2 on the face-state stream.
//!
//! A BaseTransform on `application/x-ferncap-state` (one [`StateRecord`] JSON line per
//! buffer), in place: each buffer's line is replaced by the filtered state, and its
//! timestamps, flags and metas (the ground-truth meta included) stay. The filter is
//! [`TemporalFilter`]: causal, over the last ⌈3σt⌉ frames, a half-Gaussian on the head pose
//! and a bilateral filter on each blend weight, so small jitter is smoothed while a change
//! larger than σv passes within a frame. `frame`, `pts_ns`, `confidence` and `tracking` are
//! copied unchanged.
//!
//! The history is forgotten (the filter restarts from the current frame) on a frame with
//! `tracking=false` (the tracker re-initialised), on FLUSH_STOP, on a DISCONT buffer, when the
//! blendshape names change, and when `sigma-t` or `sigma-v` change. A buffer that is not a
//! valid state line (at most 1 MiB) is an element error quoting the start of its text, or, with
//! `skip-bad-lines=true` (a live feed), dropped and counted in `bad-lines` with a warning at
//! most once a second; empty GAP buffers pass through untouched.
//!
//! ```text
//! gst-launch-1.0 … ! fernregress model=actor.ferns ! facefilter sigma-t=3.5 sigma-v=0.05 ! oscsink
//! ```
//!
//! [`StateRecord`]: ferncap_core::state::StateRecord
//! [`TemporalFilter`]: ferncap_core::filter::TemporalFilter

use gst::glib;
use gst::prelude::*;

mod imp;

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
