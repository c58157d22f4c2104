//! `faceoverlay`: the director's preview. Draws the tracked rig over the camera views, with a
//! digital-double inset and a HUD ([`ferncap_core::preview`]).
//!
//! An Aggregator with two always sink pads: `video` (stacked GRAY8 views, as fernregress takes
//! them) and `state` (the face state stream, from fernregress or facefilter). For each video
//! frame it uses the state with the same PTS (within half a frame); states older than the
//! frame are skipped, and a frame whose state has not arrived when a live pipeline's deadline
//! passes is drawn with the last state (the HUD shows its frame number). Output: the same
//! stacked layout in `BGRx`, `RGBx`, `BGRA` or `RGBA`, at the video's frame rate, for any
//! video sink:
//!
//! ```text
//! … ! tee name=t t. ! queue ! fernregress model=actor.ferns ! ov.state
//!   t. ! queue ! ov.video faceoverlay name=ov rig=default cameras=helmet-wide ! videoconvert ! autovideosink
//! ```

use gst::glib;
use gst::prelude::*;

mod imp;

/// What is drawn over each view.
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapOverlayDraw")]
pub enum Draw {
    #[default]
    #[enum_value(name = "The 68 landmarks and their contours", nick = "landmarks")]
    Landmarks = 0,
    #[enum_value(
        name = "Landmarks and a sparse wireframe of the sample region",
        nick = "mesh"
    )]
    Mesh = 1,
    #[enum_value(
        name = "The rig rendered through each camera, blended with alpha (slow: a full render per view)",
        nick = "shaded"
    )]
    Shaded = 2,
}

glib::wrapper! {
    /// The `faceoverlay` element.
    pub struct FaceOverlay(ObjectSubclass<imp::FaceOverlay>)
        @extends gst_base::Aggregator, gst::Element, gst::Object;
}

/// Registers `faceoverlay` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    Draw::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    gst::Element::register(
        Some(plugin),
        "faceoverlay",
        gst::Rank::NONE,
        FaceOverlay::static_type(),
    )
}
