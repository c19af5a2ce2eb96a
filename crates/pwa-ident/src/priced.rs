//! The selection over every candidate with most loss rows never computed
//! ([`crate::candidates::Sampling::Priced`]).
//!
//! The candidates are all fitted (a local fit is cheap), but the loss rows of only `initial`
//! evenly spaced ones are computed and given to the selection. The others form a finite family
//! behind [`pwa_select::CandidateGenerator`]: under the LP's dual point `v` each omitted
//! candidate `k` is priced by its gain `g_k = sum_t max(0, v_t - L_kt)` (one fused pass over
//! the data per candidate, no row stored), those with `g_k > lam` (negative reduced cost) enter,
//! the best `per_round` first, and the LP is solved again, warm, until none does. Then the
//! largest omitted gain is at most `lam`, so the LP bound covers every candidate, and the
//! integer bound is lowered where needed to cover the omitted too
//! ([`pwa_select::select_with_generator`]). If that certificate cannot be had within the
//! memory of `max_rows` rows, the caller falls back to all rows.

use ndarray::{Array2, ArrayView2, ArrayView3, ArrayViewMut2, Axis};
use pwa_select::{CandidateGenerator, GenerationRequest, SelectConfig, Selection};
use rayon::prelude::*;

use crate::IdentError;
use crate::loss::{LossKind, loss_matrix_into};

/// Observations per block of the fused gain kernel.
const BLOCK: usize = 256;

/// Candidates priced together over each block of observations (`gains`): the block's data
/// (`BLOCK x (m + q)` values) is read from memory once for all of them.
const TILE: usize = 16;

/// The omitted candidates of a fitted family, priced on demand.
///
/// Pricing is exact where it matters and skipped where a bound settles it: for any two dual
/// points, `g_k(v') <= g_k(v) + D` with `D = sum_t max(0, v'_t - v_t)` (each term
/// `max(0, v_t - L)` is 1-Lipschitz and non-decreasing in `v_t`), so every omitted candidate
/// keeps an upper bound of its gain, moved by `D` when the duals move, and is priced again only
/// when its bound exceeds the entering threshold.
struct Family<'a> {
    thetas: ArrayView3<'a, f64>,
    regressors: ArrayView2<'a, f64>,
    targets: ArrayView2<'a, f64>,
    /// Regressor columns, then target columns, each `T` long.
    columns: Vec<Vec<f64>>,
    kind: LossKind,
    /// Candidates not given yet, ascending.
    omitted: Vec<usize>,
    /// Upper bound of each omitted candidate's gain under `bound_duals` (`+inf`: never priced).
    bounds: Vec<f64>,
    /// The dual point of `bounds`.
    bound_duals: Option<Vec<f64>>,
    /// Family index of each row given (the initial ones first).
    present: Vec<usize>,
    /// Most rows the selection may hold.
    max_rows: usize,
}

impl Family<'_> {
    /// Moves the bounds to the dual point `v`.
    fn refresh(&mut self, v: &[f64]) {
        if let Some(old) = &self.bound_duals {
            if old.as_slice() == v {
                return;
            }
            let d: f64 = v.iter().zip(old).map(|(a, b)| (a - b).max(0.0)).sum();
            // A little slack for the rounding of the sums.
            self.bounds
                .iter_mut()
                .for_each(|b| *b = (*b + d) * (1.0 + 1e-12) + 1e-300);
        }
        self.bound_duals = Some(v.to_vec());
    }

    /// Prices the omitted candidates at positions `which` exactly under `v` (their bounds
    /// become their gains).
    fn reprice(&mut self, which: &[usize], v: &[f64]) {
        let (m, q) = (self.regressors.ncols(), self.targets.ncols());
        let (cols, ys) = self.columns.split_at(m);
        let (thetas, kind, omitted) = (self.thetas, self.kind, &self.omitted);
        let mut g = vec![0.0; which.len()];
        which
            .par_chunks(TILE)
            .zip(g.par_chunks_mut(TILE))
            .for_each(|(tile, out)| {
                let th: Vec<ArrayView2<f64>> = tile
                    .iter()
                    .map(|&i| thetas.index_axis(Axis(0), omitted[i]))
                    .collect();
                gains(&th, cols, &ys[..q], kind, v, out);
            });
        for (&i, g) in which.iter().zip(g) {
            self.bounds[i] = g;
        }
    }
}

/// `sum_t max(0, v_t - L_kt)` for each candidate `k` of `thetas` (into `out`), its losses
/// computed by the arithmetic of [`crate::loss::observation_loss`] (the same values),
/// observations in blocks of [`BLOCK`]. The candidates of one call share each block of the data
/// while it is in cache (read from memory once for all of them, not once per candidate); each
/// candidate's sums are those of a call with it alone, bit for bit (`docs/pwarx.md`).
fn gains(
    thetas: &[ArrayView2<f64>],
    cols: &[Vec<f64>],
    ys: &[Vec<f64>],
    kind: LossKind,
    v: &[f64],
    out: &mut [f64],
) {
    if ys.len() == 1 {
        // One output and few regressors (the usual PWARX case): the fused kernel.
        let sq = |e: f64| e * e;
        let any = |e: f64| kind.of_component(e);
        let y = &ys[0];
        let squared = kind == LossKind::Squared;
        match cols.len() {
            1 if squared => return gains_fused::<1>(thetas, cols, y, sq, v, out),
            2 if squared => return gains_fused::<2>(thetas, cols, y, sq, v, out),
            3 if squared => return gains_fused::<3>(thetas, cols, y, sq, v, out),
            4 if squared => return gains_fused::<4>(thetas, cols, y, sq, v, out),
            1 => return gains_fused::<1>(thetas, cols, y, any, v, out),
            2 => return gains_fused::<2>(thetas, cols, y, any, v, out),
            3 => return gains_fused::<3>(thetas, cols, y, any, v, out),
            4 => return gains_fused::<4>(thetas, cols, y, any, v, out),
            _ => {}
        }
    }
    gains_general(thetas, cols, ys, kind, v, out);
}

/// [`gains`] for one output and `M` regressors, with the same arithmetic in the same order
/// (so bit for bit the same sums): per observation the prediction `theta_M + sum_i theta_i
/// x_i` (in the order of `i`), the loss `0 + loss(y - prediction)`, and `max(0, v_t - loss)`
/// added to accumulator `t mod 8`; but each observation's loss is formed in registers, eight
/// observations at a time, instead of in passes over a block's buffers (`M` a constant, so
/// the loop over the regressors is unrolled and the eight observations vectorize).
fn gains_fused<const M: usize>(
    thetas: &[ArrayView2<f64>],
    cols: &[Vec<f64>],
    y: &[f64],
    loss: impl Fn(f64) -> f64,
    v: &[f64],
    out: &mut [f64],
) {
    let t = v.len();
    let cols: [&[f64]; M] = std::array::from_fn(|i| &cols[i][..t]);
    let y = &y[..t];
    let coefs: Vec<([f64; M], f64)> = thetas
        .iter()
        .map(|th| (std::array::from_fn(|i| th[[i, 0]]), th[[M, 0]]))
        .collect();
    let mut accs = vec![[0.0f64; 8]; thetas.len()];
    let mut t0 = 0;
    while t0 < t {
        let len = BLOCK.min(t - t0);
        let full = len - len % 8;
        for ((c, icpt), acc) in coefs.iter().zip(accs.iter_mut()) {
            let mut b = t0;
            while b < t0 + full {
                let x: [&[f64; 8]; M] =
                    std::array::from_fn(|r| cols[r][b..b + 8].try_into().expect("8 values"));
                let y8: &[f64; 8] = y[b..b + 8].try_into().expect("8 values");
                let v8: &[f64; 8] = v[b..b + 8].try_into().expect("8 values");
                let mut p = [*icpt; 8];
                for r in 0..M {
                    for i in 0..8 {
                        p[i] += c[r] * x[r][i];
                    }
                }
                for i in 0..8 {
                    let d = v8[i] - (0.0 + loss(y8[i] - p[i]));
                    acc[i] += if d > 0.0 { d } else { 0.0 };
                }
                b += 8;
            }
            for (i, tt) in (t0 + full..t0 + len).enumerate() {
                let mut p = *icpt;
                for r in 0..M {
                    p += c[r] * cols[r][tt];
                }
                let l = 0.0 + loss(y[tt] - p);
                let d = v[tt] - l;
                acc[i] += if d > 0.0 { d } else { 0.0 };
            }
        }
        t0 += len;
    }
    for (o, acc) in out.iter_mut().zip(&accs) {
        *o = acc.iter().sum();
    }
}

/// [`gains`] for any number of outputs and regressors: per block, the predictions and losses
/// in passes over buffers.
fn gains_general(
    thetas: &[ArrayView2<f64>],
    cols: &[Vec<f64>],
    ys: &[Vec<f64>],
    kind: LossKind,
    v: &[f64],
    out: &mut [f64],
) {
    let m = cols.len();
    let t = v.len();
    let mut pred = [0.0f64; BLOCK];
    let mut loss = [0.0f64; BLOCK];
    let mut accs = vec![[0.0f64; 8]; thetas.len()];
    let mut t0 = 0;
    while t0 < t {
        let len = BLOCK.min(t - t0);
        let (pred, loss) = (&mut pred[..len], &mut loss[..len]);
        let vb = &v[t0..t0 + len];
        for (theta, acc) in thetas.iter().zip(accs.iter_mut()) {
            loss.fill(0.0);
            for (j, y) in ys.iter().enumerate() {
                pred.fill(theta[[m, j]]);
                for (i, col) in cols.iter().enumerate() {
                    let c = theta[[i, j]];
                    pred.iter_mut()
                        .zip(&col[t0..t0 + len])
                        .for_each(|(p, &r)| *p += c * r);
                }
                let y = &y[t0..t0 + len];
                match kind {
                    LossKind::Squared => {
                        loss.iter_mut()
                            .zip(y)
                            .zip(&*pred)
                            .for_each(|((l, &y), &p)| {
                                let e = y - p;
                                *l += e * e;
                            })
                    }
                    _ => loss
                        .iter_mut()
                        .zip(y)
                        .zip(&*pred)
                        .for_each(|((l, &y), &p)| *l += kind.of_component(y - p)),
                }
            }
            let mut lc = loss.chunks_exact(8);
            let mut vc = vb.chunks_exact(8);
            for (l8, v8) in (&mut lc).zip(&mut vc) {
                for i in 0..8 {
                    let d = v8[i] - l8[i];
                    acc[i] += if d > 0.0 { d } else { 0.0 };
                }
            }
            for (i, (l, vt)) in lc.remainder().iter().zip(vc.remainder()).enumerate() {
                let d = vt - l;
                acc[i] += if d > 0.0 { d } else { 0.0 };
            }
        }
        t0 += len;
    }
    for (o, acc) in out.iter_mut().zip(&accs) {
        *o = acc.iter().sum();
    }
}

impl CandidateGenerator for Family<'_> {
    fn generate(&mut self, request: &GenerationRequest<'_>, out: &mut Vec<f64>) -> usize {
        let v = request.duals;
        self.refresh(v);
        // As column generation prices: up to a relative 1e-12 (rounding of the sums).
        let lam = request.threshold;
        let thr = lam + 1e-12 * lam.abs().max(1e-300);
        let stale: Vec<usize> = (0..self.omitted.len())
            .filter(|&i| self.bounds[i] > thr)
            .collect();
        self.reprice(&stale, v);
        let g = &self.bounds;
        let mut order: Vec<usize> = stale.into_iter().filter(|&i| g[i] > thr).collect();
        order.sort_by(|&a, &b| g[b].total_cmp(&g[a]).then(a.cmp(&b)));
        order.truncate(request.max_new);
        if order.len() > self.max_rows.saturating_sub(self.present.len()) {
            // No room left for what must enter: no certificate (the caller falls back).
            return 0;
        }
        order.sort_unstable();
        let new: Vec<usize> = order.iter().map(|&i| self.omitted[i]).collect();
        let t = self.regressors.nrows();
        let start = out.len();
        out.resize(start + new.len() * t, 0.0);
        let view =
            ArrayViewMut2::from_shape((new.len(), t), &mut out[start..]).expect("rows of length T");
        let thetas = self.thetas.select(Axis(0), &new);
        loss_matrix_into(
            thetas.view(),
            self.regressors,
            self.targets,
            self.kind,
            view,
        );
        self.present.extend_from_slice(&new);
        // Remove the entered (positions `order`, ascending) from `omitted` and `bounds`.
        let mut next = order.iter().peekable();
        let mut keep = 0;
        for i in 0..self.omitted.len() {
            if next.peek() == Some(&&i) {
                next.next();
                continue;
            }
            self.omitted[keep] = self.omitted[i];
            self.bounds[keep] = self.bounds[i];
            keep += 1;
        }
        self.omitted.truncate(keep);
        self.bounds.truncate(keep);
        new.len()
    }

    fn omitted_gain_bound(&mut self, duals: &[f64]) -> Option<f64> {
        self.refresh(duals);
        // The largest gain: price in decreasing order of the bounds until no bound left
        // exceeds the largest gain priced.
        let mut order: Vec<usize> = (0..self.omitted.len()).collect();
        order.sort_by(|&a, &b| self.bounds[b].total_cmp(&self.bounds[a]).then(a.cmp(&b)));
        let mut best = 0.0f64;
        let mut at = 0;
        while at < order.len() && self.bounds[order[at]] > best {
            let chunk: Vec<usize> = order[at..(at + 256).min(order.len())].to_vec();
            self.reprice(&chunk, duals);
            best = chunk.iter().fold(best, |b, &i| b.max(self.bounds[i]));
            at += chunk.len();
        }
        Some(best)
    }
}

/// What [`select_priced`] did.
pub(crate) struct Priced {
    /// The selection, indices into the whole family.
    pub selection: Selection,
    /// Candidates whose loss rows were computed.
    pub rows: usize,
    /// Pricing rounds.
    pub rounds: usize,
}

/// The selection over every candidate of `thetas` (`N x (m + 1) x q`, checked against the
/// data by the caller), starting from `initial` evenly spaced ones, `per_round` entering per
/// round, at most `max_rows` rows held. `None` when the certificate over every candidate was
/// not reached within `max_rows` rows.
#[allow(clippy::too_many_arguments)]
pub(crate) fn select_priced(
    thetas: ArrayView3<f64>,
    regressors: ArrayView2<f64>,
    targets: ArrayView2<f64>,
    kind: LossKind,
    config: &SelectConfig,
    initial: usize,
    per_round: usize,
    max_rows: usize,
) -> Result<Option<Priced>, IdentError> {
    let n = thetas.shape()[0];
    let t = regressors.nrows();
    let step = n.div_ceil(initial.max(1)).max(1);
    let first: Vec<usize> = (0..n).step_by(step).collect();
    let mut rows = Array2::zeros((first.len(), t));
    loss_matrix_into(
        thetas.select(Axis(0), &first).view(),
        regressors,
        targets,
        kind,
        rows.view_mut(),
    );
    let mut columns: Vec<Vec<f64>> = regressors
        .columns()
        .into_iter()
        .map(|c| c.to_vec())
        .collect();
    columns.extend(targets.columns().into_iter().map(|c| c.to_vec()));
    let omitted: Vec<usize> = (0..n).filter(|k| first.binary_search(k).is_err()).collect();
    let mut family = Family {
        thetas,
        regressors,
        targets,
        columns,
        kind,
        bounds: vec![f64::INFINITY; omitted.len()],
        omitted,
        bound_duals: None,
        present: first,
        max_rows,
    };
    let out =
        pwa_select::select_with_generator(rows.view(), &mut family, config, per_round, usize::MAX)?;
    if !out.bound_covers_omitted {
        return Ok(None);
    }
    // Back to the family's numbering (sorted, the assignment following).
    let mut sel = out.selection;
    let mut order: Vec<(usize, usize)> = sel
        .selected
        .iter()
        .enumerate()
        .map(|(pos, &row)| (family.present[row], pos))
        .collect();
    order.sort_unstable();
    let mut new_pos = vec![0; order.len()];
    for (new, &(_, old)) in order.iter().enumerate() {
        new_pos[old] = new;
    }
    sel.selected = order.iter().map(|&(k, _)| k).collect();
    sel.assignment
        .iter_mut()
        .for_each(|a| *a = a.map(|old| new_pos[old]));
    Ok(Some(Priced {
        selection: sel,
        rows: family.present.len(),
        rounds: out.rounds,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, Array3};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(12))]

        /// The tiled kernel gives, for every candidate of a tile, exactly (bit for bit) what
        /// it gives for that candidate alone and what the general kernel gives (where the
        /// fused one is used), and that is `sum_t max(0, v_t - L_kt)` with the losses of
        /// `observation_loss` (summed here naively, so up to rounding).
        #[test]
        fn gains_of_a_tile_are_each_candidates_gain(
            t in 1usize..700,
            m in 1usize..4,
            q in 1usize..3,
            k in 1usize..20,
            huber in any::<bool>(),
            seed in 0u64..1000,
        ) {
            // A small deterministic generator (values in [-1, 1)).
            let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let mut next = move || {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
            };
            let regressors = Array2::from_shape_fn((t, m), |_| next());
            let targets = Array2::from_shape_fn((t, q), |_| next());
            let thetas = Array3::from_shape_fn((k, m + 1, q), |_| next());
            let v: Vec<f64> = (0..t).map(|_| next().abs() * 2.0).collect();
            let kind = if huber { LossKind::Huber { delta: 0.3 } } else { LossKind::Squared };
            let cols: Vec<Vec<f64>> =
                regressors.columns().into_iter().map(|c| c.to_vec()).collect();
            let ys: Vec<Vec<f64>> = targets.columns().into_iter().map(|c| c.to_vec()).collect();
            let views: Vec<ArrayView2<f64>> =
                (0..k).map(|i| thetas.index_axis(Axis(0), i)).collect();
            let mut tiled = vec![0.0; k];
            gains(&views, &cols, &ys, kind, &v, &mut tiled);
            // The fused kernel (one output, up to 4 regressors) and the general one agree bit
            // for bit.
            let mut general = vec![0.0; k];
            gains_general(&views, &cols, &ys, kind, &v, &mut general);
            for i in 0..k {
                prop_assert_eq!(tiled[i].to_bits(), general[i].to_bits(), "candidate {}", i);
            }
            let mut rows = Array2::zeros((k, t));
            loss_matrix_into(thetas.view(), regressors.view(), targets.view(), kind, rows.view_mut());
            for i in 0..k {
                let mut alone = [0.0];
                gains(&views[i..i + 1], &cols, &ys, kind, &v, &mut alone);
                prop_assert_eq!(tiled[i].to_bits(), alone[0].to_bits());
                let naive: f64 = rows.row(i).iter().zip(&v).map(|(l, vt)| (vt - l).max(0.0)).sum();
                prop_assert!((tiled[i] - naive).abs() <= 1e-12 * naive.abs().max(1.0),
                    "candidate {}: {} vs {}", i, tiled[i], naive);
            }
        }
    }
}
