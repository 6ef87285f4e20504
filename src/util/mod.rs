//! Small helpers every floor may use: progress bars.

pub mod progress;
