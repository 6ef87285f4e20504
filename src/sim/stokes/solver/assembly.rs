//! The second stage of a solve: the bordered Stokeslet system (no-slip rows, force and torque
//! balance rows) and its right-hand side, in the body frame.

use super::images::ImageRows;
use super::{SolveInput, Solver};
use crate::sim::stokes::kernel::plane_velocity_block;
use crate::sim::stokes::medium::{Medium, brinkman_plane_velocity_block};

/// The bordered system of the current solve and what its assembly and its solution fill.
pub(super) struct BorderedSystem {
    /// The matrix, row-major `n x n` (`n = 2M + 3`); the fast path factors it in place.
    pub(super) matrix: Vec<f64>,
    /// The right-hand side, overwritten by the solution (`g_0x, g_0y, .., U, V, Omega`).
    pub(super) rhs: Vec<f64>,
    /// The regularized force on each quadrature point after the solve (body frame).
    pub(super) quad_force: Vec<[f64; 2]>,
    /// One row of kernel values over the quadrature points: `xx, xy, yy`, `nq` each.
    pub(super) kernel_row: Vec<f64>,
    /// The external force and torque of the current solve, body frame.
    pub(super) external: [f64; 3],
}

impl BorderedSystem {
    /// Buffers for `m` force points and `nq` quadrature points.
    pub(super) fn new(m: usize, nq: usize) -> Self {
        let n = 2 * m + 3;
        Self {
            matrix: vec![0.0; n * n],
            rhs: vec![0.0; n],
            quad_force: vec![[0.0; 2]; nq],
            kernel_row: vec![0.0; 3 * nq],
            external: [0.0; 3],
        }
    }
}

/// The no-slip rows of the bordered system and what filling them needs.
pub(super) struct VelocityRows<'a> {
    pub(super) matrix: &'a mut [f64],
    pub(super) xf: &'a [[f64; 2]],
    pub(super) qx: &'a [f64],
    pub(super) qy: &'a [f64],
    pub(super) e2: f64,
    pub(super) inv_mu: f64,
    pub(super) medium: Medium,
    pub(super) kxx: &'a mut [f64],
    pub(super) kxy: &'a mut [f64],
    pub(super) kyy: &'a mut [f64],
    pub(super) member_start: &'a [usize],
    pub(super) members: &'a [(usize, f64)],
}

impl VelocityRows<'_> {
    /// Kernel values of one collocation row over all quadrature points first (a loop the
    /// compiler vectorizes), then summed into the force points' columns.
    fn fill(self) {
        let m = self.xf.len();
        let n = 2 * m + 3;
        let (e2, inv_mu) = (self.e2, self.inv_mu);
        for (i, xi) in self.xf.iter().enumerate() {
            let row =
                self.qx.iter().zip(self.qy).zip(self.kxx.iter_mut()).zip(self.kxy.iter_mut()).zip(self.kyy.iter_mut());
            // One loop per medium, so that the Stokes one stays a plain loop the compiler vectorizes.
            match self.medium {
                Medium::Newtonian => {
                    for ((((&qx, &qy), kxx), kxy), kyy) in row {
                        let (sxx, sxy, syy) = plane_velocity_block(xi[0] - qx, xi[1] - qy, e2);
                        *kxx = sxx * inv_mu;
                        *kxy = sxy * inv_mu;
                        *kyy = syy * inv_mu;
                    }
                }
                Medium::Brinkman { alpha } => {
                    for ((((&qx, &qy), kxx), kxy), kyy) in row {
                        let (sxx, sxy, syy) = brinkman_plane_velocity_block(xi[0] - qx, xi[1] - qy, e2, alpha);
                        *kxx = sxx * inv_mu;
                        *kxy = sxy * inv_mu;
                        *kyy = syy * inv_mu;
                    }
                }
            }
            let (row_x, rest) = self.matrix[2 * i * n..].split_at_mut(n);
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
}

impl Solver {
    /// Builds the bordered system in `self.system.matrix` and the right-hand side in
    /// `self.system.rhs`. Needs [`Self::place`] first.
    pub(super) fn assemble(&mut self, input: &SolveInput) {
        self.set_image_planes(input.pose);
        let m = self.disc.force.len();
        let n = 2 * m + 3;
        let e2 = self.disc.eps * self.disc.eps;
        let inv_mu = 1.0 / self.mu;
        let disc = &self.disc;
        let g = &self.geometry;
        let nq = g.xq.len();
        let (kxx, rest) = self.system.kernel_row.split_at_mut(nq);
        let (kxy, kyy) = rest.split_at_mut(nq);
        VelocityRows {
            matrix: &mut self.system.matrix,
            xf: &g.xf,
            qx: &g.qx,
            qy: &g.qy,
            e2,
            inv_mu,
            medium: self.medium,
            kxx,
            kxy,
            kyy,
            member_start: &disc.member_start,
            members: &disc.members,
        }
        .fill();
        let mut k = std::mem::take(&mut self.system.matrix);
        if let Some(images) = self.image_rows(input) {
            images.add_to(&mut k, n);
        }
        // Force and torque balance rows: only these accumulate.
        let disc = &self.disc;
        k[2 * m * n..].iter_mut().for_each(|v| *v = 0.0);
        for (q, xq) in self.geometry.xq.iter().enumerate() {
            for &(j, w) in &disc.owners[disc.owner_start[q]..disc.owner_start[q + 1]] {
                k[2 * m * n + 2 * j] += w;
                k[(2 * m + 1) * n + 2 * j + 1] += w;
                k[(2 * m + 2) * n + 2 * j] -= w * xq[1];
                k[(2 * m + 2) * n + 2 * j + 1] += w * xq[0];
            }
        }
        self.system.matrix = k;
        self.assemble_rhs(input);
    }

    /// The image planes' part of the no-slip rows for `input`, or `None` without planes.
    /// Needs [`Self::set_image_planes`] first.
    fn image_rows(&mut self, input: &SolveInput) -> Option<ImageRows<'_>> {
        let im = &mut self.images;
        if im.planes.is_empty() {
            return None;
        }
        Some(ImageRows {
            origin: [input.pose.x, input.pose.y],
            cos: input.pose.heading.cos(),
            sin: input.pose.heading.sin(),
            xf: &self.geometry.xf,
            e2: self.disc.eps * self.disc.eps,
            inv_mu: 1.0 / self.mu,
            member_start: &self.disc.member_start,
            members: &self.disc.members,
            planes: &im.planes,
            src_x: &im.src_x,
            src_y: &im.src_y,
            image: &mut im.image,
        })
    }

    /// What a solve in SIMD lanes takes from this swimmer's own solver ([`super::lanes`]):
    /// the right-hand side in `self.system.rhs` and, when the solve has image planes, their
    /// part of the no-slip rows in the force columns of `self.system.matrix` (the rest of
    /// those rows zero); returns whether there are image planes. Needs [`Self::place`] first.
    pub(super) fn assemble_for_lanes(&mut self, input: &SolveInput) -> bool {
        self.set_image_planes(input.pose);
        let n = self.system_size();
        let m = self.disc.force.len();
        let has_images = !self.images.planes.is_empty();
        if has_images {
            for row in self.system.matrix[..2 * m * n].chunks_exact_mut(n) {
                row[..2 * m].iter_mut().for_each(|v| *v = 0.0);
            }
            let mut matrix = std::mem::take(&mut self.system.matrix);
            if let Some(images) = self.image_rows(input) {
                images.add_to(&mut matrix, n);
            }
            self.system.matrix = matrix;
        }
        self.assemble_rhs(input);
        has_images
    }

    /// The right-hand side: deformation velocity minus the ambient flow in the no-slip rows,
    /// the external load (body frame) in the balance rows.
    fn assemble_rhs(&mut self, input: &SolveInput) {
        let m = self.disc.force.len();
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        for i in 0..m {
            let p = self.disc.force[i];
            let mut u = self.deformation_velocity(p.link, p.s);
            if let Some(flow) = input.flow {
                let x = self.geometry.xf[i];
                let lab = [input.pose.x + c * x[0] - s * x[1], input.pose.y + s * x[0] + c * x[1]];
                let f = flow.velocity(lab, input.time);
                u[0] -= c * f[0] + s * f[1];
                u[1] -= -s * f[0] + c * f[1];
            }
            self.system.rhs[2 * i] = u[0];
            self.system.rhs[2 * i + 1] = u[1];
        }
        let rhs = &mut self.system.rhs;
        rhs[2 * m] = 0.0;
        rhs[2 * m + 1] = 0.0;
        rhs[2 * m + 2] = 0.0;
        self.system.external = [0.0; 3];
        let around = &self.surroundings;
        if around.wall.is_some() || around.load.is_some() || around.obstacle.is_some() {
            self.system.external = self.external_load_body(input);
            self.system.rhs[2 * m..].copy_from_slice(&self.system.external);
        }
    }
}
