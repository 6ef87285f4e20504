//! The error type of the library: every rejected input says what was wrong and where.

use thiserror::Error;

/// Everything the library can refuse or fail at.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A swimmer needs at least three hinges.
    #[error("{topology} needs at least 3 hinges, got {got}")]
    TooFewHinges {
        /// `chain` or `ring`.
        topology: &'static str,
        /// The number that was given.
        got: usize,
    },
    /// A vector of the wrong length (angles, rates, ...).
    #[error("{what}: expected {expected} values, got {got}")]
    WrongLength {
        /// What the vector is.
        what: &'static str,
        /// How many values were expected.
        expected: usize,
        /// How many were given.
        got: usize,
    },
    /// A NaN or infinite value.
    #[error("{what}[{index}] is not a finite number ({value})")]
    NonFinite {
        /// What the vector is.
        what: &'static str,
        /// The offending position (0-based).
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A joint angle outside its bound.
    #[error("theta[{index}] = {value} is outside its bound [{lower}, {upper}]")]
    AngleOutOfBound {
        /// Hinge index (0-based).
        index: usize,
        /// The angle.
        value: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// Ring angles that do not close the polygon.
    #[error(
        "ring angles do not close the polygon: end-point gap {gap:.3e} L and angle sum - 2 pi = {sum_error:.3e} (tolerance {tolerance:.1e})"
    )]
    RingNotClosed {
        /// Distance between the end of the last link and vertex 0, in units of L.
        gap: f64,
        /// Sum of the turning angles minus 2 pi.
        sum_error: f64,
        /// The tolerance applied.
        tolerance: f64,
    },
    /// Two links of the swimmer cross each other.
    #[error("links {a} and {b} cross each other (links numbered from 1 at the rear)")]
    LinksCross {
        /// First link (1-based).
        a: usize,
        /// Second link (1-based).
        b: usize,
    },
    /// A setting out of its range.
    #[error("invalid setting `{key}` = {value}: {reason}")]
    InvalidSetting {
        /// The setting's name as the user writes it.
        key: String,
        /// The value given.
        value: String,
        /// What is allowed.
        reason: String,
    },
    /// A numerical solve failed (the Stokeslet system of a swimmer, the channel's Laplace
    /// problem); the message names which and why.
    #[error("solve failed: {0}")]
    SolveFailed(String),
    /// Reading or writing a file or folder failed.
    #[error("{path}: {message}")]
    Io {
        /// The file or folder.
        path: String,
        /// What the operating system said.
        message: String,
    },
    /// A config file that does not parse or does not validate; the message names the key.
    #[error("{file}: {message}")]
    Config {
        /// The file.
        file: String,
        /// What is wrong, with the key.
        message: String,
    },
    /// The GPU backend could not be set up or run (no adapter, a refused device or buffer, a
    /// lost device).
    #[error("GPU: {0}")]
    Gpu(String),
    /// Training could not go on (a non-finite loss, a model or optimizer that cannot be written
    /// or read).
    #[error("training: {0}")]
    Training(String),
    /// A vertex of a swimmer reached a wall or an obstacle; the message names which. A step
    /// that brings a body into contact is refused ([`crate::sim::dynamics::StepReport::contact`]).
    #[error("contact: {0}")]
    Contact(String),
}

/// Result with the library's [`enum@Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that every value of `values` is finite.
pub fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite { what, index, value: values[index] }),
        None => Ok(()),
    }
}

/// Checks that the setting `key` is a positive finite number.
pub fn check_positive(key: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 { Ok(()) } else { Err(invalid(key, value, "must be a positive finite number")) }
}

/// Checks the length of `values`.
pub fn check_len(what: &'static str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() == expected { Ok(()) } else { Err(Error::WrongLength { what, expected, got: values.len() }) }
}

/// Builds an [`Error::Io`] for `path`.
pub fn io_error(path: impl AsRef<std::path::Path>, e: &std::io::Error) -> Error {
    Error::Io { path: path.as_ref().display().to_string(), message: e.to_string() }
}

/// Builds an [`Error::InvalidSetting`].
pub fn invalid(key: &str, value: impl std::fmt::Display, reason: impl Into<String>) -> Error {
    Error::InvalidSetting { key: key.to_string(), value: value.to_string(), reason: reason.into() }
}
