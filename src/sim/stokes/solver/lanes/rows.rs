//! The lanes' bordered systems: the free no-slip rows (kernel values over the quadrature
//! points, summed into the force points' columns), the rigid-motion columns and the force and
//! torque balance rows, with the scalar assembly's arithmetic in the same order (so each lane's
//! matrix is the scalar one bit for bit).

use super::LaneShape;
use crate::sim::stokes::kernel::INV_8PI;
use crate::sim::stokes::medium::{Medium, brinkman_plane_velocity_block};

/// Each lane's own weights of the members and of the owners (extensible links).
pub(super) type LaneWeights<'a, const W: usize> = (&'a [[f64; W]], &'a [[f64; W]]);

/// Fills the no-slip and balance rows of the augmented lane systems `system` (`n` rows of
/// `n + 1` lane vectors; the right-hand side column is left alone) from the lanes' `points`
/// (force points' `x`, `y`, then quadrature points' `x`, `y`), using `kernel` (`3 nq` lane
/// vectors) for one row's kernel values. `lane_weights` (the members' and the owners'
/// weights per lane) replaces the shared weights of `shape` when the links stretch.
#[inline(always)]
pub(super) fn assemble<const W: usize>(
    shape: &LaneShape,
    lane_weights: Option<LaneWeights<W>>,
    points: &[[f64; W]],
    kernel: &mut [[f64; W]],
    system: &mut [[f64; W]],
) {
    let (m, nq) = (shape.m, shape.nq);
    let n = 2 * m + 3;
    let s = n + 1;
    let (fx, rest) = points.split_at(m);
    let (fy, rest) = rest.split_at(m);
    let (qx, rest) = rest.split_at(nq);
    let qy = &rest[..nq];
    let (kxx, rest) = kernel.split_at_mut(nq);
    let (kxy, rest) = rest.split_at_mut(nq);
    let kyy = &mut rest[..nq];
    let e2 = shape.e2;
    let inv_mu = shape.inv_mu;
    for i in 0..m {
        let (xi, yi) = (fx[i], fy[i]);
        for q in 0..nq {
            let (a, b) = (qx[q], qy[q]);
            let (mut oxx, mut oxy, mut oyy) = ([0.0; W], [0.0; W], [0.0; W]);
            match shape.medium {
                Medium::Newtonian => {
                    for l in 0..W {
                        // `plane_velocity_block` times `1 / mu`, in the same order.
                        let (dx, dy) = (xi[l] - a[l], yi[l] - b[l]);
                        let r2 = dx * dx + dy * dy;
                        let d = r2 + e2;
                        let inv = INV_8PI / (d * d.sqrt());
                        let c = (r2 + 2.0 * e2) * inv;
                        oxx[l] = (c + dx * dx * inv) * inv_mu;
                        oxy[l] = dx * dy * inv * inv_mu;
                        oyy[l] = (c + dy * dy * inv) * inv_mu;
                    }
                }
                Medium::Brinkman { alpha } => {
                    // The scalar kernel per lane (its series or closed form depends on the
                    // distance, so the lanes branch apart); the same function as the scalar
                    // assembly, so the same bits.
                    for l in 0..W {
                        let (sxx, sxy, syy) = brinkman_plane_velocity_block(xi[l] - a[l], yi[l] - b[l], e2, alpha);
                        oxx[l] = sxx * inv_mu;
                        oxy[l] = sxy * inv_mu;
                        oyy[l] = syy * inv_mu;
                    }
                }
            }
            kxx[q] = oxx;
            kxy[q] = oxy;
            kyy[q] = oyy;
        }
        let (row_x, rest) = system[2 * i * s..].split_at_mut(s);
        let row_y = &mut rest[..s];
        for j in 0..m {
            let (mut axx, mut axy, mut ayy) = ([0.0; W], [0.0; W], [0.0; W]);
            let range = shape.member_start[j]..shape.member_start[j + 1];
            match lane_weights {
                None => {
                    for &(q, w) in &shape.members[range] {
                        for l in 0..W {
                            axx[l] += kxx[q][l] * w;
                            axy[l] += kxy[q][l] * w;
                            ayy[l] += kyy[q][l] * w;
                        }
                    }
                }
                Some((member_w, _)) => {
                    for (&(q, _), w) in shape.members[range.clone()].iter().zip(&member_w[range]) {
                        for l in 0..W {
                            axx[l] += kxx[q][l] * w[l];
                            axy[l] += kxy[q][l] * w[l];
                            ayy[l] += kyy[q][l] * w[l];
                        }
                    }
                }
            }
            row_x[2 * j] = axx;
            row_x[2 * j + 1] = axy;
            row_y[2 * j] = axy;
            row_y[2 * j + 1] = ayy;
        }
        let neg_x = xi.map(|v| -v);
        row_x[2 * m] = [-1.0; W];
        row_x[2 * m + 1] = [0.0; W];
        row_x[2 * m + 2] = yi;
        row_y[2 * m] = [0.0; W];
        row_y[2 * m + 1] = [-1.0; W];
        row_y[2 * m + 2] = neg_x;
    }
    // Force and torque balance rows: the quadrature points' weights, shared by all lanes, and
    // their moments about vertex 0.
    for r in 2 * m..n {
        system[r * s..r * s + n].iter_mut().for_each(|v| *v = [0.0; W]);
    }
    for q in 0..nq {
        let (x, y) = (qx[q], qy[q]);
        let range = shape.owner_start[q]..shape.owner_start[q + 1];
        for (o, &(j, w)) in range.clone().zip(&shape.owners[range]) {
            // The lane's own weight when the links stretch.
            let w = lane_weights.map_or([w; W], |(_, owner_w)| owner_w[o]);
            for l in 0..W {
                system[2 * m * s + 2 * j][l] += w[l];
                system[(2 * m + 1) * s + 2 * j + 1][l] += w[l];
                system[(2 * m + 2) * s + 2 * j][l] -= w[l] * y[l];
                system[(2 * m + 2) * s + 2 * j + 1][l] += w[l] * x[l];
            }
        }
    }
}
