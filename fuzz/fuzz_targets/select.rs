//! Fuzz target: `pwa_fuzz::select` on each input (see docs/hardening.md).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| pwa_fuzz::select(data));
