//! Gradients with respect to parameters of the system itself (Section 3.3): the parameters
//! `theta` are appended to the state with zero dynamics, `F_Theta(x, theta) = (F(x; theta), 0)`,
//! `R_Theta(x, theta) = (R(x; theta), theta)`, guards `g(x; theta)`. The augmented system is an
//! ordinary hybrid-sim [`HybridSystem`] that declares its parameters
//! ([`HybridSystem::n_system_params`]), so hybrid-sim records the augmented `F-, F+, Dg, DR` at
//! each event and [`crate::Adjoint::gradient`] propagates the costate of the `theta` block, jump
//! terms included; `dJ/dtheta` is that costate at `t0` ([`crate::Gradient::d_system`]).

use hybrid_sim::{AffineMode, HybridSystem, PwaHybrid};

use crate::error::AdjointError;

/// A hybrid system whose vector fields, guards and resets depend on a parameter vector
/// `theta` (length [`ParametricModel::n_params`]), with Jacobians in `x` and `theta`.
///
/// The Jacobians are written as the top rows of the augmented state `(x, theta)`'s Jacobians,
/// so that [`ParamAugmented`] needs no scratch memory: `[D_x F | D_theta F]` is `n x (n + q)`
/// row-major, `(D_x g, D_theta g)` has length `n + q`, `[D_x R | D_theta R]` is
/// `n_target x (n + q)` row-major.
pub trait ParametricModel: Send + Sync {
    /// Number of discrete modes.
    fn n_modes(&self) -> usize;
    /// State dimension `n` of a mode (without the parameters).
    fn state_dim(&self, mode: usize) -> usize;
    /// Input dimension p.
    fn input_dim(&self) -> usize;
    /// Number of system parameters q.
    fn n_params(&self) -> usize;
    /// `dx = F_mode(t, x, u; theta)`.
    fn vector_field(
        &self,
        mode: usize,
        t: f64,
        x: &[f64],
        theta: &[f64],
        u: &[f64],
        dx: &mut [f64],
    );
    /// `[D_x F | D_theta F]`, row-major `n x (n + q)`.
    fn jacobian(&self, mode: usize, t: f64, x: &[f64], theta: &[f64], u: &[f64], out: &mut [f64]);
    /// `D_u F`, row-major `n x p`.
    fn jacobian_u(&self, mode: usize, t: f64, x: &[f64], theta: &[f64], u: &[f64], out: &mut [f64]);
    /// Number of guards of a mode.
    fn n_guards(&self, mode: usize) -> usize;
    /// Guard value `g(x; theta)`, `>= 0` inside the domain.
    fn guard(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64]) -> f64;
    /// `(D_x g, D_theta g)`, length `n + q`.
    fn guard_gradient(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64], out: &mut [f64]);
    /// Mode entered when the guard fires.
    fn guard_target(&self, mode: usize, guard: usize) -> usize;
    /// Reset `x+ = R(x-; theta)` (target mode's dimension).
    fn reset(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64], out: &mut [f64]);
    /// `[D_x R | D_theta R]`, row-major `n_target x (n + q)`.
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64], out: &mut [f64]);
    /// Mode name for messages.
    fn mode_name(&self, mode: usize) -> String {
        format!("mode {mode}")
    }
}

/// The augmented hybrid system with state `(x, theta)` and `theta' = 0`, reset `theta+ = theta`.
/// Simulate it with hybrid-sim's `Rk45` from `(x0, theta)` (see [`ParamAugmented::initial_state`]);
/// [`crate::Adjoint::gradient`] then gives `d_x0`, `d_input` and `d_system` at once.
///
/// ```
/// use hybrid_adjoint::{Adjoint, AffineEntry, AffineParams, Gradient, ParamAugmented};
/// use hybrid_sim::{AffineMode, ConstantInput, Integrator, PwaHybrid, Rk45, SimSettings, Start};
/// // x' = a x with theta = a: x(T) = x0 e^{aT}, so dx(T)/da = T x(T) and dx(T)/dx0 = e^{aT}.
/// let mut sys = PwaHybrid::new(0);
/// sys.add_mode(AffineMode::from_rows(1, 0, vec![-0.5], vec![], vec![0.0]).unwrap()).unwrap();
/// let model = AffineParams::new(sys, vec![AffineEntry::A { mode: 0, row: 0, col: 0 }]).unwrap();
/// let aug = ParamAugmented::new(model);
/// let none = ConstantInput::new(vec![]);
/// let x0 = aug.initial_state(&[2.0], &[-0.5]).unwrap();
/// let exec = Rk45::new(SimSettings::with_tolerances(1e-12, 1e-14)).unwrap()
///     .simulate(&aug, &none, &Start::new(0, 0.0, &x0), 1.0).unwrap();
/// let mut g = Gradient::default();
/// Adjoint::default().gradient(&aug, &exec, &none, &[1.0], &[], &mut g).unwrap();
/// let xt = 2.0 * (-0.5f64).exp();
/// assert!((g.d_system[0] - xt).abs() < 1e-6 && (g.d_x0[0] - xt / 2.0).abs() < 1e-8);
/// ```
#[derive(Debug, Clone)]
pub struct ParamAugmented<M> {
    model: M,
}

impl<M: ParametricModel> ParamAugmented<M> {
    /// Wrap a parametric model.
    pub fn new(model: M) -> Self {
        Self { model }
    }
    /// The wrapped model.
    pub fn model(&self) -> &M {
        &self.model
    }
    /// Augmented initial state `(x0, theta)`.
    pub fn initial_state(&self, x0: &[f64], theta: &[f64]) -> Result<Vec<f64>, AdjointError> {
        let q = self.model.n_params();
        if theta.len() != q {
            return Err(AdjointError::InvalidInput {
                what: "theta",
                detail: format!("length {} but the model has {q} parameters", theta.len()),
            });
        }
        let mut v = x0.to_vec();
        v.extend_from_slice(theta);
        Ok(v)
    }
}

impl<M: ParametricModel> HybridSystem for ParamAugmented<M> {
    fn n_modes(&self) -> usize {
        self.model.n_modes()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.model.state_dim(mode) + self.model.n_params()
    }
    fn input_dim(&self) -> usize {
        self.model.input_dim()
    }
    fn vector_field(&self, mode: usize, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        let n = self.model.state_dim(mode);
        let (xs, th) = x.split_at(n);
        self.model.vector_field(mode, t, xs, th, u, &mut dx[..n]);
        dx[n..].fill(0.0);
    }
    fn jacobian_x(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let n = self.model.state_dim(mode);
        let na = x.len();
        let (xs, th) = x.split_at(n);
        self.model.jacobian(mode, t, xs, th, u, &mut out[..n * na]);
        out[n * na..].fill(0.0);
    }
    fn jacobian_u(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let n = self.model.state_dim(mode);
        let p = self.model.input_dim();
        let (xs, th) = x.split_at(n);
        self.model.jacobian_u(mode, t, xs, th, u, &mut out[..n * p]);
        out[n * p..].fill(0.0);
    }
    fn n_guards(&self, mode: usize) -> usize {
        self.model.n_guards(mode)
    }
    fn guard(&self, mode: usize, guard: usize, x: &[f64]) -> f64 {
        let (xs, th) = x.split_at(self.model.state_dim(mode));
        self.model.guard(mode, guard, xs, th)
    }
    fn guard_gradient(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let (xs, th) = x.split_at(self.model.state_dim(mode));
        self.model.guard_gradient(mode, guard, xs, th, out)
    }
    fn guard_target(&self, mode: usize, guard: usize) -> usize {
        self.model.guard_target(mode, guard)
    }
    fn reset(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let (xs, th) = x.split_at(self.model.state_dim(mode));
        let nt = self.model.state_dim(self.model.guard_target(mode, guard));
        self.model.reset(mode, guard, xs, th, &mut out[..nt]);
        out[nt..].copy_from_slice(th);
    }
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        let n = self.model.state_dim(mode);
        let na = x.len();
        let (xs, th) = x.split_at(n);
        let nt = self.model.state_dim(self.model.guard_target(mode, guard));
        self.model
            .reset_jacobian(mode, guard, xs, th, &mut out[..nt * na]);
        out[nt * na..].fill(0.0);
        for k in 0..th.len() {
            out[(nt + k) * na + n + k] = 1.0;
        }
    }
    fn mode_name(&self, mode: usize) -> String {
        self.model.mode_name(mode)
    }
    fn n_system_params(&self) -> usize {
        self.model.n_params()
    }
}

/// One entry of an [`AffineParams`] system: an entry of a mode's `A`, `B` or `c`, the offset
/// `b` of a hyperplane guard `g = a . x + b`, or an entry of a reset `x+ = M x- + r`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AffineEntry {
    /// `A[row][col]` of `mode`.
    A {
        /// Mode index.
        mode: usize,
        /// Row.
        row: usize,
        /// Column.
        col: usize,
    },
    /// `B[row][col]` of `mode`.
    B {
        /// Mode index.
        mode: usize,
        /// Row.
        row: usize,
        /// Column (input index).
        col: usize,
    },
    /// `c[row]` of `mode`.
    C {
        /// Mode index.
        mode: usize,
        /// Row.
        row: usize,
    },
    /// Offset of guard `guard` of `mode`.
    GuardOffset {
        /// Mode index.
        mode: usize,
        /// Guard index within the mode.
        guard: usize,
    },
    /// `M[row][col]` of the reset of guard `guard` of `mode`.
    ResetMatrix {
        /// Mode index.
        mode: usize,
        /// Guard index within the mode.
        guard: usize,
        /// Row (target mode's state).
        row: usize,
        /// Column (source mode's state).
        col: usize,
    },
    /// `r[row]` of the reset of guard `guard` of `mode`.
    ResetOffset {
        /// Mode index.
        mode: usize,
        /// Guard index within the mode.
        guard: usize,
        /// Row (target mode's state).
        row: usize,
    },
}

impl AffineEntry {
    fn mode(&self) -> usize {
        match *self {
            AffineEntry::A { mode, .. }
            | AffineEntry::B { mode, .. }
            | AffineEntry::C { mode, .. }
            | AffineEntry::GuardOffset { mode, .. }
            | AffineEntry::ResetMatrix { mode, .. }
            | AffineEntry::ResetOffset { mode, .. } => mode,
        }
    }
}

/// A physical parameter of an [`AffineParams`] system that enters several entries linearly:
/// at `theta_k`, entry `e` of the system is `base_e + sum_k coef_{k,e} (theta_k - value_k)`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearParam {
    /// The parameter's value in the base system (no default).
    pub value: f64,
    /// `(entry, coefficient)` pairs (an entry may appear under several parameters).
    pub terms: Vec<(AffineEntry, f64)>,
}

/// A [`PwaHybrid`] whose entries of `A`, `B`, `c`, guard offsets and resets depend affinely
/// on parameters `theta`: either one entry per parameter ([`AffineParams::new`]) or each
/// parameter entering several entries ([`AffineParams::linear`], e.g. a hopper's stiffness
/// in `A` and `c`). Entries not mentioned keep the base system's values.
#[derive(Debug, Clone)]
pub struct AffineParams {
    base: PwaHybrid,
    theta0: Vec<f64>,
    /// `(parameter k, entry, coefficient)`.
    terms: Vec<(usize, AffineEntry, f64)>,
}

impl AffineParams {
    /// One entry per parameter, `theta0` = the base values (no duplicates).
    pub fn new(base: PwaHybrid, entries: Vec<AffineEntry>) -> Result<Self, AdjointError> {
        for (k, e) in entries.iter().enumerate() {
            if entries[..k].contains(e) {
                return Err(AdjointError::InvalidInput {
                    what: "AffineParams entries",
                    detail: format!("entry {k} ({e:?}): duplicate"),
                });
            }
        }
        let params = entries
            .iter()
            .map(|&e| LinearParam {
                value: 0.0,
                terms: vec![(e, 1.0)],
            })
            .collect();
        let mut s = Self::linear(base, params)?;
        for (k, e) in entries.iter().enumerate() {
            s.theta0[k] = s.base_value(e);
        }
        Ok(s)
    }

    /// Parameters entering entries linearly (see [`LinearParam`]).
    pub fn linear(base: PwaHybrid, params: Vec<LinearParam>) -> Result<Self, AdjointError> {
        let nm = base.modes().len();
        let mut terms = Vec::new();
        for (k, par) in params.iter().enumerate() {
            if !par.value.is_finite() {
                return Err(AdjointError::InvalidInput {
                    what: "LinearParam::value",
                    detail: format!("parameter {k}: {} is not finite", par.value),
                });
            }
            for (t, &(e, coef)) in par.terms.iter().enumerate() {
                let bad = |detail: String| AdjointError::InvalidInput {
                    what: "AffineParams entries",
                    detail: format!("parameter {k}, entry {t} ({e:?}): {detail}"),
                };
                let mode = e.mode();
                if mode >= nm {
                    return Err(bad(format!("mode out of range (system has {nm} modes)")));
                }
                let m = &base.modes()[mode];
                let (n, p) = (m.n(), m.p());
                let guards = base.guards(mode);
                let nt = |guard: usize| guards[guard].reset_offset.len();
                let ok = match e {
                    AffineEntry::A { row, col, .. } => row < n && col < n,
                    AffineEntry::B { row, col, .. } => row < n && col < p,
                    AffineEntry::C { row, .. } => row < n,
                    AffineEntry::GuardOffset { guard, .. } => guard < guards.len(),
                    AffineEntry::ResetMatrix {
                        guard, row, col, ..
                    } => guard < guards.len() && row < nt(guard) && col < n,
                    AffineEntry::ResetOffset { guard, row, .. } => {
                        guard < guards.len() && row < nt(guard)
                    }
                };
                if !ok {
                    return Err(bad(format!("index out of range (n = {n}, p = {p})")));
                }
                if !coef.is_finite() {
                    return Err(bad(format!("coefficient {coef} is not finite")));
                }
                terms.push((k, e, coef));
            }
        }
        Ok(Self {
            base,
            theta0: params.iter().map(|p| p.value).collect(),
            terms,
        })
    }

    fn base_value(&self, e: &AffineEntry) -> f64 {
        match *e {
            AffineEntry::A { mode, row, col } => {
                let m = &self.base.modes()[mode];
                m.a()[row * m.n() + col]
            }
            AffineEntry::B { mode, row, col } => {
                let m = &self.base.modes()[mode];
                m.b()[row * m.p() + col]
            }
            AffineEntry::C { mode, row } => self.base.modes()[mode].c()[row],
            AffineEntry::GuardOffset { mode, guard } => self.base.guards(mode)[guard].offset,
            AffineEntry::ResetMatrix {
                mode,
                guard,
                row,
                col,
            } => {
                let n = self.base.modes()[mode].n();
                self.base.guards(mode)[guard].reset_matrix[row * n + col]
            }
            AffineEntry::ResetOffset { mode, guard, row } => {
                self.base.guards(mode)[guard].reset_offset[row]
            }
        }
    }

    /// The base system.
    pub fn base(&self) -> &PwaHybrid {
        &self.base
    }

    /// The parameters' values in the base system.
    pub fn theta0(&self) -> Vec<f64> {
        self.theta0.clone()
    }

    /// The plain [`PwaHybrid`] at parameter values `theta` (e.g. for hybrid-sim's exact flow).
    pub fn system_at(&self, theta: &[f64]) -> Result<PwaHybrid, AdjointError> {
        if theta.len() != self.theta0.len() {
            return Err(AdjointError::InvalidInput {
                what: "theta",
                detail: format!(
                    "length {} but {} parameters",
                    theta.len(),
                    self.theta0.len()
                ),
            });
        }
        let p = self.base.p();
        let mut sys = PwaHybrid::new(p);
        for (mi, m) in self.base.modes().iter().enumerate() {
            let n = m.n();
            let (mut a, mut b, mut c) = (m.a().to_vec(), m.b().to_vec(), m.c().to_vec());
            for &(k, e, coef) in &self.terms {
                let d = coef * (theta[k] - self.theta0[k]);
                match e {
                    AffineEntry::A { mode, row, col } if mode == mi => a[row * n + col] += d,
                    AffineEntry::B { mode, row, col } if mode == mi => b[row * p + col] += d,
                    AffineEntry::C { mode, row } if mode == mi => c[row] += d,
                    _ => {}
                }
            }
            let name = self.base.mode_name(mi);
            sys.add_named_mode(&name, AffineMode::from_rows(n, p, a, b, c)?)?;
        }
        for mi in 0..self.base.modes().len() {
            let n = self.base.modes()[mi].n();
            for (gi, g) in self.base.guards(mi).iter().enumerate() {
                let mut g = g.clone();
                for &(k, e, coef) in &self.terms {
                    let d = coef * (theta[k] - self.theta0[k]);
                    match e {
                        AffineEntry::GuardOffset { mode, guard } if (mode, guard) == (mi, gi) => {
                            g.offset += d
                        }
                        AffineEntry::ResetMatrix {
                            mode,
                            guard,
                            row,
                            col,
                        } if (mode, guard) == (mi, gi) => g.reset_matrix[row * n + col] += d,
                        AffineEntry::ResetOffset { mode, guard, row }
                            if (mode, guard) == (mi, gi) =>
                        {
                            g.reset_offset[row] += d
                        }
                        _ => {}
                    }
                }
                sys.add_guard(mi, g)?;
            }
        }
        Ok(sys)
    }
}

impl ParametricModel for AffineParams {
    fn n_modes(&self) -> usize {
        self.base.modes().len()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.base.modes()[mode].n()
    }
    fn input_dim(&self) -> usize {
        self.base.p()
    }
    fn n_params(&self) -> usize {
        self.theta0.len()
    }
    fn vector_field(
        &self,
        mode: usize,
        _t: f64,
        x: &[f64],
        theta: &[f64],
        u: &[f64],
        dx: &mut [f64],
    ) {
        self.base.modes()[mode].eval(x, u, dx);
        for &(k, e, coef) in &self.terms {
            let d = coef * (theta[k] - self.theta0[k]);
            match e {
                AffineEntry::A { mode: me, row, col } if me == mode => dx[row] += d * x[col],
                AffineEntry::B { mode: me, row, col } if me == mode => dx[row] += d * u[col],
                AffineEntry::C { mode: me, row } if me == mode => dx[row] += d,
                _ => {}
            }
        }
    }
    fn jacobian(&self, mode: usize, _t: f64, x: &[f64], theta: &[f64], u: &[f64], out: &mut [f64]) {
        let m = &self.base.modes()[mode];
        let n = m.n();
        let na = n + theta.len();
        out.fill(0.0);
        for i in 0..n {
            out[i * na..i * na + n].copy_from_slice(&m.a()[i * n..(i + 1) * n]);
        }
        for &(k, e, coef) in &self.terms {
            let d = coef * (theta[k] - self.theta0[k]);
            match e {
                AffineEntry::A { mode: me, row, col } if me == mode => {
                    out[row * na + col] += d;
                    out[row * na + n + k] += coef * x[col];
                }
                AffineEntry::B { mode: me, row, col } if me == mode => {
                    out[row * na + n + k] += coef * u[col]
                }
                AffineEntry::C { mode: me, row } if me == mode => out[row * na + n + k] += coef,
                _ => {}
            }
        }
    }
    fn jacobian_u(
        &self,
        mode: usize,
        _t: f64,
        _x: &[f64],
        theta: &[f64],
        _u: &[f64],
        out: &mut [f64],
    ) {
        let m = &self.base.modes()[mode];
        out.copy_from_slice(m.b());
        for &(k, e, coef) in &self.terms {
            match e {
                AffineEntry::B { mode: me, row, col } if me == mode => {
                    out[row * m.p() + col] += coef * (theta[k] - self.theta0[k])
                }
                _ => {}
            }
        }
    }
    fn n_guards(&self, mode: usize) -> usize {
        self.base.guards(mode).len()
    }
    fn guard(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64]) -> f64 {
        let mut v = self.base.guards(mode)[guard].value(x);
        for &(k, e, coef) in &self.terms {
            if e == (AffineEntry::GuardOffset { mode, guard }) {
                v += coef * (theta[k] - self.theta0[k]);
            }
        }
        v
    }
    fn guard_gradient(
        &self,
        mode: usize,
        guard: usize,
        _x: &[f64],
        _theta: &[f64],
        out: &mut [f64],
    ) {
        let g = &self.base.guards(mode)[guard];
        let n = g.normal.len();
        out[..n].copy_from_slice(&g.normal);
        out[n..].fill(0.0);
        for &(k, e, coef) in &self.terms {
            if e == (AffineEntry::GuardOffset { mode, guard }) {
                out[n + k] += coef;
            }
        }
    }
    fn guard_target(&self, mode: usize, guard: usize) -> usize {
        self.base.guards(mode)[guard].target
    }
    fn reset(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64], out: &mut [f64]) {
        self.base.reset(mode, guard, x, out);
        for &(k, e, coef) in &self.terms {
            let d = coef * (theta[k] - self.theta0[k]);
            match e {
                AffineEntry::ResetMatrix {
                    mode: me,
                    guard: ge,
                    row,
                    col,
                } if (me, ge) == (mode, guard) => out[row] += d * x[col],
                AffineEntry::ResetOffset {
                    mode: me,
                    guard: ge,
                    row,
                } if (me, ge) == (mode, guard) => out[row] += d,
                _ => {}
            }
        }
    }
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], theta: &[f64], out: &mut [f64]) {
        let g = &self.base.guards(mode)[guard];
        let n = x.len();
        let nt = g.reset_offset.len();
        let na = n + theta.len();
        out.fill(0.0);
        for i in 0..nt {
            out[i * na..i * na + n].copy_from_slice(&g.reset_matrix[i * n..(i + 1) * n]);
        }
        for &(k, e, coef) in &self.terms {
            match e {
                AffineEntry::ResetMatrix {
                    mode: me,
                    guard: ge,
                    row,
                    col,
                } if (me, ge) == (mode, guard) => {
                    out[row * na + col] += coef * (theta[k] - self.theta0[k]);
                    out[row * na + n + k] += coef * x[col];
                }
                AffineEntry::ResetOffset {
                    mode: me,
                    guard: ge,
                    row,
                } if (me, ge) == (mode, guard) => out[row * na + n + k] += coef,
                _ => {}
            }
        }
    }
    fn mode_name(&self, mode: usize) -> String {
        self.base.mode_name(mode)
    }
}
