//! Shared event logic of both integrators: domain checks at segment starts, building transition
//! records, Zeno detection, and bracketing root finders.

use crate::{Event, Execution, HybridSystem, InputSignal, SimError, SimSettings};

/// Guard bookkeeping for the current segment (one entry per guard of the mode).
#[derive(Debug, Default)]
pub(crate) struct GuardState {
    /// g at the start of the current step.
    pub g: Vec<f64>,
    /// dg/dt at the start of the current step.
    pub gd: Vec<f64>,
    /// The segment started on this guard (|g| <= domain_tol, moving inward): g is taken as 0 there.
    pub on_guard: Vec<bool>,
}

impl GuardState {
    pub fn resize(&mut self, m: usize) {
        self.g.clear();
        self.g.resize(m, 0.0);
        self.gd.clear();
        self.gd.resize(m, 0.0);
        self.on_guard.clear();
        self.on_guard.resize(m, false);
    }
}

/// How far from zero a guard value may be and still count as "on the guard": the relative
/// setting `domain_tol` times the guard's scale at `x`, `sum_i |dg/dx_i x_i| + |g(x)|` (the size
/// of the terms whose rounding makes g), plus the guard's change over the time rounding of an
/// event located to a few ulps, `8 eps (|t| + span) |dg/dt|` (`span` = the simulated interval).
pub(crate) fn guard_tolerance(
    settings: &SimSettings,
    t: f64,
    span: f64,
    x: &[f64],
    g: f64,
    grad: &[f64],
    gd: f64,
) -> f64 {
    let scale: f64 = grad.iter().zip(x).map(|(a, v)| (a * v).abs()).sum::<f64>() + g.abs();
    settings.domain_tol * scale + 8.0 * f64::EPSILON * (t.abs() + span) * gd.abs()
}

/// Whether a local minimum `gmin >= 0` of a guard along the flow (at time t, state x, guard
/// gradient `grad`, velocity `f`, curvature `g'' = curvature > 0`) is a graze: so close to the
/// guard that a perturbation of the rounding size, or one that makes a crossing so shallow
/// that it would be reported as a tangency (entry speed `sqrt(2 g'' gmin) <= tangency_tol
/// |grad g| |F|`), changes the execution. The cost of such an execution is not
/// differentiable there.
#[allow(clippy::too_many_arguments)]
pub(crate) fn is_graze(
    settings: &SimSettings,
    t: f64,
    span: f64,
    x: &[f64],
    gmin: f64,
    grad: &[f64],
    f: &[f64],
    curvature: f64,
) -> bool {
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let speed = settings.tangency_tol * norm(grad) * norm(f);
    let shallow = if curvature > 0.0 {
        speed * speed / (2.0 * curvature)
    } else {
        0.0
    };
    gmin <= shallow.max(guard_tolerance(settings, t, span, x, gmin, grad, 0.0))
}

/// Checks that `x` is in the domain of `mode` at the start of a segment and fills `gs`.
/// `f` is F(t, x, u(t)); `grad` is scratch of length n; `span` the simulated interval's length.
/// Right after a transition, `exec`'s last event is the one that started the segment: four
/// times its guard residual is added to the tolerance (both integrators locate later crossings
/// of a guard the segment starts on relative to its starting value, so a residual accepted
/// once stays with the state and must be accepted again when the speed has dropped).
pub(crate) fn start_segment<S: HybridSystem + ?Sized>(
    sys: &S,
    settings: &SimSettings,
    exec: &Execution,
    mode: usize,
    t: f64,
    span: f64,
    x: &[f64],
    f: &[f64],
    grad: &mut [f64],
    gs: &mut GuardState,
) -> Result<(), SimError> {
    let m = sys.n_guards(mode);
    gs.resize(m);
    let slack = exec
        .events
        .last()
        .map_or(0.0, |e| 4.0 * e.guard_residual.abs());
    for j in 0..m {
        let g = sys.guard(mode, j, x);
        if !g.is_finite() {
            return Err(SimError::NonFinite {
                t,
                mode,
                what: "guard value",
            });
        }
        sys.guard_gradient(mode, j, x, grad);
        let gd: f64 = grad.iter().zip(f).map(|(a, b)| a * b).sum();
        let tol = guard_tolerance(settings, t, span, x, g, grad, gd) + slack;
        if g < -tol {
            return Err(SimError::OutsideDomain {
                t,
                mode,
                guard: j,
                value: g,
            });
        }
        if g <= tol {
            if gd < 0.0 {
                // On the guard and moving out: the state leaves its domain at once.
                return Err(SimError::LeavesDomain {
                    t,
                    mode,
                    guard: j,
                    normal_speed: gd,
                });
            }
            gs.on_guard[j] = true;
            gs.g[j] = 0.0;
        } else {
            gs.g[j] = g;
        }
        gs.gd[j] = gd;
    }
    Ok(())
}

/// Builds the transition record at a located crossing and checks Assumption 1 (a tangency right
/// after an accumulation of transitions is reported as Zeno, see [`tangency_or_zeno`]).
pub(crate) fn make_event<S: HybridSystem + ?Sized>(
    sys: &S,
    settings: &SimSettings,
    input: &dyn InputSignal,
    exec: &Execution,
    mode: usize,
    guard: usize,
    t: f64,
    x_minus: &[f64],
) -> Result<Event, SimError> {
    make_event_inner(sys, settings, input, mode, guard, t, x_minus)
        .map_err(|e| tangency_or_zeno(exec, settings, e))
}

/// Turns a tangency met right after an accumulation of transitions (at least 3 within
/// `zeno_window`) into a Zeno report.
pub(crate) fn tangency_or_zeno(
    exec: &Execution,
    settings: &SimSettings,
    err: SimError,
) -> SimError {
    if let SimError::GuardTangency { t, .. } = err {
        let count = recent_events(exec, settings, t);
        if count >= 3 {
            return SimError::Zeno {
                t,
                events: count,
                window: settings.zeno_window,
            };
        }
    }
    err
}

fn recent_events(exec: &Execution, settings: &SimSettings, t: f64) -> usize {
    exec.events
        .iter()
        .rev()
        .take_while(|e| e.t >= t - settings.zeno_window)
        .count()
}

fn make_event_inner<S: HybridSystem + ?Sized>(
    sys: &S,
    settings: &SimSettings,
    input: &dyn InputSignal,
    mode: usize,
    guard: usize,
    t: f64,
    x_minus: &[f64],
) -> Result<Event, SimError> {
    let n = x_minus.len();
    let target = sys.guard_target(mode, guard);
    let nt = sys.state_dim(target);
    let mut u = vec![0.0; sys.input_dim()];
    input.eval(t, &mut u);
    let mut f_minus = vec![0.0; n];
    sys.vector_field(mode, t, x_minus, &u, &mut f_minus);
    let mut grad = vec![0.0; n];
    sys.guard_gradient(mode, guard, x_minus, &mut grad);
    let speed: f64 = grad.iter().zip(&f_minus).map(|(a, b)| a * b).sum();
    let gn = grad.iter().map(|v| v * v).sum::<f64>().sqrt();
    let fnorm = f_minus.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(speed.is_finite() && fnorm.is_finite()) {
        return Err(SimError::NonFinite {
            t,
            mode,
            what: "vector field at a crossing",
        });
    }
    if speed.abs() <= settings.tangency_tol * gn * fnorm || speed >= 0.0 {
        return Err(SimError::GuardTangency {
            t,
            mode,
            guard,
            normal_speed: speed,
        });
    }
    let mut x_plus = vec![0.0; nt];
    sys.reset(mode, guard, x_minus, &mut x_plus);
    if x_plus.iter().any(|v| !v.is_finite()) {
        return Err(SimError::NonFinite {
            t,
            mode: target,
            what: "reset state",
        });
    }
    let mut f_plus = vec![0.0; nt];
    sys.vector_field(target, t, &x_plus, &u, &mut f_plus);
    let mut reset_jacobian = vec![0.0; nt * n];
    sys.reset_jacobian(mode, guard, x_minus, &mut reset_jacobian);
    let guard_residual = sys.guard(mode, guard, x_minus);
    Ok(Event {
        t,
        mode_before: mode,
        mode_after: target,
        guard,
        x_minus: x_minus.to_vec(),
        x_plus,
        u,
        f_minus,
        f_plus,
        guard_gradient: grad,
        reset_jacobian,
        guard_residual,
    })
}

/// Pushes the event and checks the event limits (count, Zeno window).
pub(crate) fn record_event(
    exec: &mut Execution,
    settings: &SimSettings,
    event: Event,
) -> Result<(), SimError> {
    let t = event.t;
    exec.events.push(event);
    if exec.events.len() > settings.max_events {
        return Err(SimError::LimitReached {
            name: "max_events",
            limit: settings.max_events,
            t,
        });
    }
    let mut count = 0;
    for e in exec.events.iter().rev() {
        if e.t < t - settings.zeno_window {
            break;
        }
        count += 1;
        if count > settings.zeno_events {
            return Err(SimError::Zeno {
                t,
                events: count,
                window: settings.zeno_window,
            });
        }
    }
    Ok(())
}

/// Illinois (modified regula falsi) on `[a, b]` with `fa > 0 > fb` (or `fa >= 0` taken as
/// positive); returns a point of the bracket within `tol` of the sign change.
pub(crate) fn illinois(
    mut f: impl FnMut(f64) -> f64,
    mut a: f64,
    mut fa: f64,
    mut b: f64,
    mut fb: f64,
    tol: f64,
) -> f64 {
    let mut side = 0i32;
    for _ in 0..200 {
        if (b - a).abs() <= tol {
            break;
        }
        let mut c = (a * fb - b * fa) / (fb - fa);
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        let fc = f(c);
        if fc == 0.0 {
            return c;
        }
        if fc < 0.0 {
            b = c;
            fb = fc;
            if side == -1 {
                fa *= 0.5;
            }
            side = -1;
        } else {
            a = c;
            fa = fc;
            if side == 1 {
                fb *= 0.5;
            }
            side = 1;
        }
    }
    // The crossing point: the first point with g <= 0 (right end of the bracket).
    b
}
