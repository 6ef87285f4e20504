//! The CPU backend: the f64 reference, one [`Stepper`] per swimmer, swimmers spread over a
//! rayon pool of a set number of threads.
//!
//! Where the CPU has the vector units ([`LaneKind::detect`]), the swimmers that advance in a
//! step do so in groups of one [`LaneSolver`]'s width, their solves side by side in SIMD lanes
//! ([`advance_in_lanes`]); the null-action rule, resting swimmers and strokes that reach a wall
//! stay with each swimmer's own stepper. Every swimmer's result is the same function of its own
//! state whichever group it falls in (lanes do not mix), so a batch's trajectories do not depend
//! on its size, on the thread count, or on which swimmers rest.
//!
//! With a shared fluid ([`BatchConfig::shared_fluid`]) consecutive groups of swimmers move in
//! one fluid ([`advance_in_shared_fluid`], one coupled solve per stage, a group per thread); a
//! swimmer whose stroke the null rule refuses holds its shape and is carried by the others'
//! flow (reported null), a stroke that would bring two bodies within reach is refused for both
//! (reported null and contact; the whole group holds still if they would meet even so), and
//! another failed solve fails its whole group.

use super::{
    Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, Failure, SolveChoice, StepOutput, check_actions,
};
use crate::error::{Error, Result, invalid};
use crate::sim::dynamics::{
    LaneMember, RateLaw, State, StepPlan, StepReport, Stepper, advance_in_lanes, advance_in_shared_fluid,
};
use crate::sim::stokes::{LaneKind, LaneSolver, SharedFluid, SolveMode, Solver};
use crate::sim::swimmer::Pose;
use rayon::prelude::*;

/// One swimmer's stepper and state.
struct Lane {
    stepper: Stepper,
    state: State,
}

impl Lane {
    /// Runs `step` on this swimmer, leaving its state as it was when the step fails.
    fn step_or_keep(
        &mut self,
        step: impl FnOnce(&mut Stepper, &mut State) -> Result<StepReport>,
    ) -> Result<StepReport> {
        let before = self.state.clone();
        let r = step(&mut self.stepper, &mut self.state);
        if r.is_err() {
            self.state = before;
        }
        r
    }
}

/// The CPU batch backend.
pub struct CpuBackend {
    cfg: BatchConfig,
    pool: rayon::ThreadPool,
    threads: usize,
    lanes: Vec<Lane>,
    flows: Vec<Option<crate::sim::stokes::flow::FlowConfig>>,
    time: f64,
    wall: Option<BatchWall>,
    obstacle: Option<BatchObstacle>,
    /// The lane kernel of the lane solves, `None`: every solve scalar.
    lane_kind: Option<LaneKind>,
    /// One lane solver per group of a step (made as needed).
    lane_solvers: Vec<LaneSolver>,
}

/// One parallel task of a lane step: a group of advancing swimmers, or one swimmer alone.
enum Task<'a> {
    Group(Vec<(usize, &'a mut Lane, crate::sim::dynamics::HeldRates)>, &'a mut LaneSolver),
    Alone(usize, &'a mut Lane, Result<StepPlan>),
}

impl CpuBackend {
    /// A backend for `cfg` on `threads` threads holding `state`.
    pub fn new(cfg: BatchConfig, threads: usize, state: &BatchState) -> Result<Self> {
        if threads == 0 || threads > 1024 {
            return Err(invalid("threads", threads, "must lie in 1..=1024"));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| invalid("threads", threads, e.to_string()))?;
        let mut backend = Self {
            cfg,
            pool,
            threads,
            lanes: Vec::new(),
            flows: Vec::new(),
            time: 0.0,
            wall: None,
            obstacle: None,
            lane_kind: LaneKind::detect(),
            lane_solvers: Vec::new(),
        };
        backend.load(state)?;
        Ok(backend)
    }

    /// The same backend with its solves in lanes of `kind` (`None`: all scalar, the reference
    /// path). The default is the widest kind the CPU runs ([`LaneKind::detect`]).
    pub fn with_lanes(mut self, kind: Option<LaneKind>) -> Result<Self> {
        if let Some(k) = kind
            && !k.supported()
        {
            return Err(invalid("lanes", k.name(), "is not supported by this CPU"));
        }
        self.lane_kind = kind;
        self.lane_solvers.clear();
        Ok(self)
    }

    /// The lane kernel in use, if any: `None` also when the settings need the scalar path
    /// (iterative solves, hard contact).
    pub fn lanes(&self) -> Option<LaneKind> {
        let kind = self.lane_kind?;
        LaneSolver::solves(self.lanes.first()?.stepper.solver()).then_some(kind)
    }

    /// One RL step with groups of `k` swimmers in one fluid each (see the module doc).
    fn step_in_shared_fluid(&mut self, k: usize, actions: &[f64]) -> Vec<Result<StepReport>> {
        let n = self.cfg.swimmer.shape_len();
        let duration = self.cfg.time.rl_step;
        let groups: Vec<Vec<Result<StepReport>>> = self.pool.install(|| {
            self.lanes
                .par_chunks_mut(k)
                .zip(actions.par_chunks(n * k))
                .enumerate()
                .map(|(g, (lanes, acts))| {
                    let plans: Vec<Result<StepPlan>> = lanes
                        .iter_mut()
                        .zip(acts.chunks(n))
                        .map(|(lane, a)| lane.stepper.plan_rl_step(&lane.state, a))
                        .collect();
                    let still = |_t: f64, _theta: &[f64], out: &mut [f64]| out.fill(0.0);
                    let starts: Vec<State> = lanes.iter().map(|l| l.state.clone()).collect();
                    // Strokes that would bring two bodies within reach are refused, as strokes
                    // into a wall: those two hold their shapes and the step is done again; if
                    // bodies still meet, the whole group holds still (no stroke, no flow).
                    let mut held = vec![false; lanes.len()];
                    let mut shared = SharedFluid::with_solve(self.cfg.shared_solve);
                    let advanced = loop {
                        let mut members: Vec<LaneMember> = lanes
                            .iter_mut()
                            .zip(&plans)
                            .zip(&held)
                            .map(|((lane, plan), &hold)| LaneMember {
                                stepper: &mut lane.stepper,
                                state: &mut lane.state,
                                law: match plan {
                                    Ok(StepPlan::Advance(law)) if !hold => law as &dyn RateLaw,
                                    _ => &still,
                                },
                            })
                            .collect();
                        let advanced = advance_in_shared_fluid(&mut members, &mut shared, duration);
                        drop(members);
                        // The swimmers that met: two bodies, or one and the wall or plate.
                        let met: Vec<usize> = match (shared.touching(), shared.at_wall()) {
                            (Some((a, b)), _) => vec![a, b],
                            (None, Some(a)) => vec![a],
                            (None, None) => Vec::new(),
                        };
                        match advanced {
                            Err(Error::Contact(_)) if !met.is_empty() && !held.iter().all(|&h| h) => {
                                for (lane, start) in lanes.iter_mut().zip(&starts) {
                                    lane.state = start.clone();
                                }
                                if met.iter().all(|&a| held[a]) {
                                    held.iter_mut().for_each(|h| *h = true);
                                } else {
                                    met.iter().for_each(|&a| held[a] = true);
                                }
                            }
                            other => break other,
                        }
                    };
                    match advanced {
                        Ok(reports) => plans
                            .into_iter()
                            .zip(reports)
                            .zip(&held)
                            .map(|((plan, rep), &hold)| match plan {
                                Ok(StepPlan::Advance(_)) if hold => Ok(StepReport { null: true, contact: true, ..rep }),
                                Ok(StepPlan::Advance(_)) => Ok(rep),
                                Ok(StepPlan::Rest) => Ok(StepReport { null: true, contact: hold, ..rep }),
                                Err(e) => Err(e),
                            })
                            .collect(),
                        Err(e) => {
                            for (lane, start) in lanes.iter_mut().zip(starts) {
                                lane.state = start;
                            }
                            // The solver numbers the group's swimmers from 0: name the batch's.
                            let (first, last) = (g * k, g * k + lanes.len() - 1);
                            let e = match e {
                                Error::Contact(m) => {
                                    Error::Contact(format!("the fluid of swimmers {first}-{last}: {m}"))
                                }
                                other => other,
                            };
                            (0..lanes.len()).map(|_| Err(e.clone())).collect()
                        }
                    }
                })
                .collect()
        });
        groups.into_iter().flatten().collect()
    }

    /// One RL step with the advancing swimmers in lane groups (see the module doc).
    fn step_in_lanes(&mut self, kind: LaneKind, actions: &[f64]) -> Result<Vec<Result<StepReport>>> {
        let n = self.cfg.swimmer.shape_len();
        let plans: Vec<Result<StepPlan>> = self.pool.install(|| {
            self.lanes
                .par_iter_mut()
                .zip(actions.par_chunks(n))
                .map(|(lane, a)| lane.stepper.plan_rl_step(&lane.state, a))
                .collect()
        });
        let w = kind.lanes();
        let advancing = plans.iter().filter(|p| matches!(p, Ok(StepPlan::Advance(_)))).count();
        while self.lane_solvers.len() < advancing.div_ceil(w) {
            self.lane_solvers.push(LaneSolver::new(self.lanes[0].stepper.solver(), kind)?);
        }
        let mut tasks: Vec<Task> = Vec::new();
        let mut solvers = self.lane_solvers.iter_mut();
        let mut group = Vec::with_capacity(w);
        for (i, (lane, plan)) in self.lanes.iter_mut().zip(plans).enumerate() {
            match plan {
                Ok(StepPlan::Advance(law)) => group.push((i, lane, law)),
                other => tasks.push(Task::Alone(i, lane, other)),
            }
            if group.len() == w {
                let solver = solvers.next().expect("a lane solver per group");
                tasks.push(Task::Group(std::mem::replace(&mut group, Vec::with_capacity(w)), solver));
            }
        }
        if !group.is_empty() {
            tasks.push(Task::Group(group, solvers.next().expect("a lane solver per group")));
        }
        let duration = self.cfg.time.rl_step;
        let done: Vec<Vec<(usize, Result<StepReport>)>> = self.pool.install(|| {
            tasks
                .into_par_iter()
                .map(|task| match task {
                    Task::Alone(i, lane, plan) => {
                        vec![(
                            i,
                            lane.step_or_keep(|stepper, state| plan.and_then(|p| stepper.execute_plan(state, &p))),
                        )]
                    }
                    Task::Group(mut group, solver) => {
                        let starts: Vec<State> = group.iter().map(|(_, lane, _)| lane.state.clone()).collect();
                        let mut members: Vec<LaneMember> = group
                            .iter_mut()
                            .map(|(_, lane, law)| LaneMember {
                                stepper: &mut lane.stepper,
                                state: &mut lane.state,
                                law: &*law,
                            })
                            .collect();
                        let advanced = advance_in_lanes(&mut members, solver, duration);
                        drop(members);
                        group
                            .into_iter()
                            .zip(starts)
                            .zip(advanced)
                            .map(|(((i, lane, _), start), r)| {
                                let a = &actions[i * n..(i + 1) * n];
                                let r = lane.stepper.finish_rl_step(&mut lane.state, &start, a, r);
                                if r.is_err() {
                                    lane.state = start;
                                }
                                (i, r)
                            })
                            .collect()
                    }
                })
                .collect()
        });
        let mut results: Vec<Option<Result<StepReport>>> = (0..self.lanes.len()).map(|_| None).collect();
        for (i, r) in done.into_iter().flatten() {
            results[i] = Some(r);
        }
        Ok(results.into_iter().map(|r| r.expect("every swimmer stepped")).collect())
    }

    /// New solvers for every lane (the iterative solves' warm starts begin again), the same
    /// states.
    fn rebuild(&mut self, wall: Option<BatchWall>, obstacle: Option<BatchObstacle>) -> Result<()> {
        let steppers =
            self.flows.iter().map(|&f| Self::lane(&self.cfg, wall, obstacle, f)).collect::<Result<Vec<_>>>()?;
        for (lane, stepper) in self.lanes.iter_mut().zip(steppers) {
            lane.stepper = stepper;
        }
        Ok(())
    }

    /// The same backend with every swimmer above `wall` ([`Backend::set_wall`]).
    pub fn with_wall(mut self, wall: Option<BatchWall>) -> Result<Self> {
        self.set_wall(wall)?;
        Ok(self)
    }

    /// The stepper of one swimmer of `cfg` (with the wall, obstacle and flow given).
    pub(crate) fn lane(
        cfg: &BatchConfig,
        wall: Option<BatchWall>,
        obstacle: Option<BatchObstacle>,
        flow: Option<crate::sim::stokes::flow::FlowConfig>,
    ) -> Result<Stepper> {
        let mode = match cfg.solve {
            SolveChoice::Direct => SolveMode::Fast,
            SolveChoice::Gmres(g) => SolveMode::Gmres(g),
        };
        let mut solver =
            Solver::new(cfg.swimmer, &cfg.discretization, cfg.mu)?.with_medium(cfg.medium)?.with_mode(mode);
        if let Some(w) = wall {
            solver = solver.with_wall(w.wall, w.steric)?;
        }
        if let Some(o) = obstacle {
            solver = solver.with_obstacle(o.plate, o.steric, o.hydrodynamics)?;
        }
        let mut stepper = Stepper::new(solver, cfg.time, cfg.bounds()?, cfg.omega_hat)?
            .with_null_rule(cfg.null_rule)?
            .record_pressure(true);
        if let Some(f) = flow {
            stepper = stepper.with_flow(Box::new(f));
        }
        Ok(stepper)
    }
}

impl Backend for CpuBackend {
    fn set_swimmer(&mut self, i: usize, pose: &[f64], theta: &[f64]) -> Result<()> {
        let n = self.lanes.len();
        let hinges = self.cfg.swimmer.shape_len();
        let lane = self.lanes.get_mut(i).ok_or_else(|| invalid("swimmer", i, format!("the batch has {n} swimmers")))?;
        crate::error::check_len("pose", pose, 3)?;
        crate::error::check_len("theta", theta, hinges)?;
        crate::error::check_finite("pose", pose)?;
        crate::error::check_finite("theta", theta)?;
        lane.state.pose = Pose { x: pose[0], y: pose[1], heading: pose[2] };
        lane.state.theta = theta.to_vec();
        Ok(())
    }

    fn inject_state_fault(&mut self, i: usize) -> Result<()> {
        let n = self.lanes.len();
        let lane = self.lanes.get_mut(i).ok_or_else(|| invalid("fault", i, format!("the batch has {n} swimmers")))?;
        lane.state.pose.x = f64::NAN;
        Ok(())
    }

    fn describe(&self) -> String {
        let lanes = self.lanes().map_or_else(|| "scalar".to_string(), |k| format!("{} lanes", k.name()));
        format!("cpu ({} thread{}, {lanes})", self.threads, if self.threads == 1 { "" } else { "s" })
    }

    fn load(&mut self, state: &BatchState) -> Result<()> {
        state.validate(&self.cfg)?;
        if let Some(k) = self.cfg.shared_fluid
            && (k == 0 || !state.len().is_multiple_of(k))
        {
            return Err(invalid(
                "shared_fluid.group",
                k,
                format!("must divide the batch of {} swimmers (groups of swimmers share a fluid)", state.len()),
            ));
        }
        let n = self.cfg.swimmer.shape_len();
        let mut lanes = Vec::with_capacity(state.len());
        for i in 0..state.len() {
            let p = &state.pose[3 * i..3 * i + 3];
            lanes.push(Lane {
                stepper: Self::lane(&self.cfg, self.wall, self.obstacle, state.flow[i])?,
                state: State {
                    pose: Pose { x: p[0], y: p[1], heading: p[2] },
                    theta: state.theta[n * i..n * (i + 1)].to_vec(),
                    time: state.time,
                },
            });
        }
        self.lanes = lanes;
        self.flows = state.flow.clone();
        self.time = state.time;
        Ok(())
    }

    fn state(&self) -> Result<BatchState> {
        let mut out = BatchState {
            pose: Vec::with_capacity(3 * self.lanes.len()),
            theta: Vec::with_capacity(self.cfg.swimmer.shape_len() * self.lanes.len()),
            flow: Vec::new(),
            time: self.time,
        };
        for l in &self.lanes {
            out.pose.extend([l.state.pose.x, l.state.pose.y, l.state.pose.heading]);
            out.theta.extend_from_slice(&l.state.theta);
        }
        out.flow = self.flows.clone();
        Ok(out)
    }

    fn step(&mut self, actions: &[f64]) -> Result<StepOutput> {
        let n = self.cfg.swimmer.shape_len();
        let b = self.lanes.len();
        check_actions(actions, b, n)?;
        let results: Vec<std::result::Result<StepReport, Error>> = match (self.cfg.shared_fluid, self.lanes()) {
            (Some(k), _) => self.step_in_shared_fluid(k, actions),
            (None, Some(kind)) => self.step_in_lanes(kind, actions)?,
            (None, None) => self.pool.install(|| {
                self.lanes
                    .par_iter_mut()
                    .zip(actions.par_chunks(n))
                    .map(|(lane, a)| lane.step_or_keep(|stepper, state| stepper.rl_step(state, a)))
                    .collect()
            }),
        };
        let vertices = self.cfg.swimmer.vertices_count();
        let mut out = StepOutput {
            null: vec![false; b],
            contact: vec![false; b],
            mean_pressure: vec![0.0; b * vertices],
            iterations: vec![0; b],
            max_residual: vec![0.0; b],
            failures: Vec::new(),
            substeps: 0,
            pose: Vec::with_capacity(3 * b),
            theta: Vec::with_capacity(n * b),
        };
        let (substeps, _) = self.cfg.time.substeps(self.cfg.swimmer.topology(), self.cfg.time.rl_step);
        for (i, r) in results.into_iter().enumerate() {
            match r {
                Ok(rep) => {
                    out.null[i] = rep.null;
                    out.contact[i] = rep.contact;
                    out.mean_pressure[i * vertices..(i + 1) * vertices].copy_from_slice(&rep.mean_pressure);
                    out.iterations[i] = rep.iterations as u32;
                    out.max_residual[i] = rep.max_residual;
                    out.substeps += substeps;
                }
                Err(e) => out.failures.push(Failure { index: i, residual: f64::NAN, reason: e.to_string() }),
            }
        }
        self.time += self.cfg.time.rl_step;
        for l in &mut self.lanes {
            l.state.time = self.time;
            out.pose.extend([l.state.pose.x, l.state.pose.y, l.state.pose.heading]);
            out.theta.extend_from_slice(&l.state.theta);
        }
        Ok(out)
    }

    fn set_wall(&mut self, wall: Option<BatchWall>) -> Result<()> {
        if let Some(w) = &wall {
            w.validate()?;
        }
        // New solvers (the iterative solves' warm starts begin again), the same states.
        self.rebuild(wall, self.obstacle)?;
        self.wall = wall;
        Ok(())
    }

    fn set_obstacle(&mut self, obstacle: Option<BatchObstacle>) -> Result<()> {
        if let Some(o) = &obstacle {
            o.validate()?;
        }
        self.rebuild(self.wall, obstacle)?;
        self.obstacle = obstacle;
        Ok(())
    }

    fn obstacle(&self) -> Option<BatchObstacle> {
        self.obstacle
    }

    fn wall(&self) -> Option<BatchWall> {
        self.wall
    }
}
