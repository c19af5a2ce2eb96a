//! The one place where Python values become library values and back: numpy arrays (checked
//! dtype, dimension and shape, borrowed without a copy), library errors (`ValueError` with the
//! library's message), and serde values (reports, selections) as Python dicts and lists.

use std::error::Error;

use numpy::{
    PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArray, PyUntypedArrayMethods, ToPyArray,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// A library error as a Python `ValueError`: its message and those of its sources, joined by
/// ": " as the command line prints them (a source whose text the message already contains is
/// not repeated).
pub fn value_error(err: &(dyn Error + 'static)) -> PyErr {
    let mut msg = err.to_string();
    let mut source = err.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !msg.contains(&text) {
            msg.push_str(": ");
            msg.push_str(&text);
        }
        source = s.source();
    }
    PyValueError::new_err(msg)
}

/// Maps any library error into a `PyErr` (for `?` through `.map_err(lib)`).
pub fn lib<E: Error + 'static>(err: E) -> PyErr {
    value_error(&err)
}

/// The numpy array behind `obj`, or a `TypeError` naming `name` and what was given.
fn untyped<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyUntypedArray>> {
    obj.cast::<PyUntypedArray>().cloned().map_err(|_| {
        let given = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into());
        PyTypeError::new_err(format!(
            "{name}: expected a numpy.ndarray of float64, got {given}"
        ))
    })
}

/// Checks that `arr` holds float64 (a `TypeError` naming the dtype otherwise).
fn check_f64(arr: &Bound<'_, PyUntypedArray>, name: &str) -> PyResult<()> {
    let dtype = arr.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<f64>(arr.py())) {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected dtype float64, got {dtype} (convert with .astype(numpy.float64))"
        )));
    }
    Ok(())
}

/// A 2-D float64 array, borrowed read-only in whatever layout it has (C, Fortran or strided):
/// no copy. `TypeError` for another type or dtype, `ValueError` for another dimension.
pub fn matrix<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArray2<'py, f64>> {
    let arr = untyped(obj, name)?;
    check_f64(&arr, name)?;
    if arr.ndim() != 2 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a 2-D array, got {} dimension(s) with shape {:?}",
            arr.ndim(),
            arr.shape()
        )));
    }
    Ok(arr.cast::<PyArray2<f64>>()?.readonly())
}

/// A 1-D float64 array, as [`matrix`].
pub fn vector<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArray1<'py, f64>> {
    let arr = untyped(obj, name)?;
    check_f64(&arr, name)?;
    if arr.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a 1-D array, got {} dimension(s) with shape {:?}",
            arr.ndim(),
            arr.shape()
        )));
    }
    Ok(arr.cast::<PyArray1<f64>>()?.readonly())
}

/// A 1-D float64 array copied into a `Vec`.
pub fn vec_of(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    Ok(vector(obj, name)?.as_array().to_vec())
}

/// Indices as a 1-D int64 numpy array.
pub fn index_array<'py>(py: Python<'py>, v: &[usize]) -> Bound<'py, PyArray1<i64>> {
    let data: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    PyArray1::from_vec(py, data)
}

/// `(trial, t)` pairs as an `(N, 2)` int64 numpy array.
pub fn origin_array<'py>(py: Python<'py>, v: &[(usize, usize)]) -> Bound<'py, PyArray2<i64>> {
    let a = ndarray::Array2::from_shape_fn((v.len(), 2), |(i, j)| {
        if j == 0 { v[i].0 as i64 } else { v[i].1 as i64 }
    });
    a.to_pyarray(py)
}

/// Rows of equal length as an `(N, n)` float64 array (`n` given for the empty case).
pub fn rows_array<'py>(py: Python<'py>, rows: &[Vec<f64>], n: usize) -> Bound<'py, PyArray2<f64>> {
    let a = ndarray::Array2::from_shape_fn((rows.len(), n), |(i, j)| rows[i][j]);
    a.to_pyarray(py)
}

/// A JSON value as Python objects: objects become dicts, arrays lists, numbers int or float.
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| json_to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// Any serializable library value (a report, a selection) as Python dicts and lists.
pub fn to_py<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let v = serde_json::to_value(value)
        .map_err(|e| PyValueError::new_err(format!("cannot convert the result: {e}")))?;
    json_to_py(py, &v)
}

/// Settings given as JSON text (built by the Python layer from keyword arguments) parsed into
/// the library's settings type; unknown or ill-typed fields are a `ValueError` naming them.
pub fn settings<T: serde::de::DeserializeOwned>(json: &str, what: &str) -> PyResult<T> {
    serde_json::from_str(json).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}
