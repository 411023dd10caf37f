//! Thin wrappers: convert, release the GIL (`py.detach`), call the core, map errors.
//! Results cross as frozen `#[pyclass]` values (types.rs), never as dicts or tuples.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;

use super::convert::{excitation, vec1, InputSpec, Wrap};
use super::errors::{panic_to_pyerr, to_pyerr};
use super::types::{AtBound, CoreModel, Fit, MisoChannel, MisoFit, OrderFit, ResidualSeries};
use crate::error::{Error, Result};
use crate::likelihood::grid::GridSpec;
use crate::kernels::{Family, Kernel, Spec};
use crate::likelihood::{self, profiled, Method, Noise};
use crate::search::miso::{self, MisoOptions};
use crate::kernels::okernel::cross_matrix;
use crate::search::{self, NoiseModel, Options};
use crate::record::{check_finite, Record};
use crate::scalar::{Dual, Real};

/// Run `f` without the GIL; errors become `ctkrs.errors` exceptions and panics
/// `ctkrs.errors.InternalError` (a bug, never a user's data error).
pub(super) fn run<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T> + Send) -> PyResult<T> {
    match py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_pyerr(py, e)),
        Err(payload) => Err(panic_to_pyerr(py, payload)),
    }
}

/// Cross kernel matrix lam * Cov(y1(t1_i), y2(t2_j)) (docs/method.md section 2); t2 = t1, input2 = input1 gives O.
#[pyfunction]
#[pyo3(signature = (t1, input1, t2, input2, order, lam, beta))]
fn cross_kernel<'py>(
    py: Python<'py>,
    t1: PyReadonlyArray1<'py, f64>,
    input1: InputSpec,
    t2: PyReadonlyArray1<'py, f64>,
    input2: InputSpec,
    order: usize,
    lam: f64,
    beta: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (t1, t2) = (vec1(&t1), vec1(&t2));
    let m = run(py, || {
        check_finite("t1", &t1)?;
        check_finite("t2", &t2)?;
        let (e1, e2) = (excitation(input1)?, excitation(input2)?);
        let k = Spec::stable_spline(order).build(&[beta])?;
        let m = cross_matrix(&k, &e1, &t1, &e2, &t2);
        Ok(numpy::ndarray::Array2::from_shape_fn((t1.len(), t2.len()), |(i, j)| lam * m[(i, j)]))
    })?;
    Ok(m.into_pyarray(py))
}

/// Run `f` without the GIL on the validated record of (t, y, input) and its resolved `method`;
/// with `offset`, the record estimates its constant offset (`Record::with_offset`).
fn on_record<T: Send>(
    py: Python<'_>,
    (t, y): (PyReadonlyArray1<'_, f64>, PyReadonlyArray1<'_, f64>),
    input: InputSpec,
    method: &str,
    offset: bool,
    f: impl FnOnce(&Record, Method) -> Result<T> + Send,
) -> PyResult<T> {
    let (t, y) = (vec1(&t), vec1(&y));
    run(py, || {
        let mut rec = Record::new(&t, &y, excitation(input)?)?;
        if offset {
            rec = rec.with_offset(&t);
        }
        let method = Method::parse(method, rec.len(), &rec)?;
        f(&rec, method)
    })
}

/// The likelihood path `method` takes on the record of (t, y, input), by name ("auto": the one
/// [`Method::parse`] chooses for it).
#[pyfunction]
#[pyo3(signature = (t, y, input, method))]
fn resolved_method(py: Python<'_>, t: PyReadonlyArray1<'_, f64>, y: PyReadonlyArray1<'_, f64>, input: InputSpec, method: String) -> PyResult<&'static str> {
    on_record(py, (t, y), input, &method, false, |_, method| Ok(method.name()))
}

/// Negative log marginal likelihood, eq. 7 (not profiled).
#[pyfunction]
#[pyo3(signature = (t, y, input, order, lam, beta, tau, method))]
#[allow(clippy::too_many_arguments)]
fn neg_log_likelihood(
    py: Python<'_>,
    t: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    input: InputSpec,
    order: usize,
    lam: f64,
    beta: f64,
    tau: f64,
    method: String,
) -> PyResult<f64> {
    on_record(py, (t, y), input, &method, false, |rec, method| {
        likelihood::neg_log_likelihood(method, &Spec::stable_spline(order).build(&[beta])?, lam, tau, rec)
    })
}

/// Profiled cost l_p(beta, r) and its gradient in (ln beta, ln r), r = rho / scale(O1) (likelihood::kernel_scale);
/// with `offset`, the constant offset integrated out (docs/method.md section 12).
#[pyfunction]
#[pyo3(signature = (t, y, input, order, beta, r, method, offset=false))]
#[allow(clippy::too_many_arguments)]
fn profiled_cost(
    py: Python<'_>,
    t: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    input: InputSpec,
    order: usize,
    beta: f64,
    r: f64,
    method: String,
    offset: bool,
) -> PyResult<(f64, (f64, f64))> {
    on_record(py, (t, y), input, &method, offset, |rec, method| {
        let k = Spec::stable_spline(order).build(&[Dual::<2>::var(beta, 0, beta)])?;
        let terms = likelihood::terms(method, &k, rec, Noise::Relative(Dual::<2>::var(r, 1, r)), false)?;
        let l = profiled(rec.len(), &terms);
        Ok((l.val(), (l.d[0], l.d[1])))
    })
}

/// The lag grid of method "grid" from its optional parts (rust/likelihood/grid.rs GridSpec): explicit
/// knots, or the defaults with any of h0, uniform, ratio, horizon replaced.
fn lag_grid(h0: Option<f64>, uniform: Option<usize>, ratio: Option<f64>, horizon: Option<f64>, knots: Option<Vec<f64>>) -> GridSpec {
    let d = GridSpec::default();
    GridSpec { h0, uniform: uniform.unwrap_or(d.uniform), ratio: ratio.unwrap_or(d.ratio), horizon, knots, ..d }
}

/// Identify (q, lam, beta, tau) and c (docs/method.md section 3); with `offset`, a constant
/// output offset is estimated in the likelihood (section 12) and `Fit.y` is y less it.
#[pyfunction]
#[pyo3(signature = (t, y, input, orders, method, noise=Wrap(NoiseModel::White), beta_bounds=None, r_bounds=None, max_iter=None,
                    grid_h0=None, grid_uniform=None, grid_ratio=None, grid_horizon=None, grid_knots=None, offset=false,
                    kernel="ss"),
       text_signature = "(t, y, input, orders, method, noise='white', beta_bounds=None, r_bounds=None, max_iter=None, \
                         grid_h0=None, grid_uniform=None, grid_ratio=None, grid_horizon=None, grid_knots=None, \
                         offset=False, kernel='ss')")]
#[allow(clippy::too_many_arguments)]
fn fit(
    py: Python<'_>,
    t: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    input: InputSpec,
    orders: Vec<usize>,
    method: String,
    noise: Wrap<NoiseModel>,
    beta_bounds: Option<(f64, f64)>,
    r_bounds: Option<(f64, f64)>,
    max_iter: Option<usize>,
    grid_h0: Option<f64>,
    grid_uniform: Option<usize>,
    grid_ratio: Option<f64>,
    grid_horizon: Option<f64>,
    grid_knots: Option<Vec<f64>>,
    offset: bool,
    kernel: &str,
) -> PyResult<Fit> {
    let (rec, fit) = on_record(py, (t, y), input, &method, offset, |rec, method| {
        let mut opts = Options::new(orders, method);
        opts.families = families(kernel)?;
        opts.lag_grid = lag_grid(grid_h0, grid_uniform, grid_ratio, grid_horizon, grid_knots);
        opts.noise = noise.0;
        opts.beta_bounds = beta_bounds;
        if let Some(r) = r_bounds {
            opts.r_bounds = r;
        }
        if let Some(m) = max_iter {
            opts.max_iter = m;
        }
        let fit = search::fit(rec, &opts)?;
        Ok((rec.shifted(fit.offset), fit))
    })?;
    Fit::new(py, rec, fit)
}

/// The kernel families of the `kernel` option: "ss", "dc", or "auto" (both, docs/method.md section 13).
fn families(kernel: &str) -> Result<Vec<Family>> {
    match kernel {
        "auto" => Ok(vec![Family::StableSpline, Family::DiagonalCorrelated]),
        other => Family::parse(other).map(|f| vec![f]).map_err(|_| {
            Error::Input(format!("kernel must be \"ss\", \"dc\" or \"auto\", got {other:?}"))
        }),
    }
}

/// Identify several step inputs at once (MISO) on the lag grid (rust/search/miso.rs): per input (beta,
/// scale), a shared order and the noise model `noise` ("white", "ou" or "auto"). `beta_bounds`: one
/// pair for all inputs or one per input.
#[pyfunction]
#[pyo3(signature = (t, y, inputs, orders, beta_bounds=None, r_bounds=None, scale_bounds=None, max_iter=None,
                    grid_h0=None, grid_uniform=None, grid_ratio=None, grid_horizon=None, grid_knots=None, offset=false, start=None,
                    noise=Wrap(NoiseModel::White), free_response=false),
       text_signature = "(t, y, inputs, orders, beta_bounds=None, r_bounds=None, scale_bounds=None, max_iter=None, \
                         grid_h0=None, grid_uniform=None, grid_ratio=None, grid_horizon=None, grid_knots=None, \
                         offset=False, start=None, noise='white', free_response=False)")]
#[allow(clippy::too_many_arguments)]
fn fit_miso(
    py: Python<'_>,
    t: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    inputs: Vec<InputSpec>,
    orders: Vec<usize>,
    beta_bounds: Option<Vec<(f64, f64)>>,
    r_bounds: Option<(f64, f64)>,
    scale_bounds: Option<(f64, f64)>,
    max_iter: Option<usize>,
    grid_h0: Option<f64>,
    grid_uniform: Option<usize>,
    grid_ratio: Option<f64>,
    grid_horizon: Option<f64>,
    grid_knots: Option<Vec<f64>>,
    offset: bool,
    start: Option<f64>,
    noise: Wrap<NoiseModel>,
    free_response: bool,
) -> PyResult<MisoFit> {
    let (t, y) = (vec1(&t), vec1(&y));
    let fit = run(py, || {
        let inputs = inputs.into_iter().map(excitation).collect::<Result<Vec<_>>>()?;
        let mut opts = MisoOptions::new(orders);
        opts.lag_grid = lag_grid(grid_h0, grid_uniform, grid_ratio, grid_horizon, grid_knots);
        opts.beta_bounds = beta_bounds;
        opts.offset = offset;
        opts.start = start;
        opts.noise = noise.0;
        opts.free_response = free_response;
        if let Some(r) = r_bounds {
            opts.r_bounds = r;
        }
        if let Some(s) = scale_bounds {
            opts.scale_bounds = s;
        }
        if let Some(m) = max_iter {
            opts.max_iter = m;
        }
        miso::fit(&t, &y, &inputs, &opts)
    })?;
    MisoFit::new(py, fit)
}

/// Variance of the mean of samples at times `t` (any order) under white noise of variance `tau`
/// plus the OU term of variance `tau_ou` and correlation time `ell` (tau_ou = 0: none): the prior
/// of the estimated offset (noise::offset_prior, docs/method.md section 12), and the error of the
/// "rest" baseline.
#[pyfunction]
fn rest_mean_variance(py: Python<'_>, t: PyReadonlyArray1<'_, f64>, tau: f64, tau_ou: f64, ell: f64) -> PyResult<f64> {
    let mut t = vec1(&t);
    run(py, || {
        check_finite("t", &t)?;
        let ou_ok = tau_ou == 0.0 || (tau_ou > 0.0 && tau_ou.is_finite() && ell > 0.0 && ell.is_finite());
        if !(tau >= 0.0 && tau.is_finite() && ou_ok) {
            return Err(Error::Input(format!(
                "tau >= 0, and tau_ou = 0 or tau_ou > 0 with ell > 0, all finite; got tau = {tau}, tau_ou = {tau_ou}, ell = {ell}"
            )));
        }
        t.sort_by(f64::total_cmp);
        crate::noise::offset_prior(&t, tau, (tau_ou > 0.0).then(|| (tau_ou, 1.0 / ell)))
            .ok_or_else(|| Error::Input("no sample times: the mean of no samples has no variance".into()))
    })
}

/// Standardised innovations of `x` at ascending times `t` under white noise of variance `tau` (at
/// sample i tau / w_i with Student-t `weights`) plus the OU term (`tau_ou`, `ell`; tau_ou = 0:
/// none): L^-1 x with Sigma_n = L L', i.i.d. N(0, 1) when x ~ N(0, Sigma_n) (noise::whiten; the
/// lag grid's residual tests, docs/method.md section 10.4).
#[pyfunction]
#[pyo3(signature = (t, x, tau, tau_ou, ell, weights=None))]
fn noise_innovations<'py>(
    py: Python<'py>,
    t: PyReadonlyArray1<'py, f64>,
    x: PyReadonlyArray1<'py, f64>,
    tau: f64,
    tau_ou: f64,
    ell: f64,
    weights: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (t, x, weights) = (vec1(&t), vec1(&x), weights.as_ref().map(vec1));
    let out = run(py, || {
        crate::record::check_samples(&t, &x)?;
        crate::record::check_sorted("t", &t)?;
        let sd = tau.sqrt();
        let noise = crate::noise::whiten::GridNoise { weights, ou: crate::noise::whiten::Whitening::from_variances(tau, tau_ou, ell)? };
        Ok(match noise.gains(&t)? {
            None => x.iter().map(|v| v / sd).collect::<Vec<f64>>(),
            Some(g) => g.whiten(&x).into_iter().map(|v| v / sd).collect(),
        })
    })?;
    Ok(out.into_pyarray(py))
}

/// Sums of a_i b_j and pair counts per lag bin of sorted times (noise::correlation, docs/method.md
/// section 9), for the residual tests.
#[pyfunction]
fn binned_correlation<'py>(
    py: Python<'py>,
    t: PyReadonlyArray1<'py, f64>,
    a: PyReadonlyArray1<'py, f64>,
    b: PyReadonlyArray1<'py, f64>,
    spacing: f64,
    lags: Vec<i64>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let (t, a, b) = (vec1(&t), vec1(&a), vec1(&b));
    let (sums, counts) = run(py, || crate::noise::correlation::binned_correlation(&t, &a, &b, spacing, &lags))?;
    Ok((sums.into_pyarray(py), counts.into_pyarray(py)))
}

/// The screen of noise="auto" (docs/method.md 14.4): the squared leave-one-out z beyond which one
/// of `n` Gaussian samples is a glitch at the 1 % Bonferroni level.
#[pyfunction]
fn outlier_threshold(n: usize) -> f64 {
    crate::noise::student::screen_threshold(n)
}

/// The cost of noise model `noise` ("white", "ou", "student", "ou+student") on `n` samples with its
/// penalty, ln n per hyperparameter beyond white noise: what noise="auto" compares (method.md 14.4).
#[pyfunction]
fn penalised_cost(py: Python<'_>, noise: &str, n: usize, cost: f64) -> PyResult<f64> {
    run(py, || Ok(crate::search::NoiseModel::parse(noise)?.penalised(n, cost)))
}

/// gam_h of eq. 10 for order q (docs/method.md section 1).
#[pyfunction]
fn kernel_weights(py: Python<'_>, order: usize) -> PyResult<Vec<f64>> {
    run(py, || {
        let k = Spec::stable_spline(order).build(&[1.0])?;
        Ok((0..k.rank()).map(|h| k.c(h)).collect())
    })
}

/// Raise the Python exception mapped to a core error variant (for the mapping test).
#[pyfunction]
fn _raise_error(py: Python<'_>, variant: &str) -> PyResult<()> {
    use crate::error::Error;
    let e = match variant {
        "Input" => Error::Input("input".into()),
        "NotPositiveDefinite" => Error::NotPositiveDefinite { pivot: 3, value: -1.0 },
        "Numerical" => Error::Numerical("numerical".into()),
        "Convergence" => Error::Convergence("convergence".into()),
        "TooLarge" => Error::TooLarge("too large".into()),
        "panic" => return run(py, || -> Result<()> { panic!("deliberate test panic") }),
        other => Error::Input(format!("unknown variant {other:?}")),
    };
    Err(to_pyerr(py, e))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(cross_kernel, m)?)?;
    m.add_function(wrap_pyfunction!(neg_log_likelihood, m)?)?;
    m.add_function(wrap_pyfunction!(profiled_cost, m)?)?;
    m.add_function(wrap_pyfunction!(resolved_method, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(fit_miso, m)?)?;
    m.add_function(wrap_pyfunction!(kernel_weights, m)?)?;
    m.add_function(wrap_pyfunction!(outlier_threshold, m)?)?;
    m.add_function(wrap_pyfunction!(rest_mean_variance, m)?)?;
    m.add_function(wrap_pyfunction!(binned_correlation, m)?)?;
    m.add_function(wrap_pyfunction!(noise_innovations, m)?)?;
    m.add_function(wrap_pyfunction!(penalised_cost, m)?)?;
    m.add_function(wrap_pyfunction!(_raise_error, m)?)?;
    m.add_class::<AtBound>()?;
    m.add_class::<OrderFit>()?;
    m.add_class::<Fit>()?;
    m.add_class::<CoreModel>()?;
    m.add_class::<super::types::NoiseValue>()?;
    m.add_class::<ResidualSeries>()?;
    m.add_class::<super::bands::PosteriorCovariance>()?;
    m.add_class::<super::bands::MisoPosterior>()?;
    m.add_class::<MisoChannel>()?;
    m.add_class::<MisoFit>()?;
    m.add("MISO_MAX_INPUTS", crate::search::miso::MAX_INPUTS)?;
    m.add("L1_MAX_SAMPLES", crate::realisation::l1::L1_MAX_SAMPLES)?;
    m.add("DENSE_MAX_SAMPLES", crate::likelihood::dense::DENSE_MAX_SAMPLES)?;
    m.add("AUTO_DENSE_BELOW", likelihood::AUTO_DENSE_BELOW)?;
    m.add("MAX_ORDER", crate::kernels::MAX_RANK)?;
    m.add("OUTLIER_WEIGHT", crate::noise::student::OUTLIER_WEIGHT)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
