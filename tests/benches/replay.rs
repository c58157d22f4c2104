//! Live replay timing at a real UDP receiver: `takesrc is-live=true ! oscsink protocol=raw`
//! (the `ferncap run replay` graph) replays a 60 fps take to a socket on 127.0.0.1 and this
//! program's receiver thread stamps each datagram on arrival with the pipeline's clock
//! (GStreamer's system clock: CLOCK_MONOTONIC). Target: 2 ms or less per frame.
//!
//! Per frame it prints, in ms (median, p95, max):
//! * arrival − (t0 + pts): when the datagram arrived against when the state is due, t0 being
//!   the clock time of the first state (base time + its running time) and pts its recorded
//!   pts − the first one's; this includes the constant latency of the graph;
//! * the same less its median (the constant latency), and |arrival interval − pts interval|
//!   between consecutive frames: the timing error proper;
//! * takesrc push − due: how late takesrc pushed the state after its clock wait.
//!
//! It replays twice: with `oscsink processing-deadline=0`, as `ferncap run replay` does, and
//! with BaseSink's default deadline of 20 ms, which oscsink (live) adds to the latency it waits
//! for: every datagram then leaves 20 ms after it is due, and takesrc, blocked in the push
//! until then, pushes 20 ms − one frame late.
//!
//! `FERNCAP_REPLAY_STATES` sets the take's length (default 600 states, 10 s); the load average
//! is printed before and after, since a busy machine delays the threads that send and receive.
//!
//! `cargo bench -p ferncap-tests --bench replay`

use std::sync::{Arc, Mutex};
use std::time::Duration;

use ferncap_core::state::StateRecord;
use ferncap_core::timecode::Rate;
use gst::prelude::*;

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Median, p95 and max of `v` (sorted here).
fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.95), q(1.0))
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing to run.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let n: u64 = std::env::var("FERNCAP_REPLAY_STATES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600)
        .max(2);
    gst::init().expect("gst init");
    gstferncap::plugin_register_static().expect("register the plugin");

    let dir = std::env::temp_dir().join(format!("ferncap-bench-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch folder");
    let take = dir.join("take.jsonl");
    let rate = Rate::new(60, 1).expect("rate");
    let pts0 = 5_000_000_000u64;
    let text: String = (0..n)
        .map(|i| {
            StateRecord {
                frame: i,
                pts_ns: Some(pts0 + rate.ns_of(i)),
                timecode: None,
                weights: vec![("jawOpen".into(), 0.5)],
                rotation: [0.0, 0.0, 0.0, 1.0],
                translation_mm: [0.0; 3],
                confidence: 1.0,
                tracking: true,
            }
            .to_line()
        })
        .collect();
    std::fs::write(&take, text).expect("write the take");

    println!(
        "replay timing at a UDP receiver, {n} states at 60 fps ({} cores)",
        std::thread::available_parallelism().map_or(0, |c| c.get())
    );
    for (what, props) in [
        (
            "oscsink processing-deadline=0 (ferncap run replay)",
            "processing-deadline=0",
        ),
        ("oscsink default processing-deadline (20 ms)", ""),
    ] {
        measure(&take, n, pts0, what, props);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Replays `take` (`n` states from `pts0`) into `oscsink props` and prints the errors.
fn measure(take: &std::path::Path, n: u64, pts0: u64, what: &str, props: &str) {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    sock.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    let port = sock.local_addr().expect("addr").port();
    let clock = gst::SystemClock::obtain();
    let rclock = clock.clone();
    let receiver = std::thread::spawn(move || {
        // (recorded pts_ns, arrival clock time ns)
        let mut got: Vec<(u64, u64)> = Vec::new();
        let mut buf = [0u8; 65536];
        while (got.len() as u64) < n {
            let Ok(len) = sock.recv(&mut buf) else { break };
            let at = rclock.time().nseconds();
            let Ok((_, packet)) = rosc::decoder::decode_udp(&buf[..len]) else {
                continue;
            };
            let mut stack = vec![packet];
            while let Some(p) = stack.pop() {
                match p {
                    rosc::OscPacket::Bundle(b) => stack.extend(b.content),
                    rosc::OscPacket::Message(m) if m.addr == "/ferncap/frame" => {
                        if let Some(rosc::OscType::Long(p)) = m.args.get(1) {
                            got.push((*p as u64, at));
                        }
                    }
                    _ => {}
                }
            }
        }
        got
    });

    let pipeline = gst::parse::launch(&format!(
        "takesrc name=src location={} is-live=true \
         ! oscsink protocol=raw host=127.0.0.1 port={port} {props}",
        take.display()
    ))
    .expect("launch")
    .downcast::<gst::Pipeline>()
    .expect("a pipeline");
    pipeline.use_clock(Some(&clock));
    // (buffer PTS = running time, clock time when takesrc pushed it)
    let pushed: Arc<Mutex<Vec<(u64, u64)>>> = Arc::default();
    let p = pushed.clone();
    let pclock = clock.clone();
    pipeline
        .by_name("src")
        .and_then(|s| s.static_pad("src"))
        .expect("takesrc src pad")
        .add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            let at = pclock.time().nseconds();
            if let Some(pts) = info.buffer().and_then(|b| b.pts()) {
                p.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push((pts.nseconds(), at));
            }
            gst::PadProbeReturn::Ok
        });
    let load_before = loadavg();
    pipeline.set_state(gst::State::Playing).expect("play");
    let bus = pipeline.bus().expect("bus");
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(n / 60 + 30)) {
        match msg.view() {
            gst::MessageView::Eos(_) => break,
            gst::MessageView::Error(e) => panic!("replay failed: {}", e.error()),
            _ => {}
        }
    }
    let base = pipeline.base_time().expect("base time").nseconds();
    pipeline.set_state(gst::State::Null).expect("stop");
    let got = receiver.join().expect("receiver");
    let pushed = pushed.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let load_after = loadavg();
    assert_eq!(got.len() as u64, n, "every state arrives");
    assert_eq!(pushed.len() as u64, n, "every state is pushed");

    let rt0 = pushed[0].0;
    let due = |pts_ns: u64| base + rt0 + (pts_ns - pts0);
    let ms = |a: u64, b: u64| (a as f64 - b as f64).abs() * 1e-6;
    let arrival: Vec<f64> = got.iter().map(|&(p, at)| ms(at, due(p))).collect();
    let offset = stats(arrival.clone()).0;
    let jitter: Vec<f64> = arrival.iter().map(|a| (a - offset).abs()).collect();
    let interval: Vec<f64> = got
        .windows(2)
        .map(|w| ms(w[1].1 - w[0].1, w[1].0 - w[0].0))
        .collect();
    let push: Vec<f64> = pushed.iter().map(|&(pts, at)| ms(at, base + pts)).collect();
    println!("{what} (load average {load_before} before, {load_after} after):");
    for (what, v) in [
        ("arrival - (t0 + pts)", arrival),
        ("|arrival - (t0 + pts) - median|", jitter),
        ("|arrival interval - pts interval|", interval),
        ("takesrc push - due", push),
    ] {
        let over = v.iter().filter(|&&e| e > 2.0).count();
        let (m, p95, max) = stats(v);
        println!(
            "  {what:36} median {m:.3} ms, p95 {p95:.3} ms, max {max:.3} ms, {over} over 2 ms"
        );
    }
}
