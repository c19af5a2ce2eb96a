//! Hybrid dynamical systems `H = (D, F, G, R)` (Definition 1 of the paper) and their executions
//! (Definition 3), with exact event location and exact flows for affine modes.
//!
//! - [`HybridSystem`]: modes with their own state dimension, vector fields with Jacobians, guards
//!   `g(x) >= 0` inside the domain that fire when `g` becomes negative, resets with Jacobians.
//!   Define one from closures with [`FnSystem::builder`], or as a piecewise-affine [`PwaHybrid`].
//! - [`InputSignal`]: parameterized inputs `u(t; theta)` ([`ConstantInput`], [`PiecewiseConstant`],
//!   [`PiecewiseLinear`], [`CubicSpline`]), shared with `hybrid-adjoint`.
//! - Integrators behind one interface, [`Integrator`]: `simulate_into(system, input, start,
//!   t_end, execution)`. [`Rk45`] (adaptive Dormand-Prince 5(4), dense output, event location on
//!   the interpolant) integrates any system; [`ExactFlow`] (matrix exponentials, crossings
//!   isolated on the exact solution) integrates a [`PwaHybrid`] with inputs polynomial between
//!   breakpoints. Both share one simulation loop: argument checks, transitions, Zeno and count
//!   limits, domain checks.
//! - [`Execution`]: segments with dense evaluation, [`Event`]s with what the costate needs
//!   (`x-`, `x+`, `F(x-)`, `F(x+)`, guard gradient, `DR`, saltation matrix), near-misses of
//!   guards ([`Graze`]), fixed-rate sampling.
//! - [`convert`]: an identified discrete-time `pwa_core::PwaStateSpaceModel` to a continuous-time
//!   [`PwaHybrid`] ([`discrete_to_hybrid`]) and back for one state basis ([`hybrid_to_discrete`]).
//! - Small dense algebra (matrix exponential, logarithm, Van Loan integrals) is `pwa_core::dense`.
//! - Failures are [`SimError`]s: tangency (Assumption 1), Zeno-like event storms, states outside
//!   every domain, non-finite values, bad settings.
//!
//! The same system, described once, through both integrators:
//!
//! ```
//! use hybrid_sim::{examples, ConstantInput, ExactFlow, Integrator, Rk45, SimSettings, Start};
//! // Ball dropped from 1 m, restitution 0.5: first impact at sqrt(2 / g).
//! let ball = examples::bouncing_ball(9.81, 0.5).unwrap();
//! let none = ConstantInput::new(vec![]);
//! let start = Start::new(0, 0.0, &[1.0, 0.0]);
//! let exact = ExactFlow::new(SimSettings::default()).unwrap()
//!     .simulate(&ball, &none, &start, 1.0).unwrap();
//! let rk = Rk45::new(SimSettings::with_tolerances(1e-10, 1e-12)).unwrap()
//!     .simulate(&ball, &none, &start, 1.0).unwrap();
//! let t1 = (2.0f64 / 9.81).sqrt();
//! assert!((exact.events[0].t - t1).abs() < 1e-14);
//! assert!((rk.events[0].t - t1).abs() < 1e-9);
//! assert_eq!(exact.events.len(), rk.events.len());
//! // Dense output: the state between events, x+ at an event time.
//! let (mode, x) = exact.state_at(0.5 * t1).unwrap();
//! assert_eq!(mode, 0);
//! assert!((x[0] - (1.0 - 0.5 * 9.81 * 0.25 * t1 * t1)).abs() < 1e-14);
//! ```

// Validation uses `!(x > 0.0)` on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod convert;
mod error;
mod events;
mod exact;
pub mod examples;
mod execution;
pub mod input;
mod integrator;
mod pwa;
mod rk;
mod settings;
mod system;
mod taylor;

pub use convert::{ConvertOptions, discrete_to_hybrid, discretize_zoh, hybrid_to_discrete};
pub use error::SimError;
pub use exact::{ExactFlow, MAX_INPUT_DEGREE, affine_flow_constant};
pub use execution::{Event, Execution, Graze, Samples, Segment, SimStats};
pub use input::{ConstantInput, CubicSpline, InputSignal, PiecewiseConstant, PiecewiseLinear};
pub use integrator::{Integrator, Start};
pub use pwa::{AffineMode, HyperplaneGuard, PwaHybrid};
pub use rk::Rk45;
pub use settings::SimSettings;
pub use system::{FnSystem, FnSystemBuilder, HybridSystem};
