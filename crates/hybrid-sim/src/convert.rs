//! Discrete-time state-space PWA models to continuous-time [`PwaHybrid`]s and back (paper Section 3.1).
//!
//! General (it knows nothing about the hopper): any identified `pwa_core::PwaStateSpaceModel`
//! with an argmax partition over the state (or over `[x; u]`, frozen at an input).
//!
//! **Modes.** Submodel `i`, `x(t+1) = A_i x + B_i u + g_i`, is read as the exact zero-order-hold
//! discretization with period `dt` of `x' = A x + B u + c`: the matrix logarithm of
//! `[[A_i, B_i, g_i], [0, I, 0], [0, 0, 1]]` divided by `dt` is `[[A, B, c], [0, 0, 0]]`
//! ([`crate::AffineMode::from_discrete_zoh`]). This needs no eigenvalue of `A_i` on the
//! closed negative real axis.
//!
//! **Guards.** The partition `region(x) = argmax_i (w_i . x + b_i)` is read in the coordinates of
//! the current mode. Mode `i` gets one guard per other mode `j`:
//! `g_ij(x) = (w_i - w_j) . x + (b_i - b_j) >= 0` inside, firing into `j` when it decreases
//! through 0 (the `hybrid-sim` convention). A partition over `[x; u]` (the paper's eq. 2) is
//! restricted to the state by freezing the input part at `u_ref` ([`ConvertOptions::u_ref`]):
//! its contribution `(w_i,u - w_j,u) . u_ref` moves into the offset.
//!
//! **Resets (basis alignment).** Each submodel has its own state basis, related to the output
//! by `y = C_i x + h_i` (the feedthrough `D_i u` is left out: a reset cannot depend on u).
//! Crossing from `i` to `j` keeps the output continuous: `x_j = C_j^+ (C_i x_i + h_i - h_j)`,
//! with `C_j^+` the left inverse of a full-column-rank `C_j`. When both modes share the output
//! basis (`C_i = C_j`, `h_i = h_j` exactly) the reset is the identity.

use ndarray::{Array1, Array2};
use pwa_core::{Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel};
use serde::{Deserialize, Serialize};

use pwa_core::dense;

use crate::{AffineMode, HyperplaneGuard, PwaHybrid, SimError};

type Result<T> = std::result::Result<T, SimError>;

/// Options of [`discrete_to_hybrid`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConvertOptions {
    /// Input at which a state-input partition is frozen to make it state-only (length p).
    /// Default: empty, meaning u = 0. Ignored for state-only partitions.
    pub u_ref: Vec<f64>,
}

/// Says which step of the conversion failed.
fn sim_err(step: String) -> impl FnOnce(SimError) -> SimError {
    move |e| SimError::Convert {
        step,
        source: Box::new(e),
    }
}

/// Left inverse of submodel `mode`'s output matrix (the reset into that mode needs it).
fn left_inverse(c: &Array2<f64>, mode: usize) -> Result<Array2<f64>> {
    dense::left_inverse(c.view()).map_err(|_| {
        SimError::InvalidModel(format!(
            "submodel {mode}: C ({} x {}) does not have full column rank, so its state cannot be \
             recovered from the output (needed for the reset into this mode)",
            c.nrows(),
            c.ncols()
        ))
    })
}

/// The continuous-time hybrid system of a discrete-time state-space PWA model sampled every `dt`
/// seconds (see the module documentation for the construction). Mode `i` of the result is
/// submodel `i`, named `"mode i"`.
///
/// Errors if `dt` is not positive, a submodel has no real matrix logarithm, `u_ref` has the wrong
/// length, or (for `s >= 2`) some `C_j` is not of full column rank.
pub fn discrete_to_hybrid(
    model: &PwaStateSpaceModel,
    dt: f64,
    opts: &ConvertOptions,
) -> Result<PwaHybrid> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SimError::InvalidSetting {
            name: "discrete_to_hybrid::dt",
            value: dt,
            reason: "the sample period must be finite and > 0",
        });
    }
    let (n, p, s) = (model.n_states(), model.n_inputs(), model.n_modes());
    let u_ref = if opts.u_ref.is_empty() {
        vec![0.0; p]
    } else {
        opts.u_ref.clone()
    };
    if u_ref.len() != p {
        return Err(SimError::InvalidArgument(format!(
            "ConvertOptions::u_ref has {} entries, the model has p = {p} inputs",
            u_ref.len()
        )));
    }
    let w = model.partition.weights();
    let b = model.partition.biases();
    let with_u = model.partition_domain == PartitionDomain::StateInput;
    // Effective state-only biases.
    let beff: Vec<f64> = (0..s)
        .map(|i| {
            let mut v = b[i];
            if with_u {
                for k in 0..p {
                    v += w[[i, n + k]] * u_ref[k];
                }
            }
            v
        })
        .collect();
    let mut sys = PwaHybrid::new(p);
    for (i, sub) in model.submodels.iter().enumerate() {
        let mode = AffineMode::from_discrete_zoh(sub.a.view(), sub.b.view(), sub.g.view(), dt)
            .map_err(sim_err(format!("the matrix logarithm of submodel {i}")))?;
        sys.add_named_mode(&format!("mode {i}"), mode)
            .map_err(sim_err(format!("adding mode {i}")))?;
    }
    let pinv: Vec<Option<Array2<f64>>> = if s >= 2 {
        model
            .submodels
            .iter()
            .enumerate()
            .map(|(j, sub)| left_inverse(&sub.c, j).map(Some))
            .collect::<Result<_>>()?
    } else {
        vec![None]
    };
    for i in 0..s {
        for j in 0..s {
            if i == j {
                continue;
            }
            let normal: Vec<f64> = (0..n).map(|k| w[[i, k]] - w[[j, k]]).collect();
            if normal.iter().all(|v| *v == 0.0) {
                // The two regions do not meet along a state hyperplane: no guard.
                continue;
            }
            let offset = beff[i] - beff[j];
            let (si, sj) = (&model.submodels[i], &model.submodels[j]);
            let guard = if si.c == sj.c && si.h == sj.h {
                HyperplaneGuard::identity_reset(normal, offset, j)
            } else {
                let cp = pinv[j].as_ref().expect("left inverse computed for s >= 2");
                let m = cp.dot(&si.c);
                let r = cp.dot(&(&si.h - &sj.h));
                HyperplaneGuard {
                    normal,
                    offset,
                    target: j,
                    reset_matrix: m.iter().copied().collect(),
                    reset_offset: r.to_vec(),
                }
            };
            sys.add_guard(i, guard)
                .map_err(sim_err(format!("the guard from mode {i} to mode {j}")))?;
        }
    }
    Ok(sys)
}

/// Exact zero-order-hold discretization of an affine mode over `dt`: `(A_d, B_d, g_d)` with
/// `[[A_d, B_d, g_d], [0, I, 0], [0, 0, 1]] = expm([[A, B, c], [0, 0, 0]] dt)`.
pub fn discretize_zoh(
    mode: &AffineMode,
    dt: f64,
) -> Result<(Array2<f64>, Array2<f64>, Array1<f64>)> {
    let (n, p) = (mode.n(), mode.p());
    let m = n + p + 1;
    let mut aug = Array2::<f64>::zeros((m, m));
    for i in 0..n {
        for j in 0..n {
            aug[[i, j]] = mode.a()[i * n + j] * dt;
        }
        for j in 0..p {
            aug[[i, n + j]] = mode.b()[i * p + j] * dt;
        }
        aug[[i, n + p]] = mode.c()[i] * dt;
    }
    let e = dense::expm(aug.view())?;
    let ad = Array2::from_shape_fn((n, n), |(i, j)| e[[i, j]]);
    let bd = Array2::from_shape_fn((n, p), |(i, j)| e[[i, n + j]]);
    let gd = Array1::from_shape_fn(n, |i| e[[i, n + p]]);
    Ok((ad, bd, gd))
}

/// The exact discretization of a [`PwaHybrid`] whose modes share one state basis: submodel `i`
/// from [`discretize_zoh`] of mode `i` with `y = x` (C = I, D = 0, h = 0), and the given
/// state-only partition. The inverse of [`discrete_to_hybrid`] when the guards are the
/// partition's faces and the resets are identities.
pub fn hybrid_to_discrete(
    sys: &PwaHybrid,
    dt: f64,
    partition: Partition,
) -> Result<PwaStateSpaceModel> {
    let mut subs = Vec::new();
    for (i, mode) in sys.modes().iter().enumerate() {
        let (ad, bd, gd) = discretize_zoh(mode, dt)?;
        let n = mode.n();
        let sub = StateSpaceSubmodel::new(
            ad,
            bd,
            Array2::eye(n),
            Array2::zeros((n, mode.p())),
            gd,
            Array1::zeros(n),
        )
        .map_err(|source| SimError::Core {
            context: format!("submodel {i}"),
            source: Box::new(source),
        })?;
        subs.push(sub);
    }
    PwaStateSpaceModel::new(subs, partition, PartitionDomain::StateOnly).map_err(|source| {
        SimError::Core {
            context: "the discretized model".into(),
            source: Box::new(source),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// Scalar modes `x' = a x + b u + c`: the zero-order hold is known in closed form,
    /// `A_d = e^(a dt)`, `B_d = (e^(a dt) - 1) / a * b`, `g_d = (e^(a dt) - 1) / a * c`, and the
    /// conversion of the discretized two-mode model gives the modes back, with the guards of
    /// the partition `x < 1` (mode 0) / `x > 1` (mode 1).
    #[test]
    fn scalar_modes_round_trip_through_the_closed_form() {
        let dt = 0.05;
        let modes = [(-2.0, 0.5, 1.0), (0.7, -1.5, -0.3)];
        let mut sys = PwaHybrid::new(1);
        for &(a, b, c) in &modes {
            sys.add_mode(
                AffineMode::new(array![[a]].view(), array![[b]].view(), array![c].view()).unwrap(),
            )
            .unwrap();
        }
        // region(x) = argmax(w_i x + b_i): w = (-1, 0), b = (1, 0) picks mode 0 iff x < 1.
        let partition = Partition::new(array![[-1.0], [0.0]], array![1.0, 0.0]).unwrap();
        let model = hybrid_to_discrete(&sys, dt, partition).unwrap();
        for (sub, &(a, b, c)) in model.submodels.iter().zip(&modes) {
            let e = (a * dt).exp();
            let phi = (e - 1.0) / a;
            assert!((sub.a[[0, 0]] - e).abs() < 1e-14);
            assert!((sub.b[[0, 0]] - phi * b).abs() < 1e-14);
            assert!((sub.g[0] - phi * c).abs() < 1e-14);
        }
        let back = discrete_to_hybrid(&model, dt, &ConvertOptions::default()).unwrap();
        assert_eq!(back.modes().len(), 2);
        for (mode, &(a, b, c)) in back.modes().iter().zip(&modes) {
            assert!((mode.a()[0] - a).abs() < 1e-11, "a {} vs {a}", mode.a()[0]);
            assert!((mode.b()[0] - b).abs() < 1e-11, "b {} vs {b}", mode.b()[0]);
            assert!((mode.c()[0] - c).abs() < 1e-11, "c {} vs {c}", mode.c()[0]);
        }
        // Bad input is named.
        let err = discrete_to_hybrid(&model, -1.0, &ConvertOptions::default()).unwrap_err();
        assert!(err.to_string().contains("discrete_to_hybrid::dt"), "{err}");
        let opts = ConvertOptions {
            u_ref: vec![0.0, 0.0],
        };
        let err = discrete_to_hybrid(&model, dt, &opts).unwrap_err();
        assert!(err.to_string().contains("u_ref"), "{err}");
    }
}
