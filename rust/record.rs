//! A validated identification record: samples sorted by time, only those
//! after the input starts (earlier ones carry no information about g).

use crate::error::{Error, Result};
use crate::input::Excitation;

/// Fewest informative samples accepted.
pub const MIN_SAMPLES: usize = 3;

#[derive(Clone, Debug)]
pub struct Record {
    /// Sample times, sorted ascending, all after `input.start()`.
    pub t: Vec<f64>,
    /// Outputs (baseline already removed), in the order of `t`.
    pub y: Vec<f64>,
    pub input: Excitation,
    /// Estimate a constant output offset in the likelihood (baseline "auto", docs/method.md
    /// section 12): the sorted times of the samples at rest (at or before the input start), whose
    /// mean the caller has subtracted; None when the baseline is given.
    pub offset: Option<Vec<f64>>,
    /// Per-sample weights w_i > 0 of the white-noise term, in the order of `t`: sample i has
    /// noise variance tau / w_i (the Student-t model's reweighting, docs/method.md section 14).
    /// None: all 1, the paper's tau I.
    pub weights: Option<Vec<f64>>,
}

impl Record {
    /// Validate, sort and drop
    /// samples at or before the input start.
    pub fn new(t: &[f64], y: &[f64], input: Excitation) -> Result<Self> {
        check_samples(t, y)?;
        let start = input.start();
        let mut idx: Vec<usize> = (0..t.len()).filter(|&i| t[i] > start).collect();
        if idx.len() < MIN_SAMPLES {
            return Err(Error::Input(format!(
                "only {} of {} samples lie after the input starts at t = {start}; at least {MIN_SAMPLES} are needed \
                 (check the input time and the time column)",
                idx.len(),
                t.len()
            )));
        }
        // Sorted on (t, y): tied samples end up in one order whatever the caller's.
        idx.sort_by(|&i, &j| t[i].total_cmp(&t[j]).then(y[i].total_cmp(&y[j])));
        Ok(Self { t: idx.iter().map(|&i| t[i]).collect(), y: idx.iter().map(|&i| y[i]).collect(), input, offset: None, weights: None })
    }

    /// The same record with its constant offset estimated in the likelihood (see `offset`): the
    /// samples of `t` at or before the input start are the ones at rest.
    pub fn with_offset(mut self, t: &[f64]) -> Self {
        let start = self.input.start();
        let mut pre: Vec<f64> = t.iter().copied().filter(|&s| s <= start).collect();
        pre.sort_by(f64::total_cmp);
        self.offset = Some(pre);
        self
    }

    /// The same record with the white-noise weights `w` (see `weights`; None: unweighted), checked:
    /// one per sample, each positive and finite.
    pub fn with_weights(mut self, w: Option<Vec<f64>>) -> Result<Self> {
        if let Some(w) = &w {
            if w.len() != self.len() {
                return Err(Error::Input(format!("{} weights for {} samples; give one weight per sample after the input start", w.len(), self.len())));
            }
            if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(Error::Input(format!("weight {i} = {} is not positive and finite", w[i])));
            }
        }
        self.weights = w;
        Ok(self)
    }

    /// 1 / w_i: the multiplier of tau in sample i's white-noise variance.
    #[inline]
    pub fn inv_weight(&self, i: usize) -> f64 {
        self.weights.as_ref().map_or(1.0, |w| 1.0 / w[i])
    }

    /// The record with `delta` taken off every output and no offset to estimate: what the
    /// posterior is computed on once the offset is estimated.
    pub fn shifted(&self, delta: f64) -> Record {
        Record {
            t: self.t.clone(),
            y: self.y.iter().map(|v| v - delta).collect(),
            input: self.input.clone(),
            offset: None,
            weights: self.weights.clone(),
        }
    }

    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// `m` evenly spaced samples (by index, first and last kept).
    pub fn subsample(&self, m: usize) -> Record {
        let n = self.len();
        let m = m.clamp(2, n);
        let idx = (0..m).map(|j| j * (n - 1) / (m - 1));
        self.subset(&idx.collect::<Vec<_>>())
    }

    /// The samples at `idx` (ascending), with their weights.
    pub fn subset(&self, idx: &[usize]) -> Record {
        let (t, y) = idx.iter().map(|&i| (self.t[i], self.y[i])).unzip();
        let weights = self.weights.as_ref().map(|w| idx.iter().map(|&i| w[i]).collect());
        Record { t, y, input: self.input.clone(), offset: self.offset.clone(), weights }
    }

    /// Time from the input start to the last sample.
    pub fn span(&self) -> f64 {
        self.t[self.t.len() - 1] - self.input.start()
    }

    /// Median positive spacing between samples (the sampling period of a uniform record).
    pub fn median_spacing(&self) -> f64 {
        let mut d: Vec<f64> = self.t.windows(2).map(|w| w[1] - w[0]).filter(|&d| d > 0.0).collect();
        if d.is_empty() {
            return self.span();
        }
        let mid = d.len() / 2;
        *d.select_nth_unstable_by(mid, f64::total_cmp).1
    }
}

/// Lengths equal, non-empty, finite.
pub fn check_samples(t: &[f64], y: &[f64]) -> Result<()> {
    if t.len() != y.len() {
        return Err(Error::Input(format!(
            "t has {} samples but y has {}; pass arrays of equal length",
            t.len(),
            y.len()
        )));
    }
    if t.is_empty() {
        return Err(Error::Input("t and y are empty; pass at least 3 samples after the input starts".into()));
    }
    check_finite("t", t)?;
    check_finite("y", y)
}

/// Sorted ascending (ties allowed): the filters and sweeps over sample times need it.
pub fn check_sorted(name: &str, t: &[f64]) -> Result<()> {
    if let Some(i) = t.windows(2).position(|w| w[1] < w[0]) {
        return Err(Error::Input(format!("{name} must be sorted: {name}[{}] = {} < {name}[{i}] = {}", i + 1, t[i + 1], t[i])));
    }
    Ok(())
}

pub fn check_finite(name: &str, x: &[f64]) -> Result<()> {
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(Error::Input(format!(
            "{name}[{i}] = {} is not finite; remove or interpolate NaN/inf samples",
            x[i]
        )));
    }
    Ok(())
}
