//! Executions (Definition 3): mode segments with dense output and transition events.

use std::sync::Arc;

use pwa_core::dense::{dot, vec_mat};

use crate::taylor::{MAX_TERMS, ModeInfo, taylor_derivatives, taylor_eval};

/// How a segment can be evaluated between its ends.
#[derive(Debug, Clone)]
pub(crate) enum Dense {
    /// No dense output kept.
    None,
    /// Dormand-Prince steps: per step `[t0, h, r1 (n), r2, r3, r4, r5]`.
    Rk { steps: Vec<f64> },
    /// Exact affine flow: per sub-step start `[t, x (n), U (p * (degree + 1))]`, the input's Taylor
    /// coefficients at t; between knots the exact solution is a Taylor series.
    Affine {
        info: Arc<ModeInfo>,
        degree: usize,
        knots: Vec<f64>,
    },
}

/// A piece of an execution in one mode: `tau_i = [t_start, t_end]`.
#[derive(Debug, Clone)]
pub struct Segment {
    /// Mode index.
    pub mode: usize,
    /// Start time.
    pub t_start: f64,
    /// End time (the next event's time, or the final time).
    pub t_end: f64,
    /// State at `t_start` (the reset image x+ of the previous event, or the initial state).
    pub x_start: Vec<f64>,
    /// State at `t_end` (x- of the next event, or the final state).
    pub x_end: Vec<f64>,
    pub(crate) dense: Dense,
}

impl Segment {
    /// State dimension.
    pub fn dim(&self) -> usize {
        self.x_start.len()
    }

    /// The integrator's grid on this segment: the start of every step (Runge-Kutta) or sub-step
    /// (exact flow), then `t_end`. A natural quadrature grid for backward (costate) integration.
    pub fn grid(&self) -> Vec<f64> {
        let n = self.dim();
        let mut out: Vec<f64> = match &self.dense {
            Dense::None => vec![self.t_start],
            Dense::Rk { steps } => steps.chunks(2 + 5 * n).map(|s| s[0]).collect(),
            Dense::Affine {
                info,
                degree,
                knots,
            } => knots
                .chunks(1 + n + info.mode.p() * (degree + 1))
                .map(|k| k[0])
                .collect(),
        };
        if out.is_empty() {
            out.push(self.t_start);
        }
        if *out.last().expect("non-empty") < self.t_end {
            out.push(self.t_end);
        }
        out
    }

    /// Dense state at `t` in `[t_start, t_end]` (clamped) into `x`. Without dense output
    /// only the ends are available: returns false for an interior time.
    pub fn eval(&self, t: f64, x: &mut [f64]) -> bool {
        let n = self.dim();
        if t <= self.t_start {
            x.copy_from_slice(&self.x_start);
            return true;
        }
        if t >= self.t_end {
            x.copy_from_slice(&self.x_end);
            return true;
        }
        match &self.dense {
            Dense::None => false,
            // A segment shorter than one step (it starts a few ulps before the final time or a
            // breakpoint, where the integrator jumps over the negligible remainder) has no dense
            // data: its ends are at most a few ulps of time apart, so interpolate them.
            Dense::Rk { steps } if steps.is_empty() => self.interpolate_ends(t, x),
            Dense::Affine { knots, .. } if knots.is_empty() => self.interpolate_ends(t, x),
            Dense::Rk { steps } => {
                let stride = 2 + 5 * n;
                let count = steps.len() / stride;
                // Last step with t0 <= t.
                let mut lo = 0;
                let mut hi = count;
                while hi - lo > 1 {
                    let mid = (lo + hi) / 2;
                    if steps[mid * stride] <= t {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let s = &steps[lo * stride..(lo + 1) * stride];
                let theta = ((t - s[0]) / s[1]).clamp(0.0, 1.0);
                let r = &s[2..];
                let th1 = 1.0 - theta;
                for i in 0..n {
                    x[i] = r[i]
                        + theta
                            * (r[n + i]
                                + th1
                                    * (r[2 * n + i] + theta * (r[3 * n + i] + th1 * r[4 * n + i])));
                }
                true
            }
            Dense::Affine {
                info,
                degree,
                knots,
            } => {
                let p = info.mode.p();
                let stride = 1 + n + p * (degree + 1);
                let count = knots.len() / stride;
                let mut lo = 0;
                let mut hi = count;
                while hi - lo > 1 {
                    let mid = (lo + hi) / 2;
                    if knots[mid * stride] <= t {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let k = &knots[lo * stride..(lo + 1) * stride];
                let tau = t - k[0];
                let x0 = &k[1..1 + n];
                let ucoef = &k[1 + n..];
                let mut derivs = vec![0.0; MAX_TERMS * n];
                let terms = taylor_derivatives(info, x0, ucoef, *degree, tau, &mut derivs);
                let mut xdot = vec![0.0; n];
                taylor_eval(n, &derivs, terms, tau, x, &mut xdot);
                for i in 0..n {
                    x[i] += x0[i];
                }
                true
            }
        }
    }
}

impl Segment {
    /// Linear interpolation between the segment's ends (for segments without dense data).
    fn interpolate_ends(&self, t: f64, x: &mut [f64]) -> bool {
        let w = ((t - self.t_start) / (self.t_end - self.t_start)).clamp(0.0, 1.0);
        for ((xi, a), b) in x.iter_mut().zip(&self.x_start).zip(&self.x_end) {
            *xi = a + w * (b - a);
        }
        true
    }
}

/// A transition `(t_i, x-, x+)` with everything the costate needs at the jump.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Transition time t_i.
    pub t: f64,
    /// Mode before.
    pub mode_before: usize,
    /// Mode after (the guard's target).
    pub mode_after: usize,
    /// Guard index within `mode_before`.
    pub guard: usize,
    /// State before the jump, on the guard (`g(x-) = 0` to within rounding).
    pub x_minus: Vec<f64>,
    /// State after the jump, `R(x-)`.
    pub x_plus: Vec<f64>,
    /// Input `u(t_i)` (right-continuous).
    pub u: Vec<f64>,
    /// `F_before(t_i, x-, u(t_i))`.
    pub f_minus: Vec<f64>,
    /// `F_after(t_i, x+, u(t_i))`.
    pub f_plus: Vec<f64>,
    /// `grad g(x-)` (length of `x_minus`).
    pub guard_gradient: Vec<f64>,
    /// `DR(x-)`, row-major `len(x_plus) x len(x_minus)`.
    pub reset_jacobian: Vec<f64>,
    /// `g(x-)` as evaluated (a measure of the location error).
    pub guard_residual: f64,
}

impl Event {
    /// Normal speed `grad g . F(x-)` (negative for a crossing).
    pub fn normal_speed(&self) -> f64 {
        dot(&self.guard_gradient, &self.f_minus)
    }

    /// The costate's jump at this transition, `lambda- = lambda+ Xi` with the saltation
    /// matrix `Xi = DR + (F+ - DR F-) grad g^T / (grad g . F-)`, without forming `Xi`:
    /// `lambda- = lambda+ DR + [(lambda+ F+ - lambda+ DR F-) / (grad g . F-)] grad g`.
    /// `lambda_plus` has the length of `x_plus`, `lambda_minus` of `x_minus`. Returns
    /// `grad g . F-` (negative for a crossing; near zero is a tangency). This is the one place
    /// where the workspace computes the jump (see docs/adjoint.md).
    pub fn costate_jump(&self, lambda_plus: &[f64], lambda_minus: &mut [f64]) -> f64 {
        let (nm, np) = (self.x_minus.len(), self.x_plus.len());
        vec_mat(np, nm, lambda_plus, &self.reset_jacobian, lambda_minus);
        let dgf = dot(&self.guard_gradient, &self.f_minus);
        let coef = (dot(lambda_plus, &self.f_plus) - dot(&lambda_minus[..nm], &self.f_minus)) / dgf;
        for j in 0..nm {
            lambda_minus[j] += coef * self.guard_gradient[j];
        }
        dgf
    }

    /// Saltation matrix `Xi` (row-major `len(x_plus) x len(x_minus)`): the jump of the state
    /// variation, `dx+ = Xi dx-`. Row i is the costate jump of the unit covector e_i
    /// ([`Event::costate_jump`]), so `Xi F- = F+` and `lambda- = lambda+ Xi`.
    pub fn saltation(&self) -> Vec<f64> {
        let (nm, np) = (self.x_minus.len(), self.x_plus.len());
        let mut xi = vec![0.0; np * nm];
        let mut e = vec![0.0; np];
        for i in 0..np {
            e[i] = 1.0;
            self.costate_jump(&e, &mut xi[i * nm..(i + 1) * nm]);
            e[i] = 0.0;
        }
        xi
    }
}

/// A near-miss of a guard: along the flow, guard `guard` of `mode` came down to `gap >= 0` at
/// time `t` and rose again without crossing, with `gap` so small that a crossing this deep
/// would be a tangency (`SimSettings::tangency_tol`) or within the rounding of g
/// (`SimSettings::domain_tol`). The execution is valid, but a small perturbation of the
/// initial state or input can add a transition there: a cost of this execution is not
/// differentiable at it (`hybrid-adjoint` reports grazes with every gradient).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Graze {
    /// Time of the minimum.
    pub t: f64,
    /// Mode.
    pub mode: usize,
    /// Guard index within the mode.
    pub guard: usize,
    /// The guard's value at the minimum (>= 0).
    pub gap: f64,
}

/// Counters of one simulation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimStats {
    /// Accepted steps (Runge-Kutta) or sub-steps (exact flow).
    pub steps: usize,
    /// Rejected Runge-Kutta steps.
    pub rejected: usize,
    /// Vector-field evaluations (Runge-Kutta).
    pub f_evals: usize,
    /// Root refinements (one per located crossing candidate).
    pub root_searches: usize,
}

/// An execution: segments `tau_1, ..., tau_N` joined by events at `t_1 < ... < t_{N-1}`
/// (`events[i]` joins `segments[i]` and `segments[i + 1]`).
#[derive(Debug, Clone, Default)]
pub struct Execution {
    /// Mode segments in time order.
    pub segments: Vec<Segment>,
    /// Transitions in time order.
    pub events: Vec<Event>,
    /// Near-misses of guards without a transition, in time order.
    pub grazes: Vec<Graze>,
    /// Counters.
    pub stats: SimStats,
}

/// Samples of an execution at a fixed rate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// Sample times.
    pub t: Vec<f64>,
    /// Mode at each sample.
    pub mode: Vec<usize>,
    /// State at each sample (dimension of its mode).
    pub x: Vec<Vec<f64>>,
}

impl Execution {
    /// Empty execution.
    pub fn new() -> Self {
        Self::default()
    }

    /// Remove everything (keeps the allocations of the outer vectors).
    pub fn clear(&mut self) {
        self.segments.clear();
        self.events.clear();
        self.grazes.clear();
        self.stats = SimStats::default();
    }

    /// Start time, if any segment.
    pub fn t_start(&self) -> Option<f64> {
        self.segments.first().map(|s| s.t_start)
    }

    /// Time reached (end of the last segment).
    pub fn t_end(&self) -> Option<f64> {
        self.segments.last().map(|s| s.t_end)
    }

    /// Final mode and state.
    pub fn final_state(&self) -> Option<(usize, &[f64])> {
        self.segments.last().map(|s| (s.mode, s.x_end.as_slice()))
    }

    /// Index of the segment holding `t`; at an event time the later segment (x+, right-continuous).
    pub fn segment_index_at(&self, t: f64) -> Option<usize> {
        let first = self.segments.first()?;
        let last = self.segments.last()?;
        if t < first.t_start || t > last.t_end {
            return None;
        }
        // Last segment with t_start <= t.
        let k = self.segments.partition_point(|s| s.t_start <= t);
        Some(k.saturating_sub(1))
    }

    /// Mode and state at `t` (x+ at an event time). `None` outside the execution or, without
    /// dense output, at an interior time.
    pub fn state_at(&self, t: f64) -> Option<(usize, Vec<f64>)> {
        let k = self.segment_index_at(t)?;
        let s = &self.segments[k];
        let mut x = vec![0.0; s.dim()];
        s.eval(t, &mut x).then_some((s.mode, x))
    }

    /// Mode and state at `t`, left limit at an event time (x-).
    pub fn state_at_left(&self, t: f64) -> Option<(usize, Vec<f64>)> {
        let mut k = self.segment_index_at(t)?;
        while k > 0 && self.segments[k].t_start >= t {
            k -= 1;
        }
        let s = &self.segments[k];
        let mut x = vec![0.0; s.dim()];
        s.eval(t, &mut x).then_some((s.mode, x))
    }

    /// Samples at `t_start + k / rate_hz` for every k with the time inside the execution
    /// (e.g. `rate_hz = 200.0` as in the paper's data). Each sample carries its mode (x+ at events).
    pub fn sample(&self, rate_hz: f64) -> Samples {
        let mut out = Samples::default();
        let (Some(t0), Some(t1)) = (self.t_start(), self.t_end()) else {
            return out;
        };
        if !(rate_hz > 0.0) || !rate_hz.is_finite() {
            return out;
        }
        let dt = 1.0 / rate_hz;
        let count = ((t1 - t0) / dt * (1.0 + 1e-12)).floor() as usize + 1;
        for k in 0..count {
            let t = (t0 + k as f64 * dt).min(t1);
            if let Some((m, x)) = self.state_at(t) {
                out.t.push(t);
                out.mode.push(m);
                out.x.push(x);
            }
        }
        out
    }
}
