//! Where, inside a sample interval, the state crossed from one mode's region into another's,
//! and the partition learned from those crossing points (`SsConfig::crossing`; see
//! `docs/subspace.md`, "Crossing points").
//!
//! Each identified mode `x+ = A x + B u + g` is read as the exact zero-order-hold
//! discretization of a continuous-time affine flow: with `L = logm([[A, B, g], [0, I, 0],
//! [0, 0, 1]])` ([`pwa_core::dense::zoh_log`]) the flow over the fraction `theta` of a sample,
//! the input held, is `Phi(theta) = expm(theta L)`. An interval `[t, t + 1]` in which the state
//! leaves mode a's region for mode b's at the fraction `theta` maps
//! `z = [x(t); u(t); 1]` to `x(t + 1) = [Phi_b(1 - theta) Phi_a(theta) z]_x`, exactly; the
//! crossing state `x_c = [Phi_a(theta) z]_x` lies on the guard between the two regions.
//! [`estimate_crossing`] finds `theta` from `x(t)`, `u(t)` and `x(t + 1)` by a 1-D least-squares
//! fit (a grid, then golden-section search). The first-order mixture
//! `x(t + 1) = theta P_a + (1 - theta) P_b` of the two one-step predictions is biased (it
//! evaluates mode b's dynamics at the state before the crossing); this is not.
//!
//! [`crossing_points`] applies it at the label switches of the refit's assignment (q = n: the
//! state is the measured output mapped into mode coordinates) and keeps the crossings whose
//! misfit is of the size of the modes' one-step residuals (an interval that also holds a reset,
//! such as the hopper's velocity jump at landing, fits no `theta` and is skipped).

use ndarray::{Array1, Array2, ArrayView2};
use pwa_core::dense;
use serde::{Deserialize, Serialize};

use crate::subspace::SubspaceFit;

/// How the partition uses the crossing points (`SsConfig::crossing`); used only when q = n.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CrossingPartition {
    /// Not at all: the partition learns from the refit's samples only.
    Off,
    /// Each crossing point adds two SVM samples just before and after it along the flow
    /// (`x_c - delta v_from` labelled with the mode left, `x_c + delta v_to` with the mode
    /// entered, `delta` = `crossing_offset` of a sample), of weight `crossing_weight`; the
    /// PARC-style alternation is then skipped (it would move the surface back toward the
    /// equal-dynamics line).
    Pairs,
    /// With two regions, the separating hyperplane is fitted to the crossing points directly
    /// (trimmed total least squares, [`tls_hyperplane`]) and replaces the SVM's when there are
    /// enough points (at least `2 d + 2`); otherwise as `Off`.
    Hyperplane,
}

/// The zero-order-hold flow of one discrete-time affine mode over fractions of a sample.
#[derive(Debug, Clone)]
pub struct ModeFlow {
    n: usize,
    p: usize,
    /// `L` (row-major, `(n + p + 1)` square).
    log: Vec<f64>,
}

impl ModeFlow {
    /// The flow of `x+ = a x + b u + g` (a n x n, b n x p, g of length n). None when the
    /// shapes disagree or the augmented map has no real principal logarithm (an eigenvalue of
    /// `a` on the closed negative real axis): such a mode is not the sampling of a flow.
    pub fn new(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>, g: &Array1<f64>) -> Option<Self> {
        let l = dense::zoh_log(a, b, g.view()).ok()?;
        Some(Self {
            n: a.nrows(),
            p: b.ncols(),
            log: l.iter().copied().collect(),
        })
    }

    fn m(&self) -> usize {
        self.n + self.p + 1
    }

    /// `Phi(theta) z` for the augmented `z = [x; u; 1]` (length n + p + 1).
    pub fn apply(&self, theta: f64, z: &[f64]) -> Vec<f64> {
        let m = self.m();
        let scaled: Vec<f64> = self.log.iter().map(|v| v * theta).collect();
        let phi = dense::expm_rm(m, &scaled).unwrap_or_else(|_| dense::identity(m));
        let mut out = vec![0.0; m];
        dense::mat_vec(m, m, &phi, z, &mut out);
        out
    }

    /// The vector field `[L z]_x` (per sample) at the augmented `z`.
    pub fn velocity(&self, z: &[f64]) -> Vec<f64> {
        let m = self.m();
        let mut out = vec![0.0; m];
        dense::mat_vec(m, m, &self.log, z, &mut out);
        out.truncate(self.n);
        out
    }
}

/// A crossing estimated from the samples around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Crossing {
    /// Time of the crossing in samples from the first sample of the window (in `[lo, hi]`);
    /// for a window of two samples, the fraction of the interval spent in the first mode.
    pub theta: f64,
    /// The state at the crossing.
    pub state: Vec<f64>,
    /// `sum_j sum_k (scale_k (x_k(t_j) - predicted_k(t_j)))^2` at `theta` and `state`.
    pub misfit: f64,
}

/// The affine map `x -> M x + c` (row-major `n x n` M) of a mode's flow over `frac` of a sample
/// (negative: backward) with the input `u` held, composed after `(m, c)`.
fn step(flow: &ModeFlow, frac: f64, u: &[f64], m: &mut [f64], c: &mut [f64]) {
    let (n, p) = (flow.n, flow.p);
    let mm = flow.m();
    let scaled: Vec<f64> = flow.log.iter().map(|v| v * frac).collect();
    let e = dense::expm_rm(mm, &scaled).unwrap_or_else(|_| dense::identity(mm));
    let mut nm = vec![0.0; n * n];
    let mut nc = vec![0.0; n];
    for i in 0..n {
        let mut ci = e[i * mm + n + p];
        for k in 0..p {
            ci += e[i * mm + n + k] * u[k];
        }
        for k in 0..n {
            ci += e[i * mm + k] * c[k];
            for j in 0..n {
                nm[i * n + j] += e[i * mm + k] * m[k * n + j];
            }
        }
        nc[i] = ci;
    }
    m.copy_from_slice(&nm);
    c.copy_from_slice(&nc);
}

/// For a crossing at time `tau` (in samples from `xs[0]`), the misfit of the best crossing state
/// and that state: every sample `x(t_j)` is an affine image `M_j x_c + c_j` of the crossing state
/// (mode `fa`'s flow backward for `t_j <= tau`, mode `fb`'s forward after it, the input
/// `us[i]` held over interval i), so `x_c` is a linear least-squares fit.
fn fit_at(
    fa: &ModeFlow,
    fb: &ModeFlow,
    xs: &[Vec<f64>],
    us: &[Vec<f64>],
    scale: &[f64],
    tau: f64,
) -> Option<(f64, Vec<f64>, Vec<f64>)> {
    let n = fa.n;
    let last = xs.len() - 1;
    let cell = (tau.floor() as usize).min(last - 1);
    let frac = tau - cell as f64;
    let mut maps: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); xs.len()];
    // Backward in mode a: tau -> cell -> cell - 1 -> ... -> 0.
    let (mut m, mut c) = (dense::identity(n), vec![0.0; n]);
    step(fa, -frac, &us[cell], &mut m, &mut c);
    maps[cell] = (m.clone(), c.clone());
    for j in (0..cell).rev() {
        step(fa, -1.0, &us[j], &mut m, &mut c);
        maps[j] = (m.clone(), c.clone());
    }
    // Forward in mode b: tau -> cell + 1 -> ... -> last.
    let (mut m, mut c) = (dense::identity(n), vec![0.0; n]);
    step(fb, 1.0 - frac, &us[cell], &mut m, &mut c);
    maps[cell + 1] = (m.clone(), c.clone());
    for j in cell + 1..last {
        step(fb, 1.0, &us[j], &mut m, &mut c);
        maps[j + 1] = (m.clone(), c.clone());
    }
    // Normal equations of sum_j |S (x_j - M_j x_c - c_j)|^2.
    let mut ata = vec![0.0; n * n];
    let mut atb = vec![0.0; n];
    for (j, (m, c)) in maps.iter().enumerate() {
        for r in 0..n {
            let w = scale[r] * scale[r];
            let res = xs[j][r] - c[r];
            for a in 0..n {
                atb[a] += w * m[r * n + a] * res;
                for b in 0..n {
                    ata[a * n + b] += w * m[r * n + a] * m[r * n + b];
                }
            }
        }
    }
    dense::solve(n, 1, &ata, &mut atb).ok()?;
    let xc = atb;
    let mut f = 0.0;
    for (j, (m, c)) in maps.iter().enumerate() {
        for r in 0..n {
            let pred = c[r] + (0..n).map(|a| m[r * n + a] * xc[a]).sum::<f64>();
            f += (scale[r] * (xs[j][r] - pred)).powi(2);
        }
    }
    f.is_finite().then_some((f, xc, ata))
}

/// The crossing from mode `fa` to mode `fb` that best explains the samples `xs` (states at
/// consecutive sample instants, at least two), the input `us[i]` held over the interval from
/// `xs[i]` to `xs[i + 1]`: the time `theta` in `[lo, hi]` (in samples from `xs[0]`; `0 <= lo <=
/// hi <= xs.len() - 1`) and crossing state `x_c` minimizing the scaled misfit of every sample,
/// those up to `theta` on mode a's flow through `x_c` and those after it on mode b's (see the
/// module documentation). A grid of 20 cells per sample, refined by golden-section search in
/// the best cell (to `1e-12`). With two samples this is the composition
/// `x(t + 1) = [Phi_b(1 - theta) Phi_a(theta) [x(t); u; 1]]_x` fitted to both ends. None if the
/// least-squares problem is singular at every grid point, or the arguments do not fit together
/// (fewer than two samples, fewer than `xs.len() - 1` inputs, `[lo, hi]` outside the window,
/// lengths unlike the modes' n and p).
pub fn estimate_crossing(
    fa: &ModeFlow,
    fb: &ModeFlow,
    xs: &[Vec<f64>],
    us: &[Vec<f64>],
    scale: &[f64],
    lo: f64,
    hi: f64,
) -> Option<Crossing> {
    let shapes_ok = xs.len() >= 2
        && us.len() + 1 >= xs.len()
        && fa.n == fb.n
        && fa.p == fb.p
        && scale.len() == fa.n
        && xs.iter().all(|x| x.len() == fa.n)
        && us.iter().all(|u| u.len() == fa.p);
    if !(shapes_ok && 0.0 <= lo && lo <= hi && hi <= (xs.len() - 1) as f64) {
        return None;
    }
    let misfit = |tau: f64| fit_at(fa, fb, xs, us, scale, tau).map_or(f64::INFINITY, |r| r.0);
    let cells = (((hi - lo) * 20.0).ceil() as usize).max(1);
    let at = |k: usize| lo + (hi - lo) * k as f64 / cells as f64;
    let vals: Vec<f64> = (0..=cells).map(|k| misfit(at(k))).collect();
    let best = (0..=cells).min_by(|&i, &j| vals[i].total_cmp(&vals[j]))?;
    if !vals[best].is_finite() {
        return None;
    }
    let (mut a, mut b) = (at(best.saturating_sub(1)), at((best + 1).min(cells)));
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (misfit(c), misfit(d));
    while b - a > 1e-12 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = misfit(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = misfit(d);
        }
    }
    let mut theta = 0.5 * (a + b);
    if misfit(theta) > vals[best] {
        theta = at(best);
    }
    let (f, state, _) = fit_at(fa, fb, xs, us, scale, theta)?;
    Some(Crossing {
        theta,
        state,
        misfit: f,
    })
}

/// A crossing point of the partition: interval `obs` of the refit's observations left mode
/// `from`'s region for mode `to`'s at `state` (with the input `u` held over the interval).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CrossingPoint {
    pub from: usize,
    pub to: usize,
    pub state: Vec<f64>,
    pub u: Vec<f64>,
    /// Mode `from`'s and mode `to`'s vector fields at the crossing (per sample).
    pub velocity_from: Vec<f64>,
    pub velocity_to: Vec<f64>,
    /// The window's misfit as a function of the crossing time and state, on a grid of crossing
    /// times (1/50 of a sample apart): per grid point, the least misfit `f`, the crossing state
    /// `x_hat` attaining it, the inverse of the normal matrix `H` (row-major n x n; the misfit
    /// of a crossing state x is `f + (x - x_hat)^T H (x - x_hat)`), and the input held then.
    pub profile: Vec<ProfilePoint>,
    /// The misfit above which the window counts as not explained (its cost in the guard fit is
    /// clipped there).
    pub limit: f64,
}

/// One crossing time of [`CrossingPoint::profile`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ProfilePoint {
    pub misfit: f64,
    pub state: Vec<f64>,
    pub h_inv: Vec<f64>,
    pub u: Vec<f64>,
}

/// What [`crossing_points`] works on.
pub(crate) struct CrossingData<'a> {
    pub trials: &'a [(ArrayView2<'a, f64>, ArrayView2<'a, f64>)],
    pub observations: &'a [(usize, usize)],
    /// The refit's labels (None: outlier).
    pub labels: &'a [Option<usize>],
    pub modes: &'a [SubspaceFit],
    /// A crossing is kept when its misfit is at most this many times the larger of the two
    /// modes' median one-step residuals, times half the number of samples fitted.
    pub misfit_factor: f64,
    /// Samples on each side of the switch fitted with the crossing (at most; fewer where the
    /// labels change or the trial ends).
    pub window: usize,
}

/// `x = C^-1 (y - D u - h)` of every mode (q = n); None for a mode whose C is singular.
fn output_maps(modes: &[SubspaceFit]) -> Vec<Option<Vec<f64>>> {
    modes
        .iter()
        .map(|m| {
            let n = m.a.nrows();
            if m.c.nrows() != n || m.c.ncols() != n {
                return None;
            }
            let c: Vec<f64> = m.c.iter().copied().collect();
            dense::inverse(n, &c).ok()
        })
        .collect()
}

/// The crossing points at the label switches of the refit's assignment (see the module
/// documentation); empty unless every mode has a square, invertible C (q = n).
///
/// At a switch `labels[k] = a != labels[k + 1] = b` inside one trial, with `labels[k - 1] = a`
/// and `labels[k + 2] = b`, the crossing lies in interval k or k + 1 (whichever holds it is
/// labelled by the mode it spends most of the sample in): both are fitted and the one of
/// smaller misfit is kept if that misfit is at most `misfit_factor` times the larger median
/// one-step residual of the two modes.
pub(crate) fn crossing_points(d: &CrossingData<'_>) -> Vec<CrossingPoint> {
    let s = d.modes.len();
    if s < 2 {
        return Vec::new();
    }
    let maps = output_maps(d.modes);
    if maps.iter().any(Option::is_none) {
        return Vec::new();
    }
    let flows: Vec<Option<ModeFlow>> = d
        .modes
        .iter()
        .map(|m| ModeFlow::new(m.a.view(), m.b.view(), &m.g))
        .collect();
    let n = d.modes[0].a.nrows();
    let obs = d.observations;
    // State of observation o's sample in mode i's coordinates.
    let state = |i: usize, tr: usize, t: usize| -> Option<Vec<f64>> {
        let (u, y) = d.trials[tr];
        if t >= y.nrows() {
            return None;
        }
        let m = &d.modes[i];
        let r: Vec<f64> = (0..n)
            .map(|k| y[[t, k]] - m.h[k] - m.d.row(k).dot(&u.row(t)))
            .collect();
        let ci = maps[i].as_ref()?;
        let mut x = vec![0.0; n];
        dense::mat_vec(n, n, ci, &r, &mut x);
        Some(x)
    };
    let consecutive = |o: usize, k: usize| -> bool {
        let (tr, t) = obs[o];
        o + k < obs.len() && obs[o + k] == (tr, t + k)
    };
    // States under the labels, and the one-step residuals of every interval one mode labels at
    // both ends.
    let mut states: Vec<Option<Vec<f64>>> = vec![None; obs.len()];
    for o in 0..obs.len() {
        let Some(i) = d.labels[o] else { continue };
        let (tr, t) = obs[o];
        states[o] = state(i, tr, t);
    }
    let mut raw: Vec<(usize, Vec<f64>)> = Vec::new();
    for o in 0..obs.len() {
        let (Some(i), Some(x)) = (d.labels[o], &states[o]) else {
            continue;
        };
        if !consecutive(o, 1) || d.labels[o + 1] != Some(i) {
            continue;
        }
        let Some(xn) = &states[o + 1] else { continue };
        let (u, _) = d.trials[obs[o].0];
        let m = &d.modes[i];
        let pred = m.a.dot(&Array1::from(x.clone())) + m.b.dot(&u.row(obs[o].1)) + &m.g;
        raw.push((i, (0..n).map(|k| xn[k] - pred[k]).collect()));
    }
    if raw.len() < 2 {
        return Vec::new();
    }
    // Weight of each state coordinate: 1 / its typical one-step residual (the noise level; the
    // misfit is then a likelihood up to the noise's correlations).
    let scale: Vec<f64> = (0..n)
        .map(|k| {
            let mut v: Vec<f64> = raw.iter().map(|r| r.1[k].abs()).collect();
            let med = crate::ss_refit::upper_median(&mut v).unwrap_or(f64::NAN);
            if med > 0.0 && med.is_finite() {
                1.0 / med
            } else {
                1.0
            }
        })
        .collect();
    let mut residuals: Vec<Vec<f64>> = vec![Vec::new(); s];
    for (i, r) in &raw {
        residuals[*i].push((0..n).map(|k| (scale[k] * r[k]).powi(2)).sum());
    }
    let medians: Vec<f64> = residuals
        .iter_mut()
        .map(|v| crate::ss_refit::upper_median(v).unwrap_or(f64::INFINITY))
        .collect();
    let mut out = Vec::new();
    for k in 1..obs.len() {
        if !consecutive(k - 1, 3) {
            continue;
        }
        let (Some(a), Some(b)) = (d.labels[k], d.labels[k + 1]) else {
            continue;
        };
        if a == b || d.labels[k - 1] != Some(a) || d.labels[k + 2] != Some(b) {
            continue;
        }
        let (Some(fa), Some(fb)) = (&flows[a], &flows[b]) else {
            continue;
        };
        // The window: intervals k - back ..= k - 1 labelled a, k + 2 ..= k + 1 + fwd labelled b.
        let back = (1..=d.window.max(1))
            .take_while(|&j| j <= k && obs[k - j] == (obs[k].0, obs[k].1 - j))
            .take_while(|&j| d.labels[k - j] == Some(a))
            .count();
        let fwd = (1..=d.window.max(1))
            .take_while(|&j| consecutive(k, j + 1) && d.labels[k + 1 + j] == Some(b))
            .count();
        let (tr, t0) = obs[k];
        let (u, y) = d.trials[tr];
        let first = t0 - back;
        let end = (t0 + 2 + fwd).min(y.nrows() - 1);
        if end < t0 + 2 {
            continue;
        }
        let xs: Option<Vec<Vec<f64>>> = (first..=end)
            .map(|t| state(if t <= t0 { a } else { b }, tr, t))
            .collect();
        let Some(xs) = xs else { continue };
        let us: Vec<Vec<f64>> = (first..end).map(|t| u.row(t).to_vec()).collect();
        let limit = d.misfit_factor * medians[a].max(medians[b]) * xs.len() as f64 / 2.0;
        if let Some(p) = window_point(fa, fb, (a, b), &xs, &us, &scale, back as f64, limit) {
            out.push(p);
        }
    }
    out
}

/// The crossing point of one window (samples `xs`, inputs `us`) whose crossing lies in
/// `[lo, lo + 2]` (two candidate intervals), with its misfit profile; None when the misfit
/// exceeds `limit` (the window holds something neither flow explains, such as a reset).
#[allow(clippy::too_many_arguments)]
pub(crate) fn window_point(
    fa: &ModeFlow,
    fb: &ModeFlow,
    (from, to): (usize, usize),
    xs: &[Vec<f64>],
    us: &[Vec<f64>],
    scale: &[f64],
    lo: f64,
    limit: f64,
) -> Option<CrossingPoint> {
    let n = fa.n;
    let hi = (lo + 2.0).min((xs.len() - 1) as f64);
    let c = estimate_crossing(fa, fb, xs, us, scale, lo, hi)?;
    if c.misfit.is_nan() || c.misfit > limit {
        return None;
    }
    let cell = (c.theta.floor() as usize).min(us.len() - 1);
    let uu = us[cell].clone();
    let mut z: Vec<f64> = c.state.iter().chain(&uu).copied().collect();
    z.push(1.0);
    const PER_SAMPLE: f64 = 50.0;
    let steps = ((hi - lo) * PER_SAMPLE).round() as usize;
    let profile: Vec<ProfilePoint> = (0..=steps)
        .filter_map(|g| {
            let tau = lo + g as f64 / PER_SAMPLE;
            let (f, state, ata) = fit_at(fa, fb, xs, us, scale, tau)?;
            let h_inv = dense::inverse(n, &ata).ok()?;
            let cell = (tau.floor() as usize).min(us.len() - 1);
            Some(ProfilePoint {
                misfit: f,
                state,
                h_inv,
                u: us[cell].clone(),
            })
        })
        .collect();
    Some(CrossingPoint {
        profile,
        limit,
        from,
        to,
        velocity_from: fa.velocity(&z),
        velocity_to: fb.velocity(&z),
        state: c.state,
        u: uu,
    })
}

/// The hyperplane `w . f + b = 0` (f the partition's features, state or `[x; u]`, one row per
/// point) through the crossing points by total least squares in coordinates scaled by `scale`
/// (1 / the features' spread), trimmed: three times, the points farther than 3 robust standard
/// deviations (1.4826 x the median absolute distance) from the current hyperplane are left out
/// and the fit repeated. Returns `(w, b)` in the unscaled features (orientation arbitrary), or
/// None with fewer than `2 d + 2` points or no spread.
pub(crate) fn tls_hyperplane(features: &Array2<f64>, scale: &[f64]) -> Option<(Vec<f64>, f64)> {
    let (np, dim) = features.dim();
    if np < 2 * dim + 2 {
        return None;
    }
    let zs = Array2::from_shape_fn((np, dim), |(i, k)| features[[i, k]] * scale[k]);
    let mut keep = vec![true; np];
    let mut plane: Option<(Vec<f64>, f64)> = None;
    for _ in 0..4 {
        let idx: Vec<usize> = (0..np).filter(|&i| keep[i]).collect();
        if idx.len() < 2 * dim + 2 {
            break;
        }
        let mean: Vec<f64> = (0..dim)
            .map(|k| idx.iter().map(|&i| zs[[i, k]]).sum::<f64>() / idx.len() as f64)
            .collect();
        let centred = Array2::from_shape_fn((idx.len(), dim), |(r, k)| zs[[idx[r], k]] - mean[k]);
        let cov = centred.t().dot(&centred);
        let normal = smallest_eigenvector(&cov)?;
        let off = -(0..dim).map(|k| normal[k] * mean[k]).sum::<f64>();
        let dist: Vec<f64> = (0..np)
            .map(|i| ((0..dim).map(|k| normal[k] * zs[[i, k]]).sum::<f64>() + off).abs())
            .collect();
        let mut kd: Vec<f64> = idx.iter().map(|&i| dist[i]).collect();
        kd.sort_by(f64::total_cmp);
        let sigma = 1.4826 * kd[kd.len() / 2];
        plane = Some((normal, off));
        for i in 0..np {
            keep[i] = dist[i] <= 3.0 * sigma;
        }
    }
    let (normal, off) = plane?;
    let w: Vec<f64> = (0..dim).map(|k| normal[k] * scale[k]).collect();
    (w.iter().all(|v| v.is_finite()) && w.iter().any(|v| *v != 0.0) && off.is_finite())
        .then_some((w, off))
}

/// Eigenvector of the smallest eigenvalue of a small symmetric positive semidefinite matrix
/// (cyclic Jacobi rotations; unit length).
fn smallest_eigenvector(cov: &Array2<f64>) -> Option<Vec<f64>> {
    let d = cov.nrows();
    let tr: f64 = (0..d).map(|k| cov[[k, k]]).sum();
    if !(tr.is_finite() && tr > 0.0) {
        return None;
    }
    // Jacobi eigenvalue iteration (d is 2 to ~10).
    let mut a: Vec<f64> = cov.iter().copied().collect();
    let mut v = dense::identity(d);
    for _ in 0..100 {
        let mut off = 0.0;
        for p in 0..d {
            for q in p + 1..d {
                off += a[p * d + q].powi(2);
            }
        }
        if off <= 1e-30 * tr * tr {
            break;
        }
        for p in 0..d {
            for q in p + 1..d {
                let apq = a[p * d + q];
                if apq.abs() <= f64::MIN_POSITIVE {
                    continue;
                }
                let theta = (a[q * d + q] - a[p * d + p]) / (2.0 * apq);
                let sign = if theta >= 0.0 { 1.0 } else { -1.0 };
                let t = sign / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let sn = t * c;
                for k in 0..d {
                    let akp = a[k * d + p];
                    let akq = a[k * d + q];
                    a[k * d + p] = c * akp - sn * akq;
                    a[k * d + q] = sn * akp + c * akq;
                }
                for k in 0..d {
                    let apk = a[p * d + k];
                    let aqk = a[q * d + k];
                    a[p * d + k] = c * apk - sn * aqk;
                    a[q * d + k] = sn * apk + c * aqk;
                }
                for k in 0..d {
                    let vkp = v[k * d + p];
                    let vkq = v[k * d + q];
                    v[k * d + p] = c * vkp - sn * vkq;
                    v[k * d + q] = sn * vkp + c * vkq;
                }
            }
        }
    }
    let j = (0..d).min_by(|&i, &k| a[i * d + i].total_cmp(&a[k * d + k]))?;
    let e: Vec<f64> = (0..d).map(|k| v[k * d + j]).collect();
    let nrm = dense::norm2(&e);
    (nrm > 0.0).then(|| e.iter().map(|x| x / nrm).collect())
}

/// The feature vector of a crossing point shifted by `delta` along `velocity` (`[x]` or
/// `[x; u]`).
fn feature(p: &CrossingPoint, velocity: &[f64], delta: f64, with_u: bool) -> Vec<f64> {
    let mut f: Vec<f64> = p
        .state
        .iter()
        .zip(velocity)
        .map(|(x, v)| x + delta * v)
        .collect();
    if with_u {
        f.extend_from_slice(&p.u);
    }
    f
}

/// The SVM samples of [`CrossingPartition::Pairs`]: per point, `x_c - offset v_from` labelled
/// `from` and `x_c + offset v_to` labelled `to`, each of weight `weight`. Returns the feature
/// rows (concatenated), labels and weights.
pub(crate) fn pair_samples(
    points: &[CrossingPoint],
    with_u: bool,
    offset: f64,
    weight: f64,
) -> (Vec<f64>, Vec<usize>, Vec<f64>) {
    let mut feats = Vec::new();
    let mut labels = Vec::new();
    for p in points {
        feats.extend(feature(p, &p.velocity_from, -offset, with_u));
        labels.push(p.from);
        feats.extend(feature(p, &p.velocity_to, offset, with_u));
        labels.push(p.to);
    }
    let weights = vec![weight; labels.len()];
    (feats, labels, weights)
}

/// The 2-region partition of [`CrossingPartition::Hyperplane`]: [`tls_hyperplane`] through
/// the crossing points (features scaled by `scale`), oriented so that the flow at the crossings
/// leaves region `from` for region `to`. None unless there are two regions and enough points.
pub(crate) fn hyperplane_partition(
    points: &[CrossingPoint],
    with_u: bool,
    scale: &[f64],
) -> Option<pwa_core::Partition> {
    if points.iter().any(|p| p.from > 1 || p.to > 1) || points.is_empty() {
        return None;
    }
    let rows: Vec<Vec<f64>> = points
        .iter()
        .map(|p| feature(p, &p.velocity_from, 0.0, with_u))
        .collect();
    let dim = rows[0].len();
    let f = Array2::from_shape_fn((rows.len(), dim), |(i, k)| rows[i][k]);
    let start = tls_hyperplane(&f, scale)?;
    let (mut w, mut b) = fit_guard(points, start, scale);
    // Region 0 is `w . f + b > 0`: a crossing from 0 to 1 moves against w.
    let n = points[0].state.len();
    let score: f64 = points
        .iter()
        .map(|p| {
            let dir: f64 = (0..n)
                .map(|k| w[k] * (p.velocity_from[k] + p.velocity_to[k]))
                .sum();
            if p.from == 0 { -dir } else { dir }
        })
        .sum();
    if score < 0.0 {
        w.iter_mut().for_each(|v| *v = -*v);
        b = -b;
    }
    let weights = Array2::from_shape_fn((2, dim), |(i, k)| if i == 0 { w[k] } else { -w[k] } / 2.0);
    let biases = Array1::from(vec![b / 2.0, -b / 2.0]);
    pwa_core::Partition::new(weights, biases).ok()
}

/// The cost of the guard `w . [x; u] + b = 0` for one window: the least misfit over the grid of
/// crossing times with the crossing state on the guard (closed form per grid point:
/// `f + (w_x . x_hat + w_u . u + b)^2 / (w_x^T H^-1 w_x)`), clipped at the window's limit.
fn guard_cost(p: &CrossingPoint, w: &[f64], b: f64) -> f64 {
    let n = p.state.len();
    let mut best = p.limit;
    for g in &p.profile {
        let mut r = b;
        for k in 0..n {
            r += w[k] * g.state[k];
        }
        for (k, uk) in g.u.iter().enumerate() {
            if n + k < w.len() {
                r += w[n + k] * uk;
            }
        }
        let mut q = 0.0;
        for i in 0..n {
            for j in 0..n {
                q += w[i] * g.h_inv[i * n + j] * w[j];
            }
        }
        if q > 0.0 {
            best = best.min(g.misfit + r * r / q);
        }
    }
    best
}

/// The guard between two modes that best explains every window of `points` (maximum
/// likelihood under Gaussian noise: the sum of [`guard_cost`]), by Nelder-Mead over `(w, b)`
/// from `start` (the cost does not depend on the scale of `(w, b)`; it is renormalized as it
/// goes). Features are `[x]` or `[x; u]` (`start.0.len()`).
pub(crate) fn fit_guard(
    points: &[CrossingPoint],
    start: (Vec<f64>, f64),
    scale: &[f64],
) -> (Vec<f64>, f64) {
    use rayon::prelude::*;
    let d = start.0.len();
    // The search runs on v = w / scale (features scaled to unit spread).
    let total = |v: &[f64]| -> f64 {
        let w: Vec<f64> = (0..d).map(|k| v[k] * scale[k]).collect();
        if w.iter().all(|x| *x == 0.0) {
            return f64::INFINITY;
        }
        // Collected in order and summed sequentially: the same sum on every run (a parallel
        // sum's order depends on rayon's splitting).
        let costs: Vec<f64> = points.par_iter().map(|p| guard_cost(p, &w, v[d])).collect();
        costs.iter().sum()
    };
    let norm = |v: &mut Vec<f64>| {
        let s = dense::norm2(&v[..d]);
        if s > 0.0 {
            v.iter_mut().for_each(|x| *x /= s);
        }
    };
    let mut x0: Vec<f64> = (0..d)
        .map(|k| start.0[k] / scale[k])
        .chain([start.1])
        .collect();
    norm(&mut x0);
    // Simplex: x0 and one step along each coordinate.
    let mut simplex: Vec<(Vec<f64>, f64)> = vec![(x0.clone(), total(&x0))];
    for k in 0..=d {
        let mut v = x0.clone();
        v[k] += if k < d {
            0.05
        } else {
            0.05 * (1.0 + x0[d].abs())
        };
        let f = total(&v);
        simplex.push((v, f));
    }
    for _ in 0..300 * (d + 1) {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[d + 1].1);
        if (worst - best).abs() <= 1e-10 * best.abs().max(1e-300) {
            break;
        }
        let m = d + 1;
        let centroid: Vec<f64> = (0..m)
            .map(|k| simplex[..m].iter().map(|s| s.0[k]).sum::<f64>() / m as f64)
            .collect();
        let along = |t: f64| -> Vec<f64> {
            (0..m)
                .map(|k| centroid[k] + t * (simplex[m].0[k] - centroid[k]))
                .collect()
        };
        let xr = along(-1.0);
        let fr = total(&xr);
        if fr < simplex[0].1 {
            let xe = along(-2.0);
            let fe = total(&xe);
            simplex[m] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[m - 1].1 {
            simplex[m] = (xr, fr);
        } else {
            let xc = along(0.5);
            let fc = total(&xc);
            if fc < simplex[m].1 {
                simplex[m] = (xc, fc);
            } else {
                let b0 = simplex[0].0.clone();
                for s in simplex.iter_mut().skip(1) {
                    s.0 = (0..m).map(|k| 0.5 * (b0[k] + s.0[k])).collect();
                    s.1 = total(&s.0);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let v = &simplex[0].0;
    ((0..d).map(|k| v[k] * scale[k]).collect(), v[d])
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// Discrete maps (A, B, g) of `x' = A_c x + B_c u + c` over one sample.
    fn zoh(ac: [[f64; 2]; 2], bc: [f64; 2], c: [f64; 2]) -> ModeFlow {
        let generator = array![
            [ac[0][0], ac[0][1], bc[0], c[0]],
            [ac[1][0], ac[1][1], bc[1], c[1]],
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0]
        ];
        let e = dense::expm(generator.view()).unwrap();
        let a = Array2::from_shape_fn((2, 2), |(i, j)| e[[i, j]]);
        let b = Array2::from_shape_fn((2, 1), |(i, _)| e[[i, 2]]);
        let g = Array1::from_shape_fn(2, |i| e[[i, 3]]);
        ModeFlow::new(a.view(), b.view(), &g).unwrap()
    }

    /// The guard fit from exact windows of two flows crossing the tilted guard
    /// `h - 0.3 v = 1`: every window crosses it at a known state; the fit recovers the guard
    /// from a start 10 % off in slope and offset.
    #[test]
    fn fit_guard_recovers_a_known_guard() {
        // Mode a: free fall; mode b: spring-damper about h = 1.
        let fa = zoh([[0.0, 0.1], [0.0, 0.0]], [0.0, 0.1], [0.0, -0.1]);
        let fb = zoh([[0.0, 0.1], [-0.4, -0.1]], [0.0, 0.1], [0.0, 0.3]);
        let mut points = Vec::new();
        for k in 0..12 {
            let v = -1.0 - 0.25 * k as f64;
            let xc = [1.0 + 0.3 * v, v];
            let u = vec![0.1 * k as f64 - 0.5];
            let theta = 0.1 + 0.07 * k as f64;
            // Samples 0, 1 (mode a), crossing at 1 + theta, samples 2, 3 (mode b).
            let mut z: Vec<f64> = xc.iter().chain(&u).copied().collect();
            z.push(1.0);
            let back1 = fa.apply(-theta, &z);
            let back0 = fa.apply(-1.0, &back1);
            let f2 = fb.apply(1.0 - theta, &z);
            let f3 = fb.apply(1.0, &f2);
            let xs: Vec<Vec<f64>> = [back0, back1, f2, f3]
                .iter()
                .map(|v| v[..2].to_vec())
                .collect();
            let us = vec![u.clone(); 3];
            let p = window_point(&fa, &fb, (0, 1), &xs, &us, &[1.0, 1.0], 1.0, 1.0).unwrap();
            assert!((p.state[0] - xc[0]).abs() < 1e-6 && (p.state[1] - xc[1]).abs() < 1e-6);
            points.push(p);
        }
        let (w, b) = fit_guard(&points, (vec![1.0, -0.27], -1.1), &[1.0, 1.0]);
        // Normalize to w_h = 1: the guard is h - 0.3 v - 1 = 0.
        let (s, o) = (w[1] / w[0], b / w[0]);
        assert!((s + 0.3).abs() < 1e-3, "slope {s}");
        assert!((o + 1.0).abs() < 1e-3, "offset {o}");
    }
}
