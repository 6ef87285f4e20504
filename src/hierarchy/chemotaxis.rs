//! The upper level of the hierarchy (docs/model.md): swimmers sequence their primitives up a
//! chemical gradient. A coarse step picks candidate primitives from the concentrations at the
//! body (chain: front tip against rear tip; ring: the hinge of highest concentration) and draws
//! one at random; the learned level adjusts it by -1, 0 or +1 in the primitives' circular
//! order; the primitive then runs for an interval of low-level steps; the reward is the change
//! of the hinge-summed concentration over the interval.

use crate::env::VecEnv;
use crate::error::{Error, Result, invalid};
use crate::hierarchy::low_level::env_snapshot;
use crate::hierarchy::primitives::Primitives;
use crate::rl::env::{ActionSpace, RlEnv, StateMap, Transition};
use crate::sim::field::{PointSources, SourcePath};
use crate::util::seed::indexed_seed;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What the high level observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ObservationMode {
    /// The authors' code: only the current primitive (one-hot).
    #[default]
    Paper,
    /// The hinge concentrations relative to their mean (divided by it), then the current
    /// primitive (one-hot).
    Sensors,
    /// The ring only: the hinge concentrations relative to their mean, divided by the largest
    /// of them in absolute value, seen from the current primitive (entry `j` is vertex `j + k`
    /// of primitive `k`). The ring's primitives are one skill turned by whole vertices, so
    /// what a good adjustment depends on is where the chemical lies relative to the
    /// primitive's own polarity: in this frame one rule serves every primitive, instead of N
    /// rules to learn apart, and it does not depend on the distance to the source.
    Aligned,
}

/// What the high level's reward measures the change of over an interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum HighReward {
    /// The hinge-summed concentration (the paper's reward).
    #[default]
    Concentration,
    /// Its logarithm: the same step up a `1/r` field pays `dr/r` instead of `dr/r^2`, so that
    /// swimmers near their source and far from it weigh alike in one batch (with `relocate`).
    LogConcentration,
}

/// Training near the source without resets: a swimmer whose centroid comes within `radius`
/// of its target (the first source) gets a new target `distance` away in a random direction
/// (drawn statelessly from the seed, the swimmer and its count of targets reached). The
/// reward of the interval that reached it is measured before the move.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Relocate {
    /// Reaching distance of the centroid (the evaluation's `success.radius`).
    pub radius: f64,
    /// Distance of the new target from the centroid.
    pub distance: f64,
    /// Round the new target to the nearest point of a square lattice of this spacing (e.g.
    /// the vortex cells' size, so that every target sits at a corner of four cells, as the
    /// vortex scenario's does); none: anywhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice: Option<f64>,
}

impl Relocate {
    /// Checks ranges: the rounded target must still lie beyond the reaching distance.
    pub fn validate(&self) -> Result<()> {
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(invalid("high.relocate.radius", self.radius, "must be positive and finite"));
        }
        if let Some(l) = self.lattice
            && !(l.is_finite() && l > 0.0)
        {
            return Err(invalid("high.relocate.lattice", l, "must be positive and finite"));
        }
        let rounding = self.lattice.map_or(0.0, |l| l * std::f64::consts::FRAC_1_SQRT_2);
        if !(self.distance.is_finite() && self.distance > self.radius + rounding) {
            return Err(invalid(
                "high.relocate.distance",
                self.distance,
                format!("must be finite and above radius + lattice / sqrt 2 = {}", self.radius + rounding),
            ));
        }
        Ok(())
    }
}

/// Settings of the high level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighLevelConfig {
    /// Low-level steps per high-level step (the authors: 5 chain, 20 ring).
    pub interval: usize,
    /// Rerun the coarse step every this many high-level steps (the authors: 20).
    #[serde(default = "twenty")]
    pub reselect_every: usize,
    /// Observation.
    #[serde(default)]
    pub observation: ObservationMode,
    /// Reward = `reward_scale` x change of the hinge-summed concentration.
    #[serde(default = "hundred")]
    pub reward_scale: f64,
    /// Seed of the coarse step's random draws.
    #[serde(default)]
    pub seed: u64,
    /// The primitives' policy folders (chain: forward, left-forward; ring: the polarity-0
    /// skill); the shipped ones in policies/ when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub primitives: Option<Vec<std::path::PathBuf>>,
    /// Draw the primitives' low-level actions from their policies instead of taking the mean
    /// action (seeded statelessly, so a resumed run samples alike). Off by default: under the
    /// `stop` rule the mean ring stroke no longer stalls, and it is faster (README).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub sample_primitives: bool,
    /// What the reward measures.
    #[serde(default, skip_serializing_if = "is_default")]
    pub reward: HighReward,
    /// Move each swimmer's target on once it is reached (training only: the evaluation keeps
    /// the scenario's sources); none: the targets stay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relocate: Option<Relocate>,
    /// With a confined skill among the primitives: low-level steps a swimmer keeps the
    /// squeezed stroke after its last stroke refused at a wall (a reflex of the low level;
    /// the upper level goes on choosing the primitive). Default 50 (about four chain strokes).
    #[serde(default = "fifty", skip_serializing_if = "is_fifty")]
    pub squeeze_hold: usize,
    /// With a confined skill: the reflex fires also when a vertex comes within this distance
    /// of a wall or the plate (units of the scenario's length), not only when a stroke is
    /// refused there: under hard contact (`constrain`, `comply`) strokes are rarely refused.
    /// None: refusals alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub squeeze_reach: Option<f64>,
    /// Append the trend to the observation: how the log of the hinge-summed concentration
    /// changed over the last interval, times 100 (a temporal comparison, as a bacterium makes,
    /// where the other observations are a snapshot). A level that sees only the pattern at the
    /// body cannot tell whether its last choice took it up the gradient; in a flow that turns
    /// it (a vortex core) the same pattern may come with a fall.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub trend: bool,
}

fn fifty() -> usize {
    50
}

fn is_fifty(x: &usize) -> bool {
    *x == 50
}

fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
}

fn twenty() -> usize {
    20
}

fn hundred() -> f64 {
    100.0
}

impl HighLevelConfig {
    /// The authors' settings for a topology.
    pub fn paper(topology: crate::sim::swimmer::Topology) -> Self {
        let interval = match topology {
            crate::sim::swimmer::Topology::Chain | crate::sim::swimmer::Topology::Star => 5,
            crate::sim::swimmer::Topology::Ring => 20,
        };
        Self {
            interval,
            reselect_every: 20,
            observation: ObservationMode::Paper,
            reward_scale: 100.0,
            seed: 0,
            primitives: None,
            sample_primitives: false,
            reward: HighReward::Concentration,
            relocate: None,
            squeeze_hold: fifty(),
            squeeze_reach: None,
            trend: false,
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if !(1..=10_000).contains(&self.interval) {
            return Err(invalid("high.interval", self.interval, "must lie in 1..=10000"));
        }
        if self.reselect_every == 0 {
            return Err(invalid("high.reselect_every", 0, "must be at least 1"));
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return Err(invalid("high.reward_scale", self.reward_scale, "must be positive and finite"));
        }
        if let Some(r) = &self.relocate {
            r.validate()?;
        }
        if !(1..=1_000_000).contains(&self.squeeze_hold) {
            return Err(invalid("high.squeeze_hold", self.squeeze_hold, "must lie in 1..=1000000"));
        }
        if let Some(r) = self.squeeze_reach {
            crate::error::check_positive("high.squeeze_reach", r)?;
        }
        Ok(())
    }
}

/// The coarse step's candidates (0-based primitive indices).
pub fn candidates(prims: &Primitives, env: &VecEnv, i: usize) -> Vec<usize> {
    match prims {
        Primitives::Chain(_) => {
            let tips = env.tip_concentrations(i);
            // [rear, front]: forward group {1, 2, 6}, else backward {3, 4, 5}.
            if tips[1] > tips[0] { vec![0, 1, 5] } else { vec![2, 3, 4] }
        }
        Primitives::Ring(r) => {
            let n = r.len();
            let c = env.hinge_concentrations(i);
            let v = (0..n).fold(0, |best, j| if c[j] > c[best] { j } else { best });
            // Primitive k's front half is vertices k..k+N/2-1.
            (0..n).filter(|&k| (v + n - k) % n < n / 2).collect()
        }
        Primitives::Star(s) => {
            // Towards the arm whose tip senses the most, turning either way.
            let c = env.tip_concentrations(i);
            let best = (0..(s.len() / 2).min(c.len())).fold(0, |best, a| if c[a] > c[best] { a } else { best });
            vec![2 * best, 2 * best + 1]
        }
    }
}

/// B swimmers driven by their primitives, one high-level step at a time.
pub struct HighLevelEnv {
    env: VecEnv,
    prims: Primitives,
    cfg: HighLevelConfig,
    current: Vec<usize>,
    since_coarse: Vec<usize>,
    draws: Vec<u64>,
    sample_seed: Option<u64>,
    low_steps: u64,
    tolerate_failures: bool,
    failed: Vec<Option<String>>,
    /// The scenario's sources (a relocated target replaces the first, the others stay).
    sources: PointSources,
    /// Targets each swimmer has reached (`relocate`); where it is above 0, the swimmer's own
    /// field holds its moved target.
    reached: Vec<u64>,
    /// The sample index of swimmer 0: every draw of swimmer `i` is seeded by `first_index + i`.
    first_index: usize,
    /// Low-level steps each swimmer still swims its squeezed stroke (confined skill only).
    squeezing: Vec<usize>,
    /// Null low-level steps of each swimmer since this environment was built (a diagnostic,
    /// not checkpointed).
    null_steps: Vec<u64>,
    /// The change of each swimmer's log hinge-summed concentration over the last interval
    /// (`[high] trend`; 0 before the first).
    trend: Vec<f64>,
}

/// The high level's own state, saved in checkpoints beside the swimmers'.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HighState {
    /// Current primitive per swimmer.
    pub current: Vec<usize>,
    /// High-level steps since each swimmer's last coarse step.
    pub since_coarse: Vec<usize>,
    /// Coarse draws made per swimmer.
    pub draws: Vec<u64>,
    /// Low-level steps taken (seeds the sampled primitives).
    pub low_steps: u64,
    /// Each swimmer's relocated target, none where it keeps the scenario's (`relocate` only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub targets: Vec<Option<[f64; 2]>>,
    /// Targets each swimmer has reached (`relocate` only; seeds the next target).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reached: Vec<u64>,
    /// Low-level steps each swimmer still swims its squeezed stroke (primitives with a
    /// confined skill only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub squeezing: Vec<usize>,
    /// The last interval's change of each swimmer's log hinge-summed concentration (`[high]
    /// trend` only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trend: Vec<f64>,
}

impl HighLevelEnv {
    /// Low-level steps per high-level step (`[high] interval`).
    pub fn interval(&self) -> usize {
        self.cfg.interval
    }

    /// Over a chemotaxis environment (its swimmers must match the primitives).
    pub fn new(env: VecEnv, prims: Primitives, cfg: HighLevelConfig) -> Result<Self> {
        Self::new_at(env, prims, cfg, 0)
    }

    /// [`Self::new`] for the samples `first_index..first_index + B` of a larger run: each
    /// swimmer draws (coarse steps, sampled primitives, relocated targets) as that sample of
    /// the whole run, so a run split into chunks equals one run.
    pub fn new_at(env: VecEnv, prims: Primitives, cfg: HighLevelConfig, first_index: usize) -> Result<Self> {
        cfg.validate()?;
        let topo_ok = matches!(
            (&prims, env.swimmer().topology()),
            (Primitives::Chain(_), crate::sim::swimmer::Topology::Chain)
                | (Primitives::Ring(_), crate::sim::swimmer::Topology::Ring)
                | (Primitives::Star(_), crate::sim::swimmer::Topology::Star)
        );
        if !topo_ok || (matches!(prims, Primitives::Ring(_)) && prims.len() != env.swimmer().hinges()) {
            return Err(invalid("primitives", prims.len(), "do not match the scenario's swimmer"));
        }
        if prims.hinges() != env.swimmer().shape_len() {
            return Err(invalid(
                "swimmer.hinges",
                env.swimmer().shape_len(),
                format!("the primitives were trained on a body of {} hinges", prims.hinges()),
            ));
        }
        let sources = match &env.config().field {
            Some(f) if !f.sources.is_empty() => f.clone(),
            _ => return Err(invalid("env.field", "none", "chemotaxis needs a chemical field")),
        };
        if cfg.observation == ObservationMode::Aligned && !matches!(prims, Primitives::Ring(_)) {
            return Err(invalid("high.observation", "aligned", "is for the ring (its primitives are turned copies)"));
        }
        let b = env.len();
        let sample_seed = cfg.sample_primitives.then_some(cfg.seed ^ 0x5EED);
        let mut h = Self {
            env,
            prims,
            cfg,
            current: vec![0; b],
            since_coarse: vec![0; b],
            draws: vec![0; b],
            sample_seed,
            low_steps: 0,
            null_steps: vec![0; b],
            tolerate_failures: false,
            failed: vec![None; b],
            sources,
            reached: vec![0; b],
            first_index,
            squeezing: vec![0; b],
            trend: vec![0.0; b],
        };
        for i in 0..b {
            h.coarse(i);
        }
        Ok(h)
    }

    /// The high level's state (with [`VecEnv::snapshot`], all a resumed run needs).
    pub fn high_state(&self) -> HighState {
        HighState {
            current: self.current.clone(),
            since_coarse: self.since_coarse.clone(),
            draws: self.draws.clone(),
            low_steps: self.low_steps,
            // Empty without `relocate`: such checkpoints stay as they were.
            targets: match self.cfg.relocate {
                Some(_) => {
                    (0..self.batch()).map(|i| if self.reached[i] > 0 { self.env.target(i) } else { None }).collect()
                }
                None => Vec::new(),
            },
            reached: if self.cfg.relocate.is_some() { self.reached.clone() } else { Vec::new() },
            // Empty without a confined skill: such checkpoints stay as they were.
            squeezing: if self.prims.has_confined() { self.squeezing.clone() } else { Vec::new() },
            trend: if self.cfg.trend { self.trend.clone() } else { Vec::new() },
        }
    }

    /// Continues from a saved state: the swimmers' and the high level's.
    pub fn restore_parts(&mut self, env: &crate::env::EnvSnapshot, high: &HighState) -> Result<()> {
        let b = self.batch();
        if high.current.len() != b || high.since_coarse.len() != b || high.draws.len() != b {
            return Err(invalid("checkpoint.high", high.current.len(), format!("the environment has {b} swimmers")));
        }
        let relocating = self.cfg.relocate.is_some();
        if relocating && (high.targets.len() != b || high.reached.len() != b) {
            return Err(invalid(
                "checkpoint.high.targets",
                high.targets.len(),
                format!("[high] relocate needs one target per swimmer ({b})"),
            ));
        }
        let squeezing = match (self.prims.has_confined(), high.squeezing.len()) {
            (false, _) | (true, 0) => vec![0; b],
            (true, n) if n == b => high.squeezing.clone(),
            (true, n) => {
                return Err(invalid("checkpoint.high.squeezing", n, format!("the environment has {b} swimmers")));
            }
        };
        let trend = match (self.cfg.trend, high.trend.len()) {
            (false, _) => vec![0.0; b],
            (true, n) if n == b => high.trend.clone(),
            (true, n) => {
                return Err(invalid("checkpoint.high.trend", n, format!("[high] trend needs one per swimmer ({b})")));
            }
        };
        self.env.restore(env)?;
        self.squeezing = squeezing;
        self.trend = trend;
        if relocating {
            for (i, t) in high.targets.iter().enumerate() {
                if let Some(p) = *t {
                    self.move_target(i, p)?;
                }
            }
            self.reached = high.reached.clone();
        }
        self.current = high.current.clone();
        self.since_coarse = high.since_coarse.clone();
        self.draws = high.draws.clone();
        self.low_steps = high.low_steps;
        Ok(())
    }

    /// Keep stepping when a swimmer's solve fails (its step is undone by the backend) and
    /// record the first failure per swimmer in [`Self::failures`], instead of returning the
    /// error: an evaluation then loses that sample only, not the batch.
    pub fn tolerate_failures(&mut self, on: bool) {
        self.tolerate_failures = on;
    }

    /// The first failure of each swimmer (with [`Self::tolerate_failures`]).
    pub fn failures(&self) -> &[Option<String>] {
        &self.failed
    }

    /// Each swimmer's null low-level steps (strokes refused or held still) since this
    /// environment was built.
    pub fn null_steps(&self) -> &[u64] {
        &self.null_steps
    }

    /// The low-level environment.
    pub fn inner(&self) -> &VecEnv {
        &self.env
    }

    /// The current primitive of each swimmer (0-based).
    pub fn current(&self) -> &[usize] {
        &self.current
    }

    fn coarse(&mut self, i: usize) {
        let cands = candidates(&self.prims, &self.env, i);
        // A stateless draw (seed, swimmer, draw count): a resumed run draws the same.
        let sample = self.first_index + i;
        let mut rng = StdRng::seed_from_u64(indexed_seed(self.cfg.seed.wrapping_add(self.draws[i]), sample));
        self.draws[i] += 1;
        self.current[i] = cands[rng.random_range(0..cands.len())];
        self.since_coarse[i] = 0;
    }

    /// What the reward measures the change of.
    fn reward_measure(&self, i: usize) -> f64 {
        match self.cfg.reward {
            HighReward::Concentration => self.env.hinge_concentrations(i).iter().sum(),
            HighReward::LogConcentration => self.log_concentration(i),
        }
    }

    /// The log of swimmer `i`'s hinge-summed concentration.
    fn log_concentration(&self, i: usize) -> f64 {
        self.env.hinge_concentrations(i).iter().sum::<f64>().max(f64::MIN_POSITIVE).ln()
    }

    /// Swimmer `i`'s target now (its own field's: a mixed batch's swimmers differ).
    pub fn target(&self, i: usize) -> Option<[f64; 2]> {
        self.env.target(i)
    }

    fn move_target(&mut self, i: usize, p: [f64; 2]) -> Result<()> {
        let mut f = self.sources.clone();
        f.sources[0].path = SourcePath::Static { x: p[0], y: p[1] };
        self.env.set_field(i, Arc::new(f))
    }

    /// Moves on the targets of the swimmers that reached theirs (`relocate`); returns how many.
    fn relocate_reached(&mut self) -> Result<usize> {
        let Some(r) = self.cfg.relocate.clone() else { return Ok(0) };
        let mut moved = 0;
        for i in 0..self.batch() {
            let (Some(t), false) = (self.target(i), self.env.frozen()[i]) else { continue };
            let c = self.env.centroid(i);
            if (c[0] - t[0]).hypot(c[1] - t[1]) >= r.radius {
                continue;
            }
            let seed = (self.cfg.seed ^ 0x007A_26E7).wrapping_add(self.reached[i]);
            let phi = StdRng::seed_from_u64(indexed_seed(seed, self.first_index + i))
                .random_range(0.0..std::f64::consts::TAU);
            let mut p = [c[0] + r.distance * phi.cos(), c[1] + r.distance * phi.sin()];
            if let Some(l) = r.lattice {
                p = p.map(|x| (x / l).round() * l);
            }
            self.reached[i] += 1;
            self.move_target(i, p)?;
            moved += 1;
        }
        Ok(moved)
    }
}

impl RlEnv for HighLevelEnv {
    fn batch(&self) -> usize {
        self.env.len()
    }

    fn observation_len(&self) -> usize {
        let own = match self.cfg.observation {
            ObservationMode::Paper => self.prims.len(),
            // The relative concentrations at the sensor points.
            ObservationMode::Sensors => self.env.swimmer().sensor_vertices().len() + self.prims.len(),
            ObservationMode::Aligned => self.env.swimmer().sensor_vertices().len(),
        };
        own + usize::from(self.cfg.trend)
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Discrete { choices: 3 }
    }

    fn observe(&self) -> Vec<f32> {
        let p = self.prims.len();
        let mut out = Vec::with_capacity(self.batch() * self.observation_len());
        for i in 0..self.batch() {
            let relative = || {
                let c = self.env.hinge_concentrations(i);
                let mean = c.iter().sum::<f64>() / c.len() as f64;
                c.iter().map(|&x| if mean > 0.0 { (x / mean - 1.0) as f32 } else { 0.0 }).collect::<Vec<f32>>()
            };
            match self.cfg.observation {
                ObservationMode::Paper => {}
                ObservationMode::Sensors => out.extend(relative()),
                ObservationMode::Aligned => {
                    let c = relative();
                    let (n, k) = (c.len(), self.current[i]);
                    // Scale-free: the pattern's largest entry is +-1 at any distance from the
                    // source and any strength, so what the level learns far away holds near.
                    let max = c.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                    let scale = if max > 0.0 { 1.0 / max } else { 0.0 };
                    out.extend((0..n).map(|j| c[(j + k) % n] * scale));
                }
            }
            if self.cfg.observation != ObservationMode::Aligned {
                out.extend((0..p).map(|k| f32::from(u8::from(k == self.current[i]))));
            }
            if self.cfg.trend {
                out.push((100.0 * self.trend[i]) as f32);
            }
        }
        out
    }

    fn step(&mut self, actions: &[f32]) -> Result<Transition> {
        let (b, p, n) = (self.batch(), self.prims.len(), self.env.swimmer().shape_len());
        if actions.len() != b {
            return Err(invalid("actions", actions.len(), format!("need one per swimmer ({b})")));
        }
        for (i, &a) in actions.iter().enumerate() {
            // 0, 1, 2 -> adjustment -1 (right), 0, +1 (left), cyclic.
            let adj = (a.round().clamp(0.0, 2.0) as usize + p - 1) % p;
            self.current[i] = (self.current[i] + adj) % p;
        }
        let before: Vec<f64> = (0..b).map(|i| self.reward_measure(i)).collect();
        let log_before: Vec<f64> =
            if self.cfg.trend { (0..b).map(|i| self.log_concentration(i)).collect() } else { Vec::new() };
        let (mut nulls, mut squeezed) = (0usize, 0usize);
        let mut last = Vec::new();
        for _ in 0..self.cfg.interval {
            let mut low = Vec::with_capacity(b * n);
            // Stateless sampling (seed, low-level step, sample): a resumed run, and a chunk of
            // a larger one, samples the same.
            let step_seed = self.sample_seed.map(|s| indexed_seed(s, self.low_steps as usize));
            self.low_steps += 1;
            for i in 0..b {
                let theta = self.env.angles(i);
                let mut rng = step_seed.map(|s| StdRng::seed_from_u64(indexed_seed(s, self.first_index + i)));
                let a = if self.squeezing[i] > 0 {
                    self.squeezing[i] -= 1;
                    squeezed += 1;
                    self.prims.act_confined(self.current[i], &theta, rng.as_mut())?
                } else {
                    self.prims.act(self.current[i], &theta, rng.as_mut())?
                };
                low.extend(a.iter().map(|&x| f64::from(x)));
            }
            let out = self.env.step(&low)?;
            if self.prims.has_confined() {
                // The reflex: a stroke refused at a wall (or a vertex within squeeze_reach of
                // one) switches to the squeezed stroke.
                for (i, info) in out.info.iter().enumerate() {
                    let near = self.cfg.squeeze_reach.is_some_and(|r| self.env.wall_clearance(i) < r);
                    if info.contact || near {
                        self.squeezing[i] = self.cfg.squeeze_hold;
                    }
                }
            }
            for f in &out.failures {
                if !self.tolerate_failures {
                    return Err(Error::SolveFailed(format!("swimmer {} was flagged: {}", f.index, f.reason)));
                }
                self.failed[f.index].get_or_insert_with(|| f.reason.clone());
            }
            nulls += out.info.iter().filter(|x| x.null).count();
            for (count, info) in self.null_steps.iter_mut().zip(&out.info) {
                *count += u64::from(info.null);
            }
            last = out.info;
        }
        let rewards: Vec<f32> =
            (0..b).map(|i| (self.cfg.reward_scale * (self.reward_measure(i) - before[i])) as f32).collect();
        for (i, l0) in log_before.iter().enumerate() {
            // Measured against the interval's own target, before any relocation below.
            self.trend[i] = self.log_concentration(i) - l0;
        }
        for i in 0..b {
            self.since_coarse[i] += 1;
            if self.since_coarse[i] >= self.cfg.reselect_every {
                self.coarse(i);
            }
        }
        let dist: Vec<f64> = last.iter().filter_map(|x| x.distance_to_target).collect();
        let mut stats = vec![
            ("distance_to_target", dist.iter().sum::<f64>() / dist.len().max(1) as f64),
            ("null_fraction", nulls as f64 / (b * self.cfg.interval) as f64),
        ];
        // After the rewards and the distances: both measure the interval's own target.
        let moved = self.relocate_reached()?;
        if self.cfg.relocate.is_some() {
            stats.push(("targets_reached", moved as f64));
        }
        if self.prims.has_confined() {
            stats.push(("squeezed_fraction", squeezed as f64 / (b * self.cfg.interval) as f64));
        }
        Ok(Transition { observations: self.observe(), rewards, truncated: false, stats })
    }

    fn positions(&self) -> Vec<[f64; 2]> {
        (0..self.batch()).map(|i| self.env.centroid(i)).collect()
    }

    fn snapshot(&self) -> Result<StateMap> {
        let mut state = RlEnv::snapshot(&self.env)?;
        let high =
            serde_json::to_value(self.high_state()).map_err(|e| invalid("checkpoint.high", "", e.to_string()))?;
        state.insert("high".into(), high);
        Ok(state)
    }

    fn restore(&mut self, state: &StateMap) -> Result<()> {
        let high = match state.get("high") {
            Some(h) if !h.is_null() => h,
            _ => return Err(invalid("checkpoint.high", "", "the checkpoint and the config disagree on [high]")),
        };
        let high: HighState =
            serde_json::from_value(high.clone()).map_err(|e| invalid("checkpoint.high", "", e.to_string()))?;
        self.restore_parts(&env_snapshot(state)?, &high)
    }

    fn step_duration(&self) -> f64 {
        self.env.rl_step() * self.cfg.interval as f64
    }
}
