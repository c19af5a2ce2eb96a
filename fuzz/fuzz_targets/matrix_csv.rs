//! Fuzz target: `pwa_fuzz::matrix_csv` on each input (see docs/hardening.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| pwa_fuzz::matrix_csv(data));
