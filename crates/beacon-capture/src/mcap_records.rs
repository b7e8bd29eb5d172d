//! The MCAP record layout this crate reads by hand: the magic, record prefixes, message record
//! bodies, chunk headers and compressions, a walker over a buffer of records, and the error for
//! a record that is not what its layout says.
//!
//! Both the index ([`crate::mcap_index`]) and the chunk unpacking ([`crate::unpack`]) build on
//! it; it reads no file itself.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::op;

use crate::Error;

/// The MCAP magic, at the start and at the end of every complete file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode and length before every record body.
pub(crate) const RECORD_PREFIX: u64 = 1 + 8;
/// channel_id, sequence, log_time, publish_time.
pub(crate) const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;
/// message_start_time, message_end_time, uncompressed_size, uncompressed_crc, compression
/// length: the chunk body before the compression name.
pub(crate) const CHUNK_FIXED_LEN: u64 = 8 + 8 + 8 + 4 + 4;
/// A chunk's compression name is a short word; more is a corrupt length.
pub(crate) const MAX_COMPRESSION_NAME: u64 = 64;
/// How a chunk's records are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Codec {
    None,
    Lz4,
    Zstd,
    /// A compression this reader does not support (named in the error when it is loaded).
    Other,
}

impl Codec {
    pub(crate) fn from_name(name: &[u8]) -> Codec {
        match name {
            b"" => Codec::None,
            b"lz4" => Codec::Lz4,
            b"zstd" => Codec::Zstd,
            _ => Codec::Other,
        }
    }

    pub(crate) fn name(self) -> &'static str {
        match self {
            Codec::None => "uncompressed",
            Codec::Lz4 => "lz4",
            Codec::Zstd => "zstd",
            Codec::Other => "unsupported",
        }
    }
}

/// Where a chunk record lies.
#[derive(Debug, Clone)]
pub(crate) struct ChunkInfo {
    /// The file (index into the capture's files).
    pub file: u16,
    /// File offset of the chunk record (its opcode byte).
    pub offset: u64,
    /// Length of the record body.
    pub body_len: u64,
    /// From the chunk index or the chunk header; the header is checked when the chunk is read.
    pub codec: Codec,
    /// From the chunk index: the message index record of each channel; empty when the file has
    /// none for this chunk.
    pub message_index_offsets: BTreeMap<u16, u64>,
}

impl ChunkInfo {
    /// File offset of the records of an uncompressed chunk (empty compression name).
    pub(crate) fn uncompressed_records_at(&self) -> u64 {
        self.offset + RECORD_PREFIX + CHUNK_FIXED_LEN + 8
    }
}

/// The header of a chunk record, parsed from the first bytes of its body.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChunkHeader {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub codec: Codec,
    /// Offset of the stored records in the body.
    pub data_at: u64,
    pub compressed_size: u64,
}

/// The error for a record at `offset` that is not what its layout says.
pub(crate) fn malformed(
    path: &Path,
    what: &'static str,
    offset: u64,
    detail: impl ToString,
) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        what,
        offset,
        detail: detail.to_string(),
    }
}

pub(crate) fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at.checked_add(8)?)?
        .try_into()
        .ok()
        .map(u64::from_le_bytes)
}

pub(crate) fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at.checked_add(4)?)?
        .try_into()
        .ok()
        .map(u32::from_le_bytes)
}

/// Walks the records of a buffer; each item is (offset of the record, opcode, body).
pub(crate) struct RecordWalker<'b> {
    buf: &'b [u8],
    pos: usize,
}

/// A record whose length runs past the end of its buffer, at this offset.
pub(crate) struct CutRecord(pub usize);

impl<'b> Iterator for RecordWalker<'b> {
    type Item = Result<(usize, u8, &'b [u8]), CutRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.pos >= self.buf.len() {
            return None;
        }
        let at = self.pos;
        let item = (|| {
            let opcode = *self.buf.get(at)?;
            let len = usize::try_from(le_u64(self.buf, at + 1)?).ok()?;
            let start = at + RECORD_PREFIX as usize;
            let stop = start.checked_add(len).filter(|&s| s <= self.buf.len())?;
            Some((opcode, start..stop))
        })();
        match item {
            Some((opcode, body)) => {
                self.pos = body.end;
                Some(Ok((at, opcode, &self.buf[body])))
            }
            None => {
                self.pos = self.buf.len();
                Some(Err(CutRecord(at)))
            }
        }
    }
}

pub(crate) fn walk(buf: &[u8]) -> RecordWalker<'_> {
    RecordWalker { buf, pos: 0 }
}

/// A message record body's channel and log time, and its payload.
pub(crate) fn message_body(body: &[u8]) -> Result<(u16, u64, &[u8]), &'static str> {
    if body.len() < MESSAGE_HEADER_LEN {
        return Err("message record shorter than its header");
    }
    let channel = u16::from_le_bytes([body[0], body[1]]);
    let t = le_u64(body, 6).ok_or("message record shorter than its header")?;
    Ok((channel, t, &body[MESSAGE_HEADER_LEN..]))
}

/// The message record at `offset` of a chunk's records: channel, log time, payload.
pub(crate) fn message_at(buf: &[u8], offset: usize) -> Result<(u16, u64, &[u8]), &'static str> {
    if buf.get(offset) != Some(&op::MESSAGE) {
        return Err("the message index points at a record that is not a message");
    }
    let len = le_u64(buf, offset + 1).ok_or("message record cut short")?;
    let start = offset + RECORD_PREFIX as usize;
    let body = usize::try_from(len)
        .ok()
        .and_then(|l| buf.get(start..start.checked_add(l)?))
        .ok_or("message record runs past the end of its chunk")?;
    message_body(body)
}
