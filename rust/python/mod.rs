//! The binding wing: the only place with PyO3 code. `ctkrs._core`.

mod api;
mod bands;
mod convert;
mod errors;
mod types;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    api::register(m)
}
