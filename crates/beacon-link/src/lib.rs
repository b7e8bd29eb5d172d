//! Host side of the beacon configuration link: transports, client, discovery and emulator.
//!
//! - [`transport`]: the [`Transport`] trait over a byte stream, with [`SerialTransport`]
//!   (CDC-ACM or a pseudo terminal, through `serialport`) and [`HidTransport`] (the vendor HID
//!   interface, through `hidapi`, 64-byte reports carrying the same byte stream);
//! - [`client`]: [`Client`], one request at a time with sequence numbers, a timeout and
//!   retries (every request is idempotent, so a retry is always safe);
//! - [`discover`]: [`discover::serial_ports`] and [`discover::hid_devices`] with the beacon's USB
//!   VID/PID;
//! - [`emulator`]: [`Emulator`], the portable firmware logic (`beacon-fw`) on the host clock
//!   behind a pseudo terminal, with a file-backed or in-memory store.
//!
//! Both USB dependencies are built without system libraries: `serialport` without `libudev`
//! (ports are found through `/sys/class/tty`) and `hidapi` with its pure-Rust
//! `linux-native-basic-udev` backend.

#![deny(missing_docs)]

pub mod client;
pub mod discover;
pub mod emulator;
pub mod transport;

pub use client::Client;
pub use emulator::{Emulator, FileStore};
pub use transport::{HidTransport, SerialTransport, Transport};

use std::path::PathBuf;

/// Everything that can go wrong on the host side of the link.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Opening or using a serial port failed.
    #[error("serial port {port}")]
    Serial {
        /// Port path.
        port: String,
        /// What serialport reported.
        #[source]
        source: serialport::Error,
    },
    /// Reading or writing a serial port failed.
    #[error("serial port {port} I/O")]
    SerialIo {
        /// Port path.
        port: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Opening or using the HID interface failed.
    #[error("HID: {what}")]
    Hid {
        /// What was being done.
        what: String,
        /// What hidapi reported.
        #[source]
        source: hidapi::HidError,
    },
    /// No answer within the timeout, after every retry.
    #[error(
        "no beacon answered on {port}: {attempts} attempt(s) of {timeout_ms} ms each \
         (is the beacon plugged in and is this its port?)"
    )]
    NoAnswer {
        /// Port or device.
        port: String,
        /// Attempts made.
        attempts: u32,
        /// Timeout of each attempt.
        timeout_ms: u64,
    },
    /// The beacon rejected the request (its state is unchanged).
    #[error("beacon rejected {request}: {error}")]
    Rejected {
        /// Request name.
        request: &'static str,
        /// The beacon's reason.
        error: beacon_proto::Error,
    },
    /// The beacon answered with a response that does not fit the request.
    #[error("unexpected answer to {request}: {got}")]
    Unexpected {
        /// Request name.
        request: &'static str,
        /// What came back.
        got: String,
    },
    /// Encoding a request failed (a bug: every request fits a frame).
    #[error("encoding {request}: {error}")]
    Encode {
        /// Request name.
        request: &'static str,
        /// Why.
        error: beacon_proto::Error,
    },
    /// No beacon was found to talk to.
    #[error("no beacon found: no serial port with USB id {vid:04x}:{pid:04x}; pass --port PATH or --hid")]
    NoBeacon {
        /// Vendor id looked for.
        vid: u16,
        /// Product id looked for.
        pid: u16,
    },
    /// Several beacons were found and none was chosen.
    #[error("several beacons found ({}); pass --port PATH", ports.join(", "))]
    SeveralBeacons {
        /// Their ports.
        ports: Vec<String>,
    },
    /// The emulator's flash file could not be read or written.
    #[error("flash file {}", path.display())]
    Store {
        /// File path.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The emulator's flash file has the wrong size.
    #[error("flash file {} has {len} bytes, a store record has {expected}", path.display())]
    StoreSize {
        /// File path.
        path: PathBuf,
        /// Its length.
        len: u64,
        /// Record length.
        expected: usize,
    },
    /// The pseudo terminal could not be created or served.
    #[error("pseudo terminal")]
    Pty(#[source] std::io::Error),
}
