//! Costate for general (non-affine) modes along a hybrid-sim execution with dense output:
//! classic 4th-order Runge-Kutta backward in time on the forward dense solution.
//!
//! Accuracy is that of the forward dense output (Dormand-Prince interpolant, about the
//! forward tolerances) plus the backward steps, which are bounded by
//! `step_norm / ||D_x F||_1` (default 0.05: local error ~1e-9 relative per step). For affine
//! modes prefer [`crate::pwa_gradient`], which is exact.

use hybrid_sim::{Execution, HybridSystem};

use crate::costate::{CostGradient, check_transition};
use crate::dense::norm1;
use crate::error::AdjointError;
use crate::saltation::costate_jump;
use crate::signal::InputSignal;

/// Settings of [`general_gradient`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneralSettings {
    /// Backward steps satisfy `h ||D_x F||_1 <= step_norm` (default 0.05).
    pub step_norm: f64,
    /// Largest backward step in time units (default +inf).
    pub max_step: f64,
}

impl Default for GeneralSettings {
    fn default() -> Self {
        Self {
            step_norm: 0.05,
            max_step: f64::INFINITY,
        }
    }
}

struct Buf {
    x: Vec<f64>,
    u: Vec<f64>,
    jx: Vec<f64>,
    ju: Vec<f64>,
    dudth: Vec<f64>,
    lb: Vec<f64>,
}

/// Evaluates `k = -lambda D_x F` and `m = lambda D_u F du/dtheta` at time t of the input
/// piece `piece = (t0, t1)`: the input is evaluated strictly inside the piece (a stage on a
/// knot must see the piece's own polynomial, not the next one).
#[allow(clippy::too_many_arguments)]
fn rhs<S: HybridSystem + ?Sized>(
    sys: &S,
    seg: &hybrid_sim::Segment,
    input: &dyn InputSignal,
    piece: (f64, f64),
    t: f64,
    lam: &[f64],
    b: &mut Buf,
    k: &mut [f64],
    m: &mut [f64],
) -> Result<f64, AdjointError> {
    let n = lam.len();
    let p = b.u.len();
    let np = m.len();
    if !seg.eval(t, &mut b.x[..n]) {
        return Err(AdjointError::InvalidInput {
            what: "execution",
            detail: "no dense output: simulate with SimSettings::dense_output = true".into(),
        });
    }
    let d = 1e-10 * (piece.1 - piece.0);
    let tu = t.clamp(piece.0 + d, piece.1 - d);
    input.eval(tu, &mut b.u);
    sys.jacobian_x(seg.mode, t, &b.x[..n], &b.u, &mut b.jx[..n * n]);
    for j in 0..n {
        k[j] = -(0..n).map(|i| lam[i] * b.jx[i * n + j]).sum::<f64>();
    }
    if p > 0 && np > 0 {
        sys.jacobian_u(seg.mode, t, &b.x[..n], &b.u, &mut b.ju[..n * p]);
        input.param_jacobian(tu, &mut b.dudth[..p * np]);
        for r in 0..p {
            b.lb[r] = (0..n).map(|i| lam[i] * b.ju[i * p + r]).sum();
        }
        for j in 0..np {
            m[j] = (0..p).map(|r| b.lb[r] * b.dudth[r * np + j]).sum();
        }
    }
    Ok(norm1(&b.jx[..n * n], n))
}

/// Gradient of `phi(x(t_f))` (given `dphi`) with respect to the initial state and the input
/// parameters along a hybrid-sim execution of any [`HybridSystem`] (dense output required).
pub fn general_gradient<S: HybridSystem + ?Sized>(
    sys: &S,
    exec: &Execution,
    input: &dyn InputSignal,
    dphi: &[f64],
    settings: &GeneralSettings,
    out: &mut CostGradient,
) -> Result<(), AdjointError> {
    if !(settings.step_norm > 0.0 && settings.max_step > 0.0) {
        return Err(AdjointError::InvalidInput {
            what: "GeneralSettings",
            detail: "step_norm and max_step must be positive".into(),
        });
    }
    let Some(last) = exec.segments.last() else {
        return Err(AdjointError::Simulation("empty execution".into()));
    };
    if dphi.len() != last.dim() {
        return Err(AdjointError::InvalidInput {
            what: "dphi",
            detail: format!("length {} but x(t_f) has {}", dphi.len(), last.dim()),
        });
    }
    if exec.events.len() + 1 != exec.segments.len() {
        return Err(AdjointError::InvalidInput {
            what: "execution",
            detail: "needs one more segment than events".into(),
        });
    }
    let p = sys.input_dim();
    let np = input.n_params();
    let nmax = exec.segments.iter().map(|s| s.dim()).max().unwrap_or(0);
    let mut b = Buf {
        x: vec![0.0; nmax],
        u: vec![0.0; p],
        jx: vec![0.0; nmax * nmax],
        ju: vec![0.0; nmax * p],
        dudth: vec![0.0; (p * np).max(1)],
        lb: vec![0.0; p],
    };
    let mut lam = dphi.to_vec();
    let mut mu = vec![0.0; np];
    let (mut ks, mut ms): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (
        (0..4).map(|_| vec![0.0; nmax]).collect(),
        (0..4).map(|_| vec![0.0; np]).collect(),
    );
    let mut stage = vec![0.0; nmax];
    let knots = input.breakpoints();
    out.events_on_knots = 0;
    for si in (0..exec.segments.len()).rev() {
        let seg = &exec.segments[si];
        let n = seg.dim();
        if lam.len() != n {
            return Err(AdjointError::InvalidInput {
                what: "execution",
                detail: format!(
                    "segment {si}: dimension {n} but the costate has {}",
                    lam.len()
                ),
            });
        }
        // pieces between knots, backward
        let mut t1 = seg.t_end;
        let mut ik = knots.partition_point(|&k| k < t1);
        while t1 > seg.t_start {
            while ik > 0 && knots[ik - 1] >= t1 {
                ik -= 1;
            }
            let t0 = if ik > 0 {
                knots[ik - 1].max(seg.t_start)
            } else {
                seg.t_start
            };
            // RK4 steps from t1 down to t0
            let mut t = t1;
            while t > t0 {
                let nrm = rhs(
                    sys,
                    seg,
                    input,
                    (t0, t1),
                    t,
                    &lam,
                    &mut b,
                    &mut ks[0][..n],
                    &mut ms[0],
                )?;
                let mut h = (settings.step_norm / nrm.max(1e-300))
                    .min(settings.max_step)
                    .min(t - t0);
                if t - h - t0 < 1e-12 * (t - t0) {
                    h = t - t0;
                }
                for s in 1..4 {
                    let c = if s == 3 { h } else { 0.5 * h };
                    for j in 0..n {
                        stage[j] = lam[j] - c * ks[s - 1][j];
                    }
                    let (head, tail) = ks.split_at_mut(s);
                    let _ = head;
                    rhs(
                        sys,
                        seg,
                        input,
                        (t0, t1),
                        t - c,
                        &stage[..n],
                        &mut b,
                        &mut tail[0][..n],
                        &mut ms[s],
                    )?;
                }
                for j in 0..n {
                    lam[j] -= h / 6.0 * (ks[0][j] + 2.0 * ks[1][j] + 2.0 * ks[2][j] + ks[3][j]);
                }
                for j in 0..np {
                    mu[j] += h / 6.0 * (ms[0][j] + 2.0 * ms[1][j] + 2.0 * ms[2][j] + ms[3][j]);
                }
                t -= h;
                if h == 0.0 {
                    break;
                }
            }
            t1 = t0;
        }
        if si > 0 {
            let ev = &exec.events[si - 1];
            let nm = ev.x_minus.len();
            let mut lm = vec![0.0; nm];
            let dgf = costate_jump(
                &lam,
                &ev.reset_jacobian,
                &ev.guard_gradient,
                &ev.f_minus,
                &ev.f_plus,
                &mut lm,
            );
            let scale = ev.guard_gradient.iter().map(|v| v * v).sum::<f64>().sqrt()
                * ev.f_minus.iter().map(|v| v * v).sum::<f64>().sqrt();
            check_transition(
                si - 1,
                ev.t,
                ev.guard,
                dgf,
                scale,
                knots,
                &mut out.events_on_knots,
            )?;
            lam = lm;
        }
    }
    out.d_x0 = lam;
    out.d_theta = mu;
    out.transitions = exec.events.len();
    out.grazes = exec.grazes.len();
    if out.d_x0.iter().chain(&out.d_theta).any(|v| !v.is_finite()) {
        return Err(AdjointError::NonFinite {
            what: "gradient",
            theta: input.params().to_vec(),
        });
    }
    Ok(())
}
