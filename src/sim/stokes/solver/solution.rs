//! The last stage of a solve: what it returns, and the quantities read off the solved system
//! (forces on the quadrature points, pressures, the centroid's velocity, the residuals).

use super::{RigidMotion, Solver};
use crate::sim::stokes::medium::Medium;
use crate::sim::stokes::wall::{PlaneWall, TiltedWall};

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
    /// The medium: [`Self::velocity_at`] and [`Self::pressure_at`] use its kernel.
    pub medium: Medium,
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
                None => self.medium.velocity_3d(f3, [x[0] - p[0], x[1] - p[1], x[2]], self.eps, self.mu),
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
            .map(|(p, f)| self.medium.pressure_3d([f[0], f[1], 0.0], [x[0] - p[0], x[1] - p[1], x[2]], self.eps))
            .sum()
    }
}

impl Solver {
    /// Distributes the solved densities onto the quadrature points (body frame).
    pub(super) fn spread_forces(&mut self) {
        let disc = &self.disc;
        for (q, f) in self.system.quad_force.iter_mut().enumerate() {
            let mut acc = [0.0; 2];
            for &(j, w) in &disc.owners[disc.owner_start[q]..disc.owner_start[q + 1]] {
                acc[0] += w * self.system.rhs[2 * j];
                acc[1] += w * self.system.rhs[2 * j + 1];
            }
            *f = acc;
        }
    }

    /// Pressures at the vertices after a solve.
    pub fn vertex_pressures(&self, out: &mut [f64]) {
        let e2 = self.disc.eps * self.disc.eps;
        let medium = self.medium;
        for (o, &i) in out.iter_mut().zip(&self.disc.vertex_points) {
            let xi = self.geometry.xf[i];
            let mut p = 0.0;
            for (xq, f) in self.geometry.xq.iter().zip(&self.system.quad_force) {
                let (px, py) = medium.plane_pressure_row(xi[0] - xq[0], xi[1] - xq[1], e2);
                p += px * f[0] + py * f[1];
            }
            *o = p;
        }
    }

    /// Centroid velocity in the body frame after a solve.
    pub(super) fn centroid_velocity_body(&self) -> [f64; 2] {
        let m = self.disc.force.len();
        let (u, v, om) = (self.system.rhs[2 * m], self.system.rhs[2 * m + 1], self.system.rhs[2 * m + 2]);
        let l = self.swimmer.link_length();
        let links = self.swimmer.links();
        let mut acc = [0.0; 2];
        for k in 0..links {
            let d = self.geometry.dir[k];
            let st = self.geometry.start[self.swimmer.link_start(k)];
            // A stretched link's midpoint is half its current length out.
            let half = if self.swimmer.extension().is_some() { 0.5 * l * self.geometry.stretch[k] } else { 0.5 * l };
            let mid = [st[0] + half * d[0], st[1] + half * d[1]];
            let vd = self.deformation_velocity(k, 0.5 * l);
            acc[0] += u - om * mid[1] + vd[0];
            acc[1] += v + om * mid[0] + vd[1];
        }
        [acc[0] / links as f64, acc[1] / links as f64]
    }

    /// Force and torque residuals (norms) after a solve.
    pub(super) fn residuals(&self) -> (f64, f64) {
        let (mut fx, mut fy, mut t) = (0.0, 0.0, 0.0);
        for (x, f) in self.geometry.xq.iter().zip(&self.system.quad_force) {
            fx += f[0];
            fy += f[1];
            t += x[0] * f[1] - x[1] * f[0];
        }
        let [ex, ey, et] = self.system.external;
        let (fx, fy, t) = (fx - ex, fy - ey, t - et);
        ((fx * fx + fy * fy).sqrt(), t.abs())
    }
}
