//! Where the regularized forces sit on a swimmer: force points, quadrature points, weights and
//! the nearest-neighbour assignment between them.
//!
//! Points are laid out in arc length along the body, `K` intervals per link (so `K + 1`
//! points on a link with its ends, neighbours sharing the hinge point). A chain with
//! `N + 1` links has `(N + 1) K + 1` points, a ring `N K`, a star the hub's point and then
//! each arm's `M K` points from the hub out (`K M K + 1`, as many as the chain of as many
//! links). The layout is fixed in the body and does not depend on the shape, so it is built
//! once.
//!
//! - **Nearest neighbour** (Smith 2018; Gallagher & Smith 2021), the default: a coarse set of
//!   force points carries the unknown force densities; a finer set of quadrature points
//!   evaluates the boundary integral, each carrying the density of its nearest force point.
//!   "Nearest" is measured in arc length (a star's: along the body, through the hub between
//!   arms), which equals the Euclidean distance of the straight
//!   body (where the authors computed it) and keeps the assignment fixed. A quadrature point
//!   equally near two force points gives half its weight to each, so mirror-symmetric
//!   configurations give exactly mirror-symmetric systems.
//! - **Plain**: force points are the quadrature points (`force_per_link` of them per link).
//!
//! Quadrature weights (`quadrature_weights`): uniform (the default), every quadrature point
//! weighing the same with the tips included, as in the authors' code, or the trapezoid rule
//! along the body, half weight at the chain's tips. Velocities barely notice the choice
//! (about 1 %); the tip pressure, which the reward reads, is dominated by the quadrature points
//! nearest the tips and moves by about 25 % for a bent chain.

use crate::error::{Result, invalid};
use crate::sim::swimmer::{Swimmer, Topology};
use serde::{Deserialize, Serialize};

/// Which regularized Stokeslet discretization to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Nearest-neighbour: coarse force points, fine quadrature points.
    #[default]
    Nn,
    /// Plain: every point is both a force and a quadrature point.
    Plain,
}

/// How the quadrature points along a chain weigh (a ring has no ends: both rules agree there).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum QuadratureWeights {
    /// The trapezoid rule: the two tip points carry half the spacing.
    Trapezoid,
    /// Every point carries the spacing, the tips included (the authors' code; the default).
    #[default]
    Uniform,
}

/// User settings of the discretization; absent counts take the paper's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscretizationConfig {
    /// `nn` (default) or `plain`.
    #[serde(default)]
    pub method: Method,
    /// Force-point intervals per link; default 4 (chain) or 2 (ring).
    #[serde(default)]
    pub force_per_link: Option<usize>,
    /// Quadrature intervals per link (nn only); default 8 (chain) or 4 (ring).
    #[serde(default)]
    pub quadrature_per_link: Option<usize>,
    /// Regularization `eps` in units of the contour length `L`; default 0.0025.
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    /// Quadrature weights along a chain: `trapezoid` (default) or `uniform`.
    #[serde(default)]
    pub quadrature_weights: QuadratureWeights,
}

fn default_epsilon() -> f64 {
    0.0025
}

impl Default for DiscretizationConfig {
    fn default() -> Self {
        Self {
            method: Method::Nn,
            force_per_link: None,
            quadrature_per_link: None,
            epsilon: default_epsilon(),
            quadrature_weights: QuadratureWeights::default(),
        }
    }
}

/// A point fixed in the body: link index (0-based) and arc length from the link's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPoint {
    /// Link index, 0 = rear link.
    pub link: usize,
    /// Arc length from the start of the link, in `[0, link_length]`.
    pub s: f64,
}

/// The resolved discretization of one swimmer.
#[derive(Debug, Clone)]
pub struct Discretization {
    /// Method in use.
    pub method: Method,
    /// Force-point intervals per link.
    pub force_per_link: usize,
    /// Quadrature intervals per link.
    pub quadrature_per_link: usize,
    /// Regularization length (absolute).
    pub eps: f64,
    /// Force points (collocation points) along the body.
    pub force: Vec<BodyPoint>,
    /// Quadrature points along the body.
    pub quad: Vec<BodyPoint>,
    /// Quadrature weights (arc length), one per quadrature point.
    pub quad_weight: Vec<f64>,
    /// For quadrature point `q`, the range `owner_start[q]..owner_start[q + 1]` of `owners`.
    pub owner_start: Vec<usize>,
    /// `(force index, weight carried)` pairs, grouped by quadrature point: quadrature point
    /// `q` carries `sum (weight * g_force)` of its owners' densities.
    pub owners: Vec<(usize, f64)>,
    /// For force point `j`, the range `member_start[j]..member_start[j + 1]` of `members`.
    pub member_start: Vec<usize>,
    /// `(quadrature index, weight carried)` pairs, grouped by force point (the transpose of
    /// `owners`).
    pub members: Vec<(usize, f64)>,
    /// Indices of the force points at the vertices: chain rear tip, hinges, front tip;
    /// ring vertices 0..N.
    pub vertex_points: Vec<usize>,
}

impl Discretization {
    /// Resolves `config` for `swimmer`.
    pub fn new(swimmer: &Swimmer, config: &DiscretizationConfig) -> Result<Self> {
        let (kf_default, kq_default) = match swimmer.topology() {
            Topology::Chain | Topology::Star => (4, 8),
            Topology::Ring => (2, 4),
        };
        let kf = config.force_per_link.unwrap_or(kf_default);
        if !(1..=512).contains(&kf) {
            return Err(invalid("force_per_link", kf, "must lie in 1..=512"));
        }
        let kq = match config.method {
            Method::Plain => kf,
            Method::Nn => config.quadrature_per_link.unwrap_or(kq_default.max(kf)),
        };
        if !(kf..=4096).contains(&kq) {
            return Err(invalid(
                "quadrature_per_link",
                kq,
                format!("must lie in {kf}..=4096 (at least force_per_link)"),
            ));
        }
        let e = config.epsilon;
        if !(e.is_finite() && e > 0.0 && e < 0.5) {
            return Err(invalid("epsilon", e, "must lie in (0, 0.5) (units of L)"));
        }
        let eps = e * swimmer.length();
        let l = swimmer.link_length();
        let force = layout(swimmer, kf);
        let quad = layout(swimmer, kq);
        let hq = l / kq as f64;
        let closed = swimmer.topology() == Topology::Ring;
        let nq = quad.len();
        let half_tips = !closed && config.quadrature_weights == QuadratureWeights::Trapezoid;
        let star = swimmer.topology() == Topology::Star;
        // A star's tips end each arm (every `M kq`-th point after the hub; the hub too when
        // the star has one arm); a chain's are its ends.
        let arm_points = swimmer.arm_links() * kq;
        let tip = |q: usize| {
            if star {
                (q == 0 && swimmer.arms() == 1) || (q > 0 && q.is_multiple_of(arm_points))
            } else {
                q == 0 || q == nq - 1
            }
        };
        let quad_weight: Vec<f64> = (0..nq).map(|q| if half_tips && tip(q) { 0.5 * hq } else { hq }).collect();

        // Arc positions along the whole body; the ring's distance wraps around. A star's
        // position is (arm, arc from the hub), and two arms meet at the hub.
        let total = swimmer.length();
        let m = swimmer.arm_links();
        let arc = |p: &BodyPoint| {
            if star { (p.link / m, (p.link % m) as f64 * l + p.s) } else { (0, p.link as f64 * l + p.s) }
        };
        let dist = |(ka, a): (usize, f64), (kb, b): (usize, f64)| {
            if ka != kb {
                // Through the hub (the hub's own point has arc 0 on arm 0).
                return a + b;
            }
            let d = (a - b).abs();
            if closed { d.min(total - d) } else { d }
        };
        let mut owner_start = Vec::with_capacity(nq + 1);
        let mut owners = Vec::new();
        let hf = l / kf as f64;
        for (q, qp) in quad.iter().enumerate() {
            let sq = arc(qp);
            let best = force.iter().map(|fp| dist(sq, arc(fp))).fold(f64::INFINITY, f64::min);
            let tie = 1e-9 * hf;
            let near: Vec<usize> = (0..force.len()).filter(|&j| dist(sq, arc(&force[j])) <= best + tie).collect();
            let share = quad_weight[q] / near.len() as f64;
            owner_start.push(owners.len());
            owners.extend(near.into_iter().map(|j| (j, share)));
        }
        owner_start.push(owners.len());
        let mut member_start = Vec::with_capacity(force.len() + 1);
        let mut members = Vec::with_capacity(owners.len());
        for j in 0..force.len() {
            member_start.push(members.len());
            for q in 0..nq {
                for &(o, w) in &owners[owner_start[q]..owner_start[q + 1]] {
                    if o == j {
                        members.push((q, w));
                    }
                }
            }
        }
        member_start.push(members.len());
        let vertex_points = (0..swimmer.vertices_count()).map(|v| v * kf).collect();
        Ok(Self {
            method: config.method,
            force_per_link: kf,
            quadrature_per_link: kq,
            eps,
            force,
            quad,
            quad_weight,
            owner_start,
            owners,
            member_start,
            members,
            vertex_points,
        })
    }

    /// The weight carried by force point `j` in total (its share of the quadrature).
    pub fn force_weight(&self, j: usize) -> f64 {
        self.members[self.member_start[j]..self.member_start[j + 1]].iter().map(|m| m.1).sum()
    }
}

/// `k` intervals per link along the body; the hinge point belongs to the following link. A
/// star's hub point (index 0) belongs to link 1; each arm then follows from its first link's
/// second point to its tip.
fn layout(swimmer: &Swimmer, k: usize) -> Vec<BodyPoint> {
    let links = swimmer.links();
    let l = swimmer.link_length();
    let h = l / k as f64;
    if swimmer.topology() == Topology::Star {
        let m = swimmer.arm_links();
        let mut out = vec![BodyPoint { link: 0, s: 0.0 }];
        for arm in 0..swimmer.arms() {
            for r in 1..=m * k {
                let within = (r / k).min(m - 1);
                out.push(BodyPoint { link: arm * m + within, s: (r - within * k) as f64 * h });
            }
        }
        return out;
    }
    let count = match swimmer.topology() {
        Topology::Chain | Topology::Star => links * k + 1,
        Topology::Ring => links * k,
    };
    (0..count)
        .map(|m| {
            let link = (m / k).min(links - 1);
            let s = (m - link * k) as f64 * h;
            BodyPoint { link, s }
        })
        .collect()
}
