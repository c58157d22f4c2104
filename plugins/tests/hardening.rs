//! Hardening (issue 10) of the elements: ferntrain never replaces a model with an interrupted
//! one, facefilter and oscsink can skip bad lines of a live feed, and a fernregress error
//! stops the pipeline cleanly every time.

use std::path::PathBuf;
use std::sync::Once;
use std::time::{Duration, Instant};

use ferncap_core::regress::model_file;
use ferncap_core::state::StateRecord;
use gst::prelude::*;
use gst_check::Harness;
use gstferncap::common::{TrainDoneInfo, TrainProgressInfo};

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ferncap-hardening-{}-{name}", std::process::id()))
}

fn pipeline(launch: &str) -> gst::Pipeline {
    init();
    gst::parse::launch(launch)
        .unwrap()
        .downcast::<gst::Pipeline>()
        .unwrap()
}

/// Runs to EOS or an error; returns the messages.
fn run(p: &gst::Pipeline) -> Vec<gst::Message> {
    let bus = p.bus().unwrap();
    p.set_state(gst::State::Playing).unwrap();
    let mut out = Vec::new();
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(300)) {
        let end = matches!(
            msg.view(),
            gst::MessageView::Eos(_) | gst::MessageView::Error(_)
        );
        out.push(msg);
        if end {
            break;
        }
    }
    p.set_state(gst::State::Null).unwrap();
    out
}

fn errors(msgs: &[gst::Message]) -> Vec<String> {
    msgs.iter()
        .filter_map(|m| match m.view() {
            gst::MessageView::Error(e) => Some(e.error().to_string()),
            _ => None,
        })
        .collect()
}

fn done(msgs: &[gst::Message]) -> Option<TrainDoneInfo> {
    msgs.iter().find_map(|m| match m.view() {
        gst::MessageView::Element(e) => e.structure().and_then(TrainDoneInfo::from_structure),
        _ => None,
    })
}

const OLD: &[u8] = b"the good model of yesterday";

#[test]
fn stopping_the_pipeline_while_training_cancels_and_keeps_the_old_model() {
    let location = temp("cancel.ferns");
    std::fs::write(&location, OLD).unwrap();
    // The paper's settings: training takes many seconds, far longer than the cancel.
    let p = pipeline(&format!(
        "rigrender design=basic viewpoints=4 ! ferntrain location={}",
        location.display()
    ));
    let bus = p.bus().unwrap();
    p.set_state(gst::State::Playing).unwrap();
    let mut training = false;
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(300)) {
        match msg.view() {
            gst::MessageView::Element(e)
                if e.structure()
                    .and_then(TrainProgressInfo::from_structure)
                    .is_some() =>
            {
                training = true;
                break;
            }
            gst::MessageView::Eos(_) | gst::MessageView::Error(_) => break,
            _ => {}
        }
    }
    assert!(training, "no progress message");
    let t0 = Instant::now();
    p.set_state(gst::State::Null).unwrap();
    let stop = t0.elapsed();
    assert!(stop < Duration::from_secs(5), "cancelling took {stop:?}");
    assert_eq!(
        std::fs::read(&location).unwrap(),
        OLD,
        "the old model was touched"
    );
    // nothing else (no temporary file) is left in the folder for this model
    let dir = location.parent().unwrap();
    let stem = location.file_name().unwrap().to_string_lossy().into_owned();
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(&stem) && *n != stem)
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    std::fs::remove_file(&location).ok();
}

#[test]
fn an_early_eos_writes_no_model_unless_a_partial_set_is_allowed() {
    let location = temp("partial.ferns");
    std::fs::write(&location, OLD).unwrap();
    // viewpoints=4: 79 frames announced (1 + 2·37 expressions + 4); the stream ends after 10 (identity passes N − 1).
    let launch = |extra: &str| {
        format!(
            "rigrender design=basic viewpoints=4 validation=false ! identity eos-after=11 ! ferntrain \
             location={} stages=2 ferns=10 points=200 {extra}",
            location.display()
        )
    };
    let msgs = run(&pipeline(&launch("")));
    let e = errors(&msgs);
    assert!(
        e.iter()
            .any(|e| e.contains("10 of the 79 frames") && e.contains("no model written")),
        "{e:?}"
    );
    assert!(done(&msgs).is_none());
    assert_eq!(std::fs::read(&location).unwrap(), OLD);

    let msgs = run(&pipeline(&launch("allow-partial=true")));
    assert!(errors(&msgs).is_empty(), "{:?}", errors(&msgs));
    let d = done(&msgs).expect("a model");
    assert!(d.partial);
    assert_eq!(d.pairs, 10);
    assert_eq!(model_file::load(&location).unwrap().report.pairs, 10);

    // A complete stream is not partial.
    let msgs = run(&pipeline(&format!(
        "rigrender design=basic viewpoints=0 ! ferntrain location={} stages=1 ferns=5 \
         points=100",
        location.display()
    )));
    assert!(!done(&msgs).expect("a model").partial);
    std::fs::remove_file(&location).ok();
}

fn line(frame: u64) -> Vec<u8> {
    // Parsed from JSON, not built field by field, so that fields added to StateRecord later
    // (with serde defaults) need no change here.
    let text = format!(
        r#"{{"frame":{frame},"pts_ns":{},"weights":{{"jawOpen":0.25}},"rotation":[0,0,0,1],"translation_mm":[0,1,2],"confidence":0.8,"tracking":true}}"#,
        frame * 1_000_000
    );
    StateRecord::from_line(&text)
        .unwrap()
        .to_line()
        .into_bytes()
}

const BAD: [&[u8]; 4] = [
    b"{\"frame\": 3, \"oops\"\n",
    b"\xff\xfe not text",
    b"{\"frame\":1,\"weights\":{\"a\":NaN}}\n",
    b"",
];

fn harness(factory: &str, props: &[(&str, &str)]) -> (Harness, gst::Bus) {
    init();
    let el = gst::ElementFactory::make(factory).build().unwrap();
    for (k, v) in props {
        el.set_property_from_str(k, v);
    }
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    let src = (factory == "facefilter").then_some("src");
    let mut h = Harness::with_element(&el, Some("sink"), src);
    assert!(h.push_event(gst::event::StreamStart::new("hardening")));
    h.set_src_caps_str("application/x-ferncap-state");
    (h, bus)
}

fn warnings(bus: &gst::Bus) -> Vec<String> {
    std::iter::from_fn(|| bus.pop())
        .filter_map(|m| match m.view() {
            gst::MessageView::Warning(w) => Some(w.error().to_string()),
            gst::MessageView::Error(e) => Some(format!("ERROR {}", e.error())),
            _ => None,
        })
        .collect()
}

#[test]
fn a_live_feed_skips_and_counts_bad_lines_a_take_stays_strict() {
    for factory in ["facefilter", "oscsink"] {
        let props: &[(&str, &str)] = if factory == "oscsink" {
            &[
                ("skip-bad-lines", "true"),
                ("host", "127.0.0.1"),
                ("port", "9"),
                ("sync", "false"),
            ]
        } else {
            &[("skip-bad-lines", "true")]
        };
        let (mut h, bus) = harness(factory, props);
        let mut good = 0;
        for i in 0..12u64 {
            let data: Vec<u8> = if i % 3 == 1 {
                BAD[(i / 3) as usize].to_vec()
            } else {
                good += 1;
                line(i)
            };
            let mut b = gst::Buffer::from_mut_slice(data);
            b.get_mut()
                .unwrap()
                .set_pts(gst::ClockTime::from_mseconds(i));
            assert_eq!(h.push(b), Ok(gst::FlowSuccess::Ok), "{factory} buffer {i}");
        }
        let el = h.element().unwrap();
        assert_eq!(el.property::<u64>("bad-lines"), 4, "{factory}");
        let w: Vec<String> = warnings(&bus)
            .into_iter()
            .filter(|w| !w.contains("Cannot send OSC"))
            .collect();
        // one warning at once, the rest paced (within a second: no more)
        assert_eq!(w.len(), 1, "{factory}: {w:?}");
        assert!(w[0].contains("not valid face state lines"), "{w:?}");
        if factory == "facefilter" {
            // only the good lines come out, filtered
            let mut n = 0;
            while let Some(b) = h.try_pull() {
                let m = b.map_readable().unwrap();
                StateRecord::from_line(std::str::from_utf8(&m).unwrap()).unwrap();
                n += 1;
            }
            assert_eq!(n, good);
        }

        // Strict (the default): the first bad line is an error.
        let (mut h, bus) = harness(factory, &props[1..]);
        assert!(h.push(gst::Buffer::from_mut_slice(line(0))).is_ok());
        assert_eq!(
            h.push(gst::Buffer::from_slice(BAD[0])),
            Err(gst::FlowError::Error)
        );
        let w = warnings(&bus);
        assert!(
            w.iter()
                .any(|e| e.starts_with("ERROR") && e.contains("not a valid face state line")),
            "{factory}: {w:?}"
        );
    }
}

#[test]
fn a_state_line_has_a_size_cap() {
    let (mut h, bus) = harness("facefilter", &[]);
    let mut big = b"{\"frame\":1,\"weights\":{".to_vec();
    big.resize(2 << 20, b' ');
    assert_eq!(
        h.push(gst::Buffer::from_mut_slice(big)),
        Err(gst::FlowError::Error)
    );
    let w = warnings(&bus);
    assert!(w.iter().any(|e| e.contains("state line")), "{w:?}");
}

/// The reproduction of the issue: short buffers into fernregress. Every run ends with
/// fernregress's error and stops cleanly (the source pad task, stuck in a sink waiting to
/// preroll on the EOS that follows the error, is released by the state change to NULL).
#[test]
fn a_fernregress_error_stops_the_pipeline_cleanly_every_time() {
    init();
    let dir = temp("short");
    std::fs::create_dir_all(&dir).unwrap();
    let raw = dir.join("short.raw");
    std::fs::write(&raw, vec![7u8; 30_000]).unwrap();
    let model = temp("short-model.ferns");
    // a tiny model of helmet-wide: 2 views of 1280×720
    let msgs = run(&pipeline(&format!(
        "rigrender design=basic viewpoints=0 ! ferntrain location={} stages=1 ferns=2 \
         points=50",
        model.display()
    )));
    assert!(errors(&msgs).is_empty(), "{:?}", errors(&msgs));
    for i in 0..40 {
        let p = pipeline(&format!(
            "filesrc location={} blocksize=1000 ! \
             video/x-raw,format=GRAY8,width=1280,height=1440,framerate=30/1 ! \
             fernregress model={} ! fakesink",
            raw.display(),
            model.display()
        ));
        let bus = p.bus().unwrap();
        let t0 = Instant::now();
        // gst-launch-1.0 1.22 loses such errors 1 run in 5 when they arrive before its main
        // loop runs (its bus sync handler quits a loop that is not running yet; stock
        // `identity error-after=1` does the same); an application that reads its bus sees
        // every one.
        let _ = p.set_state(gst::State::Playing);
        let err = bus
            .timed_pop_filtered(
                gst::ClockTime::from_seconds(20),
                &[gst::MessageType::Error, gst::MessageType::Eos],
            )
            .expect("an error within 20 s");
        let text = match err.view() {
            gst::MessageView::Error(e) => e.error().to_string(),
            _ => panic!("run {i}: EOS instead of an error"),
        };
        assert!(text.contains("too small"), "run {i}: {text}");
        assert_eq!(
            p.set_state(gst::State::Null),
            Ok(gst::StateChangeSuccess::Success),
            "run {i}"
        );
        assert!(t0.elapsed() < Duration::from_secs(10), "run {i}");
    }
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_file(&model).ok();
}
