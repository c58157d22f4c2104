//! Where the frames an evaluation scores come from.
//!
//! [`super::evaluate_frames`] scores any [`FrameSource`] against a truth: ferncap's own
//! renders of a performance ([`RenderedFrames`], what `ferncap eval --performance` does), a
//! folder of images from another renderer ([`ImageFolder`]), or a recording decoded by
//! GStreamer (in the `ferncap` command, which has GStreamer). The scoring loop is the same
//! for all of them.
//!
//! Frames are multi-view GRAY8, views stacked top to bottom in camera order, each view the
//! size of the model's cameras.
//!
//! ## The image-folder layout
//!
//! One of, for frames numbered from any first number in steps of one (6 digits, zero padded;
//! any digit count is accepted as long as the numbers are consecutive):
//! - **stacked**: `000000.png`, `000001.png`, … each a stacked frame (`width × views·height`);
//! - **per view**: `000000_0.png`, `000000_1.png`, … one file per camera, the suffix its
//!   index in the camera rig.
//!
//! Colour images are converted to luma (Rec. 709 weights on the encoded values, as
//! `image` does), 16-bit images are scaled to 8 bits. Frame k of the folder (in number
//! order) is scored against line k of the truth.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::camera::CameraRig;
use crate::dataset::performance::Performance;
use crate::render::{Lighting, RenderSettings, Renderer};
use crate::rig::{DeformedMesh, Rig};
use crate::{Error, Result};

/// The sensor-noise seed of frame `i` of a rendered performance (what `ferncap eval`,
/// `ferncap render --performance` and `rigrender performance=…` use).
pub fn performance_noise_seed(i: usize) -> u64 {
    0x5EED_0000 + i as u64 * 7
}

/// A sequence of stacked GRAY8 frames.
pub trait FrameSource {
    /// Number of frames the source delivers, when it is known before reading them (a
    /// decoder learns it at the end of the stream).
    fn frame_count(&self) -> Option<usize>;

    /// Writes frames `start`, `start + 1`, … into `out`, one stacked frame of `frame_len`
    /// bytes after another (`out.len()` is a multiple of `frame_len`). Calls come with
    /// increasing `start`, each continuing where the last ended. A source that ends before
    /// the frames asked is an error saying so.
    fn fill(&mut self, start: usize, frame_len: usize, out: &mut [u8]) -> Result<()>;

    /// Called after the last frame was read: an error when the source has frames left
    /// (more frames than the truth has states).
    fn finish(&mut self, read: usize) -> Result<()> {
        let _ = read;
        Ok(())
    }
}

/// ferncap's own renders of a performance, several frames in parallel.
pub struct RenderedFrames<'a> {
    rig: &'a Rig,
    perf: &'a Performance,
    cameras: &'a CameraRig,
    lightings: &'a [Lighting],
    settings: &'a RenderSettings,
}

impl<'a> RenderedFrames<'a> {
    /// Renders `perf` through `cameras` (usually the model's; another rig models a
    /// calibration error). `lightings` holds one lighting for every frame, or one per frame.
    pub fn new(
        rig: &'a Rig,
        perf: &'a Performance,
        cameras: &'a CameraRig,
        lightings: &'a [Lighting],
        settings: &'a RenderSettings,
    ) -> Result<Self> {
        if lightings.is_empty() || lightings.len() != 1 && lightings.len() != perf.len() {
            return Err(Error::invalid(
                "rendered frames",
                format!(
                    "{} lightings for {} frames: give one, or one per frame",
                    lightings.len(),
                    perf.len()
                ),
            ));
        }
        if perf.blendshapes != rig.blendshape_names() {
            return Err(Error::invalid(
                "rendered frames",
                "the performance's blendshapes are not the rig's (re-order it with for_rig)",
            ));
        }
        Ok(RenderedFrames {
            rig,
            perf,
            cameras,
            lightings,
            settings,
        })
    }
}

impl FrameSource for RenderedFrames<'_> {
    fn frame_count(&self) -> Option<usize> {
        Some(self.perf.len())
    }

    fn fill(&mut self, start: usize, frame_len: usize, out: &mut [u8]) -> Result<()> {
        let (w, h) = self.cameras.view_size();
        let need = (w * h) as usize * self.cameras.len();
        if frame_len != need {
            return Err(Error::invalid(
                "rendered frames",
                format!("frames of {frame_len} bytes asked from cameras that render {need}"),
            ));
        }
        let (rig, perf, cams, settings) = (self.rig, self.perf, self.cameras, self.settings);
        let lightings = self.lightings;
        out.par_chunks_mut(frame_len).enumerate().for_each_init(
            || (Renderer::new(), DeformedMesh::default()),
            |(r, mesh), (k, out)| {
                let i = start + k;
                let s = perf.state(i);
                rig.deform(&s.weights, mesh);
                r.render(
                    rig,
                    mesh,
                    &s.pose(),
                    cams,
                    &lightings[if lightings.len() == 1 { 0 } else { i }],
                    settings,
                    performance_noise_seed(i),
                    out,
                );
            },
        );
        Ok(())
    }
}

/// One frame's files in an image folder.
#[derive(Clone, Debug, PartialEq)]
enum FrameFiles {
    Stacked(PathBuf),
    /// One file per view, in camera order.
    PerView(Vec<PathBuf>),
}

/// Frames read from a folder of images (see the module documentation for the layout).
pub struct ImageFolder {
    dir: PathBuf,
    frames: Vec<FrameFiles>,
    width: u32,
    height: u32,
    views: usize,
    /// Number of the first frame's files.
    first: u64,
}

/// Parses `NNNN.png` → (N, None) and `NNNN_V.png` → (N, Some(V)).
fn parse_name(name: &str) -> Option<(u64, Option<usize>)> {
    let stem = name.strip_suffix(".png")?;
    let (num, view) = match stem.split_once('_') {
        Some((n, v)) => (n, Some(v)),
        None => (stem, None),
    };
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits(num) || view.is_some_and(|v| !digits(v)) {
        return None;
    }
    Some((
        num.parse().ok()?,
        view.map(|v| v.parse().ok()).unwrap_or(None),
    ))
}

impl ImageFolder {
    /// Lists the frames of `dir` for `cameras` (view count and size). Other files are
    /// ignored; a missing frame number, a missing view or a mix of the two layouts is an
    /// error naming it.
    pub fn open(dir: &Path, cameras: &CameraRig) -> Result<Self> {
        let what = dir.display().to_string();
        let bad = |m: String| Error::invalid(format!("frame folder {what}"), m);
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut stacked: Vec<(u64, PathBuf)> = Vec::new();
        let mut per_view: Vec<(u64, usize, PathBuf)> = Vec::new();
        for e in entries {
            let e = e.map_err(|e| Error::io(dir, e))?;
            let name = e.file_name().to_string_lossy().into_owned();
            match parse_name(&name) {
                Some((n, None)) => stacked.push((n, e.path())),
                Some((n, Some(v))) => per_view.push((n, v, e.path())),
                None => {}
            }
        }
        if !stacked.is_empty() && !per_view.is_empty() {
            return Err(bad(
                "holds both stacked frames (NNNNNN.png) and per-view files (NNNNNN_V.png): \
                 use one layout"
                    .into(),
            ));
        }
        let views = cameras.len();
        let mut frames = Vec::new();
        let first;
        if !stacked.is_empty() {
            stacked.sort();
            first = stacked[0].0;
            for (k, (n, p)) in stacked.into_iter().enumerate() {
                if n != first + k as u64 {
                    return Err(bad(format!(
                        "frame {} is missing (frames must be numbered consecutively)",
                        first + k as u64
                    )));
                }
                frames.push(FrameFiles::Stacked(p));
            }
        } else if !per_view.is_empty() {
            per_view.sort();
            first = per_view[0].0;
            let mut k = 0;
            let mut i = 0;
            while i < per_view.len() {
                let n = first + k;
                let mut files = Vec::with_capacity(views);
                for v in 0..views {
                    match per_view.get(i) {
                        Some((m, u, p)) if *m == n && *u == v => {
                            files.push(p.clone());
                            i += 1;
                        }
                        _ => {
                            return Err(bad(format!(
                                "frame {n} has no view {v} ({n:06}_{v}.png): {views} views \
                                 expected, numbered consecutively"
                            )));
                        }
                    }
                }
                if let Some((m, u, _)) = per_view.get(i)
                    && *m == n
                {
                    return Err(bad(format!(
                        "frame {n} has a view {u}, but the camera rig has {views} views"
                    )));
                }
                frames.push(FrameFiles::PerView(files));
                k += 1;
            }
        } else {
            return Err(bad(
                "holds no frames (NNNNNN.png stacked, or NNNNNN_V.png per view)".into(),
            ));
        }
        let (width, height) = cameras.view_size();
        Ok(ImageFolder {
            dir: dir.to_path_buf(),
            frames,
            width,
            height,
            views,
            first,
        })
    }

    /// The number of the first frame's files.
    pub fn first_number(&self) -> u64 {
        self.first
    }

    /// Whether the folder holds one file per view.
    pub fn per_view(&self) -> bool {
        matches!(self.frames.first(), Some(FrameFiles::PerView(_)))
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Reads one image as GRAY8 of exactly `w × h` into `out`.
    fn read_into(path: &Path, w: u32, h: u32, out: &mut [u8]) -> Result<()> {
        let what = path.display().to_string();
        let img = image::open(path)
            .map_err(|e| Error::image(&what, format!("cannot read the frame: {e}")))?;
        if (img.width(), img.height()) != (w, h) {
            return Err(Error::image(
                &what,
                format!(
                    "is {}×{}; the cameras need {w}×{h}",
                    img.width(),
                    img.height()
                ),
            ));
        }
        let gray = match img {
            image::DynamicImage::ImageLuma8(g) => g,
            other => other.to_luma8(),
        };
        out.copy_from_slice(gray.as_raw());
        Ok(())
    }
}

impl FrameSource for ImageFolder {
    fn frame_count(&self) -> Option<usize> {
        Some(self.frames.len())
    }

    fn fill(&mut self, start: usize, frame_len: usize, out: &mut [u8]) -> Result<()> {
        let (w, h, views) = (self.width, self.height, self.views);
        let view_len = (w * h) as usize;
        if frame_len != view_len * views {
            return Err(Error::invalid(
                "frame folder",
                format!(
                    "frames of {frame_len} bytes asked, the cameras make {}",
                    view_len * views
                ),
            ));
        }
        let frames = &self.frames;
        out.par_chunks_mut(frame_len)
            .enumerate()
            .try_for_each(|(k, out)| match frames.get(start + k) {
                Some(FrameFiles::Stacked(p)) => Self::read_into(p, w, h * views as u32, out),
                Some(FrameFiles::PerView(files)) => files
                    .iter()
                    .zip(out.chunks_mut(view_len))
                    .try_for_each(|(p, o)| Self::read_into(p, w, h, o)),
                None => Err(Error::invalid(
                    "frame folder",
                    format!("frame {} asked of {}", start + k, frames.len()),
                )),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse() {
        assert_eq!(parse_name("000012.png"), Some((12, None)));
        assert_eq!(parse_name("000012_1.png"), Some((12, Some(1))));
        assert_eq!(parse_name("12.png"), Some((12, None)));
        assert_eq!(parse_name("frame_0001.png"), None);
        assert_eq!(parse_name("000012_.png"), None);
        assert_eq!(parse_name("000012.jpg"), None);
        assert_eq!(parse_name("truth.jsonl"), None);
    }

    fn write(dir: &Path, name: &str, w: u32, h: u32, v: u8) {
        image::save_buffer(
            dir.join(name),
            &vec![v; (w * h) as usize],
            w,
            h,
            image::ColorType::L8,
        )
        .unwrap();
    }

    fn two_views(w: u32, h: u32) -> CameraRig {
        use crate::camera::{Camera, Intrinsics, Pose};
        let cam = |name: &str| Camera {
            name: name.into(),
            intrinsics: Intrinsics::pinhole(w, h, 100.0),
            pose: Pose::IDENTITY,
        };
        CameraRig {
            name: "two".into(),
            cameras: vec![cam("a"), cam("b")],
        }
    }

    #[test]
    fn both_layouts_read_and_gaps_are_errors() {
        let dir = std::env::temp_dir().join(format!("ferncap-frames-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (stacked, views) = (dir.join("stacked"), dir.join("views"));
        std::fs::create_dir_all(&stacked).unwrap();
        std::fs::create_dir_all(&views).unwrap();
        let cams = two_views(4, 3);
        for i in 0..3u8 {
            write(&stacked, &format!("{:06}.png", 10 + i as u64), 4, 6, 10 * i);
            write(&views, &format!("{:06}_0.png", i), 4, 3, 10 * i);
            write(&views, &format!("{:06}_1.png", i), 4, 3, 10 * i + 1);
        }
        std::fs::write(stacked.join("truth.jsonl"), "").unwrap();
        let mut a = ImageFolder::open(&stacked, &cams).unwrap();
        let mut b = ImageFolder::open(&views, &cams).unwrap();
        assert_eq!(
            (a.frame_count(), a.first_number(), a.per_view()),
            (Some(3), 10, false)
        );
        assert_eq!(
            (b.frame_count(), b.first_number(), b.per_view()),
            (Some(3), 0, true)
        );
        let mut out = vec![0u8; 2 * 24];
        a.fill(1, 24, &mut out).unwrap();
        assert!(out[..24].iter().all(|&v| v == 10) && out[24..].iter().all(|&v| v == 20));
        b.fill(2, 24, &mut out[..24]).unwrap();
        assert!(out[..12].iter().all(|&v| v == 20) && out[12..24].iter().all(|&v| v == 21));
        // a frame of the wrong size is an error naming it
        write(&stacked, "000011.png", 5, 6, 0);
        let e = a.fill(0, 24, &mut out).unwrap_err().to_string();
        assert!(e.contains("000011.png") && e.contains("5×6"), "{e}");
        // gaps
        std::fs::remove_file(stacked.join("000011.png")).unwrap();
        let e = ImageFolder::open(&stacked, &cams)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("frame 11 is missing"), "{e}");
        std::fs::remove_file(views.join("000001_1.png")).unwrap();
        let e = ImageFolder::open(&views, &cams).err().unwrap().to_string();
        assert!(e.contains("frame 1 has no view 1"), "{e}");
        // mixed layouts
        write(&views, "000005.png", 4, 6, 0);
        assert!(ImageFolder::open(&views, &cams).is_err());
        assert!(ImageFolder::open(&dir, &cams).is_err(), "no frames");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
