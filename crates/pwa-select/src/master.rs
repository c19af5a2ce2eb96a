//! The master LP of the cutting planes (`bundle.rs`), solved by a dual simplex method in
//! working-set form and warm-started from cut to cut.
//!
//! ```text
//! min theta  over x = (y, theta)   s.t.  g_i . y - theta <= r_i   (cuts),   theta >= lb,
//!                                        0 <= y_k <= 1,   1 <= sum_k y_k <= s.
//! ```
//!
//! With `n = a + 1` variables, a vertex is a *working set* `W` of `n` constraints with
//! nonsingular rows `A_W`; the method keeps `M = A_W^{-1}` dense (its columns are the edge
//! directions), the vertex `x = M b_W` and the multipliers `lam = -M' c >= 0` of `c + A_W' lam =
//! 0` (dual feasibility). An iteration picks the most violated constraint `r` (distance from `x`,
//! i.e. violation over row norm), computes `u = M' a_r`, and lets `r` enter with multiplier
//! `t = min_{u_i > 0} lam_i / u_i` (Harris' two-pass ratio test, largest pivot among near ties),
//! which keeps `lam >= 0`; the constraint `p` at the minimum leaves. `M` is updated by a rank-one
//! formula in `O(n^2)`, and re-inverted from `A_W` (Gauss-Jordan with partial pivoting, `O(n^3)`)
//! every [`REFACTOR`] pivots. A new cut keeps the old vertex dual feasible, so each
//! cut costs a few pivots instead of a solve from scratch.
//!
//! Failures (a singular working set, no pivot, the pivot limit) are reported as `Err` and the
//! caller falls back to Clarabel; the certificate never depends on this solver being right
//! (`docs/selection.md`).

/// Pivots between two re-inversions of the working-set matrix.
const REFACTOR: usize = 200;

/// Relative feasibility tolerance of a constraint (against the magnitudes of its terms).
pub(crate) const FEAS_TOL: f64 = 1e-12;

/// One constraint of the master LP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Con {
    /// `g_i . y - theta <= r_i`.
    Cut(usize),
    /// `-y_k <= 0`.
    Lower(usize),
    /// `y_k <= 1`.
    Upper(usize),
    /// `sum y <= s`.
    BudgetHi,
    /// `-sum y <= -1`.
    BudgetLo,
    /// `-theta <= -lb`.
    Theta,
}

/// Why the dual simplex gave up (the caller falls back to another solver).
#[derive(Debug)]
pub(crate) enum MasterFailure {
    /// The working-set matrix is singular to working precision.
    Singular,
    /// Re-inverting showed multipliers well below zero (the updates drifted).
    DualInfeasible,
    /// No constraint can leave: the master LP looks infeasible.
    NoPivot,
    /// The pivot limit was reached.
    PivotLimit,
}

/// The master LP and its current vertex; see the module documentation.
pub(crate) struct Master {
    a: usize,
    s: f64,
    lb: f64,
    /// Cut gradients, row-major `cuts x a`.
    g: Vec<f64>,
    rhs: Vec<f64>,
    /// Euclidean norm of each cut row `(g_i, -1)`.
    norm: Vec<f64>,
    work: Vec<Con>,
    /// `M'` row-major: row `i` is column `i` of `M = A_W^{-1}` (`A_W M e_i = e_i`).
    mt: Vec<f64>,
    x: Vec<f64>,
    lam: Vec<f64>,
    since_refactor: usize,
    /// Scratch of [`Master::most_violated`]: which cuts, then lower and upper bounds, are in `W`.
    marks: Vec<bool>,
}

impl Master {
    /// The master without cuts, at the vertex `y = 0`, `theta = lb` (dual feasible: only
    /// `theta >= lb` carries a multiplier).
    pub(crate) fn new(a: usize, s: usize, lb: f64) -> Self {
        let n = a + 1;
        let mut work: Vec<Con> = (0..a).map(Con::Lower).collect();
        work.push(Con::Theta);
        let mut mt = vec![0.0; n * n];
        (0..n).for_each(|i| mt[i * n + i] = -1.0);
        let mut x = vec![0.0; n];
        x[a] = lb;
        let mut lam = vec![0.0; n];
        lam[a] = 1.0;
        Self {
            a,
            s: s as f64,
            lb,
            g: Vec::new(),
            rhs: Vec::new(),
            norm: Vec::new(),
            work,
            mt,
            x,
            lam,
            since_refactor: 0,
            marks: Vec::new(),
        }
    }

    /// Number of cuts.
    pub(crate) fn cuts(&self) -> usize {
        self.rhs.len()
    }

    /// Adds the cut `g . y - theta <= rhs` (not yet enforced: call [`Master::solve`]).
    pub(crate) fn add_cut(&mut self, g: &[f64], rhs: f64) {
        debug_assert_eq!(g.len(), self.a);
        self.g.extend_from_slice(g);
        self.rhs.push(rhs);
        self.norm
            .push((g.iter().map(|x| x * x).sum::<f64>() + 1.0).sqrt());
    }

    /// The vertex `y` (length `a`) and the master value `theta`.
    pub(crate) fn point(&self) -> (&[f64], f64) {
        (&self.x[..self.a], self.x[self.a])
    }

    /// Multipliers of the cuts and of `theta >= lb` (non-negative, summing to one).
    pub(crate) fn multipliers(&self) -> (Vec<f64>, f64) {
        let mut mu = vec![0.0; self.cuts()];
        let mut mu_lb = 0.0;
        for (c, &l) in self.work.iter().zip(&self.lam) {
            match *c {
                Con::Cut(i) => mu[i] = l,
                Con::Theta => mu_lb = l,
                _ => {}
            }
        }
        (mu, mu_lb)
    }

    /// Drops the cuts that are not in the working set and have `keep[i] == false`; returns the
    /// mask of the cuts kept (cuts in the working set always are: they define the vertex).
    pub(crate) fn retain_cuts(&mut self, keep: &[bool]) -> Vec<bool> {
        let m = self.cuts();
        let mut kept: Vec<bool> = keep.to_vec();
        for c in &self.work {
            if let Con::Cut(i) = *c {
                kept[i] = true;
            }
        }
        let mut new_index = vec![usize::MAX; m];
        let mut next = 0;
        for i in 0..m {
            if kept[i] {
                new_index[i] = next;
                if next != i {
                    self.g
                        .copy_within(i * self.a..(i + 1) * self.a, next * self.a);
                    self.rhs[next] = self.rhs[i];
                    self.norm[next] = self.norm[i];
                }
                next += 1;
            }
        }
        self.g.truncate(next * self.a);
        self.rhs.truncate(next);
        self.norm.truncate(next);
        for c in &mut self.work {
            if let Con::Cut(i) = c {
                *i = new_index[*i];
            }
        }
        kept
    }

    fn dot(&self, c: Con, v: &[f64]) -> f64 {
        let a = self.a;
        match c {
            Con::Cut(i) => {
                self.g[i * a..(i + 1) * a]
                    .iter()
                    .zip(&v[..a])
                    .map(|(g, y)| g * y)
                    .sum::<f64>()
                    - v[a]
            }
            Con::Lower(k) => -v[k],
            Con::Upper(k) => v[k],
            Con::BudgetHi => v[..a].iter().sum(),
            Con::BudgetLo => -v[..a].iter().sum::<f64>(),
            Con::Theta => -v[a],
        }
    }

    fn rhs_of(&self, c: Con) -> f64 {
        match c {
            Con::Cut(i) => self.rhs[i],
            Con::Lower(_) => 0.0,
            Con::Upper(_) => 1.0,
            Con::BudgetHi => self.s,
            Con::BudgetLo => -1.0,
            Con::Theta => -self.lb,
        }
    }

    /// Writes the row of `c` into `out` (length `n`).
    fn write_row(&self, c: Con, out: &mut [f64]) {
        let a = self.a;
        out.iter_mut().for_each(|o| *o = 0.0);
        match c {
            Con::Cut(i) => {
                out[..a].copy_from_slice(&self.g[i * a..(i + 1) * a]);
                out[a] = -1.0;
            }
            Con::Lower(k) => out[k] = -1.0,
            Con::Upper(k) => out[k] = 1.0,
            Con::BudgetHi => out[..a].iter_mut().for_each(|o| *o = 1.0),
            Con::BudgetLo => out[..a].iter_mut().for_each(|o| *o = -1.0),
            Con::Theta => out[a] = -1.0,
        }
    }

    /// Re-inverts `A_W` and recomputes `x` and `lam` from it. The bound rows (one nonzero
    /// each) are eliminated first, so that they cause no fill-in: the dense work is over the
    /// cuts and budget rows of `W` only (at large `s` most `y` of a vertex sit at a bound).
    fn refactor(&mut self) -> Result<(), MasterFailure> {
        let n = self.a + 1;
        let is_bound = |c: &Con| matches!(c, Con::Lower(_) | Con::Upper(_));
        let perm: Vec<usize> = (0..n)
            .filter(|&i| is_bound(&self.work[i]))
            .chain((0..n).filter(|&i| !is_bound(&self.work[i])))
            .collect();
        // (A_W P)' row-major, P the permutation: its inverse's row q is row perm[q] of M'.
        let mut at = vec![0.0; n * n];
        let mut row = vec![0.0; n];
        for (q, &i) in perm.iter().enumerate() {
            self.write_row(self.work[i], &mut row);
            for (j, &r) in row.iter().enumerate() {
                at[j * n + q] = r;
            }
        }
        let mut inv = vec![0.0; n * n];
        invert(&mut at, &mut inv, n)?;
        for (q, &i) in perm.iter().enumerate() {
            self.mt[i * n..(i + 1) * n].copy_from_slice(&inv[q * n..(q + 1) * n]);
        }
        let mut x = vec![0.0; n];
        for (i, &c) in self.work.iter().enumerate() {
            let b = self.rhs_of(c);
            x.iter_mut()
                .zip(&self.mt[i * n..(i + 1) * n])
                .for_each(|(x, m)| *x += m * b);
        }
        self.x = x;
        let lam_max = self.lam.iter().fold(1.0f64, |m, &l| m.max(l));
        for i in 0..n {
            let l = -self.mt[i * n + self.a];
            if l < -1e-9 * lam_max {
                return Err(MasterFailure::DualInfeasible);
            }
            self.lam[i] = l.max(0.0);
        }
        self.since_refactor = 0;
        Ok(())
    }

    /// The most violated constraint outside the working set, by distance from `x`, if any is
    /// violated beyond the tolerance.
    fn most_violated(&mut self) -> Option<Con> {
        let a = self.a;
        let m = self.cuts();
        let mut marks = std::mem::take(&mut self.marks);
        marks.clear();
        marks.resize(m + 2 * a, false);
        let found = self.most_violated_with(&mut marks);
        self.marks = marks;
        found
    }

    /// [`Master::most_violated`] with `marks` (all false, length cuts + 2a) as scratch.
    fn most_violated_with(&self, marks: &mut [bool]) -> Option<Con> {
        let a = self.a;
        let m = self.cuts();
        let (in_work_cut, bounds) = marks.split_at_mut(m);
        let (in_lower, in_upper) = bounds.split_at_mut(a);
        let (mut hi, mut lo, mut th) = (false, false, false);
        for c in &self.work {
            match *c {
                Con::Cut(i) => in_work_cut[i] = true,
                Con::Lower(k) => in_lower[k] = true,
                Con::Upper(k) => in_upper[k] = true,
                Con::BudgetHi => hi = true,
                Con::BudgetLo => lo = true,
                Con::Theta => th = true,
            }
        }
        let y = &self.x[..a];
        let theta = self.x[a];
        let mut best: Option<(f64, Con)> = None;
        let mut consider = |dist: f64, c: Con| {
            if best.is_none_or(|(d, _)| dist > d) {
                best = Some((dist, c));
            }
        };
        for i in (0..m).filter(|&i| !in_work_cut[i]) {
            let gi = &self.g[i * a..(i + 1) * a];
            let (mut dot, mut mag) = (0.0, 0.0);
            for (g, y) in gi.iter().zip(y) {
                dot += g * y;
                mag += (g * y).abs();
            }
            let viol = dot - theta - self.rhs[i];
            if viol > FEAS_TOL * (mag + theta.abs() + self.rhs[i].abs()) {
                consider(viol / self.norm[i], Con::Cut(i));
            }
        }
        for (k, &yk) in y.iter().enumerate() {
            if !in_lower[k] && yk < -FEAS_TOL {
                consider(-yk, Con::Lower(k));
            }
            if !in_upper[k] && yk > 1.0 + FEAS_TOL {
                consider(yk - 1.0, Con::Upper(k));
            }
        }
        let sum: f64 = y.iter().sum();
        let root = (a as f64).sqrt();
        if !hi && sum > self.s * (1.0 + FEAS_TOL) {
            consider((sum - self.s) / root, Con::BudgetHi);
        }
        if !lo && sum < 1.0 - FEAS_TOL * self.s {
            consider((1.0 - sum) / root, Con::BudgetLo);
        }
        if !th && theta < self.lb - FEAS_TOL * self.lb.abs().max(1.0) {
            consider(self.lb - theta, Con::Theta);
        }
        best.map(|(_, c)| c)
    }

    /// Runs dual simplex pivots until no constraint is violated (`Ok`), or gives up after
    /// `max_pivots`.
    pub(crate) fn solve(&mut self, max_pivots: usize) -> Result<(), MasterFailure> {
        let n = self.a + 1;
        let mut u = vec![0.0; n];
        let mut col = vec![0.0; n];
        for _ in 0..max_pivots {
            if self.since_refactor >= REFACTOR {
                self.refactor()?;
            }
            let Some(r) = self.most_violated() else {
                return Ok(());
            };
            for (i, ui) in u.iter_mut().enumerate() {
                *ui = self.dot(r, &self.mt[i * n..(i + 1) * n]);
            }
            // Harris' ratio test on lam_i - t u_i >= 0.
            let u_max = u.iter().fold(0.0f64, |m, &x| m.max(x.abs()));
            let piv_tol = 1e-9 * u_max;
            let lam_max = self.lam.iter().fold(1.0f64, |m, &l| m.max(l));
            let d_tol = 1e-12 * lam_max;
            let mut t_max = f64::INFINITY;
            for (&ui, &li) in u.iter().zip(&self.lam) {
                if ui > piv_tol {
                    t_max = t_max.min((li + d_tol) / ui);
                }
            }
            if !t_max.is_finite() {
                return Err(MasterFailure::NoPivot);
            }
            let mut p = usize::MAX;
            let mut best_u = 0.0;
            for (i, (&ui, &li)) in u.iter().zip(&self.lam).enumerate() {
                if ui > piv_tol && li / ui <= t_max && ui > best_u {
                    best_u = ui;
                    p = i;
                }
            }
            let up = u[p];
            let step_dual = self.lam[p].max(0.0) / up;
            // Primal: move along column p of M until r is tight.
            let viol = self.rhs_of(r) - self.dot(r, &self.x);
            col.copy_from_slice(&self.mt[p * n..(p + 1) * n]);
            let step = viol / up;
            self.x
                .iter_mut()
                .zip(&col)
                .for_each(|(x, c)| *x += step * c);
            // M: column p becomes col / up, the others lose u_j times it.
            col.iter_mut().for_each(|c| *c /= up);
            for j in 0..n {
                if j == p {
                    self.mt[j * n..(j + 1) * n].copy_from_slice(&col);
                } else if u[j] != 0.0 {
                    let uj = u[j];
                    self.mt[j * n..(j + 1) * n]
                        .iter_mut()
                        .zip(&col)
                        .for_each(|(m, c)| *m -= uj * c);
                }
            }
            for (j, l) in self.lam.iter_mut().enumerate() {
                if j == p {
                    *l = step_dual;
                } else {
                    *l = (*l - step_dual * u[j]).max(0.0);
                }
            }
            self.work[p] = r;
            self.since_refactor += 1;
        }
        Err(MasterFailure::PivotLimit)
    }
}

/// Inverts the row-major `n x n` matrix `m` (destroyed) into `out` by Gauss-Jordan elimination
/// with partial pivoting. `n` is the number of active candidates plus one (tens to hundreds):
/// a dense hand-written inverse is simpler than a linear-algebra dependency for it.
fn invert(m: &mut [f64], out: &mut [f64], n: usize) -> Result<(), MasterFailure> {
    out.iter_mut().for_each(|x| *x = 0.0);
    (0..n).for_each(|i| out[i * n + i] = 1.0);
    let scale = m.iter().fold(0.0f64, |s, &x| s.max(x.abs()));
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| m[i * n + c].abs().total_cmp(&m[j * n + c].abs()))
            .unwrap_or(c);
        let piv = m[p * n + c];
        if piv.is_nan() || piv.abs() <= 1e-13 * scale {
            return Err(MasterFailure::Singular);
        }
        if p != c {
            for j in 0..n {
                m.swap(p * n + j, c * n + j);
                out.swap(p * n + j, c * n + j);
            }
        }
        let inv = 1.0 / piv;
        m[c * n..(c + 1) * n].iter_mut().for_each(|x| *x *= inv);
        out[c * n..(c + 1) * n].iter_mut().for_each(|x| *x *= inv);
        // The pivot row's nonzeros only (bound rows, eliminated first, are unit rows).
        let nonzero = |row: &[f64]| -> Vec<(usize, f64)> {
            row.iter()
                .enumerate()
                .filter(|(_, x)| **x != 0.0)
                .map(|(j, &x)| (j, x))
                .collect()
        };
        let mrow = nonzero(&m[c * n..(c + 1) * n]);
        let orow = nonzero(&out[c * n..(c + 1) * n]);
        for i in (0..n).filter(|&i| i != c) {
            let f = m[i * n + c];
            if f != 0.0 {
                let (mi, oi) = (&mut m[i * n..(i + 1) * n], &mut out[i * n..(i + 1) * n]);
                mrow.iter().for_each(|&(j, r)| mi[j] -= f * r);
                orow.iter().for_each(|&(j, r)| oi[j] -= f * r);
            }
        }
    }
    Ok(())
}
