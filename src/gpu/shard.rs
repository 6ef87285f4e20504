//! One shard of the GPU backend: the buffers, bind groups and kernels' dispatches of up to one
//! storage binding's worth of swimmers (see [`super::GpuBackend`], which holds the shards).

use super::buffers::{self, Buffers};
use super::context::GpuContext;
use super::layout::{
    FLAG_CONTACT, FLAG_FAILED, FLAG_ITERATIONS, FLAG_NULL, FLAG_PLANNED, FLAG_PUSHED, FLAGS_LEN, Layout,
    PLAN_HELD_WORDS, Params,
};
use super::pipelines::{KernelOptions, Pipelines, Solves, StepPlan};
use super::{DebugBuffer, GpuSolve, flag, lose_device_at, params, plan_len, plans_strokes};
use crate::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, Failure, StepOutput, check_actions};
use crate::error::{Result, invalid};
use crate::sim::dynamics::{AtBound, AtContact, RateLaw};
use crate::sim::stokes::Discretization;
use crate::sim::stokes::flow::FlowConfig;
use std::sync::Arc;

/// Up to one storage binding's worth of swimmers on the GPU.
pub(super) struct Shard {
    ctx: Arc<GpuContext>,
    cfg: BatchConfig,
    solve: GpuSolve,
    layout: Layout,
    batch: usize,
    substeps: usize,
    buffers: Buffers,
    bind_groups: [wgpu::BindGroup; 2],
    pipelines: Arc<Pipelines>,
    flows: Vec<Option<FlowConfig>>,
    time: f64,
    /// The uniform parameters of stage 0 (stage 1 differs in `stage` only).
    params: Params,
    wall: Option<BatchWall>,
    obstacle: Option<BatchObstacle>,
    /// RL steps taken, and the fault hook's step at which the device is destroyed.
    steps: u64,
    lose_device_at: Option<u64>,
    /// With the `stop` bound rule or the `yield` contact rule: the CPU stepper that plans, in
    /// f64, the held stroke of a swimmer whose action the shape check refused, or the slower
    /// stroke of one refused at a wall (shape only, it never solves).
    planner: Option<crate::sim::dynamics::Stepper>,
    /// The actions of the step in flight (the planner's input).
    actions: Vec<f64>,
    /// With `yield`: where the solver's warm starts wait while strokes are retried.
    warm_starts: Option<wgpu::Buffer>,
    /// With `comply`: the CPU stepper (f64, this shard's wall and plate) that steps again the
    /// swimmers a wall pushed ([`Self::comply_on_the_cpu`]); built when first needed, dropped
    /// when the wall or the plate changes.
    referee: Option<crate::sim::dynamics::Stepper>,
    /// Swimmer-steps the referee took.
    refereed: u64,
    /// In one fluid: the CPU backend (f64, one fluid's swimmers, this shard's wall and plate)
    /// that steps a fluid again whose bodies met ([`Self::step_fluid_on_the_cpu`]); built when
    /// first needed, dropped when the wall or the plate changes.
    fluid_referee: Option<crate::batch::CpuBackend>,
}

/// The f64 stepper state of a swimmer's f32 state block `y` (pose, then angles) at `time`.
fn state_of(y: &[f32], time: f64) -> crate::sim::dynamics::State {
    let pose = crate::sim::swimmer::Pose { x: f64::from(y[0]), y: f64::from(y[1]), heading: f64::from(y[2]) };
    crate::sim::dynamics::State { pose, theta: y[3..].iter().map(|&v| f64::from(v)).collect(), time }
}

/// What every shard of a backend shares: the kernels compiled once and their bindings'
/// layout.
pub(super) struct Kernels {
    pub bind_group_layout: wgpu::BindGroupLayout,
    pub pipelines: Arc<Pipelines>,
}

impl Kernels {
    /// Compiles every kernel on `ctx`'s device with `options`.
    pub fn new(ctx: &GpuContext, options: KernelOptions) -> Result<Self> {
        ctx.checked("compiling the GPU kernels", || {
            let bind_group_layout = Buffers::bind_group_layout(&ctx.device);
            let pipelines = Arc::new(Pipelines::new(&ctx.device, &bind_group_layout, options));
            Self { bind_group_layout, pipelines }
        })
    }
}

impl Shard {
    /// A shard for `cfg` holding `state` (checked to fit one storage binding), running the
    /// `kernels`; the iterative solve is set by `solve`.
    pub fn new(
        ctx: Arc<GpuContext>,
        cfg: BatchConfig,
        solve: GpuSolve,
        state: &BatchState,
        kernels: &Kernels,
    ) -> Result<Self> {
        params::check_supported(&cfg, &solve)?;
        let disc = Discretization::new(&cfg.swimmer, &cfg.discretization)?;
        let layout = params::layout_of(&cfg, &solve, &disc)?;
        let batch = state.len();
        let (substeps, _) = params::substeps_of(&cfg);
        let yields = cfg.null_rule.at_contact == AtContact::Yield;
        let planner =
            if plans_strokes(&cfg) { Some(crate::batch::CpuBackend::lane(&cfg, None, None, None)?) } else { None };
        let plan = plan_len(&cfg);
        buffers::check_fits(&ctx, &layout, batch, plan)?;
        let base = Params::for_batch(&cfg, &solve, &disc, &layout, batch)?;
        let device = &ctx.device;
        let (buffers, bind_groups, warm_starts) = ctx.checked("setting up the GPU backend", || {
            let buffers = Buffers::new(device, &layout, batch, plan, &base, &disc);
            let bind_groups = buffers.bind_groups(device, &kernels.bind_group_layout);
            let warm_starts = yields.then(|| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("warm starts"),
                    size: buffers.vecs.size(),
                    usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            });
            (buffers, bind_groups, warm_starts)
        })?;
        let mut shard = Self {
            ctx,
            cfg,
            solve,
            layout,
            batch,
            substeps,
            buffers,
            bind_groups,
            pipelines: kernels.pipelines.clone(),
            flows: Vec::new(),
            time: 0.0,
            params: base,
            wall: None,
            obstacle: None,
            steps: 0,
            lose_device_at: lose_device_at()?,
            planner,
            actions: Vec::new(),
            warm_starts,
            referee: None,
            refereed: 0,
            fluid_referee: None,
        };
        shard.load(state)?;
        Ok(shard)
    }

    /// Swimmers in this shard.
    pub fn len(&self) -> usize {
        self.batch
    }

    /// Reads back a whole device buffer (diagnostics and the kernel parity tests).
    pub fn read_buffer(&self, which: DebugBuffer) -> Result<Vec<f32>> {
        self.buffers.read_debug(&self.ctx, &self.layout, self.batch, which)
    }

    /// Per swimmer the [`FLAGS_LEN`] flags of the current step (see
    /// [`super::GpuBackend::flags`]).
    pub fn flags(&self) -> Result<Vec<u32>> {
        self.buffers.read_swu(&self.ctx, self.batch)
    }

    /// The buffer layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Encodes and runs the kernels of one RL step, or with `first_solve` just the first stage
    /// of the first substep (what the kernel parity tests inspect). With the `stop` rule the
    /// shape check is submitted alone first and the strokes it refused are planned on the host
    /// ([`Self::plan_held_strokes`]) before the substeps run.
    fn run(&mut self, actions: &[f64], first_solve: bool) -> Result<()> {
        // Hinge rates and strain rates have bounds of their own (Swimmer::scale_action).
        let sw = self.cfg.swimmer;
        let scaled: Vec<f32> = actions
            .chunks(self.layout.shape)
            .flat_map(|a| sw.scaled_action(a, self.cfg.omega_hat))
            .map(|r| r as f32)
            .collect();
        self.ctx.queue.write_buffer(&self.buffers.act, 0, bytemuck::cast_slice(&scaled));
        let solves = if first_solve { Solves::First } else { Solves::All };
        if self.cfg.null_rule.at_bound == AtBound::Stop {
            self.submit(true, Solves::None);
            self.plan_held_strokes(actions)?;
            self.submit(false, solves);
        } else {
            self.submit(true, solves);
        }
        Ok(())
    }

    /// Records and submits a part of an RL step: the shape check (with `shape`), then `solves`.
    fn submit(&self, shape: bool, solves: Solves) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass =
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("rl step"), timestamp_writes: None });
            let plan = StepPlan {
                batch: self.batch,
                substeps: self.substeps,
                cycles: self.solve.cycles,
                plate: self.obstacle.is_some(),
                hard_contact: self.layout.hard_contact,
                sweeps: if self.layout.group > 1 { self.solve.sweeps } else { 0 },
                shape,
                solves,
            };
            self.pipelines.record_step(&mut pass, &self.bind_groups, &plan);
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    /// The `stop` rule on the GPU: every swimmer whose stroke the shape check refused is
    /// planned by the CPU's stepper in f64 from its state at the step's start (the rule's
    /// held hinges and vertex distances, the other rates projected onto what is left); a
    /// stroke it can hold gets its stage rates written into the stroke plan and its flags set
    /// to planned and not null, so that `prepare` takes them. The shape is kinematic, so the
    /// host's shape path is the device's, up to f32 rounding; a stroke the f64 check finds
    /// admissible after all is planned as it is.
    fn plan_held_strokes(&mut self, actions: &[f64]) -> Result<()> {
        let Some(planner) = self.planner.as_mut() else { return Ok(()) };
        let swu = self.buffers.read_swu(&self.ctx, self.batch)?;
        let refused: Vec<usize> = (0..self.batch).filter(|&b| flag(&swu, b, FLAG_NULL) == 1).collect();
        if refused.is_empty() {
            return Ok(());
        }
        let sw = self.buffers.read_sw(&self.ctx, &self.layout, self.batch)?;
        let (l, n) = (self.layout, self.layout.shape);
        for b in refused {
            let state = state_of(&sw[b * l.sw_stride() + l.y0()..][..l.state_len()], self.time);
            let action = &actions[b * n..(b + 1) * n];
            let crate::sim::dynamics::StepPlan::Advance(law) = planner.plan_rl_step(&state, action)? else {
                continue;
            };
            let rates = planner.shape_path_rates(&state, self.cfg.time.rl_step, &law);
            let at = self.batch * n + b * plan_len(&self.cfg);
            write_plan(&self.ctx, &self.buffers.act, at, n, &rates, law.held());
            let mut flags = [0u32; FLAGS_LEN as usize];
            flags[FLAG_PLANNED as usize] = 1;
            let at = b * FLAGS_LEN as usize;
            self.ctx.queue.write_buffer(&self.buffers.swu, (4 * at) as u64, bytemuck::cast_slice(&flags));
        }
        Ok(())
    }

    /// Submits the kernels of one RL step under `actions` (the shard's own) without waiting
    /// for them; [`Self::collect`] reads the step back.
    pub fn launch(&mut self, actions: &[f64]) -> Result<()> {
        check_actions(actions, self.batch, self.layout.shape)?;
        self.steps += 1;
        if self.lose_device_at == Some(self.steps) {
            self.ctx.device.destroy();
        }
        self.actions = actions.to_vec();
        self.run(actions, false)
    }

    /// Waits for the step [`Self::launch`] submitted and reads it back: the new state, the
    /// flags and pressures, with the host's checks of contact at the step's end.
    pub fn collect(&mut self) -> Result<StepOutput> {
        let sw = self.buffers.read_sw(&self.ctx, &self.layout, self.batch)?;
        let swu = self.buffers.read_swu(&self.ctx, self.batch)?;
        if self.layout.group > 1 {
            return self.collect_in_fluids(&sw, &swu);
        }
        let l = self.layout;
        let mut out = self.empty_output();
        let mut put_back = Vec::new();
        // The swimmers whose stroke was refused at a wall or the plate.
        let mut refused = Vec::new();
        for b in 0..self.batch {
            let o = b * l.sw_stride();
            let y0 = o + l.y0();
            self.read_swimmer(&mut out, b, &sw, &swu);
            out.null[b] = flag(&swu, b, FLAG_NULL) == 1;
            let failed = flag(&swu, b, FLAG_FAILED) == 1;
            let res = out.max_residual[b];
            let contact = failed && flag(&swu, b, FLAG_CONTACT) == 1;
            let touching = if contact {
                self.touches_wall(&out.pose[3 * b..3 * b + 3], &out.theta[b * l.shape..(b + 1) * l.shape])
            } else {
                None
            };
            if contact && touching.is_none() {
                // The stroke would have reached the wall or the plate: refused as on the CPU,
                // but the swimmer (put back where the step began) rests, where the CPU lets it
                // drift rigidly under the contact force and the flow for the step.
                out.null[b] = true;
                out.contact[b] = true;
                refused.push(b);
            } else if let Some(why) = touching {
                // As the CPU's Contact error for a body at the wall or in the plate when the
                // step began.
                out.failures.push(Failure { index: b, residual: f64::NAN, reason: format!("{why} (GPU)") });
            } else if failed {
                out.failures.push(Failure {
                    index: b,
                    residual: res,
                    reason: format!(
                        "GPU solve reached relative residual {res:.3e} (tolerance {:.1e}) or a non-finite motion",
                        self.solve.tolerance
                    ),
                });
            } else if (self.obstacle.is_some() || self.wall.is_some())
                && self.touches_wall(&out.pose[3 * b..3 * b + 3], &out.theta[b * l.shape..(b + 1) * l.shape]).is_some()
            {
                // With a wall or the plate the step's end is checked too, as the CPU's `advance_in_fluid`
                // does (the end of the last substep is no stage's start, so no kernel saw it):
                // refused, and put back where the step began (`ystart`) to rest there.
                let start = o + l.ystart();
                let y = &sw[start..start + l.state_len()];
                out.pose[3 * b..3 * b + 3].copy_from_slice(&[f64::from(y[0]), f64::from(y[1]), f64::from(y[2])]);
                for (t, &v) in out.theta[b * l.shape..(b + 1) * l.shape].iter_mut().zip(&y[3..]) {
                    *t = f64::from(v);
                }
                (out.null[b], out.contact[b]) = (true, true);
                put_back.push((y0, y.to_vec()));
                refused.push(b);
            } else {
                out.substeps += self.substeps;
            }
        }
        for (y0, y) in put_back {
            self.ctx.queue.write_buffer(&self.buffers.sw, (4 * y0) as u64, bytemuck::cast_slice(&y));
        }
        if self.cfg.null_rule.at_contact == AtContact::Yield && !refused.is_empty() {
            self.yield_at_walls(&mut out, refused, &sw, &swu)?;
        }
        if self.cfg.null_rule.at_contact == AtContact::Comply {
            self.comply_on_the_cpu(&mut out, &sw, &swu)?;
        }
        self.time += self.cfg.time.rl_step;
        Ok(out)
    }

    /// The `comply` contact rule: the kernels run the step under hard contact (`constrain`),
    /// which is `comply` for every swimmer no wall pushes; a swimmer whose contacts closed in
    /// on a wall in some stage ([`FLAG_PUSHED`]) or whose stroke was refused at a wall is
    /// stepped again by the CPU's stepper in f64 from where the step began (the f32 state),
    /// under `comply`, whose hinges may yield to the walls, and its outcome replaces the
    /// GPU's (on the device too). Swimmers failed for a body already at a wall, or for a solve,
    /// keep the GPU's verdict.
    fn comply_on_the_cpu(&mut self, out: &mut StepOutput, sw: &[f32], swu: &[u32]) -> Result<()> {
        let (l, n, v) = (self.layout, self.layout.shape, self.layout.vertices);
        let failed: Vec<usize> = out.failures.iter().map(|f| f.index).collect();
        let pushed: Vec<usize> = (0..self.batch)
            .filter(|&b| (flag(swu, b, FLAG_PUSHED) == 1 || out.contact[b]) && !failed.contains(&b))
            .collect();
        if pushed.is_empty() {
            return Ok(());
        }
        // Taken out while the loop writes its outcomes into the shard, put back after.
        let mut referee = match self.referee.take() {
            Some(r) => r,
            None => crate::batch::CpuBackend::lane(&self.cfg, self.wall, self.obstacle, None)?,
        };
        for b in pushed {
            let start = b * l.sw_stride() + l.ystart();
            let begun = &sw[start..start + l.state_len()];
            let mut state = state_of(begun, self.time);
            let flow = self.flows.get(b).cloned().flatten();
            referee.set_flow(flow.map(|f| Box::new(f) as Box<dyn crate::sim::stokes::flow::AmbientFlow>));
            // The GPU counted the substeps of a step it did not refuse.
            if !out.contact[b] {
                out.substeps -= self.substeps;
            }
            match referee.rl_step(&mut state, &self.actions[b * n..(b + 1) * n]) {
                Ok(rep) => {
                    out.null[b] = rep.null;
                    out.contact[b] = rep.contact;
                    out.iterations[b] = rep.iterations as u32;
                    out.max_residual[b] = rep.max_residual;
                    out.mean_pressure[b * v..(b + 1) * v].copy_from_slice(&rep.mean_pressure);
                    if !rep.null {
                        out.substeps += self.substeps;
                    }
                }
                Err(e) => {
                    // As the CPU: the swimmer stays where the step began.
                    state = state_of(begun, self.time);
                    out.failures.push(Failure { index: b, residual: f64::NAN, reason: e.to_string() });
                }
            }
            self.put_cpu_state(out, b, &[state.pose.x, state.pose.y, state.pose.heading], &state.theta);
        }
        self.referee = Some(referee);
        out.failures.sort_by_key(|f| f.index);
        Ok(())
    }

    /// Swimmer-steps that the CPU stepped again: under `comply` (see
    /// [`Self::comply_on_the_cpu`]) and in fluids whose bodies met
    /// ([`Self::step_fluid_on_the_cpu`]).
    pub fn refereed(&self) -> u64 {
        self.refereed
    }

    /// Puts swimmer `b`'s state from a step the CPU took again (`pose`, shape `theta`, f64)
    /// into `out` and, as f32, onto the device, and counts the swimmer-step as refereed.
    fn put_cpu_state(&mut self, out: &mut StepOutput, b: usize, pose: &[f64], theta: &[f64]) {
        let (l, n) = (self.layout, self.layout.shape);
        out.pose[3 * b..3 * b + 3].copy_from_slice(pose);
        out.theta[b * n..(b + 1) * n].copy_from_slice(theta);
        let y: Vec<f32> = pose.iter().chain(theta).map(|&x| x as f32).collect();
        let y0 = b * l.sw_stride() + l.y0();
        self.ctx.queue.write_buffer(&self.buffers.sw, (4 * y0) as u64, bytemuck::cast_slice(&y));
        self.refereed += 1;
    }

    /// A step's output for this shard before anything is read into it.
    fn empty_output(&self) -> StepOutput {
        let (l, b) = (self.layout, self.batch);
        StepOutput {
            null: vec![false; b],
            contact: vec![false; b],
            mean_pressure: vec![0.0; b * l.vertices],
            iterations: vec![0; b],
            max_residual: vec![0.0; b],
            failures: Vec::new(),
            substeps: 0,
            pose: vec![0.0; 3 * b],
            theta: vec![0.0; l.shape * b],
        }
    }

    /// [`Self::collect`] for swimmers in fluids of `layout.group`: the kernels stepped every
    /// fluid with its members coupled (`couple.wgsl`); a fluid in which some member failed
    /// (its bodies came within reach, one met the wall or the plate, or the coupled solve
    /// missed its tolerance), or whose step ends with bodies that may be within reach or at a
    /// wall, is stepped again by the CPU ([`Self::step_fluid_on_the_cpu`]), whose rule for
    /// meeting bodies (hold those two, then the whole fluid) and direct coupled solve decide.
    fn collect_in_fluids(&mut self, sw: &[f32], swu: &[u32]) -> Result<StepOutput> {
        let k = self.layout.group;
        let mut out = self.empty_output();
        for b in 0..self.batch {
            self.read_swimmer(&mut out, b, sw, swu);
            out.null[b] = flag(swu, b, FLAG_NULL) == 1;
        }
        let mut again = Vec::new();
        for g in 0..self.batch / k {
            let members = g * k..(g + 1) * k;
            let failed = members.clone().any(|b| flag(swu, b, FLAG_FAILED) == 1);
            if failed || self.may_meet(&out, members) {
                again.push(g);
            } else {
                out.substeps += k * self.substeps;
            }
        }
        for g in again {
            self.step_fluid_on_the_cpu(&mut out, g, sw)?;
        }
        self.time += self.cfg.time.rl_step;
        Ok(out)
    }

    /// Whether the members' states in `out` may have two bodies within the CPU's reach (two
    /// force-point spacings) or one at the wall or in the plate. The bodies are compared link
    /// by link: force points lie on the links, so two links farther apart than the reach keep
    /// their force points apart, and a pair that is not is left to the CPU's exact check.
    fn may_meet(&self, out: &StepOutput, members: std::ops::Range<usize>) -> bool {
        let n = self.layout.shape;
        let sw = self.cfg.swimmer;
        let reach2 = f64::from(self.params.touch_reach2);
        let mut bodies = Vec::with_capacity(members.len());
        for b in members {
            let (pose, theta) = (&out.pose[3 * b..3 * b + 3], &out.theta[b * n..(b + 1) * n]);
            if self.touches_wall(pose, theta).is_some() {
                return true;
            }
            let pose = crate::sim::swimmer::Pose { x: pose[0], y: pose[1], heading: pose[2] };
            let v = sw.vertices(pose, theta);
            bodies.push((0..sw.links()).map(|k| (v[sw.link_start(k)], v[sw.link_end(k)])).collect::<Vec<_>>());
        }
        bodies.iter().enumerate().any(|(a, la)| {
            bodies[a + 1..]
                .iter()
                .any(|lb| la.iter().any(|&(p, q)| lb.iter().any(|&(r, t)| segment_distance2(p, q, r, t) < reach2)))
        })
    }

    /// Steps fluid `g` of this shard again on the CPU from where the step began (the f32
    /// states at its start, in f64) and writes the outcome over the GPU's: states (on the
    /// device too), null and contact flags, pressures, iterations and failures.
    fn step_fluid_on_the_cpu(&mut self, out: &mut StepOutput, g: usize, sw: &[f32]) -> Result<()> {
        let (l, n, v, k) = (self.layout, self.layout.shape, self.layout.vertices, self.layout.group);
        let members = g * k..(g + 1) * k;
        let mut start = BatchState::empty();
        start.time = self.time;
        for b in members.clone() {
            let at = b * l.sw_stride() + l.ystart();
            let begun = state_of(&sw[at..at + l.state_len()], self.time);
            start.pose.extend([begun.pose.x, begun.pose.y, begun.pose.heading]);
            start.theta.extend(begun.theta);
            start.flow.push(self.flows.get(b).cloned().flatten());
        }
        let referee = match self.fluid_referee.as_mut() {
            Some(r) => {
                r.load(&start)?;
                r
            }
            None => {
                let mut r = crate::batch::CpuBackend::new(self.cfg, 1, &start)?.with_wall(self.wall)?;
                r.set_obstacle(self.obstacle)?;
                self.fluid_referee.insert(r)
            }
        };
        let step = referee.step(&self.actions[g * k * n..(g + 1) * k * n])?;
        out.substeps += step.substeps;
        out.failures.retain(|f| !members.contains(&f.index));
        for (i, b) in members.enumerate() {
            out.null[b] = step.null[i];
            out.contact[b] = step.contact[i];
            out.iterations[b] = step.iterations[i];
            out.max_residual[b] = step.max_residual[i];
            out.mean_pressure[b * v..(b + 1) * v].copy_from_slice(&step.mean_pressure[i * v..(i + 1) * v]);
            self.put_cpu_state(out, b, &step.pose[3 * i..3 * i + 3], &step.theta[i * n..(i + 1) * n]);
        }
        for f in step.failures {
            out.failures.push(Failure { index: g * k + f.index, ..f });
        }
        out.failures.sort_by_key(|f| f.index);
        Ok(())
    }

    /// Swimmer `b`'s pose, angles, GMRES iterations, largest residual and mean vertex
    /// pressures from the read-backs `sw` and `swu` into `out`.
    fn read_swimmer(&self, out: &mut StepOutput, b: usize, sw: &[f32], swu: &[u32]) {
        let (l, n, v) = (self.layout, self.layout.shape, self.layout.vertices);
        let o = b * l.sw_stride();
        let y = &sw[o + l.y0()..][..l.state_len()];
        for (t, &x) in out.pose[3 * b..3 * b + 3].iter_mut().chain(&mut out.theta[b * n..(b + 1) * n]).zip(y) {
            *t = f64::from(x);
        }
        out.iterations[b] = flag(swu, b, FLAG_ITERATIONS);
        out.max_residual[b] = f64::from(sw[o + l.residual_max()]);
        for (p, &x) in out.mean_pressure[b * v..(b + 1) * v].iter_mut().zip(&sw[o + l.pressure()..]) {
            *p = f64::from(x);
        }
    }

    /// The `yield` contact rule, as the CPU's: the strokes refused at a wall or the plate are
    /// swum again from the step's start at 1/2 and then 1/4 of their rates (the planner's
    /// shape path under the slower law, in the stroke plan), and stay refused only if the
    /// slowest still reaches it. The other swimmers are held out of the retries (flagged
    /// failed, so no kernel moves them) and get back their flags and the solver's warm starts
    /// (copied aside on the device), so their step is the one already read into `out`; `sw` and
    /// `swu` are that first read-back.
    fn yield_at_walls(&mut self, out: &mut StepOutput, mut refused: Vec<usize>, sw: &[f32], swu: &[u32]) -> Result<()> {
        let (l, n, v) = (self.layout, self.layout.shape, self.layout.vertices);
        let Some(warm_starts) = self.warm_starts.as_ref() else { return Ok(()) };
        let mut copy = self.ctx.device.create_command_encoder(&Default::default());
        copy.copy_buffer_to_buffer(&self.buffers.vecs, 0, warm_starts, 0, self.buffers.vecs.size());
        self.ctx.queue.submit([copy.finish()]);
        for factor in [0.5, 0.25] {
            let Some(planner) = self.planner.as_mut() else { break };
            // Everyone held still but the swimmers retried.
            let mut flags = swu.to_vec();
            for b in 0..self.batch {
                flags[b * FLAGS_LEN as usize + FLAG_FAILED as usize] = 1;
            }
            for &b in &refused {
                let start = b * l.sw_stride() + l.ystart();
                let y = &sw[start..start + l.state_len()];
                let state = state_of(y, self.time);
                let crate::sim::dynamics::StepPlan::Advance(law) =
                    planner.plan_rl_step(&state, &self.actions[b * n..(b + 1) * n])?
                else {
                    continue;
                };
                let slower = |t: f64, theta: &[f64], out: &mut [f64]| {
                    law.rates(t, theta, out);
                    out.iter_mut().for_each(|r| *r *= factor);
                };
                let rates = planner.shape_path_rates(&state, self.cfg.time.rl_step, &slower);
                let at = self.batch * n + b * plan_len(&self.cfg);
                write_plan(&self.ctx, &self.buffers.act, at, n, &rates, law.held());
                let f = &mut flags[b * FLAGS_LEN as usize..(b + 1) * FLAGS_LEN as usize];
                f.fill(0);
                f[FLAG_PLANNED as usize] = 1;
                // The step's start, with fresh pressure and residual accumulators.
                let y0 = b * l.sw_stride() + l.y0();
                self.ctx.queue.write_buffer(&self.buffers.sw, (4 * y0) as u64, bytemuck::cast_slice(y));
                let acc = b * l.sw_stride() + l.pressure();
                self.ctx.queue.write_buffer(
                    &self.buffers.sw,
                    (4 * acc) as u64,
                    bytemuck::cast_slice(&vec![0f32; v + 2]),
                );
            }
            self.ctx.queue.write_buffer(&self.buffers.swu, 0, bytemuck::cast_slice(&flags));
            self.submit(false, Solves::All);
            let again = self.buffers.read_sw(&self.ctx, &l, self.batch)?;
            let flags_again = self.buffers.read_swu(&self.ctx, self.batch)?;
            let mut still = Vec::new();
            for &b in &refused {
                let o = b * l.sw_stride();
                let y0 = o + l.y0();
                let end = state_of(&again[y0..][..l.state_len()], self.time);
                let pose = [end.pose.x, end.pose.y, end.pose.heading];
                let planned = flag(&flags_again, b, FLAG_PLANNED) == 1;
                let failed = flag(&flags_again, b, FLAG_FAILED) == 1;
                if !planned || failed || self.touches_wall(&pose, &end.theta).is_some() {
                    // Refused again (or the plan rests): back to the step's start.
                    let start = o + l.ystart();
                    self.ctx.queue.write_buffer(
                        &self.buffers.sw,
                        (4 * y0) as u64,
                        bytemuck::cast_slice(&sw[start..start + l.state_len()]),
                    );
                    still.push(b);
                    continue;
                }
                self.read_swimmer(out, b, &again, &flags_again);
                (out.null[b], out.contact[b]) = (false, true);
                out.substeps += self.substeps;
            }
            // The retried swimmers' warm starts are kept, everyone else's restored.
            let mut copy = self.ctx.device.create_command_encoder(&Default::default());
            let stride = (4 * l.vec_stride()) as u64;
            for &b in &refused {
                copy.copy_buffer_to_buffer(
                    &self.buffers.vecs,
                    b as u64 * stride,
                    warm_starts,
                    b as u64 * stride,
                    stride,
                );
            }
            copy.copy_buffer_to_buffer(warm_starts, 0, &self.buffers.vecs, 0, self.buffers.vecs.size());
            self.ctx.queue.submit([copy.finish()]);
            refused = still;
            if refused.is_empty() {
                break;
            }
        }
        // The flags as the step left them, the retried swimmers' as their retry did.
        let mut flags = swu.to_vec();
        let last = self.buffers.read_swu(&self.ctx, self.batch)?;
        for b in (0..self.batch).filter(|&b| out.contact[b] && !out.null[b]) {
            let f = b * FLAGS_LEN as usize..(b + 1) * FLAGS_LEN as usize;
            flags[f.clone()].copy_from_slice(&last[f]);
        }
        self.ctx.queue.write_buffer(&self.buffers.swu, 0, bytemuck::cast_slice(&flags));
        Ok(())
    }

    /// Runs the first solve of an RL step only (shape check, prepare, assemble, GMRES, finish
    /// of stage 0), leaving the state unchanged; for the kernel parity tests.
    pub fn first_solve(&mut self, actions: &[f64]) -> Result<()> {
        check_actions(actions, self.batch, self.layout.shape)?;
        // Stage 0 writes only the midpoint state, so y0 (the state) is unchanged.
        self.run(actions, true)
    }

    /// What a vertex of the swimmer at `pose` (x, y, heading) with angles `theta` touches: the
    /// wall (on or below it) or the plate (on or inside it, or not a number), or `None` (the
    /// host's check of a step's start, in f64 of the f32 state, as the CPU's
    /// `Solver::contact`).
    fn touches_wall(&self, pose: &[f64], theta: &[f64]) -> Option<String> {
        if self.wall.is_none() && self.obstacle.is_none() {
            return None;
        }
        let pose = crate::sim::swimmer::Pose { x: pose[0], y: pose[1], heading: pose[2] };
        self.cfg.swimmer.vertices(pose, theta).iter().find_map(|&p| {
            if let Some(w) = self.wall
                && w.wall.reached(p)
            {
                return Some(format!(
                    "a vertex is at or below the wall y = {}: the body has reached the wall",
                    w.wall.y
                ));
            }
            if let Some(o) = self.obstacle
                && o.plate.reached(p)
            {
                return Some(format!(
                    "a vertex at ({:.4}, {:.4}) is inside the plate: the body has reached the obstacle",
                    p[0], p[1]
                ));
            }
            None
        })
    }
}

impl Backend for Shard {
    fn set_swimmer(&mut self, i: usize, pose: &[f64], theta: &[f64]) -> Result<()> {
        if i >= self.batch {
            return Err(invalid("swimmer", i, format!("the batch has {} swimmers", self.batch)));
        }
        crate::error::check_len("pose", pose, 3)?;
        crate::error::check_len("theta", theta, self.layout.shape)?;
        crate::error::check_finite("pose", pose)?;
        crate::error::check_finite("theta", theta)?;
        // Only this swimmer's state block: the others' solver state (their warm starts) stays.
        let y: Vec<f32> = pose.iter().chain(theta).map(|&v| v as f32).collect();
        let at = i * self.layout.sw_stride() + self.layout.y0();
        self.ctx.queue.write_buffer(&self.buffers.sw, (4 * at) as u64, bytemuck::cast_slice(&y));
        Ok(())
    }

    fn inject_state_fault(&mut self, i: usize) -> Result<()> {
        if i >= self.batch {
            return Err(invalid("fault", i, format!("the batch has {} swimmers", self.batch)));
        }
        let at = i * self.layout.sw_stride() + self.layout.y0();
        self.ctx.queue.write_buffer(&self.buffers.sw, (4 * at) as u64, bytemuck::cast_slice(&[f32::NAN]));
        Ok(())
    }

    fn describe(&self) -> String {
        format!("gpu ({})", self.ctx.adapter)
    }

    fn load(&mut self, state: &BatchState) -> Result<()> {
        state.validate(&self.cfg)?;
        if state.len() != self.batch {
            return Err(invalid(
                "batch",
                state.len(),
                format!("this GPU backend was built for {} swimmers", self.batch),
            ));
        }
        self.buffers.upload_state(&self.ctx.queue, &self.layout, state);
        self.flows = state.flow.clone();
        self.time = state.time;
        Ok(())
    }

    fn state(&self) -> Result<BatchState> {
        let sw = self.buffers.read_sw(&self.ctx, &self.layout, self.batch)?;
        let l = self.layout;
        let n = l.shape;
        let mut out = BatchState {
            pose: Vec::with_capacity(3 * self.batch),
            theta: Vec::with_capacity(n * self.batch),
            flow: self.flows.clone(),
            time: self.time,
        };
        for b in 0..self.batch {
            let o = b * l.sw_stride() + l.y0();
            out.pose.extend(sw[o..o + 3].iter().map(|&v| f64::from(v)));
            out.theta.extend(sw[o + 3..o + 3 + n].iter().map(|&v| f64::from(v)));
        }
        Ok(out)
    }

    fn step(&mut self, actions: &[f64]) -> Result<StepOutput> {
        self.launch(actions)?;
        self.collect()
    }

    fn set_wall(&mut self, wall: Option<BatchWall>) -> Result<()> {
        self.params.set_wall(wall.as_ref())?;
        self.buffers.write_params(&self.ctx.queue, &self.params);
        self.wall = wall;
        self.referee = None;
        self.fluid_referee = None;
        Ok(())
    }

    fn wall(&self) -> Option<BatchWall> {
        self.wall
    }

    /// The plate on the GPU (see the module doc): steric force, contact and, with
    /// [`TangentPlane`](crate::sim::stokes::wall::PlateHydrodynamics::TangentPlane), its
    /// image plane, with or without a wall.
    fn set_obstacle(&mut self, obstacle: Option<BatchObstacle>) -> Result<()> {
        self.params.set_obstacle(obstacle.as_ref())?;
        self.buffers.write_params(&self.ctx.queue, &self.params);
        self.obstacle = obstacle;
        self.referee = None;
        self.fluid_referee = None;
        Ok(())
    }

    fn obstacle(&self) -> Option<BatchObstacle> {
        self.obstacle
    }
}

/// Writes a swimmer's stroke plan at value `at` of `act`: the stage `rates` (f64, written as
/// f32; `n` per stage) with the `held` variables' rates exactly zero, then their mask, which
/// `finish`'s closure correction leaves still.
fn write_plan(ctx: &GpuContext, act: &wgpu::Buffer, at: usize, n: usize, rates: &[f64], held: &[usize]) {
    let mut plan: Vec<f32> = rates.iter().map(|&r| r as f32).collect();
    for stage in plan.chunks_mut(n) {
        held.iter().for_each(|&j| stage[j] = 0.0);
    }
    let mut mask = [0u32; PLAN_HELD_WORDS as usize];
    for &j in held {
        mask[j / 32] |= 1 << (j % 32);
    }
    // The mask's words travel as f32 bits: the kernels only bit-cast them back.
    plan.extend(mask.map(f32::from_bits));
    ctx.queue.write_buffer(act, (4 * at) as u64, bytemuck::cast_slice(&plan));
}

/// The squared distance between the segments `p q` and `r t`: zero where they cross,
/// otherwise the nearest of their end points to the other segment.
fn segment_distance2(p: [f64; 2], q: [f64; 2], r: [f64; 2], t: [f64; 2]) -> f64 {
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let (d1, d2, d3, d4) = (cross(r, t, p), cross(r, t, q), cross(p, q, r), cross(p, q, t));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    let to_segment = |x: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        let (ab, ax) = ([b[0] - a[0], b[1] - a[1]], [x[0] - a[0], x[1] - a[1]]);
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let s = if len2 > 0.0 { ((ax[0] * ab[0] + ax[1] * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
        (ax[0] - s * ab[0]).powi(2) + (ax[1] - s * ab[1]).powi(2)
    };
    to_segment(p, r, t).min(to_segment(q, r, t)).min(to_segment(r, p, q)).min(to_segment(t, p, q))
}
