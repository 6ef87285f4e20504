//! Checkpoints of a training run: `checkpoints/iter-NNNNNNN/` holds the networks, the
//! optimizer and `state.json` (counters, observation statistics, the environment's own state);
//! the folder is completed under a temporary name, renamed, and only then does the `latest`
//! pointer move, so an interrupted write never leaves a checkpoint half there.

use super::artifact::{FORMAT, read_versioned};
use super::normalize::RunningNorm;
use super::ppo::Learner;
use crate::error::{Result, invalid, io_error};
use crate::util::fs::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Checkpoints kept (the newest ones); older folders are removed.
const KEEP: usize = 3;

/// What a checkpoint holds besides the networks and the optimizer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointState {
    /// [`FORMAT`].
    pub format: u32,
    /// The crate version that wrote it.
    pub version: String,
    /// Iterations completed.
    pub iteration: usize,
    /// Environment steps so far (all environments).
    pub env_steps: u64,
    /// The adaptive KL coefficient.
    pub kl_coeff: f64,
    /// Observation statistics.
    pub norm: RunningNorm,
    /// The environment's state as its own named entries ([`super::env::RlEnv::snapshot`]).
    #[serde(flatten)]
    pub environment: serde_json::Map<String, serde_json::Value>,
}

impl CheckpointState {
    /// The state of `learner` and `environment` after `iteration` iterations.
    pub fn new(
        learner: &Learner,
        iteration: usize,
        env_steps: u64,
        environment: serde_json::Map<String, serde_json::Value>,
    ) -> Self {
        Self {
            format: FORMAT,
            version: env!("CARGO_PKG_VERSION").into(),
            iteration,
            env_steps,
            kl_coeff: learner.kl_coeff,
            norm: learner.norm.clone(),
            environment,
        }
    }
}

/// Writes the checkpoint of `state.iteration` under `run/checkpoints/` and keeps the newest
/// three.
pub fn write(run: &Path, learner: &Learner, state: &CheckpointState) -> Result<()> {
    let ckpts = run.join("checkpoints");
    let name = format!("iter-{:07}", state.iteration);
    let tmp = ckpts.join(format!("{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io_error(&tmp, &e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io_error(&tmp, &e))?;
    learner.save(&tmp)?;
    let json = serde_json::to_vec(state).map_err(|e| invalid("checkpoint", "state.json", e.to_string()))?;
    write_atomic(&tmp.join("state.json"), &json).map_err(|e| io_error(&tmp, &e))?;
    for f in ["model.bpk", "optim.bpk"] {
        std::fs::File::open(tmp.join(f)).and_then(|h| h.sync_all()).map_err(|e| io_error(tmp.join(f), &e))?;
    }
    let fin = ckpts.join(&name);
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(|e| io_error(&fin, &e))?;
    }
    std::fs::rename(&tmp, &fin).map_err(|e| io_error(&fin, &e))?;
    // The pointer moves only once the folder is complete.
    write_atomic(&ckpts.join("latest"), name.as_bytes()).map_err(|e| io_error(&ckpts, &e))?;
    let mut all: Vec<PathBuf> = std::fs::read_dir(&ckpts)
        .map_err(|e| io_error(&ckpts, &e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("iter-") && !n.ends_with(".tmp"))
        })
        .collect();
    all.sort();
    for old in all.iter().rev().skip(KEEP) {
        let _ = std::fs::remove_dir_all(old);
    }
    Ok(())
}

/// The folder and state of the run's latest checkpoint.
pub fn read_latest(run: &Path) -> Result<(PathBuf, CheckpointState)> {
    let ckpts = run.join("checkpoints");
    let latest = std::fs::read_to_string(ckpts.join("latest")).map_err(|e| {
        invalid("resume", run.display(), format!("no checkpoint to resume from ({e}): start the run again instead"))
    })?;
    let cdir = ckpts.join(latest.trim());
    let state: CheckpointState = read_versioned(&cdir.join("state.json"), "checkpoint")?;
    Ok((cdir, state))
}
