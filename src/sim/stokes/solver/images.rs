//! The image systems of the plane wall and of the plate's tangent plane: which planes a solve
//! uses, and their image blocks added to the no-slip rows.

use super::Solver;
#[cfg(doc)]
use super::assembly::VelocityRows;
use crate::sim::stokes::wall::{PlateHydrodynamics, PlateObstacle, TiltedWall, VertexNear, plane_wall_image_block};
use crate::sim::swimmer::Pose;

/// The image planes of the current solve and their work buffers.
pub(super) struct ImageScratch {
    /// The planes (the wall's first, then the plate's tangent plane).
    pub(super) planes: Vec<TiltedWall>,
    /// The quadrature points in each plane's wall frame (along it, height), `nq` per plane.
    pub(super) src_x: Vec<f64>,
    /// See [`Self::src_x`].
    pub(super) src_y: Vec<f64>,
    /// The image kernel of one row: `xx, xy, yx, yy`, `nq` each.
    pub(super) image: Vec<f64>,
    /// The plate's distance and normal at each vertex of the current solve (found with its
    /// image plane; empty when the plate has none).
    pub(super) plate_near: Vec<VertexNear>,
}

impl ImageScratch {
    /// Buffers for `links` links and `nq` quadrature points.
    pub(super) fn new(links: usize, nq: usize) -> Self {
        Self {
            planes: Vec::with_capacity(2),
            src_x: Vec::with_capacity(2 * nq),
            src_y: Vec::with_capacity(2 * nq),
            image: vec![0.0; 4 * nq],
            plate_near: Vec::with_capacity(links + 1),
        }
    }
}

/// The image planes' part of the no-slip rows and what computing it needs.
pub(super) struct ImageRows<'a> {
    /// Lab position of vertex 0.
    pub(super) origin: [f64; 2],
    pub(super) cos: f64,
    pub(super) sin: f64,
    /// The force (collocation) points, body frame.
    pub(super) xf: &'a [[f64; 2]],
    pub(super) e2: f64,
    pub(super) inv_mu: f64,
    pub(super) member_start: &'a [usize],
    pub(super) members: &'a [(usize, f64)],
    /// The planes of this solve (the floor first, then the plate's tangent plane).
    pub(super) planes: &'a [TiltedWall],
    /// The quadrature points in each plane's wall frame (along it, height), `nq` per plane.
    pub(super) src_x: &'a [f64],
    pub(super) src_y: &'a [f64],
    /// The image kernel of one row: `xx, xy, yx, yy`, `nq` each.
    pub(super) image: &'a mut [f64],
}

impl ImageRows<'_> {
    /// Adds the planes' image blocks to the force columns of the no-slip rows of the row-major
    /// `n x n` `matrix`: each plane's block at the lab positions (in its wall frame, turned
    /// into the lab frame), summed over each force point's members and rotated into the body
    /// frame (`R^T I R`). The free block ([`VelocityRows::fill`]) comes from body-frame
    /// offsets, so the near-singular part keeps its accuracy wherever the swimmer is.
    pub(super) fn add_to(self, matrix: &mut [f64], n: usize) {
        let m = self.xf.len();
        let (e2, inv_mu) = (self.e2, self.inv_mu);
        let (c, s) = (self.cos, self.sin);
        let nq = self.src_x.len() / self.planes.len().max(1);
        let (ixx, rest) = self.image.split_at_mut(nq);
        let (ixy, rest) = rest.split_at_mut(nq);
        let (iyx, iyy) = rest.split_at_mut(nq);
        for (i, xi) in self.xf.iter().enumerate() {
            // Lab position of the collocation point.
            let xl = self.origin[0] + c * xi[0] - s * xi[1];
            let yl = self.origin[1] + s * xi[0] + c * xi[1];
            for (k, plane) in self.planes.iter().enumerate() {
                let [tx, ty] = plane.to_frame([xl, yl]);
                let (sx, sy) = (&self.src_x[k * nq..(k + 1) * nq], &self.src_y[k * nq..(k + 1) * nq]);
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
            let (row_x, rest) = matrix[2 * i * n..].split_at_mut(n);
            let row_y = &mut rest[..n];
            for j in 0..m {
                let (mut bxx, mut bxy, mut byx, mut byy) = (0.0, 0.0, 0.0, 0.0);
                for &(q, wq) in &self.members[self.member_start[j]..self.member_start[j + 1]] {
                    bxx += ixx[q] * wq;
                    bxy += ixy[q] * wq;
                    byx += iyx[q] * wq;
                    byy += iyy[q] * wq;
                }
                // R^T B R with R = [[c, -s], [s, c]]: first B R, then R^T.
                let (m00, m01) = (bxx * c + bxy * s, bxy * c - bxx * s);
                let (m10, m11) = (byx * c + byy * s, byy * c - byx * s);
                row_x[2 * j] += c * m00 + s * m10;
                row_x[2 * j + 1] += c * m01 + s * m11;
                row_y[2 * j] += c * m10 - s * m00;
                row_y[2 * j + 1] += c * m11 - s * m01;
            }
        }
    }
}

/// Adds the image blocks of `plane` at the lab point `x` from the quadrature points `(sx, sy)`
/// (in `plane`'s frame) into `rows = (xx, xy, yx, yy)`, lab frame, divided by `mu`.
pub(super) fn add_image_row(
    plane: &TiltedWall,
    x: [f64; 2],
    sx: &[f64],
    sy: &[f64],
    e2: f64,
    inv_mu: f64,
    rows: (&mut [f64], &mut [f64], &mut [f64], &mut [f64]),
) {
    let t = plane.to_frame(x);
    if plane.normal == [0.0, 1.0] {
        image_row::<true, false>(plane, t, sx, sy, e2, inv_mu, rows);
    } else {
        image_row::<false, false>(plane, t, sx, sy, e2, inv_mu, rows);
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

impl Solver {
    /// The image planes for `pose` (the wall's, then the plate's tangent plane nearest the
    /// body) and the quadrature points in each plane's frame. Needs [`Self::place`] first.
    pub(super) fn set_image_planes(&mut self, pose: Pose) {
        // The plate's distance at every vertex, once per solve: the image plane needs the
        // nearest, and the steric force reuses them (`external_load_body`).
        let mut near = std::mem::take(&mut self.images.plate_near);
        near.clear();
        let plate = match &self.surroundings.obstacle {
            Some((plate, _, PlateHydrodynamics::TangentPlane)) => {
                near.extend(self.lab_vertices(pose).map(|(_, p)| (p, plate.distance(p))));
                PlateObstacle::image_plane_of(&near)
            }
            _ => None,
        };
        self.images.plate_near = near;
        let im = &mut self.images;
        im.planes.clear();
        if let Some(w) = &self.surroundings.wall {
            im.planes.push(TiltedWall { origin: [0.0, w.wall.y], normal: [0.0, 1.0] });
        }
        im.planes.extend(plate);
        im.src_x.clear();
        im.src_y.clear();
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        for plane in &im.planes {
            for q in &self.geometry.xq {
                let [a, h] = plane.to_frame([pose.x + c * q[0] - s * q[1], pose.y + s * q[0] + c * q[1]]);
                im.src_x.push(a);
                im.src_y.push(h);
            }
        }
    }
}
