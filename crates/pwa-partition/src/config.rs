//! Settings of the SVM ([`SvmConfig`]).

use serde::{Deserialize, Serialize};

use crate::error::PartitionError;

/// Settings of the multi-category SVM behind [`crate::fit_partition`].
///
/// All fields are public; [`SvmConfig::validate`] checks them (and
/// [`crate::fit_partition`] calls it before any work). See `docs/partition.md` for the
/// formulation and why the defaults are what they are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SvmConfig {
    /// Soft-margin penalty C > 0 on the sum of (weighted) hinge losses, not scaled by the number
    /// of observations (the libsvm / scikit-learn convention), applied in standardized
    /// coordinates when `standardize` is on. Default `10.0`.
    pub c: f64,
    /// Standardize each feature column (subtract its mean, divide by its standard deviation)
    /// before solving; the partition is still returned in the caller's coordinates. Constant
    /// columns get weight 0. Default `true`.
    pub standardize: bool,
    /// Relative weight eps >= 0 of the bias regularization `eps/2 * ||b||^2` against the
    /// weight regularization. The default `1e-6` keeps the biases unique in degenerate cases
    /// and gives regions without observations a well-defined place away from the data, while
    /// moving a generic solution by nothing measurable. `0` gives the textbook SVM with free
    /// biases (then every region needs observations). Default `1e-6`.
    pub bias_regularization: f64,
    /// After the QP, re-choose the biases with the weights fixed: the least-norm biases among
    /// those whose hinge loss is optimal (a second, small Clarabel QP). This makes the biases
    /// well determined when the hinge loss is flat in them, which an interior-point method
    /// cannot resolve through the tiny `bias_regularization`; it roughly doubles the solve
    /// time. Default `true`.
    pub polish_biases: bool,
    /// Maximum number of interior-point iterations of Clarabel (>= 1). Default `200`.
    pub max_iterations: u32,
    /// Clarabel's absolute and relative duality-gap and feasibility tolerance, in
    /// `[1e-14, 1e-2]`. Default `1e-8`.
    pub tolerance: f64,
    /// Above this many observations (rows of positive weight) the QP is solved exactly on a
    /// working set: first on `working_set_size` evenly spaced rows, then grown by every row
    /// whose margin constraint the working-set solution violates (rows deep on the wrong side of
    /// one margin enter as one linear term instead), until none is (the optimum of the full QP,
    /// see `docs/partition.md`). At or below it, one solve on all rows.
    /// `usize::MAX` switches the working set off. Default `4000`.
    pub working_set_threshold: usize,
    /// Rows of the first working set (>= 1). Default `2000`.
    pub working_set_size: usize,
}

impl Default for SvmConfig {
    fn default() -> Self {
        SvmConfig {
            c: 10.0,
            standardize: true,
            bias_regularization: 1e-6,
            polish_biases: true,
            max_iterations: 200,
            tolerance: 1e-8,
            working_set_threshold: 4000,
            working_set_size: 2000,
        }
    }
}

impl SvmConfig {
    /// Checks every setting; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<(), PartitionError> {
        if !(self.c.is_finite() && self.c > 0.0) {
            return Err(PartitionError::InvalidConfig {
                parameter: "c",
                value: self.c.to_string(),
                reason: "the soft-margin penalty must be finite and > 0",
            });
        }
        if !(self.bias_regularization.is_finite() && self.bias_regularization >= 0.0) {
            return Err(PartitionError::InvalidConfig {
                parameter: "bias_regularization",
                value: self.bias_regularization.to_string(),
                reason: "must be finite and >= 0",
            });
        }
        if self.max_iterations == 0 {
            return Err(PartitionError::InvalidConfig {
                parameter: "max_iterations",
                value: self.max_iterations.to_string(),
                reason: "must be >= 1",
            });
        }
        if !(self.tolerance.is_finite() && (1e-14..=1e-2).contains(&self.tolerance)) {
            return Err(PartitionError::InvalidConfig {
                parameter: "tolerance",
                value: self.tolerance.to_string(),
                reason: "must be in [1e-14, 1e-2]",
            });
        }
        if self.working_set_size == 0 {
            return Err(PartitionError::InvalidConfig {
                parameter: "working_set_size",
                value: self.working_set_size.to_string(),
                reason: "must be >= 1",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_values_are_named() {
        SvmConfig::default().validate().unwrap();
        let cases: [(SvmConfig, &str); 7] = [
            (
                SvmConfig {
                    c: 0.0,
                    ..Default::default()
                },
                "c",
            ),
            (
                SvmConfig {
                    c: f64::INFINITY,
                    ..Default::default()
                },
                "c",
            ),
            (
                SvmConfig {
                    bias_regularization: -1.0,
                    ..Default::default()
                },
                "bias_regularization",
            ),
            (
                SvmConfig {
                    max_iterations: 0,
                    ..Default::default()
                },
                "max_iterations",
            ),
            (
                SvmConfig {
                    working_set_size: 0,
                    ..Default::default()
                },
                "working_set_size",
            ),
            (
                SvmConfig {
                    tolerance: 0.5,
                    ..Default::default()
                },
                "tolerance",
            ),
            (
                SvmConfig {
                    tolerance: f64::NAN,
                    ..Default::default()
                },
                "tolerance",
            ),
        ];
        for (cfg, field) in cases {
            match cfg.validate() {
                Err(PartitionError::InvalidConfig { parameter, .. }) => {
                    assert_eq!(parameter, field)
                }
                other => panic!("expected InvalidConfig for {field}, got {other:?}"),
            }
        }
    }

    #[test]
    fn serde_round_trip_defaults_and_unknown_fields() {
        let cfg = SvmConfig {
            c: 3.5,
            standardize: false,
            ..Default::default()
        };
        let json = serde_json::to_string(&cfg).unwrap();
        let back: SvmConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, cfg);
        // Missing fields take their defaults.
        let partial: SvmConfig = serde_json::from_str(r#"{"c": 2.0}"#).unwrap();
        assert_eq!(
            partial,
            SvmConfig {
                c: 2.0,
                ..Default::default()
            }
        );
        // Unknown fields are rejected.
        let err = serde_json::from_str::<SvmConfig>(r#"{"C": 2.0}"#).unwrap_err();
        assert!(err.to_string().contains("unknown field"), "{err}");
    }
}
