//! Backward costate along an execution of a piecewise-affine hybrid system, and the gradient
//! of a final (plus sampled running) cost with respect to the initial state and the input
//! parameters.
//!
//! Within a mode the costate is propagated exactly, `lambda(t) = lambda(s) expm(A (s - t))`;
//! the input-parameter integral `int lambda B du/dtheta dt` is exact for piecewise-constant
//! inputs (augmented exponential of `[[A, B], [0, 0]]`) and 8-point Gauss-Legendre on
//! sub-intervals with `||A||_1 h <= 1` otherwise (error below 1e-16 relative for polynomial
//! inputs). At transitions the costate jumps through the saltation matrix.

use crate::dense::{GL8, dot, expm_into, expm_scratch_len, norm1, row_times};
use crate::error::AdjointError;
use crate::saltation::costate_jump;
use crate::signal::InputSignal;
use crate::system::{AffineModes, Trajectory};

/// A point cost at time `t`: its derivatives with respect to x (in the mode active at t,
/// after any transition at t) and to u. The value itself is the caller's business.
#[derive(Debug, Clone, Default)]
pub struct PointCost {
    /// Time.
    pub t: f64,
    /// dL/dx (length n of the active mode).
    pub dl_dx: Vec<f64>,
    /// dL/du (length p), may be empty when L does not depend on u.
    pub dl_du: Vec<f64>,
}

/// Gradient of a cost with respect to the initial state and the input parameters.
#[derive(Debug, Clone, Default)]
pub struct CostGradient {
    /// dJ/dx(t0) (the costate at t0).
    pub d_x0: Vec<f64>,
    /// dJ/dtheta.
    pub d_theta: Vec<f64>,
    /// Number of transitions crossed.
    pub transitions: usize,
    /// Transitions that landed on an input breakpoint (within 1e-12 relative): there the cost
    /// is only one-sidedly differentiable for a discontinuous input; the gradient returned is
    /// the one for the input value `u(t_i)` as evaluated by the signal (see docs/adjoint.md).
    pub events_on_knots: usize,
    /// Near-misses of guards along the execution (hybrid-sim's `Graze`): there a small
    /// perturbation adds a transition, so the cost is not differentiable and the gradient is
    /// the one of the execution without it (one-sided). 0 for a differentiable point.
    pub grazes: usize,
}

/// Reusable buffers for [`pwa_gradient`] (the backward pass does not allocate once sized).
#[derive(Debug, Default, Clone)]
pub struct CostateWorkspace {
    aug: Vec<f64>,
    e: Vec<f64>,
    scratch: Vec<f64>,
    lam: Vec<f64>,
    lam2: Vec<f64>,
    lamq: Vec<f64>,
    w: Vec<f64>,
    jac: Vec<f64>,
    /// Augmented exponentials of this call: (mode, h, k, expm) reused for pieces whose lengths
    /// agree to 64 ulps (uniform input grids); cleared at the start of every call.
    cache: Vec<(usize, f64, usize, Vec<f64>)>,
    cache_len: usize,
    cache_next: usize,
}

impl CostateWorkspace {
    fn size(&mut self, nmax: usize, p: usize, np: usize) {
        let k = nmax + p;
        let grow = |v: &mut Vec<f64>, len: usize| {
            if v.len() < len {
                v.resize(len, 0.0);
            }
        };
        grow(&mut self.aug, k * k);
        grow(&mut self.e, k * k);
        grow(&mut self.scratch, expm_scratch_len(k));
        grow(&mut self.lam, k);
        grow(&mut self.lam2, k);
        grow(&mut self.lamq, nmax);
        grow(&mut self.w, p.max(1));
        grow(&mut self.jac, (p * np).max(1));
    }
}

/// Checks that a trajectory is consistent with the system (dimensions, mode chain, times).
pub fn validate_trajectory<S: AffineModes + ?Sized>(
    sys: &S,
    traj: &Trajectory,
) -> Result<(), AdjointError> {
    let bad = |detail: String| {
        Err(AdjointError::InvalidInput {
            what: "trajectory",
            detail,
        })
    };
    if !(traj.t0.is_finite() && traj.tf.is_finite() && traj.tf >= traj.t0) {
        return bad(format!(
            "need finite t0 <= tf, got [{}, {}]",
            traj.t0, traj.tf
        ));
    }
    let nm = sys.n_modes();
    if traj.mode0 >= nm || traj.mode_final >= nm {
        return bad("mode index out of range".into());
    }
    if traj.x0.len() != sys.state_dim(traj.mode0) {
        return bad(format!(
            "x0 has length {}, mode {} has dimension {}",
            traj.x0.len(),
            traj.mode0,
            sys.state_dim(traj.mode0)
        ));
    }
    let mut mode = traj.mode0;
    let mut t = traj.t0;
    for (i, e) in traj.transitions.iter().enumerate() {
        if e.mode_minus != mode || e.mode_plus >= nm {
            return bad(format!(
                "transition {i}: leaves mode {} but the execution is in mode {mode}",
                e.mode_minus
            ));
        }
        if !(e.t >= t && e.t <= traj.tf) {
            return bad(format!(
                "transition {i}: time {} out of order or outside [t0, tf]",
                e.t
            ));
        }
        let (nm, np) = (sys.state_dim(e.mode_minus), sys.state_dim(e.mode_plus));
        if e.x_minus.len() != nm
            || e.x_plus.len() != np
            || e.f_minus.len() != nm
            || e.f_plus.len() != np
            || e.guard_gradient.len() != nm
            || e.reset_jacobian.len() != np * nm
        {
            return bad(format!(
                "transition {i}: state, vector-field, guard-gradient or reset-Jacobian lengths do not match the mode dimensions {nm} -> {np}"
            ));
        }
        mode = e.mode_plus;
        t = e.t;
    }
    if mode != traj.mode_final || traj.x_final.len() != sys.state_dim(mode) {
        return bad("final mode/state does not match the last transition".into());
    }
    Ok(())
}

/// Rejects transition `event` (at time `t`, through `guard`) when crossed tangentially
/// (`dg_f` NaN or `|dg_f| <= 1e-12 scale`, `scale = |Dg| |F|`), and counts it in
/// `events_on_knots` when it falls on an input knot (within `1e-12 max(|t|, 1)`).
pub(crate) fn check_transition(
    event: usize,
    t: f64,
    guard: usize,
    dg_f: f64,
    scale: f64,
    knots: &[f64],
    events_on_knots: &mut usize,
) -> Result<(), AdjointError> {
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
    if k < knots.len() && (knots[k] - t).abs() <= tol {
        *events_on_knots += 1;
    }
    Ok(())
}

/// Gradient of `J = phi(x(t_f)) + sum_k L_k` along `traj`, given `dphi = dphi/dx(t_f)` and
/// the point costs' derivatives `points` (sorted by time, within [t0, tf]).
///
/// `input` must be the signal used for the forward simulation. Errors on tangency at a
/// transition (`|Dg F-| <= 1e-12 |Dg| |F-|`) and on inconsistent data.
pub fn pwa_gradient<S: AffineModes + ?Sized>(
    sys: &S,
    traj: &Trajectory,
    input: &dyn InputSignal,
    dphi: &[f64],
    points: &[PointCost],
    ws: &mut CostateWorkspace,
    out: &mut CostGradient,
) -> Result<(), AdjointError> {
    validate_trajectory(sys, traj)?;
    let p = sys.input_dim();
    if input.dim() != p {
        return Err(AdjointError::InvalidInput {
            what: "input",
            detail: format!("input has dimension {}, system expects {p}", input.dim()),
        });
    }
    if dphi.len() != traj.x_final.len() {
        return Err(AdjointError::InvalidInput {
            what: "dphi",
            detail: format!(
                "length {} but x(t_f) has {}",
                dphi.len(),
                traj.x_final.len()
            ),
        });
    }
    for (k, pc) in points.iter().enumerate() {
        if !(pc.t >= traj.t0 && pc.t <= traj.tf) || (k > 0 && pc.t < points[k - 1].t) {
            return Err(AdjointError::InvalidInput {
                what: "point costs",
                detail: format!(
                    "point {k} at t = {} is out of order or outside [t0, tf]",
                    pc.t
                ),
            });
        }
        if !(pc.dl_du.is_empty() || pc.dl_du.len() == p) {
            return Err(AdjointError::InvalidInput {
                what: "point costs",
                detail: format!(
                    "point {k}: dl_du has length {}, expected {p} or 0",
                    pc.dl_du.len()
                ),
            });
        }
    }
    let np = input.n_params();
    let nmax = (0..sys.n_modes())
        .map(|m| sys.state_dim(m))
        .max()
        .unwrap_or(0);
    ws.size(nmax, p, np);
    ws.cache_len = 0;
    ws.cache_next = 0;
    out.d_theta.clear();
    out.d_theta.resize(np, 0.0);
    out.transitions = traj.transitions.len();
    out.events_on_knots = 0;
    out.grazes = traj.grazes;

    let knots: &[f64] = input.breakpoints();
    let pc_input = input.polynomial_degree() == Some(0);
    let mut mode = traj.mode_final;
    let mut n = sys.state_dim(mode);
    ws.lam[..n].copy_from_slice(dphi);
    let mut tc = traj.tf;
    let mut ie = traj.transitions.len();
    let mut ip = points.len();
    let mut ik = knots.partition_point(|&k| k < traj.tf);
    loop {
        // next item (backward in time)
        let te = if ie > 0 {
            traj.transitions[ie - 1].t
        } else {
            f64::NEG_INFINITY
        };
        let tp = if ip > 0 {
            points[ip - 1].t
        } else {
            f64::NEG_INFINITY
        };
        while ik > 0 && knots[ik - 1] >= tc {
            ik -= 1;
        }
        let tk = if ik > 0 && knots[ik - 1] > traj.t0 {
            knots[ik - 1]
        } else {
            f64::NEG_INFINITY
        };
        let tnext = te.max(tp).max(tk).max(traj.t0);
        if tnext < tc {
            propagate(
                sys,
                mode,
                n,
                tnext,
                tc,
                input,
                pc_input,
                ws,
                &mut out.d_theta,
            );
            tc = tnext;
        }
        if ip > 0 && points[ip - 1].t >= tc {
            let pcst = &points[ip - 1];
            if pcst.dl_dx.len() != n {
                return Err(AdjointError::InvalidInput {
                    what: "point costs",
                    detail: format!(
                        "point {}: dl_dx has length {}, mode {mode} has dimension {n}",
                        ip - 1,
                        pcst.dl_dx.len()
                    ),
                });
            }
            for i in 0..n {
                ws.lam[i] += pcst.dl_dx[i];
            }
            if !pcst.dl_du.is_empty() {
                input.param_jacobian(pcst.t, &mut ws.jac[..p * np]);
                for j in 0..np {
                    out.d_theta[j] += (0..p)
                        .map(|r| pcst.dl_du[r] * ws.jac[r * np + j])
                        .sum::<f64>();
                }
            }
            ip -= 1;
            continue;
        }
        if ie > 0 && traj.transitions[ie - 1].t >= tc {
            let ev = &traj.transitions[ie - 1];
            let (m_minus, m_plus) = (ev.mode_minus, ev.mode_plus);
            let nm = sys.state_dim(m_minus);
            let _ = m_plus;
            let dg = &ev.guard_gradient;
            let fm = &ev.f_minus;
            let dgf = costate_jump(
                &ws.lam[..n],
                &ev.reset_jacobian,
                dg,
                fm,
                &ev.f_plus,
                &mut ws.lam2[..nm],
            );
            let scale = dot(dg, dg).sqrt() * dot(fm, fm).sqrt();
            check_transition(
                ie - 1,
                ev.t,
                ev.guard,
                dgf,
                scale,
                knots,
                &mut out.events_on_knots,
            )?;
            std::mem::swap(&mut ws.lam, &mut ws.lam2);
            mode = m_minus;
            n = nm;
            ie -= 1;
            continue;
        }
        if tc <= traj.t0 {
            break;
        }
    }
    out.d_x0.clear();
    out.d_x0.extend_from_slice(&ws.lam[..n]);
    if out.d_x0.iter().chain(&out.d_theta).any(|v| !v.is_finite()) {
        return Err(AdjointError::NonFinite {
            what: "gradient",
            theta: input.params().to_vec(),
        });
    }
    Ok(())
}

/// Costate from `s1` back to `s0` within `mode` (no breakpoint, transition or point inside).
fn propagate<S: AffineModes + ?Sized>(
    sys: &S,
    mode: usize,
    n: usize,
    s0: f64,
    s1: f64,
    input: &dyn InputSignal,
    pc_input: bool,
    ws: &mut CostateWorkspace,
    d_theta: &mut [f64],
) {
    let p = sys.input_dim();
    let np = d_theta.len();
    let a = sys.a(mode);
    let b = sys.b(mode);
    let h = s1 - s0;
    if pc_input || p == 0 || np == 0 {
        // exp(h [[A, B], [0, 0]]) = [[E, Psi], [0, I]]; lambda_u(s0) = lambda(s1) Psi.
        let k = n + p;
        let tol = 64.0 * f64::EPSILON * h.abs();
        let hit = ws.cache[..ws.cache_len]
            .iter()
            .position(|(m, hc, kc, _)| *m == mode && *kc == k && (hc - h).abs() <= tol);
        let slot = match hit {
            Some(i) => i,
            None => {
                let aug = &mut ws.aug[..k * k];
                aug.iter_mut().for_each(|v| *v = 0.0);
                for i in 0..n {
                    aug[i * k..i * k + n].copy_from_slice(&a[i * n..(i + 1) * n]);
                    aug[i * k + n..i * k + n + p].copy_from_slice(&b[i * p..(i + 1) * p]);
                }
                expm_into(&ws.aug[..k * k], k, h, &mut ws.e[..k * k], &mut ws.scratch);
                const SLOTS: usize = 16;
                let i = if ws.cache_len < SLOTS {
                    ws.cache_len += 1;
                    ws.cache_len - 1
                } else {
                    ws.cache_next = (ws.cache_next + 1) % SLOTS;
                    ws.cache_next
                };
                if i == ws.cache.len() {
                    ws.cache.push((mode, h, k, Vec::new()));
                }
                let entry = &mut ws.cache[i];
                entry.0 = mode;
                entry.1 = h;
                entry.2 = k;
                entry.3.clear();
                entry.3.extend_from_slice(&ws.e[..k * k]);
                i
            }
        };
        // new lambda and w = lambda Psi
        row_times(
            &ws.lam[..n],
            &ws.cache[slot].3[..n * k],
            &mut ws.lam2[..k],
            n,
            k,
        );
        if p > 0 && np > 0 {
            input.param_jacobian(0.5 * (s0 + s1), &mut ws.jac[..p * np]);
            for j in 0..np {
                let mut v = 0.0;
                for r in 0..p {
                    v += ws.lam2[n + r] * ws.jac[r * np + j];
                }
                d_theta[j] += v;
            }
        }
        ws.lam[..n].copy_from_slice(&ws.lam2[..n]);
        return;
    }
    // General input: Gauss-Legendre on sub-intervals with ||A|| h_sub <= 1.
    let na = norm1(a, n);
    let nsub = ((na * h).ceil() as usize).max(1);
    let hs = h / nsub as f64;
    for sidx in (0..nsub).rev() {
        let lo = s0 + sidx as f64 * hs;
        let hi = if sidx + 1 == nsub { s1 } else { lo + hs };
        let hh = hi - lo;
        for &(xq, wq) in GL8.iter() {
            let tq = lo + xq * hh;
            expm_into(a, n, hi - tq, &mut ws.e[..n * n], &mut ws.scratch);
            row_times(&ws.lam[..n], &ws.e[..n * n], &mut ws.lamq[..n], n, n);
            // w = lambda(tq) B
            row_times(&ws.lamq[..n], b, &mut ws.w[..p], n, p);
            input.param_jacobian(tq, &mut ws.jac[..p * np]);
            for j in 0..np {
                let mut v = 0.0;
                for r in 0..p {
                    v += ws.w[r] * ws.jac[r * np + j];
                }
                d_theta[j] += wq * hh * v;
            }
        }
        expm_into(a, n, hh, &mut ws.e[..n * n], &mut ws.scratch);
        row_times(&ws.lam[..n], &ws.e[..n * n], &mut ws.lam2[..n], n, n);
        ws.lam[..n].copy_from_slice(&ws.lam2[..n]);
    }
}
