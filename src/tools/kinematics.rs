//! One configuration's instantaneous answer: the rigid motion, the vertex pressures and the
//! force and torque residuals of a single Stokeslet solve.

use crate::error::{Result, invalid};
use crate::sim::stokes::solver::SolveInput;
use crate::sim::stokes::{DiscretizationConfig, Medium, Method, QuadratureWeights, Solver};
use crate::sim::swimmer::{BoundKind, Pose, Swimmer, Topology};
use serde::Serialize;

/// What to solve.
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicsRequest {
    /// Chain or ring.
    pub topology: Topology,
    /// Number of hinges (ring: vertices).
    pub hinges: usize,
    /// Shape angles (default: the rest shape).
    pub theta: Option<Vec<f64>>,
    /// Hinge rates (default: zero).
    pub rates: Option<Vec<f64>>,
    /// Direction of link 1 in the lab (radians).
    pub heading: f64,
    /// The discretization.
    pub discretization: DiscretizationConfig,
    /// The joint bound the angles are checked against.
    pub bound: BoundKind,
    /// The fluid.
    pub medium: Medium,
}

/// The discretization a solve used.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DiscretizationReport {
    /// `nn` or `plain`.
    pub method: Method,
    /// Force-point intervals per link.
    pub force_per_link: usize,
    /// Quadrature intervals per link.
    pub quadrature_per_link: usize,
    /// Regularization length in units of L.
    pub epsilon: f64,
    /// `trapezoid` or `uniform`.
    pub quadrature_weights: QuadratureWeights,
    /// Force points in all.
    pub force_points: usize,
    /// Quadrature points in all.
    pub quadrature_points: usize,
}

/// The vertex pressures, with the tips the reward compares.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PressureReport {
    /// Chain: the front tip; ring: vertex N/2.
    pub front_tip: f64,
    /// Chain: the rear tip; ring: vertex 0.
    pub rear_tip: f64,
    /// Every vertex (chain: rear tip, hinges, front tip; ring: vertices 0..N).
    pub points: Vec<f64>,
}

/// What `chemoswim kinematics` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KinematicsReport {
    /// `chain` or `ring`.
    pub swimmer: &'static str,
    /// Number of hinges.
    pub hinges: usize,
    /// The discretization.
    pub discretization: DiscretizationReport,
    /// The fluid.
    pub medium: Medium,
    /// Velocity of vertex 0 (the chain's rear tip).
    pub rear_tip_velocity: [f64; 2],
    /// Rotation rate of link 1.
    pub rotation_rate: f64,
    /// Velocity of the links' centroid.
    pub centroid_velocity: [f64; 2],
    /// Vertex pressures.
    pub pressure: PressureReport,
    /// `|sum of forces|` of the solve.
    pub force_residual: f64,
    /// `|sum of torques|` of the solve.
    pub torque_residual: f64,
}

/// Solves one configuration (viscosity 1, `L = 1`).
pub fn solve(req: &KinematicsRequest) -> Result<KinematicsReport> {
    let sw = Swimmer::new(req.topology, req.hinges, 1.0)?;
    let bounds = sw.bounds(req.bound)?;
    let theta = req.theta.clone().unwrap_or_else(|| sw.rest_shape());
    let rates = req.rates.clone().unwrap_or_else(|| vec![0.0; req.hinges]);
    sw.validate_shape(&theta, &bounds)?;
    if !req.heading.is_finite() {
        return Err(invalid("heading", req.heading, "must be finite"));
    }
    let mut solver = Solver::new(sw, &req.discretization, 1.0)?.with_medium(req.medium)?;
    let input = SolveInput {
        pose: Pose { x: 0.0, y: 0.0, heading: req.heading },
        theta: &theta,
        rates: &rates,
        flow: None,
        time: 0.0,
    };
    solver.check_input(&input)?;
    let sol = solver.solve(&input)?;
    let p = &sol.pressure;
    let (rear, front) = match sw.topology() {
        Topology::Chain => (p[0], p[p.len() - 1]),
        Topology::Ring => (p[0], p[p.len() / 2]),
        Topology::Star => (p[0], p[sw.tips()[0]]),
    };
    let d = solver.discretization();
    Ok(KinematicsReport {
        swimmer: sw.topology().name(),
        hinges: req.hinges,
        medium: req.medium,
        discretization: DiscretizationReport {
            method: req.discretization.method,
            force_per_link: d.force_per_link,
            quadrature_per_link: d.quadrature_per_link,
            epsilon: req.discretization.epsilon,
            quadrature_weights: req.discretization.quadrature_weights,
            force_points: d.force.len(),
            quadrature_points: d.quad.len(),
        },
        rear_tip_velocity: sol.motion.velocity,
        rotation_rate: sol.motion.rotation_rate,
        centroid_velocity: sol.centroid_velocity,
        pressure: PressureReport { front_tip: front, rear_tip: rear, points: sol.pressure.clone() },
        force_residual: sol.force_residual,
        torque_residual: sol.torque_residual,
    })
}
