//! Box bounds on parameters and the change of variables that keeps them in the box.

use crate::error::AdjointError;

/// How box bounds `lower <= theta <= upper` are honoured by an unconstrained solver:
/// `theta = mid + half * phi(w)` with an unconstrained `w`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum BoundMap {
    /// `phi = sin`: the bounds are reached at finite `w` (bang-bang optima are found
    /// exactly), but every point on a bound is a stationary point of the map (`cos w = 0`),
    /// so a start on a bound is moved inside first. The default.
    #[default]
    Sine,
    /// `phi = tanh`: monotone and one-to-one, but a bound is only approached as `w -> inf`
    /// (the gradient decays like `exp(-2|w|)`, so an optimum on a bound is reached to within
    /// a tolerance set by the gradient-norm threshold).
    Tanh,
}

/// Box of parameter bounds with its change of variables (`theta <-> w`).
#[derive(Debug, Clone)]
pub struct BoxBounds {
    /// Lower bounds (may be `-inf`).
    pub lower: Vec<f64>,
    /// Upper bounds (may be `+inf`).
    pub upper: Vec<f64>,
    /// Change of variables used by unconstrained solvers.
    pub map: BoundMap,
}

impl BoxBounds {
    /// Checks shapes and `lower <= upper`, no NaN; names the offending index.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>, map: BoundMap) -> Result<Self, AdjointError> {
        if lower.len() != upper.len() {
            return Err(AdjointError::InvalidInput {
                what: "bounds",
                detail: format!(
                    "lower has {} entries, upper has {}",
                    lower.len(),
                    upper.len()
                ),
            });
        }
        for i in 0..lower.len() {
            if lower[i].is_nan() || upper[i].is_nan() || lower[i] > upper[i] {
                return Err(AdjointError::InvalidInput {
                    what: "bounds",
                    detail: format!(
                        "parameter {i}: need lower <= upper, got [{}, {}]",
                        lower[i], upper[i]
                    ),
                });
            }
        }
        Ok(Self { lower, upper, map })
    }

    /// Same bounds `[lo, hi]` on `n` parameters.
    pub fn uniform(n: usize, lo: f64, hi: f64, map: BoundMap) -> Result<Self, AdjointError> {
        Self::new(vec![lo; n], vec![hi; n], map)
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.lower.len()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.lower.is_empty()
    }

    fn finite(&self, i: usize) -> bool {
        self.lower[i].is_finite() && self.upper[i].is_finite()
    }

    /// `theta(w)`; coordinates with an infinite bound are left unchanged (`theta = w`).
    /// A one-sided bound is not supported by the map and is treated as unbounded; use the
    /// L-BFGS-B solver for those.
    pub fn to_theta(&self, w: &[f64], theta: &mut [f64]) {
        for i in 0..w.len() {
            if self.finite(i) {
                let mid = 0.5 * (self.lower[i] + self.upper[i]);
                let half = 0.5 * (self.upper[i] - self.lower[i]);
                let phi = match self.map {
                    BoundMap::Sine => w[i].sin(),
                    BoundMap::Tanh => w[i].tanh(),
                };
                theta[i] = (mid + half * phi).clamp(self.lower[i], self.upper[i]);
            } else {
                theta[i] = w[i];
            }
        }
    }

    /// Chain rule: `grad_w[i] = grad_theta[i] * dtheta_i/dw_i`.
    pub fn chain(&self, w: &[f64], grad_theta: &[f64], grad_w: &mut [f64]) {
        for i in 0..w.len() {
            grad_w[i] = if self.finite(i) {
                let half = 0.5 * (self.upper[i] - self.lower[i]);
                let d = match self.map {
                    BoundMap::Sine => w[i].cos(),
                    BoundMap::Tanh => 1.0 - w[i].tanh().powi(2),
                };
                grad_theta[i] * half * d
            } else {
                grad_theta[i]
            };
        }
    }

    /// Inverse map for a start point; values on or outside a bound are first moved a
    /// fraction `1e-3` of the box width inside (a start exactly on a bound is stationary).
    pub fn to_w(&self, theta: &[f64], w: &mut [f64]) {
        for i in 0..theta.len() {
            if self.finite(i) {
                let mid = 0.5 * (self.lower[i] + self.upper[i]);
                let half = 0.5 * (self.upper[i] - self.lower[i]);
                if half == 0.0 {
                    w[i] = 0.0;
                    continue;
                }
                let r = ((theta[i] - mid) / half).clamp(-0.999, 0.999);
                w[i] = match self.map {
                    BoundMap::Sine => r.asin(),
                    BoundMap::Tanh => r.atanh(),
                };
            } else {
                w[i] = theta[i];
            }
        }
    }

    /// Projection of theta onto the box.
    pub fn project(&self, theta: &mut [f64]) {
        for i in 0..theta.len() {
            theta[i] = theta[i].clamp(self.lower[i], self.upper[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_maps_round_trip_and_chain_rule() {
        for map in [BoundMap::Sine, BoundMap::Tanh] {
            let b = BoxBounds::new(vec![-1.0, 0.0, f64::NEG_INFINITY], vec![3.0, 0.5, 1.0], map)
                .unwrap();
            let theta = [2.0, 0.1, 7.0];
            let mut w = [0.0; 3];
            b.to_w(&theta, &mut w);
            let mut back = [0.0; 3];
            b.to_theta(&w, &mut back);
            for i in 0..3 {
                assert!((back[i] - theta[i]).abs() < 1e-12);
            }
            let g = [1.0, 1.0, 1.0];
            let mut gw = [0.0; 3];
            b.chain(&w, &g, &mut gw);
            for i in 0..3 {
                let mut wp = w;
                let mut wm = w;
                wp[i] += 1e-6;
                wm[i] -= 1e-6;
                let (mut tp, mut tm) = ([0.0; 3], [0.0; 3]);
                b.to_theta(&wp, &mut tp);
                b.to_theta(&wm, &mut tm);
                let fd = (tp[i] - tm[i]) / 2e-6;
                assert!((fd - gw[i]).abs() < 1e-8, "{map:?} {i}");
            }
        }
    }

    #[test]
    fn bounds_reject_inverted_box() {
        let e = BoxBounds::new(vec![1.0], vec![0.0], BoundMap::Sine).unwrap_err();
        assert!(e.to_string().contains("parameter 0"));
    }
}
