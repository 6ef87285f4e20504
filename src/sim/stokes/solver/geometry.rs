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
    /// Each link's length over its rest length, and that ratio's rate (1 and 0 when rigid).
    pub(super) stretch: Vec<f64>,
    /// See [`Self::stretch`].
    pub(super) stretch_rate: Vec<f64>,
    /// An extensible body's quadrature weights at rest (members', owners'), which every
    /// placement scales by the stretch of each quadrature point's link; `None` when rigid.
    pub(super) rest_weights: Option<(Vec<f64>, Vec<f64>)>,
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
            stretch: vec![1.0; links],
            stretch_rate: vec![0.0; links],
            rest_weights: None,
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
        let sw = self.swimmer;
        let extensible = sw.extension().is_some();
        if sw.topology() == Topology::Star || extensible {
            // A tree (the path of a chain or ring is one): each link from its parent's
            // direction and its start vertex, at its current length.
            sw.body_directions(theta, &mut g.phi);
            for k in 0..links {
                let (s, c) = g.phi[k].sin_cos();
                g.dir[k] = [c, s];
                g.psi[k] = match sw.link_parent(k) {
                    None => 0.0,
                    Some(p) => g.psi[p] + rates[k - 1],
                };
                if extensible {
                    let i = sw.hinges() + k;
                    (g.stretch[k], g.stretch_rate[k]) = (1.0 + theta[i], rates[i]);
                }
                let (lk, ldot) = (l * g.stretch[k], l * g.stretch_rate[k]);
                let (from, v) = (g.start[sw.link_start(k)], g.vstart[sw.link_start(k)]);
                let w = g.psi[k];
                g.start[k + 1] = [from[0] + lk * c, from[1] + lk * s];
                g.vstart[k + 1] = if extensible {
                    [v[0] - lk * w * s + ldot * c, v[1] + lk * w * c + ldot * s]
                } else {
                    [v[0] - l * w * s, v[1] + l * w * c]
                };
            }
        } else {
            self.place_path(theta, rates);
        }
        let g = &mut self.geometry;
        // A point keeps its fraction of its link: its arc from the link's start stretches.
        let at = |p: &crate::sim::stokes::discretization::BodyPoint, g: &BodyGeometry| {
            let (st, d) = (g.start[sw.link_start(p.link)], g.dir[p.link]);
            let s = if extensible { p.s * g.stretch[p.link] } else { p.s };
            [st[0] + s * d[0], st[1] + s * d[1]]
        };
        for (j, p) in self.disc.force.iter().enumerate() {
            g.xf[j] = at(p, g);
        }
        for (q, p) in self.disc.quad.iter().enumerate() {
            g.xq[q] = at(p, g);
            g.qx[q] = g.xq[q][0];
            g.qy[q] = g.xq[q][1];
        }
        if let Some((members, owners)) = &g.rest_weights {
            // The quadrature weights are arc lengths: they stretch with their links.
            // (In place, every solve: no buffer beside the weights themselves.)
            let disc = &mut self.disc;
            let quad = &disc.quad;
            for (m, &w) in disc.members.iter_mut().zip(members) {
                m.1 = w * g.stretch[quad[m.0].link];
            }
            for (q, p) in quad.iter().enumerate() {
                let range = disc.owner_start[q]..disc.owner_start[q + 1];
                for (o, &w) in disc.owners[range.clone()].iter_mut().zip(&owners[range]) {
                    o.1 = w * g.stretch[p.link];
                }
            }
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
        if self.swimmer.extension().is_some() {
            // The point slides along its stretching link as well as turning with it.
            let (s, sdot) = (s * g.stretch[link], s * g.stretch_rate[link]);
            return [v[0] - s * w * d[1] + sdot * d[0], v[1] + s * w * d[0] + sdot * d[1]];
        }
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
