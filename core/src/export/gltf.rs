//! glTF 2.0 binary (`.glb`) of a take: the rig with its morph targets, animated.
//!
//! The scene is two nodes:
//!
//! * `head` (node 0): the rig transform, the head's pose in the camera rig, as a rotation and a
//!   translation (metres) channel keyed on every frame. The scene's frame is the camera rig's
//!   (right-handed, +Y up, the face toward +Z at identity: glTF's own convention, so nothing is
//!   converted but mm → m).
//! * `face` (node 1, a child of `head`): the rig's mesh, one primitive per rig primitive, with
//!   one POSITION morph target per blendshape (sparse accessors: only the vertices a shape
//!   moves are stored), named in `mesh.extras.targetNames` (Blender's shape-key names), and a
//!   `weights` channel keyed on every frame.
//!
//! Keys are linear, at the frames' times in seconds from the first exported frame. The
//! animation's `extras.ferncap` holds, per key, the take's frame number and, where the take has
//! them, the SMPTE timecodes (`timecodes`, with `timecode_rate` as `[num, den]`).
//!
//! Materials keep the rig's base colour factor, alpha mode and sidedness (textures are not
//! exported). The whole animation is held in memory while the file is built: 53 weights, a
//! rotation and a translation per frame, about 250 bytes.

use std::io::{BufRead, Write};

use serde_json::{Value, json};

use super::{Frame, Timeline};
use crate::rig::{AlphaMode, Rig};
use crate::{Error, Result};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;

/// The binary chunk and its buffer views.
#[derive(Default)]
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.data.len().is_multiple_of(4) {
            self.data.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.data.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.data.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    fn accessor(&mut self, a: Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A float accessor of `n`-component items (`SCALAR`, `VEC3`, `VEC4`) in its own view.
    fn floats(
        &mut self,
        values: &[f32],
        kind: &str,
        n: usize,
        target: Option<u32>,
        bounds: bool,
    ) -> usize {
        let view = self.view(bytemuck::cast_slice(values), target);
        let mut a = json!({"bufferView": view, "componentType": FLOAT, "count": values.len() / n, "type": kind});
        if bounds {
            let (lo, hi) = min_max(values, n);
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessor(a)
    }
}

fn min_max(values: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; n];
    let mut hi = vec![f32::NEG_INFINITY; n];
    for item in values.chunks_exact(n) {
        for k in 0..n {
            lo[k] = lo[k].min(item[k]);
            hi[k] = hi[k].max(item[k]);
        }
    }
    if values.is_empty() {
        lo.fill(0.0);
        hi.fill(0.0);
    }
    (lo, hi)
}

/// The collected animation.
#[derive(Default)]
struct Keys {
    times: Vec<f32>,
    weights: Vec<f32>,
    rotations: Vec<f32>,
    translations: Vec<f32>,
    frames: Vec<u64>,
    timecodes: Vec<Option<String>>,
    rate: Option<[u32; 2]>,
}

impl Keys {
    fn push(&mut self, f: &Frame) {
        self.times.push(f.time as f32);
        self.weights.extend_from_slice(&f.weights);
        self.rotations
            .extend_from_slice(&f.rotation.normalize().to_array());
        self.translations
            .extend_from_slice(&(f.translation * 1e-3).to_array());
        self.frames.push(f.frame);
        if let Some(tc) = f.timecode {
            self.rate.get_or_insert([tc.rate.num, tc.rate.den]);
        }
        self.timecodes.push(f.timecode.map(|t| t.to_string()));
    }
}

/// What [`write_glb`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct GlbSummary {
    pub frames: usize,
    pub morph_targets: usize,
    pub bytes: usize,
}

/// Builds the `.glb` of `rig` animated by the timeline's frames and writes it to `out`.
pub fn write_glb<R: BufRead, W: Write>(
    rig: &Rig,
    timeline: &mut Timeline<R>,
    take_name: &str,
    out: &mut W,
) -> Result<GlbSummary> {
    let mut keys = Keys::default();
    while let Some(f) = timeline.next_frame()? {
        // Resampled or trimmed times are already increasing; a recorded take's too (checked).
        keys.push(&f);
    }
    if keys.times.is_empty() {
        return Err(Error::invalid(
            "export",
            "the take has no state in the exported range",
        ));
    }
    let glb = build(rig, &keys, take_name)?;
    out.write_all(&glb)
        .and_then(|_| out.flush())
        .map_err(|e| Error::invalid("glTF output", e.to_string()))?;
    Ok(GlbSummary {
        frames: keys.times.len(),
        morph_targets: rig.blendshape_count(),
        bytes: glb.len(),
    })
}

fn build(rig: &Rig, keys: &Keys, take_name: &str) -> Result<Vec<u8>> {
    let mut bin = Bin::default();
    let neutral = rig.deformed(&[]);
    let positions: Vec<f32> = neutral
        .positions
        .iter()
        .flat_map(|p| (*p * 1e-3).to_array())
        .collect();
    let normals: Vec<f32> = neutral
        .normals
        .iter()
        .flat_map(|n| n.normalize_or(glam::Vec3::Z).to_array())
        .collect();
    let pos = bin.floats(&positions, "VEC3", 3, Some(ARRAY_BUFFER), true);
    let nor = bin.floats(&normals, "VEC3", 3, Some(ARRAY_BUFFER), false);
    let indices: Vec<u32> = rig.triangles().iter().flatten().copied().collect();
    let index_view = bin.view(bytemuck::cast_slice(&indices), Some(ELEMENT_ARRAY_BUFFER));

    // Morph targets: sparse accessors over an implicit zero buffer.
    let n = rig.vertex_count();
    let mut targets = Vec::with_capacity(rig.blendshape_count());
    for b in rig.blendshapes() {
        let deltas: Vec<f32> = b
            .deltas
            .iter()
            .flat_map(|d| (*d * 1e-3).to_array())
            .collect();
        let (mut lo, mut hi) = min_max(&deltas, 3);
        if b.indices.len() < n {
            // The vertices the shape does not move count as zero deltas.
            for k in 0..3 {
                lo[k] = lo[k].min(0.0);
                hi[k] = hi[k].max(0.0);
            }
        }
        let mut a =
            json!({"componentType": FLOAT, "count": n, "type": "VEC3", "min": lo, "max": hi});
        if !b.indices.is_empty() {
            let iv = bin.view(bytemuck::cast_slice(&b.indices), None);
            let vv = bin.view(bytemuck::cast_slice(&deltas), None);
            a["sparse"] = json!({
                "count": b.indices.len(),
                "indices": {"bufferView": iv, "componentType": UNSIGNED_INT},
                "values": {"bufferView": vv},
            });
        }
        targets.push(json!({"POSITION": bin.accessor(a)}));
    }

    let mut primitives = Vec::new();
    for p in rig.primitives() {
        if p.triangle_count == 0 {
            continue;
        }
        let idx = bin.accessor(json!({
            "bufferView": index_view,
            "byteOffset": p.first_triangle as usize * 12,
            "componentType": UNSIGNED_INT,
            "count": p.triangle_count as usize * 3,
            "type": "SCALAR",
        }));
        primitives.push(json!({
            "attributes": {"POSITION": pos, "NORMAL": nor},
            "indices": idx,
            "material": p.material,
            "mode": 4,
            "targets": targets,
        }));
    }
    let materials: Vec<Value> = rig
        .materials()
        .iter()
        .map(|m| {
            let mut v = json!({
                "name": m.name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": m.base_color,
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.7,
                },
                "doubleSided": m.double_sided,
            });
            match m.alpha_mode {
                AlphaMode::Opaque => {}
                AlphaMode::Mask { cutoff } => {
                    v["alphaMode"] = json!("MASK");
                    v["alphaCutoff"] = json!(cutoff);
                }
                AlphaMode::Blend => v["alphaMode"] = json!("BLEND"),
            }
            v
        })
        .collect();

    // Animation.
    let time = bin.floats(&keys.times, "SCALAR", 1, None, true);
    let weights = bin.floats(&keys.weights, "SCALAR", 1, None, false);
    let rotation = bin.floats(&keys.rotations, "VEC4", 4, None, false);
    let translation = bin.floats(&keys.translations, "VEC3", 3, None, false);
    let mut extras = json!({"take": take_name, "frames": keys.frames});
    if let Some(rate) = keys.rate {
        extras["timecode_rate"] = json!(rate);
        extras["timecodes"] = json!(keys.timecodes);
    }
    let names = rig.blendshape_names();
    let doc = json!({
        "asset": {"version": "2.0", "generator": concat!("ferncap export ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"name": take_name, "nodes": [0]}],
        "nodes": [
            {
                "name": "head",
                "children": [1],
                "rotation": &keys.rotations[..4],
                "translation": &keys.translations[..3],
            },
            {"name": "face", "mesh": 0},
        ],
        "meshes": [{
            "name": rig.name(),
            "primitives": primitives,
            "weights": vec![0.0f32; names.len()],
            "extras": {"targetNames": names},
        }],
        "materials": materials,
        "animations": [{
            "name": take_name,
            "samplers": [
                {"input": time, "output": weights, "interpolation": "LINEAR"},
                {"input": time, "output": rotation, "interpolation": "LINEAR"},
                {"input": time, "output": translation, "interpolation": "LINEAR"},
            ],
            "channels": [
                {"sampler": 0, "target": {"node": 1, "path": "weights"}},
                {"sampler": 1, "target": {"node": 0, "path": "rotation"}},
                {"sampler": 2, "target": {"node": 0, "path": "translation"}},
            ],
            "extras": {"ferncap": extras},
        }],
        "buffers": [{"byteLength": bin.data.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    let mut json = serde_json::to_vec(&doc).map_err(|e| Error::invalid("glTF", e.to_string()))?;
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let mut data = bin.data;
    while !data.len().is_multiple_of(4) {
        data.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + data.len();
    let total32 = u32::try_from(total)
        .map_err(|_| Error::invalid("glTF", format!("{total} bytes is too large for a .glb")))?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total32.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&data);
    Ok(out)
}

/// The JSON chunk of a `.glb` (for tests and tools).
pub fn glb_json(glb: &[u8]) -> Result<Value> {
    let bad = |m: &str| Error::invalid("glb", m.to_string());
    if glb.len() < 20 || &glb[..4] != b"glTF" {
        return Err(bad("not a binary glTF file"));
    }
    let len = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let json = glb
        .get(20..20 + len)
        .ok_or_else(|| bad("truncated JSON chunk"))?;
    serde_json::from_slice(json).map_err(|e| bad(&e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::StateRecord;
    use crate::take::TakeReader;

    #[test]
    fn glb_has_the_mesh_targets_and_a_key_per_state() {
        let rig = Rig::default_actor();
        let names = rig.blendshape_names();
        let mut text = String::new();
        for i in 0..4u64 {
            let rec = StateRecord {
                frame: 10 + i,
                pts_ns: Some(i * 20_000_000),
                timecode: None,
                weights: names.iter().map(|n| (n.clone(), i as f32 * 0.25)).collect(),
                rotation: [0.0, 0.0, 0.0, 1.0],
                translation_mm: [i as f32, 0.0, 0.0],
                confidence: 1.0,
                tracking: true,
            };
            text.push_str(&rec.to_line());
        }
        let mut tl = Timeline::new(
            TakeReader::new(text.as_bytes(), "t"),
            &rig,
            Default::default(),
        );
        let mut out = Vec::new();
        let s = write_glb(&rig, &mut tl, "t", &mut out).unwrap();
        assert_eq!(s.frames, 4);
        assert_eq!(s.bytes, out.len());
        let doc = glb_json(&out).unwrap();
        assert_eq!(
            doc["meshes"][0]["extras"]["targetNames"]
                .as_array()
                .unwrap()
                .len(),
            names.len()
        );
        let t = &doc["accessors"][doc["animations"][0]["samplers"][0]["input"]
            .as_u64()
            .unwrap() as usize];
        assert_eq!(t["count"], 4);
        assert!((t["max"][0].as_f64().unwrap() - 0.06).abs() < 1e-6);
        assert_eq!(
            doc["animations"][0]["extras"]["ferncap"]["frames"],
            json!([10, 11, 12, 13])
        );
        let w = &doc["accessors"][doc["animations"][0]["samplers"][0]["output"]
            .as_u64()
            .unwrap() as usize];
        assert_eq!(w["count"].as_u64().unwrap() as usize, 4 * names.len());
    }
}
