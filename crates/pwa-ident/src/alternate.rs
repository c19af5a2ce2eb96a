//! The partition refinement shared by both model forms (PARC-style alternation, after
//! Bemporad's PARC): starting from a partition learned from the selection's assignment,
//! alternate
//!
//! 1. relabelling every sample by `loss_k / sigma^2 + gamma * penalty_k`, where `penalty_k` is
//!    how far the current partition puts the sample outside region k (`max_j score_j -
//!    score_k`, in SVM margins) and `sigma^2` the median loss of the samples under their
//!    current labels;
//! 2. refitting the submodels on their labels (a callback: the input/output form refits its
//!    thetas, the state-space form keeps its refitted modes), which gives new losses;
//! 3. re-learning the partition from the labels (multi-category SVM),
//!
//! keeping the iterate with the smallest model loss `sum_t loss_{region(x_t)}(t)` (every
//! sample predicted by the submodel of its region: what the model does), and stopping when
//! the labels no longer change or the model loss has not fallen for `patience` alternations.
//!
//! Why: eq. 9 labels near a boundary are decided by small loss differences (both submodels
//! fit there), and an SVM learning them places the boundary where the labels are half and
//! half, which need not be where the model loss is least. Samples deep inside a region keep
//! the region's label unless their loss says otherwise by more than gamma margins, samples
//! near a boundary follow their loss, and the partition follows the labels.

use ndarray::ArrayView2;
use pwa_core::Partition;
use pwa_partition::{SvmConfig, fit_partition_warm};

use crate::error::IdentError;

/// The refit callback of [`alternate`]: refits the submodels on the labels, returns the new
/// per-mode losses (None: unchanged).
pub(crate) type Refit<'a> = dyn FnMut(&[usize]) -> Result<Option<Vec<Vec<f64>>>, IdentError> + 'a;

/// Settings of [`alternate`].
pub(crate) struct AlternateSettings<'a> {
    pub gamma: f64,
    pub iterations: usize,
    pub patience: usize,
    pub svm: &'a SvmConfig,
}

/// The best iterate.
pub(crate) struct Alternated {
    pub partition: Partition,
    pub labels: Vec<usize>,
    pub training_misclassification: f64,
    pub iterations: usize,
}

/// Runs the alternation on samples `x` (rows) with per-mode losses `losses[k][row]`, sample
/// weights (0 = not learned from) and a start partition. `refit(labels)` refits the submodels
/// on the labels and returns the new losses. Returns None if no iterate lowered the model
/// loss of the start.
pub(crate) fn alternate(
    x: ArrayView2<f64>,
    mut losses: Vec<Vec<f64>>,
    weights: &[f64],
    mut partition: Partition,
    settings: &AlternateSettings<'_>,
    refit: &mut Refit<'_>,
) -> Result<Option<Alternated>, IdentError> {
    let s = losses.len();
    let rows = x.nrows();
    if rows == 0 || s < 2 {
        return Ok(None);
    }
    let model_loss = |p: &Partition, losses: &[Vec<f64>]| -> f64 {
        (0..rows)
            .filter(|&r| weights[r] > 0.0)
            .map(|r| losses[p.region(x.row(r))][r])
            .sum()
    };
    let mut best_loss = model_loss(&partition, &losses);
    let mut best = None;
    let mut stall = 0;
    let mut labels: Vec<usize> = (0..rows).map(|r| partition.region(x.row(r))).collect();
    for it in 1..=settings.iterations {
        let mut cur: Vec<f64> = (0..rows)
            .filter(|&r| weights[r] > 0.0)
            .map(|r| losses[labels[r]][r])
            .collect();
        if cur.is_empty() {
            return Ok(None);
        }
        cur.sort_by(f64::total_cmp);
        let sigma2 = cur[cur.len() / 2].max(f64::MIN_POSITIVE);
        let mut changed = 0;
        for r in 0..rows {
            let scores = partition.scores(x.row(r));
            let top = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut pick = (f64::INFINITY, labels[r]);
            for k in 0..s {
                let cost = losses[k][r] / sigma2 + settings.gamma * (top - scores[k]).max(0.0);
                if cost < pick.0 {
                    pick = (cost, k);
                }
            }
            if pick.1 != labels[r] {
                changed += 1;
                labels[r] = pick.1;
            }
        }
        if changed == 0 && it > 1 {
            // The labels are those the current submodels and partition were fitted on: the
            // refit and the SVM would fit the same again (the same optimum), so the iterate
            // would not lower the model loss and the loop would stop here anyway.
            break;
        }
        if let Some(new) = refit(&labels)? {
            losses = new;
        }
        // Warm start from the current partition: the same optimum, a smaller first working set
        // above pwa-partition's working-set threshold (unused below it).
        let fit = fit_partition_warm(x, &labels, Some(weights), s, settings.svm, &partition)?;
        partition = fit.partition;
        let l = model_loss(&partition, &losses);
        if l < best_loss * (1.0 - 1e-9) {
            best_loss = l;
            stall = 0;
            best = Some(Alternated {
                partition: partition.clone(),
                labels: labels.clone(),
                training_misclassification: fit.training_misclassification,
                iterations: it,
            });
        } else {
            stall += 1;
        }
        if changed == 0 || stall >= settings.patience {
            break;
        }
    }
    Ok(best)
}
