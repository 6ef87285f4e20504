//! The two levels over the environments: the primitive skills (trained low-level policies
//! driven as fixed strokes) and the upper level that sequences them up a chemical gradient.

pub mod chemotaxis;
pub mod primitives;
