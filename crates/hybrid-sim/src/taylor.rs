//! The exact solution of an affine mode as a Taylor series, and the per-mode data (balancing,
//! norm bounds) that the exact flow and the dense evaluation of its segments share.

use pwa_core::dense::{mat_vec, mat_vec_add};

use crate::AffineMode;

/// Maximum number of Taylor terms (including the zeroth).
pub(crate) const MAX_TERMS: usize = 64;
/// Per-mode data for the exact flow and for dense evaluation.
#[derive(Debug)]
pub(crate) struct ModeInfo {
    pub mode: AffineMode,
    /// Balancing D (diagonal): `A~ = D^-1 A D`.
    pub scale: Vec<f64>,
    /// `||A~||_inf`.
    pub rho: f64,
    /// `||D^-1 B||_inf`.
    pub b_norm: f64,
    /// `||D a_j||_1` per guard.
    pub guard_norms: Vec<f64>,
}

impl ModeInfo {
    pub(crate) fn new(mode: &AffineMode, normals: &[&[f64]]) -> Self {
        let n = mode.n();
        let p = mode.p();
        let a = mode.a();
        let mut d = vec![1.0f64; n];
        // Osborne balancing with powers of two.
        let mut at = a.to_vec();
        for _ in 0..100 {
            let mut done = true;
            for i in 0..n {
                let mut c = 0.0;
                let mut r = 0.0;
                for j in 0..n {
                    if j != i {
                        c += at[j * n + i].abs();
                        r += at[i * n + j].abs();
                    }
                }
                if c == 0.0 || r == 0.0 {
                    continue;
                }
                let s = c + r;
                let mut f = 1.0;
                let (mut cc, mut rr) = (c, r);
                while cc < rr / 2.0 && d[i] * f < 2f64.powi(60) {
                    cc *= 2.0;
                    rr /= 2.0;
                    f *= 2.0;
                }
                while cc >= rr * 2.0 && d[i] * f > 2f64.powi(-60) {
                    cc /= 2.0;
                    rr *= 2.0;
                    f /= 2.0;
                }
                if cc + rr < 0.95 * s {
                    done = false;
                    d[i] *= f;
                    for j in 0..n {
                        at[j * n + i] *= f;
                        at[i * n + j] /= f;
                    }
                }
            }
            if done {
                break;
            }
        }
        let rho = (0..n)
            .map(|i| (0..n).map(|j| at[i * n + j].abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let b = mode.b();
        let b_norm = (0..n)
            .map(|i| (0..p).map(|j| b[i * p + j].abs()).sum::<f64>() / d[i])
            .fold(0.0, f64::max);
        let guard_norms = normals
            .iter()
            .map(|a| a.iter().zip(&d).map(|(ai, di)| (ai * di).abs()).sum())
            .collect();
        Self {
            mode: mode.clone(),
            scale: d,
            rho,
            b_norm,
            guard_norms,
        }
    }

    /// `||D^-1 v||_inf`.
    pub(crate) fn scaled_norm(&self, v: &[f64]) -> f64 {
        v.iter()
            .zip(&self.scale)
            .map(|(x, d)| (x / d).abs())
            .fold(0.0, f64::max)
    }
}

/// Taylor derivatives `x^(j)(0)`, `j = 0..terms`, of the solution from `x0` with input Taylor
/// coefficients `ucoef` (k-major, `U_k` at `[k p .. (k+1) p]`), enough terms for `|tau| <= w`.
/// Returns the number of terms.
pub(crate) fn taylor_derivatives(
    info: &ModeInfo,
    x0: &[f64],
    ucoef: &[f64],
    degree: usize,
    w: f64,
    derivs: &mut [f64],
) -> usize {
    let m = &info.mode;
    let (n, p) = (m.n(), m.p());
    // Number of terms: (rho w)^j / j! below 1e-18 relative, and past the input polynomial.
    let z = info.rho * w.abs();
    let mut terms = degree + 3;
    let mut bound = 1.0;
    for j in 1..MAX_TERMS {
        bound *= z / j as f64;
        if j >= degree + 2 && bound <= 1e-18 {
            terms = terms.max(j + 1);
            break;
        }
        terms = j + 1;
    }
    let terms = terms.min(MAX_TERMS);
    derivs[..n].copy_from_slice(x0);
    for j in 0..terms - 1 {
        let (head, tail) = derivs.split_at_mut((j + 1) * n);
        let prev = &head[j * n..];
        let next = &mut tail[..n];
        mat_vec(n, n, m.a(), prev, next);
        if j == 0 {
            for i in 0..n {
                next[i] += m.c()[i];
            }
        }
        if j <= degree && p > 0 {
            mat_vec_add(n, p, m.b(), &ucoef[j * p..(j + 1) * p], next);
        }
    }
    terms
}

/// `dx = x(tau) - x(0)` and `xdot = x'(tau)` from Taylor derivatives.
pub(crate) fn taylor_eval(
    n: usize,
    derivs: &[f64],
    terms: usize,
    tau: f64,
    dx: &mut [f64],
    xdot: &mut [f64],
) {
    dx[..n].fill(0.0);
    xdot[..n].fill(0.0);
    let mut fac = 1.0; // tau^j / j!
    for j in 0..terms {
        if j + 1 < terms {
            let d1 = &derivs[(j + 1) * n..(j + 2) * n];
            for i in 0..n {
                xdot[i] += fac * d1[i];
            }
        }
        if j >= 1 {
            let dj = &derivs[j * n..(j + 1) * n];
            for i in 0..n {
                dx[i] += fac * dj[i];
            }
        }
        fac *= tau / (j + 1) as f64;
    }
}
