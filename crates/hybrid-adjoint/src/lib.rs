//! Gradients of costs through the mode transitions of hybrid systems, by a costate propagated
//! backward along a hybrid-sim execution, and optimal open-loop inputs by L-BFGS.
//!
//! It has no simulator and no system types of its own: it reads hybrid-sim's
//! `HybridSystem`s and `Execution`s (from either integrator), so one guard convention and one
//! execution type serve the whole workspace.
//!
//! The costate (a row vector) solves `d/dt lambda = -lambda D_x F` within each mode, starts
//! from `lambda(t_f) = dJ(x(t_f))`, and jumps at each transition through the saltation matrix
//! (`hybrid_sim::Event::costate_jump`). Input parameters theta accumulate
//! `int lambda D_u F du/dtheta dt`. See `docs/adjoint.md` for the derivation and conventions.
//!
//! - [`Adjoint::gradient`]: the one gradient entry point. Exact (matrix exponentials) where a
//!   mode is affine, Runge-Kutta on the dense output elsewhere; a final cost plus point costs
//!   at sample times; the gradient in the initial state, the input parameters and the system
//!   parameters ([`Gradient`]) from one call.
//! - [`minimize`] with [`Solver::Lbfgs`] (argmin, bounds by [`BoundMap`]) or
//!   [`Solver::LbfgsB`] (basin); ready problems [`ExtremizeFinal`] and [`Track`], generic over
//!   the system and the integrator.
//! - System parameters (Section 3.3): [`ParametricModel`] (e.g. [`AffineParams`], chosen
//!   entries of `A, B, c`, guard offsets and resets of a `PwaHybrid`), augmented by
//!   [`ParamAugmented`].
//! - Running costs (footnote 1): [`WithRunningCost`] appends `z' = L(t, x, u)`
//!   ([`RunningCost`], [`DiagonalQuadratic`]).
//!
//! The path a user takes: describe the system once (a `PwaHybrid` or any `HybridSystem`), pick
//! an integrator, and hand both to a problem:
//!
//! ```
//! use hybrid_adjoint::{ExtremizeFinal, Objective, OptimSettings, Solver, Window};
//! use hybrid_sim::{AffineMode, ExactFlow, PiecewiseConstant, PwaHybrid, SimSettings, Start};
//! // A mass pushed by u against gravity, h'' = u - 9.81, from rest: maximize h(1) with
//! // u in [0, 20] on four pieces. Every piece raises h(1), so the optimum is u = 20.
//! let mut sys = PwaHybrid::new(1);
//! sys.add_mode(AffineMode::from_rows(2, 1, vec![0.0, 1.0, 0.0, 0.0], vec![0.0, 1.0],
//!     vec![0.0, -9.81]).unwrap()).unwrap();
//! let window = Window {
//!     start: Start::new(0, 0.0, &[0.0, 0.0]),
//!     t_end: 1.0,
//!     input: PiecewiseConstant::uniform(1, 0.0, 0.25, vec![10.0; 4]).unwrap(),
//! };
//! let flow = ExactFlow::new(SimSettings::default()).unwrap();
//! let problem = ExtremizeFinal::maximize_component(sys, flow, window, 0).unwrap();
//! // The gradient of -h(1) in the input values: -(time to go) integrated over each piece.
//! let mut g = [0.0; 4];
//! problem.cost_gradient(&[10.0; 4], &mut g).unwrap();
//! assert!((g[0] + 0.21875).abs() < 1e-12 && (g[3] + 0.03125).abs() < 1e-12);
//! let bounds = hybrid_adjoint::BoxBounds::uniform(4, 0.0, 20.0, Default::default()).unwrap();
//! let settings = OptimSettings { solver: Solver::LbfgsB, ..OptimSettings::default() };
//! let r = problem.solve(None, Some(&bounds), &settings).unwrap();
//! assert!(r.optim.theta.iter().all(|u| (u - 20.0).abs() < 1e-9));
//! assert!((-r.cost_after - 0.5 * (20.0 - 9.81)).abs() < 1e-9);
//! ```

mod bounds;
mod costate;
mod error;
mod optim;
mod params;
mod problems;
mod running;

pub use bounds::{BoundMap, BoxBounds};
pub use costate::{Adjoint, AdjointSettings, Gradient, PointCost};
pub use error::AdjointError;
pub use optim::{Objective, OptimResult, OptimSettings, OptimStatus, Solver, minimize};
pub use params::{AffineEntry, AffineParams, LinearParam, ParamAugmented, ParametricModel};
pub use problems::{ControlResult, ExtremizeFinal, FinalCost, Track, Window};
pub use running::{DiagonalQuadratic, RunningCost, WithRunningCost};
