//! Time stepping of one swimmer: RK2 midpoint (default) or RK4 substeps of the coupled pose and
//! shape ODE, RL steps with the action held, and the null action.
//!
//! The state is `y = (x, y, heading, theta)`. Its rate is `(U, V, Omega)` from the Stokes solve
//! and the hinge rates. The shape's evolution does not depend on the fluid, so an RL step first
//! integrates the shape alone (no solves) and checks the bounds, link crossing and, where set,
//! the smallest vertex distance at every substep; if any fails the swimmer does not move that
//! step (the null action). Ring angles are pulled back onto the closure manifold after every
//! substep, so the polygon stays closed to round-off however long the run.

use crate::error::{Error, Result, check_finite, check_len, invalid};
use crate::sim::stokes::solver::{HardContact, LaneSolver, RigidMotion, SharedFluid, SolveInput};
use crate::sim::stokes::{AmbientFlow, Solver};
use crate::sim::swimmer::{Gap, HeldGap, JointBounds, Pose, ShapeHold, Swimmer, Topology};
use serde::{Deserialize, Serialize};

/// The Runge-Kutta scheme of a substep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Explicit midpoint rule (the authors' choice), two solves per substep.
    #[default]
    Rk2,
    /// Classical fourth-order Runge-Kutta, four solves per substep.
    Rk4,
}

/// Durations and scheme of the time stepping (units of `1 / Omega_hat`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeConfig {
    /// Substep length; default 0.02 (chain) or 0.01 (ring).
    #[serde(default)]
    pub substep: Option<f64>,
    /// Length of one RL step (action held); default 0.2.
    #[serde(default = "default_rl_step")]
    pub rl_step: f64,
    /// `rk2` (default) or `rk4`.
    #[serde(default)]
    pub integrator: Integrator,
}

fn default_rl_step() -> f64 {
    0.2
}

impl Default for TimeConfig {
    fn default() -> Self {
        Self { substep: None, rl_step: default_rl_step(), integrator: Integrator::Rk2 }
    }
}

impl TimeConfig {
    /// How `duration` is cut into substeps: the whole number of substeps nearest to
    /// `duration / substep` (at least one) and their common length. The one rule for both
    /// backends.
    pub fn substeps(&self, topology: Topology, duration: f64) -> (usize, f64) {
        let steps = (duration / self.substep_for(topology)).round().max(1.0) as usize;
        (steps, duration / steps as f64)
    }

    /// The substep for a topology, with the paper's default.
    pub fn substep_for(&self, topology: Topology) -> f64 {
        self.substep.unwrap_or(match topology {
            Topology::Chain | Topology::Star => 0.02,
            Topology::Ring => 0.01,
        })
    }

    /// Checks the durations.
    pub fn validate(&self, topology: Topology) -> Result<()> {
        let dt = self.substep_for(topology);
        if !(dt.is_finite() && dt > 0.0 && dt <= 10.0) {
            return Err(invalid("time.substep", dt, "must lie in (0, 10]"));
        }
        if !(self.rl_step.is_finite() && self.rl_step >= dt) {
            return Err(invalid("time.rl_step", self.rl_step, format!("must be finite and at least the substep {dt}")));
        }
        Ok(())
    }
}

/// The swimmer's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Lab-frame pose.
    pub pose: Pose,
    /// Shape angles.
    pub theta: Vec<f64>,
    /// Time (units of `1 / Omega_hat`).
    pub time: f64,
}

/// What the null-action rule checks besides the joint bounds and link crossing.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NullRule {
    /// Refuse shapes whose non-adjacent vertices come closer than this (the authors' ring code
    /// uses `0.6 / N`, in units of L); off when absent.
    #[serde(default)]
    pub min_vertex_distance: Option<f64>,
    /// What an action that would push an angle past its bound does.
    #[serde(default)]
    pub at_bound: AtBound,
    /// What a stroke that would bring a vertex to a wall or the obstacle does.
    #[serde(default)]
    pub at_contact: AtContact,
    /// With `at_contact = "constrain"`: the distance from a wall within which a vertex may not
    /// move into it (units of the scenario's length); default 0.02.
    #[serde(default)]
    pub contact_reach: Option<f64>,
    /// With `at_contact = "constrain"`: the largest contact force at one vertex (units
    /// `mu Omega_hat L^2`); default 0.1, the default steric law's force at the default reach.
    /// A stroke that needs more is refused.
    #[serde(default)]
    pub contact_force: Option<f64>,
    /// With `at_contact = "comply"`: how far the contact forces turn the hinges (shape rate
    /// per unit force and length, units `Omega_hat / (mu Omega_hat L^3)`); default 1000: a
    /// force of 0.01 at a vertex 0.1 from a hinge turns it at Omega_hat, so the walls win
    /// over the joints' drive well below the force limit (a soft body).
    #[serde(default)]
    pub contact_compliance: Option<f64>,
}

impl NullRule {
    /// The hard contact when `at_contact` is `constrain` or `comply`, else `None`.
    pub fn hard_contact(&self) -> Option<HardContact> {
        let compliance = match self.at_contact {
            AtContact::Constrain => None,
            AtContact::Comply => Some(self.contact_compliance.unwrap_or(1000.0)),
            AtContact::Refuse | AtContact::Yield => return None,
        };
        Some(HardContact {
            reach: self.contact_reach.unwrap_or(0.02),
            max_force: self.contact_force.unwrap_or(0.1),
            compliance,
        })
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if let Some(d) = self.min_vertex_distance {
            crate::error::check_positive("null_rule.min_vertex_distance", d)?;
        }
        for (key, value) in
            [("null_rule.contact_reach", self.contact_reach), ("null_rule.contact_force", self.contact_force)]
        {
            if let Some(v) = value {
                if self.hard_contact().is_none() {
                    return Err(invalid(key, v, "applies with at_contact = \"constrain\" or \"comply\" only"));
                }
                crate::error::check_positive(key, v)?;
            }
        }
        if let Some(v) = self.contact_compliance {
            if self.at_contact != AtContact::Comply {
                return Err(invalid("null_rule.contact_compliance", v, "applies with at_contact = \"comply\" only"));
            }
            crate::error::check_positive("null_rule.contact_compliance", v)?;
        }
        Ok(())
    }
}

/// What happens when a stroke would bring a vertex to a wall or the obstacle within its step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AtContact {
    /// The stroke is refused (null): the shape holds still for the step.
    #[default]
    Refuse,
    /// A setting of ours: the hinges yield, the stroke is retried at 1/2 and then 1/4 of its
    /// rates, and refused only if the slowest still reaches the wall (on the GPU the host plans
    /// the slower strokes; a stroke refused at 1/4 rests there instead of drifting).
    Yield,
    /// A setting of ours (both backends; on the GPU `contact.wgsl`, the mobility from three
    /// more GMRES solves): hard contact. The stroke goes on; a vertex within
    /// `contact_reach` of a wall may not move into it, the body's rigid motion taking the
    /// normal contact forces that stop it (a complementarity problem per solve, see
    /// [`crate::sim::stokes::Solver::set_hard_contact`]), so a body can slide along a wall and push
    /// off it with its stroke. A stroke that no rigid motion keeps out of the walls with at
    /// most `contact_force` per vertex (one that wedges the body between them: in a nearly
    /// parallel gap the unbounded forces would shoot the body out like a squeezed seed), or
    /// that still reaches one, is refused as with `refuse` (on the GPU it then rests, as there).
    Constrain,
    /// A setting of ours: hard contact with compliant hinges (on the GPU the kernels step under
    /// `constrain` and the CPU steps again the swimmers a wall pushed). As
    /// `constrain`, and the walls' contact forces also act on the joints: the shape rates of
    /// the stage become `r + c P J^T lambda` (`c` = `contact_compliance`, `J` the contacts'
    /// normal velocities by the shape rates through the fluid, `P` keeping a ring closed),
    /// solved with the forces as one complementarity problem. A stroke that would wedge the
    /// body gives way where the walls press instead of being refused, so a body pressed into
    /// a gap is flattened by it. A step whose yielded shape leaves the joint bounds, crosses
    /// links or brings vertices nearer than `min_vertex_distance` is refused as a contact.
    Comply,
}

/// What happens when an action would push an angle past its bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AtBound {
    /// The paper: the whole action is null, the swimmer does not move that step.
    #[default]
    Null,
    /// A setting of ours (on the GPU the host plans the held strokes): the hinges that would
    /// pass their bound are held
    /// still for the step, and the vertex pairs that would come closer than
    /// `min_vertex_distance` or a vertex that would pass through a link keep their distance
    /// (the other rates projected onto what is left, the ring's kept closed); the step is null
    /// only if that still fails.
    Stop,
}

/// What an RL step reports.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// The action was refused and the swimmer did not move (in a shared fluid: it held its
    /// shape and was carried by the others' flow).
    pub null: bool,
    /// The action was refused because it would have brought a vertex into contact with a wall
    /// or an obstacle (implies `null`).
    pub contact: bool,
    /// Number of Stokes solves done.
    pub solves: usize,
    /// Vertex pressures averaged over the substeps (first stage of each), when recorded.
    pub mean_pressure: Vec<f64>,
    /// Iterations of the iterative solves (0 for direct solves).
    pub iterations: usize,
    /// Largest relative residual of the iterative solves (0 for direct solves).
    pub max_residual: f64,
}

impl StepReport {
    /// A step the swimmer advanced by `solves` direct solves (no iterations), with the mean
    /// vertex pressures `mean_pressure`.
    fn advanced(solves: usize, mean_pressure: Vec<f64>) -> Self {
        Self { null: false, contact: false, solves, mean_pressure, iterations: 0, max_residual: 0.0 }
    }
}

/// Advances one swimmer in time.
pub struct Stepper {
    solver: Solver,
    time: TimeConfig,
    bounds: JointBounds,
    null_rule: NullRule,
    omega_hat: f64,
    flow: Option<Box<dyn AmbientFlow>>,
    record_pressure: bool,
    // Work buffers: RK stages of the full state and the hinge rates.
    k: [Vec<f64>; 4],
    y: Vec<f64>,
    tmp: Vec<f64>,
    rates: Vec<f64>,
    pressure: Vec<f64>,
    // Iterations and largest residual of the iterative solves since the last report.
    iterations: (usize, f64),
}

/// Hinge rates as a function of time and shape.
pub trait RateLaw {
    /// Writes the rates at time `t` for shape `theta` into `out`.
    fn rates(&self, t: f64, theta: &[f64], out: &mut [f64]);

    /// The shape variables the law holds still (the `stop` rule's held hinges): the ring's
    /// closure correction after each substep leaves them where they are.
    fn held(&self) -> &[usize] {
        &[]
    }
}

impl<F: Fn(f64, &[f64], &mut [f64])> RateLaw for F {
    fn rates(&self, t: f64, theta: &[f64], out: &mut [f64]) {
        self(t, theta, out)
    }
}

impl Stepper {
    /// A stepper around `solver` with the given time settings, bounds and `Omega_hat`.
    pub fn new(solver: Solver, time: TimeConfig, bounds: JointBounds, omega_hat: f64) -> Result<Self> {
        let topology = solver.swimmer().topology();
        time.validate(topology)?;
        if !(omega_hat.is_finite() && omega_hat > 0.0) {
            return Err(invalid("omega_hat", omega_hat, "must be a positive finite number"));
        }
        let n = solver.swimmer().shape_len();
        let dim = 3 + n;
        let vertices = solver.swimmer().vertices_count();
        Ok(Self {
            solver,
            time,
            bounds,
            null_rule: NullRule::default(),
            omega_hat,
            flow: None,
            record_pressure: false,
            k: [vec![0.0; dim], vec![0.0; dim], vec![0.0; dim], vec![0.0; dim]],
            y: vec![0.0; dim],
            tmp: vec![0.0; dim],
            rates: vec![0.0; n],
            pressure: vec![0.0; vertices],
            iterations: (0, 0.0),
        })
    }

    /// Sets the null-action rule (and, with `at_contact = "constrain"`, the solver's hard
    /// contact).
    pub fn with_null_rule(mut self, rule: NullRule) -> Result<Self> {
        rule.validate()?;
        self.solver.set_hard_contact(rule.hard_contact())?;
        self.null_rule = rule;
        Ok(self)
    }

    /// Sets an ambient flow.
    pub fn with_flow(mut self, flow: Box<dyn AmbientFlow>) -> Self {
        self.flow = Some(flow);
        self
    }

    /// Sets or clears the ambient flow (a stepper reused for swimmers in different flows).
    pub fn set_flow(&mut self, flow: Option<Box<dyn AmbientFlow>>) {
        self.flow = flow;
    }

    /// Whether RL steps average the vertex pressures (costs one pressure evaluation per substep).
    pub fn record_pressure(mut self, on: bool) -> Self {
        self.record_pressure = on;
        self
    }

    /// The swimmer.
    pub fn swimmer(&self) -> &Swimmer {
        self.solver.swimmer()
    }

    /// The solver.
    pub fn solver(&self) -> &Solver {
        &self.solver
    }

    /// The solver.
    pub fn solver_mut(&mut self) -> &mut Solver {
        &mut self.solver
    }

    /// The joint bounds.
    pub fn bounds(&self) -> JointBounds {
        self.bounds
    }

    /// Substep length in use.
    pub fn substep(&self) -> f64 {
        self.time.substep_for(self.swimmer().topology())
    }

    /// `Omega_hat`.
    pub fn omega_hat(&self) -> f64 {
        self.omega_hat
    }

    /// Checks a state against the swimmer (lengths, finiteness, closure, bounds, crossing).
    pub fn validate_state(&self, state: &State) -> Result<()> {
        check_finite("pose", &[state.pose.x, state.pose.y, state.pose.heading, state.time])?;
        self.swimmer().validate_shape(&state.theta, &self.bounds)
    }

    /// One RL step of length `rl_step` with the action `a` (in `[-1, 1]^N`, clipped) held:
    /// chain rates `Omega_hat a`; ring rates from the closure projection of `Omega_hat a`.
    pub fn rl_step(&mut self, state: &mut State, action: &[f64]) -> Result<StepReport> {
        let plan = self.plan_rl_step(state, action)?;
        self.execute_plan(state, &plan)
    }

    /// Carries out an RL step's plan ([`Self::plan_rl_step`]) from `state`.
    pub fn execute_plan(&mut self, state: &mut State, plan: &StepPlan) -> Result<StepReport> {
        let duration = self.time.rl_step;
        match plan {
            StepPlan::Rest => self.rest(state, duration, false),
            StepPlan::Advance(law) => self.advance_unless_contact(state, duration, law),
        }
    }

    /// What [`Self::rl_step`] will do with `action` from `state`, decided from the shape alone
    /// (no solves): rest (the null action) or advance with the held rates.
    pub fn plan_rl_step(&mut self, state: &State, action: &[f64]) -> Result<StepPlan> {
        let n = self.swimmer().shape_len();
        check_len("action", action, n)?;
        check_finite("action", action)?;
        let scaled = self.swimmer().scale_action(action, self.omega_hat);
        let mut law = HeldRates { swimmer: *self.swimmer(), scaled, omega_hat: self.omega_hat, hold: None };
        let duration = self.time.rl_step;
        if self.shape_path_admissible(state, duration, &law) {
            return Ok(StepPlan::Advance(law));
        }
        if self.null_rule.at_bound == AtBound::Stop
            && let Some(hold) = self.shape_hold(state, duration, &law.scaled)
        {
            law.hold = Some(hold);
            return Ok(StepPlan::Advance(law));
        }
        Ok(StepPlan::Rest)
    }

    /// Finishes an RL step whose [`StepPlan::Advance`] was integrated elsewhere (in lanes,
    /// [`advance_in_lanes`]) with the outcome `advanced`, from `start`: a step that reached a
    /// wall or the obstacle is done again here from `start`, with the contact rule (the lanes
    /// have none), so the outcome is [`Self::rl_step`]'s.
    pub fn finish_rl_step(
        &mut self,
        state: &mut State,
        start: &State,
        action: &[f64],
        advanced: Result<StepReport>,
    ) -> Result<StepReport> {
        let advanced = advanced.and_then(|report| match self.solver.contact(state.pose, &state.theta) {
            Some(why) => Err(Error::Contact(why)),
            None => Ok(report),
        });
        match advanced {
            Err(Error::Contact(_)) => {
                *state = start.clone();
                self.rl_step(state, action)
            }
            other => other,
        }
    }

    /// [`Self::advance`], except that a step which brings a vertex into contact with the wall
    /// or the obstacle is refused like an inadmissible shape (`null` and `contact`): the shape
    /// holds still for the step while the body moves rigidly under the contact force and the
    /// ambient flow (it is pushed off the wall, so the next stroke can differ), or rests where
    /// the step began when that too would reach the wall. Strokes are kinematic, so a tip driven
    /// at a wall can outrun any finite contact force within one substep; refusing the stroke
    /// keeps every vertex in the fluid whatever the steric law. A body already in contact at
    /// the start is an error.
    fn advance_unless_contact(&mut self, state: &mut State, duration: f64, law: &HeldRates) -> Result<StepReport> {
        let start = state.clone();
        match self.advance_in_fluid(state, duration, law, law.hold.as_ref()) {
            Err(Error::Contact(why)) => {
                if self.solver.contact(start.pose, &start.theta).is_some() {
                    return Err(Error::Contact(why));
                }
                if self.null_rule.at_contact == AtContact::Yield {
                    for factor in [0.5, 0.25] {
                        *state = start.clone();
                        let slower = |t: f64, theta: &[f64], out: &mut [f64]| {
                            law.rates(t, theta, out);
                            out.iter_mut().for_each(|r| *r *= factor);
                        };
                        match self.advance_in_fluid(state, duration, &slower, law.hold.as_ref()) {
                            Ok(report) => return Ok(StepReport { contact: true, ..report }),
                            Err(Error::Contact(_)) => {}
                            Err(e) => return Err(e),
                        }
                    }
                }
                *state = start.clone();
                let still = |_t: f64, _theta: &[f64], out: &mut [f64]| out.fill(0.0);
                match self.advance_in_fluid(state, duration, &still, None) {
                    Ok(report) => Ok(StepReport { null: true, contact: true, ..report }),
                    Err(Error::Contact(_)) => {
                        *state = start;
                        self.rest(state, duration, true)
                    }
                    Err(e) => Err(e),
                }
            }
            other => other,
        }
    }

    /// [`Self::advance`], failing with [`Error::Contact`] also when the step ends in contact
    /// (the solves check the vertices at each stage's start only). `hold` is what the stroke
    /// holds (the `stop` rule), which compliant hinges hold against the walls too.
    fn advance_in_fluid(
        &mut self,
        state: &mut State,
        duration: f64,
        law: &dyn RateLaw,
        hold: Option<&ShapeHold>,
    ) -> Result<StepReport> {
        if self.null_rule.at_contact == AtContact::Comply {
            let advanced = self.advance_complying(state, duration, law, hold);
            self.solver.set_yield_hold(None);
            return advanced;
        }
        let report = self.advance(state, duration, law)?;
        if let Some(why) = self.solver.contact(state.pose, &state.theta) {
            return Err(Error::Contact(why));
        }
        Ok(report)
    }

    /// [`Self::advance_in_fluid`] with compliant hinges. The walls' forces may bend the shape
    /// off the stroke's checked path: when the step ends outside the shape rules, it is done
    /// again from its start with what broke them (angles out of bound, vertex pairs too close,
    /// a vertex passing a link) held against the walls as the `stop` rule holds it against the
    /// stroke, up to [`YIELD_HOLD_TRIES`] times; then the step fails as a contact.
    fn advance_complying(
        &mut self,
        state: &mut State,
        duration: f64,
        law: &dyn RateLaw,
        hold: Option<&ShapeHold>,
    ) -> Result<StepReport> {
        let start = state.clone();
        let mut yield_hold = hold.cloned().unwrap_or_default();
        for _ in 0..YIELD_HOLD_TRIES {
            self.solver.set_yield_hold(Some(yield_hold.clone()));
            let report = self.advance(state, duration, law)?;
            if let Some(why) = self.solver.contact(state.pose, &state.theta) {
                return Err(Error::Contact(why));
            }
            if self.shape_admissible(&state.theta) {
                return Ok(report);
            }
            let bent = std::mem::replace(state, start.clone());
            if !self.hold_what_breaks(&mut yield_hold, &start.theta, &start.theta, &bent.theta) {
                break;
            }
        }
        Err(Error::Contact(
            "the walls' contact forces bent the body out of its admissible shapes (bounds, crossing links or the \
             minimum vertex distance), with what they bent past held"
                .into(),
        ))
    }

    /// The null step: the swimmer keeps its pose and shape for `duration`.
    fn rest(&mut self, state: &mut State, duration: f64, contact: bool) -> Result<StepReport> {
        let n = self.swimmer().shape_len();
        let mut mean_pressure = Vec::new();
        if self.record_pressure {
            // The swimmer rests: its pressure is that of zero rates (non-zero only in a flow).
            let zero = vec![0.0; n];
            let input = SolveInput {
                pose: state.pose,
                theta: &state.theta,
                rates: &zero,
                flow: self.flow.as_deref(),
                time: state.time,
            };
            // The walls hold a resting body: the hard contact (if any) is not asked to move it.
            let contact_rule = self.solver.hard_contact();
            self.solver.set_hard_contact(None)?;
            let solved = self.solver.solve_motion(&input);
            self.solver.set_hard_contact(contact_rule)?;
            solved?;
            self.solver.vertex_pressures(&mut self.pressure);
            mean_pressure = self.pressure.clone();
        }
        state.time += duration;
        let (iterations, max_residual) = self.take_iterations();
        Ok(StepReport {
            null: true,
            contact,
            solves: usize::from(self.record_pressure),
            mean_pressure,
            iterations,
            max_residual,
        })
    }

    /// What to hold so that the step stays admissible (the `stop` rule), grown from what breaks
    /// the rule at the first inadmissible substep: an angle out of bound is held still; a
    /// vertex pair closer than `min_vertex_distance`, or the vertex that is about to pass
    /// through a link (of the end-vertex-to-link gaps of the two crossing links, the one that
    /// was narrowest one substep before), keeps the length it had at the step's start (at least the minimum vertex
    /// distance). The other rates are projected onto what is left, so a stroke slides along its
    /// constraints instead of stopping dead. `None` when no set works.
    fn shape_hold(&mut self, state: &State, duration: f64, scaled: &[f64]) -> Option<ShapeHold> {
        let swimmer = *self.swimmer();
        let (omega_hat, n) = (self.omega_hat, swimmer.shape_len());
        // The drift correction acts over about one RL step.
        let mut hold = ShapeHold { relax_rate: 1.0 / duration, ..ShapeHold::default() };
        for _ in 0..4 * n {
            let law = HeldRates { swimmer, scaled: scaled.to_vec(), omega_hat, hold: Some(hold.clone()) };
            let Some((before, theta)) = self.first_inadmissible_shape(state, duration, &law) else {
                return Some(hold);
            };
            if !self.hold_what_breaks(&mut hold, &state.theta, &before, &theta) {
                return None;
            }
        }
        None
    }

    /// Grows `hold` by what breaks the shape rules at `theta` (reached from `before`, in a
    /// step that began at `start`): the angles out of bound; the vertex pairs closer than
    /// `min_vertex_distance`; when neither, of the end-vertex-to-link gaps of two crossing
    /// links the one narrowest at `before`. A gap keeps its length at `start`, at least a
    /// little above the minimum vertex distance (a vertex pair and a vertex-to-link gap
    /// alike). `false` when nothing new would be held.
    fn hold_what_breaks(&self, hold: &mut ShapeHold, start: &[f64], before: &[f64], theta: &[f64]) -> bool {
        let swimmer = *self.swimmer();
        let min_distance = self.null_rule.min_vertex_distance.map(|d| d * swimmer.length());
        let held = |hold: &ShapeHold, gap: Gap| hold.gaps.iter().any(|g| g.gap == gap);
        let out: Vec<usize> = self.bounds.violations(theta).into_iter().filter(|i| !hold.hinges.contains(i)).collect();
        let mut gaps: Vec<Gap> = match min_distance {
            Some(d) => swimmer
                .close_vertex_pairs(theta, d)
                .into_iter()
                .map(|(a, b)| Gap { vertex: b, from: a, to: a })
                .filter(|&g| !held(hold, g))
                .collect(),
            None => Vec::new(),
        };
        if out.is_empty()
            && gaps.is_empty()
            && let Some((a, b)) = swimmer.crossing(theta)
        {
            let narrowest = swimmer
                .crossing_gaps(a, b)
                .into_iter()
                .filter(|&g| !held(hold, g))
                .map(|g| (swimmer.gap_length(before, g), g))
                .min_by(|x, y| x.0.total_cmp(&y.0));
            gaps.extend(narrowest.map(|(_, g)| g));
        }
        if out.is_empty() && gaps.is_empty() {
            return false;
        }
        hold.hinges.extend(out);
        for gap in gaps {
            let at_start = swimmer.gap_length(start, gap);
            // A gap is held at least a little above the minimum vertex distance: a vertex
            // pair so that the relaxed length stays admissible, a vertex and a link so that
            // the vertex does not come to lie on the link (the force points would overlap
            // and the solve blow up) but is pushed off it.
            let distance = match min_distance {
                Some(d) => at_start.max(d * (1.0 + 1e-6)),
                None => at_start,
            };
            hold.gaps.push(HeldGap { gap, distance });
        }
        true
    }

    /// Integrates the shape alone over `duration` and checks the null-action rule at every
    /// substep; `state` is left unchanged.
    pub fn shape_path_admissible(&mut self, state: &State, duration: f64, law: &dyn RateLaw) -> bool {
        self.first_inadmissible_shape(state, duration, law).is_none()
    }

    /// The shape-only dry run behind the null-action rule: the angles one substep before and
    /// at the first substep whose shape breaks the rule, or `None` when the whole step is
    /// admissible.
    fn first_inadmissible_shape(
        &mut self,
        state: &State,
        duration: f64,
        law: &dyn RateLaw,
    ) -> Option<(Vec<f64>, Vec<f64>)> {
        let mut probe = state.clone();
        let mut before = state.theta.clone();
        let (steps, dt) = self.substeps(duration);
        for _ in 0..steps {
            before.copy_from_slice(&probe.theta);
            // Shape-only substeps never solve, so they cannot fail.
            let _ = self.rk_step(&mut probe, dt, law, false);
            if !self.shape_admissible(&probe.theta) {
                return Some((before, probe.theta));
            }
        }
        None
    }

    /// The hinge rates of every RK stage of every substep (substep-major, then stage, then
    /// hinge) along the shape path of `duration` from `state` under `law`, as
    /// [`Self::advance`] takes them: what a backend that integrates the pose itself needs to
    /// follow this stepper's shape path (the GPU under the `stop` rule).
    pub fn shape_path_rates(&mut self, state: &State, duration: f64, law: &dyn RateLaw) -> Vec<f64> {
        let mut probe = state.clone();
        let (steps, dt) = self.substeps(duration);
        let stages = self.time.integrator.stages();
        let mut rates = Vec::with_capacity(steps * stages * state.theta.len());
        for _ in 0..steps {
            // Shape-only substeps never solve, so they cannot fail; they leave each stage's
            // rates in `k`.
            let _ = self.rk_step(&mut probe, dt, law, false);
            for k in &self.k[..stages] {
                rates.extend_from_slice(&k[3..]);
            }
        }
        rates
    }

    /// Integrates the shape alone over `duration` (the pose does not move; no solves).
    pub fn advance_shape(&mut self, state: &mut State, duration: f64, law: &dyn RateLaw) {
        let (steps, dt) = self.substeps(duration);
        for _ in 0..steps {
            // Shape-only substeps never solve, so they cannot fail.
            let _ = self.rk_step(state, dt, law, false);
        }
    }

    /// Whether a shape satisfies the bounds, has no crossing links and keeps its vertices apart.
    pub fn shape_admissible(&self, theta: &[f64]) -> bool {
        let sw = self.swimmer();
        if !self.bounds.violations(theta).is_empty() || sw.crossing(theta).is_some() {
            return false;
        }
        match self.null_rule.min_vertex_distance {
            Some(d) => sw.min_vertex_distance(theta) >= d * sw.length(),
            None => true,
        }
    }

    /// Integrates pose and shape over `duration` with the rate law (no null-action check).
    pub fn advance(&mut self, state: &mut State, duration: f64, law: &dyn RateLaw) -> Result<StepReport> {
        let (steps, dt) = self.substeps(duration);
        let mut solves = 0;
        let mut mean_pressure = vec![0.0; if self.record_pressure { self.pressure.len() } else { 0 }];
        for _ in 0..steps {
            solves += self.rk_step(state, dt, law, true)?;
            if self.record_pressure {
                for (m, p) in mean_pressure.iter_mut().zip(&self.pressure) {
                    *m += p / steps as f64;
                }
            }
        }
        let (iterations, max_residual) = self.take_iterations();
        Ok(StepReport { null: false, contact: false, solves, mean_pressure, iterations, max_residual })
    }

    /// Returns and clears the iteration counters of the iterative solves.
    fn take_iterations(&mut self) -> (usize, f64) {
        std::mem::take(&mut self.iterations)
    }

    fn substeps(&self, duration: f64) -> (usize, f64) {
        self.time.substeps(self.swimmer().topology(), duration)
    }

    /// The integrator's stage `stage` of the substep `(t, dt)` from `self.y`: its point in
    /// `self.tmp` and its hinge rates (from `law`) in `self.rates` and `self.k[stage]`; returns
    /// the stage's time.
    fn begin_stage(&mut self, stage: usize, t: f64, dt: f64, law: &dyn RateLaw) -> f64 {
        // (time fraction, the earlier stage it steps along, step); the first stage is `y`.
        let (c, from, h) = match (self.time.integrator, stage) {
            (_, 0) => (0.0, None, 0.0),
            (Integrator::Rk2, _) | (Integrator::Rk4, 1) => (0.5, Some(0), 0.5 * dt),
            (Integrator::Rk4, 2) => (0.5, Some(1), 0.5 * dt),
            (Integrator::Rk4, _) => (1.0, Some(2), dt),
        };
        match from {
            None => self.tmp.copy_from_slice(&self.y),
            Some(j) => {
                for ((o, a), b) in self.tmp.iter_mut().zip(&self.y).zip(&self.k[j]) {
                    *o = a + h * b;
                }
            }
        }
        let ts = if stage == 0 { t } else { t + c * dt };
        law.rates(ts, &self.tmp[3..], &mut self.rates);
        self.k[stage][3..].copy_from_slice(&self.rates);
        ts
    }

    /// The solver and the solve of the current stage (see [`Self::begin_stage`]) at time `ts`.
    fn stage_solve(&mut self, ts: f64) -> (&mut Solver, SolveInput<'_>) {
        let input = SolveInput {
            pose: Pose { x: self.tmp[0], y: self.tmp[1], heading: self.tmp[2] },
            theta: &self.tmp[3..],
            rates: &self.rates,
            flow: self.flow.as_deref(),
            time: ts,
        };
        (&mut self.solver, input)
    }

    /// Takes the stage's rigid motion (`None`: a shape-only stage) into `self.k[stage]` and,
    /// at the first stage, the vertex pressures when they are recorded.
    fn end_stage(&mut self, stage: usize, motion: Option<RigidMotion>) {
        let m = motion.unwrap_or_default();
        self.k[stage][..3].copy_from_slice(&[m.velocity[0], m.velocity[1], m.rotation_rate]);
        // Compliant contact: the shape moves at the rates the walls left the stroke.
        if let Some(rates) = self.solver.take_complied_rates() {
            self.k[stage][3..].copy_from_slice(&rates);
        }
        if stage == 0 && motion.is_some() && self.record_pressure {
            self.solver.vertex_pressures(&mut self.pressure);
        }
    }

    /// Combines the stages into the new state (time `t + dt`) and pulls a ring back onto its
    /// closure manifold, moving neither of the `held` variables.
    fn finish_substep(&mut self, state: &mut State, t: f64, dt: f64, held: &[usize]) {
        // The stage point is no longer needed: the new state goes there.
        let (y, k, next) = (&self.y, &self.k, &mut self.tmp);
        match self.time.integrator {
            Integrator::Rk2 => {
                for ((o, a), b) in next.iter_mut().zip(y).zip(&k[1]) {
                    *o = a + dt * b;
                }
            }
            Integrator::Rk4 => {
                for (i, o) in next.iter_mut().enumerate() {
                    *o = y[i] + dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
                }
            }
        }
        state.pose = Pose { x: next[0], y: next[1], heading: next[2] };
        state.theta.copy_from_slice(&next[3..]);
        self.solver.swimmer().project_closed_holding(&mut state.theta, held);
        state.time = t + dt;
    }

    /// Loads `state` as the start `self.y` of a substep.
    fn begin_substep(&mut self, state: &State) {
        self.y[0] = state.pose.x;
        self.y[1] = state.pose.y;
        self.y[2] = state.pose.heading;
        self.y[3..].copy_from_slice(&state.theta);
    }

    /// One Runge-Kutta substep; returns the number of solves.
    fn rk_step(&mut self, state: &mut State, dt: f64, law: &dyn RateLaw, hydro: bool) -> Result<usize> {
        let t = state.time;
        self.begin_substep(state);
        let stages = self.time.integrator.stages();
        for stage in 0..stages {
            let ts = self.begin_stage(stage, t, dt, law);
            let motion = if hydro {
                let (solver, input) = self.stage_solve(ts);
                let m = solver.solve_motion(&input)?;
                if let Some(r) = self.solver.last_gmres() {
                    self.iterations.0 += r.iterations;
                    self.iterations.1 = self.iterations.1.max(r.residual);
                }
                Some(m)
            } else {
                None
            };
            self.end_stage(stage, motion);
        }
        self.finish_substep(state, t, dt, law.held());
        Ok(if hydro { stages } else { 0 })
    }
}

/// How many times a compliant step is done again with more of the shape held against the walls
/// ([`Stepper::advance_in_fluid`]) before it fails as a contact: each try is a full step's
/// solves, and one or two holds cover what a step's yield reaches.
const YIELD_HOLD_TRIES: usize = 4;

/// What an RL step does, decided from the shape alone ([`Stepper::plan_rl_step`]).
pub enum StepPlan {
    /// The null action: the swimmer keeps its pose and shape.
    Rest,
    /// Integrate pose and shape with these rates held.
    Advance(HeldRates),
}

/// The hinge rates of a held action: the swimmer's admissible rates for `Omega_hat a`, with
/// some hinges and vertex distances held (the `stop` rule) when `hold` is set.
pub struct HeldRates {
    swimmer: Swimmer,
    scaled: Vec<f64>,
    omega_hat: f64,
    hold: Option<ShapeHold>,
}

impl RateLaw for HeldRates {
    fn held(&self) -> &[usize] {
        self.hold.as_ref().map_or(&[], |h| h.hinges.as_slice())
    }

    fn rates(&self, _t: f64, theta: &[f64], out: &mut [f64]) {
        match &self.hold {
            None => self.swimmer.admissible_rates(theta, &self.scaled, self.omega_hat, out),
            Some(h) => self.swimmer.admissible_rates_held(theta, &self.scaled, self.omega_hat, h, out),
        }
    }
}

impl Integrator {
    /// Solves (stages) per substep.
    pub fn stages(self) -> usize {
        match self {
            Integrator::Rk2 => 2,
            Integrator::Rk4 => 4,
        }
    }
}

/// One swimmer of a group advanced together ([`advance_in_lanes`], [`advance_in_shared_fluid`]):
/// its stepper, its state and its rates.
pub struct LaneMember<'a> {
    /// The swimmer's stepper (its own solver does the per-swimmer parts of each solve).
    pub stepper: &'a mut Stepper,
    /// Its state, advanced in place (left part-way when its result is an error).
    pub state: &'a mut State,
    /// The rates it holds.
    pub law: &'a dyn RateLaw,
}

/// [`Stepper::advance`] over `duration` for up to [`LaneSolver::lanes`] swimmers at once, in
/// step: at every stage of every substep their solves run together in `lanes`. A swimmer whose
/// solve fails drops out with its error (its state part-way); the others go on. Members must
/// share one batch's settings (body plan, discretization, time stepping).
pub fn advance_in_lanes(
    group: &mut [LaneMember<'_>],
    lanes: &mut LaneSolver,
    duration: f64,
) -> Vec<Result<StepReport>> {
    let mut results: Vec<Option<Result<StepReport>>> = (0..group.len()).map(|_| None).collect();
    let Some(first) = group.first() else { return Vec::new() };
    let (steps, dt) = first.stepper.substeps(duration);
    let stages = first.stepper.time.integrator.stages();
    let mut mean_pressure: Vec<Vec<f64>> =
        group.iter().map(|m| vec![0.0; if m.stepper.record_pressure { m.stepper.pressure.len() } else { 0 }]).collect();
    let mut alive: Vec<usize> = Vec::with_capacity(group.len());
    for _ in 0..steps {
        alive.clear();
        alive.extend((0..group.len()).filter(|&i| results[i].is_none()));
        for &i in &alive {
            let m = &mut group[i];
            m.stepper.begin_substep(m.state);
        }
        for stage in 0..stages {
            let mut times = Vec::with_capacity(alive.len());
            for &i in &alive {
                let m = &mut group[i];
                times.push(m.stepper.begin_stage(stage, m.state.time, dt, m.law));
            }
            let motions = {
                let mut solvers = Vec::with_capacity(alive.len());
                let mut inputs = Vec::with_capacity(alive.len());
                let mut live = alive.iter().peekable();
                for (i, m) in group.iter_mut().enumerate() {
                    if live.peek() == Some(&&i) {
                        live.next();
                        let (solver, input) = m.stepper.stage_solve(times[solvers.len()]);
                        solvers.push(solver);
                        inputs.push(input);
                    }
                }
                lanes.solve_motions(&mut solvers, &inputs)
            };
            for (&i, motion) in alive.iter().zip(motions) {
                match motion {
                    Ok(mo) => group[i].stepper.end_stage(stage, Some(mo)),
                    Err(e) => results[i] = Some(Err(e)),
                }
            }
            alive.retain(|&i| results[i].is_none());
        }
        for &i in &alive {
            let m = &mut group[i];
            let t = m.state.time;
            m.stepper.finish_substep(m.state, t, dt, m.law.held());
            for (acc, p) in mean_pressure[i].iter_mut().zip(&m.stepper.pressure) {
                *acc += p / steps as f64;
            }
        }
    }
    results
        .into_iter()
        .zip(mean_pressure)
        .map(|(r, mean_pressure)| r.unwrap_or(Ok(StepReport::advanced(steps * stages, mean_pressure))))
        .collect()
}

/// [`Stepper::advance`] over `duration` for swimmers that share one fluid ([`SharedFluid`]):
/// at every stage of every substep their solves are one coupled solve, so each moves in the
/// others' flow, and the recorded vertex pressures include the others' forces. A swimmer
/// holding still takes zero rates (`law`) and is carried by the flow. Any failed solve fails
/// the whole group (the swimmers' motions are one solution), as do two bodies within reach at
/// a stage or at the end ([`SharedFluid::touching`] names them); the states are then part-way.
/// Members must share one batch's settings (body plan, discretization, time stepping).
pub fn advance_in_shared_fluid(
    group: &mut [LaneMember<'_>],
    shared: &mut SharedFluid,
    duration: f64,
) -> Result<Vec<StepReport>> {
    let Some(first) = group.first() else { return Ok(Vec::new()) };
    let (steps, dt) = first.stepper.substeps(duration);
    let stages = first.stepper.time.integrator.stages();
    let mut mean_pressure: Vec<Vec<f64>> =
        group.iter().map(|m| vec![0.0; if m.stepper.record_pressure { m.stepper.pressure.len() } else { 0 }]).collect();
    for _ in 0..steps {
        for m in group.iter_mut() {
            m.stepper.begin_substep(m.state);
        }
        for stage in 0..stages {
            let mut times = Vec::with_capacity(group.len());
            for m in group.iter_mut() {
                times.push(m.stepper.begin_stage(stage, m.state.time, dt, m.law));
            }
            let motions = {
                let mut solvers = Vec::with_capacity(group.len());
                let mut inputs = Vec::with_capacity(group.len());
                for (m, &t) in group.iter_mut().zip(&times) {
                    let (solver, input) = m.stepper.stage_solve(t);
                    solvers.push(solver);
                    inputs.push(input);
                }
                shared.solve_motions(&mut solvers, &inputs)?
            };
            for (m, mo) in group.iter_mut().zip(motions) {
                m.stepper.end_stage(stage, Some(mo));
            }
            if stage == 0 {
                let solvers: Vec<&Solver> = group.iter().map(|m| &m.stepper.solver).collect();
                let extra: Vec<Vec<f64>> = (0..group.len())
                    .map(|a| {
                        let mut p = vec![0.0; group[a].stepper.pressure.len()];
                        if group[a].stepper.record_pressure {
                            shared.add_neighbour_pressures(&solvers, a, &mut p);
                        }
                        p
                    })
                    .collect();
                for (m, e) in group.iter_mut().zip(extra) {
                    m.stepper.pressure.iter_mut().zip(e).for_each(|(p, q)| *p += q);
                }
            }
        }
        for (m, acc) in group.iter_mut().zip(mean_pressure.iter_mut()) {
            let t = m.state.time;
            m.stepper.finish_substep(m.state, t, dt, m.law.held());
            for (a, p) in acc.iter_mut().zip(&m.stepper.pressure) {
                *a += p / steps as f64;
            }
        }
    }
    // The step may not end with two bodies within reach either.
    {
        let states: Vec<(Pose, Vec<f64>)> = group.iter().map(|m| (m.state.pose, m.state.theta.clone())).collect();
        let views: Vec<(Pose, &[f64])> = states.iter().map(|(p, t)| (*p, t.as_slice())).collect();
        let mut solvers: Vec<&mut Solver> = group.iter_mut().map(|m| &mut m.stepper.solver).collect();
        shared.check_apart(&mut solvers, &views)?;
    }
    Ok(mean_pressure.into_iter().map(|p| StepReport::advanced(steps * stages, p)).collect())
}
