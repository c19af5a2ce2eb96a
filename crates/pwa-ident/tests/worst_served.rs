//! Candidates fitted on the observations the selection serves worst
//! (`pwa_ident::candidates::WorstServed`, `ArxConfig::worst_served`, off by default): a region
//! too thin for any neighbourhood of the regular candidates to lie inside it.

use pwa_core::{Dataset, RegressorSpec};
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::candidates::{CandidateConfig, WorstServedConfig, fit_candidates};
use pwa_ident::structure::structure_arx_data;

/// Least squares of `y = theta^T [r; 1]` on the rows of true mode `mode` (normal equations,
/// `m = 2`): the independent truth. Returns theta and its residual sum of squares.
fn oracle(data: &Dataset, spec: &RegressorSpec, mode: usize) -> ([f64; 3], f64) {
    let reg = data.regressors(spec).unwrap();
    let rows: Vec<usize> = (0..reg.origin.len())
        .filter(|&i| {
            let (k, t) = reg.origin[i];
            data.trials()[k].modes().unwrap()[t] == mode
        })
        .collect();
    let x = |i: usize, j: usize| if j < 2 { reg.matrix[[i, j]] } else { 1.0 };
    let mut a = [[0.0f64; 4]; 3];
    for &i in &rows {
        for p in 0..3 {
            for q in 0..3 {
                a[p][q] += x(i, p) * x(i, q);
            }
            a[p][3] += x(i, p) * reg.targets[[i, 0]];
        }
    }
    for c in 0..3 {
        let piv = a[c][c];
        for q in c..4 {
            a[c][q] /= piv;
        }
        for r in 0..3 {
            if r != c {
                let f = a[r][c];
                for q in c..4 {
                    a[r][q] -= f * a[c][q];
                }
            }
        }
    }
    let th = [a[0][3], a[1][3], a[2][3]];
    let sse = rows
        .iter()
        .map(|&i| {
            let e = (0..3).map(|j| th[j] * x(i, j)).sum::<f64>() - reg.targets[[i, 0]];
            e * e
        })
        .sum();
    (th, sse)
}

/// Two modes, the first a slab of width 0.1 in `u(t-1)` at the edge of the input range (about
/// 18 of 595 observations), 1 % noise (benchmark set 2000 of `cargo xtask bench-structure`).
/// No regular candidate (6 nearest neighbours) is within 0.3 of the slab's submodel, so the
/// certified cost at s = 2 is hundreds of times the true labels' residuals; with the generated
/// candidates it is within a factor 1.5 of them.
#[test]
fn a_thin_region_gets_its_submodel_from_the_worst_served_observations() {
    let data = structure_arx_data(2, 0.05, 0.01, 5, 120, 2000).unwrap();
    let spec = RegressorSpec::new(1, 0, 1);
    let (thin, sse0) = oracle(&data, &spec, 0);
    let (_, sse1) = oracle(&data, &spec, 1);
    let truth = sse0 + sse1;

    let reg = data.regressors(&spec).unwrap();
    let cands = fit_candidates(
        reg.matrix.view(),
        reg.targets.view(),
        &CandidateConfig::default(),
    )
    .unwrap();
    let nearest = (0..cands.len())
        .map(|k| {
            (0..3)
                .map(|i| (cands.thetas[[k, i, 0]] - thin[i]).abs())
                .fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        nearest > 0.3,
        "a regular candidate within {nearest} of the slab's submodel"
    );

    let off = ArxConfig::new(spec, 2);
    assert_eq!(off.worst_served.rounds, 0, "off by default");
    let on = ArxConfig {
        worst_served: WorstServedConfig {
            rounds: 5,
            ..WorstServedConfig::default()
        },
        ..ArxConfig::new(spec, 2)
    };
    let (_, plain) = identify(&data, &off).unwrap();
    assert_eq!(plain.n_candidates, cands.len());
    assert!(
        plain.selection.integer_cost > 100.0 * truth,
        "without the generator: cost {} against the true labels' {truth}",
        plain.selection.integer_cost
    );

    let (_, report) = identify(&data, &on).unwrap();
    assert!(report.n_candidates > cands.len());
    let cost = report.selection.integer_cost;
    assert!(
        cost <= 1.5 * truth,
        "with the generator: cost {cost} against the true labels' {truth}"
    );
    // The certificate covers every candidate present, the generated included.
    assert!(report.selection.lower_bound <= cost * (1.0 + 1e-9));
    // The slab's observations are served by one selected candidate, and its mode's final
    // submodel is the slab's.
    let slab: Vec<usize> = (0..report.origin.len())
        .filter(|&i| {
            let (k, t) = report.origin[i];
            data.trials()[k].modes().unwrap()[t] == 0
        })
        .collect();
    let mode = report.assignment[slab[0]];
    assert!(slab.iter().all(|&i| report.assignment[i] == mode));
    let served: f64 = slab.iter().map(|&i| report.assignment_loss[i]).sum();
    assert!(
        served <= 2.0 * sse0 + 1e-12,
        "slab served at {served}, truth {sse0}"
    );
}

#[test]
fn worst_served_settings_are_checked() {
    let bad = |w: WorstServedConfig| {
        ArxConfig {
            worst_served: w,
            ..ArxConfig::default()
        }
        .validate()
        .unwrap_err()
        .to_string()
    };
    let e = bad(WorstServedConfig {
        factor: 0.5,
        ..WorstServedConfig::default()
    });
    assert!(e.contains("worst_served.factor"), "{e}");
    let e = bad(WorstServedConfig {
        factor: f64::NAN,
        ..WorstServedConfig::default()
    });
    assert!(e.contains("worst_served.factor"), "{e}");
    let e = bad(WorstServedConfig {
        per_round: 0,
        ..WorstServedConfig::default()
    });
    assert!(e.contains("worst_served.per_round"), "{e}");
}
