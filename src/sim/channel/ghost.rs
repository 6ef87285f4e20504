//! The ghost values: where the interpolation nodes of the slice `z = 0` lie inside the plate
//! (or next to it, on the plate's other side), weighted least-squares fits to the fluid values
//! and the Neumann condition on the plate's outline extrapolate `w` to them.

use super::flux::Charges;
use super::geometry::ChannelGeometry;

/// Weight of the Neumann rows (per grid spacing of outline) against a value row in the ghost
/// fits.
const NEUMANN_WEIGHT: f64 = 4.0;

/// Degree of the ghost fits.
const GHOST_DEGREE: usize = 3;

/// Half-width (in nodes) of the ghost fits' window.
const GHOST_WINDOW: usize = 4;

/// `f` at the nodes, with the other nodes within this many of a node of the side filled in.
const GHOST_REACH: usize = 3;

/// A point of the plate's outline in `z = 0` with the normal into the fluid and the normal
/// derivative `w` must have there (`-dG/dn`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    pub(super) p: [f64; 2],
    n: [f64; 2],
    dn: f64,
    /// Arc length it stands for.
    ds: f64,
}

/// The plate's outline in `z = 0` (lower surface, top, ends) every `ds` of arc length.
pub(super) fn surface_samples(g: &ChannelGeometry, ch: &Charges, ds: f64) -> Vec<Sample> {
    let mut out = Vec::new();
    let mut push = |p: [f64; 2], n: [f64; 2]| {
        let gr = ch.grad([p[0], p[1], 0.0]);
        out.push(Sample { p, n, dn: -(gr[0] * n[0] + gr[1] * n[1]), ds });
    };
    let (xl, top, hh) = (g.half_length, g.top(), g.height);
    let mut x = -xl;
    while x <= xl {
        let s = g.lower_slope(x);
        let norm = (1.0 + s * s).sqrt();
        push([x, g.lower_surface(x)], [s / norm, -1.0 / norm]);
        x += ds / norm;
    }
    let m = ((2.0 * xl) / ds).ceil() as usize;
    for a in 0..=m {
        push([-xl + 2.0 * xl * a as f64 / m as f64, top], [0.0, 1.0]);
    }
    let m = ((top - hh) / ds).ceil().max(1.0) as usize;
    for a in 0..=m {
        let y = hh + (top - hh) * a as f64 / m as f64;
        push([xl, y], [1.0, 0.0]);
        push([-xl, y], [-1.0, 0.0]);
    }
    out
}

/// The slice's values for one side of the plate: the solution at that side's fluid nodes, and
/// least-squares extrapolations from them and from the Neumann condition at that side's
/// `samples` at the plate's nodes (and the other side's nodes next to the plate) within
/// [`GHOST_REACH`].
#[allow(clippy::too_many_arguments)]
pub(super) fn fill_side(
    xs: &[f64],
    ys: &[f64],
    s: &[f64],
    reliable: &[bool],
    below: &[bool],
    want_below: bool,
    samples: &[Sample],
) -> Vec<f64> {
    let (nx, ny) = (xs.len(), ys.len());
    let same: Vec<bool> = (0..nx * ny).map(|n| reliable[n] && below[n] == want_below).collect();
    let body: Vec<bool> = reliable.iter().map(|r| !r).collect();
    let near = |mask: &[bool], i: usize, j: usize, r: usize| {
        (i.saturating_sub(r)..=(i + r).min(nx - 1))
            .any(|a| (j.saturating_sub(r)..=(j + r).min(ny - 1)).any(|b| mask[a * ny + b]))
    };
    let mut out = vec![f64::NAN; nx * ny];
    for i in 0..nx {
        for j in 0..ny {
            let n = i * ny + j;
            if same[n] {
                out[n] = s[n];
                continue;
            }
            let keep = reliable[n] && !near(&body, i, j, GHOST_REACH);
            if keep || (reliable[n] && !near(&same, i, j, GHOST_REACH)) {
                out[n] = s[n];
                continue;
            }
            if near(&same, i, j, GHOST_REACH)
                && let Some(v) = extrapolate(xs, ys, s, &same, i, j, samples)
            {
                out[n] = v;
            }
        }
    }
    // Deeper inside the plate: averages of the neighbours, so that every value is finite.
    loop {
        let mut changed = false;
        let mut any_nan = false;
        let prev = out.clone();
        for i in 0..nx {
            for j in 0..ny {
                let n = i * ny + j;
                if !prev[n].is_nan() {
                    continue;
                }
                any_nan = true;
                let mut sum = 0.0;
                let mut cnt = 0;
                for (a, b) in [(i.wrapping_sub(1), j), (i + 1, j), (i, j.wrapping_sub(1)), (i, j + 1)] {
                    if a < nx && b < ny && !prev[a * ny + b].is_nan() {
                        sum += prev[a * ny + b];
                        cnt += 1;
                    }
                }
                if cnt > 0 {
                    out[n] = sum / cnt as f64;
                    changed = true;
                }
            }
        }
        if !any_nan {
            break;
        }
        if !changed {
            out.iter_mut().filter(|v| v.is_nan()).for_each(|v| *v = 0.0);
            break;
        }
    }
    out
}

/// Weighted least-squares polynomial (complete, of degree [`GHOST_DEGREE`]) through the `mask`
/// nodes around `(i, j)` and the Neumann condition at the `samples` among them, evaluated at
/// the node.
fn extrapolate(
    xs: &[f64],
    ys: &[f64],
    s: &[f64],
    mask: &[bool],
    i: usize,
    j: usize,
    samples: &[Sample],
) -> Option<f64> {
    const N: usize = (GHOST_DEGREE + 1) * (GHOST_DEGREE + 2) / 2;
    type Mat = nalgebra::SMatrix<f64, N, N>;
    type Vect = nalgebra::SVector<f64, N>;
    // Monomials X^p Y^q (p + q <= degree) and their X- and Y-derivatives.
    let basis = |x: f64, y: f64| {
        let (mut v, mut dx, mut dy) = (Vect::zeros(), Vect::zeros(), Vect::zeros());
        let mut m = 0;
        for d in 0..=GHOST_DEGREE {
            for q in 0..=d {
                let p = d - q;
                v[m] = x.powi(p as i32) * y.powi(q as i32);
                dx[m] = if p > 0 { p as f64 * x.powi(p as i32 - 1) * y.powi(q as i32) } else { 0.0 };
                dy[m] = if q > 0 { q as f64 * x.powi(p as i32) * y.powi(q as i32 - 1) } else { 0.0 };
                m += 1;
            }
        }
        (v, dx, dy)
    };
    let (nx, ny) = (xs.len(), ys.len());
    let hx = xs[(i + 1).min(nx - 1)] - xs[i.saturating_sub(1)];
    let hy = ys[(j + 1).min(ny - 1)] - ys[j.saturating_sub(1)];
    let h = 0.5 * hx.max(hy);
    for r in [GHOST_WINDOW, GHOST_WINDOW + 2] {
        let mut m = Mat::zeros();
        let mut v = Vect::zeros();
        let mut count = 0;
        for a in i.saturating_sub(r)..=(i + r).min(nx - 1) {
            for b in j.saturating_sub(r)..=(j + r).min(ny - 1) {
                if !mask[a * ny + b] {
                    continue;
                }
                let (dx, dy) = ((xs[a] - xs[i]) / h, (ys[b] - ys[j]) / h);
                let wt = 1.0 / (1.0 + dx * dx + dy * dy).powi(2);
                let (p, _, _) = basis(dx, dy);
                m += wt * p * p.transpose();
                v += wt * s[a * ny + b] * p;
                count += 1;
            }
        }
        if count < N + 2 {
            continue;
        }
        let (xa, xb) = (xs[i.saturating_sub(r)], xs[(i + r).min(nx - 1)]);
        let (ya, yb) = (ys[j.saturating_sub(r)], ys[(j + r).min(ny - 1)]);
        for q in samples.iter().filter(|q| q.p[0] >= xa && q.p[0] <= xb && q.p[1] >= ya && q.p[1] <= yb) {
            let (dx, dy) = ((q.p[0] - xs[i]) / h, (q.p[1] - ys[j]) / h);
            let wt = NEUMANN_WEIGHT * (q.ds / h) / (1.0 + dx * dx + dy * dy).powi(2);
            let (_, px, py) = basis(dx, dy);
            let p = q.n[0] * px + q.n[1] * py;
            m += wt * p * p.transpose();
            v += wt * h * q.dn * p;
        }
        m += Mat::identity() * (1e-10 * m.trace());
        if let Some(ch) = m.cholesky() {
            let c = ch.solve(&v);
            if c[0].is_finite() {
                return Some(c[0]);
            }
        }
    }
    None
}
