//! The device buffers of a batch (their creation, the bind groups that hand them to the
//! kernels), the upload of a batch's state and the read-backs.

use super::context::GpuContext;
use super::layout::{FLAGS_LEN, FLOW_NONE, FLOW_UNIFORM, FLOW_VORTICES, Layout, Params};
use crate::batch::BatchState;
use crate::error::{Result, invalid};
use crate::sim::stokes::Discretization;
use crate::sim::stokes::flow::FlowConfig;
use wgpu::util::DeviceExt;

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

/// Every buffer of a batch, with the staging buffers of the per-step read-backs.
pub(super) struct Buffers {
    /// The uniform of each RK stage.
    pub params: [wgpu::Buffer; 2],
    /// Per-swimmer f32 state block ([`Layout::sw_stride`]).
    pub sw: wgpu::Buffer,
    /// Per-swimmer u32 flags (`FLAGS_LEN` each).
    pub swu: wgpu::Buffer,
    /// Per-swimmer geometry ([`Layout::geo_stride`]).
    pub geo: wgpu::Buffer,
    /// Per-swimmer system ([`Layout::mat_stride`]).
    pub mat: wgpu::Buffer,
    /// Per-swimmer right-hand side, solution and Krylov basis ([`Layout::vec_stride`]).
    pub vecs: wgpu::Buffer,
    /// Per-swimmer scaled actions, then (with the `stop` rule) the stroke plans.
    pub act: wgpu::Buffer,
    /// The discretization's u32 table.
    pub tab_u: wgpu::Buffer,
    /// The discretization's f32 table.
    pub tab_f: wgpu::Buffer,
    /// Staging for `sw`.
    pub read_sw: wgpu::Buffer,
    /// Staging for `swu`.
    pub read_swu: wgpu::Buffer,
}

/// Bytes of `floats` 4-byte values per swimmer for `batch` swimmers.
fn bytes_for(floats: usize, batch: usize) -> u64 {
    (floats * batch * 4) as u64
}

/// 4-byte values per swimmer of the widest per-swimmer buffer (`plan`: the stroke plan's values
/// per swimmer, after the actions).
pub(super) fn widest_per_swimmer(layout: &Layout, plan: usize) -> usize {
    layout.mat_stride().max(layout.vec_stride()).max(layout.geo_stride()).max(layout.shape + plan)
}

/// Bytes of one storage binding under `limits`.
pub(super) fn max_binding(limits: &wgpu::Limits) -> u64 {
    limits.max_storage_buffer_binding_size.min(limits.max_buffer_size)
}

/// Refuses a batch whose widest per-swimmer buffer does not fit one storage binding.
pub(super) fn check_fits(ctx: &GpuContext, layout: &Layout, batch: usize, plan: usize) -> Result<()> {
    let max_binding = max_binding(&ctx.limits);
    let widest = widest_per_swimmer(layout, plan);
    if bytes_for(widest, batch) > max_binding {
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
    Ok(())
}

/// The discretization tables `tab_u` and `tab_f`, each section at `layout`'s offset for it
/// (where the kernels read it).
fn tables(disc: &Discretization, layout: &Layout) -> (Vec<u32>, Vec<f32>) {
    fn section<T>(table: &mut Vec<T>, start: usize, values: impl Iterator<Item = T>) {
        assert_eq!(table.len(), start, "a discretization table's section is out of place");
        table.extend(values);
    }
    let l = layout;
    let mut tab_u: Vec<u32> = Vec::with_capacity(l.tab_u_len());
    section(&mut tab_u, l.force_link(), disc.force.iter().map(|p| p.link as u32));
    section(&mut tab_u, l.quad_link(), disc.quad.iter().map(|p| p.link as u32));
    section(&mut tab_u, l.member_start(), disc.member_start.iter().map(|&v| v as u32));
    section(&mut tab_u, l.member_q(), disc.members.iter().map(|m| m.0 as u32));
    section(&mut tab_u, l.owner_start(), disc.owner_start.iter().map(|&v| v as u32));
    section(&mut tab_u, l.owner_j(), disc.owners.iter().map(|o| o.0 as u32));
    section(&mut tab_u, l.vertex_point(), disc.vertex_points.iter().map(|&v| v as u32));
    section(&mut tab_u, l.tab_u_len(), std::iter::empty());
    let mut tab_f: Vec<f32> = Vec::with_capacity(l.tab_f_len());
    section(&mut tab_f, l.force_s(), disc.force.iter().map(|p| p.s as f32));
    section(&mut tab_f, l.quad_s(), disc.quad.iter().map(|p| p.s as f32));
    section(&mut tab_f, l.member_w(), disc.members.iter().map(|m| m.1 as f32));
    section(&mut tab_f, l.owner_w(), disc.owners.iter().map(|o| o.1 as f32));
    section(&mut tab_f, l.tab_f_len(), std::iter::empty());
    (tab_u, tab_f)
}

/// A storage buffer of `bytes` (at least 16) that can be written, with the usages `extra`.
fn storage(device: &wgpu::Device, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
        mapped_at_creation: false,
    })
}

/// A staging buffer of `bytes` (at least 16) to map for reading.
fn staging(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

impl Buffers {
    /// The buffers of `batch` swimmers laid out as `layout`, with `plan` values per swimmer of
    /// stroke plan after the actions (0 without the `stop` rule), the uniforms of both stages
    /// from `params` (stage 0) and the tables of `disc`.
    pub fn new(
        device: &wgpu::Device,
        layout: &Layout,
        batch: usize,
        plan: usize,
        params: &Params,
        disc: &Discretization,
    ) -> Self {
        let bytes = |floats: usize| bytes_for(floats, batch);
        let uniform = |stage: u32| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("params"),
                contents: bytemuck::bytes_of(&params.at_stage(stage)),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            })
        };
        let (tab_u, tab_f) = tables(disc, layout);
        let table = |label: &str, contents: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: wgpu::BufferUsages::STORAGE,
            })
        };
        let src = wgpu::BufferUsages::COPY_SRC;
        let flags = bytes(FLAGS_LEN as usize);
        Self {
            params: [uniform(0), uniform(1)],
            sw: storage(device, "sw", bytes(layout.sw_stride()), src),
            swu: storage(device, "swu", flags, src),
            geo: storage(device, "geo", bytes(layout.geo_stride()), src),
            mat: storage(device, "mat", bytes(layout.mat_stride()), src),
            vecs: storage(device, "vecs", bytes(layout.vec_stride()), src),
            act: storage(device, "act", bytes(layout.shape + plan), wgpu::BufferUsages::empty()),
            tab_u: table("tab_u", bytemuck::cast_slice(&tab_u)),
            tab_f: table("tab_f", bytemuck::cast_slice(&tab_f)),
            read_sw: staging(device, "read_sw", bytes(layout.sw_stride())),
            read_swu: staging(device, "read_swu", flags),
        }
    }

    /// The layout of the kernels' bindings (`@group(0)` of `shaders/common.wgsl`).
    pub fn bind_group_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
        let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
            count: None,
        };
        let rw = wgpu::BufferBindingType::Storage { read_only: false };
        let ro = wgpu::BufferBindingType::Storage { read_only: true };
        device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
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
        })
    }

    /// The bind groups of both RK stages (they differ in the uniform only), for `layout`.
    pub fn bind_groups(&self, device: &wgpu::Device, layout: &wgpu::BindGroupLayout) -> [wgpu::BindGroup; 2] {
        let bind = |params: &wgpu::Buffer| {
            // In binding order.
            let all =
                [params, &self.sw, &self.swu, &self.geo, &self.mat, &self.vecs, &self.tab_u, &self.tab_f, &self.act];
            let entries: Vec<wgpu::BindGroupEntry> = all
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some("chemoswim"), layout, entries: &entries })
        };
        [bind(&self.params[0]), bind(&self.params[1])]
    }

    /// Writes the uniforms of both stages from `params` (stage 0).
    pub fn write_params(&self, queue: &wgpu::Queue, params: &Params) {
        for (stage, buffer) in self.params.iter().enumerate() {
            queue.write_buffer(buffer, 0, bytemuck::bytes_of(&params.at_stage(stage as u32)));
        }
    }

    /// Uploads `state` (pose, angles and flow of every swimmer), zeroes the warm starts and
    /// the flags.
    pub fn upload_state(&self, queue: &wgpu::Queue, layout: &Layout, state: &BatchState) {
        let batch = state.len();
        let n = layout.shape;
        let mut sw = vec![0f32; layout.sw_stride() * batch];
        for b in 0..batch {
            let o = b * layout.sw_stride() + layout.y0();
            for k in 0..3 {
                sw[o + k] = state.pose[3 * b + k] as f32;
            }
            for j in 0..n {
                sw[o + 3 + j] = state.theta[n * b + j] as f32;
            }
            let f = flow_block(state.flow[b]);
            let at = b * layout.sw_stride() + layout.flow();
            sw[at..at + 4].copy_from_slice(&f);
        }
        queue.write_buffer(&self.sw, 0, bytemuck::cast_slice(&sw));
        // Warm starts begin from zero.
        let zeros = vec![0f32; layout.vec_stride() * batch];
        queue.write_buffer(&self.vecs, 0, bytemuck::cast_slice(&zeros));
        queue.write_buffer(&self.swu, 0, bytemuck::cast_slice(&vec![0u32; FLAGS_LEN as usize * batch]));
    }

    /// Copies the first `bytes` of `buffer` to `staging` and reads them back.
    fn read(ctx: &GpuContext, buffer: &wgpu::Buffer, staging: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buffer, 0, staging, 0, bytes);
        ctx.queue.submit([enc.finish()]);
        let slice = staging.slice(..bytes);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        ctx.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| ctx.failure("a read-back", e))?;
        let data = slice.get_mapped_range().map_err(|e| ctx.failure("a read-back", e))?.to_vec();
        staging.unmap();
        Ok(data)
    }

    /// The state blocks of `batch` swimmers.
    pub fn read_sw(&self, ctx: &GpuContext, layout: &Layout, batch: usize) -> Result<Vec<f32>> {
        let bytes = bytes_for(layout.sw_stride(), batch);
        Ok(bytemuck::pod_collect_to_vec(&Self::read(ctx, &self.sw, &self.read_sw, bytes)?))
    }

    /// The flags of `batch` swimmers (`FLAGS_LEN` each).
    pub fn read_swu(&self, ctx: &GpuContext, batch: usize) -> Result<Vec<u32>> {
        let bytes = bytes_for(FLAGS_LEN as usize, batch);
        Ok(bytemuck::pod_collect_to_vec(&Self::read(ctx, &self.swu, &self.read_swu, bytes)?))
    }

    /// The whole of buffer `which` for `batch` swimmers, through a staging buffer of its own.
    pub fn read_debug(&self, ctx: &GpuContext, layout: &Layout, batch: usize, which: DebugBuffer) -> Result<Vec<f32>> {
        let (buffer, size) = match which {
            DebugBuffer::Geometry => (&self.geo, layout.geo_stride()),
            DebugBuffer::Matrix => (&self.mat, layout.mat_stride()),
            DebugBuffer::Vectors => (&self.vecs, layout.vec_stride()),
            DebugBuffer::Swimmers => (&self.sw, layout.sw_stride()),
        };
        let bytes = bytes_for(size, batch);
        let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("debug read"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(bytemuck::pod_collect_to_vec(&Self::read(ctx, buffer, &staging, bytes)?))
    }
}

/// A swimmer's flow block `(kind, a, b, 0)`, `kind` one of the `FLOW_` constants.
fn flow_block(flow: Option<FlowConfig>) -> [f32; 4] {
    match flow {
        None => [FLOW_NONE as f32, 0.0, 0.0, 0.0],
        Some(FlowConfig::Uniform { ux, uy }) => [FLOW_UNIFORM as f32, ux as f32, uy as f32, 0.0],
        Some(FlowConfig::Vortices { speed, cell }) => [FLOW_VORTICES as f32, speed as f32, cell as f32, 0.0],
    }
}
