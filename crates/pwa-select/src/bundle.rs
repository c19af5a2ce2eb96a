//! The restricted LP of column generation solved in `|A|` dimensions: cutting planes on
//! `f(y) = sum_t phi_t(y)` over `Y = {0 <= y <= 1, 1 <= sum y <= s}` (see `docs/selection.md`).
//!
//! `phi_t(y)` is the cost of serving observation `t`'s unit demand greedily from its kept
//! candidates (sorted by loss) with capacities `y_k`, then from its slack. It is convex and
//! piecewise linear; with `v_t` the loss of the marginal supplier, `g_k = -(v_t - L_kt)_+` is a
//! subgradient, and `(v_t, (v_t - L_kt)_+)` is feasible for the observation's dual. The master
//! problem `min theta` over the cuts is a tiny LP (`|A| + 1` variables) solved by Clarabel; its
//! cut multipliers `mu_i` (summing to one with the lower-bound row) combine the cut points' duals
//! into a restricted dual `v` whose value is the master value.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, SolverStatus, SupportedConeT};
use rayon::prelude::*;

use crate::SelectError;
use crate::lp::{LpSolution, primal_value, repair, run_clarabel};
use crate::pruned::Pruned;

/// Observations per parallel task (fixed: results do not depend on the number of threads).
const OBS_CHUNK: usize = 256;

impl Pruned {
    /// `f(y)` and a subgradient `g` (`g.len() == a`); `parts` is `chunks x (a + 1)` scratch.
    fn eval(&self, y: &[f64], g: &mut [f64], parts: &mut [f64]) -> f64 {
        let a = g.len();
        parts
            .par_chunks_mut(a + 1)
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

    /// Adds `w * v(y)` to `v` (the marginal costs at `y`).
    fn add_duals(&self, y: &[f64], w: f64, v: &mut [f64]) {
        v.par_iter_mut().enumerate().for_each(|(j, vj)| {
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

/// Solves the master LP; returns `(y, theta, multipliers of the cuts, multiplier of the lower
/// bound row)`.
fn master(
    cuts: &[Cut],
    a: usize,
    s: usize,
    lb: f64,
) -> Result<(Vec<f64>, f64, Vec<f64>, f64), SelectError> {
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
    let amat = CscMatrix::new(nrow, a + 1, colptr, rowval, nzval);
    let pmat = CscMatrix::<f64>::zeros((a + 1, a + 1));
    let mut q = vec![0.0; a + 1];
    q[a] = 1.0;
    let mut b = vec![0.0; nrow];
    for (i, c) in cuts.iter().enumerate() {
        b[i] = c.rhs;
    }
    b[m] = -lb;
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
        .map_err(|e| SelectError::Solver(format!("master settings: {e}")))?;
    let sol = run_clarabel(&pmat, &q, &amat, &b, &cones, settings, "master LP")?;
    let mu: Vec<f64> = sol.z[..m].iter().map(|&z| z.max(0.0)).collect();
    Ok((sol.x[..a].to_vec(), sol.x[a], mu, sol.z[m].max(0.0)))
}

/// Solves the pruned restricted LP of [`crate::lp::solve_lp`] (same arguments) by cutting planes,
/// starting from `y0` (any vector; repaired to be feasible), until the best cut point is within
/// the relative `tol` of the master value. `None` when the method stalls or hits `max_cuts`: the
/// caller falls back to another solver.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_restricted(
    rows: &[f64],
    a: usize,
    t: usize,
    s: usize,
    rho: Option<f64>,
    keep: &[usize],
    y0: &[f64],
    warm: &mut Vec<Vec<f64>>,
    max_cuts: usize,
    tol: f64,
) -> Result<Option<LpSolution>, SelectError> {
    assert_eq!(rows.len(), a * t);
    assert_eq!(y0.len(), a);
    let pr = Pruned::new(rows, a, t, rho, keep);
    let nchunks = t.div_ceil(OBS_CHUNK);
    let mut parts = vec![0.0; nchunks * (a + 1)];
    let mins: Vec<f64> = (0..t).map(|j| pr.min_cost(j)).collect();
    let lb: f64 = mins.iter().sum();
    // Feasible start: repair clamps to [0, 1] and sum <= s; make sum >= 1 too.
    let mut y = repair(y0, s, false);
    let mut cuts: Vec<Cut> = Vec::new();
    let mut best = (f64::INFINITY, y.clone());
    let mut theta = lb;
    let mut mu = Vec::new();
    let mut mu_lb = 1.0;
    let mut converged = false;
    // Warm start: the cut points active at the end of the previous call, re-evaluated (the
    // function changes with the active set and the pruning, the points stay feasible).
    for p in warm.drain(..) {
        let mut p = p;
        p.resize(a, 0.0);
        let p = repair(&p, s, false);
        let mut g = vec![0.0; a];
        let f = pr.eval(&p, &mut g, &mut parts);
        if f < best.0 {
            best = (f, p.clone());
        }
        let rhs = g.iter().zip(&p).map(|(g, y)| g * y).sum::<f64>() - f;
        cuts.push(Cut { y: p, g, rhs });
    }
    let mut evaluations = 0;
    while evaluations < max_cuts {
        evaluations += 1;
        let mut g = vec![0.0; a];
        let f = pr.eval(&y, &mut g, &mut parts);
        if f < best.0 {
            best = (f, y.clone());
        }
        if !mu.is_empty() && best.0 - theta <= tol * best.0.abs().max(1e-12) {
            converged = true;
            break;
        }
        let rhs = g.iter().zip(&y).map(|(g, y)| g * y).sum::<f64>() - f;
        cuts.push(Cut { y, g, rhs });
        let (y_new, th, m, ml) = master(&cuts, a, s, lb)?;
        if th <= theta - 1e-9 * theta.abs().max(1.0) {
            // The master value must not decrease: numerical trouble.
            break;
        }
        let rose = th > theta + 1e-9 * theta.abs().max(1e-12);
        theta = theta.max(th);
        mu = m;
        mu_lb = ml;
        y = repair(&y_new, s, false);
        if rose {
            // Cut deletion after a strict increase of the master value: inactive cuts go.
            let mut i = 0;
            cuts.retain(|_| {
                i += 1;
                mu[i - 1] > 1e-12
            });
            mu.retain(|&w| w > 1e-12);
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

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(40))]

        /// The cutting-plane optimum of the pruned restricted LP equals Clarabel's, and both the
        /// primal point and the dual point certify it.
        #[test]
        fn restricted_value_equals_clarabel(seed in 0u64..1_000_000, family in 0u8..2,
                                            a in 2usize..9, t in 3usize..40, s in 1usize..4,
                                            keep in 1usize..6, with_rho in any::<bool>()) {
            let rows = crate::pruned::random_rows(seed, family, a, t);
            let rho = with_rho.then_some(2.0);
            let s = s.min(a);
            let keep = vec![keep; t];
            let reference = solve_lp(&rows, a, t, s, rho, &keep).unwrap();
            let y0 = vec![0.0; a];
            let ours = solve_restricted(&rows, a, t, s, rho, &keep, &y0, &mut Vec::new(), 10_000, 1e-10).unwrap().expect("converged");
            let f_ref = pruned_value(&rows, a, t, rho, &keep, &reference.y);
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
