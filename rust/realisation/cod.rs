//! Complete orthogonal decomposition B = U T V' (Golub & Van Loan 5.4.2; paper
//! section 3.4, eq. 23) by column-pivoted Householder QR: faer has no COD.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};

/// Largest dimension that [`complete_orthogonal_decomposition`] accepts:
/// its pivoted QR is unblocked, and a full-rank COD took ~7 s at 2000 but
/// 46 s at 3000.
pub const COD_MAX_DIM: usize = 2000;

/// Complete orthogonal decomposition `B = U T V'` of an `m x n` matrix at
/// numerical rank `rank` (Golub & Van Loan, section 5.4.2; paper section 3.4,
/// eq. 23).
#[derive(Debug, Clone)]
pub struct Cod {
    /// Numerical rank `r`: the number of leading diagonal entries of the
    /// column-pivoted QR factor `R` with `|R_kk| > threshold`.
    pub rank: usize,
    /// `m x r`, orthonormal columns (a basis of the numerical range of `B`).
    pub u: Mat<f64>,
    /// `r x r`, lower triangular and nonsingular.
    pub t: Mat<f64>,
    /// `n x r`, orthonormal columns (a basis of the numerical row space of `B`).
    pub v: Mat<f64>,
    /// The rank threshold `delta` that was used.
    pub threshold: f64,
    /// Frobenius norm of the discarded trailing block `R_22` of the pivoted
    /// QR: `||B - U T V'||_F` up to rounding.
    pub truncation: f64,
}

/// Default rank threshold `delta = max(m, n) * eps * ||B||_inf`.
///
/// Why not the paper's `eps(||B||_inf)` (MATLAB `cod(B, eps(norm(B, inf)))`):
/// that is one ulp of `||B||`, below the rounding noise already present in
/// `B`. Forming `B = O O + tau O` in floating point perturbs it by up to about
/// `n * eps * ||O||^2`, and Householder QR adds a backward error of the same
/// order, so pivots `|R_kk|` below `n * eps * ||B||` cannot be told apart from
/// zero. Keeping them would put pure rounding noise into the constraints
/// `T V' c = U' b` (noise divided by a tiny pivot), which pins `c` in
/// directions that do not change `O c` and destroys the sparsity the least-L1
/// solution is for. This is also the usual SVD rank rule (numpy
/// `matrix_rank`, LAPACK `gelsd` advice), with `||B||_inf >= ||B||_2` for the
/// symmetric `B` of eq. 22 making it slightly conservative.
///
/// The choice matters: on the TC kernel with `n = 1000`, `tau = 1e-2` this
/// default gives rank 32 and a `c` with 32 nonzeros whose fitted output
/// differs from that of `c*` by 2.8e-5 (relative); the paper's threshold
/// (see [`least_l1_coefficients_with_rtol`]) gives rank 224, 224 nonzeros,
/// 3e-8.
pub fn default_rank_threshold(b: MatRef<'_, f64>) -> f64 {
    (b.nrows().max(b.ncols()) as f64) * f64::EPSILON * norm_inf(b)
}

/// `||B||_inf`, the largest absolute row sum.
pub(crate) fn norm_inf(b: MatRef<'_, f64>) -> f64 {
    let mut rows = vec![0.0f64; b.nrows()];
    for j in 0..b.ncols() {
        for (i, r) in rows.iter_mut().enumerate() {
            *r += b[(i, j)].abs();
        }
    }
    rows.into_iter().fold(0.0, f64::max)
}

/// Complete orthogonal decomposition of `b` (`m x n`) at the default rank
/// threshold [`default_rank_threshold`]; see [`Cod`]. Used by
/// [`least_l1_coefficients`] for eq. 23 of the paper (section 3.4).
pub fn complete_orthogonal_decomposition(b: MatRef<'_, f64>) -> Result<Cod> {
    check_cod_input(b)?;
    let delta = default_rank_threshold(b);
    cod_unchecked(b, delta)
}

/// As [`complete_orthogonal_decomposition`] with an explicit rank threshold
/// `delta >= 0`: the rank is the number of leading pivots `|R_kk| > delta`.
pub fn complete_orthogonal_decomposition_with_threshold(
    b: MatRef<'_, f64>,
    delta: f64,
) -> Result<Cod> {
    check_cod_input(b)?;
    if !(delta.is_finite() && delta >= 0.0) {
        return Err(Error::Input(format!(
            "COD rank threshold must be finite and >= 0, got {delta}"
        )));
    }
    cod_unchecked(b, delta)
}

fn check_cod_input(b: MatRef<'_, f64>) -> Result<()> {
    let (m, n) = (b.nrows(), b.ncols());
    if m.max(n) > COD_MAX_DIM {
        return Err(Error::TooLarge(format!(
            "complete orthogonal decomposition of a {m} x {n} matrix: the dense \
             algorithm is limited to dimensions <= {COD_MAX_DIM}"
        )));
    }
    if let Some((i, j)) = first_non_finite(b) {
        return Err(Error::Input(format!(
            "matrix for the COD has a non-finite entry at ({i}, {j}); remove NaN/inf values"
        )));
    }
    Ok(())
}

pub(crate) fn first_non_finite(a: MatRef<'_, f64>) -> Option<(usize, usize)> {
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            if !a[(i, j)].is_finite() {
                return Some((i, j));
            }
        }
    }
    None
}

/// Householder QR with column pivoting, `B P' = Q R`, stopped at the
/// numerical rank (Businger-Golub pivoting with LAPACK `dlaqp2` norm
/// downdating).
///
/// Why not faer's `col_piv_qr`: it downdates the column norms without
/// LAPACK's per-column cancellation guard and only recomputes them when the
/// largest norm has dropped by `sqrt(eps)`, so on graded matrices like
/// `B = O (O + tau I)` stale norms pick already-eliminated columns (for the
/// TC kernel with every sampling time repeated, its 8th pivot was 6e-21 and
/// the 9th 5e-5, so the rank read off `R` was 7 instead of ~48), and its
/// `|R_kk|` do not reveal the rank.
struct PivotedQr {
    m: usize,
    /// Column-major `m x n`: `R` on and above the diagonal of the first
    /// `rank` rows, Householder vectors below it.
    a: Vec<f64>,
    tau: Vec<f64>,
    /// `perm[j]` = original column in position `j`.
    perm: Vec<usize>,
    rank: usize,
    /// Frobenius norm of the unfactored trailing block `R_22`.
    truncation: f64,
}

pub(crate) fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

fn pivoted_qr(b: MatRef<'_, f64>, delta: f64) -> PivotedQr {
    let (m, n) = (b.nrows(), b.ncols());
    let kmax = m.min(n);
    let mut a = vec![0.0; m * n];
    for j in 0..n {
        for i in 0..m {
            a[j * m + i] = b[(i, j)];
        }
    }
    let mut perm: Vec<usize> = (0..n).collect();
    let mut vn1: Vec<f64> = (0..n).map(|j| norm2(&a[j * m..(j + 1) * m])).collect();
    let mut vn2 = vn1.clone();
    let mut tau = Vec::with_capacity(kmax);
    let tol3z = f64::EPSILON.sqrt();
    let mut rank = 0;
    for k in 0..kmax {
        let mut pvt = k;
        for j in k + 1..n {
            if vn1[j] > vn1[pvt] {
                pvt = j;
            }
        }
        // The pivot |R_kk| equals the largest remaining column norm; once it
        // is at the threshold the rest is rounding noise: stop here.
        if vn1[pvt] <= delta || vn1[pvt].is_nan() {
            break;
        }
        if pvt != k {
            for i in 0..m {
                a.swap(pvt * m + i, k * m + i);
            }
            perm.swap(pvt, k);
            vn1[pvt] = vn1[k];
            vn2[pvt] = vn2[k];
        }
        // Householder reflector H = I - t v v' with v = [1; x / (alpha - beta)].
        let (head, tail) = a.split_at_mut((k + 1) * m);
        let colk = &mut head[k * m..];
        let alpha = colk[k];
        let xnorm = norm2(&colk[k + 1..m]);
        let t = if xnorm == 0.0 {
            0.0
        } else {
            let beta = -alpha.signum() * alpha.hypot(xnorm);
            let s = 1.0 / (alpha - beta);
            for x in colk[k + 1..m].iter_mut() {
                *x *= s;
            }
            colk[k] = beta;
            (beta - alpha) / beta
        };
        tau.push(t);
        rank = k + 1;
        let v = &colk[k + 1..m];
        for (jj, colj) in tail.chunks_exact_mut(m).enumerate() {
            let j = k + 1 + jj;
            if t != 0.0 {
                let s = t * (colj[k] + dot(v, &colj[k + 1..m]));
                colj[k] -= s;
                for (x, vi) in colj[k + 1..m].iter_mut().zip(v) {
                    *x -= s * vi;
                }
            }
            // dlaqp2: downdate, recomputing when cancellation would leave
            // fewer than half the digits.
            if vn1[j] != 0.0 {
                let r = colj[k].abs() / vn1[j];
                let temp = (1.0 - r * r).max(0.0);
                let q = vn1[j] / vn2[j];
                if temp * q * q <= tol3z {
                    vn1[j] = norm2(&colj[k + 1..m]);
                    vn2[j] = vn1[j];
                } else {
                    vn1[j] *= temp.sqrt();
                }
            }
        }
    }
    let mut t2 = 0.0;
    for j in rank..n {
        let s = norm2(&a[j * m + rank..(j + 1) * m]);
        t2 += s * s;
    }
    PivotedQr {
        m,
        a,
        tau,
        perm,
        rank,
        truncation: t2.sqrt(),
    }
}

/// First `rank` columns of `Q = H_0 ... H_{r-1}` (backward accumulation).
fn pivoted_qr_q1(f: &PivotedQr) -> Mat<f64> {
    let (m, r) = (f.m, f.rank);
    let mut q = vec![0.0; m * r];
    for k in 0..r {
        q[k * m + k] = 1.0;
    }
    for k in (0..r).rev() {
        let t = f.tau[k];
        if t == 0.0 {
            continue;
        }
        let v = &f.a[k * m + k + 1..(k + 1) * m];
        for j in k..r {
            let colj = &mut q[j * m..(j + 1) * m];
            let s = t * (colj[k] + dot(v, &colj[k + 1..m]));
            colj[k] -= s;
            for (x, vi) in colj[k + 1..m].iter_mut().zip(v) {
                *x -= s * vi;
            }
        }
    }
    Mat::from_fn(m, r, |i, j| q[j * m + i])
}

/// Two-sided orthogonal reduction: pivoted QR `B P' = Q R` for the rank and
/// the left factor, then a QR of the kept rows `(R_1 P)' = Z S`, so that
/// `B ~= Q_1 R_1 P = Q_1 S' Z'`: `U = Q_1`, `T = S'`, `V = Z`.
/// faer has no COD, hence this construction.
pub(crate) fn cod_unchecked(b: MatRef<'_, f64>, delta: f64) -> Result<Cod> {
    let (m, n) = (b.nrows(), b.ncols());
    let f = pivoted_qr(b, delta);
    let rank = f.rank;
    if rank == 0 {
        return Ok(Cod {
            rank: 0,
            u: Mat::zeros(m, 0),
            t: Mat::zeros(0, 0),
            v: Mat::zeros(n, 0),
            threshold: delta,
            truncation: f.truncation,
        });
    }
    let u = pivoted_qr_q1(&f);
    // Column j of R_1 belongs to original column perm[j], so W = (R_1 P)'
    // has row perm[j] equal to column j of R_1 (upper trapezoidal).
    let mut w = Mat::<f64>::zeros(n, rank);
    for (j, &pj) in f.perm.iter().enumerate() {
        for i in 0..rank.min(j + 1) {
            w[(pj, i)] = f.a[j * m + i];
        }
    }
    let qr2 = w.qr();
    let t = qr2.thin_R().transpose().to_owned(); // r x r lower triangular
    let v = qr2.compute_thin_Q(); // n x r
    if first_non_finite(t.as_ref()).is_some() || first_non_finite(v.as_ref()).is_some() {
        return Err(Error::Numerical(
            "complete orthogonal decomposition produced non-finite factors".into(),
        ));
    }
    Ok(Cod {
        rank,
        u,
        t,
        v,
        threshold: delta,
        truncation: f.truncation,
    })
}

pub(crate) fn norm2(x: &[f64]) -> f64 {
    // Scaled to avoid overflow for large entries.
    let scale = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return scale;
    }
    scale
        * x.iter()
            .map(|v| (v / scale) * (v / scale))
            .sum::<f64>()
            .sqrt()
}
