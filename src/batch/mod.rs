//! A batch of B swimmers of one body plan advanced together by one RL step at a time, behind
//! one [`Backend`] trait with a CPU (f64, rayon) and a GPU (wgpu, f32) implementation.
//!
//! State is stored as flat arrays: `pose[3 b .. 3 b + 3] = (x, y, heading)` and
//! `theta[N b .. N b + N]`. Actions are in `[-1, 1]^N` per swimmer, `[B x N]` row by row.
//!
//! A no-slip plane wall with optional steric contact ([`BatchWall`]) is a setting of the
//! backend beside [`BatchConfig`]: [`Backend::set_wall`] (or the backends' `with_wall`
//! builders) gives both backends the same one; without it the solve is the free-space one.
//! An obstacle ([`BatchObstacle`], the constriction's plate: steric contact and the image
//! system of its tangent plane) is a second setting, [`Backend::set_obstacle`], honoured by
//! both backends (the GPU's in f32, with refused strokes resting: see [`crate::gpu`]).

pub mod cpu;

pub use cpu::CpuBackend;

use crate::error::{Error, Result, check_len, invalid};
use crate::sim::config::PhysicsConfig;
use crate::sim::dynamics::{NullRule, TimeConfig};
use crate::sim::stokes::flow::FlowConfig;
use crate::sim::stokes::krylov::GmresConfig;
use crate::sim::stokes::wall::{PlaneWall, PlateObstacle, Steric};
use crate::sim::stokes::{DiscretizationConfig, Medium, SharedSolve};
use crate::sim::swimmer::{BoundKind, JointBounds, Swimmer};

/// How every swimmer's Stokes system is solved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SolveChoice {
    /// Dense LU (the oracle; CPU only).
    Direct,
    /// Jacobi-preconditioned restarted GMRES, warm-started from the previous solve.
    Gmres(GmresConfig),
}

/// What all swimmers of a batch share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchConfig {
    /// Body plan (one topology and N for the whole batch).
    pub swimmer: Swimmer,
    /// Joint bound.
    pub bound: BoundKind,
    /// Discretization.
    pub discretization: DiscretizationConfig,
    /// Time stepping.
    pub time: TimeConfig,
    /// Null-action rule.
    pub null_rule: NullRule,
    /// Maximum hinge rate.
    pub omega_hat: f64,
    /// Viscosity.
    pub mu: f64,
    /// The fluid.
    pub medium: Medium,
    /// Swimmers per shared fluid: consecutive groups of this many swim in one fluid, each in
    /// the others' flow ([`crate::sim::stokes::SharedFluid`]; on the GPU by block-Jacobi
    /// sweeps, `GpuSolve::sweeps`); `None`: every swimmer in a fluid of its own (the default).
    pub shared_fluid: Option<usize>,
    /// How the CPU solves a shared fluid's coupled system (the GPU sweeps it).
    pub shared_solve: SharedSolve,
    /// The solver.
    pub solve: SolveChoice,
}

impl BatchConfig {
    /// From a run's physics (validated here) and the solver to use.
    pub fn from_physics(physics: &PhysicsConfig, solve: SolveChoice) -> Result<Self> {
        let swimmer = physics.validate()?;
        Ok(Self {
            swimmer,
            bound: physics.swimmer.bound,
            discretization: physics.discretization,
            time: physics.time,
            null_rule: physics.null_rule,
            omega_hat: physics.omega_hat,
            mu: physics.mu,
            medium: physics.medium,
            shared_fluid: None,
            shared_solve: SharedSolve::Auto,
            solve,
        })
    }

    /// The paper's defaults for a swimmer, direct solves.
    pub fn new(swimmer: Swimmer) -> Self {
        Self {
            swimmer,
            bound: BoundKind::default(),
            discretization: DiscretizationConfig::default(),
            time: TimeConfig::default(),
            null_rule: NullRule::default(),
            omega_hat: 1.0,
            mu: 1.0,
            medium: Medium::Newtonian,
            shared_fluid: None,
            shared_solve: SharedSolve::Auto,
            solve: SolveChoice::Direct,
        }
    }

    /// The joint bounds.
    pub fn bounds(&self) -> Result<JointBounds> {
        self.swimmer.bounds(self.bound)
    }
}

/// The no-slip plane wall every swimmer of a batch swims above, and its steric contact force:
/// the CPU's [`crate::sim::stokes::Solver::with_wall`] setting, honoured by both backends.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchWall {
    /// The wall (the line `y = wall.y` of the swimmers' plane, fluid above it).
    #[serde(default)]
    pub wall: PlaneWall,
    /// The contact force at the vertices near the wall; `None` for none.
    #[serde(default)]
    pub steric: Option<Steric>,
}

impl BatchWall {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.wall.validate()?;
        if let Some(s) = &self.steric {
            s.validate()?;
        }
        Ok(())
    }
}

/// A steric obstacle every swimmer of a batch meets (the constriction's plate) and its contact
/// law and how the flow sees it: the CPU's [`crate::sim::stokes::Solver::with_obstacle`] setting,
/// honoured by both backends.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchObstacle {
    /// The plate.
    pub plate: PlateObstacle,
    /// The contact force at the vertices near it.
    #[serde(default)]
    pub steric: Steric,
    /// How the flow sees it (default: the image system of its tangent plane).
    #[serde(default)]
    pub hydrodynamics: crate::sim::stokes::wall::PlateHydrodynamics,
}

impl BatchObstacle {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.plate.validate()?;
        self.steric.validate()
    }
}

/// The state of every swimmer of a batch.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BatchState {
    /// `(x, y, heading)` per swimmer, `[B x 3]`.
    pub pose: Vec<f64>,
    /// Shape angles, `[B x N]`.
    pub theta: Vec<f64>,
    /// Ambient flow per swimmer.
    pub flow: Vec<Option<FlowConfig>>,
    /// Time (shared).
    pub time: f64,
}

impl BatchState {
    /// `batch` swimmers at the origin in the rest shape, heading along x, no flow.
    pub fn rest(swimmer: &Swimmer, batch: usize) -> Self {
        let rest = swimmer.rest_shape();
        Self {
            pose: vec![0.0; 3 * batch],
            theta: (0..batch).flat_map(|_| rest.iter().copied()).collect(),
            flow: vec![None; batch],
            time: 0.0,
        }
    }

    /// No swimmer yet, at time 0 (to [`Self::append`] to).
    pub fn empty() -> Self {
        Self { pose: Vec::new(), theta: Vec::new(), flow: Vec::new(), time: 0.0 }
    }

    /// Swimmers `range` of this batch of `hinges`-hinged swimmers.
    pub fn part(&self, range: std::ops::Range<usize>, hinges: usize) -> Self {
        Self {
            pose: self.pose[3 * range.start..3 * range.end].to_vec(),
            theta: self.theta[hinges * range.start..hinges * range.end].to_vec(),
            flow: self.flow[range].to_vec(),
            time: self.time,
        }
    }

    /// `other`'s swimmers after these, at `other`'s time.
    pub fn append(&mut self, other: Self) {
        self.pose.extend(other.pose);
        self.theta.extend(other.theta);
        self.flow.extend(other.flow);
        self.time = other.time;
    }

    /// Number of swimmers.
    pub fn len(&self) -> usize {
        self.flow.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.flow.is_empty()
    }

    /// Checks sizes and that every swimmer's state is valid.
    pub fn validate(&self, cfg: &BatchConfig) -> Result<()> {
        let b = self.len();
        let n = cfg.swimmer.shape_len();
        if b == 0 {
            return Err(invalid("batch", 0, "must hold at least one swimmer"));
        }
        check_len("pose", &self.pose, 3 * b)?;
        check_len("theta", &self.theta, n * b)?;
        let bounds = cfg.bounds()?;
        for i in 0..b {
            crate::error::check_finite("pose", &self.pose[3 * i..3 * i + 3])
                .map_err(|e| invalid(&format!("swimmer {i}"), "state", e.to_string()))?;
            cfg.swimmer
                .validate_shape(&self.theta[n * i..n * (i + 1)], &bounds)
                .map_err(|e| invalid(&format!("swimmer {i}"), "state", e.to_string()))?;
            if let Some(f) = &self.flow[i] {
                f.validate().map_err(|e| invalid(&format!("swimmer {i}"), "flow", e))?;
            }
        }
        Ok(())
    }
}

/// A swimmer the backend flagged: its solve missed the tolerance or produced a non-number.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// Index in the batch.
    pub index: usize,
    /// Largest relative residual seen (NaN when the solution was not finite).
    pub residual: f64,
    /// What went wrong.
    pub reason: String,
}

/// What one RL step of the batch returns.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// Per swimmer: the action was refused and the swimmer did not move.
    pub null: Vec<bool>,
    /// Per swimmer: the action was refused because it would have brought a vertex into
    /// contact with the wall or the obstacle (implies `null`).
    pub contact: Vec<bool>,
    /// Vertex pressures averaged over the substeps, `[B x vertices]`.
    pub mean_pressure: Vec<f64>,
    /// Iterations of the iterative solves per swimmer (0 for direct solves).
    pub iterations: Vec<u32>,
    /// Largest relative residual per swimmer (0 for direct solves).
    pub max_residual: Vec<f64>,
    /// Swimmers that failed this step; their state was left as it was before the step.
    pub failures: Vec<Failure>,
    /// Swimmer substeps simulated (for rates).
    pub substeps: usize,
    /// Poses after the step, `[B x 3]`.
    pub pose: Vec<f64>,
    /// Angles after the step, `[B x N]`.
    pub theta: Vec<f64>,
}

impl StepOutput {
    /// The step of `other`'s swimmers after these (its failures' indices shifted by the
    /// swimmers already here).
    pub fn append(&mut self, mut other: Self) {
        let offset = self.null.len();
        other.failures.iter_mut().for_each(|f| f.index += offset);
        self.null.extend(other.null);
        self.contact.extend(other.contact);
        self.mean_pressure.extend(other.mean_pressure);
        self.iterations.extend(other.iterations);
        self.max_residual.extend(other.max_residual);
        self.failures.extend(other.failures);
        self.substeps += other.substeps;
        self.pose.extend(other.pose);
        self.theta.extend(other.theta);
    }
}

/// Advances a batch by RL steps.
pub trait Backend: Send {
    /// `cpu (T threads)` or `gpu (adapter name)`.
    fn describe(&self) -> String;
    /// Loads a state into the backend (uploads it for the GPU).
    fn load(&mut self, state: &BatchState) -> Result<()>;
    /// The current state (downloads it for the GPU).
    fn state(&self) -> Result<BatchState>;
    /// One RL step with `actions [B x N]` held; the backend keeps the new state.
    fn step(&mut self, actions: &[f64]) -> Result<StepOutput>;
    /// Puts every swimmer above the wall `wall` (`None`: free space, the default) from the
    /// next step on; the state is kept. With a wall a solve with a vertex at or below it fails
    /// the swimmer ([`StepOutput::failures`]). A backend without walls refuses one.
    fn set_wall(&mut self, wall: Option<BatchWall>) -> Result<()> {
        match wall {
            None => Ok(()),
            Some(_) => Err(invalid("wall", "set", format!("{} has no wall support", self.describe()))),
        }
    }
    /// The wall setting in use.
    fn wall(&self) -> Option<BatchWall> {
        None
    }
    /// Adds the steric obstacle `obstacle` (`None`: none, the default) from the next step on;
    /// the state is kept. A solve with a vertex on or inside it fails the swimmer. A backend
    /// without obstacles refuses one (the default).
    fn set_obstacle(&mut self, obstacle: Option<BatchObstacle>) -> Result<()> {
        match obstacle {
            None => Ok(()),
            Some(_) => Err(invalid(
                "obstacle",
                "set",
                format!("{} has no steric obstacles (the constriction's plate): use the CPU backend", self.describe()),
            )),
        }
    }
    /// The obstacle setting in use.
    fn obstacle(&self) -> Option<BatchObstacle> {
        None
    }
    /// Puts swimmer `i` at `pose` (x, y, heading) with angles `theta`, the others untouched
    /// (their solver state too, where the backend keeps one); the default reloads the whole
    /// batch.
    fn set_swimmer(&mut self, i: usize, pose: &[f64], theta: &[f64]) -> Result<()> {
        let mut state = self.state()?;
        let n = theta.len();
        check_len("pose", pose, 3)?;
        if i >= state.len() || state.theta.len() != n * state.len() {
            return Err(invalid("swimmer", i, format!("the batch has {} swimmers of {n} hinges", state.len())));
        }
        state.pose[3 * i..3 * i + 3].copy_from_slice(pose);
        state.theta[n * i..n * (i + 1)].copy_from_slice(theta);
        self.load(&state)
    }
    /// Fault injection, for the fault tests: makes swimmer `i`'s position not a number in the
    /// backend's own memory, past every check, as a memory or arithmetic fault would; the next
    /// step must catch it. A backend without it refuses (the default).
    #[doc(hidden)]
    fn inject_state_fault(&mut self, i: usize) -> Result<()> {
        Err(invalid("fault", i, format!("{} has no fault injection", self.describe())))
    }
}

/// Checks an action array against the batch.
pub(crate) fn check_actions(actions: &[f64], batch: usize, n: usize) -> Result<()> {
    check_len("actions", actions, batch * n)?;
    if let Some(i) = actions.iter().position(|a| !a.is_finite()) {
        return Err(Error::NonFinite { what: "actions", index: i, value: actions[i] });
    }
    Ok(())
}
