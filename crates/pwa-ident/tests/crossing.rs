//! The crossing estimate of `pwa_ident::crossing` against closed-form crossings of two known
//! affine flows (the samples built from the exact flows).

use ndarray::{Array1, Array2, array};
use proptest::prelude::*;
use pwa_core::dense;
use pwa_ident::crossing::{ModeFlow, estimate_crossing};

/// The exact one-sample ZOH map (Ad, Bd, gd) of `x' = ac x + bc u + c` (n = 2, p = 1).
fn zoh(ac: [[f64; 2]; 2], bc: [f64; 2], c: [f64; 2]) -> (Array2<f64>, Array2<f64>, Array1<f64>) {
    let generator = array![
        [ac[0][0], ac[0][1], bc[0], c[0]],
        [ac[1][0], ac[1][1], bc[1], c[1]],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0]
    ];
    let e = dense::expm(generator.view()).unwrap();
    (
        Array2::from_shape_fn((2, 2), |(i, j)| e[[i, j]]),
        Array2::from_shape_fn((2, 1), |(i, _)| e[[i, 2]]),
        Array1::from_shape_fn(2, |i| e[[i, 3]]),
    )
}

/// x(t + 1) after theta of a sample in mode a and 1 - theta in mode b, from the closed-form
/// flows of the continuous-time modes (expm of the generators, independent of `ModeFlow`).
fn exact_next(
    a: ([[f64; 2]; 2], [f64; 2], [f64; 2]),
    b: ([[f64; 2]; 2], [f64; 2], [f64; 2]),
    x0: [f64; 2],
    u: f64,
    theta: f64,
) -> ([f64; 2], [f64; 2]) {
    let flow = |m: ([[f64; 2]; 2], [f64; 2], [f64; 2]), t: f64, x: [f64; 2]| {
        let (ad, bd, gd) = zoh(
            [
                [m.0[0][0] * t, m.0[0][1] * t],
                [m.0[1][0] * t, m.0[1][1] * t],
            ],
            [m.1[0] * t, m.1[1] * t],
            [m.2[0] * t, m.2[1] * t],
        );
        let v = ad.dot(&array![x[0], x[1]]) + bd.column(0).to_owned() * u + gd;
        [v[0], v[1]]
    };
    let xc = flow(a, theta, x0);
    (flow(b, 1.0 - theta, xc), xc)
}

fn mode_flow(
    m: ([[f64; 2]; 2], [f64; 2], [f64; 2]),
) -> (ModeFlow, Array2<f64>, Array2<f64>, Array1<f64>) {
    let (ad, bd, gd) = zoh(m.0, m.1, m.2);
    (
        ModeFlow::new(ad.view(), bd.view(), &gd).unwrap(),
        ad,
        bd,
        gd,
    )
}

/// A known crossing (free fall into a spring-damper, theta = 0.37): the composition of the
/// fractional flows recovers theta and the crossing state to 1e-8; the first-order mixture
/// `x(t + 1) = phi P_a + (1 - phi) P_b` of the one-step predictions is off by more than 0.05
/// in the fraction and 0.01 in the crossing height.
#[test]
fn crossing_of_two_known_modes_is_exact() {
    let a = ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], [0.0, -1.0]);
    let b = ([[0.0, 1.0], [-1.5, -0.4]], [0.0, 1.0], [0.0, -1.0 + 1.5]);
    let (x0, u, theta) = ([1.4, -1.0], 0.2, 0.37);
    let (x1, xc) = exact_next(a, b, x0, u, theta);
    let (fa, ada, bda, gda) = mode_flow(a);
    let (fb, adb, bdb, gdb) = mode_flow(b);
    let xs = vec![x0.to_vec(), x1.to_vec()];
    let c = estimate_crossing(&fa, &fb, &xs, &[vec![u]], &[1.0, 1.0], 0.0, 1.0).unwrap();
    assert!((c.theta - theta).abs() < 1e-8, "theta {}", c.theta);
    assert!((c.state[0] - xc[0]).abs() < 1e-8 && (c.state[1] - xc[1]).abs() < 1e-8);
    assert!(c.misfit < 1e-18, "misfit {}", c.misfit);
    // First-order mixture: phi minimizing |x1 - phi P_a - (1 - phi) P_b|^2, closed form.
    let x = array![x0[0], x0[1]];
    let pa = ada.dot(&x) + bda.column(0).to_owned() * u + &gda;
    let pb = adb.dot(&x) + bdb.column(0).to_owned() * u + &gdb;
    let d = &pa - &pb;
    let r = array![x1[0], x1[1]] - &pb;
    let phi = d.dot(&r) / d.dot(&d);
    let mixed = fa.apply(phi, &[x0[0], x0[1], u, 1.0]);
    assert!((phi - theta).abs() > 0.05, "phi {phi}");
    assert!(
        (mixed[0] - xc[0]).abs() > 0.01,
        "mixture crossing height {}",
        mixed[0]
    );
}

/// Samples on both sides of the crossing (two before, two after): the window fit recovers the
/// crossing time 1 + theta.
#[test]
fn window_fit_recovers_the_crossing_time() {
    let a = ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], [0.0, -1.0]);
    let b = ([[0.0, 1.0], [-1.5, -0.4]], [0.0, 1.0], [0.0, 0.5]);
    let (fa, ..) = mode_flow(a);
    let (fb, ..) = mode_flow(b);
    let (u, theta) = (0.1, 0.62);
    let xc = [1.0, -0.8];
    let z = [xc[0], xc[1], u, 1.0];
    let s1 = fa.apply(-theta, &z);
    let s0 = fa.apply(-1.0, &s1);
    let s2 = fb.apply(1.0 - theta, &z);
    let s3 = fb.apply(1.0, &s2);
    let xs: Vec<Vec<f64>> = [s0, s1, s2, s3].iter().map(|v| v[..2].to_vec()).collect();
    let c = estimate_crossing(&fa, &fb, &xs, &vec![vec![u]; 3], &[1.0, 1.0], 1.0, 3.0).unwrap();
    assert!((c.theta - 1.0 - theta).abs() < 1e-7, "theta {}", c.theta);
    assert!((c.state[0] - xc[0]).abs() < 1e-7 && (c.state[1] - xc[1]).abs() < 1e-7);
    // Inconsistent arguments are refused, not a panic.
    assert!(estimate_crossing(&fa, &fb, &xs[..1], &[], &[1.0, 1.0], 0.0, 0.0).is_none());
    assert!(estimate_crossing(&fa, &fb, &xs, &vec![vec![u]; 3], &[1.0, 1.0], 2.0, 4.0).is_none());
}

fn small() -> impl Strategy<Value = f64> {
    -0.3..0.3f64
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// Random pairs of modes whose offsets differ by at least 0.5 and a random fraction:
    /// the estimate recovers the fraction.
    #[test]
    fn estimate_recovers_theta(
        a in prop::array::uniform4(small()),
        b in prop::array::uniform4(small()),
        ca in prop::array::uniform2(-1.0..1.0f64),
        dc in prop::array::uniform2(0.5..1.5f64),
        x0 in prop::array::uniform2(-1.0..1.0f64),
        u in -1.0..1.0f64,
        theta in 0.05..0.95f64,
    ) {
        let ma = ([[a[0], a[1]], [a[2], a[3]]], [0.0, 1.0], ca);
        let mb = ([[b[0], b[1]], [b[2], b[3]]], [0.5, 1.0], [ca[0] + dc[0], ca[1] - dc[1]]);
        let (x1, _) = exact_next(ma, mb, x0, u, theta);
        let (fa, ..) = mode_flow(ma);
        let (fb, ..) = mode_flow(mb);
        let xs = vec![x0.to_vec(), x1.to_vec()];
        let c = estimate_crossing(&fa, &fb, &xs, &[vec![u]], &[1.0, 1.0], 0.0, 1.0).unwrap();
        prop_assert!((c.theta - theta).abs() < 1e-6, "theta {} vs {}", c.theta, theta);
    }
}
