//! The number of modes from data (`pwa_ident::structure`): the 3-mode PWARX fixture, a seeded
//! 2-mode PWARX set and the 2-mode state-space fixture give their true `s`; the cost path is
//! certified; the held-out errors are per trial, over the intervals without a switch (all of a
//! PWARX set's); one trial falls back to the criterion; bad budgets are named.

use std::path::PathBuf;

use proptest::prelude::*;
use pwa_core::{CsvSpec, Dataset, RegressorSpec, load_csv};
use pwa_ident::IdentError;
use pwa_ident::arx::ArxConfig;
use pwa_ident::candidates::Sampling;
use pwa_ident::ss::SsConfig;
use pwa_ident::structure::{
    ChoiceRule, ModesPath, ModesPoint, PWARX_CAP_FACTOR, Pipeline, StructureConfig, Tolerance,
    ValidationLoss, choose_modes, modes_path, structure_arx_data, trial_loss,
};

fn fixture(dir: &str, name: &str, outputs: &[&str]) -> Dataset {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(dir);
    let spec = CsvSpec {
        trial: Some("trial".into()),
        mode: Some("mode".into()),
        ..CsvSpec::new(&["u"], outputs, 1.0)
    };
    load_csv(&dir.join(name), &spec).unwrap()
}

fn arx() -> Pipeline {
    Pipeline::Arx(ArxConfig::new(RegressorSpec::new(1, 0, 1), 1))
}

fn structure(max_modes: usize) -> StructureConfig {
    StructureConfig {
        max_modes,
        ..StructureConfig::default()
    }
}

/// Costs nonincreasing in s, each bound below its cost, validation errors present.
fn check_path(path: &ModesPath, trials: usize) {
    for (i, p) in path.points.iter().enumerate() {
        assert_eq!(p.modes, i + 1);
        assert!(
            p.bound <= p.cost,
            "s {}: bound {} > cost {}",
            p.modes,
            p.bound,
            p.cost
        );
        if i > 0 {
            assert!(
                p.cost <= path.points[i - 1].cost,
                "cost rose at s {}",
                p.modes
            );
        }
        // Validated up to the early stop, not beyond.
        assert_eq!(
            p.validation_error.is_some(),
            trials > 1 && p.failures.is_empty() && p.modes <= path.validated
        );
        // The validation error is the mean of the per-trial errors; the error over every
        // interval (switches included) is reported beside it.
        if let Some(e) = p.validation_error {
            assert_eq!(p.trial_errors.len(), trials);
            let mean = p.trial_errors.iter().map(|e| e.unwrap()).sum::<f64>() / trials as f64;
            assert!((mean - e).abs() <= 1e-12 * e.abs().max(1.0));
            assert!(p.all_intervals_error.is_some());
        }
    }
    // s = 1 is always reached by the priced program (the largest prices).
    assert!(
        path.points[0]
            .lambda_range
            .is_some_and(|r| r.1.is_infinite())
    );
}

#[test]
fn three_mode_fixture_gives_three() {
    let data = fixture("pwarx", "pwarx_1d.csv", &["y"]);
    // The plain mean (the capped PWARX default is the test below), so that the held-out error
    // equals the error over every interval when none is left out.
    let cfg = StructureConfig {
        validation_loss: Some(ValidationLoss::Mean),
        ..structure(4)
    };
    let out = modes_path(&data, &arx(), &cfg).unwrap();
    check_path(&out.path, 3);
    assert_eq!(out.path.rule, ChoiceRule::OneStandardError);
    assert_eq!(out.path.chosen, 3, "{:#?}", out.path.points);
    assert_eq!(out.model.n_modes(), 3);
    // Fewer modes than the truth predict much worse held out.
    let e = |s: usize| out.path.points[s - 1].validation_error.unwrap();
    assert!(e(2) > 2.0 * e(3), "e(2) {} e(3) {}", e(2), e(3));
    // A PWARX regressor decides the mode of its sample: no interval holds a switch.
    for p in &out.path.points {
        assert_eq!(p.switch_intervals, 0);
        assert_eq!(p.all_intervals_error, p.validation_error);
    }
}

#[test]
fn two_mode_arx_set_gives_two() {
    let data = structure_arx_data(2, 0.2, 0.01, 4, 80, 7).unwrap();
    let out = modes_path(&data, &arx(), &structure(3)).unwrap();
    check_path(&out.path, 4);
    assert_eq!(out.path.chosen, 2, "{:#?}", out.path.points);
}

#[test]
fn two_mode_state_space_fixture_gives_two() {
    let data = fixture("ss", "two_mode.csv", &["y1", "y2"]);
    let pipeline = Pipeline::Ss(SsConfig {
        order: 2,
        segment: 15,
        stride: 3,
        ..SsConfig::default()
    });
    let out = modes_path(&data, &pipeline, &structure(3)).unwrap();
    check_path(&out.path, 4);
    assert_eq!(out.path.chosen, 2, "{:#?}", out.path.points);
}

#[test]
fn one_trial_falls_back_to_the_criterion() {
    let data = structure_arx_data(2, 0.3, 0.01, 1, 150, 3).unwrap();
    let out = modes_path(&data, &arx(), &structure(3)).unwrap();
    assert_eq!(out.path.rule, ChoiceRule::Criterion);
    assert_eq!(out.path.folds, 0);
    assert!(out.path.warnings.iter().any(|w| w.contains("one trial")));
    assert!(out.path.points.iter().all(|p| p.validation_error.is_none()));
    // The choice is the least criterion.
    let best = out
        .path
        .points
        .iter()
        .min_by(|a, b| a.criterion.unwrap().total_cmp(&b.criterion.unwrap()))
        .unwrap();
    assert_eq!(out.path.chosen, best.modes);
}

#[test]
fn bad_budgets_are_named() {
    let data = structure_arx_data(2, 0.3, 0.01, 2, 40, 3).unwrap();
    let err = modes_path(&data, &arx(), &structure(0)).err().unwrap();
    assert!(
        matches!(
            err,
            IdentError::InvalidSetting {
                name: "max_modes",
                ..
            }
        ),
        "{err}"
    );
    // Three candidates only.
    let mut cfg = ArxConfig::new(RegressorSpec::new(1, 0, 1), 1);
    cfg.candidates.sampling = Sampling::Random { count: 3, seed: 0 };
    let err = modes_path(&data, &Pipeline::Arx(cfg), &structure(4))
        .err()
        .unwrap();
    match err {
        IdentError::InvalidSetting { name, reason } => {
            assert_eq!(name, "max_modes");
            assert!(reason.contains("only 3 candidates"), "{reason}");
        }
        other => panic!("{other}"),
    }
}

/// A validated point of a hand-made path: per trial, its interval errors.
fn point(s: usize, trials: Vec<Vec<f64>>) -> ModesPoint {
    let mean = |e: &Vec<f64>| e.iter().sum::<f64>() / e.len() as f64;
    let errors: Vec<Option<f64>> = trials.iter().map(|e| Some(mean(e))).collect();
    ModesPoint {
        modes: s,
        cost: 1.0 / s as f64,
        bound: 0.0,
        lambda_range: None,
        fitted_modes: Some(s),
        training_error: None,
        criterion: None,
        validation_error: None,
        validation_se: None,
        trial_errors: errors.clone(),
        trial_mean_errors: errors,
        trial_intervals: trials.into_iter().map(Some).collect(),
        all_intervals_error: None,
        all_intervals_se: None,
        switch_intervals: 0,
        failures: Vec::new(),
        validation_seconds: (0.0, 0.0),
    }
}

/// 5 trials of 100 intervals at the noise level `level` (a fixed spread around it), with
/// `outliers[i]` intervals of trial `i` set to `size`.
fn trials(level: f64, outliers: [usize; 5], size: f64) -> Vec<Vec<f64>> {
    (0..5)
        .map(|i| {
            (0..100)
                .map(|j| {
                    if j < outliers[i] {
                        size
                    } else {
                        level * (1.0 + 0.5 * ((i * 100 + j) as f64).sin())
                    }
                })
                .collect()
        })
        .collect()
}

#[test]
fn capped_loss_by_hand() {
    let e = [1.0, 2.0, 3.0, 100.0];
    // Median 2.5, cap 5: (1 + 2 + 3 + 5) / 4.
    let c = trial_loss(&e, ValidationLoss::MedianCapped(2.0), None).unwrap();
    assert!((c - 2.75).abs() < 1e-12, "{c}");
    // Cap 2 * 1.5 = 3: (1 + 2 + 3 + 3) / 4.
    let c = trial_loss(&e, ValidationLoss::OneModeCapped(2.0), Some(1.5)).unwrap();
    assert!((c - 2.25).abs() < 1e-12, "{c}");
    assert_eq!(trial_loss(&e, ValidationLoss::Mean, None), Some(26.5));
    assert_eq!(
        trial_loss(&e, ValidationLoss::OneModeCapped(2.0), None),
        None
    );
    assert_eq!(trial_loss(&[], ValidationLoss::Mean, None), None);
    // Parsing and the setting's check.
    assert_eq!("mean".parse::<ValidationLoss>(), Ok(ValidationLoss::Mean));
    assert_eq!(
        "median-capped:20".parse::<ValidationLoss>(),
        Ok(ValidationLoss::MedianCapped(20.0))
    );
    for bad in [
        "median-capped:0",
        "one-mode-capped:x",
        "median",
        "trimmed:2",
    ] {
        assert!(bad.parse::<ValidationLoss>().is_err(), "{bad}");
    }
    let cfg = StructureConfig {
        validation_loss: Some(ValidationLoss::MedianCapped(f64::NAN)),
        ..StructureConfig::default()
    };
    let data = structure_arx_data(2, 0.3, 0.01, 2, 40, 3).unwrap();
    let err = modes_path(&data, &arx(), &cfg).err().unwrap();
    assert!(
        matches!(
            err,
            IdentError::InvalidSetting {
                name: "validation_loss",
                ..
            }
        ),
        "{err}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// One outlying interval moves the capped losses by a bounded amount (the loss stays at
    /// most `factor` times the largest of the other errors, and is the same for any outlier
    /// above the cap), while it moves the mean by exactly `(outlier - e_j) / n`.
    #[test]
    fn one_outlier_moves_the_capped_loss_by_a_bounded_amount(
        e in prop::collection::vec(1e-5f64..1e-2, 5..60),
        j in 0usize..60,
        f in 1.0f64..50.0,
    ) {
        let j = j % e.len();
        let n = e.len() as f64;
        let max = e.iter().copied().fold(0.0, f64::max);
        let one_mode = 1e-2;
        let with = |x: f64| {
            let mut v = e.clone();
            v[j] = x;
            v
        };
        for loss in [ValidationLoss::MedianCapped(f), ValidationLoss::OneModeCapped(f)] {
            let a = trial_loss(&with(1e3), loss, Some(one_mode)).unwrap();
            let b = trial_loss(&with(1e9), loss, Some(one_mode)).unwrap();
            prop_assert!((a - b).abs() <= 1e-12 * a.max(1e-300), "{loss}: {a} vs {b}");
            let bound = match loss {
                ValidationLoss::MedianCapped(f) => f * max,
                _ => f * one_mode,
            };
            prop_assert!(a <= bound * (1.0 + 1e-12), "{loss}: {a} above {bound}");
        }
        let m0 = trial_loss(&e, ValidationLoss::Mean, None).unwrap();
        let m1 = trial_loss(&with(1e9), ValidationLoss::Mean, None).unwrap();
        prop_assert!(((m1 - m0) - (1e9 - e[j]) / n).abs() <= 1e-6 * m1);
    }
}

/// A hand-made path (5 trials, 100 intervals each, noise level 1e-4) with the true s = 3:
/// s = 1 predicts nothing well; s = 2 misses a region of 5 intervals per trial (error 0.5
/// each); at s = 3 the fold partitions put one interval next to a boundary in the wrong
/// region on two trials, far from its submodel (error 20); s = 4 misplaces the same intervals
/// but into a nearer submodel (error 2) and fits the noise 5 % worse. The mean follows the
/// size of the two misplaced errors and picks 4; capped at 20 times the trial's median (or
/// at the one-mode error) each misplaced interval costs the cap, and s = 3 is chosen; the
/// missing region of s = 2 still costs 5 caps per trial, so 2 is not.
#[test]
fn capped_loss_picks_the_true_s_where_the_mean_picks_too_many() {
    let points = vec![
        point(1, trials(0.3, [0; 5], 0.0)),
        point(2, trials(1e-4, [5; 5], 0.5)),
        point(3, trials(1e-4, [0, 1, 1, 0, 0], 20.0)),
        point(4, trials(1.05e-4, [0, 1, 1, 0, 0], 2.0)),
    ];
    assert_eq!(
        choose_modes(&points, ValidationLoss::Mean, 1.0, Tolerance::BestSe),
        Some(4)
    );
    assert_eq!(
        choose_modes(
            &points,
            ValidationLoss::MedianCapped(20.0),
            1.0,
            Tolerance::BestSe
        ),
        Some(3)
    );
    assert_eq!(
        choose_modes(
            &points,
            ValidationLoss::OneModeCapped(1.0),
            1.0,
            Tolerance::BestSe
        ),
        Some(3)
    );
}

#[test]
fn capped_loss_on_the_three_mode_fixture() {
    let data = fixture("pwarx", "pwarx_1d.csv", &["y"]);
    // The PWARX default (no loss set) is the median cap, recorded in the path.
    let cfg = structure(4);
    assert_eq!(cfg.validation_loss, None);
    let out = modes_path(&data, &arx(), &cfg).unwrap();
    let loss = ValidationLoss::MedianCapped(PWARX_CAP_FACTOR);
    assert_eq!(out.path.config.validation_loss, Some(loss));
    // Likewise the tolerance of the rule: the difference's standard error.
    assert_eq!(cfg.tolerance, None);
    assert_eq!(out.path.config.tolerance, Some(Tolerance::DifferenceSe));
    check_path(&out.path, 3);
    assert_eq!(out.path.chosen, 3, "{:#?}", out.path.points);
    // The path's choice is the rule's on its own points' losses.
    assert_eq!(
        choose_modes(&out.path.points, loss, 1.0, Tolerance::DifferenceSe),
        Some(3)
    );
    for p in out
        .path
        .points
        .iter()
        .filter(|p| p.validation_error.is_some())
    {
        // Each trial's loss is at most its mean error (a cap only lowers errors).
        for (c, m) in p.trial_errors.iter().zip(&p.trial_mean_errors) {
            assert!(c.unwrap() <= m.unwrap() * (1.0 + 1e-12));
        }
    }
}

/// One interval per trial: the trial's error is that interval's, under any loss.
fn trial_point(s: usize, errors: [f64; 5]) -> ModesPoint {
    point(s, errors.iter().map(|&e| vec![e]).collect())
}

/// A hand-made path (5 trials) with the true s = 3, as on set 3111 of `bench-structure`:
/// s = 2 misses a region on every trial; at s = 3 one held-out trial (the last) carries
/// boundary samples the fold's partition misplaced, at s = 4 that trial is predicted well and
/// the others as at s = 3, with their own spread. By hand (errors in units of 1e-4): s = 3 mean
/// 1.11, sd 0.2559, se 0.1145; s = 4 (the least) mean 0.99, sd 0.1517, se 0.0678. The best's
/// standard error alone gives the limit 0.99 + 0.0678 = 1.0578 < 1.11: `BestSe` chooses 4.
/// The difference's, `hypot(0.1145, 0.0678) = 0.1331`, gives 1.1231 >= 1.11: `DifferenceSe`
/// chooses 3. The missing region of s = 2 (about 60) is outside both limits.
#[test]
fn the_difference_tolerance_keeps_a_smaller_s_carried_by_one_trial() {
    let points = vec![
        trial_point(1, [0.30, 0.31, 0.29, 0.30, 0.32]),
        trial_point(2, [60e-4, 62e-4, 58e-4, 61e-4, 59e-4]),
        trial_point(3, [1.0e-4, 1.1e-4, 0.9e-4, 1.0e-4, 1.55e-4]),
        trial_point(4, [1.0e-4, 1.2e-4, 0.8e-4, 1.05e-4, 0.9e-4]),
    ];
    for loss in [ValidationLoss::Mean, ValidationLoss::MedianCapped(20.0)] {
        assert_eq!(choose_modes(&points, loss, 1.0, Tolerance::BestSe), Some(4));
        assert_eq!(
            choose_modes(&points, loss, 1.0, Tolerance::DifferenceSe),
            Some(3)
        );
    }
    // With no standard error to add (se_factor 0) both are the least error.
    for t in [Tolerance::BestSe, Tolerance::DifferenceSe] {
        assert_eq!(choose_modes(&points, ValidationLoss::Mean, 0.0, t), Some(4));
    }
    assert_eq!("difference-se".parse(), Ok(Tolerance::DifferenceSe));
    assert_eq!("best-se".parse(), Ok(Tolerance::BestSe));
    assert!("one-se".parse::<Tolerance>().is_err());
    assert_eq!(Tolerance::DifferenceSe.to_string(), "difference-se");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// On any path, the difference's standard error (never below the best's) chooses at most
    /// the `s` of the best's alone, and both at most the `s` of the least error (computed here
    /// by brute force).
    #[test]
    fn the_difference_tolerance_never_chooses_more_modes(
        errs in prop::collection::vec(prop::array::uniform5(1e-5f64..1e-2), 2..7),
    ) {
        let points: Vec<ModesPoint> =
            errs.iter().enumerate().map(|(i, e)| trial_point(i + 1, *e)).collect();
        let mean = |e: &[f64; 5]| e.iter().sum::<f64>() / 5.0;
        let least = errs
            .iter()
            .enumerate()
            .min_by(|a, b| mean(a.1).total_cmp(&mean(b.1)))
            .map(|(i, _)| i + 1)
            .unwrap();
        let old = choose_modes(&points, ValidationLoss::Mean, 1.0, Tolerance::BestSe).unwrap();
        let new =
            choose_modes(&points, ValidationLoss::Mean, 1.0, Tolerance::DifferenceSe).unwrap();
        prop_assert!(new <= old && old <= least, "{new} {old} {least}");
    }
}
