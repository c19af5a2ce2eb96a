//! Piecewise-affine models of both forms, their simulation and their JSON storage.
//!
//! JSON layout (`format_version` [`FORMAT_VERSION`]):
//! `{"format_version": 1, "model": {"pwarx": {...}}}` or
//! `{"format_version": 1, "model": {"pwa_state_space": {...}}}`; arrays are stored as
//! ndarray's serde form `{"v": 1, "dim": [rows, cols], "data": [row-major entries]}`.

use std::path::Path;

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis, Slice};
use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, Trial};
use crate::error::{CoreError, Result};
use crate::partition::Partition;
use crate::regressor::{RegressorSpec, Regressors};
use crate::submodel::{ArxSubmodel, StateSpaceSubmodel};

/// The JSON format version this library writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// A PWARX model (paper eqs. 3-5): submodel `i` is used where the regressor lies in region
/// `i` of the partition (of R^m, m = regressor length).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PwarxData", into = "PwarxData")]
pub struct PwarxModel {
    /// The regressor orders.
    pub spec: RegressorSpec,
    /// Number of inputs p.
    pub n_inputs: usize,
    /// Number of outputs q.
    pub n_outputs: usize,
    /// One submodel per mode; `theta` is (m+1) x q.
    pub submodels: Vec<ArxSubmodel>,
    /// Partition of the regressor space R^m, one region per submodel.
    pub partition: Partition,
    /// The data columns and sample period the model was identified from, if recorded
    /// (files written before this field existed have none).
    pub data: Option<DataColumns>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PwarxData {
    spec: RegressorSpec,
    n_inputs: usize,
    n_outputs: usize,
    submodels: Vec<ArxSubmodel>,
    partition: Partition,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    data: Option<DataColumns>,
}

impl TryFrom<PwarxData> for PwarxModel {
    type Error = CoreError;
    fn try_from(d: PwarxData) -> Result<Self> {
        let m = PwarxModel::new(d.spec, d.n_inputs, d.n_outputs, d.submodels, d.partition)?;
        match d.data {
            Some(c) => m.with_data(c),
            None => Ok(m),
        }
    }
}

impl From<PwarxModel> for PwarxData {
    fn from(m: PwarxModel) -> Self {
        PwarxData {
            spec: m.spec,
            n_inputs: m.n_inputs,
            n_outputs: m.n_outputs,
            submodels: m.submodels,
            partition: m.partition,
            data: m.data,
        }
    }
}

/// The data a model was identified from: its column names and sample period. Recorded in the
/// model JSON (`"data": {...}`, optional) so that applying the model to new data of the same
/// layout needs no repetition of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataColumns {
    /// Input column names, in the order of u's columns.
    pub inputs: Vec<String>,
    /// Output column names, in the order of y's columns.
    pub outputs: Vec<String>,
    /// Trial-id column, if one was used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trial: Option<String>,
    /// Time column, if one was used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// Sample period in seconds.
    pub dt: f64,
}

impl DataColumns {
    /// Checks the description against a model with p inputs and q outputs: as many names as
    /// columns, no name twice, a finite positive sample period.
    pub fn validate(&self, n_inputs: usize, n_outputs: usize) -> Result<()> {
        if self.inputs.len() != n_inputs {
            return Err(CoreError::shape(
                "data.inputs",
                format!("{n_inputs} column names (the model's inputs)"),
                format!("{}", self.inputs.len()),
            ));
        }
        if self.outputs.len() != n_outputs {
            return Err(CoreError::shape(
                "data.outputs",
                format!("{n_outputs} column names (the model's outputs)"),
                format!("{}", self.outputs.len()),
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(CoreError::invalid(
                "data.dt",
                format!("the sample period must be finite and > 0, got {}", self.dt),
            ));
        }
        self.csv_spec().validate()
    }

    /// The CSV spec that reads data of this layout (no mode column; the recorded `dt`).
    pub fn csv_spec(&self) -> crate::io::CsvSpec {
        crate::io::CsvSpec {
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            trial: self.trial.clone(),
            time: self.time.clone(),
            dt: Some(self.dt),
            ..crate::io::CsvSpec::default()
        }
    }
}

/// One-step-ahead predictions of a [`PwarxModel`] on data.
#[derive(Clone, Debug, PartialEq)]
pub struct OneStepPrediction {
    /// Predicted y(t) per regressor row (N x q).
    pub outputs: Array2<f64>,
    /// Measured y(t) per row (N x q).
    pub targets: Array2<f64>,
    /// Mode used for each row.
    pub modes: Vec<usize>,
    /// `(trial, t)` of each row.
    pub origin: Vec<(usize, usize)>,
}

/// The mode of every classified sample of a dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Classification {
    /// `(trial, t)` of each classified sample.
    pub origin: Vec<(usize, usize)>,
    /// Its mode.
    pub modes: Vec<usize>,
}

/// A free-run simulation of a [`PwarxModel`].
#[derive(Clone, Debug, PartialEq)]
pub struct ArxSimulation {
    /// Simulated outputs (T x q). Rows `0..first_time` are the given initial outputs.
    pub outputs: Array2<f64>,
    /// Mode at `t = first_time + k` for `k = 0..T - first_time`.
    pub modes: Vec<usize>,
    /// The first simulated time, `spec.first_time()`.
    pub first_time: usize,
}

impl PwarxModel {
    /// Builds a model, checking that there is at least one submodel, every `theta` is
    /// `(m+1) x q` with `m = spec.dim(p, q)`, and the partition has one region per submodel
    /// over R^m. Requires p >= 1, q >= 1.
    pub fn new(
        spec: RegressorSpec,
        n_inputs: usize,
        n_outputs: usize,
        submodels: Vec<ArxSubmodel>,
        partition: Partition,
    ) -> Result<Self> {
        let model = PwarxModel {
            spec,
            n_inputs,
            n_outputs,
            submodels,
            partition,
            data: None,
        };
        model.validate()?;
        Ok(model)
    }

    /// Checks the invariants [`PwarxModel::new`] establishes (the fields are public, so a caller
    /// can break them after construction): p, q >= 1, at least one submodel, every `theta`
    /// `(m+1) x q`, one partition region per submodel over R^m, and a recorded data description
    /// that matches p and q. Every method of the model that returns a `Result` calls it first,
    /// so a model broken through its fields gives this error instead of an index panic.
    pub fn validate(&self) -> Result<()> {
        let (n_inputs, n_outputs) = (self.n_inputs, self.n_outputs);
        if n_inputs == 0 {
            return Err(CoreError::invalid("n_inputs", "must be >= 1"));
        }
        if n_outputs == 0 {
            return Err(CoreError::invalid("n_outputs", "must be >= 1"));
        }
        if self.submodels.is_empty() {
            return Err(CoreError::invalid(
                "submodels",
                "a model needs at least one submodel",
            ));
        }
        let m = self.spec.dim(n_inputs, n_outputs);
        // (`dim` saturates: orders no data could have give an error here, not an overflow.)
        let Some(rows) = m.checked_add(1) else {
            return Err(CoreError::invalid(
                "spec",
                format!(
                    "regressor length m = q*na + p*(nb+1) overflows for na = {}, nb = {}, p = \
                     {n_inputs}, q = {n_outputs}",
                    self.spec.na, self.spec.nb
                ),
            ));
        };
        for (i, s) in self.submodels.iter().enumerate() {
            if s.theta().dim() != (rows, n_outputs) {
                return Err(CoreError::shape(
                    format!("submodels[{i}].theta"),
                    format!("{rows} x {n_outputs} ((m+1) x q, m = {m})"),
                    format!("{} x {}", s.theta().nrows(), s.theta().ncols()),
                ));
            }
        }
        check_partition(
            &self.partition,
            self.submodels.len(),
            m,
            "regressor length m",
        )?;
        if let Some(d) = &self.data {
            d.validate(n_inputs, n_outputs)?;
        }
        Ok(())
    }

    /// The model with the description of its data recorded (checked against p and q).
    pub fn with_data(mut self, data: DataColumns) -> Result<Self> {
        data.validate(self.n_inputs, self.n_outputs)?;
        self.data = Some(data);
        Ok(self)
    }

    /// Number of modes s.
    pub fn n_modes(&self) -> usize {
        self.submodels.len()
    }

    /// Regressor length m.
    pub fn regressor_dim(&self) -> usize {
        self.spec.dim(self.n_inputs, self.n_outputs)
    }

    /// The mode of regressor `r`: the partition's region.
    ///
    /// # Panics
    /// If `r.len() != m` (a programmer error), or on a model broken through its public fields
    /// (check it with [`PwarxModel::validate`]; the methods returning `Result` do).
    pub fn mode(&self, r: ArrayView1<f64>) -> usize {
        self.partition.region(r)
    }

    /// Prediction of y(t) from its regressor, with the mode used.
    ///
    /// # Panics
    /// As [`PwarxModel::mode`].
    pub fn predict(&self, r: ArrayView1<f64>) -> (usize, Array1<f64>) {
        let i = self.mode(r);
        (i, self.submodels[i].predict(r))
    }

    fn check_data(&self, p: usize, q: usize, what: &str) -> Result<()> {
        if p != self.n_inputs || q != self.n_outputs {
            return Err(CoreError::shape(
                what,
                format!(
                    "{} inputs and {} outputs (as the model)",
                    self.n_inputs, self.n_outputs
                ),
                format!("{p} inputs and {q} outputs"),
            ));
        }
        Ok(())
    }

    /// One-step-ahead prediction on precomputed regressors.
    ///
    /// Errors if the regressor length is not the model's m.
    pub fn predict_regressors(&self, reg: &Regressors) -> Result<OneStepPrediction> {
        self.validate()?;
        let m = self.regressor_dim();
        if reg.dim() != m {
            return Err(CoreError::shape(
                "regressors",
                format!("{m} columns (the model's m)"),
                format!("{} columns", reg.dim()),
            ));
        }
        if reg.targets.ncols() != self.n_outputs || reg.targets.nrows() != reg.len() {
            return Err(CoreError::shape(
                "regressors.targets",
                format!("{} x {}", reg.len(), self.n_outputs),
                format!("{} x {}", reg.targets.nrows(), reg.targets.ncols()),
            ));
        }
        let n = reg.len();
        let mut outputs = Array2::zeros((n, self.n_outputs));
        let mut modes = Vec::with_capacity(n);
        for (k, r) in reg.matrix.outer_iter().enumerate() {
            let i = self.mode(r);
            self.submodels[i].predict_into(r, outputs.row_mut(k));
            modes.push(i);
        }
        Ok(OneStepPrediction {
            outputs,
            targets: reg.targets.clone(),
            modes,
            origin: reg.origin.clone(),
        })
    }

    /// One-step-ahead prediction on every usable sample of a dataset (measured past outputs
    /// in the regressor). Errors on a p/q mismatch or a trial too short for the regressor.
    pub fn predict_one_step(&self, data: &Dataset) -> Result<OneStepPrediction> {
        self.validate()?;
        self.check_data(data.n_inputs(), data.n_outputs(), "dataset")?;
        self.predict_regressors(&data.regressors(&self.spec)?)
    }

    /// The mode of every sample of `data` that has a regressor (the region of r(t)). Errors as
    /// [`PwarxModel::predict_one_step`].
    pub fn classify(&self, data: &Dataset) -> Result<Classification> {
        self.validate()?;
        self.check_data(data.n_inputs(), data.n_outputs(), "dataset")?;
        let reg = data.regressors(&self.spec)?;
        Ok(Classification {
            modes: reg.matrix.outer_iter().map(|r| self.mode(r)).collect(),
            origin: reg.origin,
        })
    }

    /// One-step-ahead prediction on one trial (origins name trial 0).
    pub fn predict_one_step_trial(&self, trial: &Trial) -> Result<OneStepPrediction> {
        self.predict_one_step(&Dataset::new(vec![trial.clone()])?)
    }

    /// Free-run simulation: the past outputs in the regressor are the model's own predictions.
    ///
    /// `u` is T x p; `y_init` gives the outputs at `t = 0..first_time` (at least
    /// `spec.first_time()` rows; extra rows are ignored). For `t >= first_time`, y(t) is
    /// predicted by the submodel of the region of r(t) built from simulated outputs.
    /// Errors on wrong column counts, too few initial rows, `u` shorter than `first_time`,
    /// or non-finite entries.
    pub fn simulate(&self, u: ArrayView2<f64>, y_init: ArrayView2<f64>) -> Result<ArxSimulation> {
        self.validate()?;
        let t0 = self.spec.first_time();
        let (p, q) = (self.n_inputs, self.n_outputs);
        if u.ncols() != p {
            return Err(CoreError::shape(
                "u",
                format!("{p} columns"),
                format!("{}", u.ncols()),
            ));
        }
        if y_init.ncols() != q {
            return Err(CoreError::shape(
                "y_init",
                format!("{q} columns"),
                format!("{}", y_init.ncols()),
            ));
        }
        if y_init.nrows() < t0 {
            return Err(CoreError::shape(
                "y_init",
                format!("at least {t0} rows (max(na, nk + nb))"),
                format!("{} rows", y_init.nrows()),
            ));
        }
        let t_len = u.nrows();
        if t_len < t0 {
            return Err(CoreError::shape(
                "u",
                format!("at least {t0} rows (max(na, nk + nb))"),
                format!("{t_len} rows"),
            ));
        }
        crate::error::check_finite("u", &u)?;
        // (ndarray's `s!` macro expands to `allow(unsafe_code)`, which the workspace forbids.)
        let init = y_init.slice_axis(Axis(0), Slice::from(0..t0));
        crate::error::check_finite("y_init", &init)?;
        let mut outputs = Array2::zeros((t_len, q));
        outputs
            .slice_axis_mut(Axis(0), Slice::from(0..t0))
            .assign(&init);
        let mut r = Array1::zeros(self.regressor_dim());
        let mut modes = Vec::with_capacity(t_len - t0);
        for t in t0..t_len {
            let (past, mut now) = outputs.view_mut().split_at(Axis(0), t);
            self.spec.fill(past.view(), u, t, r.view_mut());
            let i = self.mode(r.view());
            self.submodels[i].predict_into(r.view(), now.row_mut(0));
            modes.push(i);
        }
        Ok(ArxSimulation {
            outputs,
            modes,
            first_time: t0,
        })
    }

    /// Free-run simulation of a trial: its inputs, and its first `first_time` measured outputs
    /// as initial conditions.
    pub fn simulate_trial(&self, trial: &Trial) -> Result<ArxSimulation> {
        self.check_data(trial.n_inputs(), trial.n_outputs(), "trial")?;
        self.simulate(trial.u(), trial.y())
    }
}

/// Which vector the partition of a state-space model classifies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartitionDomain {
    /// `[x; u]` (dimension n + p), as the paper's eq. 2. The default.
    #[default]
    StateInput,
    /// `x` only (dimension n).
    StateOnly,
}

/// A PWA state-space model (paper eqs. 1-2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PwaSsData", into = "PwaSsData")]
pub struct PwaStateSpaceModel {
    /// One submodel per mode, all with the same n, p, q.
    pub submodels: Vec<StateSpaceSubmodel>,
    /// Partition of the domain given by `partition_domain`, one region per submodel.
    pub partition: Partition,
    /// Whether the partition classifies `[x; u]` or `x`.
    pub partition_domain: PartitionDomain,
    /// The data columns and sample period the model was identified from, if recorded.
    pub data: Option<DataColumns>,
    /// The output window of the state estimate the model was identified with, if recorded:
    /// the default window of [`PwaStateSpaceModel::estimate_states`] and the other calls
    /// that estimate states from outputs.
    pub estimate_window: Option<usize>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PwaSsData {
    submodels: Vec<StateSpaceSubmodel>,
    partition: Partition,
    partition_domain: PartitionDomain,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    data: Option<DataColumns>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    estimate_window: Option<usize>,
}

impl TryFrom<PwaSsData> for PwaStateSpaceModel {
    type Error = CoreError;
    fn try_from(d: PwaSsData) -> Result<Self> {
        let mut m = PwaStateSpaceModel::new(d.submodels, d.partition, d.partition_domain)?;
        if let Some(w) = d.estimate_window {
            m = m.with_estimate_window(w)?;
        }
        match d.data {
            Some(c) => m.with_data(c),
            None => Ok(m),
        }
    }
}

impl From<PwaStateSpaceModel> for PwaSsData {
    fn from(m: PwaStateSpaceModel) -> Self {
        PwaSsData {
            submodels: m.submodels,
            partition: m.partition,
            partition_domain: m.partition_domain,
            data: m.data,
            estimate_window: m.estimate_window,
        }
    }
}

/// A free-run simulation of a [`PwaStateSpaceModel`].
#[derive(Clone, Debug, PartialEq)]
pub struct SsSimulation {
    /// States (T+1) x n: row t = x(t), row 0 = x0.
    pub states: Array2<f64>,
    /// Outputs T x q: row t = y(t).
    pub outputs: Array2<f64>,
    /// Mode at each t (T entries).
    pub modes: Vec<usize>,
}

fn check_partition(partition: &Partition, s: usize, dim: usize, what: &str) -> Result<()> {
    if partition.n_regions() != s {
        return Err(CoreError::shape(
            "partition",
            format!("{s} regions (one per submodel)"),
            format!("{} regions", partition.n_regions()),
        ));
    }
    if partition.dim() != dim {
        return Err(CoreError::shape(
            "partition",
            format!("dimension {dim} ({what})"),
            format!("dimension {}", partition.dim()),
        ));
    }
    Ok(())
}

impl PwaStateSpaceModel {
    /// Builds a model, checking at least one submodel, equal (n, p, q) across submodels, and
    /// a partition with one region per submodel over R^(n+p) (`StateInput`) or R^n.
    pub fn new(
        submodels: Vec<StateSpaceSubmodel>,
        partition: Partition,
        partition_domain: PartitionDomain,
    ) -> Result<Self> {
        let model = PwaStateSpaceModel {
            submodels,
            partition,
            partition_domain,
            data: None,
            estimate_window: None,
        };
        model.validate()?;
        Ok(model)
    }

    /// Checks the invariants [`PwaStateSpaceModel::new`] and the `with_*` methods establish
    /// (the fields are public, so a caller can break them after construction): at least one
    /// submodel, each valid ([`StateSpaceSubmodel::validate`]) with equal (n, p, q), a
    /// partition with one region per submodel over R^(n+p) (`StateInput`) or R^n, a recorded
    /// window that observes the state, and a recorded data description that matches p and q.
    /// Every method of the model that returns a `Result` calls it first, so a model broken
    /// through its fields gives this error instead of an index panic.
    pub fn validate(&self) -> Result<()> {
        let Some(first) = self.submodels.first() else {
            return Err(CoreError::invalid(
                "submodels",
                "a model needs at least one submodel",
            ));
        };
        let dims = (first.n_states(), first.n_inputs(), first.n_outputs());
        for (i, s) in self.submodels.iter().enumerate() {
            s.validate()
                .map_err(|e| CoreError::invalid(format!("submodels[{i}]"), e.to_string()))?;
            let d = (s.n_states(), s.n_inputs(), s.n_outputs());
            if d != dims {
                return Err(CoreError::shape(
                    format!("submodels[{i}]"),
                    format!("(n, p, q) = {dims:?} (as submodels[0])"),
                    format!("{d:?}"),
                ));
            }
        }
        let (n, p, q) = dims;
        let (dim, what) = match self.partition_domain {
            PartitionDomain::StateInput => (
                n.checked_add(p).ok_or_else(|| {
                    CoreError::invalid("submodels", "n + p overflows".to_string())
                })?,
                "n + p, partition_domain = state_input",
            ),
            PartitionDomain::StateOnly => (n, "n, partition_domain = state_only"),
        };
        check_partition(&self.partition, self.submodels.len(), dim, what)?;
        if let Some(w) = self.estimate_window {
            let min = crate::estimate::min_window(n, q);
            if w < min {
                return Err(CoreError::invalid(
                    "estimate_window",
                    format!("w = {w} cannot observe {n} states from {q} outputs: need w >= {min}"),
                ));
            }
        }
        if let Some(d) = &self.data {
            d.validate(p, q)?;
        }
        Ok(())
    }

    /// The model with the default state-estimate window recorded; errors if the window cannot
    /// observe the state (`w < ceil(n / q)`).
    pub fn with_estimate_window(mut self, window: usize) -> Result<Self> {
        self.estimate_window = Some(window);
        self.validate()?;
        Ok(self)
    }

    /// The model with the description of its data recorded (checked against p and q).
    pub fn with_data(mut self, data: DataColumns) -> Result<Self> {
        data.validate(self.n_inputs(), self.n_outputs())?;
        self.data = Some(data);
        Ok(self)
    }

    /// Number of modes s.
    pub fn n_modes(&self) -> usize {
        self.submodels.len()
    }

    /// State dimension n (that of the first submodel; 0 for a model emptied through its
    /// fields).
    pub fn n_states(&self) -> usize {
        self.submodels
            .first()
            .map_or(0, StateSpaceSubmodel::n_states)
    }

    /// Number of inputs p (of the first submodel; 0 for a model emptied through its fields).
    pub fn n_inputs(&self) -> usize {
        self.submodels
            .first()
            .map_or(0, StateSpaceSubmodel::n_inputs)
    }

    /// Number of outputs q (of the first submodel; 0 for a model emptied through its fields).
    pub fn n_outputs(&self) -> usize {
        self.submodels
            .first()
            .map_or(0, StateSpaceSubmodel::n_outputs)
    }

    /// The mode at state `x` and input `u` (eq. 2). Allocation-free; equal to
    /// `partition.region([x; u])` (or `region(x)`) bit for bit, including ties.
    ///
    /// # Panics
    /// On wrong lengths of `x` or `u` (programmer errors), or on a model broken through its
    /// public fields (check it with [`PwaStateSpaceModel::validate`]; the methods returning
    /// `Result` do).
    pub fn mode(&self, x: ArrayView1<f64>, u: ArrayView1<f64>) -> usize {
        let (n, p) = (self.n_states(), self.n_inputs());
        assert_eq!(
            x.len(),
            n,
            "PwaStateSpaceModel::mode: state has wrong length"
        );
        assert_eq!(
            u.len(),
            p,
            "PwaStateSpaceModel::mode: input has wrong length"
        );
        let w = self.partition.weights();
        let b = self.partition.biases();
        let with_u = self.partition_domain == PartitionDomain::StateInput;
        let mut best = 0;
        let mut best_score = f64::NEG_INFINITY;
        for i in 0..self.n_modes() {
            let mut score = b[i];
            for j in 0..n {
                score += w[[i, j]] * x[j];
            }
            if with_u {
                for j in 0..p {
                    score += w[[i, n + j]] * u[j];
                }
            }
            if score > best_score {
                best = i;
                best_score = score;
            }
        }
        best
    }

    /// One step: `(mode, x(t+1), y(t))`.
    ///
    /// # Panics
    /// As [`PwaStateSpaceModel::mode`].
    pub fn step(
        &self,
        x: ArrayView1<f64>,
        u: ArrayView1<f64>,
    ) -> (usize, Array1<f64>, Array1<f64>) {
        let i = self.mode(x, u);
        let s = &self.submodels[i];
        (i, s.step(x, u), s.output(x, u))
    }

    /// Free-run simulation from `x0` under inputs `u` (T x p), switching by the partition.
    /// Errors on wrong lengths or non-finite entries.
    pub fn simulate(&self, x0: ArrayView1<f64>, u: ArrayView2<f64>) -> Result<SsSimulation> {
        self.validate()?;
        let (n, p, q) = (self.n_states(), self.n_inputs(), self.n_outputs());
        if x0.len() != n {
            return Err(CoreError::shape(
                "x0",
                format!("{n} entries"),
                format!("{}", x0.len()),
            ));
        }
        if u.ncols() != p {
            return Err(CoreError::shape(
                "u",
                format!("{p} columns"),
                format!("{}", u.ncols()),
            ));
        }
        crate::error::check_finite("x0", &x0)?;
        crate::error::check_finite("u", &u)?;
        let t_len = u.nrows();
        let mut states = Array2::zeros((t_len + 1, n));
        let mut outputs = Array2::zeros((t_len, q));
        let mut modes = Vec::with_capacity(t_len);
        states.row_mut(0).assign(&x0);
        for t in 0..t_len {
            let (head, mut tail) = states.view_mut().split_at(Axis(0), t + 1);
            let x = head.row(t);
            let i = self.mode(x, u.row(t));
            self.submodels[i].step_into(x, u.row(t), tail.row_mut(0), outputs.row_mut(t));
            modes.push(i);
        }
        Ok(SsSimulation {
            states,
            outputs,
            modes,
        })
    }
}

/// A PWA model in either form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ModelFile", into = "ModelFile")]
pub enum PwaModel {
    /// Input/output (PWARX) form.
    Arx(PwarxModel),
    /// State-space form.
    StateSpace(PwaStateSpaceModel),
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format_version: u64,
    model: ModelBody,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
enum ModelBody {
    #[serde(rename = "pwarx")]
    Arx(PwarxModel),
    #[serde(rename = "pwa_state_space")]
    StateSpace(PwaStateSpaceModel),
}

impl TryFrom<ModelFile> for PwaModel {
    type Error = CoreError;
    fn try_from(f: ModelFile) -> Result<Self> {
        if f.format_version != u64::from(FORMAT_VERSION) {
            return Err(CoreError::UnsupportedFormatVersion {
                file: None,
                found: f.format_version,
                supported: FORMAT_VERSION,
            });
        }
        Ok(match f.model {
            ModelBody::Arx(m) => PwaModel::Arx(m),
            ModelBody::StateSpace(m) => PwaModel::StateSpace(m),
        })
    }
}

impl From<PwaModel> for ModelFile {
    fn from(m: PwaModel) -> Self {
        ModelFile {
            format_version: u64::from(FORMAT_VERSION),
            model: match m {
                PwaModel::Arx(m) => ModelBody::Arx(m),
                PwaModel::StateSpace(m) => ModelBody::StateSpace(m),
            },
        }
    }
}

/// Reads only the version, so that a file from a newer format is reported as such rather
/// than as a confusing structural error.
#[derive(Deserialize)]
struct VersionProbe {
    format_version: Option<serde_json::Value>,
}

fn json_error(file: Option<&Path>, source: serde_json::Error) -> CoreError {
    CoreError::Json {
        file: file.map(|p| p.display().to_string()),
        source,
    }
}

/// Checks `format_version` before the full parse, so that a file from another format
/// version is reported as such rather than as a confusing structural error.
fn check_version(json: &str, file: Option<&Path>) -> Result<()> {
    let probe: VersionProbe = serde_json::from_str(json).map_err(|e| json_error(file, e))?;
    let Some(v) = probe.format_version else {
        return Err(json_error(
            file,
            serde::de::Error::custom("missing field `format_version`"),
        ));
    };
    match v.as_u64() {
        Some(found) if found == u64::from(FORMAT_VERSION) => Ok(()),
        Some(found) => Err(CoreError::UnsupportedFormatVersion {
            file: file.map(|p| p.display().to_string()),
            found,
            supported: FORMAT_VERSION,
        }),
        None => Err(json_error(
            file,
            serde::de::Error::custom(format!(
                "format_version must be a non-negative integer, got {v}"
            )),
        )),
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PartitionFile {
    format_version: u64,
    partition: Partition,
}

impl Partition {
    /// The partition alone as pretty JSON: `{"format_version": 1, "partition": {...}}`.
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(&PartitionFile {
            format_version: u64::from(FORMAT_VERSION),
            partition: self.clone(),
        })
        .expect("a Partition always serializes")
    }

    /// Parses the output of [`Partition::to_json_string`]; rejects another `format_version`
    /// with [`CoreError::UnsupportedFormatVersion`].
    pub fn from_json_str(json: &str) -> Result<Self> {
        check_version(json, None)?;
        let f: PartitionFile = serde_json::from_str(json).map_err(|e| json_error(None, e))?;
        Ok(f.partition)
    }
}

impl PwaModel {
    /// Number of modes s.
    pub fn n_modes(&self) -> usize {
        match self {
            PwaModel::Arx(m) => m.n_modes(),
            PwaModel::StateSpace(m) => m.n_modes(),
        }
    }

    /// The partition.
    pub fn partition(&self) -> &Partition {
        match self {
            PwaModel::Arx(m) => &m.partition,
            PwaModel::StateSpace(m) => &m.partition,
        }
    }

    /// The recorded description of the data the model was identified from, if any.
    pub fn data(&self) -> Option<&DataColumns> {
        match self {
            PwaModel::Arx(m) => m.data.as_ref(),
            PwaModel::StateSpace(m) => m.data.as_ref(),
        }
    }

    /// The model with its data description recorded (checked against p and q).
    pub fn with_data(self, data: DataColumns) -> Result<Self> {
        Ok(match self {
            PwaModel::Arx(m) => PwaModel::Arx(m.with_data(data)?),
            PwaModel::StateSpace(m) => PwaModel::StateSpace(m.with_data(data)?),
        })
    }

    /// The mode of every sample of `data` the model can classify: the region of each
    /// regressor (input/output form), or of the state estimated from the outputs with the
    /// recorded window (state-space form, [`PwaStateSpaceModel::estimate_states`]).
    pub fn classify(&self, data: &Dataset) -> Result<Classification> {
        match self {
            PwaModel::Arx(m) => m.classify(data),
            PwaModel::StateSpace(m) => {
                let e = m.estimate_states(data, None)?;
                Ok(Classification {
                    origin: e.origin,
                    modes: e.modes,
                })
            }
        }
    }

    /// One-step-ahead prediction from measured outputs, in either form
    /// ([`PwarxModel::predict_one_step`], [`PwaStateSpaceModel::predict_one_step`] with the
    /// recorded window).
    pub fn predict_one_step(&self, data: &Dataset) -> Result<OneStepPrediction> {
        match self {
            PwaModel::Arx(m) => m.predict_one_step(data),
            PwaModel::StateSpace(m) => m.predict_one_step(data, None),
        }
    }

    /// Number of inputs p.
    pub fn n_inputs(&self) -> usize {
        match self {
            PwaModel::Arx(m) => m.n_inputs,
            PwaModel::StateSpace(m) => m.n_inputs(),
        }
    }

    /// Number of outputs q.
    pub fn n_outputs(&self) -> usize {
        match self {
            PwaModel::Arx(m) => m.n_outputs,
            PwaModel::StateSpace(m) => m.n_outputs(),
        }
    }

    /// The model as pretty-printed JSON (with `format_version`). Floats round-trip exactly.
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(self).expect("a PwaModel always serializes")
    }

    /// Parses a model from JSON; rejects an unknown `format_version` with
    /// [`CoreError::UnsupportedFormatVersion`] and invalid content with [`CoreError::Json`].
    pub fn from_json_str(json: &str) -> Result<Self> {
        Self::parse(json, None)
    }

    fn parse(json: &str, file: Option<&Path>) -> Result<Self> {
        check_version(json, file)?;
        serde_json::from_str(json).map_err(|e| json_error(file, e))
    }

    /// Writes the model as JSON to `path`.
    pub fn save_json(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_json_string()).map_err(|source| CoreError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads a model from the JSON file `path`; errors name the file.
    pub fn load_json(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| CoreError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, Some(path))
    }
}

impl From<PwarxModel> for PwaModel {
    fn from(m: PwarxModel) -> Self {
        PwaModel::Arx(m)
    }
}

impl From<PwaStateSpaceModel> for PwaModel {
    fn from(m: PwaStateSpaceModel) -> Self {
        PwaModel::StateSpace(m)
    }
}
