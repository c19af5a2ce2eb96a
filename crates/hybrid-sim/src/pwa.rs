//! Piecewise-affine hybrid systems: affine modes `x' = A x + B u + c`, hyperplane guards
//! `g(x) = a . x + b` and affine resets `x+ = M x- + r`.

use ndarray::{ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

use pwa_core::dense;

use crate::SimError;

/// An affine mode `x' = A x + B u + c` (row-major storage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AffineMode {
    n: usize,
    p: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
}

impl AffineMode {
    /// From `A` (`n x n`), `B` (`n x p`) and `c` (`n`).
    pub fn new(
        a: ArrayView2<'_, f64>,
        b: ArrayView2<'_, f64>,
        c: ArrayView1<'_, f64>,
    ) -> Result<Self, SimError> {
        let (n, n2) = a.dim();
        let (nb, p) = b.dim();
        if n == 0 || n2 != n || nb != n || c.len() != n {
            return Err(SimError::InvalidModel(format!(
                "AffineMode: A is {n} x {n2}, B is {nb} x {p}, c has {} entries (need n x n, n x p, n with n >= 1)",
                c.len()
            )));
        }
        Self::from_rows(
            n,
            p,
            a.iter().copied().collect(),
            b.iter().copied().collect(),
            c.to_vec(),
        )
    }

    /// From row-major data.
    pub fn from_rows(
        n: usize,
        p: usize,
        a: Vec<f64>,
        b: Vec<f64>,
        c: Vec<f64>,
    ) -> Result<Self, SimError> {
        if n == 0 || a.len() != n * n || b.len() != n * p || c.len() != n {
            return Err(SimError::InvalidModel(format!(
                "AffineMode: n = {n}, p = {p}, but A has {} entries, B {}, c {}",
                a.len(),
                b.len(),
                c.len()
            )));
        }
        for (name, v) in [("A", &a), ("B", &b), ("c", &c)] {
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(SimError::InvalidModel(format!(
                    "AffineMode: {name} entry {k} is not finite"
                )));
            }
        }
        Ok(Self { n, p, a, b, c })
    }

    /// Continuous-time mode whose exact zero-order-hold discretization with period `dt` is
    /// `x[k+1] = Ad x[k] + Bd u[k] + gd`: the matrix logarithm of `[[Ad, Bd, gd], [0, I, 0], [0, 0, 1]]`
    /// divided by `dt` is `[[A, B, c], [0, 0, 0]]`. Needs no eigenvalue of `Ad` on the closed negative real axis.
    pub fn from_discrete_zoh(
        ad: ArrayView2<'_, f64>,
        bd: ArrayView2<'_, f64>,
        gd: ArrayView1<'_, f64>,
        dt: f64,
    ) -> Result<Self, SimError> {
        let (n, n2) = ad.dim();
        let (nb, p) = bd.dim();
        if n == 0 || n2 != n || nb != n || gd.len() != n {
            return Err(SimError::InvalidModel(format!(
                "from_discrete_zoh: Ad is {n} x {n2}, Bd is {nb} x {p}, gd has {} entries",
                gd.len()
            )));
        }
        if !(dt > 0.0) || !dt.is_finite() {
            return Err(SimError::InvalidArgument(format!(
                "from_discrete_zoh: sample period dt = {dt} must be positive"
            )));
        }
        let l = dense::zoh_log(ad, bd, gd)? / dt;
        let a = (0..n * n).map(|k| l[[k / n, k % n]]).collect();
        let b = (0..n * p).map(|k| l[[k / p, n + k % p]]).collect();
        let c = (0..n).map(|i| l[[i, n + p]]).collect();
        Self::from_rows(n, p, a, b, c)
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Input dimension p.
    pub fn p(&self) -> usize {
        self.p
    }
    /// `A`, row-major `n x n`.
    pub fn a(&self) -> &[f64] {
        &self.a
    }
    /// `B`, row-major `n x p`.
    pub fn b(&self) -> &[f64] {
        &self.b
    }
    /// `c`.
    pub fn c(&self) -> &[f64] {
        &self.c
    }
    /// `A` as an ndarray view.
    pub fn a_view(&self) -> ArrayView2<'_, f64> {
        ArrayView2::from_shape((self.n, self.n), &self.a).expect("shape")
    }
    /// `B` as an ndarray view.
    pub fn b_view(&self) -> ArrayView2<'_, f64> {
        ArrayView2::from_shape((self.n, self.p), &self.b).expect("shape")
    }

    /// `dx = A x + B u + c`.
    pub fn eval(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        dx.copy_from_slice(&self.c);
        dense::mat_vec_add(self.n, self.n, &self.a, x, dx);
        if self.p > 0 {
            dense::mat_vec_add(self.n, self.p, &self.b, u, dx);
        }
    }
}

/// A hyperplane guard `g(x) = normal . x + offset` (`>= 0` inside the mode's domain) with an affine
/// reset `x+ = reset_matrix x- + reset_offset` into mode `target`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HyperplaneGuard {
    /// Normal a (length n of the source mode).
    pub normal: Vec<f64>,
    /// Offset b.
    pub offset: f64,
    /// Target mode.
    pub target: usize,
    /// Reset matrix M, row-major `n_target x n_source`.
    pub reset_matrix: Vec<f64>,
    /// Reset offset r (length `n_target`).
    pub reset_offset: Vec<f64>,
}

impl HyperplaneGuard {
    /// Guard with identity reset (`n_target = n_source`).
    pub fn identity_reset(normal: Vec<f64>, offset: f64, target: usize) -> Self {
        let n = normal.len();
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            m[i * n + i] = 1.0;
        }
        Self {
            normal,
            offset,
            target,
            reset_matrix: m,
            reset_offset: vec![0.0; n],
        }
    }

    /// `g(x) = a . x + b`.
    pub fn value(&self, x: &[f64]) -> f64 {
        let mut s = self.offset;
        for (a, v) in self.normal.iter().zip(x) {
            s += a * v;
        }
        s
    }
}

/// A piecewise-affine hybrid system: affine modes, hyperplane guards, affine resets.
///
/// This is the continuous-time form of an identified PWA model (Section 3.1) and of the hopper.
/// Simulate it with [`crate::ExactFlow`] (exact, fast) or [`crate::Rk45`] (general).
///
/// ```
/// use hybrid_sim::{AffineMode, HyperplaneGuard, PwaHybrid};
/// // Bouncing ball: x = (height, velocity), x' = (v, -g); guard h >= 0; reset v+ = -0.9 v-.
/// let mode = AffineMode::from_rows(2, 0, vec![0.0, 1.0, 0.0, 0.0], vec![], vec![0.0, -9.81]).unwrap();
/// let mut sys = PwaHybrid::new(0);
/// let m = sys.add_mode(mode).unwrap();
/// sys.add_guard(m, HyperplaneGuard {
///     normal: vec![1.0, 0.0], offset: 0.0, target: m,
///     reset_matrix: vec![1.0, 0.0, 0.0, -0.9], reset_offset: vec![0.0, 0.0],
/// }).unwrap();
/// assert_eq!(sys.modes().len(), 1);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PwaHybrid {
    p: usize,
    modes: Vec<AffineMode>,
    guards: Vec<Vec<HyperplaneGuard>>,
    names: Vec<String>,
}

impl PwaHybrid {
    /// Empty system with input dimension p.
    pub fn new(p: usize) -> Self {
        Self {
            p,
            modes: Vec::new(),
            guards: Vec::new(),
            names: Vec::new(),
        }
    }

    /// Add a mode; returns its index.
    pub fn add_mode(&mut self, mode: AffineMode) -> Result<usize, SimError> {
        self.add_named_mode(&format!("mode {}", self.modes.len()), mode)
    }

    /// Add a mode with a name; returns its index.
    pub fn add_named_mode(&mut self, name: &str, mode: AffineMode) -> Result<usize, SimError> {
        if mode.p != self.p {
            return Err(SimError::InvalidModel(format!(
                "PwaHybrid: mode `{name}` has input dimension {}, the system has {}",
                mode.p, self.p
            )));
        }
        self.modes.push(mode);
        self.guards.push(Vec::new());
        self.names.push(name.to_string());
        Ok(self.modes.len() - 1)
    }

    /// Add a guard to `mode` (the target must exist already); returns its index within the mode.
    pub fn add_guard(&mut self, mode: usize, guard: HyperplaneGuard) -> Result<usize, SimError> {
        let nm = self.modes.len();
        if mode >= nm || guard.target >= nm {
            return Err(SimError::InvalidModel(format!(
                "PwaHybrid: guard from mode {mode} to mode {}, but there are {nm} modes",
                guard.target
            )));
        }
        let n = self.modes[mode].n;
        let nt = self.modes[guard.target].n;
        if guard.normal.len() != n
            || guard.reset_matrix.len() != nt * n
            || guard.reset_offset.len() != nt
        {
            return Err(SimError::InvalidModel(format!(
                "PwaHybrid: guard {} of mode {mode}: normal has {} entries (need {n}), reset matrix {} (need {nt} x {n}), reset offset {} (need {nt})",
                self.guards[mode].len(),
                guard.normal.len(),
                guard.reset_matrix.len(),
                guard.reset_offset.len()
            )));
        }
        let finite = guard.normal.iter().all(|v| v.is_finite())
            && guard.offset.is_finite()
            && guard.reset_matrix.iter().all(|v| v.is_finite())
            && guard.reset_offset.iter().all(|v| v.is_finite());
        if !finite {
            return Err(SimError::InvalidModel(format!(
                "PwaHybrid: guard {} of mode {mode} has a non-finite entry",
                self.guards[mode].len()
            )));
        }
        if guard.normal.iter().all(|v| *v == 0.0) {
            return Err(SimError::InvalidModel(format!(
                "PwaHybrid: guard {} of mode {mode} has a zero normal",
                self.guards[mode].len()
            )));
        }
        self.guards[mode].push(guard);
        Ok(self.guards[mode].len() - 1)
    }

    /// Input dimension p.
    pub fn p(&self) -> usize {
        self.p
    }
    /// The modes.
    pub fn modes(&self) -> &[AffineMode] {
        &self.modes
    }
    /// Guards of a mode.
    pub fn guards(&self, mode: usize) -> &[HyperplaneGuard] {
        &self.guards[mode]
    }
}

impl crate::HybridSystem for PwaHybrid {
    fn n_modes(&self) -> usize {
        self.modes.len()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.modes[mode].n
    }
    fn input_dim(&self) -> usize {
        self.p
    }
    fn vector_field(&self, mode: usize, _t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        self.modes[mode].eval(x, u, dx)
    }
    fn jacobian_x(&self, mode: usize, _t: f64, _x: &[f64], _u: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.modes[mode].a)
    }
    fn jacobian_u(&self, mode: usize, _t: f64, _x: &[f64], _u: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.modes[mode].b)
    }
    fn n_guards(&self, mode: usize) -> usize {
        self.guards[mode].len()
    }
    fn guard(&self, mode: usize, guard: usize, x: &[f64]) -> f64 {
        self.guards[mode][guard].value(x)
    }
    fn guard_gradient(&self, mode: usize, guard: usize, _x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.guards[mode][guard].normal)
    }
    fn guard_target(&self, mode: usize, guard: usize) -> usize {
        self.guards[mode][guard].target
    }
    fn reset(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let g = &self.guards[mode][guard];
        let nt = g.reset_offset.len();
        out.copy_from_slice(&g.reset_offset);
        dense::mat_vec_add(nt, x.len(), &g.reset_matrix, x, out);
    }
    fn reset_jacobian(&self, mode: usize, guard: usize, _x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.guards[mode][guard].reset_matrix)
    }
    fn mode_name(&self, mode: usize) -> String {
        self.names[mode].clone()
    }
    fn affine_mode(&self, mode: usize) -> Option<&AffineMode> {
        Some(&self.modes[mode])
    }
}
