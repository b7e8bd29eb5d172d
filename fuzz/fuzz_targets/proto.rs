//! libFuzzer entry point of the `proto` target ([`irbeacon_fuzz::targets::proto`]).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| irbeacon_fuzz::targets::proto(data));
