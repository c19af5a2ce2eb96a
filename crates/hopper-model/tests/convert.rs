//! The discrete-to-continuous conversion against exact discretizations of known systems.

use hopper_model::{
    ConvertOptions, HopperParams, discrete_to_hybrid, discretize_zoh, hybrid_to_discrete,
    true_system,
};
use hybrid_sim::{ExactFlow, Integrator, PiecewiseConstant, PwaHybrid, SimSettings, Start};
use ndarray::{Array1, Array2, array};
use proptest::prelude::*;
use pwa_core::{Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel};

/// The hopper's partition over the state: ground (region 0) iff l - h > 0.
fn hopper_partition(l: f64) -> Partition {
    Partition::new(array![[-1.0, 0.0], [0.0, 0.0]], array![l, 0.0]).unwrap()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs() / (1.0 + y.abs())))
}

fn assert_same_system(got: &PwaHybrid, want: &PwaHybrid, tol: f64) {
    assert_eq!(got.modes().len(), want.modes().len());
    for (i, (g, w)) in got.modes().iter().zip(want.modes()).enumerate() {
        assert!(
            max_diff(g.a(), w.a()) < tol,
            "mode {i} A: {:?} vs {:?}",
            g.a(),
            w.a()
        );
        assert!(
            max_diff(g.b(), w.b()) < tol,
            "mode {i} B: {:?} vs {:?}",
            g.b(),
            w.b()
        );
        assert!(
            max_diff(g.c(), w.c()) < tol,
            "mode {i} c: {:?} vs {:?}",
            g.c(),
            w.c()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn exact_discretization_of_the_hopper_converts_back(
        mass in 0.3f64..3.0,
        f0 in 5.0f64..20.0,
        zeta in 0.0f64..0.3,
        l in -2.0f64..5.0,
        rate in prop::sample::select(vec![100.0f64, 200.0, 500.0]),
    ) {
        let p = HopperParams { mass_kg: mass, natural_frequency_hz: f0, damping_ratio: zeta,
            rest_length_mm: l, force_limit_n: 100.0, ..HopperParams::default() };
        let sys = true_system(&p).unwrap();
        let dt = 1.0 / rate;
        let disc = hybrid_to_discrete(&sys, dt, hopper_partition(l)).unwrap();
        let back = discrete_to_hybrid(&disc, dt, &ConvertOptions::default()).unwrap();
        assert_same_system(&back, &sys, 1e-9);
        // Guards: ground leaves when l - h decreases through 0, aerial when h - l does.
        let g0 = &back.guards(0)[0];
        prop_assert_eq!(g0.target, 1);
        prop_assert!(max_diff(&g0.normal, &[-1.0, 0.0]) < 1e-15 && (g0.offset - l).abs() < 1e-12);
        let g1 = &back.guards(1)[0];
        prop_assert_eq!(g1.target, 0);
        prop_assert!(max_diff(&g1.normal, &[1.0, 0.0]) < 1e-15 && (g1.offset + l).abs() < 1e-12);
        // Shared output basis: identity resets.
        prop_assert_eq!(&g0.reset_matrix, &vec![1.0, 0.0, 0.0, 1.0]);
        prop_assert_eq!(&g1.reset_offset, &vec![0.0, 0.0]);
    }
}

#[test]
fn discretization_matches_simulation() {
    // One held-input step of the exact flow equals A_d x + B_d u + g_d.
    let p = HopperParams::default();
    let sys = true_system(&p).unwrap();
    let dt = 0.005;
    let (ad, bd, gd) = discretize_zoh(&sys.modes()[0], dt).unwrap();
    let x0 = array![-1.5, 40.0];
    let u = 7.0;
    let mut sim = ExactFlow::new(SimSettings::default()).unwrap();
    let inp = PiecewiseConstant::uniform(1, 0.0, dt, vec![u]).unwrap();
    let exec = sim
        .simulate(&sys, &inp, &Start::new(0, 0.0, x0.as_slice().unwrap()), dt)
        .unwrap();
    let want = ad.dot(&x0) + bd.column(0).mapv(|b| b * u) + &gd;
    let (_, got) = exec.final_state().unwrap();
    assert!(
        max_diff(got, want.as_slice().unwrap()) < 1e-12,
        "{got:?} vs {want}"
    );
}

#[test]
fn different_state_bases_give_output_continuous_resets() {
    // Mode 1 of the discretized hopper expressed in the basis z = T x (C_1 = T^-1): the
    // converted mode is T A T^-1, the reset from mode 0 is T (C_1^-1 C_0 = T), from mode 1 T^-1.
    let p = HopperParams::default();
    let sys = true_system(&p).unwrap();
    let dt = 0.005;
    let mut disc = hybrid_to_discrete(&sys, dt, hopper_partition(1.0)).unwrap();
    let t = array![[2.0, 0.1], [0.3, 0.5]];
    let det = t[[0, 0]] * t[[1, 1]] - t[[0, 1]] * t[[1, 0]];
    let tinv = array![
        [t[[1, 1]] / det, -t[[0, 1]] / det],
        [-t[[1, 0]] / det, t[[0, 0]] / det]
    ];
    let s1 = &disc.submodels[1];
    let new1 = StateSpaceSubmodel::new(
        t.dot(&s1.a).dot(&tinv),
        t.dot(&s1.b),
        tinv.clone(),
        Array2::zeros((2, 1)),
        t.dot(&s1.g),
        Array1::zeros(2),
    )
    .unwrap();
    disc = PwaStateSpaceModel::new(
        vec![disc.submodels[0].clone(), new1],
        hopper_partition(1.0),
        PartitionDomain::StateOnly,
    )
    .unwrap();
    let back = discrete_to_hybrid(&disc, dt, &ConvertOptions::default()).unwrap();
    let a1 = sys.modes()[1].a_view().to_owned();
    let want = t.dot(&a1).dot(&tinv);
    assert!(max_diff(back.modes()[1].a(), want.as_slice().unwrap()) < 1e-9);
    let r01 = &back.guards(0)[0].reset_matrix;
    assert!(max_diff(r01, t.as_slice().unwrap()) < 1e-12, "{r01:?}");
    let r10 = &back.guards(1)[0].reset_matrix;
    assert!(max_diff(r10, tinv.as_slice().unwrap()) < 1e-12, "{r10:?}");
}

#[test]
fn state_input_partitions_are_frozen_at_u_ref() {
    // Partition over [h, hdot, u]: ground iff 1 - h + 0.5 u > 0. At u_ref = 2 the face is h = 2.
    let p = HopperParams::default();
    let sys = true_system(&p).unwrap();
    let disc = hybrid_to_discrete(&sys, 0.005, hopper_partition(1.0)).unwrap();
    let part = Partition::new(array![[-1.0, 0.0, 0.5], [0.0, 0.0, 0.0]], array![1.0, 0.0]).unwrap();
    let m =
        PwaStateSpaceModel::new(disc.submodels.clone(), part, PartitionDomain::StateInput).unwrap();
    let back = discrete_to_hybrid(&m, 0.005, &ConvertOptions { u_ref: vec![2.0] }).unwrap();
    let g = &back.guards(0)[0];
    assert!((g.offset - 2.0).abs() < 1e-15 && g.normal == vec![-1.0, 0.0]);
    let e = discrete_to_hybrid(
        &m,
        0.005,
        &ConvertOptions {
            u_ref: vec![1.0, 2.0],
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("u_ref"), "{e}");
    assert!(
        discrete_to_hybrid(&m, 0.0, &ConvertOptions::default())
            .unwrap_err()
            .to_string()
            .contains("dt")
    );
}

#[test]
fn no_real_logarithm_is_an_error_not_a_panic() {
    // A_d with a negative real eigenvalue has no real principal logarithm.
    let sub = StateSpaceSubmodel::new(
        array![[-0.5, 0.0], [0.0, 0.9]],
        Array2::zeros((2, 1)),
        Array2::eye(2),
        Array2::zeros((2, 1)),
        Array1::zeros(2),
        Array1::zeros(2),
    )
    .unwrap();
    let m = PwaStateSpaceModel::new(vec![sub], Partition::single(2), PartitionDomain::StateOnly)
        .unwrap();
    assert!(discrete_to_hybrid(&m, 0.01, &ConvertOptions::default()).is_err());
}
