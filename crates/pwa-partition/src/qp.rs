//! The Crammer-Singer soft-margin QP with biases, assembled sparse and solved by Clarabel.
//!
//! Variables `v = [w_0 (d), ..., w_{s-1} (d), b (s), xi (T)]`. In Clarabel's form
//! `min 1/2 v'Pv + q'v  s.t.  A v + slack = rhs, slack in K`:
//!
//! * `P = diag(kappa I_{sd}, kappa eps I_s, 0_T)`, `kappa = s / (s - 1)`, `q = [0, 0, c_t]`;
//! * row 0 (zero cone): `sum_i b_i = 0` (the gauge of the biases);
//! * one row per observation `t` and region `j != y_t` (nonnegative cone):
//!   `-((w_{y_t} - w_j) . z_t + b_{y_t} - b_j + xi_t) <= -1`;
//! * one row per observation (nonnegative cone): `-xi_t <= 0`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use ndarray::{Array1, Array2, ArrayView2};

use crate::error::PartitionError;

/// The data of one QP: standardized features, labels, per-observation hinge costs.
pub(crate) struct Qp<'a> {
    /// Features, T x d (already standardized, active columns only).
    pub z: ArrayView2<'a, f64>,
    /// Labels in `0..n_regions`, one per row of `z`.
    pub labels: &'a [usize],
    /// Cost `c_t = C * weight_t > 0` of the slack of each observation.
    pub costs: &'a [f64],
    /// Number of regions s >= 2.
    pub n_regions: usize,
    /// Relative bias regularization eps >= 0.
    pub bias_regularization: f64,
    /// Hinge terms taken as linear (rows of a working set in their linear regime, see
    /// [`Qp::solve_working_set`]): added to the objective; `None` for the plain QP.
    pub linear: Option<&'a Linear>,
}

/// The sum `sum_{t in L} c_t (1 - (w_{y_t} - w_{j_t}) . z_t - b_{y_t} + b_{j_t})` of linearized
/// hinge terms, as coefficients on the variables.
#[derive(Clone, Debug, Default)]
pub(crate) struct Linear {
    /// Coefficient of `w_{i,k}` at `i * d + k`.
    pub w: Vec<f64>,
    /// Coefficient of `b_i`.
    pub b: Vec<f64>,
    /// `sum_{t in L} c_t`.
    pub constant: f64,
}

/// The QP's solution and Clarabel's certificate.
#[derive(Clone, Debug)]
pub(crate) struct QpSolution {
    /// Weights in standardized coordinates, s x d, gauge `sum_i w_i = 0`.
    pub weights: Array2<f64>,
    /// Biases, s, gauge `sum_i b_i = 0`.
    pub biases: Array1<f64>,
    /// Slacks xi_t.
    #[cfg_attr(not(test), allow(dead_code))]
    pub slacks: Array1<f64>,
    /// Multipliers alpha[t, j] of the margin constraints (0 at j = y_t), T x s.
    #[cfg_attr(not(test), allow(dead_code))]
    pub alpha: Array2<f64>,
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Whether stage 2 (least-norm biases on the optimal face) succeeded.
    pub bias_polished: bool,
    /// Interior-point iterations of both stages.
    pub iterations: u32,
    /// Primal objective at the returned point.
    pub objective: f64,
    /// Dual objective.
    pub dual_objective: f64,
    /// Clarabel's primal residual.
    pub primal_residual: f64,
    /// Clarabel's dual residual.
    pub dual_residual: f64,
    /// Clarabel's solve time of both stages (s).
    pub solve_time: f64,
    /// Solves of the working-set method (stage-1 solves plus extra polish rounds); 0 for the
    /// full solve.
    pub working_set_rounds: usize,
    /// Rows in the final working set (all rows for the full solve).
    pub working_set_rows: usize,
    /// Rows whose hinge the final working-set solve took as linear (0 for the full solve).
    #[cfg_attr(not(test), allow(dead_code))]
    pub linearized_rows: usize,
    /// Rows in the QP of the last bias polish (0 without a polish or for the full solve).
    #[cfg_attr(not(test), allow(dead_code))]
    pub polish_rows: usize,
}

/// A QP in Clarabel's form: `(P, q, A, rhs, cones)`.
type ClarabelQp = (
    CscMatrix<f64>,
    Vec<f64>,
    CscMatrix<f64>,
    Vec<f64>,
    Vec<SupportedConeT<f64>>,
);

/// kappa = s / (s - 1): the regularizer `kappa/2 sum_i ||w_i||^2` equals
/// `1/(2(s-1)) sum_{i<j} ||w_i - w_j||^2` in the gauge `sum_i w_i = 0`, and `1/2 ||w||^2` of
/// the binary SVM with `w = w_0 - w_1` when s = 2.
pub(crate) fn kappa(n_regions: usize) -> f64 {
    n_regions as f64 / (n_regions as f64 - 1.0)
}

impl Qp<'_> {
    /// Row of the margin constraint of observation t against region j != y_t.
    fn margin_row(&self, t: usize, j: usize) -> usize {
        let y = self.labels[t];
        debug_assert_ne!(j, y);
        1 + t * (self.n_regions - 1) + if j < y { j } else { j - 1 }
    }

    /// Assembles the stage-1 QP.
    fn assemble(&self) -> ClarabelQp {
        let (t_len, d) = self.z.dim();
        let s = self.n_regions;
        assert_eq!(self.labels.len(), t_len, "Qp: labels length");
        assert_eq!(self.costs.len(), t_len, "Qp: costs length");
        assert!(s >= 2, "Qp: needs at least two regions");
        let n_w = s * d;
        let n = n_w + s + t_len;
        let m_margin = t_len * (s - 1);
        let m = 1 + m_margin + t_len;
        let kappa = kappa(s);

        // P: diagonal (upper triangle of a diagonal matrix).
        let mut p_colptr = Vec::with_capacity(n + 1);
        let mut p_rowval = Vec::with_capacity(n_w + s);
        let mut p_nzval = Vec::with_capacity(n_w + s);
        p_colptr.push(0);
        for col in 0..n {
            let value = if col < n_w {
                kappa
            } else if col < n_w + s {
                kappa * self.bias_regularization
            } else {
                0.0
            };
            if value != 0.0 {
                p_rowval.push(col);
                p_nzval.push(value);
            }
            p_colptr.push(p_rowval.len());
        }
        let p = CscMatrix::new(n, n, p_colptr, p_rowval, p_nzval);

        let mut q = vec![0.0; n];
        q[n_w + s..].copy_from_slice(self.costs);
        if let Some(lin) = self.linear {
            q[..n_w].iter_mut().zip(&lin.w).for_each(|(a, b)| *a += b);
            q[n_w..n_w + s]
                .iter_mut()
                .zip(&lin.b)
                .for_each(|(a, b)| *a += b);
        }

        // A, column by column; rows within a column are increasing because margin rows are
        // ordered by t, then j.
        let nnz = m_margin * (2 * d + 3) + s + t_len;
        let mut colptr = Vec::with_capacity(n + 1);
        let mut rowval = Vec::with_capacity(nnz);
        let mut nzval = Vec::with_capacity(nnz);
        colptr.push(0);
        // Columns of w_{i,k} (coefficient z_tk) and then b_i (coefficient 1): in the row of
        // (t, j) the class y_t enters with -1 and the class j with +1.
        for i in 0..s {
            for k in 0..d {
                self.push_class_column(i, |t| self.z[[t, k]], &mut rowval, &mut nzval);
                colptr.push(rowval.len());
            }
        }
        for i in 0..s {
            rowval.push(0);
            nzval.push(1.0);
            self.push_class_column(i, |_| 1.0, &mut rowval, &mut nzval);
            colptr.push(rowval.len());
        }
        for t in 0..t_len {
            for j in 0..s {
                if j != self.labels[t] {
                    rowval.push(self.margin_row(t, j));
                    nzval.push(-1.0);
                }
            }
            rowval.push(1 + m_margin + t);
            nzval.push(-1.0);
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, n, colptr, rowval, nzval);

        let mut rhs = vec![0.0; m];
        rhs[1..=m_margin].fill(-1.0);
        let cones = vec![
            SupportedConeT::ZeroConeT(1),
            SupportedConeT::NonnegativeConeT(m_margin + t_len),
        ];
        (p, q, a, rhs, cones)
    }

    /// Appends the margin-row entries of a column belonging to class `i` whose per-observation
    /// coefficient is `coef(t)`.
    fn push_class_column(
        &self,
        i: usize,
        coef: impl Fn(usize) -> f64,
        rowval: &mut Vec<usize>,
        nzval: &mut Vec<f64>,
    ) {
        let s = self.n_regions;
        for t in 0..self.labels.len() {
            let c = coef(t);
            if self.labels[t] == i {
                for j in 0..s {
                    if j != i {
                        rowval.push(self.margin_row(t, j));
                        nzval.push(-c);
                    }
                }
            } else {
                rowval.push(self.margin_row(t, i));
                nzval.push(c);
            }
        }
    }

    /// Clarabel settings for the given limits.
    fn settings(max_iterations: u32, tolerance: f64) -> DefaultSettings<f64> {
        DefaultSettings::<f64> {
            max_iter: max_iterations,
            verbose: false,
            tol_gap_abs: tolerance,
            tol_gap_rel: tolerance,
            tol_feas: tolerance,
            ..DefaultSettings::default()
        }
    }

    /// Margins `m[t, j] = (w_{y_t} - w_j) . z_t` (0 at `j = y_t`).
    fn weight_margins(&self, weights: &Array2<f64>) -> Array2<f64> {
        let scores = self.z.dot(&weights.t()); // T x s
        let mut m = Array2::zeros(scores.dim());
        for (t, &y) in self.labels.iter().enumerate() {
            for j in 0..self.n_regions {
                if j != y {
                    m[[t, j]] = scores[[t, y]] - scores[[t, j]];
                }
            }
        }
        m
    }

    /// Slacks `xi_t = max(0, max_{j != y_t} 1 - m[t, j] - (b_{y_t} - b_j))` at fixed margins.
    fn slacks(&self, margins: &Array2<f64>, biases: &Array1<f64>) -> Array1<f64> {
        Array1::from_shape_fn(self.labels.len(), |t| {
            let y = self.labels[t];
            (0..self.n_regions)
                .filter(|&j| j != y)
                .map(|j| 1.0 - margins[[t, j]] - (biases[y] - biases[j]))
                .fold(0.0, f64::max)
        })
    }

    /// Stage 2: with the weights fixed, the biases of least norm among those whose weighted
    /// hinge loss is within `budget` (the stage-1 hinge loss plus a tolerance), in the gauge
    /// `sum_i b_i = 0`. This is the limit eps -> 0+ of the bias choice, resolved accurately
    /// (an interior-point method cannot resolve a curvature of eps, see docs/partition.md).
    /// Returns the biases, the iterations and the solve time, or `None` if Clarabel does not solve it.
    fn polish_biases(
        &self,
        margins: &Array2<f64>,
        budget: f64,
        max_iterations: u32,
        tolerance: f64,
    ) -> Option<(Array1<f64>, u32, f64)> {
        self.polish_biases_linear(margins, budget, None, max_iterations, tolerance)
    }

    /// [`Qp::polish_biases`] with linearized hinge terms `lin = (coefficients of b, constant)`
    /// added to the hinge loss of the budget row.
    fn polish_biases_linear(
        &self,
        margins: &Array2<f64>,
        budget: f64,
        lin: Option<(&[f64], f64)>,
        max_iterations: u32,
        tolerance: f64,
    ) -> Option<(Array1<f64>, u32, f64)> {
        let t_len = self.labels.len();
        let s = self.n_regions;
        let n = s + t_len;
        let m_margin = t_len * (s - 1);
        let m = 1 + m_margin + t_len + 1;
        let p = CscMatrix::new(
            n,
            n,
            (0..=n).map(|c| c.min(s)).collect(),
            (0..s).collect(),
            vec![1.0; s],
        );
        let q = vec![0.0; n];
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for i in 0..s {
            rowval.push(0);
            nzval.push(1.0);
            self.push_class_column(i, |_| 1.0, &mut rowval, &mut nzval);
            if let Some((coef, _)) = lin
                && coef[i] != 0.0
            {
                rowval.push(m - 1);
                nzval.push(coef[i]);
            }
            colptr.push(rowval.len());
        }
        for t in 0..t_len {
            for j in 0..s {
                if j != self.labels[t] {
                    rowval.push(self.margin_row(t, j));
                    nzval.push(-1.0);
                }
            }
            rowval.push(1 + m_margin + t);
            nzval.push(-1.0);
            rowval.push(m - 1);
            nzval.push(self.costs[t]);
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, n, colptr, rowval, nzval);
        let mut rhs = vec![0.0; m];
        for t in 0..t_len {
            for j in 0..s {
                if j != self.labels[t] {
                    rhs[self.margin_row(t, j)] = margins[[t, j]] - 1.0;
                }
            }
        }
        rhs[m - 1] = budget - lin.map_or(0.0, |(_, c)| c);
        let cones = [
            SupportedConeT::ZeroConeT(1),
            SupportedConeT::NonnegativeConeT(m - 1),
        ];
        let mut solver = DefaultSolver::new(
            &p,
            &q,
            &a,
            &rhs,
            &cones,
            Self::settings(max_iterations, tolerance),
        )
        .ok()?;
        solver.solve();
        let sol = &solver.solution;
        if !matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return None;
        }
        let mut b = Array1::from(sol.x[..s].to_vec());
        let mean = b.sum() / s as f64;
        b -= mean;
        Some((b, sol.iterations, sol.solve_time))
    }

    /// Weighted hinge loss `sum_t c_t xi_t` at fixed margins and biases.
    fn hinge(&self, margins: &Array2<f64>, biases: &Array1<f64>) -> f64 {
        self.slacks(margins, biases)
            .iter()
            .zip(self.costs)
            .map(|(x, c)| x * c)
            .sum::<f64>()
    }

    /// The hinge-loss budget of the bias polish: the stage-1 hinge loss `H` plus `tol (1 + H)`.
    fn polish_budget(&self, margins: &Array2<f64>, biases: &Array1<f64>, tolerance: f64) -> f64 {
        let stage1_hinge = self.hinge(margins, biases);
        stage1_hinge + tolerance * (1.0 + stage1_hinge)
    }

    /// Stage 1 alone: the QP solved by Clarabel, weights and biases moved to the exact gauge.
    fn stage1(&self, max_iterations: u32, tolerance: f64) -> Result<Stage1, PartitionError> {
        let (t_len, d) = self.z.dim();
        let s = self.n_regions;
        let (p, q, a, rhs, cones) = self.assemble();
        let settings = Self::settings(max_iterations, tolerance);
        let mut solver = DefaultSolver::new(&p, &q, &a, &rhs, &cones, settings).map_err(|e| {
            PartitionError::SolverFailed {
                status: format!("a set-up error ({e})"),
                iterations: 0,
            }
        })?;
        solver.solve();
        let sol = &solver.solution;
        if !matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return Err(PartitionError::SolverFailed {
                status: format!("{:?}", sol.status),
                iterations: sol.iterations,
            });
        }
        let x = &sol.x;
        let mut weights = Array2::from_shape_vec((s, d), x[..s * d].to_vec())
            .expect("weights block has s*d entries");
        let mut biases = Array1::from(x[s * d..s * d + s].to_vec());
        // Exact gauge: constraints see only differences, so removing the mean over regions
        // changes no prediction and can only lower the objective.
        let mean_w = weights.mean_axis(ndarray::Axis(0)).expect("s >= 2 rows");
        for mut row in weights.rows_mut() {
            row -= &mean_w;
        }
        let mean_b = biases.sum() / s as f64;
        biases -= mean_b;
        let mut alpha = Array2::zeros((t_len, s));
        for t in 0..t_len {
            for j in 0..s {
                if j != self.labels[t] {
                    alpha[[t, j]] = sol.z[self.margin_row(t, j)];
                }
            }
        }
        Ok(Stage1 {
            weights,
            biases,
            alpha,
            status: sol.status,
            iterations: sol.iterations,
            solve_time: sol.solve_time,
            dual_objective: sol.obj_val_dual,
            primal_residual: sol.r_prim,
            dual_residual: sol.r_dual,
        })
    }

    /// The solution from a stage-1 point of this QP and, if stage 2 ran, its biases (with its
    /// iterations and time): the polished biases are kept only if they keep this QP's hinge
    /// loss within the polish budget (up to the solver's feasibility tolerance).
    fn finish(
        &self,
        stage1: Stage1,
        margins: &Array2<f64>,
        polished: Option<(Array1<f64>, u32, f64)>,
        tolerance: f64,
    ) -> QpSolution {
        let s = self.n_regions;
        let budget = self.polish_budget(margins, &stage1.biases, tolerance);
        let Stage1 {
            weights,
            mut biases,
            alpha,
            status,
            mut iterations,
            mut solve_time,
            dual_objective,
            primal_residual,
            dual_residual,
        } = stage1;
        let mut bias_polished = false;
        if let Some((b, it, time)) = polished {
            solve_time += time;
            // Accept only if it keeps the hinge loss within the budget (up to the solver's
            // feasibility tolerance); otherwise keep the stage-1 biases.
            if self.hinge(margins, &b) <= budget + tolerance * (1.0 + budget) {
                biases = b;
                bias_polished = true;
            }
            iterations += it;
        }
        let slacks = self.slacks(margins, &biases);
        let kap = kappa(s);
        let objective = 0.5 * kap * weights.iter().map(|v| v * v).sum::<f64>()
            + 0.5 * kap * self.bias_regularization * biases.iter().map(|v| v * v).sum::<f64>()
            + slacks
                .iter()
                .zip(self.costs)
                .map(|(x, c)| x * c)
                .sum::<f64>();
        QpSolution {
            weights,
            biases,
            slacks,
            alpha,
            status,
            bias_polished,
            iterations,
            objective,
            dual_objective,
            primal_residual,
            dual_residual,
            solve_time,
            working_set_rounds: 0,
            working_set_rows: self.labels.len(),
            linearized_rows: 0,
            polish_rows: 0,
        }
    }

    /// Solves the QP with Clarabel (stage 1), then, if `polish`, polishes the biases (stage 2).
    pub fn solve(
        &self,
        max_iterations: u32,
        tolerance: f64,
        polish: bool,
    ) -> Result<QpSolution, PartitionError> {
        let stage1 = self.stage1(max_iterations, tolerance)?;
        let margins = self.weight_margins(&stage1.weights);
        let polished = if polish {
            let budget = self.polish_budget(&margins, &stage1.biases, tolerance);
            self.polish_biases(&margins, budget, max_iterations, tolerance)
        } else {
            None
        };
        Ok(self.finish(stage1, &margins, polished, tolerance))
    }

    /// `u_j = 1 - m[t, j] - (b_{y_t} - b_j)` of row `t` at its largest and second largest
    /// `j != y_t` (`-inf` when there is no second): `(argmax, largest, second)`.
    fn hinge_terms(
        &self,
        margins: &Array2<f64>,
        biases: &Array1<f64>,
        t: usize,
    ) -> (usize, f64, f64) {
        let y = self.labels[t];
        let mut best = (usize::MAX, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for j in (0..self.n_regions).filter(|&j| j != y) {
            let u = 1.0 - margins[[t, j]] - (biases[y] - biases[j]);
            if u > best.1 {
                best = (j, u, best.1);
            } else if u > best.2 {
                best.2 = u;
            }
        }
        best
    }

    /// Whether row `t`, linearized on its term `k`, is contradicted by the point: that term
    /// `u_k` is negative or below the row's largest term `u` (its hinge), beyond `tolerance`.
    fn linear_term_wrong(
        &self,
        margins: &Array2<f64>,
        biases: &Array1<f64>,
        t: usize,
        k: usize,
        u: f64,
        tolerance: f64,
    ) -> bool {
        let y = self.labels[t];
        let uk = 1.0 - margins[[t, k]] - (biases[y] - biases[k]);
        uk < -tolerance || uk < u - tolerance
    }

    /// Moves the rows whose state the point (`margins`, `biases`) contradicts, returns how many
    /// moved: a row left out ([`RowState::Out`]) with a hinge above `tolerance` enters, as
    /// [`RowState::Linear`] if deep in the linear regime of one constraint (its largest `u_j`
    /// at least [`LINEAR_DEPTH`], and that much above every other `u`), else into the QP
    /// ([`RowState::In`]); a linearized row whose linear term is not its hinge (up to
    /// `tolerance`) enters the QP. When any row moved, the rows left out within [`JOIN_BAND`]
    /// of their margin (`u > -JOIN_BAND`) enter too, the same way (only the rounds' path
    /// changes: the optimality test is the one above). With `shrink`, rows of the QP deep in
    /// the linear regime are linearized too when any row moved (done once: the state then only
    /// moves from `Out` to `Linear` to `In`, so the rounds end).
    fn update_states(
        &self,
        margins: &Array2<f64>,
        biases: &Array1<f64>,
        state: &mut [RowState],
        tolerance: f64,
        shrink: bool,
        linearize: bool,
    ) -> usize {
        let deep =
            |u: f64, second: f64| linearize && u >= LINEAR_DEPTH && u - second >= LINEAR_DEPTH;
        // The state a row takes when it enters: linearized if deep, else in the QP.
        let enter = |(j, u, second): (usize, f64, f64)| {
            if deep(u, second) {
                RowState::Linear(j)
            } else {
                RowState::In
            }
        };
        // Every row's terms at this point, once (the passes below only read them).
        let terms: Vec<(usize, f64, f64)> = (0..state.len())
            .map(|t| self.hinge_terms(margins, biases, t))
            .collect();
        let mut moved = 0;
        for (t, st) in state.iter_mut().enumerate() {
            let (_, u, _) = terms[t];
            match *st {
                RowState::Out if u > tolerance => {
                    *st = enter(terms[t]);
                    moved += 1;
                }
                RowState::Linear(k)
                    if self.linear_term_wrong(margins, biases, t, k, u, tolerance) =>
                {
                    *st = RowState::In;
                    moved += 1;
                }
                _ => {}
            }
        }
        if moved > 0 {
            for (t, st) in state.iter_mut().enumerate() {
                if *st == RowState::Out && terms[t].1 > -JOIN_BAND {
                    *st = enter(terms[t]);
                }
            }
        }
        if shrink && moved > 0 {
            for (t, st) in state.iter_mut().enumerate() {
                let (j, u, second) = terms[t];
                if *st == RowState::In && deep(u, second) {
                    *st = RowState::Linear(j);
                }
            }
        }
        moved
    }

    /// Rows of state `Out` whose margin constraint is violated by more than `tolerance` at
    /// weights (through `margins`) and `biases`, or of state `Linear` whose linear term is not
    /// their hinge: leaving them as they are may change the optimum.
    fn violators(
        &self,
        margins: &Array2<f64>,
        biases: &Array1<f64>,
        state: &[RowState],
        tolerance: f64,
    ) -> Vec<usize> {
        (0..self.labels.len())
            .filter(|&t| {
                let (_, u, _) = self.hinge_terms(margins, biases, t);
                match state[t] {
                    RowState::Out => u > tolerance,
                    RowState::Linear(k) => {
                        self.linear_term_wrong(margins, biases, t, k, u, tolerance)
                    }
                    RowState::In => false,
                }
            })
            .collect()
    }

    /// The same QP solved exactly on a working set of rows, grown until it is optimal for all.
    ///
    /// Each row is in the QP, left out, or linearized: its hinge `max(0, max_j u_j)` replaced
    /// by the one term `u_j` it takes (a row deep on the wrong side of one margin constraint,
    /// whose multiplier is then `c_t`; the terms of all such rows sum to one linear function of
    /// `(W, b)`). Each replacement is a lower bound of the row's hinge (0 <= hinge,
    /// `u_j <= hinge`), so the problem solved is a relaxation of the full QP; if its solution
    /// leaves every row left out at zero hinge (margin >= 1 up to `tolerance`) and every
    /// linearized row's hinge equal to its term (up to `tolerance`), it has the same objective
    /// in the full QP, hence is its optimum, and the multipliers (0 outside, `c_t` on the
    /// linearized term) complete a KKT point. Otherwise the rows that contradict it move
    /// (see [`Qp::update_states`]) and it is solved again. The bias polish runs on a relaxation
    /// of its own: the final working set without its rows at least [`POLISH_BAND`] past their
    /// margin (left out) and with its rows [`POLISH_BAND`] deep in the linear regime of one
    /// constraint linearized, the linearized terms in its budget row. At the stage-1 point
    /// these rows' hinges are what the relaxation takes (0, or the one term), so the budget is
    /// the full one; its feasible set contains the full polish's, so its least-norm biases are
    /// the full polish's as soon as they leave every row as the stage-1 point does: otherwise
    /// those rows join the polish's QP and it runs again (the stage-1 point stays optimal: the
    /// rows that join have their stage-1 hinge). The
    /// acceptance test of the polish and the objective are evaluated on all rows. If a
    /// relaxation with linearized rows fails to solve (e.g. unbounded biases without
    /// `bias_regularization`), its linearized rows join the QP.
    pub fn solve_working_set(
        &self,
        initial: &[usize],
        max_iterations: u32,
        tolerance: f64,
        polish: bool,
    ) -> Result<QpSolution, PartitionError> {
        let t_len = self.labels.len();
        let s = self.n_regions;
        let mut state = vec![RowState::Out; t_len];
        for &t in initial {
            state[t] = RowState::In;
        }
        let mut linearize = self.bias_regularization > 0.0;
        let mut rounds = 0usize;
        let mut iterations = 0u32;
        let mut solve_time = 0.0;
        loop {
            rounds += 1;
            let sub = SubProblem::gather(self, &state);
            let sub_qp = sub.qp(self);
            let mut stage1 = match sub_qp.stage1(max_iterations, tolerance) {
                Ok(st) => st,
                Err(_) if !sub.linear_rows.is_empty() => {
                    linearize = false;
                    state.iter_mut().for_each(|st| {
                        if matches!(st, RowState::Linear(_)) {
                            *st = RowState::In;
                        }
                    });
                    continue;
                }
                Err(e) => return Err(e),
            };
            iterations += stage1.iterations;
            solve_time += stage1.solve_time;
            let margins = self.weight_margins(&stage1.weights);
            if self.update_states(
                &margins,
                &stage1.biases,
                &mut state,
                tolerance,
                rounds == 1,
                linearize,
            ) > 0
            {
                continue;
            }
            let stage1_sub = sub;
            let mut polished = None;
            // The polish's own working set (see POLISH_BAND): the checks below hold it to
            // every row, so only its time depends on this choice.
            if polish {
                for (t, st) in state.iter_mut().enumerate() {
                    if *st == RowState::In {
                        let (j, u, second) = self.hinge_terms(&margins, &stage1.biases, t);
                        if u < -POLISH_BAND {
                            *st = RowState::Out;
                        } else if linearize && u >= POLISH_BAND && u - second >= POLISH_BAND {
                            *st = RowState::Linear(j);
                        }
                    }
                }
            }
            let mut sub = SubProblem::gather(self, &state);
            let mut polishing = polish;
            let mut polish_rows = 0;
            while polishing {
                let sub_qp = sub.qp(self);
                let sub_margins = sub_qp.weight_margins(&stage1.weights);
                let (coef, constant) = sub.linear_bias_terms(self, &margins);
                let lin_at = |b: &Array1<f64>| {
                    constant + coef.iter().zip(b).map(|(c, b)| c * b).sum::<f64>()
                };
                let hinge = sub_qp.hinge(&sub_margins, &stage1.biases) + lin_at(&stage1.biases);
                let budget = hinge + tolerance * (1.0 + hinge);
                let lin = (!sub.linear_rows.is_empty()).then_some((coef.as_slice(), constant));
                let Some((b, it, time)) = sub_qp.polish_biases_linear(
                    &sub_margins,
                    budget,
                    lin,
                    max_iterations,
                    tolerance,
                ) else {
                    polishing = false;
                    continue;
                };
                iterations += it;
                solve_time += time;
                polish_rows = sub.rows.len();
                let missing = self.violators(&margins, &b, &state, tolerance);
                if missing.is_empty() {
                    polished = Some((b, 0, 0.0));
                    polishing = false;
                    continue;
                }
                rounds += 1;
                for t in missing {
                    state[t] = RowState::In;
                }
                sub = SubProblem::gather(self, &state);
            }
            let mut alpha = Array2::zeros((t_len, s));
            for (r, &t) in stage1_sub.rows.iter().enumerate() {
                alpha.row_mut(t).assign(&stage1.alpha.row(r));
            }
            for &(t, j) in &stage1_sub.linear_rows {
                alpha[[t, j]] = self.costs[t];
            }
            stage1.alpha = alpha;
            stage1.iterations = iterations;
            stage1.solve_time = solve_time;
            stage1.dual_objective += stage1_sub.linear.constant;
            let mut solution = self.finish(stage1, &margins, polished, tolerance);
            solution.working_set_rounds = rounds;
            solution.working_set_rows = stage1_sub.rows.len();
            solution.linearized_rows = stage1_sub.linear_rows.len();
            solution.polish_rows = polish_rows;
            return Ok(solution);
        }
    }
}

/// A row's place in the working-set solve ([`Qp::solve_working_set`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RowState {
    /// Left out (its hinge taken as 0).
    Out,
    /// In the QP.
    In,
    /// Its hinge taken as the one term `u_j` of this `j`.
    Linear(usize),
}

/// A row outside the QP whose hinge's largest term `u_j` is at least this, and this much above
/// every other term, is linearized (in margins of the standardized problem: it lies half a
/// margin past its constraint, so the next rounds' small moves keep it in the linear regime).
const LINEAR_DEPTH: f64 = 0.5;

/// While any row violates its margin, the rows left out whose margin is below `1 + JOIN_BAND`
/// (largest term `u_j > -JOIN_BAND`) join too: they are the rows the next round's small moves
/// are likely to push below margin 1, and taking them now saves rounds (each a full solve).
const JOIN_BAND: f64 = 0.5;

/// The bias polish runs on the stage-1 working set without its rows whose largest term is below
/// `-POLISH_BAND` (margin at least `1 + POLISH_BAND`: their hinge stays 0 under the polish's small
/// bias moves) and with its rows at least `POLISH_BAND` deep in the linear regime of one
/// constraint linearized; the polished biases are checked against every row as before.
const POLISH_BAND: f64 = LINEAR_DEPTH;

/// A stage-1 solution before the bias polish.
struct Stage1 {
    weights: Array2<f64>,
    biases: Array1<f64>,
    alpha: Array2<f64>,
    status: SolverStatus,
    iterations: u32,
    solve_time: f64,
    dual_objective: f64,
    primal_residual: f64,
    dual_residual: f64,
}

/// The rows of a working set, gathered into their own arrays, and its linearized rows.
struct SubProblem {
    /// Indices of the rows in the full QP, increasing.
    rows: Vec<usize>,
    z: Array2<f64>,
    labels: Vec<usize>,
    costs: Vec<f64>,
    /// Linearized rows `(t, j)`, increasing in `t`.
    linear_rows: Vec<(usize, usize)>,
    /// Their terms' sum.
    linear: Linear,
}

impl SubProblem {
    fn gather(full: &Qp<'_>, state: &[RowState]) -> Self {
        let rows: Vec<usize> = (0..state.len())
            .filter(|&t| state[t] == RowState::In)
            .collect();
        let linear_rows: Vec<(usize, usize)> = state
            .iter()
            .enumerate()
            .filter_map(|(t, st)| match st {
                RowState::Linear(j) => Some((t, *j)),
                _ => None,
            })
            .collect();
        let (s, d) = (full.n_regions, full.z.ncols());
        let mut linear = Linear {
            w: vec![0.0; s * d],
            b: vec![0.0; s],
            constant: 0.0,
        };
        for &(t, j) in &linear_rows {
            let (y, c) = (full.labels[t], full.costs[t]);
            for k in 0..d {
                let v = c * full.z[[t, k]];
                linear.w[y * d + k] -= v;
                linear.w[j * d + k] += v;
            }
            linear.b[y] -= c;
            linear.b[j] += c;
            linear.constant += c;
        }
        SubProblem {
            z: full.z.select(ndarray::Axis(0), &rows),
            labels: rows.iter().map(|&t| full.labels[t]).collect(),
            costs: rows.iter().map(|&t| full.costs[t]).collect(),
            rows,
            linear_rows,
            linear,
        }
    }

    fn qp<'a>(&'a self, full: &Qp<'_>) -> Qp<'a> {
        Qp {
            z: self.z.view(),
            labels: &self.labels,
            costs: &self.costs,
            n_regions: full.n_regions,
            bias_regularization: full.bias_regularization,
            linear: (!self.linear_rows.is_empty()).then_some(&self.linear),
        }
    }

    /// The linearized terms' sum at fixed weights (through the full QP's `margins`) as a
    /// function of the biases: `(coefficient of each b_i, constant)`.
    fn linear_bias_terms(&self, full: &Qp<'_>, margins: &Array2<f64>) -> (Vec<f64>, f64) {
        let constant = self
            .linear_rows
            .iter()
            .map(|&(t, j)| full.costs[t] * (1.0 - margins[[t, j]]))
            .sum();
        (self.linear.b.clone(), constant)
    }
}
