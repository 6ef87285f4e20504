//! The graded Cartesian grid (axes of faces and centres) and the cut cells: the open fractions
//! of the faces and cells that the plate leaves in a layer of its span.

use super::geometry::ChannelGeometry;
use super::settings::ChannelSettings;
use crate::error::{Result, invalid};

/// One axis of the tensor grid: the cell faces in increasing order and the cells' centres.
#[derive(Debug, Clone)]
pub(super) struct Axis {
    /// Cell `i` spans `[faces[i], faces[i + 1]]`.
    pub(super) faces: Vec<f64>,
    /// Midpoints of the cells.
    pub(super) centers: Vec<f64>,
}

impl Axis {
    fn new(faces: Vec<f64>) -> Self {
        let centers = faces.windows(2).map(|f| 0.5 * (f[0] + f[1])).collect();
        Self { faces, centers }
    }

    pub(super) fn len(&self) -> usize {
        self.centers.len()
    }

    pub(super) fn width(&self, i: usize) -> f64 {
        self.faces[i + 1] - self.faces[i]
    }

    pub(super) fn find_face(&self, v: f64) -> Option<usize> {
        self.faces.iter().position(|f| (f - v).abs() <= 1e-12 * (1.0 + v.abs()))
    }
}

/// Faces after `from` up to `to`, sizes growing from `h` by `growth`.
fn stretch(from: f64, to: f64, h: f64, growth: f64, key: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    let (mut pos, mut h) = (from, h);
    if to <= from + 1e-12 {
        return Ok(out);
    }
    loop {
        h *= growth;
        if to - pos <= 1.5 * h {
            out.push(to);
            return Ok(out);
        }
        pos += h;
        out.push(pos);
        if out.len() > 1_000_000 {
            return Err(invalid(key, h, "the far-field grid would need more than 1e6 cells along one axis"));
        }
    }
}

/// Faces through the increasing `points` with `spacing[s]` in `[points[s], points[s + 1]]`,
/// stretched out to `lo` (when given) and `hi`.
fn build_faces(points: &[f64], spacing: &[(f64, &str)], lo: Option<f64>, hi: f64, growth: f64) -> Result<Vec<f64>> {
    let mut f = vec![points[0]];
    for s in 0..points.len() - 1 {
        let (a, b) = (points[s], points[s + 1]);
        if b - a <= 1e-12 {
            continue;
        }
        let (h, key) = spacing[s];
        let n = ((b - a) / h - 1e-9).ceil().max(1.0);
        if n > 1e6 {
            return Err(invalid(key, h, "needs more than 1e6 cells along one axis"));
        }
        let n = n as usize;
        for m in 1..n {
            f.push(a + (b - a) * m as f64 / n as f64);
        }
        f.push(b);
    }
    let last = f[f.len() - 1] - f[f.len() - 2];
    f.extend(stretch(*f.last().unwrap(), hi, last, growth, "channel.grid.growth")?);
    if let Some(lo) = lo {
        let first = f[1] - f[0];
        let low = stretch(-f[0], -lo, first, growth, "channel.grid.growth")?;
        let mut all: Vec<f64> = low.iter().rev().map(|v| -v).collect();
        all.extend(f);
        f = all;
    }
    Ok(f)
}

/// The `x`, `y` and `z` axes of the channel's grid: the fine spacings around the bump, the gap
/// and the plate, then geometric growth out to the box.
pub(super) fn build_axes(settings: &ChannelSettings) -> Result<(Axis, Axis, Axis)> {
    let g = &settings.geometry;
    let gs = &settings.grid;
    let (xl, m) = (g.half_length, gs.fine_margin);
    let h = (gs.spacing, "channel.grid.spacing");
    let hg = (gs.gap_spacing, "channel.grid.gap_spacing");
    let ht = (gs.tip_spacing, "channel.grid.tip_spacing");
    let xg = (g.bump_half_width + m).min(xl);
    let xt = 0.3 * g.bump_half_width;
    let x = build_faces(
        &[-xl - m, -xl, -xg, -xt, xt, xg, xl, xl + m],
        &[h, h, hg, ht, hg, h, h],
        Some(-xl - gs.box_margin),
        xl + gs.box_margin,
        gs.growth,
    )?;
    let (hh, top) = (g.height, g.top());
    let yt = g.gap + 0.3 * (hh - g.gap);
    let y = if g.floor {
        build_faces(&[0.0, yt, hh, top, top + m], &[ht, hg, hg, h], None, top + gs.box_margin, gs.growth)?
    } else {
        build_faces(
            &[-m, 0.0, yt, hh, top, top + m],
            &[h, ht, hg, hg, h],
            Some(-gs.box_margin),
            top + gs.box_margin,
            gs.growth,
        )?
    };
    let zp = g.half_width;
    let z = build_faces(&[0.0, zp, zp + m], &[h, h], None, zp + gs.box_margin, gs.growth)?;
    Ok((Axis::new(x), Axis::new(y), Axis::new(z)))
}

/// Open fractions of the faces and cells in a layer inside the plate's span.
pub(super) struct Cut2d {
    ny: usize,
    /// Fluid fraction of cell `(i, j)`, `i * ny + j`.
    pub(super) frac: Vec<f64>,
    /// Open fraction of the `x`-face `f` (between cells `f - 1` and `f`) in row `j`, `f * ny + j`.
    pub(super) apx: Vec<f64>,
    /// Open fraction of the `y`-face `f` in column `i`, `i * (ny + 1) + f`.
    pub(super) apy: Vec<f64>,
}

impl Cut2d {
    pub(super) fn new(g: &ChannelGeometry, xa: &Axis, ya: &Axis) -> Self {
        let (nx, ny) = (xa.len(), ya.len());
        let mut frac = vec![1.0; nx * ny];
        let mut apx = vec![1.0; (nx + 1) * ny];
        let mut apy = vec![1.0; nx * (ny + 1)];
        for i in 0..nx {
            let (x0, x1) = (xa.faces[i], xa.faces[i + 1]);
            for j in 0..ny {
                let (y0, y1) = (ya.faces[j], ya.faces[j + 1]);
                frac[i * ny + j] = 1.0 - g.body_area(x0, x1, y0, y1) / ((x1 - x0) * (y1 - y0));
            }
            for (f, &yf) in ya.faces.iter().enumerate() {
                apy[i * (ny + 1) + f] = g.open_y(yf, x0, x1) / (x1 - x0);
            }
        }
        for (f, &xf) in xa.faces.iter().enumerate() {
            for j in 0..ny {
                let (y0, y1) = (ya.faces[j], ya.faces[j + 1]);
                apx[f * ny + j] = g.open_x(xf, y0, y1) / (y1 - y0);
            }
        }
        // Round-off near 0 and 1.
        for v in frac.iter_mut().chain(apx.iter_mut()).chain(apy.iter_mut()) {
            if *v < 1e-12 {
                *v = 0.0;
            } else if *v > 1.0 - 1e-12 {
                *v = 1.0;
            }
        }
        Self { ny, frac, apx, apy }
    }

    pub(super) fn frac(&self, i: usize, j: usize) -> f64 {
        self.frac[i * self.ny + j]
    }
}
