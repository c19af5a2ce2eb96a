//! Costate for general modes (Runge-Kutta backward pass) along hybrid-sim Rk45 executions, and
//! a non-affine hybrid system optimized through the ready problem.

mod common;

use common::{HOPPER_X0, Opaque, hopper_params};
use hopper_model::{AERIAL, true_system};
use hybrid_adjoint::{
    Adjoint, AdjointSettings, BoxBounds, ExtremizeFinal, FinalCost, Gradient, Objective,
    OptimSettings, Solver, Window,
};
use hybrid_sim::{
    ExactFlow, FnSystem, InputSignal, Integrator, PiecewiseConstant, Rk45, SimSettings, Start,
};

fn tight() -> SimSettings {
    SimSettings::with_tolerances(1e-12, 1e-14)
}

/// On the hopper with its affine modes hidden (integrated by Rk45 and differentiated by the
/// Runge-Kutta costate), the gradient agrees with the exact affine costate along the exact flow.
#[test]
fn general_costate_agrees_with_exact_affine_costate() {
    let sys = true_system(&hopper_params(0.7)).unwrap();
    let input = PiecewiseConstant::uniform(
        1,
        0.0,
        0.02,
        (0..10).map(|k| 3.0 * (k as f64).cos()).collect(),
    )
    .unwrap();
    let x0 = HOPPER_X0;
    let dphi = [1.0, 0.03];
    // The hopper with its affine modes hidden: Rk45 forward, Runge-Kutta costate backward.
    let opaque = Opaque(sys.clone());
    let exec = Rk45::new(tight())
        .unwrap()
        .simulate(&opaque, &input, &Start::new(AERIAL, 0.0, &x0), 0.2)
        .unwrap();
    assert!(exec.events.len() >= 2);
    let mut g = Gradient::default();
    Adjoint::default()
        .gradient(&opaque, &exec, &input, &dphi, &[], &mut g)
        .unwrap();
    // The same system as a PwaHybrid through the exact flow: the exact affine costate.
    let tr = ExactFlow::new(SimSettings::default())
        .unwrap()
        .simulate(&sys, &input, &Start::new(AERIAL, 0.0, &x0), 0.2)
        .unwrap();
    let mut ge = Gradient::default();
    Adjoint::default()
        .gradient(&sys, &tr, &input, &dphi, &[], &mut ge)
        .unwrap();
    let scale = ge.d_input.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for j in 0..ge.d_input.len() {
        assert!(
            (g.d_input[j] - ge.d_input[j]).abs() < 1e-6 * scale,
            "{j}: {:?} vs {:?}",
            g.d_input,
            ge.d_input
        );
    }
    for j in 0..2 {
        assert!((g.d_x0[j] - ge.d_x0[j]).abs() < 1e-6 * (1.0 + ge.d_x0[j].abs()));
    }
    // The affine hopper integrated by Rk45 uses the exact costate where its modes are affine:
    // the same gradient as along the exact flow, to the forward tolerance.
    let exec = Rk45::new(tight())
        .unwrap()
        .simulate(&sys, &input, &Start::new(AERIAL, 0.0, &x0), 0.2)
        .unwrap();
    let mut gr = Gradient::default();
    Adjoint::default()
        .gradient(&sys, &exec, &input, &dphi, &[], &mut gr)
        .unwrap();
    for j in 0..ge.d_input.len() {
        assert!((gr.d_input[j] - ge.d_input[j]).abs() < 1e-7 * scale);
    }
}

/// A nonlinear bouncing system (cubic drag, input force, restitution 0.8): the RK costate
/// gradient matches central finite differences through Rk45.
#[test]
fn nonlinear_bouncing_system_matches_fd() {
    let sys = FnSystem::builder(1)
        .mode("flight", 2, |_t, x, u, dx| {
            dx[0] = x[1];
            dx[1] = u[0] - 9.81 - 0.2 * x[1] * x[1] * x[1];
        })
        .jacobians(
            |_t, x, _u, j| {
                j[0] = 0.0;
                j[1] = 1.0;
                j[2] = 0.0;
                j[3] = -0.6 * x[1] * x[1];
            },
            |_t, _x, _u, j| {
                j[0] = 0.0;
                j[1] = 1.0;
            },
        )
        .guard(
            0,
            0,
            |x| x[0] + 0.2 * x[1] * 0.0,
            |_x, g| {
                g[0] = 1.0;
                g[1] = 0.0;
            },
            |x, y| {
                y[0] = x[0];
                y[1] = -0.8 * x[1];
            },
        )
        .reset_jacobian(|_x, j| {
            j[0] = 1.0;
            j[1] = 0.0;
            j[2] = 0.0;
            j[3] = -0.8;
        })
        .build()
        .unwrap();
    let input =
        PiecewiseConstant::uniform(1, 0.0, 0.25, vec![1.0, -2.0, 3.0, 0.5, 2.0, -1.0]).unwrap();
    let x0 = [1.0, 0.0];
    let tf = 1.5;
    let mut rk = Rk45::new(tight()).unwrap();
    let exec = rk
        .simulate(&sys, &input, &Start::new(0, 0.0, &x0), tf)
        .unwrap();
    assert!(exec.events.len() >= 2, "{} bounces", exec.events.len());
    let dphi = [1.0, 0.1];
    let mut g = Gradient::default();
    Adjoint::default()
        .gradient(&sys, &exec, &input, &dphi, &[], &mut g)
        .unwrap();
    let mut cost = |th: &[f64], x0: &[f64]| {
        let mut u = input.clone();
        u.set_params(th);
        let e = rk.simulate(&sys, &u, &Start::new(0, 0.0, x0), tf).unwrap();
        let xf = &e.segments.last().unwrap().x_end;
        dphi[0] * xf[0] + dphi[1] * xf[1]
    };
    let th = input.params().to_vec();
    let h = 1e-5;
    let mut fd = Vec::new();
    for j in 0..th.len() {
        let (mut a, mut b) = (th.clone(), th.clone());
        a[j] += h;
        b[j] -= h;
        fd.push((cost(&a, &x0) - cost(&b, &x0)) / (2.0 * h));
    }
    let scale = fd.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for j in 0..th.len() {
        assert!(
            (g.d_input[j] - fd[j]).abs() < 1e-5 * scale,
            "{j}: {:?} vs {fd:?}",
            g.d_input
        );
    }
}

/// A pendulum with an impact (non-affine, closure-built): `th'' = -(g/l) sin th - c th' + u`,
/// a wall at `th = 0` (guard `th >= 0`, reset `th'+ = -e th'-`). The ready problem maximizes
/// the angle at `T` with Rk45 and the Runge-Kutta costate: its gradient equals central
/// differences through two impacts, and the optimizer raises the angle within the bounds.
#[test]
fn pendulum_with_impact_is_optimized_through_the_ready_problem() {
    let (gl, c, e) = (9.81 / 0.5, 0.3, 0.7);
    let pendulum = FnSystem::builder(1)
        .mode("swing", 2, move |_t, x, u, dx| {
            dx[0] = x[1];
            dx[1] = -gl * x[0].sin() - c * x[1] + u[0];
        })
        .jacobians(
            move |_t, x, _u, j| {
                j.copy_from_slice(&[0.0, 1.0, -gl * x[0].cos(), -c]);
            },
            |_t, _x, _u, j| j.copy_from_slice(&[0.0, 1.0]),
        )
        .guard(
            0,
            0,
            |x| x[0],
            |_x, g| g.copy_from_slice(&[1.0, 0.0]),
            move |x, y| y.copy_from_slice(&[x[0], -e * x[1]]),
        )
        .reset_jacobian(move |_x, j| j.copy_from_slice(&[1.0, 0.0, 0.0, -e]))
        .build()
        .unwrap();
    let t_end = 2.0;
    let input = PiecewiseConstant::uniform(1, 0.0, 0.25, vec![0.5; 8]).unwrap();
    let window = Window {
        start: Start::new(0, 0.0, &[1.0, 0.0]),
        t_end,
        input: input.clone(),
    };
    let rk = Rk45::new(tight()).unwrap();
    let phi: FinalCost = Box::new(|_m, x, g| {
        g.copy_from_slice(&[-1.0, 0.0]);
        -x[0]
    });
    let fine = AdjointSettings {
        step_norm: 0.01,
        ..AdjointSettings::default()
    };
    let problem = ExtremizeFinal::new(pendulum, rk, window, phi)
        .unwrap()
        .with_adjoint_settings(fine)
        .unwrap();
    let theta = input.params().to_vec();
    let exec = problem.execution(&theta).unwrap();
    assert!(exec.events.len() >= 2, "{} impacts", exec.events.len());
    let (_, full) = problem.full_gradient(&theta).unwrap();
    assert!(full.grazes == 0 && full.transitions == exec.events.len());
    let mut g = vec![0.0; theta.len()];
    problem.cost_gradient(&theta, &mut g).unwrap();
    let h = 1e-5;
    let scale = g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for j in 0..theta.len() {
        let (mut a, mut b) = (theta.clone(), theta.clone());
        a[j] += h;
        b[j] -= h;
        let fd = (problem.cost(&a).unwrap() - problem.cost(&b).unwrap()) / (2.0 * h);
        assert!(
            (g[j] - fd).abs() < 1e-6 * scale,
            "piece {j}: adjoint {} fd {fd} (all {g:?})",
            g[j]
        );
    }
    // The gradient in the initial state too, from the same call.
    let final_angle = |x0: [f64; 2]| {
        let mut rk = Rk45::new(tight()).unwrap();
        let e = rk
            .simulate(problem.system(), &input, &Start::new(0, 0.0, &x0), t_end)
            .unwrap();
        e.final_state().unwrap().1[0]
    };
    for j in 0..2 {
        let (mut a, mut b) = ([1.0, 0.0], [1.0, 0.0]);
        a[j] += h;
        b[j] -= h;
        let fd = -(final_angle(a) - final_angle(b)) / (2.0 * h);
        assert!(
            (full.d_x0[j] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "x0 {j}: {} vs {fd}",
            full.d_x0[j]
        );
    }
    let bounds = BoxBounds::uniform(8, -1.0, 1.0, Default::default()).unwrap();
    let settings = OptimSettings {
        solver: Solver::LbfgsB,
        max_iters: 30,
        ..OptimSettings::default()
    };
    let r = problem.solve(None, Some(&bounds), &settings).unwrap();
    assert!(
        r.cost_after < r.cost_before - 1e-3,
        "{} -> {}",
        r.cost_before,
        r.cost_after
    );
    assert!(r.optim.theta.iter().all(|u| (-1.0..=1.0).contains(u)));
    assert!(r.optim.grad_norms.last().unwrap() < &r.optim.grad_norms[0]);
}
