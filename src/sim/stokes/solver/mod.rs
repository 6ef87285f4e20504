//! The force- and torque-free solve: given a swimmer's pose, shape, hinge rates and an ambient
//! flow, find its rigid motion and the regularized forces along its body.
//!
//! # Formulation
//! Everything is assembled in the body frame (vertex 0 at the origin, link 1 along x), where
//! the system depends on the shape only; results are rotated to the lab frame. This makes the
//! solve exactly frame invariant. Unknowns: the in-plane force densities `g_j` at the `M`
//! force points and the rigid motion `(U, V, Omega)` of link 1's frame (velocity of vertex 0
//! and rotation rate). Equations, `2M + 3` of them:
//!
//! - no slip at each force point `x_i`:
//!   `sum_q S(x_i - X_q) w_q g_{n(q)} / mu - (U - Omega y_i, V + Omega x_i) = u_def(x_i) - u_inf(x_i)`;
//! - zero total force `sum_q w_q g_{n(q)} = 0` and zero torque about vertex 0
//!   `sum_q w_q X_q x g_{n(q)} = 0`,
//!
//! where `u_def` is the velocity of a body point from the hinge rates alone (link 1 fixed).
//! Pressure at a body point is the pressure kernel summed over the quadrature forces (the
//! self term vanishes).
//!
//! # With a plane wall ([`Solver::with_wall`])
//! The wall breaks the frame invariance, so the no-slip rows use the wall kernel evaluated at
//! the lab positions, rotated into the body frame: with `R` the heading rotation and
//! `B_lab = S + I_lab` (free Stokeslet plus the wall's images, [`super::wall`]), the block of
//! the body-frame system is `R^T B_lab R = S(x_i - X_q) + R^T I_lab R`. The free part is
//! computed from body-frame offsets exactly as without a wall (so the near-singular part keeps
//! its accuracy however far the swimmer is from the origin or the wall), and only the smooth
//! image part is rotated, after the nearest-neighbour sums (the rotation is linear). The rest
//! of the formulation is unchanged; without a wall or plate images the code path is the one
//! above, bit for bit.
//!
//! # External forces: steric contact and a load
//! The Stokeslet strengths are the forces the body exerts on the fluid. A body without inertia
//! feels the fluid's reaction `-sum f` and the external forces `F_ext`, so
//! `sum_q w_q g_{n(q)} = F_ext` and `sum_q w_q X_q x g_{n(q)} = T_ext` (torque about vertex 0):
//! only the right-hand sides of the balance rows change. A body pushed away from the wall
//! (`F_ext` along `+n`) therefore pushes the fluid along `+n` and moves along `+n`.
//! `F_ext` is the steric force ([`Steric`]) at the vertices near the wall plus an optional
//! constant load ([`Solver::set_load`]). The steric force acts at the vertices (chain: tips
//! and hinges; ring: its corners), not the quadrature points: a link is straight, so its
//! closest point to a plane is one of its ends, and keeping every vertex in the fluid keeps
//! every link there; and the force per vertex does not change with the discretization, so
//! refining the quadrature leaves the contact physics as it was.
//!
//! # A steric obstacle ([`Solver::with_obstacle`])
//! A solid plate above the swimmer ([`PlateObstacle`], the constriction's upper wall) adds
//! the same steric law at the vertices, along the unit normal at the nearest point of the
//! plate's outline, to `F_ext` and `T_ext` exactly like the plane wall's; a vertex on or inside
//! the plate fails the solve. With [`PlateHydrodynamics::TangentPlane`] the plate's no-slip
//! enters by the image system of one plane per solve, its tangent plane at the plate point
//! nearest the body ([`PlateObstacle::image_plane`], moved back where needed so that the whole
//! body lies in its fluid half-space), superposed on the wall's images: the image planes are
//! general lines `(origin, normal)` ([`TiltedWall`]) whose image blocks are computed in each
//! plane's frame and turned into the lab frame before the rotation into the body frame above
//! (for the wall `y = y_w` that turn is the identity). The superposition is the method of
//! reflections to first order (each plane's own images cancel the body's flow on it, not the
//! other plane's images), and the tangent plane is exact for the plate's flat part and first
//! order in the bump's curvature. With `none` the plate is seen by the contact only.
//! Unlike a plane, a curved obstacle can reach a link's middle while both its ends stay out
//! (by the sagitta `l^2 / (8 R)`, 0.01 L for a chain link under the bump's tip of radius 0.12 L);
//! the steric force at that distance (about 0.2 per vertex with the default law) keeps vertices
//! far enough off in practice.
//!
//! # Hard contact ([`Solver::set_hard_contact`])
//! Optionally (the `constrain` contact rule, [`crate::sim::dynamics::AtContact::Constrain`]), after
//! the solve the vertices within a reach of the wall or the obstacle whose velocity points
//! into it get frictionless normal contact forces `lambda_i >= 0`, with the complementarity
//! conditions of rigid contact: each such vertex's normal velocity `w_i >= 0`, and
//! `lambda_i w_i = 0` (a force only where the vertex then slides along the wall). The forces
//! act on the body through its 3x3 mobility (the rigid motion's response to unit external
//! loads, three more solves with the factored matrix), so `w = w0 + G^T M G lambda`: a linear
//! complementarity problem of the size of the vertices in reach, solved exactly by trying
//! its active sets (at most 3 contacts carry force on a body with 3 rigid degrees of
//! freedom). The contact forces join the external load, so the regularized forces balance
//! them as they balance the steric force. When no `lambda >= 0` gives `w >= 0` (a stroke that
//! wedges the body between the walls: two opposite contacts whose stroke closes in on both),
//! or when a contact force would exceed [`HardContact::max_force`] (in a nearly parallel gap
//! the forces grow without bound and would shoot the body out sideways), the solve is an
//! [`Error::Contact`], and the stepper refuses the stroke.

use super::discretization::{Discretization, DiscretizationConfig};
use super::flow::AmbientFlow;
use super::kernel::{plane_pressure_row, plane_velocity_block, pressure_3d, velocity_3d};
use super::krylov::{GmresConfig, GmresReport, gmres};
use super::wall::{
    PlaneWall, PlateHydrodynamics, PlateObstacle, Steric, TiltedWall, VertexNear, plane_wall_image_block,
};
use crate::error::{Error, Result, check_finite, check_len};
use crate::sim::swimmer::{Pose, Swimmer};

/// How the dense system is solved.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SolveMode {
    /// Partial-pivoting LU from `faer` (the fast path).
    #[default]
    Fast,
    /// Partial-pivoting LU from `nalgebra` on a freshly built matrix (the reference).
    Reference,
    /// Jacobi-preconditioned restarted GMRES warm-started from the previous solve: the
    /// algorithm of the GPU backend, in f64, so that iteration counts and residuals compare.
    /// A solve that misses the tolerance is an error naming the residual.
    Gmres(GmresConfig),
}

/// What a solve needs: pose, shape, hinge rates, optionally an ambient flow and the time.
#[derive(Clone, Copy)]
pub struct SolveInput<'a> {
    /// Lab-frame pose.
    pub pose: Pose,
    /// Shape angles, length `N`.
    pub theta: &'a [f64],
    /// Hinge rates `d theta / dt`, length `N`.
    pub rates: &'a [f64],
    /// Ambient flow, if any.
    pub flow: Option<&'a dyn AmbientFlow>,
    /// Time at which the flow is evaluated.
    pub time: f64,
}

/// Rigid motion of link 1's frame in the lab: velocity of vertex 0 and rotation rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidMotion {
    /// Velocity of vertex 0 (chain: rear tip).
    pub velocity: [f64; 2],
    /// Rotation rate of link 1 (counter-clockwise).
    pub rotation_rate: f64,
}

/// Everything one solve returns (lab frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Rigid motion (velocity of vertex 0, rotation rate of link 1).
    pub motion: RigidMotion,
    /// Velocity of the centroid of the links.
    pub centroid_velocity: [f64; 2],
    /// Pressure at the vertices: chain from the rear tip over the hinges to the front tip
    /// (`N + 2` values), ring at vertices `0..N`.
    pub pressure: Vec<f64>,
    /// `|sum of forces - external force|` (units of `mu Omega_hat L^2`).
    pub force_residual: f64,
    /// `|sum of torques - external torque|` about vertex 0 (units of `mu Omega_hat L^3`).
    pub torque_residual: f64,
    /// The external force on the body (steric contact plus load; lab frame), which the
    /// regularized forces on the fluid sum to. Zero without a wall or load.
    pub external_force: [f64; 2],
    /// The external torque on the body about vertex 0 (counter-clockwise).
    pub external_torque: f64,
    /// The wall the solve used, if any: [`Self::velocity_at`] includes its images.
    pub wall: Option<PlaneWall>,
    /// The plate's image plane the solve used, if any: [`Self::velocity_at`] includes its
    /// images too.
    pub plate_plane: Option<TiltedWall>,
    /// Quadrature points in the lab frame.
    pub quad_points: Vec<[f64; 2]>,
    /// Regularized point force carried by each quadrature point (lab frame).
    pub quad_forces: Vec<[f64; 2]>,
    /// Regularization length used.
    pub eps: f64,
    /// Viscosity used.
    pub mu: f64,
}

impl Solution {
    /// Fluid velocity at any 3D point (the swimmer lies in `z = 0`), without the ambient flow;
    /// with a wall (and a plate's image plane), the free Stokeslets plus their images (`x` in
    /// the fluid, above the planes).
    pub fn velocity_at(&self, x: [f64; 3]) -> [f64; 3] {
        let mut u = [0.0; 3];
        for (p, f) in self.quad_points.iter().zip(&self.quad_forces) {
            let f3 = [f[0], f[1], 0.0];
            let v = match &self.wall {
                None => velocity_3d(f3, [x[0] - p[0], x[1] - p[1], x[2]], self.eps, self.mu),
                Some(w) => w.velocity_3d(f3, [p[0], p[1], 0.0], x, self.eps, self.mu),
            };
            u[0] += v[0];
            u[1] += v[1];
            u[2] += v[2];
            if let Some(plane) = &self.plate_plane {
                let v = plane.image_velocity_3d(f3, [p[0], p[1], 0.0], x, self.eps, self.mu);
                u[0] += v[0];
                u[1] += v[1];
                u[2] += v[2];
            }
        }
        u
    }

    /// Pressure at any 3D point (the free Stokeslets' only: the wall's image pressure is not
    /// included, here nor in [`Self::pressure`]).
    pub fn pressure_at(&self, x: [f64; 3]) -> f64 {
        self.quad_points
            .iter()
            .zip(&self.quad_forces)
            .map(|(p, f)| pressure_3d([f[0], f[1], 0.0], [x[0] - p[0], x[1] - p[1], x[2]], self.eps))
            .sum()
    }
}

/// The no-slip rows of the bordered system and what filling them needs.
struct VelocityRows<'a> {
    k: &'a mut [f64],
    xf: &'a [[f64; 2]],
    qx: &'a [f64],
    qy: &'a [f64],
    e2: f64,
    inv_mu: f64,
    kxx: &'a mut [f64],
    kxy: &'a mut [f64],
    kyy: &'a mut [f64],
    member_start: &'a [usize],
    members: &'a [(usize, f64)],
}

impl VelocityRows<'_> {
    /// Kernel values of one collocation row over all quadrature points first (a loop the
    /// compiler vectorizes), then summed into the force points' columns.
    fn fill(self) {
        let m = self.xf.len();
        let n = 2 * m + 3;
        let (e2, inv_mu) = (self.e2, self.inv_mu);
        for (i, xi) in self.xf.iter().enumerate() {
            for ((((&qx, &qy), kxx), kxy), kyy) in
                self.qx.iter().zip(self.qy).zip(self.kxx.iter_mut()).zip(self.kxy.iter_mut()).zip(self.kyy.iter_mut())
            {
                let (sxx, sxy, syy) = plane_velocity_block(xi[0] - qx, xi[1] - qy, e2);
                *kxx = sxx * inv_mu;
                *kxy = sxy * inv_mu;
                *kyy = syy * inv_mu;
            }
            let (row_x, rest) = self.k[2 * i * n..].split_at_mut(n);
            let row_y = &mut rest[..n];
            for j in 0..m {
                let (mut axx, mut axy, mut ayy) = (0.0, 0.0, 0.0);
                for &(q, w) in &self.members[self.member_start[j]..self.member_start[j + 1]] {
                    axx += self.kxx[q] * w;
                    axy += self.kxy[q] * w;
                    ayy += self.kyy[q] * w;
                }
                row_x[2 * j] = axx;
                row_x[2 * j + 1] = axy;
                row_y[2 * j] = axy;
                row_y[2 * j + 1] = ayy;
            }
            row_x[2 * m..].copy_from_slice(&[-1.0, 0.0, xi[1]]);
            row_y[2 * m..].copy_from_slice(&[0.0, -1.0, -xi[0]]);
        }
    }

    /// [`Self::fill`] with image planes: the free block from body-frame offsets as there, plus
    /// the planes' image blocks at the lab positions (each in its wall frame, turned into the
    /// lab frame), summed over each force point's members and rotated into the body frame
    /// (`R^T I R`).
    fn fill_with_images(self, w: ImageRows) {
        let m = self.xf.len();
        let n = 2 * m + 3;
        let (e2, inv_mu) = (self.e2, self.inv_mu);
        let (c, s) = (w.cos, w.sin);
        let nq = self.qx.len();
        let (ixx, rest) = w.image.split_at_mut(nq);
        let (ixy, rest) = rest.split_at_mut(nq);
        let (iyx, iyy) = rest.split_at_mut(nq);
        for (i, xi) in self.xf.iter().enumerate() {
            // Lab position of the collocation point.
            let xl = w.origin[0] + c * xi[0] - s * xi[1];
            let yl = w.origin[1] + s * xi[0] + c * xi[1];
            for ((((&qx, &qy), kxx), kxy), kyy) in
                self.qx.iter().zip(self.qy).zip(self.kxx.iter_mut()).zip(self.kxy.iter_mut()).zip(self.kyy.iter_mut())
            {
                let (sxx, sxy, syy) = plane_velocity_block(xi[0] - qx, xi[1] - qy, e2);
                *kxx = sxx * inv_mu;
                *kxy = sxy * inv_mu;
                *kyy = syy * inv_mu;
            }
            for (k, plane) in w.planes.iter().enumerate() {
                let [tx, ty] = plane.to_frame([xl, yl]);
                let (sx, sy) = (&w.src_x[k * nq..(k + 1) * nq], &w.src_y[k * nq..(k + 1) * nq]);
                // One branch-free loop per case: an upright plane (the floor) needs no turn into
                // the lab frame, and the first plane overwrites.
                let rows = (&mut *ixx, &mut *ixy, &mut *iyx, &mut *iyy);
                match (plane.normal == [0.0, 1.0], k == 0) {
                    (true, true) => image_row::<true, true>(plane, [tx, ty], sx, sy, e2, inv_mu, rows),
                    (true, false) => image_row::<true, false>(plane, [tx, ty], sx, sy, e2, inv_mu, rows),
                    (false, true) => image_row::<false, true>(plane, [tx, ty], sx, sy, e2, inv_mu, rows),
                    (false, false) => image_row::<false, false>(plane, [tx, ty], sx, sy, e2, inv_mu, rows),
                }
            }
            let (row_x, rest) = self.k[2 * i * n..].split_at_mut(n);
            let row_y = &mut rest[..n];
            for j in 0..m {
                let (mut axx, mut axy, mut ayy) = (0.0, 0.0, 0.0);
                let (mut bxx, mut bxy, mut byx, mut byy) = (0.0, 0.0, 0.0, 0.0);
                for &(q, wq) in &self.members[self.member_start[j]..self.member_start[j + 1]] {
                    axx += self.kxx[q] * wq;
                    axy += self.kxy[q] * wq;
                    ayy += self.kyy[q] * wq;
                    bxx += ixx[q] * wq;
                    bxy += ixy[q] * wq;
                    byx += iyx[q] * wq;
                    byy += iyy[q] * wq;
                }
                // R^T B R with R = [[c, -s], [s, c]]: first B R, then R^T.
                let (m00, m01) = (bxx * c + bxy * s, bxy * c - bxx * s);
                let (m10, m11) = (byx * c + byy * s, byy * c - byx * s);
                row_x[2 * j] = axx + (c * m00 + s * m10);
                row_x[2 * j + 1] = axy + (c * m01 + s * m11);
                row_y[2 * j] = axy + (c * m10 - s * m00);
                row_y[2 * j + 1] = ayy + (c * m11 - s * m01);
            }
            row_x[2 * m..].copy_from_slice(&[-1.0, 0.0, xi[1]]);
            row_y[2 * m..].copy_from_slice(&[0.0, -1.0, -xi[0]]);
        }
    }
}

/// The image blocks of `plane` at the target `t` (wall frame) from the quadrature points
/// `(sx, sy)` (wall frame), in the lab frame and divided by `mu`, written (`FIRST`) or added
/// into `rows = (xx, xy, yx, yy)`; `UPRIGHT` planes (normal `e_y`) skip the turn.
#[inline(always)]
fn image_row<const UPRIGHT: bool, const FIRST: bool>(
    plane: &TiltedWall,
    t: [f64; 2],
    sx: &[f64],
    sy: &[f64],
    e2: f64,
    inv_mu: f64,
    rows: (&mut [f64], &mut [f64], &mut [f64], &mut [f64]),
) {
    let (ixx, ixy, iyx, iyy) = rows;
    let it = ixx.iter_mut().zip(ixy.iter_mut()).zip(iyx.iter_mut()).zip(iyy.iter_mut());
    for ((((xx, xy), yx), yy), (&qx, &qy)) in it.zip(sx.iter().zip(sy)) {
        let b = plane_wall_image_block(t[0] - qx, t[1], qy, e2);
        let b = if UPRIGHT { b } else { plane.block_to_lab(b) };
        let (bxx, bxy, byx, byy) = (b.0 * inv_mu, b.1 * inv_mu, b.2 * inv_mu, b.3 * inv_mu);
        if FIRST {
            (*xx, *xy, *yx, *yy) = (bxx, bxy, byx, byy);
        } else {
            *xx += bxx;
            *xy += bxy;
            *yx += byx;
            *yy += byy;
        }
    }
}

/// What the no-slip rows need besides [`VelocityRows`] when there are image planes.
struct ImageRows<'a> {
    /// Lab position of vertex 0.
    origin: [f64; 2],
    cos: f64,
    sin: f64,
    /// The planes of this solve (the floor first, then the plate's tangent plane).
    planes: &'a [TiltedWall],
    /// The quadrature points in each plane's wall frame (along it, height), `nq` per plane.
    src_x: &'a [f64],
    src_y: &'a [f64],
    /// The image kernel of one row: `xx, xy, yx, yy`, `nq` each.
    image: &'a mut [f64],
}

/// A wall and its contact force.
struct WallSetup {
    wall: PlaneWall,
    steric: Option<Steric>,
}

/// The image planes of the current solve and their work buffers.
struct ImageScratch {
    planes: Vec<TiltedWall>,
    src_x: Vec<f64>,
    src_y: Vec<f64>,
    image: Vec<f64>,
}

/// Hard contact ([`Solver::set_hard_contact`]): the distance from a wall within which a
/// vertex may not move into it, and the largest normal force a wall exerts at one vertex
/// (units `mu Omega_hat L^2`); a stroke that would need more is refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HardContact {
    /// Reach (units of length).
    pub reach: f64,
    /// Largest contact force per vertex.
    pub max_force: f64,
}

impl HardContact {
    /// Checks the settings (both positive and finite).
    pub fn validate(&self) -> Result<()> {
        crate::error::check_positive("null_rule.contact_reach", self.reach)?;
        crate::error::check_positive("null_rule.contact_force", self.max_force)
    }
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

/// Scratch the in-place LU and its solve need for an `n x n` system.
fn lu_scratch(n: usize) -> faer::dyn_stack::StackReq {
    use faer::linalg::lu::partial_pivoting::{factor, solve};
    factor::lu_in_place_scratch::<usize, f64>(n, n, faer::Par::Seq, Default::default())
        .or(solve::solve_transpose_in_place_scratch::<usize, f64>(n, 1, faer::Par::Seq))
}

/// The solver of one swimmer: its discretization plus reusable work buffers.
pub struct Solver {
    swimmer: Swimmer,
    disc: Discretization,
    mu: f64,
    mode: SolveMode,
    // Body-frame geometry of the current solve.
    dir: Vec<[f64; 2]>,
    start: Vec<[f64; 2]>,
    psi: Vec<f64>,
    vstart: Vec<[f64; 2]>,
    xf: Vec<[f64; 2]>,
    xq: Vec<[f64; 2]>,
    // The quadrature points again as separate x and y arrays, for the vectorized kernel rows.
    qx: Vec<f64>,
    qy: Vec<f64>,
    // The bordered system, row-major, and its right-hand side / solution.
    k: Vec<f64>,
    rhs: Vec<f64>,
    quad_force: Vec<[f64; 2]>,
    kernel_row: Vec<f64>,
    // The fast path's LU: row permutation and scratch, reused between solves.
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    // The iterative path's previous solution (its warm start) and last report.
    previous: Vec<f64>,
    last_report: Option<GmresReport>,
    scratch: faer::dyn_stack::MemBuffer,
    // The wall, if any, and a constant external load (lab force, torque about vertex 0).
    wall: Option<WallSetup>,
    load: Option<([f64; 2], f64)>,
    // A plate obstacle, its contact law and how the flow sees it.
    obstacle: Option<(PlateObstacle, Steric, PlateHydrodynamics)>,
    // The image planes of the current solve (the wall's, the plate's tangent plane).
    images: ImageScratch,
    // The plate's distance and normal at each vertex of the current solve (with its images).
    plate_near: Vec<VertexNear>,
    // The external force and torque of the current solve, body frame.
    external: [f64; 3],
    // Hard contact: the reach within which vertices may not move into a wall, if set, and its
    // work buffers (the solution without contact forces, the responses to unit loads).
    hard_contact: Option<HardContact>,
    contact_x0: Vec<f64>,
    contact_cols: [Vec<f64>; 3],
}

impl Solver {
    /// A solver for `swimmer` with the given discretization and viscosity.
    pub fn new(swimmer: Swimmer, config: &DiscretizationConfig, mu: f64) -> Result<Self> {
        if !(mu.is_finite() && mu > 0.0) {
            return Err(crate::error::invalid("mu", mu, "must be a positive finite number"));
        }
        let disc = Discretization::new(&swimmer, config)?;
        let links = swimmer.links();
        let (m, nq) = (disc.force.len(), disc.quad.len());
        let n = 2 * m + 3;
        Ok(Self {
            swimmer,
            mu,
            mode: SolveMode::Fast,
            dir: vec![[0.0; 2]; links],
            start: vec![[0.0; 2]; links + 1],
            psi: vec![0.0; links],
            vstart: vec![[0.0; 2]; links + 1],
            xf: vec![[0.0; 2]; m],
            xq: vec![[0.0; 2]; nq],
            qx: vec![0.0; nq],
            qy: vec![0.0; nq],
            k: vec![0.0; n * n],
            rhs: vec![0.0; n],
            quad_force: vec![[0.0; 2]; nq],
            kernel_row: vec![0.0; 3 * nq],
            perm: vec![0; n],
            perm_inv: vec![0; n],
            previous: vec![0.0; n],
            last_report: None,
            scratch: faer::dyn_stack::MemBuffer::new(lu_scratch(n)),
            disc,
            wall: None,
            load: None,
            obstacle: None,
            images: ImageScratch {
                planes: Vec::with_capacity(2),
                src_x: Vec::with_capacity(2 * nq),
                src_y: Vec::with_capacity(2 * nq),
                image: vec![0.0; 4 * nq],
            },
            plate_near: Vec::with_capacity(links + 1),
            external: [0.0; 3],
            hard_contact: None,
            contact_x0: Vec::new(),
            contact_cols: [Vec::new(), Vec::new(), Vec::new()],
        })
    }

    /// Adds the no-slip plane wall `wall` (fluid above it) and, when `steric` is given, the
    /// steric contact force at the vertices (see the module doc). Every solve then needs all
    /// vertices strictly above the wall and fails, naming the vertex, when one is not.
    pub fn with_wall(mut self, wall: PlaneWall, steric: Option<Steric>) -> Result<Self> {
        wall.validate()?;
        if let Some(st) = &steric {
            st.validate()?;
        }
        self.wall = Some(WallSetup { wall, steric });
        Ok(self)
    }

    /// Adds the plate obstacle `plate` with the contact law `steric` (see the module doc): the
    /// steric force at the vertices near it enters the force and torque balance, and with
    /// [`PlateHydrodynamics::TangentPlane`] the image system of its tangent plane nearest the
    /// swimmer enters the no-slip rows. Every solve then needs all vertices strictly outside
    /// the plate and fails, naming the vertex, when one is not.
    pub fn with_obstacle(mut self, plate: PlateObstacle, steric: Steric, flow: PlateHydrodynamics) -> Result<Self> {
        plate.validate()?;
        steric.validate()?;
        self.obstacle = Some((plate, steric, flow));
        Ok(self)
    }

    /// Hard contact with the wall and the obstacle (`None`: off, the default; see the module
    /// doc): a vertex closer than `reach` to either may not move into it, the body's rigid
    /// motion taking the contact forces that stop it, up to `max_force` per vertex.
    pub fn set_hard_contact(&mut self, contact: Option<HardContact>) -> Result<()> {
        if let Some(c) = &contact {
            c.validate()?;
        }
        self.hard_contact = contact;
        Ok(())
    }

    /// The hard contact setting, if any.
    pub fn hard_contact(&self) -> Option<HardContact> {
        self.hard_contact
    }

    /// The obstacle and its contact law, if any.
    pub fn obstacle(&self) -> Option<(PlateObstacle, Steric)> {
        self.obstacle.map(|(p, s, _)| (p, s))
    }

    /// How the obstacle enters the hydrodynamics, if there is one.
    pub fn plate_hydrodynamics(&self) -> Option<PlateHydrodynamics> {
        self.obstacle.map(|o| o.2)
    }

    /// The wall, if any.
    pub fn wall(&self) -> Option<PlaneWall> {
        self.wall.as_ref().map(|w| w.wall)
    }

    /// The steric contact settings, if any.
    pub fn steric(&self) -> Option<Steric> {
        self.wall.as_ref().and_then(|w| w.steric)
    }

    /// Sets a constant external load on the body: a lab-frame force `force` and a torque
    /// `torque` about vertex 0 (counter-clockwise), added to the steric force; zeros remove it.
    /// With the steric force, what the wall tests drag a rigid body with.
    pub fn set_load(&mut self, force: [f64; 2], torque: f64) -> Result<()> {
        check_finite("load", &[force[0], force[1], torque])?;
        self.load = if force == [0.0; 2] && torque == 0.0 { None } else { Some((force, torque)) };
        Ok(())
    }

    /// Chooses the dense solver.
    pub fn with_mode(mut self, mode: SolveMode) -> Self {
        self.mode = mode;
        self
    }

    /// The swimmer.
    pub fn swimmer(&self) -> &Swimmer {
        &self.swimmer
    }

    /// The iteration count and residual of the last iterative solve, if any.
    pub fn last_gmres(&self) -> Option<GmresReport> {
        self.last_report
    }

    /// The discretization.
    pub fn discretization(&self) -> &Discretization {
        &self.disc
    }

    /// Size of the bordered system, `2M + 3`.
    pub fn system_size(&self) -> usize {
        2 * self.disc.force.len() + 3
    }

    /// Checks the input's lengths and values (not bounds: the solve is defined for any shape).
    pub fn check_input(&self, input: &SolveInput) -> Result<()> {
        let n = self.swimmer.hinges();
        check_len("rates", input.rates, n)?;
        check_finite("rates", input.rates)?;
        self.swimmer.check_shape(input.theta)?;
        check_finite("pose", &[input.pose.x, input.pose.y, input.pose.heading])?;
        Ok(())
    }

    /// Full solve with everything [`Solution`] holds.
    pub fn solve(&mut self, input: &SolveInput) -> Result<Solution> {
        self.check_input(input)?;
        let motion = self.solve_motion(input)?;
        let mut pressure = vec![0.0; self.disc.vertex_points.len()];
        self.vertex_pressures(&mut pressure);
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        let to_lab = |v: [f64; 2]| [c * v[0] - s * v[1], s * v[0] + c * v[1]];
        let cb = self.centroid_velocity_body();
        let (fr, tr) = self.residuals();
        let ext = self.external;
        let quad_points = self.xq.iter().map(|&p| {
            let r = to_lab(p);
            [r[0] + input.pose.x, r[1] + input.pose.y]
        });
        Ok(Solution {
            motion,
            centroid_velocity: to_lab(cb),
            pressure,
            force_residual: fr,
            torque_residual: tr,
            quad_points: quad_points.collect(),
            quad_forces: self.quad_force.iter().map(|&f| to_lab(f)).collect(),
            eps: self.disc.eps,
            mu: self.mu,
            external_force: to_lab([ext[0], ext[1]]),
            external_torque: ext[2],
            wall: self.wall(),
            plate_plane: self.images.planes.get(usize::from(self.wall.is_some())).copied(),
        })
    }

    /// Assembles the bordered system for `input` and returns it, row-major `n x n` with its
    /// right-hand side (`n = 2M + 3`, unknowns ordered `g_0x, g_0y, .., U, V, Omega`, body
    /// frame). For diagnostics and for checking other implementations of the assembly.
    pub fn assembled_system(&mut self, input: &SolveInput) -> (&[f64], &[f64]) {
        self.place(input.theta, input.rates);
        self.assemble(input);
        (&self.k, &self.rhs)
    }

    /// The hot path: assembles and solves, returns the lab-frame rigid motion. Inputs are not
    /// checked; call [`Self::check_input`] first where they come from outside. With a wall or an
    /// obstacle, a vertex on or below the wall or inside the obstacle is an [`Error::Contact`].
    pub fn solve_motion(&mut self, input: &SolveInput) -> Result<RigidMotion> {
        self.place(input.theta, input.rates);
        if self.wall.is_some() || self.obstacle.is_some() {
            for (k, (_, p)) in self.lab_vertices(input.pose).enumerate() {
                if let Some(why) = self.vertex_contact(k, p) {
                    return Err(Error::Contact(why));
                }
            }
        }
        self.assemble(input);
        self.factor_and_solve()?;
        let m = self.disc.force.len();
        let (u, v, om) = (self.rhs[2 * m], self.rhs[2 * m + 1], self.rhs[2 * m + 2]);
        if !(u.is_finite() && v.is_finite() && om.is_finite()) {
            return Err(Error::SolveFailed("the Stokeslet solution is not finite".into()));
        }
        if let Some(contact) = self.hard_contact {
            self.constrain_contacts(input, contact)?;
        }
        let (u, v, om) = (self.rhs[2 * m], self.rhs[2 * m + 1], self.rhs[2 * m + 2]);
        self.spread_forces();
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        Ok(RigidMotion { velocity: [c * u - s * v, s * u + c * v], rotation_rate: om })
    }

    /// Places links and points in the body frame and computes the deformation velocities.
    fn place(&mut self, theta: &[f64], rates: &[f64]) {
        let l = self.swimmer.link_length();
        let links = self.swimmer.links();
        let (mut phi, mut psi) = (0.0f64, 0.0);
        self.start[0] = [0.0; 2];
        self.vstart[0] = [0.0; 2];
        for k in 0..links {
            let (s, c) = phi.sin_cos();
            self.dir[k] = [c, s];
            self.psi[k] = psi;
            self.start[k + 1] = [self.start[k][0] + l * c, self.start[k][1] + l * s];
            self.vstart[k + 1] = [self.vstart[k][0] - l * psi * s, self.vstart[k][1] + l * psi * c];
            if k < theta.len() {
                phi += theta[k];
                psi += rates[k];
            }
        }
        for (x, p) in self.xf.iter_mut().zip(&self.disc.force) {
            let (st, d) = (self.start[p.link], self.dir[p.link]);
            *x = [st[0] + p.s * d[0], st[1] + p.s * d[1]];
        }
        for (q, p) in self.disc.quad.iter().enumerate() {
            let (st, d) = (self.start[p.link], self.dir[p.link]);
            self.xq[q] = [st[0] + p.s * d[0], st[1] + p.s * d[1]];
            self.qx[q] = self.xq[q][0];
            self.qy[q] = self.xq[q][1];
        }
    }

    /// Deformation velocity (body frame) of the body point `(link, s)`.
    fn deformation_velocity(&self, link: usize, s: f64) -> [f64; 2] {
        let (v, d, w) = (self.vstart[link], self.dir[link], self.psi[link]);
        [v[0] - s * w * d[1], v[1] + s * w * d[0]]
    }

    /// Builds the bordered system in `self.k` and the right-hand side in `self.rhs`.
    fn assemble(&mut self, input: &SolveInput) {
        self.set_image_planes(input.pose);
        let m = self.disc.force.len();
        let n = 2 * m + 3;
        let e2 = self.disc.eps * self.disc.eps;
        let inv_mu = 1.0 / self.mu;
        // Velocity rows are overwritten below; only the balance rows accumulate.
        self.k[2 * m * n..].iter_mut().for_each(|v| *v = 0.0);
        let disc = &self.disc;
        let nq = self.xq.len();
        let (kxx, rest) = self.kernel_row.split_at_mut(nq);
        let (kxy, kyy) = rest.split_at_mut(nq);
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        let rows = VelocityRows {
            k: &mut self.k,
            xf: &self.xf,
            qx: &self.qx,
            qy: &self.qy,
            e2,
            inv_mu,
            kxx,
            kxy,
            kyy,
            member_start: &disc.member_start,
            members: &disc.members,
        };
        let im = &mut self.images;
        if im.planes.is_empty() {
            rows.fill();
        } else {
            let (origin, planes, image) = ([input.pose.x, input.pose.y], &im.planes, &mut im.image);
            let (src_x, src_y) = (&im.src_x, &im.src_y);
            rows.fill_with_images(ImageRows { origin, cos: c, sin: s, planes, src_x, src_y, image });
        }
        let disc = &self.disc;
        // Force and torque balance rows.
        for (q, xq) in self.xq.iter().enumerate() {
            for &(j, w) in &disc.owners[disc.owner_start[q]..disc.owner_start[q + 1]] {
                self.k[2 * m * n + 2 * j] += w;
                self.k[(2 * m + 1) * n + 2 * j + 1] += w;
                self.k[(2 * m + 2) * n + 2 * j] -= w * xq[1];
                self.k[(2 * m + 2) * n + 2 * j + 1] += w * xq[0];
            }
        }
        // Right-hand side: deformation velocity minus the ambient flow, in the body frame.
        for i in 0..m {
            let p = self.disc.force[i];
            let mut u = self.deformation_velocity(p.link, p.s);
            if let Some(flow) = input.flow {
                let x = self.xf[i];
                let lab = [input.pose.x + c * x[0] - s * x[1], input.pose.y + s * x[0] + c * x[1]];
                let f = flow.velocity(lab, input.time);
                u[0] -= c * f[0] + s * f[1];
                u[1] -= -s * f[0] + c * f[1];
            }
            self.rhs[2 * i] = u[0];
            self.rhs[2 * i + 1] = u[1];
        }
        self.rhs[2 * m] = 0.0;
        self.rhs[2 * m + 1] = 0.0;
        self.rhs[2 * m + 2] = 0.0;
        self.external = [0.0; 3];
        if self.wall.is_some() || self.load.is_some() || self.obstacle.is_some() {
            self.external = self.external_load_body(input);
            self.rhs[2 * m..].copy_from_slice(&self.external);
        }
    }

    /// The image planes for `pose` (the wall's, then the plate's tangent plane nearest the
    /// body) and the quadrature points in each plane's frame. Needs [`Self::place`] first.
    fn set_image_planes(&mut self, pose: Pose) {
        // The plate's distance at every vertex, once per solve: the image plane needs the
        // nearest, and the steric force reuses them (`external_load_body`).
        let mut near = std::mem::take(&mut self.plate_near);
        near.clear();
        let plate = match &self.obstacle {
            Some((plate, _, PlateHydrodynamics::TangentPlane)) => {
                near.extend(self.lab_vertices(pose).map(|(_, p)| (p, plate.distance(p))));
                PlateObstacle::image_plane_of(&near)
            }
            _ => None,
        };
        self.plate_near = near;
        let im = &mut self.images;
        im.planes.clear();
        if let Some(w) = &self.wall {
            im.planes.push(TiltedWall { origin: [0.0, w.wall.y], normal: [0.0, 1.0] });
        }
        im.planes.extend(plate);
        im.src_x.clear();
        im.src_y.clear();
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        for plane in &im.planes {
            for q in &self.xq {
                let [a, h] = plane.to_frame([pose.x + c * q[0] - s * q[1], pose.y + s * q[0] + c * q[1]]);
                im.src_x.push(a);
                im.src_y.push(h);
            }
        }
    }

    /// The vertices as (body-frame, lab-frame) positions for `pose`. Needs [`Self::place`] first.
    fn lab_vertices(&self, pose: Pose) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + Clone + '_ {
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        self.start[..self.swimmer.vertices_count()]
            .iter()
            .map(move |v| (*v, [pose.x + c * v[0] - s * v[1], pose.y + s * v[0] + c * v[1]]))
    }

    /// Why vertex `k` at lab position `p` is in contact (on or below the wall, on or inside
    /// the obstacle, or not a number), or `None` when it is in the fluid.
    fn vertex_contact(&self, k: usize, p: [f64; 2]) -> Option<String> {
        if let Some(w) = &self.wall
            && w.wall.reached(p)
        {
            return Some(format!(
                "vertex {k} is at distance {:.3e} from the wall y = {}: the body has reached the wall",
                w.wall.distance(p),
                w.wall.y
            ));
        }
        if let Some((plate, _, _)) = &self.obstacle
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
        if self.wall.is_none() && self.obstacle.is_none() {
            return None;
        }
        self.swimmer.vertices(pose, theta).into_iter().enumerate().find_map(|(k, p)| self.vertex_contact(k, p))
    }

    /// The external force (body frame) and torque about vertex 0 on the body: the steric
    /// force at the vertices within the cutoff, along the wall normal into the fluid, plus
    /// the load. Needs [`Self::place`] first.
    fn external_load_body(&self, input: &SolveInput) -> [f64; 3] {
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
        if let Some(WallSetup { wall, steric: Some(st), .. }) = &self.wall {
            for (v, p) in self.lab_vertices(input.pose) {
                let f = st.force(wall.distance(p));
                if f != 0.0 {
                    push(v, wall.normal(), f);
                }
            }
        }
        if let Some((plate, st, _)) = &self.obstacle {
            for (k, (v, p)) in self.lab_vertices(input.pose).enumerate() {
                let Some((d, n)) = self.plate_near_within(plate, k, p, st.cutoff) else { continue };
                let f = st.force(d);
                if f != 0.0 && f.is_finite() {
                    push(v, n, f);
                }
            }
        }
        if let Some((f, t)) = self.load {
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
        Some(self.plate_near.get(k).map_or_else(|| plate.distance(p), |near| near.1))
    }

    /// Solves `k x = rhs` in place of `rhs` (the fast path first factors `k` in place).
    fn factor_and_solve(&mut self) -> Result<()> {
        if matches!(self.mode, SolveMode::Fast) {
            use faer::linalg::lu::partial_pivoting::factor;
            let n = self.rhs.len();
            // The row-major buffer read as column-major is K^T; factor it in place and
            // solve K x = b as the transposed system, so nothing is copied.
            let kt = faer::MatMut::from_column_major_slice_mut(&mut self.k, n, n);
            let stack = faer::dyn_stack::MemStack::new(&mut self.scratch);
            factor::lu_in_place(kt, &mut self.perm, &mut self.perm_inv, faer::Par::Seq, stack, Default::default());
            let lu = faer::MatRef::from_column_major_slice(&self.k, n, n);
            let pivot_min = (0..n).map(|i| lu[(i, i)].abs()).fold(f64::INFINITY, f64::min);
            if !(pivot_min > 0.0 && pivot_min.is_finite()) {
                return Err(Error::SolveFailed(format!("the Stokeslet matrix is singular (pivot {pivot_min:e})")));
            }
        }
        let mut rhs = std::mem::take(&mut self.rhs);
        let solved = self.solve_factored(&mut rhs, true);
        self.rhs = rhs;
        solved
    }

    /// Solves the system of the last [`Self::factor_and_solve`] for the right-hand side `b`, in
    /// place: the fast path reuses its LU; the iterative one starts from (and keeps, with its
    /// report) the previous solution when `warm`, from zero otherwise.
    fn solve_factored(&mut self, b: &mut [f64], warm: bool) -> Result<()> {
        let n = b.len();
        match self.mode {
            SolveMode::Reference => {
                let a = nalgebra::DMatrix::from_row_slice(n, n, &self.k);
                let x = a
                    .lu()
                    .solve(&nalgebra::DVector::from_column_slice(b))
                    .ok_or_else(|| Error::SolveFailed("the Stokeslet matrix is singular".into()))?;
                b.copy_from_slice(x.as_slice());
            }
            SolveMode::Gmres(cfg) => {
                let mut cold = Vec::new();
                let x = if warm {
                    &mut self.previous
                } else {
                    cold.resize(n, 0.0);
                    &mut cold
                };
                let report = gmres(&self.k, b, x, &cfg);
                if warm {
                    self.last_report = Some(report);
                }
                if !report.converged || !report.residual.is_finite() {
                    return Err(Error::SolveFailed(format!(
                        "the Stokeslet system: GMRES reached relative residual {:.3e} after {} iterations (tolerance {:.1e})",
                        report.residual, report.iterations, cfg.tolerance
                    )));
                }
                b.copy_from_slice(x);
            }
            SolveMode::Fast => {
                use faer::linalg::lu::partial_pivoting::solve;
                let lu = faer::MatRef::from_column_major_slice(&self.k, n, n);
                let perm = faer::perm::PermRef::new_checked(&self.perm, &self.perm_inv, n);
                let stack = faer::dyn_stack::MemStack::new(&mut self.scratch);
                let rhs = faer::MatMut::from_column_major_slice_mut(b, n, 1);
                solve::solve_transpose_in_place(lu, lu, perm, rhs, faer::Par::Seq, stack);
            }
        }
        Ok(())
    }

    /// The hard contact (after a solve): the vertices within `reach` of the wall or the
    /// obstacle whose velocity points into it get normal contact forces `lambda_i >= 0` such
    /// that none of them moves into it any more and a force acts only where the vertex then
    /// slides (`lambda_i w_i = 0`): a linear complementarity problem in the body's 3x3
    /// mobility (three more solves with the factored system, [`Self::solve_factored`]), solved exactly
    /// ([`contact_forces`]). The solution and the external load are updated; when no rigid motion
    /// keeps them out (the stroke wedges the body between the walls) the solve is an
    /// [`Error::Contact`], so that the stroke is refused.
    fn constrain_contacts(&mut self, input: &SolveInput, contact: HardContact) -> Result<()> {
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
            if let Some(w) = &self.wall
                && w.wall.distance(p) < reach
            {
                add(k, v, self.vstart[k], w.wall.normal());
            }
            if let Some((plate, _, _)) = &self.obstacle
                && let Some((d, n)) = self.plate_near_within(plate, k, p, reach)
                && d < reach
            {
                add(k, v, self.vstart[k], n);
            }
        }
        if active.is_empty() {
            return Ok(());
        }
        let motion = [self.rhs[2 * m], self.rhs[2 * m + 1], self.rhs[2 * m + 2]];
        let dot3 = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let w0: Vec<f64> = active.iter().map(|(_, g, vs)| dot3(g, &motion) + vs).collect();
        if w0.iter().all(|&w| w >= 0.0) {
            return Ok(());
        }
        // The mobility: the rigid motion's response to unit body-frame loads.
        let n = self.rhs.len();
        self.contact_x0.clone_from(&self.rhs);
        let mut cols = std::mem::take(&mut self.contact_cols);
        let mut mob = [[0.0; 3]; 3];
        for (j, col) in cols.iter_mut().enumerate() {
            col.clear();
            col.resize(n, 0.0);
            col[2 * m + j] = 1.0;
            let solved = self.solve_factored(col, false);
            if let Err(e) = solved {
                self.contact_cols = cols;
                return Err(e);
            }
            for (a, row) in mob.iter_mut().enumerate() {
                row[j] = col[2 * m + a];
            }
        }
        let mg: Vec<[f64; 3]> =
            active.iter().map(|(_, g, _)| [dot3(&mob[0], g), dot3(&mob[1], g), dot3(&mob[2], g)]).collect();
        let k = active.len();
        let a: Vec<f64> = (0..k * k).map(|ij| dot3(&active[ij / k].1, &mg[ij % k])).collect();
        let Some(lambda) = contact_forces(&a, &w0) else {
            self.contact_cols = cols;
            let (k, w) =
                active.iter().zip(&w0).fold((0, f64::INFINITY), |acc, (v, &w)| if w < acc.1 { (v.0, w) } else { acc });
            return Err(Error::Contact(format!(
                "vertex {k} would move into a wall at {w:.3e}: no rigid motion keeps the vertices in contact out (the stroke wedges the body)"
            )));
        };
        if let Some((i, l)) = lambda.iter().enumerate().find(|(_, l)| **l > contact.max_force) {
            self.contact_cols = cols;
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
        for (i, x) in self.rhs.iter_mut().enumerate() {
            *x = self.contact_x0[i] + load[0] * cols[0][i] + load[1] * cols[1][i] + load[2] * cols[2][i];
        }
        for (e, l) in self.external.iter_mut().zip(load) {
            *e += l;
        }
        self.contact_cols = cols;
        Ok(())
    }

    /// Distributes the solved densities onto the quadrature points (body frame).
    fn spread_forces(&mut self) {
        let disc = &self.disc;
        for (q, f) in self.quad_force.iter_mut().enumerate() {
            let mut acc = [0.0; 2];
            for &(j, w) in &disc.owners[disc.owner_start[q]..disc.owner_start[q + 1]] {
                acc[0] += w * self.rhs[2 * j];
                acc[1] += w * self.rhs[2 * j + 1];
            }
            *f = acc;
        }
    }

    /// Pressures at the vertices after a solve.
    pub fn vertex_pressures(&self, out: &mut [f64]) {
        let e2 = self.disc.eps * self.disc.eps;
        for (o, &i) in out.iter_mut().zip(&self.disc.vertex_points) {
            let xi = self.xf[i];
            let mut p = 0.0;
            for (xq, f) in self.xq.iter().zip(&self.quad_force) {
                let (px, py) = plane_pressure_row(xi[0] - xq[0], xi[1] - xq[1], e2);
                p += px * f[0] + py * f[1];
            }
            *o = p;
        }
    }

    /// Centroid velocity in the body frame after a solve.
    fn centroid_velocity_body(&self) -> [f64; 2] {
        let m = self.disc.force.len();
        let (u, v, om) = (self.rhs[2 * m], self.rhs[2 * m + 1], self.rhs[2 * m + 2]);
        let l = self.swimmer.link_length();
        let links = self.swimmer.links();
        let mut acc = [0.0; 2];
        for k in 0..links {
            let d = self.dir[k];
            let mid = [self.start[k][0] + 0.5 * l * d[0], self.start[k][1] + 0.5 * l * d[1]];
            let vd = self.deformation_velocity(k, 0.5 * l);
            acc[0] += u - om * mid[1] + vd[0];
            acc[1] += v + om * mid[0] + vd[1];
        }
        [acc[0] / links as f64, acc[1] / links as f64]
    }

    /// Force and torque residuals (norms) after a solve.
    fn residuals(&self) -> (f64, f64) {
        let (mut fx, mut fy, mut t) = (0.0, 0.0, 0.0);
        for (x, f) in self.xq.iter().zip(&self.quad_force) {
            fx += f[0];
            fy += f[1];
            t += x[0] * f[1] - x[1] * f[0];
        }
        let [ex, ey, et] = self.external;
        let (fx, fy, t) = (fx - ex, fy - ey, t - et);
        ((fx * fx + fy * fy).sqrt(), t.abs())
    }
}
