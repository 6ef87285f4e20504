//! The linear solve of the bordered system: `faer`'s in-place LU (the fast path), `nalgebra`'s
//! LU (the reference) or warm-started GMRES, and further solves with the same system.

use super::{SolveMode, Solver};
use crate::error::{Error, Result};
use crate::sim::stokes::krylov::{GmresReport, gmres};

/// Scratch the in-place LU and its solve need for an `n x n` system.
fn lu_scratch(n: usize) -> faer::dyn_stack::StackReq {
    use faer::linalg::lu::partial_pivoting::{factor, solve};
    factor::lu_in_place_scratch::<usize, f64>(n, n, faer::Par::Seq, Default::default())
        .or(solve::solve_transpose_in_place_scratch::<usize, f64>(n, 1, faer::Par::Seq))
}

/// The fast path's LU: row permutation and scratch, reused between solves (the factors
/// themselves overwrite the matrix).
pub(super) struct LuScratch {
    /// The row permutation.
    pub(super) perm: Vec<usize>,
    /// Its inverse.
    pub(super) perm_inv: Vec<usize>,
    /// Scratch for the factorization and the solves.
    pub(super) stack: faer::dyn_stack::MemBuffer,
}

impl LuScratch {
    /// Buffers for an `n x n` system.
    pub(super) fn new(n: usize) -> Self {
        Self { perm: vec![0; n], perm_inv: vec![0; n], stack: faer::dyn_stack::MemBuffer::new(lu_scratch(n)) }
    }

    /// The size of system these buffers are for.
    pub(super) fn size(&self) -> usize {
        self.perm.len()
    }

    /// Factors the row-major `n x n` `matrix` in place (its LU overwrites it); a zero or
    /// non-finite pivot is returned as the error.
    pub(super) fn factor(&mut self, matrix: &mut [f64]) -> std::result::Result<(), f64> {
        use faer::linalg::lu::partial_pivoting::factor;
        let n = self.size();
        // The row-major buffer read as column-major is K^T; factor it in place and solve
        // K x = b as the transposed system, so nothing is copied.
        let kt = faer::MatMut::from_column_major_slice_mut(matrix, n, n);
        let stack = faer::dyn_stack::MemStack::new(&mut self.stack);
        factor::lu_in_place(kt, &mut self.perm, &mut self.perm_inv, faer::Par::Seq, stack, Default::default());
        let lu = faer::MatRef::from_column_major_slice(matrix, n, n);
        let pivot_min = (0..n).map(|i| lu[(i, i)].abs()).fold(f64::INFINITY, f64::min);
        if pivot_min > 0.0 && pivot_min.is_finite() { Ok(()) } else { Err(pivot_min) }
    }

    /// Solves `K x = b` in place with the LU of [`Self::factor`] in `matrix`.
    pub(super) fn solve(&mut self, matrix: &[f64], b: &mut [f64]) {
        use faer::linalg::lu::partial_pivoting::solve;
        let n = self.size();
        let lu = faer::MatRef::from_column_major_slice(matrix, n, n);
        let perm = faer::perm::PermRef::new_checked(&self.perm, &self.perm_inv, n);
        let stack = faer::dyn_stack::MemStack::new(&mut self.stack);
        let rhs = faer::MatMut::from_column_major_slice_mut(b, n, 1);
        solve::solve_transpose_in_place(lu, lu, perm, rhs, faer::Par::Seq, stack);
    }
}

/// The iterative path's previous solution (its warm start) and last report.
pub(super) struct GmresWarmStart {
    /// The solution of the previous solve, the next one's start.
    pub(super) previous: Vec<f64>,
    /// The report of the last warm-started solve, if any.
    pub(super) last_report: Option<GmresReport>,
}

impl GmresWarmStart {
    /// A zero start for an `n`-unknown system.
    pub(super) fn new(n: usize) -> Self {
        Self { previous: vec![0.0; n], last_report: None }
    }
}

impl Solver {
    /// Solves the bordered system for its right-hand side, in place (the fast path first
    /// factors the matrix in place).
    pub(super) fn factor_and_solve(&mut self) -> Result<()> {
        if matches!(self.mode, SolveMode::Fast) {
            self.lu
                .factor(&mut self.system.matrix)
                .map_err(|pivot| Error::SolveFailed(format!("the Stokeslet matrix is singular (pivot {pivot:e})")))?;
        }
        let mut rhs = std::mem::take(&mut self.system.rhs);
        let solved = self.solve_factored(&mut rhs, true);
        self.system.rhs = rhs;
        solved
    }

    /// Solves the system of the last [`Self::factor_and_solve`] for the right-hand side `b`, in
    /// place: the fast path reuses its LU; the iterative one starts from (and keeps, with its
    /// report) the previous solution when `warm`, from zero otherwise.
    pub(super) fn solve_factored(&mut self, b: &mut [f64], warm: bool) -> Result<()> {
        let n = b.len();
        match self.mode {
            SolveMode::Reference => {
                let a = nalgebra::DMatrix::from_row_slice(n, n, &self.system.matrix);
                let x = a
                    .lu()
                    .solve(&nalgebra::DVector::from_column_slice(b))
                    .ok_or_else(|| Error::SolveFailed("the Stokeslet matrix is singular".into()))?;
                b.copy_from_slice(x.as_slice());
            }
            SolveMode::Gmres(cfg) => {
                let mut cold = Vec::new();
                let x = if warm {
                    &mut self.gmres.previous
                } else {
                    cold.resize(n, 0.0);
                    &mut cold
                };
                let report = gmres(&self.system.matrix, b, x, &cfg);
                if warm {
                    self.gmres.last_report = Some(report);
                }
                if !report.converged || !report.residual.is_finite() {
                    return Err(Error::SolveFailed(format!(
                        "the Stokeslet system: GMRES reached relative residual {:.3e} after {} iterations (tolerance {:.1e})",
                        report.residual, report.iterations, cfg.tolerance
                    )));
                }
                b.copy_from_slice(x);
            }
            SolveMode::Fast => self.lu.solve(&self.system.matrix, b),
        }
        Ok(())
    }
}
