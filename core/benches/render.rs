//! Renderer and deformation benchmarks.
//!
//! `render_view`: one 1280×720 helmet view of ict-generic (per-vertex shading included),
//! on ONE core (a one-thread rayon pool). Target: 15 ms median or less. Then the same view
//! with each render option on, one at a time.
//! Falls back to the built-in actor when the shared assets are missing (and says so).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::render::{Lighting, RenderSettings, ViewRenderer, shade_vertices};
use ferncap_core::rig::Rig;

fn load_rig() -> Rig {
    match ferncap_core::assets::find("ict-generic.glb") {
        Some(p) => Rig::load(p.to_str().unwrap()).expect("ict-generic.glb"),
        None => {
            eprintln!("ict-generic.glb not found: benchmarking the built-in default actor instead");
            Rig::default_actor()
        }
    }
}

fn benches(c: &mut Criterion) {
    let rig = load_rig();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let mut weights = vec![0.0f32; rig.blendshape_count()];
    for (j, w) in weights.iter_mut().enumerate() {
        *w = ((j * 37 % 11) as f32 / 11.0) * 0.5;
    }
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let light = Lighting::load("studio").unwrap();
    let settings = RenderSettings::default();
    let mesh = rig.deformed(&weights);

    let mut g = c.benchmark_group(rig.name().to_string());
    g.sample_size(30);
    g.bench_function("deform_all_weights_1core", |b| {
        let mut m = mesh.clone();
        one.install(|| b.iter(|| rig.deform(black_box(&weights), &mut m)));
    });
    g.bench_function("render_view_1280x720_1core", |b| {
        let mut view = ViewRenderer::new();
        let mut shade = Vec::new();
        let mut out = vec![0u8; 1280 * 720];
        one.install(|| {
            b.iter(|| {
                shade_vertices(&mesh, Pose::IDENTITY.rotation, &light, &mut shade);
                view.render(
                    &rig,
                    &mesh,
                    &Pose::IDENTITY,
                    &shade,
                    &cams.cameras[0],
                    &settings,
                    1,
                    &mut out,
                );
                black_box(&out);
            })
        });
    });
    // The render options (off in the view above), one at a time: what each costs.
    for spec in [
        "specular=0.028,roughness=0.3",
        "subsurface=30",
        "albedo-contrast=1.5",
        "occluder=hand",
        "occluder=hair",
        "defocus=4",
        "motion=12,motion-angle=90",
        "vignetting=0.3",
        "gamma=2.6",
        "jpeg=80",
    ] {
        let options: RenderSettings = spec.parse().unwrap();
        let lit = if options.subsurface_deg > 0.0 {
            light.softened(options.subsurface_deg.to_radians())
        } else {
            light.clone()
        };
        g.bench_function(format!("render_view_1core_{spec}"), |b| {
            let mut view = ViewRenderer::new();
            let mut shade = Vec::new();
            let mut out = vec![0u8; 1280 * 720];
            one.install(|| {
                b.iter(|| {
                    shade_vertices(&mesh, Pose::IDENTITY.rotation, &lit, &mut shade);
                    view.render_lit(
                        &rig,
                        &mesh,
                        &Pose::IDENTITY,
                        &shade,
                        Some(&light),
                        &cams.cameras[0],
                        &options,
                        1,
                        &mut out,
                    );
                    black_box(&out);
                })
            });
        });
    }
    g.finish();
}

criterion_group!(render, benches);
criterion_main!(render);
