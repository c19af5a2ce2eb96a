//! The PWARX pipeline on generated 3-mode sets (`pwa_ident::synth::arx_data`) scored on their
//! clean test split: the PARC-style partition refinement, and a partition that outliers in the
//! training outputs do not tilt.

use pwa_core::{PwaModel, PwarxModel, RegressorSpec};
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::score::misclassification;
use pwa_ident::synth::{ArxDataSet, ArxRegions, ArxSpec, arx_data};

fn config() -> ArxConfig {
    ArxConfig::new(RegressorSpec::new(1, 0, 1), 3)
}

fn learn(set: &ArxDataSet, config: &ArxConfig) -> (PwarxModel, pwa_ident::arx::ArxReport) {
    let (model, report) = identify(&set.train, config).unwrap();
    let PwaModel::Arx(model) = model else {
        panic!("a PWARX model")
    };
    (model, report)
}

/// Misclassification of the learned partition on the (clean) test regressors.
fn test_misclassification(set: &ArxDataSet, model: &PwarxModel) -> f64 {
    let c = model.classify(&set.test).unwrap();
    let truth: Vec<usize> = c
        .origin
        .iter()
        .map(|&(tr, t)| set.test.trials()[tr].modes().unwrap()[t])
        .collect();
    let est: Vec<Option<usize>> = c.modes.iter().map(|&m| Some(m)).collect();
    misclassification(&est, &truth)
}

/// Sectors of the regressor plane at 20 dB: the refinement brings the test misclassification
/// from several percent to about one.
#[test]
fn partition_refinement_reduces_test_misclassification() {
    let set = arx_data(&ArxSpec::default(), 1).unwrap();
    let plain = ArxConfig {
        partition_refinement: false,
        ..config()
    };
    let (m0, r0) = learn(&set, &plain);
    let (m1, r1) = learn(&set, &config());
    assert_eq!(r0.refinement_iterations, 0);
    assert!(r1.refinement_iterations >= 1);
    let (e0, e1) = (
        test_misclassification(&set, &m0),
        test_misclassification(&set, &m1),
    );
    assert!(e1 <= 0.015 && e1 < 0.5 * e0, "refined {e1}, plain {e0}");
}

/// 5 % gross outliers in the training outputs, outlier cost (6 sigma)^2: the rows whose
/// regressor holds an outlier are reported and left out, and the test misclassification is
/// within 1 point of the same system trained without outliers.
#[test]
fn outliers_do_not_tilt_the_partition() {
    let spec = ArxSpec {
        regions: ArxRegions::Thresholds,
        noise: 1.0 / 1000f64.sqrt(),
        outlier_fraction: 0.05,
        ..ArxSpec::default()
    };
    let set = arx_data(&spec, 2).unwrap();
    let mut cfg = config();
    cfg.select.outlier_cost = Some((6.0 * set.noise_std).powi(2));
    let (model, report) = learn(&set, &cfg);
    // Every reported contaminated row follows a row the outlier cost took.
    let outlying: Vec<(usize, usize)> = report.outliers.iter().map(|&i| report.origin[i]).collect();
    assert!(!report.contaminated.is_empty());
    for &i in &report.contaminated {
        let (tr, t) = report.origin[i];
        assert!(outlying.contains(&(tr, t - 1)), "row {i} at {:?}", (tr, t));
    }
    let clean = arx_data(
        &ArxSpec {
            outlier_fraction: 0.0,
            ..spec
        },
        2,
    )
    .unwrap();
    let (clean_model, _) = learn(&clean, &config());
    let (e, e_clean) = (
        test_misclassification(&set, &model),
        test_misclassification(&clean, &clean_model),
    );
    assert!(
        e <= e_clean + 0.01,
        "with outliers {e}, clean-trained {e_clean}"
    );
}
