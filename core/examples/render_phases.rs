use ferncap_core::camera::{CameraRig, Pose};
use ferncap_core::render::{Lighting, RenderSettings, ViewRenderer, shade_vertices};
use ferncap_core::rig::Rig;
use std::time::Instant;
fn main() {
    let rig = Rig::load(
        ferncap_core::assets::find("ict-generic.glb")
            .unwrap()
            .to_str()
            .unwrap(),
    )
    .unwrap();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let light = Lighting::load("studio").unwrap();
    let mesh = rig.deformed(&[]);
    let mut shade = Vec::new();
    let mut view = ViewRenderer::new();
    let mut out = vec![0u8; 1280 * 720];
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(50);
    let t = Instant::now();
    for _ in 0..n {
        shade_vertices(&mesh, Pose::IDENTITY.rotation, &light, &mut shade);
    }
    println!("shade {:.2} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        view.render(
            &rig,
            &mesh,
            &Pose::IDENTITY,
            &shade,
            &cams.cameras[0],
            &RenderSettings::default(),
            1,
            &mut out,
        );
    }
    println!(
        "render {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let mut s = RenderSettings::default();
    s.sensor.blur = 0.0;
    let t = Instant::now();
    for _ in 0..n {
        view.render(
            &rig,
            &mesh,
            &Pose::IDENTITY,
            &shade,
            &cams.cameras[0],
            &s,
            1,
            &mut out,
        );
    }
    println!(
        "render noblur {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    s.sensor.noise = 0.0;
    let t = Instant::now();
    for _ in 0..n {
        view.render(
            &rig,
            &mesh,
            &Pose::IDENTITY,
            &shade,
            &cams.cameras[0],
            &s,
            1,
            &mut out,
        );
    }
    println!(
        "render noblur nonoise {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let t = Instant::now();
    for _ in 0..n * if std::env::var("DEPTH").is_ok() {
        10
    } else {
        1
    } {
        view.render_depth(&rig, &mesh, &Pose::IDENTITY, &cams.cameras[0]);
    }
    println!(
        "depth only {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
#[allow(dead_code)]
fn x() {}
