//! Branch-and-price on the candidates' `y` after the LP: proves the integer optimum where the
//! LP optimum is fractional.
//!
//! A node fixes some candidates out (`y_k = 0`) and some in (`y_k = 1`); its LP is solved by the
//! column generation of `colgen.rs` (candidates are priced at every node, so a node's bound is
//! over all its free candidates), and certified by its Lagrangian bound, valid for any dual
//! point. Nodes are taken best bound first (ties: deepest first), evaluated lazily under their
//! parent's bound; a node whose bound is within the requested gap of the incumbent is pruned.
//! The incumbent is improved by rounding each node's LP point (the fixed-in candidates plus the
//! largest `y`) and, when that beats it, by the swap local search. Lagrangian reduced-cost
//! fixing at every node: with the node's dual point, forcing a candidate in (out) changes the
//! bound by a closed-form amount; when that alone reaches the cutoff the candidate is fixed out
//! (in) for the whole subtree. With few modes (`CHAIN_MAX_MODES`) the root branches on the
//! candidates one by one instead (child `i`: the `i`-th by gain in, the earlier ones out), and a
//! node with one mode left is solved exactly by one pass. See `docs/selection.md`.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::rc::Rc;
use std::time::{Duration, Instant};

use crate::colgen::{self, LpRun, Node, RoundCounts};
use crate::integer::{self, IntegerState};
use crate::source::Source;
use crate::{SelectConfig, SelectError};

/// Why the search stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Stop {
    /// Every open node was pruned: the incumbent is optimal within the requested gap.
    Proved,
    /// `SelectConfig::integer_time_limit` was reached.
    TimeLimit,
    /// `SelectConfig::max_nodes` was reached.
    NodeLimit,
}

/// The result of the search.
pub(crate) struct Outcome {
    /// The best integer solution found (never worse than the one given).
    pub st: IntegerState,
    /// Proved lower bound on the integer optimum (at least the root LP bound).
    pub bound: f64,
    /// Nodes whose LP was solved (the root's, solved before, counts as one).
    pub nodes: usize,
    pub stop: Stop,
}

/// An open node: its fixings, its parent's bound and LP point (warm start).
struct Open {
    bound: f64,
    depth: usize,
    seq: usize,
    /// Fixed out, and fixed in (ascending).
    zeros: Vec<usize>,
    ones: Vec<usize>,
    /// The parent's LP (active candidates and point), or this node's own when already solved
    /// (the root).
    active: Vec<usize>,
    y: Vec<f64>,
    solved: Option<LpRun>,
    /// A child of a chain branching (`CHAIN_MAX_MODES`) and its position `i` in the chain:
    /// the chain's fixed-out candidates and `order[..i]` are fixed out too (`order[i]` is in
    /// `ones`). Shared by all children.
    chain: Option<(Rc<Chain>, usize)>,
}

/// The candidates of a chain branching, shared by its children.
struct Chain {
    /// Fixed out at the parent (sorted).
    zeros: Vec<usize>,
    /// The free candidates, by decreasing gain.
    order: Vec<usize>,
}

impl PartialEq for Open {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Open {
    /// The heap's top is the least bound, then the deepest, then the oldest.
    fn cmp(&self, o: &Self) -> Ordering {
        o.bound
            .total_cmp(&self.bound)
            .then(self.depth.cmp(&o.depth))
            .then(o.seq.cmp(&self.seq))
    }
}

/// At the root, with at most this many modes, the search branches on the candidates one by one
/// ("chain" branching): child `i` fixes the `i`-th free candidate (by decreasing gain at the
/// root's dual point) in and every earlier one out, so the children partition the selections
/// that contain a free candidate. Fixing a candidate in tightens the LP far more than fixing one
/// out where `s` is small (a third of the budget is spent), and most children are pruned by
/// their LP at once.
const CHAIN_MAX_MODES: usize = 4;

/// The least bound that lets a node be pruned against the incumbent cost `ub`.
fn cutoff(ub: f64, tol: f64) -> f64 {
    ub - tol * ub.abs().max(1e-12)
}

/// Lagrangian reduced-cost fixing at a node: with its dual point's gains `g` (0 for fixed
/// candidates) and bound `q = sum v' - (sum of the s' largest free gains)`, forcing a free
/// candidate `k` outside the top `s'` in gives the bound `q + g_(s') - g_k`, forcing one of the
/// top `s'` out gives `q + g_k - g_(s'+1)` (`g_(i)` the `i`-th largest free gain). Returns the
/// candidates whose forced bound reaches `cut`: fixed out, and fixed in.
fn reduced_cost_fixing(node: &Node, g: &[f64], q: f64, cut: f64) -> (Vec<usize>, Vec<usize>) {
    let mut free: Vec<usize> = (0..g.len()).filter(|&k| !node.fixed[k]).collect();
    free.sort_by(|&p, &r| g[r].total_cmp(&g[p]).then(p.cmp(&r)));
    let s = node.s;
    let at = |i: usize| free.get(i).map_or(0.0, |&k| g[k]);
    let (g_s, g_next) = (at(s.saturating_sub(1)), at(s));
    let (mut zeros, mut ones) = (Vec::new(), Vec::new());
    for (rank, &k) in free.iter().enumerate() {
        if rank >= s {
            if q + g_s - g[k] >= cut {
                zeros.push(k);
            }
        } else if q + g[k] - g_next >= cut {
            ones.push(k);
        }
    }
    (zeros, ones)
}

/// Bounds of the children of a chain branching at the root, at its dual point (gains `g`,
/// `sv = sum_t v'_t`): child `i` fixes `order[i]` and `ones` in and `order[..i]` out, so a
/// selection in it costs at least `sv - g(ones) - g_{order[i]} - (the s - |ones| - 1 largest
/// gains after i)` (weak duality: `F(S) >= sv - sum_{k in S} g_k`, and `order` is by decreasing
/// gain, so those are the next ones). The bounds are non-decreasing in `i`; the children from
/// the first whose bound reaches `cut` on are left out (pruned), so this returns the bounds of
/// those kept.
fn chain_bounds(
    g: &[f64],
    sv: f64,
    ones: &[usize],
    order: &[usize],
    s: usize,
    cut: f64,
) -> Vec<f64> {
    let base = sv - ones.iter().map(|&k| g[k]).sum::<f64>();
    let rest = s - ones.len() - 1;
    let mut out = Vec::new();
    for i in 0..order.len() {
        let next: f64 = order[i + 1..order.len().min(i + 1 + rest)]
            .iter()
            .map(|&k| g[k])
            .sum();
        let b = base - g[order[i]] - next;
        if b >= cut {
            break;
        }
        out.push(b);
    }
    out
}

/// The subproblem of an open node.
fn node_of(src: &Source<'_>, cfg: &SelectConfig, zeros: &[usize], ones: &[usize]) -> Node {
    let (n, t) = (src.n(), src.t());
    let mut fixed = vec![false; n];
    zeros.iter().chain(ones).for_each(|&k| fixed[k] = true);
    let caps = (!ones.is_empty()).then(|| {
        let mut caps = vec![cfg.outlier_cost.unwrap_or(f64::INFINITY); t];
        let mut row = vec![0.0; t];
        for &k in ones {
            src.fetch_row(k, &mut row);
            caps.iter_mut().zip(&row).for_each(|(c, &l)| *c = c.min(l));
        }
        caps
    });
    Node {
        fixed,
        ones: ones.to_vec(),
        caps,
        s: cfg.modes - ones.len(),
    }
}

/// Sorted union of `a` and `b`.
fn union(a: &[usize], b: &[usize]) -> Vec<usize> {
    let mut u: Vec<usize> = a.iter().chain(b).copied().collect();
    u.sort_unstable();
    u.dedup();
    u
}

/// Searches from the root LP `root` (bound, point, dual point and gains; `root_bound` its
/// bound, possibly raised by another certificate) and the incumbent `st`, until every node is
/// pruned or a limit is reached.
#[allow(clippy::too_many_arguments)]
pub(crate) fn search(
    src: &Source<'_>,
    cfg: &SelectConfig,
    root: LpRun,
    root_bound: f64,
    mut st: IntegerState,
    count: &mut RoundCounts,
    passes: &mut usize,
) -> Result<Outcome, SelectError> {
    let started = Instant::now();
    let (s, rho, tol) = (cfg.modes, cfg.outlier_cost, cfg.gap_tolerance);
    let mut heap = BinaryHeap::new();
    let mut seq = 0;
    heap.push(Open {
        bound: root_bound,
        depth: 0,
        seq,
        zeros: Vec::new(),
        ones: Vec::new(),
        active: Vec::new(),
        y: Vec::new(),
        solved: Some(root),
        chain: None,
    });
    let mut nodes = 0;
    let mut stop = Stop::Proved;
    // Least bound of a subtree given up on (none should be: see the branching below).
    let mut unresolved = f64::INFINITY;
    while let Some(open) = heap.pop() {
        if open.bound >= cutoff(st.cost, tol) {
            // Every open node's bound is at least this one's: all pruned.
            heap.push(open);
            break;
        }
        if nodes >= cfg.max_nodes {
            stop = Stop::NodeLimit;
            heap.push(open);
            break;
        }
        if started.elapsed().as_secs_f64() >= cfg.integer_time_limit {
            stop = Stop::TimeLimit;
            heap.push(open);
            break;
        }
        nodes += 1;
        let open_zeros = match &open.chain {
            Some((chain, i)) => union(&union(&open.zeros, &chain.zeros), &chain.order[..*i]),
            None => open.zeros.clone(),
        };
        let node = node_of(src, cfg, &open_zeros, &open.ones);
        if node.s == 0 {
            // A leaf: the fixed-in candidates are the solution.
            let leaf = IntegerState::new(src, open.ones.clone(), rho);
            if leaf.cost < st.cost {
                st = leaf;
            }
            continue;
        }
        if node.s == 1 && open.solved.is_none() {
            // One candidate left to choose: the node is solved exactly by one pass (the best
            // free candidate under the caps of the fixed-in ones; adding one never costs more).
            let mut out = vec![0.0; src.n()];
            let caps = node.caps.as_deref();
            let base = rho.unwrap_or(f64::INFINITY);
            src.pass(1, &mut out, |k, row, o| {
                o[0] = if node.fixed[k] {
                    f64::INFINITY
                } else {
                    match caps {
                        Some(c) => row.iter().zip(c).map(|(&l, &c)| l.min(c)).sum(),
                        None => row.iter().map(|&l| l.min(base)).sum(),
                    }
                };
            });
            *passes += 1;
            let best = (0..src.n())
                .filter(|&k| !node.fixed[k])
                .min_by(|&a, &b| out[a].total_cmp(&out[b]).then(a.cmp(&b)));
            let leaf = IntegerState::new(
                src,
                union(&node.ones, &best.into_iter().collect::<Vec<_>>()),
                rho,
            );
            if leaf.cost < st.cost {
                st = leaf;
            }
            continue;
        }
        let run = match open.solved {
            Some(run) => run,
            None => {
                let mut start: Vec<usize> = open
                    .active
                    .iter()
                    .copied()
                    .filter(|&k| !node.fixed[k])
                    .collect();
                let y0: Vec<f64> = open
                    .active
                    .iter()
                    .zip(&open.y)
                    .filter(|(k, _)| !node.fixed[**k])
                    .map(|(_, &y)| y)
                    .collect();
                if start.is_empty() {
                    // Nothing of the parent's LP is left: any free candidate starts it.
                    match (0..src.n()).find(|&k| !node.fixed[k]) {
                        Some(k) => start.push(k),
                        None => continue,
                    }
                }
                let gap = Some(colgen::BRANCH_GAP.max(tol));
                let deadline = Duration::try_from_secs_f64(cfg.integer_time_limit)
                    .ok()
                    .and_then(|d| started.checked_add(d));
                colgen::solve_lp(
                    src, cfg, &node, start, &y0, st.cost, gap, deadline, count, passes,
                )?
            }
        };
        // Incumbent: the fixed-in candidates and the largest y of the node's LP point.
        let mut idx: Vec<usize> = (0..run.active.len()).filter(|&i| run.y[i] > 1e-9).collect();
        idx.sort_by(|&p, &q| {
            run.y[q]
                .total_cmp(&run.y[p])
                .then(run.active[p].cmp(&run.active[q]))
        });
        idx.truncate(node.s);
        let rounded = union(
            &node.ones,
            &idx.iter().map(|&i| run.active[i]).collect::<Vec<_>>(),
        );
        if rounded != st.selected && !rounded.is_empty() {
            let mut cand = IntegerState::new(src, rounded, rho);
            if cand.cost < st.cost {
                if cfg.local_search {
                    cand = integer::local_search(src, cand, s, rho, cfg.max_swap_passes, passes);
                }
                st = cand;
            }
        }
        let cut = cutoff(st.cost, tol);
        // The parent's bound holds for the whole subtree too.
        let bound = run.bound.max(open.bound);
        if bound >= cut {
            continue;
        }
        if run.v.is_empty() {
            unresolved = unresolved.min(bound);
            continue;
        }
        let (zeros, ones) = reduced_cost_fixing(&node, &run.gains, run.bound, cut);
        let zeros = union(&open_zeros, &zeros);
        let ones = union(&open.ones, &ones);
        if open.depth == 0 && s <= CHAIN_MAX_MODES && ones.len() < s {
            // Chain branching over the free candidates, by decreasing gain at the root's dual
            // point (its children's bounds there end the chain where they reach `cut`).
            let g = &run.gains;
            let mut order: Vec<usize> = (0..src.n())
                .filter(|k| zeros.binary_search(k).is_err() && ones.binary_search(k).is_err())
                .collect();
            order.sort_by(|&p, &r| g[r].total_cmp(&g[p]).then(p.cmp(&r)));
            let sv: f64 = run.v.iter().sum();
            let bounds = chain_bounds(g, sv, &ones, &order, s, cut);
            let chain = Rc::new(Chain { zeros, order });
            for (i, b) in bounds.into_iter().enumerate() {
                seq += 1;
                heap.push(Open {
                    bound: b.max(bound),
                    depth: 1,
                    seq,
                    zeros: Vec::new(),
                    ones: union(&ones, &[chain.order[i]]),
                    active: run.active.clone(),
                    y: run.y.clone(),
                    solved: None,
                    chain: Some((Rc::clone(&chain), i)),
                });
            }
            continue;
        }
        // Branch on the free candidate whose y is closest to 1/2 (ties: the lowest index); if
        // the LP point is integral (its certificate fell short), on the largest y.
        let free = |k: &usize| zeros.binary_search(k).is_err() && ones.binary_search(k).is_err();
        let pick = run
            .active
            .iter()
            .zip(&run.y)
            .filter(|(k, _)| free(k))
            .map(|(&k, &y)| (k, y))
            .filter(|&(_, y)| y > 1e-6 && y < 1.0 - 1e-6)
            .min_by(|a, b| {
                (a.1 - 0.5)
                    .abs()
                    .total_cmp(&(b.1 - 0.5).abs())
                    .then(a.0.cmp(&b.0))
            })
            .or_else(|| {
                run.active
                    .iter()
                    .zip(&run.y)
                    .filter(|(k, _)| free(k))
                    .map(|(&k, &y)| (k, y))
                    .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
            });
        let children: Vec<(Vec<usize>, Vec<usize>)> = match pick {
            Some((k, _)) => vec![
                (zeros.clone(), union(&ones, &[k])),
                (union(&zeros, &[k]), ones.clone()),
            ],
            // No free active candidate: only the fixings changed (or nothing is left).
            None if zeros != open.zeros || ones != open.ones => vec![(zeros, ones)],
            None => {
                unresolved = unresolved.min(bound);
                Vec::new()
            }
        };
        for (zeros, ones) in children {
            if ones.len() > s {
                continue;
            }
            seq += 1;
            heap.push(Open {
                bound,
                depth: open.depth + 1,
                seq,
                zeros,
                ones,
                active: run.active.clone(),
                y: run.y.clone(),
                solved: None,
                chain: None,
            });
        }
    }
    let open_min = heap
        .iter()
        .map(|o| o.bound)
        .fold(unresolved, f64::min)
        .min(st.cost);
    if stop == Stop::Proved && open_min < cutoff(st.cost, tol) {
        // A subtree was given up on: not proved (its bound is reported).
        stop = Stop::NodeLimit;
    }
    Ok(Outcome {
        bound: open_min,
        st,
        nodes,
        stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};

    /// `{0, 1, 4}` losses (`n x t`), a random dual point `v` and its gains.
    fn random_case(seed: u64, n: usize, t: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let loss: Vec<f64> = (0..n * t)
            .map(|_| [0.0, 1.0, 4.0][r.random_range(0..3)])
            .collect();
        let v: Vec<f64> = (0..t).map(|_| r.random_range(0.0..5.0)).collect();
        let g: Vec<f64> = (0..n)
            .map(|k| (0..t).map(|j| (v[j] - loss[k * t + j]).max(0.0)).sum())
            .collect();
        (loss, v, g)
    }

    /// The cost of selecting `set` (no outlier cost).
    fn brute_cost(loss: &[f64], t: usize, set: &[usize]) -> f64 {
        (0..t)
            .map(|j| {
                set.iter()
                    .map(|&k| loss[k * t + j])
                    .fold(f64::INFINITY, f64::min)
            })
            .sum()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The chain's child bounds are sound: for any dual point, every selection (at most `s`
        /// candidates) that contains the fixed-in ones and some chain candidate belongs to the
        /// child of its first chain candidate, and costs at least that child's bound, or at
        /// least the cutoff when that child was left out (brute force over all subsets).
        #[test]
        fn chain_bounds_are_sound(seed in 0u64..1_000_000, n in 2usize..8, t in 1usize..10,
                                  s in 1usize..4, n_ones in 0usize..3, margin in 0.0f64..3.0) {
            let s = s.min(n);
            let n_ones = n_ones.min(s - 1);
            let (loss, v, g) = random_case(seed, n, t);
            let sv: f64 = v.iter().sum();
            let ones: Vec<usize> = (0..n_ones).collect();
            let mut order: Vec<usize> = (n_ones..n).collect();
            order.sort_by(|&p, &q| g[q].total_cmp(&g[p]).then(p.cmp(&q)));
            let mut sorted = g.clone();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let cut = sv - sorted[..s].iter().sum::<f64>() + margin;
            let bounds = chain_bounds(&g, sv, &ones, &order, s, cut);
            for w in bounds.windows(2) {
                prop_assert!(w[0] <= w[1]);
            }
            let cost = |set: &[usize]| brute_cost(&loss, t, set);
            for mask in 1u32..(1 << n) {
                let set: Vec<usize> = (0..n).filter(|&k| mask & (1 << k) != 0).collect();
                if set.len() > s || ones.iter().any(|k| !set.contains(k)) {
                    continue;
                }
                let Some(i) = order.iter().position(|k| set.contains(k)) else { continue };
                let c = cost(&set);
                let need = bounds.get(i).copied().unwrap_or(cut);
                prop_assert!(c >= need - 1e-9, "set {set:?} costs {c} < {need} (child {i})");
            }
        }

        /// Reduced-cost fixing is sound: for any dual point `v` and any cutoff, every integer
        /// solution (at most `s` candidates) that contains a candidate fixed out, or misses one
        /// fixed in, costs at least the cutoff (brute force over all subsets).
        #[test]
        fn reduced_cost_fixing_is_sound(seed in 0u64..1_000_000, n in 2usize..8, t in 1usize..10,
                                        s in 1usize..4, margin in 0.0f64..2.0) {
            let s = s.min(n);
            let (loss, v, g) = random_case(seed, n, t);
            let mut sorted = g.clone();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let q = v.iter().sum::<f64>() - sorted[..s].iter().sum::<f64>();
            let cut = q + margin;
            let node = Node::root(n, s);
            let (zeros, ones) = reduced_cost_fixing(&node, &g, q, cut);
            let cost = |set: &[usize]| brute_cost(&loss, t, set);
            for mask in 1u32..(1 << n) {
                let set: Vec<usize> = (0..n).filter(|&k| mask & (1 << k) != 0).collect();
                if set.len() > s {
                    continue;
                }
                let c = cost(&set);
                // Weak duality first (the premise of the fixing).
                prop_assert!(c >= q - 1e-9);
                if set.iter().any(|k| zeros.contains(k)) || ones.iter().any(|k| !set.contains(k)) {
                    prop_assert!(c >= cut - 1e-9, "set {set:?} costs {c} < cut {cut}");
                }
            }
        }
    }
}
