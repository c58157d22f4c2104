//! Hardening (issue 10): training can be cancelled without changing its numbers, a model that
//! passes the checksum is still validated field by field, decoding is bounded by the payload,
//! and loaders refuse oversized, non-finite, self-referencing and escaping input.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use ferncap_core::camera::{CameraRig, Intrinsics};
use ferncap_core::dataset::design::{Design, TrainingSet};
use ferncap_core::regress::train::train_cancellable;
use ferncap_core::regress::{Model, TrainSettings, model_file};
use ferncap_core::rig::Rig;
use ferncap_core::test_support::{basic_design, train_small};
use ferncap_core::{Error, limits};

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-hardening-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Fixture {
    rig: Rig,
    cams: CameraRig,
    set: TrainingSet,
    design: Design,
    settings: TrainSettings,
    model: Model,
}

/// A tiny training set of the default actor and its model, built once.
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
        let design = basic_design(2);
        let settings = TrainSettings {
            stages: 2,
            ferns: 20,
            points: 100,
            ..TrainSettings::default()
        };
        let (set, model) = train_small(&rig, &cams, &design, &settings).unwrap();
        Fixture {
            rig,
            cams,
            set,
            design,
            settings,
            model,
        }
    })
}

#[test]
fn cancellable_training_gives_the_same_model_and_stops_on_request() {
    let f = fixture();
    let calls = AtomicUsize::new(0);
    let same = train_cancellable(
        &f.rig,
        &f.cams,
        &f.set,
        &f.settings,
        f.design.shake(),
        &|_| {
            calls.fetch_add(1, Ordering::Relaxed);
            ControlFlow::Continue(())
        },
    )
    .unwrap();
    // The answers change nothing: the same model, bit for bit (but the timing).
    let strip = |m: &Model| {
        let mut m = m.clone();
        m.report.seconds = 0.0;
        model_file::to_bytes(&m).unwrap()
    };
    assert_eq!(strip(&same), strip(&f.model));
    // Called at each stage start, after every fern, and at the end.
    let (t, n) = (f.settings.stages, f.settings.ferns);
    assert_eq!(calls.load(Ordering::Relaxed), t * (n + 1) + 1);

    // Cancelled in the second stage: stops at once with Cancelled.
    let calls = AtomicUsize::new(0);
    let t0 = Instant::now();
    let r = train_cancellable(
        &f.rig,
        &f.cams,
        &f.set,
        &f.settings,
        f.design.shake(),
        &|p| {
            calls.fetch_add(1, Ordering::Relaxed);
            if p.stage == 1 && p.fern == 3 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        },
    );
    assert!(matches!(r, Err(Error::Cancelled)), "{r:?}");
    assert_eq!(calls.load(Ordering::Relaxed), (n + 1) + 4);
    assert!(t0.elapsed() < Duration::from_secs(30));
}

fn refused(m: &Model, needle: &str) {
    let e = m.validate().expect_err(needle).to_string();
    assert!(e.contains(needle), "{e:?} should mention {needle:?}");
    // and from a file with a correct checksum
    let bytes = model_file::to_bytes(m).unwrap();
    let e = model_file::from_bytes(&bytes, "m.ferns")
        .expect_err(needle)
        .to_string();
    assert!(e.contains("inconsistent") && e.contains(needle), "{e}");
}

#[test]
fn an_inconsistent_model_is_refused_field_by_field() {
    let good = &fixture().model;
    good.validate().unwrap();
    let mut m = good.clone();
    m.stages[1].features[3].u = 60_000;
    refused(&m, "feature 3 reads points");
    let mut m = good.clone();
    m.stages[0].features[0].cams = 0b100;
    refused(&m, "reads cameras");
    let mut m = good.clone();
    m.stages[0].features[5].plane.push(1.0);
    refused(&m, "hyperplane coefficients");
    let mut m = good.clone();
    m.stages[0].bins[7] = f32::NAN;
    refused(&m, "bin output is not finite");
    let mut m = good.clone();
    m.stages[1].pos0[0] = 1e30;
    refused(&m, "beyond");
    let mut m = good.clone();
    m.stages[0].bins.pop();
    refused(&m, "bin outputs");
    let mut m = good.clone();
    m.settings.depth = 40;
    refused(&m, "training settings");
    let mut m = good.clone();
    m.settings.augmentation.st_mm = f32::NAN;
    refused(&m, "st (mm)");
    let mut m = good.clone();
    m.blendshapes[1] = m.blendshapes[0].clone();
    refused(&m, "appears twice");
    let mut m = good.clone();
    m.transforms[0].0 = [0.0; 4];
    refused(&m, "unit quaternion");
    let mut m = good.clone();
    m.expressions[0].push(0.0);
    refused(&m, "seed expressions");
    let mut m = good.clone();
    m.metric.deltas.pop();
    refused(&m, "seeding points");
    let mut m = good.clone();
    m.beta[0] = f32::INFINITY;
    refused(&m, "β");
    let mut m = good.clone();
    m.stages[0].visibility[0] = 0b1000;
    refused(&m, "visibility mask");
    let mut m = good.clone();
    m.stages.pop();
    refused(&m, "stages");
    let mut m = good.clone();
    m.cameras.cameras[0].intrinsics.fx = f32::NAN;
    refused(&m, "camera rig");
}

/// A file with a valid header and checksum around `payload`.
fn file_with_payload(payload: &[u8]) -> Vec<u8> {
    let mut out = model_file::MAGIC.to_vec();
    out.extend_from_slice(&model_file::FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

#[test]
fn a_huge_length_field_is_corrupt_not_a_panic() {
    let good = model_file::to_bytes(&fixture().model).unwrap();
    let payload = &good[28..];
    // The first field is the rig name: a string whose varint length becomes 2⁶⁴ − 1 (marker
    // 253 then eight bytes), then 2³² − 1 (marker 252 then four bytes).
    let name_len = payload[0] as usize;
    for marker in [
        [253u8, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff].as_slice(),
        [252u8, 0xff, 0xff, 0xff, 0xff].as_slice(),
    ] {
        let mut p = marker.to_vec();
        p.extend_from_slice(&payload[1..]);
        let t0 = Instant::now();
        let e = model_file::from_bytes(&file_with_payload(&p), "huge.ferns")
            .unwrap_err()
            .to_string();
        assert!(e.contains("corrupt"), "{e}");
        assert!(t0.elapsed() < Duration::from_secs(2));
    }
    // A vector length in the middle of the file: every varint marker byte in turn.
    let mut hits = 0;
    for i in (1 + name_len..payload.len()).step_by(997) {
        let mut p = payload.to_vec();
        p[i] = 253;
        if let Ok(m) = model_file::from_bytes(&file_with_payload(&p), "m.ferns") {
            m.validate().unwrap();
        } else {
            hits += 1;
        }
    }
    assert!(hits > 0);
    // Files that are not regular files, or too big, are not read.
    let e = model_file::load(Path::new("/dev/zero"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a regular file"), "{e}");
}

#[test]
fn saving_replaces_a_model_only_with_a_complete_one() {
    let d = dir().join("save");
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("actor.ferns");
    std::fs::write(&p, b"the old model").unwrap();
    model_file::save(&fixture().model, &p).unwrap();
    assert!(model_file::load(&p).is_ok());
    // no temporary file is left behind
    let names: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("actor.ferns")]);
    // a failed write (the target is a folder) leaves nothing behind either
    let folder = d.join("folder.ferns");
    std::fs::create_dir_all(&folder).unwrap();
    assert!(model_file::save(&fixture().model, &folder).is_err());
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
}

#[test]
fn cameras_are_capped_and_finite() {
    let k = |w, h| Intrinsics::pinhole(w, h, 1000.0);
    assert!(k(1280, 720).validate("c").is_ok());
    assert!(k(4096, 4096).validate("c").is_ok());
    for (w, h) in [(16384, 16384), (8193, 10), (8192, 4097), (0, 10)] {
        assert!(k(w, h).validate("c").is_err(), "{w}×{h}");
    }
    let mut c = k(640, 480);
    c.fx = 1e30;
    assert!(c.validate("c").is_err());
    let rig = CameraRig::load("helmet-wide", glam::Vec3::ZERO).unwrap();
    let mut j: serde_json::Value = serde_json::from_str(&rig.to_json()).unwrap();
    j["cameras"][0]["width"] = 16384.into();
    j["cameras"][0]["height"] = 16384.into();
    let e = CameraRig::from_json(&j.to_string(), "big.json", None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("8192"), "{e}");
    let mut j: serde_json::Value = serde_json::from_str(&rig.to_json()).unwrap();
    j["cameras"][1]["pose"]["translation_mm"] = serde_json::json!([1e30, 0.0, 0.0]);
    assert!(CameraRig::from_json(&j.to_string(), "far.json", None).is_err());
}

const CALIBRATION: &str = "%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
";

#[test]
fn a_yaml_alias_bomb_is_refused_at_once() {
    // 734 bytes in the issue; nine levels of ten aliases expand to 10⁹ nodes.
    let mut y = String::from("a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n");
    for i in 1..10 {
        let p = i - 1;
        y.push_str(&format!(
            "a{i}: &a{i} [*a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}]\n"
        ));
    }
    y.push_str(&CALIBRATION.replace("%YAML:1.0\n---\n", ""));
    let t0 = Instant::now();
    let e = ferncap_core::camera::parse_opencv(&y, "bomb.yml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("anchor") || e.contains("alias"), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(1), "{:?}", t0.elapsed());
    // deep nesting and node counts are bounded too
    let deep = format!("{}1{}", "[".repeat(100), "]".repeat(100));
    assert!(ferncap_core::camera::parse_opencv(&deep, "deep.yml").is_err());
    // the plain calibration still parses
    assert!(ferncap_core::camera::parse_opencv(CALIBRATION, "ok.yml").is_ok());
}

#[test]
fn calibration_references_stay_in_the_rig_folder() {
    let d = dir().join("rigref");
    std::fs::create_dir_all(d.join("sub")).unwrap();
    std::fs::write(d.join("sub/left.yml"), CALIBRATION).unwrap();
    std::fs::write(dir().join("outside.yml"), CALIBRATION).unwrap();
    // mono-front's JSON with its camera's intrinsics replaced by a calibration file
    let base: serde_json::Value = serde_json::from_str(
        &CameraRig::load("mono-front", glam::Vec3::ZERO)
            .unwrap()
            .to_json(),
    )
    .unwrap();
    let rig = |file: &str| {
        let mut v = base.clone();
        let cam = v["cameras"][0].as_object_mut().unwrap();
        for k in ["width", "height", "fx", "fy", "cx", "cy", "distortion"] {
            cam.remove(k);
        }
        cam.insert("calibration".into(), file.into());
        v.to_string()
    };
    assert!(CameraRig::from_json(&rig("sub/left.yml"), "rig.json", Some(&d)).is_ok());
    for bad in [
        "../outside.yml",
        "/etc/passwd",
        "/dev/zero",
        "sub/../../outside.yml",
    ] {
        let e = CameraRig::from_json(&rig(bad), "rig.json", Some(&d))
            .unwrap_err()
            .to_string();
        assert!(e.contains(limits::ALLOW_OUTSIDE_ENV), "{bad}: {e}");
    }
}

#[test]
fn rig_geometry_must_be_finite_and_plausible() {
    let rig = Rig::default_actor();
    let mut parts = rig.parts().clone();
    parts.positions[10].x = 1e30;
    let e = Rig::from_parts(parts).unwrap_err().to_string();
    assert!(e.contains("vertex 10") && e.contains("100 m"), "{e}");
    let mut parts = rig.parts().clone();
    parts.blendshapes[0].deltas[0].y = 1e9;
    assert!(Rig::from_parts(parts).is_err());
}

#[test]
fn a_huge_light_probe_is_refused_from_its_header() {
    let p = dir().join("huge.hdr");
    std::fs::write(
        &p,
        b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 40000 +X 80000\n",
    )
    .unwrap();
    let t0 = Instant::now();
    let e = ferncap_core::render::Lighting::load(p.to_str().unwrap())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("80000"), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(1));
}
