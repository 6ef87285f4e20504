//! `chemoswim train`: a skill or, with `[high]`, the upper level; Ctrl-C checkpoints.

use crate::args::{BackendArg, choose_backend, print_json};
use anyhow::{Context, Result};
use chemoswim::env::EnvBackend;
use chemoswim::gpu::GpuSolve;
use chemoswim::hierarchy::train::{RunOptions, TrainConfig, TrainReport, train};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(clap::Args)]
pub struct Args {
    /// Training config (TOML); see configs/skills/.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue this run folder from its last checkpoint (its frozen config is used).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Where run folders are created.
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Override the config's iterations.
    #[arg(long)]
    iterations: Option<usize>,
    /// Override the run name.
    #[arg(long)]
    name: Option<PathBuf>,
    /// Backend of the swimmers: cpu (f64, default) or gpu (f32).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendArg,
    /// Stop after this many iterations of this invocation (a checkpoint is written).
    #[arg(long)]
    stop_after: Option<usize>,
}

pub fn run(a: Args) -> Result<()> {
    let mut cfg = match &a.config {
        Some(path) => TrainConfig::from_file(path)?,
        None => TrainConfig::builtin(),
    };
    if let Some(n) = a.iterations {
        cfg.iterations = n;
    }
    if let Some(n) = a.name {
        cfg.name = n.display().to_string();
    }
    let backend = match choose_backend(a.backend)? {
        Some(ctx) => EnvBackend::Gpu(ctx, GpuSolve::default()),
        None => EnvBackend::Cpu { threads: cfg.threads },
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("second Ctrl-C: stopping at once (the last checkpoint stays)");
            std::process::exit(130);
        }
        eprintln!("Ctrl-C: finishing this iteration and writing a checkpoint (Ctrl-C again to stop at once)");
    })
    .context("installing the Ctrl-C handler")?;
    let opts = RunOptions {
        runs_dir: a.runs,
        resume: a.resume.clone(),
        backend,
        stop,
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
        max_iterations: a.stop_after,
    };
    let summary = train(&cfg, &opts).with_context(|| match &a.resume {
        Some(dir) => format!("--resume {}", dir.display()),
        None => format!("training {}", cfg.name),
    })?;
    print_json(&TrainReport::new(&summary, &cfg))
}
