//! Subset selection by the convex selection program of PWA identification: paper eq. 8, the LP
//! relaxation of k-median, with certified solvers.
//!
//! Given an `N x T` loss matrix `L` (row `k` = candidate, column `t` = observation; `L[k, t]` is how
//! badly candidate `k` explains observation `t`), [`select`] solves
//!
//! ```text
//! min  sum_kt L_kt z_kt   s.t.  sum_k z_kt = 1 (every t),  0 <= z_kt <= y_k,  sum_k y_k <= s
//! ```
//!
//! and returns a [`Selection`]: at most `s` candidates, the assignment of every observation to its
//! best selected candidate (eq. 9), the integer cost, the LP value found, and a dual lower bound
//! that certifies both (weak duality). An optional outlier cost `rho` adds a virtual candidate of
//! constant loss `rho` that does not count toward `s`; observations it takes are outliers.
//!
//! Two solvers behind one interface ([`SolverChoice`]): an exact reference through Clarabel on the
//! sparse LP, and a dedicated column-generation solver that needs only passes over the matrix plus
//! a small restricted LP, also available matrix-free through a [`LossOracle`]
//! ([`select_matrix_free`]). See `docs/selection.md` for the mathematics and measured numbers.
//!
//! The priced form (a cost `lambda` per selected candidate instead of the budget `s`:
//! [`select_priced`]) and its path over `lambda` with the certified cost at every `s`
//! ([`selection_path`]) are built on the same solvers; see `docs/structure.md`.
//!
//! ```
//! use ndarray::array;
//! use pwa_select::{select, SelectConfig};
//!
//! // Three candidates, four observations: candidates 0 and 2 together explain everything.
//! let loss = array![[0.0, 0.1, 5.0, 5.0], [1.0, 1.0, 1.0, 1.0], [5.0, 5.0, 0.2, 0.0]];
//! let sel = select(loss.view(), &SelectConfig::new(2)).unwrap();
//! assert_eq!(sel.selected, vec![0, 2]);
//! assert_eq!(sel.assignment, vec![Some(0), Some(0), Some(1), Some(1)]);
//! assert!((sel.integer_cost - 0.3).abs() < 1e-12);
//! assert!(sel.lower_bound <= sel.integer_cost && sel.gap <= 1e-6);
//! ```

mod branch;
mod bundle;
mod colgen;
mod generate;
mod integer;
mod ipm;
mod lp;
mod master;
mod path;
mod pruned;
mod solve;
mod source;

use serde::{Deserialize, Serialize};

pub use generate::{
    CandidateGenerator, GeneratedSelection, GenerationRequest, select_with_generator,
};
pub use path::{
    PathPoint, PathSolver, PricedSelection, SelectionPath, select_priced, selection_path,
};
pub use solve::{select, select_matrix_free};

/// Which solver [`select`] uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum SolverChoice {
    /// Exact solver for small problems (`N * T <= 5000`), dedicated solver otherwise (default).
    #[default]
    Auto,
    /// Clarabel on the full sparse LP (`N * T` variables): the reference, for small problems.
    Exact,
    /// Column generation over candidates: passes over the matrix plus a small restricted LP.
    Dedicated,
}

/// How the dedicated solver solves its restricted LP over the active candidates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum RestrictedSolver {
    /// Cutting planes on the `|A|`-dimensional convex piecewise-linear objective, with a tiny
    /// master LP (default); when they stall, the interior-point method, then Clarabel.
    #[default]
    CuttingPlane,
    /// A dedicated primal-dual interior-point method whose Newton systems reduce to
    /// `|A| x |A|`; falls back to Clarabel if it does not converge.
    InteriorPoint,
    /// Clarabel on the pruned restricted LP (all kept `z_kt` variables).
    Clarabel,
}

/// Settings of the selection solvers; validated once before any work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectConfig {
    /// Maximum number of selected candidates `s` (default 1; must be >= 1).
    pub modes: usize,
    /// Outlier cost `rho` (default `None`): a virtual candidate of constant loss `rho`, not counted
    /// in `s`. Must be finite and > 0.
    pub outlier_cost: Option<f64>,
    /// Requested relative gap between primal and dual bound (default `1e-6`; finite, >= 0).
    pub gap_tolerance: f64,
    /// Solver (default [`SolverChoice::Auto`]).
    pub solver: SolverChoice,
    /// Maximum column-generation iterations of the dedicated solver (default 100; >= 1).
    pub max_iterations: usize,
    /// Improve the integer solution by swap local search (default `true`).
    pub local_search: bool,
    /// Maximum sweeps (one pass over the matrix each) of the swap local search (default 50).
    pub max_swap_passes: usize,
    /// Candidates added to the restricted LP per column-generation iteration (default 4; >= 1).
    pub columns_per_iteration: usize,
    /// Candidates initially kept per observation in the restricted LP of the dedicated solver
    /// (default 8; at least `s + 1` is used): the rest are priced by a slack, and observations
    /// whose slack is in use get more, see `docs/selection.md`.
    pub keep_per_observation: usize,
    /// Restricted-LP solver of the dedicated solver (default [`RestrictedSolver::CuttingPlane`]).
    pub restricted_solver: RestrictedSolver,
    /// Maximum cuts per restricted LP before falling back to the interior-point method (and
    /// Clarabel), for up to 2000 observations; with `T` observations the limit is this times
    /// `T / 2000` (rounded down, at least once). Default 1000; >= 1.
    pub max_cuts: usize,
    /// Wall-clock seconds the branch-and-bound may spend after the LP to prove the integer
    /// optimum when the LP's is fractional (default 5; finite, >= 0; 0 = no branch-and-bound,
    /// then the status is [`SelectStatus::LpOptimal`] as before). At the limit it stops with its
    /// best integer solution, the bound it proved and [`SelectStatus::IntegerLimit`]. The
    /// default fits the PWA pipelines, whose selection takes well under a second at their usual
    /// sizes: a few seconds prove the fractional instances measured in `docs/selection.md`,
    /// without letting a hard one run unbounded. A run that hits it is not deterministic.
    pub integer_time_limit: f64,
    /// Maximum nodes of the branch-and-bound (default 100,000; >= 1): a deterministic limit.
    pub max_nodes: usize,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            modes: 1,
            outlier_cost: None,
            gap_tolerance: 1e-6,
            solver: SolverChoice::Auto,
            max_iterations: 100,
            local_search: true,
            max_swap_passes: 50,
            columns_per_iteration: 4,
            keep_per_observation: 8,
            restricted_solver: RestrictedSolver::CuttingPlane,
            max_cuts: 1000,
            integer_time_limit: 5.0,
            max_nodes: 100_000,
        }
    }
}

impl SelectConfig {
    /// Default settings with `modes` = `s`.
    pub fn new(modes: usize) -> Self {
        Self {
            modes,
            ..Self::default()
        }
    }

    /// Checks every setting; called by [`select`] before any work.
    pub fn validate(&self) -> Result<(), SelectError> {
        let bad = |parameter: &'static str, reason: String| {
            Err(SelectError::InvalidConfig { parameter, reason })
        };
        if self.modes == 0 {
            return bad("modes", "must be at least 1, got 0".into());
        }
        if let Some(rho) = self.outlier_cost
            && !(rho.is_finite() && rho > 0.0)
        {
            return bad("outlier_cost", format!("must be finite and > 0, got {rho}"));
        }
        if !(self.gap_tolerance.is_finite() && self.gap_tolerance >= 0.0) {
            return bad(
                "gap_tolerance",
                format!("must be finite and >= 0, got {}", self.gap_tolerance),
            );
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", "must be at least 1, got 0".into());
        }
        if self.max_cuts == 0 {
            return bad("max_cuts", "must be at least 1, got 0".into());
        }
        if !(self.integer_time_limit.is_finite() && self.integer_time_limit >= 0.0) {
            return bad(
                "integer_time_limit",
                format!("must be finite and >= 0, got {}", self.integer_time_limit),
            );
        }
        if self.max_nodes == 0 {
            return bad("max_nodes", "must be at least 1, got 0".into());
        }
        if self.columns_per_iteration == 0 {
            return bad("columns_per_iteration", "must be at least 1, got 0".into());
        }
        Ok(())
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum SelectStatus {
    /// The integer solution is proved optimal for k-median (with the outlier cost, if any) within
    /// the requested gap: by the LP bound alone, or by the branch-and-bound.
    Optimal,
    /// The LP is solved within the requested gap, but its optimum is fractional and the integer
    /// solution (rounding + local search) is further from the bound than requested; the
    /// branch-and-bound was not run (`integer_time_limit = 0`).
    LpOptimal,
    /// The LP is solved within the requested gap, its optimum is fractional, and the
    /// branch-and-bound stopped at its time or node limit before proving the integer solution
    /// optimal: `integer_bound` is the bound it proved, `gap` the gap left.
    IntegerLimit,
    /// The requested gap was not reached (iteration limit or solver accuracy); the certificate
    /// (integer cost, LP value, bound, gap) is still valid.
    GapNotReached,
}

/// The answer of a selection solver, with its certificate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Selected candidate (row) indices, sorted, at most `s`.
    pub selected: Vec<usize>,
    /// Per observation: index into `selected` of the selected candidate with the least loss
    /// (eq. 9; ties to the first), or `None` when the outlier cost is lower or equal (an
    /// outlier).
    pub assignment: Vec<Option<usize>>,
    /// Cost of the integer solution: `sum_t min(min_{k in selected} L_kt, rho)`.
    pub integer_cost: f64,
    /// Best primal LP value found (a feasible LP point; never above `integer_cost`).
    pub lp_objective: f64,
    /// Dual lower bound on the LP (and so on every integer solution), from weak duality.
    pub lower_bound: f64,
    /// Proved lower bound on every integer solution: the LP's `lower_bound`, raised by the
    /// branch-and-bound (the least bound of its open nodes; `integer_cost` once all are pruned).
    pub integer_bound: f64,
    /// Relative gap of the integer solution:
    /// `(integer_cost - integer_bound) / max(|integer_cost|, 1e-12)`.
    pub gap: f64,
    /// Relative gap of the LP: `(lp_objective - lower_bound) / max(|lp_objective|, 1e-12)`.
    pub lp_gap: f64,
    /// Whether the LP solution found is fractional (then `lp_objective < integer_cost` is possible).
    pub lp_fractional: bool,
    /// How the solve ended.
    pub status: SelectStatus,
    /// Which solver ran, e.g. `"dedicated (column generation)"` or `"exact (clarabel: Solved)"`.
    pub solver: String,
    /// Iterations: column-generation rounds (dedicated) or interior-point iterations (exact).
    pub iterations: usize,
    /// Full passes over the loss matrix (or the oracle).
    pub passes: usize,
    /// Largest number of candidates in the restricted LP (dedicated) or `N` (exact).
    pub active_candidates: usize,
    /// Nodes of the branch-and-bound whose LP was solved (0 when it did not run: the LP bound
    /// proved the integer solution, or `integer_time_limit = 0`; the root counts as one).
    pub nodes: usize,
    /// Wall-clock time in seconds.
    pub seconds: f64,
}

impl Selection {
    /// Observations assigned to the outlier candidate (`assignment[t] == None`), ascending.
    pub fn outliers(&self) -> Vec<usize> {
        self.assignment
            .iter()
            .enumerate()
            .filter_map(|(t, a)| a.is_none().then_some(t))
            .collect()
    }
}

/// Losses computed on the fly, for problems too large to hold as a dense matrix.
pub trait LossOracle: Sync {
    /// Number of candidates `N` (rows).
    fn n_candidates(&self) -> usize;
    /// Number of observations `T` (columns).
    fn n_observations(&self) -> usize;
    /// Fills rows `candidates` of the loss matrix into `out`, row-major,
    /// `out.len() == candidates.len() * T`. Must be deterministic.
    fn fill_rows(&self, candidates: std::ops::Range<usize>, out: &mut [f64]);
}

/// Errors of the selection solvers.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SelectError {
    /// A setting is out of range.
    #[error("invalid setting `{parameter}`: {reason}")]
    InvalidConfig {
        /// Name of the field of [`SelectConfig`].
        parameter: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The loss matrix has no rows or no columns.
    #[error("empty loss matrix: {rows} candidates x {cols} observations")]
    Empty {
        /// Number of candidates.
        rows: usize,
        /// Number of observations.
        cols: usize,
    },
    /// The loss matrix is too large to index: more than `u32::MAX` candidates, or more
    /// entries than a buffer can hold.
    #[error(
        "loss matrix of {rows} candidates x {cols} observations is too large (at most {} \
         candidates, and rows x columns x 8 bytes must fit in memory)",
        u32::MAX
    )]
    TooLarge {
        /// Number of candidates.
        rows: usize,
        /// Number of observations.
        cols: usize,
    },
    /// A loss is NaN or infinite (the first in row-major order is named). An infinite loss is
    /// not read as "cannot explain": give a large finite loss, or an outlier cost, instead.
    #[error(
        "loss {value} at row {row}, column {col} (0-based: candidate {row}, observation {col}) \
         is not finite: every loss must be a finite number"
    )]
    NonFiniteLoss {
        /// Candidate (row) index, 0-based.
        row: usize,
        /// Observation (column) index, 0-based.
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// The LP solver failed (its error is the [`std::error::Error::source`]).
    #[error("LP solver failed")]
    Solver(#[from] LpSolverError),
}

/// Why Clarabel, the LP solver of the exact solver and of the dedicated solver's last fallbacks,
/// failed; `what` names the LP (e.g. `"Clarabel"` for a selection LP, `"master LP"`).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LpSolverError {
    /// Its settings were rejected (a bug of this crate: they are fixed).
    #[error("{what}: settings rejected: {source}")]
    Settings {
        /// Which LP.
        what: &'static str,
        /// Clarabel's error.
        #[source]
        source: clarabel::solver::DefaultSettingsBuilderError,
    },
    /// The problem data were rejected at setup.
    #[error("{what}: setup failed: {source}")]
    Setup {
        /// Which LP.
        what: &'static str,
        /// Clarabel's error.
        #[source]
        source: clarabel::solver::SolverError,
    },
    /// It ended without a usable solution (infeasible, numerical error, ...).
    #[error("{what} ended with status {status}")]
    Status {
        /// Which LP.
        what: &'static str,
        /// Clarabel's final status, e.g. `NumericalError`.
        status: String,
    },
}
