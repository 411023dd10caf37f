//! numpy <-> Rust conversions and the input tuple.

use numpy::PyReadonlyArray1;

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};

/// A 1-D float array as an owned vector (copies; the GIL is released afterwards).
pub fn vec1(a: &PyReadonlyArray1<'_, f64>) -> Vec<f64> {
    a.as_array().iter().copied().collect()
}

/// Input as passed from Python: (kind, times, weights) with kind "step" | "impulse".
pub type InputSpec = (String, Vec<f64>, Vec<f64>);

pub fn excitation(spec: InputSpec) -> Result<Excitation> {
    let (kind, times, weights) = spec;
    let kind = match kind.as_str() {
        "step" => Kind::Step,
        "impulse" => Kind::Impulse,
        other => return Err(Error::Input(format!("input kind must be \"step\" or \"impulse\", got {other:?}"))),
    };
    Excitation::new(kind, times, weights)
}
