//! glTF 2.0 import (placeholder).
use std::path::Path;
use super::Rig;
use crate::{Error, Result};
pub fn import(path: &Path) -> Result<Rig> {
    Err(Error::rig(path.display().to_string(), "glTF import not implemented yet"))
}
