//! Fuzz target: dmfb's puddle reader on arbitrary bytes (`dmfb::fuzzing::puddle`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::puddle(data));
