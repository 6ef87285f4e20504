//! Prescribed gaits: hinge rates as functions of time, for `chemoswim simulate` and the tests.

use crate::error::{Result, invalid};
use crate::sim::dynamics::RateLaw;
use crate::sim::swimmer::{Swimmer, Topology};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A prescribed stroke. Angles are offsets from the rest shape; for the ring every rate
/// vector goes through the closure projection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Gait {
    /// `theta_i = A sin(omega t - k i)`, rates `A omega cos(omega t - k i)`.
    TravellingWave {
        /// Amplitude `A` (radians).
        amplitude: f64,
        /// Angular frequency `omega`.
        omega: f64,
        /// Phase shift `k` between neighbouring hinges.
        wavenumber: f64,
    },
    /// Purcell's square stroke generalized: the rear half of the hinges and the front half
    /// move in turn between `-A` and `+A` at constant rate, four legs per period.
    Square {
        /// Amplitude `A`.
        amplitude: f64,
        /// Period `T`.
        period: f64,
    },
    /// A reciprocal stroke `theta_i = A c_i sin(2 pi t / T)`, which retraces its path.
    Reciprocal {
        /// Amplitude `A`.
        amplitude: f64,
        /// Period `T`.
        period: f64,
        /// The profile `c_i` (default all ones).
        #[serde(default)]
        profile: Option<Vec<f64>>,
    },
    /// Piecewise-constant rates read from a CSV file: rows `t, r_1, .., r_N`, each row's rates
    /// held until the next row's time (the last row's until the end).
    Csv {
        /// Path of the file.
        path: String,
    },
}

/// A gait resolved for one swimmer: can give the initial shape and the rates at any time.
#[derive(Debug, Clone)]
pub struct ResolvedGait {
    gait: Gait,
    swimmer: Swimmer,
    omega_hat: f64,
    table: Vec<(f64, Vec<f64>)>,
}

impl Gait {
    /// The period of the gait, if it is periodic.
    pub fn period(&self) -> Option<f64> {
        match self {
            Gait::TravellingWave { omega, .. } => Some(2.0 * PI / omega.abs()),
            Gait::Square { period, .. } | Gait::Reciprocal { period, .. } => Some(*period),
            Gait::Csv { .. } => None,
        }
    }

    /// Checks the gait against the swimmer and the rate bound and loads any table.
    pub fn resolve(&self, swimmer: Swimmer, omega_hat: f64) -> Result<ResolvedGait> {
        // A profile or table covers every shape variable (the strains too, when the links
        // stretch); the wave and the square stroke move the angles only.
        let n = swimmer.shape_len();
        let finite_pos = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(invalid(key, v, "must be a positive finite number")) }
        };
        let mut table = Vec::new();
        let peak_rate = match self {
            Gait::TravellingWave { amplitude, omega, wavenumber } => {
                finite_pos("gait.amplitude", *amplitude)?;
                if !omega.is_finite() || *omega == 0.0 {
                    return Err(invalid("gait.omega", omega, "must be finite and non-zero"));
                }
                if !wavenumber.is_finite() {
                    return Err(invalid("gait.wavenumber", wavenumber, "must be finite"));
                }
                amplitude * omega.abs()
            }
            Gait::Square { amplitude, period } => {
                finite_pos("gait.amplitude", *amplitude)?;
                finite_pos("gait.period", *period)?;
                8.0 * amplitude / period
            }
            Gait::Reciprocal { amplitude, period, profile } => {
                finite_pos("gait.amplitude", *amplitude)?;
                finite_pos("gait.period", *period)?;
                let cmax = match profile {
                    Some(p) => {
                        if p.len() != n {
                            return Err(invalid(
                                "gait.profile",
                                format!("{} values", p.len()),
                                format!("needs {n} values"),
                            ));
                        }
                        if p.iter().any(|c| !c.is_finite()) {
                            return Err(invalid("gait.profile", format!("{p:?}"), "values must be finite"));
                        }
                        p.iter().fold(0.0f64, |m, c| m.max(c.abs()))
                    }
                    None => 1.0,
                };
                amplitude * cmax * 2.0 * PI / period
            }
            Gait::Csv { path } => {
                table = read_rate_table(path, n)?;
                table.iter().flat_map(|r| r.1.iter()).fold(0.0f64, |m, r| m.max(r.abs()))
            }
        };
        if let (Gait::Csv { path }, true) = (self, peak_rate > omega_hat * (1.0 + 1e-12)) {
            return Err(invalid(
                "gait.path",
                path,
                format!("holds a hinge rate of {peak_rate:.4e}, beyond omega_hat = {omega_hat}"),
            ));
        }
        if peak_rate > omega_hat * (1.0 + 1e-12) {
            return Err(invalid(
                "gait",
                format!("peak hinge rate {peak_rate:.4}"),
                format!("exceeds omega_hat = {omega_hat}: lower the amplitude or frequency"),
            ));
        }
        Ok(ResolvedGait { gait: self.clone(), swimmer, omega_hat, table })
    }
}

impl ResolvedGait {
    /// The shape at `t = 0`: the gait's own for the chain, the closed shape nearest to it for the ring.
    pub fn initial_shape(&self) -> Vec<f64> {
        let n = self.swimmer.hinges();
        let rest = self.swimmer.rest_angle();
        let mut offsets: Vec<f64> = match &self.gait {
            Gait::TravellingWave { amplitude, wavenumber, .. } => {
                (0..n).map(|i| amplitude * (-wavenumber * i as f64).sin()).collect()
            }
            Gait::Square { amplitude, .. } => vec![-amplitude; n],
            Gait::Reciprocal { .. } | Gait::Csv { .. } => vec![0.0; n],
        };
        // Unstretched links.
        offsets.resize(self.swimmer.shape_len(), 0.0);
        match self.swimmer.topology() {
            Topology::Chain | Topology::Star => {
                offsets.iter().enumerate().map(|(i, o)| if i < n { rest + o } else { *o }).collect()
            }
            Topology::Ring => self.swimmer.closed_shape_near(&offsets).expect("length matches"),
        }
    }

    fn raw_rates(&self, t: f64, out: &mut [f64]) {
        let n = self.swimmer.hinges();
        match &self.gait {
            Gait::TravellingWave { amplitude, omega, wavenumber } => {
                for (i, o) in out.iter_mut().enumerate().take(n) {
                    *o = amplitude * omega * (omega * t - wavenumber * i as f64).cos();
                }
            }
            Gait::Square { amplitude, period } => {
                let rate = 4.0 * amplitude / (period / 2.0);
                let phase = (t / period).rem_euclid(1.0);
                let leg = ((phase * 4.0).floor() as usize).min(3);
                let half = n / 2;
                for (i, o) in out.iter_mut().enumerate().take(n) {
                    let rear = i < half;
                    *o = match (leg, rear) {
                        (0, true) | (1, false) => rate,
                        (2, true) | (3, false) => -rate,
                        _ => 0.0,
                    };
                }
            }
            Gait::Reciprocal { amplitude, period, profile } => {
                let w = 2.0 * PI / period;
                for (i, o) in out.iter_mut().enumerate() {
                    let c = profile.as_ref().map_or(1.0, |p| p[i]);
                    *o = amplitude * c * w * (w * t).cos();
                }
            }
            Gait::Csv { .. } => {
                let row = self.table.iter().rposition(|r| r.0 <= t).unwrap_or(0);
                out.copy_from_slice(&self.table[row].1);
            }
        }
    }
}

impl RateLaw for ResolvedGait {
    fn rates(&self, t: f64, theta: &[f64], out: &mut [f64]) {
        let mut raw = vec![0.0; out.len()];
        self.raw_rates(t, &mut raw);
        self.swimmer.admissible_rates(theta, &raw, self.omega_hat, out);
    }
}

/// Reads a rate table `t, r_1, .., r_N` (a header line of non-numbers is skipped).
fn read_rate_table(path: &str, n: usize) -> Result<Vec<(f64, Vec<f64>)>> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::error::io_error(path, &e))?;
    let mut rows: Vec<(f64, Vec<f64>)> = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: std::result::Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
        let values = match parsed {
            Ok(v) => v,
            Err(_) if rows.is_empty() && lineno == 0 => continue, // header
            Err(_) => {
                return Err(invalid("gait.path", format!("{path}:{}", lineno + 1), "has a value that is not a number"));
            }
        };
        if values.len() != n + 1 {
            return Err(invalid(
                "gait.path",
                format!("{path}:{}", lineno + 1),
                format!("needs {} columns (t and {n} rates), has {}", n + 1, values.len()),
            ));
        }
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Err(invalid(
                "gait.path",
                format!("{path}:{}", lineno + 1),
                format!("has a non-finite value {bad}"),
            ));
        }
        if rows.last().is_some_and(|r| r.0 >= values[0]) {
            return Err(invalid("gait.path", format!("{path}:{}", lineno + 1), "times must increase"));
        }
        rows.push((values[0], values[1..].to_vec()));
    }
    if rows.is_empty() {
        return Err(invalid("gait.path", path, "holds no rows"));
    }
    Ok(rows)
}
