//! PNG plots of error per frame, like the paper's Figs. 5 and 8 (plotters).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// One curve: a label and values per frame.
pub struct Series<'a> {
    pub label: &'a str,
    pub values: Vec<f32>,
}

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

fn register_font() -> Result<(), String> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let path = FONT_PATHS.iter().find(|p| Path::new(p).exists()).ok_or(
            "no DejaVu Sans font found for plot labels: install fonts-dejavu-core (make deps)",
        )?;
        let bytes: &'static [u8] = Box::leak(
            std::fs::read(path)
                .map_err(|e| format!("{path}: {e}"))?
                .into_boxed_slice(),
        );
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{path}: not a usable font"))?;
        Ok(())
    })
    .clone()
}

/// Writes a line plot of `series` (mm per frame) to `path`.
pub fn error_per_frame(
    path: &Path,
    title: &str,
    series: &[Series<'_>],
) -> Result<(), Box<dyn std::error::Error>> {
    register_font()?;
    let frames = series
        .iter()
        .map(|s| s.values.len())
        .max()
        .unwrap_or(1)
        .max(2);
    let ymax = series
        .iter()
        .flat_map(|s| s.values.iter())
        .copied()
        .fold(0.5f32, f32::max)
        * 1.05;
    let (w, h) = (1200u32, 600u32);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0usize..frames, 0f32..ymax)?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc("mean vertex error (mm)")
            .label_style(("sans-serif", 15))
            .draw()?;
        let colors = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
        for (i, s) in series.iter().enumerate() {
            let color = if s.label == "rest pose" {
                RGBColor(150, 150, 150)
            } else {
                colors[i % colors.len()]
            };
            chart
                .draw_series(LineSeries::new(
                    s.values.iter().enumerate().map(|(k, v)| (k, *v)),
                    color.stroke_width(2),
                ))?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .draw()?;
        root.present()?;
    }
    image::save_buffer(path, &rgb, w, h, image::ColorType::Rgb8)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

/// Small multiples of true (grey) against estimated (red) weight over time, one panel per
/// blendshape, to `path`.
pub fn weights_over_time(
    path: &Path,
    title: &str,
    frames: &ferncap_core::eval::WeightFrames,
) -> Result<(), Box<dyn std::error::Error>> {
    register_font()?;
    let b = frames.names.len().max(1);
    let n = frames.frames().max(2);
    let cols = 6usize;
    let rows = b.div_ceil(cols);
    let (pw, ph) = (300u32, 150u32);
    let (w, h) = (pw * cols as u32, ph * rows as u32 + 40);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 22))?;
        let panels = root.split_evenly((rows, cols));
        for (j, area) in panels.iter().enumerate().take(frames.names.len()) {
            let (t, e) = frames.series(j);
            let mut chart = ChartBuilder::on(area)
                .caption(&frames.names[j], ("sans-serif", 14))
                .margin(4)
                .x_label_area_size(14)
                .y_label_area_size(26)
                .build_cartesian_2d(0usize..n, -0.05f32..1.05f32)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .disable_y_mesh()
                .x_labels(3)
                .y_labels(3)
                .label_style(("sans-serif", 10))
                .draw()?;
            chart.draw_series(LineSeries::new(
                t.iter().enumerate().map(|(k, v)| (k, *v)),
                RGBColor(150, 150, 150).stroke_width(2),
            ))?;
            chart.draw_series(LineSeries::new(
                e.iter().enumerate().map(|(k, v)| (k, *v)),
                RED.stroke_width(1),
            ))?;
        }
        root.present()?;
    }
    image::save_buffer(path, &rgb, w, h, image::ColorType::Rgb8)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}
