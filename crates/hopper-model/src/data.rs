//! Seeded data generation: many trials of the true hopper under a sinusoidal actuator force,
//! sampled at 200 Hz with measurement noise and ground-truth modes.
//!
//! The nominal input of a trial is `u(t) = A sin(2 pi f t + phi)` held constant over each
//! sample period (zero-order hold at the sampling rate: the actuator command is updated with
//! every sample, as on a digitally controlled robot). Each trial starts at rest in the air at
//! a random height and is simulated exactly ([`hybrid_sim::ExactFlow`]).

use hybrid_sim::{
    ExactFlow, HybridSystem, Integrator, PiecewiseConstant, PwaHybrid, SimSettings, Start,
};
use ndarray::Array2;
use pwa_core::{Dataset, Trial};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{HopperError, Result, bad};
use crate::model::{AERIAL, GROUND, HopperParams, true_system};

/// How the data set is generated. Amplitudes are in units of the weight m g, frequencies in
/// units of the natural frequency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Seed of the ChaCha8 generator (default 1); trial k uses stream k.
    pub seed: u64,
    /// Number of trials (default 45).
    pub n_trials: usize,
    /// Samples per trial (default 180, i.e. 0.9 s; 45 x 180 = 8100 observations).
    pub samples_per_trial: usize,
    /// Sampling rate in Hz (default 200, the paper's).
    pub rate_hz: f64,
    /// Force amplitude range `[lo, hi]` in units of m g (default [1.1, 1.6]).
    pub amplitude_range: [f64; 2],
    /// Forcing frequency range `[lo, hi]` in units of the natural frequency (default [0.8, 1.2]).
    pub frequency_range: [f64; 2],
    /// Initial drop height range above the rest length, mm (default [1, 10]).
    pub drop_height_range_mm: [f64; 2],
    /// Standard deviation of the height measurement noise, mm (default 0.05).
    pub noise_height_mm: f64,
    /// Standard deviation of the velocity measurement noise, mm/s (default 5).
    pub noise_velocity_mm_s: f64,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            n_trials: 45,
            samples_per_trial: 180,
            rate_hz: 200.0,
            amplitude_range: [1.1, 1.6],
            frequency_range: [0.8, 1.2],
            drop_height_range_mm: [1.0, 10.0],
            noise_height_mm: 0.05,
            noise_velocity_mm_s: 5.0,
        }
    }
}

impl DataConfig {
    /// Checks every field (and that the largest force stays within the actuator limit).
    pub fn validate(&self, params: &HopperParams) -> Result<()> {
        if self.n_trials == 0 {
            return Err(bad("DataConfig::n_trials", 0.0, "must be >= 1"));
        }
        if self.samples_per_trial < 2 {
            return Err(bad(
                "DataConfig::samples_per_trial",
                self.samples_per_trial as f64,
                "must be >= 2",
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(bad(
                "DataConfig::rate_hz",
                self.rate_hz,
                "must be finite and > 0",
            ));
        }
        let range = |name, r: [f64; 2], min: f64| {
            if r[0].is_finite() && r[1].is_finite() && r[0] >= min && r[1] >= r[0] {
                Ok(())
            } else {
                Err(bad(
                    name,
                    r[0],
                    format!("need {min} <= lo <= hi, finite (got {r:?})"),
                ))
            }
        };
        range("DataConfig::amplitude_range", self.amplitude_range, 0.0)?;
        range("DataConfig::frequency_range", self.frequency_range, 1e-6)?;
        range(
            "DataConfig::drop_height_range_mm",
            self.drop_height_range_mm,
            1e-6,
        )?;
        if self.amplitude_range[1] * params.weight_n() > params.force_limit_n {
            return Err(bad(
                "DataConfig::amplitude_range",
                self.amplitude_range[1],
                format!(
                    "the largest nominal force {} N exceeds the actuator limit {} N",
                    self.amplitude_range[1] * params.weight_n(),
                    params.force_limit_n
                ),
            ));
        }
        for (name, v) in [
            ("DataConfig::noise_height_mm", self.noise_height_mm),
            ("DataConfig::noise_velocity_mm_s", self.noise_velocity_mm_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(name, v, "must be finite and >= 0"));
            }
        }
        Ok(())
    }

    /// Sample period 1 / rate in s.
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// The nominal actuator force of one trial, `u(t) = amplitude sin(2 pi frequency t + phase)`,
/// held over each sample period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalInput {
    /// Amplitude in N.
    pub amplitude_n: f64,
    /// Frequency in Hz.
    pub frequency_hz: f64,
    /// Phase in rad.
    pub phase_rad: f64,
}

impl NominalInput {
    /// The continuous sinusoid at time t.
    pub fn value(&self, t: f64) -> f64 {
        self.amplitude_n
            * (2.0 * std::f64::consts::PI * self.frequency_hz * t + self.phase_rad).sin()
    }

    /// Held values on `count` pieces of length `dt` starting at sample index `k0`: piece k is
    /// `value((k0 + k) dt)`.
    pub fn zoh_values(&self, k0: usize, dt: f64, count: usize) -> Vec<f64> {
        (0..count)
            .map(|k| self.value((k0 + k) as f64 * dt))
            .collect()
    }
}

/// What generated one trial, and its noise-free states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialTruth {
    /// The nominal input.
    pub input: NominalInput,
    /// Initial height (mm), at rest in the air.
    pub drop_height_mm: f64,
    /// Noise-free states `[h, hdot]` at the samples.
    pub states: Vec<[f64; 2]>,
    /// True mode at each sample ([`GROUND`] or [`AERIAL`]).
    pub modes: Vec<usize>,
    /// How many draws were rejected before this trial simulated without error.
    pub redraws: usize,
}

/// A generated data set with its ground truth.
#[derive(Debug, Clone)]
pub struct HopperData {
    /// The configuration used.
    pub config: DataConfig,
    /// The parameters used.
    pub params: HopperParams,
    /// Noisy measurements: u (T x 1, N), y (T x 2: h in mm, hdot in mm/s), modes.
    pub dataset: Dataset,
    /// Per-trial truth.
    pub truth: Vec<TrialTruth>,
}

/// Summary counts of a data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataStats {
    /// Trials.
    pub n_trials: usize,
    /// Observations in all.
    pub n_observations: usize,
    /// Observations in the ground mode.
    pub n_ground: usize,
    /// Observations in the aerial mode.
    pub n_aerial: usize,
    /// n_ground / n_observations.
    pub ground_share: f64,
    /// Draws rejected because the simulation failed (tangency, ...), over all trials.
    pub redraws: usize,
}

impl HopperData {
    /// Counts.
    pub fn stats(&self) -> DataStats {
        let n_ground = self
            .truth
            .iter()
            .map(|t| t.modes.iter().filter(|m| **m == GROUND).count())
            .sum();
        let n = self.dataset.n_samples();
        DataStats {
            n_trials: self.truth.len(),
            n_observations: n,
            n_ground,
            n_aerial: n - n_ground,
            ground_share: n_ground as f64 / n as f64,
            redraws: self.truth.iter().map(|t| t.redraws).sum(),
        }
    }
}

fn simulate_trial(
    sim: &mut ExactFlow,
    sys: &PwaHybrid,
    input: &NominalInput,
    h0: f64,
    cfg: &DataConfig,
) -> std::result::Result<(Vec<[f64; 2]>, Vec<usize>), hybrid_sim::SimError> {
    let (dt, t_len) = (cfg.dt(), cfg.samples_per_trial);
    let u = PiecewiseConstant::uniform(1, 0.0, dt, input.zoh_values(0, dt, t_len))?;
    let t_end = (t_len - 1) as f64 * dt;
    let exec = sim.simulate(sys, &u, &Start::new(AERIAL, 0.0, &[h0, 0.0]), t_end)?;
    let samples = exec.sample(cfg.rate_hz);
    if samples.t.len() != t_len {
        return Err(hybrid_sim::SimError::InvalidArgument(format!(
            "sampling gave {} samples, expected {t_len}",
            samples.t.len()
        )));
    }
    let states = samples.x.iter().map(|x| [x[0], x[1]]).collect();
    Ok((states, samples.mode))
}

/// Generates the data set (deterministic for a given config; parallel over trials, bit-for-bit
/// identical for any thread count since each trial has its own random stream).
pub fn generate(params: &HopperParams, cfg: &DataConfig) -> Result<HopperData> {
    params.validate()?;
    cfg.validate(params)?;
    let sys: PwaHybrid = true_system(params)?;
    debug_assert_eq!(sys.n_modes(), 2);
    let f0 = params.natural_frequency_hz;
    let w = params.weight_n();
    let l = params.rest_length_mm;
    let dt = cfg.dt();
    let trials: Vec<(Trial, TrialTruth)> = (0..cfg.n_trials)
        .into_par_iter()
        .map(|k| -> Result<(Trial, TrialTruth)> {
            let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
            rng.set_stream(k as u64);
            let mut sim = ExactFlow::new(SimSettings::default()).map_err(|e| HopperError::Sim {
                context: format!("trial {k}"),
                source: e,
            })?;
            let mut redraws = 0;
            let (input, h0, states, modes) = loop {
                let input = NominalInput {
                    amplitude_n: w * rng
                        .random_range(cfg.amplitude_range[0]..=cfg.amplitude_range[1]),
                    frequency_hz: f0
                        * rng.random_range(cfg.frequency_range[0]..=cfg.frequency_range[1]),
                    phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
                };
                let h0 =
                    l + rng.random_range(cfg.drop_height_range_mm[0]..=cfg.drop_height_range_mm[1]);
                match simulate_trial(&mut sim, &sys, &input, h0, cfg) {
                    Ok((s, m)) => break (input, h0, s, m),
                    Err(e) if redraws >= 20 => {
                        return Err(HopperError::Sim {
                            context: format!("trial {k} (after {redraws} redraws)"),
                            source: e,
                        });
                    }
                    Err(_) => redraws += 1,
                }
            };
            let t_len = cfg.samples_per_trial;
            let nh = Normal::new(0.0, cfg.noise_height_mm).expect("validated");
            let nv = Normal::new(0.0, cfg.noise_velocity_mm_s).expect("validated");
            let mut y = Array2::zeros((t_len, 2));
            for (t, x) in states.iter().enumerate() {
                y[[t, 0]] = x[0] + nh.sample(&mut rng);
                y[[t, 1]] = x[1] + nv.sample(&mut rng);
            }
            let u =
                Array2::from_shape_vec((t_len, 1), input.zoh_values(0, dt, t_len)).expect("shape");
            let trial = Trial::new(u, y, dt, Some(modes.clone()))?;
            Ok((
                trial,
                TrialTruth {
                    input,
                    drop_height_mm: h0,
                    states,
                    modes,
                    redraws,
                },
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let (tr, truth): (Vec<_>, Vec<_>) = trials.into_iter().unzip();
    Ok(HopperData {
        config: cfg.clone(),
        params: params.clone(),
        dataset: Dataset::new(tr)?,
        truth,
    })
}
