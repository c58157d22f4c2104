//! `facefilter` implementation: an in-place BaseTransform around [`TemporalFilter`].

use std::sync::{LazyLock, Mutex};

use ferncap_core::filter::{FilterSettings, OneEuro, TemporalFilter};
use ferncap_core::state::StateRecord;
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::subclass::prelude::*;

use super::Method;
use crate::common::{self, STATE_CAPS, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "facefilter",
        gst::DebugColorFlags::empty(),
        Some("ferncap temporal face state filter"),
    )
});

/// σt = 30 frames already averages ⌈3σt⌉ = 90 frames (3 s at 30 fps).
const MAX_SIGMA_T: f32 = 30.0;
const MAX_SIGMA_V: f32 = 10.0;
const DEFAULT_METHOD: Method = Method::Adaptive;
const MAX_CUTOFF: f32 = 1000.0;
/// The smallest pose-filter gain: below it the pose would take seconds to settle.
const MIN_GAIN: f32 = 0.01;
const MAX_BETA: f32 = 10_000.0;

/// The One Euro properties: (name, nick, blurb, default, maximum, which parameter).
#[derive(Clone, Copy)]
enum EuroParam {
    Cutoff,
    Beta,
}

const EURO_PROPERTIES: [(&str, &str, &str, EuroParam, usize); 6] = [
    (
        "weights-cutoff",
        "Weights cutoff (Hz)",
        "method=adaptive or one-euro: cutoff frequency of each blend weight when it holds still; lower \
         smooths more and lags more",
        EuroParam::Cutoff,
        0,
    ),
    (
        "weights-beta",
        "Weights speed coefficient",
        "method=adaptive or one-euro: cutoff added per unit of blend-weight speed (Hz per weight/s); \
         higher follows fast expression changes with less lag",
        EuroParam::Beta,
        0,
    ),
    (
        "translation-cutoff",
        "Translation cutoff (Hz)",
        "method=one-euro: cutoff frequency of the head translation when still",
        EuroParam::Cutoff,
        1,
    ),
    (
        "translation-beta",
        "Translation speed coefficient",
        "method=one-euro: cutoff added per mm/s of translation speed (Hz per mm/s)",
        EuroParam::Beta,
        1,
    ),
    (
        "rotation-cutoff",
        "Rotation cutoff (Hz)",
        "method=one-euro: cutoff frequency of the head rotation when still",
        EuroParam::Cutoff,
        2,
    ),
    (
        "rotation-beta",
        "Rotation speed coefficient",
        "method=one-euro: cutoff added per rad/s of rotation speed (Hz per rad/s)",
        EuroParam::Beta,
        2,
    ),
];
/// A take file given to facefilter is read strictly by default: a bad line is an error.
const DEFAULT_SKIP_BAD_LINES: bool = false;

#[derive(Debug, Clone, Copy)]
struct Settings {
    method: Method,
    sigma_t: f32,
    sigma_v: f32,
    /// One Euro parameters of the weights, the translation and the rotation.
    euro: [OneEuro; 3],
    /// Adaptive: position gains α of the translation and the rotation.
    translation_gain: f32,
    rotation_gain: f32,
    /// Adaptive: the pose filter models acceleration (α-β-γ) or only velocity (α-β).
    pose_acceleration: bool,
    /// Adaptive: position gain α of the pose filter's second stage (1: one stage).
    pose_second_gain: f32,
    skip_bad_lines: bool,
}

impl Default for Settings {
    fn default() -> Self {
        let d = FilterSettings::default();
        Settings {
            method: DEFAULT_METHOD,
            sigma_t: d.sigma_t,
            sigma_v: d.sigma_v,
            euro: [d.weights, d.translation, d.rotation],
            translation_gain: d.translation_gain,
            rotation_gain: d.rotation_gain,
            pose_acceleration: d.acceleration,
            pose_second_gain: d.pose_second_gain,
            skip_bad_lines: DEFAULT_SKIP_BAD_LINES,
        }
    }
}

impl Settings {
    fn filter_settings(self) -> FilterSettings {
        FilterSettings {
            method: self.method.into(),
            sigma_t: self.sigma_t,
            sigma_v: self.sigma_v,
            weights: self.euro[0],
            translation: self.euro[1],
            rotation: self.euro[2],
            translation_gain: self.translation_gain,
            rotation_gain: self.rotation_gain,
            acceleration: self.pose_acceleration,
            pose_second_gain: self.pose_second_gain,
            ..FilterSettings::default()
        }
    }
}

/// The filter and what its history belongs to.
struct State {
    filter: TemporalFilter,
    /// PTS of the previous frame, for the One Euro filter's time step.
    last_pts: Option<gst::ClockTime>,
    /// Blendshape names of the frames in the history, in record order.
    names: Vec<String>,
    /// Frames pushed since the last reset.
    history: u64,
}

impl State {
    fn new(settings: FilterSettings) -> Self {
        State {
            filter: TemporalFilter::new(settings),
            last_pts: None,
            names: Vec::new(),
            history: 0,
        }
    }
}

#[derive(Default)]
pub struct FaceFilter {
    settings: Mutex<Settings>,
    state: Mutex<Option<State>>,
    /// The frame rate of the sink caps (`framerate`, as fernregress sets it), when given.
    fps: Mutex<Option<f64>>,
    bad_lines: common::BadLines,
}

#[glib::object_subclass]
impl ObjectSubclass for FaceFilter {
    const NAME: &'static str = "GstFerncapFaceFilter";
    type Type = super::FaceFilter;
    type ParentType = gst_base::BaseTransform;
}

impl ObjectImpl for FaceFilter {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            let d = Settings::default();
            let mut props = vec![
                glib::ParamSpecEnum::builder_with_default("method", DEFAULT_METHOD)
                    .nick("Filter method")
                    .blurb(
                        "adaptive: One Euro on the blend weights and an alpha-beta-gamma filter \
                         on the head pose, which follows a moving head without trailing; \
                         one-euro: adaptive low-pass on weights and pose that smooths jitter \
                         when still and follows fast changes; gaussian: the paper's causal \
                         half-Gaussian and bilateral filter (sigma-t, sigma-v); off: no \
                         filtering. A change restarts the filter",
                    )
                    .mutable_playing()
                    .build(),
                glib::ParamSpecFloat::builder("sigma-t")
                    .nick("Temporal sigma (frames)")
                    .blurb(
                        "method=gaussian: standard deviation in frames of the causal \
                         half-Gaussian over past frames (the last ceil(3 sigma-t) are used), \
                         for the head pose and, with sigma-v, the blend weights; the paper's \
                         3.5. 0 turns the filter off. A change restarts the filter",
                    )
                    .minimum(0.0)
                    .maximum(MAX_SIGMA_T)
                    .default_value(d.sigma_t)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecFloat::builder("sigma-v")
                    .nick("Weight range sigma")
                    .blurb(
                        "method=gaussian: range standard deviation of the bilateral filter on \
                         each blend weight: past values that differ from the current one by \
                         much more than this are ignored, so jitter is smoothed while real \
                         expression changes pass within a frame; the paper's 0.05. A change \
                         restarts the filter",
                    )
                    .minimum(0.0)
                    .maximum(MAX_SIGMA_V)
                    .default_value(d.sigma_v)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecFloat::builder("translation-gain")
                    .nick("Translation gain")
                    .blurb(
                        "method=adaptive: position gain alpha of the pose filter on the head \
                         translation, per frame (its velocity and acceleration gains follow \
                         from it, see pose-acceleration); lower smooths more, 1 passes the \
                         translation unfiltered. A change restarts the filter",
                    )
                    .minimum(MIN_GAIN)
                    .maximum(1.0)
                    .default_value(d.translation_gain)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecFloat::builder("rotation-gain")
                    .nick("Rotation gain")
                    .blurb(
                        "method=adaptive: position gain alpha of the pose filter on the head \
                         rotation, per frame; lower smooths more, 1 passes the rotation \
                         unfiltered. A change restarts the filter",
                    )
                    .minimum(MIN_GAIN)
                    .maximum(1.0)
                    .default_value(d.rotation_gain)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecBoolean::builder("pose-acceleration")
                    .nick("Pose acceleration")
                    .blurb(
                        "method=adaptive: the pose filter models the head's acceleration (an \
                         alpha-beta-gamma filter, which follows a smooth change of speed \
                         without lag); false: constant velocity (alpha-beta, velocity gain \
                         alpha^2/(2-alpha)), which trails every change of speed. A change \
                         restarts the filter",
                    )
                    .default_value(d.pose_acceleration)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecFloat::builder("pose-second-gain")
                    .nick("Pose second-stage gain")
                    .blurb(
                        "method=adaptive: position gain alpha of the pose filter's second \
                         stage, the same filter with its own state run on the first stage's \
                         output (translation and rotation alike). Two stages follow a moving \
                         head with less lag than one at the same smoothing; 1: one stage. A \
                         change restarts the filter",
                    )
                    .minimum(MIN_GAIN)
                    .maximum(1.0)
                    .default_value(d.pose_second_gain)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecBoolean::builder("skip-bad-lines")
                    .nick("Skip bad lines")
                    .blurb(
                        "Drop a buffer that is not a valid state line (counted in bad-lines, \
                         with a warning at most once a second) instead of failing, for a live \
                         feed where one malformed line must not stop the stream. Off by \
                         default: a take file is read strictly",
                    )
                    .default_value(DEFAULT_SKIP_BAD_LINES)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecUInt64::builder("bad-lines")
                    .nick("Bad lines skipped")
                    .blurb(
                        "Number of buffers that were not valid state lines and were dropped \
                         (skip-bad-lines=true) since the element started",
                    )
                    .read_only()
                    .build(),
            ];
            for (name, nick, blurb, which, group) in EURO_PROPERTIES {
                let (default, min, max) = match which {
                    EuroParam::Cutoff => (d.euro[group].min_cutoff_hz, 0.001, MAX_CUTOFF),
                    EuroParam::Beta => (d.euro[group].beta, 0.0, MAX_BETA),
                };
                props.push(
                    glib::ParamSpecFloat::builder(name)
                        .nick(nick)
                        .blurb(blurb)
                        .minimum(min)
                        .maximum(max)
                        .default_value(default)
                        .mutable_playing()
                        .build(),
                );
            }
            props
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut settings = lock(&self.settings);
        match pspec.name() {
            "method" => {
                settings.method = value.get().expect("type checked upstream");
                gst::info!(CAT, imp = self, "method: {:?}", settings.method);
            }
            "sigma-t" => {
                settings.sigma_t = value.get().expect("type checked upstream");
                gst::info!(CAT, imp = self, "sigma-t: {} frames", settings.sigma_t);
            }
            "sigma-v" => {
                settings.sigma_v = value.get().expect("type checked upstream");
                gst::info!(CAT, imp = self, "sigma-v: {}", settings.sigma_v);
            }
            "translation-gain" => {
                settings.translation_gain = value.get().expect("type checked upstream");
                gst::info!(
                    CAT,
                    imp = self,
                    "translation-gain: {}",
                    settings.translation_gain
                );
            }
            "rotation-gain" => {
                settings.rotation_gain = value.get().expect("type checked upstream");
                gst::info!(CAT, imp = self, "rotation-gain: {}", settings.rotation_gain);
            }
            "pose-acceleration" => {
                settings.pose_acceleration = value.get().expect("type checked upstream");
                gst::info!(
                    CAT,
                    imp = self,
                    "pose-acceleration: {}",
                    settings.pose_acceleration
                );
            }
            "pose-second-gain" => {
                settings.pose_second_gain = value.get().expect("type checked upstream");
                gst::info!(
                    CAT,
                    imp = self,
                    "pose-second-gain: {}",
                    settings.pose_second_gain
                );
            }
            "skip-bad-lines" => {
                settings.skip_bad_lines = value.get().unwrap_or(DEFAULT_SKIP_BAD_LINES);
                gst::info!(
                    CAT,
                    imp = self,
                    "skip-bad-lines: {}",
                    settings.skip_bad_lines
                );
            }
            name => match EURO_PROPERTIES.iter().find(|p| p.0 == name) {
                Some(&(_, _, _, which, group)) => {
                    let v: f32 = value.get().expect("type checked upstream");
                    match which {
                        EuroParam::Cutoff => settings.euro[group].min_cutoff_hz = v,
                        EuroParam::Beta => settings.euro[group].beta = v,
                    }
                    gst::info!(CAT, imp = self, "{name}: {v}");
                }
                None => gst::warning!(CAT, imp = self, "no writable property {name:?}"),
            },
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        let settings = lock(&self.settings);
        match pspec.name() {
            "method" => settings.method.to_value(),
            "sigma-t" => settings.sigma_t.to_value(),
            "sigma-v" => settings.sigma_v.to_value(),
            "translation-gain" => settings.translation_gain.to_value(),
            "rotation-gain" => settings.rotation_gain.to_value(),
            "pose-acceleration" => settings.pose_acceleration.to_value(),
            "pose-second-gain" => settings.pose_second_gain.to_value(),
            "skip-bad-lines" => settings.skip_bad_lines.to_value(),
            "bad-lines" => self.bad_lines.total().to_value(),
            name => match EURO_PROPERTIES.iter().find(|p| p.0 == name) {
                Some(&(_, _, _, EuroParam::Cutoff, group)) => {
                    settings.euro[group].min_cutoff_hz.to_value()
                }
                Some(&(_, _, _, EuroParam::Beta, group)) => settings.euro[group].beta.to_value(),
                None => {
                    gst::warning!(CAT, imp = self, "no readable property {name:?}");
                    pspec.default_value().clone()
                }
            },
        }
    }
}

impl GstObjectImpl for FaceFilter {}

impl ElementImpl for FaceFilter {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap face state filter",
                "Filter/Analyzer",
                "Smooths the tracked face state over time without adding latency: by default \
                 an adaptive One Euro low-pass per blend weight and on the head pose (jitter \
                 is smoothed when still, fast changes pass without trailing), or the paper's \
                 causal half-Gaussian and bilateral filter. Restarts after a loss of \
                 tracking, a flush or a discontinuity",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let caps = gst::Caps::builder(STATE_CAPS).build();
            let mut templates = Vec::new();
            for (name, dir) in [
                ("sink", gst::PadDirection::Sink),
                ("src", gst::PadDirection::Src),
            ] {
                match gst::PadTemplate::new(name, dir, gst::PadPresence::Always, &caps) {
                    Ok(t) => templates.push(t),
                    Err(e) => gst::error!(CAT, "cannot create the {name} pad template: {e}"),
                }
            }
            templates
        });
        PAD_TEMPLATES.as_ref()
    }
}

impl FaceFilter {
    /// Counts a dropped bad line and warns about it when due.
    fn skip_bad_line(&self, why: &str, pts: Option<gst::ClockTime>, summary: &str) {
        gst::debug!(
            CAT,
            imp = self,
            "dropping a bad line (PTS {}): {why}",
            pts.display()
        );
        if let Some((since, total)) = self.bad_lines.skip() {
            gst::element_imp_warning!(
                self,
                gst::StreamError::Decode,
                (
                    "Dropped {} buffer(s) that were not valid face state lines ({} in all): {}",
                    since,
                    total,
                    why
                ),
                ["last at PTS {}, {}", pts.display(), summary]
            );
        }
    }

    fn reset(&self, why: &str) {
        if let Some(st) = lock(&self.state).as_mut() {
            gst::debug!(
                CAT,
                imp = self,
                "{why}: restarting after {} frames",
                st.history
            );
            st.filter.reset();
            st.history = 0;
        }
    }
}

impl BaseTransformImpl for FaceFilter {
    const MODE: gst_base::subclass::BaseTransformMode =
        gst_base::subclass::BaseTransformMode::AlwaysInPlace;
    const PASSTHROUGH_ON_SAME_CAPS: bool = false;
    const TRANSFORM_IP_ON_PASSTHROUGH: bool = false;

    fn start(&self) -> Result<(), gst::ErrorMessage> {
        *lock(&self.state) = None;
        self.bad_lines.reset();
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        *lock(&self.state) = None;
        Ok(())
    }

    fn sink_event(&self, event: gst::Event) -> bool {
        match event.view() {
            gst::EventView::FlushStop(_) => self.reset("flush"),
            gst::EventView::Caps(c) => {
                let fps = c
                    .caps()
                    .structure(0)
                    .and_then(|s| s.get::<gst::Fraction>("framerate").ok())
                    .filter(|f| f.numer() > 0 && f.denom() > 0)
                    .map(|f| f.numer() as f64 / f.denom() as f64);
                *lock(&self.fps) = fps;
            }
            _ => {}
        }
        self.parent_sink_event(event)
    }

    fn transform_ip(&self, buf: &mut gst::BufferRef) -> Result<gst::FlowSuccess, gst::FlowError> {
        if buf.size() == 0 && buf.flags().contains(gst::BufferFlags::GAP) {
            gst::trace!(CAT, imp = self, "passing an empty gap buffer");
            return Ok(gst::FlowSuccess::Ok);
        }
        let rec = {
            let map = buf.map_readable().map_err(|_| {
                gst::element_imp_error!(self, gst::CoreError::Failed, ("Failed to map buffer"));
                gst::FlowError::Error
            })?;
            match common::parse_state_buffer(map.as_slice()) {
                Ok(r) => r,
                Err(why) => {
                    let summary = common::summarize_buffer(map.as_slice());
                    let pts = buf.pts();
                    drop(map);
                    if lock(&self.settings).skip_bad_lines {
                        self.skip_bad_line(&why, pts, &summary);
                        return Ok(gst_base::BASE_TRANSFORM_FLOW_DROPPED);
                    }
                    gst::element_imp_error!(
                        self,
                        gst::StreamError::Decode,
                        ("Buffer is not a valid face state line: {}", why),
                        [
                            "buffer with PTS {}, {}; set skip-bad-lines=true to drop such \
                             buffers from a live feed",
                            pts.display(),
                            summary
                        ]
                    );
                    return Err(gst::FlowError::Error);
                }
            }
        };
        let settings = lock(&self.settings).filter_settings();
        let discont = buf.flags().contains(gst::BufferFlags::DISCONT);

        let line = {
            let mut guard = lock(&self.state);
            let st = guard.get_or_insert_with(|| State::new(settings));
            if st.filter.settings() != settings {
                gst::debug!(CAT, imp = self, "new settings {settings:?}: restarting");
                st.filter = TemporalFilter::new(settings);
                st.history = 0;
            }
            let same_names = rec.weights.len() == st.names.len()
                && rec.weights.iter().zip(&st.names).all(|((n, _), m)| n == m);
            let why = if !rec.tracking {
                Some("tracking lost")
            } else if discont {
                Some("discontinuity")
            } else if !same_names {
                Some("blendshape names changed")
            } else {
                None
            };
            if let Some(why) = why {
                if st.history > 0 {
                    gst::debug!(
                        CAT,
                        imp = self,
                        "frame {}: {why}: restarting after {} frames",
                        rec.frame,
                        st.history
                    );
                }
                st.filter.reset();
                st.history = 0;
            }
            if !same_names {
                st.names = rec.names();
            }
            let pts = buf.pts();
            let dt = match (pts, st.last_pts) {
                (Some(now), Some(before)) if now > before && st.history > 0 => {
                    let secs = (now - before).nseconds() as f64 * 1e-9;
                    // whole frames at the stream's rate, so a recording whose container
                    // rounded the timestamps filters exactly like the live stream
                    Some(match *lock(&self.fps) {
                        Some(fps) => (secs * fps).round().max(1.0) / fps,
                        None => secs,
                    } as f32)
                }
                _ => None,
            };
            st.last_pts = pts;
            let filtered = st.filter.push_after(&rec.state_in_record_order(), dt);
            st.history += 1;
            let mut out = StateRecord::new(
                rec.frame,
                rec.pts_ns,
                &st.names,
                filtered,
                rec.confidence,
                rec.tracking,
            );
            out.timecode = rec.timecode;
            out.to_line()
        };
        buf.replace_all_memory(gst::Memory::from_mut_slice(line.into_bytes()));
        Ok(gst::FlowSuccess::Ok)
    }
}
