//! The trained-policy artifact: a folder with `model.bpk` (the networks) and `policy.json`
//! (format version, observation statistics, action space and the config that trained it),
//! written atomically and read back with a clear refusal of another format.

use super::env::ActionSpace;
use super::normalize::RunningNorm;
use super::policy::{ActorCritic, sample};
use super::ppo::Learner;
use crate::error::{Error, Result, invalid, io_error};
use crate::util::fs::write_atomic;
use burn::module::Module;
use burn::tensor::Device;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Version of the checkpoint and policy formats; another version is refused with a message.
pub const FORMAT: u32 = 1;

/// What a saved policy folder holds besides `model.bpk`; `C` is the config that trained it
/// (kept whole, so a policy can be evaluated in the scenario it learned).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolicyMeta<C> {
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
    /// The training config.
    pub config: C,
    /// Environment steps it was trained for.
    pub env_steps: u64,
    /// CRC-32 of `model.bpk` as written (absent in policies saved before checksums).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_crc32: Option<u32>,
}

/// The CRC-32 of a file's bytes.
pub fn file_crc32(path: &Path) -> Result<u32> {
    let bytes = std::fs::read(path).map_err(|e| io_error(path, &e))?;
    Ok(crc32fast::hash(&bytes))
}

/// Refuses `path` when its CRC-32 is not `expected` (a file cut short or changed after it was
/// written).
pub fn check_crc32(path: &Path, expected: u32, recorded_in: &str) -> Result<()> {
    let got = file_crc32(path)?;
    if got != expected {
        return Err(invalid(
            "checksum",
            path.display(),
            format!("is corrupted: its CRC-32 is {got:08x}, {recorded_in} records {expected:08x}"),
        ));
    }
    Ok(())
}

/// Reads a JSON file that carries `format` (and `version`), refusing another format with a
/// message that names the file and the version that wrote it.
pub fn read_versioned<T: DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, &e))?;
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

/// Writes a policy folder (`model.bpk`, `policy.json`) atomically: into a temporary folder,
/// then renamed over the old one. `config` is recorded as the training config.
pub fn save_policy<C: Serialize>(
    dir: &Path,
    learner: &Learner,
    hidden: &[usize],
    config: &C,
    env_steps: u64,
) -> Result<()> {
    let tmp = dir.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io_error(&tmp, &e))?;
    learner
        .model
        .valid()
        .save_file(tmp.join("model.bpk"))
        .map_err(|e| Error::Training(format!("writing {}: {e}", tmp.join("model.bpk").display())))?;
    let meta = PolicyMeta {
        format: FORMAT,
        version: env!("CARGO_PKG_VERSION").into(),
        observation_len: learner.norm.dim(),
        action_space: learner.space,
        hidden: hidden.to_vec(),
        norm: learner.norm.clone(),
        normalize_observations: learner.cfg.normalize_observations,
        config,
        env_steps,
        model_crc32: Some(file_crc32(&tmp.join("model.bpk"))?),
    };
    let json = serde_json::to_vec_pretty(&meta).map_err(|e| invalid("policy", dir.display(), e.to_string()))?;
    write_atomic(&tmp.join("policy.json"), &json).map_err(|e| io_error(&tmp, &e))?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| io_error(dir, &e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| io_error(dir, &e))
}

/// A trained policy for acting (no autodiff), with the config `C` that trained it.
pub struct Policy<C> {
    /// The networks.
    pub model: ActorCritic,
    /// Its metadata.
    pub meta: PolicyMeta<C>,
}

impl<C> PolicyMeta<C> {
    /// Checks what the networks are built from before anything is allocated (a corrupted or
    /// hand-edited `policy.json` is refused here, by the file, instead of failing later in the
    /// networks or exhausting memory).
    pub fn validate(&self, path: &Path) -> Result<()> {
        let refuse = |why: String| Err(invalid("policy", path.display(), why));
        if !(1..=1 << 16).contains(&self.observation_len) {
            return refuse(format!("observation_len = {} must lie in 1..=65536", self.observation_len));
        }
        let actions = match self.action_space {
            ActionSpace::Continuous { dim } => dim,
            ActionSpace::Discrete { choices } => choices,
        };
        if !(1..=1 << 12).contains(&actions) {
            return refuse(format!("the action space's size {actions} must lie in 1..=4096"));
        }
        if self.hidden.len() > 16 || self.hidden.iter().any(|&h| !(1..=1 << 13).contains(&h)) {
            return refuse(format!("hidden = {:?}: at most 16 layers of 1..=8192 units", self.hidden));
        }
        match self.norm.problem(self.observation_len) {
            Some(why) => refuse(why),
            None => Ok(()),
        }
    }
}

impl<C: DeserializeOwned> Policy<C> {
    /// Reads a policy folder.
    pub fn load(dir: &Path) -> Result<Self> {
        let meta: PolicyMeta<C> = read_versioned(&dir.join("policy.json"), "policy")?;
        meta.validate(&dir.join("policy.json"))?;
        if let Some(crc) = meta.model_crc32 {
            check_crc32(&dir.join("model.bpk"), crc, "policy.json")?;
        }
        let device = Device::flex();
        let model = ActorCritic::new(meta.observation_len, meta.action_space, &meta.hidden, 0.0, 0, &device)
            .try_load_file(dir.join("model.bpk"))
            .map_err(|e| {
                let why =
                    format!("does not fit the networks that {} describes: {e}", dir.join("policy.json").display());
                invalid("policy", dir.join("model.bpk").display(), why)
            })?;
        Ok(Self { model, meta })
    }
}

impl<C> Policy<C> {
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
