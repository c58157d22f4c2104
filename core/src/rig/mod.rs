//! Blendshape rigs (§4): a neutral mesh B0 and expression deltas B_j − B0.
//!
//! Conventions: positions in millimetres, in head (rig) space: right-handed, +Y up, the face
//! looks toward +Z (glTF convention). Triangles are counter-clockwise seen from the front.
//! A deformed mesh is `B0 + Σ a_j (B_j − B0)`; normals are recomputed after deformation, welded
//! across UV seams so that split vertices shade alike.

pub mod default_actor;
mod deform;
pub mod gaze;
pub mod gltf_import;
mod texture;

use std::path::Path;
use std::sync::Arc;

use glam::{Vec2, Vec3};

pub use deform::DeformedMesh;
pub use texture::{LUMA, TEXEL_SCALE, Texture, TextureLevel, srgb_to_linear};

use crate::{Error, Result};

/// How a material treats texture alpha (glTF `alphaMode`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlphaMode {
    /// Alpha ignored.
    Opaque,
    /// Texels with alpha below `cutoff` are discarded (glTF `MASK`; the ICT eyelashes).
    Mask { cutoff: f32 },
    /// glTF `BLEND`. The renderer has no blending; it treats these as `Mask { cutoff: 0.5 }`.
    Blend,
}

/// A surface material: linear base colour factor (RGBA) times an optional albedo texture.
#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    /// Linear RGBA factor (glTF `baseColorFactor`).
    pub base_color: [f32; 4],
    /// Albedo texture (glTF `baseColorTexture`), luminance only.
    pub texture: Option<Arc<Texture>>,
    pub alpha_mode: AlphaMode,
    /// When false, back faces are culled.
    pub double_sided: bool,
}

impl Material {
    /// A plain untextured opaque material.
    pub fn plain(name: &str, rgb: [f32; 3]) -> Self {
        Material {
            name: name.to_string(),
            base_color: [rgb[0], rgb[1], rgb[2], 1.0],
            texture: None,
            alpha_mode: AlphaMode::Opaque,
            double_sided: false,
        }
    }

    /// Linear luminance of the base colour factor.
    pub fn base_luma(&self) -> f32 {
        LUMA[0] * self.base_color[0] + LUMA[1] * self.base_color[1] + LUMA[2] * self.base_color[2]
    }
}

/// A contiguous run of triangles drawn with one material.
#[derive(Clone, Debug)]
pub struct Primitive {
    pub name: String,
    pub first_triangle: u32,
    pub triangle_count: u32,
    pub material: u32,
}

/// One blendshape's delta B_j − B0, stored sparsely: only vertices that move.
#[derive(Clone, Debug)]
pub struct Blendshape {
    pub name: String,
    /// Strictly increasing vertex indices.
    pub indices: Vec<u32>,
    /// Displacement of each listed vertex at weight 1, in mm.
    pub deltas: Vec<Vec3>,
}

impl Blendshape {
    /// Builds a sparse blendshape from a dense delta array, dropping vertices whose delta is
    /// exactly zero.
    pub fn from_dense(name: &str, dense: &[Vec3]) -> Self {
        let mut indices = Vec::new();
        let mut deltas = Vec::new();
        for (i, d) in dense.iter().enumerate() {
            if *d != Vec3::ZERO {
                indices.push(i as u32);
                deltas.push(*d);
            }
        }
        Blendshape {
            name: name.to_string(),
            indices,
            deltas,
        }
    }

    /// The dense delta of every vertex (zero where the shape does not move it).
    pub fn to_dense(&self, vertex_count: usize) -> Vec<Vec3> {
        let mut out = vec![Vec3::ZERO; vertex_count];
        for (&i, &d) in self.indices.iter().zip(&self.deltas) {
            out[i as usize] = d;
        }
        out
    }
}

/// Where a rig's sample region (§4.1.1) came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleRegionSource {
    /// glTF `_SAMPLE_REGION_NARROW`: hairline to jawline, without ears and neck.
    Narrow,
    /// glTF `_SAMPLE_REGION`.
    Full,
    /// Defined by the rig's author in code (the built-in actor).
    BuiltIn,
    /// The file has no sample-region attribute: every vertex of the first primitive is used.
    /// `ferncap rig info` reports this, as it usually makes a worse regressor.
    FirstPrimitive,
}

impl SampleRegionSource {
    pub fn describe(self) -> &'static str {
        match self {
            SampleRegionSource::Narrow => "_SAMPLE_REGION_NARROW attribute",
            SampleRegionSource::Full => "_SAMPLE_REGION attribute",
            SampleRegionSource::BuiltIn => "built-in",
            SampleRegionSource::FirstPrimitive => {
                "no sample-region attribute: the whole first primitive"
            }
        }
    }
}

/// Everything needed to build a [`Rig`]; [`Rig::from_parts`] validates it.
#[derive(Clone, Debug)]
pub struct RigParts {
    pub name: String,
    /// Neutral positions B0, mm.
    pub positions: Vec<Vec3>,
    /// Texture coordinates, glTF convention ((0,0) is the texture's top-left). Same length as
    /// `positions`, or empty for an untextured rig.
    pub uvs: Vec<Vec2>,
    pub triangles: Vec<[u32; 3]>,
    pub primitives: Vec<Primitive>,
    pub materials: Vec<Material>,
    pub blendshapes: Vec<Blendshape>,
    /// Vertex indices of the sample region.
    pub sample_region: Vec<u32>,
    pub sample_region_source: SampleRegionSource,
    /// Optional 68 facial landmarks (Multi-PIE order), as vertex indices.
    pub landmarks: Option<Vec<u32>>,
}

/// A validated blendshape rig. Construct with [`Rig::from_parts`], [`Rig::load`] or
/// [`Rig::default_actor`].
#[derive(Clone, Debug)]
pub struct Rig {
    parts: RigParts,
    /// How the rig was loaded: `default` or the file path given to [`Rig::load`].
    source: String,
    /// Triangles whose three vertices lie in the sample region.
    sample_triangles: Vec<u32>,
    /// Normal-welding groups: vertices of one primitive at the same neutral position share a
    /// group (UV seams split vertices; their normals must agree).
    normal_group: Vec<u32>,
    /// For each group, the triangles touching it (CSR: `group_tris[group_tri_start[g]..[g+1]]`).
    group_tri_start: Vec<u32>,
    group_tris: Vec<u32>,
    group_count: usize,
    /// Per blendshape, the offset into `indices` at which each vertex chunk starts (for parallel
    /// deformation).
    chunk_starts: Vec<Vec<u32>>,
    /// The eyes and their gaze shapes, when the rig has eyeball meshes and `eyeLook*` shapes.
    gaze: Option<gaze::Gaze>,
    /// Triangles of the eyeball meshes (iris, sclera).
    eye_triangles: Vec<u32>,
}

impl Rig {
    /// Validates the parts and precomputes what deformation needs.
    pub fn from_parts(mut parts: RigParts) -> Result<Self> {
        let what = parts.name.clone();
        let n = parts.positions.len();
        let err = |msg: String| Error::rig(&what, msg);
        if n == 0 {
            return Err(err("has no vertices".into()));
        }
        if n > u32::MAX as usize / 2 {
            return Err(err("has too many vertices".into()));
        }
        if let Some(i) = parts.positions.iter().position(|p| !p.is_finite()) {
            return Err(err(format!(
                "vertex {i} has a non-finite (NaN or infinite) position"
            )));
        }
        let max = crate::limits::MAX_COORD_MM;
        if let Some(i) = parts
            .positions
            .iter()
            .position(|p| p.abs().max_element() > max)
        {
            return Err(err(format!(
                "vertex {i} lies at {:?} mm, beyond ±{max} mm (100 m): the file's units or \
                 data are wrong",
                parts.positions[i].to_array()
            )));
        }
        if !parts.uvs.is_empty() && parts.uvs.len() != n {
            return Err(err(format!(
                "has {} texture coordinates for {n} vertices",
                parts.uvs.len()
            )));
        }
        if let Some(i) = parts.uvs.iter().position(|p| !p.is_finite()) {
            return Err(err(format!(
                "vertex {i} has a non-finite texture coordinate"
            )));
        }
        if parts.triangles.is_empty() {
            return Err(err("has no triangles".into()));
        }
        if let Some((t, tri)) = parts
            .triangles
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&i| i as usize >= n))
        {
            return Err(err(format!(
                "triangle {t} indexes vertex {:?}, but there are only {n} vertices",
                tri
            )));
        }
        if parts.materials.is_empty() {
            return Err(err("has no materials".into()));
        }
        let mut covered = 0u64;
        for p in &parts.primitives {
            if p.material as usize >= parts.materials.len() {
                return Err(err(format!(
                    "primitive {} uses missing material {}",
                    p.name, p.material
                )));
            }
            let end = p.first_triangle as u64 + p.triangle_count as u64;
            if end > parts.triangles.len() as u64 || p.first_triangle as u64 != covered {
                return Err(err(format!(
                    "primitive {} has a bad triangle range",
                    p.name
                )));
            }
            covered = end;
        }
        if covered != parts.triangles.len() as u64 {
            return Err(err("primitives do not cover every triangle".into()));
        }
        let most = crate::regress::validate::MAX_BLENDSHAPES;
        if parts.blendshapes.len() > most {
            return Err(err(format!(
                "has {} blendshapes; at most {most} are supported",
                parts.blendshapes.len()
            )));
        }
        let mut names = std::collections::HashSet::new();
        for b in &parts.blendshapes {
            if b.name.is_empty() {
                return Err(err("a blendshape has an empty name".into()));
            }
            if !names.insert(b.name.as_str()) {
                return Err(err(format!("blendshape name {:?} appears twice", b.name)));
            }
            if b.indices.len() != b.deltas.len() {
                return Err(err(format!(
                    "blendshape {} has {} indices and {} deltas",
                    b.name,
                    b.indices.len(),
                    b.deltas.len()
                )));
            }
            if b.indices.windows(2).any(|w| w[0] >= w[1])
                || b.indices.last().is_some_and(|&i| i as usize >= n)
            {
                return Err(err(format!(
                    "blendshape {} has unsorted or out-of-range vertex indices",
                    b.name
                )));
            }
            if b.deltas.iter().any(|d| !d.is_finite()) {
                return Err(err(format!(
                    "blendshape {} has a non-finite (NaN or infinite) delta",
                    b.name
                )));
            }
            if b.deltas.iter().any(|d| d.abs().max_element() > max) {
                return Err(err(format!(
                    "blendshape {} moves a vertex by more than ±{max} mm (100 m)",
                    b.name
                )));
            }
        }
        if parts.sample_region.is_empty() {
            return Err(err("has an empty sample region".into()));
        }
        if parts.sample_region.iter().any(|&i| i as usize >= n) {
            return Err(err("sample region indexes a missing vertex".into()));
        }
        if let Some(l) = &parts.landmarks
            && l.iter().any(|&i| i as usize >= n)
        {
            return Err(err("a landmark indexes a missing vertex".into()));
        }

        let mut in_region = vec![false; n];
        for &i in &parts.sample_region {
            in_region[i as usize] = true;
        }
        let sample_triangles: Vec<u32> = parts
            .triangles
            .iter()
            .enumerate()
            .filter(|(_, t)| t.iter().all(|&i| in_region[i as usize]))
            .map(|(k, _)| k as u32)
            .collect();
        if sample_triangles.is_empty() {
            return Err(err("sample region contains no whole triangle".into()));
        }

        let gaze = gaze::add_eye_rotation(&mut parts);
        let eye_triangles: Vec<u32> = parts
            .primitives
            .iter()
            .filter(|p| {
                gaze::is_eyeball(&p.name)
                    || gaze::is_eyeball(&parts.materials[p.material as usize].name)
            })
            .flat_map(|p| p.first_triangle..p.first_triangle + p.triangle_count)
            .collect();
        let (normal_group, group_count) = weld_groups(&parts);
        let mut counts = vec![0u32; group_count + 1];
        for t in &parts.triangles {
            for &i in t {
                counts[normal_group[i as usize] as usize + 1] += 1;
            }
        }
        for g in 0..group_count {
            counts[g + 1] += counts[g];
        }
        let group_tri_start = counts.clone();
        let mut fill = counts;
        let mut group_tris = vec![0u32; parts.triangles.len() * 3];
        for (k, t) in parts.triangles.iter().enumerate() {
            for &i in t {
                let g = normal_group[i as usize] as usize;
                group_tris[fill[g] as usize] = k as u32;
                fill[g] += 1;
            }
        }
        let chunk_starts = parts
            .blendshapes
            .iter()
            .map(|b| deform::chunk_starts(&b.indices, n))
            .collect();

        Ok(Rig {
            source: String::new(),
            parts,
            sample_triangles,
            normal_group,
            group_tri_start,
            group_tris,
            group_count,
            chunk_starts,
            gaze,
            eye_triangles,
        })
    }

    /// Loads a rig: `default` gives the built-in actor, anything else is a glTF 2.0 file
    /// (`.glb` or `.gltf`).
    pub fn load(spec: &str) -> Result<Self> {
        let mut rig = if spec == "default" {
            Self::default_actor()
        } else {
            gltf_import::import(Path::new(spec))?
        };
        rig.source = spec.to_string();
        Ok(rig)
    }

    /// How the rig was loaded (`default` or a path); empty when built from parts.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The built-in default actor: a procedurally modelled human head, deterministic.
    pub fn default_actor() -> Self {
        default_actor::build()
    }

    pub fn name(&self) -> &str {
        &self.parts.name
    }
    pub fn vertex_count(&self) -> usize {
        self.parts.positions.len()
    }
    pub fn triangle_count(&self) -> usize {
        self.parts.triangles.len()
    }
    /// Neutral positions B0, mm.
    pub fn neutral(&self) -> &[Vec3] {
        &self.parts.positions
    }
    pub fn uvs(&self) -> &[Vec2] {
        &self.parts.uvs
    }
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.parts.triangles
    }
    pub fn primitives(&self) -> &[Primitive] {
        &self.parts.primitives
    }
    pub fn materials(&self) -> &[Material] {
        &self.parts.materials
    }
    pub fn blendshapes(&self) -> &[Blendshape] {
        &self.parts.blendshapes
    }
    pub fn blendshape_count(&self) -> usize {
        self.parts.blendshapes.len()
    }
    pub fn blendshape_names(&self) -> Vec<String> {
        self.parts
            .blendshapes
            .iter()
            .map(|b| b.name.clone())
            .collect()
    }
    /// Index of the blendshape with this name.
    pub fn blendshape_index(&self, name: &str) -> Option<usize> {
        self.parts.blendshapes.iter().position(|b| b.name == name)
    }
    /// Vertex indices of the sample region (§4.1.1).
    pub fn sample_region(&self) -> &[u32] {
        &self.parts.sample_region
    }
    pub fn sample_region_source(&self) -> SampleRegionSource {
        self.parts.sample_region_source
    }
    /// Indices of the triangles wholly inside the sample region.
    /// The eyes and their gaze shapes (see [`gaze`]), when the rig has both.
    pub fn gaze(&self) -> Option<&gaze::Gaze> {
        self.gaze.as_ref()
    }

    /// Triangles of the eyeball meshes (iris, sclera, cornea), for sampling gaze.
    pub fn eye_triangles(&self) -> &[u32] {
        &self.eye_triangles
    }

    pub fn sample_triangles(&self) -> &[u32] {
        &self.sample_triangles
    }
    pub fn landmarks(&self) -> Option<&[u32]> {
        self.parts.landmarks.as_deref()
    }
    pub fn parts(&self) -> &RigParts {
        &self.parts
    }

    /// Axis-aligned bounds of the neutral mesh, mm.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        bounds_of(self.parts.positions.iter().copied())
    }

    /// Bounds of the neutral sample region, mm.
    pub fn sample_region_bounds(&self) -> (Vec3, Vec3) {
        bounds_of(
            self.parts
                .sample_region
                .iter()
                .map(|&i| self.parts.positions[i as usize]),
        )
    }

    /// Centroid of the neutral sample region, mm: where camera presets aim.
    pub fn face_center(&self) -> Vec3 {
        let s: Vec3 = self
            .parts
            .sample_region
            .iter()
            .map(|&i| self.parts.positions[i as usize])
            .sum();
        s / self.parts.sample_region.len() as f32
    }

    /// Surface area of the sample region on the neutral, mm².
    pub fn sample_region_area(&self) -> f32 {
        let p = &self.parts.positions;
        self.sample_triangles
            .iter()
            .map(|&t| {
                let [a, b, c] = self.parts.triangles[t as usize];
                0.5 * (p[b as usize] - p[a as usize])
                    .cross(p[c as usize] - p[a as usize])
                    .length()
            })
            .sum()
    }

    /// Parses `name=value,name=value` into a full weight vector (unnamed weights are 0).
    pub fn parse_weights(&self, spec: &str) -> Result<Vec<f32>> {
        let mut w = vec![0.0; self.blendshape_count()];
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (name, value) = item
                .split_once('=')
                .ok_or_else(|| Error::invalid("weights", format!("{item:?} is not name=value")))?;
            let j = self.blendshape_index(name.trim()).ok_or_else(|| {
                Error::invalid(
                    "weights",
                    format!(
                        "the rig {} has no blendshape {:?}",
                        self.name(),
                        name.trim()
                    ),
                )
            })?;
            let v: f32 = value.trim().parse().map_err(|_| {
                Error::invalid(
                    "weights",
                    format!("{value:?} is not a number (in {item:?})"),
                )
            })?;
            if !v.is_finite() {
                return Err(Error::invalid("weights", format!("{item:?} is not finite")));
            }
            w[j] = v;
        }
        Ok(w)
    }
}

fn bounds_of(it: impl Iterator<Item = Vec3>) -> (Vec3, Vec3) {
    it.fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p), hi.max(p)),
    )
}

/// Groups vertices of the same primitive that share a neutral position exactly.
fn weld_groups(parts: &RigParts) -> (Vec<u32>, usize) {
    let n = parts.positions.len();
    // Each vertex belongs to the primitive of the first triangle that uses it.
    let mut prim_of = vec![u32::MAX; n];
    for (pi, p) in parts.primitives.iter().enumerate() {
        for t in &parts.triangles
            [p.first_triangle as usize..(p.first_triangle + p.triangle_count) as usize]
        {
            for &i in t {
                if prim_of[i as usize] == u32::MAX {
                    prim_of[i as usize] = pi as u32;
                }
            }
        }
    }
    let mut map = std::collections::HashMap::with_capacity(n);
    let mut group = vec![0u32; n];
    for (i, p) in parts.positions.iter().enumerate() {
        let key = (prim_of[i], p.x.to_bits(), p.y.to_bits(), p.z.to_bits());
        let next = map.len() as u32;
        group[i] = *map.entry(key).or_insert(next);
    }
    (group, map.len())
}
