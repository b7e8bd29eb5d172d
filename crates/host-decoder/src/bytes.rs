//! Little-endian byte helpers of the packed checkpoint state: writers, and a reader that
//! checks every length (bytes that are not a checkpoint's are an [`Error::Checkpoint`]).

use crate::Error;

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

impl<'a> Reader<'a> {
    /// A reader at the start of `bytes`.
    pub(crate) fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader { bytes, at: 0 }
    }

    /// Bytes read so far.
    pub(crate) fn at(&self) -> usize {
        self.at
    }

    /// An error at the current position.
    pub(crate) fn error(&self, reason: String) -> Error {
        Error::Checkpoint {
            at: self.at,
            reason,
        }
    }

    /// The next `n` bytes.
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], Error> {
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
