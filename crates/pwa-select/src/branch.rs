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
//! (in) for the whole subtree. See `docs/selection.md`.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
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
        let node = node_of(src, cfg, &open.zeros, &open.ones);
        if node.s == 0 {
            // A leaf: the fixed-in candidates are the solution.
            let leaf = IntegerState::new(src, open.ones.clone(), rho);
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
        let zeros = union(&open.zeros, &zeros);
        let ones = union(&open.ones, &ones);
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

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Reduced-cost fixing is sound: for any dual point `v` and any cutoff, every integer
        /// solution (at most `s` candidates) that contains a candidate fixed out, or misses one
        /// fixed in, costs at least the cutoff (brute force over all subsets).
        #[test]
        fn reduced_cost_fixing_is_sound(seed in 0u64..1_000_000, n in 2usize..8, t in 1usize..10,
                                        s in 1usize..4, margin in 0.0f64..2.0) {
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let s = s.min(n);
            let loss: Vec<f64> = (0..n * t).map(|_| [0.0, 1.0, 4.0][r.random_range(0..3)]).collect();
            let v: Vec<f64> = (0..t).map(|_| r.random_range(0.0..5.0)).collect();
            let g: Vec<f64> = (0..n)
                .map(|k| (0..t).map(|j| (v[j] - loss[k * t + j]).max(0.0)).sum())
                .collect();
            let mut sorted = g.clone();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let q = v.iter().sum::<f64>() - sorted[..s].iter().sum::<f64>();
            let cut = q + margin;
            let node = Node::root(n, s);
            let (zeros, ones) = reduced_cost_fixing(&node, &g, q, cut);
            let cost = |set: &[usize]| -> f64 {
                (0..t)
                    .map(|j| set.iter().map(|&k| loss[k * t + j]).fold(f64::INFINITY, f64::min))
                    .sum()
            };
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
