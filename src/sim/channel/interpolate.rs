//! Bicubic Hermite interpolation of the slice `z = 0` on its tensor grid of nodes, with node
//! derivatives from three-point differences and rows mirrored about the floor.

/// Three-point (non-uniform) derivative at node `i`.
fn node_derivative(xs: &[f64], f: impl Fn(usize) -> f64, i: usize) -> f64 {
    let n = xs.len();
    if n < 2 {
        return 0.0;
    }
    if i == 0 {
        return (f(1) - f(0)) / (xs[1] - xs[0]);
    }
    if i == n - 1 {
        return (f(n - 1) - f(n - 2)) / (xs[n - 1] - xs[n - 2]);
    }
    let (h1, h2) = (xs[i] - xs[i - 1], xs[i + 1] - xs[i]);
    -h2 / (h1 * (h1 + h2)) * f(i - 1) + (h2 - h1) / (h1 * h2) * f(i) + h1 / (h2 * (h1 + h2)) * f(i + 1)
}

/// Bicubic Hermite interpolation on a tensor grid.
#[derive(Debug, Clone)]
pub(super) struct Interp {
    xs: Vec<f64>,
    ys: Vec<f64>,
    f: Vec<f64>,
    fx: Vec<f64>,
    fy: Vec<f64>,
    fxy: Vec<f64>,
}

impl Interp {
    /// From node values `v[i * ny + j]`; the first `mirror` rows are mirrored about `y = 0`.
    pub(super) fn new(xs: &[f64], ys0: &[f64], v: &[f64], mirror: usize) -> Self {
        let ny0 = ys0.len();
        let mut ys: Vec<f64> = ys0[..mirror].iter().rev().map(|y| -y).collect();
        ys.extend_from_slice(ys0);
        let ny = ys.len();
        let nx = xs.len();
        let src = |j: usize| if j < mirror { mirror - 1 - j } else { j - mirror };
        let f: Vec<f64> = (0..nx * ny).map(|n| v[(n / ny) * ny0 + src(n % ny)]).collect();
        let mut fx = vec![0.0; nx * ny];
        let mut fy = vec![0.0; nx * ny];
        let mut fxy = vec![0.0; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                fx[i * ny + j] = node_derivative(xs, |a| f[a * ny + j], i);
            }
        }
        for i in 0..nx {
            for j in 0..ny {
                fy[i * ny + j] = node_derivative(&ys, |b| f[i * ny + b], j);
                fxy[i * ny + j] = node_derivative(&ys, |b| fx[i * ny + b], j);
            }
        }
        Self { xs: xs.to_vec(), ys, f, fx, fy, fxy }
    }

    /// Value and gradient; zero outside the nodes.
    pub(super) fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (nx, ny) = (self.xs.len(), self.ys.len());
        if nx < 2 || ny < 2 || !(x >= self.xs[0] && x <= self.xs[nx - 1] && y >= self.ys[0] && y <= self.ys[ny - 1]) {
            return (0.0, 0.0, 0.0);
        }
        let i = self.xs.partition_point(|v| *v <= x).saturating_sub(1).min(nx - 2);
        let j = self.ys.partition_point(|v| *v <= y).saturating_sub(1).min(ny - 2);
        let (hx, hy) = (self.xs[i + 1] - self.xs[i], self.ys[j + 1] - self.ys[j]);
        let (tx, ty) = ((x - self.xs[i]) / hx, (y - self.ys[j]) / hy);
        let basis = |t: f64, h: f64| {
            let (t2, t3) = (t * t, t * t * t);
            // Values [h00, h * h10, h01, h * h11] and their x-derivatives.
            (
                [2.0 * t3 - 3.0 * t2 + 1.0, h * (t3 - 2.0 * t2 + t), -2.0 * t3 + 3.0 * t2, h * (t3 - t2)],
                [(6.0 * t2 - 6.0 * t) / h, 3.0 * t2 - 4.0 * t + 1.0, (-6.0 * t2 + 6.0 * t) / h, 3.0 * t2 - 2.0 * t],
            )
        };
        let (bx, dbx) = basis(tx, hx);
        let (by, dby) = basis(ty, hy);
        let (mut v, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for a in 0..2 {
            for b in 0..2 {
                let n = (i + a) * ny + j + b;
                // Corner data against [value basis, derivative basis] in each direction.
                let (fa, fxa, fya, fxya) = (self.f[n], self.fx[n], self.fy[n], self.fxy[n]);
                let (px, qx, dpx, dqx) = (bx[2 * a], bx[2 * a + 1], dbx[2 * a], dbx[2 * a + 1]);
                let (py, qy, dpy, dqy) = (by[2 * b], by[2 * b + 1], dby[2 * b], dby[2 * b + 1]);
                v += px * py * fa + qx * py * fxa + px * qy * fya + qx * qy * fxya;
                gx += dpx * py * fa + dqx * py * fxa + dpx * qy * fya + dqx * qy * fxya;
                gy += px * dpy * fa + qx * dpy * fxa + px * dqy * fya + qx * dqy * fxya;
            }
        }
        (v, gx, gy)
    }
}
