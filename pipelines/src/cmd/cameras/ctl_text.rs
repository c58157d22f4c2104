//! Recorded device descriptions: the text of `v4l2-ctl -d DEV --all --list-formats-ext`.
//!
//! Recognised: the driver info (driver, card, bus, device caps), every control line
//! (`name 0xID (type) : min=… max=… step=… default=… value=… flags=…` and its menu items),
//! and the format list (`[i]: 'FOURCC' (description)`, `Size: Discrete WxH`, `Interval:
//! Discrete 0.017s (60.000 fps)`). v4l2-ctl prints rates rounded to 1/1000 fps; they are read
//! back as `1000 / round(1000 · fps)` seconds. Stepwise sizes are skipped.

use super::model::{ControlInfo, ControlKind, DeviceInfo, FormatInfo, Interval, SizeInfo};

fn field(line: &str, key: &str) -> Option<String> {
    let (k, v) = line.split_once(':')?;
    (k.trim() == key).then(|| v.trim().to_string())
}

/// Parses a control line; `None` when the line is not one.
fn control_line(line: &str) -> Option<ControlInfo> {
    let (head, tail) = line.split_once(" : ")?;
    let mut parts = head.split_whitespace();
    let name = parts.next()?;
    let id = parts.next()?.strip_prefix("0x")?;
    let id = u32::from_str_radix(id, 16).ok()?;
    let kind = parts.next()?.trim_matches(|c| c == '(' || c == ')');
    let kind = match kind {
        "int" | "int64" => ControlKind::Int,
        "bool" => ControlKind::Bool,
        "menu" | "intmenu" => ControlKind::Menu,
        "button" => ControlKind::Button,
        _ => ControlKind::Other,
    };
    let mut c = ControlInfo {
        id,
        name: name.to_string(),
        kind,
        min: 0,
        max: if kind == ControlKind::Bool { 1 } else { 0 },
        step: 1,
        default: 0,
        value: None,
        menu: Vec::new(),
        flags: Vec::new(),
    };
    for kv in tail.split_whitespace() {
        let Some((k, v)) = kv.split_once('=') else {
            continue;
        };
        let num = v.parse::<i64>().ok();
        match (k, num) {
            ("min", Some(n)) => c.min = n,
            ("max", Some(n)) => c.max = n,
            ("step", Some(n)) => c.step = n.max(0) as u64,
            ("default", Some(n)) => c.default = n,
            ("value", Some(n)) => c.value = Some(n),
            ("flags", _) => c.flags = v.split(',').map(|f| f.replace('_', "-")).collect(),
            _ => {}
        }
    }
    Some(c)
}

/// A menu item line (`1: Manual Mode`) under a menu control.
fn menu_line(line: &str) -> Option<(i64, String)> {
    let (k, v) = line.trim().split_once(": ")?;
    Some((k.trim().parse().ok()?, v.trim().to_string()))
}

/// `Interval: Discrete 0.017s (60.000 fps)` → 1000/60000 s.
fn interval_line(line: &str) -> Option<Interval> {
    let rest = line.trim().strip_prefix("Interval: Discrete")?;
    let open = rest.find('(')?;
    let fps: f64 = rest[open + 1..].split_whitespace().next()?.parse().ok()?;
    if !(fps > 0.0 && fps < 10_000.0) {
        return None;
    }
    Some(
        Interval {
            num: 1000,
            den: (fps * 1000.0).round() as u32,
        }
        .reduced(),
    )
}

/// Parses a recorded description; `path` names it in messages and in the result.
pub fn parse(text: &str, path: &str) -> Result<DeviceInfo, String> {
    let mut d = DeviceInfo {
        path: path.to_string(),
        card: String::new(),
        bus: String::new(),
        driver: String::new(),
        capabilities: Vec::new(),
        formats: Vec::new(),
        controls: Vec::new(),
    };
    let mut in_caps = false;
    let mut in_device_caps = false;
    for line in text.lines() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        if let Some(v) = field(line, "Driver name") {
            d.driver = v;
            continue;
        }
        if let Some(v) = field(line, "Card type") {
            d.card = v;
            continue;
        }
        if let Some(v) = field(line, "Bus info") {
            d.bus = v;
            continue;
        }
        if field(line, "Capabilities").is_some() && !in_caps {
            in_caps = true;
            continue;
        }
        if field(line, "Device Caps").is_some() {
            in_device_caps = true;
            d.capabilities.clear();
            continue;
        }
        if (in_caps || in_device_caps) && line.starts_with("\t\t") && !t.contains(':') {
            let cap = t.to_ascii_lowercase().replace(' ', "-");
            if in_device_caps || !d.capabilities.contains(&cap) {
                d.capabilities.push(cap);
            }
            continue;
        }
        if !line.starts_with("\t\t") {
            in_caps = in_caps && line.starts_with('\t');
            in_device_caps = false;
        }
        if let Some(c) = control_line(line) {
            d.controls.push(c);
            continue;
        }
        if let Some(rest) = t.strip_prefix('[')
            && let Some((_, rest)) = rest.split_once("]: '")
            && let Some((fourcc, rest)) = rest.split_once('\'')
        {
            d.formats.push(FormatInfo {
                fourcc: fourcc.to_string(),
                description: rest
                    .trim()
                    .trim_matches(|c| c == '(' || c == ')')
                    .to_string(),
                sizes: Vec::new(),
            });
            continue;
        }
        if let Some(size) = t.strip_prefix("Size: Discrete ") {
            let (w, h) = size
                .split_once('x')
                .ok_or_else(|| format!("{path}: cannot read the size {size:?}"))?;
            let (w, h) = (w.trim().parse(), h.trim().parse());
            let (Ok(width), Ok(height)) = (w, h) else {
                return Err(format!("{path}: cannot read the size {size:?}"));
            };
            let f = d
                .formats
                .last_mut()
                .ok_or_else(|| format!("{path}: a size before any format"))?;
            f.sizes.push(SizeInfo {
                width,
                height,
                intervals: Vec::new(),
            });
            continue;
        }
        if t.starts_with("Interval: Discrete") {
            let i = interval_line(t).ok_or_else(|| format!("{path}: cannot read {t:?}"))?;
            let s = d
                .formats
                .last_mut()
                .and_then(|f| f.sizes.last_mut())
                .ok_or_else(|| format!("{path}: an interval before any size"))?;
            s.intervals.push(i);
            continue;
        }
        if let Some(item) = menu_line(line)
            && let Some(c) = d.controls.last_mut()
            && c.kind == ControlKind::Menu
        {
            c.menu.push(item);
        }
    }
    if d.driver.is_empty() && d.card.is_empty() {
        return Err(format!(
            "{path}: not a `v4l2-ctl --all --list-formats-ext` description (no Driver Info)"
        ));
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn fixture(name: &str) -> DeviceInfo {
        let path = format!("{}/fixtures/v4l2/{name}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        parse(&text, &path).unwrap()
    }

    #[test]
    fn reads_identity_formats_and_controls() {
        let d = fixture("c920.txt");
        assert_eq!(d.driver, "uvcvideo");
        assert_eq!(d.card, "HD Pro Webcam C920");
        assert_eq!(d.bus, "usb-0000:00:14.0-3");
        assert_eq!(
            d.capabilities,
            vec!["video-capture", "streaming", "extended-pix-format"]
        );
        assert_eq!(d.formats.len(), 2);
        assert_eq!(d.formats[1].fourcc, "MJPG");
        let hd = &d.formats[1].sizes[1];
        assert_eq!((hd.width, hd.height), (1280, 720));
        assert_eq!(hd.intervals[0], Interval { num: 1, den: 30 });
        assert_eq!(
            d.formats[0].sizes[1].intervals[1],
            Interval { num: 2, den: 15 }
        );
        let ae = d.control("auto_exposure").unwrap();
        assert_eq!(ae.kind, ControlKind::Menu);
        assert_eq!(ae.value, Some(3));
        assert_eq!(
            ae.menu,
            vec![
                (1, "Manual Mode".into()),
                (3, "Aperture Priority Mode".into())
            ]
        );
        let e = d.control("exposure_time_absolute").unwrap();
        assert_eq!((e.min, e.max, e.value), (3, 2047, Some(333)));
        assert_eq!(e.flags, vec!["inactive"]);
        assert_eq!(d.control("gain").unwrap().value, Some(31));
        let pl = d.control("power_line_frequency").unwrap();
        assert_eq!(pl.value_label(), "2 (60 Hz)");
        assert_eq!(pl.menu.len(), 3);
        let g = fixture("ov9281-left.txt");
        assert_eq!(g.formats[1].fourcc, "GREY");
        assert_eq!(g.formats[1].sizes.len(), 3);
        assert!(parse("hello", "x").unwrap_err().contains("no Driver Info"));
    }
}
