//! The GPU backend: a wgpu device and the batched simulator that runs the WGSL kernels of
//! `shaders/` for every swimmer of a batch in parallel (f32).
//!
//! Getting a device ([`GpuContext::new`]) is separate from the computation so that tests
//! and tools can hand one in. Per RL step the host uploads the actions, encodes `shape` once
//! and then, for each RK2 substep and stage, `prepare`, `plate` (with an obstacle only),
//! `assemble`, a fixed number of `gmres` restart cycles and `finish`, submits it all at once
//! and reads back the state, the mean vertex pressures and the per-swimmer diagnostics.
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
//! the wall sets the swimmer's contact flag (`flags()[4 b + 3]`), which `finish` turns into
//! the failure of a non-converged solve: the swimmer is put back where the step began and
//! reported in [`StepOutput::failures`], as the CPU's `SolveFailed`. Without a wall every
//! kernel runs the code it ran before walls existed.
//!
//! # The plate
//! With a [`BatchObstacle`] ([`Backend::set_obstacle`], the constriction's plate) the params
//! uniform carries the plate's outline, its steric law and whether its image plane is on
//! ([`PlateHydrodynamics`]), and each stage dispatches one more kernel, `plate`, between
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

pub mod layout;

use crate::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, Failure, StepOutput, check_actions};
use crate::error::{Error, Result, invalid};
use crate::sim::stokes::Discretization;
use crate::sim::stokes::flow::FlowConfig;
use crate::sim::stokes::wall::PlateHydrodynamics;
use crate::sim::swimmer::Topology;
use layout::{Layout, Params};
use std::sync::Arc;
use wgpu::util::DeviceExt;

/// The WGSL prelude every kernel is loaded with.
const COMMON: &str = include_str!("../../shaders/common.wgsl");
/// The kernels, in the order of an RL step; `plate` (dispatched only with an obstacle) runs
/// between `prepare` and `assemble`.
const KERNELS: [(&str, &str); 6] = [
    ("shape", include_str!("../../shaders/shape.wgsl")),
    ("prepare", include_str!("../../shaders/prepare.wgsl")),
    ("assemble", include_str!("../../shaders/assemble.wgsl")),
    ("gmres", include_str!("../../shaders/gmres.wgsl")),
    ("finish", include_str!("../../shaders/finish.wgsl")),
    ("plate", include_str!("../../shaders/plate.wgsl")),
];

/// Most force points a kernel supports (`MAXN = 512` in gmres.wgsl) and most hinges (`MAXH`).
const MAX_SYSTEM: usize = 512;
const MAX_HINGES: usize = 64;
const MAX_RESTART: usize = 32;

/// A wgpu device and queue with the adapter's name.
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub adapter: String,
    /// The device's limits (the adapter's, requested in full).
    pub limits: wgpu::Limits,
}

impl GpuContext {
    /// The default adapter with all its limits, or `Ok(None)` when the machine has none.
    pub fn new() -> Result<Option<Arc<Self>>> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let options = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        };
        let adapter = match pollster::block_on(instance.request_adapter(&options)) {
            Ok(a) => a,
            Err(_) => return Ok(None),
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let desc =
            wgpu::DeviceDescriptor { label: Some("chemoswim"), required_limits: limits.clone(), ..Default::default() };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::SolveFailed(format!("GPU device request failed on {}: {e}", info.name)))?;
        Ok(Some(Arc::new(Self { device, queue, adapter: format!("{} ({:?})", info.name, info.backend), limits })))
    }
}

/// Settings of the GPU's iterative solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpuSolve {
    /// Relative residual to reach (f32 reaches 1e-6 on the paper's systems).
    pub tolerance: f64,
    /// Krylov vectors per restart cycle (at most 32).
    pub restart: usize,
    /// Restart cycles dispatched per solve.
    pub cycles: usize,
    /// Recompute the no-slip rows in every matrix-vector product instead of storing the
    /// system: 7x the arithmetic, but 4n instead of n^2 values per swimmer.
    pub matrix_free: bool,
}

impl Default for GpuSolve {
    fn default() -> Self {
        Self { tolerance: 1e-6, restart: 20, cycles: 3, matrix_free: false }
    }
}

struct Buffers {
    params: [wgpu::Buffer; 2],
    sw: wgpu::Buffer,
    swu: wgpu::Buffer,
    geo: wgpu::Buffer,
    mat: wgpu::Buffer,
    vecs: wgpu::Buffer,
    act: wgpu::Buffer,
    read_sw: wgpu::Buffer,
    read_swu: wgpu::Buffer,
}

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
    pipelines: Vec<wgpu::ComputePipeline>,
    flows: Vec<Option<FlowConfig>>,
    time: f64,
    /// The uniform parameters of stage 0 (stage 1 differs in `stage` only).
    params: Params,
    wall: Option<BatchWall>,
    obstacle: Option<BatchObstacle>,
}

fn storage(device: &wgpu::Device, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
        mapped_at_creation: false,
    })
}

impl GpuBackend {
    /// A GPU simulator for `cfg` holding `state`; the iterative solve is set by `solve`
    /// (`cfg.solve` is the CPU's choice and is not used here).
    pub fn new(ctx: Arc<GpuContext>, cfg: BatchConfig, solve: GpuSolve, state: &BatchState) -> Result<Self> {
        if cfg.null_rule.at_contact != crate::sim::dynamics::AtContact::Refuse {
            return Err(invalid(
                "null_rule.at_contact",
                format!("{:?}", cfg.null_rule.at_contact).to_lowercase(),
                "the GPU backend refuses strokes into the wall or the plate only (`refuse`); use the CPU backend",
            ));
        }
        if cfg.null_rule.at_bound != crate::sim::dynamics::AtBound::Null {
            return Err(invalid(
                "null_rule.at_bound",
                "stop",
                "is implemented on the CPU backend only; use the paper's `null` on the GPU",
            ));
        }
        let sw = cfg.swimmer;
        if sw.hinges() > MAX_HINGES {
            return Err(invalid("hinges", sw.hinges(), format!("the GPU kernels support at most {MAX_HINGES}")));
        }
        if !(solve.tolerance.is_finite() && solve.tolerance > 0.0) {
            return Err(invalid("gpu.tolerance", solve.tolerance, "must be positive"));
        }
        if !(1..=MAX_RESTART).contains(&solve.restart) {
            return Err(invalid("gpu.restart", solve.restart, format!("must lie in 1..={MAX_RESTART}")));
        }
        if !(1..=64).contains(&solve.cycles) {
            return Err(invalid("gpu.cycles", solve.cycles, "must lie in 1..=64"));
        }
        let disc = Discretization::new(&sw, &cfg.discretization)?;
        let (nf, nq) = (disc.force.len(), disc.quad.len());
        let n = 2 * nf + 3;
        if n > MAX_SYSTEM {
            return Err(invalid(
                "discretization",
                format!("{nf} force points"),
                format!(
                    "the GPU kernels support systems up to {MAX_SYSTEM} unknowns ({} force points)",
                    (MAX_SYSTEM - 3) / 2
                ),
            ));
        }
        let layout = Layout {
            hinges: sw.hinges(),
            vertices: sw.vertices_count(),
            links: sw.links(),
            nf,
            nq,
            n,
            restart: solve.restart,
            matrix_free: solve.matrix_free,
        };
        let batch = state.len();
        let device = &ctx.device;
        let bytes = |floats: usize| (floats * batch * 4) as u64;
        let max_binding = ctx.limits.max_storage_buffer_binding_size.min(ctx.limits.max_buffer_size);
        let widest = layout.mat_stride().max(layout.vec_stride()).max(layout.geo_stride());
        if bytes(widest) > max_binding {
            let fit = max_binding as usize / (4 * widest);
            return Err(invalid(
                "batch",
                batch,
                format!(
                    "too large for {}: at most {fit} swimmers of this size fit one storage binding ({max_binding} bytes)",
                    ctx.adapter
                ),
            ));
        }
        let dt = cfg.time.substep_for(sw.topology());
        let substeps = (cfg.time.rl_step / dt).round().max(1.0) as usize;
        let dt = cfg.time.rl_step / substeps as f64;
        let bounds = cfg.bounds()?;
        let base = Params {
            batch: batch as u32,
            hinges: sw.hinges() as u32,
            links: sw.links() as u32,
            ring: u32::from(sw.topology() == Topology::Ring),
            nf: nf as u32,
            nq: nq as u32,
            n: n as u32,
            vertices: sw.vertices_count() as u32,
            restart: solve.restart as u32,
            stage: 0,
            substeps: substeps as u32,
            nm: disc.members.len() as u32,
            no: disc.owners.len() as u32,
            min_dist_on: u32::from(cfg.null_rule.min_vertex_distance.is_some()),
            matrix_free: u32::from(solve.matrix_free),
            wall: 0,
            link_length: sw.link_length() as f32,
            eps2: (disc.eps * disc.eps) as f32,
            inv_mu: (1.0 / cfg.mu) as f32,
            dt: dt as f32,
            omega_hat: cfg.omega_hat as f32,
            tol: solve.tolerance as f32,
            lower: bounds.lower as f32,
            upper: bounds.upper as f32,
            min_dist: cfg.null_rule.min_vertex_distance.unwrap_or(0.0) as f32,
            length: sw.length() as f32,
            wall_y: 0.0,
            pad2: 0.0,
            alpha1: 0.0,
            alpha2: 0.0,
            cutoff: 0.0,
            steric: 0,
            plate: 0,
            plate_images: 0,
            plate_height: 0.0,
            plate_half_length: 0.0,
            plate_amplitude: 0.0,
            plate_half_width: 0.0,
            plate_thickness: 0.0,
            plate_alpha1: 0.0,
            plate_alpha2: 0.0,
            plate_cutoff: 0.0,
            pad3: 0.0,
            pad4: 0.0,
        };
        let uniform = |stage: u32| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("params"),
                contents: bytemuck::bytes_of(&Params { stage, ..base }),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            })
        };
        // Discretization tables, in the order common.wgsl reads them.
        let mut tab_u: Vec<u32> = Vec::new();
        tab_u.extend(disc.force.iter().map(|p| p.link as u32));
        tab_u.extend(disc.quad.iter().map(|p| p.link as u32));
        tab_u.extend(disc.member_start.iter().map(|&v| v as u32));
        tab_u.extend(disc.members.iter().map(|m| m.0 as u32));
        tab_u.extend(disc.owner_start.iter().map(|&v| v as u32));
        tab_u.extend(disc.owners.iter().map(|o| o.0 as u32));
        tab_u.extend(disc.vertex_points.iter().map(|&v| v as u32));
        let mut tab_f: Vec<f32> = Vec::new();
        tab_f.extend(disc.force.iter().map(|p| p.s as f32));
        tab_f.extend(disc.quad.iter().map(|p| p.s as f32));
        tab_f.extend(disc.members.iter().map(|m| m.1 as f32));
        tab_f.extend(disc.owners.iter().map(|o| o.1 as f32));
        let init = |label: &str, contents: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: wgpu::BufferUsages::STORAGE,
            })
        };
        let tab_u = init("tab_u", bytemuck::cast_slice(&tab_u));
        let tab_f = init("tab_f", bytemuck::cast_slice(&tab_f));
        let src = wgpu::BufferUsages::COPY_SRC;
        let read = |label: &str, size: u64| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let buffers = Buffers {
            params: [uniform(0), uniform(1)],
            sw: storage(device, "sw", bytes(layout.sw_stride()), src),
            swu: storage(device, "swu", (16 * batch) as u64, src),
            geo: storage(device, "geo", bytes(layout.geo_stride()), src),
            mat: storage(device, "mat", bytes(layout.mat_stride()), src),
            vecs: storage(device, "vecs", bytes(layout.vec_stride()), src),
            act: storage(device, "act", bytes(sw.hinges()), wgpu::BufferUsages::empty()),
            read_sw: read("read_sw", bytes(layout.sw_stride())),
            read_swu: read("read_swu", (16 * batch) as u64),
        };
        let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
            count: None,
        };
        let rw = wgpu::BufferBindingType::Storage { read_only: false };
        let ro = wgpu::BufferBindingType::Storage { read_only: true };
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("chemoswim"),
            entries: &[
                entry(0, wgpu::BufferBindingType::Uniform),
                entry(1, rw),
                entry(2, rw),
                entry(3, rw),
                entry(4, rw),
                entry(5, rw),
                entry(6, ro),
                entry(7, ro),
                entry(8, ro),
            ],
        });
        let bind = |params: &wgpu::Buffer| {
            let all = [
                params,
                &buffers.sw,
                &buffers.swu,
                &buffers.geo,
                &buffers.mat,
                &buffers.vecs,
                &tab_u,
                &tab_f,
                &buffers.act,
            ];
            let entries: Vec<wgpu::BindGroupEntry> = all
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("chemoswim"),
                layout: &bgl,
                entries: &entries,
            })
        };
        let bind_groups = [bind(&buffers.params[0]), bind(&buffers.params[1])];
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("chemoswim"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let pipelines = KERNELS
            .iter()
            .map(|(name, code)| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(format!("{COMMON}\n{code}").into()),
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(name),
                    layout: Some(&pl),
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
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

    /// Writes the params of both stages (they differ in `stage` only).
    fn write_params(&self) {
        for (stage, buffer) in self.buffers.params.iter().enumerate() {
            let params = Params { stage: stage as u32, ..self.params };
            self.ctx.queue.write_buffer(buffer, 0, bytemuck::bytes_of(&params));
        }
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &str {
        &self.ctx.adapter
    }

    fn read(&self, buffer: &wgpu::Buffer, staging: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buffer, 0, staging, 0, bytes);
        self.ctx.queue.submit([enc.finish()]);
        let slice = staging.slice(..bytes);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        self.ctx
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::SolveFailed(format!("GPU lost while reading back: {e}")))?;
        let data =
            slice.get_mapped_range().map_err(|e| Error::SolveFailed(format!("GPU readback failed: {e}")))?.to_vec();
        staging.unmap();
        Ok(data)
    }

    fn read_sw(&self) -> Result<Vec<f32>> {
        let bytes = (self.layout.sw_stride() * self.batch * 4) as u64;
        Ok(bytemuck::pod_collect_to_vec(&self.read(&self.buffers.sw, &self.buffers.read_sw, bytes)?))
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

    fn read_swu(&self) -> Result<Vec<u32>> {
        Ok(bytemuck::pod_collect_to_vec(&self.read(
            &self.buffers.swu,
            &self.buffers.read_swu,
            (16 * self.batch) as u64,
        )?))
    }

    /// Reads back a whole device buffer (diagnostics and the kernel parity tests).
    pub fn read_buffer(&self, which: DebugBuffer) -> Result<Vec<f32>> {
        let (buffer, size) = match which {
            DebugBuffer::Geometry => (&self.buffers.geo, self.layout.geo_stride()),
            DebugBuffer::Matrix => (&self.buffers.mat, self.layout.mat_stride()),
            DebugBuffer::Vectors => (&self.buffers.vecs, self.layout.vec_stride()),
            DebugBuffer::Swimmers => (&self.buffers.sw, self.layout.sw_stride()),
        };
        let bytes = (size * self.batch * 4) as u64;
        let staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("debug read"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(bytemuck::pod_collect_to_vec(&self.read(buffer, &staging, bytes)?))
    }

    /// Per swimmer `[null, iterations, failed, wall contact]` of the current step (diagnostics).
    pub fn flags(&self) -> Result<Vec<u32>> {
        self.read_swu()
    }

    /// The buffer layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    fn grid(&self) -> (u32, u32) {
        let b = self.batch as u32;
        (b.min(65535), b.div_ceil(65535))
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
            let per_thread = (self.batch as u32).div_ceil(64);
            let (gx, gy) = self.grid();
            pass.set_bind_group(0, &self.bind_groups[0], &[]);
            pass.set_pipeline(&self.pipelines[0]);
            pass.dispatch_workgroups(per_thread, 1, 1);
            let substeps = if solve_only { 1 } else { self.substeps };
            for _ in 0..substeps {
                for stage in 0..2 {
                    if solve_only && stage == 1 {
                        break;
                    }
                    pass.set_bind_group(0, &self.bind_groups[stage], &[]);
                    pass.set_pipeline(&self.pipelines[1]);
                    pass.dispatch_workgroups(per_thread, 1, 1);
                    if self.obstacle.is_some() {
                        pass.set_pipeline(&self.pipelines[5]);
                        pass.dispatch_workgroups(gx, gy, 1);
                    }
                    pass.set_pipeline(&self.pipelines[2]);
                    pass.dispatch_workgroups(gx, gy, 1);
                    pass.set_pipeline(&self.pipelines[3]);
                    for _ in 0..self.solve.cycles {
                        pass.dispatch_workgroups(gx, gy, 1);
                    }
                    pass.set_pipeline(&self.pipelines[4]);
                    pass.dispatch_workgroups(gx, gy, 1);
                }
            }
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
}

/// Device buffers that can be read back for inspection.
#[derive(Debug, Clone, Copy)]
pub enum DebugBuffer {
    /// Links and points per swimmer.
    Geometry,
    /// The assembled systems.
    Matrix,
    /// Right-hand sides, solutions and Krylov bases.
    Vectors,
    /// The per-swimmer state block.
    Swimmers,
}

impl Backend for GpuBackend {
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
        let l = self.layout;
        let n = l.hinges;
        let mut sw = vec![0f32; l.sw_stride() * self.batch];
        for b in 0..self.batch {
            let o = b * l.sw_stride();
            for k in 0..3 {
                sw[o + k] = state.pose[3 * b + k] as f32;
            }
            for j in 0..n {
                sw[o + 3 + j] = state.theta[n * b + j] as f32;
            }
            let f = match state.flow[b] {
                None => [0.0; 4],
                Some(FlowConfig::Uniform { ux, uy }) => [1.0, ux as f32, uy as f32, 0.0],
                Some(FlowConfig::Vortices { speed, cell }) => [2.0, speed as f32, cell as f32, 0.0],
            };
            sw[o + l.flow()..o + l.flow() + 4].copy_from_slice(&f);
        }
        self.ctx.queue.write_buffer(&self.buffers.sw, 0, bytemuck::cast_slice(&sw));
        // Warm starts begin from zero.
        let zeros = vec![0f32; l.vec_stride() * self.batch];
        self.ctx.queue.write_buffer(&self.buffers.vecs, 0, bytemuck::cast_slice(&zeros));
        self.ctx.queue.write_buffer(&self.buffers.swu, 0, bytemuck::cast_slice(&vec![0u32; 4 * self.batch]));
        self.flows = state.flow.clone();
        self.time = state.time;
        Ok(())
    }

    fn state(&self) -> Result<BatchState> {
        let sw = self.read_sw()?;
        let l = self.layout;
        let n = l.hinges;
        let mut out = BatchState {
            pose: Vec::with_capacity(3 * self.batch),
            theta: Vec::with_capacity(n * self.batch),
            flow: self.flows.clone(),
            time: self.time,
        };
        for b in 0..self.batch {
            let o = b * l.sw_stride();
            out.pose.extend(sw[o..o + 3].iter().map(|&v| f64::from(v)));
            out.theta.extend(sw[o + 3..o + 3 + n].iter().map(|&v| f64::from(v)));
        }
        Ok(out)
    }

    fn step(&mut self, actions: &[f64]) -> Result<StepOutput> {
        check_actions(actions, self.batch, self.layout.hinges)?;
        self.run(actions, false)?;
        let sw = self.read_sw()?;
        let swu = self.read_swu()?;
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
            out.pose.extend(sw[o..o + 3].iter().map(|&v| f64::from(v)));
            out.theta.extend(sw[o + 3..o + 3 + l.hinges].iter().map(|&v| f64::from(v)));
            out.null[b] = swu[4 * b] == 1;
            out.iterations[b] = swu[4 * b + 1];
            let res = f64::from(sw[o + l.residual_max()]);
            out.max_residual[b] = res;
            for k in 0..v {
                out.mean_pressure[b * v + k] = f64::from(sw[o + l.pressure() + k]);
            }
            let contact = swu[4 * b + 2] == 1 && swu[4 * b + 3] == 1;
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
            } else if swu[4 * b + 2] == 1 {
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
                let start = o + 3 * l.state_len();
                let y = &sw[start..start + l.state_len()];
                out.pose[3 * b..3 * b + 3].copy_from_slice(&[f64::from(y[0]), f64::from(y[1]), f64::from(y[2])]);
                for (t, &v) in out.theta[b * l.hinges..(b + 1) * l.hinges].iter_mut().zip(&y[3..]) {
                    *t = f64::from(v);
                }
                (out.null[b], out.contact[b]) = (true, true);
                put_back.push((o, y.to_vec()));
            } else {
                out.substeps += self.substeps;
            }
        }
        for (o, y) in put_back {
            self.ctx.queue.write_buffer(&self.buffers.sw, (4 * o) as u64, bytemuck::cast_slice(&y));
        }
        self.time += self.cfg.time.rl_step;
        Ok(out)
    }

    fn set_wall(&mut self, wall: Option<BatchWall>) -> Result<()> {
        let p = &mut self.params;
        match &wall {
            None => {
                (p.wall, p.wall_y, p.steric, p.alpha1, p.alpha2, p.cutoff) = (0, 0.0, 0, 0.0, 0.0, 0.0);
            }
            Some(w) => {
                w.validate()?;
                (p.wall, p.wall_y) = (1, w.wall.y as f32);
                (p.steric, p.alpha1, p.alpha2, p.cutoff) = match w.steric {
                    None => (0, 0.0, 0.0, 0.0),
                    Some(st) => (1, st.alpha1 as f32, st.alpha2 as f32, st.cutoff as f32),
                };
            }
        }
        self.write_params();
        self.wall = wall;
        Ok(())
    }

    fn wall(&self) -> Option<BatchWall> {
        self.wall
    }

    /// The plate on the GPU (see the module doc): steric force, contact and, with
    /// [`PlateHydrodynamics::TangentPlane`], its image plane, with or without a wall.
    fn set_obstacle(&mut self, obstacle: Option<BatchObstacle>) -> Result<()> {
        let p = &mut self.params;
        match &obstacle {
            None => {
                (p.plate, p.plate_images) = (0, 0);
                (p.plate_height, p.plate_half_length, p.plate_amplitude, p.plate_half_width, p.plate_thickness) =
                    (0.0, 0.0, 0.0, 0.0, 0.0);
                (p.plate_alpha1, p.plate_alpha2, p.plate_cutoff) = (0.0, 0.0, 0.0);
            }
            Some(o) => {
                o.validate()?;
                let pl = &o.plate;
                p.plate = 1;
                p.plate_images = u32::from(o.hydrodynamics == PlateHydrodynamics::TangentPlane);
                (p.plate_height, p.plate_half_length, p.plate_amplitude, p.plate_half_width, p.plate_thickness) = (
                    pl.height as f32,
                    pl.half_length as f32,
                    pl.bump_amplitude as f32,
                    pl.bump_half_width as f32,
                    pl.thickness as f32,
                );
                (p.plate_alpha1, p.plate_alpha2, p.plate_cutoff) =
                    (o.steric.alpha1 as f32, o.steric.alpha2 as f32, o.steric.cutoff as f32);
            }
        }
        self.write_params();
        self.obstacle = obstacle;
        Ok(())
    }

    fn obstacle(&self) -> Option<BatchObstacle> {
        self.obstacle
    }
}
