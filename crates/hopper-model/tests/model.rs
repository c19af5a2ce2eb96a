//! The true hopper against closed forms.

use hopper_model::{AERIAL, GROUND, HopperParams, true_system};
use hybrid_sim::{ConstantInput, ExactFlow, Integrator, SimSettings, Start};

#[test]
fn ground_mode_oscillates_at_the_natural_frequency() {
    // Undamped: h(t) = h_eq - a cos(omega t) with omega = 2 pi 11.2 as long as h stays below l.
    let p = HopperParams {
        damping_ratio: 0.0,
        ..HopperParams::default()
    };
    let sys = true_system(&p).unwrap();
    let w = 2.0 * std::f64::consts::PI * 11.2;
    let heq = p.rest_length_mm - 9810.0 / (w * w);
    let a = 0.5;
    let mut sim = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = sim
        .simulate(
            &sys,
            &ConstantInput::new(vec![0.0]),
            &Start::new(GROUND, 0.0, &[heq - a, 0.0]),
            0.3,
        )
        .unwrap();
    assert!(exec.events.is_empty(), "stays on the ground");
    for k in 0..=30 {
        let t = k as f64 * 0.01;
        let (m, x) = exec.state_at(t).unwrap();
        assert_eq!(m, GROUND);
        assert!((x[0] - (heq - a * (w * t).cos())).abs() < 1e-9, "t = {t}");
        assert!((x[1] - a * w * (w * t).sin()).abs() < 1e-7, "t = {t}");
    }
}

#[test]
fn damped_ground_mode_matches_the_closed_form() {
    let p = HopperParams::default();
    let sys = true_system(&p).unwrap();
    let (w, z) = (p.omega(), p.damping_ratio);
    let wd = w * (1.0 - z * z).sqrt();
    // Constant force F shifts the equilibrium by 1000 F / (m w^2).
    let f = 2.0;
    let heq = p.static_height_mm() + 1000.0 * f / (p.mass_kg * w * w);
    let a = 0.8;
    let mut sim = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = sim
        .simulate(
            &sys,
            &ConstantInput::new(vec![f]),
            &Start::new(GROUND, 0.0, &[heq - a, 0.0]),
            0.2,
        )
        .unwrap();
    assert!(exec.events.is_empty());
    for k in 0..=20 {
        let t = k as f64 * 0.01;
        let e = (-z * w * t).exp();
        let d = -a * e * ((wd * t).cos() + z * w / wd * (wd * t).sin());
        let (_, x) = exec.state_at(t).unwrap();
        assert!(
            (x[0] - (heq + d)).abs() < 1e-9,
            "t = {t}: {} vs {}",
            x[0],
            heq + d
        );
    }
}

#[test]
fn free_flight_is_a_parabola_and_lands_at_the_rest_length() {
    let p = HopperParams {
        restitution: 0.6,
        ..HopperParams::default()
    };
    let sys = true_system(&p).unwrap();
    let (h0, v0, f) = (20.0, 150.0, 3.0);
    let acc = 1000.0 * f / p.mass_kg - 1000.0 * p.gravity;
    let mut sim = ExactFlow::new(SimSettings::default()).unwrap();
    let exec = sim
        .simulate(
            &sys,
            &ConstantInput::new(vec![f]),
            &Start::new(AERIAL, 0.0, &[h0, v0]),
            0.5,
        )
        .unwrap();
    // Landing: h0 + v0 t + acc t^2 / 2 = l, the later root.
    let l = p.rest_length_mm;
    let t_land = (-v0 - (v0 * v0 - 2.0 * acc * (h0 - l)).sqrt()) / acc;
    let ev = &exec.events[0];
    assert_eq!((ev.mode_before, ev.mode_after), (AERIAL, GROUND));
    assert!((ev.t - t_land).abs() < 1e-12, "{} vs {t_land}", ev.t);
    for k in 0..10 {
        let t = t_land * k as f64 / 10.0;
        let (_, x) = exec.state_at(t).unwrap();
        assert!((x[0] - (h0 + v0 * t + 0.5 * acc * t * t)).abs() < 1e-9);
        assert!((x[1] - (v0 + acc * t)).abs() < 1e-7);
    }
    // Restitution on the velocity, height continuous.
    assert!((ev.x_plus[1] - 0.6 * ev.x_minus[1]).abs() < 1e-12);
    assert!((ev.x_plus[0] - l).abs() < 1e-9);
    assert!(ev.x_minus[1] < 0.0);
}

#[test]
fn invalid_parameters_are_named() {
    let p = HopperParams {
        restitution: 1.5,
        ..HopperParams::default()
    };
    let e = true_system(&p).unwrap_err().to_string();
    assert!(e.contains("restitution"), "{e}");
    let p = HopperParams {
        mass_kg: -1.0,
        ..HopperParams::default()
    };
    assert!(true_system(&p).unwrap_err().to_string().contains("mass_kg"));
}
