//! Row access to the loss matrix (dense view or oracle) and deterministic parallel passes.

use ndarray::ArrayView2;
use rayon::prelude::*;

use crate::LossOracle;

/// Rows per parallel task. Fixed, so that every per-candidate result is computed by one
/// sequential loop whatever the number of threads: passes are bit-for-bit deterministic.
const CHUNK: usize = 16;

/// Where losses come from.
#[derive(Clone, Copy)]
pub(crate) enum Source<'a> {
    /// A dense `N x T` view (any layout).
    Dense(ArrayView2<'a, f64>),
    /// Blocks of rows computed on the fly.
    Oracle(&'a dyn LossOracle),
}

impl Source<'_> {
    pub(crate) fn n(&self) -> usize {
        match self {
            Source::Dense(m) => m.nrows(),
            Source::Oracle(o) => o.n_candidates(),
        }
    }

    pub(crate) fn t(&self) -> usize {
        match self {
            Source::Dense(m) => m.ncols(),
            Source::Oracle(o) => o.n_observations(),
        }
    }

    /// Copies row `k` into `out` (`len == T`).
    pub(crate) fn fetch_row(&self, k: usize, out: &mut [f64]) {
        match self {
            Source::Dense(m) => {
                let row = m.row(k);
                match row.as_slice() {
                    Some(s) => out.copy_from_slice(s),
                    None => out.iter_mut().zip(row.iter()).for_each(|(o, &x)| *o = x),
                }
            }
            Source::Oracle(o) => o.fill_rows(k..k + 1, out),
        }
    }

    /// One pass over all rows: `per_row(k, row, out_k)` with `out_k = &mut out[k*width..(k+1)*width]`.
    pub(crate) fn pass<F>(&self, width: usize, out: &mut [f64], per_row: F)
    where
        F: Fn(usize, &[f64], &mut [f64]) + Sync,
    {
        let t = self.t();
        self.pass_blocks(width, out, |k0, block, outs| {
            for (r, o) in outs.chunks_mut(width).enumerate() {
                per_row(k0 + r, &block[r * t..(r + 1) * t], o);
            }
        });
    }

    /// `out[k] = sum_j f(L_kj, j)` for every row `k` whose `skip(k)` is false (0 for the
    /// others), each a plain serial sum over `j = 0, 1, ...` from 0 (the same value as such a
    /// loop, bit for bit); four rows are summed together, so that four independent chains of
    /// additions proceed at once instead of one waiting on each addition.
    pub(crate) fn row_sums<S, F>(&self, out: &mut [f64], skip: S, f: F)
    where
        S: Fn(usize) -> bool + Sync,
        F: Fn(f64, usize) -> f64 + Sync,
    {
        let t = self.t();
        self.pass_blocks(1, out, |k0, block, outs| {
            let live: Vec<usize> = (0..outs.len()).filter(|&r| !skip(k0 + r)).collect();
            outs.iter_mut().for_each(|o| *o = 0.0);
            let row = |r: usize| &block[r * t..(r + 1) * t];
            let mut quads = live.chunks_exact(4);
            for q in &mut quads {
                let (r0, r1, r2, r3) = (row(q[0]), row(q[1]), row(q[2]), row(q[3]));
                let (mut a0, mut a1, mut a2, mut a3) = (0.0, 0.0, 0.0, 0.0);
                for j in 0..t {
                    a0 += f(r0[j], j);
                    a1 += f(r1[j], j);
                    a2 += f(r2[j], j);
                    a3 += f(r3[j], j);
                }
                outs[q[0]] = a0;
                outs[q[1]] = a1;
                outs[q[2]] = a2;
                outs[q[3]] = a3;
            }
            for &r in quads.remainder() {
                let mut a = 0.0;
                for (j, &l) in row(r).iter().enumerate() {
                    a += f(l, j);
                }
                outs[r] = a;
            }
        });
    }

    /// One pass over all rows in blocks of [`CHUNK`]: `per_block(k0, rows, outs)` with the
    /// block's rows `k0..` (row-major, `T` each) and their outputs (`width` each).
    pub(crate) fn pass_blocks<F>(&self, width: usize, out: &mut [f64], per_block: F)
    where
        F: Fn(usize, &[f64], &mut [f64]) + Sync,
    {
        let (n, t) = (self.n(), self.t());
        assert_eq!(out.len(), n * width, "pass output has the wrong length");
        let contiguous = match self {
            Source::Dense(m) => m.as_slice().is_some(),
            Source::Oracle(_) => false,
        };
        out.par_chunks_mut(CHUNK * width).enumerate().for_each_init(
            Vec::new,
            |buf: &mut Vec<f64>, (ci, outs)| {
                let k0 = ci * CHUNK;
                let rows = outs.len() / width;
                let block: &[f64] = if contiguous {
                    let Source::Dense(m) = self else {
                        unreachable!()
                    };
                    &m.as_slice().expect("contiguous")[k0 * t..(k0 + rows) * t]
                } else {
                    buf.resize(rows * t, 0.0);
                    match self {
                        Source::Dense(m) => {
                            for r in 0..rows {
                                let row = m.row(k0 + r);
                                buf[r * t..(r + 1) * t]
                                    .iter_mut()
                                    .zip(row.iter())
                                    .for_each(|(o, &x)| *o = x);
                            }
                        }
                        Source::Oracle(o) => o.fill_rows(k0..k0 + rows, &mut buf[..rows * t]),
                    }
                    &buf[..rows * t]
                };
                per_block(k0, block, outs);
            },
        );
        let _ = n;
    }
}

/// `g_k(v) = sum_t max(0, v_t - L_kt)` for every candidate: the dual "gain" of each candidate.
pub(crate) fn gains(src: &Source<'_>, v: &[f64], out: &mut [f64]) {
    src.row_sums(out, |_| false, |l, j| (v[j] - l).max(0.0));
}

/// [`gains`] for the candidates not `fixed` (0 for fixed ones, whose rows are not read when the
/// matrix is dense).
pub(crate) fn gains_free(src: &Source<'_>, v: &[f64], fixed: &[bool], out: &mut [f64]) {
    src.row_sums(out, |k| fixed[k], |l, j| (v[j] - l).max(0.0));
}

/// Sum of the `s` largest entries of `g` (all of them if `s >= len`), in a fixed order.
pub(crate) fn top_sum(g: &[f64], s: usize, scratch: &mut Vec<f64>) -> f64 {
    scratch.clear();
    scratch.extend_from_slice(g);
    let s = s.min(scratch.len());
    if s == 0 {
        return 0.0;
    }
    if s < scratch.len() {
        scratch.select_nth_unstable_by(s - 1, |a, b| b.total_cmp(a));
    }
    let mut top: Vec<f64> = scratch[..s].to_vec();
    top.sort_by(|a, b| b.total_cmp(a));
    top.iter().sum()
}

/// Dual bound of weak duality for any `v`: `sum_t min(v_t, rho) - (sum of the s largest g_k)`,
/// with `g_k = sum_t max(0, min(v_t, rho) - L_kt)`. Also returns the gains.
pub(crate) fn dual_bound(
    src: &Source<'_>,
    v: &mut [f64],
    rho: Option<f64>,
    s: usize,
    g: &mut [f64],
    scratch: &mut Vec<f64>,
) -> f64 {
    if let Some(rho) = rho {
        v.iter_mut().for_each(|x| *x = x.min(rho));
    }
    gains(src, v, g);
    v.iter().sum::<f64>() - top_sum(g, s, scratch)
}

/// The trivial bound `sum_t min(min_k L_kt, rho)` (dual point `v_t = min_k L_kt`, all gains 0).
/// Column minima are exact under any reduction order, so this is deterministic too.
pub(crate) fn trivial_bound(src: &Source<'_>, rho: Option<f64>) -> f64 {
    let (n, t) = (src.n(), src.t());
    let init = rho.unwrap_or(f64::INFINITY);
    let mins = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .fold(
            || (vec![init; t], Vec::new()),
            |(mut acc, mut buf): (Vec<f64>, Vec<f64>), ci| {
                let k0 = ci * CHUNK;
                let rows = CHUNK.min(n - k0);
                buf.resize(t, 0.0);
                for k in k0..k0 + rows {
                    src.fetch_row(k, &mut buf);
                    acc.iter_mut().zip(&buf).for_each(|(a, &l)| *a = a.min(l));
                }
                (acc, buf)
            },
        )
        .map(|(acc, _)| acc)
        .reduce(
            || vec![init; t],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, &y)| *x = x.min(y));
                a
            },
        );
    mins.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]

        /// `row_sums` (four rows at a time, blocks of rows in parallel) gives, bit for bit, the
        /// plain serial sum of each row, 0 for skipped rows, for a contiguous and a
        /// non-contiguous (transposed) dense source.
        #[test]
        fn row_sums_are_the_serial_sums(n in 1usize..40, t in 1usize..50, seed in 0u64..1000,
                                        skip_mod in 2usize..6) {
            let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            let mut next = move || {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((x >> 11) as f64 / (1u64 << 53) as f64) * 10.0 - 3.0
            };
            let m = Array2::from_shape_fn((n, t), |_| next());
            let v: Vec<f64> = (0..t).map(|_| next()).collect();
            let f = |l: f64, j: usize| (v[j] - l).max(0.0) * 1.000_000_1;
            let skip = |k: usize| k % skip_mod == 1;
            let serial: Vec<f64> = (0..n)
                .map(|k| {
                    if skip(k) {
                        return 0.0;
                    }
                    let mut a = 0.0;
                    for j in 0..t {
                        a += f(m[(k, j)], j);
                    }
                    a
                })
                .collect();
            let mt = m.t().to_owned();
            for src in [Source::Dense(m.view()), Source::Dense(mt.t())] {
                let mut out = vec![f64::NAN; n];
                src.row_sums(&mut out, skip, f);
                for k in 0..n {
                    prop_assert_eq!(out[k].to_bits(), serial[k].to_bits(), "row {}", k);
                }
            }
        }
    }
}
