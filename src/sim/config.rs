//! Typed, validated configs for the command-line tools (TOML; unknown keys are refused).

use crate::sim::dynamics::{NullRule, TimeConfig};
use crate::error::{Result, invalid};
use crate::sim::gait::Gait;
use crate::sim::stokes::DiscretizationConfig;
use crate::sim::stokes::flow::FlowConfig;
use crate::sim::swimmer::{BoundKind, Swimmer, Topology};
use serde::{Deserialize, Serialize};

/// The swimmer's body plan and joint bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwimmerConfig {
    /// `chain` or `ring`.
    pub topology: Topology,
    /// Number of hinges `N >= 3` (ring: number of vertices).
    pub hinges: usize,
    /// Contour length `L` (default 1).
    #[serde(default = "one")]
    pub length: f64,
    /// Joint bound (default symmetric with the topology's `theta_hat`).
    #[serde(default)]
    pub bound: BoundKind,
}

/// Serde default of the unit settings (`length`, `omega_hat`, `mu`).
pub(crate) fn one() -> f64 {
    1.0
}

/// The checks every run config shares: the swimmer and its bound, the time stepping, and
/// positive finite `omega_hat` and `mu`. Returns the swimmer.
pub(crate) fn validate_physics(swimmer: &SwimmerConfig, time: &TimeConfig, omega_hat: f64, mu: f64) -> Result<Swimmer> {
    let sw = swimmer.build()?;
    sw.bounds(swimmer.bound)?;
    time.validate(sw.topology())?;
    if !(omega_hat.is_finite() && omega_hat > 0.0) {
        return Err(invalid("omega_hat", omega_hat, "must be a positive finite number"));
    }
    if !(mu.is_finite() && mu > 0.0) {
        return Err(invalid("mu", mu, "must be a positive finite number"));
    }
    Ok(sw)
}

impl SwimmerConfig {
    /// Builds the swimmer.
    pub fn build(&self) -> Result<Swimmer> {
        Swimmer::new(self.topology, self.hinges, self.length)
    }
}

/// `chemoswim simulate`: a prescribed gait run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateConfig {
    /// The swimmer.
    pub swimmer: SwimmerConfig,
    /// The discretization (paper defaults).
    #[serde(default)]
    pub discretization: DiscretizationConfig,
    /// Time stepping.
    #[serde(default)]
    pub time: TimeConfig,
    /// Null-action rule settings (not applied to prescribed gaits, only reported).
    #[serde(default)]
    pub null_rule: NullRule,
    /// Maximum hinge rate `Omega_hat` (default 1).
    #[serde(default = "one")]
    pub omega_hat: f64,
    /// Viscosity (default 1).
    #[serde(default = "one")]
    pub mu: f64,
    /// Simulated time (units of `1 / Omega_hat`).
    pub duration: f64,
    /// Interval between trajectory rows (default: the RL step).
    #[serde(default)]
    pub sample_every: Option<f64>,
    /// The prescribed stroke.
    pub gait: Gait,
    /// Ambient flow, if any.
    #[serde(default)]
    pub flow: Option<FlowConfig>,
    /// Output folder for `trajectory.csv` and `summary.json` (default `runs/simulate`).
    #[serde(default)]
    pub output: Option<String>,
}

impl SimulateConfig {
    /// The built-in default: a travelling wave on the N = 9 chain, ten periods.
    pub fn builtin() -> Self {
        let omega = 1.6;
        Self {
            swimmer: SwimmerConfig { topology: Topology::Chain, hinges: 9, length: 1.0, bound: BoundKind::default() },
            discretization: DiscretizationConfig::default(),
            time: TimeConfig::default(),
            null_rule: NullRule::default(),
            omega_hat: 1.0,
            mu: 1.0,
            duration: 10.0 * 2.0 * std::f64::consts::PI / omega,
            sample_every: None,
            gait: Gait::TravellingWave { amplitude: 0.5, omega, wavenumber: 2.0 * std::f64::consts::PI / 9.0 },
            flow: None,
            output: None,
        }
    }

    /// Parses and validates a TOML config; errors name the file and the key.
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        let cfg: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        cfg.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    }

    /// Checks the values that serde cannot.
    pub fn validate(&self) -> Result<()> {
        let sw = validate_physics(&self.swimmer, &self.time, self.omega_hat, self.mu)?;
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(invalid("duration", self.duration, "must be a positive finite number"));
        }
        if let Some(s) = self.sample_every
            && !(s.is_finite() && s > 0.0)
        {
            return Err(invalid("sample_every", s, "must be a positive finite number"));
        }
        self.gait.resolve(sw, self.omega_hat)?;
        Ok(())
    }
}
