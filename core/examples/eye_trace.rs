//! One cascade run, stage by stage, on a render of a static expression: where each stage
//! takes the watched blend weights. Diagnoses a combination the tracker reads wrong (README,
//! "Open: a wide eye looking down"): whether the cascade leaves the truth when started there,
//! or fails to reach it from neutral.
//!
//! `cargo run --release -p ferncap-core --example eye_trace -- MODEL RIG TRUTH START [WATCH]`
//! - TRUTH: the rendered weights, `name=w,name=w` (identity pose, `studio` light);
//! - START: `neutral`, `truth` or weights as TRUTH; the second pass starts at stage `FROM`
//!   (environment, default 0);
//! - START `diff:WEIGHTS` instead compares the renders of TRUTH and WEIGHTS: pixels that
//!   differ, vertex distances, and per view a PNG (`eye-vN.png` in the current folder) of
//!   both renders and their difference;
//! - WATCH: the weights printed per stage (default: the right eye's wide, look-down, blink
//!   and squint).
use ferncap_core::regress::cascade::{self, Compiled, Scratch};
use ferncap_core::regress::model_file;
use ferncap_core::render::Lighting;
use ferncap_core::rig::Rig;
use ferncap_core::state::FaceState;
use ferncap_core::test_support::render_for_model;

fn parse(names: &[String], s: &str) -> Vec<f32> {
    let mut w = vec![0.0; names.len()];
    for kv in s.split(',').filter(|x| !x.is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .unwrap_or_else(|| panic!("{kv}: expected name=weight"));
        let i = names
            .iter()
            .position(|n| n == k)
            .unwrap_or_else(|| panic!("{k}: not a blendshape of the model"));
        w[i] = v
            .parse()
            .unwrap_or_else(|_| panic!("{kv}: the weight is not a number"));
    }
    w
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let model = model_file::load(std::path::Path::new(&a[1])).unwrap();
    let rig = Rig::load(&a[2]).unwrap();
    let names = model.blendshapes.clone();
    let truth = FaceState {
        weights: parse(&names, &a[3]),
        ..FaceState::neutral(names.len())
    };
    let cams = &model.cameras;
    let (w, h) = cams.view_size();
    let light = Lighting::load("studio").unwrap();
    let (frame, views) = render_for_model(&model, &rig, &truth, &light, 7);
    if let Some(other) = a[4].strip_prefix("diff:") {
        let other = FaceState {
            weights: parse(&names, other),
            ..FaceState::neutral(names.len())
        };
        let (f2, _) = render_for_model(&model, &rig, &other, &light, 7);
        let (mesh, mesh2) = (rig.deformed(&truth.weights), rig.deformed(&other.weights));
        // the bounding box of the differing pixels, per view, and crops of both renders as PNG
        let (vw, vh) = (w as usize, h as usize);
        for v in 0..cams.len() {
            let off = v * vw * vh;
            let (mut x0, mut y0, mut x1, mut y1) = (vw, vh, 0, 0);
            for y in 0..vh {
                for x in 0..vw {
                    let i = off + y * vw + x;
                    if (frame[i] as i32 - f2[i] as i32).abs() > 3 {
                        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                    }
                }
            }
            if x1 < x0 {
                continue;
            }
            let (x0, y0) = (x0.saturating_sub(20), y0.saturating_sub(20));
            let (x1, y1) = ((x1 + 20).min(vw - 1), (y1 + 20).min(vh - 1));
            println!("view {v}: box {x0},{y0} – {x1},{y1}");
            let (cw, ch) = (x1 - x0 + 1, y1 - y0 + 1);
            let mut img = image::GrayImage::new(cw as u32 * 3, ch as u32);
            for y in 0..ch {
                for x in 0..cw {
                    let i = off + (y0 + y) * vw + x0 + x;
                    let d = (128 + (frame[i] as i32 - f2[i] as i32) * 2).clamp(0, 255) as u8;
                    img.put_pixel(x as u32, y as u32, image::Luma([frame[i]]));
                    img.put_pixel((cw + x) as u32, y as u32, image::Luma([f2[i]]));
                    img.put_pixel((2 * cw + x) as u32, y as u32, image::Luma([d]));
                }
            }
            let img = image::imageops::resize(
                &img,
                img.width() * 3,
                img.height() * 3,
                image::imageops::FilterType::Nearest,
            );
            img.save(format!("eye-v{v}.png")).unwrap();
        }
        let d: Vec<i32> = frame
            .iter()
            .zip(&f2)
            .map(|(x, y)| (*x as i32 - *y as i32).abs())
            .collect();
        let n = d.iter().filter(|v| **v > 3).count();
        let sum: i64 = d.iter().map(|v| *v as i64).sum();
        let max = d.iter().max().unwrap();
        // vertex differences
        let mut vmax = 0f32;
        let mut vsum = 0f32;
        for (p, q) in mesh.positions.iter().zip(&mesh2.positions) {
            let dd = (*p - *q).length();
            vmax = vmax.max(dd);
            vsum += dd;
        }
        println!(
            "pixels > 3 DN: {n}; sum |d| {sum}; max {max}; vertices: max {vmax:.3} mm, mean {:.4} mm",
            vsum / mesh.positions.len() as f32
        );
        return;
    }
    let comp = Compiled::new(&model);
    let start = match a[4].as_str() {
        "neutral" => FaceState::neutral(names.len()),
        "truth" => truth.clone(),
        s => FaceState {
            weights: parse(&names, s),
            ..FaceState::neutral(names.len())
        },
    };
    let watch: Vec<usize> = a
        .get(5)
        .map(|s| s.as_str())
        .unwrap_or("eyeWide_R,eyeLookDown_R,eyeBlink_R,eyeSquint_R")
        .split(',')
        .map(|n| names.iter().position(|x| x == n).unwrap())
        .collect();
    let mut state = vec![0.0; FaceState::dim(names.len())];
    let mut scratch = Scratch::default();
    for pass in 0..2 {
        if pass == 0 {
            start.to_flat(&mut state);
        }
        let from: usize = std::env::var("FROM")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        for (k, (stage, cs)) in model.stages.iter().zip(&comp.stages).enumerate() {
            if pass == 1 && k < from {
                continue;
            }
            scratch.g.resize(stage.points * comp.cams, 0.0);
            cascade::appearance(
                stage,
                &model.cameras.cameras,
                comp.level,
                comp.intensity,
                &state,
                &views,
                &mut scratch.pos,
                &mut scratch.g,
            );
            cascade::apply_stage(stage, cs, &comp, &scratch.g, &mut state);
            cascade::normalize_quat(&mut state);
            let ws: Vec<String> = watch
                .iter()
                .map(|&i| format!("{}={:.3}", names[i], state[i]))
                .collect();
            let others: f32 = (0..names.len())
                .filter(|i| !watch.contains(i) && truth.weights[*i] == 0.0)
                .map(|i| state[i].abs())
                .sum();
            println!(
                "pass {pass} stage {k}: {} others {:.3}",
                ws.join(" "),
                others
            );
        }
    }
}
