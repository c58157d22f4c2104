//! `faceoverlay` implementation: pairing each video frame with its state, and drawing.

use std::sync::{LazyLock, Mutex};

use ferncap_core::camera::CameraRig;
use ferncap_core::preview::{self, Hud, PixelOrder, Preview, PreviewSettings};
use ferncap_core::regress::model_file;
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::prelude::*;
use gst_video::prelude::*;

use super::Draw;
use crate::common::{self, STATE_CAPS, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "faceoverlay",
        gst::DebugColorFlags::empty(),
        Some("ferncap director's preview"),
    )
});

const DEFAULT_RIG: &str = "default";
const DEFAULT_CAMERAS: &str = "helmet-wide";
const DEFAULT_DRAW: Draw = Draw::Landmarks;
const DEFAULT_INSET_SIZE: u32 = 240;
const DEFAULT_INSET_YAW: f64 = 90.0;
const DEFAULT_HUD: bool = true;

#[derive(Debug, Clone)]
struct Settings {
    rig: String,
    cameras: String,
    model: Option<String>,
    undistorted: bool,
    draw: Draw,
    inset_size: u32,
    inset_yaw: f64,
    hud: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            rig: DEFAULT_RIG.to_string(),
            cameras: DEFAULT_CAMERAS.to_string(),
            model: None,
            undistorted: false,
            draw: DEFAULT_DRAW,
            inset_size: DEFAULT_INSET_SIZE,
            inset_yaw: DEFAULT_INSET_YAW,
            hud: DEFAULT_HUD,
        }
    }
}

struct State {
    preview: Preview,
    names: Vec<String>,
    video: Option<gst_video::VideoInfo>,
    out: Option<gst_video::VideoInfo>,
    /// The last state used: the record and its rig-order state.
    last: Option<(StateRecord, FaceState)>,
    /// fps from the PTS of consecutive states (exponential average of the interval, s).
    interval: Option<f64>,
    last_state_pts: Option<gst::ClockTime>,
}

pub struct FaceOverlay {
    settings: Mutex<Settings>,
    state: Mutex<Option<State>>,
    video_pad: gst_base::AggregatorPad,
    state_pad: gst_base::AggregatorPad,
}

#[glib::object_subclass]
impl ObjectSubclass for FaceOverlay {
    const NAME: &'static str = "GstFerncapFaceOverlay";
    type Type = super::FaceOverlay;
    type ParentType = gst_base::Aggregator;

    fn with_class(klass: &Self::Class) -> Self {
        let pad = |name: &str| {
            let templ = klass
                .pad_template(name)
                .expect("faceoverlay has video and state pad templates");
            gst::PadBuilder::<gst_base::AggregatorPad>::from_template(&templ)
                .name(name)
                .build()
        };
        FaceOverlay {
            settings: Mutex::new(Settings::default()),
            state: Mutex::new(None),
            video_pad: pad("video"),
            state_pad: pad("state"),
        }
    }
}

impl ObjectImpl for FaceOverlay {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("rig")
                    .nick("Rig")
                    .blurb(
                        "The actor's blendshape rig drawn over the views: a .glb/.gltf file, or \
                         default for the built-in actor (the rig the model was trained on)",
                    )
                    .default_value(Some(DEFAULT_RIG))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("cameras")
                    .nick("Camera rig")
                    .blurb(
                        "The cameras of the stacked views: a preset (helmet-wide…), a camera-rig \
                         JSON or OpenCV calibration files; ignored when model is set",
                    )
                    .default_value(Some(DEFAULT_CAMERAS))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("model")
                    .nick("Model file")
                    .blurb(
                        "Optional .ferns model: its camera rig (the one fernregress tracks \
                         with) is used for the views instead of the cameras property",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("undistorted")
                    .nick("Undistorted input")
                    .blurb(
                        "The views were undistorted upstream: project through the cameras' \
                         pinhole models instead of their lens distortion",
                    )
                    .default_value(false)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("draw", DEFAULT_DRAW)
                    .nick("Draw")
                    .blurb(
                        "What is drawn over each view: landmarks (the 68 landmarks and their \
                         contours), mesh (plus a sparse wireframe), shaded (the rig rendered \
                         and blended with alpha; a full render per view, far slower)",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("inset-size")
                    .nick("Inset size")
                    .blurb(
                        "Side in pixels of the digital-double inset (top right of the first \
                         view): the rig at the tracked expression from a virtual camera; 0 \
                         hides it",
                    )
                    .maximum(2048)
                    .default_value(DEFAULT_INSET_SIZE)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("inset-yaw")
                    .nick("Inset camera yaw")
                    .blurb(
                        "Direction of the inset's virtual camera about the head's vertical \
                         axis, degrees: 0 frontal, 90 the actor's left profile, -90 the right",
                    )
                    .minimum(-180.0)
                    .maximum(180.0)
                    .default_value(DEFAULT_INSET_YAW)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("hud")
                    .nick("HUD")
                    .blurb(
                        "Draw the HUD in the first view: frame, timecode, confidence, \
                         tracking state and fps of the states",
                    )
                    .default_value(DEFAULT_HUD)
                    .mutable_ready()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut s = lock(&self.settings);
        let string = |v: &glib::Value| {
            v.get::<Option<String>>()
                .expect("type checked upstream")
                .filter(|s| !s.is_empty())
        };
        match pspec.name() {
            "rig" => s.rig = string(value).unwrap_or_else(|| DEFAULT_RIG.to_string()),
            "cameras" => s.cameras = string(value).unwrap_or_else(|| DEFAULT_CAMERAS.to_string()),
            "model" => s.model = string(value),
            "undistorted" => s.undistorted = value.get().expect("type checked upstream"),
            "draw" => s.draw = value.get().expect("type checked upstream"),
            "inset-size" => s.inset_size = value.get().expect("type checked upstream"),
            "inset-yaw" => s.inset_yaw = value.get().expect("type checked upstream"),
            "hud" => s.hud = value.get().expect("type checked upstream"),
            other => gst::warning!(CAT, imp = self, "no writable property {other:?}"),
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        let s = lock(&self.settings);
        match pspec.name() {
            "rig" => s.rig.to_value(),
            "cameras" => s.cameras.to_value(),
            "model" => s.model.to_value(),
            "undistorted" => s.undistorted.to_value(),
            "draw" => s.draw.to_value(),
            "inset-size" => s.inset_size.to_value(),
            "inset-yaw" => s.inset_yaw.to_value(),
            "hud" => s.hud.to_value(),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        for pad in [&self.video_pad, &self.state_pad] {
            if let Err(e) = obj.add_pad(pad) {
                gst::error!(CAT, imp = self, "cannot add pad {}: {e}", pad.name());
            }
        }
    }
}

impl GstObjectImpl for FaceOverlay {}

/// The output formats, in order of preference.
const FORMATS: [gst_video::VideoFormat; 4] = [
    gst_video::VideoFormat::Bgrx,
    gst_video::VideoFormat::Rgbx,
    gst_video::VideoFormat::Bgra,
    gst_video::VideoFormat::Rgba,
];

impl ElementImpl for FaceOverlay {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap director's preview",
                "Filter/Editor/Video",
                "Draws the tracked face over the stacked camera views for an on-set monitor: the \
                 rig's landmarks, wireframe or shaded mesh through each calibrated camera (lens \
                 distortion included), a digital-double inset from a virtual camera, and a HUD \
                 with frame, timecode, confidence, tracking state and fps",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let src_caps = gst_video::VideoCapsBuilder::new()
                .format_list(FORMATS)
                .build();
            let state_caps = gst::Caps::builder(STATE_CAPS).build();
            [
                ("src", gst::PadDirection::Src, src_caps),
                ("video", gst::PadDirection::Sink, common::gray8_caps()),
                ("state", gst::PadDirection::Sink, state_caps),
            ]
            .into_iter()
            .filter_map(|(name, dir, caps)| {
                gst::PadTemplate::with_gtype(
                    name,
                    dir,
                    gst::PadPresence::Always,
                    &caps,
                    gst_base::AggregatorPad::static_type(),
                )
                .ok()
            })
            .collect()
        });
        TEMPLATES.as_ref()
    }
}

fn settings_error(msg: String) -> gst::ErrorMessage {
    gst::error_msg!(gst::ResourceError::Settings, ("{}", msg))
}

impl FaceOverlay {
    fn prepare(&self, s: &Settings) -> Result<State, gst::ErrorMessage> {
        let rig = Rig::load(&s.rig).map_err(|e| settings_error(format!("rig: {e}")))?;
        let cameras = match &s.model {
            Some(m) => {
                model_file::load(std::path::Path::new(m))
                    .map_err(|e| settings_error(format!("model: {e}")))?
                    .cameras
            }
            None => CameraRig::load(&s.cameras, rig.face_center())
                .map_err(|e| settings_error(format!("cameras: {e}")))?,
        };
        let settings = PreviewSettings {
            draw: match s.draw {
                Draw::Landmarks => preview::Draw::Landmarks,
                Draw::Mesh => preview::Draw::Mesh,
                Draw::Shaded => preview::Draw::Shaded,
            },
            undistorted: s.undistorted,
            inset_size: s.inset_size,
            inset_yaw_deg: s.inset_yaw as f32,
            hud: s.hud,
        };
        let names = rig.blendshape_names();
        let preview =
            Preview::new(rig, cameras, settings).map_err(|e| settings_error(e.to_string()))?;
        Ok(State {
            preview,
            names,
            video: None,
            out: None,
            last: None,
            interval: None,
            last_state_pts: None,
        })
    }

    /// Takes the states up to the video frame at `pts` (half a frame of slack); returns
    /// whether the state of this very frame was found.
    fn take_states(
        &self,
        st: &mut State,
        pts: Option<gst::ClockTime>,
        half: u64,
    ) -> Result<bool, gst::FlowError> {
        loop {
            let Some(buf) = self.state_pad.peek_buffer() else {
                return Ok(false);
            };
            let spts = buf.pts();
            let (Some(v), Some(s)) = (pts, spts) else {
                // Untimed: pair them one to one.
                self.use_state(st, &buf)?;
                self.state_pad.drop_buffer();
                return Ok(true);
            };
            if s.nseconds() + half < v.nseconds() {
                self.use_state(st, &buf)?;
                self.state_pad.drop_buffer();
                continue;
            }
            if s.nseconds() <= v.nseconds() + half {
                self.use_state(st, &buf)?;
                self.state_pad.drop_buffer();
                return Ok(true);
            }
            return Ok(false);
        }
    }

    fn use_state(&self, st: &mut State, buf: &gst::Buffer) -> Result<(), gst::FlowError> {
        let map = buf.map_readable().map_err(|_| gst::FlowError::Error)?;
        let rec = match common::parse_state_buffer(map.as_slice()) {
            Ok(r) => r,
            Err(why) => {
                let summary = common::summarize_buffer(map.as_slice());
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Decode,
                    ("State buffer is not a valid face state line: {}", why),
                    ["{}", summary]
                );
                return Err(gst::FlowError::Error);
            }
        };
        let state = match rec.state(&st.names) {
            Ok(s) => s,
            Err(e) => {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Format,
                    (
                        "The states do not fit rig {}: {}",
                        st.preview.rig().name(),
                        e
                    ),
                    ["set the rig property to the rig the model was trained on"]
                );
                return Err(gst::FlowError::Error);
            }
        };
        if let (Some(a), Some(b)) = (st.last_state_pts, buf.pts())
            && b > a
        {
            let dt = (b - a).nseconds() as f64 * 1e-9;
            st.interval = Some(st.interval.map_or(dt, |i| 0.9 * i + 0.1 * dt));
        }
        st.last_state_pts = buf.pts();
        st.last = Some((rec, state));
        Ok(())
    }
}

impl AggregatorImpl for FaceOverlay {
    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let s = lock(&self.settings).clone();
        *lock(&self.state) = Some(self.prepare(&s)?);
        self.parent_start()
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        *lock(&self.state) = None;
        self.parent_stop()
    }

    fn sink_event(&self, pad: &gst_base::AggregatorPad, event: gst::Event) -> bool {
        if pad == &self.video_pad
            && let gst::EventView::Caps(c) = event.view()
        {
            let caps = c.caps();
            let info = match gst_video::VideoInfo::from_caps(caps) {
                Ok(i) => i,
                Err(_) => {
                    gst::element_imp_error!(
                        self,
                        gst::CoreError::Negotiation,
                        ("Unusable video caps {}", caps)
                    );
                    return false;
                }
            };
            let mut guard = lock(&self.state);
            if let Some(st) = guard.as_mut() {
                let (w, h) = st.preview.size();
                if (info.width() as usize, info.height() as usize) != (w, h) {
                    let cams = st.preview.cameras().name.clone();
                    drop(guard);
                    gst::element_imp_error!(
                        self,
                        gst::StreamError::Format,
                        (
                            "Video frames are {}×{}, but camera rig {} stacks {}×{}",
                            info.width(),
                            info.height(),
                            cams,
                            w,
                            h
                        ),
                        ["set cameras (or model) to the camera rig of the stacked views"]
                    );
                    return false;
                }
                st.video = Some(info);
            }
            drop(guard);
            self.obj().src_pad().mark_reconfigure();
        }
        self.parent_sink_event(pad, event)
    }

    fn update_src_caps(&self, downstream: &gst::Caps) -> Result<gst::Caps, gst::FlowError> {
        let Some(video) = lock(&self.state).as_ref().and_then(|s| s.video.clone()) else {
            return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
        };
        let caps = gst_video::VideoCapsBuilder::new()
            .format_list(FORMATS)
            .width(video.width() as i32)
            .height(video.height() as i32)
            .framerate(video.fps())
            .pixel_aspect_ratio(gst::Fraction::new(1, 1))
            .build();
        let res = caps.intersect_with_mode(downstream, gst::CapsIntersectMode::First);
        if res.is_empty() {
            gst::element_imp_error!(
                self,
                gst::CoreError::Negotiation,
                ("Downstream takes none of BGRx, RGBx, BGRA, RGBA at the views' size: put videoconvert after faceoverlay"),
                ["downstream accepts {downstream}"]
            );
            return Err(gst::FlowError::NotNegotiated);
        }
        Ok(res)
    }

    fn negotiated_src_caps(&self, caps: &gst::Caps) -> Result<(), gst::LoggableError> {
        let info = gst_video::VideoInfo::from_caps(caps)
            .map_err(|_| gst::loggable_error!(CAT, "Unusable output caps {caps}"))?;
        if let Some(st) = lock(&self.state).as_mut() {
            st.out = Some(info);
        }
        self.parent_negotiated_src_caps(caps)
    }

    fn aggregate(&self, timeout: bool) -> Result<gst::FlowSuccess, gst::FlowError> {
        let Some(video) = self.video_pad.peek_buffer() else {
            if self.video_pad.is_eos() {
                return Err(gst::FlowError::Eos);
            }
            return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
        };
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            return Err(gst::FlowError::Flushing);
        };
        let (Some(vinfo), Some(oinfo)) = (st.video.clone(), st.out.clone()) else {
            return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
        };
        let half = video.duration().map_or(8_000_000, |d| d.nseconds() / 2);
        let found = self.take_states(st, video.pts(), half)?;
        if !found && !timeout && !self.state_pad.is_eos() && !self.state_pad.has_buffer() {
            // The state of this frame may still come (the tracker is behind the camera).
            return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
        }
        let hud = match &st.last {
            Some((rec, _)) => Hud {
                frame: Some(rec.frame),
                timecode: rec.timecode.map(|t| t.to_string()),
                confidence: Some(rec.confidence),
                tracking: Some(rec.tracking),
                fps: st.interval.map(|i| (1.0 / i) as f32),
            },
            None => Hud::default(),
        };
        let order = match oinfo.format() {
            gst_video::VideoFormat::Rgbx | gst_video::VideoFormat::Rgba => PixelOrder::Rgbx,
            _ => PixelOrder::Bgrx,
        };
        let mut out = gst::Buffer::with_size(oinfo.size()).map_err(|_| gst::FlowError::Error)?;
        {
            let inframe = gst_video::VideoFrameRef::from_buffer_ref_readable(&video, &vinfo)
                .map_err(|_| gst::FlowError::Error)?;
            let o = out.get_mut().ok_or(gst::FlowError::Error)?;
            let mut outframe = gst_video::VideoFrameRef::from_buffer_ref_writable(o, &oinfo)
                .map_err(|_| gst::FlowError::Error)?;
            let in_stride = inframe.plane_stride()[0] as usize;
            let out_stride = outframe.plane_stride()[0] as usize;
            let src = inframe.plane_data(0).map_err(|_| gst::FlowError::Error)?;
            let dst = outframe
                .plane_data_mut(0)
                .map_err(|_| gst::FlowError::Error)?;
            let state = st.last.as_ref().map(|(_, s)| s);
            if let Err(e) = st
                .preview
                .draw(src, in_stride, state, &hud, order, dst, out_stride)
            {
                drop(guard);
                gst::element_imp_error!(self, gst::StreamError::Failed, ("{}", e));
                return Err(gst::FlowError::Error);
            }
        }
        drop(guard);
        {
            let o = out.get_mut().ok_or(gst::FlowError::Error)?;
            o.set_pts(video.pts());
            o.set_duration(video.duration());
            o.set_offset(video.offset());
        }
        self.video_pad.drop_buffer();
        self.obj().finish_buffer(out)
    }
}
