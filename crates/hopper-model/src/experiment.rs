//! The whole of Section 4 in one call: data, identification (4.1), control (4.2), and a
//! serializable report that puts every number beside the paper's.

use std::time::Instant;

use pwa_ident::ss::SsConfig;
use serde::{Deserialize, Serialize};

use crate::control::{ControlConfig, ControlOutcome, run_control};
use crate::data::{DataConfig, DataStats, HopperData, generate};
use crate::error::{Result, bad};
use crate::ident::{IdentOutcome, IdentSummary, paper_ident_config, run_identification};
use crate::model::{GROUND, HopperParams};

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReproConfig {
    /// Seed of the data (copied into `data.seed`).
    pub seed: u64,
    /// Reduced run (see [`ReproConfig::quick`]).
    pub quick: bool,
    /// Hopper parameters.
    pub params: HopperParams,
    /// Data generation.
    pub data: DataConfig,
    /// Identification settings.
    pub ident: SsConfig,
    /// Control settings.
    pub control: ControlConfig,
}

impl ReproConfig {
    /// The paper's experiment: 45 trials of 0.9 s (8100 observations), every segment at maximum compression.
    pub fn full(seed: u64) -> Self {
        Self {
            seed,
            quick: false,
            params: HopperParams::default(),
            data: DataConfig {
                seed,
                ..DataConfig::default()
            },
            ident: paper_ident_config(),
            control: ControlConfig::default(),
        }
    }

    /// A reduced run for CI: 8 trials of 0.6 s, at most 8 segments, 20 optimizer iterations.
    pub fn quick(seed: u64) -> Self {
        let mut c = Self::full(seed);
        c.quick = true;
        c.data.n_trials = 8;
        c.data.samples_per_trial = 120;
        c.control.max_segments = Some(8);
        c.control.max_iterations = 20;
        c
    }

    /// Checks the parts (each part checks its own fields again when it runs).
    pub fn validate(&self) -> Result<()> {
        self.params.validate()?;
        self.data.validate(&self.params)?;
        self.control.validate()?;
        self.ident.validate(1, 2)?;
        if self.data.seed != self.seed {
            return Err(bad(
                "ReproConfig::data.seed",
                self.data.seed as f64,
                format!("must equal ReproConfig::seed = {}", self.seed),
            ));
        }
        Ok(())
    }
}

/// The paper's numbers (Section 4), for the comparison column. Typed from the paper, not computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperNumbers {
    /// Observations in mode 1 (ground).
    pub n_ground: usize,
    /// Observations in mode 2 (aerial).
    pub n_aerial: usize,
    /// Misclassification rate.
    pub misclassification: f64,
    /// Segments starting at maximum compression.
    pub n_segments: usize,
    /// Share of trials improved on the true model (a lower bound: "more than 75%").
    pub improved_share_true_at_least: f64,
    /// Median improvement on the true model, mm.
    pub median_improvement_true_mm: f64,
}

impl Default for PaperNumbers {
    fn default() -> Self {
        Self {
            n_ground: 3079,
            n_aerial: 5021,
            misclassification: 0.0556,
            n_segments: 213,
            improved_share_true_at_least: 0.75,
            median_improvement_true_mm: 5.1,
        }
    }
}

/// Five-number summary (min, lower quartile, median, upper quartile, max) of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FiveNumbers {
    /// Minimum.
    pub min: f64,
    /// 25th percentile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// 75th percentile.
    pub q3: f64,
    /// Maximum.
    pub max: f64,
}

/// Quantile with linear interpolation between order statistics (type 7) of sorted data.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

impl FiveNumbers {
    /// Of a sample (NaN for an empty one).
    pub fn of(values: &[f64]) -> Self {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Self {
            min: quantile_sorted(&v, 0.0),
            q1: quantile_sorted(&v, 0.25),
            median: quantile_sorted(&v, 0.5),
            q3: quantile_sorted(&v, 0.75),
            max: quantile_sorted(&v, 1.0),
        }
    }
}

/// Mean and quartiles of the prediction error at each sample time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBand {
    /// Time since maximum compression, ms.
    pub time_ms: Vec<f64>,
    /// Mean error.
    pub mean: Vec<f64>,
    /// 25th percentile.
    pub q1: Vec<f64>,
    /// 75th percentile.
    pub q3: Vec<f64>,
}

impl ErrorBand {
    fn of(rows: &[&Vec<f64>], dt_ms: f64) -> Self {
        let len = rows.first().map_or(0, |r| r.len());
        let mut b = ErrorBand {
            time_ms: (0..len).map(|j| j as f64 * dt_ms).collect(),
            mean: Vec::new(),
            q1: Vec::new(),
            q3: Vec::new(),
        };
        for j in 0..len {
            let mut col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
            col.sort_by(f64::total_cmp);
            b.mean.push(col.iter().sum::<f64>() / col.len() as f64);
            b.q1.push(quantile_sorted(&col, 0.25));
            b.q3.push(quantile_sorted(&col, 0.75));
        }
        b
    }
}

/// Numbers of Section 4.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlSummary {
    /// Segments at maximum compression with the prediction horizon inside their trial.
    pub n_segments: usize,
    /// Segments used.
    pub n_used: usize,
    /// Segments whose simulation or optimization failed.
    pub n_failed: usize,
    /// First failure's message, if any.
    pub first_failure: Option<String>,
    /// Share of the successful segments whose true-model height improved (> 0).
    pub improved_share_true: f64,
    /// Improvement of the true model, mm.
    pub improvement_true_mm: FiveNumbers,
    /// Improvement of the identified model (on which the input was optimized), mm.
    pub improvement_identified_mm: FiveNumbers,
    /// Segments where the optimizer ended worse than its start (nominal kept).
    pub optimizer_worse: usize,
    /// Mean optimizer iterations.
    pub mean_iterations: f64,
    /// Prediction error of the height (identified - true), mm.
    pub height_error: ErrorBand,
    /// Prediction error of the velocity, mm/s.
    pub velocity_error: ErrorBand,
    /// Upper bound of the gain a perturbation at its bound could give in pure flight over
    /// the control horizon, `0.5 (d_max / m) T^2`, mm (a scale for the improvements).
    pub free_flight_gain_bound_mm: f64,
}

/// The report of a run (deterministic for a given config: no timings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproReport {
    /// What was run.
    pub config: ReproConfig,
    /// Data statistics.
    pub data: DataStats,
    /// Section 4.1.
    pub identification: IdentSummary,
    /// Section 4.2.
    pub control: ControlSummary,
    /// The paper's numbers.
    pub paper: PaperNumbers,
}

/// Wall-clock seconds of the phases.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Timings {
    /// Data generation.
    pub data_s: f64,
    /// Identification.
    pub identification_s: f64,
    /// Control.
    pub control_s: f64,
}

/// A run: the report plus what the figures need.
#[derive(Debug, Clone)]
pub struct ReproOutput {
    /// The report.
    pub report: ReproReport,
    /// The data.
    pub data: HopperData,
    /// Section 4.1 (model, scatter, representation errors).
    pub ident: IdentOutcome,
    /// Section 4.2 per segment.
    pub control: ControlOutcome,
    /// Timings.
    pub timings: Timings,
}

/// Which phase a progress callback is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Data generation.
    Data,
    /// Identification.
    Identification,
    /// Control, with the number of segments to do.
    Control(usize),
}

/// Progress callbacks: `start(phase)` when a phase begins, `tick()` after each control segment.
pub trait Progress: Sync {
    /// A phase begins.
    fn start(&self, phase: Phase);
    /// One unit of the current phase is done.
    fn tick(&self);
}

/// No progress output.
pub struct NoProgress;
impl Progress for NoProgress {
    fn start(&self, _phase: Phase) {}
    fn tick(&self) {}
}

/// Runs Section 4 end to end.
pub fn reproduce(cfg: &ReproConfig, progress: &dyn Progress) -> Result<ReproOutput> {
    cfg.validate()?;
    let mut timings = Timings::default();
    progress.start(Phase::Data);
    let t = Instant::now();
    let data = generate(&cfg.params, &cfg.data)?;
    timings.data_s = t.elapsed().as_secs_f64();
    progress.start(Phase::Identification);
    let t = Instant::now();
    let ident = run_identification(&data, &cfg.ident)?;
    timings.identification_s = t.elapsed().as_secs_f64();
    let n_seg = crate::control::max_compression_segments(
        &data,
        cfg.control
            .prediction_samples
            .max(cfg.control.control_samples),
    )
    .len();
    progress.start(Phase::Control(
        cfg.control.max_segments.map_or(n_seg, |m| m.min(n_seg)),
    ));
    let t = Instant::now();
    let control = run_control(&data, &ident.model, &cfg.control, &|| progress.tick())?;
    timings.control_s = t.elapsed().as_secs_f64();

    let imp_t: Vec<f64> = control
        .segments
        .iter()
        .map(|s| s.improvement_true_mm())
        .collect();
    let imp_i: Vec<f64> = control
        .segments
        .iter()
        .map(|s| s.improvement_identified_mm())
        .collect();
    let dt_ms = 1000.0 * cfg.data.dt();
    let herr: Vec<&Vec<f64>> = control
        .segments
        .iter()
        .map(|s| &s.height_error_mm)
        .collect();
    let verr: Vec<&Vec<f64>> = control
        .segments
        .iter()
        .map(|s| &s.velocity_error_mm_s)
        .collect();
    let n_ok = control.segments.len();
    let horizon_s = cfg.control.control_samples as f64 * cfg.data.dt();
    let csum = ControlSummary {
        n_segments: control.n_segments,
        n_used: control.n_used,
        n_failed: control.failures.len(),
        first_failure: control
            .failures
            .first()
            .map(|(s, m)| format!("trial {}, sample {}: {m}", s.trial, s.sample)),
        improved_share_true: if n_ok > 0 {
            imp_t.iter().filter(|v| **v > 0.0).count() as f64 / n_ok as f64
        } else {
            f64::NAN
        },
        improvement_true_mm: FiveNumbers::of(&imp_t),
        improvement_identified_mm: FiveNumbers::of(&imp_i),
        optimizer_worse: control
            .segments
            .iter()
            .filter(|s| s.optimizer_worse)
            .count(),
        mean_iterations: control
            .segments
            .iter()
            .map(|s| s.iterations as f64)
            .sum::<f64>()
            / n_ok.max(1) as f64,
        height_error: ErrorBand::of(&herr, dt_ms),
        velocity_error: ErrorBand::of(&verr, dt_ms),
        free_flight_gain_bound_mm: 0.5 * cfg.control.perturbation_limit_n / cfg.params.mass_kg
            * horizon_s
            * horizon_s
            * 1000.0,
    };
    let _ = GROUND;
    let report = ReproReport {
        config: cfg.clone(),
        data: data.stats(),
        identification: ident.summary.clone(),
        control: csum,
        paper: PaperNumbers::default(),
    };
    Ok(ReproOutput {
        report,
        data,
        ident,
        control,
        timings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let f = FiveNumbers::of(&[4.0, 0.0, 2.0, 1.0, 3.0]);
        assert_eq!(
            (f.min, f.q1, f.median, f.q3, f.max),
            (0.0, 1.0, 2.0, 3.0, 4.0)
        );
        assert_eq!(quantile_sorted(&[0.0, 10.0], 0.25), 2.5);
        assert!(quantile_sorted(&[], 0.5).is_nan());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn five_numbers_are_ordered_and_bracket_the_data(v in prop::collection::vec(-1e3f64..1e3, 1..40)) {
            let f = FiveNumbers::of(&v);
            prop_assert!(f.min <= f.q1 && f.q1 <= f.median && f.median <= f.q3 && f.q3 <= f.max);
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            prop_assert_eq!((f.min, f.max), (lo, hi));
            // At least half the data are <= the median and at least half >= it.
            let below = v.iter().filter(|x| **x <= f.median).count();
            let above = v.iter().filter(|x| **x >= f.median).count();
            prop_assert!(2 * below >= v.len() && 2 * above >= v.len());
        }
    }

    #[test]
    fn configs_validate_and_mismatched_seeds_are_named() {
        ReproConfig::full(3).validate().unwrap();
        ReproConfig::quick(3).validate().unwrap();
        let mut c = ReproConfig::quick(3);
        c.data.seed = 4;
        assert!(c.validate().unwrap_err().to_string().contains("data.seed"));
    }
}
