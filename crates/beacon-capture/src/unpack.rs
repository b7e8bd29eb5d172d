//! Reading one chunk's records into a reused buffer: stored chunks read as they are, lz4 and
//! zstd chunks decompressed with the output growing as it arrives, the chunk CRC checked.

use zstd::stream::raw::{Decoder, InBuffer, Operation, OutBuffer};

use crate::limits::MAX_RECORD_BYTES;
use crate::mcap_index::{read_chunk_header, ChunkInfo, Codec, RECORD_PREFIX};
use crate::source::FileSource;
use crate::{lz4, Error};

/// zstd output grows by at least this much at a time.
const ZSTD_STEP: usize = 256 << 10;

/// Decompression state kept across chunks so that steady-state reading allocates nothing.
#[derive(Default)]
pub(crate) struct Unpacker {
    zstd: Option<Decoder<'static>>,
    /// One-shot zstd, for when the buffer already holds the claimed size (steady state): it
    /// writes straight into it, where the streaming decoder copies out of its window.
    zstd_bulk: Option<zstd::bulk::Decompressor<'static>>,
    /// The stored (compressed) bytes of the chunk being unpacked.
    packed: Vec<u8>,
    /// The chunk header.
    head: Vec<u8>,
}

impl std::fmt::Debug for Unpacker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Unpacker")
            .field("zstd", &self.zstd.is_some())
            .field("packed", &self.packed.len())
            .finish()
    }
}

impl Unpacker {
    /// Reads the records of chunk `c` into the front of `out` (which only grows) and returns
    /// their length. The chunk header read here is what counts (the chunk index only says where
    /// the chunk is). Sizes are checked against the record and
    /// [`MAX_RECORD_BYTES`](crate::limits::MAX_RECORD_BYTES); a compressed chunk's output grows
    /// as it is produced, up to the size the chunk claims, so a false claim never allocates.
    pub(crate) fn load(
        &mut self,
        src: &FileSource,
        c: &ChunkInfo,
        out: &mut Vec<u8>,
    ) -> Result<usize, Error> {
        let path = src.path();
        let (h, compression) = read_chunk_header(src, c.offset, c.body_len, &mut self.head)?;
        let too_large = |what, size| Error::TooLarge {
            path: path.to_path_buf(),
            what,
            offset: c.offset,
            size,
            max: MAX_RECORD_BYTES,
        };
        if h.uncompressed_size > MAX_RECORD_BYTES {
            return Err(too_large("chunk (uncompressed)", h.uncompressed_size));
        }
        if h.compressed_size > MAX_RECORD_BYTES {
            return Err(too_large("chunk (stored)", h.compressed_size));
        }
        let n = h.uncompressed_size as usize;
        let data_at = c.offset + RECORD_PREFIX + h.data_at;
        let fail = |detail: String| Error::Decompress {
            path: path.to_path_buf(),
            offset: c.offset,
            compression: h.codec.name(),
            detail,
        };
        match h.codec {
            Codec::None => {
                if h.compressed_size != h.uncompressed_size {
                    return Err(crate::mcap_index::malformed(
                        path,
                        "chunk",
                        c.offset,
                        format!(
                            "uncompressed chunk of {} bytes claims {n}",
                            h.compressed_size
                        ),
                    ));
                }
                src.read_into(data_at, n, out)?;
            }
            Codec::Lz4 => {
                let packed =
                    src.read_into(data_at, h.compressed_size as usize, &mut self.packed)?;
                let got =
                    lz4::decompress_frames(packed, out, n).map_err(|d| fail(d.to_string()))?;
                if got != n {
                    return Err(fail(format!(
                        "decompressed to {got} bytes, the chunk says {n}"
                    )));
                }
            }
            Codec::Zstd if out.len() >= n => {
                let packed =
                    src.read_into(data_at, h.compressed_size as usize, &mut self.packed)?;
                let dec = match &mut self.zstd_bulk {
                    Some(d) => d,
                    None => self
                        .zstd_bulk
                        .insert(zstd::bulk::Decompressor::new().map_err(|e| fail(e.to_string()))?),
                };
                let got = dec
                    .decompress_to_buffer(packed, &mut out[..n])
                    .map_err(|e| fail(e.to_string()))?;
                if got != n {
                    return Err(fail(format!(
                        "decompressed to {got} bytes, the chunk says {n}"
                    )));
                }
            }
            Codec::Zstd => {
                let packed =
                    src.read_into(data_at, h.compressed_size as usize, &mut self.packed)?;
                let dec = match &mut self.zstd {
                    Some(d) => {
                        d.reinit().map_err(|e| fail(e.to_string()))?;
                        d
                    }
                    None => self
                        .zstd
                        .insert(Decoder::new().map_err(|e| fail(e.to_string()))?),
                };
                let got = zstd_into(dec, packed, out, n).map_err(fail)?;
                if got != n {
                    return Err(fail(format!(
                        "decompressed to {got} bytes, the chunk says {n}"
                    )));
                }
            }
            Codec::Other => {
                return Err(Error::UnsupportedCompression {
                    path: path.to_path_buf(),
                    offset: c.offset,
                    compression,
                })
            }
        }
        if h.uncompressed_crc != 0 {
            let computed = crc32fast::hash(&out[..n]);
            if computed != h.uncompressed_crc {
                return Err(Error::BadCrc {
                    path: path.to_path_buf(),
                    what: "chunk",
                    offset: c.offset,
                    stored: h.uncompressed_crc,
                    computed,
                });
            }
        }
        Ok(n)
    }
}

/// Decompresses the zstd frames of `input` into the front of `out`, at most `limit` bytes,
/// growing `out` only as output arrives; returns the bytes written.
fn zstd_into(
    dec: &mut Decoder<'static>,
    input: &[u8],
    out: &mut Vec<u8>,
    limit: usize,
) -> Result<usize, String> {
    let mut inb = InBuffer::around(input);
    let mut written = 0usize;
    loop {
        if written == out.len().min(limit) {
            if written == limit {
                // Room only to find out whether the stream has more than the chunk claims.
                let mut probe = [0u8; 1];
                let mut ob = OutBuffer::around(&mut probe[..]);
                let before = inb.pos();
                let left = dec.run(&mut inb, &mut ob).map_err(|e| e.to_string())?;
                if ob.pos() > 0 {
                    return Err(
                        "decompressed data longer than the chunk's uncompressed size".into(),
                    );
                }
                if left == 0 || inb.pos() == input.len() || inb.pos() == before {
                    return Ok(written);
                }
                continue;
            }
            let grow = written.max(ZSTD_STEP).min(limit - written);
            out.resize(written + grow, 0);
        }
        let end = out.len().min(limit);
        let mut ob = OutBuffer::around_pos(&mut out[..end], written);
        let before = inb.pos();
        let left = dec.run(&mut inb, &mut ob).map_err(|e| e.to_string())?;
        let progressed = ob.pos() > written || inb.pos() > before;
        written = ob.pos();
        if left == 0 && inb.pos() == input.len() {
            return Ok(written);
        }
        if !progressed {
            return Err("zstd data ends before its frame does".into());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zstd_grows_as_output_arrives_and_checks_the_claim() {
        let data: Vec<u8> = (0..1_000_000u32).map(|i| (i % 251) as u8).collect();
        let packed = zstd::bulk::compress(&data, 3).unwrap();
        let mut dec = Decoder::new().unwrap();
        let mut out = Vec::new();
        assert_eq!(
            zstd_into(&mut dec, &packed, &mut out, data.len()),
            Ok(data.len())
        );
        assert_eq!(&out[..data.len()], &data[..]);
        // Claiming less than the data is an error; claiming far more grows only to the data.
        dec.reinit().unwrap();
        assert!(zstd_into(&mut dec, &packed, &mut Vec::new(), 1000).is_err());
        dec.reinit().unwrap();
        let mut big = Vec::new();
        assert_eq!(
            zstd_into(&mut dec, &packed, &mut big, 1 << 30),
            Ok(data.len())
        );
        assert!(
            big.len() < 2 * data.len() + ZSTD_STEP,
            "grew to {}",
            big.len()
        );
        // A cut stream is an error.
        dec.reinit().unwrap();
        assert!(zstd_into(
            &mut dec,
            &packed[..packed.len() / 2],
            &mut Vec::new(),
            data.len()
        )
        .is_err());
    }
}
