//! The one error type of the numerical core.
//!
//! Each variant maps to exactly one Python exception class in
//! `rust/python/errors.rs`; keep the two in step.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// The caller's data or arguments are unusable; the message says what to fix.
    #[error("{0}")]
    Input(String),
    /// A matrix that should be positive definite is not (numerically).
    #[error("matrix not positive definite at pivot {pivot} (value {value:e}); the noise variance tau is too small for the conditioning of the output kernel")]
    NotPositiveDefinite { pivot: usize, value: f64 },
    /// A numerical procedure lost accuracy or failed.
    #[error("{0}")]
    Numerical(String),
    /// The optimiser or a solver did not converge.
    #[error("{0}")]
    Convergence(String),
    /// The problem is too large for the requested dense algorithm.
    #[error("{0}")]
    TooLarge(String),
}

pub type Result<T> = std::result::Result<T, Error>;
