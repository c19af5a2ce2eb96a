//! Special cases: the paper's jump, events on input knots and in the last step, smooth input
//! parameterizations (piecewise linear, cubic spline) through transitions, errors, and the
//! regressions of defects found from outside.

use hybrid_adjoint::{Adjoint, AdjointError, AdjointSettings, Gradient};
mod common;

use common::{HOPPER_X0, hopper_params};
use hopper_model::{AERIAL, HopperParams, true_system};
use hybrid_sim::{
    AffineMode, CubicSpline, Event, ExactFlow, Execution, HyperplaneGuard, InputSignal, Integrator,
    PiecewiseConstant, PiecewiseLinear, PwaHybrid, SimSettings, Start,
};
use proptest::prelude::*;

fn params() -> HopperParams {
    hopper_params(0.7)
}

fn model() -> PwaHybrid {
    true_system(&params()).unwrap()
}

fn run(sys: &PwaHybrid, input: &dyn InputSignal, mode: usize, x0: &[f64], tf: f64) -> Execution {
    ExactFlow::new(SimSettings::default())
        .unwrap()
        .simulate(sys, input, &Start::new(mode, 0.0, x0), tf)
        .unwrap()
}

/// J = w . x(tf), gradient w.r.t. (x0, theta) by the adjoint, and the execution.
fn grad(
    sys: &PwaHybrid,
    input: &dyn InputSignal,
    x0: &[f64],
    tf: f64,
    w: &[f64],
) -> (Gradient, Execution) {
    let tr = run(sys, input, AERIAL, x0, tf);
    let mut g = Gradient::default();
    Adjoint::default()
        .gradient(sys, &tr, input, w, &[], &mut g)
        .unwrap();
    (g, tr)
}

fn final_dot(exec: &Execution, w: &[f64]) -> f64 {
    let (_, x) = exec.final_state().unwrap();
    w.iter().zip(x).map(|(a, b)| a * b).sum()
}

fn cost<I: InputSignal + Clone>(
    sys: &PwaHybrid,
    input: &I,
    theta: &[f64],
    x0: &[f64],
    tf: f64,
    w: &[f64],
) -> f64 {
    let mut u = input.clone();
    u.set_params(theta);
    final_dot(&run(sys, &u, AERIAL, x0, tf), w)
}

/// A transition record with the given jump data (the rest is irrelevant to the jump).
fn event(dr: &[f64], dg: &[f64], fm: &[f64], fp: &[f64]) -> Event {
    Event {
        t: 0.0,
        mode_before: 0,
        mode_after: 0,
        guard: 0,
        x_minus: vec![0.0; fm.len()],
        x_plus: vec![0.0; fp.len()],
        u: vec![],
        f_minus: fm.to_vec(),
        f_plus: fp.to_vec(),
        guard_gradient: dg.to_vec(),
        reset_jacobian: dr.to_vec(),
        guard_residual: 0.0,
    }
}

/// The paper's Definition 4 jump, `lambda- = lambda+ DR + F-^T (lambda+ F+) / |F-|^2`, written
/// out here independently of the crate (valid where F- is orthogonal to the guard and DR is
/// the derivative of R along the guard).
fn paper_jump(lp: &[f64], dr: &[f64], fm: &[f64], fp: &[f64]) -> Vec<f64> {
    let (nm, np) = (fm.len(), fp.len());
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let coef = dot(lp, fp) / dot(fm, fm);
    (0..nm)
        .map(|j| (0..np).map(|i| lp[i] * dr[i * nm + j]).sum::<f64>() + coef * fm[j])
        .collect()
}

/// `DR (I - F- Dg / (Dg F-))`: DR restricted to the guard's tangent space along F-.
fn tangential(dr: &[f64], dg: &[f64], fm: &[f64]) -> Vec<f64> {
    let nm = dg.len();
    let np = dr.len() / nm;
    let dgf: f64 = dg.iter().zip(fm).map(|(a, b)| a * b).sum();
    let mut out = dr.to_vec();
    for i in 0..np {
        let drf: f64 = (0..nm).map(|j| dr[i * nm + j] * fm[j]).sum();
        for j in 0..nm {
            out[i * nm + j] -= drf * dg[j] / dgf;
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// Where F- is orthogonal to the guard (Dg parallel to F-), the paper's Definition 4 jump
    /// with the guard-tangential DR equals the general saltation jump, for any DR, F+, lambda+.
    #[test]
    fn paper_jump_is_the_orthogonal_special_case(v in prop::collection::vec(-2.0f64..2.0, 17), alpha in 0.3f64..3.0) {
        let fm = [v[0] + 2.5, v[1], v[2]]; // nonzero
        let dg: Vec<f64> = fm.iter().map(|x| alpha * x).collect();
        let fp = [v[3], v[4], v[5]];
        let dr: Vec<f64> = v[6..15].to_vec();
        let lp = [v[15], v[16], 0.7];
        let mut general = [0.0; 3];
        event(&dr, &dg, &fm, &fp).costate_jump(&lp, &mut general);
        let drt = tangential(&dr, &dg, &fm);
        let paper = paper_jump(&lp, &drt, &fm, &fp);
        for j in 0..3 {
            prop_assert!((general[j] - paper[j]).abs() < 1e-12 * (1.0 + general[j].abs()), "{general:?} vs {paper:?}");
        }
        // And the general jump depends on DR only through its tangential part.
        let mut general_t = [0.0; 3];
        event(&drt, &dg, &fm, &fp).costate_jump(&lp, &mut general_t);
        for j in 0..3 {
            prop_assert!((general[j] - general_t[j]).abs() < 1e-12 * (1.0 + general[j].abs()));
        }
        // The saltation matrix carries F- to F+, and lambda+ Xi is the jump.
        let xi = event(&dr, &dg, &fm, &fp).saltation();
        for i in 0..3 {
            let s: f64 = (0..3).map(|j| xi[i * 3 + j] * fm[j]).sum();
            prop_assert!((s - fp[i]).abs() < 1e-12 * (1.0 + fp[i].abs()));
        }
        for j in 0..3 {
            let s: f64 = (0..3).map(|i| lp[i] * xi[i * 3 + j]).sum();
            prop_assert!((s - general[j]).abs() < 1e-12 * (1.0 + general[j].abs()));
        }
    }
}

/// A simulated system where F is orthogonal to the guard at the transition: mode 0 moves
/// along x1 only (F = (x2, 0)), guard x1 = 1 (Dg = e1), reset (x1, c x2). The jump the
/// simulator's event produces, computed by the paper's formula with the tangential DR,
/// equals the general one; and the resulting gradient matches finite differences.
#[test]
fn paper_formula_on_a_simulated_orthogonal_crossing() {
    let mut sys = PwaHybrid::new(1);
    sys.add_mode(
        AffineMode::from_rows(
            2,
            1,
            vec![0.0, 1.0, 0.0, 0.0],
            vec![0.0, 0.0],
            vec![0.0, 0.0],
        )
        .unwrap(),
    )
    .unwrap();
    sys.add_mode(
        AffineMode::from_rows(
            2,
            1,
            vec![-0.3, 0.5, -1.0, -0.2],
            vec![0.2, 1.0],
            vec![0.1, 0.0],
        )
        .unwrap(),
    )
    .unwrap();
    sys.add_guard(
        0,
        HyperplaneGuard {
            normal: vec![-1.0, 0.0],
            offset: 1.0,
            target: 1,
            reset_matrix: vec![1.0, 0.0, 0.0, 0.6],
            reset_offset: vec![0.0, 0.0],
        },
    )
    .unwrap();
    let input = PiecewiseConstant::uniform(1, 0.0, 0.5, vec![0.3, -0.7, 1.1]).unwrap();
    let x0 = [0.2, 1.3];
    let w = [0.8, -0.4];
    let tr = run(&sys, &input, 0, &x0, 1.5);
    assert_eq!(tr.events.len(), 1);
    let e = &tr.events[0];
    assert!(
        e.f_minus[1].abs() < 1e-15,
        "F- must be along the guard normal"
    );
    let lp = [0.37, -1.2];
    let mut general = [0.0; 2];
    e.costate_jump(&lp, &mut general);
    let drt = tangential(&e.reset_jacobian, &e.guard_gradient, &e.f_minus);
    let paper = paper_jump(&lp, &drt, &e.f_minus, &e.f_plus);
    assert!((general[0] - paper[0]).abs() < 1e-13 && (general[1] - paper[1]).abs() < 1e-13);
    // with the full (non-tangential) DR the paper's formula would be wrong here: DR F- != 0
    let naive = paper_jump(&lp, &e.reset_jacobian, &e.f_minus, &e.f_plus);
    assert!((naive[0] - general[0]).abs() > 1e-3);
    let mut g = Gradient::default();
    Adjoint::default()
        .gradient(&sys, &tr, &input, &w, &[], &mut g)
        .unwrap();
    let h = 1e-6;
    for j in 0..2 {
        let (mut xp, mut xm) = (x0, x0);
        xp[j] += h;
        xm[j] -= h;
        let jp = final_dot(&run(&sys, &input, 0, &xp, 1.5), &w);
        let jm = final_dot(&run(&sys, &input, 0, &xm, 1.5), &w);
        let fd = (jp - jm) / (2.0 * h);
        assert!(
            (g.d_x0[j] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "{j}: {} vs {fd}",
            g.d_x0[j]
        );
    }
}

fn central_fd<I: InputSignal + Clone>(
    m: &PwaHybrid,
    input: &I,
    x0: &[f64],
    tf: f64,
    w: &[f64],
    h: f64,
) -> Vec<f64> {
    let th = input.params().to_vec();
    (0..th.len())
        .map(|j| {
            let (mut p, mut q) = (th.clone(), th.clone());
            p[j] += h;
            q[j] -= h;
            (cost(m, input, &p, x0, tf, w) - cost(m, input, &q, x0, tf, w)) / (2.0 * h)
        })
        .collect()
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    let scale = b.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for j in 0..a.len() {
        assert!(
            (a[j] - b[j]).abs() <= tol * scale,
            "{what} param {j}: {a:?} vs {b:?}"
        );
    }
}

/// Piecewise-linear and cubic-spline inputs (Gauss-Legendre path of the costate) through a
/// touchdown and a lift-off: adjoint = central FD.
#[test]
fn smooth_inputs_through_transitions() {
    let m = model();
    let x0 = HOPPER_X0;
    let w = [1.0, 0.01];
    let knots: Vec<f64> = (0..6).map(|k| k as f64 * 0.04).collect();
    let vals: Vec<f64> = (0..6).map(|k| 3.0 * (k as f64).sin()).collect();
    let pl = PiecewiseLinear::new(1, knots.clone(), vals.clone()).unwrap();
    let (g, tr) = grad(&m, &pl, &x0, 0.2, &w);
    assert!(tr.events.len() >= 2);
    assert_close(
        &g.d_input,
        &central_fd(&m, &pl, &x0, 0.2, &w, 1e-5),
        1e-6,
        "piecewise linear",
    );
    let mut cs = CubicSpline::new(&knots, 1).unwrap();
    cs.set_params(&vals);
    let (g, tr) = grad(&m, &cs, &x0, 0.2, &w);
    assert!(tr.events.len() >= 2);
    assert_close(
        &g.d_input,
        &central_fd(&m, &cs, &x0, 0.2, &w, 1e-5),
        1e-6,
        "cubic spline",
    );
}

/// A transition in the last input piece, 1e-3 before t_f.
#[test]
fn transition_in_the_last_step() {
    let m = model();
    let x0 = HOPPER_X0;
    let w = [1.0, 0.05];
    let input = PiecewiseConstant::uniform(1, 0.0, 0.01, vec![1.0; 10]).unwrap();
    let (_, tr) = grad(&m, &input, &x0, 0.5, &w);
    let te = tr.events[0].t;
    let tf = te + 1e-3;
    let input = PiecewiseConstant::uniform(
        1,
        0.0,
        tf / 10.0,
        (0..10).map(|k| 1.0 + 0.1 * k as f64).collect(),
    )
    .unwrap();
    let (g, tr) = grad(&m, &input, &x0, tf, &w);
    assert_eq!(tr.events.len(), 1);
    assert!(tr.events[0].t > 0.9 * tf && tf - tr.events[0].t < 2e-3);
    assert_close(
        &g.d_input,
        &central_fd(&m, &input, &x0, tf, &w, 1e-6),
        1e-6,
        "last step",
    );
}

/// A touchdown exactly on an input knot. With a continuous (piecewise-linear) input the cost
/// is differentiable there and the adjoint equals central FD. With a piecewise-constant input
/// only one-sided derivatives exist; the adjoint (built with the input value the simulator
/// recorded at the event) equals, for every parameter, one of the two one-sided FDs, and
/// reports the event in `events_on_knots`.
#[test]
fn event_exactly_on_an_input_knot() {
    let p = params();
    let m = model();
    let tk = 0.05;
    let (u0, v0) = (2.0, -300.0);
    let a = p.input_gain() * u0 - 1000.0 * p.gravity;
    let h0 = p.rest_length_mm - v0 * tk - 0.5 * a * tk * tk;
    let x0 = [h0, v0];
    let w = [1.0, 0.02];
    let pc = PiecewiseConstant::new(1, vec![0.0, tk, 0.1], vec![u0, -4.0, 3.0]).unwrap();
    let (g, tr) = grad(&m, &pc, &x0, 0.15, &w);
    assert!(
        (tr.events[0].t - tk).abs() < 1e-12,
        "event at {} not on the knot",
        tr.events[0].t
    );
    assert_eq!(g.events_on_knots, 1);
    let th = pc.params().to_vec();
    let h = 1e-6;
    let mut kink = 0.0f64;
    for j in 0..th.len() {
        let f = |s: f64| {
            let mut t = th.clone();
            t[j] += s;
            cost(&m, &pc, &t, &x0, 0.15, &w)
        };
        let f0 = f(0.0);
        let fwd = (-3.0 * f0 + 4.0 * f(h) - f(2.0 * h)) / (2.0 * h);
        let bwd = (3.0 * f0 - 4.0 * f(-h) + f(-2.0 * h)) / (2.0 * h);
        let scale = fwd.abs().max(bwd.abs()).max(1e-9);
        let ok =
            (g.d_input[j] - fwd).abs() < 1e-6 * scale || (g.d_input[j] - bwd).abs() < 1e-6 * scale;
        assert!(
            ok,
            "param {j}: adjoint {} forward {fwd} backward {bwd}",
            g.d_input[j]
        );
        kink = kink.max((fwd - bwd).abs() / scale);
    }
    assert!(
        kink > 1e-3,
        "the one-sided derivatives should differ at the knot ({kink})"
    );
    // continuous input: the value at the knot is u0 from both sides
    let pl = PiecewiseLinear::new(1, vec![0.0, tk, 0.1], vec![u0, u0, 3.0]).unwrap();
    let (g, tr) = grad(&m, &pl, &x0, 0.15, &w);
    assert!((tr.events[0].t - tk).abs() < 1e-12);
    assert_close(
        &g.d_input,
        &central_fd(&m, &pl, &x0, 0.15, &w, 1e-6),
        1e-6,
        "knot, continuous input",
    );
}

/// Inconsistent data is an error naming the problem, not a panic.
#[test]
fn inconsistent_data_is_reported() {
    let m = model();
    let input = PiecewiseConstant::uniform(1, 0.0, 0.05, vec![1.0; 4]).unwrap();
    let (_, mut tr) = grad(&m, &input, &HOPPER_X0, 0.2, &[1.0, 0.0]);
    let mut g = Gradient::default();
    let mut adj = Adjoint::default();
    let e = adj
        .gradient(&m, &tr, &input, &[1.0], &[], &mut g)
        .unwrap_err();
    assert!(e.to_string().contains("final_gradient"), "{e}");
    let mut bad = tr.clone();
    bad.events[0].mode_before = 1 - bad.events[0].mode_before;
    let e = adj
        .gradient(&m, &bad, &input, &[1.0, 0.0], &[], &mut g)
        .unwrap_err();
    assert!(
        matches!(e, AdjointError::InvalidInput { .. }) && e.to_string().contains("event 0"),
        "{e}"
    );
    tr.events[0].f_minus = vec![0.0, 1.0]; // tangent to the guard h = l
    let e = adj
        .gradient(&m, &tr, &input, &[1.0, 0.0], &[], &mut g)
        .unwrap_err();
    assert!(matches!(e, AdjointError::Tangency { event: 0, .. }), "{e}");
    let zero = AdjointSettings {
        step_norm: 0.0,
        ..AdjointSettings::default()
    };
    assert!(Adjoint::new(zero).is_err());
}

/// A ball in the plane `(h, v, x, vx)` under gravity 9.81 with a floor `h >= 0` (reset
/// `v+ = -0.8 v-`) and a wall `10 - x >= 0` (reset `vx+ = -0.9 vx-`).
fn ball_floor_wall() -> PwaHybrid {
    let mut a = vec![0.0; 16];
    a[1] = 1.0;
    a[11] = 1.0;
    let mut sys = PwaHybrid::new(0);
    sys.add_mode(AffineMode::from_rows(4, 0, a, vec![], vec![0.0, -9.81, 0.0, 0.0]).unwrap())
        .unwrap();
    for (normal, offset, k, c) in [
        ([1.0, 0.0, 0.0, 0.0], 0.0, 1, -0.8),
        ([0.0, 0.0, -1.0, 0.0], 10.0, 3, -0.9),
    ] {
        let mut m = vec![0.0; 16];
        for i in 0..4 {
            m[i * 5] = if i == k { c } else { 1.0 };
        }
        let guard = HyperplaneGuard {
            normal: normal.to_vec(),
            offset,
            target: 0,
            reset_matrix: m,
            reset_offset: vec![0.0; 4],
        };
        sys.add_guard(0, guard).unwrap();
    }
    sys
}

/// Regression: the wall is hit a few ulps before t_end (x = 1e-14 + 2 t = 10 at t = 5 - 5e-15),
/// so the last Rk45 segment has no dense steps, and the system-parameter gradient used to
/// panic in `Segment::eval`. Now d h(5) / d(gravity, h0) matches central differences of the
/// exact flow (the vertical motion does not see the wall).
#[test]
fn system_parameters_through_a_segment_without_dense_steps() {
    use hybrid_adjoint::{AffineEntry, AffineParams, ParamAugmented};
    use hybrid_sim::{ConstantInput, Rk45};
    let model =
        AffineParams::new(ball_floor_wall(), vec![AffineEntry::C { mode: 0, row: 1 }]).unwrap();
    let aug = ParamAugmented::new(model.clone());
    let none = ConstantInput::new(vec![]);
    let x0 = [50.0, 0.0, 1e-14, 2.0];
    let xa = aug.initial_state(&x0, &[-9.81]).unwrap();
    let exec = Rk45::new(SimSettings::with_tolerances(1e-12, 1e-14))
        .unwrap()
        .simulate(&aug, &none, &Start::new(0, 0.0, &xa), 5.0)
        .unwrap();
    assert!(5.0 - exec.events.last().unwrap().t < 1e-13);
    let mut g = Gradient::default();
    let fine = AdjointSettings {
        step_norm: 0.01,
        ..AdjointSettings::default()
    };
    Adjoint::new(fine)
        .unwrap()
        .gradient(&aug, &exec, &none, &[1.0, 0.0, 0.0, 0.0], &[], &mut g)
        .unwrap();
    let height = |c: f64, h0: f64| {
        let sys = model.system_at(&[c]).unwrap();
        let e = run(&sys, &none, 0, &[h0, 0.0, 1e-14, 2.0], 5.0);
        e.final_state().unwrap().1[0]
    };
    let h = 1e-6;
    let fd_c = (height(-9.81 + h, 50.0) - height(-9.81 - h, 50.0)) / (2.0 * h);
    let fd_h = (height(-9.81, 50.0 + h) - height(-9.81, 50.0 - h)) / (2.0 * h);
    assert!(
        (g.d_system[0] - fd_c).abs() < 1e-6 * fd_c.abs(),
        "{} vs {fd_c}",
        g.d_system[0]
    );
    assert!(
        (g.d_x0[0] - fd_h).abs() < 1e-6 * fd_h.abs(),
        "{} vs {fd_h}",
        g.d_x0[0]
    );
}

/// Regression: an execution that passes within 1e-15 of a guard without crossing it gave a
/// finite gradient and no sign that the cost is not differentiable there. The gradient now
/// counts the graze; a clear miss counts none.
#[test]
fn grazes_are_counted_with_the_gradient() {
    for (gap, want) in [(1e-15, 1), (1e-6, 0)] {
        // h'' = -2 + u from (0, 2): apex h = 1 at t = 1 for u = 0; ceiling 1 + gap - h >= 0.
        let mut sys = PwaHybrid::new(1);
        sys.add_mode(
            AffineMode::from_rows(
                2,
                1,
                vec![0.0, 1.0, 0.0, 0.0],
                vec![0.0, 1.0],
                vec![0.0, -2.0],
            )
            .unwrap(),
        )
        .unwrap();
        sys.add_guard(
            0,
            HyperplaneGuard::identity_reset(vec![-1.0, 0.0], 1.0 + gap, 0),
        )
        .unwrap();
        let input = PiecewiseConstant::uniform(1, 0.0, 0.5, vec![0.0; 4]).unwrap();
        let tr = run(&sys, &input, 0, &[0.0, 2.0], 2.0);
        assert!(tr.events.is_empty());
        let mut g = Gradient::default();
        Adjoint::default()
            .gradient(&sys, &tr, &input, &[1.0, 0.0], &[], &mut g)
            .unwrap();
        assert_eq!(g.grazes, want, "gap {gap:e}");
    }
}
