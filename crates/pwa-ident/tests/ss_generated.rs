//! State-space identification on generated systems (`pwa_ident::synth`) scored against their
//! truth: the trimmed refit against plain least squares when the state resets at every switch,
//! and a single-output system (q = 1 < n = 2). Small sizes for CI; `cargo xtask bench-ident`
//! runs the large, many-seed versions.

use pwa_ident::score::{eigenvalue_error, matching, misclassification};
use pwa_ident::ss::{RefitSamples, SsConfig, identify_ss};
use pwa_ident::synth::{SsDataSet, SsSpec, ss_data};
use pwa_select::SelectStatus;

/// Worst relative eigenvalue error over the true modes (modes matched on the training
/// assignment) and the learned partition's misclassification of the test split.
fn scores(set: &SsDataSet, config: &SsConfig) -> (f64, f64, pwa_ident::ss::SsReport) {
    let (model, report) = identify_ss(&set.train, config).unwrap();
    let truth: Vec<usize> = report
        .observations
        .iter()
        .map(|&(tr, t)| set.train.trials()[tr].modes().unwrap()[t])
        .collect();
    let map = matching(&report.selection.assignment, &truth);
    let mut eig = 0.0f64;
    for j in 0..set.truth.n_modes() {
        let i = map
            .iter()
            .position(|m| *m == Some(j))
            .expect("every true mode is matched");
        eig = eig.max(
            eigenvalue_error(model.submodels[i].a.view(), set.truth.submodels[j].a.view()).unwrap(),
        );
    }
    let est = model.estimate_states(&set.test, None).unwrap();
    let modes: Vec<Option<usize>> = est.modes.iter().map(|&m| Some(m)).collect();
    let tm: Vec<usize> = set
        .test
        .trials()
        .iter()
        .flat_map(|t| t.modes().unwrap().to_vec())
        .collect();
    (eig, misclassification(&modes, &tm), report)
}

/// With the state scaled by 0.6 at every switch, the steps whose interval holds a switch follow
/// neither mode. The trimmed, iterated refit recovers both modes' eigenvalues to 2 %; plain
/// least squares on every assigned observation after the raw-loss selection (the pipeline of
/// earlier versions) does not.
#[test]
fn trimmed_refit_is_not_biased_by_resets() {
    for seed in [0u64, 3] {
        let spec = SsSpec {
            trials: 4,
            samples: 150,
            noise: 0.005,
            reset: Some(0.6),
            ..SsSpec::default()
        };
        let set = ss_data(&spec, seed).unwrap();
        let config = SsConfig {
            order: 2,
            modes: 2,
            segment: 15,
            ..SsConfig::default()
        };
        let (eig, _, report) = scores(&set, &config);
        assert!(
            eig <= 0.02,
            "seed {seed}: trimmed refit eigenvalue error {eig}"
        );
        assert!(report.kept.iter().any(|k| !k), "the resets are trimmed");
        // The pipeline of earlier versions: plain least squares after the selection on the raw
        // loss (the bounded selection loss alone brings seed 0 to 1.2 %: the selected
        // candidates are no longer pulled by the reset steps).
        let plain = SsConfig {
            refit_samples: RefitSamples::All,
            reassign: false,
            refit_iterations: 1,
            selection_loss_bound: None,
            ..config
        };
        let (eig_plain, _, _) = scores(&set, &plain);
        assert!(
            eig_plain > 0.02,
            "seed {seed}: plain least squares eigenvalue error {eig_plain} (expected > 2 %)"
        );
    }
}

/// One output for two states, C shared, D differing by mode: the selection is certified, the
/// eigenvalues within 5 % and the test split misclassified at most 8 % and within 4 points of
/// the true partition applied to the same noisy outputs (state estimated by the true model).
#[test]
fn single_output_system_is_identified_and_certified() {
    let spec = SsSpec {
        outputs: 1,
        trials: 8,
        samples: 200,
        noise: 0.005,
        ..SsSpec::default()
    };
    let set = ss_data(&spec, 0).unwrap();
    let config = SsConfig {
        order: 2,
        modes: 2,
        segment: 30,
        ..SsConfig::default()
    };
    let (eig, mis, report) = scores(&set, &config);
    assert_eq!(report.window, 6, "default w = 3 ceil(n / q) for q < n");
    assert_eq!(report.selection.status, SelectStatus::Optimal);
    assert!(report.selection.gap <= 1e-6, "gap {}", report.selection.gap);
    assert!(eig <= 0.05, "eigenvalue error {eig}");
    let truth = set
        .truth
        .estimate_states(&set.test, Some(report.window))
        .unwrap();
    let tm: Vec<usize> = set
        .test
        .trials()
        .iter()
        .flat_map(|t| t.modes().unwrap().to_vec())
        .collect();
    let true_mis = misclassification(
        &truth.modes.iter().map(|&m| Some(m)).collect::<Vec<_>>(),
        &tm,
    );
    // The target for q < n is 8 %. With the windowed classification of new data
    // (`estimate_states` picks, per sample, the best of the windows that hold it) the true
    // partition misclassifies 0.6 % of this set and the learned one 3.7 % (bench-ident's
    // g2-one over five seeds: 0.5 to 17.7 points above the true partition).
    assert!(
        mis <= 0.08 && mis <= true_mis + 0.04,
        "test misclassification {mis} (true partition {true_mis})"
    );
}

/// Three modes measured in full, D differing by mode: the observation whose loss window holds a
/// switch (the prediction of y(t + 1) needs the next mode's D) is explained by no mode, and
/// with the raw squared loss these 6 % of the observations made most of the selection's
/// objective. On this system (two modes whose dynamics differ by about twice the noise level)
/// the selection then spent its third mode on them and merged the two similar modes: a true
/// mode had no learned mode, the eigenvalues of the merged one were 19 % off and the partition
/// misclassified 26 % of its own training states. The bounded selection loss (the default)
/// keeps the three modes apart.
#[test]
fn bounded_selection_loss_keeps_similar_modes_apart() {
    let spec = SsSpec {
        modes: 3,
        trials: 6,
        samples: 200,
        ..SsSpec::default()
    };
    let set = ss_data(&spec, 2).unwrap();
    // No branch-and-bound: the LP's rounding, the same on every machine.
    let config = SsConfig {
        modes: 3,
        integer_time_limit: 0.0,
        ..SsConfig::default()
    };
    let (eig, _, report) = scores(&set, &config);
    assert!(report.selection_loss_bound.is_some());
    assert!(eig < 0.03, "eigenvalue error {eig}");
    let pmis = report.partition_misclassification.unwrap();
    assert!(pmis < 0.06, "partition misclassification {pmis}");

    // The raw loss (the selection of earlier versions) loses a mode.
    let raw = SsConfig {
        selection_loss_bound: None,
        ..config
    };
    let (eig_raw, _, report_raw) = scores(&set, &raw);
    let pmis_raw = report_raw.partition_misclassification.unwrap();
    assert!(
        eig_raw > 0.1 && pmis_raw > 0.15,
        "raw loss: eigenvalue error {eig_raw}, partition misclassification {pmis_raw}"
    );
}

/// The bounded loss keeps every observation's best candidate, is below its bound and about the
/// raw loss well below it; the noise level is the level of the well-fitting candidates.
#[test]
fn bounded_losses_keep_the_argmin_and_the_bound() {
    use ndarray::Array2;
    use pwa_ident::ss::{bound_losses, noise_level};
    // 200 candidates x 60 observations: candidate k fits observations t = k mod 3 (mod 3) at
    // loss 0.01 (one mode of three), the others at 1 + (k + t) / 100; one observation is
    // explained by nobody (loss 1000).
    let raw = Array2::from_shape_fn((200, 60), |(k, t)| {
        if t == 59 {
            1000.0
        } else if k % 3 == t % 3 {
            0.01 + 1e-5 * k as f64
        } else {
            1.0 + (k + t) as f64 / 100.0
        }
    });
    // Each row: 20 of its 60 entries are ~0.01, so its 1/6 quantile (s = 3) is ~0.01.
    let m = noise_level(raw.view(), 3);
    assert!((0.01..0.0101).contains(&m), "noise level {m}");
    let mut b = raw.clone();
    let c = bound_losses(&mut b, Some(10.0), 3).unwrap();
    assert!((c - 10.0 * m).abs() < 1e-12);
    for t in 0..60 {
        let argmin = |a: &Array2<f64>| {
            (0..200)
                .min_by(|&i, &j| a[[i, t]].total_cmp(&a[[j, t]]))
                .unwrap()
        };
        assert_eq!(argmin(&raw), argmin(&b));
    }
    assert!(b.iter().all(|v| *v < c));
    let small = b[[0, 0]];
    assert!((small - raw[[0, 0]]).abs() < 0.1 * raw[[0, 0]]);
    assert!(bound_losses(&mut raw.clone(), None, 3).is_none());
}

/// One output for two states at 1 % noise (8 trials of 200 samples): with the q < n alignment
/// and refit of issue 13 (states compared at the mode switch and the alignment refined by the
/// outputs around the switches, the modes refitted by the projected window misfit, aligned
/// again at the final labels' switches, the partition's states estimated as the classifier's)
/// every mode's eigenvalues are within 2.5 % of the truth and the learned partition
/// misclassifies at most 5 % of the test split; the pipeline before (`realign` and
/// `prediction_error_refit` off) misses some mode's eigenvalues by more than 3 % (measured:
/// seeds 0 / 1, new 1.3 / 1.8 % and 2.9 / 3.9 %, before 4.5 / 3.5 % and 4.7 / 6.8 %).
#[test]
fn single_output_alignment_and_refit_recover_the_modes() {
    for seed in [0u64, 1] {
        let spec = SsSpec {
            outputs: 1,
            trials: 8,
            samples: 200,
            noise: 0.01,
            ..SsSpec::default()
        };
        let set = ss_data(&spec, seed).unwrap();
        let config = SsConfig {
            order: 2,
            modes: 2,
            segment: 30,
            ..SsConfig::default()
        };
        let (eig, mis, _) = scores(&set, &config);
        assert!(eig <= 0.025, "seed {seed}: eigenvalue error {eig}");
        assert!(mis <= 0.05, "seed {seed}: test misclassification {mis}");
        let before = SsConfig {
            realign: false,
            prediction_error_refit: false,
            ..config
        };
        let (eig_before, _, _) = scores(&set, &before);
        assert!(
            eig_before > 0.03,
            "seed {seed}: eigenvalue error before {eig_before} (expected > 3 %)"
        );
    }
}
