//! Loss matrices of candidate submodels (paper eq. 6-8).
//!
//! `L[k, t] = l(e_kt)` with the one-step residual `e_kt = y(t) - theta_k^T [r(t); 1]` (a vector
//! of the `q` outputs) and the loss `l` chosen by [`LossKind`]:
//!
//! - [`LossKind::Squared`] (default, the paper's choice): `l(e) = sum_j e_j^2 = ||e||^2`;
//! - [`LossKind::Absolute`]: `l(e) = sum_j |e_j|`;
//! - [`LossKind::Huber`] with threshold `delta > 0`: `l(e) = sum_j h(e_j)` with `h(x) = x^2` for
//!   `|x| <= delta` and `2 delta |x| - delta^2` beyond, i.e. equal to the squared loss on small
//!   residuals and growing linearly on large ones (continuous with its derivative).
//!
//! The matrix is built in parallel over candidate rows; each entry is computed by the same
//! sequential arithmetic whatever the thread count, so the result is bit-for-bit identical for
//! any number of threads.

use ndarray::{Array2, ArrayView1, ArrayView2, ArrayView3, ArrayViewMut2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::candidates::{Candidates, check_finite};

/// The loss applied to each one-step residual.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LossKind {
    /// Sum of squared residuals (the default).
    #[default]
    Squared,
    /// Sum of absolute residuals.
    Absolute,
    /// Huber loss per output, scaled to equal the squared loss inside `[-delta, delta]`.
    Huber {
        /// Threshold between the quadratic and the linear part, in output units, `> 0`.
        delta: f64,
    },
}

impl LossKind {
    /// Checks the parameters of the loss.
    pub fn validate(&self) -> Result<(), IdentError> {
        if let LossKind::Huber { delta } = *self
            && !(delta.is_finite() && delta > 0.0)
        {
            return Err(IdentError::InvalidSetting {
                name: "loss.delta",
                reason: format!("the Huber threshold must be finite and > 0, got {delta}"),
            });
        }
        Ok(())
    }

    /// Loss of one scalar residual component.
    #[inline]
    pub fn of_component(&self, e: f64) -> f64 {
        match *self {
            LossKind::Squared => e * e,
            LossKind::Absolute => e.abs(),
            LossKind::Huber { delta } => {
                let a = e.abs();
                if a <= delta {
                    e * e
                } else {
                    2.0 * delta * a - delta * delta
                }
            }
        }
    }
}

/// Loss of one observation `(r, y)` under one parameter matrix `theta` (`(m + 1) x q`, affine
/// term last).
#[inline]
pub fn observation_loss(
    theta: ArrayView2<f64>,
    r: ArrayView1<f64>,
    y: ArrayView1<f64>,
    kind: LossKind,
) -> f64 {
    let m = r.len();
    let q = y.len();
    debug_assert_eq!(theta.dim(), (m + 1, q));
    let mut total = 0.0;
    for j in 0..q {
        let mut pred = theta[[m, j]];
        for i in 0..m {
            pred += theta[[i, j]] * r[i];
        }
        total += kind.of_component(y[j] - pred);
    }
    total
}

/// The loss matrix `L` (`N x T`) of the candidates on the observations.
///
/// `regressors` is `T x m`, `targets` is `T x q`, matching the candidates' dimensions.
pub fn loss_matrix(
    candidates: &Candidates,
    regressors: ArrayView2<f64>,
    targets: ArrayView2<f64>,
    kind: LossKind,
) -> Result<Array2<f64>, IdentError> {
    check_inputs(candidates.thetas.view(), regressors, targets, kind)?;
    let mut out = Array2::zeros((candidates.len(), regressors.nrows()));
    loss_matrix_into(
        candidates.thetas.view(),
        regressors,
        targets,
        kind,
        out.view_mut(),
    );
    Ok(out)
}

pub(crate) fn check_inputs(
    thetas: ArrayView3<f64>,
    regressors: ArrayView2<f64>,
    targets: ArrayView2<f64>,
    kind: LossKind,
) -> Result<(), IdentError> {
    kind.validate()?;
    let (_, m1, q) = thetas.dim();
    if regressors.ncols() + 1 != m1 || targets.ncols() != q || targets.nrows() != regressors.nrows()
    {
        return Err(IdentError::Shape {
            what: "loss matrix",
            reason: format!(
                "candidates are {} x {q}, data has m = {}, q = {}, {} regressor rows and {} target rows",
                m1,
                regressors.ncols(),
                targets.ncols(),
                regressors.nrows(),
                targets.nrows()
            ),
        });
    }
    check_finite("regressors", regressors)?;
    check_finite("targets", targets)?;
    Ok(())
}

/// Writes the loss matrix into `out` (`N x T`) without allocating it.
///
/// Dimension mismatches are programmer errors and panic. Parallel over candidates,
/// deterministic for any number of threads.
#[track_caller]
pub fn loss_matrix_into(
    thetas: ArrayView3<f64>,
    regressors: ArrayView2<f64>,
    targets: ArrayView2<f64>,
    kind: LossKind,
    mut out: ArrayViewMut2<f64>,
) {
    let (n, m1, q) = thetas.dim();
    let t = regressors.nrows();
    assert_eq!(regressors.ncols() + 1, m1, "regressor dimension");
    assert_eq!(targets.dim(), (t, q), "targets shape");
    assert_eq!(out.dim(), (n, t), "output shape");
    let row = |k: usize, dst: &mut [f64]| {
        let th = thetas.index_axis(ndarray::Axis(0), k);
        for (tt, d) in dst.iter_mut().enumerate() {
            *d = observation_loss(th, regressors.row(tt), targets.row(tt), kind);
        }
    };
    if let Some(slice) = out.as_slice_mut() {
        if t == 0 {
            return;
        }
        slice
            .par_chunks_mut(t)
            .enumerate()
            .for_each(|(k, dst)| row(k, dst));
    } else {
        let mut buf = vec![0.0; t];
        for k in 0..n {
            row(k, &mut buf);
            out.row_mut(k)
                .iter_mut()
                .zip(&buf)
                .for_each(|(o, b)| *o = *b);
        }
    }
}

/// The loss matrix computed on the fly, for [`pwa_select::select_matrix_free`]: rows are filled
/// block by block with the same arithmetic as [`loss_matrix`] (bit-for-bit the same values).
#[derive(Clone, Copy, Debug)]
pub struct CandidateLosses<'a> {
    thetas: ArrayView3<'a, f64>,
    regressors: ArrayView2<'a, f64>,
    targets: ArrayView2<'a, f64>,
    kind: LossKind,
}

impl<'a> CandidateLosses<'a> {
    /// Checks the data (shapes, finiteness, loss parameters) once and wraps it.
    pub fn new(
        candidates: &'a Candidates,
        regressors: ArrayView2<'a, f64>,
        targets: ArrayView2<'a, f64>,
        kind: LossKind,
    ) -> Result<Self, IdentError> {
        check_inputs(candidates.thetas.view(), regressors, targets, kind)?;
        Ok(Self {
            thetas: candidates.thetas.view(),
            regressors,
            targets,
            kind,
        })
    }
}

impl pwa_select::LossOracle for CandidateLosses<'_> {
    fn n_candidates(&self) -> usize {
        self.thetas.shape()[0]
    }

    fn n_observations(&self) -> usize {
        self.regressors.nrows()
    }

    fn fill_rows(&self, candidates: std::ops::Range<usize>, out: &mut [f64]) {
        let t = self.regressors.nrows();
        let rows = candidates.len();
        let th = self.thetas.slice_axis(
            ndarray::Axis(0),
            ndarray::Slice::from(candidates.start..candidates.end),
        );
        let view = ArrayViewMut2::from_shape((rows, t), out).expect("out has rows * T entries");
        loss_matrix_into(th, self.regressors, self.targets, self.kind, view);
    }
}
