//! `chemoswim train`: a skill or, with `[high]`, the upper level; Ctrl-C checkpoints.

use crate::args::{BackendArg, choose_backend, print_json};
use crate::slurm::{self, Missing, SlurmArgs};
use anyhow::{Context, Result, bail};
use chemoswim::env::EnvBackend;
use chemoswim::gpu::GpuSolve;
use chemoswim::hierarchy::train::{Metrics, read_metrics};
use chemoswim::hierarchy::train::{RunOptions, TrainConfig, TrainReport, train};
use chemoswim::tools::slurm::Task;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(clap::Args, Clone)]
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
    /// Override the config's iterations (with --resume: the run's new total, to train a finished run on).
    #[arg(long)]
    iterations: Option<usize>,
    /// Override the run name.
    #[arg(long)]
    name: Option<PathBuf>,
    /// With --resume: change a setting of the run from here on, KEY=VALUE with KEY dotted into
    /// its frozen config (e.g. `scenario.env.reward.turn=20`); repeatable. Recorded in the
    /// run's config.toml and changes.log.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Backend of the swimmers: cpu (f64, default) or gpu (f32).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendArg,
    /// Stop after this many iterations of this invocation (a checkpoint is written).
    #[arg(long)]
    stop_after: Option<usize>,
    /// Override the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Train one run per seed (`1-8`, `1,3,5`, `1-4,9`), named <name>-seed-<s>, one after the
    /// other or, with --slurm, as array tasks; then a summary figure of every seed's learning
    /// curve with their mean and spread (<runs>/<name>-seeds.png/.svg).
    #[arg(long)]
    seeds: Option<String>,
    /// Resume the run <runs>/<name> if it has a checkpoint, else start it under that very
    /// name: what a resubmitted array task does.
    #[arg(long = "continue", hide = true)]
    continue_: bool,
    #[command(flatten)]
    slurm: SlurmArgs,
}

/// The flag Ctrl-C (or SIGTERM, as Slurm sends at a time limit) sets: the run finishes its
/// iteration and writes a checkpoint; a second signal stops at once. Installed once (a seeds
/// run trains several runs in one process).
fn stop_flag() -> Result<Arc<AtomicBool>> {
    static STOP: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    if let Some(s) = STOP.get() {
        s.store(false, Ordering::SeqCst);
        return Ok(s.clone());
    }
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
    Ok(STOP.get_or_init(|| stop).clone())
}

/// `--seeds`: ranges and single seeds, comma separated.
fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || format!("--seeds {text}: `{part}` is not a seed or a range a-b");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (a.trim().parse().with_context(bad)?, b.trim().parse().with_context(bad)?);
                if b < a || b - a >= 10_000 {
                    bail!("--seeds {text}: the range {part} must run upwards over at most 10,000 seeds");
                }
                seeds.extend(a..=b);
            }
            None => seeds.push(part.parse().with_context(bad)?),
        }
    }
    seeds.sort_unstable();
    seeds.dedup();
    if seeds.is_empty() {
        bail!("--seeds {text}: give at least one seed");
    }
    Ok(seeds)
}

/// The config of `a` (its file or the built-in one, with the overrides).
fn config_of(a: &Args) -> Result<TrainConfig> {
    let mut cfg = match &a.config {
        Some(path) => TrainConfig::from_file(path)?,
        None => TrainConfig::builtin(),
    };
    if let Some(n) = a.iterations {
        cfg.iterations = n;
    }
    if let Some(n) = &a.name {
        cfg.name = n.display().to_string();
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    Ok(cfg)
}

/// The run name of seed `s`.
fn seed_name(name: &str, s: u64) -> String {
    format!("{name}-seed-{s}")
}

/// Every seed's run of `--seeds`: here one after the other, or as a job array.
fn run_seeds(a: &Args, seeds: &[u64]) -> Result<()> {
    if a.resume.is_some() {
        bail!("--seeds and --resume: resume one seed's run folder at a time (or collect a --slurm job)");
    }
    let cfg = config_of(a)?;
    if a.slurm.slurm {
        let tasks = seeds
            .iter()
            .map(|&s| Task {
                args: vec![
                    "--seed".into(),
                    s.to_string(),
                    "--name".into(),
                    seed_name(&cfg.name, s),
                    "--continue".into(),
                ],
                label: format!("seed {s}"),
            })
            .collect();
        let dir = a.runs.join(format!("{}-seeds", cfg.name)).join("slurm");
        let mut command = slurm::command_without_slurm();
        if !command.iter().any(|x| x == "--runs" || x.starts_with("--runs=")) {
            command.extend(["--runs".into(), a.runs.display().to_string()]);
        }
        if slurm::submit(&a.slurm, &format!("chemoswim-train-{}", cfg.name), &dir, command, tasks, None)? {
            return collect_seeds(a, &cfg, seeds).and_then(slurm::none_missing);
        }
        return Ok(());
    }
    for &s in seeds {
        let one = Args {
            seed: Some(s),
            name: Some(seed_name(&cfg.name, s).into()),
            seeds: None,
            continue_: true,
            ..a.clone()
        };
        eprintln!("seed {s}:");
        run(one)?;
    }
    match collect_seeds(a, &cfg, seeds)? {
        None => Ok(()),
        Some(Missing(m)) => {
            bail!("{} seeds did not reach their last iteration (interrupted): the same command goes on", m.len())
        }
    }
}

/// The seeds' runs put together: those not at their last iteration are missing (their task
/// indices returned); with all there, the summary figure.
fn collect_seeds(a: &Args, cfg: &TrainConfig, seeds: &[u64]) -> Result<Option<Missing>> {
    let mut missing = Vec::new();
    let mut runs = Vec::new();
    for (k, &s) in seeds.iter().enumerate() {
        let dir = a.runs.join(seed_name(&cfg.name, s));
        match read_metrics(&dir) {
            Ok(m) if m.len() >= cfg.iterations => runs.push((s, m)),
            _ => missing.push(k),
        }
    }
    if !missing.is_empty() {
        return Ok(Some(Missing(missing)));
    }
    let stem = a.runs.join(format!("{}-seeds", cfg.name));
    for f in seeds_figure(&stem, &cfg.name, cfg.high.is_some(), &runs)? {
        eprintln!("wrote {}", f.display());
    }
    Ok(None)
}

/// Every seed's learning curve with the mean over seeds and the mean +- one standard
/// deviation: the reward, and the distance to the target (upper level) or the pressure
/// difference (a skill).
fn seeds_figure(stem: &Path, name: &str, high: bool, runs: &[(u64, Vec<Metrics>)]) -> Result<Vec<PathBuf>> {
    type Measure = Box<dyn Fn(&Metrics) -> f64>;
    let measure: Measure = if high {
        Box::new(|m: &Metrics| m.stat("distance_to_target").unwrap_or(0.0))
    } else {
        Box::new(|m: &Metrics| m.stat("pressure_difference").unwrap_or(0.0))
    };
    let (suffix, label) = if high { ("distance", "mean distance to target") } else { ("pressure", "p_front - p_rear") };
    let reward: Measure = Box::new(|m: &Metrics| m.mean_reward);
    let mut files = Vec::new();
    for (suffix, label, f) in [("reward", "mean reward", &reward), (suffix, label, &measure)] {
        let mut lines: Vec<(String, Vec<(f64, f64)>)> = runs
            .iter()
            .map(|(s, m)| (format!("seed {s}"), m.iter().map(|x| (x.iteration as f64, f(x))).collect()))
            .collect();
        let len = runs.iter().map(|r| r.1.len()).min().unwrap_or(0);
        let stats: Vec<(f64, f64, f64)> = (0..len)
            .map(|i| {
                let v: Vec<f64> = runs.iter().map(|r| f(&r.1[i])).collect();
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
                (runs[0].1[i].iteration as f64, mean, sd)
            })
            .collect();
        lines.push(("mean over seeds".into(), stats.iter().map(|&(x, m, _)| (x, m)).collect()));
        lines.push(("mean - sd".into(), stats.iter().map(|&(x, m, sd)| (x, m - sd)).collect()));
        lines.push(("mean + sd".into(), stats.iter().map(|&(x, m, sd)| (x, m + sd)).collect()));
        let title = format!("{name}: {} seeds", runs.len());
        let stem = stem.with_file_name(format!("{}-{suffix}", stem.file_name().unwrap_or_default().to_string_lossy()));
        files.extend(chemoswim::tools::plot::series(&stem, &title, "iteration", label, &lines)?);
    }
    Ok(files)
}

/// `chemoswim collect` of a `train --seeds --slurm` job.
pub fn collect(a: Args) -> Result<Option<Missing>> {
    let seeds = parse_seeds(a.seeds.as_deref().unwrap_or_default())?;
    let cfg = config_of(&a)?;
    collect_seeds(&a, &cfg, &seeds)
}

/// The `--set KEY=VALUE` pairs (resumed runs only: a new run takes its config file).
fn settings(a: &Args) -> Result<Vec<(String, String)>> {
    if !a.set.is_empty() && a.resume.is_none() {
        bail!("--set changes a resumed run (--resume DIR); a new run takes its settings from --config");
    }
    a.set
        .iter()
        .map(|kv| match kv.split_once('=') {
            Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.trim().to_string())),
            _ => bail!("--set {kv}: expected KEY=VALUE (e.g. scenario.env.reward.turn=20)"),
        })
        .collect()
}

pub fn run(a: Args) -> Result<()> {
    // A task of a seeds job names its seed: it trains that one.
    if let (Some(seeds), None) = (&a.seeds, a.seed) {
        return run_seeds(&a, &parse_seeds(seeds)?);
    }
    if a.slurm.slurm {
        bail!("--slurm trains several seeds as array tasks: give --seeds (e.g. --seeds 1-8)");
    }
    let cfg = config_of(&a)?;
    let mut resume = a.resume.clone();
    if a.continue_ && resume.is_none() {
        let dir = a.runs.join(&cfg.name);
        if dir.join("checkpoints/latest").exists() {
            resume = Some(dir);
        } else if dir.exists() {
            // Killed before its first checkpoint: start it again under the same name.
            std::fs::remove_dir_all(&dir).with_context(|| dir.display().to_string())?;
        }
    }
    let backend = match choose_backend(a.backend)? {
        Some(ctx) => EnvBackend::Gpu(ctx, GpuSolve::default()),
        None => EnvBackend::Cpu { threads: cfg.threads },
    };
    let stop = stop_flag()?;
    let opts = RunOptions {
        runs_dir: a.runs.clone(),
        resume: resume.clone(),
        backend,
        stop,
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
        max_iterations: a.stop_after,
        extend_to: a.resume.as_ref().and(a.iterations),
        set: settings(&a)?,
    };
    let summary = train(&cfg, &opts).with_context(|| match &resume {
        Some(dir) => format!("--resume {}", dir.display()),
        None => format!("training {}", cfg.name),
    })?;
    print_json(&TrainReport::new(&summary, &cfg))
}
