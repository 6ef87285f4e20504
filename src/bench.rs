//! `chemoswim bench`: times RL steps of a batch of swimmers on the CPU.

use crate::dynamics::{State, Stepper, TimeConfig};
use crate::error::{Result, invalid};
use crate::stokes::{DiscretizationConfig, Solver};
use crate::swimmer::{BoundKind, Pose, Swimmer};
use serde::Serialize;
use std::time::Instant;

/// What to time.
#[derive(Debug, Clone, Copy)]
pub struct BenchConfig {
    /// The swimmer.
    pub swimmer: Swimmer,
    /// Swimmers in the batch.
    pub batch: usize,
    /// Worker threads.
    pub threads: usize,
    /// RL steps per repeat.
    pub steps: usize,
    /// Timed repeats (the median is reported).
    pub repeats: usize,
    /// Discretization.
    pub discretization: DiscretizationConfig,
}

/// The measured rates.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// Chain or ring.
    pub swimmer: String,
    /// Hinges.
    pub hinges: usize,
    /// Batch size.
    pub batch: usize,
    /// Threads.
    pub threads: usize,
    /// RL steps per repeat.
    pub steps: usize,
    /// Repeats.
    pub repeats: usize,
    /// Median wall time of one repeat.
    pub median_seconds: f64,
    /// Swimmer RL steps per second (whole batch).
    pub rl_steps_per_second: f64,
    /// Stokes solves per second (whole batch).
    pub solves_per_second: f64,
    /// Milliseconds per RL step of one swimmer on one thread.
    pub ms_per_rl_step_per_thread: f64,
    /// Fraction of RL steps that were null actions.
    pub null_fraction: f64,
}

/// The action of the timed swimmers: a travelling wave of the rates, held for each RL step.
fn action(t: f64, i: usize, n: usize) -> f64 {
    0.8 * (1.6 * t - 2.0 * std::f64::consts::PI * i as f64 / n as f64).cos()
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
    let n = sw.hinges();
    let bounds = sw.bounds(BoundKind::default())?;
    let mut steppers = Vec::with_capacity(cfg.batch);
    for _ in 0..cfg.batch {
        let solver = Solver::new(sw, &cfg.discretization, 1.0)?;
        steppers.push(Stepper::new(solver, TimeConfig::default(), bounds, 1.0)?.record_pressure(true));
    }
    let mut states: Vec<State> =
        (0..cfg.batch).map(|_| State { pose: Pose::default(), theta: sw.rest_shape(), time: 0.0 }).collect();
    let mut times = Vec::with_capacity(cfg.repeats);
    let (mut solves, mut nulls, mut total) = (0usize, 0usize, 0usize);
    let chunk = cfg.batch.div_ceil(cfg.threads);
    for _ in 0..cfg.repeats.max(1) {
        let start = Instant::now();
        let results: Vec<Result<(usize, usize)>> = std::thread::scope(|scope| {
            let handles: Vec<_> = steppers
                .chunks_mut(chunk)
                .zip(states.chunks_mut(chunk))
                .map(|(st, ss)| {
                    scope.spawn(move || -> Result<(usize, usize)> {
                        let (mut solves, mut nulls) = (0, 0);
                        let mut a = vec![0.0; n];
                        for _ in 0..cfg.steps {
                            for (stepper, state) in st.iter_mut().zip(ss.iter_mut()) {
                                for (i, ai) in a.iter_mut().enumerate() {
                                    *ai = action(state.time, i, n);
                                }
                                let r = stepper.rl_step(state, &a)?;
                                solves += r.solves;
                                nulls += usize::from(r.null);
                            }
                        }
                        Ok((solves, nulls))
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("bench worker panicked")).collect()
        });
        times.push(start.elapsed().as_secs_f64());
        for r in results {
            let (s, nl) = r?;
            solves += s;
            nulls += nl;
        }
        total += cfg.batch * cfg.steps;
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let per_repeat_solves = solves as f64 / times.len() as f64;
    let steps = (cfg.batch * cfg.steps) as f64;
    Ok(BenchResult {
        swimmer: sw.topology().name().into(),
        hinges: n,
        batch: cfg.batch,
        threads: cfg.threads,
        steps: cfg.steps,
        repeats: times.len(),
        median_seconds: median,
        rl_steps_per_second: steps / median,
        solves_per_second: per_repeat_solves / median,
        ms_per_rl_step_per_thread: 1e3 * median * cfg.threads.min(cfg.batch) as f64 / steps,
        null_fraction: nulls as f64 / total as f64,
    })
}
