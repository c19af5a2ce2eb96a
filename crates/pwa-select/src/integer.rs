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
        let mut out = vec![0.0; n * width];
        {
            let (best, second, sigma, selected) = (&st.best, &st.second, &st.sigma, &st.selected);
            src.pass(width, &mut out, |k, row, o| {
                if selected.binary_search(&k).is_ok() {
                    o.iter_mut().for_each(|x| *x = f64::INFINITY);
                    return;
                }
                o.iter_mut().for_each(|x| *x = 0.0);
                let mut base = 0.0;
                for j in 0..row.len() {
                    let l = row[j];
                    let with_best = l.min(best[j]);
                    base += with_best;
                    let a = sigma[j];
                    if a != crate::integer::OUTLIER {
                        o[1 + a] += l.min(second[j]) - with_best;
                    }
                }
                o[0] = base;
            });
        }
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
