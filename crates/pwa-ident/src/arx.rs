//! The PWARX identification pipeline (paper Section 2.2-2.3, input/output form).
//!
//! [`identify`] runs, on the regressors `r(t)` of a [`Dataset`]:
//!
//! 1. candidates: local least squares around regressors ([`crate::candidates`]);
//! 2. losses: the `N x T` matrix `L[k, t]` ([`crate::loss`]);
//! 3. selection: the convex program (eq. 8) through [`pwa_select::select`], with the optional
//!    outlier cost `rho` (observations it takes are outliers);
//! 4. assignment: `sigma_t` = the selected candidate explaining `t` best (eq. 9);
//! 5. partition: multi-category linear SVM on `(r(t), sigma_t)` ([`pwa_partition`]), outliers
//!    excluded;
//! 6. refit: least squares of each mode on its assigned observations, outliers excluded; with a
//!    robust loss (absolute or Huber) the refit is iteratively reweighted least squares of that
//!    same loss, so observations the loss down-weights stay down-weighted and outliers never
//!    re-enter.
//!
//! Settings are validated before any work; the report carries the selection certificate, the
//! counts per mode, the outliers and the time of each stage.

use std::time::Instant;

use faer::Mat;
use ndarray::{Array2, ArrayView2};
use pwa_core::{ArxSubmodel, Dataset, Partition, PwaModel, PwarxModel, RegressorSpec, Regressors};
use pwa_partition::{SvmConfig, fit_partition, fit_partition_warm};
use pwa_select::{SelectConfig, Selection, select, select_matrix_free};
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::candidates::{
    CandidateConfig, Candidates, Sampling, WorstServed, WorstServedConfig, fit_candidates,
    truncated_lstsq,
};
use crate::loss::{CandidateLosses, LossKind, loss_matrix, observation_loss};

/// Settings of [`identify`]; validated once before any work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArxConfig {
    /// Regressor orders (default `na = 1, nb = 0, nk = 0`: `r(t) = [y(t-1); u(t)]`, eq. 4).
    pub regressor: RegressorSpec,
    /// Candidate generation (default: every regressor a centre, `c = 2 (m + 1)` neighbours,
    /// most loss rows left out and priced: [`Sampling::Priced`]).
    pub candidates: CandidateConfig,
    /// Loss of the selection and of the refit (default [`LossKind::Squared`], the paper's).
    pub loss: LossKind,
    /// Selection: `select.modes` is the number of submodels `s` (default 2 here), and
    /// `select.outlier_cost` the outlier cost `rho` (default none), in units of the loss.
    pub select: SelectConfig,
    /// The SVM of the partition (pwa-partition's defaults).
    pub svm: SvmConfig,
    /// Maximum IRLS iterations of the robust refit (absolute or Huber loss; default 50, >= 1).
    pub irls_iterations: usize,
    /// Label the (non-outlier) observations by the region of the fitted partition before the
    /// refit, instead of by the selection's assignment (default `true`). In a PWARX model the
    /// mode is a function of the regressor (eq. 5); near region boundaries, and where two
    /// submodels happen to fit equally well, eq. 9 assigns by a small loss difference and the
    /// partition's geometry is the better label.
    pub relabel_by_partition: bool,
    /// Refinement passes after the first refit (default 1): reassign the inliers by the refit
    /// submodels (eq. 9 with the refit thetas), fit the partition again and refit. Outliers stay
    /// outliers. 0 gives the plain pipeline.
    pub refine_passes: usize,
    /// After the refinement passes, alternate (PARC-style, started from the certified
    /// selection) relabelling the observations by `loss / sigma^2 + gamma * penalty` (the
    /// penalty is how far the partition puts the observation outside the label's region, in
    /// SVM margins), refitting the submodels on their labels and re-learning the partition,
    /// while the model's one-step error on the training data falls (default `true`; see
    /// `docs/pwarx.md`).
    pub partition_refinement: bool,
    /// The SVM's soft-margin penalty C within the refinement (default 1000; > 0): its labels are
    /// consistent with a partition up to the boundary noise, so the hinge losses should
    /// dominate the margin term.
    pub refinement_svm_c: f64,
    /// The refinement stops after this many alternations without a lower one-step loss
    /// (default 3; >= 1).
    pub refinement_patience: usize,
    /// Maximum alternations of the partition refinement (default 30; >= 1).
    pub refinement_iterations: usize,
    /// The weight gamma of the partition penalty in the refinement's relabelling (default 10;
    /// > 0).
    pub refinement_gamma: f64,
    /// Regions that share a submodel (default 0 = off; 2 is a good value when one submodel may
    /// hold regions on both sides of another): before the partition, up to this many times,
    /// while the fitted partition misclassifies more than 5 % of the labels, a mode is split
    /// into two convex pieces (2-means of its regressors), each with its own region and a copy
    /// of the submodel refitted on it, when another mode lies between the pieces, the submodel
    /// explains both alike, and the split at least halves the partition's training
    /// misclassification. The model then has more regions (and submodels) than the `s` selected;
    /// [`ArxReport::region_parent`] says which selected submodel each came from. Off by default:
    /// on data with gross outliers and no outlier cost the mislabelled rows can pass these tests
    /// (measured on `fixtures/pwarx/pwarx_1d_outliers`). See `docs/pwarx.md`.
    pub max_region_splits: usize,
    /// Largest `N * T` for which the loss matrix is stored densely (default 25 000 000, i.e.
    /// 200 MB); above it the selection runs matrix-free through
    /// [`crate::loss::CandidateLosses`] (rows recomputed on demand, same values).
    pub dense_loss_limit: usize,
    /// Candidates fitted on the observations the selection serves worst, added by column
    /// generation ([`crate::candidates::WorstServed`] through
    /// [`pwa_select::select_with_generator`]) when the loss matrix is dense and every loss row
    /// is computed (not with [`Sampling::Priced`] above its threshold, nor matrix-free).
    /// With it (e.g. 5 rounds) a region too thin for any neighbourhood of [`CandidateConfig`]
    /// to lie inside it gets candidates from its own observations. Default off
    /// ([`WorstServedConfig::rounds`] = 0; measured in `docs/pwarx.md` and
    /// `docs/structure.md`).
    pub worst_served: WorstServedConfig,
}

impl Default for ArxConfig {
    fn default() -> Self {
        Self {
            regressor: RegressorSpec::default(),
            candidates: CandidateConfig::default(),
            loss: LossKind::Squared,
            select: SelectConfig::new(2),
            svm: SvmConfig::default(),
            irls_iterations: 50,
            relabel_by_partition: true,
            refine_passes: 1,
            partition_refinement: true,
            refinement_svm_c: 1000.0,
            refinement_patience: 3,
            refinement_iterations: 30,
            refinement_gamma: 10.0,
            max_region_splits: 0,
            dense_loss_limit: 25_000_000,
            worst_served: WorstServedConfig::default(),
        }
    }
}

impl ArxConfig {
    /// Default settings with the given regressor orders and number of modes `s`.
    pub fn new(regressor: RegressorSpec, modes: usize) -> Self {
        Self {
            regressor,
            select: SelectConfig::new(modes),
            ..Self::default()
        }
    }

    /// Checks the settings that do not depend on the data.
    pub fn validate(&self) -> Result<(), IdentError> {
        self.select.validate()?;
        self.loss.validate()?;
        self.svm.validate()?;
        self.worst_served.validate()?;
        if self.refinement_iterations == 0 {
            return Err(IdentError::InvalidSetting {
                name: "refinement_iterations",
                reason: "must be at least 1, got 0".into(),
            });
        }
        if !(self.refinement_gamma.is_finite() && self.refinement_gamma > 0.0) {
            return Err(IdentError::InvalidSetting {
                name: "refinement_gamma",
                reason: format!("must be finite and > 0, got {}", self.refinement_gamma),
            });
        }
        if self.irls_iterations == 0 {
            return Err(IdentError::InvalidSetting {
                name: "irls_iterations",
                reason: "must be at least 1, got 0".into(),
            });
        }
        Ok(())
    }

    /// Checks the settings against data of `t` regressors of dimension `m` (also runs
    /// [`ArxConfig::validate`]).
    pub fn validate_for(&self, t: usize, m: usize) -> Result<(), IdentError> {
        self.validate()?;
        self.candidates.validate(t, m)?;
        let n = self.candidates.centres(t).len();
        if self.select.modes > n {
            return Err(IdentError::InvalidSetting {
                name: "modes",
                reason: format!(
                    "s = {} is larger than the number of candidates N = {n}",
                    self.select.modes
                ),
            });
        }
        Ok(())
    }
}

/// Wall-clock seconds of each stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    /// Building the regressors.
    pub regressors: f64,
    /// Fitting the candidates.
    pub candidates: f64,
    /// The loss matrix (0 when the selection ran matrix-free: included in `selection`).
    pub loss: f64,
    /// The selection program.
    pub selection: f64,
    /// The SVM partition.
    pub partition: f64,
    /// The refit of each mode.
    pub refit: f64,
    /// Everything.
    pub total: f64,
}

/// What [`identify`] did, with the selection certificate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArxReport {
    /// The selection (indices into the candidates, assignment, certificate).
    pub selection: Selection,
    /// Number of candidates `N` (of the certified selection LP).
    pub n_candidates: usize,
    /// Candidates whose loss rows were computed: `N` unless [`Sampling::Priced`] left some
    /// out (they were priced by the LP's duals and would not enter).
    pub candidates_in_lp: usize,
    /// Pricing rounds of [`Sampling::Priced`] (0 when every row was computed).
    pub pricing_rounds: usize,
    /// Neighbour count `c` used.
    pub neighbours: usize,
    /// Observation index of the centre of each mode's selected candidate (a split region's is
    /// its parent's).
    pub selected_centres: Vec<usize>,
    /// For each final mode, the mode of [`ArxReport::assignment`] (the selected submodel) it
    /// comes from: the identity unless a mode was split into convex pieces
    /// ([`ArxConfig::max_region_splits`]); then the extra modes come last.
    pub region_parent: Vec<usize>,
    /// Mode of each regressor row by the selection (eq. 9; `None` = outlier), after dropping
    /// selected candidates that explain no observation (numbered before any region split).
    pub assignment: Vec<Option<usize>>,
    /// Final mode of each regressor row (`None` = outlier): the partition's region when
    /// [`ArxConfig::relabel_by_partition`] is set, else [`ArxReport::assignment`]. The refit uses
    /// these labels.
    pub modes: Vec<Option<usize>>,
    /// Per regressor row: the loss of its eq.-9 candidate (the outlier cost for outliers).
    pub assignment_loss: Vec<f64>,
    /// `(trial, t)` of each regressor row.
    pub origin: Vec<(usize, usize)>,
    /// Observations per final mode.
    pub counts: Vec<usize>,
    /// Regressor rows taken by the outlier cost.
    pub outliers: Vec<usize>,
    /// Fraction of the (non-outlier) observations the partition puts in another region than
    /// their assigned mode.
    pub partition_misclassification: f64,
    /// Modes whose last refit had fewer than `m + 1` observations and kept the previous theta.
    pub modes_not_refit: Vec<usize>,
    /// Rows whose regressor holds the output of an outlier: kept out of the partition and the
    /// refit.
    pub contaminated: Vec<usize>,
    /// Alternations the partition refinement ran (0 when off or for one mode).
    pub refinement_iterations: usize,
    /// Time of each stage.
    pub timings: StageTimings,
    /// Warnings about the result (see `docs/pwarx.md`): modes with very few observations, a
    /// partition that disagrees with the assignment, inputs not exciting enough.
    pub warnings: Vec<String>,
}

/// Identifies a PWARX model from `data`; see the module documentation for the stages.
///
/// Errors: invalid settings (checked before any work), trials too short for the regressor,
/// `s` larger than the number of candidates, non-finite data, and solver failures.
pub fn identify(data: &Dataset, config: &ArxConfig) -> Result<(PwaModel, ArxReport), IdentError> {
    let start = Instant::now();
    config.validate()?;
    let mut timings = StageTimings::default();

    let t0 = Instant::now();
    let reg = data.regressors(&config.regressor)?;
    timings.regressors = t0.elapsed().as_secs_f64();
    let (t, m) = reg.matrix.dim();
    config.validate_for(t, m)?;

    let t0 = Instant::now();
    let mut cands = fit_candidates(reg.matrix.view(), reg.targets.view(), &config.candidates)?;
    timings.candidates = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    // Sampling::Priced above its threshold: the loss rows of a few candidates, the others
    // priced by the LP's duals (crate::priced); all rows if that does not certify in memory.
    let priced = match config.candidates.sampling {
        Sampling::Priced {
            threshold,
            initial,
            per_round,
        } if t > threshold && t > initial => {
            crate::loss::check_inputs(
                cands.thetas.view(),
                reg.matrix.view(),
                reg.targets.view(),
                config.loss,
            )?;
            crate::priced::select_priced(
                cands.thetas.view(),
                reg.matrix.view(),
                reg.targets.view(),
                config.loss,
                &config.select,
                initial,
                per_round,
                (config.dense_loss_limit / t.max(1)).max(initial),
            )?
        }
        _ => None,
    };
    let (candidates_in_lp, pricing_rounds) = priced
        .as_ref()
        .map_or((cands.len(), 0), |p| (p.rows, p.rounds));
    let selection = if let Some(p) = priced {
        timings.selection = t0.elapsed().as_secs_f64();
        p.selection
    } else if cands.len().saturating_mul(t) <= config.dense_loss_limit {
        let loss = loss_matrix(&cands, reg.matrix.view(), reg.targets.view(), config.loss)?;
        timings.loss = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let sel = if config.worst_served.rounds > 0 {
            let mut gen_ = WorstServed::new(
                reg.matrix.view(),
                reg.targets.view(),
                &config.candidates,
                &config.worst_served,
                config.loss,
            )?;
            let g = pwa_select::select_with_generator(
                loss.view(),
                &mut gen_,
                &config.select,
                config.worst_served.per_round,
                config.worst_served.rounds,
            )?;
            append_generated(&mut cands, gen_);
            g.selection
        } else {
            select(loss.view(), &config.select)?
        };
        timings.selection = t1.elapsed().as_secs_f64();
        sel
    } else {
        let oracle =
            CandidateLosses::new(&cands, reg.matrix.view(), reg.targets.view(), config.loss)?;
        let sel = select_matrix_free(&oracle, &config.select)?;
        timings.selection = t0.elapsed().as_secs_f64();
        sel
    };
    let lp = (candidates_in_lp, pricing_rounds);
    identify_selected(data, config, reg, cands, selection, lp, timings, start)
}

/// The stages of [`identify`] after the selection (assignment, partition, refit, refinement),
/// from the regressors of `data`, its candidates and a selection among them:
/// `crate::structure` computes one selection path per validation fold and finishes each `s`
/// here. `lp` is `(candidates_in_lp, pricing_rounds)` of the report.
#[allow(clippy::too_many_arguments)]
pub(crate) fn identify_selected(
    data: &Dataset,
    config: &ArxConfig,
    reg: Regressors,
    cands: Candidates,
    selection: Selection,
    lp: (usize, usize),
    mut timings: StageTimings,
    start: Instant,
) -> Result<(PwaModel, ArxReport), IdentError> {
    let (candidates_in_lp, pricing_rounds) = lp;
    let (t, m) = reg.matrix.dim();
    // Drop selected candidates that explain no observation, renumber the modes.
    let n_sel = selection.selected.len();
    let mut raw_counts = vec![0usize; n_sel];
    for a in selection.assignment.iter().flatten() {
        raw_counts[*a] += 1;
    }
    let keep: Vec<usize> = (0..n_sel).filter(|&i| raw_counts[i] > 0).collect();
    let mut remap = vec![None; n_sel];
    for (new, &old) in keep.iter().enumerate() {
        remap[old] = Some(new);
    }
    let assignment: Vec<Option<usize>> = selection
        .assignment
        .iter()
        .map(|a| a.and_then(|i| remap[i]))
        .collect();
    let mut s = keep.len();
    let outliers = selection.outliers();
    if s == 0 {
        return Err(IdentError::InvalidSetting {
            name: "outlier_cost",
            reason: "every observation was declared an outlier: the outlier cost is too small"
                .into(),
        });
    }

    // Partition, relabel and refit; then `refine_passes` times: reassign the inliers by the
    // refit submodels' losses (eq. 9 with the refit thetas) and repeat.
    // Rows whose regressor holds the output of an outlier (an observation the outlier cost
    // took): their regressor is corrupted, so they are kept out of the partition and the refit
    // (they still get the partition's mode in the report).
    let contaminated = contaminated_rows(&reg.origin, &assignment, config.regressor.na);
    let mut labels_now: Vec<Option<usize>> = assignment
        .iter()
        .zip(&contaminated)
        .map(|(a, c)| if *c { None } else { *a })
        .collect();
    let mut thetas: Vec<Array2<f64>> = keep
        .iter()
        .map(|&old| {
            cands
                .thetas
                .index_axis(ndarray::Axis(0), selection.selected[old])
                .to_owned()
        })
        .collect();
    // Modes that no convex region holds: split into convex pieces (crate::split).
    let mut parent: Vec<usize> = (0..s).collect();
    if s > 1 && config.max_region_splits > 0 {
        let t0 = Instant::now();
        let rows: Vec<usize> = (0..t).filter(|&i| labels_now[i].is_some()).collect();
        let labels: Vec<usize> = rows.iter().map(|&i| labels_now[i].unwrap_or(0)).collect();
        let x = reg.matrix.select(ndarray::Axis(0), &rows);
        let loss: Vec<f64> = rows
            .iter()
            .zip(&labels)
            .map(|(&i, &l)| {
                observation_loss(
                    thetas[l].view(),
                    reg.matrix.row(i),
                    reg.targets.row(i),
                    config.loss,
                )
            })
            .collect();
        if let Some(split) = crate::split::split_regions(
            x.view(),
            &labels,
            &loss,
            s,
            &config.svm,
            config.max_region_splits,
            2 * (m + 1),
        )? {
            for (&i, &l) in rows.iter().zip(&split.labels) {
                labels_now[i] = Some(l);
            }
            for j in s..split.parent.len() {
                thetas.push(thetas[split.parent[j]].clone());
            }
            parent = split.parent;
            s = parent.len();
        }
        timings.partition += t0.elapsed().as_secs_f64();
    }
    // (partition, its training misclassification, final modes, modes not refit) of a pass.
    type Pass = (Partition, f64, Vec<Option<usize>>, Vec<usize>);
    let mut result: Option<Pass> = None;
    for pass in 0..=config.refine_passes {
        if pass > 0 {
            let previous = result.as_ref().map(|r| r.0.clone());
            for i in 0..t {
                if labels_now[i].is_some() {
                    let mut best = (f64::INFINITY, 0);
                    for (mode, th) in thetas.iter().enumerate() {
                        let l = observation_loss(
                            th.view(),
                            reg.matrix.row(i),
                            reg.targets.row(i),
                            config.loss,
                        );
                        if l < best.0 {
                            best = (l, mode);
                        }
                    }
                    // Among the pieces of one split submodel the region decides (their
                    // losses differ only by their refits' noise).
                    if let Some(p) = &previous {
                        let r = p.region(reg.matrix.row(i));
                        if r < s && parent[r] == parent[best.1] {
                            best.1 = r;
                        }
                    }
                    labels_now[i] = Some(best.1);
                }
            }
        }
        let t0 = Instant::now();
        let rows: Vec<usize> = (0..t).filter(|&i| labels_now[i].is_some()).collect();
        let labels: Vec<usize> = rows.iter().map(|&i| labels_now[i].unwrap_or(0)).collect();
        let (partition, misclassification) = if s == 1 {
            (Partition::single(m), 0.0)
        } else {
            let x = reg.matrix.select(ndarray::Axis(0), &rows);
            // A refinement pass starts the SVM's working set from the previous pass's
            // partition (the same optimum; only large T uses the working set).
            let fit = match &result {
                Some((previous, ..)) => {
                    fit_partition_warm(x.view(), &labels, None, s, &config.svm, previous)?
                }
                None => fit_partition(x.view(), &labels, s, &config.svm)?,
            };
            (fit.partition, fit.training_misclassification)
        };
        timings.partition += t0.elapsed().as_secs_f64();
        let modes: Vec<Option<usize>> = if config.relabel_by_partition {
            (0..t)
                .map(|i| labels_now[i].map(|_| partition.region(reg.matrix.row(i))))
                .collect()
        } else {
            labels_now.clone()
        };
        let t0 = Instant::now();
        let mut not_refit = Vec::new();
        for mode in 0..s {
            // Observations whose label is not disputed: the loss-based label and the final
            // label agree (both are the same when relabelling is off).
            let mine: Vec<usize> = (0..t)
                .filter(|&i| modes[i] == Some(mode) && labels_now[i] == Some(mode))
                .collect();
            if mine.len() < m + 1 {
                not_refit.push(mode);
            } else {
                thetas[mode] = refit(
                    reg.matrix.view(),
                    reg.targets.view(),
                    &mine,
                    config.loss,
                    config.irls_iterations,
                );
            }
        }
        timings.refit += t0.elapsed().as_secs_f64();
        result = Some((partition, misclassification, modes, not_refit));
    }
    let Some((mut partition, mut partition_misclassification, mut modes, modes_not_refit)) = result
    else {
        unreachable!("the refinement loop runs at least once")
    };
    let mut refinement_iterations = 0;
    if config.partition_refinement && s > 1 {
        let t0 = Instant::now();
        let usable: Vec<bool> = labels_now.iter().map(Option::is_some).collect();
        if let Some(r) = refine_partition(&reg, &usable, thetas.clone(), partition.clone(), config)?
        {
            refinement_iterations = r.iterations;
            thetas = r.thetas;
            partition = r.partition;
            partition_misclassification = r.training_misclassification;
            modes = (0..t)
                .map(|i| labels_now[i].map(|_| partition.region(reg.matrix.row(i))))
                .collect();
        }
        timings.partition += t0.elapsed().as_secs_f64();
    }
    // Contaminated rows get the partition's mode too (they are not outliers).
    for i in 0..t {
        if contaminated[i] && assignment[i].is_some() {
            modes[i] = Some(partition.region(reg.matrix.row(i)));
        }
    }
    let mut counts = vec![0usize; s];
    for md in modes.iter().flatten() {
        counts[*md] += 1;
    }
    let submodels = thetas
        .into_iter()
        .map(ArxSubmodel::new)
        .collect::<Result<Vec<_>, _>>()?;

    let model = PwarxModel::new(
        config.regressor,
        data.n_inputs(),
        data.n_outputs(),
        submodels,
        partition,
    )?;
    let selected_centres = parent
        .iter()
        .map(|&p| cands.centres[selection.selected[keep[p]]])
        .collect();
    let warnings = {
        let mut w = Vec::new();
        crate::ss::few_observations(&mut w, &counts, (2 * (m + 1)).max(t / 100));
        let (mut agree, mut total) = (0usize, 0usize);
        for i in 0..t {
            if let Some(l) = labels_now[i] {
                total += 1;
                agree += usize::from(model.mode(reg.matrix.row(i)) == l);
            }
        }
        crate::ss::disagreement(&mut w, agree, total);
        if let Some(c) = regressor_condition(reg.matrix.view())
            && c > 1e8
        {
            w.push(format!(
                "the regressors are nearly collinear (condition number {c:.1e} after \
                standardizing): the input is not exciting enough for na = {}, nb = {}",
                config.regressor.na, config.regressor.nb
            ));
        }
        w
    };
    let assignment_loss: Vec<f64> = (0..t)
        .map(|i| match assignment[i] {
            Some(k) => observation_loss(
                cands
                    .thetas
                    .index_axis(ndarray::Axis(0), selection.selected[keep[k]]),
                reg.matrix.row(i),
                reg.targets.row(i),
                config.loss,
            ),
            None => config.select.outlier_cost.unwrap_or(f64::NAN),
        })
        .collect();
    timings.total = start.elapsed().as_secs_f64();
    let report = ArxReport {
        assignment_loss,
        n_candidates: cands.len(),
        candidates_in_lp,
        pricing_rounds,
        neighbours: cands.neighbours,
        selected_centres,
        region_parent: parent,
        assignment,
        modes,
        origin: reg.origin,
        counts,
        outliers,
        partition_misclassification,
        modes_not_refit,
        contaminated: (0..t).filter(|&i| contaminated[i]).collect(),
        refinement_iterations,
        timings,
        selection,
        warnings,
    };
    Ok((PwaModel::Arx(model), report))
}

/// Appends the candidates a [`WorstServed`] generator returned to `cands` (indices `N..`, in
/// the order returned, as [`pwa_select::select_with_generator`] numbers them).
fn append_generated(cands: &mut crate::candidates::Candidates, generated: WorstServed<'_>) {
    if generated.thetas.is_empty() {
        return;
    }
    let (n, m1, q) = cands.thetas.dim();
    let g = generated.thetas.len();
    let mut thetas = ndarray::Array3::zeros((n + g, m1, q));
    for ((k, i, j), v) in cands.thetas.indexed_iter() {
        thetas[[k, i, j]] = *v;
    }
    for (k, th) in generated.thetas.iter().enumerate() {
        for i in 0..m1 {
            for j in 0..q {
                thetas[[n + k, i, j]] = th[i * q + j];
            }
        }
    }
    cands.thetas = thetas;
    cands.centres.extend(generated.centres);
    cands.ranks.extend(generated.ranks);
}

/// Least squares `theta` (`(m + 1) x q`, affine last) of `y = theta^T [r; 1]` on the rows
/// `rows`, minimum-norm when rank deficient. With [`LossKind::Absolute`] or
/// [`LossKind::Huber`], iteratively reweighted least squares of that loss (per output column),
/// started from the least-squares solution, at most `irls_iterations` reweightings.
pub fn refit(
    r: ArrayView2<f64>,
    y: ArrayView2<f64>,
    rows: &[usize],
    loss: LossKind,
    irls_iterations: usize,
) -> Array2<f64> {
    let m = r.ncols();
    let q = y.ncols();
    let mut theta = Array2::zeros((m + 1, q));
    let scale: Vec<f64> = (0..m)
        .map(|j| {
            let mx = rows.iter().fold(0.0f64, |a, &i| a.max(r[[i, j]].abs()));
            if mx > 0.0 { mx } else { 1.0 }
        })
        .collect();
    for j in 0..q {
        let mut w = vec![1.0; rows.len()];
        let mut col = weighted_ls(r, y, rows, j, &w, &scale);
        if !matches!(loss, LossKind::Squared) {
            for _ in 0..irls_iterations {
                let mut changed = 0.0f64;
                for (a, &i) in rows.iter().enumerate() {
                    let mut pred = col[m];
                    for k in 0..m {
                        pred += col[k] * r[[i, k]];
                    }
                    let e = (y[[i, j]] - pred).abs();
                    let nw = match loss {
                        LossKind::Huber { delta } => {
                            if e <= delta {
                                1.0
                            } else {
                                delta / e
                            }
                        }
                        _ => 1.0 / e.max(1e-8),
                    };
                    changed = changed.max((nw - w[a]).abs() / nw.max(w[a]));
                    w[a] = nw;
                }
                col = weighted_ls(r, y, rows, j, &w, &scale);
                if changed < 1e-10 {
                    break;
                }
            }
        }
        for k in 0..=m {
            theta[[k, j]] = col[k];
        }
    }
    theta
}

fn weighted_ls(
    r: ArrayView2<f64>,
    y: ArrayView2<f64>,
    rows: &[usize],
    j: usize,
    w: &[f64],
    scale: &[f64],
) -> Vec<f64> {
    let m = r.ncols();
    let x = Mat::<f64>::from_fn(rows.len(), m + 1, |a, k| {
        let sw = w[a].sqrt();
        if k < m {
            sw * r[[rows[a], k]] / scale[k]
        } else {
            sw
        }
    });
    let (a, _) = truncated_lstsq(&x, |a, _| w[a].sqrt() * y[[rows[a], j]], 1, 1e-12);
    let mut out = a;
    for k in 0..m {
        out[k] /= scale[k];
    }
    out
}

/// Rows whose regressor `y(t-1) .. y(t-na)` holds the target of a row the selection declared an
/// outlier (same trial).
fn contaminated_rows(
    origin: &[(usize, usize)],
    assignment: &[Option<usize>],
    na: usize,
) -> Vec<bool> {
    let outlying: std::collections::HashSet<(usize, usize)> = origin
        .iter()
        .zip(assignment)
        .filter_map(|(o, a)| a.is_none().then_some(*o))
        .collect();
    origin
        .iter()
        .map(|&(tr, t)| (1..=na).any(|j| t >= j && outlying.contains(&(tr, t - j))))
        .collect()
}

/// What [`refine_partition`] found.
struct Refined {
    thetas: Vec<Array2<f64>>,
    partition: Partition,
    training_misclassification: f64,
    iterations: usize,
}

/// The PARC-style partition refinement of [`ArxConfig::partition_refinement`] through
/// [`crate::alternate::alternate`]: returns the best iterate by the model's one-step loss, or
/// None if no iterate improved on the start.
fn refine_partition(
    reg: &pwa_core::Regressors,
    usable: &[bool],
    thetas: Vec<Array2<f64>>,
    partition: Partition,
    config: &ArxConfig,
) -> Result<Option<Refined>, IdentError> {
    let s = thetas.len();
    let m = reg.dim();
    let rows: Vec<usize> = (0..reg.len()).filter(|&i| usable[i]).collect();
    if rows.is_empty() {
        return Ok(None);
    }
    let x = reg.matrix.select(ndarray::Axis(0), &rows);
    let losses_of = |thetas: &[Array2<f64>]| -> Vec<Vec<f64>> {
        thetas
            .iter()
            .map(|th| {
                rows.iter()
                    .map(|&i| {
                        observation_loss(
                            th.view(),
                            reg.matrix.row(i),
                            reg.targets.row(i),
                            config.loss,
                        )
                    })
                    .collect()
            })
            .collect()
    };
    let refit_on = |thetas: &mut [Array2<f64>], labels: &[usize]| {
        for (k, th) in thetas.iter_mut().enumerate() {
            let mine: Vec<usize> = rows
                .iter()
                .zip(labels)
                .filter(|(_, l)| **l == k)
                .map(|(&i, _)| i)
                .collect();
            if mine.len() > m {
                *th = refit(
                    reg.matrix.view(),
                    reg.targets.view(),
                    &mine,
                    config.loss,
                    config.irls_iterations,
                );
            }
        }
    };
    let svm = SvmConfig {
        c: config.refinement_svm_c,
        ..config.svm.clone()
    };
    let settings = crate::alternate::AlternateSettings {
        gamma: config.refinement_gamma,
        iterations: config.refinement_iterations,
        patience: config.refinement_patience,
        svm: &svm,
    };
    let mut work = thetas.clone();
    let start = losses_of(&work);
    let best = crate::alternate::alternate(
        x.view(),
        start,
        &vec![1.0; rows.len()],
        partition,
        &settings,
        &mut |labels| {
            refit_on(&mut work, labels);
            Ok(Some(losses_of(&work)))
        },
    )?;
    Ok(best.map(|b| {
        let mut th = thetas;
        refit_on(&mut th, &b.labels);
        debug_assert_eq!(th.len(), s);
        Refined {
            thetas: th,
            partition: b.partition,
            training_misclassification: b.training_misclassification,
            iterations: b.iterations,
        }
    }))
}

/// Condition number of the standardized regressor matrix (None if it has no row).
fn regressor_condition(r: ArrayView2<f64>) -> Option<f64> {
    let (t, m) = r.dim();
    if t == 0 || m == 0 {
        return None;
    }
    // Each column's mean and standard deviation once (computing them per entry made this
    // O(T^2 m): about 2 s at T = 20,000, more than the selection).
    let (means, sds): (Vec<f64>, Vec<f64>) = (0..m)
        .map(|j| {
            let col = r.column(j);
            let mean = col.sum() / t as f64;
            let sd = (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / t as f64).sqrt();
            (mean, sd)
        })
        .unzip();
    let x = Mat::<f64>::from_fn(t, m, |i, j| {
        if sds[j] > 0.0 {
            (r[[i, j]] - means[j]) / sds[j]
        } else {
            0.0
        }
    });
    let sv = x.singular_values().ok()?;
    let max = sv.iter().copied().fold(0.0, f64::max);
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    Some(if min > 0.0 { max / min } else { f64::INFINITY })
}

#[cfg(test)]
mod tests {
    use super::regressor_condition;
    use ndarray::Array2;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// Two columns: the standardized matrix `Z` has `Z^T Z = t [[1, r], [r, 1]]` with `r`
        /// the columns' correlation, so its condition number is `sqrt((1 + |r|) / (1 - |r|))`.
        #[test]
        fn two_columns_closed_form(
            rows in prop::collection::vec((-5.0f64..5.0, -5.0f64..5.0), 3..40),
            shift in -100.0f64..100.0,
        ) {
            let t = rows.len();
            let x = Array2::from_shape_fn((t, 2), |(i, j)| {
                if j == 0 { rows[i].0 + shift } else { rows[i].1 }
            });
            let mean = |j: usize| x.column(j).iter().sum::<f64>() / t as f64;
            let (ma, mb) = (mean(0), mean(1));
            let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
            for i in 0..t {
                let (a, b) = (x[[i, 0]] - ma, x[[i, 1]] - mb);
                sab += a * b;
                saa += a * a;
                sbb += b * b;
            }
            prop_assume!(saa > 1e-6 && sbb > 1e-6);
            let r = (sab / (saa * sbb).sqrt()).abs();
            prop_assume!(r < 0.999);
            let expected = ((1.0 + r) / (1.0 - r)).sqrt();
            let got = regressor_condition(x.view()).unwrap();
            prop_assert!((got - expected).abs() <= 1e-8 * expected, "{got} vs {expected}");
        }
    }

    /// A constant column standardizes to zeros: the condition number is infinite; no rows: none.
    #[test]
    fn constant_column_and_empty() {
        let x = Array2::from_shape_fn((5, 2), |(i, j)| if j == 0 { i as f64 } else { 3.0 });
        assert_eq!(regressor_condition(x.view()), Some(f64::INFINITY));
        assert_eq!(
            regressor_condition(Array2::<f64>::zeros((0, 2)).view()),
            None
        );
    }
}
