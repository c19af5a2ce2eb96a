//! Builder, inputs, saltation matrices, settings and failure reports.

use hopper_model::{AERIAL, GROUND, HopperParams, true_system};
use hybrid_sim::{
    AffineMode, ConstantInput, ExactFlow, FnSystem, HybridSystem, HyperplaneGuard, InputSignal,
    Integrator, PiecewiseConstant, PiecewiseLinear, PwaHybrid, Rk45, SimError, SimSettings, Start,
};
use ndarray::Array2;
use pwa_core::dense::expm;

/// The hopper (mm, mm/s, N; mass 1 kg, 11.2 Hz) with damping b = 5 N s/m and restitution 0.8.
fn params() -> HopperParams {
    let p = HopperParams::default();
    HopperParams {
        damping_ratio: 5.0 / (2.0 * p.omega()),
        restitution: 0.8,
        force_limit_n: 100.0,
        ..p
    }
}

fn hopper(p: &HopperParams) -> hopper_model::Result<hybrid_sim::PwaHybrid> {
    true_system(p)
}

/// The hopper written with the closure builder (finite-difference Jacobians), modes in the
/// same order as `true_system` (ground 0, aerial 1).
fn hopper_closures(p: HopperParams) -> FnSystem {
    let (w2, bm, g, l, c, gain) = (
        p.omega().powi(2),
        2.0 * p.damping_ratio * p.omega(),
        1000.0 * p.gravity,
        p.rest_length_mm,
        p.restitution,
        p.input_gain(),
    );
    FnSystem::builder(1)
        .mode("ground", 2, move |_t, x, u, dx| {
            dx[0] = x[1];
            dx[1] = gain * u[0] - g - bm * x[1] - w2 * (x[0] - l);
        })
        .mode("aerial", 2, move |_t, x, u, dx| {
            dx[0] = x[1];
            dx[1] = gain * u[0] - g;
        })
        .guard(
            GROUND,
            AERIAL,
            move |x| l - x[0],
            |_x, gr| gr.copy_from_slice(&[-1.0, 0.0]),
            |x, y| y.copy_from_slice(x),
        )
        .guard(
            AERIAL,
            GROUND,
            move |x| x[0] - l,
            |_x, gr| gr.copy_from_slice(&[1.0, 0.0]),
            move |x, y| {
                y[0] = x[0];
                y[1] = c * x[1];
            },
        )
        .build()
        .unwrap()
}

#[test]
fn closure_system_matches_pwa_system() {
    let p = params();
    let pwa = hopper(&p).unwrap();
    let fns = hopper_closures(p.clone());
    // Jacobians by finite differences agree with the affine data.
    let (x, u) = ([0.3, -40.0], [0.5]);
    for mode in [AERIAL, GROUND] {
        let mut ja = [0.0; 4];
        let mut jf = [0.0; 4];
        pwa.jacobian_x(mode, 0.0, &x, &u, &mut ja);
        fns.jacobian_x(mode, 0.0, &x, &u, &mut jf);
        for i in 0..4 {
            assert!(
                (ja[i] - jf[i]).abs() < 1e-6 * (1.0 + ja[i].abs()),
                "D_x F[{i}] mode {mode}"
            );
        }
        let mut ba = [0.0; 2];
        let mut bf = [0.0; 2];
        pwa.jacobian_u(mode, 0.0, &x, &u, &mut ba);
        fns.jacobian_u(mode, 0.0, &x, &u, &mut bf);
        for i in 0..2 {
            assert!((ba[i] - bf[i]).abs() < 1e-6);
        }
    }
    let mut dr = [0.0; 4];
    fns.reset_jacobian(AERIAL, 0, &x, &mut dr);
    assert!((dr[3] - p.restitution).abs() < 1e-9 && dr[1].abs() < 1e-9);
    let input = PiecewiseLinear::new(1, vec![0.0, 0.1, 0.2], vec![2.0, 9.0, 4.0]).unwrap();
    let mut rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap();
    let a = rk
        .simulate(&pwa, &input, &Start::new(GROUND, 0.0, &[-6.0, 0.0]), 0.3)
        .unwrap();
    let b = rk
        .simulate(&fns, &input, &Start::new(GROUND, 0.0, &[-6.0, 0.0]), 0.3)
        .unwrap();
    assert!(a.events.len() >= 2);
    assert_eq!(a.events.len(), b.events.len());
    for (ea, eb) in a.events.iter().zip(&b.events) {
        assert!((ea.t - eb.t).abs() < 1e-12);
    }
    // The exact flow handles the piecewise-linear input (degree 1) the same way.
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let c = ex
        .simulate(&pwa, &input, &Start::new(GROUND, 0.0, &[-6.0, 0.0]), 0.3)
        .unwrap();
    assert_eq!(a.events.len(), c.events.len());
    for (ea, ec) in a.events.iter().zip(&c.events) {
        assert!((ea.t - ec.t).abs() < 1e-8, "{} vs {}", ea.t, ec.t);
    }
}

/// The flow's derivative across transitions, from segment exponentials and saltation matrices,
/// equals central differences of the final state in the initial state.
#[test]
fn saltation_matrices_give_the_flow_derivative() {
    let p = params();
    let sys = hopper(&p).unwrap();
    let input = ConstantInput::new(vec![1.5]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let x0 = [-6.0, 10.0];
    let t_end = 0.25;
    let exec = ex
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), t_end)
        .unwrap();
    assert!(exec.events.len() >= 3);
    let mut phi = Array2::<f64>::eye(2);
    for (k, seg) in exec.segments.iter().enumerate() {
        let a = sys.modes()[seg.mode].a_view().to_owned() * (seg.t_end - seg.t_start);
        phi = expm(a.view()).unwrap().dot(&phi);
        if k < exec.events.len() {
            let xi = Array2::from_shape_vec((2, 2), exec.events[k].saltation()).unwrap();
            phi = xi.dot(&phi);
        }
    }
    let h = [1e-5, 1e-3];
    for j in 0..2 {
        let mut xp = x0;
        let mut xm = x0;
        xp[j] += h[j];
        xm[j] -= h[j];
        let ep = ex
            .simulate(&sys, &input, &Start::new(GROUND, 0.0, &xp), t_end)
            .unwrap();
        let em = ex
            .simulate(&sys, &input, &Start::new(GROUND, 0.0, &xm), t_end)
            .unwrap();
        assert_eq!(ep.events.len(), exec.events.len());
        assert_eq!(em.events.len(), exec.events.len());
        for i in 0..2 {
            let fd =
                (ep.final_state().unwrap().1[i] - em.final_state().unwrap().1[i]) / (2.0 * h[j]);
            let scale = phi.column(j).iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(
                (fd - phi[[i, j]]).abs() < 1e-5 * scale,
                "d x{i} / d x0_{j}: fd {fd} vs {}",
                phi[[i, j]]
            );
        }
    }
}

#[test]
fn inputs_parameter_jacobians_match_finite_differences() {
    let mut inputs: Vec<Box<dyn InputSignal>> = vec![
        Box::new(ConstantInput::new(vec![1.0, -2.0])),
        Box::new(
            PiecewiseConstant::uniform(2, 0.0, 0.1, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap(),
        ),
        Box::new(
            PiecewiseLinear::new(2, vec![0.0, 0.1, 0.25], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
                .unwrap(),
        ),
    ];
    for input in inputs.iter_mut() {
        let np = input.n_params();
        let p = input.dim();
        for &t in &[-0.1, 0.0, 0.05, 0.1, 0.17, 0.3] {
            let mut jac = vec![0.0; p * np];
            input.param_jacobian(t, &mut jac);
            let theta = input.params().to_vec();
            for k in 0..np {
                let mut th = theta.clone();
                th[k] += 1e-3;
                input.set_params(&th);
                let mut up = vec![0.0; p];
                input.eval(t, &mut up);
                th[k] -= 2e-3;
                input.set_params(&th);
                let mut um = vec![0.0; p];
                input.eval(t, &mut um);
                input.set_params(&theta);
                for i in 0..p {
                    let fd = (up[i] - um[i]) / 2e-3;
                    assert!(
                        (fd - jac[i * np + k]).abs() < 1e-9,
                        "t = {t}, du{i}/dtheta{k}"
                    );
                }
            }
        }
    }
    // Right-continuity at knots.
    let pc = PiecewiseConstant::uniform(1, 0.0, 0.1, vec![1.0, 2.0, 3.0]).unwrap();
    let mut u = [0.0];
    pc.eval(0.1, &mut u);
    assert_eq!(u[0], 2.0);
    pc.eval(0.1f64.next_down(), &mut u);
    assert_eq!(u[0], 1.0);
    assert_eq!(pc.breakpoints(), &[0.1, 0.2]);
    assert!(PiecewiseConstant::new(1, vec![0.0, 0.0], vec![1.0, 2.0]).is_err());
}

#[test]
fn failures_are_reported() {
    let p = params();
    let sys = hopper(&p).unwrap();
    let input = ConstantInput::new(vec![0.0]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    // Start in the ground mode above the leg length: outside its domain.
    let err = ex
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &[2.0, 0.0]), 0.1)
        .unwrap_err();
    assert!(
        matches!(
            err,
            SimError::OutsideDomain {
                mode: GROUND,
                guard: 0,
                ..
            }
        ),
        "{err:?}"
    );
    let mut rk = Rk45::new(SimSettings::default()).unwrap();
    let err = rk
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &[2.0, 0.0]), 0.1)
        .unwrap_err();
    assert!(matches!(err, SimError::OutsideDomain { .. }), "{err:?}");
    // Bad arguments.
    assert!(matches!(
        ex.simulate(&sys, &input, &Start::new(5, 0.0, &[0.0, 0.0]), 0.1),
        Err(SimError::InvalidArgument(_))
    ));
    assert!(matches!(
        ex.simulate(&sys, &input, &Start::new(GROUND, 0.0, &[0.0]), 0.1),
        Err(SimError::InvalidArgument(_))
    ));
    assert!(matches!(
        ex.simulate(
            &sys,
            &ConstantInput::new(vec![1.0, 2.0]),
            &Start::new(GROUND, 0.0, &[0.0, 0.0]),
            0.1
        ),
        Err(SimError::InvalidArgument(_))
    ));
    assert!(matches!(
        ex.simulate(
            &sys,
            &input,
            &Start::new(GROUND, 0.0, &[f64::NAN, 0.0]),
            0.1
        ),
        Err(SimError::InvalidArgument(_))
    ));
    // Bad model data.
    let mut bad = PwaHybrid::new(1);
    assert!(
        bad.add_mode(AffineMode::from_rows(2, 0, vec![0.0; 4], vec![], vec![0.0; 2]).unwrap())
            .is_err()
    );
    assert!(AffineMode::from_rows(2, 1, vec![0.0; 3], vec![0.0; 2], vec![0.0; 2]).is_err());
    bad.add_mode(AffineMode::from_rows(2, 1, vec![0.0; 4], vec![0.0; 2], vec![0.0; 2]).unwrap())
        .unwrap();
    assert!(
        bad.add_guard(0, HyperplaneGuard::identity_reset(vec![1.0], 0.0, 0))
            .is_err()
    );
    assert!(
        bad.add_guard(0, HyperplaneGuard::identity_reset(vec![1.0, 0.0], 0.0, 3))
            .is_err()
    );
}

/// A trajectory that touches its guard tangentially: y = (t - 1)^2 / 2 >= 0, guard g = y.
#[test]
fn tangency_is_reported() {
    // x = (s, y): s' = 1, y' = s; from s = -1, y = 1/2.
    let mode =
        AffineMode::from_rows(2, 0, vec![0.0, 0.0, 1.0, 0.0], vec![], vec![1.0, 0.0]).unwrap();
    let mut sys = PwaHybrid::new(0);
    sys.add_mode(mode.clone()).unwrap();
    sys.add_mode(mode).unwrap();
    sys.add_guard(0, HyperplaneGuard::identity_reset(vec![0.0, 1.0], 0.0, 1))
        .unwrap();
    let none = ConstantInput::new(vec![]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let err = ex
        .simulate(&sys, &none, &Start::new(0, 0.0, &[-1.0, 0.5]), 2.0)
        .unwrap_err();
    match err {
        SimError::GuardTangency { t, .. } => assert!((t - 1.0).abs() < 0.5, "at {t}"),
        other => panic!("expected a tangency, got {other:?}"),
    }
    // Runge-Kutta either reports it or sees no crossing (the contact is not a crossing).
    let mut rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap();
    match rk.simulate(&sys, &none, &Start::new(0, 0.0, &[-1.0, 0.5]), 2.0) {
        Ok(exec) => assert!(exec.events.is_empty()),
        Err(e) => assert!(matches!(e, SimError::GuardTangency { .. }), "{e:?}"),
    }
}

#[test]
fn settings_are_validated_and_strict() {
    assert!(SimSettings::default().validate().is_ok());
    for bad in [
        SimSettings {
            rtol: 0.0,
            ..SimSettings::default()
        },
        SimSettings {
            atol: -1.0,
            ..SimSettings::default()
        },
        SimSettings {
            max_step: Some(0.0),
            ..SimSettings::default()
        },
        SimSettings {
            zeno_events: 0,
            ..SimSettings::default()
        },
        SimSettings {
            tangency_tol: f64::NAN,
            ..SimSettings::default()
        },
    ] {
        assert!(matches!(
            bad.validate(),
            Err(SimError::InvalidSetting { .. })
        ));
        assert!(Rk45::new(bad).is_err());
    }
    let json = serde_json::to_string(&SimSettings::default()).unwrap();
    let back: SimSettings = serde_json::from_str(&json).unwrap();
    assert_eq!(back, SimSettings::default());
    let partial: SimSettings = serde_json::from_str(r#"{"rtol": 1e-6}"#).unwrap();
    assert_eq!(partial.rtol, 1e-6);
    assert!(serde_json::from_str::<SimSettings>(r#"{"rtoll": 1e-6}"#).is_err());
}

#[test]
fn sampling_at_200_hz_reports_modes() {
    let p = params();
    let sys = hopper(&p).unwrap();
    let input = ConstantInput::new(vec![3.0]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = ex
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &[-6.0, 0.0]), 0.5)
        .unwrap();
    let s = exec.sample(200.0);
    assert_eq!(s.t.len(), 101);
    for k in 0..s.t.len() {
        // Mode agrees with the domain: aerial above l, ground below.
        let h = s.x[k][0];
        if s.mode[k] == AERIAL {
            assert!(h >= p.rest_length_mm - 1e-9);
        } else {
            assert!(h <= p.rest_length_mm + 1e-9);
        }
        let (m, x) = exec.state_at(s.t[k]).unwrap();
        assert_eq!(m, s.mode[k]);
        assert_eq!(x, s.x[k]);
    }
    // Integrator grids cover each segment in order.
    for seg in &exec.segments {
        let g = seg.grid();
        assert_eq!(g[0], seg.t_start);
        assert_eq!(*g.last().unwrap(), seg.t_end);
        assert!(g.windows(2).all(|w| w[1] > w[0]) || g.len() == 1);
    }
    // Left and right limits at an event.
    let e = &exec.events[0];
    assert_eq!(exec.state_at_left(e.t).unwrap().1, e.x_minus);
    assert_eq!(exec.state_at(e.t).unwrap().1, e.x_plus);
}

/// Two guards crossed at the same instant: the lower index wins, with both integrators.
#[test]
fn simultaneous_events_are_deterministic() {
    let mode =
        AffineMode::from_rows(2, 0, vec![0.0, 1.0, 0.0, 0.0], vec![], vec![0.0, -9.81]).unwrap();
    let mut sys = PwaHybrid::new(0);
    for _ in 0..3 {
        sys.add_mode(mode.clone()).unwrap();
    }
    // Guard 0 (to mode 2) and guard 1 (to mode 1) are the same plane written differently.
    sys.add_guard(0, HyperplaneGuard::identity_reset(vec![2.0, 0.0], -1.0, 2))
        .unwrap();
    sys.add_guard(0, HyperplaneGuard::identity_reset(vec![1.0, 0.0], -0.5, 1))
        .unwrap();
    let none = ConstantInput::new(vec![]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let a = ex
        .simulate(&sys, &none, &Start::new(0, 0.0, &[2.0, 0.0]), 1.0)
        .unwrap();
    let mut rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap();
    let b = rk
        .simulate(&sys, &none, &Start::new(0, 0.0, &[2.0, 0.0]), 1.0)
        .unwrap();
    for e in [&a.events[0], &b.events[0]] {
        assert_eq!((e.guard, e.mode_after), (0, 2));
        assert!((e.t - (3.0f64 / 9.81).sqrt()).abs() < 1e-10);
    }
}

/// Modes with different state dimensions: a falling ball (h, v) that sticks on impact, continuing
/// as a one-dimensional mode x = h with x' = 0 (reset matrix 1 x 2).
#[test]
fn modes_with_different_dimensions() {
    let fall =
        AffineMode::from_rows(2, 0, vec![0.0, 1.0, 0.0, 0.0], vec![], vec![0.0, -9.81]).unwrap();
    let rest = AffineMode::from_rows(1, 0, vec![0.0], vec![], vec![0.0]).unwrap();
    let mut sys = PwaHybrid::new(0);
    sys.add_mode(fall).unwrap();
    sys.add_mode(rest).unwrap();
    sys.add_guard(
        0,
        HyperplaneGuard {
            normal: vec![1.0, 0.0],
            offset: 0.0,
            target: 1,
            reset_matrix: vec![1.0, 0.0],
            reset_offset: vec![0.0],
        },
    )
    .unwrap();
    let none = ConstantInput::new(vec![]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let a = ex
        .simulate(&sys, &none, &Start::new(0, 0.0, &[1.0, 0.0]), 1.0)
        .unwrap();
    let mut rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap();
    let b = rk
        .simulate(&sys, &none, &Start::new(0, 0.0, &[1.0, 0.0]), 1.0)
        .unwrap();
    for exec in [&a, &b] {
        assert_eq!(exec.events.len(), 1);
        let e = &exec.events[0];
        assert_eq!(
            (e.x_minus.len(), e.x_plus.len(), e.reset_jacobian.len()),
            (2, 1, 2)
        );
        assert!((e.t - (2.0f64 / 9.81).sqrt()).abs() < 1e-10);
        assert_eq!(e.saltation().len(), 2);
        let (m, x) = exec.final_state().unwrap();
        assert_eq!((m, x.len()), (1, 1));
        let s = exec.sample(200.0);
        assert_eq!(s.x.last().unwrap().len(), 1);
        assert_eq!(s.x[0].len(), 2);
    }
}
