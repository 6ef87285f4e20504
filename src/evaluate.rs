//! Chemotaxis evaluation: all samples of a scenario as one batch, run until each reaches the
//! target, reaches a disturbing source, or runs out of time; success rate, time to target,
//! per-sample outcomes, trajectories, and a figure of the trajectories over the field.

use crate::chemotaxis::{HighLevelConfig, HighLevelEnv, Primitives};
use crate::env::{EnvBackend, Scenario};
use crate::error::{Result, invalid};
use crate::field::ChemicalField;
use crate::primitives::{ChainPrimitives, RingPrimitives};
use crate::rl::env::RlEnv;
use crate::rl::train::Policy;
use crate::swimmer::Topology;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The primitives' policy folders shipped in `policies/`, found from the working directory or
/// the source tree.
pub fn default_primitives(topology: Topology) -> Vec<PathBuf> {
    let names: &[&str] = match topology {
        Topology::Chain => &["chain-forward", "chain-left-forward"],
        Topology::Ring => &["ring-forward"],
    };
    let base = if Path::new("policies").is_dir() {
        PathBuf::from("policies")
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("policies")
    };
    names.iter().map(|n| base.join(n)).collect()
}

/// Loads the primitives of `topology` from policy folders (chain: forward, left-forward;
/// ring: the polarity-0 skill).
pub fn load_primitives(topology: Topology, dirs: &[PathBuf]) -> Result<Primitives> {
    match (topology, dirs) {
        (Topology::Chain, [f, l]) => {
            Ok(Primitives::Chain(Box::new(ChainPrimitives::new(Policy::load(f)?, Policy::load(l)?)?)))
        }
        (Topology::Ring, [r]) => Ok(Primitives::Ring(Box::new(RingPrimitives::new(Policy::load(r)?)?))),
        _ => Err(invalid(
            "--primitives",
            dirs.len(),
            "the chain takes two policy folders (forward, left-forward), the ring one",
        )),
    }
}

/// How one sample ended.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// Sample index.
    pub sample: usize,
    /// Reached the target in time.
    pub success: bool,
    /// Time at which it reached the target.
    pub time_to_target: Option<f64>,
    /// Reached another source first.
    pub captured_by_disturbance: bool,
    /// Distance to the target at the end of its run.
    pub final_distance: f64,
    /// Closest approach to the target.
    pub min_distance: f64,
}

/// The evaluation of one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Scenario name.
    pub scenario: String,
    /// `coarse-baseline` (the coarse step alone) or the high-level policy's folder.
    pub controller: String,
    /// Samples.
    pub samples: usize,
    /// Seed of the starts and draws.
    pub seed: u64,
    /// Fraction of successes.
    pub success_rate: f64,
    /// Mean time to target over the successes.
    pub mean_time_to_target: Option<f64>,
    /// Capture radius and time limit used.
    pub radius: f64,
    /// See `radius`.
    pub time_limit: f64,
    /// Per-sample outcomes.
    pub outcomes: Vec<Outcome>,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
}

/// Centroid trajectories `(t, x, y)` per sample.
pub type Trajectories = Vec<Vec<(f64, f64, f64)>>;

/// Who picks the adjustment at each high-level step.
pub enum Controller {
    /// No adjustment; the coarse step every `reselect_every` high-level steps.
    Baseline {
        /// Coarse-step period.
        reselect_every: usize,
    },
    /// A trained upper level (its training config's `[high]` settings), deterministic.
    Learned {
        /// The policy.
        policy: Box<Policy>,
        /// Where it was read from (for the report).
        dir: PathBuf,
    },
}

/// Runs the coarse-step baseline (no adjustment; the coarse step every `reselect_every`
/// high-level steps) on `samples` swimmers of `scenario` with the scenario's jitter and `seed`.
pub fn run_baseline(
    scenario: &Scenario,
    prims: Primitives,
    samples: usize,
    seed: u64,
    threads: usize,
    reselect_every: usize,
) -> Result<(EvalReport, Trajectories)> {
    run(scenario, prims, samples, seed, threads, &Controller::Baseline { reselect_every })
}

/// Runs `controller` on `samples` swimmers of `scenario` with the scenario's jitter and `seed`.
pub fn run(
    scenario: &Scenario,
    prims: Primitives,
    samples: usize,
    seed: u64,
    threads: usize,
    controller: &Controller,
) -> Result<(EvalReport, Trajectories)> {
    if samples == 0 {
        return Err(invalid("--samples", 0, "must be at least 1"));
    }
    let t0 = std::time::Instant::now();
    let mut s = scenario.clone();
    s.batch = samples;
    s.seed = seed;
    let field = s.env.field.clone().ok_or_else(|| invalid("field", &s.name, "a chemotaxis scenario needs sources"))?;
    let env = s.build(&EnvBackend::Cpu { threads })?;
    let topology = env.swimmer().topology();
    let (mut cfg, name) = match controller {
        Controller::Baseline { reselect_every } => {
            let mut c = HighLevelConfig::paper(topology);
            c.reselect_every = *reselect_every;
            (c, format!("coarse-baseline (every {reselect_every})"))
        }
        Controller::Learned { policy, dir } => {
            let c = policy.meta.config.high.clone().ok_or_else(|| {
                invalid("--policy", dir.display(), "is not an upper-level policy (its config has no [high])")
            })?;
            (c, dir.display().to_string())
        }
    };
    cfg.seed = seed;
    let mut h = HighLevelEnv::new(env, prims, cfg)?;
    if let Controller::Learned { policy, dir } = controller
        && policy.meta.observation_len != h.observation_len()
    {
        return Err(invalid(
            "--policy",
            dir.display(),
            format!("observes {} values, this scenario gives {}", policy.meta.observation_len, h.observation_len()),
        ));
    }
    let dt = h.step_duration();
    let (radius, limit) = (s.success.radius, s.success.time_limit);
    let mut outcomes: Vec<Option<Outcome>> = vec![None; samples];
    let mut min_d = vec![f64::INFINITY; samples];
    let mut traj: Trajectories = h.positions().iter().map(|c| vec![(0.0, c[0], c[1])]).collect();
    let mut t = 0.0;
    while t < limit && outcomes.iter().any(Option::is_none) {
        let actions = match controller {
            Controller::Baseline { .. } => vec![1.0; samples],
            Controller::Learned { policy, .. } => policy.act(&h.observe(), samples),
        };
        h.step(&actions)?;
        t += dt;
        let target = field.target(h.inner().time()).unwrap_or([0.0, 0.0]);
        let others: Vec<[f64; 2]> =
            field.sources.iter().skip(1).map(|src| src.path.position(h.inner().time())).collect();
        for (i, c) in h.positions().iter().enumerate() {
            if outcomes[i].is_some() {
                continue;
            }
            traj[i].push((t, c[0], c[1]));
            let d = (c[0] - target[0]).hypot(c[1] - target[1]);
            min_d[i] = min_d[i].min(d);
            let captured = others.iter().any(|o| (c[0] - o[0]).hypot(c[1] - o[1]) < radius);
            if d < radius || captured {
                outcomes[i] = Some(Outcome {
                    sample: i,
                    success: d < radius,
                    time_to_target: (d < radius).then_some(t),
                    captured_by_disturbance: captured && d >= radius,
                    final_distance: d,
                    min_distance: min_d[i],
                });
            }
        }
    }
    let end = h.positions();
    let target = field.target(h.inner().time()).unwrap_or([0.0, 0.0]);
    let outcomes: Vec<Outcome> = outcomes
        .into_iter()
        .enumerate()
        .map(|(i, o)| {
            o.unwrap_or_else(|| {
                let d = (end[i][0] - target[0]).hypot(end[i][1] - target[1]);
                Outcome {
                    sample: i,
                    success: false,
                    time_to_target: None,
                    captured_by_disturbance: false,
                    final_distance: d,
                    min_distance: min_d[i].min(d),
                }
            })
        })
        .collect();
    let times: Vec<f64> = outcomes.iter().filter_map(|o| o.time_to_target).collect();
    Ok((
        EvalReport {
            scenario: s.name.clone(),
            controller: name,
            samples,
            seed,
            success_rate: outcomes.iter().filter(|o| o.success).count() as f64 / samples as f64,
            mean_time_to_target: (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64),
            radius,
            time_limit: limit,
            outcomes,
            wall_seconds: t0.elapsed().as_secs_f64(),
        },
        traj,
    ))
}

/// Writes `trajectories.csv` (sample, t, x, y), `report.json` and the figure
/// `trajectories.png` / `.svg` (trajectories over log10 of the concentration at the end time,
/// start, target and other sources marked) into `dir`.
pub fn write_outputs(
    dir: &Path,
    scenario: &Scenario,
    report: &EvalReport,
    traj: &Trajectories,
) -> Result<Vec<PathBuf>> {
    let io = |e: std::io::Error| invalid("--output", dir.display(), e.to_string());
    std::fs::create_dir_all(dir).map_err(io)?;
    let mut csv = String::from("sample,t,x,y\n");
    for (i, tr) in traj.iter().enumerate() {
        for (t, x, y) in tr {
            csv.push_str(&format!("{i},{t},{x},{y}\n"));
        }
    }
    crate::simulate::write_atomic(&dir.join("trajectories.csv"), csv.as_bytes()).map_err(io)?;
    let json = serde_json::to_vec_pretty(report).map_err(|e| invalid("report", &report.scenario, e.to_string()))?;
    crate::simulate::write_atomic(&dir.join("report.json"), &json).map_err(io)?;
    let mut files = vec![dir.join("trajectories.csv"), dir.join("report.json")];
    let field = scenario.env.field.clone().unwrap_or_default();
    let t_end = traj.iter().flat_map(|t| t.last()).map(|p| p.0).fold(0.0, f64::max);
    let marks: Vec<[f64; 2]> = field.sources.iter().map(|s| s.path.position(t_end)).collect();
    let title = format!(
        "{}: {} success {:.0} % of {} ({} within {} of the target)",
        report.scenario,
        report.controller,
        100.0 * report.success_rate,
        report.samples,
        report.outcomes.iter().filter(|o| o.success).count(),
        report.radius
    );
    let paths: Vec<Vec<(f64, f64)>> = traj.iter().map(|t| t.iter().map(|p| (p.1, p.2)).collect()).collect();
    files.extend(crate::plot::field_trajectories(
        &dir.join("trajectories"),
        &title,
        &|x, y| field.concentration([x, y], t_end),
        &paths,
        &marks,
        report.radius,
    )?);
    Ok(files)
}
