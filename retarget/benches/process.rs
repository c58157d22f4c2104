//! Cost per frame of a retargeting plugin call through the C ABI: the example ICT → ARKit-52
//! plugin, 53 source weights in, 52 values out (checked count and finiteness included); and,
//! for scale, what the `retarget` element does per buffer around it (parse the state line,
//! retarget, write the line).
//!
//! `cargo build --release -p ferncap-retarget-arkit && cargo bench -p ferncap-retarget`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ferncap_core::state::StateRecord;
use ferncap_retarget::host::{Plugin, built_library};

/// ICT-FaceKit's 53 blendshape names (the shared ICT rigs).
const ICT_53: [&str; 53] = [
    "browDown_L",
    "browDown_R",
    "browInnerUp_L",
    "browInnerUp_R",
    "browOuterUp_L",
    "browOuterUp_R",
    "cheekPuff_L",
    "cheekPuff_R",
    "cheekSquint_L",
    "cheekSquint_R",
    "eyeBlink_L",
    "eyeBlink_R",
    "eyeLookDown_L",
    "eyeLookDown_R",
    "eyeLookIn_L",
    "eyeLookIn_R",
    "eyeLookOut_L",
    "eyeLookOut_R",
    "eyeLookUp_L",
    "eyeLookUp_R",
    "eyeSquint_L",
    "eyeSquint_R",
    "eyeWide_L",
    "eyeWide_R",
    "jawForward",
    "jawLeft",
    "jawOpen",
    "jawRight",
    "mouthClose",
    "mouthDimple_L",
    "mouthDimple_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthFunnel",
    "mouthLeft",
    "mouthLowerDown_L",
    "mouthLowerDown_R",
    "mouthPress_L",
    "mouthPress_R",
    "mouthPucker",
    "mouthRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthStretch_L",
    "mouthStretch_R",
    "mouthUpperUp_L",
    "mouthUpperUp_R",
    "noseSneer_L",
    "noseSneer_R",
];

fn bench(c: &mut Criterion) {
    let Some(path) = built_library("ferncap_retarget_arkit") else {
        eprintln!(
            "skipped: libferncap_retarget_arkit.so is not built; run `cargo build --release -p ferncap-retarget-arkit` first"
        );
        return;
    };
    let plugin = match Plugin::load(&path) {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let names: Vec<String> = ICT_53.iter().map(|s| s.to_string()).collect();
    let mut inst = match plugin.instantiate("blink-gain=1.1", &names) {
        Ok(i) => i,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(inst.targets().len(), 52);
    let weights: Vec<f32> = (0..53).map(|i| (i as f32 * 0.37).fract()).collect();
    let pose = [0.0, 0.01, 0.0, 0.99995, 0.3, -1.2, 0.8];
    c.bench_function("retarget 53 -> 52 (arkit-52 plugin, C ABI)", |b| {
        b.iter(|| {
            let out = inst
                .process(black_box(&weights), black_box(&pose))
                .map(|o| o[17]);
            black_box(out.ok())
        })
    });
    let line = StateRecord {
        frame: 12,
        pts_ns: Some(200_000_000),
        weights: names.iter().cloned().zip(weights.iter().copied()).collect(),
        rotation: [0.0, 0.01, 0.0, 0.99995],
        translation_mm: [0.3, -1.2, 0.8],
        confidence: 0.93,
        tracking: true,
        timecode: None,
    }
    .to_line();
    c.bench_function("state line parse + write alone (53 weights)", |b| {
        b.iter(|| match StateRecord::from_line(black_box(&line)) {
            Ok(rec) => black_box(rec.to_line()).len(),
            Err(_) => 0,
        })
    });
    let mut w = Vec::with_capacity(53);
    c.bench_function(
        "retarget element work per buffer (parse, 53 -> 52, write)",
        |b| {
            b.iter(|| {
                let Ok(mut rec) = StateRecord::from_line(black_box(&line)) else {
                    return 0;
                };
                w.clear();
                w.extend(rec.weights.iter().map(|(_, v)| *v));
                let mut pose = [0.0; 7];
                pose[..4].copy_from_slice(&rec.rotation);
                pose[4..].copy_from_slice(&rec.translation_mm);
                if inst.process(&w, &pose).is_err() {
                    return 0;
                }
                let (t, v) = inst.output();
                rec.weights = t.iter().cloned().zip(v.iter().copied()).collect();
                black_box(rec.to_line()).len()
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
