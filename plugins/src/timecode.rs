//! SMPTE timecodes for face states: from the camera stream's `GstVideoTimeCodeMeta` when a
//! frame carries one, otherwise from the pipeline clock.
//!
//! The clock timecode of a frame is `start + round(running_time × rate)` frames
//! ([`ferncap_core::timecode::TimecodeClock`]), with the frame's running time from its PTS and
//! the current segment. The rate is the one set (fernregress `timecode-rate`), else the
//! stream's frame rate, else 30 fps. A recording keeps the frames' timestamps (Matroska
//! stores the running time), so retracking it with the same `timecode-start` and rate gives
//! every frame the timecode the live take gave it.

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

/// Labels the frames of one stream.
#[derive(Debug)]
pub struct Stamper {
    start: String,
    rate: Option<Rate>,
    clock: Option<TimecodeClock>,
    segment: gst::FormattedSegment<gst::ClockTime>,
    /// A bad meta was already reported.
    pub meta_warned: bool,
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
            meta_warned: false,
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
}
