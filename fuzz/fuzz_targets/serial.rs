//! cargo-fuzz target: `racecars_fuzz_targets::serial` (see that crate for what it checks).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| racecars_fuzz_targets::serial(data));
