//! The entry points [`fit_partition`] and [`fit_partition_weighted`] and their result
//! [`SvmFit`].

use ndarray::{Array2, ArrayView2};
use pwa_core::Partition;
use serde::Serialize;

use crate::config::SvmConfig;
use crate::error::PartitionError;
use crate::qp::{Qp, QpSolution};
use crate::standardize::Standardization;

/// A fitted partition and how well it fits its training data.
#[derive(Clone, Debug, Serialize)]
pub struct SvmFit {
    /// The partition in the caller's coordinates: region `i = argmax_i (w_i . x + b_i)`, in the
    /// gauge `sum_i w_i = 0`, `sum_i b_i = 0`.
    pub partition: Partition,
    /// Fraction of training observations (all rows of `x`, whatever their weight) that the
    /// partition puts in a region other than their label.
    pub training_misclassification: f64,
    /// The rows counted in `training_misclassification`, increasing.
    pub misclassified: Vec<usize>,
    /// Number of observations with positive weight per label (length `n_regions`).
    pub region_counts: Vec<usize>,
    /// Labels without any observation of positive weight (their region avoids the data).
    pub empty_regions: Vec<usize>,
    /// Clarabel's status (`"Solved"` or `"AlmostSolved"`), or `"Trivial"` for one region.
    pub status: String,
    /// Whether the biases were polished: with the weights fixed, the least-norm biases among
    /// those with optimal hinge loss (stage 2, see `docs/partition.md`). `false` for one region
    /// when `SvmConfig::polish_biases` is off, or if stage 2 failed (then the stage-1 biases are kept).
    pub bias_polished: bool,
    /// Interior-point iterations of both stages (0 for one region).
    pub iterations: u32,
    /// Primal objective of the QP (in standardized coordinates when standardizing).
    pub objective: f64,
    /// Dual objective of the QP; `objective - dual_objective` is the duality gap.
    pub dual_objective: f64,
    /// Clarabel's primal residual.
    pub primal_residual: f64,
    /// Clarabel's dual residual.
    pub dual_residual: f64,
    /// Clarabel's solve time of both stages in seconds (set-up excluded).
    pub solve_time: f64,
    /// Solves of the working-set method (`SvmConfig::working_set_threshold`): stage-1 solves
    /// plus extra polish rounds; 0 when the QP was solved on all rows at once.
    pub working_set_rounds: usize,
    /// Rows in the QP that gave the answer: the final working set, or all rows of positive
    /// weight (0 for one region).
    pub working_set_rows: usize,
}

/// Fits a multi-category linear SVM to points `x` (T x d, one row per observation) with
/// labels in `0..n_regions`, and returns the partition `region = argmax_i (w_i . x + b_i)`.
///
/// Every observation has weight 1; see [`fit_partition_weighted`] and `docs/partition.md`.
///
/// # Errors
/// Invalid settings, `n_regions == 0`, a length mismatch, a label out of range, a non-finite
/// feature, no observations (for `n_regions >= 2`), or a solver failure; see [`PartitionError`].
pub fn fit_partition(
    x: ArrayView2<f64>,
    labels: &[usize],
    n_regions: usize,
    config: &SvmConfig,
) -> Result<SvmFit, PartitionError> {
    fit_impl(x, labels, None, n_regions, config).map(|(fit, _)| fit)
}

/// As [`fit_partition`], with a sample weight `weights[t] >= 0` per observation: the hinge
/// loss of row t costs `c * weights[t]` and the standardization is weighted, so an integer
/// weight acts exactly as repeating the row. Rows of weight 0 do not enter the fit (they are
/// still counted in the training misclassification).
///
/// # Errors
/// As [`fit_partition`], and [`PartitionError::InvalidWeight`] for a negative or non-finite
/// weight.
pub fn fit_partition_weighted(
    x: ArrayView2<f64>,
    labels: &[usize],
    weights: &[f64],
    n_regions: usize,
    config: &SvmConfig,
) -> Result<SvmFit, PartitionError> {
    fit_impl(x, labels, Some(weights), n_regions, config).map(|(fit, _)| fit)
}

/// As [`fit_partition_weighted`] (`weights = None`: every weight 1), warm-started from a
/// previous partition of the same points (for repeated fits on slowly changing labels): above
/// `SvmConfig::working_set_threshold` observations, the first working set is the rows the
/// previous partition puts within score margin 2 of another region or in another region than
/// their label (at most `SvmConfig::working_set_size` of them, evenly spread over those), plus a
/// quarter of `SvmConfig::working_set_size` evenly spaced rows. The answer
/// is the same optimum as without the warm start (the working set is only grown until it is
/// exact; see `docs/partition.md`); only the time differs. A `previous` partition of another
/// dimension or number of regions is ignored, and at or below the threshold it is not used.
///
/// # Errors
/// As [`fit_partition_weighted`].
pub fn fit_partition_warm(
    x: ArrayView2<f64>,
    labels: &[usize],
    weights: Option<&[f64]>,
    n_regions: usize,
    config: &SvmConfig,
    previous: &Partition,
) -> Result<SvmFit, PartitionError> {
    fit_impl_warm(x, labels, weights, n_regions, config, Some(previous)).map(|(fit, _)| fit)
}

/// Checks the user's data; returns nothing or the first problem found.
fn check_inputs(
    x: ArrayView2<f64>,
    labels: &[usize],
    weights: Option<&[f64]>,
    n_regions: usize,
) -> Result<(), PartitionError> {
    if n_regions == 0 {
        return Err(PartitionError::NoRegions);
    }
    let t_len = x.nrows();
    if labels.len() != t_len {
        return Err(PartitionError::LengthMismatch {
            parameter: "labels",
            expected: t_len,
            found: labels.len(),
        });
    }
    if let Some(w) = weights {
        if w.len() != t_len {
            return Err(PartitionError::LengthMismatch {
                parameter: "weights",
                expected: t_len,
                found: w.len(),
            });
        }
        if let Some((row, &value)) = w
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(PartitionError::InvalidWeight { row, value });
        }
    }
    if let Some((row, &label)) = labels.iter().enumerate().find(|(_, l)| **l >= n_regions) {
        return Err(PartitionError::LabelOutOfRange {
            row,
            label,
            n_regions,
        });
    }
    for ((row, column), &value) in x.indexed_iter() {
        if !value.is_finite() {
            return Err(PartitionError::NonFiniteFeature { row, column, value });
        }
    }
    Ok(())
}

/// The fit and, for tests, the raw QP solution in standardized coordinates with the
/// standardization and the rows that entered the QP.
pub(crate) fn fit_impl(
    x: ArrayView2<f64>,
    labels: &[usize],
    weights: Option<&[f64]>,
    n_regions: usize,
    config: &SvmConfig,
) -> Result<(SvmFit, Option<RawFit>), PartitionError> {
    fit_impl_warm(x, labels, weights, n_regions, config, None)
}

/// [`fit_impl`] with an optional previous partition to seed the working set.
pub(crate) fn fit_impl_warm(
    x: ArrayView2<f64>,
    labels: &[usize],
    weights: Option<&[f64]>,
    n_regions: usize,
    config: &SvmConfig,
    previous: Option<&Partition>,
) -> Result<(SvmFit, Option<RawFit>), PartitionError> {
    config.validate()?;
    check_inputs(x, labels, weights, n_regions)?;
    let (t_len, d) = x.dim();
    let weight = |t: usize| weights.map_or(1.0, |w| w[t]);
    let rows: Vec<usize> = (0..t_len).filter(|&t| weight(t) > 0.0).collect();
    let mut region_counts = vec![0usize; n_regions];
    for &t in &rows {
        region_counts[labels[t]] += 1;
    }
    let empty_regions: Vec<usize> = (0..n_regions).filter(|&i| region_counts[i] == 0).collect();

    if n_regions == 1 {
        let fit = SvmFit {
            partition: Partition::single(d),
            training_misclassification: 0.0,
            misclassified: Vec::new(),
            region_counts,
            empty_regions,
            status: "Trivial".to_string(),
            bias_polished: false,
            iterations: 0,
            objective: 0.0,
            dual_objective: 0.0,
            primal_residual: 0.0,
            dual_residual: 0.0,
            solve_time: 0.0,
            working_set_rounds: 0,
            working_set_rows: 0,
        };
        return Ok((fit, None));
    }
    if rows.is_empty() {
        return Err(PartitionError::NoData {
            reason: if t_len == 0 {
                "x has no rows"
            } else {
                "every sample weight is zero"
            },
        });
    }
    if let (0.0, Some(&region)) = (config.bias_regularization, empty_regions.first()) {
        return Err(PartitionError::EmptyRegion { region });
    }

    let row_weights: Vec<f64> = rows.iter().map(|&t| weight(t)).collect();
    let standardization = if config.standardize {
        Standardization::fit(x, &rows, &row_weights)
    } else {
        Standardization::identity(d)
    };
    let z = standardization.transform(x, &rows);
    let sub_labels: Vec<usize> = rows.iter().map(|&t| labels[t]).collect();
    let costs: Vec<f64> = row_weights.iter().map(|w| config.c * w).collect();
    let qp = Qp {
        z: z.view(),
        labels: &sub_labels,
        costs: &costs,
        n_regions,
        bias_regularization: config.bias_regularization,
        linear: None,
    };
    let sol = if rows.len() > config.working_set_threshold && config.working_set_size < rows.len() {
        let previous = previous.filter(|p| p.dim() == d && p.n_regions() == n_regions);
        let initial = match previous {
            Some(p) => warm_working_set(x, &rows, &sub_labels, p, config.working_set_size),
            None => initial_working_set(&sub_labels, n_regions, config.working_set_size),
        };
        qp.solve_working_set(
            &initial,
            config.max_iterations,
            config.tolerance,
            config.polish_biases,
        )?
    } else {
        qp.solve(
            config.max_iterations,
            config.tolerance,
            config.polish_biases,
        )?
    };
    let (w_user, b_user) = standardization.to_user(&sol.weights, &sol.biases);
    let partition = Partition::new(w_user, b_user)?;
    let misclassified: Vec<usize> = (0..t_len)
        .filter(|&t| partition.region(x.row(t)) != labels[t])
        .collect();
    let fit = SvmFit {
        partition,
        training_misclassification: if t_len == 0 {
            0.0
        } else {
            misclassified.len() as f64 / t_len as f64
        },
        misclassified,
        region_counts,
        empty_regions,
        status: format!("{:?}", sol.status),
        bias_polished: sol.bias_polished,
        iterations: sol.iterations,
        objective: sol.objective,
        dual_objective: sol.dual_objective,
        primal_residual: sol.primal_residual,
        dual_residual: sol.dual_residual,
        solve_time: sol.solve_time,
        working_set_rounds: sol.working_set_rounds,
        working_set_rows: sol.working_set_rows,
    };
    let raw = RawFit {
        solution: sol,
        z,
        labels: sub_labels,
        costs,
    };
    Ok((fit, Some(raw)))
}

/// The first working set of the large-T solve: `size` rows evenly spaced over the QP's rows,
/// plus the first row of every label that they miss (so no region of the working set is empty
/// unless it is empty in the data).
fn initial_working_set(labels: &[usize], n_regions: usize, size: usize) -> Vec<usize> {
    let n = labels.len();
    let size = size.clamp(1, n);
    let mut in_set = vec![false; n];
    for k in 0..size {
        in_set[k * n / size] = true;
    }
    let mut seen = vec![false; n_regions];
    for (t, &y) in labels.iter().enumerate() {
        seen[y] |= in_set[t];
    }
    for (t, &y) in labels.iter().enumerate() {
        if !seen[y] {
            seen[y] = true;
            in_set[t] = true;
        }
    }
    (0..n).filter(|&t| in_set[t]).collect()
}

/// The first working set from a previous partition: QP rows (`rows[r]` of `x`) whose score
/// margin `min_j (score_{y} - score_j)` under `previous` is below 2 (at most `size` of them,
/// evenly spread over those rows), plus `size / 4` evenly spaced rows and the first row of every
/// label they miss. The cap keeps a previous partition of another scale (a smaller `C`: smaller
/// weights, so most rows within margin 2) from seeding nearly every row.
pub(crate) fn warm_working_set(
    x: ArrayView2<f64>,
    rows: &[usize],
    labels: &[usize],
    previous: &Partition,
    size: usize,
) -> Vec<usize> {
    let mut in_set = vec![false; labels.len()];
    for k in initial_working_set(labels, previous.n_regions(), (size / 4).max(1)) {
        in_set[k] = true;
    }
    let near: Vec<usize> = (0..rows.len())
        .filter(|&r| {
            let scores = previous.scores(x.row(rows[r]));
            let y = labels[r];
            (0..scores.len()).any(|j| j != y && scores[y] - scores[j] < 2.0)
        })
        .collect();
    let keep = near.len().min(size);
    for k in 0..keep {
        in_set[near[k * near.len() / keep]] = true;
    }
    (0..labels.len()).filter(|&r| in_set[r]).collect()
}

/// The QP as solved (for KKT checks in tests).
#[derive(Clone, Debug)]
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) struct RawFit {
    /// The QP solution in standardized coordinates.
    pub solution: QpSolution,
    /// The standardized features of the rows that entered the QP.
    pub z: Array2<f64>,
    /// Their labels.
    pub labels: Vec<usize>,
    /// Their hinge costs `c * weight`.
    pub costs: Vec<f64>,
}
