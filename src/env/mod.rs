//! Vectorized never-reset environments over a batch backend: sensors, the pressure reward of
//! the primitive skills, chemical fields, per-swimmer info. The task is continuing: swimmers are
//! never put back; a segment boundary (truncation) is only marked for bootstrapping.

pub mod scenario;

pub use scenario::{EnvBackend, Scenario, StartAnchor, StartJitter};

use crate::batch::{Backend, BatchState};
use crate::error::{Result, check_len, invalid};
use crate::sim::config::one;
use crate::sim::field::{ChemicalField, PointSources};
use crate::sim::swimmer::{JointBounds, Pose, Swimmer, Topology};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The field one swimmer senses (shared between swimmers of one scenario).
pub type SharedField = Arc<dyn ChemicalField>;

/// What a swimmer senses; observations concatenate the named sensors in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sensor {
    /// The joint angles (offsets from the rest shape).
    Angles,
    /// Pressure (mean over the last step): chain tips (rear, front), ring vertices.
    Pressure,
    /// Concentration at the hinges (chain) or vertices (ring).
    Concentration,
}

/// How the ring's front and rear halves are chosen for its pressure reward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RingHalves {
    /// The paper: N/2 vertices each (front k..k+N/2-1, rear the rest).
    #[default]
    Paper,
    /// The authors' code: two halves of N/2 - 1 vertices leaving out the two side vertices
    /// k and k + N/2 (for N = 20, two 9-vertex halves).
    Code,
}

/// The pressure reward `r1 = lambda (p_front - p_rear) / (mu Omega_hat)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// `lambda` (authors' code: 10).
    #[serde(default = "ten")]
    pub lambda: f64,
    /// Chain: reward swimming towards the rear tip instead of the front tip.
    #[serde(default)]
    pub backward: bool,
    /// Ring: the polarity `k`, the first vertex of the front half.
    #[serde(default)]
    pub polarity: usize,
    /// Ring: which halves.
    #[serde(default)]
    pub halves: RingHalves,
    /// Reward of a null step; default -1 (chain) or 0 (ring), as in the authors' code.
    #[serde(default)]
    pub null_reward: Option<f64>,
    /// A null step refused at the angle bounds also pays `null_overshoot` times how far the
    /// action would have carried the angles past them: `sum_i excess_i / (upper - lower)`
    /// with the angles moved on linearly over the step at the admissible rates of its start.
    /// The authors' flat null reward is the same for every refused action, so a swimmer held
    /// at its bounds (a null step leaves the state and so the policy's mean action unchanged)
    /// gets no gradient out; this one points back inside. None: the flat reward alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub null_overshoot: Option<f64>,
    /// A step taken (not null) pays `bound_push` times the same excess. Under the `stop` rule
    /// a policy whose mean action pushes past the bounds is held there without a null step
    /// (no null reward tells it): this points it back inside. None: nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound_push: Option<f64>,
    /// A step taken (not null) pays `turn` times how fast the body's axis (rear to front, as
    /// [`RewardMeasure::Progress`] takes it) turned over the step, `|d phi| / (Omega_hat tau)`:
    /// neither reward measure minds a skill that swims in circles (a lopsided body does), and
    /// a primitive should swim straight. It prices the axis's wobble within a stroke too.
    /// None: nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turn: Option<f64>,
    /// What a (not null) step is rewarded for: the tip pressure difference (the paper's) or
    /// the progress along the body's axis.
    #[serde(default, skip_serializing_if = "is_pressure")]
    pub measure: RewardMeasure,
}

/// What the skill reward measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardMeasure {
    /// `lambda (p_front - p_rear) / (mu Omega_hat)`, the paper's.
    #[default]
    Pressure,
    /// `lambda v . e / (Omega_hat L)`: the centroid's velocity over the step along the body's
    /// axis at its start, `e` the unit vector from rear to front with the same weights as the
    /// pressures' (chain: rear tip to front tip; ring: rear half's vertex mean to the front
    /// half's). Between walls a step's tip pressures are dominated by the walls' lubrication
    /// pressure, not by the stroke's thrust, so a confined skill is rewarded for its progress.
    Progress,
}

fn is_pressure(m: &RewardMeasure) -> bool {
    *m == RewardMeasure::Pressure
}

fn ten() -> f64 {
    10.0
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            lambda: 10.0,
            backward: false,
            polarity: 0,
            halves: RingHalves::Paper,
            null_reward: None,
            null_overshoot: None,
            bound_push: None,
            turn: None,
            measure: RewardMeasure::Pressure,
        }
    }
}

/// Environment settings beyond the batch backend's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Observation sensors in order (default: angles).
    #[serde(default = "angles")]
    pub sensors: Vec<Sensor>,
    /// The reward.
    #[serde(default)]
    pub reward: RewardConfig,
    /// Chemical sources (for the concentration sensor and the distance to the target, which is
    /// the first source).
    #[serde(default)]
    pub field: Option<PointSources>,
    /// Mark a segment boundary every this many steps (none when absent).
    #[serde(default)]
    pub segment: Option<usize>,
    /// Viscosity that scales the reward: the scenario's `mu`, set when the scenario builds the
    /// environment (not a key of `[env]`).
    #[serde(skip, default = "one")]
    pub mu: f64,
    /// Maximum hinge rate that scales the reward: the scenario's `omega_hat`, set likewise.
    #[serde(skip, default = "one")]
    pub omega_hat: f64,
    /// The joint bounds, for `reward.null_overshoot`: the scenario's, set likewise.
    #[serde(skip)]
    pub bounds: Option<JointBounds>,
    /// `env.mu` as a file states it: files written before the scales moved to the scenario's
    /// top level carry it; a scenario accepts it only when it agrees with its `mu`.
    #[serde(default, rename = "mu", skip_serializing)]
    pub stated_mu: Option<f64>,
    /// `env.omega_hat` as a file states it (see `stated_mu`).
    #[serde(default, rename = "omega_hat", skip_serializing)]
    pub stated_omega_hat: Option<f64>,
}

fn angles() -> Vec<Sensor> {
    vec![Sensor::Angles]
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            sensors: angles(),
            reward: RewardConfig::default(),
            field: None,
            segment: None,
            mu: 1.0,
            omega_hat: 1.0,
            bounds: None,
            stated_mu: None,
            stated_omega_hat: None,
        }
    }
}

/// What the environment reports per swimmer each step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SwimmerInfo {
    /// Centroid of the links.
    pub centroid: [f64; 2],
    /// Centroid displacement over the step divided by its duration.
    pub centroid_velocity: [f64; 2],
    /// Direction of link 1.
    pub heading: f64,
    /// Change of heading over the step divided by its duration.
    pub rotation_rate: f64,
    /// `p_front - p_rear` of the reward.
    pub pressure_difference: f64,
    /// Distance from the centroid to the target (the first source), if any.
    pub distance_to_target: Option<f64>,
    /// The action was null.
    pub null: bool,
    /// The action was refused at a wall or the obstacle (implies `null`).
    pub contact: bool,
    /// The swimmer failed (now or before) and is frozen.
    pub frozen: bool,
}

/// One step of the vectorized environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvStep {
    /// Observations `[B x obs_dim]` after the step (zeros for frozen swimmers).
    pub observations: Vec<f32>,
    /// Rewards `[B]` (0 for frozen swimmers).
    pub rewards: Vec<f32>,
    /// Segment boundary (truncation, never termination).
    pub truncated: bool,
    /// Per-swimmer info.
    pub info: Vec<SwimmerInfo>,
    /// Swimmers frozen so far.
    pub frozen_count: usize,
    /// The swimmers the backend flagged in this step (now frozen).
    pub failures: Vec<crate::batch::Failure>,
}

/// Everything that a resumed run needs to continue the environment exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSnapshot {
    /// The swimmers.
    pub state: BatchState,
    /// Mean vertex pressures of the last step (the pressure sensor reads them).
    pub pressure: Vec<f64>,
    /// Frozen swimmers.
    pub frozen: Vec<bool>,
    /// Steps taken.
    pub steps: u64,
}

/// B never-reset swimmers behind a batch backend.
pub struct VecEnv {
    backend: Box<dyn Backend>,
    swimmer: Swimmer,
    cfg: EnvConfig,
    rl_step: f64,
    state: BatchState,
    pressure: Vec<f64>,
    frozen: Vec<bool>,
    /// The chemical field of each swimmer (`None`: it senses nothing).
    fields: Vec<Option<SharedField>>,
    steps: u64,
}

impl VecEnv {
    /// An environment over `backend` (which already holds the initial state).
    pub fn new(backend: Box<dyn Backend>, swimmer: Swimmer, rl_step: f64, cfg: EnvConfig) -> Result<Self> {
        if cfg.sensors.is_empty() {
            return Err(invalid("sensors", "[]", "name at least one sensor"));
        }
        if cfg.sensors.contains(&Sensor::Concentration) && cfg.field.is_none() {
            return Err(invalid("sensors", "concentration", "needs a [field] with sources"));
        }
        if let Some(f) = &cfg.field {
            f.validate()?;
        }
        if cfg.segment == Some(0) {
            return Err(invalid("segment", 0, "must be at least 1"));
        }
        if swimmer.topology() == Topology::Ring && cfg.reward.polarity >= swimmer.hinges() {
            return Err(invalid(
                "reward.polarity",
                cfg.reward.polarity,
                format!("must be below N = {}", swimmer.hinges()),
            ));
        }
        if let Some(k) = cfg.reward.turn
            && !(k.is_finite() && k >= 0.0)
        {
            return Err(invalid("reward.turn", k, "must be finite and not negative"));
        }
        for (key, k) in
            [("reward.null_overshoot", cfg.reward.null_overshoot), ("reward.bound_push", cfg.reward.bound_push)]
        {
            let Some(k) = k else { continue };
            if !(k.is_finite() && k >= 0.0) {
                return Err(invalid(key, k, "must be finite and not negative"));
            }
            if cfg.bounds.is_none() {
                return Err(invalid(key, k, "needs the joint bounds (build the environment from a scenario)"));
            }
        }
        if !(cfg.reward.lambda.is_finite() && cfg.mu > 0.0 && cfg.omega_hat > 0.0) {
            return Err(invalid(
                "reward",
                cfg.reward.lambda,
                "lambda, mu and omega_hat must be finite, mu and omega_hat positive",
            ));
        }
        let state = backend.state()?;
        let b = state.len();
        let shared: Option<SharedField> = cfg.field.clone().map(|f| Arc::new(f) as SharedField);
        Ok(Self {
            backend,
            swimmer,
            cfg,
            rl_step,
            pressure: vec![0.0; b * swimmer.vertices_count()],
            frozen: vec![false; b],
            fields: vec![shared; b],
            state,
            steps: 0,
        })
    }

    /// Gives every swimmer its own field (mixed scenarios, or a field computed on a grid),
    /// replacing the config's `[field]`.
    pub fn set_fields(&mut self, fields: Vec<Option<SharedField>>) -> Result<()> {
        if fields.len() != self.len() {
            return Err(invalid("fields", fields.len(), format!("need one per swimmer ({})", self.len())));
        }
        if self.cfg.sensors.contains(&Sensor::Concentration)
            && let Some(i) = fields.iter().position(Option::is_none)
        {
            return Err(invalid("fields", format!("swimmer {i}: none"), "the concentration sensor needs a field"));
        }
        self.fields = fields;
        Ok(())
    }

    /// Gives swimmer `i` its own field (e.g. a target moved on once reached).
    pub fn set_field(&mut self, i: usize, field: SharedField) -> Result<()> {
        let b = self.len();
        let slot = self.fields.get_mut(i).ok_or_else(|| invalid("swimmer", i, format!("the batch has {b}")))?;
        *slot = Some(field);
        Ok(())
    }

    /// Where swimmer `i`'s field puts its target now, if it names one.
    pub fn target(&self, i: usize) -> Option<[f64; 2]> {
        self.fields.get(i)?.as_ref()?.target(self.state.time)
    }

    /// The state to save in a checkpoint.
    pub fn snapshot(&self) -> EnvSnapshot {
        EnvSnapshot {
            state: self.state.clone(),
            pressure: self.pressure.clone(),
            frozen: self.frozen.clone(),
            steps: self.steps,
        }
    }

    /// Continues from a saved state (same batch size and swimmer).
    pub fn restore(&mut self, snap: &EnvSnapshot) -> Result<()> {
        let b = self.len();
        if snap.frozen.len() != b || snap.pressure.len() != b * self.swimmer.vertices_count() {
            return Err(invalid(
                "checkpoint.env",
                format!("{} swimmers", snap.frozen.len()),
                format!("the environment has {b} swimmers of {} vertices", self.swimmer.vertices_count()),
            ));
        }
        let v = self.swimmer.vertices_count();
        if let Some(k) = snap.pressure.iter().position(|p| !p.is_finite()) {
            return Err(invalid(&format!("swimmer {}", k / v), "pressure", "is not a finite number"));
        }
        self.backend.load(&snap.state)?;
        self.state = snap.state.clone();
        self.pressure = snap.pressure.clone();
        self.frozen = snap.frozen.clone();
        self.steps = snap.steps;
        Ok(())
    }

    /// The joint angles of swimmer `i` as offsets from the rest shape (the angles sensor, and
    /// what the primitives observe).
    pub fn angles(&self, i: usize) -> Vec<f32> {
        let (n, angles, rest) = (self.swimmer.shape_len(), self.swimmer.hinges(), self.swimmer.rest_angle());
        // The angles from their rest, the strains (rest 0) as they are; per step, no allocation
        // beyond the observation.
        self.state.theta[i * n..(i + 1) * n]
            .iter()
            .enumerate()
            .map(|(j, t)| if j < angles { (t - rest) as f32 } else { *t as f32 })
            .collect()
    }

    /// Centroid of swimmer `i`.
    pub fn centroid(&self, i: usize) -> [f64; 2] {
        let n = self.swimmer.shape_len();
        self.swimmer.centroid(self.pose(i), &self.state.theta[i * n..(i + 1) * n])
    }

    /// The smallest distance of swimmer `i`'s vertices from the wall and the plate (infinite
    /// without either; negative inside the plate).
    pub fn wall_clearance(&self, i: usize) -> f64 {
        let (wall, obstacle) = (self.backend.wall(), self.backend.obstacle());
        if wall.is_none() && obstacle.is_none() {
            return f64::INFINITY;
        }
        let n = self.swimmer.shape_len();
        let vertices = self.swimmer.vertices(self.pose(i), &self.state.theta[i * n..(i + 1) * n]);
        vertices.iter().fold(f64::INFINITY, |d, &p| {
            let to_wall = wall.map_or(f64::INFINITY, |w| w.wall.distance(p));
            let d = d.min(to_wall);
            // The bounding box first: the nearest point's search only where it can matter.
            match obstacle {
                Some(o) if o.plate.box_distance(p) < d => d.min(o.plate.distance(p).0),
                _ => d,
            }
        })
    }

    /// Duration of one step.
    pub fn rl_step(&self) -> f64 {
        self.rl_step
    }

    /// The environment's time (units of `1 / Omega_hat`).
    pub fn time(&self) -> f64 {
        self.state.time
    }

    /// The batch state after the last step.
    pub fn state(&self) -> &BatchState {
        &self.state
    }

    /// The swimmer geometry.
    pub fn swimmer(&self) -> &Swimmer {
        &self.swimmer
    }

    /// The environment settings.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Which swimmers are frozen (failed).
    pub fn frozen(&self) -> &[bool] {
        &self.frozen
    }

    /// The backend's one-line description.
    pub fn describe(&self) -> String {
        self.backend.describe()
    }

    /// Swimmers in the batch.
    pub fn len(&self) -> usize {
        self.frozen.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.frozen.is_empty()
    }

    /// Length of one observation.
    pub fn observation_len(&self) -> usize {
        let n = self.swimmer.shape_len();
        self.cfg
            .sensors
            .iter()
            .map(|s| match (s, self.swimmer.topology()) {
                (Sensor::Angles, _) => n,
                (Sensor::Concentration, _) => self.swimmer.sensor_vertices().len(),
                (Sensor::Pressure, Topology::Chain) => 2,
                (Sensor::Pressure, Topology::Ring) => self.swimmer.vertices_count(),
                (Sensor::Pressure, Topology::Star) => self.swimmer.arms(),
            })
            .sum()
    }

    /// The current observations `[B x obs_dim]`.
    pub fn observations(&self) -> Vec<f32> {
        let v = self.swimmer.vertices_count();
        let mut out = Vec::with_capacity(self.len() * self.observation_len());
        for i in 0..self.len() {
            let p = &self.pressure[i * v..(i + 1) * v];
            let start = out.len();
            for s in &self.cfg.sensors {
                match (s, self.swimmer.topology()) {
                    (Sensor::Angles, _) => out.extend(self.angles(i)),
                    (Sensor::Pressure, Topology::Chain) => out.extend([p[0] as f32, p[v - 1] as f32]),
                    (Sensor::Pressure, Topology::Ring) => out.extend(p.iter().map(|&x| x as f32)),
                    (Sensor::Pressure, Topology::Star) => out.extend(self.swimmer.tips().iter().map(|&t| p[t] as f32)),
                    (Sensor::Concentration, _) => out.extend(self.hinge_concentrations(i).iter().map(|&c| c as f32)),
                }
            }
            if self.frozen[i] {
                out[start..].iter_mut().for_each(|x| *x = 0.0);
            }
        }
        out
    }

    fn pose(&self, i: usize) -> Pose {
        let p = &self.state.pose[3 * i..3 * i + 3];
        Pose { x: p[0], y: p[1], heading: p[2] }
    }

    /// The sensor points of swimmer `i`: hinges (chain: vertices 1..=N) or vertices (ring,
    /// star).
    pub fn hinge_points(&self, i: usize) -> Vec<[f64; 2]> {
        let n = self.swimmer.shape_len();
        let verts = self.swimmer.vertices(self.pose(i), &self.state.theta[i * n..(i + 1) * n]);
        self.swimmer.sensor_vertices().map(|v| verts[v]).collect()
    }

    /// Concentrations at the sensor points of swimmer `i` (zeros without a field).
    pub fn hinge_concentrations(&self, i: usize) -> Vec<f64> {
        let Some(field) = &self.fields[i] else { return vec![0.0; self.swimmer.sensor_vertices().len()] };
        self.hinge_points(i).iter().map(|&x| field.concentration(x, self.state.time)).collect()
    }

    /// Concentration gradients at the sensor points of swimmer `i` (zeros without a field).
    pub fn hinge_gradients(&self, i: usize) -> Vec<[f64; 2]> {
        let Some(field) = &self.fields[i] else { return vec![[0.0; 2]; self.swimmer.sensor_vertices().len()] };
        self.hinge_points(i).iter().map(|&x| field.gradient(x, self.state.time)).collect()
    }

    /// Concentrations at the two chain tips (rear, front), at the ring's vertices or at the
    /// star's arm tips.
    pub fn tip_concentrations(&self, i: usize) -> Vec<f64> {
        let Some(field) = &self.fields[i] else { return vec![0.0; 2] };
        let n = self.swimmer.shape_len();
        let verts = self.swimmer.vertices(self.pose(i), &self.state.theta[i * n..(i + 1) * n]);
        let pts = match self.swimmer.topology() {
            Topology::Chain => vec![verts[0], verts[verts.len() - 1]],
            Topology::Ring => verts,
            Topology::Star => self.swimmer.tips().iter().map(|&t| verts[t]).collect(),
        };
        pts.iter().map(|&x| field.concentration(x, self.state.time)).collect()
    }

    /// `p_front - p_rear` of the reward from the vertex pressures of one swimmer.
    pub fn pressure_difference(&self, p: &[f64]) -> f64 {
        let r = &self.cfg.reward;
        match self.swimmer.topology() {
            Topology::Chain => {
                let (rear, front) = (p[0], p[p.len() - 1]);
                if r.backward { rear - front } else { front - rear }
            }
            // A star swims towards arm 0's tip: the front is that tip, the rear the mean of
            // the other tips.
            Topology::Star => {
                let tips = self.swimmer.tips();
                let front = p[tips[0]];
                let rear = tips[1..].iter().map(|&t| p[t]).sum::<f64>() / (tips.len() - 1).max(1) as f64;
                if r.backward { rear - front } else { front - rear }
            }
            Topology::Ring => {
                let n = p.len();
                let half = n / 2;
                let at = |j: usize| p[(r.polarity + j) % n];
                let mean = |idx: &mut dyn Iterator<Item = usize>| {
                    let v: Vec<f64> = idx.map(at).collect();
                    v.iter().sum::<f64>() / v.len() as f64
                };
                match r.halves {
                    RingHalves::Paper => mean(&mut (0..half)) - mean(&mut (half..n)),
                    RingHalves::Code => mean(&mut (1..half)) - mean(&mut (half + 1..n)),
                }
            }
        }
    }

    /// Swimmer `i`'s axis: the unit vector from its rear to its front as the reward weighs
    /// them ([`Self::pressure_difference`] of the vertices' coordinates); zero if they meet.
    pub fn axis(&self, i: usize) -> [f64; 2] {
        let n = self.swimmer.shape_len();
        let verts = self.swimmer.vertices(self.pose(i), &self.state.theta[i * n..(i + 1) * n]);
        let v = self.swimmer.vertices_count();
        let xs: Vec<f64> = verts[..v].iter().map(|p| p[0]).collect();
        let ys: Vec<f64> = verts[..v].iter().map(|p| p[1]).collect();
        let (dx, dy) = (self.pressure_difference(&xs), self.pressure_difference(&ys));
        let len = dx.hypot(dy);
        if len > 0.0 { [dx / len, dy / len] } else { [0.0, 0.0] }
    }

    /// `k` times the bound excess of an action from `theta` (0 without bounds).
    fn overshoot(&self, k: f64, theta: &[f64], action: &[f64]) -> f64 {
        let Some(b) = self.cfg.bounds else { return 0.0 };
        let w = self.cfg.omega_hat;
        let scaled = self.swimmer.scale_action(action, w);
        let mut rates = vec![0.0; theta.len()];
        self.swimmer.admissible_rates(theta, &scaled, w, &mut rates);
        // The angles' and the strains' excess over their bounds, each in units of its bound's
        // width.
        let n = self.swimmer.hinges();
        let excess = |range: std::ops::Range<usize>| -> f64 {
            range
                .map(|i| {
                    let end = theta[i] + rates[i] * self.rl_step;
                    let (lower, upper) = b.range_at(i);
                    (end - upper).max(0.0) + (lower - end).max(0.0)
                })
                .sum()
        };
        let strains = match b.strain {
            Some(s) => excess(n..theta.len()) / (2.0 * s.max),
            None => 0.0,
        };
        k * (excess(0..n) / (b.upper - b.lower) + strains)
    }

    /// Whatever a backend's own checks missed: a swimmer whose state or pressure after the step
    /// is not a finite number fails here, named, and rests where the step began (the backend is
    /// given that state back), so no NaN reaches the observations, rewards or statistics.
    fn catch_non_finite_state(
        &mut self,
        out: &mut crate::batch::StepOutput,
        was_frozen: &[bool],
        failures: &mut Vec<crate::batch::Failure>,
    ) -> Result<()> {
        let (n, v) = (self.swimmer.shape_len(), self.swimmer.vertices_count());
        for (i, &was) in was_frozen.iter().enumerate() {
            let (pose, theta) = (3 * i..3 * i + 3, i * n..(i + 1) * n);
            let pressure = i * v..(i + 1) * v;
            let finite = |x: &f64| x.is_finite();
            if out.pose[pose.clone()].iter().all(finite)
                && out.theta[theta.clone()].iter().all(finite)
                && out.mean_pressure[pressure.clone()].iter().all(finite)
            {
                continue;
            }
            out.pose[pose.clone()].copy_from_slice(&self.state.pose[pose]);
            out.theta[theta.clone()].copy_from_slice(&self.state.theta[theta]);
            out.mean_pressure[pressure].iter_mut().for_each(|p| *p = 0.0);
            self.backend.set_swimmer(i, &out.pose[3 * i..3 * i + 3], &out.theta[i * n..(i + 1) * n])?;
            if !was && !failures.iter().any(|f| f.index == i) {
                failures.push(crate::batch::Failure {
                    index: i,
                    residual: f64::NAN,
                    reason: "its state after the step is not a finite number".into(),
                });
            }
            self.frozen[i] = true;
        }
        Ok(())
    }

    /// The observations after a step; a swimmer that senses a non-number (a field that gave
    /// one, say) fails, named, and observes zeros as a frozen swimmer does.
    fn checked_observations(&mut self, failures: &mut Vec<crate::batch::Failure>) -> Vec<f32> {
        let mut obs = self.observations();
        let len = self.observation_len();
        for i in 0..self.len() {
            let row = &mut obs[i * len..(i + 1) * len];
            if let Some(k) = row.iter().position(|x| !x.is_finite()) {
                failures.push(crate::batch::Failure {
                    index: i,
                    residual: f64::NAN,
                    reason: format!(
                        "its observation {k} is not a finite number ({}): a sensor or its field gave it",
                        row[k]
                    ),
                });
                self.frozen[i] = true;
                row.iter_mut().for_each(|x| *x = 0.0);
            }
        }
        obs
    }

    /// Fault injection, for the fault tests: swimmer `i`'s position made not a number inside
    /// the backend (see [`Backend::inject_state_fault`](crate::batch::Backend::inject_state_fault)).
    #[doc(hidden)]
    pub fn inject_state_fault(&mut self, i: usize) -> Result<()> {
        self.backend.inject_state_fault(i)
    }

    /// One step with `actions [B x N]` in `[-1, 1]` (clipped by the backend).
    pub fn step(&mut self, actions: &[f64]) -> Result<EnvStep> {
        let n = self.swimmer.shape_len();
        let b = self.len();
        check_len("actions", actions, b * n)?;
        // A swimmer whose action is not a number fails here, named, and is frozen; the others
        // go on.
        let mut refused = Vec::new();
        for (i, chunk) in actions.chunks(n).enumerate() {
            if let Some(k) = chunk.iter().position(|x| !x.is_finite())
                && !self.frozen[i]
            {
                self.frozen[i] = true;
                refused.push(crate::batch::Failure {
                    index: i,
                    residual: f64::NAN,
                    reason: format!("its action {k} is not a finite number ({})", chunk[k]),
                });
            }
        }
        // Frozen swimmers get a zero action; their results are not used.
        let mut a = actions.to_vec();
        for (i, f) in self.frozen.iter().enumerate() {
            if *f {
                a[i * n..(i + 1) * n].iter_mut().for_each(|x| *x = 0.0);
            }
        }
        let before: Vec<([f64; 2], f64)> = (0..b)
            .map(|i| {
                (self.swimmer.centroid(self.pose(i), &self.state.theta[i * n..(i + 1) * n]), self.state.pose[3 * i + 2])
            })
            .collect();
        // The body's axis at the step's start, for the progress reward and the turn's price.
        let progress = self.cfg.reward.measure == RewardMeasure::Progress;
        let turn = self.cfg.reward.turn;
        let axes: Vec<[f64; 2]> =
            if progress || turn.is_some() { (0..b).map(|i| self.axis(i)).collect() } else { Vec::new() };
        // The start's angles, for the overshoot penalty only.
        let r = &self.cfg.reward;
        let theta0 =
            if r.null_overshoot.is_some() || r.bound_push.is_some() { self.state.theta.clone() } else { Vec::new() };
        let was_frozen = self.frozen.clone();
        let mut out = self.backend.step(&a)?;
        for f in &out.failures {
            self.frozen[f.index] = true;
        }
        let mut failures = refused;
        failures.append(&mut out.failures);
        self.catch_non_finite_state(&mut out, &was_frozen, &mut failures)?;
        // The step's output carries the new state: no second read-back.
        self.state.pose = out.pose;
        self.state.theta = out.theta;
        self.state.time += self.rl_step;
        self.pressure = out.mean_pressure;
        self.steps += 1;
        // Before the rewards and infos: a swimmer whose sensors give a non-number fails here.
        let observations = self.checked_observations(&mut failures);
        let v = self.swimmer.vertices_count();
        let null_reward = self.cfg.reward.null_reward.unwrap_or(match self.swimmer.topology() {
            Topology::Chain | Topology::Star => -1.0,
            Topology::Ring => 0.0,
        });
        let scale = self.cfg.reward.lambda / (self.cfg.mu * self.cfg.omega_hat);
        let mut rewards = Vec::with_capacity(b);
        let mut info = Vec::with_capacity(b);
        for (i, &(c0, h0)) in before.iter().enumerate() {
            let dp = self.pressure_difference(&self.pressure[i * v..(i + 1) * v]);
            let c = self.swimmer.centroid(self.pose(i), &self.state.theta[i * n..(i + 1) * n]);
            let frozen = self.frozen[i];
            let null = out.null[i];
            let target = self.fields[i].as_ref().and_then(|f| f.target(self.state.time));
            rewards.push(if frozen {
                0.0
            } else if null {
                let over = match (self.cfg.reward.null_overshoot, theta0.get(i * n..(i + 1) * n)) {
                    (Some(k), Some(theta)) => self.overshoot(k, theta, &a[i * n..(i + 1) * n]),
                    _ => 0.0,
                };
                (null_reward - over) as f32
            } else {
                let mut earned = match axes.get(i) {
                    Some(e) if progress => {
                        let along = ((c[0] - c0[0]) * e[0] + (c[1] - c0[1]) * e[1]) / self.rl_step;
                        self.cfg.reward.lambda * along / self.cfg.omega_hat
                    }
                    _ => scale * dp,
                };
                if let (Some(k), Some(e0)) = (turn, axes.get(i)) {
                    let e1 = self.axis(i);
                    let turned = (e0[0] * e1[1] - e0[1] * e1[0]).atan2(e0[0] * e1[0] + e0[1] * e1[1]);
                    earned -= k * turned.abs() / (self.cfg.omega_hat * self.rl_step);
                }
                match (self.cfg.reward.bound_push, theta0.get(i * n..(i + 1) * n)) {
                    (Some(k), Some(theta)) => (earned - self.overshoot(k, theta, &a[i * n..(i + 1) * n])) as f32,
                    _ => earned as f32,
                }
            });
            info.push(SwimmerInfo {
                centroid: c,
                centroid_velocity: [(c[0] - c0[0]) / self.rl_step, (c[1] - c0[1]) / self.rl_step],
                heading: self.state.pose[3 * i + 2],
                rotation_rate: (self.state.pose[3 * i + 2] - h0) / self.rl_step,
                pressure_difference: dp,
                distance_to_target: target.map(|t| ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2)).sqrt()),
                null,
                contact: out.contact[i],
                frozen,
            });
        }
        let truncated = self.cfg.segment.is_some_and(|s| self.steps.is_multiple_of(s as u64));
        Ok(EnvStep {
            observations,
            rewards,
            truncated,
            info,
            frozen_count: self.frozen.iter().filter(|&&f| f).count(),
            failures,
        })
    }
}

// Environments move between threads (a Python binding releases the interpreter lock while
// they step).
const _: () = {
    const fn assert_send<T: Send>() {}
    assert_send::<VecEnv>();
    assert_send::<crate::hierarchy::chemotaxis::HighLevelEnv>();
};
