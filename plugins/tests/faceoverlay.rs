//! faceoverlay: landmarks drawn where the camera model projects the rendered truth's, the rest
//! of the view passed through, and the output negotiated with the formats sinks take.

use std::sync::{Arc, Mutex, Once};

use ferncap_core::camera::CameraRig;
use ferncap_core::preview::LANDMARK_RGB;
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use gst::prelude::*;

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

const WEIGHTS: &str = "jawOpen=0.5,mouthSmile_L=0.4";

/// A one-state take holding the truth of the rendered frame (PTS 0), in a file of its own:
/// the tests run in parallel, and a file shared between runs was rewritten while another
/// run's takesrc read it.
fn truth_take() -> (std::path::PathBuf, FaceState) {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let rig = Rig::default_actor();
    let weights = rig.parse_weights(WEIGHTS).unwrap();
    let state = FaceState {
        weights,
        ..FaceState::neutral(rig.blendshape_count())
    };
    let rec = StateRecord::new(0, Some(0), &rig.blendshape_names(), &state, 1.0, true);
    let path =
        std::env::temp_dir().join(format!("ferncap-overlay-{}-{n}.jsonl", std::process::id()));
    std::fs::write(&path, rec.to_line()).unwrap();
    (path, state)
}

/// Runs the overlay on one rendered frame; returns (truth frame, overlay frame, format).
fn run(caps_after: &str) -> Result<(Vec<u8>, Vec<u8>, String), String> {
    init();
    let (take, _) = truth_take();
    let launch = format!(
        "rigrender weights={WEIGHTS} num-buffers=1 ! tee name=v \
         v. ! queue ! ov.video v. ! queue ! fakesink name=truth \
         takesrc location={} ! ov.state \
         faceoverlay name=ov hud=false inset-size=0 ! {caps_after} ! fakesink name=out",
        take.display()
    );
    let pipeline = gst::parse::launch(&launch)
        .map_err(|e| e.to_string())?
        .downcast::<gst::Pipeline>()
        .unwrap();
    let grab = |name: &str| {
        let slot = Arc::new(Mutex::new((Vec::new(), String::new())));
        let s = slot.clone();
        let sink = pipeline.by_name(name).unwrap();
        sink.static_pad("sink")
            .unwrap()
            .add_probe(gst::PadProbeType::BUFFER, move |pad, info| {
                if let Some(b) = info.buffer() {
                    let fmt = pad
                        .current_caps()
                        .and_then(|c| c.structure(0).and_then(|s| s.get::<String>("format").ok()))
                        .unwrap_or_default();
                    *s.lock().unwrap() = (b.map_readable().unwrap().to_vec(), fmt);
                }
                gst::PadProbeReturn::Ok
            });
        slot
    };
    let truth = grab("truth");
    let out = grab("out");
    pipeline
        .set_state(gst::State::Playing)
        .map_err(|e| e.to_string())?;
    let bus = pipeline.bus().unwrap();
    let res = match bus.timed_pop_filtered(
        gst::ClockTime::from_seconds(30),
        &[gst::MessageType::Eos, gst::MessageType::Error],
    ) {
        Some(m) => match m.view() {
            gst::MessageView::Error(e) => Err(format!("{} ({:?})", e.error(), e.debug())),
            _ => Ok(()),
        },
        None => Err("timed out".into()),
    };
    let _ = pipeline.set_state(gst::State::Null);
    let _ = std::fs::remove_file(&take);
    res?;
    let (t, _) = truth.lock().unwrap().clone();
    let (o, f) = out.lock().unwrap().clone();
    Ok((t, o, f))
}

#[test]
fn landmarks_are_drawn_on_the_rendered_face_where_the_camera_projects_them() {
    let (truth, out, format) = run("video/x-raw,format=RGBx").unwrap();
    assert_eq!(format, "RGBx");
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let (w, h) = cams.view_size();
    let (w, h) = (w as usize, h as usize);
    assert_eq!(out.len(), 4 * w * h * 2);
    let (path, state) = truth_take();
    let _ = std::fs::remove_file(path);
    let mesh = rig.deformed(&state.weights);
    let mut on_face = 0;
    let mut total = 0;
    for (c, cam) in cams.cameras.iter().enumerate() {
        for &v in rig.landmarks().unwrap() {
            // Core's camera model (distortion included) on the truth's deformed vertex.
            let p = cam.project(mesh.positions[v as usize]).unwrap();
            let (x, y) = (p.x.round() as usize, p.y.round() as usize + c * h);
            let o = 4 * (y * w + x);
            assert_eq!(out[o..o + 3], LANDMARK_RGB, "view {c} landmark at {p}");
            total += 1;
            // The rendered truth there is the face, not the background.
            if truth[y * w + x] > 70 {
                on_face += 1;
            }
        }
    }
    assert!(
        on_face * 10 >= total * 9,
        "{on_face} of {total} landmarks on the face"
    );
    // Away from the drawing, the overlay is the camera image in grey.
    let (x, y) = (5, h * 2 - 5);
    let g = truth[y * w + x];
    assert_eq!(out[4 * (y * w + x)..4 * (y * w + x) + 4], [g, g, g, 255]);
}

#[test]
fn the_output_negotiates_with_common_sinks() {
    for (caps, want) in [
        ("video/x-raw,format=BGRx", "BGRx"),
        ("video/x-raw,format=RGBA", "RGBA"),
        ("video/x-raw", "BGRx"),
        ("videoconvert ! video/x-raw,format=I420", "I420"),
        ("videoconvert ! video/x-raw,format=RGB", "RGB"),
    ] {
        let (_, out, format) = run(caps).unwrap_or_else(|e| panic!("{caps}: {e}"));
        assert_eq!(format, want, "{caps}");
        assert!(!out.is_empty());
    }
    // A sink that takes nothing faceoverlay makes, without videoconvert, is a clear error.
    let err = run("video/x-raw,format=I420").unwrap_err();
    assert!(
        err.contains("videoconvert") || err.contains("can't handle caps"),
        "{err}"
    );
}
