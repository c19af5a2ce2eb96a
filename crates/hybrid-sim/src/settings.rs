//! Simulation settings shared by both integrators.

use serde::{Deserialize, Serialize};

use crate::SimError;

/// Settings of [`crate::Rk45`] and [`crate::ExactFlow`]. Validate with [`SimSettings::validate`]
/// (the integrators call it once at construction).
///
/// Tolerances on guard values are absolute, in the units of the guard functions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Relative tolerance of the Runge-Kutta local error (default 1e-8). Unused by the exact flow.
    pub rtol: f64,
    /// Absolute tolerance of the Runge-Kutta local error (default 1e-10). Unused by the exact flow.
    pub atol: f64,
    /// Largest Runge-Kutta step (default `None`: no limit). Smaller values make the interpolant
    /// resolve shorter excursions through a guard (see docs/hybrid-sim.md). For the exact flow: an
    /// extra upper bound on the sub-step (which is always bounded by the mode's own spectrum).
    pub max_step: Option<f64>,
    /// First Runge-Kutta step; 0 = automatic (default 0).
    pub initial_step: f64,
    /// Maximum number of accepted steps over one simulation (default 10_000_000).
    pub max_steps: usize,
    /// Maximum number of transitions over one simulation (default 1_000_000).
    pub max_events: usize,
    /// Zeno detection: more than this many transitions within `zeno_window` is an error (default 10).
    /// A tangency met after at least 3 transitions within the window is also reported as Zeno.
    pub zeno_events: usize,
    /// Zeno detection window, in time units (default 1e-3).
    pub zeno_window: f64,
    /// A crossing with `|grad g . F| <= tangency_tol * |grad g| * |F|` violates Assumption 1
    /// and is reported as [`SimError::GuardTangency`] (default 1e-7: near a tangency, rounding of g at
    /// the eps level moves the computed contact by sqrt(eps) ~ 1.5e-8 in relative slope).
    pub tangency_tol: f64,
    /// Relative tolerance of "on the guard" (default 1e-13): at a segment start (the initial
    /// state, or right after a reset), a guard value with `|g| <= domain_tol * s + 8 eps (|t| +
    /// span) |dg/dt|` counts as zero, where `s = sum_i |dg/dx_i x_i| + |g|` is the scale of the
    /// terms that make g and `span = t_end - t0`; below minus that it is outside the domain.
    /// The second term covers an event located to a few ulps of time. With the default, a
    /// hopper at 1e-12 mm above its 1 mm guard is above it, not on it.
    pub domain_tol: f64,
    /// Keep dense output (default true). Without it, `Execution::state_at` only answers at segment ends.
    pub dense_output: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            rtol: 1e-8,
            atol: 1e-10,
            max_step: None,
            initial_step: 0.0,
            max_steps: 10_000_000,
            max_events: 1_000_000,
            zeno_events: 10,
            zeno_window: 1e-3,
            tangency_tol: 1e-7,
            domain_tol: 1e-13,
            dense_output: true,
        }
    }
}

impl SimSettings {
    /// Default settings with the given Runge-Kutta tolerances.
    pub fn with_tolerances(rtol: f64, atol: f64) -> Self {
        Self {
            rtol,
            atol,
            ..Self::default()
        }
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |name, value, reason| {
            Err(SimError::InvalidSetting {
                name,
                value,
                reason,
            })
        };
        if !(self.rtol >= 1e-15 && self.rtol < 1.0) {
            return bad("rtol", self.rtol, "must be in [1e-15, 1)");
        }
        if !(self.atol >= 0.0 && self.atol.is_finite()) {
            return bad("atol", self.atol, "must be finite and >= 0");
        }
        if let Some(h) = self.max_step
            && !(h > 0.0 && h.is_finite())
        {
            return bad("max_step", h, "must be finite and > 0 when given");
        }
        if !(self.initial_step >= 0.0 && self.initial_step.is_finite()) {
            return bad("initial_step", self.initial_step, "must be finite and >= 0");
        }
        if self.max_steps == 0 {
            return bad("max_steps", 0.0, "must be >= 1");
        }
        if self.zeno_events == 0 {
            return bad("zeno_events", 0.0, "must be >= 1");
        }
        if !(self.zeno_window >= 0.0 && self.zeno_window.is_finite()) {
            return bad("zeno_window", self.zeno_window, "must be finite and >= 0");
        }
        if !(self.tangency_tol >= 0.0 && self.tangency_tol < 1.0) {
            return bad("tangency_tol", self.tangency_tol, "must be in [0, 1)");
        }
        if !(self.domain_tol >= 0.0 && self.domain_tol.is_finite()) {
            return bad("domain_tol", self.domain_tol, "must be finite and >= 0");
        }
        Ok(())
    }
}
