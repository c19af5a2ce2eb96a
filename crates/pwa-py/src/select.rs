//! `select`: `pwa_select::select` on a numpy loss matrix, borrowed without a copy.

use numpy::PyArray1;
use pwa_select::SelectConfig;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{index_array, json_to_py, lib, matrix, settings};

/// Solves the selection program for the loss matrix `loss` (N candidates x T observations,
/// float64, any memory layout: C and Fortran order are read in place) with the settings
/// `config_json` (a `SelectConfig` as JSON). Returns the library's `Selection` as a dict, with
/// `selected` and `assignment` as int64 arrays (`-1` marks an outlier). The GIL is released
/// during the solve.
#[pyfunction]
fn select<'py>(
    py: Python<'py>,
    loss: &Bound<'py, PyAny>,
    config_json: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let config: SelectConfig = settings(config_json, "selection settings")?;
    let loss = matrix(loss, "loss")?;
    let view = loss.as_array();
    let sel = py
        .detach(|| pwa_select::select(view, &config))
        .map_err(lib)?;
    // The certificate's scalars through serde; the two index vectors straight into numpy.
    let mut value = serde_json::to_value(&sel)
        .map_err(|e| PyValueError::new_err(format!("cannot convert the selection: {e}")))?;
    if let Some(o) = value.as_object_mut() {
        o.remove("selected");
        o.remove("assignment");
    }
    let out = json_to_py(py, &value)?.cast_into::<PyDict>()?;
    out.set_item("selected", index_array(py, &sel.selected))?;
    let assignment: Vec<i64> = sel
        .assignment
        .iter()
        .map(|a| a.map_or(-1, |i| i as i64))
        .collect();
    out.set_item("assignment", PyArray1::from_vec(py, assignment))?;
    Ok(out)
}

/// Registers this module's functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(select, m)?)?;
    Ok(())
}
