//! Ambient flows that carry a swimmer: the fluid velocity far from it, as a field in the plane.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A background flow `u_inf(x, t)` in the plane.
pub trait AmbientFlow: Send + Sync {
    /// Velocity of the ambient flow at `x` at time `t`.
    fn velocity(&self, x: [f64; 2], t: f64) -> [f64; 2];
}

/// The built-in ambient flows, as they appear in configs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum FlowConfig {
    /// Uniform flow `(ux, uy)`.
    Uniform {
        /// x velocity.
        ux: f64,
        /// y velocity.
        uy: f64,
    },
    /// Cellular vortices `u = U_v (sin(pi x/l) cos(pi y/l), -cos(pi x/l) sin(pi y/l))`.
    Vortices {
        /// Vortex speed `U_v`.
        speed: f64,
        /// Cell size `l` (paper: L).
        cell: f64,
    },
}

impl FlowConfig {
    /// Refuses a flow whose values are not finite or whose vortex cell is not positive.
    pub fn validate(&self) -> std::result::Result<(), String> {
        match *self {
            FlowConfig::Uniform { ux, uy } if !(ux.is_finite() && uy.is_finite()) => {
                Err(format!("uniform flow ({ux}, {uy}) is not finite"))
            }
            FlowConfig::Vortices { speed, cell } if !(speed.is_finite() && cell.is_finite() && cell > 0.0) => {
                Err(format!("vortices of speed {speed} and cell {cell}: need finite values and a positive cell"))
            }
            _ => Ok(()),
        }
    }

    /// The vorticity `dv/dx - du/dy` at `x` (the background of the vortex figures).
    pub fn vorticity(&self, x: [f64; 2]) -> f64 {
        match *self {
            FlowConfig::Uniform { .. } => 0.0,
            FlowConfig::Vortices { speed, cell } => {
                let (a, b) = (PI * x[0] / cell, PI * x[1] / cell);
                2.0 * speed * PI / cell * a.sin() * b.sin()
            }
        }
    }
}

impl AmbientFlow for FlowConfig {
    fn velocity(&self, x: [f64; 2], _t: f64) -> [f64; 2] {
        match *self {
            FlowConfig::Uniform { ux, uy } => [ux, uy],
            FlowConfig::Vortices { speed, cell } => {
                let (a, b) = (PI * x[0] / cell, PI * x[1] / cell);
                [speed * a.sin() * b.cos(), -speed * a.cos() * b.sin()]
            }
        }
    }
}
