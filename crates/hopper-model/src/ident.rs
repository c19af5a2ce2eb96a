//! Section 4.1: state-space PWA identification of the hopper data (n = 2, s = 2, K = 20),
//! misclassification against the true modes, and the data behind Figure 2.

use pwa_core::{PartitionDomain, PwaStateSpaceModel};
use pwa_ident::ss::{SsConfig, SsLoss, SsReport, identify_ss, ss_candidates};
use serde::{Deserialize, Serialize};

use crate::data::HopperData;
use crate::error::{HopperError, Result};
use crate::model::{AERIAL, GROUND};

/// The settings of the paper's Section 4.1: order n = 2, s = 2 modes, segments of K = 20
/// samples (every sample a segment start), and a partition of the state only (Section 3.1
/// needs state-only guards). The loss matrix is kept dense up to 80 M entries (640 MB; the
/// full hopper data set needs about 58 M), which avoids recomputing loss rows.
pub fn paper_ident_config() -> SsConfig {
    SsConfig {
        order: 2,
        modes: 2,
        segment: 20,
        partition_domain: PartitionDomain::StateOnly,
        dense_loss_limit: 80_000_000,
        ..SsConfig::default()
    }
}

/// Numbers of Section 4.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdentSummary {
    /// Observations of the identification (columns of the loss matrix).
    pub n_observations: usize,
    /// Of which in the true ground mode.
    pub n_ground: usize,
    /// Of which in the true aerial mode.
    pub n_aerial: usize,
    /// Candidates (segments identified).
    pub n_candidates: usize,
    /// Segments skipped by the subspace identification.
    pub skipped_segments: usize,
    /// Share of observations whose selected submodel (assignment, eq. 9) is not the true
    /// mode, under the best matching of labels.
    pub misclassification: f64,
    /// The same for the mode given by the learned partition (separating line).
    pub partition_misclassification: f64,
    /// Which identified mode is the ground mode (the other is aerial).
    pub ground_mode: usize,
    /// The learned separating line in (h in mm, hdot in mm/s): `a_h h + a_v hdot + b = 0`, with
    /// the ground side `a_h h + a_v hdot + b > 0`; in the identified state coordinates, which
    /// are the output coordinates (h, hdot) up to the refit.
    pub separating_line: [f64; 3],
    /// Height where the separating line crosses hdot = 0, mm (the true guard is at l).
    pub line_height_at_zero_velocity_mm: f64,
    /// Eigenvalues (re, im) of the identified discrete-time A of (ground, aerial).
    pub eigenvalues: [Vec<(f64, f64)>; 2],
    /// Selection certificate: integer cost, LP lower bound, relative gap.
    pub selection_cost_bound_gap: [f64; 3],
}

/// Everything Section 4.1 produces: the model, the pipeline's report, the numbers, Figure 2's data.
#[derive(Debug, Clone)]
pub struct IdentOutcome {
    /// The identified discrete-time model (mode order as returned by the pipeline).
    pub model: PwaStateSpaceModel,
    /// The pipeline's report.
    pub report: SsReport,
    /// The numbers.
    pub summary: IdentSummary,
    /// Per observation (in [`SsReport::observations`] order): measured (h, hdot), true mode.
    pub scatter: Vec<(f64, f64, usize)>,
    /// Representation error (loss) of the two selected candidates at every observation,
    /// `[ground-mode candidate, aerial-mode candidate]`, in observation order.
    pub representation_error: [Vec<f64>; 2],
}

fn output_weights(data: &pwa_core::Dataset) -> Vec<f64> {
    // 1 / standard deviation of each output over the data set (as the pipeline normalizes).
    let q = data.n_outputs();
    let (mut s1, mut s2, mut c) = (vec![0.0; q], vec![0.0; q], 0.0);
    for tr in data.trials() {
        for row in tr.y().rows() {
            for r in 0..q {
                s1[r] += row[r];
                s2[r] += row[r] * row[r];
            }
            c += 1.0;
        }
    }
    (0..q)
        .map(|r| {
            let m = s1[r] / c;
            let v = (s2[r] / c - m * m).max(0.0);
            if v > 0.0 { 1.0 / v.sqrt() } else { 1.0 }
        })
        .collect()
}

/// Runs Section 4.1 on `data` with `config` (use [`paper_ident_config`]).
pub fn run_identification(data: &HopperData, config: &SsConfig) -> Result<IdentOutcome> {
    if config.modes != 2 {
        return Err(HopperError::InvalidModel(format!(
            "the hopper experiment needs s = 2 modes, got {}",
            config.modes
        )));
    }
    let ds = &data.dataset;
    let (model, report) = identify_ss(ds, config)?;
    if model.n_modes() != 2 {
        return Err(HopperError::InvalidModel(format!(
            "the identification returned {} modes, expected 2",
            model.n_modes()
        )));
    }
    let obs = &report.observations;
    let truth: Vec<usize> = obs.iter().map(|&(tr, t)| data.truth[tr].modes[t]).collect();
    // Which identified mode is ground: the one most often assigned to true ground samples.
    let mut agree = [[0usize; 2]; 2];
    for (a, &m) in report.selection.assignment.iter().zip(&truth) {
        if let Some(a) = a {
            agree[*a][m] += 1;
        }
    }
    let ground_mode = if agree[0][GROUND] + agree[1][AERIAL] >= agree[1][GROUND] + agree[0][AERIAL]
    {
        0
    } else {
        1
    };
    let aerial_mode = 1 - ground_mode;
    let w = model.partition.weights();
    let b = model.partition.biases();
    let line = [
        w[[ground_mode, 0]] - w[[aerial_mode, 0]],
        w[[ground_mode, 1]] - w[[aerial_mode, 1]],
        b[ground_mode] - b[aerial_mode],
    ];
    let line_h0 = if line[0] != 0.0 {
        -line[2] / line[0]
    } else {
        f64::NAN
    };
    let n_ground = truth.iter().filter(|m| **m == GROUND).count();
    let scatter = obs
        .iter()
        .zip(&truth)
        .map(|(&(tr, t), &m)| {
            let y = ds.trials()[tr].y();
            (y[[t, 0]], y[[t, 1]], m)
        })
        .collect();
    // Representation error of the selected candidates (their rows of the loss matrix).
    let (cands, _, _) = ss_candidates(ds, config)?;
    let fits: Vec<_> = report
        .selection
        .selected
        .iter()
        .map(|&k| cands[k].fit.clone())
        .collect();
    let loss = SsLoss::new(ds, &fits, report.window, &output_weights(ds))?;
    let mut rows = [vec![0.0; obs.len()], vec![0.0; obs.len()]];
    loss.fill_row(ground_mode, &mut rows[0]);
    loss.fill_row(aerial_mode, &mut rows[1]);
    let eig = |i: usize| -> Vec<(f64, f64)> {
        let a = &model.submodels[i].a;
        // 2 x 2 eigenvalues in closed form (n = 2 here; general n falls back to the report).
        if a.dim() == (2, 2) {
            let tr = a[[0, 0]] + a[[1, 1]];
            let det = a[[0, 0]] * a[[1, 1]] - a[[0, 1]] * a[[1, 0]];
            let disc = tr * tr / 4.0 - det;
            if disc >= 0.0 {
                vec![(tr / 2.0 + disc.sqrt(), 0.0), (tr / 2.0 - disc.sqrt(), 0.0)]
            } else {
                vec![(tr / 2.0, (-disc).sqrt()), (tr / 2.0, -(-disc).sqrt())]
            }
        } else {
            report.candidate_eigenvalues[i].clone()
        }
    };
    let summary = IdentSummary {
        n_observations: obs.len(),
        n_ground,
        n_aerial: obs.len() - n_ground,
        n_candidates: report.n_candidates,
        skipped_segments: report.skipped_segments,
        misclassification: report.misclassification.unwrap_or(f64::NAN),
        partition_misclassification: report.partition_misclassification.unwrap_or(f64::NAN),
        ground_mode,
        separating_line: line,
        line_height_at_zero_velocity_mm: line_h0,
        eigenvalues: [eig(ground_mode), eig(aerial_mode)],
        selection_cost_bound_gap: [
            report.selection.integer_cost,
            report.selection.lower_bound,
            report.selection.gap,
        ],
    };
    Ok(IdentOutcome {
        model,
        report,
        summary,
        scatter,
        representation_error: rows,
    })
}
