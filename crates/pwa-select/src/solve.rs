//! The driver: validation, integer solution, LP certificate (exact or column generation).

use std::time::Instant;

use ndarray::ArrayView2;

use crate::branch;
use crate::colgen::{self, LpRun, Node, RoundCounts, rel};
use crate::integer::{self, IntegerState};
use crate::lp;
use crate::pruned::Pruned;
use crate::source::{self, Source};
use crate::{
    LossOracle, RestrictedSolver, SelectConfig, SelectError, SelectStatus, Selection, SolverChoice,
};

/// Problems with `N * T` at most this are solved by the exact solver under [`SolverChoice::Auto`].
const AUTO_EXACT_MAX_ENTRIES: usize = 5000;

/// Solves the selection program for a dense `N x T` loss matrix (any memory layout).
///
/// Errors: invalid settings, an empty matrix, a non-finite loss (naming its row and column), or a
/// failure of the LP solver. `s >= N` is fine (every candidate may be selected).
pub fn select(loss: ArrayView2<'_, f64>, config: &SelectConfig) -> Result<Selection, SelectError> {
    solve(Source::Dense(loss), config)
}

/// Solves the selection program with losses computed block by block by `oracle`: memory is
/// `O(N + T)` plus the restricted LP's candidates and one block of rows per thread.
pub fn select_matrix_free(
    oracle: &dyn LossOracle,
    config: &SelectConfig,
) -> Result<Selection, SelectError> {
    solve(Source::Oracle(oracle), config)
}

/// Checks that every loss is finite (naming the first bad one, row-major) and returns the
/// largest magnitude of the losses.
fn scan(src: &Source<'_>, passes: &mut usize) -> Result<f64, SelectError> {
    let n = src.n();
    let mut per_row = vec![0.0; 2 * n];
    src.pass(2, &mut per_row, |_, row, o| {
        o[0] = row
            .iter()
            .position(|x| !x.is_finite())
            .map_or(-1.0, |c| c as f64);
        o[1] = row.iter().fold(0.0, |m: f64, x| m.max(x.abs()));
    });
    *passes += 1;
    if let Some(k) = (0..n).find(|&k| per_row[2 * k] >= 0.0) {
        let col = per_row[2 * k] as usize;
        let mut row = vec![0.0; src.t()];
        src.fetch_row(k, &mut row);
        return Err(SelectError::NonFiniteLoss {
            row: k,
            col,
            value: row[col],
        });
    }
    Ok((0..n).fold(0.0, |m: f64, k| m.max(per_row[2 * k + 1])))
}

/// Losses (and the outlier cost) above `2^SCALE_MAX_EXP` in magnitude are scaled down by a
/// power of two to below `2^(SCALE_MAX_EXP + 1)`: sums over observations, and Clarabel's
/// squares, must not overflow. Below `2^-SCALE_MAX_EXP` they are scaled up to about 1, so that
/// relative gaps and the solvers' tolerances mean what they do at ordinary scales. Scaling by a
/// power of two is exact (up to the losses it takes below the smallest subnormal, when scaling
/// down a matrix whose entries span more than ~900 decades); results are scaled back.
const SCALE_MAX_EXP: i32 = 100;

/// The power-of-two factor applied to every loss and to `rho` for the largest magnitude `m`
/// (1 when `m` is in range or zero).
fn scale_factor(m: f64) -> f64 {
    if m == 0.0 || !m.is_finite() {
        return 1.0;
    }
    let e = m.log2().floor() as i32;
    if e > SCALE_MAX_EXP {
        2f64.powi(SCALE_MAX_EXP - e)
    } else if e < -SCALE_MAX_EXP {
        // At most 2^1000: a power of two representable in f64 (the smallest loss is 2^-1074).
        2f64.powi((-e).min(1000))
    } else {
        1.0
    }
}

/// A source whose losses are those of `inner` times `factor`.
struct Scaled<'a> {
    inner: Source<'a>,
    factor: f64,
}

impl LossOracle for Scaled<'_> {
    fn n_candidates(&self) -> usize {
        self.inner.n()
    }

    fn n_observations(&self) -> usize {
        self.inner.t()
    }

    fn fill_rows(&self, candidates: std::ops::Range<usize>, out: &mut [f64]) {
        let t = self.inner.t();
        for (i, k) in candidates.enumerate() {
            let row = &mut out[i * t..(i + 1) * t];
            self.inner.fetch_row(k, row);
            row.iter_mut().for_each(|x| *x *= self.factor);
        }
    }
}

fn solve(src: Source<'_>, cfg: &SelectConfig) -> Result<Selection, SelectError> {
    solve_with_dual(src, cfg).map(|(sel, _)| sel)
}

/// [`solve`], also returning the dual point of the LP's bound (capped at `rho`), for the
/// candidate generation of `generate.rs`.
pub(crate) fn solve_with_dual(
    src: Source<'_>,
    cfg: &SelectConfig,
) -> Result<(Selection, Vec<f64>), SelectError> {
    solve_with_dual_warm(src, cfg, &[])
}

/// [`solve_with_dual`] warm-started from `warm` (candidate indices, e.g. the selection at a
/// smaller `s` on a path): it is a second integer start, improved by the swap local search; the
/// better of it and the greedy solution is kept and is column generation's first active set.
/// The certificate does not depend on it.
pub(crate) fn solve_with_dual_warm(
    src: Source<'_>,
    cfg: &SelectConfig,
    warm: &[usize],
) -> Result<(Selection, Vec<f64>), SelectError> {
    solve_with_dual_hook(src, cfg, warm, None, None)
}

/// Column generation's start carried from one LP to the next (`generate.rs`): the root LP
/// starts from `start` (its point `y`, or empty) plus the integer solution, and leaves its
/// final active set and point in `active` / `y_out`. Only column generation's path depends on
/// it (the LP, and so its certificate, does not).
#[derive(Default)]
pub(crate) struct LpCarry {
    /// Candidates to start column generation from (empty: the integer solution alone).
    pub start: Vec<usize>,
    /// A point over `start` (empty: none).
    pub y: Vec<f64>,
    /// The root LP's final active set (free candidates).
    pub active: Vec<usize>,
    /// Its best point, over `active`.
    pub y_out: Vec<f64>,
}

/// Called once the LP is solved and the integer solution rounded, before the branch-and-bound,
/// with the integer solution's candidates, the LP's dual point (capped at `rho`, in the
/// caller's scale) and whether the search would run (the LP bound does not prove the integer
/// solution and `integer_time_limit > 0`); returning `true` stops there: the answer is then
/// what the same solve with `integer_time_limit = 0` gives (no branch-and-bound).
pub(crate) type BeforeSearch<'h> = &'h mut dyn FnMut(&[usize], &[f64], bool) -> bool;

/// [`solve_with_dual_warm`] with `hook` asked before the branch-and-bound (see
/// [`BeforeSearch`]): the candidate generation of `generate.rs` decides there whether the LP
/// is final, so that a final LP whose bound does not prove the integer solution is not solved
/// twice (once without, once with the search).
pub(crate) fn solve_with_dual_hook(
    src: Source<'_>,
    cfg: &SelectConfig,
    warm: &[usize],
    hook: Option<BeforeSearch<'_>>,
    carry: Option<&mut LpCarry>,
) -> Result<(Selection, Vec<f64>), SelectError> {
    let start = Instant::now();
    cfg.validate()?;
    let (n, t) = (src.n(), src.t());
    if n == 0 || t == 0 {
        return Err(SelectError::Empty { rows: n, cols: t });
    }
    // Indices of candidates are stored as u32 in the restricted LPs; n * t must be a size.
    let bytes = n
        .checked_mul(t)
        .and_then(|e| e.checked_mul(size_of::<f64>()));
    if n > u32::MAX as usize || bytes.is_none_or(|b| b > isize::MAX as usize) {
        return Err(SelectError::TooLarge { rows: n, cols: t });
    }
    let mut passes = 0;
    let m = scan(&src, &mut passes)?.max(cfg.outlier_cost.unwrap_or(0.0));
    let factor = scale_factor(m);
    if factor == 1.0 {
        return solve_scaled(src, cfg, start, passes, warm, hook, carry);
    }
    let scaled = Scaled { inner: src, factor };
    let orig_rho = cfg.outlier_cost;
    let mut cfg = cfg.clone();
    // (A rho that underflows stays positive: within the rounding `delta` below.)
    cfg.outlier_cost = cfg
        .outlier_cost
        .map(|r| (r * factor).max(f64::from_bits(1)));
    // The hook sees the duals in the caller's scale.
    let back = 1.0 / factor;
    let mut unscaled = hook.map(|h| {
        move |sel: &[usize], v: &[f64], search: bool| {
            let v: Vec<f64> = v.iter().map(|x| x * back).collect();
            h(sel, &v, search)
        }
    });
    let hook = unscaled
        .as_mut()
        .map(|h| h as &mut dyn FnMut(&[usize], &[f64], bool) -> bool);
    let (mut sel, mut v) =
        solve_scaled(Source::Oracle(&scaled), &cfg, start, 0, warm, hook, carry)?;
    // Back to the caller's scale. The scaling is exact, except that scaling down rounds each
    // loss (and rho) by at most `delta` (half the smallest subnormal, in the caller's units)
    // where it underflows; every observation's LP cost moves by at most `delta` with them. The
    // assignment and the integer cost are recomputed on the caller's losses (ties created by
    // underflow must not decide eq. 9); a cost beyond f64::MAX is +inf.
    let delta = if factor < 1.0 {
        t as f64 * (f64::from_bits(1) * 0.5 * back)
    } else {
        0.0
    };
    let st = IntegerState::new(&src, sel.selected.clone(), orig_rho);
    passes += sel.passes;
    sel.integer_cost = st.cost;
    sel.assignment = st.assignment();
    sel.lower_bound = (sel.lower_bound * back - delta).min(st.cost);
    sel.integer_bound = (sel.integer_bound * back - delta)
        .max(sel.lower_bound)
        .min(st.cost);
    sel.lp_objective = (sel.lp_objective * back + delta).min(st.cost);
    sel.gap = rel(sel.integer_cost - sel.integer_bound, sel.integer_cost);
    sel.lp_gap = rel(sel.lp_objective - sel.lower_bound, sel.lp_objective);
    sel.status = status(
        sel.gap,
        sel.lp_gap,
        cfg.gap_tolerance,
        sel.status == SelectStatus::IntegerLimit,
    );
    sel.lp_fractional &= sel.lp_objective < sel.integer_cost;
    v.iter_mut().for_each(|x| *x *= back);
    sel.solver = format!(
        "{}; losses scaled by 2^{} (their largest magnitude is {m:e})",
        sel.solver,
        factor.log2()
    );
    sel.passes = passes;
    sel.seconds = start.elapsed().as_secs_f64();
    Ok((sel, v))
}

/// [`solve_with_dual`] on a source whose losses are in range (see [`SCALE_MAX_EXP`]), checked
/// finite already (`passes` so far).
fn solve_scaled(
    src: Source<'_>,
    cfg: &SelectConfig,
    start: Instant,
    mut passes: usize,
    warm: &[usize],
    mut hook: Option<BeforeSearch<'_>>,
    mut carry: Option<&mut LpCarry>,
) -> Result<(Selection, Vec<f64>), SelectError> {
    let (n, t) = (src.n(), src.t());
    let (s, rho, tol) = (cfg.modes, cfg.outlier_cost, cfg.gap_tolerance);

    if s >= n {
        // Every candidate may be selected: the LP is integral, z = argmin, and v_t = min_k L_kt
        // (capped at rho) is dual feasible with lam = 0 and attains the same value.
        // Only the candidates that serve an observation are reported selected.
        let all = IntegerState::new(&src, (0..n).collect(), rho);
        let mut used: Vec<usize> = all.assignment().into_iter().flatten().collect();
        used.sort_unstable();
        used.dedup();
        let st = if used.len() == n {
            all
        } else {
            IntegerState::new(&src, used, rho)
        };
        if let Some(c) = carry.as_deref_mut() {
            c.active.clear();
            c.y_out.clear();
        }
        let mut v: Vec<f64> = (0..t).map(|j| st.cost_of(j)).collect();
        let mut g = vec![0.0; n];
        let mut scratch = Vec::new();
        let bound = source::dual_bound(&src, &mut v, rho, s, &mut g, &mut scratch);
        passes += 1;
        if let Some(h) = hook.as_mut() {
            // (No search follows either way.)
            h(&st.selected, &v, false);
        }
        let lp = (f64::INFINITY, bound);
        let integer = Integer {
            bound,
            nodes: 0,
            stop: None,
        };
        let sel = finish(
            st,
            lp,
            &integer,
            false,
            "trivial (s >= N)",
            0,
            passes,
            n,
            tol,
            start,
        );
        return Ok((sel, v));
    }

    let choice = match cfg.solver {
        SolverChoice::Auto if n * t <= AUTO_EXACT_MAX_ENTRIES => SolverChoice::Exact,
        SolverChoice::Auto => SolverChoice::Dedicated,
        c => c,
    };

    // Integer solution: greedy, then swaps.
    let mut st = integer::greedy(&src, s, rho, &mut passes);
    if cfg.local_search {
        st = integer::local_search(&src, st, s, rho, cfg.max_swap_passes, &mut passes);
    }
    let mut warm: Vec<usize> = warm.iter().copied().filter(|&k| k < n).collect();
    warm.truncate(s);
    if !warm.is_empty() {
        let mut st2 = IntegerState::new(&src, warm, rho);
        if cfg.local_search {
            st2 = integer::local_search(&src, st2, s, rho, cfg.max_swap_passes, &mut passes);
        }
        if st2.cost < st.cost {
            st = st2;
        }
    }

    let mut count = RoundCounts::default();
    let exact = if choice == SolverChoice::Exact {
        match solve_exact(&src, s, rho, &mut passes) {
            Ok(run) => Some(run),
            // Clarabel can fail on a badly scaled LP (losses spanning many decades): under
            // `Auto` the dedicated solver takes over, asked for explicitly it is an error.
            Err(SelectError::Solver(_)) if cfg.solver == SolverChoice::Auto => None,
            Err(e) => return Err(e),
        }
    } else {
        None
    };
    let choice = if exact.is_some() {
        SolverChoice::Exact
    } else {
        SolverChoice::Dedicated
    };
    let (root, solver_name) = match exact {
        Some((run, name)) => (run, Some(name)),
        // Column generation over candidates, starting from the integer solution (or, when it
        // is empty because no candidate beats the outlier cost, from any one candidate).
        None => {
            let mut start = if st.selected.is_empty() {
                vec![0]
            } else {
                st.selected.clone()
            };
            // A carried start: those candidates (and their point) first, then the integer
            // solution's that are not among them.
            let mut y0 = Vec::new();
            if let Some(c) = carry.as_deref()
                && !c.start.is_empty()
            {
                let mut from: Vec<usize> = c.start.iter().copied().filter(|&k| k < n).collect();
                if from.len() == c.start.len() && c.y.len() == from.len() {
                    y0.clone_from(&c.y);
                }
                for k in start {
                    if !from.contains(&k) {
                        from.push(k);
                    }
                }
                start = from;
            }
            let run = colgen::solve_lp(
                &src,
                cfg,
                &Node::root(n, s),
                start,
                &y0,
                st.cost,
                None,
                None,
                &mut count,
                &mut passes,
            )?;
            (run, None)
        }
    };
    if let Some(c) = carry {
        // (The exact solver has no active set: nothing to carry.)
        if choice == SolverChoice::Exact {
            c.active.clear();
            c.y_out.clear();
        } else {
            c.active.clone_from(&root.active);
            c.y_out.clone_from(&root.y);
        }
    }
    let (y_best, active) = (&root.y, &root.active);

    // Rounding: the s candidates of largest y, improved by swaps; keep the better solution.
    let mut idx: Vec<usize> = (0..active.len()).filter(|&i| y_best[i] > 1e-9).collect();
    idx.sort_by(|&p, &q| {
        y_best[q]
            .total_cmp(&y_best[p])
            .then(active[p].cmp(&active[q]))
    });
    idx.truncate(s);
    let mut rounded: Vec<usize> = idx.iter().map(|&i| active[i]).collect();
    rounded.sort_unstable();
    if !rounded.is_empty() && rounded != st.selected {
        let mut st2 = IntegerState::new(&src, rounded, rho);
        if cfg.local_search {
            st2 = integer::local_search(&src, st2, s, rho, cfg.max_swap_passes, &mut passes);
        }
        if st2.cost < st.cost {
            st = st2;
        }
    }
    // Tiny instances (e.g. a zero-cost solution) can miss a relative gap by rounding alone:
    // the trivial bound (every candidate open) is exact there.
    let mut lp_best = (root.primal, root.bound);
    let ub = lp_best.0.min(st.cost);
    if rel(ub - lp_best.1, ub) > tol {
        lp_best.1 = lp_best.1.max(source::trivial_bound(&src, rho));
        passes += 1;
    }
    let active_len = if choice == SolverChoice::Exact {
        n
    } else {
        root.active.len()
    };
    let (iterations, fractional) = (root.iterations, root.fractional);
    let dual = root.v.clone();
    // Branch-and-bound when the LP bound does not prove the integer solution.
    let mut integer = Integer {
        bound: lp_best.1,
        nodes: 0,
        stop: None,
    };
    let search = rel(st.cost - lp_best.1, st.cost) > tol && cfg.integer_time_limit > 0.0;
    let stop = hook.is_some_and(|h| h(&st.selected, &dual, search));
    if search && !stop {
        let out = branch::search(&src, cfg, root, lp_best.1, st, &mut count, &mut passes)?;
        st = out.st;
        integer = Integer {
            bound: out.bound.max(lp_best.1),
            nodes: out.nodes,
            stop: Some(out.stop),
        };
    }
    let kind = match cfg.restricted_solver {
        RestrictedSolver::InteriorPoint => "interior-point",
        RestrictedSolver::CuttingPlane => "cutting-plane",
        _ => "clarabel",
    };
    let solver_name = solver_name.unwrap_or_else(|| {
        format!(
            "dedicated (column generation, {kind} restricted LP: {} cuts, {} master LPs left \
             to Clarabel, {} cutting-plane stalls, {} interior-point rounds of {} iterations in \
             all, {} Clarabel rounds)",
            count.cuts,
            count.master_fallbacks,
            count.stalls,
            count.ipm_rounds,
            count.ipm_iterations,
            count.clarabel_rounds
        )
    });
    let solver_name = match integer.stop {
        Some(stop) => format!(
            "{solver_name}; branch-and-bound: {} nodes, {} column-generation rounds in all, \
             {stop:?}",
            integer.nodes, count.rounds
        ),
        None => solver_name,
    };
    let sel = finish(
        st,
        lp_best,
        &integer,
        fractional,
        &solver_name,
        iterations,
        passes,
        active_len,
        tol,
        start,
    );
    Ok((sel, dual))
}

/// The LP over all candidates by Clarabel, certified by the bound of its duals; with the
/// solver's description.
fn solve_exact(
    src: &Source<'_>,
    s: usize,
    rho: Option<f64>,
    passes: &mut usize,
) -> Result<(LpRun, String), SelectError> {
    let (n, t) = (src.n(), src.t());
    let mut rows = vec![0.0; n * t];
    for k in 0..n {
        src.fetch_row(k, &mut rows[k * t..(k + 1) * t]);
    }
    *passes += 1;
    let pr = Pruned::new(&rows, n, t, rho, &vec![n; t]);
    let sol = lp::solve_lp(&rows, n, t, s, rho, &pr)?;
    drop(rows);
    let mut v = sol.v;
    let mut g = vec![0.0; n];
    let bound = source::dual_bound(src, &mut v, rho, s, &mut g, &mut Vec::new());
    *passes += 1;
    let name = format!("exact (clarabel: {:?})", sol.status);
    let run = LpRun {
        primal: sol.primal,
        bound,
        y: sol.y,
        active: (0..n).collect(),
        fractional: sol.fractional,
        v,
        gains: g,
        iterations: sol.iterations,
    };
    Ok((run, name))
}

/// What the branch-and-bound proved (or the LP bound, when it did not run).
struct Integer {
    bound: f64,
    nodes: usize,
    stop: Option<branch::Stop>,
}

/// How a solve ended, from its gaps and whether the branch-and-bound stopped at a limit.
fn status(gap: f64, lp_gap: f64, tol: f64, at_limit: bool) -> SelectStatus {
    if gap <= tol {
        SelectStatus::Optimal
    } else if lp_gap > tol {
        SelectStatus::GapNotReached
    } else if at_limit {
        SelectStatus::IntegerLimit
    } else {
        SelectStatus::LpOptimal
    }
}

#[allow(clippy::too_many_arguments)]
fn finish(
    st: IntegerState,
    (lp_primal, bound): (f64, f64),
    integer: &Integer,
    fractional: bool,
    solver: &str,
    iterations: usize,
    passes: usize,
    active: usize,
    tol: f64,
    start: Instant,
) -> Selection {
    let integer_cost = st.cost;
    let lp_objective = lp_primal.min(integer_cost);
    // A bound a rounding error above the primal (sums of T terms in different orders): clip it
    // (always valid: the primal is a feasible value). The rounding is relative, or absolute at
    // the floor of `rel` where the value is zero (a bound of 8.9e-16 over a primal of 0 was
    // seen). Anything larger is left visible (it would be a bug, and the tests check for it).
    let excess = bound - lp_objective;
    let lower_bound = if excess > 0.0 && excess <= (1e-9 * lp_objective.abs()).max(1e-12) {
        lp_objective
    } else {
        bound
    };
    let integer_bound = integer.bound.max(lower_bound).min(integer_cost);
    let gap = rel(integer_cost - integer_bound, integer_cost);
    let lp_gap = rel(lp_objective - lower_bound, lp_objective);
    let status = status(gap, lp_gap, tol, integer.stop.is_some());
    Selection {
        assignment: st.assignment(),
        selected: st.selected,
        integer_cost,
        lp_objective,
        lower_bound,
        integer_bound,
        gap,
        lp_gap,
        lp_fractional: fractional && lp_objective < integer_cost,
        status,
        solver: solver.to_string(),
        iterations,
        passes,
        active_candidates: active,
        nodes: integer.nodes,
        seconds: start.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A loss matrix of `n` candidates over `t` observations: distances between random points
    /// in the plane (a k-median instance, often fractional for small `s`).
    fn instance(n: usize, t: usize, seed: u64) -> Array2<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pts: Vec<(f64, f64)> = (0..n.max(t))
            .map(|_| (rng.random(), rng.random()))
            .collect();
        Array2::from_shape_fn((n, t), |(k, j)| {
            let (a, b) = (pts[k], pts[j]);
            ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
        })
    }

    fn dedicated(s: usize) -> SelectConfig {
        SelectConfig {
            modes: s,
            solver: SolverChoice::Dedicated,
            integer_time_limit: 0.0,
            ..SelectConfig::default()
        }
    }

    /// Solves the root LP twice, the second time from the first's carried active set and
    /// point: (cold, carried, the carry after the cold solve).
    fn cold_and_carried(loss: &Array2<f64>, s: usize) -> (Selection, Selection, LpCarry) {
        let cfg = dedicated(s);
        let mut carry = LpCarry::default();
        let (cold, _) = solve_with_dual_hook(
            Source::Dense(loss.view()),
            &cfg,
            &[],
            None,
            Some(&mut carry),
        )
        .expect("cold solve");
        let kept = LpCarry {
            start: carry.active.clone(),
            y: carry.y_out.clone(),
            ..LpCarry::default()
        };
        carry.start = std::mem::take(&mut carry.active);
        carry.y = std::mem::take(&mut carry.y_out);
        let (warm, _) = solve_with_dual_hook(
            Source::Dense(loss.view()),
            &cfg,
            &[],
            None,
            Some(&mut carry),
        )
        .expect("carried solve");
        (cold, warm, kept)
    }

    #[test]
    fn a_carried_start_is_taken_and_leaves_the_lp_unchanged() {
        let loss = instance(120, 120, 7);
        let (cold, warm, kept) = cold_and_carried(&loss, 4);
        assert!(
            !kept.start.is_empty(),
            "the cold solve leaves its active set"
        );
        assert_eq!(
            kept.start.len(),
            kept.y.len(),
            "a point over the active set"
        );
        assert!(
            cold.iterations > 1,
            "the instance needs more than one column-generation round cold ({})",
            cold.iterations
        );
        // Started from the final active set, the first restricted LP is the LP's optimum:
        // fewer rounds (a carry that is ignored repeats the cold path).
        assert!(
            warm.iterations < cold.iterations,
            "carried {} rounds against {} cold",
            warm.iterations,
            cold.iterations
        );
        // The same LP, certified both times: the certified intervals overlap.
        let tol = 1e-12 * cold.lp_objective.abs().max(1.0);
        assert!(warm.lower_bound <= cold.lp_objective + tol);
        assert!(cold.lower_bound <= warm.lp_objective + tol);
        assert!(warm.lp_gap <= dedicated(4).gap_tolerance);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(12))]
        /// The LP's value and certificate do not depend on the carried start; the integer
        /// solution is never below the bound.
        #[test]
        fn the_lp_does_not_depend_on_the_carried_start(
            n in 15usize..40, t in 15usize..40, s in 2usize..5, seed in 0u64..1000,
        ) {
            let loss = instance(n, t, seed);
            let (cold, warm, _) = cold_and_carried(&loss, s);
            // Each solve certifies its LP value to the gap tolerance: the two certified
            // intervals [lower_bound, lp_objective] overlap and each is that narrow.
            let tol = 1e-12 * cold.lp_objective.abs().max(1.0);
            for sel in [&cold, &warm] {
                prop_assert!(sel.lp_gap <= dedicated(s).gap_tolerance, "lp gap {}", sel.lp_gap);
                prop_assert!(sel.lower_bound <= sel.integer_cost + tol);
            }
            prop_assert!(warm.lower_bound <= cold.lp_objective + tol,
                "carried bound {} above the cold LP {}", warm.lower_bound, cold.lp_objective);
            prop_assert!(cold.lower_bound <= warm.lp_objective + tol,
                "cold bound {} above the carried LP {}", cold.lower_bound, warm.lp_objective);
            // (The number of rounds is not asserted here: from the final active set the
            // certificate can take a round more than the cold path on small instances.)
        }
    }
}
