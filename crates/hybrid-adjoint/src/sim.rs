//! A small exact simulator for piecewise-affine hybrid systems with polynomial inputs
//! (piecewise constant, linear, cubic), used as this crate's default forward model.
//!
//! On each input piece the input is a polynomial of degree d in `tau = t - s0`, so
//! `(x, tau^d/d!, ..., tau, 1)` obeys a linear ODE and is advanced exactly by one matrix
//! exponential. Guards are watched on sub-steps with `||M|| h <= 1/2`; a sign change of
//! `g = n . x - b` from negative to non-negative is located by safeguarded secant
//! (Illinois) iterations on the exact flow to `|dt| <= 4 eps t`.

use crate::dense::{dot, expm_into, expm_scratch_len, mat_vec, norm1};
use crate::error::AdjointError;
use crate::signal::InputSignal;
use crate::system::{AffineModes, PwaSpec, Trajectory, Transition};
use hybrid_sim::{Integrator, Start};

/// A forward model: simulates an execution for an input signal.
pub trait ForwardModel: Send + Sync {
    /// The system type the costate sees.
    type System: AffineModes;
    /// The system.
    fn system(&self) -> &Self::System;
    /// Simulates from `(t0, x0, mode0)` to `tf` under `input`, recording the states at
    /// `sample_times` (sorted, within `[t0, tf]`), into `out`.
    fn simulate(
        &self,
        t0: f64,
        x0: &[f64],
        mode0: usize,
        tf: f64,
        input: &dyn InputSignal,
        sample_times: &[f64],
        out: &mut Trajectory,
    ) -> Result<(), AdjointError>;
}

/// Settings of [`ExactPwa`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExactPwaSettings {
    /// Maximum number of transitions before the run is declared Zeno-like (default 1000).
    pub max_transitions: usize,
    /// Largest `||M||_1 h` of a guard-watching sub-step (default 0.5).
    pub substep_norm: f64,
    /// Largest sub-step length in time units regardless of the norm (default +inf).
    pub max_substep: f64,
}

impl Default for ExactPwaSettings {
    fn default() -> Self {
        Self {
            max_transitions: 1000,
            substep_norm: 0.5,
            max_substep: f64::INFINITY,
        }
    }
}

/// Exact piecewise-affine forward model (see the module documentation).
#[derive(Debug, Clone)]
pub struct ExactPwa {
    spec: PwaSpec,
    settings: ExactPwaSettings,
}

impl ExactPwa {
    /// Validates the system and settings.
    pub fn new(spec: PwaSpec, settings: ExactPwaSettings) -> Result<Self, AdjointError> {
        spec.validate()?;
        if settings.substep_norm.is_nan()
            || settings.substep_norm <= 0.0
            || settings.max_substep.is_nan()
            || settings.max_substep <= 0.0
        {
            return Err(AdjointError::InvalidInput {
                what: "ExactPwaSettings",
                detail: "substep_norm and max_substep must be positive".into(),
            });
        }
        Ok(Self { spec, settings })
    }
    /// The system.
    pub fn spec(&self) -> &PwaSpec {
        &self.spec
    }
}

struct Piece<'a> {
    n: usize,
    k: usize,
    m: Vec<f64>,
    scratch: Vec<f64>,
    e: Vec<f64>,
    spec: &'a PwaSpec,
}

impl Piece<'_> {
    /// Flow z0 for time h into out.
    fn flow(&mut self, z0: &[f64], h: f64, out: &mut [f64]) {
        let k = self.k;
        expm_into(
            &self.m[..k * k],
            k,
            h,
            &mut self.e[..k * k],
            &mut self.scratch,
        );
        mat_vec(&self.e[..k * k], z0, out, k, k);
    }
    fn g(&self, guard: usize, z: &[f64]) -> f64 {
        let gd = &self.spec.guards[guard];
        dot(&gd.normal, &z[..self.n]) - gd.offset
    }
}

impl ForwardModel for ExactPwa {
    type System = PwaSpec;
    fn system(&self) -> &PwaSpec {
        &self.spec
    }

    fn simulate(
        &self,
        t0: f64,
        x0: &[f64],
        mode0: usize,
        tf: f64,
        input: &dyn InputSignal,
        sample_times: &[f64],
        out: &mut Trajectory,
    ) -> Result<(), AdjointError> {
        let spec = &self.spec;
        if mode0 >= spec.modes.len() || x0.len() != spec.dims[mode0] {
            return Err(AdjointError::InvalidInput {
                what: "initial state",
                detail: format!("mode {mode0} with state of length {}", x0.len()),
            });
        }
        if tf.is_nan() || t0.is_nan() || tf < t0 || x0.iter().any(|v| !v.is_finite()) {
            return Err(AdjointError::InvalidInput {
                what: "initial state",
                detail: format!("need finite x0 and t0 <= tf, got [{t0}, {tf}]"),
            });
        }
        if input.dim() != spec.input_dim {
            return Err(AdjointError::InvalidInput {
                what: "input",
                detail: format!(
                    "dimension {} but the system has {}",
                    input.dim(),
                    spec.input_dim
                ),
            });
        }
        let deg = input
            .polynomial_degree()
            .ok_or_else(|| AdjointError::InvalidInput {
                what: "input",
                detail: "ExactPwa needs a piecewise-polynomial input".into(),
            })?;
        if deg > 3 {
            return Err(AdjointError::InvalidInput {
                what: "input",
                detail: format!("polynomial degree {deg} > 3"),
            });
        }
        for (i, &ts) in sample_times.iter().enumerate() {
            if !(ts >= t0 && ts <= tf) || (i > 0 && ts < sample_times[i - 1]) {
                return Err(AdjointError::InvalidInput {
                    what: "sample times",
                    detail: format!("sample {i} at {ts} out of order or outside [t0, tf]"),
                });
            }
        }
        let p = spec.input_dim;
        let nmax = spec.dims.iter().copied().max().unwrap_or(0);
        let kmax = nmax + deg + 1;
        let mut pc = Piece {
            n: 0,
            k: 0,
            m: vec![0.0; kmax * kmax],
            scratch: vec![0.0; expm_scratch_len(kmax)],
            e: vec![0.0; kmax * kmax],
            spec,
        };
        out.t0 = t0;
        out.tf = tf;
        out.mode0 = mode0;
        out.x0.clear();
        out.x0.extend_from_slice(x0);
        out.transitions.clear();
        out.samples.clear();
        out.grazes = 0;
        let knots = input.breakpoints();
        let mut mode = mode0;
        let mut x = x0.to_vec();
        let mut t = t0;
        let mut isample = 0;
        while isample < sample_times.len() && sample_times[isample] <= t {
            out.samples.push((sample_times[isample], mode, x.clone()));
            isample += 1;
        }
        let mut u = vec![0.0; p];
        let mut coef = vec![0.0; p * (deg + 1)];
        while t < tf {
            // end of this piece: next knot, sample or tf
            let kn = knots.partition_point(|&k| k <= t);
            let mut s1 = tf;
            if kn < knots.len() {
                s1 = s1.min(knots[kn]);
            }
            if isample < sample_times.len() {
                s1 = s1.min(sample_times[isample]);
            }
            let n = spec.dims[mode];
            // polynomial coefficients of u on [t, s1]: interpolate at deg+1 points
            poly_coeffs(input, t, s1, deg, &mut u, &mut coef);
            let k = n + deg + 1;
            pc.n = n;
            pc.k = k;
            let md = &spec.modes[mode];
            let m = &mut pc.m[..k * k];
            m.iter_mut().for_each(|v| *v = 0.0);
            // z = (x, y_deg, ..., y_0), y_j = tau^j / j!, column of y_j is n + deg - j
            for i in 0..n {
                m[i * k..i * k + n].copy_from_slice(&md.a[i * n..(i + 1) * n]);
                m[i * k + n + deg] += md.c[i];
                for j in 0..=deg {
                    let fact: f64 = (1..=j).map(|v| v as f64).product();
                    let bu: f64 = (0..p)
                        .map(|r| md.b[i * p + r] * coef[r * (deg + 1) + j])
                        .sum();
                    m[i * k + n + deg - j] += bu * fact;
                }
            }
            for j in 1..=deg {
                // y_j' = y_{j-1}
                m[(n + deg - j) * k + (n + deg - j + 1)] = 1.0;
            }
            let mut z = vec![0.0; k];
            z[..n].copy_from_slice(&x);
            z[n + deg] = 1.0;
            let h = s1 - t;
            let na = norm1(&pc.m[..k * k], k);
            let nsub = (((na * h) / self.settings.substep_norm)
                .ceil()
                .max((h / self.settings.max_substep).ceil()) as usize)
                .max(1);
            let guards: Vec<usize> = (0..spec.guards.len())
                .filter(|&g| spec.guards[g].from == mode)
                .collect();
            let mut tau = 0.0;
            let mut event: Option<(usize, f64)> = None;
            for sidx in 0..nsub {
                let tau_b = if sidx + 1 == nsub {
                    h
                } else {
                    (sidx + 1) as f64 * h / nsub as f64
                };
                let mut zb = vec![0.0; k];
                pc.flow(&z, tau_b - tau, &mut zb);
                // earliest guard crossing in (tau, tau_b]
                let mut best: Option<(usize, f64)> = None;
                for &g in &guards {
                    let ga = pc.g(g, &z);
                    let gb = pc.g(g, &zb);
                    if ga < 0.0 && gb >= 0.0 {
                        let r = locate(&mut pc, g, &z, ga, gb, tau_b - tau);
                        if best.is_none_or(|(_, rb)| r < rb) {
                            best = Some((g, r));
                        }
                    }
                }
                if let Some((g, r)) = best {
                    let mut ze = vec![0.0; k];
                    pc.flow(&z, r, &mut ze);
                    z = ze;
                    tau += r;
                    event = Some((g, tau));
                    break;
                }
                z = zb;
                tau = tau_b;
            }
            match event {
                Some((g, tau_e)) => {
                    let te = t + tau_e;
                    let gd = &spec.guards[g];
                    let nt = spec.dims[gd.to];
                    let xm = z[..n].to_vec();
                    let mut xp = vec![0.0; nt];
                    mat_vec(&gd.reset, &xm, &mut xp, nt, n);
                    for i in 0..nt {
                        xp[i] += gd.shift[i];
                    }
                    let mut f_minus = vec![0.0; n];
                    let mut f_plus = vec![0.0; nt];
                    input.eval(te, &mut u);
                    spec.vector_field(mode, &xm, &u, &mut f_minus);
                    spec.vector_field(gd.to, &xp, &u, &mut f_plus);
                    out.transitions.push(Transition {
                        t: te,
                        guard: g,
                        mode_minus: mode,
                        mode_plus: gd.to,
                        x_minus: xm,
                        x_plus: xp.clone(),
                        f_minus,
                        f_plus,
                        guard_gradient: gd.normal.clone(),
                        reset_jacobian: gd.reset.clone(),
                    });
                    if out.transitions.len() > self.settings.max_transitions {
                        return Err(AdjointError::Simulation(format!(
                            "more than {} transitions before t = {te} (Zeno-like)",
                            self.settings.max_transitions
                        )));
                    }
                    mode = gd.to;
                    x = xp;
                    t = te;
                }
                None => {
                    x.copy_from_slice(&z[..n]);
                    t = s1;
                }
            }
            while isample < sample_times.len() && sample_times[isample] <= t {
                out.samples.push((sample_times[isample], mode, x.clone()));
                isample += 1;
            }
            if x.iter().any(|v| !v.is_finite()) {
                return Err(AdjointError::Simulation(format!(
                    "non-finite state at t = {t}"
                )));
            }
        }
        out.mode_final = mode;
        out.x_final = x;
        Ok(())
    }
}

/// Coefficients `coef[r * (deg+1) + j]` of `u_r(t0 + tau) = sum_j coef_j tau^j` on [t0, t1],
/// by interpolation at Chebyshev-like interior points (exact for polynomial pieces).
fn poly_coeffs(
    input: &dyn InputSignal,
    t0: f64,
    t1: f64,
    deg: usize,
    u: &mut [f64],
    coef: &mut [f64],
) {
    let p = u.len();
    let h = t1 - t0;
    if deg == 0 || h <= 0.0 {
        input.eval(if h > 0.0 { t0 + 0.5 * h } else { t0 }, u);
        coef.iter_mut().for_each(|v| *v = 0.0);
        for r in 0..p {
            coef[r * (deg + 1)] = u[r];
        }
        return;
    }
    let d1 = deg + 1;
    // nodes in (0, h)
    let taus: Vec<f64> = (0..d1)
        .map(|i| {
            h * (0.5 - 0.5 * ((2 * i + 1) as f64 * std::f64::consts::PI / (2 * d1) as f64).cos())
        })
        .collect();
    let mut vals = vec![0.0; p * d1];
    for (i, &ti) in taus.iter().enumerate() {
        input.eval(t0 + ti, u);
        for r in 0..p {
            vals[r * d1 + i] = u[r];
        }
    }
    // Solve the Vandermonde system in scaled variable s = tau / h (well conditioned for d <= 3).
    let mut vm = vec![0.0; d1 * d1];
    for i in 0..d1 {
        for j in 0..d1 {
            vm[i * d1 + j] = (taus[i] / h).powi(j as i32);
        }
    }
    for r in 0..p {
        let mut a = vm.clone();
        let mut bvec: Vec<f64> = vals[r * d1..(r + 1) * d1].to_vec();
        // Gaussian elimination with partial pivoting
        for c in 0..d1 {
            let piv = (c..d1)
                .max_by(|&i, &j| a[i * d1 + c].abs().total_cmp(&a[j * d1 + c].abs()))
                .unwrap_or(c);
            if piv != c {
                for j in 0..d1 {
                    a.swap(c * d1 + j, piv * d1 + j);
                }
                bvec.swap(c, piv);
            }
            for i in c + 1..d1 {
                let f = a[i * d1 + c] / a[c * d1 + c];
                for j in c..d1 {
                    a[i * d1 + j] -= f * a[c * d1 + j];
                }
                bvec[i] -= f * bvec[c];
            }
        }
        for c in (0..d1).rev() {
            let s: f64 = (c + 1..d1).map(|j| a[c * d1 + j] * bvec[j]).sum();
            bvec[c] = (bvec[c] - s) / a[c * d1 + c];
        }
        for j in 0..d1 {
            coef[r * d1 + j] = bvec[j] / h.powi(j as i32);
        }
    }
}

/// Root of g along the flow in (0, hmax], given g(0) = ga <= 0 < = gb = g(hmax).
fn locate(pc: &mut Piece<'_>, guard: usize, z: &[f64], ga: f64, gb: f64, hmax: f64) -> f64 {
    let (mut a, mut b) = (0.0, hmax);
    let (mut fa, mut fb) = (ga, gb);
    let mut zt = vec![0.0; pc.k];
    let mut side = 0i32;
    for _ in 0..200 {
        if fb == 0.0 {
            return b;
        }
        let mut c = (a * fb - b * fa) / (fb - fa);
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        pc.flow(z, c, &mut zt);
        let fc = pc.g(guard, &zt);
        if fc >= 0.0 {
            b = c;
            fb = fc;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        } else {
            a = c;
            fa = fc;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        }
        if b - a <= 4.0 * f64::EPSILON * (b.abs() + 1e-300) || fc == 0.0 {
            break;
        }
    }
    b
}

impl AffineModes for hybrid_sim::PwaHybrid {
    fn n_modes(&self) -> usize {
        self.modes().len()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.modes()[mode].n()
    }
    fn input_dim(&self) -> usize {
        self.p()
    }
    fn a(&self, mode: usize) -> &[f64] {
        self.modes()[mode].a()
    }
    fn b(&self, mode: usize) -> &[f64] {
        self.modes()[mode].b()
    }
    fn c(&self, mode: usize) -> &[f64] {
        self.modes()[mode].c()
    }
}

/// Copies what the costate needs from a hybrid-sim execution into `out`, with the states at
/// `sample_times` from the execution's dense output (right-continuous at events).
pub fn trajectory_from_execution(
    exec: &hybrid_sim::Execution,
    sample_times: &[f64],
    out: &mut Trajectory,
) -> Result<(), AdjointError> {
    let (Some(first), Some(last)) = (exec.segments.first(), exec.segments.last()) else {
        return Err(AdjointError::Simulation("empty execution".into()));
    };
    out.t0 = first.t_start;
    out.tf = last.t_end;
    out.mode0 = first.mode;
    out.x0.clear();
    out.x0.extend_from_slice(&first.x_start);
    out.mode_final = last.mode;
    out.x_final.clear();
    out.x_final.extend_from_slice(&last.x_end);
    // Reuse the buffers of earlier transitions (no allocation once sized).
    out.transitions.truncate(exec.events.len());
    while out.transitions.len() < exec.events.len() {
        out.transitions.push(Transition {
            t: 0.0,
            guard: 0,
            mode_minus: 0,
            mode_plus: 0,
            x_minus: Vec::new(),
            x_plus: Vec::new(),
            f_minus: Vec::new(),
            f_plus: Vec::new(),
            guard_gradient: Vec::new(),
            reset_jacobian: Vec::new(),
        });
    }
    let copy = |dst: &mut Vec<f64>, src: &[f64]| {
        dst.clear();
        dst.extend_from_slice(src);
    };
    for (tr, e) in out.transitions.iter_mut().zip(&exec.events) {
        tr.t = e.t;
        tr.guard = e.guard;
        tr.mode_minus = e.mode_before;
        tr.mode_plus = e.mode_after;
        copy(&mut tr.x_minus, &e.x_minus);
        copy(&mut tr.x_plus, &e.x_plus);
        copy(&mut tr.f_minus, &e.f_minus);
        copy(&mut tr.f_plus, &e.f_plus);
        copy(&mut tr.guard_gradient, &e.guard_gradient);
        copy(&mut tr.reset_jacobian, &e.reset_jacobian);
    }
    out.grazes = exec.grazes.len();
    out.samples.clear();
    for &t in sample_times {
        let (m, x) = exec.state_at(t).ok_or_else(|| {
            AdjointError::Simulation(format!(
                "no state at sample time {t} (outside the execution or no dense output)"
            ))
        })?;
        out.samples.push((t, m, x));
    }
    Ok(())
}

/// hybrid-sim's exact affine flow as a [`ForwardModel`] (the default for PWA systems).
pub struct SimExact {
    sys: hybrid_sim::PwaHybrid,
    flow: std::sync::Mutex<(hybrid_sim::ExactFlow, hybrid_sim::Execution)>,
}

impl std::fmt::Debug for SimExact {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimExact")
            .field("sys", &self.sys)
            .finish_non_exhaustive()
    }
}

impl SimExact {
    /// Exact flow of `sys` with hybrid-sim `settings`.
    pub fn new(
        sys: hybrid_sim::PwaHybrid,
        settings: hybrid_sim::SimSettings,
    ) -> Result<Self, AdjointError> {
        let flow = hybrid_sim::ExactFlow::new(settings)
            .map_err(|e| AdjointError::Simulation(e.to_string()))?;
        Ok(Self {
            sys,
            flow: std::sync::Mutex::new((flow, hybrid_sim::Execution::default())),
        })
    }
    /// Runs hybrid-sim and returns its full execution (segments with dense output, events).
    pub fn execution(
        &self,
        t0: f64,
        x0: &[f64],
        mode0: usize,
        tf: f64,
        input: &dyn InputSignal,
    ) -> Result<hybrid_sim::Execution, AdjointError> {
        let mut g = self.flow.lock().unwrap_or_else(|e| e.into_inner());
        g.0.simulate(&self.sys, input, &Start::new(mode0, t0, x0), tf)
            .map_err(|e| AdjointError::Simulation(e.to_string()))
    }
}

impl ForwardModel for SimExact {
    type System = hybrid_sim::PwaHybrid;
    fn system(&self) -> &hybrid_sim::PwaHybrid {
        &self.sys
    }
    fn simulate(
        &self,
        t0: f64,
        x0: &[f64],
        mode0: usize,
        tf: f64,
        input: &dyn InputSignal,
        sample_times: &[f64],
        out: &mut Trajectory,
    ) -> Result<(), AdjointError> {
        let mut g = self.flow.lock().unwrap_or_else(|e| e.into_inner());
        let (flow, exec) = &mut *g;
        flow.simulate_into(&self.sys, input, &Start::new(mode0, t0, x0), tf, exec)
            .map_err(|e| AdjointError::Simulation(e.to_string()))?;
        trajectory_from_execution(exec, sample_times, out)
    }
}
