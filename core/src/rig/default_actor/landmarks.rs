//! The sample region (face skin from hairline to jawline) and the 68 iBUG / Multi-PIE
//! landmarks, picked as head-grid vertices at anatomical places: eye corners and lid points
//! from the fissure's margin vertices, mouth corners and inner-lip points from the slit,
//! outer-lip points on the vermilion borders, brows on the eyebrow centre line, the nose on the
//! midline and nostril base, and the jaw contour as the outermost front-facing face vertices
//! in 17 directions around the face.

use glam::{Vec2, Vec3};

use super::mesh::{Model, Part};
use super::surface::Anatomy;
use super::texture::Features;

/// Area-weighted vertex normals of the neutral mesh (unwelded).
pub(super) fn normals(m: &Model) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; m.pos.len()];
    for t in &m.tris {
        let (a, b, c) = (
            m.pos[t[0] as usize],
            m.pos[t[1] as usize],
            m.pos[t[2] as usize],
        );
        let f = (b - a).cross(c - a);
        for &i in t {
            n[i as usize] += f;
        }
    }
    n.iter().map(|v| v.normalize_or(Vec3::Z)).collect()
}

/// Lowest face point allowed at depth `z` (the jawline seen from the side).
fn jawline(z: f32) -> f32 {
    -104.0 + (98.0 - z).max(0.0) * 0.27
}

/// Rearmost face point allowed at height `y`: the face mask reaches back to the temples and
/// sideburns at eye level but stays in front of the jaw angle lower down.
fn mask_back(y: f32) -> f32 {
    24.0 + (8.0 - y).max(0.0) * 0.55
}

/// Vertex indices of the sample region.
pub(super) fn sample_region(m: &Model, a: &Anatomy) -> Vec<u32> {
    let f = Features::new(m, a);
    (0..m.pos.len() as u32)
        .filter(|&i| {
            let info = &m.info[i as usize];
            let p = m.pos[i as usize];
            info.part == Part::Head
                && p.z > mask_back(p.y)
                && info.dom.y < f.hairline(info.dom.x) + 1.0
                && p.y > jawline(p.z)
                && info.dom.x.abs() < 140.0
        })
        .collect()
}

/// The 68 landmarks (Multi-PIE order), as vertex indices.
pub(super) fn landmarks(m: &Model, a: &Anatomy, region: &[u32]) -> Vec<u32> {
    let g = &m.grid;
    let f = Features::new(m, a);
    let nrm = normals(m);
    // Nearest region vertex to a domain point (head grid, upper copies).
    let nearest_dom = |d: Vec2| -> u32 {
        let mut best = (f32::INFINITY, 0u32);
        for &i in region {
            let info = &m.info[i as usize];
            if info.lower {
                continue;
            }
            let e = (info.dom - d).length_squared();
            if e < best.0 {
                best = (e, i);
            }
        }
        best.1
    };
    let mut out = Vec::with_capacity(68);

    // Jaw contour 0–16: outermost front-facing region vertex along 17 directions.
    let origin = Vec2::new(0.0, 5.0);
    for k in 0..17 {
        let th = (k as f32 - 8.0) * (95.0f32 / 8.0).to_radians();
        let dirv = Vec2::new(th.sin(), -th.cos());
        let mut best = (f32::NEG_INFINITY, region.first().copied().unwrap_or(0));
        for &i in region {
            let p = m.pos[i as usize];
            if nrm[i as usize].z < 0.3 || m.info[i as usize].lower {
                continue;
            }
            let q = Vec2::new(p.x, p.y) - origin;
            let along = q.dot(dirv);
            let off = q.perp_dot(dirv).abs();
            // Stay close to the ray; prefer the outermost point.
            let score = along - 4.0 * (off - 1.5).max(0.0);
            if score > best.0 {
                best = (score, i);
            }
        }
        out.push(best.1);
    }

    // Brows 17–21 (right, outer → inner) and 22–26 (left, inner → outer).
    let brow_at = |t: f32, side: f32| {
        let u = f.brow_u_in + t * (f.brow_u_out - f.brow_u_in);
        let (v, _, _) = f.brow(u);
        nearest_dom(Vec2::new(side * u, v))
    };
    for t in [1.0, 0.75, 0.5, 0.25, 0.0] {
        out.push(brow_at(t, -1.0));
    }
    for t in [0.0, 0.25, 0.5, 0.75, 1.0] {
        out.push(brow_at(t, 1.0));
    }

    // Nose bridge 27–30 on the midline, nostril base 31–35 (right → left).
    for k in 0..4 {
        let v = a.nose_v_nasion + (a.nose_v_tip - a.nose_v_nasion) * k as f32 / 3.0;
        out.push(nearest_dom(Vec2::new(0.0, v)));
    }
    for (u, dv) in [
        (-11.0, 3.0),
        (-5.5, 1.2),
        (0.0, 0.0),
        (5.5, 1.2),
        (11.0, 3.0),
    ] {
        out.push(nearest_dom(Vec2::new(u, a.nose_v_sub + dv)));
    }

    // Eyes 36–41 (right: outer corner, upper ×2, inner corner, lower ×2), 42–47 (left: inner
    // corner, upper ×2, outer corner, lower ×2). Margin vertices of the fissure.
    let (ci_in, ci_out) = g.eye_cols;
    let third = |s: f32| -> usize {
        let u = g.eye.u_in + (s + 1.0) * 0.5 * (g.eye.u_out - g.eye.u_in);
        (ci_in..=ci_out)
            .min_by(|&x, &y| (g.cols[x] - u).abs().total_cmp(&(g.cols[y] - u).abs()))
            .unwrap_or(ci_in)
    };
    let (up, lo) = (g.je, g.je + 1);
    let mir = |c: usize| g.mirror_col(c);
    let right = [
        g.at(up, mir(ci_out)),
        g.at(up, mir(third(1.0 / 3.0))),
        g.at(up, mir(third(-1.0 / 3.0))),
        g.at(up, mir(ci_in)),
        g.at(lo, mir(third(-1.0 / 3.0))),
        g.at(lo, mir(third(1.0 / 3.0))),
    ];
    let left = [
        g.at(up, ci_in),
        g.at(up, third(-1.0 / 3.0)),
        g.at(up, third(1.0 / 3.0)),
        g.at(up, ci_out),
        g.at(lo, third(1.0 / 3.0)),
        g.at(lo, third(-1.0 / 3.0)),
    ];
    out.extend_from_slice(&right);
    out.extend_from_slice(&left);

    // Mouth 48–59 outer lip (right corner, upper lip → left corner, lower lip back), 60–67
    // inner lip (slit vertices).
    let mc = g.mouth_col - g.c_mid;
    let (cr, cl) = (g.c_mid - mc, g.c_mid + mc);
    let mu = f.mouth_u;
    out.push(g.at(g.jm, cr));
    for s in [-0.6, -0.27, 0.0, 0.27, 0.6] {
        let u = s * mu;
        out.push(nearest_dom(Vec2::new(u, f.mouth_v + f.lip_upper(u))));
    }
    out.push(g.at(g.jm, cl));
    for s in [0.6, 0.3, 0.0, -0.3, -0.6] {
        let u = s * mu;
        out.push(nearest_dom(Vec2::new(u, f.mouth_v - f.lip_lower(u))));
    }
    let slit_col = |s: f32| -> usize {
        let u = s * mu;
        (cr..=cl)
            .min_by(|&x, &y| (g.cols[x] - u).abs().total_cmp(&(g.cols[y] - u).abs()))
            .unwrap_or(g.c_mid)
    };
    let inner_r = (cr + 2).min(g.c_mid);
    let inner_l = cl.saturating_sub(2).max(g.c_mid);
    out.push(g.at(g.jm, inner_r));
    for s in [-0.4, 0.0, 0.4] {
        out.push(g.at(g.jm, slit_col(s)));
    }
    out.push(g.at(g.jm, inner_l));
    for s in [0.4, 0.0, -0.4] {
        let c = slit_col(s);
        out.push(if g.lower[c] != u32::MAX {
            g.lower[c]
        } else {
            g.at(g.jm, c)
        });
    }
    out
}
