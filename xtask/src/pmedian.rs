//! Seeded p-median instances for `cargo xtask bench-select --family pmedian`: candidates =
//! observations = vertices, loss = distance.
//!
//! Two kinds, both with `n` points uniform in the unit square (ChaCha8):
//!
//! * `graph`: a random geometric graph, each point joined to its `k` nearest (the union, so the
//!   graph is undirected) plus the edges of a Euclidean minimum spanning tree (so that it is
//!   connected), edge lengths the Euclidean distances; loss = shortest-path distance (Dijkstra
//!   from every vertex). Like the OR-Library instances of Beasley (1990), whose graphs have
//!   random edge lengths and shortest-path distances.
//! * `euclid`: the Euclidean distance between the points (a complete metric).
//!
//! Sizes and `p` follow the OR-Library's pattern: `n = 100..900`, `p` in
//! `{5, 10, n / 10, n / 5, n / 3}` (duplicates removed).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Kind of instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Shortest paths on a `k`-nearest-neighbour geometric graph.
    Graph,
    /// Euclidean distances.
    Euclid,
}

impl Kind {
    /// Parses `graph` or `euclid`.
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        match s {
            "graph" => Ok(Kind::Graph),
            "euclid" => Ok(Kind::Euclid),
            o => anyhow::bail!("p-median kind: expected graph or euclid, got {o}"),
        }
    }

    /// Short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Graph => "graph",
            Kind::Euclid => "euclid",
        }
    }
}

/// The values of `p` for `n` vertices: `{5, 10, n / 10, n / 5, n / 3}`, ascending, distinct,
/// each in `1..n`.
pub fn p_values(n: usize) -> Vec<usize> {
    let mut p: Vec<usize> = [5, 10, n / 10, n / 5, n / 3]
        .into_iter()
        .filter(|&p| p >= 1 && p < n)
        .collect();
    p.sort_unstable();
    p.dedup();
    p
}

fn points(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>(), rng.random::<f64>()])
        .collect()
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The `n x n` distance matrix of one instance (`k` = neighbours of the graph kind).
pub fn distances(kind: Kind, n: usize, k: usize, seed: u64) -> Array2<f64> {
    let pts = points(n, seed);
    match kind {
        Kind::Euclid => Array2::from_shape_fn((n, n), |(i, j)| dist(pts[i], pts[j])),
        Kind::Graph => graph_distances(&pts, k),
    }
}

fn graph_distances(pts: &[[f64; 2]], k: usize) -> Array2<f64> {
    let n = pts.len();
    let adj = adjacency(pts, k);
    let mut m = Array2::zeros((n, n));
    m.as_slice_mut()
        .expect("standard layout")
        .par_chunks_mut(n)
        .enumerate()
        .for_each(|(src, row)| dijkstra(&adj, src, row));
    m
}

/// The graph: `k` nearest of each point (union) plus a Euclidean minimum spanning tree.
fn adjacency(pts: &[[f64; 2]], k: usize) -> Vec<Vec<(usize, f64)>> {
    let n = pts.len();
    let mut adj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    let add = |adj: &mut Vec<Vec<(usize, f64)>>, i: usize, j: usize| {
        if i != j && !adj[i].iter().any(|&(m, _)| m == j) {
            let d = dist(pts[i], pts[j]);
            adj[i].push((j, d));
            adj[j].push((i, d));
        }
    };
    for i in 0..n {
        let mut near: Vec<(f64, usize)> = (0..n)
            .filter(|&j| j != i)
            .map(|j| (dist(pts[i], pts[j]), j))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, j) in near.iter().take(k) {
            add(&mut adj, i, j);
        }
    }
    // Prim's minimum spanning tree on the complete Euclidean graph: connectivity.
    let mut in_tree = vec![false; n];
    let mut best = vec![(f64::INFINITY, 0usize); n];
    if n > 0 {
        best[0] = (0.0, 0);
    }
    for _ in 0..n {
        let i = (0..n)
            .filter(|&i| !in_tree[i])
            .min_by(|&a, &b| best[a].0.total_cmp(&best[b].0))
            .expect("a vertex left");
        in_tree[i] = true;
        if i != best[i].1 {
            add(&mut adj, i, best[i].1);
        }
        for j in 0..n {
            let d = dist(pts[i], pts[j]);
            if !in_tree[j] && d < best[j].0 {
                best[j] = (d, i);
            }
        }
    }
    adj
}

/// Shortest-path distances from `src` into `out`.
fn dijkstra(adj: &[Vec<(usize, f64)>], src: usize, out: &mut [f64]) {
    out.iter_mut().for_each(|d| *d = f64::INFINITY);
    out[src] = 0.0;
    // Distances are non-negative: their bit patterns order like the values.
    let mut heap = BinaryHeap::new();
    heap.push(Reverse((0u64, src)));
    while let Some(Reverse((db, i))) = heap.pop() {
        let d = f64::from_bits(db);
        if d > out[i] {
            continue;
        }
        for &(j, w) in &adj[i] {
            let nd = d + w;
            if nd < out[j] {
                out[j] = nd;
                heap.push(Reverse((nd.to_bits(), j)));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dijkstra's distances equal Floyd-Warshall's on the same graph; the graph is connected
    /// (every distance finite), has every point's k nearest as neighbours, and distances are at
    /// least the straight line.
    #[test]
    fn graph_distances_are_shortest_paths() {
        let (n, k) = (60, 3);
        let pts = points(n, 3);
        let adj = adjacency(&pts, k);
        let m = graph_distances(&pts, k);
        let mut fw = Array2::from_elem((n, n), f64::INFINITY);
        for (i, edges) in adj.iter().enumerate() {
            fw[(i, i)] = 0.0;
            assert!(edges.len() >= k);
            for &(j, w) in edges {
                fw[(i, j)] = w;
            }
        }
        for l in 0..n {
            for i in 0..n {
                for j in 0..n {
                    let via = fw[(i, l)] + fw[(l, j)];
                    if via < fw[(i, j)] {
                        fw[(i, j)] = via;
                    }
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                assert!(m[(i, j)].is_finite());
                assert!((fw[(i, j)] - m[(i, j)]).abs() < 1e-12, "{i} {j}");
                assert!(m[(i, j)] >= dist(pts[i], pts[j]) - 1e-12);
            }
        }
    }

    #[test]
    fn p_values_follow_the_pattern() {
        assert_eq!(p_values(100), vec![5, 10, 20, 33]);
        assert_eq!(p_values(900), vec![5, 10, 90, 180, 300]);
        assert_eq!(p_values(12), vec![1, 2, 4, 5, 10]);
    }
}
