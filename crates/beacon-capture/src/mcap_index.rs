//! Opening an MCAP file: its summary (or a scan of its records), channels and schemas wherever
//! the file holds them, chunk locations, message counts, and the message locations of chosen
//! channels from the message indexes.
//!
//! Every size is checked against the bytes present and [`crate::limits`] before it is read;
//! nothing is mapped (see [`crate::source`]).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

use mcap::records::{op, Record};

use crate::limits::MAX_RECORD_BYTES;
use crate::mcap_records::{
    le_u32, le_u64, malformed, message_body, walk, ChunkInfo, Codec, CutRecord, CHUNK_FIXED_LEN,
    MAGIC, MESSAGE_HEADER_LEN, RECORD_PREFIX,
};
use crate::source::FileSource;
use crate::unpack::{for_each_record, read_chunk_header, Unpacker};
use crate::Error;

/// Opcode, length and the three footer fields.
const FOOTER_RECORD_LEN: u64 = 1 + 8 + 8 + 8 + 4;
/// The message location of a message outside any chunk.
pub(crate) const TOP_LEVEL: u32 = u32::MAX;

/// One channel of a capture, as its Channel and Schema records describe it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The channel id in the file (in a rosbag2 folder: in the first file that has it).
    pub id: u16,
    /// The topic.
    pub topic: String,
    /// The message encoding (`cdr`, `json`, ...).
    pub message_encoding: String,
    /// The schema name (empty for a channel without schema, or whose schema the file lacks).
    pub schema_name: String,
    /// The schema encoding (`ros2msg`, `jsonschema`, ...; empty without schema).
    pub schema_encoding: String,
    /// Messages on this channel: from the Statistics record, else counted from the message
    /// indexes (or the records themselves in files without indexes).
    pub message_count: Option<u64>,
}

/// A message location: channel, log time, chunk (global index, or [`TOP_LEVEL`]) and the
/// offset of its record in the chunk's records (or in the file).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Located {
    pub channel: u16,
    pub t: u64,
    pub chunk: u32,
    pub offset: u64,
}

/// What opening one file found.
#[derive(Debug)]
pub(crate) struct IndexedFile {
    pub src: FileSource,
    /// Channels by id, with their schema names filled in and message counts.
    pub channels: BTreeMap<u16, ChannelInfo>,
    /// Messages whose locations are known without message indexes (outside chunks, in chunks
    /// without message indexes, or everything for a scanned file), all channels.
    pub scanned: Vec<Located>,
    /// Where the records stop, for a truncated file opened with `allow_truncated`.
    pub truncated_at: Option<u64>,
}

/// `mcap::parse_record` of the records this reader parses with it, after checking that every
/// length-prefixed string in them fits the record: the mcap crate reserves a string's claimed
/// length before reading it, so a 100-byte record claiming a 4 GiB name would allocate 4 GiB
/// (found by the `mcap` fuzz target). The error says what does not fit.
fn parse_record(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    let mut at = 0usize;
    let skip = |at: &mut usize, n: usize| -> Result<(), String> {
        *at = at
            .checked_add(n)
            .filter(|&e| e <= body.len())
            .ok_or_else(|| "record ends inside a field".to_string())?;
        Ok(())
    };
    let string = |at: &mut usize, field: &str| -> Result<(), String> {
        let len = le_u32(body, *at).ok_or("record ends inside a string length")? as usize;
        *at += 4;
        if len > body.len() - *at {
            return Err(format!(
                "{field} claims {len} bytes, {} are left in the record",
                body.len() - *at
            ));
        }
        *at += len;
        Ok(())
    };
    match opcode {
        op::SCHEMA => {
            skip(&mut at, 2)?;
            string(&mut at, "schema name")?;
            string(&mut at, "schema encoding")?;
        }
        op::CHANNEL => {
            skip(&mut at, 4)?;
            string(&mut at, "topic")?;
            string(&mut at, "message encoding")?;
            let map_len = le_u32(body, at).ok_or("record ends inside the metadata length")?;
            at += 4;
            let end = at
                .checked_add(map_len as usize)
                .filter(|&e| e <= body.len())
                .ok_or("metadata runs past the end of the record")?;
            while at < end {
                string(&mut at, "metadata key")?;
                string(&mut at, "metadata value")?;
            }
        }
        op::CHUNK_INDEX => {
            skip(&mut at, 32)?;
            let map_len = le_u32(body, at).ok_or("record ends inside the offsets length")?;
            skip(&mut at, 4 + map_len as usize)?;
            skip(&mut at, 8)?;
            string(&mut at, "compression")?;
        }
        _ => {}
    }
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// Schema and Channel records: read whole from a streamed chunk (other records only as far as
/// the caller needs).
fn is_definition(opcode: u8) -> bool {
    opcode == op::SCHEMA || opcode == op::CHANNEL
}

/// Reads the record at file offset `at`: its opcode and body length, checked against the file.
fn record_prefix(src: &FileSource, at: u64, end: u64) -> Result<Option<(u8, u64)>, u64> {
    let mut p = [0u8; RECORD_PREFIX as usize];
    if at + RECORD_PREFIX > end || src.read_at(at, &mut p).is_err() {
        return Err(at);
    }
    let len = u64::from_le_bytes(p[1..9].try_into().expect("8 bytes"));
    if len > end - at - RECORD_PREFIX {
        return Err(at);
    }
    Ok(Some((p[0], len)))
}

/// Reads a record body of `len` bytes (checked against [`MAX_RECORD_BYTES`]) into `buf`.
fn record_body<'b>(
    src: &FileSource,
    at: u64,
    len: u64,
    what: &'static str,
    buf: &'b mut Vec<u8>,
) -> Result<&'b [u8], Error> {
    if len > MAX_RECORD_BYTES {
        return Err(Error::TooLarge {
            path: src.path().to_path_buf(),
            what,
            offset: at,
            size: len,
            max: MAX_RECORD_BYTES,
        });
    }
    src.read_into(at + RECORD_PREFIX, len as usize, buf)
}

/// Schemas and channels collected from records.
#[derive(Default)]
struct Catalog {
    schemas: HashMap<u16, (String, String)>,
    channels: BTreeMap<u16, (u16, String, String)>,
    counts: BTreeMap<u16, u64>,
}

impl Catalog {
    /// Takes a Schema or Channel record (other opcodes are ignored); the first of each id wins.
    fn take(&mut self, path: &Path, at: u64, opcode: u8, body: &[u8]) -> Result<(), Error> {
        if opcode != op::SCHEMA && opcode != op::CHANNEL {
            return Ok(());
        }
        let what = if opcode == op::SCHEMA {
            "schema record"
        } else {
            "channel record"
        };
        match parse_record(opcode, body).map_err(|e| malformed(path, what, at, e))? {
            Record::Schema { header, .. } => {
                self.schemas
                    .entry(header.id)
                    .or_insert((header.name, header.encoding));
            }
            Record::Channel(c) => {
                self.channels
                    .entry(c.id)
                    .or_insert((c.schema_id, c.topic, c.message_encoding));
            }
            _ => {}
        }
        Ok(())
    }

    /// Channel ids in `wanted` not described yet, and schema ids of known channels not found
    /// yet.
    fn missing(&self, wanted: &BTreeSet<u16>) -> (BTreeSet<u16>, BTreeSet<u16>) {
        let channels = wanted
            .iter()
            .filter(|id| !self.channels.contains_key(id))
            .copied()
            .collect();
        let schemas = self
            .channels
            .values()
            .map(|c| c.0)
            .filter(|&s| s != 0 && !self.schemas.contains_key(&s))
            .collect();
        (channels, schemas)
    }

    fn into_channels(self) -> BTreeMap<u16, ChannelInfo> {
        let Catalog {
            schemas,
            channels,
            counts,
        } = self;
        channels
            .into_iter()
            .map(|(id, (schema_id, topic, message_encoding))| {
                let (schema_name, schema_encoding) =
                    schemas.get(&schema_id).cloned().unwrap_or_default();
                let info = ChannelInfo {
                    id,
                    topic,
                    message_encoding,
                    schema_name,
                    schema_encoding,
                    message_count: Some(counts.get(&id).copied().unwrap_or(0)),
                };
                (id, info)
            })
            .collect()
    }
}

/// Opens one MCAP file: reads its summary or scans it. `file` is its index in the capture;
/// chunks found are appended to `chunks` (their global indices are what [`Located`] uses).
pub(crate) fn index_file(
    src: FileSource,
    file: u16,
    allow_truncated: bool,
    chunks: &mut Vec<ChunkInfo>,
    unpacker: &mut Unpacker,
) -> Result<IndexedFile, Error> {
    let path = src.path().to_path_buf();
    let len = src.len();
    if len == 0 {
        return Err(Error::NotMcap { path });
    }
    let mut head = [0u8; 8];
    let n = head.len().min(len as usize);
    src.read_at(0, &mut head[..n])?;
    if &head[..n] != MAGIC {
        if MAGIC.starts_with(&head[..n]) {
            return Err(Error::Truncated {
                path,
                offset: len,
                detail: "file ends inside the leading magic".into(),
            });
        }
        return Err(Error::NotMcap { path });
    }
    let first_chunk = chunks.len();
    let mut buf = Vec::new();
    let footer_at = footer_position(&src)?;
    if let Some(footer_at) = footer_at {
        if let Some((channels, scanned)) =
            read_summary(&src, footer_at, file, chunks, unpacker, &mut buf)?
        {
            return Ok(IndexedFile {
                src,
                channels,
                scanned,
                truncated_at: None,
            });
        }
        // No usable summary: scan the data section.
        chunks.truncate(first_chunk);
        let (catalog, scanned, _) = scan(&src, file, footer_at, false, chunks, unpacker, &mut buf)?;
        return Ok(IndexedFile {
            src,
            channels: catalog.into_channels(),
            scanned,
            truncated_at: None,
        });
    }
    if !allow_truncated {
        let cut = first_cut(&src);
        return Err(Error::Truncated {
            path,
            offset: cut,
            detail: if cut < len {
                "record runs past the end of the file".into()
            } else {
                "no footer and closing magic at the end of the file".into()
            },
        });
    }
    let (catalog, scanned, cut) = scan(&src, file, len, true, chunks, unpacker, &mut buf)?;
    Ok(IndexedFile {
        src,
        channels: catalog.into_channels(),
        scanned,
        truncated_at: Some(cut.unwrap_or(len)),
    })
}

/// The footer's file offset when the file ends with a footer record and the magic.
fn footer_position(src: &FileSource) -> Result<Option<u64>, Error> {
    let len = src.len();
    if len < MAGIC.len() as u64 * 2 + FOOTER_RECORD_LEN {
        return Ok(None);
    }
    let at = len - MAGIC.len() as u64 - FOOTER_RECORD_LEN;
    let mut tail = [0u8; FOOTER_RECORD_LEN as usize + 8];
    src.read_at(at, &mut tail)?;
    let ok = tail.ends_with(MAGIC) && tail[0] == op::FOOTER && le_u64(&tail, 1) == Some(20);
    Ok(ok.then_some(at))
}

/// Where the first record that runs past the end of the file starts (the file length if none).
fn first_cut(src: &FileSource) -> u64 {
    let mut at = MAGIC.len() as u64;
    loop {
        match record_prefix(src, at, src.len()) {
            Ok(Some((_, len))) => at += RECORD_PREFIX + len,
            Ok(None) => return src.len(),
            Err(cut) => return cut.min(src.len()),
        }
        if at >= src.len() {
            return src.len();
        }
    }
}

/// What a summary gives: the channels and the messages found outside message indexes.
type SummaryInfo = (BTreeMap<u16, ChannelInfo>, Vec<Located>);

/// Reads the summary section; `None` when the file has none usable (no chunk indexes or no
/// channels), in which case the caller scans the data section.
fn read_summary(
    src: &FileSource,
    footer_at: u64,
    file: u16,
    chunks: &mut Vec<ChunkInfo>,
    unpacker: &mut Unpacker,
    buf: &mut Vec<u8>,
) -> Result<Option<SummaryInfo>, Error> {
    let path = src.path();
    let mut footer = [0u8; 20];
    src.read_at(footer_at + RECORD_PREFIX, &mut footer)?;
    let summary_start = le_u64(&footer, 0).unwrap_or(0);
    let summary_crc = le_u32(&footer, 16).unwrap_or(0);
    if summary_start == 0 {
        return Ok(None);
    }
    if summary_start < MAGIC.len() as u64 || summary_start > footer_at {
        return Err(malformed(
            path,
            "footer",
            footer_at,
            format!("summary start {summary_start} out of range"),
        ));
    }
    let summary_len = footer_at - summary_start;
    if summary_len > MAX_RECORD_BYTES {
        return Err(Error::TooLarge {
            path: path.to_path_buf(),
            what: "summary section",
            offset: summary_start,
            size: summary_len,
            max: MAX_RECORD_BYTES,
        });
    }
    // The CRC covers the summary section and the footer up to its CRC field.
    let covered = summary_len + RECORD_PREFIX + 16;
    let bytes = src.read_into(summary_start, covered as usize, buf)?;
    if summary_crc != 0 {
        let computed = crc32fast::hash(bytes);
        if computed != summary_crc {
            return Err(Error::BadCrc {
                path: path.to_path_buf(),
                what: "summary section",
                offset: summary_start,
                stored: summary_crc,
                computed,
            });
        }
    }
    let mut catalog = Catalog::default();
    let mut chunk_indexes = Vec::new();
    let mut counts_known = false;
    for item in walk(&bytes[..summary_len as usize]) {
        let (at, opcode, body) = item.map_err(|CutRecord(at)| {
            malformed(
                path,
                "summary section",
                summary_start + at as u64,
                "record runs past the footer",
            )
        })?;
        let at = summary_start + at as u64;
        match opcode {
            op::SCHEMA | op::CHANNEL => catalog.take(path, at, opcode, body)?,
            op::CHUNK_INDEX | op::STATISTICS => {
                let what = if opcode == op::CHUNK_INDEX {
                    "chunk index"
                } else {
                    "statistics"
                };
                match parse_record(opcode, body).map_err(|e| malformed(path, what, at, e))? {
                    Record::ChunkIndex(ci) => chunk_indexes.push((at, ci)),
                    Record::Statistics(s) => {
                        catalog.counts = s.channel_message_counts;
                        counts_known = true;
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }
    if chunk_indexes.is_empty() || catalog.channels.is_empty() {
        return Ok(None);
    }
    chunk_indexes.sort_by_key(|(_, ci)| ci.chunk_start_offset);
    let first_chunk = chunks.len();
    let wanted = push_chunks(path, file, summary_start, &chunk_indexes, chunks)?;

    // Schemas (and channels) that the summary does not repeat: look for them in the data
    // section, where they come before the first message that uses them.
    let (miss_channels, miss_schemas) = catalog.missing(&wanted);
    if !miss_channels.is_empty() || !miss_schemas.is_empty() {
        find_definitions(src, summary_start, &mut catalog, &wanted, unpacker, buf)?;
    }

    // Messages of chunks without message indexes, and message counts when the file has no
    // Statistics record.
    let mut scanned = Vec::new();
    let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
    for (k, c) in chunks.iter().enumerate().skip(first_chunk) {
        if c.message_index_offsets.is_empty() {
            let skip_bodies = |_| false;
            for_each_record(
                src,
                c,
                unpacker,
                buf,
                skip_bodies,
                MESSAGE_HEADER_LEN,
                |offset, opcode, body, _| {
                    if opcode == op::MESSAGE {
                        let (channel, t, _) = message_body(body)
                            .map_err(|d| malformed(path, "message", c.offset, d))?;
                        *counts.entry(channel).or_default() += 1;
                        scanned.push(Located {
                            channel,
                            t,
                            chunk: k as u32,
                            offset,
                        });
                    }
                    Ok(())
                },
            )?;
        } else if !counts_known {
            for (&channel, &at) in &c.message_index_offsets {
                *counts.entry(channel).or_default() += message_index_count(src, at, channel)?;
            }
        }
    }
    if !counts_known {
        catalog.counts = counts;
    }
    Ok(Some((catalog.into_channels(), scanned)))
}

/// Appends the chunks of a summary's chunk indexes (`(record offset, index)`, in file order) to
/// `chunks`, each checked to lie in the data section before `summary_start`; returns the
/// channels that have message indexes.
fn push_chunks(
    path: &Path,
    file: u16,
    summary_start: u64,
    chunk_indexes: &[(u64, mcap::records::ChunkIndex)],
    chunks: &mut Vec<ChunkInfo>,
) -> Result<BTreeSet<u16>, Error> {
    let mut wanted = BTreeSet::new();
    for (at, ci) in chunk_indexes {
        if ci.chunk_start_offset < MAGIC.len() as u64
            || ci.chunk_length < RECORD_PREFIX + CHUNK_FIXED_LEN + 8
            || ci
                .chunk_start_offset
                .checked_add(ci.chunk_length)
                .is_none_or(|e| e > summary_start)
        {
            return Err(malformed(
                path,
                "chunk index",
                *at,
                "chunk outside the data section",
            ));
        }
        wanted.extend(ci.message_index_offsets.keys().copied());
        chunks.push(ChunkInfo {
            file,
            offset: ci.chunk_start_offset,
            body_len: ci.chunk_length - RECORD_PREFIX,
            codec: Codec::from_name(ci.compression.as_bytes()),
            message_index_offsets: ci.message_index_offsets.clone(),
        });
    }
    Ok(wanted)
}

/// The number of entries of the MessageIndex record at `at`, from its header alone.
fn message_index_count(src: &FileSource, at: u64, channel: u16) -> Result<u64, Error> {
    let bad = |d: &str| malformed(src.path(), "message index", at, d);
    let mut h = [0u8; RECORD_PREFIX as usize + 6];
    if at.checked_add(h.len() as u64).is_none_or(|e| e > src.len()) {
        return Err(bad("offset past the end of the file"));
    }
    src.read_at(at, &mut h)?;
    let len = le_u64(&h, 1).unwrap_or(0);
    let array = u64::from(le_u32(&h, 11).unwrap_or(0));
    if h[0] != op::MESSAGE_INDEX || u16::from_le_bytes([h[9], h[10]]) != channel {
        return Err(bad(
            "chunk index points at a record that is not this channel's message index",
        ));
    }
    if array % 16 != 0 || array + 6 > len {
        return Err(bad("entry array length does not fit the record"));
    }
    Ok(array / 16)
}

/// The entries (log time, offset in the chunk's records) of the MessageIndex record at `at`.
pub(crate) fn message_index(
    src: &FileSource,
    at: u64,
    channel: u16,
    buf: &mut Vec<u8>,
) -> Result<Vec<(u64, u64)>, Error> {
    let bad = |d: &str| malformed(src.path(), "message index", at, d);
    let (opcode, len) = match record_prefix(src, at, src.len()) {
        Ok(Some(p)) => p,
        _ => return Err(bad("record runs past the end of the file")),
    };
    if opcode != op::MESSAGE_INDEX {
        return Err(bad(
            "chunk index points at a record that is not a message index",
        ));
    }
    let body = record_body(src, at, len, "message index", buf)?;
    match parse_record(opcode, body).map_err(|e| bad(&e))? {
        Record::MessageIndex(mi) if mi.channel_id == channel => Ok(mi
            .records
            .into_iter()
            .map(|e| (e.log_time, e.offset))
            .collect()),
        _ => Err(bad("message index of another channel")),
    }
}

/// Looks through the data section (top-level records and chunks, in file order) for the
/// Schema and Channel records the summary lacks; stops once they are all found. A chunk that
/// cannot be read is passed over (its frames report the damage when they are read).
fn find_definitions(
    src: &FileSource,
    end: u64,
    catalog: &mut Catalog,
    wanted: &BTreeSet<u16>,
    unpacker: &mut Unpacker,
    buf: &mut Vec<u8>,
) -> Result<(), Error> {
    let path = src.path();
    let mut at = MAGIC.len() as u64;
    let mut body = Vec::new();
    while at < end {
        let Ok(Some((opcode, len))) = record_prefix(src, at, end) else {
            break;
        };
        match opcode {
            op::SCHEMA | op::CHANNEL => {
                let b = record_body(src, at, len, "schema or channel record", &mut body)?;
                catalog.take(path, at, opcode, b)?;
            }
            op::CHUNK => {
                let c = ChunkInfo {
                    file: 0,
                    offset: at,
                    body_len: len,
                    codec: Codec::None,
                    message_index_offsets: BTreeMap::new(),
                };
                // A bad definition is an error; a chunk that cannot be read is passed over.
                let mut bad_definition = None;
                let _ = for_each_record(
                    src,
                    &c,
                    unpacker,
                    buf,
                    is_definition,
                    0,
                    |rat, rop, rbody, _| {
                        if is_definition(rop) {
                            if let Err(e) = catalog.take(path, at + rat, rop, rbody) {
                                bad_definition = Some(e);
                                return Err(Error::NotMcap {
                                    path: path.to_path_buf(),
                                });
                            }
                        }
                        Ok(())
                    },
                );
                if let Some(e) = bad_definition {
                    return Err(e);
                }
            }
            op::DATA_END | op::FOOTER => break,
            _ => {}
        }
        let (c, s) = catalog.missing(wanted);
        if c.is_empty() && s.is_empty() {
            break;
        }
        at += RECORD_PREFIX + len;
    }
    Ok(())
}

/// Scans the data section from the leading magic to `end` (or to the Data End record):
/// schemas, channels, chunks and every message location. With `tolerate_cut`, a record that
/// runs past the end stops the scan and its offset is returned instead of an error.
fn scan(
    src: &FileSource,
    file: u16,
    end: u64,
    tolerate_cut: bool,
    chunks: &mut Vec<ChunkInfo>,
    unpacker: &mut Unpacker,
    buf: &mut Vec<u8>,
) -> Result<(Catalog, Vec<Located>, Option<u64>), Error> {
    let path = src.path();
    let mut catalog = Catalog::default();
    let mut msgs = Vec::new();
    let mut cut = None;
    let mut at = MAGIC.len() as u64;
    let mut body = Vec::new();
    while at < end {
        let (opcode, len) = match record_prefix(src, at, end) {
            Ok(Some(p)) => p,
            Ok(None) => break,
            Err(c) if tolerate_cut => {
                cut = Some(c);
                break;
            }
            Err(c) => {
                return Err(malformed(
                    path,
                    "data section",
                    c,
                    "record runs past the end of the data section",
                ))
            }
        };
        match opcode {
            op::SCHEMA | op::CHANNEL => {
                let b = record_body(src, at, len, "schema or channel record", &mut body)?;
                catalog.take(path, at, opcode, b)?;
            }
            op::MESSAGE => {
                let mut h = [0u8; MESSAGE_HEADER_LEN];
                if len < MESSAGE_HEADER_LEN as u64 {
                    return Err(malformed(
                        path,
                        "message",
                        at,
                        "record shorter than its header",
                    ));
                }
                src.read_at(at + RECORD_PREFIX, &mut h)?;
                let (channel, t, _) =
                    message_body(&h).map_err(|d| malformed(path, "message", at, d))?;
                *catalog.counts.entry(channel).or_default() += 1;
                msgs.push(Located {
                    channel,
                    t,
                    chunk: TOP_LEVEL,
                    offset: at,
                });
            }
            op::CHUNK => {
                let (header, _) = read_chunk_header(src, at, len, &mut body)?;
                let c = ChunkInfo {
                    file,
                    offset: at,
                    body_len: len,
                    codec: header.codec,
                    message_index_offsets: BTreeMap::new(),
                };
                let k = chunks.len() as u32;
                for_each_record(
                    src,
                    &c,
                    unpacker,
                    buf,
                    is_definition,
                    MESSAGE_HEADER_LEN,
                    |off, iop, ibody, _| {
                        match iop {
                            op::SCHEMA | op::CHANNEL => catalog.take(path, at, iop, ibody)?,
                            op::MESSAGE => {
                                let (channel, t, _) = message_body(ibody)
                                    .map_err(|d| malformed(path, "message", at, d))?;
                                *catalog.counts.entry(channel).or_default() += 1;
                                msgs.push(Located {
                                    channel,
                                    t,
                                    chunk: k,
                                    offset: off,
                                });
                            }
                            _ => {}
                        }
                        Ok(())
                    },
                )?;
                chunks.push(c);
            }
            op::DATA_END | op::FOOTER => break,
            _ => {}
        }
        at += RECORD_PREFIX + len;
    }
    Ok((catalog, msgs, cut))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_string_that_claims_more_than_its_record_is_refused_before_it_is_reserved() {
        // Schema id 1, then a name claiming 4 GiB - 237 bytes in a 19-byte record.
        let mut body = vec![1, 0];
        body.extend_from_slice(&(u32::MAX - 236).to_le_bytes());
        body.extend_from_slice(b"sensor_msgs/x");
        let e = parse_record(op::SCHEMA, &body).unwrap_err();
        assert!(e.contains("schema name claims 4294967059 bytes"), "{e}");
        // A channel whose metadata holds such a string.
        let mut ch = vec![1, 0, 1, 0];
        for s in ["/t", "cdr"] {
            ch.extend_from_slice(&(s.len() as u32).to_le_bytes());
            ch.extend_from_slice(s.as_bytes());
        }
        ch.extend_from_slice(&8u32.to_le_bytes());
        ch.extend_from_slice(&u32::MAX.to_le_bytes());
        ch.extend_from_slice(b"abcd");
        let e = parse_record(op::CHANNEL, &ch).unwrap_err();
        assert!(e.contains("metadata key claims"), "{e}");
        // What fits is parsed as before.
        let mut ok = vec![1, 0];
        for s in ["sensor_msgs/msg/Image", "ros2msg"] {
            ok.extend_from_slice(&(s.len() as u32).to_le_bytes());
            ok.extend_from_slice(s.as_bytes());
        }
        ok.extend_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            parse_record(op::SCHEMA, &ok),
            Ok(Record::Schema { .. })
        ));
    }
}
