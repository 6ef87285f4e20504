//! The first stage of a solve: the body-frame positions of the links, force points and
//! quadrature points for the shape, and the deformation velocities from the hinge rates.

use super::Solver;
use crate::sim::swimmer::{Pose, Topology};

/// Body-frame geometry of the current solve (vertex 0 at the origin, link 1 along x).
pub(super) struct BodyGeometry {
    /// Unit direction of each link.
    pub(super) dir: Vec<[f64; 2]>,
    /// The vertices (a ring's vertex 0 again at the end, where its last link ends); link `k`
    /// starts at vertex `Swimmer::link_start(k)` (= `k` but for a star's arms).
    pub(super) start: Vec<[f64; 2]>,
    /// Direction of each link (radians; only a star reads it, to branch at the hub).
    pub(super) phi: Vec<f64>,
    /// Rotation rate of each link relative to link 1 (sum of the hinge rates before it).
    pub(super) psi: Vec<f64>,
    /// Deformation velocity of each vertex, indexed as [`Self::start`].
    pub(super) vstart: Vec<[f64; 2]>,
    /// The force points.
    pub(super) xf: Vec<[f64; 2]>,
    /// The quadrature points.
    pub(super) xq: Vec<[f64; 2]>,
    /// The quadrature points again as separate x and y arrays, for the vectorized kernel rows.
    pub(super) qx: Vec<f64>,
    /// See [`Self::qx`].
    pub(super) qy: Vec<f64>,
}

impl BodyGeometry {
    /// Buffers for `links` links, `m` force points and `nq` quadrature points.
    pub(super) fn new(links: usize, m: usize, nq: usize) -> Self {
        Self {
            dir: vec![[0.0; 2]; links],
            start: vec![[0.0; 2]; links + 1],
            phi: vec![0.0; links],
            psi: vec![0.0; links],
            vstart: vec![[0.0; 2]; links + 1],
            xf: vec![[0.0; 2]; m],
            xq: vec![[0.0; 2]; nq],
            qx: vec![0.0; nq],
            qy: vec![0.0; nq],
        }
    }
}

impl Solver {
    /// Places links and points in the body frame and computes the deformation velocities.
    pub(super) fn place(&mut self, theta: &[f64], rates: &[f64]) {
        let l = self.swimmer.link_length();
        let links = self.swimmer.links();
        let g = &mut self.geometry;
        g.start[0] = [0.0; 2];
        g.vstart[0] = [0.0; 2];
        if self.swimmer.topology() == Topology::Star {
            // A tree: each link from its parent's direction and its start vertex.
            let sw = self.swimmer;
            sw.body_directions(theta, &mut g.phi);
            for k in 0..links {
                let (s, c) = g.phi[k].sin_cos();
                g.dir[k] = [c, s];
                g.psi[k] = match sw.link_parent(k) {
                    None => 0.0,
                    Some(p) => g.psi[p] + rates[k - 1],
                };
                let (from, v) = (g.start[sw.link_start(k)], g.vstart[sw.link_start(k)]);
                let w = g.psi[k];
                g.start[k + 1] = [from[0] + l * c, from[1] + l * s];
                g.vstart[k + 1] = [v[0] - l * w * s, v[1] + l * w * c];
            }
        } else {
            self.place_path(theta, rates);
        }
        let g = &mut self.geometry;
        let sw = self.swimmer;
        for (x, p) in g.xf.iter_mut().zip(&self.disc.force) {
            let (st, d) = (g.start[sw.link_start(p.link)], g.dir[p.link]);
            *x = [st[0] + p.s * d[0], st[1] + p.s * d[1]];
        }
        for (q, p) in self.disc.quad.iter().enumerate() {
            let (st, d) = (g.start[sw.link_start(p.link)], g.dir[p.link]);
            g.xq[q] = [st[0] + p.s * d[0], st[1] + p.s * d[1]];
            g.qx[q] = g.xq[q][0];
            g.qy[q] = g.xq[q][1];
        }
    }

    /// The links of a chain or ring, one after the other from vertex 0.
    fn place_path(&mut self, theta: &[f64], rates: &[f64]) {
        let l = self.swimmer.link_length();
        let links = self.swimmer.links();
        let g = &mut self.geometry;
        let (mut phi, mut psi) = (0.0f64, 0.0);
        for k in 0..links {
            let (s, c) = phi.sin_cos();
            g.dir[k] = [c, s];
            g.psi[k] = psi;
            g.start[k + 1] = [g.start[k][0] + l * c, g.start[k][1] + l * s];
            g.vstart[k + 1] = [g.vstart[k][0] - l * psi * s, g.vstart[k][1] + l * psi * c];
            if k < theta.len() {
                phi += theta[k];
                psi += rates[k];
            }
        }
    }

    /// Deformation velocity (body frame) of the body point `(link, s)`.
    pub(super) fn deformation_velocity(&self, link: usize, s: f64) -> [f64; 2] {
        let g = &self.geometry;
        let (v, d, w) = (g.vstart[self.swimmer.link_start(link)], g.dir[link], g.psi[link]);
        [v[0] - s * w * d[1], v[1] + s * w * d[0]]
    }

    /// The vertices as (body-frame, lab-frame) positions for `pose`. Needs [`Self::place`] first.
    pub(super) fn lab_vertices(&self, pose: Pose) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + Clone + '_ {
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        self.geometry.start[..self.swimmer.vertices_count()]
            .iter()
            .map(move |v| (*v, [pose.x + c * v[0] - s * v[1], pose.y + s * v[0] + c * v[1]]))
    }
}
