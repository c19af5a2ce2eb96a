//! Regression tests of defects found from outside the crate.

use hopper_model::{AERIAL, HopperParams, true_system};
use hybrid_sim::{
    AffineMode, ConstantInput, ExactFlow, Execution, HyperplaneGuard, Integrator, PwaHybrid, Rk45,
    SimError, SimSettings, Start,
};

/// A ball in the plane, state `(h, v, x, vx)`, under gravity 9.81: a floor `h >= 0` (reset
/// `v+ = -0.8 v-`) and a wall `10 - x >= 0` (reset `vx+ = -0.9 vx-`).
pub fn ball_floor_wall() -> PwaHybrid {
    let a = vec![
        0., 1., 0., 0., 0., 0., 0., 0., 0., 0., 0., 1., 0., 0., 0., 0.,
    ];
    let mode = AffineMode::from_rows(4, 0, a, vec![], vec![0., -9.81, 0., 0.]).unwrap();
    let mut sys = PwaHybrid::new(0);
    sys.add_mode(mode).unwrap();
    let diag = |d: [f64; 4]| {
        let mut m = vec![0.0; 16];
        for i in 0..4 {
            m[i * 5] = d[i];
        }
        m
    };
    sys.add_guard(
        0,
        HyperplaneGuard {
            normal: vec![1., 0., 0., 0.],
            offset: 0.,
            target: 0,
            reset_matrix: diag([1., -0.8, 1., 1.]),
            reset_offset: vec![0.; 4],
        },
    )
    .unwrap();
    sys.add_guard(
        0,
        HyperplaneGuard {
            normal: vec![0., 0., -1., 0.],
            offset: 10.,
            target: 0,
            reset_matrix: diag([1., 1., 1., -0.9]),
            reset_offset: vec![0.; 4],
        },
    )
    .unwrap();
    sys
}

/// The wall is hit a few ulps before the final time (x = 1e-14 + 2 t = 10 at t = 5 - 5e-15):
/// the last segment is shorter than one Runge-Kutta step and has no dense steps. Evaluating
/// it used to panic ("range end index 27 out of range for slice of length 0").
#[test]
fn last_segment_without_dense_steps_evaluates() {
    let sys = ball_floor_wall();
    let none = ConstantInput::new(vec![]);
    let x0 = [50.0, 0.0, 1e-14, 2.0];
    let exec = Rk45::new(SimSettings::default())
        .unwrap()
        .simulate(&sys, &none, &Start::new(0, 0.0, &x0), 5.0)
        .unwrap();
    let last_event = exec.events.last().unwrap();
    assert_eq!(last_event.guard, 1, "the wall is hit last");
    assert!(5.0 - last_event.t < 1e-13, "wall hit at {}", last_event.t);
    let seg = exec.segments.last().unwrap();
    let mid = 0.5 * (seg.t_start + seg.t_end);
    assert!(mid > seg.t_start && mid < seg.t_end);
    let (_, x) = exec
        .state_at(mid)
        .expect("a state inside the short segment");
    for (a, b) in x.iter().zip(&seg.x_start) {
        assert!(
            (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
            "{x:?} vs {:?}",
            seg.x_start
        );
    }
    // The vertical motion is independent of the wall: the state at t = 5 from the floor's
    // closed form (drop from 50, bounces with restitution 0.8).
    let samples = exec.sample(1.0);
    assert_eq!(samples.t.len(), 6);
    let (mut t, mut h, mut v) = (0.0f64, 50.0f64, 0.0f64);
    while t < 5.0 {
        // next impact: h + v s - g s^2 / 2 = 0
        let s = (v + (v * v + 2.0 * 9.81 * h).sqrt()) / 9.81;
        if t + s > 5.0 {
            let s = 5.0 - t;
            h += v * s - 0.5 * 9.81 * s * s;
            v -= 9.81 * s;
            t = 5.0;
        } else {
            v = -0.8 * (v - 9.81 * s);
            h = 0.0;
            t += s;
        }
    }
    let (_, xf) = exec.final_state().unwrap();
    assert!(
        (xf[0] - h).abs() < 1e-5 && (xf[1] - v).abs() < 1e-5,
        "{xf:?} vs {h}, {v}"
    );
}

/// One mode `h'' = -2` from `(0, 2)`: the apex is at `h = 1`, `t = 1`. A ceiling guard
/// `c - h >= 0` just above it is a near-miss: no transition, but a graze to report.
fn ceiling(c: f64) -> PwaHybrid {
    let mode = AffineMode::from_rows(2, 0, vec![0., 1., 0., 0.], vec![], vec![0., -2.]).unwrap();
    let mut sys = PwaHybrid::new(0);
    sys.add_mode(mode).unwrap();
    sys.add_guard(0, HyperplaneGuard::identity_reset(vec![-1., 0.], c, 0))
        .unwrap();
    sys
}

fn both(sys: &PwaHybrid) -> [Result<Execution, SimError>; 2] {
    let none = ConstantInput::new(vec![]);
    [
        ExactFlow::new(SimSettings::default()).unwrap().simulate(
            sys,
            &none,
            &Start::new(0, 0.0, &[0.0, 2.0]),
            2.0,
        ),
        Rk45::new(SimSettings::with_tolerances(1e-12, 1e-14))
            .unwrap()
            .simulate(sys, &none, &Start::new(0, 0.0, &[0.0, 2.0]), 2.0),
    ]
}

/// A trajectory that passes within 1e-15 of a guard used to return Ok with no event and no
/// sign that a perturbation of that size adds one. Now it is recorded as a graze; a clear
/// miss (1e-6) is not; an exact touch is a tangency.
#[test]
fn near_misses_are_reported_as_grazes() {
    for (k, run) in both(&ceiling(1.0 + 1e-15)).into_iter().enumerate() {
        let exec = run.unwrap();
        assert!(exec.events.is_empty());
        assert_eq!(exec.grazes.len(), 1, "integrator {k}: {:?}", exec.grazes);
        let gz = exec.grazes[0];
        assert!(
            (gz.t - 1.0).abs() < 1e-6 && gz.gap >= 0.0 && gz.gap < 1e-12,
            "{gz:?}"
        );
    }
    for (k, run) in both(&ceiling(1.0 + 1e-6)).into_iter().enumerate() {
        let exec = run.unwrap();
        assert!(
            exec.events.is_empty() && exec.grazes.is_empty(),
            "integrator {k}"
        );
    }
    for run in both(&ceiling(1.0)) {
        match run {
            Err(SimError::GuardTangency { t, .. }) => assert!((t - 1.0).abs() < 1e-6),
            Ok(exec) => assert_eq!(exec.grazes.len(), 1, "{:?}", exec.grazes),
            Err(e) => panic!("{e}"),
        }
    }
}

/// On the aerial guard (h = l) moving down: the error says the state leaves at once and gives
/// dg/dt, instead of calling -1 the guard's value. And the tolerance of "on the guard" is
/// relative: 1e-12 mm above the 1 mm guard is above it (the touchdown follows at once).
#[test]
fn on_the_guard_moving_out_is_named_and_the_tolerance_is_relative() {
    let sys = true_system(&HopperParams::default()).unwrap();
    let input = ConstantInput::new(vec![0.0]);
    let mut ex = ExactFlow::new(SimSettings::default()).unwrap();
    let err = ex
        .simulate(&sys, &input, &Start::new(AERIAL, 0.0, &[1.0, -1.0]), 0.1)
        .unwrap_err();
    match &err {
        SimError::LeavesDomain {
            mode: AERIAL,
            guard: 0,
            normal_speed,
            ..
        } => assert_eq!(*normal_speed, -1.0),
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("dg/dt = -1e0"), "{err}");
    let mut rk = Rk45::new(SimSettings::default()).unwrap();
    let err = rk
        .simulate(&sys, &input, &Start::new(AERIAL, 0.0, &[1.0, -1.0]), 0.1)
        .unwrap_err();
    assert!(matches!(err, SimError::LeavesDomain { .. }), "{err:?}");
    let exec = ex
        .simulate(
            &sys,
            &input,
            &Start::new(AERIAL, 0.0, &[1.0 + 1e-12, -1.0]),
            0.1,
        )
        .unwrap();
    assert!(
        exec.events[0].t < 2e-12,
        "touchdown at {}",
        exec.events[0].t
    );
    let exec = rk
        .simulate(
            &sys,
            &input,
            &Start::new(AERIAL, 0.0, &[1.0 + 1e-12, -1.0]),
            0.1,
        )
        .unwrap();
    assert!(
        exec.events[0].t < 2e-12,
        "touchdown at {}",
        exec.events[0].t
    );
}
