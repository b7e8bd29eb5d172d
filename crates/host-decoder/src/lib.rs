//! Host-side decoder of irbeacon: from camera captures to identified beacons.
//!
//! Frames come from the `beacon_capture` crate (MCAP and folder readers, writers).
//!
//! - [`label`]: thresholding and 8-connected components in one pass over the frame.
//! - [`matched`]: point sources at a stated false-alarm rate (PSF-matched filter, CFAR test).
//! - [`moments`]: image moments, Hu invariants, the Hu shape distance, orientation formulas.
//! - [`reference`](mod@reference): the reference patch of the paper's shape test.
//! - [`defects`]: hot and stuck pixels learned online.
//! - [`orientation`]: which diagonal a blob shows (box moments, or the robust masked window).
//! - [`detect`]: per-frame beacon detection: threshold, size and shape tests (paper and robust).
//! - [`clock`]: per-beacon bit-clock recovery and bit slots.
//! - [`identify`]: exact (paper) and likelihood identification.
//! - [`signal`]: one track's signal: bit decoder (Schmitt trigger or clock), bits and the
//!   evidence they give.
//! - [`naming`]: the naming rule: when a track's bits or posterior name an identifier,
//!   when that is a recognition, and what the track is identified as.
//! - [`tracking`]: prediction, gating, association and re-linking of tracks.
//! - [`psf`]: the point-spread function measured on the blobs of named beacons.
//! - [`parking`]: the cheap test that keeps clutter from running a track's signal.
//! - [`pipeline`]: the frame-by-frame [`pipeline::Decoder`]: detection, tracking, each
//!   track's signal, events, and the report, orchestrated.
//! - [`options`]: the user's decoder options made into a checked configuration, and the
//!   identifier-list parser.
//! - `args` (feature `cli`): the decoder's command-line options, shared by every program that
//!   decodes.
//! - [`annotate`]: Foxglove image annotations of decoded frames.
//! - `bytes`: the little-endian byte helpers of packed checkpoints.
//! - [`checkpoint`]: checkpoints whose bulk numeric state is kept apart as bytes (on disk).
//! - [`report`]: the decode report of `contracts.md` section 3.
//! - [`events`]: the events stream's lines (contracts section 4) as serde types.
//! - [`session`]: one decode run for every caller ([`session::DecodeSession`]): a frame source
//!   read ahead, the time window, strictness, skipped frames, hooks, the report.
//! - [`shared`]: append-mostly buffers whose clones share their filled segments (cheap
//!   checkpoints of long tracks).
#![deny(missing_docs)]

pub mod annotate;
#[cfg(feature = "cli")]
pub mod args;
mod bytes;
pub mod checkpoint;
pub mod clock;
pub mod defects;
pub mod detect;
pub mod error;
pub mod events;
pub mod identify;
pub mod label;
pub mod matched;
pub mod moments;
pub mod naming;
pub mod options;
pub mod orientation;
pub mod parking;
pub mod pipeline;
pub mod psf;
pub mod reference;
pub mod report;
pub mod session;
pub mod shared;
pub mod signal;
pub mod tracking;

pub use error::Error;
pub use options::{parse_id_list, DecoderOptions};
pub use pipeline::{DecodeEvent, Decoder, DecoderConfig, Mode, Switches};
pub use report::{Report, SkippedFrame, TrackReport};
pub use session::{DecodeSession, SessionHooks, SessionOptions, TimeWindow};
