//! Chemotaxis evaluation: all samples of a scenario as one batch, run until each reaches the
//! target, reaches a disturbing source, or runs out of time; success rate, time to target,
//! per-sample outcomes, trajectories, and a figure of the trajectories over the field.

use crate::env::{EnvBackend, Scenario};
use crate::error::{Result, invalid};
use crate::hierarchy::chemotaxis::{HighLevelConfig, HighLevelEnv};
use crate::hierarchy::primitives::Primitives;
use crate::hierarchy::train::Policy;
use crate::rl::env::RlEnv;
use crate::sim::field::{ChemicalField, SourcePath};
use crate::sim::stokes::flow::FlowConfig;
use crate::sim::swimmer::Topology;
use crate::tools::plot::{Background, FieldFigure};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How one sample ended.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    /// Sample index.
    pub sample: usize,
    /// Reached the target in time.
    pub success: bool,
    /// Time at which it reached the target.
    pub time_to_target: Option<f64>,
    /// Reached another source first.
    pub captured_by_disturbance: bool,
    /// Distance to the target at the end of its run (infinite, written `null`, for a sample
    /// that failed before its first step).
    #[serde(with = "infinite_as_null")]
    pub final_distance: f64,
    /// Closest approach to the target (as `final_distance`).
    #[serde(with = "infinite_as_null")]
    pub min_distance: f64,
    /// Moving target: mean distance to it from the first capture to the time limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking_error: Option<f64>,
    /// Why the sample's simulation stopped early (a failed solve, e.g. a body reaching a
    /// wall); the other samples run on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// The share of its low-level steps that were null (refused, or held still by the `stop`
    /// rule) until it ended: near 1, a swimmer that is stuck rather than slow.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub null_fraction: Option<f64>,
}

/// An `f64` that is finite or +infinity, written as JSON's `null` when infinite (as
/// `serde_json` writes it) and read back as infinity, so an outcome survives a round trip.
mod infinite_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() { s.serialize_f64(*v) } else { s.serialize_none() }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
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
    /// Moving target: mean of the samples' tracking errors (those that caught it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_tracking_error: Option<f64>,
    /// Moving target: its mean speed over the run (units of L Omega_hat).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_speed: Option<f64>,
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
    /// A trained upper level (its training config's `[high]` settings).
    Learned {
        /// The policy.
        policy: Box<Policy>,
        /// Where it was read from (for the report).
        dir: PathBuf,
        /// Draw the adjustments from the policy's distribution (seeded by the evaluation's
        /// seed and the step) instead of taking the most probable one.
        sampled: bool,
    },
}

/// A policy folder's name for reports and captions: `runs/x/policy` -> `x`.
fn short_name(dir: &Path) -> String {
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    match name(dir).as_deref() {
        Some("policy") => dir.parent().and_then(name),
        other => other.map(str::to_string),
    }
    .unwrap_or_else(|| dir.display().to_string())
}

/// How many samples, from which seed, where.
#[derive(Clone)]
pub struct EvalOptions {
    /// Samples (swimmers side by side).
    pub samples: usize,
    /// Seed of the starts and the coarse step's draws.
    pub seed: u64,
    /// CPU threads (the CPU backend).
    pub threads: usize,
    /// Run the swimmers on this GPU instead (every shipped scenario runs there).
    pub gpu: Option<std::sync::Arc<crate::gpu::GpuContext>>,
    /// Draw a progress bar (stderr).
    pub progress: bool,
    /// With a confined skill among the primitives: fire the squeeze reflex also within this
    /// distance of a wall (`[high] squeeze_reach`, in place of the level's own).
    pub squeeze_reach: Option<f64>,
}

/// Runs the coarse-step baseline (no adjustment; the coarse step every `reselect_every`
/// high-level steps) on `samples` swimmers of `scenario` with the scenario's jitter and `seed`.
pub fn run_baseline(
    scenario: &Scenario,
    prims: Primitives,
    opts: &EvalOptions,
    reselect_every: usize,
) -> Result<(EvalReport, Trajectories)> {
    run(scenario, prims, opts, &Controller::Baseline { reselect_every })
}

/// Runs `controller` on `opts.samples` swimmers of `scenario` with the scenario's jitter and
/// `opts.seed`. A static target ends a sample when it is reached; a moving one is followed to
/// the time limit, and the mean distance after the first capture is its tracking error.
pub fn run(
    scenario: &Scenario,
    prims: Primitives,
    opts: &EvalOptions,
    controller: &Controller,
) -> Result<(EvalReport, Trajectories)> {
    if opts.samples == 0 {
        return Err(invalid("samples", 0, "must be at least 1"));
    }
    let chunk = run_chunk(scenario, prims, opts, controller, 0, opts.samples)?;
    summarize(scenario, opts, controller, vec![chunk])
}

/// The samples `first..first + count` of an evaluation: how each ended and where it went.
/// Every sample starts, draws and moves as in one run of all the samples (its start and draws
/// are seeded by its index), so chunks put together equal that run bit for bit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalChunk {
    /// Index of the first sample.
    pub first: usize,
    /// Per-sample outcomes (`sample` is the index in the whole evaluation).
    pub outcomes: Vec<Outcome>,
    /// Per-sample centroid trajectories.
    pub trajectories: Trajectories,
    /// Simulated time at which the chunk stopped (its last sample ended, or the time limit).
    pub end_time: f64,
    /// Wall-clock seconds the chunk took.
    pub wall_seconds: f64,
}

/// The report's name of `controller`.
fn controller_name(controller: &Controller) -> String {
    match controller {
        Controller::Baseline { reselect_every } => format!("coarse-baseline (every {reselect_every})"),
        Controller::Learned { dir, sampled, .. } => {
            let kind = if *sampled { "sampled" } else { "deterministic" };
            format!("{} ({kind})", short_name(dir))
        }
    }
}

/// Runs the samples `first..first + count` of an evaluation of `controller` on `scenario`
/// (`opts.samples` is the whole evaluation's count).
pub fn run_chunk(
    scenario: &Scenario,
    prims: Primitives,
    opts: &EvalOptions,
    controller: &Controller,
    first: usize,
    count: usize,
) -> Result<EvalChunk> {
    let EvalOptions { seed, threads, ref gpu, progress, squeeze_reach, .. } = *opts;
    if count == 0 {
        return Err(invalid("samples", 0, "must be at least 1"));
    }
    let t0 = std::time::Instant::now();
    let mut s = scenario.clone();
    s.batch = count;
    s.seed = seed;
    s.first_index = first;
    if first > 0 && s.shared_fluid.is_some() {
        // Swimmers in one fluid move in each other's flow: a chunk would change the physics.
        return Err(invalid(
            "shared_fluid",
            &s.name,
            "an evaluation of swimmers in one fluid cannot be split into chunks",
        ));
    }
    let field = s.env.field.clone().ok_or_else(|| invalid("field", &s.name, "a chemotaxis scenario needs sources"))?;
    let tracking = field.sources.first().is_some_and(|src| !matches!(src.path, SourcePath::Static { .. }));
    let backend = match gpu {
        Some(ctx) => EnvBackend::Gpu(ctx.clone(), crate::gpu::GpuSolve::default()),
        None => EnvBackend::Cpu { threads },
    };
    let env = s.build(&backend)?;
    let topology = env.swimmer().topology();
    let mut cfg = match controller {
        Controller::Baseline { reselect_every } => {
            let mut c = HighLevelConfig::paper(topology);
            c.reselect_every = *reselect_every;
            c
        }
        Controller::Learned { policy, dir, .. } => {
            let not_high =
                || invalid("policy", dir.display(), "is not an upper-level policy (its config has no [high])");
            // One uniform draw per sample and step (below) holds for discrete choices only.
            if !matches!(policy.meta.action_space, crate::rl::env::ActionSpace::Discrete { .. }) {
                return Err(not_high());
            }
            policy.meta.config.high.clone().ok_or_else(not_high)?
        }
    };
    cfg.seed = seed;
    // Moving targets on is a way to train; the evaluation keeps the scenario's sources.
    cfg.relocate = None;
    if squeeze_reach.is_some() {
        cfg.squeeze_reach = squeeze_reach;
        cfg.validate()?;
    }
    let mut h = HighLevelEnv::new_at(env, prims, cfg, first)?;
    h.tolerate_failures(true);
    if let Controller::Learned { policy, dir, .. } = controller
        && policy.meta.observation_len != h.observation_len()
    {
        return Err(invalid(
            "policy",
            dir.display(),
            format!("observes {} values, this scenario gives {}", policy.meta.observation_len, h.observation_len()),
        ));
    }
    let dt = h.step_duration();
    let (radius, limit) = (s.success.radius, s.success.time_limit);
    let mut first_capture: Vec<Option<f64>> = vec![None; count];
    let mut done = vec![false; count];
    let mut captured = vec![false; count];
    let mut min_d = vec![f64::INFINITY; count];
    let mut last_d = vec![f64::INFINITY; count];
    let mut tracked = vec![(0.0f64, 0usize); count];
    // Null and all low-level steps of each sample while it runs.
    let mut nulls = vec![(0u64, 0u64); count];
    let interval = h.interval() as u64;
    let mut traj: Trajectories = h.positions().iter().map(|c| vec![(0.0, c[0], c[1])]).collect();
    let steps = (limit / dt).ceil() as u64;
    let bar = crate::util::progress::bar(progress, 0, steps, "steps");
    let mut t = 0.0;
    while t < limit && done.iter().any(|d| !d) {
        let actions = match controller {
            Controller::Baseline { .. } => vec![1.0; count],
            Controller::Learned { policy, sampled: false, .. } => policy.act(&h.observe(), count),
            Controller::Learned { policy, sampled: true, .. } => {
                let mut rng =
                    StdRng::seed_from_u64(crate::util::seed::indexed_seed(seed ^ 0xAC7, (t / dt).round() as usize));
                // Sample k takes the k-th uniform of the step's stream: a chunk skips its
                // predecessors' draws.
                for _ in 0..first {
                    let _: f32 = rng.random();
                }
                policy.sample(&h.observe(), count, &mut rng, false)
            }
        };
        h.step(&actions)?;
        t += dt;
        bar.inc(1);
        let target = field.target(h.inner().time()).unwrap_or([0.0, 0.0]);
        let others: Vec<[f64; 2]> =
            field.sources.iter().skip(1).map(|src| src.path.position(h.inner().time())).collect();
        for (i, c) in h.positions().iter().enumerate() {
            if done[i] {
                continue;
            }
            if h.failures()[i].is_some() {
                done[i] = true;
                continue;
            }
            nulls[i] = (h.null_steps()[i], nulls[i].1 + interval);
            traj[i].push((t, c[0], c[1]));
            let d = (c[0] - target[0]).hypot(c[1] - target[1]);
            min_d[i] = min_d[i].min(d);
            last_d[i] = d;
            if first_capture[i].is_some() {
                tracked[i].0 += d;
                tracked[i].1 += 1;
            }
            if d < radius && first_capture[i].is_none() {
                first_capture[i] = Some(t);
                done[i] = !tracking;
            } else if first_capture[i].is_none() && others.iter().any(|o| (c[0] - o[0]).hypot(c[1] - o[1]) < radius) {
                captured[i] = true;
                done[i] = true;
            }
        }
        bar.set_message(format!("{} at the target", first_capture.iter().filter(|c| c.is_some()).count()));
    }
    bar.finish_and_clear();
    let outcomes: Vec<Outcome> = (0..count)
        .map(|i| Outcome {
            sample: first + i,
            success: first_capture[i].is_some(),
            time_to_target: first_capture[i],
            captured_by_disturbance: captured[i],
            final_distance: last_d[i],
            min_distance: min_d[i],
            tracking_error: (tracking && tracked[i].1 > 0).then(|| tracked[i].0 / tracked[i].1 as f64),
            failure: h.failures()[i].clone(),
            null_fraction: (nulls[i].1 > 0).then(|| nulls[i].0 as f64 / nulls[i].1 as f64),
        })
        .collect();
    Ok(EvalChunk { first, outcomes, trajectories: traj, end_time: t, wall_seconds: t0.elapsed().as_secs_f64() })
}

/// The report of an evaluation from its chunks (in order, covering `0..opts.samples`).
pub fn summarize(
    scenario: &Scenario,
    opts: &EvalOptions,
    controller: &Controller,
    chunks: Vec<EvalChunk>,
) -> Result<(EvalReport, Trajectories)> {
    let samples = opts.samples;
    let covered: usize = chunks.iter().map(|c| c.outcomes.len()).sum();
    if covered != samples
        || chunks
            .iter()
            .scan(0, |next, c| Some(std::mem::replace(next, c.first + c.outcomes.len()) != c.first))
            .any(|gap| gap)
    {
        return Err(invalid("chunks", covered, format!("do not cover the samples 0..{samples} in order")));
    }
    let field = scenario.env.field.clone().unwrap_or_default();
    let tracking = field.sources.first().is_some_and(|src| !matches!(src.path, SourcePath::Static { .. }));
    // One run of all the samples stops when the last of them ends.
    let t = chunks.iter().map(|c| c.end_time).fold(0.0, f64::max);
    let wall_seconds = chunks.iter().map(|c| c.wall_seconds).sum();
    let (mut outcomes, mut traj) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
    for c in chunks {
        outcomes.extend(c.outcomes);
        traj.extend(c.trajectories);
    }
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let source_speed = tracking.then(|| {
        let path = &field.sources[0].path;
        let n = 1000;
        let length: f64 = (0..n)
            .map(|k| {
                let (a, b) = (path.position(t * k as f64 / n as f64), path.position(t * (k + 1) as f64 / n as f64));
                (b[0] - a[0]).hypot(b[1] - a[1])
            })
            .sum();
        length / t.max(f64::MIN_POSITIVE)
    });
    Ok((
        EvalReport {
            scenario: scenario.name.clone(),
            controller: controller_name(controller),
            samples,
            seed: opts.seed,
            success_rate: outcomes.iter().filter(|o| o.success).count() as f64 / samples as f64,
            mean_time_to_target: mean(outcomes.iter().filter_map(|o| o.time_to_target).collect()),
            mean_tracking_error: mean(outcomes.iter().filter_map(|o| o.tracking_error).collect()),
            source_speed,
            radius: scenario.success.radius,
            time_limit: scenario.success.time_limit,
            outcomes,
            wall_seconds,
        },
        traj,
    ))
}

/// How an evaluation is split and kept: `chunk` samples at a time, each finished chunk kept
/// in the output folder (`chunks/`, beside `plan.json`: what the evaluation is), so that an
/// interrupted one goes on from them.
#[derive(Debug, Clone, Default)]
pub struct Chunking {
    /// Samples per chunk (0: all at once).
    pub chunk: usize,
    /// Run every chunk, one, or none ([`run_chunks`]).
    pub action: ChunkAction,
    /// Go on from the chunks in `dir` when its plan is this evaluation's (a different plan is
    /// refused, naming what differs; a folder without a plan starts afresh). Without it the
    /// chunks in `dir` are removed first.
    pub resume: bool,
    /// What else fixes the result and is recorded in the plan: the primitives' folders and
    /// checksums, say.
    pub inputs: Vec<String>,
}

/// What an evaluation is, as recorded in `plan.json`: a resumed evaluation must match it.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct EvalPlan {
    format: u32,
    scenario: serde_json::Value,
    samples: usize,
    seed: u64,
    chunk: usize,
    controller: String,
    policy_crc32: Option<u32>,
    backend: String,
    inputs: Vec<String>,
}

/// The format of `plan.json` and the chunk files.
const PLAN_FORMAT: u32 = 1;

impl EvalPlan {
    /// The first field in which `self` (what the folder holds) and `now` differ, as a phrase.
    fn difference(&self, now: &Self) -> Option<String> {
        let show = |v: &dyn std::fmt::Debug| format!("{v:?}");
        let fields: [(&str, String, String); 9] = [
            ("format", show(&self.format), show(&now.format)),
            ("scenario", self.scenario.to_string(), now.scenario.to_string()),
            ("samples", show(&self.samples), show(&now.samples)),
            ("seed", show(&self.seed), show(&now.seed)),
            ("chunk", show(&self.chunk), show(&now.chunk)),
            ("controller", show(&self.controller), show(&now.controller)),
            ("policy_crc32", show(&self.policy_crc32), show(&now.policy_crc32)),
            ("backend", show(&self.backend), show(&now.backend)),
            ("inputs", show(&self.inputs), show(&now.inputs)),
        ];
        fields.into_iter().find(|(_, a, b)| a != b).map(|(name, a, b)| {
            if name == "scenario" { "the scenario differs".to_string() } else { format!("{name} was {a}, now {b}") }
        })
    }
}

/// Runs an evaluation as [`run`] does, `chunking.chunk` samples at a time (each chunk a batch
/// of its own; the result equals one run of all the samples bit for bit, but for the
/// wall-clock time), with the primitives from `primitives`. With a folder `dir`, each finished
/// chunk is written to `dir/chunks/` at once, and `chunking.resume` goes on from those already
/// there: an evaluation killed at any moment loses at most the chunk it was running.
pub fn run_chunked(
    scenario: &Scenario,
    primitives: &dyn Fn(Topology) -> Result<Primitives>,
    opts: &EvalOptions,
    controller: &Controller,
    chunking: &Chunking,
    dir: Option<&Path>,
) -> Result<(EvalReport, Trajectories)> {
    let run = Chunking { action: ChunkAction::Run, ..chunking.clone() };
    match run_chunks(scenario, primitives, opts, controller, &run, dir)? {
        Chunks::Done(report, traj) => Ok((report, traj)),
        // Running every chunk leaves none missing.
        Chunks::Ran | Chunks::Missing(_) => Err(invalid("chunks", "missing", "an evaluation that ran left chunks out")),
    }
}

/// What [`Chunking::action`] does with an evaluation's chunks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ChunkAction {
    /// Run those not written yet, then put them together (the default).
    #[default]
    Run,
    /// Run chunk `k` alone (if not written yet), as one task of a job array does: the folder
    /// must hold this evaluation's plan ([`prepare_chunks`]).
    Only(usize),
    /// Run nothing: put the written chunks together, or say which are missing.
    Collect,
}

/// What [`run_chunks`] came to.
pub enum Chunks {
    /// Every chunk is there: the evaluation's report and trajectories.
    Done(EvalReport, Trajectories),
    /// [`ChunkAction::Only`]: its chunk is written.
    Ran,
    /// [`ChunkAction::Collect`]: these chunks (indices) are not written yet.
    Missing(Vec<usize>),
}

/// The samples per chunk of an evaluation of `samples` (`chunking.chunk`, 0 for all at once).
pub fn chunk_size(samples: usize, chunking: &Chunking) -> usize {
    if chunking.chunk == 0 { samples } else { chunking.chunk.min(samples) }
}

/// The number of chunks of `chunking.chunk` samples in an evaluation of `samples`.
pub fn chunk_count(samples: usize, chunking: &Chunking) -> usize {
    samples.div_ceil(chunk_size(samples, chunking).max(1))
}

/// Writes (or, with `chunking.resume`, checks) the plan of an evaluation into `dir`, dropping
/// its chunks unless resuming, for tasks that each run one chunk ([`ChunkAction::Only`]);
/// returns how many chunks it has.
pub fn prepare_chunks(
    scenario: &Scenario,
    opts: &EvalOptions,
    controller: &Controller,
    chunking: &Chunking,
    dir: &Path,
) -> Result<usize> {
    let chunk = checked_chunk(scenario, opts, chunking)?;
    prepare_store(scenario, opts, controller, chunk, chunking, dir)?;
    Ok(chunk_count(opts.samples, chunking))
}

/// The chunk size of `chunking` for this evaluation, refused where it cannot be.
fn checked_chunk(scenario: &Scenario, opts: &EvalOptions, chunking: &Chunking) -> Result<usize> {
    let samples = opts.samples;
    if samples == 0 {
        return Err(invalid("samples", 0, "must be at least 1"));
    }
    let chunk = chunk_size(samples, chunking);
    if chunk < samples && scenario.shared_fluid.is_some() {
        return Err(invalid("chunk", chunk, "swimmers in one fluid move together: give a chunk of all the samples"));
    }
    Ok(chunk)
}

/// [`run_chunked`] with the choice of [`Chunking::action`]: run every chunk, run one, or only
/// put together those written (the last two need `dir`, holding this evaluation's plan).
pub fn run_chunks(
    scenario: &Scenario,
    primitives: &dyn Fn(Topology) -> Result<Primitives>,
    opts: &EvalOptions,
    controller: &Controller,
    chunking: &Chunking,
    dir: Option<&Path>,
) -> Result<Chunks> {
    let samples = opts.samples;
    let chunk = checked_chunk(scenario, opts, chunking)?;
    let action = chunking.action;
    let folder = match (dir, action) {
        (Some(d), ChunkAction::Run) => Some(prepare_store(scenario, opts, controller, chunk, chunking, d)?),
        (Some(d), _) => {
            if !d.join("plan.json").exists() {
                return Err(invalid("chunks", d.display(), "holds no plan.json: the evaluation was not prepared here"));
            }
            // A task or a collection only ever continues the prepared evaluation.
            let cont = Chunking { resume: true, ..chunking.clone() };
            Some(prepare_store(scenario, opts, controller, chunk, &cont, d)?)
        }
        (None, ChunkAction::Run) => None,
        (None, _) => return Err(invalid("chunks", "none", "running one chunk or collecting needs the output folder")),
    };
    let count_of = chunk_count(samples, chunking);
    if let ChunkAction::Only(k) = action
        && k >= count_of
    {
        return Err(invalid("chunk", k, format!("the evaluation has {count_of} chunks")));
    }
    let resume = chunking.resume || action != ChunkAction::Run;
    let (mut chunks, mut missing) = (Vec::new(), Vec::new());
    for (k, first) in (0..samples).step_by(chunk).enumerate() {
        if matches!(action, ChunkAction::Only(j) if j != k) {
            continue;
        }
        let count = chunk.min(samples - first);
        let file = folder.as_ref().map(|d| d.join(format!("samples-{first:06}-{:06}.json", first + count - 1)));
        let kept = match &file {
            Some(f) if resume => read_chunk(f, first, count),
            _ => None,
        };
        if let Some(part) = kept {
            chunks.push(part);
            continue;
        }
        if action == ChunkAction::Collect {
            missing.push(k);
            continue;
        }
        let part = run_chunk(scenario, primitives(scenario.swimmer.topology)?, opts, controller, first, count)?;
        if let Some(f) = &file {
            let json = serde_json::to_vec(&part).map_err(|e| invalid("chunk", f.display(), e.to_string()))?;
            crate::util::fs::write_atomic(f, &json).map_err(|e| crate::error::io_error(f, &e))?;
        }
        if count < samples {
            let reached = part.outcomes.iter().filter(|o| o.success).count();
            eprintln!(
                "samples {first}..{}: {reached}/{count} at the target ({:.0} s)",
                first + count,
                part.wall_seconds
            );
        }
        chunks.push(part);
    }
    match action {
        ChunkAction::Only(_) => Ok(Chunks::Ran),
        ChunkAction::Collect if !missing.is_empty() => Ok(Chunks::Missing(missing)),
        _ => {
            let (report, traj) = summarize(scenario, opts, controller, chunks)?;
            Ok(Chunks::Done(report, traj))
        }
    }
}

/// Checks or writes `dir/plan.json` for this evaluation and returns its chunk folder.
fn prepare_store(
    scenario: &Scenario,
    opts: &EvalOptions,
    controller: &Controller,
    chunk: usize,
    store: &Chunking,
    dir: &Path,
) -> Result<PathBuf> {
    let scenario_json =
        serde_json::to_value(scenario).map_err(|e| invalid("scenario", &scenario.name, e.to_string()))?;
    let plan = EvalPlan {
        format: PLAN_FORMAT,
        scenario: scenario_json,
        samples: opts.samples,
        seed: opts.seed,
        chunk,
        controller: controller_name(controller),
        policy_crc32: match controller {
            Controller::Learned { policy, .. } => policy.meta.model_crc32,
            Controller::Baseline { .. } => None,
        },
        backend: opts.gpu.as_ref().map_or("cpu".into(), |g| format!("gpu: {}", g.adapter)),
        inputs: store.inputs.clone(),
    };
    let (plan_file, chunks) = (dir.join("plan.json"), dir.join("chunks"));
    fn io(p: &Path) -> impl Fn(std::io::Error) -> crate::error::Error + '_ {
        move |e| crate::error::io_error(p, &e)
    }
    let held = if store.resume && plan_file.exists() {
        let bytes = std::fs::read(&plan_file).map_err(io(&plan_file))?;
        let held: EvalPlan = serde_json::from_slice(&bytes).map_err(|e| {
            invalid("resume", plan_file.display(), format!("cannot be read ({e}); remove the folder to start afresh"))
        })?;
        if let Some(why) = held.difference(&plan) {
            return Err(invalid(
                "resume",
                plan_file.display(),
                format!("was written by another evaluation ({why}); give another --output or drop --resume"),
            ));
        }
        true
    } else {
        if store.resume {
            eprintln!("warning: {} holds no evaluation to resume; starting afresh", dir.display());
        }
        false
    };
    if !held {
        // Chunks of an earlier evaluation must never mix with this one's.
        if chunks.exists() {
            std::fs::remove_dir_all(&chunks).map_err(io(&chunks))?;
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let json = serde_json::to_vec_pretty(&plan).map_err(|e| invalid("plan", plan_file.display(), e.to_string()))?;
        crate::util::fs::write_atomic(&plan_file, &json).map_err(io(&plan_file))?;
    }
    std::fs::create_dir_all(&chunks).map_err(io(&chunks))?;
    Ok(chunks)
}

/// The chunk of samples `first..first + count` in `file`, or None (with a warning naming the
/// file when it exists but cannot be used: it is run again).
fn read_chunk(file: &Path, first: usize, count: usize) -> Option<EvalChunk> {
    let bytes = std::fs::read(file).ok()?;
    match serde_json::from_slice::<EvalChunk>(&bytes) {
        Ok(c)
            if c.first == first
                && c.outcomes.len() == count
                && c.trajectories.len() == count
                && c.outcomes.iter().enumerate().all(|(i, o)| o.sample == first + i) =>
        {
            Some(c)
        }
        Ok(_) => {
            eprintln!(
                "warning: {} does not hold samples {first}..{}; running them again",
                file.display(),
                first + count
            );
            None
        }
        Err(e) => {
            eprintln!("warning: {} cannot be read ({e}); running its samples again", file.display());
            None
        }
    }
}

/// Writes `trajectories.csv` (sample, t, x, y), `report.json` and the figure
/// `trajectories.png` / `.svg` (trajectories over log10 of the concentration at the end time,
/// [`figure_concentration`], or over the vorticity of vortices; the walls of
/// [`solid_outlines`] in gray, a channel shown whole; start, target and other sources marked)
/// into `dir`.
pub fn write_outputs(
    dir: &Path,
    scenario: &Scenario,
    report: &EvalReport,
    traj: &Trajectories,
) -> Result<Vec<PathBuf>> {
    let io = |e: std::io::Error| crate::error::io_error(dir, &e);
    std::fs::create_dir_all(dir).map_err(io)?;
    let mut csv = String::from("sample,t,x,y\n");
    for (i, tr) in traj.iter().enumerate() {
        for (t, x, y) in tr {
            csv.push_str(&format!("{i},{t},{x},{y}\n"));
        }
    }
    crate::util::fs::write_atomic(&dir.join("trajectories.csv"), csv.as_bytes()).map_err(io)?;
    let json = serde_json::to_vec_pretty(report).map_err(|e| invalid("report", &report.scenario, e.to_string()))?;
    crate::util::fs::write_atomic(&dir.join("report.json"), &json).map_err(io)?;
    let mut files = vec![dir.join("trajectories.csv"), dir.join("report.json")];
    let field = scenario.env.field.clone().unwrap_or_default();
    let t_end = traj.iter().flat_map(|t| t.last()).map(|p| p.0).fold(0.0, f64::max);
    let marks: Vec<[f64; 2]> = field.sources.iter().map(|s| s.path.position(t_end)).collect();
    let title = format!(
        "{}: {}, {}/{} reached",
        report.scenario,
        report.controller,
        report.outcomes.iter().filter(|o| o.success).count(),
        report.samples,
    );
    let paths: Vec<Vec<(f64, f64)>> = traj.iter().map(|t| t.iter().map(|p| (p.1, p.2)).collect()).collect();
    let source_paths: Vec<Vec<(f64, f64)>> = field
        .sources
        .iter()
        .filter(|src| !matches!(src.path, SourcePath::Static { .. }))
        .map(|src| {
            (0..=400)
                .map(|k| {
                    let p = src.path.position(t_end * k as f64 / 400.0);
                    (p[0], p[1])
                })
                .collect()
        })
        .collect();
    let vortices = scenario.flow.filter(|f| matches!(f, FlowConfig::Vortices { .. }));
    let solid = solid_mask(scenario);
    let vorticity = |x: f64, y: f64| match vortices {
        Some(f) if !solid(x, y) => f.vorticity([x, y]),
        Some(_) => f64::NAN,
        None => 0.0,
    };
    // The channel's field costs a solve: only when it is shown.
    let concentration = if vortices.is_none() { Some(figure_concentration(scenario, t_end)?) } else { None };
    let (background, shown) = match &concentration {
        Some(c) => (Background::LogPositive(&**c), "log10 C"),
        None => (Background::Signed(&vorticity), "vorticity: red ccw, blue cw"),
    };
    let title = format!("{title} ({shown})");
    let extent = scenario.channel.as_ref().map(|ch| {
        let g = &ch.geometry;
        ((-g.half_length, g.half_length), (0.0, g.top()))
    });
    let mut fig = FieldFigure {
        title: &title,
        background,
        paths: &paths,
        marks: &marks,
        radius: report.radius,
        source_paths: &source_paths,
        solids: &[],
        extent,
    };
    // The floor's band spans the view, so the view comes first.
    let view = crate::tools::plot::field_view(&fig)?;
    let solids = solid_outlines(scenario, (view.x, view.y));
    fig.solids = &solids;
    files.extend(crate::tools::plot::field_trajectories(&dir.join("trajectories"), &fig)?);
    Ok(files)
}

/// Whether `(x, y)` lies in a solid of `scenario`: below its plane wall (a channel's floor
/// `y = 0`) or inside a channel's plate.
fn solid_mask(scenario: &Scenario) -> impl Fn(f64, f64) -> bool + Send + Sync + 'static {
    let wall = scenario.effective_wall().map(|w| w.wall.y);
    let plate = scenario.channel.as_ref().map(|ch| ch.geometry.clone());
    move |x, y| wall.is_some_and(|w| y < w) || plate.as_ref().is_some_and(|g| g.in_plate(x, y))
}

/// The concentration the evaluation figure shows at time `t`: in a channel the sources' field
/// solved in it ([`ChannelField`](crate::sim::channel::ChannelField), the one the swimmers sense;
/// one solve, a few seconds), else the free-space field (zero without sources). NaN inside the
/// solids (below the wall, in the plate), which the figure paints as walls.
pub fn figure_concentration(scenario: &Scenario, t: f64) -> Result<Box<dyn Fn(f64, f64) -> f64 + Send + Sync>> {
    let free = scenario.env.field.clone().unwrap_or_default();
    let field: Box<dyn ChemicalField> = match &scenario.channel {
        Some(ch) if !free.sources.is_empty() => Box::new(crate::sim::channel::ChannelField::solve(ch, &free)?),
        _ => Box::new(free),
    };
    let solid = solid_mask(scenario);
    Ok(Box::new(move |x, y| if solid(x, y) { f64::NAN } else { field.concentration([x, y], t) }))
}

/// The solids of `scenario` as closed polygons for the figure with view `bounds`
/// `((x0, x1), (y0, y1))`: the band below the plane wall (a channel's floor) across the view,
/// where the wall is in it, then a channel's plate: its lower surface from `x = -X` to `X`
/// (the bump sampled at 201 points, its tip `x = 0` among them), up to its top `H + t`. None
/// without walls.
pub fn solid_outlines(scenario: &Scenario, bounds: ((f64, f64), (f64, f64))) -> Vec<Vec<(f64, f64)>> {
    let ((x0, x1), (y0, y1)) = bounds;
    let mut out = Vec::new();
    if let Some(w) = scenario.effective_wall().filter(|w| w.wall.y > y0) {
        let top = w.wall.y.min(y1);
        out.push(vec![(x0, y0), (x1, y0), (x1, top), (x0, top)]);
    }
    if let Some(g) = scenario.channel.as_ref().map(|ch| &ch.geometry).filter(|g| g.plate) {
        if g.bump_period > 0.0 {
            // Endless bumps: the lower surface sampled across the picture (200 points per bump).
            let n = ((x1 - x0) / g.bump_period * 200.0).ceil().clamp(200.0, 20_000.0) as usize;
            let mut plate = g.lower_surface_points(x0, x1, n);
            plate.extend([(x1, g.top()), (x0, g.top())]);
            out.push(plate);
            return out;
        }
        let (hl, bw) = (g.half_length, g.bump_half_width);
        let mut plate = Vec::with_capacity(205);
        if bw < hl {
            plate.push((-hl, g.lower_surface(-hl)));
        }
        let n = 200;
        plate.extend(g.lower_surface_points(-bw, bw, n));
        if bw < hl {
            plate.push((hl, g.lower_surface(hl)));
        }
        plate.extend([(hl, g.top()), (-hl, g.top())]);
        out.push(plate);
    }
    out
}

/// The scenario of `text` with the value at the dotted `key` set to `value` (tables by name,
/// arrays by index: `flow.speed`, `env.field.sources.1.strength`). The key must exist, so a
/// typo is an error, not a silently unchanged sweep.
pub fn scenario_with(text: &str, key: &str, value: f64) -> Result<Scenario> {
    let bad = |why: String| invalid("param", key, why);
    let mut doc: toml::Value = toml::from_str(text).map_err(|e| bad(format!("the scenario does not parse: {e}")))?;
    let slot = crate::util::dotted::slot(&mut doc, key, false)
        .map_err(|why| bad(why.replace("there is no", "the scenario has no")))?;
    *slot = match slot {
        toml::Value::Integer(_) if value.fract() == 0.0 && value.abs() < 9e15 => toml::Value::Integer(value as i64),
        toml::Value::Float(_) | toml::Value::Integer(_) => toml::Value::Float(value),
        other => return Err(bad(format!("holds {}, not a number", other.type_str()))),
    };
    let text = toml::to_string(&doc).map_err(|e| bad(e.to_string()))?;
    Scenario::from_toml(&text).map_err(|e| bad(format!("= {value}: {e}")))
}

/// The swimming speed the sweep's x axis is scaled by (`U` in `U_v / U`): the shipped
/// primitives' speeds measured on this code (README): the chain's forward skill
/// 0.0231 Omega_hat L, the ring's (deterministic) 0.0111 Omega_hat d; none for the star (no
/// primitive of it ships).
pub fn reference_speed(topology: Topology) -> Option<f64> {
    match topology {
        Topology::Chain => Some(0.0231),
        Topology::Ring => Some(0.0111),
        Topology::Star => None,
    }
}

/// One value of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// The parameter's value.
    pub value: f64,
    /// `value / U` when the parameter is a speed.
    pub ratio: Option<f64>,
    /// The evaluation at this value.
    pub report: EvalReport,
}

/// Evaluates `controller` on the scenario of `text` for each of `values` of `key`, writing each
/// evaluation's outputs into `dir/<key>=<value>/`, then `dir/sweep.csv`, `dir/sweep.json` and
/// the figure `dir/sweep.png` / `.svg` (success rate, and time to target or tracking error,
/// against the value, or against `value / speed` when `speed` is given). Each value runs as
/// [`run_chunked`] in its folder: with `chunking.resume` an interrupted sweep goes on from the
/// values and chunks already written.
#[allow(clippy::too_many_arguments)]
pub fn sweep(
    text: &str,
    key: &str,
    values: &[f64],
    speed: Option<f64>,
    primitives: &dyn Fn(Topology) -> Result<Primitives>,
    opts: &EvalOptions,
    controller: &Controller,
    dir: &Path,
    chunking: &Chunking,
) -> Result<Vec<SweepRow>> {
    let run = Chunking { action: ChunkAction::Run, ..chunking.clone() };
    match sweep_chunks(text, key, values, speed, primitives, opts, controller, dir, &run, None)? {
        SweepChunks::Done(rows) => Ok(rows),
        SweepChunks::Ran | SweepChunks::Missing(_) => {
            Err(invalid("chunks", "missing", "a sweep that ran left chunks out"))
        }
    }
}

/// What [`sweep_chunks`] came to.
pub enum SweepChunks {
    /// Every value's every chunk is there: the sweep's rows (its files written).
    Done(Vec<SweepRow>),
    /// One piece ran.
    Ran,
    /// [`ChunkAction::Collect`]: these pieces (value index, chunk index) are not written yet.
    Missing(Vec<(usize, usize)>),
}

/// The sweep's scenarios, one per value: all made first, so a bad value fails before hours of
/// evaluation.
fn sweep_scenarios(text: &str, key: &str, values: &[f64]) -> Result<Vec<Scenario>> {
    if values.is_empty() {
        return Err(invalid("values", "", "give at least one value"));
    }
    values.iter().map(|&v| scenario_with(text, key, v)).collect()
}

/// Writes (or, resuming, checks) the plan of every value's evaluation under `dir` and returns
/// the sweep's pieces, (value index, chunk index), for tasks that run one each.
pub fn sweep_pieces(
    text: &str,
    key: &str,
    values: &[f64],
    opts: &EvalOptions,
    controller: &Controller,
    dir: &Path,
    chunking: &Chunking,
) -> Result<Vec<(usize, usize)>> {
    let mut pieces = Vec::new();
    for (v, (&value, sc)) in values.iter().zip(&sweep_scenarios(text, key, values)?).enumerate() {
        let n = prepare_chunks(sc, opts, controller, chunking, &dir.join(format!("{key}={value}")))?;
        pieces.extend((0..n).map(|c| (v, c)));
    }
    Ok(pieces)
}

/// [`sweep`] with the choice of `chunking.action` for every value, or, with `piece`
/// `(value index, chunk index)`, that one chunk alone (as a task of a job array).
#[allow(clippy::too_many_arguments)]
pub fn sweep_chunks(
    text: &str,
    key: &str,
    values: &[f64],
    speed: Option<f64>,
    primitives: &dyn Fn(Topology) -> Result<Primitives>,
    opts: &EvalOptions,
    controller: &Controller,
    dir: &Path,
    chunking: &Chunking,
    piece: Option<(usize, usize)>,
) -> Result<SweepChunks> {
    let scenarios = sweep_scenarios(text, key, values)?;
    let folder = |value: f64| dir.join(format!("{key}={value}"));
    if let Some((v, c)) = piece {
        let (value, sc) = values
            .get(v)
            .zip(scenarios.get(v))
            .ok_or_else(|| invalid("piece", v, format!("the sweep has {} values", values.len())))?;
        let only = Chunking { action: ChunkAction::Only(c), ..chunking.clone() };
        run_chunks(sc, primitives, opts, controller, &only, Some(&folder(*value)))?;
        return Ok(SweepChunks::Ran);
    }
    let (mut rows, mut missing) = (Vec::new(), Vec::new());
    for (v, (&value, sc)) in values.iter().zip(&scenarios).enumerate() {
        let folder = folder(value);
        match run_chunks(sc, primitives, opts, controller, chunking, Some(&folder))? {
            Chunks::Done(report, traj) => {
                if missing.is_empty() {
                    write_outputs(&folder, sc, &report, &traj)?;
                    let (rate, wall) = (100.0 * report.success_rate, report.wall_seconds);
                    eprintln!("{key} = {value}: success {rate:.0} % ({wall:.0} s)");
                }
                rows.push(SweepRow { value, ratio: speed.map(|u| value / u), report });
            }
            Chunks::Missing(m) => missing.extend(m.into_iter().map(|c| (v, c))),
            Chunks::Ran => {}
        }
    }
    if !missing.is_empty() {
        return Ok(SweepChunks::Missing(missing));
    }
    let io = |e: std::io::Error| crate::error::io_error(dir, &e);
    let mut csv = String::from("value,ratio,success_rate,mean_time_to_target,mean_tracking_error,samples,seed\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    for r in &rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            r.value,
            opt(r.ratio),
            r.report.success_rate,
            opt(r.report.mean_time_to_target),
            opt(r.report.mean_tracking_error),
            r.report.samples,
            r.report.seed
        ));
    }
    crate::util::fs::write_atomic(&dir.join("sweep.csv"), csv.as_bytes()).map_err(io)?;
    let json = serde_json::to_vec_pretty(&rows).map_err(|e| invalid("sweep", key, e.to_string()))?;
    crate::util::fs::write_atomic(&dir.join("sweep.json"), &json).map_err(io)?;
    let x = |r: &SweepRow| r.ratio.unwrap_or(r.value);
    let xlabel = if speed.is_some() { format!("{key} / U") } else { key.to_string() };
    let mut panels = vec![crate::tools::plot::Panel {
        label: "success rate",
        points: rows.iter().map(|r| (x(r), r.report.success_rate)).collect(),
        y_range: Some((0.0, 1.0)),
    }];
    let tracking: Vec<(f64, f64)> =
        rows.iter().filter_map(|r| r.report.mean_tracking_error.map(|e| (x(r), e))).collect();
    let times: Vec<(f64, f64)> = rows.iter().filter_map(|r| r.report.mean_time_to_target.map(|e| (x(r), e))).collect();
    if !tracking.is_empty() {
        panels.push(crate::tools::plot::Panel { label: "tracking error", points: tracking, y_range: None });
    } else if !times.is_empty() {
        panels.push(crate::tools::plot::Panel { label: "time to target", points: times, y_range: None });
    }
    let title = format!("{}: {} ({} samples each)", rows[0].report.scenario, rows[0].report.controller, opts.samples);
    crate::tools::plot::curves(&dir.join("sweep"), &title, &xlabel, &panels)?;
    Ok(SweepChunks::Done(rows))
}
