//! `undistort` implementation: a [`gst_base::BaseTransform`] on stacked GRAY8 frames.
//!
//! The calibration is loaded when the element starts (READY → PAUSED). `set_caps` checks the
//! stream against it (number of views from `ferncap-views`, else height / calibration view
//! height; view size) and builds one lookup table per distorted view: for each output pixel
//! the top-left source pixel and 8-bit bilinear weights. Views without distortion are copied;
//! with no distortion anywhere the element is passthrough.

use std::sync::{LazyLock, Mutex};

use ferncap_core::camera::{Intrinsics, UndistortMap, bilinear_u8, load_intrinsics};
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::prelude::*;
use gst_video::prelude::*;
use rayon::prelude::*;

use crate::common::{self, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "undistort",
        gst::DebugColorFlags::empty(),
        Some("ferncap multi-view undistortion"),
    )
});

#[derive(Clone, Debug, Default)]
struct Settings {
    calibration: Option<String>,
}

/// One lookup-table entry: the top-left source pixel and the bilinear weights (0..=256).
#[derive(Clone, Copy, Debug)]
struct Tap {
    x0: u16,
    y0: u16,
    fx: u16,
    fy: u16,
}

impl Tap {
    /// The source falls outside the view: the output pixel is black.
    const OUTSIDE: Tap = Tap {
        x0: u16::MAX,
        y0: u16::MAX,
        fx: 0,
        fy: 0,
    };
}

/// How one view is produced.
enum ViewMap {
    /// No distortion: copied.
    Copy,
    /// Remapped through a lookup table (views of at least 2×2 pixels).
    Lut(Vec<Tap>),
    /// Remapped with the core's float bilinear lookup (degenerate 1-pixel-wide or -high views).
    Float(UndistortMap),
}

fn build_taps(map: &UndistortMap) -> Vec<Tap> {
    let (w, h) = (map.width as usize, map.height as usize);
    let (xmax, ymax) = ((w - 1) as f32, (h - 1) as f32);
    map.source
        .iter()
        .map(|&[sx, sy]| {
            if !(sx >= 0.0 && sy >= 0.0 && sx <= xmax && sy <= ymax) {
                return Tap::OUTSIDE;
            }
            let x0 = (sx as usize).min(w - 2);
            let y0 = (sy as usize).min(h - 2);
            let weight = |f: f32| (f * 256.0).round().clamp(0.0, 256.0) as u16;
            Tap {
                x0: x0 as u16,
                y0: y0 as u16,
                fx: weight(sx - x0 as f32),
                fy: weight(sy - y0 as f32),
            }
        })
        .collect()
}

fn view_map(cam: &Intrinsics) -> ViewMap {
    if !cam.has_distortion() {
        return ViewMap::Copy;
    }
    let map = cam.undistort_map();
    if cam.width < 2 || cam.height < 2 {
        ViewMap::Float(map)
    } else {
        ViewMap::Lut(build_taps(&map))
    }
}

/// Bilinear sample at a tap. Plain integer arithmetic that cannot overflow (weights are at
/// most 256, pixels 255), written with wrapping operations so that builds with overflow checks
/// stay fast.
#[inline(always)]
fn sample(src: &[u8], stride: usize, t: Tap) -> u8 {
    if t.x0 == u16::MAX {
        return 0;
    }
    let i = usize::from(t.y0)
        .wrapping_mul(stride)
        .wrapping_add(usize::from(t.x0));
    let j = i.wrapping_add(stride);
    let (Some(&[p00, p01]), Some(&[p10, p11])) =
        (src.get(i..i.wrapping_add(2)), src.get(j..j.wrapping_add(2)))
    else {
        return 0;
    };
    let (fx, fy) = (u32::from(t.fx), u32::from(t.fy));
    let (gx, gy) = (256u32.wrapping_sub(fx), 256u32.wrapping_sub(fy));
    let a = u32::from(p00)
        .wrapping_mul(gx)
        .wrapping_add(u32::from(p01).wrapping_mul(fx));
    let b = u32::from(p10)
        .wrapping_mul(gx)
        .wrapping_add(u32::from(p11).wrapping_mul(fx));
    (a.wrapping_mul(gy)
        .wrapping_add(b.wrapping_mul(fy))
        .wrapping_add(32768)
        >> 16) as u8
}

/// The stream as negotiated, with its lookup tables.
struct Negotiated {
    info: gst_video::VideoInfo,
    width: usize,
    /// Height of one view.
    height: usize,
    maps: Vec<ViewMap>,
}

impl Negotiated {
    /// Remaps every view of `src` (row stride `istride`) into `dst` (row stride `ostride`).
    /// The caller has checked that both hold `views × height` rows of `width` pixels.
    fn remap(&self, src: &[u8], istride: usize, dst: &mut [u8], ostride: usize) {
        let (w, h) = (self.width, self.height);
        let rows = self.maps.len() * h;
        dst.par_chunks_mut(ostride)
            .take(rows)
            .enumerate()
            .for_each(|(r, row)| {
                let (k, y) = (r / h, r % h);
                let row = &mut row[..w];
                let Some(view) = src.get(k * h * istride..) else {
                    row.fill(0);
                    return;
                };
                match &self.maps[k] {
                    ViewMap::Copy => match view.get(y * istride..y * istride + w) {
                        Some(s) => row.copy_from_slice(s),
                        None => row.fill(0),
                    },
                    ViewMap::Lut(taps) => {
                        for (o, &t) in row.iter_mut().zip(&taps[y * w..(y + 1) * w]) {
                            *o = sample(view, istride, t);
                        }
                    }
                    ViewMap::Float(map) => {
                        for (x, o) in row.iter_mut().enumerate() {
                            let [sx, sy] = map.source[y * w + x];
                            *o = bilinear_u8(view, istride, w, h, sx, sy).unwrap_or(0);
                        }
                    }
                }
            });
    }
}

#[derive(Default)]
struct State {
    /// The calibration file(s) loaded at start, and their intrinsics (one per view).
    calibration: Option<(String, Vec<Intrinsics>)>,
    negotiated: Option<Negotiated>,
}

#[derive(Default)]
pub struct Undistort {
    settings: Mutex<Settings>,
    state: Mutex<State>,
}

#[glib::object_subclass]
impl ObjectSubclass for Undistort {
    const NAME: &'static str = "GstUndistort";
    type Type = super::Undistort;
    type ParentType = gst_base::BaseTransform;
}

impl Undistort {
    fn negotiation_error(&self, msg: String) -> gst::LoggableError {
        gst::element_imp_error!(self, gst::CoreError::Negotiation, ("{msg}"));
        gst::loggable_error!(CAT, "{msg}")
    }
}

impl ObjectImpl for Undistort {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("calibration")
                    .nick("Calibration")
                    .blurb(
                        "Camera calibration of the views, in stacking order: a camera-rig JSON \
                         file, or OpenCV FileStorage calibration files (YAML or JSON) separated \
                         by commas, one per view. Read when the element starts",
                    )
                    .mutable_ready()
                    .build(),
            ]
        });
        &PROPERTIES
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        if pspec.name() == "calibration" {
            let spec = value.get::<Option<String>>().ok().flatten();
            gst::info!(CAT, imp = self, "Calibration set to {spec:?}");
            lock(&self.settings).calibration = spec;
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        match pspec.name() {
            "calibration" => lock(&self.settings).calibration.to_value(),
            _ => {
                gst::warning!(CAT, imp = self, "Unknown property {}", pspec.name());
                pspec.default_value().clone()
            }
        }
    }
}

impl GstObjectImpl for Undistort {}

impl ElementImpl for Undistort {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "Multi-view undistortion",
                "Filter/Effect/Video",
                "Removes lens distortion from every view of a stacked GRAY8 multi-view frame, \
                 remapping each view to its pinhole model (same camera matrix) with bilinear \
                 lookup tables built from a calibration",
                "ferncap developers",
            )
        });
        Some(&*METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let caps = common::gray8_caps();
            [
                ("src", gst::PadDirection::Src),
                ("sink", gst::PadDirection::Sink),
            ]
            .into_iter()
            .filter_map(|(name, dir)| {
                gst::PadTemplate::new(name, dir, gst::PadPresence::Always, &caps).ok()
            })
            .collect()
        });
        TEMPLATES.as_ref()
    }
}

impl BaseTransformImpl for Undistort {
    const MODE: gst_base::subclass::BaseTransformMode =
        gst_base::subclass::BaseTransformMode::NeverInPlace;
    const PASSTHROUGH_ON_SAME_CAPS: bool = false;
    const TRANSFORM_IP_ON_PASSTHROUGH: bool = false;

    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let spec = lock(&self.settings).calibration.clone();
        let Some(spec) = spec.filter(|s| !s.trim().is_empty()) else {
            return Err(gst::error_msg!(
                gst::ResourceError::NotFound,
                ("No calibration: set the 'calibration' property to a camera-rig JSON file or OpenCV calibration file(s)")
            ));
        };
        let cams = load_intrinsics(&spec).map_err(|e| {
            gst::error_msg!(
                gst::ResourceError::OpenRead,
                ("Cannot use the calibration {spec}: {e}")
            )
        })?;
        let Some(first) = cams.first().copied() else {
            return Err(gst::error_msg!(
                gst::ResourceError::Settings,
                ("The calibration {spec} describes no camera")
            ));
        };
        for (i, cam) in cams.iter().enumerate() {
            cam.validate(&format!("{spec} view {i}")).map_err(|e| {
                gst::error_msg!(
                    gst::ResourceError::Settings,
                    ("Cannot use the calibration {spec}: {e}")
                )
            })?;
            if (cam.width, cam.height) != (first.width, first.height) {
                return Err(gst::error_msg!(
                    gst::ResourceError::Settings,
                    (
                        "The calibration {spec} has views of different sizes: view 0 is {}x{} but view {i} is {}x{}; stacked views must all have the same size",
                        first.width,
                        first.height,
                        cam.width,
                        cam.height
                    )
                ));
            }
        }
        gst::info!(
            CAT,
            imp = self,
            "Loaded {} views of {}x{} from {spec}",
            cams.len(),
            first.width,
            first.height
        );
        *lock(&self.state) = State {
            calibration: Some((spec, cams)),
            negotiated: None,
        };
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        *lock(&self.state) = State::default();
        Ok(())
    }

    fn unit_size(&self, caps: &gst::Caps) -> Option<usize> {
        gst_video::VideoInfo::from_caps(caps)
            .map(|info| info.size())
            .ok()
    }

    fn set_caps(&self, incaps: &gst::Caps, _outcaps: &gst::Caps) -> Result<(), gst::LoggableError> {
        let info = gst_video::VideoInfo::from_caps(incaps)
            .map_err(|_| self.negotiation_error(format!("Unusable input caps {incaps}")))?;
        let mut state = lock(&self.state);
        let Some((spec, cams)) = state.calibration.as_ref() else {
            drop(state);
            return Err(self.negotiation_error("No calibration is loaded".to_string()));
        };
        let (spec, cams) = (spec.clone(), cams.clone());
        let Some((cw, ch)) = cams.first().map(|c| (c.width, c.height)) else {
            drop(state);
            return Err(self.negotiation_error(format!("The calibration {spec} has no camera")));
        };
        let from_caps = incaps.structure(0).and_then(common::views_from_caps);
        let views = match from_caps {
            Some(v) => v,
            None if info.height() % ch == 0 => info.height() / ch,
            None => {
                drop(state);
                return Err(self.negotiation_error(format!(
                    "The frame is {}x{}, which is not a stack of the calibration's {cw}x{ch} views ({spec})",
                    info.width(),
                    info.height()
                )));
            }
        };
        if views as usize != cams.len() {
            drop(state);
            let how = if from_caps.is_some() {
                format!("{} in caps", common::VIEWS_FIELD)
            } else {
                format!("height {} / view height {ch}", info.height())
            };
            return Err(self.negotiation_error(format!(
                "The stream has {views} views ({how}) but the calibration {spec} has {} cameras",
                cams.len()
            )));
        }
        if info.width() != cw || info.height() != views * ch {
            drop(state);
            return Err(self.negotiation_error(format!(
                "The stream's views are {}x{} ({views} views in {}x{}) but the calibration {spec} is for {cw}x{ch} views",
                info.width(),
                info.height() / views.max(1),
                info.width(),
                info.height()
            )));
        }

        let passthrough = !cams.iter().any(Intrinsics::has_distortion);
        let maps = cams.par_iter().map(view_map).collect();
        gst::info!(
            CAT,
            imp = self,
            "{views} views of {cw}x{ch}; {}",
            if passthrough {
                "no distortion, passthrough".to_string()
            } else {
                format!(
                    "{} distorted",
                    cams.iter().filter(|c| c.has_distortion()).count()
                )
            }
        );
        state.negotiated = Some(Negotiated {
            info,
            width: cw as usize,
            height: ch as usize,
            maps,
        });
        drop(state);
        self.obj().set_passthrough(passthrough);
        Ok(())
    }

    fn transform(
        &self,
        inbuf: &gst::Buffer,
        outbuf: &mut gst::BufferRef,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        let state = lock(&self.state);
        let Some(neg) = state.negotiated.as_ref() else {
            drop(state);
            gst::element_imp_error!(
                self,
                gst::CoreError::Negotiation,
                ("Received a frame before caps")
            );
            return Err(gst::FlowError::NotNegotiated);
        };
        let (w, rows) = (neg.width, neg.maps.len() * neg.height);
        let in_frame =
            gst_video::VideoFrameRef::from_buffer_ref_readable(inbuf.as_ref(), &neg.info).map_err(
                |_| {
                    gst::element_imp_error!(
                        self,
                        gst::StreamError::Format,
                        (
                            "Input buffer of {} bytes is too small for a {}x{} GRAY8 frame",
                            inbuf.size(),
                            neg.info.width(),
                            neg.info.height()
                        )
                    );
                    gst::FlowError::Error
                },
            )?;
        let mut out_frame = gst_video::VideoFrameRef::from_buffer_ref_writable(outbuf, &neg.info)
            .map_err(|_| {
            gst::element_imp_error!(
                self,
                gst::CoreError::Failed,
                ("Cannot map the output buffer")
            );
            gst::FlowError::Error
        })?;
        let istride = usize::try_from(in_frame.plane_stride()[0]).unwrap_or(0);
        let ostride = usize::try_from(out_frame.plane_stride()[0]).unwrap_or(0);
        let src = in_frame.plane_data(0).unwrap_or(&[]);
        let needed = |stride: usize| rows.saturating_sub(1) * stride + w;
        if istride < w || src.len() < needed(istride) {
            gst::element_imp_error!(
                self,
                gst::StreamError::Format,
                ("Input frame layout does not hold {rows} rows of {w} pixels (stride {istride})")
            );
            return Err(gst::FlowError::Error);
        }
        let Ok(dst) = out_frame.plane_data_mut(0) else {
            return Err(gst::FlowError::Error);
        };
        if ostride < w || dst.len() < needed(ostride) {
            gst::element_imp_error!(
                self,
                gst::CoreError::Failed,
                ("Output frame layout does not hold {rows} rows of {w} pixels (stride {ostride})")
            );
            return Err(gst::FlowError::Error);
        }
        neg.remap(src, istride, dst, ostride);
        Ok(gst::FlowSuccess::Ok)
    }
}
