//! Every element property that mirrors a core setting defaults to core's value: the
//! defaults are written once, in core's settings structs ([`TrainSettings::DEFAULT`],
//! [`ShakeRange::DEFAULT`], [`TrackSettings::DEFAULT`]), and a property that wrote its own
//! would fail here.

use std::sync::Once;

use ferncap_core::dataset::design::{Design, DesignKind};
use ferncap_core::regress::{ShakeRange, TrainSettings};
use ferncap_core::track::TrackSettings;
use gst::glib;
use gst::prelude::*;

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        gst::init().unwrap();
        gstferncap::plugin_register_static().unwrap();
    });
}

/// The default of `element`'s property `name`, as a number (integers, doubles, floats,
/// booleans as 0/1) or an enum's nick.
fn default_of(element: &gst::Element, name: &str) -> String {
    let pspec = element
        .find_property(name)
        .unwrap_or_else(|| panic!("{} has no property {name}", element.name()));
    let v = pspec.default_value();
    if let Ok(e) = v.get::<&glib::EnumValue>() {
        return e.nick().to_string();
    }
    macro_rules! try_as {
        ($($t:ty),+) => {
            $(if let Ok(x) = v.get::<$t>() {
                return format!("{}", x as f64);
            })+
        };
    }
    try_as!(u32, i32, u64, i64, f64, f32);
    if let Ok(b) = v.get::<bool>() {
        return format!("{}", b as u8 as f64);
    }
    panic!("{name}: unexpected type {}", v.type_())
}

fn check(factory: &str, expect: &[(&str, String)]) {
    init();
    let element = gst::ElementFactory::make(factory).build().unwrap();
    let mut bad = Vec::new();
    for (name, want) in expect {
        let got = default_of(&element, name);
        if &got != want {
            bad.push(format!("{factory}.{name}: property {got}, core {want}"));
        }
    }
    assert!(bad.is_empty(), "defaults disagree:\n{}", bad.join("\n"));
}

fn n(x: impl Into<f64>) -> String {
    format!("{}", x.into())
}

fn shake(s: ShakeRange) -> Vec<(&'static str, String)> {
    vec![
        ("rotation-deg", n(s.rotation_deg)),
        ("lateral-mm", n(s.lateral_mm)),
        ("depth-mm", n(s.depth_mm)),
    ]
}

#[test]
fn ferntrain_defaults_are_cores() {
    let t = TrainSettings::default();
    let a = t.augmentation;
    let mut expect = vec![
        ("stages", n(t.stages as u32)),
        ("ferns", n(t.ferns as u32)),
        ("depth", n(t.depth as u32)),
        ("points", n(t.points as u32)),
        ("level", n(t.sample_level)),
        ("smoothing", n(t.smoothing)),
        ("local-norm", n(t.local_norm)),
        ("features", t.features.to_string()),
        ("selection", t.selection.to_string()),
        ("split", t.split.to_string()),
        ("me", n(a.me as u32)),
        ("mr", n(a.mr as u32)),
        ("mt", n(a.mt as u32)),
        ("sr", n(a.sr_deg)),
        ("st", n(a.st_mm)),
        ("pair-radius", n(t.pair_radius_mm)),
        ("seed", n(t.seed as f64)),
    ];
    expect.extend(shake(ShakeRange::default()));
    check("ferntrain", &expect);
}

#[test]
fn rigrender_defaults_are_cores() {
    let d = Design::new(DesignKind::Basic);
    let mut expect = shake(d.shake());
    expect.push(("viewpoints", n(d.viewpoints as u32)));
    expect.push(("seed", n(d.seed as f64)));
    check("rigrender", &expect);
    // and the design's shake is core's one default
    assert_eq!(d.shake(), ShakeRange::DEFAULT);
}

#[test]
fn fernregress_defaults_are_cores() {
    let t = TrackSettings::default();
    check(
        "fernregress",
        &[
            ("expression-seeds", n(t.le as u32)),
            ("transform-seeds", n(t.lt as u32)),
            ("min-confidence", n(t.min_confidence)),
            ("noise-floor", n(t.noise_floor as u8)),
            ("noise-floor-scale", n(t.noise_floor_scale)),
            ("closed-eyes", n(t.closed_eyes as u8)),
        ],
    );
}
