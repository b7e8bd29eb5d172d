//! The `no_std`, allocation-free line-code core of irbeacon.
//!
//! Everything the beacon firmware, the capture simulator and the host decoder must agree on
//! lives here, so that they can never disagree:
//!
//! - [`id`]: cyclic identifiers ([`Id`]) with rotation, canonical form, period and cyclic
//!   Hamming distance;
//! - [`codebook`]: deterministic generation and checking of identifier sets ([`Codebook`]);
//! - [`symbol`]: the beacon's geometry (a 6 cm square of 4 x 4 groups, [`group_offset`]), the
//!   two diagonal LED patterns ([`Symbol`]) and their 16-bit group masks;
//! - [`timing`]: the line code in time ([`LineCode`], [`symbol_at`]) and the pattern of a beacon
//!   that has no identifier yet ([`unconfigured_symbol_at`]: `1,0,1,0,...`);
//! - [`schmitt`]: the paper's sliding-window Schmitt-trigger bit reconstruction
//!   ([`SchmittDecoder`]).
//!
//! # Panic contract
//!
//! No function reachable through the public API panics, whatever its arguments: invalid
//! input is reported through `Result` or clamped as documented on the item. Arithmetic on
//! timestamps saturates instead of overflowing.
#![no_std]
#![deny(missing_docs)]

#[cfg(test)]
extern crate std;

pub mod codebook;
pub mod id;
pub mod schmitt;
pub mod symbol;
pub mod timing;

pub use codebook::{Codebook, CodebookError, CodebookParams};
pub use id::{Id, IdError, DEFAULT_BITS, MAX_BITS};
pub use schmitt::{BitEvent, SchmittDecoder, SchmittError, SchmittParams};
pub use symbol::{group_offset, Symbol, BEACON_SIDE_M, GRID, GROUPS, GROUP_PITCH_M};
pub use timing::{
    is_unconfigured_word, symbol_at, unconfigured_bit, unconfigured_symbol_at, LineCode,
    DEFAULT_BIT_PERIOD_NS, UNCONFIGURED_LOOP_BITS,
};

/// The identifiers of the paper's reference deployment (`contracts.md` section 2).
pub const PAPER_IDS: [&str; 3] = ["000100110010", "010100100110", "000101010100"];
