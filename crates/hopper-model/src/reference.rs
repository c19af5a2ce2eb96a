//! The closed-form trajectory of the true hopper: per-mode scalar solutions (a parabola in
//! the air, a damped oscillation on the ground) under a piecewise-constant force, event times
//! by the quadratic formula or bisection to the last bit. Independent of hybrid-sim's
//! integrators: their tests and `cargo xtask bench-sim` compare against it.

use crate::model::{AERIAL, GROUND, HopperParams};

/// A transition of the reference solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefEvent {
    /// Time.
    pub t: f64,
    /// Mode after.
    pub mode_after: usize,
    /// State before.
    pub x_minus: [f64; 2],
}

/// Closed-form trajectory of [`crate::true_system`] under a piecewise-constant force
/// (`values[k]` N on `[knots[k], knots[k+1])`, the last value afterwards), from `(mode0, x0)`
/// (mm, mm/s) at `t0` to `t_end`. The ground mode must be under-damped (`damping_ratio < 1`).
/// Returns the transitions and the final `(mode, state)`.
pub fn closed_form(
    p: &HopperParams,
    mode0: usize,
    x0: [f64; 2],
    t0: f64,
    t_end: f64,
    knots: &[f64],
    values: &[f64],
) -> (Vec<RefEvent>, usize, [f64; 2]) {
    let mut events = Vec::new();
    let mut mode = mode0;
    let mut x = x0;
    let mut t = t0;
    let w0 = p.omega();
    let sigma = p.damping_ratio * w0;
    let wd = (w0 * w0 - sigma * sigma).sqrt();
    let (gain, g, l) = (p.input_gain(), 1000.0 * p.gravity, p.rest_length_mm);
    while t < t_end {
        let k = knots.partition_point(|&kk| kk <= t).saturating_sub(1);
        let u = values[k.min(values.len() - 1)];
        let piece_end = if k + 1 < knots.len() && knots[k + 1] > t {
            knots[k + 1].min(t_end)
        } else {
            t_end
        };
        let span = piece_end - t;
        // Flow of the current mode: state after s, and the guard function along it.
        let flow = |s: f64, mode: usize, x: [f64; 2]| -> [f64; 2] {
            if mode == AERIAL {
                let a = gain * u - g;
                [x[0] + x[1] * s + 0.5 * a * s * s, x[1] + a * s]
            } else {
                let heq = l + (gain * u - g) / (w0 * w0);
                let y0 = x[0] - heq;
                let v0 = x[1];
                let e = (-sigma * s).exp();
                let (sn, cs) = (wd * s).sin_cos();
                let y = e * (y0 * cs + (v0 + sigma * y0) / wd * sn);
                let v = e * (v0 * cs - (w0 * w0 * y0 + sigma * v0) / wd * sn);
                [heq + y, v]
            }
        };
        let guard =
            |z: [f64; 2], mode: usize| -> f64 { if mode == AERIAL { z[0] - l } else { l - z[0] } };
        // First crossing of the guard from >= 0 to < 0 in (0, span].
        let mut crossing = None;
        if mode == AERIAL {
            // Quadratic: 0.5 a s^2 + v s + (h - l) = 0, decreasing crossing.
            let a = gain * u - g;
            let (qa, qb, qc) = (0.5 * a, x[1], x[0] - l);
            let mut roots = Vec::new();
            if qa == 0.0 {
                if qb != 0.0 {
                    roots.push(-qc / qb);
                }
            } else {
                let disc = qb * qb - 4.0 * qa * qc;
                if disc >= 0.0 {
                    let q = -0.5 * (qb + qb.signum() * disc.sqrt());
                    if q != 0.0 {
                        roots.push(q / qa);
                        roots.push(qc / q);
                    } else {
                        roots.push(0.0);
                    }
                }
            }
            let mut best = f64::INFINITY;
            for r in roots {
                // Decreasing crossing strictly after the start.
                if r > 0.0 && r <= span && x[1] + a * r < 0.0 && r < best {
                    best = r;
                }
            }
            if best.is_finite() {
                crossing = Some(best);
            }
        } else {
            // Scan at 1/256 of the damped period, then bisect to the last bit.
            let ds = (2.0 * std::f64::consts::PI / wd) / 256.0;
            let mut s_prev = 0.0;
            let mut g_prev = guard(x, mode).max(0.0);
            let steps = (span / ds).ceil().max(1.0) as usize;
            for i in 1..=steps {
                let s = (i as f64 * ds).min(span);
                let g = guard(flow(s, mode, x), mode);
                if g < 0.0 {
                    let (mut lo, mut hi) = (s_prev, s);
                    for _ in 0..200 {
                        let mid = 0.5 * (lo + hi);
                        if mid <= lo || mid >= hi {
                            break;
                        }
                        let gm = if mid == 0.0 {
                            g_prev
                        } else {
                            guard(flow(mid, mode, x), mode)
                        };
                        if gm < 0.0 {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    crossing = Some(hi);
                    break;
                }
                s_prev = s;
                g_prev = g;
            }
        }
        match crossing {
            Some(s) => {
                let xm = flow(s, mode, x);
                let te = t + s;
                let target = if mode == AERIAL { GROUND } else { AERIAL };
                events.push(RefEvent {
                    t: te,
                    mode_after: target,
                    x_minus: xm,
                });
                x = if mode == AERIAL {
                    [xm[0], p.restitution * xm[1]]
                } else {
                    xm
                };
                mode = target;
                t = te;
            }
            None => {
                x = flow(span, mode, x);
                t = piece_end;
            }
        }
    }
    (events, mode, x)
}
