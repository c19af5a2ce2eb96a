//! Unit tests against independent truths: closed-form hard-margin geometry, the KKT conditions
//! and duality gap of the QP rebuilt from the formulation (not from the assembled matrices),
//! and a brute-force active-set solver of the binary SVM.

use ndarray::{Array1, Array2, ArrayView1, array};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::fit::{RawFit, fit_impl, fit_impl_warm, warm_working_set};
use crate::{PartitionError, SvmConfig, fit_partition, fit_partition_weighted};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// Checks primal feasibility, stationarity, dual feasibility, complementary slackness and the
/// duality gap of the Crammer-Singer QP, all rebuilt from the formulation in `qp.rs`'s docs.
fn check_kkt(raw: &RawFit, n_regions: usize, eps: f64, tol: f64) {
    let sol = &raw.solution;
    let (t_len, d) = raw.z.dim();
    let s = n_regions;
    // kappa = s / (s - 1), restated here from the formulation (not taken from qp.rs).
    let kap = s as f64 / (s as f64 - 1.0);
    let (w, b, xi, alpha) = (&sol.weights, &sol.biases, &sol.slacks, &sol.alpha);
    let scale = 1.0 + raw.costs.iter().cloned().fold(0.0, f64::max);
    // Gauge.
    for k in 0..d {
        assert!(w.column(k).sum().abs() < 1e-9 * (1.0 + w.column(k).map(|v| v.abs()).sum()));
    }
    assert!(b.sum().abs() < 1e-9 * (1.0 + b.map(|v| v.abs()).sum()));
    let mut v = Array2::<f64>::zeros((s, d));
    let mut g = Array1::<f64>::zeros(s);
    let mut primal = 0.5 * kap * w.iter().map(|x| x * x).sum::<f64>()
        + 0.5 * kap * eps * b.iter().map(|x| x * x).sum::<f64>();
    let mut dual = 0.0;
    for t in 0..t_len {
        let y = raw.labels[t];
        let zt = raw.z.row(t);
        assert!(xi[t] >= -tol, "xi[{t}] = {} < 0", xi[t]);
        primal += raw.costs[t] * xi[t];
        let mut alpha_sum = 0.0;
        for j in 0..s {
            if j == y {
                assert_eq!(alpha[[t, j]], 0.0);
                continue;
            }
            let a = alpha[[t, j]];
            assert!(a >= -tol * scale, "alpha[{t},{j}] = {a} < 0");
            alpha_sum += a;
            let margin = (&w.row(y) - &w.row(j)).dot(&zt) + b[y] - b[j];
            let viol = margin - 1.0 + xi[t];
            assert!(
                viol >= -tol * scale,
                "margin constraint ({t},{j}) violated by {viol}"
            );
            assert!(
                (a * viol).abs() <= tol * scale,
                "complementarity ({t},{j}): alpha {a} * residual {viol}"
            );
            for k in 0..d {
                v[[y, k]] += a * zt[k];
                v[[j, k]] -= a * zt[k];
            }
            g[y] += a;
            g[j] -= a;
            dual += a;
        }
        let mu = raw.costs[t] - alpha_sum;
        assert!(
            mu >= -tol * scale,
            "sum_j alpha[{t}, j] = {alpha_sum} > c_t = {}",
            raw.costs[t]
        );
        assert!(
            (mu * xi[t]).abs() <= tol * scale,
            "complementarity of xi[{t}]"
        );
    }
    // Stationarity in w and b.
    for i in 0..s {
        for k in 0..d {
            assert!(
                close(kap * w[[i, k]], v[[i, k]], tol),
                "stationarity w[{i},{k}]: {} vs {}",
                kap * w[[i, k]],
                v[[i, k]]
            );
        }
        assert!(
            close(kap * eps * b[i], g[i], tol * scale),
            "stationarity b[{i}]: {} vs {}",
            kap * eps * b[i],
            g[i]
        );
    }
    dual -= v.iter().map(|x| x * x).sum::<f64>() / (2.0 * kap);
    if eps > 0.0 {
        dual -= g.iter().map(|x| x * x).sum::<f64>() / (2.0 * kap * eps);
    }
    assert!(
        primal - dual >= -tol * (1.0 + primal.abs()),
        "negative gap: {primal} < {dual}"
    );
    assert!(
        primal - dual <= tol * (1.0 + primal.abs()),
        "gap too large: primal {primal}, dual {dual}"
    );
    assert!(
        close(primal, sol.objective, tol),
        "objective {primal} vs Clarabel {}",
        sol.objective
    );
}

/// Random clusters around `centers` with spread `spread`, labels = cluster index.
fn clusters(
    rng: &mut ChaCha8Rng,
    centers: &[[f64; 2]],
    per: usize,
    spread: f64,
) -> (Array2<f64>, Vec<usize>) {
    let t = centers.len() * per;
    let mut x = Array2::zeros((t, 2));
    let mut labels = Vec::with_capacity(t);
    for (c, center) in centers.iter().enumerate() {
        for p in 0..per {
            let r = c * per + p;
            x[[r, 0]] = center[0] + spread * (rng.random::<f64>() * 2.0 - 1.0);
            x[[r, 1]] = center[1] + spread * (rng.random::<f64>() * 2.0 - 1.0);
            labels.push(c);
        }
    }
    (x, labels)
}

#[test]
fn kkt_and_duality_gap_hold_on_overlapping_three_class_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut x, labels) = clusters(&mut rng, &[[0.0, 0.0], [1.0, 0.2], [0.4, 1.0]], 12, 0.7);
    x.column_mut(1).mapv_inplace(|v| 100.0 * v + 5.0); // badly scaled feature
    for (standardize, eps, c) in [(true, 1e-6, 10.0), (false, 1e-3, 1.0), (true, 0.0, 0.5)] {
        let cfg = SvmConfig {
            standardize,
            bias_regularization: eps,
            c,
            ..Default::default()
        };
        let (fit, raw) = fit_impl(x.view(), &labels, None, 3, &cfg).unwrap();
        assert_eq!(fit.status, "Solved");
        check_kkt(&raw.unwrap(), 3, eps, 1e-5);
    }
}

#[test]
fn kkt_holds_with_sample_weights_and_an_empty_region() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (x, labels) = clusters(&mut rng, &[[0.0, 0.0], [1.0, 1.0]], 10, 0.8);
    let weights: Vec<f64> = (0..x.nrows())
        .map(|t| [0.0, 0.5, 1.0, 3.0][t % 4])
        .collect();
    let cfg = SvmConfig::default();
    // Four regions, labels only 0 and 1: regions 2 and 3 are empty.
    let (fit, raw) = fit_impl(x.view(), &labels, Some(&weights), 4, &cfg).unwrap();
    let raw = raw.unwrap();
    assert_eq!(raw.labels.len(), x.nrows() - x.nrows().div_ceil(4)); // weight-0 rows dropped
    assert_eq!(fit.empty_regions, vec![2, 3]);
    check_kkt(&raw, 4, cfg.bias_regularization, 1e-5);
}

/// Exact binary soft-margin SVM `min 1/2 |w|^2 + eps/2 b^2 + sum c_t xi_t` by enumerating
/// which points are on the margin (M), inside it (E, alpha = c) or outside (alpha = 0) and
/// keeping the assignment whose linear KKT system has a consistent solution.
fn brute_force_binary(x: &Array2<f64>, y: &[f64], c: &[f64], eps: f64) -> (Array1<f64>, f64) {
    let (t_len, d) = x.dim();
    let gram = x.dot(&x.t());
    let mut best: Option<(Array1<f64>, f64)> = None;
    let total = 3usize.pow(t_len as u32);
    for code in 0..total {
        let mut sets = vec![0u8; t_len]; // 0 outside, 1 margin, 2 inside
        let mut cc = code;
        for s in sets.iter_mut() {
            *s = (cc % 3) as u8;
            cc /= 3;
        }
        let m_idx: Vec<usize> = (0..t_len).filter(|&t| sets[t] == 1).collect();
        let m = m_idx.len();
        // Unknowns: alpha_M (m), b. Equations: y_t (sum_s alpha_s y_s K_st + b) = 1 for t in M,
        // and eps b - sum_s alpha_s y_s = 0.
        let n = m + 1;
        let mut a = Array2::<f64>::zeros((n, n));
        let mut r = Array1::<f64>::zeros(n);
        for (row, &t) in m_idx.iter().enumerate() {
            for (col, &s) in m_idx.iter().enumerate() {
                a[[row, col]] = y[t] * y[s] * gram[[s, t]];
            }
            a[[row, m]] = y[t];
            r[row] = 1.0
                - (0..t_len)
                    .filter(|&s| sets[s] == 2)
                    .map(|s| y[t] * c[s] * y[s] * gram[[s, t]])
                    .sum::<f64>();
        }
        for (col, &s) in m_idx.iter().enumerate() {
            a[[m, col]] = -y[s];
        }
        a[[m, m]] = eps;
        r[m] = (0..t_len)
            .filter(|&s| sets[s] == 2)
            .map(|s| c[s] * y[s])
            .sum::<f64>();
        let Some(sol) = gauss_solve(a, r) else {
            continue;
        };
        let mut alpha = vec![0.0; t_len];
        for (k, &t) in m_idx.iter().enumerate() {
            alpha[t] = sol[k];
        }
        for t in 0..t_len {
            if sets[t] == 2 {
                alpha[t] = c[t];
            }
        }
        let b = sol[m];
        let mut w = Array1::<f64>::zeros(d);
        for t in 0..t_len {
            w.scaled_add(alpha[t] * y[t], &x.row(t));
        }
        let ok = (0..t_len).all(|t| {
            let f = y[t] * (w.dot(&x.row(t)) + b);
            match sets[t] {
                0 => f >= 1.0 - 1e-10,
                1 => alpha[t] >= -1e-10 && alpha[t] <= c[t] + 1e-10,
                _ => f <= 1.0 + 1e-10,
            }
        });
        if ok {
            if let Some((bw, bb)) = &best {
                // The optimum is unique: every consistent assignment must agree.
                assert!((bw - &w).iter().all(|v| v.abs() < 1e-7) && (bb - b).abs() < 1e-7);
            } else {
                best = Some((w, b));
            }
        }
    }
    best.expect("some active set satisfies the KKT conditions")
}

/// Solves `a x = r` by `pwa_core::dense::solve` (LU with partial pivoting); `None` if singular.
fn gauss_solve(a: Array2<f64>, r: Array1<f64>) -> Option<Array1<f64>> {
    let n = r.len();
    let a: Vec<f64> = a.iter().copied().collect();
    let mut x = r.to_vec();
    pwa_core::dense::solve(n, 1, &a, &mut x).ok()?;
    Some(Array1::from(x))
}

#[test]
fn two_regions_match_a_brute_force_binary_svm() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for case in 0..12 {
        let t_len = 6;
        let mut x = Array2::zeros((t_len, 2));
        let mut labels = vec![0; t_len];
        for t in 0..t_len {
            labels[t] = usize::from(t % 2 == 1);
            let shift = if labels[t] == 0 { 0.6 } else { -0.6 };
            x[[t, 0]] = rng.random::<f64>() * 2.0 - 1.0 + shift;
            x[[t, 1]] = rng.random::<f64>() * 2.0 - 1.0;
        }
        let c = [0.3, 1.0, 10.0][case % 3];
        let eps = if case % 2 == 0 { 0.0 } else { 0.05 };
        let weights: Vec<f64> = (0..t_len).map(|t| 0.5 + t as f64 * 0.25).collect();
        let cfg = SvmConfig {
            c,
            standardize: false,
            bias_regularization: eps,
            tolerance: 1e-10,
            ..Default::default()
        };
        let fit = fit_partition_weighted(x.view(), &labels, &weights, 2, &cfg).unwrap();
        let yb: Vec<f64> = labels
            .iter()
            .map(|&l| if l == 0 { 1.0 } else { -1.0 })
            .collect();
        let cost: Vec<f64> = weights.iter().map(|w| c * w).collect();
        let (w_ref, b_ref) = brute_force_binary(&x, &yb, &cost, eps);
        let w = fit.partition.weights();
        let b = fit.partition.biases();
        let w_diff = &w.row(0) - &w.row(1);
        let b_diff = b[0] - b[1];
        for k in 0..2 {
            assert!(
                close(w_diff[k], w_ref[k], 1e-6),
                "case {case}: w {w_diff} vs {w_ref}"
            );
        }
        assert!(
            close(b_diff, b_ref, 1e-6),
            "case {case}: b {b_diff} vs {b_ref}"
        );
        // The gauge: w_1 = -w_0, b_1 = -b_0.
        assert!((&w.row(0) + &w.row(1)).iter().all(|v| v.abs() < 1e-12));
        assert!((b[0] + b[1]).abs() < 1e-12);
    }
}

#[test]
fn two_points_give_the_perpendicular_bisector_with_the_known_margin() {
    let x1 = array![1.0, 2.0];
    let x2 = array![3.0, -1.0];
    let x = ndarray::stack![ndarray::Axis(0), x1, x2];
    let cfg = SvmConfig {
        c: 1e3,
        standardize: false,
        bias_regularization: 0.0,
        tolerance: 1e-10,
        ..Default::default()
    };
    let fit = fit_partition(x.view(), &[0, 1], 2, &cfg).unwrap();
    let delta = &x1 - &x2;
    let dist2 = delta.dot(&delta);
    let w_ref = &delta * (2.0 / dist2);
    let mid = (&x1 + &x2) * 0.5;
    let b_ref = -w_ref.dot(&mid);
    let w = fit.partition.weights();
    let w_diff = &w.row(0) - &w.row(1);
    for k in 0..2 {
        assert!(close(w_diff[k], w_ref[k], 1e-7), "{w_diff} vs {w_ref}");
    }
    let b = fit.partition.biases();
    assert!(close(b[0] - b[1], b_ref, 1e-7));
    // Geometric margin 1/|w| = half the distance.
    let margin = 1.0 / w_diff.dot(&w_diff).sqrt();
    assert!(close(margin, dist2.sqrt() / 2.0, 1e-7));
    assert_eq!(fit.training_misclassification, 0.0);
}

#[test]
fn symmetric_clusters_give_the_axis_with_and_without_standardization() {
    // Class 0 at x in {-1, -2}, class 1 at x in {1, 2}; y in {-2..2}: the max-margin
    // boundary is x = 0 with w_0 - w_1 = (-1, 0) in both standardized and raw coordinates.
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for &xv in &[-2.0, -1.0, 1.0, 2.0] {
        for yv in -2..=2 {
            rows.push([xv, 3.0 * yv as f64 + 7.0]);
            labels.push(usize::from(xv > 0.0));
        }
    }
    let x = Array2::from(rows);
    for standardize in [true, false] {
        let cfg = SvmConfig {
            standardize,
            ..Default::default()
        };
        let fit = fit_partition(x.view(), &labels, 2, &cfg).unwrap();
        let w = fit.partition.weights();
        let b = fit.partition.biases();
        let wd = &w.row(0) - &w.row(1);
        let bd = b[0] - b[1];
        assert!(
            close(wd[0], -1.0, 1e-6) && wd[1].abs() < 1e-6,
            "standardize {standardize}: {wd}"
        );
        // Boundary at x = 0: the score difference -x + bd vanishes at x = 0 (y-independent).
        assert!(close(bd, 0.0, 1e-6), "standardize {standardize}: b {bd}");
        assert_eq!(fit.training_misclassification, 0.0);
    }
}

#[test]
fn equilateral_triangle_gives_the_symmetric_three_class_solution() {
    // Vertices x_i of an equilateral triangle of circumradius r centred at the origin: by
    // symmetry w_i = a x_i, b = 0, and the active constraint (w_i - w_j) . x_i = 1 gives
    // a = 2 / (3 r^2). The point set has isotropic covariance, so standardization does not
    // change the geometry.
    let r = 2.0;
    let phi = 0.3;
    let mut x = Array2::zeros((3, 2));
    for i in 0..3 {
        let th = phi + 2.0 * std::f64::consts::PI * i as f64 / 3.0;
        x[[i, 0]] = r * th.cos();
        x[[i, 1]] = r * th.sin();
    }
    for standardize in [false, true] {
        let cfg = SvmConfig {
            c: 100.0,
            standardize,
            tolerance: 1e-10,
            ..Default::default()
        };
        let fit = fit_partition(x.view(), &[0, 1, 2], 3, &cfg).unwrap();
        let a = 2.0 / (3.0 * r * r);
        let w = fit.partition.weights();
        for i in 0..3 {
            for k in 0..2 {
                assert!(
                    close(w[[i, k]], a * x[[i, k]], 1e-6),
                    "standardize {standardize}: w {w} vs {}",
                    &x * a
                );
            }
            assert!(fit.partition.biases()[i].abs() < 1e-6);
        }
    }
}

#[test]
fn degenerate_data_is_handled() {
    // One region: the trivial partition, no solve.
    let x = array![[1.0, 2.0], [3.0, 4.0]];
    let fit = fit_partition(x.view(), &[0, 0], 1, &SvmConfig::default()).unwrap();
    assert_eq!(fit.partition.n_regions(), 1);
    assert_eq!(fit.status, "Trivial");
    // A constant column gets weight exactly 0 and no NaN appears.
    let x = array![[0.0, 5.0], [1.0, 5.0], [3.0, 5.0], [4.0, 5.0]];
    let fit = fit_partition(x.view(), &[0, 0, 1, 1], 2, &SvmConfig::default()).unwrap();
    let w = fit.partition.weights();
    assert_eq!(w[[0, 1]], 0.0);
    assert_eq!(w[[1, 1]], 0.0);
    assert_eq!(fit.training_misclassification, 0.0);
    assert_eq!(fit.partition.region(array![1.9, -100.0].view()), 0);
    assert_eq!(fit.partition.region(array![2.1, 100.0].view()), 1);
    // All columns constant (or no columns at all): the biases alone pick the majority label.
    for x in [Array2::from_elem((5, 2), 3.0), Array2::zeros((5, 0))] {
        let fit = fit_partition(x.view(), &[1, 0, 1, 1, 0], 2, &SvmConfig::default()).unwrap();
        let p = &fit.partition;
        assert_eq!(p.region(x.row(0)), 1, "{p:?}");
        assert_eq!(fit.misclassified, vec![1, 4]);
    }
    // A single observation: its label wins on the data.
    let fit = fit_partition(array![[1.0, 1.0]].view(), &[1], 3, &SvmConfig::default()).unwrap();
    assert_eq!(fit.partition.region(array![1.0, 1.0].view()), 1);
    assert_eq!(fit.empty_regions, vec![0, 2]);
}

#[test]
fn empty_regions_stay_off_the_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (x, labels) = clusters(&mut rng, &[[0.0, 0.0], [3.0, 0.0]], 15, 0.5);
    let fit = fit_partition(x.view(), &labels, 3, &SvmConfig::default()).unwrap();
    assert_eq!(fit.empty_regions, vec![2]);
    assert_eq!(fit.training_misclassification, 0.0);
    let p = &fit.partition;
    for t in 0..x.nrows() {
        let sc = p.scores(x.row(t));
        let top = sc[0].max(sc[1]);
        // The margin constraints hold: region 2 scores at least (almost) 1 below the winner.
        assert!(sc[2] <= top - 1.0 + 1e-6, "row {t}: scores {sc}");
    }
    // With free biases an empty region is an error that names the region.
    let cfg = SvmConfig {
        bias_regularization: 0.0,
        ..Default::default()
    };
    let err = fit_partition(x.view(), &labels, 3, &cfg).unwrap_err();
    assert!(
        matches!(err, PartitionError::EmptyRegion { region: 2 }),
        "{err}"
    );
}

#[test]
fn bad_inputs_are_errors_that_name_the_culprit() {
    let x = array![[0.0, 1.0], [1.0, 2.0], [2.0, 3.0]];
    let cfg = SvmConfig::default();
    let e = fit_partition(x.view(), &[0, 1], 2, &cfg).unwrap_err();
    assert!(
        matches!(
            e,
            PartitionError::LengthMismatch {
                parameter: "labels",
                expected: 3,
                found: 2
            }
        ),
        "{e}"
    );
    let e = fit_partition(x.view(), &[0, 1, 2], 2, &cfg).unwrap_err();
    assert!(
        matches!(
            e,
            PartitionError::LabelOutOfRange {
                row: 2,
                label: 2,
                n_regions: 2
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("labels[2] = 2"), "{e}");
    let e = fit_partition(x.view(), &[0, 1, 1], 0, &cfg).unwrap_err();
    assert!(matches!(e, PartitionError::NoRegions), "{e}");
    let mut xn = x.clone();
    xn[[1, 1]] = f64::NAN;
    let e = fit_partition(xn.view(), &[0, 1, 1], 2, &cfg).unwrap_err();
    assert!(
        matches!(
            e,
            PartitionError::NonFiniteFeature {
                row: 1,
                column: 1,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("x[1, 1]"), "{e}");
    let e = fit_partition_weighted(x.view(), &[0, 1, 1], &[1.0, -1.0, 1.0], 2, &cfg).unwrap_err();
    assert!(
        matches!(e, PartitionError::InvalidWeight { row: 1, .. }),
        "{e}"
    );
    let e = fit_partition_weighted(x.view(), &[0, 1, 1], &[1.0, 1.0], 2, &cfg).unwrap_err();
    assert!(
        matches!(
            e,
            PartitionError::LengthMismatch {
                parameter: "weights",
                ..
            }
        ),
        "{e}"
    );
    let e = fit_partition_weighted(x.view(), &[0, 1, 1], &[0.0; 3], 2, &cfg).unwrap_err();
    assert!(matches!(e, PartitionError::NoData { .. }), "{e}");
    let e = fit_partition(Array2::zeros((0, 2)).view(), &[], 2, &cfg).unwrap_err();
    assert!(matches!(e, PartitionError::NoData { .. }), "{e}");
    let bad = SvmConfig {
        c: -1.0,
        ..Default::default()
    };
    let e = fit_partition(x.view(), &[0, 1, 1], 2, &bad).unwrap_err();
    assert!(
        matches!(e, PartitionError::InvalidConfig { parameter: "c", .. }),
        "{e}"
    );
    // A solver that may not iterate reports its status instead of a wrong answer.
    let tight = SvmConfig {
        max_iterations: 1,
        ..Default::default()
    };
    let e = fit_partition(x.view(), &[0, 1, 1], 2, &tight).unwrap_err();
    assert!(matches!(e, PartitionError::SolverFailed { .. }), "{e}");
}

#[test]
fn hyperplanes_are_reported_in_user_coordinates() {
    // The user-coordinate scores equal the standardized-coordinate scores of the QP.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut x, labels) = clusters(&mut rng, &[[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]], 8, 0.6);
    x.column_mut(0).mapv_inplace(|v| 1e3 * v - 40.0);
    let (fit, raw) = fit_impl(x.view(), &labels, None, 3, &SvmConfig::default()).unwrap();
    let raw = raw.unwrap();
    for t in 0..x.nrows() {
        let user = fit.partition.scores(x.row(t));
        let std: Array1<f64> = raw.solution.weights.dot(&raw.z.row(t)) + &raw.solution.biases;
        for i in 0..3 {
            assert!(close(user[i], std[i], 1e-9), "row {t}: {user} vs {std}");
        }
    }
    let _: ArrayView1<f64> = fit.partition.biases();
}

#[test]
fn polished_biases_are_the_least_norm_optimal_biases() {
    // A tiny C makes every point a bound support vector (alpha = C): then w = C sum_t y_t x_t
    // and the hinge loss is flat in b on [lo, hi] (balanced classes), with
    // lo = -1 - min_{y=-1} w x_t and hi = 1 - max_{y=+1} w x_t. The least-norm optimal bias is
    // the point of [lo, hi] closest to 0: here lo = 1.022 > 0.
    let x = array![[100.0], [100.1], [101.0], [101.1]];
    let labels = [0, 0, 1, 1];
    let c = 0.01;
    let w = c * (100.0 + 100.1 - 101.0 - 101.1);
    let lo = -1.0 - (w * 101.1_f64).min(w * 101.0);
    let hi = 1.0 - (w * 100.0_f64).max(w * 100.1);
    assert!(lo > 0.0 && lo < hi);
    // Free biases (eps = 0): the closed form is for the textbook SVM. (With eps > 0 and these
    // uncentred features, eps b |x| ~ 1e-4 would shift w visibly relative to its tiny size.)
    let cfg = SvmConfig {
        c,
        standardize: false,
        bias_regularization: 0.0,
        tolerance: 1e-10,
        ..Default::default()
    };
    let fit = fit_partition(x.view(), &labels, 2, &cfg).unwrap();
    assert!(fit.bias_polished, "{fit:?}");
    let wp = fit.partition.weights();
    let bp = fit.partition.biases();
    assert!(
        close(wp[[0, 0]] - wp[[1, 0]], w, 1e-5),
        "w {}",
        wp[[0, 0]] - wp[[1, 0]]
    );
    assert!(
        close(bp[0] - bp[1], lo, 1e-5),
        "b {} vs {lo}",
        bp[0] - bp[1]
    );
}

/// Full solve and working-set solve (forced by a zero threshold, first set `size` rows) of the
/// same data, optionally warm-started from `previous`; asserts that both reach the same optimum
/// and returns the working-set QP solution.
fn compare_working_set(
    x: &Array2<f64>,
    labels: &[usize],
    weights: Option<&[f64]>,
    s: usize,
    size: usize,
    polish: bool,
    previous: Option<&pwa_core::Partition>,
) -> RawFit {
    let full_cfg = SvmConfig {
        tolerance: 1e-10,
        polish_biases: polish,
        working_set_threshold: usize::MAX,
        ..Default::default()
    };
    let ws_cfg = SvmConfig {
        working_set_threshold: 0,
        working_set_size: size,
        ..full_cfg.clone()
    };
    let (full_fit, full_raw) = fit_impl(x.view(), labels, weights, s, &full_cfg).unwrap();
    let (ws_fit, ws_raw) = fit_impl_warm(x.view(), labels, weights, s, &ws_cfg, previous).unwrap();
    let (full_raw, ws_raw) = (full_raw.unwrap(), ws_raw.unwrap());
    let (a, b) = (&full_raw.solution, &ws_raw.solution);
    assert_eq!(a.working_set_rounds, 0);
    assert!(b.working_set_rounds >= 1);
    assert!(
        close(a.objective, b.objective, 1e-7),
        "objective: full {} vs working set {}",
        a.objective,
        b.objective
    );
    assert_eq!(full_fit.bias_polished, ws_fit.bias_polished);
    let scale = 1.0 + a.weights.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    for (u, v) in a.weights.iter().zip(&b.weights) {
        assert!((u - v).abs() <= 1e-4 * scale, "W: {u} vs {v}");
    }
    for (u, v) in a.biases.iter().zip(&b.biases) {
        assert!((u - v).abs() <= 1e-4 * scale, "b: {u} vs {v}");
    }
    // Predictions agree except at points within the accuracy of a tie.
    for t in 0..x.nrows() {
        let (ra, rb) = (
            full_fit.partition.region(x.row(t)),
            ws_fit.partition.region(x.row(t)),
        );
        if ra != rb {
            let scores = full_fit.partition.scores(x.row(t));
            assert!(
                (scores[ra] - scores[rb]).abs() < 1e-3,
                "row {t}: region {ra} vs {rb}, scores {scores:?}"
            );
        }
    }
    ws_raw
}

/// Overlapping clusters with some labels flipped: many support vectors, so a small first
/// working set misses rows the optimum needs.
fn noisy_clusters(seed: u64, s: usize, per: usize) -> (Array2<f64>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centers = [[0.0, 0.0], [1.0, 0.3], [0.3, 1.0]];
    let (mut x, mut labels) = clusters(&mut rng, &centers[..s], per, 0.8);
    x.column_mut(1).mapv_inplace(|v| 50.0 * v - 3.0);
    for l in labels.iter_mut() {
        if rng.random::<f64>() < 0.05 {
            *l = (*l + 1) % s;
        }
    }
    (x, labels)
}

#[test]
fn working_set_adds_the_violators_the_first_set_misses() {
    let (x, labels) = noisy_clusters(3, 3, 80);
    for polish in [true, false] {
        let raw = compare_working_set(&x, &labels, None, 3, 20, polish, None);
        let sol = &raw.solution;
        assert!(
            sol.working_set_rounds >= 2 && sol.working_set_rows > 20,
            "rounds {}, rows {}",
            sol.working_set_rounds,
            sol.working_set_rows
        );
        assert!(sol.working_set_rows < x.nrows(), "every row was needed");
        // Rows deep on the wrong side of one margin were linearized, not solved in the QP.
        assert!(sol.linearized_rows > 0, "no row was linearized");
        // The polish ran on fewer rows than stage 1 (rows far from their margin left out or
        // linearized) and still gave the full polish's biases (compare_working_set).
        if polish {
            assert!(
                sol.polish_rows > 0 && sol.polish_rows < sol.working_set_rows,
                "polish rows {} of {}",
                sol.polish_rows,
                sol.working_set_rows
            );
        }
        check_kkt(&raw, 3, SvmConfig::default().bias_regularization, 1e-5);
    }
}

#[test]
fn working_set_with_weights_and_an_empty_region() {
    let (x, labels) = noisy_clusters(5, 2, 60);
    let weights: Vec<f64> = (0..x.nrows()).map(|t| [0.0, 0.5, 2.0][t % 3]).collect();
    let raw = compare_working_set(&x, &labels, Some(&weights), 3, 15, true, None);
    check_kkt(&raw, 3, SvmConfig::default().bias_regularization, 1e-5);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: 8,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0016),
        ..proptest::prelude::ProptestConfig::default()
    })]

    #[test]
    fn working_set_solve_equals_the_full_qp(
        seed in 0u64..1_000_000,
        s in 2usize..=3,
        per in 40usize..=100,
        size in 10usize..=60,
        polish in proptest::bool::ANY,
    ) {
        let (x, labels) = noisy_clusters(seed, s, per);
        compare_working_set(&x, &labels, None, s, size, polish, None);
    }
}

#[test]
fn warm_started_working_set_reaches_the_same_optimum() {
    let (x, labels) = noisy_clusters(9, 3, 90);
    // The previous partition: the fit to slightly different labels, and a poor one (its
    // regions in another order); both must give the full optimum.
    let mut old_labels = labels.clone();
    for t in (0..old_labels.len()).step_by(7) {
        old_labels[t] = (old_labels[t] + 1) % 3;
    }
    let old = fit_partition(x.view(), &old_labels, 3, &SvmConfig::default()).unwrap();
    let order = [2, 0, 1];
    let shuffled = pwa_core::Partition::new(
        old.partition.weights().select(ndarray::Axis(0), &order),
        old.partition.biases().select(ndarray::Axis(0), &order),
    )
    .unwrap();
    // A previous partition of another dimension is ignored.
    let other = pwa_core::Partition::single(5);
    for previous in [&old.partition, &shuffled, &other] {
        let raw = compare_working_set(&x, &labels, None, 3, 16, true, Some(previous));
        check_kkt(&raw, 3, SvmConfig::default().bias_regularization, 1e-5);
    }
}

#[test]
fn warm_start_from_a_smaller_c_caps_the_first_set_and_reaches_the_same_optimum() {
    let (x, labels) = noisy_clusters(11, 3, 90);
    // At a small C the weights are small, so nearly every row is within score margin 2 of
    // another region: the first set is capped at `size` of them (evenly spread) plus
    // `size / 4` evenly spaced rows and one per missing label.
    let loose = SvmConfig {
        c: 0.01,
        ..Default::default()
    };
    let old = fit_partition(x.view(), &labels, 3, &loose).unwrap();
    let rows: Vec<usize> = (0..x.nrows()).collect();
    let near = rows
        .iter()
        .filter(|&&t| {
            let sc = old.partition.scores(x.row(t));
            (0..3).any(|j| j != labels[t] && sc[labels[t]] - sc[j] < 2.0)
        })
        .count();
    let size = 16;
    assert!(
        near > 4 * size,
        "only {near} rows near: the cap is not exercised"
    );
    let first = warm_working_set(x.view(), &rows, &labels, &old.partition, size);
    assert!(
        first.len() <= size + size / 4 + 3,
        "first set {} rows",
        first.len()
    );
    let raw = compare_working_set(&x, &labels, None, 3, size, true, Some(&old.partition));
    check_kkt(&raw, 3, SvmConfig::default().bias_regularization, 1e-5);
}
