//! Adaptive Dormand-Prince 5(4) with dense output and event location, for any [`HybridSystem`].
//!
//! Steps are accepted on the usual mixed error norm `sqrt(mean((err_i / (atol + rtol max|x_i|))^2)) <= 1`
//! and land exactly on input breakpoints (stages never read the input past a breakpoint). On every
//! accepted step, each guard of the current mode is checked on the step's 4th-order interpolant:
//! a sign change at the step end, a negative value at the interior points 1/4, 1/2, 3/4, or an
//! interior minimum (slope negative at the start and positive at the end) whose value is negative.
//! A bracket is refined by the Illinois method on the interpolant to about one ulp of the time.
//! An excursion through a guard that the interpolant does not show (shorter than the sampling above
//! inside one step) is missed: bound it with `max_step` (see docs/hybrid-sim.md).

use crate::events::{GuardState, illinois, is_graze, start_segment, tangency_or_zeno};
use crate::execution::Dense;
use crate::integrator::{Advance, Stepper, drive, push_segment};
use crate::{
    Execution, Graze, HybridSystem, InputSignal, Integrator, SimError, SimSettings, Start,
};

const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
const A2: [f64; 1] = [0.2];
const A3: [f64; 2] = [3.0 / 40.0, 9.0 / 40.0];
const A4: [f64; 3] = [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0];
const A5: [f64; 4] = [
    19372.0 / 6561.0,
    -25360.0 / 2187.0,
    64448.0 / 6561.0,
    -212.0 / 729.0,
];
const A6: [f64; 5] = [
    9017.0 / 3168.0,
    -355.0 / 33.0,
    46732.0 / 5247.0,
    49.0 / 176.0,
    -5103.0 / 18656.0,
];
const A7: [f64; 6] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
];
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
const D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// Dormand-Prince 5(4) for any [`HybridSystem`] (see the module documentation).
///
/// ```
/// use hybrid_sim::{ConstantInput, FnSystem, Integrator, Rk45, SimSettings, Start};
/// let ball = FnSystem::builder(0)
///     .mode("flight", 2, |_t, x, _u, dx| { dx[0] = x[1]; dx[1] = -9.81; })
///     .guard(0, 0, |x| x[0], |_x, g| { g[0] = 1.0; g[1] = 0.0; }, |x, y| { y[0] = x[0]; y[1] = -0.5 * x[1]; })
///     .build().unwrap();
/// let mut rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap();
/// let none = ConstantInput::new(vec![]);
/// let exec = rk.simulate(&ball, &none, &Start::new(0, 0.0, &[1.0, 0.0]), 1.0).unwrap();
/// assert!((exec.events[0].t - (2.0f64 / 9.81).sqrt()).abs() < 1e-12);
/// ```
pub struct Rk45 {
    settings: SimSettings,
    k: Vec<f64>,
    y: Vec<f64>,
    y1: Vec<f64>,
    ytmp: Vec<f64>,
    r: Vec<f64>,
    xq: Vec<f64>,
    dq: Vec<f64>,
    u: Vec<f64>,
    grad: Vec<f64>,
    graw: Vec<f64>,
    gs: GuardState,
    /// End of the interval being simulated.
    t_end: f64,
    /// Length of the interval being simulated (for the domain tolerance).
    span: f64,
    /// The current step size.
    h: f64,
    /// Where in its step the last crossing was (sets the first step after the reset).
    crossing_theta: Option<f64>,
    /// Near-misses found on the current step.
    grazes: Vec<Graze>,
}

impl Rk45 {
    /// New simulator; validates the settings.
    pub fn new(settings: SimSettings) -> Result<Self, SimError> {
        settings.validate()?;
        Ok(Self {
            settings,
            k: Vec::new(),
            y: Vec::new(),
            y1: Vec::new(),
            ytmp: Vec::new(),
            r: Vec::new(),
            xq: Vec::new(),
            dq: Vec::new(),
            u: Vec::new(),
            grad: Vec::new(),
            graw: Vec::new(),
            gs: GuardState::default(),
            t_end: 0.0,
            span: 0.0,
            h: 0.0,
            crossing_theta: None,
            grazes: Vec::new(),
        })
    }

    fn initial_step(&self, n: usize, t: f64) -> f64 {
        if self.settings.initial_step > 0.0 {
            return self.settings.initial_step;
        }
        let mut d0 = 0.0f64;
        let mut d1 = 0.0f64;
        for i in 0..n {
            let sc = self.settings.atol + self.settings.rtol * self.y[i].abs();
            d0 = d0.max((self.y[i] / sc).abs());
            d1 = d1.max((self.k[i] / sc).abs());
        }
        let h = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        h.min((self.t_end - t).max(1e-300))
            .min(self.settings.max_step.unwrap_or(f64::INFINITY))
    }
}

impl<S: HybridSystem + ?Sized> Integrator<S> for Rk45 {
    fn settings(&self) -> &SimSettings {
        &self.settings
    }

    fn simulate_into(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        start: &Start,
        t_end: f64,
        exec: &mut Execution,
    ) -> Result<(), SimError> {
        drive(self, sys, input, start, t_end, exec)
    }
}

impl<S: HybridSystem + ?Sized> Stepper<S> for Rk45 {
    fn settings(&self) -> &SimSettings {
        &self.settings
    }

    fn prepare(
        &mut self,
        sys: &S,
        _input: &dyn InputSignal,
        t0: f64,
        t_end: f64,
    ) -> Result<(), SimError> {
        let nmax = (0..sys.n_modes())
            .map(|m| sys.state_dim(m))
            .max()
            .unwrap_or(0);
        for v in [
            &mut self.y,
            &mut self.y1,
            &mut self.ytmp,
            &mut self.xq,
            &mut self.dq,
            &mut self.grad,
        ] {
            v.resize(nmax, 0.0);
        }
        self.k.resize(7 * nmax, 0.0);
        self.r.resize(5 * nmax, 0.0);
        self.u.resize(sys.input_dim().max(1), 0.0);
        self.t_end = t_end;
        self.span = t_end - t0;
        self.crossing_theta = None;
        Ok(())
    }

    fn state_mut(&mut self) -> &mut [f64] {
        &mut self.y
    }

    fn begin(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        mode: usize,
        t: f64,
        exec: &mut Execution,
    ) -> Result<(), SimError> {
        let n = sys.state_dim(mode);
        let p = sys.input_dim();
        input.eval(t, &mut self.u[..p]);
        sys.vector_field(mode, t, &self.y[..n], &self.u[..p], &mut self.k[..n]);
        exec.stats.f_evals += 1;
        if self.k[..n].iter().any(|v| !v.is_finite()) || self.u[..p].iter().any(|v| !v.is_finite())
        {
            return Err(SimError::NonFinite {
                t,
                mode,
                what: "vector field or input",
            });
        }
        let dense = Dense::Rk { steps: Vec::new() };
        push_segment(exec, &self.settings, mode, t, &self.y[..n], dense);
        let (k1, _) = self.k.split_at(n);
        start_segment(
            sys,
            &self.settings,
            exec,
            mode,
            t,
            self.span,
            &self.y[..n],
            k1,
            &mut self.grad[..n],
            &mut self.gs,
        )?;
        let m = sys.n_guards(mode);
        self.graw.resize(m, 0.0);
        for j in 0..m {
            self.graw[j] = sys.guard(mode, j, &self.y[..n]);
        }
        self.h = match self.crossing_theta.take() {
            Some(th) => self.initial_step(n, t).max(self.h * th.max(1e-3)),
            None => self.initial_step(n, t),
        };
        Ok(())
    }

    fn advance(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        mode: usize,
        mut t: f64,
        t_stop: f64,
        is_bp: bool,
        exec: &mut Execution,
    ) -> Result<Advance, SimError> {
        let n = sys.state_dim(mode);
        let p = sys.input_dim();
        let s = self.settings.clone();
        let t_stop_left = if is_bp { t_stop.next_down() } else { t_stop };
        let mut h = self.h;
        while t < t_stop {
            h = h.min(s.max_step.unwrap_or(f64::INFINITY));
            let mut landing = false;
            if t + h >= t_stop - 1e-10 * h {
                h = t_stop - t;
                landing = true;
            }
            if h <= 4.0 * f64::EPSILON * t.abs().max(1e-300) {
                if landing {
                    // Negligible remainder: jump to the stop.
                    t = t_stop;
                    if is_bp {
                        input.eval(t, &mut self.u[..p]);
                        sys.vector_field(mode, t, &self.y[..n], &self.u[..p], &mut self.k[..n]);
                        exec.stats.f_evals += 1;
                    }
                    break;
                }
                return Err(SimError::StepSizeTooSmall { t, mode, h });
            }
            // Stages.
            let rows: [&[f64]; 6] = [&A2, &A3, &A4, &A5, &A6, &A7];
            for (st, row) in rows.iter().enumerate() {
                let stage = st + 1;
                for i in 0..n {
                    let mut acc = 0.0;
                    for (q, a) in row.iter().enumerate() {
                        acc += a * self.k[q * n + i];
                    }
                    self.ytmp[i] = self.y[i] + h * acc;
                }
                let ts = (t + C[stage] * h).min(t_stop_left);
                input.eval(ts, &mut self.u[..p]);
                let (_, rest) = self.k.split_at_mut(stage * n);
                sys.vector_field(mode, ts, &self.ytmp[..n], &self.u[..p], &mut rest[..n]);
                if stage == 6 {
                    self.y1[..n].copy_from_slice(&self.ytmp[..n]);
                }
            }
            exec.stats.f_evals += 6;
            // Error.
            let mut err = 0.0;
            for i in 0..n {
                let mut e = 0.0;
                for q in 0..7 {
                    e += E[q] * self.k[q * n + i];
                }
                let sc = s.atol + s.rtol * self.y[i].abs().max(self.y1[i].abs());
                let r = h * e / sc;
                err += r * r;
            }
            let err = (err / n as f64).sqrt();
            if !err.is_finite() {
                exec.stats.rejected += 1;
                h *= 0.25;
                if h < 1e-300 {
                    return Err(SimError::NonFinite {
                        t,
                        mode,
                        what: "state",
                    });
                }
                continue;
            }
            let fac = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            if err > 1.0 {
                exec.stats.rejected += 1;
                h *= fac.min(1.0);
                continue;
            }
            exec.stats.steps += 1;
            if exec.stats.steps > s.max_steps {
                return Err(SimError::LimitReached {
                    name: "max_steps",
                    limit: s.max_steps,
                    t,
                });
            }
            let t1 = if landing { t_stop } else { t + h };
            // Dense output coefficients.
            for i in 0..n {
                let y0 = self.y[i];
                let y1 = self.y1[i];
                let r2 = y1 - y0;
                let r3 = h * self.k[i] - r2;
                let r4 = r2 - h * self.k[6 * n + i] - r3;
                let mut r5 = 0.0;
                for q in 0..7 {
                    r5 += D[q] * self.k[q * n + i];
                }
                self.r[i] = y0;
                self.r[n + i] = r2;
                self.r[2 * n + i] = r3;
                self.r[3 * n + i] = r4;
                self.r[4 * n + i] = h * r5;
            }
            // Events.
            let m = sys.n_guards(mode);
            let mut best: Option<(usize, f64)> = None;
            let tol_theta = 4.0 * f64::EPSILON * (t.abs() + h) / h;
            for j in 0..m {
                let offset = if self.gs.on_guard[j] {
                    self.graw[j]
                } else {
                    0.0
                };
                let gb = sys.guard(mode, j, &self.y1[..n]) - offset;
                sys.guard_gradient(mode, j, &self.y1[..n], &mut self.grad[..n]);
                let gdb: f64 = (0..n).map(|i| self.grad[i] * self.k[6 * n + i]).sum();
                let ga = self.gs.g[j];
                let gda = self.gs.gd[j];
                let phi = |th: f64, xq: &mut [f64]| -> f64 {
                    interp(&self.r, n, th, xq);
                    sys.guard(mode, j, xq) - offset
                };
                let mut bracket: Option<(f64, f64, f64, f64)> = None;
                if gb < 0.0 || (gb == 0.0 && gdb < 0.0) {
                    bracket = Some((0.0, ga, 1.0, gb));
                }
                let mut xq = std::mem::take(&mut self.xq);
                // Interior samples (an earlier crossing inside the step takes precedence).
                let mut prev = (0.0, ga);
                for th in [0.25, 0.5, 0.75] {
                    if let Some((_, _, tb, _)) = bracket
                        && th >= tb
                    {
                        break;
                    }
                    let v = phi(th, &mut xq);
                    if v < 0.0 {
                        bracket = Some((prev.0, prev.1, th, v));
                        break;
                    }
                    prev = (th, v);
                }
                if bracket.is_none() && gda < 0.0 && gdb > 0.0 {
                    // Interior minimum of g along the interpolant.
                    let mut dq = std::mem::take(&mut self.dq);
                    let mut psi = |th: f64| -> f64 {
                        interp(&self.r, n, th, &mut xq);
                        interp_deriv(&self.r, n, th, &mut dq);
                        let mut grad = vec![0.0; n];
                        sys.guard_gradient(mode, j, &xq, &mut grad);
                        grad.iter().zip(&dq).map(|(a, b)| a * b).sum::<f64>()
                    };
                    let p0 = psi(0.0);
                    let p1 = psi(1.0);
                    if p0 < 0.0 && p1 > 0.0 {
                        // Illinois expects f(a) > 0 > f(b): use -psi.
                        let thm = illinois(|th| -psi(th), 0.0, -p0, 1.0, -p1, 1e-10);
                        let v = phi(thm, &mut xq);
                        if v < 0.0 {
                            bracket = Some((0.0, ga, thm, v));
                        } else {
                            // No crossing: a near-miss if the minimum is within the tolerances.
                            let mut grad = vec![0.0; n];
                            sys.guard_gradient(mode, j, &xq, &mut grad);
                            interp_deriv(&self.r, n, thm, &mut dq);
                            dq[..n].iter_mut().for_each(|d| *d /= h);
                            if is_graze(
                                &s,
                                t + thm * h,
                                self.span,
                                &xq[..n],
                                v,
                                &grad,
                                &dq[..n],
                                (gdb - gda) / h,
                            ) {
                                self.grazes.push(Graze {
                                    t: t + thm * h,
                                    mode,
                                    guard: j,
                                    gap: v,
                                });
                            }
                        }
                    }
                    self.dq = dq;
                }
                if let Some((mut a, mut fa, b, fb)) = bracket {
                    exec.stats.root_searches += 1;
                    if fa <= 0.0 {
                        // Started on the guard: find a point with g > 0 before b.
                        let mut th = b;
                        let mut found = false;
                        for _ in 0..80 {
                            th *= 0.5;
                            let v = phi(th, &mut xq);
                            if v > 0.0 {
                                a = th;
                                fa = v;
                                found = true;
                                break;
                            }
                        }
                        if !found {
                            self.xq = xq;
                            return Err(tangency_or_zeno(
                                exec,
                                &s,
                                SimError::GuardTangency {
                                    t,
                                    mode,
                                    guard: j,
                                    normal_speed: gda,
                                },
                            ));
                        }
                    }
                    let th = illinois(|th| phi(th, &mut xq), a, fa, b, fb, tol_theta);
                    let tie = tol_theta;
                    match best {
                        Some((_, tb)) if th >= tb - tie => {}
                        _ => best = Some((j, th)),
                    }
                }
                self.xq = xq;
            }
            // Near-misses before the crossing (if any) belong to this execution.
            let t_cut = best.map_or(f64::INFINITY, |(_, th)| t + th * h);
            exec.grazes
                .extend(self.grazes.drain(..).filter(|gz| gz.t < t_cut));
            if let Some((j, th)) = best {
                // Crossing at t + th h: the step's interpolant covers it; leave x- in the state.
                let te = if th >= 1.0 { t1 } else { t + th * h };
                if let Some(seg) = exec.segments.last_mut()
                    && let Dense::Rk { steps, .. } = &mut seg.dense
                {
                    push_step(steps, t, h, &self.r[..5 * n]);
                }
                if th >= 1.0 {
                    self.y[..n].copy_from_slice(&self.y1[..n]);
                } else {
                    interp(&self.r, n, th, &mut self.y[..n]);
                }
                self.h = h;
                self.crossing_theta = Some(th);
                return Ok(Advance::Crossing { guard: j, t: te });
            }
            // Accept.
            if let Some(seg) = exec.segments.last_mut()
                && let Dense::Rk { steps, .. } = &mut seg.dense
            {
                push_step(steps, t, h, &self.r[..5 * n]);
            }
            for j in 0..m {
                let g = sys.guard(mode, j, &self.y1[..n]);
                sys.guard_gradient(mode, j, &self.y1[..n], &mut self.grad[..n]);
                self.gs.gd[j] = (0..n).map(|i| self.grad[i] * self.k[6 * n + i]).sum();
                self.gs.g[j] = g;
                self.gs.on_guard[j] = false;
                self.graw[j] = g;
            }
            self.y[..n].copy_from_slice(&self.y1[..n]);
            t = t1;
            if landing && is_bp {
                input.eval(t, &mut self.u[..p]);
                sys.vector_field(mode, t, &self.y[..n], &self.u[..p], &mut self.k[..n]);
                exec.stats.f_evals += 1;
                for j in 0..m {
                    sys.guard_gradient(mode, j, &self.y[..n], &mut self.grad[..n]);
                    self.gs.gd[j] = (0..n).map(|i| self.grad[i] * self.k[i]).sum();
                }
            } else {
                let (k1, rest) = self.k.split_at_mut(n);
                k1.copy_from_slice(&rest[5 * n..6 * n]);
            }
            h *= fac;
        }
        self.h = h;
        Ok(Advance::Reached(t))
    }
}

fn push_step(steps: &mut Vec<f64>, t: f64, h: f64, r: &[f64]) {
    steps.push(t);
    steps.push(h);
    steps.extend_from_slice(r);
}

/// Dense output `x(theta)` of a DP5 step.
fn interp(r: &[f64], n: usize, th: f64, x: &mut [f64]) {
    let th1 = 1.0 - th;
    for i in 0..n {
        x[i] = r[i]
            + th * (r[n + i] + th1 * (r[2 * n + i] + th * (r[3 * n + i] + th1 * r[4 * n + i])));
    }
}

/// `dx/dtheta` of the dense output.
fn interp_deriv(r: &[f64], n: usize, th: f64, dx: &mut [f64]) {
    let th1 = 1.0 - th;
    for i in 0..n {
        let (r2, r3, r4, r5) = (r[n + i], r[2 * n + i], r[3 * n + i], r[4 * n + i]);
        let q = r3 + th * (r4 + th1 * r5);
        let dq = r4 + (1.0 - 2.0 * th) * r5;
        let pp = r2 + th1 * q;
        let dp = -q + th1 * dq;
        dx[i] = pp + th * dp;
    }
}
