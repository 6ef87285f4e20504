//! Several swimmers in one fluid: each one's bordered system, coupled through the others' flow.
//!
//! # Formulation
//! Swimmer `a`'s no-slip rows see every swimmer's forces, its own as alone plus those of each
//! other swimmer `b`:
//! `sum_q S(x_i^a - X_q^b) w_q R_a^T R_b g^b_{n(q)} / mu` in `a`'s body frame, where `x_i^a` and
//! `X_q^b` are lab positions and `R_a`, `R_b` the headings' rotations (each swimmer's unknowns
//! stay in its own body frame). Each swimmer stays force- and torque-free on its own (its own
//! balance rows). So the coupled system is `K x K` blocks of the single swimmer's size
//! `n = 2M + 3`: the diagonal blocks are each swimmer's system alone (assembled by its own
//! solver, exactly as in [`Solver::solve_motion`]), the off-diagonal ones hold only the
//! no-slip rows' force columns. With one swimmer the solve is that swimmer's own.
//!
//! The coupled system is solved either by one dense LU (`faer`, partial pivoting) of size `K n`
//! ([`SharedSolve::Direct`]), or by GMRES preconditioned on the right by the block diagonal,
//! each swimmer's own LU ([`SharedSolve::Iterative`]), started from every swimmer's solution
//! alone: the cross blocks are weak beside the own ones, so a few iterations reach the
//! tolerance, and the cost grows as `K^2 n^2` per iteration instead of the LU's `(K n)^3`.
//! [`SharedSolve::Auto`] takes the direct solve up to [`AUTO_DIRECT_UP_TO`] swimmers (the
//! crossover measured in BENCHMARKS.md) and the iterative one above, falling back to the direct
//! one should GMRES not converge.
//!
//! The medium's kernel is used for the cross blocks as for the own ones. With a plane wall, or the
//! channel's plate seen through its tangent plane, a swimmer's forces have their images in the
//! planes of its own solve (the floor, and the plate's tangent plane nearest that swimmer), and
//! the cross blocks carry those images as the own blocks do: the flow of `b`'s forces at `a`'s
//! points is the Stokeslet plus `b`'s images. The steric forces of the wall and the plate stay
//! each swimmer's own load. Hard contact (a constrained solve) is not coupled: refused.
//!
//! There is no contact force between swimmers: bodies that come within reach (force points
//! closer than two spacings) fail the solve with [`Error::Contact`], and
//! [`SharedFluid::touching`] says which two; a body at the wall or the plate fails it too, and
//! [`SharedFluid::at_wall`] says which (the stepping then refuses their strokes, as alone).

use super::images::add_image_row;
use super::linear::LuScratch;
use super::{RigidMotion, SolveInput, SolveMode, Solver};
use crate::error::{Error, Result, invalid};
use crate::sim::stokes::kernel::plane_velocity_block;
use crate::sim::stokes::krylov::{GmresConfig, GmresReport, gmres_with, matvec};
use crate::sim::stokes::medium::Medium;
use serde::{Deserialize, Serialize};

/// How the coupled system of swimmers in one fluid is solved (`[shared_fluid] solve`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SharedSolve {
    /// The direct solve up to [`AUTO_DIRECT_UP_TO`] swimmers, the iterative one above.
    #[default]
    Auto,
    /// One dense LU of the whole coupled system.
    Direct,
    /// GMRES with each swimmer's own LU as a block-diagonal preconditioner.
    Iterative,
}

/// [`SharedSolve::Auto`] solves groups of up to this many swimmers directly.
pub const AUTO_DIRECT_UP_TO: usize = 4;

/// The iterative solve's settings: its tolerance is close to the direct solve's round-off, so
/// the two give the same motions to ~1e-13 (tests/shared_fluid.rs).
pub const SHARED_GMRES: GmresConfig = GmresConfig { restart: 30, max_iterations: 200, tolerance: 1e-12 };

/// The coupled solve of swimmers in one fluid (see the module doc); keeps its buffers.
#[derive(Default)]
pub struct SharedFluid {
    /// Lab positions of the current solve's force points, swimmer by swimmer.
    force_lab: Vec<Vec<[f64; 2]>>,
    /// Lab positions of the current solve's quadrature points, swimmer by swimmer.
    quad_lab: Vec<Vec<[f64; 2]>>,
    /// `(cos, sin)` of each swimmer's heading in the current solve.
    rotations: Vec<(f64, f64)>,
    /// The two swimmers whose bodies came within reach in the last refused solve or check.
    touch: Option<(usize, usize)>,
    /// The swimmer that met the wall or the plate in the last refused solve or check.
    walled: Option<usize>,
    /// The force points' spacing along a link (from the discretization) of the current solve.
    spacing: f64,
    /// One row of cross-kernel values over a neighbour's quadrature points: `xx, xy, yx, yy`,
    /// `nq` each.
    kernel_row: Vec<f64>,
    /// How the coupled system is solved.
    solve: SharedSolve,
    /// The coupled matrix of the current solve, row-major, `K n x K n`.
    coupled: Vec<f64>,
    /// Its right-hand side, then its solution.
    rhs: Vec<f64>,
    /// The direct solve's LU buffers (for the last size solved directly).
    lu: Option<LuScratch>,
    /// The iterative solve's report of the last solve (`None` after a direct one).
    last_gmres: Option<GmresReport>,
}

/// The medium's kernel at the lab point `x` from the points `sources`, divided by `mu`,
/// written into `rows = (xx, xy, yx, yy)`. One loop per medium, so that the Stokeslet's
/// vectorizes.
fn free_kernel_row(
    medium: Medium,
    x: [f64; 2],
    sources: &[[f64; 2]],
    e2: f64,
    inv_mu: f64,
    rows: (&mut [f64], &mut [f64], &mut [f64], &mut [f64]),
) {
    let (kxx, kxy, kyx, kyy) = rows;
    let it = kxx.iter_mut().zip(kxy.iter_mut()).zip(kyx.iter_mut()).zip(kyy.iter_mut()).zip(sources);
    match medium {
        Medium::Newtonian => {
            for ((((xx, xy), yx), yy), xq) in it {
                let (sxx, sxy, syy) = plane_velocity_block(x[0] - xq[0], x[1] - xq[1], e2);
                (*xx, *xy, *yx, *yy) = (sxx * inv_mu, sxy * inv_mu, sxy * inv_mu, syy * inv_mu);
            }
        }
        Medium::Brinkman { .. } => {
            for ((((xx, xy), yx), yy), xq) in it {
                let (sxx, sxy, syy) = medium.plane_velocity_block(x[0] - xq[0], x[1] - xq[1], e2);
                (*xx, *xy, *yx, *yy) = (sxx * inv_mu, sxy * inv_mu, sxy * inv_mu, syy * inv_mu);
            }
        }
    }
}

/// `(cos, sin)` of a heading.
fn rotation(heading: f64) -> (f64, f64) {
    (heading.cos(), heading.sin())
}

/// The force points' spacing along a link.
fn force_spacing(solver: &Solver) -> f64 {
    solver.swimmer.link_length() / solver.disc.force_per_link as f64
}

fn to_lab(origin: [f64; 2], (c, s): (f64, f64), p: [f64; 2]) -> [f64; 2] {
    [origin[0] + c * p[0] - s * p[1], origin[1] + s * p[0] + c * p[1]]
}

impl SharedFluid {
    /// An empty solver (buffers grow on the first solve), [`SharedSolve::Auto`].
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty solver with the given way of solving.
    pub fn with_solve(solve: SharedSolve) -> Self {
        Self { solve, ..Self::default() }
    }

    /// The GMRES report of the last solve if it was iterative (`None` after a direct one).
    pub fn last_gmres(&self) -> Option<GmresReport> {
        self.last_gmres
    }

    /// Whether `solver` can share a fluid: no hard contact (walls, plates and loads are
    /// fine), the fast direct solve for its own block.
    pub fn accepts(solver: &Solver) -> bool {
        solver.hard_contact.rule.is_none() && matches!(solver.mode, SolveMode::Fast)
    }

    /// Whether two solvers have the same wall and plate (swimmers in one fluid share them).
    fn same_surroundings(a: &Solver, b: &Solver) -> bool {
        let (sa, sb) = (&a.surroundings, &b.surroundings);
        sa.wall.as_ref().map(|w| w.wall) == sb.wall.as_ref().map(|w| w.wall)
            && sa.obstacle.map(|o| (o.0, o.2)) == sb.obstacle.map(|o| (o.0, o.2))
    }

    /// The rigid motions (lab frame) of the swimmers `solvers[a]` with `inputs[a]`, all in one
    /// fluid. The solvers must share the body plan, discretization, viscosity and medium.
    /// Afterwards each solver holds its own forces; [`Self::add_neighbour_pressures`] gives what
    /// the others add to its vertex pressures. One failure (a non-finite or singular system)
    /// fails the whole solve, since every swimmer's motion depends on it.
    pub fn solve_motions(&mut self, solvers: &mut [&mut Solver], inputs: &[SolveInput]) -> Result<Vec<RigidMotion>> {
        let k = solvers.len();
        if k == 0 || inputs.len() != k {
            return Err(invalid("shared fluid", k, format!("needs one input per swimmer (got {})", inputs.len())));
        }
        let (n, m, nq) = (solvers[0].system_size(), solvers[0].disc.force.len(), solvers[0].disc.quad.len());
        let (mu, medium) = (solvers[0].mu, solvers[0].medium);
        let e2 = solvers[0].disc.eps * solvers[0].disc.eps;
        for (a, s) in solvers.iter().enumerate() {
            if s.system_size() != n || s.disc.quad.len() != nq || s.mu != mu || s.medium != medium {
                return Err(invalid(
                    "shared fluid",
                    format!("swimmer {a}"),
                    "swimmers in one fluid share the body plan, discretization, viscosity and medium",
                ));
            }
            if !Self::accepts(s) {
                return Err(invalid(
                    "shared fluid",
                    format!("swimmer {a}"),
                    "swimmers in one fluid need the direct solve without hard contact (at_contact = \"constrain\")",
                ));
            }
            if s.swimmer.extension().is_some() {
                return Err(invalid(
                    "shared fluid",
                    format!("swimmer {a}"),
                    "swimmers with extensible links swim alone (their coupled solve is not built)",
                ));
            }
            if !Self::same_surroundings(s, solvers[0]) {
                return Err(invalid(
                    "shared fluid",
                    format!("swimmer {a}"),
                    "swimmers in one fluid share its wall and plate",
                ));
            }
        }
        self.walled = None;
        for (a, (s, input)) in solvers.iter_mut().zip(inputs).enumerate() {
            // Stage inputs, as a lone swimmer's hot path takes them (no closure test).
            s.check_numbers(input)?;
            if let Err(e) = s.begin_solve(input) {
                if let Error::Contact(why) = e {
                    self.walled = Some(a);
                    return Err(Error::Contact(format!("its swimmer {a}: {why}")));
                }
                return Err(e);
            }
            s.assemble(input);
        }
        // Lab positions of every swimmer's points.
        self.rotations.clear();
        self.rotations.extend(inputs.iter().map(|i| rotation(i.pose.heading)));
        self.force_lab.resize(k, Vec::new());
        self.quad_lab.resize(k, Vec::new());
        for (a, (s, input)) in solvers.iter().zip(inputs).enumerate() {
            let (o, r) = ([input.pose.x, input.pose.y], self.rotations[a]);
            self.force_lab[a].clear();
            self.force_lab[a].extend(s.geometry.xf.iter().map(|&p| to_lab(o, r, p)));
            self.quad_lab[a].clear();
            self.quad_lab[a].extend(s.geometry.xq.iter().map(|&p| to_lab(o, r, p)));
        }
        self.spacing = force_spacing(solvers[0]);
        self.refuse_touching()?;
        let size = k * n;
        self.coupled.clear();
        self.coupled.resize(size * size, 0.0);
        self.rhs.clear();
        for (a, s) in solvers.iter().enumerate() {
            for r in 0..n {
                let row = (a * n + r) * size + a * n;
                self.coupled[row..row + n].copy_from_slice(&s.system.matrix[r * n..(r + 1) * n]);
            }
            self.rhs.extend_from_slice(&s.system.rhs);
        }
        self.kernel_row.resize(4 * nq, 0.0);
        let inv_mu = 1.0 / mu;
        let disc = &solvers[0].disc;
        for a in 0..k {
            let (ca, sa) = self.rotations[a];
            for b in (0..k).filter(|&b| b != a) {
                let (cb, sb) = self.rotations[b];
                let images = &solvers[b].images;
                for i in 0..m {
                    let x = self.force_lab[a][i];
                    let (kxx, rest) = self.kernel_row.split_at_mut(nq);
                    let (kxy, rest) = rest.split_at_mut(nq);
                    let (kyx, kyy) = rest.split_at_mut(nq);
                    free_kernel_row(
                        medium,
                        x,
                        &self.quad_lab[b],
                        e2,
                        inv_mu,
                        (&mut *kxx, &mut *kxy, &mut *kyx, &mut *kyy),
                    );
                    // b's forces have their images in b's planes.
                    for (p, plane) in images.planes.iter().enumerate() {
                        let (sx, sy) = (&images.src_x[p * nq..(p + 1) * nq], &images.src_y[p * nq..(p + 1) * nq]);
                        add_image_row(plane, x, sx, sy, e2, inv_mu, (&mut *kxx, &mut *kxy, &mut *kyx, &mut *kyy));
                    }
                    for j in 0..m {
                        let (mut bxx, mut bxy, mut byx, mut byy) = (0.0, 0.0, 0.0, 0.0);
                        for &(q, w) in &disc.members[disc.member_start[j]..disc.member_start[j + 1]] {
                            bxx += kxx[q] * w;
                            bxy += kxy[q] * w;
                            byx += kyx[q] * w;
                            byy += kyy[q] * w;
                        }
                        // R_a^T B R_b: b's body-frame force to a's body-frame velocity.
                        let (m00, m01) = (bxx * cb + bxy * sb, -bxx * sb + bxy * cb);
                        let (m10, m11) = (byx * cb + byy * sb, -byx * sb + byy * cb);
                        let at = (a * n + 2 * i) * size + b * n + 2 * j;
                        self.coupled[at] = ca * m00 + sa * m10;
                        self.coupled[at + 1] = ca * m01 + sa * m11;
                        self.coupled[at + size] = -sa * m00 + ca * m10;
                        self.coupled[at + size + 1] = -sa * m01 + ca * m11;
                    }
                }
            }
        }
        let iterative = match self.solve {
            SharedSolve::Direct => false,
            SharedSolve::Iterative => true,
            SharedSolve::Auto => k > AUTO_DIRECT_UP_TO,
        };
        self.last_gmres = None;
        let solved = iterative && self.solve_iterative(solvers, n)?;
        if !solved {
            self.solve_direct(k)?;
        }
        if self.rhs.iter().any(|v| !v.is_finite()) {
            return Err(Error::SolveFailed(format!("the coupled Stokeslet system of {k} swimmers is singular")));
        }
        let mut motions = Vec::with_capacity(k);
        for (a, (s, input)) in solvers.iter_mut().zip(inputs).enumerate() {
            s.system.rhs.copy_from_slice(&self.rhs[a * n..(a + 1) * n]);
            motions.push(s.end_solve(input)?);
        }
        Ok(motions)
    }

    /// Solves the coupled system (`coupled`, `rhs`) by one dense LU, in place.
    fn solve_direct(&mut self, k: usize) -> Result<()> {
        let size = self.rhs.len();
        let lu = match &mut self.lu {
            Some(lu) if lu.size() == size => lu,
            slot => slot.insert(LuScratch::new(size)),
        };
        lu.factor(&mut self.coupled).map_err(|pivot| {
            Error::SolveFailed(format!("the coupled Stokeslet system of {k} swimmers is singular (pivot {pivot:e})"))
        })?;
        lu.solve(&self.coupled, &mut self.rhs);
        Ok(())
    }

    /// Solves the coupled system by GMRES with each swimmer's own LU as the preconditioner,
    /// from the swimmers' solutions alone; `Ok(false)` when [`SharedSolve::Auto`] should fall
    /// back to the direct solve (not converged), an error when the iterative solve was asked for.
    fn solve_iterative(&mut self, solvers: &mut [&mut Solver], n: usize) -> Result<bool> {
        // Each swimmer's own factorization (in its solver's matrix; the coupled matrix keeps a
        // copy of the block), and its solution alone as the start.
        let mut x = vec![0.0; self.rhs.len()];
        for (a, s) in solvers.iter_mut().enumerate() {
            s.factor_and_solve()?;
            x[a * n..(a + 1) * n].copy_from_slice(&s.system.rhs);
        }
        let coupled = &self.coupled;
        let report = gmres_with(
            |v, out| matvec(coupled, v, out),
            |v| {
                for (s, block) in solvers.iter_mut().zip(v.chunks_exact_mut(n)) {
                    s.lu.solve(&s.system.matrix, block);
                }
            },
            &self.rhs,
            &mut x,
            &SHARED_GMRES,
        );
        self.last_gmres = Some(report);
        if report.converged && report.residual.is_finite() {
            self.rhs.copy_from_slice(&x);
            return Ok(true);
        }
        if self.solve == SharedSolve::Auto {
            return Ok(false);
        }
        Err(Error::SolveFailed(format!(
            "the coupled Stokeslet system of {} swimmers: GMRES reached relative residual {:.3e} after {} \
             iterations (tolerance {:.1e}); `solve = \"direct\"` under [shared_fluid] solves it by LU",
            solvers.len(),
            report.residual,
            report.iterations,
            SHARED_GMRES.tolerance
        )))
    }

    /// There is no contact force between swimmers: two whose force points come within two
    /// force-point spacings count as touching, and the solve is refused ([`Error::Contact`],
    /// naming both; [`Self::touching`]).
    fn refuse_touching(&mut self) -> Result<()> {
        self.touch = None;
        // Within two spacings (0.05 L for the paper's chain) bodies count as touching: a
        // substep moves a tip by up to Omega_hat L dt (0.02 L), so a smaller reach could be
        // jumped over between two checks.
        let reach2 = 4.0 * self.spacing * self.spacing;
        for a in 0..self.force_lab.len() {
            for b in a + 1..self.force_lab.len() {
                for p in &self.force_lab[a] {
                    if let Some(q) =
                        self.force_lab[b].iter().find(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) < reach2)
                    {
                        self.touch = Some((a, b));
                        return Err(Error::Contact(format!(
                            "its swimmers {a} and {b} touch near ({:.4}, {:.4})",
                            0.5 * (p[0] + q[0]),
                            0.5 * (p[1] + q[1])
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// The two swimmers (numbered within the group) whose bodies came within reach in the last
    /// refused solve or [`Self::check_apart`].
    pub fn touching(&self) -> Option<(usize, usize)> {
        self.touch
    }

    /// The swimmer (numbered within the group) that met the wall or the plate in the last
    /// refused solve or [`Self::check_apart`].
    pub fn at_wall(&self) -> Option<usize> {
        self.walled
    }

    /// Refuses (as [`Self::solve_motions`] does at each solve) states in which two bodies are
    /// within reach, or a body meets the wall or the plate: the check at the end of a step.
    pub fn check_apart(&mut self, solvers: &mut [&mut Solver], states: &[(super::Pose, &[f64])]) -> Result<()> {
        self.force_lab.resize(solvers.len(), Vec::new());
        if let Some(first) = solvers.first() {
            self.spacing = force_spacing(first);
        }
        self.walled = None;
        for (a, (s, (pose, theta))) in solvers.iter_mut().zip(states).enumerate() {
            if let Some(why) = s.contact(*pose, theta) {
                self.touch = None;
                self.walled = Some(a);
                return Err(Error::Contact(format!("its swimmer {a}: {why}")));
            }
            let zero = vec![0.0; theta.len()];
            s.place(theta, &zero);
            let (o, r) = ([pose.x, pose.y], rotation(pose.heading));
            self.force_lab[a].clear();
            self.force_lab[a].extend(s.geometry.xf.iter().map(|&p| to_lab(o, r, p)));
        }
        self.refuse_touching()
    }

    /// What the other swimmers' forces add to swimmer `a`'s vertex pressures after
    /// [`Self::solve_motions`] (the order of [`Solver::vertex_pressures`]), added into `out`.
    pub fn add_neighbour_pressures(&self, solvers: &[&Solver], a: usize, out: &mut [f64]) {
        let sa = solvers[a];
        let e2 = sa.disc.eps * sa.disc.eps;
        for (o, &i) in out.iter_mut().zip(&sa.disc.vertex_points) {
            let x = self.force_lab[a][i];
            for (b, sb) in solvers.iter().enumerate().filter(|&(b, _)| b != a) {
                let (c, s) = self.rotations[b];
                for (xq, f) in self.quad_lab[b].iter().zip(&sb.system.quad_force) {
                    let fl = [c * f[0] - s * f[1], s * f[0] + c * f[1]];
                    let (px, py) = sa.medium.plane_pressure_row(x[0] - xq[0], x[1] - xq[1], e2);
                    *o += px * fl[0] + py * fl[1];
                }
            }
        }
    }

    /// Swimmer `b`'s quadrature points and the forces they carry, lab frame, after
    /// [`Self::solve_motions`].
    pub fn lab_forces(&self, solvers: &[&Solver], b: usize) -> Vec<([f64; 2], [f64; 2])> {
        let (c, s) = self.rotations[b];
        self.quad_lab[b]
            .iter()
            .zip(&solvers[b].system.quad_force)
            .map(|(&x, f)| (x, [c * f[0] - s * f[1], s * f[0] + c * f[1]]))
            .collect()
    }
}
