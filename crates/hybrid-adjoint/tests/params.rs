//! System-parameter gradients (Section 3.3, parameters appended to the state) and continuous
//! running costs (footnote 1, an extra state z), checked against closed forms and central
//! finite differences through hybrid-sim simulations.

use hybrid_adjoint::{
    Adjoint, AdjointSettings, AffineEntry, AffineParams, DiagonalQuadratic, Gradient, LinearParam,
    ParamAugmented, ParametricModel, PointCost, WithRunningCost,
};
mod common;

use common::{HOPPER_X0, hopper_params};
use hopper_model::{AERIAL, GROUND, HopperParams, true_system};
use hybrid_sim::{
    AffineMode, ConstantInput, ExactFlow, InputSignal, Integrator, PiecewiseConstant, PwaHybrid,
    Rk45, SimSettings, Start,
};
use proptest::prelude::*;

fn tight() -> SimSettings {
    SimSettings::with_tolerances(1e-12, 1e-14)
}

fn hopper_input() -> PiecewiseConstant {
    PiecewiseConstant::uniform(
        1,
        0.0,
        0.02,
        (0..10).map(|k| 3.0 * (k as f64).cos()).collect(),
    )
    .unwrap()
}

fn scalar_system(a: f64) -> PwaHybrid {
    let mut s = PwaHybrid::new(0);
    s.add_mode(AffineMode::from_rows(1, 0, vec![a], vec![], vec![0.0]).unwrap())
        .unwrap();
    s
}

/// Backward steps with `h ||D_x F||_1 <= 0.01`: RK4 local error ~1e-12 relative.
fn fine() -> Adjoint {
    Adjoint::new(AdjointSettings {
        step_norm: 0.01,
        ..AdjointSettings::default()
    })
    .unwrap()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-300)
}

/// Hopper: d(final height)/d(ground stiffness entry, ground damping entry, ground c entry,
/// touchdown and lift-off guard offsets) by the augmented costate vs central differences of
/// hybrid-sim's exact flow of the perturbed plain system.
#[test]
fn hopper_system_parameters_match_fd_of_exact_flow() {
    let base = true_system(&hopper_params(0.7)).unwrap();
    let entries = vec![
        AffineEntry::A {
            mode: GROUND,
            row: 1,
            col: 0,
        },
        AffineEntry::A {
            mode: GROUND,
            row: 1,
            col: 1,
        },
        AffineEntry::C {
            mode: GROUND,
            row: 1,
        },
        AffineEntry::B {
            mode: AERIAL,
            row: 1,
            col: 0,
        },
        AffineEntry::GuardOffset {
            mode: AERIAL,
            guard: 0,
        },
        AffineEntry::GuardOffset {
            mode: GROUND,
            guard: 0,
        },
    ];
    let model = AffineParams::new(base, entries).unwrap();
    let theta = model.theta0();
    let input = hopper_input();
    let (x0, tf) = (HOPPER_X0, 0.2);
    let aug = ParamAugmented::new(model.clone());
    let exec = Rk45::new(tight())
        .unwrap()
        .simulate(
            &aug,
            &input,
            &Start::new(AERIAL, 0.0, &aug.initial_state(&x0, &theta).unwrap()),
            tf,
        )
        .unwrap();
    assert!(exec.events.len() >= 2, "{} transitions", exec.events.len());
    let mut g = Gradient::default();
    fine()
        .gradient(&aug, &exec, &input, &[1.0, 0.0], &[], &mut g)
        .unwrap();
    let height = |th: &[f64], x0: &[f64]| {
        let sys = model.system_at(th).unwrap();
        // A perturbed guard offset moves one guard but not the other: tolerate the
        // resulting 1e-6 gap between the two domains.
        let settings = SimSettings {
            domain_tol: 1e-4,
            ..SimSettings::default()
        };
        let e = ExactFlow::new(settings)
            .unwrap()
            .simulate(&sys, &input, &Start::new(AERIAL, 0.0, x0), tf)
            .unwrap();
        assert_eq!(e.events.len(), exec.events.len());
        e.segments.last().unwrap().x_end[0]
    };
    for k in 0..theta.len() {
        let h = 1e-5 * theta[k].abs().max(1e-2);
        let (mut a, mut b) = (theta.clone(), theta.clone());
        a[k] += h;
        b[k] -= h;
        let fd = (height(&a, &x0) - height(&b, &x0)) / (2.0 * h);
        eprintln!("theta {k}: adjoint {:.12e} fd {fd:.12e}", g.d_system[k]);
        assert!(
            close(g.d_system[k], fd, 1e-6),
            "theta {k}: {} vs {fd}",
            g.d_system[k]
        );
    }
    for j in 0..2 {
        let h = 1e-5 * x0[j].abs();
        let (mut a, mut b) = (x0, x0);
        a[j] += h;
        b[j] -= h;
        let fd = (height(&theta, &a) - height(&theta, &b)) / (2.0 * h);
        assert!(close(g.d_x0[j], fd, 1e-6), "x0 {j}: {} vs {fd}", g.d_x0[j]);
    }
    assert_eq!(g.d_input.len(), input.n_params());
}

/// Hopper running cost `int h^2 + w v^2 + rho u^2` over a window with a touchdown and a
/// lift-off: gradient in x0 and the piecewise-constant input values vs central differences of
/// the simulated integral. `w = 0` is the brief's cost; `w > 0` makes `L` jump at the
/// touchdown reset (restitution 0.7), exercising the `(L+ - L-)` term.
#[test]
fn hopper_running_cost_matches_fd() {
    let input = hopper_input();
    let (x0, tf) = (HOPPER_X0, 0.2);
    let rho = 1e-3;
    for w in [0.0, 0.05] {
        let cost = DiagonalQuadratic {
            state_weights: vec![1.0, w],
            input_weights: vec![rho],
        };
        let sys =
            WithRunningCost::quadratic(true_system(&hopper_params(0.7)).unwrap(), cost).unwrap();
        let mut rk = Rk45::new(tight()).unwrap();
        let exec = rk
            .simulate(
                &sys,
                &input,
                &Start::new(AERIAL, 0.0, &sys.initial_state(&x0)),
                tf,
            )
            .unwrap();
        assert!(exec.events.len() >= 2, "{} transitions", exec.events.len());
        let mut g = Gradient::default();
        fine()
            .gradient(
                &sys,
                &exec,
                &input,
                &sys.final_gradient(&[0.0, 0.0]),
                &[],
                &mut g,
            )
            .unwrap();
        let j0 = sys.integral(&exec);
        assert!(j0 > 0.0);
        let mut integral = |th: &[f64], x0: &[f64]| {
            let mut u = input.clone();
            u.set_params(th);
            let e = rk
                .simulate(
                    &sys,
                    &u,
                    &Start::new(AERIAL, 0.0, &sys.initial_state(x0)),
                    tf,
                )
                .unwrap();
            assert_eq!(e.events.len(), exec.events.len());
            sys.integral(&e)
        };
        let th = input.params().to_vec();
        for k in 0..th.len() {
            let h = 1e-4;
            let (mut a, mut b) = (th.clone(), th.clone());
            a[k] += h;
            b[k] -= h;
            let fd = (integral(&a, &x0) - integral(&b, &x0)) / (2.0 * h);
            eprintln!(
                "w {w} theta {k}: adjoint {:.12e} fd {fd:.12e}",
                g.d_input[k]
            );
            assert!(
                close(g.d_input[k], fd, 1e-6),
                "w {w} theta {k}: {} vs {fd}",
                g.d_input[k]
            );
        }
        for j in 0..2 {
            let h = 1e-5 * x0[j].abs();
            let (mut a, mut b) = (x0, x0);
            a[j] += h;
            b[j] -= h;
            let fd = (integral(&th, &a) - integral(&th, &b)) / (2.0 * h);
            eprintln!("w {w} x0 {j}: adjoint {:.12e} fd {fd:.12e}", g.d_x0[j]);
            assert!(
                close(g.d_x0[j], fd, 1e-6),
                "w {w} x0 {j}: {} vs {fd}",
                g.d_x0[j]
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// `x' = a x`, `J = x(T)`: `dJ/da = T x0 e^{aT}`, `dJ/dx0 = e^{aT}`; and the running cost
    /// `int_0^T x^2 = x0^2 (e^{2aT} - 1) / (2a)` with its derivatives in `x0` and `a`, on the
    /// parameter-augmented system wrapped with a running cost.
    #[test]
    fn scalar_linear_mode_closed_forms(a in -2.0f64..2.0, x0 in 0.2f64..2.0, t_end in 0.3f64..1.5) {
        prop_assume!(a.abs() > 1e-2);
        let model = AffineParams::new(scalar_system(a), vec![AffineEntry::A { mode: 0, row: 0, col: 0 }]).unwrap();
        let aug = ParamAugmented::new(model);
        let none = ConstantInput::new(vec![]);
        let mut rk = Rk45::new(SimSettings { max_step: Some(t_end / 64.0), ..tight() }).unwrap();
        let xa = aug.initial_state(&[x0], &[a]).unwrap();
        let exec = rk.simulate(&aug, &none, &Start::new(0, 0.0, &xa), t_end).unwrap();
        let mut g = Gradient::default();
        fine().gradient(&aug, &exec, &none, &[1.0], &[], &mut g).unwrap();
        let e = (a * t_end).exp();
        prop_assert!(close(g.d_system[0], t_end * x0 * e, 1e-8), "{} vs {}", g.d_system[0], t_end * x0 * e);
        prop_assert!(close(g.d_x0[0], e, 1e-8));

        let sys = WithRunningCost::quadratic(aug, DiagonalQuadratic { state_weights: vec![1.0], input_weights: vec![] }).unwrap();
        let exec = rk.simulate(&sys, &none, &Start::new(0, 0.0, &sys.initial_state(&xa)), t_end).unwrap();
        let mut gc = Gradient::default();
        fine().gradient(&sys, &exec, &none, &sys.final_gradient(&[0.0, 0.0]), &[], &mut gc).unwrap();
        let j = sys.integral(&exec);
        let e2 = (2.0 * a * t_end).exp();
        let jc = x0 * x0 * (e2 - 1.0) / (2.0 * a);
        let dx0 = x0 * (e2 - 1.0) / a;
        let da = x0 * x0 * (t_end * e2 / a - (e2 - 1.0) / (2.0 * a * a));
        prop_assert!(close(j, jc, 1e-8), "{j} vs {jc}");
        prop_assert!(close(gc.d_x0[0], dx0, 1e-8), "{} vs {dx0}", gc.d_x0[0]);
        // The state is (x, z, a): the parameter stays last, its gradient in d_system.
        prop_assert!(close(gc.d_system[0], da, 1e-7), "{} vs {da}", gc.d_system[0]);
        prop_assert_eq!(gc.d_x0.len(), 2);
    }
}

/// Bad entries are rejected with the entry named.
#[test]
fn affine_params_reject_bad_entries() {
    let base = true_system(&hopper_params(0.7)).unwrap();
    for bad in [
        AffineEntry::A {
            mode: 2,
            row: 0,
            col: 0,
        },
        AffineEntry::A {
            mode: 0,
            row: 2,
            col: 0,
        },
        AffineEntry::B {
            mode: 0,
            row: 0,
            col: 1,
        },
        AffineEntry::GuardOffset { mode: 1, guard: 1 },
    ] {
        let err = AffineParams::new(base.clone(), vec![bad]).unwrap_err();
        assert!(err.to_string().contains("entry 0"), "{err}");
    }
    let reset = AffineEntry::ResetMatrix {
        mode: 0,
        guard: 0,
        row: 2,
        col: 0,
    };
    assert!(AffineParams::new(base.clone(), vec![reset]).is_err());
    let nan = LinearParam {
        value: 1.0,
        terms: vec![(AffineEntry::C { mode: 0, row: 0 }, f64::NAN)],
    };
    let err = AffineParams::linear(base.clone(), vec![nan]).unwrap_err();
    assert!(err.to_string().contains("parameter 0, entry 0"), "{err}");
    let dup = AffineEntry::C { mode: 1, row: 0 };
    assert!(AffineParams::new(base.clone(), vec![dup, dup]).is_err());
    let cost = DiagonalQuadratic {
        state_weights: vec![1.0; 3],
        input_weights: vec![0.0],
    };
    assert!(WithRunningCost::quadratic(base, cost).is_err());
}

/// A nonlinear ball through the general [`ParametricModel`] route: `theta = (drag d,
/// restitution e, floor f)`, `v' = u - 9.81 - d v^3`, guard `h - f` (depends on theta), reset
/// `(h, -e v)` (depends on theta).
struct DragBall;

impl ParametricModel for DragBall {
    fn n_modes(&self) -> usize {
        1
    }
    fn state_dim(&self, _mode: usize) -> usize {
        2
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn n_params(&self) -> usize {
        3
    }
    fn vector_field(&self, _m: usize, _t: f64, x: &[f64], th: &[f64], u: &[f64], dx: &mut [f64]) {
        dx[0] = x[1];
        dx[1] = u[0] - 9.81 - th[0] * x[1].powi(3);
    }
    fn jacobian(&self, _m: usize, _t: f64, x: &[f64], th: &[f64], _u: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        out[1] = 1.0;
        out[5 + 1] = -3.0 * th[0] * x[1] * x[1];
        out[5 + 2] = -x[1].powi(3);
    }
    fn jacobian_u(&self, _m: usize, _t: f64, _x: &[f64], _th: &[f64], _u: &[f64], out: &mut [f64]) {
        out[0] = 0.0;
        out[1] = 1.0;
    }
    fn n_guards(&self, _mode: usize) -> usize {
        1
    }
    fn guard(&self, _m: usize, _g: usize, x: &[f64], th: &[f64]) -> f64 {
        x[0] - th[2]
    }
    fn guard_gradient(&self, _m: usize, _g: usize, _x: &[f64], _th: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&[1.0, 0.0, 0.0, 0.0, -1.0]);
    }
    fn guard_target(&self, _m: usize, _g: usize) -> usize {
        0
    }
    fn reset(&self, _m: usize, _g: usize, x: &[f64], th: &[f64], out: &mut [f64]) {
        out[0] = x[0];
        out[1] = -th[1] * x[1];
    }
    fn reset_jacobian(&self, _m: usize, _g: usize, x: &[f64], th: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        out[0] = 1.0;
        out[5 + 1] = -th[1];
        out[5 + 3] = -x[1];
    }
}

/// General route with theta-dependent vector field, guard and reset: gradient vs central
/// differences of Rk45 simulations over a window with several bounces.
#[test]
fn nonlinear_parametric_model_matches_fd() {
    let aug = ParamAugmented::new(DragBall);
    let input =
        PiecewiseConstant::uniform(1, 0.0, 0.25, vec![1.0, -2.0, 3.0, 0.5, 2.0, -1.0]).unwrap();
    let theta = [0.2, 0.8, 0.1];
    let (x0, tf) = ([1.0, 0.0], 1.5);
    let dphi = [1.0, 0.1];
    let mut rk = Rk45::new(tight()).unwrap();
    let exec = rk
        .simulate(
            &aug,
            &input,
            &Start::new(0, 0.0, &aug.initial_state(&x0, &theta).unwrap()),
            tf,
        )
        .unwrap();
    assert!(exec.events.len() >= 2, "{} bounces", exec.events.len());
    let mut g = Gradient::default();
    fine()
        .gradient(&aug, &exec, &input, &dphi, &[], &mut g)
        .unwrap();
    let mut cost = |th: &[f64]| {
        let e = rk
            .simulate(
                &aug,
                &input,
                &Start::new(0, 0.0, &aug.initial_state(&x0, th).unwrap()),
                tf,
            )
            .unwrap();
        assert_eq!(e.events.len(), exec.events.len());
        let xf = &e.segments.last().unwrap().x_end;
        dphi[0] * xf[0] + dphi[1] * xf[1]
    };
    for k in 0..3 {
        let h = 1e-5;
        let (mut a, mut b) = (theta, theta);
        a[k] += h;
        b[k] -= h;
        let fd = (cost(&a) - cost(&b)) / (2.0 * h);
        eprintln!(
            "ball theta {k}: adjoint {:.12e} fd {fd:.12e}",
            g.d_system[k]
        );
        assert!(
            close(g.d_system[k], fd, 1e-6),
            "theta {k}: {} vs {fd}",
            g.d_system[k]
        );
    }
}

/// The hopper's physical parameters `(f, zeta, l, c, g)` (natural frequency in Hz, damping
/// ratio, leg length in mm, restitution, gravity in m/s^2) as [`LinearParam`]s of the entries
/// of `true_system` (`A = [[0, 1], [-w^2, -2 zeta w]]`, `c = -1000 g + w^2 l` on the ground,
/// `-1000 g` in the air, `w = 2 pi f`): coefficients are the derivatives at `p`.
fn physical_params(p: &HopperParams) -> Vec<LinearParam> {
    let (w, pi, l) = (p.omega(), std::f64::consts::PI, p.rest_length_mm);
    let a = |mode, row, col| AffineEntry::A { mode, row, col };
    let c = |mode, row| AffineEntry::C { mode, row };
    vec![
        LinearParam {
            value: p.natural_frequency_hz,
            terms: vec![
                (a(GROUND, 1, 0), -4.0 * pi * w),
                (a(GROUND, 1, 1), -4.0 * pi * p.damping_ratio),
                (c(GROUND, 1), 4.0 * pi * w * l),
            ],
        },
        LinearParam {
            value: p.damping_ratio,
            terms: vec![(a(GROUND, 1, 1), -2.0 * w)],
        },
        LinearParam {
            value: l,
            terms: vec![
                (c(GROUND, 1), w * w),
                (
                    AffineEntry::GuardOffset {
                        mode: AERIAL,
                        guard: 0,
                    },
                    -1.0,
                ),
                (
                    AffineEntry::GuardOffset {
                        mode: GROUND,
                        guard: 0,
                    },
                    1.0,
                ),
            ],
        },
        LinearParam {
            value: p.restitution,
            terms: vec![(
                AffineEntry::ResetMatrix {
                    mode: AERIAL,
                    guard: 0,
                    row: 1,
                    col: 1,
                },
                1.0,
            )],
        },
        LinearParam {
            value: p.gravity,
            terms: vec![(c(AERIAL, 1), -1000.0), (c(GROUND, 1), -1000.0)],
        },
    ]
}

/// The hopper at physical parameters `theta = (f, zeta, l, c, g)`.
fn hopper_at(p: &HopperParams, th: &[f64]) -> PwaHybrid {
    let q = HopperParams {
        natural_frequency_hz: th[0],
        damping_ratio: th[1],
        rest_length_mm: th[2],
        restitution: th[3],
        gravity: th[4],
        ..p.clone()
    };
    true_system(&q).unwrap()
}

/// Hopper physical parameters through [`AffineParams::linear`]: `theta = (f, zeta, l, c, g)`,
/// each entering `A`, `c`, the guard offsets and the touchdown reset of `true_system`.
/// d(final height)/dtheta vs central differences of the exact flow of `true_system(params +-
/// h)` (an independent build of the perturbed system).
#[test]
fn hopper_physical_parameters_match_fd_of_perturbed_hopper() {
    let p = hopper_params(0.7);
    let params = physical_params(&p);
    let model = AffineParams::linear(true_system(&p).unwrap(), params).unwrap();
    let theta = model.theta0();
    let input = hopper_input();
    let (x0, tf) = (HOPPER_X0, 0.2);
    let aug = ParamAugmented::new(model);
    let exec = Rk45::new(tight())
        .unwrap()
        .simulate(
            &aug,
            &input,
            &Start::new(AERIAL, 0.0, &aug.initial_state(&x0, &theta).unwrap()),
            tf,
        )
        .unwrap();
    assert!(exec.events.len() >= 2, "{} transitions", exec.events.len());
    let mut g = Gradient::default();
    fine()
        .gradient(&aug, &exec, &input, &[1.0, 0.0], &[], &mut g)
        .unwrap();
    let height = |th: &[f64]| {
        let sys = hopper_at(&p, th);
        let e = ExactFlow::new(SimSettings::default())
            .unwrap()
            .simulate(&sys, &input, &Start::new(AERIAL, 0.0, &x0), tf)
            .unwrap();
        assert_eq!(e.events.len(), exec.events.len());
        e.segments.last().unwrap().x_end[0]
    };
    for k in 0..theta.len() {
        let h = 1e-5 * theta[k].abs();
        let (mut a, mut b) = (theta.clone(), theta.clone());
        a[k] += h;
        b[k] -= h;
        let fd = (height(&a) - height(&b)) / (2.0 * h);
        eprintln!("physical {k}: adjoint {:.12e} fd {fd:.12e}", g.d_system[k]);
        assert!(
            close(g.d_system[k], fd, 1e-6),
            "theta {k}: {} vs {fd}",
            g.d_system[k]
        );
    }
}

/// Point costs at sample times in system parameters: `J = sum_k (h(t_k) - 100)^2` (mm) over 21
/// samples of a window with a touchdown and a lift-off (a sample on each side of them), by
/// the augmented costate with `PointCost`s, against central differences of the exact flow of
/// the perturbed hopper sampled by `state_at`.
#[test]
fn point_costs_in_system_parameters_match_fd() {
    let p = hopper_params(0.7);
    let model = AffineParams::linear(true_system(&p).unwrap(), physical_params(&p)).unwrap();
    let theta = model.theta0();
    let input = hopper_input();
    let (x0, tf) = (HOPPER_X0, 0.2);
    let times: Vec<f64> = (0..=20).map(|k| k as f64 * 0.01).collect();
    let aug = ParamAugmented::new(model);
    let xa = aug.initial_state(&x0, &theta).unwrap();
    let exec = Rk45::new(tight())
        .unwrap()
        .simulate(&aug, &input, &Start::new(AERIAL, 0.0, &xa), tf)
        .unwrap();
    assert!(exec.events.len() >= 2, "{} transitions", exec.events.len());
    let points: Vec<PointCost> = times
        .iter()
        .map(|&t| {
            let (_, x) = exec.state_at(t).unwrap();
            PointCost {
                t,
                dl_dx: vec![2.0 * (x[0] - 100.0), 0.0],
                dl_du: vec![],
            }
        })
        .collect();
    let mut g = Gradient::default();
    fine()
        .gradient(&aug, &exec, &input, &[0.0, 0.0], &points, &mut g)
        .unwrap();
    let cost = |th: &[f64]| {
        let e = ExactFlow::new(SimSettings::default())
            .unwrap()
            .simulate(
                &hopper_at(&p, th),
                &input,
                &Start::new(AERIAL, 0.0, &x0),
                tf,
            )
            .unwrap();
        assert_eq!(e.events.len(), exec.events.len());
        times
            .iter()
            .map(|&t| (e.state_at(t).unwrap().1[0] - 100.0).powi(2))
            .sum::<f64>()
    };
    for k in 0..theta.len() {
        let h = 1e-5 * theta[k].abs();
        let (mut a, mut b) = (theta.clone(), theta.clone());
        a[k] += h;
        b[k] -= h;
        let fd = (cost(&a) - cost(&b)) / (2.0 * h);
        assert!(
            close(g.d_system[k], fd, 1e-6),
            "theta {k}: {} vs {fd}",
            g.d_system[k]
        );
    }
}
