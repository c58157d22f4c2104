//! oscsink under gst_check::Harness: state lines in, OSC datagrams out to a local UDP socket.

use std::net::UdpSocket;
use std::sync::Once;
use std::time::Duration;

use ferncap_core::state::StateRecord;
use glam::{Quat, Vec3};
use gst::glib;
use gst::prelude::*;
use gst_check::Harness;
use rosc::{OscMessage, OscPacket, OscType};

const CAPS: &str = "application/x-ferncap-state";
const MAX_DATAGRAM: usize = 1200;

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

/// ferncap rig names (the 52 ARKit shapes, `browInnerUp` split as ICT does) and the
/// PerfectSync names a VMC receiver must get.
const NAMES: [(&str, &str); 53] = [
    ("browDown_L", "BrowDownLeft"),
    ("browDown_R", "BrowDownRight"),
    ("browInnerUp_L", "BrowInnerUpLeft"),
    ("browInnerUp_R", "BrowInnerUpRight"),
    ("browOuterUp_L", "BrowOuterUpLeft"),
    ("browOuterUp_R", "BrowOuterUpRight"),
    ("cheekPuff", "CheekPuff"),
    ("cheekSquint_L", "CheekSquintLeft"),
    ("cheekSquint_R", "CheekSquintRight"),
    ("eyeBlink_L", "EyeBlinkLeft"),
    ("eyeBlink_R", "EyeBlinkRight"),
    ("eyeLookDown_L", "EyeLookDownLeft"),
    ("eyeLookDown_R", "EyeLookDownRight"),
    ("eyeLookIn_L", "EyeLookInLeft"),
    ("eyeLookIn_R", "EyeLookInRight"),
    ("eyeLookOut_L", "EyeLookOutLeft"),
    ("eyeLookOut_R", "EyeLookOutRight"),
    ("eyeLookUp_L", "EyeLookUpLeft"),
    ("eyeLookUp_R", "EyeLookUpRight"),
    ("eyeSquint_L", "EyeSquintLeft"),
    ("eyeSquint_R", "EyeSquintRight"),
    ("eyeWide_L", "EyeWideLeft"),
    ("eyeWide_R", "EyeWideRight"),
    ("jawForward", "JawForward"),
    ("jawLeft", "JawLeft"),
    ("jawOpen", "JawOpen"),
    ("jawRight", "JawRight"),
    ("mouthClose", "MouthClose"),
    ("mouthDimple_L", "MouthDimpleLeft"),
    ("mouthDimple_R", "MouthDimpleRight"),
    ("mouthFrown_L", "MouthFrownLeft"),
    ("mouthFrown_R", "MouthFrownRight"),
    ("mouthFunnel", "MouthFunnel"),
    ("mouthLeft", "MouthLeft"),
    ("mouthLowerDown_L", "MouthLowerDownLeft"),
    ("mouthLowerDown_R", "MouthLowerDownRight"),
    ("mouthPress_L", "MouthPressLeft"),
    ("mouthPress_R", "MouthPressRight"),
    ("mouthPucker", "MouthPucker"),
    ("mouthRight", "MouthRight"),
    ("mouthRollLower", "MouthRollLower"),
    ("mouthRollUpper", "MouthRollUpper"),
    ("mouthShrugLower", "MouthShrugLower"),
    ("mouthShrugUpper", "MouthShrugUpper"),
    ("mouthSmile_L", "MouthSmileLeft"),
    ("mouthSmile_R", "MouthSmileRight"),
    ("mouthStretch_L", "MouthStretchLeft"),
    ("mouthStretch_R", "MouthStretchRight"),
    ("mouthUpperUp_L", "MouthUpperUpLeft"),
    ("mouthUpperUp_R", "MouthUpperUpRight"),
    ("noseSneer_L", "NoseSneerLeft"),
    ("noseSneer_R", "NoseSneerRight"),
    ("tongueOut", "TongueOut"),
];

fn yaw(deg: f32) -> [f32; 4] {
    Quat::from_rotation_y(deg.to_radians()).to_array()
}

/// A state with the 53 names; weight i of frame f is (i + f) / 100.
fn record(frame: u64, pts_ns: Option<u64>) -> StateRecord {
    StateRecord {
        frame,
        pts_ns,
        timecode: None,
        weights: NAMES
            .iter()
            .enumerate()
            .map(|(i, (n, _))| (n.to_string(), (i as f32 + frame as f32) / 100.0))
            .collect(),
        rotation: yaw(30.0),
        translation_mm: [10.0, -20.0, 30.0],
        confidence: 0.875,
        tracking: true,
    }
}

fn buffer(rec: &StateRecord, pts_ns: Option<u64>) -> gst::Buffer {
    let mut b = gst::Buffer::from_slice(rec.to_line().into_bytes());
    if let Some(p) = pts_ns {
        b.get_mut()
            .unwrap()
            .set_pts(gst::ClockTime::from_nseconds(p));
    }
    b
}

struct Rig {
    h: Harness,
    bus: gst::Bus,
    rx: UdpSocket,
}

impl Rig {
    fn element(&self) -> gst::Element {
        self.h.element().unwrap()
    }

    fn push(&mut self, rec: &StateRecord, pts_ns: Option<u64>) {
        assert_eq!(self.h.push(buffer(rec, pts_ns)), Ok(gst::FlowSuccess::Ok));
    }

    fn counter(&self, name: &str) -> u64 {
        self.element().property::<u64>(name)
    }

    /// Every datagram waiting on the receiver: (size, messages). Each must be a bundle.
    fn receive(&self) -> Vec<(usize, Vec<OscMessage>)> {
        let mut out = Vec::new();
        let mut buf = vec![0u8; 65536];
        self.rx
            .set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        while let Ok(n) = self.rx.recv(&mut buf) {
            let (rest, packet) = rosc::decoder::decode_udp(&buf[..n]).expect("valid OSC");
            assert!(rest.is_empty());
            let OscPacket::Bundle(b) = packet else {
                panic!("datagram is not a bundle: {packet:?}")
            };
            assert_eq!((b.timetag.seconds, b.timetag.fractional), (0, 1));
            let msgs = b
                .content
                .into_iter()
                .map(|p| match p {
                    OscPacket::Message(m) => m,
                    OscPacket::Bundle(_) => panic!("nested bundle"),
                })
                .collect();
            out.push((n, msgs));
        }
        out
    }

    fn messages(&self) -> Vec<OscMessage> {
        let datagrams = self.receive();
        for (n, _) in &datagrams {
            assert!(*n <= MAX_DATAGRAM, "datagram of {n} bytes");
        }
        datagrams.into_iter().flat_map(|(_, m)| m).collect()
    }

    fn bus_messages(&self, t: gst::MessageType) -> Vec<gst::Message> {
        self.bus
            .iter()
            .filter(|m| m.type_() == t)
            .collect::<Vec<_>>()
    }
}

/// A harnessed oscsink sending to a fresh local socket, with `props` set before it starts.
fn rig(props: &[(&str, &str)]) -> Rig {
    init();
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().unwrap().port();
    let mut h = Harness::new("oscsink");
    let el = h.element().unwrap();
    // Harness::new started the element with the defaults: configure, then restart.
    el.set_state(gst::State::Null).unwrap();
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    el.set_property("host", "127.0.0.1");
    el.set_property("port", u32::from(port));
    for (k, v) in props {
        el.set_property_from_str(k, v);
    }
    el.set_state(gst::State::Playing).unwrap();
    assert!(h.push_event(gst::event::StreamStart::new("oscsink-test")));
    h.set_src_caps_str(CAPS);
    Rig { h, bus, rx }
}

fn float(a: &OscType) -> f32 {
    match a {
        OscType::Float(v) => *v,
        other => panic!("expected a float, got {other:?}"),
    }
}

fn string(a: &OscType) -> &str {
    match a {
        OscType::String(s) => s,
        other => panic!("expected a string, got {other:?}"),
    }
}

/// Splits a VMC stream into frames, each ending with `/VMC/Ext/T`.
fn vmc_frames(msgs: Vec<OscMessage>) -> Vec<Vec<OscMessage>> {
    let mut frames = vec![];
    let mut cur = vec![];
    for m in msgs {
        let end = m.addr == "/VMC/Ext/T";
        cur.push(m);
        if end {
            frames.push(std::mem::take(&mut cur));
        }
    }
    assert!(cur.is_empty(), "trailing messages without /VMC/Ext/T");
    frames
}

#[test]
fn defaults_and_descriptions() {
    init();
    let el = gst::ElementFactory::make("oscsink").build().unwrap();
    assert_eq!(el.property::<String>("host"), "127.0.0.1");
    assert_eq!(el.property::<u32>("port"), 39539);
    let v = el.property_value("protocol");
    let (_, ev) = glib::EnumValue::from_value(&v).unwrap();
    assert_eq!(ev.nick(), "vmc");
    assert_eq!(el.property::<Option<String>>("mapping"), None);
    assert_eq!(el.property::<u32>("bundle-size"), 1200);
    assert!(el.property::<bool>("send-pose"));
    assert!(
        el.property::<bool>("sync"),
        "streams in real time by default"
    );
    assert_eq!(el.property::<u64>("sent"), 0);
    assert_eq!(el.property::<u64>("send-errors"), 0);
    let v = el.property_value("on-loss");
    assert_eq!(glib::EnumValue::from_value(&v).unwrap().1.nick(), "ease");
    assert_eq!(el.property::<f64>("ease-time"), 1.0);
    assert_eq!(el.property::<u64>("held"), 0);
    el.set_property_from_str("protocol", "raw");
    let v = el.property_value("protocol");
    assert_eq!(glib::EnumValue::from_value(&v).unwrap().1.nick(), "raw");

    let factory = el.factory().unwrap();
    let desc = factory.description();
    assert!(desc.contains("OSC") && desc.contains("VMC"), "{desc}");
    for name in [
        "host",
        "port",
        "protocol",
        "mapping",
        "bundle-size",
        "send-pose",
        "names-interval",
        "on-loss",
        "ease-time",
        "held",
        "sent",
        "send-errors",
    ] {
        let p = el.find_property(name).unwrap();
        let blurb = p.blurb().unwrap_or_default();
        assert!(blurb.len() > 40, "{name}: {blurb:?}");
        assert_ne!(blurb, p.nick());
    }
    assert!(
        !el.find_property("sent")
            .unwrap()
            .flags()
            .contains(glib::ParamFlags::WRITABLE)
    );
}

#[test]
fn vmc_frames_carry_every_blendshape_and_the_converted_pose() {
    let mut r = rig(&[]);
    let pts = [0u64, 33_333_333, 66_666_667];
    for (f, &p) in pts.iter().enumerate() {
        r.push(&record(f as u64, None), Some(p));
    }
    let datagrams = r.receive();
    assert!(datagrams.iter().all(|(n, _)| *n <= MAX_DATAGRAM));
    // 53 blendshapes do not fit one 1,200-byte datagram: several per frame.
    assert!(
        datagrams.len() >= 2 * pts.len(),
        "{} datagrams",
        datagrams.len()
    );
    assert_eq!(r.counter("sent"), datagrams.len() as u64);
    assert_eq!(r.counter("send-errors"), 0);

    let frames = vmc_frames(datagrams.into_iter().flat_map(|(_, m)| m).collect());
    assert_eq!(frames.len(), 3);
    let th = 30f32.to_radians();
    for (f, msgs) in frames.iter().enumerate() {
        // 53 weights, Apply, the head, the two eyes (the rig has gaze shapes), OK and T.
        assert_eq!(msgs.len(), 53 + 6);
        for (i, (m, (_, vmc))) in msgs.iter().zip(NAMES).enumerate() {
            assert_eq!(m.addr, "/VMC/Ext/Blend/Val");
            assert_eq!(m.args.len(), 2);
            assert_eq!(string(&m.args[0]), vmc);
            assert_eq!(float(&m.args[1]), (i as f32 + f as f32) / 100.0);
        }
        assert_eq!(msgs[53].addr, "/VMC/Ext/Blend/Apply");
        assert!(msgs[53].args.is_empty());

        let bone = &msgs[54];
        assert_eq!(bone.addr, "/VMC/Ext/Bone/Pos");
        assert_eq!(bone.args.len(), 8);
        assert_eq!(string(&bone.args[0]), "Head");
        let v: Vec<f32> = bone.args[1..].iter().map(float).collect();
        // t = (10, -20, 30) mm → mirror X, metres.
        let expect = [
            -0.010,
            -0.020,
            0.030,
            0.0,
            -(th / 2.0).sin(),
            0.0,
            (th / 2.0).cos(),
        ];
        for (a, b) in v.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{v:?} vs {expect:?}");
        }
        // The converted rotation applied to the mirrored point = the mirrored original.
        let q = Quat::from_array([v[3], v[4], v[5], v[6]]);
        let x = Vec3::new(40.0, 25.0, 90.0);
        let orig = Quat::from_array(yaw(30.0)) * x + Vec3::new(10.0, -20.0, 30.0);
        let want = Vec3::new(-orig.x, orig.y, orig.z) * 1e-3;
        let got = q * (Vec3::new(-x.x, x.y, x.z) * 1e-3) + Vec3::new(v[0], v[1], v[2]);
        assert!((got - want).length() < 1e-6, "{got:?} vs {want:?}");

        for (k, eye) in ["LeftEye", "RightEye"].into_iter().enumerate() {
            let m = &msgs[55 + k];
            assert_eq!(m.addr, "/VMC/Ext/Bone/Pos");
            assert_eq!(string(&m.args[0]), eye);
            let q: Vec<f32> = m.args[4..].iter().map(float).collect();
            let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((norm - 1.0).abs() < 1e-5, "{eye} {q:?}");
        }
        assert_eq!(msgs[57].addr, "/VMC/Ext/OK");
        assert_eq!(msgs[57].args, vec![OscType::Int(1)]);
        assert_eq!(msgs[58].addr, "/VMC/Ext/T");
        let t = float(&msgs[58].args[0]);
        assert!((t - pts[f] as f32 / 1e9).abs() < 1e-6, "T {t}");
    }
}

#[test]
fn vmc_mapping_renames_scales_clamps_and_drops() {
    let dir = std::env::temp_dir().join(format!("oscsink-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("map.json");
    std::fs::write(
        &path,
        r#"{"jawOpen": {"name": "MouthOpen", "scale": 1.2, "clamp": [0, 1]},
            "tongueOut": {"drop": true},
            "*": {"clamp": [0, 1]}}"#,
    )
    .unwrap();
    let mut r = rig(&[("mapping", path.to_str().unwrap()), ("send-pose", "false")]);
    let mut rec = record(0, Some(5_000_000_000));
    for (n, v) in rec.weights.iter_mut() {
        *v = match n.as_str() {
            "jawOpen" => 0.5,
            "eyeBlink_L" => 1.4,
            "eyeBlink_R" => -0.3,
            _ => 0.25,
        };
    }
    r.push(&rec, None);
    let jaw = rec
        .weights
        .iter()
        .position(|(n, _)| n == "jawOpen")
        .unwrap();
    rec.weights[jaw].1 = 0.9;
    r.push(&rec, None);
    let frames = vmc_frames(r.messages());
    assert_eq!(frames.len(), 2);
    for (f, msgs) in frames.iter().enumerate() {
        let vals: Vec<(&str, f32)> = msgs
            .iter()
            .filter(|m| m.addr == "/VMC/Ext/Blend/Val")
            .map(|m| (string(&m.args[0]), float(&m.args[1])))
            .collect();
        assert_eq!(vals.len(), 52, "tongueOut dropped");
        assert!(
            vals.iter()
                .all(|(n, _)| *n != "TongueOut" && *n != "JawOpen")
        );
        let get = |name: &str| vals.iter().find(|(n, _)| *n == name).unwrap().1;
        let jaw = get("MouthOpen");
        if f == 0 {
            assert!((jaw - 0.6).abs() < 1e-6, "{jaw}");
        } else {
            assert_eq!(jaw, 1.0, "1.2 × 0.9 clamped");
        }
        assert_eq!(get("EyeBlinkLeft"), 1.0);
        assert_eq!(get("EyeBlinkRight"), 0.0);
        assert_eq!(get("CheekPuff"), 0.25);
        // send-pose=false: no head bone (the eye bones are send-eyes').
        assert!(
            msgs.iter().all(|m| m.addr != "/VMC/Ext/Bone/Pos"
                || m.args
                    .first()
                    .map(string)
                    .is_some_and(|b| b.ends_with("Eye"))),
            "send-pose=false"
        );
        // PTS from the state's pts_ns when the buffer has none.
        assert_eq!(float(&msgs.last().unwrap().args[0]), 5.0);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Reassembles a raw list (`/ferncap/names` or `/ferncap/weights`) from its chunks.
fn raw_list(msgs: &[&OscMessage]) -> Vec<OscType> {
    let mut out = Vec::new();
    for m in msgs {
        assert_eq!(m.args[0], OscType::Int(out.len() as i32), "offset");
        let OscType::Int(total) = m.args[1] else {
            panic!("total")
        };
        out.extend(m.args[2..].iter().cloned());
        assert!(out.len() <= total as usize);
    }
    out
}

#[test]
fn raw_frames_names_weights_and_pose() {
    // 300 blendshapes: /ferncap/weights (and names) must be split across datagrams.
    let names: Vec<String> = (0..300).map(|i| format!("shape_{i:03}_L")).collect();
    let make = |frame: u64, names: &[String]| StateRecord {
        frame,
        pts_ns: if frame == 1 {
            None
        } else {
            Some(frame * 1_000_000)
        },
        timecode: None,
        weights: names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i as f32 * 0.001 + frame as f32))
            .collect(),
        rotation: yaw(-20.0),
        translation_mm: [1.0, 2.0, 3.5],
        confidence: 0.5,
        tracking: frame != 2,
    };
    let mut renamed = names.clone();
    renamed[7] = "other".to_string();

    // on-loss=pass: this test checks the encoding of every frame's own fields, frame 2's
    // (tracking=false) included; what is sent in place of lost frames is tested below.
    let mut r = rig(&[("protocol", "raw"), ("on-loss", "pass")]);
    r.push(&make(0, &names), None);
    r.push(&make(1, &names), Some(77));
    r.push(&make(2, &names), None);
    r.push(&make(3, &renamed), None);
    let datagrams = r.receive();
    assert!(datagrams.iter().all(|(n, _)| *n <= MAX_DATAGRAM));
    assert_eq!(r.counter("sent"), datagrams.len() as u64);
    let msgs: Vec<OscMessage> = datagrams.into_iter().flat_map(|(_, m)| m).collect();

    // Split into frames at each /ferncap/frame; names precede their frame.
    let mut frames: Vec<Vec<&OscMessage>> = vec![];
    let mut pending_names: Vec<&OscMessage> = vec![];
    let mut names_per_frame = vec![];
    for m in &msgs {
        match m.addr.as_str() {
            "/ferncap/names" => pending_names.push(m),
            "/ferncap/frame" => {
                names_per_frame.push(std::mem::take(&mut pending_names));
                frames.push(vec![m]);
            }
            _ => frames.last_mut().expect("frame first").push(m),
        }
    }
    assert_eq!(frames.len(), 4);
    // Names on the first frame and when they change, not otherwise.
    let sent_names: Vec<bool> = names_per_frame.iter().map(|n| !n.is_empty()).collect();
    assert_eq!(sent_names, [true, false, false, true]);
    let as_strings = |v: Vec<OscType>| -> Vec<String> {
        v.into_iter()
            .map(|a| string(&a).to_string())
            .collect::<Vec<_>>()
    };
    assert!(names_per_frame[0].len() >= 2, "names split");
    assert_eq!(as_strings(raw_list(&names_per_frame[0])), names);
    assert_eq!(as_strings(raw_list(&names_per_frame[3])), renamed);

    for (f, fm) in frames.iter().enumerate() {
        let frame = fm[0];
        assert_eq!(frame.args.len(), 4);
        assert_eq!(frame.args[0], OscType::Int(f as i32));
        let pts = match f {
            1 => 77,
            _ => f as i64 * 1_000_000,
        };
        assert_eq!(frame.args[1], OscType::Long(pts));
        assert_eq!(frame.args[2], OscType::Float(0.5));
        assert_eq!(frame.args[3], OscType::Bool(f != 2));

        let weights: Vec<&OscMessage> = fm
            .iter()
            .copied()
            .filter(|m| m.addr == "/ferncap/weights")
            .collect();
        assert!(weights.len() >= 2, "300 weights split");
        let w: Vec<f32> = raw_list(&weights).iter().map(float).collect();
        let expect: Vec<f32> = (0..300).map(|i| i as f32 * 0.001 + f as f32).collect();
        assert_eq!(w, expect);

        let pose = fm.last().unwrap();
        assert_eq!(pose.addr, "/ferncap/pose");
        let p: Vec<f32> = pose.args.iter().map(float).collect();
        let q = yaw(-20.0);
        assert_eq!(
            p,
            vec![q[0], q[1], q[2], q[3], 1.0, 2.0, 3.5],
            "ferncap frame, mm"
        );
    }
}

#[test]
fn raw_small_bundles_and_names_interval() {
    let mut r = rig(&[
        ("protocol", "raw"),
        ("bundle-size", "256"),
        ("names-interval", "2"),
    ]);
    for f in 0..5 {
        r.push(&record(f, Some(f)), None);
    }
    let datagrams = r.receive();
    assert!(
        datagrams.iter().all(|(n, _)| *n <= 256),
        "bundle-size honoured"
    );
    let msgs: Vec<OscMessage> = datagrams.into_iter().flat_map(|(_, m)| m).collect();
    let mut names_before = vec![];
    let mut names = 0;
    for m in &msgs {
        match m.addr.as_str() {
            "/ferncap/names" => names += 1,
            "/ferncap/frame" => {
                names_before.push(names > 0);
                names = 0;
            }
            _ => {}
        }
    }
    assert_eq!(names_before, [true, false, true, false, true]);
    let weights: Vec<&OscMessage> = msgs
        .iter()
        .filter(|m| m.addr == "/ferncap/weights")
        .collect();
    let per_frame = weights.len() / 5;
    assert!(per_frame >= 2);
    let w = raw_list(&weights[..per_frame]);
    assert_eq!(w.len(), 53);
    assert_eq!(float(&w[52]), 0.52);
}

#[test]
fn a_closed_port_keeps_the_pipeline_running_and_warns_once_per_episode() {
    let mut r = rig(&[]);
    let port = r.rx.local_addr().unwrap().port();
    r.push(&record(0, Some(0)), None);
    assert_eq!(vmc_frames(r.messages()).len(), 1);
    assert_eq!(r.counter("send-errors"), 0);

    // Close the receiver: ICMP port unreachable → ECONNREFUSED on the next sends.
    drop(std::mem::replace(
        &mut r.rx,
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    ));
    for f in 1..6 {
        r.push(&record(f, Some(f)), None);
    }
    let errors = r.counter("send-errors");
    assert!(errors >= 5, "{errors} send errors");
    let warnings = r.bus_messages(gst::MessageType::Warning);
    assert_eq!(warnings.len(), 1, "one warning per episode, not per frame");
    let gst::MessageView::Warning(w) = warnings[0].view() else {
        unreachable!()
    };
    let text = w.error().to_string();
    assert!(text.contains(&format!("127.0.0.1:{port}")), "{text}");
    assert!(r.bus_messages(gst::MessageType::Error).is_empty());

    // The receiver comes back: the episode ends once a frame goes out cleanly.
    let Ok(back) = UdpSocket::bind(("127.0.0.1", port)) else {
        eprintln!("port {port} was taken meanwhile; skipping the recovery half");
        return;
    };
    r.rx = back;
    for f in 6..9 {
        r.push(&record(f, Some(f)), None);
    }
    assert!(!vmc_frames(r.messages()).is_empty(), "frames arrive again");
    assert!(r.bus_messages(gst::MessageType::Warning).is_empty());
    let errors_after = r.counter("send-errors");

    // A second episode warns again, once.
    drop(std::mem::replace(
        &mut r.rx,
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    ));
    for f in 9..13 {
        r.push(&record(f, Some(f)), None);
    }
    assert!(r.counter("send-errors") > errors_after);
    assert_eq!(r.bus_messages(gst::MessageType::Warning).len(), 1);
}

#[test]
fn an_invalid_buffer_is_an_element_error() {
    for (bytes, needle) in [
        (&b"this is not json\n"[..], "this is not json"),
        (&b"{\"frame\": 1}\n"[..], "frame"),
        (&b"\xff\xfe\n"[..], "UTF-8"),
    ] {
        let mut r = rig(&[]);
        let res = r.h.push(gst::Buffer::from_slice(bytes.to_vec()));
        assert_eq!(res, Err(gst::FlowError::Error));
        let errors = r.bus_messages(gst::MessageType::Error);
        assert_eq!(errors.len(), 1);
        let gst::MessageView::Error(e) = errors[0].view() else {
            unreachable!()
        };
        let all = format!("{} {}", e.error(), e.debug().unwrap_or_default());
        assert!(all.contains("not a valid face state line"), "{all}");
        assert!(all.contains(needle), "{all}");
        assert_eq!(r.counter("sent"), 0);
    }
}

/// Starts an oscsink with `props` and returns the message of the error its start posts.
fn start_error(props: &[(&str, &str)]) -> String {
    init();
    let el = gst::ElementFactory::make("oscsink").build().unwrap();
    let bus = gst::Bus::new();
    el.set_bus(Some(&bus));
    for (k, v) in props {
        el.set_property_from_str(k, v);
    }
    assert!(el.set_state(gst::State::Paused).is_err(), "start must fail");
    let _ = el.set_state(gst::State::Null);
    let msg = bus
        .iter()
        .find(|m| m.type_() == gst::MessageType::Error)
        .expect("an error message");
    let gst::MessageView::Error(e) = msg.view() else {
        unreachable!()
    };
    // The message itself (what gst-launch-1.0 prints first) must say what is wrong.
    e.error().to_string()
}

#[test]
fn a_bad_mapping_or_host_fails_at_start() {
    let dir = std::env::temp_dir().join(format!("oscsink-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"jawOpen": {"scale": "big"}}"#).unwrap();
    let err = start_error(&[("mapping", bad.to_str().unwrap())]);
    assert!(
        err.contains("bad.json") && err.contains("\"jawOpen\""),
        "{err}"
    );
    assert!(err.contains("scale"), "{err}");

    let err = start_error(&[("mapping", dir.join("missing.json").to_str().unwrap())]);
    assert!(err.contains("Cannot read mapping file"), "{err}");

    let err = start_error(&[("host", "no-such-host.invalid")]);
    assert!(err.contains("no-such-host.invalid"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();

    // And a good configuration starts (BaseSink starts on READY → PAUSED).
    init();
    let el = gst::ElementFactory::make("oscsink").build().unwrap();
    el.set_state(gst::State::Paused).unwrap();
    el.set_state(gst::State::Null).unwrap();
}

/// One raw frame as received: (tracking flag, confidence, weights, pose).
type RawFrame = (bool, f32, Vec<f32>, Vec<f32>);

/// Splits a raw stream into frames at each `/ferncap/frame`.
fn raw_frames(msgs: &[OscMessage]) -> Vec<RawFrame> {
    let mut frames: Vec<Vec<&OscMessage>> = vec![];
    for m in msgs {
        match m.addr.as_str() {
            "/ferncap/frame" => frames.push(vec![m]),
            "/ferncap/names" => {}
            _ => frames.last_mut().expect("frame first").push(m),
        }
    }
    frames
        .iter()
        .map(|fm| {
            let OscType::Bool(tracking) = fm[0].args[3] else {
                panic!("tracking flag")
            };
            let weights: Vec<&OscMessage> = fm
                .iter()
                .copied()
                .filter(|m| m.addr == "/ferncap/weights")
                .collect();
            let pose = fm.iter().find(|m| m.addr == "/ferncap/pose").unwrap();
            (
                tracking,
                float(&fm[0].args[2]),
                raw_list(&weights).iter().map(float).collect(),
                pose.args.iter().map(float).collect(),
            )
        })
        .collect()
}

/// A raw state of 53 weights all `w`, yawed `deg`, at `t_s` seconds.
fn lossy(frame: u64, w: f32, deg: f32, tracking: bool, t_s: f64) -> (StateRecord, u64) {
    let mut r = record(frame, None);
    r.weights.iter_mut().for_each(|(_, v)| *v = w);
    r.rotation = yaw(deg);
    r.translation_mm = [w, 0.0, 0.0];
    r.confidence = if tracking { 0.8 } else { 0.05 };
    r.tracking = tracking;
    (r, (t_s * 1e9) as u64)
}

fn sent_weight_and_yaw(f: &RawFrame) -> (f32, f32) {
    assert!(f.2.iter().all(|v| *v == f.2[0]), "one weight value");
    let q = Quat::from_array([f.3[0], f.3[1], f.3[2], f.3[3]]);
    (f.2[0], q.to_euler(glam::EulerRot::YXZ).0.to_degrees())
}

#[test]
fn on_loss_hold_repeats_the_last_tracked_state_and_pass_sends_it_as_is() {
    // (weight, yaw °, tracking, seconds)
    let feed = [
        (0.4, 10.0, true, 0.0),
        (0.9, -25.0, false, 0.1),
        (0.1, 40.0, false, 0.2),
        (0.7, 5.0, true, 0.3),
    ];
    for mode in ["hold", "pass"] {
        let mut r = rig(&[("protocol", "raw"), ("on-loss", mode)]);
        for (i, &(w, d, t, s)) in feed.iter().enumerate() {
            let (rec, pts) = lossy(i as u64, w, d, t, s);
            r.push(&rec, Some(pts));
        }
        let frames = raw_frames(&r.messages());
        assert_eq!(frames.len(), 4, "{mode}");
        for (f, &(w, d, t, _)) in frames.iter().zip(&feed) {
            // the frame's own flag and confidence, whatever is sent for its state
            assert_eq!(f.0, t);
            assert_eq!(f.1, if t { 0.8 } else { 0.05 });
            let (sw, sd) = sent_weight_and_yaw(f);
            let (ew, ed) = if mode == "hold" && !t {
                (0.4, 10.0)
            } else {
                (w, d)
            };
            assert_eq!(sw, ew, "{mode}: {f:?}");
            assert!((sd - ed).abs() < 1e-3, "{mode}: yaw {sd} for {ed}");
            assert_eq!(f.3[4], ew, "{mode}: translation");
        }
        let held = r.counter("held");
        assert_eq!(held, if mode == "hold" { 2 } else { 0 }, "{mode}");
    }
}

#[test]
fn on_loss_ease_goes_to_neutral_holding_the_pose_and_eases_back() {
    let mut r = rig(&[("protocol", "raw"), ("ease-time", "1.0")]);
    // tracked at 0 s; lost from 1 s to 3 s; tracked again from 3 s.
    let feed = [
        (0.4, 10.0, true, 0.0),
        (0.9, -25.0, false, 1.0),
        (0.9, -25.0, false, 1.5),
        (0.9, -25.0, false, 2.5),
        (0.8, 30.0, true, 3.0),
        (0.8, 30.0, true, 3.5),
        (0.8, 30.0, true, 4.0),
    ];
    for (i, &(w, d, t, s)) in feed.iter().enumerate() {
        let (rec, pts) = lossy(i as u64, w, d, t, s);
        r.push(&rec, Some(pts));
    }
    let frames = raw_frames(&r.messages());
    assert_eq!(frames.len(), feed.len());
    let got: Vec<(f32, f32)> = frames.iter().map(sent_weight_and_yaw).collect();
    // smoothstep(0.5) = 0.5: half way at mid-ease, in both directions
    let want = [
        (0.4, 10.0),
        (0.4, 10.0),
        (0.2, 10.0),
        (0.0, 10.0),
        (0.0, 10.0),
        (0.4, 20.0),
        (0.8, 30.0),
    ];
    for (k, ((gw, gd), (ww, wd))) in got.iter().zip(want).enumerate() {
        assert!((gw - ww).abs() < 1e-5, "frame {k}: weight {gw}, want {ww}");
        assert!((gd - wd).abs() < 1e-3, "frame {k}: yaw {gd}, want {wd}");
    }
    assert_eq!(
        frames.iter().map(|f| f.0).collect::<Vec<_>>(),
        feed.iter().map(|f| f.2).collect::<Vec<_>>()
    );
    assert_eq!(r.counter("held"), 3);
}
