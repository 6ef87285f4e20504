//! The physics settings every config file shares (TOML; unknown keys are refused): the
//! swimmer's body plan and bound, and their joint validation with the time stepping and scales.

use crate::error::{Result, invalid};
use crate::sim::dynamics::{NullRule, TimeConfig};
use crate::sim::stokes::{DiscretizationConfig, Medium};
use crate::sim::swimmer::{BoundKind, Extension, Swimmer, Topology};
use serde::{Deserialize, Serialize};

/// The swimmer's body plan and joint bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwimmerConfig {
    /// `chain`, `ring` or `star`.
    pub topology: Topology,
    /// Number of hinges `N >= 3` (ring: number of vertices); a star's follows from its arms
    /// (`K M - 1`) and may be left out.
    #[serde(default)]
    pub hinges: usize,
    /// A star's number of arms `K` (star only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arms: Option<usize>,
    /// A star's links per arm `M` (star only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm_links: Option<usize>,
    /// Contour length `L` (default 1).
    #[serde(default = "one")]
    pub length: f64,
    /// Joint bound (default symmetric with the topology's `theta_hat`).
    #[serde(default)]
    pub bound: BoundKind,
    /// Extensible links (`[swimmer.extension] strain = 0.3, rate = 1`): rigid when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extension: Option<Extension>,
}

/// Serde default of the unit settings (`length`, `omega_hat`, `mu`).
pub(crate) fn one() -> f64 {
    1.0
}

/// The physics a run states, whatever file it comes from: the body, its discretization, the
/// time stepping, the null rule and the two scales. Scenario files and simulate configs keep
/// these keys at their top level (the format the shipped configs and policies use) and read
/// them into this one type, which validates them once.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsConfig {
    /// The swimmer and its bound.
    pub swimmer: SwimmerConfig,
    /// The discretization.
    pub discretization: DiscretizationConfig,
    /// Time stepping.
    pub time: TimeConfig,
    /// Null-action rule.
    pub null_rule: NullRule,
    /// Maximum hinge rate `Omega_hat`.
    pub omega_hat: f64,
    /// Viscosity.
    pub mu: f64,
    /// The fluid (`[medium]`; Newtonian unless stated).
    pub medium: Medium,
}

impl PhysicsConfig {
    /// The checks every run config shares: the swimmer and its bound, the time stepping, and
    /// positive finite `omega_hat` and `mu`, the medium. Returns the swimmer.
    pub fn validate(&self) -> Result<Swimmer> {
        let sw = self.swimmer.build()?;
        sw.bounds(self.swimmer.bound)?;
        self.time.validate(sw.topology())?;
        if !(self.omega_hat.is_finite() && self.omega_hat > 0.0) {
            return Err(invalid("omega_hat", self.omega_hat, "must be a positive finite number"));
        }
        if !(self.mu.is_finite() && self.mu > 0.0) {
            return Err(invalid("mu", self.mu, "must be a positive finite number"));
        }
        self.medium.validate()?;
        Ok(sw)
    }
}

impl SwimmerConfig {
    /// Builds the swimmer.
    pub fn build(&self) -> Result<Swimmer> {
        let body = self.body()?;
        match self.extension {
            Some(e) => body.with_extension(e),
            None => Ok(body),
        }
    }

    fn body(&self) -> Result<Swimmer> {
        match (self.topology, self.arms, self.arm_links) {
            (Topology::Star, Some(arms), Some(arm_links)) => {
                let sw = Swimmer::star(arms, arm_links, self.length)?;
                if self.hinges != 0 && self.hinges != sw.hinges() {
                    return Err(invalid(
                        "hinges",
                        self.hinges,
                        format!("a star of {arms} arms of {arm_links} links has {} (leave it out)", sw.hinges()),
                    ));
                }
                Ok(sw)
            }
            (Topology::Star, ..) => Err(invalid("topology", "star", "needs `arms` and `arm_links`")),
            (_, None, None) => {
                if self.hinges == 0 {
                    return Err(invalid("hinges", 0, "is required for a chain or ring (N >= 3)"));
                }
                Swimmer::new(self.topology, self.hinges, self.length)
            }
            (t, ..) => Err(invalid("arms", t.name(), "`arms` and `arm_links` belong to a star only")),
        }
    }

    /// The config of a built swimmer with `bound`.
    pub fn of(swimmer: &Swimmer, bound: BoundKind) -> Self {
        let star = swimmer.topology() == Topology::Star;
        Self {
            topology: swimmer.topology(),
            hinges: swimmer.hinges(),
            arms: star.then(|| swimmer.arms()),
            arm_links: star.then(|| swimmer.arm_links()),
            length: swimmer.length(),
            bound,
            extension: swimmer.extension(),
        }
    }
}
