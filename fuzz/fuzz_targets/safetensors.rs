//! Fuzz target `safetensors` (see `../harness.rs` and `docs/FUZZING.md`).
#![no_main]

#[allow(dead_code)]
#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    harness::safetensors(data);
});
