//! RP2040 board binary of the beacon (real only for `thumbv6m-none-eabi`; see the crate docs).
#![cfg_attr(all(target_arch = "arm", target_os = "none"), no_std, no_main)]

#[cfg(all(target_arch = "arm", target_os = "none"))]
mod board;

#[cfg(not(all(target_arch = "arm", target_os = "none")))]
fn main() -> std::process::ExitCode {
    eprintln!(
        "beacon-fw is RP2040 firmware: build it with \
         `cargo build -p beacon-fw --release --target thumbv6m-none-eabi`; \
         on the host use `irbeacon beacon emulate`"
    );
    std::process::ExitCode::from(2)
}
