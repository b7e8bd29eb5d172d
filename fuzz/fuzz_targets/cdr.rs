//! libFuzzer entry point of the `cdr` target ([`irbeacon_fuzz::targets::cdr`]).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| irbeacon_fuzz::targets::cdr(data));
