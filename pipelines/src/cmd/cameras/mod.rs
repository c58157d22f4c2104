//! `ferncap cameras`: the helmet's V4L2 cameras. Lists them (formats, sizes, rates,
//! controls), locks their exposure, and writes a stage launch line for them.
//!
//! A DEVICE is a node (`/dev/video0`) or a recorded description: the text of
//! `v4l2-ctl -d /dev/video0 --all --list-formats-ext`, or the JSON of `ferncap cameras
//! --json`. Recorded descriptions let a stage be planned away from the cameras; locking needs
//! the real devices.

mod ctl_text;
mod device;
mod lock;
mod model;
mod stage;

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use ferncap_core::camera::CameraRig;
use ferncap_core::rig::Rig;

use super::CliResult;
use lock::{LockRequest, SETUP_FORMAT, SavedCamera, Setup};
use model::DeviceInfo;

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct CamerasArgs {
    #[command(subcommand)]
    command: Option<CamerasCommand>,
    /// Devices to list (default: every /dev/video* node).
    devices: Vec<String>,
    /// Print the descriptions as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum CamerasCommand {
    /// Turn auto exposure, gain and white balance off and fix their values; read them back
    /// and report what each driver accepted.
    Lock(LockArgs),
    /// Write a stage launch line: a mode every camera supports at one shared rate.
    Stage(StageArgs),
}

#[derive(Args)]
struct LockArgs {
    /// Devices to lock (default with --load: the cameras of the setup).
    devices: Vec<String>,
    /// Exposure in the driver's unit (exposure_time_absolute: 100 µs); default: the current.
    #[arg(long)]
    exposure: Option<i64>,
    /// Gain; default: the current.
    #[arg(long)]
    gain: Option<i64>,
    /// White balance temperature, K; default: the current.
    #[arg(long)]
    white_balance: Option<i64>,
    /// Anti-flicker for the mains frequency: 0 (off), 50 or 60 Hz.
    #[arg(long)]
    power_line: Option<u32>,
    /// Keep the setup for the shoot: write the locked controls of every camera here.
    #[arg(long)]
    save: Option<PathBuf>,
    /// Apply a saved setup (cameras matched by USB port, else by node).
    #[arg(long, conflicts_with_all = ["exposure", "gain", "white_balance", "power_line"])]
    load: Option<PathBuf>,
    /// Print what would be set without touching a device (works on recorded descriptions).
    #[arg(long)]
    dry_run: bool,
}

#[derive(Args)]
struct StageArgs {
    /// The helmet's cameras, in the calibration's camera order.
    #[arg(required = true)]
    devices: Vec<String>,
    /// The helmet's calibration (camera-rig JSON or OpenCV files): its view size is the mode
    /// every camera must deliver.
    #[arg(long)]
    calibration: String,
    /// The shared frame rate (default: of the rates every camera offers, the one needing the
    /// least conversion to GRAY8, then the highest).
    #[arg(long)]
    fps: Option<f64>,
    /// A saved setup whose controls go into v4l2src extra-controls (default: auto modes off
    /// at the cameras' current values).
    #[arg(long)]
    load: Option<PathBuf>,
    /// Write the launch template here (run it with `ferncap run FILE model=actor.ferns`).
    #[arg(long, default_value = "stage.launch")]
    out: PathBuf,
}

/// A device node or a recorded description.
fn describe(spec: &str) -> Result<DeviceInfo, String> {
    let path = Path::new(spec);
    if spec.starts_with("/dev/") {
        return device::describe(path);
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{spec}: {e}"))?;
    if text.trim_start().starts_with('{') || text.trim_start().starts_with('[') {
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{spec}: not JSON: {e}"))?;
        let one = match v {
            serde_json::Value::Array(mut a) if a.len() == 1 => a.remove(0),
            serde_json::Value::Array(a) => {
                return Err(format!(
                    "{spec}: holds {} devices; give a file with one",
                    a.len()
                ));
            }
            v => v,
        };
        return serde_json::from_value(one)
            .map_err(|e| format!("{spec}: not a device description: {e}"));
    }
    ctl_text::parse(&text, spec)
}

fn describe_all(specs: &[String]) -> Result<Vec<DeviceInfo>, String> {
    specs.iter().map(|s| describe(s)).collect()
}

fn print_device(d: &DeviceInfo) {
    outln!(
        "{}  {} ({}, {}) {}",
        d.path,
        d.card,
        d.driver,
        d.bus,
        d.capabilities.join(", ")
    );
    for f in &d.formats {
        outln!("  {}  {}", f.fourcc, f.description);
        for s in &f.sizes {
            let rates: Vec<String> = s.intervals.iter().map(|i| i.label()).collect();
            outln!("        {}×{}: {}", s.width, s.height, rates.join(", "));
        }
    }
    if d.formats.is_empty() {
        outln!("  no capture formats (not a camera node)");
    }
    // the controls a lock touches first, then the rest
    let lock_names: Vec<&str> = lock::LOCK_CONTROLS
        .iter()
        .flat_map(|n| n.iter().copied())
        .collect();
    let mut controls: Vec<&model::ControlInfo> = d.controls.iter().collect();
    controls.sort_by_key(|c| {
        lock_names
            .iter()
            .position(|n| *n == c.name)
            .unwrap_or(usize::MAX)
    });
    if !controls.is_empty() {
        outln!("  controls:");
    }
    for c in controls {
        let menu = if c.menu.is_empty() {
            String::new()
        } else {
            let items: Vec<String> = c.menu.iter().map(|(k, l)| format!("{k}: {l}")).collect();
            format!("  [{}]", items.join(", "))
        };
        let flags = if c.flags.is_empty() {
            String::new()
        } else {
            format!("  ({})", c.flags.join(", "))
        };
        outln!(
            "        {:<30} {:<5} {}  range {}…{} step {} default {}{menu}{flags}",
            c.name,
            format!("{:?}", c.kind).to_ascii_lowercase(),
            c.value_label(),
            c.min,
            c.max,
            c.step,
            c.default
        );
    }
}

fn list(a: CamerasArgs) -> CliResult {
    let specs: Vec<String> = if a.devices.is_empty() {
        device::nodes()
            .iter()
            .map(|p| p.display().to_string())
            .collect()
    } else {
        a.devices.clone()
    };
    let devices = describe_all(&specs)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&devices)?);
        return Ok(());
    }
    if devices.is_empty() {
        outln!("no V4L2 devices: /dev/video* is absent (connect the cameras, or check the driver)");
    }
    for d in &devices {
        print_device(d);
    }
    Ok(())
}

fn lock_cmd(a: LockArgs) -> CliResult {
    let setup = match &a.load {
        Some(p) => Some(Setup::parse(
            &std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?,
            &p.display().to_string(),
        )?),
        None => None,
    };
    let specs: Vec<String> = match (&setup, a.devices.is_empty()) {
        (Some(s), true) => s.cameras.iter().map(|c| c.path.clone()).collect(),
        (None, true) => return Err("name the devices to lock".into()),
        _ => a.devices.clone(),
    };
    let req = LockRequest {
        exposure: a.exposure,
        gain: a.gain,
        white_balance: a.white_balance,
        power_line: a.power_line,
    };
    let mut saved = Vec::new();
    let mut refused = 0;
    for spec in &specs {
        let d = describe(spec)?;
        let plan = match &setup {
            Some(s) => {
                let cam = s.find(&d).ok_or_else(|| {
                    format!(
                        "{}: not in the setup (matched by USB port {:?}, else node)",
                        d.label(),
                        d.bus
                    )
                })?;
                // ids are re-read from the device: the names are what the setup keeps
                cam.controls
                    .iter()
                    .map(|c| {
                        d.control(&c.name)
                            .map(|dc| lock::Setting {
                                name: c.name.clone(),
                                id: dc.id,
                                value: c.value,
                            })
                            .ok_or_else(|| format!("{}: has no control {}", d.label(), c.name))
                    })
                    .collect::<Result<Vec<_>, _>>()?
            }
            None => lock::plan(&d, &req)?,
        };
        outln!("{}:", d.label());
        if a.dry_run {
            for s in &plan {
                outln!("    would set {} = {}", s.name, s.value);
            }
            continue;
        }
        if !spec.starts_with("/dev/") {
            return Err(
                format!("{spec}: a recorded description cannot be locked (use --dry-run)").into(),
            );
        }
        let errors = device::apply(Path::new(spec), &plan, &d)?;
        let after = device::describe(Path::new(spec))?;
        let outcomes = lock::outcomes(&plan, &errors, &after);
        for o in &outcomes {
            let got = o.got.map_or("unreadable".into(), |v| v.to_string());
            match (&o.error, o.accepted()) {
                (Some(e), _) => outln!("    {} = {}: refused ({e}); now {got}", o.name, o.wanted),
                (None, true) => outln!("    {} = {}", o.name, o.wanted),
                (None, false) => outln!("    {} = {}: the driver set {got}", o.name, o.wanted),
            }
            if !o.accepted() {
                refused += 1;
            }
        }
        // what is saved is what the driver accepted
        saved.push(SavedCamera {
            path: d.path.clone(),
            card: d.card.clone(),
            bus: d.bus.clone(),
            controls: plan
                .iter()
                .zip(&outcomes)
                .filter_map(|(s, o)| {
                    o.got.map(|v| lock::Setting {
                        value: v,
                        ..s.clone()
                    })
                })
                .collect(),
        });
    }
    if let Some(p) = &a.save {
        if a.dry_run {
            return Err("--save needs the real devices (not --dry-run)".into());
        }
        let s = Setup {
            format: SETUP_FORMAT.into(),
            cameras: saved,
        };
        std::fs::write(p, serde_json::to_string_pretty(&s)?)
            .map_err(|e| format!("{}: {e}", p.display()))?;
        outln!("saved the setup to {}", p.display());
    }
    if refused > 0 {
        outln!("{refused} setting(s) were not accepted as asked: see above");
    }
    Ok(())
}

fn stage_cmd(a: StageArgs) -> CliResult {
    let rig = CameraRig::load(&a.calibration, Rig::default_actor().face_center())?;
    let devices = describe_all(&a.devices)?;
    if devices.len() != rig.len() {
        return Err(format!(
            "{} cameras given, the calibration {} has {} (give them in its camera order: {})",
            devices.len(),
            a.calibration,
            rig.len(),
            rig.cameras
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )
        .into());
    }
    let (w, h) = rig.view_size();
    let mut modes = stage::choose(&devices, w, h, a.fps)?;
    let setup = match &a.load {
        Some(p) => Some(Setup::parse(
            &std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?,
            &p.display().to_string(),
        )?),
        None => None,
    };
    for (m, d) in modes.iter_mut().zip(&devices) {
        let settings = match &setup {
            Some(s) => s
                .find(d)
                .ok_or_else(|| format!("{}: not in the setup {:?}", d.label(), a.load))?
                .controls
                .clone(),
            None => lock::plan(d, &LockRequest::default())?,
        };
        m.controls = settings.into_iter().map(|s| (s.name, s.value)).collect();
    }
    let text = stage::launch(&modes, &a.calibration);
    std::fs::write(&a.out, &text).map_err(|e| format!("{}: {e}", a.out.display()))?;
    for (m, d) in modes.iter().zip(&devices) {
        outln!(
            "{}: {} {}×{} at {}{}",
            d.label(),
            m.fourcc,
            m.width,
            m.height,
            m.interval.label(),
            if m.fourcc == "GREY" {
                " (GRAY8, no conversion)"
            } else {
                " (converted to GRAY8)"
            }
        );
    }
    outln!(
        "multicamsync timeout {} ms (1.5 frame periods); wrote {}: run it with `ferncap run {} model=actor.ferns`",
        stage::timeout_ns(modes[0].interval) as f64 / 1e6,
        a.out.display(),
        a.out.display()
    );
    Ok(())
}

pub fn run(a: CamerasArgs) -> CliResult {
    match a.command {
        Some(CamerasCommand::Lock(l)) => lock_cmd(l),
        Some(CamerasCommand::Stage(s)) => stage_cmd(s),
        None => list(a),
    }
}
