//! The director's preview (`faceoverlay`): ms per stereo 1280×720 frame, on this machine's
//! cores (the element runs on them too). Target: 3 ms or less in the default configuration.
//! Uses ict-generic when the shared assets are present, else the built-in actor (and says so).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ferncap_core::camera::CameraRig;
use ferncap_core::preview::{Draw, Hud, PixelOrder, Preview, PreviewSettings};
use ferncap_core::rig::Rig;
use ferncap_core::state::FaceState;

fn load_rig() -> Rig {
    match ferncap_core::assets::find("ict-generic.glb") {
        Some(p) => Rig::load(p.to_str().unwrap()).expect("ict-generic.glb"),
        None => {
            eprintln!("ict-generic.glb not found: benchmarking the built-in default actor instead");
            Rig::default_actor()
        }
    }
}

fn benches(c: &mut Criterion) {
    let rig = load_rig();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let (w, h) = (1280usize, 1440usize);
    let views: Vec<u8> = (0..w * h).map(|i| (i * 7 % 251) as u8).collect();
    let mut out = vec![0u8; 4 * w * h];
    let mut state = FaceState::neutral(rig.blendshape_count());
    for (j, v) in state.weights.iter_mut().enumerate() {
        *v = ((j * 37 % 11) as f32 / 11.0) * 0.5;
    }
    let hud = Hud {
        frame: Some(1234),
        timecode: Some("10:00:00:12".into()),
        confidence: Some(0.8),
        tracking: Some(true),
        fps: Some(59.9),
    };
    let mut g = c.benchmark_group(format!("preview_{}", rig.name()));
    g.sample_size(40);
    let configs = [
        ("landmarks_stereo_720p", Draw::Landmarks, 0),
        ("mesh_stereo_720p", Draw::Mesh, 0),
        ("landmarks_inset240_stereo_720p", Draw::Landmarks, 240),
        ("mesh_inset240_stereo_720p", Draw::Mesh, 240),
        ("shaded_stereo_720p", Draw::Shaded, 0),
    ];
    for (name, draw, inset) in configs {
        let settings = PreviewSettings {
            draw,
            inset_size: inset,
            ..PreviewSettings::default()
        };
        let mut p = Preview::new(rig.clone(), cams.clone(), settings).unwrap();
        g.bench_function(name, |b| {
            b.iter(|| {
                p.draw(
                    &views,
                    w,
                    Some(&state),
                    &hud,
                    PixelOrder::Bgrx,
                    &mut out,
                    4 * w,
                )
                .unwrap();
                black_box(&out);
            })
        });
    }
    g.finish();
}

criterion_group!(preview, benches);
criterion_main!(preview);
