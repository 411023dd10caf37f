//! The values that cross the boundary: frozen pyclasses built once from core results.

use numpy::{Complex64, IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;

use super::api::run;
use super::convert::{excitation, vec1, InputSpec, Wrap};
use crate::posterior::identified::{Data, Identified, NoiseTerms, OuTerm};
use crate::kernels::{Family, Spec};
use crate::likelihood::Method;
use crate::search::{self, GridFit, NoiseModel};
use crate::record::Record;

/// Which search bounds the optimum of one order touches.
#[pyclass(frozen, skip_from_py_object, module = "ctkrs._core")]
#[derive(Clone)]
pub struct AtBound {
    #[pyo3(get)]
    beta_lower: bool,
    #[pyo3(get)]
    beta_upper: bool,
    #[pyo3(get)]
    r_lower: bool,
    #[pyo3(get)]
    r_upper: bool,
    #[pyo3(get)]
    r_ou_lower: bool,
    #[pyo3(get)]
    r_ou_upper: bool,
    #[pyo3(get)]
    ell_lower: bool,
    #[pyo3(get)]
    ell_upper: bool,
    /// gamma / beta of the DC kernel on search::RATIO_BOUNDS (false for the stable spline).
    #[pyo3(get)]
    ratio_lower: bool,
    #[pyo3(get)]
    ratio_upper: bool,
}

#[pymethods]
impl AtBound {
    fn __repr__(&self) -> String {
        format!(
            "AtBound(beta_lower={}, beta_upper={}, r_lower={}, r_upper={}, r_ou_lower={}, r_ou_upper={}, \
             ell_lower={}, ell_upper={}, ratio_lower={}, ratio_upper={})",
            py_bool(self.beta_lower),
            py_bool(self.beta_upper),
            py_bool(self.r_lower),
            py_bool(self.r_upper),
            py_bool(self.r_ou_lower),
            py_bool(self.r_ou_upper),
            py_bool(self.ell_lower),
            py_bool(self.ell_upper),
            py_bool(self.ratio_lower),
            py_bool(self.ratio_upper)
        )
    }
}

fn py_bool(b: bool) -> &'static str {
    if b {
        "True"
    } else {
        "False"
    }
}

/// The optimum for one kernel order.
#[pyclass(frozen, skip_from_py_object, module = "ctkrs._core")]
#[derive(Clone)]
pub struct OrderFit {
    /// "ss" (stable spline) or "dc".
    #[pyo3(get)]
    kernel: &'static str,
    #[pyo3(get)]
    order: usize,
    #[pyo3(get)]
    beta: f64,
    /// gamma / beta of the DC kernel (0 for the stable spline).
    #[pyo3(get)]
    ratio: f64,
    #[pyo3(get)]
    r: f64,
    #[pyo3(get)]
    noise: &'static str,
    #[pyo3(get)]
    r_ou: f64,
    #[pyo3(get)]
    ell: f64,
    #[pyo3(get)]
    neg_log_likelihood: f64,
    #[pyo3(get)]
    converged: bool,
    #[pyo3(get)]
    iterations: usize,
    #[pyo3(get)]
    evaluations: usize,
    #[pyo3(get)]
    grad_norm: f64,
    #[pyo3(get)]
    at_bound: AtBound,
}

impl From<&search::OrderFit> for OrderFit {
    fn from(o: &search::OrderFit) -> Self {
        let b = &o.at_bound;
        Self {
            kernel: o.family.name(),
            order: o.q,
            beta: o.beta,
            ratio: o.ratio,
            r: o.r,
            noise: o.noise.name(),
            r_ou: o.r_ou,
            ell: o.ell,
            neg_log_likelihood: o.cost,
            converged: o.converged,
            iterations: o.iterations,
            evaluations: o.evaluations,
            grad_norm: o.grad_norm,
            at_bound: AtBound {
                beta_lower: b.beta_lower,
                beta_upper: b.beta_upper,
                r_lower: b.r_lower,
                r_upper: b.r_upper,
                r_ou_lower: b.r_ou_lower,
                r_ou_upper: b.r_ou_upper,
                ell_lower: b.ell_lower,
                ell_upper: b.ell_upper,
                ratio_lower: b.ratio_lower,
                ratio_upper: b.ratio_upper,
            },
        }
    }
}

#[pymethods]
impl OrderFit {
    fn __repr__(&self) -> String {
        format!(
            "OrderFit(order={}, beta={:e}, r={:e}, neg_log_likelihood={}, converged={})",
            self.order,
            self.beta,
            self.r,
            self.neg_log_likelihood,
            py_bool(self.converged)
        )
    }
}

/// The identified hyperparameters, the samples used and the model they define.
#[pyclass(frozen, module = "ctkrs._core")]
pub struct Fit {
    /// "ss" (stable spline) or "dc".
    #[pyo3(get)]
    kernel: &'static str,
    #[pyo3(get)]
    order: usize,
    #[pyo3(get)]
    lam: f64,
    #[pyo3(get)]
    beta: f64,
    /// gamma / beta of the DC kernel (0 for the stable spline).
    #[pyo3(get)]
    ratio: f64,
    #[pyo3(get)]
    tau: f64,
    #[pyo3(get)]
    rho: f64,
    #[pyo3(get)]
    neg_log_likelihood: f64,
    #[pyo3(get)]
    beta_bounds: (f64, f64),
    #[pyo3(get)]
    r_bounds: (f64, f64),
    #[pyo3(get)]
    method: &'static str,
    #[pyo3(get)]
    noise: &'static str,
    #[pyo3(get)]
    tau_ou: f64,
    #[pyo3(get)]
    ell: f64,
    #[pyo3(get)]
    neg_log_likelihood_white: f64,
    /// Degrees of freedom of Student-t noise (0 for Gaussian noise).
    #[pyo3(get)]
    nu: f64,
    /// The estimated offset's posterior mean and std (units of y), 0 when not estimated.
    #[pyo3(get)]
    offset: f64,
    #[pyo3(get)]
    offset_std: f64,
    #[pyo3(get)]
    per_order: Vec<OrderFit>,
    #[pyo3(get)]
    best: OrderFit,
    knots: Option<Vec<f64>>,
    model: Py<CoreModel>,
}

impl Fit {
    pub fn new(py: Python<'_>, rec: Record, fit: search::Fit) -> PyResult<Self> {
        let best = OrderFit::from(fit.best());
        let per_order = fit.per_order.iter().map(OrderFit::from).collect();
        let kernel = fit.kernel().map_err(|e| super::errors::to_pyerr(py, e))?;
        let (t, input) = fit.model_support(&rec).map_err(|e| super::errors::to_pyerr(py, e))?;
        let knots = fit.grid.as_ref().map(|g| g.grid.knots().to_vec());
        let err = |e| super::errors::to_pyerr(py, e);
        let ou = fit.noise.has_ou().then_some(OuTerm { var: fit.tau_ou, ell: fit.ell });
        // The record the fit was found on (offset removed, with the Student-t weights): the
        // model's, and what Fit.t, Fit.y show.
        let data = Data {
            record: rec.with_weights(fit.weights.clone()).map_err(err)?,
            method: fit.method,
            noise: NoiseTerms::new(fit.tau, ou).map_err(err)?,
        };
        let model = Identified { kernel, lam: fit.lam, t, input, c: fit.c, grid: fit.grid, data: None }
            .with_data(data)
            .map_err(err)?;
        Ok(Self {
            kernel: fit.family.name(),
            order: fit.q,
            lam: fit.lam,
            beta: fit.beta,
            ratio: fit.ratio,
            tau: fit.tau,
            rho: fit.rho,
            neg_log_likelihood: fit.neg_log_likelihood,
            beta_bounds: fit.beta_bounds,
            r_bounds: fit.r_bounds,
            method: fit.method.name(),
            noise: fit.noise.name(),
            tau_ou: fit.tau_ou,
            ell: fit.ell,
            neg_log_likelihood_white: fit.cost_white,
            nu: fit.nu,
            offset: fit.offset,
            offset_std: fit.offset_std,
            per_order,
            best,
            knots,
            model: Py::new(py, CoreModel::from(model))?,
        })
    }

    /// The record the fit was found on: the model's own (Fit::new always gives it one).
    fn record(&self) -> &Record {
        &self.model.get().inner.data.as_ref().expect("a fit's model carries its record").record
    }
}

#[pymethods]
impl Fit {
    /// Sample times used (sorted, after the input starts).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.record().t.clone().into_pyarray(py)
    }

    /// Outputs at `t` (baseline removed).
    #[getter]
    fn y<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.record().y.clone().into_pyarray(py)
    }

    /// c* = Sigma^-1 y (eq. 5), one per sample; on the lag-grid path one per knot k_1..k_p
    /// (g_hat(t) = lam sum_j c_j K1(t, k_j)).
    #[getter]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.model.get().inner.c.clone().into_pyarray(py)
    }

    /// The lag grid k_0 = 0 < ... < k_p of method "grid" (None on the other paths).
    #[getter]
    fn knots<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.knots.clone().map(|k| k.into_pyarray(py))
    }

    /// The Student-t model's weights w_i of the white noise (tau / w_i per sample, in the order
    /// of `t`); None for Gaussian noise.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.record().weights.clone().map(|w| w.into_pyarray(py))
    }

    /// The identified model.
    #[getter]
    fn model(&self, py: Python<'_>) -> Py<CoreModel> {
        self.model.clone_ref(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "Fit(order={}, lam={:e}, beta={:e}, tau={:e}, method={:?}, n={})",
            self.order,
            self.lam,
            self.beta,
            self.tau,
            self.method,
            self.record().t.len()
        )
    }
}

/// An identified model (rust/posterior/identified.rs): kernel, lam, support, c and, for a fit, the record
/// and its noise. Built once; every response, band, residual and coefficient is a method.
#[pyclass(frozen, module = "ctkrs._core")]
pub struct CoreModel {
    inner: Identified,
}

/// Sigma's noise as a value (rust/posterior/identified.rs): white tau, or white plus the OU term of
/// variance tau_ou and correlation time ell.
#[pyclass(frozen, name = "NoiseTerms", module = "ctkrs._core")]
pub struct NoiseValue(pub NoiseTerms);

#[pymethods]
impl NoiseValue {
    #[new]
    #[pyo3(signature = (tau, tau_ou=None, ell=None))]
    fn py_new(py: Python<'_>, tau: f64, tau_ou: Option<f64>, ell: Option<f64>) -> PyResult<Self> {
        run(py, || {
            let ou = match (tau_ou, ell) {
                (Some(var), Some(ell)) => Some(OuTerm { var, ell }),
                (None, None) => None,
                _ => return Err(crate::error::Error::Input("give both tau_ou and ell (the OU term), or neither".into())),
            };
            NoiseTerms::new(tau, ou).map(Self)
        })
    }

    /// "white" or "ou".
    #[getter]
    fn kind(&self) -> &'static str {
        if self.0.ou.is_some() { "ou" } else { "white" }
    }

    #[getter]
    fn tau(&self) -> f64 {
        self.0.tau
    }

    /// The OU term's variance (0 for white noise).
    #[getter]
    fn tau_ou(&self) -> f64 {
        self.0.ou.map_or(0.0, |o| o.var)
    }

    /// The OU term's correlation time (0 for white noise).
    #[getter]
    fn ell(&self) -> f64 {
        self.0.ou.map_or(0.0, |o| o.ell)
    }

    fn __repr__(&self) -> String {
        match self.0.ou {
            Some(o) => format!("NoiseTerms(tau={:e}, tau_ou={:e}, ell={:e})", self.0.tau, o.var, o.ell),
            None => format!("NoiseTerms(tau={:e})", self.0.tau),
        }
    }
}

impl From<Identified> for CoreModel {
    fn from(inner: Identified) -> Self {
        Self { inner }
    }
}

#[pymethods]
impl CoreModel {
    /// The model of support (t, input) and coefficients c, of kernel `kernel` ("ss" of `order`
    /// or "dc") with hyperparameters theta ([beta] for "ss", [beta, gamma / beta] for "dc").
    #[new]
    #[pyo3(signature = (t, c, input, kernel, order, lam, theta))]
    #[allow(clippy::too_many_arguments)]
    fn py_new(
        py: Python<'_>,
        t: PyReadonlyArray1<'_, f64>,
        c: PyReadonlyArray1<'_, f64>,
        input: InputSpec,
        kernel: Wrap<Family>,
        order: usize,
        lam: f64,
        theta: Vec<f64>,
    ) -> PyResult<Self> {
        let (t, c) = (vec1(&t), vec1(&c));
        run(py, || Identified::new(Spec::new(kernel.0, order)?.build(&theta)?, lam, t, excitation(input)?, c).map(Self::from))
    }

    /// The model of a lag-grid fit from its knots k_0 = 0 < ... < k_p and the c of k_1..k_p.
    #[staticmethod]
    #[pyo3(signature = (knots, c, kernel, order, lam, theta))]
    fn on_grid(
        py: Python<'_>,
        knots: PyReadonlyArray1<'_, f64>,
        c: PyReadonlyArray1<'_, f64>,
        kernel: Wrap<Family>,
        order: usize,
        lam: f64,
        theta: Vec<f64>,
    ) -> PyResult<Self> {
        let (knots, c) = (vec1(&knots), vec1(&c));
        run(py, || Identified::on_grid(Spec::new(kernel.0, order)?.build(&theta)?, lam, knots, c).map(Self::from))
    }

    /// This model with the record it was identified on (t, y after the input start, baseline
    /// removed), the path `method` ("dense", "structured" or "grid") and the noise: what its
    /// bands, residuals and least-L1 coefficients need.
    /// `weights`: the Student-t model's w_i of the white noise (tau / w_i), in the record's order.
    #[pyo3(signature = (t, y, input, method, noise, weights=None))]
    #[allow(clippy::too_many_arguments)]
    fn with_record(
        &self,
        py: Python<'_>,
        t: PyReadonlyArray1<'_, f64>,
        y: PyReadonlyArray1<'_, f64>,
        input: InputSpec,
        method: Wrap<Method>,
        noise: &NoiseValue,
        weights: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Self> {
        let (t, y) = (vec1(&t), vec1(&y));
        let weights = weights.map(|w| vec1(&w));
        let noise = noise.0;
        run(py, || {
            let record = Record::new(&t, &y, excitation(input)?)?.with_weights(weights)?;
            self.inner.clone().with_data(Data { record, method: method.0, noise }).map(Self::from)
        })
    }

    /// The same model with coefficients `c` on the same support and record.
    fn with_coefficients(&self, py: Python<'_>, c: PyReadonlyArray1<'_, f64>) -> PyResult<Self> {
        let c = vec1(&c);
        run(py, || self.inner.with_coefficients(c).map(Self::from))
    }

    /// Sigma1 of the record, factored once (dense, structured or grid path): every band is a
    /// query against it.
    fn posterior(&self, py: Python<'_>) -> PyResult<super::bands::PosteriorCovariance> {
        run(py, || self.inner.covariance()).map(super::bands::PosteriorCovariance::from)
    }

    /// Leave-one-out residuals and innovations of the record (docs/method.md section 9).
    fn residuals(&self, py: Python<'_>) -> PyResult<ResidualSeries> {
        run(py, || self.inner.residuals()).map(ResidualSeries::from)
    }

    /// Least-L1 coefficients (paper section 3.4): min ||c||_1 s.t. O (O + tau I) c = O y.
    /// Returns (c, rank, constraint_residual, status).
    fn least_l1<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyArray1<f64>>, usize, f64, String)> {
        let sol = run(py, || self.inner.least_l1())?;
        Ok((sol.c.into_pyarray(py), sol.rank, sol.constraint_residual, sol.solver_status))
    }

    /// Kernel order q (1 for DC).
    #[getter]
    fn order(&self) -> usize {
        self.inner.kernel.spec().order
    }

    /// "ss" or "dc".
    #[getter]
    fn kernel(&self) -> &'static str {
        self.inner.kernel.spec().family.name()
    }

    /// gamma / beta of the DC kernel (0 for the stable spline).
    #[getter]
    fn ratio(&self) -> f64 {
        self.inner.kernel.theta().get(1).copied().unwrap_or(0.0)
    }

    #[getter]
    fn lam(&self) -> f64 {
        self.inner.lam
    }

    #[getter]
    fn beta(&self) -> f64 {
        self.inner.kernel.theta()[0]
    }

    /// Whether the model carries its record (what bands and residuals need).
    #[getter]
    fn has_record(&self) -> bool {
        self.inner.data.is_some()
    }

    /// Posterior-mean output at times `at` for `input` (docs/method.md section 4).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        at: PyReadonlyArray1<'py, f64>,
        input: InputSpec,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        Ok(run(py, || self.inner.predict(&excitation(input)?, &at))?.into_pyarray(py))
    }

    /// Estimated impulse response g_hat(t).
    fn impulse_response<'py>(&self, py: Python<'py>, at: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        Ok(run(py, || self.inner.view().impulse_response(&at))?.into_pyarray(py))
    }

    /// Response to a unit step at t = 0.
    fn step_response<'py>(&self, py: Python<'py>, at: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let at = vec1(&at);
        Ok(run(py, || self.inner.view().step_response(&at))?.into_pyarray(py))
    }

    /// Exact G(j omega) (eq. 19, no rational approximation).
    fn frequency_response<'py>(
        &self,
        py: Python<'py>,
        omega: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<Complex64>>> {
        let omega = vec1(&omega);
        Ok(run(py, || self.inner.view().frequency_response(&omega))?.into_pyarray(py))
    }

    /// G(0).
    fn dc_gain(&self, py: Python<'_>) -> PyResult<f64> {
        run(py, || self.inner.view().dc_gain())
    }

    /// (coef, rate, lag): g_hat(tau) = sum_h coef_h exp(-rate_h (tau - lag)) from the largest lag on.
    fn tail<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
        let (coef, rate, lag) = run(py, || self.inner.view().tail())?;
        Ok((coef.into_pyarray(py), rate.into_pyarray(py), lag))
    }

    fn __repr__(&self) -> String {
        let m = &self.inner;
        format!("CoreModel(kernel={:?}, order={}, lam={:e}, theta={:?}, n={})", self.kernel(), self.order(), m.lam, m.kernel.theta(), m.t.len())
    }
}

/// A model's residuals on its record, in the order of the sorted samples.
#[pyclass(frozen, module = "ctkrs._core")]
pub struct ResidualSeries {
    loo: Vec<f64>,
    innovations: Vec<f64>,
}

impl From<crate::likelihood::Residuals> for ResidualSeries {
    fn from(r: crate::likelihood::Residuals) -> Self {
        Self { loo: r.loo, innovations: r.innovations }
    }
}

#[pymethods]
impl ResidualSeries {
    /// Leave-one-out residuals e_i = [Sigma^-1 y]_i / [Sigma^-1]_ii.
    #[getter]
    fn loo<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.loo.clone().into_pyarray(py)
    }

    /// L^-1 y with Sigma = lam L L': divided by sqrt(lam), i.i.d. N(0, 1) under the model.
    #[getter]
    fn innovations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.innovations.clone().into_pyarray(py)
    }
}

/// One input's channel of a MISO fit (rust/search/miso.rs): its kernel, prior scale, lag grid, the
/// search per order as seen by this channel, and its model (the paper's model of a unit step
/// at 0 "sampled" at the knots, as a one-input grid fit's).
#[pyclass(frozen, module = "ctkrs._core")]
pub struct MisoChannel {
    #[pyo3(get)]
    beta: f64,
    #[pyo3(get)]
    lam: f64,
    #[pyo3(get)]
    scale: f64,
    #[pyo3(get)]
    beta_bounds: (f64, f64),
    #[pyo3(get)]
    scale_lower: bool,
    #[pyo3(get)]
    scale_upper: bool,
    #[pyo3(get)]
    per_order: Vec<OrderFit>,
    #[pyo3(get)]
    best: OrderFit,
    knots: Vec<f64>,
    c: Vec<f64>,
    model: Py<CoreModel>,
}

#[pymethods]
impl MisoChannel {
    /// The lag grid k_0 = 0 < ... < k_p of this input.
    #[getter]
    fn knots<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.knots.clone().into_pyarray(py)
    }

    /// c of the knots k_1..k_p: g_hat(t) = lam sum_j c_j K1(t, k_j).
    #[getter]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.c.clone().into_pyarray(py)
    }

    #[getter]
    fn model(&self, py: Python<'_>) -> Py<CoreModel> {
        self.model.clone_ref(py)
    }

    fn __repr__(&self) -> String {
        format!("MisoChannel(beta={:e}, lam={:e}, scale={:e}, p={})", self.beta, self.lam, self.scale, self.c.len())
    }
}

/// A MISO fit: the shared order and noise, the profiled scale, one channel per input.
#[pyclass(frozen, module = "ctkrs._core")]
pub struct MisoFit {
    #[pyo3(get)]
    order: usize,
    #[pyo3(get)]
    lam: f64,
    #[pyo3(get)]
    tau: f64,
    /// "white" or "ou" (the model chosen), with the OU term's variance and correlation time (0 without).
    #[pyo3(get)]
    noise: &'static str,
    #[pyo3(get)]
    tau_ou: f64,
    #[pyo3(get)]
    ell: f64,
    #[pyo3(get)]
    rho: f64,
    #[pyo3(get)]
    r: f64,
    #[pyo3(get)]
    neg_log_likelihood: f64,
    #[pyo3(get)]
    r_bounds: (f64, f64),
    #[pyo3(get)]
    scale_bounds: (f64, f64),
    /// The estimated offset's posterior mean and std (units of y), 0 when not estimated.
    #[pyo3(get)]
    offset: f64,
    #[pyo3(get)]
    offset_std: f64,
    channels: Vec<Py<MisoChannel>>,
    /// The search's own fit: its samples and the joint posterior.
    core: crate::search::miso::MisoFit,
}

impl MisoFit {
    pub fn new(py: Python<'_>, fit: crate::search::miso::MisoFit) -> PyResult<Self> {
        let err = |e| super::errors::to_pyerr(py, e);
        let best = fit.best().clone();
        // The search of each order as channel i sees it: its beta, the shared r and cost.
        let order_fit = |o: &crate::search::miso::MisoOrderFit, i: usize| {
            // The OU term as the one-input fits report it: r_ou = rho_ou / (kernel scale) = kappa r.
            let none = crate::search::miso::Ends::default();
            let (noise, r_ou, ell, ko, eo) = match o.ou {
                Some((w, ko, eo)) => (NoiseModel::Ou, w.kappa * o.r, w.ell, ko, eo),
                None => (NoiseModel::White, 0.0, 0.0, none, none),
            };
            OrderFit {
                kernel: crate::kernels::Family::StableSpline.name(),
                order: o.q,
                beta: o.betas[i],
                ratio: 0.0,
                r: o.r,
                noise: noise.name(),
                r_ou,
                ell,
                neg_log_likelihood: o.cost,
                converged: o.converged,
                iterations: o.iterations,
                evaluations: o.evaluations,
                grad_norm: o.grad_norm,
                at_bound: AtBound {
                    beta_lower: o.beta_at_bound[i].lower,
                    beta_upper: o.beta_at_bound[i].upper,
                    r_lower: o.r_at_bound.lower,
                    r_upper: o.r_at_bound.upper,
                    r_ou_lower: ko.lower,
                    r_ou_upper: ko.upper,
                    ell_lower: eo.lower,
                    ell_upper: eo.upper,
                    ratio_lower: false,
                    ratio_upper: false,
                },
            }
        };
        let mut channels = Vec::with_capacity(fit.channels.len());
        for (i, ch) in fit.channels.iter().enumerate() {
            let kernel = Spec::stable_spline(fit.q).build(&[ch.beta]).map_err(err)?;
            let c = ch.c();
            let knots = ch.grid.knots().to_vec();
            let model = CoreModel::from(Identified {
                kernel,
                lam: ch.lam,
                t: knots[1..].to_vec(),
                input: crate::input::Excitation::step(0.0, 1.0).map_err(err)?,
                c: c.clone(),
                grid: Some(GridFit { grid: ch.grid.clone(), posterior: ch.posterior.clone() }),
                data: None,
            });
            channels.push(Py::new(
                py,
                MisoChannel {
                    beta: ch.beta,
                    lam: ch.lam,
                    scale: ch.scale,
                    beta_bounds: ch.beta_bounds,
                    scale_lower: best.scale_at_bound[i].lower,
                    scale_upper: best.scale_at_bound[i].upper,
                    per_order: fit.per_order.iter().map(|o| order_fit(o, i)).collect(),
                    best: order_fit(&best, i),
                    knots,
                    c,
                    model: Py::new(py, model)?,
                },
            )?);
        }
        Ok(Self {
            order: fit.q,
            lam: fit.lam,
            tau: fit.tau,
            noise: fit.noise.name(),
            tau_ou: fit.ou.map_or(0.0, |w| w.kappa * fit.tau),
            ell: fit.ou.map_or(0.0, |w| w.ell),
            rho: fit.rho,
            r: fit.r,
            neg_log_likelihood: fit.neg_log_likelihood,
            r_bounds: fit.r_bounds,
            scale_bounds: fit.scale_bounds,
            offset: fit.offset,
            offset_std: fit.offset_std,
            channels,
            core: fit,
        })
    }
}

#[pymethods]
impl MisoFit {
    /// Sample times used (sorted, after the earliest input start).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.core.t.clone().into_pyarray(py)
    }

    /// Outputs at `t` (baseline removed).
    #[getter]
    fn y<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.core.y.clone().into_pyarray(py)
    }

    /// One channel per input, in the order of the inputs.
    #[getter]
    fn channels(&self, py: Python<'_>) -> Vec<Py<MisoChannel>> {
        self.channels.iter().map(|c| c.clone_ref(py)).collect()
    }

    /// The joint posterior of all channels at this fit's hyperparameters, noise model and lag grids
    /// (one O(n p^2) pass over the samples, then queries).
    fn posterior(&self, py: Python<'_>) -> PyResult<super::bands::MisoPosterior> {
        run(py, || super::bands::MisoPosterior::of_fit(&self.core))
    }

    fn __repr__(&self) -> String {
        format!(
            "MisoFit(order={}, inputs={}, lam={:e}, tau={:e}, n={})",
            self.order,
            self.channels.len(),
            self.lam,
            self.tau,
            self.core.t.len()
        )
    }
}
