//! Contact with the wall and the obstacle: the check that every vertex is in the fluid, the
//! steric force and the load on the balance rows, and the hard contact's linear
//! complementarity problem in the body's mobility.

use super::{SolveInput, Solver, WallSetup};
use crate::error::{Error, Result};
use crate::sim::stokes::wall::PlateObstacle;
use crate::sim::swimmer::{Pose, ShapeHold};

/// Hard contact ([`Solver::set_hard_contact`]): the distance from a wall within which a
/// vertex may not move into it, the largest normal force a wall exerts at one vertex
/// (units `mu Omega_hat L^2`; a stroke that would need more is refused), and with
/// `compliance` the hinges' compliance to the wall forces (the `comply` rule).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HardContact {
    /// Reach (units of length).
    pub reach: f64,
    /// Largest contact force per vertex.
    pub max_force: f64,
    /// `None`: the stroke is kinematic (`constrain`). `Some(c)`: the contact forces also turn
    /// the hinges (and stretch extensible links), the shape rates becoming `r + c P J^T
    /// lambda` (`J` the contacts' normal velocities' derivatives by the shape rates, fluid
    /// response included; `P` keeps a ring closed), units rate per force and length.
    pub compliance: Option<f64>,
}

impl HardContact {
    /// Checks the settings (all positive and finite).
    pub fn validate(&self) -> Result<()> {
        crate::error::check_positive("null_rule.contact_reach", self.reach)?;
        crate::error::check_positive("null_rule.contact_force", self.max_force)?;
        if let Some(c) = self.compliance {
            crate::error::check_positive("null_rule.contact_compliance", c)?;
        }
        Ok(())
    }
}

/// The complementarity problem of [`contact_forces`] for a positive definite `A` of any
/// rank (the compliant contact, where more than 3 contacts may carry force), by projected
/// Gauss-Seidel to a relative accuracy of 1e-12, or `None` when a diagonal entry is not
/// positive or the sweeps do not converge.
fn contact_forces_gauss_seidel(a: &[f64], w0: &[f64]) -> Option<Vec<f64>> {
    let k = w0.len();
    if (0..k).any(|i| a[i * k + i].is_nan() || a[i * k + i] <= 0.0) {
        return None;
    }
    let scale = w0.iter().fold(0.0f64, |acc, w| acc.max(w.abs()));
    let mut lambda = vec![0.0; k];
    for _ in 0..20_000 {
        let mut change = 0.0f64;
        for i in 0..k {
            let w: f64 = w0[i] + (0..k).map(|j| a[i * k + j] * lambda[j]).sum::<f64>();
            let next = (lambda[i] - w / a[i * k + i]).max(0.0);
            change = change.max((next - lambda[i]).abs() * a[i * k + i]);
            lambda[i] = next;
        }
        if change <= 1e-12 * scale {
            return lambda.iter().all(|l| l.is_finite()).then_some(lambda);
        }
    }
    None
}

/// The contact forces `lambda >= 0` with `w = w0 + A lambda >= 0` and `lambda_i w_i = 0`, for
/// the `k x k` row-major `A = G^T M G` of contacts acting on a rigid body through its 3x3
/// mobility `M` (symmetric positive definite), or `None` when there are none (no rigid motion
/// keeps every `w_i >= 0`). These are the optimality conditions of the rigid motion nearest,
/// in the `M^-1` norm, to the unconstrained one among those keeping every contact from
/// closing in: a strictly convex problem in 3 unknowns, whose solution needs at most 3
/// linearly independent active contacts (Caratheodory), so trying the active sets of size 0
/// to 3 in turn finds it exactly, in `O(k^3)` small solves for the few vertices in reach.
fn contact_forces(a: &[f64], w0: &[f64]) -> Option<Vec<f64>> {
    let k = w0.len();
    let scale = w0.iter().fold(0.0f64, |acc, w| acc.max(w.abs()));
    let tol = 1e-9 * scale;
    if w0.iter().all(|&w| w >= -tol) {
        return Some(vec![0.0; k]);
    }
    let mut lambda = vec![0.0; k];
    let mut try_set = |set: &[usize]| -> bool {
        let n = set.len();
        let sub = nalgebra::DMatrix::from_fn(n, n, |i, j| a[set[i] * k + set[j]]);
        let diag = (0..n).map(|i| sub[(i, i)]).product::<f64>();
        if diag.is_nan() || diag <= 0.0 || sub.determinant().abs() <= 1e-10 * diag {
            return false;
        }
        let rhs = nalgebra::DVector::from_fn(n, |i, _| -w0[set[i]]);
        let Some(x) = sub.lu().solve(&rhs) else { return false };
        let big = x.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        if x.iter().any(|&v| v < -1e-9 * big) {
            return false;
        }
        lambda.iter_mut().for_each(|l| *l = 0.0);
        for (i, &c) in set.iter().enumerate() {
            lambda[c] = x[i].max(0.0);
        }
        (0..k).all(|i| w0[i] + (0..k).map(|j| a[i * k + j] * lambda[j]).sum::<f64>() >= -tol)
    };
    for i in 0..k {
        if try_set(&[i]) {
            return Some(lambda);
        }
    }
    for i in 0..k {
        for j in i + 1..k {
            if try_set(&[i, j]) {
                return Some(lambda);
            }
        }
    }
    for i in 0..k {
        for j in i + 1..k {
            for l in j + 1..k {
                if try_set(&[i, j, l]) {
                    return Some(lambda);
                }
            }
        }
    }
    None
}

/// The hard contact's setting and work buffers.
pub(super) struct HardContactState {
    /// The reach within which vertices may not move into a wall, and the largest force, if set.
    pub(super) rule: Option<HardContact>,
    /// The solution of the system without contact forces.
    pub(super) free_solution: Vec<f64>,
    /// The solutions for unit body-frame loads (force x, force y, torque).
    pub(super) unit_responses: [Vec<f64>; 3],
    /// With compliance: the solutions for unit shape rates (no flow, no load), one per rate.
    pub(super) rate_responses: Vec<Vec<f64>>,
    /// With compliance: the shape rates of the last solve when its contact forces changed
    /// them (taken by the stepper, [`Solver::take_complied_rates`]).
    pub(super) complied_rates: Option<Vec<f64>>,
    /// With compliance: the angles and gaps the walls may not bend ([`Solver::set_yield_hold`]).
    pub(super) yield_hold: Option<ShapeHold>,
}

impl HardContactState {
    /// Off, with empty buffers (they grow at the first contact).
    pub(super) fn new() -> Self {
        Self {
            rule: None,
            free_solution: Vec::new(),
            unit_responses: [Vec::new(), Vec::new(), Vec::new()],
            rate_responses: Vec::new(),
            complied_rates: None,
            yield_hold: None,
        }
    }
}

impl Solver {
    /// Why vertex `k` at lab position `p` is in contact (on or below the wall, on or inside
    /// the obstacle, or not a number), or `None` when it is in the fluid.
    pub(super) fn vertex_contact(&self, k: usize, p: [f64; 2]) -> Option<String> {
        if let Some(w) = &self.surroundings.wall
            && w.wall.reached(p)
        {
            return Some(format!(
                "vertex {k} is at distance {:.3e} from the wall y = {}: the body has reached the wall",
                w.wall.distance(p),
                w.wall.y
            ));
        }
        if let Some((plate, _, _)) = &self.surroundings.obstacle
            && plate.reached(p)
        {
            return Some(format!(
                "vertex {k} at ({:.4}, {:.4}) is inside the plate: the body has reached the obstacle",
                p[0], p[1]
            ));
        }
        None
    }

    /// Why the swimmer of pose `pose` and shape `theta` touches the wall or the obstacle (the
    /// first vertex in contact), or `None` when every vertex is in the fluid. What
    /// [`Self::solve_motion`] refuses with [`Error::Contact`].
    pub fn contact(&self, pose: Pose, theta: &[f64]) -> Option<String> {
        if self.surroundings.wall.is_none() && self.surroundings.obstacle.is_none() {
            return None;
        }
        self.swimmer.vertices(pose, theta).into_iter().enumerate().find_map(|(k, p)| self.vertex_contact(k, p))
    }

    /// The external force (body frame) and torque about vertex 0 on the body: the steric
    /// force at the vertices within the cutoff, along the wall normal into the fluid, plus
    /// the load. Needs [`Self::place`] first.
    pub(super) fn external_load_body(&self, input: &SolveInput) -> [f64; 3] {
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        let mut out = [0.0; 3];
        // The force f along the lab normal n at body-frame vertex v: R^T (f n) in the body frame,
        // and its torque about vertex 0.
        let mut push = |v: [f64; 2], n: [f64; 2], f: f64| {
            let fb = [(c * n[0] + s * n[1]) * f, (c * n[1] - s * n[0]) * f];
            out[0] += fb[0];
            out[1] += fb[1];
            out[2] += v[0] * fb[1] - v[1] * fb[0];
        };
        if let Some(WallSetup { wall, steric: Some(st), .. }) = &self.surroundings.wall {
            for (v, p) in self.lab_vertices(input.pose) {
                let f = st.force(wall.distance(p));
                if f != 0.0 {
                    push(v, wall.normal(), f);
                }
            }
        }
        if let Some((plate, st, _)) = &self.surroundings.obstacle {
            for (k, (v, p)) in self.lab_vertices(input.pose).enumerate() {
                let Some((d, n)) = self.plate_near_within(plate, k, p, st.cutoff) else { continue };
                let f = st.force(d);
                if f != 0.0 && f.is_finite() {
                    push(v, n, f);
                }
            }
        }
        if let Some((f, t)) = self.surroundings.load {
            out[0] += c * f[0] + s * f[1];
            out[1] += c * f[1] - s * f[0];
            out[2] += t;
        }
        out
    }

    /// The plate's signed distance and normal at vertex `k` (lab position `p`), or `None` when
    /// its bounding box is `range` or more away (cheap rejection); taken from this solve's
    /// image-plane search where there was one.
    fn plate_near_within(&self, plate: &PlateObstacle, k: usize, p: [f64; 2], range: f64) -> Option<(f64, [f64; 2])> {
        if plate.box_distance(p) >= range {
            return None;
        }
        Some(self.images.plate_near.get(k).map_or_else(|| plate.distance(p), |near| near.1))
    }

    /// The hard contact (after a solve): the vertices within `reach` of the wall or the
    /// obstacle whose velocity points into it get normal contact forces `lambda_i >= 0` such
    /// that none of them moves into it any more and a force acts only where the vertex then
    /// slides (`lambda_i w_i = 0`): a linear complementarity problem in the body's 3x3
    /// mobility (three more solves with the factored system, [`Self::solve_factored`]), solved exactly
    /// ([`contact_forces`]). The solution and the external load are updated; when no rigid motion
    /// keeps them out (the stroke wedges the body between the walls) the solve is an
    /// [`Error::Contact`], so that the stroke is refused.
    pub(super) fn constrain_contacts(&mut self, input: &SolveInput, contact: HardContact) -> Result<()> {
        let reach = contact.reach;
        let m = self.disc.force.len();
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        // Per vertex in reach: its index, the generalized direction G = (n, v x n) of a unit
        // normal force (body frame, torque about vertex 0) and its deformation velocity's
        // normal part.
        let mut active: Vec<(usize, [f64; 3], f64)> = Vec::new();
        let mut add = |k: usize, v: [f64; 2], vs: [f64; 2], nl: [f64; 2]| {
            let nb = [c * nl[0] + s * nl[1], c * nl[1] - s * nl[0]];
            active.push((k, [nb[0], nb[1], v[0] * nb[1] - v[1] * nb[0]], nb[0] * vs[0] + nb[1] * vs[1]));
        };
        for (k, (v, p)) in self.lab_vertices(input.pose).enumerate() {
            if let Some(w) = &self.surroundings.wall
                && w.wall.distance(p) < reach
            {
                add(k, v, self.geometry.vstart[k], w.wall.normal());
            }
            if let Some((plate, _, _)) = &self.surroundings.obstacle
                && let Some((d, n)) = self.plate_near_within(plate, k, p, reach)
                && d < reach
            {
                add(k, v, self.geometry.vstart[k], n);
            }
        }
        if active.is_empty() {
            return Ok(());
        }
        let motion = [self.system.rhs[2 * m], self.system.rhs[2 * m + 1], self.system.rhs[2 * m + 2]];
        let dot3 = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let w0: Vec<f64> = active.iter().map(|(_, g, vs)| dot3(g, &motion) + vs).collect();
        if w0.iter().all(|&w| w >= 0.0) {
            return Ok(());
        }
        // The mobility: the rigid motion's response to unit body-frame loads.
        let n = self.system.rhs.len();
        self.hard_contact.free_solution.clone_from(&self.system.rhs);
        let mut cols = std::mem::take(&mut self.hard_contact.unit_responses);
        let mut mob = [[0.0; 3]; 3];
        for (j, col) in cols.iter_mut().enumerate() {
            col.clear();
            col.resize(n, 0.0);
            col[2 * m + j] = 1.0;
            let solved = self.solve_factored(col, false);
            if let Err(e) = solved {
                self.hard_contact.unit_responses = cols;
                return Err(e);
            }
            for (a, row) in mob.iter_mut().enumerate() {
                row[j] = col[2 * m + a];
            }
        }
        let mg: Vec<[f64; 3]> =
            active.iter().map(|(_, g, _)| [dot3(&mob[0], g), dot3(&mob[1], g), dot3(&mob[2], g)]).collect();
        let k = active.len();
        let mut a: Vec<f64> = (0..k * k).map(|ij| dot3(&active[ij / k].1, &mg[ij % k])).collect();
        // With compliant hinges: each contact's normal velocity per unit shape rate (the
        // rigid motion's response through the fluid, plus the vertex's own deformation
        // velocity), kept tangent to a ring's closure; the hinges' yield adds c J P J^T to A.
        let compliance = contact.compliance.map(|c| {
            let jac = self.contact_rate_jacobian(input, &active);
            for i in 0..k {
                for j in 0..k {
                    a[i * k + j] += c * jac[i].iter().zip(&jac[j]).map(|(x, y)| x * y).sum::<f64>();
                }
            }
            (c, jac)
        });
        let forces = if compliance.is_some() { contact_forces_gauss_seidel(&a, &w0) } else { contact_forces(&a, &w0) };
        let Some(lambda) = forces else {
            self.hard_contact.unit_responses = cols;
            let (k, w) =
                active.iter().zip(&w0).fold((0, f64::INFINITY), |acc, (v, &w)| if w < acc.1 { (v.0, w) } else { acc });
            return Err(Error::Contact(format!(
                "vertex {k} would move into a wall at {w:.3e}: no rigid motion keeps the vertices in contact out (the stroke wedges the body)"
            )));
        };
        if let Some((i, l)) = lambda.iter().enumerate().find(|(_, l)| **l > contact.max_force) {
            self.hard_contact.unit_responses = cols;
            return Err(Error::Contact(format!(
                "vertex {} would need a contact force {l:.3e}, more than the walls exert ({:.3e}), to stay out of them",
                active[i].0, contact.max_force
            )));
        }
        let mut load = [0.0; 3];
        for (l, (_, g, _)) in lambda.iter().zip(&active) {
            for (acc, gi) in load.iter_mut().zip(g) {
                *acc += l * gi;
            }
        }
        for (i, x) in self.system.rhs.iter_mut().enumerate() {
            *x =
                self.hard_contact.free_solution[i] + load[0] * cols[0][i] + load[1] * cols[1][i] + load[2] * cols[2][i];
        }
        for (e, l) in self.system.external.iter_mut().zip(load) {
            *e += l;
        }
        self.hard_contact.unit_responses = cols;
        if let Some((c, jac)) = compliance {
            // The hinges yield: delta = c (J P)^T lambda (the rows are already P-projected),
            // and the solution is linear in the rates.
            let shape = input.rates.len();
            let delta: Vec<f64> =
                (0..shape).map(|j| c * lambda.iter().zip(&jac).map(|(l, row)| l * row[j]).sum::<f64>()).collect();
            for (d, col) in delta.iter().zip(&self.hard_contact.rate_responses) {
                for (x, v) in self.system.rhs.iter_mut().zip(col) {
                    *x += d * v;
                }
            }
            let rates: Vec<f64> = input.rates.iter().zip(&delta).map(|(r, d)| r + d).collect();
            // The geometry's deformation velocities follow the rates taken.
            self.place(input.theta, &rates);
            self.hard_contact.complied_rates = Some(rates);
        }
        Ok(())
    }

    /// For the compliant contact: the `k x shape` derivatives of the active contacts' normal
    /// velocities by the shape rates, each row projected onto the rates that keep a ring
    /// closed (and the yield hold's angles and gaps, if set); the solutions for unit rates are left in `rate_responses`. One more
    /// back-substitution of the factored system per shape rate; the geometry is placed for
    /// `input.rates` again afterwards.
    fn contact_rate_jacobian(&mut self, input: &SolveInput, active: &[(usize, [f64; 3], f64)]) -> Vec<Vec<f64>> {
        let shape = input.rates.len();
        let m = self.disc.force.len();
        let n = self.system.rhs.len();
        let mut responses = std::mem::take(&mut self.hard_contact.rate_responses);
        responses.resize_with(shape, Vec::new);
        let mut jac = vec![vec![0.0; shape]; active.len()];
        let mut unit = vec![0.0; shape];
        for j in 0..shape {
            unit.fill(0.0);
            unit[j] = 1.0;
            self.place(input.theta, &unit);
            let col = &mut responses[j];
            col.clear();
            col.resize(n, 0.0);
            for i in 0..m {
                let p = self.disc.force[i];
                let u = self.deformation_velocity(p.link, p.s);
                (col[2 * i], col[2 * i + 1]) = (u[0], u[1]);
            }
            // A singular system was refused by the first solve; keep the rows finite anyway.
            if self.solve_factored(col, false).is_err() {
                col.fill(0.0);
            }
            let motion = [col[2 * m], col[2 * m + 1], col[2 * m + 2]];
            for (row, (k, g, _)) in jac.iter_mut().zip(active) {
                let nb = [g[0], g[1]];
                let vs = self.geometry.vstart[*k];
                row[j] = g[0] * motion[0] + g[1] * motion[1] + g[2] * motion[2] + nb[0] * vs[0] + nb[1] * vs[1];
            }
        }
        self.hard_contact.rate_responses = responses;
        for row in &mut jac {
            match &self.hard_contact.yield_hold {
                Some(hold) => self.swimmer.held_tangent(input.theta, hold, row),
                None => self.swimmer.closure_tangent(input.theta, row),
            }
        }
        // Back to the stroke's own rates, so that a refused solve leaves the geometry as placed.
        self.place(input.theta, input.rates);
        jac
    }

    /// With compliance: the angles and gaps that the contact forces may not change (`None`:
    /// only a ring's closure), until set again. The stepper holds what the stroke holds (the
    /// `stop` rule) and what the walls would otherwise bend past the shape rules.
    pub fn set_yield_hold(&mut self, hold: Option<ShapeHold>) {
        self.hard_contact.yield_hold = hold.filter(|h| !h.is_empty());
    }

    /// The shape rates the last solve's compliant contact forces made of the stroke's, if they
    /// changed them (cleared by taking).
    pub fn take_complied_rates(&mut self) -> Option<Vec<f64>> {
        self.hard_contact.complied_rates.take()
    }
}

#[cfg(test)]
mod tests {
    use super::{HardContact, contact_forces};

    /// A small seeded generator (splitmix64), so the random problems are the same every run.
    struct Rng(u64);

    impl Rng {
        /// Uniform in `[-1, 1)`.
        fn signed(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            2.0 * (z >> 11) as f64 / (1u64 << 53) as f64 - 1.0
        }
    }

    /// `w = w0 + A lambda` for the row-major `k x k` matrix `a`.
    fn velocities(a: &[f64], w0: &[f64], lambda: &[f64]) -> Vec<f64> {
        let k = w0.len();
        (0..k).map(|i| w0[i] + (0..k).map(|j| a[i * k + j] * lambda[j]).sum::<f64>()).collect()
    }

    /// Asserts the complementarity conditions `lambda >= 0`, `w >= 0`, `lambda . w = 0` within
    /// `tol` (relative to the size of `w0` and of `lambda`).
    fn assert_complementary(a: &[f64], w0: &[f64], lambda: &[f64], tol: f64) {
        let w = velocities(a, w0, lambda);
        let scale = w0.iter().chain(lambda).fold(1.0f64, |acc, v| acc.max(v.abs()));
        for i in 0..w0.len() {
            assert!(lambda[i] >= 0.0, "lambda_{i} = {} < 0 (w0 {w0:?}, a {a:?})", lambda[i]);
            assert!(w[i] >= -tol * scale, "w_{i} = {:e} < 0 (lambda {lambda:?}, w0 {w0:?}, a {a:?})", w[i]);
            assert!(
                (lambda[i] * w[i]).abs() <= tol * scale * scale,
                "lambda_{i} w_{i} = {:e} (lambda {lambda:?}, w {w:?})",
                lambda[i] * w[i]
            );
        }
    }

    /// A random symmetric positive definite `k x k` matrix, `B^T B + I / 2`, row-major.
    fn random_spd(rng: &mut Rng, k: usize) -> Vec<f64> {
        let b: Vec<f64> = (0..k * k).map(|_| rng.signed()).collect();
        (0..k * k)
            .map(|ij| {
                let (i, j) = (ij / k, ij % k);
                (0..k).map(|r| b[r * k + i] * b[r * k + j]).sum::<f64>() + if i == j { 0.5 } else { 0.0 }
            })
            .collect()
    }

    /// The LCP solved by projected Gauss-Seidel (converges for a symmetric positive definite
    /// matrix): an independent method to compare the active-set search with.
    fn projected_gauss_seidel(a: &[f64], w0: &[f64]) -> Vec<f64> {
        let k = w0.len();
        let mut lambda = vec![0.0; k];
        for _ in 0..20_000 {
            for i in 0..k {
                let w: f64 = w0[i] + (0..k).map(|j| a[i * k + j] * lambda[j]).sum::<f64>();
                lambda[i] = (lambda[i] - w / a[i * k + i]).max(0.0);
            }
        }
        lambda
    }

    fn assert_close(got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= tol * (1.0 + w.abs()), "got {got:?}, want {want:?}");
        }
    }

    #[test]
    fn one_contact_by_hand() {
        // 2 lambda - 4 = 0.
        let lambda = contact_forces(&[2.0], &[-4.0]).unwrap();
        assert_close(&lambda, &[2.0], 1e-14);
    }

    #[test]
    fn two_coupled_contacts_by_hand() {
        // Both active: [[2, -1], [-1, 2]] lambda = (2, -0.5), so lambda = (7/6, 1/3); neither
        // alone keeps the other out (contact 0 alone: w_1 = 0.5 - 1 < 0; contact 1 alone
        // would pull).
        let a = [2.0, -1.0, -1.0, 2.0];
        let lambda = contact_forces(&a, &[-2.0, 0.5]).unwrap();
        assert_close(&lambda, &[7.0 / 6.0, 1.0 / 3.0], 1e-14);
        assert_close(&velocities(&a, &[-2.0, 0.5], &lambda), &[0.0, 0.0], 1e-14);
    }

    #[test]
    fn a_contact_that_opens_carries_no_force() {
        // Contact 0 alone: lambda_0 = 1, and contact 1 then opens at w_1 = 4 + 1 = 5.
        let a = [2.0, 1.0, 1.0, 2.0];
        let lambda = contact_forces(&a, &[-2.0, 4.0]).unwrap();
        assert_close(&lambda, &[1.0, 0.0], 1e-14);
        assert_close(&velocities(&a, &[-2.0, 4.0], &lambda), &[0.0, 5.0], 1e-14);
    }

    #[test]
    fn no_contact_closing_in_gives_zero_forces() {
        let mut rng = Rng(7);
        for k in 1..=6 {
            let a = random_spd(&mut rng, k);
            let mut w0: Vec<f64> = (0..k).map(|_| rng.signed().abs()).collect();
            w0[0] = 0.0;
            assert_eq!(contact_forces(&a, &w0).unwrap(), vec![0.0; k]);
        }
        assert_eq!(contact_forces(&[], &[]).unwrap(), Vec::<f64>::new());
    }

    #[test]
    fn random_positive_definite_problems_are_complementary_and_match_gauss_seidel() {
        let mut rng = Rng(2024);
        let mut active = [0usize; 4];
        for k in 1..=3 {
            for _ in 0..300 {
                let a = random_spd(&mut rng, k);
                let w0: Vec<f64> = (0..k).map(|_| rng.signed()).collect();
                // A positive definite LCP has exactly one solution.
                let lambda = contact_forces(&a, &w0).unwrap_or_else(|| panic!("no solution for a {a:?}, w0 {w0:?}"));
                assert_complementary(&a, &w0, &lambda, 1e-9);
                assert_close(&lambda, &projected_gauss_seidel(&a, &w0), 1e-8);
                active[lambda.iter().filter(|&&l| l > 0.0).count()] += 1;
            }
        }
        // The problems exercise every active-set size the search tries.
        assert!(active.iter().all(|&n| n > 0), "active-set sizes {active:?}");
    }

    #[test]
    fn rigid_body_contacts_recover_a_constructed_solution() {
        // Up to 6 contacts on a body with 3 degrees of freedom, A = G^T M G of rank 3: w0 is
        // made from a known solution with at most 3 forces, so a solution exists, and every
        // solution gives the same w (the same rigid motion).
        let mut rng = Rng(99);
        for trial in 0..200 {
            let k = 4 + trial % 3;
            let g: Vec<[f64; 3]> = (0..k).map(|_| [rng.signed(), rng.signed(), rng.signed()]).collect();
            let mob = random_spd(&mut rng, 3);
            let a: Vec<f64> = (0..k * k)
                .map(|ij| {
                    let (gi, gj) = (&g[ij / k], &g[ij % k]);
                    (0..3).map(|r| gi[r] * (0..3).map(|c| mob[r * 3 + c] * gj[c]).sum::<f64>()).sum()
                })
                .collect();
            let support = 1 + trial % 3;
            let lambda_star: Vec<f64> =
                (0..k).map(|i| if i < support { 0.1 + rng.signed().abs() } else { 0.0 }).collect();
            let w_star: Vec<f64> = (0..k).map(|i| if i < support { 0.0 } else { 0.1 + rng.signed().abs() }).collect();
            let aw = velocities(&a, &vec![0.0; k], &lambda_star);
            let w0: Vec<f64> = (0..k).map(|i| w_star[i] - aw[i]).collect();
            let lambda = contact_forces(&a, &w0).unwrap_or_else(|| panic!("trial {trial}: no solution"));
            assert_complementary(&a, &w0, &lambda, 1e-9);
            assert_close(&velocities(&a, &w0, &lambda), &w_star, 1e-8);
        }
    }

    #[test]
    fn a_wedged_body_has_no_contact_forces() {
        // Two opposite walls closing in on the body: pushing off one pushes into the other.
        let a = [1.0, -1.0, -1.0, 1.0];
        assert_eq!(contact_forces(&a, &[-1.0, -1.0]), None);
    }

    #[test]
    fn a_contact_no_force_can_open_is_refused() {
        // A force with no effect on the contact (zero, negative or undefined mobility).
        assert_eq!(contact_forces(&[0.0], &[-1.0]), None);
        assert_eq!(contact_forces(&[-1.0], &[-1.0]), None);
        assert_eq!(contact_forces(&[f64::NAN], &[-1.0]), None);
    }

    #[test]
    fn hard_contact_settings_must_be_positive_and_finite() {
        assert!(HardContact { reach: 0.02, max_force: 1.0, compliance: None }.validate().is_ok());
        assert!(HardContact { reach: 0.02, max_force: 1.0, compliance: Some(10.0) }.validate().is_ok());
        for (reach, max_force) in [(0.0, 1.0), (0.02, -1.0), (f64::NAN, 1.0), (0.02, f64::INFINITY)] {
            assert!(HardContact { reach, max_force, compliance: None }.validate().is_err(), "{reach} {max_force}");
        }
        for c in [0.0, -1.0, f64::NAN] {
            assert!(HardContact { reach: 0.02, max_force: 1.0, compliance: Some(c) }.validate().is_err(), "{c}");
        }
    }
}
