//! Inputs with closed-form output kernels: superposed steps (Step,
//! PiecewiseConstant) and impulses (method.md section 2).

use crate::error::{Error, Result};

/// What each elementary component of an input is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Unit steps of height `weights[k]` at `times[k]`.
    Step,
    /// Dirac impulses of area `weights[k]` at `times[k]`.
    Impulse,
}

/// An input as a superposition of elementary steps or impulses:
/// u(t) = sum_k w_k e(t - d_k) with e a unit step or a Dirac impulse.
#[derive(Clone, Debug, PartialEq)]
pub struct Excitation {
    pub kind: Kind,
    pub times: Vec<f64>,
    pub weights: Vec<f64>,
}

impl Excitation {
    pub fn step(time: f64, amplitude: f64) -> Result<Self> {
        Self::new(Kind::Step, vec![time], vec![amplitude])
    }

    pub fn impulse(time: f64, area: f64) -> Result<Self> {
        Self::new(Kind::Impulse, vec![time], vec![area])
    }

    /// Validated superposition; components of zero weight are dropped.
    pub fn new(kind: Kind, times: Vec<f64>, weights: Vec<f64>) -> Result<Self> {
        if times.len() != weights.len() {
            return Err(Error::Input(format!(
                "input has {} switching times but {} amplitudes; give one amplitude per time",
                times.len(),
                weights.len()
            )));
        }
        if times.iter().chain(&weights).any(|x| !x.is_finite()) {
            return Err(Error::Input("input times and amplitudes must be finite (no NaN or inf)".into()));
        }
        let (times, weights): (Vec<f64>, Vec<f64>) =
            times.into_iter().zip(weights).filter(|&(_, w)| w != 0.0).unzip();
        if times.is_empty() {
            return Err(Error::Input(
                "the input has zero amplitude: the output carries no information; pass the actual amplitude".into(),
            ));
        }
        Ok(Self { kind, times, weights })
    }

    /// Time of the first component: samples at or before it carry no information.
    pub fn start(&self) -> f64 {
        self.times.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Number of elementary components m.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The single (time, weight) of a one-component input.
    pub fn single(&self) -> Option<(f64, f64)> {
        (self.times.len() == 1).then(|| (self.times[0], self.weights[0]))
    }
}
