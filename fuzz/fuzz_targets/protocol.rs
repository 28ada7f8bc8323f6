//! Fuzz target: dmfb's protocol reader on arbitrary bytes (`dmfb::fuzzing::protocol`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::protocol(data));
