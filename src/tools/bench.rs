//! `chemoswim bench`: times RL steps of a batch of swimmers on a backend and reports rates.

use crate::batch::{Backend, BatchConfig, BatchState, CpuBackend, SolveChoice};
use crate::env::{EnvBackend, Scenario};
use crate::error::{Result, invalid};
use crate::gpu::{GpuBackend, GpuContext, GpuSolve};
use crate::sim::stokes::{DiscretizationConfig, LaneKind};
use crate::sim::swimmer::Swimmer;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Which backend to time.
#[derive(Clone)]
pub enum BenchBackend {
    /// The CPU backend with this solver and lane kernel (`None`: scalar solves).
    Cpu(SolveChoice, Option<LaneKind>),
    /// The GPU backend on this device.
    Gpu(Arc<GpuContext>, GpuSolve),
}

/// What to time.
#[derive(Clone)]
pub struct BenchConfig {
    /// The swimmer.
    pub swimmer: Swimmer,
    /// Swimmers in the batch.
    pub batch: usize,
    /// Worker threads (CPU backend).
    pub threads: usize,
    /// RL steps per repeat.
    pub steps: usize,
    /// Timed repeats (the median is reported).
    pub repeats: usize,
    /// Discretization.
    pub discretization: DiscretizationConfig,
    /// Backend.
    pub backend: BenchBackend,
}

/// The measured rates (medians over the repeats).
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// What was timed: `sim` (the batch backend alone) or `env:<scenario>` (the environment:
    /// backend step plus sensors, rewards and info).
    pub layer: String,
    /// `cpu` or `gpu`.
    pub backend: String,
    /// The adapter (GPU) or `-`.
    pub adapter: String,
    /// `lu` (scalar), `lu-avx2x4` and the like (in SIMD lanes), `gmres` (CPU) or
    /// `gmres-stored`, `gmres-matrix-free` (GPU).
    pub solver: String,
    /// Chain or ring.
    pub swimmer: String,
    /// Hinges.
    pub hinges: usize,
    /// Batch size.
    pub batch: usize,
    /// Threads (CPU backend).
    pub threads: usize,
    /// RL steps per repeat.
    pub steps: usize,
    /// Repeats.
    pub repeats: usize,
    /// Median wall time of one repeat.
    pub median_seconds: f64,
    /// Swimmer substeps per second (whole batch).
    pub substeps_per_second: f64,
    /// Swimmer RL steps per second (whole batch).
    pub rl_steps_per_second: f64,
    /// Stokes solves per second (whole batch, two per substep).
    pub solves_per_second: f64,
    /// Mean GMRES iterations per solve (0 for direct solves).
    pub mean_iterations: f64,
    /// Milliseconds per RL step of one swimmer on one thread (CPU) or per batch step (GPU).
    pub ms_per_rl_step_per_thread: f64,
    /// Fraction of RL steps that were null actions.
    pub null_fraction: f64,
}

/// The action of the timed swimmers: a travelling wave of the rates, held for each RL step,
/// phase-shifted from swimmer to swimmer. The ring gets two wavelengths around its body: one
/// wavelength lies in the span of the closure constraints of the regular polygon, so its
/// projection would vanish and nothing would move.
fn actions(step: usize, batch: usize, n: usize, waves: f64, amplitude: f64) -> Vec<f64> {
    let t = 0.2 * step as f64;
    (0..batch * n)
        .map(|k| {
            let (b, i) = (k / n, k % n);
            amplitude * (1.6 * t - waves * 2.0 * std::f64::consts::PI * i as f64 / n as f64 + 0.1 * b as f64).cos()
        })
        .collect()
}

/// The timed waves of a swimmer: wavelengths around the body, rate amplitude, and the chain's
/// angle amplitude. The chain's angles follow A sin(1.6 t - phase) with A = 0.8 theta_hat (at
/// most 0.5), driven by rates 1.6 A cos(..); the ring's projected wave stays well inside its
/// bound.
fn wave_settings(sw: &Swimmer) -> (f64, f64, f64) {
    let wave = 0.8 * sw.default_theta_hat().min(0.625);
    match sw.topology() {
        crate::sim::swimmer::Topology::Ring => (2.0, 0.5, wave),
        crate::sim::swimmer::Topology::Chain | crate::sim::swimmer::Topology::Star => (1.0, 1.6 * wave, wave),
    }
}

/// Runs the benchmark.
pub fn run(cfg: &BenchConfig) -> Result<BenchResult> {
    if cfg.batch == 0 {
        return Err(invalid("batch", cfg.batch, "must be at least 1"));
    }
    if cfg.threads == 0 || cfg.threads > 1024 {
        return Err(invalid("threads", cfg.threads, "must lie in 1..=1024"));
    }
    if cfg.steps == 0 {
        return Err(invalid("steps", cfg.steps, "must be at least 1"));
    }
    let sw = cfg.swimmer;
    let n = sw.shape_len();
    let mut bc = BatchConfig::new(sw);
    bc.discretization = cfg.discretization;
    let ring = sw.topology() == crate::sim::swimmer::Topology::Ring;
    let (waves, amplitude, wave) = wave_settings(&sw);
    let mut state = BatchState::rest(&sw, cfg.batch);
    if !ring {
        // Start on the wave the actions drive.
        for (k, th) in state.theta.iter_mut().enumerate() {
            let (b, i) = (k / n, k % n);
            *th = wave * (0.1 * b as f64 - 2.0 * std::f64::consts::PI * i as f64 / n as f64).sin();
        }
    }
    let (mut backend, kind, adapter, solver): (Box<dyn Backend>, &str, String, String) = match &cfg.backend {
        BenchBackend::Cpu(solve, lanes) => {
            bc.solve = *solve;
            let cpu = CpuBackend::new(bc, cfg.threads, &state)?.with_lanes(*lanes)?;
            let solver = match (solve, cpu.lanes()) {
                (SolveChoice::Gmres(_), _) => "gmres".to_string(),
                (SolveChoice::Direct, Some(k)) => format!("lu-{}", k.name()),
                (SolveChoice::Direct, None) => "lu".to_string(),
            };
            (Box::new(cpu), "cpu", "-".into(), solver)
        }
        BenchBackend::Gpu(ctx, solve) => {
            let g = GpuBackend::new(ctx.clone(), bc, *solve, &state)?;
            let name = g.adapter().to_string();
            (Box::new(g), "gpu", name, gpu_solver_name(solve))
        }
    };
    // One untimed step: pipelines, caches and warm starts.
    backend.step(&actions(0, cfg.batch, n, waves, amplitude))?;
    let mut times = Vec::with_capacity(cfg.repeats);
    let (mut substeps, mut iterations, mut nulls, mut total) = (0usize, 0u64, 0usize, 0usize);
    let mut step = 1;
    for _ in 0..cfg.repeats.max(1) {
        let start = Instant::now();
        for _ in 0..cfg.steps {
            let out = backend.step(&actions(step, cfg.batch, n, waves, amplitude))?;
            step += 1;
            substeps += out.substeps;
            iterations += out.iterations.iter().map(|&i| u64::from(i)).sum::<u64>();
            nulls += out.null.iter().filter(|&&x| x).count();
            total += cfg.batch;
        }
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let repeats = times.len();
    let per_repeat_substeps = substeps as f64 / repeats as f64;
    let steps = (cfg.batch * cfg.steps) as f64;
    let solves = 2.0 * substeps as f64;
    let threads = if kind == "cpu" { cfg.threads.min(cfg.batch) } else { 1 };
    Ok(BenchResult {
        layer: "sim".into(),
        backend: kind.into(),
        adapter,
        solver,
        swimmer: sw.topology().name().into(),
        hinges: n,
        batch: cfg.batch,
        threads: if kind == "cpu" { cfg.threads } else { 0 },
        steps: cfg.steps,
        repeats,
        median_seconds: median,
        substeps_per_second: per_repeat_substeps / median,
        rl_steps_per_second: steps / median,
        solves_per_second: 2.0 * per_repeat_substeps / median,
        mean_iterations: if solves > 0.0 { iterations as f64 / solves } else { 0.0 },
        ms_per_rl_step_per_thread: 1e3 * median * threads as f64 / steps,
        null_fraction: nulls as f64 / total as f64,
    })
}

/// Times steps of the environment of `scenario` (its batch replaced by `batch`) on `backend`,
/// driven by the same waves as [`run`], so that the two rates compare: the difference is the
/// environment's own cost (sensors, concentrations, rewards, info).
pub fn run_env(
    scenario: &Scenario,
    backend: &EnvBackend,
    batch: usize,
    steps: usize,
    repeats: usize,
) -> Result<BenchResult> {
    if batch == 0 || steps == 0 {
        return Err(invalid("batch and steps", format!("{batch}, {steps}"), "must be at least 1"));
    }
    let mut sc = scenario.clone();
    sc.batch = batch;
    let mut env = sc.build(backend)?;
    let sw = *env.swimmer();
    let n = sw.shape_len();
    let (waves, amplitude, _) = wave_settings(&sw);
    env.step(&actions(0, batch, n, waves, amplitude))?;
    let (mut times, mut nulls, mut total) = (Vec::new(), 0usize, 0usize);
    let mut step = 1;
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        for _ in 0..steps {
            let out = env.step(&actions(step, batch, n, waves, amplitude))?;
            step += 1;
            nulls += out.info.iter().filter(|i| i.null).count();
            total += batch;
        }
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let (kind, adapter, solver, threads) = match backend {
        EnvBackend::Cpu { threads } => ("cpu", "-".to_string(), "lu".to_string(), *threads),
        EnvBackend::Gpu(ctx, s) => ("gpu", ctx.adapter.clone(), gpu_solver_name(s), 0),
    };
    let rl = (batch * steps) as f64 / median;
    let substeps = (sc.time.rl_step / sc.time.substep_for(sw.topology())).round();
    Ok(BenchResult {
        layer: format!("env:{}", sc.name),
        backend: kind.into(),
        adapter,
        solver,
        swimmer: sw.topology().name().into(),
        hinges: n,
        batch,
        threads,
        steps,
        repeats: times.len(),
        median_seconds: median,
        substeps_per_second: rl * substeps * (1.0 - nulls as f64 / total as f64),
        rl_steps_per_second: rl,
        solves_per_second: 2.0 * rl * substeps * (1.0 - nulls as f64 / total as f64),
        mean_iterations: 0.0,
        ms_per_rl_step_per_thread: 1e3 * median * threads.max(1) as f64 / (batch * steps) as f64,
        null_fraction: nulls as f64 / total as f64,
    })
}

/// The table header of [`format_row`].
pub fn table_header() -> String {
    format!(
        "{:<26} {:<4} {:<34} {:<17} {:<6} {:>3} {:>6} {:>7} {:>14} {:>12} {:>9} {:>6}",
        "layer",
        "back",
        "adapter",
        "solver",
        "swim",
        "N",
        "B",
        "threads",
        "substeps/s",
        "rl_steps/s",
        "mean_it",
        "null"
    )
}

/// One row of the bench table.
pub fn format_row(r: &BenchResult) -> String {
    let adapter: String = r.adapter.chars().take(34).collect();
    format!(
        "{:<26} {:<4} {:<34} {:<17} {:<6} {:>3} {:>6} {:>7} {:>14.1} {:>12.1} {:>9.2} {:>6.3}",
        r.layer,
        r.backend,
        adapter,
        r.solver,
        r.swimmer,
        r.hinges,
        r.batch,
        r.threads,
        r.substeps_per_second,
        r.rl_steps_per_second,
        r.mean_iterations,
        r.null_fraction
    )
}

/// The solver column of a GPU row: `gmres-stored`, `gmres-local` (the system in workgroup
/// memory) or `gmres-matrix-free`, with `-cgs2` for classical Gram-Schmidt twice and `-sg` for
/// subgroup reductions.
fn gpu_solver_name(solve: &GpuSolve) -> String {
    let storage = match (solve.matrix_free, solve.local_matrix) {
        (true, _) => "matrix-free",
        (false, true) => "local",
        (false, false) => "stored",
    };
    let orthogonalization = match solve.orthogonalization {
        crate::gpu::Orthogonalization::Mgs => "",
        crate::gpu::Orthogonalization::Cgs2 => "-cgs2",
    };
    let subgroups = if solve.subgroup_reductions { "-sg" } else { "" };
    format!("gmres-{storage}{orthogonalization}{subgroups}")
}
