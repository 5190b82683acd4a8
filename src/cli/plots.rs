//! `eval --plots`: the sparsification curves drawn with plotters into an RGB
//! buffer, written as PNG by the image crate.

use fdscs::eval::{Counts, DENSITIES, Sparsification};
use fdscs::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

const SIZE: (u32, u32) = (1200, 500);

fn font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid; were it not, text would be missing, not the plot.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Two panels, D1 and EPE against density: the pooled curve, the oracle's,
/// and each image's curve in a light colour.
pub fn sparsification_png(path: &Path, pooled: &Sparsification, images: &[(String, Sparsification)]) -> Result<()> {
    font();
    let (w, h) = SIZE;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(&mut rgb, pooled, images).map_err(|e| Error::ImageEncode { path: path.to_path_buf(), reason: e })?;
    fdscs::io::write_rgb_png(path, &rgb, w as usize, h as usize)
}

type Metric = fn(&Counts) -> f64;

fn draw(
    rgb: &mut [u8],
    pooled: &Sparsification,
    images: &[(String, Sparsification)],
) -> std::result::Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("drawing the plot: {e}");
    let root = BitMapBackend::with_buffer(rgb, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, 2));
    let metrics: [(&str, &str, Metric); 2] = [("D1 (%)", "D1", Counts::d1), ("EPE (px)", "EPE", Counts::epe)];
    for (panel, (axis, name, metric)) in panels.iter().zip(metrics) {
        let curve = |c: &[Counts]| -> Vec<(f64, f64)> {
            DENSITIES.iter().zip(c).map(|(d, c)| (100.0 * d, metric(c))).collect()
        };
        let top = images
            .iter()
            .flat_map(|(_, s)| s.by_confidence.iter())
            .chain(&pooled.by_confidence)
            .map(metric)
            .fold(0.0, f64::max)
            .max(1e-3)
            * 1.1;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{name} of the most confident pixels"), ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(50.0..100.0, 0.0..top)
            .map_err(|e| err(&e))?;
        chart.configure_mesh().x_desc("density (%)").y_desc(axis).draw().map_err(|e| err(&e))?;
        for (i, (_, s)) in images.iter().enumerate() {
            let series = chart.draw_series(LineSeries::new(curve(&s.by_confidence), RGBColor(170, 190, 230)));
            let series = series.map_err(|e| err(&e))?;
            if i == 0 {
                series
                    .label("each image")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RGBColor(170, 190, 230)));
            }
        }
        let lines = [("confidence (pooled)", &pooled.by_confidence, BLUE), ("oracle (pooled)", &pooled.oracle, BLACK)];
        for (label, counts, colour) in lines {
            chart
                .draw_series(LineSeries::new(curve(counts), colour.stroke_width(3)))
                .map_err(|e| err(&e))?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(3)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
