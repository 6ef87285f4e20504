//! Training either level from one config file: a skill (the swimmers' environment) or, with a
//! `[high]` section, the upper level over the primitives. This module decides which
//! environment a config trains, keeps the run folder (`runs/<name>/`, never overwritten, the
//! frozen `config.toml` a resumed run reads back) and hands the loop to [`crate::rl::train`].

use crate::env::{EnvBackend, Scenario, VecEnv};
use crate::error::{Result, invalid, io_error};
use crate::hierarchy::chemotaxis::{HighLevelConfig, HighLevelEnv};
use crate::hierarchy::primitives::{default_primitives_of, load_primitives};
use crate::rl::config::{NetConfig, PpoConfig};
use crate::rl::env::RlEnv;
use crate::rl::train::{RunControl, TrainSettings};
use crate::util::fs::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

pub use crate::rl::train::{Metrics, RunSummary, read_metrics};

/// A trained policy of either level, with the config that trained it.
pub type Policy = crate::rl::artifact::Policy<TrainConfig>;

/// A training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Run name: the folder under `runs/`.
    pub name: String,
    /// The scenario file (relative to this config's folder), or
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario_file: Option<PathBuf>,
    /// the scenario itself (a run's frozen config holds it inline).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<Scenario>,
    /// More scenarios whose swimmers train beside the scenario's in one batch (`[[alongside]]`,
    /// e.g. the same cells at other vortex speeds). They must share the swimmer, the physics
    /// settings, the sensors and the reward ([`Scenario::build_mixed`]); `[high] relocate`
    /// moves the first source of the scenario's own field.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub alongside: Vec<Scenario>,
    /// PPO iterations.
    pub iterations: usize,
    /// Seed of the policy's initialization, sampling and minibatch order.
    #[serde(default)]
    pub seed: u64,
    /// CPU threads of the environment.
    #[serde(default = "two")]
    pub threads: usize,
    /// Write a checkpoint every this many iterations.
    #[serde(default = "ten")]
    pub checkpoint_every: usize,
    /// PPO.
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Networks.
    #[serde(default)]
    pub net: NetConfig,
    /// Start the networks (and observation statistics) from this trained policy folder,
    /// relative to this config's folder (e.g. a free-space skill fine-tuned under
    /// confinement); it must observe and act as this run does. None: fresh networks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
    /// Train the upper level (chemotaxis over the primitives) instead of a skill.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<HighLevelConfig>,
}

/// `path` with its `x/..` pairs and `.` parts taken out, without the file system
/// (`configs/skills/../../policies/a` is `policies/a`).
fn lexically_normal(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out: Vec<Component> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    if out.is_empty() { PathBuf::from(".") } else { out.iter().collect() }
}

fn two() -> usize {
    2
}

fn ten() -> usize {
    10
}

impl TrainConfig {
    /// Reads, resolves the scenario file and validates.
    pub fn from_file(path: &Path) -> Result<Self> {
        let base = path.parent().unwrap_or(Path::new("."));
        let mut c = crate::util::fs::read_config(path, |text| Self::from_toml(text, base))?.1;
        // Resolved here, once: a run's frozen config (read back on resume) keeps the result.
        c.init_from =
            c.init_from.map(|from| if from.is_absolute() { from } else { lexically_normal(&base.join(from)) });
        Ok(c)
    }

    /// Parses `text`, reading a `scenario_file` relative to `base`, and validates.
    pub fn from_toml(text: &str, base: &Path) -> std::result::Result<Self, String> {
        let mut c: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        if let Some(file) = c.scenario_file.take() {
            if c.scenario.is_some() {
                return Err("give either `scenario_file` or `[scenario]`, not both".into());
            }
            let path = if file.is_absolute() { file } else { base.join(file) };
            let s = std::fs::read_to_string(&path).map_err(|e| format!("scenario_file {}: {e}", path.display()))?;
            c.scenario = Some(Scenario::from_toml(&s).map_err(|e| format!("scenario_file {}: {e}", path.display()))?);
        }
        c.validate().map_err(|e| e.to_string())?;
        Ok(c)
    }

    /// The built-in default: the N = 9 chain's forward skill (configs/skills/chain-forward.toml
    /// with its scenario), so `chemoswim train` runs from a fresh clone with no file.
    pub fn builtin() -> Self {
        let mut c: Self = toml::from_str(include_str!("../../configs/skills/chain-forward.toml"))
            .expect("the shipped chain-forward config parses (tested)");
        c.scenario_file = None;
        c.scenario = Some(
            Scenario::from_toml(include_str!("../../configs/scenarios/skill-chain-forward.toml"))
                .expect("the shipped skill scenario parses (tested)"),
        );
        c
    }

    /// The scenario (present after [`TrainConfig::from_toml`]).
    pub fn scenario(&self) -> Result<&Scenario> {
        self.scenario.as_ref().ok_or_else(|| invalid("scenario", "none", "give `scenario_file` or `[scenario]`"))
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) || self.name.starts_with('.') {
            return Err(invalid("name", &self.name, "must be a plain folder name"));
        }
        self.scenario()?.validate()?;
        for s in &self.alongside {
            s.validate()?;
        }
        if !(1..=1024).contains(&self.threads) {
            return Err(invalid("threads", self.threads, "must lie in 1..=1024"));
        }
        if let Some(h) = &self.high {
            h.validate()?;
        }
        self.settings().validate()
    }

    /// What the training loop needs of it.
    pub fn settings(&self) -> TrainSettings {
        TrainSettings {
            iterations: self.iterations,
            seed: self.seed,
            checkpoint_every: self.checkpoint_every,
            ppo: self.ppo.clone(),
            net: self.net.clone(),
            init_from: self.init_from.clone(),
        }
    }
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
    /// A resumed run's new total of iterations (a finished run trains on; the learning rate's
    /// schedule stretches to the new total). None: the frozen config's.
    pub extend_to: Option<usize>,
    /// Settings a resumed run changes from here on, as (dotted key into its frozen config,
    /// TOML value): e.g. `scenario.env.reward.turn` = `20`. Recorded in the frozen config and,
    /// with the iteration they start at, in the run's `changes.log`.
    pub set: Vec<(String, String)>,
}

/// `frozen` with `set` applied (each key into the config as its file holds it; a missing last
/// key is added, so an optional setting can be switched on), validated.
fn with_settings(frozen: &TrainConfig, set: &[(String, String)], dir: &Path) -> Result<TrainConfig> {
    let mut doc = toml::Value::try_from(frozen).map_err(|e| invalid("config", &frozen.name, e.to_string()))?;
    for (key, value) in set {
        let slot = crate::util::dotted::slot(&mut doc, key, true).map_err(|why| invalid("--set", key, why))?;
        *slot = crate::util::dotted::parse_value(value);
    }
    let text = toml::to_string(&doc).map_err(|e| invalid("config", &frozen.name, e.to_string()))?;
    TrainConfig::from_toml(&text, dir).map_err(|why| {
        let keys: Vec<&str> = set.iter().map(|(k, _)| k.as_str()).collect();
        invalid("--set", keys.join(", "), why)
    })
}

/// The swimmers' environment of a training config.
pub fn build_env(cfg: &TrainConfig, backend: &EnvBackend) -> Result<VecEnv> {
    let backend = match backend {
        EnvBackend::Cpu { .. } => EnvBackend::Cpu { threads: cfg.threads },
        other => other.clone(),
    };
    if cfg.alongside.is_empty() {
        return cfg.scenario()?.build(&backend);
    }
    let all: Vec<Scenario> = std::iter::once(cfg.scenario()?.clone()).chain(cfg.alongside.iter().cloned()).collect();
    Ok(Scenario::build_mixed(&all, &backend)?.0)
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
        if high.relocate.is_some() && cfg.scenario()?.channel.is_some() {
            // The channel's field is solved once for its sources; a moved target would need a new solve.
            return Err(invalid("high.relocate", "set", "moves free-space sources only, not a channel's"));
        }
        let topology = env.swimmer().topology();
        let extensible = env.swimmer().extension().is_some();
        let dirs = high.primitives.clone().unwrap_or_else(|| default_primitives_of(topology, extensible));
        let prims = load_primitives(topology, &dirs)?;
        let h = HighLevelEnv::new(env, prims, high.clone())?;
        Ok(TrainEnv::High(Box::new(h)))
    }

    /// The environment as PPO sees it.
    pub fn rl(&mut self) -> &mut dyn RlEnv {
        match self {
            TrainEnv::Low(e) => e.as_mut(),
            TrainEnv::High(h) => h.as_mut(),
        }
    }
}

/// Trains (or resumes) a run: `runs/<name>/` gets the frozen config, `metrics.jsonl`,
/// checkpoints and at the end the policy (see [`crate::rl::train`]).
pub fn train(cfg: &TrainConfig, opts: &RunOptions) -> Result<RunSummary> {
    // `resumed`: for a resumed run, whether it changes its total or settings, and (when it
    // may) the iterations its last checkpoint has done, read once.
    let (dir, cfg, resumed) = match &opts.resume {
        Some(dir) => {
            let path = dir.join("config.toml");
            let mut frozen = TrainConfig::from_file(&path)?;
            let mut changed = false;
            let done = if opts.extend_to.is_some() || !opts.set.is_empty() {
                crate::rl::checkpoint::read_latest(dir)?.1.iteration
            } else {
                0
            };
            if let Some(total) = opts.extend_to.filter(|&t| t != frozen.iterations) {
                if total < done {
                    return Err(invalid(
                        "iterations",
                        total,
                        format!("the run in {} has done {done} already", dir.display()),
                    ));
                }
                frozen.iterations = total;
                frozen.validate()?;
                changed = true;
            }
            if !opts.set.is_empty() {
                let name = frozen.name.clone();
                frozen = with_settings(&frozen, &opts.set, dir)?;
                if frozen.name != name {
                    return Err(invalid("--set", "name", "a run keeps its name (its folder's)"));
                }
                changed = true;
            }
            (dir.clone(), frozen, Some((changed, done)))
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
            std::fs::create_dir_all(dir.join("checkpoints")).map_err(|e| io_error(&dir, &e))?;
            let text = toml::to_string(&cfg).map_err(|e| invalid("config", &cfg.name, e.to_string()))?;
            write_atomic(&dir.join("config.toml"), text.as_bytes()).map_err(|e| io_error(&dir, &e))?;
            (dir, cfg, None)
        }
    };
    let mut env = TrainEnv::build(&cfg, &opts.backend)?;
    if let Some((true, done)) = resumed {
        // The frozen config records the new total and settings, so that a later resume keeps
        // them: written once all of them are checked and the environment is built from them.
        let path = dir.join("config.toml");
        let text = toml::to_string(&cfg).map_err(|e| invalid("config", &cfg.name, e.to_string()))?;
        write_atomic(&path, text.as_bytes()).map_err(|e| io_error(&path, &e))?;
        if !opts.set.is_empty() {
            let log = dir.join("changes.log");
            let mut lines = std::fs::read_to_string(&log).unwrap_or_default();
            for (k, v) in &opts.set {
                lines.push_str(&format!("from iteration {}: {k} = {v}\n", done + 1));
            }
            write_atomic(&log, lines.as_bytes()).map_err(|e| io_error(&log, &e))?;
        }
    }
    let resume = resumed.is_some();
    let control = RunControl { stop: opts.stop.clone(), progress: opts.progress, max_iterations: opts.max_iterations };
    crate::rl::train::train(&dir, resume, env.rl(), &cfg.settings(), &cfg, &control)
}

/// What `chemoswim train` prints when a run stops.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// The run folder.
    pub run: PathBuf,
    /// Iterations completed.
    pub iterations: usize,
    /// Environment steps.
    pub env_steps: u64,
    /// Stopped by a request before the configured iterations.
    pub interrupted: bool,
    /// The last iteration's mean reward.
    pub mean_reward: Option<f64>,
    /// The last iteration's named statistics (e.g. `centroid_speed`, `rotation_rate`).
    #[serde(flatten)]
    pub stats: std::collections::BTreeMap<String, f64>,
    /// The trained policy, once the run is complete.
    pub policy: Option<PathBuf>,
}

impl TrainReport {
    /// From a run's summary and its config.
    pub fn new(summary: &RunSummary, cfg: &TrainConfig) -> Self {
        let last = summary.last.as_ref();
        Self {
            run: summary.dir.clone(),
            iterations: summary.iterations,
            env_steps: summary.env_steps,
            interrupted: summary.interrupted,
            mean_reward: last.map(|m| m.mean_reward),
            stats: last.map(|m| m.stats.clone()).unwrap_or_default(),
            policy: (summary.iterations == cfg.iterations).then(|| summary.dir.join("policy")),
        }
    }
}
