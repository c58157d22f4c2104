//! `ferncap render`: one stacked multi-view image of a rig, or every frame of a performance
//! as a folder of images (the layout `ferncap eval --frames DIR` reads).

use std::path::{Path, PathBuf};

use clap::Args;
use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::eval::FrameSource;
use ferncap_core::eval::frames::RenderedFrames;
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::Rig;
use glam::{Quat, Vec3};
use rayon::prelude::*;

use super::performance::PerformanceArgs;
use super::{CliResult, args};

#[derive(Args)]
pub struct RenderArgs {
    /// Rig: a .glb/.gltf file, or `default` for the built-in actor (the default; with
    /// --model, the model's).
    #[arg(long)]
    rig: Option<String>,
    /// Camera rig: a preset (mono-front, helmet-narrow, helmet-wide, helmet-oblique,
    /// static-stereo), a camera-rig JSON, or comma-separated OpenCV calibration files
    /// (default: helmet-wide; with --model, the model's).
    #[arg(long)]
    cameras: Option<String>,
    /// Blend weights, `name=value,…` (unnamed weights are 0).
    #[arg(long, default_value = "")]
    weights: String,
    /// Light: a preset (studio, flat, overhead, side-left, side-right, dim) or an .exr/.hdr
    /// probe (default: studio, or the performance's own).
    #[arg(long)]
    light: Option<String>,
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
    /// What real capture adds, `key=value,…` (specular, subsurface, albedo-gain, occluder,
    /// defocus, motion, vignetting, gamma, jpeg, exposure, noise, …; see the README).
    #[arg(long, default_value = "")]
    render_options: String,
    /// Render every frame of a performance (`seed=N`, `depth=N`, `rom`, `holds` or a
    /// performance JSON file) into --out-dir, with the sensor noise `ferncap eval` renders
    /// it with, and its truth states as truth.jsonl there.
    #[arg(long, requires = "out_dir")]
    performance: Option<String>,
    /// The folder for --performance: NNNNNN.png stacked frames (NNNNNN_V.png per view with
    /// --per-view).
    #[arg(long, requires = "performance")]
    out_dir: Option<PathBuf>,
    /// With --performance: one file per view instead of stacked frames.
    #[arg(long)]
    per_view: bool,
    /// With --performance: a model to take the shake ranges and cameras from (as
    /// `ferncap eval` generates performances for it); its rig unless --rig is given.
    #[arg(long, requires = "performance")]
    model: Option<PathBuf>,
    /// With --performance: frames of a generated performance.
    #[arg(long, default_value_t = 830)]
    frames: usize,
}

pub fn run(a: RenderArgs) -> CliResult {
    let settings: RenderSettings = a.render_options.parse()?;
    if let (Some(spec), Some(dir)) = (&a.performance, &a.out_dir) {
        return render_performance(&a, spec, dir, &settings);
    }
    let rig = Rig::load(a.rig.as_deref().unwrap_or("default"))?;
    let cams = CameraRig::load(
        a.cameras.as_deref().unwrap_or("helmet-wide"),
        rig.face_center(),
    )?;
    let weights = rig.parse_weights(&a.weights)?;
    let mut light = Lighting::load(a.light.as_deref().unwrap_or("studio"))?;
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
        &rig, &mesh, &head, &cams, &light, &settings, a.seed, &mut out,
    );
    image::save_buffer(&a.out, &out, w, h * cams.len() as u32, image::ColorType::L8)
        .map_err(|e| format!("{}: {e}", a.out.display()))?;
    outln!(
        "wrote {} ({} views of {}×{})",
        a.out.display(),
        cams.len(),
        w,
        h
    );
    Ok(())
}

/// `--performance … --out-dir DIR`: every frame as PNG, and the truth beside them.
fn render_performance(
    a: &RenderArgs,
    spec: &str,
    dir: &Path,
    settings: &RenderSettings,
) -> CliResult {
    let source = PerformanceArgs {
        rig: a.rig.clone(),
        cameras: a.cameras.clone(),
        model: a.model.clone(),
        frames: a.frames,
        ..PerformanceArgs::defaults()
    };
    let (rig, cams, perf) = source.load(spec)?;
    let mut light = Lighting::load(a.light.as_deref().unwrap_or(&perf.light))?;
    light.rotation = Quat::from_rotation_y(a.light_rotation.to_radians());
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    perf.save_truth(&dir.join("truth.jsonl"))?;
    let lights = [light];
    let mut frames = RenderedFrames::new(&rig, &perf, &cams, &lights, settings)?;
    let (w, h) = cams.view_size();
    let views = cams.len();
    let frame_len = (w * h) as usize * views;
    let batch = 16;
    let mut buf = vec![0u8; frame_len * batch];
    let pb = super::train::bar(perf.len() as u64, "render");
    for start in (0..perf.len()).step_by(batch) {
        let n = batch.min(perf.len() - start);
        frames.fill(start, frame_len, &mut buf[..n * frame_len])?;
        buf[..n * frame_len]
            .par_chunks(frame_len)
            .enumerate()
            .try_for_each(|(k, f)| -> Result<(), String> {
                let i = start + k;
                let save = |name: String, data: &[u8], height: u32| {
                    let p = dir.join(name);
                    image::save_buffer(&p, data, w, height, image::ColorType::L8)
                        .map_err(|e| format!("{}: {e}", p.display()))
                };
                if a.per_view {
                    for (v, view) in f.chunks(frame_len / views).enumerate() {
                        save(format!("{i:06}_{v}.png"), view, h)?;
                    }
                    Ok(())
                } else {
                    save(format!("{i:06}.png"), f, h * views as u32)
                }
            })?;
        pb.set_position((start + n) as u64);
    }
    pb.finish();
    outln!(
        "wrote {} frames of {} ({} views of {}×{}{}) and truth.jsonl to {}",
        perf.len(),
        perf.name,
        views,
        w,
        h,
        if settings.to_string().is_empty() {
            String::new()
        } else {
            format!("; render options {settings}")
        },
        dir.display()
    );
    Ok(())
}
