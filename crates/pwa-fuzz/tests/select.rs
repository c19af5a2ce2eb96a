//! Robustness of the selection solvers on any input: every solver returns a valid selection or
//! a clear error, never a panic, for loss matrices with huge, tiny, zero, negative, infinite and
//! NaN entries, any outlier cost and any number of modes (issue 15).

use ndarray::Array2;
use proptest::prelude::*;
use pwa_fuzz::{check_outcome, check_selection};
use pwa_select::{RestrictedSolver, SelectConfig, SolverChoice, select};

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

/// Runs `select` and checks its answer: a valid selection, or the error the input calls for.
fn run(loss: &Array2<f64>, c: &SelectConfig) {
    check_outcome(loss.view(), c, c.validate().is_ok(), select(loss.view(), c));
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
        check_selection(loss.view(), &sel.unwrap(), modes, rho);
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
        check_selection(loss.view(), &sel, 1, None);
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
            check_selection(loss.view(), &sel, 3, Some(rho));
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
    check_selection(loss.view(), &sel, 1, None);
    // Auto falls back to the dedicated solver when Clarabel fails.
    let sel = select(loss.view(), &SelectConfig::new(1)).unwrap();
    check_selection(loss.view(), &sel, 1, None);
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
