//! Fuzz target: dmfb's microdrop reader on arbitrary bytes (`dmfb::fuzzing::microdrop`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::microdrop(data));
