//! `fernregress` implementation: the model, the tracker in the sink pad's chain function, and
//! the bounded, leaky hand-over to the source pad's streaming thread.
//!
//! Threads and locks:
//!
//! * the upstream streaming thread runs `sink_chain` and the serialized sink events; it alone
//!   takes the `stream` lock (the tracker, the negotiated video info) for a whole frame;
//! * the source pad task ([`Handoff::src_loop`]) pops items from the hand-over queue and
//!   pushes them downstream;
//! * the application thread sets properties, reads the statistics (atomics) and emits
//!   `reset` (an atomic flag read by the next frame, so the signal never waits for tracking).
//!
//! The queue, its flushing and the task are in [`super::handoff`].

use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, LazyLock, Mutex};
use std::time::{Duration, Instant};

use ferncap_core::align::range_fraction;
use ferncap_core::regress::{Model, model_file};
use ferncap_core::state::{FaceState, StateRecord};
use ferncap_core::track::{TrackResult, TrackSettings, Tracker};
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_video::prelude::*;

use super::Leaky;
use super::handoff::Handoff;
use crate::common::{self, lock};
use crate::timecode::{self as tc, Stamper, TakeTimecodes};

pub(super) static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "fernregress",
        gst::DebugColorFlags::empty(),
        Some("ferncap real-time fern regression tracker"),
    )
});

/// le = lT = 5 with two passes per regression, the second from the second stage (the paper's:
/// 10, one pass).
// The tracking defaults are core's ([`TrackSettings::DEFAULT`]), written nowhere else
// (tests/defaults.rs checks them).
const DEFAULT_SEEDS: u32 = TrackSettings::DEFAULT.le as u32;
const MAX_SEEDS: u32 = 1000;
const DEFAULT_MIN_CONFIDENCE: f32 = TrackSettings::DEFAULT.min_confidence;
/// 5 ms: above the tracker's own time per frame (the README's tracking figures).
const DEFAULT_PROCESSING_LATENCY: u64 = 5_000_000;
const DEFAULT_LEAKY: Leaky = Leaky::Auto;
const DEFAULT_NOISE_FLOOR: bool = TrackSettings::DEFAULT.noise_floor;
const DEFAULT_NOISE_FLOOR_SCALE: f32 = TrackSettings::DEFAULT.noise_floor_scale;
const DEFAULT_CLOSED_EYES: bool = TrackSettings::DEFAULT.closed_eyes;
const DEFAULT_PARTIAL_OCCLUSION: bool = TrackSettings::DEFAULT.partial_occlusion;
const DEFAULT_POSE_FROM_EXPRESSION_SEEDS: bool = TrackSettings::DEFAULT.pose_from_expression_seeds;
const DEFAULT_QUEUE_SIZE: u32 = 2;
const MAX_QUEUE_SIZE: u32 = 64;
/// 0/1: the clock timecode runs at the stream's frame rate.
const DEFAULT_TIMECODE_RATE: gst::Fraction = gst::Fraction::from_integer(0);
const DEFAULT_TIMECODE_START: &str = "00:00:00:00";
/// Element message posted when the tracked pose has sat at the edge of the trained range
/// (`range_fraction` ≥ `RANGE_EDGE`) for `RANGE_EDGE_TIME`: the head is probably not where
/// the regressor was trained to expect it, and `ferncap align` should be run again. Posted
/// once per episode; an episode ends when the pose is back below `RANGE_EDGE_CLEAR`.
pub const RANGE_EDGE_MSG: &str = "fernregress-range-edge";
const RANGE_EDGE: f32 = 0.9;
const RANGE_EDGE_CLEAR: f32 = 0.75;
const RANGE_EDGE_TIME: Duration = Duration::from_secs(1);

#[derive(Debug, Clone)]
struct Settings {
    model: Option<PathBuf>,
    cameras: Option<PathBuf>,
    expression_seeds: u32,
    transform_seeds: u32,
    min_confidence: f32,
    processing_latency: u64,
    leaky: Leaky,
    queue_size: u32,
    undistorted: bool,
    noise_floor: bool,
    noise_floor_scale: f32,
    closed_eyes: bool,
    partial_occlusion: bool,
    pose_from_expression_seeds: bool,
    timecode_rate: gst::Fraction,
    timecode_start: String,
    timecode_take: Option<PathBuf>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            model: None,
            cameras: None,
            expression_seeds: DEFAULT_SEEDS,
            transform_seeds: DEFAULT_SEEDS,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            processing_latency: DEFAULT_PROCESSING_LATENCY,
            leaky: DEFAULT_LEAKY,
            queue_size: DEFAULT_QUEUE_SIZE,
            undistorted: false,
            noise_floor: DEFAULT_NOISE_FLOOR,
            noise_floor_scale: DEFAULT_NOISE_FLOOR_SCALE,
            closed_eyes: DEFAULT_CLOSED_EYES,
            partial_occlusion: DEFAULT_PARTIAL_OCCLUSION,
            pose_from_expression_seeds: DEFAULT_POSE_FROM_EXPRESSION_SEEDS,
            timecode_rate: DEFAULT_TIMECODE_RATE,
            timecode_start: DEFAULT_TIMECODE_START.to_string(),
            timecode_take: None,
        }
    }
}

impl Settings {
    fn track_settings(&self) -> TrackSettings {
        TrackSettings {
            le: self.expression_seeds as usize,
            lt: self.transform_seeds as usize,
            min_confidence: self.min_confidence,
            undistorted_input: self.undistorted,
            noise_floor: self.noise_floor,
            noise_floor_scale: self.noise_floor_scale,
            closed_eyes: self.closed_eyes,
            partial_occlusion: self.partial_occlusion,
            pose_from_expression_seeds: self.pose_from_expression_seeds,
            ..TrackSettings::default()
        }
    }
}

/// Everything that exists between `start()` and `stop()`.
struct Stream {
    path: PathBuf,
    model: Arc<Model>,
    tracker: Tracker,
    /// The negotiated input; `None` until the first valid caps.
    info: Option<gst_video::VideoInfo>,
    /// Tightly packed rows, used only when the input's stride is wider than a view.
    scratch: Vec<u8>,
    /// Frames tracked so far: the `frame` field of the next record.
    frame: u64,
    /// The last caps refused: a sticky caps event is retried with every later event or
    /// buffer, and its error is posted once.
    refused: Option<gst::Caps>,
    /// Labels each state with its timecode (meta or clock).
    timecode: Stamper,
    /// The model's camera-rig depth axis (for where a pose sits in the trained range).
    depth_axis: glam::Vec3,
    /// The current range-edge episode: when it began (PTS, else arrival) and whether its
    /// message was posted.
    edge: Option<(EdgeClock, bool)>,
}

/// When a range-edge episode began: the buffer's PTS, or the wall clock without one.
#[derive(Clone, Copy, Debug)]
enum EdgeClock {
    Pts(gst::ClockTime),
    Wall(Instant),
}

impl EdgeClock {
    fn now(pts: Option<gst::ClockTime>) -> Self {
        pts.map_or_else(|| EdgeClock::Wall(Instant::now()), EdgeClock::Pts)
    }

    /// Time since `self`, measured like `now`.
    fn since(&self, now: &EdgeClock) -> Duration {
        match (self, now) {
            (EdgeClock::Pts(a), EdgeClock::Pts(b)) => {
                Duration::from_nanos(b.nseconds().saturating_sub(a.nseconds()))
            }
            (EdgeClock::Wall(a), _) => a.elapsed(),
            (EdgeClock::Pts(_), EdgeClock::Wall(_)) => Duration::ZERO,
        }
    }
}

pub struct FernRegress {
    sinkpad: gst::Pad,
    srcpad: gst::Pad,
    settings: Mutex<Settings>,
    stream: Mutex<Option<Stream>>,
    handoff: Handoff,
    reset_pending: AtomicBool,
    /// Upstream is live (from the last latency query): with `consumers_latest_only`, decides
    /// `leaky=auto`.
    live: AtomicBool,
    /// Every consumer downstream asked for the newest state only
    /// ([`common::LATEST_ONLY_QUERY`], checked at each caps event).
    consumers_latest_only: AtomicBool,
    frames: AtomicU64,
    lost: AtomicU64,
    dropped: AtomicU64,
    track_ns: AtomicU64,
}

#[glib::object_subclass]
impl ObjectSubclass for FernRegress {
    const NAME: &'static str = "GstFerncapFernRegress";
    type Type = super::FernRegress;
    type ParentType = gst::Element;

    fn with_class(klass: &Self::Class) -> Self {
        let sinkpad = match klass.pad_template("sink") {
            Some(t) => gst::Pad::builder_from_template(&t),
            None => gst::Pad::builder(gst::PadDirection::Sink).name("sink"),
        }
        .chain_function(|pad, parent, buffer| {
            FernRegress::catch_panic_pad_function(
                parent,
                || Err(gst::FlowError::Error),
                |imp| imp.sink_chain(pad, buffer),
            )
        })
        .event_function(|pad, parent, event| {
            FernRegress::catch_panic_pad_function(
                parent,
                || false,
                |imp| imp.sink_event(pad, event),
            )
        })
        .query_function(|pad, parent, query| {
            FernRegress::catch_panic_pad_function(
                parent,
                || false,
                |imp| imp.sink_query(pad, query),
            )
        })
        .activatemode_function(|pad, parent, mode, active| {
            FernRegress::catch_panic_pad_function(
                parent,
                || Err(gst::loggable_error!(CAT, "panic activating the sink pad")),
                |imp| imp.sink_activatemode(pad, mode, active),
            )
        })
        .build();

        let srcpad = match klass.pad_template("src") {
            Some(t) => gst::Pad::builder_from_template(&t),
            None => gst::Pad::builder(gst::PadDirection::Src).name("src"),
        }
        .query_function(|pad, parent, query| {
            FernRegress::catch_panic_pad_function(parent, || false, |imp| imp.src_query(pad, query))
        })
        .activatemode_function(|pad, parent, mode, active| {
            FernRegress::catch_panic_pad_function(
                parent,
                || Err(gst::loggable_error!(CAT, "panic activating the source pad")),
                |imp| imp.src_activatemode(pad, mode, active),
            )
        })
        .build();

        FernRegress {
            sinkpad,
            srcpad,
            settings: Mutex::new(Settings::default()),
            stream: Mutex::new(None),
            handoff: Handoff::default(),
            reset_pending: AtomicBool::new(false),
            live: AtomicBool::new(false),
            consumers_latest_only: AtomicBool::new(false),
            frames: AtomicU64::new(0),
            lost: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            track_ns: AtomicU64::new(0),
        }
    }
}

impl ObjectImpl for FernRegress {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("model")
                    .nick("Model file")
                    .blurb(
                        "Path of the actor's regressor model (.ferns, written by ferntrain or \
                         `ferncap train`); required. Loaded when the element starts: a missing, \
                         foreign or corrupt file fails the start. The model fixes the camera \
                         rig (the cameras property can replace its cameras, not their number \
                         or sizes): frames must hold its views, stacked top to bottom in \
                         camera order, each at its view size",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("cameras")
                    .nick("Camera rig")
                    .blurb(
                        "A camera-rig JSON to track with instead of the cameras the model was \
                         trained on: the rig `ferncap align --refine-cameras` writes for a \
                         helmet whose cameras moved after training (no retraining). It must \
                         have the model's views, in order, at their view sizes; presets are \
                         refused. Empty (default): the model's own cameras",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("undistorted")
                    .nick("Undistorted input")
                    .blurb(
                        "The frames were undistorted upstream (by the undistort element): sample \
                         them through the cameras' pinhole models instead of the lens distortion \
                         the model was trained with. Leave false for raw camera or rigrender \
                         frames",
                    )
                    .default_value(false)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("noise-floor")
                    .nick("Noise floor")
                    .blurb(
                        "Gate every blend weight by the noise floor the model measured for it \
                         on held-out renders: a reading within the noise streams 0, one of twice \
                         the floor or more streams unchanged, with a smooth knee between, so \
                         shapes the actor does not make stay at rest on the avatar. False \
                         streams the raw weights",
                    )
                    .default_value(DEFAULT_NOISE_FLOOR)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecFloat::builder("noise-floor-scale")
                    .nick("Noise floor scale")
                    .blurb(
                        "With noise-floor, the gate's floor as a multiple of the floor the model \
                         measured for each blend weight on static held-out renders (1.35 by \
                         default: tracked frame after frame, and under a new light, the weights \
                         read more noise than there). Higher streams fewer weights the actor did \
                         not make and reads small real ones as 0 more often",
                    )
                    .minimum(0.0)
                    .maximum(10.0)
                    .default_value(DEFAULT_NOISE_FLOOR_SCALE)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("closed-eyes")
                    .nick("Closed eyes")
                    .blurb(
                        "Under a closed eyelid (eyeBlink from 0.6, fully from 0.9), stream no \
                         eyeWide and hold the eye's eyeLook* weights where they were while the \
                         eye was open: the cameras see neither behind a closed lid (ARKit \
                         names). False streams the weights as regressed",
                    )
                    .default_value(DEFAULT_CLOSED_EYES)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("partial-occlusion")
                    .nick("Partial occlusion")
                    .blurb(
                        "When one camera's view fits the expected face poorly while the others \
                         fit well, score that view over its visible part: the regions that fit \
                         worst (at most half its points) are left out while the rest then fits as \
                         well as a clean view, and the score is lowered by the share left out. A \
                         hand over one cheek lowers the confidence (to about 0.6) instead of \
                         losing tracking; a covered or misplaced camera, or another camera rig, \
                         is still lost. False scores every view whole",
                    )
                    .default_value(DEFAULT_PARTIAL_OCCLUSION)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("pose-from-expression-seeds")
                    .nick("Pose from expression seeds")
                    .blurb(
                        "Take the rig transform from the expression seeds, which start at the \
                         previous solution's pose: after the first cascade pass every \
                         transform seed (started at a training pose up to the shake range \
                         away) takes their mean pose, keeping its weights, and the results \
                         are fused over every regression (about half the rotation error). A \
                         frame without a previous solution, or after a lost frame, fuses as \
                         the paper does, so that the transform seeds can bring back a pose \
                         that drifted while the face was gone. False: the paper's fusion",
                    )
                    .default_value(DEFAULT_POSE_FROM_EXPRESSION_SEEDS)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("expression-seeds")
                    .nick("Expression seeds (le)")
                    .blurb(
                        "Regressions started each frame from the training expressions nearest \
                         the previous solution (the paper's le = 10); more is steadier and \
                         slower. A change applies from the next frame and restarts tracking \
                         from neutral",
                    )
                    .maximum(MAX_SEEDS)
                    .default_value(DEFAULT_SEEDS)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecUInt::builder("transform-seeds")
                    .nick("Transform seeds (lT)")
                    .blurb(
                        "Regressions started each frame from the training head poses nearest \
                         the previous solution (the paper's lT = 10); more is steadier and \
                         slower. A change applies from the next frame and restarts tracking \
                         from neutral",
                    )
                    .maximum(MAX_SEEDS)
                    .default_value(DEFAULT_SEEDS)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecFloat::builder("min-confidence")
                    .nick("Minimum confidence")
                    .blurb(
                        "Tracking is lost on a frame whose confidence is below this: the \
                         frame is reported with tracking=false (its state still seeds the \
                         next frame while in the trained range; 15 lost frames in a row, or \
                         a state out of range, restart from neutral at identity); \
                         tracking=true comes back after 3 good frames in a row. Confidence is \
                         the least of the regressions' agreement (exp(-spread / 3 mm)), the \
                         appearance check (each view's correlation with the expected face, \
                         relit for the stage light, 0 at 0.75 to 1 at 0.9) and 0 while a view \
                         repeats its pixels (a stalled camera)",
                    )
                    .minimum(0.0)
                    .maximum(1.0)
                    .default_value(DEFAULT_MIN_CONFIDENCE)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecUInt64::builder("processing-latency")
                    .nick("Processing latency")
                    .blurb(
                        "Per-frame processing budget in nanoseconds, added to upstream's \
                         latency in LATENCY queries so that synchronised sinks allow for the \
                         tracking time; keep it above mean-ms on this machine (the tracker \
                         takes about 2 ms per frame on a workstation)",
                    )
                    .default_value(DEFAULT_PROCESSING_LATENCY)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("leaky", DEFAULT_LEAKY)
                    .nick("Leaky")
                    .blurb(
                        "What to do when queue-size states wait for a slow downstream: \
                         drop-oldest drops the oldest undelivered state (counted in dropped) \
                         so that the cameras are never stalled; block makes upstream wait, so \
                         every frame is delivered; auto drops only when upstream is live and \
                         every consumer asks for the newest state only (oscsink does), and \
                         blocks otherwise (a take file, an appsink, retracking a file)",
                    )
                    .mutable_playing()
                    .build(),
                glib::ParamSpecUInt::builder("queue-size")
                    .nick("Queue size")
                    .blurb(
                        "Most states waiting for downstream, tracked but not yet delivered; a \
                         small queue keeps the delay behind a slow consumer short",
                    )
                    .minimum(1)
                    .maximum(MAX_QUEUE_SIZE)
                    .default_value(DEFAULT_QUEUE_SIZE)
                    .mutable_playing()
                    .build(),
                gst::ParamSpecFraction::builder("timecode-rate")
                    .nick("Timecode rate")
                    .blurb(
                        "Frame rate of the SMPTE timecode given to frames that carry no \
                         GstVideoTimeCodeMeta (timecode = timecode-start + running time × \
                         rate); 0/1 takes the stream's frame rate (30 fps when it has none)",
                    )
                    .minimum(gst::Fraction::new(0, 1))
                    .maximum(gst::Fraction::new(1000, 1))
                    .default_value(DEFAULT_TIMECODE_RATE)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("timecode-start")
                    .nick("Timecode start")
                    .blurb(
                        "SMPTE timecode of running time 0 for frames without a \
                         GstVideoTimeCodeMeta, HH:MM:SS:FF (HH:MM:SS;FF: drop frame, at \
                         29.97 or 59.94 fps); a frame's own timecode meta always wins",
                    )
                    .default_value(Some(DEFAULT_TIMECODE_START))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("timecode-take")
                    .nick("Timecode take")
                    .blurb(
                        "A take (JSON lines with pts_ns and timecode) whose states label the \
                         frames of the same timestamp, for frames without a \
                         GstVideoTimeCodeMeta: a recording's live take, so that retracking \
                         the recording keeps the camera's timecode (Matroska does not store \
                         the meta); empty: timecode-start and the clock",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt64::builder("frames")
                    .nick("Frames tracked")
                    .blurb("Number of frames tracked since the element started")
                    .read_only()
                    .build(),
                glib::ParamSpecUInt64::builder("lost")
                    .nick("Frames lost")
                    .blurb(
                        "Number of frames since the element started on which tracking was \
                         lost (reported with tracking=false; the next frame re-initialises)",
                    )
                    .read_only()
                    .build(),
                glib::ParamSpecUInt64::builder("dropped")
                    .nick("States dropped")
                    .blurb(
                        "Number of tracked states dropped since the element started because \
                         downstream was too slow to take them (leaky=drop-oldest, or auto with \
                         a live upstream)",
                    )
                    .read_only()
                    .build(),
                glib::ParamSpecDouble::builder("mean-ms")
                    .nick("Mean tracking time")
                    .blurb(
                        "Mean tracking time per frame since the element started, in \
                         milliseconds (image pyramid and all regressions); use it to size \
                         processing-latency",
                    )
                    .minimum(0.0)
                    .read_only()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn signals() -> &'static [glib::subclass::Signal] {
        static SIGNALS: LazyLock<Vec<glib::subclass::Signal>> = LazyLock::new(|| {
            vec![
                // Action signal: `g_signal_emit_by_name (fernregress, "reset")`.
                glib::subclass::Signal::builder("reset")
                    .action()
                    .class_handler(|args| {
                        match args.first().map(|v| v.get::<super::FernRegress>()) {
                            Some(Ok(el)) => el.imp().request_reset(),
                            _ => gst::warning!(CAT, "reset emitted without an element"),
                        }
                        None
                    })
                    .build(),
            ]
        });
        SIGNALS.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut settings = lock(&self.settings);
        // The values are type-checked by GObject before they reach here.
        match pspec.name() {
            "model" => {
                settings.model = common::path_from_value(value);
                gst::info!(CAT, imp = self, "model: {:?}", settings.model);
            }
            "noise-floor" => {
                settings.noise_floor = value.get().unwrap_or(DEFAULT_NOISE_FLOOR);
                gst::info!(CAT, imp = self, "noise-floor: {}", settings.noise_floor);
            }
            "noise-floor-scale" => {
                settings.noise_floor_scale = value.get().unwrap_or(DEFAULT_NOISE_FLOOR_SCALE);
                gst::info!(
                    CAT,
                    imp = self,
                    "noise-floor-scale: {}",
                    settings.noise_floor_scale
                );
            }
            "closed-eyes" => {
                settings.closed_eyes = value.get().unwrap_or(DEFAULT_CLOSED_EYES);
                gst::info!(CAT, imp = self, "closed-eyes: {}", settings.closed_eyes);
            }
            "partial-occlusion" => {
                settings.partial_occlusion = value.get().unwrap_or(DEFAULT_PARTIAL_OCCLUSION);
                gst::info!(
                    CAT,
                    imp = self,
                    "partial-occlusion: {}",
                    settings.partial_occlusion
                );
            }
            "pose-from-expression-seeds" => {
                settings.pose_from_expression_seeds =
                    value.get().unwrap_or(DEFAULT_POSE_FROM_EXPRESSION_SEEDS);
                gst::info!(
                    CAT,
                    imp = self,
                    "pose-from-expression-seeds: {}",
                    settings.pose_from_expression_seeds
                );
            }
            "cameras" => {
                settings.cameras = common::path_from_value(value);
                gst::info!(CAT, imp = self, "cameras: {:?}", settings.cameras);
            }
            "undistorted" => {
                settings.undistorted = value.get().unwrap_or(false);
                gst::info!(CAT, imp = self, "undistorted: {}", settings.undistorted);
            }
            "expression-seeds" => {
                settings.expression_seeds = value.get().unwrap_or(DEFAULT_SEEDS);
                gst::info!(CAT, imp = self, "le: {}", settings.expression_seeds);
            }
            "transform-seeds" => {
                settings.transform_seeds = value.get().unwrap_or(DEFAULT_SEEDS);
                gst::info!(CAT, imp = self, "lT: {}", settings.transform_seeds);
            }
            "min-confidence" => {
                settings.min_confidence = value.get().unwrap_or(DEFAULT_MIN_CONFIDENCE);
                gst::info!(
                    CAT,
                    imp = self,
                    "min-confidence: {}",
                    settings.min_confidence
                );
            }
            "processing-latency" => {
                let old = settings.processing_latency;
                settings.processing_latency = value.get().unwrap_or(DEFAULT_PROCESSING_LATENCY);
                let changed = old != settings.processing_latency;
                gst::info!(
                    CAT,
                    imp = self,
                    "processing-latency: {} ns",
                    settings.processing_latency
                );
                drop(settings);
                if changed {
                    // Lets a running pipeline recompute its latency.
                    let obj = self.obj();
                    let _ = obj.post_message(gst::message::Latency::builder().src(&*obj).build());
                }
            }
            "leaky" => {
                settings.leaky = value.get().unwrap_or(DEFAULT_LEAKY);
                gst::info!(CAT, imp = self, "leaky: {:?}", settings.leaky);
            }
            "timecode-rate" => {
                settings.timecode_rate = value.get().expect("type checked upstream");
            }
            "timecode-start" => {
                settings.timecode_start = value
                    .get::<Option<String>>()
                    .expect("type checked upstream")
                    .unwrap_or_else(|| DEFAULT_TIMECODE_START.to_string());
            }
            "timecode-take" => {
                settings.timecode_take = common::path_from_value(value);
            }
            "queue-size" => {
                settings.queue_size = value.get().unwrap_or(DEFAULT_QUEUE_SIZE);
                gst::info!(CAT, imp = self, "queue-size: {}", settings.queue_size);
            }
            other => {
                gst::warning!(CAT, imp = self, "no writable property {other:?}");
            }
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        match pspec.name() {
            "frames" => return self.frames.load(Ordering::Relaxed).to_value(),
            "lost" => return self.lost.load(Ordering::Relaxed).to_value(),
            "dropped" => return self.dropped.load(Ordering::Relaxed).to_value(),
            "mean-ms" => return self.mean_ms().to_value(),
            _ => {}
        }
        let settings = lock(&self.settings);
        match pspec.name() {
            "model" => common::path_to_value(settings.model.as_deref()),
            "cameras" => common::path_to_value(settings.cameras.as_deref()),
            "undistorted" => settings.undistorted.to_value(),
            "noise-floor" => settings.noise_floor.to_value(),
            "noise-floor-scale" => settings.noise_floor_scale.to_value(),
            "closed-eyes" => settings.closed_eyes.to_value(),
            "partial-occlusion" => settings.partial_occlusion.to_value(),
            "pose-from-expression-seeds" => settings.pose_from_expression_seeds.to_value(),
            "expression-seeds" => settings.expression_seeds.to_value(),
            "transform-seeds" => settings.transform_seeds.to_value(),
            "min-confidence" => settings.min_confidence.to_value(),
            "processing-latency" => settings.processing_latency.to_value(),
            "leaky" => settings.leaky.to_value(),
            "queue-size" => settings.queue_size.to_value(),
            "timecode-rate" => settings.timecode_rate.to_value(),
            "timecode-start" => settings.timecode_start.to_value(),
            "timecode-take" => common::path_to_value(settings.timecode_take.as_deref()),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        for pad in [&self.sinkpad, &self.srcpad] {
            if let Err(e) = obj.add_pad(pad) {
                gst::error!(CAT, imp = self, "cannot add pad {}: {e}", pad.name());
            }
        }
    }
}

impl GstObjectImpl for FernRegress {}

impl ElementImpl for FernRegress {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap fern regression tracker",
                "Filter/Analyzer/Video",
                "Tracks the actor's face in stacked multi-view GRAY8 camera frames with the \
                 actor's multi-view fern regressor (model property) and outputs one face state \
                 per frame (blend weights by name, head pose, confidence, tracking flag) as \
                 application/x-ferncap-state JSON lines. A slow downstream never stalls the \
                 cameras (see leaky); the reset action signal restarts tracking from neutral",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let sink = common::gray8_caps();
            let src = gst::Caps::builder(common::STATE_CAPS).build();
            let mut templates = Vec::new();
            for (name, dir, caps) in [
                ("sink", gst::PadDirection::Sink, sink),
                ("src", gst::PadDirection::Src, src),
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

    fn change_state(
        &self,
        transition: gst::StateChange,
    ) -> Result<gst::StateChangeSuccess, gst::StateChangeError> {
        gst::trace!(CAT, imp = self, "changing state: {transition:?}");
        if transition == gst::StateChange::ReadyToPaused
            && let Err(e) = self.start()
        {
            self.post_error_message(e);
            return Err(gst::StateChangeError);
        }
        let ret = self.parent_change_state(transition)?;
        if transition == gst::StateChange::PausedToReady {
            self.stop();
        }
        Ok(ret)
    }
}

/// The element error for a model that cannot be loaded: names the file and the reason.
fn load_error(path: &Path, e: ferncap_core::Error) -> gst::ErrorMessage {
    match e {
        ferncap_core::Error::Io { source, .. } if source.kind() == io::ErrorKind::NotFound => {
            gst::error_msg!(
                gst::ResourceError::NotFound,
                ("Model file {} not found: {}", path.display(), source)
            )
        }
        ferncap_core::Error::Io { source, .. } => gst::error_msg!(
            gst::ResourceError::OpenRead,
            ("Cannot read model file {}: {}", path.display(), source)
        ),
        // "is corrupt (checksum mismatch)", "is not a ferncap model file …", …
        ferncap_core::Error::Model { msg, .. } => gst::error_msg!(
            gst::ResourceError::OpenRead,
            ("Model file {} {}", path.display(), msg)
        ),
        other => gst::error_msg!(
            gst::ResourceError::OpenRead,
            ("Cannot load model file {}: {}", path.display(), other)
        ),
    }
}

/// `n` views of `w`×`h`, for messages.
fn expectation(n: usize, w: u32, h: u32) -> String {
    let plural = if n == 1 { "" } else { "s" };
    format!(
        "{n} view{plural} of {w}×{h}, stacked as {w}×{}",
        h as usize * n
    )
}

impl FernRegress {
    fn mean_ms(&self) -> f64 {
        let n = self.frames.load(Ordering::Relaxed);
        if n == 0 {
            0.0
        } else {
            self.track_ns.load(Ordering::Relaxed) as f64 / n as f64 / 1e6
        }
    }

    fn request_reset(&self) {
        gst::info!(CAT, imp = self, "reset: the next frame starts from neutral");
        self.reset_pending.store(true, Ordering::Release);
    }

    /// Loads the model and sets up the tracker (READY → PAUSED).
    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let Some(path) = settings.model.clone() else {
            return Err(gst::error_msg!(
                gst::ResourceError::NotFound,
                ("No model file: set the model property to the actor's .ferns file"),
                ["fernregress needs a regressor trained for this actor and camera rig"]
            ));
        };
        let t0 = Instant::now();
        let mut model = model_file::load(&path).map_err(|e| load_error(&path, e))?;
        if let Some(c) = &settings.cameras {
            model.cameras = replacement_cameras(c, &model)?;
            gst::info!(
                CAT,
                imp = self,
                "tracking with the cameras of {} instead of the model's",
                c.display()
            );
        }
        let model = Arc::new(model);
        let tracker = Tracker::new(model.clone(), settings.track_settings()).map_err(|e| {
            gst::error_msg!(
                gst::ResourceError::Settings,
                ("Cannot track with model {}: {}", path.display(), e)
            )
        })?;
        let rate = match settings.timecode_rate {
            r if r.numer() == 0 => None,
            r => Some(
                ferncap_core::timecode::Rate::new(r.numer() as u32, r.denom() as u32).map_err(
                    |e| gst::error_msg!(gst::ResourceError::Settings, ("timecode-rate: {}", e)),
                )?,
            ),
        };
        let mut timecode = Stamper::new(&settings.timecode_start, rate).map_err(|e| {
            gst::error_msg!(gst::ResourceError::Settings, ("timecode-start: {}", e))
        })?;
        if let Some(take) = &settings.timecode_take {
            let t = TakeTimecodes::load(take).map_err(|e| {
                gst::error_msg!(
                    gst::ResourceError::OpenRead,
                    (
                        "timecode-take: cannot read the timecodes of {}: {}",
                        take.display(),
                        e
                    )
                )
            })?;
            gst::info!(
                CAT,
                imp = self,
                "timecodes of {} states from {}",
                t.len(),
                take.display()
            );
            timecode.set_take(t);
        }
        let (w, h) = model.cameras.view_size();
        gst::info!(
            CAT,
            imp = self,
            "loaded {} in {:.0} ms: rig {:?}, {} blendshapes, cameras {:?} ({}), {} regressions per frame",
            path.display(),
            t0.elapsed().as_secs_f64() * 1e3,
            model.rig_name,
            model.blendshapes.len(),
            model.cameras.name,
            expectation(model.views(), w, h),
            tracker.regressions()
        );
        self.frames.store(0, Ordering::Relaxed);
        self.lost.store(0, Ordering::Relaxed);
        self.dropped.store(0, Ordering::Relaxed);
        self.track_ns.store(0, Ordering::Relaxed);
        self.reset_pending.store(false, Ordering::Relaxed);
        self.live.store(false, Ordering::Relaxed);
        self.consumers_latest_only.store(false, Ordering::Relaxed);
        self.handoff.reset_drop_reports();
        *lock(&self.stream) = Some(Stream {
            path,
            tracker,
            info: None,
            scratch: Vec::new(),
            frame: 0,
            refused: None,
            timecode,
            depth_axis: model.cameras.depth_axis(),
            edge: None,
            model,
        });
        Ok(())
    }

    fn stop(&self) {
        if let Some(st) = lock(&self.stream).take() {
            gst::info!(
                CAT,
                imp = self,
                "stopped after {} frames ({} lost, {} states dropped), {:.2} ms per frame, model {}",
                self.frames.load(Ordering::Relaxed),
                self.lost.load(Ordering::Relaxed),
                self.dropped.load(Ordering::Relaxed),
                self.mean_ms(),
                st.path.display()
            );
        }
    }

    /// Whether a full queue drops its oldest state rather than waiting.
    fn leaks(&self) -> bool {
        match lock(&self.settings).leaky {
            Leaky::Auto => {
                self.live.load(Ordering::Relaxed)
                    && self.consumers_latest_only.load(Ordering::Relaxed)
            }
            Leaky::DropOldest => true,
            Leaky::Block => false,
        }
    }

    /// Asks upstream whether it is live, for `leaky=auto`.
    fn query_upstream_live(&self) {
        let mut q = gst::query::Latency::new();
        if self.sinkpad.peer_query(&mut q) {
            let (live, _, _) = q.result();
            if self.live.swap(live, Ordering::Relaxed) != live {
                gst::debug!(CAT, imp = self, "upstream is live: {live}");
            }
        }
    }

    // ---- sink pad -------------------------------------------------------------------------

    fn sink_activatemode(
        &self,
        _pad: &gst::Pad,
        mode: gst::PadMode,
        active: bool,
    ) -> Result<(), gst::LoggableError> {
        if mode != gst::PadMode::Push {
            return Err(gst::loggable_error!(
                CAT,
                "fernregress's sink pad works in push mode only"
            ));
        }
        if !active {
            // Wakes a chain function waiting for room (leaky=block).
            self.handoff.set_flushing(true);
        }
        Ok(())
    }

    fn sink_chain(
        &self,
        _pad: &gst::Pad,
        buffer: gst::Buffer,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        self.handoff.status()?;
        if buffer.flags().contains(gst::BufferFlags::GAP) && buffer.size() == 0 {
            // No frame: tell downstream there is no state for this time.
            if let Some(pts) = buffer.pts() {
                let gap = gst::event::Gap::builder(pts)
                    .duration(buffer.duration())
                    .build();
                self.enqueue_event(gap);
            }
            return Ok(gst::FlowSuccess::Ok);
        }
        let out = self.track(&buffer)?;
        self.enqueue_buffer(out)
    }

    /// Tracks one stacked frame into a state buffer: the tracker brought up to the settings
    /// ([`Self::update_tracker`]), the frame's pixels ([`map_frame`], [`pack_pixels`]), the
    /// regressions ([`Self::run_tracker`]), the state's record ([`Self::state_record`]) and
    /// its buffer ([`state_buffer`]). Errors are posted once the stream lock is released.
    fn track(&self, buffer: &gst::Buffer) -> Result<gst::Buffer, gst::FlowError> {
        let wanted = lock(&self.settings).track_settings();
        let reset = self.reset_pending.swap(false, Ordering::AcqRel);
        let mut guard = lock(&self.stream);
        let fail = |guard, (msg, flow): FrameError| {
            drop(guard);
            self.post_error_message(msg);
            Err(flow)
        };
        let Some(st) = guard.as_mut() else {
            let msg = gst::error_msg!(gst::CoreError::Failed, ("Not started"));
            return fail(guard, (msg, gst::FlowError::Error));
        };
        let Some(info) = st.info.as_ref() else {
            let msg = gst::error_msg!(
                gst::CoreError::Negotiation,
                ("Received a frame before its caps")
            );
            return fail(guard, (msg, gst::FlowError::NotNegotiated));
        };
        if let Err(e) = self.update_tracker(&mut st.tracker, &st.model, st.frame, wanted, reset) {
            return fail(guard, e);
        }
        let frame = match map_frame(info, buffer) {
            Ok(f) => f,
            Err(e) => return fail(guard, e),
        };
        let (vw, vh) = st.model.cameras.view_size();
        let (row, rows) = (vw as usize, vh as usize * st.model.views());
        let tracked =
            pack_pixels(&frame, row, rows, &mut st.scratch, &st.path).and_then(|pixels| {
                self.run_tracker(
                    &mut st.tracker,
                    st.model.blendshapes.len(),
                    st.frame,
                    pixels,
                )
            });
        drop(frame);
        let (res, elapsed) = match tracked {
            Ok(t) => t,
            Err(e) => return fail(guard, e),
        };
        let frame_no = st.frame;
        st.frame += 1;
        let (record, take_miss) = self.state_record(st, buffer, &res, frame_no);
        let edge = Self::range_edge(st, &res.state, res.tracking, buffer.pts(), frame_no);
        drop(guard);
        if let Some(msg) = take_miss {
            gst::element_imp_warning!(self, gst::StreamError::Format, ("{}", msg));
        }
        if let Some(msg) = edge {
            gst::info!(CAT, imp = self, "{msg}");
            let obj = self.obj();
            let _ = obj.post_message(gst::message::Element::builder(msg).src(&*obj).build());
        }
        self.count_frame(&res, elapsed, frame_no);
        Ok(state_buffer(buffer, &record, frame_no))
    }

    /// Makes the tracker follow changed settings (a new tracker, starting from neutral) and
    /// a pending reset.
    fn update_tracker(
        &self,
        tracker: &mut Tracker,
        model: &Arc<Model>,
        frame_no: u64,
        wanted: TrackSettings,
        reset: bool,
    ) -> Result<(), FrameError> {
        if tracker.settings() != wanted {
            match Tracker::new(model.clone(), wanted) {
                Ok(t) => {
                    gst::info!(
                        CAT,
                        imp = self,
                        "tracking settings changed: {} regressions per frame, from neutral",
                        t.regressions()
                    );
                    *tracker = t;
                }
                Err(e) => {
                    let msg = gst::error_msg!(
                        gst::ResourceError::Settings,
                        ("Invalid tracking settings: {}", e)
                    );
                    return Err((msg, gst::FlowError::Error));
                }
            }
        }
        if reset {
            gst::debug!(CAT, imp = self, "frame {frame_no}: starting from neutral");
            tracker.reset();
        }
        Ok(())
    }

    /// Runs the regressions on the packed pixels; a diverged result (not finite) is reported
    /// as neutral with tracking lost, and the tracker starts again from neutral.
    fn run_tracker(
        &self,
        tracker: &mut Tracker,
        blendshapes: usize,
        frame_no: u64,
        pixels: &[u8],
    ) -> Result<(TrackResult, Duration), FrameError> {
        let t0 = Instant::now();
        // The element owns its copy: the tracker overwrites its result on the next frame.
        let result = tracker.track_frame(pixels).cloned();
        let elapsed = t0.elapsed();
        let mut res = result.map_err(|e| {
            let msg = gst::error_msg!(gst::StreamError::Format, ("Cannot track the frame: {}", e));
            (msg, gst::FlowError::Error)
        })?;
        let finite = res.confidence.is_finite()
            && res.state.weights.iter().all(|v| v.is_finite())
            && res.state.rotation.is_finite()
            && res.state.translation.is_finite();
        if !finite {
            gst::warning!(
                CAT,
                imp = self,
                "frame {}: the regressions diverged; reporting neutral, tracking lost",
                frame_no
            );
            tracker.reset();
            res.state = FaceState::neutral(blendshapes);
            res.confidence = 0.0;
            res.tracking = false;
        }
        Ok((res, elapsed))
    }

    /// The state's record, labelled with its timecode (the buffer's meta, else the clock or
    /// the timecode take), and the warning to post when the take has no state near the frame.
    fn state_record(
        &self,
        st: &mut Stream,
        buffer: &gst::Buffer,
        res: &TrackResult,
        frame_no: u64,
    ) -> (StateRecord, Option<String>) {
        let mut take_miss = None;
        let timecode = match tc::from_meta(buffer) {
            Some(Ok(t)) => Some(t),
            Some(Err(e)) => {
                if !st.timecode.meta_warned {
                    st.timecode.meta_warned = true;
                    gst::warning!(
                        CAT,
                        imp = self,
                        "unusable timecode meta ({e}): using the clock"
                    );
                }
                st.timecode.fallback_timecode(buffer.pts()).0
            }
            None => {
                let (t, miss) = st.timecode.fallback_timecode(buffer.pts());
                if miss && st.timecode.take_misses == 1 {
                    take_miss = Some(format!(
                        "Frame {} (at {}) has no state of the timecode take within half a \
                         frame: it is labelled {} from the nearest state, counted on at its \
                         rate (was the take recorded with this recording?)",
                        frame_no,
                        buffer.pts().display(),
                        t.map(|t| t.to_string()).unwrap_or_default()
                    ));
                }
                t
            }
        };
        let mut record = StateRecord::new(
            frame_no,
            buffer.pts().map(|t| t.nseconds()),
            &st.model.blendshapes,
            &res.state,
            res.confidence,
            res.tracking,
        );
        record.timecode = timecode;
        (record, take_miss)
    }

    /// Counts a tracked frame in the statistics and the debug log.
    fn count_frame(&self, res: &TrackResult, elapsed: Duration, frame_no: u64) {
        self.frames.fetch_add(1, Ordering::Relaxed);
        self.track_ns.fetch_add(
            u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX),
            Ordering::Relaxed,
        );
        if !res.tracking {
            self.lost.fetch_add(1, Ordering::Relaxed);
            gst::debug!(
                CAT,
                imp = self,
                "frame {frame_no}: tracking lost (confidence {:.3})",
                res.confidence
            );
        }
        gst::trace!(
            CAT,
            imp = self,
            "frame {frame_no}: {:.2} ms, confidence {:.3}",
            elapsed.as_secs_f64() * 1e3,
            res.confidence
        );
    }

    /// Follows how long the pose has sat at the edge of the trained range; the
    /// `fernregress-range-edge` structure to post when an episode passes `RANGE_EDGE_TIME`.
    fn range_edge(
        st: &mut Stream,
        state: &FaceState,
        tracking: bool,
        pts: Option<gst::ClockTime>,
        frame: u64,
    ) -> Option<gst::Structure> {
        let fraction = if tracking {
            range_fraction(&state.pose(), &st.model.shake, st.depth_axis)
        } else {
            0.0
        };
        if fraction < RANGE_EDGE_CLEAR || !tracking {
            st.edge = None;
            return None;
        }
        if st.edge.is_none() && fraction < RANGE_EDGE {
            return None;
        }
        let now = EdgeClock::now(pts);
        let (since, posted) = st.edge.get_or_insert((now, false));
        let held = since.since(&now);
        if fraction < RANGE_EDGE || *posted || held < RANGE_EDGE_TIME {
            return None;
        }
        *posted = true;
        let (rx, ry, rz) = state.rotation.to_euler(glam::EulerRot::XYZ);
        let t = state.translation;
        Some(
            gst::Structure::builder(RANGE_EDGE_MSG)
                .field("frame", frame)
                .field("fraction", f64::from(fraction))
                .field("seconds", held.as_secs_f64())
                .field(
                    "rotation-deg",
                    gst::Array::new([rx, ry, rz].map(|a| f64::from(a.to_degrees()))),
                )
                .field(
                    "translation-mm",
                    gst::Array::new([t.x, t.y, t.z].map(f64::from)),
                )
                .field(
                    "advice",
                    "the tracked head pose has sat at the edge of the trained range: run \
                     `ferncap align` on neutral frames and retrain on the aligned camera rig",
                )
                .build(),
        )
    }

    /// Hands a state to the source pad task, dropping the oldest waiting state or waiting for
    /// room when the queue is full.
    /// Queues a state for the source pad task ([`Handoff::push_buffer`]), reporting drops.
    fn enqueue_buffer(&self, buffer: gst::Buffer) -> Result<gst::FlowSuccess, gst::FlowError> {
        let leaks = self.leaks();
        let size = lock(&self.settings).queue_size.max(1) as usize;
        let report = self
            .handoff
            .push_buffer(buffer, size, leaks, &self.dropped)?;
        if let Some(r) = report {
            gst::warning!(
                CAT,
                imp = self,
                "downstream is too slow: dropped {} states ({} in all)",
                r.since,
                r.total
            );
            if r.post_warning {
                gst::element_imp_warning!(
                    self,
                    gst::CoreError::TooLazy,
                    ("Downstream is slower than the cameras: dropping the oldest face states"),
                    [
                        "The tracker keeps up with upstream and delivers the newest states; \
                         drops are counted in the dropped property and not posted again. Set \
                         leaky=block to deliver every state and slow upstream down instead."
                    ]
                );
            }
        }
        Ok(gst::FlowSuccess::Ok)
    }

    /// Queues a serialized event behind the states before it.
    fn enqueue_event(&self, event: gst::Event) -> bool {
        self.handoff.push_event(event, self.obj().upcast_ref())
    }

    fn sink_event(&self, pad: &gst::Pad, event: gst::Event) -> bool {
        gst::log!(CAT, obj = pad, "event {:?}", event.type_());
        match event.view() {
            gst::EventView::FlushStart(_) => {
                self.handoff.set_flushing(true);
                let ret = self.srcpad.push_event(event);
                if let Err(e) = self.srcpad.pause_task() {
                    gst::warning!(CAT, imp = self, "cannot pause the task: {e}");
                }
                ret
            }
            gst::EventView::FlushStop(_) => {
                let ret = self.srcpad.push_event(event);
                self.handoff.set_flushing(false);
                // A new position: the previous solution says nothing about the next frame.
                self.reset_pending.store(true, Ordering::Release);
                if self.srcpad.is_active() && !self.start_task() {
                    return false;
                }
                ret
            }
            gst::EventView::Caps(c) => {
                let caps = c.caps_owned();
                if !self.set_caps(&caps) {
                    return false;
                }
                self.query_upstream_live();
                let latest = common::consumers_want_latest_only(&self.srcpad);
                if self.consumers_latest_only.swap(latest, Ordering::Relaxed) != latest {
                    gst::debug!(
                        CAT,
                        imp = self,
                        "every consumer wants the newest state only: {latest}"
                    );
                }
                // The state stream carries the frames' rate, so a filter downstream can step
                // its time by whole frames (container timestamps are rounded).
                let mut out = gst::Caps::builder(common::STATE_CAPS);
                if let Some(fps) = caps
                    .structure(0)
                    .and_then(|s| s.get::<gst::Fraction>("framerate").ok())
                    .filter(|f| f.numer() > 0 && f.denom() > 0)
                {
                    out = out.field("framerate", fps);
                }
                self.enqueue_event(gst::event::Caps::new(&out.build()))
            }
            gst::EventView::Segment(seg) => {
                if let Some(st) = lock(&self.stream).as_mut() {
                    st.timecode.set_segment(seg.segment());
                }
                self.enqueue_event(event)
            }
            _ if event.is_serialized() => self.enqueue_event(event),
            _ => gst::Pad::event_default(pad, Some(&*self.obj()), event),
        }
    }

    /// Checks the caps against the model; posts an error saying what differs.
    fn set_caps(&self, caps: &gst::Caps) -> bool {
        let info = match gst_video::VideoInfo::from_caps(caps) {
            Ok(i) => i,
            Err(e) => {
                gst::element_imp_error!(
                    self,
                    gst::CoreError::Negotiation,
                    ("Invalid video caps: {}", e),
                    ["caps {}", caps]
                );
                return false;
            }
        };
        let views_field = caps.structure(0).and_then(common::views_from_caps);
        let mut guard = lock(&self.stream);
        let Some(st) = guard.as_mut() else {
            drop(guard);
            gst::element_imp_error!(self, gst::CoreError::Negotiation, ("Caps before start"));
            return false;
        };
        let (vw, vh) = st.model.cameras.view_size();
        let n = st.model.views();
        let ok = info.width() == vw
            && info.height() as usize == vh as usize * n
            && views_field.is_none_or(|v| v as usize == n);
        if !ok && st.refused.as_ref() == Some(caps) {
            gst::debug!(CAT, imp = self, "refusing {} again", caps);
            return false;
        }
        if !ok {
            st.refused = Some(caps.clone());
            let arrived = match views_field {
                Some(v) => format!(
                    "{}×{} frames with {} views ({}={v})",
                    info.width(),
                    info.height(),
                    v,
                    common::VIEWS_FIELD
                ),
                None => format!("{}×{} frames", info.width(), info.height()),
            };
            let path = st.path.display().to_string();
            let cameras = st.model.cameras.name.clone();
            drop(guard);
            gst::element_imp_error!(
                self,
                gst::StreamError::Format,
                (
                    "Stacked frames do not match model {}: it expects {}, got {}",
                    path,
                    expectation(n, vw, vh),
                    arrived
                ),
                [
                    "The model was trained for camera rig {:?}; frames must hold its views \
                     stacked top to bottom in camera order. Caps: {}",
                    cameras,
                    caps
                ]
            );
            return false;
        }
        if let Err(e) = st.timecode.set_stream_rate(info.fps()) {
            drop(guard);
            gst::element_imp_error!(self, gst::ResourceError::Settings, ("{}", e));
            return false;
        }
        gst::debug!(CAT, imp = self, "input {}", caps);
        st.info = Some(info);
        st.refused = None;
        true
    }

    /// Caps for a sink caps query: the model's frame size first (so that upstream negotiates
    /// it where it can), then any GRAY8 size, so that mismatching caps still reach the caps
    /// event and its clear error instead of failing as a bare not-negotiated.
    fn sink_caps(&self, filter: Option<&gst::Caps>) -> gst::Caps {
        let template = self.sinkpad.pad_template_caps();
        let exact = lock(&self.stream).as_ref().map(|st| {
            let (w, h) = st.model.cameras.view_size();
            let height = h as usize * st.model.views();
            gst_video::VideoCapsBuilder::new()
                .format(gst_video::VideoFormat::Gray8)
                .width(i32::try_from(w).unwrap_or(i32::MAX))
                .height(i32::try_from(height).unwrap_or(i32::MAX))
                .build()
        });
        let caps = match exact {
            Some(mut e) => {
                e.make_mut().append(template);
                e
            }
            None => template,
        };
        match filter {
            Some(f) => caps.intersect_with_mode(f, gst::CapsIntersectMode::First),
            None => caps,
        }
    }

    fn sink_query(&self, pad: &gst::Pad, query: &mut gst::QueryRef) -> bool {
        gst::log!(CAT, obj = pad, "query {:?}", query.type_());
        match query.view_mut() {
            gst::QueryViewMut::Caps(q) => {
                let caps = self.sink_caps(q.filter_owned().as_ref());
                q.set_result(&caps);
                true
            }
            gst::QueryViewMut::Allocation(q) => {
                // No pool of ours: upstream allocates. Frames may come with padded strides.
                q.add_allocation_meta::<gst_video::VideoMeta>(None);
                true
            }
            // Nothing upstream gave us is held: each frame is tracked before chain returns.
            gst::QueryViewMut::Drain(_) => true,
            _ => gst::Pad::query_default(pad, Some(&*self.obj()), query),
        }
    }

    // ---- source pad -----------------------------------------------------------------------

    fn src_activatemode(
        &self,
        pad: &gst::Pad,
        mode: gst::PadMode,
        active: bool,
    ) -> Result<(), gst::LoggableError> {
        if mode != gst::PadMode::Push {
            return Err(gst::loggable_error!(
                CAT,
                "fernregress's source pad works in push mode only"
            ));
        }
        if active {
            self.handoff.set_flushing(false);
            if !self.start_task() {
                return Err(gst::loggable_error!(
                    CAT,
                    "cannot start the source pad task"
                ));
            }
        } else {
            self.handoff.set_flushing(true);
            pad.stop_task()
                .map_err(|e| gst::loggable_error!(CAT, "cannot stop the source pad task: {e}"))?;
        }
        Ok(())
    }

    fn start_task(&self) -> bool {
        let element = self.obj().downgrade();
        let pad = self.srcpad.downgrade();
        let res = self.srcpad.start_task(move || match element.upgrade() {
            Some(el) => el.imp().handoff.src_loop(&el.imp().srcpad, el.upcast_ref()),
            None => {
                if let Some(p) = pad.upgrade() {
                    let _ = p.pause_task();
                }
            }
        });
        match res {
            Ok(()) => true,
            Err(e) => {
                gst::error!(CAT, imp = self, "cannot start the source pad task: {e}");
                false
            }
        }
    }

    fn src_query(&self, pad: &gst::Pad, query: &mut gst::QueryRef) -> bool {
        gst::log!(CAT, obj = pad, "query {:?}", query.type_());
        match query.view_mut() {
            gst::QueryViewMut::Latency(q) => {
                let mut upstream = gst::query::Latency::new();
                if !self.sinkpad.peer_query(&mut upstream) {
                    return false;
                }
                let (live, min, max) = upstream.result();
                self.live.store(live, Ordering::Relaxed);
                let ours = gst::ClockTime::from_nseconds(lock(&self.settings).processing_latency);
                gst::debug!(
                    CAT,
                    imp = self,
                    "latency: upstream {min} (live {live}) + processing {ours}"
                );
                q.set(live, min + ours, max.map(|m| m + ours));
                true
            }
            gst::QueryViewMut::Caps(q) => {
                let template = pad.pad_template_caps();
                let caps = match q.filter() {
                    Some(f) => f.intersect_with_mode(&template, gst::CapsIntersectMode::First),
                    None => template,
                };
                q.set_result(&caps);
                true
            }
            gst::QueryViewMut::AcceptCaps(q) => {
                let ok = q.caps().is_subset(&pad.pad_template_caps());
                q.set_result(ok);
                true
            }
            // The states are produced by our task: downstream cannot pull them.
            gst::QueryViewMut::Scheduling(q) => {
                q.add_scheduling_modes([gst::PadMode::Push]);
                true
            }
            _ => gst::Pad::query_default(pad, Some(&*self.obj()), query),
        }
    }
}

/// The state buffer of `record`: one JSON line, with the frame's timing, offsets,
/// discontinuity and truth meta.
fn state_buffer(frame: &gst::Buffer, record: &StateRecord, frame_no: u64) -> gst::Buffer {
    let mut out = gst::Buffer::from_mut_slice(record.to_line().into_bytes());
    {
        let o = out.make_mut();
        o.set_pts(frame.pts());
        o.set_duration(frame.duration());
        o.set_offset(frame_no);
        o.set_offset_end(frame_no + 1);
        if frame.flags().contains(gst::BufferFlags::DISCONT) {
            o.set_flags(gst::BufferFlags::DISCONT);
        }
        common::copy_truth(frame, o);
    }
    out
}

/// Error of a frame: the message to post and the flow result to return.
type FrameError = (gst::ErrorMessage, gst::FlowError);

/// Maps a stacked frame for reading; a buffer smaller than its caps say (without a video
/// meta) or one that cannot be mapped is an error.
fn map_frame<'a>(
    info: &gst_video::VideoInfo,
    buffer: &'a gst::Buffer,
) -> Result<gst_video::VideoFrameRef<&'a gst::BufferRef>, FrameError> {
    if buffer.size() < info.size() && buffer.meta::<gst_video::VideoMeta>().is_none() {
        let (size, want, w, h) = (buffer.size(), info.size(), info.width(), info.height());
        let msg = gst::error_msg!(
            gst::StreamError::Format,
            (
                "Buffer of {} bytes is too small for a {}×{} GRAY8 frame ({} bytes)",
                size,
                w,
                h,
                want
            ),
            [
                "buffer with PTS {}: upstream does not deliver the frames its caps \
                 describe (a parser or blocksize is wrong?)",
                buffer.pts().display()
            ]
        );
        return Err((msg, gst::FlowError::Error));
    }
    gst_video::VideoFrameRef::from_buffer_ref_readable(buffer, info).map_err(|e| {
        let msg = gst::error_msg!(
            gst::StreamError::Format,
            ("Cannot map the frame: {}", e),
            [
                "buffer of {} bytes with PTS {}",
                buffer.size(),
                buffer.pts().display()
            ]
        );
        (msg, gst::FlowError::Error)
    })
}

/// The frame's `rows` rows of `row` pixels, tightly packed: the plane itself, or rows padded
/// by a wider stride (a video meta) repacked once into `scratch`. A plane too small for the
/// model (at `path`) is an error.
fn pack_pixels<'a>(
    frame: &'a gst_video::VideoFrameRef<&gst::BufferRef>,
    row: usize,
    rows: usize,
    scratch: &'a mut Vec<u8>,
    path: &Path,
) -> Result<&'a [u8], FrameError> {
    let stride = usize::try_from(frame.plane_stride()[0]).unwrap_or(0);
    let plane = frame.plane_data(0).unwrap_or(&[]);
    let pixels: &[u8] = if stride == row {
        plane.get(..row * rows).unwrap_or(&[])
    } else if stride > row && plane.len() >= stride * rows.saturating_sub(1) + row {
        scratch.clear();
        for r in 0..rows {
            scratch.extend_from_slice(&plane[r * stride..r * stride + row]);
        }
        scratch
    } else {
        &[]
    };
    if pixels.len() < row * rows {
        let msg = gst::error_msg!(
            gst::StreamError::Format,
            ("Frame too small for model {}", path.display()),
            [
                "plane of {} bytes with stride {}; the model needs {} rows of {} pixels",
                plane.len(),
                stride,
                rows,
                row
            ]
        );
        return Err((msg, gst::FlowError::Error));
    }
    Ok(pixels)
}

/// The camera rig of the `cameras` property, checked against the model it replaces the
/// cameras of: a camera-rig file with the model's number of views and their view sizes.
fn replacement_cameras(
    path: &Path,
    model: &Model,
) -> Result<ferncap_core::camera::CameraRig, gst::ErrorMessage> {
    let spec = path.to_string_lossy();
    let bad = |why: String| {
        gst::error_msg!(
            gst::ResourceError::Settings,
            ("cameras {}: {}", path.display(), why)
        )
    };
    if ferncap_core::camera::PRESETS
        .iter()
        .any(|(n, _)| *n == spec)
    {
        return Err(bad(
            "a preset; give a camera-rig JSON file (leave the property empty for the model's \
             own cameras)"
                .into(),
        ));
    }
    if !path.is_file() {
        return Err(bad("no such file".into()));
    }
    let cams = ferncap_core::camera::CameraRig::load(&spec, glam::Vec3::ZERO)
        .and_then(|c| c.validate().map(|()| c))
        .map_err(|e| bad(e.to_string()))?;
    let size = |r: &ferncap_core::camera::CameraRig| {
        r.cameras
            .iter()
            .map(|c| (c.intrinsics.width, c.intrinsics.height))
            .collect::<Vec<_>>()
    };
    if size(&cams) != size(&model.cameras) {
        let list = |v: Vec<(u32, u32)>| {
            v.iter()
                .map(|(w, h)| format!("{w}×{h}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        return Err(bad(format!(
            "views {}, but the model {:?} has {}",
            list(size(&cams)),
            model.cameras.name,
            list(size(&model.cameras))
        )));
    }
    Ok(cams)
}
