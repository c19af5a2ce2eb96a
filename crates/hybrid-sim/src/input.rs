//! Parameterized input signals `u(t; theta)`: constant, piecewise constant, piecewise linear,
//! natural cubic spline.
//!
//! The same trait is used by the integrators (which stop exactly on [`InputSignal::breakpoints`])
//! and by `hybrid-adjoint` (which differentiates with respect to the parameters `theta`).

use crate::SimError;

/// An input signal `u(t; theta)` in `R^p` with a finite parameter vector `theta`.
pub trait InputSignal: Send + Sync {
    /// Input dimension p.
    fn dim(&self) -> usize;
    /// Number of parameters.
    fn n_params(&self) -> usize;
    /// Current parameters theta.
    fn params(&self) -> &[f64];
    /// Replace the parameters (length `n_params()`).
    fn set_params(&mut self, theta: &[f64]);
    /// `u(t; theta)` into `u` (length p), right-continuous at knots.
    fn eval(&self, t: f64, u: &mut [f64]);
    /// `du/dtheta` at t, row-major `p x n_params`.
    fn param_jacobian(&self, t: f64, out: &mut [f64]);
    /// Times where u is not smooth; integrators stop exactly on them.
    fn breakpoints(&self) -> &[f64];
    /// On an interval between breakpoints, u is a polynomial in (t - t0) of this degree (None = not polynomial)
    fn polynomial_degree(&self) -> Option<usize>;
}

/// A constant input `u(t) = theta` (parameters are the p values).
#[derive(Debug, Clone, PartialEq)]
pub struct ConstantInput {
    value: Vec<f64>,
}

impl ConstantInput {
    /// Constant input with the given value (p = `value.len()`).
    pub fn new(value: Vec<f64>) -> Self {
        Self { value }
    }
}

impl InputSignal for ConstantInput {
    fn dim(&self) -> usize {
        self.value.len()
    }
    fn n_params(&self) -> usize {
        self.value.len()
    }
    fn params(&self) -> &[f64] {
        &self.value
    }
    fn set_params(&mut self, theta: &[f64]) {
        assert_eq!(
            theta.len(),
            self.value.len(),
            "ConstantInput::set_params: wrong length"
        );
        self.value.copy_from_slice(theta);
    }
    fn eval(&self, _t: f64, u: &mut [f64]) {
        u.copy_from_slice(&self.value);
    }
    fn param_jacobian(&self, _t: f64, out: &mut [f64]) {
        let p = self.value.len();
        out[..p * p].fill(0.0);
        for i in 0..p {
            out[i * p + i] = 1.0;
        }
    }
    fn breakpoints(&self) -> &[f64] {
        &[]
    }
    fn polynomial_degree(&self) -> Option<usize> {
        Some(0)
    }
}

/// Index of the knot interval containing t: largest `k` with `knots[k] <= t` (0 before the first knot).
fn interval(knots: &[f64], t: f64) -> usize {
    // partition_point: number of knots <= t.
    let c = knots.partition_point(|&k| k <= t);
    c.saturating_sub(1)
}

/// Knots finite and strictly increasing (at least one).
fn check_knots(knots: &[f64], name: &str) -> Result<(), SimError> {
    let bad =
        (0..knots.len()).find(|&i| !knots[i].is_finite() || (i > 0 && knots[i] <= knots[i - 1]));
    match (knots.is_empty(), bad) {
        (true, _) => Err(SimError::InvalidArgument(format!("{name}: no knots"))),
        (false, Some(i)) => Err(SimError::InvalidArgument(format!(
            "{name}: knots must be finite and strictly increasing (knot {i} = {})",
            knots[i]
        ))),
        _ => Ok(()),
    }
}

/// Knots as [`check_knots`] and `values` of `knots.len() * p` entries, `p >= 1`.
fn check_knot_values(p: usize, knots: &[f64], values: &[f64], name: &str) -> Result<(), SimError> {
    check_knots(knots, name)?;
    if p == 0 || values.len() != knots.len() * p {
        return Err(SimError::InvalidArgument(format!(
            "{name}: {} values for {} knots and p = {p} (need knots * p, p >= 1)",
            values.len(),
            knots.len()
        )));
    }
    Ok(())
}

/// Piecewise-constant input: on `[knots[k], knots[k+1])` the value is `values[k]` (a p-vector);
/// before the first knot the first value, from the last knot on the last value.
///
/// Parameters: all values, knot-major (`theta[k * p + i]` is component i on piece k).
/// Breakpoints: the interior knots `knots[1..]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewiseConstant {
    p: usize,
    knots: Vec<f64>,
    values: Vec<f64>,
}

impl PiecewiseConstant {
    /// From knots (strictly increasing, one per piece start) and `values` (`knots.len() * p`, knot-major).
    pub fn new(p: usize, knots: Vec<f64>, values: Vec<f64>) -> Result<Self, SimError> {
        check_knot_values(p, &knots, &values, "PiecewiseConstant")?;
        Ok(Self { p, knots, values })
    }

    /// Uniform grid: pieces of length `dt` starting at `t0`, `values.len() / p` pieces.
    pub fn uniform(p: usize, t0: f64, dt: f64, values: Vec<f64>) -> Result<Self, SimError> {
        if !(dt > 0.0) || !dt.is_finite() || !t0.is_finite() {
            return Err(SimError::InvalidArgument(format!(
                "PiecewiseConstant::uniform: need finite t0 and dt > 0 (t0 = {t0}, dt = {dt})"
            )));
        }
        if p == 0 || values.is_empty() || !values.len().is_multiple_of(p) {
            return Err(SimError::InvalidArgument(format!(
                "PiecewiseConstant::uniform: {} values is not a positive multiple of p = {p}",
                values.len()
            )));
        }
        let pieces = values.len() / p;
        let knots = (0..pieces).map(|k| t0 + k as f64 * dt).collect();
        Self::new(p, knots, values)
    }

    /// Knots (piece start times).
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }
}

impl InputSignal for PiecewiseConstant {
    fn dim(&self) -> usize {
        self.p
    }
    fn n_params(&self) -> usize {
        self.values.len()
    }
    fn params(&self) -> &[f64] {
        &self.values
    }
    fn set_params(&mut self, theta: &[f64]) {
        assert_eq!(
            theta.len(),
            self.values.len(),
            "PiecewiseConstant::set_params: wrong length"
        );
        self.values.copy_from_slice(theta);
    }
    fn eval(&self, t: f64, u: &mut [f64]) {
        let k = interval(&self.knots, t);
        u.copy_from_slice(&self.values[k * self.p..(k + 1) * self.p]);
    }
    fn param_jacobian(&self, t: f64, out: &mut [f64]) {
        let np = self.values.len();
        out[..self.p * np].fill(0.0);
        let k = interval(&self.knots, t);
        for i in 0..self.p {
            out[i * np + k * self.p + i] = 1.0;
        }
    }
    fn breakpoints(&self) -> &[f64] {
        &self.knots[1..]
    }
    fn polynomial_degree(&self) -> Option<usize> {
        Some(0)
    }
}

/// Piecewise-linear (continuous) input interpolating `values[k]` at `knots[k]`; constant before the
/// first and after the last knot.
///
/// Parameters: the knot values, knot-major. Breakpoints: all knots.
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewiseLinear {
    p: usize,
    knots: Vec<f64>,
    values: Vec<f64>,
}

impl PiecewiseLinear {
    /// From knots (strictly increasing) and `values` (`knots.len() * p`, knot-major).
    pub fn new(p: usize, knots: Vec<f64>, values: Vec<f64>) -> Result<Self, SimError> {
        check_knot_values(p, &knots, &values, "PiecewiseLinear")?;
        Ok(Self { p, knots, values })
    }

    /// Weights (piece index k, weight of knot k, weight of knot k+1) at t.
    fn weights(&self, t: f64) -> (usize, f64, f64) {
        let n = self.knots.len();
        if n == 1 || t <= self.knots[0] {
            return (0, 1.0, 0.0);
        }
        if t >= self.knots[n - 1] {
            return (n - 1, 1.0, 0.0);
        }
        let k = interval(&self.knots, t);
        let s = (t - self.knots[k]) / (self.knots[k + 1] - self.knots[k]);
        (k, 1.0 - s, s)
    }
}

impl InputSignal for PiecewiseLinear {
    fn dim(&self) -> usize {
        self.p
    }
    fn n_params(&self) -> usize {
        self.values.len()
    }
    fn params(&self) -> &[f64] {
        &self.values
    }
    fn set_params(&mut self, theta: &[f64]) {
        assert_eq!(
            theta.len(),
            self.values.len(),
            "PiecewiseLinear::set_params: wrong length"
        );
        self.values.copy_from_slice(theta);
    }
    fn eval(&self, t: f64, u: &mut [f64]) {
        let (k, w0, w1) = self.weights(t);
        let p = self.p;
        for i in 0..p {
            let mut v = w0 * self.values[k * p + i];
            if w1 != 0.0 {
                v += w1 * self.values[(k + 1) * p + i];
            }
            u[i] = v;
        }
    }
    fn param_jacobian(&self, t: f64, out: &mut [f64]) {
        let np = self.values.len();
        let p = self.p;
        out[..p * np].fill(0.0);
        let (k, w0, w1) = self.weights(t);
        for i in 0..p {
            out[i * np + k * p + i] = w0;
            if w1 != 0.0 {
                out[i * np + (k + 1) * p + i] = w1;
            }
        }
    }
    fn breakpoints(&self) -> &[f64] {
        &self.knots
    }
    fn polynomial_degree(&self) -> Option<usize> {
        Some(1)
    }
}

/// Natural cubic spline through knot values, one spline per input channel.
///
/// Parameters are the knot values, knot-major like hybrid-sim's inputs:
/// `theta[i * dim + ch] = u_ch(t_i)`.
/// The spline is linear in theta, so `param_jacobian` does not depend on theta. Before the
/// first knot and after the last one the input is held at the end value (constant
/// extrapolation, continuous). Bounds on theta bound u at the knots only: between knots a
/// cubic spline may overshoot (use piecewise-linear inputs when bounds must hold everywhere).
#[derive(Debug, Clone)]
pub struct CubicSpline {
    knots: Vec<f64>,
    dim: usize,
    theta: Vec<f64>,
    /// Maps knot values to second derivatives: `m = s * values` (n_knots x n_knots).
    s: Vec<f64>,
}

impl CubicSpline {
    /// Spline with `dim` channels on strictly increasing `knots` (at least 2), all values zero.
    pub fn new(knots: &[f64], dim: usize) -> Result<Self, SimError> {
        let k = knots.len();
        if k < 2 {
            return Err(SimError::InvalidArgument(format!(
                "CubicSpline: need at least 2 knots, got {k}"
            )));
        }
        if dim == 0 {
            return Err(SimError::InvalidArgument(
                "CubicSpline: input dimension must be positive".into(),
            ));
        }
        check_knots(knots, "CubicSpline")?;
        // Natural spline: M_0 = M_{k-1} = 0 and for interior i
        // h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (d_i - d_{i-1}).
        let mut s = vec![0.0; k * k];
        if k > 2 {
            let n = k - 2;
            let h: Vec<f64> = (0..k - 1).map(|i| knots[i + 1] - knots[i]).collect();
            for col in 0..k {
                // right-hand side for unit data e_col
                let y = |i: usize| if i == col { 1.0 } else { 0.0 };
                let mut rhs: Vec<f64> = (1..=n)
                    .map(|i| 6.0 * ((y(i + 1) - y(i)) / h[i] - (y(i) - y(i - 1)) / h[i - 1]))
                    .collect();
                // Thomas algorithm
                let mut diag: Vec<f64> = (1..=n).map(|i| 2.0 * (h[i - 1] + h[i])).collect();
                for j in 1..n {
                    let w = h[j] / diag[j - 1];
                    diag[j] -= w * h[j];
                    rhs[j] -= w * rhs[j - 1];
                }
                let mut m = vec![0.0; n];
                m[n - 1] = rhs[n - 1] / diag[n - 1];
                for j in (0..n - 1).rev() {
                    m[j] = (rhs[j] - h[j + 1] * m[j + 1]) / diag[j];
                }
                for j in 0..n {
                    s[(j + 1) * k + col] = m[j];
                }
            }
        }
        Ok(Self {
            knots: knots.to_vec(),
            dim,
            theta: vec![0.0; dim * k],
            s,
        })
    }

    /// Weights of every knot value in u(t): `w[j]` multiplies knot value j of each channel.
    fn weights(&self, t: f64, w: &mut [f64]) {
        let k = self.knots.len();
        w[..k].iter_mut().for_each(|v| *v = 0.0);
        if t <= self.knots[0] {
            w[0] = 1.0;
            return;
        }
        if t >= self.knots[k - 1] {
            w[k - 1] = 1.0;
            return;
        }
        let i = self.knots.partition_point(|&x| x <= t) - 1;
        let i = i.min(k - 2);
        let h = self.knots[i + 1] - self.knots[i];
        let a = (self.knots[i + 1] - t) / h;
        let b = 1.0 - a;
        let c = (a * a * a - a) * h * h / 6.0;
        let d = (b * b * b - b) * h * h / 6.0;
        w[i] += a;
        w[i + 1] += b;
        for j in 0..k {
            w[j] += c * self.s[i * k + j] + d * self.s[(i + 1) * k + j];
        }
    }
}

impl InputSignal for CubicSpline {
    fn dim(&self) -> usize {
        self.dim
    }
    fn n_params(&self) -> usize {
        self.theta.len()
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn set_params(&mut self, theta: &[f64]) {
        assert_eq!(
            theta.len(),
            self.theta.len(),
            "CubicSpline::set_params length"
        );
        self.theta.copy_from_slice(theta);
    }
    fn eval(&self, t: f64, u: &mut [f64]) {
        let k = self.knots.len();
        // Stack buffer for small knot counts, heap otherwise.
        let mut small = [0.0; 64];
        let mut big = Vec::new();
        let w: &mut [f64] = if k <= 64 {
            &mut small[..k]
        } else {
            big.resize(k, 0.0);
            &mut big
        };
        self.weights(t, w);
        for ch in 0..self.dim {
            u[ch] = (0..k).map(|j| w[j] * self.theta[j * self.dim + ch]).sum();
        }
    }
    fn param_jacobian(&self, t: f64, out: &mut [f64]) {
        let k = self.knots.len();
        let np = self.theta.len();
        out[..self.dim * np].iter_mut().for_each(|v| *v = 0.0);
        let mut w = vec![0.0; k];
        self.weights(t, &mut w);
        for ch in 0..self.dim {
            for j in 0..k {
                out[ch * np + j * self.dim + ch] = w[j];
            }
        }
    }
    fn breakpoints(&self) -> &[f64] {
        &self.knots
    }
    fn polynomial_degree(&self) -> Option<usize> {
        Some(3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_spline_interpolates_knots_and_is_c2() {
        let knots = [0.0, 0.3, 0.5, 1.1, 1.4];
        let mut s = CubicSpline::new(&knots, 1).unwrap();
        let vals = [1.0, -2.0, 0.5, 3.0, -1.0];
        s.set_params(&vals);
        let mut u = [0.0];
        for (i, &t) in knots.iter().enumerate() {
            s.eval(t, &mut u);
            assert!((u[0] - vals[i]).abs() < 1e-12);
        }
        // continuity of first and second derivative at an interior knot
        let f = |t: f64| {
            let mut u = [0.0];
            s.eval(t, &mut u);
            u[0]
        };
        let h = 1e-4;
        for &t in &knots[1..4] {
            let dl = (3.0 * f(t) - 4.0 * f(t - h) + f(t - 2.0 * h)) / (2.0 * h);
            let dr = (-3.0 * f(t) + 4.0 * f(t + h) - f(t + 2.0 * h)) / (2.0 * h);
            assert!((dl - dr).abs() < 1e-4, "C1 at {t}: {dl} vs {dr}");
            let d2l = (f(t) - 2.0 * f(t - h) + f(t - 2.0 * h)) / (h * h);
            let d2r = (f(t) - 2.0 * f(t + h) + f(t + 2.0 * h)) / (h * h);
            assert!(
                (d2l - d2r).abs() < 0.05 * (1.0 + d2l.abs()),
                "C2 at {t}: {d2l} vs {d2r}"
            );
        }
        // natural end condition: second derivative ~ 0 at the first knot (from the right)
        let t = knots[0];
        let d2 = (f(t) - 2.0 * f(t + h) + f(t + 2.0 * h)) / (h * h);
        assert!(d2.abs() < 0.05, "natural end: {d2}");
    }

    #[test]
    fn cubic_spline_jacobian_matches_linearity() {
        let knots = [0.0, 0.2, 0.7, 1.0];
        let mut s = CubicSpline::new(&knots, 2).unwrap();
        let theta: Vec<f64> = (0..8).map(|i| (i as f64 * 0.7).sin()).collect();
        s.set_params(&theta);
        let t = 0.45;
        let mut jac = vec![0.0; 2 * 8];
        s.param_jacobian(t, &mut jac);
        let mut u = [0.0; 2];
        s.eval(t, &mut u);
        for ch in 0..2 {
            let lin: f64 = (0..8).map(|j| jac[ch * 8 + j] * theta[j]).sum();
            assert!((lin - u[ch]).abs() < 1e-13);
        }
    }
}
