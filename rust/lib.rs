//! ctkrs: nonparametric continuous-time identification of linear systems with
//! stable-spline kernels (Scandella, Mazzoleni, Formentin & Previdi,
//! IFAC-PapersOnLine 54-7, 2021), with an O(n) structured likelihood.
//!
//! Layers, each depending only on those above it: [`scalar`] (forward-mode
//! tangents), [`kernels`] (the kernel interface, the stable spline of eq. 10 and the DC kernel), [`input`], [`record`],
//! [`okernel`] (dense O), [`dense`] and [`structured`] (eq. 7),
//! [`likelihood`], [`grid`] (the lag-grid path), [`optimize`], [`miso`] (several inputs), [`response`], [`identified`] (the model handle), [`bands`] (posterior covariances), [`l1`]. The PyO3 bindings live
//! in `python/` behind the `python` feature.

pub mod error;
pub mod scalar;
pub mod kernels;
pub mod input;
pub mod record;
pub mod okernel;
pub mod noise;
pub mod student;
pub mod dense;
pub mod structured;
pub mod grid;
pub mod likelihood;
pub mod optimize;
pub mod miso;
pub mod response;
pub mod identified;
pub mod bands;
pub mod cod;
pub mod l1;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
