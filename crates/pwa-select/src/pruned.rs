//! The pruned restricted LP's data: per observation, its cheapest active candidates (sorted by
//! loss) and a slack of unlimited capacity priced at the next loss (or `rho`).
//!
//! Keeping only `keep_t` candidates for observation `t` and letting it buy the rest of its unit
//! at `c_t` = its `(keep_t + 1)`-th cheapest loss (or `rho` if lower) is a relaxation of the
//! restricted LP whose optimal duals satisfy `v_t <= c_t <= L_kt` for every dropped pair, so they
//! stay feasible for the unpruned dual: a bound computed from `v` is valid either way, and tight
//! when no slack is in use. `keep_t` is per observation so that only the observations whose
//! slack is in use grow (see `crate::solve`).

use std::ops::Range;

use rayon::prelude::*;

/// Observations per parallel task (fixed: results do not depend on the number of threads).
const OBS_CHUNK: usize = 256;

/// Per-observation kept candidates, sorted by loss (ties by index), and slack cost.
pub(crate) struct Pruned {
    /// Observation `t` owns pairs `start[t]..start[t + 1]`.
    pub(crate) start: Vec<usize>,
    /// Candidate (index into the active set) of each pair.
    pub(crate) idx: Vec<u32>,
    /// Loss of each pair.
    pub(crate) loss: Vec<f64>,
    /// Slack cost per observation (`INFINITY` when none: then every active candidate is kept).
    pub(crate) slack: Vec<f64>,
}

/// One chunk of pruned observations: candidate indices, their losses, the number kept per
/// observation, and the slack cost per observation.
type ChunkPart = (Vec<u32>, Vec<f64>, Vec<usize>, Vec<f64>);

impl Pruned {
    /// Prunes the `a x t` row-major `rows` of the active candidates, keeping `keep[j]` (at
    /// least one) candidates for observation `j`; candidates at or above `rho` are never kept,
    /// since the slack costs at most `rho`.
    pub(crate) fn new(rows: &[f64], a: usize, t: usize, rho: Option<f64>, keep: &[usize]) -> Self {
        assert_eq!(rows.len(), a * t);
        assert_eq!(keep.len(), t);
        // Each chunk of observations is pruned on its own, then the chunks are concatenated in
        // order: the result does not depend on the number of threads.
        let parts: Vec<ChunkPart> = (0..t.div_ceil(OBS_CHUNK))
            .into_par_iter()
            .map(|c| {
                let (mut idx, mut loss, mut len, mut slack) =
                    (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                let mut order: Vec<usize> = Vec::with_capacity(a);
                for j in c * OBS_CHUNK..((c + 1) * OBS_CHUNK).min(t) {
                    let keep = keep[j].clamp(1, a.max(1));
                    order.clear();
                    order.extend((0..a).filter(|&k| rho.is_none_or(|r| rows[k * t + j] < r)));
                    let by_loss = |p: &usize, q: &usize| {
                        rows[p * t + j].total_cmp(&rows[q * t + j]).then(p.cmp(q))
                    };
                    let mut sl = rho.unwrap_or(f64::INFINITY);
                    if order.len() > keep {
                        // Only the `keep + 1` cheapest matter: partial selection, then sort.
                        order.select_nth_unstable_by(keep, by_loss);
                        sl = sl.min(rows[order[keep] * t + j]);
                        order.truncate(keep);
                    }
                    order.sort_by(by_loss);
                    len.push(order.len());
                    slack.push(sl);
                    for &k in order.iter() {
                        idx.push(k as u32);
                        loss.push(rows[k * t + j]);
                    }
                }
                (idx, loss, len, slack)
            })
            .collect();
        let mut p = Pruned {
            start: Vec::with_capacity(t + 1),
            idx: Vec::new(),
            loss: Vec::new(),
            slack: Vec::with_capacity(t),
        };
        p.start.push(0);
        for (idx, loss, len, slack) in parts {
            p.idx.extend_from_slice(&idx);
            p.loss.extend_from_slice(&loss);
            p.slack.extend_from_slice(&slack);
            for l in len {
                let last = *p.start.last().expect("non-empty");
                p.start.push(last + l);
            }
        }
        p
    }

    /// Number of observations.
    pub(crate) fn t(&self) -> usize {
        self.slack.len()
    }

    /// Number of kept pairs.
    pub(crate) fn pairs(&self) -> usize {
        self.idx.len()
    }

    /// The pairs of observation `j`.
    #[inline]
    pub(crate) fn range(&self, j: usize) -> Range<usize> {
        self.start[j]..self.start[j + 1]
    }

    /// `phi_j(y)` (the cost of serving observation `j`'s unit greedily from its kept candidates
    /// with capacities `y`, then from its slack) and the marginal cost `v_j`.
    #[inline]
    pub(crate) fn phi(&self, j: usize, y: &[f64]) -> (f64, f64) {
        let r = self.range(j);
        let (idx, loss) = (&self.idx[r.clone()], &self.loss[r]);
        let mut rem = 1.0f64;
        let mut cost = 0.0;
        for (&k, &l) in idx.iter().zip(loss) {
            let take = y[k as usize].min(rem);
            cost += take * l;
            rem -= take;
            if rem <= 0.0 {
                return (cost, l);
            }
        }
        let c = self.slack[j];
        if c.is_finite() {
            (cost + rem * c, c)
        } else {
            // No slack: every active candidate is kept and sum y >= 1 up to rounding.
            let l = loss.last().copied().unwrap_or(0.0);
            (cost + rem * l, l)
        }
    }

    /// Cheapest cost of observation `j` (the dual point `v = min`, value `sum_t min`).
    pub(crate) fn min_cost(&self, j: usize) -> f64 {
        let r = self.range(j);
        let l = if r.is_empty() {
            f64::INFINITY
        } else {
            self.loss[r.start]
        };
        l.min(self.slack[j])
    }
}

/// Random `a x t` row-major losses for the restricted-LP tests of `bundle` and `ipm`: family 0
/// continuous in `[0, 3)`, 1 drawn from `{0, 1, 4}` (ties, often a fractional optimum), 2 over
/// eight decades.
#[cfg(test)]
pub(crate) fn random_rows(seed: u64, family: u8, a: usize, t: usize) -> Vec<f64> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..a * t)
        .map(|_| match family {
            0 => rng.random::<f64>() * 3.0,
            1 => [0.0, 1.0, 4.0][rng.random_range(0..3)],
            _ => 10f64.powf(rng.random_range(-4.0..4.0)),
        })
        .collect()
}
