//! Subspace identification (PO-MOESP) of single segments: exact recovery on noise-free data
//! from random stable affine systems, consistency on noisy data, and bad input.

use ndarray::{Array1, Array2, ArrayView2, Axis, Slice};
use proptest::prelude::*;
use pwa_ident::IdentError;
use pwa_ident::subspace::{SubspaceConfig, eigenvalues, identify_segment};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A random affine system with known eigenvalues, in a random basis.
struct Truth {
    a: Array2<f64>,
    b: Array2<f64>,
    c: Array2<f64>,
    d: Array2<f64>,
    g: Array1<f64>,
    h: Array1<f64>,
    x0: Array1<f64>,
    eig: Vec<(f64, f64)>,
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

fn random_system(seed: u64, n: usize, p: usize, q: usize) -> Truth {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Block-diagonal real Schur form with eigenvalues of modulus in [0.3, 0.9], separated.
    let mut a0 = Array2::<f64>::zeros((n, n));
    let mut eig = Vec::new();
    let mut k = 0;
    while k < n {
        if k + 1 < n && rng.random_bool(0.5) {
            let r: f64 = rng.random_range(0.4..0.9);
            let th: f64 = rng.random_range(0.3..2.0);
            let (re, im) = (r * th.cos(), r * th.sin());
            a0[(k, k)] = re;
            a0[(k + 1, k + 1)] = re;
            a0[(k, k + 1)] = im;
            a0[(k + 1, k)] = -im;
            eig.push((re, im));
            eig.push((re, -im));
            k += 2;
        } else {
            // Real eigenvalues on a grid so they stay apart.
            let choices = [-0.6, -0.2, 0.3, 0.6, 0.85];
            let mut v = choices[rng.random_range(0..choices.len())];
            while eig
                .iter()
                .any(|&(re, im): &(f64, f64)| im == 0.0 && (re - v).abs() < 1e-9)
            {
                v = choices[rng.random_range(0..choices.len())];
            }
            a0[(k, k)] = v;
            eig.push((v, 0.0));
            k += 1;
        }
    }
    let tmat = Array2::from_shape_fn((n, n), |(i, j)| {
        (if i == j { 1.0 } else { 0.0 }) + 0.3 * gauss(&mut rng)
    });
    let tinv = invert(&tmat);
    let a = tmat.dot(&a0).dot(&tinv);
    let b = Array2::from_shape_fn((n, p), |_| gauss(&mut rng));
    let c = Array2::from_shape_fn((q, n), |_| gauss(&mut rng));
    let d = Array2::from_shape_fn((q, p), |_| gauss(&mut rng));
    let g = Array1::from_shape_fn(n, |_| gauss(&mut rng));
    let h = Array1::from_shape_fn(q, |_| gauss(&mut rng));
    let x0 = Array1::from_shape_fn(n, |_| gauss(&mut rng));
    eig.sort_by(|x, y| x.partial_cmp(y).unwrap());
    Truth {
        a,
        b,
        c,
        d,
        g,
        h,
        x0,
        eig,
    }
}

fn invert(m: &Array2<f64>) -> Array2<f64> {
    let n = m.nrows();
    let v = pwa_core::dense::inverse(n, m.as_standard_layout().as_slice().unwrap())
        .expect("an invertible matrix in the test");
    Array2::from_shape_vec((n, n), v).unwrap()
}

/// Simulates the truth from its x0 with white Gaussian input; adds output noise `sigma`.
fn simulate(truth: &Truth, t_len: usize, sigma: f64, seed: u64) -> (Array2<f64>, Array2<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let (p, q) = (truth.b.ncols(), truth.c.nrows());
    let u = Array2::from_shape_fn((t_len, p), |_| gauss(&mut rng));
    let mut y = Array2::<f64>::zeros((t_len, q));
    let mut x = truth.x0.clone();
    for t in 0..t_len {
        let ut = u.row(t);
        let yt = truth.c.dot(&x) + truth.d.dot(&ut) + &truth.h;
        for r in 0..q {
            y[(t, r)] = yt[r] + sigma * gauss(&mut rng);
        }
        x = truth.a.dot(&x) + truth.b.dot(&ut) + &truth.g;
    }
    (u, y)
}

fn markov(a: &Array2<f64>, b: &Array2<f64>, c: &Array2<f64>, k: usize) -> Array2<f64> {
    let mut m = c.clone();
    for _ in 0..k {
        m = m.dot(a);
    }
    m.dot(b)
}

/// DC output C (I - A)^-1 g + h: invariant under change of basis and of the state gauge.
fn dc_output(a: &Array2<f64>, c: &Array2<f64>, g: &Array1<f64>, h: &Array1<f64>) -> Array1<f64> {
    let n = a.nrows();
    let ima = Array2::<f64>::eye(n) - a;
    c.dot(&invert(&ima).dot(g)) + h
}

/// Zero-input response from the initial state x0 over `steps` samples.
fn free_response(
    a: &Array2<f64>,
    c: &Array2<f64>,
    g: &Array1<f64>,
    h: &Array1<f64>,
    x0: &Array1<f64>,
    steps: usize,
) -> Vec<Array1<f64>> {
    let mut x = x0.clone();
    (0..steps)
        .map(|_| {
            let y = c.dot(&x) + h;
            x = a.dot(&x) + g;
            y
        })
        .collect()
}

fn fro(m: ArrayView2<'_, f64>) -> f64 {
    m.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Largest distance from each true eigenvalue to its nearest estimate.
fn eig_error(est: &[(f64, f64)], truth: &[(f64, f64)]) -> f64 {
    assert_eq!(est.len(), truth.len());
    truth
        .iter()
        .map(|&(re, im)| {
            est.iter()
                .map(|&(er, ei)| ((er - re).powi(2) + (ei - im).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

/// Error of the Markov parameters k = 0..=5 relative to the largest of them, and of D.
fn markov_error(fit: &pwa_ident::subspace::SubspaceFit, truth: &Truth) -> f64 {
    let mut worst: f64 = 0.0;
    let scale = (0..=5)
        .map(|k| fro(markov(&truth.a, &truth.b, &truth.c, k).view()))
        .fold(1e-3, f64::max);
    for k in 0..=5 {
        let mt = markov(&truth.a, &truth.b, &truth.c, k);
        let me = markov(&fit.a, &fit.b, &fit.c, k);
        worst = worst.max(fro((&me - &mt).view()) / scale);
    }
    let scale = fro(truth.d.view()).max(1e-3);
    worst.max(fro((&fit.d - &truth.d).view()) / scale)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Noise-free data: eigenvalues, Markov parameters, D, the DC output and the free
    /// response (the affine terms with the initial state) are recovered to 1e-8.
    #[test]
    fn noise_free_recovery(seed in any::<u64>(), n in 1usize..=3, p in 1usize..=2, q in 1usize..=2) {
        let truth = random_system(seed, n, p, q);
        let (u, y) = simulate(&truth, 120, 0.0, seed);
        let fit = identify_segment(u.view(), y.view(), n, &SubspaceConfig::default()).unwrap();
        let eig = eigenvalues(fit.a.view()).unwrap();
        let e_eig = eig_error(&eig, &truth.eig);
        prop_assert!(e_eig < 1e-8, "eigenvalues {:?} vs {:?}", eig, truth.eig);
        let e_mk = markov_error(&fit, &truth);
        prop_assert!(e_mk < 1e-8, "Markov/D relative error {e_mk}");
        let dc_t = dc_output(&truth.a, &truth.c, &truth.g, &truth.h);
        let dc_e = dc_output(&fit.a, &fit.c, &fit.g, &fit.h);
        let e_dc = fro((&dc_e - &dc_t).insert_axis(Axis(1)).view()) / fro(dc_t.view().insert_axis(Axis(1))).max(1e-3);
        prop_assert!(e_dc < 1e-8, "DC output relative error {e_dc}");
        // The fit's gauge is x(0) = 0: its free response from 0 equals the truth's from x0.
        let rt = free_response(&truth.a, &truth.c, &truth.g, &truth.h, &truth.x0, 10);
        let re = free_response(&fit.a, &fit.c, &fit.g, &fit.h, &Array1::zeros(n), 10);
        for (k, (a, b)) in rt.iter().zip(&re).enumerate() {
            let err = (a - b).mapv(f64::abs).fold(0.0, |m: f64, &v| m.max(v));
            prop_assert!(err < 1e-8 * (1.0 + a.mapv(f64::abs).sum()), "free response at {k}: {err}");
        }
        prop_assert!(fit.residual_rms < 1e-8 * (1.0 + fro(y.view()) / (y.len() as f64).sqrt()));
        // The singular values: n clearly nonzero, the rest zero (noise-free data).
        let sv = &fit.singular_values;
        prop_assert!(sv.windows(2).all(|w| w[0] >= w[1]));
        if sv.len() > n {
            prop_assert!(sv[n] < 1e-9 * sv[0], "singular values {sv:?}");
        }
    }

    /// Identification is invariant to a change of units of inputs and outputs (the internal
    /// scaling is undone): the Markov parameters scale accordingly.
    #[test]
    fn units_are_respected(seed in any::<u64>(), su in 0.01f64..100.0, sy in 0.01f64..100.0) {
        let truth = random_system(seed, 2, 1, 2);
        let (u, y) = simulate(&truth, 100, 0.0, seed);
        let f1 = identify_segment(u.view(), y.view(), 2, &SubspaceConfig::default()).unwrap();
        let (u2, y2) = (&u * su, &y * sy);
        let f2 = identify_segment(u2.view(), y2.view(), 2, &SubspaceConfig::default()).unwrap();
        for k in 0..4 {
            let m1 = markov(&f1.a, &f1.b, &f1.c, k) * (sy / su);
            let m2 = markov(&f2.a, &f2.b, &f2.c, k);
            prop_assert!(fro((&m1 - &m2).view()) <= 1e-8 * fro(m1.view()).max(1e-3));
        }
    }
}

/// Noisy data: errors in eigenvalues and Markov parameters shrink as the segment grows
/// (averaged over seeds; PO-MOESP is consistent for white output noise). Systems whose
/// noise-free singular values show a weak mode (sigma_n / sigma_1 < 0.05) are skipped: for
/// them the noise dominates until far larger T, which says nothing about consistency.
#[test]
fn noisy_errors_shrink_with_data() {
    let sizes = [150usize, 2400];
    let mut err = [0.0f64; 2];
    let cfg = SubspaceConfig {
        block_rows: Some(4),
        ..SubspaceConfig::default()
    };
    let mut used = 0;
    let mut seed = 1000;
    while used < 8 {
        seed += 1;
        let truth = random_system(seed, 2, 1, 2);
        let (u, y) = simulate(&truth, 400, 0.0, seed);
        let clean = identify_segment(u.view(), y.view(), 2, &cfg).unwrap();
        if clean.singular_values[1] < 0.05 * clean.singular_values[0] {
            continue;
        }
        used += 1;
        for (k, &t_len) in sizes.iter().enumerate() {
            let (u, y) = simulate(&truth, t_len, 0.05, 77 + seed);
            let fit = identify_segment(u.view(), y.view(), 2, &cfg).unwrap();
            let eig = eigenvalues(fit.a.view()).unwrap();
            err[k] += eig_error(&eig, &truth.eig) + markov_error(&fit, &truth);
        }
    }
    let (small, large) = (err[0] / used as f64, err[1] / used as f64);
    // Consistency at rate ~ 1/sqrt(T) would give a factor 4 for 16x the data.
    assert!(
        large < 0.5 * small,
        "mean error {small} at T=150, {large} at T=2400"
    );
    assert!(large < 0.05, "mean error at T=2400: {large}");
}

#[test]
fn order_zero_is_rejected() {
    let truth = random_system(1, 2, 1, 1);
    let (u, y) = simulate(&truth, 60, 0.0, 1);
    let err = identify_segment(u.view(), y.view(), 0, &SubspaceConfig::default()).unwrap_err();
    assert!(
        matches!(err, IdentError::InvalidSetting { name: "order", .. }),
        "{err}"
    );
}

#[test]
fn short_segment_is_rejected_with_needed_length() {
    let truth = random_system(2, 2, 1, 1);
    let (u, y) = simulate(&truth, 60, 0.0, 2);
    // Default block rows for n = 2, q = 1: i = 3; needs (2 p + q + 2) i = 15 samples.
    let ok = identify_segment(
        u.slice_axis(Axis(0), Slice::from(..15)),
        y.slice_axis(Axis(0), Slice::from(..15)),
        2,
        &SubspaceConfig::default(),
    );
    assert!(ok.is_ok(), "{ok:?}");
    let err = identify_segment(
        u.slice_axis(Axis(0), Slice::from(..14)),
        y.slice_axis(Axis(0), Slice::from(..14)),
        2,
        &SubspaceConfig::default(),
    )
    .unwrap_err();
    match err {
        IdentError::SegmentTooShort {
            len,
            needed,
            order,
            block_rows,
        } => {
            assert_eq!((len, needed, order, block_rows), (14, 15, 2, 3));
        }
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn block_rows_too_small_for_order_is_rejected() {
    let truth = random_system(3, 3, 1, 1);
    let (u, y) = simulate(&truth, 80, 0.0, 3);
    let cfg = SubspaceConfig {
        block_rows: Some(3),
        ..SubspaceConfig::default()
    };
    let err = identify_segment(u.view(), y.view(), 3, &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            IdentError::InvalidSetting {
                name: "block_rows",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn constant_input_is_not_exciting() {
    let truth = random_system(4, 2, 1, 2);
    let (_, _) = simulate(&truth, 10, 0.0, 4);
    let u = Array2::from_elem((60, 1), 0.7);
    let mut y = Array2::<f64>::zeros((60, 2));
    let mut x = truth.x0.clone();
    for t in 0..60 {
        let yt = truth.c.dot(&x) + truth.d.dot(&u.row(t)) + &truth.h;
        y.row_mut(t).assign(&yt);
        x = truth.a.dot(&x) + truth.b.dot(&u.row(t)) + &truth.g;
    }
    let err = identify_segment(u.view(), y.view(), 2, &SubspaceConfig::default()).unwrap_err();
    assert!(matches!(err, IdentError::NotExcited { .. }), "{err}");
}

#[test]
fn non_finite_data_is_located() {
    let truth = random_system(5, 1, 1, 1);
    let (u, mut y) = simulate(&truth, 40, 0.0, 5);
    y[(17, 0)] = f64::NAN;
    let err = identify_segment(u.view(), y.view(), 1, &SubspaceConfig::default()).unwrap_err();
    match err {
        IdentError::NonFinite { row, col, .. } => assert_eq!((row, col), (17, 0)),
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn order_above_the_data_is_unidentifiable() {
    // A first-order system asked for order 2 (noise-free): the second singular value is 0.
    let truth = random_system(6, 1, 1, 2);
    let (u, y) = simulate(&truth, 80, 0.0, 6);
    let err = identify_segment(u.view(), y.view(), 2, &SubspaceConfig::default()).unwrap_err();
    assert!(matches!(err, IdentError::Unidentifiable { .. }), "{err}");
}

#[test]
fn autonomous_system_without_inputs() {
    // p = 0: only the constant channel; an affine autonomous system from x0 is identified
    // up to its free response.
    let truth = random_system(7, 2, 0, 2);
    let (u, y) = simulate(&truth, 60, 0.0, 7);
    assert_eq!(u.ncols(), 0);
    let fit = identify_segment(u.view(), y.view(), 2, &SubspaceConfig::default()).unwrap();
    let eig = eigenvalues(fit.a.view()).unwrap();
    assert!(
        eig_error(&eig, &truth.eig) < 1e-7,
        "{eig:?} vs {:?}",
        truth.eig
    );
    let rt = free_response(&truth.a, &truth.c, &truth.g, &truth.h, &truth.x0, 20);
    let re = free_response(&fit.a, &fit.c, &fit.g, &fit.h, &Array1::zeros(2), 20);
    for (a, b) in rt.iter().zip(&re) {
        assert!((a - b).mapv(f64::abs).sum() < 1e-7);
    }
}
