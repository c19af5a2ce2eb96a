//! Column generation over candidates for the LP of one subproblem: the root (nothing fixed) or
//! a node of the branch-and-bound (`branch.rs`), where some candidates are fixed out
//! (`y_k = 0`) and some in (`y_k = 1`).
//!
//! A node's LP is the selection LP over its free candidates with budget `s - |F1|`, in which
//! every observation may also be served at `cap_t = min(rho, min_{k in F1} L_kt)` by the
//! candidates fixed in (their capacity is 1). It is solved with every free candidate's loss
//! clipped at `cap_t`, which gives the same value (a unit is always filled, from the clipped
//! rows at most at `cap_t`), and certified by the node's Lagrangian bound
//! `sum_t min(v_t, cap_t) - (sum of the s - |F1| largest gains of free candidates)`, valid for
//! any `v` (see `docs/selection.md`).

use std::time::Instant;

use crate::pruned::{ActiveOrder, Pruned};
use crate::source::{self, Source};
use crate::{RestrictedSolver, SelectConfig, SelectError};
use crate::{bundle, ipm, lp};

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

/// Restricted LPs with more active candidates than this, and more than `sqrt(kept pairs)`, are
/// solved by the interior-point method from the start (`RestrictedSolver::CuttingPlane` only;
/// with many observations an interior-point iteration, `O(pairs)`, costs more than the dense
/// master's `O(|A|^2)` pivots): Kelley's method needs more cuts the
/// more `y` are free at the optimum, each costing dense `O(|A|^2)` master pivots, and the
/// master took 80-92% of the time at `|A|` = 150-400 (p-median, `p` >= 30). Measured on
/// `bench-select --family pmedian` (seed 7, n = 300 and 600): at `p = 30` (`|A|` 135-250) the
/// interior point was 2-8x faster, at `p = 10` (`|A|` 75-131) either was faster by up to 3x,
/// and on the PWARX instances (`s = 3`, `|A|` <= 60) the cutting planes are much faster.
const CUT_MAX_ACTIVE: usize = 128;

/// At a node of the branch-and-bound whose LP value is already below the cutoff (it cannot be
/// pruned, only branched), column generation stops at this relative LP gap: a more precise
/// bound would only be reported, not used.
pub(crate) const BRANCH_GAP: f64 = 1e-3;

/// The subproblem whose LP is solved.
pub(crate) struct Node {
    /// Candidates fixed out or in (`fixed[k]`): not candidates of this LP.
    pub fixed: Vec<bool>,
    /// Candidates fixed in (`y_k = 1`), ascending.
    pub ones: Vec<usize>,
    /// Per observation, `min_{k in ones} L_kt` (capped at `rho`); `None` when `ones` is empty.
    pub caps: Option<Vec<f64>>,
    /// Budget left for the free candidates: `s - |ones|`.
    pub s: usize,
}

impl Node {
    /// The root: nothing fixed.
    pub(crate) fn root(n: usize, s: usize) -> Self {
        Node {
            fixed: vec![false; n],
            ones: Vec::new(),
            caps: None,
            s,
        }
    }
}

/// What the restricted LPs of column generation took, for the solver description.
#[derive(Default)]
pub(crate) struct RoundCounts {
    /// Cuts of the cutting-plane rounds that converged.
    pub cuts: usize,
    /// Master LPs of converged cutting-plane rounds that the dual simplex left to Clarabel.
    pub master_fallbacks: usize,
    /// Cutting-plane rounds that stalled (after which the interior point takes over).
    pub stalls: usize,
    pub ipm_rounds: usize,
    pub ipm_iterations: usize,
    /// Rounds solved by Clarabel (the interior point failed, or `RestrictedSolver::Clarabel`).
    pub clarabel_rounds: usize,
    /// Column-generation rounds, over all subproblems.
    pub rounds: usize,
}

/// The LP of one subproblem as column generation left it.
pub(crate) struct LpRun {
    /// Best primal LP value found (a feasible point of the subproblem's LP).
    pub primal: f64,
    /// Best Lagrangian bound of the subproblem.
    pub bound: f64,
    /// The point of `primal`, over `active`.
    pub y: Vec<f64>,
    /// Candidates of the last restricted LP (free ones only).
    pub active: Vec<usize>,
    /// Whether `y` is fractional.
    pub fractional: bool,
    /// Dual point of the best bound (clipped at the caps) and every candidate's gain under it
    /// (0 for fixed candidates).
    pub v: Vec<f64>,
    pub gains: Vec<f64>,
    /// Column-generation rounds of this subproblem.
    pub iterations: usize,
}

/// Relative gap, with the denominator kept away from zero.
pub(crate) fn rel(num: f64, den: f64) -> f64 {
    (num / den.abs().max(1e-12)).max(0.0)
}

/// The subproblem's Lagrangian bound for any `v` (clipped in place at `rho` and the caps):
/// `sum_t v'_t - (sum of the s largest gains of free candidates)`; `g` gets every candidate's
/// gain (0 for fixed ones).
pub(crate) fn node_bound(
    src: &Source<'_>,
    node: &Node,
    v: &mut [f64],
    rho: Option<f64>,
    g: &mut [f64],
    scratch: &mut Vec<f64>,
) -> f64 {
    if let Some(caps) = &node.caps {
        v.iter_mut().zip(caps).for_each(|(x, &c)| *x = x.min(c));
    }
    if node.ones.is_empty() && !node.fixed.iter().any(|&f| f) {
        return source::dual_bound(src, v, rho, node.s, g, scratch);
    }
    if let Some(rho) = rho {
        v.iter_mut().for_each(|x| *x = x.min(rho));
    }
    source::gains_free(src, v, &node.fixed, g);
    v.iter().sum::<f64>() - source::top_sum(g, node.s, scratch)
}

/// Row `k` of the subproblem: the loss row clipped at the caps.
fn fetch(src: &Source<'_>, node: &Node, k: usize, out: &mut [f64]) {
    src.fetch_row(k, out);
    if let Some(caps) = &node.caps {
        out.iter_mut().zip(caps).for_each(|(x, &c)| *x = x.min(c));
    }
}

/// Solves the LP of `node` by column generation, from the active candidates `start` (free ones;
/// `y0` a warm point over them, or empty), until its relative gap is within `cfg.gap_tolerance`
/// or its bound reaches `cutoff` (a subproblem whose bound is there is pruned); or, with
/// `branch_gap`, once its LP value is below `cutoff` and within `branch_gap` of its bound; or,
/// after its first round, at `deadline`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_lp(
    src: &Source<'_>,
    cfg: &SelectConfig,
    node: &Node,
    start: Vec<usize>,
    y0: &[f64],
    cutoff: f64,
    branch_gap: Option<f64>,
    deadline: Option<Instant>,
    count: &mut RoundCounts,
    passes: &mut usize,
) -> Result<LpRun, SelectError> {
    let (n, t) = (src.n(), src.t());
    let (s, rho, tol) = (node.s, cfg.outlier_cost, cfg.gap_tolerance);
    let mut g = vec![0.0; n];
    let mut scratch = Vec::new();
    let mut active: Vec<usize> = start;
    let mut in_active = vec![false; n];
    active.iter().for_each(|&k| in_active[k] = true);
    let mut rows = vec![0.0; active.len() * t];
    for (i, &k) in active.iter().enumerate() {
        fetch(src, node, k, &mut rows[i * t..(i + 1) * t]);
    }
    let mut best_primal = f64::INFINITY;
    let mut best_bound = f64::NEG_INFINITY;
    let mut best_y: Vec<f64> = y0.to_vec();
    best_y.truncate(active.len());
    let mut best_frac = false;
    let mut best_v = Vec::new();
    let mut best_g = Vec::new();
    let mut iterations = 0;
    let mut warm_cuts: Vec<Vec<f64>> = Vec::new();
    let mut order: Vec<usize> = Vec::new();
    let mut keep = vec![cfg.keep_per_observation.max(s + 1); t];
    let mut sorted = ActiveOrder::new(&rows, active.len(), t);
    let mut use_ipm = cfg.restricted_solver == RestrictedSolver::InteriorPoint;
    let may_switch = cfg.restricted_solver == RestrictedSolver::CuttingPlane;
    let cut_limit = cfg
        .max_cuts
        .saturating_mul((t / CUT_LIMIT_OBSERVATIONS).max(1));
    let mut last_gap = f64::INFINITY;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        count.rounds += 1;
        if deadline.is_some_and(|d| Instant::now() >= d) && best_bound > f64::NEG_INFINITY {
            // The branch-and-bound's time is up: the bound so far stands.
            break;
        }
        let a = active.len();
        let mut warm = vec![0.0; a];
        warm[..best_y.len()].copy_from_slice(&best_y);
        let r_tol = restricted_tol(tol, last_gap);
        let pr = Pruned::from_order(&rows, a, t, rho, &keep, &sorted);
        use_ipm |= may_switch && a > CUT_MAX_ACTIVE && a * a > pr.pairs();
        let fast = match cfg.restricted_solver {
            _ if use_ipm => ipm::solve_restricted(&rows, a, t, s, rho, &pr, r_tol),
            // A master LP that Clarabel cannot solve either (badly scaled cuts) is a stall:
            // the interior point, then Clarabel on the restricted LP itself, take the round.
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
            )
            .unwrap_or(None),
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
                // Cutting planes stalled: the interior point, for this round and the rest (the
                // instance is a hard one); then Clarabel.
                let ip = (!use_ipm && cfg.restricted_solver == RestrictedSolver::CuttingPlane)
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
        if sol.primal < best_primal {
            best_primal = sol.primal;
            best_y = sol.y.clone();
            best_frac = sol.fractional;
        }
        // Observations whose slack is in use at the restricted optimum (their kept candidates
        // hold less than a unit of y) may need more candidates kept: grow those, and only
        // those, before the next restricted LP. Grow them right away when they are many (an
        // observation at a time would take a round each); otherwise only once no candidate
        // prices out (growing changes the restricted LP, which costs the cutting planes their
        // warm start).
        let short = slack_users(&rows, t, rho, &sol.y, &keep, &sorted);
        let grew = short.len() * GROW_EAGER_FRACTION >= t && grow_keep(&mut keep, &short, a);
        let mut v = sol.v;
        let bound = node_bound(src, node, &mut v, rho, &mut g, &mut scratch);
        *passes += 1;
        if bound > best_bound {
            best_bound = bound;
            best_v.clone_from(&v);
            best_g.clone_from(&g);
        }
        let ub = best_primal.min(cutoff);
        last_gap = rel(ub - best_bound, ub);
        if last_gap <= tol {
            break;
        }
        if branch_gap.is_some_and(|g| {
            best_primal < cutoff && rel(best_primal - best_bound, best_primal) <= g
        }) {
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
        order.extend((0..n).filter(|&k| !in_active[k] && !node.fixed[k] && g[k] > thr));
        if order.is_empty() {
            // No candidate prices out: the gap left comes from the pruned observations whose
            // slack is in use, whose lists have just grown; or nothing is left.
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
        order.truncate(cfg.columns_per_iteration.max(s));
        for &k in order.iter() {
            in_active[k] = true;
            active.push(k);
            let old = rows.len();
            rows.resize(old + t, 0.0);
            fetch(src, node, k, &mut rows[old..]);
        }
        sorted.extend(&rows, active.len(), t);
    }
    let mut y = vec![0.0; active.len()];
    let m = best_y.len().min(y.len());
    y[..m].copy_from_slice(&best_y[..m]);
    Ok(LpRun {
        primal: best_primal,
        bound: best_bound,
        y,
        active,
        fractional: best_frac,
        v: best_v,
        gains: best_g,
        iterations,
    })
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
