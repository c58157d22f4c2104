//! `ferncap experiment robustness`: models on test renders perturbed the way real capture
//! differs from the training renderer ([`ferncap_core::robustness`]), a table per model.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;
use ferncap_core::dataset::performance::Performance;
use ferncap_core::eval::{FrameSource, RenderedFrames, evaluate_frames};
use ferncap_core::filter::FilterSettings;
use ferncap_core::regress::{Model, model_file};
use ferncap_core::render::{Lighting, RenderSettings};
use ferncap_core::rig::Rig;
use ferncap_core::robustness::{self, Change, Perturbation, SuiteRow};
use ferncap_core::track::TrackSettings;
use gst::prelude::*;
use indicatif::ProgressBar;

use super::CliResult;

/// The flags of `experiment robustness` (the others ignore them).
#[derive(Args, Clone, Debug)]
pub struct RobustnessArgs {
    /// robustness: the models to test, comma separated (variants side by side: train them
    /// with `ferncap train`, its --design and --render-options).
    /// (`experiment loss` takes one.)
    #[arg(long, value_delimiter = ',')]
    pub model: Vec<PathBuf>,
    /// robustness: the test performance (`seed=N`, `depth=N`, `rom`, `holds` or a file).
    /// (`experiment loss`: its face frames.)
    #[arg(long, default_value = "seed=1")]
    pub performance: String,
    /// robustness: only these perturbations, comma separated (specular, subsurface, light,
    /// moving light, exposure, response, vignetting, defocus, motion blur, noise, jpeg, h264,
    /// albedo, occlusion, calibration); the clean run is always made. h264 needs GStreamer's
    /// x264enc (Debian: gstreamer1.0-plugins-ugly) and is left out without it.
    #[arg(long, default_value = "")]
    only: String,
    /// robustness: the clean run's render options (`key=value,…`), which every perturbation
    /// starts from.
    #[arg(long, default_value = "")]
    clean_options: String,
    /// robustness: how every row is tracked (eval's tracking flags; core's defaults).
    #[command(flatten)]
    pub track: super::eval::TrackArgs,
    /// robustness: the temporal filter of the streamed columns (eval's filter flags).
    #[command(flatten)]
    pub filter: super::eval::FilterArgs,
}

/// One model's suite.
#[derive(serde::Serialize)]
struct ModelSuite {
    model: String,
    rig: String,
    cameras: String,
    performance: String,
    frames: usize,
    light: String,
    clean_options: String,
    rows: Vec<SuiteRow>,
}

pub fn run(a: &RobustnessArgs, frames: usize, light: &str, out_dir: Option<PathBuf>) -> CliResult {
    if a.model.is_empty() {
        return Err(
            "experiment robustness needs --model M (several: --model a.ferns,b.ferns)".into(),
        );
    }
    let clean: RenderSettings = a
        .clean_options
        .parse()
        .map_err(|e| format!("--clean-options: {e}"))?;
    let dir = out_dir.unwrap_or_else(|| PathBuf::from("experiments/robustness"));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let lighting = Lighting::load(light)?;
    let wanted: Vec<&str> = a
        .only
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    let h264 = wanted.is_empty() || wanted.contains(&"h264");
    let suite = robustness::select(robustness::default_suite(light, &clean), &a.only, &["h264"])?;
    let h264 = h264 && {
        super::run::init_gst()?;
        let found = gst::ElementFactory::find("x264enc").is_some();
        if !found && !wanted.is_empty() {
            return Err(
                "--only h264: GStreamer has no x264enc (Debian: apt-get install \
                        gstreamer1.0-plugins-ugly)"
                    .into(),
            );
        }
        if !found {
            outln!("h264: left out, GStreamer has no x264enc (Debian: gstreamer1.0-plugins-ugly)");
        }
        found
    };
    let mut all = Vec::new();
    let (track, filter) = (a.track.settings(), a.filter.settings()?);
    for path in &a.model {
        let model = Arc::new(model_file::load(path)?);
        let rig = Rig::load(&model.rig_source).map_err(|e| {
            format!(
                "{e} (the model {} was trained on rig {:?})",
                path.display(),
                model.rig_source
            )
        })?;
        let perf = super::eval::performance(&a.performance, frames, &model)?;
        let pb = ProgressBar::new_spinner();
        let mut rows = robustness::run(
            model.clone(),
            &rig,
            &perf,
            &lighting,
            &clean,
            &suite,
            track,
            filter,
            &|k, n, f, total| {
                pb.set_message(format!(
                    "{}: {} {} ({}/{n}): frame {f}/{total}",
                    path.display(),
                    suite[k].name,
                    suite[k].parameter,
                    k + 1
                ))
            },
        )?;
        if h264 {
            for kbps in H264_KBPS {
                pb.set_message(format!("{}: h264 {kbps} kbit/s", path.display()));
                let file = dir.join(format!("h264-{kbps}.mkv"));
                let row = h264_row(
                    &model,
                    &rig,
                    &perf,
                    &lighting,
                    &clean,
                    (kbps, &file),
                    (track, filter),
                    &rows[0],
                );
                let _ = std::fs::remove_file(&file);
                // beside the other codec
                let at = rows
                    .iter()
                    .rposition(|r| r.perturbation == "jpeg" || r.perturbation == "h264")
                    .map_or(rows.len(), |i| i + 1);
                rows.insert(at, row?);
            }
        }
        pb.finish_and_clear();
        outln!(
            "{} ({} on {}), {} frames of {} under {light}{}:",
            path.display(),
            rig.name(),
            model.cameras.name,
            perf.len(),
            perf.name,
            if a.clean_options.is_empty() {
                String::new()
            } else {
                format!(", clean render options {clean}")
            }
        );
        outln!("{}", robustness::table(&rows));
        all.push(ModelSuite {
            model: path.display().to_string(),
            rig: rig.name().to_string(),
            cameras: model.cameras.name.clone(),
            performance: perf.name.clone(),
            frames: perf.len(),
            light: light.to_string(),
            clean_options: clean.to_string(),
            rows,
        });
    }
    let md: String = all
        .iter()
        .map(|m| {
            format!(
                "{} ({})\n\n{}\n",
                m.model,
                m.rig,
                robustness::table(&m.rows)
            )
        })
        .collect();
    std::fs::write(dir.join("robustness.md"), md)?;
    std::fs::write(
        dir.join("robustness.json"),
        serde_json::to_string_pretty(&all)?,
    )?;
    outln!("wrote {}", dir.join("robustness.json").display());
    Ok(())
}

/// The bit rates of the H.264 rows, kbit/s for the stacked frame (helmet cameras stream a
/// few Mbit/s each).
const H264_KBPS: [u32; 2] = [8000, 2000];

/// The clean renders through x264enc (`tune=zerolatency`, `speed-preset=veryfast`, a key
/// frame a second) into a Matroska file, decoded back and scored. The encoder runs on one
/// thread: with its default thread count the same frames came out differently from run to
/// run (seed-4 production model, 2000 kbit/s: 0.224 to 0.238 mm over four runs), which no
/// comparison of two models could see past.
#[allow(clippy::too_many_arguments)]
fn h264_row(
    model: &Arc<Model>,
    rig: &Rig,
    perf: &Performance,
    light: &Lighting,
    clean: &RenderSettings,
    (kbps, file): (u32, &std::path::Path),
    (track, filter): (TrackSettings, FilterSettings),
    clean_row: &SuiteRow,
) -> Result<SuiteRow, Box<dyn std::error::Error>> {
    let perf = perf.for_rig(&rig.blendshape_names())?;
    let cams = &model.cameras;
    let (w, h) = cams.view_size();
    let fps = perf.fps.round().max(1.0) as i32;
    let pipeline = gst::parse::launch(&format!(
        "appsrc name=src format=time block=true max-bytes=50000000 \
           caps=video/x-raw,format=GRAY8,width={w},height={},framerate={fps}/1 \
         ! videoconvert ! x264enc bitrate={kbps} speed-preset=veryfast tune=zerolatency \
           key-int-max={fps} threads=1 ! matroskamux ! filesink name=sink",
        h * cams.len() as u32
    ))?
    .downcast::<gst::Pipeline>()
    .map_err(|_| "the encoding pipeline is not a pipeline")?;
    pipeline
        .by_name("sink")
        .ok_or("no filesink")?
        .set_property("location", file.to_string_lossy().as_ref());
    let src = pipeline
        .by_name("src")
        .and_then(|s| s.downcast::<gst_app::AppSrc>().ok())
        .ok_or("no appsrc")?;
    pipeline.set_state(gst::State::Playing)?;
    let lights = [light.clone()];
    let mut frames = RenderedFrames::new(rig, &perf, cams, &lights, clean)?;
    let frame_len = (w * h) as usize * cams.len();
    let batch = 16;
    let mut buf = vec![0u8; frame_len * batch];
    let dt = 1_000_000_000u64 / fps as u64;
    for start in (0..perf.len()).step_by(batch) {
        let n = batch.min(perf.len() - start);
        frames.fill(start, frame_len, &mut buf[..n * frame_len])?;
        for (k, f) in buf[..n * frame_len].chunks(frame_len).enumerate() {
            let mut b = gst::Buffer::from_slice(f.to_vec());
            if let Some(b) = b.get_mut() {
                b.set_pts(gst::ClockTime::from_nseconds((start + k) as u64 * dt));
                b.set_duration(gst::ClockTime::from_nseconds(dt));
            }
            src.push_buffer(b)
                .map_err(|e| format!("h264: the encoder refused a frame: {e:?}"))?;
        }
    }
    src.end_of_stream()
        .map_err(|e| format!("h264: cannot end the stream: {e:?}"))?;
    let bus = pipeline.bus().ok_or("no bus")?;
    let mut failure = None;
    for msg in bus.iter_timed(gst::ClockTime::from_seconds(600)) {
        match msg.view() {
            gst::MessageView::Eos(_) => break,
            gst::MessageView::Error(e) => {
                failure = Some(format!("h264: encoding failed: {}", e.error()));
                break;
            }
            _ => {}
        }
    }
    pipeline.set_state(gst::State::Null)?;
    if let Some(f) = failure {
        return Err(f.into());
    }
    let mut source = super::frames::DecodedFrames::open(file, cams)?;
    let report = evaluate_frames(
        model.clone(),
        rig,
        &perf,
        &mut source,
        track,
        filter,
        &|_, _| {},
    )?;
    let pert = Perturbation {
        name: "h264".into(),
        parameter: format!("x264 {kbps} kbit/s"),
        change: Change::None,
    };
    Ok(SuiteRow::new(&pert, None, report, Some(clean_row)))
}
