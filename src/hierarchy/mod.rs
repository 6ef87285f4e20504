//! The two levels over the environments: the low level (a skill: the swimmers' environment as
//! a PPO task), the primitive skills (trained low-level policies driven as fixed strokes under
//! the body's symmetries), the upper level that sequences them up a chemical gradient, and the
//! training of either level from one config.

pub mod chemotaxis;
pub mod low_level;
pub mod primitives;
pub mod train;
