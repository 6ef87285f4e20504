//! chemoswim: articulated microswimmers (chain and ring) in Stokes flow, simulated with 3D
//! regularized Stokeslets, learning to swim and to do chemotaxis with hierarchical PPO.
//!
//! Floors, each importing only from those below it (see ARCHITECTURE.md):
//! [`util`] and [`error`]; [`sim`] (one swimmer's physics); [`batch`] and [`gpu`] (many
//! swimmers at once, CPU and GPU); [`env`](mod@env) (sensors, rewards, scenarios); [`rl`]
//! (generic PPO over any [`rl::env::RlEnv`]); [`hierarchy`] (primitive skills and the upper
//! level); [`tools`] (what the command line runs).
#![warn(missing_docs)]

pub mod batch;
pub mod env;
pub mod error;
pub mod gpu;
pub mod hierarchy;
pub mod rl;
pub mod sim;
pub mod tools;
pub mod util;

pub use error::{Error, Result};
pub use sim::swimmer::{Pose, Swimmer, Topology};
