//! Prescribed-gait runs: integrate a swimmer under a gait, write its trajectory and a summary.

use crate::error::{Error, Result, invalid};
use crate::sim::config::{PhysicsConfig, SwimmerConfig, one};
use crate::sim::dynamics::{NullRule, TimeConfig};
use crate::sim::dynamics::{State, Stepper};
use crate::sim::gait::Gait;
use crate::sim::stokes::Solver;
use crate::sim::stokes::flow::FlowConfig;
use crate::sim::stokes::{DiscretizationConfig, Medium};
use crate::sim::swimmer::Pose;
use crate::sim::swimmer::{BoundKind, Topology};
use crate::util::fs::write_atomic;
use serde::{Deserialize, Serialize};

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
    /// The fluid (`[medium]`, Newtonian by default).
    #[serde(default, skip_serializing_if = "Medium::is_newtonian")]
    pub medium: Medium,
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
            swimmer: SwimmerConfig {
                topology: Topology::Chain,
                hinges: 9,
                arms: None,
                arm_links: None,
                length: 1.0,
                bound: BoundKind::default(),
                extension: None,
            },
            discretization: DiscretizationConfig::default(),
            time: TimeConfig::default(),
            null_rule: NullRule::default(),
            omega_hat: 1.0,
            mu: 1.0,
            medium: Medium::Newtonian,
            duration: 10.0 * 2.0 * std::f64::consts::PI / omega,
            sample_every: None,
            gait: Gait::TravellingWave { amplitude: 0.5, omega, wavenumber: 2.0 * std::f64::consts::PI / 9.0 },
            flow: None,
            output: None,
        }
    }

    /// Reads and validates a config file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        Ok(crate::util::fs::read_config(path, Self::from_toml)?.1)
    }

    /// Parses and validates a TOML config; errors name the key.
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        let cfg: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        cfg.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    }

    /// The physics this file states.
    pub fn physics(&self) -> PhysicsConfig {
        PhysicsConfig {
            swimmer: self.swimmer,
            discretization: self.discretization,
            time: self.time,
            null_rule: self.null_rule,
            omega_hat: self.omega_hat,
            mu: self.mu,
            medium: self.medium,
        }
    }

    /// Checks the values that serde cannot.
    pub fn validate(&self) -> Result<()> {
        let sw = self.physics().validate()?;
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

/// One trajectory sample.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Time.
    pub t: f64,
    /// Pose.
    pub pose: Pose,
    /// Shape angles.
    pub theta: Vec<f64>,
    /// Centroid of the links.
    pub centroid: [f64; 2],
}

/// What a run reports.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Chain or ring.
    pub swimmer: String,
    /// Number of hinges.
    pub hinges: usize,
    /// Simulated time.
    pub duration: f64,
    /// Gait period, if periodic.
    pub period: Option<f64>,
    /// Whole periods used for the mean speed.
    pub periods: Option<usize>,
    /// Mean centroid speed over the whole periods (units of `Omega_hat L`).
    pub mean_speed: f64,
    /// Mean centroid velocity over the whole periods (units of `Omega_hat L`).
    pub mean_velocity: [f64; 2],
    /// Net centroid displacement per period (units of L).
    pub displacement_per_period: Option<f64>,
    /// Mean rotation rate of link 1 over the whole periods (units of `Omega_hat`).
    pub mean_rotation_rate: f64,
    /// Number of Stokes solves.
    pub solves: usize,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
    /// Final state.
    pub final_pose: Pose,
}

/// Runs `cfg` and returns the samples and the summary (nothing written).
pub fn run(cfg: &SimulateConfig) -> Result<(Vec<Sample>, Summary)> {
    cfg.validate()?;
    let swimmer = cfg.swimmer.build()?;
    let bounds = swimmer.bounds(cfg.swimmer.bound)?;
    let gait = cfg.gait.resolve(swimmer, cfg.omega_hat)?;
    let solver = Solver::new(swimmer, &cfg.discretization, cfg.mu)?.with_medium(cfg.medium)?;
    let mut stepper = Stepper::new(solver, cfg.time, bounds, cfg.omega_hat)?.with_null_rule(cfg.null_rule)?;
    if let Some(flow) = cfg.flow {
        stepper = stepper.with_flow(Box::new(flow));
    }
    let mut state = State { pose: Pose::default(), theta: gait.initial_shape(), time: 0.0 };
    swimmer.check_shape(&state.theta)?;
    let sample_every = cfg.sample_every.unwrap_or(cfg.time.rl_step);
    let chunks = (cfg.duration / sample_every).round().max(1.0) as usize;
    let dt = cfg.duration / chunks as f64;
    let sample = |s: &State| Sample {
        t: s.time,
        pose: s.pose,
        theta: s.theta.clone(),
        centroid: swimmer.centroid(s.pose, &s.theta),
    };
    let mut samples = vec![sample(&state)];
    let started = std::time::Instant::now();
    let mut solves = 0;
    for _ in 0..chunks {
        solves += stepper.advance(&mut state, dt, &gait)?.solves;
        if let Some((a, b)) = swimmer.crossing(&state.theta) {
            return Err(Error::InvalidSetting {
                key: "gait".into(),
                value: format!("t = {:.4}", state.time),
                reason: format!("links {} and {} cross", a + 1, b + 1),
            });
        }
        samples.push(sample(&state));
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let period = cfg.gait.period();
    // Whole periods from the start, measured on the samples.
    let (end_index, periods) = match period {
        Some(p) => {
            let whole = (cfg.duration / p + 1e-9).floor() as usize;
            if whole >= 1 {
                let t_end = whole as f64 * p;
                let idx = samples.iter().position(|s| s.t >= t_end - 1e-9 * p).unwrap_or(samples.len() - 1);
                (idx, Some(whole))
            } else {
                (samples.len() - 1, None)
            }
        }
        None => (samples.len() - 1, None),
    };
    let (a, b) = (&samples[0], &samples[end_index]);
    let span = (b.t - a.t).max(f64::MIN_POSITIVE);
    let scale = cfg.omega_hat * swimmer.length();
    let v = [(b.centroid[0] - a.centroid[0]) / span / scale, (b.centroid[1] - a.centroid[1]) / span / scale];
    let disp = ((b.centroid[0] - a.centroid[0]).powi(2) + (b.centroid[1] - a.centroid[1]).powi(2)).sqrt();
    let summary = Summary {
        swimmer: swimmer.topology().name().into(),
        hinges: swimmer.hinges(),
        duration: cfg.duration,
        period,
        periods,
        mean_speed: (v[0] * v[0] + v[1] * v[1]).sqrt(),
        mean_velocity: v,
        displacement_per_period: periods.map(|p| disp / p as f64 / swimmer.length()),
        mean_rotation_rate: (b.pose.heading - a.pose.heading) / span / cfg.omega_hat,
        solves,
        wall_seconds,
        final_pose: state.pose,
    };
    Ok((samples, summary))
}

/// Writes `trajectory.csv` (t, x, y, heading, theta_1..theta_N, cx, cy) and `summary.json`,
/// each through a temporary file and a rename so that no half-written file is left.
pub fn write_outputs(dir: &std::path::Path, samples: &[Sample], summary: &Summary) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let n = samples.first().map_or(0, |s| s.theta.len());
    let mut csv = String::from("t,x,y,heading");
    for i in 1..=n {
        csv.push_str(&format!(",theta_{i}"));
    }
    csv.push_str(",cx,cy\n");
    for s in samples {
        csv.push_str(&format!("{},{},{},{}", s.t, s.pose.x, s.pose.y, s.pose.heading));
        for t in &s.theta {
            csv.push_str(&format!(",{t}"));
        }
        csv.push_str(&format!(",{},{}\n", s.centroid[0], s.centroid[1]));
    }
    write_atomic(&dir.join("trajectory.csv"), csv.as_bytes())?;
    let json = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    write_atomic(&dir.join("summary.json"), json.as_bytes())
}
