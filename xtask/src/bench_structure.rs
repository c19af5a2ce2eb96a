//! `cargo xtask bench-structure`: how often the path over the number of modes
//! ([`pwa_ident::structure::modes_path`]) chooses the true `s`, on seeded PWARX sets with true
//! `s` in {2, ..., 6}, regions of unequal size (the smallest 5% of the data by default) and
//! noise 1% and 5%; and the time of the whole path against one fit at the true `s`, measured
//! side by side on each set. With `--orders`, also how often the order path
//! ([`pwa_ident::order::order_path`], at the true `s`) chooses the true regressor orders
//! `(na, nb) = (1, 0)` among `na = 0..=2`, `nb = 0..=1`. With `--ss`, the same for seeded
//! state-space sets ([`pwa_ident::synth::ss_data`]: n = 2, q = 2, true s 2 and 3, the oblique
//! switches and D differing by mode of bench-ident, noise 1% and 5% of the output range): the
//! modes path `s = 1..=4` and the order path `n = 1..=4` at the true `s`.

use std::io::Write as _;
use std::time::Instant;

use pwa_core::RegressorSpec;
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::order::{Order, order_path};
use pwa_ident::ss::{SsConfig, identify_ss};
use pwa_ident::structure::{
    ChoiceRule, EarlyStop, ModesPoint, Pipeline, StructureConfig, SwitchIntervals, Tolerance,
    ValidationLoss, choose_modes, modes_path, structure_arx_data,
};
use pwa_ident::synth::{SsSpec, ss_data};

/// Arguments of `bench-structure`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// True numbers of modes.
    #[arg(long, value_delimiter = ',', default_value = "2,3,4,5,6")]
    modes: Vec<usize>,
    /// Noise levels (standard deviation as a fraction of the noise-free output's).
    #[arg(long, value_delimiter = ',', default_value = "0.01,0.05")]
    noise: Vec<f64>,
    /// Seeds per (s, noise): FIRST..FIRST+SEEDS (the set's seed is 1000 s + 100 noise index +
    /// seed).
    #[arg(long, default_value_t = 2)]
    seeds: u64,
    /// First seed per (s, noise).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// `StructureConfig::patience` of the paths (0: validate every s; default: the library's).
    #[arg(long)]
    patience: Option<usize>,
    /// Identify on all the data at every s (`StructureConfig::fit_every_s`: the BIC at every
    /// s; default: only at s = 1 and the chosen s, and the `bic` column is then `-`).
    #[arg(long)]
    fit_every_s: bool,
    /// `StructureConfig::early_stop` = `EarlyStop::TurnedUp` (default: the library's,
    /// `Settled`).
    #[arg(long)]
    turned_up: bool,
    /// PWARX: no partition refinement in the validation folds' fits
    /// (`StructureConfig::fold_refinement = false`).
    #[arg(long)]
    no_fold_refinement: bool,
    /// `StructureConfig::validation_integer_time` (seconds; default: the library's).
    #[arg(long)]
    validation_integer_time: Option<f64>,
    /// Share of the smallest mode.
    #[arg(long, default_value_t = 0.05)]
    smallest: f64,
    /// Trials per set.
    #[arg(long, default_value_t = 5)]
    trials: usize,
    /// Samples per trial.
    #[arg(long, default_value_t = 120)]
    samples: usize,
    /// Largest s of the path.
    #[arg(long, default_value_t = 8)]
    max_modes: usize,
    /// Folds of the validation.
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Also choose the regressor orders (na, nb) at the true s on every PWARX set.
    #[arg(long)]
    orders: bool,
    /// Run the state-space family instead of the PWARX one (modes and state order).
    #[arg(long)]
    ss: bool,
    /// PWARX family: `ArxConfig::max_region_splits` of every fit (default: the library's).
    #[arg(long)]
    region_splits: Option<usize>,
    /// Leave out the held-out intervals that hold a switch of any state-space partition
    /// (`SwitchIntervals::Exclude`; default `Auto`: only of a state-only partition).
    #[arg(long)]
    exclude_switches: bool,
    /// PWARX family: `CandidateConfig::neighbours` of every fit (default: the library's).
    #[arg(long)]
    neighbours: Option<usize>,
    /// PWARX family: `ArxConfig::worst_served.rounds` of every fit (default: the library's, 0 =
    /// off): candidates fitted among the observations the selection serves worst.
    #[arg(long)]
    worst_served: Option<usize>,
    /// `StructureConfig::validation_loss` of the paths (`mean`, `median-capped:F`,
    /// `one-mode-capped:F`; default: the library's).
    #[arg(long)]
    validation_loss: Option<ValidationLoss>,
    /// `StructureConfig::tolerance` of the paths (`best-se`, `difference-se`; default: the
    /// library's).
    #[arg(long)]
    tolerance: Option<Tolerance>,
    /// Tolerances of the rule whose choices are printed, for each `--compare` loss, beside the
    /// path's (`a,b` per loss, in this order).
    #[arg(long, value_delimiter = ',', default_value = "best-se,difference-se")]
    compare_tolerances: Vec<Tolerance>,
    /// Validation losses whose choices are printed beside the path's, from the same fold
    /// predictions (`structure::choose_modes`; the early stop followed the path's own loss).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "mean,median-capped:20,one-mode-capped:1"
    )]
    compare: Vec<ValidationLoss>,
    /// Print every point of each path (s, cost, validation error and its standard error).
    #[arg(long)]
    verbose: bool,
    /// PWARX family: write each set's path to `DIR/SET.json` (per `s`: cost, fitted modes,
    /// failures and the held-out interval errors of every trial), for analysis off line.
    #[arg(long)]
    dump: Option<std::path::PathBuf>,
    /// State-space family: trials per set.
    #[arg(long, default_value_t = 10)]
    ss_trials: usize,
    /// State-space family: samples per trial.
    #[arg(long, default_value_t = 100)]
    ss_samples: usize,
    /// State-space family: `SsConfig::window` of every fit (the output window of the state
    /// estimate; default: the library's, `ceil(n / q)` = 1 here).
    #[arg(long)]
    ss_window: Option<usize>,
}

/// Runs the benchmark and prints one line per set and a summary per noise level.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.ss {
        return run_ss(&args);
    }
    let cfg = structure_config(&args, args.max_modes);
    let spec = RegressorSpec::new(1, 0, 1);
    let arx = |s: usize| {
        let mut c = ArxConfig::new(spec, s);
        if let Some(n) = args.region_splits {
            c.max_region_splits = n;
        }
        if let Some(n) = args.neighbours {
            c.candidates.neighbours = Some(n);
        }
        if let Some(n) = args.worst_served {
            c.worst_served.rounds = n;
        }
        c
    };
    println!(
        "bench-structure: PWARX, {} trials x {} samples, smallest mode {:.0}%, path s = 1..={}, \
         {} folds",
        args.trials,
        args.samples,
        100.0 * args.smallest,
        args.max_modes,
        args.folds
    );
    println!(
        "true  noise  seed  chosen  bic  all-iv  paired  rule        path s   fit s   ratio  order  \
         compare ({})",
        compare_names(&args)
    );
    let mut compared: Vec<Vec<usize>> =
        vec![vec![0; compared_rules(&args).len()]; args.noise.len()];
    // Per noise level: (sets, chosen right, BIC right, ratios, orders right).
    type Row = (f64, usize, usize, usize, Vec<f64>, usize, usize, usize);
    let mut summary: Vec<Row> = args
        .noise
        .iter()
        .map(|&n| (n, 0, 0, 0, Vec::new(), 0, 0, 0))
        .collect();
    let grid: Vec<Order> = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (2, 1)]
        .into_iter()
        .map(|(na, nb)| Order::Arx { na, nb })
        .collect();
    for &s_true in &args.modes {
        for (ni, &noise) in args.noise.iter().enumerate() {
            for seed in args.first_seed..args.first_seed + args.seeds {
                let set_seed = 1000 * s_true as u64 + 100 * ni as u64 + seed;
                let data = structure_arx_data(
                    s_true,
                    args.smallest,
                    noise,
                    args.trials,
                    args.samples,
                    set_seed,
                )?;
                let t0 = Instant::now();
                identify(&data, &arx(s_true))?;
                let fit = t0.elapsed().as_secs_f64();
                let out = modes_path(&data, &Pipeline::Arx(arx(1)), &cfg)?;
                if args.verbose {
                    for p in &out.path.points {
                        println!(
                            "      s = {}: cost {:.4e}, fitted modes {:?}, validation {:?} (se {:?}), \
                             all intervals {:?} (se {:?}), switch intervals {}, per trial {:?}, \
                             failures {:?}",
                            p.modes,
                            p.cost,
                            p.fitted_modes,
                            p.validation_error,
                            p.validation_se,
                            p.all_intervals_error,
                            p.all_intervals_se,
                            p.switch_intervals,
                            p.trial_errors,
                            p.failures
                        );
                    }
                }
                if let Some(dir) = &args.dump {
                    dump_path(dir, set_seed, s_true, noise, &out.path)?;
                }
                let path = out.path.seconds;
                if args.verbose {
                    println!(
                        "      seconds: path {path:.2} = fits on all the data {:.2} + cost path \
                         {:.2} + validation {:.2} (s = 1..={}); one fit at the true s {fit:.2}",
                        out.path.fit_seconds,
                        out.path.selection_seconds,
                        out.path.validation_seconds,
                        out.path.validated
                    );
                    let v: Vec<String> = out
                        .path
                        .points
                        .iter()
                        .map(|p| {
                            format!(
                                "{:.2}/{:.2}",
                                p.validation_seconds.0, p.validation_seconds.1
                            )
                        })
                        .collect();
                    println!(
                        "      validation seconds per s (all / selection): {}",
                        v.join(" ")
                    );
                }
                // The least criterion, when every s was fitted on all the data (0 otherwise).
                let bic = out
                    .path
                    .points
                    .iter()
                    .map(|p| Some((p.criterion?, p.modes)))
                    .collect::<Option<Vec<_>>>()
                    .and_then(|v| v.into_iter().min_by(|a, b| a.0.total_cmp(&b.0)))
                    .map_or(0, |b| b.1);
                let rule = match out.path.rule {
                    ChoiceRule::OneStandardError => "one-se",
                    ChoiceRule::Criterion => "criterion",
                };
                let order = if args.orders {
                    let o = order_path(&data, &Pipeline::Arx(arx(s_true)), &grid, &cfg)?;
                    Some(o.path.chosen)
                } else {
                    None
                };
                let all_iv = all_intervals_choice(&out.path.points);
                let paired = paired_choice(&out.path.points);
                let cmp = compare(&args, &out.path.points, s_true, &mut compared[ni]);
                println!(
                    "{s_true:>4}  {noise:>5.2}  {set_seed:>4}  {:>6}  {bic:>3}  {:>6}  {:>6}  \
                     {rule:<10}  {path:>6.1}  {fit:>6.2}  {:>6.1}  {}  {cmp}",
                    out.path.chosen,
                    all_iv.map_or("-".into(), |c| c.to_string()),
                    paired.map_or("-".into(), |c| c.to_string()),
                    path / fit,
                    order.map_or("-".into(), |o| o.to_string())
                );
                std::io::stdout().flush()?;
                let e = &mut summary[ni];
                e.1 += 1;
                e.2 += usize::from(out.path.chosen == s_true);
                e.3 += usize::from(bic == s_true);
                e.4.push(path / fit);
                e.5 += usize::from(order == Some(Order::Arx { na: 1, nb: 0 }));
                e.6 += usize::from(all_iv == Some(s_true));
                e.7 += usize::from(paired == Some(s_true));
            }
        }
    }
    for (ni, (noise, sets, right, bic, ratios, orders, all_iv, paired)) in
        summary.iter_mut().enumerate()
    {
        print_compared(&args, *noise, &compared[ni], *sets);
        ratios.sort_by(f64::total_cmp);
        let median = ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN);
        println!(
            "noise {noise:.2}: true s chosen in {right}/{sets} sets ({:.0}%), by BIC alone \
             {bic}/{sets}; path / one fit at the true s: median {median:.1}x, worst {:.1}x",
            100.0 * *right as f64 / *sets as f64,
            ratios.last().copied().unwrap_or(f64::NAN)
        );
        println!(
            "noise {noise:.2}: for comparison, the rule on every interval's error chose the true s \
             in {all_iv}/{sets}, the paired rule in {paired}/{sets}"
        );
        if args.orders {
            println!(
                "noise {noise:.2}: true (na, nb) = (1, 0) chosen in {orders}/{sets} sets ({:.0}%)",
                100.0 * *orders as f64 / *sets as f64
            );
        }
    }
    Ok(())
}

/// The state-space family (`--ss`).
fn run_ss(args: &Args) -> anyhow::Result<()> {
    let cfg = structure_config(args, 4);
    let base = SsConfig {
        order: 2,
        segment: 20,
        window: args.ss_window,
        ..SsConfig::default()
    };
    println!(
        "bench-structure --ss: n = 2, q = 2, {} trials x {} samples, segment {}, window {}, modes \
         path s = 1..=4, order path n = 1..=4 at the true s, {} folds",
        args.ss_trials,
        args.ss_samples,
        base.segment,
        args.ss_window
            .map_or("default".to_string(), |w| w.to_string()),
        args.folds
    );
    println!(
        "true  noise  seed  chosen  all-iv  paired  switches  path s   fit s   ratio  order  gap  \
         compare ({})",
        compare_names(args)
    );
    let mut compared: Vec<Vec<usize>> = vec![vec![0; compared_rules(args).len()]; args.noise.len()];
    let orders: Vec<Order> = (1..=4).map(Order::State).collect();
    type Row = (f64, usize, usize, usize, usize, Vec<f64>, usize, usize);
    let mut summary: Vec<Row> = args
        .noise
        .iter()
        .map(|&n| (n, 0, 0, 0, 0, Vec::new(), 0, 0))
        .collect();
    for s_true in [2usize, 3] {
        for (ni, &noise) in args.noise.iter().enumerate() {
            for seed in args.first_seed..args.first_seed + args.seeds {
                let set_seed = 1000 * s_true as u64 + 100 * ni as u64 + seed;
                let spec = SsSpec {
                    modes: s_true,
                    noise,
                    trials: args.ss_trials,
                    samples: args.ss_samples,
                    ..SsSpec::default()
                };
                let data = ss_data(&spec, set_seed)?.train;
                let t0 = Instant::now();
                identify_ss(
                    &data,
                    &SsConfig {
                        modes: s_true,
                        ..base.clone()
                    },
                )?;
                let fit = t0.elapsed().as_secs_f64();
                let out = modes_path(&data, &Pipeline::Ss(base.clone()), &cfg)?;
                let o = order_path(
                    &data,
                    &Pipeline::Ss(SsConfig {
                        modes: s_true,
                        ..base.clone()
                    }),
                    &orders,
                    &cfg,
                )?;
                let ratio = out.path.seconds / fit;
                if args.verbose {
                    for p in &out.path.points {
                        println!(
                            "      s = {}: cost {:.4e}, validation {:?} (se {:?}), all intervals \
                             {:?} (se {:?}), switch intervals {}, failures {:?}",
                            p.modes,
                            p.cost,
                            p.validation_error,
                            p.validation_se,
                            p.all_intervals_error,
                            p.all_intervals_se,
                            p.switch_intervals,
                            p.failures
                        );
                    }
                }
                let all_iv = all_intervals_choice(&out.path.points);
                let paired = paired_choice(&out.path.points);
                let switches = out
                    .path
                    .points
                    .get(s_true - 1)
                    .map_or(0, |p| p.switch_intervals);
                let cmp = compare(args, &out.path.points, s_true, &mut compared[ni]);
                println!(
                    "{s_true:>4}  {noise:>5.2}  {set_seed:>4}  {:>6}  {:>6}  {:>6}  {switches:>8}  \
                     {:>6.1}  {fit:>6.2}  {ratio:>6.1}  {:>5}  {:>3}  {cmp}",
                    out.path.chosen,
                    all_iv.map_or("-".into(), |c| c.to_string()),
                    paired.map_or("-".into(), |c| c.to_string()),
                    out.path.seconds,
                    o.path.chosen.to_string(),
                    o.path.gap_order.map_or("-".into(), |n| n.to_string())
                );
                std::io::stdout().flush()?;
                let e = &mut summary[ni];
                e.1 += 1;
                e.2 += usize::from(out.path.chosen == s_true);
                e.3 += usize::from(o.path.chosen == Order::State(2));
                e.4 += usize::from(o.path.gap_order == Some(2));
                e.5.push(ratio);
                e.6 += usize::from(all_iv == Some(s_true));
                e.7 += usize::from(paired == Some(s_true));
            }
        }
    }
    for (ni, (noise, sets, right, order, gap, ratios, all_iv, paired)) in
        summary.iter_mut().enumerate()
    {
        print_compared(args, *noise, &compared[ni], *sets);
        ratios.sort_by(f64::total_cmp);
        let pct = |k: usize| 100.0 * k as f64 / *sets as f64;
        println!(
            "noise {noise:.2}: true s chosen in {right}/{sets} sets ({:.0}%); true n = 2 chosen \
             in {order}/{sets} ({:.0}%), singular-value gap at 2 in {gap}/{sets}; path / one fit: \
             median {:.1}x, worst {:.1}x",
            pct(*right),
            pct(*order),
            ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN),
            ratios.last().copied().unwrap_or(f64::NAN)
        );
        println!(
            "noise {noise:.2}: for comparison, the rule on every interval's error chose the true s \
             in {all_iv}/{sets}, the paired rule in {paired}/{sets}"
        );
    }
    Ok(())
}

/// The path settings of the command line.
fn structure_config(args: &Args, max_modes: usize) -> StructureConfig {
    let d = StructureConfig::default();
    StructureConfig {
        max_modes,
        folds: args.folds,
        switch_intervals: switch_intervals(args),
        patience: args.patience.unwrap_or(d.patience),
        fit_every_s: args.fit_every_s,
        early_stop: if args.turned_up {
            EarlyStop::TurnedUp
        } else {
            d.early_stop
        },
        fold_refinement: !args.no_fold_refinement,
        validation_integer_time: args
            .validation_integer_time
            .unwrap_or(d.validation_integer_time),
        validation_loss: args.validation_loss.or(d.validation_loss),
        tolerance: args.tolerance.or(d.tolerance),
        ..d
    }
}

fn switch_intervals(args: &Args) -> SwitchIntervals {
    if args.exclude_switches {
        SwitchIntervals::Exclude
    } else {
        SwitchIntervals::Auto
    }
}

/// The choice of the one-standard-error rule on the errors over every sample interval
/// (switches included: the rule before the switch intervals were left out), for comparison.
fn all_intervals_choice(points: &[ModesPoint]) -> Option<usize> {
    let best = points
        .iter()
        .filter_map(|p| Some((p.all_intervals_error?, p.all_intervals_se?)))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    points
        .iter()
        .find(|p| {
            p.fitted_modes.is_some() && p.all_intervals_error.is_some_and(|e| e <= best.0 + best.1)
        })
        .map(|p| p.modes)
}

/// A paired variant, for comparison: the smallest `s` whose per-trial differences to the `s` of
/// least held-out error have a mean of at most one standard error of those differences.
fn paired_choice(points: &[ModesPoint]) -> Option<usize> {
    let best = points
        .iter()
        .filter(|p| p.validation_error.is_some())
        .min_by(|a, b| {
            a.validation_error
                .unwrap_or(f64::INFINITY)
                .total_cmp(&b.validation_error.unwrap_or(f64::INFINITY))
        })?;
    let b: Vec<f64> = best.trial_errors.iter().copied().collect::<Option<_>>()?;
    points
        .iter()
        .find(|p| {
            let Some(e) = p.trial_errors.iter().copied().collect::<Option<Vec<f64>>>() else {
                return false;
            };
            if p.fitted_modes.is_none() || e.len() != b.len() || e.len() < 2 {
                return false;
            }
            let d: Vec<f64> = e.iter().zip(&b).map(|(x, y)| x - y).collect();
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let var = d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
            mean <= (var / n).sqrt()
        })
        .map(|p| p.modes)
}

/// Writes `path` to `dir/SET.json` (`--dump`).
fn dump_path(
    dir: &std::path::Path,
    set: u64,
    s_true: usize,
    noise: f64,
    path: &pwa_ident::structure::ModesPath,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let points: Vec<serde_json::Value> = path
        .points
        .iter()
        .map(|p| {
            serde_json::json!({
                "s": p.modes,
                "cost": p.cost,
                "fitted_modes": p.fitted_modes,
                "failures": p.failures,
                "trial_intervals": p.trial_intervals,
            })
        })
        .collect();
    let v = serde_json::json!({
        "set": set,
        "true": s_true,
        "noise": noise,
        "chosen": path.chosen,
        "validated": path.validated,
        "points": points,
    });
    std::fs::write(dir.join(format!("{set}.json")), serde_json::to_string(&v)?)?;
    Ok(())
}

/// The `--compare` losses and tolerances, in the order of their choices.
fn compared_rules(args: &Args) -> Vec<(ValidationLoss, Tolerance)> {
    args.compare
        .iter()
        .flat_map(|&l| args.compare_tolerances.iter().map(move |&t| (l, t)))
        .collect()
}

/// The `--compare` losses and tolerances, for the header.
fn compare_names(args: &Args) -> String {
    let t: Vec<String> = args
        .compare_tolerances
        .iter()
        .map(|t| t.to_string())
        .collect();
    let names: Vec<String> = args.compare.iter().map(|l| l.to_string()).collect();
    format!("{}; per loss {}", names.join(" / "), t.join(","))
}

/// The choices of the `--compare` losses and tolerances on one path (`a,b/c,d/...`), counting
/// the right ones.
fn compare(args: &Args, points: &[ModesPoint], s_true: usize, right: &mut [usize]) -> String {
    let d = StructureConfig::default();
    let c: Vec<String> = compared_rules(args)
        .into_iter()
        .zip(right.iter_mut())
        .map(|((loss, tolerance), r)| {
            let c = choose_modes(points, loss, d.se_factor, tolerance);
            *r += usize::from(c == Some(s_true));
            c.map_or("-".into(), |c| c.to_string())
        })
        .collect();
    c.chunks(args.compare_tolerances.len().max(1))
        .map(|g| g.join(","))
        .collect::<Vec<_>>()
        .join("/")
}

/// The summary line of the `--compare` losses at one noise level.
fn print_compared(args: &Args, noise: f64, right: &[usize], sets: usize) {
    let c: Vec<String> = compared_rules(args)
        .iter()
        .zip(right)
        .map(|((l, t), r)| format!("{l} {t} {r}/{sets}"))
        .collect();
    println!(
        "noise {noise:.2}: from the same fold predictions, the true s chosen by {}",
        c.join(", ")
    );
}
