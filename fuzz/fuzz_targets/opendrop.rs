//! Fuzz target: dmfb's opendrop reader on arbitrary bytes (`dmfb::fuzzing::opendrop`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::opendrop(data));
