//! Section 4.2: the identified model as a continuous-time hybrid system, prediction from
//! maximum compression, and maximum-height inputs applied to the true model.
//!
//! **Input parameterization.** Inputs are held over the 5 ms sample periods (as the data's
//! nominal inputs). The optimized input is the nominal input plus a bounded perturbation on
//! each of the 20 pieces of the 100 ms horizon, `u_k = u_nom,k + d_k` with
//! `|d_k| <= ControlConfig::perturbation_limit_n` and `|u_k| <= HopperParams::force_limit_n`.
//! Without the perturbation bound the optimum is the largest constant upward force (the force
//! acts in flight too); see `docs/hopper.md` for why this matches the paper's setting.
//!
//! **Optimizer.** L-BFGS-B (`hybrid-adjoint`'s [`ExtremizeFinal`] with [`Solver::LbfgsB`], as
//! the paper's scipy L-BFGS-B) on the height output at 100 ms, with the costate gradient
//! through the identified model's transitions, started at the nominal input (d = 0). The
//! better of start and result is kept (and a result worse than the start is counted), so
//! the improvement on the identified model is >= 0 in every segment.

use hybrid_adjoint::{
    BoundMap, BoxBounds, ExtremizeFinal, FinalCost, OptimSettings, Solver, Window,
};
use hybrid_sim::{ExactFlow, Integrator, PiecewiseConstant, PwaHybrid, SimSettings, Start};
use ndarray::{Array1, Array2, ArrayView1};
use pwa_core::PwaStateSpaceModel;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::convert::{ConvertOptions, discrete_to_hybrid};
use crate::data::HopperData;
use crate::error::{HopperError, Result, bad};
use crate::model::{GROUND, true_system};

/// Settings of Section 4.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Prediction horizon in samples (default 40 = 200 ms at 200 Hz, the paper's).
    pub prediction_samples: usize,
    /// Control horizon in samples: the height is maximized this long after maximum
    /// compression (default 20 = 100 ms, the paper's).
    pub control_samples: usize,
    /// Bound on the perturbation of the nominal force on each piece, N (default 0.2 m g with
    /// the default mass: 1.962 N; chosen, see docs/hopper.md).
    pub perturbation_limit_n: f64,
    /// Iterations of the projected gradient ascent (default 60).
    pub max_iterations: usize,
    /// Stop when the projected gradient's infinity norm (mm per N) falls below this (default 1e-6).
    pub gradient_tolerance: f64,
    /// Use at most this many segments, the first ones in data order (default None = all).
    pub max_segments: Option<usize>,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            prediction_samples: 40,
            control_samples: 20,
            perturbation_limit_n: 0.2 * 9.81,
            max_iterations: 60,
            gradient_tolerance: 1e-6,
            max_segments: None,
        }
    }
}

impl ControlConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.prediction_samples == 0 {
            return Err(bad(
                "ControlConfig::prediction_samples",
                0.0,
                "must be >= 1",
            ));
        }
        if self.control_samples == 0 {
            return Err(bad("ControlConfig::control_samples", 0.0, "must be >= 1"));
        }
        if !(self.perturbation_limit_n.is_finite() && self.perturbation_limit_n >= 0.0) {
            return Err(bad(
                "ControlConfig::perturbation_limit_n",
                self.perturbation_limit_n,
                "must be finite and >= 0",
            ));
        }
        if !(self.gradient_tolerance.is_finite() && self.gradient_tolerance >= 0.0) {
            return Err(bad(
                "ControlConfig::gradient_tolerance",
                self.gradient_tolerance,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// A segment of the data that starts at maximum compression: trial and sample index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegmentStart {
    /// Trial.
    pub trial: usize,
    /// Sample of maximum compression.
    pub sample: usize,
}

/// Samples of maximum compression: true mode ground at k - 1, k, k + 1 and the noise-free
/// height has a local minimum at k (`h_k <= h_{k-1}`, `h_k < h_{k+1}`), with `horizon`
/// samples of the trial left after k.
pub fn max_compression_segments(data: &HopperData, horizon: usize) -> Vec<SegmentStart> {
    let mut out = Vec::new();
    for (trial, t) in data.truth.iter().enumerate() {
        let len = t.states.len();
        for k in 1..len.saturating_sub(1) {
            let ground = (k - 1..=k + 1).all(|j| t.modes[j] == GROUND);
            let h = |j: usize| t.states[j][0];
            if ground && h(k) <= h(k - 1) && h(k) < h(k + 1) && k + horizon < len {
                out.push(SegmentStart { trial, sample: k });
            }
        }
    }
    out
}

/// The identified model as a continuous-time system, with what is needed to map states and outputs.
#[derive(Debug, Clone)]
pub struct IdentifiedPlant {
    /// The discrete-time model.
    pub model: PwaStateSpaceModel,
    /// Its continuous-time form ([`discrete_to_hybrid`]).
    pub hybrid: PwaHybrid,
    left_inverses: Vec<Array2<f64>>,
}

impl IdentifiedPlant {
    /// Converts `model` (sampled every `dt` s; full-column-rank C) for simulation and control.
    pub fn new(model: &PwaStateSpaceModel, dt: f64) -> Result<Self> {
        let hybrid = discrete_to_hybrid(model, dt, &ConvertOptions::default()).map_err(|e| {
            HopperError::Sim {
                context: "converting the identified model to continuous time".into(),
                source: e,
            }
        })?;
        let left_inverses = model
            .submodels
            .iter()
            .enumerate()
            .map(|(i, s)| {
                pwa_core::dense::left_inverse(s.c.view()).map_err(|_| {
                    HopperError::InvalidModel(format!(
                        "submodel {i}: C must have full column rank to map outputs to states"
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            model: model.clone(),
            hybrid,
            left_inverses,
        })
    }

    /// The mode and state of the identified model that reproduce the output `y` (mm, mm/s):
    /// `x_i = C_i^+ (y - h_i)` in the mode i its partition gives to `x_i`.
    pub fn state_from_output(&self, y: &[f64]) -> (usize, Vec<f64>) {
        let y = ArrayView1::from(y);
        let p = self.model.n_inputs();
        let u0 = Array1::<f64>::zeros(p);
        let est = |i: usize| -> Array1<f64> {
            self.left_inverses[i].dot(&(&y - &self.model.submodels[i].h))
        };
        let x0 = est(0);
        let m = self.model.mode(x0.view(), u0.view());
        let x = if m == 0 { x0 } else { est(m) };
        (m, x.to_vec())
    }

    /// Output `C_i x + h_i` (the feedthrough D u is left out).
    pub fn output(&self, mode: usize, x: &[f64]) -> Vec<f64> {
        let s = &self.model.submodels[mode];
        (s.c.dot(&ArrayView1::from(x)) + &s.h).to_vec()
    }
}

/// Per-segment results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentResult {
    /// Where the segment starts.
    pub start: SegmentStart,
    /// Prediction error (identified - true) of the height, mm, at samples 0..=prediction_samples.
    pub height_error_mm: Vec<f64>,
    /// Prediction error of the velocity, mm/s.
    pub velocity_error_mm_s: Vec<f64>,
    /// Height at the control horizon under the nominal input: (identified, true), mm.
    pub nominal_height_mm: [f64; 2],
    /// Height at the control horizon under the optimized input: (identified, true), mm.
    pub optimal_height_mm: [f64; 2],
    /// Optimizer iterations.
    pub iterations: usize,
    /// Why the optimizer stopped.
    pub status: String,
    /// The optimizer ended above the start's cost (then the nominal input is kept).
    pub optimizer_worse: bool,
    /// Optimized perturbation on each piece, N.
    pub perturbation_n: Vec<f64>,
}

impl SegmentResult {
    /// Improvement (optimal - nominal) on the identified model, mm.
    pub fn improvement_identified_mm(&self) -> f64 {
        self.optimal_height_mm[0] - self.nominal_height_mm[0]
    }
    /// Improvement on the true model, mm.
    pub fn improvement_true_mm(&self) -> f64 {
        self.optimal_height_mm[1] - self.nominal_height_mm[1]
    }
}

/// Everything Section 4.2 produces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlOutcome {
    /// Segments found at maximum compression.
    pub n_segments: usize,
    /// Segments used (after `max_segments`).
    pub n_used: usize,
    /// Segments whose simulation or optimization failed, with the reason.
    pub failures: Vec<(SegmentStart, String)>,
    /// Results of the segments that succeeded.
    pub segments: Vec<SegmentResult>,
}

fn sim_ctx(ctx: String) -> impl FnOnce(hybrid_sim::SimError) -> HopperError {
    move |e| HopperError::Sim {
        context: ctx,
        source: e,
    }
}
fn adj_ctx(ctx: String) -> impl FnOnce(hybrid_adjoint::AdjointError) -> HopperError {
    move |e| HopperError::Adjoint {
        context: ctx,
        source: Box::new(e),
    }
}

/// Height of the true model at each sample time under held inputs `u` (one per piece).
fn true_heights(
    sim: &mut ExactFlow,
    sys: &PwaHybrid,
    x0: &[f64],
    u: &[f64],
    dt: f64,
    n_samples: usize,
    ctx: &str,
) -> Result<Vec<[f64; 2]>> {
    let input = PiecewiseConstant::uniform(1, 0.0, dt, u.to_vec()).map_err(sim_ctx(ctx.into()))?;
    let exec = sim
        .simulate(
            sys,
            &input,
            &Start::new(GROUND, 0.0, x0),
            n_samples as f64 * dt,
        )
        .map_err(sim_ctx(ctx.into()))?;
    let mut out = Vec::with_capacity(n_samples + 1);
    for j in 0..=n_samples {
        let t = j as f64 * dt;
        let (_, x) = exec
            .state_at(t)
            .ok_or_else(|| HopperError::NoData(format!("{ctx}: no state at t = {t}")))?;
        out.push([x[0], x[1]]);
    }
    Ok(out)
}

fn held(u: &[f64], dt: f64, ctx: &str) -> Result<PiecewiseConstant> {
    PiecewiseConstant::uniform(1, 0.0, dt, u.to_vec()).map_err(sim_ctx(ctx.into()))
}

/// Outputs of the identified model at the sample times `j dt`, j = 0..=n, under held inputs.
fn identified_outputs(
    plant: &IdentifiedPlant,
    sim: &mut ExactFlow,
    m0: usize,
    x0: &[f64],
    u: &[f64],
    dt: f64,
    ctx: &str,
) -> Result<Vec<[f64; 2]>> {
    let n = u.len();
    let input = held(u, dt, ctx)?;
    let exec = sim
        .simulate(
            &plant.hybrid,
            &input,
            &Start::new(m0, 0.0, x0),
            n as f64 * dt,
        )
        .map_err(sim_ctx(ctx.into()))?;
    (0..=n)
        .map(|j| {
            let t = j as f64 * dt;
            let (m, x) = exec
                .state_at(t)
                .ok_or_else(|| HopperError::NoData(format!("{ctx}: no state at t = {t}")))?;
            let y = plant.output(m, &x);
            Ok([y[0], y[1]])
        })
        .collect()
}

/// Runs Section 4.2: for every segment at maximum compression, prediction over
/// `prediction_samples` under the nominal input, then the maximum-height input of the
/// identified model applied to both models. Parallel over segments, deterministic.
pub fn run_control(
    data: &HopperData,
    model: &PwaStateSpaceModel,
    cfg: &ControlConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<ControlOutcome> {
    cfg.validate()?;
    let dt = data.config.dt();
    let params = &data.params;
    let plant = IdentifiedPlant::new(model, dt)?;
    let truth_sys = true_system(params)?;
    let horizon = cfg.prediction_samples.max(cfg.control_samples);
    let all = max_compression_segments(data, horizon);
    let n_segments = all.len();
    let used: Vec<SegmentStart> = match cfg.max_segments {
        Some(m) => all.into_iter().take(m).collect(),
        None => all,
    };
    let n_used = used.len();
    let umax = params.force_limit_n;
    let dmax = cfg.perturbation_limit_n;
    let results: Vec<std::result::Result<SegmentResult, (SegmentStart, String)>> = used
        .par_iter()
        .map(|&st| {
            let r = (|| -> Result<SegmentResult> {
                let ctx = format!("segment (trial {}, sample {})", st.trial, st.sample);
                let tt = &data.truth[st.trial];
                let x0 = tt.states[st.sample];
                let mut tsim =
                    ExactFlow::new(SimSettings::default()).map_err(sim_ctx(ctx.clone()))?;
                let mut isim =
                    ExactFlow::new(SimSettings::default()).map_err(sim_ctx(ctx.clone()))?;
                let (m0, z0) = plant.state_from_output(&x0);
                // Prediction under the nominal input.
                let np = cfg.prediction_samples;
                let u_pred = tt.input.zoh_values(st.sample, dt, np);
                let yt = true_heights(&mut tsim, &truth_sys, &x0, &u_pred, dt, np, &ctx)?;
                let yi = identified_outputs(&plant, &mut isim, m0, &z0, &u_pred, dt, &ctx)?;
                let height_error_mm = yi.iter().zip(&yt).map(|(a, b)| a[0] - b[0]).collect();
                let velocity_error_mm_s = yi.iter().zip(&yt).map(|(a, b)| a[1] - b[1]).collect();
                // Control.
                let nc = cfg.control_samples;
                let u_nom = tt.input.zoh_values(st.sample, dt, nc);
                let lo: Vec<f64> = u_nom
                    .iter()
                    .map(|u| (u - dmax).max(-umax).min(*u))
                    .collect();
                let hi: Vec<f64> = u_nom.iter().map(|u| (u + dmax).min(umax).max(*u)).collect();
                let out_map = plant.clone();
                let phi: FinalCost = Box::new(move |m, x, g| {
                    let sub = &out_map.model.submodels[m];
                    let mut v = sub.h[0];
                    for j in 0..x.len() {
                        g[j] = -sub.c[[0, j]];
                        v += sub.c[[0, j]] * x[j];
                    }
                    -v
                });
                let window = Window {
                    start: Start::new(m0, 0.0, &z0),
                    t_end: nc as f64 * dt,
                    input: held(&u_nom, dt, &ctx)?,
                };
                let problem = ExtremizeFinal::new(plant.hybrid.clone(), isim, window, phi)
                    .map_err(adj_ctx(ctx.clone()))?;
                let bounds = BoxBounds::new(lo.clone(), hi.clone(), BoundMap::default())
                    .map_err(adj_ctx(ctx.clone()))?;
                let settings = OptimSettings {
                    solver: Solver::LbfgsB,
                    grad_tol: cfg.gradient_tolerance,
                    max_iters: cfg.max_iterations as u64,
                    ..OptimSettings::default()
                };
                let res = problem
                    .solve(Some(&u_nom), Some(&bounds), &settings)
                    .map_err(adj_ctx(ctx.clone()))?;
                let nom_i = -res.cost_before;
                // The optimizer starts at the nominal input; keep the better of start and result.
                let optimizer_worse = res.cost_after > res.cost_before;
                let (u_opt, opt_i) = if optimizer_worse {
                    (u_nom.clone(), nom_i)
                } else {
                    (res.optim.theta.clone(), -res.cost_after)
                };
                let iterations = res.optim.iterations as usize;
                let status = format!("{:?}", res.optim.status);
                let nom_t = true_heights(&mut tsim, &truth_sys, &x0, &u_nom, dt, nc, &ctx)?[nc][0];
                let opt_t = true_heights(&mut tsim, &truth_sys, &x0, &u_opt, dt, nc, &ctx)?[nc][0];
                Ok(SegmentResult {
                    start: st,
                    height_error_mm,
                    velocity_error_mm_s,
                    nominal_height_mm: [nom_i, nom_t],
                    optimal_height_mm: [opt_i, opt_t],
                    iterations,
                    status,
                    optimizer_worse,
                    perturbation_n: u_opt.iter().zip(&u_nom).map(|(a, b)| a - b).collect(),
                })
            })();
            progress();
            r.map_err(|e| (st, e.to_string()))
        })
        .collect();
    let mut segments = Vec::new();
    let mut failures = Vec::new();
    for r in results {
        match r {
            Ok(s) => segments.push(s),
            Err(f) => failures.push(f),
        }
    }
    Ok(ControlOutcome {
        n_segments,
        n_used,
        failures,
        segments,
    })
}
