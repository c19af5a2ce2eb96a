//! Regions that share a submodel (`ArxConfig::max_region_splits`): the classic 1-D example
//! `y = u + 2` on both sides of a middle piece `y = -u` (three regions, two distinct
//! submodels), scored on a separate test split against its true regions; and data whose modes
//! are convex, where nothing is split.

use pwa_core::{Dataset, PwaModel, PwarxModel, RegressorSpec};
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::score::{matching, misclassification};
use pwa_ident::synth::shared_submodel_data;

/// `pwa_ident::synth::shared_submodel_data`: `y = u + 2` for `u < -1` and `u > 1`, `y = -u`
/// between; two trials of 150 samples, noise 0.05.
fn three_pieces(seed: u64) -> Dataset {
    shared_submodel_data(2, 150, 0.05, seed).unwrap()
}

/// `r(t) = [u(t)]`: a static piecewise-affine regression with two submodels.
fn config(splits: usize) -> ArxConfig {
    ArxConfig {
        max_region_splits: splits,
        ..ArxConfig::new(RegressorSpec::new(0, 0, 0), 2)
    }
}

fn fit(data: &Dataset, config: &ArxConfig) -> (PwarxModel, pwa_ident::arx::ArxReport) {
    let (model, report) = identify(data, config).unwrap();
    let PwaModel::Arx(model) = model else {
        panic!("a PWARX model")
    };
    (model, report)
}

/// Misclassification of the learned regions on `test` against its true regions (labels
/// matched by the best one-to-one map).
fn test_misclassification(model: &PwarxModel, test: &Dataset) -> f64 {
    let c = model.classify(test).unwrap();
    let truth: Vec<usize> = c
        .origin
        .iter()
        .map(|&(tr, t)| test.trials()[tr].modes().unwrap()[t])
        .collect();
    let est: Vec<Option<usize>> = c.modes.iter().map(|&m| Some(m)).collect();
    let map = matching(&est, &truth);
    let mapped: Vec<Option<usize>> = est.iter().map(|m| m.and_then(|m| map[m])).collect();
    misclassification(&mapped, &truth)
}

#[test]
fn a_submodel_on_two_regions_gets_two_convex_regions() {
    for seed in [0u64, 1, 2] {
        let (train, test) = (three_pieces(2 * seed), three_pieces(2 * seed + 1));
        let (model, report) = fit(&train, &config(2));
        assert_eq!(
            model.submodels.len(),
            3,
            "seed {seed}: {:?}",
            report.region_parent
        );
        // Two of the three regions come from one selected submodel, and the pieces' refits
        // agree with the truth y = u + 2 (and with each other).
        let mut parents = report.region_parent.clone();
        parents.sort_unstable();
        parents.dedup();
        assert_eq!(parents.len(), 2, "seed {seed}: {:?}", report.region_parent);
        let e = test_misclassification(&model, &test);
        assert!(e <= 0.03, "seed {seed}: test misclassification {e}");
        for (k, sub) in model.submodels.iter().enumerate() {
            let th = sub.theta();
            let (a, b) = (th[[0, 0]], th[[1, 0]]);
            let close = |sa: f64, sb: f64| (a - sa).abs() < 0.05 && (b - sb).abs() < 0.1;
            assert!(
                close(1.0, 2.0) || close(-1.0, 0.0),
                "seed {seed} mode {k}: {th}"
            );
        }
        // Without splitting, one convex region per submodel cannot hold both outer pieces.
        let (plain, r0) = fit(&train, &config(0));
        assert_eq!(plain.submodels.len(), 2);
        assert_eq!(r0.region_parent, vec![0, 1]);
        let e0 = test_misclassification(&plain, &test);
        assert!(
            e0 >= 0.2,
            "seed {seed}: unsplit test misclassification {e0}"
        );
    }
}

#[test]
fn convex_modes_are_not_split() {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/pwarx/pwarx_1d.csv");
    let spec = pwa_core::CsvSpec {
        trial: Some("trial".into()),
        ..pwa_core::CsvSpec::new(&["u"], &["y"], 1.0)
    };
    let data = pwa_core::load_csv(&path, &spec).unwrap();
    let config = ArxConfig::new(RegressorSpec::new(1, 0, 1), 3);
    let (with, r1) = fit(
        &data,
        &ArxConfig {
            max_region_splits: 2,
            ..config.clone()
        },
    );
    let (without, _) = fit(&data, &config);
    assert_eq!(r1.region_parent, vec![0, 1, 2]);
    assert_eq!(with, without);
}
