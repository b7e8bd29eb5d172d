//! Beacon firmware logic, portable and host-tested: state, scheduler, protocol handler,
//! configuration store and LED drivers.
//!
//! The board binary (`src/main.rs`, RP2040) is a thin layer over this library: its LED
//! interrupt asks [`Beacon::next_change_after`] when the next edge is and
//! [`Beacon::mask_at`] what to show then, and writes the whole mask at once; its USB tasks feed
//! bytes to a [`Session`] over the [`LogStore`] in flash. The host emulator
//! (`irbeacon beacon emulate`) runs the very same code, log included, behind a pseudo terminal.
//!
//! - [`beacon`]: [`Beacon`] (identifier, bit period, loop phase, brightness, mode) and
//!   [`Session`] (bytes in, replies out);
//! - [`config`]: [`Config`] (identifier or none, bit period, brightness) and its bounds;
//! - [`store`]: the [`ConfigStore`] trait, the power-safe flash log [`LogStore`] over any
//!   [`store::NorFlash`], the power-cutting [`store::RamFlash`] and the simple [`RamStore`];
//! - [`led`]: [`led::PinDriver`] (16 GPIOs), [`led::ShiftRegisterDriver`] (two 74HC595),
//!   [`led::PwmDimmer`].
//!
//! The symbol shown in run mode is always `beacon_core::symbol_at(id, line_code, t)`, or
//! `beacon_core::unconfigured_symbol_at(line_code, t)` for a beacon without an identifier, so
//! the firmware, the simulator and the decoder cannot disagree about the line code.
//!
//! # Building the board binary
//!
//! The RP2040 crates are dependencies only for `cfg(all(target_arch = "arm", target_os =
//! "none"))`, so the host workspace never compiles them. `src/main.rs` is the real firmware
//! under that cfg and, on any other target, a two-line program that says how to build the
//! firmware and exits with status 2; that keeps `cargo build/clippy/test --workspace` working
//! on the host without `required-features` tricks. Build the firmware with
//! `cargo build -p beacon-fw --release --target thumbv6m-none-eabi`; `build.rs` passes the
//! linker scripts (`memory.x`, cortex-m-rt's `link.x`, embassy-rp's `link-rp.x`) only for that
//! target.
//!
//! # Panic contract
//!
//! Nothing reachable through the public API panics on any input: every request, byte stream
//! and store content is handled by returning an error. Clock arithmetic saturates.
#![no_std]
#![deny(missing_docs)]

#[cfg(test)]
extern crate std;

pub mod beacon;
pub mod config;
pub mod led;
pub mod store;

pub use beacon::{Beacon, Reply, Session};
pub use config::Config;
pub use store::{ConfigStore, LogStore, NorFlash, RamFlash, RamStore};

/// Errors of the firmware's hardware side (LED lines, PWM, flash).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// Driving the line of one LED group failed.
    #[error("LED group {group} output failed: {kind:?}")]
    Pin {
        /// Group (bit `4*r + c`).
        group: u8,
        /// What the HAL reported.
        kind: embedded_hal::digital::ErrorKind,
    },
    /// The shift-register SPI transfer failed.
    #[error("shift-register SPI write failed: {kind:?}")]
    Spi {
        /// What the HAL reported.
        kind: embedded_hal::spi::ErrorKind,
    },
    /// The shift-register latch pin failed.
    #[error("shift-register latch pin failed: {kind:?}")]
    Latch {
        /// What the HAL reported.
        kind: embedded_hal::digital::ErrorKind,
    },
    /// The dimming PWM failed.
    #[error("brightness PWM failed: {kind:?}")]
    Pwm {
        /// What the HAL reported.
        kind: embedded_hal::pwm::ErrorKind,
    },
    /// Reading or writing the configuration store failed.
    #[error("configuration store access failed")]
    Store,
    /// The power went in the middle of a flash operation (only [`store::RamFlash`] in tests
    /// and the emulator's power-cut injection report this; a real chip just stops).
    #[error("power cut during a flash operation")]
    PowerCut,
}
