//! `takesrc` implementation: the take's line index, the read position, and live pacing on the
//! pipeline clock.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::PathBuf;
use std::sync::{LazyLock, Mutex};

use ferncap_core::take::TakeReader;
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::base_src::CreateSuccess;
use gst_base::subclass::prelude::*;

use crate::common::{self, STATE_CAPS, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "takesrc",
        gst::DebugColorFlags::empty(),
        Some("ferncap take replay source"),
    )
});

const DEFAULT_IS_LIVE: bool = false;

#[derive(Debug, Clone, Default)]
struct Settings {
    location: Option<PathBuf>,
}

/// One state of the take.
#[derive(Clone, Copy, Debug)]
struct Entry {
    offset: u64,
    len: usize,
    /// ns from the first state.
    time: u64,
}

/// Everything that exists between `start()` and `stop()`.
struct Started {
    file: File,
    entries: Vec<Entry>,
    /// The next state to push.
    next: usize,
    /// Live: the running time the state at `anchor_time` is pushed at.
    anchor: Option<(gst::ClockTime, u64)>,
    /// Where the current segment stops (ns of take time).
    stop: Option<u64>,
    buf: Vec<u8>,
}

impl Started {
    /// The duration of state `i`: until the next state (the last lasts as long as the one
    /// before it).
    fn duration(&self, i: usize) -> u64 {
        match (self.entries.get(i), self.entries.get(i + 1)) {
            (Some(a), Some(b)) => b.time - a.time,
            (Some(a), None) if i > 0 => a.time - self.entries[i - 1].time,
            _ => 0,
        }
    }
}

#[derive(Default)]
struct ClockWait {
    clock_id: Option<gst::SingleShotClockId>,
    flushing: bool,
}

#[derive(Default)]
pub struct TakeSrc {
    settings: Mutex<Settings>,
    state: Mutex<Option<Started>>,
    clock_wait: Mutex<ClockWait>,
}

#[glib::object_subclass]
impl ObjectSubclass for TakeSrc {
    const NAME: &'static str = "GstFerncapTakeSrc";
    type Type = super::TakeSrc;
    type ParentType = gst_base::PushSrc;
}

impl ObjectImpl for TakeSrc {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("location")
                    .nick("Take file")
                    .blurb(
                        "Path of the take to replay (JSON lines of face states, as fernregress \
                         writes them to a filesink); checked line by line at start, a bad \
                         line fails the start with its line number",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("is-live")
                    .nick("Live")
                    .blurb(
                        "Replay in real time as a live source: each state is pushed when the \
                         clock reaches its recorded time (relative to the first), stamped \
                         with that running time; false pushes as fast as downstream takes",
                    )
                    .default_value(DEFAULT_IS_LIVE)
                    .mutable_ready()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        match pspec.name() {
            "location" => {
                let loc = common::path_from_value(value);
                gst::info!(CAT, imp = self, "location: {:?}", loc);
                lock(&self.settings).location = loc;
            }
            "is-live" => {
                let live = value.get().expect("type checked upstream");
                self.obj().set_live(live);
            }
            other => gst::warning!(CAT, imp = self, "no writable property {other:?}"),
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        match pspec.name() {
            "location" => common::path_to_value(lock(&self.settings).location.as_deref()),
            "is-live" => self.obj().is_live().to_value(),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        obj.set_live(DEFAULT_IS_LIVE);
        obj.set_format(gst::Format::Time);
    }
}

impl GstObjectImpl for TakeSrc {}

impl ElementImpl for TakeSrc {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap take source",
                "Source/Analyzer",
                "Replays a recorded take (JSON lines of face states) as a face state stream with \
                 its recorded timing: as fast as possible, or live-paced in real time \
                 (is-live=true) into oscsink as if the actor were being tracked now; seekable",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let caps = gst::Caps::builder(STATE_CAPS).build();
            match gst::PadTemplate::new(
                "src",
                gst::PadDirection::Src,
                gst::PadPresence::Always,
                &caps,
            ) {
                Ok(t) => vec![t],
                Err(e) => {
                    gst::error!(CAT, "cannot create the src pad template: {e}");
                    vec![]
                }
            }
        });
        PAD_TEMPLATES.as_ref()
    }
}

/// Indexes and checks the take.
fn index(path: &std::path::Path) -> Result<Vec<Entry>, gst::ErrorMessage> {
    let bad = |e: ferncap_core::Error| {
        gst::error_msg!(gst::StreamError::Format, ("Cannot replay the take: {}", e))
    };
    let mut reader = TakeReader::open(path).map_err(|e| {
        gst::error_msg!(
            gst::ResourceError::OpenRead,
            ("Cannot open the take: {}", e)
        )
    })?;
    let mut entries = Vec::new();
    let mut first = None;
    while let Some(rec) = reader.next_record().map_err(bad)? {
        let Some(pts) = rec.pts_ns else {
            return Err(gst::error_msg!(
                gst::StreamError::Format,
                (
                    "Cannot replay take {} line {}: it has no pts_ns, so there is no timing \
                     to replay",
                    path.display(),
                    reader.line_number()
                )
            ));
        };
        let p0 = *first.get_or_insert(pts);
        let (offset, len) = reader.line_span();
        entries.push(Entry {
            offset,
            len,
            time: pts - p0,
        });
    }
    if entries.is_empty() {
        return Err(gst::error_msg!(
            gst::StreamError::Format,
            ("Take {} holds no state", path.display())
        ));
    }
    Ok(entries)
}

impl TakeSrc {
    /// Live: waits until the clock reaches running time `until`.
    fn wait_until(&self, until: gst::ClockTime) -> Result<(), gst::FlowError> {
        let obj = self.obj();
        let (Some(clock), Some(base)) = (obj.clock(), obj.base_time()) else {
            return Ok(());
        };
        let id = {
            let mut cw = lock(&self.clock_wait);
            if cw.flushing {
                return Err(gst::FlowError::Flushing);
            }
            let id = clock.new_single_shot_id(base + until);
            cw.clock_id = Some(id.clone());
            id
        };
        let (res, _jitter) = id.wait();
        lock(&self.clock_wait).clock_id = None;
        if res == Err(gst::ClockError::Unscheduled) {
            return Err(gst::FlowError::Flushing);
        }
        Ok(())
    }

    fn running_time_now(&self) -> Option<gst::ClockTime> {
        let obj = self.obj();
        let clock = obj.clock()?;
        let base = obj.base_time()?;
        Some(clock.time().saturating_sub(base))
    }
}

impl BaseSrcImpl for TakeSrc {
    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let Some(path) = lock(&self.settings).location.clone() else {
            return Err(gst::error_msg!(
                gst::ResourceError::NotFound,
                ("No take: set the location property to a take file (.jsonl)")
            ));
        };
        let entries = index(&path)?;
        let file = File::open(&path).map_err(|e| {
            gst::error_msg!(
                gst::ResourceError::OpenRead,
                ("Cannot open {}: {}", path.display(), e)
            )
        })?;
        gst::info!(
            CAT,
            imp = self,
            "{}: {} states over {:.3} s",
            path.display(),
            entries.len(),
            entries.last().map_or(0, |e| e.time) as f64 * 1e-9
        );
        lock(&self.clock_wait).flushing = false;
        *lock(&self.state) = Some(Started {
            file,
            entries,
            next: 0,
            anchor: None,
            stop: None,
            buf: Vec::new(),
        });
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        *lock(&self.state) = None;
        Ok(())
    }

    fn is_seekable(&self) -> bool {
        true
    }

    fn do_seek(&self, segment: &mut gst::Segment) -> bool {
        let Some(seg) = segment.downcast_ref::<gst::ClockTime>() else {
            return false;
        };
        let start = seg.start().map_or(0, |t| t.nseconds());
        let stop = seg.stop().map(|t| t.nseconds());
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            return true;
        };
        st.next = st.entries.partition_point(|e| e.time < start);
        st.stop = stop;
        st.anchor = None;
        gst::debug!(CAT, imp = self, "seek to {start} ns: state {}", st.next);
        true
    }

    fn query(&self, query: &mut gst::QueryRef) -> bool {
        match query.view_mut() {
            gst::QueryViewMut::Duration(q) if q.format() == gst::Format::Time => {
                let guard = lock(&self.state);
                let Some(st) = guard.as_ref() else {
                    return false;
                };
                let last = st.entries.len() - 1;
                let d = st.entries[last].time + st.duration(last);
                q.set(gst::ClockTime::from_nseconds(d));
                true
            }
            gst::QueryViewMut::Latency(q) => {
                q.set(self.obj().is_live(), gst::ClockTime::ZERO, None);
                true
            }
            _ => BaseSrcImplExt::parent_query(self, query),
        }
    }

    fn caps(&self, filter: Option<&gst::Caps>) -> Option<gst::Caps> {
        let caps = gst::Caps::builder(STATE_CAPS).build();
        Some(match filter {
            Some(f) => f.intersect_with_mode(&caps, gst::CapsIntersectMode::First),
            None => caps,
        })
    }

    fn unlock(&self) -> Result<(), gst::ErrorMessage> {
        let mut cw = lock(&self.clock_wait);
        if let Some(id) = cw.clock_id.take() {
            id.unschedule();
        }
        cw.flushing = true;
        Ok(())
    }

    fn unlock_stop(&self) -> Result<(), gst::ErrorMessage> {
        lock(&self.clock_wait).flushing = false;
        Ok(())
    }
}

impl PushSrcImpl for TakeSrc {
    fn create(
        &self,
        _provided: Option<&mut gst::BufferRef>,
    ) -> Result<CreateSuccess, gst::FlowError> {
        let live = self.obj().is_live();
        let now = if live { self.running_time_now() } else { None };
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            drop(guard);
            gst::element_imp_error!(self, gst::CoreError::Failed, ("Not started"));
            return Err(gst::FlowError::Error);
        };
        let i = st.next;
        let Some(e) = st.entries.get(i).copied() else {
            gst::debug!(CAT, imp = self, "all {i} states pushed: EOS");
            return Err(gst::FlowError::Eos);
        };
        if st.stop.is_some_and(|s| e.time >= s) {
            gst::debug!(CAT, imp = self, "segment stop reached at state {i}: EOS");
            return Err(gst::FlowError::Eos);
        }
        st.buf.resize(e.len, 0);
        let read = st
            .file
            .seek(SeekFrom::Start(e.offset))
            .and_then(|_| st.file.read_exact(&mut st.buf));
        if let Err(err) = read {
            drop(guard);
            gst::element_imp_error!(
                self,
                gst::ResourceError::Read,
                ("Cannot read state {} of the take: {}", i, err)
            );
            return Err(gst::FlowError::Error);
        }
        let duration = st.duration(i);
        let pts = match now {
            Some(now) => {
                let (rt0, t0) = *st.anchor.get_or_insert((now, e.time));
                rt0 + gst::ClockTime::from_nseconds(e.time - t0)
            }
            None => gst::ClockTime::from_nseconds(e.time),
        };
        let mut buffer = gst::Buffer::from_slice(st.buf.clone());
        {
            let b = buffer.get_mut().ok_or(gst::FlowError::Error)?;
            b.set_pts(pts);
            b.set_duration(gst::ClockTime::from_nseconds(duration));
            b.set_offset(i as u64);
            b.set_offset_end(i as u64 + 1);
        }
        st.next = i + 1;
        drop(guard);
        if now.is_some() {
            self.wait_until(pts)?;
        }
        gst::log!(CAT, imp = self, "state {i} at {pts}");
        Ok(CreateSuccess::NewBuffer(buffer))
    }
}
