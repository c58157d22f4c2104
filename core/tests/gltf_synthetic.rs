//! glTF import on small synthetic files written by the tests themselves: a tiny glTF writer
//! (`.gltf` with base64 data URIs, and `.glb` containers), then one test per feature the
//! importer reads, and malformed files that must give an error (never a panic).

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ferncap_core::rig::gltf_import;
use ferncap_core::rig::{AlphaMode, Rig, SampleRegionSource};
use glam::Vec3;
use serde_json::{Value, json};

// ---------------------------------------------------------------------------------------------
// A tiny glTF writer
// ---------------------------------------------------------------------------------------------

const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

/// Binary data, buffer views and accessors of one glTF asset (one buffer).
#[derive(Default, Clone)]
struct Doc {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn flat3(v: &[[f32; 3]]) -> Vec<u8> {
    f32_bytes(v.iter().flatten().copied())
}

impl Doc {
    /// Appends bytes (4-aligned) as a new buffer view; returns its index.
    fn view(&mut self, bytes: &[u8]) -> usize {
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

    fn accessor(&mut self, a: Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A VEC3 float POSITION accessor with `min`/`max` (over the finite values).
    fn positions(&mut self, p: &[[f32; 3]]) -> usize {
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
    fn vec3(&mut self, d: &[[f32; 3]]) -> usize {
        let view = self.view(&flat3(d));
        self.accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": d.len(), "type": "VEC3",
        }))
    }

    fn vec2(&mut self, d: &[[f32; 2]]) -> usize {
        let view = self.view(&f32_bytes(d.iter().flatten().copied()));
        self.accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": d.len(), "type": "VEC2",
        }))
    }

    fn scalars(&mut self, d: &[f32]) -> usize {
        let view = self.view(&f32_bytes(d.iter().copied()));
        self.accessor(json!({
            "bufferView": view, "componentType": FLOAT, "count": d.len(), "type": "SCALAR",
        }))
    }

    fn indices16(&mut self, i: &[u16]) -> usize {
        let bytes: Vec<u8> = i.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_SHORT, "count": i.len(), "type": "SCALAR",
        }))
    }

    fn indices32(&mut self, i: &[u32]) -> usize {
        let bytes: Vec<u8> = i.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": i.len(), "type": "SCALAR",
        }))
    }

    fn indices8(&mut self, i: &[u8]) -> usize {
        let view = self.view(i);
        self.accessor(json!({
            "bufferView": view, "componentType": UNSIGNED_BYTE, "count": i.len(), "type": "SCALAR",
        }))
    }

    /// A sparse VEC3 float accessor of `count` elements: `base` (a dense buffer view, or
    /// none: zeros) with `values` substituted at `indices` (stored as `index_type`).
    fn sparse_vec3(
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
    fn complete(&self, root: &Value, uri: Option<String>) -> Value {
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
    fn gltf_bytes(&self, root: &Value) -> Vec<u8> {
        let uri = format!("data:application/octet-stream;base64,{}", base64(&self.bin));
        serde_json::to_vec_pretty(&self.complete(root, Some(uri))).unwrap()
    }

    /// A `.glb` with the buffer in the BIN chunk.
    fn glb_bytes(&self, root: &Value) -> Vec<u8> {
        glb(&self.complete(root, None), &self.bin)
    }

    /// Writes `.gltf` or `.glb` (by the extension of `name`) into the test directory.
    fn write(&self, root: &Value, name: &str) -> PathBuf {
        let bytes = if name.ends_with(".glb") {
            self.glb_bytes(root)
        } else {
            self.gltf_bytes(root)
        };
        write_file(name, &bytes)
    }
}

/// A GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with zeros.
fn glb(json: &Value, bin: &[u8]) -> Vec<u8> {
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

fn base64(data: &[u8]) -> String {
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

fn test_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-gltf-synthetic-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_file(name: &str, bytes: &[u8]) -> PathBuf {
    let p = test_dir().join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(&p, bytes).unwrap();
    p
}

fn png(w: u32, h: u32, rgba: &[u8]) -> Vec<u8> {
    let img = image::RgbaImage::from_raw(w, h, rgba.to_vec()).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn jpeg(w: u32, h: u32, gray: u8) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(w, h, image::Rgb([gray, gray, gray]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

// ---------------------------------------------------------------------------------------------
// Importing, asserting that nothing panics
// ---------------------------------------------------------------------------------------------

fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<String>()
        .cloned()
        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_default()
}

/// Imports `path`; fails the test if the importer unwinds.
fn try_import(path: &Path) -> Result<Rig, String> {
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
fn try_import_bytes(bytes: &[u8], what: &str) -> Result<Rig, String> {
    match std::panic::catch_unwind(AssertUnwindSafe(|| {
        gltf_import::import_bytes(bytes, what, None)
    })) {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(e) => panic!("importing {what} panicked: {}", panic_message(&*e)),
    }
}

fn load(path: &Path) -> Rig {
    try_import(path).unwrap_or_else(|e| panic!("{} should import: {e}", path.display()))
}

/// Writes the asset, imports it, and checks that the error message contains `needle`.
fn expect_err(doc: &Doc, root: &Value, name: &str, needle: &str) -> String {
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

fn expect_bytes_err(bytes: &[u8], name: &str, needle: &str) -> String {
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

fn assert_close(a: Vec3, b: Vec3, what: &str) {
    assert!((a - b).abs().max_element() < 1e-3, "{what}: {a:?} != {b:?}");
}

// ---------------------------------------------------------------------------------------------
// Fixtures
// ---------------------------------------------------------------------------------------------

/// A 0.1 m square in z = 0, counter-clockwise seen from +Z.
const QUAD: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.1, 0.0, 0.0],
    [0.1, 0.1, 0.0],
    [0.0, 0.1, 0.0],
];
const QUAD_UV: [[f32; 2]; 4] = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
const QUAD_IDX: [u16; 6] = [0, 1, 2, 0, 2, 3];
/// Target 0 lifts vertex 2 by 1 cm toward +Z; target 1 moves everything 2 mm up.
const T0: [[f32; 3]; 4] = [[0.0; 3], [0.0; 3], [0.0, 0.0, 0.01], [0.0; 3]];
const T1: [[f32; 3]; 4] = [[0.0, 0.002, 0.0]; 4];

fn mm(p: [f32; 3]) -> Vec3 {
    Vec3::from_array(p) * 1000.0
}

fn scene(nodes: Value, meshes: Value) -> Value {
    json!({"scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes, "meshes": meshes})
}

/// One quad with TEXCOORD_0, u16 indices and two dense targets "jawOpen" and "browUp".
fn quad_rig() -> (Doc, Value) {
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

fn prim0(root: &mut Value) -> &mut Value {
    &mut root["meshes"][0]["primitives"][0]
}

// ---------------------------------------------------------------------------------------------
// 1. Minimal quad with dense targets
// ---------------------------------------------------------------------------------------------

fn check_quad(rig: &Rig) {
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

#[test]
fn quad_with_dense_targets_gltf_and_glb() {
    let (d, root) = quad_rig();
    let p = d.write(&root, "quad.gltf");
    let rig = load(&p);
    check_quad(&rig);
    assert_eq!(rig.name(), "quad");

    let p = d.write(&root, "quad.glb");
    let rig = load(&p);
    check_quad(&rig);

    // Rig::load takes the same path; import_bytes works without a base for embedded data
    let rig = Rig::load(p.to_str().unwrap()).unwrap();
    check_quad(&rig);
    let rig = try_import_bytes(&d.glb_bytes(&root), "some/dir/actor.glb").unwrap();
    check_quad(&rig);
    assert_eq!(rig.name(), "actor");
    let rig = try_import_bytes(&d.gltf_bytes(&root), "actor.gltf").unwrap();
    check_quad(&rig);
}

#[test]
fn index_types_and_unindexed_primitives() {
    // u8 and u32 indices give the same triangles; no indices means 0, 1, 2, ...
    for kind in ["u8", "u32", "none"] {
        let mut d = Doc::default();
        let tri_list: Vec<[f32; 3]> = [0usize, 1, 2, 0, 2, 3].iter().map(|&i| QUAD[i]).collect();
        let (pos, idx, t0) = match kind {
            "u8" => (
                d.positions(&QUAD),
                Some(d.indices8(&[0, 1, 2, 0, 2, 3])),
                d.vec3(&T0),
            ),
            "u32" => (
                d.positions(&QUAD),
                Some(d.indices32(&[0, 1, 2, 0, 2, 3])),
                d.vec3(&T0),
            ),
            _ => (
                d.positions(&tri_list),
                None,
                d.vec3(&[[0.0, 0.0, 0.001]; 6]),
            ),
        };
        let mut prim = json!({"attributes": {"POSITION": pos}, "targets": [{"POSITION": t0}]});
        if let Some(i) = idx {
            prim["indices"] = json!(i);
        }
        let root = scene(
            json!([{"mesh": 0}]),
            json!([{"primitives": [prim], "extras": {"targetNames": ["a"]}}]),
        );
        let rig = load(&d.write(&root, &format!("index-{kind}.glb")));
        assert_eq!(rig.triangle_count(), 2, "{kind}");
        if kind == "none" {
            assert_eq!(rig.vertex_count(), 6);
            assert_eq!(rig.triangles(), &[[0, 1, 2], [3, 4, 5]]);
            // no TEXCOORD_0: zero UVs
            assert!(rig.uvs().iter().all(|u| *u == glam::Vec2::ZERO));
        } else {
            assert_eq!(rig.vertex_count(), 4);
            assert_eq!(rig.triangles(), &[[0, 1, 2], [0, 2, 3]], "{kind}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 2. Sparse morph targets
// ---------------------------------------------------------------------------------------------

#[test]
fn sparse_targets_with_and_without_base_view() {
    for index_type in [UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT] {
        let mut d = Doc::default();
        let pos = d.positions(&QUAD);
        let idx = d.indices16(&QUAD_IDX);
        // no bufferView: zeros except vertices 1 and 3
        let s0 = d.sparse_vec3(
            4,
            None,
            index_type,
            &[1, 3],
            &[[0.0, 0.0, 0.004], [-0.001, 0.0, 0.0]],
        );
        // on top of a dense base: every vertex 1 mm in x, vertex 2 replaced
        let s1 = d.sparse_vec3(
            4,
            Some(&[[0.001, 0.0, 0.0]; 4]),
            index_type,
            &[2],
            &[[0.0, -0.003, 0.0]],
        );
        // a dense target alongside
        let t2 = d.vec3(&T0);
        let root = scene(
            json!([{"mesh": 0}]),
            json!([{
                "primitives": [{
                    "attributes": {"POSITION": pos}, "indices": idx,
                    "targets": [{"POSITION": s0}, {"POSITION": s1}, {"POSITION": t2}],
                }],
                "extras": {"targetNames": ["sparse", "sparseOnBase", "dense"]},
            }]),
        );
        for name in [
            format!("sparse-{index_type}.gltf"),
            format!("sparse-{index_type}.glb"),
        ] {
            let rig = load(&d.write(&root, &name));
            assert_eq!(rig.blendshape_count(), 3);
            let b = &rig.blendshapes()[0];
            assert_eq!(b.indices, vec![1, 3], "{name}");
            assert_close(b.deltas[0], Vec3::new(0.0, 0.0, 4.0), "sparse v1");
            assert_close(b.deltas[1], Vec3::new(-1.0, 0.0, 0.0), "sparse v3");
            let b = &rig.blendshapes()[1];
            assert_eq!(b.indices, vec![0, 1, 2, 3], "{name}");
            for (k, d) in b.deltas.iter().enumerate() {
                let want = if k == 2 {
                    Vec3::new(0.0, -3.0, 0.0)
                } else {
                    Vec3::new(1.0, 0.0, 0.0)
                };
                assert_close(*d, want, "sparse on base");
            }
            assert_eq!(rig.blendshapes()[2].indices, vec![2]);
            let m = rig.deformed(&[1.0, 0.0, 0.0]);
            assert_close(m.positions[0], mm(QUAD[0]), "v0 does not move");
            assert_close(m.positions[2], mm(QUAD[2]), "v2 does not move");
            assert_close(
                m.positions[1],
                mm(QUAD[1]) + Vec3::new(0.0, 0.0, 4.0),
                "v1 moves",
            );
            assert_close(
                m.positions[3],
                mm(QUAD[3]) + Vec3::new(-1.0, 0.0, 0.0),
                "v3 moves",
            );
            let m = rig.deformed(&[0.0, 0.5, 0.0]);
            assert_close(
                m.positions[2],
                mm(QUAD[2]) + Vec3::new(0.0, -1.5, 0.0),
                "v2 half",
            );
            assert_close(
                m.positions[3],
                mm(QUAD[3]) + Vec3::new(0.5, 0.0, 0.0),
                "v3 half",
            );
        }
    }
}

#[test]
fn sparse_neutral_positions() {
    // POSITION itself may be sparse (on a base view)
    let mut d = Doc::default();
    let pos = d.sparse_vec3(
        4,
        Some(&[[0.0; 3], [0.1, 0.0, 0.0], [0.0; 3], [0.0, 0.1, 0.0]]),
        UNSIGNED_SHORT,
        &[2],
        &[[0.1, 0.1, 0.0]],
    );
    let (_, mut root) = quad_rig();
    d.accessors[pos]["min"] = json!([0.0, 0.0, 0.0]);
    d.accessors[pos]["max"] = json!([0.1, 0.1, 0.0]);
    let uv = d.vec2(&QUAD_UV);
    let idx = d.indices16(&QUAD_IDX);
    let t0 = d.vec3(&T0);
    let t1 = d.vec3(&T1);
    *prim0(&mut root) = json!({
        "attributes": {"POSITION": pos, "TEXCOORD_0": uv}, "indices": idx,
        "targets": [{"POSITION": t0}, {"POSITION": t1}],
    });
    let rig = load(&d.write(&root, "sparse-neutral.glb"));
    check_quad(&rig);
}

// ---------------------------------------------------------------------------------------------
// 3. Primitives sharing one vertex buffer (the ICT layout)
// ---------------------------------------------------------------------------------------------

/// A 3×3 vertex grid (0.05 m spacing), 8 triangles.
fn grid() -> (Vec<[f32; 3]>, Vec<[u16; 3]>) {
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

#[test]
fn primitives_sharing_accessors() {
    let (p, tris) = grid();
    let mut d = Doc::default();
    let pos = d.positions(&p);
    let uv = d.vec2(
        &p.iter()
            .map(|v| [v[0] * 10.0, v[1] * 10.0])
            .collect::<Vec<_>>(),
    );
    let dz: Vec<[f32; 3]> = (0..9).map(|i| [0.0, 0.0, i as f32 * 0.001]).collect();
    let t0 = d.vec3(&dz);
    let t1 = d.sparse_vec3(9, None, UNSIGNED_SHORT, &[4], &[[0.0, 0.01, 0.0]]);
    let region: Vec<f32> = (0..9).map(|i| if i < 6 { 1.0 } else { 0.0 }).collect();
    let narrow = d.scalars(&region);
    // six primitives: 2, 2, 1, 1, 1, 1 triangles; materials 0, 1, 0, 2, 1, 2
    let split = [2usize, 2, 1, 1, 1, 1];
    let mats = [0usize, 1, 0, 2, 1, 2];
    let mut prims = Vec::new();
    let mut k = 0;
    for (n, m) in split.iter().zip(mats) {
        let flat: Vec<u16> = tris[k..k + n].iter().flatten().copied().collect();
        k += n;
        let idx = d.indices16(&flat);
        prims.push(json!({
            "attributes": {"POSITION": pos, "TEXCOORD_0": uv, "_SAMPLE_REGION_NARROW": narrow},
            "indices": idx,
            "material": m,
            "targets": [{"POSITION": t0}, {"POSITION": t1}],
        }));
    }
    let mut root = scene(
        json!([{"mesh": 0}]),
        json!([{"primitives": prims, "extras": {"targetNames": ["dz", "lift"]}}]),
    );
    root["materials"] = json!([
        {"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.6, 0.5, 1.0]}},
        {"name": "eyes", "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.9, 0.9, 1.0]}},
        {"name": "teeth"},
    ]);
    for name in ["shared.gltf", "shared.glb"] {
        let rig = load(&d.write(&root, name));
        assert_eq!(rig.vertex_count(), 9, "{name}: vertices are not duplicated");
        assert_eq!(rig.triangle_count(), 8);
        assert_eq!(rig.primitives().len(), 6);
        assert_eq!(
            rig.materials().len(),
            3,
            "materials are shared, not duplicated"
        );
        let names: Vec<&str> = rig.materials().iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["skin", "eyes", "teeth"]);
        let mut first = 0;
        for (i, pr) in rig.primitives().iter().enumerate() {
            assert_eq!(pr.first_triangle, first, "primitive {i}");
            assert_eq!(pr.triangle_count as usize, split[i]);
            assert_eq!(pr.material as usize, mats[i], "primitive {i} material");
            assert_eq!(pr.name, names[mats[i]]);
            first += pr.triangle_count;
        }
        assert_eq!(first, 8);
        let want: Vec<[u32; 3]> = tris
            .iter()
            .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
            .collect();
        assert_eq!(rig.triangles(), &want[..]);
        let b0 = &rig.blendshapes()[0];
        assert_eq!(b0.indices, (1..9).collect::<Vec<u32>>());
        assert_close(b0.deltas[7], Vec3::new(0.0, 0.0, 8.0), "v8 dz");
        assert_eq!(rig.blendshapes()[1].indices, vec![4]);
        assert_eq!(rig.sample_region_source(), SampleRegionSource::Narrow);
        assert_eq!(rig.sample_region(), &[0, 1, 2, 3, 4, 5]);
        assert_eq!(rig.uvs()[8].to_array(), [1.0, 1.0]);
        let m = rig.deformed(&[1.0, 1.0]);
        assert_close(
            m.positions[4],
            mm(p[4]) + Vec3::new(0.0, 10.0, 4.0),
            "centre",
        );
    }
}

// ---------------------------------------------------------------------------------------------
// 4. Primitives with their own accessors
// ---------------------------------------------------------------------------------------------

fn two_quads(shift: [f32; 3]) -> (Doc, Value) {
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

#[test]
fn primitives_with_separate_accessors_are_appended() {
    let (d, root) = two_quads([0.2, 0.0, 0.0]);
    let rig = load(&d.write(&root, "two-quads.glb"));
    assert_eq!(rig.vertex_count(), 8);
    assert_eq!(
        rig.triangles(),
        &[[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]
    );
    assert_eq!(rig.primitives().len(), 2);
    assert_eq!(rig.primitives()[1].first_triangle, 2);
    // both primitives use the default material: one material
    assert_eq!(rig.materials().len(), 1);
    assert_close(rig.neutral()[5], Vec3::new(300.0, 0.0, 0.0), "second quad");
    let b = &rig.blendshapes()[0];
    assert_eq!(b.indices, vec![0, 5]);
    assert_close(b.deltas[1], Vec3::new(0.0, 0.0, 2.0), "second quad delta");
    assert_eq!(rig.blendshapes()[1].indices, (0..8).collect::<Vec<u32>>());
    // no sample-region attribute: the first primitive only
    assert_eq!(
        rig.sample_region_source(),
        SampleRegionSource::FirstPrimitive
    );
    assert_eq!(rig.sample_region(), &[0, 1, 2, 3]);
}

#[test]
fn several_mesh_nodes() {
    // mesh 0 (with targets) on node 0, mesh 1 (no targets) on node 1, mesh 0 again on node 2
    let (mut d, mut root) = quad_rig();
    let pos = d.positions(&QUAD);
    let idx = d.indices16(&QUAD_IDX);
    root["meshes"].as_array_mut().unwrap().push(
        json!({"name": "hat", "primitives": [{"attributes": {"POSITION": pos}, "indices": idx}]}),
    );
    root["nodes"] = json!([
        {"mesh": 0},
        {"mesh": 1, "translation": [0.0, 0.0, 1.0]},
        {"mesh": 0, "translation": [1.0, 0.0, 0.0]},
    ]);
    root["scenes"] = json!([{"nodes": [0, 1, 2]}]);
    let rig = load(&d.write(&root, "three-nodes.glb"));
    assert_eq!(rig.vertex_count(), 12);
    assert_eq!(rig.triangle_count(), 6);
    assert_close(rig.neutral()[4], Vec3::new(0.0, 0.0, 1000.0), "node 1");
    assert_close(rig.neutral()[8], Vec3::new(1000.0, 0.0, 0.0), "node 2");
    let b0 = &rig.blendshapes()[0];
    assert_eq!(
        b0.indices,
        vec![2, 10],
        "the mesh without targets does not move"
    );
    assert_eq!(rig.blendshapes()[1].indices, vec![0, 1, 2, 3, 8, 9, 10, 11]);
    // the UV-less hat has zero UVs; the others keep theirs
    assert_eq!(rig.uvs()[5].to_array(), [0.0, 0.0]);
    assert_eq!(rig.uvs()[9].to_array(), [1.0, 1.0]);

    // the mesh without targets first
    root["scenes"] = json!([{"nodes": [1, 0]}]);
    let rig = load(&d.write(&root, "hat-first.glb"));
    assert_eq!(rig.blendshapes()[0].indices, vec![6]);
    assert_eq!(rig.blendshapes()[1].indices, vec![4, 5, 6, 7]);
    assert_eq!(rig.sample_region(), &[0, 1, 2, 3]);

    // two meshes with different target names
    let t = d.vec3(&T0);
    root["meshes"][1]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
    root["meshes"][1]["extras"] = json!({"targetNames": ["other"]});
    expect_err(
        &d,
        &root,
        "different-names.glb",
        "different morph targets from an earlier mesh",
    );
}

#[test]
fn scene_selection() {
    let (d, mut root) = quad_rig();
    // node 1 holds the mesh, far away; scene 1 (the default) uses it, scene 0 is empty
    root["nodes"] = json!([{}, {"mesh": 0, "translation": [0.0, 1.0, 0.0]}]);
    root["scenes"] = json!([{"nodes": [0]}, {"nodes": [1]}]);
    root["scene"] = json!(1);
    let rig = load(&d.write(&root, "scene1.glb"));
    assert_close(
        rig.neutral()[0],
        Vec3::new(0.0, 1000.0, 0.0),
        "default scene",
    );
    // without `scene`, the first scene: it has no mesh
    root.as_object_mut().unwrap().remove("scene");
    expect_err(&d, &root, "scene0.glb", "has no mesh");
    // no scenes: the root nodes, with their children's transforms composed
    root.as_object_mut().unwrap().remove("scenes");
    root["nodes"] = json!([
        {"translation": [0.0, 0.0, 2.0], "children": [1]},
        {"mesh": 0, "translation": [0.0, 1.0, 0.0]},
    ]);
    let rig = load(&d.write(&root, "no-scene.glb"));
    assert_eq!(rig.vertex_count(), 4, "the child is imported once");
    assert_close(
        rig.neutral()[0],
        Vec3::new(0.0, 1000.0, 2000.0),
        "parent transform applies without a scene",
    );
}

// ---------------------------------------------------------------------------------------------
// 5. Sample regions
// ---------------------------------------------------------------------------------------------

#[test]
fn sample_region_attributes() {
    let with = |narrow: Option<[f32; 4]>, full: Option<[f32; 4]>| {
        let (mut d, mut root) = quad_rig();
        if let Some(n) = narrow {
            let a = d.scalars(&n);
            prim0(&mut root)["attributes"]["_SAMPLE_REGION_NARROW"] = json!(a);
        }
        if let Some(f) = full {
            let a = d.scalars(&f);
            prim0(&mut root)["attributes"]["_SAMPLE_REGION"] = json!(a);
        }
        (d, root)
    };
    // both: narrow wins; values > 0.5 count
    let (d, root) = with(Some([1.0, 0.51, 0.9, 0.5]), Some([1.0; 4]));
    let rig = load(&d.write(&root, "region-both.glb"));
    assert_eq!(rig.sample_region_source(), SampleRegionSource::Narrow);
    assert_eq!(rig.sample_region(), &[0, 1, 2]);
    assert_eq!(rig.sample_triangles(), &[0]);
    // full only
    let (d, root) = with(None, Some([1.0, 0.0, 1.0, 1.0]));
    let rig = load(&d.write(&root, "region-full.gltf"));
    assert_eq!(rig.sample_region_source(), SampleRegionSource::Full);
    assert_eq!(rig.sample_region(), &[0, 2, 3]);
    assert_eq!(rig.sample_triangles(), &[1]);
    // neither
    let (d, root) = with(None, None);
    let rig = load(&d.write(&root, "region-none.glb"));
    assert_eq!(
        rig.sample_region_source(),
        SampleRegionSource::FirstPrimitive
    );
    assert_eq!(rig.sample_region(), &[0, 1, 2, 3]);
    // a region that holds no whole triangle is an error
    let (d, root) = with(Some([1.0, 1.0, 0.0, 0.0]), None);
    expect_err(&d, &root, "region-no-tri.glb", "no whole triangle");
    let (d, root) = with(Some([0.0; 4]), None);
    expect_err(&d, &root, "region-empty.glb", "empty sample region");
}

#[test]
fn sample_region_on_second_primitive_is_offset() {
    let (mut d, mut root) = two_quads([0.2, 0.0, 0.0]);
    let a = d.scalars(&[1.0, 1.0, 1.0, 0.0]);
    root["meshes"][0]["primitives"][1]["attributes"]["_SAMPLE_REGION_NARROW"] = json!(a);
    let f = d.scalars(&[1.0; 4]);
    root["meshes"][0]["primitives"][0]["attributes"]["_SAMPLE_REGION"] = json!(f);
    let rig = load(&d.write(&root, "region-second.glb"));
    assert_eq!(rig.sample_region_source(), SampleRegionSource::Narrow);
    assert_eq!(rig.sample_region(), &[4, 5, 6]);
    // without the narrow one, the full one from the first primitive
    root["meshes"][0]["primitives"][1]["attributes"]
        .as_object_mut()
        .unwrap()
        .remove("_SAMPLE_REGION_NARROW");
    let rig = load(&d.write(&root, "region-first-full.glb"));
    assert_eq!(rig.sample_region_source(), SampleRegionSource::Full);
    assert_eq!(rig.sample_region(), &[0, 1, 2, 3]);
}

// ---------------------------------------------------------------------------------------------
// 6. Landmarks
// ---------------------------------------------------------------------------------------------

#[test]
fn landmarks68() {
    let lm: Vec<u32> = (0..68).map(|i| (i * 7 % 4) as u32).collect();
    let (d, mut root) = quad_rig();
    root["meshes"][0]["extras"]["landmarks68"] = json!(lm);
    let rig = load(&d.write(&root, "landmarks.glb"));
    assert_eq!(rig.landmarks().unwrap(), &lm[..]);

    // on the second mesh, offset by the vertices before it
    let (mut d, mut root) = quad_rig();
    let pos = d.positions(&QUAD);
    let idx = d.indices16(&QUAD_IDX);
    root["meshes"].as_array_mut().unwrap().push(json!({
        "primitives": [{"attributes": {"POSITION": pos}, "indices": idx}],
        "extras": {"landmarks68": lm},
    }));
    root["nodes"] = json!([{"mesh": 0}, {"mesh": 1}]);
    root["scenes"] = json!([{"nodes": [0, 1]}]);
    let rig = load(&d.write(&root, "landmarks-second.glb"));
    let want: Vec<u32> = lm.iter().map(|i| i + 4).collect();
    assert_eq!(rig.landmarks().unwrap(), &want[..]);

    // not indices
    root["meshes"][1]["extras"]["landmarks68"] = json!(["nose"]);
    expect_err(&d, &root, "landmarks-bad.glb", "landmarks68");
    root["meshes"][1]["extras"]["landmarks68"] = json!([-1]);
    expect_err(&d, &root, "landmarks-neg.glb", "landmarks68");
    // out of range
    let (d, mut root) = quad_rig();
    root["meshes"][0]["extras"]["landmarks68"] = json!([0, 1, 4]);
    expect_err(&d, &root, "landmarks-range.glb", "landmark");
    // beyond the first primitive (but inside the mesh's second primitive)
    let (d, mut root) = two_quads([0.2, 0.0, 0.0]);
    root["meshes"][0]["extras"]["landmarks68"] = json!([0, 1, 5]);
    expect_err(&d, &root, "landmarks-first-prim.glb", "landmark");
}

// ---------------------------------------------------------------------------------------------
// 7. Node transforms
// ---------------------------------------------------------------------------------------------

#[test]
fn node_hierarchy_transforms_positions_and_deltas() {
    let (d, mut root) = quad_rig();
    let s = std::f32::consts::FRAC_1_SQRT_2;
    // parent: scale 2, then move up 0.5 m; child: turn 90° about +Y, then 0.1 m along +X
    root["nodes"] = json!([
        {"translation": [0.0, 0.5, 0.0], "scale": [2.0, 2.0, 2.0], "children": [1]},
        {"mesh": 0, "rotation": [0.0, s, 0.0, s], "translation": [0.1, 0.0, 0.0]},
    ]);
    let rig = load(&d.write(&root, "hierarchy.glb"));
    // R_y(90°): (x, y, z) -> (z, y, -x); world = 2 (R p + (0.1, 0, 0)) + (0, 0.5, 0)
    let want = [
        [0.2, 0.5, 0.0],
        [0.2, 0.5, -0.2],
        [0.2, 0.7, -0.2],
        [0.2, 0.7, 0.0],
    ];
    for (v, w) in rig.neutral().iter().zip(want) {
        assert_close(*v, mm(w), "hierarchy position");
    }
    // deltas: linear part only (rotation and scale, no translation)
    let b0 = &rig.blendshapes()[0];
    assert_close(
        b0.deltas[0],
        Vec3::new(20.0, 0.0, 0.0),
        "rotated, scaled delta",
    );
    let b1 = &rig.blendshapes()[1];
    assert_close(b1.deltas[3], Vec3::new(0.0, 4.0, 0.0), "scaled delta");
    // the quad now faces +X
    let m = rig.deformed(&[0.0, 0.0]);
    for n in &m.normals {
        assert_close(*n, Vec3::X, "rotated normal");
    }
    assert_eq!(rig.triangles(), &[[0, 1, 2], [0, 2, 3]]);

    // the same as a matrix (column-major)
    root["nodes"] = json!([{
        "mesh": 0,
        "matrix": [0.0, 0.0, -2.0, 0.0,  0.0, 2.0, 0.0, 0.0,  2.0, 0.0, 0.0, 0.0,  0.2, 0.5, 0.0, 1.0],
    }]);
    let rig2 = load(&d.write(&root, "matrix.glb"));
    for (a, b) in rig.neutral().iter().zip(rig2.neutral()) {
        assert_close(*a, *b, "matrix = TRS");
    }
    assert_close(
        rig2.blendshapes()[0].deltas[0],
        Vec3::new(20.0, 0.0, 0.0),
        "matrix delta",
    );
}

#[test]
fn mirroring_transform_keeps_normals_outward() {
    for (name, scale) in [
        ("mirror-x", [-1.0, 1.0, 1.0]),
        ("mirror-xyz", [-1.0, -1.0, -1.0]),
    ] {
        let (d, mut root) = quad_rig();
        root["nodes"] =
            json!([{"children": [1], "scale": [1.0, 1.0, 1.0]}, {"mesh": 0, "scale": scale}]);
        let rig = load(&d.write(&root, &format!("{name}.glb")));
        let sv = Vec3::from_array(scale);
        for (v, p) in rig.neutral().iter().zip(QUAD) {
            assert_close(*v, mm(p) * sv, "mirrored position");
        }
        // winding flipped
        assert_eq!(rig.triangles(), &[[0, 2, 1], [0, 3, 2]], "{name}");
        // normal = mirrored surface's outward normal: the file's +Z normal, mirrored
        // and (for a negative determinant) kept outward: M⁻ᵀ n, here just n * scale.
        let want = (Vec3::Z * sv).normalize();
        let m = rig.deformed(&[0.0, 0.0]);
        for n in &m.normals {
            assert_close(*n, want, name);
        }
        // deltas mirrored too
        assert_close(
            rig.blendshapes()[0].deltas[0],
            Vec3::new(0.0, 0.0, 10.0) * sv,
            "mirrored delta",
        );
        // deforming keeps the normal outward: lifting vertex 2 tilts it, but its z sign stays
        let m = rig.deformed(&[1.0, 0.0]);
        for n in &m.normals {
            assert!(n.z * want.z > 0.0, "{name}: {n:?}");
        }
    }
    // a degenerate transform is an error
    let (d, mut root) = quad_rig();
    root["nodes"] = json!([{"mesh": 0, "scale": [1.0, 0.0, 1.0]}]);
    expect_err(&d, &root, "degenerate.glb", "degenerate node transform");
}

// ---------------------------------------------------------------------------------------------
// 8. Materials and textures
// ---------------------------------------------------------------------------------------------

/// Three quads with three materials, for textures: `image` is the JSON of image 0.
fn material_rig(d: &mut Doc, image: Value, with_sampler: bool) -> Value {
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
const TEXELS: [u8; 16] = [
    255, 255, 255, 255, 0, 0, 0, 255, 128, 128, 128, 255, 255, 0, 0, 0,
];

fn check_materials(rig: &Rig, what: &str) {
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

#[test]
fn materials_with_embedded_png() {
    let png = png(2, 2, &TEXELS);
    // in a buffer view (GLB and .gltf)
    let mut d = Doc::default();
    let view = d.view(&png);
    let root = material_rig(
        &mut d,
        json!({"bufferView": view, "mimeType": "image/png", "name": "skin.png"}),
        true,
    );
    let rig = load(&d.write(&root, "mat-view.glb"));
    check_materials(&rig, "glb view");
    assert_eq!(
        rig.materials()[0].texture.as_ref().unwrap().name,
        "skin.png"
    );
    check_materials(&load(&d.write(&root, "mat-view.gltf")), "gltf view");
    // as a data URI
    let mut d = Doc::default();
    let root = material_rig(
        &mut d,
        json!({"uri": format!("data:image/png;base64,{}", base64(&png))}),
        false,
    );
    check_materials(&load(&d.write(&root, "mat-data-uri.gltf")), "data uri");
    // MASK without alphaCutoff: 0.5
    let mut root = root;
    root["materials"][1]
        .as_object_mut()
        .unwrap()
        .remove("alphaCutoff");
    let rig = load(&d.write(&root, "mat-default-cutoff.glb"));
    assert_eq!(
        rig.materials()[1].alpha_mode,
        AlphaMode::Mask { cutoff: 0.5 }
    );
}

#[test]
fn materials_with_jpeg() {
    let jpg = jpeg(4, 4, 255);
    let mut d = Doc::default();
    let view = d.view(&jpg);
    let root = material_rig(
        &mut d,
        json!({"bufferView": view, "mimeType": "image/jpeg"}),
        false,
    );
    let rig = load(&d.write(&root, "mat-jpeg.glb"));
    let tex = rig.materials()[0].texture.as_ref().unwrap();
    assert_eq!(tex.width(), 4);
    assert!(!tex.has_alpha());
    assert!(tex.levels[0].luma_at(0) > 0.95);
}

#[test]
fn external_texture_relative_to_the_gltf() {
    let png = png(2, 2, &TEXELS);
    write_file("ext/textures/skin albedo.png", &png);
    let mut d = Doc::default();
    let root = material_rig(&mut d, json!({"uri": "textures/skin%20albedo.png"}), false);
    let p = d.write(&root, "ext/face.gltf");
    check_materials(&load(&p), "external");
    // Rig::load resolves it the same way
    check_materials(&Rig::load(p.to_str().unwrap()).unwrap(), "Rig::load");
    // also when the buffer itself is an external file
    write_file("ext/face.bin", &d.bin);
    let mut j = d.complete(&root, Some("face.bin".into()));
    j["asset"]["generator"] = json!("external buffer");
    let p = write_file("ext/face-extbuf.gltf", &serde_json::to_vec(&j).unwrap());
    check_materials(&load(&p), "external buffer");
    // from bytes without a base directory, an external texture cannot be resolved
    let bytes = d.gltf_bytes(&root);
    assert!(try_import_bytes(&bytes, "face.gltf").is_err());
    // and the missing file is named
    let mut d = Doc::default();
    let root = material_rig(&mut d, json!({"uri": "textures/nope.png"}), false);
    let e = expect_err(&d, &root, "ext/missing.gltf", "cannot be read");
    assert!(e.contains("nope.png"), "{e}");
}

#[test]
fn references_outside_the_rig_folder_are_refused() {
    // Files beside the rig's folder and system files (issue 10: /etc/passwd and /dev/zero
    // were read through buffer and image URIs).
    let png = png(2, 2, &TEXELS);
    write_file("outside.png", &png);
    let mut d = Doc::default();
    let root = material_rig(&mut d, json!({"uri": "inside.png"}), false);
    write_file("refs/inside.png", &png);
    write_file("refs/face.bin", &d.bin);
    write_file("face.bin", &d.bin);
    assert!(try_import(&d.write(&root, "refs/ok.gltf")).is_ok());
    for uri in [
        "../outside.png",
        "/etc/passwd",
        "/dev/zero",
        "file:///etc/hostname",
    ] {
        let mut d = Doc::default();
        let root = material_rig(&mut d, json!({"uri": uri}), false);
        let e = expect_err(&d, &root, "refs/tex.gltf", "folder");
        assert!(e.contains(uri), "{e}");
    }
    for uri in [
        "../face.bin",
        "/dev/zero",
        "/etc/passwd",
        "refs/../../face.bin",
    ] {
        let mut j = d.complete(&root, Some(uri.into()));
        j["asset"]["generator"] = json!("outside buffer");
        let p = write_file("refs/buf.gltf", &serde_json::to_vec(&j).unwrap());
        let e = try_import(&p).expect_err(uri);
        assert!(
            e.contains("buffer data") && e.contains("folder"),
            "{uri}: {e}"
        );
    }
}

#[test]
fn texture_without_texcoords_is_an_error() {
    let png = png(2, 2, &TEXELS);
    let mut d = Doc::default();
    let view = d.view(&png);
    let mut root = material_rig(
        &mut d,
        json!({"bufferView": view, "mimeType": "image/png"}),
        false,
    );
    root["meshes"][0]["primitives"][0]["attributes"]
        .as_object_mut()
        .unwrap()
        .remove("TEXCOORD_0");
    expect_err(&d, &root, "tex-no-uv.glb", "no TEXCOORD_0");
    // also when the textured material was already seen on a primitive that has UVs
    let mut d = Doc::default();
    let view = d.view(&png);
    let mut root = material_rig(
        &mut d,
        json!({"bufferView": view, "mimeType": "image/png"}),
        false,
    );
    root["meshes"][0]["primitives"][1]["material"] = json!(0);
    root["meshes"][0]["primitives"][1]["attributes"]
        .as_object_mut()
        .unwrap()
        .remove("TEXCOORD_0");
    expect_err(&d, &root, "tex-no-uv-cached.glb", "no TEXCOORD_0");
    // texCoord 1 is not supported
    let mut d = Doc::default();
    let view = d.view(&png);
    let mut root = material_rig(
        &mut d,
        json!({"bufferView": view, "mimeType": "image/png"}),
        false,
    );
    root["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = json!(1);
    expect_err(&d, &root, "tex-coord1.glb", "TEXCOORD_1");
}

// ---------------------------------------------------------------------------------------------
// 9. Errors
// ---------------------------------------------------------------------------------------------

#[test]
fn error_no_morph_targets() {
    let (d, mut root) = quad_rig();
    prim0(&mut root).as_object_mut().unwrap().remove("targets");
    root["meshes"][0].as_object_mut().unwrap().remove("extras");
    expect_err(&d, &root, "no-targets.glb", "has no morph targets");
    // an empty targets list is the same
    prim0(&mut root)["targets"] = json!([]);
    expect_err(&d, &root, "empty-targets.glb", "has no morph targets");
    // no mesh at all
    let (d, mut root) = quad_rig();
    root["nodes"] = json!([{}]);
    expect_err(&d, &root, "no-mesh.glb", "has no mesh");
}

#[test]
fn error_target_counts_and_names() {
    // mismatched target counts between primitives of a mesh
    let (d, mut root) = two_quads([0.2, 0.0, 0.0]);
    let t = root["meshes"][0]["primitives"][1]["targets"][0].clone();
    root["meshes"][0]["primitives"][1]["targets"] = json!([t]);
    expect_err(
        &d,
        &root,
        "target-count.glb",
        "has 1 morph targets but the mesh's first primitive has 2",
    );
    // targetNames count mismatch
    let (d, mut root) = quad_rig();
    root["meshes"][0]["extras"]["targetNames"] = json!(["only"]);
    expect_err(
        &d,
        &root,
        "names-count.glb",
        "names 1 targets in extras.targetNames but has 2",
    );
    // missing targetNames (no extras, other extras, or not a list of strings)
    for (i, extras) in [
        None,
        Some(json!({"other": 1})),
        Some(json!({"targetNames": [1, 2]})),
        Some(json!({"targetNames": "jawOpen,browUp"})),
    ]
    .into_iter()
    .enumerate()
    {
        let (d, mut root) = quad_rig();
        match extras {
            None => {
                root["meshes"][0].as_object_mut().unwrap().remove("extras");
            }
            Some(e) => root["meshes"][0]["extras"] = e,
        }
        expect_err(
            &d,
            &root,
            &format!("no-names-{i}.glb"),
            "no extras.targetNames",
        );
    }
    // duplicate and empty names
    let (d, mut root) = quad_rig();
    root["meshes"][0]["extras"]["targetNames"] = json!(["a", "a"]);
    expect_err(&d, &root, "dup-names.glb", "appears twice");
    root["meshes"][0]["extras"]["targetNames"] = json!(["a", ""]);
    expect_err(&d, &root, "empty-name.glb", "empty name");
    // a target with the wrong number of deltas
    let (mut d, mut root) = quad_rig();
    let short = d.vec3(&T0[..3]);
    prim0(&mut root)["targets"][0]["POSITION"] = json!(short);
    expect_err(&d, &root, "short-target.glb", "has 3 deltas for 4 vertices");
}

#[test]
fn error_non_triangle_modes() {
    for (mode, name) in [
        (0, "Points"),
        (1, "Lines"),
        (2, "LineLoop"),
        (3, "LineStrip"),
        (5, "TriangleStrip"),
        (6, "TriangleFan"),
    ] {
        let (d, mut root) = quad_rig();
        prim0(&mut root)["mode"] = json!(mode);
        expect_err(
            &d,
            &root,
            &format!("mode-{mode}.glb"),
            &format!("is {name}; only triangle lists are supported"),
        );
    }
    // mode 4 is triangles
    let (d, mut root) = quad_rig();
    prim0(&mut root)["mode"] = json!(4);
    check_quad(&load(&d.write(&root, "mode-4.glb")));
    // an unknown mode is rejected by validation
    prim0(&mut root)["mode"] = json!(7);
    expect_err(&d, &root, "mode-7.glb", "not a valid glTF");
}

#[test]
fn error_non_finite_data() {
    let (_, root) = quad_rig();
    // NaN position
    let mut bad = QUAD;
    bad[1][1] = f32::NAN;
    // the quad with the bad positions
    let (mut d, root2) = {
        let mut d = Doc::default();
        let pos = d.positions(&bad);
        let uv = d.vec2(&QUAD_UV);
        let idx = d.indices16(&QUAD_IDX);
        let t0 = d.vec3(&T0);
        let t1 = d.vec3(&T1);
        let mut r = root.clone();
        *prim0(&mut r) = json!({
            "attributes": {"POSITION": pos, "TEXCOORD_0": uv}, "indices": idx,
            "targets": [{"POSITION": t0}, {"POSITION": t1}],
        });
        (d, r)
    };
    expect_err(&d, &root2, "nan-position.glb", "vertex 1 has a non-finite");
    // infinite position (f32 overflow in the transform counts too)
    let mut r = root2.clone();
    let pos = d.positions(&QUAD);
    prim0(&mut r)["attributes"]["POSITION"] = json!(pos);
    r["nodes"][0]["scale"] = json!([1e38, 1.0, 1.0]);
    expect_err(&d, &r, "inf-position.glb", "non-finite");
    // NaN delta
    let mut r = root2.clone();
    prim0(&mut r)["attributes"]["POSITION"] = json!(pos);
    let mut t = T0;
    t[3][0] = f32::NAN;
    let nan_t = d.vec3(&t);
    prim0(&mut r)["targets"][1]["POSITION"] = json!(nan_t);
    expect_err(
        &d,
        &r,
        "nan-delta.glb",
        "non-finite (NaN or infinite) delta",
    );
    // infinite texture coordinate
    let mut r = root2.clone();
    prim0(&mut r)["attributes"]["POSITION"] = json!(pos);
    let uv = d.vec2(&[[0.0, 0.0], [f32::INFINITY, 0.0], [0.0; 2], [0.0; 2]]);
    prim0(&mut r)["attributes"]["TEXCOORD_0"] = json!(uv);
    expect_err(&d, &r, "inf-uv.glb", "non-finite texture coordinate");
    // NaN in the sample region is simply "not in the region"
    let mut r = root2.clone();
    prim0(&mut r)["attributes"]["POSITION"] = json!(pos);
    let sr = d.scalars(&[1.0, 1.0, 1.0, f32::NAN]);
    prim0(&mut r)["attributes"]["_SAMPLE_REGION"] = json!(sr);
    assert_eq!(
        load(&d.write(&r, "nan-region.glb")).sample_region(),
        &[0, 1, 2]
    );
    // non-finite material factor cannot be written in JSON; a huge one overflows f32
    let mut r = root2;
    prim0(&mut r)["attributes"]["POSITION"] = json!(pos);
    prim0(&mut r)["material"] = json!(0);
    r["materials"] = json!([{"pbrMetallicRoughness": {"baseColorFactor": [1e39, 1.0, 1.0, 1.0]}}]);
    let path = d.write(&r, "inf-factor.glb");
    // the glTF crate may already refuse it; either way an error, not a panic
    assert!(try_import(&path).is_err());
}

#[test]
fn error_textures() {
    // missing file: see external_texture_relative_to_the_gltf; undecodable bytes here
    for (i, bytes) in [
        b"not a png at all".to_vec(),
        png(2, 2, &TEXELS)[..40].to_vec(), // truncated PNG
        vec![0u8; 64],
    ]
    .into_iter()
    .enumerate()
    {
        let mut d = Doc::default();
        let view = d.view(&bytes);
        let root = material_rig(
            &mut d,
            json!({"bufferView": view, "mimeType": "image/png"}),
            false,
        );
        expect_err(&d, &root, &format!("bad-tex-{i}.glb"), "cannot be decoded");
        // the same bytes as an external file and as a data URI
        write_file(&format!("badtex/t{i}.png"), &bytes);
        let mut d = Doc::default();
        let root = material_rig(&mut d, json!({"uri": format!("t{i}.png")}), false);
        expect_err(
            &d,
            &root,
            &format!("badtex/ext{i}.gltf"),
            "cannot be decoded",
        );
        let mut d = Doc::default();
        let root = material_rig(
            &mut d,
            json!({"uri": format!("data:image/png;base64,{}", base64(&bytes))}),
            false,
        );
        expect_err(
            &d,
            &root,
            &format!("bad-tex-uri-{i}.gltf"),
            "cannot be decoded",
        );
    }
    // broken base64
    let mut d = Doc::default();
    let root = material_rig(&mut d, json!({"uri": "data:image/png;base64,%%%%"}), false);
    expect_err(&d, &root, "bad-b64.gltf", "base64");
    // an image view beyond its buffer
    let mut d = Doc::default();
    let view = d.view(&png(2, 2, &TEXELS));
    let root = material_rig(
        &mut d,
        json!({"bufferView": view, "mimeType": "image/png"}),
        false,
    );
    d.views[view]["byteLength"] = json!(1_000_000);
    let p = d.write(&root, "tex-view-range.glb");
    assert!(try_import(&p).is_err());
}

#[test]
fn image_sources_the_gltf_crate_would_unwrap() {
    // an image with neither uri nor bufferView
    let mut d = Doc::default();
    let root = material_rig(&mut d, json!({"name": "nothing"}), false);
    expect_err(&d, &root, "image-no-source.glb", "nothing");
    // a bufferView image without mimeType (required by the spec, but the bytes say PNG)
    let mut d = Doc::default();
    let view = d.view(&png(2, 2, &TEXELS));
    let root = material_rig(&mut d, json!({"bufferView": view}), false);
    let p = d.write(&root, "image-no-mime.glb");
    check_materials(&load(&p), "no mimeType");
}

#[test]
fn error_indices() {
    // index out of range
    let (mut d, mut root) = quad_rig();
    let idx = d.indices16(&[0, 1, 7, 0, 2, 3]);
    prim0(&mut root)["indices"] = json!(idx);
    expect_err(
        &d,
        &root,
        "index-range.glb",
        "indexes vertex 7, but it has 4",
    );
    // index count not a multiple of 3
    let idx = d.indices16(&[0, 1, 2, 0]);
    prim0(&mut root)["indices"] = json!(idx);
    expect_err(
        &d,
        &root,
        "index-count.glb",
        "has 4 indices, not a multiple of 3",
    );
    // an unindexed primitive whose vertex count is not a multiple of 3
    prim0(&mut root).as_object_mut().unwrap().remove("indices");
    expect_err(&d, &root, "unindexed-4.glb", "not a multiple of 3");
    // float indices (the glTF crate would hit `unreachable!`)
    let (mut d, mut root) = quad_rig();
    let fidx = d.scalars(&[0.0, 1.0, 2.0, 0.0, 2.0, 3.0]);
    prim0(&mut root)["indices"] = json!(fidx);
    expect_err(&d, &root, "float-indices.glb", "indices");
    // VEC3 index accessor
    let (mut d, mut root) = quad_rig();
    let idx = d.indices16(&QUAD_IDX);
    d.accessors[idx]["type"] = json!("VEC3");
    d.accessors[idx]["count"] = json!(2);
    prim0(&mut root)["indices"] = json!(idx);
    expect_err(&d, &root, "vec3-indices.glb", "indices");
    // signed short indices
    let (mut d, mut root) = quad_rig();
    let idx = d.indices16(&QUAD_IDX);
    d.accessors[idx]["componentType"] = json!(5122);
    prim0(&mut root)["indices"] = json!(idx);
    expect_err(&d, &root, "short-indices.glb", "indices");
    // an absurd index count
    let (mut d, mut root) = quad_rig();
    let idx = prim0(&mut root)["indices"].as_u64().unwrap() as usize;
    d.accessors[idx]["count"] = json!(1u64 << 40);
    expect_err(
        &d,
        &root,
        "index-count-huge.glb",
        "more than the 16777216 supported",
    );
    // index accessor count 0
    let (mut d, mut root) = quad_rig();
    let idx = prim0(&mut root)["indices"].as_u64().unwrap() as usize;
    d.accessors[idx]["count"] = json!(0);
    expect_err(&d, &root, "index-count0.glb", "is empty");
}

#[test]
fn error_accessor_shapes() {
    // accessor with count 0
    let (mut d, root) = quad_rig();
    d.accessors[0]["count"] = json!(0);
    expect_err(&d, &root, "count0.glb", "is empty");
    // POSITION of the wrong type: VEC2 float, VEC3 unsigned short
    let (mut d, root) = quad_rig();
    d.accessors[0]["type"] = json!("VEC2");
    expect_err(&d, &root, "pos-vec2.glb", "POSITION");
    let (mut d, root) = quad_rig();
    d.accessors[0]["componentType"] = json!(UNSIGNED_SHORT);
    expect_err(&d, &root, "pos-u16.glb", "must be float");
    // morph target of the wrong type
    let (mut d, mut root) = quad_rig();
    let t = prim0(&mut root)["targets"][0]["POSITION"].as_u64().unwrap() as usize;
    d.accessors[t]["type"] = json!("VEC4");
    expect_err(&d, &root, "target-vec4.glb", "morph target 0");
    let (mut d, mut root) = quad_rig();
    let t = prim0(&mut root)["targets"][0]["POSITION"].as_u64().unwrap() as usize;
    d.accessors[t]["type"] = json!("SCALAR");
    expect_err(&d, &root, "target-scalar.glb", "morph target 0");
    // TEXCOORD_0 of the wrong type (the glTF crate would hit `unreachable!` or an assertion)
    for (i, (ty, ct)) in [
        ("VEC2", UNSIGNED_INT),
        ("VEC2", 5120),
        ("VEC3", FLOAT),
        ("SCALAR", FLOAT),
    ]
    .into_iter()
    .enumerate()
    {
        let (mut d, mut root) = quad_rig();
        let uv = prim0(&mut root)["attributes"]["TEXCOORD_0"]
            .as_u64()
            .unwrap() as usize;
        d.accessors[uv]["type"] = json!(ty);
        d.accessors[uv]["componentType"] = json!(ct);
        if ty == "VEC3" {
            d.accessors[uv]["count"] = json!(2);
        }
        expect_err(&d, &root, &format!("uv-type-{i}.glb"), "TEXCOORD_0");
    }
    // normalized u8 / u16 texture coordinates are fine
    for ct in [UNSIGNED_BYTE, UNSIGNED_SHORT] {
        let (mut d, mut root) = quad_rig();
        let bytes: Vec<u8> = if ct == UNSIGNED_BYTE {
            QUAD_UV
                .iter()
                .flatten()
                .map(|&v| (v * 255.0) as u8)
                .collect()
        } else {
            QUAD_UV
                .iter()
                .flatten()
                .flat_map(|&v| ((v * 65535.0) as u16).to_le_bytes())
                .collect()
        };
        let view = d.view(&bytes);
        let uv = d.accessor(json!({
            "bufferView": view, "componentType": ct, "normalized": true, "count": 4, "type": "VEC2",
        }));
        prim0(&mut root)["attributes"]["TEXCOORD_0"] = json!(uv);
        let rig = load(&d.write(&root, &format!("uv-norm-{ct}.glb")));
        assert_eq!(rig.uvs()[1].to_array(), [1.0, 1.0]);
        assert_eq!(rig.uvs()[3].to_array(), [0.0, 0.0]);
    }
    // sample region of the wrong type
    let (mut d, mut root) = quad_rig();
    let sr = d.vec3(&[[1.0; 3]; 4]);
    prim0(&mut root)["attributes"]["_SAMPLE_REGION_NARROW"] = json!(sr);
    expect_err(&d, &root, "region-vec3.glb", "_SAMPLE_REGION_NARROW");
    let (mut d, mut root) = quad_rig();
    let sr = d.scalars(&[1.0; 3]);
    prim0(&mut root)["attributes"]["_SAMPLE_REGION"] = json!(sr);
    expect_err(&d, &root, "region-count.glb", "has 3 values for 4 vertices");
    // TEXCOORD_0 with the wrong count
    let (mut d, mut root) = quad_rig();
    let uv = d.vec2(&QUAD_UV[..3]);
    prim0(&mut root)["attributes"]["TEXCOORD_0"] = json!(uv);
    expect_err(
        &d,
        &root,
        "uv-count.glb",
        "3 texture coordinates for 4 vertices",
    );
    // no POSITION (validation) and POSITION without min/max (validation)
    let (d, mut root) = quad_rig();
    prim0(&mut root)["attributes"]
        .as_object_mut()
        .unwrap()
        .remove("POSITION");
    expect_err(&d, &root, "no-position.glb", "not a valid glTF");
    let (mut d, root) = quad_rig();
    d.accessors[0].as_object_mut().unwrap().remove("min");
    expect_err(&d, &root, "no-min.glb", "not a valid glTF");
}

#[test]
fn error_accessor_ranges() {
    // the accessor reads past its buffer view
    let (mut d, root) = quad_rig();
    d.accessors[0]["count"] = json!(5);
    let e = expect_err(&d, &root, "pos-past-view.glb", "POSITION");
    assert!(e.contains("truncated") || e.contains("outside"), "{e}");
    // byteOffset past the view, and absurd values that would overflow arithmetic
    for (i, off) in [8u64, 1 << 40, u64::MAX - 4, u64::MAX]
        .into_iter()
        .enumerate()
    {
        let (mut d, root) = quad_rig();
        d.accessors[0]["byteOffset"] = json!(off);
        expect_err(&d, &root, &format!("pos-offset-{i}.glb"), "POSITION");
    }
    for (i, count) in [1u64 << 40, 1 << 62, u64::MAX].into_iter().enumerate() {
        let (mut d, root) = quad_rig();
        d.accessors[0]["count"] = json!(count);
        expect_err(&d, &root, &format!("pos-count-{i}.glb"), "is too large");
    }
    // a buffer view past its buffer, or with an absurd offset
    for (i, (off, len)) in [(0u64, 10_000u64), (1 << 40, 48), (u64::MAX - 8, 48)]
        .into_iter()
        .enumerate()
    {
        let (mut d, root) = quad_rig();
        d.views[0]["byteOffset"] = json!(off);
        d.views[0]["byteLength"] = json!(len);
        let p = d.write(&root, &format!("view-range-{i}.glb"));
        let e = try_import(&p).expect_err("view out of range");
        assert!(
            e.contains("POSITION") || e.contains("not a valid glTF"),
            "{e}"
        );
    }
    // byteStride smaller than the element (the glTF crate would panic slicing)
    let (mut d, root) = quad_rig();
    d.views[0]["byteStride"] = json!(4);
    expect_err(&d, &root, "stride-small.glb", "POSITION");
    // a larger, valid byteStride works: positions interleaved with padding
    let (mut d, mut root) = quad_rig();
    let inter: Vec<f32> = QUAD.iter().flat_map(|p| [p[0], p[1], p[2], 99.0]).collect();
    let view = d.view(&f32_bytes(inter));
    d.views[view]["byteStride"] = json!(16);
    let pos = d.accessor(json!({
        "bufferView": view, "componentType": FLOAT, "count": 4, "type": "VEC3",
        "min": [0.0, 0.0, 0.0], "max": [0.1, 0.1, 0.0],
    }));
    prim0(&mut root)["attributes"]["POSITION"] = json!(pos);
    check_quad(&load(&d.write(&root, "stride-16.glb")));
}

#[test]
fn error_sparse_accessors() {
    let sparse_rig = |f: &dyn Fn(&mut Doc, usize)| {
        let (mut d, mut root) = quad_rig();
        let s = d.sparse_vec3(4, None, UNSIGNED_SHORT, &[1, 3], &[[0.0, 0.0, 0.004]; 2]);
        prim0(&mut root)["targets"][0]["POSITION"] = json!(s);
        f(&mut d, s);
        (d, root)
    };
    // empty sparse section
    let (d, root) = sparse_rig(&|d, s| d.accessors[s]["sparse"]["count"] = json!(0));
    expect_err(&d, &root, "sparse-count0.glb", "empty sparse section");
    // more sparse values than elements, absurd sparse counts
    for (i, c) in [5u64, 1 << 40, u64::MAX].into_iter().enumerate() {
        let (d, root) = sparse_rig(&|d, s| d.accessors[s]["sparse"]["count"] = json!(c));
        expect_err(
            &d,
            &root,
            &format!("sparse-count-{i}.glb"),
            "morph target 0",
        );
    }
    // sparse values view with a stride smaller than an element
    let (d, root) = sparse_rig(&|d, s| {
        let vv = d.accessors[s]["sparse"]["values"]["bufferView"]
            .as_u64()
            .unwrap() as usize;
        d.views[vv]["byteStride"] = json!(4);
    });
    let p = d.write(&root, "sparse-stride.glb");
    let e = try_import(&p).expect_err("sparse stride");
    assert!(
        e.contains("morph target 0") || e.contains("not a valid glTF"),
        "{e}"
    );
    // sparse indices/values past their views
    let (d, root) =
        sparse_rig(&|d, s| d.accessors[s]["sparse"]["values"]["byteOffset"] = json!(16));
    expect_err(&d, &root, "sparse-values-range.glb", "morph target 0");
    let (d, root) =
        sparse_rig(&|d, s| d.accessors[s]["sparse"]["indices"]["byteOffset"] = json!(u64::MAX - 1));
    expect_err(&d, &root, "sparse-indices-range.glb", "morph target 0");
    // a sparse index beyond the accessor is an error
    let (d, root) = sparse_rig(&|d, s| {
        let iv = d.accessors[s]["sparse"]["indices"]["bufferView"]
            .as_u64()
            .unwrap() as usize;
        let off = d.views[iv]["byteOffset"].as_u64().unwrap() as usize;
        d.bin[off + 2..off + 4].copy_from_slice(&9u16.to_le_bytes());
    });
    expect_err(&d, &root, "sparse-index-range.glb", "morph target 0");
    // unsorted sparse indices are an error, not silently dropped values
    let (d, root) = sparse_rig(&|d, s| {
        let iv = d.accessors[s]["sparse"]["indices"]["bufferView"]
            .as_u64()
            .unwrap() as usize;
        let off = d.views[iv]["byteOffset"].as_u64().unwrap() as usize;
        d.bin[off..off + 4].copy_from_slice(&[3, 0, 1, 0]);
    });
    expect_err(&d, &root, "sparse-unsorted.glb", "morph target 0");
    // a huge sparse-only POSITION accessor must not allocate terabytes
    let (mut d, mut root) = quad_rig();
    let s = d.sparse_vec3(4, None, UNSIGNED_SHORT, &[2], &[[0.1, 0.1, 0.0]]);
    d.accessors[s]["count"] = json!(1u64 << 40);
    d.accessors[s]["min"] = json!([0.0, 0.0, 0.0]);
    d.accessors[s]["max"] = json!([0.1, 0.1, 0.0]);
    prim0(&mut root)["attributes"]["POSITION"] = json!(s);
    expect_err(&d, &root, "sparse-huge.glb", "is too large");
}

#[test]
fn error_too_large() {
    // data-free (sparse) accessors of the largest allowed size, instanced on many nodes or with
    // many targets, are refused before anything is allocated
    let big = 1usize << 23;
    let (mut d, mut root) = quad_rig();
    let s = d.sparse_vec3(4, None, UNSIGNED_SHORT, &[2], &[[0.1, 0.1, 0.0]]);
    d.accessors[s]["count"] = json!(big);
    d.accessors[s]["min"] = json!([0.0, 0.0, 0.0]);
    d.accessors[s]["max"] = json!([0.1, 0.1, 0.0]);
    let mut one = prim0(&mut root).clone();
    one["attributes"] = json!({"POSITION": s});
    let t = d.sparse_vec3(4, None, UNSIGNED_SHORT, &[2], &[[0.0, 0.0, 0.001]]);
    d.accessors[t]["count"] = json!(big);
    one["targets"] = json!([{"POSITION": t}]);
    root["meshes"] = json!([{"primitives": [one.clone()], "extras": {"targetNames": ["a"]}}]);
    root["nodes"] = json!([{"mesh": 0}, {"mesh": 0}, {"mesh": 0}]);
    root["scenes"] = json!([{"nodes": [0, 1, 2]}]);
    expect_err(&d, &root, "too-many-vertices.glb", "is too large");
    // 33 targets on 4 M vertices
    let names: Vec<String> = (0..33).map(|i| format!("t{i}")).collect();
    one["targets"] = json!(vec![json!({"POSITION": t}); 33]);
    root["meshes"] = json!([{"primitives": [one], "extras": {"targetNames": names}}]);
    root["nodes"] = json!([{"mesh": 0}]);
    root["scenes"] = json!([{"nodes": [0]}]);
    d.accessors[s]["count"] = json!(big / 2);
    d.accessors[t]["count"] = json!(big / 2);
    expect_err(&d, &root, "too-many-deltas.glb", "is too large");
}

#[test]
fn error_buffers() {
    // truncated buffer: byteLength larger than the data (.gltf data URI and .glb BIN chunk)
    let (d, root) = quad_rig();
    let mut j = d.complete(
        &root,
        Some(format!(
            "data:application/octet-stream;base64,{}",
            base64(&d.bin)
        )),
    );
    j["buffers"][0]["byteLength"] = json!(d.bin.len() + 100);
    expect_bytes_err(
        &serde_json::to_vec(&j).unwrap(),
        "buf-long.gltf",
        "buffer data",
    );
    let mut j = d.complete(&root, None);
    j["buffers"][0]["byteLength"] = json!(d.bin.len() + 100);
    expect_bytes_err(&glb(&j, &d.bin), "buf-long.glb", "buffer data");
    // a GLB whose buffer has no uri but no BIN chunk
    expect_bytes_err(
        &glb(&d.complete(&root, None), &[]),
        "no-bin.glb",
        "buffer data",
    );
    // missing external buffer file
    let j = d.complete(&root, Some("missing.bin".into()));
    expect_bytes_err(
        &serde_json::to_vec(&j).unwrap(),
        "buf-missing.gltf",
        "buffer data",
    );
    // a buffer URI that does not percent-decode to UTF-8 (the glTF crate would unwrap)
    let j = d.complete(&root, Some("%FF%FE.bin".into()));
    expect_bytes_err(
        &serde_json::to_vec(&j).unwrap(),
        "buf-bad-uri.gltf",
        "buffer",
    );
    // an unsupported URI scheme
    let j = d.complete(&root, Some("http://example.invalid/a.bin".into()));
    expect_bytes_err(
        &serde_json::to_vec(&j).unwrap(),
        "buf-http.gltf",
        "buffer data",
    );
}

#[test]
fn error_node_cycles() {
    // a node that is its own child, and a two-node cycle: errors, not a stack overflow
    for (i, nodes) in [
        json!([{"mesh": 0, "children": [0]}]),
        json!([{"children": [1]}, {"mesh": 0, "children": [0]}]),
        // a node with two parents
        json!([{"children": [1, 2]}, {"children": [2]}, {"mesh": 0}]),
    ]
    .into_iter()
    .enumerate()
    {
        let (d, mut root) = quad_rig();
        root["nodes"] = nodes;
        let p = d.write(&root, &format!("cycle-{i}.glb"));
        let e = try_import(&p).expect_err("node cycle");
        assert!(e.contains("node"), "{e}");
    }
}

#[test]
fn error_bad_files() {
    let (d, root) = quad_rig();
    let good = d.glb_bytes(&root);
    // every truncation of a good GLB is an error
    for n in 0..good.len() {
        let e = try_import_bytes(&good[..n], "truncated.glb").expect_err("truncated glb");
        assert!(!e.is_empty());
    }
    expect_bytes_err(
        &good[..good.len() / 2],
        "truncated.glb",
        "not a valid glTF 2.0 file",
    );
    expect_bytes_err(&good[..8], "header8.glb", "not a valid glTF 2.0 file");
    // every truncation of a good .gltf too
    let good_gltf = d.gltf_bytes(&root);
    for n in (0..good_gltf.len()).step_by(7) {
        assert!(try_import_bytes(&good_gltf[..n], "truncated.gltf").is_err());
    }
    // random bytes, with and without the GLB magic
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut random = |n: usize| -> Vec<u8> {
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 24) as u8
            })
            .collect()
    };
    for len in [1, 3, 12, 20, 100, 4096] {
        let r = random(len);
        expect_bytes_err(
            &r,
            &format!("random-{len}.glb"),
            "not a valid glTF 2.0 file",
        );
        let mut m = r.clone();
        if m.len() >= 4 {
            m[..4].copy_from_slice(b"glTF");
        }
        let e = try_import_bytes(&m, "magic.glb").expect_err("random with magic");
        assert!(e.contains("not a valid glTF 2.0 file"), "{e}");
    }
    // GLB headers with lengths smaller than the header itself (arithmetic underflow)
    for len in [0u32, 1, 11, 12, 19] {
        let mut h = good.clone();
        h[8..12].copy_from_slice(&len.to_le_bytes());
        expect_bytes_err(
            &h,
            &format!("glb-len-{len}.glb"),
            "not a valid glTF 2.0 file",
        );
    }
    // wrong version, wrong chunk type, chunk longer than the file
    let mut h = good.clone();
    h[4..8].copy_from_slice(&1u32.to_le_bytes());
    expect_bytes_err(&h, "glb-v1.glb", "not a valid glTF 2.0 file");
    let mut h = good.clone();
    h[16..20].copy_from_slice(b"JSOX");
    expect_bytes_err(&h, "glb-chunk.glb", "not a valid glTF 2.0 file");
    let mut h = good.clone();
    h[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    expect_bytes_err(&h, "glb-chunk-len.glb", "not a valid glTF 2.0 file");
    // empty file
    expect_bytes_err(&[], "empty.glb", "not a valid glTF 2.0 file");
    expect_bytes_err(&[], "empty.gltf", "not a valid glTF 2.0 file");
    // invalid JSON, JSON that is not glTF, absurd nesting
    let deep = "[".repeat(100_000);
    for (i, s) in [
        "{ not json",
        "[]",
        "{}",
        "null",
        "{\"asset\": {\"version\": \"2.0\"}, \"meshes\": [{}]}",
        "{\"asset\": {\"version\": \"2.0\"}, \"nodes\": [{\"mesh\": 3}]}",
        "{\"asset\": {\"version\": \"2.0\"}, \"scene\": 2}",
        deep.as_str(),
    ]
    .into_iter()
    .enumerate()
    {
        let e = expect_bytes_err(s.as_bytes(), &format!("json-{i}.gltf"), "");
        assert!(
            e.contains("not a valid glTF") || e.contains("no mesh"),
            "{s:.40}: {e}"
        );
    }
    // an empty but valid glTF
    expect_bytes_err(
        b"{\"asset\": {\"version\": \"2.0\"}}",
        "nothing.gltf",
        "has no mesh",
    );
    // a path that does not exist
    let e = try_import(Path::new("/nonexistent/ferncap/rig.glb")).expect_err("missing");
    assert!(e.contains("/nonexistent/ferncap/rig.glb"), "{e}");
}

/// Flips every byte of a small GLB in turn: anything may happen except a panic.
#[test]
fn byte_flips_never_panic() {
    let (mut d, mut root) = quad_rig();
    // include a texture, a sparse target and a sample region so more code runs
    let s = d.sparse_vec3(4, None, UNSIGNED_BYTE, &[1], &[[0.0, 0.0, 0.001]]);
    prim0(&mut root)["targets"][1]["POSITION"] = json!(s);
    let sr = d.scalars(&[1.0; 4]);
    prim0(&mut root)["attributes"]["_SAMPLE_REGION_NARROW"] = json!(sr);
    let view = d.view(&png(2, 2, &TEXELS));
    prim0(&mut root)["material"] = json!(0);
    root["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
    root["textures"] = json!([{"source": 0}]);
    root["images"] = json!([{"bufferView": view, "mimeType": "image/png"}]);
    let good = d.glb_bytes(&root);
    let rig = try_import_bytes(&good, "flip.glb").unwrap();
    assert!(rig.materials()[0].texture.is_some());
    let mut ok = 0;
    for i in 0..good.len() {
        for x in [0xffu8, 0x01, 0x10] {
            let mut b = good.clone();
            b[i] ^= x;
            if try_import_bytes(&b, "flip.glb").is_ok() {
                ok += 1;
            }
        }
    }
    // many flips land in data (float bits) and still import
    assert!(ok > 0);
}

/// Replaces every number in the JSON of a small GLB, in turn, with awkward values, and
/// removes every object member in turn: anything may happen except a panic.
#[test]
fn json_mutations_never_panic() {
    let (mut d, mut root) = quad_rig();
    let s = d.sparse_vec3(4, Some(&T1), UNSIGNED_SHORT, &[1], &[[0.0, 0.0, 0.001]]);
    prim0(&mut root)["targets"][1]["POSITION"] = json!(s);
    let sr = d.scalars(&[1.0; 4]);
    prim0(&mut root)["attributes"]["_SAMPLE_REGION_NARROW"] = json!(sr);
    let view = d.view(&png(2, 2, &TEXELS));
    prim0(&mut root)["material"] = json!(0);
    root["materials"] = json!([{
        "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "baseColorFactor": [1.0, 1.0, 1.0, 1.0]},
        "alphaMode": "MASK", "alphaCutoff": 0.5,
    }]);
    root["textures"] = json!([{"source": 0}]);
    root["images"] = json!([{"bufferView": view, "mimeType": "image/png"}]);
    root["nodes"] = json!([{"children": [1], "translation": [0.0, 0.0, 0.0]}, {"mesh": 0, "scale": [1.0, 1.0, 1.0]}]);
    root["meshes"][0]["extras"]["landmarks68"] = json!([0, 1, 2]);
    let full = d.complete(&root, None);
    try_import_bytes(&glb(&full, &d.bin), "mutation.glb").unwrap();

    // paths to every number and every object member
    fn walk(
        v: &Value,
        path: &mut Vec<Value>,
        numbers: &mut Vec<Vec<Value>>,
        members: &mut Vec<Vec<Value>>,
    ) {
        match v {
            Value::Number(_) => numbers.push(path.clone()),
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    path.push(json!(i));
                    walk(x, path, numbers, members);
                    path.pop();
                }
            }
            Value::Object(o) => {
                for (k, x) in o {
                    path.push(json!(k));
                    members.push(path.clone());
                    walk(x, path, numbers, members);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    fn at<'v>(v: &'v mut Value, path: &[Value]) -> &'v mut Value {
        path.iter().fold(v, |v, k| match k {
            Value::String(s) => &mut v[s.as_str()],
            k => &mut v[k.as_u64().unwrap() as usize],
        })
    }
    let (mut numbers, mut members) = (Vec::new(), Vec::new());
    walk(&full, &mut Vec::new(), &mut numbers, &mut members);
    assert!(numbers.len() > 50 && members.len() > 50);
    let awkward = [
        json!(0),
        json!(1),
        json!(2),
        json!(3),
        json!(5),
        json!(-1),
        json!(0.5),
        json!(255),
        json!(65_536),
        json!(u32::MAX),
        json!(1u64 << 40),
        json!(u64::MAX),
        json!(1e30),
        json!(-1e30),
    ];
    let mut imported = 0;
    for path in &numbers {
        for x in &awkward {
            let mut j = full.clone();
            *at(&mut j, path) = x.clone();
            if try_import_bytes(&glb(&j, &d.bin), "mutation.glb").is_ok() {
                imported += 1;
            }
        }
    }
    for path in &members {
        let mut j = full.clone();
        let (key, parent) = path.split_last().unwrap();
        at(&mut j, parent)
            .as_object_mut()
            .unwrap()
            .remove(key.as_str().unwrap());
        if try_import_bytes(&glb(&j, &d.bin), "mutation.glb").is_ok() {
            imported += 1;
        }
    }
    assert!(imported > 0);
}
