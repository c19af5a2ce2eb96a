//! Candidates generated on demand: the caller's [`CandidateGenerator`] is asked, with the LP's
//! dual point, for new candidates whose reduced cost is negative, and is asked to certify the
//! ones it never made (see `docs/selection.md`).
//!
//! The LP over the candidates given so far is solved ([`crate::select`] with the
//! branch-and-bound off); its dual point `v` prices any candidate `k` by its gain
//! `g_k = sum_t (v_t - L_kt)_+`, and `k` would lower the bound iff `g_k > lam`, the `s`-th
//! largest gain among the candidates present (its reduced cost `lam - g_k` is negative). The
//! generator returns such candidates' loss rows; they are added and the LP solved again, until
//! it returns none. The bound `sum_t v_t - (sum of the s largest gains)` is then valid for the
//! LP over every candidate the generator could make if it certifies that each of those has
//! `g_k <= lam` ([`CandidateGenerator::omitted_gain_bound`]); the final selection (with the
//! branch-and-bound, over the candidates present) is reported with that certificate.

use ndarray::{Array2, ArrayView2};

use crate::colgen::rel;
use crate::solve::{LpCarry, solve_with_dual_hook};
use crate::source::{self, Source};
use crate::{SelectConfig, SelectError, SelectStatus, Selection};

/// What a [`CandidateGenerator`] is asked for.
#[derive(Debug)]
#[non_exhaustive]
pub struct GenerationRequest<'a> {
    /// The LP's dual point `v_t` (capped at the outlier cost), one per observation.
    pub duals: &'a [f64],
    /// A new candidate enters iff its gain `sum_t max(0, v_t - L_kt)` exceeds this (its reduced
    /// cost is then negative).
    pub threshold: f64,
    /// Per observation, its loss under the current integer selection (capped at the outlier
    /// cost): where it is served worst, a local fit is most likely to help.
    pub served_cost: &'a [f64],
    /// At most this many new rows are wanted.
    pub max_new: usize,
}

/// A source of new candidates for [`select_with_generator`] (implemented by the caller, e.g. a
/// local fit around the observations served worst).
pub trait CandidateGenerator {
    /// Appends the loss rows (each `T` long) of at most `request.max_new` new candidates to
    /// `out`, preferably ones whose gain exceeds `request.threshold` (others are priced and
    /// ignored); returns how many rows were appended. Returning 0 ends the generation.
    fn generate(&mut self, request: &GenerationRequest<'_>, out: &mut Vec<f64>) -> usize;

    /// An upper bound on the gain `sum_t max(0, v_t - L_kt)` of every candidate this generator
    /// could still return, for the dual point `duals`; `None` if it cannot say (then the
    /// certificate covers only the candidates present). A generator that enumerates a finite
    /// family can price all of it here.
    fn omitted_gain_bound(&mut self, duals: &[f64]) -> Option<f64>;
}

/// The answer of [`select_with_generator`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct GeneratedSelection {
    /// The selection over the `N + generated` candidates: indices `N..` are the generated ones,
    /// in the order returned.
    pub selection: Selection,
    /// The generated candidates' loss rows (`generated x T`).
    pub generated: Array2<f64>,
    /// Calls of [`CandidateGenerator::generate`].
    pub rounds: usize,
    /// Whether the generator certified that no candidate it did not return would enter (its
    /// gain under the final duals is at most the entering threshold, up to a relative 1e-12,
    /// the pricing tolerance of column generation): then
    /// `selection.lower_bound` bounds the LP over every candidate it could make (and every
    /// integer solution among them); otherwise only over the candidates present.
    pub bound_covers_omitted: bool,
}

/// Solves the selection program over the `N x T` matrix `initial` plus the candidates that
/// `generator` makes on demand (at most `max_rounds` calls, each for at most `per_round`
/// rows). Errors as [`crate::select`]; a non-finite generated loss is reported as
/// [`SelectError::NonFiniteLoss`] of the combined matrix (rows `N..`). Rows beyond the count
/// returned are ignored, and fewer than `count * T` values end the generation.
///
/// Each LP after the first is warm-started from the previous selection. While candidates
/// enter, the LPs are solved without the branch-and-bound (the generator is asked between
/// each LP and its search); once none enters, the branch-and-bound runs on that same LP (if
/// its bound does not prove the integer solution already, and `integer_time_limit > 0`; the
/// LP is not solved again for it) and the generator is asked once more under its duals. When the
/// generator certifies the omitted candidates, `integer_bound` is also lowered, if needed, to
/// `q + lam - g_max` (the Lagrangian bound of the LP with any one omitted candidate forced
/// in, `g_max` the generator's bound on their gains), so that it bounds every integer solution
/// over every candidate the generator could make; the status is then `Optimal` only if the
/// gap is still within the tolerance, else `IntegerLimit` (after a branch-and-bound) or
/// `LpOptimal`.
pub fn select_with_generator(
    initial: ArrayView2<'_, f64>,
    generator: &mut dyn CandidateGenerator,
    config: &SelectConfig,
    per_round: usize,
    max_rounds: usize,
) -> Result<GeneratedSelection, SelectError> {
    config.validate()?;
    let (n0, t) = initial.dim();
    let mut all: Vec<f64> = initial.iter().copied().collect();
    let mut ask = Asker {
        generator,
        buf: Vec::new(),
        rounds: 0,
        max_rounds,
        per_round,
        config,
    };
    let mut warm: Vec<usize> = Vec::new();
    // Once no candidate enters the LP and the branch-and-bound has run: each LP is solved with
    // the search, and the generator asked after it.
    let mut integer_phase = false;
    // The previous LP's final active set and point, and how many rows entered since: when
    // fewer rows entered than that set holds, the next LP's column generation starts from it
    // (the LP changed little; after the first pricing round, where hundreds of rows enter, the
    // previous set is obsolete and the integer solution alone is the start).
    let mut carry = LpCarry::default();
    let mut entered_rows = usize::MAX;
    let (selection, v) = loop {
        let n = all.len() / t.max(1);
        let view = ArrayView2::from_shape((n, t), &all).expect("rows of length T");
        if entered_rows < carry.active.len() {
            carry.start = std::mem::take(&mut carry.active);
            carry.y = std::mem::take(&mut carry.y_out);
        } else {
            carry.start.clear();
            carry.y.clear();
        }
        if integer_phase {
            let (sel, v) =
                solve_with_dual_hook(Source::Dense(view), config, &warm, None, Some(&mut carry))?;
            match ask.ask(view, &sel.selected, &v) {
                Some(len) => {
                    entered_rows = append_rows(&mut all, &ask.buf[..len], t);
                }
                None => break (sel, v),
            }
            warm.clone_from(&sel.selected);
            continue;
        }
        // The generator is asked between the LP and the branch-and-bound: while candidates
        // enter, the solve stops there (as with `integer_time_limit = 0`); once none does, the
        // search (if the LP bound does not prove the integer solution) runs on the same LP.
        let mut entered = None;
        let mut searched = false;
        let (sel, v) = {
            let mut hook = |selected: &[usize], v: &[f64], search: bool| {
                entered = ask.ask(view, selected, v);
                searched = search && entered.is_none();
                entered.is_some()
            };
            solve_with_dual_hook(
                Source::Dense(view),
                config,
                &warm,
                Some(&mut hook),
                Some(&mut carry),
            )?
        };
        match entered {
            Some(len) => {
                entered_rows = append_rows(&mut all, &ask.buf[..len], t);
            }
            None if !searched => break (sel, v),
            None => {
                // After the search, the generator is asked once more under the same duals.
                integer_phase = true;
                match ask.ask(view, &sel.selected, &v) {
                    Some(len) => {
                        entered_rows = append_rows(&mut all, &ask.buf[..len], t);
                    }
                    None => break (sel, v),
                }
            }
        }
        warm.clone_from(&sel.selected);
    };
    let rounds = ask.rounds;
    let generator = ask.generator;
    let n = all.len() / t.max(1);
    let view = ArrayView2::from_shape((n, t), &all).expect("rows of length T");
    let mut selection = selection;
    let (threshold, _, q) = pricing(view, &selection.selected, &v, config);
    // The reported bound must be the one of `v` (not, e.g., the trivial bound of the
    // candidates present), and no omitted candidate may enter the top `s` under `v`.
    let omitted = generator.omitted_gain_bound(&v);
    let bound_covers_omitted = selection.lower_bound <= q + 1e-9 * q.abs().max(1e-12)
        // Up to rounding, as column generation prices (a gain 2 ulps above the threshold
        // is the same candidate's gain summed in another order).
        && omitted.is_some_and(|g| g <= threshold + 1e-12 * threshold.abs().max(1e-300));
    if bound_covers_omitted && let Some(g) = omitted {
        // An integer solution with an omitted candidate k costs at least q + lam - g_k (the
        // bound of v with y_k = 1: k takes a place of the top s); one without is bounded by
        // the branch-and-bound over the candidates present.
        let forced = q + threshold - g.min(threshold);
        if forced < selection.integer_bound {
            selection.integer_bound = forced.max(selection.lower_bound);
            selection.gap = rel(
                selection.integer_cost - selection.integer_bound,
                selection.integer_cost,
            );
            // The LP's status stands; an integer proof over the candidates present that the
            // omitted ones undo is the branch-and-bound's limit (or no search at all).
            selection.status = if selection.gap <= config.gap_tolerance {
                SelectStatus::Optimal
            } else if selection.status == SelectStatus::GapNotReached {
                SelectStatus::GapNotReached
            } else if selection.nodes > 0 {
                SelectStatus::IntegerLimit
            } else {
                SelectStatus::LpOptimal
            };
        }
    }
    let generated =
        Array2::from_shape_vec((n - n0, t), all[n0 * t..].to_vec()).expect("rows of length T");
    Ok(GeneratedSelection {
        selection,
        generated,
        rounds,
        bound_covers_omitted,
    })
}

/// The generator and what asking it needs.
struct Asker<'g, 'c> {
    generator: &'g mut dyn CandidateGenerator,
    /// The rows of the last call.
    buf: Vec<f64>,
    /// Calls so far.
    rounds: usize,
    max_rounds: usize,
    per_round: usize,
    config: &'c SelectConfig,
}

impl Asker<'_, '_> {
    /// Asks the generator for candidates entering the LP over `loss` under the duals `v` (the
    /// integer solution `selected`): the length of the rows it appended to `buf`, or `None` if
    /// none (or no call is left).
    fn ask(&mut self, loss: ArrayView2<'_, f64>, selected: &[usize], v: &[f64]) -> Option<usize> {
        if self.rounds >= self.max_rounds || self.per_round == 0 {
            return None;
        }
        let t = loss.ncols();
        let (threshold, served, _) = pricing(loss, selected, v, self.config);
        self.buf.clear();
        self.rounds += 1;
        let request = GenerationRequest {
            duals: v,
            threshold,
            served_cost: &served,
            max_new: self.per_round,
        };
        let added = self
            .generator
            .generate(&request, &mut self.buf)
            .min(self.per_round);
        // (A count the buffer cannot hold, overflowing or not, ends the generation.)
        added
            .checked_mul(t)
            .filter(|&l| added > 0 && l <= self.buf.len())
    }
}

/// The entering threshold (the `s`-th largest gain under `v`, 0 if fewer candidates), every
/// observation's cost under the selection, and the bound of `v`.
fn pricing(
    loss: ArrayView2<'_, f64>,
    selected: &[usize],
    v: &[f64],
    cfg: &SelectConfig,
) -> (f64, Vec<f64>, f64) {
    let src = Source::Dense(loss);
    let mut g = vec![0.0; loss.nrows()];
    let mut vv = v.to_vec();
    let q = source::dual_bound(
        &src,
        &mut vv,
        cfg.outlier_cost,
        cfg.modes,
        &mut g,
        &mut Vec::new(),
    );
    g.sort_by(|a, b| b.total_cmp(a));
    let threshold = g.get(cfg.modes - 1).copied().unwrap_or(0.0).max(0.0);
    let rho = cfg.outlier_cost.unwrap_or(f64::INFINITY);
    let served = (0..loss.ncols())
        .map(|j| selected.iter().map(|&k| loss[(k, j)]).fold(rho, f64::min))
        .collect();
    (threshold, served, q)
}

/// Appends the generated rows (`rows.len() / t` of them, each of length `t`) to `all` and
/// returns how many entered.
fn append_rows(all: &mut Vec<f64>, rows: &[f64], t: usize) -> usize {
    all.extend_from_slice(rows);
    rows.len() / t.max(1)
}
