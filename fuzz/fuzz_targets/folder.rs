//! libFuzzer entry point of the `folder` target ([`irbeacon_fuzz::targets::folder`]).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| irbeacon_fuzz::targets::folder(data));
