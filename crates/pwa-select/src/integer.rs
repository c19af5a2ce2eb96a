//! Integer solutions: at most `s` candidates, greedy start and swap local search.

use crate::source::Source;

/// Marks an observation taken by the outlier candidate in `sigma`.
pub(crate) const OUTLIER: usize = usize::MAX;

/// An integer solution and, per observation, its best and second-best loss.
pub(crate) struct IntegerState {
    /// Selected candidates, sorted ascending.
    pub selected: Vec<usize>,
    /// Their rows, in the order of `selected` (`selected.len() * T`).
    rows: Vec<f64>,
    /// Per observation: least loss among the selected candidates and `rho`.
    best: Vec<f64>,
    /// Per observation: least loss once the candidate of `sigma` is removed.
    second: Vec<f64>,
    /// Per observation: index into `selected` of the best candidate, or [`OUTLIER`].
    pub sigma: Vec<usize>,
    /// `sum_t best_t`.
    pub cost: f64,
}

impl IntegerState {
    /// The solution with the given candidates (deduplicated and sorted here).
    pub(crate) fn new(src: &Source<'_>, mut selected: Vec<usize>, rho: Option<f64>) -> Self {
        selected.sort_unstable();
        selected.dedup();
        let t = src.t();
        let mut rows = vec![0.0; selected.len() * t];
        for (i, &k) in selected.iter().enumerate() {
            src.fetch_row(k, &mut rows[i * t..(i + 1) * t]);
        }
        let mut st = Self {
            selected,
            rows,
            best: vec![0.0; t],
            second: vec![0.0; t],
            sigma: vec![OUTLIER; t],
            cost: 0.0,
        };
        st.recompute(rho);
        st
    }

    fn recompute(&mut self, rho: Option<f64>) {
        let t = self.best.len();
        let m = self.selected.len();
        let base = rho.unwrap_or(f64::INFINITY);
        let mut cost = 0.0;
        for j in 0..t {
            let (mut b, mut s2, mut arg) = (base, f64::INFINITY, OUTLIER);
            for i in 0..m {
                let l = self.rows[i * t + j];
                if l < b {
                    s2 = b;
                    b = l;
                    arg = i;
                } else if l < s2 {
                    s2 = l;
                }
            }
            self.best[j] = b;
            // Removing the outlier candidate is impossible: its observations keep `best`.
            self.second[j] = if arg == OUTLIER { b } else { s2 };
            self.sigma[j] = arg;
            cost += b;
        }
        self.cost = cost;
    }

    /// Replaces `selected[remove]` by `add` (or appends `add` when `remove` is `None`).
    fn apply(&mut self, src: &Source<'_>, add: usize, remove: Option<usize>, rho: Option<f64>) {
        let mut sel = self.selected.clone();
        match remove {
            Some(i) => sel[i] = add,
            None => sel.push(add),
        }
        *self = Self::new(src, sel, rho);
    }

    /// Least loss of observation `j` (capped at `rho`) under this solution.
    pub(crate) fn cost_of(&self, j: usize) -> f64 {
        self.best[j]
    }

    /// Whether observation assignments are the eq. 9 assignment: index into `selected`.
    pub(crate) fn assignment(&self) -> Vec<Option<usize>> {
        self.sigma
            .iter()
            .map(|&a| (a != OUTLIER).then_some(a))
            .collect()
    }
}

/// Greedy start: adds, one pass each, the candidate that lowers the cost most, up to `s`
/// candidates or until no candidate lowers it.
pub(crate) fn greedy(
    src: &Source<'_>,
    s: usize,
    rho: Option<f64>,
    passes: &mut usize,
) -> IntegerState {
    let n = src.n();
    let mut st = IntegerState::new(src, Vec::new(), rho);
    let mut out = vec![0.0; n];
    while st.selected.len() < s.min(n) {
        let best = &st.best;
        src.row_sums(&mut out, |_| false, |l, j| l.min(best[j]));
        *passes += 1;
        let mut arg = None;
        let mut val = st.cost;
        for k in 0..n {
            if out[k] < val && st.selected.binary_search(&k).is_err() {
                val = out[k];
                arg = Some(k);
            }
        }
        match arg {
            Some(k) if st.cost.is_infinite() || val < st.cost - 1e-12 * st.cost.abs() => {
                st.apply(src, k, None, rho);
            }
            _ => break,
        }
    }
    st
}

/// Swap local search: each sweep is one pass that evaluates every move "add k" (if fewer than
/// `s` are selected) and "replace selected j by k"; the best improving move is applied.
pub(crate) fn local_search(
    src: &Source<'_>,
    mut st: IntegerState,
    s: usize,
    rho: Option<f64>,
    max_sweeps: usize,
    passes: &mut usize,
) -> IntegerState {
    let n = src.n();
    for _ in 0..max_sweeps {
        let m = st.selected.len();
        if m == 0 || m >= n {
            break;
        }
        let width = m + 1;
        let out = swap_costs(src, &st);
        *passes += 1;
        let threshold = st.cost - 1e-12 * st.cost.abs().max(1e-300);
        let mut best_move: Option<(f64, usize, Option<usize>)> = None;
        for k in 0..n {
            let o = &out[k * width..(k + 1) * width];
            if !o[0].is_finite() {
                continue;
            }
            let mut consider = |c: f64, rem: Option<usize>| {
                if c < threshold && best_move.is_none_or(|(bc, _, _)| c < bc) {
                    best_move = Some((c, k, rem));
                }
            };
            if m < s {
                consider(o[0], None);
            }
            for j in 0..m {
                consider(o[0] + o[1 + j], Some(j));
            }
        }
        match best_move {
            Some((_, k, rem)) => st.apply(src, k, rem, rho),
            None => break,
        }
    }
    st
}

/// Per candidate `k` (`m + 1` values, `m` the number selected): the cost of adding `k`
/// (`sum_t min(L_kt, best_t)`) and, per selected `j`, the change of replacing `j` by `k`
/// (`sum over t served by j of min(L_kt, second_t) - min(L_kt, best_t)`); `+inf` for the
/// selected candidates. Each sum is serial over `t` in order; four candidates are summed
/// together (independent chains; the same values, bit for bit, as one at a time).
fn swap_costs(src: &Source<'_>, st: &IntegerState) -> Vec<f64> {
    let (n, t) = (src.n(), src.t());
    let width = st.selected.len() + 1;
    let mut out = vec![0.0; n * width];
    let (best, second, sigma, selected) = (&st.best, &st.second, &st.sigma, &st.selected);
    src.pass_blocks(width, &mut out, |k0, block, outs| {
        let rows = outs.len() / width;
        let mut live = Vec::with_capacity(rows);
        for (r, o) in outs.chunks_mut(width).enumerate() {
            if selected.binary_search(&(k0 + r)).is_ok() {
                o.iter_mut().for_each(|x| *x = f64::INFINITY);
            } else {
                o.iter_mut().for_each(|x| *x = 0.0);
                live.push(r);
            }
        }
        let mut quads = live.chunks_exact(4);
        for q in &mut quads {
            let rs: [&[f64]; 4] = std::array::from_fn(|i| &block[q[i] * t..(q[i] + 1) * t]);
            let mut os: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; width]);
            let mut base = [0.0f64; 4];
            for j in 0..t {
                let (b, s2, a) = (best[j], second[j], sigma[j]);
                for i in 0..4 {
                    let l = rs[i][j];
                    let with_best = l.min(b);
                    base[i] += with_best;
                    if a != OUTLIER {
                        os[i][1 + a] += l.min(s2) - with_best;
                    }
                }
            }
            for i in 0..4 {
                let o = &mut outs[q[i] * width..(q[i] + 1) * width];
                o.copy_from_slice(&os[i]);
                o[0] = base[i];
            }
        }
        for &r in quads.remainder() {
            let row = &block[r * t..(r + 1) * t];
            let o = &mut outs[r * width..(r + 1) * width];
            let mut base = 0.0;
            for j in 0..t {
                let l = row[j];
                let with_best = l.min(best[j]);
                base += with_best;
                let a = sigma[j];
                if a != OUTLIER {
                    o[1 + a] += l.min(second[j]) - with_best;
                }
            }
            o[0] = base;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]

        /// `swap_costs` (four candidates at a time) gives, bit for bit, the serial sums of
        /// each candidate's add and replace costs, `+inf` for the selected.
        #[test]
        fn swap_costs_are_the_serial_sums(n in 2usize..40, t in 1usize..50, seed in 0u64..1000,
                                          s in 1usize..4, rho in any::<bool>()) {
            let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            let mut next = move || {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((x >> 11) as f64 / (1u64 << 53) as f64) * 10.0
            };
            let m = Array2::from_shape_fn((n, t), |_| next());
            let src = Source::Dense(m.view());
            let rho = rho.then_some(4.0);
            let sel: Vec<usize> = (0..s.min(n - 1)).map(|i| (i * 7 + seed as usize) % n).collect();
            let st = IntegerState::new(&src, sel, rho);
            let width = st.selected.len() + 1;
            let out = swap_costs(&src, &st);
            for k in 0..n {
                let o = &out[k * width..(k + 1) * width];
                if st.selected.binary_search(&k).is_ok() {
                    prop_assert!(o.iter().all(|v| *v == f64::INFINITY));
                    continue;
                }
                let mut want = vec![0.0; width];
                let mut base = 0.0;
                for j in 0..t {
                    let l = m[(k, j)];
                    let wb = l.min(st.best[j]);
                    base += wb;
                    if st.sigma[j] != OUTLIER {
                        want[1 + st.sigma[j]] += l.min(st.second[j]) - wb;
                    }
                }
                want[0] = base;
                for i in 0..width {
                    prop_assert_eq!(o[i].to_bits(), want[i].to_bits(), "candidate {} value {}", k, i);
                }
            }
        }
    }
}
