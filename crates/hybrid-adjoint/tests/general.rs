//! Costate for general modes (Runge-Kutta backward pass) along hybrid-sim Rk45 executions.

use hybrid_adjoint::{
    CostGradient, CostateWorkspace, ForwardModel, GeneralSettings, InputSignal, PiecewiseConstant,
    SimExact, Trajectory, general_gradient, pwa_gradient,
};
use hybrid_sim::examples::{AERIAL, HopperParams, hopper};
use hybrid_sim::{FnSystem, Integrator, Rk45, SimSettings, Start};

fn tight() -> SimSettings {
    SimSettings::with_tolerances(1e-12, 1e-14)
}

/// On the hopper (affine, but integrated by Rk45 and differentiated by the RK costate), the
/// general gradient agrees with the exact affine one.
#[test]
fn general_costate_agrees_with_exact_affine_costate() {
    let w = 2.0 * std::f64::consts::PI * 11.2;
    let p = HopperParams {
        mass: 1.0,
        stiffness: w * w,
        damping: 8.0,
        gravity: 9.81,
        rest_length: 0.1,
        restitution: 0.7,
    };
    let sys = hopper(&p).unwrap();
    let input = PiecewiseConstant::uniform(
        1,
        0.0,
        0.02,
        (0..10).map(|k| 3.0 * (k as f64).cos()).collect(),
    )
    .unwrap();
    let x0 = [0.12, -0.5];
    let dphi = [1.0, 0.03];
    let exec = Rk45::new(tight())
        .unwrap()
        .simulate(&sys, &input, &Start::new(AERIAL, 0.0, &x0), 0.2)
        .unwrap();
    assert!(exec.events.len() >= 2);
    let mut g = CostGradient::default();
    general_gradient(
        &sys,
        &exec,
        &input,
        &dphi,
        &GeneralSettings::default(),
        &mut g,
    )
    .unwrap();
    let model = SimExact::new(sys, SimSettings::default()).unwrap();
    let mut tr = Trajectory::default();
    model
        .simulate(0.0, &x0, AERIAL, 0.2, &input, &[], &mut tr)
        .unwrap();
    let mut ge = CostGradient::default();
    pwa_gradient(
        model.system(),
        &tr,
        &input,
        &dphi,
        &[],
        &mut CostateWorkspace::default(),
        &mut ge,
    )
    .unwrap();
    let scale = ge.d_theta.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for j in 0..ge.d_theta.len() {
        assert!(
            (g.d_theta[j] - ge.d_theta[j]).abs() < 1e-6 * scale,
            "{j}: {:?} vs {:?}",
            g.d_theta,
            ge.d_theta
        );
    }
    for j in 0..2 {
        assert!((g.d_x0[j] - ge.d_x0[j]).abs() < 1e-6 * (1.0 + ge.d_x0[j].abs()));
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
    let mut g = CostGradient::default();
    general_gradient(
        &sys,
        &exec,
        &input,
        &dphi,
        &GeneralSettings::default(),
        &mut g,
    )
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
            (g.d_theta[j] - fd[j]).abs() < 1e-5 * scale,
            "{j}: {:?} vs {fd:?}",
            g.d_theta
        );
    }
}
