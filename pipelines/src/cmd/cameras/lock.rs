//! Locking a camera's exposure: which controls to set, in which order, and what the driver
//! accepted.
//!
//! The regressor is trained for a fixed exposure, so auto-exposure, auto-gain and auto white
//! balance must be off, and a camera must not lower its frame rate in the dark
//! (`exposure_dynamic_framerate`). The auto modes are turned off first (a driver refuses a
//! manual exposure while the auto mode is on), then the values are set: the ones asked for,
//! else the camera's current ones. Drivers of different ages name some controls differently;
//! both names are tried.

use serde::{Deserialize, Serialize};

use super::model::{ControlInfo, ControlKind, DeviceInfo};

/// What `ferncap cameras lock` is asked to fix.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LockRequest {
    /// Exposure, in the driver's unit (`exposure_time_absolute`: 100 µs).
    pub exposure: Option<i64>,
    pub gain: Option<i64>,
    /// White balance temperature, K.
    pub white_balance: Option<i64>,
    /// Mains frequency for anti-flicker: 0 (off), 50 or 60.
    pub power_line: Option<u32>,
}

/// One control to set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setting {
    pub name: String,
    pub id: u32,
    pub value: i64,
}

const AUTO_EXPOSURE: &[&str] = &["auto_exposure", "exposure_auto"];
const EXPOSURE: &[&str] = &["exposure_time_absolute", "exposure_absolute", "exposure"];
const DYNAMIC_RATE: &[&str] = &["exposure_dynamic_framerate", "exposure_auto_priority"];
const AUTO_WB: &[&str] = &["white_balance_automatic", "white_balance_temperature_auto"];
const WB: &[&str] = &["white_balance_temperature"];
const AUTO_GAIN: &[&str] = &["gain_automatic", "autogain"];
const GAIN: &[&str] = &["gain", "analogue_gain"];
const POWER_LINE: &[&str] = &["power_line_frequency"];

/// The names of every control a lock sets (what `ferncap cameras` shows first).
pub const LOCK_CONTROLS: &[&[&str]] = &[
    AUTO_EXPOSURE,
    EXPOSURE,
    DYNAMIC_RATE,
    AUTO_GAIN,
    GAIN,
    AUTO_WB,
    WB,
    POWER_LINE,
];

fn checked(d: &DeviceInfo, c: &ControlInfo, v: i64, what: &str) -> Result<Setting, String> {
    if c.read_only() {
        return Err(format!("{}: {} is read-only", d.label(), c.name));
    }
    if v < c.min || v > c.max {
        return Err(format!(
            "{}: {what} {v} is outside {}'s range {}…{}",
            d.label(),
            c.name,
            c.min,
            c.max
        ));
    }
    if c.kind == ControlKind::Int && c.step > 1 && (v - c.min) % c.step as i64 != 0 {
        return Err(format!(
            "{}: {what} {v} is not on {}'s step of {} from {}",
            d.label(),
            c.name,
            c.step,
            c.min
        ));
    }
    Ok(Setting {
        name: c.name.clone(),
        id: c.id,
        value: v,
    })
}

/// The menu value whose label contains `word` (case-insensitive).
fn menu_value(c: &ControlInfo, word: &str) -> Option<i64> {
    let w = word.to_ascii_lowercase();
    c.menu
        .iter()
        .find(|(_, l)| l.to_ascii_lowercase().contains(&w))
        .map(|(v, _)| *v)
}

/// The controls to set on `d`, in order. Errors name the device, the control and its range.
pub fn plan(d: &DeviceInfo, req: &LockRequest) -> Result<Vec<Setting>, String> {
    let mut out = Vec::new();
    let current = |c: &ControlInfo| c.value.unwrap_or(c.default);
    if let Some(c) = d.control_any(AUTO_EXPOSURE) {
        let manual = match c.kind {
            ControlKind::Menu => menu_value(c, "manual").ok_or_else(|| {
                format!(
                    "{}: {} has no manual mode (items: {:?})",
                    d.label(),
                    c.name,
                    c.menu
                )
            })?,
            _ => 0,
        };
        out.push(checked(d, c, manual, "manual exposure")?);
    }
    if let Some(c) = d.control_any(DYNAMIC_RATE) {
        out.push(checked(d, c, 0, "fixed frame rate")?);
    }
    match (d.control_any(EXPOSURE), req.exposure) {
        (Some(c), e) => out.push(checked(d, c, e.unwrap_or(current(c)), "exposure")?),
        (None, Some(_)) => return Err(format!("{} has no exposure control", d.label())),
        (None, None) => {}
    }
    if let Some(c) = d.control_any(AUTO_GAIN) {
        out.push(checked(d, c, 0, "manual gain")?);
    }
    match (d.control_any(GAIN), req.gain) {
        (Some(c), g) => out.push(checked(d, c, g.unwrap_or(current(c)), "gain")?),
        (None, Some(_)) => return Err(format!("{} has no gain control", d.label())),
        (None, None) => {}
    }
    if let Some(c) = d.control_any(AUTO_WB) {
        out.push(checked(d, c, 0, "manual white balance")?);
    }
    match (d.control_any(WB), req.white_balance) {
        (Some(c), k) => out.push(checked(d, c, k.unwrap_or(current(c)), "white balance")?),
        (None, Some(_)) => {
            return Err(format!(
                "{} has no white balance temperature control",
                d.label()
            ));
        }
        (None, None) => {}
    }
    if let Some(hz) = req.power_line {
        let c = d
            .control_any(POWER_LINE)
            .ok_or_else(|| format!("{} has no power_line_frequency control", d.label()))?;
        let word = match hz {
            0 => "disabled",
            50 => "50",
            60 => "60",
            _ => return Err(format!("--power-line {hz}: expected 0, 50 or 60")),
        };
        let v = menu_value(c, word).ok_or_else(|| {
            format!(
                "{}: power_line_frequency has no {word} setting (items: {:?})",
                d.label(),
                c.menu
            )
        })?;
        out.push(checked(d, c, v, "power line frequency")?);
    }
    Ok(out)
}

/// What a driver did with one setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub name: String,
    pub wanted: i64,
    /// Read back after setting; `None` when it cannot be read.
    pub got: Option<i64>,
    /// Why setting it failed, if it did.
    pub error: Option<String>,
}

impl Outcome {
    pub fn accepted(&self) -> bool {
        self.error.is_none() && self.got == Some(self.wanted)
    }
}

/// Compares a plan with the device read back after applying it.
pub fn outcomes(plan: &[Setting], errors: &[Option<String>], after: &DeviceInfo) -> Vec<Outcome> {
    plan.iter()
        .zip(errors.iter().chain(std::iter::repeat(&None)))
        .map(|(s, e)| Outcome {
            name: s.name.clone(),
            wanted: s.value,
            got: after.control(&s.name).and_then(|c| c.value),
            error: e.clone(),
        })
        .collect()
}

/// A saved camera setup (`--save` / `--load`): for each camera, its identity and the
/// controls to set, in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    /// `ferncap-cameras-1`.
    pub format: String,
    pub cameras: Vec<SavedCamera>,
}

pub const SETUP_FORMAT: &str = "ferncap-cameras-1";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedCamera {
    pub path: String,
    pub card: String,
    pub bus: String,
    pub controls: Vec<Setting>,
}

impl Setup {
    pub fn parse(text: &str, what: &str) -> Result<Setup, String> {
        let s: Setup = serde_json::from_str(text)
            .map_err(|e| format!("{what}: not a camera setup file: {e}"))?;
        if s.format != SETUP_FORMAT {
            return Err(format!(
                "{what}: format {:?}, this ferncap reads {SETUP_FORMAT:?}",
                s.format
            ));
        }
        Ok(s)
    }

    /// The saved camera for `d`: the same bus (USB port) first, else the same node and card.
    pub fn find(&self, d: &DeviceInfo) -> Option<&SavedCamera> {
        self.cameras
            .iter()
            .find(|c| !c.bus.is_empty() && c.bus == d.bus && c.card == d.card)
            .or_else(|| {
                self.cameras
                    .iter()
                    .find(|c| c.path == d.path && c.card == d.card)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::cameras::ctl_text::parse;

    fn fixture(name: &str) -> DeviceInfo {
        let path = format!("{}/fixtures/v4l2/{name}", env!("CARGO_MANIFEST_DIR"));
        parse(&std::fs::read_to_string(&path).unwrap(), &path).unwrap()
    }

    fn names(p: &[Setting]) -> Vec<(&str, i64)> {
        p.iter().map(|s| (s.name.as_str(), s.value)).collect()
    }

    #[test]
    fn auto_modes_go_off_first_and_values_are_checked() {
        let c920 = fixture("c920.txt");
        let req = LockRequest {
            exposure: Some(120),
            power_line: Some(50),
            ..LockRequest::default()
        };
        let p = plan(&c920, &req).unwrap();
        assert_eq!(
            names(&p),
            vec![
                ("auto_exposure", 1),
                ("exposure_dynamic_framerate", 0),
                ("exposure_time_absolute", 120),
                ("gain", 31),
                ("white_balance_automatic", 0),
                ("white_balance_temperature", 3750),
                ("power_line_frequency", 1),
            ]
        );
        let e = plan(
            &c920,
            &LockRequest {
                exposure: Some(5000),
                ..LockRequest::default()
            },
        )
        .unwrap_err();
        assert!(
            e.contains("exposure 5000 is outside exposure_time_absolute's range 3…2047"),
            "{e}"
        );
        let e = plan(
            &c920,
            &LockRequest {
                power_line: Some(55),
                ..LockRequest::default()
            },
        )
        .unwrap_err();
        assert!(e.contains("expected 0, 50 or 60"), "{e}");
        // a mono camera without white balance
        let mono = fixture("ov9281-left.txt");
        let p = plan(&mono, &LockRequest::default()).unwrap();
        assert_eq!(
            names(&p),
            vec![
                ("auto_exposure", 1),
                ("exposure_time_absolute", 157),
                ("gain", 0)
            ]
        );
        let e = plan(
            &mono,
            &LockRequest {
                white_balance: Some(4000),
                ..LockRequest::default()
            },
        )
        .unwrap_err();
        assert!(e.contains("no white balance"), "{e}");
    }

    #[test]
    fn read_back_reports_what_the_driver_accepted() {
        let before = fixture("c920.txt");
        let p = plan(
            &before,
            &LockRequest {
                exposure: Some(121),
                ..LockRequest::default()
            },
        )
        .unwrap();
        // the driver rounded the exposure to 120 and refused nothing else
        let mut after = before.clone();
        for s in &p {
            if let Some(c) = after.controls.iter_mut().find(|c| c.name == s.name) {
                c.value = Some(if s.name == "exposure_time_absolute" {
                    120
                } else {
                    s.value
                });
            }
        }
        let o = outcomes(&p, &[], &after);
        let bad: Vec<_> = o.iter().filter(|o| !o.accepted()).collect();
        assert_eq!(bad.len(), 1);
        assert_eq!((bad[0].wanted, bad[0].got), (121, Some(120)));
    }

    #[test]
    fn setups_round_trip_and_match_cameras_by_port() {
        let d = fixture("ov9281-right.txt");
        let s = Setup {
            format: SETUP_FORMAT.into(),
            cameras: vec![SavedCamera {
                path: "/dev/video4".into(),
                card: d.card.clone(),
                bus: d.bus.clone(),
                controls: plan(&d, &LockRequest::default()).unwrap(),
            }],
        };
        let text = serde_json::to_string_pretty(&s).unwrap();
        let back = Setup::parse(&text, "setup.json").unwrap();
        assert_eq!(back, s);
        // found by its USB port although it is a different node now
        assert!(back.find(&d).is_some());
        assert!(back.find(&fixture("ov9281-left.txt")).is_none());
        assert!(
            Setup::parse("{\"format\":\"x\",\"cameras\":[]}", "f")
                .unwrap_err()
                .contains("ferncap-cameras-1")
        );
    }
}
