//! `undistort`: removes lens distortion from every view of a stacked multi-view frame.
//!
//! Each view is remapped to its pinhole model (same camera matrix, no distortion) with bilinear
//! lookup tables built once per caps from the `calibration` property. With no distortion in
//! any view the element is passthrough.

use gst::glib;
use gst::prelude::*;

mod imp;

glib::wrapper! {
    pub struct Undistort(ObjectSubclass<imp::Undistort>)
        @extends gst_base::BaseTransform, gst::Element, gst::Object;
}

pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "undistort",
        gst::Rank::NONE,
        Undistort::static_type(),
    )
}
