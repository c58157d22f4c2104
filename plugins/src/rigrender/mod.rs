//! `rigrender`: a synthetic camera rig. Renders the actor's blendshape rig through a calibrated
//! camera rig into stacked multi-view GRAY8 frames, each carrying its true face state.
//!
//! A PushSrc with one of three modes, chosen by setting exactly one property:
//!
//! * `design=basic|lit|extended`: the N training pairs of a training-set design (§5), each
//!   under its illumination, then EOS. `viewpoints`, `illuminations`, `combinations`, `steps`,
//!   `seed` and the shake ranges size it. Pairs and sensor noise are the ones `ferncap train`
//!   renders, so `rigrender design=… ! ferntrain` trains the same model.
//! * `performance=FILE|seed=N|depth=N`: a test performance (§6.2), then EOS; `frames` shortens
//!   it. A generated performance shakes within 70 % of the shake ranges, as `ferncap eval`'s.
//! * `weights=jawOpen=0.5,…`: a fixed pose at the identity transform until `num-buffers`.
//!
//! Output: `video/x-raw, format=GRAY8, width=W, height=views·H, framerate=F,
//! ferncap-views=(int)views`, views stacked top to bottom in camera order (rows padded to the
//! usual GStreamer stride when W is not a multiple of 4). Every buffer carries the truth meta
//! ([`crate::common::set_truth`]): a [`StateRecord`] with the frame index, the PTS, the rig's
//! blendshape names, confidence 1 and tracking true. Before the first buffer, a sticky
//! `ferncap-rig` event ([`crate::common::RigInfo`]) tells downstream trainers the rig spec,
//! the camera rig as JSON, the blendshape names and the shake ranges.
//!
//! Not live (default): frames are rendered as fast as downstream takes them, PTS = index ×
//! frame duration, offsets = index. `is-live=true`: frames are stamped with the running time of
//! their slot on the framerate grid and pushed at the end of it (one frame of latency), as a
//! stage camera would; in performance and weights modes, frames whose slot has passed while
//! rendering are skipped (counted in the log), in design mode none is.
//!
//! ```text
//! gst-launch-1.0 rigrender design=basic ! ferntrain location=actor.ferns
//! gst-launch-1.0 rigrender performance=seed=1 is-live=true ! fernregress … ! …
//! gst-launch-1.0 rigrender weights=jawOpen=0.5 num-buffers=1 ! videoconvert ! pngenc ! filesink location=f.png
//! ```
//!
//! [`StateRecord`]: ferncap_core::state::StateRecord

use gst::glib;
use gst::prelude::*;

mod imp;

glib::wrapper! {
    /// The `rigrender` element.
    pub struct RigRender(ObjectSubclass<imp::RigRender>)
        @extends gst_base::PushSrc, gst_base::BaseSrc, gst::Element, gst::Object;
}

/// Registers `rigrender` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "rigrender",
        gst::Rank::NONE,
        RigRender::static_type(),
    )
}
