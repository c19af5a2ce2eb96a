//! What the costate needs from a piecewise-affine hybrid system, and the execution record it
//! runs along.

use crate::error::AdjointError;

/// The modes of a piecewise-affine hybrid system as seen by the costate: affine
/// `x' = A_m x + B_m u + c_m`, row-major slices. (Guard and reset derivatives travel with
/// each [`Transition`].)
pub trait AffineModes {
    /// Number of modes.
    fn n_modes(&self) -> usize;
    /// State dimension of `mode`.
    fn state_dim(&self, mode: usize) -> usize;
    /// Input dimension p (the same in every mode).
    fn input_dim(&self) -> usize;
    /// `A` of `mode` (n x n).
    fn a(&self, mode: usize) -> &[f64];
    /// `B` of `mode` (n x p).
    fn b(&self, mode: usize) -> &[f64];
    /// `c` of `mode` (n).
    fn c(&self, mode: usize) -> &[f64];

    /// `F(x, u)` of `mode` into `out`.
    fn vector_field(&self, mode: usize, x: &[f64], u: &[f64], out: &mut [f64]) {
        let n = self.state_dim(mode);
        let p = self.input_dim();
        let (a, b, c) = (self.a(mode), self.b(mode), self.c(mode));
        for i in 0..n {
            let mut v = c[i];
            for j in 0..n {
                v += a[i * n + j] * x[j];
            }
            for j in 0..p {
                v += b[i * p + j] * u[j];
            }
            out[i] = v;
        }
    }
}

/// One affine mode `x' = A x + B u + c`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AffineMode {
    /// n x n, row-major.
    pub a: Vec<f64>,
    /// n x p, row-major.
    pub b: Vec<f64>,
    /// n.
    pub c: Vec<f64>,
}

/// A hyperplane guard with its affine reset: from mode `from`, when `normal . x - offset`
/// crosses zero from below (negative to positive), jump to `to` with `x+ = reset x- + shift`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AffineGuard {
    /// Source mode.
    pub from: usize,
    /// Target mode.
    pub to: usize,
    /// Guard normal (length n_from).
    pub normal: Vec<f64>,
    /// Guard offset b in `g(x) = normal . x - b`.
    pub offset: f64,
    /// Reset matrix M (n_to x n_from).
    pub reset: Vec<f64>,
    /// Reset shift d (n_to).
    pub shift: Vec<f64>,
}

/// An owned piecewise-affine hybrid system (used by this crate's own exact simulator and tests).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PwaSpec {
    /// State dimension of each mode.
    pub dims: Vec<usize>,
    /// Input dimension.
    pub input_dim: usize,
    /// Modes.
    pub modes: Vec<AffineMode>,
    /// Guards with resets.
    pub guards: Vec<AffineGuard>,
}

impl PwaSpec {
    /// Checks every shape and that all entries are finite; names the offending mode or guard.
    pub fn validate(&self) -> Result<(), AdjointError> {
        let bad =
            |what: &'static str, detail: String| Err(AdjointError::InvalidInput { what, detail });
        if self.dims.len() != self.modes.len() {
            return bad(
                "PwaSpec",
                format!("{} dims for {} modes", self.dims.len(), self.modes.len()),
            );
        }
        let p = self.input_dim;
        for (m, mode) in self.modes.iter().enumerate() {
            let n = self.dims[m];
            if mode.a.len() != n * n || mode.b.len() != n * p || mode.c.len() != n {
                return bad(
                    "PwaSpec mode",
                    format!("mode {m}: A, B, c must be {n}x{n}, {n}x{p}, {n}"),
                );
            }
            if mode
                .a
                .iter()
                .chain(&mode.b)
                .chain(&mode.c)
                .any(|v| !v.is_finite())
            {
                return bad("PwaSpec mode", format!("mode {m}: non-finite entry"));
            }
        }
        for (g, guard) in self.guards.iter().enumerate() {
            if guard.from >= self.modes.len() || guard.to >= self.modes.len() {
                return bad(
                    "PwaSpec guard",
                    format!("guard {g}: mode index out of range"),
                );
            }
            let (nf, nt) = (self.dims[guard.from], self.dims[guard.to]);
            if guard.normal.len() != nf || guard.reset.len() != nt * nf || guard.shift.len() != nt {
                return bad(
                    "PwaSpec guard",
                    format!("guard {g}: normal, reset, shift must be {nf}, {nt}x{nf}, {nt}"),
                );
            }
            if guard.normal.iter().all(|v| *v == 0.0) {
                return bad("PwaSpec guard", format!("guard {g}: zero normal"));
            }
        }
        Ok(())
    }
}

impl AffineModes for PwaSpec {
    fn n_modes(&self) -> usize {
        self.modes.len()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.dims[mode]
    }
    fn input_dim(&self) -> usize {
        self.input_dim
    }
    fn a(&self, mode: usize) -> &[f64] {
        &self.modes[mode].a
    }
    fn b(&self, mode: usize) -> &[f64] {
        &self.modes[mode].b
    }
    fn c(&self, mode: usize) -> &[f64] {
        &self.modes[mode].c
    }
}

/// One transition of an execution: at time `t` through `guard`, from `mode_minus` (state
/// `x_minus`) to `mode_plus` (state `x_plus`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Transition {
    /// Event time t_i.
    pub t: f64,
    /// Guard index.
    pub guard: usize,
    /// Mode before.
    pub mode_minus: usize,
    /// Mode after.
    pub mode_plus: usize,
    /// State before (in `mode_minus` coordinates).
    pub x_minus: Vec<f64>,
    /// State after (in `mode_plus` coordinates).
    pub x_plus: Vec<f64>,
    /// `F(x-, u(t))` in `mode_minus`.
    pub f_minus: Vec<f64>,
    /// `F(x+, u(t))` in `mode_plus`.
    pub f_plus: Vec<f64>,
    /// Guard gradient `Dg(x-)` (length n of `mode_minus`).
    pub guard_gradient: Vec<f64>,
    /// Reset Jacobian `DR(x-)` (n_plus x n_minus, row-major).
    pub reset_jacobian: Vec<f64>,
}

/// The part of an execution the costate needs: start, transitions, end; plus states at
/// requested sample times (for sampled running costs).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trajectory {
    /// Initial time.
    pub t0: f64,
    /// Final time.
    pub tf: f64,
    /// Initial mode.
    pub mode0: usize,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Transitions in time order.
    pub transitions: Vec<Transition>,
    /// Final mode.
    pub mode_final: usize,
    /// Final state x(t_f).
    pub x_final: Vec<f64>,
    /// `(t, mode, x)` at requested sample times (right-continuous: after any transition at t).
    pub samples: Vec<(f64, usize, Vec<f64>)>,
    /// Near-misses of guards (hybrid-sim's `Execution::grazes`).
    pub grazes: usize,
}

impl Trajectory {
    /// Mode sequence (initial mode, then after each transition).
    pub fn modes(&self) -> Vec<usize> {
        std::iter::once(self.mode0)
            .chain(self.transitions.iter().map(|e| e.mode_plus))
            .collect()
    }
}
