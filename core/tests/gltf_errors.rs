//! glTF import of malformed synthetic files (the writer is in `gltf/`): every one must give an
//! error naming what is wrong, never a panic, including byte flips and JSON mutations.

mod gltf;

use gltf::*;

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
