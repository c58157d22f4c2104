//! `multicamsync`: aligns the frames of several cameras by running time and stacks them into
//! one multi-view frame (views top to bottom, `sink_0` first).
//!
//! Live, a camera that misses an output instant by more than the `timeout` property has its
//! last frame repeated (black before its first frame), a warning is posted once per stall and
//! the repetition is counted in the `stats` property. A camera that reaches EOS is repeated
//! likewise until every camera has ended.

use gst::glib;
use gst::prelude::*;

mod imp;

glib::wrapper! {
    pub struct MultiCamSync(ObjectSubclass<imp::MultiCamSync>)
        @extends gst_base::Aggregator, gst::Element, gst::Object;
}

pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "multicamsync",
        gst::Rank::NONE,
        MultiCamSync::static_type(),
    )
}
