//! Time of the exact Clarabel solve against the number of observations T, at the hopper's
//! sizes (s = 2, d = 2..3, T up to ~8100) and for s = 3.
//!
//! Data: T seeded points, a linear ground-truth partition, 3% of labels flipped (as an
//! imperfect assignment would), the default settings. Reports wall time of `fit_partition`
//! (set-up + both solves), iterations, status and the training error, beside the same without
//! the bias polish (stage 1 only), both on all rows at once (`working_set_threshold =
//! usize::MAX`).
//!
//! A second table compares, on the same kind of data at T = 8000 and 20,000, the full solve
//! with the exact working-set solve (the default above 4000 rows): wall time of both and their
//! ratio, the working set's rounds and final rows, the relative objective difference, the
//! largest difference of the scores `w_i . x_t + b_i` over the training points and the training
//! points the two partitions put in different regions.
//!
//! Run: `cargo run --release -p pwa-partition --example scaling`

use std::time::Instant;

use ndarray::{Array1, Array2};
use pwa_core::Partition;
use pwa_partition::{SvmConfig, fit_partition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!(
        "| s | d | T | wall (s) | iterations | status | training error | wall, no bias polish (s) | iterations |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let full_cfg = SvmConfig {
        working_set_threshold: usize::MAX,
        ..SvmConfig::default()
    };
    for (s, d) in [(2usize, 2usize), (2, 3), (3, 3)] {
        for t_len in [1000usize, 2000, 4000, 8100] {
            let (x, labels) = data(s, d, t_len, 42)?;
            let start = Instant::now();
            let fit = fit_partition(x.view(), &labels, s, &full_cfg)?;
            let wall = start.elapsed().as_secs_f64();
            let start = Instant::now();
            let no_polish = SvmConfig {
                polish_biases: false,
                ..full_cfg.clone()
            };
            let fast = fit_partition(x.view(), &labels, s, &no_polish)?;
            let wall_fast = start.elapsed().as_secs_f64();
            println!(
                "| {s} | {d} | {t_len} | {wall:.3} | {} | {} | {:.4} | {wall_fast:.3} | {} |",
                fit.iterations, fit.status, fit.training_misclassification, fast.iterations
            );
        }
    }
    println!();
    println!(
        "| s | d | T | seed | full (s) | working set (s) | ratio | rounds | rows | objective rel. diff | max score diff on the data | points differing |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (s, d) in [(2usize, 2usize), (3, 3)] {
        for t_len in [8000usize, 20000] {
            for seed in [42u64, 43] {
                let (x, labels) = data(s, d, t_len, seed)?;
                let start = Instant::now();
                let full = fit_partition(x.view(), &labels, s, &full_cfg)?;
                let wall_full = start.elapsed().as_secs_f64();
                let start = Instant::now();
                let ws = fit_partition(x.view(), &labels, s, &SvmConfig::default())?;
                let wall_ws = start.elapsed().as_secs_f64();
                let dw = (0..t_len)
                    .map(|t| {
                        let (a, b) = (
                            full.partition.scores(x.row(t)),
                            ws.partition.scores(x.row(t)),
                        );
                        a.iter()
                            .zip(&b)
                            .fold(0.0_f64, |m, (u, v)| m.max((u - v).abs()))
                    })
                    .fold(0.0_f64, f64::max);
                let differ = (0..t_len)
                    .filter(|&t| full.partition.region(x.row(t)) != ws.partition.region(x.row(t)))
                    .count();
                println!(
                    "| {s} | {d} | {t_len} | {seed} | {wall_full:.3} | {wall_ws:.3} | {:.2} | {} | {} | {:.1e} | {dw:.1e} | {differ} |",
                    wall_full / wall_ws,
                    ws.working_set_rounds,
                    ws.working_set_rows,
                    (full.objective - ws.objective).abs() / full.objective.abs().max(1.0),
                );
            }
        }
    }
    Ok(())
}

/// T seeded points of a random linear s-region ground truth in d dimensions, features on very
/// different scales (like heights in mm and velocities in mm/s), 3% of labels flipped.
fn data(
    s: usize,
    d: usize,
    t_len: usize,
    seed: u64,
) -> Result<(Array2<f64>, Vec<usize>), Box<dyn std::error::Error>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w = Array2::from_shape_fn((s, d), |_| rng.random::<f64>() * 2.0 - 1.0);
    let b = Array1::from_shape_fn(s, |_| rng.random::<f64>() * 0.5 - 0.25);
    let truth = Partition::new(w, b)?;
    let x = Array2::from_shape_fn((t_len, d), |(_, k)| {
        (rng.random::<f64>() * 2.0 - 1.0) * 10f64.powi(k as i32 * 2)
    });
    let mut labels: Vec<usize> = (0..t_len)
        .map(|t| {
            let z: Array1<f64> = x
                .row(t)
                .iter()
                .enumerate()
                .map(|(k, v)| v / 10f64.powi(k as i32 * 2))
                .collect();
            truth.region(z.view())
        })
        .collect();
    for l in labels.iter_mut() {
        if rng.random::<f64>() < 0.03 {
            *l = (*l + 1) % s;
        }
    }
    Ok((x, labels))
}
