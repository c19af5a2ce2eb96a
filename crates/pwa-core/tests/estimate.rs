//! State estimation from outputs (`WindowObserver`, `PwaStateSpaceModel::estimate_states`,
//! `predict_one_step`, `simulate_trial`): exact on noise-free data of the model itself, for
//! full-state and partial outputs, against the states and modes of the model's own simulation.

mod common;

use ndarray::{Array2, array};
use proptest::prelude::*;
use pwa_core::{
    Dataset, Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel, Trial,
    WindowObserver,
};

/// Two contracting rotations split by the line x1 = 0 (regions by the state only), measured
/// through `c` with feedthrough 0.2 u and offset 0.5.
fn two_mode(c: Array2<f64>) -> PwaStateSpaceModel {
    let rot = |r: f64, th: f64| array![[r * th.cos(), -r * th.sin()], [r * th.sin(), r * th.cos()]];
    let q = c.nrows();
    let subs = [(rot(0.97, 0.3), 0.2), (rot(0.9, 0.5), -0.3)]
        .into_iter()
        .map(|(a, g)| {
            StateSpaceSubmodel::new(
                a,
                array![[0.5], [0.2]],
                c.clone(),
                Array2::from_elem((q, 1), 0.2),
                array![g, 0.1],
                ndarray::Array1::from_elem(q, 0.5),
            )
            .unwrap()
        })
        .collect();
    let part = Partition::new(array![[1.0, 0.0], [-1.0, 0.0]], array![0.0, 0.0]).unwrap();
    PwaStateSpaceModel::new(subs, part, PartitionDomain::StateOnly).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Noise-free data of the model: wherever the estimate window lies in one mode, the
    /// estimated state and mode are the simulated ones (to rounding), and so is every one-step
    /// prediction whose window and step stay in one mode.
    #[test]
    fn estimates_are_exact_on_noise_free_data(seed in 0u64..1000, one_output in any::<bool>(),
                                              x0 in -2.0f64..2.0, x1 in -2.0f64..2.0) {
        let c = if one_output { array![[1.0, 0.4]] } else { array![[1.0, 0.3], [-0.2, 1.0]] };
        let model = two_mode(c);
        let w = if one_output { 2 } else { 1 };
        let t_len = 40;
        let u = common::random_inputs(seed, t_len, 1);
        let sim = model.simulate(array![x0, x1].view(), u.view()).unwrap();
        let data = Dataset::new(vec![Trial::new(u, sim.outputs.clone(), 1.0, None).unwrap()]).unwrap();
        let est = model.estimate_states(&data, Some(w)).unwrap();
        prop_assert_eq!(est.origin.len(), t_len);
        let scale = 1.0 + sim.states.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for t in 0..t_len {
            let start = t.min(t_len - w);
            if (start..start + w).all(|k| sim.modes[k] == sim.modes[start]) {
                prop_assert_eq!(est.modes[t], sim.modes[t], "t {}", t);
                for k in 0..2 {
                    prop_assert!((est.states[(t, k)] - sim.states[(t, k)]).abs() <= 1e-9 * scale);
                }
            }
        }
        let pred = model.predict_one_step(&data, Some(w)).unwrap();
        prop_assert_eq!(pred.origin.len(), t_len - w);
        for (r, &(_, t)) in pred.origin.iter().enumerate() {
            // y(t) predicted from the window t-w .. t-1 and one step.
            if (t - w..=t).all(|k| sim.modes[k] == sim.modes[t - w]) {
                for j in 0..sim.outputs.ncols() {
                    prop_assert!((pred.outputs[(r, j)] - sim.outputs[(t, j)]).abs() <= 1e-9 * scale);
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// One output, a window longer than n / q (w = 4, three residual degrees of freedom): the
    /// classification uses, of the windows that hold t, one that lies in one mode, so on
    /// noise-free data the state and mode are exact at every sample that some window in one
    /// mode holds, not only where the window starting at t lies in one mode.
    #[test]
    fn classification_picks_a_window_in_one_mode(seed in 0u64..1000, x0 in -2.0f64..2.0,
                                                 x1 in -2.0f64..2.0) {
        let model = two_mode(array![[1.0, 0.4]]);
        let (w, t_len) = (4, 40);
        let u = common::random_inputs(seed, t_len, 1);
        let sim = model.simulate(array![x0, x1].view(), u.view()).unwrap();
        let data = Dataset::new(vec![Trial::new(u, sim.outputs.clone(), 1.0, None).unwrap()]).unwrap();
        let est = model.estimate_states(&data, Some(w)).unwrap();
        let scale = 1.0 + sim.states.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut beyond_first = 0;
        for t in 0..t_len {
            let clean = |s: usize| (s..s + w).all(|k| sim.modes[k] == sim.modes[s]);
            if (t.saturating_sub(w - 1)..=t.min(t_len - w)).any(clean) {
                beyond_first += usize::from(!clean(t.min(t_len - w)));
                prop_assert_eq!(est.modes[t], sim.modes[t], "t {}", t);
                for k in 0..2 {
                    prop_assert!((est.states[(t, k)] - sim.states[(t, k)]).abs() <= 1e-9 * scale,
                                 "t {}: {} vs {}", t, est.states[(t, k)], sim.states[(t, k)]);
                }
            }
        }
        // Not vacuous: samples whose own window straddles a switch were checked (the system
        // switches every few samples).
        prop_assume!(beyond_first > 0);
    }
}

/// With one output the window must be at least ceil(n / q) = 2; the free run of a trial starts
/// from its estimated initial state and reproduces the simulation.
#[test]
fn window_checks_and_free_run() {
    let model = two_mode(array![[1.0, 0.4]]);
    let u = common::random_inputs(5, 30, 1);
    let sim = model.simulate(array![0.8, 0.6].view(), u.view()).unwrap();
    assert_eq!(
        sim.modes[0], sim.modes[1],
        "set-up: the first window is in one mode"
    );
    let trial = Trial::new(u, sim.outputs.clone(), 1.0, None).unwrap();
    let data = Dataset::new(vec![trial.clone()]).unwrap();
    assert!(model.estimate_states(&data, Some(1)).is_err());
    let run = model.simulate_trial(&trial, None).unwrap();
    for (a, b) in run.outputs.iter().zip(sim.outputs.iter()) {
        assert!((a - b).abs() <= 1e-9);
    }
    // A trial no longer than the window is an error naming the trial.
    let short = Dataset::new(vec![
        Trial::new(array![[0.0], [0.0]], array![[1.0], [1.0]], 1.0, None).unwrap(),
    ])
    .unwrap();
    let e = model.estimate_states(&short, Some(2)).unwrap_err();
    assert!(e.to_string().contains("trials[0]"), "{e}");
    // The observer of a submodel with C = 0 does not observe the state.
    let s = &model.submodels[0];
    let blind = StateSpaceSubmodel::new(
        s.a.clone(),
        s.b.clone(),
        Array2::zeros((1, 2)),
        s.d.clone(),
        s.g.clone(),
        s.h.clone(),
    )
    .unwrap();
    assert!(!WindowObserver::new(&blind, 3, &[1.0]).unwrap().observable());
}
