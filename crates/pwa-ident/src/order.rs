//! The model order from data, at a given number of modes: the state order `n` of the
//! state-space form, or the regressor orders `(na, nb)` of the PWARX form, chosen by the same
//! trial-wise held-out one-step error and one-standard-error rule as the number of modes
//! ([`crate::structure`]), with the BIC beside it; for the state-space form also the
//! singular-value gap of the segments' subspace fits.
//!
//! * The orders are tried in the order given, **simplest first** (the CLI gives `n = 1..=MAX`,
//!   or `(na, nb)` by increasing `na + nb`, then `na`).
//! * Each order: the pipeline (settings unchanged but the order) identifies a model on all the
//!   data (its criterion, and the model returned) and on each validation fold
//!   ([`crate::structure`]'s folds, errors and standard errors).
//! * Choice: the least validation error `e*` with standard error `se*`; the chosen order is the
//!   first of the list whose error is at most `e* + se_factor se*` (the rule of the modes path,
//!   one implementation). With one trial, or when no validation fit succeeded, the least BIC
//!   (a warning says so for one trial).
//! * State-space form: [`OrderPath::singular_values`] is the median over the segments of
//!   `sigma_i / sigma_1` of the PO-MOESP block (`crate::subspace::SubspaceFit::singular_values`)
//!   and [`OrderPath::gap_order`] the `n` with the largest ratio `sigma_n / sigma_(n+1)` among
//!   the orders tried: what the singular values alone suggest, reported beside the choice.
//!
//! ```
//! use pwa_core::{CsvSpec, RegressorSpec, load_csv};
//! use pwa_ident::arx::ArxConfig;
//! use pwa_ident::order::{Order, order_path};
//! use pwa_ident::structure::{Pipeline, StructureConfig};
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/pwarx/pwarx_1d.csv");
//! let spec = CsvSpec { trial: Some("trial".into()), ..CsvSpec::new(&["u"], &["y"], 1.0) };
//! let data = load_csv(path.as_ref(), &spec).unwrap();
//! let pipeline = Pipeline::Arx(ArxConfig::new(RegressorSpec::new(1, 0, 1), 3));
//! let orders = [Order::Arx { na: 0, nb: 0 }, Order::Arx { na: 1, nb: 0 }];
//! let choice = order_path(&data, &pipeline, &orders, &StructureConfig::default()).unwrap();
//! assert_eq!(choice.path.chosen, Order::Arx { na: 1, nb: 0 });
//! ```

use std::time::Instant;

use pwa_core::{Dataset, PwaModel, RegressorSpec};
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::ss::{SsConfig, ss_candidates};
use crate::structure::{
    ChoiceRule, Pipeline, PipelineReport, Score, StructureConfig, Tolerance, held_out_errors,
    mean_se, one_standard_error, one_step_sse, output_variances, parameters,
};

/// A model order tried by [`order_path`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    /// The state order `n` (state-space form).
    State(usize),
    /// The regressor orders `na` (past outputs) and `nb` (past inputs beyond the first); `nk`
    /// is the pipeline's (PWARX form).
    Arx {
        /// Past outputs.
        na: usize,
        /// Past inputs beyond the first.
        nb: usize,
    },
}

impl std::fmt::Display for Order {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Order::State(n) => write!(f, "n = {n}"),
            Order::Arx { na, nb } => write!(f, "na = {na}, nb = {nb}"),
        }
    }
}

impl Pipeline {
    /// The pipeline with `order` in place of its own; an error if the kinds differ.
    fn with_order(&self, order: Order) -> Result<Pipeline, IdentError> {
        match (self, order) {
            (Pipeline::Ss(c), Order::State(n)) => Ok(Pipeline::Ss(SsConfig {
                order: n,
                ..c.clone()
            })),
            (Pipeline::Arx(c), Order::Arx { na, nb }) => {
                let mut c = c.clone();
                c.regressor = RegressorSpec::new(na, nb, c.regressor.nk);
                Ok(Pipeline::Arx(c))
            }
            (Pipeline::Ss(_), o) | (Pipeline::Arx(_), o) => Err(IdentError::InvalidSetting {
                name: "orders",
                reason: format!("{o} is not an order of this form's pipeline"),
            }),
        }
    }
}

/// One order of an [`OrderPath`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrderPoint {
    /// The order.
    pub order: Order,
    /// Parameters of the model identified on all the data (`None` if that failed).
    pub parameters: Option<usize>,
    /// Normalized one-step mean squared error of that model on all the data.
    pub training_error: Option<f64>,
    /// Its BIC (as in [`crate::structure`]).
    pub criterion: Option<f64>,
    /// Mean held-out error over the trials (each over its sample intervals without a switch,
    /// as in [`crate::structure`]; `None` with one trial or a failed fold).
    pub validation_error: Option<f64>,
    /// Its standard error.
    pub validation_se: Option<f64>,
    /// Why identifications at this order failed, if any did.
    pub failures: Vec<String>,
}

/// The orders tried, with the chosen one.
#[derive(Clone, Debug, Serialize)]
pub struct OrderPath {
    /// One point per order, in the order given.
    pub points: Vec<OrderPoint>,
    /// The chosen order.
    pub chosen: Order,
    /// How it was chosen.
    pub rule: ChoiceRule,
    /// The number of modes of every fit.
    pub modes: usize,
    /// Folds of the validation (0 with one trial).
    pub folds: usize,
    /// State-space form: median over the segments of `sigma_i / sigma_1` (module docs).
    pub singular_values: Option<Vec<f64>>,
    /// State-space form: the order of the largest singular-value ratio among those tried.
    pub gap_order: Option<usize>,
    /// What the user should know (the one-trial fallback).
    pub warnings: Vec<String>,
    /// Seconds of the whole path.
    pub seconds: f64,
}

/// The path and the model identified on all the data at the chosen order.
pub struct OrderChoice {
    /// The path.
    pub path: OrderPath,
    /// The model at `path.chosen`.
    pub model: PwaModel,
    /// Its pipeline report.
    pub report: PipelineReport,
}

/// Tries `orders` (simplest first) with `pipeline` at its own number of modes and chooses one
/// (module docs); `config.folds`, `config.se_factor` and `config.switch_intervals` apply
/// (`max_modes` does not).
///
/// Errors: no order, an order of the other form, a repeated order, invalid settings, and, when
/// the identification on all the data fails at every order, the first order's error.
pub fn order_path(
    data: &Dataset,
    pipeline: &Pipeline,
    orders: &[Order],
    config: &StructureConfig,
) -> Result<OrderChoice, IdentError> {
    let start = Instant::now();
    config.validate()?;
    if orders.is_empty() {
        return Err(IdentError::InvalidSetting {
            name: "orders",
            reason: "at least one order is needed".into(),
        });
    }
    for (i, o) in orders.iter().enumerate() {
        if orders[..i].contains(o) {
            return Err(IdentError::InvalidSetting {
                name: "orders",
                reason: format!("{o} is given twice"),
            });
        }
    }
    let pipelines: Vec<Pipeline> = orders
        .iter()
        .map(|&o| pipeline.with_order(o))
        .collect::<Result<_, _>>()?;
    let modes = match pipeline {
        Pipeline::Arx(c) => c.select.modes,
        Pipeline::Ss(c) => c.modes,
    };
    let var = output_variances(data);
    let trials = data.trials().len();
    let k = config.folds.min(trials);
    let mut warnings = Vec::new();
    if trials < 2 {
        warnings.push(
            "one trial: no trial-wise validation is possible (trials are never split); the \
             order is chosen by the information criterion (BIC) instead"
                .to_string(),
        );
    }
    let mut full = Vec::with_capacity(orders.len());
    let mut points = Vec::with_capacity(orders.len());
    let mut first_error = None;
    for (&order, p) in orders.iter().zip(&pipelines) {
        let mut failures = Vec::new();
        let fit = match p.identify(data) {
            Ok(fit) => Some(fit),
            Err(e) => {
                failures.push(format!("all data: {e}"));
                first_error.get_or_insert(e);
                None
            }
        };
        let (parameters, training_error, criterion) = match &fit {
            Some((model, _)) => match one_step_sse(model, data, &var) {
                Some((rss, n)) => {
                    let nf = n as f64;
                    let k = parameters(model);
                    let bic = nf * (rss / nf).max(f64::MIN_POSITIVE).ln() + k as f64 * nf.ln();
                    (Some(k), Some(rss / nf), Some(bic))
                }
                None => (Some(parameters(model)), None, None),
            },
            None => (None, None, None),
        };
        let (validation_error, validation_se) = if trials < 2 || fit.is_none() {
            (None, None)
        } else {
            let mut h = held_out_errors(
                data,
                k,
                &p.clone().for_validation(),
                &var,
                config.switch_intervals,
            )?;
            failures.append(&mut h.failures);
            mean_se(&h.errors)
        };
        full.push(fit);
        points.push(OrderPoint {
            order,
            parameters,
            training_error,
            criterion,
            validation_error,
            validation_se,
            failures,
        });
    }
    if full.iter().all(Option::is_none) {
        return Err(first_error.expect("every order failed, so one error was kept"));
    }
    let scores: Vec<Score> = points
        .iter()
        .zip(&full)
        .map(|(p, f)| Score {
            error: p.validation_error,
            se: p.validation_se,
            fitted: f.is_some(),
            criterion: p.criterion,
        })
        .collect();
    // The order path keeps the textbook tolerance (the modes path's default per pipeline was
    // measured on the modes only).
    let (chosen_index, rule) = one_standard_error(&scores, config.se_factor, Tolerance::BestSe)
        .ok_or_else(|| IdentError::Unidentifiable {
            reason: "no order gave a model with finite one-step predictions".into(),
        })?;
    let (singular_values, gap_order) = match pipeline {
        Pipeline::Ss(c) => singular_value_gap(data, c, orders),
        Pipeline::Arx(_) => (None, None),
    };
    let (model, report) = full[chosen_index]
        .take()
        .expect("the chosen order has a fit on all the data");
    Ok(OrderChoice {
        path: OrderPath {
            chosen: orders[chosen_index],
            points,
            rule,
            modes,
            folds: if trials < 2 { 0 } else { k },
            singular_values,
            gap_order,
            warnings,
            seconds: start.elapsed().as_secs_f64(),
        },
        model,
        report,
    })
}

/// Median over the segments of `sigma_i / sigma_1` at the largest state order tried whose
/// segments can be fitted, and the order of the largest ratio `sigma_n / sigma_(n+1)` among the orders tried; `(None, None)`
/// when the segments cannot be fitted at that order.
fn singular_value_gap(
    data: &Dataset,
    config: &SsConfig,
    orders: &[Order],
) -> (Option<Vec<f64>>, Option<usize>) {
    let tried: Vec<usize> = orders
        .iter()
        .filter_map(|o| match o {
            Order::State(n) => Some(*n),
            Order::Arx { .. } => None,
        })
        .collect();
    // The largest order tried whose segments can be fitted (a high order needs more block
    // rows than a short segment holds).
    let mut by_size = tried.clone();
    by_size.sort_unstable_by(|a, b| b.cmp(a));
    let Some(cands) = by_size.iter().find_map(|&n| {
        ss_candidates(
            data,
            &SsConfig {
                order: n,
                ..config.clone()
            },
        )
        .ok()
        .map(|(c, _, _)| c)
    }) else {
        return (None, None);
    };
    let len = cands
        .iter()
        .map(|c| c.fit.singular_values.len())
        .min()
        .unwrap_or(0);
    if len == 0 {
        return (None, None);
    }
    let median: Vec<f64> = (0..len)
        .map(|i| {
            let mut v: Vec<f64> = cands
                .iter()
                .map(|c| c.fit.singular_values[i] / c.fit.singular_values[0].max(f64::MIN_POSITIVE))
                .collect();
            crate::ss_refit::upper_median(&mut v).unwrap_or(f64::NAN)
        })
        .collect();
    let gap = tried
        .iter()
        .copied()
        .filter(|&n| n >= 1 && n < len)
        .max_by(|&a, &b| {
            let r = |n: usize| median[n - 1] / median[n].max(f64::MIN_POSITIVE);
            r(a).total_cmp(&r(b)).then(b.cmp(&a))
        });
    (Some(median), gap)
}
