//! Gauss-Legendre quadrature on intervals, split where the integrand's shape changes.

/// Nodes of the 5-point Gauss-Legendre rule on `[-1, 1]`.
const GL_X: [f64; 5] =
    [-0.906_179_845_938_664, -0.538_469_310_105_683_1, 0.0, 0.538_469_310_105_683_1, 0.906_179_845_938_664];
/// Weights of the 5-point Gauss-Legendre rule.
const GL_W: [f64; 5] = [
    0.236_926_885_056_189_1,
    0.478_628_670_499_366_5,
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
];

/// Composite 5-point Gauss-Legendre over `[a, b]` with `n` equal pieces.
pub(super) fn gauss(a: f64, b: f64, n: usize, mut f: impl FnMut(f64) -> f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let h = (b - a) / n as f64;
    let mut s = 0.0;
    for m in 0..n {
        let c = a + (m as f64 + 0.5) * h;
        for (x, w) in GL_X.iter().zip(&GL_W) {
            s += w * f(c + 0.5 * h * x);
        }
    }
    0.5 * h * s
}

/// [`gauss`] split at the `breaks` inside `(a, b)`.
pub(super) fn gauss_split(a: f64, b: f64, breaks: &[f64], n: usize, mut f: impl FnMut(f64) -> f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let mut pts: Vec<f64> = breaks.iter().copied().filter(|&t| t > a && t < b).collect();
    pts.push(a);
    pts.push(b);
    pts.sort_by(f64::total_cmp);
    pts.windows(2).map(|p| gauss(p[0], p[1], n, &mut f)).sum()
}
