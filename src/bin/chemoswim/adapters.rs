//! `chemoswim adapters`: the GPU adapters this machine offers, which one `--backend gpu` and
//! `--backend auto` take, their limits and the largest batches that fit them.

use crate::args::{Format, print_json};
use anyhow::Result;
use chemoswim::batch::BatchConfig;
use chemoswim::gpu::{GpuSolve, largest_batch, survey};
use chemoswim::sim::swimmer::Swimmer;

#[derive(clap::Args)]
pub struct Args {
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

/// The largest batches of the paper's chain (N = 9) and ring (N = 20) with stored systems
/// and matrix-free, under the paper's bound rule.
#[derive(serde::Serialize)]
struct Batches {
    chain_stored: usize,
    chain_matrix_free: usize,
    ring_stored: usize,
    ring_matrix_free: usize,
}

#[derive(serde::Serialize)]
struct Row {
    #[serde(flatten)]
    adapter: chemoswim::gpu::AdapterSummary,
    largest_batch: Batches,
}

pub fn run(a: Args) -> Result<()> {
    let fit = |sw: Swimmer, matrix_free: bool, limits: &wgpu::Limits| -> Result<usize> {
        Ok(largest_batch(&BatchConfig::new(sw), &GpuSolve { matrix_free, ..GpuSolve::default() }, limits)?)
    };
    let (chain, ring) = (Swimmer::chain(9)?, Swimmer::ring(20)?);
    let mut rows = Vec::new();
    for adapter in survey() {
        let l = &adapter.limits.all;
        let largest_batch = Batches {
            chain_stored: fit(chain, false, l)?,
            chain_matrix_free: fit(chain, true, l)?,
            ring_stored: fit(ring, false, l)?,
            ring_matrix_free: fit(ring, true, l)?,
        };
        rows.push(Row { adapter, largest_batch });
    }
    match a.format {
        Format::Json => print_json(&rows)?,
        Format::Text => {
            if rows.is_empty() {
                println!(
                    "no adapter on {:?} (a Vulkan driver is needed, e.g. mesa-vulkan-drivers)",
                    chemoswim::gpu::searched_backends()
                );
            }
            for r in &rows {
                let (s, l, b) = (&r.adapter, &r.adapter.limits, &r.largest_batch);
                let taken = match (s.taken_by_gpu, s.taken_by_auto) {
                    (true, true) => "taken by --backend gpu and auto",
                    (true, false) => "taken by --backend gpu (auto: not hardware)",
                    (false, true) => "taken by --backend auto",
                    (false, false) => "not taken",
                };
                println!("{} ({}, {}; {}): {taken}", s.name, s.device_type, s.backend, s.driver);
                println!(
                    "  storage binding {} MiB, buffer {} MiB, {} storage buffers per stage, workgroup memory {} KiB, \
                     {} invocations per workgroup, subgroups {}",
                    l.max_storage_buffer_binding_size >> 20,
                    l.max_buffer_size >> 20,
                    l.max_storage_buffers_per_shader_stage,
                    l.max_compute_workgroup_storage_size >> 10,
                    l.max_compute_invocations_per_workgroup,
                    if l.subgroups {
                        format!("{}-{} wide", l.min_subgroup_size, l.max_subgroup_size)
                    } else {
                        "no".into()
                    },
                );
                println!(
                    "  largest batch: chain N = 9 {} stored, {} matrix-free; ring N = 20 {} stored, {} matrix-free",
                    b.chain_stored, b.chain_matrix_free, b.ring_stored, b.ring_matrix_free
                );
            }
        }
    }
    Ok(())
}
