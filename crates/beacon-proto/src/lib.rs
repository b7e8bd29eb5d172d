//! The `no_std`, allocation-free configuration protocol between a beacon and the host.
//!
//! One protocol runs over both USB interfaces of a beacon (CDC-ACM serial and vendor HID) and
//! over the host emulator's pseudo terminal:
//!
//! - [`cobs`]: byte stuffing, so that `0x00` delimits frames on a byte stream;
//! - [`frame`]: the checked frame view ([`Frame::new_checked`]): version byte, message kind,
//!   sequence number, payload and a CRC-16 ([`crc16`]), at most [`MAX_FRAME`] bytes;
//!   [`Deframer`] cuts a byte stream into frames with a fixed buffer;
//! - [`msg`]: the requests ([`Request`]) and responses ([`Response`], [`Info`]) with their
//!   byte layouts.
//!
//! Errors, both local ones and those a beacon reports back in [`Response::Error`], are one
//! [`Error`] enum, so the host shows exactly what the beacon rejected.
//!
//! # Wire format
//!
//! ```text
//! COBS( version:u8 | kind:u8 | seq:u8 | payload:0..=MAX_PAYLOAD | crc16:u16 LE ) 0x00
//! ```
//!
//! The CRC is CRC-16/IBM-3740 (CCITT-FALSE) over everything before it. Multi-byte fields are
//! little-endian. A response echoes the request's `seq`; an error about a frame that could not
//! be read at all carries `seq` 0, which requests never use. Empty frames (two delimiters in a
//! row, as in the zero padding of a HID report) are skipped.
//!
//! # Panic contract
//!
//! No public function panics, whatever bytes it is given: short buffers, malformed frames and
//! out-of-range values are all reported as [`Error`].
#![no_std]
#![deny(missing_docs)]

#[cfg(test)]
extern crate std;

pub mod cobs;
pub mod frame;
pub mod msg;

pub use frame::{crc16, encode_frame, hid_report, Deframer, Frame};
pub use msg::{Field, Info, Mode, Request, ResetReason, Response, StoreStatus};

use beacon_core::IdError;

/// Protocol version carried in every frame's first byte.
///
/// Version 2 (firmware 0.2): `GetInfo` reports the reset reason and may report no identifier
/// (an unconfigured beacon). The frame header (version, kind, seq) and the CRC are the same in
/// every version, so each side can always read the other's version byte and say which
/// version it speaks ([`Error::BadVersion`]) instead of misreading the payload.
pub const VERSION: u8 = 2;
/// Largest frame before COBS: version, kind, seq, payload and CRC.
pub const MAX_FRAME: usize = 48;
/// Largest payload of one frame.
pub const MAX_PAYLOAD: usize = MAX_FRAME - 5;
/// Largest frame on the wire: COBS-encoded [`MAX_FRAME`] plus the `0x00` delimiter.
/// Fits one 64-byte HID report.
pub const MAX_WIRE: usize = cobs::max_encoded_len(MAX_FRAME) + 1;
/// USB vendor id of the beacon (pid.codes open-source vendor id).
pub const USB_VID: u16 = 0x1209;
/// USB product id of the beacon.
pub const USB_PID: u16 = 0xB1EC;
/// Size of one HID report (in and out), carrying a chunk of the same byte stream.
pub const HID_REPORT: usize = 64;

const _: () = assert!(MAX_WIRE <= HID_REPORT, "a frame must fit one HID report");

/// Everything that can go wrong in the protocol, locally or as reported by a beacon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// An output buffer is too small.
    #[error("buffer too small: {needed} bytes needed, {capacity} available")]
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        capacity: usize,
    },
    /// The COBS encoding is broken.
    #[error("malformed COBS encoding at byte {offset} of the frame")]
    Cobs {
        /// Offset of the offending byte in the encoded frame.
        offset: usize,
    },
    /// More bytes arrived before a delimiter than any frame can have.
    #[error("frame of {len} bytes or more exceeds the maximum of {max}")]
    Oversized {
        /// Bytes seen (at least).
        len: usize,
        /// Largest allowed.
        max: usize,
    },
    /// Too short to hold the header and CRC.
    #[error("frame of {len} bytes is shorter than the 5-byte minimum")]
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// The CRC does not match the content.
    #[error("CRC mismatch: frame says 0x{found:04x}, content gives 0x{computed:04x}")]
    BadCrc {
        /// CRC carried by the frame.
        found: u16,
        /// CRC computed over the content.
        computed: u16,
    },
    /// The protocol version is not ours.
    #[error("protocol version {found} is not supported (this side speaks {VERSION})")]
    BadVersion {
        /// Version byte found.
        found: u8,
    },
    /// The message kind is not known.
    #[error("unknown message kind 0x{kind:02x}")]
    UnknownKind {
        /// Kind byte found.
        kind: u8,
    },
    /// The payload length does not fit the message kind.
    #[error("message kind 0x{kind:02x} needs a {expected}-byte payload, got {found}")]
    BadLength {
        /// Kind byte.
        kind: u8,
        /// Payload bytes found.
        found: usize,
        /// Payload bytes this kind has.
        expected: usize,
    },
    /// An identifier is not valid (length, extra bits or periodic).
    #[error("invalid identifier: {0}")]
    InvalidId(IdError),
    /// A value outside its allowed range.
    #[error("{field} {value} is out of range {min}..={max}")]
    OutOfRange {
        /// Which setting.
        field: Field,
        /// Value requested.
        value: u32,
        /// Smallest allowed.
        min: u32,
        /// Largest allowed.
        max: u32,
    },
    /// A field of a response holds a value no beacon sends (for example an unknown mode).
    #[error("response field {field} has impossible value {value}")]
    BadValue {
        /// Which field.
        field: Field,
        /// Value found.
        value: u32,
    },
    /// Writing the configuration to flash failed.
    #[error("writing the configuration store failed")]
    Store,
}
