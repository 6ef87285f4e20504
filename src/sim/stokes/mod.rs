//! Stokes flow around a planar swimmer: regularized Stokeslet kernels, the discretization of
//! the body and the force- and torque-free solve.

pub mod discretization;
pub mod flow;
pub mod kernel;
pub mod krylov;
pub mod medium;
pub mod solver;
pub mod wall;

pub use discretization::{Discretization, DiscretizationConfig, Method, QuadratureWeights};
pub use flow::AmbientFlow;
pub use medium::Medium;
pub use solver::{HardContact, LaneKind, LaneSolver, SharedFluid, SharedSolve, Solution, SolveMode, Solver};
