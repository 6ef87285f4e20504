//! `chemoswim kinematics`: one configuration's rigid motion, pressures and residuals.

use crate::args::{Format, MediumArgs, SwimmerArg, print_json};
use anyhow::{Context, Result};
use chemoswim::sim::stokes::{DiscretizationConfig, Medium, Method, QuadratureWeights};
use chemoswim::sim::swimmer::BoundKind;
use chemoswim::tools::kinematics::{KinematicsRequest, solve};
use clap::ValueEnum;

#[derive(Clone, Copy, ValueEnum)]
pub enum DiscArg {
    Nn,
    Plain,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum WeightsArg {
    Trapezoid,
    Uniform,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum BoundArg {
    Symmetric,
    Asymmetric,
}

#[derive(clap::Args)]
pub struct Args {
    /// Swimmer topology.
    #[arg(long, value_enum)]
    swimmer: SwimmerArg,
    /// Number of hinges N (ring: number of vertices).
    #[arg(long)]
    hinges: usize,
    /// Shape angles, comma separated (default: straight chain / regular ring).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    theta: Option<Vec<f64>>,
    /// Hinge rates, comma separated (default: zero).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    rates: Option<Vec<f64>>,
    /// Direction of link 1 in the lab (radians).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    heading: f64,
    /// Discretization method.
    #[arg(long, value_enum, default_value = "nn")]
    discretization: DiscArg,
    /// Force-point intervals per link.
    #[arg(long)]
    force_per_link: Option<usize>,
    /// Quadrature intervals per link (nn).
    #[arg(long)]
    quadrature_per_link: Option<usize>,
    /// Regularization eps in units of L.
    #[arg(long, default_value_t = 0.0025, allow_hyphen_values = true)]
    epsilon: f64,
    /// Quadrature weights along a chain: uniform (every point the same, the tips included:
    /// the authors' code) or trapezoid (half weight at the tips).
    #[arg(long, value_enum, default_value = "uniform")]
    quadrature_weights: WeightsArg,
    /// Joint bound the angles are checked against.
    #[arg(long, value_enum, default_value = "symmetric")]
    bound: BoundArg,
    /// alpha of the asymmetric bound (its lower side is -alpha theta_hat).
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    bound_alpha: f64,
    #[command(flatten)]
    medium: MediumArgs,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
}

pub fn run(a: Args) -> Result<()> {
    let method = match a.discretization {
        DiscArg::Nn => Method::Nn,
        DiscArg::Plain => Method::Plain,
    };
    let medium = a.medium.medium()?.unwrap_or(Medium::Newtonian);
    let req = KinematicsRequest {
        topology: a.swimmer.into(),
        hinges: a.hinges,
        theta: a.theta,
        rates: a.rates,
        heading: a.heading,
        discretization: DiscretizationConfig {
            method,
            force_per_link: a.force_per_link,
            quadrature_per_link: a.quadrature_per_link,
            epsilon: a.epsilon,
            quadrature_weights: match a.quadrature_weights {
                WeightsArg::Trapezoid => QuadratureWeights::Trapezoid,
                WeightsArg::Uniform => QuadratureWeights::Uniform,
            },
        },
        bound: match a.bound {
            BoundArg::Symmetric => BoundKind::Symmetric { theta_hat: None },
            BoundArg::Asymmetric => BoundKind::Asymmetric { alpha: a.bound_alpha, theta_hat: None },
        },
        medium,
    };
    let r = solve(&req).context("kinematics")?;
    match a.format {
        Format::Json => print_json(&r)?,
        Format::Text => {
            println!("swimmer            {} N = {}", r.swimmer, r.hinges);
            println!("medium             {}", r.medium.describe());
            println!("vertex-0 velocity  ({:+.6e}, {:+.6e})", r.rear_tip_velocity[0], r.rear_tip_velocity[1]);
            println!("rotation rate      {:+.6e}", r.rotation_rate);
            println!("centroid velocity  ({:+.6e}, {:+.6e})", r.centroid_velocity[0], r.centroid_velocity[1]);
            println!("pressure front/rear {:+.6e} / {:+.6e}", r.pressure.front_tip, r.pressure.rear_tip);
            println!("residuals force/torque {:.2e} / {:.2e}", r.force_residual, r.torque_residual);
        }
    }
    Ok(())
}
