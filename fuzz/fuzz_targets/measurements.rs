//! Fuzz target: dmfb's measurements reader on arbitrary bytes (`dmfb::fuzzing::measurements`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dmfb::fuzzing::measurements(data));
