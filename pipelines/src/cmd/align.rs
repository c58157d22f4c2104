//! `ferncap align`: the actor's head placement in the camera rig, from frames of a neutral
//! face; writes the camera rig with the corrected nominal placement ([`ferncap_core::align`]).
//!
//! `ferncap align performance` writes a test performance with the head held at a fixed
//! offset, expressed in any camera rig aligned from the nominal one, so that `ferncap eval`
//! can measure tracking on an offset head before and after alignment.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Subcommand};
use ferncap_core::align::{AlignSettings, align, range_fraction, rig_offset};
use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::dataset::design::{Design, DesignKind};
use ferncap_core::dataset::performance::{Performance, PerformanceFrame, PerformanceSpec};
use ferncap_core::regress::model_file;
use ferncap_core::render::Lighting;
use ferncap_core::rig::Rig;
use glam::{EulerRot, Quat, Vec3};
use gst::prelude::*;

use super::CliResult;

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct AlignArgs {
    #[command(subcommand)]
    command: Option<AlignCommand>,
    /// Rig: a .glb/.gltf file, or `default` for the built-in actor.
    #[arg(long, default_value = "default")]
    rig: String,
    /// Camera rig the frames were taken with: a preset, a camera-rig JSON, or comma-separated
    /// OpenCV calibrations.
    #[arg(long, required = true)]
    cameras: Option<String>,
    /// A few seconds of the actor's neutral face: a video file GStreamer can decode (a
    /// recorded take.mkv of stacked frames), a folder of stacked PNG frames, or one PNG.
    #[arg(long, required = true)]
    frames: Option<PathBuf>,
    /// Light the renders are made under: a preset or an .exr/.hdr probe (the comparison is
    /// insensitive to exposure and gain, less so to the light's direction).
    #[arg(long, default_value = "studio")]
    light: String,
    /// Where to write the aligned camera rig (JSON).
    #[arg(long, default_value = "aligned.json")]
    out: PathBuf,
    /// Write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Most frames averaged (evenly spaced over the input).
    #[arg(long, default_value_t = AlignSettings::default().max_frames)]
    max_frames: usize,
    /// Finest pyramid level refined (0 = full resolution; coarser is faster).
    #[arg(long, default_value_t = AlignSettings::default().fine_level)]
    fine_level: u32,
    /// Radius of the high-pass (pixels at the compared level) applied before comparing, so
    /// that the light of the renders matters less; 0 compares the images as they are.
    #[arg(long, default_value_t = AlignSettings::default().highpass_px)]
    highpass: u32,
    /// Pyramid level of the coarse search (4: 80×45 pixels for a 1280×720 view).
    #[arg(long, default_value_t = AlignSettings::default().coarse_level)]
    coarse_level: u32,
    /// Known true pose, for synthetic checks: rotation (XYZ Euler, degrees) and translation
    /// (mm), `rx,ry,rz,tx,ty,tz`, as `ferncap render --rotation-deg … --translation-mm …`.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    truth: Option<Vec<f32>>,
    /// Also refine the cameras from the frames, for a helmet whose cameras have moved since
    /// calibration (a knock): every camera but the first turned about its own centre, every
    /// focal length scaled. The aligned rig written has the refined cameras. The calibrated
    /// cameras are aligned too, and their residual printed beside the refined one.
    #[arg(long)]
    refine_cameras: bool,
}

#[derive(Subcommand)]
enum AlignCommand {
    /// Write a test performance with the head at a fixed offset from the nominal placement,
    /// in the frame of a model's camera rig (nominal or aligned).
    Performance(PerformanceArgs),
}

#[derive(Args)]
struct PerformanceArgs {
    /// The model the performance is for: its camera rig is the frame of the states, its shake
    /// ranges the range of the motion.
    #[arg(long)]
    model: PathBuf,
    /// `seed=N` (camera shake) or `depth=N` (depth motion), as for `ferncap eval`.
    #[arg(long, default_value = "seed=1")]
    performance: String,
    /// The head's offset from the nominal placement, `rx,ry,rz,tx,ty,tz` (XYZ Euler degrees,
    /// mm), in the nominal camera rig.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    offset: Vec<f32>,
    /// The nominal camera rig the offset is given in (default: the model's own); the model's
    /// rig must be this rig aligned (`ferncap align`), or the same.
    #[arg(long)]
    nominal: Option<String>,
    /// Frames.
    #[arg(long, default_value_t = 830)]
    frames: usize,
    /// Output performance file (JSON), for `ferncap eval --performance`.
    #[arg(long)]
    out: PathBuf,
}

/// `rx,ry,rz,tx,ty,tz` (degrees, mm) as a pose.
fn pose_from(v: &[f32]) -> Result<Pose, String> {
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!(
            "a pose is six finite numbers rx,ry,rz,tx,ty,tz, not {v:?}"
        ));
    }
    let q = Quat::from_euler(
        EulerRot::XYZ,
        v[0].to_radians(),
        v[1].to_radians(),
        v[2].to_radians(),
    );
    Ok(Pose::from_quat(q, Vec3::new(v[3], v[4], v[5])))
}

/// Reads one stacked GRAY8 PNG (any colour type is converted to luma).
fn read_png(path: &Path, w: u32, h: u32) -> Result<Vec<u8>, String> {
    let img = image::open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .into_luma8();
    if img.dimensions() != (w, h) {
        return Err(format!(
            "{}: is {}×{}; the camera rig's stacked frame is {w}×{h}",
            path.display(),
            img.width(),
            img.height()
        ));
    }
    Ok(img.into_raw())
}

/// Decodes a video file to stacked GRAY8 frames with GStreamer.
fn read_video(path: &Path, w: u32, h: u32, max: usize) -> Result<Vec<Vec<u8>>, String> {
    gst::init().map_err(|e| e.to_string())?;
    let launch = "filesrc name=src ! decodebin ! videoconvert ! video/x-raw,format=GRAY8 \
                  ! appsink name=sink sync=false max-buffers=8";
    let pipeline = gst::parse::launch(launch)
        .map_err(|e| format!("cannot build a decoder: {e}"))?
        .downcast::<gst::Pipeline>()
        .map_err(|_| "not a pipeline".to_string())?;
    let src = pipeline.by_name("src").ok_or("no filesrc")?;
    src.set_property("location", path.display().to_string());
    let sink = pipeline
        .by_name("sink")
        .and_then(|e| e.downcast::<gst_app::AppSink>().ok())
        .ok_or("no appsink")?;
    pipeline
        .set_state(gst::State::Playing)
        .map_err(|_| format!("{}: cannot be played", path.display()))?;
    let mut frames = Vec::new();
    let result = loop {
        match sink.try_pull_sample(gst::ClockTime::from_seconds(10)) {
            Some(s) => {
                let Some(buf) = s.buffer() else { continue };
                let size = s.caps().and_then(|c| c.structure(0)).and_then(|st| {
                    Some((st.get::<i32>("width").ok()?, st.get::<i32>("height").ok()?))
                });
                if size != Some((w as i32, h as i32)) {
                    break Err(format!(
                        "{}: frames are {:?}; the camera rig's stacked frame is {w}×{h}",
                        path.display(),
                        size
                    ));
                }
                let map = buf.map_readable().map_err(|e| e.to_string())?;
                let stride = map.len() / h as usize;
                if stride < w as usize {
                    break Err(format!(
                        "{}: a frame of {} bytes is too small",
                        path.display(),
                        map.len()
                    ));
                }
                let mut f = Vec::with_capacity((w * h) as usize);
                for r in 0..h as usize {
                    f.extend_from_slice(&map[r * stride..r * stride + w as usize]);
                }
                frames.push(f);
                if frames.len() >= max * 8 {
                    break Ok(());
                }
            }
            None => {
                let bus = pipeline.bus().ok_or("no bus")?;
                if let Some(m) = bus.pop_filtered(&[gst::MessageType::Error])
                    && let gst::MessageView::Error(e) = m.view()
                {
                    break Err(format!("{}: {}", path.display(), e.error()));
                }
                break Ok(());
            }
        }
    };
    let _ = pipeline.set_state(gst::State::Null);
    result.map(|()| frames)
}

/// The frames of `path`: a folder of PNGs, one PNG, or a video file.
fn read_frames(path: &Path, w: u32, h: u32, max: usize) -> Result<Vec<Vec<u8>>, String> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| format!("{}: {e}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(format!("{}: no .png frames in the folder", path.display()));
        }
        return files.iter().map(|f| read_png(f, w, h)).collect();
    }
    if !path.exists() {
        return Err(format!("{}: no such file or folder", path.display()));
    }
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return Ok(vec![read_png(path, w, h)?]);
    }
    read_video(path, w, h, max)
}

/// Per-view figures as `a / b`, with `digits` decimals.
fn per_view(v: &[f32], digits: usize) -> String {
    v.iter()
        .map(|x| format!("{x:.digits$}"))
        .collect::<Vec<_>>()
        .join(" / ")
}

pub fn run(a: AlignArgs) -> CliResult {
    if let Some(AlignCommand::Performance(p)) = a.command {
        return performance(p);
    }
    let (Some(cameras), Some(frames_path)) = (a.cameras.as_deref(), a.frames.as_deref()) else {
        return Err("--cameras and --frames are required".into());
    };
    let rig = Rig::load(&a.rig)?;
    let cams = CameraRig::load(cameras, rig.face_center())?;
    let light = Lighting::load(&a.light)?;
    let (w, h) = cams.view_size();
    let settings = AlignSettings {
        max_frames: a.max_frames,
        fine_level: a.fine_level,
        coarse_level: a.coarse_level,
        highpass_px: a.highpass,
        refine_cameras: a.refine_cameras,
        ..AlignSettings::default()
    };
    let t0 = Instant::now();
    let frames = read_frames(frames_path, w, h * cams.len() as u32, a.max_frames)?;
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    let rep = align(&rig, &cams, &refs, &light, &settings, &Pose::IDENTITY)?;
    // with --refine-cameras, the calibrated cameras' own fit, so the operator sees how much
    // the refinement explains
    let calibrated = if a.refine_cameras {
        let s = AlignSettings {
            refine_cameras: false,
            ..settings.clone()
        };
        Some(align(&rig, &cams, &refs, &light, &s, &Pose::IDENTITY)?)
    } else {
        None
    };
    let seconds = t0.elapsed().as_secs_f64();
    let pose = rep.pose();
    let aligned = rep.refined_rig(&cams);
    std::fs::write(&a.out, aligned.to_json()).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let shake = Design::new(DesignKind::Basic).shake();
    let range = range_fraction(&pose, &shake, cams.depth_axis());
    let r = rep.rotation_deg;
    let t = rep.translation_mm;
    outln!(
        "head pose in {}: rotation {:.2}°, {:.2}°, {:.2}° (XYZ; {:.2}° in all), translation {:.2}, {:.2}, {:.2} mm ({:.2} mm)",
        cams.name,
        r[0],
        r[1],
        r[2],
        rep.angle_deg,
        t[0],
        t[1],
        t[2],
        Vec3::from_array(t).length()
    );
    outln!(
        "  {:.1}× the default trained range (1 = its edge); residual {} DN RMS, NCC {} ({} frames, {} renders, {:.1} s)",
        range,
        per_view(&rep.residual_dn, 2),
        per_view(&rep.ncc, 4),
        rep.frames,
        rep.renders,
        seconds
    );
    for k in &rep.camera_corrections {
        outln!(
            "  camera {:?}: turned {:.3}° ({:.3}, {:.3}, {:.3} degrees about its x right, y down, z forward), focal length ×{:.4}",
            k.name,
            k.angle_deg,
            k.turn_deg[0],
            k.turn_deg[1],
            k.turn_deg[2],
            k.focal_scale
        );
    }
    if let Some(c) = &calibrated {
        let worst = |r: &[f32]| r.iter().copied().fold(0f32, f32::max);
        outln!(
            "  the calibrated cameras fit these frames with residual {} DN RMS, NCC {}: refining lowered the worst view's residual {:.1}×",
            per_view(&c.residual_dn, 2),
            per_view(&c.ncc, 4),
            worst(&c.residual_dn) / worst(&rep.residual_dn).max(1e-6)
        );
    }
    outln!(
        "wrote {}: train on it (ferncap train --cameras {}) to centre the trained range on this placement",
        a.out.display(),
        a.out.display()
    );
    let mut report = serde_json::to_value(&rep)?;
    report["seconds"] = serde_json::json!(seconds);
    report["range_fraction"] = serde_json::json!(range);
    report["cameras"] = serde_json::json!(cameras);
    report["out"] = serde_json::json!(a.out.display().to_string());
    if let Some(c) = &calibrated {
        report["calibrated_residual_dn"] = serde_json::json!(c.residual_dn);
        report["calibrated_ncc"] = serde_json::json!(c.ncc);
    }
    if let Some(tv) = &a.truth {
        let truth = pose_from(tv)?;
        let dr = Quat::from_mat3(&pose.rotation)
            .angle_between(Quat::from_mat3(&truth.rotation))
            .to_degrees();
        let dt = (pose.translation - truth.translation).length();
        // the mean displacement of the sample region between the two poses
        let region = rig.sample_region();
        let dv = region
            .iter()
            .map(|&v| {
                let x = rig.neutral()[v as usize];
                (pose.apply(x) - truth.apply(x)).length()
            })
            .sum::<f32>()
            / region.len().max(1) as f32;
        outln!(
            "  against the truth: rotation error {dr:.3}°, translation error {dt:.3} mm, mean sample-region offset {dv:.3} mm"
        );
        report["truth_rotation_error_deg"] = serde_json::json!(dr);
        report["truth_translation_error_mm"] = serde_json::json!(dt);
        report["truth_vertex_error_mm"] = serde_json::json!(dv);
    }
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}

/// `ferncap align performance`: the head held at `offset` (in the nominal rig) on top of a
/// generated motion, in the frame of the model's camera rig.
fn performance(a: PerformanceArgs) -> CliResult {
    let model = model_file::load(&a.model)?;
    let offset = pose_from(&a.offset)?;
    let rig = Rig::load(&model.rig_source).map_err(|e| {
        format!(
            "{e} (the rig the model {} was trained on)",
            a.model.display()
        )
    })?;
    let nominal = match &a.nominal {
        Some(n) => CameraRig::load(n, rig.face_center())?,
        None => model.cameras.clone(),
    };
    let correction = rig_offset(&nominal, &model.cameras)?;
    // head → model rig: correction⁻¹ ∘ offset ∘ motion
    let to_model = correction.inverse().compose(&offset);
    // The motion is generated along the nominal rig's depth axis, so that the same performance
    // written for a nominal and an aligned model is the same physical motion.
    let spec = PerformanceSpec::parse(&a.performance).ok_or_else(|| {
        format!(
            "--performance {:?}: expected seed=N or depth=N",
            a.performance
        )
    })?;
    let spec = PerformanceSpec {
        frames: a.frames,
        ..spec
    };
    let mut design = Design::new(DesignKind::Basic);
    design.rotation_deg = model.shake.rotation_deg;
    design.lateral_mm = model.shake.lateral_mm;
    design.depth_mm = model.shake.depth_mm;
    let mut perf = Performance::generate(&spec, &model.blendshapes, &design, nominal.depth_axis());
    for f in &mut perf.frames {
        let motion = Pose::from_quat(
            Quat::from_array(f.rotation).normalize(),
            Vec3::from_array(f.translation_mm),
        );
        let p = to_model.compose(&motion);
        *f = PerformanceFrame {
            weights: std::mem::take(&mut f.weights),
            rotation: Quat::from_mat3(&p.rotation).normalize().to_array(),
            translation_mm: p.translation.to_array(),
        };
    }
    perf.name = format!(
        "{} offset {}",
        perf.name,
        a.offset
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(",")
    );
    std::fs::write(&a.out, perf.to_json()).map_err(|e| format!("{}: {e}", a.out.display()))?;
    outln!(
        "wrote {} ({} frames, {}; head offset {:.2}° and {:.2} mm from the model's nominal placement)",
        a.out.display(),
        perf.len(),
        perf.name,
        Quat::from_mat3(&to_model.rotation)
            .angle_between(Quat::IDENTITY)
            .to_degrees(),
        to_model.translation.length()
    );
    Ok(())
}
