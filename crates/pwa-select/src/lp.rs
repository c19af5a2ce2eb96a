//! The selection LP over a set of candidates, solved by Clarabel, and exact primal recovery.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolution, DefaultSolver, IPSolver,
    SolverStatus, SupportedConeT,
};

use crate::pruned::Pruned;
use crate::{LpSolverError, SelectError};

/// Runs Clarabel on `min q'x s.t. A x + s = b, s in cones` (`P = 0`) and returns its solution;
/// an error naming `what` unless it ended solved, almost solved, or at an iteration or progress
/// limit (the callers' certificates do not trust its accuracy anyway).
pub(crate) fn run_clarabel(
    pmat: &CscMatrix<f64>,
    q: &[f64],
    amat: &CscMatrix<f64>,
    b: &[f64],
    cones: &[SupportedConeT<f64>],
    settings: DefaultSettings<f64>,
    what: &'static str,
) -> Result<DefaultSolution<f64>, SelectError> {
    let mut solver = DefaultSolver::new(pmat, q, amat, b, cones, settings)
        .map_err(|source| LpSolverError::Setup { what, source })?;
    solver.solve();
    let status = solver.solution.status;
    if !matches!(
        status,
        SolverStatus::Solved
            | SolverStatus::AlmostSolved
            | SolverStatus::MaxIterations
            | SolverStatus::InsufficientProgress
    ) {
        return Err(LpSolverError::Status {
            what,
            status: format!("{status:?}"),
        }
        .into());
    }
    Ok(solver.solution)
}

/// Solution of the (restricted) LP.
pub(crate) struct LpSolution {
    /// `y_k` of the candidates given, repaired to be exactly feasible.
    pub y: Vec<f64>,
    /// Multipliers `v_t` of `sum_k z_kt = 1` (the compact dual's variables).
    pub v: Vec<f64>,
    /// Exact primal value of the repaired `y` (optimal `z` for that `y`).
    pub primal: f64,
    /// Whether the repaired `y` is fractional.
    pub fractional: bool,
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Interior-point iterations (cuts for the cutting planes).
    pub iterations: usize,
    /// Master LPs of the cutting planes that the dual simplex gave up on (Clarabel solved them).
    pub master_fallbacks: usize,
}

/// Solves `min sum L z` over the candidates whose rows are `rows` (`a x T`, row-major), with
/// budget `s` and optional outlier cost `rho`, each observation keeping the cheapest candidates
/// of `pr` and a slack for the rest ([`Pruned`], which says why the bound stays valid; built
/// with the same `rows` and `rho`). With all candidates kept and no `rho` this is the exact LP. The primal value is recomputed
/// exactly on all `a` candidates ([`primal_value`]).
pub(crate) fn solve_lp(
    rows: &[f64],
    a: usize,
    t: usize,
    s: usize,
    rho: Option<f64>,
    pr: &Pruned,
) -> Result<LpSolution, SelectError> {
    let nz = pr.pairs();
    let slack_of: Vec<Option<usize>> = {
        let mut i = 0;
        pr.slack
            .iter()
            .map(|c| {
                c.is_finite().then(|| {
                    i += 1;
                    i - 1
                })
            })
            .collect()
    };
    let ns = pr.slack.iter().filter(|c| c.is_finite()).count();
    let nvar = nz + a + ns;
    // Rows: [0, T) equalities; then z - y <= 0 (nz), -z <= 0 (nz), -u <= 0 (ns), -y <= 0 (a),
    // sum y <= s. (-y <= 0 matters for a candidate none of whose pairs is kept.)
    let r_zy = t;
    let r_zn = t + nz;
    let r_on = t + 2 * nz;
    let r_yn = r_on + ns;
    let r_budget = r_yn + a;
    let nrow = r_budget + 1;

    let mut colptr = Vec::with_capacity(nvar + 1);
    let mut rowval = Vec::with_capacity(4 * nz + 2 * a + 2 * ns);
    let mut nzval = Vec::with_capacity(rowval.capacity());
    let mut q = Vec::with_capacity(nvar);
    colptr.push(0);
    // z variables in pair order; the pairs of each candidate, for the y columns.
    let mut pairs_of: Vec<Vec<usize>> = vec![Vec::new(); a];
    for j in 0..t {
        for i in pr.range(j) {
            rowval.extend_from_slice(&[j, r_zy + i, r_zn + i]);
            nzval.extend_from_slice(&[1.0, 1.0, -1.0]);
            colptr.push(rowval.len());
            q.push(pr.loss[i]);
            pairs_of[pr.idx[i] as usize].push(i);
        }
    }
    for (k, pairs) in pairs_of.iter().enumerate() {
        for &i in pairs {
            rowval.push(r_zy + i);
            nzval.push(-1.0);
        }
        rowval.extend_from_slice(&[r_yn + k, r_budget]);
        nzval.extend_from_slice(&[-1.0, 1.0]);
        colptr.push(rowval.len());
        q.push(0.0);
    }
    for (j, slot) in slack_of.iter().enumerate() {
        if let Some(i) = slot {
            rowval.extend_from_slice(&[j, r_on + i]);
            nzval.extend_from_slice(&[1.0, -1.0]);
            colptr.push(rowval.len());
            q.push(pr.slack[j]);
        }
    }
    let amat = CscMatrix::new(nrow, nvar, colptr, rowval, nzval);
    let pmat = CscMatrix::<f64>::zeros((nvar, nvar));
    let mut b = vec![0.0; nrow];
    b[..t].iter_mut().for_each(|x| *x = 1.0);
    b[r_budget] = s as f64;
    let cones = [
        SupportedConeT::ZeroConeT(t),
        SupportedConeT::NonnegativeConeT(nrow - t),
    ];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(500)
        .build()
        .map_err(|source| LpSolverError::Settings {
            what: "Clarabel",
            source,
        })?;
    // Clarabel's tolerances are absolute at the scale of the data: far from 1, it is given the
    // costs scaled by a power of two to a largest magnitude in [1, 2) ([`unit_scale`]), and
    // its duals are scaled back.
    let c = unit_scale(q.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
    q.iter_mut().for_each(|x| *x *= c);
    let sol = run_clarabel(&pmat, &q, &amat, &b, &cones, settings, "Clarabel")?;
    let status = sol.status;
    let v: Vec<f64> = sol.z[..t].iter().map(|&z| -z / c).collect();
    let y_raw = &sol.x[nz..nz + a];
    let y = repair(y_raw, s, rho.is_some());
    let mut order = Vec::with_capacity(a);
    let primal = primal_value(rows, a, t, &y, rho, &mut order);
    let fractional = y.iter().any(|&x| x > 1e-6 && x < 1.0 - 1e-6);
    Ok(LpSolution {
        y,
        v,
        primal,
        fractional,
        status,
        iterations: sol.iterations as usize,
        master_fallbacks: 0,
    })
}

/// For Clarabel, whose tolerances are absolute at the scale of its data: the power of two that
/// scales a largest magnitude `m` outside `[2^-20, 2^20]` into `[1, 2)`, else 1 (within that
/// range Clarabel is accurate, and its results are left as they were). The exponent is clamped
/// to +-1000, so the factor is always a finite normal number.
pub(crate) fn unit_scale(m: f64) -> f64 {
    if m == 0.0 || !m.is_finite() {
        return 1.0;
    }
    let e = m.log2().floor() as i32;
    if (-20..=20).contains(&e) {
        return 1.0;
    }
    2f64.powi((-e).clamp(-1000, 1000))
}

/// Makes `y` exactly feasible: `0 <= y <= 1`, `sum y <= s`, and (without outlier candidate)
/// `sum y >= 1` so that every observation can be served. A shortfall of `sum y` is met by the
/// largest entry alone (all others zeroed): for the interior points of Clarabel and of the
/// interior-point method, whose small entries are mostly noise, that integral point is usually
/// the better one. See [`repair_near`] for the points of the cutting planes.
pub(crate) fn repair(y_raw: &[f64], s: usize, has_out: bool) -> Vec<f64> {
    let mut y = clip(y_raw, s);
    if !has_out && y.iter().sum::<f64>() < 1.0 {
        let i = argmax(&y);
        y.iter_mut().for_each(|x| *x = 0.0);
        y[i] = 1.0;
    }
    y
}

/// Like [`repair`], but a shortfall of `sum y` below 1 is added to the largest entries with room,
/// so that a point feasible up to rounding (a simplex vertex) moves by a rounding error only.
pub(crate) fn repair_near(y_raw: &[f64], s: usize) -> Vec<f64> {
    let mut y = clip(y_raw, s);
    let mut by_size: Vec<usize> = (0..y.len()).collect();
    by_size.sort_by(|&p, &q| y[q].total_cmp(&y[p]).then(p.cmp(&q)));
    // A few rounds absorb the summation error of the first.
    for _ in 0..3 {
        let mut short = 1.0 - y.iter().sum::<f64>();
        if short <= 0.0 {
            return y;
        }
        for &k in &by_size {
            let add = (1.0 - y[k]).min(short);
            y[k] += add;
            short -= add;
            if short <= 0.0 {
                break;
            }
        }
    }
    repair(&y, s, false)
}

/// Clips `y` to `[0, 1]` and scales it down to `sum y <= s`.
fn clip(y_raw: &[f64], s: usize) -> Vec<f64> {
    let mut y: Vec<f64> = y_raw.iter().map(|&x| x.clamp(0.0, 1.0)).collect();
    let sum: f64 = y.iter().sum();
    if sum > s as f64 {
        let f = s as f64 / sum;
        y.iter_mut().for_each(|x| *x = (*x * f).min(1.0));
        // Scaling can leave sum a rounding error above s: shave the largest.
        let sum2: f64 = y.iter().sum();
        if sum2 > s as f64 {
            let i = argmax(&y);
            y[i] = (y[i] - (sum2 - s as f64)).max(0.0);
        }
    }
    y
}

/// Feasible points made from a Clarabel solution `y`, for tests that use it as the reference:
/// `y` repaired, and `y` without its entries below 1e-6 repaired both ways. Clarabel leaves
/// entries of order 1e-9 to 1e-7 on candidates the optimum does not use, which can cost 1e-5
/// at costs of 1e4; the best of these points is a fair (and valid: feasible) reference value.
#[cfg(test)]
pub(crate) fn reference_points(y: &[f64], s: usize, has_out: bool) -> [Vec<f64>; 3] {
    let cleaned: Vec<f64> = y.iter().map(|&x| if x < 1e-6 { 0.0 } else { x }).collect();
    [
        repair(y, s, has_out),
        repair(&cleaned, s, has_out),
        repair(&cleaned, s, false),
    ]
}

fn argmax(y: &[f64]) -> usize {
    let mut i = 0;
    for k in 1..y.len() {
        if y[k] > y[i] {
            i = k;
        }
    }
    i
}

/// Exact LP value for a fixed feasible `y`: each observation fills one unit from its cheapest
/// candidates, at most `y_k` from candidate `k` (the rest, if any, at cost `rho`).
pub(crate) fn primal_value(
    rows: &[f64],
    a: usize,
    t: usize,
    y: &[f64],
    rho: Option<f64>,
    order: &mut Vec<usize>,
) -> f64 {
    let mut total = 0.0;
    for j in 0..t {
        order.clear();
        order.extend((0..a).filter(|&k| y[k] > 0.0));
        order.sort_by(|&p, &q| rows[p * t + j].total_cmp(&rows[q * t + j]).then(p.cmp(&q)));
        let mut rem = 1.0f64;
        let mut cost = 0.0;
        for &k in order.iter() {
            let l = rows[k * t + j];
            if rem <= 0.0 || rho.is_some_and(|r| l >= r) {
                break;
            }
            let take = y[k].min(rem);
            cost += take * l;
            rem -= take;
        }
        if rem > 0.0 {
            // `repair` guarantees sum y >= 1 without the outlier candidate, up to rounding.
            cost += rem
                * match rho {
                    Some(r) => r,
                    None => order.last().map_or(0.0, |&k| rows[k * t + j]),
                };
        }
        total += cost;
    }
    total
}
