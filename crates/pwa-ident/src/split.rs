//! Regions that share a submodel: splitting a mode's observations into convex pieces before
//! the partition ([`crate::arx::ArxConfig::max_region_splits`], `docs/pwarx.md`).
//!
//! The partition of eq. 2 gives each mode one convex region. When one submodel explains the
//! observations of two regions that no convex set holds together (`y = u + 2` on both sides of
//! a middle piece `y = -u`: three regions, two distinct submodels), the SVM cannot separate
//! them and misclassifies a whole piece. Here, while the fitted partition misclassifies more
//! than [`SPLIT_THRESHOLD`] of the observations, each mode in turn (the most misclassified
//! first) has its observations divided by 2-means (in standardized regressor coordinates) and
//! the partition is fitted again with one region more; the first split that at least halves the
//! training misclassification (and lowers it by at least one point) is kept, provided another
//! mode's observations lie between the two pieces (the nearest observation to a point on the
//! segment between their centroids belongs to another mode) and the mode's submodel explains
//! both pieces alike: the median loss of each piece under it is at
//! most [`PIECE_LOSS_RATIO`] times the other's (a cluster of rows whose regressors hold gross
//! outliers is far away and badly explained, and is not a region of the same dynamics). The new
//! region's submodel starts as a copy of its parent's and is refitted on its own piece.

use ndarray::ArrayView2;
use pwa_partition::{SvmConfig, fit_partition};

use crate::error::IdentError;

/// Splits are tried while the partition's training misclassification exceeds this fraction.
pub const SPLIT_THRESHOLD: f64 = 0.05;

/// A split is kept only if neither piece's median loss under the mode's submodel exceeds this
/// multiple of the other's.
pub const PIECE_LOSS_RATIO: f64 = 4.0;

/// The result of [`split_regions`].
pub(crate) struct Split {
    /// Label of each row, in `0..parent.len()`.
    pub labels: Vec<usize>,
    /// For each final label, the label (in the caller's numbering) it was split from; the
    /// identity for labels that were not split.
    pub parent: Vec<usize>,
}

/// Splits modes into convex pieces (module docs), at most `max_splits` times. `x` holds the
/// rows to partition, `labels` their modes in `0..s`, `loss` each row's loss under its mode's
/// submodel, `min_points` the fewest observations a piece needs (to refit its submodel).
/// Returns `None` when no split was kept.
pub(crate) fn split_regions(
    x: ArrayView2<f64>,
    labels: &[usize],
    loss: &[f64],
    s: usize,
    svm: &SvmConfig,
    max_splits: usize,
    min_points: usize,
) -> Result<Option<Split>, IdentError> {
    if max_splits == 0 || s < 2 || x.nrows() == 0 {
        return Ok(None);
    }
    let mut labels = labels.to_vec();
    let mut parent: Vec<usize> = (0..s).collect();
    let fit = fit_partition(x, &labels, s, svm)?;
    let (mut mis, mut wrong) = (fit.training_misclassification, fit.misclassified);
    let scale = crate::candidates::column_scales(x);
    let mut kept_any = false;
    'splits: for _ in 0..max_splits {
        if mis <= SPLIT_THRESHOLD {
            break;
        }
        let k = parent.len();
        // Every mode is tried, those whose observations are misclassified most first, then the
        // larger (a mode whose two pieces straddle another's region can also be the one the
        // SVM keeps whole, misclassifying the region between them instead).
        let mut count = vec![0usize; k];
        let mut bad = vec![0usize; k];
        for &l in &labels {
            count[l] += 1;
        }
        for &r in &wrong {
            bad[labels[r]] += 1;
        }
        let mut order: Vec<usize> = (0..k).filter(|&j| count[j] >= 2 * min_points).collect();
        order.sort_by(|&a, &b| {
            let fa = bad[a] as f64 / count[a] as f64;
            let fb = bad[b] as f64 / count[b] as f64;
            fb.total_cmp(&fa)
                .then(count[b].cmp(&count[a]))
                .then(a.cmp(&b))
        });
        for j in order {
            let rows: Vec<usize> = (0..labels.len()).filter(|&r| labels[r] == j).collect();
            let Some(second) = two_means(x, &rows, &scale) else {
                continue;
            };
            let n_second = second.iter().filter(|&&b| b).count();
            if n_second < min_points || rows.len() - n_second < min_points {
                continue;
            }
            let piece_median = |second_piece: bool| {
                median(
                    rows.iter()
                        .zip(&second)
                        .filter(|(_, b)| **b == second_piece)
                        .map(|(&r, _)| loss[r])
                        .collect(),
                )
            };
            let (la, lb) = (piece_median(false), piece_median(true));
            if !(la <= PIECE_LOSS_RATIO * lb && lb <= PIECE_LOSS_RATIO * la) {
                continue;
            }
            if !another_mode_between(x, &labels, &rows, &second, &scale, j) {
                continue;
            }
            let mut trial = labels.clone();
            for (&r, &b) in rows.iter().zip(&second) {
                if b {
                    trial[r] = k;
                }
            }
            let fit = fit_partition(x, &trial, k + 1, svm)?;
            let new = fit.training_misclassification;
            if new <= 0.5 * mis && mis - new >= 0.01 {
                labels = trial;
                parent.push(parent[j]);
                mis = new;
                wrong = fit.misclassified;
                kept_any = true;
                continue 'splits;
            }
        }
        break;
    }
    Ok(kept_any.then_some(Split { labels, parent }))
}

/// Whether another mode's observations lie between the two pieces: of 9 points evenly spaced
/// strictly between the pieces' centroids (standardized coordinates), one has as its nearest
/// observation one of another mode than `mode`. This is what makes a mode non-convex; a mode
/// whose pieces touch is one convex region and is not split.
fn another_mode_between(
    x: ArrayView2<f64>,
    labels: &[usize],
    rows: &[usize],
    second: &[bool],
    scale: &[f64],
    mode: usize,
) -> bool {
    let d = x.ncols();
    let centroid = |which: bool| {
        let members: Vec<usize> = rows
            .iter()
            .zip(second)
            .filter(|(_, s)| **s == which)
            .map(|(&r, _)| r)
            .collect();
        (0..d)
            .map(|c| {
                members.iter().map(|&r| x[[r, c]] / scale[c]).sum::<f64>() / members.len() as f64
            })
            .collect::<Vec<f64>>()
    };
    let (a, b) = (centroid(false), centroid(true));
    (1..10).any(|k| {
        let f = k as f64 / 10.0;
        let p: Vec<f64> = (0..d).map(|c| a[c] + f * (b[c] - a[c])).collect();
        let nearest = (0..x.nrows()).min_by(|&r, &q| {
            let dist = |r: usize| {
                (0..d)
                    .map(|c| (x[[r, c]] / scale[c] - p[c]).powi(2))
                    .sum::<f64>()
            };
            dist(r).total_cmp(&dist(q))
        });
        nearest.is_some_and(|r| labels[r] != mode)
    })
}

/// The median of `v` (NaN for an empty `v`).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// 2-means of the rows `rows` of `x` (columns divided by `scale`), deterministic: the first
/// centre is the row farthest from the rows' mean, the second the row farthest from the first;
/// then Lloyd's iterations until the labels stop changing (at most 50). Returns, per row,
/// whether it belongs to the second cluster, or `None` when the rows are fewer than two or all
/// equal.
fn two_means(x: ArrayView2<f64>, rows: &[usize], scale: &[f64]) -> Option<Vec<bool>> {
    if rows.len() < 2 {
        return None;
    }
    let d = x.ncols();
    let z = |r: usize, c: usize| x[[r, c]] / scale[c];
    let dist = |r: usize, p: &[f64]| (0..d).map(|c| (z(r, c) - p[c]).powi(2)).sum::<f64>();
    let mut mean = vec![0.0; d];
    for &r in rows {
        for (c, m) in mean.iter_mut().enumerate() {
            *m += z(r, c) / rows.len() as f64;
        }
    }
    let farthest = |p: &[f64]| {
        rows.iter()
            .copied()
            .max_by(|&a, &b| dist(a, p).total_cmp(&dist(b, p)).then(b.cmp(&a)))
    };
    let a = farthest(&mean)?;
    let pa: Vec<f64> = (0..d).map(|c| z(a, c)).collect();
    let b = farthest(&pa)?;
    let mut centres = [pa, (0..d).map(|c| z(b, c)).collect::<Vec<f64>>()];
    if dist(b, &centres[0]) == 0.0 {
        return None;
    }
    let mut second = vec![false; rows.len()];
    for iteration in 0..50 {
        let mut changed = false;
        for (i, &r) in rows.iter().enumerate() {
            let s = dist(r, &centres[1]) < dist(r, &centres[0]);
            changed |= s != second[i];
            second[i] = s;
        }
        if !changed && iteration > 0 {
            break;
        }
        for (which, centre) in centres.iter_mut().enumerate() {
            let members: Vec<usize> = rows
                .iter()
                .zip(&second)
                .filter(|(_, s)| **s == (which == 1))
                .map(|(&r, _)| r)
                .collect();
            if members.is_empty() {
                return None;
            }
            for (c, v) in centre.iter_mut().enumerate() {
                *v = members.iter().map(|&r| z(r, c)).sum::<f64>() / members.len() as f64;
            }
        }
    }
    Some(second)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn two_means_separates_two_intervals() {
        let x = Array2::from_shape_fn((20, 1), |(i, _)| {
            if i < 10 {
                -3.0 + 0.1 * i as f64
            } else {
                2.0 + 0.1 * i as f64
            }
        });
        let rows: Vec<usize> = (0..20).collect();
        let second =
            two_means(x.view(), &rows, &crate::candidates::column_scales(x.view())).unwrap();
        assert!((0..10).all(|i| second[i] != second[10]));
        assert!((0..10).all(|i| second[i] == second[0]));
        assert!((10..20).all(|i| second[i] == second[10]));
    }

    #[test]
    fn equal_rows_are_not_split() {
        let x = Array2::from_elem((5, 2), 1.5);
        let rows: Vec<usize> = (0..5).collect();
        assert!(two_means(x.view(), &rows, &crate::candidates::column_scales(x.view())).is_none());
    }
}
