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
//! The coupled system is solved by one dense LU (`faer`, partial pivoting) of size `K n`. The
//! medium's kernel is used for the cross blocks as for the own ones. Walls, plates and hard
//! contact are not coupled here (their image systems and contact forces are per swimmer):
//! swimmers with them are refused. There is no contact force between swimmers: bodies that
//! come within reach (force points closer than two spacings) fail the solve with
//! [`Error::Contact`], and [`SharedFluid::touching`] says which two (the stepping then refuses
//! their strokes, as strokes into a wall are refused).

use super::{RigidMotion, SolveInput, SolveMode, Solver};
use crate::error::{Error, Result, invalid};
use faer::linalg::solvers::Solve;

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
    /// The force points' spacing along a link (from the discretization) of the current solve.
    spacing: f64,
    /// One row of cross-kernel values over a neighbour's quadrature points (`xx, xy, yy`).
    kernel_row: Vec<[f64; 3]>,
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
    /// An empty solver (buffers grow on the first solve).
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether `solver` can share a fluid: free space (no wall, no plate, no hard contact; a
    /// constant load is fine), the direct solve.
    pub fn accepts(solver: &Solver) -> bool {
        let s = &solver.surroundings;
        s.wall.is_none()
            && s.obstacle.is_none()
            && solver.hard_contact.rule.is_none()
            && matches!(solver.mode, SolveMode::Fast)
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
                    "a shared fluid is free space with the direct solve (no wall, plate or hard contact)",
                ));
            }
        }
        for (s, input) in solvers.iter_mut().zip(inputs) {
            s.check_input(input)?;
            s.begin_solve(input)?;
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
        let mut big = faer::Mat::<f64>::zeros(size, size);
        let mut rhs = faer::Mat::<f64>::zeros(size, 1);
        for (a, s) in solvers.iter().enumerate() {
            for r in 0..n {
                for c in 0..n {
                    big[(a * n + r, a * n + c)] = s.system.matrix[r * n + c];
                }
                rhs[(a * n + r, 0)] = s.system.rhs[r];
            }
        }
        self.kernel_row.resize(nq, [0.0; 3]);
        let inv_mu = 1.0 / mu;
        let disc = &solvers[0].disc;
        for a in 0..k {
            let (ca, sa) = self.rotations[a];
            for b in (0..k).filter(|&b| b != a) {
                let (cb, sb) = self.rotations[b];
                for i in 0..m {
                    let x = self.force_lab[a][i];
                    for (kq, xq) in self.kernel_row.iter_mut().zip(&self.quad_lab[b]) {
                        let (sxx, sxy, syy) = medium.plane_velocity_block(x[0] - xq[0], x[1] - xq[1], e2);
                        *kq = [sxx * inv_mu, sxy * inv_mu, syy * inv_mu];
                    }
                    for j in 0..m {
                        let (mut bxx, mut bxy, mut byy) = (0.0, 0.0, 0.0);
                        for &(q, w) in &disc.members[disc.member_start[j]..disc.member_start[j + 1]] {
                            let kq = self.kernel_row[q];
                            bxx += kq[0] * w;
                            bxy += kq[1] * w;
                            byy += kq[2] * w;
                        }
                        // R_a^T B R_b: b's body-frame force to a's body-frame velocity.
                        let (m00, m01) = (bxx * cb + bxy * sb, -bxx * sb + bxy * cb);
                        let (m10, m11) = (bxy * cb + byy * sb, -bxy * sb + byy * cb);
                        let (row, col) = (a * n + 2 * i, b * n + 2 * j);
                        big[(row, col)] = ca * m00 + sa * m10;
                        big[(row, col + 1)] = ca * m01 + sa * m11;
                        big[(row + 1, col)] = -sa * m00 + ca * m10;
                        big[(row + 1, col + 1)] = -sa * m01 + ca * m11;
                    }
                }
            }
        }
        big.partial_piv_lu().solve_in_place(&mut rhs);
        if (0..size).any(|r| !rhs[(r, 0)].is_finite()) {
            return Err(Error::SolveFailed(format!("the coupled Stokeslet system of {k} swimmers is singular")));
        }
        let mut motions = Vec::with_capacity(k);
        for (a, (s, input)) in solvers.iter_mut().zip(inputs).enumerate() {
            for r in 0..n {
                s.system.rhs[r] = rhs[(a * n + r, 0)];
            }
            motions.push(s.end_solve(input)?);
        }
        Ok(motions)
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

    /// Refuses (as [`Self::solve_motions`] does at each solve) states in which two bodies are
    /// within reach: the check at the end of a step.
    pub fn check_apart(&mut self, solvers: &mut [&mut Solver], states: &[(super::Pose, &[f64])]) -> Result<()> {
        self.force_lab.resize(solvers.len(), Vec::new());
        if let Some(first) = solvers.first() {
            self.spacing = force_spacing(first);
        }
        for (a, (s, (pose, theta))) in solvers.iter_mut().zip(states).enumerate() {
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
