//! glTF 2.0 import (`.glb` and `.gltf`) of blendshape rigs.
//!
//! What is read:
//! - every mesh node of the default scene (or of the first scene), with its world transform
//!   applied (the linear part also to morph deltas), converted from metres to mm;
//! - triangle primitives; primitives that share a POSITION accessor share their vertices
//!   (the ICT rigs draw six primitives from one vertex buffer);
//! - POSITION morph targets, dense or sparse, named by `mesh.extras.targetNames`; every mesh with
//!   targets must have the same names, and every primitive of a mesh the same target count;
//! - TEXCOORD_0, `baseColorFactor`, `baseColorTexture` (PNG or JPEG, embedded or external),
//!   `alphaMode`/`alphaCutoff`, `doubleSided`;
//! - the sample region from the vertex attribute `_SAMPLE_REGION_NARROW` (preferred) or
//!   `_SAMPLE_REGION` (value > 0.5), and `mesh.extras.landmarks68` (vertex indices of that
//!   mesh's first primitive).
//!
//! Everything else (normals, other attributes, animations, skins) is ignored: normals are
//! recomputed after deformation.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use glam::{Mat3, Mat4, Vec2, Vec3};
use gltf::mesh::Mode;
use gltf::mesh::Semantic;

use super::{
    AlphaMode, Blendshape, Material, Primitive, Rig, RigParts, SampleRegionSource, Texture,
};
use crate::{Error, Result};

/// glTF is in metres; ferncap works in millimetres.
const METRES_TO_MM: f32 = 1000.0;

/// Imports a rig from a `.glb` or `.gltf` file.
pub fn import(path: &Path) -> Result<Rig> {
    let what = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    import_bytes(&bytes, &what, path.parent())
}

/// Imports a rig from the bytes of a `.glb` or `.gltf` file; external URIs are resolved
/// against `base`.
pub fn import_bytes(bytes: &[u8], what: &str, base: Option<&Path>) -> Result<Rig> {
    let err = |m: String| Error::rig(what, m);
    let gltf = gltf::Gltf::from_slice(bytes)
        .map_err(|e| err(format!("is not a valid glTF 2.0 file: {e}")))?;
    let doc = gltf.document;
    let buffers = gltf::import_buffers(&doc, base, gltf.blob)
        .map_err(|e| err(format!("buffer data: {e}")))?;
    let name = Path::new(what)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "rig".into());
    let mut b = Builder {
        what,
        doc: &doc,
        buffers: &buffers,
        base,
        parts: empty_parts(name),
        target_names: None,
        deltas: Vec::new(),
        narrow: Vec::new(),
        full: Vec::new(),
        has_narrow: false,
        has_full: false,
        first_primitive_vertices: Vec::new(),
        textures: HashMap::new(),
        materials: HashMap::new(),
    };
    b.run()?;
    Rig::from_parts(b.parts)
}

fn empty_parts(name: String) -> RigParts {
    RigParts {
        name,
        positions: vec![],
        uvs: vec![],
        triangles: vec![],
        primitives: vec![],
        materials: vec![],
        blendshapes: vec![],
        sample_region: vec![],
        sample_region_source: SampleRegionSource::FirstPrimitive,
        landmarks: None,
    }
}

struct Builder<'a> {
    what: &'a str,
    doc: &'a gltf::Document,
    buffers: &'a [gltf::buffer::Data],
    base: Option<&'a Path>,
    parts: RigParts,
    /// Target names, once the first mesh with targets is seen.
    target_names: Option<Vec<String>>,
    /// Dense deltas per target (grown as vertices are added).
    deltas: Vec<Vec<Vec3>>,
    narrow: Vec<bool>,
    full: Vec<bool>,
    has_narrow: bool,
    has_full: bool,
    first_primitive_vertices: Vec<u32>,
    textures: HashMap<usize, Arc<Texture>>,
    materials: HashMap<Option<usize>, u32>,
}

impl<'a> Builder<'a> {
    fn err(&self, m: impl Into<String>) -> Error {
        Error::rig(self.what, m)
    }

    fn run(&mut self) -> Result<()> {
        let scene = self
            .doc
            .default_scene()
            .or_else(|| self.doc.scenes().next());
        let mut nodes = Vec::new();
        match scene {
            Some(s) => {
                for n in s.nodes() {
                    collect_nodes(n, Mat4::IDENTITY, &mut nodes);
                }
            }
            None => {
                for n in self.doc.nodes() {
                    let m = Mat4::from_cols_array_2d(&n.transform().matrix());
                    nodes.push((n, m));
                }
            }
        }
        let mesh_nodes: Vec<_> = nodes
            .into_iter()
            .filter(|(n, _)| n.mesh().is_some())
            .collect();
        if mesh_nodes.is_empty() {
            return Err(self.err("has no mesh"));
        }
        for (node, world) in &mesh_nodes {
            if let Some(mesh) = node.mesh() {
                self.add_mesh(&mesh, *world)?;
            }
        }
        let names = self.target_names.take().ok_or_else(|| {
            self.err("has no morph targets: a blendshape rig needs POSITION morph targets (one per blendshape)")
        })?;
        let n = self.parts.positions.len();
        for (name, dense) in names.iter().zip(&self.deltas) {
            let mut d = dense.clone();
            d.resize(n, Vec3::ZERO);
            self.parts
                .blendshapes
                .push(Blendshape::from_dense(name, &d));
        }
        let (region, source) = if self.has_narrow {
            (&self.narrow, SampleRegionSource::Narrow)
        } else if self.has_full {
            (&self.full, SampleRegionSource::Full)
        } else {
            self.parts.sample_region = self.first_primitive_vertices.clone();
            self.parts.sample_region_source = SampleRegionSource::FirstPrimitive;
            return Ok(());
        };
        self.parts.sample_region = region
            .iter()
            .enumerate()
            .filter(|(_, v)| **v)
            .map(|(i, _)| i as u32)
            .collect();
        self.parts.sample_region_source = source;
        Ok(())
    }

    fn get_buffer(&self) -> impl Clone + Fn(gltf::Buffer<'_>) -> Option<&'a [u8]> {
        let buffers = self.buffers;
        move |b: gltf::Buffer<'_>| buffers.get(b.index()).map(|d| &d.0[..])
    }

    fn check_accessor(&self, a: &gltf::Accessor<'_>, what: &str) -> Result<()> {
        if a.count() == 0 {
            return Err(self.err(format!("{what} accessor {} is empty", a.index())));
        }
        if let Some(s) = a.sparse()
            && s.count() == 0
        {
            return Err(self.err(format!(
                "{what} accessor {} has an empty sparse section",
                a.index()
            )));
        }
        if a.view().is_none() && a.sparse().is_none() {
            return Err(self.err(format!("{what} accessor {} has no data", a.index())));
        }
        Ok(())
    }

    fn read_f32s<T: gltf::accessor::Item + Copy>(
        &self,
        a: gltf::Accessor<'a>,
        what: &str,
    ) -> Result<Vec<T>> {
        self.check_accessor(&a, what)?;
        if a.data_type() != gltf::accessor::DataType::F32 {
            return Err(self.err(format!("{what} accessor {} must be float", a.index())));
        }
        let count = a.count();
        let it = gltf::accessor::Iter::<T>::new(a, self.get_buffer())
            .ok_or_else(|| self.err(format!("{what} data is missing or truncated")))?;
        let v: Vec<T> = it.collect();
        if v.len() != count {
            return Err(self.err(format!("{what} data is truncated")));
        }
        Ok(v)
    }

    fn add_mesh(&mut self, mesh: &gltf::Mesh<'a>, world: Mat4) -> Result<()> {
        let mesh_name = mesh.name().unwrap_or("mesh").to_string();
        let extras: Option<serde_json::Value> = mesh
            .extras()
            .as_ref()
            .and_then(|r| serde_json::from_str(r.get()).ok());
        let names: Option<Vec<String>> = extras
            .as_ref()
            .and_then(|e| e.get("targetNames"))
            .and_then(|t| serde_json::from_value(t.clone()).ok());
        let linear = Mat3::from_mat4(world);
        if linear.determinant().abs() < 1e-12 {
            return Err(self.err(format!("mesh {mesh_name} has a degenerate node transform")));
        }
        let flip = linear.determinant() < 0.0;
        let mut vertex_base: HashMap<usize, u32> = HashMap::new();
        let mut target_count: Option<usize> = None;
        let mut first_prim_base: Option<u32> = None;
        for (pi, prim) in mesh.primitives().enumerate() {
            let pname = format!("{mesh_name} primitive {pi}");
            if prim.mode() != Mode::Triangles {
                return Err(self.err(format!(
                    "{pname} is {:?}; only triangle lists are supported",
                    prim.mode()
                )));
            }
            let pos_acc = prim
                .get(&Semantic::Positions)
                .ok_or_else(|| self.err(format!("{pname} has no POSITION")))?;
            let targets: Vec<_> = prim.morph_targets().collect();
            match target_count {
                None => target_count = Some(targets.len()),
                Some(c) if c != targets.len() => {
                    return Err(self.err(format!(
                        "{pname} has {} morph targets but the mesh's first primitive has {c}",
                        targets.len()
                    )));
                }
                _ => {}
            }
            if !targets.is_empty() {
                let names = names.clone().ok_or_else(|| {
                    self.err(format!(
                        "mesh {mesh_name} has morph targets but no extras.targetNames to name them"
                    ))
                })?;
                if names.len() != targets.len() {
                    return Err(self.err(format!(
                        "mesh {mesh_name} names {} targets in extras.targetNames but has {}",
                        names.len(),
                        targets.len()
                    )));
                }
                match &self.target_names {
                    None => {
                        self.target_names = Some(names.clone());
                        self.deltas = vec![Vec::new(); names.len()];
                    }
                    Some(existing) if *existing != names => {
                        return Err(self.err(format!(
                            "mesh {mesh_name} has different morph targets from an earlier mesh"
                        )));
                    }
                    _ => {}
                }
            }
            let base = match vertex_base.get(&pos_acc.index()) {
                Some(&b) => b,
                None => {
                    let b = self.add_vertices(&prim, pos_acc, &targets, world, linear, &pname)?;
                    vertex_base.insert(
                        prim.get(&Semantic::Positions)
                            .map(|a| a.index())
                            .unwrap_or(0),
                        b,
                    );
                    b
                }
            };
            if first_prim_base.is_none() {
                first_prim_base = Some(base);
            }
            let vcount = prim
                .get(&Semantic::Positions)
                .map(|a| a.count())
                .unwrap_or(0) as u32;
            self.add_triangles(&prim, base, vcount, flip, &pname)?;
            if self.parts.primitives.len() == 1 && self.first_primitive_vertices.is_empty() {
                self.first_primitive_vertices = (base..base + vcount).collect();
            }
        }
        if let Some(l) = extras.as_ref().and_then(|e| e.get("landmarks68")) {
            let idx: Vec<u32> = serde_json::from_value(l.clone()).map_err(|_| {
                self.err(format!(
                    "mesh {mesh_name} extras.landmarks68 is not a list of vertex indices"
                ))
            })?;
            let base = first_prim_base.unwrap_or(0);
            self.parts.landmarks = Some(idx.into_iter().map(|i| i.saturating_add(base)).collect());
        }
        Ok(())
    }

    fn add_vertices(
        &mut self,
        prim: &gltf::Primitive<'a>,
        pos_acc: gltf::Accessor<'a>,
        targets: &[gltf::mesh::MorphTarget<'a>],
        world: Mat4,
        linear: Mat3,
        pname: &str,
    ) -> Result<u32> {
        let base = self.parts.positions.len() as u32;
        let positions = self.read_f32s::<[f32; 3]>(pos_acc, &format!("{pname} POSITION"))?;
        let n = positions.len();
        for p in &positions {
            self.parts
                .positions
                .push(world.transform_point3(Vec3::from_array(*p)) * METRES_TO_MM);
        }
        let uvs = match prim.get(&Semantic::TexCoords(0)) {
            Some(a) => {
                self.check_accessor(&a, "TEXCOORD_0")?;
                let reader = prim.reader(self.get_buffer());
                let uv: Vec<Vec2> = reader
                    .read_tex_coords(0)
                    .ok_or_else(|| self.err(format!("{pname} TEXCOORD_0 data is missing")))?
                    .into_f32()
                    .map(Vec2::from_array)
                    .collect();
                if uv.len() != n {
                    return Err(self.err(format!(
                        "{pname} has {} texture coordinates for {n} vertices",
                        uv.len()
                    )));
                }
                uv
            }
            None => vec![Vec2::ZERO; n],
        };
        self.parts.uvs.extend(uvs);
        // morph targets
        for (k, t) in targets.iter().enumerate() {
            let dense = &mut self.deltas[k];
            dense.resize(base as usize, Vec3::ZERO);
            match t.positions() {
                Some(a) => {
                    let d = {
                        let what = format!("{pname} morph target {k}");
                        if a.count() != n {
                            return Err(Error::rig(
                                self.what,
                                format!("{what} has {} deltas for {n} vertices", a.count()),
                            ));
                        }
                        self.read_f32s::<[f32; 3]>(a, &what)?
                    };
                    let dense = &mut self.deltas[k];
                    dense.extend(
                        d.iter()
                            .map(|v| linear * Vec3::from_array(*v) * METRES_TO_MM),
                    );
                }
                None => self.deltas[k].resize(base as usize + n, Vec3::ZERO),
            }
        }
        // sample regions
        for (attr, is_narrow) in [("SAMPLE_REGION_NARROW", true), ("SAMPLE_REGION", false)] {
            let vals = match prim.get(&Semantic::Extras(attr.to_string())) {
                Some(a) => {
                    if a.count() != n {
                        return Err(self.err(format!(
                            "{pname} _{attr} has {} values for {n} vertices",
                            a.count()
                        )));
                    }
                    Some(self.read_f32s::<f32>(a, &format!("{pname} _{attr}"))?)
                }
                None => None,
            };
            let dst = if is_narrow {
                &mut self.narrow
            } else {
                &mut self.full
            };
            dst.resize(base as usize, false);
            match vals {
                Some(v) => {
                    dst.extend(v.iter().map(|x| *x > 0.5));
                    if is_narrow {
                        self.has_narrow = true
                    } else {
                        self.has_full = true
                    }
                }
                None => dst.resize(base as usize + n, false),
            }
        }
        Ok(base)
    }

    fn add_triangles(
        &mut self,
        prim: &gltf::Primitive<'a>,
        base: u32,
        vcount: u32,
        flip: bool,
        pname: &str,
    ) -> Result<()> {
        let indices: Vec<u32> = match prim.indices() {
            Some(a) => {
                self.check_accessor(&a, &format!("{pname} indices"))?;
                let reader = prim.reader(self.get_buffer());
                reader
                    .read_indices()
                    .ok_or_else(|| self.err(format!("{pname} index data is missing")))?
                    .into_u32()
                    .collect()
            }
            None => (0..vcount).collect(),
        };
        if indices.len() % 3 != 0 {
            return Err(self.err(format!(
                "{pname} has {} indices, not a multiple of 3",
                indices.len()
            )));
        }
        if let Some(&bad) = indices.iter().find(|&&i| i >= vcount) {
            return Err(self.err(format!("{pname} indexes vertex {bad}, but it has {vcount}")));
        }
        let material = self.material(
            prim.material(),
            prim.get(&Semantic::TexCoords(0)).is_some(),
            pname,
        )?;
        let first = self.parts.triangles.len() as u32;
        for t in indices.chunks_exact(3) {
            let (a, b, c) = (t[0] + base, t[1] + base, t[2] + base);
            self.parts
                .triangles
                .push(if flip { [a, c, b] } else { [a, b, c] });
        }
        let count = self.parts.triangles.len() as u32 - first;
        let name = self.parts.materials[material as usize].name.clone();
        self.parts.primitives.push(Primitive {
            name,
            first_triangle: first,
            triangle_count: count,
            material,
        });
        Ok(())
    }

    fn material(&mut self, m: gltf::Material<'a>, has_uv: bool, pname: &str) -> Result<u32> {
        if let Some(&i) = self.materials.get(&m.index()) {
            return Ok(i);
        }
        let pbr = m.pbr_metallic_roughness();
        let factor = pbr.base_color_factor();
        if factor.iter().any(|v| !v.is_finite()) {
            return Err(self.err(format!("{pname} material has a non-finite baseColorFactor")));
        }
        let texture = match pbr.base_color_texture() {
            Some(info) => {
                if !has_uv {
                    return Err(
                        self.err(format!("{pname} has a baseColorTexture but no TEXCOORD_0"))
                    );
                }
                if info.tex_coord() != 0 {
                    return Err(self.err(format!(
                        "{pname} baseColorTexture uses TEXCOORD_{}; only 0 is supported",
                        info.tex_coord()
                    )));
                }
                Some(self.texture(info.texture().source())?)
            }
            None => None,
        };
        let alpha_mode = match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => AlphaMode::Opaque,
            gltf::material::AlphaMode::Mask => AlphaMode::Mask {
                cutoff: m.alpha_cutoff().unwrap_or(0.5),
            },
            gltf::material::AlphaMode::Blend => AlphaMode::Blend,
        };
        let name = m
            .name()
            .map(str::to_string)
            .unwrap_or_else(|| format!("material{}", self.parts.materials.len()));
        self.parts.materials.push(Material {
            name,
            base_color: factor,
            texture,
            alpha_mode,
            double_sided: m.double_sided(),
        });
        let idx = self.parts.materials.len() as u32 - 1;
        self.materials.insert(m.index(), idx);
        Ok(idx)
    }

    fn texture(&mut self, img: gltf::Image<'a>) -> Result<Arc<Texture>> {
        if let Some(t) = self.textures.get(&img.index()) {
            return Ok(t.clone());
        }
        let label = img
            .name()
            .map(str::to_string)
            .unwrap_or_else(|| format!("image {}", img.index()));
        let bytes: Vec<u8> = match img.source() {
            gltf::image::Source::View { view, .. } => {
                let buf = self
                    .buffers
                    .get(view.buffer().index())
                    .ok_or_else(|| self.err(format!("{label}: missing buffer")))?;
                buf.0
                    .get(view.offset()..view.offset() + view.length())
                    .ok_or_else(|| self.err(format!("{label}: image data is truncated")))?
                    .to_vec()
            }
            gltf::image::Source::Uri { uri, .. } => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let (_, b64) = rest
                        .split_once(";base64,")
                        .ok_or_else(|| self.err(format!("{label}: unsupported data URI")))?;
                    decode_base64(b64)
                        .ok_or_else(|| self.err(format!("{label}: bad base64 data URI")))?
                } else {
                    let decoded = percent_decode(uri);
                    let path = self
                        .base
                        .map(|b| b.join(&decoded))
                        .unwrap_or_else(|| decoded.clone().into());
                    std::fs::read(&path).map_err(|e| {
                        self.err(format!(
                            "texture {label} ({}) cannot be read: {e}",
                            path.display()
                        ))
                    })?
                }
            }
        };
        let decoded = image::load_from_memory(&bytes)
            .map_err(|e| self.err(format!("texture {label} cannot be decoded: {e}")))?;
        let rgba = decoded.to_rgba8();
        let tex = Arc::new(Texture::from_rgba8(
            &label,
            rgba.width(),
            rgba.height(),
            rgba.as_raw(),
            true,
        )?);
        self.textures.insert(img.index(), tex.clone());
        Ok(tex)
    }
}

fn collect_nodes<'a>(node: gltf::Node<'a>, parent: Mat4, out: &mut Vec<(gltf::Node<'a>, Mat4)>) {
    if out.len() > 100_000 {
        return; // cyclic or absurd hierarchies are rejected by validation; this bounds recursion
    }
    let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
    out.push((node.clone(), world));
    for c in node.children() {
        collect_nodes(c, world, out);
    }
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let Ok(v) =
                u8::from_str_radix(std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("zz"), 16)
        {
            out.push(v);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn decode_base64(s: &str) -> Option<Vec<u8>> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        })
    };
    let bytes: Vec<u8> = s
        .bytes()
        .filter(|c| !c.is_ascii_whitespace() && *c != b'=')
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= val(c)? << (18 - 6 * i);
        }
        let n = chunk.len();
        if n < 2 {
            return None;
        }
        out.push((acc >> 16) as u8);
        if n > 2 {
            out.push((acc >> 8) as u8);
        }
        if n > 3 {
            out.push(acc as u8);
        }
    }
    Some(out)
}
