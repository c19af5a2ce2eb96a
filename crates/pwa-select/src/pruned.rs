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
        let mut p = Pruned::empty(t);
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

    /// No observation yet, room for `t`.
    fn empty(t: usize) -> Self {
        let mut start = Vec::with_capacity(t + 1);
        start.push(0);
        Pruned {
            start,
            idx: Vec::new(),
            loss: Vec::new(),
            slack: Vec::with_capacity(t),
        }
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

/// Every observation's active candidates sorted by loss (ties by index), kept across the rounds
/// of column generation: new candidates are merged in (`O(|A|)` per observation, no comparison
/// sort), and the pruned LP takes its first `keep_t` (the same lists as [`Pruned::new`]).
pub(crate) struct ActiveOrder {
    a: usize,
    /// Observation `j`'s candidates are `idx[j * a..(j + 1) * a]`.
    idx: Vec<u32>,
}

impl ActiveOrder {
    /// The order of the `a` candidates whose rows are `rows` (`a x t`, row-major).
    pub(crate) fn new(rows: &[f64], a: usize, t: usize) -> Self {
        let mut order = ActiveOrder {
            a: 0,
            idx: Vec::new(),
        };
        order.extend(rows, a, t);
        order
    }

    /// Merges candidates `self.a..a` (rows already appended to `rows`, `a x t`) into the order.
    pub(crate) fn extend(&mut self, rows: &[f64], a: usize, t: usize) {
        assert_eq!(rows.len(), a * t);
        let old = self.a;
        assert!(a >= old);
        let mut idx = vec![0u32; a * t];
        let chunk = OBS_CHUNK * a.max(1);
        idx.par_chunks_mut(chunk).enumerate().for_each(|(c, out)| {
            let mut fresh: Vec<u32> = Vec::with_capacity(a - old);
            for (jj, row) in out.chunks_mut(a.max(1)).enumerate() {
                let j = c * OBS_CHUNK + jj;
                let key = |k: u32| (rows[k as usize * t + j], k);
                let less = |p: u32, q: u32| {
                    let (lp, kp) = key(p);
                    let (lq, kq) = key(q);
                    lp.total_cmp(&lq).then(kp.cmp(&kq)).is_lt()
                };
                fresh.clear();
                fresh.extend(old as u32..a as u32);
                fresh.sort_by(|&p, &q| key(p).0.total_cmp(&key(q).0).then(p.cmp(&q)));
                let prev = &self.idx[j * old..(j + 1) * old];
                let (mut i, mut f) = (0, 0);
                for slot in row.iter_mut() {
                    let take_prev = f == fresh.len() || (i < prev.len() && less(prev[i], fresh[f]));
                    if take_prev {
                        *slot = prev[i];
                        i += 1;
                    } else {
                        *slot = fresh[f];
                        f += 1;
                    }
                }
            }
        });
        self.a = a;
        self.idx = idx;
    }

    /// Observation `j`'s candidates, cheapest first.
    #[inline]
    pub(crate) fn of(&self, j: usize) -> &[u32] {
        &self.idx[j * self.a..(j + 1) * self.a]
    }
}

impl Pruned {
    /// [`Pruned::new`] from the sorted lists of `order` (the same result, without sorting).
    pub(crate) fn from_order(
        rows: &[f64],
        a: usize,
        t: usize,
        rho: Option<f64>,
        keep: &[usize],
        order: &ActiveOrder,
    ) -> Self {
        assert_eq!(rows.len(), a * t);
        assert_eq!(keep.len(), t);
        assert_eq!(order.a, a);
        let mut p = Pruned::empty(t);
        for j in 0..t {
            let keep = keep[j].clamp(1, a.max(1));
            let mut sl = rho.unwrap_or(f64::INFINITY);
            for (kept, &k) in order.of(j).iter().enumerate() {
                let l = rows[k as usize * t + j];
                if rho.is_some_and(|r| l >= r) {
                    break;
                }
                if kept == keep {
                    sl = sl.min(l);
                    break;
                }
                p.idx.push(k);
                p.loss.push(l);
            }
            p.slack.push(sl);
            p.start.push(p.idx.len());
        }
        p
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The pruned LP built from the incrementally merged order (candidates added in batches,
        /// as column generation does) is the one [`Pruned::new`] sorts from scratch, ties
        /// included.
        #[test]
        fn from_order_equals_new(seed in 0u64..1_000_000, family in 0u8..3, a in 1usize..12,
                                 t in 1usize..600, keep in 1usize..6, with_rho in any::<bool>(),
                                 batch in 1usize..5) {
            let rows = random_rows(seed, family, a, t);
            let rho = with_rho.then_some(1.0);
            let keep: Vec<usize> = (0..t).map(|j| 1 + (j * 7 + keep) % 6).collect();
            let first = batch.min(a);
            let mut order = ActiveOrder::new(&rows[..first * t], first, t);
            let mut n = first;
            while n < a {
                n = (n + batch).min(a);
                order.extend(&rows[..n * t], n, t);
            }
            let p = Pruned::from_order(&rows, a, t, rho, &keep, &order);
            let q = Pruned::new(&rows, a, t, rho, &keep);
            prop_assert_eq!(&p.start, &q.start);
            prop_assert_eq!(&p.idx, &q.idx);
            prop_assert_eq!(&p.loss, &q.loss);
            prop_assert_eq!(&p.slack, &q.slack);
        }
    }
}
