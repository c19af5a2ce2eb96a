//! `Sampling::Priced` (the default): most loss rows never computed, the same certified
//! selection as with every candidate's row.

use proptest::prelude::*;
use pwa_core::RegressorSpec;
use pwa_ident::IdentError;
use pwa_ident::arx::{ArxConfig, ArxReport, identify};
use pwa_ident::candidates::Sampling;
use pwa_ident::score::same_labelling;
use pwa_ident::synth::{ArxRegions, ArxSpec, arx_data};

fn run(data: &pwa_core::Dataset, sampling: Sampling, rho: Option<f64>) -> ArxReport {
    let mut c = ArxConfig::new(RegressorSpec::new(1, 0, 1), 3);
    c.candidates.sampling = sampling;
    c.select.outlier_cost = rho;
    identify(data, &c).expect("identify").1
}

fn priced(initial: usize, per_round: usize) -> Sampling {
    Sampling::Priced {
        threshold: 0,
        initial,
        per_round,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10))]

    /// From a few rows, the priced selection has the cost of the selection over every row, its
    /// bounds are valid for it (and the other way round), and when both are proved optimal it
    /// is the same assignment (up to the numbering of the modes).
    #[test]
    fn priced_selection_is_the_full_one(seed in 0u64..1_000_000, trials in 1usize..3,
                                        samples in 30usize..80, initial in 3usize..20,
                                        per_round in 1usize..8, sectors in any::<bool>(),
                                        outliers in any::<bool>()) {
        let spec = ArxSpec {
            regions: if sectors { ArxRegions::Sectors } else { ArxRegions::Thresholds },
            trials,
            samples,
            outlier_fraction: if outliers { 0.05 } else { 0.0 },
            ..ArxSpec::default()
        };
        let set = arx_data(&spec, seed).unwrap();
        let rho = outliers.then(|| (6.0 * set.noise_std).powi(2));
        let all = run(&set.train, Sampling::All, rho);
        let p = run(&set.train, priced(initial, per_round), rho);
        let (a, b) = (&all.selection, &p.selection);
        prop_assert_eq!(p.n_candidates, all.n_candidates);
        prop_assert!(p.candidates_in_lp <= p.n_candidates);
        let scale = a.integer_cost.abs().max(1e-9);
        // Each bound holds for the other's integer solution: both cover every candidate.
        prop_assert!(b.integer_bound <= a.integer_cost + 1e-9 * scale,
            "priced bound {} above the full cost {}", b.integer_bound, a.integer_cost);
        prop_assert!(a.integer_bound <= b.integer_cost + 1e-9 * scale,
            "full bound {} above the priced cost {}", a.integer_bound, b.integer_cost);
        prop_assert!(b.lower_bound <= a.lp_objective + 1e-9 * scale);
        if a.status == pwa_select::SelectStatus::Optimal
            && b.status == pwa_select::SelectStatus::Optimal
        {
            prop_assert!((a.integer_cost - b.integer_cost).abs() <= 3e-6 * scale,
                "costs {} and {}", a.integer_cost, b.integer_cost);
            prop_assert!(same_labelling(&p.assignment, &all.assignment));
        }
    }
}

/// An instance where the initial rows alone give a worse selection: the omitted candidates must
/// enter for the priced run to reach the full selection (skipping the pricing, or certifying
/// without it, fails here).
#[test]
fn omitted_candidates_enter() {
    let spec = ArxSpec {
        trials: 3,
        samples: 120,
        ..ArxSpec::default()
    };
    let set = arx_data(&spec, 4).unwrap();
    let all = run(&set.train, Sampling::All, None);
    let n = all.n_candidates;
    let initial = 6;
    // The initial rows of the priced run are those of every `step`-th candidate.
    let step = n.div_ceil(initial);
    let first = run(&set.train, Sampling::Every { step }, None);
    let p = run(&set.train, priced(initial, 2), None);
    let (a, f, b) = (&all.selection, &first.selection, &p.selection);
    assert_eq!(a.status, pwa_select::SelectStatus::Optimal);
    assert!(
        f.integer_cost > a.integer_cost * 1.05,
        "the instance must need other candidates: {} vs {}",
        f.integer_cost,
        a.integer_cost
    );
    assert!(p.pricing_rounds >= 1 && p.candidates_in_lp > first.n_candidates);
    assert!(p.candidates_in_lp < n, "most rows should stay out");
    assert!((b.integer_cost - a.integer_cost).abs() <= 3e-6 * a.integer_cost);
    assert!(b.integer_bound <= a.integer_cost * (1.0 + 1e-9));
    assert!(same_labelling(&p.assignment, &all.assignment));
}

/// Below the threshold the default computes every row: the run is the full one.
#[test]
fn default_is_all_on_small_data() {
    let set = arx_data(&ArxSpec::default(), 1).unwrap();
    let all = run(&set.train, Sampling::All, None);
    let d = run(&set.train, Sampling::PRICED_DEFAULT, None);
    assert_eq!(d.candidates_in_lp, d.n_candidates);
    assert_eq!(d.pricing_rounds, 0);
    assert_eq!(d.selection.selected, all.selection.selected);
    assert_eq!(d.assignment, all.assignment);
    assert_eq!(d.modes, all.modes);
}

#[test]
fn priced_settings_are_checked() {
    let set = arx_data(&ArxSpec::default(), 2).unwrap();
    for (s, name) in [
        (priced(0, 1), "sampling.initial"),
        (priced(4, 0), "sampling.per_round"),
    ] {
        let mut c = ArxConfig::new(RegressorSpec::new(1, 0, 1), 3);
        c.candidates.sampling = s;
        match identify(&set.train, &c) {
            Err(IdentError::InvalidSetting { name: n, .. }) => assert_eq!(n, name),
            other => panic!("expected an error naming {name}, got {other:?}"),
        }
    }
}
