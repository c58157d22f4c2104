//! End-to-end tests of the built `libgstferncap.so` under real `gst-launch-1.0` /
//! `gst-inspect-1.0` processes and the `ferncap` command, and a real OSC client.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ferncap_core::dataset::design::{Design, DesignKind};
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::eval::RegionDeformer;
use ferncap_core::regress::model_file;
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use ferncap_tests::*;
use gst::prelude::*;

const ELEMENTS: [&str; 10] = [
    "multicamsync",
    "undistort",
    "fernregress",
    "facefilter",
    "oscsink",
    "rigrender",
    "ferntrain",
    "takesrc",
    "faceoverlay",
    "retarget",
];

#[test]
fn gst_inspect_lists_the_elements_with_descriptions() {
    let mut c = gst_command("gst-inspect-1.0");
    c.arg(plugin_path());
    let out = run_ok(c, "gst-inspect-1.0 libgstferncap.so");
    let text = String::from_utf8_lossy(&out.stdout);
    for e in ELEMENTS {
        assert!(text.contains(e), "gst-inspect does not list {e}:\n{text}");
    }
    for e in ELEMENTS {
        let mut c = gst_command("gst-inspect-1.0");
        c.arg(e);
        let out = run_ok(c, &format!("gst-inspect-1.0 {e}"));
        let text = String::from_utf8_lossy(&out.stdout);
        let desc = text
            .lines()
            .find(|l| l.trim_start().starts_with("Description"))
            .and_then(|l| l.split_once("Description").map(|p| p.1.trim().to_string()))
            .unwrap_or_default();
        assert!(
            desc.split_whitespace().count() >= 5,
            "{e} has no real description: {desc:?}"
        );
    }
    // Every property our elements define (not their GStreamer base classes') has a real blurb.
    gst::init().unwrap();
    let plugin = gst::Plugin::load_file(plugin_path()).unwrap();
    assert_eq!(plugin.plugin_name(), "ferncap");
    for e in ELEMENTS {
        let el = gst::ElementFactory::make(e).build().unwrap();
        let own: Vec<_> = el
            .list_properties()
            .iter()
            .filter(|p| p.owner_type() == el.type_())
            .cloned()
            .collect();
        assert!(
            !own.is_empty() || e == "undistort",
            "{e} defines no properties"
        );
        for p in own {
            let blurb = p.blurb().unwrap_or("");
            assert!(
                blurb.split_whitespace().count() >= 4,
                "{e}.{}: no real description: {blurb:?}",
                p.name()
            );
        }
    }
}

#[test]
fn the_train_graph_writes_a_model() {
    let _heavy = heavy();
    let dir = scratch("train");
    let out = dir.join("graph.ferns");
    gst_launch(&format!(
        "rigrender design=basic viewpoints=4 ! ferntrain location={} stages=2 ferns=10 points=200",
        out.display()
    ));
    let m = model_file::load(&out).unwrap();
    assert_eq!(m.cameras.len(), 2);
    assert_eq!(m.blendshapes, Rig::default_actor().blendshape_names());
    assert_eq!(m.stages.len(), 2);
    assert_eq!(
        m.report.pairs,
        // the neutral, every blendshape at 1 and at 0.5 (the default steps), 4 viewpoints
        2 * Rig::default_actor().blendshape_count() + 1 + 4
    );
}

#[test]
fn the_demo_graph_runs_to_eos() {
    let _heavy = heavy();
    let model = small_model();
    let dir = scratch("demo");
    let take = dir.join("take.jsonl");
    gst_launch(&format!(
        "rigrender performance=seed=1 frames=40 is-live=true ! fernregress model={} ! facefilter ! tee name=t t. ! queue ! oscsink port=9 t. ! queue ! filesink location={}",
        model.display(),
        take.display()
    ));
    let lines: Vec<StateRecord> = std::fs::read_to_string(&take)
        .unwrap()
        .lines()
        .map(|l| StateRecord::from_line(l).unwrap())
        .collect();
    // Live: a loaded machine renders fewer than 40 frames in time (rigrender skips late
    // frames), so only presence and order are asserted; frame-exact checks run non-live.
    assert!(
        !lines.is_empty() && lines.len() <= 40,
        "{} states for 40 frames",
        lines.len()
    );
    assert!(lines.windows(2).all(|w| w[1].pts_ns > w[0].pts_ns));
}

fn perfect_sync(name: &str) -> String {
    let mut s: String = name
        .chars()
        .take(1)
        .flat_map(char::to_uppercase)
        .chain(name.chars().skip(1))
        .collect();
    if let Some(b) = s.strip_suffix("_L") {
        s = format!("{b}Left");
    } else if let Some(b) = s.strip_suffix("_R") {
        s = format!("{b}Right");
    }
    s
}

#[test]
fn a_real_osc_client_receives_the_demo_feed() {
    let _heavy = heavy();
    let Some(py) = python_osc() else { return };
    let model = small_model();
    let dir = scratch("osc");
    let portfile = dir.join("port");
    let msgs = dir.join("msgs.jsonl");
    let mut server = Command::new(py)
        .arg(scripts_dir().join("osc_server.py"))
        .arg(&portfile)
        .arg(&msgs)
        .arg("3")
        .stdout(Stdio::null())
        .spawn()
        .expect("python osc server");
    let t0 = Instant::now();
    while !portfile.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the OSC server did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let port: u16 = std::fs::read_to_string(&portfile)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let frames = 90;
    gst_launch(&format!(
        "rigrender performance=seed=1 frames={frames} ! fernregress model={} ! facefilter ! oscsink host=127.0.0.1 port={port} protocol=vmc",
        model.display()
    ));
    let status = server.wait().unwrap();
    assert!(status.success());
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(&msgs)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(!rows.is_empty(), "no OSC messages arrived");
    // bundles of at most 1,200 bytes
    assert!(
        rows.iter()
            .all(|r| r["bundle"] == true && r["size"].as_u64().unwrap() <= 1200),
        "every datagram is a bundle ≤ 1200 bytes"
    );
    // addresses and argument types
    let by_addr = |a: &str| {
        rows.iter()
            .filter(|r| r["address"] == a)
            .collect::<Vec<_>>()
    };
    let vals = by_addr("/VMC/Ext/Blend/Val");
    assert!(vals.iter().all(|r| r["types"] == "sf"));
    assert!(
        by_addr("/VMC/Ext/Blend/Apply")
            .iter()
            .all(|r| r["types"] == "")
    );
    let pos = by_addr("/VMC/Ext/Bone/Pos");
    assert!(
        !pos.is_empty()
            && pos
                .iter()
                .all(|r| r["types"] == "sfffffff" && r["args"][0] == "Head")
    );
    assert!(by_addr("/VMC/Ext/OK").iter().all(|r| r["types"] == "i"));
    let times = by_addr("/VMC/Ext/T");
    assert!(
        times.len() >= frames * 9 / 10,
        "{} of {frames} frames arrived",
        times.len()
    );
    assert!(times.iter().all(|r| r["types"] == "f"));
    // every blendshape name, in PerfectSync form
    let rig = Rig::default_actor();
    let names: Vec<String> = rig.blendshape_names();
    for n in &names {
        let ps = perfect_sync(n);
        assert!(
            vals.iter().any(|r| r["args"][0] == ps.as_str()),
            "no /VMC/Ext/Blend/Val for {ps}"
        );
    }
    // Values against the truth: rebuild each frame's mesh from what the client received (the
    // PerfectSync weights, and the head pose converted back from VMC's Unity frame: mirror X,
    // metres → mm) and measure its vertex error against the true mesh; it must be far
    // below the rest pose's.
    let mut spec = PerformanceSpec::parse("seed=1").unwrap();
    spec.frames = frames;
    let cams = ferncap_core::camera::CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let perf = Performance::generate(
        &spec,
        &names,
        &Design::new(DesignKind::Basic),
        cams.depth_axis(),
    );
    let mut pending: BTreeMap<String, f64> = BTreeMap::new();
    let mut pose: Option<Vec<f64>> = None;
    let mut received: Vec<(usize, FaceState)> = Vec::new();
    for r in &rows {
        match r["address"].as_str().unwrap_or("") {
            "/VMC/Ext/Blend/Val" => {
                pending.insert(
                    r["args"][0].as_str().unwrap().to_string(),
                    r["args"][1].as_f64().unwrap(),
                );
            }
            "/VMC/Ext/Bone/Pos" => {
                pose = Some((1..8).map(|k| r["args"][k].as_f64().unwrap()).collect())
            }
            "/VMC/Ext/T" => {
                let f = (r["args"][0].as_f64().unwrap() * perf.fps as f64).round() as usize;
                let p = pose.take().expect("a pose before the time");
                let weights = names
                    .iter()
                    .map(|n| *pending.get(&perfect_sync(n)).expect("every weight") as f32)
                    .collect();
                let rotation =
                    glam::Quat::from_xyzw(p[3] as f32, -p[4] as f32, -p[5] as f32, p[6] as f32)
                        .normalize();
                let translation = glam::Vec3::new(-p[0] as f32, p[1] as f32, p[2] as f32) * 1000.0;
                received.push((
                    f,
                    FaceState {
                        weights,
                        rotation,
                        translation,
                    },
                ));
                pending.clear();
            }
            _ => {}
        }
    }
    let region = RegionDeformer::new(&rig);
    let (mut est, mut truth, mut rest) = (Vec::new(), Vec::new(), Vec::new());
    let rest_state = FaceState::neutral(rig.blendshape_count());
    let (mut e_sum, mut r_sum) = (0.0f32, 0.0f32);
    let dist = |a: &[glam::Vec3], b: &[glam::Vec3]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (*x - *y).length())
            .sum::<f32>()
            / a.len() as f32
    };
    for (f, s) in &received {
        assert!(*f < perf.len(), "frame {f} out of the performance");
        region.positions(&perf.state(*f), &mut truth);
        region.positions(s, &mut est);
        region.positions(&rest_state, &mut rest);
        e_sum += dist(&est, &truth);
        r_sum += dist(&rest, &truth);
    }
    let ratio = e_sum / r_sum;
    println!(
        "OSC feed: mean vertex error {:.3} mm, rest pose {:.3} mm, ratio {ratio:.3}",
        e_sum / received.len() as f32,
        r_sum / received.len() as f32
    );
    assert!(
        ratio < 0.7,
        "the streamed state is not close to the truth: ratio {ratio}"
    );
}

#[test]
fn recording_then_retracking_gives_the_live_states() {
    let _heavy = heavy();
    let model = small_model();
    let dir = scratch("record");
    let mkv = dir.join("take.mkv");
    let live = dir.join("live.jsonl");
    let re = dir.join("retrack.jsonl");
    let mut c = Command::new(ferncap_bin());
    c.args(["run", "record", "frames=60", "live=false"])
        .arg(format!("model={}", model.display()))
        .arg(format!("out={}", mkv.display()))
        .arg(format!("take={}", live.display()));
    run_ok(c, "ferncap run record");
    let mut c = Command::new(ferncap_bin());
    c.args(["run", "retrack"])
        .arg(format!("model={}", model.display()))
        .arg(format!("in={}", mkv.display()))
        .arg(format!("out={}", re.display()));
    run_ok(c, "ferncap run retrack");
    let read = |p: &std::path::Path| -> Vec<StateRecord> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| StateRecord::from_line(l).unwrap())
            .collect()
    };
    let (a, b) = (read(&live), read(&re));
    assert_eq!(a.len(), 60, "live take");
    assert_eq!(b.len(), 60, "retracked take");
    for (x, y) in a.iter().zip(&b) {
        // The timecode (from the clock: the frames carry no timecode meta) survives Matroska
        // through the running time, frame for frame.
        assert!(x.timecode.is_some(), "frame {} has no timecode", x.frame);
        assert_eq!(x.timecode, y.timecode, "frame {}", x.frame);
        // Matroska stores timestamps in whole milliseconds.
        let (p, q) = (x.pts_ns.unwrap_or(0) as i64, y.pts_ns.unwrap_or(0) as i64);
        assert!(
            (p - q).abs() <= 500_000,
            "frame {}: timestamps {p} vs {q}",
            x.frame
        );
        for ((n1, v1), (n2, v2)) in x.weights.iter().zip(&y.weights) {
            assert_eq!(n1, n2);
            assert!(
                (v1 - v2).abs() < 1e-4,
                "frame {}: {n1} {v1} vs {v2}",
                x.frame
            );
        }
        for k in 0..3 {
            assert!((x.translation_mm[k] - y.translation_mm[k]).abs() < 1e-3);
        }
    }
    // tracking_cameras reaches fernregress: the model's own rig as a file retracks the same,
    // a preset is refused by name
    let own = dir.join("own-cameras.json");
    let cams = model_file::load(&model).unwrap().cameras;
    std::fs::write(&own, cams.to_json()).unwrap();
    let re2 = dir.join("retrack-own-cameras.jsonl");
    let mut c = Command::new(ferncap_bin());
    c.args(["run", "retrack"])
        .arg(format!("model={}", model.display()))
        .arg(format!("in={}", mkv.display()))
        .arg(format!("out={}", re2.display()))
        .arg(format!("tracking_cameras={}", own.display()));
    run_ok(c, "ferncap run retrack tracking_cameras=…");
    let c2 = read(&re2);
    assert_eq!(c2.len(), 60);
    for (x, y) in b.iter().zip(&c2) {
        assert_eq!(x.weights, y.weights, "frame {}", x.frame);
    }
    let o = Command::new(ferncap_bin())
        .args(["run", "retrack", "tracking_cameras=helmet-wide"])
        .arg(format!("model={}", model.display()))
        .arg(format!("in={}", mkv.display()))
        .arg(format!("out={}", dir.join("refused.jsonl").display()))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("a preset"), "{err}");
}

/// The record template with its source stamped like a camera that sends SMPTE timecode
/// (a `GstVideoTimeCodeMeta` on every frame, 60 fps from 09:59:59:50, jumping 5 minutes after
/// frame 29), run in-process; then the recording retracked with and without its live take.
#[test]
fn the_camera_timecode_survives_recording_and_retracking() {
    let _heavy = heavy();
    let model = small_model();
    let dir = scratch("record-timecode");
    let mkv = dir.join("take.mkv");
    let live = dir.join("live.jsonl");
    let mut c = Command::new(ferncap_bin());
    c.args(["run", "record", "--print", "frames=60", "live=false"])
        .arg(format!("model={}", model.display()))
        .arg(format!("out={}", mkv.display()))
        .arg(format!("take={}", live.display()));
    let line = String::from_utf8(run_ok(c, "ferncap run record --print").stdout).unwrap();
    let line = line
        .trim()
        .replacen(" ! tee name=t", " ! identity name=camera ! tee name=t", 1);
    assert!(line.contains("name=camera"), "{line}");
    gst::init().unwrap();
    gst::Plugin::load_file(plugin_path()).unwrap();
    let pipeline = gst::parse::launch(&line)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let camera_tc = |k: u32| -> gst_video::ValidVideoTimeCode {
        let mut tc: gst_video::ValidVideoTimeCode = gst_video::VideoTimeCode::new(
            gst::Fraction::new(60, 1),
            None,
            gst_video::VideoTimeCodeFlags::empty(),
            9,
            59,
            59,
            50,
            0,
        )
        .try_into()
        .unwrap();
        for _ in 0..k + if k >= 30 { 5 * 60 * 60 } else { 0 } {
            tc.increment_frame();
        }
        tc
    };
    let count = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let n = count.clone();
    pipeline
        .by_name("camera")
        .unwrap()
        .static_pad("src")
        .unwrap()
        .add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            if let Some(gst::PadProbeData::Buffer(ref mut buffer)) = info.data {
                let k = n.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                gst_video::VideoTimeCodeMeta::add(buffer.make_mut(), &camera_tc(k));
            }
            gst::PadProbeReturn::Ok
        })
        .unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let bus = pipeline.bus().unwrap();
    let msg = bus
        .timed_pop_filtered(
            gst::ClockTime::from_seconds(120),
            &[gst::MessageType::Eos, gst::MessageType::Error],
        )
        .expect("the recording ends");
    if let gst::MessageView::Error(e) = msg.view() {
        panic!("recording failed: {} ({:?})", e.error(), e.debug());
    }
    pipeline.set_state(gst::State::Null).unwrap();
    assert_eq!(count.load(std::sync::atomic::Ordering::SeqCst), 60);

    let retrack = |out: &std::path::Path, timecodes: Option<&std::path::Path>| {
        let mut c = Command::new(ferncap_bin());
        c.args(["run", "retrack"])
            .arg(format!("model={}", model.display()))
            .arg(format!("in={}", mkv.display()))
            .arg(format!("out={}", out.display()));
        if let Some(t) = timecodes {
            c.arg(format!("timecodes={}", t.display()));
        }
        run_ok(c, "ferncap run retrack");
        ferncap_core::state::read_take(out).unwrap()
    };
    let live_states = ferncap_core::state::read_take(&live).unwrap();
    let kept = retrack(&dir.join("kept.jsonl"), Some(&live));
    let clock = retrack(&dir.join("clock.jsonl"), None);
    assert_eq!(live_states.len(), 60, "live take");
    assert_eq!(kept.len(), 60, "retracked take");
    for (k, (a, b)) in live_states.iter().zip(&kept).enumerate() {
        // The live take has the camera's timecode, the retracked one the same, frame for frame.
        let want = camera_tc(k as u32).to_string();
        assert_eq!(
            a.timecode.map(|t| t.to_string()),
            Some(want.clone()),
            "live {k}"
        );
        assert_eq!(
            b.timecode.map(|t| t.to_string()),
            Some(want),
            "retracked {k}"
        );
    }
    // Without the live take, the retrack labels frames from the clock: not the camera's.
    assert_eq!(clock[0].timecode.unwrap().to_string(), "00:00:00:00");
    assert!(
        clock
            .iter()
            .zip(&kept)
            .all(|(c, k)| c.timecode != k.timecode)
    );
}

#[test]
fn a_live_replay_keeps_the_recorded_timing_at_an_osc_receiver() {
    let _heavy = heavy();
    let dir = scratch("replay");
    let take = dir.join("take.jsonl");
    // 150 states at 60 fps (2.5 s), with timecodes, starting at 12 s.
    let rate = ferncap_core::timecode::Rate::new(60, 1).unwrap();
    let tc0 = ferncap_core::timecode::Timecode::parse("10:00:00:00", rate).unwrap();
    let text: String = (0..150u64)
        .map(|i| {
            StateRecord {
                frame: i,
                pts_ns: Some(12_000_000_000 + rate.ns_of(i)),
                timecode: Some(tc0.add_frames(i)),
                weights: vec![("jawOpen".into(), 0.5)],
                rotation: [0.0, 0.0, 0.0, 1.0],
                translation_mm: [0.0; 3],
                confidence: 1.0,
                tracking: true,
            }
            .to_line()
        })
        .collect();
    std::fs::write(&take, text).unwrap();
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let port = sock.local_addr().unwrap().port();
    let receiver = std::thread::spawn(move || {
        let mut got: Vec<(i64, String, Instant)> = Vec::new();
        let mut buf = [0u8; 65536];
        while got.len() < 150 {
            let Ok(n) = sock.recv(&mut buf) else { break };
            let at = Instant::now();
            let Ok((_, packet)) = rosc::decoder::decode_udp(&buf[..n]) else {
                continue;
            };
            let mut pts = None;
            let mut tc = None;
            let mut stack = vec![packet];
            while let Some(p) = stack.pop() {
                match p {
                    rosc::OscPacket::Bundle(b) => stack.extend(b.content),
                    rosc::OscPacket::Message(m) if m.addr == "/ferncap/frame" => {
                        if let Some(rosc::OscType::Long(p)) = m.args.get(1) {
                            pts = Some(*p);
                        }
                    }
                    rosc::OscPacket::Message(m) if m.addr == "/ferncap/timecode" => {
                        if let Some(rosc::OscType::String(s)) = m.args.first() {
                            tc = Some(s.clone());
                        }
                    }
                    _ => {}
                }
            }
            if let (Some(p), Some(t)) = (pts, tc) {
                got.push((p, t, at));
            }
        }
        got
    });
    let mut c = Command::new(ferncap_bin());
    c.args(["run", "replay", "protocol=raw"])
        .arg(format!("take={}", take.display()))
        .arg(format!("port={port}"));
    run_ok(c, "ferncap run replay");
    let got = receiver.join().unwrap();
    assert_eq!(got.len(), 150, "every state arrives");
    // Arrival time against recorded time, after the constant offset (the median).
    let (p0, _, a0) = got[0];
    let offsets: Vec<f64> = got
        .iter()
        .map(|(p, _, a)| (*a - a0).as_secs_f64() * 1e3 - (p - p0) as f64 * 1e-6)
        .collect();
    let mut sorted = offsets.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let mut errs: Vec<f64> = offsets.iter().map(|o| (o - median).abs()).collect();
    errs.sort_by(f64::total_cmp);
    let pct = |q: f64| errs[((errs.len() - 1) as f64 * q) as usize];
    println!(
        "replay timing error per frame: median {:.3} ms, p95 {:.3} ms, max {:.3} ms (load \
         average {})",
        pct(0.5),
        pct(0.95),
        pct(1.0),
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    // Pacing, not speed: a shared machine delays some datagrams, so the test only asserts
    // that states arrive within a frame period of their recorded time (unpaced, the median
    // error would be about a second). The timing is measured by `cargo bench -p
    // ferncap-tests --bench replay` (figures in the README).
    assert!(
        pct(0.5) <= 1e3 / 60.0,
        "median replay timing error {:.3} ms: the replay is not paced",
        pct(0.5)
    );
    for (i, (p, t, _)) in got.iter().enumerate() {
        assert_eq!(
            *p as u64,
            12_000_000_000 + rate.ns_of(i as u64),
            "recorded pts_ns"
        );
        assert_eq!(*t, tc0.add_frames(i as u64).to_string(), "timecode");
    }
}

#[test]
fn a_closed_stdout_pipe_drops_the_output_and_keeps_the_work() {
    // `ferncap render … | head -0`: the reader is gone before the first line is written
    let dir = scratch("closed-pipe");
    let out = dir.join("views.png");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(ferncap_bin())
        .args([
            "render",
            "--rig",
            "default",
            "--weights",
            "jawOpen=0.5",
            "--out",
        ])
        .arg(&out)
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{:?}: {err}", o.status);
    assert!(!err.contains("panicked"), "{err}");
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
    let _ = std::fs::remove_dir_all(&dir);
}
