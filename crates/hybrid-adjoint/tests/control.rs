//! Control problems with known answers, and the problems' gradients against finite differences.

use hybrid_adjoint::{
    BoundMap, BoxBounds, ExtremizeFinal, Objective, OptimSettings, OptimStatus, Solver, Track,
    Window,
};
mod common;

use common::{HOPPER_X0, hopper_params};
use hopper_model::{AERIAL, true_system};
use hybrid_sim::{
    AffineMode, ExactFlow, InputSignal, Integrator, PiecewiseConstant, PwaHybrid, SimSettings,
    Start,
};

fn hopper_model() -> PwaHybrid {
    true_system(&hopper_params(0.8)).unwrap()
}

fn flow() -> ExactFlow {
    ExactFlow::new(SimSettings::default()).unwrap()
}

fn fd_check<O: Objective>(obj: &O, theta: &[f64], h: f64, tol: f64) {
    let mut g = vec![0.0; theta.len()];
    obj.cost_gradient(theta, &mut g).unwrap();
    let mut fd = vec![0.0; theta.len()];
    for j in 0..theta.len() {
        let (mut p, mut m) = (theta.to_vec(), theta.to_vec());
        p[j] += h;
        m[j] -= h;
        fd[j] = (obj.cost(&p).unwrap() - obj.cost(&m).unwrap()) / (2.0 * h);
    }
    let scale = fd.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for j in 0..theta.len() {
        assert!(
            (g[j] - fd[j]).abs() <= tol * scale,
            "param {j}: adjoint {} fd {} (all: {g:?} vs {fd:?})",
            g[j],
            fd[j]
        );
    }
}

/// Maximize the final height of one affine mode (m h'' = u - m g) under u in [-2, 5]:
/// every piece of the input raises h(T) (dh(T)/du_k = piece's time-to-go integral > 0), so
/// the optimum is bang-bang at the upper bound. Both solvers find it.
#[test]
fn single_mode_max_height_is_bang_bang_at_the_bound() {
    let mode = AffineMode::from_rows(
        2,
        1,
        vec![0.0, 1.0, 0.0, 0.0],
        vec![0.0, 1.0],
        vec![0.0, -9.81],
    )
    .unwrap();
    let mut sys = PwaHybrid::new(1);
    sys.add_mode(mode).unwrap();
    let input = PiecewiseConstant::uniform(1, 0.0, 0.1, vec![0.0; 5]).unwrap();
    let window = Window {
        start: Start::new(0, 0.0, &[0.0, 1.0]),
        t_end: 0.5,
        input,
    };
    let prob = ExtremizeFinal::maximize_component(sys, flow(), window, 0).unwrap();
    for (solver, map) in [
        (Solver::Lbfgs, BoundMap::Sine),
        (Solver::Lbfgs, BoundMap::Tanh),
        (Solver::LbfgsB, BoundMap::Sine),
    ] {
        let b = BoxBounds::uniform(5, -2.0, 5.0, map).unwrap();
        let s = OptimSettings {
            solver,
            grad_tol: 1e-10,
            max_iters: 300,
            ..OptimSettings::default()
        };
        let r = prob.solve(None, Some(&b), &s).unwrap();
        let tol = if map == BoundMap::Tanh { 1e-4 } else { 1e-8 };
        assert!(
            r.optim.theta.iter().all(|u| (u - 5.0).abs() < tol),
            "{solver:?}/{map:?}: {:?} ({:?})",
            r.optim.theta,
            r.optim.status
        );
        // closed form: h(T) = v0 T + (5 - g) T^2 / 2
        let want = 1.0 * 0.5 + 0.5 * (5.0 - 9.81) * 0.25;
        assert!(
            (-r.cost_after - want).abs() < 1e-6,
            "{solver:?}: {} vs {want}",
            -r.cost_after
        );
        assert!(r.cost_after < r.cost_before);
        assert_eq!(r.optim.cost_history.len(), r.optim.grad_norms.len());
    }
}

/// Hopper window with touchdown and lift-off: ExtremizeFinal's gradient = central FD.
#[test]
fn extremize_final_gradient_on_hopper_matches_fd() {
    let input = PiecewiseConstant::uniform(
        1,
        0.0,
        0.01,
        (0..20).map(|k| 3.0 * (k as f64 * 0.9).sin()).collect(),
    )
    .unwrap();
    let window = Window {
        start: Start::new(AERIAL, 0.0, &HOPPER_X0),
        t_end: 0.2,
        input: input.clone(),
    };
    let prob = ExtremizeFinal::maximize_component(hopper_model(), flow(), window, 0).unwrap();
    let tr = prob.execution(input.params()).unwrap();
    assert!(tr.events.len() >= 2, "{} transitions", tr.events.len());
    fd_check(&prob, input.params(), 1e-5, 1e-6);
}

/// Track on the hopper with rho > 0 and transitions: gradient = central FD.
#[test]
fn track_gradient_on_hopper_matches_fd() {
    let input = PiecewiseConstant::uniform(
        1,
        0.0,
        0.02,
        (0..10).map(|k| 2.0 * (k as f64 * 1.3).cos()).collect(),
    )
    .unwrap();
    let window = Window {
        start: Start::new(AERIAL, 0.0, &HOPPER_X0),
        t_end: 0.2,
        input: input.clone(),
    };
    let times: Vec<f64> = (0..=40).map(|k| k as f64 * 0.005).collect();
    let reference: Vec<Vec<f64>> = times
        .iter()
        .map(|t| vec![100.0 + 10.0 * (20.0 * t).sin(), 0.0])
        .collect();
    let prob = Track::new(hopper_model(), flow(), window, times, reference, 1e-4).unwrap();
    fd_check(&prob, input.params(), 1e-5, 1e-6);
}

/// A tracking problem recovers the input that generated the reference (through a
/// touchdown and a lift-off).
#[test]
fn tracking_recovers_the_generating_input() {
    let truth: Vec<f64> = vec![4.0, -3.0, 6.0, 1.0, -2.0, 5.0, 0.0, 3.0];
    let dt = 0.025;
    let generating = PiecewiseConstant::uniform(1, 0.0, dt, truth.clone()).unwrap();
    let x0 = HOPPER_X0;
    let exec = flow()
        .simulate(
            &hopper_model(),
            &generating,
            &Start::new(AERIAL, 0.0, &x0),
            0.2,
        )
        .unwrap();
    assert!(exec.events.len() >= 2);
    let times: Vec<f64> = (0..=40).map(|k| k as f64 * 0.005).collect();
    let reference: Vec<Vec<f64>> = times.iter().map(|&t| exec.state_at(t).unwrap().1).collect();
    let start = PiecewiseConstant::uniform(1, 0.0, dt, vec![0.0; truth.len()]).unwrap();
    let window = Window {
        start: Start::new(AERIAL, 0.0, &x0),
        t_end: 0.2,
        input: start,
    };
    // weight the velocity less than the height (units differ by ~1/omega)
    let prob = Track::new(hopper_model(), flow(), window, times, reference, 0.0).unwrap();
    for solver in [Solver::Lbfgs, Solver::LbfgsB] {
        let s = OptimSettings {
            solver,
            grad_tol: 1e-12,
            max_iters: 500,
            ..OptimSettings::default()
        };
        let r = prob.solve(None, None, &s).unwrap();
        for (got, want) in r.optim.theta.iter().zip(&truth) {
            assert!(
                (got - want).abs() < 1e-4,
                "{solver:?}: {:?} vs {truth:?} ({:?}, cost {})",
                r.optim.theta,
                r.optim.status,
                r.cost_after
            );
        }
        assert!(r.cost_after < 1e-12 * r.cost_before.max(1.0));
        assert!(matches!(
            r.optim.status,
            OptimStatus::Converged | OptimStatus::Stopped(_)
        ));
    }
}

/// Track with a height-only output `y = (1, 0) x` in both modes: gradient = central FD, and
/// the velocity no longer enters the cost.
#[test]
fn track_with_height_output_matches_fd() {
    let input = PiecewiseConstant::uniform(
        1,
        0.0,
        0.02,
        (0..10).map(|k| 1.0 + (k as f64).sin()).collect(),
    )
    .unwrap();
    let window = Window {
        start: Start::new(AERIAL, 0.0, &HOPPER_X0),
        t_end: 0.2,
        input: input.clone(),
    };
    let times: Vec<f64> = (0..=20).map(|k| k as f64 * 0.01).collect();
    let reference: Vec<Vec<f64>> = times.iter().map(|t| vec![100.0 + 20.0 * t]).collect();
    let outputs = vec![(vec![1.0, 0.0], vec![0.0]), (vec![1.0, 0.0], vec![0.0])];
    assert!(
        Track::new(
            hopper_model(),
            flow(),
            window.clone(),
            times.clone(),
            reference.clone(),
            0.0
        )
        .is_err(),
        "reference of length 1 needs outputs"
    );
    let full_ref: Vec<Vec<f64>> = reference.iter().map(|r| vec![r[0], 0.0]).collect();
    let prob = Track::new(hopper_model(), flow(), window, times, full_ref, 0.0)
        .unwrap()
        .with_outputs(outputs);
    assert!(prob.is_err(), "C must match the reference length");
    let window = Window {
        start: Start::new(AERIAL, 0.0, &HOPPER_X0),
        t_end: 0.2,
        input: input.clone(),
    };
    let times: Vec<f64> = (0..=20).map(|k| k as f64 * 0.01).collect();
    let two: Vec<Vec<f64>> = times.iter().map(|t| vec![100.0 + 20.0 * t, 0.0]).collect();
    let c2 = vec![
        (vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.0]),
        (vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.0]),
    ];
    let prob = Track::new(hopper_model(), flow(), window, times, two, 0.0)
        .unwrap()
        .with_outputs(c2)
        .unwrap();
    fd_check(&prob, input.params(), 1e-5, 1e-6);
}
