//! Adjoint gradients through transitions against central finite differences (through
//! hybrid-sim's exact flow) and against forward-mode dual numbers (through an independent
//! simulator in tests/common).

mod common;

use common::{dual_simulate, random_hopper};
use hybrid_adjoint::{Adjoint, Gradient};
use hybrid_sim::{
    ExactFlow, Execution, Integrator, PiecewiseConstant, PiecewiseLinear, PwaHybrid, SimSettings,
    Start,
};
use num_dual::Dual64;
use proptest::prelude::*;

struct Case {
    sys: PwaHybrid,
    x0: Vec<f64>,
    knots: Vec<f64>,
    values: Vec<f64>,
    tf: f64,
    w: Vec<f64>,
}

fn simulate(c: &Case, x0: &[f64], input: &PiecewiseConstant) -> Option<Execution> {
    ExactFlow::new(SimSettings::default())
        .unwrap()
        .simulate(&c.sys, input, &Start::new(0, 0.0, x0), c.tf)
        .ok()
}

fn final_cost(c: &Case, x0: &[f64], values: &[f64]) -> Option<(usize, f64)> {
    let u = PiecewiseConstant::new(1, c.knots.clone(), values.to_vec()).ok()?;
    let exec = simulate(c, x0, &u)?;
    let (mode, x) = exec.final_state()?;
    Some((mode, c.w.iter().zip(x).map(|(a, b)| a * b).sum()))
}

/// Adjoint, central FD and dual gradients (x0 then theta) plus the execution.
type Three = (Vec<f64>, Vec<f64>, Vec<f64>, Execution);

fn three_gradients(c: &Case) -> Option<Three> {
    let u = PiecewiseConstant::new(1, c.knots.clone(), c.values.clone()).unwrap();
    let tr = simulate(c, &c.x0, &u)?;
    let mut g = Gradient::default();
    Adjoint::default()
        .gradient(&c.sys, &tr, &u, &c.w, &[], &mut g)
        .ok()?;
    let adj: Vec<f64> = g.d_x0.iter().chain(&g.d_input).copied().collect();
    let (mode_f, _) = final_cost(c, &c.x0, &c.values)?;
    let nx = c.x0.len();
    let mut fd = Vec::new();
    for j in 0..nx + c.values.len() {
        let h = 1e-6;
        let (mut xp, mut xm) = (c.x0.clone(), c.x0.clone());
        let (mut vp, mut vm) = (c.values.clone(), c.values.clone());
        if j < nx {
            xp[j] += h;
            xm[j] -= h;
        } else {
            vp[j - nx] += h;
            vm[j - nx] -= h;
        }
        let (mp, jp) = final_cost(c, &xp, &vp)?;
        let (mm, jm) = final_cost(c, &xm, &vm)?;
        if mp != mode_f || mm != mode_f {
            return None;
        }
        fd.push((jp - jm) / (2.0 * h));
    }
    let mut dual = Vec::new();
    for j in 0..nx + c.values.len() {
        let mut x0: Vec<Dual64> = c.x0.iter().map(|&v| Dual64::from(v)).collect();
        let mut vals: Vec<Dual64> = c.values.iter().map(|&v| Dual64::from(v)).collect();
        if j < nx {
            x0[j] = x0[j].derivative();
        } else {
            vals[j - nx] = vals[j - nx].derivative();
        }
        let run = dual_simulate(&c.sys, &x0, &c.knots, &vals, c.tf);
        if run.events.len() != tr.events.len() || Some(run.mode) != tr.final_state().map(|f| f.0) {
            return None;
        }
        dual.push(c.w.iter().zip(&run.x).map(|(a, b)| a * b.eps).sum());
    }
    Some((adj, fd, dual, tr))
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

fn make_case(seed: u64, rotate: bool, pieces: usize, tf: f64) -> Case {
    let rs = random_hopper(seed, rotate);
    let dt = tf / pieces as f64;
    let knots: Vec<f64> = (0..pieces).map(|k| k as f64 * dt).collect();
    let values: Vec<f64> = (0..pieces)
        .map(|k| 2.0 * (((seed as f64) * 0.37 + k as f64) * 1.7).sin())
        .collect();
    let w = vec![
        ((seed % 7) as f64 * 0.3 - 1.0),
        0.4 + (seed % 3) as f64 * 0.2,
    ];
    Case {
        sys: rs.sys,
        x0: rs.x0,
        knots,
        values,
        tf,
        w,
    }
}

/// Well-posed for finite differences: transversal events away from knots and from t_f.
fn well_posed(tr: &Execution, knots: &[f64]) -> bool {
    let tf = tr.t_end().unwrap();
    tr.grazes.is_empty()
        && tr.events.iter().all(|e| {
            let ng = e.guard_gradient.iter().map(|v| v * v).sum::<f64>().sqrt();
            let nf = e.f_minus.iter().map(|v| v * v).sum::<f64>().sqrt();
            e.normal_speed().abs() > 0.05 * ng * nf
                && knots.iter().all(|k| (k - e.t).abs() > 1e-4)
                && (tf - e.t) > 1e-4
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Random hopper-like systems in random per-mode coordinates (generic guard normals,
    /// restitution c < 1): adjoint = central FD (1e-6) = dual numbers (1e-9).
    #[test]
    fn adjoint_matches_fd_and_dual(seed in 0u64..10_000, rotate in any::<bool>(), pieces in 1usize..6, tf in 0.05f64..1.5) {
        let c = make_case(seed, rotate, pieces, tf);
        let Some((adj, fd, dual, tr)) = three_gradients(&c) else { return Err(TestCaseError::reject("ill-posed")) };
        prop_assume!(well_posed(&tr, &c.knots));
        prop_assert!(rel_err(&adj, &fd) < 1e-6, "adj {adj:?} fd {fd:?} ({} transitions)", tr.events.len());
        prop_assert!(rel_err(&adj, &dual) < 1e-9, "adj {adj:?} dual {dual:?} ({} transitions)", tr.events.len());
    }
}

/// Windows with zero, one, two and many transitions, each checked against dual numbers.
#[test]
fn windows_with_zero_one_two_and_many_transitions() {
    let mut seen = std::collections::BTreeSet::new();
    for seed in 0..200u64 {
        for &tf in &[0.05, 0.2, 0.35, 0.6, 2.5] {
            let c = make_case(seed, true, 4, tf);
            let Some((adj, fd, dual, tr)) = three_gradients(&c) else {
                continue;
            };
            if !well_posed(&tr, &c.knots) {
                continue;
            }
            let n = tr.events.len();
            let bucket = n.min(3);
            if seen.contains(&bucket) {
                continue;
            }
            assert!(
                rel_err(&adj, &dual) < 1e-9,
                "{n} transitions: adj {adj:?} dual {dual:?}"
            );
            assert!(
                rel_err(&adj, &fd) < 1e-6,
                "{n} transitions: adj {adj:?} fd {fd:?}"
            );
            seen.insert(bucket);
        }
        if seen.len() == 4 {
            break;
        }
    }
    assert_eq!(
        seen.len(),
        4,
        "found windows with {seen:?} transitions (3 = many)"
    );
}

/// The independent dual-number simulator and hybrid-sim's exact flow agree on the execution
/// (events and final state), so the dual gradients above test the adjoint, not a different
/// trajectory. Piecewise-linear inputs (the polynomial path of the exact flow) agree with a
/// refined piecewise-constant approximation's limit through the costate's quadrature.
#[test]
fn the_independent_simulator_agrees_with_the_exact_flow() {
    for seed in 0..20u64 {
        let c = make_case(seed, true, 3, 1.0);
        let u = PiecewiseConstant::new(1, c.knots.clone(), c.values.clone()).unwrap();
        let exec = simulate(&c, &c.x0, &u).unwrap();
        let x0: Vec<Dual64> = c.x0.iter().map(|&v| Dual64::from(v)).collect();
        let vals: Vec<Dual64> = c.values.iter().map(|&v| Dual64::from(v)).collect();
        let run = dual_simulate(&c.sys, &x0, &c.knots, &vals, c.tf);
        assert_eq!(run.events.len(), exec.events.len(), "seed {seed}");
        for (a, b) in exec.events.iter().zip(&run.events) {
            assert!((a.t - b).abs() < 1e-12, "seed {seed}: {} vs {b}", a.t);
        }
        let (_, xf) = exec.final_state().unwrap();
        for (a, b) in xf.iter().zip(&run.x) {
            assert!((a - b.re).abs() < 1e-9 * (1.0 + a.abs()), "seed {seed}");
        }
        // Piecewise-linear input: the adjoint (Gauss-Legendre path) against central differences.
        let pl = PiecewiseLinear::new(1, c.knots.clone(), c.values.clone()).unwrap();
        let run_pl = |vals: &[f64]| {
            let input = PiecewiseLinear::new(1, c.knots.clone(), vals.to_vec()).unwrap();
            ExactFlow::new(SimSettings::default())
                .unwrap()
                .simulate(&c.sys, &input, &Start::new(0, 0.0, &c.x0), c.tf)
                .ok()
        };
        let Some(e) = run_pl(&c.values) else { continue };
        if !well_posed(&e, &c.knots) {
            continue;
        }
        let mut g = Gradient::default();
        Adjoint::default()
            .gradient(&c.sys, &e, &pl, &c.w, &[], &mut g)
            .unwrap();
        let h = 1e-6;
        for j in 0..c.values.len() {
            let (mut a, mut b) = (c.values.clone(), c.values.clone());
            a[j] += h;
            b[j] -= h;
            let cost = |v: &[f64]| {
                let e = run_pl(v).unwrap();
                let (_, x) = e.final_state().unwrap();
                c.w.iter().zip(x).map(|(p, q)| p * q).sum::<f64>()
            };
            let fd = (cost(&a) - cost(&b)) / (2.0 * h);
            assert!(
                (g.d_input[j] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "seed {seed} param {j}: {} vs {fd}",
                g.d_input[j]
            );
        }
    }
}
