//! Properties of the selection solvers: agreement of the dedicated solver with Clarabel,
//! validity of the certificate, feasibility, equivariance, outliers, determinism.

use ndarray::{Array2, ArrayView2, ShapeBuilder};
use proptest::prelude::*;
use pwa_select::{
    CandidateGenerator, GenerationRequest, LossOracle, RestrictedSolver, SelectConfig, SelectError,
    SelectStatus, Selection, SolverChoice, select, select_matrix_free, select_with_generator,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random instance families: continuous losses, clustered losses (like PWARX candidates), and
/// small integer losses in {0, 1, 4} that often have a fractional LP optimum.
fn instance(seed: u64, family: u8, n: usize, t: usize) -> Array2<f64> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    match family % 3 {
        0 => Array2::from_shape_fn((n, t), |_| r.random_range(0.0..10.0)),
        1 => {
            // Candidates and observations on a line in 3 clusters; squared distance.
            let pc: Vec<f64> = (0..n)
                .map(|k| (k % 3) as f64 * 5.0 + r.random_range(-1.0..1.0))
                .collect();
            let po: Vec<f64> = (0..t)
                .map(|j| (j % 3) as f64 * 5.0 + r.random_range(-1.0..1.0))
                .collect();
            Array2::from_shape_fn((n, t), |(k, j)| (pc[k] - po[j]).powi(2))
        }
        _ => Array2::from_shape_fn((n, t), |_| [0.0, 1.0, 4.0][r.random_range(0..3)]),
    }
}

fn cfg(s: usize, rho: Option<f64>, solver: SolverChoice) -> SelectConfig {
    let mut c = SelectConfig::new(s);
    c.outlier_cost = rho;
    c.solver = solver;
    c
}

/// Integer cost of a set of candidates, computed independently of the library (`+inf` if the
/// sum overflows).
fn cost_of(loss: ArrayView2<'_, f64>, set: &[usize], rho: Option<f64>) -> f64 {
    (0..loss.ncols())
        .map(|j| {
            set.iter()
                .map(|&k| loss[(k, j)])
                .fold(rho.unwrap_or(f64::INFINITY), f64::min)
        })
        .sum()
}

/// Best integer cost over all subsets of size min(s, N) (brute force; small N only).
fn brute_force(loss: ArrayView2<'_, f64>, s: usize, rho: Option<f64>) -> f64 {
    let n = loss.nrows();
    let s = s.min(n);
    let mut best = f64::INFINITY;
    let mut idx: Vec<usize> = (0..s).collect();
    loop {
        best = best.min(cost_of(loss, &idx, rho));
        // Next combination.
        let mut i = s;
        while i > 0 && idx[i - 1] == n - s + i - 1 {
            i -= 1;
        }
        if i == 0 {
            return best;
        }
        idx[i - 1] += 1;
        for j in i..s {
            idx[j] = idx[j - 1] + 1;
        }
    }
}

/// Feasibility and certificate checks shared by every test.
fn check(loss: ArrayView2<'_, f64>, sel: &Selection, s: usize, rho: Option<f64>, tol: f64) {
    let (n, t) = loss.dim();
    // Nothing selected is a valid answer only when every observation is an outlier (every
    // loss at or above rho: selecting nothing is then optimal, see pwa-fuzz's
    // `all_outliers_are_a_valid_answer`).
    assert!(sel.selected.len() <= s);
    assert!(
        !sel.selected.is_empty() || (rho.is_some() && loss.iter().all(|&l| l >= rho.unwrap())),
        "{sel:?}"
    );
    assert!(sel.selected.windows(2).all(|w| w[0] < w[1]));
    assert!(sel.selected.iter().all(|&k| k < n));
    assert_eq!(sel.assignment.len(), t);
    // Assignment is eq. 9: the argmin among the selected (or the outlier when rho is lower).
    let mut cost = 0.0;
    for j in 0..t {
        let best = sel
            .selected
            .iter()
            .map(|&k| loss[(k, j)])
            .fold(f64::INFINITY, f64::min);
        match sel.assignment[j] {
            Some(i) => {
                assert_eq!(loss[(sel.selected[i], j)], best);
                assert!(rho.is_none_or(|r| best <= r));
                cost += best;
            }
            None => {
                let r = rho.expect("outliers only with an outlier cost");
                assert!(r < best);
                cost += r;
            }
        }
    }
    let scale = sel.integer_cost.abs().max(1.0);
    assert!((cost - sel.integer_cost).abs() <= 1e-9 * scale);
    assert!((cost_of(loss, &sel.selected, rho) - sel.integer_cost).abs() <= 1e-9 * scale);
    // Certificate: lower bound <= LP primal <= integer cost, gaps as reported.
    assert!(
        sel.lower_bound <= sel.lp_objective + 1e-12 * scale,
        "{sel:?}"
    );
    assert!(
        sel.lp_objective <= sel.integer_cost + 1e-12 * scale,
        "{sel:?}"
    );
    // The integer bound: at least the LP's, at most the integer cost.
    assert!(sel.integer_bound >= sel.lower_bound, "{sel:?}");
    assert!(sel.integer_bound <= sel.integer_cost, "{sel:?}");
    let gap = (sel.integer_cost - sel.integer_bound) / sel.integer_cost.abs().max(1e-12);
    assert!((gap.max(0.0) - sel.gap).abs() <= 1e-12);
    // (An LP value at zero is certified absolutely: its relative gap is rounding over 1e-12;
    // Clarabel's primal there is accurate to about 1e-8.)
    assert!(
        sel.lp_gap <= tol || sel.lp_objective - sel.lower_bound <= 1e-8 * scale,
        "LP not certified: {sel:?}"
    );
    match sel.status {
        SelectStatus::Optimal => assert!(sel.gap <= tol),
        SelectStatus::LpOptimal | SelectStatus::IntegerLimit => assert!(sel.gap > tol),
        s => panic!("unexpected status {s:?}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    /// Dedicated and exact solvers agree on the LP value; both certificates are valid; the
    /// integer solution is never better than brute force and the bound never above it.
    #[test]
    fn dedicated_matches_clarabel(seed in 0u64..1_000_000, family in 0u8..3, n in 2usize..9,
                                  t in 3usize..25, s in 1usize..4, with_rho in any::<bool>(),
                                  restricted in 0u8..4, keep in 1usize..4) {
        let loss = instance(seed, family, n, t);
        let rho = with_rho.then_some(3.0);
        let tol = 1e-6;
        let ex = select(loss.view(), &cfg(s, rho, SolverChoice::Exact)).unwrap();
        let mut dc = cfg(s, rho, SolverChoice::Dedicated);
        // Every restricted-LP solver (the fourth: cutting planes cut off after two cuts, so that
        // the fallback to the interior point, and its use for the remaining rounds, is taken),
        // and small initial `keep` so that observations' candidate lists must grow.
        dc.restricted_solver = [
            RestrictedSolver::CuttingPlane,
            RestrictedSolver::InteriorPoint,
            RestrictedSolver::Clarabel,
            RestrictedSolver::CuttingPlane,
        ][restricted as usize];
        if restricted == 3 {
            dc.max_cuts = 2;
        }
        dc.keep_per_observation = keep;
        let de = select(loss.view(), &dc).unwrap();
        check(loss.view(), &ex, s, rho, tol);
        check(loss.view(), &de, s, rho, tol);
        let scale = ex.lp_objective.abs().max(1e-3);
        prop_assert!((ex.lp_objective - de.lp_objective).abs() <= 1e-6 * scale,
            "exact {} dedicated {}", ex.lp_objective, de.lp_objective);
        let opt = brute_force(loss.view(), s, rho);
        for sel in [&ex, &de] {
            prop_assert!(sel.integer_cost >= opt - 1e-9 * opt.abs().max(1.0));
            prop_assert!(sel.lower_bound <= opt + 1e-9 * opt.abs().max(1.0));
            prop_assert!(sel.integer_bound <= opt + 1e-9 * opt.abs().max(1.0));
            // The default time limit is far above what these need: every one is proved.
            prop_assert_eq!(sel.status, SelectStatus::Optimal);
            prop_assert!(sel.integer_cost <= opt + tol * opt.abs().max(1e-12) + 1e-12);
        }
    }

    /// The branch-and-bound on instances whose LP optimum is often fractional ({0, 1, 4}
    /// losses, and p-median-like distances): it finds and proves the brute-force optimum
    /// (within the requested gap), its bound never exceeds it, and it agrees whichever solver
    /// gives the root LP.
    #[test]
    fn branch_and_bound_proves_the_brute_force_optimum(seed in 0u64..1_000_000, family in 0u8..2,
                                                       n in 4usize..11, t in 4usize..30,
                                                       s in 2usize..5, with_rho in any::<bool>(),
                                                       exact_root in any::<bool>()) {
        let loss = if family == 0 {
            instance(seed, 2, n, t)
        } else {
            // Points on a line, candidates among them: |x_k - x_t|.
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            let xs: Vec<f64> = (0..t.max(n)).map(|_| r.random_range(0.0..10.0)).collect();
            Array2::from_shape_fn((n, t), |(k, j)| (xs[k] - xs[j]).abs())
        };
        let s = s.min(n - 1);
        let rho = with_rho.then_some(2.5);
        let tol = 1e-6;
        let mut c = cfg(s, rho, if exact_root { SolverChoice::Exact } else { SolverChoice::Dedicated });
        c.gap_tolerance = tol;
        let sel = select(loss.view(), &c).unwrap();
        check(loss.view(), &sel, s, rho, tol);
        let opt = brute_force(loss.view(), s, rho);
        let scale = opt.abs().max(1.0);
        prop_assert_eq!(sel.status, SelectStatus::Optimal, "{:?}", sel);
        prop_assert!(sel.integer_cost <= opt + tol * opt.abs() + 1e-12 * scale, "{} > {opt}", sel.integer_cost);
        prop_assert!(sel.integer_bound <= opt + 1e-9 * scale, "bound {} > {opt}", sel.integer_bound);
        prop_assert!((cost_of(loss.view(), &sel.selected, rho) - sel.integer_cost).abs() <= 1e-9 * scale);
        if sel.lower_bound < opt - 1e-6 * scale {
            // The LP bound alone does not prove it: the branch-and-bound ran.
            prop_assert!(sel.nodes >= 1);
        }
    }

    /// Relabelling candidates and permuting observations leave the LP value and bound unchanged,
    /// and permute a proved-optimal integer answer and nothing else.
    #[test]
    fn equivariant_under_permutations(seed in 0u64..1_000_000, family in 0u8..2,
                                      n in 3usize..9, t in 4usize..25, s in 1usize..3) {
        let loss = instance(seed, family, n, t);
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let mut pr: Vec<usize> = (0..n).collect();
        let mut pc: Vec<usize> = (0..t).collect();
        for i in (1..n).rev() { pr.swap(i, r.random_range(0..=i)); }
        for i in (1..t).rev() { pc.swap(i, r.random_range(0..=i)); }
        // permuted[a, b] = loss[pr[a], pc[b]].
        let perm = Array2::from_shape_fn((n, t), |(a, b)| loss[(pr[a], pc[b])]);
        // Only instances whose integer optimum is unique by a margin have a unique answer.
        let opt = brute_force(loss.view(), s, None);
        let mut second = f64::INFINITY;
        let mut count_opt = 0;
        let mut idx: Vec<usize> = (0..s).collect();
        let combos: Vec<Vec<usize>> = {
            let mut all = Vec::new();
            loop {
                all.push(idx.clone());
                let mut i = s;
                while i > 0 && idx[i - 1] == n - s + i - 1 { i -= 1; }
                if i == 0 { break; }
                idx[i - 1] += 1;
                for j in i..s { idx[j] = idx[j - 1] + 1; }
            }
            all
        };
        for c in &combos {
            let v = cost_of(loss.view(), c, None);
            if v <= opt + 1e-9 { count_opt += 1 } else { second = second.min(v) }
        }
        prop_assume!(count_opt == 1 && second > opt + 1e-6);
        for solver in [SolverChoice::Exact, SolverChoice::Dedicated] {
            let a = select(loss.view(), &cfg(s, None, solver)).unwrap();
            let b = select(perm.view(), &cfg(s, None, solver)).unwrap();
            // The LP value and its bound are unique whatever the labels.
            let scale = a.lp_objective.abs().max(1e-3);
            prop_assert!((a.lp_objective - b.lp_objective).abs() <= 1e-6 * scale);
            prop_assert!((a.lower_bound - b.lower_bound).abs() <= 1e-6 * scale);
            // The integer answer is unique only when it is proved optimal: with a fractional LP
            // optimum, rounding and local search start from whichever optimal LP point the
            // solver returns (a simplex vertex depends on the labels), and may stop in
            // different local optima.
            if a.status != SelectStatus::Optimal || b.status != SelectStatus::Optimal {
                for sel in [&a, &b] {
                    prop_assert!(sel.integer_cost >= opt - 1e-9 * opt.abs().max(1.0));
                }
                continue;
            }
            let mut mapped: Vec<usize> = b.selected.iter().map(|&k| pr[k]).collect();
            mapped.sort_unstable();
            prop_assert_eq!(&mapped, &a.selected);
            for (bcol, &acol) in pc.iter().enumerate() {
                let ka = a.assignment[acol].map(|i| a.selected[i]);
                let kb = b.assignment[bcol].map(|i| pr[b.selected[i]]);
                prop_assert_eq!(ka, kb);
            }
            let scale = a.integer_cost.abs().max(1e-3);
            prop_assert!((a.integer_cost - b.integer_cost).abs() <= 1e-9 * scale);
        }
    }

    /// An observation whose losses all exceed rho is an outlier; one with a loss below rho
    /// under the selection is not; the outlier does not use up a mode.
    #[test]
    fn outlier_cost(seed in 0u64..1_000_000, n in 3usize..9, t in 6usize..25,
                    solver_exact in any::<bool>()) {
        let mut loss = instance(seed, 1, n, t);
        let rho = 4.0;
        let bad = (seed as usize) % t;
        for k in 0..n { loss[(k, bad)] = 1000.0 + k as f64; }
        let solver = if solver_exact { SolverChoice::Exact } else { SolverChoice::Dedicated };
        let sel = select(loss.view(), &cfg(3, Some(rho), solver)).unwrap();
        check(loss.view(), &sel, 3, Some(rho), 1e-6);
        prop_assert!(sel.outliers().contains(&bad));
        for j in 0..t {
            let best = sel.selected.iter().map(|&k| loss[(k, j)]).fold(f64::INFINITY, f64::min);
            prop_assert_eq!(sel.assignment[j].is_none(), best > rho);
        }
        let opt = brute_force(loss.view(), 3, Some(rho));
        prop_assert!(sel.lower_bound <= opt + 1e-9 * opt.max(1.0));
    }
}

/// A matrix of clustered losses from an oracle, to compare the matrix-free mode with the dense one.
struct Clusters {
    pc: Vec<f64>,
    po: Vec<f64>,
}

impl LossOracle for Clusters {
    fn n_candidates(&self) -> usize {
        self.pc.len()
    }
    fn n_observations(&self) -> usize {
        self.po.len()
    }
    fn fill_rows(&self, candidates: std::ops::Range<usize>, out: &mut [f64]) {
        let t = self.po.len();
        for (i, k) in candidates.enumerate() {
            for j in 0..t {
                out[i * t + j] = (self.pc[k] - self.po[j]).powi(2);
            }
        }
    }
}

fn clusters(n: usize, t: usize, seed: u64) -> Clusters {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    // Five clusters of observations, a few far-away ones (gross outliers), s = 3.
    let po = (0..t)
        .map(|j| {
            if j % 17 == 0 {
                100.0 + r.random_range(0.0..50.0)
            } else {
                (j % 5) as f64 * 4.0 + r.random_range(-1.5..1.5)
            }
        })
        .collect();
    let pc = (0..n)
        .map(|k| (k % 6) as f64 * 3.5 + r.random_range(-1.5..1.5))
        .collect();
    Clusters { pc, po }
}

fn dense_of(o: &dyn LossOracle) -> Array2<f64> {
    let (n, t) = (o.n_candidates(), o.n_observations());
    let mut m = Array2::zeros((n, t));
    o.fill_rows(0..n, m.as_slice_mut().unwrap());
    m
}

#[test]
fn matrix_free_equals_dense_and_clarabel_with_gross_outliers() {
    let o = clusters(60, 300, 3);
    let dense = dense_of(&o);
    for rho in [None, Some(30.0)] {
        let mf = select_matrix_free(&o, &cfg(3, rho, SolverChoice::Dedicated)).unwrap();
        let de = select(dense.view(), &cfg(3, rho, SolverChoice::Dedicated)).unwrap();
        let ex = select(dense.view(), &cfg(3, rho, SolverChoice::Exact)).unwrap();
        check(dense.view(), &mf, 3, rho, 1e-6);
        check(dense.view(), &ex, 3, rho, 1e-6);
        assert_eq!(mf.selected, de.selected);
        assert_eq!(mf.lower_bound.to_bits(), de.lower_bound.to_bits());
        let scale = ex.lp_objective.abs();
        assert!((mf.lp_objective - ex.lp_objective).abs() <= 1e-6 * scale);
    }
}

#[test]
fn fortran_layout_gives_the_same_answer() {
    let loss = instance(11, 1, 20, 50);
    let mut f = Array2::zeros(loss.raw_dim().f());
    f.assign(&loss);
    let a = select(loss.view(), &cfg(3, None, SolverChoice::Dedicated)).unwrap();
    let b = select(f.view(), &cfg(3, None, SolverChoice::Dedicated)).unwrap();
    assert_eq!(a.selected, b.selected);
    assert_eq!(a.lower_bound.to_bits(), b.lower_bound.to_bits());
}

#[test]
fn deterministic_across_thread_counts() {
    let o = clusters(60, 300, 9);
    let dense = dense_of(&o);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let a = select(dense.view(), &cfg(3, Some(30.0), SolverChoice::Dedicated)).unwrap();
            let b = select_matrix_free(&o, &cfg(3, None, SolverChoice::Dedicated)).unwrap();
            (a, b)
        })
    };
    let (a1, b1) = run(1);
    let (a2, b2) = run(2);
    for (x, y) in [(&a1, &a2), (&b1, &b2)] {
        assert_eq!(x.selected, y.selected);
        assert_eq!(x.assignment, y.assignment);
        assert_eq!(x.integer_cost.to_bits(), y.integer_cost.to_bits());
        assert_eq!(x.lp_objective.to_bits(), y.lp_objective.to_bits());
        assert_eq!(x.lower_bound.to_bits(), y.lower_bound.to_bits());
        assert_eq!(x.passes, y.passes);
    }
}

#[test]
fn a_fractional_instance_is_certified_against_the_integer_cost() {
    // Found by search over {0, 1, 4} matrices: the LP optimum is 4/3 (fractional), the
    // k-median optimum 2 (checked by brute force here).
    let rows: [[f64; 9]; 7] = [
        [0., 4., 1., 1., 1., 0., 1., 4., 0.],
        [4., 1., 0., 0., 0., 1., 0., 4., 4.],
        [0., 0., 1., 4., 0., 0., 1., 1., 1.],
        [4., 0., 1., 4., 0., 1., 0., 0., 4.],
        [4., 0., 0., 4., 0., 0., 4., 0., 4.],
        [1., 4., 0., 0., 1., 1., 1., 1., 4.],
        [0., 4., 0., 0., 0., 1., 4., 0., 1.],
    ];
    let loss = Array2::from_shape_fn((7, 9), |(i, j)| rows[i][j]);
    assert_eq!(brute_force(loss.view(), 2, None), 2.0);
    for solver in [SolverChoice::Exact, SolverChoice::Dedicated] {
        // Without the branch-and-bound: the LP bound alone, which does not prove the optimum.
        let mut c = cfg(2, None, solver);
        c.integer_time_limit = 0.0;
        let sel = select(loss.view(), &c).unwrap();
        check(loss.view(), &sel, 2, None, 1e-6);
        assert!(sel.lp_fractional);
        assert_eq!(sel.status, SelectStatus::LpOptimal);
        assert_eq!(sel.nodes, 0);
        assert_eq!(sel.integer_cost, 2.0);
        assert_eq!(sel.integer_bound, sel.lower_bound);
        assert!((sel.lp_objective - 4.0 / 3.0).abs() <= 1e-6);
        // With it (the default): the optimum 2 is proved.
        let sel = select(loss.view(), &cfg(2, None, solver)).unwrap();
        check(loss.view(), &sel, 2, None, 1e-6);
        assert_eq!(sel.status, SelectStatus::Optimal);
        assert!(sel.nodes >= 1);
        assert_eq!(sel.integer_cost, 2.0);
        assert!(sel.integer_bound >= 2.0 - 2e-6);
        assert!((sel.lower_bound - 4.0 / 3.0).abs() <= 1e-6);
    }
}

/// Over many small {0, 1, 4} instances, a good share has a fractional LP whose bound does not
/// prove the integer optimum; the branch-and-bound proves every one (brute force agrees).
#[test]
fn branch_and_bound_closes_fractional_gaps() {
    let (mut fractional, mut total) = (0, 0);
    for seed in 0..60 {
        let (n, t, s) = (
            7 + seed as usize % 4,
            12 + seed as usize % 9,
            2 + seed as usize % 3,
        );
        let loss = instance(1000 + seed, 2, n, t);
        let sel = select(loss.view(), &cfg(s, None, SolverChoice::Dedicated)).unwrap();
        check(loss.view(), &sel, s, None, 1e-6);
        let opt = brute_force(loss.view(), s, None);
        assert_eq!(sel.status, SelectStatus::Optimal, "seed {seed}: {sel:?}");
        assert!(
            (sel.integer_cost - opt).abs() <= 1e-6 * opt.max(1.0),
            "seed {seed}"
        );
        total += 1;
        if sel.lower_bound < opt - 1e-6 * opt.max(1.0) {
            fractional += 1;
            assert!(sel.nodes >= 1);
        }
    }
    assert!(
        fractional >= 5,
        "only {fractional} of {total} instances needed branching"
    );
}

/// A hard instance stopped by its limits reports its incumbent, the bound it proved and a
/// not-proved status; the incumbent and bound are still valid (brute force).
#[test]
fn integer_limits_give_an_honest_status() {
    // The first {0, 1, 4} instance (12 candidates, 30 observations, s = 4) whose proof takes
    // at least three nodes.
    let s = 4;
    let (loss, full) = (0..500)
        .find_map(|seed| {
            let loss = instance(seed, 2, 12, 30);
            let full = select(loss.view(), &cfg(s, None, SolverChoice::Dedicated)).unwrap();
            (full.nodes >= 3).then_some((loss, full))
        })
        .expect("an instance that needs branching");
    let opt = brute_force(loss.view(), s, None);
    // Without limits: proved.
    assert_eq!(full.status, SelectStatus::Optimal);
    assert!((full.integer_cost - opt).abs() <= 1e-6 * opt);
    // A time limit too small for any node, and a limit of one node.
    let mut tiny = cfg(s, None, SolverChoice::Dedicated);
    tiny.integer_time_limit = 1e-12;
    let mut one = cfg(s, None, SolverChoice::Dedicated);
    one.max_nodes = 1;
    for c in [tiny, one] {
        let sel = select(loss.view(), &c).unwrap();
        check(loss.view(), &sel, s, None, 1e-6);
        assert_eq!(sel.status, SelectStatus::IntegerLimit, "{sel:?}");
        assert!(sel.nodes <= 1);
        assert!(sel.gap > 1e-6);
        assert!(sel.integer_cost >= opt - 1e-12);
        assert!(sel.integer_bound <= opt + 1e-12 && sel.integer_bound >= sel.lower_bound);
        assert!(sel.solver.contains("Limit"), "{}", sel.solver);
    }
    // Invalid limits are named.
    for (c, name) in [
        (
            SelectConfig {
                integer_time_limit: f64::NAN,
                ..SelectConfig::new(2)
            },
            "integer_time_limit",
        ),
        (
            SelectConfig {
                max_nodes: 0,
                ..SelectConfig::new(2)
            },
            "max_nodes",
        ),
    ] {
        let e = select(loss.view(), &c).unwrap_err();
        assert!(
            matches!(e, SelectError::InvalidConfig { parameter, .. } if parameter == name),
            "{e}"
        );
    }
}

/// A generator over a fixed family of candidates (rows of a matrix), returning those of largest
/// gain above the threshold; it prices the whole family for the certificate when `certify`.
struct FamilyGenerator {
    rows: Array2<f64>,
    given: Vec<bool>,
    certify: bool,
}

impl FamilyGenerator {
    fn gain(&self, k: usize, v: &[f64]) -> f64 {
        self.rows
            .row(k)
            .iter()
            .zip(v)
            .map(|(l, v)| (v - l).max(0.0))
            .sum()
    }
}

impl CandidateGenerator for FamilyGenerator {
    fn generate(&mut self, req: &GenerationRequest<'_>, out: &mut Vec<f64>) -> usize {
        let mut order: Vec<(f64, usize)> = (0..self.rows.nrows())
            .filter(|&k| !self.given[k])
            .map(|k| (self.gain(k, req.duals), k))
            .filter(|&(g, _)| g > req.threshold + 1e-12 * req.threshold.abs())
            .collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        order.truncate(req.max_new);
        for &(_, k) in &order {
            self.given[k] = true;
            out.extend(self.rows.row(k).iter());
        }
        order.len()
    }

    fn omitted_gain_bound(&mut self, duals: &[f64]) -> Option<f64> {
        self.certify.then(|| {
            (0..self.rows.nrows())
                .filter(|&k| !self.given[k])
                .map(|k| self.gain(k, duals))
                .fold(0.0, f64::max)
        })
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Starting from a few rows of a matrix, with the rest generated on demand: the LP value is
    /// the full LP's (Clarabel on every row), the bound certifies it over the omitted rows too,
    /// and the selection's indices map to the right rows.
    #[test]
    fn generated_candidates_reach_the_full_lp(seed in 0u64..1_000_000, family in 0u8..3,
                                              n in 6usize..16, t in 5usize..30, s in 1usize..4,
                                              first in 1usize..4, per_round in 1usize..4,
                                              with_rho in any::<bool>()) {
        let full = instance(seed, family, n, t);
        let rho = with_rho.then_some(3.0);
        let first = first.min(n);
        let rows_of = |r: std::ops::Range<usize>| full.select(ndarray::Axis(0), &r.collect::<Vec<_>>());
        let (head, tail) = (rows_of(0..first), rows_of(first..n));
        let mut c = cfg(s, rho, SolverChoice::Dedicated);
        c.gap_tolerance = 1e-7;
        let reference = select(full.view(), &cfg(s, rho, SolverChoice::Exact)).unwrap();
        let mut generator = FamilyGenerator {
            rows: tail,
            given: vec![false; n - first],
            certify: true,
        };
        let out = select_with_generator(head.view(), &mut generator, &c, per_round, 1000).unwrap();
        let scale = reference.lp_objective.abs().max(1e-3);
        prop_assert!(out.bound_covers_omitted);
        // The full LP's value lies between the reference's certified bound and its primal
        // (Clarabel's primal is accurate to about 1e-8 absolute: at an LP value of zero it
        // reported up to 2.8e-8, the generated LP 1e-15), and so does the generated LP's.
        let v = out.selection.lp_objective;
        prop_assert!(v <= reference.lp_objective + 1e-6 * scale && v >= reference.lower_bound - 1e-6 * scale,
            "generated {v} full {} (bound {})", reference.lp_objective, reference.lower_bound);
        prop_assert!(out.selection.lower_bound <= reference.lp_objective + 1e-9 * scale);
        prop_assert!(out.generated.nrows() <= n - first);
        // Indices N.. are the generated rows, in order.
        let mut combined = head.clone();
        combined.append(ndarray::Axis(0), out.generated.view()).unwrap();
        check(combined.view(), &out.selection, s, rho, 1e-7);
        // A generator that cannot price what it did not make: no claim about the omitted.
        generator.given.iter_mut().for_each(|g| *g = false);
        generator.certify = false;
        let out = select_with_generator(head.view(), &mut generator, &c, per_round, 1000).unwrap();
        prop_assert!(!out.bound_covers_omitted);
    }
}

/// With candidates generated on demand and a fractional LP, the branch-and-bound runs on the
/// final LP (the one under whose duals nothing enters) and its answer holds over every row:
/// on small {0, 1, 4} and line-distance instances the integer bound never exceeds the
/// brute-force optimum over all rows, the integer cost is never below it and equals it when
/// `Optimal`, and a good share of the instances whose LP bound does not prove the optimum are
/// proved by the search (a search that never ran, or ran on a non-final LP and was reported
/// as final, would fail here).
#[test]
fn generated_candidates_with_a_fractional_lp_prove_the_optimum() {
    let (mut proved_by_search, mut fractional) = (0, 0);
    for seed in 0..40u64 {
        let (n, t, s) = (
            7 + seed as usize % 4,
            10 + seed as usize % 9,
            2 + seed as usize % 2,
        );
        let full = if seed % 2 == 0 {
            instance(2000 + seed, 2, n, t)
        } else {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            let xs: Vec<f64> = (0..t.max(n)).map(|_| r.random_range(0.0..10.0)).collect();
            Array2::from_shape_fn((n, t), |(k, j)| (xs[k] - xs[j]).abs())
        };
        let first = 1 + seed as usize % 3;
        let pick =
            |r: std::ops::Range<usize>| full.select(ndarray::Axis(0), &r.collect::<Vec<_>>());
        let (head, tail) = (pick(0..first), pick(first..n));
        let mut generator = FamilyGenerator {
            rows: tail,
            given: vec![false; n - first],
            certify: true,
        };
        let c = cfg(s, None, SolverChoice::Dedicated);
        let out = select_with_generator(head.view(), &mut generator, &c, 2, 1000).unwrap();
        let sel = &out.selection;
        let opt = brute_force(full.view(), s, None);
        let scale = opt.abs().max(1.0);
        assert!(out.bound_covers_omitted, "seed {seed}");
        let mut combined = head.clone();
        combined
            .append(ndarray::Axis(0), out.generated.view())
            .unwrap();
        check(combined.view(), sel, s, None, 1e-6);
        assert!(
            sel.integer_bound <= opt + 1e-9 * scale,
            "seed {seed}: {sel:?}"
        );
        assert!(
            sel.integer_cost >= opt - 1e-9 * scale,
            "seed {seed}: {sel:?}"
        );
        if sel.status == SelectStatus::Optimal {
            assert!(
                (sel.integer_cost - opt).abs() <= 1e-6 * scale,
                "seed {seed}: {sel:?}"
            );
        }
        if sel.lower_bound < opt - 1e-6 * scale {
            fractional += 1;
            if sel.status == SelectStatus::Optimal {
                assert!(sel.nodes >= 1, "seed {seed}: {sel:?}");
                proved_by_search += 1;
            }
        }
    }
    assert!(
        proved_by_search >= 3,
        "{proved_by_search} of {fractional} fractional instances proved by the search"
    );
}

#[test]
fn trivial_and_invalid_inputs() {
    let loss = instance(5, 0, 4, 10);
    // s >= N: every candidate may be selected, the certificate is exact.
    let sel = select(loss.view(), &SelectConfig::new(7)).unwrap();
    check(loss.view(), &sel, 7, None, 0.0);
    assert_eq!(sel.gap, 0.0);
    // s = 0.
    let e = select(loss.view(), &SelectConfig::new(0)).unwrap_err();
    assert!(
        matches!(
            e,
            SelectError::InvalidConfig {
                parameter: "modes",
                ..
            }
        ),
        "{e}"
    );
    // rho not finite / not positive.
    for rho in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = select(loss.view(), &cfg(2, Some(rho), SolverChoice::Auto)).unwrap_err();
        assert!(matches!(
            e,
            SelectError::InvalidConfig {
                parameter: "outlier_cost",
                ..
            }
        ));
    }
    // Non-finite loss: named by row and column.
    let mut bad = loss.clone();
    bad[(2, 7)] = f64::NAN;
    bad[(3, 1)] = f64::INFINITY;
    let e = select(bad.view(), &SelectConfig::new(2)).unwrap_err();
    assert!(
        matches!(e, SelectError::NonFiniteLoss { row: 2, col: 7, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("row 2, column 7"));
    let empty = Array2::<f64>::zeros((0, 3));
    assert!(matches!(
        select(empty.view(), &SelectConfig::new(1)).unwrap_err(),
        SelectError::Empty { .. }
    ));
}

#[test]
fn config_serde_rejects_unknown_fields() {
    let c: SelectConfig = serde_json::from_str(r#"{"modes": 3, "solver": "dedicated"}"#).unwrap();
    assert_eq!(c.modes, 3);
    assert_eq!(c.solver, SolverChoice::Dedicated);
    assert_eq!(c.gap_tolerance, 1e-6);
    assert!(serde_json::from_str::<SelectConfig>(r#"{"modes": 3, "mode": 2}"#).is_err());
}
