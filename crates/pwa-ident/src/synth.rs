//! Seeded generators of piecewise-affine systems and their data, for tests and benchmarks.
//!
//! Every generator is a pure function of its spec and seed (ChaCha8), so a data set can be
//! regenerated anywhere. Each returns a training and a separate test split of the same system
//! with the ground-truth mode of every sample, and the true model, so that identification can
//! be scored on data it was not fitted on (`cargo xtask bench-ident`, `docs/subspace.md`).
//!
//! * [`ss_system`] / [`ss_data`]: state-space PWA systems with n = 2 states and one input,
//!   2 or 3 modes, an oblique state-dependent switch (a line through the origin at a random
//!   angle; three sectors for 3 modes), measured in full (q = n = 2, C invertible) or through
//!   one output (q = 1 < n, C shared, D differing by mode), optionally with a reset of the state
//!   at every switch, measurement noise as a fraction of each output's range.
//! * [`arx_data`]: PWARX systems with 3 modes and regressor `[y(t-1); u(t-1)]`, regions by
//!   `y(t-1)` thresholds or by sectors of the regressor plane, equation error of a given
//!   standard deviation, optionally gross output outliers in the training split only.
//! * [`shared_submodel_data`]: three regions of a static input, two distinct submodels (the
//!   outer regions share one).
//!
//! ```
//! use pwa_ident::synth::{SsSpec, ss_data};
//! let spec = SsSpec { trials: 2, samples: 100, ..SsSpec::default() };
//! let set = ss_data(&spec, 7).unwrap();
//! assert_eq!(set.train.n_samples(), 200);
//! assert_eq!(set.truth.n_modes(), 2);
//! // The true modes come with the data.
//! assert!(set.train.has_modes() && set.test.has_modes());
//! ```

use std::f64::consts::{PI, TAU};

use ndarray::{Array1, Array2, array};
use pwa_core::{
    Dataset, Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel, Trial,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::IdentError;

/// The input signal of each trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// Sum of 4 sinusoids with random frequencies in [0.01, 0.25] cycles per sample and random
    /// phases, plus 20 % white noise; unit standard deviation.
    Multisine,
    /// One sinusoid of random frequency in [0.02, 0.08] cycles per sample, perturbed by 30 %
    /// white noise.
    PerturbedSine,
}

/// What [`ss_data`] generates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SsSpec {
    /// Number of modes: 2 (two half-planes) or 3 (three sectors). Default 2.
    pub modes: usize,
    /// Outputs q: 2 (= n, an invertible C per system) or 1 (< n; C shared). Default 2.
    pub outputs: usize,
    /// Feedthrough D differs by mode (default `true`); otherwise one D for all modes.
    pub feedthrough_differs: bool,
    /// Measurement-noise standard deviation of each output, as a fraction of that output's range
    /// (max - min of the noise-free output over the training split). Default 0.01.
    pub noise: f64,
    /// Trials in each split (default 40).
    pub trials: usize,
    /// Samples per trial (default 200).
    pub samples: usize,
    /// Input signal (default [`InputKind::Multisine`]).
    pub input: InputKind,
    /// State reset at every switch (default `None`): when the state leaves the region of its
    /// mode, `x(t+1)` is scaled by this factor towards the origin (which lies on every region
    /// boundary), like a velocity reset at an impact. The step whose interval contains the
    /// switch then follows neither mode's dynamics.
    pub reset: Option<f64>,
}

impl Default for SsSpec {
    fn default() -> Self {
        Self {
            modes: 2,
            outputs: 2,
            feedthrough_differs: true,
            noise: 0.01,
            trials: 40,
            samples: 200,
            input: InputKind::Multisine,
            reset: None,
        }
    }
}

impl SsSpec {
    fn validate(&self) -> Result<(), IdentError> {
        let bad = |name, reason: &str| {
            Err(IdentError::InvalidSetting {
                name,
                reason: reason.into(),
            })
        };
        if !(2..=3).contains(&self.modes) {
            return bad("modes", "the generator makes 2 or 3 modes");
        }
        if !(1..=2).contains(&self.outputs) {
            return bad("outputs", "the generator makes 1 or 2 outputs");
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return bad("noise", "must be finite and >= 0");
        }
        if self.trials == 0 || self.samples < 2 {
            return bad("trials", "need at least 1 trial of at least 2 samples");
        }
        if let Some(r) = self.reset
            && !(r.is_finite() && r > 0.0 && r <= 1.0)
        {
            return bad("reset", "the reset factor must be in (0, 1]");
        }
        Ok(())
    }
}

/// A generated state-space data set: two splits of one system, with the truth.
#[derive(Debug, Clone)]
pub struct SsDataSet {
    /// Training split (true modes attached).
    pub train: Dataset,
    /// Test split: other trials of the same system (true modes attached).
    pub test: Dataset,
    /// The true model (state-only partition). With a reset, the steps whose interval contains a
    /// switch are not produced by it.
    pub truth: PwaStateSpaceModel,
    /// Noise-free states of every trial of the test split (T x n each).
    pub test_states: Vec<Array2<f64>>,
    /// Measurement-noise standard deviation of each output.
    pub noise_std: Vec<f64>,
}

fn rotation(r: f64, th: f64) -> Array2<f64> {
    array![[r * th.cos(), -r * th.sin()], [r * th.sin(), r * th.cos()]]
}

/// A random state-space PWA system as [`ss_data`] uses it (n = 2, p = 1, state-only partition).
///
/// Mode i rotates counter-clockwise about a centre on the boundary where trajectories leave its
/// region, so that they keep switching: 2 modes as in `fixtures/ss` (one slowly expanding, one
/// contracting) in a frame turned by a random angle; 3 modes in three 120-degree sectors.
/// Draws whose noise-free runs grow without bound or do not visit every mode at least 15 % of
/// the time are redrawn (deterministically from the same stream).
pub fn ss_system(spec: &SsSpec, seed: u64) -> Result<PwaStateSpaceModel, IdentError> {
    spec.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0);
    for _ in 0..200 {
        let sys = draw_system(spec, &mut rng)?;
        let mut prng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        if pilot_ok(&sys, spec, &mut prng) {
            return Ok(sys);
        }
    }
    Err(IdentError::Unidentifiable {
        reason: format!("no acceptable system drawn for seed {seed}"),
    })
}

fn draw_system(spec: &SsSpec, rng: &mut ChaCha8Rng) -> Result<PwaStateSpaceModel, IdentError> {
    let s = spec.modes;
    let phi = rng.random_range(0.0..TAU);
    let q = spec.outputs;
    // Region i = argmax w_i . x (boundaries through the origin).
    let (weights, exits): (Array2<f64>, Vec<f64>) = if s == 2 {
        // Region 0: nu . x >= 0, nu = (cos phi, sin phi); exits at +-tau.
        let w = array![[phi.cos(), phi.sin()], [-phi.cos(), -phi.sin()]];
        (w, vec![phi + PI / 2.0, phi - PI / 2.0])
    } else {
        // Sector i spans angles [phi + 2 pi i / 3, phi + 2 pi (i + 1) / 3].
        let w = Array2::from_shape_fn((3, 2), |(i, k)| {
            let a = phi + TAU * i as f64 / 3.0 + PI / 3.0;
            if k == 0 { a.cos() } else { a.sin() }
        });
        let exits = (0..3).map(|i| phi + TAU * (i + 1) as f64 / 3.0).collect();
        (w, exits)
    };
    let partition = Partition::new(weights, Array1::zeros(s))?;
    let (psi, s1, s2) = (
        rng.random_range(0.0..TAU),
        rng.random_range(0.5..2.0),
        rng.random_range(0.5..2.0),
    );
    let c = if q == 2 {
        rotation(1.0, psi).dot(&Array2::from_diag(&array![s1, s2]))
    } else {
        array![[s1 * psi.cos(), s1 * psi.sin()]]
    };
    let h = Array1::from_shape_fn(q, |_| rng.random_range(-1.0..1.0));
    let d_shared = Array2::from_shape_fn((q, 1), |_| rng.random_range(-0.5..0.5));
    let mut subs = Vec::with_capacity(s);
    for i in 0..s {
        // Alternate expanding and contracting modes; 3 modes: two contracting.
        let (rho, th) = if i == 0 {
            (rng.random_range(1.0..1.02), rng.random_range(0.08..0.14))
        } else {
            (rng.random_range(0.94..0.98), rng.random_range(0.12..0.2))
        };
        let delta = rng.random_range(0.2..0.4);
        let centre = array![delta * exits[i].cos(), delta * exits[i].sin()];
        let a = rotation(rho, th);
        let g = (Array2::<f64>::eye(2) - &a).dot(&centre);
        let b = Array2::from_shape_fn((2, 1), |_| rng.random_range(-0.15..0.15));
        let d = if spec.feedthrough_differs {
            Array2::from_shape_fn((q, 1), |_| rng.random_range(-1.0..1.0))
        } else {
            d_shared.clone()
        };
        subs.push(StateSpaceSubmodel::new(a, b, c.clone(), d, g, h.clone())?);
    }
    Ok(PwaStateSpaceModel::new(
        subs,
        partition,
        PartitionDomain::StateOnly,
    )?)
}

fn input_signal(kind: InputKind, t_len: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    match kind {
        InputKind::Multisine => {
            let comps: Vec<(f64, f64)> = (0..4)
                .map(|_| (rng.random_range(0.01..0.25), rng.random_range(0.0..TAU)))
                .collect();
            (0..t_len)
                .map(|t| {
                    let s: f64 = comps
                        .iter()
                        .map(|(f, ph)| (TAU * f * t as f64 + ph).sin())
                        .sum::<f64>();
                    let e: f64 = StandardNormal.sample(rng);
                    s / 2.0f64.sqrt() * 0.98 + 0.2 * e
                })
                .collect()
        }
        InputKind::PerturbedSine => {
            let f = rng.random_range(0.02..0.08);
            let ph = rng.random_range(0.0..TAU);
            (0..t_len)
                .map(|t| {
                    let e: f64 = StandardNormal.sample(rng);
                    1.4 * (TAU * f * t as f64 + ph).sin() + 0.3 * e
                })
                .collect()
        }
    }
}

/// One noise-free trial: states (T x n), outputs (T x q), modes, from x0 under u.
fn run_trial(
    sys: &PwaStateSpaceModel,
    x0: Array1<f64>,
    u: &[f64],
    reset: Option<f64>,
) -> (Array2<f64>, Array2<f64>, Vec<usize>) {
    let t_len = u.len();
    let (n, q) = (sys.n_states(), sys.n_outputs());
    let mut xs = Array2::zeros((t_len, n));
    let mut ys = Array2::zeros((t_len, q));
    let mut modes = Vec::with_capacity(t_len);
    let mut x = x0;
    for t in 0..t_len {
        let ut = array![u[t]];
        let (i, mut next, y) = sys.step(x.view(), ut.view());
        xs.row_mut(t).assign(&x);
        ys.row_mut(t).assign(&y);
        modes.push(i);
        if let Some(r) = reset
            && sys.mode(next.view(), ut.view()) != i
        {
            next *= r;
        }
        x = next;
    }
    (xs, ys, modes)
}

fn initial_state(rng: &mut ChaCha8Rng) -> Array1<f64> {
    let r = rng.random_range(1.0..3.0);
    let a = rng.random_range(0.0..TAU);
    array![r * a.cos(), r * a.sin()]
}

fn pilot_ok(sys: &PwaStateSpaceModel, spec: &SsSpec, rng: &mut ChaCha8Rng) -> bool {
    let mut counts = vec![0usize; sys.n_modes()];
    let mut switches = 0;
    let mut total = 0;
    for _ in 0..4 {
        let u = input_signal(spec.input, spec.samples.max(200), rng);
        let (xs, _, modes) = run_trial(sys, initial_state(rng), &u, spec.reset);
        if xs.iter().any(|v| !v.is_finite() || v.abs() > 30.0) {
            return false;
        }
        for (t, &m) in modes.iter().enumerate() {
            counts[m] += 1;
            total += 1;
            if t > 0 && modes[t - 1] != m {
                switches += 1;
            }
        }
    }
    counts.iter().all(|&c| c as f64 >= 0.15 * total as f64) && switches >= 16
}

/// The state-space data set of `spec` for `seed`: the system of [`ss_system`], `trials`
/// trials per split from random initial states (radius 1 to 3), inputs of `spec.input`, and
/// Gaussian measurement noise (the same standard deviation in both splits). The true mode of
/// sample t is the mode that maps x(t) to x(t+1).
pub fn ss_data(spec: &SsSpec, seed: u64) -> Result<SsDataSet, IdentError> {
    let truth = ss_system(spec, seed)?;
    let q = truth.n_outputs();
    let mut splits = Vec::new();
    for split in 0..2u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1 + split);
        let mut trials = Vec::new();
        for _ in 0..spec.trials {
            let u = input_signal(spec.input, spec.samples, &mut rng);
            let (xs, ys, modes) = run_trial(&truth, initial_state(&mut rng), &u, spec.reset);
            trials.push((u, xs, ys, modes));
        }
        splits.push(trials);
    }
    // Noise level from the clean training outputs' ranges.
    let noise_std: Vec<f64> = (0..q)
        .map(|r| {
            let (lo, hi) = splits[0]
                .iter()
                .flat_map(|t| t.2.column(r).to_vec())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            spec.noise * (hi - lo)
        })
        .collect();
    let mut out = Vec::new();
    let mut test_states = Vec::new();
    for (split, trials) in splits.into_iter().enumerate() {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(10 + split as u64);
        let mut ts = Vec::new();
        for (u, xs, ys, modes) in trials {
            let t_len = u.len();
            let y = Array2::from_shape_fn((t_len, q), |(t, r)| {
                let e: f64 = StandardNormal.sample(&mut rng);
                ys[(t, r)] + noise_std[r] * e
            });
            let u = Array2::from_shape_vec((t_len, 1), u).expect("shape");
            ts.push(Trial::new(u, y, 1.0, Some(modes))?);
            if split == 1 {
                test_states.push(xs);
            }
        }
        out.push(Dataset::new(ts)?);
    }
    let test = out.pop().expect("two splits");
    let train = out.pop().expect("two splits");
    Ok(SsDataSet {
        train,
        test,
        truth,
        test_states,
        noise_std,
    })
}

/// The regions of a PWARX data set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArxRegions {
    /// Regions by `y(t-1)` alone, thresholds near -0.5 and 0.5 (as `fixtures/pwarx/pwarx_1d`).
    Thresholds,
    /// Three sectors of the `(y(t-1), u(t-1))` plane (as `fixtures/pwarx/pwarx_2d`).
    Sectors,
}

/// What [`arx_data`] generates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArxSpec {
    /// The regions (default [`ArxRegions::Sectors`]).
    pub regions: ArxRegions,
    /// Standard deviation of the Gaussian equation error as a fraction of the standard
    /// deviation of the noise-free output (default 0.1, i.e. 20 dB SNR; the fixtures use
    /// 1 / sqrt(1000), 30 dB).
    pub noise: f64,
    /// Trials per split (default 6).
    pub trials: usize,
    /// Samples per trial (default 100).
    pub samples: usize,
    /// Share of the training outputs replaced by gross outliers `y + s U(6, 12) std(y)`
    /// (random sign s; default 0). The test split is always clean.
    pub outlier_fraction: f64,
}

impl Default for ArxSpec {
    fn default() -> Self {
        Self {
            regions: ArxRegions::Sectors,
            noise: 0.1,
            trials: 6,
            samples: 100,
            outlier_fraction: 0.0,
        }
    }
}

/// A generated PWARX data set (regressor `na = 1, nb = 0, nk = 1`: `r(t) = [y(t-1); u(t-1)]`;
/// [`shared_submodel_set`]'s is `r(t) = [u(t)]`).
#[derive(Debug, Clone)]
pub struct ArxDataSet {
    /// Training split (true modes attached; with outliers if asked).
    pub train: Dataset,
    /// Clean test split.
    pub test: Dataset,
    /// True `theta_i` ((m + 1) x q = 3 x 1, affine last) of each mode.
    pub thetas: Vec<Array2<f64>>,
    /// The true partition of the regressor plane.
    pub partition: Partition,
    /// Per training trial, per sample: whether its output was replaced by an outlier.
    pub outliers: Vec<Vec<bool>>,
    /// Standard deviation of the equation error.
    pub noise_std: f64,
}

/// The PWARX data set of `spec` for `seed`: the fixtures' systems with every parameter moved by
/// up to 0.05 (a different system per seed), inputs uniform on [-1, 1]. The true mode of
/// sample t is the region of its (noise-free-input, measured-past-output) regressor; at t = 0
/// it is the region of (0, 0).
pub fn arx_data(spec: &ArxSpec, seed: u64) -> Result<ArxDataSet, IdentError> {
    if !(spec.noise.is_finite() && spec.noise >= 0.0) {
        return Err(IdentError::InvalidSetting {
            name: "noise",
            reason: "must be finite and >= 0".into(),
        });
    }
    if !(0.0..0.5).contains(&spec.outlier_fraction) || spec.trials == 0 || spec.samples < 2 {
        return Err(IdentError::InvalidSetting {
            name: "outlier_fraction",
            reason: "need 0 <= outlier_fraction < 0.5, trials >= 1, samples >= 2".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (theta0, w, b): ([[f64; 3]; 3], [[f64; 2]; 3], [f64; 3]) = match spec.regions {
        ArxRegions::Thresholds => (
            [[0.5, 1.0, 0.5], [-0.6, 0.8, 0.0], [0.4, -1.0, -0.4]],
            [[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]],
            [-0.5, 0.0, -0.5],
        ),
        ArxRegions::Sectors => (
            [[0.5, 0.6, -0.4], [0.4, 0.8, 0.4], [-0.5, 0.5, 0.0]],
            [[1.0, 0.5], [-1.0, 0.5], [0.0, -1.0]],
            [0.0, 0.0, 0.0],
        ),
    };
    let mut jitter = || rng.random_range(-0.05..0.05);
    let thetas: Vec<Array2<f64>> = theta0
        .iter()
        .map(|th| Array2::from_shape_fn((3, 1), |(k, _)| th[k] + jitter()))
        .collect();
    let weights = Array2::from_shape_fn((3, 2), |(i, k)| w[i][k] + jitter());
    let biases = Array1::from_shape_fn(3, |i| b[i] + 0.5 * jitter());
    let partition = Partition::new(weights, biases)?;
    let simulate = |stream: u64, sigma: f64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let mut trials = Vec::new();
        for _ in 0..spec.trials {
            let t_len = spec.samples;
            let mut u = Array2::zeros((t_len, 1));
            let mut y = Array2::zeros((t_len, 1));
            let mut modes = Vec::with_capacity(t_len);
            u[(0, 0)] = rng.random_range(-1.0..1.0);
            modes.push(partition.region(array![0.0, 0.0].view()));
            for t in 1..t_len {
                let r = array![y[(t - 1, 0)], u[(t - 1, 0)]];
                let i = partition.region(r.view());
                let th = &thetas[i];
                let e: f64 = StandardNormal.sample(&mut rng);
                y[(t, 0)] = th[(0, 0)] * r[0] + th[(1, 0)] * r[1] + th[(2, 0)] + sigma * e;
                u[(t, 0)] = rng.random_range(-1.0..1.0);
                modes.push(i);
            }
            trials.push((u, y, modes));
        }
        trials
    };
    let std_of = |trials: &[(Array2<f64>, Array2<f64>, Vec<usize>)]| {
        let all: Vec<f64> = trials.iter().flat_map(|t| t.1.iter().copied()).collect();
        let m = all.iter().sum::<f64>() / all.len() as f64;
        (all.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / all.len() as f64).sqrt()
    };
    // Noise level from a noise-free pilot run.
    let sigma = spec.noise * std_of(&simulate(0, 0.0));
    let mut splits = vec![simulate(1, sigma), simulate(2, sigma)];
    let mut flags = Vec::new();
    // Outliers in the training outputs only (measurement outliers: the system ran on the clean
    // outputs).
    let sd = std_of(&splits[0]);
    let mut orng = ChaCha8Rng::seed_from_u64(seed);
    orng.set_stream(9);
    for (u, y, _) in &mut splits[0] {
        let mut f = vec![false; u.nrows()];
        for t in 0..u.nrows() {
            if orng.random_bool(spec.outlier_fraction) {
                let sign = if orng.random_bool(0.5) { 1.0 } else { -1.0 };
                y[(t, 0)] += sign * orng.random_range(6.0..12.0) * sd;
                f[t] = true;
            }
        }
        flags.push(f);
    }
    let mut out = Vec::new();
    for trials in splits {
        let ts = trials
            .into_iter()
            .map(|(u, y, m)| Trial::new(u, y, 1.0, Some(m)))
            .collect::<Result<Vec<_>, _>>()?;
        out.push(Dataset::new(ts)?);
    }
    let test = out.pop().expect("two splits");
    let train = out.pop().expect("two splits");
    Ok(ArxDataSet {
        train,
        test,
        thetas,
        partition,
        outliers: flags,
        noise_std: sigma,
    })
}

/// The classic example of regions that share a submodel: static data `y(t) = f(u(t)) + e(t)`,
/// `u` uniform on [-3, 3], `e ~ N(0, noise^2)`, with `f(u) = u + 2` for `u < -1` (region 0),
/// `f(u) = -u` for `|u| <= 1` (region 1) and `f(u) = u + 2` again for `u > 1` (region 2): three
/// regions, two distinct submodels, and no convex region holds both outer pieces. The true
/// region of every sample is recorded. Regressor `r(t) = [u(t)]` (`na = nb = nk = 0`).
///
/// ```
/// let d = pwa_ident::synth::shared_submodel_data(2, 50, 0.05, 3).unwrap();
/// assert_eq!(d.n_samples(), 100);
/// ```
pub fn shared_submodel_data(
    trials: usize,
    samples: usize,
    noise: f64,
    seed: u64,
) -> Result<Dataset, IdentError> {
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(IdentError::InvalidSetting {
            name: "noise",
            reason: "must be finite and >= 0".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let trials = (0..trials)
        .map(|_| {
            let mut u = Array2::zeros((samples, 1));
            let mut y = Array2::zeros((samples, 1));
            let mut modes = Vec::with_capacity(samples);
            for t in 0..samples {
                let v: f64 = rng.random_range(-3.0..3.0);
                let (f, mode) = if v < -1.0 {
                    (v + 2.0, 0)
                } else if v <= 1.0 {
                    (-v, 1)
                } else {
                    (v + 2.0, 2)
                };
                u[[t, 0]] = v;
                let e: f64 = StandardNormal.sample(&mut rng);
                y[[t, 0]] = f + noise * e;
                modes.push(mode);
            }
            Trial::new(u, y, 1.0, Some(modes))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Dataset::new(trials)?)
}

/// [`shared_submodel_data`] as an [`ArxDataSet`]: training split from `2 seed`, test split from
/// `2 seed + 1`, the true `theta` of each of the three regions (`[1; 2]`, `[-1; 0]`, `[1; 2]`)
/// and the true partition (`u < -1`, `|u| <= 1`, `u > 1`).
pub fn shared_submodel_set(
    trials: usize,
    samples: usize,
    noise: f64,
    seed: u64,
) -> Result<ArxDataSet, IdentError> {
    let train = shared_submodel_data(trials, samples, noise, seed.wrapping_mul(2))?;
    let test = shared_submodel_data(trials, samples, noise, seed.wrapping_mul(2) | 1)?;
    // argmax of (-2u - 2, 0, 2u - 2), in the gauge sum w = sum b = 0.
    let partition = Partition::new(
        array![[-2.0], [0.0], [2.0]],
        array![-2.0 / 3.0, 4.0 / 3.0, -2.0 / 3.0],
    )?;
    Ok(ArxDataSet {
        outliers: train
            .trials()
            .iter()
            .map(|t| vec![false; t.len()])
            .collect(),
        train,
        test,
        thetas: vec![
            array![[1.0], [2.0]],
            array![[-1.0], [0.0]],
            array![[1.0], [2.0]],
        ],
        partition,
        noise_std: noise,
    })
}
