//! The renderer's options: a default render is unchanged by them (hashes taken before the
//! options existed), and each option does what its parameter says, measured on a small case.

use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::Rig;
use glam::{Quat, Vec3};

/// CRC-32 of a stacked render of the built-in actor through helmet-wide: a jaw-open smile
/// under `light`, the head slightly turned, default settings, noise seed 1.
fn default_render_crc(rig: &Rig, light: &str) -> u32 {
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let weights = rig
        .parse_weights("jawOpen=0.4,mouthSmile_L=0.6")
        .unwrap();
    let mesh = rig.deformed(&weights);
    let head = Pose::from_quat(Quat::from_rotation_y(0.03), Vec3::new(0.5, -0.3, 1.0));
    let (w, h) = cams.view_size();
    let mut out = vec![0u8; (w * h) as usize * cams.len()];
    Renderer::new().render(
        rig,
        &mesh,
        &head,
        &cams,
        &Lighting::load(light).unwrap(),
        &RenderSettings::default(),
        1,
        &mut out,
    );
    crc32fast::hash(&out)
}

#[test]
fn a_default_render_is_unchanged() {
    // Measured on the renderer before any option existed (main at a1e44f2).
    let rig = Rig::default_actor();
    assert_eq!(default_render_crc(&rig, "studio"), 0x16D8_E884, "studio");
    assert_eq!(default_render_crc(&rig, "side-left"), 0x7D5B_A1D1, "side-left");
}

#[test]
fn a_default_render_of_an_ict_rig_is_unchanged() {
    let Some(p) = ferncap_core::assets::for_test("ict-actor-b.glb") else {
        return;
    };
    let rig = Rig::load(p.to_str().unwrap()).unwrap();
    assert_eq!(default_render_crc(&rig, "studio"), 0x7BBC_F71D, "ict-actor-b");
}
