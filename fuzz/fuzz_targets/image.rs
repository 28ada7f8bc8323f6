//! Fuzz target: dmfb's image reader on arbitrary bytes (`dmfb::fuzzing::image`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::image(data));
