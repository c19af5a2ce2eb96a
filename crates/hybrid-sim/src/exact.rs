//! Exact flow of piecewise-affine hybrid systems.
//!
//! Within a mode `x' = A x + B u + c` and between two input breakpoints (where `u` is a polynomial of
//! degree d), the solution is propagated with sub-steps of length `delta`: `x(t + delta) = Phi x(t) +
//! sum_k Gamma_k B U_k + Gamma_0 c`, with `Phi, Gamma_k` from one exponential of an augmented matrix
//! (see `pwa_core::dense::expm_integrals`), cached per mode for the sub-step length. Sub-steps are
//! bounded by `rho delta <= 0.5`, with `rho = ||D^-1 A D||_inf` after diagonal balancing `D`.
//!
//! Guard crossings are isolated on the exact solution: on each sub-step, a rigorous bound `M` on
//! `|g''|` (from `||exp(A s)|| <= exp(rho s)` in the balanced norm) certifies with the values and
//! slopes of `g` at both ends that `g > 0` inside; a sub-step that is not certified is bisected,
//! evaluating the exact solution by its Taylor series (converging like `0.5^j / j!`), until every
//! piece is certified positive or holds a bracket on which `g` is certified monotone. The root is
//! then refined by safeguarded Newton on the Taylor series to about one ulp of the time. A contact
//! that stays uncertified down to the rounding level is a tangency (Assumption 1) and is reported.

use std::sync::Arc;

use pwa_core::dense::{dot, expm_integrals_rm, mat_mul, mat_vec, mat_vec_add};

use crate::events::{GuardState, illinois, is_graze, start_segment, tangency_or_zeno};
use crate::execution::Dense;
use crate::integrator::{Advance, Stepper, drive, push_segment};
use crate::taylor::{MAX_TERMS, ModeInfo, taylor_derivatives, taylor_eval};
use crate::{
    AffineMode, Execution, Graze, InputSignal, Integrator, PwaHybrid, SimError, SimSettings, Start,
};

/// Sub-steps satisfy `rho * delta <= STEP_THETA`.
const STEP_THETA: f64 = 0.5;
/// Largest input polynomial degree the exact flow accepts.
pub const MAX_INPUT_DEGREE: usize = 8;

/// Shift input Taylor coefficients from s = 0 to s = `h`.
fn shift_coefficients(ucoef: &mut [f64], p: usize, degree: usize, h: f64) {
    if degree == 0 || h == 0.0 {
        return;
    }
    for k in 0..=degree {
        for i in 0..p {
            let mut s = 0.0;
            let mut fac = 1.0;
            for j in k..=degree {
                s += ucoef[j * p + i] * fac;
                fac *= h / (j - k + 1) as f64;
            }
            ucoef[k * p + i] = s;
        }
    }
}

/// `u(s)` from Taylor coefficients.
fn eval_coefficients(ucoef: &[f64], p: usize, degree: usize, s: f64, u: &mut [f64]) {
    u[..p].copy_from_slice(&ucoef[..p]);
    let mut fac = 1.0;
    for k in 1..=degree {
        fac *= s / k as f64;
        for i in 0..p {
            u[i] += fac * ucoef[k * p + i];
        }
    }
}

/// Fit Taylor coefficients at `t` of the input polynomial on `[t, t_hi)`.
fn fit_input(
    input: &dyn InputSignal,
    t: f64,
    t_hi: f64,
    degree: usize,
    p: usize,
    ucoef: &mut [f64],
    scratch: &mut [f64],
) {
    input.eval(t, &mut ucoef[..p]);
    if degree == 0 {
        return;
    }
    let h = (t_hi - t) / (degree + 1) as f64;
    // Samples y_j at t + j h, j = 0..=degree, stored in scratch (k-major like ucoef).
    scratch[..p].copy_from_slice(&ucoef[..p]);
    for j in 1..=degree {
        input.eval(t + j as f64 * h, &mut scratch[j * p..(j + 1) * p]);
    }
    for i in 0..p {
        // Forward differences in place.
        let mut diff = [0.0f64; MAX_INPUT_DEGREE + 1];
        for j in 0..=degree {
            diff[j] = scratch[j * p + i];
        }
        for k in 1..=degree {
            for j in (k..=degree).rev() {
                diff[j] -= diff[j - 1];
            }
        }
        // Newton form: sum_k diff[k] / (k! h^k) prod_{l<k} (s - l h); expand to monomials c.
        let mut coef = [0.0f64; MAX_INPUT_DEGREE + 1];
        let mut fact = 1.0;
        let mut newton = [0.0f64; MAX_INPUT_DEGREE + 1];
        for k in 0..=degree {
            if k > 0 {
                fact *= k as f64 * h;
            }
            newton[k] = diff[k] / fact;
        }
        coef[0] = newton[degree];
        for k in (0..degree).rev() {
            // coef = coef * (s - k h) + newton[k]; coef has degree - k nonzero entries so far.
            let len = degree - k;
            let root = k as f64 * h;
            let mut next = [0.0f64; MAX_INPUT_DEGREE + 1];
            for q in 0..len {
                next[q + 1] += coef[q];
                next[q] -= root * coef[q];
            }
            next[0] += newton[k];
            coef = next;
        }
        let mut kf = 1.0;
        for k in 0..=degree {
            if k > 0 {
                kf *= k as f64;
            }
            ucoef[k * p + i] = coef[k] * kf;
        }
    }
}

#[derive(Debug, Default)]
struct StepCache {
    h: f64,
    degree: usize,
    valid: bool,
    phi: Vec<f64>,
    /// `Gamma_k B`, k-major, each `n x p`.
    gb: Vec<f64>,
    /// `Gamma_0 c`.
    gc: Vec<f64>,
}

/// The exact flow of a [`PwaHybrid`] (see the module documentation). Create once, simulate
/// many times through [`Integrator`]: per-mode data and exponentials are cached for the system
/// last simulated (rebuilt when another system is passed), and no per-step allocation happens.
///
/// ```
/// use hybrid_sim::{AffineMode, ConstantInput, ExactFlow, HyperplaneGuard, Integrator, PwaHybrid,
///     SimSettings, Start};
/// let mode = AffineMode::from_rows(2, 0, vec![0.0, 1.0, 0.0, 0.0], vec![], vec![0.0, -9.81]).unwrap();
/// let mut ball = PwaHybrid::new(0);
/// ball.add_mode(mode).unwrap();
/// ball.add_guard(0, HyperplaneGuard { normal: vec![1.0, 0.0], offset: 0.0, target: 0,
///     reset_matrix: vec![1.0, 0.0, 0.0, -0.5], reset_offset: vec![0.0, 0.0] }).unwrap();
/// let mut sim = ExactFlow::new(SimSettings::default()).unwrap();
/// let none = ConstantInput::new(vec![]);
/// let exec = sim.simulate(&ball, &none, &Start::new(0, 0.0, &[1.0, 0.0]), 1.0).unwrap();
/// let t1 = (2.0f64 / 9.81).sqrt();
/// assert!((exec.events[0].t - t1).abs() < 1e-14);
/// ```
pub struct ExactFlow {
    settings: SimSettings,
    /// The system the per-mode data and caches were built for.
    sys: Option<PwaHybrid>,
    infos: Vec<Arc<ModeInfo>>,
    caches: Vec<StepCache>,
    /// Polynomial degree of the current input between breakpoints.
    degree: usize,
    /// Start of the interval being simulated.
    t0: f64,
    /// Length of the interval being simulated (for the domain tolerance).
    span: f64,
    // Scratch (sized for the largest mode).
    x: Vec<f64>,
    x1: Vec<f64>,
    f0: Vec<f64>,
    f1: Vec<f64>,
    acc: Vec<f64>,
    dx: Vec<f64>,
    xdot: Vec<f64>,
    grad: Vec<f64>,
    u: Vec<f64>,
    ucoef: Vec<f64>,
    uscratch: Vec<f64>,
    derivs: Vec<f64>,
    g1: Vec<f64>,
    gd1: Vec<f64>,
    gs: GuardState,
    /// Near-misses found on the current sub-step.
    grazes: Vec<Graze>,
}

#[derive(Clone, Copy, Default)]
struct Interval {
    a: f64,
    ga: f64,
    gda: f64,
    b: f64,
    gb: f64,
    gdb: f64,
}

/// Lower-bound certificate: `g > 0` on `(a, b)` and at b, from end values, slopes and `|g''| <= m`.
fn certified_positive(iv: &Interval, m: f64) -> bool {
    if iv.ga < 0.0 || iv.gb <= 0.0 {
        return false;
    }
    let w = iv.b - iv.a;
    // Distance from the left end over which ga + gda s - m s^2 / 2 > 0.
    let reach = |g: f64, slope: f64| -> f64 {
        if m > 0.0 {
            (slope + (slope * slope + 2.0 * m * g).sqrt()) / m
        } else if slope >= 0.0 {
            f64::INFINITY
        } else {
            g / -slope
        }
    };
    let r1 = if iv.ga == 0.0 {
        if iv.gda > 0.0 {
            if m > 0.0 {
                2.0 * iv.gda / m
            } else {
                f64::INFINITY
            }
        } else {
            0.0
        }
    } else {
        reach(iv.ga, iv.gda)
    };
    let r2 = reach(iv.gb, -iv.gdb);
    r1 + r2 > w
}

/// Monotonicity certificate: `g' < 0` on `[a, b]`.
fn certified_decreasing(iv: &Interval, m: f64) -> bool {
    let w = iv.b - iv.a;
    if iv.gda >= 0.0 || iv.gdb >= 0.0 {
        return false;
    }
    if m == 0.0 {
        return true;
    }
    // max over s of min(gda + m s, gdb + m (w - s)).
    let s = ((iv.gdb - iv.gda + m * w) / (2.0 * m)).clamp(0.0, w);
    iv.gda + m * s < 0.0
}

impl ExactFlow {
    /// A simulator with validated settings.
    pub fn new(settings: SimSettings) -> Result<Self, SimError> {
        settings.validate()?;
        Ok(Self {
            settings,
            sys: None,
            infos: Vec::new(),
            caches: Vec::new(),
            degree: 0,
            t0: 0.0,
            span: 0.0,
            x: Vec::new(),
            x1: Vec::new(),
            f0: Vec::new(),
            f1: Vec::new(),
            acc: Vec::new(),
            dx: Vec::new(),
            xdot: Vec::new(),
            grad: Vec::new(),
            u: Vec::new(),
            ucoef: Vec::new(),
            uscratch: Vec::new(),
            derivs: Vec::new(),
            g1: Vec::new(),
            gd1: Vec::new(),
            gs: GuardState::default(),
            grazes: Vec::new(),
        })
    }

    /// Per-mode data (balancing, bounds) and scratch for `sys`, unless built for it already.
    fn load(&mut self, sys: &PwaHybrid) -> Result<(), SimError> {
        if self.sys.as_ref() == Some(sys) {
            return Ok(());
        }
        if sys.modes().is_empty() {
            return Err(SimError::InvalidModel("PwaHybrid has no mode".into()));
        }
        self.infos.clear();
        let mut nmax = 0;
        let mut gmax = 0;
        for (i, m) in sys.modes().iter().enumerate() {
            let normals: Vec<&[f64]> = sys.guards(i).iter().map(|g| g.normal.as_slice()).collect();
            self.infos.push(Arc::new(ModeInfo::new(m, &normals)));
            nmax = nmax.max(m.n());
            gmax = gmax.max(normals.len());
        }
        self.caches = (0..self.infos.len())
            .map(|_| StepCache::default())
            .collect();
        let p = sys.p().max(1);
        for (v, len) in [
            (&mut self.x, nmax),
            (&mut self.x1, nmax),
            (&mut self.f0, nmax),
            (&mut self.f1, nmax),
            (&mut self.acc, nmax),
            (&mut self.dx, nmax),
            (&mut self.xdot, nmax),
            (&mut self.grad, nmax),
            (&mut self.u, p),
            (&mut self.ucoef, p * (MAX_INPUT_DEGREE + 1)),
            (&mut self.uscratch, p * (MAX_INPUT_DEGREE + 1)),
            (&mut self.derivs, MAX_TERMS * nmax),
            (&mut self.g1, gmax),
            (&mut self.gd1, gmax),
        ] {
            v.clear();
            v.resize(len, 0.0);
        }
        self.sys = Some(sys.clone());
        Ok(())
    }

    fn ensure_cache(&mut self, mode: usize, h: f64, degree: usize) -> Result<(), SimError> {
        let c = &self.caches[mode];
        // Piece lengths from a uniform grid differ by a few ulps: reuse within 64 eps (the
        // step then differs from the exact length at the rounding level of t).
        if c.valid && c.degree == degree && (c.h - h).abs() <= 64.0 * f64::EPSILON * h {
            return Ok(());
        }
        let info = &self.infos[mode];
        let m = &info.mode;
        let (n, p) = (m.n(), m.p());
        // Exponentials of the balanced matrix D^-1 A D (D: powers of two, exact), scaled back:
        // exp(A h) = D exp(D^-1 A D h) D^-1 keeps small entries accurate componentwise.
        let d = &info.scale;
        let mut at = m.a().to_vec();
        for i in 0..n {
            for j in 0..n {
                at[i * n + j] *= d[j] / d[i];
            }
        }
        let (mut phi, mut gammas) = expm_integrals_rm(n, &at, h, degree)?;
        for mat in std::iter::once(&mut phi).chain(gammas.iter_mut()) {
            for i in 0..n {
                for j in 0..n {
                    mat[i * n + j] *= d[i] / d[j];
                }
            }
        }
        let mut gb = vec![0.0; (degree + 1) * n * p];
        for (k, g) in gammas.iter().enumerate() {
            mat_mul(n, n, p, g, m.b(), &mut gb[k * n * p..(k + 1) * n * p]);
        }
        let mut gc = vec![0.0; n];
        mat_vec(n, n, &gammas[0], m.c(), &mut gc);
        self.caches[mode] = StepCache {
            h,
            degree,
            valid: true,
            phi,
            gb,
            gc,
        };
        Ok(())
    }
}

impl Integrator<PwaHybrid> for ExactFlow {
    fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// Needs an input polynomial between its breakpoints (degree at most [`MAX_INPUT_DEGREE`]).
    fn simulate_into(
        &mut self,
        sys: &PwaHybrid,
        input: &dyn InputSignal,
        start: &Start,
        t_end: f64,
        exec: &mut Execution,
    ) -> Result<(), SimError> {
        drive(self, sys, input, start, t_end, exec)
    }
}

impl Stepper<PwaHybrid> for ExactFlow {
    fn settings(&self) -> &SimSettings {
        &self.settings
    }

    fn prepare(
        &mut self,
        sys: &PwaHybrid,
        input: &dyn InputSignal,
        t0: f64,
        t_end: f64,
    ) -> Result<(), SimError> {
        self.degree = match input.polynomial_degree() {
            Some(d) if d <= MAX_INPUT_DEGREE => d,
            Some(d) => {
                return Err(SimError::NotApplicable(format!(
                    "input polynomial degree {d} above {MAX_INPUT_DEGREE}"
                )));
            }
            None => {
                return Err(SimError::NotApplicable(
                    "the input is not polynomial between breakpoints (use Rk45)".into(),
                ));
            }
        };
        self.load(sys)?;
        self.t0 = t0;
        self.span = t_end - t0;
        Ok(())
    }

    fn state_mut(&mut self) -> &mut [f64] {
        &mut self.x
    }

    fn begin(
        &mut self,
        sys: &PwaHybrid,
        input: &dyn InputSignal,
        mode: usize,
        t: f64,
        exec: &mut Execution,
    ) -> Result<(), SimError> {
        let info = self.infos[mode].clone();
        let n = info.mode.n();
        let p = sys.p();
        input.eval(t, &mut self.u[..p]);
        if self.u[..p].iter().any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite {
                t,
                mode,
                what: "input",
            });
        }
        info.mode
            .eval(&self.x[..n], &self.u[..p], &mut self.f0[..n]);
        let dense = Dense::Affine {
            info,
            degree: self.degree,
            knots: Vec::new(),
        };
        push_segment(exec, &self.settings, mode, t, &self.x[..n], dense);
        start_segment(
            sys,
            &self.settings,
            exec,
            mode,
            t,
            self.span,
            &self.x[..n],
            &self.f0[..n],
            &mut self.grad[..n],
            &mut self.gs,
        )
    }

    fn advance(
        &mut self,
        sys: &PwaHybrid,
        input: &dyn InputSignal,
        mode: usize,
        mut t: f64,
        piece_end: f64,
        _at_breakpoint: bool,
        exec: &mut Execution,
    ) -> Result<Advance, SimError> {
        let info = self.infos[mode].clone();
        let n = info.mode.n();
        let p = sys.p();
        let degree = self.degree;
        // Sub-steps of one length for the whole input piece (so that every full piece of a
        // uniform grid reuses one cached exponential), also after an event inside the piece.
        let bps = input.breakpoints();
        let k = bps.partition_point(|&b| b <= t);
        let piece_start = if k > 0 {
            bps[k - 1].max(self.t0)
        } else {
            self.t0
        };
        let full = piece_end - piece_start;
        let mut dmax = self.settings.max_step.unwrap_or(f64::INFINITY);
        if info.rho > 0.0 {
            dmax = dmax.min(STEP_THETA / info.rho);
        }
        let nsub = if dmax.is_finite() {
            (full / dmax).ceil().max(1.0)
        } else {
            1.0
        };
        self.ensure_cache(mode, full / nsub, degree)?;
        let delta = self.caches[mode].h;
        fit_input(
            input,
            t,
            piece_end,
            degree,
            p,
            &mut self.ucoef,
            &mut self.uscratch,
        );
        let m_guards = sys.guards(mode).len();
        // The input may jump at the piece start: F and the guard slopes from its right value.
        info.mode
            .eval(&self.x[..n], &self.ucoef[..p], &mut self.f0[..n]);
        for j in 0..m_guards {
            self.gs.gd[j] = dot(&sys.guards(mode)[j].normal, &self.f0[..n]);
        }
        while t < piece_end {
            let remaining = piece_end - t;
            let (w, cached, t_next) = if (remaining - delta).abs() <= 1e-11 * delta {
                (delta, true, piece_end)
            } else if remaining > delta {
                (delta, true, t + delta)
            } else {
                (remaining, false, piece_end)
            };
            if self.settings.dense_output
                && let Some(seg) = exec.segments.last_mut()
                && let Dense::Affine { knots, .. } = &mut seg.dense
            {
                knots.push(t);
                knots.extend_from_slice(&self.x[..n]);
                knots.extend_from_slice(&self.ucoef[..p * (degree + 1)]);
            }
            let mut terms = 0;
            if cached {
                let c = &self.caches[mode];
                mat_vec(n, n, &c.phi, &self.x[..n], &mut self.x1[..n]);
                for i in 0..n {
                    self.x1[i] += c.gc[i];
                }
                for kk in 0..=degree {
                    mat_vec_add(
                        n,
                        p,
                        &c.gb[kk * n * p..(kk + 1) * n * p],
                        &self.ucoef[kk * p..(kk + 1) * p],
                        &mut self.x1[..n],
                    );
                }
            } else {
                terms = taylor_derivatives(
                    &info,
                    &self.x[..n],
                    &self.ucoef,
                    degree,
                    w,
                    &mut self.derivs,
                );
                taylor_eval(
                    n,
                    &self.derivs,
                    terms,
                    w,
                    &mut self.dx[..n],
                    &mut self.xdot[..n],
                );
                for i in 0..n {
                    self.x1[i] = self.x[i] + self.dx[i];
                }
            }
            if self.x1[..n].iter().any(|v| !v.is_finite()) {
                return Err(SimError::NonFinite {
                    t,
                    mode,
                    what: "state",
                });
            }
            eval_coefficients(&self.ucoef, p, degree, w, &mut self.u);
            info.mode
                .eval(&self.x1[..n], &self.u[..p], &mut self.f1[..n]);
            // Bound on |D^-1 x''| over the sub-step.
            // x''(0) = A f0 + B u'(0).
            mat_vec(n, n, info.mode.a(), &self.f0[..n], &mut self.acc[..n]);
            if degree >= 1 && p > 0 {
                mat_vec_add(
                    n,
                    p,
                    info.mode.b(),
                    &self.ucoef[p..2 * p],
                    &mut self.acc[..n],
                );
            }
            let mut sup_u2 = 0.0;
            if degree >= 2 {
                let mut fac = 1.0;
                for kk in 2..=degree {
                    let nk = self.ucoef[kk * p..(kk + 1) * p]
                        .iter()
                        .fold(0.0f64, |m, v| m.max(v.abs()));
                    sup_u2 += nk * fac;
                    fac *= w / (kk - 1) as f64;
                }
            }
            let xdd_bound = ((info.rho * w).exp()
                * (info.scaled_norm(&self.acc[..n]) + w * info.b_norm * sup_u2))
                * (1.0 + 1e-6);
            let mut best: Option<(usize, f64)> = None;
            for j in 0..m_guards {
                let gdef = &sys.guards(mode)[j];
                let g1 = gdef.value(&self.x1[..n]);
                let gd1: f64 = gdef
                    .normal
                    .iter()
                    .zip(&self.f1[..n])
                    .map(|(a, b)| a * b)
                    .sum();
                self.g1[j] = g1;
                self.gd1[j] = gd1;
                let iv = Interval {
                    a: 0.0,
                    ga: self.gs.g[j],
                    gda: self.gs.gd[j],
                    b: w,
                    gb: g1,
                    gdb: gd1,
                };
                let crossing = g1 < 0.0 || (g1 == 0.0 && gd1 < 0.0);
                let m_bound = info.guard_norms[j] * xdd_bound;
                let certified = !crossing && certified_positive(&iv, m_bound);
                // g' < 0 at the start and >= 0 at the end: a local minimum inside, which may
                // come within rounding of the guard without crossing it (a graze).
                let minimum_inside = iv.gda < 0.0 && gd1 >= 0.0;
                if certified && !minimum_inside {
                    continue;
                }
                if terms == 0 {
                    terms = taylor_derivatives(
                        &info,
                        &self.x[..n],
                        &self.ucoef,
                        degree,
                        w,
                        &mut self.derivs,
                    );
                }
                let found = if certified {
                    None
                } else {
                    exec.stats.root_searches += 1;
                    let tol = 4.0 * f64::EPSILON * (t.abs() + w);
                    isolate(
                        &iv,
                        m_bound,
                        tol,
                        &gdef.normal,
                        &self.derivs,
                        terms,
                        n,
                        &mut self.dx,
                        &mut self.xdot,
                    )
                    .map_err(|speed| {
                        tangency_or_zeno(
                            exec,
                            &self.settings,
                            SimError::GuardTangency {
                                t,
                                mode,
                                guard: j,
                                normal_speed: speed,
                            },
                        )
                    })?
                };
                if let Some(tau) = found {
                    let tie = 4.0 * f64::EPSILON * (t.abs() + w);
                    match best {
                        Some((_, tb)) if tau >= tb - tie => {}
                        _ => best = Some((j, tau)),
                    }
                } else if minimum_inside {
                    let (tau, gmin) = local_minimum(
                        &iv,
                        &gdef.normal,
                        &self.derivs,
                        terms,
                        n,
                        &mut self.dx,
                        &mut self.xdot,
                    );
                    for i in 0..n {
                        self.acc[i] = self.x[i] + self.dx[i];
                    }
                    let curvature = (gd1 - iv.gda) / w;
                    if is_graze(
                        &self.settings,
                        t + tau,
                        self.span,
                        &self.acc[..n],
                        gmin,
                        &gdef.normal,
                        &self.xdot[..n],
                        curvature,
                    ) {
                        self.grazes.push(Graze {
                            t: t + tau,
                            mode,
                            guard: j,
                            gap: gmin,
                        });
                    }
                }
            }
            // Near-misses before the crossing (if any) belong to this execution.
            let t_cut = best.map_or(f64::INFINITY, |(_, tau)| t + tau);
            exec.grazes
                .extend(self.grazes.drain(..).filter(|gz| gz.t < t_cut));
            exec.stats.steps += 1;
            if exec.stats.steps > self.settings.max_steps {
                return Err(SimError::LimitReached {
                    name: "max_steps",
                    limit: self.settings.max_steps,
                    t,
                });
            }
            if let Some((j, tau)) = best {
                // Crossing at t + tau: leave x- in the state for the driver.
                let te = if tau >= w { t_next } else { t + tau };
                if tau >= w {
                    self.x[..n].copy_from_slice(&self.x1[..n]);
                } else {
                    taylor_eval(
                        n,
                        &self.derivs,
                        terms,
                        tau,
                        &mut self.dx[..n],
                        &mut self.xdot[..n],
                    );
                    for i in 0..n {
                        self.x[i] += self.dx[i];
                    }
                }
                return Ok(Advance::Crossing { guard: j, t: te });
            }
            // Accept the sub-step.
            self.x[..n].copy_from_slice(&self.x1[..n]);
            self.f0[..n].copy_from_slice(&self.f1[..n]);
            for j in 0..m_guards {
                self.gs.g[j] = self.g1[j];
                self.gs.gd[j] = self.gd1[j];
                self.gs.on_guard[j] = false;
            }
            shift_coefficients(&mut self.ucoef, p, degree, w);
            t = t_next;
        }
        Ok(Advance::Reached(t))
    }
}

/// Evaluates g and g' at tau on the Taylor series.
fn eval_guard(
    ga0: f64,
    normal: &[f64],
    derivs: &[f64],
    terms: usize,
    n: usize,
    tau: f64,
    dx: &mut [f64],
    xdot: &mut [f64],
) -> (f64, f64) {
    taylor_eval(n, derivs, terms, tau, dx, xdot);
    let mut g = ga0;
    let mut gd = 0.0;
    for i in 0..n {
        g += normal[i] * dx[i];
        gd += normal[i] * xdot[i];
    }
    (g, gd)
}

/// Finds the earliest crossing in `(iv.a, iv.b]` (None if certified free); `Err(speed)` on tangency.
#[allow(clippy::too_many_arguments)]
fn isolate(
    iv: &Interval,
    m: f64,
    tol: f64,
    normal: &[f64],
    derivs: &[f64],
    terms: usize,
    n: usize,
    dx: &mut [f64],
    xdot: &mut [f64],
) -> Result<Option<f64>, f64> {
    let g0 = iv.ga;
    let mut stack = [Interval::default(); 160];
    let mut top = 1;
    stack[0] = *iv;
    while top > 0 {
        top -= 1;
        let cur = stack[top];
        let neg = cur.gb < 0.0 || (cur.gb == 0.0 && cur.gdb < 0.0);
        let w = cur.b - cur.a;
        if !neg {
            if certified_positive(&cur, m) {
                continue;
            }
        } else if cur.ga > 0.0 && certified_decreasing(&cur, m) {
            return Ok(Some(refine(
                &cur, g0, normal, derivs, terms, n, tol, dx, xdot,
            )));
        }
        if w <= tol || top + 2 > stack.len() {
            if neg {
                return Ok(Some(cur.b));
            }
            return Err(cur.gda.abs().min(cur.gdb.abs()));
        }
        let mid = 0.5 * (cur.a + cur.b);
        let (gm, gdm) = eval_guard(g0, normal, derivs, terms, n, mid, dx, xdot);
        let left = Interval {
            b: mid,
            gb: gm,
            gdb: gdm,
            ..cur
        };
        let right = Interval {
            a: mid,
            ga: gm,
            gda: gdm,
            ..cur
        };
        if gm < 0.0 || (gm == 0.0 && gdm < 0.0) {
            // Root in the left half (or at mid): the right half is irrelevant.
            stack[top] = left;
            top += 1;
        } else {
            stack[top] = right;
            stack[top + 1] = left;
            top += 2;
        }
    }
    Ok(None)
}

/// The minimum of g on a sub-step whose slope goes from negative to non-negative: its offset
/// `tau` and value, by Illinois on g' along the Taylor series (`dx`, `xdot` are left at tau).
fn local_minimum(
    iv: &Interval,
    normal: &[f64],
    derivs: &[f64],
    terms: usize,
    n: usize,
    dx: &mut [f64],
    xdot: &mut [f64],
) -> (f64, f64) {
    let tau = illinois(
        |s| -eval_guard(iv.ga, normal, derivs, terms, n, s, dx, xdot).1,
        iv.a,
        -iv.gda,
        iv.b,
        -iv.gdb,
        1e-10 * (iv.b - iv.a),
    );
    let (g, _) = eval_guard(iv.ga, normal, derivs, terms, n, tau, dx, xdot);
    (tau, g)
}

/// Safeguarded Newton on a bracket where g is decreasing with `g(a) > 0 >= g(b)`.
#[allow(clippy::too_many_arguments)]
fn refine(
    iv: &Interval,
    g0: f64,
    normal: &[f64],
    derivs: &[f64],
    terms: usize,
    n: usize,
    tol: f64,
    dx: &mut [f64],
    xdot: &mut [f64],
) -> f64 {
    let (mut lo, mut hi) = (iv.a, iv.b);
    let mut tau = if iv.gdb < 0.0 {
        (iv.b - iv.gb / iv.gdb).clamp(lo, hi)
    } else {
        0.5 * (lo + hi)
    };
    for _ in 0..200 {
        let (g, gd) = eval_guard(g0, normal, derivs, terms, n, tau, dx, xdot);
        if g == 0.0 {
            return tau;
        }
        if g > 0.0 {
            lo = tau;
        } else {
            hi = tau;
        }
        if hi - lo <= tol {
            return hi;
        }
        let next = if gd < 0.0 { tau - g / gd } else { f64::NAN };
        if next > lo && next < hi {
            if (next - tau).abs() <= 0.25 * tol {
                return next;
            }
            tau = next;
        } else if next <= lo || next >= hi {
            // Newton left the bracket: converged at an end, or bisect.
            if (next - tau).abs() <= 0.25 * tol {
                return tau.clamp(lo, hi);
            }
            tau = 0.5 * (lo + hi);
        } else {
            tau = 0.5 * (lo + hi);
        }
    }
    hi
}

/// A reference for tests and benchmarks: the exact solution of one affine mode over `[0, h]` with a
/// constant input, `exp(A h) x0 + Gamma_0 (B u + c)`, computed by the augmented exponential.
pub fn affine_flow_constant(
    mode: &AffineMode,
    x0: &[f64],
    u: &[f64],
    h: f64,
) -> Result<Vec<f64>, SimError> {
    let (n, p) = (mode.n(), mode.p());
    let (phi, g) = expm_integrals_rm(n, mode.a(), h, 0)?;
    let mut v = mode.c().to_vec();
    if p > 0 {
        mat_vec_add(n, p, mode.b(), u, &mut v);
    }
    let mut out = vec![0.0; n];
    mat_vec(n, n, &phi, x0, &mut out);
    mat_vec_add(n, n, &g[0], &v, &mut out);
    Ok(out)
}
