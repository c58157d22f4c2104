//! ferncap retargeting plugins: the stable C ABI `ferncap_retarget_v1` and its host.
//!
//! A retargeting plugin turns the tracked rig's blend weights (and head pose) into another
//! rig's controls: ARKit-52 for a MetaHuman, a VRM avatar's PerfectSync names, or a studio's
//! own rig with combination rules and corrective curves. It is a shared library exporting one
//! function, `ferncap_retarget_v1`, that returns a table of C function pointers ([`abi`]); the
//! C header is `include/ferncap_retarget_v1.h` ([`HEADER`]). Nothing of ferncap crosses the
//! boundary: strings, `float` arrays and integers only.
//!
//! [`host`] loads a plugin with `libloading`, checks its ABI version, and wraps every call so
//! that a misbehaving plugin gives a clear error (missing file or symbol, version mismatch,
//! wrong value count, non-finite values) instead of undefined behaviour.
//!
//! Units and conventions of the pose handed to a plugin are ferncap's: a unit quaternion
//! (x, y, z, w) and a translation in mm, head → camera rig; head space right-handed, +Y up,
//! the face looking toward +Z.

pub mod abi;
#[cfg(feature = "host")]
pub mod host;

/// The C header of the ABI, for plugin authors (also in `include/`).
pub const HEADER: &str = include_str!("../include/ferncap_retarget_v1.h");
