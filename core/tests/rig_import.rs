//! glTF import on the real ICT rigs, the default actor, and bad input.

use ferncap_core::assets;
use ferncap_core::rig::{Rig, SampleRegionSource};

fn check_ict(name: &str) {
    let Some(path) = assets::for_test(name) else {
        return;
    };
    let rig = Rig::load(path.to_str().unwrap()).unwrap();
    assert_eq!(rig.blendshape_count(), 53, "{name}");
    assert_eq!(rig.vertex_count(), 28219);
    assert_eq!(rig.triangle_count(), 50996);
    assert_eq!(rig.primitives().len(), 6);
    assert_eq!(rig.sample_region_source(), SampleRegionSource::Narrow);
    assert!(rig.sample_region().len() > 6000 && rig.sample_region().len() < 8000);
    let names = rig.blendshape_names();
    for n in [
        "jawOpen",
        "eyeBlink_L",
        "mouthSmile_R",
        "browInnerUp_L",
        "noseSneer_R",
    ] {
        assert!(names.iter().any(|x| x == n), "{name} lacks {n}");
    }
    let lm = rig.landmarks().expect("landmarks68");
    assert_eq!(lm.len(), 68);
    // mm: the head is about 250 mm wide
    let (lo, hi) = rig.bounds();
    assert!(
        (hi.x - lo.x) > 200.0 && (hi.x - lo.x) < 320.0,
        "width {}",
        hi.x - lo.x
    );
    // jawOpen = 1 moves the chin (landmark 8) about 40 mm, down and back
    let j = rig.blendshape_index("jawOpen").unwrap();
    let mut w = vec![0.0; 53];
    w[j] = 1.0;
    let open = rig.deformed(&w);
    let chin = lm[8] as usize;
    let d = open.positions[chin] - rig.neutral()[chin];
    assert!(d.length() > 28.0 && d.length() < 55.0, "chin moved {d:?}");
    assert!(d.y < -20.0, "chin should move down: {d:?}");
    assert!(d.z < 0.0, "chin should move back: {d:?}");
    // textures came through
    let skin = &rig.materials()[0];
    assert!(skin.texture.is_some());
    assert!(
        rig.materials()
            .iter()
            .any(|m| matches!(m.alpha_mode, ferncap_core::rig::AlphaMode::Mask { .. }))
    );
}

#[test]
fn imports_ict_generic() {
    check_ict("ict-generic.glb");
}

#[test]
fn imports_ict_actor_b() {
    check_ict("ict-actor-b.glb");
}

#[test]
fn truncated_and_corrupt_files_are_errors() {
    let Some(path) = assets::for_test("ict-generic.glb") else {
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    let dir = std::env::temp_dir().join(format!("ferncap-import-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (label, data) in [
        ("truncated", bytes[..bytes.len() / 2].to_vec()),
        ("header only", bytes[..20].to_vec()),
        ("garbage", vec![0x55u8; 4096]),
        ("empty", vec![]),
    ] {
        let p = dir.join(format!("{}.glb", label.replace(' ', "_")));
        std::fs::write(&p, &data).unwrap();
        let e = Rig::load(p.to_str().unwrap()).expect_err(label);
        assert!(!e.to_string().is_empty());
    }
    let mut corrupt = bytes.clone();
    // flip bytes inside the JSON chunk
    for b in &mut corrupt[40..200] {
        *b ^= 0x5a;
    }
    let p = dir.join("corrupt.glb");
    std::fs::write(&p, &corrupt).unwrap();
    assert!(Rig::load(p.to_str().unwrap()).is_err());
    assert!(Rig::load("/nonexistent/rig.glb").is_err());
}
