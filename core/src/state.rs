//! The face state S = (a, r, t) (§4) and the JSON-lines take format.
//!
//! `a` are the blend weights, one per blendshape of the rig; `r` is the rotation and `t` the
//! translation (mm) of the rig transform T: a head point x is at `R(r) x + t` in the camera
//! rig. T = identity is the head at the rig's nominal position.
//!
//! The state stream between elements (`application/x-ferncap-state`) and a take file
//! (`take.jsonl`) hold one [`StateRecord`] per line:
//!
//! ```json
//! {"frame":12,"pts_ns":200000000,"weights":{"jawOpen":0.52,"eyeBlink_L":0.0},
//!  "rotation":[0.0,0.01,0.0,0.99995],"translation_mm":[0.3,-1.2,0.8],
//!  "confidence":0.93,"tracking":true}
//! ```
//!
//! `weights` keeps the rig's blendshape order; `rotation` is a unit quaternion (x, y, z, w).
//! The optional `timecode` (after `pts_ns`) is the frame's SMPTE timecode,
//! `{"smpte":"10:00:00:12","rate":[30,1]}` ([`crate::timecode`]); lines without it load as
//! before.

use glam::{Quat, Vec3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::timecode::Timecode;
use crate::{Error, Result};

/// A face state: blend weights and the rig transform.
#[derive(Debug, PartialEq)]
pub struct FaceState {
    pub weights: Vec<f32>,
    /// Unit quaternion, head → rig.
    pub rotation: Quat,
    /// mm.
    pub translation: Vec3,
}

impl Clone for FaceState {
    fn clone(&self) -> Self {
        FaceState {
            weights: self.weights.clone(),
            rotation: self.rotation,
            translation: self.translation,
        }
    }

    /// Reuses the weight buffer (the derived `clone_from` would reallocate it).
    fn clone_from(&mut self, source: &Self) {
        self.weights.clone_from(&source.weights);
        self.rotation = source.rotation;
        self.translation = source.translation;
    }
}

impl FaceState {
    /// Neutral expression at the identity transform.
    pub fn neutral(blendshapes: usize) -> Self {
        FaceState {
            weights: vec![0.0; blendshapes],
            rotation: Quat::IDENTITY,
            translation: Vec3::ZERO,
        }
    }

    /// The rig transform as a pose (head → rig).
    pub fn pose(&self) -> crate::camera::Pose {
        crate::camera::Pose::from_quat(self.rotation, self.translation)
    }

    /// Length of the flat regression vector: |B| + 4 + 3.
    pub fn dim(blendshapes: usize) -> usize {
        blendshapes + 7
    }

    /// Writes `[a.., qx, qy, qz, qw, tx, ty, tz]` into `out`.
    pub fn to_flat(&self, out: &mut [f32]) {
        let b = self.weights.len();
        out[..b].copy_from_slice(&self.weights);
        out[b..b + 4].copy_from_slice(&self.rotation.to_array());
        out[b + 4..b + 7].copy_from_slice(&self.translation.to_array());
    }

    /// Reads a flat vector (see [`Self::to_flat`]); the quaternion is normalised.
    pub fn from_flat(v: &[f32]) -> Self {
        let mut s = FaceState::neutral(0);
        s.set_from_flat(v);
        s
    }

    /// [`Self::from_flat`] into an existing state, reusing its weight buffer (no allocation
    /// when the blendshape count is unchanged).
    pub fn set_from_flat(&mut self, v: &[f32]) {
        let f = Flat(v);
        self.weights.clear();
        self.weights.extend_from_slice(f.weights());
        self.rotation = f.rotation();
        self.translation = f.translation();
    }
}

/// A flat state vector `[a.., qx, qy, qz, qw, tx, ty, tz]` ([`FaceState::to_flat`]) read in
/// place: its parts without copying. The slice must hold at least the 7 pose values.
#[derive(Clone, Copy, Debug)]
pub struct Flat<'a>(pub &'a [f32]);

impl<'a> Flat<'a> {
    /// Index of the quaternion's first value (= the blendshape count).
    #[inline]
    pub fn pose_start(len: usize) -> usize {
        len - 7
    }

    /// The blend weights a.
    #[inline]
    pub fn weights(self) -> &'a [f32] {
        &self.0[..Self::pose_start(self.0.len())]
    }

    /// The quaternion's four values as stored (x, y, z, w; not normalised).
    #[inline]
    pub fn quat(self) -> &'a [f32] {
        let b = Self::pose_start(self.0.len());
        &self.0[b..b + 4]
    }

    /// The rotation, normalised.
    #[inline]
    pub fn rotation(self) -> Quat {
        let q = self.quat();
        Quat::from_xyzw(q[0], q[1], q[2], q[3]).normalize()
    }

    /// The translation, mm.
    #[inline]
    pub fn translation(self) -> Vec3 {
        let b = Self::pose_start(self.0.len()) + 4;
        Vec3::new(self.0[b], self.0[b + 1], self.0[b + 2])
    }
}

/// The quaternion's four values of a flat state vector, to write in place.
#[inline]
pub fn flat_quat_mut(v: &mut [f32]) -> &mut [f32] {
    let b = Flat::pose_start(v.len());
    &mut v[b..b + 4]
}

/// One line of a take / one buffer of the state stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateRecord {
    pub frame: u64,
    /// Presentation time in ns, when the frame had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pts_ns: Option<u64>,
    /// SMPTE timecode of the frame, when known (takes written before timecodes have none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timecode: Option<Timecode>,
    /// Blend weights by blendshape name, in rig order.
    #[serde(serialize_with = "ser_weights", deserialize_with = "de_weights")]
    pub weights: Vec<(String, f32)>,
    /// Unit quaternion (x, y, z, w).
    pub rotation: [f32; 4],
    pub translation_mm: [f32; 3],
    /// In [0, 1]: how much the parallel regressions agreed (1 for ground truth).
    pub confidence: f32,
    /// False on frames where tracking was lost and re-initialised.
    pub tracking: bool,
}

fn ser_weights<S: Serializer>(w: &[(String, f32)], s: S) -> std::result::Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(w.len()))?;
    for (k, v) in w {
        m.serialize_entry(k, v)?;
    }
    m.end()
}

fn de_weights<'de, D: Deserializer<'de>>(
    d: D,
) -> std::result::Result<Vec<(String, f32)>, D::Error> {
    struct V;
    impl<'de> serde::de::Visitor<'de> for V {
        type Value = Vec<(String, f32)>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a map of blendshape name to weight")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            mut a: A,
        ) -> std::result::Result<Self::Value, A::Error> {
            let mut out = Vec::new();
            while let Some((k, v)) = a.next_entry::<String, f32>()? {
                out.push((k, v));
            }
            Ok(out)
        }
    }
    d.deserialize_map(V)
}

impl StateRecord {
    /// A record for `state`, naming weights with `names` (same order and length).
    pub fn new(
        frame: u64,
        pts_ns: Option<u64>,
        names: &[String],
        state: &FaceState,
        confidence: f32,
        tracking: bool,
    ) -> Self {
        StateRecord {
            frame,
            pts_ns,
            timecode: None,
            weights: names
                .iter()
                .cloned()
                .zip(state.weights.iter().copied())
                .collect(),
            rotation: state.rotation.to_array(),
            translation_mm: state.translation.to_array(),
            confidence,
            tracking,
        }
    }

    /// The state, with weights in the order of `names`; a name the record lacks is an error.
    pub fn state(&self, names: &[String]) -> Result<FaceState> {
        let mut weights = vec![0.0; names.len()];
        for (i, n) in names.iter().enumerate() {
            weights[i] = self
                .weights
                .iter()
                .find(|(k, _)| k == n)
                .map(|(_, v)| *v)
                .ok_or_else(|| {
                    Error::invalid("state", format!("frame {} has no weight {n:?}", self.frame))
                })?;
        }
        Ok(FaceState {
            weights,
            rotation: self.rotation_quat(),
            translation: Vec3::from_array(self.translation_mm),
        })
    }

    /// The state in the record's own weight order.
    pub fn state_in_record_order(&self) -> FaceState {
        FaceState {
            weights: self.weights.iter().map(|(_, v)| *v).collect(),
            rotation: self.rotation_quat(),
            translation: Vec3::from_array(self.translation_mm),
        }
    }

    pub fn names(&self) -> Vec<String> {
        self.weights.iter().map(|(k, _)| k.clone()).collect()
    }

    fn rotation_quat(&self) -> Quat {
        Quat::from_array(self.rotation).normalize()
    }

    /// One JSON line, with the trailing newline.
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Parses one JSON line (surrounding white space allowed) of at most
    /// [`MAX_LINE_BYTES`].
    pub fn from_line(line: &str) -> Result<Self> {
        if line.len() > MAX_LINE_BYTES {
            return Err(Error::invalid(
                "state record",
                format!(
                    "is {} bytes long; a state line may be at most {MAX_LINE_BYTES} bytes",
                    line.len()
                ),
            ));
        }
        let r: StateRecord = serde_json::from_str(line.trim())
            .map_err(|e| Error::invalid("state record", e.to_string()))?;
        if r.weights.iter().any(|(_, v)| !v.is_finite())
            || r.rotation
                .iter()
                .chain(&r.translation_mm)
                .any(|v| !v.is_finite())
            || !r.confidence.is_finite()
        {
            return Err(Error::invalid(
                "state record",
                format!("frame {} has a non-finite value", r.frame),
            ));
        }
        Ok(r)
    }
}

/// The longest state line, bytes (a line of a 53-blendshape rig is about 2 KB; 4096
/// blendshapes with long names fit).
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Reads a take file (JSON lines), strictly: every non-blank line must be a valid record of
/// at most [`MAX_LINE_BYTES`]; the error names the line. Only regular files are read, line by
/// line, so the memory used follows the records, not the longest garbage.
pub fn read_take(path: &std::path::Path) -> Result<Vec<StateRecord>> {
    use std::io::BufRead;
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "is not a regular file (a folder, device or pipe): cannot be read as a take",
            ),
        ));
    }
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = std::io::BufReader::new(file);
    let mut out = Vec::new();
    let mut line = Vec::new();
    for n in 1.. {
        line.clear();
        let read = std::io::Read::take(&mut reader, MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut line)
            .map_err(|e| Error::io(path, e))?;
        if read == 0 {
            break;
        }
        let at = || format!("{} line {n}", path.display());
        if line.len() > MAX_LINE_BYTES && !line.ends_with(b"\n") {
            return Err(Error::invalid(
                at(),
                format!("is longer than the {MAX_LINE_BYTES} bytes a state line may have"),
            ));
        }
        let text = std::str::from_utf8(&line)
            .map_err(|e| Error::invalid(at(), format!("is not UTF-8 text: {e}")))?;
        if text.trim().is_empty() {
            continue;
        }
        out.push(StateRecord::from_line(text).map_err(|e| Error::invalid(at(), e.to_string()))?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_round_trip_keeps_order() {
        let names = vec![
            "jawOpen".to_string(),
            "eyeBlink_L".to_string(),
            "aaa".to_string(),
        ];
        let s = FaceState {
            weights: vec![0.5, 0.25, 1.0],
            rotation: Quat::from_rotation_y(0.1),
            translation: Vec3::new(1.0, 2.0, 3.0),
        };
        let r = StateRecord::new(7, Some(1000), &names, &s, 0.9, true);
        let line = r.to_line();
        assert!(line.ends_with('\n'));
        assert!(line.find("jawOpen").unwrap() < line.find("aaa").unwrap());
        let back = StateRecord::from_line(&line).unwrap();
        assert_eq!(back, r);
        let st = back.state(&names).unwrap();
        assert!((st.rotation.dot(s.rotation) - 1.0).abs() < 1e-6);
        assert!(back.state(&["missing".to_string()]).is_err());
        assert!(StateRecord::from_line("{\"frame\":1}").is_err());
    }

    #[test]
    fn flat_round_trip() {
        let s = FaceState {
            weights: vec![0.1, 0.2],
            rotation: Quat::from_rotation_x(0.2),
            translation: Vec3::new(4.0, 5.0, 6.0),
        };
        let mut v = vec![0.0; FaceState::dim(2)];
        s.to_flat(&mut v);
        let b = FaceState::from_flat(&v);
        assert_eq!(b.weights, s.weights);
        assert!((b.rotation.dot(s.rotation) - 1.0).abs() < 1e-6);
        assert_eq!(b.translation, s.translation);
    }
}
