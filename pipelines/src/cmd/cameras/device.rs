//! Live V4L2 devices through the `v4l` crate: discovery, description, setting controls.
//!
//! Everything here needs a real `/dev/video*` node; the logic that decides what to do with a
//! description is in the other modules and is tested on recorded ones.

use std::path::{Path, PathBuf};

use v4l::video::Capture;

use super::lock::Setting;
use super::model::{ControlInfo, ControlKind, DeviceInfo, FormatInfo, Interval, SizeInfo};

/// The V4L2 device nodes, in order.
pub fn nodes() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = v4l::context::enum_devices()
        .iter()
        .map(|n| n.path().to_path_buf())
        .collect();
    v.sort();
    v
}

fn flag_names(debug: &str) -> Vec<String> {
    debug
        .split('|')
        .map(|s| s.trim().to_ascii_lowercase().replace('_', "-"))
        .filter(|s| !s.is_empty() && s != "(empty)")
        .collect()
}

/// Reads a device's identity, formats (discrete sizes and intervals) and controls.
pub fn describe(path: &Path) -> Result<DeviceInfo, String> {
    let label = path.display().to_string();
    // v4l's string conversions unwrap; a driver with a non-UTF-8 name must not take the
    // command down with it.
    std::panic::catch_unwind(|| describe_inner(path)).unwrap_or_else(|_| {
        Err(format!(
            "{label}: the driver returned an unreadable description"
        ))
    })
}

fn describe_inner(path: &Path) -> Result<DeviceInfo, String> {
    let label = path.display().to_string();
    let io = |what: &str, e: std::io::Error| format!("{label}: {what}: {e}");
    let dev = v4l::Device::with_path(path).map_err(|e| io("cannot open", e))?;
    let caps = dev
        .query_caps()
        .map_err(|e| io("cannot query capabilities", e))?;
    let mut formats = Vec::new();
    // Devices without capture (metadata nodes) have no formats: that is not an error.
    for f in dev.enum_formats().unwrap_or_default() {
        let fourcc = f.fourcc.str().unwrap_or("????").to_string();
        let mut sizes = Vec::new();
        for s in dev.enum_framesizes(f.fourcc).unwrap_or_default() {
            let v4l::framesize::FrameSizeEnum::Discrete(d) = s.size else {
                continue;
            };
            let mut intervals = Vec::new();
            for i in dev
                .enum_frameintervals(f.fourcc, d.width, d.height)
                .unwrap_or_default()
            {
                if let v4l::frameinterval::FrameIntervalEnum::Discrete(fr) = i.interval
                    && fr.numerator > 0
                    && fr.denominator > 0
                {
                    intervals.push(
                        Interval {
                            num: fr.numerator,
                            den: fr.denominator,
                        }
                        .reduced(),
                    );
                }
            }
            sizes.push(SizeInfo {
                width: d.width,
                height: d.height,
                intervals,
            });
        }
        formats.push(FormatInfo {
            fourcc,
            description: f.description,
            sizes,
        });
    }
    let mut controls = Vec::new();
    for c in dev.query_controls().unwrap_or_default() {
        use v4l::control::Type;
        let kind = match c.typ {
            Type::Integer | Type::Integer64 => ControlKind::Int,
            Type::Boolean => ControlKind::Bool,
            Type::Menu | Type::IntegerMenu => ControlKind::Menu,
            Type::Button => ControlKind::Button,
            Type::CtrlClass => continue,
            _ => ControlKind::Other,
        };
        let value = match dev.control(c.id).map(|v| v.value) {
            Ok(v4l::control::Value::Integer(v)) => Some(v),
            Ok(v4l::control::Value::Boolean(b)) => Some(i64::from(b)),
            _ => None,
        };
        let menu = c
            .items
            .as_ref()
            .map(|items| {
                items
                    .iter()
                    .map(|(k, item)| (i64::from(*k), item.to_string()))
                    .collect()
            })
            .unwrap_or_default();
        controls.push(ControlInfo {
            id: c.id,
            name: super::model::normalize_control_name(&c.name),
            kind,
            min: c.minimum,
            max: c.maximum,
            step: c.step,
            default: c.default,
            value,
            menu,
            flags: flag_names(&format!("{:?}", c.flags)),
        });
    }
    Ok(DeviceInfo {
        path: label,
        card: caps.card,
        bus: caps.bus,
        driver: caps.driver,
        capabilities: flag_names(&format!("{:?}", caps.capabilities)),
        formats,
        controls,
    })
}

/// Sets the controls in order, one at a time (a failure does not stop the rest); the error
/// of each, if any.
pub fn apply(
    path: &Path,
    settings: &[Setting],
    d: &DeviceInfo,
) -> Result<Vec<Option<String>>, String> {
    let label = path.display().to_string();
    let dev = v4l::Device::with_path(path).map_err(|e| format!("{label}: cannot open: {e}"))?;
    Ok(settings
        .iter()
        .map(|s| {
            let value = match d.control(&s.name).map(|c| c.kind) {
                Some(ControlKind::Bool) => v4l::control::Value::Boolean(s.value != 0),
                _ => v4l::control::Value::Integer(s.value),
            };
            dev.set_control(v4l::control::Control { id: s.id, value })
                .err()
                .map(|e| e.to_string())
        })
        .collect())
}
