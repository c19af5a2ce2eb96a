//! The costate backward along a hybrid-sim execution, and the gradient of a final cost plus
//! point costs with respect to the initial state, the input parameters and the system
//! parameters, from one call ([`Adjoint::gradient`]).
//!
//! Per segment, the costate is propagated
//!
//! - **exactly** where the mode is affine ([`HybridSystem::affine_mode`]):
//!   `lambda(t) = lambda(s) expm(A (s - t))`; the input-parameter integral
//!   `int lambda B du/dtheta dt` is exact for piecewise-constant inputs (augmented exponential
//!   of `[[A, B], [0, 0]]`, cached while `(A, B, h)` repeats) and 8-point Gauss-Legendre on
//!   sub-intervals with `||A||_1 h <= 1` otherwise (error below 1e-16 relative for polynomial
//!   inputs); no dense output is needed;
//! - **by classic Runge-Kutta 4** elsewhere, backward on the segment's dense output, with steps
//!   `h ||D_x F||_1 <= step_norm` that never straddle an input breakpoint.
//!
//! At every transition the costate jumps through the saltation matrix
//! ([`hybrid_sim::Event::costate_jump`]). Constant system parameters appended to the state
//! ([`HybridSystem::n_system_params`], e.g. [`crate::ParamAugmented`]) ride along: their
//! costate at `t0` is the gradient in them.

use hybrid_sim::{AffineMode, Execution, HybridSystem, InputSignal, Segment};
use pwa_core::dense::{expm_rm, gauss_legendre, norm1, norm2, vec_mat};

use crate::error::AdjointError;

/// A point cost `L_k` at time `t`: its derivatives in the state (of the mode active at `t`,
/// after any transition at `t`, as `Execution::state_at` gives it) and in the input. The value
/// is the caller's business.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCost {
    /// Time.
    pub t: f64,
    /// `dL/dx`: length n of the active mode, or n without the system parameters.
    pub dl_dx: Vec<f64>,
    /// `dL/du` (length p), empty when L does not depend on u.
    pub dl_du: Vec<f64>,
}

/// Settings of the Runge-Kutta costate of non-affine modes (validated by [`Adjoint::new`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdjointSettings {
    /// Backward steps satisfy `h ||D_x F||_1 <= step_norm` (default 0.05: local error about
    /// 1e-9 relative per step; 0.01 gives about 1e-12).
    pub step_norm: f64,
    /// Largest backward step in time units (default +inf).
    pub max_step: f64,
}

impl Default for AdjointSettings {
    fn default() -> Self {
        Self {
            step_norm: 0.05,
            max_step: f64::INFINITY,
        }
    }
}

/// The gradient of `J = phi(x(t_f)) + sum_k L_k` along an execution.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gradient {
    /// `dJ/dx(t0)`: the costate at `t0` (without the system parameters).
    pub d_x0: Vec<f64>,
    /// `dJ/dtheta` of the input parameters.
    pub d_input: Vec<f64>,
    /// `dJ/dtheta` of the system parameters (empty for a system without them).
    pub d_system: Vec<f64>,
    /// Transitions crossed.
    pub transitions: usize,
    /// Transitions on an input breakpoint (within 1e-12 relative): there a cost with a
    /// discontinuous input is only one-sidedly differentiable; the gradient is the one for
    /// the input value `u(t_i)` the simulator used (see docs/adjoint.md).
    pub events_on_knots: usize,
    /// Near-misses of guards in the execution (`Execution::grazes`): a small perturbation
    /// adds a transition there, so the cost is not differentiable; the gradient is the one of
    /// the execution without it. 0 at a differentiable point.
    pub grazes: usize,
}

/// Computes gradients by the costate; holds its settings and reusable buffers (no allocation
/// per call once sized, on the exact path with piecewise-constant inputs).
///
/// ```
/// use hybrid_adjoint::{Adjoint, Gradient};
/// use hybrid_sim::{AffineMode, ExactFlow, Integrator, PiecewiseConstant, PwaHybrid, SimSettings, Start};
/// // x' = u (one mode): x(1) = x0 + int u, so dx(1)/dtheta_k is piece k's length.
/// let mut sys = PwaHybrid::new(1);
/// sys.add_mode(AffineMode::from_rows(1, 1, vec![0.0], vec![1.0], vec![0.0]).unwrap()).unwrap();
/// let u = PiecewiseConstant::new(1, vec![0.0, 0.25], vec![2.0, -1.0]).unwrap();
/// let exec = ExactFlow::new(SimSettings::default()).unwrap()
///     .simulate(&sys, &u, &Start::new(0, 0.0, &[0.0]), 1.0).unwrap();
/// let mut g = Gradient::default();
/// Adjoint::default().gradient(&sys, &exec, &u, &[1.0], &[], &mut g).unwrap();
/// assert!((g.d_input[0] - 0.25).abs() < 1e-14 && (g.d_input[1] - 0.75).abs() < 1e-14);
/// assert_eq!(g.d_x0, vec![1.0]);
/// ```
#[derive(Debug, Clone)]
pub struct Adjoint {
    settings: AdjointSettings,
    ws: Workspace,
}

impl Default for Adjoint {
    fn default() -> Self {
        Self::new(AdjointSettings::default()).expect("default settings are valid")
    }
}

#[derive(Debug, Clone, Default)]
struct Workspace {
    /// Costate (and scratch of the same size).
    lam: Vec<f64>,
    lam2: Vec<f64>,
    /// Costate of the input parameters.
    mu: Vec<f64>,
    // Exact path.
    aug: Vec<f64>,
    lamq: Vec<f64>,
    w: Vec<f64>,
    jac: Vec<f64>,
    gl: Vec<(f64, f64)>,
    /// Augmented exponentials `exp(h [[A, B], [0, 0]])` (see [`Cache`]).
    cache: Cache,
    // Runge-Kutta path.
    x: Vec<f64>,
    u: Vec<f64>,
    jx: Vec<f64>,
    ju: Vec<f64>,
    lb: Vec<f64>,
    ks: [Vec<f64>; 4],
    ms: [Vec<f64>; 4],
    stage: Vec<f64>,
}

fn grow(v: &mut Vec<f64>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

impl Workspace {
    fn size(&mut self, nmax: usize, p: usize, np: usize) {
        let k = nmax + p;
        for (v, len) in [
            (&mut self.lam, k),
            (&mut self.lam2, k),
            (&mut self.aug, k * k),
            (&mut self.lamq, nmax),
            (&mut self.w, p.max(1)),
            (&mut self.jac, (p * np).max(1)),
            (&mut self.x, nmax),
            (&mut self.u, p.max(1)),
            (&mut self.jx, nmax * nmax),
            (&mut self.ju, (nmax * p).max(1)),
            (&mut self.lb, p.max(1)),
            (&mut self.stage, nmax),
        ] {
            grow(v, len);
        }
        for v in self.ks.iter_mut() {
            grow(v, nmax);
        }
        for v in self.ms.iter_mut() {
            grow(v, np);
        }
        self.mu.clear();
        self.mu.resize(np, 0.0);
        if self.gl.is_empty() {
            self.gl = gauss_legendre(8);
        }
        self.cache.generation += 1;
    }
}

/// Augmented exponentials `E = exp(h [[A, B], [0, 0]])`, kept across calls.
///
/// Within one call, pieces whose lengths agree to 64 ulps (a uniform input grid) share the
/// exponential of the first of them. Across calls, an entry is reused only for the same
/// matrix and the bit-identical length, i.e. where it equals what would be computed: the
/// gradient is the same as from a fresh [`Adjoint`], whatever was computed before.
#[derive(Debug, Clone, Default)]
struct Cache {
    /// The current call.
    generation: u64,
    entries: Vec<CacheEntry>,
}

#[derive(Debug, Clone)]
struct CacheEntry {
    /// The last call that used it.
    generation: u64,
    h: f64,
    /// `[[A, B], [0, 0]]`, `k x k`.
    aug: Vec<f64>,
    e: Vec<f64>,
}

/// Entries kept from earlier calls (the current call's entries are never evicted).
const CACHE_KEEP: usize = 64;

impl Cache {
    /// The index of `exp(h aug)` (`aug` is `k x k`), computed if not cached.
    fn get(&mut self, aug: &[f64], h: f64) -> Result<usize, AdjointError> {
        let current = self.generation;
        let tol = 64.0 * f64::EPSILON * h.abs();
        let same = |e: &CacheEntry| e.aug.as_slice() == aug;
        if let Some(i) = self
            .entries
            .iter()
            .position(|e| e.generation == current && (e.h - h).abs() <= tol && same(e))
        {
            return Ok(i);
        }
        if let Some(i) = self
            .entries
            .iter()
            .position(|e| e.h.to_bits() == h.to_bits() && same(e))
        {
            self.entries[i].generation = current;
            return Ok(i);
        }
        let k = (aug.len() as f64).sqrt() as usize;
        let scaled: Vec<f64> = aug.iter().map(|v| v * h).collect();
        let entry = CacheEntry {
            generation: current,
            h,
            aug: aug.to_vec(),
            e: expm_rm(k, &scaled)?,
        };
        let oldest = (0..self.entries.len())
            .filter(|&i| self.entries[i].generation != current)
            .min_by_key(|&i| self.entries[i].generation);
        match oldest {
            Some(i) if self.entries.len() >= CACHE_KEEP => {
                self.entries[i] = entry;
                Ok(i)
            }
            _ => {
                self.entries.push(entry);
                Ok(self.entries.len() - 1)
            }
        }
    }
}

impl Adjoint {
    /// Checks the settings (positive `step_norm` and `max_step`).
    pub fn new(settings: AdjointSettings) -> Result<Self, AdjointError> {
        if !(settings.step_norm > 0.0 && settings.step_norm.is_finite() && settings.max_step > 0.0)
        {
            return Err(AdjointError::InvalidInput {
                what: "AdjointSettings",
                detail: format!(
                    "step_norm = {} and max_step = {} must be positive (step_norm finite)",
                    settings.step_norm, settings.max_step
                ),
            });
        }
        Ok(Self {
            settings,
            ws: Workspace::default(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &AdjointSettings {
        &self.settings
    }

    /// The gradient of `J = phi(x(t_f)) + sum_k L_k(x(t_k), u(t_k))` along `exec` (an execution
    /// of `sys` under `input`, from any integrator), given `final_gradient = dphi/dx(t_f)` (the
    /// final mode's state, with or without the system parameters) and the point costs'
    /// derivatives `points` (sorted by time, within the execution).
    ///
    /// Errors on inconsistent data (naming what), on a tangent transition
    /// (`|Dg F-| <= 1e-12 |Dg| |F-|`), on a non-affine segment without dense output, and on a
    /// non-finite result.
    pub fn gradient<S: HybridSystem + ?Sized>(
        &mut self,
        sys: &S,
        exec: &Execution,
        input: &dyn InputSignal,
        final_gradient: &[f64],
        points: &[PointCost],
        out: &mut Gradient,
    ) -> Result<(), AdjointError> {
        let q = sys.n_system_params();
        check(sys, exec, input, final_gradient, points, q)?;
        let p = sys.input_dim();
        let np = input.n_params();
        let nmax = exec.segments.iter().map(|s| s.dim()).max().unwrap_or(0);
        self.ws.size(nmax, p, np);
        let knots = input.breakpoints();
        out.transitions = exec.events.len();
        out.events_on_knots = 0;
        out.grazes = exec.grazes.len();

        let last = exec.segments.len() - 1;
        let n = exec.segments[last].dim();
        let ws = &mut self.ws;
        ws.lam[..n].fill(0.0);
        ws.lam[..final_gradient.len()].copy_from_slice(final_gradient);
        let mut ip = points.len();
        for si in (0..=last).rev() {
            let seg = &exec.segments[si];
            let n = seg.dim();
            let affine = sys.affine_mode(seg.mode);
            let owns = |t: f64| exec.segment_index_at(t) == Some(si);
            let mut tc = seg.t_end;
            loop {
                let tp = if ip > 0 && owns(points[ip - 1].t) {
                    points[ip - 1].t
                } else {
                    f64::NEG_INFINITY
                };
                // The latest breakpoint strictly inside (t_start, tc).
                let kb = knots.partition_point(|&k| k < tc);
                let tk = if kb > 0 && knots[kb - 1] > seg.t_start {
                    knots[kb - 1]
                } else {
                    f64::NEG_INFINITY
                };
                let tnext = tp.max(tk).max(seg.t_start);
                if tnext < tc {
                    match affine {
                        Some(mode) => {
                            propagate_exact(mode, n, tnext, tc, input, ws)?;
                        }
                        None => {
                            propagate_rk(sys, seg, n, tnext, tc, input, &self.settings, ws)?;
                        }
                    }
                    tc = tnext;
                }
                if ip > 0 && owns(points[ip - 1].t) && points[ip - 1].t >= tc {
                    add_point(&points[ip - 1], input, ws);
                    ip -= 1;
                    continue;
                }
                if tc <= seg.t_start {
                    break;
                }
            }
            if si > 0 {
                let ev = &exec.events[si - 1];
                let nm = ev.x_minus.len();
                let dgf = ev.costate_jump(&ws.lam[..n], &mut ws.lam2[..nm]);
                std::mem::swap(&mut ws.lam, &mut ws.lam2);
                let scale = norm2(&ev.guard_gradient) * norm2(&ev.f_minus);
                check_transition(si - 1, ev.t, ev.guard, dgf, scale, knots)
                    .map(|on_knot| out.events_on_knots += on_knot as usize)?;
            }
        }
        let n0 = exec.segments[0].dim();
        out.d_x0.clear();
        out.d_x0.extend_from_slice(&ws.lam[..n0 - q]);
        out.d_system.clear();
        out.d_system.extend_from_slice(&ws.lam[n0 - q..n0]);
        out.d_input.clear();
        out.d_input.extend_from_slice(&ws.mu);
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(&out.d_x0) && finite(&out.d_system) && finite(&out.d_input)) {
            return Err(AdjointError::NonFinite {
                what: "gradient",
                theta: input.params().to_vec(),
            });
        }
        Ok(())
    }
}

/// Consistency of the execution with the system, the input and the cost.
fn check<S: HybridSystem + ?Sized>(
    sys: &S,
    exec: &Execution,
    input: &dyn InputSignal,
    final_gradient: &[f64],
    points: &[PointCost],
    q: usize,
) -> Result<(), AdjointError> {
    let bad = |what: &'static str, detail: String| Err(AdjointError::InvalidInput { what, detail });
    let (Some(first), Some(last)) = (exec.segments.first(), exec.segments.last()) else {
        return bad("execution", "it has no segment".into());
    };
    if exec.events.len() + 1 != exec.segments.len() {
        return bad(
            "execution",
            format!(
                "{} events for {} segments (need one fewer)",
                exec.events.len(),
                exec.segments.len()
            ),
        );
    }
    for (i, seg) in exec.segments.iter().enumerate() {
        if seg.mode >= sys.n_modes() || seg.dim() != sys.state_dim(seg.mode) || seg.dim() < q {
            return bad(
                "execution",
                format!(
                    "segment {i}: mode {} with a state of {} entries does not match the system",
                    seg.mode,
                    seg.dim()
                ),
            );
        }
        if i > 0 {
            let ev = &exec.events[i - 1];
            let prev = &exec.segments[i - 1];
            if ev.mode_before != prev.mode
                || ev.mode_after != seg.mode
                || ev.x_minus.len() != prev.dim()
                || ev.x_plus.len() != seg.dim()
                || ev.reset_jacobian.len() != seg.dim() * prev.dim()
            {
                return bad(
                    "execution",
                    format!(
                        "event {}: modes or dimensions do not join its segments",
                        i - 1
                    ),
                );
            }
        }
    }
    if input.dim() != sys.input_dim() {
        return bad(
            "input",
            format!(
                "dimension {} but the system has {}",
                input.dim(),
                sys.input_dim()
            ),
        );
    }
    let nf = last.dim();
    if final_gradient.len() != nf && final_gradient.len() != nf - q {
        return bad(
            "final_gradient",
            format!(
                "length {} but x(t_f) has {nf} entries ({} without the system parameters)",
                final_gradient.len(),
                nf - q
            ),
        );
    }
    let p = sys.input_dim();
    for (k, pc) in points.iter().enumerate() {
        if !(pc.t >= first.t_start && pc.t <= last.t_end) || (k > 0 && pc.t < points[k - 1].t) {
            return bad(
                "point costs",
                format!(
                    "point {k} at t = {} is out of order or outside the execution",
                    pc.t
                ),
            );
        }
        if !(pc.dl_du.is_empty() || pc.dl_du.len() == p) {
            return bad(
                "point costs",
                format!(
                    "point {k}: dl_du has length {}, expected {p} or 0",
                    pc.dl_du.len()
                ),
            );
        }
        let si = exec.segment_index_at(pc.t).expect("inside the execution");
        let n = exec.segments[si].dim();
        if pc.dl_dx.len() != n && pc.dl_dx.len() != n - q {
            return bad(
                "point costs",
                format!(
                    "point {k}: dl_dx has length {}, the state at t = {} has {n} ({} without the system parameters)",
                    pc.dl_dx.len(),
                    pc.t,
                    n - q
                ),
            );
        }
    }
    Ok(())
}

/// Rejects transition `event` (at `t`, through `guard`) when crossed tangentially (`dg_f` NaN or
/// `|dg_f| <= 1e-12 scale`, `scale = |Dg| |F-|`); returns whether it falls on an input knot
/// (within `1e-12 max(|t|, 1)`).
fn check_transition(
    event: usize,
    t: f64,
    guard: usize,
    dg_f: f64,
    scale: f64,
    knots: &[f64],
) -> Result<bool, AdjointError> {
    if dg_f.is_nan() || dg_f.abs() <= 1e-12 * scale {
        return Err(AdjointError::Tangency {
            event,
            t,
            guard,
            dg_f,
        });
    }
    let tol = 1e-12 * t.abs().max(1.0);
    let k = knots.partition_point(|&k| k < t - tol);
    Ok(k < knots.len() && (knots[k] - t).abs() <= tol)
}

/// `lambda += dL/dx`, `mu += dL/du du/dtheta` for a point cost.
fn add_point(pc: &PointCost, input: &dyn InputSignal, ws: &mut Workspace) {
    for (l, d) in ws.lam.iter_mut().zip(&pc.dl_dx) {
        *l += d;
    }
    if !pc.dl_du.is_empty() {
        let (p, np) = (pc.dl_du.len(), ws.mu.len());
        input.param_jacobian(pc.t, &mut ws.jac[..p * np]);
        for j in 0..np {
            ws.mu[j] += (0..p)
                .map(|r| pc.dl_du[r] * ws.jac[r * np + j])
                .sum::<f64>();
        }
    }
}

/// `exp(h M)` of a `k x k` matrix into `out`.
fn expm_scaled(m: &[f64], k: usize, h: f64, out: &mut Vec<f64>) -> Result<(), AdjointError> {
    let scaled: Vec<f64> = m[..k * k].iter().map(|v| v * h).collect();
    *out = expm_rm(k, &scaled)?;
    Ok(())
}

/// Costate from `s1` back to `s0` within an affine mode (no breakpoint, transition or point
/// inside).
fn propagate_exact(
    mode: &AffineMode,
    n: usize,
    s0: f64,
    s1: f64,
    input: &dyn InputSignal,
    ws: &mut Workspace,
) -> Result<(), AdjointError> {
    let p = mode.p();
    let np = ws.mu.len();
    let (a, b) = (mode.a(), mode.b());
    let h = s1 - s0;
    if input.polynomial_degree() == Some(0) || p == 0 || np == 0 {
        // exp(h [[A, B], [0, 0]]) = [[E, Psi], [0, I]]; lambda_u(s0) = lambda(s1) Psi.
        let k = n + p;
        let aug = &mut ws.aug[..k * k];
        aug.fill(0.0);
        for i in 0..n {
            aug[i * k..i * k + n].copy_from_slice(&a[i * n..(i + 1) * n]);
            aug[i * k + n..i * k + n + p].copy_from_slice(&b[i * p..(i + 1) * p]);
        }
        let slot = ws.cache.get(&ws.aug[..k * k], h)?;
        // New lambda and w = lambda Psi.
        vec_mat(
            n,
            k,
            &ws.lam[..n],
            &ws.cache.entries[slot].e[..n * k],
            &mut ws.lam2[..k],
        );
        if p > 0 && np > 0 {
            input.param_jacobian(0.5 * (s0 + s1), &mut ws.jac[..p * np]);
            for j in 0..np {
                let mut v = 0.0;
                for r in 0..p {
                    v += ws.lam2[n + r] * ws.jac[r * np + j];
                }
                ws.mu[j] += v;
            }
        }
        ws.lam[..n].copy_from_slice(&ws.lam2[..n]);
        return Ok(());
    }
    // Other inputs: Gauss-Legendre on sub-intervals with ||A|| h_sub <= 1.
    let nsub = ((norm1(n, a) * h).ceil() as usize).max(1);
    let hs = h / nsub as f64;
    let mut e = Vec::new();
    for sidx in (0..nsub).rev() {
        let lo = s0 + sidx as f64 * hs;
        let hi = if sidx + 1 == nsub { s1 } else { lo + hs };
        let hh = hi - lo;
        for q in 0..ws.gl.len() {
            let (xq, wq) = ws.gl[q];
            let tq = lo + xq * hh;
            expm_scaled(a, n, hi - tq, &mut e)?;
            vec_mat(n, n, &ws.lam[..n], &e, &mut ws.lamq[..n]);
            // w = lambda(tq) B
            vec_mat(n, p, &ws.lamq[..n], b, &mut ws.w[..p]);
            input.param_jacobian(tq, &mut ws.jac[..p * np]);
            for j in 0..np {
                let mut v = 0.0;
                for r in 0..p {
                    v += ws.w[r] * ws.jac[r * np + j];
                }
                ws.mu[j] += wq * hh * v;
            }
        }
        expm_scaled(a, n, hh, &mut e)?;
        vec_mat(n, n, &ws.lam[..n], &e, &mut ws.lam2[..n]);
        ws.lam[..n].copy_from_slice(&ws.lam2[..n]);
    }
    Ok(())
}

/// `k = -lambda D_x F` and `m = lambda D_u F du/dtheta` at time `t` of the input piece
/// `(t0, t1)` (the input is evaluated strictly inside it: a stage on a knot must see the
/// piece's own polynomial). Returns `||D_x F||_1`.
#[allow(clippy::too_many_arguments)]
fn rhs<S: HybridSystem + ?Sized>(
    sys: &S,
    seg: &Segment,
    input: &dyn InputSignal,
    piece: (f64, f64),
    t: f64,
    lam: &[f64],
    k: &mut [f64],
    m: &mut [f64],
    ws: &mut Workspace,
) -> Result<f64, AdjointError> {
    let n = lam.len();
    let p = sys.input_dim();
    let np = m.len();
    if !seg.eval(t, &mut ws.x[..n]) {
        return Err(AdjointError::InvalidInput {
            what: "execution",
            detail: format!(
                "no dense output in mode {} (not affine): simulate with SimSettings::dense_output = true",
                seg.mode
            ),
        });
    }
    let d = 1e-10 * (piece.1 - piece.0);
    let tu = t.clamp(piece.0 + d, piece.1 - d);
    input.eval(tu, &mut ws.u[..p]);
    sys.jacobian_x(seg.mode, t, &ws.x[..n], &ws.u[..p], &mut ws.jx[..n * n]);
    vec_mat(n, n, lam, &ws.jx[..n * n], k);
    k.iter_mut().for_each(|v| *v = -*v);
    if p > 0 && np > 0 {
        sys.jacobian_u(seg.mode, t, &ws.x[..n], &ws.u[..p], &mut ws.ju[..n * p]);
        input.param_jacobian(tu, &mut ws.jac[..p * np]);
        vec_mat(n, p, lam, &ws.ju[..n * p], &mut ws.lb[..p]);
        vec_mat(p, np, &ws.lb[..p], &ws.jac[..p * np], m);
    }
    Ok(norm1(n, &ws.jx[..n * n]))
}

/// Costate from `s1` back to `s0` by classic RK4 on the segment's dense output.
#[allow(clippy::too_many_arguments)]
fn propagate_rk<S: HybridSystem + ?Sized>(
    sys: &S,
    seg: &Segment,
    n: usize,
    s0: f64,
    s1: f64,
    input: &dyn InputSignal,
    settings: &AdjointSettings,
    ws: &mut Workspace,
) -> Result<(), AdjointError> {
    let np = ws.mu.len();
    let mut ks = std::mem::take(&mut ws.ks);
    let mut ms = std::mem::take(&mut ws.ms);
    let mut lam = std::mem::take(&mut ws.lam);
    let mut stage = std::mem::take(&mut ws.stage);
    let result = (|| {
        let mut t = s1;
        while t > s0 {
            let nrm = rhs(
                sys,
                seg,
                input,
                (s0, s1),
                t,
                &lam[..n],
                &mut ks[0][..n],
                &mut ms[0][..np],
                ws,
            )?;
            let mut h = (settings.step_norm / nrm.max(1e-300))
                .min(settings.max_step)
                .min(t - s0);
            if t - h - s0 < 1e-12 * (t - s0) {
                h = t - s0;
            }
            for st in 1..4 {
                let c = if st == 3 { h } else { 0.5 * h };
                for j in 0..n {
                    stage[j] = lam[j] - c * ks[st - 1][j];
                }
                let (kprev, knext) = ks.split_at_mut(st);
                let _ = kprev;
                rhs(
                    sys,
                    seg,
                    input,
                    (s0, s1),
                    t - c,
                    &stage[..n],
                    &mut knext[0][..n],
                    &mut ms[st][..np],
                    ws,
                )?;
            }
            for j in 0..n {
                lam[j] -= h / 6.0 * (ks[0][j] + 2.0 * ks[1][j] + 2.0 * ks[2][j] + ks[3][j]);
            }
            for j in 0..np {
                ws.mu[j] += h / 6.0 * (ms[0][j] + 2.0 * ms[1][j] + 2.0 * ms[2][j] + ms[3][j]);
            }
            t -= h;
            if h == 0.0 {
                break;
            }
        }
        Ok(())
    })();
    ws.ks = ks;
    ws.ms = ms;
    ws.lam = lam;
    ws.stage = stage;
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transitions_on_knots_and_tangencies_are_classified() {
        assert!(check_transition(0, 0.5, 0, -1.0, 1.0, &[0.5]).unwrap());
        assert!(!check_transition(0, 0.5, 0, -1.0, 1.0, &[0.25, 0.75]).unwrap());
        assert!(matches!(
            check_transition(3, 0.5, 1, -1e-13, 1.0, &[]),
            Err(AdjointError::Tangency { event: 3, .. })
        ));
    }
}
