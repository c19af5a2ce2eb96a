//! The vertical jumping robot of the paper's Section 4: the true hybrid model, seeded data
//! generation, and the identification (4.1) and control (4.2) experiments behind
//! `cargo xtask reproduce`.
//!
//! The robot is a mass on a leg spring with an actuator force u: in the air it falls freely,
//! on the ground the spring and a damper push it back up. See `docs/hopper.md` for the model,
//! the parameters and their sources, and the experiment design.
//!
//! The one hopper of the workspace: [`HopperParams`], [`true_system`] (mode [`GROUND`] = 0, the
//! paper's mode 1; [`AERIAL`] = 1, mode 2), its closed form ([`reference::closed_form`]).
//! Heights in mm, velocities in mm/s, forces in N. The path from parameters to data to a
//! simulation:
//!
//! ```
//! use hopper_model::{generate, true_system, DataConfig, HopperParams, AERIAL, GROUND};
//! use hopper_model::reference::closed_form;
//! use hybrid_sim::{ExactFlow, HybridSystem, Integrator, PiecewiseConstant, SimSettings, Start};
//! let p = HopperParams::default();
//! // The natural frequency is the paper's 11.2 Hz.
//! let f = (p.stiffness_n_per_m() / p.mass_kg).sqrt() / (2.0 * std::f64::consts::PI);
//! assert!((f - 11.2).abs() < 1e-12);
//! // Seeded data: trials sampled at 200 Hz with their true modes (a small set here).
//! let cfg = DataConfig { n_trials: 2, samples_per_trial: 60, ..DataConfig::default() };
//! let data = generate(&p, &cfg).unwrap();
//! assert_eq!(data.dataset.n_samples(), 120);
//! // The true system through the exact flow, against the closed form: a drop from 5 mm above
//! // the leg under the force 2 N, landing and taking off again.
//! let sys = true_system(&p).unwrap();
//! assert_eq!(sys.mode_name(GROUND), "ground");
//! let u = PiecewiseConstant::new(1, vec![0.0], vec![2.0]).unwrap();
//! let x0 = [p.rest_length_mm + 5.0, 0.0];
//! let exec = ExactFlow::new(SimSettings::default()).unwrap()
//!     .simulate(&sys, &u, &Start::new(AERIAL, 0.0, &x0), 0.3).unwrap();
//! let (events, mode, x) = closed_form(&p, AERIAL, x0, 0.0, 0.3, &[0.0], &[2.0]);
//! assert_eq!(exec.events.len(), events.len());
//! assert!((exec.events[0].t - events[0].t).abs() < 1e-12);
//! let (m, xe) = exec.final_state().unwrap();
//! assert!(m == mode && (xe[0] - x[0]).abs() < 1e-9);
//! ```

pub mod control;
/// The conversion lives in `hybrid-sim` (it is general); re-exported here for compatibility.
pub use hybrid_sim::convert;
pub mod data;
pub mod error;
pub mod experiment;
pub mod ident;
pub mod model;
pub mod reference;

pub use convert::{ConvertOptions, discrete_to_hybrid, discretize_zoh, hybrid_to_discrete};
pub use data::{DataConfig, DataStats, HopperData, NominalInput, TrialTruth, generate};
pub use error::{HopperError, Result};
pub use experiment::{
    NoProgress, Phase, Progress, ReproConfig, ReproOutput, ReproReport, reproduce,
};
pub use model::{AERIAL, GROUND, HopperParams, true_system};
