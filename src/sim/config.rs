//! The physics settings every config file shares (TOML; unknown keys are refused): the
//! swimmer's body plan and bound, and their joint validation with the time stepping and scales.

use crate::error::{Result, invalid};
use crate::sim::dynamics::TimeConfig;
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
