//! The true hopper through both of hybrid-sim's integrators against its closed form
//! (`hopper_model::reference`): per-mode scalar solutions, independent of the integrators.
//!
//! Units: mm, mm/s, s, N. Mass 1 kg, natural frequency 11.2 Hz, leg (guard) height
//! l = 1 mm, gravity 9.81 m/s^2.

use hopper_model::reference::closed_form;
use hopper_model::{AERIAL, GROUND, HopperParams, true_system};
use hybrid_sim::{
    ConstantInput, ExactFlow, Execution, Integrator, PiecewiseConstant, Rk45, SimSettings, Start,
};

/// The weight m g in N (mass 1 kg).
const WEIGHT: f64 = 9.81;

/// The hopper with damping `b` (N s/m, mass 1 kg) and restitution `c`.
fn params(b: f64, c: f64) -> HopperParams {
    let p = HopperParams::default();
    HopperParams {
        damping_ratio: b / (2.0 * p.omega()),
        restitution: c,
        force_limit_n: 100.0,
        ..p
    }
}

/// Relative error with a floor scale (1 mm, 100 mm/s).
fn state_err(a: &[f64], b: &[f64]) -> f64 {
    let e0 = (a[0] - b[0]).abs() / b[0].abs().max(1.0);
    let e1 = (a[1] - b[1]).abs() / b[1].abs().max(100.0);
    e0.max(e1)
}

fn compare(exec: &Execution, p: &HopperParams, u: f64, x0: [f64; 2], t_end: f64) -> (f64, f64) {
    let (events, mode, xf) = closed_form(p, GROUND, x0, 0.0, t_end, &[0.0], &[u]);
    assert!(
        events.len() >= 4,
        "too few events in the reference: {}",
        events.len()
    );
    assert_eq!(exec.events.len(), events.len(), "event count");
    let mut t_err: f64 = 0.0;
    let mut x_err: f64 = 0.0;
    for (e, r) in exec.events.iter().zip(&events) {
        assert_eq!(e.mode_after, r.mode_after);
        t_err = t_err.max((e.t - r.t).abs() / r.t);
        x_err = x_err.max(state_err(&e.x_minus, &r.x_minus));
    }
    let (m, x) = exec.final_state().unwrap();
    assert_eq!(m, mode);
    x_err = x_err.max(state_err(x, &xf));
    (t_err, x_err)
}

#[test]
fn constant_input_exact_flow_and_rk_match_closed_form() {
    let p = params(5.0, 1.0);
    let sys = true_system(&p).unwrap();
    let u = 0.2 * WEIGHT;
    let x0 = [-5.0, 0.0]; // maximum compression
    let t_end = 0.6;
    let input = ConstantInput::new(vec![u]);
    let mut exact = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = exact
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), t_end)
        .unwrap();
    let (te, xe) = compare(&exec, &p, u, x0, t_end);
    assert!(
        te < 1e-9 && xe < 1e-9,
        "exact flow: time error {te:e}, state error {xe:e}"
    );
    for (rtol, bound) in [(1e-6, 1e-4), (1e-10, 1e-8)] {
        let mut rk = Rk45::new(SimSettings::with_tolerances(rtol, rtol * 1e-2)).unwrap();
        let exec = rk
            .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), t_end)
            .unwrap();
        let (te, xe) = compare(&exec, &p, u, x0, t_end);
        assert!(
            te < bound && xe < bound,
            "rk rtol {rtol}: time error {te:e}, state error {xe:e}"
        );
    }
}

#[test]
fn piecewise_constant_input_exact_flow_matches_closed_form() {
    let p = params(5.0, 0.9);
    let sys = true_system(&p).unwrap();
    let values: Vec<f64> = (0..40)
        .map(|k| WEIGHT * (0.3 + 0.25 * ((k * 7 % 11) as f64 / 11.0)))
        .collect();
    let knots: Vec<f64> = (0..40).map(|k| k as f64 * 0.005).collect();
    let input = PiecewiseConstant::new(1, knots.clone(), values.clone()).unwrap();
    let x0 = [-6.0, 0.0];
    let mut exact = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = exact
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), 0.2)
        .unwrap();
    let (events, mode, xf) = closed_form(&p, GROUND, x0, 0.0, 0.2, &knots, &values);
    assert!(events.len() >= 2);
    assert_eq!(exec.events.len(), events.len());
    for (e, r) in exec.events.iter().zip(&events) {
        assert!((e.t - r.t).abs() < 1e-12, "event at {} vs {}", e.t, r.t);
    }
    let (m, x) = exec.final_state().unwrap();
    assert_eq!(m, mode);
    assert!(state_err(x, &xf) < 1e-11, "final {x:?} vs {xf:?}");
}

/// Energy per unit mass (mm^2/s^2) under a constant force u.
fn energy(p: &HopperParams, mode: usize, u: f64, x: &[f64]) -> f64 {
    let mut e = 0.5 * x[1] * x[1] + (1000.0 * p.gravity - p.input_gain() * u) * x[0];
    if mode == GROUND {
        e += 0.5 * p.omega().powi(2) * (x[0] - p.rest_length_mm).powi(2);
    }
    e
}

#[test]
fn energy_conserved_over_100_hops_without_damping() {
    let p = params(0.0, 1.0);
    let sys = true_system(&p).unwrap();
    let u = 0.1 * WEIGHT;
    let input = ConstantInput::new(vec![u]);
    let x0 = [-5.0, 0.0];
    let e0 = energy(&p, GROUND, u, &x0);
    let mut exact = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = exact
        .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), 12.0)
        .unwrap();
    let hops = exec
        .events
        .iter()
        .filter(|e| e.mode_after == AERIAL)
        .count();
    assert!(hops >= 100, "only {hops} hops");
    let mut drift: f64 = 0.0;
    for e in &exec.events {
        drift = drift.max((energy(&p, e.mode_before, u, &e.x_minus) - e0).abs() / e0.abs());
        drift = drift.max((energy(&p, e.mode_after, u, &e.x_plus) - e0).abs() / e0.abs());
    }
    let (m, x) = exec.final_state().unwrap();
    drift = drift.max((energy(&p, m, u, x) - e0).abs() / e0.abs());
    assert!(drift < 1e-9, "relative energy drift {drift:e}");
    // Dense output conserves it too (between events).
    for s in exec.sample(200.0).x.iter().zip(exec.sample(200.0).mode) {
        let d = (energy(&p, s.1, u, s.0) - e0).abs() / e0.abs();
        assert!(d < 1e-9, "dense drift {d:e}");
    }
}

/// Start at maximum compression so that the leg leaves the ground with speed `v`: a flight of
/// duration `2 v / (g - gain u)` (b = 0, constant input u).
fn grazing_start(p: &HopperParams, u: f64, flight: f64) -> ([f64; 2], f64, f64) {
    let w = p.omega();
    let g = 1000.0 * p.gravity;
    let heq = p.rest_length_mm + (p.input_gain() * u - g) / (w * w);
    let v = 0.5 * flight * (g - p.input_gain() * u);
    let y = p.rest_length_mm - heq;
    let amp = (y * y + v * v / (w * w)).sqrt();
    // Lift-off when heq - amp cos(w t) = l.
    let t_lift = (-(y / amp)).acos() / w;
    ([heq - amp, 0.0], t_lift, t_lift + flight)
}

#[test]
fn short_flights_are_found_by_the_exact_flow() {
    let p = params(0.0, 1.0);
    let sys = true_system(&p).unwrap();
    let u = 0.0;
    let input = ConstantInput::new(vec![u]);
    let mut exact = ExactFlow::new(SimSettings::default()).unwrap();
    for flight in [9e-3, 1e-3, 3e-4, 1e-4, 9e-5, 5e-5, 3e-5] {
        let (x0, t_lift, t_land) = grazing_start(&p, u, flight);
        let exec = exact
            .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), t_land + 0.01)
            .unwrap();
        assert!(exec.events.len() >= 2, "flight of {flight} s missed");
        let (lift, land) = (&exec.events[0], &exec.events[1]);
        assert_eq!((lift.mode_after, land.mode_after), (AERIAL, GROUND));
        assert!(
            (lift.t - t_lift).abs() < 1e-12,
            "lift-off {} vs {t_lift}",
            lift.t
        );
        assert!(
            (land.t - t_land).abs() < 1e-12,
            "landing {} vs {t_land}",
            land.t
        );
        let measured = land.t - lift.t;
        assert!(
            ((measured - flight) / flight).abs() < 1e-6,
            "flight {measured} vs {flight}"
        );
    }
}

/// Runge-Kutta on the same short flights: the lift-off crossing is transversal and always found;
/// the flight itself is found when the interpolant shows the excursion (see docs/hybrid-sim.md).
#[test]
fn short_flights_with_runge_kutta() {
    let p = params(0.0, 1.0);
    let sys = true_system(&p).unwrap();
    let u = 0.0;
    let input = ConstantInput::new(vec![u]);
    for rtol in [1e-6, 1e-10] {
        let mut rk = Rk45::new(SimSettings::with_tolerances(rtol, rtol * 1e-2)).unwrap();
        for flight in [9e-3, 1e-3, 3e-4, 1e-4, 3e-5] {
            let (x0, t_lift, t_land) = grazing_start(&p, u, flight);
            let exec = rk
                .simulate(&sys, &input, &Start::new(GROUND, 0.0, &x0), t_land + 0.01)
                .unwrap();
            assert!(
                exec.events.len() >= 2,
                "rtol {rtol}: flight of {flight} s missed"
            );
            let lift = &exec.events[0];
            let land = &exec.events[1];
            assert!(
                (lift.t - t_lift).abs() < 1e3 * rtol,
                "rtol {rtol}: lift-off {} vs {t_lift}",
                lift.t
            );
            assert!(
                (land.t - t_land).abs() < 1e3 * rtol,
                "rtol {rtol}: landing {} vs {t_land}",
                land.t
            );
        }
    }
}
