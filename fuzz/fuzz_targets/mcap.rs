//! libFuzzer entry point of the `mcap` target ([`irbeacon_fuzz::targets::mcap`]).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| irbeacon_fuzz::targets::mcap(data));
