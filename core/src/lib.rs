//! ferncap-core: every algorithm of ferncap, with no GStreamer.
//!
//! Units are millimetres, seconds and radians. Head (rig) space is right-handed, +Y up, the
//! face looking toward +Z. Camera space is OpenCV's (x right, y down, z forward).

pub mod assets;
pub mod camera;
pub mod error;
pub mod render;
pub mod rig;
pub mod state;

pub use error::{Error, Result};
