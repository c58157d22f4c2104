//! ferncap GStreamer plugin: the elements that make up a capture pipeline.
//!
//! Each element lives in its own folder (`mod.rs` registers it, `imp.rs` implements it), in
//! the style of gst-plugin-rs. Elements are thin: they convert buffers to core types and call
//! `ferncap-core`.

use gst::glib;

pub mod common;
mod facefilter;
mod faceoverlay;
mod fernregress;
mod ferntrain;
mod multicamsync;
mod oscsink;
mod retarget;
mod rigrender;
mod takesrc;
mod timecode;
mod undistort;

/// The plugin's version as GStreamer records it: the crate version and the commit it was
/// built from (an installed `libgstferncap.so` of another build records another).
/// `plugin_define!` below takes the same expression (it needs a literal, not this constant);
/// a test holds the two equal.
pub const PLUGIN_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "-", env!("COMMIT_ID"));

fn plugin_init(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    common::register_truth_meta();
    multicamsync::register(plugin)?;
    oscsink::register(plugin)?;
    undistort::register(plugin)?;
    rigrender::register(plugin)?;
    ferntrain::register(plugin)?;
    fernregress::register(plugin)?;
    facefilter::register(plugin)?;
    takesrc::register(plugin)?;
    faceoverlay::register(plugin)?;
    retarget::register(plugin)?;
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
