//! Ready problems: extremize a final cost at a given time, and track a reference trajectory.
//! Both are generic over the hybrid system and the integrator (any [`HybridSystem`] with
//! [`hybrid_sim::Rk45`], a [`hybrid_sim::PwaHybrid`] with [`hybrid_sim::ExactFlow`], ...) and
//! implement [`Objective`] and argmin's `CostFunction` + `Gradient` (in the input parameters).

use std::sync::{Mutex, MutexGuard};

use hybrid_sim::{Execution, HybridSystem, InputSignal, Integrator, Start};

use crate::bounds::BoxBounds;
use crate::costate::{Adjoint, AdjointSettings, Gradient, PointCost};
use crate::error::AdjointError;
use crate::optim::{Objective, OptimResult, OptimSettings, minimize};

/// A final cost `phi(mode, x(t_f))`, returning its value and writing `dphi/dx` into the slice
/// (of the final mode's state length).
pub type FinalCost = Box<dyn Fn(usize, &[f64], &mut [f64]) -> f64 + Send + Sync>;

/// Where a problem starts and ends, and its input.
#[derive(Debug, Clone)]
pub struct Window<I> {
    /// Initial mode, time and state.
    pub start: Start,
    /// Final time.
    pub t_end: f64,
    /// The input parameterization; its current parameters are the default start.
    pub input: I,
}

/// What every cost-and-gradient evaluation reuses: the integrator and its execution buffer,
/// the adjoint's buffers, and the input at the evaluated parameters.
struct Scratch<G, I> {
    integrator: G,
    adjoint: Adjoint,
    exec: Execution,
    input: I,
    grad: Gradient,
    points: Vec<PointCost>,
    dphi: Vec<f64>,
    u: Vec<f64>,
}

impl<G, I: InputSignal + Clone> Scratch<G, I> {
    fn new(integrator: G, input: &I) -> Mutex<Self> {
        Mutex::new(Self {
            integrator,
            adjoint: Adjoint::default(),
            exec: Execution::new(),
            input: input.clone(),
            grad: Gradient::default(),
            points: Vec::new(),
            dphi: Vec::new(),
            u: vec![0.0; input.dim()],
        })
    }

    /// Checks theta's length, locks the scratch and sets its input's parameters to theta.
    fn lock_with<'a>(
        scratch: &'a Mutex<Self>,
        theta: &[f64],
        n_params: usize,
    ) -> Result<MutexGuard<'a, Self>, AdjointError> {
        if theta.len() != n_params {
            return Err(AdjointError::InvalidInput {
                what: "theta",
                detail: format!("length {} but {n_params} parameters", theta.len()),
            });
        }
        let mut s = scratch.lock().unwrap_or_else(|e| e.into_inner());
        s.input.set_params(theta);
        Ok(s)
    }

    /// Simulates the window with the current input into `exec`.
    fn simulate<S>(&mut self, sys: &S, w: &Window<I>) -> Result<(), AdjointError>
    where
        S: HybridSystem,
        G: Integrator<S>,
    {
        self.integrator
            .simulate_into(sys, &self.input, &w.start, w.t_end, &mut self.exec)?;
        Ok(())
    }

    /// The adjoint gradient of the last simulation for `dphi` and `points` into `grad`.
    fn adjoint_gradient<S: HybridSystem>(&mut self, sys: &S) -> Result<(), AdjointError> {
        self.adjoint.gradient(
            sys,
            &self.exec,
            &self.input,
            &self.dphi,
            &self.points,
            &mut self.grad,
        )
    }
}

/// Result of a control problem: the optimizer's result plus the executions and costs before
/// and after.
#[derive(Debug, Clone)]
pub struct ControlResult {
    /// Optimizer result (optimum, cost history, gradient norms, iterations, evaluations).
    pub optim: OptimResult,
    /// Execution for the start parameters.
    pub before: Execution,
    /// Execution for the optimal parameters.
    pub after: Execution,
    /// Cost for the start parameters.
    pub cost_before: f64,
    /// Cost for the optimal parameters.
    pub cost_after: f64,
}

fn check_window<S: HybridSystem, I: InputSignal>(
    sys: &S,
    w: &Window<I>,
) -> Result<(), AdjointError> {
    let (t0, tf) = (w.start.t, w.t_end);
    if !(t0.is_finite() && tf.is_finite() && tf > t0) {
        return Err(AdjointError::InvalidInput {
            what: "window",
            detail: format!("need finite t0 < t_end, got [{t0}, {tf}]"),
        });
    }
    if w.start.mode >= sys.n_modes() || w.start.x.len() != sys.state_dim(w.start.mode) {
        return Err(AdjointError::InvalidInput {
            what: "window",
            detail: format!(
                "initial mode {} / state of length {} do not match the system",
                w.start.mode,
                w.start.x.len()
            ),
        });
    }
    if w.input.dim() != sys.input_dim() {
        return Err(AdjointError::InvalidInput {
            what: "window.input",
            detail: format!(
                "input dimension {} but the system has {}",
                w.input.dim(),
                sys.input_dim()
            ),
        });
    }
    Ok(())
}

/// Minimize `phi(x(t_f))` over the input parameters (Section 3.2-3.3). To maximize a
/// quantity, minimize its negative (see [`ExtremizeFinal::maximize_component`]).
pub struct ExtremizeFinal<S, G, I> {
    sys: S,
    window: Window<I>,
    phi: FinalCost,
    scratch: Mutex<Scratch<G, I>>,
}

impl<S, G, I> ExtremizeFinal<S, G, I>
where
    S: HybridSystem,
    G: Integrator<S> + Send,
    I: InputSignal + Clone,
{
    /// Problem with a final cost `phi`, simulated by `integrator`.
    pub fn new(
        sys: S,
        integrator: G,
        window: Window<I>,
        phi: FinalCost,
    ) -> Result<Self, AdjointError> {
        check_window(&sys, &window)?;
        let scratch = Scratch::new(integrator, &window.input);
        Ok(Self {
            sys,
            window,
            phi,
            scratch,
        })
    }

    /// Maximize component `index` of the final state (e.g. height), whatever the final mode.
    pub fn maximize_component(
        sys: S,
        integrator: G,
        window: Window<I>,
        index: usize,
    ) -> Result<Self, AdjointError> {
        if (0..sys.n_modes()).any(|m| index >= sys.state_dim(m)) {
            return Err(AdjointError::InvalidInput {
                what: "index",
                detail: format!("state component {index} does not exist in every mode"),
            });
        }
        let phi: FinalCost = Box::new(move |_m, x, g| {
            g.fill(0.0);
            g[index] = -1.0;
            -x[index]
        });
        Self::new(sys, integrator, window, phi)
    }

    fn evaluate(&self, s: &mut Scratch<G, I>) -> Result<f64, AdjointError> {
        s.simulate(&self.sys, &self.window)?;
        let (mode, x) = s.exec.final_state().expect("a simulated execution");
        s.dphi.clear();
        s.dphi.resize(x.len(), 0.0);
        let j = (self.phi)(mode, x, &mut s.dphi);
        s.points.clear();
        s.adjoint_gradient(&self.sys)?;
        Ok(j)
    }
}

/// Track a sampled reference: `J = sum_k w_k (|y(t_k) - r_k|^2 + rho |u(t_k)|^2)` with
/// trapezoid weights `w_k` over the sample times (a quadrature of the integral of the squared
/// output error plus the input penalty; the gradient is exact for this sum), and output
/// `y = C_m x + d_m` in mode m (identity by default).
pub struct Track<S, G, I> {
    sys: S,
    window: Window<I>,
    times: Vec<f64>,
    weights: Vec<f64>,
    reference: Vec<Vec<f64>>,
    outputs: Vec<(usize, Vec<f64>, Vec<f64>)>,
    rho: f64,
    scratch: Mutex<Scratch<G, I>>,
}

impl<S, G, I> Track<S, G, I>
where
    S: HybridSystem,
    G: Integrator<S> + Send,
    I: InputSignal + Clone,
{
    /// `times` sorted within `[t0, t_end]` (at least 2), `reference[k]` the output at
    /// `times[k]`, `rho >= 0` the input penalty. The output is the full state (all modes must
    /// share the dimension) unless set by [`Track::with_outputs`]. The integrator must keep
    /// dense output (the states at the sample times come from it).
    pub fn new(
        sys: S,
        integrator: G,
        window: Window<I>,
        times: Vec<f64>,
        reference: Vec<Vec<f64>>,
        rho: f64,
    ) -> Result<Self, AdjointError> {
        check_window(&sys, &window)?;
        if times.len() < 2 || times.len() != reference.len() {
            return Err(AdjointError::InvalidInput {
                what: "reference",
                detail: format!(
                    "{} times and {} reference samples (need equal counts >= 2)",
                    times.len(),
                    reference.len()
                ),
            });
        }
        for (k, &t) in times.iter().enumerate() {
            if !(t >= window.start.t && t <= window.t_end) || (k > 0 && t <= times[k - 1]) {
                return Err(AdjointError::InvalidInput {
                    what: "reference times",
                    detail: format!("time {k} = {t} not increasing within [t0, t_end]"),
                });
            }
        }
        if rho.is_nan() || rho < 0.0 {
            return Err(AdjointError::InvalidInput {
                what: "rho",
                detail: format!("input penalty must be >= 0, got {rho}"),
            });
        }
        let n0 = sys.state_dim(0);
        let mut outputs = Vec::new();
        for m in 0..sys.n_modes() {
            let n = sys.state_dim(m);
            if n != n0 {
                return Err(AdjointError::InvalidInput {
                    what: "outputs",
                    detail: "modes differ in dimension: give outputs with Track::with_outputs"
                        .into(),
                });
            }
            let mut c = vec![0.0; n * n];
            for i in 0..n {
                c[i * n + i] = 1.0;
            }
            outputs.push((n, c, vec![0.0; n]));
        }
        for (k, r) in reference.iter().enumerate() {
            if r.len() != n0 || r.iter().any(|v| !v.is_finite()) {
                return Err(AdjointError::InvalidInput {
                    what: "reference",
                    detail: format!("sample {k}: length {} (need {n0}) or non-finite", r.len()),
                });
            }
        }
        let kk = times.len();
        let weights = (0..kk)
            .map(|k| {
                let left = if k > 0 { times[k] - times[k - 1] } else { 0.0 };
                let right = if k + 1 < kk {
                    times[k + 1] - times[k]
                } else {
                    0.0
                };
                0.5 * (left + right)
            })
            .collect();
        let scratch = Scratch::new(integrator, &window.input);
        Ok(Self {
            sys,
            window,
            times,
            weights,
            reference,
            outputs,
            rho,
            scratch,
        })
    }

    /// Per-mode outputs `y = C_m x + d_m` (`C_m` q x n_m row-major, `d_m` length q).
    pub fn with_outputs(
        mut self,
        outputs: Vec<(Vec<f64>, Vec<f64>)>,
    ) -> Result<Self, AdjointError> {
        let sys = &self.sys;
        if outputs.len() != sys.n_modes() {
            return Err(AdjointError::InvalidInput {
                what: "outputs",
                detail: format!("{} outputs for {} modes", outputs.len(), sys.n_modes()),
            });
        }
        let mut out = Vec::new();
        for (m, (c, d)) in outputs.into_iter().enumerate() {
            let n = sys.state_dim(m);
            let q = d.len();
            if c.len() != q * n || self.reference.iter().any(|r| r.len() != q) {
                return Err(AdjointError::InvalidInput {
                    what: "outputs",
                    detail: format!("mode {m}: C must be q x {n} with q = reference length"),
                });
            }
            out.push((n, c, d));
        }
        self.outputs = out;
        Ok(self)
    }

    fn evaluate(&self, s: &mut Scratch<G, I>) -> Result<f64, AdjointError> {
        s.simulate(&self.sys, &self.window)?;
        let p = s.u.len();
        s.points.resize_with(self.times.len(), PointCost::default);
        let mut j = 0.0;
        for (k, &t) in self.times.iter().enumerate() {
            let (m, x) = s
                .exec
                .state_at(t)
                .ok_or_else(|| AdjointError::InvalidInput {
                    what: "execution",
                    detail: format!("no state at sample time {t}: keep dense output"),
                })?;
            let (n, c, d) = &self.outputs[m];
            let q = d.len();
            let pc = &mut s.points[k];
            pc.t = t;
            pc.dl_dx.clear();
            pc.dl_dx.resize(*n, 0.0);
            for i in 0..q {
                let e =
                    d[i] + (0..*n).map(|l| c[i * n + l] * x[l]).sum::<f64>() - self.reference[k][i];
                j += self.weights[k] * e * e;
                for l in 0..*n {
                    pc.dl_dx[l] += 2.0 * self.weights[k] * e * c[i * n + l];
                }
            }
            pc.dl_du.clear();
            if self.rho > 0.0 {
                s.input.eval(t, &mut s.u);
                pc.dl_du.resize(p, 0.0);
                for r in 0..p {
                    j += self.weights[k] * self.rho * s.u[r] * s.u[r];
                    pc.dl_du[r] = 2.0 * self.weights[k] * self.rho * s.u[r];
                }
            }
        }
        let nf = s.exec.final_state().expect("a simulated execution").1.len();
        s.dphi.clear();
        s.dphi.resize(nf, 0.0);
        s.adjoint_gradient(&self.sys)?;
        Ok(j)
    }
}

/// The methods shared by the problems: `execution`, `gradient`, `solve`, argmin's
/// `CostFunction` + `Gradient` through [`Objective`].
macro_rules! problem_impls {
    ($t:ident) => {
        impl<S, G, I> $t<S, G, I>
        where
            S: HybridSystem,
            G: Integrator<S> + Send,
            I: InputSignal + Clone,
        {
            /// The system.
            pub fn system(&self) -> &S {
                &self.sys
            }

            /// Use these settings for the Runge-Kutta costate of non-affine modes.
            pub fn with_adjoint_settings(
                self,
                settings: AdjointSettings,
            ) -> Result<Self, AdjointError> {
                let adjoint = Adjoint::new(settings)?;
                self.scratch
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .adjoint = adjoint;
                Ok(self)
            }

            /// The execution for input parameters `theta`.
            pub fn execution(&self, theta: &[f64]) -> Result<Execution, AdjointError> {
                let mut s = Scratch::lock_with(&self.scratch, theta, self.n_params())?;
                s.simulate(&self.sys, &self.window)?;
                Ok(s.exec.clone())
            }

            /// The cost at `theta` and its whole gradient: in the input parameters, the
            /// initial state and the system parameters (if the system has any).
            pub fn full_gradient(&self, theta: &[f64]) -> Result<(f64, Gradient), AdjointError> {
                let mut s = Scratch::lock_with(&self.scratch, theta, self.n_params())?;
                let j = self.evaluate(&mut s)?;
                Ok((j, s.grad.clone()))
            }

            /// Optimizes the input from `theta0` (default: the window input's parameters).
            pub fn solve(
                &self,
                theta0: Option<&[f64]>,
                bounds: Option<&BoxBounds>,
                settings: &OptimSettings,
            ) -> Result<ControlResult, AdjointError> {
                let start = theta0
                    .map(|t| t.to_vec())
                    .unwrap_or_else(|| self.window.input.params().to_vec());
                let before = self.execution(&start)?;
                let cost_before = self.cost(&start)?;
                let optim = minimize(self, &start, bounds, settings)?;
                let after = self.execution(&optim.theta)?;
                let cost_after = optim.cost;
                Ok(ControlResult {
                    optim,
                    before,
                    after,
                    cost_before,
                    cost_after,
                })
            }
        }

        impl<S, G, I> Objective for $t<S, G, I>
        where
            S: HybridSystem,
            G: Integrator<S> + Send,
            I: InputSignal + Clone,
        {
            fn n_params(&self) -> usize {
                self.window.input.n_params()
            }
            fn cost_gradient(&self, theta: &[f64], grad: &mut [f64]) -> Result<f64, AdjointError> {
                let mut s = Scratch::lock_with(&self.scratch, theta, self.n_params())?;
                let j = self.evaluate(&mut s)?;
                grad.copy_from_slice(&s.grad.d_input);
                Ok(j)
            }
        }

        impl<S, G, I> argmin::core::CostFunction for $t<S, G, I>
        where
            S: HybridSystem,
            G: Integrator<S> + Send,
            I: InputSignal + Clone,
        {
            type Param = Vec<f64>;
            type Output = f64;
            fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
                Ok(Objective::cost(self, p)?)
            }
        }

        impl<S, G, I> argmin::core::Gradient for $t<S, G, I>
        where
            S: HybridSystem,
            G: Integrator<S> + Send,
            I: InputSignal + Clone,
        {
            type Param = Vec<f64>;
            type Gradient = Vec<f64>;
            fn gradient(&self, p: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
                let mut g = vec![0.0; p.len()];
                self.cost_gradient(p, &mut g)?;
                Ok(g)
            }
        }
    };
}
problem_impls!(ExtremizeFinal);
problem_impls!(Track);
