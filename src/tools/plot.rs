//! Figures as PNG and SVG (plotters): learning curves (the paper's Fig. 2d-f), sweep curves
//! (Fig. 5c, f), swimmer snapshots and GIFs, trajectories over a field (Figs. 3-5). Text is drawn with a bundled font, so no system font libraries are needed.

use crate::error::{Error, Result, invalid};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

static FONT: Once = Once::new();

/// Draws one picture into `<stem>.png` and `<stem>.svg` and yields both paths. `$draw` is a
/// closure taking a drawing area and returning `Result<(), String>`; a macro, because the two
/// backends are different types and the closure is instantiated once for each.
macro_rules! png_and_svg {
    ($stem:expr, $size:expr, $draw:expr) => {{
        let png = with_suffix(&$stem, "png");
        let svg = with_suffix(&$stem, "svg");
        ($draw)(BitMapBackend::new(&png, $size).into_drawing_area()).map_err(|e| drawing(&png, e))?;
        ($draw)(SVGBackend::new(&svg, $size).into_drawing_area()).map_err(|e| drawing(&svg, e))?;
        vec![png, svg]
    }};
}

/// `<stem>.<ext>`: the extension appended to the stem's name, so that a stem with a dot in it
/// keeps it (`chain-0.3-stroke` gives `chain-0.3-stroke.png`, not `chain-0.png`); a stem that
/// already ends in `.png` or `.svg` has that replaced.
pub fn with_suffix(stem: &Path, ext: &str) -> PathBuf {
    match stem.extension().and_then(|e| e.to_str()) {
        Some("png" | "svg") => stem.with_extension(ext),
        _ => {
            let mut name = stem.as_os_str().to_owned();
            name.push(".");
            name.push(ext);
            PathBuf::from(name)
        }
    }
}

/// A figure that could not be drawn or written (plotters reports both the same way).
fn drawing(path: &Path, message: String) -> Error {
    Error::Io { path: path.display().to_string(), message: format!("drawing the figure: {message}") }
}

/// Registers the bundled DejaVu Sans as plotters' `sans-serif`.
pub fn register_font() {
    FONT.call_once(|| {
        // The bytes are a valid TrueType font compiled into the binary; failing here would be
        // a build defect, and plotters then falls back to drawing no text.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/fonts/DejaVuSans.ttf"),
        );
    });
}

/// One panel: a named series against the iteration.
pub struct Panel<'a> {
    /// Axis label.
    pub label: &'a str,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// A fixed y range (e.g. 0..1 for a success rate); the data's range when `None`.
    pub y_range: Option<(f64, f64)>,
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
        let (y0, y1) = p.y_range.unwrap_or_else(|| range(p.points.iter().map(|q| q.1)));
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(p.label)
            .x_label_formatter(&|x| if x1 - x0 > 20.0 { format!("{x:.0}") } else { format!("{x:.2}") })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        chart.draw_series(LineSeries::new(p.points.iter().copied(), BLUE.stroke_width(2))).map_err(err)?;
        // A few points (a parameter sweep): mark each.
        if p.points.len() <= 30 {
            chart.draw_series(p.points.iter().map(|&q| Circle::new(q, 4, BLUE.filled()))).map_err(err)?;
        }
    }
    root.present().map_err(err)
}

/// Draws stacked panels sharing the x axis into `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn curves(stem: &Path, title: &str, xlabel: &str, panels: &[Panel]) -> Result<Vec<PathBuf>> {
    if panels.is_empty() {
        return Err(invalid("plot", "no series", "nothing to draw"));
    }
    register_font();
    let size = (900u32, 260 * panels.len() as u32 + 40);
    Ok(png_and_svg!(stem, size, |root| draw(root, title, xlabel, panels)))
}

/// Several named series of `(x, y)` points in one panel, with a legend, into `<stem>.png` and
/// `<stem>.svg` (a quantity against a parameter for several policies); returns both paths.
pub fn series(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    lines: &[(String, Vec<(f64, f64)>)],
) -> Result<Vec<PathBuf>> {
    if lines.iter().all(|l| l.1.is_empty()) {
        return Err(invalid("plot", "no points", "nothing to draw"));
    }
    register_font();
    Ok(png_and_svg!(stem, (900u32, 520u32), |root| draw_series(root, title, xlabel, ylabel, lines)))
}

fn draw_series<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    lines: &[(String, Vec<(f64, f64)>)],
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
    let (x0, x1) = range(lines.iter().flat_map(|l| l.1.iter().map(|q| q.0)));
    let (y0, y1) = range(lines.iter().flat_map(|l| l.1.iter().map(|q| q.1)).chain([0.0]));
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart.configure_mesh().x_desc(xlabel).y_desc(ylabel).label_style(("sans-serif", 14)).draw().map_err(err)?;
    for (k, (name, points)) in lines.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(points.iter().copied(), color.stroke_width(2)))
            .map_err(err)?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(points.iter().map(|&q| Circle::new(q, 4, color.filled()))).map_err(err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// One picture of a swimmer: its body (vertex polyline) and optional flow arrows.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Vertices.
    pub vertices: Vec<[f64; 2]>,
    /// The body as polylines through the vertices (`Swimmer::outline`: the chain one, the
    /// ring one that closes, the star one per arm from the hub).
    pub outline: Vec<Vec<usize>>,
    /// The vertex drawn as the front (the chain's front tip, the star's arm 0 tip).
    pub front: Option<usize>,
    /// Flow arrows: `(point, velocity)`.
    pub arrows: Vec<([f64; 2], [f64; 2])>,
    /// Horizontal walls the body swims between, drawn as lines across the plot (`y` values).
    pub walls: Vec<f64>,
    /// Curved walls as polylines (a channel's plate with its bump), drawn where in view.
    pub surfaces: Vec<Vec<(f64, f64)>>,
}

fn frame_bounds(frames: &[Frame], pad: f64) -> ((f64, f64), (f64, f64)) {
    let pts = frames.iter().flat_map(|f| f.vertices.iter().chain(f.arrows.iter().map(|a| &a.0)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    // The walls in view, and the curved ones above or below the body.
    for &y in frames.iter().flat_map(|f| f.walls.iter()) {
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let (bx0, bx1) = (x0, x1);
    for &(x, y) in frames.iter().flat_map(|f| f.surfaces.iter().flatten()) {
        if x >= bx0 && x <= bx1 {
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    // Equal scales on both axes.
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let half = 0.5 * (x1 - x0).max(y1 - y0) + pad;
    ((cx - half * 1.5, cx + half * 1.5), (cy - half, cy + half))
}

fn draw_frames<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    frames: &[Frame],
    bounds: ((f64, f64), (f64, f64)),
    arrow_scale: f64,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let ((x0, x1), (y0, y1)) = bounds;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart.configure_mesh().x_desc("x / L").y_desc("y / L").label_style(("sans-serif", 12)).draw().map_err(err)?;
    let n = frames.len().max(1);
    for (k, f) in frames.iter().enumerate() {
        // Older snapshots lighter.
        let shade = 0.25 + 0.75 * (k + 1) as f64 / n as f64;
        let colour = RGBColor((40.0 * shade) as u8, (90.0 * shade) as u8, (220.0 * shade) as u8).mix(shade);
        let pts: Vec<(f64, f64)> = f.vertices.iter().map(|p| (p[0], p[1])).collect();
        for line in &f.outline {
            let path = line.iter().filter_map(|&v| pts.get(v).copied());
            chart.draw_series(LineSeries::new(path, colour.stroke_width(3))).map_err(err)?;
        }
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 2, colour.filled()))).map_err(err)?;
        if let Some(&(x, y)) = f.front.and_then(|v| pts.get(v)) {
            chart.draw_series([Circle::new((x, y), 5, RED.filled())]).map_err(err)?;
        }
        for &(p, u) in &f.arrows {
            let q = (p[0] + arrow_scale * u[0], p[1] + arrow_scale * u[1]);
            chart.draw_series(LineSeries::new([(p[0], p[1]), q], BLACK.mix(0.6))).map_err(err)?;
            chart.draw_series([Circle::new(q, 1, BLACK.mix(0.6).filled())]).map_err(err)?;
        }
        for &y in &f.walls {
            chart.draw_series(LineSeries::new([(x0, y), (x1, y)], SOLID_EDGE.stroke_width(3))).map_err(err)?;
        }
        for curve in &f.surfaces {
            let seen = curve.iter().copied().filter(|&(x, y)| x >= x0 && x <= x1 && y >= y0 && y <= y1);
            chart.draw_series(LineSeries::new(seen, SOLID_EDGE.stroke_width(3))).map_err(err)?;
        }
    }
    Ok(())
}

/// Overlaid snapshots (lighter = earlier) with the flow of the last one as arrows, to
/// `<stem>.png` and `<stem>.svg`.
pub fn snapshots(stem: &Path, title: &str, frames: &[Frame]) -> Result<Vec<PathBuf>> {
    register_font();
    let bounds = frame_bounds(frames, 0.15);
    let scale = arrow_scale(frames, bounds);
    Ok(png_and_svg!(stem, (900, 640), |root: DrawingArea<_, _>| {
        draw_frames(&root, title, frames, bounds, scale)?;
        root.present().map_err(|e| e.to_string())
    }))
}

fn arrow_scale(frames: &[Frame], bounds: ((f64, f64), (f64, f64))) -> f64 {
    let max = frames.iter().flat_map(|f| f.arrows.iter()).map(|a| a.1[0].hypot(a.1[1])).fold(0.0, f64::max);
    let span = bounds.1.1 - bounds.1.0;
    if max > 0.0 { 0.06 * span / max } else { 0.0 }
}

/// An animated GIF, one frame per snapshot (all in the same axes).
pub fn gif(path: &Path, title: &str, frames: &[Frame], delay_ms: u32) -> Result<()> {
    let groups: Vec<&[Frame]> = frames.iter().map(std::slice::from_ref).collect();
    gif_of_groups(path, title, &groups, delay_ms)
}

/// An animated GIF, one image per group of bodies (several swimmers at one time), all in the
/// same axes.
pub fn gif_of_groups(path: &Path, title: &str, groups: &[&[Frame]], delay_ms: u32) -> Result<()> {
    register_font();
    let every: Vec<Frame> = groups.iter().flat_map(|g| g.iter()).cloned().collect();
    let bounds = frame_bounds(&every, 0.15);
    let scale = arrow_scale(&every, bounds);
    let root =
        BitMapBackend::gif(path, (600, 420), delay_ms).map_err(|e| drawing(path, e.to_string()))?.into_drawing_area();
    for g in groups {
        draw_frames(&root, title, g, bounds, scale).map_err(|e| drawing(path, e))?;
        root.present().map_err(|e| drawing(path, e.to_string()))?;
    }
    Ok(())
}

/// What the heatmap under the trajectories shows. A function's NaN marks a point inside a solid
/// (a wall): that cell is painted [`SOLID_FILL`] and left out of the colour range.
pub enum Background<'a> {
    /// `log10` of a positive field (the concentration), white (low) to orange (high).
    LogPositive(&'a dyn Fn(f64, f64) -> f64),
    /// A signed field (the vorticity), blue (negative) through white to red (positive),
    /// symmetric about zero.
    Signed(&'a dyn Fn(f64, f64) -> f64),
}

/// Fill of the solids (walls) of a [`FieldFigure`] (and of its heatmap cells inside them).
pub const SOLID_FILL: RGBColor = RGBColor(150, 150, 150);
/// Outline of the solids.
pub const SOLID_EDGE: RGBColor = RGBColor(60, 60, 60);

/// A figure of trajectories over a field (Figs. 3-5 of the paper).
pub struct FieldFigure<'a> {
    /// Caption.
    pub title: &'a str,
    /// Heatmap.
    pub background: Background<'a>,
    /// One path per swimmer, each in its own colour with its start as a black dot.
    pub paths: &'a [Vec<(f64, f64)>],
    /// `marks[0]` (the target) as a red circle of `radius`, others (disturbing sources) black.
    pub marks: &'a [[f64; 2]],
    /// Capture radius drawn around the marks.
    pub radius: f64,
    /// Paths of moving sources, drawn dashed in black.
    pub source_paths: &'a [Vec<(f64, f64)>],
    /// Solids (walls) as closed polygons, filled [`SOLID_FILL`] with a [`SOLID_EDGE`] outline
    /// over the heatmap and under the paths. Nothing is clipped: keep them inside the
    /// [`field_view`] (a band below a wall spans the view's bounds).
    pub solids: &'a [Vec<(f64, f64)>],
    /// A region `((x0, x1), (y0, y1))` shown whole besides the paths and marks (a channel).
    pub extent: Option<((f64, f64), (f64, f64))>,
}

/// Where and how large a [`FieldFigure`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldView {
    /// Plotted x range.
    pub x: (f64, f64),
    /// Plotted y range.
    pub y: (f64, f64),
    /// Picture size in pixels (width, height).
    pub size: (u32, u32),
    /// Heatmap cells along x and y.
    pub cells: (usize, usize),
}

// The figure's layout in pixels: the caption band, the chart's margin on every side, and the
// label areas below (x) and left of (y) the plotting area. Fixed, so the plotting area's size
// is known before drawing and the axis scales can be made equal.
const CAPTION: u32 = 30;
const MARGIN: u32 = 10;
const X_LABELS: u32 = 30;
const Y_LABELS: u32 = 40;
/// Heatmap cells in all (120 x 120 on a square figure).
const CELLS: f64 = 14_400.0;

/// The bounds, picture size and heatmap cells of `fig`: the paths, marks (with their circles)
/// and `extent`, padded (without an extent by 10% of the larger span + 0.5, as the figures
/// always were; with one, by 2% + 0.25, so a channel fills the picture), in a picture of the
/// bounds' aspect ratio (800 x 800 when it is near 1; at most 1400 wide or high, at least 350)
/// whose plotting area has equal x and y scales (the shorter span widened to match it).
pub fn field_view(fig: &FieldFigure) -> Result<FieldView> {
    let r = fig.radius.max(0.0);
    let marks = fig.marks.iter().flat_map(|m| [(m[0] - r, m[1] - r), (m[0] + r, m[1] + r)]);
    let extent = fig.extent.iter().flat_map(|&((a, b), (c, d))| [(a, c), (b, d)]);
    let pts = fig.paths.iter().chain(fig.source_paths).flatten().copied().chain(marks).chain(extent);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return Err(invalid("plot", fig.title, "nothing to draw"));
    }
    let span = (x1 - x0).max(y1 - y0);
    let pad = if fig.extent.is_some() { 0.02 * span + 0.25 } else { 0.1 * span + 0.5 };
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    let ratio = (y1 - y0) / (x1 - x0);
    let (w_min, w_max) = (350 - 2 * MARGIN - Y_LABELS, 1400 - 2 * MARGIN - Y_LABELS);
    let (h_min, h_max) = (350 - CAPTION - 2 * MARGIN - X_LABELS, 1400 - CAPTION - 2 * MARGIN - X_LABELS);
    let (pw, ph) = if (0.8..=1.25).contains(&ratio) {
        (800 - 2 * MARGIN - Y_LABELS, 800 - CAPTION - 2 * MARGIN - X_LABELS)
    } else {
        // The square figure's plotting area, reshaped to the ratio; each side within its
        // limits, the other following it where it had to stop.
        let area = f64::from((800 - 2 * MARGIN - Y_LABELS) * (800 - CAPTION - 2 * MARGIN - X_LABELS));
        let w = (area / ratio).sqrt().clamp(f64::from(w_min), f64::from(w_max));
        let h = (w * ratio).clamp(f64::from(h_min), f64::from(h_max));
        let w = (h / ratio).clamp(f64::from(w_min), f64::from(w_max));
        (w.round() as u32, h.round() as u32)
    };
    // Equal scales: widen the span drawn at the larger scale.
    let (sx, sy) = (f64::from(pw) / (x1 - x0), f64::from(ph) / (y1 - y0));
    let (x0, x1, y0, y1) = if sx > sy {
        let (c, half) = (0.5 * (x0 + x1), 0.5 * f64::from(pw) / sy);
        (c - half, c + half, y0, y1)
    } else {
        let (c, half) = (0.5 * (y0 + y1), 0.5 * f64::from(ph) / sx);
        (x0, x1, c - half, c + half)
    };
    // Square cells: as many along each side as its share of the plotting area.
    let nx = (CELLS * f64::from(pw) / f64::from(ph)).sqrt().round().max(1.0);
    let ny = (CELLS / nx).round().max(1.0);
    Ok(FieldView {
        x: (x0, x1),
        y: (y0, y1),
        size: (pw + 2 * MARGIN + Y_LABELS, ph + CAPTION + 2 * MARGIN + X_LABELS),
        cells: (nx as usize, ny as usize),
    })
}

/// Draws a [`FieldFigure`] in its [`field_view`]; writes `<stem>.png` and `<stem>.svg`.
pub fn field_trajectories(stem: &Path, fig: &FieldFigure) -> Result<Vec<PathBuf>> {
    register_font();
    let view = field_view(fig)?;
    let ((x0, x1), (y0, y1), (nx, ny)) = (view.x, view.y, view.cells);
    let (dx, dy) = ((x1 - x0) / nx as f64, (y1 - y0) / ny as f64);
    let value = |i: usize, j: usize| {
        let (x, y) = (x0 + (i as f64 + 0.5) * dx, y0 + (j as f64 + 0.5) * dy);
        match fig.background {
            Background::LogPositive(f) => {
                // NaN (a solid) stays NaN: `max` would turn it into the floor value.
                let c = f(x, y);
                if c.is_nan() { c } else { c.max(1e-12).log10() }
            }
            Background::Signed(f) => f(x, y),
        }
    };
    let grid: Vec<f64> = (0..nx * ny).map(|k| value(k % nx, k / nx)).collect();
    let (lo, hi) = grid
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    // Colours: a [0, 1] ramp for log fields, [-1, 1] about zero for signed ones.
    let colours: Vec<RGBColor> = match fig.background {
        Background::LogPositive(_) => {
            let span = (hi - lo).max(1e-12);
            grid.iter()
                .map(|&g| {
                    let v = ((g - lo) / span).clamp(0.0, 1.0);
                    if g.is_nan() {
                        SOLID_FILL
                    } else {
                        RGBColor(255, (255.0 - 120.0 * v) as u8, (255.0 - 230.0 * v) as u8)
                    }
                })
                .collect()
        }
        Background::Signed(_) => {
            let m = lo.abs().max(hi.abs()).max(1e-300);
            grid.iter()
                .map(|&g| {
                    let v = (g / m).clamp(-1.0, 1.0);
                    let fade = (255.0 * (1.0 - 0.6 * v.abs())) as u8;
                    if g.is_nan() {
                        SOLID_FILL
                    } else if v >= 0.0 {
                        RGBColor(255, fade, fade)
                    } else {
                        RGBColor(fade, fade, 255)
                    }
                })
                .collect()
        }
    };
    fn render<DB: DrawingBackend>(
        root: DrawingArea<DB, plotters::coord::Shift>,
        fig: &FieldFigure,
        view: &FieldView,
        colours: &[RGBColor],
    ) -> std::result::Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let ((x0, x1), (y0, y1), (nx, ny)) = (view.x, view.y, view.cells);
        root.fill(&WHITE).map_err(err)?;
        // The caption in a band of fixed height (see `CAPTION`).
        let (top, area) = root.split_vertically(CAPTION);
        top.titled(fig.title, ("sans-serif", 16)).map_err(err)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN)
            .x_label_area_size(X_LABELS)
            .y_label_area_size(Y_LABELS)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x")
            .y_desc("y")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        let (dx, dy) = ((x1 - x0) / nx as f64, (y1 - y0) / ny as f64);
        chart
            .draw_series((0..nx * ny).map(|k| {
                let (a, b) = (x0 + (k % nx) as f64 * dx, y0 + (k / nx) as f64 * dy);
                Rectangle::new([(a, b), (a + dx, b + dy)], colours[k].filled())
            }))
            .map_err(err)?;
        for s in fig.solids.iter().filter(|s| s.len() >= 3) {
            chart.draw_series([Polygon::new(s.clone(), SOLID_FILL.filled())]).map_err(err)?;
            let closed = s.iter().chain(s.first()).copied();
            chart.draw_series(LineSeries::new(closed, SOLID_EDGE.stroke_width(2))).map_err(err)?;
        }
        for p in fig.source_paths {
            chart.draw_series(DashedLineSeries::new(p.iter().copied(), 6, 4, BLACK.stroke_width(1))).map_err(err)?;
        }
        for (k, p) in fig.paths.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            chart.draw_series(LineSeries::new(p.iter().copied(), colour.stroke_width(1))).map_err(err)?;
            if let Some(&s) = p.first() {
                chart.draw_series([Circle::new(s, 3, BLACK.filled())]).map_err(err)?;
            }
            if let Some(&e) = p.last() {
                chart.draw_series([Circle::new(e, 2, colour.filled())]).map_err(err)?;
            }
        }
        for (k, m) in fig.marks.iter().enumerate() {
            let colour = if k == 0 { RED } else { BLACK };
            let ring: Vec<(f64, f64)> = (0..=40)
                .map(|a| {
                    let t = std::f64::consts::TAU * a as f64 / 40.0;
                    (m[0] + fig.radius * t.cos(), m[1] + fig.radius * t.sin())
                })
                .collect();
            chart.draw_series(LineSeries::new(ring, colour.stroke_width(2))).map_err(err)?;
            chart.draw_series([Cross::new((m[0], m[1]), 5, colour.stroke_width(2))]).map_err(err)?;
        }
        root.present().map_err(err)
    }
    Ok(png_and_svg!(stem, view.size, |root| render(root, fig, &view, &colours)))
}

#[cfg(test)]
mod tests {
    use super::with_suffix;
    use std::path::{Path, PathBuf};

    #[test]
    fn a_stem_keeps_its_dots() {
        assert_eq!(with_suffix(Path::new("d/chain-0.3-stroke"), "png"), PathBuf::from("d/chain-0.3-stroke.png"));
        assert_eq!(with_suffix(Path::new("d/fig"), "svg"), PathBuf::from("d/fig.svg"));
        assert_eq!(with_suffix(Path::new("d/fig.png"), "svg"), PathBuf::from("d/fig.svg"));
    }
}
