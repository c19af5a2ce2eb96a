//! The [`HybridSystem`] trait (Definition 1 of the paper) and a closure-based implementation.
//!
//! Conventions (see `docs/hybrid-sim.md`):
//! - mode `i` has its own state dimension `n_i`; the input dimension p is shared;
//! - the domain of mode `i` is `D_i = { x : g_ij(x) >= 0 for every guard j of mode i }`;
//! - guard j of mode i fires when `g_ij` crosses from `>= 0` to `< 0` along the flow (decreasing
//!   direction only; to trigger on an increasing function, negate it); the state then jumps to
//!   `x+ = R_ij(x-)` in mode `target(i, j)`;
//! - matrices are row-major slices (`n x n` for `D_x F`, `n x p` for `D_u F`, `n_target x n_i` for `DR`).

use std::sync::Arc;

use crate::{AffineMode, SimError};

/// A hybrid dynamical system H = (D, F, G, R) with inputs.
pub trait HybridSystem: Send + Sync {
    /// Number of discrete modes.
    fn n_modes(&self) -> usize;
    /// State dimension of a mode.
    fn state_dim(&self, mode: usize) -> usize;
    /// Input dimension p (shared by all modes).
    fn input_dim(&self) -> usize;
    /// Vector field `dx = F_mode(t, x, u)`.
    fn vector_field(&self, mode: usize, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]);
    /// `D_x F`, row-major `n x n`.
    fn jacobian_x(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]);
    /// `D_u F`, row-major `n x p`.
    fn jacobian_u(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]);
    /// Number of guards of a mode.
    fn n_guards(&self, mode: usize) -> usize;
    /// Guard function value `g(x)`; `>= 0` inside the domain.
    fn guard(&self, mode: usize, guard: usize, x: &[f64]) -> f64;
    /// Gradient of the guard function (length `n_mode`).
    fn guard_gradient(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]);
    /// Mode entered when the guard fires.
    fn guard_target(&self, mode: usize, guard: usize) -> usize;
    /// Reset map `x+ = R(x-)`; `out` has the target mode's dimension.
    fn reset(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]);
    /// Reset Jacobian `DR(x-)`, row-major `n_target x n_mode`.
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]);
    /// Optional mode names for messages and plots.
    fn mode_name(&self, mode: usize) -> String {
        format!("mode {mode}")
    }
    /// The mode's vector field when it is affine and time-invariant, `x' = A x + B u + c`
    /// (default `None`). With it, `hybrid-adjoint` propagates the costate in this mode exactly
    /// (matrix exponentials) instead of by Runge-Kutta on the dense output.
    fn affine_mode(&self, _mode: usize) -> Option<&AffineMode> {
        None
    }
    /// Number of constant system parameters carried as the last entries of every mode's
    /// state (the paper's Section 3.3: `theta' = 0`, `theta+ = theta`; default 0).
    /// `hybrid-adjoint` reports the gradient in them apart from the one in the initial state.
    fn n_system_params(&self) -> usize {
        0
    }
}

type FieldFn = dyn Fn(f64, &[f64], &[f64], &mut [f64]) + Send + Sync;
type GuardFn = dyn Fn(&[f64]) -> f64 + Send + Sync;
type VecFn = dyn Fn(&[f64], &mut [f64]) + Send + Sync;

struct FnMode {
    name: String,
    n: usize,
    f: Arc<FieldFn>,
    jx: Option<Arc<FieldFn>>,
    ju: Option<Arc<FieldFn>>,
    guards: Vec<FnGuard>,
}

struct FnGuard {
    target: usize,
    g: Arc<GuardFn>,
    grad: Arc<VecFn>,
    reset: Arc<VecFn>,
    reset_jac: Option<Arc<VecFn>>,
}

/// A hybrid system defined by closures; build it with [`FnSystem::builder`].
///
/// Jacobians that are not given are approximated by central differences with step
/// `1e-6 * max(1, |x_j|)` (relative accuracy about 1e-10 for smooth fields).
///
/// ```
/// use hybrid_sim::{FnSystem, HybridSystem};
/// // A ball falling under gravity that bounces with restitution 0.8.
/// let ball = FnSystem::builder(0)
///     .mode("flight", 2, |_t, x, _u, dx| { dx[0] = x[1]; dx[1] = -9.81; })
///     .guard(0, 0, |x| x[0], |_x, g| { g[0] = 1.0; g[1] = 0.0; }, |x, y| { y[0] = x[0]; y[1] = -0.8 * x[1]; })
///     .build()
///     .unwrap();
/// assert_eq!(ball.n_modes(), 1);
/// ```
pub struct FnSystem {
    p: usize,
    modes: Vec<FnMode>,
}

/// Builder for [`FnSystem`].
pub struct FnSystemBuilder {
    p: usize,
    modes: Vec<FnMode>,
    pending: Vec<(usize, FnGuard)>,
}

impl FnSystem {
    /// Start a system with input dimension `p`.
    pub fn builder(p: usize) -> FnSystemBuilder {
        FnSystemBuilder {
            p,
            modes: Vec::new(),
            pending: Vec::new(),
        }
    }
}

impl FnSystemBuilder {
    /// Add a mode with state dimension `n` and vector field `f(t, x, u, dx)`.
    pub fn mode(
        mut self,
        name: &str,
        n: usize,
        f: impl Fn(f64, &[f64], &[f64], &mut [f64]) + Send + Sync + 'static,
    ) -> Self {
        self.modes.push(FnMode {
            name: name.to_string(),
            n,
            f: Arc::new(f),
            jx: None,
            ju: None,
            guards: Vec::new(),
        });
        self
    }

    /// Give analytic Jacobians `D_x F` (`n x n`) and `D_u F` (`n x p`) of the last mode added.
    pub fn jacobians(
        mut self,
        jx: impl Fn(f64, &[f64], &[f64], &mut [f64]) + Send + Sync + 'static,
        ju: impl Fn(f64, &[f64], &[f64], &mut [f64]) + Send + Sync + 'static,
    ) -> Self {
        if let Some(m) = self.modes.last_mut() {
            m.jx = Some(Arc::new(jx));
            m.ju = Some(Arc::new(ju));
        }
        self
    }

    /// Add a guard of mode `from` (any mode, also one added later) firing into mode `to`:
    /// guard function `g(x)` (`>= 0` inside), its gradient, and the reset `R(x-, x+)`.
    pub fn guard(
        mut self,
        from: usize,
        to: usize,
        g: impl Fn(&[f64]) -> f64 + Send + Sync + 'static,
        grad: impl Fn(&[f64], &mut [f64]) + Send + Sync + 'static,
        reset: impl Fn(&[f64], &mut [f64]) + Send + Sync + 'static,
    ) -> Self {
        self.pending.push((
            from,
            FnGuard {
                target: to,
                g: Arc::new(g),
                grad: Arc::new(grad),
                reset: Arc::new(reset),
                reset_jac: None,
            },
        ));
        self
    }

    /// Give the analytic reset Jacobian (`n_to x n_from`, row-major) of the last guard added.
    pub fn reset_jacobian(
        mut self,
        jac: impl Fn(&[f64], &mut [f64]) + Send + Sync + 'static,
    ) -> Self {
        if let Some((_, g)) = self.pending.last_mut() {
            g.reset_jac = Some(Arc::new(jac));
        }
        self
    }

    /// Check indices and finish.
    pub fn build(mut self) -> Result<FnSystem, SimError> {
        if self.modes.is_empty() {
            return Err(SimError::InvalidModel("FnSystem: no mode".into()));
        }
        let nm = self.modes.len();
        for (k, (from, g)) in self.pending.drain(..).enumerate() {
            if from >= nm || g.target >= nm {
                return Err(SimError::InvalidModel(format!(
                    "FnSystem: guard {k} goes from mode {from} to mode {}, but there are {nm} modes",
                    g.target
                )));
            }
            self.modes[from].guards.push(g);
        }
        for (i, m) in self.modes.iter().enumerate() {
            if m.n == 0 {
                return Err(SimError::InvalidModel(format!(
                    "FnSystem: mode {i} has state dimension 0"
                )));
            }
        }
        Ok(FnSystem {
            p: self.p,
            modes: self.modes,
        })
    }
}

fn fd_step(x: f64) -> f64 {
    1e-6 * x.abs().max(1.0)
}

impl HybridSystem for FnSystem {
    fn n_modes(&self) -> usize {
        self.modes.len()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.modes[mode].n
    }
    fn input_dim(&self) -> usize {
        self.p
    }
    fn vector_field(&self, mode: usize, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        (self.modes[mode].f)(t, x, u, dx)
    }
    fn jacobian_x(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let m = &self.modes[mode];
        if let Some(j) = &m.jx {
            return j(t, x, u, out);
        }
        let n = m.n;
        let mut xp = x.to_vec();
        let mut fp = vec![0.0; n];
        let mut fm = vec![0.0; n];
        for j in 0..n {
            let h = fd_step(x[j]);
            xp[j] = x[j] + h;
            (m.f)(t, &xp, u, &mut fp);
            xp[j] = x[j] - h;
            (m.f)(t, &xp, u, &mut fm);
            xp[j] = x[j];
            for i in 0..n {
                out[i * n + j] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
    }
    fn jacobian_u(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let m = &self.modes[mode];
        if let Some(j) = &m.ju {
            return j(t, x, u, out);
        }
        let (n, p) = (m.n, self.p);
        let mut up = u.to_vec();
        let mut fp = vec![0.0; n];
        let mut fm = vec![0.0; n];
        for j in 0..p {
            let h = fd_step(u[j]);
            up[j] = u[j] + h;
            (m.f)(t, x, &up, &mut fp);
            up[j] = u[j] - h;
            (m.f)(t, x, &up, &mut fm);
            up[j] = u[j];
            for i in 0..n {
                out[i * p + j] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
    }
    fn n_guards(&self, mode: usize) -> usize {
        self.modes[mode].guards.len()
    }
    fn guard(&self, mode: usize, guard: usize, x: &[f64]) -> f64 {
        (self.modes[mode].guards[guard].g)(x)
    }
    fn guard_gradient(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        (self.modes[mode].guards[guard].grad)(x, out)
    }
    fn guard_target(&self, mode: usize, guard: usize) -> usize {
        self.modes[mode].guards[guard].target
    }
    fn reset(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        (self.modes[mode].guards[guard].reset)(x, out)
    }
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let gd = &self.modes[mode].guards[guard];
        if let Some(j) = &gd.reset_jac {
            return j(x, out);
        }
        let n = self.modes[mode].n;
        let nt = self.modes[gd.target].n;
        let mut xp = x.to_vec();
        let mut rp = vec![0.0; nt];
        let mut rm = vec![0.0; nt];
        for j in 0..n {
            let h = fd_step(x[j]);
            xp[j] = x[j] + h;
            (gd.reset)(&xp, &mut rp);
            xp[j] = x[j] - h;
            (gd.reset)(&xp, &mut rm);
            xp[j] = x[j];
            for i in 0..nt {
                out[i * n + j] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
    }
    fn mode_name(&self, mode: usize) -> String {
        self.modes[mode].name.clone()
    }
}
