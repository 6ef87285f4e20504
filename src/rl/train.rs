//! A training run on disk: `runs/<name>/` holds the frozen config, `metrics.jsonl` (one line
//! per iteration), checkpoints written atomically (a complete folder, then the `latest` pointer
//! renamed into place) and the final policy. A run resumes from its last checkpoint exactly:
//! the environment's state is saved with the learner, and every random draw of an iteration
//! comes from a generator seeded by the iteration's number.

use super::config::TrainConfig;
use super::env::{ActionSpace, RlEnv};
use super::normalize::RunningNorm;
use super::policy::{ActorCritic, sample};
use super::ppo::{Learner, UpdateStats, iteration_rng};
use crate::hierarchy::chemotaxis::{HighLevelEnv, HighState};
use crate::env::{EnvBackend, EnvSnapshot, VecEnv};
use crate::error::{Error, Result, invalid};
use crate::util::fs::write_atomic;
use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Version of the checkpoint and policy formats; another version is refused with a message.
pub const FORMAT: u32 = 1;

/// What a checkpoint holds besides the networks and the optimizer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointState {
    /// [`FORMAT`].
    pub format: u32,
    /// The crate version that wrote it.
    pub version: String,
    /// Iterations completed.
    pub iteration: usize,
    /// Environment steps so far (all swimmers).
    pub env_steps: u64,
    /// The adaptive KL coefficient.
    pub kl_coeff: f64,
    /// Observation statistics.
    pub norm: RunningNorm,
    /// The environment.
    pub env: EnvSnapshot,
    /// The upper level's state, when training it.
    #[serde(default)]
    pub high: Option<HighState>,
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Iterations completed (1-based).
    pub iteration: usize,
    /// Environment steps so far, all swimmers.
    pub env_steps: u64,
    /// Mean reward per step.
    pub mean_reward: f64,
    /// Mean `p_front - p_rear`.
    pub pressure_difference: f64,
    /// Mean rotation rate (rad per unit time; positive counter-clockwise).
    pub rotation_rate: f64,
    /// Mean net centroid speed over the rollout (units of `Omega_hat L`).
    pub centroid_speed: f64,
    /// Fraction of null steps.
    pub null_fraction: f64,
    /// Mean distance to the target (chemotaxis runs; 0 for skills).
    #[serde(default)]
    pub distance_to_target: f64,
    /// Learning rate used.
    pub lr: f64,
    /// The update's statistics.
    #[serde(flatten)]
    pub update: UpdateStats,
    /// Environment steps per second of this iteration (collection and update).
    pub steps_per_second: f64,
    /// Wall-clock seconds since the run (or its last resume) started.
    pub seconds: f64,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// The run folder.
    pub dir: PathBuf,
    /// Iterations completed.
    pub iterations: usize,
    /// Environment steps.
    pub env_steps: u64,
    /// Stopped by a request (Ctrl-C) before the configured iterations.
    pub interrupted: bool,
    /// The last iteration's metrics.
    pub last: Option<Metrics>,
}

/// Options of [`train`] beyond the config.
#[derive(Clone)]
pub struct RunOptions {
    /// Where runs live (`runs/`).
    pub runs_dir: PathBuf,
    /// Continue this run folder from its last checkpoint (its frozen config wins).
    pub resume: Option<PathBuf>,
    /// Where the swimmers run.
    pub backend: EnvBackend,
    /// Set to stop after the current iteration, with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Draw a progress bar (stderr).
    pub progress: bool,
    /// Stop after this many iterations of this invocation (tests of resume; None: run to the end).
    pub max_iterations: Option<usize>,
}

fn io(what: &Path, e: std::io::Error) -> Error {
    invalid("run", what.display(), e.to_string())
}

/// The swimmers' environment of a training config.
pub fn build_env(cfg: &TrainConfig, backend: &EnvBackend) -> Result<VecEnv> {
    let backend = match backend {
        EnvBackend::Cpu { .. } => EnvBackend::Cpu { threads: cfg.threads },
        other => other.clone(),
    };
    cfg.scenario()?.build(&backend)
}

/// What a run trains on: a skill's environment, or the upper level over the primitives.
pub enum TrainEnv {
    /// A skill.
    Low(Box<VecEnv>),
    /// Chemotaxis.
    High(Box<HighLevelEnv>),
}

impl TrainEnv {
    /// From a training config (the upper level when it has a `[high]` section).
    pub fn build(cfg: &TrainConfig, backend: &EnvBackend) -> Result<Self> {
        let env = build_env(cfg, backend)?;
        let Some(high) = &cfg.high else { return Ok(TrainEnv::Low(Box::new(env))) };
        let topology = env.swimmer().topology();
        let dirs = high.primitives.clone().unwrap_or_else(|| crate::tools::evaluate::default_primitives(topology));
        let prims = crate::tools::evaluate::load_primitives(topology, &dirs)?;
        let h = HighLevelEnv::new(env, prims, high.clone())?;
        Ok(TrainEnv::High(Box::new(h)))
    }

    fn rl(&mut self) -> &mut dyn RlEnv {
        match self {
            TrainEnv::Low(e) => e.as_mut(),
            TrainEnv::High(h) => h.as_mut(),
        }
    }

    /// Environments side by side.
    pub fn len(&self) -> usize {
        match self {
            TrainEnv::Low(e) => e.len(),
            TrainEnv::High(h) => h.batch(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn snapshot(&self) -> (EnvSnapshot, Option<HighState>) {
        match self {
            TrainEnv::Low(e) => (e.snapshot(), None),
            TrainEnv::High(h) => (h.inner().snapshot(), Some(h.high_state())),
        }
    }

    fn restore(&mut self, env: &EnvSnapshot, high: Option<&HighState>) -> Result<()> {
        match (self, high) {
            (TrainEnv::Low(e), None) => e.restore(env),
            (TrainEnv::High(h), Some(s)) => h.restore(env, s),
            _ => Err(invalid("checkpoint.high", "", "the checkpoint and the config disagree on [high]")),
        }
    }
}

fn write_checkpoint(dir: &Path, learner: &Learner, state: &CheckpointState) -> Result<()> {
    let ckpts = dir.join("checkpoints");
    let name = format!("iter-{:07}", state.iteration);
    let tmp = ckpts.join(format!("{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    learner.save(&tmp)?;
    let json = serde_json::to_vec(state).map_err(|e| invalid("checkpoint", "state.json", e.to_string()))?;
    write_atomic(&tmp.join("state.json"), &json).map_err(|e| io(&tmp, e))?;
    for f in ["model.bpk", "optim.bpk"] {
        std::fs::File::open(tmp.join(f)).and_then(|h| h.sync_all()).map_err(|e| io(&tmp.join(f), e))?;
    }
    let fin = ckpts.join(&name);
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(|e| io(&fin, e))?;
    }
    std::fs::rename(&tmp, &fin).map_err(|e| io(&fin, e))?;
    // The pointer moves only once the folder is complete.
    write_atomic(&ckpts.join("latest"), name.as_bytes()).map_err(|e| io(&ckpts, e))?;
    // Keep the last three.
    let mut all: Vec<PathBuf> = std::fs::read_dir(&ckpts)
        .map_err(|e| io(&ckpts, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("iter-") && !n.ends_with(".tmp"))
        })
        .collect();
    all.sort();
    for old in all.iter().rev().skip(3) {
        let _ = std::fs::remove_dir_all(old);
    }
    Ok(())
}

fn read_checkpoint(dir: &Path) -> Result<(PathBuf, CheckpointState)> {
    let ckpts = dir.join("checkpoints");
    let latest = std::fs::read_to_string(ckpts.join("latest")).map_err(|e| {
        invalid("--resume", dir.display(), format!("no checkpoint to resume from ({e}): start the run again instead"))
    })?;
    let cdir = ckpts.join(latest.trim());
    let state: CheckpointState = read_versioned(&cdir.join("state.json"), "checkpoint")?;
    Ok((cdir, state))
}

/// Reads a JSON file that carries `format` (and `version`), refusing another format with a
/// message that names the file and the version that wrote it.
fn read_versioned<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| invalid(what, path.display(), e.to_string()))?;
    let format = v.get("format").and_then(|f| f.as_u64()).unwrap_or(0);
    if format != u64::from(FORMAT) {
        return Err(invalid(
            &format!("{what}.format"),
            format,
            format!(
                "{} was written by another version of chemoswim ({}); this one reads format {FORMAT}",
                path.display(),
                v.get("version").and_then(|s| s.as_str()).unwrap_or("unknown")
            ),
        ));
    }
    serde_json::from_value(v).map_err(|e| invalid(what, path.display(), e.to_string()))
}

/// Keeps the metrics lines of iterations `<= iteration` (a resumed run redoes the rest) and
/// drops a torn last line.
fn trim_metrics(path: &Path, iteration: usize) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    let kept: String = text
        .lines()
        .filter(|l| serde_json::from_str::<Metrics>(l).is_ok_and(|m| m.iteration <= iteration))
        .map(|l| format!("{l}\n"))
        .collect();
    write_atomic(path, kept.as_bytes()).map_err(|e| io(path, e))
}

/// Reads `metrics.jsonl` (lines that do not parse are skipped).
pub fn read_metrics(dir: &Path) -> Result<Vec<Metrics>> {
    let path = dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
    Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
}

/// Trains (or resumes) a run; see the module documentation for what it writes.
pub fn train(cfg: &TrainConfig, opts: &RunOptions) -> Result<RunSummary> {
    let (dir, cfg, resume) = match &opts.resume {
        Some(dir) => {
            let path = dir.join("config.toml");
            let frozen = TrainConfig::from_file(&path).map_err(|e| invalid("--resume", path.display(), e))?;
            (dir.clone(), frozen, true)
        }
        None => {
            cfg.validate()?;
            // An existing run is never overwritten: this one gets the next free name.
            let mut cfg = cfg.clone();
            let base = cfg.name.clone();
            let mut dir = opts.runs_dir.join(&cfg.name);
            let mut k = 2;
            while dir.exists() {
                cfg.name = format!("{base}-{k}");
                dir = opts.runs_dir.join(&cfg.name);
                k += 1;
            }
            if cfg.name != base {
                eprintln!(
                    "{} already holds a run (continue it with --resume {}); this run is {}",
                    opts.runs_dir.join(&base).display(),
                    opts.runs_dir.join(&base).display(),
                    dir.display()
                );
            }
            std::fs::create_dir_all(dir.join("checkpoints")).map_err(|e| io(&dir, e))?;
            let text = toml::to_string(&cfg).map_err(|e| invalid("config", &cfg.name, e.to_string()))?;
            write_atomic(&dir.join("config.toml"), text.as_bytes()).map_err(|e| io(&dir, e))?;
            (dir, cfg, false)
        }
    };
    let mut env = TrainEnv::build(&cfg, &opts.backend)?;
    let (obs_len, space) = (env.rl().observation_len(), env.rl().action_space());
    let mut learner = Learner::new(obs_len, space, &cfg.ppo, &cfg.net, cfg.seed);
    let (mut start, mut env_steps) = (0usize, 0u64);
    let metrics_path = dir.join("metrics.jsonl");
    if resume {
        let (cdir, state) = read_checkpoint(&dir)?;
        learner.load(&cdir, true)?;
        learner.norm = state.norm;
        learner.kl_coeff = state.kl_coeff;
        env.restore(&state.env, state.high.as_ref())?;
        start = state.iteration;
        env_steps = state.env_steps;
        trim_metrics(&metrics_path, start)?;
    }
    let mut metrics_file =
        std::fs::OpenOptions::new().create(true).append(true).open(&metrics_path).map_err(|e| io(&metrics_path, e))?;
    let end = opts.max_iterations.map_or(cfg.iterations, |m| (start + m).min(cfg.iterations));
    let bar = crate::util::progress::bar(opts.progress, start as u64, cfg.iterations as u64, "it");
    let t0 = Instant::now();
    let mut last = None;
    let checkpoint = |learner: &Learner, env: &TrainEnv, iteration: usize, env_steps: u64| {
        let (env_snap, high) = env.snapshot();
        let state = CheckpointState {
            format: FORMAT,
            version: env!("CARGO_PKG_VERSION").into(),
            iteration,
            env_steps,
            kl_coeff: learner.kl_coeff,
            norm: learner.norm.clone(),
            env: env_snap,
            high,
        };
        write_checkpoint(&dir, learner, &state)
    };
    let mut interrupted = false;
    for it in start..end {
        if opts.stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let ti = Instant::now();
        let frac = it as f64 / cfg.iterations as f64;
        let lr = cfg.ppo.lr * (1.0 - (1.0 - cfg.ppo.lr_final_fraction) * frac);
        let roll = learner.collect(env.rl(), &mut iteration_rng(cfg.seed, it, 1))?;
        let update = learner.update(&roll, env.len(), lr, &mut iteration_rng(cfg.seed, it, 2))?;
        let steps = roll.rewards.len() as u64;
        env_steps += steps;
        let stat = |name: &str| roll.stats.iter().find(|(n, _)| *n == name).map_or(0.0, |e| e.1);
        let m = Metrics {
            iteration: it + 1,
            env_steps,
            mean_reward: roll.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / steps as f64,
            pressure_difference: stat("pressure_difference"),
            rotation_rate: stat("rotation_rate"),
            centroid_speed: roll.net_speed.unwrap_or(0.0),
            null_fraction: stat("null_fraction"),
            distance_to_target: stat("distance_to_target"),
            lr,
            update,
            steps_per_second: steps as f64 / ti.elapsed().as_secs_f64(),
            seconds: t0.elapsed().as_secs_f64(),
        };
        let line = serde_json::to_string(&m).map_err(|e| invalid("metrics", it, e.to_string()))?;
        writeln!(metrics_file, "{line}").and_then(|_| metrics_file.flush()).map_err(|e| io(&metrics_path, e))?;
        report(&bar, &m, cfg.iterations);
        last = Some(m);
        if (it + 1).is_multiple_of(cfg.checkpoint_every) || it + 1 == end {
            checkpoint(&learner, &env, it + 1, env_steps)?;
        }
    }
    let done = last.as_ref().map_or(start, |m| m.iteration);
    if interrupted && done > start && !done.is_multiple_of(cfg.checkpoint_every) {
        checkpoint(&learner, &env, done, env_steps)?;
    }
    bar.finish_and_clear();
    if done == cfg.iterations {
        save_policy(&dir.join("policy"), &learner, &cfg, env_steps)?;
    }
    Ok(RunSummary { dir, iterations: done, env_steps, interrupted, last })
}

fn report(bar: &indicatif::ProgressBar, m: &Metrics, total: usize) {
    let msg = format!(
        "{:.0} steps/s  reward {:+.3}  dp {:+.4}  speed {:.4}  kl {:.4}",
        m.steps_per_second, m.mean_reward, m.pressure_difference, m.centroid_speed, m.update.approx_kl
    );
    if bar.is_hidden() {
        // Without a terminal: a line every 10 iterations.
        if m.iteration.is_multiple_of(10) || m.iteration == total {
            eprintln!("iteration {}/{total}: {msg}", m.iteration);
        }
    } else {
        bar.set_position(m.iteration as u64);
        bar.set_message(msg);
    }
}

/// What a saved policy folder holds besides `model.bpk`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolicyMeta {
    /// [`FORMAT`].
    pub format: u32,
    /// The crate version that wrote it.
    pub version: String,
    /// Observation length.
    pub observation_len: usize,
    /// Actions.
    pub action_space: ActionSpace,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Observation statistics (applied when `normalize_observations`).
    pub norm: RunningNorm,
    /// Whether observations are normalized.
    pub normalize_observations: bool,
    /// The training config (with its scenario).
    pub config: TrainConfig,
    /// Environment steps it was trained for.
    pub env_steps: u64,
}

/// Writes a policy folder (`model.bpk`, `policy.json`) atomically: into a temporary folder,
/// then renamed over the old one.
pub fn save_policy(dir: &Path, learner: &Learner, cfg: &TrainConfig, env_steps: u64) -> Result<()> {
    let tmp = dir.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    learner
        .model
        .valid()
        .save_file(tmp.join("model.bpk"))
        .map_err(|e| invalid("policy", tmp.display(), e.to_string()))?;
    let meta = PolicyMeta {
        format: FORMAT,
        version: env!("CARGO_PKG_VERSION").into(),
        observation_len: learner.norm.dim(),
        action_space: learner.space,
        hidden: cfg.net.hidden.clone(),
        norm: learner.norm.clone(),
        normalize_observations: cfg.ppo.normalize_observations,
        config: cfg.clone(),
        env_steps,
    };
    let json = serde_json::to_vec_pretty(&meta).map_err(|e| invalid("policy", dir.display(), e.to_string()))?;
    write_atomic(&tmp.join("policy.json"), &json).map_err(|e| io(&tmp, e))?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| io(dir, e))
}

/// A trained policy for acting (no autodiff).
pub struct Policy {
    /// The networks.
    pub model: ActorCritic,
    /// Its metadata.
    pub meta: PolicyMeta,
}

impl Policy {
    /// Reads a policy folder.
    pub fn load(dir: &Path) -> Result<Self> {
        let meta: PolicyMeta = read_versioned(&dir.join("policy.json"), "policy")?;
        let device = Device::flex();
        let model = ActorCritic::new(meta.observation_len, meta.action_space, &meta.hidden, 0.0, 0, &device)
            .try_load_file(dir.join("model.bpk"))
            .map_err(|e| invalid("policy", dir.join("model.bpk").display(), e.to_string()))?;
        Ok(Self { model, meta })
    }

    /// Deterministic actions (the mean, or the most likely choice) for raw observations of
    /// `batch` environments.
    pub fn act(&self, raw: &[f32], batch: usize) -> Vec<f32> {
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        self.sample(raw, batch, &mut rng, true)
    }

    /// Actions for raw observations: drawn from the policy's distribution with `rng`, or the
    /// deterministic ones when `deterministic`.
    pub fn sample(&self, raw: &[f32], batch: usize, rng: &mut rand::rngs::StdRng, deterministic: bool) -> Vec<f32> {
        let mut obs = raw.to_vec();
        if self.meta.normalize_observations {
            self.meta.norm.apply(&mut obs);
        }
        let (out, _) = self.model.act_values(&obs, batch, &Device::flex());
        let log_std = self.model.log_std_values();
        sample(&out, &log_std, self.meta.action_space, rng, deterministic).0
    }
}

/// Runs `env` under `policy` for `steps` steps (deterministic actions).
pub fn rollout_policy(policy: &Policy, env: &mut dyn RlEnv, steps: usize) -> Result<Vec<super::env::Transition>> {
    let mut out = Vec::with_capacity(steps);
    for _ in 0..steps {
        let a = policy.act(&env.observe(), env.batch());
        out.push(env.step(&a)?);
    }
    Ok(out)
}
