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

/// The trials and observations the refit works on.
pub(crate) struct RefitData<'a> {
    pub trials: &'a [(ArrayView2<'a, f64>, ArrayView2<'a, f64>)],
    pub observations: &'a [(usize, usize)],
    pub weights: &'a [f64],
    pub window: usize,
}

/// What the refit produced.
pub(crate) struct RefitOutcome {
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
        .map(|v| {
            if v.is_empty() {
                return f64::MIN_POSITIVE;
            }
            v.sort_by(f64::total_cmp);
            v[v.len() / 2].max(f64::MIN_POSITIVE)
        })
        .collect()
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
        .map(|v| {
            if v.is_empty() {
                return f64::INFINITY;
            }
            v.sort_by(f64::total_cmp);
            let med = v[v.len() / 2];
            factor * med + 1e-9 * v[v.len() - 1]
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
    if v.is_empty() {
        return Ok(f64::INFINITY);
    }
    v.sort_by(f64::total_cmp);
    Ok(v[v.len() / 2])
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
            )?
            else {
                continue;
            };
            // Keep the refit only if it explains the mode's kept observations better (median
            // loss): with a single output the states are window estimates whose errors can
            // bias the state regression.
            if median_kept_loss(d, &new, i, &labels, &use_obs)?
                <= median_kept_loss(d, &modes[i], i, &labels, &use_obs)?
            {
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
    let (states, _) = evaluate(d, &modes, &state_labels)?;
    let clip = config.trim_factor * medians.iter().copied().fold(0.0, f64::max);
    let mode_losses: Vec<Vec<f64>> = all
        .into_iter()
        .map(|v| v.into_iter().map(|r| r.min(clip)).collect())
        .collect();
    Ok(RefitOutcome {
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
    use crate::synth::{SsSpec, ss_data};

    /// Refits every true mode on its true steps (those whose next step is in the same mode)
    /// with `estimator`; returns the worst relative eigenvalue error against the truth.
    fn oracle_refit_error(seed: u64, estimator: RefitEstimator) -> f64 {
        let spec = SsSpec {
            trials: 10,
            noise: 0.02,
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
        let mut worst = 0.0f64;
        for (i, truth) in set.truth.submodels.iter().enumerate() {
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
            let fit = refit_mode(&d, &start, i, &labels, &use_obs, &[], true, estimator)
                .unwrap()
                .expect("enough steps");
            worst = worst.max(eigenvalue_error(fit.a.view(), truth.a.view()).unwrap());
        }
        worst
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
}
