//! The GPU backend: a wgpu device and the batched simulator that runs the WGSL kernels of
//! `shaders/` for every swimmer of a batch in parallel (f32).
//!
//! Getting a device ([`GpuContext::new`]) is separate from the computation so that tests
//! and tools can hand one in. Per RL step the host uploads the actions, encodes `shape` once
//! and then, for each RK2 substep and stage, `prepare`, `plate` (with an obstacle only),
//! `assemble`, a fixed number of `gmres` restart cycles and `finish`, submits it all at once
//! and reads back the state, the mean vertex pressures and the per-swimmer diagnostics.
//! Under the `stop` bound rule the shape check is submitted alone first and the CPU's stepper
//! plans every stroke it refused (`shard.rs`, `plan_held_strokes`). A batch larger than one
//! storage binding holds is split into shards ([`GpuBackend`]).
//!
//! The host side is split by stage: `context` gets the device, `params` builds the uniform
//! from the config, `buffers` creates, uploads and reads back the buffers, `pipelines` holds
//! the kernels by name and records a step, `shard` steps one shard, and [`layout`] mirrors
//! what the host and the WGSL share (checked against the WGSL by `tests/gpu_layout.rs`).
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
//!
//! # Contact rules
//! `constrain` (hard contact) runs in `contact.wgsl` after each stage's solve. `comply` runs the
//! same kernels and is completed on the host: a swimmer whose contacts closed in on a wall in
//! some stage ([`layout::FLAG_PUSHED`]) or whose stroke was refused at a wall is stepped again by
//! the CPU's stepper from the step's start, its hinges yielding to the walls (a solve per shape
//! rate at each contact), and that outcome replaces the GPU's (`shard.rs`,
//! `comply_on_the_cpu`); for every other swimmer the two rules are the same step.
//!
//! # Swimmers in one fluid
//! With [`BatchConfig::shared_fluid`] = K, consecutive groups of K swimmers move in one fluid
//! (the CPU's [`SharedFluid`](crate::sim::stokes::SharedFluid) solves their coupled system by
//! one LU). The kernels keep each swimmer's own system and solve the coupled one by
//! block-Jacobi sweeps: after a stage's first solve, [`GpuSolve::sweeps`] times `spread` (the
//! solved forces onto the quadrature points), `couple` (the flow of the group's other members at
//! each force point, with the source's images in the floor and the plate's tangent plane, into
//! the no-slip rows' right-hand side as an ambient flow, the last sweep's flow taken off) and
//! GMRES again; a last `spread` and `couple` measure the coupling left, which `finish` adds to
//! the residual it checks, and `finish` adds the neighbours' forces to the vertex pressures. A
//! null swimmer in a fluid holds its shape and drifts in the others' flow, as on the CPU.
//! `couple` flags two members' force points within two spacings as contact. The host
//! (`shard.rs`, `collect_in_fluids`) steps again on the CPU backend, from the step's start, every
//! fluid in which a member failed (bodies within reach, one at a wall, sweeps that missed the
//! tolerance) or whose step ends with two bodies' links within reach or one at a wall: the
//! CPU's rule for meeting bodies (hold the two, then the fluid) decides there. Shards hold whole
//! fluids.

pub use buffers::DebugBuffer;
pub use context::{AdapterChoice, AdapterSummary, GpuContext, KernelLimits, Opened, searched_backends, survey};
pub use params::{GpuSolve, Orthogonalization};
pub use pipelines::{COMMON_WGSL, Kernel, KernelOptions, PLATE_GEOMETRY_WGSL, REDUCE_SUBGROUP_WGSL, REDUCE_TREE_WGSL};

mod buffers;
mod context;
pub mod layout;
mod params;
mod pipelines;
mod shard;

use crate::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, StepOutput, check_actions};
use crate::error::{Result, invalid};
use crate::sim::dynamics::{AtBound, AtContact};
use crate::sim::stokes::Discretization;
use layout::{FLAGS_LEN, Layout};
use shard::{Kernels, Shard};
use std::ops::Range;
use std::sync::Arc;

/// The batched simulator on the GPU: the batch in shards of at most one storage binding's
/// worth of swimmers each ([`GpuSolve::shard`]), sharing the device and the compiled kernels.
/// A step submits every shard's kernels before it reads any back, so the device works through
/// them in one go; swimmers interact only within a fluid, which a shard never splits, so the
/// results do not depend on the split.
pub struct GpuBackend {
    ctx: Arc<GpuContext>,
    shards: Vec<Shard>,
    /// Each shard's swimmers within the batch, in order.
    ranges: Vec<Range<usize>>,
    batch: usize,
    shape: usize,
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

/// Whether the host plans strokes for `cfg`: the held strokes of the `stop` bound rule, the
/// slower ones of the `yield` contact rule.
fn plans_strokes(cfg: &BatchConfig) -> bool {
    cfg.null_rule.at_bound == AtBound::Stop || cfg.null_rule.at_contact == AtContact::Yield
}

/// 4-byte values per swimmer of the stroke plan of `cfg` when the host [`plans_strokes`] (two
/// RK2 stages of N rates per substep, then the held mask's [`layout::PLAN_HELD_WORDS`]), else 0.
fn plan_len(cfg: &BatchConfig) -> usize {
    if plans_strokes(cfg) { stage_rates_len(cfg) + layout::PLAN_HELD_WORDS as usize } else { 0 }
}

/// The planned stage rates per swimmer: two RK2 stages of N rates per substep.
fn stage_rates_len(cfg: &BatchConfig) -> usize {
    2 * params::substeps_of(cfg).0 * cfg.swimmer.shape_len()
}

/// The buffer layout of `cfg`'s swimmer under `solve` (an error for a config the kernels do
/// not support).
fn layout_for(cfg: &BatchConfig, solve: &GpuSolve) -> Result<Layout> {
    params::check_supported(cfg, solve)?;
    let disc = Discretization::new(&cfg.swimmer, &cfg.discretization)?;
    params::layout_of(cfg, solve, &disc)
}

/// The largest batch of `cfg`'s swimmers under `solve` whose buffers fit storage bindings of
/// `limits` (an error for a config the kernels do not support).
pub fn largest_batch(cfg: &BatchConfig, solve: &GpuSolve, limits: &wgpu::Limits) -> Result<usize> {
    Ok(batch_fitting(&layout_for(cfg, solve)?, cfg, limits))
}

/// The largest batch of swimmers laid out as `layout` (of `cfg`) that fits storage bindings of
/// `limits`.
fn batch_fitting(layout: &Layout, cfg: &BatchConfig, limits: &wgpu::Limits) -> usize {
    buffers::max_binding(limits) as usize / (4 * buffers::widest_per_swimmer(layout, plan_len(cfg)))
}

/// The values of workgroup memory GMRES's copy of the system may take on an adapter with
/// `limits` (what is left beside [`layout::GMRES_WORKGROUP_VALUES`]).
pub fn local_matrix_room(limits: &wgpu::Limits) -> usize {
    (limits.max_compute_workgroup_storage_size / 4).saturating_sub(layout::GMRES_WORKGROUP_VALUES) as usize
}

/// Flag `flag` (a `FLAG_` constant of [`layout`]) of swimmer `b` in the read-back `swu`.
fn flag(swu: &[u32], b: usize, flag: u32) -> u32 {
    swu[FLAGS_LEN as usize * b + flag as usize]
}

/// `batch` swimmers split into the fewest shards of at most `most` swimmers, of nearly equal
/// sizes, each a whole number of fluids of `group` swimmers (a fluid's members are coupled on
/// the device, so they share a shard's buffers).
fn shard_ranges(batch: usize, most: usize, group: usize) -> Vec<Range<usize>> {
    let group = group.max(1);
    let fluids = batch / group;
    let count = fluids.div_ceil((most / group).max(1)).max(1);
    (0..count).map(|k| group * (k * fluids / count)..group * ((k + 1) * fluids / count)).collect()
}

impl GpuBackend {
    /// A GPU simulator for `cfg` holding `state`; the iterative solve is set by `solve`
    /// (`cfg.solve` is the CPU's choice and is not used here).
    pub fn new(ctx: Arc<GpuContext>, cfg: BatchConfig, solve: GpuSolve, state: &BatchState) -> Result<Self> {
        let layout = layout_for(&cfg, &solve)?;
        state.validate(&cfg)?;
        let batch = state.len();
        if batch == 0 {
            return Err(invalid("batch", 0, "the GPU backend needs at least one swimmer"));
        }
        let fits = batch_fitting(&layout, &cfg, &ctx.limits);
        if fits == 0 {
            return Err(invalid(
                "discretization",
                "one swimmer",
                format!("one swimmer's system does not fit a storage binding of {}", ctx.adapter),
            ));
        }
        let most = solve.shard.map_or(fits, |s| s.min(fits));
        let shape = cfg.swimmer.shape_len();
        let capacity = if solve.local_matrix {
            let (need, room) = (layout.n.pow(2), local_matrix_room(&ctx.limits));
            if need > room {
                return Err(invalid(
                    "gpu.local_matrix",
                    true,
                    format!(
                        "the system's {need} values do not fit the workgroup memory {} leaves GMRES ({room} values); \
                         leave it off",
                        ctx.adapter
                    ),
                ));
            }
            need as u32
        } else {
            1
        };
        if solve.subgroup_reductions && !ctx.has_subgroups() {
            return Err(invalid(
                "gpu.subgroup_reductions",
                true,
                format!("{} offers no subgroup operations; leave it off", ctx.adapter),
            ));
        }
        let options = KernelOptions { local_matrix_capacity: capacity, subgroup_reductions: solve.subgroup_reductions };
        let kernels = Kernels::new(&ctx, options)?;
        if let Some(k) = cfg.shared_fluid
            && !batch.is_multiple_of(k)
        {
            return Err(invalid(
                "shared_fluid.group",
                k,
                format!("must divide the batch of {batch} swimmers (groups of swimmers share a fluid)"),
            ));
        }
        if layout.group > most {
            return Err(invalid(
                "shared_fluid.group",
                layout.group,
                format!("one fluid's swimmers must fit one shard of at most {most} swimmers on {}", ctx.adapter),
            ));
        }
        let ranges = shard_ranges(batch, most, layout.group);
        let shards = ranges
            .iter()
            .map(|r| Shard::new(ctx.clone(), cfg, solve, &state.part(r.clone(), shape), &kernels))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { ctx, shards, ranges, batch, shape })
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

    /// Swimmers per shard, in order.
    pub fn shard_sizes(&self) -> Vec<usize> {
        self.shards.iter().map(Shard::len).collect()
    }

    /// Reads back a whole device buffer (diagnostics and the kernel parity tests), the shards'
    /// one after the other.
    pub fn read_buffer(&self, which: DebugBuffer) -> Result<Vec<f32>> {
        self.concat(|s| s.read_buffer(which))
    }

    /// Swimmer-steps that the CPU took again: under the `comply` contact rule those a wall
    /// pushed (the kernels run every step under hard contact first), and in one fluid the
    /// members of every fluid whose bodies met, met a wall, or whose sweeps fell short.
    pub fn refereed(&self) -> u64 {
        self.shards.iter().map(Shard::refereed).sum()
    }

    /// Per swimmer the [`layout::FLAGS_LEN`] flags of the current step, at the `FLAG_`
    /// offsets of [`layout`]: null, iterations, failed, contact, planned, substeps done, the
    /// system being solved and pushed (diagnostics).
    pub fn flags(&self) -> Result<Vec<u32>> {
        self.concat(Shard::flags)
    }

    /// The buffer layout (the same in every shard).
    pub fn layout(&self) -> Layout {
        self.shards[0].layout()
    }

    /// Runs the first solve of an RL step only (shape check, prepare, assemble, GMRES, finish
    /// of stage 0), leaving the state unchanged; for the kernel parity tests.
    pub fn first_solve(&mut self, actions: &[f64]) -> Result<()> {
        check_actions(actions, self.batch, self.shape)?;
        for (shard, r) in self.shards.iter_mut().zip(&self.ranges) {
            shard.first_solve(&actions[self.shape * r.start..self.shape * r.end])?;
        }
        Ok(())
    }

    /// `read` of every shard, concatenated.
    fn concat<T>(&self, read: impl Fn(&Shard) -> Result<Vec<T>>) -> Result<Vec<T>> {
        let mut all = Vec::new();
        for shard in &self.shards {
            all.extend(read(shard)?);
        }
        Ok(all)
    }

    /// The shard holding swimmer `i`, and `i` within it.
    fn locate(&mut self, i: usize) -> Result<(&mut Shard, usize)> {
        if i >= self.batch {
            return Err(invalid("swimmer", i, format!("the batch has {} swimmers", self.batch)));
        }
        let k = self.ranges.iter().position(|r| r.contains(&i)).unwrap_or(0);
        Ok((&mut self.shards[k], i - self.ranges[k].start))
    }
}

impl Backend for GpuBackend {
    fn set_swimmer(&mut self, i: usize, pose: &[f64], theta: &[f64]) -> Result<()> {
        let (shard, j) = self.locate(i)?;
        shard.set_swimmer(j, pose, theta)
    }

    fn inject_state_fault(&mut self, i: usize) -> Result<()> {
        let (shard, j) = self.locate(i)?;
        shard.inject_state_fault(j)
    }

    fn describe(&self) -> String {
        format!("gpu ({})", self.ctx.adapter)
    }

    fn load(&mut self, state: &BatchState) -> Result<()> {
        if state.len() != self.batch {
            return Err(invalid(
                "batch",
                state.len(),
                format!("this GPU backend was built for {} swimmers", self.batch),
            ));
        }
        for (shard, r) in self.shards.iter_mut().zip(&self.ranges) {
            shard.load(&state.part(r.clone(), self.shape))?;
        }
        Ok(())
    }

    fn state(&self) -> Result<BatchState> {
        let mut all = BatchState::empty();
        for shard in &self.shards {
            all.append(shard.state()?);
        }
        Ok(all)
    }

    fn step(&mut self, actions: &[f64]) -> Result<StepOutput> {
        check_actions(actions, self.batch, self.shape)?;
        // Every shard's kernels are queued before any read-back waits for them.
        for (shard, r) in self.shards.iter_mut().zip(&self.ranges) {
            shard.launch(&actions[self.shape * r.start..self.shape * r.end])?;
        }
        let mut all: Option<StepOutput> = None;
        for shard in &mut self.shards {
            let part = shard.collect()?;
            match all.as_mut() {
                None => all = Some(part),
                Some(a) => a.append(part),
            }
        }
        all.ok_or_else(|| invalid("batch", 0, "the GPU backend has no shard"))
    }

    fn set_wall(&mut self, wall: Option<BatchWall>) -> Result<()> {
        self.shards.iter_mut().try_for_each(|s| s.set_wall(wall))
    }

    fn wall(&self) -> Option<BatchWall> {
        self.shards[0].wall()
    }

    /// The plate on the GPU (see the module doc): steric force, contact and, with
    /// [`TangentPlane`](crate::sim::stokes::wall::PlateHydrodynamics::TangentPlane), its
    /// image plane, with or without a wall.
    fn set_obstacle(&mut self, obstacle: Option<BatchObstacle>) -> Result<()> {
        self.shards.iter_mut().try_for_each(|s| s.set_obstacle(obstacle))
    }

    fn obstacle(&self) -> Option<BatchObstacle> {
        self.shards[0].obstacle()
    }
}
