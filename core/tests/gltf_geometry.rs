//! glTF import of geometry on small synthetic files (the writer is in `gltf/`): dense and sparse
//! morph targets, primitives sharing or owning their accessors, several mesh nodes, scenes and
//! node transforms.

mod gltf;

use gltf::*;

// ---------------------------------------------------------------------------------------------
// 1. Minimal quad with dense targets
// ---------------------------------------------------------------------------------------------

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
