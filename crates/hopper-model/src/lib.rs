//! The vertical jumping robot of the paper's Section 4: the true hybrid model, seeded data
//! generation, and the identification (4.1) and control (4.2) experiments behind
//! `cargo xtask reproduce`.
//!
//! The robot is a mass on a leg spring with an actuator force u: in the air it falls freely,
//! on the ground the spring and a damper push it back up. See `docs/hopper.md` for the model,
//! the parameters and their sources, and the experiment design.
//!
//! ```
//! use hopper_model::{HopperParams, true_system, GROUND};
//! use hybrid_sim::HybridSystem;
//! let p = HopperParams::default();
//! let sys = true_system(&p).unwrap();
//! assert_eq!(sys.mode_name(GROUND), "ground");
//! // The natural frequency is the paper's 11.2 Hz.
//! let f = (p.stiffness_n_per_m() / p.mass_kg).sqrt() / (2.0 * std::f64::consts::PI);
//! assert!((f - 11.2).abs() < 1e-12);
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
