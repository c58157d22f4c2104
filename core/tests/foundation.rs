//! Foundation tests: camera files, renders of the presets, landmarks, loaders' bad input.

use std::path::PathBuf;

use ferncap_core::assets;
use ferncap_core::camera::{CameraRig, Pose, to_opencv_yaml};
use ferncap_core::render::{Environment, Lighting, RenderSettings, Renderer, Sensor};
use ferncap_core::rig::Rig;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-foundation-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn opencv_import_matches_the_json_rig() {
    let rig = CameraRig::load("helmet-wide", glam::Vec3::new(0.0, 5.0, 92.0)).unwrap();
    let json = tmp("rig.json");
    std::fs::write(&json, rig.to_json()).unwrap();
    let from_json = CameraRig::load(json.to_str().unwrap(), glam::Vec3::ZERO).unwrap();
    assert_eq!(from_json.cameras, rig.cameras);
    let files: Vec<String> = rig
        .cameras
        .iter()
        .map(|c| {
            let p = tmp(&format!("{}.yml", c.name));
            std::fs::write(&p, to_opencv_yaml(c)).unwrap();
            p.display().to_string()
        })
        .collect();
    let from_cv = CameraRig::load(&files.join(","), glam::Vec3::ZERO).unwrap();
    assert_eq!(from_cv.len(), rig.len());
    for (a, b) in from_cv.cameras.iter().zip(&rig.cameras) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.intrinsics, b.intrinsics);
        assert!((a.pose.rotation - b.pose.rotation).abs_diff_eq(glam::Mat3::ZERO, 1e-5));
        assert!((a.pose.translation - b.pose.translation).length() < 1e-3);
        // and they image a point identically
        let p = glam::Vec3::new(10.0, -20.0, 100.0);
        assert!((a.project(p).unwrap() - b.project(p).unwrap()).length() < 1e-3);
    }
    // a camera-rig JSON can take intrinsics from an OpenCV file
    let mut v: serde_json::Value = serde_json::from_str(&rig.to_json()).unwrap();
    let cam0 = v["cameras"][0].as_object_mut().unwrap();
    for k in ["width", "height", "fx", "fy", "cx", "cy", "distortion"] {
        cam0.remove(k);
    }
    cam0.insert(
        "calibration".into(),
        serde_json::Value::String(files[0].clone()),
    );
    let mixed = tmp("mixed.json");
    std::fs::write(&mixed, v.to_string()).unwrap();
    assert_eq!(
        CameraRig::load(mixed.to_str().unwrap(), glam::Vec3::ZERO)
            .unwrap()
            .cameras,
        rig.cameras
    );
}

#[test]
fn camera_loaders_reject_bad_input() {
    let c = glam::Vec3::ZERO;
    assert!(CameraRig::load("no-such-preset", c).is_err());
    for (name, text) in [
        ("bad.json", "{ not json"),
        ("empty.json", r#"{"name":"x","cameras":[]}"#),
        ("sizes.json", &{
            let mut r = CameraRig::load("helmet-wide", c).unwrap();
            r.cameras[1].intrinsics.width = 640;
            r.to_json()
        }),
        ("pose.json", &{
            let mut r = CameraRig::load("helmet-wide", c).unwrap();
            r.cameras[0].pose = Pose::new(
                glam::Mat3::from_diagonal(glam::Vec3::new(2.0, 1.0, 1.0)),
                glam::Vec3::ZERO,
            );
            r.to_json()
        }),
        (
            "nopose.yml",
            "%YAML:1.0\n---\nimage_width: 10\nimage_height: 10\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5., 0., 5., 0., 5., 5., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n",
        ),
    ] {
        let p = tmp(name);
        std::fs::write(&p, text).unwrap();
        let e = CameraRig::load(p.to_str().unwrap(), c).expect_err(name);
        assert!(!e.to_string().is_empty());
    }
}

#[test]
fn light_loaders_reject_bad_input_and_load_real_probes() {
    let p = tmp("bad.exr");
    std::fs::write(&p, b"not an exr").unwrap();
    assert!(Lighting::load(p.to_str().unwrap()).is_err());
    assert!(Lighting::load("no-such-light").is_err());
    let Some(dir) = assets::for_test("lightprobes") else {
        return;
    };
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_some_and(|x| x == "exr") {
            let env = Environment::load_probe(&path).unwrap();
            // normalised to mean irradiance 1; directional (not uniform) for a real scene
            let samples = [
                glam::Vec3::X,
                glam::Vec3::NEG_X,
                glam::Vec3::Y,
                glam::Vec3::NEG_Y,
                glam::Vec3::Z,
                glam::Vec3::NEG_Z,
            ];
            let e: Vec<f32> = samples.iter().map(|d| env.irradiance(*d)).collect();
            assert!(e.iter().all(|v| v.is_finite() && *v >= 0.0));
            assert!(
                e.iter().cloned().fold(0.0, f32::max) > 1.05,
                "{} looks uniform: {e:?}",
                path.display()
            );
            n += 1;
        }
    }
    assert!(n >= 8);
}

fn render(rig: &Rig, cams: &CameraRig, weights: &[f32]) -> Vec<u8> {
    let (w, h) = cams.view_size();
    let mut out = vec![0u8; (w * h) as usize * cams.len()];
    let settings = RenderSettings {
        sensor: Sensor {
            noise: 0.0,
            ..Sensor::default()
        },
        ..RenderSettings::default()
    };
    Renderer::new().render(
        rig,
        &rig.deformed(weights),
        &Pose::IDENTITY,
        cams,
        &Lighting::load("studio").unwrap(),
        &settings,
        1,
        &mut out,
    );
    out
}

/// Fraction of a view's pixels that differ from the background, and the mean absolute
/// difference between horizontally adjacent face pixels (texture contrast).
fn coverage_and_contrast(view: &[u8], w: usize) -> (f32, f32) {
    let bg = view[0];
    let covered = view.iter().filter(|&&v| v.abs_diff(bg) > 3).count();
    let (mut sum, mut n) = (0u64, 0u64);
    for (i, pair) in view.windows(2).enumerate() {
        if (i + 1) % w != 0 && pair[0].abs_diff(bg) > 3 && pair[1].abs_diff(bg) > 3 {
            sum += pair[0].abs_diff(pair[1]) as u64;
            n += 1;
        }
    }
    (
        covered as f32 / view.len() as f32,
        sum as f32 / n.max(1) as f32,
    )
}

fn check_presets(rig: &Rig) {
    for preset in ["helmet-narrow", "helmet-wide", "helmet-oblique"] {
        let cams = CameraRig::load(preset, rig.face_center()).unwrap();
        let (w, h) = cams.view_size();
        let img = render(rig, &cams, &[]);
        for (c, view) in img.chunks((w * h) as usize).enumerate() {
            let (cov, contrast) = coverage_and_contrast(view, w as usize);
            assert!(
                (0.15..0.95).contains(&cov),
                "{} {preset} view {c}: face covers {cov}",
                rig.name()
            );
            assert!(
                contrast > 0.6,
                "{} {preset} view {c}: texture contrast {contrast}",
                rig.name()
            );
        }
    }
}

#[test]
fn helmet_renders_are_non_trivial_default_actor() {
    check_presets(&Rig::default_actor());
}

#[test]
fn helmet_renders_are_non_trivial_ict() {
    let Some(p) = assets::for_test("ict-generic.glb") else {
        return;
    };
    check_presets(&Rig::load(p.to_str().unwrap()).unwrap());
}

fn check_landmarks(rig: &Rig) {
    let cams = CameraRig::load("mono-front", rig.face_center()).unwrap();
    let cam = &cams.cameras[0];
    let (w, _) = cams.view_size();
    let lm = rig.landmarks().expect("landmarks");
    let img = render(rig, &cams, &[]);
    let bg = img[0];
    let neutral = rig.deformed(&[]);
    let mut on_face = 0;
    for &v in lm {
        let px = cam.project(neutral.positions[v as usize]).unwrap();
        assert!(cam.intrinsics.contains(px));
        let val = img[px.y.round() as usize * w as usize + px.x.round() as usize];
        if val.abs_diff(bg) > 3 {
            on_face += 1;
        }
    }
    assert!(
        on_face as f32 >= 0.95 * lm.len() as f32,
        "{}: only {on_face} of {} landmarks land on face pixels",
        rig.name(),
        lm.len()
    );
    // landmarks move when the weights move: jawOpen moves the chin (landmark 8) down the image
    let j = rig.blendshape_index("jawOpen").unwrap();
    let mut wts = vec![0.0; rig.blendshape_count()];
    wts[j] = 1.0;
    let open = rig.deformed(&wts);
    let before = cam.project(neutral.positions[lm[8] as usize]).unwrap();
    let after = cam.project(open.positions[lm[8] as usize]).unwrap();
    assert!(
        after.y - before.y > 25.0,
        "{}: chin moved {} px",
        rig.name(),
        after.y - before.y
    );
    // and the rendered image changes there
    let img2 = render(rig, &cams, &wts);
    let (x, y) = (
        after.x.round() as usize,
        (0.5 * (before.y + after.y)).round() as usize,
    );
    assert_ne!(img[y * w as usize + x], img2[y * w as usize + x]);
}

#[test]
fn landmarks_land_on_the_face_and_move_default_actor() {
    check_landmarks(&Rig::default_actor());
}

#[test]
fn landmarks_land_on_the_face_and_move_ict() {
    let Some(p) = assets::for_test("ict-generic.glb") else {
        return;
    };
    check_landmarks(&Rig::load(p.to_str().unwrap()).unwrap());
}
