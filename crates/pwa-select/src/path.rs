//! The priced selection (a cost `lambda` per selected candidate instead of the budget
//! `sum y <= s`: the uncapacitated facility-location form) and its path over `lambda`.
//!
//! Both are computed from the constrained program of eq. 8 at `s = 1, 2, ...`, solved by the
//! certified solvers of this crate ([`crate::select`]'s driver), each warm-started from the
//! selection at `s - 1`. Why this is exact: for any set `S`, `cost(S) + lambda |S| >= C(|S|) +
//! lambda |S|` with `C(s)` the constrained optimum ("at most `s`"), so
//!
//! ```text
//! P(lambda) = min_S cost(S) + lambda |S| = min_s C(s) + lambda s.
//! ```
//!
//! The path is the lower convex hull of the points `(s, C(s))`: `s` is the priced optimum for
//! the `lambda` between the slopes of its two hull edges. Certificates: `C(s)` is bounded below
//! by each solve's proved bound `B(s)`, and every `s' > s_max` (not solved) by the Lagrangian
//! bound of the last solve's dual point `v`, `q_{s'}(v) = sum_t v'_t - (sum of the s' largest
//! gains g_k(v))`, valid for any `v` (weak duality, `docs/selection.md`); over `s' > s_max`,
//! `q_{s'}(v) + lambda s'` is convex in `s'` (its increments `lambda - g_(s')` grow), so its
//! minimum costs one sorted pass. See `docs/structure.md`.

use ndarray::ArrayView2;

use crate::colgen::rel;
use crate::solve::solve_with_dual_warm;
use crate::source::{self, Source};
use crate::{SelectConfig, SelectError, Selection};

/// One `s` of a [`SelectionPath`]: the constrained program at `s` and whether the priced
/// program reaches it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PathPoint {
    /// The budget `s` (at most `s` candidates).
    pub modes: usize,
    /// The certified solution of the constrained program (eq. 8) at `s`: its `integer_cost` is
    /// `C(s)`, its `integer_bound` the proved lower bound `B(s)`.
    pub selection: Selection,
    /// The proved lower bound on the constrained optimum at `s`: `max_{s' >= s} B(s')` (the
    /// optimum is nonincreasing in `s`, so a bound at a larger budget holds here too).
    pub bound: f64,
    /// The prices `[low, high]` (`low < high`, `high` may be infinite) for which `s` minimises
    /// `C(s) + lambda s` over the path's budgets, by the solutions found; `None` when no
    /// interval of prices reaches `s` (it is above the lower convex hull of `(s, C(s))`, or on
    /// one of its edges). For the largest `s` reached, `low` is also the least price at which
    /// the certificate proves that no budget above the path's largest does better.
    pub lambda_range: Option<(f64, f64)>,
}

/// The priced problem at one price, as read off a path (or solved by [`select_priced`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PricedSelection {
    /// The price `lambda` per selected candidate.
    pub lambda: f64,
    /// The budget `s` whose solution is the priced optimum found (the least one among ties);
    /// 0 when it is the empty set (only with an outlier cost).
    pub modes: usize,
    /// That solution (the constrained program's at `modes`).
    pub selection: Selection,
    /// Its priced cost `integer_cost + lambda * selected.len()`.
    pub cost: f64,
    /// Proved lower bound on the priced optimum over every subset of candidates.
    pub bound: f64,
    /// `(cost - bound) / max(|cost|, 1e-12)`.
    pub gap: f64,
}

/// The constrained solutions at `s = 1..=max_modes` and the priced program's path over
/// `lambda` (see the module docs).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SelectionPath {
    /// One point per `s`, in increasing `s`.
    pub points: Vec<PathPoint>,
    /// Number of candidates `N`.
    pub n_candidates: usize,
    /// `sum_t v'_t` of the last solve's dual point (capped at `rho`) and the prefix sums of its
    /// gains in decreasing order (`gain_prefix[i]` = the sum of the `i` largest): the bound of
    /// the budgets above the path.
    tail_v_sum: f64,
    gain_prefix: Vec<f64>,
    /// The outlier cost of the solves (the empty set costs `T rho` in the priced program).
    rho: Option<f64>,
    /// Wall-clock seconds of the whole path.
    pub seconds: f64,
}

impl SelectionPath {
    /// The budgets the priced program reaches for some interval of prices, increasing.
    pub fn reached(&self) -> Vec<usize> {
        self.points
            .iter()
            .filter(|p| p.lambda_range.is_some())
            .map(|p| p.modes)
            .collect()
    }

    /// Lower bound on `C(s') + lambda s'` over every budget `s'` above the path's largest
    /// (`+inf` when the path reaches `N`).
    fn tail_bound(&self, lambda: f64) -> f64 {
        let smax = self.points.len();
        (smax + 1..=self.n_candidates)
            .map(|s| self.tail_v_sum - self.gain_prefix[s] + lambda * s as f64)
            .fold(f64::INFINITY, f64::min)
    }

    /// The priced program at `lambda` (finite, >= 0) read off the path: the least-cost budget
    /// among the path's (ties to the smaller `s`), with a bound over every subset of
    /// candidates, including those larger than the path's largest budget.
    pub fn priced(&self, lambda: f64) -> Result<PricedSelection, SelectError> {
        check_price(lambda)?;
        let mut best: Option<(f64, &PathPoint)> = None;
        let mut bound = self.tail_bound(lambda);
        for p in &self.points {
            let c = p.selection.integer_cost + lambda * p.selection.selected.len() as f64;
            if best.is_none_or(|(b, _)| c < b) {
                best = Some((c, p));
            }
            bound = bound.min(p.bound + lambda * p.modes as f64);
        }
        let (cost, p) = best.ok_or(SelectError::InvalidConfig {
            parameter: "max_modes",
            reason: "the path is empty".into(),
        })?;
        let (modes, selection) = (p.modes, p.selection.clone());
        Ok(finish_priced(
            lambda, modes, selection, cost, bound, self.rho,
        ))
    }
}

/// The priced answer from the best budget found and the bound over nonempty subsets; with an
/// outlier cost the empty set (every observation an outlier, cost `T rho`) is a solution too,
/// and wins when it is cheaper (then `modes` is 0).
fn finish_priced(
    lambda: f64,
    modes: usize,
    selection: Selection,
    cost: f64,
    bound: f64,
    rho: Option<f64>,
) -> PricedSelection {
    let t = selection.assignment.len();
    let empty = rho.map(|r| r * t as f64);
    let (modes, selection, cost, bound) = match empty {
        Some(e) if e < cost => {
            let sel = Selection {
                selected: Vec::new(),
                assignment: vec![None; t],
                integer_cost: e,
                lp_objective: e,
                lower_bound: e,
                integer_bound: e,
                gap: 0.0,
                lp_gap: 0.0,
                lp_fractional: false,
                status: crate::SelectStatus::Optimal,
                solver: "empty set (every observation an outlier)".into(),
                iterations: 0,
                passes: 0,
                active_candidates: 0,
                nodes: 0,
                seconds: 0.0,
            };
            (0, sel, e, bound.min(e))
        }
        Some(e) => (modes, selection, cost, bound.min(e)),
        None => (modes, selection, cost, bound),
    };
    let bound = bound.min(cost);
    PricedSelection {
        lambda,
        modes,
        selection,
        cost,
        bound,
        gap: rel(cost - bound, cost),
    }
}

fn check_price(lambda: f64) -> Result<(), SelectError> {
    if lambda.is_finite() && lambda >= 0.0 {
        Ok(())
    } else {
        Err(SelectError::InvalidConfig {
            parameter: "lambda",
            reason: format!("the price per candidate must be finite and >= 0, got {lambda}"),
        })
    }
}

/// The constrained program (eq. 8) at `s = 1, 2, ...`, one budget per call, each solve
/// warm-started from the selection at the budget before: the solver of [`selection_path`], for
/// a caller that decides as it goes how far to go (the validation folds of
/// `pwa_ident::structure`, which stop early).
pub struct PathSolver<'a> {
    inner: Solver<'a>,
}

impl<'a> PathSolver<'a> {
    /// A solver over the dense `N x T` matrix `loss` with `config`'s settings (`config.modes` is
    /// ignored: the budgets are `1, 2, ...`).
    pub fn new(loss: ArrayView2<'a, f64>, config: &SelectConfig) -> Self {
        PathSolver {
            inner: Solver::new(loss, config),
        }
    }

    /// Solves at the next budget `s = solved() + 1` and returns its certified selection.
    ///
    /// Errors: `s` above the number of candidates, and those of [`crate::select`].
    pub fn next_budget(&mut self) -> Result<&Selection, SelectError> {
        let n = self.inner.src.n();
        if self.solved() >= n {
            return Err(SelectError::InvalidConfig {
                parameter: "max_modes",
                reason: format!("every budget up to the number of candidates ({n}) is solved"),
            });
        }
        self.inner.step()?;
        self.inner
            .points
            .last()
            .ok_or_else(|| SelectError::InvalidConfig {
                parameter: "max_modes",
                reason: "no budget was solved".into(),
            })
    }

    /// The budgets solved so far.
    pub fn solved(&self) -> usize {
        self.inner.points.len()
    }
}

/// Solves the constrained program at `s = 1, 2, ...` (warm-started) while `more` says so.
struct Solver<'a> {
    src: Source<'a>,
    cfg: SelectConfig,
    points: Vec<Selection>,
    /// Dual point of the last solve, capped at `rho`, and its gains sorted decreasingly.
    v_sum: f64,
    gains: Vec<f64>,
}

impl<'a> Solver<'a> {
    fn new(loss: ArrayView2<'a, f64>, cfg: &SelectConfig) -> Self {
        Solver {
            src: Source::Dense(loss),
            cfg: cfg.clone(),
            points: Vec::new(),
            v_sum: 0.0,
            gains: Vec::new(),
        }
    }

    fn step(&mut self) -> Result<(), SelectError> {
        let s = self.points.len() + 1;
        self.cfg.modes = s;
        let warm = self
            .points
            .last()
            .map(|p| p.selected.clone())
            .unwrap_or_default();
        let (sel, mut v) = solve_with_dual_warm(self.src, &self.cfg, &warm)?;
        if let Some(rho) = self.cfg.outlier_cost {
            v.iter_mut().for_each(|x| *x = x.min(rho));
        }
        let mut g = vec![0.0; self.src.n()];
        source::gains(&self.src, &v, &mut g);
        g.sort_by(|a, b| b.total_cmp(a));
        self.v_sum = v.iter().sum();
        self.gains = g;
        self.points.push(sel);
        Ok(())
    }

    /// Lower bound on `C(s') + lambda s'` for `s' > s_last` from the last dual point.
    fn tail(&self, lambda: f64) -> f64 {
        let n = self.src.n();
        let mut q = self.v_sum - self.gains[..self.points.len()].iter().sum::<f64>();
        let mut best = f64::INFINITY;
        for s in self.points.len() + 1..=n {
            q -= self.gains[s - 1];
            best = best.min(q + lambda * s as f64);
            if self.gains[s - 1] <= lambda {
                // The increments lambda - g_(s) only grow from here: the minimum is reached.
                break;
            }
        }
        best
    }

    fn prefix(&self) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.gains.len() + 1);
        p.push(0.0);
        for g in &self.gains {
            p.push(p.last().copied().unwrap_or(0.0) + g);
        }
        p
    }
}

/// The path of the priced selection over `lambda`: the constrained program (eq. 8) solved at
/// every `s = 1..=max_modes` (each warm-started from the one before, with `config`'s settings;
/// `config.modes` is ignored), each with its certified cost, and the price intervals over
/// which the priced program reaches each `s`.
///
/// Errors: `max_modes` of 0 or above the number of candidates, and those of [`crate::select`].
pub fn selection_path(
    loss: ArrayView2<'_, f64>,
    config: &SelectConfig,
    max_modes: usize,
) -> Result<SelectionPath, SelectError> {
    let start = std::time::Instant::now();
    let n = loss.nrows();
    if max_modes == 0 || max_modes > n {
        return Err(SelectError::InvalidConfig {
            parameter: "max_modes",
            reason: format!(
                "must be between 1 and the number of candidates ({n}), got {max_modes}"
            ),
        });
    }
    let mut solver = Solver::new(loss, config);
    for _ in 0..max_modes {
        solver.step()?;
    }
    let sels = std::mem::take(&mut solver.points);
    let gain_prefix = solver.prefix();
    let mut path = SelectionPath {
        points: Vec::with_capacity(max_modes),
        n_candidates: n,
        tail_v_sum: solver.v_sum,
        gain_prefix,
        rho: config.outlier_cost,
        seconds: 0.0,
    };
    // Bounds: the optimum is nonincreasing in s, so B(s') for s' > s bounds C(s) too.
    let mut bounds: Vec<f64> = sels.iter().map(|s| s.integer_bound).collect();
    for i in (0..bounds.len().saturating_sub(1)).rev() {
        bounds[i] = bounds[i].max(bounds[i + 1]);
    }
    let ranges = hull_ranges(&sels, config.outlier_cost, |c, b| {
        tail_low(path.tail_v_sum, &path.gain_prefix, max_modes, c, b)
    });
    for (i, (selection, bound)) in sels.into_iter().zip(bounds).enumerate() {
        path.points.push(PathPoint {
            modes: i + 1,
            bound: bound.min(selection.integer_cost),
            selection,
            lambda_range: ranges[i],
        });
    }
    path.seconds = start.elapsed().as_secs_f64();
    Ok(path)
}

/// The least price at which the certificate proves that no budget `s'` above `smax` beats cost
/// `c` at budget `b`: `max_{s' > smax} (c - q_{s'}) / (s' - b)`, at least 0, with `q_{s'} =
/// v_sum - prefix[s']` (the Lagrangian bound of the last dual point).
fn tail_low(v_sum: f64, prefix: &[f64], smax: usize, c: f64, b: usize) -> f64 {
    (smax + 1..prefix.len())
        .map(|s| (c - (v_sum - prefix[s])) / (s - b) as f64)
        .fold(0.0, f64::max)
}

/// The price intervals of the lower convex hull of `(s, C(s))`, `s = 1..=len` (and `(0, T rho)`,
/// the empty set, with an outlier cost), with `low` of the last vertex from `tail_low(C, s)`.
fn hull_ranges(
    sels: &[Selection],
    rho: Option<f64>,
    tail_low: impl Fn(f64, usize) -> f64,
) -> Vec<Option<(f64, f64)>> {
    let t = sels.first().map_or(0, |s| s.assignment.len());
    // Point i is the budget x[i] with cost c[i].
    let (mut x, mut c): (Vec<usize>, Vec<f64>) = (Vec::new(), Vec::new());
    if let Some(r) = rho {
        x.push(0);
        c.push(r * t as f64);
    }
    for (i, sel) in sels.iter().enumerate() {
        x.push(i + 1);
        c.push(sel.integer_cost);
    }
    let mut hull: Vec<usize> = Vec::new();
    for i in 0..c.len() {
        if hull.last().is_some_and(|&b| c[i] >= c[b]) {
            // Not cheaper than a smaller budget: never the least s among the optima.
            continue;
        }
        // Keep only strict lower-hull vertices: a point on or above the chord is dropped.
        while hull.len() >= 2 {
            let (a, b) = (hull[hull.len() - 2], hull[hull.len() - 1]);
            let lhs = (c[b] - c[a]) * (x[i] - x[a]) as f64;
            let rhs = (c[i] - c[a]) * (x[b] - x[a]) as f64;
            if lhs >= rhs {
                hull.pop();
            } else {
                break;
            }
        }
        hull.push(i);
    }
    let mut out = vec![None; sels.len()];
    for (h, &i) in hull.iter().enumerate() {
        if x[i] == 0 {
            continue;
        }
        let high = if h == 0 {
            f64::INFINITY
        } else {
            let p = hull[h - 1];
            (c[p] - c[i]) / (x[i] - x[p]) as f64
        };
        let low = if h + 1 < hull.len() {
            let q = hull[h + 1];
            (c[i] - c[q]) / (x[q] - x[i]) as f64
        } else {
            tail_low(c[i], x[i])
        };
        if low < high {
            out[x[i] - 1] = Some((low, high));
        }
    }
    out
}

/// The priced selection at `lambda` (finite, >= 0): the least
/// `sum_t min(min_{k in S} L_kt, rho) + lambda |S|` over every subset `S` of candidates, by the
/// constrained program at `s = 1, 2, ...` (warm-started), until the bound of the last solve's dual point proves that no
/// larger budget can do better within `config.gap_tolerance` (or `s = N`). Ties go to the
/// smaller budget, so at `lambda = 0` the answer is the least budget reaching the least cost.
/// With an outlier cost `rho` the empty set (cost `T rho`) is one of the subsets.
pub fn select_priced(
    loss: ArrayView2<'_, f64>,
    lambda: f64,
    config: &SelectConfig,
) -> Result<PricedSelection, SelectError> {
    check_price(lambda)?;
    let n = loss.nrows();
    let mut solver = Solver::new(loss, config);
    let tol = config.gap_tolerance;
    let mut best: Option<(f64, usize)> = None;
    let mut bound_solved = f64::INFINITY;
    loop {
        solver.step()?;
        let s = solver.points.len();
        let sel = &solver.points[s - 1];
        let c = sel.integer_cost + lambda * sel.selected.len() as f64;
        if best.is_none_or(|(b, _)| c < b) {
            best = Some((c, s));
        }
        bound_solved = bound_solved.min(sel.integer_bound + lambda * s as f64);
        let ub = best.map_or(f64::INFINITY, |b| b.0);
        if s >= n || solver.tail(lambda) >= ub - tol * ub.abs() {
            let tail = if s >= n {
                f64::INFINITY
            } else {
                solver.tail(lambda)
            };
            let (cost, modes) = best.unwrap_or((ub, s));
            let selection = solver.points.swap_remove(modes - 1);
            let bound = bound_solved.min(tail);
            return Ok(finish_priced(
                lambda,
                modes,
                selection,
                cost,
                bound,
                config.outlier_cost,
            ));
        }
    }
}
