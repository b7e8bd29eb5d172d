//! Checkpoints whose bulk numeric state is kept apart as bytes: the clock hypotheses, the
//! soft-value evidence and the open history segments of every track (nineteen twentieths of a
//! checkpoint of the 1600x1200 day drive, with its 236 live tracks) go to a byte buffer that
//! the caller may keep on disk, and the rest stays a small [`Decoder`] that cannot be used
//! until the bytes are given back ([`PackedDecoder::unpack`]).
//!
//! The bytes are a private format of this version: a magic tag, then per track its number
//! and its signal's state ([`crate::signal::TrackSignal`]), all little-endian. Reading them
//! back checks every length and number, so that bytes that are not this checkpoint's (a
//! truncated or overwritten file) are an [`Error::Checkpoint`], never a wrong decoder.

use crate::bytes::Reader;
use crate::pipeline::Decoder;
use crate::Error;

/// First bytes of a packed checkpoint's bulk state.
const MAGIC: &[u8; 8] = b"irbck001";

/// A checkpoint without its bulk numeric state ([`Decoder::pack`]).
#[derive(Debug, Clone)]
pub struct PackedDecoder {
    skeleton: Decoder,
    bulk_len: usize,
}

impl PackedDecoder {
    /// Bytes of the bulk state that [`Decoder::pack`] wrote.
    pub fn bulk_len(&self) -> usize {
        self.bulk_len
    }

    /// Live and lost tracks in the checkpoint.
    pub fn tracks(&self) -> usize {
        self.skeleton.active_tracks().len() + self.skeleton.lost_tracks().len()
    }

    /// The decoder again, from this and the bytes [`Decoder::pack`] wrote: it decodes on
    /// exactly as the one packed would.
    pub fn unpack(&self, bulk: &[u8]) -> Result<Decoder, Error> {
        if bulk.len() != self.bulk_len {
            return Err(Error::Checkpoint {
                at: bulk.len().min(self.bulk_len),
                reason: format!(
                    "{} bytes of bulk state, the checkpoint wrote {}",
                    bulk.len(),
                    self.bulk_len
                ),
            });
        }
        let mut r = Reader::new(bulk);
        if r.take(MAGIC.len())? != MAGIC {
            return Err(r.error("not a checkpoint's bulk state (wrong tag)".into()));
        }
        let mut dec = self.skeleton.clone();
        dec.unpack_tracks(&mut r)?;
        if r.at() != bulk.len() {
            return Err(r.error(format!("{} bytes left over", bulk.len() - r.at())));
        }
        Ok(dec)
    }
}

impl Decoder {
    /// A checkpoint ([`Decoder::checkpoint`]) with the bulk numeric state of its tracks written
    /// to `bulk` (cleared first) instead of held: keep both, and [`PackedDecoder::unpack`]
    /// gives the checkpoint back.
    pub fn pack(&self, bulk: &mut Vec<u8>) -> PackedDecoder {
        let mut skeleton = self.checkpoint();
        bulk.clear();
        bulk.extend_from_slice(MAGIC);
        skeleton.pack_tracks(bulk);
        PackedDecoder {
            skeleton,
            bulk_len: bulk.len(),
        }
    }
}
