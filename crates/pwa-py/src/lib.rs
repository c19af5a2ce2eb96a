//! `hybrid_pwa._native`: the extension module of the Python package `hybrid_pwa` (PyO3, the
//! stable ABI for CPython >= 3.9, built by maturin from `crates/pwa-py/pyproject.toml`).
//!
//! The binding is thin: every function converts numpy arrays and keyword settings into the
//! library's types (arrays are borrowed without a copy where the library takes views), calls
//! one library function with the GIL released, and converts the result back. Library errors
//! become `ValueError` with the library's message; a wrong type or dtype is a `TypeError`.
//! Settings travel as JSON of the library's own settings types (`ArxConfig`, `SsConfig`,
//! `SelectConfig`, `CsvSpec`), so a field the library adds is available from Python at once.
//! The scikit-learn estimators, the stubs and the docstrings live in
//! `crates/pwa-py/python/hybrid_pwa`; `docs/python.md` is the user's guide.
//!
//! - [`model`]: `Model` (a `pwa_core::PwaModel`: JSON shared with the command line, parameters,
//!   one-step prediction, classification and state estimates from measured outputs (the calls of
//!   `pwa predict` and `pwa classify`), simulation, pickling).
//! - [`ident`]: `identify_arx`, `identify_ss`, `load_csv`.
//! - [`select`]: `select` on any loss matrix.
//! - [`control`]: `HybridSystem` (the continuous-time form of a state-space model) and
//!   `ControlProblem` (final-cost and tracking problems, gradients, bounded L-BFGS).
//!
//! From Python (this crate has no Rust tests: its tests are `python/tests`, run by pytest):
//!
//! ```text
//! >>> import numpy as np, hybrid_pwa
//! >>> loss = np.array([[0.0, 0.1, 5.0, 5.0], [1.0, 1.0, 1.0, 1.0], [5.0, 5.0, 0.2, 0.0]])
//! >>> sel = hybrid_pwa.select(loss, 2)
//! >>> sel.selected.tolist(), sel.assignment.tolist(), round(sel.integer_cost, 12)
//! ([0, 2], [0, 0, 1, 1], 0.3)
//! ```

use pyo3::prelude::*;

pub mod control;
pub mod convert;
pub mod ident;
pub mod model;
pub mod select;

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("FORMAT_VERSION", pwa_core::FORMAT_VERSION)?;
    model::register(m)?;
    ident::register(m)?;
    select::register(m)?;
    control::register(m)?;
    Ok(())
}
