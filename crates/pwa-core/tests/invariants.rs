//! Models broken through their public fields: every method returning `Result` gives an error
//! (the shared `validate`) instead of panicking, and a model `validate` accepts never panics.

mod common;

use std::panic::{AssertUnwindSafe, catch_unwind};

use ndarray::{Array1, Array2};
use proptest::prelude::*;
use pwa_core::{
    ArxSubmodel, DataColumns, Dataset, Partition, PartitionDomain, PwaModel, PwaStateSpaceModel,
    PwarxModel, StateSpaceSubmodel, Trial,
};

/// A trial of `t` samples with p inputs and q outputs (bounded values).
fn trial(t: usize, p: usize, q: usize) -> Trial {
    let u = common::random_inputs(7, t, p);
    let y = common::random_inputs(8, t, q).mapv(|v| 0.1 * v);
    Trial::new(u, y, 1.0, None).unwrap()
}

fn columns(p: usize, q: usize) -> DataColumns {
    DataColumns {
        inputs: (0..p).map(|i| format!("u{i}")).collect(),
        outputs: (0..q).map(|i| format!("y{i}")).collect(),
        trial: None,
        time: None,
        dt: 1.0,
    }
}

/// One of the ways to break a PWARX model through its fields (`k` picks it, `v` a size).
fn break_arx(m: &mut PwarxModel, k: usize, v: usize) {
    let rows = m.regressor_dim() + 1;
    match k % 10 {
        0 => m.submodels.clear(),
        1 => {
            m.submodels.pop();
        }
        2 => m.submodels.push(m.submodels[0].clone()),
        3 => {
            m.submodels[0] =
                ArxSubmodel::new(Array2::zeros((rows + 1 + v % 3, m.n_outputs))).unwrap()
        }
        4 => m.n_inputs = [0, m.n_inputs + 1, usize::MAX][v % 3],
        5 => m.n_outputs = [0, m.n_outputs + 1, usize::MAX][v % 3],
        6 => m.spec.na = [m.spec.na + 1, usize::MAX][v % 2],
        7 => m.partition = Partition::single(rows + v % 3),
        8 => m.partition = Partition::single(rows - 1),
        _ => m.data = Some(columns(m.n_inputs + 1, m.n_outputs)),
    }
}

/// One of the ways to break a state-space model through its fields.
fn break_ss(m: &mut PwaStateSpaceModel, k: usize, v: usize) {
    let (n, p, q) = (m.n_states(), m.n_inputs(), m.n_outputs());
    match k % 12 {
        0 => m.submodels.clear(),
        1 => {
            m.submodels.pop();
        }
        2 => m.submodels.push(m.submodels[0].clone()),
        3 => m.submodels[0].a = Array2::zeros((n + 1 + v % 2, n + 1)),
        4 => m.submodels[0].b = Array2::zeros((n, p + 1)),
        5 => m.submodels[0].c = Array2::zeros((q + 1, n)),
        6 => m.submodels[0].g = Array1::zeros(n + 1),
        7 => m.submodels[0].h = Array1::zeros(q + 1),
        8 => m.submodels[0].a[(0, 0)] = [f64::NAN, f64::INFINITY][v % 2],
        9 => {
            m.partition_domain = match m.partition_domain {
                PartitionDomain::StateInput => PartitionDomain::StateOnly,
                PartitionDomain::StateOnly => PartitionDomain::StateInput,
            }
        }
        10 => m.estimate_window = Some(0),
        _ => {
            let s = m.submodels[0].clone();
            let bigger = StateSpaceSubmodel::new(
                Array2::eye(n + 1),
                Array2::zeros((n + 1, p)),
                Array2::zeros((q, n + 1)),
                s.d.clone(),
                Array1::zeros(n + 1),
                s.h.clone(),
            )
            .unwrap();
            let last = m.submodels.len() - 1;
            m.submodels[last] = bigger;
        }
    }
}

/// Every `Result` method of a PWARX model on data of its (original) sizes; whether all
/// returned `Ok`.
fn exercise_arx(m: &PwarxModel, p: usize, q: usize) -> Vec<bool> {
    let data = Dataset::new(vec![trial(12, p, q)]).unwrap();
    let tr = &data.trials()[0];
    let mut ok = vec![
        m.predict_one_step(&data).is_ok(),
        m.classify(&data).is_ok(),
        m.simulate(tr.u(), tr.y()).is_ok(),
        m.simulate_trial(tr).is_ok(),
    ];
    if let Ok(reg) = data.regressors(&m.spec) {
        ok.push(m.predict_regressors(&reg).is_ok());
    }
    let whole = PwaModel::Arx(m.clone());
    ok.push(whole.predict_one_step(&data).is_ok());
    ok.push(whole.classify(&data).is_ok());
    ok
}

fn exercise_ss(m: &PwaStateSpaceModel, n: usize, p: usize, q: usize) -> Vec<bool> {
    let data = Dataset::new(vec![trial(12, p, q)]).unwrap();
    let tr = &data.trials()[0];
    let x0 = Array1::zeros(n);
    let mut ok = vec![
        m.simulate(x0.view(), tr.u()).is_ok(),
        m.estimate_states(&data, None).is_ok(),
        m.predict_one_step(&data, None).is_ok(),
        m.simulate_trial(tr, None).is_ok(),
    ];
    let w = pwa_core::min_window(n, q);
    match m.observers(w, &vec![1.0; q]) {
        Ok(obs) => ok.push(m.estimate_state(&obs, tr.u(), tr.y(), 0, 0).is_ok()),
        Err(_) => ok.push(false),
    }
    let whole = PwaModel::StateSpace(m.clone());
    ok.push(whole.predict_one_step(&data).is_ok());
    ok.push(whole.classify(&data).is_ok());
    ok
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// A PWARX model broken through a field: no panic, and every method errs when `validate`
    /// does (the same error: the methods call it first).
    #[test]
    fn broken_pwarx_model_errs_instead_of_panicking(
        seed in any::<u64>(), s in 1usize..4, k in 0usize..10, v in 0usize..6,
    ) {
        let mut m = common::random_pwarx(seed, s, false);
        let (p, q) = (m.n_inputs, m.n_outputs);
        prop_assert!(m.validate().is_ok());
        break_arx(&mut m, k, v);
        let res = catch_unwind(AssertUnwindSafe(|| exercise_arx(&m, p, q)));
        prop_assert!(res.is_ok(), "mutation {} panicked", k % 10);
        if let Err(e) = m.validate() {
            prop_assert!(res.unwrap().iter().all(|ok| !ok), "mutation {}: {e}", k % 10);
        }
    }

    /// The same for state-space models.
    #[test]
    fn broken_state_space_model_errs_instead_of_panicking(
        seed in any::<u64>(), s in 1usize..4, k in 0usize..12, v in 0usize..6,
    ) {
        let mut m = common::random_pwa_ss(seed, s, false);
        let (n, p, q) = (m.n_states(), m.n_inputs(), m.n_outputs());
        prop_assert!(m.validate().is_ok());
        break_ss(&mut m, k, v);
        let res = catch_unwind(AssertUnwindSafe(|| exercise_ss(&m, n, p, q)));
        prop_assert!(res.is_ok(), "mutation {} panicked", k % 12);
        if let Err(e) = m.validate() {
            prop_assert!(res.unwrap().iter().all(|ok| !ok), "mutation {}: {e}", k % 12);
        }
    }
}

/// Each way of breaking a model is caught by `validate` (so the test above checks the error
/// path for every one of them, not only the absence of a panic).
#[test]
fn every_mutation_is_caught_by_validate() {
    for k in 0..10 {
        for v in 0..6 {
            let mut m = common::random_pwarx(3, 2, false);
            break_arx(&mut m, k, v);
            assert!(m.validate().is_err(), "pwarx mutation {k}, {v} not caught");
        }
    }
    for k in 0..12 {
        for v in 0..6 {
            let mut m = common::random_pwa_ss(3, 2, false);
            break_ss(&mut m, k, v);
            assert!(m.validate().is_err(), "ss mutation {k}, {v} not caught");
        }
    }
}
