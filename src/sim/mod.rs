//! The physics of one swimmer: body geometry, Stokeslet hydrodynamics, time stepping,
//! prescribed strokes, chemical fields and the constriction channel. Knows nothing of batches,
//! environments or learning.

pub mod channel;
pub mod config;
pub mod dynamics;
pub mod field;
pub mod gait;
pub mod stokes;
pub mod swimmer;
