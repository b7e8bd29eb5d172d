//! Reading one chunk's records: into a reused buffer ([`Unpacker`]: stored chunks read as they
//! are, lz4 and zstd chunks decompressed with the output growing as it arrives, the chunk CRC
//! checked), or, for a chunk too large to hold ([`holdable`]), as a stream read record by
//! record ([`ChunkStream`]) that never holds more than the record asked for.

use std::io::{BufReader, Read};
use std::path::Path;

use zstd::stream::raw::{Decoder, InBuffer, Operation, OutBuffer};

use crate::limits::{MAX_CHUNK_CACHE_BYTES, MAX_RECORD_BYTES};
use crate::mcap_records::{
    le_u32, le_u64, malformed, walk, ChunkHeader, ChunkInfo, Codec, CHUNK_FIXED_LEN,
    MAX_COMPRESSION_NAME, RECORD_PREFIX,
};
use crate::source::FileSource;
use crate::{lz4, Error};

/// The largest zstd window a chunk stream accepts (2^24 = 16 MiB): what levels up to 19
/// use; only chunks too large to hold are streamed, and each open stream holds its window.
const STREAM_WINDOW_LOG: u32 = 24;
/// Stored bytes read from the file at a time by a zstd stream.
const STREAM_READ: usize = 256 << 10;

/// Whether the chunk with header `h` may be read into memory whole: its records and, while it
/// is decompressed, its stored bytes fit in `budget` (normally
/// [`MAX_CHUNK_CACHE_BYTES`](crate::limits::MAX_CHUNK_CACHE_BYTES)). Larger ones are streamed.
pub(crate) fn holdable(h: &ChunkHeader, budget: u64) -> bool {
    held_bytes(h) <= budget
}

/// The bytes reading chunk `h` into memory holds: its records, plus its stored bytes when
/// they are compressed.
pub(crate) fn held_bytes(h: &ChunkHeader) -> u64 {
    let stored = if h.codec == Codec::None {
        0
    } else {
        h.compressed_size
    };
    h.uncompressed_size.saturating_add(stored)
}

/// A byte range of the file as a `Read`, for the decompressors of [`ChunkStream`]. Errors
/// of the file carry the capture [`Error`] inside the `io::Error`.
struct Range<'s> {
    src: &'s FileSource,
    at: u64,
    end: u64,
}

impl Read for Range<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = (buf.len() as u64).min(self.end - self.at) as usize;
        if n == 0 {
            return Ok(0);
        }
        self.src
            .read_at(self.at, &mut buf[..n])
            .map_err(std::io::Error::other)?;
        self.at += n as u64;
        Ok(n)
    }
}

/// The records of a chunk too large to hold, decompressed as they are read: a position that
/// only moves forward, the CRC computed along the way and checked by [`ChunkStream::finish`].
pub(crate) struct ChunkStream<'s> {
    reader: Box<dyn Read + Send + 's>,
    path: &'s Path,
    chunk_at: u64,
    codec: Codec,
    /// Uncompressed bytes read so far.
    pos: u64,
    /// The uncompressed size the chunk states.
    len: u64,
    crc: u32,
    hasher: crc32fast::Hasher,
    skip_buf: Vec<u8>,
}

impl std::fmt::Debug for ChunkStream<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChunkStream")
            .field("chunk_at", &self.chunk_at)
            .field("pos", &self.pos)
            .field("len", &self.len)
            .finish()
    }
}

impl<'s> ChunkStream<'s> {
    /// A stream of the records of chunk `c`, from its start.
    pub(crate) fn open(
        src: &'s FileSource,
        c: &ChunkInfo,
        head: &mut Vec<u8>,
    ) -> Result<ChunkStream<'s>, Error> {
        let path = src.path();
        let (h, compression) = read_chunk_header(src, c.offset, c.body_len, head)?;
        if h.uncompressed_size > MAX_RECORD_BYTES {
            return Err(Error::TooLarge {
                path: path.to_path_buf(),
                what: "chunk (uncompressed)",
                offset: c.offset,
                size: h.uncompressed_size,
                max: MAX_RECORD_BYTES,
            });
        }
        let data_at = c.offset + RECORD_PREFIX + h.data_at;
        let range = Range {
            src,
            at: data_at,
            end: data_at + h.compressed_size,
        };
        let fail = |detail: String| Error::Decompress {
            path: path.to_path_buf(),
            offset: c.offset,
            compression: h.codec.name(),
            detail,
        };
        let reader: Box<dyn Read + Send + 's> = match h.codec {
            Codec::None => {
                if h.compressed_size != h.uncompressed_size {
                    return Err(malformed(
                        path,
                        "chunk",
                        c.offset,
                        format!(
                            "uncompressed chunk of {} bytes claims {}",
                            h.compressed_size, h.uncompressed_size
                        ),
                    ));
                }
                Box::new(range)
            }
            Codec::Lz4 => Box::new(lz4_flex::frame::FrameDecoder::new(range)),
            Codec::Zstd => {
                let mut d = zstd::stream::read::Decoder::with_buffer(BufReader::with_capacity(
                    STREAM_READ,
                    range,
                ))
                .map_err(|e| fail(e.to_string()))?;
                d.window_log_max(STREAM_WINDOW_LOG)
                    .map_err(|e| fail(e.to_string()))?;
                Box::new(d)
            }
            Codec::Other => {
                return Err(Error::UnsupportedCompression {
                    path: path.to_path_buf(),
                    offset: c.offset,
                    compression,
                })
            }
        };
        Ok(ChunkStream {
            reader,
            path,
            chunk_at: c.offset,
            codec: h.codec,
            pos: 0,
            len: h.uncompressed_size,
            crc: h.uncompressed_crc,
            hasher: crc32fast::Hasher::new(),
            skip_buf: Vec::new(),
        })
    }

    /// Uncompressed bytes read so far.
    pub(crate) fn pos(&self) -> u64 {
        self.pos
    }

    /// The chunk's uncompressed size.
    pub(crate) fn len(&self) -> u64 {
        self.len
    }

    /// The error for a decompressor that failed or ended early.
    fn decompress_error(&self, detail: String) -> Error {
        Error::Decompress {
            path: self.path.to_path_buf(),
            offset: self.chunk_at,
            compression: self.codec.name(),
            detail,
        }
    }

    /// A read error: the file's own error when it is one, else the decompressor's.
    fn read_error(&self, e: std::io::Error) -> Error {
        match e.into_inner().map(|inner| inner.downcast::<Error>()) {
            Some(Ok(file_error)) => *file_error,
            Some(Err(other)) => self.decompress_error(other.to_string()),
            None => self.decompress_error("read error".into()),
        }
    }

    /// Fills `buf` with the next bytes; they must lie within the chunk's stated size.
    pub(crate) fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), Error> {
        if self.pos + buf.len() as u64 > self.len {
            return Err(malformed(
                self.path,
                "chunk",
                self.chunk_at,
                "chunk ends inside a record",
            ));
        }
        let mut got = 0;
        while got < buf.len() {
            match self.reader.read(&mut buf[got..]) {
                Ok(0) => {
                    return Err(self.decompress_error(format!(
                        "decompressed to {} bytes, the chunk says {}",
                        self.pos + got as u64,
                        self.len
                    )))
                }
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.read_error(e)),
            }
        }
        self.hasher.update(buf);
        self.pos += buf.len() as u64;
        Ok(())
    }

    /// Reads and drops the next `n` bytes.
    pub(crate) fn skip(&mut self, mut n: u64) -> Result<(), Error> {
        let mut scratch = std::mem::take(&mut self.skip_buf);
        scratch.resize(64 << 10, 0);
        let r = (|| {
            while n > 0 {
                let k = n.min(scratch.len() as u64) as usize;
                self.read_exact(&mut scratch[..k])?;
                n -= k as u64;
            }
            Ok(())
        })();
        self.skip_buf = scratch;
        r
    }

    /// Reads the rest of the chunk and checks that it ends at its stated size and matches
    /// its CRC (when it has one).
    pub(crate) fn finish(mut self) -> Result<(), Error> {
        self.skip(self.len - self.pos)?;
        let mut probe = [0u8; 1];
        loop {
            match self.reader.read(&mut probe) {
                Ok(0) => break,
                Ok(_) => {
                    return Err(self.decompress_error(
                        "decompressed data longer than the chunk's uncompressed size".into(),
                    ))
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.read_error(e)),
            }
        }
        let computed = self.hasher.clone().finalize();
        if self.crc != 0 && computed != self.crc {
            return Err(Error::BadCrc {
                path: self.path.to_path_buf(),
                what: "chunk",
                offset: self.chunk_at,
                stored: self.crc,
                computed,
            });
        }
        Ok(())
    }
}

/// Calls `f(offset, opcode, body, body_len)` for every record of chunk `c`, in order, and
/// checks the chunk's CRC. A chunk that fits the budget ([`holdable`]) is read whole into
/// `buf` and every body is given whole; a larger one is streamed, and `whole(opcode)` says
/// which bodies are read whole (at most
/// [`MAX_CHUNK_CACHE_BYTES`](crate::limits::MAX_CHUNK_CACHE_BYTES)) and which only as far as
/// their first `prefix` bytes. A record cut by the chunk's end is
/// a malformed chunk.
pub(crate) fn for_each_record(
    src: &FileSource,
    c: &ChunkInfo,
    unpacker: &mut Unpacker,
    buf: &mut Vec<u8>,
    whole: impl Fn(u8) -> bool,
    prefix: usize,
    mut f: impl FnMut(u64, u8, &[u8], u64) -> Result<(), Error>,
) -> Result<(), Error> {
    let path = src.path();
    let cut = || malformed(path, "chunk", c.offset, "chunk ends inside a record");
    let (h, _) = read_chunk_header(src, c.offset, c.body_len, &mut unpacker.head)?;
    if holdable(&h, MAX_CHUNK_CACHE_BYTES) {
        let n = unpacker.load(src, c, buf)?;
        for item in walk(&buf[..n]) {
            let (at, opcode, body) = item.map_err(|_| cut())?;
            f(at as u64, opcode, body, body.len() as u64)?;
        }
        return Ok(());
    }
    let mut s = ChunkStream::open(src, c, &mut unpacker.head)?;
    let mut body = Vec::new();
    while s.pos() < s.len() {
        let at = s.pos();
        let mut p = [0u8; RECORD_PREFIX as usize];
        s.read_exact(&mut p)?;
        let len = u64::from_le_bytes(p[1..].try_into().expect("8 bytes"));
        if len > s.len() - s.pos() {
            return Err(cut());
        }
        let want = if whole(p[0]) {
            if len > MAX_CHUNK_CACHE_BYTES {
                return Err(Error::TooLarge {
                    path: path.to_path_buf(),
                    what: "record in a streamed chunk",
                    offset: c.offset,
                    size: len,
                    max: MAX_CHUNK_CACHE_BYTES,
                });
            }
            len
        } else {
            len.min(prefix as u64)
        };
        body.resize(want as usize, 0);
        s.read_exact(&mut body)?;
        s.skip(len - want)?;
        f(at, p[0], &body, len)?;
    }
    s.finish()
}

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
    pub(crate) head: Vec<u8>,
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
    /// Bytes its buffers hold (the stored bytes of the last compressed chunk it read).
    pub(crate) fn held(&self) -> u64 {
        self.packed.len() as u64
    }

    /// Drops its buffer of stored bytes.
    pub(crate) fn release(&mut self) {
        self.packed = Vec::new();
    }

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
                    return Err(malformed(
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

/// Reads and checks the header of the chunk record at `record_at` whose body is `body_len`
/// bytes long; also returns the compression name when it is not one this reader supports.
/// `scratch` is a reused buffer.
pub(crate) fn read_chunk_header(
    src: &FileSource,
    record_at: u64,
    body_len: u64,
    scratch: &mut Vec<u8>,
) -> Result<(ChunkHeader, String), Error> {
    let path = src.path();
    let bad = |d: String| malformed(path, "chunk", record_at, d);
    let body_at = record_at + RECORD_PREFIX;
    let head_len = body_len.min(CHUNK_FIXED_LEN + MAX_COMPRESSION_NAME + 8);
    let head = src.read_into(body_at, head_len as usize, scratch)?;
    let short = || bad(format!("chunk header cut short ({body_len} byte record)"));
    let uncompressed_size = le_u64(head, 16).ok_or_else(short)?;
    let uncompressed_crc = le_u32(head, 24).ok_or_else(short)?;
    let name_len = u64::from(le_u32(head, 28).ok_or_else(short)?);
    if name_len > MAX_COMPRESSION_NAME {
        return Err(bad(format!("compression name of {name_len} bytes")));
    }
    let name_at = CHUNK_FIXED_LEN as usize;
    let name = head
        .get(name_at..name_at + name_len as usize)
        .ok_or_else(short)?;
    let codec = Codec::from_name(name);
    // The name is kept only for the error about it (no allocation per chunk otherwise).
    let compression = if codec == Codec::Other {
        String::from_utf8_lossy(name).into_owned()
    } else {
        String::new()
    };
    let size_at = name_at + name_len as usize;
    let compressed_size = le_u64(head, size_at).ok_or_else(short)?;
    let data_at = size_at as u64 + 8;
    if compressed_size > body_len - data_at {
        return Err(bad(format!(
            "compressed size {compressed_size} exceeds the {} bytes in the record",
            body_len - data_at
        )));
    }
    Ok((
        ChunkHeader {
            uncompressed_size,
            uncompressed_crc,
            codec,
            data_at,
            compressed_size,
        },
        compression,
    ))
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
