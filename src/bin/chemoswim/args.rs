//! Argument types every subcommand shares, and the `--backend` choice.

use anyhow::{Result, bail};
use chemoswim::gpu::GpuContext;
use chemoswim::sim::swimmer::Topology;
use clap::ValueEnum;
use std::sync::Arc;

/// How a subcommand prints its report.
#[derive(Clone, Copy, ValueEnum)]
pub enum Format {
    Json,
    Text,
}

/// `--swimmer`.
#[derive(Clone, Copy, ValueEnum)]
pub enum SwimmerArg {
    Chain,
    Ring,
}

impl From<SwimmerArg> for Topology {
    fn from(s: SwimmerArg) -> Self {
        match s {
            SwimmerArg::Chain => Topology::Chain,
            SwimmerArg::Ring => Topology::Ring,
        }
    }
}

/// `--backend`.
#[derive(Clone, Copy, ValueEnum)]
pub enum BackendArg {
    Auto,
    Cpu,
    Gpu,
}

/// Resolves `--backend`: `Some(device)` for the GPU, `None` for the CPU. `auto` says which
/// adapter it took; `gpu` without an adapter is an error.
pub fn choose_backend(arg: BackendArg) -> Result<Option<Arc<GpuContext>>> {
    match arg {
        BackendArg::Cpu => Ok(None),
        BackendArg::Gpu => match GpuContext::new()? {
            Some(ctx) => {
                eprintln!("backend: gpu ({})", ctx.adapter);
                Ok(Some(ctx))
            }
            None => bail!("--backend gpu: no GPU adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers)"),
        },
        BackendArg::Auto => match GpuContext::new()? {
            Some(ctx) => {
                eprintln!("backend: auto took gpu ({})", ctx.adapter);
                Ok(Some(ctx))
            }
            None => {
                eprintln!("backend: auto found no GPU adapter, using cpu");
                Ok(None)
            }
        },
    }
}

/// Prints `report` as pretty JSON; a closed pipe (`| head`) ends the output quietly.
pub fn print_json(report: &impl serde::Serialize) -> Result<()> {
    use std::io::Write;
    let text = serde_json::to_string_pretty(report)?;
    match writeln!(std::io::stdout().lock(), "{text}") {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}
