//! Optimizer plumbing: a differentiable [`Objective`], argmin's L-BFGS (More-Thuente line
//! search) with a change of variables for box bounds, and basin's L-BFGS-B behind the same
//! objective. Both stop when a gradient norm falls below a threshold, as the paper does.

use std::sync::{Arc, Mutex};

use crate::bounds::BoxBounds;
use crate::error::AdjointError;

/// A cost J(theta) with its gradient (e.g. through the costate).
pub trait Objective: Send + Sync {
    /// Number of parameters.
    fn n_params(&self) -> usize;
    /// J(theta), writing dJ/dtheta into `grad` (length `n_params`).
    fn cost_gradient(&self, theta: &[f64], grad: &mut [f64]) -> Result<f64, AdjointError>;
    /// J(theta) alone (default: through `cost_gradient`).
    fn cost(&self, theta: &[f64]) -> Result<f64, AdjointError> {
        let mut g = vec![0.0; self.n_params()];
        self.cost_gradient(theta, &mut g)
    }
}

/// Which solver [`minimize`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum Solver {
    /// argmin 0.11 L-BFGS with More-Thuente line search; bounds by the change of variables
    /// of [`BoxBounds::map`]. The default (the user's request).
    #[default]
    Lbfgs,
    /// basin 3.2.0 L-BFGS-B (box constraints handled exactly by the Cauchy point and subspace
    /// minimization; Fortran-parity More-Thuente line search), as scipy's used by the paper.
    LbfgsB,
}

/// Settings of [`minimize`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimSettings {
    /// Solver (default [`Solver::Lbfgs`]).
    pub solver: Solver,
    /// Stop when the gradient norm is at most this (default 1e-6). L-BFGS: Euclidean norm of
    /// the gradient in the optimizer's variables (w with bounds, theta without); L-BFGS-B: the
    /// infinity norm of the projected gradient in box-normalized variables
    /// `s = (theta - lower) / (upper - lower)` (theta itself where a bound is infinite).
    pub grad_tol: f64,
    /// Iteration limit (default 200).
    pub max_iters: u64,
    /// L-BFGS memory (default 10).
    pub memory: usize,
}

impl Default for OptimSettings {
    fn default() -> Self {
        Self {
            solver: Solver::Lbfgs,
            grad_tol: 1e-6,
            max_iters: 200,
            memory: 10,
        }
    }
}

impl OptimSettings {
    /// Checks the settings (positive tolerance, memory >= 1).
    pub fn validate(&self) -> Result<(), AdjointError> {
        if !self.grad_tol.is_finite() || self.grad_tol < 0.0 {
            return Err(AdjointError::InvalidInput {
                what: "OptimSettings.grad_tol",
                detail: format!("must be finite and >= 0, got {}", self.grad_tol),
            });
        }
        if self.memory == 0 {
            return Err(AdjointError::InvalidInput {
                what: "OptimSettings.memory",
                detail: "must be >= 1".into(),
            });
        }
        Ok(())
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum OptimStatus {
    /// The gradient-norm threshold was met.
    Converged,
    /// The iteration limit was reached.
    MaxIterations,
    /// The solver stopped for another reason (line search failure, no progress, ...).
    Stopped(String),
}

/// Result of [`minimize`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct OptimResult {
    /// Optimal parameters theta (inside the bounds).
    pub theta: Vec<f64>,
    /// J at `theta`.
    pub cost: f64,
    /// Cost at the start and after every iteration.
    pub cost_history: Vec<f64>,
    /// Infinity norm of the projected gradient in theta (`theta - P(theta - grad)`), at the
    /// start and after every iteration (the same measure for both solvers).
    pub grad_norms: Vec<f64>,
    /// Iterations done.
    pub iterations: u64,
    /// Cost-and-gradient evaluations (each is one forward simulation + one costate pass).
    pub evaluations: u64,
    /// Why it stopped.
    pub status: OptimStatus,
    /// Which solver.
    pub solver: Solver,
}

fn projected_grad_norm(theta: &[f64], grad: &[f64], bounds: Option<&BoxBounds>) -> f64 {
    (0..theta.len())
        .map(|i| match bounds {
            Some(b) => (theta[i] - (theta[i] - grad[i]).clamp(b.lower[i], b.upper[i])).abs(),
            None => grad[i].abs(),
        })
        .fold(0.0, f64::max)
}

/// Shared evaluation log: theta-space points, costs and gradients of recent evaluations.
#[derive(Default)]
struct Log {
    evals: u64,
    recent: std::collections::VecDeque<(Vec<f64>, f64, Vec<f64>)>,
    history: Vec<(f64, f64)>,
}

impl Log {
    fn find(&self, key: &[f64]) -> Option<(f64, Vec<f64>)> {
        self.recent
            .iter()
            .rev()
            .find(|(k, _, _)| k.as_slice() == key)
            .map(|(_, c, g)| (*c, g.clone()))
    }
}

struct Shared<'a, O: Objective + ?Sized> {
    obj: &'a O,
    bounds: Option<&'a BoxBounds>,
    log: Arc<Mutex<Log>>,
    /// The optimizer's variables.
    vars: Vars,
}

/// How the optimizer's variables v relate to theta.
enum Vars {
    /// v = theta.
    Plain,
    /// theta = mid + half * phi(v) (argmin L-BFGS with bounds).
    Mapped,
    /// theta = lo + width * v with v in [0, 1] where both bounds are finite (L-BFGS-B): the
    /// box-normalized variables make the problem's scaling independent of the input units.
    Scaled { lo: Vec<f64>, width: Vec<f64> },
}

impl<O: Objective + ?Sized> Shared<'_, O> {
    /// (cost, gradient in the optimizer's variables) at the optimizer's point `v`.
    fn eval(&self, v: &[f64]) -> Result<(f64, Vec<f64>), AdjointError> {
        if let Some(hit) = self.log.lock().unwrap_or_else(|e| e.into_inner()).find(v) {
            return Ok(self.to_opt(v, hit));
        }
        let theta = self.theta_of(v);
        let mut g = vec![0.0; theta.len()];
        let c = self.obj.cost_gradient(&theta, &mut g)?;
        if !c.is_finite() {
            return Err(AdjointError::NonFinite {
                what: "cost",
                theta,
            });
        }
        if g.iter().any(|x| !x.is_finite()) {
            return Err(AdjointError::NonFinite {
                what: "gradient",
                theta,
            });
        }
        let mut log = self.log.lock().unwrap_or_else(|e| e.into_inner());
        log.evals += 1;
        log.recent.push_back((v.to_vec(), c, g.clone()));
        if log.recent.len() > 64 {
            log.recent.pop_front();
        }
        drop(log);
        Ok(self.to_opt(v, (c, g)))
    }
    fn theta_of(&self, v: &[f64]) -> Vec<f64> {
        let mut theta = v.to_vec();
        match &self.vars {
            Vars::Plain => {}
            Vars::Mapped => {
                if let Some(b) = self.bounds {
                    b.to_theta(v, &mut theta);
                }
            }
            Vars::Scaled { lo, width } => {
                for i in 0..v.len() {
                    theta[i] = lo[i] + width[i] * v[i];
                }
            }
        }
        theta
    }
    fn to_opt(&self, v: &[f64], (c, g): (f64, Vec<f64>)) -> (f64, Vec<f64>) {
        match (&self.vars, self.bounds) {
            (Vars::Mapped, Some(b)) => {
                let mut gw = vec![0.0; g.len()];
                b.chain(v, &g, &mut gw);
                (c, gw)
            }
            (Vars::Scaled { width, .. }, _) => {
                (c, g.iter().zip(width).map(|(a, w)| a * w).collect())
            }
            _ => (c, g),
        }
    }
    /// Records an iterate given in the optimizer's variables.
    fn record(&self, v: &[f64]) {
        let theta = self.theta_of(v);
        let hit = self.log.lock().unwrap_or_else(|e| e.into_inner()).find(v);
        let (c, g) = match hit {
            Some(h) => h,
            None => {
                let mut g = vec![0.0; theta.len()];
                match self.obj.cost_gradient(&theta, &mut g) {
                    Ok(c) => (c, g),
                    Err(_) => return,
                }
            }
        };
        let gn = projected_grad_norm(&theta, &g, self.bounds);
        self.log
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .history
            .push((c, gn));
    }
}

// ----- argmin adapter -----

struct ArgminProblem<'a, O: Objective + ?Sized>(Arc<Shared<'a, O>>);

impl<O: Objective + ?Sized> argmin::core::CostFunction for ArgminProblem<'_, O> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(self.0.eval(p)?.0)
    }
}

impl<O: Objective + ?Sized> argmin::core::Gradient for ArgminProblem<'_, O> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        Ok(self.0.eval(p)?.1)
    }
}

type ArgminState = argmin::core::IterState<Vec<f64>, Vec<f64>, (), (), (), f64>;

struct ParamsSeen(Arc<Mutex<Vec<Vec<f64>>>>);

impl argmin::core::observers::Observe<ArgminState> for ParamsSeen {
    fn observe_init(
        &mut self,
        _name: &str,
        state: &ArgminState,
        _kv: &argmin::core::KV,
    ) -> Result<(), argmin::core::Error> {
        if let Some(p) = argmin::core::State::get_param(state) {
            self.0
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(p.clone());
        }
        Ok(())
    }
    fn observe_iter(
        &mut self,
        state: &ArgminState,
        _kv: &argmin::core::KV,
    ) -> Result<(), argmin::core::Error> {
        if let Some(p) = argmin::core::State::get_param(state) {
            self.0
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(p.clone());
        }
        Ok(())
    }
}

// ----- basin adapter -----

struct BasinProblem<'a, O: Objective + ?Sized> {
    shared: Arc<Shared<'a, O>>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl<O: Objective + ?Sized> basin::Constraints for BasinProblem<'_, O> {
    type Set = basin::ConstraintSet<basin::BoxBounds<Vec<f64>>>;
    fn constraints(&self) -> <Self::Set as basin::ConstraintDescription>::Borrowed<'_> {
        basin::ConstraintSet::new()
            .with_bounds(basin::BoxBounds::new(Some(&self.lower), Some(&self.upper)))
    }
}

impl<O: Objective + ?Sized> basin::CostFunction for BasinProblem<'_, O> {
    type Param = Vec<f64>;
    type Output = f64;
    type Error = AdjointError;
    fn cost(&self, x: &Vec<f64>) -> Result<f64, AdjointError> {
        Ok(self.shared.eval(x)?.0)
    }
}

impl<O: Objective + ?Sized> basin::Gradient for BasinProblem<'_, O> {
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> Result<Vec<f64>, AdjointError> {
        Ok(self.shared.eval(x)?.1)
    }
    fn cost_and_gradient(&self, x: &Vec<f64>) -> Result<(f64, Vec<f64>), AdjointError> {
        self.shared.eval(x)
    }
}

struct BasinSeen(Arc<Mutex<Vec<Vec<f64>>>>);

impl basin::Observe<basin::FirstOrderState<Vec<f64>, f64>> for BasinSeen {
    fn observe_init(&mut self, state: &basin::FirstOrderState<Vec<f64>, f64>) {
        if let Some((p, _, _)) = state.current() {
            self.0
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(p.clone());
        }
    }
    fn observe_iter(&mut self, state: &basin::FirstOrderState<Vec<f64>, f64>) {
        if let Some((p, _, _)) = state.current() {
            self.0
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(p.clone());
        }
    }
}

/// Minimizes `obj` from `theta0` within optional `bounds` with the solver of `settings`.
///
/// With [`Solver::Lbfgs`] and bounds, the optimizer works in `w` with
/// `theta = mid + half * phi(w)` ([`BoxBounds::map`]); the start is mapped inside the box.
/// With [`Solver::LbfgsB`], the start is projected onto the box. The returned theta always
/// satisfies the bounds.
pub fn minimize<O: Objective + ?Sized>(
    obj: &O,
    theta0: &[f64],
    bounds: Option<&BoxBounds>,
    settings: &OptimSettings,
) -> Result<OptimResult, AdjointError> {
    settings.validate()?;
    let n = obj.n_params();
    if theta0.len() != n {
        return Err(AdjointError::InvalidInput {
            what: "theta0",
            detail: format!(
                "length {} but the objective has {n} parameters",
                theta0.len()
            ),
        });
    }
    if let Some(b) = bounds
        && b.len() != n
    {
        return Err(AdjointError::InvalidInput {
            what: "bounds",
            detail: format!("{} bounds for {n} parameters", b.len()),
        });
    }
    let log = Arc::new(Mutex::new(Log::default()));
    let seen = Arc::new(Mutex::new(Vec::<Vec<f64>>::new()));
    let (lo, width): (Vec<f64>, Vec<f64>) = (0..n)
        .map(|i| match bounds {
            Some(b)
                if b.lower[i].is_finite() && b.upper[i].is_finite() && b.upper[i] > b.lower[i] =>
            {
                (b.lower[i], b.upper[i] - b.lower[i])
            }
            _ => (0.0, 1.0),
        })
        .unzip();
    let vars = match (settings.solver, bounds) {
        (Solver::Lbfgs, Some(_)) => Vars::Mapped,
        (Solver::LbfgsB, Some(_)) => Vars::Scaled {
            lo: lo.clone(),
            width: width.clone(),
        },
        _ => Vars::Plain,
    };
    let shared = Arc::new(Shared {
        obj,
        bounds,
        log: log.clone(),
        vars,
    });
    let (final_v, iterations, status) = match settings.solver {
        Solver::Lbfgs => {
            let mut v0 = theta0.to_vec();
            if let Some(b) = bounds {
                b.to_w(theta0, &mut v0);
            }
            let ls = argmin::solver::linesearch::MoreThuenteLineSearch::new();
            let solver = argmin::solver::quasinewton::LBFGS::new(ls, settings.memory)
                .with_tolerance_grad(settings.grad_tol)
                .map_err(|e| AdjointError::Optimizer {
                    solver: "argmin L-BFGS",
                    source: e.into(),
                })?
                .with_tolerance_cost(0.0)
                .map_err(|e| AdjointError::Optimizer {
                    solver: "argmin L-BFGS",
                    source: e.into(),
                })?;
            let res = argmin::core::Executor::new(ArgminProblem(shared.clone()), solver)
                .configure(|s| s.param(v0).max_iters(settings.max_iters))
                .add_observer(
                    ParamsSeen(seen.clone()),
                    argmin::core::observers::ObserverMode::Always,
                )
                .run()
                .map_err(|e| AdjointError::Optimizer {
                    solver: "argmin L-BFGS",
                    source: e.into(),
                })?;
            let st = &res.state;
            let v = argmin::core::State::get_best_param(st)
                .or(argmin::core::State::get_param(st))
                .cloned()
                .unwrap_or_default();
            let iters = argmin::core::State::get_iter(st);
            let status = match argmin::core::State::get_termination_status(st) {
                argmin::core::TerminationStatus::Terminated(
                    argmin::core::TerminationReason::SolverConverged,
                ) => OptimStatus::Converged,
                argmin::core::TerminationStatus::Terminated(
                    argmin::core::TerminationReason::MaxItersReached,
                ) => OptimStatus::MaxIterations,
                other => OptimStatus::Stopped(format!("{other:?}")),
            };
            (v, iters, status)
        }
        Solver::LbfgsB => {
            let (mut lower, mut upper) = match bounds {
                Some(b) => (b.lower.clone(), b.upper.clone()),
                None => (vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n]),
            };
            let mut v0 = theta0.to_vec();
            if let Some(b) = bounds {
                b.project(&mut v0);
            }
            // to the box-normalized variables (identity where a bound is infinite)
            for i in 0..n {
                v0[i] = (v0[i] - lo[i]) / width[i];
                lower[i] = (lower[i] - lo[i]) / width[i];
                upper[i] = (upper[i] - lo[i]) / width[i];
            }
            let problem = BasinProblem {
                shared: shared.clone(),
                lower,
                upper,
            };
            let solver = basin::Lbfgsb::new()
                .with_m_capacity(settings.memory)
                .with_absolute_projected_gradient_tolerance(settings.grad_tol);
            let res = basin::Executor::new(problem, solver, basin::FirstOrderState::new(v0))
                .max_iter(settings.max_iters)
                .observe_with(BasinSeen(seen.clone()), basin::ObserverMode::Always)
                .run()
                .map_err(|e| AdjointError::Optimizer {
                    solver: "basin L-BFGS-B",
                    source: e.into(),
                })?;
            let status = match &res.report.termination {
                basin::Termination::Converged(_) => OptimStatus::Converged,
                basin::Termination::Limit(_) => OptimStatus::MaxIterations,
                other => OptimStatus::Stopped(format!("{other:?}")),
            };
            (res.param().clone(), res.iter(), status)
        }
    };
    for v in seen.lock().unwrap_or_else(|e| e.into_inner()).iter() {
        shared.record(v);
    }
    let mut theta = shared.theta_of(&final_v);
    if let Some(b) = bounds {
        b.project(&mut theta);
    }
    let cost = obj.cost(&theta)?;
    let log = log.lock().unwrap_or_else(|e| e.into_inner());
    Ok(OptimResult {
        theta,
        cost,
        cost_history: log.history.iter().map(|h| h.0).collect(),
        grad_norms: log.history.iter().map(|h| h.1).collect(),
        iterations,
        evaluations: log.evals,
        status,
        solver: settings.solver,
    })
}
