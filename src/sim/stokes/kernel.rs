//! Regularized Stokeslet kernels: velocity and pressure of a regularized point force in 3D.
//!
//! The blob is that of Cortez, Fauci & Medovikov (2005),
//! `phi_eps(r) = 15 eps^4 / (8 pi (r^2 + eps^2)^(7/2))`. With `x` the vector from the force
//! point to the evaluation point and `r = |x|`:
//!
//! - velocity `u = [f (r^2 + 2 eps^2) + (f.x) x] / (8 pi mu (r^2 + eps^2)^(3/2))`
//! - pressure `p = (f.x) (2 r^2 + 5 eps^2) / (8 pi (r^2 + eps^2)^(5/2))`
//!
//! # The in-plane reduction
//! A planar swimmer lies in `z = 0` and moves in that plane. For a force point and an
//! evaluation point both in the plane, `x_z = 0`, so the velocity kernel has no coupling
//! between in-plane force components and `u_z`, nor between `f_z` and `(u_x, u_y)`:
//! `S = [[S_xx, S_xy, 0], [S_xy, S_yy, 0], [0, 0, S_zz]]`. The body's velocity has `u_z = 0`
//! everywhere, so the `z` equations read `S_zz f_z = 0` and, the regularized Stokeslet
//! matrix being non-singular, give `f_z = 0` exactly. The in-plane problem with 2 unknowns
//! per point is therefore the full 3D problem, not an approximation. The 3D functions below
//! are kept for evaluating the flow off the plane (plots, sensors) and for testing this.

use std::f64::consts::PI;

/// `1 / (8 pi)`, the prefactor of both kernels.
pub const INV_8PI: f64 = 1.0 / (8.0 * PI);

/// Fluid velocity at offset `x` (evaluation point minus force point) from a regularized
/// point force `f` in 3D, viscosity `mu`, regularization `eps`.
pub fn velocity_3d(f: [f64; 3], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
    let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    let e2 = eps * eps;
    let d = r2 + e2;
    let inv = INV_8PI / (mu * d * d.sqrt());
    let fx = f[0] * x[0] + f[1] * x[1] + f[2] * x[2];
    let a = r2 + 2.0 * e2;
    [(f[0] * a + fx * x[0]) * inv, (f[1] * a + fx * x[1]) * inv, (f[2] * a + fx * x[2]) * inv]
}

/// Pressure at offset `x` from a regularized point force `f` in 3D (independent of `mu`).
pub fn pressure_3d(f: [f64; 3], x: [f64; 3], eps: f64) -> f64 {
    let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    let e2 = eps * eps;
    let d = r2 + e2;
    let fx = f[0] * x[0] + f[1] * x[1] + f[2] * x[2];
    fx * (2.0 * r2 + 5.0 * e2) * INV_8PI / (d * d * d.sqrt())
}

/// The in-plane 2x2 velocity block `(S_xx, S_xy, S_yy)` for an in-plane offset `(dx, dy)`,
/// with `eps2 = eps^2`; includes `1 / (8 pi)` but not `1 / mu`.
#[inline(always)]
pub fn plane_velocity_block(dx: f64, dy: f64, eps2: f64) -> (f64, f64, f64) {
    let r2 = dx * dx + dy * dy;
    let d = r2 + eps2;
    let inv = INV_8PI / (d * d.sqrt());
    let a = (r2 + 2.0 * eps2) * inv;
    (a + dx * dx * inv, dx * dy * inv, a + dy * dy * inv)
}

/// The in-plane pressure row `(P_x, P_y)`: `p = P_x f_x + P_y f_y` for an in-plane offset.
#[inline(always)]
pub fn plane_pressure_row(dx: f64, dy: f64, eps2: f64) -> (f64, f64) {
    let r2 = dx * dx + dy * dy;
    let d = r2 + eps2;
    let c = (2.0 * r2 + 5.0 * eps2) * INV_8PI / (d * d * d.sqrt());
    (dx * c, dy * c)
}

/// Velocity at `x` induced by regularized point forces `forces` at `points` (all 3D).
pub fn velocity_at(points: &[[f64; 3]], forces: &[[f64; 3]], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
    let mut u = [0.0; 3];
    for (p, f) in points.iter().zip(forces) {
        let v = velocity_3d(*f, [x[0] - p[0], x[1] - p[1], x[2] - p[2]], eps, mu);
        u[0] += v[0];
        u[1] += v[1];
        u[2] += v[2];
    }
    u
}

/// Pressure at `x` induced by regularized point forces `forces` at `points` (all 3D).
pub fn pressure_at(points: &[[f64; 3]], forces: &[[f64; 3]], x: [f64; 3], eps: f64) -> f64 {
    points.iter().zip(forces).map(|(p, f)| pressure_3d(*f, [x[0] - p[0], x[1] - p[1], x[2] - p[2]], eps)).sum()
}
