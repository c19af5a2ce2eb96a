//! The priced selection and its path over the price, against brute force on small instances.

use ndarray::Array2;
use proptest::prelude::*;
use pwa_select::{SelectConfig, SelectError, select, select_priced, selection_path};
use rand::{Rng, SeedableRng};

/// A random `n x t` instance: continuous losses in [0, 1) (no ties, almost surely), or {0, 1, 4}
/// (ties and fractional LPs).
fn instance(seed: u64, n: usize, t: usize, discrete: bool) -> Array2<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    Array2::from_shape_fn((n, t), |_| {
        if discrete {
            [0.0, 1.0, 4.0][rng.random_range(0..3)]
        } else {
            rng.random::<f64>()
        }
    })
}

/// `cost(S) = sum_t min(min_{k in S} L_kt, rho)`.
fn cost(loss: &Array2<f64>, set: &[usize], rho: Option<f64>) -> f64 {
    (0..loss.ncols())
        .map(|t| {
            set.iter()
                .map(|&k| loss[[k, t]])
                .fold(rho.unwrap_or(f64::INFINITY), f64::min)
        })
        .sum()
}

/// Every subset (as a sorted list) of `0..n`, the empty one included.
fn subsets(n: usize) -> Vec<Vec<usize>> {
    (0u32..1 << n)
        .map(|m| (0..n).filter(|&k| m >> k & 1 == 1).collect())
        .collect()
}

/// Brute-force constrained optimum at budget `s` (at most `s`, nonempty unless rho).
fn brute_constrained(loss: &Array2<f64>, s: usize, rho: Option<f64>) -> f64 {
    subsets(loss.nrows())
        .iter()
        .filter(|set| set.len() <= s && (rho.is_some() || !set.is_empty()))
        .map(|set| cost(loss, set, rho))
        .fold(f64::INFINITY, f64::min)
}

/// Brute-force priced optimum and its optimal subsets (within `1e-12` relative).
fn brute_priced(loss: &Array2<f64>, lambda: f64, rho: Option<f64>) -> (f64, Vec<Vec<usize>>) {
    let all: Vec<(f64, Vec<usize>)> = subsets(loss.nrows())
        .into_iter()
        .filter(|set| rho.is_some() || !set.is_empty())
        .map(|set| (cost(loss, &set, rho) + lambda * set.len() as f64, set))
        .collect();
    let best = all.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let tol = 1e-12 * best.abs().max(1.0);
    let sets = all
        .into_iter()
        .filter(|p| p.0 <= best + tol)
        .map(|p| p.1)
        .collect();
    (best, sets)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// The path: constrained costs nonincreasing in `s`, every bound below the brute-force
    /// optimum (constrained at each `s`, priced at many prices), every priced answer equal to
    /// the brute-force optimum, each price interval giving its own `s`, and where the priced
    /// optimum is unique it is the constrained solution at its size.
    #[test]
    fn path_is_monotone_certified_and_agrees_with_brute_force(
        seed in 0u64..1_000_000, n in 2usize..7, t in 3usize..12, discrete in any::<bool>(),
        with_rho in any::<bool>(), max_frac in 0.3f64..1.0,
    ) {
        let loss = instance(seed, n, t, discrete);
        let rho = with_rho.then_some(if discrete { 2.0 } else { 0.6 });
        let cfg = SelectConfig { outlier_cost: rho, ..SelectConfig::default() };
        let max = ((n as f64 * max_frac).ceil() as usize).clamp(1, n);
        let path = selection_path(loss.view(), &cfg, max).unwrap();
        prop_assert_eq!(path.points.len(), max);
        for (i, p) in path.points.iter().enumerate() {
            prop_assert_eq!(p.modes, i + 1);
            let truth = brute_constrained(&loss, p.modes, rho);
            prop_assert!(p.bound <= truth + 1e-9 * truth.abs().max(1.0), "s {} bound {} > {truth}", p.modes, p.bound);
            prop_assert!(truth <= p.selection.integer_cost + 1e-12);
            prop_assert!(close(p.selection.integer_cost, truth, 1e-6), "s {} cost {} brute {truth}", p.modes, p.selection.integer_cost);
            if i > 0 {
                prop_assert!(p.selection.integer_cost <= path.points[i - 1].selection.integer_cost,
                    "cost rose from s {} to {}", i, i + 1);
                prop_assert!(p.bound <= path.points[i - 1].bound);
            }
        }
        // Prices: zero, the interval ends and midpoints, and a few more.
        let mut prices = vec![0.0, 0.01, 0.1, 1.0, 10.0];
        for p in &path.points {
            if let Some((lo, hi)) = p.lambda_range {
                prices.push(lo);
                if hi.is_finite() {
                    prices.push(hi);
                    prices.push(0.5 * (lo + hi));
                    let mid = path.priced(0.5 * (lo + hi)).unwrap();
                    prop_assert_eq!(mid.modes, p.modes, "interval {:?}", (lo, hi));
                } else {
                    let mid = path.priced(lo + 1.0).unwrap();
                    prop_assert_eq!(mid.modes, p.modes);
                }
            }
        }
        for &lambda in &prices {
            let (truth, sets) = brute_priced(&loss, lambda, rho);
            let on_path = path.priced(lambda).unwrap();
            prop_assert!(on_path.bound <= truth + 1e-9 * truth.abs().max(1.0), "path bound {} > brute {truth} at {lambda}", on_path.bound);
            prop_assert!(truth <= on_path.cost + 1e-12);
            let solved = select_priced(loss.view(), lambda, &cfg).unwrap();
            prop_assert!(solved.bound <= truth + 1e-9 * truth.abs().max(1.0), "priced bound {} > brute {truth} at {lambda}", solved.bound);
            prop_assert!(close(solved.cost, truth, 1e-6), "priced cost {} brute {truth} at {lambda}", solved.cost);
            prop_assert!(solved.gap <= 1e-6);
            let size = solved.selection.selected.len();
            prop_assert!((solved.selection.integer_cost + lambda * size as f64 - solved.cost).abs() <= 1e-12 * solved.cost.abs().max(1.0));
            if sets.len() == 1 && solved.modes > 0 {
                // A unique priced optimum: the priced and the constrained programs agree on it.
                prop_assert_eq!(&solved.selection.selected, &sets[0]);
                let constrained = select(loss.view(), &SelectConfig { modes: sets[0].len(), ..cfg.clone() }).unwrap();
                prop_assert_eq!(&constrained.selected, &sets[0]);
            }
        }
    }

    /// At `lambda = 0` the priced selection (ties to fewer candidates) is exactly the set of
    /// candidates that are some observation's best (continuous losses: no ties).
    #[test]
    fn zero_price_selects_every_observations_best(seed in 0u64..1_000_000, n in 2usize..9, t in 2usize..15) {
        let loss = instance(seed, n, t, false);
        let mut best: Vec<usize> = (0..t)
            .map(|j| (0..n).min_by(|&a, &b| loss[[a, j]].total_cmp(&loss[[b, j]])).unwrap())
            .collect();
        best.sort_unstable();
        best.dedup();
        let priced = select_priced(loss.view(), 0.0, &SelectConfig::default()).unwrap();
        prop_assert_eq!(&priced.selection.selected, &best);
        let path = selection_path(loss.view(), &SelectConfig::default(), n).unwrap();
        prop_assert_eq!(&path.priced(0.0).unwrap().selection.selected, &best);
        prop_assert_eq!(*path.reached().last().unwrap(), best.len());
    }
}

#[test]
fn bad_budgets_and_prices_are_named() {
    let loss = instance(1, 4, 6, false);
    let cfg = SelectConfig::default();
    for max in [0, 5] {
        match selection_path(loss.view(), &cfg, max) {
            Err(SelectError::InvalidConfig { parameter, reason }) => {
                assert_eq!(parameter, "max_modes");
                assert!(reason.contains("number of candidates (4)"), "{reason}");
            }
            other => panic!("max {max}: {other:?}"),
        }
    }
    for lambda in [-1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            select_priced(loss.view(), lambda, &cfg),
            Err(SelectError::InvalidConfig {
                parameter: "lambda",
                ..
            })
        ));
    }
    let path = selection_path(loss.view(), &cfg, 2).unwrap();
    assert!(path.priced(-0.5).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// `PathSolver` one budget at a time is the path: each budget's cost is the brute-force
    /// optimum and the path's; after `N` budgets a further one is refused, naming `max_modes`.
    #[test]
    fn the_path_solver_solves_one_budget_at_a_time(
        seed in 0u64..1000,
        n in 2usize..6,
        t in 3usize..10,
        discrete in any::<bool>(),
    ) {
        let loss = instance(seed, n, t, discrete);
        let cfg = SelectConfig::default();
        let path = selection_path(loss.view(), &cfg, n).unwrap();
        let mut solver = pwa_select::PathSolver::new(loss.view(), &cfg);
        for s in 1..=n {
            let c = solver.next_budget().unwrap().integer_cost;
            prop_assert_eq!(solver.solved(), s);
            prop_assert!((c - path.points[s - 1].selection.integer_cost).abs() <= 1e-9);
            prop_assert!((c - brute_constrained(&loss, s, None)).abs() <= 1e-6 * c.max(1.0));
        }
        let err = solver.next_budget().err();
        prop_assert!(
            matches!(err, Some(SelectError::InvalidConfig { parameter: "max_modes", .. })),
            "{:?}",
            err
        );
    }
}
