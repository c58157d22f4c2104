//! Epic's Live Link Face CSV: what the Live Link Face app records, and what Unreal, Blender and
//! Maya importers read.
//!
//! One header line, then one line per frame:
//!
//! | column | content |
//! |---|---|
//! | `Timecode` | `HH:MM:SS:FF.mmm`: the SMPTE timecode and the sub-frame in thousandths |
//! | `BlendShapeCount` | `61`: the values that follow |
//! | the 52 ARKit blendshapes | `EyeBlinkLeft` … `TongueOut` in ARKit's order ([`ARKIT_BLENDSHAPES`]), 0–1 |
//! | `HeadYaw`, `HeadPitch`, `HeadRoll` | the head's rotation, radians |
//! | `LeftEyeYaw` … `RightEyeRoll` | eye rotations, radians: ferncap tracks no gaze angles and writes 0 |
//!
//! Rig blendshapes become ARKit columns by the rules of a mapping file
//! ([`crate::mapping`]), exactly as oscsink names them for VMC: without an entry, `eyeBlink_L`
//! is `EyeBlinkLeft`. A column no rig blendshape maps to is 0; when several map to one column
//! (an ICT rig's `browInnerUp_L` and `_R`, both renamed `BrowInnerUp` by a mapping), the
//! column is their mean. Rig blendshapes that map to no ARKit name are not written
//! ([`ArkitColumns::unmapped`] lists them).
//!
//! Head angles: ferncap's head space and ARKit's face space agree (right-handed, +Y up, the
//! face toward +Z, +X the subject's left). The rig transform's rotation is split as
//! `R = R_y(yaw) · R_x(pitch) · R_z(roll)`: yaw turns the face toward +X, pitch about +X
//! (positive looks down), roll about the facing axis.
//!
//! Timecodes: a state's own timecode where it has one (sub-frame `.000`); otherwise the label
//! of its time since the first frame at the export rate (`--fps`, else the rate of the first
//! two timestamps), with the sub-frame.

use std::io::{BufRead, Write};

use glam::{EulerRot, Quat};

use super::{Frame, Timeline};
use crate::mapping::{Mapping, Rule};
use crate::timecode::{Rate, Timecode};
use crate::{Error, Result};

/// The 52 ARKit blendshapes in Live Link Face's column order (ARKit's
/// `ARFaceAnchor.BlendShapeLocation`, first letter uppercased).
pub const ARKIT_BLENDSHAPES: [&str; 52] = [
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawLeft",
    "JawRight",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthLeft",
    "MouthRight",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
];

/// The rotation columns after the blendshapes, radians.
pub const ROTATION_COLUMNS: [&str; 9] = [
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
];

/// `BlendShapeCount`: 52 blendshapes and 9 rotations.
pub const VALUE_COUNT: usize = 61;

/// The header line (without the newline).
pub fn header() -> String {
    let mut h = String::from("Timecode,BlendShapeCount");
    for n in ARKIT_BLENDSHAPES.iter().chain(&ROTATION_COLUMNS) {
        h.push(',');
        h.push_str(n);
    }
    h
}

/// How the rig's blendshapes fill the 52 ARKit columns.
#[derive(Clone, Debug)]
pub struct ArkitColumns {
    /// Per column, the rig blendshapes (index, rule) that map to it.
    sources: Vec<Vec<(usize, Rule)>>,
    /// Rig blendshapes whose name maps to no ARKit column (dropped ones excluded).
    pub unmapped: Vec<String>,
}

impl ArkitColumns {
    /// Applies `mapping` to the rig names (in rig order).
    pub fn new(rig_names: &[String], mapping: &Mapping) -> Self {
        let mut sources = vec![Vec::new(); ARKIT_BLENDSHAPES.len()];
        let mut unmapped = Vec::new();
        for (i, n) in rig_names.iter().enumerate() {
            let Some(rule) = mapping.rule(n) else {
                continue;
            };
            match ARKIT_BLENDSHAPES.iter().position(|a| *a == rule.name) {
                Some(c) => sources[c].push((i, rule)),
                None => unmapped.push(n.clone()),
            }
        }
        ArkitColumns { sources, unmapped }
    }

    /// The rig blendshapes (names by index into the rig's) feeding ARKit column `c`.
    pub fn sources(&self, c: usize) -> impl Iterator<Item = usize> + '_ {
        self.sources[c].iter().map(|(i, _)| *i)
    }

    /// The columns that no rig blendshape maps to (written as 0).
    pub fn missing(&self) -> Vec<&'static str> {
        ARKIT_BLENDSHAPES
            .iter()
            .zip(&self.sources)
            .filter(|(_, s)| s.is_empty())
            .map(|(n, _)| *n)
            .collect()
    }

    /// Column `c`'s value for rig weights `w`: the mean of its sources' mapped values, 0
    /// without any.
    pub fn value(&self, c: usize, w: &[f32]) -> f32 {
        let s = &self.sources[c];
        if s.is_empty() {
            return 0.0;
        }
        s.iter().map(|(i, r)| r.apply(w[*i])).sum::<f32>() / s.len() as f32
    }
}

/// Head yaw, pitch, roll (radians) of a rotation: `R = R_y(yaw) R_x(pitch) R_z(roll)`.
pub fn head_angles(q: Quat) -> [f32; 3] {
    let (yaw, pitch, roll) = q.normalize().to_euler(EulerRot::YXZ);
    [yaw, pitch, roll]
}

/// The rotation of head angles (the inverse of [`head_angles`]).
pub fn rotation_from_angles(a: [f32; 3]) -> Quat {
    Quat::from_euler(EulerRot::YXZ, a[0], a[1], a[2])
}

/// The common frame rates a rate guessed from timestamps snaps to.
fn guess_rate(dt: f64) -> Rate {
    let fps = 1.0 / dt.max(1e-6);
    let candidates: [(u32, u32); 10] = [
        (24000, 1001),
        (24, 1),
        (25, 1),
        (30000, 1001),
        (30, 1),
        (50, 1),
        (60000, 1001),
        (60, 1),
        (100, 1),
        (120, 1),
    ];
    let nearest = candidates.iter().min_by(|a, b| {
        let da = (fps - a.0 as f64 / a.1 as f64).abs();
        let db = (fps - b.0 as f64 / b.1 as f64).abs();
        da.total_cmp(&db)
    });
    if let Some(&(n, d)) = nearest
        && (fps - n as f64 / d as f64).abs() < 0.02 * fps
    {
        return Rate { num: n, den: d };
    }
    Rate::new(fps.round().clamp(1.0, Rate::MAX_FPS as f64) as u32, 1)
        .unwrap_or(Rate { num: 30, den: 1 })
}

/// What [`write_csv`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvSummary {
    pub frames: u64,
    /// ARKit columns written as 0 (no rig blendshape maps to them).
    pub missing: Vec<&'static str>,
    /// Rig blendshapes not written (their mapped name is no ARKit name).
    pub unmapped: Vec<String>,
}

/// Streams a take's timeline into Live Link Face CSV (one state in memory at a time).
pub fn write_csv<R: BufRead, W: Write>(
    timeline: &mut Timeline<R>,
    mapping: &Mapping,
    rate: Option<Rate>,
    out: &mut W,
) -> Result<CsvSummary> {
    let cols = ArkitColumns::new(timeline.names(), mapping);
    let io = |e: std::io::Error| Error::invalid("CSV output", e.to_string());
    writeln!(out, "{}", header()).map_err(io)?;
    let mut line = String::with_capacity(1024);
    let mut pending: Option<Frame> = None;
    let mut rate = rate;
    let mut frames = 0u64;
    loop {
        let f = timeline.next_frame()?;
        if rate.is_none()
            && let (Some(a), Some(b)) = (&pending, &f)
        {
            rate = Some(guess_rate(b.time - a.time));
        }
        if let Some(p) = pending.take() {
            let r = rate.unwrap_or(Rate { num: 60, den: 1 });
            format_row(&p, &cols, r, &mut line);
            out.write_all(line.as_bytes()).map_err(io)?;
            frames += 1;
        }
        match f {
            Some(f) => pending = Some(f),
            None => break,
        }
    }
    out.flush().map_err(io)?;
    Ok(CsvSummary {
        frames,
        missing: cols.missing(),
        unmapped: cols.unmapped.clone(),
    })
}

fn format_row(f: &Frame, cols: &ArkitColumns, rate: Rate, line: &mut String) {
    use std::fmt::Write as _;
    line.clear();
    match f.timecode {
        Some(tc) => {
            let _ = write!(line, "{tc}.000");
        }
        None => {
            let x = f.time * rate.fps();
            let n = (x + 1e-6).floor().max(0.0);
            let sub = ((x - n) * 1000.0).round().clamp(0.0, 999.0) as u32;
            let tc = Timecode::from_frames(n as u64, rate, false);
            let _ = write!(line, "{tc}.{sub:03}");
        }
    }
    let _ = write!(line, ",{VALUE_COUNT}");
    for c in 0..ARKIT_BLENDSHAPES.len() {
        let _ = write!(line, ",{}", cols.value(c, &f.weights));
    }
    for a in head_angles(f.rotation) {
        let _ = write!(line, ",{a}");
    }
    line.push_str(",0,0,0,0,0,0\n");
}

/// One line of a Live Link Face CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvRow {
    /// As written, e.g. `10:00:00:12.000`.
    pub timecode: String,
    /// The 52 ARKit blendshapes, in [`ARKIT_BLENDSHAPES`] order.
    pub blendshapes: [f32; 52],
    /// Head yaw, pitch, roll, then left and right eye yaw, pitch, roll; radians.
    pub rotations: [f32; 9],
}

/// Reads Live Link Face CSV line by line, checking the header.
pub struct CsvReader<R> {
    reader: R,
    what: String,
    line: String,
    line_no: usize,
}

impl<R: BufRead> CsvReader<R> {
    /// Reads and checks the header line.
    pub fn new(mut reader: R, what: &str) -> Result<Self> {
        let mut line = String::new();
        reader
            .read_line(&mut line)
            .map_err(|e| Error::invalid(format!("CSV {what}"), e.to_string()))?;
        let got: Vec<&str> = line.trim_end().split(',').map(str::trim).collect();
        let want = header();
        let want: Vec<&str> = want.split(',').collect();
        if got != want {
            let at = got
                .iter()
                .zip(&want)
                .position(|(a, b)| a != b)
                .unwrap_or(got.len().min(want.len()));
            return Err(Error::invalid(
                format!("CSV {what}"),
                format!(
                    "not a Live Link Face header: column {} is {:?}, expected {:?}",
                    at + 1,
                    got.get(at).copied().unwrap_or(""),
                    want.get(at).copied().unwrap_or("(end of line)")
                ),
            ));
        }
        Ok(CsvReader {
            reader,
            what: what.to_string(),
            line,
            line_no: 1,
        })
    }

    /// The next row, `None` at the end.
    pub fn next_row(&mut self) -> Result<Option<CsvRow>> {
        loop {
            self.line.clear();
            let n = self
                .reader
                .read_line(&mut self.line)
                .map_err(|e| Error::invalid(format!("CSV {}", self.what), e.to_string()))?;
            if n == 0 {
                return Ok(None);
            }
            self.line_no += 1;
            if !self.line.trim().is_empty() {
                break;
            }
        }
        let err = |m: String| Error::invalid(format!("CSV {} line {}", self.what, self.line_no), m);
        let fields: Vec<&str> = self.line.trim_end().split(',').map(str::trim).collect();
        if fields.len() != 2 + VALUE_COUNT {
            return Err(err(format!(
                "{} columns, expected {}",
                fields.len(),
                2 + VALUE_COUNT
            )));
        }
        if fields[1] != VALUE_COUNT.to_string() {
            return Err(err(format!(
                "BlendShapeCount is {:?}, expected {VALUE_COUNT}",
                fields[1]
            )));
        }
        let mut values = [0.0f32; VALUE_COUNT];
        for (i, (v, s)) in values.iter_mut().zip(&fields[2..]).enumerate() {
            *v = s
                .parse::<f32>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    let name = ARKIT_BLENDSHAPES
                        .iter()
                        .chain(&ROTATION_COLUMNS)
                        .nth(i)
                        .copied()
                        .unwrap_or("?");
                    err(format!("{name} is {s:?}, not a finite number"))
                })?;
        }
        let mut blendshapes = [0.0; 52];
        blendshapes.copy_from_slice(&values[..52]);
        let mut rotations = [0.0; 9];
        rotations.copy_from_slice(&values[52..]);
        Ok(Some(CsvRow {
            timecode: fields[0].to_string(),
            blendshapes,
            rotations,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::take::TakeReader;

    #[test]
    fn header_has_the_live_link_face_columns() {
        let h = header();
        let cols: Vec<&str> = h.split(',').collect();
        assert_eq!(cols.len(), 2 + VALUE_COUNT);
        assert_eq!(
            &cols[..4],
            [
                "Timecode",
                "BlendShapeCount",
                "EyeBlinkLeft",
                "EyeLookDownLeft"
            ]
        );
        assert_eq!(cols[2 + 17], "JawOpen");
        assert_eq!(cols[2 + 51], "TongueOut");
        assert_eq!(cols[2 + 52], "HeadYaw");
        assert_eq!(cols[62], "RightEyeRoll");
        // Every ARKit name is the PerfectSync spelling of Apple's, and appears once.
        let mut seen = std::collections::HashSet::new();
        for n in ARKIT_BLENDSHAPES {
            let apple = format!("{}{}", n[..1].to_lowercase(), &n[1..]);
            assert_eq!(crate::mapping::perfect_sync_name(&apple), n);
            assert!(seen.insert(n));
        }
    }

    #[test]
    fn head_angles_invert() {
        for (y, p, r) in [
            (0.3f32, -0.2f32, 0.1f32),
            (-1.0, 0.5, -0.7),
            (0.0, 0.0, 0.0),
        ] {
            let q = rotation_from_angles([y, p, r]);
            let a = head_angles(q);
            assert!((a[0] - y).abs() < 1e-5 && (a[1] - p).abs() < 1e-5 && (a[2] - r).abs() < 1e-5);
        }
        // Yaw turns the face (+Z) toward +X, the subject's left.
        let f = rotation_from_angles([0.5, 0.0, 0.0]) * glam::Vec3::Z;
        assert!(f.x > 0.4);
        // Positive pitch looks down.
        let f = rotation_from_angles([0.0, 0.5, 0.0]) * glam::Vec3::Z;
        assert!(f.y < -0.4);
    }

    #[test]
    fn collisions_average_and_missing_columns_are_zero() {
        let names: Vec<String> = ["browInnerUp_L", "browInnerUp_R", "jawOpen", "extra"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let m = Mapping::parse(
            r#"{"browInnerUp_L": {"name": "BrowInnerUp"}, "browInnerUp_R": {"name": "BrowInnerUp"}}"#,
        )
        .unwrap();
        let c = ArkitColumns::new(&names, &m);
        let w = [0.2, 0.6, 0.5, 1.0];
        let brow = ARKIT_BLENDSHAPES
            .iter()
            .position(|n| *n == "BrowInnerUp")
            .unwrap();
        assert!((c.value(brow, &w) - 0.4).abs() < 1e-6);
        assert_eq!(c.value(17, &w), 0.5);
        assert_eq!(c.value(0, &w), 0.0);
        assert_eq!(c.unmapped, vec!["extra".to_string()]);
        assert_eq!(c.missing().len(), 50);
    }

    #[test]
    fn rows_round_trip_and_bad_csv_is_refused() {
        let rig = crate::rig::Rig::default_actor();
        let names = rig.blendshape_names();
        let mut text = String::new();
        for i in 0..5u64 {
            let rec = crate::state::StateRecord {
                frame: i,
                pts_ns: Some(i * 16_666_667),
                timecode: None,
                weights: names
                    .iter()
                    .enumerate()
                    .map(|(j, n)| (n.clone(), (i as f32 * 0.1 + j as f32 * 0.013) % 1.0))
                    .collect(),
                rotation: rotation_from_angles([0.1, -0.05, 0.02 * i as f32]).to_array(),
                translation_mm: [0.0; 3],
                confidence: 1.0,
                tracking: true,
            };
            text.push_str(&rec.to_line());
        }
        let mut tl = Timeline::new(
            TakeReader::new(text.as_bytes(), "t"),
            &rig,
            Default::default(),
        );
        let mut out = Vec::new();
        let s = write_csv(&mut tl, &Mapping::default(), None, &mut out).unwrap();
        assert_eq!(s.frames, 5);
        assert!(s.unmapped.is_empty());
        let csv = String::from_utf8(out).unwrap();
        let mut r = CsvReader::new(csv.as_bytes(), "x").unwrap();
        let mut rows = Vec::new();
        while let Some(row) = r.next_row().unwrap() {
            rows.push(row);
        }
        assert_eq!(rows.len(), 5);
        // 60 fps guessed from the timestamps.
        assert_eq!(rows[3].timecode, "00:00:00:03.000");
        let jaw = names.iter().position(|n| n == "jawOpen").unwrap();
        let expect = (0.3f32 + jaw as f32 * 0.013) % 1.0;
        assert!((rows[3].blendshapes[17] - expect).abs() < 1e-6);
        assert!((rows[4].rotations[2] - 0.08).abs() < 1e-5);
        assert_eq!(rows[4].rotations[3..], [0.0; 6]);
        assert!(CsvReader::new("Timecode,Foo\n".as_bytes(), "x").is_err());
        let short = format!("{}\n10:00:00:00.000,61,0.5\n", header());
        let mut r = CsvReader::new(short.as_bytes(), "x").unwrap();
        assert!(r.next_row().unwrap_err().to_string().contains("columns"));
    }
}
