//! Scores of an identified model against a known truth: misclassification under the best
//! matching of mode labels, relative eigenvalue error, Markov-parameter and parameter errors.
//! Used by the tests and by `cargo xtask bench-ident`.
//!
//! ```
//! use pwa_ident::score::{matching, misclassification};
//! // Estimated labels 1, 1, 0, None against truth 0, 0, 1, 1: labels swapped, one outlier.
//! let est = [Some(1), Some(1), Some(0), None];
//! let truth = [0, 0, 1, 1];
//! assert_eq!(misclassification(&est, &truth), 0.25);
//! assert_eq!(matching(&est, &truth), vec![Some(1), Some(0)]);
//! ```

use ndarray::{Array2, ArrayView2};
use pwa_core::StateSpaceSubmodel;

use crate::error::IdentError;
use crate::subspace::eigenvalues;

/// Whether two labellings of the same observations are equal up to the numbering of their
/// modes (a one-to-one map of labels; outliers, `None`, only match outliers). Two selections of
/// equal fits at different candidate indices number their modes differently.
pub fn same_labelling(a: &[Option<usize>], b: &[Option<usize>]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let mut ab: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    let mut ba: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    a.iter().zip(b).all(|(x, y)| match (x, y) {
        (None, None) => true,
        (Some(x), Some(y)) => {
            *ab.entry(*x).or_insert(*y) == *y && *ba.entry(*y).or_insert(*x) == *x
        }
        _ => false,
    })
}

/// The distinct true labels, sorted: column j of [`label_counts`] counts label `labels[j]`
/// (ranks, so that a label of any size allocates nothing up to it).
fn true_labels(truth: &[usize]) -> Vec<usize> {
    let mut labels = truth.to_vec();
    labels.sort_unstable();
    labels.dedup();
    labels
}

fn label_counts(est: &[Option<usize>], truth: &[usize], labels: &[usize]) -> Vec<Vec<usize>> {
    assert_eq!(est.len(), truth.len(), "labels of unequal length");
    let se = est.iter().flatten().max().map_or(0, |m| m + 1);
    let mut counts = vec![vec![0usize; labels.len()]; se];
    for (e, &t) in est.iter().zip(truth) {
        if let (Some(e), Ok(j)) = (e, labels.binary_search(&t)) {
            counts[*e][j] += 1;
        }
    }
    counts
}

/// The matching of estimated labels to true labels that agrees on the most observations
/// (exhaustive for up to 7 estimated labels, greedy beyond): entry i is the true label of
/// estimated label i, or `None` if it matches none (more estimated than true labels).
pub fn matching(est: &[Option<usize>], truth: &[usize]) -> Vec<Option<usize>> {
    let labels = true_labels(truth);
    let counts = label_counts(est, truth, &labels);
    let st = labels.len();
    let mut map = vec![None; counts.len()];
    // (Exhaustive search visits up to (st + 1)^se assignments.)
    if counts.len() <= 7 && st <= 8 {
        let mut cur = vec![None; counts.len()];
        let mut best = (0usize, map.clone());
        search(&counts, 0, &mut vec![false; st], &mut cur, 0, &mut best);
        map = best.1;
    } else {
        let mut used = vec![false; st];
        for (i, row) in counts.iter().enumerate() {
            if let Some((j, _)) = row
                .iter()
                .enumerate()
                .filter(|(j, _)| !used[*j])
                .max_by_key(|(_, c)| **c)
            {
                used[j] = true;
                map[i] = Some(j);
            }
        }
    }
    map.into_iter().map(|j| j.map(|j| labels[j])).collect()
}

fn search(
    counts: &[Vec<usize>],
    i: usize,
    used: &mut Vec<bool>,
    cur: &mut Vec<Option<usize>>,
    total: usize,
    best: &mut (usize, Vec<Option<usize>>),
) {
    if i == counts.len() {
        if total > best.0 || best.1.iter().all(Option::is_none) {
            *best = (total, cur.clone());
        }
        return;
    }
    cur[i] = None;
    search(counts, i + 1, used, cur, total, best);
    for j in 0..used.len() {
        if !used[j] {
            used[j] = true;
            cur[i] = Some(j);
            search(counts, i + 1, used, cur, total + counts[i][j], best);
            cur[i] = None;
            used[j] = false;
        }
    }
}

/// Share of observations whose estimated label (None = outlier, always wrong) differs from the
/// true label, under the best [`matching`]. 0 for no observation.
pub fn misclassification(est: &[Option<usize>], truth: &[usize]) -> f64 {
    if est.is_empty() {
        return 0.0;
    }
    let map = matching(est, truth);
    let right = est
        .iter()
        .zip(truth)
        .filter(|(e, t)| e.is_some_and(|e| map[e] == Some(**t)))
        .count();
    1.0 - right as f64 / est.len() as f64
}

/// Largest relative distance from an eigenvalue of the true A to the nearest eigenvalue of
/// the estimated A: `max_j min_k |lambda_k - mu_j| / |mu_j|` (basis invariant).
pub fn eigenvalue_error(est: ArrayView2<f64>, truth: ArrayView2<f64>) -> Result<f64, IdentError> {
    let e = eigenvalues(est)?;
    let t = eigenvalues(truth)?;
    Ok(t.iter()
        .map(|&(re, im)| {
            let d = e
                .iter()
                .map(|&(er, ei)| ((er - re).powi(2) + (ei - im).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            d / (re * re + im * im).sqrt().max(1e-300)
        })
        .fold(0.0, f64::max))
}

/// The Markov parameters `[D, C B, C A B, .., C A^(k-1) B]` side by side (q x p (k + 1)).
pub fn markov_parameters(s: &StateSpaceSubmodel, k: usize) -> Array2<f64> {
    let (p, q) = (s.n_inputs(), s.n_outputs());
    let mut out = Array2::zeros((q, p * (k + 1)));
    out.slice_axis_mut(ndarray::Axis(1), ndarray::Slice::from(0..p))
        .assign(&s.d);
    let mut cak = s.c.clone();
    for j in 0..k {
        let blk = cak.dot(&s.b);
        out.slice_axis_mut(
            ndarray::Axis(1),
            ndarray::Slice::from(p * (j + 1)..p * (j + 2)),
        )
        .assign(&blk);
        cak = cak.dot(&s.a);
    }
    out
}

/// Relative Frobenius error of the first `k + 1` Markov parameters ([`markov_parameters`]),
/// a basis-invariant parameter error: `|M_est - M_true|_F / |M_true|_F`.
pub fn markov_error(est: &StateSpaceSubmodel, truth: &StateSpaceSubmodel, k: usize) -> f64 {
    relative_error(
        markov_parameters(est, k).view(),
        markov_parameters(truth, k).view(),
    )
}

/// `|est - truth|_F / |truth|_F` (the absolute error when the truth is zero).
pub fn relative_error(est: ArrayView2<f64>, truth: ArrayView2<f64>) -> f64 {
    let num = (&est - &truth).iter().map(|v| v * v).sum::<f64>().sqrt();
    let den = truth.iter().map(|v| v * v).sum::<f64>().sqrt();
    if den > 0.0 { num / den } else { num }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Labels of any size are matched by rank (no allocation up to the largest), and the
    /// matching names the labels themselves.
    #[test]
    fn huge_true_labels_are_matched_by_rank() {
        let est = [Some(0), Some(0), Some(1), Some(1), Some(1)];
        let truth = [usize::MAX, usize::MAX, 1_000_000_000, 1_000_000_000, 7];
        assert_eq!(
            matching(&est, &truth),
            vec![Some(usize::MAX), Some(1_000_000_000)]
        );
        assert_eq!(misclassification(&est, &truth), 1.0 - 4.0 / 5.0);
    }
}
