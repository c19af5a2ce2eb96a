//! The error type of this crate.

/// Everything that can go wrong in hybrid-adjoint, naming what and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AdjointError {
    /// A user-supplied value is invalid (shape, ordering, NaN, ...).
    #[error("invalid {what}: {detail}")]
    InvalidInput {
        /// Which argument or field.
        what: &'static str,
        /// What is wrong with it.
        detail: String,
    },
    /// The vector field is (nearly) tangent to the guard at a transition (Assumption 1
    /// violated): the event time is not differentiable there.
    #[error(
        "transition {event} at t = {t}: vector field nearly tangent to guard {guard} (Dg F- = {dg_f:e})"
    )]
    Tangency {
        /// Index of the transition in the execution.
        event: usize,
        /// Time of the transition.
        t: f64,
        /// Guard index.
        guard: usize,
        /// The transversality value Dg(x-) F(x-).
        dg_f: f64,
    },
    /// hybrid-sim failed (simulating, or building a system from parameters).
    #[error("hybrid-sim: {0}")]
    Simulation(#[from] hybrid_sim::SimError),
    /// A matrix function of the costate failed (non-finite or overflowing data).
    #[error(transparent)]
    Dense(#[from] pwa_core::dense::DenseError),
    /// A non-finite cost or gradient was produced.
    #[error("non-finite {what} at parameter vector {theta:?}")]
    NonFinite {
        /// "cost" or "gradient".
        what: &'static str,
        /// Parameters where it happened.
        theta: Vec<f64>,
    },
    /// The optimizer reported an error.
    #[error("optimizer {solver}: {source}")]
    Optimizer {
        /// Solver name.
        solver: &'static str,
        /// Its error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}
