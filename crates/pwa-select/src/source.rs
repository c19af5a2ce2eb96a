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
                for r in 0..rows {
                    per_row(
                        k0 + r,
                        &block[r * t..(r + 1) * t],
                        &mut outs[r * width..(r + 1) * width],
                    );
                }
            },
        );
        let _ = n;
    }
}

/// `g_k(v) = sum_t max(0, v_t - L_kt)` for every candidate: the dual "gain" of each candidate.
pub(crate) fn gains(src: &Source<'_>, v: &[f64], out: &mut [f64]) {
    src.pass(1, out, |_, row, o| {
        let mut acc = 0.0;
        for (&l, &vt) in row.iter().zip(v) {
            acc += (vt - l).max(0.0);
        }
        o[0] = acc;
    });
}

/// [`gains`] for the candidates not `fixed` (0 for fixed ones, whose rows are not read when the
/// matrix is dense).
pub(crate) fn gains_free(src: &Source<'_>, v: &[f64], fixed: &[bool], out: &mut [f64]) {
    src.pass(1, out, |k, row, o| {
        if fixed[k] {
            o[0] = 0.0;
            return;
        }
        let mut acc = 0.0;
        for (&l, &vt) in row.iter().zip(v) {
            acc += (vt - l).max(0.0);
        }
        o[0] = acc;
    });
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
