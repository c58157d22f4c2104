//! `ferncap cameras` end to end on recorded device descriptions (and on real devices when
//! this machine has them).

use std::path::PathBuf;
use std::process::Command;

use ferncap_tests::*;
use gst::prelude::*;

fn fixture(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../pipelines/fixtures/v4l2")
        .join(name)
        .display()
        .to_string()
}

fn ferncap(args: &[&str]) -> std::process::Output {
    Command::new(ferncap_bin()).args(args).output().unwrap()
}

fn has_video_devices() -> bool {
    std::fs::read_dir("/dev")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .any(|e| e.file_name().to_string_lossy().starts_with("video"))
        })
        .unwrap_or(false)
}

#[test]
fn cameras_lists_real_devices_or_says_there_are_none() {
    let o = ferncap(&["cameras", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let list = v.as_array().unwrap();
    if !has_video_devices() {
        eprintln!("skipped the device checks: no /dev/video* on this machine");
        assert!(list.is_empty());
        let o = ferncap(&["cameras"]);
        assert!(String::from_utf8_lossy(&o.stdout).contains("no V4L2 devices"));
        return;
    }
    assert!(!list.is_empty());
    for d in list {
        assert!(d["path"].as_str().unwrap().starts_with("/dev/video"), "{d}");
        assert!(d["driver"].as_str().is_some_and(|s| !s.is_empty()), "{d}");
    }
}

#[test]
fn stage_writes_a_launch_line_that_parses() {
    let dir = scratch("cameras");
    let out = dir.join("stage.launch");
    let (l, r) = (fixture("ov9281-left.txt"), fixture("ov9281-right.txt"));
    let o = Command::new(ferncap_bin())
        .args([
            "cameras",
            "stage",
            &l,
            &r,
            "--calibration",
            "helmet-wide",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        text.contains("GREY 1280×720 at 60 fps (GRAY8, no conversion)"),
        "{text}"
    );
    assert!(text.contains("multicamsync timeout 25 ms"), "{text}");
    let o = Command::new(ferncap_bin())
        .args(["run", "--print"])
        .arg(&out)
        .arg("model=actor.ferns")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(
        line.contains("extra-controls=\"c,auto_exposure=1,exposure_time_absolute=157,gain=0\""),
        "{line}"
    );
    // the line builds (every element, property and caps parses; nothing is started)
    gst::init().unwrap();
    gst::Plugin::load_file(plugin_path()).unwrap();
    let p = gst::parse::launch(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
    let bin = p.downcast::<gst::Bin>().unwrap();
    let srcs: Vec<gst::Element> = bin
        .iterate_elements()
        .into_iter()
        .filter_map(|e| e.ok())
        .filter(|e| e.factory().is_some_and(|f| f.name() == "v4l2src"))
        .collect();
    assert_eq!(srcs.len(), 2);
    let ctl = srcs[0]
        .property::<Option<gst::Structure>>("extra-controls")
        .unwrap();
    assert_eq!(ctl.get::<i32>("exposure_time_absolute").unwrap(), 157);

    // cameras that cannot share a rate are refused, with their rates
    let o = ferncap(&[
        "cameras",
        "stage",
        &l,
        &fixture("pal-capture.txt"),
        "--calibration",
        "helmet-wide",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("cannot share a frame rate")
            && err.contains("50 fps, 25 fps"),
        "{err}"
    );
    // the wrong number of cameras for the calibration
    let o = ferncap(&["cameras", "stage", &l, "--calibration", "helmet-wide"]);
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("1 cameras given, the calibration helmet-wide has 2")
    );
}

#[test]
fn lock_plans_on_recordings_and_needs_real_devices_to_set() {
    let c = fixture("c920.txt");
    let o = ferncap(&[
        "cameras",
        "lock",
        &c,
        "--exposure",
        "120",
        "--power-line",
        "50",
        "--dry-run",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for want in [
        "would set auto_exposure = 1",
        "would set exposure_time_absolute = 120",
        "would set white_balance_automatic = 0",
        "would set power_line_frequency = 1",
    ] {
        assert!(text.contains(want), "{want}: {text}");
    }
    let o = ferncap(&["cameras", "lock", &c, "--exposure", "9000", "--dry-run"]);
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("outside exposure_time_absolute's range 3…2047")
    );
    let o = ferncap(&["cameras", "lock", &c]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot be locked (use --dry-run)"));
    if !has_video_devices() {
        eprintln!("skipped locking a real camera: no /dev/video* on this machine");
    }
}
