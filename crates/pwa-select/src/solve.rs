//! The driver: validation, integer solution, LP certificate (exact or column generation).

use std::time::Instant;

use ndarray::ArrayView2;

use crate::integer::{self, IntegerState};
use crate::pruned::{ActiveOrder, Pruned};
use crate::source::{self, Source};
use crate::{
    LossOracle, RestrictedSolver, SelectConfig, SelectError, SelectStatus, Selection, SolverChoice,
};
use crate::{bundle, ipm, lp};

/// Problems with `N * T` at most this are solved by the exact solver under [`SolverChoice::Auto`].
const AUTO_EXACT_MAX_ENTRIES: usize = 5000;
/// Observations using their slack are given more candidates at once when they are at least
/// `1 / GROW_EAGER_FRACTION` of all (measured on the bench-select instances: eager growth cuts
/// the rounds on fractional LPs, lazy growth keeps the warm start on integral ones).
const GROW_EAGER_FRACTION: usize = 10;

/// `SelectConfig::max_cuts` holds up to this many observations and grows in proportion beyond:
/// the interior-point round that a stall hands over to costs in proportion to `T`, a cut mostly
/// one small master LP. Measured on `bench-select` (outliers, no `rho`; see
/// `docs/selection.md`): at `T = 8000` a round needs up to ~300 cuts, and the limit 200 cost
/// 29 s against 5-6 s; at `T = 500` a longer limit only delays an unavoidable stall.
const CUT_LIMIT_OBSERVATIONS: usize = 2000;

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

fn rel(num: f64, den: f64) -> f64 {
    (num / den.abs().max(1e-12)).max(0.0)
}

fn check_finite(src: &Source<'_>, passes: &mut usize) -> Result<(), SelectError> {
    let n = src.n();
    let mut bad = vec![0.0; n];
    src.pass(1, &mut bad, |_, row, o| {
        o[0] = row
            .iter()
            .position(|x| !x.is_finite())
            .map_or(-1.0, |c| c as f64);
    });
    *passes += 1;
    if let Some(k) = bad.iter().position(|&c| c >= 0.0) {
        let col = bad[k] as usize;
        let mut row = vec![0.0; src.t()];
        src.fetch_row(k, &mut row);
        return Err(SelectError::NonFiniteLoss {
            row: k,
            col,
            value: row[col],
        });
    }
    Ok(())
}

fn solve(src: Source<'_>, cfg: &SelectConfig) -> Result<Selection, SelectError> {
    let start = Instant::now();
    cfg.validate()?;
    let (n, t) = (src.n(), src.t());
    if n == 0 || t == 0 {
        return Err(SelectError::Empty { rows: n, cols: t });
    }
    let mut passes = 0;
    check_finite(&src, &mut passes)?;
    let (s, rho, tol) = (cfg.modes, cfg.outlier_cost, cfg.gap_tolerance);

    if s >= n {
        // Every candidate may be selected: the LP is integral, z = argmin, and v_t = min_k L_kt
        // (capped at rho) is dual feasible with lam = 0 and attains the same value.
        let st = IntegerState::new(&src, (0..n).collect(), rho);
        let mut v: Vec<f64> = (0..t).map(|j| st.cost_of(j)).collect();
        let mut g = vec![0.0; n];
        let mut scratch = Vec::new();
        let bound = source::dual_bound(&src, &mut v, rho, s, &mut g, &mut scratch);
        passes += 1;
        let lp = (f64::INFINITY, bound);
        return Ok(finish(
            st,
            lp,
            false,
            "trivial (s >= N)",
            0,
            passes,
            n,
            tol,
            start,
        ));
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

    let mut g = vec![0.0; n];
    let mut scratch = Vec::new();
    let (lp_best, y_best, active, iterations, solver_name, fractional) = match choice {
        SolverChoice::Exact => {
            let mut rows = vec![0.0; n * t];
            for k in 0..n {
                src.fetch_row(k, &mut rows[k * t..(k + 1) * t]);
            }
            passes += 1;
            let pr = Pruned::new(&rows, n, t, rho, &vec![n; t]);
            let sol = lp::solve_lp(&rows, n, t, s, rho, &pr)?;
            drop(rows);
            let mut v = sol.v;
            let bound = source::dual_bound(&src, &mut v, rho, s, &mut g, &mut scratch);
            passes += 1;
            let name = format!("exact (clarabel: {:?})", sol.status);
            (
                (sol.primal, bound),
                sol.y,
                (0..n).collect::<Vec<_>>(),
                sol.iterations,
                name,
                sol.fractional,
            )
        }
        _ => {
            // Column generation over candidates, starting from the integer solution.
            let mut active: Vec<usize> = st.selected.clone();
            let mut in_active = vec![false; n];
            active.iter().for_each(|&k| in_active[k] = true);
            let mut rows = vec![0.0; active.len() * t];
            for (i, &k) in active.iter().enumerate() {
                src.fetch_row(k, &mut rows[i * t..(i + 1) * t]);
            }
            let mut best_primal = f64::INFINITY;
            let mut best_bound = f64::NEG_INFINITY;
            let mut best_y: Vec<f64> = Vec::new();
            let mut best_frac = false;
            let mut iterations = 0;
            let mut max_active = active.len();
            let mut last_status = None;
            let mut count = RoundCounts::default();
            let mut warm_cuts: Vec<Vec<f64>> = Vec::new();
            let mut order: Vec<usize> = Vec::new();
            let mut keep = vec![cfg.keep_per_observation.max(s + 1); t];
            let mut sorted = ActiveOrder::new(&rows, active.len(), t);
            let mut use_ipm = cfg.restricted_solver == RestrictedSolver::InteriorPoint;
            let cut_limit = cfg
                .max_cuts
                .saturating_mul((t / CUT_LIMIT_OBSERVATIONS).max(1));
            let mut last_gap = f64::INFINITY;
            for _ in 0..cfg.max_iterations {
                iterations += 1;
                let a = active.len();
                let mut warm = vec![0.0; a];
                warm[..best_y.len()].copy_from_slice(&best_y);
                let r_tol = restricted_tol(tol, last_gap);
                let pr = Pruned::from_order(&rows, a, t, rho, &keep, &sorted);
                let fast = match cfg.restricted_solver {
                    _ if use_ipm => ipm::solve_restricted(&rows, a, t, s, rho, &pr, r_tol),
                    RestrictedSolver::CuttingPlane => bundle::solve_restricted(
                        &rows,
                        a,
                        t,
                        s,
                        rho,
                        &pr,
                        &warm,
                        &mut warm_cuts,
                        cut_limit,
                        r_tol,
                        true,
                    )?,
                    _ => None,
                };
                let sol = match fast {
                    Some(sol) => {
                        if use_ipm {
                            count.ipm_rounds += 1;
                            count.ipm_iterations += sol.iterations;
                        } else {
                            count.cuts += sol.iterations;
                            count.master_fallbacks += sol.master_fallbacks;
                        }
                        sol
                    }
                    None => {
                        // Cutting planes stalled: the interior point, for this round and the
                        // rest (the instance is a hard one); then Clarabel.
                        let ip = (!use_ipm
                            && cfg.restricted_solver == RestrictedSolver::CuttingPlane)
                            .then(|| {
                                use_ipm = true;
                                count.stalls += 1;
                                ipm::solve_restricted(&rows, a, t, s, rho, &pr, r_tol)
                            })
                            .flatten();
                        match ip {
                            Some(sol) => {
                                count.ipm_rounds += 1;
                                count.ipm_iterations += sol.iterations;
                                sol
                            }
                            None => {
                                count.clarabel_rounds += 1;
                                lp::solve_lp(&rows, a, t, s, rho, &pr)?
                            }
                        }
                    }
                };
                last_status = Some(sol.status);
                if sol.primal < best_primal {
                    best_primal = sol.primal;
                    best_y = sol.y.clone();
                    best_frac = sol.fractional;
                }
                // Observations whose slack is in use at the restricted optimum (their kept
                // candidates hold less than a unit of y) may need more candidates kept: grow those,
                // and only those, before the next restricted LP.
                // Grow them right away when they are many (an observation at a time would take
                // a round each); otherwise only once no candidate prices out (growing changes
                // the restricted LP, which costs the cutting planes their warm start).
                let short = slack_users(&rows, t, rho, &sol.y, &keep, &sorted);
                let grew =
                    short.len() * GROW_EAGER_FRACTION >= t && grow_keep(&mut keep, &short, a);
                let mut v = sol.v;
                let bound = source::dual_bound(&src, &mut v, rho, s, &mut g, &mut scratch);
                passes += 1;
                best_bound = best_bound.max(bound);
                let ub = best_primal.min(st.cost);
                last_gap = rel(ub - best_bound, ub);
                if last_gap <= tol {
                    break;
                }
                // Price: candidates whose dual constraint sum_t (v_t - L_kt)_+ <= lam is violated,
                // with lam the restricted dual's best: the s-th largest active gain (0 if |A| < s).
                // Exactly the candidates that would lower the bound by entering its top s.
                scratch.clear();
                scratch.extend(active.iter().map(|&k| g[k]));
                scratch.sort_by(|p, q| q.total_cmp(p));
                let lam = scratch.get(s - 1).copied().unwrap_or(0.0).max(0.0);
                let thr = lam + 1e-12 * lam.abs().max(1e-300);
                order.clear();
                order.extend((0..n).filter(|&k| !in_active[k] && g[k] > thr));
                if order.is_empty() {
                    // No candidate prices out: the gap left comes from the pruned observations
                    // whose slack is in use, whose lists have just grown; or nothing is left.
                    if grew || grow_keep(&mut keep, &short, a) {
                        continue;
                    }
                    if r_tol > restricted_tol(tol, 0.0) {
                        // The restricted LP was solved loosely: solve it tightly before giving up.
                        last_gap = 0.0;
                        continue;
                    }
                    break;
                }
                order.sort_by(|&p, &q| g[q].total_cmp(&g[p]).then(p.cmp(&q)));
                order.truncate(cfg.columns_per_iteration);
                for &k in order.iter() {
                    in_active[k] = true;
                    active.push(k);
                    let old = rows.len();
                    rows.resize(old + t, 0.0);
                    src.fetch_row(k, &mut rows[old..]);
                }
                sorted.extend(&rows, active.len(), t);
                max_active = max_active.max(active.len());
            }
            let mut y_full = vec![0.0; active.len()];
            y_full[..best_y.len()].copy_from_slice(&best_y);
            let last = last_status.expect("at least one iteration");
            let kind = match cfg.restricted_solver {
                RestrictedSolver::InteriorPoint => "interior-point",
                RestrictedSolver::CuttingPlane => "cutting-plane",
                _ => "clarabel",
            };
            let name = format!(
                "dedicated (column generation, {kind} restricted LP: {} cuts, {} master LPs \
                 left to Clarabel, {} cutting-plane stalls, {} interior-point rounds of {} \
                 iterations in all, {} Clarabel rounds, last {last:?})",
                count.cuts,
                count.master_fallbacks,
                count.stalls,
                count.ipm_rounds,
                count.ipm_iterations,
                count.clarabel_rounds
            );
            (
                (best_primal, best_bound),
                y_full,
                active,
                iterations,
                name,
                best_frac,
            )
        }
    };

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
    let mut lp_best = lp_best;
    let ub = lp_best.0.min(st.cost);
    if rel(ub - lp_best.1, ub) > tol {
        lp_best.1 = lp_best.1.max(source::trivial_bound(&src, rho));
        passes += 1;
    }
    let active_len = if choice == SolverChoice::Exact {
        n
    } else {
        active.len()
    };
    Ok(finish(
        st,
        lp_best,
        fractional,
        &solver_name,
        iterations,
        passes,
        active_len,
        tol,
        start,
    ))
}

/// What the restricted LPs of column generation took, for the solver description.
#[derive(Default)]
struct RoundCounts {
    /// Cuts of the cutting-plane rounds that converged.
    cuts: usize,
    /// Master LPs of converged cutting-plane rounds that the dual simplex left to Clarabel.
    master_fallbacks: usize,
    /// Cutting-plane rounds that stalled (after which the interior point takes over).
    stalls: usize,
    ipm_rounds: usize,
    ipm_iterations: usize,
    /// Rounds solved by Clarabel (the interior point failed, or `RestrictedSolver::Clarabel`).
    clarabel_rounds: usize,
}

/// Relative accuracy asked of the restricted LP: loose while the gap of column generation is
/// wide (its duals only have to price candidates), a hundredth of the requested gap at the end
/// (so that the last restricted optimum certifies it), never below what double precision gives.
fn restricted_tol(tol: f64, gap: f64) -> f64 {
    let tight = (1e-2 * tol).max(1e-10);
    tight.max((1e-2 * gap).min(1e-4))
}

/// Observations whose kept candidates (their `keep[j]` cheapest active ones below `rho`) hold
/// less than a unit of `y`: the pruned LP buys the rest from their slack, so it may be looser
/// than the restricted LP there. If no observation uses its slack, the pruned optimum is
/// feasible for the restricted LP at the same cost, hence optimal for it.
fn slack_users(
    rows: &[f64],
    t: usize,
    rho: Option<f64>,
    y: &[f64],
    keep: &[usize],
    sorted: &ActiveOrder,
) -> Vec<usize> {
    let mut short = Vec::new();
    for (j, &kj) in keep.iter().enumerate() {
        // The first `kj` candidates below `rho`, and whether any is left out.
        let mut held = 0.0;
        let mut dropped = false;
        for (i, &k) in sorted.of(j).iter().enumerate() {
            if rho.is_some_and(|r| rows[k as usize * t + j] >= r) {
                break;
            }
            if i == kj {
                dropped = true;
                break;
            }
            held += y[k as usize];
        }
        if dropped && held < 1.0 - 1e-9 {
            short.push(j);
        }
    }
    short
}

/// Doubles `keep[j]` (up to `a`) for the observations `short` ([`slack_users`]); whether there
/// were any.
fn grow_keep(keep: &mut [usize], short: &[usize], a: usize) -> bool {
    for &j in short {
        keep[j] = (2 * keep[j]).min(a);
    }
    !short.is_empty()
}

fn finish(
    st: IntegerState,
    (lp_primal, bound): (f64, f64),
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
    // A bound a rounding error above the primal (sums of T terms in different orders): clip it.
    // Anything larger is left visible (it would be a bug, and the tests check for it).
    let lower_bound = if bound > lp_objective && bound - lp_objective <= 1e-9 * lp_objective.abs() {
        lp_objective
    } else {
        bound
    };
    let gap = rel(integer_cost - lower_bound, integer_cost);
    let lp_gap = rel(lp_objective - lower_bound, lp_objective);
    let status = if gap <= tol {
        SelectStatus::Optimal
    } else if lp_gap <= tol {
        SelectStatus::LpOptimal
    } else {
        SelectStatus::GapNotReached
    };
    Selection {
        assignment: st.assignment(),
        selected: st.selected,
        integer_cost,
        lp_objective,
        lower_bound,
        gap,
        lp_gap,
        lp_fractional: fractional && lp_objective < integer_cost,
        status,
        solver: solver.to_string(),
        iterations,
        passes,
        active_candidates: active,
        seconds: start.elapsed().as_secs_f64(),
    }
}
