//! The model order from data (`pwa_ident::order::order_path`): the regressor orders of the
//! 3-mode PWARX fixture, the state order of the 2-mode state-space fixture, the one-trial
//! fallback and bad input.

use std::path::PathBuf;

use pwa_core::{CsvSpec, Dataset, RegressorSpec, load_csv};
use pwa_ident::IdentError;
use pwa_ident::arx::ArxConfig;
use pwa_ident::order::{Order, order_path};
use pwa_ident::ss::SsConfig;
use pwa_ident::structure::{ChoiceRule, Pipeline, StructureConfig, structure_arx_data};

fn fixture(dir: &str, name: &str, outputs: &[&str]) -> Dataset {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(dir)
        .join(name);
    let spec = CsvSpec {
        trial: Some("trial".into()),
        ..CsvSpec::new(&["u"], outputs, 1.0)
    };
    load_csv(&path, &spec).unwrap()
}

fn arx(modes: usize) -> Pipeline {
    Pipeline::Arx(ArxConfig::new(RegressorSpec::new(1, 0, 1), modes))
}

/// The fixture is `y(t) = a_i y(t-1) + b_i u(t-1) + c_i` (na = 1, nb = 0, nk = 1).
#[test]
fn pwarx_fixture_gives_its_regressor_orders() {
    let data = fixture("pwarx", "pwarx_1d.csv", &["y"]);
    let orders = [
        Order::Arx { na: 0, nb: 0 },
        Order::Arx { na: 1, nb: 0 },
        Order::Arx { na: 0, nb: 1 },
        Order::Arx { na: 2, nb: 0 },
        Order::Arx { na: 1, nb: 1 },
    ];
    let out = order_path(&data, &arx(3), &orders, &StructureConfig::default()).unwrap();
    let p = &out.path;
    assert_eq!(p.chosen, Order::Arx { na: 1, nb: 0 }, "{:#?}", p.points);
    assert_eq!(p.rule, ChoiceRule::OneStandardError);
    assert_eq!((p.modes, p.folds), (3, 3));
    // Without the past output the held-out error is far worse; more terms do not help much.
    let e = |i: usize| p.points[i].validation_error.unwrap();
    assert!(e(0) > 3.0 * e(1), "{} vs {}", e(0), e(1));
    assert!(e(3) > 0.5 * e(1) && e(4) > 0.5 * e(1));
    assert!(p.singular_values.is_none() && p.gap_order.is_none());
    assert_eq!(out.model.n_modes(), 3);
}

/// Two modes of order 2 measured in full: both the validation and the singular-value gap
/// give n = 2.
#[test]
fn state_space_fixture_gives_order_two() {
    let data = fixture("ss", "two_mode.csv", &["y1", "y2"]);
    let pipeline = Pipeline::Ss(SsConfig {
        order: 1,
        modes: 2,
        segment: 15,
        stride: 3,
        ..SsConfig::default()
    });
    let orders = [Order::State(1), Order::State(2), Order::State(3)];
    let out = order_path(&data, &pipeline, &orders, &StructureConfig::default()).unwrap();
    let p = &out.path;
    assert_eq!(p.chosen, Order::State(2), "{:#?}", p.points);
    assert_eq!(p.gap_order, Some(2), "{:?}", p.singular_values);
    let sv = p.singular_values.as_ref().unwrap();
    assert!((sv[0] - 1.0).abs() < 1e-12 && sv.windows(2).all(|w| w[0] >= w[1]));
    let e = |i: usize| p.points[i].validation_error.unwrap();
    assert!(e(0) > 2.0 * e(1), "{} vs {}", e(0), e(1));
    let pwa_core::PwaModel::StateSpace(m) = &out.model else {
        panic!("a state-space model")
    };
    assert_eq!(m.n_states(), 2);
}

#[test]
fn one_trial_falls_back_to_the_criterion() {
    let data = structure_arx_data(2, 0.3, 0.01, 1, 150, 3).unwrap();
    let orders = [Order::Arx { na: 0, nb: 0 }, Order::Arx { na: 1, nb: 0 }];
    let out = order_path(&data, &arx(2), &orders, &StructureConfig::default()).unwrap();
    assert_eq!(out.path.rule, ChoiceRule::Criterion);
    assert_eq!(out.path.folds, 0);
    assert!(out.path.warnings.iter().any(|w| w.contains("one trial")));
    let best = out
        .path
        .points
        .iter()
        .min_by(|a, b| a.criterion.unwrap().total_cmp(&b.criterion.unwrap()))
        .unwrap();
    assert_eq!(out.path.chosen, best.order);
}

#[test]
fn bad_orders_are_named() {
    let data = structure_arx_data(2, 0.3, 0.01, 2, 40, 3).unwrap();
    let cfg = StructureConfig::default();
    let named = |r: Result<pwa_ident::order::OrderChoice, IdentError>, needle: &str| {
        let err = r.err().expect("an error");
        assert!(
            matches!(err, IdentError::InvalidSetting { name: "orders", .. }),
            "{err}"
        );
        assert!(err.to_string().contains(needle), "{err}");
    };
    named(order_path(&data, &arx(2), &[], &cfg), "at least one order");
    named(
        order_path(&data, &arx(2), &[Order::State(2)], &cfg),
        "n = 2 is not an order of this form",
    );
    let twice = [Order::Arx { na: 1, nb: 0 }, Order::Arx { na: 1, nb: 0 }];
    named(order_path(&data, &arx(2), &twice, &cfg), "given twice");
}
