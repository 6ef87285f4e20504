//! Scenario files: one TOML per paper scenario (swimmer, start, sources, flow, sensors,
//! reward), validated with errors that name the key, and built into a [`VecEnv`].

use super::{EnvConfig, VecEnv};
use crate::batch::{BatchConfig, BatchState, CpuBackend, SolveChoice};
use crate::config::{SwimmerConfig, one, validate_physics};
use crate::dynamics::{NullRule, TimeConfig};
use crate::error::{Result, invalid};
use crate::stokes::DiscretizationConfig;
use crate::stokes::flow::FlowConfig;
use crate::swimmer::Pose;
use serde::{Deserialize, Serialize};

fn one_swimmer() -> usize {
    1
}

/// A scenario of the paper as a config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, e.g. `static-chain`.
    pub name: String,
    /// The swimmer.
    pub swimmer: SwimmerConfig,
    /// Discretization (paper defaults).
    #[serde(default)]
    pub discretization: DiscretizationConfig,
    /// Time stepping (paper defaults).
    #[serde(default)]
    pub time: TimeConfig,
    /// Null-action rule.
    #[serde(default)]
    pub null_rule: NullRule,
    /// Maximum hinge rate.
    #[serde(default = "one")]
    pub omega_hat: f64,
    /// Viscosity.
    #[serde(default = "one")]
    pub mu: f64,
    /// Swimmers run side by side (independent samples).
    #[serde(default = "one_swimmer")]
    pub batch: usize,
    /// Where every swimmer starts (rest shape).
    #[serde(default)]
    pub start: Pose,
    /// Ambient flow.
    #[serde(default)]
    pub flow: Option<FlowConfig>,
    /// Sensors, reward, sources.
    #[serde(default)]
    pub env: EnvConfig,
}

impl Scenario {
    /// Parses and validates a scenario file's text.
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        let s: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        s.validate().map_err(|e| e.to_string())?;
        Ok(s)
    }

    /// Checks the values serde cannot.
    pub fn validate(&self) -> Result<()> {
        validate_physics(&self.swimmer, &self.time, self.omega_hat, self.mu)?;
        if !(1..=1 << 20).contains(&self.batch) {
            return Err(invalid("batch", self.batch, "must lie in 1..=1048576"));
        }
        crate::error::check_finite("start", &[self.start.x, self.start.y, self.start.heading])?;
        if let Some(FlowConfig::Vortices { speed, cell }) = self.flow
            && !(speed.is_finite() && cell.is_finite() && cell > 0.0)
        {
            return Err(invalid("flow.cell", cell, "needs a finite speed and a positive cell size"));
        }
        if let Some(f) = &self.env.field {
            f.validate()?;
        }
        Ok(())
    }

    /// The batch settings (direct solves).
    pub fn batch_config(&self) -> Result<BatchConfig> {
        let sw = self.swimmer.build()?;
        Ok(BatchConfig {
            swimmer: sw,
            bound: self.swimmer.bound,
            discretization: self.discretization,
            time: self.time,
            null_rule: self.null_rule,
            omega_hat: self.omega_hat,
            mu: self.mu,
            solve: SolveChoice::Direct,
        })
    }

    /// Every swimmer at `start` in the rest shape, with the scenario's flow.
    pub fn initial_state(&self) -> Result<BatchState> {
        let sw = self.swimmer.build()?;
        let mut s = BatchState::rest(&sw, self.batch);
        for i in 0..self.batch {
            s.pose[3 * i..3 * i + 3].copy_from_slice(&[self.start.x, self.start.y, self.start.heading]);
        }
        s.flow = vec![self.flow; self.batch];
        Ok(s)
    }

    /// The environment on the CPU backend with `threads` threads.
    pub fn build_cpu(&self, threads: usize) -> Result<VecEnv> {
        self.validate()?;
        let cfg = self.batch_config()?;
        let backend = CpuBackend::new(cfg, threads, &self.initial_state()?)?;
        let env = EnvConfig { mu: self.mu, omega_hat: self.omega_hat, ..self.env.clone() };
        VecEnv::new(Box::new(backend), cfg.swimmer, self.time.rl_step, env)
    }
}
