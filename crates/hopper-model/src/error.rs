//! The error type of hopper-model.

/// Everything that can go wrong in the hopper experiments.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HopperError {
    /// A setting is out of its valid range; names the field and says what is required.
    #[error("invalid setting `{name}` = {value}: {reason}")]
    InvalidSetting {
        /// Field name (with its struct, e.g. `HopperParams::mass_kg`).
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is required.
        reason: String,
    },
    /// A model handed to a conversion or experiment does not have the required form.
    #[error("invalid model: {0}")]
    InvalidModel(String),
    /// A simulation failed (names the trial or segment).
    #[error("simulation failed in {context}: {source}")]
    Sim {
        /// Which trial or segment.
        context: String,
        /// The simulator's error.
        #[source]
        source: hybrid_sim::SimError,
    },
    /// A gradient or forward model of the adjoint crate failed.
    #[error("adjoint failed in {context}: {source}")]
    Adjoint {
        /// Which segment.
        context: String,
        /// The adjoint's error (boxed: it is large).
        #[source]
        source: Box<hybrid_adjoint::AdjointError>,
    },
    /// Building or checking data with pwa-core failed.
    #[error("data error: {0}")]
    Core(#[from] pwa_core::CoreError),
    /// The identification pipeline failed.
    #[error("identification failed: {0}")]
    Ident(#[from] pwa_ident::IdentError),
    /// No usable data (e.g. no segment starts at maximum compression).
    #[error("{0}")]
    NoData(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, HopperError>;

pub(crate) fn bad(name: &'static str, value: f64, reason: impl Into<String>) -> HopperError {
    HopperError::InvalidSetting {
        name,
        value,
        reason: reason.into(),
    }
}
