//! Fuzz target: dmfb's bioviz reader on arbitrary bytes (`dmfb::fuzzing::bioviz`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::bioviz(data));
