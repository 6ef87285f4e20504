//! The symmetry-encoded primitives of the hierarchy (docs/model.md): the chain's six from its two
//! trained skills by mirror and fore-aft flip, the ring's N from one by cyclic rotation.
//!
//! - Mirror (reflection across the body axis): angles and rates change sign, `M(x) = -x`.
//! - Fore-aft flip (the chain numbered from its other end): the order reverses and, since a
//!   left turn walked backwards is a right turn, the signs change too: `F(x)_i = -x_{N-1-i}`.
//! - Ring rotation by k (vertex k relabelled 0): `R_k(x)_i = x_{(i+k) mod N}`.
//! - Star rotation by k arms (arm k relabelled 0, [`star_turned`]): each arm's bends move with
//!   it, and a hub angle, measured from arm 0, becomes `h'_j = h_{(j+k) mod K} - h_k`
//!   (`h_0 = 0`). A star's strains, if its links stretch, move with their arms.
//! - Star mirror (reflection across arm 0's axis, [`star_mirrored`]): arm `a` and arm
//!   `K - a` trade places and every angle changes sign (strains keep theirs).
//!
//! A primitive `T p T^-1` runs policy `p` on the transformed angles and maps its action back.
//! Observations are the joint angles (offsets from the rest shape), the skills' only sensor.
//!
//! Either set may carry a *confined* skill: a forward stroke trained between two walls at a
//! constriction's gap. It stands in for a primitive while the swimmer is squeezed (its strokes
//! refused at a wall, [`crate::hierarchy::chemotaxis`]): the chain's forward group {1, 2, 6}
//! takes it as it is, the backward group {3, 4, 5} its fore-aft flip; ring primitive k takes it
//! turned by k.

use crate::error::{Result, invalid};
use crate::hierarchy::train::Policy;
use crate::sim::swimmer::Topology;
use rand::rngs::StdRng;
use std::path::{Path, PathBuf};

/// The chain's primitives in their circular order (docs/model.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChainPrimitive {
    /// 1: forward.
    Forward = 1,
    /// 2: left-forward.
    LeftForward = 2,
    /// 3: left-backward.
    LeftBackward = 3,
    /// 4: backward.
    Backward = 4,
    /// 5: right-backward.
    RightBackward = 5,
    /// 6: right-forward.
    RightForward = 6,
}

impl ChainPrimitive {
    /// All six, in circular order.
    pub const ALL: [ChainPrimitive; 6] = [
        ChainPrimitive::Forward,
        ChainPrimitive::LeftForward,
        ChainPrimitive::LeftBackward,
        ChainPrimitive::Backward,
        ChainPrimitive::RightBackward,
        ChainPrimitive::RightForward,
    ];

    /// From its number 1..=6.
    pub fn from_index(i: usize) -> Result<Self> {
        Self::ALL.get(i.wrapping_sub(1)).copied().ok_or_else(|| invalid("primitive", i, "chain primitives are 1..=6"))
    }

    /// Whether it swims towards the front tip (the paper's group {1, 2, 6}).
    pub fn is_forward(self) -> bool {
        matches!(self, ChainPrimitive::Forward | ChainPrimitive::LeftForward | ChainPrimitive::RightForward)
    }
}

fn mirror(x: &[f32]) -> Vec<f32> {
    x.iter().map(|v| -v).collect()
}

fn flip(x: &[f32]) -> Vec<f32> {
    x.iter().rev().map(|v| -v).collect()
}

/// The chain's six primitives from the forward and the left-forward skill.
pub struct ChainPrimitives {
    forward: Policy,
    left_forward: Policy,
    confined: Option<Policy>,
}

/// Refuses a primitive skill that observes more than the angles (what the primitives feed it).
fn angles_only(p: &Policy) -> Result<()> {
    let sensors = &p.meta.config.scenario()?.env.sensors;
    if sensors.as_slice() != [crate::env::Sensor::Angles] {
        return Err(invalid("primitive policy", &p.meta.config.name, "must observe the angles only"));
    }
    Ok(())
}

/// Refuses a ring skill that observes more than the angles or swims along another polarity
/// than 0 (primitive k turns it by k vertices).
fn polarity_zero(p: &Policy) -> Result<()> {
    angles_only(p)?;
    if p.meta.config.scenario()?.env.reward.polarity != 0 {
        return Err(invalid("primitive policy", &p.meta.config.name, "must swim along polarity 0"));
    }
    Ok(())
}

/// Refuses a confined skill of another body than the primitives'.
fn same_body(confined: &Policy, skill: &Policy) -> Result<()> {
    angles_only(confined)?;
    if confined.meta.observation_len != skill.meta.observation_len {
        return Err(invalid(
            "confined policy",
            &confined.meta.config.name,
            format!(
                "observes {} angles, the primitives' skills {}",
                confined.meta.observation_len, skill.meta.observation_len
            ),
        ));
    }
    Ok(())
}

impl ChainPrimitives {
    /// From the two trained skills (their observation must be the angles alone).
    pub fn new(forward: Policy, left_forward: Policy) -> Result<Self> {
        angles_only(&forward)?;
        angles_only(&left_forward)?;
        Ok(Self { forward, left_forward, confined: None })
    }

    /// With a confined forward skill (the squeezed stroke of every primitive).
    pub fn with_confined(mut self, forward: Policy) -> Result<Self> {
        same_body(&forward, &self.forward)?;
        self.confined = Some(forward);
        Ok(self)
    }

    /// The action `[N]` of primitive `which` at angles `theta` (offsets from straight).
    pub fn act(&self, which: ChainPrimitive, theta: &[f32]) -> Vec<f32> {
        self.act_with(which, theta, None)
    }

    /// As [`ChainPrimitives::act`], the actions sampled from the policy when `rng` is given.
    pub fn act_with(&self, which: ChainPrimitive, theta: &[f32], rng: Option<&mut StdRng>) -> Vec<f32> {
        use ChainPrimitive::*;
        let (p, mirrored, flipped) = match which {
            Forward => (&self.forward, false, false),
            LeftForward => (&self.left_forward, false, false),
            LeftBackward => (&self.left_forward, false, true),
            Backward => (&self.forward, false, true),
            RightBackward => (&self.left_forward, true, true),
            RightForward => (&self.left_forward, true, false),
        };
        Self::transformed(p, mirrored, flipped, theta, rng)
    }

    /// The squeezed stroke of primitive `which` (the confined skill, flipped for the backward
    /// group), or none without a confined skill.
    pub fn act_confined(&self, which: ChainPrimitive, theta: &[f32], rng: Option<&mut StdRng>) -> Option<Vec<f32>> {
        let p = self.confined.as_ref()?;
        Some(Self::transformed(p, false, !which.is_forward(), theta, rng))
    }

    fn transformed(p: &Policy, mirrored: bool, flipped: bool, theta: &[f32], rng: Option<&mut StdRng>) -> Vec<f32> {
        // T = mirror and/or flip; both are involutions and commute.
        let t = |x: &[f32]| {
            let y = if flipped { flip(x) } else { x.to_vec() };
            if mirrored { mirror(&y) } else { y }
        };
        match rng {
            Some(rng) => t(&p.sample(&t(theta), 1, rng, false)),
            None => t(&p.act(&t(theta), 1)),
        }
    }
}

/// The ring's N primitives: primitive k is the polarity-0 skill on the angles rotated by k.
pub struct RingPrimitives {
    skill: Policy,
    n: usize,
    confined: Option<Policy>,
}

impl RingPrimitives {
    /// From the trained polarity-0 skill.
    pub fn new(skill: Policy) -> Result<Self> {
        polarity_zero(&skill)?;
        let n = skill.meta.config.scenario()?.swimmer.hinges;
        Ok(Self { skill, n, confined: None })
    }

    /// With a confined polarity-0 skill (primitive k's squeezed stroke is it turned by k).
    pub fn with_confined(mut self, skill: Policy) -> Result<Self> {
        same_body(&skill, &self.skill)?;
        polarity_zero(&skill)?;
        self.confined = Some(skill);
        Ok(self)
    }

    /// Number of primitives (= N).
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are none (never: N >= 3).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The action of primitive `k` at angles `theta` (offsets from the regular polygon).
    pub fn act(&self, k: usize, theta: &[f32]) -> Vec<f32> {
        self.act_with(k, theta, None)
    }

    /// As [`RingPrimitives::act`], the actions sampled from the policy when `rng` is given.
    pub fn act_with(&self, k: usize, theta: &[f32], rng: Option<&mut StdRng>) -> Vec<f32> {
        Self::rotated(&self.skill, self.n, k, theta, rng)
    }

    /// The squeezed stroke of primitive `k` (the confined skill turned by k), or none without
    /// a confined skill.
    pub fn act_confined(&self, k: usize, theta: &[f32], rng: Option<&mut StdRng>) -> Option<Vec<f32>> {
        Some(Self::rotated(self.confined.as_ref()?, self.n, k, theta, rng))
    }

    fn rotated(skill: &Policy, n: usize, k: usize, theta: &[f32], rng: Option<&mut StdRng>) -> Vec<f32> {
        // The angles, then (extensible links) the strains: each block of N turns with the ring
        // (link i runs from vertex i to vertex i + 1, so its strain turns as the angles do).
        let turn = |x: &[f32], by: usize| -> Vec<f32> {
            x.chunks(n).flat_map(|b| (0..b.len()).map(move |i| b[(i + by) % b.len()])).collect()
        };
        let rotated = turn(theta, k % n);
        let a = match rng {
            Some(rng) => skill.sample(&rotated, 1, rng, false),
            None => skill.act(&rotated, 1),
        };
        turn(&a, (n - k % n) % n)
    }
}

/// The star's 2K primitives in circular order: primitive `2k` is the forward skill (towards arm
/// 0's tip) turned by k arms, so that it swims towards arm k's tip, and `2k + 1` its mirror
/// image about that arm, which swims the same way turning the other way (as the chain's left
/// and right).
pub struct StarPrimitives {
    skill: Policy,
    arms: usize,
    arm_links: usize,
}

impl StarPrimitives {
    /// From the trained forward skill of a star.
    pub fn new(skill: Policy) -> Result<Self> {
        angles_only(&skill)?;
        let body = skill.meta.config.scenario()?.swimmer;
        let (Some(arms), Some(arm_links)) = (body.arms, body.arm_links) else {
            return Err(invalid("primitive policy", &skill.meta.config.name, "was not trained on a star"));
        };
        Ok(Self { skill, arms, arm_links })
    }

    /// Number of primitives (= 2K).
    pub fn len(&self) -> usize {
        2 * self.arms
    }

    /// Whether there are none (never).
    pub fn is_empty(&self) -> bool {
        self.arms == 0
    }

    /// The action of primitive `index` at angles `theta`, sampled when `rng` is given: the
    /// skill on the shape turned by `index / 2` arms (and mirrored when `index` is odd), its
    /// action mapped back.
    pub fn act_with(&self, index: usize, theta: &[f32], rng: Option<&mut StdRng>) -> Vec<f32> {
        let (arms, m) = (self.arms, self.arm_links);
        let (k, mirrored) = ((index / 2) % arms, index % 2 == 1);
        let t = |x: &[f32]| {
            let turned = star_turned(x, arms, m, k);
            if mirrored { star_mirrored(&turned, arms, m) } else { turned }
        };
        let a = match rng {
            Some(rng) => self.skill.sample(&t(theta), 1, rng, false),
            None => self.skill.act(&t(theta), 1),
        };
        // The inverse: mirror back (an involution), then turn back.
        let back = if mirrored { star_mirrored(&a, arms, m) } else { a };
        star_turned(&back, arms, m, (arms - k) % arms)
    }
}

/// A star's shape vector (angles, then any strains) relabelled so that arm `by` is arm 0 (see
/// the module doc). Linear, and turning by `K - by` undoes it.
pub fn star_turned<T: Copy + std::ops::Sub<Output = T> + std::ops::Neg<Output = T> + Default>(
    x: &[T],
    arms: usize,
    m: usize,
    by: usize,
) -> Vec<T> {
    star_relabelled(x, arms, m, |j| (j + by) % arms, by, false)
}

/// A star's shape vector mirrored across arm 0's axis (see the module doc): an involution.
pub fn star_mirrored<T: Copy + std::ops::Sub<Output = T> + std::ops::Neg<Output = T> + Default>(
    x: &[T],
    arms: usize,
    m: usize,
) -> Vec<T> {
    star_relabelled(x, arms, m, |j| (arms - j) % arms, 0, true)
}

/// The shape vector of the same star with its arms relabelled: new arm `j` is old arm
/// `old_of(j)`, hub angles measured from old arm `reference` (the new arm 0), every angle
/// negated when `mirrored`; each arm's strains move with it unchanged.
fn star_relabelled<T: Copy + std::ops::Sub<Output = T> + std::ops::Neg<Output = T> + Default>(
    x: &[T],
    arms: usize,
    m: usize,
    old_of: impl Fn(usize) -> usize,
    reference: usize,
    mirrored: bool,
) -> Vec<T> {
    let angles = arms * m - 1;
    // Hub angle of arm a (arm 0's is zero by definition).
    let hub = |a: usize| if a == 0 { T::default() } else { x[a * m - 1] };
    let sign = |v: T| if mirrored { -v } else { v };
    let mut out = Vec::with_capacity(x.len());
    for j in 0..arms {
        let old = old_of(j);
        if j > 0 {
            out.push(sign(hub(old) - hub(reference)));
        }
        out.extend((0..m - 1).map(|b| sign(x[old * m + b])));
    }
    for j in 0..(x.len() - angles) / m.max(1) {
        let old = old_of(j);
        out.extend_from_slice(&x[angles + old * m..angles + (old + 1) * m]);
    }
    out
}

/// The primitives of one body plan.
pub enum Primitives {
    /// The chain's six.
    Chain(Box<ChainPrimitives>),
    /// The ring's N.
    Ring(Box<RingPrimitives>),
    /// The star's K.
    Star(Box<StarPrimitives>),
}

impl Primitives {
    /// How many.
    pub fn len(&self) -> usize {
        match self {
            Primitives::Chain(_) => 6,
            Primitives::Ring(r) => r.len(),
            Primitives::Star(s) => s.len(),
        }
    }

    /// Whether there are none (never).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The hinges of the body the primitives were trained on (their observation is its angles).
    pub fn hinges(&self) -> usize {
        match self {
            Primitives::Chain(c) => c.forward.meta.observation_len,
            Primitives::Ring(r) => r.skill.meta.observation_len,
            Primitives::Star(s) => s.skill.meta.observation_len,
        }
    }

    /// The low-level action of primitive `index` (0-based in circular order) at `theta`,
    /// sampled from the skill's policy when `rng` is given.
    pub fn act(&self, index: usize, theta: &[f32], rng: Option<&mut StdRng>) -> Result<Vec<f32>> {
        Ok(match self {
            Primitives::Chain(c) => c.act_with(ChainPrimitive::from_index(index + 1)?, theta, rng),
            Primitives::Ring(r) => r.act_with(index, theta, rng),
            Primitives::Star(s) => s.act_with(index, theta, rng),
        })
    }

    /// Whether the set has a confined skill.
    pub fn has_confined(&self) -> bool {
        match self {
            Primitives::Chain(c) => c.confined.is_some(),
            Primitives::Ring(r) => r.confined.is_some(),
            Primitives::Star(_) => false,
        }
    }

    /// The squeezed stroke of primitive `index`: as [`Self::act`] with the confined skill, or
    /// the primitive's own stroke when the set has none.
    pub fn act_confined(&self, index: usize, theta: &[f32], mut rng: Option<&mut StdRng>) -> Result<Vec<f32>> {
        let squeezed = match self {
            Primitives::Chain(c) => c.act_confined(ChainPrimitive::from_index(index + 1)?, theta, rng.as_deref_mut()),
            Primitives::Ring(r) => r.act_confined(index, theta, rng.as_deref_mut()),
            Primitives::Star(_) => None,
        };
        match squeezed {
            Some(a) => Ok(a),
            None => self.act(index, theta, rng),
        }
    }
}

/// The primitives' policy folders shipped in `policies/`, found from the working directory or
/// the source tree.
pub fn default_primitives(topology: Topology) -> Vec<PathBuf> {
    let names: &[&str] = match topology {
        Topology::Chain => &["chain-forward", "chain-left-forward"],
        Topology::Ring => &["ring-forward"],
        Topology::Star => &["star-forward"],
    };
    let base = if Path::new("policies").is_dir() {
        PathBuf::from("policies")
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("policies")
    };
    names.iter().map(|n| base.join(n)).collect()
}

/// The shipped primitives of a body: [`default_primitives`], except that a ring with
/// extensible links takes `policies/extensible-ring-forward` (the rigid ring's skill senses
/// no strains).
pub fn default_primitives_of(topology: Topology, extensible: bool) -> Vec<PathBuf> {
    let mut dirs = default_primitives(topology);
    if extensible && topology == Topology::Ring {
        dirs = dirs.iter().map(|d| d.with_file_name("extensible-ring-forward")).collect();
    }
    dirs
}

/// Loads the primitives of `topology` from policy folders (chain: forward, left-forward;
/// ring: the polarity-0 skill), each set optionally followed by a confined skill's folder.
pub fn load_primitives(topology: Topology, dirs: &[PathBuf]) -> Result<Primitives> {
    let confined = |c: Option<&PathBuf>| c.map(|d| Policy::load(d)).transpose();
    match (topology, dirs) {
        (Topology::Chain, [f, l, rest @ ..]) if rest.len() <= 1 => {
            let mut c = ChainPrimitives::new(Policy::load(f)?, Policy::load(l)?)?;
            if let Some(p) = confined(rest.first())? {
                c = c.with_confined(p)?;
            }
            Ok(Primitives::Chain(Box::new(c)))
        }
        (Topology::Ring, [r, rest @ ..]) if rest.len() <= 1 => {
            let mut r = RingPrimitives::new(Policy::load(r)?)?;
            if let Some(p) = confined(rest.first())? {
                r = r.with_confined(p)?;
            }
            Ok(Primitives::Ring(Box::new(r)))
        }
        (Topology::Star, [s]) => Ok(Primitives::Star(Box::new(StarPrimitives::new(Policy::load(s)?)?))),
        _ => Err(invalid(
            "primitives",
            dirs.len(),
            "the chain takes two policy folders (forward, left-forward), the ring one, each optionally followed by a confined skill's; the star one (its forward skill)",
        )),
    }
}
