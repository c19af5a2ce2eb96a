//! `cargo xtask bench-select`: the dedicated selection solver against Clarabel, side by side, on
//! loss matrices from local-least-squares PWARX candidates (N = T), with and without gross
//! output outliers, plus a matrix-free run.
//!
//! The data generator is self-contained and seeded (ChaCha8): a 3-mode PWARX with regressor
//! `phi_t = (y(t-1), u(t-1), 1)`, the mode chosen by `u(t-1)` in thirds of `[-1, 1]`, noise at
//! 30 dB SNR. Candidate `k` is the least-squares fit on regressor `k` and its `c` nearest
//! neighbours (standardized regressor space, brute force); `L[k, t] = (y_t - theta_k . phi_t)^2`.

use std::time::Instant;

use anyhow::Context;
use ndarray::Array2;
use pwa_select::{
    LossOracle, RestrictedSolver, SelectConfig, SelectStatus, Selection, SolverChoice,
};

use crate::pmedian;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Options of this task.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Problem sizes N = T (comma separated).
    #[arg(long, value_delimiter = ',', default_value = "500,2000,8000")]
    sizes: Vec<usize>,
    /// Also run the matrix-free solver at this N = T (0 = skip).
    #[arg(long, default_value_t = 0)]
    matrix_free: usize,
    /// Also run every size with 5% gross output outliers (plain loss, and with outlier cost).
    #[arg(long)]
    outliers: bool,
    /// Run only these variants (comma separated: clean, outliers, outliers+rho; default all
    /// that `--outliers` enables).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Number of modes s.
    #[arg(long, default_value_t = 3)]
    modes: usize,
    /// Neighbours c of each local least-squares fit.
    #[arg(long, default_value_t = 10)]
    neighbours: usize,
    /// Run Clarabel on the full LP only up to this N (it takes about a minute at 500).
    #[arg(long, default_value_t = 600)]
    clarabel_max: usize,
    /// Relative gap requested.
    #[arg(long, default_value_t = 1e-6)]
    gap: f64,
    /// Candidates kept per observation in the restricted LP (`SelectConfig::keep_per_observation`).
    #[arg(long, default_value_t = SelectConfig::default().keep_per_observation)]
    keep: usize,
    /// Candidates added per column-generation round (`SelectConfig::columns_per_iteration`).
    #[arg(long, default_value_t = SelectConfig::default().columns_per_iteration)]
    columns: usize,
    /// Restricted-LP solver of the dedicated solver: `cutting-plane` (default), `interior-point`
    /// or `clarabel`.
    #[arg(long, default_value = "cutting-plane")]
    restricted: String,
    /// Cuts per restricted LP before the interior-point fallback, per 2000 observations
    /// (`SelectConfig::max_cuts`).
    #[arg(long, default_value_t = SelectConfig::default().max_cuts)]
    max_cuts: usize,
    /// Threads (0 = rayon's default, all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Seeds of the generator (comma separated; every case runs once per seed).
    #[arg(long, value_delimiter = ',', default_value = "7")]
    seed: Vec<u64>,
    /// Instance family: `pwarx` (loss matrices of local least-squares PWARX candidates) or
    /// `pmedian` (random geometric graphs and Euclidean instances, see `pmedian.rs`).
    #[arg(long, default_value = "pwarx")]
    family: String,
    /// PWARX: signal-to-noise ratios in dB (comma separated; every value is a case).
    #[arg(long, value_delimiter = ',', default_value = "30")]
    snr_db: Vec<f64>,
    /// PWARX: fraction of gross output outliers in the outlier variants.
    #[arg(long, default_value_t = 0.05)]
    outlier_fraction: f64,
    /// PWARX: ranges `LO-HI` of the outliers' magnitude in standard deviations of the output
    /// (comma separated; every range is a case).
    #[arg(long, value_delimiter = ',', default_value = "5-10")]
    outlier_magnitude: Vec<String>,
    /// PWARX: mode sizes, `equal` (thirds of the input range) or `skewed` (10%, 70%, 20%)
    /// (comma separated; every value is a case).
    #[arg(long, value_delimiter = ',', default_value = "equal")]
    mode_sizes: Vec<String>,
    /// p-median: numbers of vertices (comma separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "100,200,300,400,500,600,700,800,900"
    )]
    pm_sizes: Vec<usize>,
    /// p-median: kinds, `graph` and/or `euclid` (comma separated).
    #[arg(long, value_delimiter = ',', default_value = "graph,euclid")]
    pm_kinds: Vec<String>,
    /// p-median: values of p (comma separated; default 5, 10, n/10, n/5, n/3).
    #[arg(long, value_delimiter = ',')]
    pm_p: Vec<usize>,
    /// p-median: neighbours k of each vertex in the random geometric graph.
    #[arg(long, default_value_t = 5)]
    pm_neighbours: usize,
    /// Seconds the branch-and-bound may take after the LP (`SelectConfig::integer_time_limit`;
    /// 0 = LP only).
    #[arg(long, default_value_t = SelectConfig::default().integer_time_limit)]
    integer_time_limit: f64,
    /// Also solve the full LP by HiGHS' single-threaded dual simplex through
    /// `scripts/highs_select.py` (needs `python3` with `highspy`), side by side.
    #[arg(long)]
    highs: bool,
}

/// How a PWARX data set is generated (defaults: the original benchmark).
#[derive(Clone, Copy, Debug)]
pub struct PwarxSpec {
    /// Observations = candidates.
    pub t: usize,
    /// Neighbours of each local fit.
    pub c: usize,
    /// Whether gross output outliers are added.
    pub outliers: bool,
    /// Seed.
    pub seed: u64,
    /// Signal-to-noise ratio in dB.
    pub snr_db: f64,
    /// Probability that an output is a gross outlier.
    pub outlier_fraction: f64,
    /// Outlier magnitude range in output standard deviations.
    pub magnitude: (f64, f64),
    /// Thresholds of `u(t-1)` between the modes.
    pub split: (f64, f64),
}

impl PwarxSpec {
    /// The original benchmark's data set.
    pub fn new(t: usize, c: usize, outliers: bool, seed: u64) -> Self {
        Self {
            t,
            c,
            outliers,
            seed,
            snr_db: 30.0,
            outlier_fraction: 0.05,
            magnitude: (5.0, 10.0),
            split: (-1.0 / 3.0, 1.0 / 3.0),
        }
    }
}

/// Regressors, outputs and candidate parameters of one generated problem.
pub struct Problem {
    /// Regressors `(y(t-1), u(t-1), 1)`, `T x 3`.
    phi: Vec<[f64; 3]>,
    /// Outputs `y_t`, length `T`.
    y: Vec<f64>,
    /// Candidate parameters, `N x 3`.
    theta: Vec<[f64; 3]>,
    /// Noise variance (for the outlier cost).
    noise_var: f64,
}

const THETA_TRUE: [[f64; 3]; 3] = [[0.5, 1.0, 0.4], [-0.6, 0.4, 0.0], [0.3, -1.0, -0.5]];

fn mode_of(u: f64, split: (f64, f64)) -> usize {
    if u < split.0 {
        0
    } else if u <= split.1 {
        1
    } else {
        2
    }
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller, so the stream depends on rand_chacha only.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A seeded PWARX data set with `t` observations and its `t` local least-squares candidates.
pub fn generate(spec: &PwarxSpec) -> Problem {
    let (t, c, outliers) = (spec.t, spec.c, spec.outliers);
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let u: Vec<f64> = (0..=t).map(|_| rng.random_range(-1.0..1.0)).collect();
    let simulate = |noise: &[f64]| {
        let mut y = vec![0.0; t + 1];
        for i in 1..=t {
            let th = THETA_TRUE[mode_of(u[i - 1], spec.split)];
            y[i] = th[0] * y[i - 1] + th[1] * u[i - 1] + th[2] + noise[i];
        }
        y
    };
    let clean = simulate(&vec![0.0; t + 1]);
    let mean = clean.iter().sum::<f64>() / clean.len() as f64;
    let var = clean.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / clean.len() as f64;
    let noise_var = var / 10f64.powf(spec.snr_db / 10.0);
    let noise: Vec<f64> = (0..=t)
        .map(|_| noise_var.sqrt() * gauss(&mut rng))
        .collect();
    let mut y = simulate(&noise);
    if outliers {
        let sd = var.sqrt();
        for v in y.iter_mut().skip(1) {
            if rng.random::<f64>() < spec.outlier_fraction {
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let (lo, hi) = spec.magnitude;
                *v += sign * sd * rng.random_range(lo..hi);
            }
        }
    }
    let phi: Vec<[f64; 3]> = (1..=t).map(|i| [y[i - 1], u[i - 1], 1.0]).collect();
    let yt: Vec<f64> = y[1..].to_vec();
    // Standardized regressor space for the neighbours.
    let std_of = |f: &dyn Fn(&[f64; 3]) -> f64| {
        let m = phi.iter().map(f).sum::<f64>() / t as f64;
        let v = phi.iter().map(|p| (f(p) - m).powi(2)).sum::<f64>() / t as f64;
        (m, v.sqrt().max(1e-12))
    };
    let (m0, s0) = std_of(&|p| p[0]);
    let (m1, s1) = std_of(&|p| p[1]);
    let xs: Vec<[f64; 2]> = phi
        .iter()
        .map(|p| [(p[0] - m0) / s0, (p[1] - m1) / s1])
        .collect();
    let theta: Vec<[f64; 3]> = (0..t)
        .into_par_iter()
        .with_min_len(64)
        .map(|k| {
            // c nearest neighbours of k (k itself included at distance 0), brute force.
            let mut near: Vec<(f64, usize)> = Vec::with_capacity(c + 2);
            for (j, x) in xs.iter().enumerate() {
                let d = (x[0] - xs[k][0]).powi(2) + (x[1] - xs[k][1]).powi(2);
                if near.len() <= c || d < near[near.len() - 1].0 {
                    let pos = near.partition_point(|&(e, i)| (e, i) < (d, j));
                    near.insert(pos, (d, j));
                    near.truncate(c + 1);
                }
            }
            // Normal equations with a tiny ridge, solved by Gaussian elimination.
            let mut a = [[0.0f64; 3]; 3];
            let mut b = [0.0f64; 3];
            for &(_, j) in &near {
                for r in 0..3 {
                    b[r] += phi[j][r] * yt[j];
                    for s in 0..3 {
                        a[r][s] += phi[j][r] * phi[j][s];
                    }
                }
            }
            for (r, row) in a.iter_mut().enumerate() {
                row[r] += 1e-9 * (1.0 + row[r]);
            }
            solve3(a, b)
        })
        .collect();
    Problem {
        phi,
        y: yt,
        theta,
        noise_var,
    }
}

fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> [f64; 3] {
    for col in 0..3 {
        let piv = (col..3)
            .max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        b.swap(col, piv);
        let d = a[col][col];
        if d.abs() < 1e-300 {
            continue;
        }
        for r in col + 1..3 {
            let f = a[r][col] / d;
            for s in col..3 {
                a[r][s] -= f * a[col][s];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for r in (0..3).rev() {
        let mut acc = b[r];
        for s in r + 1..3 {
            acc -= a[r][s] * x[s];
        }
        x[r] = if a[r][r].abs() < 1e-300 {
            0.0
        } else {
            acc / a[r][r]
        };
    }
    x
}

impl Problem {
    fn loss(&self, k: usize, t: usize) -> f64 {
        let (th, p) = (&self.theta[k], &self.phi[t]);
        let r = self.y[t] - (th[0] * p[0] + th[1] * p[1] + th[2]);
        r * r
    }

    fn dense(&self) -> Array2<f64> {
        let (n, t) = (self.theta.len(), self.y.len());
        let mut m = Array2::zeros((n, t));
        m.as_slice_mut()
            .expect("standard layout")
            .par_chunks_mut(t)
            .enumerate()
            .for_each(|(k, row)| self.fill_rows(k..k + 1, row));
        m
    }
}

impl LossOracle for Problem {
    fn n_candidates(&self) -> usize {
        self.theta.len()
    }
    fn n_observations(&self) -> usize {
        self.y.len()
    }
    fn fill_rows(&self, candidates: std::ops::Range<usize>, out: &mut [f64]) {
        let t = self.y.len();
        for (i, k) in candidates.enumerate() {
            for (j, o) in out[i * t..(i + 1) * t].iter_mut().enumerate() {
                *o = self.loss(k, j);
            }
        }
    }
}

/// Peak resident memory of this process so far (VmHWM), in MiB.
fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn row(case: &str, n: usize, sel: &Selection, extra: &str) {
    println!(
        "{case:<14} {n:>6} {:<10} {:>9.3} {:>6} {:>5} {:>6} {:>10.2e} {:>10.2e} {:<14} {:>8.0} {extra}",
        if sel.solver.starts_with("exact") {
            "clarabel"
        } else {
            "dedicated"
        },
        sel.seconds,
        sel.passes,
        sel.iterations,
        sel.active_candidates,
        sel.gap,
        sel.lp_gap,
        format!("{:?}", sel.status),
        peak_mib(),
    );
}

/// What HiGHS reported for the full LP (`scripts/highs_select.py`).
struct Highs {
    value: f64,
    seconds: f64,
    status: String,
}

/// Writes `m` as a little-endian float64 `.npy` file (C order).
fn write_npy(path: &std::path::Path, m: &Array2<f64>) -> anyhow::Result<()> {
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }}",
        m.nrows(),
        m.ncols()
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + 8 * m.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for x in m.iter() {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Solves the full LP of `loss` by HiGHS' dual simplex on one thread, through the script.
fn run_highs(loss: &Array2<f64>, s: usize, rho: Option<f64>) -> anyhow::Result<Highs> {
    let dir = std::env::temp_dir().join(format!("bench-select-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("loss.npy");
    write_npy(&path, loss)?;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/highs_select.py");
    let mut cmd = std::process::Command::new("python3");
    cmd.arg(script).arg(&path).arg("--modes").arg(s.to_string());
    if let Some(r) = rho {
        cmd.arg("--outlier-cost").arg(format!("{r:e}"));
    }
    let out = cmd
        .output()
        .context("running python3 scripts/highs_select.py")?;
    std::fs::remove_file(&path).ok();
    if !out.status.success() {
        anyhow::bail!(
            "scripts/highs_select.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .context("no JSON line from scripts/highs_select.py")?;
    let v: serde_json::Value = serde_json::from_str(line)?;
    Ok(Highs {
        value: v["value"].as_f64().unwrap_or(f64::NAN),
        seconds: v["seconds"].as_f64().unwrap_or(f64::NAN),
        status: v["status"].as_str().unwrap_or("?").to_string(),
    })
}

/// The settings of the dedicated solver from the options.
fn config(args: &Args, s: usize, restricted: RestrictedSolver) -> SelectConfig {
    let mut cfg = SelectConfig::new(s);
    cfg.gap_tolerance = args.gap;
    cfg.keep_per_observation = args.keep;
    cfg.columns_per_iteration = args.columns;
    cfg.restricted_solver = restricted;
    cfg.max_cuts = args.max_cuts;
    cfg.integer_time_limit = args.integer_time_limit;
    cfg.solver = SolverChoice::Dedicated;
    cfg
}

fn parse_range(r: &str) -> anyhow::Result<(f64, f64)> {
    let (lo, hi) = r
        .split_once('-')
        .with_context(|| format!("--outlier-magnitude: expected LO-HI, got {r}"))?;
    let (lo, hi): (f64, f64) = (lo.trim().parse()?, hi.trim().parse()?);
    if !(lo.is_finite() && hi > lo) {
        anyhow::bail!("--outlier-magnitude: expected LO < HI, got {r}");
    }
    Ok((lo, hi))
}

fn parse_split(m: &str) -> anyhow::Result<(f64, f64)> {
    match m {
        "equal" => Ok((-1.0 / 3.0, 1.0 / 3.0)),
        // 10%, 70%, 20% of the uniform input on [-1, 1].
        "skewed" => Ok((-0.8, 0.6)),
        o => anyhow::bail!("--mode-sizes: expected equal or skewed, got {o}"),
    }
}

/// Runs the task.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build_global()
            .context("building the thread pool")?;
    }
    let restricted = match args.restricted.as_str() {
        "interior-point" => RestrictedSolver::InteriorPoint,
        "cutting-plane" => RestrictedSolver::CuttingPlane,
        "clarabel" => RestrictedSolver::Clarabel,
        other => anyhow::bail!(
            "--restricted: expected interior-point, cutting-plane or clarabel, got {other}"
        ),
    };
    match args.family.as_str() {
        "pwarx" => run_pwarx(&args, restricted),
        "pmedian" => run_pmedian(&args, restricted),
        o => anyhow::bail!("--family: expected pwarx or pmedian, got {o}"),
    }
}

fn run_pmedian(args: &Args, restricted: RestrictedSolver) -> anyhow::Result<()> {
    let kinds = args
        .pm_kinds
        .iter()
        .map(|k| pmedian::Kind::parse(k))
        .collect::<anyhow::Result<Vec<_>>>()?;
    println!(
        "bench-select p-median: gap = {:e}, integer time limit = {} s, graph neighbours = {}, \
         threads = {}, HiGHS: {}",
        args.gap,
        args.integer_time_limit,
        args.pm_neighbours,
        rayon::current_num_threads(),
        if args.highs {
            "dual simplex, 1 thread, full LP"
        } else {
            "not run (--highs)"
        }
    );
    println!(
        "{:<7} {:>4} {:>4} {:>4} {:>9} {:>6} {:>5} {:>6} {:>6} {:>10} {:>10} {:<14} {:>9} {:>8} {:>8}",
        "kind",
        "n",
        "p",
        "seed",
        "seconds",
        "passes",
        "iters",
        "nodes",
        "active",
        "gap",
        "lp_gap",
        "status",
        "highs_s",
        "ratio",
        "peakMiB"
    );
    let (mut total, mut proved, mut worst) = (0usize, 0usize, 0.0f64);
    let mut worst_ratio_p50: f64 = 0.0;
    for &seed in &args.seed {
        for &kind in &kinds {
            for &n in &args.pm_sizes {
                let loss = pmedian::distances(kind, n, args.pm_neighbours, seed);
                let ps = if args.pm_p.is_empty() {
                    pmedian::p_values(n)
                } else {
                    args.pm_p.iter().copied().filter(|&p| p < n).collect()
                };
                for p in ps {
                    let cfg = config(args, p, restricted);
                    let sel = pwa_select::select(loss.view(), &cfg)?;
                    total += 1;
                    proved += usize::from(sel.status == SelectStatus::Optimal);
                    worst = worst.max(sel.seconds);
                    let (hs, ratio, agree) = if args.highs {
                        let h = run_highs(&loss, p, None)?;
                        let ratio = sel.seconds / h.seconds;
                        if p >= 50 {
                            worst_ratio_p50 = worst_ratio_p50.max(ratio);
                        }
                        let agree = (h.value - sel.lp_objective).abs()
                            <= 1e-6 * h.value.abs().max(1e-12)
                            || sel.lower_bound <= h.value * (1.0 + 1e-9);
                        (
                            format!("{:>9.3}", h.seconds),
                            format!("{ratio:>8.2}"),
                            format!(
                                " highs {} LP {:.9e} (bound <= HiGHS LP: {agree})",
                                h.status, h.value
                            ),
                        )
                    } else {
                        ("-".into(), "-".into(), String::new())
                    };
                    println!(
                        "{:<7} {n:>4} {p:>4} {seed:>4} {:>9.3} {:>6} {:>5} {:>6} {:>6} {:>10.2e} {:>10.2e} {:<14} {hs:>9} {ratio:>8} {:>8.0} cost {:.9e} bound {:.9e}{agree} | {}",
                        kind.name(),
                        sel.seconds,
                        sel.passes,
                        sel.iterations,
                        sel.nodes,
                        sel.active_candidates,
                        sel.gap,
                        sel.lp_gap,
                        format!("{:?}", sel.status),
                        peak_mib(),
                        sel.integer_cost,
                        sel.lower_bound,
                        sel.solver
                    );
                }
            }
        }
    }
    println!(
        "proved optimal: {proved} of {total}; worst time {worst:.2} s; worst time ratio \
         dedicated / HiGHS at p >= 50: {}",
        if args.highs {
            format!("{worst_ratio_p50:.2}")
        } else {
            "not measured".into()
        }
    );
    Ok(())
}

fn run_pwarx(args: &Args, restricted: RestrictedSolver) -> anyhow::Result<()> {
    println!(
        "bench-select: s = {}, c = {}, gap = {:e}, keep = {}, columns = {}, threads = {}",
        args.modes,
        args.neighbours,
        args.gap,
        args.keep,
        args.columns,
        rayon::current_num_threads()
    );
    println!(
        "{:<14} {:>6} {:<10} {:>9} {:>6} {:>5} {:>6} {:>10} {:>10} {:<14} {:>8}",
        "case",
        "N=T",
        "solver",
        "seconds",
        "passes",
        "iters",
        "active",
        "gap",
        "lp_gap",
        "status",
        "peakMiB"
    );
    let mut variants = vec![("clean", false, false)];
    if args.outliers {
        variants.push(("outliers", true, false));
        variants.push(("outliers+rho", true, true));
    }
    if !args.only.is_empty() {
        for o in &args.only {
            if !["clean", "outliers", "outliers+rho"].contains(&o.as_str()) {
                anyhow::bail!("--only: expected clean, outliers or outliers+rho, got {o}");
            }
        }
        variants = [
            ("clean", false, false),
            ("outliers", true, false),
            ("outliers+rho", true, true),
        ]
        .into_iter()
        .filter(|v| args.only.iter().any(|o| o == v.0))
        .collect();
    }
    let magnitudes = args
        .outlier_magnitude
        .iter()
        .map(|r| parse_range(r))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let splits = args
        .mode_sizes
        .iter()
        .map(|m| Ok((m.clone(), parse_split(m)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    // Every combination of the generator's settings is a case; the worst time per variant and
    // size is summarised at the end.
    let mut worst: Vec<(String, usize, f64, String)> = Vec::new();
    for &seed in &args.seed {
        for &snr in &args.snr_db {
            for &mag in &magnitudes {
                for (split_name, split) in &splits {
                    let setting = format!(
                        "seed {seed}, {snr} dB, outliers {}-{} sd, modes {split_name}",
                        mag.0, mag.1
                    );
                    println!("-- {setting}");
                    for &n in &args.sizes {
                        for &(name, outl, use_rho) in &variants {
                            let mut spec = PwarxSpec::new(n, args.neighbours, outl, seed);
                            spec.snr_db = snr;
                            spec.outlier_fraction = args.outlier_fraction;
                            spec.magnitude = mag;
                            spec.split = *split;
                            let sel = run_pwarx_case(args, restricted, &spec, name, use_rho)?;
                            match worst.iter_mut().find(|w| w.0 == name && w.1 == n) {
                                Some(w) if w.2 < sel.seconds => {
                                    w.2 = sel.seconds;
                                    w.3 = setting.clone();
                                }
                                Some(_) => {}
                                None => worst.push((name.into(), n, sel.seconds, setting.clone())),
                            }
                        }
                    }
                }
            }
        }
    }
    if args.matrix_free > 0 {
        let n = args.matrix_free;
        for &(name, outl, use_rho) in &variants {
            let t0 = Instant::now();
            let prob = generate(&PwarxSpec::new(n, args.neighbours, outl, args.seed[0]));
            let gen_s = t0.elapsed().as_secs_f64();
            let mut cfg = config(args, args.modes, restricted);
            cfg.outlier_cost = use_rho.then_some(9.0 * prob.noise_var);
            let sel = pwa_select::select_matrix_free(&prob, &cfg)?;
            row(
                &format!("mfree {name}"),
                n,
                &sel,
                &format!("(data {gen_s:.1} s)"),
            );
        }
    }
    for (name, n, secs, setting) in &worst {
        println!("worst {name:<14} {n:>6}: {secs:.3} s ({setting})");
    }
    println!("peakMiB is the process's VmHWM so far (monotone over the run).");
    Ok(())
}

fn run_pwarx_case(
    args: &Args,
    restricted: RestrictedSolver,
    spec: &PwarxSpec,
    name: &str,
    use_rho: bool,
) -> anyhow::Result<Selection> {
    let n = spec.t;
    let t0 = Instant::now();
    let prob = generate(spec);
    let loss = prob.dense();
    let gen_s = t0.elapsed().as_secs_f64();
    let mut cfg = config(args, args.modes, restricted);
    // rho = 9 noise variances: a residual beyond 3 sigma is not explained by any mode.
    cfg.outlier_cost = use_rho.then_some(9.0 * prob.noise_var);
    let ded = pwa_select::select(loss.view(), &cfg)?;
    row(
        name,
        n,
        &ded,
        &format!("(data {gen_s:.2} s) {}", ded.solver),
    );
    if n <= args.clarabel_max {
        cfg.solver = SolverChoice::Exact;
        let ex = pwa_select::select(loss.view(), &cfg)?;
        let same =
            (ex.lp_objective - ded.lp_objective).abs() <= 1e-6 * ex.lp_objective.abs().max(1e-12);
        row(
            name,
            n,
            &ex,
            &format!(
                "ratio clarabel/dedicated = {:.0}x, LP values agree to 1e-6: {same}",
                ex.seconds / ded.seconds
            ),
        );
    }
    if args.highs {
        let h = run_highs(&loss, args.modes, cfg.outlier_cost)?;
        println!(
            "{name:<14} {n:>6} {:<10} {:>9.3} HiGHS {} LP {:.9e}; dedicated LP {:.9e}, \
             bound {:.9e}; ratio dedicated/HiGHS = {:.3}",
            "highs",
            h.seconds,
            h.status,
            h.value,
            ded.lp_objective,
            ded.lower_bound,
            ded.seconds / h.seconds
        );
    }
    Ok(ded)
}
