//! Shared types for piecewise-affine (PWA) identification and hybrid-system control.
//!
//! pwa-core holds the vocabulary every other crate of the workspace speaks: sampled data
//! ([`Dataset`] of [`Trial`]s), the regressor r(t) of the input/output form (paper eq. 4),
//! affine submodels (eq. 1 and eq. 3), polyhedral partitions given as multi-class linear
//! classifiers ([`Partition`]), PWA models of both forms, CSV loading and JSON storage, and the
//! one error type [`CoreError`]. See `docs/pwa-core.md` for the conventions.
//!
//! ```
//! use ndarray::array;
//! use pwa_core::{ArxSubmodel, Dataset, Partition, PwarxModel, RegressorSpec, Trial};
//!
//! // One trial: 4 samples of one input and one output, sampled at 100 Hz.
//! let u = array![[1.0], [2.0], [3.0], [4.0]];
//! let y = array![[0.0], [0.5], [1.5], [2.0]];
//! let data = Dataset::new(vec![Trial::new(u, y, 0.01, None)?])?;
//!
//! // Regressors r(t) = [y(t-1); u(t)] (na = 1, nb = 0, nk = 0): rows t = 1, 2, 3.
//! let spec = RegressorSpec { na: 1, nb: 0, nk: 0 };
//! let reg = data.regressors(&spec)?;
//! assert_eq!(reg.matrix, array![[0.0, 2.0], [0.5, 3.0], [1.5, 4.0]]);
//! assert_eq!(reg.origin, vec![(0, 1), (0, 2), (0, 3)]);
//!
//! // A two-region partition of the regressor space: region 1 where y(t-1) > 1.
//! let part = Partition::new(array![[0.0, 0.0], [1.0, 0.0]], array![1.0, 0.0])?;
//! assert_eq!(part.region(reg.matrix.row(0)), 0);
//! assert_eq!(part.region(reg.matrix.row(2)), 1);
//!
//! // A PWARX model on it (theta rows: y(t-1), u(t), affine term); one-step prediction.
//! let model = PwarxModel::new(spec, 1, 1, vec![
//!     ArxSubmodel::new(array![[0.5], [0.0], [0.0]])?,
//!     ArxSubmodel::new(array![[1.0], [0.0], [-1.0]])?,
//! ], part)?;
//! let pred = model.predict_one_step(&data)?;
//! assert_eq!(pred.modes, vec![0, 0, 1]);
//! assert_eq!(pred.outputs, array![[0.0], [0.25], [0.5]]);
//! # Ok::<(), pwa_core::CoreError>(())
//! ```

pub mod dataset;
pub mod dense;
pub mod error;
pub mod estimate;
pub mod io;
pub mod model;
pub mod partition;
pub mod regressor;
pub mod submodel;

pub use dataset::{Dataset, Trial};
pub use error::{CoreError, Result, TrialSource};
pub use estimate::{StateEstimates, WindowObserver, min_window};
pub use io::{CsvSpec, NpyError, load_csv, load_csv_reader, load_matrix};
pub use model::{
    ArxSimulation, Classification, DataColumns, FORMAT_VERSION, OneStepPrediction, PartitionDomain,
    PwaModel, PwaStateSpaceModel, PwarxModel, SsSimulation,
};
pub use partition::Partition;
pub use regressor::{RegressorSpec, Regressors};
pub use submodel::{ArxSubmodel, StateSpaceSubmodel};
