//! Swimmer geometry: chain, ring and star topologies, shape angles, poses, joint bounds,
//! link crossing and the ring's closure constraint.
//!
//! # Conventions (used everywhere in chemoswim)
//! - Links are numbered from the rear tip: link 1 (index 0 in code) is the rear link.
//! - `theta[i]` (0-based) is the angle of link `i + 2` relative to link `i + 1`, i.e. the
//!   paper's `theta_{i+1}`, counter-clockwise positive. It sits at vertex `i + 1`, where
//!   vertex 0 is the chain's rear tip (the ring's vertex 0) and, for the chain, vertex
//!   `N + 1` is the front tip. For the ring, `theta[N - 1]` is the angle of link 1 relative
//!   to link N and sits at vertex 0.
//! - The pose is the position of vertex 0 plus the direction of link 1 (the "heading").
//! - Chain: `N` hinges, `N + 1` equal links of length `L / (N + 1)`; straight at `theta = 0`.
//! - Ring: `N` links of length `L / N` forming a closed counter-clockwise polygon; the
//!   shape variables are the turning angles, which sum to `2 pi`; regular at
//!   `theta_i = 2 pi / N`.
//! - Star: `K` arms of `M` equal links each, joined at a hub (vertex 0); `K M` links of
//!   length `L / (K M)`, `N = K M - 1` shape angles. Link `a M + m` is arm `a`'s link `m`
//!   counted from the hub; its end is vertex `a M + m + 1`, so an arm's tip is vertex
//!   `(a + 1) M`. Along an arm, `theta[k - 1]` is link `k`'s turning angle relative to link
//!   `k - 1` (as in the chain); at the hub, `theta[a M - 1]` is arm `a`'s first link's
//!   direction relative to link 1 *less its rest direction* `2 pi a / K`, so the rest shape
//!   (straight arms evenly spread) is `theta = 0`, and a star of one arm is the chain.
//!   The pose is the hub's position plus the direction of arm 0's first link.
//! - Extensible links (any topology, [`Extension`]): the shape vector grows by one strain
//!   per link after the angles, `theta[N + k] = l_k / l_0 - 1` for link `k` of rest length
//!   `l_0`, bounded by `|strain| <= Extension::strain` and driven at most at
//!   `Extension::rate Omega_hat`. [`Swimmer::shape_len`] is the vector's length (`N` when the
//!   links are rigid). Points fixed in the body stay at the same fraction of their link.

use crate::error::{Error, Result, check_finite, check_len, invalid};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Chain (open, sperm-like), ring (closed, neutrophil-like) or star (arms joined at a hub,
/// octopus-like).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Topology {
    /// Open chain of `N + 1` links.
    Chain,
    /// Closed polygon of `N` links.
    Ring,
    /// `K` arms of `M` links joined at a hub (a tree), `N = K M - 1` angles.
    Star,
}

impl Topology {
    /// The lowercase name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Topology::Chain => "chain",
            Topology::Ring => "ring",
            Topology::Star => "star",
        }
    }
}

/// Position of vertex 0 and direction of link 1 in the lab frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// x of vertex 0.
    pub x: f64,
    /// y of vertex 0.
    pub y: f64,
    /// Direction of link 1, radians counter-clockwise from the x axis.
    pub heading: f64,
}

/// Lower and upper bound of every joint angle (and of an extensible body's strains).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointBounds {
    /// Smallest admissible angle.
    pub lower: f64,
    /// Largest admissible angle.
    pub upper: f64,
    /// The strains' bound of an extensible body.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain: Option<StrainBound>,
    /// A star's hub: `lower..upper` bounds the deviation of the angle between neighbouring
    /// arms from its rest `2 pi / K` (the same rule for every labelling of the arms), not each
    /// hub angle, which is measured from arm 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hub: Option<HubBound>,
}

/// Where a star's hub angles sit in the shape vector: `theta[a M - 1]` for arms `a = 1..K`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct HubBound {
    /// Arms `K`.
    pub arms: usize,
    /// Links per arm `M`.
    pub arm_links: usize,
}

/// The bound of the strains `theta[from..]` of an extensible body: `|strain| <= max`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StrainBound {
    /// Index of the first strain in the shape vector (= the number of angles).
    pub from: usize,
    /// Largest strain.
    pub max: f64,
}

impl JointBounds {
    /// Whether the angle `theta` lies within the bounds (inclusive, with a round-off margin).
    pub fn contains(&self, theta: f64) -> bool {
        within(theta, self.lower, self.upper)
    }

    /// The bounds of shape variable `i`: an angle's, or a strain's (a star's hub angle has
    /// none of its own: [`Self::violations`] bounds the arms' separations).
    pub fn range_at(&self, i: usize) -> (f64, f64) {
        match (self.strain, self.hub) {
            (Some(s), _) if i >= s.from => (-s.max, s.max),
            (_, Some(h)) if h.is_hub_angle(i) => (-PI, PI),
            _ => (self.lower, self.upper),
        }
    }

    /// The shape variables that break a bound in `theta`: each variable outside its own
    /// range and, for a star, the hub angles on both sides of two neighbouring arms whose
    /// separation deviates from its rest by more than the bound (arm 0's side has no
    /// variable: its hub angle is zero by definition).
    pub fn violations(&self, theta: &[f64]) -> Vec<usize> {
        let mut out: Vec<usize> =
            theta.iter().enumerate().filter(|(i, t)| !self.contains_at(*i, **t)).map(|(i, _)| i).collect();
        if let Some(h) = self.hub {
            let k = h.arms;
            let hub = |a: usize| if a.is_multiple_of(k) { None } else { Some(a % k * h.arm_links - 1) };
            let angle = |a: usize| hub(a).map_or(0.0, |i| theta[i]);
            for a in 0..k {
                if !self.contains(angle(a + 1) - angle(a)) {
                    out.extend(hub(a).into_iter().chain(hub(a + 1)).filter(|i| !out.contains(i)).collect::<Vec<_>>());
                }
            }
        }
        out
    }

    /// Whether shape variable `i` at `x` lies within its bounds (round-off margin as
    /// [`Self::contains`]).
    pub fn contains_at(&self, i: usize, x: f64) -> bool {
        let (lo, hi) = self.range_at(i);
        within(x, lo, hi)
    }
}

impl HubBound {
    /// Whether shape variable `i` is a hub angle (`i = a M - 1` for an arm `a >= 1`).
    pub fn is_hub_angle(&self, i: usize) -> bool {
        (i + 1).is_multiple_of(self.arm_links) && i + 1 < self.arms * self.arm_links
    }
}

/// `lo <= x <= hi` with the bounds' round-off margin.
fn within(x: f64, lo: f64, hi: f64) -> bool {
    x >= lo - 1e-12 && x <= hi + 1e-12
}

/// Links that stretch and shrink: how far (strain) and how fast (strain rate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extension {
    /// The largest strain `|l / l_0 - 1|` of a link, in (0, 0.9].
    pub strain: f64,
    /// The largest strain rate, in units of `Omega_hat` (default 1), in (0, 100].
    #[serde(default = "unit_rate")]
    pub rate: f64,
}

fn unit_rate() -> f64 {
    1.0
}

/// How the joint bound of a swimmer is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum BoundKind {
    /// `|theta - rest| <= theta_hat` (the default; theta_hat from the topology when absent).
    Symmetric {
        /// Half-width; defaults to `2 pi / (N + 1)` (chain) or `pi / 3` (ring).
        #[serde(default)]
        theta_hat: Option<f64>,
    },
    /// `theta - rest` in `[-alpha theta_hat, theta_hat]` (chain reorientation).
    Asymmetric {
        /// Fraction of the bound on the negative side (paper: 0.5).
        alpha: f64,
        /// Half-width on the positive side; topology default when absent.
        #[serde(default)]
        theta_hat: Option<f64>,
    },
}

impl Default for BoundKind {
    fn default() -> Self {
        BoundKind::Symmetric { theta_hat: None }
    }
}

/// A swimmer's body plan: topology, number of hinges, contour length (and a star's arms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Swimmer {
    topology: Topology,
    hinges: usize,
    length: f64,
    /// `K` for a star, 1 otherwise (the chain is a star of one arm).
    arms: usize,
    /// Extensible links, if any.
    extension: Option<Extension>,
}

/// The most hinges a body may have: far beyond any body of the paper (9 and 20), and small
/// enough that a typo (`hinges = 9999999999`) is refused instead of exhausting memory.
pub const MAX_HINGES: usize = 1024;

impl Swimmer {
    /// A chain or ring with `hinges >= 3` and contour length `length > 0` (a star is built by
    /// [`Self::star`]: its hinges follow from its arms).
    pub fn new(topology: Topology, hinges: usize, length: f64) -> Result<Self> {
        if topology == Topology::Star {
            return Err(invalid(
                "topology",
                "star",
                "a star is built from its arms and links per arm (arms, arm_links)",
            ));
        }
        Self::checked(topology, hinges, length, 1)
    }

    /// A star of `arms` arms of `arm_links` links each, contour length `length` (all arms
    /// together); at least 4 links in all (3 angles).
    pub fn star(arms: usize, arm_links: usize, length: f64) -> Result<Self> {
        if !(1..=MAX_HINGES).contains(&arms) {
            return Err(invalid("arms", arms, format!("must lie in 1..={MAX_HINGES}")));
        }
        if !(1..=MAX_HINGES).contains(&arm_links) {
            return Err(invalid("arm_links", arm_links, format!("must lie in 1..={MAX_HINGES}")));
        }
        Self::checked(Topology::Star, arms * arm_links - 1, length, arms)
    }

    fn checked(topology: Topology, hinges: usize, length: f64, arms: usize) -> Result<Self> {
        if hinges < 3 {
            return Err(Error::TooFewHinges { topology: topology.name(), got: hinges });
        }
        if hinges > MAX_HINGES {
            return Err(invalid("hinges", hinges, format!("must be at most {MAX_HINGES}")));
        }
        // Beyond these the solve loses its precision (the body's coordinates and its
        // regularization length differ by more than the doubles resolve).
        if !(length.is_finite() && (1e-6..=1e6).contains(&length)) {
            return Err(invalid("length", length, "must lie in [1e-6, 1e6] (a finite, positive contour length)"));
        }
        Ok(Self { topology, hinges, length, arms, extension: None })
    }

    /// The same body with extensible links.
    pub fn with_extension(mut self, extension: Extension) -> Result<Self> {
        let Extension { strain, rate } = extension;
        if !(strain.is_finite() && strain > 0.0 && strain <= 0.9) {
            return Err(invalid("extension.strain", strain, "must lie in (0, 0.9]"));
        }
        if !(rate.is_finite() && rate > 0.0 && rate <= 100.0) {
            return Err(invalid("extension.rate", rate, "must lie in (0, 100] (units of omega_hat)"));
        }
        self.extension = Some(extension);
        Ok(self)
    }

    /// The links' extension, if they stretch.
    pub fn extension(&self) -> Option<Extension> {
        self.extension
    }

    /// Length of the shape vector: the angles, then (extensible links) one strain per link.
    pub fn shape_len(&self) -> usize {
        self.hinges + if self.extension.is_some() { self.links() } else { 0 }
    }

    /// Current length of link `k` in the shape `theta` (its rest length when rigid).
    pub fn link_length_at(&self, k: usize, theta: &[f64]) -> f64 {
        match self.extension {
            None => self.link_length(),
            Some(_) => self.link_length() * (1.0 + theta[self.hinges + k]),
        }
    }

    /// An action in `[-1, 1]` per shape variable as rates: hinge rates up to `omega_hat`,
    /// strain rates up to `Extension::rate omega_hat`.
    pub fn scale_action(&self, action: &[f64], omega_hat: f64) -> Vec<f64> {
        self.scaled_action(action, omega_hat).collect()
    }

    /// [`Self::scale_action`] without a buffer of its own: the rates one by one.
    pub fn scaled_action<'a>(&self, action: &'a [f64], omega_hat: f64) -> impl Iterator<Item = f64> + 'a {
        let (hinges, strain_rate) = (self.hinges, self.extension.map_or(omega_hat, |e| e.rate * omega_hat));
        action
            .iter()
            .enumerate()
            .map(move |(i, a)| a.clamp(-1.0, 1.0) * if i < hinges { omega_hat } else { strain_rate })
    }

    /// Rescales `rates` so that none exceeds its bound (hinge rates `omega_hat`, strain rates
    /// `Extension::rate omega_hat`) when one does, keeping their direction (the ring's rule).
    fn cap(&self, rates: &mut [f64], omega_hat: f64) {
        let Some(e) = self.extension else { return cap_rates(rates, omega_hat) };
        let limit = |i: usize| if i < self.hinges { omega_hat } else { e.rate * omega_hat };
        let s = rates
            .iter()
            .enumerate()
            .fold(1.0f64, |s, (i, r)| if r.abs() > limit(i) { s.min(limit(i) / r.abs()) } else { s });
        if s < 1.0 {
            rates.iter_mut().for_each(|v| *v *= s);
        }
    }

    /// Chain with `hinges` hinges and unit contour length.
    pub fn chain(hinges: usize) -> Result<Self> {
        Self::new(Topology::Chain, hinges, 1.0)
    }

    /// Ring with `hinges` vertices (= links) and unit contour length.
    pub fn ring(hinges: usize) -> Result<Self> {
        Self::new(Topology::Ring, hinges, 1.0)
    }

    /// Chain, ring or star.
    pub fn topology(&self) -> Topology {
        self.topology
    }

    /// Number of arms: `K` for a star, 1 for a chain or ring.
    pub fn arms(&self) -> usize {
        self.arms
    }

    /// Links per arm (`M` of a star; all links of a chain or ring).
    pub fn arm_links(&self) -> usize {
        self.links() / self.arms
    }

    /// The link (0-based) that link `k` hangs from: `None` for link 1, the previous link
    /// along a chain, ring or arm, link 1 for the first link of a star's other arms.
    pub fn link_parent(&self, k: usize) -> Option<usize> {
        match k {
            0 => None,
            _ if self.starts_arm(k) => Some(0),
            _ => Some(k - 1),
        }
    }

    /// The vertex where link `k` starts: `k`, or the hub (0) for a star arm's first link.
    pub fn link_start(&self, k: usize) -> usize {
        if self.starts_arm(k) { 0 } else { k }
    }

    /// The vertex where link `k` ends: `k + 1` (the ring's last link ends at vertex 0).
    pub fn link_end(&self, k: usize) -> usize {
        if self.topology == Topology::Ring { (k + 1) % self.hinges } else { k + 1 }
    }

    /// The body as polylines through its vertices, for pictures: the chain from its rear tip
    /// to its front tip, the ring round and back to vertex 0, each arm of a star from the hub.
    pub fn outline(&self) -> Vec<Vec<usize>> {
        let nv = self.vertices_count();
        match self.topology {
            Topology::Chain => vec![(0..nv).collect()],
            Topology::Ring => vec![(0..nv).chain([0]).collect()],
            Topology::Star => {
                let m = self.arm_links();
                (0..self.arms).map(|a| std::iter::once(0).chain(a * m + 1..=(a + 1) * m).collect()).collect()
            }
        }
    }

    /// The vertex at the front: the chain's front tip, the star's arm 0 tip; none for a ring.
    pub fn front(&self) -> Option<usize> {
        match self.topology {
            Topology::Chain => Some(self.hinges + 1),
            Topology::Ring => None,
            Topology::Star => Some(self.arm_links()),
        }
    }

    /// The vertices whose concentrations the sensors read: the hinges of a chain (vertices
    /// 1..=N), every vertex of a ring or a star.
    pub fn sensor_vertices(&self) -> std::ops::Range<usize> {
        match self.topology {
            Topology::Chain => 1..self.hinges + 1,
            Topology::Ring | Topology::Star => 0..self.vertices_count(),
        }
    }

    /// Whether link `k > 0` is the first link of a star's arm (it hangs from the hub).
    fn starts_arm(&self, k: usize) -> bool {
        self.topology == Topology::Star && k > 0 && k.is_multiple_of(self.arm_links())
    }

    /// Direction of link `k > 0` in the body frame from its parent's direction and its angle:
    /// the parent's plus the angle, and for a star arm's first link its rest direction.
    fn link_direction(&self, k: usize, parent: f64, theta: f64) -> f64 {
        if self.starts_arm(k) {
            parent + (2.0 * PI * (k / self.arm_links()) as f64 / self.arms as f64 + theta)
        } else {
            parent + theta
        }
    }

    /// The tips of a star's arms (vertices `(a + 1) M`), the two tips of a chain (rear,
    /// front); none for a ring.
    pub fn tips(&self) -> Vec<usize> {
        match self.topology {
            Topology::Chain => vec![0, self.hinges + 1],
            Topology::Ring => Vec::new(),
            Topology::Star => (1..=self.arms).map(|a| a * self.arm_links()).collect(),
        }
    }

    /// Number of hinges `N` (= number of shape angles).
    pub fn hinges(&self) -> usize {
        self.hinges
    }

    /// Contour length `L`.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Number of links: `N + 1` (chain, star) or `N` (ring).
    pub fn links(&self) -> usize {
        match self.topology {
            Topology::Chain | Topology::Star => self.hinges + 1,
            Topology::Ring => self.hinges,
        }
    }

    /// Number of vertices: `N + 2` (chain: rear tip, hinges, front tip; star: hub, then each
    /// arm's vertices out to its tip) or `N` (ring).
    pub fn vertices_count(&self) -> usize {
        match self.topology {
            Topology::Chain | Topology::Star => self.hinges + 2,
            Topology::Ring => self.hinges,
        }
    }

    /// Length of one link.
    pub fn link_length(&self) -> f64 {
        self.length / self.links() as f64
    }

    /// The angle of the rest shape: 0 (straight chain, straight evenly spread star) or
    /// `2 pi / N` (regular ring).
    pub fn rest_angle(&self) -> f64 {
        match self.topology {
            Topology::Chain | Topology::Star => 0.0,
            Topology::Ring => 2.0 * PI / self.hinges as f64,
        }
    }

    /// The rest shape: straight chain, regular polygon or straight arms evenly spread (and
    /// unstretched links).
    pub fn rest_shape(&self) -> Vec<f64> {
        let mut out = vec![self.rest_angle(); self.hinges];
        out.resize(self.shape_len(), 0.0);
        out
    }

    /// The default half-width of the joint bound: `2 pi / (N + 1)` (chain), `pi / 3` (ring)
    /// or `pi / (K + 1)` (star: bounding the separations of neighbouring arms by it keeps
    /// them apart at the hub, and an arm bends at most that much per hinge).
    pub fn default_theta_hat(&self) -> f64 {
        match self.topology {
            Topology::Chain => 2.0 * PI / (self.hinges + 1) as f64,
            Topology::Ring => PI / 3.0,
            Topology::Star => PI / (self.arms + 1) as f64,
        }
    }

    /// The joint bounds for a bound kind, centred on the rest angle.
    pub fn bounds(&self, kind: BoundKind) -> Result<JointBounds> {
        let (alpha, hat) = match kind {
            BoundKind::Symmetric { theta_hat } => (1.0, theta_hat),
            BoundKind::Asymmetric { alpha, theta_hat } => (alpha, theta_hat),
        };
        let hat = hat.unwrap_or_else(|| self.default_theta_hat());
        if !(hat.is_finite() && hat > 0.0 && hat < PI) {
            return Err(invalid("bound.theta_hat", hat, "must lie in (0, pi)"));
        }
        if !(alpha.is_finite() && (0.0..=1.0).contains(&alpha)) {
            return Err(invalid("bound.alpha", alpha, "must lie in [0, 1]"));
        }
        let rest = self.rest_angle();
        let strain = self.extension.map(|e| StrainBound { from: self.hinges, max: e.strain });
        let hub = (self.topology == Topology::Star && self.arms > 1)
            .then(|| HubBound { arms: self.arms, arm_links: self.arm_links() });
        Ok(JointBounds { lower: rest - alpha * hat, upper: rest + hat, strain, hub })
    }

    /// Link directions in the body frame (link 1 along x): `phi[k] = sum_{j<k} theta[j]`
    /// (a star: the sum along the path from link 1, with each arm's rest direction).
    pub fn body_directions(&self, theta: &[f64], phi: &mut [f64]) {
        if self.topology == Topology::Star {
            for k in 0..self.links() {
                phi[k] = match self.link_parent(k) {
                    None => 0.0,
                    Some(p) => self.link_direction(k, phi[p], theta[k - 1]),
                };
            }
            return;
        }
        let mut acc = 0.0;
        for (k, p) in phi.iter_mut().enumerate().take(self.links()) {
            *p = acc;
            if k < self.hinges {
                acc += theta[k];
            }
        }
    }

    /// Vertex positions in the lab frame: chain `N + 2` points from the rear tip to the
    /// front tip, ring `N` points from vertex 0, star the hub then each arm from the hub out.
    pub fn vertices(&self, pose: Pose, theta: &[f64]) -> Vec<[f64; 2]> {
        let l = self.link_length();
        let mut out = Vec::with_capacity(self.vertices_count() + 1);
        if self.topology == Topology::Star || self.extension.is_some() {
            let mut phi = vec![0.0; self.links()];
            self.body_directions(theta, &mut phi);
            out.push([pose.x, pose.y]);
            for (k, p) in phi.iter().enumerate() {
                let from = out[self.link_start(k)];
                let dir = pose.heading + p;
                let lk = self.link_length_at(k, theta);
                out.push([from[0] + lk * dir.cos(), from[1] + lk * dir.sin()]);
            }
            // The ring's last link ends at vertex 0 again.
            out.truncate(self.vertices_count());
            return out;
        }
        let (mut x, mut y, mut dir) = (pose.x, pose.y, pose.heading);
        out.push([x, y]);
        for k in 0..self.vertices_count() - 1 {
            x += l * dir.cos();
            y += l * dir.sin();
            out.push([x, y]);
            if let Some(t) = theta.get(k) {
                dir += t;
            }
        }
        out
    }

    /// Centroid of the links (mean of the link midpoints) in the lab frame.
    pub fn centroid(&self, pose: Pose, theta: &[f64]) -> [f64; 2] {
        let v = self.vertices(pose, theta);
        let n = self.links();
        let mut c = [0.0, 0.0];
        for k in 0..n {
            let a = v[self.link_start(k)];
            let b = v[self.link_end(k)];
            c[0] += 0.5 * (a[0] + b[0]);
            c[1] += 0.5 * (a[1] + b[1]);
        }
        [c[0] / n as f64, c[1] / n as f64]
    }

    /// Checks length, finiteness and (ring) closure of a shape, without bounds.
    pub fn check_shape(&self, theta: &[f64]) -> Result<()> {
        check_len("theta", theta, self.shape_len())?;
        check_finite("theta", theta)?;
        if self.topology == Topology::Ring {
            let g = self.closure_residual(theta);
            // hypot: squares of a huge body's gap would overflow.
            let gap = g[0].hypot(g[1]) / self.length;
            let tolerance = 1e-8;
            if gap > tolerance || g[2].abs() > tolerance {
                return Err(Error::RingNotClosed { gap, sum_error: g[2], tolerance });
            }
        }
        Ok(())
    }

    /// Checks a shape fully: [`Self::check_shape`], the bounds and link crossing.
    pub fn validate_shape(&self, theta: &[f64], bounds: &JointBounds) -> Result<()> {
        self.check_shape(theta)?;
        if let Some(&index) = bounds.violations(theta).first() {
            // A star's hub angle reports the separation's bound it breaks.
            let (lower, upper) = match bounds.range_at(index) {
                (lo, _) if lo == -PI => (bounds.lower, bounds.upper),
                range => range,
            };
            return Err(Error::AngleOutOfBound { index, value: theta[index], lower, upper });
        }
        if let Some((a, b)) = self.crossing(theta) {
            return Err(Error::LinksCross { a: a + 1, b: b + 1 });
        }
        Ok(())
    }

    /// The first pair of links (0-based) that cross or touch, if any. Adjacent links count
    /// as crossing only when folded back onto each other.
    pub fn crossing(&self, theta: &[f64]) -> Option<(usize, usize)> {
        let v = self.vertices(Pose::default(), theta);
        let n = self.links();
        if self.topology == Topology::Star {
            return self.star_crossing(&v);
        }
        let seg = |k: usize| (v[k], v[(k + 1) % v.len()]);
        // Adjacent links fold onto each other at a turning angle of +-pi.
        if let Some(i) = theta[..self.hinges].iter().position(|t| t.abs() > PI - 1e-9) {
            return Some((i, (i + 1) % n));
        }
        self.non_adjacent_pairs_of(n).find(|&(a, b)| {
            let ((p1, p2), (q1, q2)) = (seg(a), seg(b));
            segments_intersect(p1, p2, q1, q2)
        })
    }

    /// [`Self::crossing`] of a star: links that share a vertex cross when folded onto each
    /// other (their directions away from the shared vertex agree), the others when their
    /// segments meet.
    fn star_crossing(&self, v: &[[f64; 2]]) -> Option<(usize, usize)> {
        let n = self.links();
        let ends = |k: usize| (self.link_start(k), self.link_end(k));
        (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).find(|&(a, b)| {
            let ((a0, a1), (b0, b1)) = (ends(a), ends(b));
            let shared = [a0, a1].into_iter().find(|x| *x == b0 || *x == b1);
            match shared {
                Some(s) => {
                    let away = |(p, q): (usize, usize)| {
                        let (from, to) = if p == s { (p, q) } else { (q, p) };
                        (v[to][1] - v[from][1]).atan2(v[to][0] - v[from][0])
                    };
                    let gap = (away((a0, a1)) - away((b0, b1))).rem_euclid(2.0 * PI);
                    gap.min(2.0 * PI - gap) < 1e-9
                }
                None => segments_intersect(v[a0], v[a1], v[b0], v[b1]),
            }
        })
    }

    /// The smallest distance between two non-adjacent vertices (the authors' ring code
    /// refuses shapes where it falls below `0.6 / N`).
    pub fn min_vertex_distance(&self, theta: &[f64]) -> f64 {
        let v = self.vertices(Pose::default(), theta);
        self.non_adjacent_pairs().map(|(i, j)| distance(v[i], v[j])).fold(f64::INFINITY, f64::min)
    }

    /// The non-adjacent vertex pairs `(i, j)`, `i < j`, closer than `d`.
    pub fn close_vertex_pairs(&self, theta: &[f64], d: f64) -> Vec<(usize, usize)> {
        let v = self.vertices(Pose::default(), theta);
        self.non_adjacent_pairs().filter(|&(i, j)| distance(v[i], v[j]) < d).collect()
    }

    /// The vertex pairs `(i, j)`, `i < j`, not joined by a link.
    fn non_adjacent_pairs(&self) -> Box<dyn Iterator<Item = (usize, usize)> + '_> {
        if self.topology == Topology::Star {
            let nv = self.vertices_count();
            // Vertex j > 0 is joined to the start of the link that ends there (link j - 1).
            return Box::new(
                (0..nv)
                    .flat_map(move |i| (i + 1..nv).map(move |j| (i, j)))
                    .filter(move |&(i, j)| self.link_start(j - 1) != i),
            );
        }
        Box::new(self.non_adjacent_pairs_of(self.vertices_count()))
    }

    /// The pairs `(i, j)`, `i < j`, of `count` vertices or of `count` links in body order that
    /// are not neighbours: `j > i + 1`, and for a ring not the first and the last (vertex 0
    /// and vertex N - 1 share link N; link 1 and link N share vertex 0).
    fn non_adjacent_pairs_of(&self, count: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..count)
            .flat_map(move |i| (i + 2..count).map(move |j| (i, j)))
            .filter(move |&(i, j)| !(self.topology == Topology::Ring && i == 0 && j == count - 1))
    }

    /// The length of a [`Gap`] (see [`Self::gap_gradient`] for its gradient too).
    pub fn gap_length(&self, theta: &[f64], gap: Gap) -> f64 {
        nearest_on_gap(&self.vertices(Pose::default(), theta), gap).3
    }

    /// The length of a [`Gap`] and its gradient with respect to the angles in `grad`.
    /// Vertex `k` sits at `sum_{m < k} l (cos phi_m, sin phi_m)` from vertex 0 and `phi_m` grows
    /// with every angle `theta_j`, `j < m`, so `d v_k / d theta_j = sum_{j < m < k} w_m` with
    /// `w_m = l (-sin phi_m, cos phi_m)`. The gap's length `|v_i - c|` to the nearest point
    /// `c = (1 - t) v_p + t v_q` of the segment moves with the unit vector `u` from `c` to `v_i`:
    /// `d |v_i - c| = u . (d v_i - (1 - t) d v_p - t d v_q)` (the change of `t` does not count
    /// at the nearest point).
    pub fn gap_gradient(&self, theta: &[f64], gap: Gap, grad: &mut [f64]) -> f64 {
        let l = self.link_length();
        let mut phi = vec![0.0; self.links()];
        self.body_directions(theta, &mut phi);
        let (t, dx, dy, d) = nearest_on_gap(&self.vertices(Pose::default(), theta), gap);
        let (ux, uy) = if d > 0.0 { (dx / d, dy / d) } else { (0.0, 0.0) };
        // u . w_m, and its prefix sums: prefix[k] = sum_{m < k} u . w_m (w_m with link m's
        // current length when the links stretch).
        let mut prefix = vec![0.0; phi.len() + 1];
        for (m, p) in phi.iter().enumerate() {
            let lm = if self.extension.is_some() { self.link_length_at(m, theta) } else { l };
            prefix[m + 1] = prefix[m] + lm * (-ux * p.sin() + uy * p.cos());
        }
        // u . d v_k / d theta_j = prefix[k] - prefix[j + 1] for j + 1 < k, else 0. A star's
        // vertex k > 0 hangs from the links of its own arm, from the hub out to link k - 1
        // (contiguous numbers), so only an angle of that arm moves it.
        let m = self.arm_links();
        let along = |k: usize, j: usize| {
            if j + 1 < k && (k - 1) / m == (j + 1) / m { prefix[k] - prefix[j + 1] } else { 0.0 }
        };
        for (j, g) in grad.iter_mut().enumerate().take(self.hinges) {
            *g = along(gap.vertex, j) - (1.0 - t) * along(gap.from, j) - t * along(gap.to, j);
        }
        if self.extension.is_some() {
            // A strain of link j stretches it along its direction: d v_k / d e_j = l_0 d_j
            // for the links j on the path to vertex k.
            let stretch = |k: usize, j: usize| {
                if j < k && (k - 1) / m == j / m { l * (ux * phi[j].cos() + uy * phi[j].sin()) } else { 0.0 }
            };
            for (j, g) in grad.iter_mut().skip(self.hinges).enumerate() {
                *g = stretch(gap.vertex, j) - (1.0 - t) * stretch(gap.from, j) - t * stretch(gap.to, j);
            }
        }
        d
    }

    /// The gaps to watch when links `a` and `b` cross: each link's end vertices against the
    /// other link, those that are not its own ends.
    pub fn crossing_gaps(&self, a: usize, b: usize) -> Vec<Gap> {
        let ends = |k: usize| (self.link_start(k), self.link_end(k));
        let (la, lb) = (ends(a), ends(b));
        let mut out = Vec::new();
        for (link, other) in [(la, lb), (lb, la)] {
            for vertex in [other.0, other.1] {
                if vertex != link.0 && vertex != link.1 {
                    out.push(Gap { vertex, from: link.0, to: link.1 });
                }
            }
        }
        out
    }

    /// Ring closure residual `(gap_x, gap_y, sum(theta) - 2 pi)`; zero for a closed ring.
    /// For the chain and the star this is meaningless and returns zeros.
    pub fn closure_residual(&self, theta: &[f64]) -> [f64; 3] {
        if self.topology != Topology::Ring {
            return [0.0; 3];
        }
        let l = self.link_length();
        let (mut gx, mut gy, mut dir) = (0.0, 0.0, 0.0f64);
        for (k, t) in theta[..self.hinges].iter().enumerate() {
            let lk = if self.extension.is_some() { self.link_length_at(k, theta) } else { l };
            gx += lk * dir.cos();
            gy += lk * dir.sin();
            dir += t;
        }
        [gx, gy, dir - 2.0 * PI]
    }

    /// Jacobian of [`Self::closure_residual`] with respect to the shape variables, three rows
    /// of length [`Self::shape_len`] stored row by row: `d gap / d theta_j = sum_{k > j} l_k
    /// (-sin phi_k, cos phi_k)` for an angle, `d gap / d e_k = l_0 (cos phi_k, sin phi_k)` for
    /// link `k`'s strain (the angle sum does not move with a strain).
    pub fn closure_jacobian(&self, theta: &[f64], jac: &mut [f64]) {
        if self.extension.is_some() {
            return self.extensible_closure_jacobian(theta, jac);
        }
        let n = self.hinges;
        let l = self.link_length();
        let mut phi = vec![0.0; n];
        self.body_directions(theta, &mut phi);
        let (mut sx, mut sy) = (0.0, 0.0);
        for j in (0..n).rev() {
            jac[j] = -l * sx;
            jac[n + j] = l * sy;
            jac[2 * n + j] = 1.0;
            // After row j is written, add link j's direction for the rows j - 1 and below.
            sx += phi[j].sin();
            sy += phi[j].cos();
        }
    }

    fn extensible_closure_jacobian(&self, theta: &[f64], jac: &mut [f64]) {
        let (n, w, l) = (self.hinges, self.shape_len(), self.link_length());
        let mut phi = vec![0.0; n];
        self.body_directions(theta, &mut phi);
        let (mut sx, mut sy) = (0.0, 0.0);
        for j in (0..n).rev() {
            jac[j] = -sx;
            jac[w + j] = sy;
            jac[2 * w + j] = 1.0;
            let lj = self.link_length_at(j, theta);
            sx += lj * phi[j].sin();
            sy += lj * phi[j].cos();
        }
        for (k, p) in phi.iter().enumerate() {
            jac[n + k] = l * p.cos();
            jac[w + n + k] = l * p.sin();
            jac[2 * w + n + k] = 0.0;
        }
    }

    /// [`Swimmer::admissible_rates`] under a [`ShapeHold`]: the rates nearest `a` (least
    /// squares) that keep a ring closed, leave the held angles unchanged and move each held
    /// gap's length towards its target at `hold.relax_rate` (through a pseudo-inverse,
    /// since the rows may be dependent), then rescaled. A chain holding hinges only has those
    /// rates zeroed.
    pub fn admissible_rates_held(&self, theta: &[f64], a: &[f64], omega_hat: f64, hold: &ShapeHold, out: &mut [f64]) {
        if hold.is_empty() {
            return self.admissible_rates(theta, a, omega_hat, out);
        }
        if self.topology != Topology::Ring && hold.gaps.is_empty() {
            out.copy_from_slice(a);
            for &i in &hold.hinges {
                out[i] = 0.0;
            }
            return;
        }
        let (m, target) = self.hold_constraints(theta, hold);
        let av = nalgebra::DVector::from_column_slice(a);
        let gram = &m * m.transpose();
        let lambda = match gram.pseudo_inverse(1e-12) {
            Ok(inv) => inv * (&m * &av - target),
            Err(_) => nalgebra::DVector::zeros(m.nrows()),
        };
        let omega = av - m.transpose() * lambda;
        for (o, v) in out.iter_mut().zip(omega.iter()) {
            *o = *v;
        }
        for &i in &hold.hinges {
            out[i] = 0.0;
        }
        self.cap(out, omega_hat);
    }

    /// The linear conditions a [`ShapeHold`] puts on the shape rates, `M r = target`: a ring's
    /// closure (3 rows, target 0), each held angle (target 0) and each held gap (its gradient,
    /// the target relaxing the gap to its length at `hold.relax_rate`).
    fn hold_constraints(&self, theta: &[f64], hold: &ShapeHold) -> (nalgebra::DMatrix<f64>, nalgebra::DVector<f64>) {
        let n = self.shape_len();
        let closure_rows = if self.topology == Topology::Ring { 3 } else { 0 };
        let rows = closure_rows + hold.hinges.len() + hold.gaps.len();
        let mut m = nalgebra::DMatrix::<f64>::zeros(rows, n);
        let mut target = nalgebra::DVector::<f64>::zeros(rows);
        if closure_rows == 3 {
            let mut jac = vec![0.0; 3 * n];
            self.closure_jacobian(theta, &mut jac);
            for r in 0..3 {
                for j in 0..n {
                    m[(r, j)] = jac[r * n + j];
                }
            }
        }
        for (k, &i) in hold.hinges.iter().enumerate() {
            m[(closure_rows + k, i)] = 1.0;
        }
        let mut grad = vec![0.0; n];
        for (k, held) in hold.gaps.iter().enumerate() {
            let r = closure_rows + hold.hinges.len() + k;
            let d = self.gap_gradient(theta, held.gap, &mut grad);
            for j in 0..n {
                m[(r, j)] = grad[j];
            }
            target[r] = hold.relax_rate * (held.distance - d);
        }
        (m, target)
    }

    /// Projects the shape-rate vector `v` onto the rates that keep a ring closed and leave the
    /// held angles and gaps of `hold` unchanged (the tangent of [`Self::admissible_rates_held`]'s
    /// conditions, with no relaxation and no rescaling): how the walls may bend a body whose
    /// stroke holds some of its shape.
    pub fn held_tangent(&self, theta: &[f64], hold: &ShapeHold, v: &mut [f64]) {
        if hold.is_empty() {
            return self.closure_tangent(theta, v);
        }
        let (m, _) = self.hold_constraints(theta, hold);
        let vv = nalgebra::DVector::from_column_slice(v);
        let gram = &m * m.transpose();
        if let Ok(inv) = gram.pseudo_inverse(1e-12) {
            let projected = &vv - m.transpose() * (inv * (&m * &vv));
            v.copy_from_slice(projected.as_slice());
        }
        for &i in &hold.hinges {
            v[i] = 0.0;
        }
    }

    /// Maps a raw rate vector `a` (already scaled by `Omega_hat`) to admissible hinge rates.
    ///
    /// Chain, star: unchanged. Ring: the minimal-norm projection onto the rates that keep the
    /// polygon closed, `Omega = (I - J^+ J) a` with `J` the closure Jacobian (the gap rows
    /// and the row of ones, as in the authors' code), then rescaled so that
    /// `max |Omega_i| <= omega_hat` when it exceeds it (strain rates against their own bound).
    pub fn admissible_rates(&self, theta: &[f64], a: &[f64], omega_hat: f64, out: &mut [f64]) {
        out.copy_from_slice(a);
        if self.topology != Topology::Ring {
            return;
        }
        self.closure_tangent(theta, out);
        self.cap(out, omega_hat);
    }

    /// Projects the shape-rate vector `v` onto the rates that keep a ring closed at `theta`,
    /// `(I - J^+ J) v` (the projection of [`Self::admissible_rates`], without its rescaling);
    /// a chain's or a star's is left as it is.
    pub fn closure_tangent(&self, theta: &[f64], v: &mut [f64]) {
        if self.topology != Topology::Ring {
            return;
        }
        let n = self.shape_len();
        let mut jac = vec![0.0; 3 * n];
        self.closure_jacobian(theta, &mut jac);
        let lambda = solve_normal(&jac, n, v);
        for (j, o) in v.iter_mut().enumerate() {
            *o -= jac[j] * lambda[0] + jac[n + j] * lambda[1] + jac[2 * n + j] * lambda[2];
        }
    }

    /// Pulls ring angles back onto the closure manifold by minimal-norm Gauss-Newton steps
    /// (removes the integrator's drift). Returns the final residual norm. No-op for chains and
    /// stars.
    pub fn project_closed(&self, theta: &mut [f64]) -> f64 {
        self.project_closed_holding(theta, &[])
    }

    /// [`Self::project_closed`] moving only the shape variables not in `held` (the `stop`
    /// rule's held hinges stay exactly where they are; the others take the whole correction).
    pub fn project_closed_holding(&self, theta: &mut [f64], held: &[usize]) -> f64 {
        if self.topology != Topology::Ring {
            return 0.0;
        }
        let n = self.shape_len();
        let mut jac = vec![0.0; 3 * n];
        let mut norm = f64::INFINITY;
        for _ in 0..8 {
            let g = self.closure_residual(theta);
            norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            if norm < 1e-15 * self.length {
                break;
            }
            self.closure_jacobian(theta, &mut jac);
            for &i in held {
                for r in 0..3 {
                    jac[r * n + i] = 0.0;
                }
            }
            // delta = -J^T (J J^T)^-1 g
            let lambda = solve_3x3(&gram(&jac, n), g);
            for j in 0..n {
                theta[j] -= jac[j] * lambda[0] + jac[n + j] * lambda[1] + jac[2 * n + j] * lambda[2];
            }
        }
        norm
    }

    /// A random-free helper for tests and examples: a closed ring shape obtained by projecting
    /// `rest + delta` onto the closure manifold.
    pub fn closed_shape_near(&self, delta: &[f64]) -> Result<Vec<f64>> {
        check_len("delta", delta, self.shape_len())?;
        let mut theta: Vec<f64> = self.rest_shape().iter().zip(delta).map(|(r, d)| r + d).collect();
        self.project_closed(&mut theta);
        Ok(theta)
    }
}

/// `J J^T` for a 3 x n matrix stored row by row.
fn gram(jac: &[f64], n: usize) -> [[f64; 3]; 3] {
    let mut g = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            g[r][c] = (0..n).map(|j| jac[r * n + j] * jac[c * n + j]).sum();
        }
    }
    g
}

/// `(J J^T)^-1 J a`.
/// Rescales `rates` so that `max |rate| <= omega_hat` when it exceeds it (the authors' ring).
/// What the `stop` rule holds during a step: hinges kept at their angle and gaps (between a
/// vertex and another vertex or a link) kept from closing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShapeHold {
    /// Hinges whose angle stays still.
    pub hinges: Vec<usize>,
    /// Gaps whose length is held.
    pub gaps: Vec<HeldGap>,
    /// The rate (1 / time) at which a held gap relaxes to its length; it removes the
    /// integrator's drift along the held gap.
    pub relax_rate: f64,
}

impl ShapeHold {
    /// Nothing is held.
    pub fn is_empty(&self) -> bool {
        self.hinges.is_empty() && self.gaps.is_empty()
    }
}

/// The gap between vertex `vertex` and the segment from vertex `from` to vertex `to` (a
/// single vertex when they are equal), in the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// The vertex on one side.
    pub vertex: usize,
    /// The first end of the segment on the other side.
    pub from: usize,
    /// The second end of the segment (`from` for a vertex-to-vertex gap).
    pub to: usize,
}

/// A gap held at a length by the `stop` rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldGap {
    /// The gap.
    pub gap: Gap,
    /// The length to hold.
    pub distance: f64,
}

fn distance(p: [f64; 2], q: [f64; 2]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
}

fn cap_rates(rates: &mut [f64], omega_hat: f64) {
    let max = rates.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if max > omega_hat {
        let s = omega_hat / max;
        rates.iter_mut().for_each(|v| *v *= s);
    }
}

fn solve_normal(jac: &[f64], n: usize, a: &[f64]) -> [f64; 3] {
    let mut rhs = [0.0; 3];
    for (r, v) in rhs.iter_mut().enumerate() {
        *v = (0..n).map(|j| jac[r * n + j] * a[j]).sum();
    }
    solve_3x3(&gram(jac, n), rhs)
}

/// Solves a symmetric positive-definite 3x3 system by Cramer's rule.
fn solve_3x3(m: &[[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let mut x = [0.0; 3];
    for (c, xc) in x.iter_mut().enumerate() {
        let mut mc = *m;
        for r in 0..3 {
            mc[r][c] = b[r];
        }
        *xc = det(&mc) / d;
    }
    x
}

/// The nearest point of a [`Gap`]'s segment to its vertex, among the vertices `v`: the
/// parameter `t` along the segment, the offset from that point to the vertex and its length.
fn nearest_on_gap(v: &[[f64; 2]], gap: Gap) -> (f64, f64, f64, f64) {
    let (vi, vp, vq) = (v[gap.vertex], v[gap.from], v[gap.to]);
    let (ex, ey) = (vq[0] - vp[0], vq[1] - vp[1]);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 { (((vi[0] - vp[0]) * ex + (vi[1] - vp[1]) * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let (dx, dy) = (vi[0] - vp[0] - t * ex, vi[1] - vp[1] - t * ey);
    (t, dx, dy, (dx * dx + dy * dy).sqrt())
}

/// Whether the closed segments `p1 p2` and `q1 q2` intersect.
fn segments_intersect(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let orient = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    let on = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        c[0] >= a[0].min(b[0]) - 1e-15
            && c[0] <= a[0].max(b[0]) + 1e-15
            && c[1] >= a[1].min(b[1]) - 1e-15
            && c[1] <= a[1].max(b[1]) + 1e-15
    };
    let tol = 1e-14;
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    if ((d1 > tol && d2 < -tol) || (d1 < -tol && d2 > tol)) && ((d3 > tol && d4 < -tol) || (d3 < -tol && d4 > tol)) {
        return true;
    }
    (d1.abs() <= tol && on(q1, q2, p1))
        || (d2.abs() <= tol && on(q1, q2, p2))
        || (d3.abs() <= tol && on(p1, p2, q1))
        || (d4.abs() <= tol && on(p1, p2, q2))
}
