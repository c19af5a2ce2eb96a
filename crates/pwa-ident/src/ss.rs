//! State-space PWA identification (paper eqs. 1-2 with the selection of eq. 8).
//!
//! [`identify_ss`] runs, on a [`Dataset`]:
//!
//! 1. **Candidates**: every segment of `segment` (K) samples, every `stride` samples, of every
//!    trial, identified by [`crate::subspace::identify_segment`] (order n). Segments whose input
//!    is not exciting or whose data do not support order n are skipped and counted.
//! 2. **Losses**: `L[k, t]` for candidate k at observation t (see [`SsLoss`]): the state x(t)
//!    is estimated by weighted least squares from the outputs y(t..t+w-1) through the
//!    candidate's observability matrix over w samples (inputs and affine terms accounted),
//!    and the loss is the squared, per-output normalized, error of the candidate's outputs
//!    y(t..t+w) from that state: the fit of the window plus the prediction of the next
//!    sample. With w = 1 and C of full column rank the estimate is `C^+ (y - D u - h)`.
//!    Cost: `O(N T w (n^2 + n p + q n + q p))`, in parallel (rayon), bit-for-bit
//!    deterministic.
//! 3. **Selection** of at most s candidates through [`pwa_select`] (dense matrix, or
//!    matrix-free through the same loss rows when `N T` is large), on the loss bounded by
//!    [`SsConfig::selection_loss_bound`] so that observations no mode explains (a switch
//!    inside the loss window) do not decide which modes are selected.
//! 4. **Common state basis** for the selected modes: output coordinates when q >= n,
//!    otherwise alignment on the states at the switches (see `docs/subspace.md`).
//! 5. **Refit** of every mode by trimmed, iterated least squares (observations whose residual
//!    is far above their mode's median are left out; in output coordinates D is estimated from
//!    every step, by two-stage least squares with past outputs as instruments; for q < n by
//!    minimizing the projected misfit of the mode's output windows, and the modes aligned
//!    again at the final labels' switches), alternating
//!    with a **reassignment** of the observations by a switch-penalized segmentation over the
//!    refitted modes (`crates/pwa-ident/src/ss_refit.rs`).
//! 6. **Partition** of `[x; u]` or `x` by [`pwa_partition`], learned from bracketed labels
//!    (each state labelled by the sample intervals on both sides of it, so that a transition
//!    inside an interval does not mislabel it) with confidence weights, then the PARC-style
//!    relabel / re-learn alternation. Warnings (modes with very few observations, a partition
//!    that disagrees with the labels, segments the input does not excite) go into the report.
//!
//! See `docs/subspace.md` for the reasons and the measured alternatives.

use std::time::Instant;

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis, Slice};
use pwa_core::{
    Dataset, Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel, WindowObserver,
};
use pwa_partition::SvmConfig;
use pwa_select::{LossOracle, SelectConfig, SelectError, Selection, SolverChoice};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use crate::crossing::CrossingPartition;
use crate::error::IdentError;
pub use crate::ss_refit::{PartitionSamples, RefitAcceptance, RefitEstimator, RefitSamples};
use crate::subspace::{
    SubspaceConfig, SubspaceFit, check_finite, identify_segment, lstsq, min_segment_len, to_faer,
    to_ndarray,
};

/// Settings of [`identify_ss`]; validated before any work.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SsConfig {
    /// State dimension n (default 2; >= 1).
    pub order: usize,
    /// Segment length K of the candidates (default 20; at least
    /// [`min_segment_len`]`(p, q, i)`, e.g. 12 for n = 2, p = 1, q = 2).
    pub segment: usize,
    /// Step between the starts of consecutive segments (default 1; >= 1).
    pub stride: usize,
    /// Output window w of the state estimate (default `None`: `ceil(n / q)`, the shortest
    /// that makes the state observable, when q >= n (w = 1 is C's pseudo-inverse), and
    /// `3 ceil(n / q)` when q < n: with a window just long enough to observe the state, the
    /// loss has a single residual degree of freedom, the selection LP is fractional and slow
    /// and eq. 9 is decided by noise; see `docs/subspace.md`).
    pub window: Option<usize>,
    /// Number of modes s (default 2; >= 1).
    pub modes: usize,
    /// Outlier cost rho of the selection, in units of the normalized loss (default `None`).
    pub outlier_cost: Option<f64>,
    /// Bound of the loss the selection (eq. 8) minimizes, in units of the noise level `m`
    /// (the typical loss of a well-fitting candidate, see [`noise_level`]): the selection sees
    /// `c L / (L + c)` with `c = selection_loss_bound * m`, which keeps the order of the
    /// candidates at every observation (so eq. 9 is unchanged) but lets no observation
    /// contribute more than `c` (default `Some(10)`; `None`: the raw loss). Observations that
    /// no mode explains (a switch of the feedthrough D or a reset inside the loss window)
    /// otherwise dominate the sum, and a mode spent on them lowers it more than separating two
    /// modes of similar dynamics; see `docs/subspace.md`, "Bounded selection loss".
    pub selection_loss_bound: Option<f64>,
    /// Half-width h of a moving average along time of every candidate's (bounded) selection
    /// loss within each trial (default 0: the per-observation loss of eq. 8): the selection and
    /// its eq.-9 assignment see, at observation t, the mean loss over t - h ..= t + h of the
    /// same trial. Modes persist for many samples; with one output a single window separates
    /// them only partly, and the average lets the candidate that fits a whole stretch win it.
    /// Measured in `docs/subspace.md`, "Smoothed selection loss".
    pub loss_smoothing: usize,
    /// Domain of the partition: `[x; u]` (default, eq. 2) or `x` only.
    pub partition_domain: PartitionDomain,
    /// Divide each output's residual by that output's standard deviation over the dataset
    /// before squaring (default `true`), so outputs in different units weigh alike.
    pub normalize_outputs: bool,
    /// Refit every selected mode on its assigned observations (default `true`).
    pub refit: bool,
    /// Which observations the refit uses (default [`RefitSamples::Trimmed`]).
    pub refit_samples: RefitSamples,
    /// Estimator of the refit in output coordinates (q = n; default
    /// [`RefitEstimator::InstrumentalVariables`]).
    pub refit_estimator: RefitEstimator,
    /// Which instrumental-variables refits in output coordinates replace the mode (default
    /// [`RefitAcceptance::MedianLoss`]).
    pub refit_acceptance: RefitAcceptance,
    /// Observations whose residual under their mode exceeds this many times the mode's median
    /// residual are trimmed from the refit and relabelled for the partition (default 10; > 1).
    pub trim_factor: f64,
    /// Trimmed-refit iterations (residuals re-decided after each refit; default 3; >= 1).
    pub refit_iterations: usize,
    /// Before every refit after the first, reassign the observations (outliers excepted) with
    /// the refitted modes (default `true`): per trial, the mode sequence of least total loss
    /// plus `switch_penalty` median losses per switch (eq. 9 when the penalty is 0).
    pub reassign: bool,
    /// Cost of a mode switch between consecutive observations in the reassignment, in median
    /// losses (default 3; >= 0). Near a boundary where the modes' dynamics nearly agree,
    /// eq. 9 decides each observation by noise; a switch penalty lets the evidence of the
    /// neighbouring observations decide.
    pub switch_penalty: f64,

    /// Which observations the partition learns from (default [`PartitionSamples::Bracketed`]).
    pub partition_samples: PartitionSamples,
    /// Weigh each observation's hinge loss in the partition's SVM by the confidence of its
    /// label: `min(1, (L_next - L_label) / (confidence_scale * median))`, where `L_next` is the
    /// loss of the next-best mode and `median` the label's median loss (default `true`). Near
    /// a boundary where the modes' dynamics nearly agree, eq. 9 labels are decided by noise;
    /// they then barely pull on the separating surface.
    pub confidence_weights: bool,
    /// The loss margin, in median losses of the mode, that gives an observation full weight
    /// (default 4; > 0).
    pub confidence_scale: f64,
    /// After the SVM, the PARC-style alternation of relabelling and re-learning the partition
    /// (with the refitted modes fixed) while the model loss falls (default `true`; q >= n only:
    /// with longer windows the labels describe windows, not samples). See `docs/subspace.md`.
    pub partition_refinement: bool,
    /// Weight gamma of the partition penalty in the alternation's relabelling (default 10; > 0).
    pub refinement_gamma: f64,
    /// Maximum alternations (default 30; >= 1).
    pub refinement_iterations: usize,
    /// Stop after this many alternations without a lower model loss (default 3; >= 1).
    pub refinement_patience: usize,
    /// Whether and how the partition learns from the crossing points of the label switches
    /// (q = n only; default [`CrossingPartition::Off`]): the state at which each switching
    /// interval crossed from one mode's region into the other's, estimated from the two modes'
    /// fractional zero-order-hold flows ([`crate::crossing`], `docs/subspace.md`).
    pub crossing: CrossingPartition,
    /// Samples on each side of a label switch fitted with its crossing (default 3; >= 1): the
    /// crossing state and time that best explain the samples around the switch, those before
    /// on the first mode's flow and those after on the second's.
    pub crossing_window: usize,
    /// Weight of each crossing sample of [`CrossingPartition::Pairs`] in the SVM (default 5; > 0).
    pub crossing_weight: f64,
    /// Offset of the crossing samples of [`CrossingPartition::Pairs`] from the crossing point,
    /// in samples of the flow (default 0.1; > 0).
    pub crossing_offset: f64,
    /// The alignment of modes at switches (q < n, or modes not in output coordinates) as of
    /// issue 13 (default true): the states are compared at the mode switch, `w / 2` samples
    /// after the change of label (a label describes its window); the least-squares alignment
    /// is refined by the misfit of the outputs around the switches; after the refit and the
    /// reassignment the modes are aligned again at the switches of the final labels; and the
    /// partition's training states are estimated as the classifier estimates new data (the
    /// best window that holds the sample). false: one least-squares alignment at the label
    /// change of the selection's eq.-9 assignment, states from the window starting at t (the
    /// pipeline before). See `docs/subspace.md`, "Single output (q < n)".
    pub realign: bool,
    /// q < n (modes not in output coordinates): refit each mode by minimizing the projected
    /// misfit of its kept observations' windows (Levenberg-Marquardt from the current mode)
    /// instead of regressing its estimated states (default true; false: the state regression
    /// of earlier versions). See `docs/subspace.md`, "Single output (q < n)".
    pub prediction_error_refit: bool,
    /// Solver of the selection (default `Auto`).
    pub solver: SolverChoice,
    /// Relative gap requested from the selection (default `1e-6`).
    pub gap_tolerance: f64,
    /// Seconds the selection's branch-and-bound may spend (default and meaning as
    /// [`SelectConfig::integer_time_limit`]).
    pub integer_time_limit: f64,
    /// Node limit of the selection's branch-and-bound (as [`SelectConfig::max_nodes`]).
    pub max_nodes: usize,
    /// Largest `N * T` for which the loss matrix is stored densely (default 64 000 000, i.e.
    /// 512 MB: the hopper's 7000 x 8000 fits); above it the selection runs matrix-free (rows
    /// recomputed on every pass, about 10x slower on the hopper-size benchmark).
    pub dense_loss_limit: usize,
    /// Subspace identification settings of each segment.
    pub subspace: SubspaceConfig,
    /// SVM settings of the partition.
    pub svm: SvmConfig,
}

impl Default for SsConfig {
    fn default() -> Self {
        Self {
            order: 2,
            segment: 20,
            stride: 1,
            window: None,
            modes: 2,
            outlier_cost: None,
            selection_loss_bound: Some(10.0),
            loss_smoothing: 0,
            integer_time_limit: SelectConfig::default().integer_time_limit,
            max_nodes: SelectConfig::default().max_nodes,
            partition_domain: PartitionDomain::StateInput,
            normalize_outputs: true,
            refit: true,
            refit_samples: RefitSamples::Trimmed,
            refit_estimator: RefitEstimator::InstrumentalVariables,
            refit_acceptance: RefitAcceptance::MedianLoss,
            trim_factor: 10.0,
            refit_iterations: 3,
            reassign: true,
            switch_penalty: 3.0,
            partition_samples: PartitionSamples::Bracketed,
            confidence_weights: true,
            confidence_scale: 4.0,
            partition_refinement: true,
            refinement_gamma: 10.0,
            refinement_iterations: 30,
            refinement_patience: 3,
            crossing: CrossingPartition::Off,
            crossing_window: 3,
            crossing_weight: 5.0,
            crossing_offset: 0.1,
            realign: true,
            prediction_error_refit: true,
            solver: SolverChoice::Auto,
            gap_tolerance: 1e-6,
            dense_loss_limit: 64_000_000,
            subspace: SubspaceConfig::default(),
            svm: SvmConfig::default(),
        }
    }
}

/// Settings checked against the data's dimensions.
#[derive(Debug, Clone, Copy)]
struct Checked {
    n: usize,
    p: usize,
    q: usize,
    window: usize,
}

impl SsConfig {
    /// Checks the settings for p inputs and q outputs (no data needed).
    pub fn validate(&self, n_inputs: usize, n_outputs: usize) -> Result<(), IdentError> {
        self.check(n_inputs, n_outputs).map(|_| ())
    }

    fn check(&self, p: usize, q: usize) -> Result<Checked, IdentError> {
        let bad =
            |name: &'static str, reason: String| Err(IdentError::InvalidSetting { name, reason });
        let i = self.subspace.validate(self.order, q)?;
        let n = self.order;
        let needed = min_segment_len(p, q, i);
        if self.segment < needed {
            return bad(
                "segment",
                format!(
                    "K = {} is too short for order {n} with {i} block rows, {p} inputs and {q} \
                     outputs: need K >= (2p + q + 2) i = {needed}",
                    self.segment
                ),
            );
        }
        if self.stride == 0 {
            return bad("stride", "must be at least 1".into());
        }
        let min_w = n.div_ceil(q);
        let window = self.window.unwrap_or(if q >= n {
            min_w
        } else {
            min_w.saturating_mul(3)
        });
        if window < min_w {
            return bad(
                "window",
                format!(
                    "w = {window} cannot observe {n} states from {q} outputs: need w >= {min_w}"
                ),
            );
        }
        if window > self.segment {
            return bad(
                "window",
                format!(
                    "w = {window} is longer than the segment K = {}: the window of the loss must \
                     fit in a segment (the samples one candidate is fitted on)",
                    self.segment
                ),
            );
        }
        // Kept here (not left to the selection's check) for its message.
        if self.modes == 0 {
            return bad("modes", "must be at least 1".into());
        }
        // outlier_cost and gap_tolerance: checked by the selection's own validation, reported
        // under the same names.
        self.select_config().validate().map_err(|e| match e {
            SelectError::InvalidConfig { parameter, reason } => IdentError::InvalidSetting {
                name: parameter,
                reason,
            },
            other => IdentError::Select(other),
        })?;
        if self.dense_loss_limit == 0 {
            return bad("dense_loss_limit", "must be at least 1".into());
        }
        if let Some(b) = self.selection_loss_bound
            && !(b.is_finite() && b > 0.0)
        {
            return bad(
                "selection_loss_bound",
                format!("must be finite and > 0, got {b}"),
            );
        }
        if !(self.trim_factor.is_finite() && self.trim_factor > 1.0) {
            return bad(
                "trim_factor",
                format!("must be finite and > 1, got {}", self.trim_factor),
            );
        }
        if !(self.confidence_scale.is_finite() && self.confidence_scale > 0.0) {
            return bad(
                "confidence_scale",
                format!("must be finite and > 0, got {}", self.confidence_scale),
            );
        }
        if !(self.switch_penalty.is_finite() && self.switch_penalty >= 0.0) {
            return bad(
                "switch_penalty",
                format!("must be finite and >= 0, got {}", self.switch_penalty),
            );
        }
        if !(self.refinement_gamma.is_finite() && self.refinement_gamma > 0.0) {
            return bad(
                "refinement_gamma",
                format!("must be finite and > 0, got {}", self.refinement_gamma),
            );
        }
        for (name, v) in [
            ("crossing_weight", self.crossing_weight),
            ("crossing_offset", self.crossing_offset),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("must be finite and > 0, got {v}"));
            }
        }
        if self.crossing_window == 0 {
            return bad("crossing_window", "must be at least 1".into());
        }
        if self.refinement_iterations == 0 || self.refinement_patience == 0 {
            return bad(
                "refinement_iterations",
                "refinement_iterations and refinement_patience must be at least 1".into(),
            );
        }
        if self.refit_iterations == 0 {
            return bad("refit_iterations", "must be at least 1".into());
        }
        self.svm.validate()?;
        Ok(Checked { n, p, q, window })
    }

    /// The settings of the selection step.
    fn select_config(&self) -> SelectConfig {
        SelectConfig {
            modes: self.modes,
            outlier_cost: self.outlier_cost,
            gap_tolerance: self.gap_tolerance,
            solver: self.solver,
            integer_time_limit: self.integer_time_limit,
            max_nodes: self.max_nodes,
            ..SelectConfig::default()
        }
    }
}

/// One candidate: where its segment came from and the model estimated on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SsCandidate {
    /// Trial index.
    pub trial: usize,
    /// First sample of the segment in the trial.
    pub start: usize,
    /// The subspace fit of the segment (in its own state basis).
    pub fit: SubspaceFit,
}

/// How the selected modes were brought into one state basis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BasisAlignment {
    /// Output coordinates: x = W^T (y - D u) with W the first n principal output directions
    /// (W = I when q = n).
    OutputCoordinates,
    /// Least squares on the states of two modes at their switches (state continuity).
    Switches,
    /// The mode kept its own basis: it is the reference, or no switch linked it to another.
    Own,
}

/// What [`identify_ss`] did, with diagnostics.
#[derive(Debug, Clone, Serialize)]
pub struct SsReport {
    /// Candidates identified (rows of the loss matrix).
    pub n_candidates: usize,
    /// Segments skipped because subspace identification failed on them.
    pub skipped_segments: usize,
    /// The first reason a segment was skipped, if any.
    pub first_skip_reason: Option<String>,
    /// Observations (columns of the loss matrix) as (trial, time).
    pub observations: Vec<(usize, usize)>,
    /// Output window w of the state estimate.
    pub window: usize,
    /// Per observation: the (raw) loss of its eq.-9 candidate (the outlier cost for outliers).
    pub assignment_loss: Vec<f64>,
    /// The bound c of the loss the selection minimized (`c L / (L + c)`; None: raw losses;
    /// see [`SsConfig::selection_loss_bound`]). The selection's objective and the outlier cost
    /// are in units of that bounded loss.
    pub selection_loss_bound: Option<f64>,
    /// The selection (selected candidate rows, assignment, certificate).
    pub selection: Selection,
    /// Segment (trial, start) of each selected candidate, in mode order.
    pub selected_segments: Vec<(usize, usize)>,
    /// Per mode: how its basis was aligned.
    pub alignment: Vec<BasisAlignment>,
    /// Per mode: whether it was refitted (false: too little assigned data, candidate kept).
    pub refitted: Vec<bool>,
    /// Per mode: eigenvalues (re, im) of the selected candidate's A, before the refit.
    pub candidate_eigenvalues: Vec<Vec<(f64, f64)>>,
    /// Per observation: the estimated state in the common basis (None for outliers), under the
    /// final models and the partition's label (the assigned mode if the partition did not
    /// learn from the observation).
    pub states: Vec<Option<Vec<f64>>>,
    /// Per observation: its mode after the refit (eq. 9 with the refitted modes when
    /// `reassign` is on, else the selection's assignment; None for outliers).
    pub labels: Vec<Option<usize>>,
    /// Per observation: kept by the refit's residual trim (false for outliers).
    pub kept: Vec<bool>,
    /// Per observation: the label the partition learned it with (None: not learned from).
    pub partition_labels: Vec<Option<usize>>,
    /// Per observation: the weight of its hinge loss in the partition's SVM.
    pub partition_weights: Vec<f64>,
    /// Alternations of the partition refinement that improved the model loss (0: none/off).
    pub refinement_iterations: usize,
    /// Share of assigned observations the partition puts in another region.
    pub partition_training_misclassification: f64,
    /// Share of observations whose assigned mode differs from the ground truth, under the
    /// best matching of mode labels (outliers count as wrong); None without ground truth.
    pub misclassification: Option<f64>,
    /// As `misclassification`, for the modes the learned partition gives.
    pub partition_misclassification: Option<f64>,
    /// Whether the selection ran matrix-free.
    pub matrix_free: bool,
    /// Wall-clock seconds: candidates, loss matrix, selection, basis + refit, partition.
    pub seconds: [f64; 5],
    /// Warnings about the result (see `docs/subspace.md`): modes with very few observations,
    /// a partition that disagrees with the assignment, inputs not exciting enough.
    pub warnings: Vec<String>,
}

/// The loss of state-space candidates over the observations of a dataset.
///
/// Implements [`LossOracle`] so that the selection can run matrix-free.
pub struct SsLoss<'a> {
    trials: Vec<(ArrayView2<'a, f64>, ArrayView2<'a, f64>)>,
    observations: Vec<(usize, usize)>,
    observers: Vec<WindowObserver>,
    /// `Some(c)`: rows are bounded, `c L / (L + c)` (see [`SsConfig::selection_loss_bound`]).
    bound: Option<f64>,
    /// Half-width of the moving average of rows (see [`SsConfig::loss_smoothing`]; 0: none).
    smoothing: usize,
}

/// The observer (window least-squares state estimate, pwa-core's) of a subspace fit.
pub(crate) fn observer(
    m: &SubspaceFit,
    weights: &[f64],
    window: usize,
) -> Result<WindowObserver, IdentError> {
    Ok(WindowObserver::from_parts(
        m.a.view(),
        m.b.view(),
        m.c.view(),
        m.d.view(),
        m.g.view(),
        m.h.view(),
        window,
        weights,
    )?)
}

impl<'a> SsLoss<'a> {
    /// The loss of `candidates` over all observations of `data` with window w; `weights` are
    /// per-output multipliers of the residual (1 / scale).
    pub fn new(
        data: &'a Dataset,
        candidates: &[SubspaceFit],
        window: usize,
        weights: &[f64],
    ) -> Result<Self, IdentError> {
        let trials: Vec<_> = data.trials().iter().map(|tr| (tr.u(), tr.y())).collect();
        let mut observations = Vec::new();
        for (k, tr) in data.trials().iter().enumerate() {
            for t in 0..tr.len().saturating_sub(window) {
                observations.push((k, t));
            }
        }
        let observers = candidates
            .iter()
            .map(|c| observer(c, weights, window))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            trials,
            observations,
            observers,
            bound: None,
            smoothing: 0,
        })
    }

    /// The same losses bounded by `c` (`c L / (L + c)`, see
    /// [`SsConfig::selection_loss_bound`]); `None`: raw.
    pub fn with_bound(mut self, c: Option<f64>) -> Self {
        self.bound = c;
        self
    }

    /// The noise level of [`SsConfig::selection_loss_bound`] computed row by row (for the
    /// matrix-free path; one pass over the raw losses), as [`noise_level`].
    pub fn noise_level(&self, modes: usize) -> f64 {
        let t = self.observations.len();
        let levels = (0..self.observers.len())
            .into_par_iter()
            .map_init(
                || vec![0.0; t],
                |row, k| {
                    self.fill_row_raw(k, row);
                    row_level(row, modes)
                },
            )
            .collect();
        low_quantile(levels)
    }

    /// Observations (trial, time), the columns of the loss matrix.
    pub fn observations(&self) -> &[(usize, usize)] {
        &self.observations
    }

    /// The same losses averaged along time with half-width `h` after the bound (see
    /// [`SsConfig::loss_smoothing`]; 0: none).
    pub fn with_smoothing(mut self, h: usize) -> Self {
        self.smoothing = h;
        self
    }

    /// Fills one row (candidate k) of the loss matrix (bounded if [`Self::with_bound`] set a
    /// bound, then smoothed if [`Self::with_smoothing`] set a half-width).
    pub fn fill_row(&self, k: usize, out: &mut [f64]) {
        self.fill_row_raw(k, out);
        if let Some(c) = self.bound {
            out.iter_mut().for_each(|v| *v = bounded(*v, c));
        }
        smooth_row(out, &self.observations, self.smoothing);
    }

    /// Fills one row (candidate k) of the raw (unbounded) loss matrix.
    pub fn fill_row_raw(&self, k: usize, out: &mut [f64]) {
        let ob = &self.observers[k];
        let mut scratch = vec![0.0; ob.scratch_len()];
        for (o, &(tr, t)) in out.iter_mut().zip(&self.observations) {
            let (u, y) = self.trials[tr];
            *o = ob.eval(u, y, t, true, &mut scratch);
        }
    }

    /// The dense N x T loss matrix, computed in parallel over candidates (deterministic:
    /// every entry is computed independently, in the same order of operations).
    pub fn matrix(&self) -> Array2<f64> {
        let t = self.observations.len();
        let mut m = Array2::<f64>::zeros((self.observers.len(), t));
        m.as_slice_mut()
            .expect("a new array is contiguous")
            .par_chunks_mut(t.max(1))
            .enumerate()
            .for_each(|(k, row)| self.fill_row(k, row));
        m
    }
}

impl LossOracle for SsLoss<'_> {
    fn n_candidates(&self) -> usize {
        self.observers.len()
    }
    fn n_observations(&self) -> usize {
        self.observations.len()
    }
    fn fill_rows(&self, candidates: std::ops::Range<usize>, out: &mut [f64]) {
        let t = self.observations.len();
        out.par_chunks_mut(t.max(1))
            .zip(candidates.into_par_iter())
            .for_each(|(row, k)| self.fill_row(k, row));
    }
}

/// Replaces `row[o]` by the mean of `row` over the observations `o - h ..= o + h` of the
/// same trial (`observations` in trial order, as [`SsLoss`] makes them; an observation near
/// a trial's end averages over fewer). A window sum updated as it slides: O(len) per row.
/// `h = 0` leaves the row as it is.
pub fn smooth_row(row: &mut [f64], observations: &[(usize, usize)], h: usize) {
    if h == 0 || row.is_empty() {
        return;
    }
    let mut prefix = Vec::new();
    let mut start = 0;
    while start < row.len() {
        let trial = observations[start].0;
        let end = start
            + observations[start..]
                .iter()
                .take_while(|o| o.0 == trial)
                .count();
        let len = end - start;
        // Prefix sums of the trial's run (taken before it is overwritten): the mean over
        // [lo, hi] is (P[hi + 1] - P[lo]) / n.
        prefix.clear();
        prefix.push(0.0);
        for v in &row[start..end] {
            prefix.push(prefix[prefix.len() - 1] + v);
        }
        for i in 0..len {
            let lo = i.saturating_sub(h);
            let hi = (i + h).min(len - 1);
            row[start + i] = (prefix[hi + 1] - prefix[lo]) / (hi + 1 - lo) as f64;
        }
        start = end;
    }
}

/// `c L / (L + c)`: increasing in L, about L for L << c, below c (NaN and infinity map to c).
/// The bounded loss of the selection ([`SsConfig::selection_loss_bound`]; `c` is
/// [`SsReport::selection_loss_bound`]).
pub fn bounded(l: f64, c: f64) -> f64 {
    if l.is_nan() || l == f64::INFINITY {
        c
    } else {
        c * l / (l + c)
    }
}

/// A candidate's typical loss on the observations it explains: its loss at the fraction
/// `1 / (2 s)` of the observations (a candidate that describes one of s modes explains about
/// `1 / s` of them at the noise level, and the better half of those lies below this).
/// Reorders `row`.
fn row_level(row: &mut [f64], modes: usize) -> f64 {
    if row.is_empty() {
        return f64::NAN;
    }
    let k = (row.len() / (2 * modes.max(1))).min(row.len() - 1);
    *row.select_nth_unstable_by(k, f64::total_cmp).1
}

/// The 1 % quantile of the finite values (0 when there are none): the level of the best
/// candidates, robust to a few that overfit.
fn low_quantile(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 100;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// The noise level of [`SsConfig::selection_loss_bound`] on a dense raw loss matrix (N
/// candidates x T observations) for s modes: the 1 % quantile over the candidates of each
/// candidate's loss at the fraction `1 / (2 s)` of the observations, i.e. the typical loss of
/// a well-fitting candidate on the observations it explains. (The smallest loss of any
/// candidate at each observation is no measure of it: among thousands of candidates one nearly
/// always matches the noise of that observation, 1000 times below the noise level on the
/// benchmark sets.)
pub fn noise_level(matrix: ArrayView2<'_, f64>, modes: usize) -> f64 {
    let levels = (0..matrix.nrows())
        .into_par_iter()
        .map(|k| row_level(&mut matrix.row(k).to_vec(), modes))
        .collect();
    low_quantile(levels)
}

/// Bounds a dense loss matrix in place as the selection sees it (see
/// [`SsConfig::selection_loss_bound`]); returns the bound c (None: left raw, or a noise level
/// of 0).
pub fn bound_losses(matrix: &mut Array2<f64>, bound: Option<f64>, modes: usize) -> Option<f64> {
    let c = scaled_bound(bound, || noise_level(matrix.view(), modes))?;
    matrix.mapv_inplace(|v| bounded(v, c));
    Some(c)
}

/// The bound c = `bound` x the noise level (computed only when `bound` is set) of both
/// selection paths; None when unset or degenerate (a noise level of 0 or not finite).
fn scaled_bound(bound: Option<f64>, level: impl FnOnce() -> f64) -> Option<f64> {
    let c = bound? * level();
    (c.is_finite() && c > 0.0).then_some(c)
}

/// Identifies candidates on all segments of length K (every `stride` samples) of all trials.
///
/// Returns the candidates (in trial, start order), the number of skipped segments and the
/// first reason. Errors on a trial shorter than K and on settings.
pub fn ss_candidates(
    data: &Dataset,
    config: &SsConfig,
) -> Result<(Vec<SsCandidate>, usize, Option<String>), IdentError> {
    config.check(data.n_inputs(), data.n_outputs())?;
    let k_len = config.segment;
    let mut jobs = Vec::new();
    for (k, tr) in data.trials().iter().enumerate() {
        if tr.len() < k_len {
            return Err(IdentError::TrialTooShort {
                trial: k,
                len: tr.len(),
                needed: k_len,
                setting: "segment",
            });
        }
        check_finite("trial inputs u", tr.u())?;
        check_finite("trial outputs y", tr.y())?;
        let mut start = 0;
        while start <= tr.len() - k_len {
            jobs.push((k, start));
            start = start.saturating_add(config.stride);
            if start == usize::MAX {
                break;
            }
        }
    }
    if config.modes > jobs.len() {
        return Err(IdentError::InvalidSetting {
            name: "modes",
            reason: format!(
                "s = {} is larger than the number of candidates N = {} (segments of K = {k_len} \
                 samples, stride {})",
                config.modes,
                jobs.len(),
                config.stride
            ),
        });
    }
    let results: Vec<Result<SubspaceFit, IdentError>> = jobs
        .par_iter()
        .map(|&(k, start)| {
            let tr = &data.trials()[k];
            let seg = Slice::from(start..start + k_len);
            identify_segment(
                tr.u().slice_axis(Axis(0), seg),
                tr.y().slice_axis(Axis(0), seg),
                config.order,
                &config.subspace,
            )
        })
        .collect();
    let mut cands = Vec::with_capacity(jobs.len());
    let mut skipped = 0;
    let mut first = None;
    for (&(trial, start), r) in jobs.iter().zip(results) {
        match r {
            Ok(fit) => cands.push(SsCandidate { trial, start, fit }),
            Err(e @ (IdentError::NotExcited { .. } | IdentError::Unidentifiable { .. })) => {
                skipped += 1;
                first.get_or_insert_with(|| format!("trial {trial}, segment at {start}: {e}"));
            }
            Err(e) => return Err(e),
        }
    }
    Ok((cands, skipped, first))
}

/// A change of state coordinates x' = T x + o, applied to a submodel.
fn transform(
    m: &SubspaceFit,
    tm: &Array2<f64>,
    off: &Array1<f64>,
) -> Result<SubspaceFit, IdentError> {
    let tinv = invert(tm)?;
    let a = tm.dot(&m.a).dot(&tinv);
    let c = m.c.dot(&tinv);
    let n = a.nrows();
    let g = tm.dot(&m.g) + (Array2::<f64>::eye(n) - &a).dot(off);
    let h = &m.h - &c.dot(off);
    Ok(SubspaceFit {
        a,
        b: tm.dot(&m.b),
        c,
        d: m.d.clone(),
        g,
        h,
        ..m.clone()
    })
}

fn invert(m: &Array2<f64>) -> Result<Array2<f64>, IdentError> {
    let n = m.nrows();
    let f = to_faer(m.view());
    let eye = faer::Mat::<f64>::identity(n, n);
    let (x, rank) = lstsq(f.as_ref(), eye.as_ref(), 1e-10)?;
    if rank < n {
        return Err(IdentError::Unidentifiable {
            reason: "a change of state basis is singular".into(),
        });
    }
    Ok(to_ndarray(x.as_ref()))
}

/// Least squares of the rows of `target` on `[features, 1]`: returns (M, o), target ~ M f + o.
pub(crate) fn affine_lstsq(
    features: &Array2<f64>,
    target: &Array2<f64>,
) -> Result<(Array2<f64>, Array1<f64>, usize), IdentError> {
    let (rows, d) = features.dim();
    let mut phi = Array2::<f64>::ones((rows, d + 1));
    phi.slice_axis_mut(Axis(1), Slice::from(..d))
        .assign(features);
    let (x, rank) = lstsq(
        to_faer(phi.view()).as_ref(),
        to_faer(target.view()).as_ref(),
        1e-10,
    )?;
    let x = to_ndarray(x.as_ref());
    Ok((
        x.slice_axis(Axis(0), Slice::from(..d)).t().to_owned(),
        x.row(d).to_owned(),
        rank,
    ))
}

pub use crate::score::misclassification;

/// State-space PWA identification of `data` (see the module documentation).
///
/// Returns the model, with its submodels in a common state basis and its partition over
/// `[x; u]` or `x` (`config.partition_domain`), and a report.
///
/// Errors: invalid settings (checked first), a trial shorter than K, non-finite data, no
/// segment identifiable, and failures of the selection or partition.
pub fn identify_ss(
    data: &Dataset,
    config: &SsConfig,
) -> Result<(PwaStateSpaceModel, SsReport), IdentError> {
    let ck = config.check(data.n_inputs(), data.n_outputs())?;
    let (n, p, q, window) = (ck.n, ck.p, ck.q, ck.window);
    let clock = Instant::now();
    let mut seconds = [0.0; 5];

    // 1. Candidates.
    let (cands, skipped, first_skip) = ss_candidates(data, config)?;
    if cands.is_empty() {
        return Err(IdentError::Unidentifiable {
            reason: format!(
                "no segment could be identified ({skipped} skipped); first: {}",
                first_skip.unwrap_or_default()
            ),
        });
    }
    if config.modes > cands.len() {
        return Err(IdentError::InvalidSetting {
            name: "modes",
            reason: format!(
                "s = {} is larger than the number of candidates N = {} ({skipped} segments could \
                 not be identified; first: {})",
                config.modes,
                cands.len(),
                first_skip.unwrap_or_default()
            ),
        });
    }
    seconds[0] = clock.elapsed().as_secs_f64();

    // 2. Losses.
    let t0 = Instant::now();
    let weights = if config.normalize_outputs {
        pwa_core::estimate::output_weights(data)
    } else {
        vec![1.0; q]
    };
    let fits: Vec<SubspaceFit> = cands.iter().map(|c| c.fit.clone()).collect();
    let mut loss = SsLoss::new(data, &fits, window, &weights)?;
    let n_obs = loss.observations().len();
    if n_obs == 0 {
        return Err(IdentError::InvalidSetting {
            name: "window",
            reason: format!("no observation: every trial is at most w = {window} samples long"),
        });
    }
    let sel_cfg = config.select_config();
    let matrix_free = cands.len().saturating_mul(n_obs) > config.dense_loss_limit;
    let (selection, loss_bound) = if matrix_free {
        let c = scaled_bound(config.selection_loss_bound, || {
            loss.noise_level(config.modes)
        });
        loss = loss.with_bound(c).with_smoothing(config.loss_smoothing);
        seconds[1] = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let sel = pwa_select::select_matrix_free(&loss, &sel_cfg)?;
        seconds[2] = t1.elapsed().as_secs_f64();
        (sel, c)
    } else {
        let mut lm = loss.matrix();
        let c = bound_losses(&mut lm, config.selection_loss_bound, config.modes);
        if config.loss_smoothing > 0 {
            let obs = loss.observations();
            lm.rows_mut().into_iter().for_each(|mut r| {
                let row = r.as_slice_mut().expect("rows of a standard-layout matrix");
                smooth_row(row, obs, config.loss_smoothing);
            });
        }
        seconds[1] = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let sel = pwa_select::select(lm.view(), &sel_cfg)?;
        seconds[2] = t1.elapsed().as_secs_f64();
        (sel, c)
    };

    // 3. Common basis.
    let t2 = Instant::now();
    let s_modes = selection.selected.len();
    let assign = &selection.assignment;
    let mut counts = vec![0usize; s_modes];
    for a in assign.iter().flatten() {
        counts[*a] += 1;
    }
    let mut modes: Vec<SubspaceFit> = selection
        .selected
        .iter()
        .map(|&k| fits[k].clone())
        .collect();
    let candidate_eigenvalues = modes
        .iter()
        .map(|m| crate::subspace::eigenvalues(m.a.view()))
        .collect::<Result<Vec<_>, _>>()?;
    // Raw states of each mode where it is assigned.
    let mut alignment = vec![BasisAlignment::Own; s_modes];
    let mut aligned = vec![false; s_modes];
    if q >= n {
        let wmat = output_basis(data, n, q)?;
        for (i, m) in modes.iter_mut().enumerate() {
            let tm = wmat.t().dot(&m.c);
            let off = wmat.t().dot(&m.h);
            if let Ok(new) = transform(m, &tm, &off)
                && condition(&tm)? < 1e8
            {
                *m = new;
                alignment[i] = BasisAlignment::OutputCoordinates;
                aligned[i] = true;
            }
        }
    }
    if aligned.iter().any(|a| !a) {
        align_by_switches(
            &loss.trials,
            &loss.observations,
            &selection.assignment,
            &mut modes,
            &mut aligned,
            &mut alignment,
            &counts,
            window,
            config.realign,
        )?;
    }
    let output_coordinates: Vec<bool> = alignment
        .iter()
        .map(|a| *a == BasisAlignment::OutputCoordinates)
        .collect();
    let obs = loss.observations();
    let refit = crate::ss_refit::refit_and_label(
        &crate::ss_refit::RefitData {
            trials: &loss.trials,
            observations: obs,
            weights: &weights,
            window,
        },
        modes,
        assign,
        &output_coordinates,
        config,
    )?;
    if let Some(a) = &refit.realigned {
        alignment = a.clone();
    }
    let modes = refit.modes;
    let refitted = refit.refitted;
    let states = refit.states;
    seconds[3] = t2.elapsed().as_secs_f64();

    // 5. Partition, on the observations and labels the refit picked.
    let t3 = Instant::now();
    let dim = match config.partition_domain {
        PartitionDomain::StateInput => n + p,
        PartitionDomain::StateOnly => n,
    };
    let mut feats = Vec::new();
    let mut labels = Vec::new();
    let mut svm_weights = Vec::new();
    let mut rows = Vec::new();
    for o in 0..n_obs {
        if let (Some(i), Some(x)) = (refit.partition_labels[o], &states[o]) {
            rows.push(o);
            let (tr, t) = obs[o];
            feats.extend_from_slice(x);
            if dim > n {
                feats.extend(data.trials()[tr].u().row(t).iter().copied());
            }
            labels.push(i);
            svm_weights.push(refit.partition_weights[o]);
        }
    }
    // Crossing points of the label switches (q = n), see `crate::crossing`.
    let crossings = if config.crossing != CrossingPartition::Off && q == n && s_modes >= 2 {
        crate::crossing::crossing_points(&crate::crossing::CrossingData {
            trials: &loss.trials,
            observations: obs,
            labels: &refit.labels,
            modes: &modes,
            misfit_factor: config.trim_factor,
            window: config.crossing_window,
        })
    } else {
        Vec::new()
    };
    let n_learned = labels.len();
    let pairs = config.crossing == CrossingPartition::Pairs && !crossings.is_empty();
    if pairs {
        let (f, l, w) = crate::crossing::pair_samples(
            &crossings,
            dim > n,
            config.crossing_offset,
            config.crossing_weight,
        );
        feats.extend(f);
        labels.extend(l);
        svm_weights.extend(w);
    }
    let fx = Array2::from_shape_vec((labels.len(), dim), feats).expect("rows of equal length");
    let mut refinement_iterations = 0;
    let (partition, train_mis) = if s_modes <= 1 || svm_weights.iter().all(|w| *w <= 0.0) {
        (Partition::single(dim), 0.0)
    } else {
        let fit = pwa_partition::fit_partition_weighted(
            fx.view(),
            &labels,
            &svm_weights,
            s_modes,
            &config.svm,
        )?;
        let mut part = (fit.partition, fit.training_misclassification);
        if config.partition_refinement && window / 2 == 0 && !pairs {
            // The PARC-style alternation (shared with the input/output form), with the modes
            // fixed: the losses are the refit's.
            let losses: Vec<Vec<f64>> = refit
                .mode_losses
                .iter()
                .map(|v| rows.iter().map(|&o| v[o]).collect())
                .collect();
            let settings = crate::alternate::AlternateSettings {
                gamma: config.refinement_gamma,
                iterations: config.refinement_iterations,
                patience: config.refinement_patience,
                svm: &config.svm,
            };
            if let Some(b) = crate::alternate::alternate(
                fx.view(),
                losses,
                &vec![1.0; rows.len()],
                part.0.clone(),
                &settings,
                &mut |_| Ok(None),
            )? {
                part = (b.partition, b.training_misclassification);
                refinement_iterations = b.iterations;
            }
        }
        if config.crossing == CrossingPartition::Hyperplane && s_modes == 2 {
            let scale: Vec<f64> = (0..dim)
                .map(|k| {
                    let c = fx.column(k);
                    let sd = c.std(0.0);
                    if sd > 0.0 { 1.0 / sd } else { 1.0 }
                })
                .collect();
            if let Some(p) = crate::crossing::hyperplane_partition(&crossings, dim > n, &scale) {
                let wrong = (0..n_learned)
                    .filter(|&r| p.region(fx.row(r)) != labels[r])
                    .count();
                part = (p, wrong as f64 / n_learned.max(1) as f64);
            }
        }
        part
    };
    seconds[4] = t3.elapsed().as_secs_f64();

    let submodels = modes
        .iter()
        .map(|m| {
            StateSpaceSubmodel::new(
                m.a.clone(),
                m.b.clone(),
                m.c.clone(),
                m.d.clone(),
                m.g.clone(),
                m.h.clone(),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let model = PwaStateSpaceModel::new(submodels, partition, config.partition_domain)?
        .with_estimate_window(window)?;

    // Ground truth, when every trial has it.
    let (mis, pmis) = if data.trials().iter().all(|t| t.modes().is_some()) {
        let truth: Vec<usize> = obs
            .iter()
            .map(|&(tr, t)| data.trials()[tr].modes().expect("checked")[t])
            .collect();
        let by_part: Vec<Option<usize>> = (0..n_obs)
            .map(|o| {
                states[o].as_ref().map(|x| {
                    let (tr, t) = obs[o];
                    model.mode(ArrayView1::from(x.as_slice()), data.trials()[tr].u().row(t))
                })
            })
            .collect();
        (
            Some(misclassification(assign, &truth)),
            Some(misclassification(&by_part, &truth)),
        )
    } else {
        (None, None)
    };

    let warnings = {
        let mut w = Vec::new();
        let mut counts = vec![0usize; s_modes];
        for l in refit.labels.iter().flatten() {
            counts[*l] += 1;
        }
        few_observations(&mut w, &counts, (2 * (n + p + 1)).max(n_obs / 100));
        let (mut agree, mut total) = (0usize, 0usize);
        for o in 0..n_obs {
            if let (Some(l), Some(x), true) = (refit.labels[o], &states[o], refit.kept[o]) {
                let (tr, t) = obs[o];
                total += 1;
                agree += usize::from(
                    model.mode(ArrayView1::from(x.as_slice()), data.trials()[tr].u().row(t)) == l,
                );
            }
        }
        disagreement(&mut w, agree, total);
        let segments = cands.len() + skipped;
        if skipped * 10 > segments {
            w.push(format!(
                "{skipped} of {segments} segments could not be identified at order {n} (the input \
                is not exciting enough for this order on segments of {} samples, or the order is \
                too high); first: {}",
                config.segment,
                first_skip.clone().unwrap_or_default()
            ));
        }
        w
    };
    let mut assignment_loss = vec![config.outlier_cost.unwrap_or(f64::NAN); n_obs];
    {
        let mut row = vec![0.0; n_obs];
        for (i, &k) in selection.selected.iter().enumerate() {
            loss.fill_row_raw(k, &mut row);
            for o in 0..n_obs {
                if selection.assignment[o] == Some(i) {
                    assignment_loss[o] = row[o];
                }
            }
        }
    }
    let report = SsReport {
        assignment_loss,
        selection_loss_bound: loss_bound,
        n_candidates: cands.len(),
        skipped_segments: skipped,
        first_skip_reason: first_skip,
        observations: obs.to_vec(),
        window,
        selected_segments: selection
            .selected
            .iter()
            .map(|&k| (cands[k].trial, cands[k].start))
            .collect(),
        selection,
        alignment,
        refitted,
        candidate_eigenvalues,
        states,
        labels: refit.labels,
        kept: refit.kept,
        partition_labels: refit.partition_labels,
        partition_weights: refit.partition_weights,
        refinement_iterations,
        partition_training_misclassification: train_mis,
        misclassification: mis,
        partition_misclassification: pmis,
        matrix_free,
        seconds,
        warnings,
    };
    Ok((model, report))
}

/// Warns about modes that end with fewer than `min` observations.
pub(crate) fn few_observations(w: &mut Vec<String>, counts: &[usize], min: usize) {
    for (i, &c) in counts.iter().enumerate() {
        if c == 0 {
            w.push(format!(
                "mode {i} ends with no observation: its submodel is the selected candidate, not \
                fitted to data; fewer modes may describe the data"
            ));
        } else if c < min {
            w.push(format!(
                "mode {i} ends with only {c} observations (fewer than {min}): its submodel and its \
                region are poorly determined"
            ));
        }
    }
}

/// Warns when the partition puts more than 5 % of the labelled observations in another mode.
pub(crate) fn disagreement(w: &mut Vec<String>, agree: usize, total: usize) {
    if total > 0 && (total - agree) * 20 > total {
        w.push(format!(
            "the partition disagrees with the assignment on {:.1} % of the observations: the \
            modes may not be separable by hyperplanes of this domain (try another partition \
            domain or number of modes)",
            100.0 * (total - agree) as f64 / total as f64
        ));
    }
}

/// W (q x n, orthonormal columns): I when q = n, else the n principal directions of the
/// centered outputs.
fn output_basis(data: &Dataset, n: usize, q: usize) -> Result<Array2<f64>, IdentError> {
    if q == n {
        return Ok(Array2::eye(n));
    }
    let mut mean = Array1::<f64>::zeros(q);
    let mut cnt = 0.0;
    for tr in data.trials() {
        mean += &tr.y().sum_axis(Axis(0));
        cnt += tr.len() as f64;
    }
    mean /= cnt;
    let mut cov = Array2::<f64>::zeros((q, q));
    for tr in data.trials() {
        let yc = &tr.y() - &mean;
        cov += &yc.t().dot(&yc);
    }
    let svd = to_faer(cov.view())
        .thin_svd()
        .map_err(|e| IdentError::Unidentifiable {
            reason: format!("SVD of the output covariance did not converge: {e:?}"),
        })?;
    Ok(to_ndarray(svd.U())
        .slice_axis(Axis(1), Slice::from(..n))
        .to_owned())
}

/// 2-norm condition number of a square matrix.
fn condition(m: &Array2<f64>) -> Result<f64, IdentError> {
    let sv = to_faer(m.view())
        .singular_values()
        .map_err(|e| IdentError::Unidentifiable {
            reason: format!("SVD did not converge: {e:?}"),
        })?;
    let max = sv.iter().copied().fold(0.0, f64::max);
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    Ok(if min > 0.0 { max / min } else { f64::INFINITY })
}

/// Aligns the modes not yet aligned to aligned ones (or to the most used mode) by least
/// squares on their states at switches: at a change of label from mode i (on [tau - w,
/// tau - 1]) to mode j (on [tau, tau + w]), mode i's state at s - w propagated w steps and
/// mode j's state at s estimate the same physical state (no reset). With `refine`
/// (`SsConfig::realign`), s = tau + floor(w / 2), where the mode changes (a label describes
/// its window), and the least-squares map is refined by the outputs around the switches
/// ([`refine_alignment`]); without, s = tau (the version before).
pub(crate) fn align_by_switches(
    trials: &[(ArrayView2<'_, f64>, ArrayView2<'_, f64>)],
    obs: &[(usize, usize)],
    assign: &[Option<usize>],
    modes: &mut [SubspaceFit],
    aligned: &mut [bool],
    alignment: &mut [BasisAlignment],
    counts: &[usize],
    window: usize,
    refine: bool,
) -> Result<(), IdentError> {
    let s_modes = modes.len();
    if !aligned.iter().any(|&a| a) {
        let r = (0..s_modes)
            .max_by_key(|&i| (counts[i], usize::MAX - i))
            .unwrap_or(0);
        aligned[r] = true;
    }
    let n = modes[0].a.nrows();
    // Repeat until no further mode can be linked.
    loop {
        let mut progress = false;
        for j in 0..s_modes {
            if aligned[j] {
                continue;
            }
            // Pairs (x_ref(tau) from an aligned mode i, x_j(tau)).
            let mut xs_ref = Vec::new();
            let mut xs_j = Vec::new();
            // (trial, first sample after the switch, mode before, mode after).
            let mut switches = Vec::new();
            for o in window..obs.len() {
                let (tr, tau) = obs[o];
                if tau < window || o < window || obs[o - window] != (tr, tau - window) {
                    continue;
                }
                let Some(cur) = assign[o] else { continue };
                let Some(prev) = assign[o - 1] else { continue };
                if cur == prev {
                    continue;
                }
                let (i_mode, j_mode, before_is_j) = if cur == j && aligned[prev] {
                    (prev, j, false)
                } else if prev == j && aligned[cur] {
                    (cur, j, true)
                } else {
                    continue;
                };
                let before = if before_is_j { j_mode } else { i_mode };
                let after = if before_is_j { i_mode } else { j_mode };
                let ok_before = (o - window..o).all(|k| assign[k] == Some(before));
                let ok_after = (o..(o + window + 1).min(obs.len()))
                    .all(|k| assign[k] == Some(after) && obs[k].0 == tr);
                if !ok_before || !ok_after {
                    continue;
                }
                // The label of observation o describes its window tau ..= tau + w, so a
                // change of label lies about w / 2 samples before the change of mode: the
                // states are compared there (`shift`; 0 for w = 1).
                let shift = if refine { window / 2 } else { 0 };
                let os = o + shift;
                if os >= obs.len() || obs[os] != (tr, tau + shift) || obs[os - window].0 != tr {
                    continue;
                }
                let xb = propagate(&modes[before], trials, obs, os - window, window)?;
                let xa = state_of(&modes[after], trials, obs, os, window)?;
                let (xr, xj) = if before_is_j { (xa, xb) } else { (xb, xa) };
                xs_ref.push(xr);
                xs_j.push(xj);
                switches.push((tr, tau + shift, before, after));
            }
            if xs_j.len() >= 2 * (n + 1) {
                let to2 = |v: &Vec<Vec<f64>>| Array2::from_shape_fn((v.len(), n), |(r, k)| v[r][k]);
                let (tm, off, rank) = affine_lstsq(&to2(&xs_j), &to2(&xs_ref))?;
                if rank == n + 1
                    && let Ok(mut new) = transform(&modes[j], &tm, &off)
                {
                    if refine {
                        new = refine_alignment(trials, &switches, modes, j, new, window)?;
                    }
                    modes[j] = new;
                    aligned[j] = true;
                    alignment[j] = BasisAlignment::Switches;
                    progress = true;
                }
            }
        }
        if !progress {
            break;
        }
    }
    Ok(())
}

/// Refines the alignment `x_ref = M x_j + o` of mode j (`aligned_j`: already mapped by the
/// least-squares alignment, so the refinement starts at M = I, o = 0) by minimizing, over the
/// switches, the misfit of the 2 w outputs around each switch (w before it from the mode
/// before, w from the switch on from the mode after, one state shared through the switch and
/// fitted per switch; Levenberg-Marquardt). The least-squares alignment regresses one window
/// estimate on another, both noisy, which shrinks M (errors in variables); this criterion
/// uses the outputs directly. Switches whose misfit at the start exceeds 10 times the median
/// are left out (a switch misplaced by the labels). Returns `aligned_j` unchanged when the
/// misfit does not fall.
fn refine_alignment(
    trials: &[(ArrayView2<'_, f64>, ArrayView2<'_, f64>)],
    switches: &[(usize, usize, usize, usize)],
    modes: &[SubspaceFit],
    j: usize,
    aligned_j: SubspaceFit,
    window: usize,
) -> Result<SubspaceFit, IdentError> {
    let n = aligned_j.a.nrows();
    let q = aligned_j.c.nrows();
    let rows = 2 * window * q;
    let get = |i: usize| if i == j { &aligned_j } else { &modes[i] };
    // Residual of one switch under the map theta = [M row-major; o].
    let resid = |theta: &[f64], k: usize, out: &mut [f64]| -> bool {
        let (tr, s, before, after) = switches[k];
        let (u, y) = trials[tr];
        if s < window || s + window > y.nrows() {
            return false;
        }
        let (mb, ma) = (get(before), get(after));
        let mmat = Array2::from_shape_fn((n, n), |(r, c)| theta[r * n + c]);
        let off = Array1::from_shape_fn(n, |r| theta[n * n + r]);
        // The outputs of `window` steps of mode m from state x at sample t0 into `out` (q per
        // step); returns the state after them.
        let steps =
            |m: &SubspaceFit, mut x: Array1<f64>, t0: usize, affine: bool, out: &mut [f64]| {
                for k in 0..window {
                    let t = t0 + k;
                    let mut yh = m.c.dot(&x);
                    let mut xn = m.a.dot(&x);
                    if affine {
                        yh = yh + m.d.dot(&u.row(t)) + &m.h;
                        xn = xn + m.b.dot(&u.row(t)) + &m.g;
                    }
                    for (o, v) in out[k * q..(k + 1) * q].iter_mut().zip(&yh) {
                        *o = *v;
                    }
                    x = xn;
                }
                x
            };
        // Outputs of the window from initial state z (at s - w, the before mode's basis).
        let run = |z: &Array1<f64>, affine: bool, out: &mut [f64]| -> bool {
            let (first, second) = out.split_at_mut(window * q);
            let mut x = steps(mb, z.clone(), s - window, affine, first);
            // To the after mode's basis: j -> ref is M x + o, ref -> j is M^-1 (x - o).
            x = if before == j {
                let mut v = mmat.dot(&x);
                if affine {
                    v += &off;
                }
                v
            } else {
                let mut rhs: Vec<f64> = if affine {
                    (&x - &off).to_vec()
                } else {
                    x.to_vec()
                };
                let a: Vec<f64> = mmat.iter().copied().collect();
                if pwa_core::dense::solve(n, 1, &a, &mut rhs).is_err() {
                    return false;
                }
                Array1::from(rhs)
            };
            steps(ma, x, s, affine, second);
            true
        };
        // r0 = y - response from z = 0; G = responses to unit z (linear part).
        let mut base = vec![0.0; rows];
        if !run(&Array1::zeros(n), true, &mut base) {
            return false;
        }
        let mut g = vec![0.0; rows * n];
        let mut col = vec![0.0; rows];
        for c in 0..n {
            let mut e = Array1::zeros(n);
            e[c] = 1.0;
            if !run(&e, false, &mut col) {
                return false;
            }
            for r in 0..rows {
                g[r * n + c] = col[r];
            }
        }
        for k in 0..2 * window {
            let t = s - window + k;
            for r in 0..q {
                out[k * q + r] = y[(t, r)] - base[k * q + r];
            }
        }
        crate::ss_refit::project_out(&g, n, &mut out[..rows])
    };
    let mut theta0 = vec![0.0; n * n + n];
    for r in 0..n {
        theta0[r * n + r] = 1.0;
    }
    // Leave out switches far above the median misfit.
    let costs: Vec<f64> = (0..switches.len())
        .map(|k| {
            let mut r = vec![0.0; rows];
            if resid(&theta0, k, &mut r) {
                r.iter().map(|v| v * v).sum()
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let mut finite: Vec<f64> = costs.iter().copied().filter(|c| c.is_finite()).collect();
    if finite.len() < 2 * (n + 1) {
        return Ok(aligned_j);
    }
    let limit = 10.0 * crate::ss_refit::upper_median(&mut finite).unwrap_or(f64::INFINITY);
    let keep: Vec<usize> = (0..switches.len()).filter(|&k| costs[k] <= limit).collect();
    let (theta, start, end) =
        crate::ss_refit::levenberg_marquardt(theta0, keep.len(), rows, |th, k, out| {
            resid(th, keep[k], out)
        });
    if end.is_nan() || end >= start {
        return Ok(aligned_j);
    }
    let mmat = Array2::from_shape_fn((n, n), |(r, c)| theta[r * n + c]);
    let off = Array1::from_shape_fn(n, |r| theta[n * n + r]);
    match transform(&aligned_j, &mmat, &off) {
        Ok(m) => Ok(m),
        Err(_) => Ok(aligned_j),
    }
}

/// State of model m at observation o (window estimate).
fn state_of(
    m: &SubspaceFit,
    trials: &[(ArrayView2<'_, f64>, ArrayView2<'_, f64>)],
    obs: &[(usize, usize)],
    o: usize,
    window: usize,
) -> Result<Vec<f64>, IdentError> {
    let q = m.c.nrows();
    let ob = observer(m, &vec![1.0; q], window)?;
    let mut scratch = vec![0.0; ob.scratch_len()];
    let (tr, t) = obs[o];
    let (u, y) = trials[tr];
    ob.eval(u, y, t, true, &mut scratch);
    Ok(ob.state_in(&scratch).to_vec())
}

/// State of model m at observation o estimated there and propagated `steps` samples.
fn propagate(
    m: &SubspaceFit,
    trials: &[(ArrayView2<'_, f64>, ArrayView2<'_, f64>)],
    obs: &[(usize, usize)],
    o: usize,
    steps: usize,
) -> Result<Vec<f64>, IdentError> {
    let mut x = Array1::from(state_of(m, trials, obs, o, steps)?);
    let (tr, t) = obs[o];
    let u = trials[tr].0;
    for k in 0..steps {
        x = m.a.dot(&x) + m.b.dot(&u.row(t + k)) + &m.g;
    }
    Ok(x.to_vec())
}
