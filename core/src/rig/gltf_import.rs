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
//!
//! Malformed files give an error, never a panic: accessors are checked (element type, ranges,
//! strides, sparse indices) before the glTF crate reads them, the node hierarchy must be a
//! forest, and a rig may have at most 2²⁴ vertices and 2²⁷ vertices × morph targets.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use glam::{Mat3, Mat4, Vec2, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use gltf::mesh::Semantic;

use super::{
    AlphaMode, Blendshape, Material, Primitive, Rig, RigParts, SampleRegionSource, Texture,
};
use crate::{Error, Result, limits};

/// glTF is in metres; ferncap works in millimetres.
const METRES_TO_MM: f32 = 1000.0;

/// The most elements an accessor may have (16.7 M vertices is far beyond any face rig); a
/// sparse accessor without a buffer view is otherwise unbounded by the file's size.
const MAX_ELEMENTS: usize = 1 << 24;
/// The most vertices × morph targets (dense deltas are built while importing: 1.6 GB).
const MAX_DELTAS: usize = 1 << 27;

/// Imports a rig from a `.glb` or `.gltf` file (a regular file of at most
/// [`limits::MAX_RIG_BYTES`]).
pub fn import(path: &Path) -> Result<Rig> {
    let what = path.display().to_string();
    let bytes = limits::read_file(path, limits::MAX_RIG_BYTES, "rig file")?;
    import_bytes(&bytes, &what, path.parent())
}

/// Imports a rig from the bytes of a `.glb` or `.gltf` file. External buffer and image URIs
/// are resolved against `base` and must lie in it ([`limits::resolve_reference`]); without a
/// `base` only embedded data (`data:` URIs, the GLB binary chunk) is read.
pub fn import_bytes(bytes: &[u8], what: &str, base: Option<&Path>) -> Result<Rig> {
    let err = |m: String| Error::rig(what, m);
    // The glTF crate subtracts 12 from the GLB header's length unchecked, and reads past it.
    let mut bytes = bytes;
    if bytes.len() >= 12 && bytes.starts_with(b"glTF") {
        let len = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
        if len < 12 {
            return Err(err(format!(
                "is not a valid glTF 2.0 file: the GLB header gives a length of {len} bytes"
            )));
        }
        bytes = &bytes[..len.min(bytes.len())];
    }
    let gltf = gltf::Gltf::from_slice_without_validation(bytes)
        .map_err(|e| err(format!("is not a valid glTF 2.0 file: {e}")))?;
    validate(gltf.document.as_json())
        .map_err(|m| err(format!("is not a valid glTF 2.0 file: {m}")))?;
    let doc = gltf.document;
    // The glTF crate unwraps the percent-decoding of relative buffer URIs.
    for buffer in doc.buffers() {
        if let gltf::buffer::Source::Uri(uri) = buffer.source()
            && !uri.contains(':')
            && String::from_utf8(percent_decode_bytes(uri)).is_err()
        {
            return Err(err(format!(
                "buffer {} URI {uri:?} is not valid percent-encoded UTF-8",
                buffer.index()
            )));
        }
    }
    let buffers = load_buffers(&doc, base, gltf.blob, what)?;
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

/// The glTF crate's validation, after the one check its own validation assumes: the
/// primitive hook indexes `accessors` with the POSITION attribute unchecked.
fn validate(root: &gltf::json::Root) -> std::result::Result<(), String> {
    use gltf::json::validation::Validate;
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if let Some(i) = prim
                .attributes
                .values()
                .map(|i| i.value())
                .find(|&i| i >= root.accessors.len())
            {
                return Err(format!(
                    "mesh {m} primitive {p} uses accessor {i}, but there are {}",
                    root.accessors.len()
                ));
            }
        }
    }
    let mut errors = Vec::new();
    root.validate(root, gltf::json::Path::new, &mut |path, e| {
        errors.push(format!("{}: {e}", path()))
    });
    if errors.is_empty() {
        Ok(())
    } else {
        Err(format!("invalid glTF: {}", errors.join("; ")))
    }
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

/// The element types an accessor may have, and how to say so.
struct Kind {
    allowed: &'static [(DataType, Dimensions)],
    describe: &'static str,
}

const VEC3: Kind = Kind {
    allowed: &[(DataType::F32, Dimensions::Vec3)],
    describe: "float VEC3",
};
const SCALAR: Kind = Kind {
    allowed: &[(DataType::F32, Dimensions::Scalar)],
    describe: "float SCALAR",
};
const TEXCOORD: Kind = Kind {
    allowed: &[
        (DataType::F32, Dimensions::Vec2),
        (DataType::U8, Dimensions::Vec2),
        (DataType::U16, Dimensions::Vec2),
    ],
    describe: "VEC2 of float, unsigned byte or unsigned short",
};
const INDICES: Kind = Kind {
    allowed: &[
        (DataType::U8, Dimensions::Scalar),
        (DataType::U16, Dimensions::Scalar),
        (DataType::U32, Dimensions::Scalar),
    ],
    describe: "SCALAR of unsigned byte, short or int",
};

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
        let roots: Vec<gltf::Node<'a>> = match scene {
            Some(s) => s.nodes().collect(),
            None => {
                // no scene: every node that is nobody's child
                let mut is_child = vec![false; self.doc.nodes().len()];
                for n in self.doc.nodes() {
                    for c in n.children() {
                        if let Some(f) = is_child.get_mut(c.index()) {
                            *f = true;
                        }
                    }
                }
                self.doc
                    .nodes()
                    .filter(|n| !is_child.get(n.index()).copied().unwrap_or(true))
                    .collect()
            }
        };
        // Depth-first, iteratively: validation does not reject cycles, which would recurse
        // without end. Each node may be reached once (glTF: the hierarchy is a forest).
        let mut seen = vec![false; self.doc.nodes().len()];
        let mut stack: Vec<(gltf::Node<'a>, Mat4)> = roots
            .into_iter()
            .rev()
            .map(|n| (n, Mat4::IDENTITY))
            .collect();
        let mut nodes = Vec::new();
        while let Some((node, parent)) = stack.pop() {
            let i = node.index();
            if seen.get(i) != Some(&false) {
                return Err(self.err(format!(
                    "node {i} is reached twice: the node hierarchy has a cycle or a node with two parents"
                )));
            }
            seen[i] = true;
            let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
            let children: Vec<_> = node.children().collect();
            stack.extend(children.into_iter().rev().map(|c| (c, world)));
            nodes.push((node, world));
        }
        let mesh_nodes: Vec<_> = nodes
            .into_iter()
            .filter(|(n, _)| n.mesh().is_some())
            .collect();
        if mesh_nodes.is_empty() {
            return Err(self.err("has no mesh"));
        }
        // Bound memory before reading anything: accessor counts are bounded, but not how often
        // nodes instance a mesh, nor how many (data-free, sparse) targets a mesh has.
        let (mut vertices, mut targets) = (0usize, 0usize);
        for (node, _) in &mesh_nodes {
            let mut seen = std::collections::HashSet::new();
            for p in node.mesh().iter().flat_map(|m| m.primitives()) {
                if let Some(a) = p.get(&Semantic::Positions)
                    && seen.insert(a.index())
                {
                    vertices = vertices.saturating_add(a.count());
                    targets = targets.max(p.morph_targets().count());
                }
            }
        }
        if vertices > MAX_ELEMENTS || vertices.saturating_mul(targets) > MAX_DELTAS {
            return Err(self.err(format!(
                "is too large: {vertices} vertices and {targets} morph targets (at most {MAX_ELEMENTS} vertices and {MAX_DELTAS} vertices × targets are supported)"
            )));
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

    /// Checks everything the glTF crate's readers assume (and would panic on, or allocate
    /// without bound for): the element type, a bounded count, a stride no smaller than an
    /// element, data inside its buffer view and the view inside its buffer, sparse indices
    /// strictly increasing and in range.
    fn check_accessor(&self, a: &gltf::Accessor<'_>, what: &str, kind: &Kind) -> Result<()> {
        let what = format!("{what} accessor {}", a.index());
        let (ty, dims) = (a.data_type(), a.dimensions());
        if !kind.allowed.iter().any(|&(t, d)| t == ty && d == dims) {
            return Err(self.err(format!(
                "{what} must be {} (it is {ty:?} {dims:?})",
                kind.describe
            )));
        }
        let count = a.count();
        if count == 0 {
            return Err(self.err(format!("{what} is empty")));
        }
        if count > MAX_ELEMENTS {
            return Err(self.err(format!(
                "{what} has {count} elements, more than the {MAX_ELEMENTS} supported"
            )));
        }
        let elem = a.size();
        if let Some(view) = a.view() {
            self.check_range(&view, a.offset(), elem, count, &what)?;
        }
        match a.sparse() {
            Some(s) => {
                let n = s.count();
                if n == 0 {
                    return Err(self.err(format!("{what} has an empty sparse section")));
                }
                if n > count {
                    return Err(
                        self.err(format!("{what} has {n} sparse values for {count} elements"))
                    );
                }
                let values = s.values();
                self.check_range(
                    &values.view(),
                    values.offset(),
                    elem,
                    n,
                    &format!("{what} sparse values"),
                )?;
                let indices = s.indices();
                let size = indices.index_type().size();
                let view = indices.view();
                let bytes = self.check_range(
                    &view,
                    indices.offset(),
                    size,
                    n,
                    &format!("{what} sparse indices"),
                )?;
                let stride = view.stride().unwrap_or(size);
                let mut prev: Option<usize> = None;
                for k in 0..n {
                    let b = &bytes[k * stride..k * stride + size];
                    let i = match size {
                        1 => b[0] as usize,
                        2 => u16::from_le_bytes([b[0], b[1]]) as usize,
                        _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
                    };
                    if i >= count || prev.is_some_and(|p| i <= p) {
                        return Err(self.err(format!(
                            "{what} sparse indices must increase strictly and stay below {count} (index {k} is {i})"
                        )));
                    }
                    prev = Some(i);
                }
            }
            None if a.view().is_none() => {
                return Err(self.err(format!("{what} has no data")));
            }
            None => {}
        }
        Ok(())
    }

    /// Checks that `count` elements of `elem` bytes, `byteStride` apart, from `offset` in
    /// `view`, lie inside the view, and the view inside its buffer; returns those bytes.
    fn check_range(
        &self,
        view: &gltf::buffer::View<'_>,
        offset: usize,
        elem: usize,
        count: usize,
        what: &str,
    ) -> Result<&'a [u8]> {
        let stride = view.stride().unwrap_or(elem);
        if stride < elem {
            return Err(self.err(format!(
                "{what}: byteStride {stride} is smaller than an element ({elem} bytes)"
            )));
        }
        let buffer: &'a [u8] = self
            .buffers
            .get(view.buffer().index())
            .map_or(&[], |b| &b.0[..]);
        let start = view.offset();
        let view_bytes = start
            .checked_add(view.length())
            .and_then(|end| buffer.get(start..end))
            .ok_or_else(|| {
                self.err(format!(
                    "{what}: buffer view {} lies outside its buffer",
                    view.index()
                ))
            })?;
        stride
            .checked_mul(count - 1)
            .and_then(|n| n.checked_add(offset))
            .and_then(|n| n.checked_add(elem))
            .and_then(|end| view_bytes.get(offset..end))
            .ok_or_else(|| {
                self.err(format!(
                    "{what} reads outside its buffer view {}",
                    view.index()
                ))
            })
    }

    fn read_f32s<T: gltf::accessor::Item + Copy>(
        &self,
        a: gltf::Accessor<'a>,
        what: &str,
        kind: &Kind,
    ) -> Result<Vec<T>> {
        self.check_accessor(&a, what, kind)?;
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
        let mut first_prim: Option<(u32, u32)> = None; // (base, vertex count)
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
            let vcount = prim
                .get(&Semantic::Positions)
                .map(|a| a.count())
                .unwrap_or(0) as u32;
            if first_prim.is_none() {
                first_prim = Some((base, vcount));
            }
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
            let (base, count) = first_prim.unwrap_or((0, 0));
            if let Some(&bad) = idx.iter().find(|&&i| i >= count) {
                return Err(self.err(format!(
                    "mesh {mesh_name} extras.landmarks68 indexes vertex {bad}, but the mesh's first primitive has {count}"
                )));
            }
            self.parts.landmarks = Some(idx.into_iter().map(|i| i + base).collect());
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
        let positions = self.read_f32s::<[f32; 3]>(pos_acc, &format!("{pname} POSITION"), &VEC3)?;
        let n = positions.len();
        for p in &positions {
            self.parts
                .positions
                .push(world.transform_point3(Vec3::from_array(*p)) * METRES_TO_MM);
        }
        let uvs = match prim.get(&Semantic::TexCoords(0)) {
            Some(a) => {
                self.check_accessor(&a, &format!("{pname} TEXCOORD_0"), &TEXCOORD)?;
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
                        self.read_f32s::<[f32; 3]>(a, &what, &VEC3)?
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
                    Some(self.read_f32s::<f32>(a, &format!("{pname} _{attr}"), &SCALAR)?)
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
                self.check_accessor(&a, &format!("{pname} indices"), &INDICES)?;
                let reader = prim.reader(self.get_buffer());
                reader
                    .read_indices()
                    .ok_or_else(|| self.err(format!("{pname} index data is missing")))?
                    .into_u32()
                    .collect()
            }
            None => (0..vcount).collect(),
        };
        if !indices.len().is_multiple_of(3) {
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
        let pbr = m.pbr_metallic_roughness();
        // before the cache: every primitive drawn with a textured material needs UVs
        if !has_uv && pbr.base_color_texture().is_some() {
            return Err(self.err(format!("{pname} has a baseColorTexture but no TEXCOORD_0")));
        }
        if let Some(&i) = self.materials.get(&m.index()) {
            return Ok(i);
        }
        let factor = pbr.base_color_factor();
        if factor.iter().any(|v| !v.is_finite()) {
            return Err(self.err(format!("{pname} material has a non-finite baseColorFactor")));
        }
        let texture = match pbr.base_color_texture() {
            Some(info) => {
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
        // From the JSON: `Image::source` unwraps `mimeType` (for a bufferView) and `uri`
        // (otherwise), which validation does not require; the bytes are sniffed anyway.
        let json = self.doc.as_json().images.get(img.index());
        let view = json
            .and_then(|j| j.buffer_view)
            .map(|v| self.doc.views().nth(v.value()));
        let uri = json.and_then(|j| j.uri.as_deref());
        let bytes: Vec<u8> = match (view, uri) {
            (Some(view), _) => {
                let view =
                    view.ok_or_else(|| self.err(format!("texture {label}: missing buffer view")))?;
                let buf = self
                    .buffers
                    .get(view.buffer().index())
                    .ok_or_else(|| self.err(format!("texture {label}: missing buffer")))?;
                view.offset()
                    .checked_add(view.length())
                    .and_then(|end| buf.0.get(view.offset()..end))
                    .ok_or_else(|| self.err(format!("texture {label}: image data is truncated")))?
                    .to_vec()
            }
            (None, None) => {
                return Err(self.err(format!(
                    "texture {label} has neither a uri nor a bufferView"
                )));
            }
            (None, Some(uri)) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let (_, b64) = rest
                        .split_once(";base64,")
                        .ok_or_else(|| self.err(format!("{label}: unsupported data URI")))?;
                    decode_base64(b64)
                        .ok_or_else(|| self.err(format!("{label}: bad base64 data URI")))?
                } else {
                    let decoded = percent_decode(uri);
                    let path = limits::resolve_reference(self.base, &decoded, self.what)
                        .map_err(|e| self.err(format!("texture {label}: {e}")))?;
                    limits::read_file(&path, limits::MAX_IMAGE_FILE_BYTES, "texture image")
                        .map_err(|e| self.err(format!("texture {label} cannot be read: {e}")))?
                }
            }
        };
        let decoded = limits::decode_image(
            &bytes,
            &format!("{} texture {label}", self.what),
            limits::MAX_IMAGE_PIXELS,
        )?;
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

/// The buffers' bytes: the GLB binary chunk, `data:` URIs, or files next to the rig
/// ([`limits::resolve_reference`], at most [`limits::MAX_RIG_BYTES`] each). Each must hold at
/// least the buffer's `byteLength`; like the glTF crate, data is padded to a multiple of 4.
fn load_buffers(
    doc: &gltf::Document,
    base: Option<&Path>,
    mut blob: Option<Vec<u8>>,
    what: &str,
) -> Result<Vec<gltf::buffer::Data>> {
    let err = |m: String| Error::rig(what, format!("buffer data: {m}"));
    let mut out = Vec::new();
    for buffer in doc.buffers() {
        let i = buffer.index();
        let mut data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .take()
                .ok_or_else(|| err(format!("buffer {i} refers to a missing GLB binary chunk")))?,
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let b64 = rest.split_once(";base64,").map(|p| p.1).ok_or_else(|| {
                        err(format!("buffer {i} has a data URI that is not base64"))
                    })?;
                    decode_base64(b64)
                        .ok_or_else(|| err(format!("buffer {i} has a bad base64 data URI")))?
                } else if uri.contains(':') && !uri.starts_with("file:") {
                    return Err(err(format!(
                        "buffer {i} URI {uri:?} has an unsupported scheme (only relative file \
                         names and data: URIs are read)"
                    )));
                } else {
                    let path = limits::resolve_reference(base, &percent_decode(uri), what)
                        .map_err(|e| err(format!("buffer {i}: {e}")))?;
                    limits::read_file(&path, limits::MAX_RIG_BYTES, "glTF buffer")
                        .map_err(|e| err(format!("buffer {i}: {e}")))?
                }
            }
        };
        if data.len() < buffer.length() {
            return Err(err(format!(
                "buffer {i} holds {} bytes, but its byteLength is {}",
                data.len(),
                buffer.length()
            )));
        }
        while !data.len().is_multiple_of(4) {
            data.push(0);
        }
        out.push(gltf::buffer::Data(data));
    }
    Ok(out)
}

/// `%XX` (two hex digits) decoded; anything else, a lone `%` included, kept as it is (as the
/// glTF crate's own decoder does).
fn percent_decode_bytes(s: &str) -> Vec<u8> {
    let hex = |c: u8| (c as char).to_digit(16);
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2]))
        {
            out.push((h * 16 + l) as u8);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    out
}

fn percent_decode(s: &str) -> String {
    String::from_utf8_lossy(&percent_decode_bytes(s)).into_owned()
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
