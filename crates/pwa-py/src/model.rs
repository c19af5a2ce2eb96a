//! `Model`: a `pwa_core::PwaModel` (either form) with its JSON, parameters, one-step
//! prediction, classification and state estimates from measured outputs, and simulation.

use std::path::PathBuf;

use numpy::{PyArray1, PyArray2, ToPyArray};
use pwa_core::{Dataset, PartitionDomain, PwaModel, PwaStateSpaceModel, PwarxModel, Trial};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::convert::{index_array, lib, matrix, origin_array, vector};

/// An identified PWA model in either form (input/output PWARX or state space).
///
/// Its JSON is the command line's (`pwa identify` writes it, `pwa predict` reads it).
#[pyclass(module = "hybrid_pwa._native", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct Model {
    pub(crate) inner: PwaModel,
}

/// Builds the trials of a dataset from lists of input and output arrays (one per trial).
pub fn dataset(
    us: &[Bound<'_, PyAny>],
    ys: &[Bound<'_, PyAny>],
    dt: f64,
    modes: Option<Vec<Option<Vec<usize>>>>,
) -> PyResult<Dataset> {
    if us.len() != ys.len() {
        return Err(PyValueError::new_err(format!(
            "{} input arrays but {} output arrays (one of each per trial)",
            us.len(),
            ys.len()
        )));
    }
    let mut trials = Vec::with_capacity(us.len());
    for (k, (u, y)) in us.iter().zip(ys).enumerate() {
        let u = matrix(u, &format!("inputs of trial {k}"))?;
        let y = matrix(y, &format!("outputs of trial {k}"))?;
        let m = modes.as_ref().and_then(|m| m.get(k).cloned().flatten());
        let trial = Trial::new(u.as_array().to_owned(), y.as_array().to_owned(), dt, m)
            .map_err(|e| PyValueError::new_err(format!("trial {k}: {}", lib_msg(&e))))?;
        trials.push(trial);
    }
    Dataset::new(trials).map_err(lib)
}

/// The message of a library error (as [`crate::convert::value_error`] builds it).
fn lib_msg(e: &(dyn std::error::Error + 'static)) -> String {
    crate::convert::value_error(e)
        .to_string()
        .replacen("ValueError: ", "", 1)
}

/// `window` is a state-space setting; a PWARX model has no state estimate.
fn no_window(window: Option<usize>) -> PyResult<()> {
    match window {
        None => Ok(()),
        Some(_) => Err(PyValueError::new_err(
            "window: a PWARX model has no state estimate (the setting is for state-space models)",
        )),
    }
}

/// Trials `(inputs, outputs)` and the state-estimate window of a call on data.
type OnData<'a, 'py> = (
    &'a [Bound<'py, PyAny>],
    &'a [Bound<'py, PyAny>],
    Option<usize>,
);

impl Model {
    /// Builds the dataset of `inputs`/`outputs` and runs `arx` or `ss` (with `window`) on it with
    /// the GIL released; `window` with a PWARX model is an error.
    fn on_data<T: Send>(
        &self,
        py: Python<'_>,
        (inputs, outputs, window): OnData<'_, '_>,
        arx: impl FnOnce(&PwarxModel, &Dataset) -> pwa_core::Result<T> + Send,
        ss: impl FnOnce(&PwaStateSpaceModel, &Dataset, Option<usize>) -> pwa_core::Result<T> + Send,
    ) -> PyResult<T> {
        let data = dataset(inputs, outputs, 1.0, None)?;
        match &self.inner {
            PwaModel::Arx(m) => {
                no_window(window)?;
                py.detach(|| arx(m, &data))
            }
            PwaModel::StateSpace(m) => py.detach(|| ss(m, &data, window)),
        }
        .map_err(lib)
    }

    fn arx(&self) -> PyResult<&PwarxModel> {
        match &self.inner {
            PwaModel::Arx(m) => Ok(m),
            PwaModel::StateSpace(_) => Err(PyValueError::new_err(
                "this is a state-space model; the call needs a PWARX (input/output) model",
            )),
        }
    }

    pub(crate) fn ss(&self) -> PyResult<&PwaStateSpaceModel> {
        match &self.inner {
            PwaModel::StateSpace(m) => Ok(m),
            PwaModel::Arx(_) => Err(PyValueError::new_err(
                "this is a PWARX (input/output) model; the call needs a state-space model",
            )),
        }
    }
}

#[pymethods]
impl Model {
    /// Parses a model from the JSON text the command line writes.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Model> {
        Ok(Model {
            inner: PwaModel::from_json_str(text).map_err(lib)?,
        })
    }

    /// The model as JSON text (floats round-trip exactly).
    fn to_json(&self) -> String {
        self.inner.to_json_string()
    }

    /// Reads a model from a JSON file (errors name the file).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Model> {
        Ok(Model {
            inner: PwaModel::load_json(&path).map_err(lib)?,
        })
    }

    /// Writes the model as JSON to `path`.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save_json(&path).map_err(lib)
    }

    /// The description of the data the model was identified from, as recorded by `pwa
    /// identify` (or `fit(..., columns=...)`): a dict `inputs`, `outputs`, `trial`, `time`, `dt`,
    /// or `None`.
    #[getter]
    fn data<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.inner
            .data()
            .map(|d| crate::convert::to_py(py, d))
            .transpose()
    }

    /// The model with the data's column names (a dict `inputs`, `outputs` and optionally
    /// `trial`, `time`, as JSON text) and sample period `dt` recorded (checked against p and q).
    fn with_data(&self, columns_json: &str, dt: f64) -> PyResult<Model> {
        let c: crate::ident::Columns = crate::convert::settings(columns_json, "column names")?;
        Ok(Model {
            inner: self.inner.clone().with_data(c.with_dt(dt)).map_err(lib)?,
        })
    }

    /// `"pwarx"` or `"state_space"`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.inner {
            PwaModel::Arx(_) => "pwarx",
            PwaModel::StateSpace(_) => "state_space",
        }
    }

    /// Number of modes s.
    #[getter]
    fn n_modes(&self) -> usize {
        self.inner.n_modes()
    }

    /// Number of inputs p.
    #[getter]
    fn n_inputs(&self) -> usize {
        match &self.inner {
            PwaModel::Arx(m) => m.n_inputs,
            PwaModel::StateSpace(m) => m.n_inputs(),
        }
    }

    /// Number of outputs q.
    #[getter]
    fn n_outputs(&self) -> usize {
        match &self.inner {
            PwaModel::Arx(m) => m.n_outputs,
            PwaModel::StateSpace(m) => m.n_outputs(),
        }
    }

    /// Partition weights W (s x d): region(x) = argmax_i (W[i] . x + b[i]).
    #[getter]
    fn partition_weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.partition().weights().to_pyarray(py)
    }

    /// Partition biases b (s).
    #[getter]
    fn partition_biases<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.partition().biases().to_pyarray(py)
    }

    /// The parameters as a dict of numpy arrays. PWARX: `na`, `nb`, `nk`, `thetas` (list of
    /// (m+1) x q arrays, last row affine). State space: `submodels` (list of dicts `a`, `b`,
    /// `c`, `d`, `g`, `h`) and `partition_domain` (`"state_input"` or `"state_only"`).
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        match &self.inner {
            PwaModel::Arx(m) => {
                d.set_item("na", m.spec.na)?;
                d.set_item("nb", m.spec.nb)?;
                d.set_item("nk", m.spec.nk)?;
                let thetas: Vec<_> = m
                    .submodels
                    .iter()
                    .map(|s| s.theta().to_pyarray(py))
                    .collect();
                d.set_item("thetas", PyList::new(py, thetas)?)?;
            }
            PwaModel::StateSpace(m) => {
                let subs = PyList::empty(py);
                for s in &m.submodels {
                    let e = PyDict::new(py);
                    e.set_item("a", s.a.to_pyarray(py))?;
                    e.set_item("b", s.b.to_pyarray(py))?;
                    e.set_item("c", s.c.to_pyarray(py))?;
                    e.set_item("d", s.d.to_pyarray(py))?;
                    e.set_item("g", s.g.to_pyarray(py))?;
                    e.set_item("h", s.h.to_pyarray(py))?;
                    subs.append(e)?;
                }
                d.set_item("submodels", subs)?;
                d.set_item(
                    "partition_domain",
                    match m.partition_domain {
                        PartitionDomain::StateInput => "state_input",
                        PartitionDomain::StateOnly => "state_only",
                    },
                )?;
            }
        }
        Ok(d)
    }

    /// The region (mode) of each row of `points` (N x d) under the partition.
    fn regions<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let x = matrix(points, "points")?;
        let x = x.as_array();
        let part = self.inner.partition();
        if x.ncols() != part.dim() {
            return Err(PyValueError::new_err(format!(
                "points: expected {} columns (the partition's dimension), got {}",
                part.dim(),
                x.ncols()
            )));
        }
        let modes: Vec<usize> = x.outer_iter().map(|r| part.region(r)).collect();
        Ok(index_array(py, &modes))
    }

    /// One-step-ahead prediction from measured outputs over trials (lists of input and output
    /// arrays, one per trial), in either form: `PwaModel::predict_one_step` for a PWARX model,
    /// `PwaStateSpaceModel::predict_one_step` (state estimated from y(t-w+1) .. y(t), window
    /// `window`, default the recorded one) for a state-space model; the call `pwa predict`
    /// makes. Returns `(outputs (N, q), modes (N,), origin (N, 2) of (trial, t))`.
    #[pyo3(signature = (inputs, outputs, window=None))]
    fn predict_one_step<'py>(
        &self,
        py: Python<'py>,
        inputs: Vec<Bound<'py, PyAny>>,
        outputs: Vec<Bound<'py, PyAny>>,
        window: Option<usize>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let pred = self.on_data(
            py,
            (&inputs, &outputs, window),
            |m, d| m.predict_one_step(d),
            |m, d, w| m.predict_one_step(d, w),
        )?;
        (
            pred.outputs.to_pyarray(py),
            index_array(py, &pred.modes),
            origin_array(py, &pred.origin),
        )
            .into_pyobject(py)
    }

    /// The mode of every sample the model can classify, over trials: the region of each
    /// regressor (PWARX, `PwarxModel::classify`), or of the state estimated from the outputs
    /// (state space, `PwaStateSpaceModel::estimate_states` with `window`, default the recorded
    /// one); the call `pwa classify` makes. Returns `(modes (N,), origin (N, 2))`.
    #[pyo3(signature = (inputs, outputs, window=None))]
    fn classify<'py>(
        &self,
        py: Python<'py>,
        inputs: Vec<Bound<'py, PyAny>>,
        outputs: Vec<Bound<'py, PyAny>>,
        window: Option<usize>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let c = self.on_data(
            py,
            (&inputs, &outputs, window),
            |m, d| m.classify(d),
            |m, d, w| {
                m.estimate_states(d, w).map(|e| pwa_core::Classification {
                    origin: e.origin,
                    modes: e.modes,
                })
            },
        )?;
        (index_array(py, &c.modes), origin_array(py, &c.origin)).into_pyobject(py)
    }

    /// State space: the state at every sample of every trial estimated from the measured
    /// outputs (`PwaStateSpaceModel::estimate_states`, window `window`, default the recorded
    /// one). Returns `(states (N, n), modes (N,), origin (N, 2), window)`.
    #[pyo3(signature = (inputs, outputs, window=None))]
    fn estimate_states<'py>(
        &self,
        py: Python<'py>,
        inputs: Vec<Bound<'py, PyAny>>,
        outputs: Vec<Bound<'py, PyAny>>,
        window: Option<usize>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let m = self.ss()?;
        let data = dataset(&inputs, &outputs, 1.0, None)?;
        let e = py
            .detach(|| m.estimate_states(&data, window))
            .map_err(lib)?;
        (
            e.states.to_pyarray(py),
            index_array(py, &e.modes),
            origin_array(py, &e.origin),
            e.window,
        )
            .into_pyobject(py)
    }

    /// State space: free run of one trial from the state estimated on its first w outputs
    /// (`PwaStateSpaceModel::simulate_trial`, the call of `pwa predict --simulate`). Returns
    /// `(states (T+1, n), outputs (T, q), modes (T,))`.
    #[pyo3(signature = (u, y, window=None))]
    fn simulate_trial<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        y: &Bound<'py, PyAny>,
        window: Option<usize>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let m = self.ss()?;
        let data = dataset(std::slice::from_ref(u), std::slice::from_ref(y), 1.0, None)?;
        let trial = &data.trials()[0];
        let sim = py.detach(|| m.simulate_trial(trial, window)).map_err(lib)?;
        (
            sim.states.to_pyarray(py),
            sim.outputs.to_pyarray(py),
            index_array(py, &sim.modes),
        )
            .into_pyobject(py)
    }

    /// PWARX free-run simulation: inputs `u` (T x p), initial outputs `y_init` (at least
    /// max(na, nk + nb) rows). Returns `(outputs (T, q), modes (T - first_time,), first_time)`.
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        y_init: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let m = self.arx()?;
        let u = matrix(u, "u")?;
        let y0 = matrix(y_init, "y_init")?;
        let (u, y0) = (u.as_array(), y0.as_array());
        let sim = py.detach(|| m.simulate(u, y0)).map_err(lib)?;
        (
            sim.outputs.to_pyarray(py),
            index_array(py, &sim.modes),
            sim.first_time,
        )
            .into_pyobject(py)
    }

    /// State-space free-run simulation from `x0` (n) under inputs `u` (T x p): returns
    /// `(states (T+1, n), outputs (T, q), modes (T,))`.
    fn simulate_states<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let m = self.ss()?;
        let x0 = vector(x0, "x0")?;
        let u = matrix(u, "u")?;
        let (x0, u) = (x0.as_array(), u.as_array());
        let sim = py.detach(|| m.simulate(x0, u)).map_err(lib)?;
        (
            sim.states.to_pyarray(py),
            sim.outputs.to_pyarray(py),
            index_array(py, &sim.modes),
        )
            .into_pyobject(py)
    }

    /// State-space: the mode of each sample given its state (T x n) and input (T x p), by the
    /// partition (paper eq. 2).
    fn modes_of_states<'py>(
        &self,
        py: Python<'py>,
        states: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let m = self.ss()?;
        let x = matrix(states, "states")?;
        let u = matrix(u, "u")?;
        let (x, u) = (x.as_array(), u.as_array());
        if x.ncols() != m.n_states() || u.ncols() != m.n_inputs() || x.nrows() != u.nrows() {
            return Err(PyValueError::new_err(format!(
                "states and u: expected T x {} and T x {} with the same T, got {:?} and {:?}",
                m.n_states(),
                m.n_inputs(),
                x.dim(),
                u.dim()
            )));
        }
        let modes: Vec<usize> = x
            .outer_iter()
            .zip(u.outer_iter())
            .map(|(x, u)| m.mode(x, u))
            .collect();
        Ok(index_array(py, &modes))
    }

    /// Pickling goes through the JSON (exact).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let from_json = py.get_type::<Model>().getattr("from_json")?;
        (from_json, (self.to_json(),)).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(kind={:?}, n_modes={}, n_inputs={}, n_outputs={})",
            self.kind(),
            self.n_modes(),
            self.n_inputs(),
            self.n_outputs()
        )
    }
}

/// Registers this module's classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Model>()?;
    Ok(())
}
