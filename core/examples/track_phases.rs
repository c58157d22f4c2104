//! Tracking phase timings (dev tool). Args: model.ferns
use ferncap_core::imgproc::Views;
use ferncap_core::regress::{model_file, runtime::FastModel};
use std::sync::Arc;
use std::time::Instant;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let model = Arc::new(model_file::load(std::path::Path::new(&a[1])).unwrap());
    let (w, h) = model.cameras.view_size();
    let c = model.views();
    let frame: Vec<u8> = (0..(w * h) as usize * c)
        .map(|i| ((i * 7919) % 251) as u8)
        .collect();
    let mut views = Views::default();
    let mut scratch = ferncap_core::imgproc::PyramidScratch::default();
    let n = 200;
    let t = Instant::now();
    for _ in 0..n {
        views.downsample_from(
            &frame,
            w as usize,
            h as usize,
            c,
            model.settings.sampling(),
            &mut scratch,
        );
    }
    println!(
        "pyramid {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    // the pyramid's two parts, one view on one thread
    let (vw, vh) = (w as usize, h as usize);
    let radius = model.settings.sampling().smoothing;
    let mut half = vec![0u8; (vw / 2) * (vh / 2)];
    let mut tmp = half.clone();
    let t = Instant::now();
    for _ in 0..n {
        ferncap_core::imgproc::half(&frame[..vw * vh], vw, vh, &mut half);
        std::hint::black_box(&half);
    }
    let th = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        ferncap_core::imgproc::binomial_smooth(&mut half, &mut tmp, vw / 2, vh / 2, radius);
        std::hint::black_box(&half);
    }
    let ts = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    let norm = model.settings.sampling().local_norm.max(4) as usize;
    let (mut normed, mut sums) = (half.clone(), ferncap_core::imgproc::NormScratch::default());
    let t = Instant::now();
    for _ in 0..n {
        ferncap_core::imgproc::local_normalise(&half, &mut normed, vw / 2, vh / 2, norm, &mut sums);
        std::hint::black_box(&normed);
    }
    let tn = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    println!(
        "one view, one thread: 2×2 half {th:.3} ms, smoothing (radius {radius}) at half size {ts:.3} ms, local normalisation (radius {norm}) {tn:.3} ms"
    );
    let fast = FastModel::new(&model);
    println!("points per stage {:?}", fast.points_per_stage());
    let mut states: Vec<Vec<f32>> = (0..10)
        .map(|i| {
            let mut s = vec![0f32; model.dim()];
            s[..model.blendshapes.len()]
                .copy_from_slice(&model.expressions[i % model.expressions.len()]);
            let b = model.blendshapes.len();
            s[b + 3] = 1.0;
            s
        })
        .collect();
    let mut work = fast.work_for(10);
    let t = Instant::now();
    for _ in 0..n {
        let mut st = states.clone();
        fast.run_batch(&views, &mut st, &mut work);
        std::hint::black_box(&st);
    }
    println!(
        "batch of 10, one thread {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let mut tr = ferncap_core::track::Tracker::new(model.clone(), Default::default()).unwrap();
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(tr.track_views(&views));
    }
    println!(
        "track_views {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    println!(
        "2 batches of 10 on 2 threads {:.3} ms",
        par2(&fast, &views, &states)
    );
    let _ = &mut states;
}
#[allow(dead_code)]
fn par2(fast: &FastModel, views: &Views, states: &[Vec<f32>]) -> f64 {
    use rayon::prelude::*;
    let mut works: Vec<_> = (0..2).map(|_| fast.work_for(10)).collect();
    let n = 200;
    let t = Instant::now();
    for _ in 0..n {
        let mut st: Vec<Vec<f32>> = states.iter().chain(states.iter()).cloned().collect();
        st.par_chunks_mut(10)
            .zip(works.par_iter_mut())
            .for_each(|(b, w)| fast.run_batch(views, b, w));
        std::hint::black_box(&st);
    }
    t.elapsed().as_secs_f64() * 1e3 / n as f64
}
