//! Calibration I/O: camera-rig JSON and OpenCV FileStorage files (YAML and JSON).
//!
//! An OpenCV file describes one camera with the keys `calibrateCamera` users write:
//! `camera_matrix` (3×3), `distortion_coefficients` (4, 5, 8, 12 or 14 values; only k1, k2, p1,
//! p2, k3 are modelled, so higher terms must be zero), `image_width` and `image_height`.
//! For use in a camera rig it must also give its pose, rig → camera: a rotation as `R` or
//! `rotation_matrix` (3×3) or `rvec` (Rodrigues, 3 values), and a translation in mm as `T`,
//! `translation_vector` or `tvec`. An optional `camera_name` names it; otherwise the file stem
//! does.

use std::path::Path;

use glam::{Mat3, Quat, Vec3};
use serde_json::Value;

use super::{Camera, CameraRig, Intrinsics, Pose};
use crate::{Error, Result};

/// One camera read from an OpenCV FileStorage file.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenCvCamera {
    pub name: Option<String>,
    pub intrinsics: Intrinsics,
    /// Rig → camera, when the file has `R`/`T` (or equivalents).
    pub pose: Option<Pose>,
}

/// Reads a calibration or camera-rig file: a regular file of at most
/// [`crate::limits::MAX_CONFIG_BYTES`].
fn read(path: &Path) -> Result<String> {
    crate::limits::read_text(path, crate::limits::MAX_CONFIG_BYTES, "calibration file")
}

/// The most YAML nodes (scalars, sequences, maps) an OpenCV file may have: a calibration has
/// a few dozen.
const MAX_YAML_NODES: usize = 100_000;
/// The deepest nesting of YAML sequences and maps (a calibration nests two levels).
const MAX_YAML_DEPTH: usize = 64;

/// Counts the YAML events of a document without building it: anchors and aliases are
/// refused (an alias is a reference that the loader expands by copying, so a small file of
/// nested aliases expands exponentially), and so are too many nodes or too deep nesting.
#[derive(Default)]
struct YamlBudget {
    nodes: usize,
    depth: usize,
    error: Option<String>,
}

impl yaml_rust2::parser::MarkedEventReceiver for YamlBudget {
    fn on_event(&mut self, ev: yaml_rust2::Event, mark: yaml_rust2::scanner::Marker) {
        use yaml_rust2::Event;
        if self.error.is_some() {
            return;
        }
        let at = format!("line {} column {}", mark.line(), mark.col() + 1);
        let anchored = match &ev {
            Event::Alias(_) => {
                self.error = Some(format!("uses a YAML alias ({at}); OpenCV files have none"));
                return;
            }
            Event::Scalar(_, _, anchor, _)
            | Event::SequenceStart(anchor, _)
            | Event::MappingStart(anchor, _) => *anchor != 0,
            _ => false,
        };
        if anchored {
            self.error = Some(format!("uses a YAML anchor ({at}); OpenCV files have none"));
            return;
        }
        match ev {
            Event::Scalar(..) => self.nodes += 1,
            Event::SequenceStart(..) | Event::MappingStart(..) => {
                self.nodes += 1;
                self.depth += 1;
                if self.depth > MAX_YAML_DEPTH {
                    self.error = Some(format!("nests deeper than {MAX_YAML_DEPTH} levels ({at})"));
                }
            }
            Event::SequenceEnd | Event::MappingEnd => self.depth = self.depth.saturating_sub(1),
            _ => {}
        }
        if self.nodes > MAX_YAML_NODES {
            self.error = Some(format!("has more than {MAX_YAML_NODES} YAML nodes"));
        }
    }
}

/// Converts OpenCV's YAML dialect to a JSON value. OpenCV writes a `%YAML:1.0` header (not
/// valid YAML) and `!!opencv-matrix` tags; both are removed before parsing. The document is
/// checked by [`YamlBudget`] before it is built.
fn opencv_yaml_to_value(text: &str, what: &str) -> Result<Value> {
    let cleaned: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("%YAML"))
        .map(|l| {
            l.replace("!!opencv-matrix", "")
                .replace("!!opencv-nd-matrix", "")
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mut budget = YamlBudget::default();
    yaml_rust2::parser::Parser::new_from_str(&cleaned)
        .load(&mut budget, true)
        .map_err(|e| Error::camera(what, format!("is not valid OpenCV YAML: {e}")))?;
    if let Some(e) = budget.error {
        return Err(Error::camera(what, e));
    }
    let docs = yaml_rust2::YamlLoader::load_from_str(&cleaned)
        .map_err(|e| Error::camera(what, format!("is not valid OpenCV YAML: {e}")))?;
    let doc = docs
        .into_iter()
        .next()
        .ok_or_else(|| Error::camera(what, "is empty"))?;
    Ok(yaml_to_json(doc))
}

fn yaml_to_json(y: yaml_rust2::Yaml) -> Value {
    use yaml_rust2::Yaml;
    match y {
        Yaml::Real(s) => s
            .parse::<f64>()
            .map(Value::from)
            .unwrap_or(Value::String(s)),
        Yaml::Integer(i) => Value::from(i),
        Yaml::String(s) => Value::String(s),
        Yaml::Boolean(b) => Value::Bool(b),
        Yaml::Array(a) => Value::Array(a.into_iter().map(yaml_to_json).collect()),
        Yaml::Hash(h) => Value::Object(
            h.into_iter()
                .map(|(k, v)| {
                    let key = match k {
                        Yaml::String(s) | Yaml::Real(s) => s,
                        Yaml::Integer(i) => i.to_string(),
                        other => format!("{other:?}"),
                    };
                    (key, yaml_to_json(v))
                })
                .collect(),
        ),
        _ => Value::Null,
    }
}

/// Reads an OpenCV matrix node (`rows`, `cols`, `data`) or a plain list of numbers.
fn matrix(v: &Value, key: &str, what: &str) -> Result<(usize, usize, Vec<f64>)> {
    let err = |m: String| Error::camera(what, format!("{key}: {m}"));
    let nums = |a: &Vec<Value>| -> Result<Vec<f64>> {
        a.iter()
            .map(|x| {
                x.as_f64()
                    .ok_or_else(|| err(format!("{x} is not a number")))
            })
            .collect()
    };
    match v {
        Value::Object(o) => {
            let rows = o
                .get("rows")
                .and_then(Value::as_u64)
                .ok_or_else(|| err("missing rows".into()))? as usize;
            let cols = o
                .get("cols")
                .and_then(Value::as_u64)
                .ok_or_else(|| err("missing cols".into()))? as usize;
            let data = o
                .get("data")
                .and_then(Value::as_array)
                .ok_or_else(|| err("missing data".into()))?;
            let data = nums(data)?;
            if data.len() != rows * cols {
                return Err(err(format!(
                    "has {} values for a {rows}×{cols} matrix",
                    data.len()
                )));
            }
            Ok((rows, cols, data))
        }
        Value::Array(a) => {
            let data = nums(a)?;
            Ok((1, data.len(), data))
        }
        _ => Err(err("is not a matrix".into())),
    }
}

fn mat3(v: &Value, key: &str, what: &str) -> Result<Mat3> {
    let (r, c, d) = matrix(v, key, what)?;
    if (r, c) != (3, 3) {
        return Err(Error::camera(
            what,
            format!("{key} must be 3×3, it is {r}×{c}"),
        ));
    }
    let d: Vec<f32> = d.iter().map(|&x| x as f32).collect();
    Ok(Mat3::from_cols_slice(&d).transpose()) // OpenCV data is row-major
}

fn vec3(v: &Value, key: &str, what: &str) -> Result<Vec3> {
    let (_, _, d) = matrix(v, key, what)?;
    if d.len() != 3 {
        return Err(Error::camera(
            what,
            format!("{key} must have 3 values, it has {}", d.len()),
        ));
    }
    Ok(Vec3::new(d[0] as f32, d[1] as f32, d[2] as f32))
}

fn first<'a>(
    o: &'a serde_json::Map<String, Value>,
    keys: &[&'static str],
) -> Option<(&'static str, &'a Value)> {
    keys.iter().find_map(|k| o.get(*k).map(|v| (*k, v)))
}

/// Parses an OpenCV FileStorage calibration (YAML, or JSON when the text starts with `{`).
pub fn parse_opencv(text: &str, what: &str) -> Result<OpenCvCamera> {
    let value = if text.trim_start().starts_with('{') {
        serde_json::from_str(text)
            .map_err(|e| Error::camera(what, format!("is not valid OpenCV JSON: {e}")))?
    } else {
        opencv_yaml_to_value(text, what)?
    };
    let o = value
        .as_object()
        .ok_or_else(|| Error::camera(what, "is not a FileStorage map"))?;
    let k = mat3(
        o.get("camera_matrix")
            .ok_or_else(|| Error::camera(what, "has no camera_matrix"))?,
        "camera_matrix",
        what,
    )?;
    let (_, _, dist) = matrix(
        o.get("distortion_coefficients")
            .ok_or_else(|| Error::camera(what, "has no distortion_coefficients"))?,
        "distortion_coefficients",
        what,
    )?;
    if ![4, 5, 8, 12, 14].contains(&dist.len()) {
        return Err(Error::camera(
            what,
            format!(
                "distortion_coefficients has {} values; OpenCV uses 4, 5, 8, 12 or 14",
                dist.len()
            ),
        ));
    }
    if dist.iter().skip(5).any(|&d| d != 0.0) {
        return Err(Error::camera(
            what,
            "uses the rational or thin-prism distortion model (k4..k6, s1..s4, τ); only k1, k2, p1, p2, k3 are supported",
        ));
    }
    let size = |key: &str| -> Result<u32> {
        o.get(key)
            .and_then(Value::as_u64)
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| Error::camera(what, format!("has no {key}")))
    };
    let mut d5 = [0f32; 5];
    for (i, v) in dist.iter().take(5).enumerate() {
        d5[i] = *v as f32;
    }
    if k.y_axis.x != 0.0
        || k.x_axis.y != 0.0
        || k.z_axis.z != 1.0
        || k.x_axis.z != 0.0
        || k.y_axis.z != 0.0
    {
        return Err(Error::camera(
            what,
            "camera_matrix must be [fx 0 cx; 0 fy cy; 0 0 1] (no skew)",
        ));
    }
    let intrinsics = Intrinsics {
        width: size("image_width")?,
        height: size("image_height")?,
        fx: k.x_axis.x,
        fy: k.y_axis.y,
        cx: k.z_axis.x,
        cy: k.z_axis.y,
        distortion: d5,
    };
    intrinsics.validate(what)?;
    let rot = match (
        first(o, &["R", "rotation_matrix"]),
        first(o, &["rvec", "rotation_vector"]),
    ) {
        (Some((key, v)), _) => Some(mat3(v, key, what)?),
        (None, Some((key, v))) => {
            Some(Mat3::from_quat(Quat::from_scaled_axis(vec3(v, key, what)?)))
        }
        (None, None) => None,
    };
    let trans = match first(o, &["T", "translation_vector", "tvec"]) {
        Some((key, v)) => Some(vec3(v, key, what)?),
        None => None,
    };
    let pose = match (rot, trans) {
        (Some(r), Some(t)) => {
            let p = Pose::new(r, t);
            p.validate(what)?;
            Some(p)
        }
        (None, None) => None,
        _ => {
            return Err(Error::camera(
                what,
                "gives only half a pose: both a rotation and a translation are needed",
            ));
        }
    };
    let name = o
        .get("camera_name")
        .and_then(Value::as_str)
        .map(str::to_string);
    Ok(OpenCvCamera {
        name,
        intrinsics,
        pose,
    })
}

fn load_opencv(path: &Path) -> Result<OpenCvCamera> {
    parse_opencv(&read(path)?, &path.display().to_string())
}

/// Camera-rig JSON, where a camera may take its intrinsics from `"calibration": "file"`.
pub(crate) fn rig_from_json(text: &str, what: &str, base_dir: Option<&Path>) -> Result<CameraRig> {
    let mut v: Value = serde_json::from_str(text)
        .map_err(|e| Error::camera(what, format!("is not valid JSON: {e}")))?;
    if let Some(cams) = v.get_mut("cameras").and_then(Value::as_array_mut) {
        for cam in cams.iter_mut() {
            let Some(obj) = cam.as_object_mut() else {
                continue;
            };
            let Some(file) = obj.remove("calibration") else {
                continue;
            };
            let file = file
                .as_str()
                .ok_or_else(|| Error::camera(what, "\"calibration\" must be a file name"))?;
            let path = crate::limits::resolve_reference(base_dir, file, what)?;
            let k = load_opencv(&path)?.intrinsics;
            let kv = serde_json::to_value(k).map_err(|e| Error::camera(what, e.to_string()))?;
            if let Value::Object(m) = kv {
                obj.extend(m);
            }
        }
    } else if v.get("camera_matrix").is_some() {
        return Err(Error::camera(
            what,
            "is an OpenCV calibration, not a camera-rig JSON",
        ));
    }
    let rig: CameraRig = serde_json::from_value(v)
        .map_err(|e| Error::camera(what, format!("is not a camera rig: {e}")))?;
    rig.validate()?;
    Ok(rig)
}

fn is_rig_json(text: &str) -> bool {
    serde_json::from_str::<Value>(text)
        .ok()
        .is_some_and(|v| v.get("cameras").is_some())
}

/// Loads a camera rig from a camera-rig JSON file, or from OpenCV files separated by commas.
pub(crate) fn load_rig_file(spec: &str) -> Result<CameraRig> {
    let files: Vec<&str> = spec
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if files.is_empty() {
        return Err(Error::camera(spec, "names no preset and no file"));
    }
    if files.len() == 1 {
        let path = Path::new(files[0]);
        if !path.exists() {
            let names: Vec<&str> = super::PRESETS.iter().map(|p| p.0).collect();
            return Err(Error::camera(
                spec,
                format!("is neither a preset ({}) nor a file", names.join(", ")),
            ));
        }
        let text = read(path)?;
        if is_rig_json(&text) {
            return rig_from_json(&text, &path.display().to_string(), path.parent());
        }
    }
    let mut cameras = Vec::new();
    for f in &files {
        let path = Path::new(f);
        let c = load_opencv(path)?;
        let pose = c.pose.ok_or_else(|| {
            Error::camera(
                f.to_string(),
                "has no pose (R and T, rig → camera, mm); a camera rig needs one per camera",
            )
        })?;
        let name = c.name.unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
        cameras.push(Camera {
            name,
            intrinsics: c.intrinsics,
            pose,
        });
    }
    let rig = CameraRig {
        name: files.join(","),
        cameras,
    };
    rig.validate()?;
    Ok(rig)
}

/// Loads the intrinsics of every view from a camera-rig JSON or OpenCV files (comma
/// separated); poses are not needed. Used by the `undistort` element.
pub fn load_intrinsics(spec: &str) -> Result<Vec<Intrinsics>> {
    let files: Vec<&str> = spec
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if files.is_empty() {
        return Err(Error::camera(spec, "names no calibration file"));
    }
    if files.len() == 1 {
        let path = Path::new(files[0]);
        let text = read(path)?;
        if is_rig_json(&text) {
            let rig = rig_from_json(&text, &path.display().to_string(), path.parent())?;
            return Ok(rig.cameras.into_iter().map(|c| c.intrinsics).collect());
        }
    }
    files
        .iter()
        .map(|f| load_opencv(Path::new(f)).map(|c| c.intrinsics))
        .collect()
}

/// Writes one camera as OpenCV FileStorage YAML (with its pose), as OpenCV itself would.
pub fn to_opencv_yaml(cam: &Camera) -> String {
    let k = &cam.intrinsics;
    let r = cam.pose.rotation.transpose().to_cols_array(); // row-major
    let t = cam.pose.translation;
    let d = k.distortion;
    format!(
        "%YAML:1.0\n---\ncamera_name: {name}\nimage_width: {w}\nimage_height: {h}\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {fx:e}, 0., {cx:e}, 0., {fy:e}, {cy:e}, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ {d0:e}, {d1:e}, {d2:e}, {d3:e}, {d4:e} ]\nR: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {r0:e}, {r1:e}, {r2:e}, {r3:e}, {r4:e}, {r5:e},\n       {r6:e}, {r7:e}, {r8:e} ]\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ {t0:e}, {t1:e}, {t2:e} ]\n",
        name = cam.name,
        w = k.width,
        h = k.height,
        fx = k.fx,
        fy = k.fy,
        cx = k.cx,
        cy = k.cy,
        d0 = d[0],
        d1 = d[1],
        d2 = d[2],
        d3 = d[3],
        d4 = d[4],
        r0 = r[0],
        r1 = r[1],
        r2 = r[2],
        r3 = r[3],
        r4 = r[4],
        r5 = r[5],
        r6 = r[6],
        r7 = r[7],
        r8 = r[8],
        t0 = t.x,
        t1 = t.y,
        t2 = t.z,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPENCV_YAML: &str = "%YAML:1.0
---
calibration_time: \"Mon Jan  1 12:00:00 2024\"
image_width: 1280
image_height: 720
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.6e+02, 0., 6.395e+02, 0., 5.6e+02, 3.595e+02, 0., 0.,
       1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -6.0e-02, 1.2e-02, 0., 0., 0. ]
avg_reprojection_error: 0.21
";

    #[test]
    fn parses_opencv_yaml_as_written_by_opencv() {
        let c = parse_opencv(OPENCV_YAML, "t.yml").unwrap();
        assert_eq!(c.intrinsics.width, 1280);
        assert_eq!(c.intrinsics.fx, 560.0);
        assert_eq!(c.intrinsics.cx, 639.5);
        assert_eq!(c.intrinsics.distortion[0], -0.06);
        assert!(c.pose.is_none());
    }

    #[test]
    fn parses_opencv_json() {
        let j = r#"{ "image_width": 640, "image_height": 480,
          "camera_matrix": { "type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
                              "data": [500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0] },
          "distortion_coefficients": { "type_id": "opencv-matrix", "rows": 5, "cols": 1, "dt": "d",
                              "data": [0.1, -0.01, 0.001, 0.002, 0.0] },
          "rvec": [0.0, 0.1, 0.0], "tvec": [1.0, 2.0, 300.0] }"#;
        let c = parse_opencv(j, "t.json").unwrap();
        assert_eq!(c.intrinsics.fy, 510.0);
        assert_eq!(c.intrinsics.distortion[3], 0.002);
        let p = c.pose.unwrap();
        assert_eq!(p.translation, Vec3::new(1.0, 2.0, 300.0));
    }

    #[test]
    fn rejects_bad_calibrations() {
        let cases = [
            ("", "empty"),
            ("%YAML:1.0\n---\nimage_width: 10\n", "no camera_matrix"),
            (
                &OPENCV_YAML.replace("cols: 5", "cols: 3"),
                "data count mismatch",
            ),
            (
                &OPENCV_YAML.replace("5.6e+02, 0., 6.395e+02", "5.6e+02, 2., 6.395e+02"),
                "skew",
            ),
            (&OPENCV_YAML.replace("image_height: 720\n", ""), "no height"),
            (
                &OPENCV_YAML.replace("data: [ 5.6e+02", "data: [ -5.6e+02"),
                "negative focal",
            ),
            ("{ not json", "bad json"),
            ("key: [unclosed", "bad yaml"),
        ];
        for (text, why) in cases {
            assert!(parse_opencv(text, "t").is_err(), "accepted: {why}");
        }
        let half = format!("{OPENCV_YAML}T: [1, 2, 3]\n");
        assert!(parse_opencv(&half, "t").is_err(), "accepted half a pose");
        let rational = OPENCV_YAML
            .replace("cols: 5", "cols: 8")
            .replace("0., 0., 0. ]", "0., 0., 0., 0.1, 0., 0. ]");
        assert!(parse_opencv(&rational, "t").is_err());
    }

    #[test]
    fn opencv_export_round_trips_a_preset() {
        let rig = CameraRig::load("helmet-wide", Vec3::new(0.0, 5.0, 92.0)).unwrap();
        for cam in &rig.cameras {
            let c = parse_opencv(&to_opencv_yaml(cam), "rt").unwrap();
            assert_eq!(c.intrinsics, cam.intrinsics);
            let p = c.pose.unwrap();
            assert!((p.translation - cam.pose.translation).length() < 1e-3);
        }
    }

    #[test]
    fn rig_json_rejects_bad_input() {
        assert!(rig_from_json("[]", "t", None).is_err());
        assert!(rig_from_json(r#"{"name":"x","cameras":[]}"#, "t", None).is_err());
        assert!(rig_from_json(r#"{"name":"x","cameras":[{"name":"a"}]}"#, "t", None).is_err());
    }
}
