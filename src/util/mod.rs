//! Small helpers every floor may use: atomic file writes, derived seeds, progress bars.

pub mod fs;
pub mod progress;
pub mod seed;
