//! The number of modes `s` from data: the selection path over `s` (certified cost and bound at
//! every `s`, and the prices of the priced program that reach it), trial-wise held-out
//! validation of the one-step prediction error of the model identified at each `s`, an
//! information criterion, and the choice of `s` by the one-standard-error rule.
//!
//! * Cost path: the loss matrix of the pipeline's candidates on all the data, and
//!   [`pwa_select::selection_path`] on it (eq. 8 at `s = 1..=max`, warm-started, certified).
//! * Validation: the trials are dealt into `K = min(folds, trials)` folds (trial `i` into fold
//!   `i mod K`; a trial is never split). For every fold and every `s` a model is identified on
//!   the other folds' trials only and predicts one step ahead on each held-out trial. PWARX:
//!   per fold, the regressors, candidates and loss matrix of its training trials once, one
//!   warm-started selection path over `s` ([`PathSolver`]), and for each `s` the stages of
//!   [`crate::arx::identify`] after the selection on that path's selection (the pipeline's
//!   own code); state space: [`crate::identify_ss`] per fold and `s`, unchanged. The
//!   validation stops early once the choice has settled ([`StructureConfig::patience`]).
//!   A trial's error is its
//!   mean squared one-step error over its sample intervals and outputs, each output divided by
//!   its variance over all the data (so outputs of different scales weigh alike). With a
//!   state-only partition ([`SwitchIntervals::Auto`]), the intervals whose two end states lie in
//!   different regions of the fold model's partition are left out: a guard was crossed between
//!   the samples, no mode describes the interval, and a spurious mode that averages over such
//!   transitions would otherwise score better while fitting the modes worse (the hopper's third
//!   mode, `docs/structure.md`). The error over every interval is reported beside it.
//!   `validation_error(s)` is the mean over trials, `validation_se(s)` the standard error of
//!   that mean (`sd / sqrt(trials)`).
//! * Criterion (BIC): the model identified on all the data at `s` (at `s = 1` and the chosen
//!   `s`, or every `s` with [`StructureConfig::fit_every_s`] or one trial), its one-step residuals
//!   normalized as above, `n ln(RSS / n) + k ln n` with `n` residuals and `k` parameters (the
//!   submodels' entries plus `(s - 1)(d + 1)` for the partition's hyperplanes in dimension `d`).
//! * Choice: `s_best` minimises the validation error; the chosen `s` is the smallest whose
//!   error is at most `validation_error(s_best) + se_factor * SE` (the one-standard-error rule
//!   with `se_factor = 1`), `SE` the standard error of the difference of the two errors,
//!   `sqrt(validation_se(s)^2 + validation_se(s_best)^2)` ([`Tolerance::DifferenceSe`], the
//!   PWARX default), or `validation_se(s_best)` alone ([`Tolerance::BestSe`], the state-space
//!   default; [`StructureConfig::tolerance`]). With one trial there is nothing to hold
//!   out: the documented fallback is the least criterion, with a warning in the path.
//! * Validation loss ([`StructureConfig::validation_loss`]): a trial's error is the mean of its
//!   interval errors, or of them capped at a multiple of the trial's median or of its error at
//!   `s = 1` ([`ValidationLoss`]), so that one sample put in the wrong region next to a
//!   boundary does not weigh like a missing region. Default per pipeline
//!   ([`ValidationLoss::default_for`]): the median cap for PWARX, the mean for state space.
//!
//! See `docs/structure.md`.

use std::time::Instant;

use ndarray::Array2;
use pwa_core::{Dataset, PwaModel, Trial};
use pwa_select::{PathSolver, SelectConfig, Selection, SelectionPath, selection_path};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::arx::{ArxConfig, ArxReport, StageTimings, identify};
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
        self.capped(VALIDATION_INTEGER_TIME)
    }

    /// The same settings with the selection's branch-and-bound limited to `seconds` (PWARX).
    fn capped(self, seconds: f64) -> Pipeline {
        match self {
            Pipeline::Arx(mut c) => {
                c.select.integer_time_limit = c.select.integer_time_limit.min(seconds);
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
    /// The tolerance of the choice in standard errors (default 1: the one-standard-error rule;
    /// finite, >= 0); which standard error is [`StructureConfig::tolerance`].
    pub se_factor: f64,
    /// Which held-out sample intervals the validation error scores (default
    /// [`SwitchIntervals::Auto`]).
    pub switch_intervals: SwitchIntervals,
    /// Early stop of the validation (default 2; 0 validates every `s`): the larger `s` are not
    /// validated once the last `patience` values of `s` meet [`StructureConfig::early_stop`]'s
    /// test and the certified cost fell by at most a half at each of them.
    pub patience: usize,
    /// Which early stop `patience` applies (default [`EarlyStop::Settled`]); either waits for
    /// the certified cost path to level off as well ([`LEVELLED_COST_RATIO`]).
    pub early_stop: EarlyStop,
    /// PWARX: the validation folds' fits run the partition refinement
    /// (`ArxConfig::partition_refinement`) as the user's settings say (default `true`); `false`
    /// skips it in the fold fits only (an approximation: the fold models are then the
    /// pipeline's without that stage).
    pub fold_refinement: bool,
    /// Identify a model on all the data at every `s` of the path (its training error and
    /// criterion at every `s`; default `false`: only at `s = 1` and the chosen `s`). With one
    /// trial every `s` is fitted regardless (the choice is the least criterion).
    pub fit_every_s: bool,
    /// Seconds the branch-and-bound of each selection of the validation folds and of the cost
    /// path may take (default [`VALIDATION_INTEGER_TIME`]; the user's limit when lower; 0: the
    /// certified LP and its rounding only). The fit at the chosen `s` keeps the user's limit.
    pub validation_integer_time: f64,
    /// How a held-out trial's interval errors make its validation error; `None` (the default):
    /// the pipeline's, [`ValidationLoss::default_for`] (PWARX
    /// `MedianCapped(`[`PWARX_CAP_FACTOR`]`)`, state space `Mean`). The path records the loss it
    /// used in [`ModesPath::config`]. The order path keeps the mean.
    pub validation_loss: Option<ValidationLoss>,
    /// Which standard error sets the rule's tolerance ([`Tolerance`]); `None` (the default):
    /// the pipeline's, [`Tolerance::default_for`]. The path records the one it used in
    /// [`ModesPath::config`]. The order path keeps [`Tolerance::BestSe`].
    #[serde(default)]
    pub tolerance: Option<Tolerance>,
}

/// Which standard error the one-standard-error rule adds to the least held-out error
/// `e(s_best)` to make the limit a smaller `s` must meet: `e(s) <= e(s_best) + se_factor * SE`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Tolerance {
    /// `SE = se(s_best)`, the standard error of the least error alone (the textbook rule).
    /// The state-space pipeline's default.
    #[default]
    BestSe,
    /// `SE = sqrt(se(s)^2 + se(s_best)^2)`, the standard error of the difference `e(s) -
    /// e(s_best)` of two independent means: the candidate's own uncertainty counts as well as
    /// the best point's. A least error whose trials happen to be all well predicted (a small
    /// `se(s_best)`) then no longer rejects a smaller `s` whose error is as uncertain as its
    /// difference to the best. The PWARX pipeline's default (measured, docs/structure.md).
    DifferenceSe,
}

impl Tolerance {
    /// The default of `pipeline`'s path: [`Tolerance::DifferenceSe`] for PWARX,
    /// [`Tolerance::BestSe`] for state space (not measured there with the other rule).
    pub fn default_for(pipeline: &Pipeline) -> Tolerance {
        match pipeline {
            Pipeline::Arx(_) => Tolerance::DifferenceSe,
            Pipeline::Ss(_) => Tolerance::BestSe,
        }
    }

    /// The standard error of the tolerance for a candidate of standard error `se` against the
    /// least error's `best_se`.
    fn se(self, se: f64, best_se: f64) -> f64 {
        match self {
            Tolerance::BestSe => best_se,
            Tolerance::DifferenceSe => se.hypot(best_se),
        }
    }
}

impl std::str::FromStr for Tolerance {
    type Err = String;

    /// `best-se` or `difference-se`.
    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "best-se" => Ok(Tolerance::BestSe),
            "difference-se" => Ok(Tolerance::DifferenceSe),
            _ => Err(format!(
                "expected `best-se` or `difference-se`, got `{text}`"
            )),
        }
    }
}

impl std::fmt::Display for Tolerance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tolerance::BestSe => write!(f, "best-se"),
            Tolerance::DifferenceSe => write!(f, "difference-se"),
        }
    }
}

/// The factor of the PWARX pipeline's default validation loss,
/// [`ValidationLoss::MedianCapped`]`(20)`: for Gaussian one-step errors the median of the squared
/// normalized error is about `0.45 sigma^2`, so the cap is about `(3 sigma)^2` and only errors
/// beyond three standard deviations are bounded (set before any measurement, not tuned;
/// docs/structure.md, "Validation loss").
pub const PWARX_CAP_FACTOR: f64 = 20.0;

/// How the held-out one-step errors of a trial's sample intervals (each normalized as in the
/// module docs) make that trial's validation error. Every variant is a held-out measure: it
/// reads the fold model's predictions of the held-out trial and nothing else.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ValidationLoss {
    /// Their mean (the mean squared one-step error). The state-space pipeline's default.
    Mean,
    /// The mean of each interval's error capped at `factor` times the median of the trial's
    /// interval errors (a bounded, Tukey-like loss on the robust noise scale of the trial;
    /// `factor` finite and > 0): one sample the fold's partition puts in the wrong region
    /// costs at most `factor * median / n`, whatever its error. The PWARX pipeline's default,
    /// with [`PWARX_CAP_FACTOR`].
    MedianCapped(f64),
    /// The mean of each interval's error capped at `factor` times the same trial's validation
    /// error at `s = 1` (its mean; `factor` finite and > 0): a sample no mode of the model
    /// describes costs at most what `factor` samples of the one-mode model cost on average,
    /// however far apart the two submodels are.
    OneModeCapped(f64),
}

impl ValidationLoss {
    /// The default loss of `pipeline`'s path: `MedianCapped(`[`PWARX_CAP_FACTOR`]`)` for
    /// PWARX, where the held-out errors that decide a wrong `s` are a few regressors next to a
    /// region boundary that the fold's partition puts in the neighbouring region (their error
    /// weighs like a missing region's under the mean); `Mean` for state space, whose held-out
    /// errors go through estimated states and are heavy-tailed at every `s`, so a cap there
    /// flattens the differences between `s` (measured, docs/structure.md).
    pub fn default_for(pipeline: &Pipeline) -> ValidationLoss {
        match pipeline {
            Pipeline::Arx(_) => ValidationLoss::MedianCapped(PWARX_CAP_FACTOR),
            Pipeline::Ss(_) => ValidationLoss::Mean,
        }
    }
}

impl std::str::FromStr for ValidationLoss {
    type Err = String;

    /// `mean`, `median-capped:F` or `one-mode-capped:F` (`F` finite and > 0).
    fn from_str(text: &str) -> Result<Self, String> {
        let factor = |f: &str| -> Result<f64, String> {
            match f.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                _ => Err(format!(
                    "the cap's factor must be a finite number > 0, got `{f}`"
                )),
            }
        };
        match text.split_once(':') {
            None if text == "mean" => Ok(ValidationLoss::Mean),
            Some(("median-capped", f)) => factor(f).map(ValidationLoss::MedianCapped),
            Some(("one-mode-capped", f)) => factor(f).map(ValidationLoss::OneModeCapped),
            _ => Err(format!(
                "expected `mean`, `median-capped:F` or `one-mode-capped:F`, got `{text}`"
            )),
        }
    }
}

impl std::fmt::Display for ValidationLoss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ValidationLoss::Mean => write!(f, "mean"),
            ValidationLoss::MedianCapped(x) => write!(f, "median-capped:{x}"),
            ValidationLoss::OneModeCapped(x) => write!(f, "one-mode-capped:{x}"),
        }
    }
}

/// The validation error of one held-out trial under `loss` from its interval errors
/// `errors` (normalized, see the module docs); `one_mode` is the trial's mean error at
/// `s = 1` ([`ValidationLoss::OneModeCapped`]). `None` when `errors` is empty or the cap needs
/// `one_mode` and it is absent.
pub fn trial_loss(errors: &[f64], loss: ValidationLoss, one_mode: Option<f64>) -> Option<f64> {
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    let cap = match loss {
        ValidationLoss::Mean => f64::INFINITY,
        ValidationLoss::MedianCapped(f) => {
            let mut e = errors.to_vec();
            e.sort_by(f64::total_cmp);
            let m = e.len() / 2;
            let median = if e.len() % 2 == 1 {
                e[m]
            } else {
                0.5 * (e[m - 1] + e[m])
            };
            f * median
        }
        ValidationLoss::OneModeCapped(f) => f * one_mode?,
    };
    Some(errors.iter().map(|&e| e.min(cap)).sum::<f64>() / n)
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
            patience: 2,
            early_stop: EarlyStop::Settled,
            fold_refinement: true,
            fit_every_s: false,
            validation_integer_time: VALIDATION_INTEGER_TIME,
            validation_loss: None,
            tolerance: None,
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
        if let Some(ValidationLoss::MedianCapped(f) | ValidationLoss::OneModeCapped(f)) =
            self.validation_loss
            && !(f.is_finite() && f > 0.0)
        {
            return Err(IdentError::InvalidSetting {
                name: "validation_loss",
                reason: format!("the cap's factor must be finite and > 0, got {f}"),
            });
        }
        let t = self.validation_integer_time;
        if !(t.is_finite() && t >= 0.0) {
            return Err(IdentError::InvalidSetting {
                name: "validation_integer_time",
                reason: format!("must be finite and >= 0, got {t}"),
            });
        }
        Ok(())
    }
}

/// When the validation stops before `max_modes` ([`StructureConfig::patience`] values of `s`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EarlyStop {
    /// After `patience` values of `s` that neither changed the rule's choice nor lowered the
    /// least error by more than `se_factor` of its standard error (the error has turned up or
    /// levelled off). The default.
    #[default]
    Settled,
    /// After `patience` values of `s` past the least error whose errors all exceed the
    /// one-standard-error rule's limit (the held-out error has turned up).
    TurnedUp,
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
    /// switch of the fold model's partition, under [`StructureConfig::validation_loss`]);
    /// `None` with one trial or when a fold's fit failed.
    pub validation_error: Option<f64>,
    /// Standard error of `validation_error`.
    pub validation_se: Option<f64>,
    /// Per trial, its held-out error under [`StructureConfig::validation_loss`] (empty with one
    /// trial).
    #[serde(default)]
    pub trial_errors: Vec<Option<f64>>,
    /// Per trial, the held-out mean error (as `trial_errors` with [`ValidationLoss::Mean`]).
    #[serde(default)]
    pub trial_mean_errors: Vec<Option<f64>>,
    /// Per trial, the normalized errors of the scored intervals (not serialized: a whole data
    /// set's worth); [`choose_modes`] reads them.
    #[serde(skip)]
    pub trial_intervals: Vec<Option<Vec<f64>>>,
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
    /// Seconds of the validation at this `s` (every fold), and of it the selections.
    #[serde(default)]
    pub validation_seconds: (f64, f64),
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
    /// The largest `s` validated (`max_modes` unless the validation stopped early,
    /// [`StructureConfig::patience`]; 0 with one trial).
    #[serde(default)]
    pub validated: usize,
    /// Seconds of the selection path on all the data.
    pub selection_seconds: f64,
    /// Seconds of the validation (every fold and `s`).
    #[serde(default)]
    pub validation_seconds: f64,
    /// Seconds of the identifications on all the data.
    #[serde(default)]
    pub fit_seconds: f64,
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
    /// Per trial: the normalized errors of the intervals `errors` averages.
    pub intervals: Vec<Option<Vec<f64>>>,
    /// Per trial: the same over every interval (switches included), reported beside it.
    pub all_intervals: Vec<Option<f64>>,
    /// Held-out intervals left out of `errors` because they hold a switch.
    pub switch_intervals: usize,
    /// Why fits or predictions failed (fold, reason).
    pub failures: Vec<String>,
    /// Seconds of the fold fits, and of them the selections (PWARX shared folds only).
    pub seconds: (f64, f64),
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
    let mut out = HeldOut::new(data.trials().len());
    for fold in 0..k {
        let train = training_trials(data, k, fold)?;
        match pipeline.identify(&train) {
            Ok((model, _)) => out.score(&model, data, k, fold, var, switches)?,
            Err(e) => out.failures.push(format!("fold {fold}: {e}")),
        }
    }
    Ok(out)
}

/// The trials of `data` outside fold `fold` of `k` (trial `i` is in fold `i mod k`).
pub(crate) fn training_trials(
    data: &Dataset,
    k: usize,
    fold: usize,
) -> Result<Dataset, IdentError> {
    let trials = data.trials();
    let train: Vec<Trial> = (0..trials.len())
        .filter(|i| i % k != fold)
        .map(|i| trials[i].clone())
        .collect();
    Ok(Dataset::new(train)?)
}

impl HeldOut {
    fn new(trials: usize) -> Self {
        HeldOut {
            errors: vec![None; trials],
            intervals: vec![None; trials],
            all_intervals: vec![None; trials],
            switch_intervals: 0,
            failures: Vec::new(),
            seconds: (0.0, 0.0),
        }
    }

    /// Scores `model`, identified on the trials outside fold `fold` of `k`, on that fold's
    /// trials of `data`.
    fn score(
        &mut self,
        model: &PwaModel,
        data: &Dataset,
        k: usize,
        fold: usize,
        var: &[f64],
        switches: SwitchIntervals,
    ) -> Result<(), IdentError> {
        let trials = data.trials();
        let q = var.len().max(1) as f64;
        for i in (0..trials.len()).filter(|i| i % k == fold) {
            let one = Dataset::new(vec![trials[i].clone()])?;
            let Some(rows) = interval_errors(model, &one, var, switches) else {
                self.failures
                    .push(format!("fold {fold}: no finite prediction of trial {i}"));
                continue;
            };
            let total: f64 = rows.iter().map(|r| r.0).sum();
            self.all_intervals[i] = Some(total / (rows.len() as f64 * q));
            let kept: Vec<f64> = rows.iter().filter(|r| !r.1).map(|r| r.0 / q).collect();
            self.switch_intervals += rows.len() - kept.len();
            if kept.is_empty() {
                self.failures.push(format!(
                    "fold {fold}: every interval of trial {i} holds a switch"
                ));
            } else {
                self.errors[i] = Some(kept.iter().sum::<f64>() / kept.len() as f64);
                self.intervals[i] = Some(kept);
            }
        }
        Ok(())
    }
}

/// What the PWARX pipeline computes on one fold's training trials before the selection, once
/// for every `s`: the regressors, the candidates and their dense loss matrix (the selection
/// path of the fold runs on it, [`PathSolver`]).
pub(crate) struct ArxFold {
    /// The training trials (the other folds').
    pub train: Dataset,
    /// Their regressors.
    pub reg: pwa_core::Regressors,
    /// The candidates fitted on them.
    pub cands: crate::candidates::Candidates,
    /// The candidates' losses on the training regressors, `N x T_train`.
    pub loss: Array2<f64>,
}

impl ArxFold {
    /// The shared stages on the trials outside fold `fold` of `k`: only those trials enter.
    pub(crate) fn new(
        data: &Dataset,
        k: usize,
        fold: usize,
        c: &ArxConfig,
    ) -> Result<ArxFold, IdentError> {
        c.validate()?;
        let train = training_trials(data, k, fold)?;
        let reg = train.regressors(&c.regressor)?;
        let (t, m) = reg.matrix.dim();
        c.candidates.validate(t, m)?;
        let cands = fit_candidates(reg.matrix.view(), reg.targets.view(), &c.candidates)?;
        check_dense(cands.len(), t, c.dense_loss_limit)?;
        let loss = loss_matrix(&cands, reg.matrix.view(), reg.targets.view(), c.loss)?;
        Ok(ArxFold {
            train,
            reg,
            cands,
            loss,
        })
    }

    /// The model at the fold path's selection `selection` (at `s` modes): the stages of
    /// [`crate::arx::identify`] after the selection, with `c`'s settings at `s`.
    pub(crate) fn finish(
        &self,
        c: &ArxConfig,
        s: usize,
        selection: Selection,
    ) -> Result<PwaModel, IdentError> {
        let mut cs = c.clone();
        cs.select.modes = s;
        let n = self.cands.len();
        crate::arx::identify_selected(
            &self.train,
            &cs,
            self.reg.clone(),
            self.cands.clone(),
            selection,
            (n, 0),
            StageTimings::default(),
            Instant::now(),
        )
        .map(|(m, _)| m)
    }
}

/// The least ratio `C(s) / C(s - 1)` of the certified costs at which the cost path counts as
/// levelled off for the early stop (a fall of at most a half).
pub const LEVELLED_COST_RATIO: f64 = 0.5;

/// Whether the certified cost on all the data fell by at most a half
/// ([`LEVELLED_COST_RATIO`]) at each of the last `patience` values of `s` up to `s`: below the
/// true number of modes the cost falls by far more, and there a held-out error that rises
/// (an under-fitted model predicting worse than one mode) must not stop the validation.
fn levelled(path: &SelectionPath, s: usize, patience: usize) -> bool {
    let c = |s: usize| path.points[s - 1].selection.integer_cost;
    s > patience && (s + 1 - patience..=s).all(|t| c(t) >= LEVELLED_COST_RATIO * c(t - 1))
}

/// The point of least error among those with an error and a standard error:
/// `(index, error, se)`.
fn least_error(points: &[(Option<f64>, Option<f64>)]) -> Option<(usize, f64, f64)> {
    points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| Some((i, p.0?, p.1?)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Whether the last `patience` values of `s` of `points` (`(error, se)` per `s` validated)
/// neither changed the one-standard-error choice (with `tolerance`) nor lowered the least
/// error by more than `se_factor` of its standard error ([`EarlyStop::Settled`]).
pub(crate) fn settled(
    points: &[(Option<f64>, Option<f64>)],
    se_factor: f64,
    tolerance: Tolerance,
    patience: usize,
) -> bool {
    if patience == 0 || points.len() <= patience {
        return false;
    }
    let scores = |p: &[(Option<f64>, Option<f64>)]| -> Vec<Score> {
        p.iter()
            .map(|&(error, se)| Score {
                error,
                se,
                fitted: true,
                criterion: None,
            })
            .collect()
    };
    let best = |p: &[(Option<f64>, Option<f64>)]| least_error(p).map(|(_, e, se)| (e, se));
    let before = &points[..points.len() - patience];
    let choice = |p| one_standard_error(&scores(p), se_factor, tolerance).map(|c| c.0);
    match (choice(before), best(before), best(points)) {
        (Some(c0), Some(b0), Some(b1)) => {
            choice(points) == Some(c0) && b1.0 >= b0.0 - se_factor * b0.1
        }
        _ => false,
    }
}

/// Whether the validation can stop after the last `s` of `points` (`(error, se)` per `s`
/// validated, in increasing `s`; see [`StructureConfig::patience`]): the last `patience`
/// values of `s` are past the least error and each above the rule's limit (a missing error
/// counts as above).
pub(crate) fn turned_up(
    points: &[(Option<f64>, Option<f64>)],
    se_factor: f64,
    patience: usize,
) -> bool {
    if patience == 0 || points.len() <= patience {
        return false;
    }
    let Some((i_best, limit)) = least_error(points).map(|(i, e, se)| (i, e + se_factor * se))
    else {
        return false;
    };
    let tail = &points[points.len() - patience..];
    i_best < points.len() - patience && tail.iter().all(|p| p.0.is_none_or(|e| e > limit))
}

/// Per trial of `h`, its validation error under `loss` (`one_mode`: the trials' mean errors at
/// `s = 1`); with [`ValidationLoss::Mean`], `h.errors`.
fn loss_errors(h: &HeldOut, loss: ValidationLoss, one_mode: &[Option<f64>]) -> Vec<Option<f64>> {
    if loss == ValidationLoss::Mean {
        return h.errors.clone();
    }
    trial_losses(&h.intervals, loss, one_mode)
}

/// Per trial, [`trial_loss`] of its interval errors (`None` where a trial has none), with
/// `one_mode[i]` the trial's mean error at `s = 1`.
fn trial_losses(
    intervals: &[Option<Vec<f64>>],
    loss: ValidationLoss,
    one_mode: &[Option<f64>],
) -> Vec<Option<f64>> {
    intervals
        .iter()
        .enumerate()
        .map(|(i, e)| trial_loss(e.as_deref()?, loss, one_mode.get(i).copied().flatten()))
        .collect()
}

/// The `s` the one-standard-error rule chooses on the points of a path (validated, in
/// increasing `s`) when each trial's validation error is its loss under `loss` (read off the
/// points' [`ModesPoint::trial_intervals`], with `se_factor`): what [`modes_path`] would choose
/// with that [`StructureConfig::validation_loss`] from the same fold predictions, among the
/// `s` fitted or not tried on all the data (the validation's early stop aside, which read the
/// path's own loss). `None` when no point has an error or a criterion.
pub fn choose_modes(
    points: &[ModesPoint],
    loss: ValidationLoss,
    se_factor: f64,
    tolerance: Tolerance,
) -> Option<usize> {
    let one_mode = points.first().map_or(&[][..], |p| &p.trial_mean_errors[..]);
    let scores: Vec<Score> = points
        .iter()
        .map(|p| {
            let e = trial_losses(&p.trial_intervals, loss, one_mode);
            let (error, se) = mean_se(&e);
            Score {
                error,
                se,
                fitted: !p.failures.iter().any(|f| f.starts_with("all data")),
                criterion: p.criterion,
            }
        })
        .collect();
    one_standard_error(&scores, se_factor, tolerance).map(|(i, _)| points[i].modes)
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
    // The loss used, recorded in the path's config.
    let loss_kind = config
        .validation_loss
        .unwrap_or_else(|| ValidationLoss::default_for(pipeline));
    let tolerance = config
        .tolerance
        .unwrap_or_else(|| Tolerance::default_for(pipeline));
    let config = &StructureConfig {
        validation_loss: Some(loss_kind),
        tolerance: Some(tolerance),
        ..config.clone()
    };
    let var = output_variances(data);
    let max = config.max_modes;
    let trials = data.trials();
    let every = config.fit_every_s || trials.len() < 2;
    // Fits on all the data (the criterion, and the model returned). The first checks the
    // settings and the data (its errors are the caller's) and gives the state-space window.
    let mut fits = FullFits {
        data,
        pipeline,
        full: (0..max).map(|_| None).collect(),
        tried: vec![false; max],
        failures: vec![Vec::new(); max],
        seconds: 0.0,
    };
    let t0 = Instant::now();
    let first = pipeline.with_modes(1).identify(data)?;
    fits.seconds += t0.elapsed().as_secs_f64();
    let window = match &first.1 {
        PipelineReport::Ss(r) => r.window,
        PipelineReport::Arx(_) => 0,
    };
    fits.full[0] = Some(first);
    fits.tried[0] = true;
    let loss = pipeline.loss_matrix(data, window)?;
    let n_candidates = loss.nrows();
    if max > n_candidates {
        return Err(IdentError::InvalidSetting {
            name: "max_modes",
            reason: format!("{max} modes asked for, but there are only {n_candidates} candidates"),
        });
    }
    if every {
        for s in 2..=max {
            fits.fit(s);
        }
    }
    // The cost path: certified at every s, its branch-and-bound capped as the validation's
    // (the bound stays proved; the fit at the chosen s below has the user's settings).
    let t0 = Instant::now();
    let path_config = pipeline
        .clone()
        .capped(config.validation_integer_time)
        .select_config();
    let sel_path: SelectionPath = selection_path(loss.view(), &path_config, max)?;
    let selection_seconds = t0.elapsed().as_secs_f64();
    drop(loss);

    // Held-out validation, trial-wise, s = 1, 2, ... until the error has turned up.
    let k = config.folds.min(trials.len());
    let mut warnings = Vec::new();
    let mut held: Vec<Option<HeldOut>> = (0..max).map(|_| None).collect();
    let mut stat: Vec<Vec<Option<f64>>> = vec![Vec::new(); max];
    let mut validated = 0;
    let t0 = Instant::now();
    if trials.len() < 2 {
        warnings.push(
            "one trial: no trial-wise validation is possible (trials are never split); s is \
             chosen by the information criterion (BIC) instead"
                .to_string(),
        );
    } else {
        let folds = Folds::new(
            data,
            k,
            pipeline,
            config.validation_integer_time,
            config.fold_refinement,
        );
        let mut solvers = folds.solvers();
        let mut scores = Vec::with_capacity(max);
        for s in 1..=max {
            let mut h = folds.held_out(
                &mut solvers,
                s,
                data,
                pipeline,
                &var,
                config.switch_intervals,
            )?;
            fits.failures[s - 1].append(&mut h.failures);
            let one_mode = held[0].as_ref().map_or(&h.errors, |h1| &h1.errors).clone();
            let e = loss_errors(&h, loss_kind, &one_mode);
            scores.push(mean_se(&e));
            stat[s - 1] = e;
            held[s - 1] = Some(h);
            validated = s;
            let stop = match config.early_stop {
                EarlyStop::TurnedUp => turned_up(&scores, config.se_factor, config.patience),
                EarlyStop::Settled => {
                    settled(&scores, config.se_factor, tolerance, config.patience)
                }
            };
            if stop && levelled(&sel_path, s, config.patience) {
                break;
            }
        }
    }
    let validation_seconds = t0.elapsed().as_secs_f64();

    // The choice, then the fit on all the data at it (at the next s of the rule if it fails).
    let chosen = loop {
        let scores: Vec<Score> = (0..max)
            .map(|i| {
                let (error, se) = held[i].as_ref().map_or((None, None), |_| mean_se(&stat[i]));
                Score {
                    error,
                    se,
                    fitted: !fits.tried[i] || fits.full[i].is_some(),
                    criterion: fits.full[i]
                        .as_ref()
                        .and_then(|(m, _)| fit_summary(m, data, &var).2),
                }
            })
            .collect();
        let (i, rule) =
            one_standard_error(&scores, config.se_factor, tolerance).ok_or_else(|| {
                IdentError::Unidentifiable {
                    reason: "no s of the path gave a model with finite one-step predictions".into(),
                }
            })?;
        fits.fit(i + 1);
        if fits.full[i].is_some() {
            break (i + 1, rule);
        }
    };

    let mut points = Vec::with_capacity(max);
    for s in 1..=max {
        let p = &sel_path.points[s - 1];
        let (fitted_modes, training_error, criterion) = match &fits.full[s - 1] {
            Some((model, _)) => fit_summary(model, data, &var),
            None => (None, None, None),
        };
        let h = held[s - 1].take();
        let (validation_error, validation_se) =
            h.as_ref().map_or((None, None), |_| mean_se(&stat[s - 1]));
        let (all_intervals_error, all_intervals_se) = h
            .as_ref()
            .map_or((None, None), |h| mean_se(&h.all_intervals));
        let switch_intervals = h.as_ref().map_or(0, |h| h.switch_intervals);
        let validation_seconds = h.as_ref().map_or((0.0, 0.0), |h| h.seconds);
        let trial_errors = std::mem::take(&mut stat[s - 1]);
        let (trial_mean_errors, trial_intervals) =
            h.map_or_else(|| (Vec::new(), Vec::new()), |h| (h.errors, h.intervals));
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
            trial_mean_errors,
            trial_intervals,
            all_intervals_error,
            all_intervals_se,
            switch_intervals,
            failures: std::mem::take(&mut fits.failures[s - 1]),
            validation_seconds,
        });
    }
    let (chosen, rule) = chosen;
    let fit_seconds = fits.seconds;
    let (model, report) =
        fits.full[chosen - 1]
            .take()
            .ok_or_else(|| IdentError::Unidentifiable {
                reason: format!(
                    "the identification on all the data failed at the chosen s = {chosen}"
                ),
            })?;
    let path = ModesPath {
        points,
        chosen,
        rule,
        folds: if trials.len() < 2 { 0 } else { k },
        n_candidates,
        config: config.clone(),
        warnings,
        validated,
        selection_seconds,
        validation_seconds,
        fit_seconds,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok(ModesChoice {
        path,
        model,
        report,
    })
}

/// The identifications on all the data of the modes path, each `s` tried at most once.
struct FullFits<'a> {
    data: &'a Dataset,
    pipeline: &'a Pipeline,
    full: Vec<Option<(PwaModel, PipelineReport)>>,
    tried: Vec<bool>,
    failures: Vec<Vec<String>>,
    seconds: f64,
}

impl FullFits<'_> {
    /// Identifies on all the data at `s` (the user's settings), unless tried before.
    fn fit(&mut self, s: usize) {
        if self.tried[s - 1] {
            return;
        }
        self.tried[s - 1] = true;
        let t0 = Instant::now();
        match self.pipeline.with_modes(s).identify(self.data) {
            Ok(fit) => self.full[s - 1] = Some(fit),
            Err(e) => self.failures[s - 1].push(format!("all data: {e}")),
        }
        self.seconds += t0.elapsed().as_secs_f64();
    }
}

/// Modes, normalized one-step training error and BIC of `model` on `data`.
fn fit_summary(
    model: &PwaModel,
    data: &Dataset,
    var: &[f64],
) -> (Option<usize>, Option<f64>, Option<f64>) {
    match one_step_sse(model, data, var) {
        Some((rss, n)) => {
            let nf = n as f64;
            let bic =
                nf * (rss / nf).max(f64::MIN_POSITIVE).ln() + parameters(model) as f64 * nf.ln();
            (Some(model.n_modes()), Some(rss / nf), Some(bic))
        }
        None => (Some(model.n_modes()), None, None),
    }
}

/// The validation folds of the modes path. PWARX: per fold, the regressors, candidates and loss
/// matrix of its training trials once ([`ArxFold`]), and one warm-started selection path over
/// `s` ([`PathSolver`], the branch-and-bound capped at [`VALIDATION_INTEGER_TIME`]); each `s`
/// finishes the pipeline (partition, refit, refinement) from that path's selection. Only the
/// fold's training trials enter any of it. State space: the unchanged pipeline per fold and `s`.
enum Folds {
    /// PWARX, per fold its shared stages (or why they failed).
    Arx {
        k: usize,
        config: Box<ArxConfig>,
        folds: Vec<Result<ArxFold, String>>,
    },
    /// The pipeline per fold and `s` ([`held_out_errors`]), its branch-and-bound capped at
    /// `seconds`.
    PerFit { k: usize, seconds: f64 },
}

impl Folds {
    fn new(data: &Dataset, k: usize, pipeline: &Pipeline, seconds: f64, refinement: bool) -> Folds {
        match pipeline.clone().capped(seconds) {
            Pipeline::Arx(config) => {
                let folds = (0..k)
                    .map(|f| ArxFold::new(data, k, f, &config).map_err(|e| e.to_string()))
                    .collect();
                let mut config = Box::new(config);
                config.partition_refinement &= refinement;
                Folds::Arx { k, config, folds }
            }
            Pipeline::Ss(_) => Folds::PerFit { k, seconds },
        }
    }

    /// One selection path per PWARX fold (`None` where its stages failed).
    fn solvers(&self) -> Vec<Option<PathSolver<'_>>> {
        match self {
            Folds::Arx { config, folds, .. } => folds
                .iter()
                .map(|f| {
                    f.as_ref()
                        .ok()
                        .map(|f| PathSolver::new(f.loss.view(), &config.select))
                })
                .collect(),
            Folds::PerFit { .. } => Vec::new(),
        }
    }

    /// Held-out errors at `s` (the solvers advance to `s`).
    fn held_out(
        &self,
        solvers: &mut [Option<PathSolver<'_>>],
        s: usize,
        data: &Dataset,
        pipeline: &Pipeline,
        var: &[f64],
        switches: SwitchIntervals,
    ) -> Result<HeldOut, IdentError> {
        match self {
            Folds::PerFit { k, seconds } => {
                let t0 = Instant::now();
                let p = pipeline.with_modes(s).capped(*seconds);
                let mut h = held_out_errors(data, *k, &p, var, switches)?;
                h.seconds.0 = t0.elapsed().as_secs_f64();
                Ok(h)
            }
            Folds::Arx { k, config, folds } => {
                let mut out = HeldOut::new(data.trials().len());
                for (fold, (f, solver)) in folds.iter().zip(solvers.iter_mut()).enumerate() {
                    let f = match f {
                        Ok(f) => f,
                        Err(e) => {
                            out.failures.push(format!("fold {fold}: {e}"));
                            continue;
                        }
                    };
                    let t0 = Instant::now();
                    let fit = match solver {
                        Some(sv) if sv.solved() + 1 == s => {
                            let sel = sv.next_budget().cloned();
                            out.seconds.1 += t0.elapsed().as_secs_f64();
                            sel.map_err(IdentError::from)
                                .and_then(|sel| f.finish(config, s, sel))
                        }
                        _ => Err(IdentError::Unidentifiable {
                            reason: "the fold's selection path failed at a smaller s".into(),
                        }),
                    };
                    out.seconds.0 += t0.elapsed().as_secs_f64();
                    match fit {
                        Ok(model) => out.score(&model, data, *k, fold, var, switches)?,
                        Err(e) => {
                            if matches!(e, IdentError::Select(_)) {
                                *solver = None;
                            }
                            out.failures.push(format!("fold {fold}: {e}"));
                        }
                    }
                }
                Ok(out)
            }
        }
    }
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
/// `se_factor` standard errors (of the kind `tolerance`) of the least, among those fitted on
/// all the data; when no candidate has a held-out error, the least criterion. `None` when
/// neither exists.
pub(crate) fn one_standard_error(
    scores: &[Score],
    se_factor: f64,
    tolerance: Tolerance,
) -> Option<(usize, ChoiceRule)> {
    let best = scores
        .iter()
        .filter_map(|p| Some((p.error?, p.se?)))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    if let Some((err, best_se)) = best {
        let within = |p: &Score| match (p.error, p.se) {
            (Some(e), Some(se)) => e <= err + se_factor * tolerance.se(se, best_se),
            // An error without its standard error (not expected): the best point's.
            (Some(e), None) => e <= err + se_factor * best_se,
            _ => false,
        };
        if let Some(i) = scores.iter().position(|p| within(p) && p.fitted) {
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

    fn arx_config() -> ArxConfig {
        ArxConfig::new(pwa_core::RegressorSpec::new(1, 0, 1), 1)
    }

    /// A fold's shared stages and its selection path see only its training trials: replacing
    /// the held-out trials' data changes none of the fold's regressors, candidates, losses,
    /// selections or models, and the loss matrix has exactly the training trials' rows.
    #[test]
    fn no_held_out_observation_enters_a_fold() {
        let data = structure_arx_data(3, 0.2, 0.01, 4, 60, 5).unwrap();
        let changed: Vec<Trial> = data
            .trials()
            .iter()
            .enumerate()
            .map(|(i, tr)| {
                if i % 2 == 0 {
                    let y = tr.y().mapv(|v| 10.0 * v + 3.0);
                    Trial::new(tr.u().to_owned(), y, 1.0, None).unwrap()
                } else {
                    tr.clone()
                }
            })
            .collect();
        let changed = Dataset::new(changed).unwrap();
        let c = arx_config();
        let a = ArxFold::new(&data, 2, 0, &c).unwrap();
        let b = ArxFold::new(&changed, 2, 0, &c).unwrap();
        // Trials 1 and 3 (59 regressor rows each: na = 1, nk = 1) are the training trials.
        assert_eq!(a.loss.ncols(), 2 * 59);
        assert_eq!(a.train.trials().len(), 2);
        assert_eq!(a.train.trials()[0].y(), data.trials()[1].y());
        assert_eq!(a.reg.matrix, b.reg.matrix);
        assert_eq!(a.cands, b.cands);
        assert_eq!(a.loss, b.loss);
        let (mut pa, mut pb) = (
            PathSolver::new(a.loss.view(), &c.select),
            PathSolver::new(b.loss.view(), &c.select),
        );
        for s in 1..=3 {
            let (sa, sb) = (
                pa.next_budget().unwrap().clone(),
                pb.next_budget().unwrap().clone(),
            );
            assert_eq!(sa.selected, sb.selected);
            let (ma, mb) = (a.finish(&c, s, sa).unwrap(), b.finish(&c, s, sb).unwrap());
            assert_eq!(ma, mb, "s = {s}");
        }
    }

    /// The shared fold fit is the unchanged pipeline on the training trials: the fold path's
    /// selection has the certified cost of `arx::identify`'s own selection at every `s`, and
    /// where both select the same candidates the models are the same.
    #[test]
    fn a_shared_fold_fit_is_the_pipeline_on_the_training_trials() {
        let data = structure_arx_data(3, 0.2, 0.01, 4, 60, 5).unwrap();
        let c = arx_config();
        let f = ArxFold::new(&data, 4, 1, &c).unwrap();
        let mut path = PathSolver::new(f.loss.view(), &c.select);
        let mut same = 0;
        for s in 1..=4 {
            let sel = path.next_budget().unwrap().clone();
            let mut cs = c.clone();
            cs.select.modes = s;
            let (direct, report) = identify(&f.train, &cs).unwrap();
            let (x, y) = (sel.integer_cost, report.selection.integer_cost);
            assert!(
                (x - y).abs() <= 2.0 * c.select.gap_tolerance * x.abs().max(y.abs()).max(1e-12),
                "s = {s}: path cost {x}, pipeline cost {y}"
            );
            let mut a = sel.selected.clone();
            let mut b = report.selection.selected.clone();
            a.sort_unstable();
            b.sort_unstable();
            if a == b {
                same += 1;
                assert_eq!(f.finish(&c, s, sel).unwrap(), direct, "s = {s}");
            }
        }
        assert!(
            same >= 2,
            "the selections differed at {} of 4 budgets",
            4 - same
        );
    }

    #[test]
    fn the_validation_stops_when_the_error_has_turned_up() {
        let p = |e: f64| (Some(e), Some(0.1 * e));
        // Least at s = 2 (limit 0.55); s = 3 and 4 above it.
        let pts = [p(1.0), p(0.5), p(0.8), p(0.9)];
        assert!(turned_up(&pts, 1.0, 2));
        assert!(!turned_up(&pts, 1.0, 3));
        assert!(!turned_up(&pts, 1.0, 0));
        assert!(!turned_up(&pts[..3], 1.0, 2));
        // s = 3 within one standard error of the best: not yet.
        assert!(!turned_up(&[p(1.0), p(0.5), p(0.54), p(0.9)], 1.0, 2));
        // A wider tolerance keeps going.
        assert!(!turned_up(&pts, 10.0, 2));
        // A failed s counts as above; no error at all never stops.
        assert!(turned_up(&[p(1.0), p(0.5), (None, None), p(0.9)], 1.0, 2));
        assert!(!turned_up(&[(None, None); 4], 1.0, 2));
    }

    #[test]
    fn the_validation_stops_when_the_choice_has_settled() {
        let p = |e: f64| (Some(e), Some(0.1 * e));
        // Levelled off after s = 2: s = 3, 4 within a standard error of it, choice 2 throughout.
        let flat = [p(1.0), p(0.5), p(0.49), p(0.48)];
        assert!(settled(&flat, 1.0, Tolerance::BestSe, 2));
        assert!(!turned_up(&flat, 1.0, 2));
        // s = 4 lowers the least error by more than its standard error: not settled.
        assert!(!settled(
            &[p(1.0), p(0.5), p(0.49), p(0.3)],
            1.0,
            Tolerance::BestSe,
            2
        ));
        // Still falling.
        assert!(!settled(
            &[p(1.0), p(0.7), p(0.5), p(0.3)],
            1.0,
            Tolerance::BestSe,
            2
        ));
        assert!(!settled(&flat, 1.0, Tolerance::BestSe, 0));
        assert!(!settled(&flat[..2], 1.0, Tolerance::BestSe, 2));
        // Turned up is settled too.
        assert!(settled(
            &[p(1.0), p(0.5), p(0.8), p(0.9)],
            1.0,
            Tolerance::BestSe,
            2
        ));
    }
}
