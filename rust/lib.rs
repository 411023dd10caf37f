//! ctkrs: nonparametric continuous-time identification of linear systems with
//! stable-spline kernels (Scandella, Mazzoleni, Formentin & Previdi,
//! IFAC-PapersOnLine 54-7, 2021), with an O(n) structured likelihood.
//!
//! Folders by concept, each depending only on those above it (docs/architecture.md is the map):
//! the foundations [`error`], [`scalar`] (forward-mode tangents), [`input`], [`record`];
//! [`kernels`] (the kernel interface, the stable spline of eq. 10, the DC kernel, the output
//! kernels O); [`noise`] (white, OU, Student-t); [`likelihood`] (eq. 7 on the dense, structured and
//! lag-grid paths); [`search`] (the hyperparameter search, one input or several); [`realisation`]
//! (COD, least-L1); [`posterior`] (responses, the model handle, bands). The PyO3 bindings live in
//! `python/` behind the `python` feature.

pub mod error;
pub mod scalar;
pub mod input;
pub mod record;
pub mod kernels;
pub mod noise;
pub mod likelihood;
pub mod search;
pub mod realisation;
pub mod posterior;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
