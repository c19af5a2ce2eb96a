//! Piecewise-affine identification: candidate submodels (local least squares, subspace
//! identification), loss matrices and the identification pipelines of the paper's Section 2.
//!
//! Input/output (PWARX) form: [`candidates`] (local least squares around regressors, exact
//! k-d tree neighbours, rank-revealing fits), [`loss`] (the `N x T` loss matrix, parallel and
//! deterministic), [`arx::identify`] (candidates -> losses -> selection -> assignment ->
//! partition -> refit) and [`baseline`] (local least squares + k-means, for comparison).
//! State-space form: [`subspace`] and [`ss`]. [`synth`] generates seeded PWA systems with
//! train/test splits and their truth, [`score`] scores a model against it (both used by the
//! tests and `cargo xtask bench-ident`). See `docs/pwarx.md` and `docs/subspace.md`.
//!
//! ```
//! use ndarray::Array2;
//! use pwa_core::{Dataset, PwaModel, RegressorSpec, Trial};
//! use pwa_ident::arx::{ArxConfig, identify};
//!
//! // Two modes switched by the sign of y(t-1): y(t) = +-0.5 y(t-1) + u(t) -+ 0.3.
//! let t_len = 60;
//! let u = Array2::from_shape_fn((t_len, 1), |(t, _)| ((t * 37) % 17) as f64 / 8.0 - 1.0);
//! let mut y = Array2::zeros((t_len, 1));
//! for t in 1..t_len {
//!     let p = y[[t - 1, 0]];
//!     y[[t, 0]] = if p < 0.0 { 0.5 * p + u[[t, 0]] + 0.3 } else { -0.5 * p + u[[t, 0]] - 0.3 };
//! }
//! let data = Dataset::new(vec![Trial::new(u, y, 1.0, None)?])?;
//! let (model, report) = identify(&data, &ArxConfig::new(RegressorSpec::new(1, 0, 0), 2))?;
//! assert_eq!(model.n_modes(), 2);
//! assert!(report.selection.lower_bound <= report.selection.integer_cost + 1e-12);
//! assert_eq!(report.counts.iter().sum::<usize>(), t_len - 1);
//! let PwaModel::Arx(model) = model else { unreachable!() };
//! // Noise-free data: the refit submodels are exact.
//! let th = model.submodels[model.mode(ndarray::array![-0.5, 0.0].view())].theta().to_owned();
//! assert!((th[[0, 0]] - 0.5).abs() < 1e-6 && (th[[2, 0]] - 0.3).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod alternate;
pub mod arx;
pub mod baseline;
pub mod candidates;
pub mod crossing;
pub mod error;
pub mod loss;
pub mod order;
mod priced;
pub mod score;
mod split;
pub mod ss;
mod ss_refit;
pub mod structure;
pub mod subspace;
pub mod synth;

pub use error::IdentError;
pub use ss::{SsConfig, SsReport, identify_ss};
pub use subspace::{SubspaceConfig, SubspaceFit, identify_segment};
