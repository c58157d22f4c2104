//! glTF import of what a rig adds to its mesh, on small synthetic files (the writer is in
//! `gltf/`): sample-region attributes and the 68 landmarks.

mod gltf;

use gltf::*;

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
