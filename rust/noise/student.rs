//! Heavy-tailed white noise: the Student-t observation model e_i ~ t_nu(0, tau), fitted by
//! iterative reweighting (docs/method.md section 14). Given the hyperparameters, the posterior
//! mode of the noise-free output under the t likelihood is the Gaussian posterior mean with
//! per-sample white-noise variances tau / w_i, w_i = (nu + 1) / (nu + u_i), u_i = r_i^2 / tau and
//! r_i the white part of sample i's residual: the fixed point of these weights is the mode.
//! Everything here is O(n) on the standardised squared residuals u.

/// The degrees of freedom tried, in this order, each reweighting warm-started from the last, and
/// the one of lowest [`cost`] kept. From 2.5 (a finite variance, which the bands of a new
/// measurement need) to 100 (within 1 % of the normal density out to 3 standard deviations).
/// Ascending, because from the Gaussian optimum a large nu keeps the fit that follows a glitch
/// (the weights of its fixed point stay near 1), while a small one lets go of it and the larger
/// ones then start from there (measured on the raw TCLab file: nu = 8 from the Gaussian fit
/// gave l_t = -1629, from nu = 4's fit the glitch stays down-weighted). The EM update of nu
/// instead goes to 2.5 there, where l_t is worse than at 4 (-3155 against -3217 with the OU term).
pub const NU_GRID: [f64; 6] = [2.5, 4.0, 8.0, 16.0, 32.0, 100.0];
/// The degrees of freedom a reweighting walks: NU_GRID (None), or this nu alone.
pub fn walk(nu: Option<f64>) -> Vec<f64> {
    nu.map_or(NU_GRID.to_vec(), |v| vec![v])
}

/// NU_GRID from `nu` up: a long record's walk from its subsample's nu, which is biased low (the
/// subsample keeps every flagged sample, a larger share of outliers than the record holds).
pub fn walk_from(nu: f64) -> Vec<f64> {
    NU_GRID.iter().copied().filter(|&v| v >= nu).collect()
}

/// A sample whose weight falls below this counts for less than a tenth of a sample with a unit
/// standardised residual: it is reported as an outlier (`Fit::weights`, Python `model.outliers`).
pub const OUTLIER_WEIGHT: f64 = 0.1;
/// The heavy-tailed model is tried under noise "auto" only when the Gaussian model's largest
/// standardised residual exceeds the two-sided level at which n independent N(0, 1) samples
/// exceed it with this probability (Bonferroni): on a record the Gaussian model explains, the
/// t model is not fitted at all (its cost would be ~0).
pub const SCREEN_LEVEL: f64 = 0.01;
/// Reweighting stops when no weight moves by more than this (absolute; the mean weight is 1).
pub const WEIGHT_TOL: f64 = 1e-3;
/// ... or when the weighted cost l_p changes by less than this relative to max(|l_p|, n): the
/// relative resolution at which the full-record refinement calls a stalled point converged
/// (search::REFINE_REL_GRAD_STALL). The reweighting converges linearly (measured: each step
/// cuts the change by ~7x at 10^5 samples), so a tighter stop costs a pass per digit.
pub const COST_STALL: f64 = 1e-6;
/// Newton steps of the hyperparameters per reweighting (warm: the fixed point is approached by
/// the weights, and converging the hyperparameters at weights about to change is wasted work).
pub const REWEIGHT_STEPS: usize = 3;
/// At most this many reweightings (each a warm-started search of the hyperparameters).
pub const MAX_REWEIGHT: usize = 30;
/// On a long record the candidates are fitted on a subsample with the flagged samples, then
/// reweighted at most this many times per nu on the full record from there: the lead from the
/// subsample's weights (the fixed point is close: the first pass fits the hyperparameters at them,
/// the second updates the weights of the samples the subsample left out, the next ones check), the
/// others from the lead's fixed point (search::Search::heavy).
pub const FULL_REWEIGHT: usize = 6;

/// ln Gamma(x) for x > 0: Lanczos (g = 7, 9 terms), |relative error| < 2e-15 on x >= 0.5, and
/// the reflection-free recurrence ln Gamma(x) = ln Gamma(x + 1) - ln x below.
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return ln_gamma(x + 1.0) - x.ln();
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// C(nu) = ln Gamma((nu + 1) / 2) - ln Gamma(nu / 2) - ln(pi nu) / 2: the t density's log constant.
fn log_constant(nu: f64) -> f64 {
    ln_gamma(0.5 * (nu + 1.0)) - ln_gamma(0.5 * nu) - 0.5 * (std::f64::consts::PI * nu).ln()
}

/// The log density of the standardised t_nu at z^2 = u, without the -ln(tau) / 2 of the scale.
pub fn log_density(u: f64, nu: f64) -> f64 {
    log_constant(nu) - 0.5 * (nu + 1.0) * (u / nu).ln_1p()
}

/// The weights w_i = c (nu + 1) / (nu + u_i), c = n / sum_i (nu + 1) / (nu + u_i): the E step
/// of the parameter-expanded EM (Liu, Rubin & Wu 1998; for the t model Kent, Tyler & Vardi 1994,
/// where tau = sum w_i r_i^2 / sum w_i replaces / n). The scale of the weights is confounded with
/// tau, and plain EM walks it to its limit, where the mean weight is 1, at a linear rate (measured:
/// mean w 1.25, 1.13, 1.06, ... per pass on a glitched record, the slowest direction of the
/// iteration); c puts it there at once, and the fixed point is the same one.
pub fn weights(u: &[f64], nu: f64) -> Vec<f64> {
    let w: Vec<f64> = u.iter().map(|&ui| (nu + 1.0) / (nu + ui)).collect();
    let c = w.len() as f64 / w.iter().sum::<f64>();
    w.iter().map(|x| x * c).collect()
}

/// erfc(x) for x >= 0 (Numerical Recipes' Chebyshev fit, relative error < 1.2e-7).
fn erfc(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.5 * x);
    let p = -x * x - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07 + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    t * p.exp()
}

/// u* with P(chi^2_1 > u*) = SCREEN_LEVEL / n: a sample whose leave-one-out z^2 exceeds it is one
/// the Gaussian model does not expect (the screen of noise "auto", search::Search::heavy).
pub fn screen_threshold(n: usize) -> f64 {
    let target = SCREEN_LEVEL / n.max(1) as f64;
    // P(|z| > c) = erfc(c / sqrt 2), decreasing in c: bisection on [0, 40].
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if erfc(mid / std::f64::consts::SQRT_2) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi * hi
}

/// The t model's cost in the units of the profiled cost l_p (eq. 7, -2 ln L without n ln 2 pi),
/// from the Gaussian cost `gauss` at the weights w: the Laplace approximation of the t marginal
/// likelihood at the posterior mode with curvature w / tau (method.md section 14, eq. 14.3):
/// l_t = l_p(w) - 2 n C(nu) - n ln 2 pi + (nu + 1) sum ln(1 + u_i / nu) - sum w_i u_i + sum ln w_i,
/// C(nu) the t density's constant. It equals l_p at w = 1 as nu -> inf.
pub fn cost(gauss: f64, u: &[f64], w: &[f64], nu: f64) -> f64 {
    let n = u.len() as f64;
    let s: f64 = u.iter().zip(w).map(|(&ui, &wi)| (nu + 1.0) * (ui / nu).ln_1p() - wi * ui + wi.ln()).sum();
    gauss - 2.0 * n * log_constant(nu) - n * (2.0 * std::f64::consts::PI).ln() + s
}
