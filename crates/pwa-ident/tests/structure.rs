//! The number of modes from data (`pwa_ident::structure`): the 3-mode PWARX fixture, a seeded
//! 2-mode PWARX set and the 2-mode state-space fixture give their true `s`; the cost path is
//! certified; the held-out errors are per trial, over the intervals without a switch (all of a
//! PWARX set's); one trial falls back to the criterion; bad budgets are named.

use std::path::PathBuf;

use pwa_core::{CsvSpec, Dataset, RegressorSpec, load_csv};
use pwa_ident::IdentError;
use pwa_ident::arx::ArxConfig;
use pwa_ident::candidates::Sampling;
use pwa_ident::ss::SsConfig;
use pwa_ident::structure::{
    ChoiceRule, ModesPath, Pipeline, StructureConfig, modes_path, structure_arx_data,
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
    let out = modes_path(&data, &arx(), &structure(4)).unwrap();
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
