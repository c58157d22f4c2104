//! The built-in default actor (placeholder: a flat quad until the procedural head lands).

use glam::{Vec2, Vec3};

use super::{Blendshape, Material, Primitive, Rig, RigParts, SampleRegionSource};

pub(crate) fn build() -> Rig {
    let positions = vec![
        Vec3::new(-50.0, -50.0, 100.0),
        Vec3::new(50.0, -50.0, 100.0),
        Vec3::new(50.0, 50.0, 100.0),
        Vec3::new(-50.0, 50.0, 100.0),
    ];
    let mut lift = vec![Vec3::ZERO; 4];
    lift[0] = Vec3::new(0.0, -10.0, 0.0);
    Rig::from_parts(RigParts {
        name: "default".into(),
        uvs: vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y],
        positions,
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        primitives: vec![Primitive {
            name: "skin".into(),
            first_triangle: 0,
            triangle_count: 2,
            material: 0,
        }],
        materials: vec![Material::plain("skin", [0.6, 0.45, 0.4])],
        blendshapes: vec![Blendshape::from_dense("jawOpen", &lift)],
        sample_region: vec![0, 1, 2, 3],
        sample_region_source: SampleRegionSource::BuiltIn,
        landmarks: None,
    })
    .expect("built-in actor is valid")
}
