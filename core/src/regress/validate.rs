//! Field-by-field validation of a [`Model`], after its file passed the checksum and decoded.
//!
//! A model that decodes is not yet a model that tracks: a file written by a buggy or hostile
//! tool can hold counts that disagree, indices out of range, NaN or huge values, and the
//! tracker would index out of bounds, allocate without bound or stream garbage. Every field
//! is checked here before use, one named check per part of the model; a model that fails any
//! of them is refused with an error naming the part and what is wrong.
//!
//! To validate a new field, add a `check_*` function and a line in [`CHECKS`]. Checks run in
//! order, so a check may rely on the ones before it (the settings and counts come first;
//! later checks may index with them).

use super::{Model, Stage};
use crate::limits::MAX_COORD_MM;
use crate::{Error, Result};

/// The most blendshapes a model may have (the runtime stores blendshape indices as `u16`;
/// face rigs have tens to a few hundred).
pub const MAX_BLENDSHAPES: usize = 4096;
/// The most cameras (visibility masks are `u8`).
pub const MAX_CAMERAS: usize = 8;
/// The most seed expressions and seed transforms (a design has a few hundred).
pub const MAX_SEEDS: usize = 1 << 20;

type Check = fn(&Model) -> std::result::Result<(), String>;

/// The checks, in order: each names the part of the model it checks.
const CHECKS: &[(&str, Check)] = &[
    ("training settings", check_settings),
    ("camera rig", check_cameras),
    ("blendshape names", check_blendshapes),
    ("shake ranges", check_shake),
    ("β (projection weights)", check_beta),
    ("seeding points", check_metric),
    ("seed expressions", check_expressions),
    ("seed transforms", check_transforms),
    ("stages", check_stages),
    ("observability", check_observability),
    ("appearance check", check_appearance),
];

impl Model {
    /// Checks every field of the model (after loading a file): counts against each other and
    /// the settings, indices in range, values finite and plausible. The error names the part
    /// of the model that is wrong.
    pub fn validate(&self) -> Result<()> {
        for (what, check) in CHECKS {
            check(self).map_err(|m| Error::model("file", format!("{what}: {m}")))?;
        }
        Ok(())
    }
}

fn finite_in(values: &[f32], max: f32) -> bool {
    values.iter().all(|v| v.is_finite() && v.abs() <= max)
}

fn check_settings(m: &Model) -> std::result::Result<(), String> {
    m.settings.validate().map_err(|e| e.to_string())
}

fn check_cameras(m: &Model) -> std::result::Result<(), String> {
    let c = m.cameras.len();
    if c == 0 || c > MAX_CAMERAS {
        return Err(format!("{c} cameras; 1 to {MAX_CAMERAS} are supported"));
    }
    m.cameras.validate().map_err(|e| e.to_string())
}

fn check_blendshapes(m: &Model) -> std::result::Result<(), String> {
    let b = m.blendshapes.len();
    if b > MAX_BLENDSHAPES {
        return Err(format!("{b}; at most {MAX_BLENDSHAPES} are supported"));
    }
    let mut seen = std::collections::HashSet::new();
    for n in &m.blendshapes {
        if n.is_empty() {
            return Err("a name is empty".into());
        }
        if !seen.insert(n.as_str()) {
            return Err(format!("{n:?} appears twice"));
        }
    }
    Ok(())
}

fn check_shake(m: &Model) -> std::result::Result<(), String> {
    let s = &m.shake;
    let ok = |v: f32, max: f32| v.is_finite() && (0.0..=max).contains(&v);
    if ok(s.rotation_deg, 180.0) && ok(s.lateral_mm, 1000.0) && ok(s.depth_mm, 1000.0) {
        Ok(())
    } else {
        Err(format!(
            "±{}°, ±{} mm lateral, ±{} mm depth are not ranges (0–180°, 0–1000 mm)",
            s.rotation_deg, s.lateral_mm, s.depth_mm
        ))
    }
}

fn check_beta(m: &Model) -> std::result::Result<(), String> {
    if m.beta.len() != m.dim() {
        return Err(format!(
            "{} weights for {} state variables",
            m.beta.len(),
            m.dim()
        ));
    }
    if !m.beta.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err("a weight is negative or not finite".into());
    }
    Ok(())
}

fn check_metric(m: &Model) -> std::result::Result<(), String> {
    let me = &m.metric;
    let b = m.blendshapes.len();
    if me.blendshapes != b {
        return Err(format!(
            "made for {} blendshapes, the model has {b}",
            me.blendshapes
        ));
    }
    if me.points.is_empty() {
        return Err("there are none".into());
    }
    if Some(me.deltas.len()) != me.points.len().checked_mul(b) {
        return Err(format!(
            "{} displacements for {} points × {b} blendshapes",
            me.deltas.len(),
            me.points.len()
        ));
    }
    if !finite_in(me.points.as_flattened(), MAX_COORD_MM)
        || !finite_in(me.deltas.as_flattened(), MAX_COORD_MM)
    {
        return Err(format!(
            "a position or displacement is not finite or beyond ±{MAX_COORD_MM} mm"
        ));
    }
    Ok(())
}

fn check_expressions(m: &Model) -> std::result::Result<(), String> {
    let b = m.blendshapes.len();
    if m.expressions.is_empty() || m.expressions.len() > MAX_SEEDS {
        return Err(format!(
            "{} expressions; 1 to {MAX_SEEDS} are supported",
            m.expressions.len()
        ));
    }
    for (i, e) in m.expressions.iter().enumerate() {
        if e.len() != b {
            return Err(format!(
                "expression {i} has {} weights for {b} blendshapes",
                e.len()
            ));
        }
        if !finite_in(e, 1.0e3) {
            return Err(format!("expression {i} has a non-finite or huge weight"));
        }
    }
    Ok(())
}

fn check_transforms(m: &Model) -> std::result::Result<(), String> {
    if m.transforms.is_empty() || m.transforms.len() > MAX_SEEDS {
        return Err(format!(
            "{} transforms; 1 to {MAX_SEEDS} are supported",
            m.transforms.len()
        ));
    }
    for (i, (q, t)) in m.transforms.iter().enumerate() {
        let norm2: f32 = q.iter().map(|v| v * v).sum();
        if !finite_in(q, 2.0) || !(0.5..=2.0).contains(&norm2) {
            return Err(format!("transform {i} has no unit quaternion: {q:?}"));
        }
        if !finite_in(t, MAX_COORD_MM) {
            return Err(format!(
                "transform {i} has a translation that is not finite or beyond ±{MAX_COORD_MM} mm"
            ));
        }
    }
    Ok(())
}

fn check_stages(m: &Model) -> std::result::Result<(), String> {
    if m.stages.len() != m.settings.stages {
        return Err(format!(
            "{} stages, but the settings say {}",
            m.stages.len(),
            m.settings.stages
        ));
    }
    for (t, s) in m.stages.iter().enumerate() {
        check_stage(m, s).map_err(|e| format!("stage {t}: {e}"))?;
    }
    Ok(())
}

fn check_stage(m: &Model, s: &Stage) -> std::result::Result<(), String> {
    let (b, p, c) = (m.blendshapes.len(), m.dim(), m.cameras.len());
    let (ferns, depth) = (m.settings.ferns, m.settings.depth);
    let u = s.points;
    if u == 0 || u > usize::from(u16::MAX) + 1 {
        return Err(format!("{u} sample points; 1 to 65536 are supported"));
    }
    // The settings are validated (depth ≤ 12, ferns ≤ 10⁴) and b ≤ 4096: no overflow.
    let nbins = 1usize << depth;
    let lengths = [
        ("positions", s.pos0.len(), 3 * u),
        ("blendshape deltas", s.deltas.len(), 3 * u * b),
        ("visibility masks", s.visibility.len(), u),
        ("foreshortening cosines", s.foreshortening.len(), u * c),
        ("features", s.features.len(), ferns * depth),
        ("bin outputs", s.bins.len(), ferns * nbins * p),
    ];
    for (what, have, want) in lengths {
        if have != want {
            return Err(format!("{have} {what}, {want} expected"));
        }
    }
    let all_cams = (1u32 << c) - 1;
    if let Some(v) = s
        .visibility
        .iter()
        .find(|&&v| u32::from(v) & !all_cams != 0)
    {
        return Err(format!(
            "a visibility mask {v:#b} names a camera beyond the {c}"
        ));
    }
    for (i, f) in s.features.iter().enumerate() {
        if usize::from(f.u) >= u || usize::from(f.s) >= u {
            return Err(format!(
                "feature {i} reads points {} and {}, but there are {u}",
                f.u, f.s
            ));
        }
        if f.cams == 0 || u32::from(f.cams) & !all_cams != 0 {
            return Err(format!("feature {i} reads cameras {:#b} of {c}", f.cams));
        }
        if f.plane.len() != f.cams.count_ones() as usize + 1 {
            return Err(format!(
                "feature {i} has {} hyperplane coefficients for {} cameras",
                f.plane.len(),
                f.cams.count_ones()
            ));
        }
        if !f.plane.iter().all(|v| v.is_finite()) {
            return Err(format!("feature {i} has a non-finite hyperplane"));
        }
    }
    if !finite_in(&s.pos0, MAX_COORD_MM) || !finite_in(&s.deltas, MAX_COORD_MM) {
        return Err(format!(
            "a point position or delta is not finite or beyond ±{MAX_COORD_MM} mm"
        ));
    }
    if !s.foreshortening.iter().all(|a| (0.0..=1.0).contains(a)) {
        return Err("a foreshortening cosine is outside [0, 1]".into());
    }
    if !s.bins.iter().all(|v| v.is_finite()) {
        return Err("a bin output is not finite".into());
    }
    Ok(())
}

fn check_observability(m: &Model) -> std::result::Result<(), String> {
    let o = &m.observability;
    if o.is_empty() {
        return Ok(());
    }
    if o.len() != m.blendshapes.len() {
        return Err(format!(
            "{} entries for {} blendshapes",
            o.len(),
            m.blendshapes.len()
        ));
    }
    for (x, n) in o.iter().zip(&m.blendshapes) {
        if &x.name != n {
            return Err(format!("entry {:?} where blendshape {n:?} is", x.name));
        }
        if !(x.response.is_finite() && x.pearson.is_finite()) {
            return Err(format!("{n}: a non-finite figure"));
        }
        if !(0.0..=1.0).contains(&x.floor) {
            return Err(format!("{n}: noise floor {} outside [0, 1]", x.floor));
        }
    }
    Ok(())
}

fn check_appearance(m: &Model) -> std::result::Result<(), String> {
    let ck = &m.check;
    let (b, c) = (m.blendshapes.len(), m.cameras.len());
    let u = ck.points.points;
    if u == 0 || u > usize::from(u16::MAX) + 1 {
        return Err(format!("{u} points; 1 to 65536 are supported"));
    }
    let ne = ck.expressions.len();
    if ne == 0 {
        return Err("no templates".into());
    }
    if let Some(e) = ck
        .expressions
        .iter()
        .find(|&&e| e as usize >= m.expressions.len())
    {
        return Err(format!(
            "a template of expression {e}, beyond the model's {}",
            m.expressions.len()
        ));
    }
    let lengths = [
        ("positions", ck.points.pos0.len(), 3 * u),
        ("blendshape deltas", ck.points.deltas.len(), 3 * u * b),
        ("visibility masks", ck.points.visibility.len(), u),
        ("templates", ck.templates.len(), ne * u * c),
        ("normals", ck.normals.len(), ne * u * 3),
    ];
    for (what, have, want) in lengths {
        if have != want {
            return Err(format!("{have} {what}, {want} expected"));
        }
    }
    let all_cams = (1u32 << c) - 1;
    if ck
        .points
        .visibility
        .iter()
        .any(|&v| u32::from(v) & !all_cams != 0)
    {
        return Err(format!("a visibility mask names a camera beyond the {c}"));
    }
    if !finite_in(&ck.points.pos0, MAX_COORD_MM) || !finite_in(&ck.points.deltas, MAX_COORD_MM) {
        return Err("a point position or delta is not finite or not plausible".into());
    }
    if !finite_in(&ck.templates, 1e6) {
        return Err("a template value is not finite".into());
    }
    if !finite_in(&ck.normals, 1.001) {
        return Err("a normal is not finite or longer than 1".into());
    }
    Ok(())
}
