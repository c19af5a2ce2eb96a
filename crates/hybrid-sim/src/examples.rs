//! Classic systems as [`PwaHybrid`], for examples and tests. (The hopper of the paper's
//! Section 4 is defined once, in `hopper-model`, with its closed-form reference solution.)

use crate::{AffineMode, HyperplaneGuard, PwaHybrid, SimError};

/// Bouncing ball: one mode, `x = (height, velocity)`, `x' = (v, -gravity)`, guard `h >= 0`,
/// reset `v+ = -restitution v-`. No input (p = 0).
pub fn bouncing_ball(gravity: f64, restitution: f64) -> Result<PwaHybrid, SimError> {
    let mode = AffineMode::from_rows(2, 0, vec![0.0, 1.0, 0.0, 0.0], vec![], vec![0.0, -gravity])?;
    let mut sys = PwaHybrid::new(0);
    sys.add_named_mode("flight", mode)?;
    sys.add_guard(
        0,
        HyperplaneGuard {
            normal: vec![1.0, 0.0],
            offset: 0.0,
            target: 0,
            reset_matrix: vec![1.0, 0.0, 0.0, -restitution],
            reset_offset: vec![0.0, 0.0],
        },
    )?;
    Ok(sys)
}
