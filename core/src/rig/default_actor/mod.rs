//! The built-in default actor: a procedurally modelled human head, made in code, that a fresh
//! machine with no asset files can track.
//!
//! Units and frame follow the rig conventions: millimetres, head space, +Y up, the face looking
//! toward +Z, subject's left = +X (`_L` shapes act on +X). The head is placed and sized like
//! the ICT-FaceKit head (face region about x ±75, y −103…+96, z +24…+131, centroid near
//! (0, 5, 92)), so the same camera presets frame both.
//!
//! # Model
//!
//! - **Skin** (`surface`, `mesh`): one closed grid over a radial parametrisation around a
//!   point inside the head: columns are azimuth U and rows elevation V (100 × radians, about
//!   1 mm apart on the face, coarser over the scalp, back and neck). The radius is a smooth
//!   union (polynomial smooth max of exact ray exits) of a few solids — cranium ellipsoid, jaw
//!   cylinder cut by the jaw-line plane and capped by an ellipsoid, two cheek masses, a
//!   submental pad and the neck — plus a relief of compact C² bumps and ridges: forehead,
//!   brow ridge, glabella, temples, cheekbones, nose (bridge, tip, alae), orbicularis mound,
//!   lips with a groove at the slit and a tubercle, modioli, nasolabial folds, mentolabial
//!   sulcus and chin. Around each eye the skin is pushed out over a lid sphere (eyeball +
//!   1.1 mm). Each eye fissure is one row of missing grid quads: its two margin rows are
//!   placed on an almond-shaped margin drawn on the eyeball (tucked 0.25 mm inside it, so no
//!   gap can show) and the rows around are warped in V to meet them. The mouth is a slit
//!   along one grid row whose interior vertices are duplicated for the lower lip, with
//!   inner-lip (mucosa) strips curling into the mouth from both edges. The ears are
//!   two-sided shells (helix, antihelix, tragus, concha) set into the side of the head; the
//!   neck ends in a flat stump. All of this is the `skin` primitive.
//! - **Other primitives**: `mouth_interior` (an inward-facing ellipsoid behind the lips, seen
//!   only through the open slit), `teeth` (upper and lower dental arches with notches between
//!   teeth), `sclera` and `iris` (a UV sphere per eye; the iris cap is textured with radial
//!   fibres and a black pupil). Eyeballs, cavity and teeth sit inside the skin.
//! - **Texture** (`texture`): 1024² linear luminance, designed as linear RGB skin colour
//!   per texel: mottling and pores at five scales (3–22 mm on a coarse lattice, 0.5–1.3 mm
//!   per texel), freckles and moles at three scales, redness, periorbital shading, brows with
//!   hair strokes, lash lines and lid creases, caruncles, lips, nostrils, alar creases,
//!   stubble and a short-cropped hairline. Texels map to surface points through the grid;
//!   noise uses near-isometric coordinates measured on the smooth base solids, features use
//!   the angular domain. UVs are grid-index coordinates (the bottom strip holds inner lips and
//!   ears), so the pattern is never stretched, only sampled more finely where the mesh is.
//! - **Blendshapes** (`blendshapes`): 37 ARKit-style shapes as sparse deltas (mm) from
//!   compactly supported falloff fields. The jaw is a linear-blend-skinned bone (rotation
//!   about a hinge at the ears plus the condyles' forward slide) carrying the chin, lower lip,
//!   lower teeth and cavity floor; lids rotate about the eyeball centre so they slide over it,
//!   a blink closing until the lids' outer surfaces meet; `_R` shapes are exact mirrors of
//!   `_L`. `mouthClose` is ARKit's compensation for `jawOpen` (lips sealed over an open jaw);
//!   on its own it pushes the lower lip into the upper, as in ARKit-style rigs.
//! - **Sample region and landmarks** (`landmarks`): the face skin from the hairline to the
//!   jawline and in front of the ears; 68 iBUG landmarks at anatomical vertices.
//!
//! Everything is deterministic (integer-hash noise, no RNG) and built in one pass; the
//! texture and the blendshapes are computed in parallel with rayon.

mod blendshapes;
mod landmarks;
mod math;
mod mesh;
mod surface;
#[cfg(test)]
mod tests;
mod texture;

use std::sync::Arc;

use super::{Material, Primitive, Rig, RigParts, SampleRegionSource};

/// Skin colour without its texture (the texture carries the albedo, with a white factor).
const SKIN_TONE: [f32; 3] = [0.56, 0.37, 0.29];
/// Linear base colours of the untextured materials.
const MOUTH_INTERIOR: [f32; 3] = [0.15, 0.01, 0.012];
const TEETH: [f32; 3] = [0.62, 0.58, 0.5];
const SCLERA: [f32; 3] = [0.62, 0.58, 0.55];
/// Brown tint of the iris texture.
const IRIS: [f32; 3] = [0.7, 0.45, 0.3];

/// Builds the default actor.
pub(crate) fn build() -> Rig {
    let anatomy = surface::Anatomy::new();
    let model = mesh::build(&anatomy);
    let (skin_tex, blendshapes) = rayon::join(
        || texture::skin(&model, &anatomy),
        || blendshapes::build(&model, &anatomy),
    );
    let iris_tex = texture::iris();
    let sample_region = landmarks::sample_region(&model, &anatomy);
    let landmarks = landmarks::landmarks(&model, &anatomy, &sample_region);

    // The textures are generated here and always valid; should one ever fail, the material
    // falls back to its plain colour rather than panicking.
    let skin_tex = skin_tex.ok().map(Arc::new);
    let has_skin = skin_tex.is_some();
    let iris_tex = iris_tex.ok().map(Arc::new);
    let materials = vec![
        Material {
            texture: skin_tex,
            ..Material::plain("skin", if has_skin { [1.0; 3] } else { SKIN_TONE })
        },
        Material::plain("mouth_interior", MOUTH_INTERIOR),
        Material::plain("teeth", TEETH),
        Material::plain("sclera", SCLERA),
        Material {
            texture: iris_tex,
            ..Material::plain("iris", IRIS)
        },
    ];
    let primitives = model
        .prims
        .iter()
        .enumerate()
        .map(|(i, p)| Primitive {
            name: p.name.into(),
            first_triangle: p.first,
            triangle_count: p.count,
            material: i as u32,
        })
        .collect();
    Rig::from_parts(RigParts {
        name: "default".into(),
        positions: model.pos,
        uvs: model.uv,
        triangles: model.tris,
        primitives,
        materials,
        blendshapes,
        sample_region,
        sample_region_source: SampleRegionSource::BuiltIn,
        landmarks: Some(landmarks),
    })
    .expect("the built-in actor's generated data is valid")
}
