//! `cargo xtask bench-candidates`: the PWARX pipeline at many samples, candidate settings side
//! by side in one run.
//!
//! Per size and seed, one generated 3-mode PWARX training set (`pwa_ident::synth::arx_data`,
//! three sectors of the `(y(t-1), u(t-1))` plane, 20 dB, `trials` trials of `T / trials + 1`
//! samples, so `T` regressors) is identified with each variant of the candidate settings
//! (`all`: every regressor a candidate; `default`: `ArxConfig::default()`'s; `random:N`: `N`
//! random centres, seed 0; `every:K`: every `K`-th regressor). Printed per run: wall-clock
//! seconds of each stage (`StageTimings`), peak resident memory of the run, the number of
//! candidates fitted, the selection's certificate (integer cost, LP bound, gap, status) and
//! whether the eq.-9 assignment (up to the numbering of the modes) and the selected centres
//! equal those of the first variant, the partition's training misclassification, the
//! refinement's alternations, the number of rows whose final mode differs from the first
//! variant's and a fingerprint of the assignment, final modes and centres (to compare
//! binaries). The
//! last table is the worst case over the seeds per size and variant.

use std::time::Instant;

use anyhow::{Context, bail};
use pwa_ident::arx::{ArxConfig, ArxReport, identify};
use pwa_ident::candidates::Sampling;
use pwa_ident::score::same_labelling;
use pwa_ident::synth::{ArxRegions, ArxSpec, arx_data};

use crate::bench_ident::{peak_mib, reset_peak};

/// Options of this task.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Numbers of regressors `T` (comma separated).
    #[arg(long, value_delimiter = ',', default_value = "20000")]
    sizes: Vec<usize>,
    /// Number of seeds per size.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 100)]
    first_seed: u64,
    /// Trials of the generated data (each of `T / trials + 1` samples).
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Candidate settings compared (comma separated): `all`, `default`, `fullsvm`, `random:N`,
    /// `every:K`,
    /// `priced:N[:R]` (`Sampling::Priced`, threshold 0, `initial = N`, `per_round = R`, default
    /// 400). The
    /// first is the reference of the "same" columns.
    #[arg(long, value_delimiter = ',', default_value = "all,default")]
    variants: Vec<String>,
    /// 5 % gross outliers in the training outputs, with the outlier cost `(6 sigma)^2`.
    #[arg(long)]
    outliers: bool,
    /// Noise of the equation error, a fraction of the noise-free output's standard deviation.
    #[arg(long, default_value_t = 0.1)]
    noise: f64,
}

/// What one run measured.
struct Run {
    variant: String,
    seconds: f64,
    report: ArxReport,
    peak_mib: f64,
}

fn variant_config(name: &str) -> anyhow::Result<ArxConfig> {
    let mut c = ArxConfig::new(pwa_core::RegressorSpec::new(1, 0, 1), 3);
    let parse = |v: &str| -> anyhow::Result<usize> {
        v.parse()
            .with_context(|| format!("variant `{name}`: `{v}` is not a count"))
    };
    match name.split_once(':') {
        None if name == "all" => c.candidates.sampling = Sampling::All,
        None if name == "default" => {}
        None if name == "fullsvm" => c.svm.working_set_threshold = usize::MAX,
        Some(("random", n)) => {
            c.candidates.sampling = Sampling::Random {
                count: parse(n)?,
                seed: 0,
            }
        }
        Some(("every", k)) => c.candidates.sampling = Sampling::Every { step: parse(k)? },
        Some(("priced", rest)) => {
            let (initial, per_round) = rest.split_once(':').unwrap_or((rest, "400"));
            c.candidates.sampling = Sampling::Priced {
                threshold: 0,
                initial: parse(initial)?,
                per_round: parse(per_round)?,
            }
        }
        _ => bail!(
            "unknown variant `{name}` (all, default, fullsvm, random:N, every:K, priced:N[:R])"
        ),
    }
    Ok(c)
}

/// A fingerprint of what the run selected, to compare runs of different binaries: an FNV-1a
/// hash of the eq.-9 assignment and the final modes (each with the modes numbered by first
/// appearance, so up to their numbering) and of the sorted selected centres.
fn fingerprint(report: &ArxReport) -> String {
    fn canonical(labels: &[Option<usize>]) -> Vec<usize> {
        let mut seen: Vec<usize> = Vec::new();
        labels
            .iter()
            .map(|l| match l {
                None => usize::MAX,
                Some(m) => seen.iter().position(|x| x == m).unwrap_or_else(|| {
                    seen.push(*m);
                    seen.len() - 1
                }),
            })
            .collect()
    }
    let mut centres = report.selected_centres.clone();
    centres.sort_unstable();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let words = canonical(&report.assignment)
        .into_iter()
        .chain([usize::MAX - 1])
        .chain(canonical(&report.modes))
        .chain([usize::MAX - 1])
        .chain(centres);
    for w in words {
        for b in (w as u64).to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

/// Worst case of one size and variant: T, variant, total s, MiB, gap, all same assignment,
/// partition s, most rows whose final mode differs.
type Worst = (usize, String, f64, f64, f64, bool, f64, usize);

/// Runs the task.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.variants.is_empty() || args.trials == 0 {
        bail!("need at least one variant and one trial");
    }
    let configs = args
        .variants
        .iter()
        .map(|v| variant_config(v))
        .collect::<anyhow::Result<Vec<_>>>()?;
    println!(
        "bench-candidates: sizes {:?}, seeds {}..{}, {} trials, variants {:?}, {} threads{}",
        args.sizes,
        args.first_seed,
        args.first_seed + args.seeds,
        args.trials,
        args.variants,
        rayon::current_num_threads(),
        if args.outliers { ", 5 % outliers" } else { "" }
    );
    println!(
        "| T | seed | variant | total s | cand s | loss s | select s | part s | MiB | N | rows | \
         rounds | integer cost | lower bound | gap | status | same assign | same centres | \
         part miscl | refine its | modes differ | fingerprint |"
    );
    println!(
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    // (T, variant) -> worst total s, worst MiB, worst gap, all same, worst partition s, most
    // rows whose final mode differs.
    let mut worst: Vec<Worst> = Vec::new();
    for &t in &args.sizes {
        let samples = t / args.trials + 1;
        for seed in args.first_seed..args.first_seed + args.seeds {
            let spec = ArxSpec {
                regions: ArxRegions::Sectors,
                trials: args.trials,
                samples,
                outlier_fraction: if args.outliers { 0.05 } else { 0.0 },
                noise: args.noise,
            };
            let set = arx_data(&spec, seed)?;
            let mut runs: Vec<Run> = Vec::new();
            for (name, base) in args.variants.iter().zip(&configs) {
                let mut config = base.clone();
                if args.outliers {
                    config.select.outlier_cost = Some((6.0 * set.noise_std).powi(2));
                }
                reset_peak();
                let clock = Instant::now();
                let (_, report) = identify(&set.train, &config)
                    .with_context(|| format!("T = {t}, seed {seed}, variant {name}"))?;
                let seconds = clock.elapsed().as_secs_f64();
                runs.push(Run {
                    variant: name.clone(),
                    seconds,
                    report,
                    peak_mib: peak_mib(),
                });
            }
            let reference = &runs[0].report;
            for r in &runs {
                let tm = &r.report.timings;
                let sel = &r.report.selection;
                let same_assign = same_labelling(&r.report.assignment, &reference.assignment);
                let same_centres = r.report.selected_centres == reference.selected_centres;
                let modes_differ = r
                    .report
                    .modes
                    .iter()
                    .zip(&reference.modes)
                    .filter(|(a, b)| a != b)
                    .count();
                println!(
                    "| {} | {seed} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.0} | {} | {} | \
                     {} | {:.6e} | {:.6e} | {:.1e} | {:?} | {} | {} | {:.5} | {} | {} | {} |",
                    r.report.origin.len(),
                    r.variant,
                    r.seconds,
                    tm.candidates,
                    tm.loss,
                    tm.selection,
                    tm.partition,
                    r.peak_mib,
                    r.report.n_candidates,
                    r.report.candidates_in_lp,
                    r.report.pricing_rounds,
                    sel.integer_cost,
                    sel.lower_bound,
                    sel.gap,
                    sel.status,
                    same_assign,
                    same_centres,
                    r.report.partition_misclassification,
                    r.report.refinement_iterations,
                    modes_differ,
                    fingerprint(&r.report),
                );
                match worst.iter_mut().find(|w| w.0 == t && w.1 == r.variant) {
                    Some(w) => {
                        w.2 = w.2.max(r.seconds);
                        w.3 = w.3.max(r.peak_mib);
                        w.4 = w.4.max(sel.gap);
                        w.5 &= same_assign;
                        w.6 = w.6.max(tm.partition);
                        w.7 = w.7.max(modes_differ);
                    }
                    None => worst.push((
                        t,
                        r.variant.clone(),
                        r.seconds,
                        r.peak_mib,
                        sel.gap,
                        same_assign,
                        tm.partition,
                        modes_differ,
                    )),
                }
            }
        }
    }
    println!();
    println!("worst case over the seeds:");
    println!(
        "| T | variant | total s | part s | MiB | gap | same assignment on every seed | \
         most modes differ |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (t, v, s, mib, gap, same, part, differ) in &worst {
        println!("| {t} | {v} | {s:.2} | {part:.2} | {mib:.0} | {gap:.1e} | {same} | {differ} |");
    }
    Ok(())
}
