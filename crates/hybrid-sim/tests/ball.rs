//! Bouncing ball with restitution c < 1 against its closed form, and the Zeno limit.

use hybrid_sim::{
    ConstantInput, ExactFlow, Execution, Integrator, Rk45, SimError, SimSettings, Start, examples,
};

const G: f64 = 9.81;
const H0: f64 = 1.0;

/// Closed form from rest at height H0: impact k (k = 0, 1, ...) at
/// t_k = t_0 + sum_{i<k} 2 c^(i+1) v_0 / g with t_0 = sqrt(2 H0 / g), v_0 = g t_0;
/// impact velocity -c^k v_0, rebound velocity c^(k+1) v_0; accumulation at t_0 + 2 c v_0 / (g (1 - c)).
fn closed_form(c: f64, count: usize) -> Vec<(f64, f64)> {
    let t0 = (2.0 * H0 / G).sqrt();
    let v0 = G * t0;
    let mut out = Vec::new();
    let mut t = t0;
    for k in 0..count {
        let v = c.powi(k as i32) * v0;
        out.push((t, -v));
        t += 2.0 * c * v / G;
    }
    out
}

fn check_against_closed_form(exec: &Execution, c: f64, tol: f64) {
    let reference = closed_form(c, exec.events.len());
    assert!(exec.events.len() >= 8, "only {} events", exec.events.len());
    for (k, (e, (t, v))) in exec.events.iter().zip(&reference).enumerate() {
        assert!(
            ((e.t - t) / t).abs() < tol,
            "event {k}: t = {} vs closed form {t}",
            e.t
        );
        assert!(
            ((e.x_minus[1] - v) / v).abs() < tol,
            "event {k}: v- = {} vs closed form {v}",
            e.x_minus[1]
        );
        assert!(((e.x_plus[1] + c * v) / v).abs() < tol, "event {k}: v+");
        assert!(
            e.x_minus[0].abs() < 1e-12,
            "event {k} not on the guard: {}",
            e.x_minus[0]
        );
    }
}

#[test]
fn exact_flow_matches_closed_form_and_reports_zeno() {
    let c = 0.7;
    let ball = examples::bouncing_ball(G, c).unwrap();
    let t0 = (2.0 * H0 / G).sqrt();
    let t_inf = t0 + 2.0 * c * G * t0 / (G * (1.0 - c));
    let mut sim = ExactFlow::new(SimSettings::default()).unwrap();
    let none = ConstantInput::new(vec![]);
    // Before the accumulation point: no error, closed form to 1e-10.
    let t_stop = t_inf - 0.05;
    let exec = sim
        .simulate(&ball, &none, &Start::new(0, 0.0, &[H0, 0.0]), t_stop)
        .unwrap();
    check_against_closed_form(&exec, c, 1e-10);
    // Number of impacts before t_stop from the closed form.
    let expected = closed_form(c, 200)
        .iter()
        .filter(|(t, _)| *t < t_stop)
        .count();
    assert_eq!(exec.events.len(), expected);
    // Across the accumulation point: Zeno reported near t_inf, events before it still exact.
    let mut exec = Execution::new();
    let err = sim
        .simulate_into(
            &ball,
            &none,
            &Start::new(0, 0.0, &[H0, 0.0]),
            t_inf + 1.0,
            &mut exec,
        )
        .unwrap_err();
    match err {
        SimError::Zeno { t, events, .. } => {
            assert!(events >= 3);
            assert!(
                t < t_inf && t > t_inf - 1e-2,
                "Zeno at {t}, accumulation at {t_inf}"
            );
        }
        other => panic!("expected Zeno, got {other:?}"),
    }
    check_against_closed_form(&exec, c, 1e-10);
}

#[test]
fn runge_kutta_matches_closed_form_and_reports_zeno() {
    let c = 0.5;
    let ball = examples::bouncing_ball(G, c).unwrap();
    let t0 = (2.0 * H0 / G).sqrt();
    let t_inf = t0 + 2.0 * c * G * t0 / (G * (1.0 - c));
    let mut rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap();
    let none = ConstantInput::new(vec![]);
    let t_stop = t_inf - 1e-3;
    let exec = rk
        .simulate(&ball, &none, &Start::new(0, 0.0, &[H0, 0.0]), t_stop)
        .unwrap();
    check_against_closed_form(&exec, c, 1e-10);
    let expected = closed_form(c, 200)
        .iter()
        .filter(|(t, _)| *t < t_stop)
        .count();
    assert_eq!(exec.events.len(), expected);
    let mut exec = Execution::new();
    let err = rk
        .simulate_into(
            &ball,
            &none,
            &Start::new(0, 0.0, &[H0, 0.0]),
            t_inf + 1.0,
            &mut exec,
        )
        .unwrap_err();
    assert!(matches!(err, SimError::Zeno { .. }), "got {err:?}");
    check_against_closed_form(&exec, c, 1e-10);
}

#[test]
fn zeno_window_setting_is_respected() {
    // With a generous event budget the storm is still reported, as Zeno, not as a silent stall.
    let ball = examples::bouncing_ball(G, 0.8).unwrap();
    let settings = SimSettings {
        zeno_events: 5,
        zeno_window: 0.05,
        ..SimSettings::default()
    };
    let mut sim = ExactFlow::new(settings).unwrap();
    let mut exec = Execution::new();
    let err = sim
        .simulate_into(
            &ball,
            &ConstantInput::new(vec![]),
            &Start::new(0, 0.0, &[H0, 0.0]),
            100.0,
            &mut exec,
        )
        .unwrap_err();
    match err {
        SimError::Zeno { events, window, .. } => {
            assert_eq!(window, 0.05);
            assert!(events >= 3);
        }
        other => panic!("expected Zeno, got {other:?}"),
    }
    // The last recorded intervals are below the window.
    let n = exec.events.len();
    assert!(exec.events[n - 1].t - exec.events[n - 4].t < 0.05);
}
