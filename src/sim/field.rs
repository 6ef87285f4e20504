//! Chemical fields: concentrations and gradients the swimmers sense, from point sources that
//! may move, behind a trait that a field computed on a grid (the channel) can also implement.
//!
//! In free space a source of strength `Q` at `r_s` gives `C(r) = Q / (4 pi |r - r_s|)` (the
//! Laplace equation's fundamental solution in 3D, evaluated in the swimmers' plane); sources
//! superpose.

use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A concentration field in the plane, possibly changing in time.
pub trait ChemicalField: Send + Sync {
    /// Concentration at `x` at time `t`.
    fn concentration(&self, x: [f64; 2], t: f64) -> f64;
    /// Gradient of the concentration at `x` at time `t`.
    fn gradient(&self, x: [f64; 2], t: f64) -> [f64; 2];
    /// Where the swimmer should go at time `t` (for the distance in the step info), if the
    /// field names a target.
    fn target(&self, _t: f64) -> Option<[f64; 2]> {
        None
    }
}

/// Where a source is at time `t` (units of `1 / Omega_hat` and `L`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SourcePath {
    /// Fixed at `(x, y)`.
    Static {
        /// x.
        x: f64,
        /// y.
        y: f64,
    },
    /// `center + radius (cos(omega t + phase), sin(omega t + phase))`; the paper's chain target
    /// is centre 0, radius 2, omega 1e-3 (speed `U_s = omega radius`).
    Circle {
        /// Centre.
        center: [f64; 2],
        /// Radius.
        radius: f64,
        /// Angular speed.
        omega: f64,
        /// Phase at t = 0.
        #[serde(default)]
        phase: f64,
    },
    /// `center + scale (sin(omega t), sin(omega t) cos(omega t))`; the paper's ring target is
    /// scale 1, omega 1 / 4000.
    FigureEight {
        /// Centre.
        center: [f64; 2],
        /// Size.
        scale: f64,
        /// Angular speed.
        omega: f64,
    },
    /// Along the polyline `points` at constant `speed`, looping back to the start when `closed`
    /// and stopping at the end otherwise.
    Polyline {
        /// Vertices of the path.
        points: Vec<[f64; 2]>,
        /// Speed along the path.
        speed: f64,
        /// Whether the path closes on itself.
        #[serde(default)]
        closed: bool,
    },
}

impl SourcePath {
    /// Checks the path's values.
    pub fn validate(&self) -> Result<()> {
        let finite = |key: &str, v: f64| if v.is_finite() { Ok(()) } else { Err(invalid(key, v, "must be finite")) };
        match self {
            SourcePath::Static { x, y } => {
                finite("source.x", *x)?;
                finite("source.y", *y)
            }
            SourcePath::Circle { center, radius, omega, phase } => {
                finite("source.center", center[0])?;
                finite("source.center", center[1])?;
                finite("source.omega", *omega)?;
                finite("source.phase", *phase)?;
                if !(radius.is_finite() && *radius > 0.0) {
                    return Err(invalid("source.radius", radius, "must be positive"));
                }
                Ok(())
            }
            SourcePath::FigureEight { center, scale, omega } => {
                finite("source.center", center[0])?;
                finite("source.center", center[1])?;
                finite("source.omega", *omega)?;
                if !(scale.is_finite() && *scale > 0.0) {
                    return Err(invalid("source.scale", scale, "must be positive"));
                }
                Ok(())
            }
            SourcePath::Polyline { points, speed, .. } => {
                if points.len() < 2 {
                    return Err(invalid("source.points", points.len(), "a polyline needs at least 2 points"));
                }
                if points.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(invalid("source.points", format!("{points:?}"), "must be finite"));
                }
                if !(speed.is_finite() && *speed >= 0.0) {
                    return Err(invalid("source.speed", speed, "must be finite and not negative"));
                }
                Ok(())
            }
        }
    }

    /// Position at time `t`.
    pub fn position(&self, t: f64) -> [f64; 2] {
        match self {
            SourcePath::Static { x, y } => [*x, *y],
            SourcePath::Circle { center, radius, omega, phase } => {
                let a = omega * t + phase;
                [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
            }
            SourcePath::FigureEight { center, scale, omega } => {
                let a = omega * t;
                [center[0] + scale * a.sin(), center[1] + scale * a.sin() * a.cos()]
            }
            SourcePath::Polyline { points, speed, closed } => {
                let mut legs: Vec<([f64; 2], [f64; 2])> = points.windows(2).map(|w| (w[0], w[1])).collect();
                if *closed {
                    legs.push((points[points.len() - 1], points[0]));
                }
                let len = |a: [f64; 2], b: [f64; 2]| ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                let total: f64 = legs.iter().map(|&(a, b)| len(a, b)).sum();
                if total == 0.0 {
                    return points[0];
                }
                let mut s = speed * t.max(0.0);
                if *closed {
                    s = s.rem_euclid(total);
                } else if s >= total {
                    return points[points.len() - 1];
                }
                for &(a, b) in &legs {
                    let l = len(a, b);
                    if s <= l && l > 0.0 {
                        let f = s / l;
                        return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
                    }
                    s -= l;
                }
                points[points.len() - 1]
            }
        }
    }
}

/// One point source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSource {
    /// Strength `Q`.
    pub strength: f64,
    /// Trajectory.
    pub path: SourcePath,
}

/// Superposed point sources in free space.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSources {
    /// The sources.
    pub sources: Vec<PointSource>,
}

/// The concentration is capped at this distance from a source (units of L) so that a sensor
/// sitting on a source reads a large finite value instead of infinity.
pub const CORE_RADIUS: f64 = 1e-6;

impl PointSources {
    /// Checks strengths and paths.
    pub fn validate(&self) -> Result<()> {
        for s in &self.sources {
            if !(s.strength.is_finite() && s.strength.abs() <= 1e12) {
                return Err(invalid("source.strength", s.strength, "must be finite, at most 1e12 in size"));
            }
            s.path.validate()?;
        }
        Ok(())
    }
}

impl ChemicalField for PointSources {
    fn concentration(&self, x: [f64; 2], t: f64) -> f64 {
        self.sources
            .iter()
            .map(|s| {
                let p = s.path.position(t);
                let r = ((x[0] - p[0]).powi(2) + (x[1] - p[1]).powi(2)).sqrt().max(CORE_RADIUS);
                s.strength / (4.0 * PI * r)
            })
            .sum()
    }

    fn gradient(&self, x: [f64; 2], t: f64) -> [f64; 2] {
        let mut g = [0.0; 2];
        for s in &self.sources {
            let p = s.path.position(t);
            let d = [x[0] - p[0], x[1] - p[1]];
            let r = (d[0] * d[0] + d[1] * d[1]).sqrt().max(CORE_RADIUS);
            let c = -s.strength / (4.0 * PI * r * r * r);
            g[0] += c * d[0];
            g[1] += c * d[1];
        }
        g
    }

    /// The first source is the target.
    fn target(&self, t: f64) -> Option<[f64; 2]> {
        self.sources.first().map(|s| s.path.position(t))
    }
}
