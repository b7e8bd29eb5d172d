//! libFuzzer entry point of the `decoder` target ([`irbeacon_fuzz::targets::decoder`]).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| irbeacon_fuzz::targets::decoder(data));
