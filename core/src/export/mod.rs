//! Exporting takes to animation tools: glTF 2.0 binary ([`gltf`]) and Epic's Live Link Face
//! CSV ([`livelink`]).
//!
//! Both read the take through a [`Timeline`]: the states in order, each with its time in
//! seconds from the first exported state, its timecode, and its weights in the rig's order.
//!
//! * Times come from `pts_ns`; a take without timestamps is timed by its `frame` numbers at
//!   `fps` (or its timecode rate).
//! * `start`/`end` trim the take (seconds from its first state, or an SMPTE timecode).
//! * With `fps`, the states are resampled onto that rate: weights and translation linearly,
//!   rotation by slerp, between the two recorded states around each new frame; the timecode of
//!   each new frame is the first state's, re-labelled at the new rate, plus the frame number.
//!   Without `fps`, every recorded state is one frame (one key), with its own timecode.
//!
//! A take's blendshapes must all be the rig's, and the rig's all be in the take: an unknown or
//! missing blendshape is an error naming it.

pub mod gltf;
pub mod livelink;

use std::io::BufRead;

use glam::{Quat, Vec3};

use crate::rig::Rig;
use crate::state::StateRecord;
use crate::take::TakeReader;
use crate::timecode::{Rate, Timecode};
use crate::{Error, Result};

/// A point of a take: seconds from its first state, or an SMPTE timecode.
#[derive(Clone, Debug, PartialEq)]
pub enum TimePoint {
    Seconds(f64),
    /// Parsed at the take's timecode rate once that is known.
    Timecode(String),
}

impl std::str::FromStr for TimePoint {
    type Err = Error;
    /// `12.5` (seconds) or `10:00:12:00` (a timecode).
    fn from_str(s: &str) -> Result<Self> {
        let s = s.trim();
        if s.contains(':') || s.contains(';') {
            return Ok(TimePoint::Timecode(s.to_string()));
        }
        match s.parse::<f64>() {
            Ok(x) if x.is_finite() && x >= 0.0 => Ok(TimePoint::Seconds(x)),
            _ => Err(Error::invalid(
                "time",
                format!(
                    "{s:?}: give seconds from the take's start (12.5) or a timecode (10:00:12:00)"
                ),
            )),
        }
    }
}

/// What to export of a take.
#[derive(Clone, Debug, Default)]
pub struct ExportOptions {
    /// Resample to this rate; `None` keeps one frame per recorded state.
    pub fps: Option<Rate>,
    pub start: Option<TimePoint>,
    pub end: Option<TimePoint>,
}

/// One exported frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Seconds from the first exported frame.
    pub time: f64,
    /// The take's frame number (of the state at or before this frame when resampled).
    pub frame: u64,
    pub timecode: Option<Timecode>,
    /// Weights in the rig's blendshape order.
    pub weights: Vec<f32>,
    /// Unit quaternion, head → camera rig.
    pub rotation: Quat,
    /// mm.
    pub translation: Vec3,
    pub confidence: f32,
    pub tracking: bool,
}

/// Streams a take's frames for export (see the module documentation).
pub struct Timeline<R> {
    reader: TakeReader<R>,
    rig_names: Vec<String>,
    /// take index → rig index.
    order: Vec<usize>,
    opts: ExportOptions,
    /// Time origin of the take (ns) and of the export (s from the take's first state).
    origin_ns: Option<u64>,
    start_s: Option<f64>,
    end_s: Option<f64>,
    /// The two recorded states around the next resampled frame.
    prev: Option<Frame>,
    next: Option<Frame>,
    /// Resampling: the next frame index and the timecode of frame 0.
    k: u64,
    tc0: Option<Timecode>,
    first_out: Option<f64>,
    done: bool,
    /// Frames time-stamped by `frame` at this rate (takes without pts).
    frame_rate: Option<Rate>,
}

impl<R: BufRead> Timeline<R> {
    pub fn new(reader: TakeReader<R>, rig: &Rig, opts: ExportOptions) -> Self {
        Timeline {
            reader,
            rig_names: rig.blendshape_names(),
            order: Vec::new(),
            opts,
            origin_ns: None,
            start_s: None,
            end_s: None,
            prev: None,
            next: None,
            k: 0,
            tc0: None,
            first_out: None,
            done: false,
            frame_rate: None,
        }
    }

    /// The rig's blendshape names, in the order of [`Frame::weights`].
    pub fn names(&self) -> &[String] {
        &self.rig_names
    }

    fn err(&self, msg: String) -> Error {
        Error::invalid(format!("take line {}", self.reader.line_number()), msg)
    }

    /// Maps the take's names onto the rig's, at the first state.
    fn bind_names(&mut self, rec: &StateRecord) -> Result<()> {
        let mut order = Vec::with_capacity(rec.weights.len());
        for (n, _) in &rec.weights {
            match self.rig_names.iter().position(|m| m == n) {
                Some(i) => order.push(i),
                None => {
                    return Err(self.err(format!(
                        "unknown blendshape {n:?}: the rig has no such blendshape (was the take \
                         tracked with another rig?)"
                    )));
                }
            }
        }
        if let Some(missing) = self
            .rig_names
            .iter()
            .find(|m| !rec.weights.iter().any(|(n, _)| n == *m))
        {
            return Err(self.err(format!(
                "the take has no weight for the rig's blendshape {missing:?}"
            )));
        }
        self.order = order;
        Ok(())
    }

    fn resolve(&self, p: &Option<TimePoint>, first: &Frame) -> Result<Option<f64>> {
        match p {
            None => Ok(None),
            Some(TimePoint::Seconds(s)) => Ok(Some(*s)),
            Some(TimePoint::Timecode(t)) => {
                let Some(tc0) = first.timecode else {
                    return Err(Error::invalid(
                        "time",
                        format!(
                            "{t:?} is a timecode, but the take's first state has none: give seconds"
                        ),
                    ));
                };
                let tc = Timecode::parse(t, tc0.rate)?;
                let frames = tc.frames_since_midnight() as f64 - tc0.frames_since_midnight() as f64;
                Ok(Some((frames / tc0.rate.fps()).max(0.0)))
            }
        }
    }

    /// The next recorded state as a frame with its take time (s from the first state).
    fn read(&mut self) -> Result<Option<Frame>> {
        let Some(rec) = self.reader.next_record()? else {
            return Ok(None);
        };
        if self.order.is_empty() && !rec.weights.is_empty() {
            self.bind_names(&rec)?;
        }
        let time = match rec.pts_ns {
            Some(p) => {
                let o = *self.origin_ns.get_or_insert(p);
                (p - o) as f64 * 1e-9
            }
            None => {
                let rate = match self
                    .frame_rate
                    .or(self.opts.fps)
                    .or(rec.timecode.map(|t| t.rate))
                {
                    Some(r) => r,
                    None => {
                        return Err(self.err(
                            "the take has no pts_ns: give --fps to time its frames".to_string(),
                        ));
                    }
                };
                self.frame_rate = Some(rate);
                let o = *self.origin_ns.get_or_insert(rate.ns_of(rec.frame));
                rate.ns_of(rec.frame).saturating_sub(o) as f64 * 1e-9
            }
        };
        let mut weights = vec![0.0; self.rig_names.len()];
        for (i, (_, v)) in self.order.iter().zip(&rec.weights) {
            weights[*i] = *v;
        }
        Ok(Some(Frame {
            time,
            frame: rec.frame,
            timecode: rec.timecode,
            weights,
            rotation: Quat::from_array(rec.rotation).normalize(),
            translation: Vec3::from_array(rec.translation_mm),
            confidence: rec.confidence,
            tracking: rec.tracking,
        }))
    }

    /// The next exported frame, `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        if self.done {
            return Ok(None);
        }
        let out = match self.opts.fps {
            None => self.next_recorded()?,
            Some(rate) => self.next_resampled(rate)?,
        };
        match out {
            Some(mut f) => {
                if let Some(e) = self.end_s
                    && f.time > e + 1e-9
                {
                    self.done = true;
                    return Ok(None);
                }
                let t0 = *self.first_out.get_or_insert(f.time);
                f.time -= t0;
                Ok(Some(f))
            }
            None => {
                self.done = true;
                Ok(None)
            }
        }
    }

    fn first_read(&mut self) -> Result<Option<Frame>> {
        let Some(f) = self.read()? else {
            return Ok(None);
        };
        self.start_s = self.resolve(&self.opts.start.clone(), &f)?;
        self.end_s = self.resolve(&self.opts.end.clone(), &f)?;
        if let (Some(s), Some(e)) = (self.start_s, self.end_s)
            && e < s
        {
            return Err(Error::invalid(
                "time range",
                format!("--end ({e:.3} s) is before --start ({s:.3} s)"),
            ));
        }
        Ok(Some(f))
    }

    fn next_recorded(&mut self) -> Result<Option<Frame>> {
        loop {
            let f = if self.prev.is_none() && self.next.is_none() && self.k == 0 {
                self.k = 1;
                self.first_read()?
            } else {
                self.read()?
            };
            let Some(f) = f else { return Ok(None) };
            if self.start_s.is_some_and(|s| f.time < s - 1e-9) {
                continue;
            }
            return Ok(Some(f));
        }
    }

    fn next_resampled(&mut self, rate: Rate) -> Result<Option<Frame>> {
        if self.next.is_none() && self.prev.is_none() {
            let Some(first) = self.first_read()? else {
                return Ok(None);
            };
            self.next = Some(first);
        }
        let start = self.start_s.unwrap_or(0.0);
        let t = start + self.k as f64 / rate.fps();
        // Advance until prev.time ≤ t ≤ next.time.
        loop {
            let Some(next) = &self.next else {
                return Ok(None);
            };
            if next.time >= t - 1e-6 {
                break;
            }
            let after = self.read()?;
            self.prev = self.next.take();
            self.next = after;
        }
        let next = self
            .next
            .as_ref()
            .ok_or_else(|| self.err("no state".into()))?;
        let mut f = match &self.prev {
            Some(prev) if next.time - prev.time > 1e-12 => {
                let a = ((t - prev.time) / (next.time - prev.time)).clamp(0.0, 1.0) as f32;
                Frame {
                    time: t,
                    frame: prev.frame,
                    timecode: None,
                    weights: prev
                        .weights
                        .iter()
                        .zip(&next.weights)
                        .map(|(x, y)| x + (y - x) * a)
                        .collect(),
                    rotation: prev.rotation.slerp(next.rotation, a).normalize(),
                    translation: prev.translation.lerp(next.translation, a),
                    confidence: prev.confidence + (next.confidence - prev.confidence) * a,
                    tracking: prev.tracking && next.tracking,
                }
            }
            _ => Frame {
                time: t,
                timecode: None,
                ..next.clone()
            },
        };
        if self.k == 0 {
            // The first frame's label at the new rate.
            let src = self.prev.as_ref().unwrap_or(next);
            self.tc0 = src.timecode.map(|tc| {
                let secs = tc.seconds_since_midnight() + (t - src.time);
                let n = (secs * rate.fps()).round().max(0.0) as u64;
                Timecode::from_frames(n, rate, tc.drop_frame && rate.allows_drop_frame())
            });
        }
        f.timecode = self.tc0.map(|tc| tc.add_frames(self.k));
        self.k += 1;
        Ok(Some(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn take(n: u64, step_ns: u64) -> String {
        let rig = Rig::default_actor();
        let names = rig.blendshape_names();
        let rate = Rate::new(30, 1).unwrap();
        let mut s = String::new();
        for i in 0..n {
            let mut r = StateRecord {
                frame: i,
                pts_ns: Some(1_000_000_000 + i * step_ns),
                timecode: Some(Timecode::from_frames(36000 * 30 + i, rate, false)),
                weights: names.iter().map(|m| (m.clone(), 0.0)).collect(),
                rotation: Quat::from_rotation_y(i as f32 * 0.01).to_array(),
                translation_mm: [i as f32, 0.0, 0.0],
                confidence: 1.0,
                tracking: true,
            };
            r.weights[0].1 = i as f32 / 10.0;
            s.push_str(&r.to_line());
        }
        s
    }

    fn frames(text: &str, opts: ExportOptions) -> Result<Vec<Frame>> {
        let rig = Rig::default_actor();
        let mut t = Timeline::new(TakeReader::new(text.as_bytes(), "t"), &rig, opts);
        let mut out = Vec::new();
        while let Some(f) = t.next_frame()? {
            out.push(f);
        }
        Ok(out)
    }

    #[test]
    fn recorded_frames_trimmed_by_seconds_or_timecode() {
        let text = take(10, 33_333_333);
        let all = frames(&text, ExportOptions::default()).unwrap();
        assert_eq!(all.len(), 10);
        assert!((all[3].time - 0.1).abs() < 1e-6);
        assert_eq!(all[3].timecode.unwrap().to_string(), "10:00:00:03");
        let cut = frames(
            &text,
            ExportOptions {
                start: Some("0.1".parse().unwrap()),
                end: Some("10:00:00:06".parse().unwrap()),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(
            cut.iter().map(|f| f.frame).collect::<Vec<_>>(),
            [3, 4, 5, 6]
        );
        assert_eq!(cut[0].time, 0.0);
        let bad = ExportOptions {
            start: Some(TimePoint::Seconds(0.2)),
            end: Some(TimePoint::Seconds(0.1)),
            ..Default::default()
        };
        assert!(
            frames(&text, bad)
                .unwrap_err()
                .to_string()
                .contains("before")
        );
    }

    #[test]
    fn resampling_interpolates_and_relabels() {
        let text = take(10, 33_333_333);
        let f = frames(
            &text,
            ExportOptions {
                fps: Some(Rate::new(60, 1).unwrap()),
                ..Default::default()
            },
        )
        .unwrap();
        // 0.3 s at 60 fps: 19 frames (0 … 18).
        assert_eq!(f.len(), 19);
        assert!((f[1].weights[0] - 0.05).abs() < 1e-4, "{}", f[1].weights[0]);
        assert!((f[1].translation.x - 0.5).abs() < 1e-3);
        assert_eq!(f[0].timecode.unwrap().to_string(), "10:00:00:00");
        assert_eq!(f[0].timecode.unwrap().rate.num, 60);
        assert_eq!(f[7].timecode.unwrap().to_string(), "10:00:00:07");
    }

    #[test]
    fn unknown_or_missing_rig_blendshapes_are_errors() {
        let text = take(2, 1000).replace("jawOpen", "jawOpenX");
        let e = frames(&text, ExportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown blendshape \"jawOpenX\""), "{e}");
        let line = take(1, 1000);
        let mut r = StateRecord::from_line(&line).unwrap();
        r.weights.pop();
        let e = frames(&r.to_line(), ExportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("no weight for the rig's blendshape"), "{e}");
    }
}
