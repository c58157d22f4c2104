//! The renderer's options: a default render is unchanged by them (hashes taken before the
//! options existed), and each option does what its parameter says, measured on a small case.

use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::Rig;
use glam::{Quat, Vec3};

/// CRC-32 of a stacked render of the built-in actor through helmet-wide: a jaw-open smile
/// under `light`, the head slightly turned, default settings, noise seed 1.
fn default_render_crc(rig: &Rig, light: &str) -> u32 {
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let weights = rig.parse_weights("jawOpen=0.4,mouthSmile_L=0.6").unwrap();
    let mesh = rig.deformed(&weights);
    let head = Pose::from_quat(Quat::from_rotation_y(0.03), Vec3::new(0.5, -0.3, 1.0));
    let (w, h) = cams.view_size();
    let mut out = vec![0u8; (w * h) as usize * cams.len()];
    Renderer::new().render(
        rig,
        &mesh,
        &head,
        &cams,
        &Lighting::load(light).unwrap(),
        &RenderSettings::default(),
        1,
        &mut out,
    );
    crc32fast::hash(&out)
}

#[test]
fn a_default_render_is_unchanged() {
    // Measured on the renderer before any option existed (main at a1e44f2).
    let rig = Rig::default_actor();
    assert_eq!(default_render_crc(&rig, "studio"), 0x16D8_E884, "studio");
    assert_eq!(
        default_render_crc(&rig, "side-left"),
        0x7D5B_A1D1,
        "side-left"
    );
}

#[test]
fn a_default_render_of_an_ict_rig_is_unchanged() {
    let Some(p) = ferncap_core::assets::for_test("ict-actor-b.glb") else {
        return;
    };
    let rig = Rig::load(p.to_str().unwrap()).unwrap();
    assert_eq!(
        default_render_crc(&rig, "studio"),
        0x7BBC_F71D,
        "ict-actor-b"
    );
}

// --- each option on a small case, its parameter measured ---

use ferncap_core::camera::{Camera, Intrinsics};
use ferncap_core::render::sensor::{jpeg_compress, jpeg_decompress};
use ferncap_core::render::{
    Environment, KeyLight, OccluderKind, Sensor, ViewRenderer, shade_vertices,
};
use ferncap_core::rig::{Blendshape, Material, Primitive, RigParts, SampleRegionSource};
use glam::Vec2;

/// A 100 mm square facing +Z at z = 0, as an n × n grid of vertices (untextured, albedo 0.5).
fn grid_square(n: usize) -> Rig {
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (u, v) = (i as f32 / (n - 1) as f32, j as f32 / (n - 1) as f32);
            positions.push(Vec3::new(100.0 * u - 50.0, 50.0 - 100.0 * v, 0.0));
            uvs.push(Vec2::new(u, v));
        }
    }
    let mut triangles = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let a = (j * n + i) as u32;
            let (b, c, d) = (a + 1, a + n as u32 + 1, a + n as u32);
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
    }
    let count = triangles.len() as u32;
    let vertices = positions.len();
    Rig::from_parts(RigParts {
        name: format!("grid{n}"),
        positions,
        uvs,
        triangles,
        primitives: vec![Primitive {
            name: "p".into(),
            first_triangle: 0,
            triangle_count: count,
            material: 0,
        }],
        materials: vec![Material::plain("m", [0.5; 3])],
        blendshapes: vec![Blendshape::from_dense("b", &vec![Vec3::ZERO; vertices])],
        sample_region: (0..vertices as u32).collect(),
        sample_region_source: SampleRegionSource::BuiltIn,
        landmarks: None,
    })
    .unwrap()
}

fn front_camera(size: u32) -> Camera {
    Camera {
        name: "c".into(),
        intrinsics: Intrinsics::pinhole(size, size, 200.0),
        pose: Pose::look_at(Vec3::new(0.0, 0.0, 200.0), Vec3::ZERO, Vec3::NEG_Y).unwrap(),
    }
}

/// No noise, no blur, a linear response: radiance reads straight off the pixels.
fn clean() -> RenderSettings {
    RenderSettings {
        sensor: Sensor {
            exposure: 1.0,
            gain: 1.0,
            noise: 0.0,
            blur: 0.0,
        },
        background: 0.0,
        gamma: Some(1.0),
        ..RenderSettings::default()
    }
}

/// One view's radiance (before the sensor) and GRAY8 pixels.
fn view(
    rig: &Rig,
    cam: &Camera,
    light: &Lighting,
    settings: &RenderSettings,
    weights: &[f32],
) -> (Vec<f32>, Vec<u8>, (usize, usize)) {
    let mesh = rig.deformed(weights);
    let mut shade = Vec::new();
    let lit = if settings.subsurface_deg > 0.0 {
        light.softened(settings.subsurface_deg.to_radians())
    } else {
        light.clone()
    };
    shade_vertices(&mesh, glam::Mat3::IDENTITY, &lit, &mut shade);
    let mut v = ViewRenderer::new();
    let n = (cam.intrinsics.width * cam.intrinsics.height) as usize;
    let mut out = vec![0u8; n];
    v.render_lit(
        rig,
        &mesh,
        &Pose::IDENTITY,
        &shade,
        Some(light),
        cam,
        settings,
        3,
        &mut out,
    );
    (v.radiance().to_vec(), out, v.occlusion())
}

fn key_light(intensity: f32) -> Lighting {
    let mut l = Lighting::new(Environment::from_lights("dark", &[], 1.0).unwrap());
    l.intensity = 0.0;
    l.key = Some(KeyLight {
        direction: Vec3::Z,
        intensity,
    });
    l
}

#[test]
fn the_specular_peak_is_ggx_at_its_roughness() {
    let rig = grid_square(41);
    let cam = front_camera(200);
    let light = key_light(2.0);
    let (base, _, _) = view(&rig, &cam, &light, &clean(), &[0.0]);
    let peak = |roughness: f32| {
        let s = RenderSettings {
            specular: Some(ferncap_core::render::Specular {
                f0: 0.04,
                roughness,
            }),
            ..clean()
        };
        let (r, _, _) = view(&rig, &cam, &light, &s, &[0.0]);
        // the highlight of a light behind the camera sits at the image centre
        let c = 100 * 200 + 100;
        let max = (0..r.len()).max_by(|&a, &b| (r[a] - base[a]).total_cmp(&(r[b] - base[b])));
        let m = max.unwrap();
        assert!(
            ((m % 200) as i32 - 100).abs() <= 2 && ((m / 200) as i32 - 100).abs() <= 2,
            "peak at {m}"
        );
        r[c] - base[c]
    };
    // at normal incidence D = 1/(π α²), F = F0, G = 1: E F0 / (4 π α²)
    for rough in [0.3f32, 0.6] {
        let a = rough * rough;
        let expect = 2.0 * 0.04 / (4.0 * std::f32::consts::PI * a * a);
        let got = peak(rough);
        assert!(
            (got / expect - 1.0).abs() < 0.03,
            "roughness {rough}: {got} vs {expect}"
        );
    }
    // rougher is dimmer and wider: the peak falls as roughness⁻⁴
    let ratio = peak(0.3) / peak(0.6);
    assert!((ratio / 16.0 - 1.0).abs() < 0.05, "{ratio}");
    // the environment reflected: a uniform one (radiance 1/π) gives F(n·v)/π, F0 at normal
    // incidence and more toward grazing (Fresnel)
    let flat = Lighting::load("flat").unwrap();
    let s = RenderSettings {
        specular: Some(ferncap_core::render::Specular {
            f0: 0.04,
            roughness: 0.5,
        }),
        ..clean()
    };
    let (plain, _, _) = view(&rig, &cam, &flat, &clean(), &[0.0]);
    let (shiny, _, _) = view(&rig, &cam, &flat, &s, &[0.0]);
    let c = 100 * 200 + 100;
    let d = shiny[c] - plain[c];
    assert!((d - 0.04 / std::f32::consts::PI).abs() < 2e-4, "{d}");
    let mut oblique = cam.clone();
    oblique.pose = Pose::look_at(Vec3::new(0.0, 170.0, 105.0), Vec3::ZERO, Vec3::NEG_Y).unwrap();
    let (p2, _, _) = view(&rig, &oblique, &flat, &clean(), &[0.0]);
    let (s2, _, _) = view(&rig, &oblique, &flat, &s, &[0.0]);
    let nv = 105.0 / (170.0f32 * 170.0 + 105.0 * 105.0).sqrt();
    let expect = (0.04 + 0.96 * (1.0 - nv).powi(5)) / std::f32::consts::PI;
    let d2 = s2[c] - p2[c];
    assert!(
        d2 > 1.5 * d && (d2 / expect - 1.0).abs() < 0.03,
        "{d2} vs {expect}"
    );
}

#[test]
fn albedo_gain_scales_and_contrast_is_affine_about_the_mean() {
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let light = Lighting::load("studio").unwrap();
    let w = vec![0.0; rig.blendshape_count()];
    let at = |gain: f32, contrast: f32| {
        let s = RenderSettings {
            albedo: Some(ferncap_core::render::Albedo { gain, contrast }),
            ..clean()
        };
        view(&rig, &cams.cameras[0], &light, &s, &w).0
    };
    let (plain, _, _) = view(&rig, &cams.cameras[0], &light, &clean(), &w);
    let (one, g, c0, c1, c2) = (
        at(1.0, 1.0),
        at(1.5, 1.0),
        at(1.0, 0.0),
        at(1.0, 1.0),
        at(1.0, 2.0),
    );
    let lit: Vec<usize> = (0..plain.len()).filter(|&i| plain[i] > 0.01).collect();
    assert!(lit.len() > 10_000);
    let mut textured = 0;
    for &i in &lit {
        assert!(
            (one[i] - plain[i]).abs() < 1e-5 * plain[i].max(1.0),
            "gain 1 is neutral"
        );
        assert!((g[i] - 1.5 * plain[i]).abs() < 1e-4, "gain");
        // r(c) = r(0) + c (r(1) − r(0))
        assert!((c2[i] - (2.0 * c1[i] - c0[i])).abs() < 1e-4, "contrast");
        textured += usize::from((c1[i] - c0[i]).abs() > 1e-3);
    }
    assert!(
        textured > lit.len() / 4,
        "contrast acts on the texture: {textured}"
    );
}

#[test]
fn exposure_doubles_per_stop_and_noise_has_its_sigma_and_gamma_its_curve() {
    let rig = grid_square(5);
    // a camera that looks away: the whole view is background
    let mut cam = front_camera(200);
    cam.pose = Pose::look_at(
        Vec3::new(0.0, 0.0, 200.0),
        Vec3::new(0.0, 0.0, 400.0),
        Vec3::NEG_Y,
    )
    .unwrap();
    let light = Lighting::load("flat").unwrap();
    let bg = |s: RenderSettings| view(&rig, &cam, &light, &s, &[0.0]).1;
    let mean = |v: &[u8]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
    let base = RenderSettings {
        background: 0.2,
        ..clean()
    };
    let one = mean(&bg(base));
    let stop_up = mean(&bg(RenderSettings {
        sensor: Sensor {
            exposure: 2.0,
            ..base.sensor
        },
        ..base
    }));
    let stop_down = mean(&bg(RenderSettings {
        sensor: Sensor {
            exposure: 0.5,
            ..base.sensor
        },
        ..base
    }));
    assert!((one - 51.0).abs() < 0.6, "{one}");
    assert!((stop_up / one - 2.0).abs() < 0.02 && (one / stop_down - 2.0).abs() < 0.05);
    // read noise σ in DN
    for sigma in [2.0f32, 6.0] {
        let v = bg(RenderSettings {
            sensor: Sensor {
                noise: sigma,
                ..base.sensor
            },
            ..base
        });
        let m = mean(&v);
        let sd = (v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            (sd - sigma as f64).abs() < 0.05 * sigma as f64 + 0.1,
            "σ {sigma}: {sd}"
        );
    }
    // response curves: DN = 255 x^(1/γ), and the default sRGB curve
    for g in [1.8f32, 2.6] {
        let v = mean(&bg(RenderSettings {
            gamma: Some(g),
            ..base
        }));
        assert!(
            (v - 255.0 * 0.2f64.powf(1.0 / g as f64)).abs() < 0.6,
            "γ {g}: {v}"
        );
    }
    let srgb = mean(&bg(RenderSettings {
        gamma: None,
        ..base
    }));
    assert!((srgb - 255.0 * (1.055 * 0.2f64.powf(1.0 / 2.4) - 0.055)).abs() < 0.6);
}

#[test]
fn vignetting_defocus_and_motion_blur_act_on_the_render() {
    let rig = grid_square(21);
    let cam = front_camera(200);
    let light = Lighting::load("flat").unwrap();
    // vignetting of a flat background: the corner loses v of its light
    let mut away = cam.clone();
    away.pose = Pose::look_at(
        Vec3::new(0.0, 0.0, 200.0),
        Vec3::new(0.0, 0.0, 400.0),
        Vec3::NEG_Y,
    )
    .unwrap();
    let s = RenderSettings {
        background: 0.8,
        vignetting: 0.3,
        ..clean()
    };
    let (_, px, _) = view(&rig, &away, &light, &s, &[0.0]);
    let centre = px[100 * 200 + 100] as f32;
    assert!((centre - 204.0).abs() <= 1.0, "{centre}");
    for i in [0, 199, 199 * 200, 200 * 200 - 1] {
        assert!(
            (px[i] as f32 / centre - 0.7).abs() < 0.01,
            "corner {}",
            px[i]
        );
    }
    // defocus and motion blur soften the square's edge by their PSF's extent
    let edge = |s: &RenderSettings| {
        let (_, px, _) = view(&rig, &cam, &light, s, &[0.0]);
        // the row through the centre: count the pixels strictly between dark and lit
        let row = &px[100 * 200..101 * 200];
        let col: Vec<u8> = (0..200).map(|y| px[y * 200 + 100]).collect();
        let ramp = |l: &[u8]| l[..100].iter().filter(|&&v| v > 3 && v < 124).count();
        (ramp(row), ramp(&col))
    };
    let sharp = edge(&clean());
    assert!(sharp.0 <= 1 && sharp.1 <= 1, "{sharp:?}");
    // a disc of radius 4 spreads an edge over about 2·4 pixels (the disc's outermost
    // columns hold too few pixels to pass 3 DN), in every direction
    let d = edge(&RenderSettings {
        defocus_px: 4.0,
        ..clean()
    });
    assert!((6..=9).contains(&d.0) && (6..=9).contains(&d.1), "{d:?}");
    // a horizontal line of 10 px spreads vertical edges only
    let m = edge(&RenderSettings {
        motion_blur: Some(ferncap_core::render::MotionBlur {
            length_px: 10.0,
            angle_deg: 0.0,
        }),
        ..clean()
    });
    assert!((9..=11).contains(&m.0) && m.1 <= 1, "{m:?}");
}

/// libjpeg's quality from a JPEG's luminance quantisation table: the quality whose scaled
/// Annex K table it is.
fn jpeg_quality(bytes: &[u8]) -> Option<u8> {
    const ANNEX_K: [u32; 64] = [
        16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69,
        56, 14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81,
        104, 113, 92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
    ];
    let i = bytes.windows(2).position(|w| w == [0xFF, 0xDB])?;
    // marker, length (2), Pq/Tq (1), 64 entries
    let mut table: Vec<u32> = bytes[i + 5..i + 69].iter().map(|&v| v as u32).collect();
    table.sort_unstable();
    (1..=100u32).find_map(|q| {
        let scale = if q < 50 { 5000 / q } else { 200 - 2 * q };
        let mut t: Vec<u32> = ANNEX_K
            .iter()
            .map(|&v| ((v * scale + 50) / 100).clamp(1, 255))
            .collect();
        t.sort_unstable();
        (t == table).then_some(q as u8)
    })
}

#[test]
fn jpeg_compression_has_its_quality() {
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let light = Lighting::load("studio").unwrap();
    let w = vec![0.0; rig.blendshape_count()];
    let d = RenderSettings::default();
    let (_, clean_px, _) = view(&rig, &cams.cameras[0], &light, &d, &w);
    let (vw, vh) = cams.view_size();
    let psnr = |a: &[u8], b: &[u8]| {
        let mse = a
            .iter()
            .zip(b)
            .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
            .sum::<f64>()
            / a.len() as f64;
        10.0 * (255.0f64 * 255.0 / mse.max(1e-9)).log10()
    };
    let mut last = f64::INFINITY;
    for q in [95u8, 80, 50, 20] {
        let mut bytes = Vec::new();
        jpeg_compress(&clean_px, vw as usize, vh as usize, q, &mut bytes).unwrap();
        assert_eq!(
            jpeg_quality(&bytes),
            Some(q),
            "the file's tables are quality {q}'s"
        );
        let mut back = vec![0u8; clean_px.len()];
        jpeg_decompress(&bytes, &mut back).unwrap();
        // the render option gives exactly this round trip
        let s = RenderSettings {
            jpeg_quality: Some(q),
            ..d
        };
        let (_, px, _) = view(&rig, &cams.cameras[0], &light, &s, &w);
        assert_eq!(px, back);
        let p = psnr(&clean_px, &px);
        assert!(p < last && p > 25.0, "quality {q}: PSNR {p:.1} dB");
        last = p;
    }
    assert!(jpeg_decompress(b"not a jpeg", &mut [0u8; 4]).is_err());
}

#[test]
fn occluders_hide_part_of_the_face() {
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let light = Lighting::load("studio").unwrap();
    let w = vec![0.0; rig.blendshape_count()];
    for (kind, lo, hi) in [
        (OccluderKind::Hand, 0.05, 0.45),
        (OccluderKind::Microphone, 0.01, 0.2),
        (OccluderKind::Hair, 0.01, 0.25),
    ] {
        let frac = |scale: f32| -> Vec<f32> {
            cams.cameras
                .iter()
                .map(|cam| {
                    let s = RenderSettings {
                        occluder: Some(ferncap_core::render::Occluder { kind, scale }),
                        ..RenderSettings::default()
                    };
                    let (_, _, (face, hidden)) = view(&rig, cam, &light, &s, &w);
                    hidden as f32 / face.max(1) as f32
                })
                .collect()
        };
        let f = frac(1.0);
        println!("{kind}: hides {f:?} of the face pixels");
        assert!(f.iter().any(|&x| x > lo), "{kind}: {f:?}");
        assert!(f.iter().all(|&x| x < hi), "{kind}: {f:?}");
        let big = frac(1.5);
        assert!(
            big.iter().sum::<f32>() > f.iter().sum::<f32>(),
            "{kind}: scale"
        );
    }
    // no occluder, nothing hidden; the face pixels are counted only with one
    let (_, _, o) = view(
        &rig,
        &cams.cameras[0],
        &light,
        &RenderSettings::default(),
        &w,
    );
    assert_eq!(o, (0, 0));
}

#[test]
fn options_reach_the_renderer_through_their_text() {
    // what `--render-options` gives rigrender, train, render and eval
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let light = Lighting::load("studio").unwrap();
    let mesh = rig.deformed(&vec![0.0; rig.blendshape_count()]);
    let (w, h) = cams.view_size();
    let render = |s: &RenderSettings| {
        let mut out = vec![0u8; (w * h) as usize * cams.len()];
        Renderer::new().render(&rig, &mesh, &Pose::IDENTITY, &cams, &light, s, 1, &mut out);
        out
    };
    let plain = render(&RenderSettings::default());
    for spec in [
        "specular=0.05,roughness=0.3",
        "subsurface=30",
        "albedo-gain=0.8",
        "occluder=microphone",
        "defocus=3",
        "motion=6,motion-angle=90",
        "vignetting=0.3",
        "gamma=2.6",
        "jpeg=60",
        "exposure=1.1",
    ] {
        let s: RenderSettings = spec.parse().unwrap();
        assert_ne!(render(&s), plain, "{spec} changes the render");
    }
    assert_eq!(render(&"".parse().unwrap()), plain);
}
