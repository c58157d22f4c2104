//! SMPTE timecodes for face states: from the camera stream's `GstVideoTimeCodeMeta` when a
//! frame carries one, otherwise from a take's timecodes (a recording's live take), otherwise
//! from the pipeline clock.
//!
//! The clock timecode of a frame is `start + round(running_time × rate)` frames
//! ([`ferncap_core::timecode::TimecodeClock`]), with the frame's running time from its PTS and
//! the current segment. The rate is the one set (fernregress `timecode-rate`), else the
//! stream's frame rate, else 30 fps. A recording keeps the frames' timestamps (Matroska
//! stores the running time), so retracking it with the same `timecode-start` and rate gives
//! every frame the clock timecode the live take gave it.
//!
//! Matroska does not store `GstVideoTimeCodeMeta`, so a camera's own timecode is kept through
//! a recording by the live take recorded beside it: retracking with that take
//! ([`TakeTimecodes`], fernregress `timecode-take`) labels each frame with the timecode of the
//! live state of the same timestamp.

use std::path::Path;

use ferncap_core::take::TakeReader;
use ferncap_core::timecode::{Rate, Timecode, TimecodeClock};

/// The rate used when neither the property nor the stream gives one.
pub const FALLBACK_RATE: Rate = Rate { num: 30, den: 1 };

/// A frame's timecode from its `GstVideoTimeCodeMeta`: `None` without one, `Some(Err)` when
/// the meta's timecode is not a valid SMPTE timecode.
pub fn from_meta(buffer: &gst::BufferRef) -> Option<Result<Timecode, String>> {
    let meta = buffer.meta::<gst_video::VideoTimeCodeMeta>()?;
    let tc = meta.tc();
    let fps = tc.fps();
    let convert = || -> Result<Timecode, String> {
        let rate = Rate::new(
            u32::try_from(fps.numer()).map_err(|_| format!("frame rate {fps}"))?,
            u32::try_from(fps.denom()).map_err(|_| format!("frame rate {fps}"))?,
        )
        .map_err(|e| e.to_string())?;
        let small = |v: u32| u8::try_from(v).map_err(|_| format!("field {v} out of range"));
        Timecode::new(
            small(tc.hours())?,
            small(tc.minutes())?,
            small(tc.seconds())?,
            tc.frames(),
            rate,
            tc.flags()
                .contains(gst_video::VideoTimeCodeFlags::DROP_FRAME),
        )
        .map_err(|e| e.to_string())
    };
    Some(convert())
}

/// The timecodes of a take's states by their timestamps (`pts_ns`), sorted.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeTimecodes {
    entries: Vec<(u64, Timecode)>,
}

impl TakeTimecodes {
    /// Reads a take; every state must have a `pts_ns` and a `timecode` (the error names the
    /// line of one that has not).
    pub fn load(path: &Path) -> Result<Self, String> {
        let mut reader = TakeReader::open(path).map_err(|e| e.to_string())?;
        let mut entries = Vec::new();
        while let Some(rec) = reader.next_record().map_err(|e| e.to_string())? {
            let line = reader.line_number();
            let missing = |what: &str| {
                format!(
                    "{} line {line}: the state has no {what}, so frames cannot take their \
                     timecode from it",
                    path.display()
                )
            };
            let pts = rec.pts_ns.ok_or_else(|| missing("pts_ns"))?;
            let tc = rec.timecode.ok_or_else(|| missing("timecode"))?;
            entries.push((pts, tc));
        }
        Self::from_entries(entries).ok_or_else(|| format!("{} holds no state", path.display()))
    }

    /// From `(pts_ns, timecode)` pairs; `None` without any.
    pub fn from_entries(mut entries: Vec<(u64, Timecode)>) -> Option<Self> {
        entries.sort_by_key(|e| e.0);
        (!entries.is_empty()).then_some(TakeTimecodes { entries })
    }

    /// The number of states.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// The timecode of the frame at `pts_ns`: the nearest state's, moved by the whole frames
    /// between them at its rate (0 within half a frame: Matroska rounds timestamps to 1 ms).
    /// The second value is true when the nearest state is more than half a frame away.
    pub fn at(&self, pts_ns: u64) -> (Timecode, bool) {
        let i = self.entries.partition_point(|e| e.0 < pts_ns);
        let nearest = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|k| self.entries.get(k))
            .min_by_key(|e| e.0.abs_diff(pts_ns))
            .unwrap_or(&self.entries[0]);
        let (p, tc) = *nearest;
        let d_s = (pts_ns as f64 - p as f64) * 1e-9;
        let frames = (d_s * tc.rate.fps()).round() as i64;
        (tc.offset_frames(frames), frames != 0)
    }
}

/// Labels the frames of one stream.
#[derive(Debug)]
pub struct Stamper {
    start: String,
    rate: Option<Rate>,
    clock: Option<TimecodeClock>,
    segment: gst::FormattedSegment<gst::ClockTime>,
    /// Timecodes of frames without a meta, by timestamp (fernregress `timecode-take`).
    take: Option<TakeTimecodes>,
    /// A bad meta was already reported.
    pub meta_warned: bool,
    /// Frames whose timestamp no state of the take matched (labelled from the nearest).
    pub take_misses: u64,
}

impl Stamper {
    /// `start` is the timecode of running time 0 (`HH:MM:SS:FF`, `;FF` for drop frame);
    /// `rate` the clock timecode's rate (`None`: the stream's). The start is checked here for
    /// its form; its frames against the rate once the rate is known.
    pub fn new(start: &str, rate: Option<Rate>) -> Result<Self, String> {
        let probe = rate.unwrap_or(Rate { num: 1000, den: 1 });
        let probe = if start.contains(';') {
            rate.unwrap_or(Rate {
                num: 60000,
                den: 1001,
            })
        } else {
            probe
        };
        Timecode::parse(start, probe).map_err(|e| e.to_string())?;
        let mut s = Stamper {
            start: start.to_string(),
            rate,
            clock: None,
            segment: gst::FormattedSegment::new(),
            take: None,
            meta_warned: false,
            take_misses: 0,
        };
        if let Some(r) = rate {
            s.clock = Some(TimecodeClock::new(s.parse_start(r)?));
        }
        Ok(s)
    }

    fn parse_start(&self, rate: Rate) -> Result<Timecode, String> {
        Timecode::parse(&self.start, rate).map_err(|e| format!("timecode-start: {e}"))
    }

    /// The stream's frame rate (from its caps): the clock's rate unless one was set.
    pub fn set_stream_rate(&mut self, fps: gst::Fraction) -> Result<(), String> {
        if self.rate.is_some() {
            return Ok(());
        }
        let rate = u32::try_from(fps.numer())
            .ok()
            .zip(u32::try_from(fps.denom()).ok())
            .and_then(|(n, d)| Rate::new(n, d).ok())
            .unwrap_or(FALLBACK_RATE);
        self.clock = Some(TimecodeClock::new(self.parse_start(rate)?));
        Ok(())
    }

    /// A new segment (running times are relative to it).
    pub fn set_segment(&mut self, segment: &gst::Segment) {
        if let Ok(s) = segment.clone().downcast::<gst::ClockTime>() {
            self.segment = s;
        }
    }

    /// Frames without a meta take their timecode from `take` instead of the clock.
    pub fn set_take(&mut self, take: TakeTimecodes) {
        self.take = Some(take);
    }

    /// The timecode of a frame without a usable meta: from the take when one is set (by
    /// PTS), else from the clock. The flag is true when the take had no state within half a
    /// frame of this one (counted in `take_misses`).
    pub fn fallback_timecode(&mut self, pts: Option<gst::ClockTime>) -> (Option<Timecode>, bool) {
        if let (Some(take), Some(pts)) = (&self.take, pts) {
            let (tc, miss) = take.at(pts.nseconds());
            if miss {
                self.take_misses += 1;
            }
            return (Some(tc), miss);
        }
        (self.clock_timecode(pts), false)
    }

    /// The clock timecode of a frame with this PTS.
    pub fn clock_timecode(&mut self, pts: Option<gst::ClockTime>) -> Option<Timecode> {
        if self.clock.is_none() {
            self.clock = self.parse_start(FALLBACK_RATE).ok().map(TimecodeClock::new);
        }
        let rt = self.segment.to_running_time(pts?)?;
        Some(self.clock?.at(rt.nseconds()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meta_then_clock() {
        gst::init().unwrap();
        let mut buf = gst::Buffer::new();
        {
            let b = buf.get_mut().unwrap();
            b.set_pts(gst::ClockTime::from_mseconds(1000));
            assert!(from_meta(b).is_none());
            let tc = gst_video::VideoTimeCode::new(
                gst::Fraction::new(30000, 1001),
                None,
                gst_video::VideoTimeCodeFlags::DROP_FRAME,
                10,
                1,
                2,
                3,
                0,
            );
            let tc: gst_video::ValidVideoTimeCode = tc.try_into().unwrap();
            gst_video::VideoTimeCodeMeta::add(b, &tc);
        }
        let tc = from_meta(&buf).unwrap().unwrap();
        assert_eq!(tc.to_string(), "10:01:02;03");
        assert_eq!(tc.rate, Rate::new(30000, 1001).unwrap());

        let mut s = Stamper::new("01:00:00:00", None).unwrap();
        s.set_stream_rate(gst::Fraction::new(60, 1)).unwrap();
        let mut seg = gst::FormattedSegment::<gst::ClockTime>::new();
        seg.set_start(gst::ClockTime::from_mseconds(500));
        s.set_segment(seg.upcast_ref());
        // 1.5 s after the segment start is running time 1 s: 60 frames.
        let tc = s
            .clock_timecode(Some(gst::ClockTime::from_mseconds(1500)))
            .unwrap();
        assert_eq!(tc.to_string(), "01:00:01:00");
        assert!(Stamper::new("nonsense", None).is_err());
        // Frames beyond the rate are caught once the rate is known.
        let mut s = Stamper::new("00:00:00:45", None).unwrap();
        assert!(s.set_stream_rate(gst::Fraction::new(30, 1)).is_err());
        assert!(Stamper::new("00:00:00:45", Some(Rate::new(30, 1).unwrap())).is_err());
    }

    #[test]
    fn take_timecodes_by_timestamp() {
        gst::init().unwrap();
        let rate = Rate::new(60, 1).unwrap();
        let t0 = Timecode::parse("10:00:00:00", rate).unwrap();
        // states at 0, 1 and 3 frames (frame 2 missing), timestamps as Matroska rounds them
        let take = TakeTimecodes::from_entries(vec![
            (rate.ns_of(3), t0.add_frames(3)),
            (0, t0),
            (rate.ns_of(1), t0.add_frames(1)),
        ])
        .unwrap();
        let at = |ms: u64| {
            let (tc, miss) = take.at(ms * 1_000_000);
            (tc.to_string(), miss)
        };
        assert_eq!(at(0), ("10:00:00:00".into(), false));
        assert_eq!(at(17), ("10:00:00:01".into(), false));
        assert_eq!(at(50), ("10:00:00:03".into(), false));
        // a frame between states, and frames before and after the take: counted on
        assert_eq!(at(33), ("10:00:00:02".into(), true));
        assert_eq!(at(100), ("10:00:00:06".into(), true));
        let (before, miss) = take.at(0);
        assert!(!miss);
        assert_eq!(before.offset_frames(-2).to_string(), "09:59:59:58");
        // the take wins over the clock for frames without a meta
        let mut s = Stamper::new("01:00:00:00", Some(rate)).unwrap();
        assert_eq!(
            s.fallback_timecode(Some(gst::ClockTime::from_mseconds(17)))
                .0
                .unwrap()
                .to_string(),
            "01:00:00:01"
        );
        s.set_take(take);
        let (tc, miss) = s.fallback_timecode(Some(gst::ClockTime::from_mseconds(17)));
        assert_eq!(
            (tc.unwrap().to_string(), miss),
            ("10:00:00:01".into(), false)
        );
        s.fallback_timecode(Some(gst::ClockTime::from_mseconds(33)));
        assert_eq!(s.take_misses, 1);
        assert!(TakeTimecodes::from_entries(vec![]).is_none());
    }
}
