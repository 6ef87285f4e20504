//! Restarted GMRES for the dense bordered Stokeslet system: the iterative algorithm the GPU
//! backend runs, here in f64 so that iteration counts and residuals compare.

/// Settings of the iterative solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GmresConfig {
    /// Krylov vectors per cycle before a restart.
    pub restart: usize,
    /// Largest number of iterations (all cycles together).
    pub max_iterations: usize,
    /// Stop when `|b - K x| <= tolerance |b|`.
    pub tolerance: f64,
}

impl Default for GmresConfig {
    fn default() -> Self {
        Self { restart: 30, max_iterations: 300, tolerance: 1e-10 }
    }
}

/// What the iterative solve reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GmresReport {
    /// Iterations done (matrix-vector products).
    pub iterations: usize,
    /// Final relative residual `|b - K x| / |b|`, recomputed from `x`.
    pub residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
}

/// `y = K x` for a row-major `n x n` matrix.
pub fn matvec(k: &[f64], x: &[f64], y: &mut [f64]) {
    let n = x.len();
    for (row, yi) in k.chunks_exact(n).zip(y.iter_mut()) {
        *yi = row.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Solves `K x = b` by GMRES(restart) with a right Jacobi preconditioner (the inverse of the
/// diagonal, 1 where the diagonal vanishes), starting from the `x` given (warm start).
pub fn gmres(k: &[f64], b: &[f64], x: &mut [f64], cfg: &GmresConfig) -> GmresReport {
    let n = b.len();
    let dinv: Vec<f64> = (0..n).map(|i| if k[i * n + i].abs() > 1e-300 { 1.0 / k[i * n + i] } else { 1.0 }).collect();
    gmres_with(|v, out| matvec(k, v, out), |v| v.iter_mut().zip(&dinv).for_each(|(vi, di)| *vi *= di), b, x, cfg)
}

/// Solves `K x = b` by GMRES(restart) with the right preconditioner `M`, given as the products
/// `apply(v, out)`: `out = K v`, and `precondition(v)`: `v <- M^-1 v` in place, starting from the
/// `x` given. The residual is that of `K x = b` itself.
pub fn gmres_with(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&mut [f64]),
    b: &[f64],
    x: &mut [f64],
    cfg: &GmresConfig,
) -> GmresReport {
    let n = b.len();
    let m = cfg.restart.max(1);
    let bnorm = norm(b);
    if bnorm == 0.0 {
        // The solution of a zero right-hand side is zero, whatever the warm start was.
        x.iter_mut().for_each(|v| *v = 0.0);
        return GmresReport { iterations: 0, residual: 0.0, converged: true };
    }
    let mut v = vec![0.0; (m + 1) * n];
    let mut h = vec![0.0; (m + 1) * m];
    let (mut cs, mut sn, mut g) = (vec![0.0; m], vec![0.0; m], vec![0.0; m + 1]);
    let mut r = vec![0.0; n];
    let mut w = vec![0.0; n];
    let mut z = vec![0.0; n];
    let mut iterations = 0;
    loop {
        apply(x, &mut r);
        r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
        let beta = norm(&r);
        if beta <= cfg.tolerance * bnorm || iterations >= cfg.max_iterations || !beta.is_finite() {
            return GmresReport { iterations, residual: beta / bnorm, converged: beta <= cfg.tolerance * bnorm };
        }
        v[..n].iter_mut().zip(&r).for_each(|(vi, ri)| *vi = ri / beta);
        g.iter_mut().for_each(|x| *x = 0.0);
        g[0] = beta;
        let mut j = 0;
        while j < m && iterations < cfg.max_iterations {
            // w = K M^-1 v_j
            z.copy_from_slice(&v[j * n..(j + 1) * n]);
            precondition(&mut z);
            apply(&z, &mut w);
            iterations += 1;
            // Modified Gram-Schmidt.
            for i in 0..=j {
                let vi = &v[i * n..(i + 1) * n];
                let hij: f64 = w.iter().zip(vi).map(|(a, b)| a * b).sum();
                h[i * m + j] = hij;
                w.iter_mut().zip(vi).for_each(|(wk, vk)| *wk -= hij * vk);
            }
            let hn = norm(&w);
            h[(j + 1) * m + j] = hn;
            if hn > 0.0 {
                v[(j + 1) * n..(j + 2) * n].iter_mut().zip(&w).for_each(|(vk, wk)| *vk = wk / hn);
            }
            // Apply the previous rotations, then a new one that zeroes h[j+1][j].
            for i in 0..j {
                let (a, c) = (h[i * m + j], h[(i + 1) * m + j]);
                h[i * m + j] = cs[i] * a + sn[i] * c;
                h[(i + 1) * m + j] = -sn[i] * a + cs[i] * c;
            }
            let (a, c) = (h[j * m + j], h[(j + 1) * m + j]);
            let d = (a * a + c * c).sqrt();
            (cs[j], sn[j]) = if d > 0.0 { (a / d, c / d) } else { (1.0, 0.0) };
            h[j * m + j] = d;
            h[(j + 1) * m + j] = 0.0;
            g[j + 1] = -sn[j] * g[j];
            g[j] *= cs[j];
            j += 1;
            if g[j].abs() <= cfg.tolerance * bnorm || hn == 0.0 {
                break;
            }
        }
        // Back substitution for the cycle's coefficients, then x += M^-1 V y.
        let mut y = vec![0.0; j];
        for i in (0..j).rev() {
            let s: f64 = (i + 1..j).map(|l| h[i * m + l] * y[l]).sum();
            y[i] = (g[i] - s) / h[i * m + i];
        }
        z.iter_mut().for_each(|zk| *zk = 0.0);
        for (i, yi) in y.iter().enumerate() {
            z.iter_mut().zip(&v[i * n..(i + 1) * n]).for_each(|(zk, vk)| *zk += yi * vk);
        }
        precondition(&mut z);
        x.iter_mut().zip(&z).for_each(|(xk, zk)| *xk += zk);
    }
}
