//! `chemoswim simulate`: a prescribed gait, its trajectory (CSV) and summary (JSON).

use crate::args::{BackendArg, Format, print_json};
use anyhow::{Context, Result, bail};
use chemoswim::tools::simulate::{self, SimulateConfig};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// TOML config; without it a built-in travelling wave on the N = 9 chain.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder (overrides the config's `output`).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Backend: prescribed gaits (rates varying within an RL step) run on the CPU; `gpu`
    /// is refused, `auto` says it uses the CPU.
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendArg,
    /// Output format of the printed summary.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
}

pub fn run(a: Args) -> Result<()> {
    match a.backend {
        BackendArg::Cpu => {}
        BackendArg::Auto => eprintln!("backend: auto uses cpu (prescribed gaits are integrated on the CPU)"),
        BackendArg::Gpu => bail!(
            "--backend gpu: `simulate` integrates prescribed gaits, whose rates vary within an RL step, on the CPU only; the GPU backend runs RL steps (see `bench --backend gpu`)"
        ),
    }
    let mut cfg = match &a.config {
        Some(path) => SimulateConfig::from_file(path)?,
        None => SimulateConfig::builtin(),
    };
    if let Some(o) = a.output {
        cfg.output = Some(o.display().to_string());
    }
    let (samples, summary) = simulate::run(&cfg)?;
    let dir = PathBuf::from(cfg.output.clone().unwrap_or_else(|| "runs/simulate".into()));
    simulate::write_outputs(&dir, &samples, &summary).with_context(|| format!("writing to {}", dir.display()))?;
    match a.format {
        Format::Json => print_json(&summary)?,
        Format::Text => println!(
            "{} N = {}: {} periods, mean speed {:.5} Omega_hat L, {:.5} L per period, rotation {:+.2e}",
            summary.swimmer,
            summary.hinges,
            summary.periods.unwrap_or(0),
            summary.mean_speed,
            summary.displacement_per_period.unwrap_or(f64::NAN),
            summary.mean_rotation_rate
        ),
    }
    eprintln!(
        "wrote {}/trajectory.csv and summary.json ({} solves in {:.2} s)",
        dir.display(),
        summary.solves,
        summary.wall_seconds
    );
    Ok(())
}
