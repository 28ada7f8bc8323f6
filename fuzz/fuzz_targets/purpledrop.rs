//! Fuzz target: dmfb's purpledrop reader on arbitrary bytes (`dmfb::fuzzing::purpledrop`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::purpledrop(data));
