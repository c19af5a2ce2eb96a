//! The error type of this crate.

/// Everything that can go wrong when building a system, simulating it or evaluating a matrix function.
///
/// Simulation failures carry the time and the mode (index) where they happened. When a simulation
/// fails, the [`crate::Execution`] passed to a `simulate_into` call holds everything computed up to
/// the failure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A setting is out of its valid range.
    #[error("invalid setting `{name}` = {value}: {reason}")]
    InvalidSetting {
        /// Field name in the settings struct.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// Model data (matrices, guards, resets, modes) is inconsistent.
    #[error("invalid model: {0}")]
    InvalidModel(String),
    /// An argument of a simulation call is inconsistent (initial state length, mode index, times, input).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// The vector field is tangent to the guard at a crossing (Assumption 1 of the paper is violated):
    /// the normal speed `dg/dt` is zero to within the tangency tolerance, so the execution is ambiguous.
    #[error(
        "vector field tangent to guard {guard} of mode {mode} at t = {t}: dg/dt = {normal_speed:e} (Assumption 1 violated)"
    )]
    GuardTangency {
        /// Time of the (near-)tangent contact.
        t: f64,
        /// Mode in which it happened.
        mode: usize,
        /// Guard index within the mode.
        guard: usize,
        /// dg/dt = grad g . F at the contact.
        normal_speed: f64,
    },
    /// More than the allowed number of transitions happened within a time window (Zeno-like behaviour).
    #[error(
        "Zeno-like behaviour: {events} transitions within {window} time units ending at t = {t}"
    )]
    Zeno {
        /// Time of the last transition.
        t: f64,
        /// Number of transitions in the window.
        events: usize,
        /// Window length (setting `zeno_window`).
        window: f64,
    },
    /// The state is outside the domain of its mode: a guard is negative beyond the domain
    /// tolerance (at the start, or right after a reset).
    #[error(
        "state outside the domain of mode {mode} at t = {t}: guard {guard} has value {value:e} < 0"
    )]
    OutsideDomain {
        /// Time.
        t: f64,
        /// Mode whose domain the state is not in.
        mode: usize,
        /// Guard of that mode which is violated.
        guard: usize,
        /// Guard value g(x) (negative).
        value: f64,
    },
    /// The state is on a guard (within the domain tolerance) and the flow points out of the
    /// domain, so it would leave at once (at the start, or right after a reset).
    #[error(
        "state on guard {guard} of mode {mode} at t = {t} moves out of the domain at once (dg/dt = {normal_speed:e} < 0)"
    )]
    LeavesDomain {
        /// Time.
        t: f64,
        /// Mode.
        mode: usize,
        /// Guard the state is on.
        guard: usize,
        /// dg/dt = grad g . F (negative).
        normal_speed: f64,
    },
    /// A state, vector field, guard or input value is NaN or infinite.
    #[error("non-finite {what} at t = {t} in mode {mode}")]
    NonFinite {
        /// Time.
        t: f64,
        /// Mode.
        mode: usize,
        /// What was non-finite.
        what: &'static str,
    },
    /// The adaptive step size fell below its minimum (stiff problem or discontinuous vector field).
    #[error("step size {h:e} below minimum at t = {t} in mode {mode}")]
    StepSizeTooSmall {
        /// Time.
        t: f64,
        /// Mode.
        mode: usize,
        /// Rejected step size.
        h: f64,
    },
    /// A count limit (`max_steps` or `max_events`) was reached before the final time.
    #[error("limit `{name}` = {limit} reached at t = {t}")]
    LimitReached {
        /// Setting name.
        name: &'static str,
        /// Its value.
        limit: usize,
        /// Time reached.
        t: f64,
    },
    /// The exact flow needs an affine mode with hyperplane guards and an input that is polynomial
    /// between breakpoints.
    #[error("exact flow not applicable: {0}")]
    NotApplicable(String),
    /// A matrix function failed (singular matrix, no real principal logarithm, no convergence).
    #[error(transparent)]
    Dense(#[from] pwa_core::dense::DenseError),
    /// A step of converting a model between discrete and continuous time failed.
    #[error("{step}: {source}")]
    Convert {
        /// Which step (names the submodel or guard).
        step: String,
        /// Why.
        #[source]
        source: Box<SimError>,
    },
    /// A `pwa_core` model could not be built from a hybrid system.
    #[error("{context}: {source}")]
    Core {
        /// What was being built.
        context: String,
        /// pwa-core's error (boxed: it is large).
        #[source]
        source: Box<pwa_core::CoreError>,
    },
}
