//! The robustness suite: a model's accuracy on test renders perturbed the way real capture
//! differs from the renderer it was trained on, each against the clean figure.
//!
//! Every perturbation renders the same test performance as the clean run, through the
//! same scoring ([`crate::eval::evaluate_frames`]), and changes one thing:
//! - the skin: a specular lobe of varying roughness, subsurface-like softening, albedo gain
//!   (a tint, in grey) and contrast (makeup, sweat) ([`crate::render::options`]);
//! - the light: every light probe the training did not use (`lightprobes` in the shared
//!   assets, else the built-in presets), and a moving light (the environment swinging about
//!   the vertical);
//! - the camera: exposure ±1 stop, another response curve (gamma), vignetting, defocus,
//!   motion blur, sensor noise, JPEG compression;
//! - occlusion: a hand, a boom microphone, hair;
//! - calibration: the true focal lengths 1 % longer than the model's, or one camera rotated
//!   by 0.5° (the model tracks with its own cameras).
//!
//! Each row reports the mean vertex error, the depth error and the weight MAE, each also as
//! a ratio to the clean run's, the spurious weight, the mean confidence and the Spearman
//! correlation between per-frame confidence and per-frame error ([`crate::eval::confidence`]).
//! Calibration rows also report the geometric floor ([`crate::calibration_floor`]): the error
//! of the state that best reprojects the truth through the model's cameras; and the error
//! after the cameras are refined from a second of neutral face seen through the true cameras
//! ([`crate::align`] with `refine_cameras`, as `ferncap align --refine-cameras` does on set),
//! the performance tracked again with the refined, aligned rig.

use std::sync::Arc;

use glam::Quat;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraRig, Pose};
use crate::dataset::performance::Performance;
use crate::eval::{EvalReport, RenderedFrames, evaluate_frames};
use crate::filter::FilterSettings;
use crate::regress::Model;
use crate::render::{
    Albedo, Lighting, MotionBlur, Occluder, OccluderKind, RenderSettings, Specular, ViewRenderer,
    shade_vertices,
};
use crate::rig::Rig;
use crate::track::TrackSettings;
use crate::{Error, Result};

/// What a perturbation changes.
#[derive(Clone, Debug, PartialEq)]
pub enum Change {
    /// Nothing: the clean run.
    None,
    /// These render settings instead of the clean ones.
    Render(RenderSettings),
    /// Another light: a preset or probe file.
    Light(String),
    /// The environment swings about the vertical, `±amplitude` with `period`.
    MovingLight { amplitude_deg: f32, period_s: f32 },
    /// Every camera's true focal lengths are `scale` × the model's.
    Focal { scale: f32 },
    /// Camera `camera` is truly rotated by `deg` about its own vertical (image y) axis.
    CameraRotation { camera: usize, deg: f32 },
}

/// One row of the suite.
#[derive(Clone, Debug, PartialEq)]
pub struct Perturbation {
    /// What is perturbed (`specular`, `jpeg`, …); the clean run is `clean`.
    pub name: String,
    /// Its parameter, for the table (`roughness 0.3`, `quality 80`, …).
    pub parameter: String,
    pub change: Change,
}

fn p(name: &str, parameter: impl Into<String>, change: Change) -> Perturbation {
    Perturbation {
        name: name.into(),
        parameter: parameter.into(),
        change,
    }
}

/// The lights the suite tries besides `trained`: the probes in the shared assets'
/// `lightprobes` folder, else the built-in presets (the flat one excepted).
pub fn unseen_lights(trained: &str) -> Vec<String> {
    let mut probes: Vec<String> = crate::assets::find("lightprobes")
        .and_then(|d| std::fs::read_dir(d).ok())
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "exr" || e == "hdr"))
                .map(|p| p.display().to_string())
                .collect()
        })
        .unwrap_or_default();
    probes.sort();
    if probes.is_empty() {
        probes = crate::render::LIGHT_PRESETS
            .iter()
            .map(|p| p.0.to_string())
            .filter(|n| n != "flat")
            .collect();
    }
    probes.retain(|p| p != trained);
    probes
}

/// The suite's perturbations, the clean run first, for a model trained under `trained`
/// (the light it is tested under when nothing else changes) with render settings `clean`.
pub fn default_suite(trained: &str, clean: &RenderSettings) -> Vec<Perturbation> {
    let r = |f: &dyn Fn(&mut RenderSettings)| {
        let mut s = *clean;
        f(&mut s);
        Change::Render(s)
    };
    let mut v = vec![p("clean", "", Change::None)];
    for rough in [0.3, 0.45, 0.6] {
        v.push(p(
            "specular",
            format!("F0 0.028, roughness {rough}"),
            r(&|s| {
                s.specular = Some(Specular {
                    f0: 0.028,
                    roughness: rough,
                })
            }),
        ));
    }
    for deg in [15.0, 30.0] {
        v.push(p(
            "subsurface",
            format!("{deg}°"),
            r(&|s| s.subsurface_deg = deg),
        ));
    }
    for light in unseen_lights(trained) {
        let name = std::path::Path::new(&light)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or(light.clone());
        v.push(p("light", name, Change::Light(light)));
    }
    v.push(p(
        "moving light",
        "±45° about the vertical, 4 s period",
        Change::MovingLight {
            amplitude_deg: 45.0,
            period_s: 4.0,
        },
    ));
    for (label, f) in [("+1 stop", 2.0), ("−1 stop", 0.5)] {
        v.push(p(
            "exposure",
            label,
            r(&|s| s.sensor.exposure = clean.sensor.exposure * f),
        ));
    }
    for g in [1.8, 2.6] {
        v.push(p("response", format!("γ {g}"), r(&|s| s.gamma = Some(g))));
    }
    for vg in [0.3, 0.5] {
        v.push(p(
            "vignetting",
            format!("corner −{:.0} %", vg * 100.0),
            r(&|s| s.vignetting = vg),
        ));
    }
    for px in [2.0, 4.0] {
        v.push(p(
            "defocus",
            format!("disc radius {px} px"),
            r(&|s| s.defocus_px = px),
        ));
    }
    for len in [6.0, 12.0] {
        v.push(p(
            "motion blur",
            format!("{len} px vertical"),
            r(&|s| {
                s.motion_blur = Some(MotionBlur {
                    length_px: len,
                    angle_deg: 90.0,
                })
            }),
        ));
    }
    for sigma in [4.0, 8.0] {
        v.push(p(
            "noise",
            format!("σ {sigma} DN"),
            r(&|s| s.sensor.noise = sigma),
        ));
    }
    for q in [80u8, 50, 30] {
        v.push(p(
            "jpeg",
            format!("quality {q}"),
            r(&|s| s.jpeg_quality = Some(q)),
        ));
    }
    for (label, gain, contrast) in [
        ("gain 0.8", 0.8, 1.0),
        ("gain 1.25", 1.25, 1.0),
        ("contrast 0.5", 1.0, 0.5),
        ("contrast 1.5", 1.0, 1.5),
    ] {
        v.push(p(
            "albedo",
            label,
            r(&|s| s.albedo = Some(Albedo { gain, contrast })),
        ));
    }
    for kind in [
        OccluderKind::Hand,
        OccluderKind::Microphone,
        OccluderKind::Hair,
    ] {
        v.push(p(
            "occlusion",
            kind.to_string(),
            r(&|s| s.occluder = Some(Occluder { kind, scale: 1.0 })),
        ));
    }
    v.push(p(
        "calibration",
        "focal +1 %",
        Change::Focal { scale: 1.01 },
    ));
    v.push(p(
        "calibration",
        "camera 0 yaw 0.5°",
        Change::CameraRotation {
            camera: 0,
            deg: 0.5,
        },
    ));
    v
}

/// Keeps the perturbations whose name is in `only` (comma separated; the clean run is always
/// kept). `elsewhere` are names the caller runs itself (the H.264 rows, which need
/// GStreamer): valid in `only`, they select nothing here. An unknown name is an error listing
/// every name.
pub fn select(
    suite: Vec<Perturbation>,
    only: &str,
    elsewhere: &[&str],
) -> Result<Vec<Perturbation>> {
    let want: Vec<&str> = only
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if want.is_empty() {
        return Ok(suite);
    }
    let mut names: Vec<&str> = suite.iter().map(|p| p.name.as_str()).collect();
    names.dedup();
    for e in elsewhere {
        if !names.contains(e) {
            names.push(e);
        }
    }
    if let Some(bad) = want.iter().find(|w| !names.contains(w)) {
        return Err(Error::invalid(
            "robustness suite",
            format!("no perturbation {bad:?} (there are: {})", names.join(", ")),
        ));
    }
    Ok(suite
        .into_iter()
        .filter(|p| p.name == "clean" || want.contains(&p.name.as_str()))
        .collect())
}

/// The scene one perturbation renders: cameras, lightings (one, or one per frame), settings.
fn scene(
    change: &Change,
    model_cameras: &CameraRig,
    perf: &Performance,
    light: &Lighting,
    clean: &RenderSettings,
) -> Result<(CameraRig, Vec<Lighting>, RenderSettings)> {
    let mut cams = model_cameras.clone();
    let mut lights = vec![light.clone()];
    let mut settings = *clean;
    match change {
        Change::None => {}
        Change::Render(s) => settings = *s,
        Change::Light(spec) => lights = vec![Lighting::load(spec)?],
        Change::MovingLight {
            amplitude_deg,
            period_s,
        } => {
            lights = (0..perf.len())
                .map(|i| {
                    let t = i as f32 / perf.fps;
                    let a =
                        amplitude_deg.to_radians() * (std::f32::consts::TAU * t / period_s).sin();
                    let mut l = light.clone();
                    l.rotation = Quat::from_rotation_y(a) * light.rotation;
                    l
                })
                .collect();
        }
        Change::Focal { scale } => {
            for c in &mut cams.cameras {
                c.intrinsics.fx *= scale;
                c.intrinsics.fy *= scale;
            }
        }
        Change::CameraRotation { camera, deg } => {
            let c = cams.cameras.get_mut(*camera).ok_or_else(|| {
                Error::invalid(
                    "robustness suite",
                    format!("the camera rig has no camera {camera}"),
                )
            })?;
            // about the camera's own centre: E' = R_y E
            let r = Pose::from_quat(Quat::from_rotation_y(deg.to_radians()), glam::Vec3::ZERO);
            c.pose = r.compose(&c.pose);
        }
    }
    Ok((cams, lights, settings))
}

/// Per view, the fraction of the face's pixels the occluder hides on frame 0.
fn occlusion(
    rig: &Rig,
    perf: &Performance,
    cams: &CameraRig,
    light: &Lighting,
    s: &RenderSettings,
) -> Vec<f32> {
    let st = perf.state(0);
    let mesh = rig.deformed(&st.weights);
    let mut shade = Vec::new();
    shade_vertices(&mesh, glam::Mat3::from_quat(st.rotation), light, &mut shade);
    let mut out = Vec::new();
    cams.cameras
        .iter()
        .map(|cam| {
            let mut v = ViewRenderer::new();
            out.resize((cam.intrinsics.width * cam.intrinsics.height) as usize, 0);
            v.render_lit(
                rig,
                &mesh,
                &st.pose(),
                &shade,
                Some(light),
                cam,
                s,
                1,
                &mut out,
            );
            let (face, hidden) = v.occlusion();
            hidden as f32 / face.max(1) as f32
        })
        .collect()
}

/// One row of the result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SuiteRow {
    pub perturbation: String,
    pub parameter: String,
    /// What was measured of the perturbation itself, where the suite measures it (the
    /// fraction of face pixels an occluder hides, per view, on the first frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured: Option<String>,
    pub mean_mm: f32,
    /// mean / the clean run's mean.
    pub mean_ratio: f32,
    /// Mean vertex error of the streamed states, after the default temporal filter
    /// ([`crate::filter::FilterSettings::default`]): what an animation tool receives, mm.
    #[serde(default)]
    pub streamed_mm: f32,
    /// streamed / the clean run's streamed mean.
    #[serde(default)]
    pub streamed_ratio: f32,
    pub depth_mm: f32,
    pub depth_ratio: f32,
    pub weight_mae: f32,
    pub weight_ratio: f32,
    pub spurious: f32,
    pub confidence: f32,
    /// Spearman ρ of per-frame confidence with per-frame error (−1: confidence knows).
    pub spearman: Option<f32>,
    pub lost_frames: usize,
    /// Frames on which one view was scored over its visible part
    /// ([`crate::eval::EvalReport::occluded_frames`]).
    #[serde(default)]
    pub occluded_frames: usize,
    /// Calibration rows: the error of an ideal geometric tracker, the state that best
    /// reprojects the truth through the model's cameras ([`crate::calibration_floor`]): mean
    /// vertex error and depth error, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor_mm: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor_depth_mm: Option<f32>,
    /// Calibration rows: tracked again with the cameras refined from neutral frames
    /// ([`refined_rig`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refined: Option<Refined>,
    /// The whole evaluation.
    pub report: EvalReport,
}

/// A calibration row tracked again with the cameras [`refined_rig`] found.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Refined {
    pub mean_mm: f32,
    pub depth_mm: f32,
    pub weight_mae: f32,
    pub spurious: f32,
    /// What the refinement found, per camera.
    pub corrections: Vec<crate::align::CameraCorrection>,
}

/// Frames of the neutral face the refinement sees: a second at 30 fps.
pub const REFINE_FRAMES: u64 = 30;

/// The camera rig `ferncap align --refine-cameras` finds from [`REFINE_FRAMES`] frames of the
/// neutral face at its nominal placement, seen through `taken` (the true cameras) under
/// `light` with `settings` (each frame with its own sensor noise), starting from `cams` (the
/// calibration), and what it found per camera. The alignment's finest level compares at about
/// 320 px wide, as `ferncap align`'s defaults do for 1280×720 views.
pub fn refined_rig(
    rig: &Rig,
    cams: &CameraRig,
    taken: &CameraRig,
    light: &Lighting,
    settings: &RenderSettings,
) -> Result<(CameraRig, Vec<crate::align::CameraCorrection>)> {
    let mesh = rig.deformed(&vec![0.0; rig.blendshape_count()]);
    let (w, h) = taken.view_size();
    let mut renderer = crate::render::Renderer::new();
    let frames: Vec<Vec<u8>> = (0..REFINE_FRAMES)
        .map(|seed| {
            let mut f = vec![0u8; (w * h) as usize * taken.len()];
            renderer.render(
                rig,
                &mesh,
                &Pose::IDENTITY,
                taken,
                light,
                settings,
                seed,
                &mut f,
            );
            f
        })
        .collect();
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    // `ferncap align`'s levels compare at about 320 px wide (level 2 of 1280×720); smaller
    // views start lower.
    let fine_level = (w / 320).max(1).ilog2().min(4);
    let s = crate::align::AlignSettings {
        refine_cameras: true,
        fine_level,
        coarse_level: fine_level + 2,
        ..Default::default()
    };
    let rep = crate::align::align(rig, cams, &refs, light, &s, &Pose::IDENTITY)?;
    Ok((rep.refined_rig(cams), rep.camera_corrections))
}

/// Progress of a suite: (row, rows, frame, frames).
pub type Progress<'a> = dyn Fn(usize, usize, usize, usize) + Sync + 'a;

/// Runs every perturbation of `suite` on `perf` (already for the rig's blendshapes) under
/// `light` (the clean light) with `clean` render settings. The first row must be the clean
/// run: ratios are to it.
#[allow(clippy::too_many_arguments)]
pub fn run(
    model: Arc<Model>,
    rig: &Rig,
    perf: &Performance,
    light: &Lighting,
    clean: &RenderSettings,
    suite: &[Perturbation],
    track: TrackSettings,
    filter: FilterSettings,
    progress: &Progress<'_>,
) -> Result<Vec<SuiteRow>> {
    if suite.first().is_none_or(|p| p.change != Change::None) {
        return Err(Error::invalid(
            "robustness suite",
            "the first perturbation must be the clean run",
        ));
    }
    let perf = perf.for_rig(&rig.blendshape_names())?;
    let mut rows: Vec<SuiteRow> = Vec::with_capacity(suite.len());
    for (k, pert) in suite.iter().enumerate() {
        let (cams, lights, settings) = scene(&pert.change, &model.cameras, &perf, light, clean)?;
        let measured = settings.occluder.map(|_| {
            let f = occlusion(rig, &perf, &cams, &lights[0], &settings);
            let parts: Vec<String> = f
                .iter()
                .enumerate()
                .map(|(c, x)| format!("view {c} {:.1} %", 100.0 * x))
                .collect();
            format!("hides {} of the face", parts.join(", "))
        });
        let n = suite.len();
        // renders the perturbed performance and tracks it with `m`
        let tracked = |m: Arc<Model>| -> Result<EvalReport> {
            let mut frames = RenderedFrames::new(rig, &perf, &cams, &lights, &settings)?;
            evaluate_frames(m, rig, &perf, &mut frames, track, filter, &|f, total| {
                progress(k, n, f, total)
            })
        };
        let report = tracked(model.clone())?;
        let mut row = SuiteRow::new(pert, measured, report, rows.first());
        if matches!(
            pert.change,
            Change::Focal { .. } | Change::CameraRotation { .. }
        ) {
            let f = crate::calibration_floor::over_performance(rig, &perf, &model.cameras, &cams);
            row.floor_mm = Some(f.mean_mm);
            row.floor_depth_mm = Some(f.depth_mm);
            let (refined, corrections) =
                refined_rig(rig, &model.cameras, &cams, &lights[0], &settings)?;
            let mut m = (*model).clone();
            m.cameras = refined;
            let r = tracked(Arc::new(m))?;
            row.refined = Some(Refined {
                mean_mm: r.raw.mean_mm,
                depth_mm: r.raw.depth_mm,
                weight_mae: r.weights.mae,
                spurious: r.weights.spurious,
                corrections,
            });
        }
        rows.push(row);
    }
    Ok(rows)
}

impl SuiteRow {
    /// The row of `pert` from its evaluation, with ratios to `clean` (none: this is the
    /// clean run, ratios 1).
    pub fn new(
        pert: &Perturbation,
        measured: Option<String>,
        report: EvalReport,
        clean: Option<&SuiteRow>,
    ) -> Self {
        let ratio = |v: f32, of: fn(&SuiteRow) -> f32| match clean {
            Some(c) if of(c) > 0.0 => v / of(c),
            Some(_) => 0.0,
            None => 1.0,
        };
        SuiteRow {
            perturbation: pert.name.clone(),
            parameter: pert.parameter.clone(),
            measured,
            mean_mm: report.raw.mean_mm,
            mean_ratio: ratio(report.raw.mean_mm, |r| r.mean_mm),
            streamed_mm: report.filtered.mean_mm,
            streamed_ratio: ratio(report.filtered.mean_mm, |r| r.streamed_mm),
            depth_mm: report.raw.depth_mm,
            depth_ratio: ratio(report.raw.depth_mm, |r| r.depth_mm),
            weight_mae: report.weights.mae,
            weight_ratio: ratio(report.weights.mae, |r| r.weight_mae),
            spurious: report.weights.spurious,
            confidence: report.confidence.mean,
            spearman: report.confidence.spearman_error,
            lost_frames: report.lost_frames,
            occluded_frames: report.occluded_frames,
            floor_mm: None,
            floor_depth_mm: None,
            refined: None,
            report,
        }
    }
}

/// The rows as a Markdown table.
pub fn table(rows: &[SuiteRow]) -> String {
    let mut s = String::from(
        "| perturbation | parameter | mean mm | × clean | streamed mm | × clean | depth mm | × clean | weight MAE | × clean | spurious | confidence | ρ(conf, err) | lost | occluded |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.3} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} | {:.4} | {:.2} | {:.3} | {:.3} | {} | {} | {} |\n",
            r.perturbation,
            match &r.measured {
                Some(m) => format!("{} ({m})", r.parameter),
                None => r.parameter.clone(),
            },
            r.mean_mm,
            r.mean_ratio,
            r.streamed_mm,
            r.streamed_ratio,
            r.depth_mm,
            r.depth_ratio,
            r.weight_mae,
            r.weight_ratio,
            r.spurious,
            r.confidence,
            r.spearman.map_or_else(|| "-".into(), |v| format!("{v:.2}")),
            r.lost_frames,
            r.occluded_frames
        ));
    }
    let perturbed: Vec<&SuiteRow> = rows
        .iter()
        .skip(1)
        .filter(|r| r.perturbation != "calibration")
        .collect();
    if !perturbed.is_empty() {
        let over = |f: fn(&SuiteRow) -> f32| perturbed.iter().filter(|r| f(r) > 1.5).count();
        s.push_str(&format!(
            "\nRows over 1.5 × the clean run, of the {} but calibration: {} raw, {} streamed",
            perturbed.len(),
            over(|r| r.mean_ratio),
            over(|r| r.streamed_ratio)
        ));
    }
    let clean = rows.first().map_or(0.0, |r| r.mean_mm);
    for r in rows {
        if let (Some(f), Some(d)) = (r.floor_mm, r.floor_depth_mm) {
            s.push_str(&format!(
                "\n{} {}: geometric floor {f:.3} mm ({:.2} × clean), depth {d:.3} mm (the state \
                 that best reprojects the truth through the model's cameras)",
                r.perturbation,
                r.parameter,
                if clean > 0.0 { f / clean } else { 0.0 }
            ));
        }
        if let Some(x) = &r.refined {
            let found: Vec<String> = x
                .corrections
                .iter()
                .map(|k| {
                    format!(
                        "{} turned {:.2}°, focal ×{:.4}",
                        k.name, k.angle_deg, k.focal_scale
                    )
                })
                .collect();
            s.push_str(&format!(
                "\n{} {}: cameras refined from {REFINE_FRAMES} neutral frames ({}): {:.3} mm \
                 ({:.2} × clean), depth {:.3} mm, weight MAE {:.4}",
                r.perturbation,
                r.parameter,
                found.join("; "),
                x.mean_mm,
                if clean > 0.0 { x.mean_mm / clean } else { 0.0 },
                x.depth_mm,
                x.weight_mae
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_suite_has_every_perturbation_and_selects() {
        let s = default_suite("studio", &RenderSettings::default());
        let names: Vec<&str> = s.iter().map(|p| p.name.as_str()).collect();
        for n in [
            "clean",
            "specular",
            "subsurface",
            "light",
            "moving light",
            "exposure",
            "response",
            "vignetting",
            "defocus",
            "motion blur",
            "noise",
            "jpeg",
            "albedo",
            "occlusion",
            "calibration",
        ] {
            assert!(names.contains(&n), "{n}");
        }
        assert!(
            s.iter()
                .all(|p| !matches!(&p.change, Change::Light(l) if l == "studio"))
        );
        let j = select(s.clone(), "jpeg, noise", &[]).unwrap();
        assert_eq!(j.len(), 1 + 3 + 2);
        assert_eq!(j[0].name, "clean");
        assert!(select(s.clone(), "jpg", &[]).is_err());
        // a name run elsewhere is valid, selects the clean run alone, and is listed
        let h = select(s.clone(), "h264", &["h264"]).unwrap();
        assert_eq!(h.len(), 1);
        assert_eq!(h[0].name, "clean");
        let e = select(s, "jpg", &["h264"]).unwrap_err().to_string();
        assert!(e.contains("h264") && e.contains("jpeg"), "{e}");
    }

    #[test]
    fn calibration_changes_are_what_they_say() {
        let rig = Rig::default_actor();
        let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
        let perf = Performance {
            name: "p".into(),
            fps: 60.0,
            light: "studio".into(),
            blendshapes: rig.blendshape_names(),
            frames: vec![],
            segments: vec![],
        };
        let light = Lighting::load("studio").unwrap();
        let d = RenderSettings::default();
        let (f, _, _) = scene(&Change::Focal { scale: 1.01 }, &cams, &perf, &light, &d).unwrap();
        for (a, b) in f.cameras.iter().zip(&cams.cameras) {
            assert!((a.intrinsics.fx / b.intrinsics.fx - 1.01).abs() < 1e-6);
            assert!((a.intrinsics.fy / b.intrinsics.fy - 1.01).abs() < 1e-6);
            assert_eq!(a.pose, b.pose);
        }
        let ch = Change::CameraRotation {
            camera: 0,
            deg: 0.5,
        };
        let (r, _, _) = scene(&ch, &cams, &perf, &light, &d).unwrap();
        let (a, b) = (&r.cameras[0], &cams.cameras[0]);
        // the same centre, the optical axis turned by 0.5°
        assert!((a.center() - b.center()).length() < 1e-3);
        let axis = |c: &crate::camera::Camera| c.pose.rotation.transpose() * glam::Vec3::Z;
        let ang = axis(a).angle_between(axis(b)).to_degrees();
        assert!((ang - 0.5).abs() < 1e-3, "{ang}");
        assert_eq!(r.cameras[1], cams.cameras[1]);
        assert!(
            scene(
                &Change::CameraRotation {
                    camera: 5,
                    deg: 1.0
                },
                &cams,
                &perf,
                &light,
                &d
            )
            .is_err()
        );
        // a moving light: one lighting per frame, swinging by the amplitude
        let mut perf = perf;
        perf.frames = vec![
            crate::dataset::performance::PerformanceFrame {
                weights: vec![0.0; rig.blendshape_count()],
                rotation: [0.0, 0.0, 0.0, 1.0],
                translation_mm: [0.0; 3],
            };
            240
        ];
        let ch = Change::MovingLight {
            amplitude_deg: 45.0,
            period_s: 4.0,
        };
        let (_, l, _) = scene(&ch, &cams, &perf, &light, &d).unwrap();
        assert_eq!(l.len(), 240);
        let max = l
            .iter()
            .map(|x| x.rotation.angle_between(light.rotation).to_degrees())
            .fold(0.0, f32::max);
        assert!((max - 45.0).abs() < 0.1, "{max}");
    }
}
