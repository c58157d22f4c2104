//! The `.ferns` model file: a versioned, checksummed, self-contained binary.
//!
//! Layout (little-endian):
//!
//! | offset | size | content |
//! |---|---|---|
//! | 0 | 8 | magic `FERNCAPM` |
//! | 8 | 4 | format version ([`FORMAT_VERSION`]) |
//! | 12 | 4 | flags (0) |
//! | 16 | 8 | payload length in bytes |
//! | 24 | 4 | CRC-32 of the payload |
//! | 28 | … | payload: the [`Model`] encoded with bincode (serde, standard configuration) |
//!
//! The model holds everything tracking needs: camera rig, per-stage sample points with their
//! blendshape deltas, features, hyperplanes, bin outputs, the training states that seed
//! tracking, blendshape names and the training settings. Loading checks, in order: file size
//! (at most [`MAX_FILE_BYTES`]; only regular files are read), length, magic (a foreign file),
//! version (a newer file), payload length (truncated), checksum (corrupt), decoding, and every
//! field of the model ([`Model::validate`], in [`super::validate`]).
//!
//! Decoding is bounded by the payload: bincode may claim at most about four times the
//! payload's size in memory for what it decodes (the decoded model takes about as much memory
//! as its payload), so a length field that promises more elements than the file holds is
//! refused as corrupt instead of being allocated.

use std::io::Write;
use std::path::Path;

use super::Model;
use crate::{Error, Result};

pub const MAGIC: &[u8; 8] = b"FERNCAPM";
/// The format version this build writes and reads. Version 2 added the selection and split
/// rules to the stored training settings; version 3 the β balance, the weight noise, the eye
/// points and the per-blendshape observability; version 4 each blendshape's noise floor;
/// version 5 the appearance check's surface normals (its relit templates); version 6 the
/// fraction of sample points drawn by blendshape motion; version 7 the smoothing at the
/// sampling level; version 8 the local normalisation there; version 9 the training
/// expression of each appearance-check template (the lit design's sampled combinations have
/// none). Older files are refused with a request to retrain.
pub const FORMAT_VERSION: u32 = 9;
const HEADER: usize = 28;
/// The largest model file read, bytes (a paper-sized model is about 16 MB).
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// Encodes a model into file bytes.
pub fn to_bytes(model: &Model) -> Result<Vec<u8>> {
    let payload = bincode::serde::encode_to_vec(model, bincode::config::standard())
        .map_err(|e| Error::model("encode", e.to_string()))?;
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Decodes file bytes; `what` names the file in errors.
pub fn from_bytes(bytes: &[u8], what: &str) -> Result<Model> {
    let err = |m: String| Error::model(what, m);
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        if bytes.len() < 8 && MAGIC.starts_with(bytes) {
            return Err(err("is truncated: shorter than a model file header".into()));
        }
        return Err(err("is not a ferncap model file (wrong magic bytes)".into()));
    }
    if bytes.len() < HEADER {
        return Err(err("is truncated: shorter than a model file header".into()));
    }
    let u32_at =
        |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    let version = u32_at(8);
    if version > FORMAT_VERSION {
        return Err(err(format!(
            "was written by a newer ferncap (model format {version}; this build reads format {FORMAT_VERSION}): upgrade ferncap or retrain"
        )));
    }
    if version < FORMAT_VERSION && version > 0 {
        return Err(err(format!(
            "was written by an older ferncap (model format {version}; this build reads format {FORMAT_VERSION}): retrain it with `ferncap train`"
        )));
    }
    if version == 0 {
        return Err(err("has an invalid format version 0".into()));
    }
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&bytes[16..24]);
    let len = u64::from_le_bytes(len8);
    let have = (bytes.len() - HEADER) as u64;
    if have < len {
        return Err(err(format!("is truncated: {have} of {len} payload bytes")));
    }
    if have > len {
        return Err(err(format!(
            "has {} unexpected bytes after the model",
            have - len
        )));
    }
    let payload = &bytes[HEADER..];
    if crc32fast::hash(payload) != u32_at(24) {
        return Err(err("is corrupt (checksum mismatch)".into()));
    }
    let (model, used) = decode_bounded(payload).map_err(|e| err(format!("is corrupt: {e}")))?;
    if used != payload.len() {
        return Err(err("is corrupt: trailing payload bytes".into()));
    }
    model
        .validate()
        .map_err(|e| err(format!("is inconsistent: {e}")))?;
    Ok(model)
}

/// Decodes a payload with bincode, claiming at most about 4 × its size (at least 64 MiB) of
/// memory. bincode's limit is a type parameter, so the smallest fitting tier is chosen.
fn decode_bounded(payload: &[u8]) -> std::result::Result<(Model, usize), String> {
    fn with<const LIMIT: usize>(p: &[u8]) -> std::result::Result<(Model, usize), String> {
        let config = bincode::config::standard().with_limit::<LIMIT>();
        bincode::serde::decode_from_slice(p, config).map_err(|e| match e {
            bincode::error::DecodeError::LimitExceeded => {
                "a length field promises more data than the file holds".to_string()
            }
            other => other.to_string(),
        })
    }
    match payload.len().saturating_mul(4) {
        n if n <= 1 << 26 => with::<{ 1 << 26 }>(payload),
        n if n <= 1 << 29 => with::<{ 1 << 29 }>(payload),
        n if n <= 1 << 32 => with::<{ 1 << 32 }>(payload),
        _ => with::<{ 1 << 34 }>(payload),
    }
}

/// Writes a model file atomically: to a temporary file in the same folder, flushed to disk,
/// then renamed over `path`. An existing file at `path` is replaced only by a complete model,
/// and is left untouched when anything fails.
pub fn save(model: &Model, path: &Path) -> Result<()> {
    let bytes = to_bytes(model)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model.ferns".into());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        // The rename itself reaches the disk with the folder's entry.
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
            && let Ok(d) = std::fs::File::open(dir)
        {
            let _ = d.sync_all();
        }
        Ok(())
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Reads a model file (a regular file of at most [`MAX_FILE_BYTES`]).
pub fn load(path: &Path) -> Result<Model> {
    let bytes = crate::limits::read_file(path, MAX_FILE_BYTES, "model file")?;
    from_bytes(&bytes, &path.display().to_string())
}
