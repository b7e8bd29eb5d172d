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
        let mut r = Reader { bytes: bulk, at: 0 };
        if r.take(MAGIC.len())? != MAGIC {
            return Err(r.error("not a checkpoint's bulk state (wrong tag)".into()));
        }
        let mut dec = self.skeleton.clone();
        dec.unpack_tracks(&mut r)?;
        if r.at != bulk.len() {
            return Err(r.error(format!("{} bytes left over", bulk.len() - r.at)));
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

/// Appends `vs` little-endian.
pub(crate) fn put_f64s(out: &mut Vec<u8>, vs: &[f64]) {
    out.reserve(vs.len() * 8);
    for v in vs {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Appends `v` little-endian.
pub(crate) fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends `v` little-endian.
pub(crate) fn put_f64(out: &mut Vec<u8>, v: f64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Reads packed bulk state, checking lengths.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    /// An error at the current position.
    pub(crate) fn error(&self, reason: String) -> Error {
        Error::Checkpoint {
            at: self.at,
            reason,
        }
    }

    fn take(&mut self, n: usize) -> Result<&[u8], Error> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let Some(end) = end else {
            return Err(self.error(format!(
                "the bulk state ends {} bytes early",
                self.at.saturating_add(n) - self.bytes.len()
            )));
        };
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    /// One byte.
    pub(crate) fn u8(&mut self) -> Result<u8, Error> {
        Ok(self.take(1)?[0])
    }

    /// One little-endian `u64`.
    pub(crate) fn u64(&mut self) -> Result<u64, Error> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// One little-endian `f64`.
    pub(crate) fn f64(&mut self) -> Result<f64, Error> {
        Ok(f64::from_bits(self.u64()?))
    }

    /// A length written by [`put_u64`], checked against the bytes left (each element takes
    /// at least `min_bytes`).
    pub(crate) fn len(&mut self, min_bytes: usize) -> Result<usize, Error> {
        let n = self.u64()?;
        let left = (self.bytes.len() - self.at) / min_bytes.max(1);
        if n > left as u64 {
            return Err(self.error(format!("a length of {n} where {left} elements are left")));
        }
        Ok(n as usize)
    }

    /// Fills `out` with little-endian `f64`s.
    pub(crate) fn f64s(&mut self, out: &mut [f64]) -> Result<(), Error> {
        let b = self.take(out.len() * 8)?;
        for (v, c) in out.iter_mut().zip(b.chunks_exact(8)) {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            *v = f64::from_le_bytes(a);
        }
        Ok(())
    }
}
