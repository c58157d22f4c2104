//! glTF import of materials and textures on small synthetic files (the writer is in `gltf/`):
//! embedded PNG and JPEG, external images relative to the file, references outside the rig
//! folder, and textures without texture coordinates.

mod gltf;

use gltf::*;

// ---------------------------------------------------------------------------------------------
// 8. Materials and textures
// ---------------------------------------------------------------------------------------------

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
    // the material rig with the PNG embedded in a buffer view
    let embedded = || {
        let mut d = Doc::default();
        let view = d.view(&png);
        let root = material_rig(
            &mut d,
            json!({"bufferView": view, "mimeType": "image/png"}),
            false,
        );
        (d, root)
    };
    let (d, mut root) = embedded();
    root["meshes"][0]["primitives"][0]["attributes"]
        .as_object_mut()
        .unwrap()
        .remove("TEXCOORD_0");
    expect_err(&d, &root, "tex-no-uv.glb", "no TEXCOORD_0");
    // also when the textured material was already seen on a primitive that has UVs
    let (d, mut root) = embedded();
    root["meshes"][0]["primitives"][1]["material"] = json!(0);
    root["meshes"][0]["primitives"][1]["attributes"]
        .as_object_mut()
        .unwrap()
        .remove("TEXCOORD_0");
    expect_err(&d, &root, "tex-no-uv-cached.glb", "no TEXCOORD_0");
    // texCoord 1 is not supported
    let (d, mut root) = embedded();
    root["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = json!(1);
    expect_err(&d, &root, "tex-coord1.glb", "TEXCOORD_1");
}
