//! The crate's error type. Every loader and algorithm returns [`Result`]; nothing in the
//! library panics on user data.

use std::path::PathBuf;

/// Errors from ferncap-core. Messages are written for the person who gave the input: they name
/// the file and say what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A blendshape rig is unusable (bad file, inconsistent data).
    #[error("rig {what}: {msg}")]
    Rig { what: String, msg: String },
    /// A camera or camera-rig description is unusable.
    #[error("camera rig {what}: {msg}")]
    Camera { what: String, msg: String },
    /// An image (texture, light probe) could not be decoded or is unusable.
    #[error("image {what}: {msg}")]
    Image { what: String, msg: String },
    /// A model file is unusable.
    #[error("model {what}: {msg}")]
    Model { what: String, msg: String },
    /// Invalid settings or arguments.
    #[error("invalid {what}: {msg}")]
    Invalid { what: String, msg: String },
    /// Long work (training) was stopped on request before it finished; nothing was produced.
    #[error("cancelled")]
    Cancelled,
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub fn rig(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Rig {
            what: what.into(),
            msg: msg.into(),
        }
    }
    pub fn camera(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Camera {
            what: what.into(),
            msg: msg.into(),
        }
    }
    pub fn image(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Image {
            what: what.into(),
            msg: msg.into(),
        }
    }
    pub fn model(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Model {
            what: what.into(),
            msg: msg.into(),
        }
    }
    pub fn invalid(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            msg: msg.into(),
        }
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
