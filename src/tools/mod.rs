//! What the command line runs: prescribed-gait simulation, skill and chemotaxis evaluation,
//! parameter sweeps, throughput benchmarks and figures.

pub mod bench;
pub mod evaluate;
pub mod kinematics;
pub mod plot;
pub mod simulate;
pub mod skill;
pub mod slurm;
