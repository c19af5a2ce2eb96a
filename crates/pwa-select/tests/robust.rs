//! Robustness of the selection solvers on any input: every solver returns a valid selection or
//! a clear error, never a panic, for loss matrices with huge, tiny, zero, negative, infinite and
//! NaN entries, any outlier cost and any number of modes (issue 15).

mod common;
use common::cost_of;
use ndarray::{Array2, ArrayView2};
use proptest::prelude::*;
use pwa_select::{RestrictedSolver, SelectConfig, SelectError, Selection, SolverChoice, select};

/// Loss values that stress the solvers: ordinary, zero, tiny, subnormal, huge, negative and
/// non-finite.
const VALUES: [f64; 14] = [
    0.0,
    1.0,
    2.5,
    1e-20,
    1e-300,
    5e-324,
    1e30,
    1e100,
    1e308,
    f64::MAX,
    -3.0,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NAN,
];

/// Outlier costs, valid and invalid.
const RHOS: [f64; 10] = [
    1e-20,
    5e-324,
    0.0,
    1.0,
    3.0,
    1e308,
    f64::MAX,
    f64::INFINITY,
    f64::NAN,
    -1.0,
];

/// A selection is valid: at most `s` distinct candidates, the eq. 9 assignment, its cost, and a
/// certificate in order (bound <= LP value <= integer cost, gap >= 0).
fn check_valid(loss: ArrayView2<'_, f64>, sel: &Selection, s: usize, rho: Option<f64>) {
    let (n, t) = loss.dim();
    assert!(sel.selected.len() <= s, "{sel:?}");
    assert!(sel.selected.windows(2).all(|w| w[0] < w[1]), "{sel:?}");
    assert!(sel.selected.iter().all(|&k| k < n), "{sel:?}");
    assert_eq!(sel.assignment.len(), t);
    for j in 0..t {
        let best = sel
            .selected
            .iter()
            .map(|&k| loss[(k, j)])
            .fold(f64::INFINITY, f64::min);
        match sel.assignment[j] {
            Some(i) => {
                assert_eq!(loss[(sel.selected[i], j)], best, "{sel:?}");
                assert!(rho.is_none_or(|r| best < r), "{sel:?}");
            }
            // (A tie with the outlier cost is an outlier.)
            None => assert!(rho.is_some_and(|r| r <= best), "{sel:?}"),
        }
    }
    let cost = cost_of(loss, &sel.selected, rho);
    // Rounding is relative to the magnitudes summed, not to the sum (losses may be negative).
    let magnitude: f64 = (0..t)
        .map(|j| {
            let col = loss.column(j).fold(0.0, |m: f64, x| m.max(x.abs()));
            col.max(rho.unwrap_or(0.0))
        })
        .sum();
    let slack = 1e-9 * magnitude;
    if cost.is_finite() {
        let scale = magnitude.max(f64::MIN_POSITIVE);
        assert!(
            (cost - sel.integer_cost).abs() <= 1e-9 * scale,
            "cost {cost}: {sel:?}"
        );
    } else {
        // The sum overflows f64: so does the reported cost.
        assert_eq!(sel.integer_cost, f64::INFINITY, "{sel:?}");
    }
    assert!(
        !sel.lower_bound.is_nan() && !sel.integer_bound.is_nan(),
        "{sel:?}"
    );
    assert!(sel.gap >= 0.0 && sel.lp_gap >= 0.0, "{sel:?}");
    assert!(sel.integer_bound <= sel.integer_cost, "{sel:?}");
    assert!(sel.lower_bound <= sel.integer_bound + slack, "{sel:?}");
    assert!(sel.lp_objective <= sel.integer_cost + slack, "{sel:?}");
}

/// Runs `select` and checks its answer: a valid selection, or the error the input calls for.
fn run(loss: &Array2<f64>, c: &SelectConfig) {
    let first_bad = loss
        .indexed_iter()
        .find(|(_, x)| !x.is_finite())
        .map(|(i, &x)| (i, x));
    match select(loss.view(), c) {
        Ok(sel) => {
            assert!(c.validate().is_ok());
            assert!(first_bad.is_none(), "accepted a non-finite loss: {sel:?}");
            check_valid(loss.view(), &sel, c.modes, c.outlier_cost);
        }
        Err(e) => {
            let msg = e.to_string();
            match e {
                SelectError::InvalidConfig { .. } => assert!(c.validate().is_err()),
                SelectError::NonFiniteLoss { row, col, value } => {
                    assert!(c.validate().is_ok());
                    let ((r0, c0), v0) = first_bad.expect("a non-finite loss");
                    // The first one in row-major order is named.
                    assert_eq!((row, col), (r0, c0), "{msg}");
                    assert_eq!(value.to_bits(), v0.to_bits());
                    assert!(msg.contains(&format!("row {row}, column {col}")), "{msg}");
                }
                // Clarabel may fail on a badly scaled LP: a clear error, and only where the
                // finite losses span more than 25 decades (the dedicated solver then still has
                // answered, see `huge_ranges_are_answered_by_the_dedicated_solver`).
                SelectError::Solver(_) => {
                    assert!(c.validate().is_ok() && first_bad.is_none());
                    let nz: Vec<f64> = loss
                        .iter()
                        .chain(c.outlier_cost.iter())
                        .map(|x| x.abs())
                        .filter(|&x| x > 0.0)
                        .collect();
                    let hi = nz.iter().copied().fold(0.0, f64::max);
                    let lo = nz.iter().copied().fold(f64::INFINITY, f64::min);
                    assert!(hi / lo > 1e25, "solver failed on a tame matrix: {msg}");
                }
                other => panic!("unexpected error {other}"),
            }
        }
    }
}

fn config(modes: usize, rho: Option<f64>, solver: u8, restricted: u8) -> SelectConfig {
    let mut c = SelectConfig::new(modes);
    c.outlier_cost = rho;
    c.solver = [
        SolverChoice::Auto,
        SolverChoice::Exact,
        SolverChoice::Dedicated,
    ][solver as usize % 3];
    c.restricted_solver = [
        RestrictedSolver::CuttingPlane,
        RestrictedSolver::InteriorPoint,
        RestrictedSolver::Clarabel,
    ][restricted as usize % 3];
    // Keep a run short: the branch-and-bound is limited by nodes (deterministic), not time.
    c.integer_time_limit = 1.0;
    c.max_nodes = 50;
    c
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Any matrix of stressing values (finite, huge, tiny, infinite, NaN), any outlier cost,
    /// any number of modes, every solver: a valid answer or the right error.
    #[test]
    fn any_matrix_any_rho_any_modes(
        n in 1usize..8, t in 1usize..10,
        picks in proptest::collection::vec((0usize..VALUES.len(), 0u8..6), 30),
        rho in proptest::option::of(0usize..RHOS.len()),
        modes in 0usize..7, solver in 0u8..3, restricted in 0u8..3,
    ) {
        // Mostly ordinary values, so that many instances are finite; a few stressing ones.
        let loss = Array2::from_shape_fn((n, t), |(k, j)| {
            let (v, w) = picks[(k * t + j) % picks.len()];
            if w == 0 { VALUES[v] } else { VALUES[v % 3] + (k + 2 * j) as f64 }
        });
        let c = config(modes, rho.map(|i| RHOS[i]), solver, restricted);
        run(&loss, &c);
    }

    /// Finite matrices of one magnitude (from 1e-300 to 1e300): always answered.
    #[test]
    fn every_magnitude_is_answered(
        n in 1usize..8, t in 1usize..10, exp in -300i32..=300,
        seeds in proptest::collection::vec(0.0f64..1.0, 30),
        rho in proptest::option::of(0.0f64..2.0), modes in 1usize..4, solver in 0u8..3,
    ) {
        let scale = 10f64.powi(exp);
        let loss = Array2::from_shape_fn((n, t), |(k, j)| scale * seeds[(k * t + j) % 30]);
        let rho = rho.map(|r| (r * scale).max(f64::MIN_POSITIVE));
        let c = config(modes, rho, solver, 0);
        let sel = select(loss.view(), &c);
        prop_assert!(sel.is_ok(), "{sel:?}");
        check_valid(loss.view(), &sel.unwrap(), modes, rho);
    }
}

/// The known crash of issue 15: a 2 x 3 matrix of 1e308 (the sums overflow f64).
#[test]
fn all_huge_losses_give_a_valid_answer() {
    let loss = Array2::from_elem((2, 3), 1e308);
    for solver in [
        SolverChoice::Dedicated,
        SolverChoice::Exact,
        SolverChoice::Auto,
    ] {
        let mut c = SelectConfig::new(1);
        c.solver = solver;
        let sel = select(loss.view(), &c).unwrap();
        check_valid(loss.view(), &sel, 1, None);
        assert_eq!(sel.selected.len(), 1);
        // 3e308 overflows: the cost is +inf, but the certificate (on the scaled problem) holds.
        assert_eq!(sel.integer_cost, f64::INFINITY);
        assert_eq!(sel.gap, 0.0, "{sel:?}");
    }
}

/// The other known crash: no candidate beats a tiny outlier cost, so every observation is an
/// outlier, with nothing selected, and that is proved optimal.
#[test]
fn all_outliers_are_a_valid_answer() {
    let loss = Array2::from_shape_fn((4, 9), |(k, j)| 1.0 + (k * j) as f64);
    for rho in [1e-20, 5e-324, 1.0] {
        for solver in [
            SolverChoice::Dedicated,
            SolverChoice::Exact,
            SolverChoice::Auto,
        ] {
            let mut c = SelectConfig::new(3);
            c.solver = solver;
            c.outlier_cost = Some(rho);
            let sel = select(loss.view(), &c).unwrap();
            check_valid(loss.view(), &sel, 3, Some(rho));
            assert!(sel.selected.is_empty(), "{sel:?}");
            assert_eq!(sel.outliers().len(), 9);
            assert_eq!(sel.integer_cost, (0..9).map(|_| rho).sum::<f64>());
            assert_eq!(sel.gap, 0.0, "{sel:?}");
        }
    }
}

/// A matrix spanning 300 decades: the dedicated solver answers it.
#[test]
fn huge_ranges_are_answered_by_the_dedicated_solver() {
    let loss = ndarray::array![
        [1e300, 2.0, 1e300],
        [1e300, 1e300, 3.0],
        [1.0, 1e300, 1e300]
    ];
    let mut c = SelectConfig::new(1);
    c.solver = SolverChoice::Dedicated;
    let sel = select(loss.view(), &c).unwrap();
    check_valid(loss.view(), &sel, 1, None);
    // Auto falls back to the dedicated solver when Clarabel fails.
    let sel = select(loss.view(), &SelectConfig::new(1)).unwrap();
    check_valid(loss.view(), &sel, 1, None);
}

/// Non-finite losses: each kind is named with its row and column.
#[test]
fn non_finite_losses_are_named() {
    for (bad, word) in [
        (f64::NAN, "NaN"),
        (f64::INFINITY, "inf"),
        (f64::NEG_INFINITY, "-inf"),
    ] {
        let mut loss = Array2::from_elem((3, 4), 1.0);
        loss[(1, 2)] = bad;
        let e = select(loss.view(), &SelectConfig::new(2)).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("row 1, column 2"), "{msg}");
        assert!(msg.contains(word), "{msg}");
    }
}
