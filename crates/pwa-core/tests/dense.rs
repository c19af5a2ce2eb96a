//! The dense module: matrix functions against closed forms and round trips, left inverses and
//! kernels against their definitions.

use ndarray::{Array2, array};
use proptest::prelude::*;
use pwa_core::dense::{self, expm, expm_integrals, left_inverse, logm, sqrtm};

fn max_abs_diff(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn max_abs(a: &Array2<f64>) -> f64 {
    a.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

#[test]
fn expm_closed_forms() {
    // Rotation (any norm, exercises scaling and squaring).
    for &(w, t) in &[(1.0, 0.3), (70.0, 0.1), (300.0, 2.0)] {
        let e = expm(array![[0.0, w * t], [-w * t, 0.0]].view()).unwrap();
        let (s, c) = (w * t).sin_cos();
        let want = array![[c, s], [-s, c]];
        assert!(
            max_abs_diff(&e, &want) < 1e-13 * (1.0 + w * t),
            "w t = {}",
            w * t
        );
    }
    // Nilpotent and diagonal.
    let e = expm(array![[0.0, 2.0, 3.0], [0.0, 0.0, 4.0], [0.0, 0.0, 0.0]].view()).unwrap();
    let want = array![[1.0, 2.0, 3.0 + 4.0], [0.0, 1.0, 4.0], [0.0, 0.0, 1.0]];
    assert!(max_abs_diff(&e, &want) < 1e-15);
    let e = expm(array![[-30.0, 0.0], [0.0, 5.0]].view()).unwrap();
    assert!(
        (e[[0, 0]] - (-30f64).exp()).abs() < 1e-27
            && ((e[[1, 1]] - 5f64.exp()) / 5f64.exp()).abs() < 1e-14
    );
    // Damped oscillator: exp(A t) from the scalar closed form.
    let (w0, sigma, t) = (70.37f64, 2.5f64, 0.013f64);
    let a = array![[0.0, 1.0], [-w0 * w0, -2.0 * sigma]];
    let e = expm((&a * t).view()).unwrap();
    let wd = (w0 * w0 - sigma * sigma).sqrt();
    let (s, c) = (wd * t).sin_cos();
    let k = (-sigma * t).exp();
    let want = array![
        [k * (c + sigma / wd * s), k * s / wd],
        [-k * w0 * w0 / wd * s, k * (c - sigma / wd * s)]
    ];
    for i in 0..2 {
        for j in 0..2 {
            let scale = want[[i, j]].abs().max(if i == 1 { w0 } else { 1.0 / w0 });
            assert!(
                (e[[i, j]] - want[[i, j]]).abs() < 1e-13 * scale,
                "({i},{j})"
            );
        }
    }
}

#[test]
fn van_loan_integrals_closed_form() {
    // Scalar a: Gamma_k = int_0^h e^{a (h - s)} s^k / k! ds.
    let (a, h) = (-1.7f64, 0.9f64);
    let (phi, g) = expm_integrals(array![[a]].view(), h, 2).unwrap();
    assert!((phi[[0, 0]] - (a * h).exp()).abs() < 1e-15);
    let g0 = ((a * h).exp() - 1.0) / a;
    let g1 = ((a * h).exp() - 1.0 - a * h) / (a * a);
    let g2 = ((a * h).exp() - 1.0 - a * h - 0.5 * (a * h).powi(2)) / (a * a * a);
    assert!((g[0][[0, 0]] - g0).abs() < 1e-15);
    assert!((g[1][[0, 0]] - g1).abs() < 1e-15);
    assert!((g[2][[0, 0]] - g2).abs() < 1e-15);
    // Nilpotent double integrator: Gamma_0 = [[h, h^2/2], [0, h]], Gamma_1 = [[h^2/2, h^3/6], [0, h^2/2]].
    let (_, g) = expm_integrals(array![[0.0, 1.0], [0.0, 0.0]].view(), h, 1).unwrap();
    let want0 = array![[h, h * h / 2.0], [0.0, h]];
    let want1 = array![[h * h / 2.0, h.powi(3) / 6.0], [0.0, h * h / 2.0]];
    assert!(max_abs_diff(&g[0], &want0) < 1e-15);
    assert!(max_abs_diff(&g[1], &want1) < 1e-15);
}

#[test]
fn logm_closed_forms() {
    let l = logm(array![[3.0, 0.0], [0.0, 0.5]].view()).unwrap();
    let err = max_abs_diff(&l, &array![[3f64.ln(), 0.0], [0.0, 0.5f64.ln()]]);
    assert!(err < 4e-15, "diagonal: {err:e}");
    // Jordan block.
    let lam = 1.7f64;
    let l = logm(array![[lam, 1.0], [0.0, lam]].view()).unwrap();
    let err = max_abs_diff(&l, &array![[lam.ln(), 1.0 / lam], [0.0, lam.ln()]]);
    assert!(err < 4e-15, "Jordan: {err:e}");
    // Upper triangular, distinct eigenvalues.
    let (a, b, d) = (4.0f64, 2.5f64, 0.2f64);
    let l = logm(array![[a, b], [0.0, d]].view()).unwrap();
    let want = array![[a.ln(), b * (a.ln() - d.ln()) / (a - d)], [0.0, d.ln()]];
    assert!(max_abs_diff(&l, &want) < 1e-14);
    // Rotation-scaling with angle below pi.
    for &(r, th) in &[(0.9f64, 0.4f64), (1.3, 2.8), (1.0, 0.01)] {
        let m = array![[r * th.cos(), -r * th.sin()], [r * th.sin(), r * th.cos()]];
        let l = logm(m.view()).unwrap();
        let want = array![[r.ln(), -th], [th, r.ln()]];
        assert!(max_abs_diff(&l, &want) < 1e-14, "r = {r}, th = {th}: {l:?}");
    }
    // Negative real eigenvalue: no real principal logarithm.
    assert!(logm(array![[-1.0, 0.0], [0.0, 2.0]].view()).is_err());
    assert!(logm(array![[0.0, 1.0], [0.0, 0.0]].view()).is_err());
    assert!(logm(Array2::<f64>::zeros((2, 3)).view()).is_err());
}

#[test]
fn rank_deficient_left_inverse_and_gauss_legendre() {
    let err = left_inverse(array![[1.0, 2.0], [2.0, 4.0], [0.0, 0.0]].view()).unwrap_err();
    assert!(err.to_string().contains("full column rank"), "{err}");
    // Gauss-Legendre with m nodes integrates s^(2m-1) exactly on [0, 1].
    for m in 1..10 {
        let rule = dense::gauss_legendre(m);
        let int: f64 = rule
            .iter()
            .map(|&(s, w)| w * s.powi(2 * m as i32 - 1))
            .sum();
        assert!((int - 1.0 / (2 * m) as f64).abs() < 1e-15, "m = {m}: {int}");
    }
}

fn matrix_from(v: &[f64], n: usize) -> Array2<f64> {
    Array2::from_shape_vec((n, n), v[..n * n].to_vec()).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// expm(logm(M)) = M and logm(expm(A)) = A for M = S diag(lambda) S^-1 with lambda > 0.
    #[test]
    fn expm_logm_round_trip(n in 1usize..5, s in prop::collection::vec(-1.0f64..1.0, 16),
                            lam in prop::collection::vec(-2.0f64..2.0, 4)) {
        let mut sm = matrix_from(&s, n);
        for i in 0..n { sm[[i, i]] += 2.0; }
        let mut d = Array2::<f64>::zeros((n, n));
        for i in 0..n { d[[i, i]] = lam[i].exp(); }
        // S^-1 by expm trick is overkill: solve via logm-free Gauss-Jordan.
        let sinv = invert(&sm);
        let m = sm.dot(&d).dot(&sinv);
        // Rounding errors of both functions grow with the conditioning of the eigenvectors
        // (infinity-norm condition number of S): a nearly singular S makes M far from normal.
        let norm_inf = |a: &Array2<f64>| a.rows().into_iter().map(|r| r.iter().map(|x| x.abs()).sum::<f64>()).fold(0.0, f64::max);
        let kappa = norm_inf(&sm) * norm_inf(&sinv);
        let tol = 1e-11f64.max(1e-13 * kappa) * (1.0 + max_abs(&m));
        let l = logm(m.view()).unwrap();
        let back = expm(l.view()).unwrap();
        prop_assert!(max_abs_diff(&back, &m) < tol, "{:?} vs {:?} (condition of S {kappa})", back, m);
        // sqrtm squared.
        let r = sqrtm(m.view()).unwrap();
        prop_assert!(max_abs_diff(&r.dot(&r), &m) < tol);
    }

    /// `L C = I` for full-column-rank `C` (q >= n), and `L = C^-1` when square; the kernels
    /// agree with ndarray's products.
    #[test]
    fn left_inverse_and_kernels(q in 1usize..5, n in 1usize..4, v in prop::collection::vec(-1.0f64..1.0, 16),
                                x in prop::collection::vec(-1.0f64..1.0, 4)) {
        prop_assume!(q >= n);
        let mut c = Array2::from_shape_vec((q, n), v[..q * n].to_vec()).unwrap();
        for i in 0..n { c[[i, i]] += 2.0; }
        let l = left_inverse(c.view()).unwrap();
        let eye = l.dot(&c);
        prop_assert!(max_abs_diff(&eye, &Array2::eye(n)) < 1e-12, "{:?}", eye);
        if q == n {
            prop_assert!(max_abs_diff(&l, &invert(&c)) < 1e-12);
        }
        let cr: Vec<f64> = c.iter().copied().collect();
        let mut y = vec![0.0; q];
        dense::mat_vec(q, n, &cr, &x[..n], &mut y);
        let want = c.dot(&ndarray::ArrayView1::from(&x[..n]));
        for i in 0..q { prop_assert!((y[i] - want[i]).abs() < 1e-15); }
        let mut z = vec![0.0; n];
        dense::vec_mat(q, n, &y, &cr, &mut z);
        let want = ndarray::ArrayView1::from(&y[..]).dot(&c);
        for j in 0..n { prop_assert!((z[j] - want[j]).abs() < 1e-14); }
    }

    #[test]
    fn logm_inverts_expm_for_small_spectra(n in 1usize..5, a in prop::collection::vec(-1.0f64..1.0, 16)) {
        // ||A|| < pi keeps every eigenvalue's imaginary part in (-pi, pi): logm(expm(A)) = A.
        let am = matrix_from(&a, n) * (2.5 / n as f64);
        let l = logm(expm(am.view()).unwrap().view()).unwrap();
        prop_assert!(max_abs_diff(&l, &am) < 1e-11, "{:?} vs {:?}", l, am);
    }
}

fn invert(a: &Array2<f64>) -> Array2<f64> {
    let n = a.nrows();
    let mut m = a.clone();
    let mut inv = Array2::<f64>::eye(n);
    for k in 0..n {
        let p = (k..n)
            .max_by(|&i, &j| m[[i, k]].abs().total_cmp(&m[[j, k]].abs()))
            .unwrap();
        for j in 0..n {
            m.swap([k, j], [p, j]);
            inv.swap([k, j], [p, j]);
        }
        let d = m[[k, k]];
        for j in 0..n {
            m[[k, j]] /= d;
            inv[[k, j]] /= d;
        }
        for i in 0..n {
            if i != k {
                let f = m[[i, k]];
                for j in 0..n {
                    m[[i, j]] -= f * m[[k, j]];
                    inv[[i, j]] -= f * inv[[k, j]];
                }
            }
        }
    }
    inv
}
