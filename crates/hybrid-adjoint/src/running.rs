//! Continuous running costs (footnote 1 of the paper): an extra state `z' = L(t, x, u)` kept
//! by every reset and ignored by every guard, and the cost `phi(x(t_f)) + z(t_f)`. The costate
//! of `z` is 1 throughout; [`crate::Adjoint::gradient`] on the augmented execution with
//! [`WithRunningCost::final_gradient`] gives the gradient, including the `(L+ - L-) Dg / (Dg F-)`
//! term of each jump (from the `z` row of `F+ - DR F-`).

use std::borrow::Cow;

use hybrid_sim::{Execution, HybridSystem};

use crate::error::AdjointError;

/// A running cost `L(t, x, u)` with its gradients, per mode. `x` is the wrapped system's state
/// (system parameters included, if it has any).
pub trait RunningCost: Send + Sync {
    /// `L(t, x, u)` in `mode`.
    fn value(&self, mode: usize, t: f64, x: &[f64], u: &[f64]) -> f64;
    /// `D_x L` (length of `x`).
    fn gradient_x(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]);
    /// `D_u L` (length of `u`).
    fn gradient_u(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]);
}

/// `L = sum_i q_i x_i^2 + sum_j r_j u_j^2` in every mode; `q` weighs the first `q.len()` state
/// coordinates (the others, e.g. appended parameters, are free), `r` has one weight per input.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiagonalQuadratic {
    /// State weights `q` (no default: part of the problem).
    pub state_weights: Vec<f64>,
    /// Input weights `r`.
    pub input_weights: Vec<f64>,
}

impl RunningCost for DiagonalQuadratic {
    fn value(&self, _mode: usize, _t: f64, x: &[f64], u: &[f64]) -> f64 {
        let a: f64 = self
            .state_weights
            .iter()
            .zip(x)
            .map(|(q, v)| q * v * v)
            .sum();
        let b: f64 = self
            .input_weights
            .iter()
            .zip(u)
            .map(|(r, v)| r * v * v)
            .sum();
        a + b
    }
    fn gradient_x(&self, _mode: usize, _t: f64, x: &[f64], _u: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        for (o, (q, v)) in out.iter_mut().zip(self.state_weights.iter().zip(x)) {
            *o = 2.0 * q * v;
        }
    }
    fn gradient_u(&self, _mode: usize, _t: f64, _x: &[f64], u: &[f64], out: &mut [f64]) {
        for (o, (r, v)) in out.iter_mut().zip(self.input_weights.iter().zip(u)) {
            *o = 2.0 * r * v;
        }
    }
}

/// Any [`HybridSystem`] with the running-cost state `z` appended to its state, before the
/// wrapped system's own parameters (if any): the state is `(x, z, theta)`, so the parameters
/// stay last and [`crate::Gradient::d_system`] keeps its meaning; `d_x0` is then over `(x, z)`
/// (its last entry, the costate of `z`, is 1).
///
/// ```
/// use hybrid_adjoint::{Adjoint, DiagonalQuadratic, Gradient, WithRunningCost};
/// use hybrid_sim::{AffineMode, ConstantInput, Integrator, PwaHybrid, Rk45, SimSettings, Start};
/// // x' = -x, L = x^2: int_0^T x^2 = x0^2 (1 - e^{-2T}) / 2, d/dx0 = x0 (1 - e^{-2T}).
/// let mut sys = PwaHybrid::new(0);
/// sys.add_mode(AffineMode::from_rows(1, 0, vec![-1.0], vec![], vec![0.0]).unwrap()).unwrap();
/// let cost = DiagonalQuadratic { state_weights: vec![1.0], input_weights: vec![] };
/// let with = WithRunningCost::quadratic(sys, cost).unwrap();
/// let none = ConstantInput::new(vec![]);
/// let x0 = with.initial_state(&[2.0]);
/// let exec = Rk45::new(SimSettings::with_tolerances(1e-12, 1e-14)).unwrap()
///     .simulate(&with, &none, &Start::new(0, 0.0, &x0), 1.0).unwrap();
/// let mut g = Gradient::default();
/// Adjoint::default().gradient(&with, &exec, &none, &with.final_gradient(&[0.0]), &[], &mut g).unwrap();
/// let e = (-2.0f64).exp();
/// assert!((with.integral(&exec) - 2.0 * (1.0 - e)).abs() < 1e-9);
/// assert!((g.d_x0[0] - 2.0 * (1.0 - e)).abs() < 1e-6);
/// ```
#[derive(Debug, Clone)]
pub struct WithRunningCost<S, L> {
    sys: S,
    cost: L,
}

impl<S: HybridSystem, L: RunningCost> WithRunningCost<S, L> {
    /// Wrap a system and a running cost.
    pub fn new(sys: S, cost: L) -> Self {
        Self { sys, cost }
    }
    /// The wrapped system.
    pub fn system(&self) -> &S {
        &self.sys
    }
    /// The running cost.
    pub fn cost(&self) -> &L {
        &self.cost
    }

    /// Index of `z` in the state of `mode`.
    fn z_index(&self, mode: usize) -> usize {
        self.sys.state_dim(mode) - self.sys.n_system_params()
    }

    /// The augmented initial state: `x0` (the wrapped system's state) with `z = 0` inserted.
    pub fn initial_state(&self, x0: &[f64]) -> Vec<f64> {
        let nz = x0.len().saturating_sub(self.sys.n_system_params());
        let mut v = x0.to_vec();
        v.insert(nz, 0.0);
        v
    }

    /// The final gradient of `phi(x(t_f)) + z(t_f)` for [`crate::Adjoint::gradient`], from
    /// `dphi` over the wrapped system's final state (with or without its parameters): `1` for
    /// `z` inserted after the physical state.
    pub fn final_gradient(&self, dphi: &[f64]) -> Vec<f64> {
        let q = self.sys.n_system_params();
        let with_params =
            q > 0 && (0..self.sys.n_modes()).any(|m| self.sys.state_dim(m) == dphi.len());
        let mut v = dphi.to_vec();
        v.insert(dphi.len() - if with_params { q } else { 0 }, 1.0);
        v
    }

    /// `int_{t0}^{t_f} L dt = z(t_f) - z(t0)` along an execution of this system.
    pub fn integral(&self, exec: &Execution) -> f64 {
        match (exec.segments.first(), exec.segments.last()) {
            (Some(a), Some(b)) => b.x_end[self.z_index(b.mode)] - a.x_start[self.z_index(a.mode)],
            _ => 0.0,
        }
    }

    /// The wrapped system's state from an augmented one (without `z`).
    fn inner<'a>(&self, mode: usize, x: &'a [f64]) -> Cow<'a, [f64]> {
        let nz = self.z_index(mode);
        if nz + 1 == x.len() {
            Cow::Borrowed(&x[..nz])
        } else {
            let mut v = x[..nz].to_vec();
            v.extend_from_slice(&x[nz + 1..]);
            Cow::Owned(v)
        }
    }
}

impl<S: HybridSystem> WithRunningCost<S, DiagonalQuadratic> {
    /// Check a [`DiagonalQuadratic`] against the system: `q` no longer than any mode's state,
    /// `r` of the input's length, every weight finite.
    pub fn quadratic(sys: S, cost: DiagonalQuadratic) -> Result<Self, AdjointError> {
        let nmin = (0..sys.n_modes())
            .map(|m| sys.state_dim(m))
            .min()
            .unwrap_or(0);
        if cost.state_weights.len() > nmin {
            return Err(AdjointError::InvalidInput {
                what: "DiagonalQuadratic::state_weights",
                detail: format!(
                    "{} weights but the smallest mode has {nmin} states",
                    cost.state_weights.len()
                ),
            });
        }
        if cost.input_weights.len() != sys.input_dim() {
            return Err(AdjointError::InvalidInput {
                what: "DiagonalQuadratic::input_weights",
                detail: format!(
                    "{} weights but the system has {} inputs",
                    cost.input_weights.len(),
                    sys.input_dim()
                ),
            });
        }
        if let Some(i) = cost
            .state_weights
            .iter()
            .chain(&cost.input_weights)
            .position(|v| !v.is_finite())
        {
            return Err(AdjointError::InvalidInput {
                what: "DiagonalQuadratic",
                detail: format!("weight {i} (state weights first) is not finite"),
            });
        }
        Ok(Self { sys, cost })
    }
}

/// Position in the augmented state of entry `i` of the wrapped state, with `z` at `nz`.
fn outer(i: usize, nz: usize) -> usize {
    if i < nz { i } else { i + 1 }
}

impl<S: HybridSystem, L: RunningCost> HybridSystem for WithRunningCost<S, L> {
    fn n_modes(&self) -> usize {
        self.sys.n_modes()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.sys.state_dim(mode) + 1
    }
    fn input_dim(&self) -> usize {
        self.sys.input_dim()
    }
    fn n_system_params(&self) -> usize {
        self.sys.n_system_params()
    }
    fn vector_field(&self, mode: usize, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        let (n, nz) = (x.len() - 1, self.z_index(mode));
        let xi = self.inner(mode, x);
        let mut f = vec![0.0; n];
        self.sys.vector_field(mode, t, &xi, u, &mut f);
        for i in 0..n {
            dx[outer(i, nz)] = f[i];
        }
        dx[nz] = self.cost.value(mode, t, &xi, u);
    }
    fn jacobian_x(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let (n, nz) = (x.len() - 1, self.z_index(mode));
        let na = n + 1;
        let xi = self.inner(mode, x);
        let mut j = vec![0.0; n * n];
        self.sys.jacobian_x(mode, t, &xi, u, &mut j);
        let mut gx = vec![0.0; n];
        self.cost.gradient_x(mode, t, &xi, u, &mut gx);
        out[..na * na].fill(0.0);
        for r in 0..n {
            for c in 0..n {
                out[outer(r, nz) * na + outer(c, nz)] = j[r * n + c];
            }
            out[nz * na + outer(r, nz)] = gx[r];
        }
    }
    fn jacobian_u(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let (n, nz, p) = (x.len() - 1, self.z_index(mode), u.len());
        let xi = self.inner(mode, x);
        let mut j = vec![0.0; n * p];
        self.sys.jacobian_u(mode, t, &xi, u, &mut j);
        for r in 0..n {
            let o = outer(r, nz);
            out[o * p..(o + 1) * p].copy_from_slice(&j[r * p..(r + 1) * p]);
        }
        self.cost
            .gradient_u(mode, t, &xi, u, &mut out[nz * p..(nz + 1) * p]);
    }
    fn n_guards(&self, mode: usize) -> usize {
        self.sys.n_guards(mode)
    }
    fn guard(&self, mode: usize, guard: usize, x: &[f64]) -> f64 {
        self.sys.guard(mode, guard, &self.inner(mode, x))
    }
    fn guard_gradient(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let (n, nz) = (x.len() - 1, self.z_index(mode));
        let mut g = vec![0.0; n];
        self.sys
            .guard_gradient(mode, guard, &self.inner(mode, x), &mut g);
        for i in 0..n {
            out[outer(i, nz)] = g[i];
        }
        out[nz] = 0.0;
    }
    fn guard_target(&self, mode: usize, guard: usize) -> usize {
        self.sys.guard_target(mode, guard)
    }
    fn reset(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let target = self.sys.guard_target(mode, guard);
        let (nt, nzt) = (out.len() - 1, self.z_index(target));
        let mut r = vec![0.0; nt];
        self.sys.reset(mode, guard, &self.inner(mode, x), &mut r);
        for i in 0..nt {
            out[outer(i, nzt)] = r[i];
        }
        out[nzt] = x[self.z_index(mode)];
    }
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let target = self.sys.guard_target(mode, guard);
        let (n, nz) = (x.len() - 1, self.z_index(mode));
        let (nt, nzt) = (self.sys.state_dim(target), self.z_index(target));
        let na = n + 1;
        let mut j = vec![0.0; nt * n];
        self.sys
            .reset_jacobian(mode, guard, &self.inner(mode, x), &mut j);
        out[..(nt + 1) * na].fill(0.0);
        for r in 0..nt {
            for c in 0..n {
                out[outer(r, nzt) * na + outer(c, nz)] = j[r * n + c];
            }
        }
        out[nzt * na + nz] = 1.0;
    }
    fn mode_name(&self, mode: usize) -> String {
        self.sys.mode_name(mode)
    }
}
