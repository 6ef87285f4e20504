//! Figures as PNG and SVG (plotters): learning curves of a training run (like the paper's
//! Fig. 2d-f). Text is drawn with a bundled font, so no system font libraries are needed.

use crate::error::{Result, invalid};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

static FONT: Once = Once::new();

/// Registers the bundled DejaVu Sans as plotters' `sans-serif`.
pub fn register_font() {
    FONT.call_once(|| {
        // The bytes are a valid TrueType font compiled into the binary; failing here would be
        // a build defect, and plotters then falls back to drawing no text.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../assets/fonts/DejaVuSans.ttf"),
        );
    });
}

/// One panel: a named series against the iteration.
pub struct Panel<'a> {
    /// Axis label.
    pub label: &'a str,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xlabel: &str,
    panels: &[Panel],
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, p) in areas.iter().zip(panels) {
        let (x0, x1) = range(p.points.iter().map(|q| q.0));
        let (y0, y1) = range(p.points.iter().map(|q| q.1));
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart.configure_mesh().x_desc(xlabel).y_desc(p.label).label_style(("sans-serif", 13)).draw().map_err(err)?;
        chart.draw_series(LineSeries::new(p.points.iter().copied(), BLUE.stroke_width(2))).map_err(err)?;
    }
    root.present().map_err(err)
}

/// Draws stacked panels sharing the x axis into `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn curves(stem: &Path, title: &str, xlabel: &str, panels: &[Panel]) -> Result<Vec<PathBuf>> {
    if panels.is_empty() {
        return Err(invalid("plot", "no series", "nothing to draw"));
    }
    register_font();
    let (w, h) = (900u32, 260 * panels.len() as u32 + 40);
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let fail = |p: &Path, e: String| invalid("plot", p.display(), e);
    draw(BitMapBackend::new(&png, (w, h)).into_drawing_area(), title, xlabel, panels).map_err(|e| fail(&png, e))?;
    draw(SVGBackend::new(&svg, (w, h)).into_drawing_area(), title, xlabel, panels).map_err(|e| fail(&svg, e))?;
    Ok(vec![png, svg])
}
