//! Simulation and control of an identified model: `HybridSystem` (the continuous-time
//! `PwaHybrid` of `hybrid_sim::discrete_to_hybrid`, simulated by `ExactFlow` or `Rk45`) and
//! `ControlProblem` (`hybrid_adjoint`'s ready problems `ExtremizeFinal` and `Track` with
//! piecewise-constant inputs, their adjoint gradient and bounded L-BFGS(-B)).

use hybrid_adjoint::{
    BoundMap, BoxBounds, ExtremizeFinal, FinalCost, Objective, OptimSettings, OptimStatus, Solver,
    Track, Window,
};
use hybrid_sim::{
    ConvertOptions, ExactFlow, Execution, Integrator, PiecewiseConstant, PwaHybrid, Rk45,
    SimSettings, Start, discrete_to_hybrid,
};
use ndarray::{Array1, Array2};
use numpy::{PyArray2, ToPyArray};
use pwa_core::PwaStateSpaceModel;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{index_array, lib, matrix, rows_array, vec_of};
use crate::model::Model;

/// The continuous-time PWA hybrid system of an identified state-space model.
#[pyclass(module = "hybrid_pwa._native", frozen)]
pub struct HybridSystem {
    sys: PwaHybrid,
    model: PwaStateSpaceModel,
    u_ref: Vec<f64>,
    dt: f64,
}

/// Piecewise-constant input from `values` (K x p, one row per piece) and optional piece start
/// times `knots` (K, increasing; default: K equal pieces over `[t0, t_end]`).
fn pieces(
    values: &Bound<'_, PyAny>,
    knots: Option<&Bound<'_, PyAny>>,
    t0: f64,
    t_end: f64,
    p: usize,
) -> PyResult<PiecewiseConstant> {
    let v = matrix(values, "inputs")?;
    let v = v.as_array();
    if v.ncols() != p || v.nrows() == 0 {
        return Err(PyValueError::new_err(format!(
            "inputs: expected K x {p} piece values (K >= 1, p = the system's inputs), got {:?}",
            v.dim()
        )));
    }
    let k = v.nrows();
    let knots = match knots {
        Some(kn) => {
            let kn = vec_of(kn, "knots")?;
            if kn.len() != k {
                return Err(PyValueError::new_err(format!(
                    "knots: {} piece start times for {k} rows of inputs",
                    kn.len()
                )));
            }
            kn
        }
        None => {
            if !(t0.is_finite() && t_end.is_finite() && t_end > t0) {
                return Err(PyValueError::new_err(format!(
                    "need finite t0 < t_end, got t0 = {t0}, t_end = {t_end}"
                )));
            }
            let h = (t_end - t0) / k as f64;
            (0..k).map(|i| t0 + i as f64 * h).collect()
        }
    };
    PiecewiseConstant::new(p, knots, v.iter().copied().collect()).map_err(lib)
}

/// An execution sampled at `samples` equally spaced times, with its events, as a dict of
/// arrays: `t`, `x`, `mode`, `event_t`, `event_mode_before`, `event_mode_after`,
/// `event_x_minus`, `event_x_plus`.
fn execution_dict<'py>(
    py: Python<'py>,
    exec: &Execution,
    n: usize,
    samples: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let (Some(t0), Some(t1)) = (exec.t_start(), exec.t_end()) else {
        return Err(PyValueError::new_err("the simulation produced no segment"));
    };
    let s = exec.sample((samples - 1) as f64 / (t1 - t0));
    let d = PyDict::new(py);
    d.set_item("t", Array1::from(s.t).to_pyarray(py))?;
    d.set_item("x", rows_array(py, &s.x, n))?;
    d.set_item("mode", index_array(py, &s.mode))?;
    let ev = &exec.events;
    let times: Vec<f64> = ev.iter().map(|e| e.t).collect();
    let before: Vec<usize> = ev.iter().map(|e| e.mode_before).collect();
    let after: Vec<usize> = ev.iter().map(|e| e.mode_after).collect();
    let xm: Vec<Vec<f64>> = ev.iter().map(|e| e.x_minus.clone()).collect();
    let xp: Vec<Vec<f64>> = ev.iter().map(|e| e.x_plus.clone()).collect();
    d.set_item("event_t", Array1::from(times).to_pyarray(py))?;
    d.set_item("event_mode_before", index_array(py, &before))?;
    d.set_item("event_mode_after", index_array(py, &after))?;
    d.set_item("event_x_minus", rows_array(py, &xm, n))?;
    d.set_item("event_x_plus", rows_array(py, &xp, n))?;
    Ok(d)
}

fn check_samples(samples: usize) -> PyResult<()> {
    if samples < 2 {
        return Err(PyValueError::new_err(format!(
            "samples: need at least 2 sample times, got {samples}"
        )));
    }
    Ok(())
}

impl HybridSystem {
    /// The start `(mode, t0, x0)`: the mode of `x0` by the partition (at `u_ref`) unless given.
    fn start(&self, x0: &Bound<'_, PyAny>, t0: f64, mode: Option<usize>) -> PyResult<Start> {
        let x = vec_of(x0, "x0")?;
        let n = self.model.n_states();
        if x.len() != n {
            return Err(PyValueError::new_err(format!(
                "x0: expected {n} entries (the model's state dimension), got {}",
                x.len()
            )));
        }
        let mode = match mode {
            Some(m) if m >= self.model.n_modes() => {
                return Err(PyValueError::new_err(format!(
                    "mode: {m} is not a mode (the model has {})",
                    self.model.n_modes()
                )));
            }
            Some(m) => m,
            None => self.mode_of_state(&x),
        };
        Ok(Start::new(mode, t0, &x))
    }

    fn mode_of_state(&self, x: &[f64]) -> usize {
        let x = Array1::from(x.to_vec());
        let u = Array1::from(self.u_ref.clone());
        self.model.mode(x.view(), u.view())
    }

    fn window(
        &self,
        x0: &Bound<'_, PyAny>,
        t_end: f64,
        inputs: &Bound<'_, PyAny>,
        knots: Option<&Bound<'_, PyAny>>,
        t0: f64,
        mode: Option<usize>,
    ) -> PyResult<Window<PiecewiseConstant>> {
        Ok(Window {
            start: self.start(x0, t0, mode)?,
            t_end,
            input: pieces(inputs, knots, t0, t_end, self.model.n_inputs())?,
        })
    }
}

#[pymethods]
impl HybridSystem {
    /// Converts a state-space model sampled every `dt` seconds (`hybrid_sim::discrete_to_hybrid`):
    /// modes by the matrix logarithm, guards from the partition (a state-input partition frozen
    /// at the input `u_ref`, default 0), resets that keep the output continuous.
    #[staticmethod]
    #[pyo3(signature = (model, dt, u_ref=None))]
    fn from_model(
        model: &Model,
        dt: f64,
        u_ref: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<HybridSystem> {
        let m = model.ss()?.clone();
        let u_ref = match u_ref {
            Some(u) => vec_of(u, "u_ref")?,
            None => vec![0.0; m.n_inputs()],
        };
        let opts = ConvertOptions {
            u_ref: u_ref.clone(),
        };
        let sys = discrete_to_hybrid(&m, dt, &opts).map_err(lib)?;
        Ok(HybridSystem {
            sys,
            model: m,
            u_ref,
            dt,
        })
    }

    /// Number of modes.
    #[getter]
    fn n_modes(&self) -> usize {
        self.model.n_modes()
    }

    /// State dimension n (every mode).
    #[getter]
    fn n_states(&self) -> usize {
        self.model.n_states()
    }

    /// Number of inputs p.
    #[getter]
    fn n_inputs(&self) -> usize {
        self.model.n_inputs()
    }

    /// The sample period of the discrete-time model.
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    /// The mode of state `x` by the model's partition (at `u_ref`).
    fn mode_of(&self, x: &Bound<'_, PyAny>) -> PyResult<usize> {
        Ok(self.start(x, 0.0, None)?.mode)
    }

    /// Per mode: `{"a": A (n x n), "b": B (n x p), "c": c (n)}` of `x' = A x + B u + c`.
    fn affine_modes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for m in self.sys.modes() {
            let d = PyDict::new(py);
            d.set_item("a", m.a_view().to_pyarray(py))?;
            d.set_item("b", m.b_view().to_pyarray(py))?;
            d.set_item("c", Array1::from(m.c().to_vec()).to_pyarray(py))?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// The guards of `mode`: dicts `normal`, `offset` (inside where `normal . x + offset >= 0`),
    /// `target`, `reset_matrix`, `reset_offset`.
    fn guards<'py>(&self, py: Python<'py>, mode: usize) -> PyResult<Bound<'py, PyList>> {
        if mode >= self.model.n_modes() {
            return Err(PyValueError::new_err(format!("mode: {mode} is not a mode")));
        }
        let n = self.model.n_states();
        let out = PyList::empty(py);
        for g in self.sys.guards(mode) {
            let d = PyDict::new(py);
            d.set_item("normal", Array1::from(g.normal.clone()).to_pyarray(py))?;
            d.set_item("offset", g.offset)?;
            d.set_item("target", g.target)?;
            let m = Array2::from_shape_vec((n, n), g.reset_matrix.clone())
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            d.set_item("reset_matrix", m.to_pyarray(py))?;
            d.set_item(
                "reset_offset",
                Array1::from(g.reset_offset.clone()).to_pyarray(py),
            )?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// Simulates from `x0` at `t0` to `t_end` under piecewise-constant `inputs` (K x p); see
    /// the stubs for the result. The GIL is released during the simulation.
    #[pyo3(signature = (x0, t_end, inputs, knots=None, t0=0.0, mode=None, integrator="exact",
                        samples=201, rtol=1e-8, atol=1e-10))]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        t_end: f64,
        inputs: &Bound<'py, PyAny>,
        knots: Option<&Bound<'py, PyAny>>,
        t0: f64,
        mode: Option<usize>,
        integrator: &str,
        samples: usize,
        rtol: f64,
        atol: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        check_samples(samples)?;
        let w = self.window(x0, t_end, inputs, knots, t0, mode)?;
        let settings = SimSettings::with_tolerances(rtol, atol);
        let sys = &self.sys;
        let exec = match integrator {
            "exact" => {
                let mut flow = ExactFlow::new(settings).map_err(lib)?;
                py.detach(|| flow.simulate(sys, &w.input, &w.start, w.t_end))
            }
            "rk45" => {
                let mut rk = Rk45::new(settings).map_err(lib)?;
                py.detach(|| rk.simulate(sys, &w.input, &w.start, w.t_end))
            }
            other => {
                return Err(PyValueError::new_err(format!(
                    "integrator: expected \"exact\" or \"rk45\", got {other:?}"
                )));
            }
        }
        .map_err(lib)?;
        execution_dict(py, &exec, self.model.n_states(), samples)
    }

    /// The problem "minimize `weights . x(t_end)`" over the piece values (maximize component
    /// i with `weights = -e_i`), started from `inputs`.
    #[pyo3(signature = (x0, t_end, inputs, weights, knots=None, t0=0.0, mode=None))]
    fn extremize_final(
        &self,
        x0: &Bound<'_, PyAny>,
        t_end: f64,
        inputs: &Bound<'_, PyAny>,
        weights: &Bound<'_, PyAny>,
        knots: Option<&Bound<'_, PyAny>>,
        t0: f64,
        mode: Option<usize>,
    ) -> PyResult<ControlProblem> {
        let w = self.window(x0, t_end, inputs, knots, t0, mode)?;
        let c = vec_of(weights, "weights")?;
        let n = self.model.n_states();
        if c.len() != n || c.iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "weights: expected {n} finite entries (one per state), got {}",
                c.len()
            )));
        }
        let phi: FinalCost = Box::new(move |_mode, x, g| {
            g.copy_from_slice(&c);
            c.iter().zip(x).map(|(a, b)| a * b).sum()
        });
        let shape = Shape::of(&w, n);
        let flow = ExactFlow::new(SimSettings::default()).map_err(lib)?;
        let problem = ExtremizeFinal::new(self.sys.clone(), flow, w, phi).map_err(lib)?;
        Ok(ControlProblem {
            problem: Problem::Final(problem),
            shape,
        })
    }

    /// The problem "track `reference` (K x n states) at `times`": minimize
    /// `sum_k w_k (|x(t_k) - r_k|^2 + rho |u(t_k)|^2)` (trapezoid weights w_k).
    #[pyo3(signature = (x0, t_end, inputs, times, reference, rho=0.0, knots=None, t0=0.0,
                        mode=None))]
    fn track(
        &self,
        x0: &Bound<'_, PyAny>,
        t_end: f64,
        inputs: &Bound<'_, PyAny>,
        times: &Bound<'_, PyAny>,
        reference: &Bound<'_, PyAny>,
        rho: f64,
        knots: Option<&Bound<'_, PyAny>>,
        t0: f64,
        mode: Option<usize>,
    ) -> PyResult<ControlProblem> {
        let w = self.window(x0, t_end, inputs, knots, t0, mode)?;
        let times = vec_of(times, "times")?;
        let r = matrix(reference, "reference")?;
        let reference: Vec<Vec<f64>> = r.as_array().outer_iter().map(|x| x.to_vec()).collect();
        let shape = Shape::of(&w, self.model.n_states());
        let flow = ExactFlow::new(SimSettings::default()).map_err(lib)?;
        let problem = Track::new(self.sys.clone(), flow, w, times, reference, rho).map_err(lib)?;
        Ok(ControlProblem {
            problem: Problem::Track(problem),
            shape,
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "HybridSystem(n_modes={}, n_states={}, n_inputs={}, dt={})",
            self.n_modes(),
            self.n_states(),
            self.n_inputs(),
            self.dt
        )
    }
}

type Final = ExtremizeFinal<PwaHybrid, ExactFlow, PiecewiseConstant>;
type Tracking = Track<PwaHybrid, ExactFlow, PiecewiseConstant>;

enum Problem {
    Final(Final),
    Track(Tracking),
}

/// The sizes of a problem and its start values.
struct Shape {
    pieces: usize,
    p: usize,
    n: usize,
    start: Vec<f64>,
}

impl Shape {
    fn of(w: &Window<PiecewiseConstant>, n: usize) -> Self {
        use hybrid_sim::InputSignal;
        let p = w.input.dim();
        Self {
            pieces: w.input.n_params() / p,
            p,
            n,
            start: w.input.params().to_vec(),
        }
    }
}

/// A ready control problem over piecewise-constant inputs (K pieces x p inputs), simulated by
/// the exact affine flow, with the adjoint gradient and bounded L-BFGS(-B).
#[pyclass(module = "hybrid_pwa._native", frozen)]
pub struct ControlProblem {
    problem: Problem,
    shape: Shape,
}

/// Calls `$body` with the problem as `$pr`, whichever kind it is.
macro_rules! with_problem {
    ($self:expr, $pr:ident => $body:expr) => {
        match &$self.problem {
            Problem::Final($pr) => $body,
            Problem::Track($pr) => $body,
        }
    };
}

impl ControlProblem {
    /// Piece values (K x p) as the parameter vector (knot-major).
    fn theta(&self, values: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let v = matrix(values, "inputs")?;
        let v = v.as_array();
        if v.dim() != (self.shape.pieces, self.shape.p) {
            return Err(PyValueError::new_err(format!(
                "inputs: expected shape ({}, {}), got {:?}",
                self.shape.pieces,
                self.shape.p,
                v.dim()
            )));
        }
        Ok(v.iter().copied().collect())
    }

    /// A bound given as one number or a K x p array.
    fn bound(&self, b: Option<&Bound<'_, PyAny>>, default: f64) -> PyResult<Vec<f64>> {
        let len = self.shape.pieces * self.shape.p;
        match b {
            None => Ok(vec![default; len]),
            Some(b) => match b.extract::<f64>() {
                Ok(v) => Ok(vec![v; len]),
                Err(_) => self.theta(b),
            },
        }
    }

    fn values<'py>(&self, py: Python<'py>, theta: &[f64]) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let a = Array2::from_shape_vec((self.shape.pieces, self.shape.p), theta.to_vec())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(a.to_pyarray(py))
    }
}

#[pymethods]
impl ControlProblem {
    /// Shape `(K, p)` of the piece values.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.shape.pieces, self.shape.p)
    }

    /// The piece values the problem was made with (the default start of `optimize`).
    fn initial<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.values(py, &self.shape.start)
    }

    /// The cost at piece values `inputs` (K x p).
    fn cost(&self, py: Python<'_>, inputs: &Bound<'_, PyAny>) -> PyResult<f64> {
        let theta = self.theta(inputs)?;
        with_problem!(self, pr => py.detach(|| Objective::cost(pr, &theta))).map_err(lib)
    }

    /// The cost and its adjoint gradient at `inputs`: a dict with `cost`, `d_inputs` (K x p),
    /// `d_x0` (n), `transitions`, `events_on_knots` and `grazes` (see hybrid-adjoint's
    /// `Gradient`).
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let theta = self.theta(inputs)?;
        let (j, g) =
            with_problem!(self, pr => py.detach(|| pr.full_gradient(&theta))).map_err(lib)?;
        let d = PyDict::new(py);
        d.set_item("cost", j)?;
        d.set_item("d_inputs", self.values(py, &g.d_input)?)?;
        d.set_item("d_x0", Array1::from(g.d_x0.clone()).to_pyarray(py))?;
        d.set_item("transitions", g.transitions)?;
        d.set_item("events_on_knots", g.events_on_knots)?;
        d.set_item("grazes", g.grazes)?;
        Ok(d)
    }

    /// Minimizes the cost over the piece values within `lower <= u <= upper` (numbers or K x p
    /// arrays; default unbounded), from `start` (default: the problem's inputs). `solver` is
    /// `"lbfgsb"` (basin's L-BFGS-B, as scipy's) or `"lbfgs"` (argmin's L-BFGS with a change of
    /// variables for the bounds). The GIL is released during the optimization.
    #[pyo3(signature = (lower=None, upper=None, start=None, solver="lbfgsb", max_iters=200,
                        grad_tol=1e-6, memory=10))]
    fn optimize<'py>(
        &self,
        py: Python<'py>,
        lower: Option<&Bound<'py, PyAny>>,
        upper: Option<&Bound<'py, PyAny>>,
        start: Option<&Bound<'py, PyAny>>,
        solver: &str,
        max_iters: u64,
        grad_tol: f64,
        memory: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let solver = match solver {
            "lbfgsb" => Solver::LbfgsB,
            "lbfgs" => Solver::Lbfgs,
            other => {
                return Err(PyValueError::new_err(format!(
                    "solver: expected \"lbfgsb\" or \"lbfgs\", got {other:?}"
                )));
            }
        };
        let theta0 = match start {
            Some(s) => self.theta(s)?,
            None => self.shape.start.clone(),
        };
        let bounds = if lower.is_none() && upper.is_none() {
            None
        } else {
            let lo = self.bound(lower, f64::NEG_INFINITY)?;
            let hi = self.bound(upper, f64::INFINITY)?;
            Some(BoxBounds::new(lo, hi, BoundMap::default()).map_err(lib)?)
        };
        let settings = OptimSettings {
            solver,
            grad_tol,
            max_iters,
            memory,
        };
        let r = with_problem!(self, pr => py.detach(|| pr.solve(Some(&theta0), bounds.as_ref(), &settings)))
            .map_err(lib)?;
        let d = PyDict::new(py);
        d.set_item("inputs", self.values(py, &r.optim.theta)?)?;
        d.set_item("cost", r.cost_after)?;
        d.set_item("cost_before", r.cost_before)?;
        d.set_item(
            "cost_history",
            Array1::from(r.optim.cost_history.clone()).to_pyarray(py),
        )?;
        d.set_item(
            "grad_norms",
            Array1::from(r.optim.grad_norms.clone()).to_pyarray(py),
        )?;
        d.set_item("iterations", r.optim.iterations)?;
        d.set_item("evaluations", r.optim.evaluations)?;
        let status = match &r.optim.status {
            OptimStatus::Converged => "converged".to_string(),
            OptimStatus::MaxIterations => "max_iterations".to_string(),
            OptimStatus::Stopped(why) => format!("stopped: {why}"),
            other => format!("{other:?}"),
        };
        d.set_item("status", status)?;
        Ok(d)
    }

    /// The execution at piece values `inputs`, sampled as `HybridSystem.simulate`.
    #[pyo3(signature = (inputs, samples=201))]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyAny>,
        samples: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        check_samples(samples)?;
        let theta = self.theta(inputs)?;
        let exec = with_problem!(self, pr => py.detach(|| pr.execution(&theta))).map_err(lib)?;
        execution_dict(py, &exec, self.shape.n, samples)
    }

    fn __repr__(&self) -> String {
        let kind = match self.problem {
            Problem::Final(_) => "extremize_final",
            Problem::Track(_) => "track",
        };
        format!(
            "ControlProblem(kind={kind:?}, pieces={}, inputs={})",
            self.shape.pieces, self.shape.p
        )
    }
}

/// Registers this module's classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<HybridSystem>()?;
    m.add_class::<ControlProblem>()?;
    Ok(())
}
