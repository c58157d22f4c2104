//! Issue 10 end to end, with the built `ferncap` command:
//! - every template that `ferncap run` accepts runs as long as its source (one test each; the
//!   V4L2 sources of the stage templates are replaced by live test sources);
//! - a take keeps every state under a slow consumer, and a full disk stops the recording with
//!   an error that names the file;
//! - Ctrl-C or SIGTERM during each phase of `ferncap train` over an existing model leaves the
//!   old model intact (exit 130) or writes a complete new one (exit 0);
//! - numeric options take negative values in the form `--help` shows.

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ferncap_core::camera::CameraRig;
use ferncap_core::regress::model_file;
use ferncap_core::rig::Rig;
use ferncap_core::state::{StateRecord, read_take};
use ferncap_tests::*;

/// Counts OSC `/ferncap/frame` messages (oscsink protocol=raw) arriving on a local port, and
/// keeps the latest frame time they carry.
struct Listener {
    port: u16,
    frames: Arc<AtomicUsize>,
    last_pts: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// The `pts_ns` argument of each `/ferncap/frame` message in a datagram: the address (16
/// bytes padded), the type tags `,ihfT` (8), then `i frame` and `h pts_ns` (big-endian).
fn frame_times(d: &[u8]) -> Vec<i64> {
    let mut out = Vec::new();
    let key = b"/ferncap/frame\0";
    let mut i = 0;
    while let Some(k) = d[i..].windows(key.len()).position(|w| w == key) {
        let at = i + k + 16 + 8 + 4;
        if let Some(b) = d.get(at..at + 8) {
            out.push(i64::from_be_bytes(b.try_into().unwrap_or([0; 8])));
        }
        i += k + key.len();
    }
    out
}

impl Listener {
    fn new() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let port = sock.local_addr().unwrap().port();
        let frames = Arc::new(AtomicUsize::new(0));
        let last_pts = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (f, l, s) = (frames.clone(), last_pts.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            while !s.load(Ordering::Relaxed) {
                if let Ok(n) = sock.recv(&mut buf) {
                    for t in frame_times(&buf[..n]) {
                        f.fetch_add(1, Ordering::Relaxed);
                        l.fetch_max(t.max(0) as u64, Ordering::Relaxed);
                    }
                }
            }
        });
        Listener {
            port,
            frames,
            last_pts,
            stop,
            thread: Some(thread),
        }
    }

    /// Frames received and the latest frame time (s), after a moment for the last datagrams.
    fn finish(mut self) -> (usize, f64) {
        std::thread::sleep(Duration::from_millis(300));
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        (
            self.frames.load(Ordering::Relaxed),
            self.last_pts.load(Ordering::Relaxed) as f64 / 1e9,
        )
    }
}

fn ferncap(args: &[&str]) -> Command {
    let mut c = Command::new(ferncap_bin());
    c.args(args);
    c
}

/// Runs with a time limit; returns the output (killed and failed when over).
fn run_for(mut c: Command, limit: Duration, what: &str) -> Output {
    c.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = c.spawn().unwrap_or_else(|e| panic!("{what}: {e}"));
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "{what} did not finish within {limit:?} (frozen?):\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A camera-rig JSON of a preset, placed for the default actor.
fn rig_json(dir: &Path, preset: &str) -> PathBuf {
    let rig = Rig::default_actor();
    let cams = CameraRig::load(preset, rig.face_center()).unwrap();
    let p = dir.join(format!("{preset}.json"));
    std::fs::write(&p, cams.to_json()).unwrap();
    p
}

/// A tiny mono-front model, once per test binary.
fn mono_model() -> PathBuf {
    static M: OnceLock<PathBuf> = OnceLock::new();
    M.get_or_init(|| {
        let out = scratch("mono").join("mono.ferns");
        let o = run_for(
            ferncap(&[
                "train",
                "--design",
                "basic",
                "--cameras",
                "mono-front",
                "--viewpoints",
                "4",
                "--stages",
                "2",
                "--ferns",
                "10",
                "--points",
                "200",
                "--out",
                out.to_str().unwrap(),
            ]),
            Duration::from_secs(300),
            "train mono",
        );
        ok(&o, "ferncap train --cameras mono-front");
        out
    })
    .clone()
}

/// The filled template `name`, with `from` replaced by `to` (each must occur), written as a
/// `.launch` file.
fn variant(name: &str, values: &[String], edits: &[(&str, &str)], dir: &Path) -> PathBuf {
    let mut args = vec!["run", name, "--print"];
    args.extend(values.iter().map(String::as_str));
    let out = ferncap(&args).output().unwrap();
    ok(&out, "ferncap run --print");
    let mut text = String::from_utf8(out.stdout).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{name}: no {from:?} in {text}");
        text = text.replace(from, to);
    }
    let p = dir.join(format!("{name}-variant.launch"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn the_demo_template_runs_as_long_as_its_source() {
    let _g = heavy();
    let model = small_model();
    let l = Listener::new();
    // 300 live frames (5 s); the unread monitor branch froze it at about 109 frames.
    let t0 = Instant::now();
    let out = run_for(
        ferncap(&[
            "run",
            "demo",
            &format!("model={}", model.display()),
            "frames=300",
            "protocol=raw",
            &format!("port={}", l.port),
        ]),
        Duration::from_secs(90),
        "ferncap run demo",
    );
    ok(&out, "ferncap run demo");
    let (frames, last) = l.finish();
    println!(
        "demo: {frames} frames over OSC in {:?}, the last at {last:.2} s",
        t0.elapsed()
    );
    // A live source renders what it can in time and skips the rest, so the count depends on
    // the machine; the feed must reach the end of the 5 s performance.
    assert!(frames >= 60, "only {frames} frames arrived");
    assert!(
        last >= 4.5,
        "the feed stopped at {last:.2} s of 5 s (frozen after ~109 frames?)"
    );
}

#[test]
fn the_stage_templates_run_as_long_as_their_cameras() {
    let _g = heavy();
    let dir = scratch("stage");
    let camera = "videotestsrc is-live=true num-buffers=120 pattern=ball do-timestamp=true";
    for (name, model, calib, sources) in [
        (
            "stage-mono",
            mono_model(),
            rig_json(&dir, "mono-front"),
            vec!["v4l2src device=/dev/video0 do-timestamp=true"],
        ),
        (
            "stage-stereo",
            small_model(),
            rig_json(&dir, "helmet-wide"),
            vec![
                "v4l2src device=/dev/video0 do-timestamp=true",
                "v4l2src device=/dev/video2 do-timestamp=true",
            ],
        ),
    ] {
        let l = Listener::new();
        let values = vec![
            format!("model={}", model.display()),
            format!("calibration={}", calib.display()),
            format!("port={}", l.port),
            "protocol=raw".to_string(),
        ];
        let edits: Vec<(&str, &str)> = sources.iter().map(|s| (*s, camera)).collect();
        let launch = variant(name, &values, &edits, &dir);
        let out = run_for(
            ferncap(&["run", launch.to_str().unwrap()]),
            Duration::from_secs(90),
            name,
        );
        ok(&out, name);
        let (frames, last) = l.finish();
        println!("{name}: {frames} of 120 camera frames over OSC, the last at {last:.2} s");
        assert!(frames >= 30, "{name}: {frames} of 120 frames");
        assert!(
            last >= 3.5,
            "{name}: the feed stopped at {last:.2} s of 4 s"
        );
    }
}

/// Frame numbers of a take: must be 0, 1, 2, … with no gap.
fn contiguous(take: &[StateRecord], what: &str) {
    for (i, r) in take.iter().enumerate() {
        assert_eq!(r.frame, i as u64, "{what}: a state is missing before {i}");
    }
}

/// Retracks `mkv` into a take with the retrack template.
fn retrack(mkv: &Path, model: &Path, out: &Path) -> Vec<StateRecord> {
    let o = run_for(
        ferncap(&[
            "run",
            "retrack",
            &format!("in={}", mkv.display()),
            &format!("model={}", model.display()),
            &format!("out={}", out.display()),
        ]),
        Duration::from_secs(120),
        "ferncap run retrack",
    );
    ok(&o, "ferncap run retrack");
    read_take(out).unwrap()
}

#[test]
fn the_record_and_retrack_templates_keep_every_frame_under_a_slow_consumer() {
    let _g = heavy();
    let dir = scratch("take-integrity");
    let model = small_model();
    let (mkv, take) = (dir.join("take.mkv"), dir.join("live.jsonl"));
    // Live at 60 fps, into a take writer that needs 25 ms a state (40 fps).
    let values = vec![
        format!("model={}", model.display()),
        "frames=150".to_string(),
        format!("out={}", mkv.display()),
        format!("take={}", take.display()),
    ];
    let take_sink = format!("! filesink location={}", take.display());
    let slow = format!("! identity sleep-time=25000 {take_sink}");
    let launch = variant("record", &values, &[(&take_sink, &slow)], &dir);
    let out = run_for(
        ferncap(&["run", launch.to_str().unwrap()]),
        Duration::from_secs(120),
        "record (slow consumer)",
    );
    ok(&out, "record with a slow take writer");
    let live = read_take(&take).unwrap();
    contiguous(&live, "live take");
    // every recorded frame has its state: the retrack finds as many frames, at the same times
    let re = retrack(&mkv, &model, &dir.join("retrack.jsonl"));
    assert!(live.len() >= 30, "{} states", live.len());
    assert_eq!(
        live.len(),
        re.len(),
        "the live take and the recording differ"
    );
    // the same frames: Matroska keeps timestamps in whole milliseconds
    for (a, b) in live.iter().zip(&re) {
        let (p, q) = (a.pts_ns.unwrap_or(0) as i64, b.pts_ns.unwrap_or(0) as i64);
        assert!((p - q).abs() <= 500_000, "frame {}: {p} vs {q}", a.frame);
    }
    contiguous(&re, "retracked take");
    println!("record: {} frames, every one in the take", live.len());
}

#[test]
fn a_full_disk_stops_the_recording_with_an_error_naming_the_file() {
    let _g = heavy();
    let dir = scratch("full-disk");
    let model = small_model();
    for (out, take) in [
        (
            "/dev/full".to_string(),
            dir.join("a.jsonl").display().to_string(),
        ),
        (
            dir.join("b.mkv").display().to_string(),
            "/dev/full".to_string(),
        ),
    ] {
        let o = run_for(
            ferncap(&[
                "run",
                "record",
                &format!("model={}", model.display()),
                "frames=120",
                &format!("out={out}"),
                &format!("take={take}"),
            ]),
            Duration::from_secs(120),
            "record onto a full disk",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains("No space left") && err.contains("writing /dev/full"),
            "{err}"
        );
    }
}

#[test]
fn the_train_template_writes_a_model() {
    let _g = heavy();
    let out = scratch("train-template").join("t.ferns");
    let o = run_for(
        ferncap(&[
            "run",
            "train",
            &format!("out={}", out.display()),
            "stages=2",
            "ferns=10",
            "points=200",
        ]),
        Duration::from_secs(300),
        "ferncap run train",
    );
    ok(&o, "ferncap run train");
    assert_eq!(model_file::load(&out).unwrap().stages.len(), 2);
}

/// `ferncap train --direct` trains on what the element graph gives ferntrain, so both give
/// the same model. The viewpoint pairs' rotations are what tells them apart: the graph
/// carries them through rigrender's truth, which normalises the quaternions, and the direct
/// path trained on them as drawn (an ulp or two off unit length), which drifted to another
/// model.
#[test]
fn direct_training_gives_the_graphs_model() {
    let _g = heavy();
    let dir = scratch("direct-graph");
    let train = |out: &Path, design: &[&str], direct: bool| {
        let out = out.display().to_string();
        let mut args = vec!["train"];
        args.extend_from_slice(design);
        args.extend_from_slice(&[
            "--viewpoints",
            "6",
            "--stages",
            "2",
            "--ferns",
            "10",
            "--points",
            "200",
            "--seed",
            "3",
            "--out",
            &out,
        ]);
        if direct {
            args.push("--direct");
        }
        let o = run_for(ferncap(&args), Duration::from_secs(300), "ferncap train");
        ok(&o, "ferncap train");
        model_file::load(Path::new(&out)).unwrap()
    };
    // basic, and lit with sampled combinations under its drawn lights (the graph marks
    // those frames in their truth meta, the direct path by their lighting), half of the
    // drawn lights mixes of two (rigrender's light-mix and the design's own draw alike)
    let lit = [
        "--design",
        "lit",
        "--illuminations",
        "2",
        "--light-pool",
        "overhead,dim",
        "--combination-share",
        "0.5",
        "--light-mix",
        "0.5",
    ];
    for (name, design) in [("basic", &["--design", "basic"][..]), ("lit", &lit[..])] {
        let graph = train(&dir.join(format!("{name}-graph.ferns")), design, false);
        let direct = train(&dir.join(format!("{name}-direct.ferns")), design, true);
        assert!(graph.transforms.len() > 1, "{name}: viewpoints were drawn");
        assert_eq!(graph.transforms, direct.transforms, "{name}");
        assert_eq!(graph.expressions, direct.expressions, "{name}");
        assert_eq!(
            graph.report.stage_error_mm, direct.report.stage_error_mm,
            "{name}"
        );
        assert!(graph.stages == direct.stages, "{name}: the stages differ");
        assert!(
            graph.check == direct.check,
            "{name}: the appearance checks differ"
        );
        assert_eq!(graph.observability, direct.observability, "{name}");
        // the combinations seed tracking but have no appearance template
        let (ne, nt) = (graph.expressions.len(), graph.check.expressions.len());
        if name == "lit" {
            assert!(nt < ne, "{name}: {nt} templates of {ne} expressions");
        } else {
            assert_eq!(nt, ne, "{name}");
        }
    }
}

fn stderr_lines(child: &mut std::process::Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    rx
}

#[test]
fn an_interrupt_in_any_phase_of_training_keeps_the_old_model_or_writes_a_whole_new_one() {
    let _g = heavy();
    let dir = scratch("signals");
    let target = dir.join("actor.ferns");
    let old = std::fs::read(small_model()).unwrap();
    // (signal, phase line to wait for, extra delay): before the pipeline (no line), while
    // rendering, while training, and late (training or writing, whichever it is).
    let cases: &[(&str, Option<&str>, u64)] = &[
        ("INT", None, 50),
        ("INT", Some("rendering"), 300),
        ("TERM", Some("rendering"), 800),
        ("INT", Some("training on"), 100),
        ("TERM", Some("training on"), 400),
        ("INT", Some("training on"), 900),
        ("INT", Some("training on"), 1600),
    ];
    let mut outcomes = Vec::new();
    for &(sig, phase, delay) in cases {
        std::fs::write(&target, &old).unwrap();
        let mut child = ferncap(&[
            "train",
            "--design",
            "basic",
            "--viewpoints",
            "24",
            "--stages",
            "5",
            "--ferns",
            "60",
            "--points",
            "500",
            "--seed",
            "2",
            "--out",
            target.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
        let lines = stderr_lines(&mut child);
        let mut seen = Vec::new();
        if let Some(p) = phase {
            let t0 = Instant::now();
            while !seen.iter().any(|l: &String| l.contains(p)) {
                match lines.recv_timeout(Duration::from_secs(120)) {
                    Ok(l) => seen.push(l),
                    Err(_) => panic!("no {p:?} line within {:?}: {seen:?}", t0.elapsed()),
                }
            }
        }
        std::thread::sleep(Duration::from_millis(delay));
        // the shell's own kill: no procps needed
        let _ = Command::new("sh")
            .arg("-c")
            .arg(format!("kill -{sig} {}", child.id()))
            .status();
        let status = child.wait().unwrap();
        seen.extend(lines.try_iter());
        let now = std::fs::read(&target).unwrap();
        let what = format!("SIG{sig} {delay} ms after {phase:?}: {status}, {seen:?}");
        if now == old {
            // intact: the run said it was interrupted (130), or it was killed before its
            // handler was installed
            assert!(
                status.code() == Some(130) || status.code().is_none(),
                "{what}"
            );
            if status.code() == Some(130) {
                assert!(
                    seen.iter().any(|l| l.contains("unchanged")),
                    "{what}: no message"
                );
            }
            outcomes.push("intact");
        } else {
            let m = model_file::load(&target)
                .unwrap_or_else(|e| panic!("{what}: a broken model was left: {e}"));
            assert_eq!(m.stages.len(), 5, "{what}");
            assert_eq!(status.code(), Some(0), "{what}");
            outcomes.push("new");
        }
        // no temporary file is left behind
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["actor.ferns".to_string()], "{what}");
    }
    println!("interrupts: {outcomes:?}");
    // the rendering and early training interrupts must have cancelled
    assert!(
        outcomes[1..4].iter().all(|o| *o == "intact"),
        "{outcomes:?}"
    );
}

#[test]
fn numeric_options_take_negative_values_as_help_shows() {
    let dir = scratch("negative");
    let help = ferncap(&["render", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("--rotation-deg <X,Y,Z>"), "{help}");
    assert!(help.contains("--translation-mm <X,Y,Z>"), "{help}");
    let png = dir.join("v.png");
    for args in [
        vec!["--rotation-deg", "-3,0,0", "--translation-mm", "0,-2.5,4"],
        vec!["--rotation-deg=-3,1.5,-2", "--light-rotation", "-30"],
        vec!["--rotation-deg", "1,2,3"],
    ] {
        let mut a = vec!["render", "--out", png.to_str().unwrap()];
        a.extend(args.iter().copied());
        let o = ferncap(&a).output().unwrap();
        ok(&o, &format!("ferncap {a:?}"));
    }
    // out-of-range, non-finite and malformed values name the option and its range
    for (args, needle) in [
        (vec!["render", "--rotation-deg", "1,2"], "--rotation-deg"),
        (
            vec!["render", "--translation-mm", "NaN,0,0"],
            "[-1000, 1000]",
        ),
        (vec!["train", "--st-mm", "NaN"], "--st-mm"),
        (vec!["train", "--viewpoints", "2000000"], "0..=1000000"),
        (vec!["train", "--rotation-deg", "-3"], "[0, 45]"),
        (vec!["train", "--depth", "40"], "1..=12"),
        (vec!["train", "--pair-radius-mm", "inf"], "--pair-radius-mm"),
        (vec!["bench", "--model", "x", "--frames", "0"], "1..=100000"),
    ] {
        let o = ferncap(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
