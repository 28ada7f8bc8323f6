//! Fuzz target: dmfb's profile reader on arbitrary bytes (`dmfb::fuzzing::profile`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::profile(data));
