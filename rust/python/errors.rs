//! The one mapping from core error variants to Python exception classes
//! (defined in `ctkrs.errors`). Tested variant by variant in tests/test_errors.py.

use pyo3::prelude::*;

use crate::error::Error;

/// Python class name in `ctkrs.errors` for each variant.
pub fn class_name(e: &Error) -> &'static str {
    match e {
        Error::Input(_) => "InputError",
        Error::TooLarge(_) => "TooLargeError",
        Error::NotPositiveDefinite { .. } | Error::Numerical(_) => "NumericalError",
        Error::Convergence(_) => "ConvergenceError",
    }
}

pub fn to_pyerr(py: Python<'_>, e: Error) -> PyErr {
    let make = || -> PyResult<PyErr> {
        let cls = py.import("ctkrs.errors")?.getattr(class_name(&e))?;
        Ok(PyErr::from_value(cls.call1((e.to_string(),))?))
    };
    make().unwrap_or_else(|err| err)
}

/// A panic caught at the boundary is a bug, not a data error: `ctkrs.errors.InternalError`
/// (not a `CtkrsError`, so `identify_many(errors="return")` never reports it as a record failure).
pub fn panic_to_pyerr(py: Python<'_>, payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let msg = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    let text = format!("internal error in the ctkrs core (a bug; please report it): {msg}");
    let make = || -> PyResult<PyErr> {
        let cls = py.import("ctkrs.errors")?.getattr("InternalError")?;
        Ok(PyErr::from_value(cls.call1((text.clone(),))?))
    };
    make().unwrap_or_else(|err| err)
}
