//! The zero-order-hold round trip: discretize a continuous mode with the augmented
//! exponential, convert back with the matrix logarithm.

use hybrid_sim::AffineMode;
use ndarray::{Array2, array};
use pwa_core::dense::expm;

#[test]
fn zoh_round_trip_recovers_continuous_mode() {
    // Hopper ground mode in mm units, sampled at 200 Hz.
    let w0 = 2.0 * std::f64::consts::PI * 11.2;
    let a = array![[0.0, 1.0], [-w0 * w0, -5.0]];
    let b = array![[0.0], [1.0]];
    let c = ndarray::arr1(&[0.0, -9810.0 + w0 * w0]);
    let dt = 0.005;
    // Discretize with the augmented exponential.
    let mut aug = Array2::<f64>::zeros((4, 4));
    for i in 0..2 {
        for j in 0..2 {
            aug[[i, j]] = a[[i, j]] * dt;
        }
        aug[[i, 2]] = b[[i, 0]] * dt;
        aug[[i, 3]] = c[i] * dt;
    }
    let e = expm(aug.view()).unwrap();
    let ad = Array2::from_shape_fn((2, 2), |(i, j)| e[[i, j]]);
    let bd = Array2::from_shape_fn((2, 1), |(i, _)| e[[i, 2]]);
    let gd = ndarray::Array1::from_shape_fn(2, |i| e[[i, 3]]);
    let m = AffineMode::from_discrete_zoh(ad.view(), bd.view(), gd.view(), dt).unwrap();
    let scale = [1.0, w0 * w0];
    for i in 0..2 {
        for j in 0..2 {
            assert!(
                (m.a()[i * 2 + j] - a[[i, j]]).abs() < 1e-9 * scale[i],
                "A[{i},{j}]"
            );
        }
        assert!((m.b()[i] - b[[i, 0]]).abs() < 1e-9 * scale[i].max(1.0));
        assert!((m.c()[i] - c[i]).abs() < 1e-9 * (1.0 + c[i].abs()));
    }
}
