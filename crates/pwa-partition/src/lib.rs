//! Multi-category linear SVM that turns an assignment of points to modes into a polyhedral
//! partition.
//!
//! After identification has assigned every observation (a regressor or a state-input vector
//! `x_t` in R^d) to a mode `y_t` in `0..s`, the domain is split into `s` polyhedral regions by a
//! multi-category linear classifier: region `i = argmax_i (w_i . x + b_i)`, a
//! [`pwa_core::Partition`]. [`fit_partition`] finds `(W, b)` by the Crammer-Singer soft-margin
//! SVM with biases, solved exactly as a sparse quadratic program by Clarabel:
//!
//! ```text
//! min  kappa/2 sum_i ||w_i||^2 + kappa eps/2 sum_i b_i^2 + C sum_t weight_t xi_t
//! s.t. (w_{y_t} - w_j) . z_t + b_{y_t} - b_j >= 1 - xi_t   for all t, j != y_t
//!      xi_t >= 0,   sum_i b_i = 0,                          kappa = s / (s - 1)
//! ```
//!
//! on standardized features `z_t`; the hyperplanes are returned in the caller's coordinates.
//! A second small QP then fixes the weights and picks the least-norm biases among those with
//! optimal hinge loss, so the answer is well determined even where the hinge loss is flat.
//! For `s = 2` this is exactly the binary soft-margin SVM `1/2 ||w||^2 + C sum xi` with
//! `w = w_0 - w_1`. `docs/partition.md` gives the derivation, the gauge, the defaults and the
//! behaviour on degenerate data (constant features, modes without observations, one region).
//!
//! ```
//! use ndarray::array;
//! use pwa_partition::{fit_partition, SvmConfig};
//!
//! // Two modes on the real line: mode 0 left of 1, mode 1 right of it.
//! let x = array![[0.0], [0.5], [0.8], [1.2], [1.5], [2.0]];
//! let labels = [0, 0, 0, 1, 1, 1];
//! let fit = fit_partition(x.view(), &labels, 2, &SvmConfig::default())?;
//! assert_eq!(fit.training_misclassification, 0.0);
//! // The boundary is the bisector of the two closest points of different modes: x = 1.
//! assert_eq!(fit.partition.region(array![0.95].view()), 0);
//! assert_eq!(fit.partition.region(array![1.05].view()), 1);
//! # Ok::<(), pwa_partition::PartitionError>(())
//! ```

mod config;
mod error;
mod fit;
mod qp;
mod standardize;

pub use config::SvmConfig;
pub use error::PartitionError;
pub use fit::{SvmFit, fit_partition, fit_partition_warm, fit_partition_weighted};

#[cfg(test)]
mod tests;
