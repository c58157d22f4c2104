//! ferncap GStreamer plugin: the elements that make up a capture pipeline.
//!
//! Each element lives in its own folder (`mod.rs` registers it, `imp.rs` implements it), in
//! the style of gst-plugin-rs. Elements are thin: they convert buffers to core types and call
//! `ferncap-core`.

use gst::glib;

pub mod common;
mod facefilter;
mod fernregress;
mod ferntrain;
mod multicamsync;
mod oscsink;
mod rigrender;
mod undistort;

/// The blendshape mapping file format of oscsink (for tools and tests that check mapping
/// files without a pipeline).
pub use oscsink::mapping::Mapping as BlendshapeMapping;

fn plugin_init(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    common::register_truth_meta();
    multicamsync::register(plugin)?;
    oscsink::register(plugin)?;
    undistort::register(plugin)?;
    rigrender::register(plugin)?;
    ferntrain::register(plugin)?;
    fernregress::register(plugin)?;
    facefilter::register(plugin)?;
    Ok(())
}

gst::plugin_define!(
    ferncap,
    env!("CARGO_PKG_DESCRIPTION"),
    plugin_init,
    concat!(env!("CARGO_PKG_VERSION"), "-", env!("COMMIT_ID")),
    "MIT/X11",
    env!("CARGO_PKG_NAME"),
    env!("CARGO_PKG_NAME"),
    env!("CARGO_PKG_REPOSITORY"),
    env!("BUILD_REL_DATE")
);
