//! The glTF test support shared by the `gltf_*` tests: a tiny glTF writer (`.gltf` with
//! base64 data URIs, and `.glb` containers), importing that asserts nothing panics, and the
//! fixtures the tests build on.

#![allow(dead_code)]

pub use std::panic::AssertUnwindSafe;
pub use std::path::{Path, PathBuf};
pub use std::sync::Arc;

pub use ferncap_core::rig::gltf_import;
pub use ferncap_core::rig::{AlphaMode, Rig, SampleRegionSource};
pub use glam::Vec3;
pub use serde_json::{Value, json};

// ---------------------------------------------------------------------------------------------
// A tiny glTF writer
// ---------------------------------------------------------------------------------------------

pub const FLOAT: u32 = 5126;
pub const UNSIGNED_BYTE: u32 = 5121;
pub const UNSIGNED_SHORT: u32 = 5123;
pub const UNSIGNED_INT: u32 = 5125;

/// Binary data, buffer views and accessors of one glTF asset (one buffer).
#[derive(Default, Clone)]
pub struct Doc {
    pub bin: Vec<u8>,
    pub views: Vec<Value>,
    pub accessors: Vec<Value>,
}

pub fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

pub fn flat3(v: &[[f32; 3]]) -> Vec<u8> {
    f32_bytes(v.iter().flatten().copied())
}

impl Doc {
    /// Appends bytes (4-aligned) as a new buffer view; returns its index.
    pub fn view(&mut self, bytes: &[u8]) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.views.push(json!({
            "buffer": 0,
            "byteOffset": offset,
            "byteLength": bytes.len(),
        }));
        self.views.len() - 1
    }

    pub fn accessor(&mut self, a: Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A VEC3 float POSITION accessor with `min`/`max` (over the finite values).
    pub fn positions(&mut self, p: &[[f32; 3]]) -> usize {
        let mut lo = [f32::MAX; 3];
        let mut hi = [f32::MIN; 3];
        for v in p {
            for k in 0..3 {
                if v[k].is_finite() {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
        }
        let view = self.view(&flat3(p));
        self.accessor(json!({
            "bufferView": view,
            "componentType": FLOAT,
            "count": p.len(),
            "type": "VEC3",
            "min": lo,
            "max": hi,
        }))
    }

    /// A VEC3 float accessor (morph target deltas).
    pub fn vec3(&mut self, d: &[[f32; 3]]) -> usize {
        let view = self.view(&flat3(d));
        self.accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": d.len(), "type": "VEC3",
        }))
    }

    pub fn vec2(&mut self, d: &[[f32; 2]]) -> usize {
        let view = self.view(&f32_bytes(d.iter().flatten().copied()));
        self.accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": d.len(), "type": "VEC2",
        }))
    }

    pub fn scalars(&mut self, d: &[f32]) -> usize {
        let view = self.view(&f32_bytes(d.iter().copied()));
        self.accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": d.len(), "type": "SCALAR",
        }))
    }

    pub fn indices16(&mut self, i: &[u16]) -> usize {
        let bytes: Vec<u8> = i.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_SHORT, "count": i.len(), "type": "SCALAR",
        }))
    }

    pub fn indices32(&mut self, i: &[u32]) -> usize {
        let bytes: Vec<u8> = i.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": i.len(), "type": "SCALAR",
        }))
    }

    pub fn indices8(&mut self, i: &[u8]) -> usize {
        let view = self.view(i);
        self.accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_BYTE, "count": i.len(), "type": "SCALAR",
        }))
    }

    /// A sparse VEC3 float accessor of `count` elements: `base` (a dense buffer view, or
    /// none: zeros) with `values` substituted at `indices` (stored as `index_type`).
    pub fn sparse_vec3(
        &mut self,
        count: usize,
        base: Option<&[[f32; 3]]>,
        index_type: u32,
        indices: &[u32],
        values: &[[f32; 3]],
    ) -> usize {
        let base_view = base.map(|b| {
            assert_eq!(b.len(), count);
            self.view(&flat3(b))
        });
        let ibytes: Vec<u8> = match index_type {
            UNSIGNED_BYTE => indices.iter().map(|&i| i as u8).collect(),
            UNSIGNED_SHORT => indices
                .iter()
                .flat_map(|&i| (i as u16).to_le_bytes())
                .collect(),
            _ => indices.iter().flat_map(|&i| i.to_le_bytes()).collect(),
        };
        let iv = self.view(&ibytes);
        let vv = self.view(&flat3(values));
        let mut a = json!({
            "componentType": FLOAT,
            "count": count,
            "type": "VEC3",
            "sparse": {
                "count": indices.len(),
                "indices": {"bufferView": iv, "componentType": index_type},
                "values": {"bufferView": vv},
            },
        });
        if let Some(v) = base_view {
            a["bufferView"] = json!(v);
        }
        self.accessor(a)
    }

    /// Adds `asset`, `buffers`, `bufferViews`, `accessors` to `root`; the buffer gets `uri`
    /// (none for a GLB's BIN chunk).
    pub fn complete(&self, root: &Value, uri: Option<String>) -> Value {
        let mut r = root.clone();
        r["asset"] = json!({"version": "2.0", "generator": "ferncap gltf_synthetic"});
        if !self.bin.is_empty() {
            let mut b = json!({"byteLength": self.bin.len()});
            if let Some(u) = uri {
                b["uri"] = json!(u);
            }
            r["buffers"] = json!([b]);
            r["bufferViews"] = json!(self.views);
        }
        if !self.accessors.is_empty() {
            r["accessors"] = json!(self.accessors);
        }
        r
    }

    /// A `.gltf` with the buffer embedded as a base64 data URI.
    pub fn gltf_bytes(&self, root: &Value) -> Vec<u8> {
        let uri = format!("data:application/octet-stream;base64,{}", base64(&self.bin));
        serde_json::to_vec_pretty(&self.complete(root, Some(uri))).unwrap()
    }

    /// A `.glb` with the buffer in the BIN chunk.
    pub fn glb_bytes(&self, root: &Value) -> Vec<u8> {
        glb(&self.complete(root, None), &self.bin)
    }

    /// Writes `.gltf` or `.glb` (by the extension of `name`) into the test directory.
    pub fn write(&self, root: &Value, name: &str) -> PathBuf {
        let bytes = if name.ends_with(".glb") {
            self.glb_bytes(root)
        } else {
            self.gltf_bytes(root)
        };
        write_file(name, &bytes)
    }
}

/// A GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with zeros.
pub fn glb(json: &Value, bin: &[u8]) -> Vec<u8> {
    let mut j = serde_json::to_vec(json).unwrap();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while !b.len().is_multiple_of(4) {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + if b.is_empty() { 0 } else { 8 + b.len() };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    if !b.is_empty() {
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&b);
    }
    assert_eq!(out.len(), total);
    out
}

pub fn base64(data: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        s.push(A[(n >> 18) as usize & 63] as char);
        s.push(A[(n >> 12) as usize & 63] as char);
        s.push(if c.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        s.push(if c.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    s
}

pub fn test_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-gltf-synthetic-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn write_file(name: &str, bytes: &[u8]) -> PathBuf {
    let p = test_dir().join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(&p, bytes).unwrap();
    p
}

pub fn png(w: u32, h: u32, rgba: &[u8]) -> Vec<u8> {
    let img = image::RgbaImage::from_raw(w, h, rgba.to_vec()).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

pub fn jpeg(w: u32, h: u32, gray: u8) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(w, h, image::Rgb([gray, gray, gray]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

// ---------------------------------------------------------------------------------------------
// Importing, asserting that nothing panics
// ---------------------------------------------------------------------------------------------

pub fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<String>()
        .cloned()
        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_default()
}

/// Imports `path`; fails the test if the importer unwinds.
pub fn try_import(path: &Path) -> Result<Rig, String> {
    match std::panic::catch_unwind(AssertUnwindSafe(|| gltf_import::import(path))) {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(e) => panic!(
            "importing {} panicked: {}",
            path.display(),
            panic_message(&*e)
        ),
    }
}

/// `import_bytes` with no base directory; fails the test if the importer unwinds.
pub fn try_import_bytes(bytes: &[u8], what: &str) -> Result<Rig, String> {
    match std::panic::catch_unwind(AssertUnwindSafe(|| {
        gltf_import::import_bytes(bytes, what, None)
    })) {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(e) => panic!("importing {what} panicked: {}", panic_message(&*e)),
    }
}

pub fn load(path: &Path) -> Rig {
    try_import(path).unwrap_or_else(|e| panic!("{} should import: {e}", path.display()))
}

/// Writes the asset, imports it, and checks that the error message contains `needle`.
pub fn expect_err(doc: &Doc, root: &Value, name: &str, needle: &str) -> String {
    let path = doc.write(root, name);
    match try_import(&path) {
        Ok(_) => panic!("{name} should not import"),
        Err(e) => {
            assert!(
                e.contains(needle),
                "{name}: error {e:?} should mention {needle:?}"
            );
            e
        }
    }
}

pub fn expect_bytes_err(bytes: &[u8], name: &str, needle: &str) -> String {
    let path = write_file(name, bytes);
    let e = match try_import(&path) {
        Ok(_) => panic!("{name} should not import"),
        Err(e) => e,
    };
    assert!(
        e.contains(needle),
        "{name}: error {e:?} should mention {needle:?}"
    );
    let e2 = try_import_bytes(bytes, name).expect_err(name);
    assert!(
        e2.contains(needle),
        "{name} (bytes): {e2:?} lacks {needle:?}"
    );
    e
}

pub fn assert_close(a: Vec3, b: Vec3, what: &str) {
    assert!((a - b).abs().max_element() < 1e-3, "{what}: {a:?} != {b:?}");
}

// ---------------------------------------------------------------------------------------------
// Fixtures
// ---------------------------------------------------------------------------------------------

/// A 0.1 m square in z = 0, counter-clockwise seen from +Z.
pub const QUAD: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.1, 0.0, 0.0],
    [0.1, 0.1, 0.0],
    [0.0, 0.1, 0.0],
];
pub const QUAD_UV: [[f32; 2]; 4] = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
pub const QUAD_IDX: [u16; 6] = [0, 1, 2, 0, 2, 3];
/// Target 0 lifts vertex 2 by 1 cm toward +Z; target 1 moves everything 2 mm up.
pub const T0: [[f32; 3]; 4] = [[0.0; 3], [0.0; 3], [0.0, 0.0, 0.01], [0.0; 3]];
pub const T1: [[f32; 3]; 4] = [[0.0, 0.002, 0.0]; 4];

pub fn mm(p: [f32; 3]) -> Vec3 {
    Vec3::from_array(p) * 1000.0
}

pub fn scene(nodes: Value, meshes: Value) -> Value {
    json!({"scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes, "meshes": meshes})
}

/// One quad with TEXCOORD_0, u16 indices and two dense targets "jawOpen" and "browUp".
pub fn quad_rig() -> (Doc, Value) {
    let mut d = Doc::default();
    let pos = d.positions(&QUAD);
    let uv = d.vec2(&QUAD_UV);
    let idx = d.indices16(&QUAD_IDX);
    let t0 = d.vec3(&T0);
    let t1 = d.vec3(&T1);
    let root = scene(
        json!([{"mesh": 0}]),
        json!([{
            "name": "face",
            "primitives": [{
                "attributes": {"POSITION": pos, "TEXCOORD_0": uv},
                "indices": idx,
                "targets": [{"POSITION": t0}, {"POSITION": t1}],
            }],
            "extras": {"targetNames": ["jawOpen", "browUp"]},
        }]),
    );
    (d, root)
}

pub fn prim0(root: &mut Value) -> &mut Value {
    &mut root["meshes"][0]["primitives"][0]
}

pub fn check_quad(rig: &Rig) {
    assert_eq!(rig.vertex_count(), 4);
    assert_eq!(rig.triangle_count(), 2);
    assert_eq!(rig.triangles(), &[[0, 1, 2], [0, 2, 3]]);
    assert_eq!(rig.blendshape_count(), 2);
    assert_eq!(rig.blendshape_names(), vec!["jawOpen", "browUp"]);
    assert_eq!(rig.blendshape_index("browUp"), Some(1));
    for (v, p) in rig.neutral().iter().zip(QUAD) {
        assert_close(*v, mm(p), "neutral in mm");
    }
    assert_eq!(rig.neutral()[2], Vec3::new(100.0, 100.0, 0.0));
    assert_eq!(rig.uvs().len(), 4);
    assert_eq!(rig.uvs()[1].to_array(), [1.0, 1.0]);
    // deltas in mm, stored sparsely
    let b0 = &rig.blendshapes()[0];
    assert_eq!(b0.indices, vec![2]);
    assert_close(b0.deltas[0], Vec3::new(0.0, 0.0, 10.0), "0.01 m = 10 mm");
    let b1 = &rig.blendshapes()[1];
    assert_eq!(b1.indices, vec![0, 1, 2, 3]);
    for d in &b1.deltas {
        assert_close(*d, Vec3::new(0.0, 2.0, 0.0), "2 mm up");
    }
    // deformation
    let m = rig.deformed(&[0.5, 1.0]);
    for (i, p) in QUAD.iter().enumerate() {
        let mut want = mm(*p) + Vec3::new(0.0, 2.0, 0.0);
        if i == 2 {
            want.z += 5.0;
        }
        assert_close(m.positions[i], want, "deformed");
    }
    let n = rig.deformed(&[0.0, 0.0]);
    assert_eq!(n.positions, rig.neutral());
    for nn in &n.normals {
        assert_close(*nn, Vec3::Z, "the quad faces +Z");
    }
    // one default material, one primitive
    assert_eq!(rig.primitives().len(), 1);
    assert_eq!(rig.primitives()[0].triangle_count, 2);
    assert_eq!(rig.materials().len(), 1);
    let mat = &rig.materials()[0];
    assert_eq!(mat.base_color, [1.0; 4]);
    assert!(mat.texture.is_none());
    assert_eq!(mat.alpha_mode, AlphaMode::Opaque);
    assert!(!mat.double_sided);
    // no sample-region attribute: the whole first primitive
    assert_eq!(
        rig.sample_region_source(),
        SampleRegionSource::FirstPrimitive
    );
    assert_eq!(rig.sample_region(), &[0, 1, 2, 3]);
    assert!(rig.landmarks().is_none());
}

/// A 3×3 vertex grid (0.05 m spacing), 8 triangles.
pub fn grid() -> (Vec<[f32; 3]>, Vec<[u16; 3]>) {
    let mut p = Vec::new();
    for y in 0..3 {
        for x in 0..3 {
            p.push([x as f32 * 0.05, y as f32 * 0.05, 0.0]);
        }
    }
    let mut t = Vec::new();
    for y in 0..2u16 {
        for x in 0..2u16 {
            let i = y * 3 + x;
            t.push([i, i + 1, i + 4]);
            t.push([i, i + 4, i + 3]);
        }
    }
    (p, t)
}

pub fn two_quads(shift: [f32; 3]) -> (Doc, Value) {
    let mut d = Doc::default();
    let mut prims = Vec::new();
    for q in 0..2 {
        let p: Vec<[f32; 3]> = QUAD
            .iter()
            .map(|v| {
                [
                    v[0] + shift[0] * q as f32,
                    v[1] + shift[1] * q as f32,
                    v[2] + shift[2] * q as f32,
                ]
            })
            .collect();
        let pos = d.positions(&p);
        let uv = d.vec2(&QUAD_UV);
        let idx = d.indices16(&QUAD_IDX);
        // target 0 moves vertex q (0 in the first quad, 1 in the second) by q+1 mm in z
        let mut t = [[0.0f32; 3]; 4];
        t[q][2] = 0.001 * (q + 1) as f32;
        let t0 = d.vec3(&t);
        let t1 = d.vec3(&T1);
        prims.push(json!({
            "attributes": {"POSITION": pos, "TEXCOORD_0": uv}, "indices": idx,
            "targets": [{"POSITION": t0}, {"POSITION": t1}],
        }));
    }
    let root = scene(
        json!([{"mesh": 0}]),
        json!([{"primitives": prims, "extras": {"targetNames": ["a", "b"]}}]),
    );
    (d, root)
}

/// Three quads with three materials, for textures: `image` is the JSON of image 0.
pub fn material_rig(d: &mut Doc, image: Value, with_sampler: bool) -> Value {
    let mut prims = Vec::new();
    for q in 0..3 {
        let p: Vec<[f32; 3]> = QUAD
            .iter()
            .map(|v| [v[0] + 0.2 * q as f32, v[1], v[2]])
            .collect();
        let pos = d.positions(&p);
        let uv = d.vec2(&QUAD_UV);
        let idx = d.indices16(&QUAD_IDX);
        let t0 = d.vec3(&T0);
        prims.push(json!({
            "attributes": {"POSITION": pos, "TEXCOORD_0": uv}, "indices": idx,
            "material": q, "targets": [{"POSITION": t0}],
        }));
    }
    let mut root = scene(
        json!([{"mesh": 0}]),
        json!([{"primitives": prims, "extras": {"targetNames": ["x"]}}]),
    );
    root["materials"] = json!([
        {
            "name": "skin",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.25, 0.5, 0.75, 1.0],
                "baseColorTexture": {"index": 0},
            },
        },
        {
            "name": "lashes",
            "pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "texCoord": 0}},
            "alphaMode": "MASK",
            "alphaCutoff": 0.3,
            "doubleSided": true,
        },
        {"name": "cornea", "alphaMode": "BLEND"},
    ]);
    root["textures"] = if with_sampler {
        root["samplers"] = json!([{"magFilter": 9729}]);
        json!([{"source": 0, "sampler": 0}])
    } else {
        json!([{"source": 0}])
    };
    root["images"] = json!([image]);
    root
}

/// 2×2 RGBA: white, black, mid grey, transparent red.
pub const TEXELS: [u8; 16] = [
    255, 255, 255, 255, 0, 0, 0, 255, 128, 128, 128, 255, 255, 0, 0, 0,
];

pub fn check_materials(rig: &Rig, what: &str) {
    let m = rig.materials();
    assert_eq!(m.len(), 3, "{what}");
    assert_eq!(m[0].name, "skin");
    assert_eq!(m[0].base_color, [0.25, 0.5, 0.75, 1.0]);
    assert_eq!(m[0].alpha_mode, AlphaMode::Opaque);
    assert!(!m[0].double_sided);
    let tex = m[0].texture.as_ref().expect("skin texture");
    assert_eq!((tex.width(), tex.height()), (2, 2));
    let lv = &tex.levels[0];
    let l: Vec<f32> = (0..4).map(|i| lv.luma_at(i)).collect();
    assert!((l[0] - 1.0).abs() < 1e-3, "{what}: white texel {}", l[0]);
    assert!(l[1].abs() < 1e-3, "black texel");
    assert!(
        (l[2] - 0.2158).abs() < 0.01,
        "sRGB 128 is linear 0.216: {}",
        l[2]
    );
    assert!(tex.has_alpha());

    assert_eq!(m[1].name, "lashes");
    assert_eq!(m[1].base_color, [1.0; 4]);
    assert_eq!(m[1].alpha_mode, AlphaMode::Mask { cutoff: 0.3 });
    assert!(m[1].double_sided);
    let tex1 = m[1].texture.as_ref().expect("lashes texture");
    assert!(Arc::ptr_eq(tex, tex1), "one image is decoded once");

    assert_eq!(m[2].alpha_mode, AlphaMode::Blend);
    assert!(m[2].texture.is_none());
    for (i, p) in rig.primitives().iter().enumerate() {
        assert_eq!(p.material as usize, i);
    }
}
