//! Helpers shared by the integration tests of pwa-select.

use ndarray::ArrayView2;

/// Integer cost of a set of candidates, computed independently of the library (`+inf` if the
/// sum overflows).
pub fn cost_of(loss: ArrayView2<'_, f64>, set: &[usize], rho: Option<f64>) -> f64 {
    (0..loss.ncols())
        .map(|j| {
            set.iter()
                .map(|&k| loss[(k, j)])
                .fold(rho.unwrap_or(f64::INFINITY), f64::min)
        })
        .sum()
}
