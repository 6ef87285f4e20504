//! A training run in its folder: `metrics.jsonl` (one line per iteration, with whatever named
//! statistics the environment reports), checkpoints ([`super::checkpoint`]) and, at the end,
//! the policy ([`super::artifact`]). A run resumes from its last checkpoint exactly: the
//! environment's state is saved with the learner, and every random draw of an iteration comes
//! from a generator seeded by the iteration's number. The loop knows only [`RlEnv`].

use super::artifact::save_policy;
use super::checkpoint::{self, CheckpointState};
use super::config::{NetConfig, PpoConfig};
use super::env::RlEnv;
use super::ppo::{Learner, UpdateStats, iteration_rng};
use crate::error::{Result, invalid, io_error};
use crate::util::fs::write_atomic;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// What the loop needs of a run's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSettings {
    /// PPO iterations in all.
    pub iterations: usize,
    /// Seed of the policy's initialization, sampling and minibatch order.
    pub seed: u64,
    /// Write a checkpoint every this many iterations.
    pub checkpoint_every: usize,
    /// PPO.
    pub ppo: PpoConfig,
    /// Networks.
    pub net: NetConfig,
    /// Start a new run's networks and observation statistics from this trained policy folder
    /// (fine-tuning a skill in a new environment); it must have the run's observation length,
    /// action space and hidden widths. A resumed run reads its checkpoint instead.
    pub init_from: Option<PathBuf>,
}

impl TrainSettings {
    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        if !(1..=10_000_000).contains(&self.iterations) {
            return Err(invalid("iterations", self.iterations, "must lie in 1..=10000000"));
        }
        if self.checkpoint_every == 0 {
            return Err(invalid("checkpoint_every", 0, "must be at least 1"));
        }
        self.net.validate()?;
        self.ppo.validate()
    }
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Iterations completed (1-based).
    pub iteration: usize,
    /// Environment steps so far, all environments.
    pub env_steps: u64,
    /// Mean reward per step.
    pub mean_reward: f64,
    /// Learning rate used.
    pub lr: f64,
    /// The update's statistics.
    #[serde(flatten)]
    pub update: UpdateStats,
    /// Environment steps per second of this iteration (collection and update).
    pub steps_per_second: f64,
    /// Wall-clock seconds since the run (or its last resume) started.
    pub seconds: f64,
    /// Seconds of this iteration spent collecting the rollout (absent in older runs: 0).
    #[serde(default)]
    pub collect_seconds: f64,
    /// Seconds of this iteration spent in the PPO update (absent in older runs: 0).
    #[serde(default)]
    pub update_seconds: f64,
    /// The environment's named statistics, means over the rollout (e.g. the swimmers'
    /// `pressure_difference`), and `centroid_speed`, the bodies' mean net speed over the
    /// rollout, when the environment has positions. Declared after `update` so that reading a
    /// line gives the update's keys to it first.
    #[serde(flatten)]
    pub stats: BTreeMap<String, f64>,
}

impl Metrics {
    /// The named statistic, if the environment reported it.
    pub fn stat(&self, name: &str) -> Option<f64> {
        self.stats.get(name).copied()
    }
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

/// How a run is driven from outside.
#[derive(Clone, Default)]
pub struct RunControl {
    /// Set to stop after the current iteration, with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Draw a progress bar (stderr).
    pub progress: bool,
    /// Stop after this many iterations of this invocation (tests of resume; None: run to the end).
    pub max_iterations: Option<usize>,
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
    write_atomic(path, kept.as_bytes()).map_err(|e| io_error(path, &e))
}

/// Reads `metrics.jsonl` of a run folder (lines that do not parse are skipped).
pub fn read_metrics(dir: &Path) -> Result<Vec<Metrics>> {
    let path = dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|e| io_error(&path, &e))?;
    Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
}

/// Loads the networks and observation statistics of the policy folder `from` into `learner`,
/// refusing (naming the folder and what differs) a policy of another observation length,
/// action space or hidden widths.
fn init_from_policy(
    learner: &mut Learner,
    from: &Path,
    obs_len: usize,
    space: super::env::ActionSpace,
    hidden: &[usize],
) -> Result<()> {
    let meta: super::artifact::PolicyMeta<serde_json::Value> =
        super::artifact::read_versioned(&from.join("policy.json"), "init_from")?;
    meta.validate(&from.join("policy.json"))?;
    let refuse = |why: String| Err(invalid("init_from", from.display(), why));
    if meta.observation_len != obs_len {
        return refuse(format!("observes {} values, this run's environment {obs_len}", meta.observation_len));
    }
    if meta.action_space != space {
        return refuse(format!("acts in {:?}, this run in {space:?}", meta.action_space));
    }
    if meta.hidden != hidden {
        return refuse(format!("has hidden widths {:?}, this run's net.hidden is {hidden:?}", meta.hidden));
    }
    if let Some(crc) = meta.model_crc32 {
        super::artifact::check_crc32(&from.join("model.bpk"), crc, "policy.json")?;
    }
    learner.load(from, false).map_err(|e| invalid("init_from", from.display(), e.to_string()))?;
    learner.norm = meta.norm;
    Ok(())
}

/// Trains `env` in the run folder `dir` (which exists), from scratch or, when `resume`, from
/// the folder's last checkpoint; at the last iteration the policy is written to `dir/policy`
/// with `config` as its training config.
pub fn train<C: Serialize>(
    dir: &Path,
    resume: bool,
    env: &mut dyn RlEnv,
    settings: &TrainSettings,
    config: &C,
    control: &RunControl,
) -> Result<RunSummary> {
    settings.validate()?;
    let (obs_len, space) = (env.observation_len(), env.action_space());
    let mut learner = Learner::new(obs_len, space, &settings.ppo, &settings.net, settings.seed);
    let (mut start, mut env_steps) = (0usize, 0u64);
    let metrics_path = dir.join("metrics.jsonl");
    if resume {
        let (cdir, state) = checkpoint::read_latest(dir)?;
        // What the checkpoint cannot give this run is refused naming it.
        let refuse = |e: crate::error::Error| invalid("checkpoint", cdir.display(), e.to_string());
        if let Some(why) = state.norm.problem(obs_len) {
            return Err(invalid("checkpoint", cdir.display(), why));
        }
        learner.load(&cdir, true).map_err(refuse)?;
        learner.norm = state.norm;
        learner.kl_coeff = state.kl_coeff;
        env.restore(&state.environment).map_err(refuse)?;
        start = state.iteration;
        env_steps = state.env_steps;
        trim_metrics(&metrics_path, start)?;
    } else if let Some(from) = &settings.init_from {
        init_from_policy(&mut learner, from, obs_len, space, &settings.net.hidden)?;
    }
    let mut metrics_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(|e| io_error(&metrics_path, &e))?;
    let total = settings.iterations;
    let end = control.max_iterations.map_or(total, |m| (start + m).min(total));
    let bar = crate::util::progress::bar(control.progress, start as u64, total as u64, "it");
    let t0 = Instant::now();
    let mut last = None;
    let save = |learner: &Learner, env: &dyn RlEnv, iteration: usize, env_steps: u64| -> Result<()> {
        let state = CheckpointState::new(learner, iteration, env_steps, env.snapshot()?);
        checkpoint::write(dir, learner, &state)
    };
    let mut interrupted = false;
    for it in start..end {
        if control.stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let ti = Instant::now();
        let frac = it as f64 / total as f64;
        let ppo = &settings.ppo;
        let lr = ppo.lr * (1.0 - (1.0 - ppo.lr_final_fraction) * frac);
        let roll = learner.collect(env, &mut iteration_rng(settings.seed, it, 1))?;
        let collect_seconds = ti.elapsed().as_secs_f64();
        let update = learner.update(&roll, env.batch(), lr, &mut iteration_rng(settings.seed, it, 2))?;
        let update_seconds = ti.elapsed().as_secs_f64() - collect_seconds;
        let steps = roll.rewards.len() as u64;
        env_steps += steps;
        let mut stats: BTreeMap<String, f64> = roll.stats.iter().map(|(n, v)| (n.to_string(), *v)).collect();
        if let Some(speed) = roll.net_speed {
            stats.insert("centroid_speed".into(), speed);
        }
        let m = Metrics {
            iteration: it + 1,
            env_steps,
            mean_reward: roll.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / steps as f64,
            lr,
            update,
            steps_per_second: steps as f64 / ti.elapsed().as_secs_f64(),
            seconds: t0.elapsed().as_secs_f64(),
            collect_seconds,
            update_seconds,
            stats,
        };
        let line = serde_json::to_string(&m).map_err(|e| invalid("metrics", it, e.to_string()))?;
        writeln!(metrics_file, "{line}").and_then(|_| metrics_file.flush()).map_err(|e| io_error(&metrics_path, &e))?;
        report(&bar, &m, total);
        last = Some(m);
        if (it + 1).is_multiple_of(settings.checkpoint_every) || it + 1 == end {
            save(&learner, env, it + 1, env_steps)?;
        }
    }
    let done = last.as_ref().map_or(start, |m| m.iteration);
    if interrupted && done > start && !done.is_multiple_of(settings.checkpoint_every) {
        save(&learner, env, done, env_steps)?;
    }
    bar.finish_and_clear();
    if done == total {
        save_policy(&dir.join("policy"), &learner, &settings.net.hidden, config, env_steps)?;
    }
    Ok(RunSummary { dir: dir.to_path_buf(), iterations: done, env_steps, interrupted, last })
}

fn report(bar: &indicatif::ProgressBar, m: &Metrics, total: usize) {
    let mut msg = format!("{:.0} steps/s  reward {:+.3}", m.steps_per_second, m.mean_reward);
    for (name, v) in &m.stats {
        msg.push_str(&format!("  {name} {v:+.4}"));
    }
    msg.push_str(&format!("  kl {:.4}", m.update.approx_kl));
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
