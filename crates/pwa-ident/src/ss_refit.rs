//! The refit of the selected state-space modes and the samples the partition learns from
//! (steps 5-6 of [`crate::ss::identify_ss`]; see `docs/subspace.md`, "Refit").
//!
//! Observations whose sample interval contains a transition (a reset, or a switch between
//! two sample instants) follow neither mode's dynamics. Fed to a least-squares refit they
//! bias it; fed to the SVM with the label eq. 9 gives them (often the mode after the
//! transition) they tilt the separating surface. Here each mode is refitted by a trimmed
//! least squares (observations whose residual under their mode is more than `trim_factor`
//! times that mode's median residual are left out, iterated with the refit), and the
//! partition learns from the kept observations plus the left-out ones relabelled with the
//! mode of the previous kept observation of their trial: the mode at t is the one whose
//! region holds x(t), and a transition inside (t, t+1) leaves x(t) in the region of the
//! mode before it.

use ndarray::{Array1, Array2, ArrayView2, Axis, Slice};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::IdentError;
use crate::ss::{SsConfig, affine_lstsq, observer};
use crate::subspace::SubspaceFit;

/// Which observations the refit of a mode uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefitSamples {
    /// Every observation assigned to the mode (plain least squares).
    All,
    /// Trimmed least squares: observations whose residual under the mode exceeds
    /// `trim_factor` times the mode's median residual are left out (re-decided after each
    /// refit). The default.
    Trimmed,
    /// Observations whose loss window `t - 1 ..= t + w` holds a change of assigned mode are
    /// left out.
    Unswitched,
    /// Both criteria.
    TrimmedUnswitched,
}

/// Which observations, with which labels, the partition (SVM) learns from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartitionSamples {
    /// Every assigned observation with its eq.-9 mode.
    All,
    /// Observations with a trimmed residual (see [`RefitSamples::Trimmed`]) are left out.
    Trimmed,
    /// Observations with a trimmed residual take the mode of the previous kept observation of
    /// their trial (at most w + 1 samples back; otherwise they are left out).
    TrimmedRelabelled,
    /// The state x(t) lies between the sample intervals t - 1 and t, and both end points of an
    /// interval that one mode explains (a kept observation) lie in that mode's region. So
    /// x(t) takes the mode of observations t - 1 and t when both are kept and agree, the mode
    /// of the one kept when only one is (the other interval holds the transition), and is left
    /// out when they disagree (a switch close to x(t), on either side) or neither is kept. The
    /// default; see `docs/subspace.md` for why this is unbiased where relabelling is not.
    Bracketed,
}

/// How the refit of a mode in output coordinates (q = n, C = I) estimates the regression
/// `y(t+1) = A y(t) + (B - A D) u(t) + D u(t+1) + g`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefitEstimator {
    /// Ordinary least squares. The regressor y(t) carries the measurement noise, so least
    /// squares shrinks A toward zero (errors in variables): about 1-3 % on the eigenvalues of
    /// the generic sets at 1 % noise, even on the true labels.
    LeastSquares,
    /// Two-stage least squares with the instruments `[y(t-1), y(t-2), u(t-1), u(t), u(t+1), 1]`:
    /// the past outputs are correlated with y(t) but not with the noise of y(t) and y(t+1), so
    /// the estimate is consistent. Steps with t < 2 are left out. The default; see
    /// `docs/subspace.md`.
    InstrumentalVariables,
}

/// Which refits of a mode in output coordinates (q = n, C = I) with
/// [`RefitEstimator::InstrumentalVariables`] replace the mode (`SsConfig::refit_acceptance`).
/// Every other refit is kept only when it lowers the median loss of the mode's kept
/// observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefitAcceptance {
    /// When the refit lowers the median loss (the default). A consistent estimate has larger
    /// residuals than a shrunken one, so at high noise the IV refit is mostly rejected and the
    /// selected candidates, biased toward zero, stay (see `docs/subspace.md`).
    MedianLoss,
    /// When the least-squares refit on the same observations lowers the median loss: the test
    /// that the labels support a refit, judged by an estimator that can win it; the IV fit is
    /// then kept as the consistent version of that refit.
    LeastSquaresMedianLoss,
    /// Always.
    Always,
}

/// The trials and observations the refit works on.
pub(crate) struct RefitData<'a> {
    pub trials: &'a [(ArrayView2<'a, f64>, ArrayView2<'a, f64>)],
    pub observations: &'a [(usize, usize)],
    pub weights: &'a [f64],
    pub window: usize,
}

/// What the refit produced.
pub(crate) struct RefitOutcome {
    /// The alignment of every mode when the modes were aligned again at the final labels'
    /// switches (q < n, `SsConfig::realign`); None when not.
    pub realigned: Option<Vec<crate::ss::BasisAlignment>>,
    pub modes: Vec<SubspaceFit>,
    pub refitted: Vec<bool>,
    /// Per observation: the mode after the refit's reassignment (None for outliers).
    pub labels: Vec<Option<usize>>,
    /// Per observation: kept by the residual trim (false for outliers).
    pub kept: Vec<bool>,
    /// Per observation: the partition's label (None = not learned from).
    pub partition_labels: Vec<Option<usize>>,
    /// Per observation: the weight of its hinge loss in the partition's SVM (0 when not learned
    /// from).
    pub partition_weights: Vec<f64>,
    /// Loss of every final mode at every observation, `[mode][obs]` (NaN for outliers), clipped
    /// at `trim_factor` times the largest median loss of a mode.
    pub mode_losses: Vec<Vec<f64>>,
    /// Per observation: the state under `partition_labels` (or the assigned mode when the
    /// observation is not learned from; None for outliers), final models.
    pub states: Vec<Option<Vec<f64>>>,
}

/// Per observation: its state (None for outliers) and its residual (NaN for outliers).
type StatesAndResiduals = (Vec<Option<Vec<f64>>>, Vec<f64>);

/// States and residuals of the observations under `labels` with the current models.
fn evaluate(
    d: &RefitData<'_>,
    modes: &[SubspaceFit],
    labels: &[Option<usize>],
) -> Result<StatesAndResiduals, IdentError> {
    let obsv = modes
        .iter()
        .map(|m| observer(m, d.weights, d.window))
        .collect::<Result<Vec<_>, _>>()?;
    let out: Vec<(Option<Vec<f64>>, f64)> = (0..d.observations.len())
        .into_par_iter()
        .map(|o| {
            let Some(i) = labels[o] else {
                return (None, f64::NAN);
            };
            let ob = &obsv[i];
            let mut scratch = vec![0.0; ob.scratch_len()];
            let (tr, t) = d.observations[o];
            let (u, y) = d.trials[tr];
            let r = ob.eval(u, y, t, true, &mut scratch);
            (Some(ob.state_in(&scratch).to_vec()), r)
        })
        .collect();
    Ok(out.into_iter().unzip())
}

/// States of the observations under `labels` as the classifier estimates them
/// (`PwaStateSpaceModel::estimate_states`): x(t) from the window, among those of w samples
/// that hold t (starts `t - w + 1 ..= t` within the trial), that the labelled mode fits best,
/// propagated to t by that mode. A window that starts at t straddles the next switch when it
/// is less than w samples away; an earlier window that holds t may not.
fn best_window_states(
    d: &RefitData<'_>,
    modes: &[SubspaceFit],
    labels: &[Option<usize>],
) -> Result<Vec<Option<Vec<f64>>>, IdentError> {
    let obsv = modes
        .iter()
        .map(|m| observer(m, d.weights, d.window))
        .collect::<Result<Vec<_>, _>>()?;
    let w = d.window;
    Ok((0..d.observations.len())
        .into_par_iter()
        .map(|o| {
            let i = labels[o]?;
            let ob = &obsv[i];
            let m = &modes[i];
            let mut scratch = vec![0.0; ob.scratch_len()];
            let (tr, t) = d.observations[o];
            let (u, y) = d.trials[tr];
            let mut best: Option<(f64, usize, Vec<f64>)> = None;
            for start in t.saturating_sub(w - 1)..=t {
                if start + w > y.nrows() {
                    continue;
                }
                let misfit = ob.eval(u, y, start, false, &mut scratch);
                if best.as_ref().is_none_or(|b| misfit < b.0) {
                    best = Some((misfit, start, ob.state_in(&scratch).to_vec()));
                }
            }
            let (_, start, x) = best?;
            let mut x = Array1::from(x);
            for k in start..t {
                x = m.a.dot(&x) + m.b.dot(&u.row(k)) + &m.g;
            }
            Some(x.to_vec())
        })
        .collect())
}

/// Residuals (and states) of every mode at every non-outlier observation: `[mode][obs]`.
fn evaluate_all(
    d: &RefitData<'_>,
    modes: &[SubspaceFit],
    assigned: &[Option<usize>],
) -> Result<Vec<Vec<f64>>, IdentError> {
    (0..modes.len())
        .map(|i| {
            let labels: Vec<Option<usize>> = assigned.iter().map(|a| a.map(|_| i)).collect();
            Ok(evaluate(d, modes, &labels)?.1)
        })
        .collect()
}

/// Median residual of each mode over its labelled observations (tiny positive floor).
fn median_per_mode(labels: &[Option<usize>], resid: &[f64], s: usize) -> Vec<f64> {
    let mut per: Vec<Vec<f64>> = vec![Vec::new(); s];
    for (l, &r) in labels.iter().zip(resid) {
        if let Some(i) = l
            && r.is_finite()
        {
            per[*i].push(r);
        }
    }
    per.iter_mut()
        .map(|v| upper_median(v).map_or(f64::MIN_POSITIVE, |m| m.max(f64::MIN_POSITIVE)))
        .collect()
}

/// Sorts `v` (`total_cmp`: NaN last) and returns its upper median `v[len / 2]`; `None` when
/// empty. The one median of pwa-ident's robust levels (the residual trims, the crossing rule's
/// scales and medians, the baseline's weight floor, the order's singular-value ratios).
pub(crate) fn upper_median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// The residual trim: kept(o) iff residual <= factor * median of its mode (+ a floor of 1e-9
/// times the mode's largest residual, so that exact data keep every exact observation).
fn trim(labels: &[Option<usize>], resid: &[f64], s: usize, factor: f64) -> Vec<bool> {
    let mut per: Vec<Vec<f64>> = vec![Vec::new(); s];
    for (l, &r) in labels.iter().zip(resid) {
        if let Some(i) = l
            && r.is_finite()
        {
            per[*i].push(r);
        }
    }
    let thr: Vec<f64> = per
        .iter_mut()
        .map(|v| match upper_median(v) {
            Some(med) => factor * med + 1e-9 * v[v.len() - 1],
            None => f64::INFINITY,
        })
        .collect();
    labels
        .iter()
        .zip(resid)
        .map(|(l, &r)| l.is_some_and(|i| r <= thr[i]))
        .collect()
}

/// kept(o) iff the assignment is constant on the observations t - 1 ..= t + w of its trial.
fn unswitched(d: &RefitData<'_>, labels: &[Option<usize>]) -> Vec<bool> {
    let obs = d.observations;
    (0..obs.len())
        .map(|o| {
            let Some(i) = labels[o] else { return false };
            let tr = obs[o].0;
            let lo = o.saturating_sub(1);
            let hi = (o + d.window + 1).min(obs.len());
            (lo..hi).all(|k| obs[k].0 != tr || labels[k] == Some(i))
        })
        .collect()
}

/// Reassigns every non-outlier observation with the refitted modes: per trial, the mode
/// sequence minimizing `sum_t min(L_sigma_t(t), clip) + penalty * (number of switches)`
/// (Viterbi; `penalty` 0 is eq. 9 observation by observation). `clip` = `trim_factor` times
/// the largest median loss of a mode, so that observations no mode explains (a transition
/// inside the sample interval) do not decide the labels around them; the penalty is
/// `switch_penalty` median losses.
fn reassign(
    d: &RefitData<'_>,
    labels: &mut [Option<usize>],
    resid: &[Vec<f64>],
    config: &SsConfig,
) {
    let s = resid.len();
    let current: Vec<f64> = (0..labels.len())
        .map(|o| labels[o].map_or(f64::NAN, |i| resid[i][o]))
        .collect();
    let med = median_per_mode(labels, &current, s)
        .into_iter()
        .fold(0.0, f64::max);
    let clip = config.trim_factor * med;
    let penalty = config.switch_penalty * med;
    let obs = d.observations;
    let mut start = 0;
    while start < obs.len() {
        // One run of consecutive observations of one trial.
        let mut end = start + 1;
        while end < obs.len() && obs[end] == (obs[start].0, obs[start].1 + (end - start)) {
            end += 1;
        }
        let cost = |o: usize, i: usize| {
            if labels[o].is_none() {
                0.0
            } else {
                resid[i][o].min(clip)
            }
        };
        let len = end - start;
        let mut acc: Vec<f64> = (0..s).map(|i| cost(start, i)).collect();
        let mut back = vec![0usize; len * s];
        let mut next = vec![0.0; s];
        for k in 1..len {
            let o = start + k;
            let (best_prev, best_val) = acc.iter().enumerate().fold(
                (0, f64::INFINITY),
                |b, (i, &v)| if v < b.1 { (i, v) } else { b },
            );
            for i in 0..s {
                let (from, v) = if acc[i] <= best_val + penalty {
                    (i, acc[i])
                } else {
                    (best_prev, best_val + penalty)
                };
                back[k * s + i] = from;
                next[i] = v + cost(o, i);
            }
            std::mem::swap(&mut acc, &mut next);
        }
        let mut i = (0..s)
            .min_by(|&a, &b| acc[a].total_cmp(&acc[b]))
            .unwrap_or(0);
        for k in (0..len).rev() {
            let o = start + k;
            if labels[o].is_some() {
                labels[o] = Some(i);
            }
            i = back[k * s + i];
        }
        start = end;
    }
}

/// Median loss of model m over the observations labelled i that `use_obs` keeps.
fn median_kept_loss(
    d: &RefitData<'_>,
    m: &SubspaceFit,
    i: usize,
    labels: &[Option<usize>],
    use_obs: &[bool],
) -> Result<f64, IdentError> {
    let ob = observer(m, d.weights, d.window)?;
    let mut scratch = vec![0.0; ob.scratch_len()];
    let mut v: Vec<f64> = (0..labels.len())
        .filter(|&o| labels[o] == Some(i) && use_obs[o])
        .map(|o| {
            let (tr, t) = d.observations[o];
            let (u, y) = d.trials[tr];
            ob.eval(u, y, t, true, &mut scratch)
        })
        .collect();
    Ok(upper_median(&mut v).unwrap_or(f64::INFINITY))
}

/// Least-squares refit of mode i on the kept observations; None if too few or rank deficient.
#[allow(clippy::too_many_arguments)]
fn refit_mode(
    d: &RefitData<'_>,
    m: &SubspaceFit,
    i: usize,
    labels: &[Option<usize>],
    use_obs: &[bool],
    states: &[Option<Vec<f64>>],
    output_coordinates: bool,
    estimator: RefitEstimator,
    prediction_error: bool,
) -> Result<Option<SubspaceFit>, IdentError> {
    let (n, p, q) = (m.a.nrows(), m.b.ncols(), m.c.nrows());
    let obs = d.observations;
    let n_obs = obs.len();
    let next_ok = |o: usize| -> bool {
        let (tr, t) = obs[o];
        o + 1 < n_obs && obs[o + 1] == (tr, t + 1)
    };
    if output_coordinates && q == n {
        // C = I, h = 0: x = y - D u, so y(t+1) = A y(t) + (B - A D) u(t) + D u(t+1) + g, a
        // linear regression in which D is estimated from every kept step (the output
        // equation alone holds no information on D in these coordinates).
        let dim = n + 2 * p;
        let iv = estimator == RefitEstimator::InstrumentalVariables;
        let mut feats = Vec::new();
        let mut target = Vec::new();
        let mut inst = Vec::new();
        for o in 0..n_obs {
            if labels[o] != Some(i) || !use_obs[o] {
                continue;
            }
            if next_ok(o) && labels[o + 1] != Some(i) {
                continue;
            }
            let (tr, t) = obs[o];
            let (u, y) = d.trials[tr];
            if t + 1 >= y.nrows() || (iv && t < 2) {
                continue;
            }
            if iv {
                inst.extend(y.row(t - 1).iter().copied());
                inst.extend(y.row(t - 2).iter().copied());
                inst.extend(u.row(t - 1).iter().copied());
                inst.extend(u.row(t).iter().copied());
                inst.extend(u.row(t + 1).iter().copied());
            }
            feats.extend(y.row(t).iter().copied());
            feats.extend(u.row(t).iter().copied());
            feats.extend(u.row(t + 1).iter().copied());
            target.extend(y.row(t + 1).iter().copied());
        }
        let rows = target.len() / n;
        if rows < 2 * (dim + 1) {
            return Ok(None);
        }
        let mut f = Array2::from_shape_vec((rows, dim), feats).expect("rows of equal length");
        let tg = Array2::from_shape_vec((rows, n), target).expect("rows of equal length");
        if iv {
            // First stage: the regressors' projection on the instruments.
            let z = Array2::from_shape_vec((rows, 2 * n + 3 * p), inst).expect("equal rows");
            let (m1, o1, rank1) = affine_lstsq(&z, &f)?;
            if rank1 < 2 * n + 3 * p + 1 {
                return Ok(None);
            }
            f = z.dot(&m1.t()) + &o1;
        }
        let (coef, g, rank) = affine_lstsq(&f, &tg)?;
        if rank < dim + 1 {
            return Ok(None);
        }
        let a = coef.slice_axis(Axis(1), Slice::from(..n)).to_owned();
        let bp = coef.slice_axis(Axis(1), Slice::from(n..n + p)).to_owned();
        let dd = coef
            .slice_axis(Axis(1), Slice::from(n + p..n + 2 * p))
            .to_owned();
        let b = &bp + &a.dot(&dd);
        return Ok(Some(SubspaceFit {
            a,
            b,
            c: Array2::eye(n),
            d: dd,
            g,
            h: Array1::zeros(n),
            ..m.clone()
        }));
    }
    if prediction_error {
        return prediction_error_refit(d, m, i, labels, use_obs);
    }
    // State form: [x(t+1)] on [x(t); u(t); 1] and y(t) on [x(t); u(t); 1].
    let mut feats = Vec::new();
    let mut next = Vec::new();
    let mut outs = Vec::new();
    let mut ofeats = Vec::new();
    for o in 0..n_obs {
        if labels[o] != Some(i) || !use_obs[o] {
            continue;
        }
        let (tr, t) = obs[o];
        let Some(x) = &states[o] else { continue };
        let (u, y) = d.trials[tr];
        let f: Vec<f64> = x.iter().copied().chain(u.row(t).iter().copied()).collect();
        outs.extend(y.row(t).iter().copied());
        ofeats.extend(f.iter().copied());
        if next_ok(o)
            && let Some(xn) = &states[o + 1]
        {
            feats.extend(f);
            next.extend(xn.iter().copied());
        }
    }
    let dim = n + p;
    let pairs = next.len() / n;
    if pairs < 2 * (dim + 1) {
        return Ok(None);
    }
    let f = Array2::from_shape_vec((pairs, dim), feats).expect("rows of equal length");
    let nx = Array2::from_shape_vec((pairs, n), next).expect("rows of equal length");
    let of = Array2::from_shape_vec((ofeats.len() / dim, dim), ofeats).expect("equal rows");
    let oy = Array2::from_shape_vec((outs.len() / q, q), outs).expect("equal rows");
    let (mab, g, rank1) = affine_lstsq(&f, &nx)?;
    let (mcd, h, rank2) = affine_lstsq(&of, &oy)?;
    if rank1 < dim + 1 || rank2 < dim + 1 {
        return Ok(None);
    }
    Ok(Some(SubspaceFit {
        a: mab.slice_axis(Axis(1), Slice::from(..n)).to_owned(),
        b: mab.slice_axis(Axis(1), Slice::from(n..)).to_owned(),
        c: mcd.slice_axis(Axis(1), Slice::from(..n)).to_owned(),
        d: mcd.slice_axis(Axis(1), Slice::from(n..)).to_owned(),
        g,
        h,
        ..m.clone()
    }))
}

/// The parameters `(A, B, C, D, g, h)` of a mode, flattened (row-major, in this order).
fn flatten(m: &SubspaceFit) -> Vec<f64> {
    [&m.a, &m.b, &m.c, &m.d]
        .iter()
        .flat_map(|x| x.iter().copied())
        .chain(m.g.iter().copied())
        .chain(m.h.iter().copied())
        .collect()
}

/// The inverse of [`flatten`], with the other fields of `like`.
fn unflatten(theta: &[f64], like: &SubspaceFit) -> SubspaceFit {
    let (n, p, q) = (like.a.nrows(), like.b.ncols(), like.c.nrows());
    let mut k = 0;
    let mut take = |rows: usize, cols: usize| {
        let v = Array2::from_shape_vec((rows, cols), theta[k..k + rows * cols].to_vec())
            .expect("length of the slice");
        k += rows * cols;
        v
    };
    let (a, b, c, d) = (take(n, n), take(n, p), take(q, n), take(q, p));
    let g = take(n, 1).into_shape_with_order(n).expect("n entries");
    let h = take(q, 1).into_shape_with_order(q).expect("q entries");
    SubspaceFit {
        a,
        b,
        c,
        d,
        g,
        h,
        ..like.clone()
    }
}

/// The projected window residual of mode `theta` at sample t of `(u, y)`: the weighted
/// outputs `t ..= t + w` minus the mode's response from zero state, with the part the
/// observability matrix `O_(w+1)` explains removed (the state fitted to all w + 1 samples).
/// Written to `out` (q (w + 1) entries); false if `O_(w+1)` is rank deficient.
#[allow(clippy::too_many_arguments)]
fn window_residual(
    theta: &[f64],
    dims: (usize, usize, usize),
    weights: &[f64],
    window: usize,
    u: ArrayView2<'_, f64>,
    y: ArrayView2<'_, f64>,
    t: usize,
    out: &mut [f64],
) -> bool {
    let (n, p, q) = dims;
    let (a, rest) = theta.split_at(n * n);
    let (b, rest) = rest.split_at(n * p);
    let (c, rest) = rest.split_at(q * n);
    let (d, rest) = rest.split_at(q * p);
    let (g, h) = rest.split_at(n);
    let rows = q * (window + 1);
    let mut x = vec![0.0; n];
    let mut xn = vec![0.0; n];
    // O row j q + r = W_r C_r A^j; `ca` = C A^j.
    let mut ca = c.to_vec();
    let mut next_ca = vec![0.0; q * n];
    let mut obs = vec![0.0; rows * n];
    for j in 0..=window {
        let (ut, yt) = (u.row(t + j), y.row(t + j));
        for r in 0..q {
            let mut v = h[r];
            for k in 0..n {
                v += c[r * n + k] * x[k];
                obs[(j * q + r) * n + k] = ca[r * n + k] * weights[r];
            }
            for k in 0..p {
                v += d[r * p + k] * ut[k];
            }
            out[j * q + r] = (yt[r] - v) * weights[r];
        }
        if j < window {
            for r in 0..n {
                let mut v = g[r];
                for k in 0..n {
                    v += a[r * n + k] * x[k];
                }
                for k in 0..p {
                    v += b[r * p + k] * ut[k];
                }
                xn[r] = v;
            }
            x.copy_from_slice(&xn);
            for r in 0..q {
                for k in 0..n {
                    next_ca[r * n + k] = (0..n).map(|l| ca[r * n + l] * a[l * n + k]).sum();
                }
            }
            ca.copy_from_slice(&next_ca);
        }
    }
    // x_hat = (O^T O)^-1 O^T r.
    project_out(&obs[..rows * n], n, &mut out[..rows])
}

/// Replaces `out` by its least-squares residual on the `n` columns of the row-major `g`
/// (`out.len()` rows): `out - G (G^T G)^-1 G^T out`, by the normal equations (n is a state
/// dimension, G a window's observability or response matrix). False when `G^T G` is singular
/// or the residual is not finite.
pub(crate) fn project_out(g: &[f64], n: usize, out: &mut [f64]) -> bool {
    let rows = out.len();
    debug_assert_eq!(g.len(), rows * n);
    let mut gtg = vec![0.0; n * n];
    let mut gtr = vec![0.0; n];
    for r in 0..rows {
        for a in 0..n {
            gtr[a] += g[r * n + a] * out[r];
            for b in 0..n {
                gtg[a * n + b] += g[r * n + a] * g[r * n + b];
            }
        }
    }
    if pwa_core::dense::solve(n, 1, &gtg, &mut gtr).is_err() || gtr.iter().any(|v| !v.is_finite()) {
        return false;
    }
    for r in 0..rows {
        for a in 0..n {
            out[r] -= g[r * n + a] * gtr[a];
        }
    }
    out.iter().all(|v| v.is_finite())
}

/// Blocks per chunk of the Levenberg-Marquardt sums (see [`levenberg_marquardt`]).
const LM_CHUNK: usize = 64;

/// Levenberg-Marquardt on `sum_k ||r_k(theta)||^2` over `items` residual blocks of `rows`
/// entries each (`f(theta, k, out)` writes block k, false when it cannot be evaluated: the block
/// is then left out of the Jacobian and makes the cost infinite), with a forward-difference
/// Jacobian. Returns (theta, cost at the start, final cost); at most 50 iterations. The sums
/// over blocks are deterministic (fixed chunks, added in order): the same on every run.
pub(crate) fn levenberg_marquardt<F>(
    mut theta: Vec<f64>,
    items: usize,
    rows: usize,
    f: F,
) -> (Vec<f64>, f64, f64)
where
    F: Fn(&[f64], usize, &mut [f64]) -> bool + Sync,
{
    let np = theta.len();
    // Sums over the blocks are taken in fixed chunks of LM_CHUNK blocks (in parallel), the
    // chunks' partial sums then added in order: the result does not depend on how rayon splits
    // the work, so a fit is the same bit for bit on every run and thread count.
    let chunks = items.div_ceil(LM_CHUNK);
    let cost = |th: &[f64]| -> f64 {
        let partial: Vec<f64> = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let mut r = vec![0.0; rows];
                let mut sum = 0.0;
                for k in c * LM_CHUNK..((c + 1) * LM_CHUNK).min(items) {
                    sum += if f(th, k, &mut r) {
                        r.iter().map(|v| v * v).sum()
                    } else {
                        f64::INFINITY
                    };
                }
                sum
            })
            .collect();
        partial.iter().sum()
    };
    let start = cost(&theta);
    if !start.is_finite() {
        return (theta, start, start);
    }
    let mut current = start;
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let steps: Vec<f64> = theta.iter().map(|v| 1e-7 * v.abs().max(1e-2)).collect();
        // J^T J and J^T r, accumulated per block.
        let partial: Vec<(Vec<f64>, Vec<f64>)> = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let (mut jtj, mut jtr) = (vec![0.0; np * np], vec![0.0; np]);
                for item in c * LM_CHUNK..((c + 1) * LM_CHUNK).min(items) {
                    let mut r0 = vec![0.0; rows];
                    if !f(&theta, item, &mut r0) {
                        continue;
                    }
                    let mut jac = vec![0.0; rows * np];
                    let mut th = theta.clone();
                    let mut rk = vec![0.0; rows];
                    let mut ok = true;
                    for k in 0..np {
                        th[k] = theta[k] + steps[k];
                        ok = f(&th, item, &mut rk);
                        th[k] = theta[k];
                        if !ok {
                            break;
                        }
                        for row in 0..rows {
                            jac[row * np + k] = (rk[row] - r0[row]) / steps[k];
                        }
                    }
                    if !ok {
                        continue;
                    }
                    for row in 0..rows {
                        let jr = &jac[row * np..(row + 1) * np];
                        for k in 0..np {
                            jtr[k] += jr[k] * r0[row];
                            for l in 0..np {
                                jtj[k * np + l] += jr[k] * jr[l];
                            }
                        }
                    }
                }
                (jtj, jtr)
            })
            .collect();
        let (mut jtj, mut jtr) = (vec![0.0; np * np], vec![0.0; np]);
        for (a, b) in &partial {
            jtj.iter_mut().zip(a).for_each(|(x, y)| *x += y);
            jtr.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
        let scale = (0..np).map(|k| jtj[k * np + k]).fold(0.0, f64::max);
        let mut improved = false;
        while lambda < 1e8 {
            let mut sys = jtj.clone();
            for k in 0..np {
                sys[k * np + k] += lambda * jtj[k * np + k] + 1e-12 * scale;
            }
            let mut delta: Vec<f64> = jtr.iter().map(|v| -v).collect();
            if pwa_core::dense::solve(np, 1, &sys, &mut delta).is_ok() {
                let cand: Vec<f64> = theta.iter().zip(&delta).map(|(a, b)| a + b).collect();
                let c = cost(&cand);
                if c < current {
                    let rel = (current - c) / current;
                    theta = cand;
                    current = c;
                    lambda = (lambda / 10.0).max(1e-9);
                    improved = rel > 1e-10;
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (theta, start, current)
}

/// q < n: refits mode i by minimizing the sum over its kept observations of the projected
/// window misfit ([`window_residual`]; Levenberg-Marquardt from `m`, forward-difference
/// Jacobian). With white output noise the expected misfit of a window is
/// `sigma^2 (q (w + 1) - n)` for every model, so the true mode minimizes its expectation (no
/// errors-in-variables bias, unlike a regression on estimated states). None when it does not
/// lower the misfit or has too few observations.
fn prediction_error_refit(
    d: &RefitData<'_>,
    m: &SubspaceFit,
    i: usize,
    labels: &[Option<usize>],
    use_obs: &[bool],
) -> Result<Option<SubspaceFit>, IdentError> {
    let (n, p, q) = (m.a.nrows(), m.b.ncols(), m.c.nrows());
    let dims = (n, p, q);
    let rows = q * (d.window + 1);
    // A label describes the window t ..= t + w and changes about w / 2 samples before the mode
    // does, so the windows within w / 2 + 1 observations of a change of label hold the switch:
    // left out.
    let margin = d.window / 2 + 1;
    let obs = d.observations;
    let sel: Vec<(usize, usize)> = (0..labels.len())
        .filter(|&o| {
            let (tr, t) = obs[o];
            labels[o] == Some(i)
                && use_obs[o]
                && (o.saturating_sub(margin)..(o + margin + 1).min(obs.len()))
                    .all(|k| obs[k].0 != tr || labels[k] == Some(i))
                && o >= margin
                && obs[o - margin] == (tr, t.wrapping_sub(margin))
        })
        .map(|o| obs[o])
        .collect();
    let theta = flatten(m);
    if sel.len() < 4 * theta.len() {
        return Ok(None);
    }
    let (theta, start, current) = levenberg_marquardt(theta, sel.len(), rows, |th, k, out| {
        let (tr, t) = sel[k];
        let (u, y) = d.trials[tr];
        window_residual(th, dims, d.weights, d.window, u, y, t, out)
    });
    if current < start {
        Ok(Some(unflatten(&theta, m)))
    } else {
        Ok(None)
    }
}

/// Refits the modes (common basis) on their assigned observations and picks the partition's
/// training samples; see the module documentation.
pub(crate) fn refit_and_label(
    d: &RefitData<'_>,
    mut modes: Vec<SubspaceFit>,
    labels: &[Option<usize>],
    output_coordinates: &[bool],
    config: &SsConfig,
) -> Result<RefitOutcome, IdentError> {
    let s = modes.len();
    let acceptance = config.refit_acceptance;
    let mut refitted = vec![false; s];
    let iterations = if config.refit {
        match config.refit_samples {
            RefitSamples::All | RefitSamples::Unswitched => 1,
            _ => config.refit_iterations.max(1),
        }
    } else {
        0
    };
    let mut labels: Vec<Option<usize>> = labels.to_vec();
    let assigned = labels.clone();
    for it in 0..iterations {
        if it > 0 && config.reassign {
            let all = evaluate_all(d, &modes, &assigned)?;
            reassign(d, &mut labels, &all, config);
        }
        let switch_free = unswitched(d, &labels);
        let (states, resid) = evaluate(d, &modes, &labels)?;
        let kept = trim(&labels, &resid, s, config.trim_factor);
        let use_obs: Vec<bool> = (0..labels.len())
            .map(|o| match config.refit_samples {
                RefitSamples::All => labels[o].is_some(),
                RefitSamples::Trimmed => kept[o],
                RefitSamples::Unswitched => switch_free[o],
                RefitSamples::TrimmedUnswitched => kept[o] && switch_free[o],
            })
            .collect();
        for i in 0..s {
            let Some(new) = refit_mode(
                d,
                &modes[i],
                i,
                &labels,
                &use_obs,
                &states,
                output_coordinates[i],
                config.refit_estimator,
                config.prediction_error_refit,
            )?
            else {
                continue;
            };
            // Keep the refit only if it explains the mode's kept observations better (median
            // loss): with a single output the states are window estimates whose errors can
            // bias the state regression. The IV refit in output coordinates by
            // `refit_acceptance` (it can lose that comparison to a fit shrunken toward zero).
            let iv_direct = config.refit_estimator == RefitEstimator::InstrumentalVariables
                && output_coordinates[i]
                && new.c.nrows() == new.a.nrows();
            // The fit the median-loss test judges (None: accepted without it; judged a
            // failure when the least-squares refit cannot be computed).
            let least_squares;
            let judged: Option<Option<&SubspaceFit>> = match (iv_direct, acceptance) {
                (true, RefitAcceptance::Always) => None,
                (true, RefitAcceptance::LeastSquaresMedianLoss) => {
                    least_squares = refit_mode(
                        d,
                        &modes[i],
                        i,
                        &labels,
                        &use_obs,
                        &states,
                        true,
                        RefitEstimator::LeastSquares,
                        config.prediction_error_refit,
                    )?;
                    Some(least_squares.as_ref())
                }
                _ => Some(Some(&new)),
            };
            let accept = match judged {
                None => true,
                Some(None) => false,
                Some(Some(fit)) => {
                    median_kept_loss(d, fit, i, &labels, &use_obs)?
                        <= median_kept_loss(d, &modes[i], i, &labels, &use_obs)?
                }
            };
            if accept {
                modes[i] = new;
                refitted[i] = true;
            }
        }
    }
    if iterations > 0 && config.reassign {
        let all = evaluate_all(d, &modes, &assigned)?;
        reassign(d, &mut labels, &all, config);
    }
    let (_, resid) = evaluate(d, &modes, &labels)?;
    let kept = trim(&labels, &resid, s, config.trim_factor);
    let obs = d.observations;
    // Confidence of each label: how much worse the next-best mode explains the observation,
    // in units of the label's median residual, capped at 1 (see `confidence_scale`).
    let all = evaluate_all(d, &modes, &labels)?;
    let medians = median_per_mode(&labels, &resid, s);
    let confidence: Vec<f64> = (0..labels.len())
        .map(|o| {
            let (Some(l), true) = (labels[o], config.confidence_weights && s > 1) else {
                return 1.0;
            };
            let other = (0..s)
                .filter(|&i| i != l)
                .map(|i| all[i][o])
                .fold(f64::INFINITY, f64::min);
            let margin = (other - resid[o]) / (config.confidence_scale * medians[l]);
            if margin.is_nan() {
                0.0
            } else {
                margin.clamp(0.0, 1.0)
            }
        })
        .collect();
    // The label of observation o describes its loss window t ..= t + w: a switch of the
    // labels lies about w / 2 samples before the switch of the modes. For the partition, the
    // state x(t) takes the label of the window that starts `shift = floor(w / 2)` samples
    // earlier (when it is in the same trial).
    let shift = d.window / 2;
    let src: Vec<usize> = (0..labels.len())
        .map(|o| {
            let (tr, t) = obs[o];
            if shift > 0 && o >= shift && obs[o - shift] == (tr, t.wrapping_sub(shift)) {
                o - shift
            } else {
                o
            }
        })
        .collect();
    let plabels: Vec<Option<usize>> = (0..labels.len())
        .map(|o| labels[o].and(labels[src[o]]))
        .collect();
    let pkept: Vec<bool> = (0..labels.len()).map(|o| kept[src[o]]).collect();
    let pconf: Vec<f64> = (0..labels.len()).map(|o| confidence[src[o]]).collect();
    let partition_labels: Vec<Option<usize>> = (0..labels.len())
        .map(|o| {
            let l = plabels[o]?;
            let (tr, t) = obs[o];
            let prev = (o > 0 && obs[o - 1] == (tr, t.wrapping_sub(1))).then(|| o - 1);
            match config.partition_samples {
                PartitionSamples::All => Some(l),
                _ if pkept[o] && config.partition_samples != PartitionSamples::Bracketed => Some(l),
                PartitionSamples::Trimmed => None,
                PartitionSamples::TrimmedRelabelled => (1..=(d.window + 1).min(o)).find_map(|k| {
                    (obs[o - k] == (tr, t.wrapping_sub(k)) && pkept[o - k])
                        .then_some(plabels[o - k])
                        .flatten()
                }),
                PartitionSamples::Bracketed => {
                    let before = prev.filter(|&k| pkept[k]).and_then(|k| plabels[k]);
                    let after = pkept[o].then_some(l);
                    match (before, after) {
                        (Some(a), Some(b)) => (a == b).then_some(a),
                        (a, b) => a.or(b),
                    }
                }
            }
        })
        .collect();
    let partition_weights: Vec<f64> = (0..labels.len())
        .map(|o| {
            let Some(pl) = partition_labels[o] else {
                return 0.0;
            };
            // The confidence of the kept observations that gave the label (the larger one
            // when both bracketing observations agree).
            let (tr, t) = obs[o];
            let mut w: f64 = 0.0;
            if pkept[o] && plabels[o] == Some(pl) {
                w = w.max(pconf[o]);
            }
            if config.partition_samples == PartitionSamples::Bracketed
                && o > 0
                && obs[o - 1] == (tr, t.wrapping_sub(1))
                && pkept[o - 1]
                && plabels[o - 1] == Some(pl)
            {
                w = w.max(pconf[o - 1]);
            }
            if config.partition_samples != PartitionSamples::Bracketed && !pkept[o] {
                w = 1.0;
            }
            w
        })
        .collect();
    let state_labels: Vec<Option<usize>> = partition_labels
        .iter()
        .zip(&plabels)
        .map(|(p, l)| p.or(*l))
        .collect();
    // q < n (modes not in output coordinates): align again at the switches of the final
    // labels, with the refitted modes. The refit of a mode in state form regresses its own
    // states, so its basis is that of the first alignment, which used the selection's eq.-9
    // assignment (many isolated wrong labels) and the selected segments' models; the final
    // labels are contiguous (reassignment) and the models closer to the truth.
    let mut realigned = None;
    if config.realign && s > 1 && output_coordinates.iter().all(|c| !c) {
        let mut counts = vec![0usize; s];
        for l in labels.iter().flatten() {
            counts[*l] += 1;
        }
        let mut aligned = vec![false; s];
        let mut alignment = vec![crate::ss::BasisAlignment::Own; s];
        let mut new = modes.clone();
        crate::ss::align_by_switches(
            d.trials,
            d.observations,
            &labels,
            &mut new,
            &mut aligned,
            &mut alignment,
            &counts,
            d.window,
            true,
        )?;
        if aligned.iter().all(|a| *a) {
            modes = new;
            realigned = Some(alignment);
        }
    }
    let states = if realigned.is_some() {
        best_window_states(d, &modes, &state_labels)?
    } else {
        evaluate(d, &modes, &state_labels)?.0
    };
    let clip = config.trim_factor * medians.iter().copied().fold(0.0, f64::max);
    let mode_losses: Vec<Vec<f64>> = all
        .into_iter()
        .map(|v| v.into_iter().map(|r| r.min(clip)).collect())
        .collect();
    Ok(RefitOutcome {
        realigned,
        mode_losses,
        modes,
        refitted,
        labels,
        kept,
        partition_labels,
        partition_weights,
        states,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::eigenvalue_error;
    use crate::synth::{SsDataSet, SsSpec, ss_data};

    /// Levenberg-Marquardt on a separable exponential fit `y_k = a exp(b x_k) + c` (blocks of
    /// two residuals): it reaches the generating parameters, and its result is the same bit for
    /// bit on one thread and on four (a parallel sum's order depends on rayon's splitting).
    #[test]
    fn levenberg_marquardt_fits_and_is_the_same_on_any_thread_count() {
        let truth = [1.5, -0.7, 0.3];
        let items = 700;
        let xs: Vec<f64> = (0..2 * items)
            .map(|i| i as f64 / (2 * items) as f64 * 3.0)
            .collect();
        let ys: Vec<f64> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| {
                truth[0] * (truth[1] * x).exp() + truth[2] + 1e-3 * (i as f64 * 1.7).sin()
            })
            .collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            pool.install(|| {
                levenberg_marquardt(vec![1.0, -0.2, 0.0], items, 2, |th, k, out| {
                    for (j, o) in out.iter_mut().enumerate() {
                        let i = 2 * k + j;
                        *o = th[0] * (th[1] * xs[i]).exp() + th[2] - ys[i];
                    }
                    true
                })
            })
        };
        let (one, start, cost) = run(1);
        assert!(cost < 1e-3 * start, "cost {cost} from {start}");
        for (got, want) in one.iter().zip(truth) {
            assert!((got - want).abs() < 1e-2, "{one:?} against {truth:?}");
        }
        for threads in [2, 4] {
            let (theta, s2, c2) = run(threads);
            assert_eq!(theta, one, "{threads} threads");
            assert_eq!(
                (s2.to_bits(), c2.to_bits()),
                (start.to_bits(), cost.to_bits())
            );
        }
    }

    /// Runs `f` on `ss_data`'s 2-mode system (10 trials, output noise `noise`, `seed`) with
    /// every training step labelled by its true mode (the steps whose next step is in the same
    /// trial): the data set, the refit's data (window 1, unit weights), the labels, all used.
    fn with_true_labels<R>(
        seed: u64,
        noise: f64,
        f: impl FnOnce(&SsDataSet, &RefitData<'_>, &[Option<usize>], &[bool]) -> R,
    ) -> R {
        let spec = SsSpec {
            trials: 10,
            noise,
            ..SsSpec::default()
        };
        let set = ss_data(&spec, seed).unwrap();
        let trials: Vec<_> = set.train.trials().iter().map(|t| (t.u(), t.y())).collect();
        let mut observations = Vec::new();
        let mut labels = Vec::new();
        for (tr, t) in set.train.trials().iter().enumerate() {
            let m = t.modes().unwrap();
            for (k, &mk) in m.iter().enumerate().take(m.len() - 1) {
                observations.push((tr, k));
                labels.push(Some(mk));
            }
        }
        let weights = vec![1.0; 2];
        let d = RefitData {
            trials: &trials,
            observations: &observations,
            weights: &weights,
            window: 1,
        };
        let use_obs = vec![true; labels.len()];
        f(&set, &d, &labels, &use_obs)
    }

    /// Mode `i` refitted with `estimator` on its labelled steps, from a zero start in output
    /// coordinates (n = q = 2, one input).
    fn refit_true_mode(
        d: &RefitData<'_>,
        i: usize,
        labels: &[Option<usize>],
        use_obs: &[bool],
        estimator: RefitEstimator,
    ) -> SubspaceFit {
        let start = SubspaceFit {
            a: Array2::zeros((2, 2)),
            b: Array2::zeros((2, 1)),
            c: Array2::eye(2),
            d: Array2::zeros((2, 1)),
            g: Array1::zeros(2),
            h: Array1::zeros(2),
            singular_values: Vec::new(),
            block_rows: 0,
            residual_rms: 0.0,
        };
        refit_mode(d, &start, i, labels, use_obs, &[], true, estimator, false)
            .unwrap()
            .expect("enough steps")
    }

    /// Refits every true mode on its true steps with `estimator` (2 % noise); returns the
    /// worst relative eigenvalue error against the truth.
    fn oracle_refit_error(seed: u64, estimator: RefitEstimator) -> f64 {
        with_true_labels(seed, 0.02, |set, d, labels, use_obs| {
            set.truth
                .submodels
                .iter()
                .enumerate()
                .map(|(i, truth)| {
                    let fit = refit_true_mode(d, i, labels, use_obs, estimator);
                    eigenvalue_error(fit.a.view(), truth.a.view()).unwrap()
                })
                .fold(0.0, f64::max)
        })
    }

    /// Errors in variables: at 2 % output noise the least-squares refit on the true labels
    /// shrinks the eigenvalues by more than 2 % (the noisy regressor y(t)); the instrumental-
    /// variable refit recovers them to 1 % (measured: least squares 5.6 / 3.3 %, two-stage
    /// least squares 0.4 / 0.1 % on seeds 0 / 1).
    #[test]
    fn instrumental_refit_removes_the_errors_in_variables_bias() {
        for seed in [0u64, 1] {
            let ls = oracle_refit_error(seed, RefitEstimator::LeastSquares);
            let iv = oracle_refit_error(seed, RefitEstimator::InstrumentalVariables);
            assert!(
                ls > 0.02,
                "seed {seed}: least squares error {ls} (expected > 2 %)"
            );
            assert!(iv <= 0.01, "seed {seed}: instrumental-variable error {iv}");
        }
    }

    /// The acceptance of the IV refit: started from the least-squares fits on the true labels
    /// (shrunken toward zero at 5 % noise, but with the smallest residuals), the default
    /// median-loss test keeps them and the eigenvalues stay biased; `Always` keeps the
    /// two-stage refit and recovers them. Measured (seeds 0 / 1, 10 trials x 200 samples):
    /// see `docs/subspace.md`, "Refit estimator".
    #[test]
    fn accepted_instrumental_refit_removes_the_shrinkage_the_median_test_keeps() {
        for seed in [0u64, 1] {
            with_true_labels(seed, 0.05, |set, d, labels, use_obs| {
                let ls: Vec<SubspaceFit> = (0..2)
                    .map(|i| refit_true_mode(d, i, labels, use_obs, RefitEstimator::LeastSquares))
                    .collect();
                let worst = |modes: &[SubspaceFit]| -> f64 {
                    set.truth
                        .submodels
                        .iter()
                        .zip(modes)
                        .map(|(t, m)| eigenvalue_error(m.a.view(), t.a.view()).unwrap())
                        .fold(0.0, f64::max)
                };
                let run = |acceptance| {
                    let config = SsConfig {
                        reassign: false,
                        refit_iterations: 1,
                        refit_acceptance: acceptance,
                        ..SsConfig::default()
                    };
                    let out =
                        refit_and_label(d, ls.clone(), labels, &[true, true], &config).unwrap();
                    worst(&out.modes)
                };
                let start_error = worst(&ls);
                let median = run(RefitAcceptance::MedianLoss);
                let always = run(RefitAcceptance::Always);
                assert!(
                    start_error > 0.03,
                    "seed {seed}: least squares {start_error}"
                );
                assert!(median > 0.03, "seed {seed}: median-loss test {median}");
                assert!(
                    always < 0.025 && always < 0.5 * start_error,
                    "seed {seed}: always {always}, least squares {start_error}"
                );
            });
        }
    }
}
