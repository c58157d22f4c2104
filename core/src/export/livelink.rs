//! Epic's Live Link Face CSV: what the Live Link Face app records, and what Unreal, Blender and
//! Maya importers read.
//!
//! One header line, then one line per frame:
//!
//! | column | content |
//! |---|---|
//! | `Timecode` | `HH:MM:SS:FF.mmm`: the SMPTE timecode and the sub-frame in thousandths |
//! | `BlendShapeCount` | `61`: the values that follow |
//! | the 52 ARKit blendshapes | `EyeBlinkLeft` … `TongueOut` in the app's order ([`ARKIT_BLENDSHAPES`]), 0–1 |
//! | `HeadYaw`, `HeadPitch`, `HeadRoll` | the head's rotation, radians |
//! | `LeftEyeYaw` … `RightEyeRoll` | the eyeballs' rotations, radians |
//!
//! The column order is the app's, byte for byte: ARKit's order except that the app writes
//! `JawRight` before `JawLeft` and `MouthRight` before `MouthLeft`. The reader finds the
//! columns by name, so files in either order read (and `BlendshapeCount`, as some versions
//! spell it).
//!
//! Rig blendshapes become ARKit columns by the rules of a mapping file
//! ([`crate::mapping`]), exactly as oscsink names them for VMC: without an entry, `eyeBlink_L`
//! is `EyeBlinkLeft`. A column no rig blendshape maps to is 0; when several map to one column
//! (an ICT rig's `browInnerUp_L` and `_R`, both renamed `BrowInnerUp` by a mapping), the
//! column is their mean. Rig blendshapes that map to no ARKit name are not written
//! ([`ArkitColumns::unmapped`] lists them).
//!
//! ## Angles
//!
//! Live Link Face's angles follow from its recordings (six public takes, fitted by
//! `tests/scripts/llf_angles.py`; the relations are checked in
//! `eye_angles_follow_live_link_face_recordings`): the eye angles are radians (about 0.60 rad of
//! yaw and 0.5 rad of pitch per unit of `EyeLook*` weight); `LeftEye*` move with the
//! `…Right` look shapes and `RightEye*` with the `…Left` ones; yaw is negative when those
//! shapes look toward the subject's left; pitch is positive looking down; and the three
//! angles of an eye are exactly `R = R_x(pitch) · R_y(−yaw) · R_z(roll)` of a torsion-free
//! eye rotation (so roll ≈ yaw · pitch). In ferncap's head space (right-handed, +Y up, face
//! toward +Z, +X the subject's left) that is [`llf_angles`]: the angles of the subject's
//! *right* eye (`eyeLook*_R`) go to `LeftEye*`, those of the left eye to `RightEye*`.
//!
//! Eye rotations come from the gaze the `eyeLook*` weights mean ([`crate::rig::gaze`], as
//! oscsink's VMC eye bones): a rig without `eyeLook{In,Out,Up,Down}_{L,R}` shapes writes 0.
//! ferncap's gaze model turns an eye 30° (0.52 rad) per unit of `eyeLookIn/Out`, 25° up and
//! 30° down; the columns are that model's angles, not rescaled to the app's.
//!
//! The head angles are the rig transform's rotation (head → camera rig; identity: the head at
//! its nominal place, looking along the rig's +Z) split by the same convention as the eyes,
//! [`llf_angles`]: positive `HeadYaw` turns the face toward the subject's right, positive
//! `HeadPitch` looks down, positive `HeadRoll` lifts the subject's left ear. No public
//! recording with head rotation was at hand to check the head against; the app computes head
//! and eye angles alike, so the head follows the eyes.
//!
//! Timecodes: a state's own timecode where it has one (sub-frame `.000`); otherwise the label
//! of its time since the first frame at the export rate (`--fps`, else the rate of the first
//! two timestamps), with the sub-frame.

use std::io::{BufRead, Write};

use glam::{EulerRot, Quat};

use super::{Frame, Timeline};
use crate::mapping::{Mapping, Rule};
use crate::rig::gaze::{Eye, GazeShapes, eye_angles};
use crate::timecode::{Rate, Timecode};
use crate::{Error, Result};

/// The 52 ARKit blendshapes in Live Link Face's column order (ARKit's
/// `ARFaceAnchor.BlendShapeLocation`, first letter uppercased; the app writes `JawRight`
/// before `JawLeft` and `MouthRight` before `MouthLeft`).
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
    "JawRight",
    "JawLeft",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthRight",
    "MouthLeft",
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

/// Live Link Face's yaw, pitch, roll (radians) of a rotation in ferncap's head space:
/// `q = R_x(pitch) · R_y(−yaw) · R_z(roll)` (see the module documentation). Used for the head
/// and for each eye.
pub fn llf_angles(q: Quat) -> [f32; 3] {
    let (pitch, minus_yaw, roll) = q.normalize().to_euler(EulerRot::XYZ);
    [-minus_yaw, pitch, roll]
}

/// The rotation of Live Link Face angles (the inverse of [`llf_angles`]).
pub fn rotation_from_llf_angles(a: [f32; 3]) -> Quat {
    Quat::from_euler(EulerRot::XYZ, a[1], -a[0], a[2])
}

/// The head angles of a rig transform's rotation ([`llf_angles`]).
pub fn head_angles(q: Quat) -> [f32; 3] {
    llf_angles(q)
}

/// The rotation of head angles (the inverse of [`head_angles`]).
pub fn rotation_from_angles(a: [f32; 3]) -> Quat {
    rotation_from_llf_angles(a)
}

/// The eye columns of a rig: its gaze shapes, when it has any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EyeColumns {
    /// The subject's left and right eye (`eyeLook*_L`, `eyeLook*_R`).
    shapes: Option<[GazeShapes; 2]>,
}

impl EyeColumns {
    /// Finds `eyeLook{In,Out,Up,Down}_{L,R}` among the rig's names (in rig order).
    pub fn new(rig_names: &[String]) -> Self {
        let s = [
            GazeShapes::find(rig_names, Eye::Left),
            GazeShapes::find(rig_names, Eye::Right),
        ];
        EyeColumns {
            shapes: (s != [GazeShapes::default(); 2]).then_some(s),
        }
    }

    /// Whether the rig has gaze shapes (otherwise the eye columns are 0).
    pub fn tracked(&self) -> bool {
        self.shapes.is_some()
    }

    /// `LeftEyeYaw, LeftEyePitch, LeftEyeRoll, RightEyeYaw, RightEyePitch, RightEyeRoll` for
    /// rig weights `w`: Live Link Face's `LeftEye*` is the subject's right eye.
    pub fn values(&self, w: &[f32]) -> [f32; 6] {
        let Some(s) = &self.shapes else {
            return [0.0; 6];
        };
        let angles =
            |k: usize, eye: Eye| llf_angles(crate::rig::gaze::rotation(eye_angles(&s[k], eye, w)));
        let (l, r) = (angles(1, Eye::Right), angles(0, Eye::Left));
        [l[0], l[1], l[2], r[0], r[1], r[2]]
    }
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
    /// Whether the eye angles come from the rig's gaze shapes (false: written as 0).
    pub eyes: bool,
}

/// Streams a take's timeline into Live Link Face CSV (one state in memory at a time).
pub fn write_csv<R: BufRead, W: Write>(
    timeline: &mut Timeline<R>,
    mapping: &Mapping,
    rate: Option<Rate>,
    out: &mut W,
) -> Result<CsvSummary> {
    let cols = ArkitColumns::new(timeline.names(), mapping);
    let eyes = EyeColumns::new(timeline.names());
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
            format_row(&p, &cols, &eyes, r, &mut line);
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
        eyes: eyes.tracked(),
    })
}

fn format_row(f: &Frame, cols: &ArkitColumns, eyes: &EyeColumns, rate: Rate, line: &mut String) {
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
    for a in head_angles(f.rotation)
        .into_iter()
        .chain(eyes.values(&f.weights))
    {
        let _ = write!(line, ",{a}");
    }
    line.push('\n');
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

/// Reads Live Link Face CSV line by line, checking the header. Columns are found by name
/// (the app's order or ARKit's), every one of the 63 must be there once.
pub struct CsvReader<R> {
    reader: R,
    what: String,
    line: String,
    line_no: usize,
    /// Field index of `Timecode`, `BlendShapeCount`, then of each value in
    /// [`ARKIT_BLENDSHAPES`] + [`ROTATION_COLUMNS`] order.
    timecode: usize,
    count: usize,
    values: [usize; VALUE_COUNT],
}

impl<R: BufRead> CsvReader<R> {
    /// Reads and checks the header line.
    pub fn new(mut reader: R, what: &str) -> Result<Self> {
        let mut line = String::new();
        reader
            .read_line(&mut line)
            .map_err(|e| Error::invalid(format!("CSV {what}"), e.to_string()))?;
        let err = |m: String| Error::invalid(format!("CSV {what}"), m);
        let got: Vec<&str> = line
            .trim_start_matches('\u{feff}')
            .trim_end()
            .split(',')
            .map(str::trim)
            .collect();
        let find = |name: &str| -> Result<usize> {
            let mut at = got
                .iter()
                .enumerate()
                .filter(|(_, g)| g.eq_ignore_ascii_case(name));
            match (at.next(), at.next()) {
                (Some((i, _)), None) => Ok(i),
                (Some(_), Some(_)) => Err(err(format!("column {name} appears twice"))),
                (None, _) => Err(err(format!(
                    "not a Live Link Face header: no {name} column (the header has {} columns: {})",
                    got.len(),
                    got.iter().take(4).copied().collect::<Vec<_>>().join(",")
                ))),
            }
        };
        let timecode = find("Timecode")?;
        let count = find("BlendShapeCount")?;
        let mut values = [0usize; VALUE_COUNT];
        for (v, name) in values
            .iter_mut()
            .zip(ARKIT_BLENDSHAPES.iter().chain(&ROTATION_COLUMNS))
        {
            *v = find(name)?;
        }
        if got.len() != 2 + VALUE_COUNT {
            let known = |g: &&str| {
                g.eq_ignore_ascii_case("Timecode")
                    || g.eq_ignore_ascii_case("BlendShapeCount")
                    || ARKIT_BLENDSHAPES
                        .iter()
                        .chain(&ROTATION_COLUMNS)
                        .any(|n| g.eq_ignore_ascii_case(n))
            };
            let extra: Vec<&str> = got.iter().filter(|g| !known(g)).copied().collect();
            return Err(err(format!(
                "{} columns, expected {}: unknown {}",
                got.len(),
                2 + VALUE_COUNT,
                extra.join(", ")
            )));
        }
        Ok(CsvReader {
            reader,
            what: what.to_string(),
            line,
            line_no: 1,
            timecode,
            count,
            values,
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
        if fields[self.count] != VALUE_COUNT.to_string() {
            return Err(err(format!(
                "BlendShapeCount is {:?}, expected {VALUE_COUNT}",
                fields[self.count]
            )));
        }
        let mut values = [0.0f32; VALUE_COUNT];
        for (i, (v, &at)) in values.iter_mut().zip(&self.values).enumerate() {
            let s = fields[at];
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
            timecode: fields[self.timecode].to_string(),
            blendshapes,
            rotations,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::take::TakeReader;

    /// The header of a Live Link Face recording, as the app writes it.
    const APP_HEADER: &str = "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,\
        EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,EyeSquintLeft,EyeWideLeft,EyeBlinkRight,\
        EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,EyeSquintRight,\
        EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,\
        MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,\
        MouthDimpleLeft,MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,\
        MouthRollUpper,MouthShrugLower,MouthShrugUpper,MouthPressLeft,MouthPressRight,\
        MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,MouthUpperUpRight,BrowDownLeft,\
        BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,CheekSquintLeft,\
        CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,\
        LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll";

    #[test]
    fn header_has_the_live_link_face_columns() {
        assert_eq!(header(), APP_HEADER);
        let h = header();
        let cols: Vec<&str> = h.split(',').collect();
        assert_eq!(cols.len(), 2 + VALUE_COUNT);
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
    fn columns_are_read_by_name() {
        // ARKit's own order (JawLeft before JawRight), BlendshapeCount spelt as some versions
        // of the app do: the values land by name.
        let arkit_order = APP_HEADER
            .replace("JawRight,JawLeft", "JawLeft,JawRight")
            .replace("BlendShapeCount", "BlendshapeCount");
        let mut row = vec!["10:00:00:01.500".to_string(), "61".to_string()];
        row.extend((0..VALUE_COUNT).map(|i| format!("{}", i as f32 / 100.0)));
        let text = format!("{arkit_order}\n{}\n", row.join(","));
        let mut r = CsvReader::new(text.as_bytes(), "x").unwrap();
        let got = r.next_row().unwrap().unwrap();
        let col = |n: &str| ARKIT_BLENDSHAPES.iter().position(|a| *a == n).unwrap();
        // In the file, column 2 + 15 is JawLeft (0.15) and 2 + 16 JawRight (0.16).
        assert_eq!(got.blendshapes[col("JawLeft")], 0.15);
        assert_eq!(got.blendshapes[col("JawRight")], 0.16);
        assert_eq!(got.blendshapes[col("JawOpen")], 0.17);
        assert_eq!(got.rotations[8], 0.60);
        assert_eq!(got.timecode, "10:00:00:01.500");
        // A missing, doubled or unknown column is refused by name.
        let missing = APP_HEADER.replace(",TongueOut", "");
        let e = CsvReader::new(missing.as_bytes(), "x").err().unwrap();
        assert!(e.to_string().contains("no TongueOut column"), "{e}");
        let doubled = APP_HEADER.replace("JawOpen", "JawLeft");
        let e = CsvReader::new(doubled.as_bytes(), "x").err().unwrap();
        assert!(e.to_string().contains("JawLeft appears twice"), "{e}");
        let extra = format!("{APP_HEADER},Extra");
        let e = CsvReader::new(extra.as_bytes(), "x").err().unwrap();
        assert!(e.to_string().contains("unknown Extra"), "{e}");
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
            // R = R_x(pitch) · R_y(−yaw) · R_z(roll)
            let m = Quat::from_rotation_x(p) * Quat::from_rotation_y(-y) * Quat::from_rotation_z(r);
            assert!(q.dot(m).abs() > 1.0 - 1e-6);
        }
        // Positive yaw turns the face (+Z) toward −X, the subject's right.
        let f = rotation_from_angles([0.5, 0.0, 0.0]) * glam::Vec3::Z;
        assert!(f.x < -0.4);
        // Positive pitch looks down.
        let f = rotation_from_angles([0.0, 0.5, 0.0]) * glam::Vec3::Z;
        assert!(f.y < -0.4);
        // Positive roll lifts the subject's left ear (+X).
        let f = rotation_from_angles([0.0, 0.0, 0.5]) * glam::Vec3::X;
        assert!(f.y > 0.4);
    }

    /// What six public Live Link Face recordings show (tests/scripts/llf_angles.py fits them):
    /// `LeftEyeYaw ≈ −0.60 (EyeLookInRight − EyeLookOutRight)`,
    /// `RightEyeYaw ≈ −0.60 (EyeLookOutLeft − EyeLookInLeft)`, each eye's pitch
    /// `≈ −0.5 (EyeLookUp − EyeLookDown)`, and `R_x(pitch) R_y(−yaw) R_z(roll)` of each eye's
    /// angles is torsion-free, `R_y(a) R_x(b)`, to 1e-5 (roll ≈ yaw · pitch).
    #[test]
    fn eye_angles_follow_live_link_face_recordings() {
        let names: Vec<String> = ["jawOpen", "eyeLookIn_L", "eyeLookOut_L", "eyeLookUp_L"]
            .iter()
            .chain(&[
                "eyeLookDown_L",
                "eyeLookIn_R",
                "eyeLookOut_R",
                "eyeLookUp_R",
            ])
            .chain(&["eyeLookDown_R"])
            .map(|s| s.to_string())
            .collect();
        let eyes = EyeColumns::new(&names);
        assert!(eyes.tracked());
        assert!(!EyeColumns::new(&names[..1]).tracked());
        assert_eq!(EyeColumns::new(&names[..1]).values(&[0.7]), [0.0; 6]);
        let cols = ArkitColumns::new(&names, &Mapping::default());
        let col = |n: &str| ARKIT_BLENDSHAPES.iter().position(|a| *a == n).unwrap();
        for w in [
            [0.0, 0.0, 0.4, 0.3, 0.0, 0.4, 0.0, 0.3, 0.0], // looking to the subject's left, up
            [0.0, 0.3, 0.0, 0.0, 0.5, 0.0, 0.3, 0.0, 0.5], // to the right, down
            [0.0, 0.2, 0.0, 0.0, 0.2, 0.2, 0.0, 0.0, 0.2], // converging, down
        ] {
            let v = eyes.values(&w);
            let c = |n: &str| cols.value(col(n), &w);
            let (hr, hl) = (
                c("EyeLookInRight") - c("EyeLookOutRight"),
                c("EyeLookOutLeft") - c("EyeLookInLeft"),
            );
            let (vr, vl) = (
                c("EyeLookUpRight") - c("EyeLookDownRight"),
                c("EyeLookUpLeft") - c("EyeLookDownLeft"),
            );
            // the app's slopes are −0.60 and −0.5 rad; ferncap's gaze model turns 30°
            // horizontally, 25° up and 30° down per unit
            let slope = |angle: f32, shapes: f32| angle / shapes;
            for (angle, shapes) in [(v[0], hr), (v[3], hl)] {
                if shapes.abs() > 0.05 {
                    let k = slope(angle, shapes);
                    assert!((-0.56..-0.45).contains(&k), "yaw slope {k}: {v:?}");
                }
            }
            for (angle, shapes) in [(v[1], vr), (v[4], vl)] {
                let k = slope(angle, shapes);
                assert!((-0.56..-0.40).contains(&k), "pitch slope {k}: {v:?}");
            }
            for e in [&v[..3], &v[3..]] {
                // torsion-free: R_x(p) R_y(−y) R_z(r) = R_y(a) R_x(b)
                let q = rotation_from_llf_angles([e[0], e[1], e[2]]);
                let (_, _, twist) = q.to_euler(EulerRot::YXZ);
                assert!(twist.abs() < 1e-5, "twist {twist}: {e:?}");
                assert!((e[2] - e[0] * e[1]).abs() < 0.1 * (e[0] * e[1]).abs() + 1e-4);
            }
        }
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
