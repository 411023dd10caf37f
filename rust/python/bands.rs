//! The posterior covariance of a model's responses (rust/posterior/bands.rs) as a frozen pyclass.

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1};
use pyo3::prelude::*;

use super::api::run;
use super::convert::{excitation, vec1, InputSpec};
use crate::posterior::bands::{Covariance, JointCovariance, Query};
use crate::error::Error;
use crate::kernels::Spec;
use crate::noise::whiten::GridNoise;

/// Sigma1 of an identified model, factored once (dense, structured or grid path); every band
/// is a query against it. Conditioned on the identified hyperparameters.
#[pyclass(frozen, module = "ctkrs._core")]
pub struct PosteriorCovariance {
    inner: Covariance,
}

impl From<Covariance> for PosteriorCovariance {
    fn from(inner: Covariance) -> Self {
        Self { inner }
    }
}

#[pymethods]
impl PosteriorCovariance {
    /// Posterior variances of the outputs for `input` at `at` (the exact GP functional; an
    /// impulse at 0 gives g, a unit step at 0 the step response).
    fn output_variance<'py>(&self, py: Python<'py>, at: PyReadonlyArray1<'py, f64>, input: InputSpec) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        let v = run(py, || self.inner.variances(&Query::Output(&excitation(input)?, &at)))?;
        Ok(v.into_pyarray(py))
    }

    /// Posterior variances of predicted outputs, as the likelihood models them (on the lag
    /// grid: the interpolated step response).
    fn predict_variance<'py>(&self, py: Python<'py>, at: PyReadonlyArray1<'py, f64>, input: InputSpec) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        let v = run(py, || self.inner.variances(&Query::Predict(&excitation(input)?, &at)))?;
        Ok(v.into_pyarray(py))
    }

    /// The full posterior covariance of the outputs for `input` at `at` (len(at) square).
    fn output_covariance<'py>(&self, py: Python<'py>, at: PyReadonlyArray1<'py, f64>, input: InputSpec) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let at = vec1(&at);
        let n = at.len();
        let v = run(py, || {
            let c = self.inner.covariance(&Query::Output(&excitation(input)?, &at))?;
            Array2::from_shape_vec((n, n), c).map_err(|e| Error::Numerical(e.to_string()))
        })?;
        Ok(v.into_pyarray(py))
    }

    /// Sigma1^-1 1 at lam = 1 (knot weights on the grid): how a constant offset of the data (the
    /// baseline's error) moves the estimate.
    fn offset_weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(run(py, || self.inner.offset_weights())?.into_pyarray(py))
    }

    /// Posterior covariance of (Re G(j omega), Im G(j omega)): shape (len(omega), 2, 2).
    fn frequency_covariance<'py>(&self, py: Python<'py>, omega: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let omega = vec1(&omega);
        let n = omega.len();
        let v = run(py, || {
            let c = self.inner.variances(&Query::Frequency(&omega))?;
            Array3::from_shape_vec((n, 2, 2), c).map_err(|e| Error::Numerical(e.to_string()))
        })?;
        Ok(v.into_pyarray(py))
    }
}

/// The joint posterior of a several-input model (rust/posterior/bands.rs `JointCovariance`): channel i's
/// bands account for every channel's uncertainty.
#[pyclass(frozen, module = "ctkrs._core")]
pub struct MisoPosterior {
    inner: JointCovariance,
}

impl MisoPosterior {
    /// The joint posterior of a fit, from its own kernels, scales, noise and lag grids (nothing
    /// re-passed through Python; a saved model rebuilds it once with [`MisoPosterior::py_new`]).
    pub(super) fn of_fit(fit: &crate::search::miso::MisoFit) -> crate::error::Result<Self> {
        let ks = fit.channels.iter().map(|c| Spec::stable_spline(fit.q).build(&[c.beta])).collect::<crate::error::Result<Vec<_>>>()?;
        let lams = fit.channels.iter().map(|c| c.lam).collect();
        let knots = fit.channels.iter().map(|c| c.grid.knots().to_vec()).collect();
        Ok(Self { inner: JointCovariance::new(ks, lams, fit.tau, &fit.t, fit.inputs.clone(), knots, GridNoise::ou(fit.ou))? })
    }
}

#[pymethods]
impl MisoPosterior {
    #[new]
    #[pyo3(signature = (t, inputs, order, lams, betas, tau, knots, tau_ou=0.0, ell=0.0))]
    fn py_new(
        py: Python<'_>,
        t: PyReadonlyArray1<'_, f64>,
        inputs: Vec<InputSpec>,
        order: usize,
        lams: Vec<f64>,
        betas: Vec<f64>,
        tau: f64,
        knots: Vec<PyReadonlyArray1<'_, f64>>,
        tau_ou: f64,
        ell: f64,
    ) -> PyResult<Self> {
        let t = vec1(&t);
        let knots: Vec<Vec<f64>> = knots.iter().map(vec1).collect();
        run(py, || {
            let ks = betas.iter().map(|&b| Spec::stable_spline(order).build(&[b])).collect::<crate::error::Result<Vec<_>>>()?;
            let inputs = inputs.into_iter().map(excitation).collect::<crate::error::Result<Vec<_>>>()?;
            // tau_ou = 0: white noise; else the OU term as a ratio to the white noise (section 10.4).
            let ou = crate::noise::whiten::Whitening::from_variances(tau, tau_ou, ell)?;
            Ok(Self { inner: JointCovariance::new(ks, lams, tau, &t, inputs, knots, GridNoise::ou(ou))? })
        })
    }

    /// Posterior variances of channel `i`'s outputs for `input` at `at` (g or S of the channel).
    fn output_variance<'py>(&self, py: Python<'py>, i: usize, at: PyReadonlyArray1<'py, f64>, input: InputSpec) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        Ok(run(py, || self.inner.variances(i, &Query::Output(&excitation(input)?, &at)))?.into_pyarray(py))
    }

    /// Posterior variances of channel `i`'s part of the output for `input` (on its grid's model).
    fn predict_variance<'py>(&self, py: Python<'py>, i: usize, at: PyReadonlyArray1<'py, f64>, input: InputSpec) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        Ok(run(py, || self.inner.variances(i, &Query::Predict(&excitation(input)?, &at)))?.into_pyarray(py))
    }

    /// Posterior variances of the whole predicted output for one input per channel.
    fn predict_variance_all<'py>(&self, py: Python<'py>, at: PyReadonlyArray1<'py, f64>, inputs: Vec<InputSpec>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        let v = run(py, || {
            let inputs = inputs.into_iter().map(excitation).collect::<crate::error::Result<Vec<_>>>()?;
            self.inner.predict_variances(&inputs, &at)
        })?;
        Ok(v.into_pyarray(py))
    }

    /// The full posterior covariance of channel `i`'s outputs at `at`.
    fn output_covariance<'py>(&self, py: Python<'py>, i: usize, at: PyReadonlyArray1<'py, f64>, input: InputSpec) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let at = vec1(&at);
        let n = at.len();
        let v = run(py, || {
            let c = self.inner.covariance(i, &Query::Output(&excitation(input)?, &at))?;
            Array2::from_shape_vec((n, n), c).map_err(|e| Error::Numerical(e.to_string()))
        })?;
        Ok(v.into_pyarray(py))
    }

    /// Posterior covariance of (Re, Im) of channel `i`'s G(j omega): shape (len(omega), 2, 2).
    fn frequency_covariance<'py>(&self, py: Python<'py>, i: usize, omega: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let omega = vec1(&omega);
        let n = omega.len();
        let v = run(py, || {
            let c = self.inner.variances(i, &Query::Frequency(&omega))?;
            Array3::from_shape_vec((n, 2, 2), c).map_err(|e| Error::Numerical(e.to_string()))
        })?;
        Ok(v.into_pyarray(py))
    }

    /// lam_i A_i' Sigma^-1 1: channel `i`'s knot weights for a record of ones (the baseline's effect).
    fn offset_weights<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(run(py, || self.inner.offset_weights(i))?.into_pyarray(py))
    }
}
