//! `ferncap render`: one stacked multi-view image of a rig.

use std::path::PathBuf;

use clap::Args;
use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::Rig;
use glam::{Quat, Vec3};

use super::{CliResult, args};

#[derive(Args)]
pub struct RenderArgs {
    /// Rig: a .glb/.gltf file, or `default` for the built-in actor.
    #[arg(long, default_value = "default")]
    rig: String,
    /// Camera rig: a preset (mono-front, helmet-narrow, helmet-wide, helmet-oblique,
    /// static-stereo), a camera-rig JSON, or comma-separated OpenCV calibration files.
    #[arg(long, default_value = "helmet-wide")]
    cameras: String,
    /// Blend weights, `name=value,…` (unnamed weights are 0).
    #[arg(long, default_value = "")]
    weights: String,
    /// Light: a preset (studio, flat, overhead, side-left, side-right, dim) or an .exr/.hdr probe.
    #[arg(long, default_value = "studio")]
    light: String,
    /// Rotation of the light about the vertical axis, degrees (-360 to 360).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true,
          value_parser = args::number(-360.0, 360.0))]
    light_rotation: f32,
    /// Head rotation in the rig, degrees about x, y, z (each -180 to 180), e.g. -3,0,0.
    #[arg(long, value_name = "X,Y,Z", default_value = "0,0,0", allow_hyphen_values = true,
          value_parser = args::triple(-180.0, 180.0))]
    rotation_deg: [f32; 3],
    /// Head translation in the rig, mm along x, y, z (each -1000 to 1000), e.g. 0,-2.5,4.
    #[arg(long, value_name = "X,Y,Z", default_value = "0,0,0", allow_hyphen_values = true,
          value_parser = args::triple(-1000.0, 1000.0))]
    translation_mm: [f32; 3],
    /// Sensor noise seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output PNG (views stacked top to bottom).
    #[arg(long, default_value = "views.png")]
    out: PathBuf,
}

pub fn run(a: RenderArgs) -> CliResult {
    let rig = Rig::load(&a.rig)?;
    let cams = CameraRig::load(&a.cameras, rig.face_center())?;
    let weights = rig.parse_weights(&a.weights)?;
    let mut light = Lighting::load(&a.light)?;
    light.rotation = Quat::from_rotation_y(a.light_rotation.to_radians());
    if a.rotation_deg.len() != 3 || a.translation_mm.len() != 3 {
        return Err("--rotation-deg and --translation-mm take three comma-separated values".into());
    }
    let r = &a.rotation_deg;
    let q = Quat::from_euler(
        glam::EulerRot::XYZ,
        r[0].to_radians(),
        r[1].to_radians(),
        r[2].to_radians(),
    );
    let head = Pose::from_quat(
        q,
        Vec3::new(
            a.translation_mm[0],
            a.translation_mm[1],
            a.translation_mm[2],
        ),
    );
    let mesh = rig.deformed(&weights);
    let (w, h) = cams.view_size();
    let mut out = vec![0u8; (w * h) as usize * cams.len()];
    let mut renderer = Renderer::new();
    renderer.render(
        &rig,
        &mesh,
        &head,
        &cams,
        &light,
        &RenderSettings::default(),
        a.seed,
        &mut out,
    );
    image::save_buffer(&a.out, &out, w, h * cams.len() as u32, image::ColorType::L8)
        .map_err(|e| format!("{}: {e}", a.out.display()))?;
    println!(
        "wrote {} ({} views of {}×{})",
        a.out.display(),
        cams.len(),
        w,
        h
    );
    Ok(())
}
