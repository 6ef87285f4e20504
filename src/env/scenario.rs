//! Scenario files: one TOML per paper scenario (swimmer, start, sources, flow, sensors,
//! reward), validated with errors that name the key, and built into a [`VecEnv`].

use super::{EnvConfig, SharedField, VecEnv};
use crate::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, CpuBackend, SolveChoice};
use crate::error::{Result, invalid};
use crate::gpu::{GpuBackend, GpuContext, GpuSolve};
use crate::sim::channel::{ChannelField, ChannelSettings};
use crate::sim::config::{PhysicsConfig, SwimmerConfig, one};
use crate::sim::dynamics::{NullRule, TimeConfig};
use crate::sim::stokes::flow::FlowConfig;
use crate::sim::stokes::{DiscretizationConfig, Medium};
use crate::sim::swimmer::{Pose, Swimmer};
use crate::util::seed::indexed_seed;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Random spread of the start, drawn per swimmer from its own seed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartJitter {
    /// The start point moves uniformly within a disc of this radius (units of L).
    #[serde(default)]
    pub position: f64,
    /// The heading moves uniformly within `+- heading` (radians).
    #[serde(default)]
    pub heading: f64,
}

/// The point of the body that a scenario's `start` places.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StartAnchor {
    /// Vertex 0 (the chain's rear tip, the ring's vertex 0), with link 1 along the heading:
    /// the pose itself.
    #[default]
    Vertex,
    /// The centroid of the links of the rest shape, the body turned by the heading.
    Centroid,
}

/// `[shared_fluid]` of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SharedFluidConfig {
    /// Swimmers per fluid (must divide `batch`; default: the whole batch).
    #[serde(default)]
    pub group: Option<usize>,
    /// How the coupled system is solved: `"auto"` (the default), `"direct"` or `"iterative"`.
    #[serde(default)]
    pub solve: crate::sim::stokes::SharedSolve,
}

/// Where the environment's swimmers run.
#[derive(Clone)]
pub enum EnvBackend {
    /// The CPU backend (f64) with this many threads.
    Cpu {
        /// Worker threads.
        threads: usize,
    },
    /// The GPU backend (f32) on this device.
    Gpu(Arc<GpuContext>, GpuSolve),
}

fn one_swimmer() -> usize {
    1
}

/// The farthest a start may lie from the origin in either coordinate (units of L).
pub const MAX_POSITION: f64 = 1e6;

/// A scenario of the paper as a config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, e.g. `static-chain`.
    pub name: String,
    /// The swimmer.
    pub swimmer: SwimmerConfig,
    /// Discretization (paper defaults).
    #[serde(default)]
    pub discretization: DiscretizationConfig,
    /// Time stepping (paper defaults).
    #[serde(default)]
    pub time: TimeConfig,
    /// Null-action rule.
    #[serde(default)]
    pub null_rule: NullRule,
    /// Maximum hinge rate.
    #[serde(default = "one")]
    pub omega_hat: f64,
    /// Viscosity.
    #[serde(default = "one")]
    pub mu: f64,
    /// The fluid: `[medium] kind = "newtonian"` (the default) or `kind = "brinkman"` with
    /// `alpha` (the gel's resistance, 1 / L), free space only (no wall, no channel).
    #[serde(default, skip_serializing_if = "Medium::is_newtonian")]
    pub medium: Medium,
    /// Swimmers in one fluid (`[shared_fluid]`; both backends, no hard contact): consecutive groups of
    /// `group` swimmers (default: the whole batch) each move in one fluid, in each other's flow.
    /// Without it every swimmer has a fluid of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared_fluid: Option<SharedFluidConfig>,
    /// Swimmers run side by side (independent samples).
    #[serde(default = "one_swimmer")]
    pub batch: usize,
    /// Where every swimmer starts (in `start_shape`).
    #[serde(default)]
    pub start: Pose,
    /// The shape every swimmer starts in: its shape variables as the state holds them (chain:
    /// the hinge angles; ring: the turning angles at vertices 1..N-1 and 0, which sum to
    /// `2 pi` and close the polygon), within the bounds, links not crossing. None: the rest
    /// shape (straight chain, regular ring). E.g. a ring flattened to fit a channel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_shape: Option<Vec<f64>>,
    /// What `start` places: vertex 0 (`"vertex"`, the default) or the centroid (`"centroid"`).
    #[serde(default)]
    pub start_at: StartAnchor,
    /// Random spread of the start per swimmer.
    #[serde(default)]
    pub jitter: StartJitter,
    /// A formation: swimmer `i` starts at `start` moved by `formation[i % len]` (its `x`, `y`
    /// added, its `heading` added), before the jitter; e.g. the places of a group that shares a
    /// fluid, repeated for every group. Empty (the default): every swimmer at `start`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub formation: Vec<Pose>,
    /// Seed of the scenario; swimmer `i` draws from [`indexed_seed`]`(seed, first_index + i)`.
    #[serde(default)]
    pub seed: u64,
    /// The sample index of this batch's first swimmer (not in files): a batch of samples
    /// `first_index..first_index + batch` starts each swimmer as the whole run would, so an
    /// evaluation split into chunks equals one run of all its samples.
    #[serde(skip)]
    pub first_index: usize,
    /// Ambient flow.
    #[serde(default)]
    pub flow: Option<FlowConfig>,
    /// A no-slip plane wall below the swimmers (`wall = { y = 0.0 }`, and `steric = {..}` for
    /// contact), on both backends: the regularized image system in the solve.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall: Option<crate::batch::BatchWall>,
    /// The constriction channel (`[channel]`, `[channel.geometry]`, `[channel.grid]`; paper
    /// Fig. 6), on both backends. With it the swimmers swim above the lower wall `y = 0` with
    /// its exact image system and steric contact (`wall` if given, which must then be at
    /// `y = 0` with `steric`; else the wall `y = 0` with the default [`Steric`] law), meet the
    /// plate through the same steric law and, by default, the image system of its tangent plane
    /// (`channel.plate_hydrodynamics`), and sense the
    /// concentration of the sources solved in the channel ([`ChannelField`], once per build)
    /// instead of the free-space one. Every start must lie in the fluid, below the plate.
    ///
    /// [`Steric`]: crate::sim::stokes::wall::Steric
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<ChannelSettings>,
    /// Sensors, reward, sources.
    #[serde(default)]
    pub env: EnvConfig,
    /// When a chemotaxis run counts as a success.
    #[serde(default)]
    pub success: SuccessRule,
}

/// Success of a chemotaxis run: the centroid comes within `radius` of the target (the first
/// source) before `time_limit`, without first coming within `radius` of another source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessRule {
    /// Capture radius (length units of the scenario).
    pub radius: f64,
    /// Time limit (units of `1 / Omega_hat`).
    pub time_limit: f64,
}

impl Default for SuccessRule {
    fn default() -> Self {
        Self { radius: 0.25, time_limit: 1000.0 }
    }
}

impl Scenario {
    /// Parses and validates a scenario file's text.
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        let s: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        s.validate().map_err(|e| e.to_string())?;
        Ok(s)
    }

    /// Reads and validates a scenario file; returns its text too (a sweep edits the text).
    pub fn read(path: &std::path::Path) -> Result<(String, Self)> {
        crate::util::fs::read_config(path, Self::from_toml)
    }

    /// The physics this file states.
    pub fn physics(&self) -> PhysicsConfig {
        PhysicsConfig {
            swimmer: self.swimmer,
            discretization: self.discretization,
            time: self.time,
            null_rule: self.null_rule,
            omega_hat: self.omega_hat,
            mu: self.mu,
            medium: self.medium,
        }
    }

    /// Checks the values serde cannot.
    pub fn validate(&self) -> Result<()> {
        self.physics().validate()?;
        // Before the channel's check of the start, which places the start shape.
        if let Some(shape) = &self.start_shape {
            let sw = self.swimmer.build()?;
            let bounds = self.batch_config()?.bounds()?;
            sw.validate_shape(shape, &bounds)
                .map_err(|e| invalid("start_shape", format!("{shape:?}"), e.to_string()))?;
            if let Some(d) = self.null_rule.min_vertex_distance
                && sw.min_vertex_distance(shape) < d * sw.length()
            {
                return Err(invalid(
                    "start_shape",
                    format!("{shape:?}"),
                    format!("two vertices are closer than null_rule.min_vertex_distance = {d}"),
                ));
            }
        }
        if let Some(w) = &self.wall {
            w.validate()?;
        }
        if let Some(sf) = &self.shared_fluid {
            if self.null_rule.hard_contact().is_some() {
                return Err(invalid(
                    "null_rule.at_contact",
                    format!("{:?}", self.null_rule.at_contact).to_lowercase(),
                    "swimmers in one fluid meet walls by refused strokes (\"refuse\"), not by hard contact",
                ));
            }
            let group = sf.group.unwrap_or(self.batch);
            if group == 0 || !self.batch.is_multiple_of(group) {
                return Err(invalid("shared_fluid.group", group, format!("must divide batch = {}", self.batch)));
            }
        }
        if !self.medium.is_newtonian() && (self.wall.is_some() || self.channel.is_some()) {
            return Err(invalid(
                "medium",
                self.medium.describe(),
                "a wall or a [channel] has the image system of Stokes flow only: a Brinkman medium needs free space",
            ));
        }
        if let Some(ch) = &self.channel {
            ch.validate()?;
            if !ch.geometry.floor {
                return Err(invalid(
                    "channel.geometry.floor",
                    false,
                    "a swimmer scenario needs the channel's floor (the wall y = 0)",
                ));
            }
            if let Some(w) = &self.wall {
                if w.wall.y != 0.0 {
                    return Err(invalid("wall.wall.y", w.wall.y, "must be 0 with a [channel] (its floor is y = 0)"));
                }
                if w.steric.is_none() {
                    return Err(invalid(
                        "wall.steric",
                        "none",
                        "a [channel] needs steric contact (the plate acts through it and the field only)",
                    ));
                }
            }
            self.check_in_channel(self.anchored(&self.swimmer.build()?, self.start), "start")?;
        }
        if !(1..=1 << 20).contains(&self.batch) {
            return Err(invalid("batch", self.batch, "must lie in 1..=1048576"));
        }
        crate::error::check_finite("start", &[self.start.x, self.start.y, self.start.heading])?;
        for p in &self.formation {
            crate::error::check_finite("formation", &[p.x, p.y, p.heading])?;
        }
        // Far out the solve loses its precision: positions of 1e300 make the Stokeslet matrix
        // singular (every point rounds to the same place).
        let far = |p: &Pose| p.x.abs().max(p.y.abs()) > MAX_POSITION;
        if far(&self.start) || self.formation.iter().any(far) {
            let (key, p) = match self.formation.iter().find(|p| far(p)) {
                Some(p) => ("formation", p),
                None => ("start", &self.start),
            };
            return Err(invalid(
                key,
                format!("({}, {})", p.x, p.y),
                format!("must lie within {MAX_POSITION} L of the origin"),
            ));
        }
        if !(self.jitter.position.is_finite() && (0.0..=1e4).contains(&self.jitter.position)) {
            return Err(invalid("jitter.position", self.jitter.position, "must lie in [0, 1e4] (units of L)"));
        }
        if !(self.jitter.heading.is_finite() && (0.0..=std::f64::consts::PI).contains(&self.jitter.heading)) {
            return Err(invalid("jitter.heading", self.jitter.heading, "must lie in [0, pi]"));
        }
        if let Some(FlowConfig::Vortices { speed, cell }) = self.flow
            && !(speed.is_finite() && cell.is_finite() && cell > 0.0)
        {
            return Err(invalid("flow.cell", cell, "needs a finite speed and a positive cell size"));
        }
        if let Some(f) = &self.env.field {
            f.validate()?;
        }
        for (key, stated, used) in
            [("env.mu", self.env.stated_mu, self.mu), ("env.omega_hat", self.env.stated_omega_hat, self.omega_hat)]
        {
            if let Some(v) = stated
                && v != used
            {
                let top = &key[4..];
                return Err(invalid(
                    key,
                    v,
                    format!(
                        "differs from the scenario's `{top}` = {used}, which scales the reward; set `{top}` at the top level and remove `{key}`"
                    ),
                ));
            }
        }
        if !(self.success.radius.is_finite() && self.success.radius > 0.0) {
            return Err(invalid("success.radius", self.success.radius, "must be positive"));
        }
        if !(self.success.time_limit.is_finite() && self.success.time_limit > 0.0) {
            return Err(invalid("success.time_limit", self.success.time_limit, "must be positive"));
        }
        Ok(())
    }

    /// The lower wall the swimmers swim above: `wall`, or with a `[channel]` and no `wall` the
    /// channel's floor `y = 0` with the default steric law.
    pub fn effective_wall(&self) -> Option<BatchWall> {
        match (&self.wall, &self.channel) {
            (Some(w), _) => Some(*w),
            (None, Some(_)) => Some(BatchWall {
                wall: crate::sim::stokes::wall::PlaneWall { y: 0.0 },
                steric: Some(crate::sim::stokes::wall::Steric::default()),
            }),
            (None, None) => None,
        }
    }

    /// The channel's plate as the swimmers' steric obstacle, with the lower wall's contact law.
    pub fn obstacle(&self) -> Option<BatchObstacle> {
        let channel = self.channel.as_ref()?;
        let plate = channel.geometry.obstacle()?;
        let steric = self.effective_wall().and_then(|w| w.steric).unwrap_or_default();
        Some(BatchObstacle { plate, steric, hydrodynamics: channel.plate_hydrodynamics })
    }

    /// Refuses a pose (`what`: which one) of the rest shape with a vertex outside the channel's
    /// fluid: on or below the floor, or on or inside the plate.
    fn check_in_channel(&self, pose: Pose, what: &str) -> Result<()> {
        let Some(ch) = &self.channel else { return Ok(()) };
        let sw = self.swimmer.build()?;
        let plate = ch.geometry.obstacle();
        for (k, v) in sw.vertices(pose, &self.start_theta(&sw)).iter().enumerate() {
            let below = v[1].is_nan() || v[1] <= 0.0;
            let inside = plate.is_some_and(|p| p.contains(*v));
            if below || inside {
                let place = if below {
                    "on or below the floor y = 0"
                } else {
                    "inside the channel's plate (see `channel.geometry`)"
                };
                return Err(invalid(
                    what,
                    format!("({}, {}, {})", pose.x, pose.y, pose.heading),
                    format!(
                        "scenario {}: vertex {k} of the rest shape at ({:.3}, {:.3}) is {place}; start the swimmer in the fluid",
                        self.name, v[0], v[1]
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The batch settings (direct solves).
    pub fn batch_config(&self) -> Result<BatchConfig> {
        let mut cfg = BatchConfig::from_physics(&self.physics(), SolveChoice::Direct)?;
        cfg.shared_fluid = self.shared_fluid.map(|s| s.group.unwrap_or(self.batch));
        cfg.shared_solve = self.shared_fluid.map(|s| s.solve).unwrap_or_default();
        Ok(cfg)
    }

    /// The start pose of swimmer `index` (vertex 0 and the heading): `start` plus its jitter,
    /// for the anchor `start_at`.
    pub fn start_pose(&self, index: usize) -> Result<Pose> {
        Ok(self.start_pose_of(&self.swimmer.build()?, index))
    }

    /// [`Self::start_pose`] for the built swimmer `sw` (built once for a whole batch).
    fn start_pose_of(&self, sw: &Swimmer, index: usize) -> Pose {
        let index = self.first_index + index;
        let mut rng = StdRng::seed_from_u64(indexed_seed(self.seed, index));
        let r = self.jitter.position * rng.random::<f64>().sqrt();
        let a = std::f64::consts::TAU * rng.random::<f64>();
        let h = self.jitter.heading * (2.0 * rng.random::<f64>() - 1.0);
        let place =
            if self.formation.is_empty() { Pose::default() } else { self.formation[index % self.formation.len()] };
        self.anchored(
            sw,
            Pose {
                x: self.start.x + place.x + r * a.cos(),
                y: self.start.y + place.y + r * a.sin(),
                heading: self.start.heading + place.heading + h,
            },
        )
    }

    /// The shape every swimmer starts in: `start_shape`, or the rest shape.
    pub fn start_theta(&self, sw: &Swimmer) -> Vec<f64> {
        self.start_shape.clone().unwrap_or_else(|| sw.rest_shape())
    }

    /// The pose (vertex 0) that puts the anchor `start_at` of `sw`'s start shape at `at`.
    fn anchored(&self, sw: &Swimmer, at: Pose) -> Pose {
        match self.start_at {
            StartAnchor::Vertex => at,
            StartAnchor::Centroid => {
                let c = sw.centroid(Pose { x: 0.0, y: 0.0, heading: at.heading }, &self.start_theta(sw));
                Pose { x: at.x - c[0], y: at.y - c[1], heading: at.heading }
            }
        }
    }

    /// Every swimmer at its start pose in the rest shape, with the scenario's flow.
    pub fn initial_state(&self) -> Result<BatchState> {
        let sw = self.swimmer.build()?;
        let mut s = BatchState::rest(&sw, self.batch);
        let shape = self.start_theta(&sw);
        s.theta = (0..self.batch).flat_map(|_| shape.iter().copied()).collect();
        for i in 0..self.batch {
            let p = self.start_pose_of(&sw, i);
            s.pose[3 * i..3 * i + 3].copy_from_slice(&[p.x, p.y, p.heading]);
        }
        s.flow = vec![self.flow; self.batch];
        Ok(s)
    }

    /// The environment on the CPU backend with `threads` threads.
    pub fn build_cpu(&self, threads: usize) -> Result<VecEnv> {
        self.build(&EnvBackend::Cpu { threads })
    }

    /// The environment on `backend`.
    pub fn build(&self, backend: &EnvBackend) -> Result<VecEnv> {
        Ok(Self::build_mixed(std::slice::from_ref(self), backend)?.0)
    }

    /// One environment over the swimmers of several scenarios side by side (each keeps its
    /// start, jitter, seed, flow and field); they must share the swimmer, discretization, time
    /// stepping, null rule, scales, sensors and reward. Returns the scenario index of each
    /// swimmer.
    pub fn build_mixed(scenarios: &[Scenario], backend: &EnvBackend) -> Result<(VecEnv, Vec<usize>)> {
        let Some(first) = scenarios.first() else {
            return Err(invalid("scenarios", 0, "name at least one scenario"));
        };
        if scenarios.len() > 1
            && let Some(s) = scenarios.iter().find(|s| s.shared_fluid.is_some())
        {
            return Err(invalid("shared_fluid", &s.name, "a mixed batch (alongside scenarios) cannot share a fluid"));
        }
        for s in scenarios {
            s.validate()?;
            if std::ptr::eq(s, first) {
                // Not against itself: a NaN setting differs from itself and would be blamed
                // on the mix instead of named where it is checked.
                continue;
            }
            let differs = [
                ("swimmer", s.swimmer != first.swimmer),
                ("discretization", s.discretization != first.discretization),
                ("time", s.time != first.time),
                ("null_rule", s.null_rule != first.null_rule),
                ("omega_hat", s.omega_hat != first.omega_hat),
                ("mu", s.mu != first.mu),
                ("medium", s.medium != first.medium),
                ("env.sensors", s.env.sensors != first.env.sensors),
                ("env.reward", s.env.reward != first.env.reward),
                ("env.segment", s.env.segment != first.env.segment),
                ("wall", s.wall != first.wall),
                ("channel", s.channel != first.channel),
            ];
            if let Some((key, _)) = differs.iter().find(|(_, d)| *d) {
                return Err(invalid(
                    key,
                    &s.name,
                    format!("differs from scenario {}: a mixed batch shares it", first.name),
                ));
            }
        }
        let cfg = first.batch_config()?;
        let mut solved: Vec<(crate::sim::field::PointSources, SharedField)> = Vec::new();
        let mut state = BatchState::empty();
        let (mut fields, mut owner) = (Vec::new(), Vec::new());
        for (k, s) in scenarios.iter().enumerate() {
            let part = s.initial_state()?;
            for i in 0..s.batch {
                let p = &part.pose[3 * i..3 * i + 3];
                s.check_in_channel(Pose { x: p[0], y: p[1], heading: p[2] }, &format!("start of swimmer {i}"))?;
            }
            state.append(part);
            let field: Option<SharedField> = match (&s.channel, &s.env.field) {
                (Some(ch), Some(src)) => match solved.iter().find(|(p, _)| p == src) {
                    Some((_, f)) => Some(f.clone()),
                    None => {
                        let f = Arc::new(ChannelField::solve(ch, src)?) as SharedField;
                        solved.push((src.clone(), f.clone()));
                        Some(f)
                    }
                },
                _ => s.env.field.clone().map(|f| Arc::new(f) as SharedField),
            };
            fields.extend(std::iter::repeat_n(field, s.batch));
            owner.extend(std::iter::repeat_n(k, s.batch));
        }
        let boxed: Box<dyn Backend> = match backend {
            EnvBackend::Cpu { threads } => Box::new(CpuBackend::new(cfg, *threads, &state)?),
            EnvBackend::Gpu(ctx, solve) => Box::new(GpuBackend::new(ctx.clone(), cfg, *solve, &state)?),
        };
        let mut boxed = boxed;
        boxed.set_wall(first.effective_wall())?;
        boxed.set_obstacle(first.obstacle())?;
        let env = EnvConfig {
            mu: first.mu,
            omega_hat: first.omega_hat,
            bounds: Some(cfg.bounds()?),
            stated_mu: None,
            stated_omega_hat: None,
            ..first.env.clone()
        };
        let mut venv = VecEnv::new(boxed, cfg.swimmer, first.time.rl_step, env)?;
        venv.set_fields(fields)?;
        Ok((venv, owner))
    }
}
