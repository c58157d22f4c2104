use std::sync::OnceLock;

use glam::Vec3;

use super::blendshapes::NAMES;
use super::surface::MARGIN_RADIUS;
use crate::rig::Rig;

fn rig() -> &'static Rig {
    static RIG: OnceLock<Rig> = OnceLock::new();
    RIG.get_or_init(super::build)
}

fn weights(rig: &Rig, spec: &[(&str, f32)]) -> Vec<f32> {
    let mut w = vec![0.0; rig.blendshape_count()];
    for (name, v) in spec {
        w[rig
            .blendshape_index(name)
            .unwrap_or_else(|| panic!("missing {name}"))] = *v;
    }
    w
}

/// Name of the primitive that triangle `t` belongs to.
fn prim_of(rig: &Rig, t: usize) -> &str {
    rig.primitives()
        .iter()
        .find(|p| {
            (p.first_triangle as usize..(p.first_triangle + p.triangle_count) as usize).contains(&t)
        })
        .map(|p| p.name.as_str())
        .unwrap_or("?")
}

/// First front-facing triangle hit by the ray `o + t d` (back faces are culled, as the
/// renderer does), with its primitive name.
fn first_hit<'a>(rig: &'a Rig, pos: &[Vec3], o: Vec3, d: Vec3) -> Option<(f32, &'a str)> {
    let mut best: Option<(f32, usize)> = None;
    for (k, tri) in rig.triangles().iter().enumerate() {
        let (a, b, c) = (
            pos[tri[0] as usize],
            pos[tri[1] as usize],
            pos[tri[2] as usize],
        );
        // Cheap reject for rays along −Z.
        if d.z.abs() > 0.99 {
            let (minx, maxx) = (a.x.min(b.x).min(c.x), a.x.max(b.x).max(c.x));
            let (miny, maxy) = (a.y.min(b.y).min(c.y), a.y.max(b.y).max(c.y));
            if o.x < minx - 1e-3 || o.x > maxx + 1e-3 || o.y < miny - 1e-3 || o.y > maxy + 1e-3 {
                continue;
            }
        }
        let e1 = b - a;
        let e2 = c - a;
        if e1.cross(e2).dot(d) >= 0.0 {
            continue;
        }
        let pv = d.cross(e2);
        let det = e1.dot(pv);
        if det.abs() < 1e-12 {
            continue;
        }
        let inv = 1.0 / det;
        let tv = o - a;
        let u = tv.dot(pv) * inv;
        if !(0.0..=1.0).contains(&u) {
            continue;
        }
        let qv = tv.cross(e1);
        let v = d.dot(qv) * inv;
        if v < 0.0 || u + v > 1.0 {
            continue;
        }
        let t = e2.dot(qv) * inv;
        if t > 0.0 && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, k));
        }
    }
    best.map(|(t, k)| (t, prim_of(rig, k)))
}

#[test]
fn has_enough_vertices_and_valid_primitives() {
    let rig = rig();
    assert!(rig.vertex_count() >= 5000, "{}", rig.vertex_count());
    assert!(rig.vertex_count() <= 40_000, "{}", rig.vertex_count());
    assert_eq!(rig.name(), "default");
    let names: Vec<&str> = rig.primitives().iter().map(|p| p.name.as_str()).collect();
    for want in ["skin", "mouth_interior", "sclera", "iris", "teeth"] {
        assert!(names.contains(&want), "{names:?}");
    }
    let skin = &rig.materials()[rig.primitives()[0].material as usize];
    let tex = skin.texture.as_ref().expect("skin is textured");
    assert_eq!((tex.width(), tex.height()), (1024, 1024));
}

#[test]
fn has_all_blendshapes() {
    let rig = rig();
    let required = [
        "jawOpen",
        "jawLeft",
        "jawRight",
        "mouthSmile_L",
        "mouthSmile_R",
        "mouthFrown_L",
        "mouthFrown_R",
        "mouthFunnel",
        "mouthPucker",
        "mouthStretch_L",
        "mouthStretch_R",
        "mouthRollLower",
        "mouthRollUpper",
        "eyeBlink_L",
        "eyeBlink_R",
        "eyeWide_L",
        "eyeWide_R",
        "browDown_L",
        "browDown_R",
        "browInnerUp",
        "browOuterUp_L",
        "browOuterUp_R",
        "cheekPuff",
        "noseSneer_L",
        "noseSneer_R",
        "jawForward",
        "mouthClose",
        "mouthLeft",
        "mouthRight",
        "eyeSquint_L",
        "eyeSquint_R",
        "mouthUpperUp_L",
        "mouthUpperUp_R",
        "mouthLowerDown_L",
        "mouthLowerDown_R",
        "mouthPress_L",
        "mouthPress_R",
    ];
    assert_eq!(rig.blendshape_count(), 37);
    for name in required {
        assert!(rig.blendshape_index(name).is_some(), "{name}");
    }
    assert_eq!(NAMES.len(), 37);
    for b in rig.blendshapes() {
        assert!(!b.indices.is_empty(), "{} is empty", b.name);
        let max = b.deltas.iter().map(|d| d.length()).fold(0.0, f32::max);
        assert!(
            (1.0..60.0).contains(&max),
            "{} moves at most {max} mm",
            b.name
        );
    }
}

#[test]
fn left_shapes_act_on_the_left_and_mirror_the_right() {
    let rig = rig();
    for b in rig.blendshapes() {
        let Some(base) = b.name.strip_suffix("_L") else {
            continue;
        };
        let r = &rig.blendshapes()[rig.blendshape_index(&format!("{base}_R")).unwrap()];
        let sum_x = |bs: &crate::rig::Blendshape| -> f32 {
            bs.indices
                .iter()
                .zip(&bs.deltas)
                .map(|(&i, d)| rig.neutral()[i as usize].x * d.length())
                .sum()
        };
        assert!(sum_x(b) > 0.0, "{} should act mostly on +X", b.name);
        assert!(sum_x(r) < 0.0, "{base}_R should act mostly on −X");
        let total =
            |bs: &crate::rig::Blendshape| -> f32 { bs.deltas.iter().map(|d| d.length()).sum() };
        let (tl, tr) = (total(b), total(r));
        assert!((tl - tr).abs() < 0.01 * tl, "{base}: L {tl} vs R {tr}");
    }
}

#[test]
fn jaw_open_drops_the_chin_and_opens_the_mouth() {
    let rig = rig();
    let lm = rig.landmarks().expect("landmarks");
    let chin = lm[8] as usize;
    let open = rig.deformed(&weights(rig, &[("jawOpen", 1.0)]));
    let d = open.positions[chin] - rig.neutral()[chin];
    assert!(d.y <= -20.0, "chin moved {d:?}");
    assert!(d.y >= -45.0, "chin moved {d:?}");
    assert!(d.z < 0.0, "chin should move back: {d:?}");
    // Inner lips part.
    let gap = open.positions[lm[62] as usize].y - open.positions[lm[66] as usize].y;
    assert!(gap > 15.0, "lip gap {gap}");
}

#[test]
fn mouth_close_seals_the_lips_over_an_open_jaw() {
    let rig = rig();
    let lm = rig.landmarks().unwrap();
    let m = rig.deformed(&weights(rig, &[("jawOpen", 1.0), ("mouthClose", 1.0)]));
    let gap = m.positions[lm[62] as usize].y - m.positions[lm[66] as usize].y;
    assert!(gap.abs() < 3.0, "lip gap {gap}");
    let chin = lm[8] as usize;
    assert!(
        m.positions[chin].y < rig.neutral()[chin].y - 15.0,
        "the jaw stays open"
    );
}

#[test]
fn mouth_shapes_that_do_not_open_it_keep_the_lips_together() {
    // Shapes that do not open the mouth keep the slit closed (both lip copies move alike).
    let rig = rig();
    let lm = rig.landmarks().unwrap();
    for name in [
        "mouthSmile_L",
        "mouthFrown_R",
        "mouthStretch_L",
        "mouthPucker",
        "mouthLeft",
        "cheekPuff",
        "mouthPress_L",
    ] {
        let m = rig.deformed(&weights(rig, &[(name, 1.0)]));
        let gap = (m.positions[lm[62] as usize] - m.positions[lm[66] as usize]).length();
        assert!(gap < 0.5, "{name} opens the lips by {gap} mm");
    }
}

#[test]
fn mouth_shows_skin_when_closed_and_interior_when_open() {
    let rig = rig();
    let lm = rig.landmarks().unwrap();
    let open = rig.deformed(&weights(rig, &[("jawOpen", 1.0)]));
    let mouth_y = 0.5 * (open.positions[lm[62] as usize].y + open.positions[lm[66] as usize].y);
    let o = Vec3::new(0.0, mouth_y, 500.0);
    let neutral = rig.deformed(&[]);
    let (_, closed) = first_hit(rig, &neutral.positions, o, Vec3::NEG_Z).expect("hits the face");
    assert_eq!(closed, "skin");
    let (_, opened) = first_hit(rig, &open.positions, o, Vec3::NEG_Z).expect("hits the mouth");
    assert!(
        opened == "mouth_interior" || opened == "teeth",
        "open mouth ray hit {opened}"
    );
}

#[test]
fn closed_mouth_hides_the_interior() {
    let rig = rig();
    let neutral = rig.deformed(&[]);
    let lm = rig.landmarks().unwrap();
    let slit = rig.neutral()[lm[62] as usize];
    for xi in -24..=24 {
        for yi in -12..=12 {
            let o = Vec3::new(xi as f32, slit.y + yi as f32 * 0.75, 500.0);
            if let Some((_, hit)) = first_hit(rig, &neutral.positions, o, Vec3::NEG_Z) {
                assert!(hit == "skin", "ray at ({}, {}) hits {hit}", o.x, o.y);
            }
        }
    }
}

#[test]
fn blink_closes_the_left_upper_lid_only() {
    let rig = rig();
    let b = &rig.blendshapes()[rig.blendshape_index("eyeBlink_L").unwrap()];
    let mut max_down = 0.0f32;
    for (&i, d) in b.indices.iter().zip(&b.deltas) {
        let p = rig.neutral()[i as usize];
        assert!(p.x > 0.0, "eyeBlink_L moves vertex {i} at {p:?}");
        if p.y > 17.0 {
            max_down = max_down.max(-d.y);
        }
    }
    assert!(max_down >= 6.0, "upper lid moves down {max_down} mm");
    // Closed lids stay on or outside the eyeball (margins are tucked by design).
    let a = super::surface::Anatomy::new();
    let e = a.eye_center(1.0);
    let closed = rig.deformed(&weights(rig, &[("eyeBlink_L", 1.0)]));
    for &i in &b.indices {
        let r = (closed.positions[i as usize] - e).length();
        assert!(
            r >= MARGIN_RADIUS - 0.3,
            "lid vertex {i} at {r} mm from the eye centre"
        );
    }
    // The closed fissure covers the eyeball: a ray at the pupil hits skin.
    let o = Vec3::new(e.x, e.y, 500.0);
    let (_, hit) = first_hit(rig, &closed.positions, o, Vec3::NEG_Z).unwrap();
    assert_eq!(hit, "skin");
    let (_, open_hit) = first_hit(rig, rig.neutral(), o, Vec3::NEG_Z).unwrap();
    assert_eq!(open_hit, "iris");
}

#[test]
fn face_normals_point_forward() {
    let rig = rig();
    let m = rig.deformed(&[]);
    let n: Vec3 = rig
        .sample_region()
        .iter()
        .map(|&i| m.normals[i as usize])
        .sum::<Vec3>()
        / rig.sample_region().len() as f32;
    assert!(n.z > 0.5, "mean face normal {n:?}");
}

#[test]
fn face_region_matches_ict_placement() {
    let rig = rig();
    let (lo, hi) = rig.sample_region_bounds();
    let ict_lo = Vec3::new(-75.0, -103.0, 24.0);
    let ict_hi = Vec3::new(75.0, 96.0, 131.0);
    let extent = ict_hi - ict_lo;
    for k in 0..3 {
        assert!((lo[k] - ict_lo[k]).abs() <= 0.25 * extent[k], "min {lo:?}");
        assert!((hi[k] - ict_hi[k]).abs() <= 0.25 * extent[k], "max {hi:?}");
    }
    let c = rig.face_center();
    assert!(
        (c - Vec3::new(0.0, 5.0, 92.0)).length() < 15.0,
        "centre {c:?}"
    );
    // Nose tip is the frontmost point.
    assert!((hi.z - 131.0).abs() < 6.0, "{hi:?}");
}

#[test]
fn landmarks_are_front_face_skin_in_order() {
    let rig = rig();
    let lm = rig.landmarks().unwrap();
    assert_eq!(lm.len(), 68);
    let region: std::collections::HashSet<u32> = rig.sample_region().iter().copied().collect();
    let m = rig.deformed(&[]);
    for (k, &i) in lm.iter().enumerate() {
        assert!(region.contains(&i), "landmark {k} not in the sample region");
        assert!(m.normals[i as usize].z > 0.0, "landmark {k} faces away");
    }
    let p = |k: usize| rig.neutral()[lm[k] as usize];
    // Left/right pairs mirror each other.
    for (a, b) in [
        (0, 16),
        (4, 12),
        (17, 26),
        (21, 22),
        (36, 45),
        (39, 42),
        (31, 35),
        (48, 54),
    ] {
        assert!(p(a).x < 0.0 && p(b).x > 0.0, "{a}/{b}");
        assert!(
            (p(a).x + p(b).x).abs() < 1.5 && (p(a).y - p(b).y).abs() < 1.5,
            "{a}/{b}: {:?} {:?}",
            p(a),
            p(b)
        );
    }
    // Vertical order: brows above eyes above nose tip above mouth above chin.
    assert!(
        p(19).y > p(37).y
            && p(37).y > p(30).y
            && p(30).y > p(51).y
            && p(51).y > p(57).y
            && p(57).y > p(8).y
    );
    // The nose tip is the frontmost landmark.
    assert!((0..68).all(|k| p(k).z <= p(30).z + 1e-3));
}

#[test]
fn sample_region_is_the_face_only() {
    let rig = rig();
    let a = super::surface::Anatomy::new();
    let m = super::mesh::build(&a);
    for &i in rig.sample_region() {
        assert_eq!(m.info[i as usize].part, super::mesh::Part::Head);
        let p = rig.neutral()[i as usize];
        assert!(p.z > 20.0 && p.y < 110.0 && p.y > -110.0, "{p:?}");
    }
    assert!(
        rig.sample_region_area() > 15_000.0,
        "{}",
        rig.sample_region_area()
    );
}

#[test]
fn combinations_stay_finite_and_bounded() {
    let rig = rig();
    let w = vec![0.5; rig.blendshape_count()];
    let m = rig.deformed(&w);
    let (lo, hi) = rig.bounds();
    for (p, q) in m.positions.iter().zip(rig.neutral()) {
        assert!(p.is_finite());
        assert!((*p - *q).length() < 60.0);
        assert!(p.cmpge(lo - Vec3::splat(40.0)).all() && p.cmple(hi + Vec3::splat(40.0)).all());
    }
}

#[test]
fn is_deterministic() {
    let a = super::build();
    let b = super::build();
    assert_eq!(a.neutral(), b.neutral());
    assert_eq!(a.uvs(), b.uvs());
    assert_eq!(a.triangles(), b.triangles());
    assert_eq!(a.landmarks(), b.landmarks());
    assert_eq!(a.sample_region(), b.sample_region());
    for (x, y) in a.blendshapes().iter().zip(b.blendshapes()) {
        assert_eq!(x.name, y.name);
        assert_eq!(x.indices, y.indices);
        assert_eq!(x.deltas, y.deltas);
    }
    let ta = a.materials()[0].texture.as_ref().unwrap();
    let tb = b.materials()[0].texture.as_ref().unwrap();
    assert_eq!(ta.levels[0].luma, tb.levels[0].luma);
}

#[test]
fn texture_has_mid_frequency_contrast_on_the_face() {
    // Luminance differences between texels a few millimetres apart on the cheeks and
    // forehead should not be negligible (the tracker samples intensity differences).
    let rig = rig();
    let tex = &rig.materials()[0].texture.as_ref().unwrap().levels[0];
    let uvs = rig.uvs();
    let lm = rig.landmarks().unwrap();
    let mut diffs = Vec::new();
    for &k in &[2usize, 14, 19, 24, 31, 35, 41, 46] {
        let uv = uvs[lm[k] as usize];
        let (x, y) = ((uv.x * 1024.0) as i32, (uv.y * 1024.0) as i32);
        for dx in [-12i32, -6, 6, 12] {
            let at =
                |x: i32, y: i32| tex.luma_at((y.clamp(0, 1023) * 1024 + x.clamp(0, 1023)) as usize);
            diffs.push((at(x + dx, y) - at(x, y)).abs() / at(x, y).max(1e-3));
        }
    }
    let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
    assert!(mean > 0.03, "mean relative contrast {mean}");
    let mean_luma =
        (0..tex.luma.len()).map(|i| tex.luma_at(i)).sum::<f32>() / tex.luma.len() as f32;
    assert!((0.05..0.6).contains(&mean_luma), "{mean_luma}");
}
