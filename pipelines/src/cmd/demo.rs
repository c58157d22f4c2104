//! `ferncap demo` (what `make demo` runs): train the built-in actor if needed (cached under
//! `~/.cache/ferncap`), then run the live demo pipeline for about 20 s: a synthetic stereo
//! helmet performing, into fernregress ! facefilter ! oscsink (127.0.0.1:39539, VMC), while
//! printing live fps, latency and accuracy against the truth, then a summary.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Args;
use ferncap_core::dataset::design::{DEFAULT_KIND, Design};
use ferncap_core::eval::RegionDeformer;
use ferncap_core::regress::{TrainSettings, model_file};
use ferncap_core::render::RenderSettings;
use ferncap_core::rig::Rig;
use ferncap_core::state::{FaceState, StateRecord};
use gst::prelude::*;

use super::run::{init_gst, parse, run_pipeline};
use super::{CliResult, args};
use crate::launch;

#[derive(Args)]
pub struct DemoArgs {
    /// Seconds of live performance (0.1 to 86400).
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true, value_parser = args::number(0.1, 86_400.0))]
    seconds: f32,
    /// Camera rig of the synthetic helmet.
    #[arg(long, default_value = "helmet-wide")]
    cameras: String,
    /// OSC receiver.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    #[arg(long, default_value_t = 39539)]
    port: u16,
    /// OSC protocol: vmc or raw.
    #[arg(long, default_value = "vmc")]
    protocol: String,
    /// Use this model instead of the cached one.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Retrain even when a cached model exists.
    #[arg(long)]
    retrain: bool,
    /// Soak test: write one CSV row a minute here (minute, RSS MB, fps, median latency ms,
    /// mean error mm, frames lost) and, at the end, judge whether RSS and the frame rate
    /// stayed flat (exit status 1 when not). For `--seconds 3600`, the one-hour soak.
    #[arg(long)]
    soak: Option<PathBuf>,
    /// Seconds between soak rows (default one minute).
    #[arg(long, default_value_t = 60.0, allow_negative_numbers = true,
          value_parser = args::number(1.0, 3600.0))]
    soak_interval: f32,
}

/// The process's resident set size, MB (Linux `/proc/self/status`).
fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// One soak row.
#[derive(Clone, Copy, Debug)]
struct SoakRow {
    minute: f64,
    rss_mb: f64,
    fps: f64,
    latency_ms: f64,
    error_mm: f64,
    lost: usize,
}

/// Whether RSS and the frame rate stayed flat over the soak, after the first two rows
/// (warm-up): RSS grows by at most 5% (or 8 MB, whichever is larger) from the mean of the
/// first half to the last row, and the mean fps of the last third is within 10% of the first
/// third's. The frame rate is judged by its trend, not minute by minute: on a shared machine
/// single minutes vary with other work, while a leak or a growing queue shows as a decline.
fn soak_verdict(rows: &[SoakRow]) -> Result<String, String> {
    let steady: Vec<&SoakRow> = rows.iter().skip(2).collect();
    if steady.len() < 3 {
        return Err(format!(
            "{} rows: too short to judge (at least 5 intervals are needed)",
            rows.len()
        ));
    }
    let mean = |r: &[&SoakRow], f: fn(&SoakRow) -> f64| {
        r.iter().map(|x| f(x)).sum::<f64>() / r.len() as f64
    };
    let half = &steady[..steady.len().div_ceil(2)];
    let base = mean(half, |r| r.rss_mb);
    let last = steady[steady.len() - 1].rss_mb;
    let growth = last - base;
    let third = steady.len().div_ceil(3);
    let early = mean(&steady[..third], |r| r.fps);
    let late = mean(&steady[steady.len() - third..], |r| r.fps);
    let change = (late - early) / early.max(1e-9);
    let (lo, hi) = steady.iter().fold((f64::MAX, f64::MIN), |(a, b), r| {
        (a.min(r.fps), b.max(r.fps))
    });
    let text = format!(
        "RSS {base:.1} MB → {last:.1} MB ({growth:+.1} MB); fps {early:.1} in the first third, \
         {late:.1} in the last ({:+.1}%), {lo:.1}–{hi:.1} by interval",
        change * 100.0
    );
    if growth > (0.05 * base).max(8.0) || change.abs() > 0.10 {
        Err(format!("not flat: {text}"))
    } else {
        Ok(format!("flat: {text}"))
    }
}

/// The cache folder: `$XDG_CACHE_HOME/ferncap` or `~/.cache/ferncap`.
fn cache_dir() -> PathBuf {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir)
        .join("ferncap")
}

/// The cached model for the built-in actor `rig` on `cameras`, trained with `design`: its name
/// changes with anything that changes training (ferncap's version, the model format, the
/// trainer's revision, the camera rig, the design, the environments of its light pool, the
/// default regressor settings such as the sampling level, and every training pair's state,
/// light and render settings, so that a change of the design's draws is seen too), so a stale
/// file is never reused.
fn cached_model_path(
    rig: &Rig,
    cameras: &str,
    design: &Design,
) -> Result<PathBuf, Box<dyn std::error::Error>> {
    let cams = ferncap_core::camera::CameraRig::load(cameras, rig.face_center())?;
    let base = RenderSettings::default();
    let pairs: Vec<String> = design
        .pairs(rig, &cams)?
        .iter()
        .enumerate()
        .map(|(i, (state, light))| {
            format!(
                "{state:?}{light}{:?}",
                design.pair_settings(&base, i, *light)
            )
        })
        .collect();
    let lights = format!("{:?}", design.lightings(rig)?);
    let key = format!(
        "{}-{}-r{}-{cameras}-{}-pool={}-{:?}-pairs={:08x}-lights={:08x}",
        env!("CARGO_PKG_VERSION"),
        model_file::FORMAT_VERSION,
        ferncap_core::regress::train::TRAINING_REVISION,
        design.kind,
        design.pool().join(","),
        TrainSettings::default(),
        crc32(pairs.concat().as_bytes()),
        crc32(lights.as_bytes())
    );
    let hash = crc32(key.as_bytes());
    Ok(cache_dir().join(format!("default-{cameras}-{hash:08x}.ferns")))
}

fn crc32(b: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &x in b {
        c ^= x as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

pub fn run(a: DemoArgs) -> CliResult {
    init_gst()?;
    let rig = Rig::load("default")?;
    let (model_path, model) = match &a.model {
        Some(p) => (p.clone(), model_file::load(p)?),
        None => {
            let design = Design::new(DEFAULT_KIND);
            let p = cached_model_path(&rig, &a.cameras, &design)?;
            let cached = if a.retrain {
                None
            } else {
                model_file::load(&p).ok()
            };
            let model = match cached {
                Some(m) => {
                    outln!("ferncap demo: using the cached model {}", p.display());
                    m
                }
                None => {
                    std::fs::create_dir_all(cache_dir())
                        .map_err(|e| format!("{}: {e}", cache_dir().display()))?;
                    outln!(
                        "ferncap demo: training the built-in actor on {} (once; cached in {})",
                        a.cameras,
                        p.display()
                    );
                    super::train::train_graph("default", &a.cameras, design, &p)?;
                    model_file::load(&p)?
                }
            };
            (p, model)
        }
    };
    if model.blendshapes != rig.blendshape_names() {
        return Err(format!(
            "{} was not trained on the built-in actor",
            model_path.display()
        )
        .into());
    }
    let fps = 60.0f32;
    let frames = (a.seconds * fps).round().max(1.0) as usize;
    let mut values = std::collections::BTreeMap::new();
    values.insert("model".to_string(), model_path.display().to_string());
    values.insert("cameras".to_string(), a.cameras.clone());
    values.insert("frames".to_string(), frames.to_string());
    values.insert("host".to_string(), a.host.clone());
    values.insert("port".to_string(), a.port.to_string());
    values.insert("protocol".to_string(), a.protocol.clone());
    let filled = launch::fill(&launch::template("demo")?, &values)?;
    let pipeline = parse(&filled)?;
    let sink = pipeline
        .by_name("monitor")
        .and_then(|e| e.downcast::<gst_app::AppSink>().ok())
        .ok_or("the demo pipeline has no appsink named monitor")?;
    let region = RegionDeformer::new(&rig);
    let names = rig.blendshape_names();
    let rest = FaceState::neutral(rig.blendshape_count());
    let (mut p_true, mut p_est, mut p_rest) = (Vec::new(), Vec::new(), Vec::new());
    let mut stats = Stats::default();
    let start = Instant::now();
    let mut last_print = Instant::now();
    outln!(
        "ferncap demo: {} views of {}×{} live at {fps} fps for {:.0} s → OSC {} to {}:{}",
        model.cameras.len(),
        model.cameras.view_size().0,
        model.cameras.view_size().1,
        a.seconds,
        a.protocol,
        a.host,
        a.port
    );
    let mut reported = f64::NAN;
    let mut soak = match &a.soak {
        Some(p) => {
            let mut f = std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?;
            use std::io::Write;
            writeln!(f, "minute,rss_mb,fps,latency_ms,error_mm,lost")?;
            Some((f, Vec::<SoakRow>::new(), Instant::now(), 0usize))
        }
        None => None,
    };
    let interval = Duration::from_secs_f32(a.soak_interval);
    let mut on_msg = |_: Option<&gst::Message>| {
        if reported.is_nan() && stats.frames > 0 {
            let mut q = gst::query::Latency::new();
            if pipeline.query(&mut q) {
                reported = q.result().1.nseconds() as f64 / 1e6;
            }
        }
        while let Some(sample) = sink.try_pull_sample(gst::ClockTime::ZERO) {
            let Some(buf) = sample.buffer() else { continue };
            let Ok(map) = buf.map_readable() else {
                continue;
            };
            let Ok(rec) = StateRecord::from_line(&String::from_utf8_lossy(&map)) else {
                continue;
            };
            let Ok(est) = rec.state(&names) else { continue };
            stats.frames += 1;
            if !rec.tracking {
                stats.lost += 1;
            }
            // latency: the buffer's running time against the pipeline clock now
            if let (Some(clock), Some(pts)) = (pipeline.clock(), buf.pts()) {
                let base = pipeline.base_time().unwrap_or(gst::ClockTime::ZERO);
                if let Some(now) = clock.time().checked_sub(base) {
                    stats
                        .latency_ms
                        .push(now.saturating_sub(pts).nseconds() as f64 / 1e6);
                }
            }
            if let Some(Ok(truth)) = gstferncap::common::truth(buf)
                && let Ok(t) = truth.state(&names)
            {
                region.positions(&t, &mut p_true);
                region.positions(&est, &mut p_est);
                region.positions(&rest, &mut p_rest);
                let err = |a: &[glam::Vec3]| {
                    a.iter()
                        .zip(&p_true)
                        .map(|(x, y)| (*x - *y).length())
                        .sum::<f32>()
                        / a.len().max(1) as f32
                };
                stats.err.push(err(&p_est) as f64);
                stats.rest.push(err(&p_rest) as f64);
            }
        }
        if let Some((file, rows, since, frames_then)) = soak.as_mut()
            && since.elapsed() >= interval
        {
            use std::io::Write;
            let dt = since.elapsed().as_secs_f64();
            let mut l = stats.latency_ms.clone();
            l.sort_by(f64::total_cmp);
            let row = SoakRow {
                minute: start.elapsed().as_secs_f64() / 60.0,
                rss_mb: rss_mb(),
                fps: (stats.frames - *frames_then) as f64 / dt,
                latency_ms: l.get(l.len() / 2).copied().unwrap_or(f64::NAN),
                error_mm: stats.err.iter().sum::<f64>() / stats.err.len().max(1) as f64,
                lost: stats.lost,
            };
            let _ = writeln!(
                file,
                "{:.2},{:.1},{:.2},{:.1},{:.3},{}",
                row.minute, row.rss_mb, row.fps, row.latency_ms, row.error_mm, row.lost
            );
            let _ = file.flush();
            outln!(
                "  soak {:6.1} min  RSS {:6.1} MB  {:5.1} fps  latency {:5.1} ms",
                row.minute,
                row.rss_mb,
                row.fps,
                row.latency_ms
            );
            rows.push(row);
            *frames_then = stats.frames;
            *since = Instant::now();
            // Per-frame figures are kept only for the interval, so that the soak measures the
            // pipeline's memory and not the statistics'.
            stats.latency_ms.clear();
            stats.err.clear();
            stats.rest.clear();
        }
        if last_print.elapsed() > Duration::from_secs(1) {
            last_print = Instant::now();
            let secs = start.elapsed().as_secs_f64();
            outln!(
                "  {:5.1} s  {:5.1} fps  latency {:5.1} ms  error {:.2} mm (rest pose {:.2} mm)  confidence-lost frames {}",
                secs,
                stats.frames as f64 / secs,
                stats.recent_latency(),
                stats.recent(&stats.err),
                stats.recent(&stats.rest),
                stats.lost
            );
        }
    };
    let result = run_pipeline(&pipeline, Duration::from_secs(10), &mut on_msg);
    let secs = start.elapsed().as_secs_f64();
    // `reported` was queried while the pipeline played (a stopped pipeline answers 0).
    result?;
    stats.summary(secs, reported);
    if let Some((_, rows, _, _)) = soak {
        let verdict = soak_verdict(&rows);
        let path = a.soak.as_ref().map(|p| p.display().to_string());
        let path = path.unwrap_or_default();
        match verdict {
            Ok(v) => outln!("ferncap demo soak: {v} ({} rows in {path})", rows.len()),
            Err(v) => return Err(format!("soak {v} ({} rows in {path})", rows.len()).into()),
        }
    }
    Ok(())
}

#[derive(Default)]
struct Stats {
    frames: usize,
    lost: usize,
    latency_ms: Vec<f64>,
    err: Vec<f64>,
    rest: Vec<f64>,
}

impl Stats {
    fn recent(&self, v: &[f64]) -> f64 {
        let tail = &v[v.len().saturating_sub(60)..];
        tail.iter().sum::<f64>() / tail.len().max(1) as f64
    }
    fn recent_latency(&self) -> f64 {
        self.recent(&self.latency_ms)
    }
    fn summary(&self, secs: f64, reported: f64) {
        let mut l = self.latency_ms.clone();
        l.sort_by(f64::total_cmp);
        let pct = |p: f64| {
            if l.is_empty() {
                f64::NAN
            } else {
                l[((l.len() - 1) as f64 * p).round() as usize]
            }
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        outln!("ferncap demo summary:");
        outln!(
            "  frames tracked   {} in {:.1} s ({:.1} fps), lost {}",
            self.frames,
            secs,
            self.frames as f64 / secs.max(1e-9),
            self.lost
        );
        outln!(
            "  latency          median {:.1} ms, p95 {:.1} ms (capture to tracked state); pipeline reports {:.1} ms",
            pct(0.5),
            pct(0.95),
            reported
        );
        outln!(
            "  accuracy         mean vertex error {:.3} mm vs rest pose {:.3} mm (ratio {:.3}), after the temporal filter",
            mean(&self.err),
            mean(&self.rest),
            mean(&self.err) / mean(&self.rest).max(1e-9)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(rss: &[f64], fps: &[f64]) -> Vec<SoakRow> {
        rss.iter()
            .zip(fps)
            .enumerate()
            .map(|(i, (&rss_mb, &fps))| SoakRow {
                minute: i as f64 + 1.0,
                rss_mb,
                fps,
                latency_ms: 50.0,
                error_mm: 1.0,
                lost: 0,
            })
            .collect()
    }

    #[test]
    fn the_cached_model_is_named_by_what_its_training_draws() {
        let rig = Rig::load("default").unwrap();
        let path = |cameras: &str, d: &Design| cached_model_path(&rig, cameras, d).unwrap();
        let d = Design::new(DEFAULT_KIND);
        let p = path("helmet-wide", &d);
        assert_eq!(p, path("helmet-wide", &d));
        // another variation strength or seed draws other pairs: another file
        let varied = Design {
            variation: d.variation * 0.5,
            ..d.clone()
        };
        assert_ne!(p, path("helmet-wide", &varied));
        let seeded = Design {
            seed: d.seed + 1,
            ..d.clone()
        };
        assert_ne!(p, path("helmet-wide", &seeded));
        assert_ne!(p, path("helmet-narrow", &d));
    }

    #[test]
    fn the_soak_verdict_catches_leaks_and_declines_not_noise() {
        let flat_rss = [90.0, 110.0, 112.0, 112.1, 112.0, 112.2, 112.1, 112.1];
        let noisy = [30.0, 34.0, 29.0, 41.0, 36.0, 28.0, 40.0, 33.0];
        assert!(soak_verdict(&rows(&flat_rss, &noisy)).is_ok());
        let leak = [90.0, 110.0, 112.0, 116.0, 120.0, 124.0, 128.0, 132.0];
        let e = soak_verdict(&rows(&leak, &noisy)).unwrap_err();
        assert!(e.contains("RSS"), "{e}");
        let decline = [60.0, 60.0, 60.0, 59.0, 55.0, 50.0, 45.0, 40.0];
        assert!(soak_verdict(&rows(&flat_rss, &decline)).is_err());
        assert!(soak_verdict(&rows(&flat_rss[..4], &noisy[..4])).is_err());
    }
}
