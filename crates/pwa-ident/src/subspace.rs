//! Subspace identification of one data segment: PO-MOESP with a constant input channel.
//!
//! Given inputs u (T x p, p >= 0) and outputs y (T x q, q >= 1) of one segment, and an order
//! n >= 1, [`identify_segment`] estimates a discrete-time affine state-space model (paper eq. 1)
//!
//! ```text
//! x(t+1) = A x(t) + B u(t) + g,      y(t) = C x(t) + D u(t) + h,      x(0) = 0,
//! ```
//!
//! in three steps (see `docs/subspace.md`):
//!
//! 1. PO-MOESP: an LQ factorization of the block-Hankel matrices `[U_f; 1; U_p; Y_p; Y_f]`
//!    (i block rows each, the constant row once) and an SVD of the block `L32` give the
//!    extended observability matrix, hence A and C (shift invariance).
//! 2. B, D, g and h by linear least squares given A and C, with the state gauge fixed by
//!    x(0) = 0 at the segment start (g and h absorb the initial state). This makes the
//!    result well defined: the affine model has an n-dimensional family of equivalent
//!    (g, h, x0), and this is one representative.
//! 3. Inputs and outputs are scaled per channel internally (by their standard deviation);
//!    the model is reported in the user's units.
//!
//! The singular values of `L32` are returned so that the order can be judged.
//!
//! ```
//! use ndarray::Array2;
//! use pwa_ident::subspace::{SubspaceConfig, identify_segment};
//!
//! // x(t+1) = 0.8 x + u + 0.5, y = 2 x + 1, from x(0) = 3, with a non-constant input.
//! let t_len = 40;
//! let u = Array2::from_shape_fn((t_len, 1), |(t, _)| ((t * 7919) % 13) as f64 / 13.0 - 0.5);
//! let mut y = Array2::zeros((t_len, 1));
//! let mut x = 3.0;
//! for t in 0..t_len {
//!     y[(t, 0)] = 2.0 * x + 1.0;
//!     x = 0.8 * x + u[(t, 0)] + 0.5;
//! }
//! let fit = identify_segment(u.view(), y.view(), 1, &SubspaceConfig::default())?;
//! assert!((fit.a[(0, 0)] - 0.8).abs() < 1e-9);
//! // Basis-invariant: the Markov parameter C B = 2 and the DC output C g / (1 - a) + h = 2 * 2.5 + 1.
//! assert!((fit.c[(0, 0)] * fit.b[(0, 0)] - 2.0).abs() < 1e-9);
//! let dc = fit.c[(0, 0)] * fit.g[0] / (1.0 - fit.a[(0, 0)]) + fit.h[0];
//! assert!((dc - 6.0).abs() < 1e-8);
//! # Ok::<(), pwa_ident::IdentError>(())
//! ```

use faer::{Mat, MatRef};
use ndarray::{Array1, Array2, ArrayView2};
use serde::{Deserialize, Serialize};

use crate::error::IdentError;

/// Settings of [`identify_segment`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SubspaceConfig {
    /// Block rows i of the Hankel matrices (rows per block). `None` (the default) means
    /// `ceil(n / q) + 1`, the smallest i for which the shifted observability matrix has at
    /// least n rows; a smaller i allows shorter segments (a segment needs at least
    /// `(2p + q + 2) i` samples), a larger i averages more noise.
    pub block_rows: Option<usize>,
    /// Relative tolerance of the rank decisions (input excitation, order, least squares);
    /// default `1e-10`.
    pub rank_tolerance: f64,
}

impl Default for SubspaceConfig {
    fn default() -> Self {
        Self {
            block_rows: None,
            rank_tolerance: 1e-10,
        }
    }
}

impl SubspaceConfig {
    /// Checks the settings for an order n and q outputs; returns the block rows to use.
    pub fn validate(&self, order: usize, n_outputs: usize) -> Result<usize, IdentError> {
        if order == 0 {
            return Err(IdentError::InvalidSetting {
                name: "order",
                reason: "the state dimension n must be at least 1".into(),
            });
        }
        if n_outputs == 0 {
            return Err(IdentError::InvalidSetting {
                name: "n_outputs",
                reason: "subspace identification needs at least one output".into(),
            });
        }
        if !(self.rank_tolerance.is_finite()
            && self.rank_tolerance > 0.0
            && self.rank_tolerance < 1.0)
        {
            return Err(IdentError::InvalidSetting {
                name: "rank_tolerance",
                reason: format!("must be in (0, 1), got {}", self.rank_tolerance),
            });
        }
        let i = self
            .block_rows
            .unwrap_or_else(|| default_block_rows(order, n_outputs));
        if n_outputs.saturating_mul(i.saturating_sub(1)) < order {
            return Err(IdentError::InvalidSetting {
                name: "block_rows",
                reason: format!(
                    "block_rows = {i} gives a shifted observability matrix of {} rows, fewer than \
                     the order {order}: need q (i - 1) >= n, i.e. i >= {}",
                    n_outputs.saturating_mul(i.saturating_sub(1)),
                    default_block_rows(order, n_outputs)
                ),
            });
        }
        Ok(i)
    }
}

/// The default block rows for order n and q outputs: `ceil(n / q) + 1`.
pub fn default_block_rows(order: usize, n_outputs: usize) -> usize {
    order.div_ceil(n_outputs.max(1)).saturating_add(1)
}

/// The fewest samples a segment needs for p inputs, q outputs and block rows i:
/// `(2p + q + 2) i` (the Hankel matrices need at least as many columns as rows of
/// `[U_f; 1; U_p; Y_p]`).
pub fn min_segment_len(n_inputs: usize, n_outputs: usize, block_rows: usize) -> usize {
    // (Saturating: absurd orders give a length no segment has, not a wrap-around.)
    n_inputs
        .saturating_mul(2)
        .saturating_add(n_outputs)
        .saturating_add(2)
        .saturating_mul(block_rows)
}

/// An affine state-space model estimated from one segment, with its diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubspaceFit {
    /// State matrix A (n x n).
    pub a: Array2<f64>,
    /// Input matrix B (n x p).
    pub b: Array2<f64>,
    /// Output matrix C (q x n).
    pub c: Array2<f64>,
    /// Feedthrough D (q x p).
    pub d: Array2<f64>,
    /// State offset g (n), in the gauge x(0) = 0 at the segment start.
    pub g: Array1<f64>,
    /// Output offset h (q), in the gauge x(0) = 0 at the segment start.
    pub h: Array1<f64>,
    /// Singular values of the PO-MOESP block `L32` (in decreasing order, scaled data); a gap
    /// after the n-th suggests the order n.
    pub singular_values: Vec<f64>,
    /// Block rows i that were used.
    pub block_rows: usize,
    /// Root-mean-square output error of the fitted model simulated from x(0) = 0 over the
    /// segment, in the user's units (all outputs pooled).
    pub residual_rms: f64,
}

/// Identifies an affine state-space model of order `order` from one segment by PO-MOESP.
///
/// `u` is T x p (p may be 0), `y` is T x q. Errors: `order == 0` or a bad block size
/// ([`IdentError::InvalidSetting`]), shapes ([`IdentError::Shape`]), NaN/inf
/// ([`IdentError::NonFinite`]), a segment too short for the order and block size
/// ([`IdentError::SegmentTooShort`]), an input that is not persistently exciting, e.g.
/// constant ([`IdentError::NotExcited`]), and an order or parameters the data cannot
/// determine ([`IdentError::Unidentifiable`]).
pub fn identify_segment(
    u: ArrayView2<'_, f64>,
    y: ArrayView2<'_, f64>,
    order: usize,
    config: &SubspaceConfig,
) -> Result<SubspaceFit, IdentError> {
    let (t_len, p) = u.dim();
    let q = y.ncols();
    if y.nrows() != t_len {
        return Err(IdentError::Shape {
            what: "segment",
            reason: format!("u has {} rows but y has {}", t_len, y.nrows()),
        });
    }
    let i = config.validate(order, q)?;
    check_finite("segment inputs u", u)?;
    check_finite("segment outputs y", y)?;
    let needed = min_segment_len(p, q, i);
    if t_len < needed {
        return Err(IdentError::SegmentTooShort {
            len: t_len,
            needed,
            order,
            block_rows: i,
        });
    }
    let n = order;
    let tol = config.rank_tolerance;

    // Per-channel scaling: ubar = (u - mean) / std is not used (the constant channel takes
    // the mean); only the scale matters for conditioning.
    let su = channel_scales(u);
    let sy = channel_scales(y);
    let ub = Array2::from_shape_fn((t_len, p), |(t, c)| u[(t, c)] / su[c]);
    let yb = Array2::from_shape_fn((t_len, q), |(t, c)| y[(t, c)] / sy[c]);

    // Rows of M = [1; U_f; U_p; Y_p; Y_f], columns k = 0..j; we build M^T (j x m).
    let j = t_len - 2 * i + 1;
    let mu = 1 + p * i;
    let mz = (p + q) * i;
    let m = mu + mz + q * i;
    let mt = Mat::<f64>::from_fn(j, m, |k, r| {
        if r == 0 {
            1.0
        } else if r < mu {
            let (b, c) = ((r - 1) / p, (r - 1) % p);
            ub[(i + b + k, c)]
        } else if r < mu + p * i {
            let rr = r - mu;
            ub[(rr / p + k, rr % p)]
        } else if r < mu + mz {
            let rr = r - mu - p * i;
            yb[(rr / q + k, rr % q)]
        } else {
            let rr = r - mu - mz;
            yb[(i + rr / q + k, rr % q)]
        }
    });
    let qr = mt.qr();
    let rmat = qr.thin_R();

    // Excitation: the future inputs with the constant row must have full row rank.
    let diag_max = (0..mu).map(|k| rmat[(k, k)].abs()).fold(0.0, f64::max);
    for k in 0..mu {
        if rmat[(k, k)].abs() <= tol.sqrt() * diag_max {
            let what = if k == 0 {
                "the constant channel".to_string()
            } else {
                format!(
                    "input {} at block {} of the future inputs (e.g. a constant or too smooth \
                     input)",
                    (k - 1) % p,
                    (k - 1) / p
                )
            };
            return Err(IdentError::NotExcited {
                reason: format!(
                    "the {i}-block Hankel matrix of [u; 1] over {t_len} samples is rank \
                     deficient at {what}"
                ),
            });
        }
    }

    // L32 = (R[mu..mu+mz, mu+mz..m])^T, of size (q i) x mz.
    let l32 = Mat::<f64>::from_fn(q * i, mz, |r, c| rmat[(mu + c, mu + mz + r)]);
    let svd = l32.thin_svd().map_err(|e| IdentError::Unidentifiable {
        reason: format!("SVD of the PO-MOESP block did not converge: {e:?}"),
    })?;
    let s = svd.S().column_vector();
    let singular_values: Vec<f64> = (0..s.nrows()).map(|k| s[k]).collect();
    if singular_values.len() < n
        || singular_values[n - 1] <= tol * singular_values[0].max(f64::MIN_POSITIVE)
    {
        return Err(IdentError::Unidentifiable {
            reason: format!(
                "the data do not support order {n}: singular values {singular_values:?} \
                 (relative tolerance {tol})"
            ),
        });
    }
    // Extended observability matrix Gamma = U_1 S_1^{1/2} (q i x n).
    let uu = svd.U();
    let gamma = Mat::<f64>::from_fn(q * i, n, |r, c| uu[(r, c)] * singular_values[c].sqrt());
    let c_mat = Mat::<f64>::from_fn(q, n, |r, c| gamma[(r, c)]);
    let g_up = Mat::<f64>::from_fn(q * (i - 1), n, |r, c| gamma[(r, c)]);
    let g_down = Mat::<f64>::from_fn(q * (i - 1), n, |r, c| gamma[(q + r, c)]);
    let (a_mat, rank) = lstsq(g_up.as_ref(), g_down.as_ref(), tol)?;
    if rank < n {
        return Err(IdentError::Unidentifiable {
            reason: format!("the shifted observability matrix has rank {rank} < order {n}"),
        });
    }
    let a = to_ndarray(a_mat.as_ref());
    let c_scaled = to_ndarray(c_mat.as_ref());

    // Least squares for theta = [vec B (n p); g (n); vec D (q p); h (q)] with x(0) = 0.
    let (b, g, d, h) = fit_bdgh(&a, &c_scaled, ub.view(), yb.view(), tol)?;

    // Undo the scaling: y = Sy ybar, ubar = Su^-1 u.
    let c = Array2::from_shape_fn((q, n), |(r, k)| c_scaled[(r, k)] * sy[r]);
    let b = Array2::from_shape_fn((n, p), |(k, cc)| b[(k, cc)] / su[cc]);
    let d = Array2::from_shape_fn((q, p), |(r, cc)| d[(r, cc)] * sy[r] / su[cc]);
    let h = Array1::from_shape_fn(q, |r| h[r] * sy[r]);

    let residual_rms = simulate_rms(&a, &b, &c, &d, &g, &h, u, y);
    Ok(SubspaceFit {
        a,
        b,
        c,
        d,
        g,
        h,
        singular_values,
        block_rows: i,
        residual_rms,
    })
}

/// (B, g, D, h) of a fit.
type Bgdh = (Array2<f64>, Array1<f64>, Array2<f64>, Array1<f64>);

/// B, D, g, h by least squares given A and C, with x(0) = 0, on (scaled) data.
fn fit_bdgh(
    a: &Array2<f64>,
    c: &Array2<f64>,
    u: ArrayView2<'_, f64>,
    y: ArrayView2<'_, f64>,
    tol: f64,
) -> Result<Bgdh, IdentError> {
    let (t_len, p) = u.dim();
    let q = y.ncols();
    let n = a.nrows();
    let nx = n * (p + 1); // columns for B (n p) then g (n)
    let ncol = nx + q * (p + 1);
    // Regressor rows (t, r) -> t * q + r.
    let mut phi = Mat::<f64>::zeros(t_len * q, ncol);
    // z[a][b]: state response to unit entry (a, b) of [B g], driven by u_b (b < p) or 1.
    let mut z = vec![0.0; nx * n];
    let mut znew = vec![0.0; n];
    for t in 0..t_len {
        for col in 0..nx {
            let zc = &z[col * n..(col + 1) * n];
            for r in 0..q {
                let mut acc = 0.0;
                for k in 0..n {
                    acc += c[(r, k)] * zc[k];
                }
                phi[(t * q + r, col)] = acc;
            }
        }
        for r in 0..q {
            for cc in 0..=p {
                let v = if cc < p { u[(t, cc)] } else { 1.0 };
                phi[(t * q + r, nx + r * (p + 1) + cc)] = v;
            }
        }
        // Advance z(t+1) = A z(t) + e_a v_b(t).
        for col in 0..nx {
            let (ea, bb) = (col % n, col / n);
            let v = if bb < p { u[(t, bb)] } else { 1.0 };
            let zc = &mut z[col * n..(col + 1) * n];
            for r in 0..n {
                let mut acc = 0.0;
                for k in 0..n {
                    acc += a[(r, k)] * zc[k];
                }
                znew[r] = acc;
            }
            znew[ea] += v;
            zc.copy_from_slice(&znew);
        }
    }
    let rhs = Mat::<f64>::from_fn(t_len * q, 1, |row, _| y[(row / q, row % q)]);
    // Equilibrate the columns before the rank decision.
    let mut scale = vec![1.0; ncol];
    for col in 0..ncol {
        let nrm = (0..t_len * q)
            .map(|r| phi[(r, col)].powi(2))
            .sum::<f64>()
            .sqrt();
        if nrm > 0.0 {
            scale[col] = nrm;
            for r in 0..t_len * q {
                phi[(r, col)] /= nrm;
            }
        }
    }
    let (theta, rank) = lstsq(phi.as_ref(), rhs.as_ref(), tol)?;
    if rank < ncol {
        return Err(IdentError::Unidentifiable {
            reason: format!(
                "B, D, g, h: the least-squares regressor has rank {rank} < {ncol} unknowns \
                 (inputs not exciting enough over the segment)"
            ),
        });
    }
    let th = |k: usize| theta[(k, 0)] / scale[k];
    let b = Array2::from_shape_fn((n, p), |(ea, bb)| th(bb * n + ea));
    let g = Array1::from_shape_fn(n, |ea| th(p * n + ea));
    let d = Array2::from_shape_fn((q, p), |(r, cc)| th(nx + r * (p + 1) + cc));
    let h = Array1::from_shape_fn(q, |r| th(nx + r * (p + 1) + p));
    Ok((b, g, d, h))
}

/// RMS output error of the model simulated from x(0) = 0.
fn simulate_rms(
    a: &Array2<f64>,
    b: &Array2<f64>,
    c: &Array2<f64>,
    d: &Array2<f64>,
    g: &Array1<f64>,
    h: &Array1<f64>,
    u: ArrayView2<'_, f64>,
    y: ArrayView2<'_, f64>,
) -> f64 {
    let mut x = Array1::<f64>::zeros(a.nrows());
    let mut sum = 0.0;
    for t in 0..u.nrows() {
        let ut = u.row(t);
        let yhat = c.dot(&x) + d.dot(&ut) + h;
        sum += (&y.row(t) - &yhat).mapv(|e| e * e).sum();
        x = a.dot(&x) + b.dot(&ut) + g;
    }
    (sum / (u.nrows() * y.ncols()).max(1) as f64).sqrt()
}

/// Standard deviation of each column, or 1 where a column is (numerically) constant.
fn channel_scales(v: ArrayView2<'_, f64>) -> Vec<f64> {
    let t = v.nrows().max(1) as f64;
    v.columns()
        .into_iter()
        .map(|col| {
            let mean = col.sum() / t;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / t;
            let sd = var.sqrt();
            if sd > 1e-300 && sd.is_finite() {
                sd
            } else {
                1.0
            }
        })
        .collect()
}

/// Returns an error naming the first NaN or infinite entry.
pub(crate) fn check_finite(what: &'static str, v: ArrayView2<'_, f64>) -> Result<(), IdentError> {
    for ((row, col), &value) in v.indexed_iter() {
        if !value.is_finite() {
            return Err(IdentError::NonFinite {
                what,
                row,
                col,
                value,
            });
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Dense helpers: the one place where ndarray and faer meet in this module and `ss`.
// ---------------------------------------------------------------------------------------

pub(crate) use pwa_core::dense::{to_faer, to_ndarray};

/// Minimum-norm least squares ([`pwa_core::dense::lstsq`]); a failed SVD makes the data
/// unidentifiable.
pub(crate) fn lstsq(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    tol: f64,
) -> Result<(Mat<f64>, usize), IdentError> {
    pwa_core::dense::lstsq(a, b, tol).map_err(|e| IdentError::Unidentifiable {
        reason: format!("least squares: {}", e.reason),
    })
}

/// Eigenvalues of a small square matrix as (re, im) pairs, sorted by (re, im).
pub fn eigenvalues(a: ArrayView2<'_, f64>) -> Result<Vec<(f64, f64)>, IdentError> {
    let m = to_faer(a);
    let ev = m.eigenvalues().map_err(|e| IdentError::Unidentifiable {
        reason: format!("eigenvalue iteration did not converge: {e:?}"),
    })?;
    let mut out: Vec<(f64, f64)> = ev.iter().map(|z| (z.re, z.im)).collect();
    out.sort_by(|x, y| x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal));
    Ok(out)
}
