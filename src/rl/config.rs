//! Learning settings (TOML sections, validated with errors that name the key): the PPO
//! hyperparameters and the networks.

use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};

/// PPO hyperparameters. Defaults follow the authors' chain runs (docs/model.md) except the
/// rollout shape, which fills one train batch from B swimmers side by side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Adam learning rate at the start.
    pub lr: f64,
    /// Linear decay of the learning rate to `lr * lr_final_fraction` at the last iteration.
    pub lr_final_fraction: f64,
    /// Discount.
    pub gamma: f64,
    /// GAE lambda.
    pub gae_lambda: f64,
    /// Clip of the probability ratio.
    pub clip: f64,
    /// Environment steps per swimmer per iteration (rollout length T; a segment boundary at
    /// its end, bootstrapped).
    pub rollout_steps: usize,
    /// Minibatch size.
    pub minibatch: usize,
    /// Passes over the rollout per iteration.
    pub epochs: usize,
    /// Initial coefficient of the KL penalty (0: none); adapted towards `kl_target` as in RLlib.
    pub kl_coeff: f64,
    /// Target KL of the adaptive penalty.
    pub kl_target: f64,
    /// Stop the epochs of an iteration once the approximate KL exceeds this (0: never).
    pub kl_stop: f64,
    /// Value-loss coefficient.
    pub vf_coeff: f64,
    /// Entropy bonus coefficient.
    pub entropy_coeff: f64,
    /// Gradient-norm clip.
    pub max_grad_norm: f64,
    /// Normalize observations with running statistics.
    pub normalize_observations: bool,
    /// Clip of the normalized observations.
    pub observation_clip: f64,
    /// Initial log standard deviation of the Gaussian policy.
    pub initial_log_std: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            lr: 3e-4,
            lr_final_fraction: 1.0,
            gamma: 0.9999,
            gae_lambda: 0.95,
            clip: 0.1,
            rollout_steps: 64,
            minibatch: 256,
            epochs: 10,
            kl_coeff: 0.2,
            kl_target: 0.01,
            kl_stop: 0.0,
            vf_coeff: 1.0,
            entropy_coeff: 0.0,
            max_grad_norm: 0.5,
            normalize_observations: true,
            observation_clip: 10.0,
            initial_log_std: -0.5,
        }
    }
}

impl PpoConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let pos = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(invalid(key, v, "must be positive and finite")) }
        };
        let nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(invalid(key, v, "must be finite and not negative")) }
        };
        let unit = |key: &str, v: f64| {
            if (0.0..=1.0).contains(&v) { Ok(()) } else { Err(invalid(key, v, "must lie in [0, 1]")) }
        };
        pos("ppo.lr", self.lr)?;
        unit("ppo.lr_final_fraction", self.lr_final_fraction)?;
        unit("ppo.gamma", self.gamma)?;
        unit("ppo.gae_lambda", self.gae_lambda)?;
        pos("ppo.clip", self.clip)?;
        nonneg("ppo.kl_coeff", self.kl_coeff)?;
        pos("ppo.kl_target", self.kl_target)?;
        nonneg("ppo.kl_stop", self.kl_stop)?;
        nonneg("ppo.vf_coeff", self.vf_coeff)?;
        nonneg("ppo.entropy_coeff", self.entropy_coeff)?;
        pos("ppo.max_grad_norm", self.max_grad_norm)?;
        pos("ppo.observation_clip", self.observation_clip)?;
        if !(self.initial_log_std.is_finite() && (-10.0..=2.0).contains(&self.initial_log_std)) {
            return Err(invalid("ppo.initial_log_std", self.initial_log_std, "must lie in [-10, 2]"));
        }
        for (key, v) in
            [("ppo.rollout_steps", self.rollout_steps), ("ppo.minibatch", self.minibatch), ("ppo.epochs", self.epochs)]
        {
            if !(1..=1 << 20).contains(&v) {
                return Err(invalid(key, v, "must lie in 1..=1048576"));
            }
        }
        Ok(())
    }
}

/// The actor and critic networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Hidden widths (tanh), shared by actor and critic shapes (separate weights).
    pub hidden: Vec<usize>,
}

impl Default for NetConfig {
    fn default() -> Self {
        // The authors' 2 x 256 tanh.
        Self { hidden: vec![256, 256] }
    }
}

impl NetConfig {
    /// Checks the widths.
    pub fn validate(&self) -> Result<()> {
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| !(1..=4096).contains(&h)) {
            return Err(invalid("net.hidden", format!("{:?}", self.hidden), "one or more widths in 1..=4096"));
        }
        Ok(())
    }
}
