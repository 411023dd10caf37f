//! numpy <-> Rust conversions and the input tuple.

use numpy::PyReadonlyArray1;
use pyo3::prelude::*;

use super::errors::to_pyerr;
use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernels::Family;
use crate::likelihood::Method;
use crate::search::NoiseModel;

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

/// An option parsed once at the boundary into its typed value (polars' `Wrap<T>`): a bad
/// string is an InputError naming the choices, and the core never sees a string.
pub struct Wrap<T>(pub T);

fn option_str(obj: &Borrowed<'_, '_, PyAny>, what: &str) -> PyResult<String> {
    obj.extract::<String>()
        .map_err(|_| to_pyerr(obj.py(), Error::Input(format!("{what} must be a string, got {}", obj.repr().map(|r| r.to_string()).unwrap_or_default()))))
}

impl<'a, 'py> FromPyObject<'a, 'py> for Wrap<Family> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let s = option_str(&obj, "kernel")?;
        Family::parse(&s).map(Wrap).map_err(|e| to_pyerr(obj.py(), e))
    }
}

/// A model's path: "dense", "structured" or "grid" ("auto" is resolved by the fit, on its record).
impl<'a, 'py> FromPyObject<'a, 'py> for Wrap<Method> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let s = option_str(&obj, "method")?;
        Method::named(&s).map(Wrap).map_err(|e| to_pyerr(obj.py(), e))
    }
}

impl<'a, 'py> FromPyObject<'a, 'py> for Wrap<NoiseModel> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let s = option_str(&obj, "noise")?;
        NoiseModel::parse(&s).map(Wrap).map_err(|e| to_pyerr(obj.py(), e))
    }
}
