//! `cargo xtask bench-ident`: identification scored on data it was not fitted on.
//!
//! A seeded family of generated data sets, each with a separate test split: the hopper of
//! Section 4 with restitution, damping ratio, mass and noise varied (`hopper_model::generate`),
//! generic 2- and 3-mode state-space systems measured in full (q = n) or through one output
//! (q < n) with oblique switches and D differing by mode (`pwa_ident::synth::ss_data`), and
//! 3-mode PWARX sets, clean and with 5 % gross outliers (`pwa_ident::synth::arx_data`), and the
//! three-region, two-submodel set of `pwa_ident::synth::shared_submodel_set` fitted with s = 2
//! and `max_region_splits` 2.
//!
//! Per set and seed: misclassification of the assignment (eq. 9, training split; for state
//! space beside it the eq.-9 assignment of the true submodels under the same loss, and their
//! eq.-8 objective over the selection's cost: whether a wrong assignment is the search's or
//! the loss's) and of the
//! learned partition on the test split (modes of the test samples from the partition applied
//! to states estimated from the test outputs, `PwaStateSpaceModel::estimate_states`), beside
//! the same for the true model and partition applied to the same noisy test data; both split
//! into steps with and without a transition in their sample interval; worst relative
//! eigenvalue error and Markov-parameter error over the modes; for the hopper, the largest
//! distance of the learned separating line from the true guard over the data's velocity
//! range; for PWARX, the parameter error; time, peak memory, selection gap. The table gives
//! the worst case over the seeds.
//!
//! `--ss-config JSON` / `--arx-config JSON` overlay settings on every case's configuration
//! (for measuring alternatives), e.g. `--ss-config '{"refit": false}'`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use hopper_model::{AERIAL, DataConfig, GROUND, HopperParams};
use ndarray::array;
use pwa_core::{Dataset, Partition, PwaModel, PwaStateSpaceModel};
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::score::{
    eigenvalue_error, markov_error, matching, misclassification, relative_error,
};
use pwa_ident::ss::{SsConfig, identify_ss};
use pwa_ident::synth::{ArxDataSet, ArxRegions, ArxSpec, InputKind, SsSpec, arx_data, ss_data};
use serde::Serialize;

/// Options of this task.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of seeds per case (the table reports the worst).
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Run only the cases whose name starts with one of these (comma separated), e.g.
    /// `hopper,g2`.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Reduced sizes (a smoke test; the numbers mean little).
    #[arg(long)]
    quick: bool,
    /// Print the row of every seed, not only the worst case.
    #[arg(long)]
    per_seed: bool,
    /// Overlay these settings (JSON object) on every state-space case's `SsConfig`.
    #[arg(long, value_name = "JSON")]
    ss_config: Option<String>,
    /// Overlay these settings (JSON object) on every PWARX case's `ArxConfig`.
    #[arg(long, value_name = "JSON")]
    arx_config: Option<String>,
    /// Also write every row as JSON to this file.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Output window of the state estimate that classifies the test samples, for the learned
    /// and the true model [default: the identification's window].
    #[arg(long, value_name = "W")]
    class_window: Option<usize>,
    /// Write, per state-space case and seed, every training observation (truth, assignment,
    /// refit label, trim flag, partition label, residual under each mode) as CSV into DIR.
    #[arg(long, value_name = "DIR")]
    dump: Option<PathBuf>,
}

/// One data-set family.
#[derive(Clone, Debug)]
enum Family {
    Hopper {
        restitution: f64,
        damping: f64,
        mass: f64,
        /// Noise as a multiple of the default (0.05 mm, 5 mm/s: about 1 % of the ranges).
        noise_scale: f64,
    },
    Ss(SsSpec),
    Arx(ArxSpec),
    /// `pwa_ident::synth::shared_submodel_set`: three regions, two distinct submodels, fitted
    /// with s = 2 (4 trials of 150 samples, this noise).
    Shared {
        noise: f64,
    },
}

#[derive(Clone, Debug)]
struct Case {
    name: String,
    family: Family,
}

fn cases(quick: bool) -> Vec<Case> {
    let mut v = Vec::new();
    let hop = |name: &str, restitution, damping, mass, noise_scale| Case {
        name: name.into(),
        family: Family::Hopper {
            restitution,
            damping,
            mass,
            noise_scale,
        },
    };
    v.push(hop("hopper-c1", 1.0, 0.05, 1.0, 1.0));
    v.push(hop("hopper-c0.8", 0.8, 0.05, 1.0, 1.0));
    v.push(hop("hopper-c0.6", 0.6, 0.05, 1.0, 1.0));
    v.push(hop("hopper-z0.02", 1.0, 0.02, 1.0, 1.0));
    v.push(hop("hopper-z0.08", 1.0, 0.08, 1.0, 1.0));
    v.push(hop("hopper-z0.15", 1.0, 0.15, 1.0, 1.0));
    v.push(hop("hopper-m0.8", 1.0, 0.05, 0.8, 1.0));
    v.push(hop("hopper-m1.25", 1.0, 0.05, 1.25, 1.0));
    v.push(hop("hopper-c0.8-z0.08", 0.8, 0.08, 1.0, 1.0));
    v.push(hop("hopper-noise0.5", 1.0, 0.05, 1.0, 0.5));
    v.push(hop("hopper-noise3", 1.0, 0.05, 1.0, 3.0));
    let (trials, samples) = if quick { (6, 200) } else { (40, 200) };
    let ss = |name: &str, modes, outputs, noise, input, reset| Case {
        name: name.into(),
        family: Family::Ss(SsSpec {
            modes,
            outputs,
            noise,
            input,
            reset,
            trials,
            samples,
            ..SsSpec::default()
        }),
    };
    use InputKind::{Multisine, PerturbedSine};
    v.push(ss("g2-full", 2, 2, 0.01, Multisine, None));
    v.push(ss("g2-full-noise0.5", 2, 2, 0.005, Multisine, None));
    v.push(ss("g2-full-noise3", 2, 2, 0.03, Multisine, None));
    v.push(ss("g2-full-sine", 2, 2, 0.01, PerturbedSine, None));
    v.push(ss("g2-full-reset", 2, 2, 0.01, Multisine, Some(0.8)));
    v.push(ss("g3-full", 3, 2, 0.01, Multisine, None));
    v.push(ss("g2-one", 2, 1, 0.01, Multisine, None));
    v.push(ss("g3-one", 3, 1, 0.01, Multisine, None));
    v.push(Case {
        name: "arx-sectors".into(),
        family: Family::Arx(ArxSpec::default()),
    });
    v.push(Case {
        name: "arx-shared".into(),
        family: Family::Shared { noise: 0.05 },
    });
    v.push(Case {
        name: "arx-outliers".into(),
        family: Family::Arx(ArxSpec {
            regions: ArxRegions::Thresholds,
            noise: 1.0 / 1000f64.sqrt(),
            outlier_fraction: 0.05,
            ..ArxSpec::default()
        }),
    });
    v
}

/// The scores of one case and seed. NaN = not applicable.
#[derive(Clone, Debug, Serialize)]
struct Row {
    case: String,
    seed: u64,
    /// Training samples.
    samples: usize,
    /// Assignment (eq. 9) misclassification on the training split.
    assign_train: f64,
    /// State space: the eq.-9 assignment of the true submodels under the identification's own
    /// loss (same window and output weights) on the training split: how well single
    /// observations can be assigned at all, the noise floor of `assign_train`.
    true_assign_train: f64,
    /// State space: the eq.-8 objective of the true submodels (the same bounded loss) over the
    /// selection's integer cost. Below 1: the truth is better and the candidates or the search
    /// missed it; about 1 or above: the loss does not prefer the truth.
    true_cost_ratio: f64,
    /// Learned partition applied to the identification's own state estimates of the training
    /// split (`SsReport::partition_misclassification`).
    part_train: f64,
    /// Learned partition on the test split: all, steps without / with a transition.
    part_test: [f64; 3],
    /// True partition on the same noisy test data (state estimated by the true model).
    true_test: [f64; 3],
    /// Learned minus true partition's test misclassification (the worst row: the largest
    /// difference over the seeds, not the difference of the worst values).
    excess: f64,
    /// Share of test steps with a transition in their interval.
    transition_share: f64,
    /// Hopper: largest |h(v) - l| of the learned line over the test velocity range (mm).
    line_mm: f64,
    /// Worst relative eigenvalue error over the modes.
    eigenvalues: f64,
    /// Worst relative error of the Markov parameters [D, CB, .., CA^5 B] over the modes.
    markov: f64,
    /// PWARX: worst relative parameter error max_i |theta_i - theta_i*| / |theta_i*|.
    params: f64,
    /// PWARX with outliers: the learned partition's test misclassification of the same system
    /// trained without outliers.
    clean_trained_test: f64,
    /// Identification wall time (s).
    seconds: f64,
    /// Processor time of the identification, user + system over all threads (s): on a shared
    /// machine the wall time grows with the load, this much less.
    cpu_seconds: f64,
    /// Wall time of the selection (eq. 8) alone (s).
    select_seconds: f64,
    /// Peak resident memory during the identification (MiB).
    peak_mib: f64,
    /// Relative gap of the selection and its status.
    gap: f64,
    status: String,
    lp_fractional: bool,
    /// Warnings the pipeline reported.
    warnings: usize,
}

/// User + system processor time of this process so far (s), from /proc/self/stat (fields 14
/// and 15, in USER_HZ = 100 ticks per second on Linux).
fn cpu_time() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // The command name (field 2) may hold spaces: count from the closing parenthesis.
            let rest = &s[s.rfind(')')? + 2..];
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / 100.0)
        })
        .unwrap_or(f64::NAN)
}

/// Resets the peak resident set size of this process (Linux >= 4.0).
pub(crate) fn reset_peak() {
    // Writing 5 to clear_refs resets the peak resident set size (VmHWM), Linux >= 4.0.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The peak resident set size of this process since the last [`reset_peak`], MiB.
pub(crate) fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn overlay<T: Serialize + serde::de::DeserializeOwned>(
    base: &T,
    json: &Option<String>,
) -> anyhow::Result<T> {
    let Some(text) = json else {
        return Ok(serde_json::from_value(serde_json::to_value(base)?)?);
    };
    let mut v = serde_json::to_value(base)?;
    let extra: serde_json::Value = serde_json::from_str(text).context("parsing the overlay")?;
    merge(&mut v, extra);
    serde_json::from_value(v).context("applying the overlay")
}

fn merge(a: &mut serde_json::Value, b: serde_json::Value) {
    match (a, b) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            for (k, v) in b {
                merge(a.entry(k).or_insert(serde_json::Value::Null), v);
            }
        }
        (a, b) => *a = b,
    }
}

/// Per-sample truth of a dataset, and whether sample t's interval holds a transition.
fn truth_of(data: &Dataset) -> (Vec<usize>, Vec<bool>) {
    let mut modes = Vec::new();
    let mut trans = Vec::new();
    for tr in data.trials() {
        let m = tr.modes().expect("generated data carry modes");
        for t in 0..m.len() {
            modes.push(m[t]);
            trans.push(t + 1 < m.len() && m[t + 1] != m[t]);
        }
    }
    (modes, trans)
}

/// Misclassification overall, on steps without and with a transition, under one matching.
fn split_mis(est: &[usize], truth: &[usize], trans: &[bool]) -> [f64; 3] {
    let e: Vec<Option<usize>> = est.iter().map(|&m| Some(m)).collect();
    let map = matching(&e, truth);
    let mut wrong = [0usize; 3];
    let mut count = [0usize; 3];
    for k in 0..est.len() {
        let bad = map.get(est[k]).copied().flatten() != Some(truth[k]);
        let g = if trans[k] { 2 } else { 1 };
        for idx in [0, g] {
            count[idx] += 1;
            wrong[idx] += usize::from(bad);
        }
    }
    let r = |i: usize| {
        if count[i] == 0 {
            f64::NAN
        } else {
            wrong[i] as f64 / count[i] as f64
        }
    };
    [r(0), r(1), r(2)]
}

fn nan_row(case: &str, seed: u64) -> Row {
    Row {
        case: case.into(),
        seed,
        samples: 0,
        assign_train: f64::NAN,
        true_assign_train: f64::NAN,
        true_cost_ratio: f64::NAN,
        part_train: f64::NAN,
        part_test: [f64::NAN; 3],
        true_test: [f64::NAN; 3],
        excess: f64::NAN,
        transition_share: f64::NAN,
        line_mm: f64::NAN,
        eigenvalues: f64::NAN,
        markov: f64::NAN,
        params: f64::NAN,
        clean_trained_test: f64::NAN,
        seconds: f64::NAN,
        cpu_seconds: f64::NAN,
        select_seconds: f64::NAN,
        peak_mib: f64::NAN,
        gap: f64::NAN,
        status: String::new(),
        lp_fractional: false,
        warnings: 0,
    }
}

/// Identifies a state-space model on `train` and scores it on `test` against `truth`.
fn score_ss(
    case: &str,
    seed: u64,
    train: &Dataset,
    test: &Dataset,
    truth: &PwaStateSpaceModel,
    config: &SsConfig,
    guard: Option<f64>,
    dump: &Option<PathBuf>,
    class_window: Option<usize>,
) -> anyhow::Result<Row> {
    let mut row = nan_row(case, seed);
    row.samples = train.n_samples();
    reset_peak();
    let (clock, cpu) = (Instant::now(), cpu_time());
    let (model, report) = identify_ss(train, config)?;
    row.seconds = clock.elapsed().as_secs_f64();
    row.cpu_seconds = cpu_time() - cpu;
    row.select_seconds = report.seconds[2];
    row.peak_mib = peak_mib();
    row.gap = report.selection.gap;
    row.status = format!("{:?}", report.selection.status);
    row.lp_fractional = report.selection.lp_fractional;
    row.warnings = report.warnings.len();
    row.assign_train = report.misclassification.unwrap_or(f64::NAN);
    row.part_train = report.partition_misclassification.unwrap_or(f64::NAN);
    // Mode matching from the training assignment.
    let train_truth: Vec<usize> = report
        .observations
        .iter()
        .map(|&(tr, t)| train.trials()[tr].modes().expect("modes")[t])
        .collect();
    let map = matching(&report.selection.assignment, &train_truth);
    (row.true_assign_train, row.true_cost_ratio) =
        truth_assignment(train, truth, config, &report, &train_truth)?;
    if let Some(dir) = dump {
        dump_observations(dir, case, seed, train, &model, truth, &report, &train_truth)?;
    }
    let (mut eig, mut mk) = (0.0f64, 0.0f64);
    for j in 0..truth.n_modes() {
        let Some(i) = map.iter().position(|m| *m == Some(j)) else {
            eig = f64::INFINITY;
            mk = f64::INFINITY;
            continue;
        };
        eig = eig.max(eigenvalue_error(
            model.submodels[i].a.view(),
            truth.submodels[j].a.view(),
        )?);
        mk = mk.max(markov_error(&model.submodels[i], &truth.submodels[j], 6));
    }
    row.eigenvalues = eig;
    row.markov = mk;
    let (tm, trans) = truth_of(test);
    row.transition_share = trans.iter().filter(|b| **b).count() as f64 / trans.len() as f64;
    let cw = class_window.unwrap_or(report.window);
    let est = model.estimate_states(test, Some(cw))?;
    row.part_test = split_mis(&est.modes, &tm, &trans);
    let tru = truth.estimate_states(test, Some(cw))?;
    row.true_test = split_mis(&tru.modes, &tm, &trans);
    row.excess = row.part_test[0] - row.true_test[0];
    if let Some(l) = guard
        && model.n_modes() == 2
        && model.partition.dim() == 2
    {
        let g = map.iter().position(|m| *m == Some(GROUND)).unwrap_or(0);
        let a = 1 - g;
        let w = model.partition.weights();
        let b = model.partition.biases();
        let (dh, dv, db) = (w[[g, 0]] - w[[a, 0]], w[[g, 1]] - w[[a, 1]], b[g] - b[a]);
        let (vlo, vhi) = test
            .trials()
            .iter()
            .flat_map(|t| t.y().column(1).to_vec())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        row.line_mm = (0..=20)
            .map(|k| {
                let v = vlo + (vhi - vlo) * k as f64 / 20.0;
                (-(dv * v + db) / dh - l).abs()
            })
            .fold(0.0, f64::max);
    }
    Ok(row)
}

/// The true submodels' eq.-9 assignment misclassification and their eq.-8 objective over the
/// selection's integer cost, both under the identification's own loss: window, output weights,
/// bound and smoothing (the outlier cost, when set, caps each observation's loss as in the
/// selection).
fn truth_assignment(
    train: &Dataset,
    truth: &PwaStateSpaceModel,
    config: &SsConfig,
    report: &pwa_ident::ss::SsReport,
    train_truth: &[usize],
) -> anyhow::Result<(f64, f64)> {
    let w = if config.normalize_outputs {
        pwa_core::estimate::output_weights(train)
    } else {
        vec![1.0; train.n_outputs()]
    };
    let observers = truth.observers(report.window, &w)?;
    let obs = &report.observations;
    // Per true mode: the loss at every observation, bounded and smoothed as the selection's.
    let rows: Vec<Vec<f64>> = observers
        .iter()
        .map(|ob| {
            let mut scratch = vec![0.0; ob.scratch_len()];
            let mut row: Vec<f64> = obs
                .iter()
                .map(|&(tr, t)| {
                    let (u, y) = (train.trials()[tr].u(), train.trials()[tr].y());
                    let l = ob.eval(u, y, t, true, &mut scratch);
                    let l = if l.is_nan() { f64::INFINITY } else { l };
                    report
                        .selection_loss_bound
                        .map_or(l, |c| pwa_ident::ss::bounded(l, c))
                })
                .collect();
            pwa_ident::ss::smooth_row(&mut row, obs, config.loss_smoothing);
            row
        })
        .collect();
    let (mut wrong, mut cost) = (0usize, 0.0);
    for o in 0..obs.len() {
        let (j, l) = rows
            .iter()
            .map(|r| r[o])
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("the true model has a mode");
        wrong += usize::from(j != train_truth[o]);
        cost += config.outlier_cost.map_or(l, |r| l.min(r));
    }
    let n = report.observations.len().max(1) as f64;
    Ok((wrong as f64 / n, cost / report.selection.integer_cost))
}

/// Writes the per-observation diagnostics of `--dump`.
fn dump_observations(
    dir: &std::path::Path,
    case: &str,
    seed: u64,
    train: &Dataset,
    model: &PwaStateSpaceModel,
    true_model: &PwaStateSpaceModel,
    report: &pwa_ident::ss::SsReport,
    truth: &[usize],
) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir)?;
    let w = pwa_core::estimate::output_weights(train);
    let mut obsv = model.observers(report.window, &w)?;
    obsv.extend(true_model.observers(report.window, &w)?);
    let mut csv =
        String::from("trial,t,truth,transition,assigned,label,kept,partition_label,weight");
    for i in 0..model.n_modes() {
        write!(csv, ",resid{i}")?;
    }
    for i in 0..true_model.n_modes() {
        write!(csv, ",true_resid{i}")?;
    }
    for r in 0..train.n_outputs() {
        write!(csv, ",y{r}")?;
    }
    csv.push('\n');
    let opt = |v: Option<usize>| v.map_or("-".to_string(), |v| v.to_string());
    for (o, &(tr, t)) in report.observations.iter().enumerate() {
        let m = train.trials()[tr].modes().expect("modes");
        let trans = t + 1 < m.len() && m[t + 1] != m[t];
        write!(
            csv,
            "{tr},{t},{},{},{},{},{},{},{:.3}",
            truth[o],
            u8::from(trans),
            opt(report.selection.assignment[o]),
            opt(report.labels[o]),
            u8::from(report.kept[o]),
            opt(report.partition_labels[o]),
            report.partition_weights[o]
        )?;
        let (u, y) = (train.trials()[tr].u(), train.trials()[tr].y());
        for ob in &obsv {
            let mut scratch = vec![0.0; ob.scratch_len()];
            write!(csv, ",{:.4e}", ob.eval(u, y, t, true, &mut scratch))?;
        }
        for v in y.row(t) {
            write!(csv, ",{v}")?;
        }
        csv.push('\n');
    }
    std::fs::write(dir.join(format!("{case}-{seed}.csv")), csv)?;
    PwaModel::from(model.clone()).save_json(&dir.join(format!("{case}-{seed}.model.json")))?;
    Ok(())
}

fn run_hopper(
    case: &Case,
    seed: u64,
    quick: bool,
    overlay_json: &Option<String>,
    dump: &Option<PathBuf>,
    class_window: Option<usize>,
) -> anyhow::Result<Row> {
    let Family::Hopper {
        restitution,
        damping,
        mass,
        noise_scale,
    } = case.family
    else {
        unreachable!()
    };
    // Another mass on the same spring and damper (the stiffness and the damping coefficient of
    // the nominal 1 kg hopper): the frequency scales by 1 / sqrt(m) and the damping ratio too.
    // (With frequency and ratio fixed, the generator's force being a multiple of the weight,
    // the motion would not depend on the mass at all.)
    let nominal = HopperParams::default();
    let scale = (nominal.mass_kg / mass).sqrt();
    let params = HopperParams {
        restitution,
        damping_ratio: damping * scale,
        natural_frequency_hz: nominal.natural_frequency_hz * scale,
        mass_kg: mass,
        ..nominal
    };
    let base = DataConfig::default();
    let cfg = |s: u64| DataConfig {
        seed: s,
        n_trials: if quick { 8 } else { base.n_trials },
        noise_height_mm: base.noise_height_mm * noise_scale,
        noise_velocity_mm_s: base.noise_velocity_mm_s * noise_scale,
        ..base.clone()
    };
    let train = hopper_model::generate(&params, &cfg(1000 + seed))?;
    let test = hopper_model::generate(&params, &cfg(2000 + seed))?;
    let l = params.rest_length_mm;
    // Ground where h < l (region 0 = GROUND on ties): scores l - h and h - l.
    let part = Partition::new(array![[-1.0, 0.0], [1.0, 0.0]], array![l, -l])?;
    debug_assert_eq!((GROUND, AERIAL), (0, 1));
    let truth =
        hopper_model::hybrid_to_discrete(&hopper_model::true_system(&params)?, cfg(0).dt(), part)?;
    let config = overlay(&hopper_model::ident::paper_ident_config(), overlay_json)?;
    score_ss(
        &case.name,
        seed,
        &train.dataset,
        &test.dataset,
        &truth,
        &config,
        Some(l),
        dump,
        class_window,
    )
}

fn run_generic(
    case: &Case,
    seed: u64,
    overlay_json: &Option<String>,
    dump: &Option<PathBuf>,
    class_window: Option<usize>,
) -> anyhow::Result<Row> {
    let Family::Ss(spec) = &case.family else {
        unreachable!()
    };
    let set = ss_data(spec, seed)?;
    let base = SsConfig {
        order: 2,
        modes: spec.modes,
        segment: if spec.outputs < 2 { 30 } else { 20 },
        ..SsConfig::default()
    };
    let config = overlay(&base, overlay_json)?;
    score_ss(
        &case.name,
        seed,
        &set.train,
        &set.test,
        &set.truth,
        &config,
        None,
        dump,
        class_window,
    )
}

/// PWARX: identify on train, score the partition on the (clean) test regressors.
fn arx_scores(
    set: &ArxDataSet,
    config: &ArxConfig,
) -> anyhow::Result<(f64, f64, f64, pwa_ident::arx::ArxReport, [f64; 2], f64)> {
    reset_peak();
    let (clock, cpu) = (Instant::now(), cpu_time());
    let (model, report) = identify(&set.train, config)?;
    let seconds = [clock.elapsed().as_secs_f64(), cpu_time() - cpu];
    let peak = peak_mib();
    let PwaModel::Arx(model) = model else {
        bail!("not a PWARX model")
    };
    let reg = set.test.regressors(&model.spec)?;
    let truth: Vec<usize> = reg
        .origin
        .iter()
        .map(|&(tr, t)| set.test.trials()[tr].modes().expect("modes")[t])
        .collect();
    let est: Vec<Option<usize>> = reg
        .matrix
        .outer_iter()
        .map(|r| Some(model.mode(r)))
        .collect();
    let mis = misclassification(&est, &truth);
    let map = matching(&est, &truth);
    let mut perr = 0.0f64;
    for (j, th) in set.thetas.iter().enumerate() {
        perr = perr.max(match map.iter().position(|m| *m == Some(j)) {
            Some(i) => relative_error(model.submodels[i].theta(), th.view()),
            None => f64::INFINITY,
        });
    }
    let train_reg = set.train.regressors(&model.spec)?;
    let train_truth: Vec<usize> = train_reg
        .origin
        .iter()
        .map(|&(tr, t)| set.train.trials()[tr].modes().expect("modes")[t])
        .collect();
    let assign = misclassification(&report.assignment, &train_truth);
    Ok((mis, perr, assign, report, seconds, peak))
}

fn run_arx(case: &Case, seed: u64, overlay_json: &Option<String>) -> anyhow::Result<Row> {
    let (spec, set, mut base) = match &case.family {
        Family::Arx(spec) => (
            spec.clone(),
            arx_data(spec, seed)?,
            ArxConfig::new(pwa_core::RegressorSpec::new(1, 0, 1), 3),
        ),
        Family::Shared { noise } => (
            ArxSpec::default(),
            pwa_ident::synth::shared_submodel_set(4, 150, *noise, seed)?,
            ArxConfig {
                max_region_splits: 2,
                ..ArxConfig::new(pwa_core::RegressorSpec::new(0, 0, 0), 2)
            },
        ),
        _ => unreachable!(),
    };
    let spec = &spec;
    if spec.outlier_fraction > 0.0 {
        // rho = (6 sigma)^2, as the fixture tests (docs/pwarx.md).
        base.select.outlier_cost = Some((6.0 * set.noise_std).powi(2));
    }
    let config = overlay(&base, overlay_json)?;
    let (mis, perr, assign, report, seconds, peak) = arx_scores(&set, &config)?;
    let mut row = nan_row(&case.name, seed);
    row.samples = report.origin.len();
    row.assign_train = assign;
    row.part_test = [mis, f64::NAN, f64::NAN];
    row.true_test = [0.0, f64::NAN, f64::NAN];
    row.params = perr;
    row.seconds = seconds[0];
    row.cpu_seconds = seconds[1];
    row.peak_mib = peak;
    row.gap = report.selection.gap;
    row.status = format!("{:?}", report.selection.status);
    row.lp_fractional = report.selection.lp_fractional;
    row.warnings = report.warnings.len();
    if spec.outlier_fraction > 0.0 {
        let clean = ArxSpec {
            outlier_fraction: 0.0,
            ..spec.clone()
        };
        let mut cfg = config.clone();
        cfg.select.outlier_cost = None;
        row.clean_trained_test = arx_scores(&arx_data(&clean, seed)?, &cfg)?.0;
    }
    Ok(row)
}

fn pct(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{:.2}", 100.0 * v)
    }
}

fn num(v: f64, prec: usize) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.prec$}")
    }
}

fn header() {
    println!(
        "| case | seed | assign % | true assign % | true / sel. cost | part train % | part test % (steady / trans) | true part % (steady / trans) | excess pts | trans % | line mm | eig % | markov % | params % | clean-trained % | s (cpu s; selection s) | MiB | gap | status |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
}

fn print_row(r: &Row, seed: &str) {
    println!(
        "| {} | {seed} | {} | {} | {} | {} | {} ({} / {}) | {} ({} / {}) | {} | {} | {} | {} | {} | {} | {} | {} ({}; {}) | {} | {} | {}{} |",
        r.case,
        pct(r.assign_train),
        pct(r.true_assign_train),
        num(r.true_cost_ratio, 4),
        pct(r.part_train),
        pct(r.part_test[0]),
        pct(r.part_test[1]),
        pct(r.part_test[2]),
        pct(r.true_test[0]),
        pct(r.true_test[1]),
        pct(r.true_test[2]),
        pct(r.excess),
        pct(r.transition_share),
        num(r.line_mm, 3),
        pct(r.eigenvalues),
        pct(r.markov),
        pct(r.params),
        pct(r.clean_trained_test),
        num(r.seconds, 1),
        num(r.cpu_seconds, 1),
        num(r.select_seconds, 1),
        num(r.peak_mib, 0),
        if r.gap.is_nan() {
            "-".into()
        } else {
            format!("{:.1e}", r.gap)
        },
        r.status,
        if r.lp_fractional { " (frac)" } else { "" },
    );
}

/// The worst value over the rows of each column (largest error, time, memory, gap; the true
/// partition's numbers are the worst too, for reference). The status shown is the worst seen.
fn worst(rows: &[Row]) -> Row {
    let mut w = rows[0].clone();
    let mx = |a: f64, b: f64| if a.is_nan() || b > a { b } else { a };
    for r in &rows[1..] {
        w.assign_train = mx(w.assign_train, r.assign_train);
        w.true_assign_train = mx(w.true_assign_train, r.true_assign_train);
        w.true_cost_ratio = mx(w.true_cost_ratio, r.true_cost_ratio);
        w.part_train = mx(w.part_train, r.part_train);
        for k in 0..3 {
            w.part_test[k] = mx(w.part_test[k], r.part_test[k]);
            w.true_test[k] = mx(w.true_test[k], r.true_test[k]);
        }
        w.excess = mx(w.excess, r.excess);
        w.transition_share = mx(w.transition_share, r.transition_share);
        w.line_mm = mx(w.line_mm, r.line_mm);
        w.eigenvalues = mx(w.eigenvalues, r.eigenvalues);
        w.markov = mx(w.markov, r.markov);
        w.params = mx(w.params, r.params);
        w.clean_trained_test = mx(w.clean_trained_test, r.clean_trained_test);
        w.seconds = mx(w.seconds, r.seconds);
        w.cpu_seconds = mx(w.cpu_seconds, r.cpu_seconds);
        w.select_seconds = mx(w.select_seconds, r.select_seconds);
        w.peak_mib = mx(w.peak_mib, r.peak_mib);
        w.gap = mx(w.gap, r.gap);
        if r.status != "Optimal" {
            w.status = r.status.clone();
        }
        w.lp_fractional |= r.lp_fractional;
        w.warnings = w.warnings.max(r.warnings);
    }
    w
}

/// Runs the task.
pub fn run(args: Args) -> anyhow::Result<()> {
    let all = cases(args.quick);
    let chosen: Vec<&Case> = all
        .iter()
        .filter(|c| args.only.is_empty() || args.only.iter().any(|o| c.name.starts_with(o)))
        .collect();
    if chosen.is_empty() {
        bail!(
            "--only matches no case; cases: {}",
            all.iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    println!(
        "bench-ident: {} case(s), seeds {}..{}, {} threads{}",
        chosen.len(),
        args.first_seed,
        args.first_seed + args.seeds,
        rayon::current_num_threads(),
        if args.quick { ", quick" } else { "" }
    );
    let mut all_rows = Vec::new();
    let mut worst_rows = Vec::new();
    for case in chosen {
        let mut rows = Vec::new();
        for seed in args.first_seed..args.first_seed + args.seeds {
            let r = match &case.family {
                Family::Hopper { .. } => run_hopper(
                    case,
                    seed,
                    args.quick,
                    &args.ss_config,
                    &args.dump,
                    args.class_window,
                ),
                Family::Ss(_) => {
                    run_generic(case, seed, &args.ss_config, &args.dump, args.class_window)
                }
                Family::Arx(_) | Family::Shared { .. } => run_arx(case, seed, &args.arx_config),
            }
            .with_context(|| format!("case {}, seed {seed}", case.name))?;
            if args.per_seed {
                if rows.is_empty() && all_rows.is_empty() {
                    header();
                }
                print_row(&r, &seed.to_string());
            } else {
                eprintln!(
                    "  {} seed {seed}: part test {}%, eig {}%, {} s",
                    case.name,
                    pct(r.part_test[0]),
                    pct(r.eigenvalues),
                    num(r.seconds, 1)
                );
            }
            rows.push(r);
        }
        worst_rows.push(worst(&rows));
        all_rows.extend(rows);
    }
    println!();
    println!("Worst over seeds:");
    header();
    for r in &worst_rows {
        print_row(r, "worst");
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&all_rows)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
