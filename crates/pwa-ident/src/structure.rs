//! The number of modes `s` from data: the selection path over `s` (certified cost and bound at
//! every `s`, and the prices of the priced program that reach it), trial-wise held-out
//! validation of the one-step prediction error of the model identified at each `s`, an
//! information criterion, and the choice of `s` by the one-standard-error rule.
//!
//! * Cost path: the loss matrix of the pipeline's candidates on all the data, and
//!   [`pwa_select::selection_path`] on it (eq. 8 at `s = 1..=max`, warm-started, certified).
//! * Validation: the trials are dealt into `K = min(folds, trials)` folds (trial `i` into fold
//!   `i mod K`; a trial is never split). For every fold and every `s` the pipeline identifies
//!   a model on the other folds' trials ([`crate::arx::identify`] or [`crate::identify_ss`],
//!   unchanged) and predicts one step ahead on each held-out trial; a trial's error is its
//!   mean squared one-step error over its sample intervals and outputs, each output divided by
//!   its variance over all the data (so outputs of different scales weigh alike). With a
//!   state-only partition ([`SwitchIntervals::Auto`]), the intervals whose two end states lie in
//!   different regions of the fold model's partition are left out: a guard was crossed between
//!   the samples, no mode describes the interval, and a spurious mode that averages over such
//!   transitions would otherwise score better while fitting the modes worse (the hopper's third
//!   mode, `docs/structure.md`). The error over every interval is reported beside it.
//!   `validation_error(s)` is the mean over trials, `validation_se(s)` the standard error of
//!   that mean (`sd / sqrt(trials)`).
//! * Criterion (BIC): the model identified on all the data at `s`, its one-step residuals
//!   normalized as above, `n ln(RSS / n) + k ln n` with `n` residuals and `k` parameters (the
//!   submodels' entries plus `(s - 1)(d + 1)` for the partition's hyperplanes in dimension `d`).
//! * Choice: `s_best` minimises the validation error; the chosen `s` is the smallest whose
//!   error is at most `validation_error(s_best) + se_factor * validation_se(s_best)` (the
//!   one-standard-error rule with `se_factor = 1`). With one trial there is nothing to hold
//!   out: the documented fallback is the least criterion, with a warning in the path.
//!
//! See `docs/structure.md`.

use std::time::Instant;

use ndarray::Array2;
use pwa_core::{Dataset, PwaModel, Trial};
use pwa_select::{SelectConfig, SelectionPath, selection_path};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::arx::{ArxConfig, ArxReport, identify};
use crate::candidates::fit_candidates;
use crate::loss::loss_matrix;
use crate::ss::{SsConfig, SsLoss, SsReport, identify_ss, ss_candidates};

/// Seconds the branch-and-bound of a validation fit's selection may take (the user's limit
/// when lower): above the true `s` the selection LPs are often fractional, and 5 s (the
/// default) per fit and fold dominated the path (measured in `docs/structure.md`).
pub const VALIDATION_INTEGER_TIME: f64 = 0.5;

/// Which identification pipeline the path runs (its settings; the number of modes in them is
/// replaced by each `s` of the path).
#[derive(Clone, Debug)]
pub enum Pipeline {
    /// Input/output (PWARX) form, [`crate::arx::identify`].
    Arx(ArxConfig),
    /// State-space form, [`crate::identify_ss`].
    Ss(SsConfig),
}

/// The pipeline's report of one identification.
#[derive(Clone, Debug, Serialize)]
pub enum PipelineReport {
    /// Of [`crate::arx::identify`].
    Arx(Box<ArxReport>),
    /// Of [`crate::identify_ss`].
    Ss(Box<SsReport>),
}

impl Pipeline {
    fn with_modes(&self, s: usize) -> Pipeline {
        match self {
            Pipeline::Arx(c) => {
                let mut c = c.clone();
                c.select.modes = s;
                Pipeline::Arx(c)
            }
            Pipeline::Ss(c) => Pipeline::Ss(SsConfig {
                modes: s,
                ..c.clone()
            }),
        }
    }

    /// The settings of the fits on validation folds: the same, with the branch-and-bound of the
    /// selection limited to [`VALIDATION_INTEGER_TIME`] seconds (an unproved integer solution
    /// there changes a held-out error, not a certificate the user sees).
    pub(crate) fn for_validation(self) -> Pipeline {
        match self {
            Pipeline::Arx(mut c) => {
                c.select.integer_time_limit =
                    c.select.integer_time_limit.min(VALIDATION_INTEGER_TIME);
                Pipeline::Arx(c)
            }
            // The state-space pipeline's selection settings are fixed by `SsConfig`.
            p => p,
        }
    }

    /// Identifies a model on `data` with the pipeline, unchanged.
    pub fn identify(&self, data: &Dataset) -> Result<(PwaModel, PipelineReport), IdentError> {
        match self {
            Pipeline::Arx(c) => {
                identify(data, c).map(|(m, r)| (m, PipelineReport::Arx(Box::new(r))))
            }
            Pipeline::Ss(c) => identify_ss(data, c)
                .map(|(m, r)| (PwaModel::StateSpace(m), PipelineReport::Ss(Box::new(r)))),
        }
    }

    /// The settings of the selection step (the path's solver settings).
    fn select_config(&self) -> SelectConfig {
        match self {
            Pipeline::Arx(c) => c.select.clone(),
            Pipeline::Ss(c) => SelectConfig {
                outlier_cost: c.outlier_cost,
                gap_tolerance: c.gap_tolerance,
                solver: c.solver,
                ..SelectConfig::default()
            },
        }
    }

    /// The loss matrix of the pipeline's candidates on all of `data` (as its selection sees
    /// it); `window` is the state-space pipeline's output window (from its report).
    fn loss_matrix(&self, data: &Dataset, window: usize) -> Result<Array2<f64>, IdentError> {
        let matrix = match self {
            Pipeline::Arx(c) => {
                let reg = data.regressors(&c.regressor)?;
                let cands = fit_candidates(reg.matrix.view(), reg.targets.view(), &c.candidates)?;
                check_dense(cands.len(), reg.matrix.nrows(), c.dense_loss_limit)?;
                loss_matrix(&cands, reg.matrix.view(), reg.targets.view(), c.loss)?
            }
            Pipeline::Ss(c) => {
                let (cands, _, _) = ss_candidates(data, c)?;
                let weights = if c.normalize_outputs {
                    pwa_core::estimate::output_weights(data)
                } else {
                    vec![1.0; data.n_outputs()]
                };
                let fits: Vec<_> = cands.into_iter().map(|c| c.fit).collect();
                let loss = SsLoss::new(data, &fits, window, &weights)?;
                check_dense(fits.len(), loss.observations().len(), c.dense_loss_limit)?;
                loss.matrix()
            }
        };
        Ok(matrix)
    }
}

fn check_dense(n: usize, t: usize, limit: usize) -> Result<(), IdentError> {
    if n.saturating_mul(t) > limit {
        return Err(IdentError::InvalidSetting {
            name: "dense_loss_limit",
            reason: format!(
                "the selection path needs the dense loss matrix, {n} candidates x {t} \
                 observations, above the limit of {limit} entries"
            ),
        });
    }
    Ok(())
}

/// Settings of [`modes_path`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StructureConfig {
    /// Largest number of modes on the path (default 8; at least 1, at most the number of
    /// candidates).
    pub max_modes: usize,
    /// Folds of the trial-wise validation (default 5; at least 2): `min(folds, trials)` are used.
    pub folds: usize,
    /// The tolerance of the choice in standard errors of the best validation error (default 1:
    /// the one-standard-error rule; finite, >= 0).
    pub se_factor: f64,
    /// Which held-out sample intervals the validation error scores (default
    /// [`SwitchIntervals::Auto`]).
    pub switch_intervals: SwitchIntervals,
}

/// Which held-out sample intervals the validation error scores: a state-space interval
/// `t -> t + 1` holds a switch when the states estimated at its two ends lie in different regions
/// of the model's partition (with the input `u(t)` the zero-order hold keeps over the interval;
/// see [`interval_errors`]). For a system sampled from continuous time such an interval holds a
/// transition (a guard crossed between the samples) that no mode's dynamics describe, and a
/// spurious mode that averages over transitions lowers its error while fitting the modes worse;
/// for a discrete-time PWA system the interval is its first mode's, like any other.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchIntervals {
    /// Leave out the intervals holding a switch when the partition is on the state only
    /// ([`pwa_core::PartitionDomain::StateOnly`]: guards on the state, the reading of a system
    /// sampled from continuous time), score every interval otherwise. The default.
    #[default]
    Auto,
    /// Leave out the intervals holding a switch of any state-space partition.
    Exclude,
    /// Score every interval.
    Include,
}

impl Default for StructureConfig {
    fn default() -> Self {
        Self {
            max_modes: 8,
            folds: 5,
            se_factor: 1.0,
            switch_intervals: SwitchIntervals::Auto,
        }
    }
}

impl StructureConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), IdentError> {
        if self.max_modes == 0 {
            return Err(IdentError::InvalidSetting {
                name: "max_modes",
                reason: "must be at least 1, got 0".into(),
            });
        }
        if self.folds < 2 {
            return Err(IdentError::InvalidSetting {
                name: "folds",
                reason: format!("must be at least 2, got {}", self.folds),
            });
        }
        if !(self.se_factor.is_finite() && self.se_factor >= 0.0) {
            return Err(IdentError::InvalidSetting {
                name: "se_factor",
                reason: format!("must be finite and >= 0, got {}", self.se_factor),
            });
        }
        Ok(())
    }
}

/// How the suggested `s` was chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChoiceRule {
    /// The smallest `s` within `se_factor` standard errors of the least validation error.
    OneStandardError,
    /// The least information criterion (one trial: nothing to hold out).
    Criterion,
}

/// One `s` of a [`ModesPath`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModesPoint {
    /// The number of modes `s` asked for.
    pub modes: usize,
    /// The certified cost `C(s)` of the selection (eq. 8) on all the data.
    pub cost: f64,
    /// Its proved lower bound.
    pub bound: f64,
    /// Prices `lambda` per mode at which the priced selection reaches `s` (see
    /// [`pwa_select::PathPoint::lambda_range`]); `None` when none does.
    pub lambda_range: Option<(f64, f64)>,
    /// Modes of the model identified on all the data at `s` (fewer when a selected submodel
    /// explains nothing, more when a PWARX mode was split into convex pieces,
    /// `ArxConfig::max_region_splits`); `None` when that identification failed.
    pub fitted_modes: Option<usize>,
    /// Normalized one-step mean squared error of that model on all the data.
    pub training_error: Option<f64>,
    /// Its information criterion (BIC, see the module docs).
    pub criterion: Option<f64>,
    /// Mean held-out error over the trials (each trial's over its sample intervals without a
    /// switch of the fold model's partition); `None` with one trial or when a fold's fit failed.
    pub validation_error: Option<f64>,
    /// Standard error of `validation_error`.
    pub validation_se: Option<f64>,
    /// Per trial, its held-out error (empty with one trial).
    #[serde(default)]
    pub trial_errors: Vec<Option<f64>>,
    /// The mean held-out error over every sample interval, switches included (not used for
    /// the choice; reported beside it).
    #[serde(default)]
    pub all_intervals_error: Option<f64>,
    /// Standard error of `all_intervals_error`.
    #[serde(default)]
    pub all_intervals_se: Option<f64>,
    /// Held-out sample intervals left out of `validation_error` because they hold a switch of
    /// the fold model's partition (0 for PWARX).
    #[serde(default)]
    pub switch_intervals: usize,
    /// Why identifications at this `s` failed (fold, error), if any did.
    pub failures: Vec<String>,
}

/// The path over the number of modes, with the suggested `s`.
#[derive(Clone, Debug, Serialize)]
pub struct ModesPath {
    /// One point per `s = 1..=max_modes`.
    pub points: Vec<ModesPoint>,
    /// The suggested number of modes.
    pub chosen: usize,
    /// How it was chosen.
    pub rule: ChoiceRule,
    /// Folds of the validation (0 with one trial).
    pub folds: usize,
    /// Candidates of the selection on all the data.
    pub n_candidates: usize,
    /// The settings.
    pub config: StructureConfig,
    /// What the user should know (e.g. the one-trial fallback).
    pub warnings: Vec<String>,
    /// Seconds of the selection path on all the data.
    pub selection_seconds: f64,
    /// Seconds of the whole path (every fit).
    pub seconds: f64,
}

/// The path and the model identified on all the data at the chosen `s`, with its report.
pub struct ModesChoice {
    /// The path.
    pub path: ModesPath,
    /// The model at `path.chosen`.
    pub model: PwaModel,
    /// Its pipeline report.
    pub report: PipelineReport,
}

/// Per output, the variance of the outputs over all samples of `data` (1 where it is 0).
pub(crate) fn output_variances(data: &Dataset) -> Vec<f64> {
    let q = data.n_outputs();
    let (mut sum, mut sq, mut n) = (vec![0.0; q], vec![0.0; q], 0usize);
    for tr in data.trials() {
        for row in tr.y().outer_iter() {
            for (j, &v) in row.iter().enumerate() {
                sum[j] += v;
                sq[j] += v * v;
            }
            n += 1;
        }
    }
    (0..q)
        .map(|j| {
            let m = sum[j] / n.max(1) as f64;
            let v = sq[j] / n.max(1) as f64 - m * m;
            if v > 0.0 && v.is_finite() { v } else { 1.0 }
        })
        .collect()
}

/// Sum of normalized squared one-step errors of `model` on `data` and their count; `None` when
/// a prediction is not finite or there is nothing to predict.
pub(crate) fn one_step_sse(model: &PwaModel, data: &Dataset, var: &[f64]) -> Option<(f64, usize)> {
    let pred = model.predict_one_step(data).ok()?;
    let mut sse = 0.0;
    for (p, t) in pred.outputs.outer_iter().zip(pred.targets.outer_iter()) {
        for (j, (a, b)) in p.iter().zip(t.iter()).enumerate() {
            sse += (a - b) * (a - b) / var[j];
        }
    }
    let n = pred.outputs.len();
    (n > 0 && sse.is_finite()).then_some((sse, n))
}

/// Parameters of `model`: submodel entries plus `(s - 1)(d + 1)` for the partition.
pub(crate) fn parameters(model: &PwaModel) -> usize {
    let s = model.n_modes();
    let (per_mode, d) = match model {
        PwaModel::Arx(m) => (m.submodels[0].theta().len(), m.regressor_dim()),
        PwaModel::StateSpace(m) => {
            let (n, p, q) = (m.n_states(), m.n_inputs(), m.n_outputs());
            ((n + q) * (n + p + 1), m.partition.dim())
        }
    };
    s * per_mode + s.saturating_sub(1) * (d + 1)
}

/// Normalized squared one-step errors of `model` on the one trial `one`, per predicted sample
/// interval `t -> t + 1` (summed over the outputs, each divided by its variance `var`), and
/// whether the interval holds a switch of the model's partition that `switches` leaves out.
///
/// A state-space interval holds a switch when the region of the state estimated at `t` and
/// that of the state estimated at `t + 1` from the measured outputs, both with the input
/// `u(t)` that the zero-order hold keeps over the interval, differ: the trajectory crossed a
/// boundary of the model's partition inside the interval, where no single mode's dynamics
/// describe it. PWARX intervals never do (the regressor `r(t)` decides the mode of `y(t)`).
/// `None` when a prediction or a state estimate is not finite or there is nothing to predict.
pub(crate) fn interval_errors(
    model: &PwaModel,
    one: &Dataset,
    var: &[f64],
    switches: SwitchIntervals,
) -> Option<Vec<(f64, bool)>> {
    let pred = model.predict_one_step(one).ok()?;
    let mut rows: Vec<(f64, bool)> = pred
        .outputs
        .outer_iter()
        .zip(pred.targets.outer_iter())
        .map(|(p, t)| {
            let e = p
                .iter()
                .zip(t.iter())
                .enumerate()
                .map(|(j, (a, b))| (a - b) * (a - b) / var[j])
                .sum::<f64>();
            (e, false)
        })
        .collect();
    if let PwaModel::StateSpace(m) = model
        && match switches {
            SwitchIntervals::Auto => m.partition_domain == pwa_core::PartitionDomain::StateOnly,
            SwitchIntervals::Exclude => true,
            SwitchIntervals::Include => false,
        }
    {
        let w = m
            .estimate_window
            .unwrap_or_else(|| pwa_core::min_window(m.n_states(), m.n_outputs()));
        let obs = m
            .observers(w, &pwa_core::estimate::output_weights(one))
            .ok()?;
        for (row, &(k, t1)) in rows.iter_mut().zip(&pred.origin) {
            let tr = &one.trials()[k];
            let (u, y) = (tr.u(), tr.y());
            let t = t1 - 1;
            let (here, _) = m.estimate_state(&obs, u, y, t + 1 - w, t).ok()?;
            let (_, next) = m.estimate_state(&obs, u, y, t1 + 1 - w, t1).ok()?;
            row.1 = m.mode(next.view(), u.row(t)) != here;
        }
    }
    let finite = !rows.is_empty() && rows.iter().all(|r| r.0.is_finite());
    finite.then_some(rows)
}

/// Trial-wise held-out one-step errors of one pipeline over its folds (see [`held_out_errors`]).
pub(crate) struct HeldOut {
    /// Per trial: the mean normalized squared one-step error over the sample intervals that
    /// hold no switch of the fold model's partition (the validation error of the choice);
    /// `None` where the fold's fit failed, a prediction is not finite, or every interval
    /// switches.
    pub errors: Vec<Option<f64>>,
    /// Per trial: the same over every interval (switches included), reported beside it.
    pub all_intervals: Vec<Option<f64>>,
    /// Held-out intervals left out of `errors` because they hold a switch.
    pub switch_intervals: usize,
    /// Why fits or predictions failed (fold, reason).
    pub failures: Vec<String>,
}

/// Trial-wise held-out one-step errors of `pipeline` over `k` folds (trial `i` in fold
/// `i mod k`; never split): per held-out trial, under the model identified on the other folds'
/// trials, its mean normalized squared one-step error over the sample intervals without a
/// switch of that model's partition that `switches` leaves out ([`interval_errors`]), and over
/// all of its intervals.
pub(crate) fn held_out_errors(
    data: &Dataset,
    k: usize,
    pipeline: &Pipeline,
    var: &[f64],
    switches: SwitchIntervals,
) -> Result<HeldOut, IdentError> {
    let trials = data.trials();
    let q = var.len().max(1) as f64;
    let mut out = HeldOut {
        errors: vec![None; trials.len()],
        all_intervals: vec![None; trials.len()],
        switch_intervals: 0,
        failures: Vec::new(),
    };
    for fold in 0..k {
        let train: Vec<Trial> = (0..trials.len())
            .filter(|i| i % k != fold)
            .map(|i| trials[i].clone())
            .collect();
        let train = Dataset::new(train)?;
        match pipeline.identify(&train) {
            Ok((model, _)) => {
                for i in (0..trials.len()).filter(|i| i % k == fold) {
                    let one = Dataset::new(vec![trials[i].clone()])?;
                    let Some(rows) = interval_errors(&model, &one, var, switches) else {
                        out.failures
                            .push(format!("fold {fold}: no finite prediction of trial {i}"));
                        continue;
                    };
                    let total: f64 = rows.iter().map(|r| r.0).sum();
                    out.all_intervals[i] = Some(total / (rows.len() as f64 * q));
                    let kept: Vec<f64> = rows.iter().filter(|r| !r.1).map(|r| r.0).collect();
                    out.switch_intervals += rows.len() - kept.len();
                    if kept.is_empty() {
                        out.failures.push(format!(
                            "fold {fold}: every interval of trial {i} holds a switch"
                        ));
                    } else {
                        out.errors[i] = Some(kept.iter().sum::<f64>() / (kept.len() as f64 * q));
                    }
                }
            }
            Err(e) => out.failures.push(format!("fold {fold}: {e}")),
        }
    }
    Ok(out)
}

/// Mean of per-trial errors and its standard error `sd / sqrt(n)`; `None` when an error is
/// missing or there are fewer than two.
pub(crate) fn mean_se(errs: &[Option<f64>]) -> (Option<f64>, Option<f64>) {
    let Some(e) = errs.iter().copied().collect::<Option<Vec<f64>>>() else {
        return (None, None);
    };
    if e.len() < 2 {
        return (None, None);
    }
    let n = e.len() as f64;
    let mean = e.iter().sum::<f64>() / n;
    let var = e.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
    (Some(mean), Some((var / n).sqrt()))
}

/// The path over `s = 1..=config.max_modes` for `data` with `pipeline` (see the module docs).
///
/// Errors: invalid settings, `max_modes` above the number of candidates, and those of the
/// pipeline on all the data (a failure on a validation fold is recorded in the point instead).
pub fn modes_path(
    data: &Dataset,
    pipeline: &Pipeline,
    config: &StructureConfig,
) -> Result<ModesChoice, IdentError> {
    let start = Instant::now();
    config.validate()?;
    let var = output_variances(data);
    let max = config.max_modes;
    // Fits on all the data (the criterion, and the model returned). The first checks the
    // settings and the data (its errors are the caller's) and gives the state-space window.
    let mut full: Vec<Option<(PwaModel, PipelineReport)>> = Vec::with_capacity(max);
    let mut failures: Vec<Vec<String>> = vec![Vec::new(); max];
    let first = pipeline.with_modes(1).identify(data)?;
    let window = match &first.1 {
        PipelineReport::Ss(r) => r.window,
        PipelineReport::Arx(_) => 0,
    };
    full.push(Some(first));
    let loss = pipeline.loss_matrix(data, window)?;
    let n_candidates = loss.nrows();
    if max > n_candidates {
        return Err(IdentError::InvalidSetting {
            name: "max_modes",
            reason: format!("{max} modes asked for, but there are only {n_candidates} candidates"),
        });
    }
    for s in 2..=max {
        match pipeline.with_modes(s).identify(data) {
            Ok(fit) => full.push(Some(fit)),
            Err(e) => {
                failures[s - 1].push(format!("all data: {e}"));
                full.push(None);
            }
        }
    }
    let t0 = Instant::now();
    let sel_path: SelectionPath = selection_path(loss.view(), &pipeline.select_config(), max)?;
    let selection_seconds = t0.elapsed().as_secs_f64();
    drop(loss);

    // Held-out validation, trial-wise.
    let trials = data.trials();
    let k = config.folds.min(trials.len());
    let mut warnings = Vec::new();
    let mut held: Vec<Option<HeldOut>> = (0..max).map(|_| None).collect();
    if trials.len() < 2 {
        warnings.push(
            "one trial: no trial-wise validation is possible (trials are never split); s is \
             chosen by the information criterion (BIC) instead"
                .to_string(),
        );
    } else {
        for s in 1..=max {
            let mut h = held_out_errors(
                data,
                k,
                &pipeline.with_modes(s).for_validation(),
                &var,
                config.switch_intervals,
            )?;
            failures[s - 1].append(&mut h.failures);
            held[s - 1] = Some(h);
        }
    }

    let mut points = Vec::with_capacity(max);
    for s in 1..=max {
        let p = &sel_path.points[s - 1];
        let (fitted_modes, training_error, criterion) = match &full[s - 1] {
            Some((model, _)) => match one_step_sse(model, data, &var) {
                Some((rss, n)) => {
                    let nf = n as f64;
                    let bic = nf * (rss / nf).max(f64::MIN_POSITIVE).ln()
                        + parameters(model) as f64 * nf.ln();
                    (Some(model.n_modes()), Some(rss / nf), Some(bic))
                }
                None => (Some(model.n_modes()), None, None),
            },
            None => (None, None, None),
        };
        let h = held[s - 1].take();
        let (validation_error, validation_se) =
            h.as_ref().map_or((None, None), |h| mean_se(&h.errors));
        let (all_intervals_error, all_intervals_se) = h
            .as_ref()
            .map_or((None, None), |h| mean_se(&h.all_intervals));
        let switch_intervals = h.as_ref().map_or(0, |h| h.switch_intervals);
        let trial_errors = h.map_or_else(Vec::new, |h| h.errors);
        points.push(ModesPoint {
            modes: s,
            cost: p.selection.integer_cost,
            bound: p.bound,
            lambda_range: p.lambda_range,
            fitted_modes,
            training_error,
            criterion,
            validation_error,
            validation_se,
            trial_errors,
            all_intervals_error,
            all_intervals_se,
            switch_intervals,
            failures: std::mem::take(&mut failures[s - 1]),
        });
    }
    let (chosen, rule) = choose(&points, config.se_factor)?;
    let (model, report) = full[chosen - 1]
        .take()
        .ok_or_else(|| IdentError::Unidentifiable {
            reason: format!("the identification on all the data failed at the chosen s = {chosen}"),
        })?;
    let path = ModesPath {
        points,
        chosen,
        rule,
        folds: if trials.len() < 2 { 0 } else { k },
        n_candidates,
        config: config.clone(),
        warnings,
        selection_seconds,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok(ModesChoice {
        path,
        model,
        report,
    })
}

/// The suggested `s`: the one-standard-error rule on the validation errors, or (none
/// available) the least criterion.
fn choose(points: &[ModesPoint], se_factor: f64) -> Result<(usize, ChoiceRule), IdentError> {
    let scores: Vec<Score> = points
        .iter()
        .map(|p| Score {
            error: p.validation_error,
            se: p.validation_se,
            fitted: p.fitted_modes.is_some(),
            criterion: p.criterion,
        })
        .collect();
    one_standard_error(&scores, se_factor)
        .map(|(i, rule)| (points[i].modes, rule))
        .ok_or_else(|| IdentError::Unidentifiable {
            reason: "no s of the path gave a model with finite one-step predictions".into(),
        })
}

/// What the choice of [`one_standard_error`] reads of one candidate (an `s`, or an order).
pub(crate) struct Score {
    /// Held-out error and its standard error.
    pub error: Option<f64>,
    /// Standard error of `error`.
    pub se: Option<f64>,
    /// Whether the fit on all the data succeeded.
    pub fitted: bool,
    /// Information criterion of that fit.
    pub criterion: Option<f64>,
}

/// The index of the first candidate (the simplest first) whose held-out error is within
/// `se_factor` standard errors of the least, among those fitted on all the data; when no
/// candidate has a held-out error, the least criterion. `None` when neither exists.
pub(crate) fn one_standard_error(scores: &[Score], se_factor: f64) -> Option<(usize, ChoiceRule)> {
    let best = scores
        .iter()
        .filter_map(|p| Some((p.error?, p.se?)))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    if let Some((err, se)) = best {
        let limit = err + se_factor * se;
        if let Some(i) = scores
            .iter()
            .position(|p| p.error.is_some_and(|e| e <= limit) && p.fitted)
        {
            return Some((i, ChoiceRule::OneStandardError));
        }
    }
    scores
        .iter()
        .enumerate()
        .filter_map(|(i, p)| Some((p.criterion?, i)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, i)| (i, ChoiceRule::Criterion))
}

/// A seeded PWARX data set for the structure benchmark and tests: `modes` regions of the input
/// `u(t-1)` (uniform on [-1, 1], so the region shares are exact in expectation), one of share
/// `smallest` and the others unequal, in a random order; submodels `y(t) = a y(t-1) + b u(t-1)
/// + c + e` with `|a| <= 0.8`, `|b|` in [0.5, 1.5], `c` in [-1, 1], pairwise at least 0.4 apart
/// (max norm); Gaussian `e` of standard deviation `noise` times that of the noise-free output.
/// Regressor `na = 1, nb = 0, nk = 1`. Returns the data (true modes attached).
pub fn structure_arx_data(
    modes: usize,
    smallest: f64,
    noise: f64,
    trials: usize,
    samples: usize,
    seed: u64,
) -> Result<Dataset, IdentError> {
    if modes == 0 || !(smallest > 0.0 && smallest * modes as f64 <= 1.0) {
        return Err(IdentError::InvalidSetting {
            name: "smallest",
            reason: format!("need modes >= 1 and 0 < smallest <= 1 / modes, got {smallest}"),
        });
    }
    if !(noise.is_finite() && noise >= 0.0) || trials == 0 || samples < 2 {
        return Err(IdentError::InvalidSetting {
            name: "noise",
            reason: "need finite noise >= 0, trials >= 1, samples >= 2".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Shares: one `smallest`, the rest in proportion to U(1, 3) weights.
    let mut shares = vec![smallest];
    if modes > 1 {
        let w: Vec<f64> = (1..modes).map(|_| rng.random_range(1.0..3.0)).collect();
        let total: f64 = w.iter().sum();
        shares.extend(w.iter().map(|x| x / total * (1.0 - smallest)));
    }
    // Random order of the regions along u.
    for i in (1..modes).rev() {
        let j = rng.random_range(0..=i);
        shares.swap(i, j);
    }
    let mut edges = vec![-1.0];
    for sh in &shares {
        edges.push(edges.last().copied().unwrap_or(-1.0) + 2.0 * sh);
    }
    let mut thetas: Vec<[f64; 3]> = Vec::new();
    while thetas.len() < modes {
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let th = [
            rng.random_range(-0.8..0.8),
            sign * rng.random_range(0.5..1.5),
            rng.random_range(-1.0..1.0),
        ];
        let far = thetas.iter().all(|o| {
            o.iter()
                .zip(&th)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
                >= 0.4
        });
        if far {
            thetas.push(th);
        }
    }
    let region = |u: f64| edges[1..].iter().position(|&e| u < e).unwrap_or(modes - 1);
    let simulate = |sigma: f64, stream: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        (0..trials)
            .map(|_| {
                let mut u = Array2::zeros((samples, 1));
                let mut y = Array2::zeros((samples, 1));
                let mut m = vec![0usize; samples];
                u[(0, 0)] = rng.random_range(-1.0..1.0);
                m[0] = region(0.0);
                for t in 1..samples {
                    let i = region(u[(t - 1, 0)]);
                    let th = thetas[i];
                    let e: f64 = StandardNormal.sample(&mut rng);
                    y[(t, 0)] = th[0] * y[(t - 1, 0)] + th[1] * u[(t - 1, 0)] + th[2] + sigma * e;
                    u[(t, 0)] = rng.random_range(-1.0..1.0);
                    m[t] = i;
                }
                (u, y, m)
            })
            .collect::<Vec<_>>()
    };
    let pilot = simulate(0.0, 1);
    let all: Vec<f64> = pilot.iter().flat_map(|t| t.1.iter().copied()).collect();
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let sd = (all.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / all.len() as f64).sqrt();
    let ts = simulate(noise * sd, 1)
        .into_iter()
        .map(|(u, y, m)| Trial::new(u, y, 1.0, Some(m)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Dataset::new(ts)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, array};
    use pwa_core::{Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel};

    /// Two modes with the same dynamics `x+ = x / 2`, `y = x`, split at `x = 0` (state only): the
    /// interval from 0.5 to -0.5 crosses the boundary, the others do not.
    #[test]
    fn an_interval_whose_end_points_lie_in_two_regions_holds_a_switch() {
        let sub = StateSpaceSubmodel::new(
            array![[0.5]],
            array![[0.0]],
            array![[1.0]],
            array![[0.0]],
            Array1::zeros(1),
            Array1::zeros(1),
        )
        .unwrap();
        let partition = Partition::new(array![[1.0], [-1.0]], array![0.0, 0.0]).unwrap();
        let m = PwaStateSpaceModel::new(
            vec![sub.clone(), sub],
            partition,
            PartitionDomain::StateOnly,
        )
        .unwrap();
        let y = array![[1.0], [0.5], [-0.5], [-0.25]];
        let trial = Trial::new(Array2::zeros((4, 1)), y, 1.0, None).unwrap();
        let one = Dataset::new(vec![trial]).unwrap();
        let flags = |m: &PwaStateSpaceModel, switches| {
            interval_errors(&PwaModel::StateSpace(m.clone()), &one, &[1.0], switches).unwrap()
        };
        let rows = flags(&m, SwitchIntervals::Auto);
        let switches: Vec<bool> = rows.iter().map(|r| r.1).collect();
        assert_eq!(switches, [false, true, false]);
        assert!(rows[0].0 < 1e-24 && rows[2].0 < 1e-24);
        assert!((rows[1].0 - 0.75 * 0.75).abs() < 1e-12);
        // Left in when asked to, and by default on an [x; u] partition.
        assert!(flags(&m, SwitchIntervals::Include).iter().all(|r| !r.1));
        let mut xu = m;
        xu.partition = Partition::new(array![[1.0, 0.0], [-1.0, 0.0]], array![0.0, 0.0]).unwrap();
        xu.partition_domain = PartitionDomain::StateInput;
        assert!(flags(&xu, SwitchIntervals::Auto).iter().all(|r| !r.1));
        let ex: Vec<bool> = flags(&xu, SwitchIntervals::Exclude)
            .iter()
            .map(|r| r.1)
            .collect();
        assert_eq!(ex, [false, true, false]);
    }
}
