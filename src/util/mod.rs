//! Small helpers every floor may use: atomic file writes, derived seeds, progress bars,
//! dotted keys into TOML documents.

pub mod dotted;
pub mod fs;
pub mod progress;
pub mod seed;
