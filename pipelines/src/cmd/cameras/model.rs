//! What ferncap knows about a V4L2 camera, independent of how it was read (the `v4l` crate on
//! a live device, a recorded `v4l2-ctl --all --list-formats-ext` text, or `ferncap cameras
//! --json`): identity, pixel formats with their frame sizes and intervals, and controls.

use serde::{Deserialize, Serialize};

/// One V4L2 device.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// Device node (`/dev/video0`) or the file it was recorded in.
    pub path: String,
    pub card: String,
    pub bus: String,
    pub driver: String,
    /// Capability names (`video-capture`, `streaming`, …).
    #[serde(default)]
    pub capabilities: Vec<String>,
    #[serde(default)]
    pub formats: Vec<FormatInfo>,
    #[serde(default)]
    pub controls: Vec<ControlInfo>,
}

/// A pixel format and the frame sizes it offers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FormatInfo {
    /// V4L2 four-character code (`GREY`, `YUYV`, `MJPG`, …).
    pub fourcc: String,
    pub description: String,
    pub sizes: Vec<SizeInfo>,
}

/// A discrete frame size and its frame intervals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizeInfo {
    pub width: u32,
    pub height: u32,
    pub intervals: Vec<Interval>,
}

/// A frame interval in seconds, `num / den` (a rate of `den / num` frames per second).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Interval {
    pub num: u32,
    pub den: u32,
}

impl Interval {
    /// Reduced to lowest terms (so equal rates compare equal).
    pub fn reduced(self) -> Interval {
        fn gcd(a: u32, b: u32) -> u32 {
            if b == 0 { a } else { gcd(b, a % b) }
        }
        let g = gcd(self.num, self.den).max(1);
        Interval {
            num: self.num / g,
            den: self.den / g,
        }
    }

    /// Frames per second.
    pub fn fps(self) -> f64 {
        self.den as f64 / self.num.max(1) as f64
    }

    /// GStreamer caps framerate `den/num`.
    pub fn caps_rate(self) -> String {
        let r = self.reduced();
        format!("{}/{}", r.den, r.num)
    }

    /// "60 fps", "59.94 fps".
    pub fn label(self) -> String {
        let f = self.fps();
        if (f - f.round()).abs() < 1e-9 {
            format!("{} fps", f.round())
        } else {
            format!("{f:.2} fps")
        }
    }
}

/// Kinds of control the tools touch (others are listed as `other`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControlKind {
    Int,
    Bool,
    Menu,
    Button,
    Other,
}

/// One control, as V4L2 describes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlInfo {
    pub id: u32,
    /// Normalised name, as v4l2-ctl and v4l2src's extra-controls spell it
    /// (`exposure_time_absolute`).
    pub name: String,
    pub kind: ControlKind,
    pub min: i64,
    pub max: i64,
    pub step: u64,
    pub default: i64,
    /// Current value (`None` when it could not be read: write-only, a button).
    pub value: Option<i64>,
    /// Menu items: (value, label).
    #[serde(default)]
    pub menu: Vec<(i64, String)>,
    /// Flags such as `inactive`, `read-only`, `disabled`.
    #[serde(default)]
    pub flags: Vec<String>,
}

impl ControlInfo {
    /// The value's label: a menu item's name, else the number.
    pub fn value_label(&self) -> String {
        match self.value {
            None => "?".into(),
            Some(v) => match self.menu.iter().find(|(k, _)| *k == v) {
                Some((_, l)) => format!("{v} ({l})"),
                None => v.to_string(),
            },
        }
    }

    pub fn read_only(&self) -> bool {
        self.flags
            .iter()
            .any(|f| f == "read-only" || f == "disabled")
    }
}

impl DeviceInfo {
    pub fn control(&self, name: &str) -> Option<&ControlInfo> {
        self.controls.iter().find(|c| c.name == name)
    }

    /// The first of `names` the device has (drivers and kernel versions name some controls
    /// differently: `exposure_absolute` became `exposure_time_absolute`).
    pub fn control_any(&self, names: &[&str]) -> Option<&ControlInfo> {
        names.iter().find_map(|n| self.control(n))
    }

    /// A short identity for messages: path and card.
    pub fn label(&self) -> String {
        format!("{} ({})", self.path, self.card)
    }
}

/// A control name as v4l2-ctl prints it and v4l2src's `extra-controls` expects it: lower
/// case, every run of other characters one `_`, none at either end ("Exposure Time,
/// Absolute" → `exposure_time_absolute`).
pub fn normalize_control_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut gap = false;
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            if gap && !out.is_empty() {
                out.push('_');
            }
            gap = false;
            out.push(c.to_ascii_lowercase());
        } else {
            gap = true;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_rates() {
        assert_eq!(
            normalize_control_name("Exposure Time, Absolute"),
            "exposure_time_absolute"
        );
        assert_eq!(
            normalize_control_name(" White Balance (Automatic) "),
            "white_balance_automatic"
        );
        let i = Interval { num: 2, den: 120 };
        assert_eq!(i.reduced(), Interval { num: 1, den: 60 });
        assert_eq!(i.caps_rate(), "60/1");
        assert_eq!(i.label(), "60 fps");
        assert_eq!(
            Interval {
                num: 1001,
                den: 60000
            }
            .label(),
            "59.94 fps"
        );
    }
}
