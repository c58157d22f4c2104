//! ferncap-core: every algorithm of ferncap, with no GStreamer.
//!
//! Units are millimetres, seconds and radians. Head (rig) space is right-handed, +Y up, the
//! face looking toward +Z. Camera space is OpenCV's (x right, y down, z forward).

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

/// `FromStr` and `Display` of a fieldless enum by its names: `named_enum!(Type, "what",
/// "name" => Variant, …)`; parsing anything else is an [`Error::invalid`] of `what` that
/// lists the names.
macro_rules! named_enum {
    ($t:ty, $what:literal, $($name:literal => $v:ident),+) => {
        impl std::str::FromStr for $t {
            type Err = crate::Error;
            fn from_str(s: &str) -> crate::Result<Self> {
                match s {
                    $($name => Ok(Self::$v),)+
                    _ => Err(crate::Error::invalid(
                        $what,
                        format!("{s:?}: expected one of {}", [$($name),+].join(", ")),
                    )),
                }
            }
        }
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(match self {
                    $(Self::$v => $name,)+
                })
            }
        }
    };
}

pub mod align;
pub mod assets;
pub mod calibration_floor;
pub mod camera;
pub mod closed_eyes;
pub mod dataset;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod filter;
pub mod imgproc;
pub mod limits;
pub mod linalg;
pub mod loss;
pub mod mapping;
pub mod preview;
pub mod regress;
pub mod render;
pub mod rig;
pub mod rng;
pub mod robustness;
pub mod state;
pub mod take;
#[doc(hidden)]
pub mod test_support;
pub mod timecode;
pub mod track;

pub use error::{Error, Result};
