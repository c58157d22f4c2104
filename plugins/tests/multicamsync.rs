//! multicamsync: caps, stacking order, alignment by running time, size mismatch, EOS on one
//! view, stalled live camera, ground-truth meta.

use std::sync::Arc;
use std::sync::Once;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread;
use std::time::Duration;

use ferncap_core::state::StateRecord;
use gst::prelude::*;
use gst_check::Harness;
use gst_video::prelude::*;
use gstferncap::common;

const FRAME: u64 = 33_333_333; // 30 fps

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

fn caps(w: u32, h: u32) -> gst::Caps {
    gst::Caps::builder("video/x-raw")
        .field("format", "GRAY8")
        .field("width", w as i32)
        .field("height", h as i32)
        .field("framerate", gst::Fraction::new(30, 1))
        .build()
}

/// A constant GRAY8 frame (default stride) at `pts_ns`.
fn frame(w: u32, h: u32, value: u8, pts_ns: u64) -> gst::Buffer {
    let info = gst_video::VideoInfo::builder(gst_video::VideoFormat::Gray8, w, h)
        .build()
        .unwrap();
    let mut buf = gst::Buffer::from_mut_slice(vec![value; info.size()]);
    {
        let b = buf.get_mut().unwrap();
        b.set_pts(gst::ClockTime::from_nseconds(pts_ns));
        b.set_duration(gst::ClockTime::from_nseconds(FRAME));
    }
    buf
}

fn truth_record(frame: u64) -> StateRecord {
    StateRecord {
        frame,
        pts_ns: Some(frame * FRAME),
        timecode: None,
        weights: vec![
            ("jawOpen".into(), 0.25),
            ("smile".into(), frame as f32 / 10.0),
        ],
        rotation: [0.0, 0.0, 0.0, 1.0],
        translation_mm: [1.0, 2.0, 3.0],
        confidence: 1.0,
        tracking: true,
    }
}

/// The value of every pixel of view `k` of a stacked output frame, when they all agree.
fn view_value(buf: &gst::Buffer, out_caps: &gst::Caps, k: usize) -> Option<u8> {
    let info = gst_video::VideoInfo::from_caps(out_caps).unwrap();
    let views = common::views_from_caps(out_caps.structure(0).unwrap()).unwrap() as usize;
    let (w, vh) = (info.width() as usize, info.height() as usize / views);
    let frame = gst_video::VideoFrameRef::from_buffer_ref_readable(buf.as_ref(), &info).unwrap();
    let stride = frame.plane_stride()[0] as usize;
    let data = frame.plane_data(0).unwrap();
    let first = data[k * vh * stride];
    (0..vh)
        .all(|y| {
            let row = &data[(k * vh + y) * stride..][..w];
            row.iter().all(|&p| p == first)
        })
        .then_some(first)
}

struct Fixture {
    el: gst::Element,
    bus: gst::Bus,
    inputs: Vec<Harness>,
    out: Harness,
}

/// multicamsync with `sizes.len()` request pads, one harness feeding each and one taking
/// the output. The element runs on the test clock of the first input harness.
fn fixture(sizes: &[(u32, u32)], configure: impl FnOnce(&gst::Element)) -> Fixture {
    init();
    let el = gst::ElementFactory::make("multicamsync").build().unwrap();
    configure(&el);
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    for k in 0..sizes.len() {
        el.request_pad_simple(&format!("sink_{k}")).unwrap();
    }
    let mut out = Harness::new_empty();
    out.add_element_src_pad(&el.static_pad("src").unwrap());
    let inputs = sizes
        .iter()
        .enumerate()
        .map(|(k, &(w, h))| {
            let mut hk = Harness::with_element(&el, Some(&format!("sink_{k}")), None);
            hk.set_src_caps(caps(w, h));
            hk
        })
        .collect();
    Fixture {
        el,
        bus,
        inputs,
        out,
    }
}

fn out_caps(f: &Fixture) -> gst::Caps {
    f.out.sinkpad().unwrap().current_caps().unwrap()
}

fn stat_u64(el: &gst::Element, field: &str) -> u64 {
    el.property::<gst::Structure>("stats")
        .get::<u64>(field)
        .unwrap()
}

/// Pushes each view's buffers from its own thread (a real source's streaming thread), then
/// EOS; collects the output until EOS. The input harnesses are kept alive until the end.
fn run_threaded(f: &mut Fixture, streams: Vec<Vec<gst::Buffer>>) -> Vec<gst::Buffer> {
    let inputs = std::mem::take(&mut f.inputs);
    let handles: Vec<_> = inputs
        .into_iter()
        .zip(streams)
        .map(|(mut h, bufs)| {
            thread::spawn(move || {
                for b in bufs {
                    let _ = h.push(b);
                }
                h.push_event(gst::event::Eos::new());
                h
            })
        })
        .collect();
    let mut outputs = Vec::new();
    while let Some(b) = f.out.pull_until_eos().unwrap() {
        outputs.push(b);
    }
    f.inputs = handles.into_iter().map(|h| h.join().unwrap()).collect();
    outputs
}

#[test]
fn output_caps_for_two_and_three_views() {
    for n in [2usize, 3] {
        let mut f = fixture(&vec![(8, 4); n], |_| {});
        for (k, h) in f.inputs.iter_mut().enumerate() {
            h.push(frame(8, 4, k as u8, 0)).unwrap();
        }
        let out = f.out.pull().unwrap();
        let c = out_caps(&f);
        let s = c.structure(0).unwrap();
        assert_eq!(s.name(), "video/x-raw");
        assert_eq!(s.get::<&str>("format").unwrap(), "GRAY8");
        assert_eq!(s.get::<i32>("width").unwrap(), 8);
        assert_eq!(s.get::<i32>("height").unwrap(), 4 * n as i32);
        assert_eq!(s.get::<i32>(common::VIEWS_FIELD).unwrap(), n as i32);
        assert_eq!(
            s.get::<gst::Fraction>("framerate").unwrap(),
            gst::Fraction::new(30, 1)
        );
        assert_eq!(out.size(), 8 * 4 * n);
        assert_eq!(out.pts(), Some(gst::ClockTime::ZERO));
        assert_eq!(out.duration(), Some(gst::ClockTime::from_nseconds(FRAME)));
    }
}

#[test]
fn views_are_stacked_in_pad_order() {
    // 6 px wide: GRAY8 rows are padded to 8 bytes, so strides are exercised too.
    let mut f = fixture(&[(6, 5); 3], |_| {});
    let values = [10u8, 200, 77];
    for (h, v) in f.inputs.iter_mut().zip(values) {
        h.push(frame(6, 5, v, 0)).unwrap();
    }
    let out = f.out.pull().unwrap();
    let c = out_caps(&f);
    for (k, v) in values.iter().enumerate() {
        assert_eq!(view_value(&out, &c, k), Some(*v), "view {k}");
    }
}

#[test]
fn frames_pair_by_running_time() {
    let mut f = fixture(&[(8, 4); 3], |_| {});
    let at = |offset_ms: u64, k: u64| offset_ms * 1_000_000 + k * FRAME;
    // sink_0: the reference camera, 20 ms + k frames.
    let s0: Vec<_> = (0..6)
        .map(|k| frame(8, 4, 100 + k as u8, at(20, k)))
        .collect();
    // sink_1 runs 15 ms ahead; it drops frame 2, and sends frame 3 twice (the copy arrives
    // too late for any instant and must be dropped).
    let mut s1 = Vec::new();
    for k in 0..6u64 {
        if k == 2 {
            continue;
        }
        s1.push(frame(8, 4, 150 + k as u8, at(5, k)));
        if k == 3 {
            s1.push(frame(8, 4, 99, at(5, k) + 1_000_000));
        }
    }
    // sink_2 lags 12 ms behind.
    let s2: Vec<_> = (0..6)
        .map(|k| frame(8, 4, 200 + k as u8, at(32, k)))
        .collect();

    let outputs = run_threaded(&mut f, vec![s0, s1, s2]);
    let c = out_caps(&f);
    assert_eq!(outputs.len(), 6);
    for (k, out) in outputs.iter().enumerate() {
        let k8 = k as u8;
        assert_eq!(
            out.pts(),
            Some(gst::ClockTime::from_nseconds(at(20, k as u64))),
            "output {k} PTS is its instant"
        );
        assert_eq!(view_value(out, &c, 0), Some(100 + k8), "output {k} view 0");
        let v1 = if k == 2 { 151 } else { 150 + k8 };
        assert_eq!(view_value(out, &c, 1), Some(v1), "output {k} view 1");
        assert_eq!(view_value(out, &c, 2), Some(200 + k8), "output {k} view 2");
    }
    assert_eq!(stat_u64(&f.el, "repeated-0"), 0);
    assert_eq!(stat_u64(&f.el, "repeated-1"), 1);
    assert_eq!(stat_u64(&f.el, "dropped-1"), 1);
    assert_eq!(stat_u64(&f.el, "repeated-2"), 0);
    assert_eq!(stat_u64(&f.el, "frames"), 6);
}

#[test]
fn mismatched_sizes_fail_negotiation() {
    let mut f = fixture(&[(8, 4), (16, 4)], |_| {});
    f.inputs[0].push(frame(8, 4, 1, 0)).unwrap();
    let _ = f.inputs[1].push(frame(16, 4, 2, 0));
    let msg = f
        .bus
        .timed_pop_filtered(gst::ClockTime::from_seconds(10), &[gst::MessageType::Error])
        .expect("an error message");
    let gst::MessageView::Error(err) = msg.view() else {
        unreachable!()
    };
    let text = err.error().to_string();
    assert_eq!(msg.src(), Some(f.el.upcast_ref::<gst::Object>()));
    assert!(err.error().matches(gst::CoreError::Negotiation), "{text}");
    for part in ["sink_0", "sink_1", "8x4", "16x4"] {
        assert!(text.contains(part), "error {text:?} does not name {part}");
    }
    // The views stay refused and nothing comes out. The error message is posted before the
    // aggregator hands the failed flow to its sink pads, so a push right after it can still
    // be queued (Ok); from then on every push is refused (NotNegotiated once the failure has
    // reached the pad; Flushing or Error if the aggregator is already shutting down).
    let t0 = std::time::Instant::now();
    let mut k = 1;
    let mut r = f.inputs[0].push(frame(8, 4, 1, FRAME));
    while r.is_ok() && t0.elapsed() < Duration::from_secs(5) {
        thread::sleep(Duration::from_millis(20));
        k += 1;
        r = f.inputs[0].push(frame(8, 4, 1, k * FRAME));
    }
    assert!(
        r.is_err(),
        "a refused view accepted {k} buffers in 5 s: {r:?}"
    );
    assert!(f.out.try_pull().is_none());
}

#[test]
fn eos_on_one_view_repeats_it_until_all_end() {
    let mut f = fixture(&[(8, 4); 2], |_| {});
    let s0: Vec<_> = (0..5)
        .map(|k| frame(8, 4, 10 + k as u8, k * FRAME))
        .collect();
    let s1: Vec<_> = (0..2)
        .map(|k| frame(8, 4, 50 + k as u8, k * FRAME))
        .collect();
    let outputs = run_threaded(&mut f, vec![s0, s1]);
    let c = out_caps(&f);
    assert_eq!(outputs.len(), 5, "output goes on after sink_1's EOS");
    for (k, out) in outputs.iter().enumerate() {
        assert_eq!(view_value(out, &c, 0), Some(10 + k as u8));
        let v1 = if k < 2 { 50 + k as u8 } else { 51 };
        assert_eq!(view_value(out, &c, 1), Some(v1), "output {k} view 1");
    }
    assert_eq!(stat_u64(&f.el, "repeated-1"), 3);
    assert_eq!(stat_u64(&f.el, "repeated-0"), 0);
    // pull_until_eos returned None: EOS went downstream once both views ended.
    let mut ended = false;
    while let Some(m) = f.bus.pop() {
        if let gst::MessageView::Info(i) = m.view() {
            ended |= i.error().to_string().contains("sink_1 ended");
        }
    }
    assert!(ended, "an info message names the ended camera");
}

#[test]
fn truth_meta_of_first_view_is_copied() {
    let mut f = fixture(&[(8, 4); 2], |_| {});
    let s0: Vec<_> = (0..3)
        .map(|k| {
            let mut b = frame(8, 4, 1, k * FRAME);
            common::set_truth(b.get_mut().unwrap(), &truth_record(k)).unwrap();
            b
        })
        .collect();
    let s1: Vec<_> = (0..3)
        .map(|k| {
            let mut b = frame(8, 4, 2, k * FRAME);
            common::set_truth(b.get_mut().unwrap(), &truth_record(1000 + k)).unwrap();
            b
        })
        .collect();
    let outputs = run_threaded(&mut f, vec![s0, s1]);
    assert_eq!(outputs.len(), 3);
    for (k, out) in outputs.iter().enumerate() {
        let t = common::truth(out).expect("truth meta on output").unwrap();
        assert_eq!(
            t,
            truth_record(k as u64),
            "output {k} carries sink_0's truth"
        );
    }
}

/// A camera frame's SMPTE timecode, 30 fps, `frames` after 10:00:00:00.
fn camera_timecode(frames: u32) -> gst_video::ValidVideoTimeCode {
    let mut tc: gst_video::ValidVideoTimeCode = gst_video::VideoTimeCode::new(
        gst::Fraction::new(30, 1),
        None,
        gst_video::VideoTimeCodeFlags::empty(),
        10,
        0,
        0,
        0,
        0,
    )
    .try_into()
    .unwrap();
    for _ in 0..frames {
        tc.increment_frame();
    }
    tc
}

#[test]
fn camera_timecode_meta_is_carried_onto_the_stacked_frame() {
    let mut f = fixture(&[(8, 4); 2], |_| {});
    // sink_0 carries no timecode on its first frame; sink_1 ends early.
    let s0: Vec<_> = (0..5u64)
        .map(|k| {
            let mut b = frame(8, 4, 1, k * FRAME);
            if k > 0 {
                gst_video::VideoTimeCodeMeta::add(b.get_mut().unwrap(), &camera_timecode(k as u32));
            }
            b
        })
        .collect();
    let s1: Vec<_> = (0..2u64)
        .map(|k| {
            let mut b = frame(8, 4, 2, k * FRAME);
            gst_video::VideoTimeCodeMeta::add(
                b.get_mut().unwrap(),
                &camera_timecode(100 + k as u32),
            );
            b
        })
        .collect();
    // and after its frame 2, sink_0 stops sending timecodes: counted on by a frame
    let s0: Vec<_> = s0
        .into_iter()
        .enumerate()
        .map(|(k, mut b)| {
            if k >= 3 {
                let b = b.make_mut();
                while let Some(m) = b.meta_mut::<gst_video::VideoTimeCodeMeta>() {
                    m.remove().unwrap();
                }
            }
            b
        })
        .collect();
    let outputs = run_threaded(&mut f, vec![s0, s1]);
    assert_eq!(outputs.len(), 5);
    let got: Vec<String> = outputs
        .iter()
        .map(|o| {
            o.meta::<gst_video::VideoTimeCodeMeta>()
                .expect("a timecode meta on every stacked frame")
                .tc()
                .to_string()
        })
        .collect();
    // frame 0: sink_0 has none, sink_1's; then sink_0's; then counted on from the last
    assert_eq!(
        got,
        [
            "10:00:03:10",
            "10:00:00:01",
            "10:00:00:02",
            "10:00:00:03",
            "10:00:00:04"
        ]
    );
}

#[test]
fn no_truth_meta_without_one_on_first_view() {
    let mut f = fixture(&[(8, 4); 2], |_| {});
    let s1: Vec<_> = (0..2)
        .map(|k| {
            let mut b = frame(8, 4, 2, k * FRAME);
            common::set_truth(b.get_mut().unwrap(), &truth_record(k)).unwrap();
            b
        })
        .collect();
    let s0 = (0..2).map(|k| frame(8, 4, 1, k * FRAME)).collect();
    let outputs = run_threaded(&mut f, vec![s0, s1]);
    assert_eq!(outputs.len(), 2);
    assert!(outputs.iter().all(|o| common::truth(o).is_none()));
}

/// Live (the harnesses report live latency) with the harness's test clock: a camera that stops
/// delivering is repeated at the deadline, warned about once, counted, and recovers.
#[test]
fn stalled_live_camera_is_repeated_with_a_warning() {
    let timeout = gst::ClockTime::from_mseconds(50);
    let mut f = fixture(&[(8, 4); 2], |el| {
        el.set_property("timeout", timeout.nseconds());
        el.set_property("latency", gst::ClockTime::from_mseconds(10));
    });
    // LATENCY: upstream (0) + latency (10 ms) + timeout (50 ms).
    assert_eq!(
        f.out.query_latency(),
        Some(gst::ClockTime::from_mseconds(60))
    );

    f.inputs[0].push(frame(8, 4, 1, 0)).unwrap();
    f.inputs[1].push(frame(8, 4, 101, 0)).unwrap();
    let c0 = f.out.pull().unwrap();
    let c = out_caps(&f);
    assert_eq!(view_value(&c0, &c, 1), Some(101));

    // sink_1 stalls for two frames: each output waits for the deadline (the test clock is
    // cranked to it), then repeats sink_1's last frame.
    for k in 1..3u64 {
        f.inputs[0]
            .push(frame(8, 4, 1 + k as u8, k * FRAME))
            .unwrap();
        f.inputs[0].crank_single_clock_wait().unwrap();
        let out = f.out.pull().unwrap();
        assert_eq!(out.pts(), Some(gst::ClockTime::from_nseconds(k * FRAME)));
        assert_eq!(view_value(&out, &c, 0), Some(1 + k as u8));
        assert_eq!(view_value(&out, &c, 1), Some(101), "stalled view repeats");
    }
    let stats = f.el.property::<gst::Structure>("stats");
    assert_eq!(stats.get::<u64>("repeated-1").unwrap(), 2);
    assert!(stats.get::<bool>("stalled-1").unwrap());

    // It comes back.
    f.inputs[1].push(frame(8, 4, 103, 3 * FRAME)).unwrap();
    f.inputs[0].push(frame(8, 4, 4, 3 * FRAME)).unwrap();
    let out = f.out.pull().unwrap();
    assert_eq!(view_value(&out, &c, 1), Some(103));
    let stats = f.el.property::<gst::Structure>("stats");
    assert_eq!(stats.get::<u64>("repeated-1").unwrap(), 2);
    assert_eq!(stats.get::<u64>("repeated-0").unwrap(), 0);
    assert!(!stats.get::<bool>("stalled-1").unwrap());

    let mut warnings = Vec::new();
    while let Some(m) = f.bus.pop() {
        if let gst::MessageView::Warning(w) = m.view() {
            warnings.push(w.error().to_string());
        }
    }
    assert_eq!(warnings.len(), 1, "one warning per stall: {warnings:?}");
    assert!(warnings[0].contains("sink_1"), "{warnings:?}");
}

/// A camera that never delivers shows black and is warned about.
#[test]
fn camera_without_frames_is_black_when_live() {
    let mut f = fixture(&[(8, 4); 2], |el| {
        el.set_property("timeout", gst::ClockTime::from_mseconds(20).nseconds());
    });
    assert_eq!(
        f.out.query_latency(),
        Some(gst::ClockTime::from_mseconds(20))
    );
    f.inputs[0].push(frame(8, 4, 9, 0)).unwrap();
    f.inputs[0].crank_single_clock_wait().unwrap();
    let out = f.out.pull().unwrap();
    let c = out_caps(&f);
    assert_eq!(view_value(&out, &c, 0), Some(9));
    assert_eq!(view_value(&out, &c, 1), Some(0));
    assert_eq!(stat_u64(&f.el, "repeated-1"), 1);
    let warned = std::iter::from_fn(|| f.bus.pop())
        .any(|m| matches!(m.view(), gst::MessageView::Warning(_)));
    assert!(warned);
}

fn pipeline_with(desc: &str) -> (gst::Pipeline, gst::Element) {
    init();
    let pipeline = gst::parse::launch(desc)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap();
    let m = pipeline.by_name("m").unwrap();
    (pipeline, m)
}

/// Real pipeline, live: two `videotestsrc is-live=true` cameras; the second one's valve closes
/// after a while. Output continues with repeated frames, a warning is posted, the counter grows.
#[test]
fn stalled_camera_in_live_pipeline() {
    let (pipeline, m) = pipeline_with(
        "multicamsync name=m timeout=40000000 ! fakesink name=out sync=false signal-handoffs=true \
         videotestsrc is-live=true ! video/x-raw,format=GRAY8,width=32,height=24,framerate=30/1 ! m.sink_0 \
         videotestsrc is-live=true pattern=ball ! video/x-raw,format=GRAY8,width=32,height=24,framerate=30/1 \
           ! valve name=v ! m.sink_1",
    );
    let sink = pipeline.by_name("out").unwrap();
    let count = Arc::new(AtomicU64::new(0));
    {
        let count = count.clone();
        sink.connect("handoff", false, move |_| {
            count.fetch_add(1, Ordering::SeqCst);
            None
        });
    }
    let bus = pipeline.bus().unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    thread::sleep(Duration::from_millis(700));
    let before = count.load(Ordering::SeqCst);
    assert!(before > 5, "frames flow while both cameras run ({before})");
    assert_eq!(stat_u64(&m, "repeated-0"), 0);
    let repeated_before = stat_u64(&m, "repeated-1");
    // Whatever the start-up posted (a slow machine may delay a first frame) is not counted.
    let mut errors = Vec::new();
    while let Some(msg) = bus.pop() {
        if let gst::MessageView::Error(e) = msg.view() {
            errors.push(e.error().to_string());
        }
    }

    pipeline.by_name("v").unwrap().set_property("drop", true);
    thread::sleep(Duration::from_millis(1000));
    let after = count.load(Ordering::SeqCst);
    let repeated = stat_u64(&m, "repeated-1");
    let stalled = m
        .property::<gst::Structure>("stats")
        .get::<bool>("stalled-1")
        .unwrap();
    let mut warnings = Vec::new();
    while let Some(msg) = bus.pop() {
        match msg.view() {
            gst::MessageView::Warning(w) if msg.src() == Some(m.upcast_ref()) => {
                let text = w.error().to_string();
                if text.contains("sink_1") {
                    warnings.push(text)
                }
            }
            gst::MessageView::Error(e) => errors.push(e.error().to_string()),
            _ => {}
        }
    }
    let views = sink
        .static_pad("sink")
        .and_then(|p| p.current_caps())
        .and_then(|c| c.structure(0).and_then(common::views_from_caps));
    pipeline.set_state(gst::State::Null).unwrap();

    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(views, Some(2));
    assert!(
        after - before > 15,
        "output goes on while sink_1 is stalled ({before} → {after})"
    );
    assert!(
        repeated > repeated_before + 10,
        "sink_1's frames are repeated ({repeated_before} → {repeated})"
    );
    assert!(stalled);
    assert_eq!(warnings.len(), 1, "one warning for the stall: {warnings:?}");
    assert!(warnings[0].contains("stalled"), "{warnings:?}");
}

/// Non-live files: the launch line of the README runs to EOS with 30 stacked frames.
#[test]
fn non_live_pipeline_runs_to_eos() {
    let (pipeline, m) = pipeline_with(
        "multicamsync name=m ! appsink name=out sync=false \
         videotestsrc num-buffers=30 ! video/x-raw,format=GRAY8,width=320,height=240 ! m.sink_0 \
         videotestsrc num-buffers=30 pattern=ball ! video/x-raw,format=GRAY8,width=320,height=240 ! m.sink_1",
    );
    let appsink = pipeline.by_name("out").unwrap();
    pipeline.set_state(gst::State::Playing).unwrap();
    let mut n = 0;
    let mut caps = None;
    while let Some(s) = appsink.emit_by_name::<Option<gst::Sample>>("pull-sample", &[]) {
        caps = s.caps_owned();
        n += 1;
    }
    let bus = pipeline.bus().unwrap();
    let msg = bus
        .timed_pop_filtered(
            gst::ClockTime::from_seconds(10),
            &[gst::MessageType::Eos, gst::MessageType::Error],
        )
        .unwrap();
    pipeline.set_state(gst::State::Null).unwrap();
    assert!(matches!(msg.view(), gst::MessageView::Eos(_)), "{msg:?}");
    assert_eq!(n, 30);
    let caps = caps.unwrap();
    let s = caps.structure(0).unwrap();
    assert_eq!(s.get::<i32>("height").unwrap(), 480);
    assert_eq!(s.get::<i32>(common::VIEWS_FIELD).unwrap(), 2);
    assert_eq!(stat_u64(&m, "repeated-0") + stat_u64(&m, "repeated-1"), 0);
}
