//! takesrc: every state once with its recorded timing, EOS at the end, seeking, live pacing,
//! and bad takes refused at start.

use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

use ferncap_core::state::StateRecord;
use gst::prelude::*;

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

/// A take of `n` states 20 ms apart, starting at 7 s.
fn write_take(name: &str, n: u64) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ferncap-takesrc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let text: String = (0..n)
        .map(|i| {
            StateRecord {
                frame: i,
                pts_ns: Some(7_000_000_000 + i * 20_000_000),
                timecode: None,
                weights: vec![("jawOpen".into(), i as f32 / n as f32)],
                rotation: [0.0, 0.0, 0.0, 1.0],
                translation_mm: [0.0; 3],
                confidence: 1.0,
                tracking: true,
            }
            .to_line()
        })
        .collect();
    std::fs::write(&path, text).unwrap();
    path
}

#[derive(Debug)]
struct Got {
    /// (PTS ns, frame, arrival).
    buffers: Vec<(u64, u64, Instant)>,
}

/// Runs `takesrc location=… [is-live] ! fakesink`, with an optional seek before playing.
fn run(path: &std::path::Path, live: bool, seek_to: Option<gst::ClockTime>) -> Result<Got, String> {
    init();
    let pipeline = gst::Pipeline::new();
    let src = gst::ElementFactory::make("takesrc")
        .property("location", path.to_str().unwrap())
        .property("is-live", live)
        .build()
        .unwrap();
    let sink = gst::ElementFactory::make("fakesink")
        .property("sync", false)
        .build()
        .unwrap();
    pipeline.add_many([&src, &sink]).unwrap();
    src.link(&sink).unwrap();
    let got = Arc::new(Mutex::new(Vec::new()));
    let g = got.clone();
    sink.static_pad("sink")
        .unwrap()
        .add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            if let Some(b) = info.buffer() {
                let map = b.map_readable().unwrap();
                let rec = StateRecord::from_line(std::str::from_utf8(&map).unwrap()).unwrap();
                g.lock()
                    .unwrap()
                    .push((b.pts().unwrap().nseconds(), rec.frame, Instant::now()));
            }
            gst::PadProbeReturn::Ok
        });
    let bus = pipeline.bus().unwrap();
    if let Some(pos) = seek_to {
        pipeline
            .set_state(gst::State::Paused)
            .map_err(|e| e.to_string())?;
        let _ = pipeline.state(gst::ClockTime::from_seconds(5));
        got.lock().unwrap().clear();
        pipeline
            .seek_simple(gst::SeekFlags::FLUSH | gst::SeekFlags::ACCURATE, pos)
            .map_err(|e| e.to_string())?;
        let _ = pipeline.state(gst::ClockTime::from_seconds(5));
    }
    if pipeline.set_state(gst::State::Playing).is_err() {
        let msg = bus
            .timed_pop_filtered(gst::ClockTime::from_seconds(1), &[gst::MessageType::Error])
            .and_then(|m| match m.view() {
                gst::MessageView::Error(e) => Some(e.error().to_string()),
                _ => None,
            })
            .unwrap_or_else(|| "state change failed".into());
        let _ = pipeline.set_state(gst::State::Null);
        return Err(msg);
    }
    let result = loop {
        let Some(m) = bus.timed_pop(gst::ClockTime::from_seconds(10)) else {
            break Err("timed out".to_string());
        };
        match m.view() {
            gst::MessageView::Eos(_) => break Ok(()),
            gst::MessageView::Error(e) => break Err(e.error().to_string()),
            _ => {}
        }
    };
    let _ = pipeline.set_state(gst::State::Null);
    result.map(|_| Got {
        buffers: got.lock().unwrap().clone(),
    })
}

#[test]
fn every_state_once_with_recorded_timing_then_eos() {
    let take = write_take("all.jsonl", 50);
    let got = run(&take, false, None).unwrap();
    assert_eq!(got.buffers.len(), 50);
    for (i, (pts, frame, _)) in got.buffers.iter().enumerate() {
        assert_eq!(*frame, i as u64);
        assert_eq!(
            *pts,
            i as u64 * 20_000_000,
            "PTS relative to the first state"
        );
    }
}

#[test]
fn a_seek_starts_at_the_first_state_at_or_after_the_position() {
    let take = write_take("seek.jsonl", 100);
    let got = run(&take, false, Some(gst::ClockTime::from_mseconds(1010))).unwrap();
    // 1.01 s → state 51 (1.02 s), then to the end.
    assert_eq!(got.buffers.first().map(|b| b.1), Some(51));
    assert_eq!(got.buffers.len(), 49);
    assert_eq!(got.buffers[0].0, 1_020_000_000);
}

#[test]
fn live_replay_keeps_the_recorded_spacing() {
    let take = write_take("live.jsonl", 40);
    let t0 = Instant::now();
    let got = run(&take, true, None).unwrap();
    let elapsed = t0.elapsed();
    assert_eq!(got.buffers.len(), 40);
    // 39 intervals of 20 ms: not faster than real time.
    assert!(elapsed >= Duration::from_millis(780), "{elapsed:?}");
    let a0 = got.buffers[0].2;
    let mut errs: Vec<f64> = got
        .buffers
        .iter()
        .enumerate()
        .map(|(i, b)| {
            assert_eq!(b.0 - got.buffers[0].0, i as u64 * 20_000_000, "PTS spacing");
            ((b.2 - a0).as_secs_f64() - i as f64 * 0.020).abs() * 1e3
        })
        .collect();
    errs.sort_by(f64::total_cmp);
    println!(
        "live pacing at the sink pad: median {:.3} ms, max {:.3} ms",
        errs[errs.len() / 2],
        errs[errs.len() - 1]
    );
    assert!(errs[errs.len() / 2] < 5.0, "{errs:?}");
}

#[test]
fn bad_takes_fail_the_start_with_the_line() {
    let take = write_take("bad.jsonl", 5);
    let text = std::fs::read_to_string(&take).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines.swap(2, 3);
    std::fs::write(&take, lines.join("\n") + "\n").unwrap();
    let err = run(&take, false, None).unwrap_err();
    assert!(err.contains("line 4") && err.contains("not after"), "{err}");
    let missing = take.with_file_name("none.jsonl");
    let err = run(&missing, false, None).unwrap_err();
    assert!(err.contains("none.jsonl"), "{err}");
    let no_pts = take.with_file_name("nopts.jsonl");
    std::fs::write(&no_pts, text.replace("\"pts_ns\":", "\"x\":")).unwrap();
    assert!(run(&no_pts, false, None).is_err());
}
