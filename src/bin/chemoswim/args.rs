//! Argument types every subcommand shares, and the `--backend` choice.

use anyhow::{Result, bail};
use chemoswim::gpu::{AdapterChoice, GpuContext, Opened};
use chemoswim::sim::stokes::Medium;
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

/// `--medium`.
#[derive(Clone, Copy, ValueEnum)]
pub enum MediumArg {
    Newtonian,
    Brinkman,
}

/// `--medium` and `--alpha`: the fluid, where a subcommand lets it be chosen.
#[derive(clap::Args)]
pub struct MediumArgs {
    /// The fluid: newtonian (Stokes flow) or brinkman (a gel-like porous medium; give --alpha).
    #[arg(long, value_enum)]
    medium: Option<MediumArg>,
    /// The Brinkman medium's resistance alpha (1 / L; permeability 1 / alpha^2).
    #[arg(long, allow_hyphen_values = true)]
    alpha: Option<f64>,
}

impl MediumArgs {
    /// The medium given, `None` when neither flag is; `--alpha` belongs to `--medium brinkman`.
    pub fn medium(&self) -> Result<Option<Medium>> {
        let m = match (self.medium, self.alpha) {
            (None, None) => return Ok(None),
            (Some(MediumArg::Newtonian), None) => Medium::Newtonian,
            (Some(MediumArg::Brinkman), Some(alpha)) => Medium::Brinkman { alpha },
            (Some(MediumArg::Brinkman), None) => bail!("--medium brinkman needs --alpha A (the resistance, 1 / L)"),
            (_, Some(_)) => bail!(
                "--alpha is the Brinkman medium's resistance: give --medium brinkman too (the asymmetric bound's factor is --bound-alpha)"
            ),
        };
        m.validate()?;
        Ok(Some(m))
    }
}

/// `--backend`.
#[derive(Clone, Copy, ValueEnum)]
pub enum BackendArg {
    Auto,
    Cpu,
    Gpu,
}

/// Resolves `--backend`: `Some(device)` for the GPU, `None` for the CPU. `gpu` takes the best
/// adapter there is, a software one included, and is an error without any; `auto` takes a
/// hardware adapter only and otherwise the CPU, saying which and why.
pub fn choose_backend(arg: BackendArg) -> Result<Option<Arc<GpuContext>>> {
    match arg {
        BackendArg::Cpu => Ok(None),
        BackendArg::Gpu => match GpuContext::open(AdapterChoice::Any)? {
            Opened::Device(ctx) => {
                let kind = if ctx.is_software() { ", a software rasterizer: --backend cpu is faster" } else { "" };
                eprintln!("backend: gpu ({}{kind})", ctx.adapter);
                Ok(Some(ctx))
            }
            Opened::Missing(why) => bail!("--backend gpu: {why}"),
        },
        BackendArg::Auto => match GpuContext::open(AdapterChoice::Hardware)? {
            Opened::Device(ctx) => {
                eprintln!("backend: auto took gpu ({})", ctx.adapter);
                Ok(Some(ctx))
            }
            Opened::Missing(why) => {
                eprintln!("backend: auto uses cpu: {why} (--backend gpu takes a software adapter)");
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
