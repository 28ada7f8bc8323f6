//! Fuzz target: dmfb's mfsim reader on arbitrary bytes (`dmfb::fuzzing::mfsim`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::mfsim(data));
