//! The `retarget` element in a pipeline with the built plugin and the example cdylib
//! (`libferncap_retarget_arkit.so`): states in through appsrc, retargeted states out.

use std::path::PathBuf;

use ferncap_core::state::StateRecord;
use ferncap_tests::*;
use gst::prelude::*;

fn arkit() -> PathBuf {
    let p = profile_dir().join("libferncap_retarget_arkit.so");
    assert!(
        p.exists(),
        "{} is missing: build the workspace first (make test does)",
        p.display()
    );
    p
}

fn record(frame: u64, names: &[&str], w: &[f32]) -> StateRecord {
    StateRecord {
        frame,
        pts_ns: Some(frame * 16_666_667),
        weights: names
            .iter()
            .map(|n| n.to_string())
            .zip(w.iter().copied())
            .collect(),
        rotation: [0.01, -0.02, 0.03, 0.99935],
        translation_mm: [1.5, -2.0, 0.25],
        confidence: 0.875,
        tracking: frame != 1,
        // the retarget element rewrites only the weights: the timecode passes through
        timecode: ferncap_core::timecode::Rate::new(60, 1)
            .and_then(|r| {
                ferncap_core::timecode::Timecode::parse(&format!("10:00:00:{frame:02}"), r)
            })
            .ok(),
    }
}

/// Runs `appsrc ! retarget <props> ! appsink` over `input`; the output records, or the first
/// error message.
fn run(props: &str, input: &[StateRecord]) -> Result<Vec<StateRecord>, String> {
    gst::init().unwrap();
    gst::Plugin::load_file(plugin_path()).unwrap();
    let launch = format!(
        "appsrc name=src format=time caps=application/x-ferncap-state ! retarget name=r {props} ! appsink name=sink sync=false"
    );
    let pipeline = gst::parse::launch(&launch)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let src = pipeline.by_name("src").unwrap();
    let sink = pipeline.by_name("sink").unwrap();
    let bus = pipeline.bus().unwrap();
    let fail = |pipeline: &gst::Pipeline| {
        let msg = bus
            .timed_pop_filtered(gst::ClockTime::from_seconds(10), &[gst::MessageType::Error])
            .map(|m| match m.view() {
                gst::MessageView::Error(e) => e.error().to_string(),
                _ => String::new(),
            })
            .unwrap_or_else(|| "no error message".into());
        let _ = pipeline.set_state(gst::State::Null);
        msg
    };
    if pipeline.set_state(gst::State::Playing).is_err() {
        return Err(fail(&pipeline));
    }
    for r in input {
        let mut b = gst::Buffer::from_mut_slice(r.to_line().into_bytes());
        b.get_mut()
            .unwrap()
            .set_pts(r.pts_ns.map(gst::ClockTime::from_nseconds));
        let _ = src.emit_by_name::<gst::FlowReturn>("push-buffer", &[&b]);
    }
    let _ = src.emit_by_name::<gst::FlowReturn>("end-of-stream", &[]);
    let mut out = Vec::new();
    loop {
        let s = sink.emit_by_name::<Option<gst::Sample>>(
            "try-pull-sample",
            &[&gst::ClockTime::from_seconds(5)],
        );
        let Some(s) = s else { break };
        let b = s.buffer().unwrap();
        let m = b.map_readable().unwrap();
        let rec = StateRecord::from_line(std::str::from_utf8(&m).unwrap()).unwrap();
        assert_eq!(b.pts().map(|t| t.nseconds()), rec.pts_ns, "buffer PTS kept");
        out.push(rec);
    }
    let error = bus
        .pop_filtered(&[gst::MessageType::Error])
        .map(|m| match m.view() {
            gst::MessageView::Error(e) => e.error().to_string(),
            _ => String::new(),
        });
    let name = pipeline
        .by_name("r")
        .unwrap()
        .property::<Option<String>>("plugin-name");
    let _ = pipeline.set_state(gst::State::Null);
    match error {
        Some(e) => Err(e),
        None => {
            assert_eq!(name.as_deref(), Some("arkit-52"));
            Ok(out)
        }
    }
}

#[test]
fn retarget_maps_ict_names_to_arkit_and_keeps_every_other_field() {
    let ict = [
        "jawOpen",
        "mouthClose",
        "eyeBlink_L",
        "browInnerUp_L",
        "browInnerUp_R",
    ];
    let input = vec![
        record(0, &ict, &[0.2, 0.6, 0.3, 0.1, 0.5]),
        record(1, &ict, &[0.7, 0.1, 0.9, 0.0, 0.0]),
        // the rig's names change: a new instance maps them
        record(2, &["jawOpen", "eyeBlink_R"], &[0.4, 0.8]),
    ];
    let plugin = format!("plugin={} config=blink-gain=1.5", arkit().display());
    let out = run(&plugin, &input).unwrap();
    assert_eq!(out.len(), 3);
    for (o, i) in out.iter().zip(&input) {
        assert_eq!(o.weights.len(), 52);
        assert_eq!(o.weights[0].0, "eyeBlinkLeft");
        let mut expect = i.clone();
        expect.weights = o.weights.clone();
        assert_eq!(o, &expect, "only the weights change");
    }
    let w = |r: &StateRecord, n: &str| r.weights.iter().find(|(k, _)| k == n).unwrap().1;
    assert_eq!(w(&out[0], "jawOpen"), 0.2);
    assert_eq!(w(&out[0], "mouthClose"), 0.2);
    assert_eq!(w(&out[0], "browInnerUp"), 0.5);
    assert!((w(&out[0], "eyeBlinkLeft") - 0.45).abs() < 1e-6);
    assert_eq!(w(&out[1], "eyeBlinkLeft"), 1.0);
    assert_eq!(w(&out[2], "eyeBlinkRight"), 1.0);
    assert_eq!(w(&out[2], "eyeBlinkLeft"), 0.0);
}

#[test]
fn retarget_errors_name_the_problem() {
    let ict = ["jawOpen"];
    let input = vec![record(0, &ict, &[0.5])];
    let e = run("plugin=/nonexistent/libnope.so", &input).unwrap_err();
    assert!(
        e.contains("/nonexistent/libnope.so") && e.contains("no such file"),
        "{e}"
    );
    let e = run("", &input).unwrap_err();
    assert!(e.contains("No plugin"), "{e}");
    // a file that is not a plugin
    let e = run(&format!("plugin={}", plugin_path().display()), &input).unwrap_err();
    assert!(e.contains("has no symbol ferncap_retarget_v1"), "{e}");
    let p = arkit();
    for (cfg, want) in [
        (
            "blink-gain=x",
            "create failed: blink-gain \"x\" is not a number",
        ),
        (
            "test-fail=nan",
            "Frame 0: retarget plugin \"arkit-52\": returned a non-finite value NaN for target \"eyeBlinkLeft\"",
        ),
        ("test-fail=count", "wrote 51 values for 52 targets"),
        ("test-fail=panic", "panic in process"),
    ] {
        let e = run(&format!("plugin={} config={cfg}", p.display()), &input).unwrap_err();
        assert!(e.contains(want), "{cfg}: {e}");
    }
}
