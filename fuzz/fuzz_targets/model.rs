//! Fuzz target: dmfb's model reader on arbitrary bytes (`dmfb::fuzzing::model`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::model(data));
