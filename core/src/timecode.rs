//! SMPTE timecode (SMPTE ST 12-1): `HH:MM:SS:FF` at a frame rate, with drop-frame counting
//! for the NTSC rates 30000/1001 and 60000/1001 (`HH:MM:SS;FF`).
//!
//! A [`Timecode`] is a label of a frame, not a duration: hours, minutes, seconds and frames
//! within the second, at a [`Rate`]. It wraps at 24 hours. Frame arithmetic goes through the
//! frame count since midnight ([`Timecode::frames_since_midnight`]), which for drop-frame
//! timecode skips the labels `:00` and `:01` (`:00`–`:03` at 60000/1001) at the start of every
//! minute except every tenth, so that the labels keep up with the clock.
//!
//! In a take (see [`crate::state`]) a state's timecode is the JSON object
//! `{"smpte": "10:00:00:12", "rate": [30, 1]}`.
//!
//! [`TimecodeClock`] labels frames from a clock: the frame at running time `t` (ns) gets the
//! timecode `start + round(t × rate)` frames. That is what fernregress does when the camera
//! stream carries no timecode of its own.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{Error, Result};

/// A frame rate `num / den` frames per second.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Rate {
    pub num: u32,
    pub den: u32,
}

impl Rate {
    /// The largest rate accepted (frames per second).
    pub const MAX_FPS: u32 = 1000;

    /// A rate; `num` and `den` must be positive and the rate at most 1000 fps.
    pub fn new(num: u32, den: u32) -> Result<Self> {
        if num == 0 || den == 0 {
            return Err(Error::invalid(
                "timecode rate",
                format!("{num}/{den}: numerator and denominator must be positive"),
            ));
        }
        let r = Rate { num, den };
        if r.nominal() > Self::MAX_FPS as u64 || r.nominal() == 0 {
            return Err(Error::invalid(
                "timecode rate",
                format!(
                    "{num}/{den} is {:.3} fps; a timecode rate is between 1 and {} fps",
                    r.fps(),
                    Self::MAX_FPS
                ),
            ));
        }
        Ok(r)
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.num as f64 / self.den as f64
    }

    /// The frame labels per second: the rate rounded (30 for 30000/1001).
    pub fn nominal(&self) -> u64 {
        (self.num as u64 + self.den as u64 / 2) / self.den as u64
    }

    /// True for 30000/1001 and 60000/1001, the rates drop-frame timecode is defined for.
    pub fn allows_drop_frame(&self) -> bool {
        self.den == 1001 && (self.num == 30000 || self.num == 60000)
    }

    /// Frames in 24 hours of labels.
    fn frames_per_day(&self, drop: bool) -> u64 {
        let nominal = self.nominal() * 86_400;
        if drop {
            // 2 (or 4) labels dropped in 9 of every 10 minutes.
            nominal - self.dropped_per_minute() * 9 * 144
        } else {
            nominal
        }
    }

    fn dropped_per_minute(&self) -> u64 {
        self.nominal() / 15
    }

    /// The frame at `ns` nanoseconds: `round(ns × num / (den × 1e9))`.
    pub fn frames_at(&self, ns: u64) -> u64 {
        let d = self.den as u128 * 1_000_000_000;
        ((ns as u128 * self.num as u128 + d / 2) / d) as u64
    }

    /// The time of frame `n`, nanoseconds (rounded).
    pub fn ns_of(&self, n: u64) -> u64 {
        let num = self.num as u128;
        ((n as u128 * self.den as u128 * 1_000_000_000 + num / 2) / num) as u64
    }
}

impl fmt::Display for Rate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.den == 1 {
            write!(f, "{}", self.num)
        } else {
            write!(f, "{}/{}", self.num, self.den)
        }
    }
}

impl FromStr for Rate {
    type Err = Error;
    /// `30`, `30/1`, `30000/1001`, or a decimal `29.97` / `59.94` / `23.976` (the NTSC
    /// rates), `25.0`.
    fn from_str(s: &str) -> Result<Self> {
        let s = s.trim();
        let bad = || {
            Error::invalid(
                "timecode rate",
                format!("{s:?}: expected N, N/D or a decimal such as 29.97"),
            )
        };
        if let Some((n, d)) = s.split_once('/') {
            let n = n.trim().parse::<u32>().map_err(|_| bad())?;
            let d = d.trim().parse::<u32>().map_err(|_| bad())?;
            return Rate::new(n, d);
        }
        if let Ok(n) = s.parse::<u32>() {
            return Rate::new(n, 1);
        }
        let x = s.parse::<f64>().map_err(|_| bad())?;
        if !x.is_finite() || x <= 0.0 {
            return Err(bad());
        }
        // NTSC rates are written rounded: 23.976, 29.97, 59.94, 119.88.
        for base in [24u32, 30, 48, 60, 120] {
            let ntsc = base as f64 * 1000.0 / 1001.0;
            if (x - ntsc).abs() < 0.006 {
                return Rate::new(base * 1000, 1001);
            }
        }
        if (x - x.round()).abs() < 1e-9 {
            return Rate::new(x.round() as u32, 1);
        }
        Rate::new((x * 1000.0).round() as u32, 1000)
    }
}

/// An SMPTE timecode: a frame label at a rate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Timecode {
    pub hours: u8,
    pub minutes: u8,
    pub seconds: u8,
    /// Frame within the second, below the rate's nominal frames per second.
    pub frames: u32,
    pub rate: Rate,
    /// Drop-frame counting (only at 30000/1001 and 60000/1001).
    pub drop_frame: bool,
}

impl Timecode {
    /// A timecode from its fields, validated.
    pub fn new(
        hours: u8,
        minutes: u8,
        seconds: u8,
        frames: u32,
        rate: Rate,
        drop_frame: bool,
    ) -> Result<Self> {
        let tc = Timecode {
            hours,
            minutes,
            seconds,
            frames,
            rate,
            drop_frame,
        };
        tc.validate()?;
        Ok(tc)
    }

    fn validate(&self) -> Result<()> {
        let err = |m: String| Err(Error::invalid("timecode", format!("{self}: {m}")));
        if self.hours > 23 || self.minutes > 59 || self.seconds > 59 {
            return err("hours must be 0–23, minutes and seconds 0–59".into());
        }
        if self.frames as u64 >= self.rate.nominal() {
            return err(format!(
                "frame {} is not below {} frames per second",
                self.frames,
                self.rate.nominal()
            ));
        }
        if self.drop_frame {
            if !self.rate.allows_drop_frame() {
                return err(format!(
                    "drop-frame timecode needs 30000/1001 or 60000/1001 fps, not {}",
                    self.rate
                ));
            }
            if self.seconds == 0
                && !self.minutes.is_multiple_of(10)
                && (self.frames as u64) < self.rate.dropped_per_minute()
            {
                return err("that label is dropped in drop-frame counting".into());
            }
        }
        Ok(())
    }

    /// Midnight at `rate`.
    pub fn zero(rate: Rate) -> Self {
        Timecode {
            hours: 0,
            minutes: 0,
            seconds: 0,
            frames: 0,
            rate,
            drop_frame: false,
        }
    }

    /// The frame `count` frames after midnight (wrapping at 24 hours).
    pub fn from_frames(count: u64, rate: Rate, drop_frame: bool) -> Self {
        let drop_frame = drop_frame && rate.allows_drop_frame();
        let nominal = rate.nominal();
        let mut n = count % rate.frames_per_day(drop_frame);
        if drop_frame {
            // Re-insert the dropped labels: per 10 minutes, 9 × d labels are missing.
            let d = rate.dropped_per_minute();
            let per_10min = nominal * 600 - 9 * d;
            let per_min = nominal * 60 - d;
            let tens = n / per_10min;
            let rem = n % per_10min;
            n += 9 * d * tens;
            if rem >= d {
                n += d * ((rem - d) / per_min);
            }
        }
        let frames = (n % nominal) as u32;
        let secs = n / nominal;
        Timecode {
            hours: (secs / 3600 % 24) as u8,
            minutes: (secs / 60 % 60) as u8,
            seconds: (secs % 60) as u8,
            frames,
            rate,
            drop_frame,
        }
    }

    /// Frames since midnight (labels actually counted: drop-frame skips the dropped ones).
    pub fn frames_since_midnight(&self) -> u64 {
        let nominal = self.rate.nominal();
        let total_minutes = self.hours as u64 * 60 + self.minutes as u64;
        let labels = (total_minutes * 60 + self.seconds as u64) * nominal + self.frames as u64;
        if self.drop_frame {
            let d = self.rate.dropped_per_minute();
            labels - d * (total_minutes - total_minutes / 10)
        } else {
            labels
        }
    }

    /// This timecode `n` frames later (wrapping at 24 hours).
    pub fn add_frames(&self, n: u64) -> Self {
        Timecode::from_frames(
            self.frames_since_midnight().wrapping_add(n),
            self.rate,
            self.drop_frame,
        )
    }

    /// This timecode `n` frames later, or earlier for a negative `n` (wrapping at 24 hours).
    pub fn offset_frames(&self, n: i64) -> Self {
        let day = self.rate.frames_per_day(self.drop_frame) as i64;
        let back = (n % day + day) % day;
        self.add_frames(back as u64)
    }

    /// Seconds since midnight on the clock: frames since midnight / fps.
    pub fn seconds_since_midnight(&self) -> f64 {
        self.frames_since_midnight() as f64 / self.rate.fps()
    }

    /// Parses `HH:MM:SS:FF` (or `HH:MM:SS;FF`, drop frame; `.` and `,` before the frames
    /// also mark drop frame, as some tools write them) at `rate`. A sub-frame suffix such as
    /// Live Link Face's `.123` after the frames is ignored.
    pub fn parse(text: &str, rate: Rate) -> Result<Self> {
        let s = text.trim();
        let bad = || {
            Error::invalid(
                "timecode",
                format!("{s:?}: expected HH:MM:SS:FF (or HH:MM:SS;FF for drop frame)"),
            )
        };
        let b = s.as_bytes();
        if b.len() < 11 || b[2] != b':' || b[5] != b':' {
            return Err(bad());
        }
        let drop_frame = match b[8] {
            b':' => false,
            b';' | b'.' | b',' => true,
            _ => return Err(bad()),
        };
        let field = |r: std::ops::Range<usize>| -> Result<u32> {
            let t = s.get(r).ok_or_else(bad)?;
            if !t.bytes().all(|c| c.is_ascii_digit()) {
                return Err(bad());
            }
            t.parse::<u32>().map_err(|_| bad())
        };
        let frames_end = s[9..]
            .find(|c: char| !c.is_ascii_digit())
            .map_or(s.len(), |i| i + 9);
        if frames_end == 9 {
            return Err(bad());
        }
        let rest = &s[frames_end..];
        let subframe = rest
            .strip_prefix('.')
            .is_some_and(|d| d.bytes().all(|c| c.is_ascii_digit()));
        if !rest.is_empty() && !subframe {
            return Err(bad());
        }
        let (h, m, sec, f) = (
            field(0..2)?,
            field(3..5)?,
            field(6..8)?,
            field(9..frames_end)?,
        );
        let small = |v: u32| u8::try_from(v).map_err(|_| bad());
        Timecode::new(small(h)?, small(m)?, small(sec)?, f, rate, drop_frame)
    }
}

impl fmt::Display for Timecode {
    /// `HH:MM:SS:FF`, `HH:MM:SS;FF` in drop frame; frames take as many digits as the rate
    /// needs (two below 100 fps).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sep = if self.drop_frame { ';' } else { ':' };
        let width = if self.rate.nominal() > 100 { 3 } else { 2 };
        write!(
            f,
            "{:02}:{:02}:{:02}{sep}{:0width$}",
            self.hours, self.minutes, self.seconds, self.frames
        )
    }
}

/// The JSON form in takes: `{"smpte": "10:00:00:12", "rate": [30, 1]}`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TimecodeJson {
    smpte: String,
    rate: [u32; 2],
}

impl Serialize for Timecode {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        TimecodeJson {
            smpte: self.to_string(),
            rate: [self.rate.num, self.rate.den],
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Timecode {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let j = TimecodeJson::deserialize(d)?;
        let rate = Rate::new(j.rate[0], j.rate[1]).map_err(serde::de::Error::custom)?;
        Timecode::parse(&j.smpte, rate).map_err(serde::de::Error::custom)
    }
}

/// Labels frames from a clock: running time `t` → `start + round(t × rate)` frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimecodeClock {
    /// The label of running time 0.
    pub start: Timecode,
}

impl TimecodeClock {
    pub fn new(start: Timecode) -> Self {
        TimecodeClock { start }
    }

    /// The timecode of the frame at running time `ns`.
    pub fn at(&self, ns: u64) -> Timecode {
        self.start.add_frames(self.start.rate.frames_at(ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(n: u32, d: u32) -> Rate {
        Rate::new(n, d).unwrap()
    }

    #[test]
    fn non_drop_counts_and_prints() {
        let rate = r(30, 1);
        let tc = Timecode::parse("10:00:00:12", rate).unwrap();
        assert_eq!(tc.to_string(), "10:00:00:12");
        assert_eq!(tc.frames_since_midnight(), 10 * 3600 * 30 + 12);
        assert_eq!(tc.add_frames(18).to_string(), "10:00:01:00");
        assert_eq!(
            Timecode::parse("23:59:59:29", rate)
                .unwrap()
                .add_frames(1)
                .to_string(),
            "00:00:00:00"
        );
        assert!((tc.seconds_since_midnight() - 36000.4).abs() < 1e-9);
        assert_eq!(tc.offset_frames(-13).to_string(), "09:59:59:29");
        assert_eq!(tc.offset_frames(18), tc.add_frames(18));
        assert_eq!(
            Timecode::zero(rate).offset_frames(-1).to_string(),
            "23:59:59:29"
        );
        // A sub-frame suffix (Live Link Face) is read and ignored.
        assert_eq!(Timecode::parse("10:00:00:12.345", rate).unwrap(), tc);
        let t120 = Timecode::from_frames(125, r(120, 1), false);
        assert_eq!(t120.to_string(), "00:00:01:005");
    }

    #[test]
    fn drop_frame_skips_labels_like_smpte() {
        for (rate, d) in [(r(30000, 1001), 2u32), (r(60000, 1001), 4)] {
            let nominal = rate.nominal() as u32;
            // The label after 00:00:59;last is 00:01:00;0d (labels 0..d dropped).
            let before = Timecode::new(0, 0, 59, nominal - 1, rate, true).unwrap();
            let after = before.add_frames(1);
            assert_eq!((after.minutes, after.seconds, after.frames), (1, 0, d));
            // Every tenth minute keeps its first labels.
            let t = Timecode::new(0, 9, 59, nominal - 1, rate, true).unwrap();
            assert_eq!(&t.add_frames(1).to_string()[..8], "00:10:00");
            assert_eq!(t.add_frames(1).frames, 0);
            // Round trip over a whole day, sampled.
            let day = rate.frames_per_day(true);
            let mut n = 0;
            while n < day {
                let tc = Timecode::from_frames(n, rate, true);
                tc.validate().unwrap();
                assert_eq!(tc.frames_since_midnight(), n, "{tc}");
                n += 997;
            }
            // An hour of 29.97 drop frame is within a frame of a real hour.
            let hour = Timecode::new(1, 0, 0, 0, rate, true).unwrap();
            assert!((hour.seconds_since_midnight() - 3600.0).abs() < 0.004 * 3600.0 / 1000.0);
        }
        let dropped = Timecode::new(0, 1, 0, 0, r(30000, 1001), true);
        assert!(dropped.is_err());
        assert!(Timecode::new(0, 1, 0, 0, r(25, 1), true).is_err());
        let tc = Timecode::parse("01:02:03;04", r(30000, 1001)).unwrap();
        assert!(tc.drop_frame);
        assert_eq!(tc.to_string(), "01:02:03;04");
    }

    #[test]
    fn bad_timecodes_and_rates_are_refused() {
        let rate = r(25, 1);
        for bad in [
            "",
            "1:00:00:00",
            "24:00:00:00",
            "00:60:00:00",
            "00:00:00:25",
            "aa:bb:cc:dd",
        ] {
            assert!(Timecode::parse(bad, rate).is_err(), "{bad}");
        }
        assert!(Timecode::parse("00:00:00:01x", rate).is_err());
        assert!(Rate::new(0, 1).is_err());
        assert!(Rate::new(1, 0).is_err());
        assert!(Rate::new(5000, 1).is_err());
        assert_eq!("29.97".parse::<Rate>().unwrap(), r(30000, 1001));
        assert_eq!("59.94".parse::<Rate>().unwrap(), r(60000, 1001));
        assert_eq!("23.976".parse::<Rate>().unwrap(), r(24000, 1001));
        assert_eq!("25".parse::<Rate>().unwrap(), r(25, 1));
        assert_eq!("50.0".parse::<Rate>().unwrap(), r(50, 1));
        assert_eq!(
            "30000/1001".parse::<Rate>().unwrap().to_string(),
            "30000/1001"
        );
        assert!("x".parse::<Rate>().is_err());
    }

    #[test]
    fn clock_labels_running_time() {
        let start = Timecode::parse("01:00:00:00", r(60, 1)).unwrap();
        let c = TimecodeClock::new(start);
        assert_eq!(c.at(0), start);
        // 16.67 ms per frame: 1 s + 1 frame, rounded from a slightly early timestamp.
        assert_eq!(c.at(1_016_000_000).to_string(), "01:00:01:01");
        let rate = r(30000, 1001);
        assert_eq!(rate.frames_at(rate.ns_of(123_456)), 123_456);
    }

    #[test]
    fn json_form() {
        let tc = Timecode::parse("10:00:00;12", r(30000, 1001)).unwrap();
        let j = serde_json::to_string(&tc).unwrap();
        assert_eq!(j, r#"{"smpte":"10:00:00;12","rate":[30000,1001]}"#);
        assert_eq!(serde_json::from_str::<Timecode>(&j).unwrap(), tc);
        assert!(
            serde_json::from_str::<Timecode>(r#"{"smpte":"10:00:00:40","rate":[30,1]}"#).is_err()
        );
        assert!(
            serde_json::from_str::<Timecode>(r#"{"smpte":"10:00:00:00","rate":[0,1]}"#).is_err()
        );
    }
}
