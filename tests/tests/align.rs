//! `ferncap align` end to end on a small camera rig, and fernregress's range-edge message.

use std::process::Command;

use ferncap_core::align::{CameraCorrection, rig_offset};
use ferncap_core::camera::CameraRig;
use ferncap_core::rig::Rig;
use ferncap_tests::*;
use glam::{EulerRot, Quat};
use gst::prelude::*;

/// helmet-wide at a quarter of its resolution (320×180 views), as a camera-rig JSON.
fn small_helmet(dir: &std::path::Path) -> std::path::PathBuf {
    let rig = Rig::default_actor();
    let mut cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    cams.name = "helmet-wide-small".into();
    for c in &mut cams.cameras {
        let k = &mut c.intrinsics;
        k.width /= 4;
        k.height /= 4;
        k.fx /= 4.0;
        k.fy /= 4.0;
        k.cx = (k.cx + 0.5) / 4.0 - 0.5;
        k.cy = (k.cy + 0.5) / 4.0 - 0.5;
    }
    let p = dir.join("small.json");
    std::fs::write(&p, cams.to_json()).unwrap();
    p
}

#[test]
fn align_finds_the_head_and_writes_the_aligned_rig() {
    let dir = scratch("align");
    let cams = small_helmet(&dir);
    let frames = dir.join("neutral");
    std::fs::create_dir_all(&frames).unwrap();
    for seed in 1..=2 {
        let mut c = Command::new(ferncap_bin());
        c.args(["render", "--rig", "default", "--cameras"])
            .arg(&cams)
            .args([
                "--rotation-deg",
                "4.13,-3.61,2.58",
                "--translation-mm",
                "8,-6,0",
            ])
            .args(["--seed", &seed.to_string(), "--out"])
            .arg(frames.join(format!("f{seed}.png")));
        run_ok(c, "ferncap render");
    }
    let out = dir.join("aligned.json");
    let report = dir.join("report.json");
    let mut c = Command::new(ferncap_bin());
    c.args(["align", "--rig", "default", "--cameras"])
        .arg(&cams)
        .arg("--frames")
        .arg(&frames)
        .args(["--coarse-level", "2", "--fine-level", "0"])
        .args(["--truth", "4.13,-3.61,2.58,8,-6,0", "--out"])
        .arg(&out)
        .arg("--json")
        .arg(&report);
    let o = run_ok(c, "ferncap align");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("head pose in helmet-wide-small"), "{text}");
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let dr = rep["truth_rotation_error_deg"].as_f64().unwrap();
    let dt = rep["truth_translation_error_mm"].as_f64().unwrap();
    assert!(dr < 0.5 && dt < 1.0, "{rep}");
    assert!(rep["range_fraction"].as_f64().unwrap() > 1.5, "{rep}");
    // the written rig is the input moved by the pose found
    let nominal =
        CameraRig::from_json(&std::fs::read_to_string(&cams).unwrap(), "small", None).unwrap();
    let aligned =
        CameraRig::from_json(&std::fs::read_to_string(&out).unwrap(), "aligned", None).unwrap();
    let p = rig_offset(&nominal, &aligned).unwrap();
    let truth = Quat::from_euler(
        EulerRot::XYZ,
        4.13f32.to_radians(),
        -3.61f32.to_radians(),
        2.58f32.to_radians(),
    );
    assert!(
        Quat::from_mat3(&p.rotation)
            .angle_between(truth)
            .to_degrees()
            < 0.5
    );
    // the same frames as a Matroska/FFV1 recording (what the record template writes)
    let mkv = dir.join("neutral.mkv");
    gst_launch(&format!(
        "multifilesrc location={}/f%d.png index=1 caps=image/png,framerate=30/1 ! pngdec ! videoconvert ! video/x-raw,format=GRAY8 ! avenc_ffv1 ! matroskamux ! filesink location={}",
        frames.display(),
        mkv.display()
    ));
    let mut c = Command::new(ferncap_bin());
    c.args(["align", "--rig", "default", "--cameras"])
        .arg(&cams)
        .arg("--frames")
        .arg(&mkv)
        .args(["--coarse-level", "2", "--fine-level", "0"])
        .args(["--truth", "4.13,-3.61,2.58,8,-6,0", "--out"])
        .arg(dir.join("aligned-mkv.json"))
        .arg("--json")
        .arg(&report);
    let o = run_ok(c, "ferncap align on a recording");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("(2 frames,"), "{text}");
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(
        rep["truth_translation_error_mm"].as_f64().unwrap() < 1.0,
        "{rep}"
    );
    // frames of the wrong size are refused with the sizes
    let mut c = Command::new(ferncap_bin());
    c.args(["align", "--cameras", "helmet-wide", "--frames"])
        .arg(frames.join("f1.png"));
    let o = c.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("1280×1440"), "{err}");
}

#[test]
fn align_refine_cameras_explains_a_knocked_camera() {
    let dir = scratch("align-refine");
    let cams = small_helmet(&dir);
    let nominal =
        CameraRig::from_json(&std::fs::read_to_string(&cams).unwrap(), "small", None).unwrap();
    // the cameras that took the frames: the second turned 0.6° and both focal lengths 1 % longer
    let mut taken = nominal.clone();
    for (i, c) in taken.cameras.iter_mut().enumerate() {
        let turn = if i == 1 {
            Quat::from_euler(
                EulerRot::XYZ,
                0.2f32.to_radians(),
                0.55f32.to_radians(),
                0.0,
            )
        } else {
            Quat::IDENTITY
        };
        *c = CameraCorrection {
            name: c.name.clone(),
            turn: turn.to_array(),
            turn_deg: [0.0; 3],
            angle_deg: 0.0,
            focal_scale: 1.01,
        }
        .apply(c);
    }
    let taken_path = dir.join("taken.json");
    std::fs::write(&taken_path, taken.to_json()).unwrap();
    let frame = dir.join("neutral.png");
    let mut c = Command::new(ferncap_bin());
    c.args(["render", "--rig", "default", "--cameras"])
        .arg(&taken_path)
        .args(["--seed", "1", "--out"])
        .arg(&frame);
    run_ok(c, "ferncap render");
    let align = |refine: bool, name: &str| {
        let report = dir.join(format!("{name}.report.json"));
        let out = dir.join(format!("{name}.json"));
        let mut c = Command::new(ferncap_bin());
        c.args(["align", "--rig", "default", "--cameras"])
            .arg(&cams)
            .arg("--frames")
            .arg(&frame)
            .args(["--coarse-level", "2", "--fine-level", "0", "--out"])
            .arg(&out)
            .arg("--json")
            .arg(&report);
        if refine {
            c.arg("--refine-cameras");
        }
        let o = run_ok(c, "ferncap align");
        let rep: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        let rig =
            CameraRig::from_json(&std::fs::read_to_string(&out).unwrap(), name, None).unwrap();
        (String::from_utf8_lossy(&o.stdout).into_owned(), rep, rig)
    };
    let (_, plain, _) = align(false, "plain");
    let (text, refined, rig) = align(true, "refined");
    assert_eq!(
        plain["camera_corrections"].as_array().map(Vec::len),
        Some(0)
    );
    let found = refined["camera_corrections"].as_array().unwrap();
    assert_eq!(found.len(), 2, "{refined}");
    assert!(text.contains("camera \"left\": turned"), "{text}");
    assert!(text.contains("focal length ×"), "{text}");
    // the refined cameras explain every view far better (about 3× lower residual)
    let residual = |r: &serde_json::Value, v: usize| r["residual_dn"][v].as_f64().unwrap();
    eprintln!(
        "residual DN plain {:.3} / {:.3}, refined {:.3} / {:.3}; {found:?}",
        residual(&plain, 0),
        residual(&plain, 1),
        residual(&refined, 0),
        residual(&refined, 1)
    );
    for v in 0..2 {
        assert!(
            residual(&refined, v) < residual(&plain, v),
            "{plain}\n{refined}"
        );
    }
    // the report holds the calibrated cameras' fit, as the plain alignment found it
    for v in 0..2 {
        let c = refined["calibrated_residual_dn"][v].as_f64().unwrap();
        assert!((c - residual(&plain, v)).abs() < 1e-6, "{refined}");
    }
    assert!(
        text.contains("refining lowered the worst view's residual"),
        "{text}"
    );
    // the written rig carries the focal lengths found
    for (c, n) in rig.cameras.iter().zip(&nominal.cameras) {
        let scale = c.intrinsics.fx / n.intrinsics.fx;
        assert!((scale - 1.0).abs() > 1e-4, "focal ×{scale}");
    }
}

/// Tracks a rendered performance with the small model; the range-edge messages posted.
fn range_edge_messages(perf: &std::path::Path) -> Vec<gst::Structure> {
    gst::init().unwrap();
    gst::Plugin::load_file(plugin_path()).unwrap();
    let launch = format!(
        "rigrender performance={} ! fernregress model={} ! fakesink",
        perf.display(),
        small_model().display()
    );
    let pipeline = gst::parse::launch(&launch)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let bus = pipeline.bus().unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let mut found = Vec::new();
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(300)) {
        match msg.view() {
            gst::MessageView::Eos(_) => break,
            gst::MessageView::Error(e) => panic!("{}", e.error()),
            gst::MessageView::Element(e) => {
                if let Some(s) = e.structure()
                    && s.name() == "fernregress-range-edge"
                {
                    found.push(s.to_owned());
                }
            }
            _ => {}
        }
    }
    pipeline.set_state(gst::State::Null).unwrap();
    found
}

#[test]
fn fernregress_reports_a_pose_held_at_the_edge_of_the_trained_range() {
    let _heavy = heavy();
    let dir = scratch("edge");
    let model = small_model();
    let write = |name: &str, spec: &str, offset: &str| {
        let p = dir.join(name);
        let mut c = Command::new(ferncap_bin());
        c.args(["align", "performance", "--model"])
            .arg(&model)
            .args([
                "--performance",
                spec,
                "--offset",
                offset,
                "--frames",
                "150",
                "--out",
            ])
            .arg(&p);
        run_ok(c, "ferncap align performance");
        p
    };
    // the head turned 3.5° (the model is trained within ±3°) for 2.5 s at 60 fps
    let off = write("edge.json", "depth=1", "0,3.5,0,0,0,0");
    let msgs = range_edge_messages(&off);
    assert_eq!(msgs.len(), 1, "one message per episode: {msgs:?}");
    let m = &msgs[0];
    assert!(m.get::<f64>("fraction").unwrap() >= 0.9, "{m}");
    assert!(m.get::<f64>("seconds").unwrap() >= 1.0, "{m}");
    assert!(m.get::<u64>("frame").unwrap() >= 60, "{m}");
    // a performance inside the range posts nothing
    let inside = write("inside.json", "seed=1", "0,0,0,0,0,0");
    let msgs = range_edge_messages(&inside);
    assert!(msgs.is_empty(), "{msgs:?}");
}
