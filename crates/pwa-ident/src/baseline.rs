//! The clustering baseline: local least squares + k-means on the parameter vectors, the approach
//! of Ferrari-Trecate et al. (2003) that the paper compares against.
//!
//! Every regressor is the centre of a local least-squares fit on its `c` nearest neighbours (the
//! same local fits as [`crate::candidates`]); the parameter vectors `vec(theta_t)` are
//! standardized coordinate-wise and clustered into `s` groups by k-means (k-means++ seeding from
//! a seeded ChaCha8 stream, Lloyd iterations, the best of `restarts` runs); observation `t` gets
//! the cluster of its own local model; each cluster is refit by least squares on its
//! observations and the partition is the same SVM as the main pipeline. As in the original
//! method, local models are weighted by their confidence: here the scalar weight
//! `1 / sigma_j^2`, with `sigma_j^2` the residual variance of local fit `j` on its own
//! neighbourhood (mixed neighbourhoods straddling a boundary fit badly and weigh little), used in
//! the k-means++ seeding, the centroids and the inertia (the original uses the full covariance of
//! each local estimate). Even so, every local model takes part in the clustering: the difference
//! the paper argues.

use ndarray::{Array2, Axis};
use pwa_core::{ArxSubmodel, Dataset, Partition, PwaModel, PwarxModel, RegressorSpec};
use pwa_partition::{SvmConfig, fit_partition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::arx::refit;
use crate::candidates::{CandidateConfig, Sampling, fit_candidates};
use crate::loss::LossKind;

/// Settings of the baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaselineConfig {
    /// Regressor orders (default as [`crate::arx::ArxConfig`]).
    pub regressor: RegressorSpec,
    /// Number of modes `s` (default 2).
    pub modes: usize,
    /// Neighbour count `c` (default `None`: `2 (m + 1)`, as the candidates).
    pub neighbours: Option<usize>,
    /// k-means restarts, the lowest within-cluster sum of squares is kept (default 10).
    pub restarts: usize,
    /// Lloyd iterations per restart (default 100).
    pub iterations: usize,
    /// Seed of the k-means++ seeding (default 0).
    pub seed: u64,
    /// The SVM of the partition.
    pub svm: SvmConfig,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        Self {
            regressor: RegressorSpec::default(),
            modes: 2,
            neighbours: None,
            restarts: 10,
            iterations: 100,
            seed: 0,
            svm: SvmConfig::default(),
        }
    }
}

/// The baseline's labelling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineReport {
    /// Cluster (mode) of each regressor row.
    pub assignment: Vec<usize>,
    /// Within-cluster sum of squares of the best k-means run (standardized parameters).
    pub inertia: f64,
}

/// Runs the baseline on `data`.
pub fn kmeans_baseline(
    data: &Dataset,
    config: &BaselineConfig,
) -> Result<(PwaModel, BaselineReport), IdentError> {
    if config.modes == 0 || config.restarts == 0 || config.iterations == 0 {
        return Err(IdentError::InvalidSetting {
            name: "baseline",
            reason: "modes, restarts and iterations must be at least 1".into(),
        });
    }
    config.svm.validate()?;
    let reg = data.regressors(&config.regressor)?;
    let (t, m) = reg.matrix.dim();
    let cc = CandidateConfig {
        neighbours: config.neighbours,
        sampling: Sampling::All,
        ..CandidateConfig::default()
    };
    let cands = fit_candidates(reg.matrix.view(), reg.targets.view(), &cc)?;
    let s = config.modes.min(t);
    // Confidence weights: inverse residual variance of each local fit on its neighbourhood.
    let hoods = crate::candidates::__neighbourhoods(
        reg.matrix.view(),
        &cands.centres,
        cands.neighbours + 1,
        false,
    );
    let dof = (cands.neighbours + 1).saturating_sub(m + 1).max(1) as f64;
    let mut weights: Vec<f64> = hoods
        .iter()
        .enumerate()
        .map(|(k, hood)| {
            let th = cands.thetas.index_axis(Axis(0), k);
            let ssr: f64 = hood
                .iter()
                .map(|&i| {
                    crate::loss::observation_loss(
                        th,
                        reg.matrix.row(i),
                        reg.targets.row(i),
                        LossKind::Squared,
                    )
                })
                .sum();
            ssr / dof
        })
        .collect();
    let floor = {
        let mut v: Vec<f64> = weights.iter().copied().filter(|v| *v > 0.0).collect();
        crate::ss_refit::upper_median(&mut v).unwrap_or(1.0) * 1e-3
    };
    for w in &mut weights {
        *w = 1.0 / w.max(floor).max(f64::MIN_POSITIVE);
    }
    let d = cands.thetas.len() / t;
    let mut feats = cands
        .thetas
        .to_shape((t, d))
        .expect("contiguous")
        .to_owned();
    for j in 0..d {
        let col = feats.column(j);
        let mean = col.sum() / t as f64;
        let sd = (col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / t as f64).sqrt();
        let sd = if sd > 0.0 { sd } else { 1.0 };
        feats.column_mut(j).mapv_inplace(|v| (v - mean) / sd);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut best: Option<(f64, Vec<usize>)> = None;
    for _ in 0..config.restarts {
        let (inertia, labels) = kmeans(&feats, &weights, s, config.iterations, &mut rng);
        if best.as_ref().is_none_or(|b| inertia < b.0) {
            best = Some((inertia, labels));
        }
    }
    let (inertia, assignment) = best.expect("at least one restart");
    let partition = if s == 1 {
        Partition::single(m)
    } else {
        fit_partition(reg.matrix.view(), &assignment, s, &config.svm)?.partition
    };
    let mut submodels = Vec::with_capacity(s);
    for mode in 0..s {
        let mine: Vec<usize> = (0..t).filter(|&i| assignment[i] == mode).collect();
        let theta = if mine.len() < m + 1 {
            // Too few members to refit: the mean of the members' local models.
            let mut th = Array2::zeros((m + 1, reg.targets.ncols()));
            for &i in &mine {
                th += &cands.thetas.index_axis(Axis(0), i);
            }
            th / (mine.len().max(1) as f64)
        } else {
            refit(
                reg.matrix.view(),
                reg.targets.view(),
                &mine,
                LossKind::Squared,
                1,
            )
        };
        submodels.push(ArxSubmodel::new(theta)?);
    }
    let model = PwarxModel::new(
        config.regressor,
        data.n_inputs(),
        data.n_outputs(),
        submodels,
        partition,
    )?;
    Ok((
        PwaModel::Arx(model),
        BaselineReport {
            assignment,
            inertia,
        },
    ))
}

fn dist2(a: ndarray::ArrayView1<f64>, b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// One weighted k-means run: k-means++ seeding then Lloyd iterations. Returns (inertia, labels).
fn kmeans(
    x: &Array2<f64>,
    w: &[f64],
    k: usize,
    iterations: usize,
    rng: &mut ChaCha8Rng,
) -> (f64, Vec<usize>) {
    let (n, d) = x.dim();
    let mut centres: Vec<Vec<f64>> = Vec::with_capacity(k);
    centres.push(x.row(rng.random_range(0..n)).to_vec());
    let mut dmin: Vec<f64> = (0..n).map(|i| dist2(x.row(i), &centres[0])).collect();
    while centres.len() < k {
        let total: f64 = dmin.iter().zip(w).map(|(d, w)| d * w).sum();
        let pick = if total > 0.0 {
            let mut target = rng.random_range(0.0..total);
            let mut idx = n - 1;
            for (i, &v) in dmin.iter().enumerate() {
                let v = v * w[i];
                if target < v {
                    idx = i;
                    break;
                }
                target -= v;
            }
            idx
        } else {
            rng.random_range(0..n)
        };
        centres.push(x.row(pick).to_vec());
        for i in 0..n {
            dmin[i] = dmin[i].min(dist2(x.row(i), centres.last().expect("pushed")));
        }
    }
    let mut labels = vec![0usize; n];
    for _ in 0..iterations {
        let mut changed = false;
        for i in 0..n {
            let mut best = (f64::INFINITY, 0);
            for (c, centre) in centres.iter().enumerate() {
                let v = dist2(x.row(i), centre);
                if v < best.0 {
                    best = (v, c);
                }
            }
            if labels[i] != best.1 {
                labels[i] = best.1;
                changed = true;
            }
        }
        let mut sums = vec![vec![0.0; d]; k];
        let mut mass = vec![0.0f64; k];
        for i in 0..n {
            mass[labels[i]] += w[i];
            for j in 0..d {
                sums[labels[i]][j] += w[i] * x[[i, j]];
            }
        }
        for c in 0..k {
            if mass[c] > 0.0 {
                centres[c] = sums[c].iter().map(|v| v / mass[c]).collect();
            }
        }
        if !changed {
            break;
        }
    }
    let inertia = (0..n)
        .map(|i| w[i] * dist2(x.row(i), &centres[labels[i]]))
        .sum();
    (inertia, labels)
}
