//! Identification and data: `identify_arx`, `identify_ss` (the pipelines of `pwa-ident`, the
//! same calls `pwa identify` makes) and `load_csv` (`pwa_core::load_csv`).

use std::path::PathBuf;

use numpy::ToPyArray;
use pwa_core::{CsvSpec, DataColumns, PwaModel};
use pwa_ident::arx::ArxConfig;
use pwa_ident::ss::SsConfig;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::convert::{index_array, lib, settings, to_py};
use crate::model::{Model, dataset};

/// Ground-truth modes per trial (evaluation only): `None`, or per trial a list or `None`.
type TrueModes = Option<Vec<Option<Vec<usize>>>>;

/// The data's column names as `pwa identify` records them in the model (`DataColumns` without
/// `dt`, which is the dataset's): `{"inputs": [..], "outputs": [..], "trial": .., "time": ..}`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Columns {
    inputs: Vec<String>,
    outputs: Vec<String>,
    #[serde(default)]
    trial: Option<String>,
    #[serde(default)]
    time: Option<String>,
}

impl Columns {
    /// The library's description with the sample period `dt`.
    pub fn with_dt(self, dt: f64) -> DataColumns {
        DataColumns {
            inputs: self.inputs,
            outputs: self.outputs,
            trial: self.trial,
            time: self.time,
            dt,
        }
    }
}

/// The shared path of both pipelines: settings from JSON, the dataset, the pipeline with the
/// GIL released, the column names recorded (as `pwa identify` does) when given,
/// `(Model, report as a dict)`.
fn run_pipeline<'py, C, R>(
    py: Python<'py>,
    (inputs, outputs, dt, modes): (
        Vec<Bound<'py, PyAny>>,
        Vec<Bound<'py, PyAny>>,
        f64,
        TrueModes,
    ),
    config_json: &str,
    columns_json: Option<&str>,
    what: &str,
    pipeline: impl FnOnce(&pwa_core::Dataset, &C) -> Result<(PwaModel, R), pwa_ident::IdentError> + Send,
) -> PyResult<Bound<'py, PyTuple>>
where
    C: serde::de::DeserializeOwned + Sync,
    R: serde::Serialize + Send,
{
    let config: C = settings(config_json, what)?;
    let columns: Option<Columns> = columns_json
        .map(|c| settings(c, "column names"))
        .transpose()?;
    let data = dataset(&inputs, &outputs, dt, modes)?;
    let (model, report) = py.detach(|| pipeline(&data, &config)).map_err(lib)?;
    let model = match columns {
        Some(c) => model.with_data(c.with_dt(data.dt())).map_err(lib)?,
        None => model,
    };
    (Model { inner: model }, to_py(py, &report)?).into_pyobject(py)
}

/// Identifies a PWARX model: `pwa_ident::arx::identify` on the trials (lists of `inputs` (T x
/// p) and `outputs` (T x q) float64 arrays, sample period `dt`, optional ground-truth `modes`)
/// with the settings `config_json` (an `ArxConfig` as JSON; missing fields take the library's
/// defaults). `columns_json` (the data's column names, see [`Columns`]) is recorded in the
/// model as `pwa identify` records its options. Returns `(Model, report)`, the report being the
/// library's `ArxReport` as a dict. The GIL is released during the identification.
#[pyfunction]
#[pyo3(signature = (inputs, outputs, dt, config_json, modes=None, columns_json=None))]
fn identify_arx<'py>(
    py: Python<'py>,
    inputs: Vec<Bound<'py, PyAny>>,
    outputs: Vec<Bound<'py, PyAny>>,
    dt: f64,
    config_json: &str,
    modes: TrueModes,
    columns_json: Option<&str>,
) -> PyResult<Bound<'py, PyTuple>> {
    let data = (inputs, outputs, dt, modes);
    run_pipeline(
        py,
        data,
        config_json,
        columns_json,
        "PWARX settings",
        |d, c: &ArxConfig| pwa_ident::arx::identify(d, c),
    )
}

/// Identifies a state-space PWA model: `pwa_ident::ss::identify_ss` with the settings
/// `config_json` (an `SsConfig` as JSON). Returns `(Model, report)` as [`identify_arx`].
#[pyfunction]
#[pyo3(signature = (inputs, outputs, dt, config_json, modes=None, columns_json=None))]
fn identify_ss<'py>(
    py: Python<'py>,
    inputs: Vec<Bound<'py, PyAny>>,
    outputs: Vec<Bound<'py, PyAny>>,
    dt: f64,
    config_json: &str,
    modes: TrueModes,
    columns_json: Option<&str>,
) -> PyResult<Bound<'py, PyTuple>> {
    let data = (inputs, outputs, dt, modes);
    run_pipeline(
        py,
        data,
        config_json,
        columns_json,
        "state-space settings",
        |d, c: &SsConfig| {
            pwa_ident::ss::identify_ss(d, c).map(|(m, r)| (PwaModel::StateSpace(m), r))
        },
    )
}

/// Reads trials from a CSV file as `pwa identify` does (`pwa_core::load_csv`; `spec_json` is a
/// `CsvSpec` as JSON). Returns a dict: `inputs` and `outputs` (lists of arrays, one per
/// trial), `modes` (list of int arrays or None per trial), `dt` and `columns` (the column names
/// of `spec_json`, as the estimators' `fit` records them: `inputs`, `outputs`, `trial`, `time`).
#[pyfunction]
fn load_csv<'py>(py: Python<'py>, path: PathBuf, spec_json: &str) -> PyResult<Bound<'py, PyDict>> {
    let spec: CsvSpec = settings(spec_json, "CSV settings")?;
    let data = py
        .detach(|| pwa_core::load_csv(&path, &spec))
        .map_err(lib)?;
    let out = PyDict::new(py);
    let (us, ys, ms) = (PyList::empty(py), PyList::empty(py), PyList::empty(py));
    for t in data.trials() {
        us.append(t.u().to_pyarray(py))?;
        ys.append(t.y().to_pyarray(py))?;
        match t.modes() {
            Some(m) => ms.append(index_array(py, m))?,
            None => ms.append(py.None())?,
        }
    }
    out.set_item("inputs", us)?;
    out.set_item("outputs", ys)?;
    out.set_item("modes", ms)?;
    out.set_item("dt", data.dt())?;
    let cols = PyDict::new(py);
    cols.set_item("inputs", &spec.inputs)?;
    cols.set_item("outputs", &spec.outputs)?;
    cols.set_item("trial", &spec.trial)?;
    cols.set_item("time", &spec.time)?;
    out.set_item("columns", cols)?;
    Ok(out)
}

/// Registers this module's functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(identify_arx, m)?)?;
    m.add_function(wrap_pyfunction!(identify_ss, m)?)?;
    m.add_function(wrap_pyfunction!(load_csv, m)?)?;
    Ok(())
}
