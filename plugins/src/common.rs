//! What the elements share: caps names, the ground-truth meta and state buffers, the
//! `ferncap-rig` event and ferntrain's messages.

use ferncap_core::camera::CameraRig;
use ferncap_core::regress::ShakeRange;
use ferncap_core::state::{MAX_LINE_BYTES, StateRecord};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use gst::glib;
use gst::prelude::*;

/// A file-path string property's value as set: `None` for null or an empty string (GObject
/// has already checked that it is a string).
pub fn path_from_value(value: &glib::Value) -> Option<PathBuf> {
    value
        .get::<Option<String>>()
        .ok()
        .flatten()
        .filter(|s| !s.is_empty())
        .map(PathBuf::from)
}

/// A file-path string property's value to read back: null when unset.
pub fn path_to_value(path: Option<&Path>) -> glib::Value {
    path.map(|p| p.to_string_lossy().into_owned()).to_value()
}

/// Locks a mutex, recovering the data if a panicking thread poisoned it (an element keeps
/// working after a panic elsewhere instead of panicking in turn).
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Caps media type of the face-state stream: one JSON object and a newline per buffer.
pub const STATE_CAPS: &str = "application/x-ferncap-state";

/// Optional caps field on stacked multi-view frames: the number of views stacked top to
/// bottom (`height` is views × view height).
pub const VIEWS_FIELD: &str = "ferncap-views";

/// Template caps of camera views and stacked multi-view frames: GRAY8 of any size and
/// framerate.
pub fn gray8_caps() -> gst::Caps {
    gst_video::VideoCapsBuilder::new()
        .format(gst_video::VideoFormat::Gray8)
        .build()
}

/// Name of the custom meta carrying the true face state of a rendered frame.
pub const TRUTH_META: &str = "FerncapTruthMeta";

/// Field of the truth meta's structure holding the [`StateRecord`] JSON line.
const TRUTH_FIELD: &str = "state";

/// Registers the truth meta (idempotent). Called from `plugin_init`.
pub fn register_truth_meta() {
    if !gst::meta::CustomMeta::is_registered(TRUTH_META) {
        gst::meta::CustomMeta::register(TRUTH_META, &[]);
    }
}

/// Field of the truth meta's structure flagging a held-out validation render (boolean;
/// absent means a training or test frame).
const VALIDATION_FIELD: &str = "validation";
/// Field of the truth meta's structure flagging a training render under a light drawn by
/// the lit design rather than the stage light (boolean; absent means the stage light).
const DRAWN_LIGHT_FIELD: &str = "drawn-light";

/// What a truth meta says of its frame beyond the state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TruthFlags {
    /// A held-out validation render: a trainer measures observability on it instead of
    /// training on it.
    pub validation: bool,
    /// A training render under a drawn light (not the stage light): the appearance check
    /// keeps no template of its own for an expression shown only under drawn lights.
    pub drawn_light: bool,
}

/// Attaches the true state to a buffer.
pub fn set_truth(buffer: &mut gst::BufferRef, record: &StateRecord) -> Result<(), glib::BoolError> {
    set_truth_flagged(buffer, record, TruthFlags::default())
}

/// Attaches the true state to a buffer with `flags` ([`TruthFlags`]).
pub fn set_truth_flagged(
    buffer: &mut gst::BufferRef,
    record: &StateRecord,
    flags: TruthFlags,
) -> Result<(), glib::BoolError> {
    register_truth_meta();
    let mut meta = gst::meta::CustomMeta::add(buffer, TRUTH_META)?;
    let s = meta.mut_structure();
    s.set(TRUTH_FIELD, record.to_line().trim_end());
    if flags.validation {
        s.set(VALIDATION_FIELD, true);
    }
    if flags.drawn_light {
        s.set(DRAWN_LIGHT_FIELD, true);
    }
    Ok(())
}

/// The flags of a buffer's truth meta (all false without one).
pub fn truth_flags(buffer: &gst::BufferRef) -> TruthFlags {
    if !gst::meta::CustomMeta::is_registered(TRUTH_META) {
        return TruthFlags::default();
    }
    let Ok(meta) = gst::meta::CustomMeta::from_buffer(buffer, TRUTH_META) else {
        return TruthFlags::default();
    };
    let flag = |f: &str| meta.structure().get::<bool>(f).unwrap_or(false);
    TruthFlags {
        validation: flag(VALIDATION_FIELD),
        drawn_light: flag(DRAWN_LIGHT_FIELD),
    }
}

/// The true state attached to a buffer: `None` without the meta, `Some(Err)` when the meta
/// is present but unreadable.
pub fn truth(buffer: &gst::BufferRef) -> Option<Result<StateRecord, String>> {
    if !gst::meta::CustomMeta::is_registered(TRUTH_META) {
        return None;
    }
    let meta = gst::meta::CustomMeta::from_buffer(buffer, TRUTH_META).ok()?;
    let line = match meta.structure().get::<String>(TRUTH_FIELD) {
        Ok(l) => l,
        Err(e) => return Some(Err(format!("truth meta has no state: {e}"))),
    };
    Some(StateRecord::from_line(&line).map_err(|e| e.to_string()))
}

/// Copies the truth meta from `src` to `dst`, if `src` has one.
pub fn copy_truth(src: &gst::BufferRef, dst: &mut gst::BufferRef) {
    if let Some(Ok(rec)) = truth(src) {
        let _ = set_truth(dst, &rec);
    }
}

/// Number of views of a stacked frame from its caps: the `ferncap-views` field when present.
pub fn views_from_caps(s: &gst::StructureRef) -> Option<u32> {
    s.get::<i32>(VIEWS_FIELD)
        .ok()
        .and_then(|v| u32::try_from(v).ok())
        .filter(|&v| v > 0)
}

// ---------------------------------------------------------------------------------------------
// The `ferncap-rig` event: what a source of rendered frames tells downstream trainers.
// ---------------------------------------------------------------------------------------------

/// Structure name of the sticky custom downstream event that rigrender sends before its first
/// buffer. It carries what a trainer needs besides the frames: the rig, the camera rig and the
/// shake ranges the frames were sampled with. See [`RigInfo`].
pub const RIG_EVENT: &str = "ferncap-rig";
/// `ferncap-rig` field (string): how the rig is loaded, `default` or a glTF path
/// ([`ferncap_core::rig::Rig::load`]).
pub const RIG_FIELD_RIG: &str = "rig";
/// `ferncap-rig` field (string): the camera rig as camera-rig JSON
/// ([`ferncap_core::camera::CameraRig::to_json`]).
pub const RIG_FIELD_CAMERAS: &str = "cameras";
/// `ferncap-rig` field (array of strings): the rig's blendshape names, in rig order.
pub const RIG_FIELD_BLENDSHAPES: &str = "blendshapes";
/// `ferncap-rig` field (double): rotation shake range, ± degrees.
pub const RIG_FIELD_ROTATION_DEG: &str = "rotation-deg";
/// `ferncap-rig` field (double): lateral translation shake range, ± mm.
pub const RIG_FIELD_LATERAL_MM: &str = "lateral-mm";
/// `ferncap-rig` field (double): depth translation range along the rig's depth axis, ± mm.
pub const RIG_FIELD_DEPTH_MM: &str = "depth-mm";
/// `ferncap-rig` field (string): what is rendered: `design=basic`, `performance=seed=1`,
/// `weights=jawOpen=0.5`…
pub const RIG_FIELD_SOURCE: &str = "source";
/// `ferncap-rig` field (uint64): how many frames the stream will have; 0 when unbounded
/// (weights mode without num-buffers).
pub const RIG_FIELD_FRAMES: &str = "frames";

/// The content of a `ferncap-rig` event.
#[derive(Clone, Debug, PartialEq)]
pub struct RigInfo {
    /// Rig spec: `default` or a glTF path.
    pub rig: String,
    /// Camera-rig JSON.
    pub cameras: String,
    pub blendshapes: Vec<String>,
    pub shake: ShakeRange,
    /// What is rendered (informative).
    pub source: String,
    /// Frames the stream will have, when known.
    pub frames: Option<u64>,
}

impl RigInfo {
    pub fn to_structure(&self) -> gst::Structure {
        gst::Structure::builder(RIG_EVENT)
            .field(RIG_FIELD_RIG, &self.rig)
            .field(RIG_FIELD_CAMERAS, &self.cameras)
            .field(
                RIG_FIELD_BLENDSHAPES,
                gst::Array::new(self.blendshapes.iter().map(|s| s.to_send_value())),
            )
            .field(RIG_FIELD_ROTATION_DEG, f64::from(self.shake.rotation_deg))
            .field(RIG_FIELD_LATERAL_MM, f64::from(self.shake.lateral_mm))
            .field(RIG_FIELD_DEPTH_MM, f64::from(self.shake.depth_mm))
            .field(RIG_FIELD_SOURCE, &self.source)
            .field(RIG_FIELD_FRAMES, self.frames.unwrap_or(0))
            .build()
    }

    /// The sticky custom downstream event carrying this.
    pub fn to_event(&self) -> gst::Event {
        gst::event::CustomDownstreamSticky::new(self.to_structure())
    }

    /// Reads a `ferncap-rig` structure; the error names the missing or mistyped field.
    pub fn from_structure(s: &gst::StructureRef) -> Result<Self, String> {
        if s.name() != RIG_EVENT {
            return Err(format!("structure {:?} is not {RIG_EVENT:?}", s.name()));
        }
        let field = |name: &str| format!("{RIG_EVENT} event has no usable {name:?} field");
        let string = |name: &str| {
            s.get::<String>(name)
                .map_err(|e| format!("{}: {e}", field(name)))
        };
        let double = |name: &str| -> Result<f32, String> {
            let v = s
                .get::<f64>(name)
                .map_err(|e| format!("{}: {e}", field(name)))?;
            if v.is_finite() && v >= 0.0 {
                Ok(v as f32)
            } else {
                Err(format!("{}: {v} is not a range ≥ 0", field(name)))
            }
        };
        let rig = string(RIG_FIELD_RIG)?;
        let cameras = string(RIG_FIELD_CAMERAS)?;
        let names = s
            .get::<gst::Array>(RIG_FIELD_BLENDSHAPES)
            .map_err(|e| format!("{}: {e}", field(RIG_FIELD_BLENDSHAPES)))?;
        let blendshapes = names
            .iter()
            .map(|v| v.get::<String>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("{}: {e}", field(RIG_FIELD_BLENDSHAPES)))?;
        Ok(RigInfo {
            rig,
            cameras,
            blendshapes,
            shake: ShakeRange {
                rotation_deg: double(RIG_FIELD_ROTATION_DEG)?,
                lateral_mm: double(RIG_FIELD_LATERAL_MM)?,
                depth_mm: double(RIG_FIELD_DEPTH_MM)?,
            },
            source: s.get::<String>(RIG_FIELD_SOURCE).unwrap_or_default(),
            frames: s.get::<u64>(RIG_FIELD_FRAMES).ok().filter(|&n| n > 0),
        })
    }

    /// `None` when `event` is not a `ferncap-rig` event; `Some(Err)` when it is one but
    /// unreadable.
    pub fn from_event(event: &gst::EventRef) -> Option<Result<Self, String>> {
        if event.type_() != gst::EventType::CustomDownstreamSticky {
            return None;
        }
        let s = event.structure()?;
        if s.name() != RIG_EVENT {
            return None;
        }
        Some(Self::from_structure(s))
    }

    /// The camera rig of the event.
    pub fn camera_rig(&self) -> Result<CameraRig, String> {
        CameraRig::from_json(&self.cameras, "of the ferncap-rig event", None)
            .map_err(|e| e.to_string())
    }
}

// ---------------------------------------------------------------------------------------------
// ferntrain's element messages.
// ---------------------------------------------------------------------------------------------

/// Element message posted by ferntrain while it trains, at most about ten times a second
/// (always at the start and at the end). See [`TrainProgressInfo`].
pub const TRAIN_PROGRESS_MSG: &str = "ferntrain-progress";
/// Progress field (uint): the stage being trained, 0-based.
pub const PROGRESS_FIELD_STAGE: &str = "stage";
/// Progress field (uint): stages in all (T).
pub const PROGRESS_FIELD_STAGES: &str = "stages";
/// Progress field (uint): ferns done in this stage.
pub const PROGRESS_FIELD_FERN: &str = "fern";
/// Progress field (uint): ferns per stage (F).
pub const PROGRESS_FIELD_FERNS: &str = "ferns";
/// Progress field (double): fraction of all ferns done, 0..1.
pub const PROGRESS_FIELD_FRACTION: &str = "fraction";

/// Element message posted by ferntrain once the model is written, before EOS reaches the bus.
/// See [`TrainDoneInfo`].
pub const TRAIN_DONE_MSG: &str = "ferntrain-done";
/// Done field (string): the model file written.
pub const DONE_FIELD_LOCATION: &str = "location";
/// Done field (uint64): training pairs N (frames collected).
pub const DONE_FIELD_PAIRS: &str = "pairs";
/// Done field (uint64): augmented training samples M.
pub const DONE_FIELD_SAMPLES: &str = "samples";
/// Done field (double): seconds spent training and writing the model.
pub const DONE_FIELD_SECONDS: &str = "seconds";
/// Done field (double): mean sparse-point error on the training samples after the last stage,
/// mm.
pub const DONE_FIELD_ERROR_MM: &str = "error-mm";
/// Done field (boolean): the model was trained on a partial set, because the stream ended
/// before every frame its `ferncap-rig` event announced arrived (ferntrain `allow-partial`).
pub const DONE_FIELD_PARTIAL: &str = "partial";

/// The content of a `ferntrain-progress` message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainProgressInfo {
    pub stage: u32,
    pub stages: u32,
    pub fern: u32,
    pub ferns: u32,
    pub fraction: f64,
}

impl TrainProgressInfo {
    pub fn to_structure(&self) -> gst::Structure {
        gst::Structure::builder(TRAIN_PROGRESS_MSG)
            .field(PROGRESS_FIELD_STAGE, self.stage)
            .field(PROGRESS_FIELD_STAGES, self.stages)
            .field(PROGRESS_FIELD_FERN, self.fern)
            .field(PROGRESS_FIELD_FERNS, self.ferns)
            .field(PROGRESS_FIELD_FRACTION, self.fraction)
            .build()
    }

    /// `None` unless `s` is a readable `ferntrain-progress` structure.
    pub fn from_structure(s: &gst::StructureRef) -> Option<Self> {
        if s.name() != TRAIN_PROGRESS_MSG {
            return None;
        }
        Some(TrainProgressInfo {
            stage: s.get(PROGRESS_FIELD_STAGE).ok()?,
            stages: s.get(PROGRESS_FIELD_STAGES).ok()?,
            fern: s.get(PROGRESS_FIELD_FERN).ok()?,
            ferns: s.get(PROGRESS_FIELD_FERNS).ok()?,
            fraction: s.get(PROGRESS_FIELD_FRACTION).ok()?,
        })
    }
}

/// The content of a `ferntrain-done` message.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainDoneInfo {
    pub location: String,
    pub pairs: u64,
    pub samples: u64,
    pub seconds: f64,
    pub error_mm: f64,
    /// Trained on a partial set (see [`DONE_FIELD_PARTIAL`]).
    pub partial: bool,
}

impl TrainDoneInfo {
    /// The message for `model`, written to `location` after `seconds` of training.
    pub fn of_model(
        model: &ferncap_core::regress::Model,
        location: &std::path::Path,
        seconds: f64,
        partial: bool,
    ) -> Self {
        TrainDoneInfo {
            location: location.display().to_string(),
            pairs: model.report.pairs as u64,
            samples: model.report.samples as u64,
            seconds,
            error_mm: model
                .report
                .stage_error_mm
                .last()
                .map_or(f64::NAN, |&e| f64::from(e)),
            partial,
        }
    }

    pub fn to_structure(&self) -> gst::Structure {
        gst::Structure::builder(TRAIN_DONE_MSG)
            .field(DONE_FIELD_LOCATION, &self.location)
            .field(DONE_FIELD_PAIRS, self.pairs)
            .field(DONE_FIELD_SAMPLES, self.samples)
            .field(DONE_FIELD_SECONDS, self.seconds)
            .field(DONE_FIELD_ERROR_MM, self.error_mm)
            .field(DONE_FIELD_PARTIAL, self.partial)
            .build()
    }

    /// `None` unless `s` is a readable `ferntrain-done` structure.
    pub fn from_structure(s: &gst::StructureRef) -> Option<Self> {
        if s.name() != TRAIN_DONE_MSG {
            return None;
        }
        Some(TrainDoneInfo {
            location: s.get(DONE_FIELD_LOCATION).ok()?,
            pairs: s.get(DONE_FIELD_PAIRS).ok()?,
            samples: s.get(DONE_FIELD_SAMPLES).ok()?,
            seconds: s.get(DONE_FIELD_SECONDS).ok()?,
            error_mm: s.get(DONE_FIELD_ERROR_MM).unwrap_or(f64::NAN),
            partial: s.get(DONE_FIELD_PARTIAL).unwrap_or(false),
        })
    }
}

/// Name of the custom query (a structure with no fields) that fernregress sends to each
/// consumer of its states, to decide `leaky=auto`: a sink that answers it (returns `true`)
/// asks for the newest state only and may miss states when it is slower than the cameras
/// (oscsink, a live OSC feed); a sink that does not (a file, an appsink) gets every state.
pub const LATEST_ONLY_QUERY: &str = "ferncap-latest-only";

/// Whether `query` is the [`LATEST_ONLY_QUERY`].
pub fn is_latest_only_query(query: &gst::QueryRef) -> bool {
    query.type_() == gst::QueryType::Custom
        && query
            .structure()
            .is_some_and(|s| s.name() == LATEST_ONLY_QUERY)
}

/// Whether every consumer downstream of `src` (through queues, tees, filters, bins) answers
/// the [`LATEST_ONLY_QUERY`]. An unlinked branch, or a graph deeper or wider than 256 pads,
/// counts as a consumer that needs every state.
pub fn consumers_want_latest_only(src: &gst::Pad) -> bool {
    let mut budget = 256u32;
    src.peer()
        .is_some_and(|peer| consumers_below(&peer, &mut budget))
}

/// The pad that `src` pushes into, seen from outside any bin it leaves.
fn downstream_of(src: &gst::Pad) -> Option<gst::Pad> {
    let peer = src.peer()?;
    // Leaving a bin: the peer is the internal pad of the bin's source ghost pad.
    if peer.downcast_ref::<gst::GhostPad>().is_none()
        && let Some(ghost) = peer
            .parent()
            .and_then(|p| p.downcast::<gst::GhostPad>().ok())
    {
        return ghost.peer();
    }
    Some(peer)
}

fn consumers_below(sink: &gst::Pad, budget: &mut u32) -> bool {
    if *budget == 0 {
        return false;
    }
    *budget -= 1;
    // Entering a bin: continue at the ghost pad's target inside it.
    if let Some(ghost) = sink.downcast_ref::<gst::GhostPad>() {
        return ghost.target().is_some_and(|t| consumers_below(&t, budget));
    }
    let Some(element) = sink.parent_element() else {
        return false;
    };
    let srcs = element.src_pads();
    if srcs.is_empty() {
        let mut q = gst::query::Custom::new(gst::Structure::new_empty(LATEST_ONLY_QUERY));
        return sink.query(&mut q);
    }
    srcs.iter()
        .all(|s| downstream_of(s).is_some_and(|next| consumers_below(&next, budget)))
}

/// Counts the malformed state lines an element skipped (`skip-bad-lines=true`), and paces the
/// warning about them: the first is reported at once, later ones at most once per
/// [`BAD_LINE_WARNING_INTERVAL`], with the number skipped meanwhile.
#[derive(Debug, Default)]
pub struct BadLines {
    total: std::sync::atomic::AtomicU64,
    /// Skipped since the last warning, and when the last warning went out.
    pending: Mutex<(u64, Option<std::time::Instant>)>,
}

/// At most one bad-line warning per element this often.
pub const BAD_LINE_WARNING_INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

impl BadLines {
    /// Lines skipped since the element started.
    pub fn total(&self) -> u64 {
        self.total.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Forgets the count (at start).
    pub fn reset(&self) {
        self.total.store(0, std::sync::atomic::Ordering::Relaxed);
        *lock(&self.pending) = (0, None);
    }

    /// Counts one skipped line. Returns `Some((skipped since the last warning, total))` when a
    /// warning is due.
    pub fn skip(&self) -> Option<(u64, u64)> {
        let total = self
            .total
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            + 1;
        let mut p = lock(&self.pending);
        p.0 += 1;
        let due = p.1.is_none_or(|t| t.elapsed() >= BAD_LINE_WARNING_INTERVAL);
        if !due {
            return None;
        }
        let since = p.0;
        *p = (0, Some(std::time::Instant::now()));
        Some((since, total))
    }
}

/// Why a buffer is not a state line.
pub fn parse_state_buffer(data: &[u8]) -> Result<StateRecord, String> {
    if data.len() > MAX_LINE_BYTES {
        return Err(format!(
            "{} bytes long; a state line may be at most {MAX_LINE_BYTES} bytes",
            data.len()
        ));
    }
    let text = std::str::from_utf8(data).map_err(|e| {
        format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.valid_up_to()
        )
    })?;
    let line = text.trim();
    if line.is_empty() {
        return Err("empty (no JSON state line)".to_string());
    }
    let lines = line.lines().filter(|l| !l.trim().is_empty()).count();
    if lines > 1 {
        return Err(format!(
            "holds {lines} lines; each {STATE_CAPS} buffer must hold one JSON state line"
        ));
    }
    let rec = StateRecord::from_line(line).map_err(|e| e.to_string())?;
    let q = rec.rotation;
    let norm2: f32 = q.iter().map(|v| v * v).sum();
    if norm2 < 1e-12 {
        return Err(format!(
            "frame {} has a zero rotation quaternion {:?}",
            rec.frame, rec.rotation
        ));
    }
    Ok(rec)
}

/// The first characters of a buffer's text, escaped, for an error message.
pub fn summarize_buffer(data: &[u8]) -> String {
    const MAX: usize = 120;
    let text = String::from_utf8_lossy(data);
    let short: String = text.chars().take(MAX).collect();
    let more = if text.chars().nth(MAX).is_some() {
        "…"
    } else {
        ""
    };
    format!("{} bytes: \"{}{more}\"", data.len(), short.escape_debug())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summaries_are_short_and_escaped() {
        assert_eq!(summarize_buffer(b"ab\n"), "3 bytes: \"ab\\n\"");
        let long = "x".repeat(500);
        let s = summarize_buffer(long.as_bytes());
        assert!(s.starts_with("500 bytes: ") && s.ends_with("…\"") && s.len() < 140);
    }

    #[test]
    fn parse_state_buffer_explains_bad_buffers() {
        let good = StateRecord {
            frame: 3,
            pts_ns: None,
            timecode: None,
            weights: vec![("jawOpen".into(), 0.5)],
            rotation: [0.0, 0.0, 0.0, 1.0],
            translation_mm: [0.0; 3],
            confidence: 1.0,
            tracking: true,
        };
        assert_eq!(parse_state_buffer(good.to_line().as_bytes()).unwrap(), good);
        let two = format!("{}{}", good.to_line(), good.to_line());
        assert!(
            parse_state_buffer(two.as_bytes())
                .unwrap_err()
                .contains("2 lines")
        );
        assert!(parse_state_buffer(b"").unwrap_err().contains("empty"));
        assert!(parse_state_buffer(b"  \n").unwrap_err().contains("empty"));
        assert!(
            parse_state_buffer(b"{\"a\xff\"}")
                .unwrap_err()
                .contains("UTF-8")
        );
        assert!(parse_state_buffer(b"hello").is_err());
        let zero = StateRecord {
            rotation: [0.0; 4],
            ..good
        };
        assert!(
            parse_state_buffer(zero.to_line().as_bytes())
                .unwrap_err()
                .contains("zero rotation")
        );
    }

    #[test]
    fn rig_info_round_trips_through_its_event() {
        gst::init().unwrap();
        let info = RigInfo {
            rig: "default".into(),
            cameras: "{\"name\": \"x\", \"cameras\": []}".into(),
            blendshapes: vec!["jawOpen".into(), "eyeBlink_L".into()],
            shake: ShakeRange {
                rotation_deg: 3.0,
                lateral_mm: 4.0,
                depth_mm: 8.0,
            },
            source: "design=basic".into(),
            frames: Some(42),
        };
        let ev = info.to_event();
        assert!(ev.is_sticky());
        assert_eq!(RigInfo::from_event(&ev), Some(Ok(info.clone())));
        // through the string form too (as gst-launch and logs see it)
        let text = info.to_structure().to_string();
        let back: gst::Structure = text.parse().unwrap();
        assert_eq!(RigInfo::from_structure(&back), Ok(info.clone()));
        let unbounded = RigInfo {
            frames: None,
            ..info
        };
        assert_eq!(
            RigInfo::from_structure(&unbounded.to_structure()),
            Ok(unbounded)
        );
        // other events are not ours; a broken one says which field is wrong
        assert!(RigInfo::from_event(&gst::event::Eos::new()).is_none());
        let bad = gst::Structure::builder(RIG_EVENT)
            .field(RIG_FIELD_RIG, "default")
            .build();
        let err = RigInfo::from_event(&gst::event::CustomDownstreamSticky::new(bad))
            .unwrap()
            .unwrap_err();
        assert!(err.contains("cameras"), "{err}");
    }

    #[test]
    fn train_messages_round_trip() {
        gst::init().unwrap();
        let p = TrainProgressInfo {
            stage: 1,
            stages: 7,
            fern: 30,
            ferns: 200,
            fraction: 0.25,
        };
        assert_eq!(
            TrainProgressInfo::from_structure(&p.to_structure()),
            Some(p)
        );
        let d = TrainDoneInfo {
            location: "/tmp/a.ferns".into(),
            pairs: 42,
            samples: 1000,
            seconds: 1.5,
            error_mm: 0.7,
            partial: true,
        };
        assert_eq!(TrainDoneInfo::from_structure(&d.to_structure()), Some(d));
        assert!(TrainDoneInfo::from_structure(&p.to_structure()).is_none());
    }
}
