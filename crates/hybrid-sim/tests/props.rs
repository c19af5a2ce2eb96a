//! Property tests on random affine modes.

use hybrid_sim::{
    AffineMode, ConstantInput, ExactFlow, Execution, HybridSystem, HyperplaneGuard, Integrator,
    PiecewiseConstant, PwaHybrid, Rk45, SimSettings, Start, affine_flow_constant,
};
use proptest::prelude::*;

/// Two rotation-dominated modes of dimension 2 split by the line `a . x + b = 0`, identity resets.
fn two_mode_system(params: &[f64]) -> PwaHybrid {
    let (w0, w1) = (5.0 + 3.0 * params[0], 3.0 + 3.0 * params[1].abs());
    let a0 = vec![0.2 * params[2], w0, -w0, 0.2 * params[3]];
    let a1 = vec![0.2 * params[4], w1, -w1, 0.2 * params[5]];
    let m0 = AffineMode::from_rows(2, 1, a0, vec![0.0, 1.0], vec![params[6], params[7]]).unwrap();
    let m1 = AffineMode::from_rows(2, 1, a1, vec![1.0, 0.0], vec![params[8], params[9]]).unwrap();
    let th = std::f64::consts::PI * params[10];
    let normal = vec![th.cos(), th.sin()];
    let b = 0.3 * params[11];
    let mut sys = PwaHybrid::new(1);
    sys.add_mode(m0).unwrap();
    sys.add_mode(m1).unwrap();
    sys.add_guard(0, HyperplaneGuard::identity_reset(normal.clone(), b, 1))
        .unwrap();
    sys.add_guard(
        1,
        HyperplaneGuard::identity_reset(normal.iter().map(|v| -v).collect(), -b, 0),
    )
    .unwrap();
    sys
}

/// Simulates with any integrator of `PwaHybrid` through the `Integrator` interface.
fn run<G: Integrator<PwaHybrid>>(
    mut integrator: G,
    sys: &PwaHybrid,
    input: &PiecewiseConstant,
    start: &Start,
    t_end: f64,
) -> Result<Execution, hybrid_sim::SimError> {
    integrator.simulate(sys, input, start, t_end)
}

fn check_events(sys: &PwaHybrid, exec: &Execution) -> Result<(), TestCaseError> {
    let mut last = f64::NEG_INFINITY;
    for (k, e) in exec.events.iter().enumerate() {
        prop_assert!(e.t >= last, "event {} at {} before {}", k, e.t, last);
        last = e.t;
        let g = sys.guard(e.mode_before, e.guard, &e.x_minus);
        let scale = 1.0 + e.x_minus.iter().map(|v| v.abs()).sum::<f64>();
        prop_assert!(
            g.abs() <= 1e-12 * scale,
            "event {} off its guard: g = {:e}",
            k,
            g
        );
        prop_assert!(e.normal_speed() < 0.0);
        // Segments are joined by the events.
        prop_assert_eq!(exec.segments[k].t_end, e.t);
        prop_assert_eq!(exec.segments[k + 1].t_start, e.t);
        prop_assert_eq!(&exec.segments[k + 1].x_start, &e.x_plus);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, max_global_rejects: 20_000, ..ProptestConfig::default() })]

    #[test]
    fn exact_flow_and_rk_agree(params in prop::collection::vec(-1.0f64..1.0, 12),
                               x0 in prop::collection::vec(-1.0f64..1.0, 2),
                               us in prop::collection::vec(-1.0f64..1.0, 8)) {
        let sys = two_mode_system(&params);
        let g0 = sys.guard(0, 0, &x0);
        prop_assume!(g0 > 0.05);
        let input = PiecewiseConstant::uniform(1, 0.0, 0.25, us).unwrap();
        let t_end = 3.0;
        // The system is described once; both integrators run it through the one interface.
        let start = Start::new(0, 0.0, &x0);
        let ex = run(ExactFlow::new(SimSettings::default()).unwrap(), &sys, &input, &start, t_end);
        let rk = Rk45::new(SimSettings::with_tolerances(1e-11, 1e-13)).unwrap();
        let rr = run(rk, &sys, &input, &start, t_end);
        // Sliding along the line (both fields pushing into it) is Zeno for both; skip those.
        let (ex, rr) = match (ex, rr) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(_), Err(_)) => return Ok(()),
            (a, b) => {
                // One failed and the other did not: allowed only near a tangency.
                let ok = a.as_ref().ok().or(b.as_ref().ok()).unwrap();
                let worst = ok.events.iter().map(|e| e.normal_speed().abs()).fold(f64::INFINITY, f64::min);
                prop_assert!(worst < 1e-3, "one integrator failed without a near-tangency: {:?} / {:?}",
                    a.as_ref().err(), b.as_ref().err());
                return Ok(());
            }
        };
        check_events(&sys, &ex)?;
        check_events(&sys, &rr)?;
        let weakest = ex.events.iter().map(|e| e.normal_speed().abs()).fold(f64::INFINITY, f64::min);
        prop_assume!(weakest > 1e-2);
        prop_assert_eq!(ex.events.len(), rr.events.len());
        for (a, b) in ex.events.iter().zip(&rr.events) {
            prop_assert!((a.t - b.t).abs() < 1e-7, "event times {} vs {}", a.t, b.t);
            prop_assert_eq!((a.mode_before, a.guard, a.mode_after), (b.mode_before, b.guard, b.mode_after));
            for i in 0..2 {
                prop_assert!((a.x_minus[i] - b.x_minus[i]).abs() < 1e-7 * (1.0 + a.x_minus[i].abs()));
                prop_assert!((a.x_plus[i] - b.x_plus[i]).abs() < 1e-7 * (1.0 + a.x_plus[i].abs()));
            }
        }
        let modes = |e: &Execution| e.segments.iter().map(|s| s.mode).collect::<Vec<_>>();
        prop_assert_eq!(modes(&ex), modes(&rr));
        let (ma, xa) = ex.final_state().unwrap();
        let (mb, xb) = rr.final_state().unwrap();
        prop_assert_eq!(ma, mb);
        for i in 0..2 {
            prop_assert!((xa[i] - xb[i]).abs() < 1e-7 * (1.0 + xa[i].abs()), "final {:?} vs {:?}", xa, xb);
        }
        // Dense output of both agrees at 200 Hz.
        let sa = ex.sample(200.0);
        let sb = rr.sample(200.0);
        prop_assert_eq!(sa.t.len(), sb.t.len());
        for k in 0..sa.t.len() {
            prop_assert_eq!(sa.mode[k], sb.mode[k]);
            for i in 0..2 {
                prop_assert!((sa.x[k][i] - sb.x[k][i]).abs() < 1e-6 * (1.0 + sa.x[k][i].abs()));
            }
        }
    }

    /// A dip through the guard, much shorter than one sub-step, placed at a chosen time: the exact
    /// flow finds its entry.
    #[test]
    fn dip_inside_one_step_is_found(params in prop::collection::vec(-1.0f64..1.0, 6),
                                    x0 in prop::collection::vec(-1.0f64..1.0, 2),
                                    tm in 0.05f64..0.5,
                                    depth_exp in -10.0f64..-4.0) {
        let a = vec![0.3 * params[0], 1.0 + params[1], -(1.0 + params[1]), 0.3 * params[2]];
        let mode = AffineMode::from_rows(2, 1, a, vec![0.0, 1.0], vec![params[3], params[4]]).unwrap();
        let u = [params[5]];
        // State, velocity and acceleration at tm.
        let xm = affine_flow_constant(&mode, &x0, &u, tm).unwrap();
        let mut v = [0.0; 2];
        mode.eval(&xm, &u, &mut v);
        let mut acc = [0.0; 2];
        let am = mode.a();
        for i in 0..2 { acc[i] = am[2 * i] * v[0] + am[2 * i + 1] * v[1]; }
        let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
        prop_assume!(speed > 0.1);
        // Normal orthogonal to the velocity, oriented so g is convex at tm.
        let mut normal = [-v[1] / speed, v[0] / speed];
        if normal[0] * acc[0] + normal[1] * acc[1] < 0.0 { normal = [-normal[0], -normal[1]]; }
        let curv = normal[0] * acc[0] + normal[1] * acc[1];
        prop_assume!(curv > 0.1);
        let eps = 10f64.powf(depth_exp);
        let offset = -(normal[0] * xm[0] + normal[1] * xm[1]) - eps;
        let guard = |x: &[f64]| normal[0] * x[0] + normal[1] * x[1] + offset;
        // Reference: g > 0 before the dip (sampled), then bisection on the exact solution.
        let half = (2.0 * eps / curv).sqrt();
        let n_samples = 400;
        let before = tm - 4.0 * half;
        prop_assume!(before > 0.0);
        for k in 0..=n_samples {
            let t = before * k as f64 / n_samples as f64;
            let x = affine_flow_constant(&mode, &x0, &u, t).unwrap();
            prop_assume!(guard(&x) > 1e-6);
        }
        let g_at = |t: f64| guard(&affine_flow_constant(&mode, &x0, &u, t).unwrap());
        prop_assume!(g_at(before) > 0.0 && g_at(tm) < 0.0);
        let (mut lo, mut hi) = (before, tm);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if g_at(mid) < 0.0 { hi = mid } else { lo = mid }
        }
        let mut sys = PwaHybrid::new(1);
        sys.add_mode(mode.clone()).unwrap();
        sys.add_mode(mode).unwrap();
        sys.add_guard(0, HyperplaneGuard::identity_reset(normal.to_vec(), offset, 1)).unwrap();
        let mut exact = ExactFlow::new(SimSettings::default()).unwrap();
        let exec = exact.simulate(&sys, &ConstantInput::new(u.to_vec()), &Start::new(0, 0.0, &x0), 1.0).unwrap();
        prop_assert!(!exec.events.is_empty(), "dip of depth {:e} at {} missed", eps, tm);
        let t_found = exec.events[0].t;
        prop_assert!((t_found - hi).abs() < 1e-9 + 1e-3 * half,
            "dip entry at {} vs reference {} (half width {:e})", t_found, hi, half);
    }
}
