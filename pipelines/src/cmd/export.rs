//! `ferncap export`: a take into glTF 2.0 (`.glb`) or Live Link Face CSV; `ferncap
//! import-csv`: a Live Link Face CSV back into a take.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use ferncap_core::export::livelink::{self, CsvReader, rotation_from_angles};
use ferncap_core::export::{ExportOptions, TimePoint, Timeline, gltf};
use ferncap_core::mapping::Mapping;
use ferncap_core::rig::Rig;
use ferncap_core::state::StateRecord;
use ferncap_core::take::TakeReader;
use ferncap_core::timecode::{Rate, Timecode};

use super::CliResult;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// glTF 2.0 binary: the rig's mesh with morph targets, weights and head pose animated.
    Gltf,
    /// Epic's Live Link Face CSV: timecode, the 52 ARKit blendshapes, head and eye angles.
    Csv,
}

#[derive(Args)]
pub struct ExportArgs {
    /// The take (JSON lines, as fernregress writes them).
    take: PathBuf,
    /// The rig the take was tracked with: a .glb/.gltf file, or `default`.
    #[arg(long, default_value = "default")]
    rig: String,
    /// Output format.
    #[arg(long, value_enum)]
    format: Format,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
    /// Resample to this frame rate (30, 60, 29.97, 30000/1001); default: one frame per state.
    #[arg(long)]
    fps: Option<String>,
    /// First exported instant: seconds from the take's first state, or a timecode.
    #[arg(long)]
    start: Option<String>,
    /// Last exported instant: seconds from the take's first state, or a timecode.
    #[arg(long)]
    end: Option<String>,
    /// CSV: a blendshape mapping file, as oscsink's `mapping` (rename, scale, offset, clamp,
    /// drop); names become ARKit columns by the same rules.
    #[arg(long)]
    mapping: Option<PathBuf>,
}

fn read_mapping(path: &Path) -> Result<Mapping, String> {
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("mapping {}: {e}", path.display()))?;
    Mapping::parse(&text).map_err(|e| format!("mapping {}: {e}", path.display()))
}

pub fn run(a: ExportArgs) -> CliResult {
    let t0 = Instant::now();
    let rig = Rig::load(&a.rig)?;
    let fps = a.fps.as_deref().map(str::parse::<Rate>).transpose()?;
    let opts = ExportOptions {
        fps,
        start: a
            .start
            .as_deref()
            .map(str::parse::<TimePoint>)
            .transpose()?,
        end: a.end.as_deref().map(str::parse::<TimePoint>).transpose()?,
    };
    let mapping = match &a.mapping {
        Some(p) => read_mapping(p)?,
        None => Mapping::default(),
    };
    if a.mapping.is_some() && a.format == Format::Gltf {
        return Err(
            "--mapping applies to --format csv (glTF keeps the rig's own blendshapes)".into(),
        );
    }
    let mut timeline = Timeline::new(TakeReader::open(&a.take)?, &rig, opts);
    // Written beside the output and renamed into place: a failed export leaves no partial file.
    let tmp = a.out.with_extension("part");
    let file = File::create(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    let mut w = BufWriter::with_capacity(1 << 20, file);
    let name = a
        .take
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "take".to_string());
    let result = match a.format {
        Format::Gltf => gltf::write_glb(&rig, &mut timeline, &name, &mut w).map(|s| {
            format!(
                "{} frames, {} morph targets, {} bytes",
                s.frames, s.morph_targets, s.bytes
            )
        }),
        Format::Csv => livelink::write_csv(&mut timeline, &mapping, fps, &mut w).map(|s| {
            if !s.unmapped.is_empty() {
                eprintln!(
                    "ferncap: not ARKit names, not exported: {} (rename them with --mapping)",
                    s.unmapped.join(", ")
                );
            }
            if !s.missing.is_empty() {
                eprintln!(
                    "ferncap: no rig blendshape for {} ARKit columns, written as 0: {}",
                    s.missing.len(),
                    s.missing.join(", ")
                );
            }
            if !s.eyes {
                eprintln!(
                    "ferncap: the rig has no eyeLook* shapes: the eye angles are written as 0"
                );
            }
            format!("{} frames", s.frames)
        }),
    };
    let summary = match result.and_then(|s| {
        w.flush()
            .map_err(|e| ferncap_core::Error::io(&tmp, e))
            .map(|_| s)
    }) {
        Ok(s) => s,
        Err(e) => {
            drop(w);
            let _ = std::fs::remove_file(&tmp);
            return Err(e.into());
        }
    };
    drop(w);
    std::fs::rename(&tmp, &a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    outln!(
        "{}: {summary} in {:.2} s",
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

#[derive(Args)]
pub struct ImportCsvArgs {
    /// A Live Link Face CSV.
    csv: PathBuf,
    /// The take to write (JSON lines).
    #[arg(long)]
    out: PathBuf,
    /// The CSV's frame rate (its timecodes' rate): Live Link Face records at 60 by default.
    #[arg(long, default_value = "60")]
    fps: String,
}

/// A Live Link Face CSV as a take: blendshapes named as Apple does (`eyeBlinkLeft`), the head
/// angles as the rotation (the inverse of the export's), `pts_ns` and `timecode` from the
/// Timecode column. The eye angles are not kept: the `eyeLook*` weights carry the gaze.
pub fn import_csv(a: ImportCsvArgs) -> CliResult {
    let rate: Rate = a.fps.parse()?;
    let f = File::open(&a.csv).map_err(|e| format!("{}: {e}", a.csv.display()))?;
    let mut r = CsvReader::new(BufReader::new(f), &a.csv.display().to_string())?;
    let names: Vec<String> = livelink::ARKIT_BLENDSHAPES
        .iter()
        .map(|n| format!("{}{}", n[..1].to_lowercase(), &n[1..]))
        .collect();
    let out = File::create(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let mut w = BufWriter::new(out);
    let mut first: Option<u64> = None;
    let mut frame = 0u64;
    while let Some(row) = r.next_row()? {
        let tc = Timecode::parse(&row.timecode, rate)?;
        let n = tc.frames_since_midnight();
        let origin = *first.get_or_insert(n);
        let q = rotation_from_angles([row.rotations[0], row.rotations[1], row.rotations[2]]);
        let rec = StateRecord {
            frame,
            pts_ns: Some(rate.ns_of(n.saturating_sub(origin))),
            timecode: Some(tc),
            weights: names.iter().cloned().zip(row.blendshapes).collect(),
            rotation: q.to_array(),
            translation_mm: [0.0; 3],
            confidence: 1.0,
            tracking: true,
        };
        w.write_all(rec.to_line().as_bytes())?;
        frame += 1;
    }
    w.flush()?;
    outln!("{}: {frame} states", a.out.display());
    Ok(())
}
