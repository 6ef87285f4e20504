//! The GPU backend: a wgpu device and the batched simulator that runs the WGSL kernels of
//! `shaders/` for every swimmer of a batch in parallel (f32).
//!
//! Getting a device ([`GpuContext::new`]) is separate from the computation so that tests
//! and tools can hand one in. Per RL step the host uploads the actions, encodes `shape` once
//! and then, for each RK2 substep and stage, `prepare`, `plate` (with an obstacle only),
//! `assemble`, a fixed number of `gmres` restart cycles and `finish`, submits it all at once
//! and reads back the state, the mean vertex pressures and the per-swimmer diagnostics.
//!
//! The host side is split by stage: `context` gets the device, `params` builds the uniform
//! from the config, `buffers` creates, uploads and reads back the buffers, `pipelines` holds
//! the kernels by name and records a step, and [`layout`] mirrors what the host and the WGSL
//! share (checked against the WGSL by `tests/gpu_layout.rs`).
//!
//! # The wall
//! With a [`BatchWall`] ([`Backend::set_wall`]) the params uniform carries the wall's height
//! and the steric constants. `assemble` adds the wall's image block, evaluated at the lab
//! positions of the stage state and rotated into the body frame, to every no-slip block (the
//! matrix-free product in `gmres` does the same), and writes the steric force and torque at
//! the vertices, from the stage state's pose and the body-frame vertices, into the
//! right-hand side of the balance rows. The contact force is computed on the device because
//! every RK stage of every substep needs it at that stage's pose, and the whole RL step is one
//! submission: computing it on the host would mean a read-back per stage. A vertex at or below
//! the wall sets the swimmer's contact flag ([`layout::FLAG_CONTACT`] of [`GpuBackend::flags`]), which `finish` turns into
//! the failure of a non-converged solve: the swimmer is put back where the step began and
//! reported in [`StepOutput::failures`], as the CPU's `SolveFailed`. Without a wall every
//! kernel runs the code it ran before walls existed.
//!
//! # The plate
//! With a [`BatchObstacle`] ([`Backend::set_obstacle`], the constriction's plate) the params
//! uniform carries the plate's outline, its steric law and whether its image plane is on
//! ([`PlateHydrodynamics`](crate::sim::stokes::wall::PlateHydrodynamics)), and each stage dispatches one more kernel, `plate`, between
//! `prepare` and `assemble` (without an obstacle it is not dispatched). One invocation per
//! vertex finds the nearest point of the plate's outline as `PlateObstacle::nearest` does (the
//! 64 samples over the bump, then the bracket around the best refined to f32 accuracy: by
//! bisection on the sign of the squared distance's derivative, where the CPU's golden sections
//! on the squared distance itself could not resolve the minimum in f32), and from it the signed
//! distance and the normal. The kernel then writes to the swimmer's plate block of `geo`
//! ([`Layout::plate`]): the plate's steric force and torque (body frame, about vertex 0),
//! whether a vertex is on or inside the plate, and with `TangentPlane` the image plane of
//! `PlateObstacle::image_plane_of` (tangent plane at the plate point nearest the body, moved
//! back so every vertex lies at least half the nearest distance above it), stored as the
//! height of vertex 0 above it and its body-frame normal. `assemble` adds that plane's image
//! block to every no-slip block beside the floor's (the matrix-free product in `gmres` too),
//! and the plate's load and contact to the wall's: a vertex on or inside the plate sets the
//! contact flag and fails the solve like one at the wall. The host's check of a step's start
//! includes the plate, so a stroke that would bring a vertex into the plate is refused (null,
//! `contact`) and the swimmer rests where the step began, as for the floor; the CPU instead
//! lets a refused swimmer drift rigidly under the contact force and the flow for the step.
//! With a wall or an obstacle the host also checks each step's end (in f64 of the f32 state,
//! wall and plate), as the CPU does: the end of a step's last substep is no stage's start, so
//! no kernel sees a vertex that only got there; such a step is refused the same way (the
//! swimmer is put back to the step's start, kept in `sw`). An obstacle without a wall is
//! supported (the plate's images alone). Without an obstacle every
//! kernel runs the code it ran before the plate existed.

pub use buffers::DebugBuffer;
pub use context::GpuContext;
pub use params::GpuSolve;
pub use pipelines::{COMMON_WGSL, Kernel};

mod buffers;
mod context;
pub mod layout;
mod params;
mod pipelines;

use crate::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, Failure, StepOutput, check_actions};
use crate::error::{Result, invalid};
use crate::sim::stokes::Discretization;
use crate::sim::stokes::flow::FlowConfig;
use buffers::Buffers;
use layout::{FLAG_CONTACT, FLAG_FAILED, FLAG_ITERATIONS, FLAG_NULL, FLAGS_LEN, Layout, Params};
use pipelines::{Pipelines, StepPlan};
use std::sync::Arc;

/// The batched simulator on the GPU.
pub struct GpuBackend {
    ctx: Arc<GpuContext>,
    cfg: BatchConfig,
    solve: GpuSolve,
    layout: Layout,
    batch: usize,
    substeps: usize,
    buffers: Buffers,
    bind_groups: [wgpu::BindGroup; 2],
    pipelines: Pipelines,
    flows: Vec<Option<FlowConfig>>,
    time: f64,
    /// The uniform parameters of stage 0 (stage 1 differs in `stage` only).
    params: Params,
    wall: Option<BatchWall>,
    obstacle: Option<BatchObstacle>,
    /// RL steps taken, and the fault hook's step at which the device is destroyed.
    steps: u64,
    lose_device_at: Option<u64>,
}

/// The fault hook of the fault tests: with this variable set to K, a GPU backend destroys its
/// device at its K-th RL step, as a GPU lost to a reset or a driver fault would be.
pub const LOSE_DEVICE_AFTER: &str = "CHEMOSWIM_FAULT_LOSE_GPU_AFTER_STEPS";

/// The step of [`LOSE_DEVICE_AFTER`], if set.
fn lose_device_at() -> Result<Option<u64>> {
    match std::env::var(LOSE_DEVICE_AFTER) {
        Err(_) => Ok(None),
        Ok(v) => v.trim().parse().map(Some).map_err(|_| invalid(LOSE_DEVICE_AFTER, v, "must be a count of steps")),
    }
}

/// Flag `flag` (a `FLAG_` constant of [`layout`]) of swimmer `b` in the read-back `swu`.
fn flag(swu: &[u32], b: usize, flag: u32) -> u32 {
    swu[FLAGS_LEN as usize * b + flag as usize]
}

impl GpuBackend {
    /// A GPU simulator for `cfg` holding `state`; the iterative solve is set by `solve`
    /// (`cfg.solve` is the CPU's choice and is not used here).
    pub fn new(ctx: Arc<GpuContext>, cfg: BatchConfig, solve: GpuSolve, state: &BatchState) -> Result<Self> {
        params::check_supported(&cfg, &solve)?;
        let disc = Discretization::new(&cfg.swimmer, &cfg.discretization)?;
        let layout = params::layout_of(&cfg, &solve, &disc)?;
        let batch = state.len();
        buffers::check_fits(&ctx, &layout, batch)?;
        let (substeps, _) = params::substeps_of(&cfg);
        let base = Params::for_batch(&cfg, &solve, &disc, &layout, batch)?;
        let device = &ctx.device;
        let (buffers, bind_groups, pipelines) = ctx.checked("setting up the GPU backend", || {
            let buffers = Buffers::new(device, &layout, batch, &base, &disc);
            let bind_group_layout = Buffers::bind_group_layout(device);
            let bind_groups = buffers.bind_groups(device, &bind_group_layout);
            let pipelines = Pipelines::new(device, &bind_group_layout);
            (buffers, bind_groups, pipelines)
        })?;
        let mut backend = Self {
            ctx,
            cfg,
            solve,
            layout,
            batch,
            substeps,
            buffers,
            bind_groups,
            pipelines,
            flows: Vec::new(),
            time: 0.0,
            params: base,
            wall: None,
            obstacle: None,
            steps: 0,
            lose_device_at: lose_device_at()?,
        };
        backend.load(state)?;
        Ok(backend)
    }

    /// The same backend with every swimmer above `wall` ([`Backend::set_wall`]).
    pub fn with_wall(mut self, wall: Option<BatchWall>) -> Result<Self> {
        self.set_wall(wall)?;
        Ok(self)
    }

    /// The same backend with the obstacle `obstacle` ([`Backend::set_obstacle`]).
    pub fn with_obstacle(mut self, obstacle: Option<BatchObstacle>) -> Result<Self> {
        self.set_obstacle(obstacle)?;
        Ok(self)
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &str {
        &self.ctx.adapter
    }

    /// Reads back a whole device buffer (diagnostics and the kernel parity tests).
    pub fn read_buffer(&self, which: DebugBuffer) -> Result<Vec<f32>> {
        self.buffers.read_debug(&self.ctx, &self.layout, self.batch, which)
    }

    /// Per swimmer the [`layout::FLAGS_LEN`] flags of the current step, at the `FLAG_`
    /// offsets of [`layout`]: null, iterations, failed, contact (diagnostics).
    pub fn flags(&self) -> Result<Vec<u32>> {
        self.buffers.read_swu(&self.ctx, self.batch)
    }

    /// The buffer layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Encodes and runs the kernels of one RL step, or with `solve_only` just the first stage of
    /// the first substep (what the kernel parity tests inspect).
    fn run(&mut self, actions: &[f64], solve_only: bool) -> Result<()> {
        let scaled: Vec<f32> = actions.iter().map(|a| (a.clamp(-1.0, 1.0) * self.cfg.omega_hat) as f32).collect();
        self.ctx.queue.write_buffer(&self.buffers.act, 0, bytemuck::cast_slice(&scaled));
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass =
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("rl step"), timestamp_writes: None });
            let plan = StepPlan {
                batch: self.batch,
                substeps: self.substeps,
                cycles: self.solve.cycles,
                plate: self.obstacle.is_some(),
                solve_only,
            };
            self.pipelines.record_step(&mut pass, &self.bind_groups, &plan);
        }
        self.ctx.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Runs the first solve of an RL step only (shape check, prepare, assemble, GMRES, finish
    /// of stage 0), leaving the state unchanged; for the kernel parity tests.
    pub fn first_solve(&mut self, actions: &[f64]) -> Result<()> {
        check_actions(actions, self.batch, self.layout.hinges)?;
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

impl Backend for GpuBackend {
    fn set_swimmer(&mut self, i: usize, pose: &[f64], theta: &[f64]) -> Result<()> {
        if i >= self.batch {
            return Err(invalid("swimmer", i, format!("the batch has {} swimmers", self.batch)));
        }
        crate::error::check_len("pose", pose, 3)?;
        crate::error::check_len("theta", theta, self.layout.hinges)?;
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
        let n = l.hinges;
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
        check_actions(actions, self.batch, self.layout.hinges)?;
        self.steps += 1;
        if self.lose_device_at == Some(self.steps) {
            self.ctx.device.destroy();
        }
        self.run(actions, false)?;
        let sw = self.buffers.read_sw(&self.ctx, &self.layout, self.batch)?;
        let swu = self.buffers.read_swu(&self.ctx, self.batch)?;
        let l = self.layout;
        let v = l.vertices;
        let mut out = StepOutput {
            null: vec![false; self.batch],
            contact: vec![false; self.batch],
            mean_pressure: vec![0.0; self.batch * v],
            iterations: vec![0; self.batch],
            max_residual: vec![0.0; self.batch],
            failures: Vec::new(),
            substeps: 0,
            pose: Vec::with_capacity(3 * self.batch),
            theta: Vec::with_capacity(l.hinges * self.batch),
        };
        let mut put_back = Vec::new();
        for b in 0..self.batch {
            let o = b * l.sw_stride();
            let y0 = o + l.y0();
            out.pose.extend(sw[y0..y0 + 3].iter().map(|&v| f64::from(v)));
            out.theta.extend(sw[y0 + 3..y0 + 3 + l.hinges].iter().map(|&v| f64::from(v)));
            out.null[b] = flag(&swu, b, FLAG_NULL) == 1;
            out.iterations[b] = flag(&swu, b, FLAG_ITERATIONS);
            let failed = flag(&swu, b, FLAG_FAILED) == 1;
            let res = f64::from(sw[o + l.residual_max()]);
            out.max_residual[b] = res;
            for k in 0..v {
                out.mean_pressure[b * v + k] = f64::from(sw[o + l.pressure() + k]);
            }
            let contact = failed && flag(&swu, b, FLAG_CONTACT) == 1;
            let touching = if contact {
                self.touches_wall(&out.pose[3 * b..3 * b + 3], &out.theta[b * l.hinges..(b + 1) * l.hinges])
            } else {
                None
            };
            if contact && touching.is_none() {
                // The stroke would have reached the wall or the plate: refused as on the CPU,
                // but the swimmer (put back where the step began) rests, where the CPU lets it
                // drift rigidly under the contact force and the flow for the step.
                out.null[b] = true;
                out.contact[b] = true;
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
                && self
                    .touches_wall(&out.pose[3 * b..3 * b + 3], &out.theta[b * l.hinges..(b + 1) * l.hinges])
                    .is_some()
            {
                // With a wall or the plate the step's end is checked too, as the CPU's `advance_in_fluid`
                // does (the end of the last substep is no stage's start, so no kernel saw it):
                // refused, and put back where the step began (`ystart`) to rest there.
                let start = o + l.ystart();
                let y = &sw[start..start + l.state_len()];
                out.pose[3 * b..3 * b + 3].copy_from_slice(&[f64::from(y[0]), f64::from(y[1]), f64::from(y[2])]);
                for (t, &v) in out.theta[b * l.hinges..(b + 1) * l.hinges].iter_mut().zip(&y[3..]) {
                    *t = f64::from(v);
                }
                (out.null[b], out.contact[b]) = (true, true);
                put_back.push((y0, y.to_vec()));
            } else {
                out.substeps += self.substeps;
            }
        }
        for (y0, y) in put_back {
            self.ctx.queue.write_buffer(&self.buffers.sw, (4 * y0) as u64, bytemuck::cast_slice(&y));
        }
        self.time += self.cfg.time.rl_step;
        Ok(out)
    }

    fn set_wall(&mut self, wall: Option<BatchWall>) -> Result<()> {
        self.params.set_wall(wall.as_ref())?;
        self.buffers.write_params(&self.ctx.queue, &self.params);
        self.wall = wall;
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
        Ok(())
    }

    fn obstacle(&self) -> Option<BatchObstacle> {
        self.obstacle
    }
}
