//! `retarget`: runs a retargeting plugin on the face-state stream.
//!
//! A BaseTransform on `application/x-ferncap-state` (one [`StateRecord`] JSON line per
//! buffer), in place: each buffer's `weights` are replaced by the plugin's target values, named
//! by its target names, and every other field of the record (frame, `pts_ns`, rotation,
//! translation, confidence, tracking, and any field a later format adds) is kept as it was,
//! with the buffer's timestamps, flags and metas.
//!
//! The plugin is a shared library speaking the C ABI `ferncap_retarget_v1`
//! ([`ferncap_retarget`]), loaded with `libloading` when the element starts (READY → PAUSED):
//! a missing file, a library without the symbol or of another ABI version fails the start with
//! an error naming the file. An instance is created for the blendshape names of the first
//! state (with `config`), and again whenever the names change. A plugin that fails, writes the
//! wrong number of values or a non-finite one is an element error naming the plugin, the frame
//! and the target.
//!
//! ```text
//! gst-launch-1.0 … ! fernregress model=actor.ferns ! facefilter \
//!     ! retarget plugin=libferncap_retarget_arkit.so config="blink-gain=1.1" ! oscsink
//! ```
//!
//! [`StateRecord`]: ferncap_core::state::StateRecord

use gst::glib;
use gst::prelude::*;

mod imp;

glib::wrapper! {
    /// The `retarget` element.
    pub struct Retarget(ObjectSubclass<imp::Retarget>)
        @extends gst_base::BaseTransform, gst::Element, gst::Object;
}

/// Registers `retarget` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "retarget",
        gst::Rank::NONE,
        Retarget::static_type(),
    )
}
