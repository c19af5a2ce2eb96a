//! The restricted LP of column generation solved in `|A|` dimensions: cutting planes on
//! `f(y) = sum_t phi_t(y)` over `Y = {0 <= y <= 1, 1 <= sum y <= s}` (see `docs/selection.md`).
//!
//! `phi_t(y)` is the cost of serving observation `t`'s unit demand greedily from its kept
//! candidates (sorted by loss) with capacities `y_k`, then from its slack. It is convex and
//! piecewise linear; with `v_t` the loss of the marginal supplier, `g_k = -(v_t - L_kt)_+` is a
//! subgradient, and `(v_t, (v_t - L_kt)_+)` is feasible for the observation's dual. The master
//! problem `min theta` over the cuts is a tiny LP (`|A| + 1` variables) solved by the
//! warm-started dual simplex of `master.rs` (Clarabel if that fails); its cut multipliers `mu_i`
//! (summing to one with the lower-bound row) combine the cut points' duals into a restricted dual
//! `v` whose value is the master value. Query points are stabilised (in-out, see
//! `docs/selection.md`).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, SolverStatus, SupportedConeT};
use rayon::prelude::*;

use crate::lp::{LpSolution, primal_value, repair, repair_near, run_clarabel, unit_scale};
use crate::master::{FEAS_TOL, Master};
use crate::pruned::Pruned;
use crate::{LpSolverError, SelectError};

/// Observations per block of an evaluation (fixed: results do not depend on the number of
/// threads).
const OBS_CHUNK: usize = 256;

/// Weight of the best point in the query point of the in-out stabilisation (0 = plain Kelley).
const IN_OUT_WEIGHT: f64 = 0.5;

/// Kept pairs below which an evaluation runs on the calling thread: it costs a few nanoseconds
/// per pair, less than waking the pool (a loop of a single task runs inline).
const PARALLEL_MIN_PAIRS: usize = 32768;

impl Pruned {
    /// `f(y)` and a subgradient `g` (`g.len() == a`); `parts` is `chunks x (a + 1)` scratch.
    fn eval(&self, y: &[f64], g: &mut [f64], parts: &mut [f64]) -> f64 {
        let a = g.len();
        parts
            .par_chunks_mut(a + 1)
            .with_min_len(self.min_chunks_per_task())
            .enumerate()
            .for_each(|(c, part)| {
                part.iter_mut().for_each(|x| *x = 0.0);
                let end = ((c + 1) * OBS_CHUNK).min(self.t());
                for j in c * OBS_CHUNK..end {
                    let (cost, v) = self.phi(j, y);
                    part[a] += cost;
                    for i in self.range(j) {
                        let l = self.loss[i];
                        if l >= v {
                            break;
                        }
                        part[self.idx[i] as usize] -= v - l;
                    }
                }
            });
        g.iter_mut().for_each(|x| *x = 0.0);
        let mut f = 0.0;
        for part in parts.chunks(a + 1) {
            g.iter_mut().zip(part).for_each(|(x, p)| *x += p);
            f += part[a];
        }
        f
    }

    /// Blocks of observations per parallel task: all of them (no parallelism) for small LPs.
    fn min_chunks_per_task(&self) -> usize {
        if self.pairs() >= PARALLEL_MIN_PAIRS {
            1
        } else {
            self.t().div_ceil(OBS_CHUNK).max(1)
        }
    }

    /// Adds `w * v(y)` to `v` (the marginal costs at `y`).
    fn add_duals(&self, y: &[f64], w: f64, v: &mut [f64]) {
        v.par_iter_mut()
            .with_min_len(self.min_chunks_per_task() * OBS_CHUNK)
            .enumerate()
            .for_each(|(j, vj)| {
                *vj += w * self.phi(j, y).1;
            });
    }
}

/// One cut `theta >= f_i + g_i . (y - y_i)`.
struct Cut {
    y: Vec<f64>,
    g: Vec<f64>,
    rhs: f64,
}

/// Solution of the master LP: `(y, theta, multipliers of the cuts, multiplier of the lower
/// bound row)`.
type MasterSolution = (Vec<f64>, f64, Vec<f64>, f64);

/// Solves the master LP by the dual simplex `dm`, warm-started from its last vertex; if it fails,
/// drops it (`dm = None`, counted in `fallbacks`) and solves this and later masters by Clarabel.
fn solve_master(
    dm: &mut Option<Master>,
    fallbacks: &mut usize,
    cuts: &[Cut],
    a: usize,
    s: usize,
    lb: f64,
) -> Result<MasterSolution, SelectError> {
    if let Some(d) = dm {
        let limit = 50 * (a + 1) + 10 * d.cuts() + 100;
        if d.solve(limit).is_ok() {
            let (y, theta) = d.point();
            let (mu, mu_lb) = d.multipliers();
            return Ok((y.to_vec(), theta, mu, mu_lb));
        }
        *dm = None;
        *fallbacks += 1;
    }
    master_clarabel(cuts, a, s, lb)
}

/// Solves the master LP by Clarabel from scratch.
fn master_clarabel(
    cuts: &[Cut],
    a: usize,
    s: usize,
    lb: f64,
) -> Result<MasterSolution, SelectError> {
    let m = cuts.len();
    // Rows: cuts [0, m), lb row m, y <= 1 [m+1, m+1+a), -y <= 0 [m+1+a, m+1+2a), budget, -budget.
    let r_ub = m + 1;
    let r_nn = r_ub + a;
    let r_b = r_nn + a;
    let nrow = r_b + 2;
    let mut colptr = Vec::with_capacity(a + 2);
    let mut rowval = Vec::with_capacity(m * (a + 1) + 4 * a + 1);
    let mut nzval = Vec::with_capacity(rowval.capacity());
    colptr.push(0);
    for k in 0..a {
        for (i, c) in cuts.iter().enumerate() {
            if c.g[k] != 0.0 {
                rowval.push(i);
                nzval.push(c.g[k]);
            }
        }
        rowval.extend_from_slice(&[r_ub + k, r_nn + k, r_b, r_b + 1]);
        nzval.extend_from_slice(&[1.0, -1.0, 1.0, -1.0]);
        colptr.push(rowval.len());
    }
    for i in 0..=m {
        rowval.push(i);
        nzval.push(-1.0);
    }
    colptr.push(rowval.len());
    let mut amat = CscMatrix::new(nrow, a + 1, colptr, rowval, nzval);
    let pmat = CscMatrix::<f64>::zeros((a + 1, a + 1));
    let mut q = vec![0.0; a + 1];
    q[a] = 1.0;
    let mut b = vec![0.0; nrow];
    for (i, c) in cuts.iter().enumerate() {
        b[i] = c.rhs;
    }
    b[m] = -lb;
    // Clarabel's tolerances are absolute at the scale of the data: far from 1, the cut and
    // lower-bound rows are scaled by a power of two `c` to a largest magnitude in [1, 2)
    // ([`unit_scale`]), which is the change of variable theta' = c theta; the multipliers are
    // unchanged.
    let big = cuts
        .iter()
        .flat_map(|cut| cut.g.iter().chain([&cut.rhs]))
        .chain([&lb])
        .fold(0.0, |x: f64, v| x.max(v.abs()));
    let c = unit_scale(big);
    if c != 1.0 {
        for col in 0..a {
            for p in amat.colptr[col]..amat.colptr[col + 1] {
                if amat.rowval[p] < m {
                    amat.nzval[p] *= c;
                }
            }
        }
        b[..=m].iter_mut().for_each(|x| *x *= c);
    }
    b[r_ub..r_nn].iter_mut().for_each(|x| *x = 1.0);
    b[r_b] = s as f64;
    b[r_b + 1] = -1.0;
    let cones = [SupportedConeT::NonnegativeConeT(nrow)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .map_err(|source| LpSolverError::Settings {
            what: "master LP",
            source,
        })?;
    let sol = run_clarabel(&pmat, &q, &amat, &b, &cones, settings, "master LP")?;
    let mu: Vec<f64> = sol.z[..m].iter().map(|&z| z.max(0.0)).collect();
    Ok((sol.x[..a].to_vec(), sol.x[a] / c, mu, sol.z[m].max(0.0)))
}

/// Solves the pruned restricted LP of [`crate::lp::solve_lp`] (same arguments) by cutting planes,
/// starting from `y0` (any vector; repaired to be feasible), until the best cut point is within
/// the relative `tol` of the master value. `None` when the method stalls or hits `max_cuts`: the
/// caller falls back to another solver. Master LPs by the dual simplex if `dual_simplex` (the
/// default; Clarabel after a failure), else all by Clarabel.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_restricted(
    rows: &[f64],
    a: usize,
    t: usize,
    s: usize,
    rho: Option<f64>,
    pr: &Pruned,
    y0: &[f64],
    warm: &mut Vec<Vec<f64>>,
    max_cuts: usize,
    tol: f64,
    dual_simplex: bool,
) -> Result<Option<LpSolution>, SelectError> {
    assert_eq!(rows.len(), a * t);
    assert_eq!(y0.len(), a);
    let nchunks = t.div_ceil(OBS_CHUNK);
    let mut parts = vec![0.0; nchunks * (a + 1)];
    let mins: Vec<f64> = (0..t).map(|j| pr.min_cost(j)).collect();
    let lb: f64 = mins.iter().sum();
    // Feasible start: repair clamps to [0, 1] and sum <= s; make sum >= 1 too.
    let mut y = repair(y0, s, false);
    // The master's own point (`y` is it repaired to be exactly feasible): cuts must cut it off.
    let mut y_master = y.clone();
    let mut cuts: Vec<Cut> = Vec::new();
    let mut best = (f64::INFINITY, y.clone());
    let mut theta = lb;
    let mut mu = Vec::new();
    let mut mu_lb = 1.0;
    let mut converged = false;
    let mut dm = dual_simplex.then(|| Master::new(a, s, lb));
    let mut fallbacks = 0;
    // Warm start: the cut points active at the end of the previous call, re-evaluated (the
    // function changes with the active set and the pruning, the points stay feasible).
    for p in warm.drain(..) {
        let mut p = p;
        p.resize(a, 0.0);
        let p = repair_near(&p, s);
        let mut g = vec![0.0; a];
        let f = pr.eval(&p, &mut g, &mut parts);
        if f < best.0 {
            best = (f, p.clone());
        }
        let rhs = g.iter().zip(&p).map(|(g, y)| g * y).sum::<f64>() - f;
        if let Some(d) = dm.as_mut() {
            d.add_cut(&g, rhs);
        }
        cuts.push(Cut { y: p, g, rhs });
    }
    let mut evaluations = 0;
    // In-out stabilisation: query at a point between the best point and the master's, unless
    // the last such query failed to cut off the master's point (then at the master's point).
    let mut at_master = true;
    while evaluations < max_cuts {
        evaluations += 1;
        let yq: Vec<f64> = if at_master || mu.is_empty() {
            y.clone()
        } else {
            best.1
                .iter()
                .zip(&y)
                .map(|(b, m)| IN_OUT_WEIGHT * b + (1.0 - IN_OUT_WEIGHT) * m)
                .collect()
        };
        let mut g = vec![0.0; a];
        let f = pr.eval(&yq, &mut g, &mut parts);
        if f < best.0 {
            best = (f, yq.clone());
        }
        if !mu.is_empty() && best.0 - theta <= tol * best.0.abs().max(1e-12) {
            converged = true;
            break;
        }
        let rhs = g.iter().zip(&yq).map(|(g, y)| g * y).sum::<f64>() - f;
        // Violation of the cut at the master's point, against the magnitudes of its terms (with
        // twice the dual simplex's feasibility tolerance, so that a cut deemed separating is
        // also violated for the master).
        let (mut dot, mut mag) = (0.0, rhs.abs() + theta.abs());
        for (g, y) in g.iter().zip(&y_master) {
            dot += g * y;
            mag += (g * y).abs();
        }
        let separates = mu.is_empty() || dot - rhs - theta > 2.0 * FEAS_TOL * mag;
        if let Some(d) = dm.as_mut() {
            d.add_cut(&g, rhs);
        }
        cuts.push(Cut { y: yq, g, rhs });
        if !separates {
            if at_master {
                // Not even the cut at the master's point cuts it off: that point is optimal
                // (f(y) <= theta up to rounding), whatever the relative tolerance says of a value
                // at rounding level; unless the repair moved it far (then give up).
                converged = best.0 - theta <= 4.0 * FEAS_TOL * mag;
                break;
            }
            // The master's point and value stand; query there next.
            mu.push(0.0);
            at_master = true;
            continue;
        }
        at_master = false;
        let (y_new, th, m, ml) = solve_master(&mut dm, &mut fallbacks, &cuts, a, s, lb)?;
        if th <= theta - 1e-9 * theta.abs().max(1.0) {
            // The master value must not decrease: numerical trouble.
            break;
        }
        let rose = th > theta + 1e-9 * theta.abs().max(1e-12);
        theta = theta.max(th);
        mu = m;
        mu_lb = ml;
        y = repair_near(&y_new, s);
        y_master = y_new;
        if rose {
            // Cut deletion after a strict increase of the master value: inactive cuts go (but
            // not those defining the dual simplex's vertex).
            let mut kept: Vec<bool> = mu.iter().map(|&w| w > 1e-12).collect();
            if let Some(d) = dm.as_mut() {
                kept = d.retain_cuts(&kept);
            }
            let mut i = 0;
            cuts.retain(|_| {
                i += 1;
                kept[i - 1]
            });
            let mut i = 0;
            mu.retain(|_| {
                i += 1;
                kept[i - 1]
            });
        }
    }
    if !converged {
        return Ok(None);
    }
    warm.clear();
    for (c, &w) in cuts.iter().zip(&mu) {
        if w > 1e-12 {
            warm.push(c.y.clone());
        }
    }
    // Dual: convex combination of the cut points' marginal costs and the lower-bound point.
    let mut v = vec![0.0; t];
    let total: f64 = mu.iter().sum::<f64>() + mu_lb;
    if total > 0.0 {
        for (c, &w) in cuts.iter().zip(&mu) {
            if w > 1e-14 {
                pr.add_duals(&c.y, w / total, &mut v);
            }
        }
        v.iter_mut()
            .zip(&mins)
            .for_each(|(vj, &mj)| *vj += mu_lb / total * mj);
    } else {
        v.copy_from_slice(&mins);
    }
    let y = repair(&best.1, s, rho.is_some());
    let mut order = Vec::with_capacity(a);
    let primal = primal_value(rows, a, t, &y, rho, &mut order);
    let fractional = y.iter().any(|&x| x > 1e-6 && x < 1.0 - 1e-6);
    Ok(Some(LpSolution {
        y,
        v,
        primal,
        fractional,
        status: SolverStatus::Solved,
        iterations: evaluations,
        master_fallbacks: fallbacks,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lp::solve_lp;
    use proptest::prelude::*;

    /// Objective of the pruned restricted LP at `y` (the value both solvers minimise).
    fn pruned_value(
        rows: &[f64],
        a: usize,
        t: usize,
        rho: Option<f64>,
        keep: &[usize],
        y: &[f64],
    ) -> f64 {
        let pr = Pruned::new(rows, a, t, rho, keep);
        (0..t).map(|j| pr.phi(j, y).0).sum()
    }

    /// `min_{y in Y} c . y` over `Y = {0 <= y <= 1, 1 <= sum y <= s}`: the negative
    /// coefficients, at most `s` of them (most negative first), and at least the smallest one.
    fn min_over_y(c: &[f64], s: usize) -> f64 {
        let mut sorted = c.to_vec();
        sorted.sort_by(f64::total_cmp);
        sorted[0] + sorted[1..s].iter().map(|&x| x.min(0.0)).sum::<f64>()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(40))]

        /// The warm-started dual simplex of the master LP, fed cuts of a real pruned objective one
        /// at a time (with deletions of inactive cuts), is optimal after every cut: its vertex is
        /// feasible and its multipliers are a dual certificate (convex weights whose Lagrangian
        /// value, computed in closed form, equals the master value); and it agrees with
        /// Clarabel's solution from scratch, made exactly feasible.
        #[test]
        fn master_dual_simplex_matches_clarabel(seed in 0u64..1_000_000, family in 0u8..3,
                                                a in 1usize..12, t in 2usize..30, s in 1usize..4,
                                                cuts_n in 1usize..25, delete in any::<bool>()) {
            use rand::{Rng, SeedableRng};
            let s = s.min(a);
            let rows = crate::pruned::random_rows(seed, family, a, t);
            let keep = vec![3; t];
            let pr = Pruned::new(&rows, a, t, None, &keep);
            let lb: f64 = (0..t).map(|j| pr.min_cost(j)).sum();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
            let mut parts = vec![0.0; t.div_ceil(OBS_CHUNK) * (a + 1)];
            let mut dm = Master::new(a, s, lb);
            let mut cuts: Vec<Cut> = Vec::new();
            for _ in 0..cuts_n {
                let raw: Vec<f64> = (0..a).map(|_| if rng.random::<f64>() < 0.5 { 0.0 } else { rng.random::<f64>() }).collect();
                let y = repair(&raw, s, false);
                let mut g = vec![0.0; a];
                let f = pr.eval(&y, &mut g, &mut parts);
                let rhs = g.iter().zip(&y).map(|(g, y)| g * y).sum::<f64>() - f;
                dm.add_cut(&g, rhs);
                cuts.push(Cut { y, g, rhs });
                dm.solve(10_000).map_err(|e| TestCaseError::fail(format!("{e:?}")))?;
                // Clarabel's point, made exactly feasible (y repaired, theta raised to the
                // highest cut there), gives an exact upper bound on the master's value.
                let (y_ref, _, _, _) = master_clarabel(&cuts, a, s, lb).unwrap();
                let y_ref = crate::lp::repair_near(&y_ref, s);
                let th_ref = cuts.iter().map(|c| c.g.iter().zip(&y_ref).map(|(g, y)| g * y).sum::<f64>() - c.rhs).fold(lb, f64::max);
                let (y, th) = dm.point();
                let scale = th.abs().max(1.0);
                // Rounding in the cut rows is relative to their terms.
                let terms = cuts.iter().map(|c| c.rhs.abs() + c.g.iter().map(|g| g.abs()).sum::<f64>()).fold(scale, f64::max);
                // (Clarabel's own accuracy is about 1e-8 of the cut terms.)
                prop_assert!(th <= th_ref + 1e-12 * terms && th >= th_ref - 1e-8 * terms, "dual simplex {th} clarabel {th_ref}");
                prop_assert!(th >= lb - 1e-9 * scale);
                prop_assert!(y.iter().all(|&x| (-1e-9..=1.0 + 1e-9).contains(&x)));
                let sum: f64 = y.iter().sum();
                prop_assert!(sum >= 1.0 - 1e-9 && sum <= s as f64 + 1e-9, "sum y = {sum}");
                for c in &cuts {
                    let lhs: f64 = c.g.iter().zip(y).map(|(g, y)| g * y).sum::<f64>() - th;
                    prop_assert!(lhs <= c.rhs + 1e-9 * (scale + c.rhs.abs()), "cut violated by {}", lhs - c.rhs);
                }
                let (mu, mu_lb) = dm.multipliers();
                prop_assert!(mu.iter().all(|&w| w >= 0.0) && mu_lb >= 0.0);
                prop_assert!((mu.iter().sum::<f64>() + mu_lb - 1.0).abs() <= 1e-9);
                let mut coef = vec![0.0; a];
                let mut value = mu_lb * lb;
                for (c, &w) in cuts.iter().zip(&mu) {
                    value -= w * c.rhs;
                    coef.iter_mut().zip(&c.g).for_each(|(x, g)| *x += w * g);
                }
                value += min_over_y(&coef, s);
                prop_assert!((value - th).abs() <= 1e-8 * scale, "dual value {value} master {th}");
                if delete {
                    let mask: Vec<bool> = mu.iter().map(|&w| w > 1e-12).collect();
                    let kept = dm.retain_cuts(&mask);
                    let mut i = 0;
                    cuts.retain(|_| { i += 1; kept[i - 1] });
                    prop_assert_eq!(cuts.len(), dm.cuts());
                }
            }
        }

        /// The cutting-plane optimum of the pruned restricted LP equals Clarabel's, and both the
        /// primal point and the dual point certify it.
        #[test]
        fn restricted_value_equals_clarabel(seed in 0u64..1_000_000, family in 0u8..2,
                                            a in 2usize..9, t in 3usize..40, s in 1usize..4,
                                            keep in 1usize..6, with_rho in any::<bool>(),
                                            dual_simplex in any::<bool>()) {
            let rows = crate::pruned::random_rows(seed, family, a, t);
            let rho = with_rho.then_some(2.0);
            let s = s.min(a);
            let keep = vec![keep; t];
            let pr = Pruned::new(&rows, a, t, rho, &keep);
            let reference = solve_lp(&rows, a, t, s, rho, &pr).unwrap();
            let y0 = vec![0.0; a];
            let ours = solve_restricted(&rows, a, t, s, rho, &pr, &y0, &mut Vec::new(), 10_000, 1e-10, dual_simplex).unwrap().expect("converged");
            let f_ref = crate::lp::reference_points(&reference.y, s, rho.is_some())
                .iter()
                .map(|y| pruned_value(&rows, a, t, rho, &keep, y))
                .fold(f64::INFINITY, f64::min);
            let f_ours = pruned_value(&rows, a, t, rho, &keep, &ours.y);
            prop_assert!((f_ours - f_ref).abs() <= 1e-7 * f_ref.abs().max(1.0),
                "ours {f_ours} clarabel {f_ref}");
            // Dual value of v in the pruned dual: sum v - s lam - sum eta with the best lam.
            let pr = Pruned::new(&rows, a, t, rho, &keep);
            let mut gk = vec![0.0; a];
            for j in 0..t {
                prop_assert!(ours.v[j] <= pr.slack[j] + 1e-12);
                for i in pr.range(j) {
                    gk[pr.idx[i] as usize] += (ours.v[j] - pr.loss[i]).max(0.0);
                }
            }
            gk.sort_by(|p, q| q.total_cmp(p));
            let dual = ours.v.iter().sum::<f64>() - gk[..s].iter().sum::<f64>();
            prop_assert!((dual - f_ref).abs() <= 1e-7 * f_ref.abs().max(1.0),
                "dual {dual} clarabel {f_ref}");
        }
    }
}
