//! Checkpoints of a training run: `checkpoints/iter-NNNNNNN/` holds the networks, the
//! optimizer and `state.json` (counters, observation statistics, the environment's own state);
//! the folder is completed under a temporary name, renamed, and only then does the `latest`
//! pointer move, so an interrupted write never leaves a checkpoint half there. `state.json`
//! records the networks' CRC-32s; a latest checkpoint that cannot be read (cut short,
//! corrupted, or its pointer broken) is passed over, with a warning naming it, for the newest
//! one that can.

use super::artifact::{FORMAT, check_crc32, file_crc32, read_versioned};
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
    /// CRC-32 of each network file of the folder (empty in checkpoints written before
    /// checksums).
    #[serde(default)]
    pub checksums: std::collections::BTreeMap<String, u32>,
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
            checksums: Default::default(),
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
    let mut state = state.clone();
    for f in NETWORK_FILES {
        state.checksums.insert(f.into(), file_crc32(&tmp.join(f))?);
    }
    let json = serde_json::to_vec(&state).map_err(|e| invalid("checkpoint", "state.json", e.to_string()))?;
    write_atomic(&tmp.join("state.json"), &json).map_err(|e| io_error(&tmp, &e))?;
    // state.json's own checksum beside it: a changed counter or statistic is caught too.
    let crc = format!("{:08x}\n", crc32fast::hash(&json));
    write_atomic(&tmp.join(STATE_CRC), crc.as_bytes()).map_err(|e| io_error(&tmp, &e))?;
    for f in NETWORK_FILES {
        std::fs::File::open(tmp.join(f)).and_then(|h| h.sync_all()).map_err(|e| io_error(tmp.join(f), &e))?;
    }
    let fin = ckpts.join(&name);
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(|e| io_error(&fin, &e))?;
    }
    std::fs::rename(&tmp, &fin).map_err(|e| io_error(&fin, &e))?;
    // The pointer moves only once the folder is complete.
    write_atomic(&ckpts.join("latest"), name.as_bytes()).map_err(|e| io_error(&ckpts, &e))?;
    for old in folders(&ckpts).iter().rev().skip(KEEP) {
        let _ = std::fs::remove_dir_all(old);
    }
    Ok(())
}

/// The files [`Learner::save`] writes into a checkpoint.
const NETWORK_FILES: [&str; 2] = ["model.bpk", "optim.bpk"];

/// The file beside `state.json` that holds its CRC-32 (hex).
const STATE_CRC: &str = "state.json.crc32";

/// Reads one checkpoint folder's state and checks its checksum (where the folder has one:
/// checkpoints written before it do not), its networks' and its values.
fn read_one(cdir: &Path) -> Result<CheckpointState> {
    let (state_file, crc_file) = (cdir.join("state.json"), cdir.join(STATE_CRC));
    // The format first: a checkpoint of another version is refused as such.
    let state: CheckpointState = read_versioned(&state_file, "checkpoint")?;
    if crc_file.exists() {
        let text = std::fs::read_to_string(&crc_file).map_err(|e| io_error(&crc_file, &e))?;
        let expected = u32::from_str_radix(text.trim(), 16)
            .map_err(|_| invalid("checksum", crc_file.display(), format!("{:?} is not a CRC-32", text.trim())))?;
        check_crc32(&state_file, expected, STATE_CRC)?;
    }
    for (file, &crc) in &state.checksums {
        check_crc32(&cdir.join(file), crc, "its state.json")?;
    }
    let len = state.norm.mean.len();
    if let Some(why) = state.norm.problem(len) {
        return Err(invalid("checkpoint", state_file.display(), why));
    }
    let named = cdir.file_name().and_then(|n| n.to_str()?.strip_prefix("iter-")?.parse::<usize>().ok());
    if named.is_some_and(|k| k != state.iteration) {
        let why = format!("records iteration {} in the folder of iteration {}", state.iteration, named.unwrap_or(0));
        return Err(invalid("checkpoint", state_file.display(), why));
    }
    if !(state.kl_coeff.is_finite() && state.kl_coeff >= 0.0) {
        let why = format!("kl_coeff = {} must be finite and not negative", state.kl_coeff);
        return Err(invalid("checkpoint", state_file.display(), why));
    }
    Ok(state)
}

/// The run's complete checkpoint folders, oldest first.
fn folders(ckpts: &Path) -> Vec<PathBuf> {
    let mut all: Vec<PathBuf> = std::fs::read_dir(ckpts)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("iter-") && !n.ends_with(".tmp"))
        })
        .collect();
    all.sort();
    all
}

/// The folder and state of the run's latest checkpoint; if it cannot be read (the `latest`
/// pointer or the folder broken), the newest older one that can, with a warning naming both.
pub fn read_latest(run: &Path) -> Result<(PathBuf, CheckpointState)> {
    let ckpts = run.join("checkpoints");
    let pointed = std::fs::read_to_string(ckpts.join("latest")).map(|name| ckpts.join(name.trim()));
    let first_error = match &pointed {
        Ok(cdir) => match read_one(cdir) {
            Ok(state) => return Ok((cdir.clone(), state)),
            Err(e) => e.to_string(),
        },
        Err(e) => format!("{}: {e}", ckpts.join("latest").display()),
    };
    for older in folders(&ckpts).iter().rev().filter(|p| pointed.as_ref().ok() != Some(*p)) {
        if let Ok(state) = read_one(older) {
            eprintln!(
                "warning: the latest checkpoint cannot be used ({first_error}); resuming from {}",
                older.display()
            );
            return Ok((older.clone(), state));
        }
    }
    Err(invalid(
        "resume",
        run.display(),
        format!("no checkpoint to resume from ({first_error}): start the run again instead"),
    ))
}
