//! Dev tool: fraction of non-negligible blendshape deltas at stage points.
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let model = ferncap_core::regress::model_file::load(std::path::Path::new(&a[1])).unwrap();
    let b = model.blendshapes.len();
    for (t, st) in model.stages.iter().enumerate() {
        let u = st.points;
        let mut nz = [0usize; 3];
        for j in 0..b {
            for p in 0..u {
                let d = (0..3)
                    .map(|ax| st.deltas[(j * 3 + ax) * u + p].abs())
                    .fold(0.0f32, f32::max);
                if d > 1e-4 {
                    nz[0] += 1;
                }
                if d > 1e-2 {
                    nz[1] += 1;
                }
                if d > 1e-1 {
                    nz[2] += 1;
                }
            }
        }
        let tot = (b * u) as f32;
        println!(
            "stage {t}: >1e-4 mm {:.2}, >0.01 mm {:.2}, >0.1 mm {:.2}",
            nz[0] as f32 / tot,
            nz[1] as f32 / tot,
            nz[2] as f32 / tot
        );
    }
}
