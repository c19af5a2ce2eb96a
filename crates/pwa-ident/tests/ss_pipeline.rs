//! State-space PWA identification end to end on the seeded two-mode fixture
//! (`fixtures/ss`, written by `cargo run -p pwa-ident --example make_ss_fixture`), the loss
//! of state-space candidates, and bad input.

use std::path::PathBuf;

use ndarray::{Array1, Array2, array};
use proptest::prelude::*;
use pwa_core::{CsvSpec, Dataset, PartitionDomain, PwaModel, PwaStateSpaceModel, Trial, load_csv};
use pwa_ident::IdentError;
use pwa_ident::ss::{SsConfig, SsLoss, identify_ss};
use pwa_ident::subspace::{SubspaceFit, eigenvalues};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn fixture_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/ss"))
}

fn load_fixture() -> (Dataset, PwaStateSpaceModel) {
    let spec = CsvSpec {
        trial: Some("trial".into()),
        mode: Some("mode".into()),
        ..CsvSpec::new(&["u"], &["y1", "y2"], 1.0)
    };
    let data = load_csv(&fixture_dir().join("two_mode.csv"), &spec).unwrap();
    let truth = match PwaModel::load_json(&fixture_dir().join("two_mode_truth.json")).unwrap() {
        PwaModel::StateSpace(m) => m,
        other => panic!("truth is not a state-space model: {other:?}"),
    };
    (data, truth)
}

fn fixture_config(domain: PartitionDomain) -> SsConfig {
    SsConfig {
        order: 2,
        segment: 15,
        modes: 2,
        partition_domain: domain,
        ..SsConfig::default()
    }
}

/// Checks misclassification, eigenvalues and the learned switching line on a grid.
fn check_against_truth(domain: PartitionDomain) {
    let (data, truth) = load_fixture();
    assert_eq!(data.trials().len(), 4);
    let (model, report) = identify_ss(&data, &fixture_config(domain)).unwrap();
    let mis = report.misclassification.unwrap();
    assert!(mis <= 0.05, "misclassification {mis}");
    assert_eq!(model.n_modes(), 2);

    // Match estimated modes to true modes by majority on the assigned observations.
    let mut counts = [[0usize; 2]; 2];
    for (o, a) in report.selection.assignment.iter().enumerate() {
        if let Some(i) = a {
            let (tr, t) = report.observations[o];
            counts[*i][data.trials()[tr].modes().unwrap()[t]] += 1;
        }
    }
    let to_true = |i: usize| if counts[i][0] >= counts[i][1] { 0 } else { 1 };
    assert_ne!(
        to_true(0),
        to_true(1),
        "both modes matched to the same true mode: {counts:?}"
    );

    for i in 0..2 {
        let est = eigenvalues(model.submodels[i].a.view()).unwrap();
        let tru = eigenvalues(truth.submodels[to_true(i)].a.view()).unwrap();
        for &(re, im) in &tru {
            let err = est
                .iter()
                .map(|&(er, ei)| ((er - re).powi(2) + (ei - im).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            let rel = err / (re * re + im * im).sqrt();
            assert!(
                rel <= 0.02,
                "mode {i}: eigenvalues {est:?} vs true {tru:?} ({rel})"
            );
        }
    }

    // The state basis is the output coordinates, which here are the true states (C = I,
    // h = 0): the learned partition must reproduce the true regions on a grid over the
    // data's range (inputs at 0 for the state-input domain).
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for tr in data.trials() {
        for row in tr.y().rows() {
            for k in 0..2 {
                lo[k] = lo[k].min(row[k]);
                hi[k] = hi[k].max(row[k]);
            }
        }
    }
    let m = 41;
    let mut agree = 0;
    let u0 = array![0.0];
    for a in 0..m {
        for b in 0..m {
            let x = array![
                lo[0] + (hi[0] - lo[0]) * a as f64 / (m - 1) as f64,
                lo[1] + (hi[1] - lo[1]) * b as f64 / (m - 1) as f64
            ];
            let est = to_true(model.mode(x.view(), u0.view()));
            let tru = truth.mode(x.view(), u0.view());
            agree += usize::from(est == tru);
        }
    }
    let share = agree as f64 / (m * m) as f64;
    assert!(
        share >= 0.95,
        "partition agrees with the true regions on {share} of the grid"
    );
    assert!(report.partition_misclassification.unwrap() <= 0.05);
}

#[test]
fn fixture_state_only_partition() {
    check_against_truth(PartitionDomain::StateOnly);
}

#[test]
fn fixture_state_input_partition() {
    check_against_truth(PartitionDomain::StateInput);
}

/// A random stable affine system as a subspace fit (n = 2, p = 1, q = 2 or 1).
fn random_fit(seed: u64, q: usize) -> SubspaceFit {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
    let (r, th) = (0.8, 0.4);
    let a0 = array![
        [r * f64::cos(th), -r * f64::sin(th)],
        [r * f64::sin(th), r * f64::cos(th)]
    ];
    let tm = Array2::from_shape_fn((2, 2), |(i, j)| f64::from(u8::from(i == j)) + 0.3 * gauss());
    let ti = inv2(&tm);
    SubspaceFit {
        a: tm.dot(&a0).dot(&ti),
        b: Array2::from_shape_fn((2, 1), |_| gauss()),
        c: Array2::from_shape_fn((q, 2), |_| gauss()),
        d: Array2::from_shape_fn((q, 1), |_| gauss()),
        g: Array1::from_shape_fn(2, |_| gauss()),
        h: Array1::from_shape_fn(q, |_| gauss()),
        singular_values: vec![],
        block_rows: 0,
        residual_rms: 0.0,
    }
}

fn inv2(m: &Array2<f64>) -> Array2<f64> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    array![[m[(1, 1)], -m[(0, 1)]], [-m[(1, 0)], m[(0, 0)]]] / det
}

fn simulate(f: &SubspaceFit, t_len: usize, seed: u64) -> Trial {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let u = Array2::from_shape_fn((t_len, 1), |_| StandardNormal.sample(&mut rng));
    let mut y = Array2::<f64>::zeros((t_len, f.c.nrows()));
    let mut x = array![1.0, -0.5];
    for t in 0..t_len {
        y.row_mut(t)
            .assign(&(f.c.dot(&x) + f.d.dot(&u.row(t)) + &f.h));
        x = f.a.dot(&x) + f.b.dot(&u.row(t)) + &f.g;
    }
    Trial::new(u, y, 1.0, None).unwrap()
}

/// The same model in another state basis: x' = T x + o.
fn change_basis(f: &SubspaceFit, tm: &Array2<f64>, o: &Array1<f64>) -> SubspaceFit {
    let ti = inv2(tm);
    let a = tm.dot(&f.a).dot(&ti);
    let c = f.c.dot(&ti);
    SubspaceFit {
        g: tm.dot(&f.g) + (Array2::<f64>::eye(2) - &a).dot(o),
        h: &f.h - &c.dot(o),
        a,
        b: tm.dot(&f.b),
        c,
        ..f.clone()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// The loss is zero for the model that generated noise-free data, for any window, and it
    /// does not depend on the candidate's state basis or gauge.
    #[test]
    fn loss_is_exact_and_basis_invariant(seed in any::<u64>(), q in 1usize..=2, extra in 0usize..=2,
                                         t00 in -1.0f64..1.0, t01 in -1.0f64..1.0, o0 in -2.0f64..2.0) {
        let truth = random_fit(seed, q);
        let data = Dataset::new(vec![simulate(&truth, 40, seed ^ 1), simulate(&truth, 30, seed ^ 2)]).unwrap();
        let window = 2usize.div_ceil(q) + extra;
        let other = random_fit(seed.wrapping_add(7), q);
        let tm = array![[1.5 + t00, t01], [0.2, 1.0 - 0.5 * t00]];
        let moved = change_basis(&truth, &tm, &array![o0, -o0]);
        let weights = vec![1.0; q];
        let loss = SsLoss::new(&data, &[truth.clone(), moved, other], window, &weights).unwrap();
        prop_assert_eq!(loss.observations().len(), 40 - window + 30 - window);
        let m = loss.matrix();
        let scale = data.trials().iter().map(|t| t.y().iter().map(|v| v * v).sum::<f64>()).sum::<f64>();
        for t in 0..m.ncols() {
            prop_assert!(m[(0, t)] <= 1e-18 * scale, "truth loss {} at {t}", m[(0, t)]);
            prop_assert!((m[(1, t)] - m[(0, t)]).abs() <= 1e-16 * scale, "basis changed the loss at {t}");
        }
        prop_assert!(m.row(2).sum() > 1e-6 * scale, "another model explains the data: {}", m.row(2).sum());
    }
}

/// The loss matrix is bit-for-bit the same with 1 and 2 threads.
#[test]
fn loss_matrix_is_deterministic_across_thread_counts() {
    let (data, _) = load_fixture();
    let fits: Vec<SubspaceFit> = (0..6).map(|k| random_fit(k, 2)).collect();
    let loss = SsLoss::new(&data, &fits, 2, &[1.0, 2.0]).unwrap();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| loss.matrix())
    };
    let (a, b) = (run(1), run(2));
    assert!(
        a.iter()
            .zip(b.iter())
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
}

fn small_data(t_len: usize) -> Dataset {
    let f = random_fit(3, 2);
    Dataset::new(vec![simulate(&f, 60, 1), simulate(&f, t_len, 2)]).unwrap()
}

#[test]
fn segment_too_short_for_the_order() {
    let cfg = SsConfig {
        segment: 11,
        ..SsConfig::default()
    };
    // n = 2, p = 1, q = 2: i = 2 block rows, K >= (2p + q + 2) i = 12.
    let err = identify_ss(&small_data(60), &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            IdentError::InvalidSetting {
                name: "segment",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn order_zero() {
    let cfg = SsConfig {
        order: 0,
        ..SsConfig::default()
    };
    let err = identify_ss(&small_data(60), &cfg).unwrap_err();
    assert!(
        matches!(err, IdentError::InvalidSetting { name: "order", .. }),
        "{err}"
    );
}

#[test]
fn trial_shorter_than_the_segment() {
    let cfg = SsConfig {
        segment: 20,
        ..SsConfig::default()
    };
    let err = identify_ss(&small_data(19), &cfg).unwrap_err();
    match err {
        IdentError::TrialTooShort {
            trial, len, needed, ..
        } => assert_eq!((trial, len, needed), (1, 19, 20)),
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn window_too_short_to_observe_the_state() {
    let f = random_fit(4, 1);
    let data = Dataset::new(vec![simulate(&f, 80, 1)]).unwrap();
    let cfg = SsConfig {
        window: Some(1),
        ..SsConfig::default()
    };
    let err = identify_ss(&data, &cfg).unwrap_err();
    assert!(
        matches!(err, IdentError::InvalidSetting { name: "window", .. }),
        "{err}"
    );
}

/// Segments with a constant input are skipped (and counted); only such segments is an error.
#[test]
fn constant_input_segments() {
    let f = random_fit(5, 2);
    let mut trial = simulate(&f, 80, 3);
    let (mut u, _) = (trial.u().to_owned(), ());
    for t in 0..30 {
        u[(t, 0)] = 0.5;
    }
    // Re-simulate with the modified input so the data stay consistent.
    let mut y = Array2::<f64>::zeros((80, 2));
    let mut x = array![1.0, -0.5];
    for t in 0..80 {
        y.row_mut(t)
            .assign(&(f.c.dot(&x) + f.d.dot(&u.row(t)) + &f.h));
        x = f.a.dot(&x) + f.b.dot(&u.row(t)) + &f.g;
    }
    trial = Trial::new(u, y.clone(), 1.0, None).unwrap();
    let data = Dataset::new(vec![trial]).unwrap();
    let cfg = SsConfig {
        modes: 1,
        ..SsConfig::default()
    };
    let (_, report) = identify_ss(&data, &cfg).unwrap();
    // Segments starting at 0..=10 lie inside the constant part (K = 20).
    assert!(
        report.skipped_segments >= 11,
        "skipped {}",
        report.skipped_segments
    );
    assert!(
        report
            .first_skip_reason
            .as_deref()
            .unwrap_or("")
            .contains("not persistently exciting")
    );

    let flat = Trial::new(Array2::from_elem((80, 1), 0.5), y, 1.0, None).unwrap();
    let err = identify_ss(&Dataset::new(vec![flat]).unwrap(), &cfg).unwrap_err();
    assert!(matches!(err, IdentError::Unidentifiable { .. }), "{err}");
}

/// One output for two states (q < n): the modes' bases are aligned at the switches. The
/// fixture's system is simulated again with only y1 measured (input sd 0.3, noise sd 0.002); the estimated states of both
/// modes must be one affine image of the true states (a common basis), and the modes and
/// eigenvalues must be recovered.
#[test]
fn single_output_aligns_bases_at_switches() {
    let (_, truth) = load_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut trials = Vec::new();
    let mut true_states = Vec::new();
    for k in 0..6 {
        let u = Array2::from_shape_fn((150, 1), |_| {
            0.3 * Distribution::<f64>::sample(&StandardNormal, &mut rng)
        });
        let phi = 0.9 * k as f64;
        let sim = truth
            .simulate(array![2.0 * phi.cos(), 2.0 * phi.sin()].view(), u.view())
            .unwrap();
        let y = Array2::from_shape_fn((150, 1), |(t, _)| {
            sim.outputs[(t, 0)] + 0.002 * Distribution::<f64>::sample(&StandardNormal, &mut rng)
        });
        true_states.push(sim.states.clone());
        trials.push(Trial::new(u, y, 1.0, Some(sim.modes.clone())).unwrap());
    }
    let data = Dataset::new(trials).unwrap();
    // With one output the default window w = ceil(n / q) = 2 leaves a single prediction
    // residual per observation, which barely separates two smooth rotations; w = 4 does.
    let cfg = SsConfig {
        order: 2,
        segment: 18,
        window: Some(4),
        modes: 2,
        partition_domain: PartitionDomain::StateOnly,
        ..SsConfig::default()
    };
    let (model, report) = identify_ss(&data, &cfg).unwrap();
    assert_eq!(report.window, 4);
    let mis = report.misclassification.unwrap();
    assert!(mis <= 0.05, "misclassification {mis}");
    assert!(report.partition_misclassification.unwrap() <= 0.05);
    assert!(
        report
            .alignment
            .contains(&pwa_ident::ss::BasisAlignment::Switches),
        "{:?}",
        report.alignment
    );

    // One affine map from true to estimated states for all assigned observations.
    let mut xs = Vec::new();
    let mut est = Vec::new();
    for (o, st) in report.states.iter().enumerate() {
        if let Some(x) = st {
            let (tr, t) = report.observations[o];
            xs.push([true_states[tr][(t, 0)], true_states[tr][(t, 1)], 1.0]);
            est.push([x[0], x[1]]);
        }
    }
    let phi = Array2::from_shape_fn((xs.len(), 3), |(r, k)| xs[r][k]);
    let tgt = Array2::from_shape_fn((est.len(), 2), |(r, k)| est[r][k]);
    // Normal equations (3 x 3) solved by Cramer's rule-free Gauss elimination via inverse.
    let ata = phi.t().dot(&phi);
    let atb = phi.t().dot(&tgt);
    let coef = inv3(&ata).dot(&atb);
    let res = &tgt - &phi.dot(&coef);
    for k in 0..2 {
        let col = tgt.column(k);
        let mean = col.sum() / col.len() as f64;
        let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
        let r2 = 1.0 - res.column(k).iter().map(|v| v * v).sum::<f64>() / var;
        assert!(
            r2 > 0.98,
            "state {k}: one affine map explains R^2 = {r2} only"
        );
    }

    let mut counts = [[0usize; 2]; 2];
    for (o, a) in report.selection.assignment.iter().enumerate() {
        if let Some(i) = a {
            let (tr, t) = report.observations[o];
            counts[*i][data.trials()[tr].modes().unwrap()[t]] += 1;
        }
    }
    for i in 0..2 {
        let j = if counts[i][0] >= counts[i][1] { 0 } else { 1 };
        let e = eigenvalues(model.submodels[i].a.view()).unwrap();
        let tr = eigenvalues(truth.submodels[j].a.view()).unwrap();
        for &(re, im) in &tr {
            let err = e
                .iter()
                .map(|&(er, ei)| ((er - re).powi(2) + (ei - im).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            assert!(
                err / (re * re + im * im).sqrt() <= 0.02,
                "mode {i}: {e:?} vs {tr:?}"
            );
        }
    }
}

fn inv3(m: &Array2<f64>) -> Array2<f64> {
    let a = |i: usize, j: usize| m[(i, j)];
    let det = a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
        - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
        + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
    let cof = Array2::from_shape_fn((3, 3), |(i, j)| {
        let r: Vec<usize> = (0..3).filter(|&k| k != j).collect();
        let c: Vec<usize> = (0..3).filter(|&k| k != i).collect();
        let minor = a(r[0], c[0]) * a(r[1], c[1]) - a(r[0], c[1]) * a(r[1], c[0]);
        if (i + j) % 2 == 0 { minor } else { -minor }
    });
    cof / det
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// The smoothed loss row is, at every observation, the mean of the raw row over the
    /// observations of the same trial within h of it (brute force), and h = 0 leaves it alone.
    #[test]
    fn smoothed_row_is_the_trialwise_moving_mean(lens in proptest::collection::vec(1usize..12, 1..4),
                                                 h in 0usize..5, seed in any::<u64>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let obs: Vec<(usize, usize)> = lens
            .iter()
            .enumerate()
            .flat_map(|(k, &n)| (0..n).map(move |t| (k, t)))
            .collect();
        let raw: Vec<f64> = obs.iter().map(|_| StandardNormal.sample(&mut rng)).collect();
        let mut row = raw.clone();
        pwa_ident::ss::smooth_row(&mut row, &obs, h);
        for (o, &(k, t)) in obs.iter().enumerate() {
            let near: Vec<f64> = obs
                .iter()
                .zip(&raw)
                .filter(|((k2, t2), _)| *k2 == k && t2.abs_diff(t) <= h)
                .map(|(_, v)| *v)
                .collect();
            let mean = near.iter().sum::<f64>() / near.len() as f64;
            prop_assert!((row[o] - mean).abs() <= 1e-12, "obs {o}: {} against {mean}", row[o]);
            if h == 0 {
                prop_assert_eq!(row[o], raw[o]);
            }
        }
    }
}

/// With a smoothed loss the dense and the matrix-free selection (forced by
/// `dense_loss_limit = 1`) see the same matrix and give the same selection; the smoothing
/// changes the eq.-9 assignment (it is not the identity on this fixture).
#[test]
fn smoothed_loss_dense_and_matrix_free_agree() {
    let (data, _) = load_fixture();
    let smoothed = SsConfig {
        loss_smoothing: 3,
        refit: false,
        ..fixture_config(PartitionDomain::StateOnly)
    };
    let (_, dense) = identify_ss(&data, &smoothed).unwrap();
    let (_, free) = identify_ss(
        &data,
        &SsConfig {
            dense_loss_limit: 1,
            ..smoothed.clone()
        },
    )
    .unwrap();
    assert!(!dense.matrix_free && free.matrix_free);
    assert_eq!(dense.selection.selected, free.selection.selected);
    assert_eq!(dense.selection.assignment, free.selection.assignment);
    let rel = (dense.selection.integer_cost - free.selection.integer_cost).abs()
        / dense.selection.integer_cost;
    assert!(
        rel <= 1e-9,
        "costs {} and {}",
        dense.selection.integer_cost,
        free.selection.integer_cost
    );
    let (_, plain) = identify_ss(
        &data,
        &SsConfig {
            loss_smoothing: 0,
            ..smoothed
        },
    )
    .unwrap();
    assert_ne!(plain.selection.assignment, dense.selection.assignment);
}
