//! Blendshape deformation `B0 + Σ a_j (B_j − B0)` and normal recomputation.
//!
//! Vertices are processed in chunks of [`CHUNK`] in parallel (rayon). Each sparse blendshape
//! knows where each chunk starts in its index list, so a chunk touches only its own vertices
//! and the result is deterministic. Zero weights cost nothing.

use glam::Vec3;
use rayon::prelude::*;

use super::Rig;

/// Vertices per parallel work item.
pub(crate) const CHUNK: usize = 4096;

/// A deformed mesh: positions (mm) and unit normals, one per rig vertex, in head space.
#[derive(Clone, Debug, Default)]
pub struct DeformedMesh {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
}

pub(crate) fn chunk_starts(indices: &[u32], n: usize) -> Vec<u32> {
    let chunks = n.div_ceil(CHUNK);
    (0..=chunks)
        .map(|c| indices.partition_point(|&i| (i as usize) < c * CHUNK) as u32)
        .collect()
}

impl Rig {
    /// Deforms the neutral by `weights` (one per blendshape; missing trailing weights count as
    /// 0, extra ones are ignored) and recomputes normals. `out` is reused: no allocation once
    /// it has the right size.
    pub fn deform(&self, weights: &[f32], out: &mut DeformedMesh) {
        self.deform_positions(weights, &mut out.positions);
        self.compute_normals(&out.positions, &mut out.normals);
    }

    /// Convenience: a freshly allocated deformed mesh.
    pub fn deformed(&self, weights: &[f32]) -> DeformedMesh {
        let mut m = DeformedMesh::default();
        self.deform(weights, &mut m);
        m
    }

    /// Positions only: `out = B0 + Σ a_j (B_j − B0)`, mm.
    pub fn deform_positions(&self, weights: &[f32], out: &mut Vec<Vec3>) {
        let n = self.vertex_count();
        out.resize(n, Vec3::ZERO);
        let active: Vec<(usize, f32)> = weights
            .iter()
            .take(self.blendshape_count())
            .enumerate()
            .filter(|(_, w)| **w != 0.0)
            .map(|(j, w)| (j, *w))
            .collect();
        let neutral = self.neutral();
        out.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                let base = c * CHUNK;
                chunk.copy_from_slice(&neutral[base..base + chunk.len()]);
                for &(j, w) in &active {
                    let b = &self.blendshapes()[j];
                    let starts = &self.chunk_starts[j];
                    let (s, e) = (starts[c] as usize, starts[c + 1] as usize);
                    for (&i, &d) in b.indices[s..e].iter().zip(&b.deltas[s..e]) {
                        chunk[i as usize - base] += w * d;
                    }
                }
            });
    }

    /// Area-weighted vertex normals of `positions`, welded across UV seams.
    pub fn compute_normals(&self, positions: &[Vec3], out: &mut Vec<Vec3>) {
        let tris = self.triangles();
        // Unnormalised face normals (length = 2 × area) are the area weights.
        let face: Vec<Vec3> = tris
            .par_iter()
            .map(|&[a, b, c]| {
                let (pa, pb, pc) = (
                    positions[a as usize],
                    positions[b as usize],
                    positions[c as usize],
                );
                (pb - pa).cross(pc - pa)
            })
            .collect();
        let group_normals: Vec<Vec3> = (0..self.group_count)
            .into_par_iter()
            .map(|g| {
                let (s, e) = (
                    self.group_tri_start[g] as usize,
                    self.group_tri_start[g + 1] as usize,
                );
                let sum: Vec3 = self.group_tris[s..e]
                    .iter()
                    .map(|&t| face[t as usize])
                    .sum();
                sum.normalize_or(Vec3::Z)
            })
            .collect();
        out.resize(positions.len(), Vec3::ZERO);
        out.par_iter_mut()
            .zip(self.normal_group.par_iter())
            .for_each(|(n, &g)| *n = group_normals[g as usize]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::{Blendshape, Material, Primitive, RigParts, SampleRegionSource};
    use glam::Vec2;

    /// A 2×2 quad grid in the z=0 plane facing +Z, with one shape lifting the centre.
    fn grid(n: usize) -> Rig {
        let mut positions = Vec::new();
        for y in 0..n {
            for x in 0..n {
                positions.push(Vec3::new(x as f32, y as f32, 0.0));
            }
        }
        let mut triangles = Vec::new();
        for y in 0..n - 1 {
            for x in 0..n - 1 {
                let i = (y * n + x) as u32;
                let n = n as u32;
                triangles.push([i, i + 1, i + n + 1]);
                triangles.push([i, i + n + 1, i + n]);
            }
        }
        let mut dense = vec![Vec3::ZERO; n * n];
        dense[n * n / 2] = Vec3::new(0.0, 0.0, 2.0);
        let tc = triangles.len() as u32;
        Rig::from_parts(RigParts {
            name: "grid".into(),
            uvs: vec![Vec2::ZERO; positions.len()],
            sample_region: (0..positions.len() as u32).collect(),
            positions,
            triangles,
            primitives: vec![Primitive {
                name: "p".into(),
                first_triangle: 0,
                triangle_count: tc,
                material: 0,
            }],
            materials: vec![Material::plain("m", [0.5; 3])],
            blendshapes: vec![Blendshape::from_dense("lift", &dense)],
            sample_region_source: SampleRegionSource::BuiltIn,
            landmarks: None,
        })
        .unwrap()
    }

    #[test]
    fn deformation_is_linear_in_weights() {
        let rig = grid(65); // > CHUNK vertices, so several chunks
        let m = rig.deformed(&[0.5]);
        let c = 65 * 65 / 2;
        assert!((m.positions[c].z - 1.0).abs() < 1e-6);
        assert_eq!(m.positions[0], rig.neutral()[0]);
        let flat = rig.deformed(&[]);
        assert!(flat.normals.iter().all(|n| (*n - Vec3::Z).length() < 1e-6));
        // Lifting the centre tilts its neighbours' normals away from it.
        assert!(m.normals[c + 1].x > 0.1);
    }

    #[test]
    fn chunk_starts_partition() {
        let idx = [0u32, 5, 4096, 4097, 9000];
        assert_eq!(chunk_starts(&idx, 9001), vec![0, 2, 4, 5]);
    }
}
