//! Input limits and file references: how loaders read what users give them.
//!
//! Every loader reads its files through [`read_file`] / [`read_text`], which read only
//! regular files (not `/dev/zero`, a pipe or a folder) and at most a stated number of bytes,
//! so a wrong path gives an error instead of an endless read or an allocation abort. Images
//! are decoded through [`decode_image`], which refuses oversized images before allocating
//! them.
//!
//! Files named inside other files (glTF buffer and image URIs, the `calibration` field of a
//! camera-rig JSON) are resolved by [`resolve_reference`]: relative to the folder of the
//! file that names them, and refused when they lead outside that folder (an absolute path,
//! `file:` URIs, `..` that climbs out of it, or a symbolic link that points elsewhere),
//! unless outside references are allowed: by [`allow_outside_references`] (the `ferncap`
//! command's `--allow-outside-references`) or by the environment variable
//! `FERNCAP_ALLOW_OUTSIDE_REFERENCES=1` (for elements in any application).

use std::io::Read;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::{Error, Result};

/// Largest rig file (`.glb`/`.gltf`) and largest glTF buffer file read, bytes.
pub const MAX_RIG_BYTES: u64 = 1 << 30;
/// Largest image file read (textures, light probes), bytes.
pub const MAX_IMAGE_FILE_BYTES: u64 = 512 << 20;
/// Largest text file read for configuration: camera-rig JSON, OpenCV calibrations, blendshape
/// mappings, bytes (such files are a few kilobytes).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;
/// Largest image decoded (textures), pixels: 8192 × 8192.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 26;
/// Largest light probe decoded, pixels: 8192 × 4096 (SH9 lighting needs 256 columns).
pub const MAX_PROBE_PIXELS: u64 = 1 << 25;
/// Largest side of a decoded image, pixels.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The most memory an image decoder may allocate, bytes.
pub const MAX_IMAGE_ALLOC: u64 = 1 << 30;

/// Positions, displacements and translations (mm) must be this small (100 m): a face rig is
/// some 300 mm across, and larger values only come from broken files or options (they make
/// the renderer and the tracker work on meaningless, overflowing numbers).
pub const MAX_COORD_MM: f32 = 1.0e5;

/// The environment variable that allows outside references for every loader in the process.
pub const ALLOW_OUTSIDE_ENV: &str = "FERNCAP_ALLOW_OUTSIDE_REFERENCES";

static ALLOW_OUTSIDE: AtomicBool = AtomicBool::new(false);

/// Allows (or again refuses) references that lead outside the referring file's folder, for
/// the whole process.
pub fn allow_outside_references(allow: bool) {
    ALLOW_OUTSIDE.store(allow, Ordering::Relaxed);
}

/// Whether references may lead outside the referring file's folder.
pub fn outside_references_allowed() -> bool {
    ALLOW_OUTSIDE.load(Ordering::Relaxed)
        || std::env::var(ALLOW_OUTSIDE_ENV).is_ok_and(|v| v == "1" || v == "true")
}

fn io_err(path: &Path, kind: std::io::ErrorKind, msg: String) -> Error {
    Error::io(path, std::io::Error::new(kind, msg))
}

/// Human-readable byte count.
fn bytes(n: u64) -> String {
    if n >= 1 << 30 {
        format!("{:.1} GiB", n as f64 / (1u64 << 30) as f64)
    } else if n >= 1 << 20 {
        format!("{:.1} MiB", n as f64 / (1u64 << 20) as f64)
    } else if n >= 1 << 10 {
        format!("{:.1} KiB", n as f64 / 1024.0)
    } else {
        format!("{n} bytes")
    }
}

/// Reads a regular file of at most `max` bytes; `what` says what the file is, for errors
/// ("model file", "camera rig").
pub fn read_file(path: &Path, max: u64, what: &str) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(io_err(
            path,
            std::io::ErrorKind::InvalidInput,
            format!("is not a regular file (a folder, device or pipe): cannot be read as a {what}"),
        ));
    }
    let too_big = |n: u64| {
        io_err(
            path,
            std::io::ErrorKind::InvalidData,
            format!("is {}; a {what} may be at most {}", bytes(n), bytes(max)),
        )
    };
    if meta.len() > max {
        return Err(too_big(meta.len()));
    }
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::with_capacity(meta.len() as usize);
    f.take(max + 1)
        .read_to_end(&mut out)
        .map_err(|e| Error::io(path, e))?;
    if out.len() as u64 > max {
        return Err(too_big(out.len() as u64));
    }
    Ok(out)
}

/// [`read_file`] for UTF-8 text.
pub fn read_text(path: &Path, max: u64, what: &str) -> Result<String> {
    let b = read_file(path, max, what)?;
    String::from_utf8(b).map_err(|e| {
        io_err(
            path,
            std::io::ErrorKind::InvalidData,
            format!(
                "is not UTF-8 text (invalid byte at offset {}): cannot be read as a {what}",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// `p` with `.` and `..` resolved lexically (no file system access); `None` when `..` climbs
/// above the start of a relative path.
fn normalize(p: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    let mut depth = 0usize;
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if depth == 0 {
                    if out.has_root() {
                        continue; // "/.." is "/"
                    }
                    return None;
                }
                out.pop();
                depth -= 1;
            }
            Component::Normal(n) => {
                out.push(n);
                depth += 1;
            }
            other => out.push(other.as_os_str()),
        }
    }
    Some(out)
}

/// Resolves `reference`, a file named inside the file `what` whose folder is `base`: relative
/// to `base` (or an absolute path, or a `file:` URI), and refused when it leads outside `base`
/// (lexically, or through a symbolic link) unless [`outside_references_allowed`]. Without a
/// `base` (a file given as bytes), only allowed references resolve.
pub fn resolve_reference(base: Option<&Path>, reference: &str, what: &str) -> Result<PathBuf> {
    let refused = |why: &str| {
        Error::invalid(
            what,
            format!(
                "refers to {reference:?}, which {why}; a file may only name files in its \
                 own folder (pass --allow-outside-references or set {ALLOW_OUTSIDE_ENV}=1 to \
                 allow others)"
            ),
        )
    };
    if reference.is_empty() {
        return Err(Error::invalid(what, "refers to an empty file name"));
    }
    let allowed = outside_references_allowed();
    let raw = reference
        .strip_prefix("file://")
        .or_else(|| reference.strip_prefix("file:"));
    let rel = Path::new(raw.unwrap_or(reference));
    let Some(base) = base else {
        if allowed {
            return Ok(rel.to_path_buf());
        }
        return Err(refused("cannot be resolved without the folder of the file"));
    };
    let candidate = base.join(rel); // an absolute `rel` replaces `base`
    if allowed {
        return Ok(candidate);
    }
    let absolute = raw.is_some() || rel.has_root();
    let outside = if absolute {
        "is an absolute path outside its folder"
    } else {
        "climbs out of its folder with .."
    };
    // Lexically: the path must stay under the base.
    let inside = match (normalize(&candidate), normalize(base)) {
        (Some(c), Some(b)) => c.starts_with(&b),
        _ => false,
    };
    if !inside {
        return Err(refused(outside));
    }
    // Through symbolic links: the file that would be read must lie under the base folder.
    if let (Ok(real), Ok(real_base)) = (candidate.canonicalize(), base.canonicalize())
        && !real.starts_with(&real_base)
    {
        return Err(refused("is a link to a file outside its folder"));
    }
    Ok(candidate)
}

/// Decodes an image file's bytes (format sniffed), refusing images larger than `max_pixels`
/// or [`MAX_IMAGE_SIDE`] on a side before they are allocated.
pub fn decode_image(bytes: &[u8], what: &str, max_pixels: u64) -> Result<image::DynamicImage> {
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| Error::image(what, format!("cannot be read: {e}")))
    };
    let (w, h) = reader()?
        .into_dimensions()
        .map_err(|e| Error::image(what, format!("cannot be decoded: {e}")))?;
    if w == 0 || h == 0 {
        return Err(Error::image(what, "is empty (0 pixels)"));
    }
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || u64::from(w) * u64::from(h) > max_pixels {
        return Err(Error::image(
            what,
            format!(
                "is {w}×{h} pixels; at most {max_pixels} pixels and {MAX_IMAGE_SIDE} on a \
                 side are decoded"
            ),
        ));
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_ALLOC);
    let mut r = reader()?;
    r.limits(limits);
    r.decode()
        .map_err(|e| Error::image(what, format!("cannot be decoded: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_stay_in_their_folder() {
        let dir = std::env::temp_dir().join(format!("ferncap-limits-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("sub/a.bin"), b"x").unwrap();
        let base = Some(dir.as_path());
        assert_eq!(
            resolve_reference(base, "sub/a.bin", "rig").unwrap(),
            dir.join("sub/a.bin")
        );
        assert!(resolve_reference(base, "sub/../sub/a.bin", "rig").is_ok());
        // an absolute path or file: URI inside the folder is fine
        let abs = dir.join("sub/a.bin").display().to_string();
        assert!(resolve_reference(base, &abs, "rig").is_ok());
        assert!(resolve_reference(base, &format!("file://{abs}"), "rig").is_ok());
        for bad in [
            "../x.bin",
            "sub/../../x.bin",
            "/etc/passwd",
            "file:///etc/passwd",
            "file:/dev/zero",
        ] {
            let e = resolve_reference(base, bad, "rig").unwrap_err().to_string();
            assert!(
                e.contains(bad) && e.contains(ALLOW_OUTSIDE_ENV),
                "{bad}: {e}"
            );
        }
        assert!(resolve_reference(None, "a.bin", "rig").is_err());
        assert!(resolve_reference(base, "", "rig").is_err());
        #[cfg(unix)]
        {
            let link = dir.join("sub/link.bin");
            let _ = std::fs::remove_file(&link);
            std::os::unix::fs::symlink("/etc/hostname", &link).unwrap();
            let e = resolve_reference(base, "sub/link.bin", "rig").unwrap_err();
            assert!(e.to_string().contains("link"), "{e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn reads_are_capped_and_devices_refused() {
        let e = read_file(Path::new("/dev/zero"), 1 << 20, "model file").unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        let p = std::env::temp_dir().join(format!("ferncap-limits-{}.txt", std::process::id()));
        std::fs::write(&p, vec![b'a'; 2000]).unwrap();
        assert_eq!(read_file(&p, 2000, "x").unwrap().len(), 2000);
        let e = read_text(&p, 1999, "camera rig").unwrap_err().to_string();
        assert!(e.contains("camera rig may be at most"), "{e}");
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(
            read_text(&p, 100, "x")
                .unwrap_err()
                .to_string()
                .contains("UTF-8")
        );
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn huge_images_are_refused_before_decoding() {
        use image::ImageEncoder;
        let mut png = Vec::new();
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(&[0u8; 4], 2, 2, image::ExtendedColorType::L8)
            .unwrap();
        let ok = decode_image(&png, "t", 16).unwrap();
        assert_eq!((ok.width(), ok.height()), (2, 2));
        assert!(decode_image(&png, "t", 3).is_err());
        // A Radiance header claiming 60000 × 60000 pixels and no data: refused from the
        // header, nothing allocated.
        let hdr = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 60000 +X 60000\n";
        let e = decode_image(hdr, "t", MAX_PROBE_PIXELS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("60000"), "{e}");
        assert!(decode_image(b"not an image", "t", 16).is_err());
    }
}
