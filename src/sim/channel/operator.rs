//! The finite-volume operator of the correction `w` on the cut-cell grid, its far-field rows,
//! and the IC(0) and Jacobi preconditioners that [`pcg`] solves it with.

use super::geometry::ChannelGeometry;
use super::grid::{Axis, Cut2d};
use super::pcg::{PcgFailure, pcg};
use super::settings::{FarField, GridSettings, Preconditioner};
use crate::error::{Error, Result};
use rayon::prelude::*;

/// Cells with less of their volume in the fluid are dropped.
const MIN_FRACTION: f64 = 1e-4;

/// The finite-volume operator `A` (minus the Laplacian, integrated over cells): symmetric
/// positive definite, 7-point.
pub(super) struct Operator {
    n: [usize; 3],
    diag: Vec<f64>,
    /// Coupling to the `+x` neighbour (`-A[c][c + ny nz]`), 0 on the last cell.
    tx: Vec<f64>,
    ty: Vec<f64>,
    tz: Vec<f64>,
    pub(super) active: Vec<bool>,
}

impl Operator {
    pub(super) fn assemble(
        g: &ChannelGeometry,
        gs: &GridSettings,
        xa: &Axis,
        ya: &Axis,
        za: &Axis,
        ks: usize,
        cut: &Cut2d,
    ) -> Self {
        let (nx, ny, nz) = (xa.len(), ya.len(), za.len());
        let n = nx * ny * nz;
        let id = |i: usize, j: usize, k: usize| (i * ny + j) * nz + k;
        let mut active = vec![true; n];
        for i in 0..nx {
            for j in 0..ny {
                if cut.frac(i, j) < MIN_FRACTION {
                    for k in 0..ks {
                        active[id(i, j, k)] = false;
                    }
                }
            }
        }
        let mut tx = vec![0.0; n];
        let mut ty = vec![0.0; n];
        let mut tz = vec![0.0; n];
        let mut diag = vec![0.0; n];
        let origin = if g.floor { [0.0; 3] } else { [0.0, g.height, 0.0] };
        let outer = |area: f64, half: f64, normal: [f64; 3], at: [f64; 3]| -> f64 {
            match gs.far_field {
                FarField::Dirichlet => area / half,
                FarField::Decay => {
                    let r = [at[0] - origin[0], at[1] - origin[1], at[2] - origin[2]];
                    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
                    let beta = (2.0 * (normal[0] * r[0] + normal[1] * r[1] + normal[2] * r[2]) / r2).max(0.0);
                    area * beta / (1.0 + beta * half)
                }
            }
        };
        for i in 0..nx {
            let dx = xa.width(i);
            for j in 0..ny {
                let dy = ya.width(j);
                for k in 0..nz {
                    let dz = za.width(k);
                    let c = id(i, j, k);
                    if !active[c] {
                        continue;
                    }
                    let span = k < ks;
                    if i + 1 < nx && active[id(i + 1, j, k)] {
                        let ap = if span { cut.apx[(i + 1) * ny + j] } else { 1.0 };
                        tx[c] = ap * dy * dz / (xa.centers[i + 1] - xa.centers[i]);
                    }
                    if j + 1 < ny && active[id(i, j + 1, k)] {
                        let ap = if span { cut.apy[i * (ny + 1) + j + 1] } else { 1.0 };
                        ty[c] = ap * dx * dz / (ya.centers[j + 1] - ya.centers[j]);
                    }
                    if k + 1 < nz && active[id(i, j, k + 1)] {
                        let ap = if k < ks { cut.frac(i, j) } else { 1.0 };
                        tz[c] = ap * dx * dy / (za.centers[k + 1] - za.centers[k]);
                    }
                    let (xc, yc, zc) = (xa.centers[i], ya.centers[j], za.centers[k]);
                    let mut b = 0.0;
                    if i == 0 {
                        b += outer(dy * dz, 0.5 * dx, [-1.0, 0.0, 0.0], [xa.faces[0], yc, zc]);
                    }
                    if i + 1 == nx {
                        b += outer(dy * dz, 0.5 * dx, [1.0, 0.0, 0.0], [xa.faces[nx], yc, zc]);
                    }
                    if j == 0 && !g.floor {
                        b += outer(dx * dz, 0.5 * dy, [0.0, -1.0, 0.0], [xc, ya.faces[0], zc]);
                    }
                    if j + 1 == ny {
                        b += outer(dx * dz, 0.5 * dy, [0.0, 1.0, 0.0], [xc, ya.faces[ny], zc]);
                    }
                    if k + 1 == nz {
                        b += outer(dx * dy, 0.5 * dz, [0.0, 0.0, 1.0], [xc, yc, za.faces[nz]]);
                    }
                    diag[c] = b;
                }
            }
        }
        // Diagonal: the sum of the couplings (zero-flux symmetry planes add nothing).
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = id(i, j, k);
                    if !active[c] {
                        diag[c] = 1.0;
                        continue;
                    }
                    let mut d = diag[c] + tx[c] + ty[c] + tz[c];
                    if i > 0 {
                        d += tx[id(i - 1, j, k)];
                    }
                    if j > 0 {
                        d += ty[id(i, j - 1, k)];
                    }
                    if k > 0 {
                        d += tz[id(i, j, k - 1)];
                    }
                    if d <= 0.0 {
                        // A fluid sliver with no open face: leave it out.
                        active[c] = false;
                        d = 1.0;
                    }
                    diag[c] = d;
                }
            }
        }
        Self { n: [nx, ny, nz], diag, tx, ty, tz, active }
    }

    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let [nx, ny, nz] = self.n;
        let s = ny * nz;
        y.par_chunks_mut(s).enumerate().for_each(|(i, yi)| {
            for j in 0..ny {
                for k in 0..nz {
                    let c = (i * ny + j) * nz + k;
                    let mut v = self.diag[c] * x[c];
                    if i > 0 {
                        v -= self.tx[c - s] * x[c - s];
                    }
                    if i + 1 < nx {
                        v -= self.tx[c] * x[c + s];
                    }
                    if j > 0 {
                        v -= self.ty[c - nz] * x[c - nz];
                    }
                    if j + 1 < ny {
                        v -= self.ty[c] * x[c + nz];
                    }
                    if k > 0 {
                        v -= self.tz[c - 1] * x[c - 1];
                    }
                    if k + 1 < nz {
                        v -= self.tz[c] * x[c + 1];
                    }
                    yi[j * nz + k] = v;
                }
            }
        });
    }

    /// The pivots of IC(0) in the natural order.
    fn ic_pivots(&self) -> Vec<f64> {
        let [nx, ny, nz] = self.n;
        let s = ny * nz;
        let mut d = vec![0.0; self.diag.len()];
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = (i * ny + j) * nz + k;
                    let mut v = self.diag[c];
                    if i > 0 {
                        v -= self.tx[c - s].powi(2) / d[c - s];
                    }
                    if j > 0 {
                        v -= self.ty[c - nz].powi(2) / d[c - nz];
                    }
                    if k > 0 {
                        v -= self.tz[c - 1].powi(2) / d[c - 1];
                    }
                    d[c] = if v > 1e-12 * self.diag[c] { v } else { self.diag[c] };
                }
            }
        }
        d
    }

    /// `z = M^-1 r` for `M = (D + L) D^-1 (D + L^T)`.
    fn ic_apply(&self, d: &[f64], r: &[f64], z: &mut [f64]) {
        let [nx, ny, nz] = self.n;
        let s = ny * nz;
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = (i * ny + j) * nz + k;
                    let mut v = r[c];
                    if i > 0 {
                        v += self.tx[c - s] * z[c - s];
                    }
                    if j > 0 {
                        v += self.ty[c - nz] * z[c - nz];
                    }
                    if k > 0 {
                        v += self.tz[c - 1] * z[c - 1];
                    }
                    z[c] = v / d[c];
                }
            }
        }
        for i in (0..nx).rev() {
            for j in (0..ny).rev() {
                for k in (0..nz).rev() {
                    let c = (i * ny + j) * nz + k;
                    let mut v = 0.0;
                    if i + 1 < nx {
                        v += self.tx[c] * z[c + s];
                    }
                    if j + 1 < ny {
                        v += self.ty[c] * z[c + nz];
                    }
                    if k + 1 < nz {
                        v += self.tz[c] * z[c + 1];
                    }
                    z[c] += v / d[c];
                }
            }
        }
    }

    /// Solves `A w = b` by [`pcg`] from zero with the preconditioner, tolerance and iteration
    /// limit of `gs`: `(w, iterations, relative residual)`.
    pub(super) fn solve(&self, b: &[f64], gs: &GridSettings) -> Result<(Vec<f64>, usize, f64)> {
        let pivots = match gs.preconditioner {
            Preconditioner::IncompleteCholesky => Some(self.ic_pivots()),
            Preconditioner::Jacobi => None,
        };
        let precondition = |r: &[f64], z: &mut [f64]| match &pivots {
            Some(d) => self.ic_apply(d, r, z),
            None => z.par_iter_mut().zip(r).zip(&self.diag).for_each(|((z, r), d)| *z = r / d),
        };
        let what = "channel concentration field (Laplace, conjugate gradients)";
        pcg(|x, y| self.apply(x, y), precondition, b, gs.tolerance, gs.max_iterations).map_err(|failure| {
            Error::SolveFailed(match failure {
                PcgFailure::Breakdown { iteration, curvature } => {
                    format!("{what}: breakdown at iteration {iteration} (p.Ap = {curvature:e})")
                }
                PcgFailure::NonFiniteResidual { iteration, residual } => {
                    format!("{what}: the residual is {residual} at iteration {iteration}")
                }
                PcgFailure::NotConverged { residual } => format!(
                    "{what}: relative residual {residual:.3e} after channel.grid.max_iterations = {} iterations, \
                     above channel.grid.tolerance = {:e}",
                    gs.max_iterations, gs.tolerance
                ),
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// An operator on an `nx x ny x nz` block with couplings from `coupling(c, axis)` and the
    /// diagonal their sum plus `outer` (as the far-field rows add), so it is SPD.
    fn block(n: [usize; 3], coupling: impl Fn(usize, usize) -> f64, outer: f64) -> Operator {
        let [nx, ny, nz] = n;
        let len = nx * ny * nz;
        let id = |i: usize, j: usize, k: usize| (i * ny + j) * nz + k;
        let (mut tx, mut ty, mut tz) = (vec![0.0; len], vec![0.0; len], vec![0.0; len]);
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = id(i, j, k);
                    if i + 1 < nx {
                        tx[c] = coupling(c, 0);
                    }
                    if j + 1 < ny {
                        ty[c] = coupling(c, 1);
                    }
                    if k + 1 < nz {
                        tz[c] = coupling(c, 2);
                    }
                }
            }
        }
        let mut diag = vec![outer; len];
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = id(i, j, k);
                    diag[c] += tx[c] + ty[c] + tz[c];
                    if i > 0 {
                        diag[c] += tx[id(i - 1, j, k)];
                    }
                    if j > 0 {
                        diag[c] += ty[id(i, j - 1, k)];
                    }
                    if k > 0 {
                        diag[c] += tz[id(i, j, k - 1)];
                    }
                }
            }
        }
        Operator { n, diag, tx, ty, tz, active: vec![true; len] }
    }

    /// Couplings between 0.5 and 1.5 that differ from cell to cell and axis to axis.
    fn varied(c: usize, axis: usize) -> f64 {
        1.0 + 0.5 * ((3 * c + 7 * axis) as f64 * 0.37).sin()
    }

    /// The operator as a dense matrix, column by column.
    fn dense(op: &Operator) -> DMatrix<f64> {
        let len = op.diag.len();
        let mut a = DMatrix::zeros(len, len);
        let (mut e, mut col) = (vec![0.0; len], vec![0.0; len]);
        for m in 0..len {
            e[m] = 1.0;
            op.apply(&e, &mut col);
            e[m] = 0.0;
            a.column_mut(m).copy_from_slice(&col);
        }
        a
    }

    fn settings(preconditioner: Preconditioner, tolerance: f64, max_iterations: usize) -> GridSettings {
        GridSettings { preconditioner, tolerance, max_iterations, ..GridSettings::default() }
    }

    #[test]
    fn the_operator_is_symmetric_positive_definite() {
        let op = block([3, 4, 5], varied, 0.1);
        let a = dense(&op);
        assert_eq!(a, a.transpose());
        assert!(a.cholesky().is_some());
    }

    #[test]
    fn both_preconditioners_match_a_dense_solve_and_ic0_takes_fewer_iterations() {
        let op = block([6, 5, 4], varied, 0.05);
        let b: Vec<f64> = (0..op.diag.len()).map(|m| (m as f64 * 0.71).cos()).collect();
        let exact = dense(&op).cholesky().unwrap().solve(&DVector::from_column_slice(&b));
        let mut iterations = Vec::new();
        for p in [Preconditioner::Jacobi, Preconditioner::IncompleteCholesky] {
            let (w, it, residual) = op.solve(&b, &settings(p, 1e-11, 1000)).unwrap();
            assert!(residual <= 1e-11);
            let e = (DVector::from_column_slice(&w) - &exact).norm() / exact.norm();
            assert!(e <= 1e-8, "{p:?}: error {e:e}");
            iterations.push(it);
        }
        assert!(iterations[1] < iterations[0], "IC(0) {} against Jacobi {}", iterations[1], iterations[0]);
    }

    #[test]
    fn on_a_chain_of_cells_ic0_is_the_exact_factorization() {
        // A tridiagonal matrix has no fill, so IC(0) is its Cholesky factorization and one
        // iteration solves the system.
        let op = block([40, 1, 1], varied, 0.01);
        let b: Vec<f64> = (0..40).map(|m| 1.0 + m as f64).collect();
        let (_, iterations, residual) = op.solve(&b, &settings(Preconditioner::IncompleteCholesky, 1e-10, 10)).unwrap();
        assert_eq!(iterations, 1, "residual {residual:e}");
        let (_, iterations, _) = op.solve(&b, &settings(Preconditioner::Jacobi, 1e-10, 100)).unwrap();
        assert!(iterations > 1);
    }

    #[test]
    fn a_solve_that_runs_out_of_iterations_names_the_settings() {
        let op = block([6, 5, 4], varied, 0.05);
        let b = vec![1.0; op.diag.len()];
        match op.solve(&b, &settings(Preconditioner::Jacobi, 1e-12, 2)) {
            Err(Error::SolveFailed(m)) => {
                assert!(m.contains("channel.grid.max_iterations = 2") && m.contains("channel.grid.tolerance"), "{m}")
            }
            other => panic!("expected a failed solve, got {other:?}"),
        }
    }
}
