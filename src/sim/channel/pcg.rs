//! Preconditioned conjugate gradients for a symmetric positive definite system, given as its
//! matrix-vector product and its preconditioner (so it can be tested apart from the grid).

use rayon::prelude::*;

/// Why [`pcg`] stopped without a solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum PcgFailure {
    /// `p . A p` was not positive and finite at this iteration: the matrix (or the
    /// preconditioner) is not positive definite, or produced a non-finite value.
    Breakdown {
        /// The iteration, from 1.
        iteration: usize,
        /// `p . A p`.
        curvature: f64,
    },
    /// The relative residual became non-finite at this iteration.
    NonFiniteResidual {
        /// The iteration, from 1.
        iteration: usize,
        /// The relative residual.
        residual: f64,
    },
    /// The tolerance was not reached within the iteration limit.
    NotConverged {
        /// The relative residual after the last iteration.
        residual: f64,
    },
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Partial sums over fixed blocks, added in order: the same bits on any number of threads
    // (a plain parallel sum splits where the work-stealing happens to, and its last digits
    // vary from run to run).
    const BLOCK: usize = 4096;
    let partial: Vec<f64> =
        a.par_chunks(BLOCK).zip(b.par_chunks(BLOCK)).map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum()).collect();
    partial.iter().sum()
}

/// Solves `A x = b` from `x = 0` by preconditioned conjugate gradients, stopping when
/// `|b - A x| <= tolerance |b|` (the recursively updated residual): `(x, iterations, relative
/// residual)`. `apply(x, y)` writes `y = A x`, `precondition(r, z)` writes `z = M^-1 r`; both
/// must be symmetric positive definite. A zero `b` gives `x = 0` after no iteration.
pub(super) fn pcg(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&[f64], &mut [f64]),
    b: &[f64],
    tolerance: f64,
    max_iterations: usize,
) -> Result<(Vec<f64>, usize, f64), PcgFailure> {
    let n = b.len();
    let mut x = vec![0.0; n];
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 {
        return Ok((x, 0, 0.0));
    }
    let mut r = b.to_vec();
    let mut z = vec![0.0; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let mut rz = dot(&r, &z);
    let mut res = 1.0;
    for it in 1..=max_iterations {
        apply(&p, &mut q);
        let pq = dot(&p, &q);
        if !(pq.is_finite() && pq > 0.0) {
            return Err(PcgFailure::Breakdown { iteration: it, curvature: pq });
        }
        let alpha = rz / pq;
        x.par_iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
        r.par_iter_mut().zip(&q).for_each(|(r, q)| *r -= alpha * q);
        res = dot(&r, &r).sqrt() / bnorm;
        if !res.is_finite() {
            return Err(PcgFailure::NonFiniteResidual { iteration: it, residual: res });
        }
        if res <= tolerance {
            return Ok((x, it, res));
        }
        precondition(&r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut().zip(&z).for_each(|(p, z)| *p = z + beta * *p);
    }
    Err(PcgFailure::NotConverged { residual: res })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// A small deterministic generator of uniform numbers in `[-1, 1)` (xorshift64*).
    struct Uniform(u64);

    impl Uniform {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let bits = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
            2.0 * (bits as f64 / (1u64 << 53) as f64) - 1.0
        }

        fn matrix(&mut self, n: usize) -> DMatrix<f64> {
            DMatrix::from_fn(n, n, |_, _| self.next())
        }
    }

    /// `y = A x` for a dense `A`.
    fn product(a: &DMatrix<f64>) -> impl FnMut(&[f64], &mut [f64]) + '_ {
        move |x, y| {
            let v = a * DVector::from_column_slice(x);
            y.copy_from_slice(v.as_slice());
        }
    }

    fn identity(r: &[f64], z: &mut [f64]) {
        z.copy_from_slice(r);
    }

    /// `z = r / diag(A)`.
    fn jacobi(a: &DMatrix<f64>) -> impl FnMut(&[f64], &mut [f64]) + '_ {
        move |r, z| {
            for (m, (z, r)) in z.iter_mut().zip(r).enumerate() {
                *z = r / a[(m, m)];
            }
        }
    }

    fn direct(a: &DMatrix<f64>, b: &[f64]) -> DVector<f64> {
        a.clone().cholesky().expect("the test matrix is SPD").solve(&DVector::from_column_slice(b))
    }

    fn relative_error(x: &[f64], exact: &DVector<f64>) -> f64 {
        (DVector::from_column_slice(x) - exact).norm() / exact.norm()
    }

    fn true_residual(a: &DMatrix<f64>, x: &[f64], b: &[f64]) -> f64 {
        let b = DVector::from_column_slice(b);
        (&b - a * DVector::from_column_slice(x)).norm() / b.norm()
    }

    /// An SPD matrix `Q diag(eigenvalues) Q^T` with a random orthogonal `Q`.
    fn with_spectrum(eigenvalues: &[f64], rng: &mut Uniform) -> DMatrix<f64> {
        let n = eigenvalues.len();
        let q = rng.matrix(n).qr().q();
        &q * DMatrix::from_diagonal(&DVector::from_column_slice(eigenvalues)) * q.transpose()
    }

    /// `-u'' = 1` on `[0, 1]` with `u(0) = u(1) = 0` on `n` nodes: the two boundary rows are
    /// Dirichlet rows (identity, their coupling moved to the right-hand side, so the matrix
    /// stays symmetric).
    fn laplacian_1d(n: usize) -> (DMatrix<f64>, Vec<f64>) {
        let h = 1.0 / (n - 1) as f64;
        let mut a = DMatrix::zeros(n, n);
        let mut b = vec![h * h; n];
        for m in [0, n - 1] {
            a[(m, m)] = 1.0;
            b[m] = 0.0;
        }
        for m in 1..n - 1 {
            a[(m, m)] = 2.0;
            if m > 1 {
                a[(m, m - 1)] = -1.0;
            }
            if m + 2 < n {
                a[(m, m + 1)] = -1.0;
            }
        }
        (a, b)
    }

    /// Five-point `-Laplacian + c(x, y)` on an `n x n` grid with `u = 0` around it; `c` varies
    /// over the grid so that the diagonal is not constant.
    fn laplacian_2d(n: usize) -> DMatrix<f64> {
        let id = |i: usize, j: usize| i * n + j;
        let mut a = DMatrix::zeros(n * n, n * n);
        for i in 0..n {
            for j in 0..n {
                a[(id(i, j), id(i, j))] = 4.0 + 10.0 * (i * j) as f64 / (n * n) as f64;
                if i > 0 {
                    a[(id(i, j), id(i - 1, j))] = -1.0;
                    a[(id(i - 1, j), id(i, j))] = -1.0;
                }
                if j > 0 {
                    a[(id(i, j), id(i, j - 1))] = -1.0;
                    a[(id(i, j - 1), id(i, j))] = -1.0;
                }
            }
        }
        a
    }

    #[test]
    fn the_1d_laplacian_with_dirichlet_rows_gives_the_exact_parabola() {
        // The three-point Laplacian is exact on quadratics: u = x (1 - x) / 2 at the nodes.
        let n = 41;
        let (a, b) = laplacian_1d(n);
        let (x, iterations, residual) = pcg(product(&a), identity, &b, 1e-12, 10 * n).unwrap();
        assert!(residual <= 1e-12, "residual {residual:e}");
        let h = 1.0 / (n - 1) as f64;
        for (m, v) in x.iter().enumerate() {
            let t = m as f64 * h;
            assert!((v - 0.5 * t * (1.0 - t)).abs() <= 1e-12, "node {m}: {v} against {}", 0.5 * t * (1.0 - t));
        }
        assert!(relative_error(&x, &direct(&a, &b)) <= 1e-11);
        // 39 interior unknowns, so finite termination within n (plus slack for round-off).
        assert!(iterations <= n, "{iterations} iterations");
    }

    #[test]
    fn the_2d_laplacian_matches_a_dense_direct_solve() {
        let a = laplacian_2d(12);
        let mut rng = Uniform(0x5eed_0001);
        let b: Vec<f64> = (0..a.nrows()).map(|_| rng.next()).collect();
        let exact = direct(&a, &b);
        for tolerance in [1e-6, 1e-10] {
            let (x, _, residual) = pcg(product(&a), jacobi(&a), &b, tolerance, 1000).unwrap();
            assert!(residual <= tolerance, "reported residual {residual:e} above {tolerance:e}");
            // The true residual agrees with the recursively updated one.
            let truth = true_residual(&a, &x, &b);
            assert!(truth <= 2.0 * tolerance, "true residual {truth:e} for tolerance {tolerance:e}");
            // The condition number of this matrix is below 100, so the error is within 100
            // times the residual.
            let e = relative_error(&x, &exact);
            assert!(e <= 100.0 * tolerance, "error {e:e} for tolerance {tolerance:e}");
        }
    }

    #[test]
    fn the_residual_falls_with_the_iterations() {
        // The final residual for growing iteration limits, until it meets the tolerance.
        let a = laplacian_2d(10);
        let b = vec![1.0; a.nrows()];
        let tolerance = 1e-10;
        let mut last = f64::INFINITY;
        let mut limit = 1;
        loop {
            match pcg(product(&a), jacobi(&a), &b, tolerance, limit) {
                Ok((x, iterations, residual)) => {
                    assert!(iterations <= limit && residual <= tolerance);
                    assert!(true_residual(&a, &x, &b) <= 2.0 * tolerance);
                    break;
                }
                Err(PcgFailure::NotConverged { residual }) => {
                    assert!(residual > tolerance);
                    // Not monotone in general, but on this well-conditioned system each pair
                    // of iterations reduces it.
                    if limit % 2 == 0 {
                        assert!(residual < last, "{residual:e} after {limit}, {last:e} two before");
                        last = residual;
                    }
                }
                Err(other) => panic!("{other:?}"),
            }
            limit += 1;
            assert!(limit <= a.nrows(), "no convergence within n iterations");
        }
    }

    #[test]
    fn a_random_spd_system_is_solved_in_at_most_n_iterations() {
        // Distinct eigenvalues evenly spread over [1, 10]: without finite termination, the
        // condition-number bound would ask for about (sqrt(10) / 2) ln(2e10) = 37 iterations.
        let n = 16;
        let mut rng = Uniform(0x5eed_0002);
        let eigenvalues: Vec<f64> = (0..n).map(|m| 1.0 + 9.0 * m as f64 / (n - 1) as f64).collect();
        let a = with_spectrum(&eigenvalues, &mut rng);
        let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let (x, iterations, _) = pcg(product(&a), identity, &b, 1e-10, 10 * n).unwrap();
        assert!(iterations <= n + 2, "{iterations} iterations for n = {n}");
        assert!(relative_error(&x, &direct(&a, &b)) <= 1e-9);
        // And it needs them: well before n the residual is still far above the tolerance.
        match pcg(product(&a), identity, &b, 1e-10, n / 2) {
            Err(PcgFailure::NotConverged { residual }) => assert!(residual > 1e-6, "{residual:e}"),
            other => panic!("converged in n / 2 iterations: {other:?}"),
        }
    }

    #[test]
    fn three_distinct_eigenvalues_take_three_iterations() {
        // Identity plus a rank-2 update: the Krylov space has dimension 3.
        let n = 30;
        let mut rng = Uniform(0x5eed_0003);
        let mut eigenvalues = vec![1.0; n];
        eigenvalues[3] = 7.0;
        eigenvalues[11] = 40.0;
        let a = with_spectrum(&eigenvalues, &mut rng);
        let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let (x, iterations, _) = pcg(product(&a), identity, &b, 1e-12, n).unwrap();
        assert!(iterations <= 4, "{iterations} iterations");
        assert!(relative_error(&x, &direct(&a, &b)) <= 1e-10);
    }

    #[test]
    fn a_zero_right_hand_side_gives_zero_at_once() {
        let a = laplacian_2d(4);
        let (x, iterations, residual) = pcg(product(&a), identity, &[0.0; 16], 1e-8, 10).unwrap();
        assert_eq!((iterations, residual), (0, 0.0));
        assert!(x.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn too_few_iterations_is_an_error_not_a_result() {
        let a = laplacian_2d(12);
        let b = vec![1.0; a.nrows()];
        match pcg(product(&a), jacobi(&a), &b, 1e-10, 3) {
            Err(PcgFailure::NotConverged { residual }) => assert!(residual > 1e-10 && residual.is_finite()),
            other => panic!("expected no convergence, got {other:?}"),
        }
    }

    #[test]
    fn an_indefinite_matrix_breaks_down() {
        // p = r = b at the first iteration, p.Ap = 1 - 3 < 0.
        let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, -3.0]));
        match pcg(product(&a), identity, &[1.0, 1.0], 1e-10, 10) {
            Err(PcgFailure::Breakdown { iteration: 1, curvature }) => assert_eq!(curvature, -2.0),
            other => panic!("expected a breakdown, got {other:?}"),
        }
        // A negative definite matrix (the sign of the operator flipped) breaks down at once,
        // whatever the right-hand side.
        let a = -laplacian_2d(5);
        let mut rng = Uniform(0x5eed_0004);
        let b: Vec<f64> = (0..a.nrows()).map(|_| rng.next()).collect();
        match pcg(product(&a), jacobi(&a), &b, 1e-10, 100) {
            Err(PcgFailure::Breakdown { iteration: 1, curvature }) => assert!(curvature < 0.0),
            other => panic!("expected a breakdown, got {other:?}"),
        }
    }

    #[test]
    fn a_singular_matrix_breaks_down_on_its_null_space() {
        // b in the null space of diag(1, 0): p.Ap = 0.
        let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.0]));
        match pcg(product(&a), identity, &[0.0, 1.0], 1e-10, 10) {
            Err(PcgFailure::Breakdown { iteration: 1, curvature }) => assert_eq!(curvature, 0.0),
            other => panic!("expected a breakdown, got {other:?}"),
        }
    }

    #[test]
    fn a_non_finite_product_breaks_down() {
        let mut a = laplacian_2d(3);
        a[(4, 4)] = f64::NAN;
        match pcg(product(&a), identity, &[1.0; 9], 1e-10, 10) {
            Err(PcgFailure::Breakdown { iteration: 1, curvature }) => assert!(curvature.is_nan()),
            other => panic!("expected a breakdown, got {other:?}"),
        }
    }
}
