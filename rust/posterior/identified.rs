//! One identified model, owned: the kernel and its hyperparameters, the support of g_hat (the
//! sample times and input, or the lag grid), c (eq. 5), and the record it was identified on with
//! its noise model. The responses (section 4), the bands (section 11), the residuals (section 9)
//! and the least-L1 coefficients (section 3.4) all ask it, so no hyperparameter crosses twice.

use crate::posterior::bands::Covariance;
use crate::error::{Error, Result};
use crate::likelihood::grid::{self, LagGrid};
use crate::input::Excitation;
use crate::kernels::AnyKernel;
use crate::realisation::l1::{least_l1_for_model, L1Solution};
use crate::likelihood::{self, Method, Noise, Ou, Residuals};
use crate::search::GridFit;
use crate::record::Record;
use crate::posterior::response::Model;

/// The OU term of Sigma: variance and correlation time (units of y^2 and of t).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OuTerm {
    pub var: f64,
    pub ell: f64,
}

/// Sigma's noise as a value, in the units of y: tau I (paper eq. 2), plus the OU term.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseTerms {
    pub tau: f64,
    pub ou: Option<OuTerm>,
}

impl NoiseTerms {
    pub fn new(tau: f64, ou: Option<OuTerm>) -> Result<Self> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(tau) || ou.is_some_and(|o| !(pos(o.var) && pos(o.ell))) {
            return Err(Error::Input(format!(
                "the noise variances and the correlation time must be positive and finite, got tau = {tau:e}{}",
                ou.map(|o| format!(", tau_ou = {:e}, ell = {:e}", o.var, o.ell)).unwrap_or_default()
            )));
        }
        Ok(Self { tau, ou })
    }

    /// The OU term relative to lam, as the paths take it: (rho_ou, ell).
    fn ou_relative(&self, lam: f64) -> Option<(f64, f64)> {
        self.ou.map(|o| (o.var / lam, o.ell))
    }
}

/// The record a model was identified on (baseline and offset removed), the path its Sigma is
/// factored on, and its noise.
#[derive(Clone, Debug)]
pub struct Data {
    pub record: Record,
    pub method: Method,
    pub noise: NoiseTerms,
}

/// An identified model: every consumer's single source of (kernel, lam, support, c, noise).
#[derive(Clone, Debug)]
pub struct Identified {
    pub kernel: AnyKernel<f64>,
    pub lam: f64,
    /// The support of g_hat: the sample times and the input (eq. 4), or on the lag grid the
    /// knots k_1..k_p and a unit step at 0.
    pub t: Vec<f64>,
    pub input: Excitation,
    pub c: Vec<f64>,
    /// The lag grid and its posterior (method "grid"): predictions interpolate the step response
    /// on it, as the likelihood did.
    pub grid: Option<GridFit>,
    /// None for a model built from its responses' parts alone (a channel of a several-input
    /// model, whose bands come from the joint posterior).
    pub data: Option<Data>,
}

impl Identified {
    /// The model of support (t, input) and coefficients c.
    pub fn new(kernel: AnyKernel<f64>, lam: f64, t: Vec<f64>, input: Excitation, c: Vec<f64>) -> Result<Self> {
        Model::new(kernel.clone(), lam, &t, &input, &c)?;
        Ok(Self { kernel, lam, t, input, c, grid: None, data: None })
    }

    /// The model of a lag-grid fit from its knots k_0 = 0 < ... < k_p and the c of k_1..k_p.
    pub fn on_grid(kernel: AnyKernel<f64>, lam: f64, knots: Vec<f64>, c: Vec<f64>) -> Result<Self> {
        let grid = LagGrid::new(knots)?;
        let mut m = Self::new(kernel, lam, grid.knots()[1..].to_vec(), Excitation::step(0.0, 1.0)?, c)?;
        let posterior = grid::Posterior::from_weights(&m.kernel, &grid, m.c.iter().map(|x| x * lam).collect())?;
        m.grid = Some(GridFit { grid, posterior });
        Ok(m)
    }

    /// This model with the record it was identified on: the support must be the record's (its
    /// sample times and input), or the lag grid for method "grid".
    pub fn with_data(mut self, data: Data) -> Result<Self> {
        let on_grid = data.method == Method::Grid;
        if on_grid != self.grid.is_some() {
            return Err(Error::Input(if on_grid {
                "method \"grid\" needs a lag-grid model (built on its knots); this model is per sample: give \"dense\" \
                 or \"structured\""
                    .into()
            } else {
                format!("a lag-grid model's record takes method \"grid\", got {:?}", data.method)
            }));
        }
        if !on_grid && (data.record.t != self.t || data.record.input != self.input) {
            return Err(Error::Input(format!(
                "the record ({} samples after the input start) is not the model's support ({} sample times and its input)",
                data.record.len(),
                self.t.len()
            )));
        }
        self.data = Some(data);
        Ok(self)
    }

    /// The responses' view.
    pub fn view(&self) -> Model<'_> {
        Model { kernel: self.kernel.clone(), lam: self.lam, t: &self.t, input: &self.input, c: &self.c }
    }

    /// Posterior-mean output at `at` for `input` (on the lag grid, the interpolated step response
    /// the likelihood used).
    pub fn predict(&self, input: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
        match &self.grid {
            Some(g) => g.predict(input, at),
            None => self.view().predict(input, at),
        }
    }

    /// The same model with other coefficients on the same support (the least-L1 solution, or
    /// the estimator's response to an offset).
    pub fn with_coefficients(&self, c: Vec<f64>) -> Result<Self> {
        let mut m = match &self.grid {
            Some(g) => Self::on_grid(self.kernel.clone(), self.lam, g.grid.knots().to_vec(), c)?,
            None => Self::new(self.kernel.clone(), self.lam, self.t.clone(), self.input.clone(), c)?,
        };
        m.data = self.data.clone();
        Ok(m)
    }

    fn data(&self) -> Result<&Data> {
        self.data.as_ref().ok_or_else(|| {
            Error::Numerical(
                "this model carries no record (a channel of a several-input model): its bands and residuals \
                 come from the joint model"
                    .into(),
            )
        })
    }

    /// Sigma1 of the record, factored once on the model's path: every band is a query on it.
    pub fn covariance(&self) -> Result<Covariance> {
        let d = self.data()?;
        let knots = self.grid.as_ref().map(|g| g.grid.knots());
        Covariance::on_record(
            d.method, self.kernel.clone(), self.lam, d.record.clone(), d.noise.tau / self.lam,
            d.noise.ou_relative(self.lam), knots,
        )
    }

    /// Leave-one-out residuals and innovations of the record (section 9), Sigma = lam (O1 +
    /// rho I + rho_ou E). On the lag grid Sigma is never formed: an input error.
    pub fn residuals(&self) -> Result<Residuals> {
        let d = self.data()?;
        if d.method == Method::Grid {
            return Err(Error::Input("the lag grid never forms Sigma: its residuals are the fit's own".into()));
        }
        let ou = d.noise.ou_relative(self.lam).map(|(r, ell)| Ou { var: Noise::Rho(r), ell });
        likelihood::residuals(d.method, &self.kernel, &d.record, Noise::Rho(d.noise.tau / self.lam), ou)
    }

    /// The least-L1 coefficients of paper section 3.4 (dense; per sample, so not on the grid;
    /// white noise: eq. 5 with tau I is the problem whose solutions share the fitted output).
    pub fn least_l1(&self) -> Result<L1Solution> {
        let d = self.data()?;
        if d.record.weights.is_some() {
            return Err(Error::Input(
                "least-L1 coefficients (paper section 3.4) solve O (O + tau I) c = O y, the white-noise model; this \
                 model weights its samples (heavy-tailed noise), with which they would not give its fitted output: \
                 identify with noise='white' for them"
                    .into(),
            ));
        }
        if d.noise.ou.is_some() {
            return Err(Error::Input(
                "least-L1 coefficients (paper section 3.4) solve O (O + tau I) c = O y, the white-noise model; this \
                 model has an OU noise term, with which they would not give its fitted output: identify with \
                 noise='white' for them"
                    .into(),
            ));
        }
        if self.grid.is_some() {
            return Err(Error::Input(
                "least-L1 coefficients (paper section 3.4) are per sample; this model's coefficients are per \
                 lag-grid knot (method 'grid'): identify with method='dense' for them"
                    .into(),
            ));
        }
        least_l1_for_model(&self.kernel, &self.input, &self.t, &d.record.y, self.lam, d.noise.tau)
    }
}
