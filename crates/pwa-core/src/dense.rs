//! Small dense linear algebra for the whole workspace: row-major kernels (products, LU with
//! partial pivoting, inverses, left inverses), and functions of small square matrices
//! (exponential, logarithm, square root, the Van Loan integrals of `exp(A s)` against
//! polynomials), with `ndarray` wrappers.
//!
//! The matrices here are mode matrices of hybrid systems (n of 2 to ~20), augmented matrices
//! built from them, and small normal equations. At that size a general linear-algebra library
//! (faer, which the workspace uses for large factorizations) spends more on dispatch and layout
//! conversion than on the arithmetic, so this module uses hand-written row-major kernels that
//! are easy to audit (see docs/dependencies.md). The `*_rm` functions and the kernels take
//! row-major slices with explicit shapes (a shape mismatch is a programmer error and panics);
//! the others take and return `ndarray` arrays and check shapes. Numerical failures (a singular
//! matrix, no real logarithm, no convergence) are [`DenseError`]s.
//!
//! - [`expm`]: scaling and squaring with Pade approximants of degree 3, 5, 7, 9 or 13, chosen by
//!   the 1-norm as in Higham, "The scaling and squaring method for the matrix exponential
//!   revisited" (2005).
//! - [`sqrtm`]: scaled Denman-Beavers iteration (real arithmetic, principal square root).
//! - [`logm`]: inverse scaling and squaring: repeated square roots until `||X - I||_1 <= 0.25`,
//!   then the diagonal Pade approximant of `log(I + Y)` of degree 8 evaluated in partial
//!   fractions (Gauss-Legendre nodes), scaled back by `2^k`. A real principal logarithm exists
//!   when no eigenvalue lies on the closed negative real axis; otherwise an error is returned.
//! - [`expm_integrals`]: `Phi = exp(A h)` and `Gamma_k = int_0^h exp(A (h - s)) s^k / k! ds`,
//!   `k = 0..=d`, from one exponential of the block matrix `[[A, I, 0..], [0, 0, I, ..], ..]`
//!   (Van Loan 1978). With `u(s) = sum_k U_k s^k / k!`, the solution of `x' = A x + B u + c` is
//!   `x(h) = Phi x(0) + Gamma_0 (B U_0 + c) + sum_{k>=1} Gamma_k B U_k`.
//! - [`zoh_log`]: the logarithm of a discrete-time affine mode's augmented map
//!   `[[Ad, Bd, gd], [0, I, 0], [0, 0, 1]]` (the generator of its zero-order-hold flow).
//! - [`left_inverse`]: `(C^T C)^-1 C^T` of a full-column-rank `C`.
//! - [`lstsq`] and [`pseudo_inverse`]: minimum-norm least squares and the pseudo-inverse by a
//!   truncated thin SVD (faer's), for rank-deficient or larger problems (regressions of the
//!   identification, observability matrices); [`to_faer`] and [`to_ndarray`] are the one
//!   bridge between the workspace's `ndarray` arrays and faer's matrices.
//! - [`gauss_legendre`]: quadrature nodes and weights on `[0, 1]`.
//!
//! ```
//! use ndarray::array;
//! use pwa_core::dense;
//! // exp of a nilpotent matrix, and the logarithm back.
//! let e = dense::expm(array![[0.0, 1.0], [0.0, 0.0]].view()).unwrap();
//! assert_eq!(e, array![[1.0, 1.0], [0.0, 1.0]]);
//! let l = dense::logm(array![[2.0, 1.0], [0.0, 2.0]].view()).unwrap();
//! assert!((l[[0, 0]] - 2f64.ln()).abs() < 1e-14 && (l[[0, 1]] - 0.5).abs() < 1e-14);
//! // Row-major kernels: y = A x and a row vector times A.
//! let a = [1.0, 2.0, 3.0, 4.0];
//! let mut y = [0.0; 2];
//! dense::mat_vec(2, 2, &a, &[1.0, 1.0], &mut y);
//! assert_eq!(y, [3.0, 7.0]);
//! dense::vec_mat(2, 2, &[1.0, 1.0], &a, &mut y);
//! assert_eq!(y, [4.0, 6.0]);
//! ```

use faer::{Mat, MatRef};
use ndarray::{Array2, ArrayView2};

/// A dense computation failed: which function, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("matrix function `{function}` failed: {reason}")]
pub struct DenseError {
    /// Function name (`expm`, `logm`, `sqrtm`, `solve`, `left_inverse`, ...).
    pub function: &'static str,
    /// Why.
    pub reason: String,
}

fn fail(function: &'static str, reason: impl Into<String>) -> DenseError {
    DenseError {
        function,
        reason: reason.into(),
    }
}

// ---------------------------------------------------------------------------------------------
// Row-major kernels.

// The kernels are `#[inline]` so that callers in other crates get them inlined (they are
// called per integration step on 2 x 2 to 20 x 20 matrices); shapes are checked in debug builds.

/// `out = a b` for `a` of shape `r x k` and `b` of shape `k x c`.
#[inline]
pub fn mat_mul(r: usize, k: usize, c: usize, a: &[f64], b: &[f64], out: &mut [f64]) {
    debug_assert!(a.len() >= r * k && b.len() >= k * c && out.len() >= r * c);
    for i in 0..r {
        let row = &mut out[i * c..(i + 1) * c];
        row.fill(0.0);
        for l in 0..k {
            let ail = a[i * k + l];
            if ail != 0.0 {
                let brow = &b[l * c..(l + 1) * c];
                for j in 0..c {
                    row[j] += ail * brow[j];
                }
            }
        }
    }
}

/// `y = a x` for `a` of shape `rows x cols`.
#[inline]
pub fn mat_vec(rows: usize, cols: usize, a: &[f64], x: &[f64], y: &mut [f64]) {
    debug_assert!(a.len() >= rows * cols && x.len() >= cols && y.len() >= rows);
    for i in 0..rows {
        let row = &a[i * cols..(i + 1) * cols];
        let mut s = 0.0;
        for j in 0..cols {
            s += row[j] * x[j];
        }
        y[i] = s;
    }
}

/// `y += a x` for `a` of shape `rows x cols`.
#[inline]
pub fn mat_vec_add(rows: usize, cols: usize, a: &[f64], x: &[f64], y: &mut [f64]) {
    debug_assert!(a.len() >= rows * cols && x.len() >= cols && y.len() >= rows);
    for i in 0..rows {
        let row = &a[i * cols..(i + 1) * cols];
        let mut s = 0.0;
        for j in 0..cols {
            s += row[j] * x[j];
        }
        y[i] += s;
    }
}

/// `y = x a` for a row vector `x` (length `rows`) and `a` of shape `rows x cols`.
#[inline]
pub fn vec_mat(rows: usize, cols: usize, x: &[f64], a: &[f64], y: &mut [f64]) {
    debug_assert!(a.len() >= rows * cols && x.len() >= rows && y.len() >= cols);
    y[..cols].fill(0.0);
    for i in 0..rows {
        let xi = x[i];
        if xi != 0.0 {
            for j in 0..cols {
                y[j] += xi * a[i * cols + j];
            }
        }
    }
}

/// Dot product (over the shorter of the two slices).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Euclidean norm.
#[inline]
pub fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Induced 1-norm (largest column sum) of an `n x n` matrix.
#[inline]
pub fn norm1(n: usize, a: &[f64]) -> f64 {
    let mut best = 0.0f64;
    for j in 0..n {
        let mut s = 0.0;
        for i in 0..n {
            s += a[i * n + j].abs();
        }
        best = best.max(s);
    }
    best
}

/// The `n x n` identity.
#[inline]
pub fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

/// LU factorization with partial pivoting in place. Returns the pivots, or `None` if singular.
fn lu_in_place(n: usize, a: &mut [f64]) -> Option<Vec<usize>> {
    let mut piv: Vec<usize> = (0..n).collect();
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for k in 0..n {
        let mut p = k;
        let mut best = a[k * n + k].abs();
        for i in k + 1..n {
            let v = a[i * n + k].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if best == 0.0 || best <= scale * 1e-300 || !best.is_finite() {
            return None;
        }
        if p != k {
            for j in 0..n {
                a.swap(k * n + j, p * n + j);
            }
            piv.swap(k, p);
        }
        let d = a[k * n + k];
        for i in k + 1..n {
            let f = a[i * n + k] / d;
            a[i * n + k] = f;
            if f != 0.0 {
                for j in k + 1..n {
                    a[i * n + j] -= f * a[k * n + j];
                }
            }
        }
    }
    Some(piv)
}

/// Solves `a X = b` for `X` (`n x m`, row-major) by LU with partial pivoting; `b` is
/// overwritten with `X`.
pub fn solve(n: usize, m: usize, a: &[f64], b: &mut [f64]) -> Result<(), DenseError> {
    let mut lu = a.to_vec();
    let piv = lu_in_place(n, &mut lu)
        .ok_or_else(|| fail("solve", "matrix is singular to working precision"))?;
    // Apply the row permutation.
    let orig = b.to_vec();
    for i in 0..n {
        b[i * m..(i + 1) * m].copy_from_slice(&orig[piv[i] * m..(piv[i] + 1) * m]);
    }
    for c in 0..m {
        for i in 0..n {
            let mut s = b[i * m + c];
            for k in 0..i {
                s -= lu[i * n + k] * b[k * m + c];
            }
            b[i * m + c] = s;
        }
        for i in (0..n).rev() {
            let mut s = b[i * m + c];
            for k in i + 1..n {
                s -= lu[i * n + k] * b[k * m + c];
            }
            b[i * m + c] = s / lu[i * n + i];
        }
    }
    Ok(())
}

/// Inverse of an `n x n` matrix.
pub fn inverse(n: usize, a: &[f64]) -> Result<Vec<f64>, DenseError> {
    let mut x = identity(n);
    solve(n, n, a, &mut x)
        .map_err(|_| fail("inverse", "matrix is singular to working precision"))?;
    Ok(x)
}

fn inverse_in(n: usize, a: &[f64], function: &'static str) -> Result<Vec<f64>, DenseError> {
    inverse(n, a).map_err(|_| fail(function, "singular matrix met during the iteration"))
}

/// Determinant of an `n x n` matrix (0 when LU meets an exactly singular pivot).
pub fn det(n: usize, a: &[f64]) -> f64 {
    let mut lu = a.to_vec();
    match lu_in_place(n, &mut lu) {
        None => 0.0,
        Some(piv) => {
            let mut d = 1.0;
            for i in 0..n {
                d *= lu[i * n + i];
            }
            // Sign of the permutation.
            let mut seen = vec![false; n];
            for i in 0..n {
                if seen[i] {
                    continue;
                }
                let mut j = i;
                let mut len = 0;
                while !seen[j] {
                    seen[j] = true;
                    j = piv[j];
                    len += 1;
                }
                if len % 2 == 0 {
                    d = -d;
                }
            }
            d
        }
    }
}

fn check_finite(a: &[f64], function: &'static str) -> Result<(), DenseError> {
    if a.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(fail(function, "matrix has a NaN or infinite entry"))
    }
}

// ---------------------------------------------------------------------------------------------
// Exponential.

// Higham's published thresholds, kept digit for digit.
#[allow(clippy::excessive_precision)]
const THETA: [(usize, f64); 4] = [
    (3, 1.495585217958292e-2),
    (5, 2.539398330063230e-1),
    (7, 9.504178996162932e-1),
    (9, 2.097847961257068e0),
];
#[allow(clippy::excessive_precision)]
const THETA13: f64 = 5.371920351148152e0;

fn pade_coefficients(m: usize) -> &'static [f64] {
    match m {
        3 => &[120.0, 60.0, 12.0, 1.0],
        5 => &[30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0],
        7 => &[
            17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0,
        ],
        9 => &[
            17643225600.0,
            8821612800.0,
            2075673600.0,
            302702400.0,
            30270240.0,
            2162160.0,
            110880.0,
            3960.0,
            90.0,
            1.0,
        ],
        _ => &[
            64764752532480000.0,
            32382376266240000.0,
            7771770303897600.0,
            1187353796428800.0,
            129060195264000.0,
            10559470521600.0,
            670442572800.0,
            33522128640.0,
            1323241920.0,
            40840800.0,
            960960.0,
            16380.0,
            182.0,
            1.0,
        ],
    }
}

/// Matrix exponential of an `n x n` row-major matrix (Higham 2005 scaling and squaring).
pub fn expm_rm(n: usize, a: &[f64]) -> Result<Vec<f64>, DenseError> {
    assert_eq!(a.len(), n * n, "expm_rm: slice length is not n*n");
    check_finite(a, "expm")?;
    if n == 0 {
        return Ok(Vec::new());
    }
    let nrm = norm1(n, a);
    let eye = identity(n);
    let mut a2 = vec![0.0; n * n];
    mat_mul(n, n, n, a, a, &mut a2);
    let mut tmp = vec![0.0; n * n];
    for &(m, theta) in &THETA {
        if nrm <= theta {
            let b = pade_coefficients(m);
            // Powers A^2, A^4, ... up to A^(m-1).
            let mut pows = vec![eye.clone(), a2.clone()];
            while pows.len() < m.div_ceil(2) {
                let last = pows.last().expect("non-empty");
                mat_mul(n, n, n, last, &a2, &mut tmp);
                pows.push(tmp.clone());
            }
            let mut u_inner = vec![0.0; n * n];
            let mut v = vec![0.0; n * n];
            for (j, p) in pows.iter().enumerate() {
                for idx in 0..n * n {
                    u_inner[idx] += b[2 * j + 1] * p[idx];
                    v[idx] += b[2 * j] * p[idx];
                }
            }
            let mut u = vec![0.0; n * n];
            mat_mul(n, n, n, a, &u_inner, &mut u);
            return pade_solve(n, &u, &v);
        }
    }
    // Degree 13 with scaling.
    let s = if nrm > THETA13 {
        (nrm / THETA13).log2().ceil().max(0.0) as i32
    } else {
        0
    };
    let scale = 0.5f64.powi(s);
    let sa: Vec<f64> = a.iter().map(|v| v * scale).collect();
    let scale2 = scale * scale;
    let a2s: Vec<f64> = a2.iter().map(|v| v * scale2).collect();
    let mut a4 = vec![0.0; n * n];
    mat_mul(n, n, n, &a2s, &a2s, &mut a4);
    let mut a6 = vec![0.0; n * n];
    mat_mul(n, n, n, &a4, &a2s, &mut a6);
    let b = pade_coefficients(13);
    let mut w1 = vec![0.0; n * n];
    let mut z1 = vec![0.0; n * n];
    let mut w2 = vec![0.0; n * n];
    let mut z2 = vec![0.0; n * n];
    for i in 0..n * n {
        w1[i] = b[13] * a6[i] + b[11] * a4[i] + b[9] * a2s[i];
        z1[i] = b[12] * a6[i] + b[10] * a4[i] + b[8] * a2s[i];
        w2[i] = b[7] * a6[i] + b[5] * a4[i] + b[3] * a2s[i] + b[1] * eye[i];
        z2[i] = b[6] * a6[i] + b[4] * a4[i] + b[2] * a2s[i] + b[0] * eye[i];
    }
    mat_mul(n, n, n, &a6, &w1, &mut tmp);
    for i in 0..n * n {
        tmp[i] += w2[i];
    }
    let mut u = vec![0.0; n * n];
    mat_mul(n, n, n, &sa, &tmp, &mut u);
    mat_mul(n, n, n, &a6, &z1, &mut tmp);
    let v: Vec<f64> = (0..n * n).map(|i| tmp[i] + z2[i]).collect();
    let mut r = pade_solve(n, &u, &v)?;
    for _ in 0..s {
        mat_mul(n, n, n, &r, &r, &mut tmp);
        std::mem::swap(&mut r, &mut tmp);
    }
    check_finite(&r, "expm").map_err(|_| fail("expm", "result overflows"))?;
    Ok(r)
}

fn pade_solve(n: usize, u: &[f64], v: &[f64]) -> Result<Vec<f64>, DenseError> {
    let q: Vec<f64> = (0..n * n).map(|i| v[i] - u[i]).collect();
    let mut p: Vec<f64> = (0..n * n).map(|i| v[i] + u[i]).collect();
    solve(n, n, &q, &mut p).map_err(|_| fail("expm", "Pade denominator is singular"))?;
    Ok(p)
}

/// Matrix exponential `exp(A)` of a small square matrix.
///
pub fn expm(a: ArrayView2<'_, f64>) -> Result<Array2<f64>, DenseError> {
    let n = square(a, "expm")?;
    let v = expm_rm(n, &to_rm(a))?;
    Ok(Array2::from_shape_vec((n, n), v).expect("shape"))
}

/// `Phi = exp(A h)` and `Gamma_k = int_0^h exp(A (h - s)) s^k / k! ds` for `k = 0..=degree`
/// (row-major `n x n` each), from one exponential of an `n (degree + 2)` block matrix.
pub fn expm_integrals_rm(
    n: usize,
    a: &[f64],
    h: f64,
    degree: usize,
) -> Result<(Vec<f64>, Vec<Vec<f64>>), DenseError> {
    assert_eq!(a.len(), n * n, "expm_integrals_rm: slice length is not n*n");
    let blocks = degree + 2;
    let big = n * blocks;
    let mut m = vec![0.0; big * big];
    for i in 0..n {
        for j in 0..n {
            m[i * big + j] = a[i * n + j] * h;
        }
    }
    // Superdiagonal identity blocks: (0,1), (1,2), ..., (blocks-2, blocks-1), each scaled by h.
    for blk in 0..blocks - 1 {
        for i in 0..n {
            m[(blk * n + i) * big + (blk + 1) * n + i] = h;
        }
    }
    let e = expm_rm(big, &m)?;
    let mut phi = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            phi[i * n + j] = e[i * big + j];
        }
    }
    let mut gammas = Vec::with_capacity(degree + 1);
    for k in 0..=degree {
        let mut g = vec![0.0; n * n];
        let col0 = (k + 1) * n;
        for i in 0..n {
            for j in 0..n {
                g[i * n + j] = e[i * big + col0 + j];
            }
        }
        gammas.push(g);
    }
    Ok((phi, gammas))
}

/// `exp(A h)` and the integrals `Gamma_k = int_0^h exp(A (h - s)) s^k / k! ds`, `k = 0..=degree`.
///
/// With an input polynomial `u(s) = sum_k U_k s^k / k!`, the exact solution of
/// `x' = A x + B u(s) + c` over `[0, h]` is `x(h) = Phi x(0) + Gamma_0 (B U_0 + c) + sum_{k>=1} Gamma_k B U_k`.
pub fn expm_integrals(
    a: ArrayView2<'_, f64>,
    h: f64,
    degree: usize,
) -> Result<(Array2<f64>, Vec<Array2<f64>>), DenseError> {
    let n = square(a, "expm_integrals")?;
    if !h.is_finite() {
        return Err(fail(
            "expm_integrals",
            format!("step h = {h} is not finite"),
        ));
    }
    let (phi, g) = expm_integrals_rm(n, &to_rm(a), h, degree)?;
    Ok((
        Array2::from_shape_vec((n, n), phi).expect("shape"),
        g.into_iter()
            .map(|v| Array2::from_shape_vec((n, n), v).expect("shape"))
            .collect(),
    ))
}

// ---------------------------------------------------------------------------------------------
// Square root and logarithm.

/// Principal square root by the scaled Denman-Beavers iteration (row-major).
pub fn sqrtm_rm(n: usize, a: &[f64]) -> Result<Vec<f64>, DenseError> {
    assert_eq!(a.len(), n * n, "sqrtm_rm: slice length is not n*n");
    check_finite(a, "sqrtm")?;
    let mut y = a.to_vec();
    let mut z = identity(n);
    let mut scaling = true;
    let mut prev_diff = f64::INFINITY;
    for _ in 0..100 {
        let yi = inverse_in(n, &y, "sqrtm")?;
        let zi = inverse_in(n, &z, "sqrtm")?;
        let gamma = if scaling {
            let d = (det(n, &y) * det(n, &z)).abs();
            if d > 0.0 && d.is_finite() {
                d.powf(-1.0 / (2.0 * n as f64))
            } else {
                1.0
            }
        } else {
            1.0
        };
        let mut diff = 0.0f64;
        let mut size = 0.0f64;
        for i in 0..n * n {
            let yn = 0.5 * (gamma * y[i] + zi[i] / gamma);
            let zn = 0.5 * (gamma * z[i] + yi[i] / gamma);
            diff = diff.max((yn - y[i]).abs());
            size = size.max(yn.abs());
            y[i] = yn;
            z[i] = zn;
        }
        if !size.is_finite() {
            break;
        }
        if diff <= 1e-3 * size {
            scaling = false;
        }
        // Converged: the step is at rounding level, or (for non-normal matrices, whose
        // rounding errors the iteration amplifies) it is small and no longer shrinking.
        let stagnates = !scaling && diff <= 1e-10 * size && diff >= 0.5 * prev_diff;
        prev_diff = diff;
        if diff <= 1e-15 * size || stagnates {
            // One more unscaled step polishes the result.
            let zi = inverse_in(n, &z, "sqrtm")?;
            for i in 0..n * n {
                y[i] = 0.5 * (y[i] + zi[i]);
            }
            return Ok(y);
        }
    }
    Err(fail(
        "sqrtm",
        "Denman-Beavers iteration did not converge (eigenvalue on or near the closed negative real axis?)",
    ))
}

/// Principal square root of a small square matrix with no eigenvalue on the closed negative real axis.
pub fn sqrtm(a: ArrayView2<'_, f64>) -> Result<Array2<f64>, DenseError> {
    let n = square(a, "sqrtm")?;
    let v = sqrtm_rm(n, &to_rm(a))?;
    Ok(Array2::from_shape_vec((n, n), v).expect("shape"))
}

/// The `m`-point Gauss-Legendre rule on `[0, 1]` as `(node, weight)` pairs, nodes increasing
/// (Newton on the Legendre polynomial); exact for polynomials of degree `2 m - 1`.
pub fn gauss_legendre(m: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(m);
    for i in 0..m {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (m as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=m {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = m as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        out.push((0.5 * (1.0 - x), 0.5 * w));
    }
    out
}

/// Principal matrix logarithm (row-major), see [`logm`].
pub fn logm_rm(n: usize, a: &[f64]) -> Result<Vec<f64>, DenseError> {
    assert_eq!(a.len(), n * n, "logm_rm: slice length is not n*n");
    check_finite(a, "logm")?;
    if n == 0 {
        return Ok(Vec::new());
    }
    let mut x = a.to_vec();
    let mut k = 0;
    loop {
        let mut dev = x.clone();
        for i in 0..n {
            dev[i * n + i] -= 1.0;
        }
        if norm1(n, &dev) <= 0.25 {
            x = dev;
            break;
        }
        if k >= 64 {
            return Err(fail("logm", "square roots do not approach the identity"));
        }
        x = sqrtm_rm(n, &x)
            .map_err(|e| fail("logm", format!("no real principal logarithm: {e}")))?;
        k += 1;
    }
    // r(X) = sum_j w_j X (I + x_j X)^{-1}  (diagonal Pade approximant of degree 8).
    let mut r = vec![0.0; n * n];
    for (node, w) in gauss_legendre(8) {
        let mut q = identity(n);
        for i in 0..n * n {
            q[i] += node * x[i];
        }
        // Solve Q^T Y^T = X^T, i.e. Y = X Q^{-1}; X and Q commute, so X Q^{-1} = Q^{-1} X.
        let mut y = x.clone();
        solve(n, n, &q, &mut y)
            .map_err(|_| fail("logm", "singular matrix in the Pade approximant"))?;
        for i in 0..n * n {
            r[i] += w * y[i];
        }
    }
    let scale = 2f64.powi(k);
    for v in &mut r {
        *v *= scale;
    }
    check_finite(&r, "logm")?;
    Ok(r)
}

/// Principal matrix logarithm of a small square matrix.
///
/// Requires no eigenvalue on the closed negative real axis (then the principal logarithm is real);
/// otherwise returns a [`DenseError`]. Used to turn a discrete-time mode `x+ = Ad x` with sample
/// period `dt` into `x' = A x` with `A = logm(Ad) / dt`.
pub fn logm(a: ArrayView2<'_, f64>) -> Result<Array2<f64>, DenseError> {
    let n = square(a, "logm")?;
    let v = logm_rm(n, &to_rm(a))?;
    Ok(Array2::from_shape_vec((n, n), v).expect("shape"))
}

/// The augmented map `[[Ad, Bd, gd], [0, I, 0], [0, 0, 1]]` (`(n + p + 1)` square) of the
/// discrete-time affine mode `x+ = Ad x + Bd u + gd` with the input held over the sample.
///
/// Errors when the shapes do not agree (`Ad` n x n, `Bd` n x p, `gd` of length n, n >= 1).
pub fn zoh_augmented(
    ad: ArrayView2<'_, f64>,
    bd: ArrayView2<'_, f64>,
    gd: ndarray::ArrayView1<'_, f64>,
) -> Result<Array2<f64>, DenseError> {
    let (n, n2) = ad.dim();
    let (nb, p) = bd.dim();
    if n == 0 || n2 != n || nb != n || gd.len() != n {
        return Err(fail(
            "zoh_augmented",
            format!(
                "Ad is {n} x {n2}, Bd is {nb} x {p}, gd has {} entries",
                gd.len()
            ),
        ));
    }
    let m = n + p + 1;
    let mut aug = Array2::<f64>::zeros((m, m));
    for i in 0..n {
        for j in 0..n {
            aug[[i, j]] = ad[[i, j]];
        }
        for j in 0..p {
            aug[[i, n + j]] = bd[[i, j]];
        }
        aug[[i, n + p]] = gd[i];
    }
    for i in n..m {
        aug[[i, i]] = 1.0;
    }
    Ok(aug)
}

/// The generator of a discrete-time affine mode read as an exact zero-order-hold
/// discretization: the principal logarithm `L` of its augmented map ([`zoh_augmented`]), per
/// sample. `L = [[A dt, B dt, c dt], [0, 0, 0]]` for the continuous-time `x' = A x + B u + c`
/// sampled every `dt`, and `expm(theta L)` is the flow over the fraction `theta` of a sample
/// with the input held. Errors as [`zoh_augmented`] and [`logm`].
pub fn zoh_log(
    ad: ArrayView2<'_, f64>,
    bd: ArrayView2<'_, f64>,
    gd: ndarray::ArrayView1<'_, f64>,
) -> Result<Array2<f64>, DenseError> {
    logm(zoh_augmented(ad, bd, gd)?.view())
}

fn square(a: ArrayView2<'_, f64>, function: &'static str) -> Result<usize, DenseError> {
    let (r, c) = a.dim();
    if r != c {
        return Err(fail(function, format!("matrix is {r} x {c}, not square")));
    }
    Ok(r)
}

fn to_rm(a: ArrayView2<'_, f64>) -> Vec<f64> {
    a.iter().copied().collect()
}

/// Left inverse `(C^T C)^-1 C^T` (`n x q`, row-major) of a full-column-rank `C` (`q x n`,
/// row-major), by LU on the `n x n` normal equations. Errors when `C^T C` is singular relative
/// to its largest entry (rank below `n`).
pub fn left_inverse_rm(q: usize, n: usize, c: &[f64]) -> Result<Vec<f64>, DenseError> {
    assert!(
        c.len() >= q * n,
        "left_inverse_rm: slice shorter than q * n"
    );
    check_finite(&c[..q * n], "left_inverse")?;
    let mut ctc = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            ctc[i * n + j] = (0..q).map(|r| c[r * n + i] * c[r * n + j]).sum();
        }
    }
    let scale = ctc.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut lu = ctc.clone();
    let rank_deficient = match lu_in_place(n, &mut lu) {
        None => true,
        Some(_) => (0..n).any(|i| lu[i * n + i].abs() <= 1e-13 * scale),
    };
    if n == 0 || rank_deficient {
        return Err(fail(
            "left_inverse",
            format!("the {q} x {n} matrix does not have full column rank"),
        ));
    }
    // C^T, n x q, then solve (C^T C) X = C^T.
    let mut x: Vec<f64> = (0..n * q).map(|k| c[(k % q) * n + k / q]).collect();
    solve(n, q, &ctc, &mut x)?;
    Ok(x)
}

/// Left inverse `(C^T C)^-1 C^T` of a full-column-rank `C`, see [`left_inverse_rm`].
pub fn left_inverse(c: ArrayView2<'_, f64>) -> Result<Array2<f64>, DenseError> {
    let (q, n) = c.dim();
    let v = left_inverse_rm(q, n, &to_rm(c))?;
    Ok(Array2::from_shape_vec((n, q), v).expect("shape"))
}

// ---------------------------------------------------------------------------------------------
// Least squares by a truncated SVD (faer).

/// Copies an `ndarray` matrix into a faer matrix.
pub fn to_faer(a: ArrayView2<'_, f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |r, c| a[(r, c)])
}

/// Copies a faer matrix into an `ndarray` matrix.
pub fn to_ndarray(a: MatRef<'_, f64>) -> Array2<f64> {
    Array2::from_shape_fn((a.nrows(), a.ncols()), |(r, c)| a[(r, c)])
}

/// Minimum-norm least squares `argmin ||a x - b||` through a thin SVD of `a`, discarding
/// singular values `<= tol * s_max`; returns the solution (`ncols(a) x ncols(b)`) and the
/// numerical rank of `a`. An empty `a` gives a zero solution of rank 0. Errors when the rows
/// of `a` and `b` differ or the SVD does not converge (non-finite entries).
///
/// ```
/// use faer::mat;
/// use pwa_core::dense::lstsq;
/// // Rank 1: the minimum-norm solution splits the weight evenly.
/// let a = mat![[1.0, 1.0], [1.0, 1.0]];
/// let b = mat![[2.0], [2.0]];
/// let (x, rank) = lstsq(a.as_ref(), b.as_ref(), 1e-12).unwrap();
/// assert_eq!(rank, 1);
/// assert!((x[(0, 0)] - 1.0).abs() < 1e-14 && (x[(1, 0)] - 1.0).abs() < 1e-14);
/// ```
pub fn lstsq(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    tol: f64,
) -> Result<(Mat<f64>, usize), DenseError> {
    let (m, n) = a.shape();
    if b.nrows() != m {
        return Err(fail(
            "lstsq",
            format!("the matrix has {m} rows, the right-hand side {}", b.nrows()),
        ));
    }
    let k = b.ncols();
    if m == 0 || n == 0 {
        return Ok((Mat::zeros(n, k), 0));
    }
    let svd = a
        .thin_svd()
        .map_err(|e| fail("lstsq", format!("the SVD did not converge: {e:?}")))?;
    let s = svd.S().column_vector();
    let smax = (0..s.nrows()).map(|i| s[i]).fold(0.0, f64::max);
    let (u, v) = (svd.U(), svd.V());
    let mut x = Mat::<f64>::zeros(n, k);
    let mut rank = 0;
    for idx in 0..s.nrows() {
        let si = s[idx];
        if si <= tol * smax || si == 0.0 {
            continue;
        }
        rank += 1;
        for col in 0..k {
            let mut coef = 0.0;
            for r in 0..m {
                coef += u[(r, idx)] * b[(r, col)];
            }
            coef /= si;
            for r in 0..n {
                x[(r, col)] += v[(r, idx)] * coef;
            }
        }
    }
    Ok((x, rank))
}

/// Pseudo-inverse (`ncols x nrows`) by a thin SVD, singular values `<= tol * s_max` dropped;
/// returns it with the numerical rank. [`lstsq`] against the identity.
pub fn pseudo_inverse(
    a: ArrayView2<'_, f64>,
    tol: f64,
) -> Result<(Array2<f64>, usize), DenseError> {
    let rows = a.nrows();
    let eye = Mat::<f64>::identity(rows, rows);
    let (x, rank) = lstsq(to_faer(a).as_ref(), eye.as_ref(), tol)?;
    Ok((to_ndarray(x.as_ref()), rank))
}
