//! Candidate submodels of the input/output (PWARX) form: local least squares around regressors.
//!
//! For each chosen *centre* regressor `r(t)` (every regressor, every `step`-th one, or a seeded
//! random subset), the centre and its `c` nearest neighbours (the `c + 1` nearest regressors,
//! the centre included, in the standardized regressor space) are fitted by least squares to
//! `y = theta^T [r; 1]`. The result is a set of `N` candidate parameter matrices `theta_k`,
//! each `(m + 1) x q` with the affine term in the last row (the layout of
//! `pwa_core::ArxSubmodel::theta`), from which the selection program (paper eq. 8) picks `s`.
//!
//! # Neighbours
//!
//! Distances are Euclidean after standardizing each regressor column by its mean and standard
//! deviation over all observations (a constant column keeps scale 1). Neighbours are exact and
//! ties are broken canonically (by distance, then by observation index), so the answer does not
//! depend on the search structure: for `m <= 8` a k-d tree (`kiddo::ImmutableKdTree`, whose
//! dimension is a const generic, so each `m` in `1..=8` is a separate instantiation) finds the
//! `(c + 1)`-th distance and a radius query gathers every tied point; for `m > 8`, where k-d
//! trees lose their edge anyway, a brute-force scan is used.
//!
//! # Rank-revealing local fits
//!
//! A neighbourhood may be degenerate (duplicated regressors, collinear columns, a constant
//! input). Each local problem is solved in locally centred, globally scaled coordinates by a
//! truncated SVD: singular values below `rank_tolerance * sigma_max` are dropped, which gives the
//! minimum-norm least-squares solution. A fully degenerate neighbourhood (all regressors equal)
//! yields the constant model `theta = [0; mean(y)]`. No candidate is ever NaN or infinite for
//! finite data; the numerical rank of each fit is reported.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::svd::{ComputeSvdVectors, svd, svd_scratch};
use faer::{Mat, Par};
use ndarray::{Array3, ArrayView2};
use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::IdentError;

/// Which regressors serve as centres of local least-squares fits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Sampling {
    /// Every regressor is a centre: `N = T`.
    All,
    /// Every regressor is a centre, as [`Sampling::All`]: the same candidates and the same
    /// certified selection LP, but [`crate::arx::identify`] with more than `threshold`
    /// observations computes the loss rows of only `initial` evenly spaced candidates at first;
    /// the others are priced with the LP's duals (their reduced costs), at most `per_round` of
    /// those whose reduced cost is negative enter per round, and the LP is solved again, warm,
    /// until none would enter, which certifies the bound over every candidate (see
    /// `docs/pwarx.md`). The default ([`Sampling::PRICED_DEFAULT`]). With `T <= threshold` it
    /// is [`Sampling::All`] exactly. Other users of [`CandidateConfig`] (the structure search)
    /// treat it as [`Sampling::All`].
    Priced {
        /// Up to this many observations every loss row is computed (as [`Sampling::All`]).
        threshold: usize,
        /// Candidates whose loss rows are computed at the start, at least 1.
        initial: usize,
        /// Most candidates entering per pricing round, at least 1.
        per_round: usize,
    },
    /// Every `step`-th regressor (observations `0, step, 2 step, ...`): `N = ceil(T / step)`.
    Every {
        /// Spacing between centres, at least 1.
        step: usize,
    },
    /// A random subset of `count` distinct regressors drawn with a seeded ChaCha8 generator,
    /// returned in increasing observation order.
    Random {
        /// Number of centres, `1 <= count <= T`.
        count: usize,
        /// Seed of the generator (the subset is a pure function of `(T, count, seed)`).
        seed: u64,
    },
}

impl Sampling {
    /// The default: [`Sampling::Priced`] with `threshold = 2000`, `initial = 300`,
    /// `per_round = 400` (measured in `docs/pwarx.md`).
    pub const PRICED_DEFAULT: Sampling = Sampling::Priced {
        threshold: 2000,
        initial: 300,
        per_round: 400,
    };
}

/// Settings of the candidate generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CandidateConfig {
    /// Number `c` of nearest neighbours of each centre; the local fit uses `c + 1` points.
    /// `None` (the default) picks `c = 2 (m + 1)`: at least `m + 1` is required (one point per
    /// parameter besides the centre), and twice that averages noise while staying local enough
    /// that most neighbourhoods lie in one region. Must satisfy `m + 1 <= c <= T - 1`.
    pub neighbours: Option<usize>,
    /// Which regressors are centres. Default [`Sampling::PRICED_DEFAULT`]: every regressor,
    /// most loss rows priced instead of computed above 2000 observations.
    pub sampling: Sampling,
    /// Relative singular-value cut-off of the local least-squares fits. Default `1e-10`.
    pub rank_tolerance: f64,
}

impl Default for CandidateConfig {
    fn default() -> Self {
        Self {
            neighbours: None,
            sampling: Sampling::PRICED_DEFAULT,
            rank_tolerance: 1e-10,
        }
    }
}

impl CandidateConfig {
    /// The neighbour count `c` used for regressors of dimension `m`.
    pub fn neighbours_for(&self, m: usize) -> usize {
        self.neighbours
            .unwrap_or(m.saturating_add(1).saturating_mul(2))
    }

    /// Checks the settings against data of `t` observations with regressors of dimension `m`.
    pub fn validate(&self, t: usize, m: usize) -> Result<(), IdentError> {
        let c = self.neighbours_for(m);
        if c <= m {
            return Err(IdentError::InvalidSetting {
                name: "neighbours",
                reason: format!(
                    "c = {c} is too small: local fits have m + 1 = {} parameters, so c >= {} is required",
                    m + 1,
                    m + 1
                ),
            });
        }
        if c >= t {
            return Err(IdentError::InvalidSetting {
                name: "neighbours",
                reason: format!(
                    "c = {c} needs at least c + 1 = {} observations, the data has {t}",
                    c.saturating_add(1)
                ),
            });
        }
        if !(self.rank_tolerance.is_finite() && (0.0..1.0).contains(&self.rank_tolerance)) {
            return Err(IdentError::InvalidSetting {
                name: "rank_tolerance",
                reason: format!("must be in [0, 1), got {}", self.rank_tolerance),
            });
        }
        match self.sampling {
            Sampling::All => {}
            Sampling::Priced {
                initial, per_round, ..
            } => {
                if initial == 0 {
                    return Err(IdentError::InvalidSetting {
                        name: "sampling.initial",
                        reason: "must be at least 1".into(),
                    });
                }
                if per_round == 0 {
                    return Err(IdentError::InvalidSetting {
                        name: "sampling.per_round",
                        reason: "must be at least 1".into(),
                    });
                }
            }
            Sampling::Every { step } => {
                if step == 0 {
                    return Err(IdentError::InvalidSetting {
                        name: "sampling.step",
                        reason: "must be at least 1".into(),
                    });
                }
            }
            Sampling::Random { count, .. } => {
                if count == 0 || count > t {
                    return Err(IdentError::InvalidSetting {
                        name: "sampling.count",
                        reason: format!(
                            "must be in 1..={t} (the number of observations), got {count}"
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// The centre indices for `t` observations (assumes a validated config).
    pub fn centres(&self, t: usize) -> Vec<usize> {
        match self.sampling {
            Sampling::All | Sampling::Priced { .. } => (0..t).collect(),
            Sampling::Every { step } => (0..t).step_by(step.max(1)).collect(),
            Sampling::Random { count, seed } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let mut v = sample(&mut rng, t, count.min(t)).into_vec();
                v.sort_unstable();
                v
            }
        }
    }
}

/// A set of candidate submodels.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidates {
    /// Parameters, `N x (m + 1) x q`: `thetas[[k, .., ..]]` is `theta_k` with the affine term in
    /// the last row, so the prediction is `theta_k^T [r; 1]`.
    pub thetas: Array3<f64>,
    /// Observation index of the centre regressor of each candidate.
    pub centres: Vec<usize>,
    /// Numerical rank of each local fit (`m + 1` when the neighbourhood is not degenerate).
    pub ranks: Vec<usize>,
    /// The neighbour count `c` that was used.
    pub neighbours: usize,
}

impl Candidates {
    /// Number of candidates `N`.
    pub fn len(&self) -> usize {
        self.thetas.shape()[0]
    }

    /// True when there is no candidate.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Regressor dimension `m`.
    pub fn regressor_dim(&self) -> usize {
        self.thetas.shape()[1] - 1
    }

    /// Output dimension `q`.
    pub fn output_dim(&self) -> usize {
        self.thetas.shape()[2]
    }
}

/// Checks that every entry of a data matrix is finite, naming the first bad one.
pub(crate) fn check_finite(name: &'static str, a: ArrayView2<f64>) -> Result<(), IdentError> {
    for ((row, col), v) in a.indexed_iter() {
        if !v.is_finite() {
            return Err(IdentError::NonFinite {
                what: name,
                row,
                col,
                value: *v,
            });
        }
    }
    Ok(())
}

/// Fits one candidate per centre by local least squares.
///
/// `regressors` is `T x m` (one row per observation), `targets` is `T x q`. Errors: non-finite
/// data, `T` and target rows differing, invalid settings (see [`CandidateConfig::validate`]).
/// Parallel over centres; the result does not depend on the number of threads.
pub fn fit_candidates(
    regressors: ArrayView2<f64>,
    targets: ArrayView2<f64>,
    config: &CandidateConfig,
) -> Result<Candidates, IdentError> {
    let (t, m) = regressors.dim();
    let q = targets.ncols();
    if targets.nrows() != t {
        return Err(IdentError::Shape {
            what: "targets",
            reason: format!("{} rows, the regressors have {t}", targets.nrows()),
        });
    }
    if m == 0 || q == 0 {
        return Err(IdentError::Shape {
            what: "regressors",
            reason: format!(
                "need at least one regressor and one output column, got m = {m}, q = {q}"
            ),
        });
    }
    check_finite("regressors", regressors)?;
    check_finite("targets", targets)?;
    config.validate(t, m)?;
    let c = config.neighbours_for(m);
    let centres = config.centres(t);

    let z = standardize(regressors);
    let scale = column_scales(regressors);
    let hoods = neighbourhoods(&z, m, &centres, c + 1);

    let fits: Vec<(Vec<f64>, usize)> = hoods
        .par_iter()
        .map(|hood| local_fit(regressors, targets, &scale, hood, config.rank_tolerance))
        .collect();

    let n = centres.len();
    let mut thetas = Array3::zeros((n, m + 1, q));
    let mut ranks = Vec::with_capacity(n);
    for (k, (theta, rank)) in fits.into_iter().enumerate() {
        for i in 0..m + 1 {
            for j in 0..q {
                thetas[[k, i, j]] = theta[i * q + j];
            }
        }
        ranks.push(rank);
    }
    Ok(Candidates {
        thetas,
        centres,
        ranks,
        neighbours: c,
    })
}

/// Column standard deviations (population), 1 for a (numerically) constant column.
pub(crate) fn column_scales(r: ArrayView2<f64>) -> Vec<f64> {
    let (t, m) = r.dim();
    (0..m)
        .map(|j| {
            let col = r.column(j);
            let mean = col.iter().sum::<f64>() / t as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / t as f64;
            let sd = var.sqrt();
            let mag = col.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if sd > 1e-12 * mag.max(f64::MIN_POSITIVE) && sd > 0.0 {
                sd
            } else {
                1.0
            }
        })
        .collect()
}

/// Standardized regressors, row-major `T * m`.
fn standardize(r: ArrayView2<f64>) -> Vec<f64> {
    let (t, m) = r.dim();
    let scale = column_scales(r);
    let mean: Vec<f64> = (0..m).map(|j| r.column(j).sum() / t as f64).collect();
    let mut z = Vec::with_capacity(t * m);
    for row in r.rows() {
        for j in 0..m {
            z.push((row[j] - mean[j]) / scale[j]);
        }
    }
    z
}

/// Canonical order: by distance, then index.
fn canonical(mut v: Vec<(f64, usize)>, k: usize) -> Vec<usize> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    v.truncate(k);
    v.into_iter().map(|(_, i)| i).collect()
}

/// Brute-force k nearest neighbours of each centre, canonical tie-breaking.
fn knn_brute(z: &[f64], m: usize, centres: &[usize], k: usize) -> Vec<Vec<usize>> {
    let t = z.len() / m;
    centres
        .par_iter()
        .map(|&c| {
            let p = &z[c * m..(c + 1) * m];
            let d: Vec<(f64, usize)> = (0..t)
                .map(|i| {
                    let x = &z[i * m..(i + 1) * m];
                    let mut s = 0.0;
                    for j in 0..m {
                        let e = x[j] - p[j];
                        s += e * e;
                    }
                    (s, i)
                })
                .collect();
            canonical(d, k)
        })
        .collect()
}

macro_rules! knn_kiddo {
    ($K:literal, $z:expr, $centres:expr, $k:expr) => {{
        use kiddo::{ImmutableKdTree, SquaredEuclidean};
        let z: &[f64] = $z;
        let pts: Vec<[f64; $K]> = z
            .chunks_exact($K)
            .map(|c| <[f64; $K]>::try_from(c).expect("chunk of K"))
            .collect();
        match ImmutableKdTree::<f64, $K>::new_from_slice(&pts) {
            Ok(tree) => Some(
                $centres
                    .par_iter()
                    .map(|&c: &usize| {
                        let p = &pts[c];
                        let first = tree
                            .query(p)
                            .nearest_n::<SquaredEuclidean<f64>>(
                                std::num::NonZeroUsize::new($k).expect("k >= 1"),
                            )
                            .execute();
                        let radius = first.iter().fold(0.0f64, |a, r| a.max(r.distance));
                        // Gather every point tied at the boundary, then order canonically.
                        let all = tree
                            .query(p)
                            .within::<SquaredEuclidean<f64>>(radius)
                            .execute();
                        let v: Vec<(f64, usize)> =
                            all.iter().map(|r| (r.distance, r.item as usize)).collect();
                        canonical(v, $k)
                    })
                    .collect::<Vec<Vec<usize>>>(),
            ),
            Err(_) => None,
        }
    }};
}

/// The `k` nearest regressors (the centre included) of each centre, canonical tie-breaking.
fn neighbourhoods(z: &[f64], m: usize, centres: &[usize], k: usize) -> Vec<Vec<usize>> {
    let t = z.len() / m;
    let tree = if t > u32::MAX as usize {
        None
    } else {
        match m {
            1 => knn_kiddo!(1, z, centres, k),
            2 => knn_kiddo!(2, z, centres, k),
            3 => knn_kiddo!(3, z, centres, k),
            4 => knn_kiddo!(4, z, centres, k),
            5 => knn_kiddo!(5, z, centres, k),
            6 => knn_kiddo!(6, z, centres, k),
            7 => knn_kiddo!(7, z, centres, k),
            8 => knn_kiddo!(8, z, centres, k),
            _ => None,
        }
    };
    tree.unwrap_or_else(|| knn_brute(z, m, centres, k))
}

/// Exposes the neighbour search for tests (k-d tree vs brute force).
#[doc(hidden)]
pub fn __neighbourhoods(
    regressors: ArrayView2<f64>,
    centres: &[usize],
    k: usize,
    brute: bool,
) -> Vec<Vec<usize>> {
    let m = regressors.ncols();
    let z = standardize(regressors);
    if brute {
        knn_brute(&z, m, centres, k)
    } else {
        neighbourhoods(&z, m, centres, k)
    }
}

/// Rank-revealing least squares on one neighbourhood. Returns theta row-major `(m+1) x q` and
/// the numerical rank (counting the affine term).
fn local_fit(
    r: ArrayView2<f64>,
    y: ArrayView2<f64>,
    scale: &[f64],
    hood: &[usize],
    tol: f64,
) -> (Vec<f64>, usize) {
    let m = r.ncols();
    let q = y.ncols();
    let n = hood.len();
    let mut rbar = vec![0.0; m];
    let mut ybar = vec![0.0; q];
    for &i in hood {
        for j in 0..m {
            rbar[j] += r[[i, j]];
        }
        for j in 0..q {
            ybar[j] += y[[i, j]];
        }
    }
    rbar.iter_mut().for_each(|v| *v /= n as f64);
    ybar.iter_mut().for_each(|v| *v /= n as f64);
    let x = Mat::<f64>::from_fn(n, m, |a, j| (r[[hood[a], j]] - rbar[j]) / scale[j]);
    let (a, rank) = truncated_lstsq(&x, |a, j| y[[hood[a], j]] - ybar[j], q, tol);
    // Back to user coordinates: theta_j = a_j / s_j, affine = ybar - sum_j theta_j rbar_j.
    let mut theta = vec![0.0; (m + 1) * q];
    for j in 0..q {
        let mut off = ybar[j];
        for i in 0..m {
            let th = a[i * q + j] / scale[i];
            theta[i * q + j] = th;
            off -= th * rbar[i];
        }
        theta[m * q + j] = off;
    }
    if theta.iter().any(|v| !v.is_finite()) {
        // Cannot happen for finite data and a finite SVD; keep the promise anyway.
        theta.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..q {
            theta[m * q + j] = ybar[j];
        }
        return (theta, 1);
    }
    (theta, rank + 1)
}

/// Minimum-norm solution of `min ||X a - B||` with singular values below `tol * s_max` dropped,
/// computed sequentially (deterministic). Returns `a` row-major `m x q` and the rank.
/// On an SVD failure (not expected for finite data) returns zero and rank 0.
pub(crate) fn truncated_lstsq(
    x: &Mat<f64>,
    b: impl Fn(usize, usize) -> f64,
    q: usize,
    tol: f64,
) -> (Vec<f64>, usize) {
    let (n, m) = (x.nrows(), x.ncols());
    let size = n.min(m);
    let mut s = faer::diag::Diag::<f64>::zeros(size);
    let mut u = Mat::<f64>::zeros(n, size);
    let mut v = Mat::<f64>::zeros(m, size);
    let mut buf = MemBuffer::new(svd_scratch::<f64>(
        n,
        m,
        ComputeSvdVectors::Thin,
        ComputeSvdVectors::Thin,
        Par::Seq,
        Default::default(),
    ));
    let ok = svd(
        x.as_ref(),
        s.as_mut(),
        Some(u.as_mut()),
        Some(v.as_mut()),
        Par::Seq,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .is_ok();
    let mut a = vec![0.0; m * q];
    if !ok {
        return (a, 0);
    }
    let sv = s.column_vector();
    let smax = (0..size).fold(0.0f64, |acc, i| acc.max(sv[i]));
    if smax.is_nan() || smax <= 0.0 || !smax.is_finite() {
        return (a, 0);
    }
    let mut rank = 0;
    for i in 0..size {
        let si = sv[i];
        if si.is_nan() || si <= tol * smax || si <= f64::MIN_POSITIVE {
            continue;
        }
        rank += 1;
        for j in 0..q {
            let mut c = 0.0;
            for row in 0..n {
                c += u[(row, i)] * b(row, j);
            }
            let c = c / si;
            for col in 0..m {
                a[col * q + j] += v[(col, i)] * c;
            }
        }
    }
    (a, rank)
}

/// Settings of the candidates fitted on the observations the selection serves worst
/// ([`WorstServed`], used by [`crate::arx::identify`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorstServedConfig {
    /// Rounds of generation (default 0 = off; 5 is the measured setting): each round, under the
    /// current selection, local fits on the nearest neighbours among the badly served
    /// observations. Off by default: it recovers thin regions at the true `s`, but on the
    /// structure benchmark the path then chose a too large `s` on more sets than it mended
    /// (`docs/structure.md`).
    pub rounds: usize,
    /// An observation is badly served when its loss under the current selection exceeds
    /// `factor` times the median loss (default 20: for Gaussian residuals of the selected
    /// submodels about a 3.0-sigma residual, so about 0.3 % of the well-served observations).
    pub factor: f64,
    /// Most candidates entering per round (default 50; >= 1).
    pub per_round: usize,
}

impl Default for WorstServedConfig {
    fn default() -> Self {
        Self {
            rounds: 0,
            factor: 20.0,
            per_round: 50,
        }
    }
}

impl WorstServedConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), IdentError> {
        if !(self.factor.is_finite() && self.factor >= 1.0) {
            return Err(IdentError::InvalidSetting {
                name: "worst_served.factor",
                reason: format!("must be finite and >= 1, got {}", self.factor),
            });
        }
        if self.per_round == 0 {
            return Err(IdentError::InvalidSetting {
                name: "worst_served.per_round",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// A [`pwa_select::CandidateGenerator`] of local fits among the observations the current
/// selection serves worst.
///
/// A region too thin for the `c` nearest neighbours of any of its regressors (in the whole
/// regressor space) to lie inside it gets no candidate from [`fit_candidates`]: every
/// neighbourhood straddles its boundary. Its observations are then badly served by every
/// selection. Asked under the current selection, this generator takes the observations whose
/// loss exceeds [`WorstServedConfig::factor`] times the median loss, and around each of them
/// fits the `c + 1` nearest regressors *among those observations* (the same standardization,
/// neighbour search and rank-revealing local fit as [`fit_candidates`]); the fits whose gain
/// under the LP's duals exceeds the entering threshold are returned (largest gain first), each
/// neighbourhood at most once. It makes no promise about the candidates it did not return
/// ([`pwa_select::CandidateGenerator::omitted_gain_bound`] is `None`): the certificate of the
/// selection covers the candidates present (those of [`fit_candidates`] and the generated).
pub struct WorstServed<'a> {
    regressors: ArrayView2<'a, f64>,
    targets: ArrayView2<'a, f64>,
    kind: crate::loss::LossKind,
    z: Vec<f64>,
    scale: Vec<f64>,
    neighbours: usize,
    tol: f64,
    factor: f64,
    seen: std::collections::HashSet<Vec<usize>>,
    /// The generated candidates' parameters, row-major `(m + 1) x q` each, in the order
    /// returned.
    pub thetas: Vec<Vec<f64>>,
    /// The centre (observation index) of each generated candidate.
    pub centres: Vec<usize>,
    /// The numerical rank of each generated candidate's fit.
    pub ranks: Vec<usize>,
}

impl<'a> WorstServed<'a> {
    /// A generator on `regressors` (`T x m`) and `targets` (`T x q`) with the neighbour count
    /// and rank tolerance of `config`, and the loss `kind` of the selection. Errors as
    /// [`fit_candidates`] (the data and the candidate settings are checked).
    pub fn new(
        regressors: ArrayView2<'a, f64>,
        targets: ArrayView2<'a, f64>,
        config: &CandidateConfig,
        worst: &WorstServedConfig,
        kind: crate::loss::LossKind,
    ) -> Result<Self, IdentError> {
        let (t, m) = regressors.dim();
        if targets.nrows() != t {
            return Err(IdentError::Shape {
                what: "targets",
                reason: format!("{} rows, the regressors have {t}", targets.nrows()),
            });
        }
        check_finite("regressors", regressors)?;
        check_finite("targets", targets)?;
        config.validate(t, m)?;
        worst.validate()?;
        Ok(Self {
            regressors,
            targets,
            kind,
            z: standardize(regressors),
            scale: column_scales(regressors),
            neighbours: config.neighbours_for(m),
            tol: config.rank_tolerance,
            factor: worst.factor,
            seen: std::collections::HashSet::new(),
            thetas: Vec::new(),
            centres: Vec::new(),
            ranks: Vec::new(),
        })
    }

    /// The observations served worst: loss above `factor` times the median (and above a
    /// rounding floor).
    fn badly_served(&self, served: &[f64]) -> Vec<usize> {
        let mut sorted: Vec<f64> = served.iter().copied().filter(|v| v.is_finite()).collect();
        if sorted.is_empty() {
            return Vec::new();
        }
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let top = sorted[sorted.len() - 1];
        let cut = (self.factor * median)
            .max(1e-12 * top)
            .max(f64::MIN_POSITIVE);
        (0..served.len())
            .filter(|&i| served[i].is_nan() || served[i] > cut)
            .collect()
    }

    /// Loss row of `theta` (row-major `(m + 1) x q`) over every observation.
    fn loss_row(&self, theta: &[f64]) -> Vec<f64> {
        let (m, q) = (self.regressors.ncols(), self.targets.ncols());
        let th = ArrayView2::from_shape((m + 1, q), theta).expect("theta of (m + 1) x q");
        (0..self.regressors.nrows())
            .map(|i| {
                crate::loss::observation_loss(
                    th,
                    self.regressors.row(i),
                    self.targets.row(i),
                    self.kind,
                )
            })
            .collect()
    }
}

impl pwa_select::CandidateGenerator for WorstServed<'_> {
    fn generate(
        &mut self,
        request: &pwa_select::GenerationRequest<'_>,
        out: &mut Vec<f64>,
    ) -> usize {
        let m = self.regressors.ncols();
        let bad = self.badly_served(request.served_cost);
        let k = self.neighbours + 1;
        if bad.len() < k || request.max_new == 0 {
            return 0;
        }
        let zb: Vec<f64> = bad
            .iter()
            .flat_map(|&i| self.z[i * m..(i + 1) * m].iter().copied())
            .collect();
        let local: Vec<usize> = (0..bad.len()).collect();
        let hoods: Vec<Vec<usize>> = neighbourhoods(&zb, m, &local, k)
            .into_iter()
            .map(|h| h.into_iter().map(|j| bad[j]).collect())
            .collect();
        // (gain, centre, theta, rank, loss row, key) of each new neighbourhood that would enter.
        type Found = (f64, usize, Vec<f64>, usize, Vec<f64>, Vec<usize>);
        let mut keys = std::collections::HashSet::new();
        let fresh: Vec<(usize, Vec<usize>, Vec<usize>)> = hoods
            .into_iter()
            .enumerate()
            .filter_map(|(c, hood)| {
                let mut key = hood.clone();
                key.sort_unstable();
                (!self.seen.contains(&key) && keys.insert(key.clone()))
                    .then_some((bad[c], hood, key))
            })
            .collect();
        let this = &*self;
        let mut found: Vec<Found> = fresh
            .into_par_iter()
            .filter_map(|(centre, hood, key)| {
                let (theta, rank) =
                    local_fit(this.regressors, this.targets, &this.scale, &hood, this.tol);
                let row = this.loss_row(&theta);
                let gain: f64 = row
                    .iter()
                    .zip(request.duals)
                    .map(|(l, v)| (v - l).max(0.0))
                    .sum();
                (gain.is_finite() && gain > request.threshold * (1.0 + 1e-9) + 1e-300)
                    .then_some((gain, centre, theta, rank, row, key))
            })
            .collect();
        found.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        found.truncate(request.max_new);
        let n = found.len();
        for (_, centre, theta, rank, row, key) in found {
            out.extend_from_slice(&row);
            self.thetas.push(theta);
            self.centres.push(centre);
            self.ranks.push(rank);
            self.seen.insert(key);
        }
        n
    }

    fn omitted_gain_bound(&mut self, _duals: &[f64]) -> Option<f64> {
        None
    }
}
