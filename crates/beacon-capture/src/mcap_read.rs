//! Memory-mapped MCAP reading: record walking, chunk decompression and frames in `log_time` order.
//!
//! The file is mapped once. Opening reads the summary (schemas, channels, chunk indexes,
//! statistics) and the message indexes of the image channel, and builds a play list: every image
//! message as (log time, chunk, offset in the chunk), sorted by log time. Chunks whose time ranges
//! (of the selected channel's messages) overlap form one group that is held decompressed at once;
//! the common case, chunks in time order, is one chunk per group. Iteration then touches each
//! chunk once: an uncompressed chunk is borrowed straight from the map, an lz4/zstd chunk is
//! decompressed into a buffer that is reused for the next chunk. A file without summary or
//! chunk indexes (and a truncated file with `allow_truncated`) is scanned record by record once
//! at open instead.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::ops::Range;
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use memmap2::Mmap;

use super::{cdr, lz4, Frame, FrameSource, OpenOptions, DEFAULT_IMAGE_TOPIC, IMAGE_SCHEMA_NAME};
use crate::Error;

/// The MCAP magic, at the start and at the end of every complete file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode, length and the three footer fields.
const FOOTER_RECORD_LEN: usize = 1 + 8 + 8 + 8 + 4;
/// Opcode and length before every record body.
const RECORD_PREFIX: usize = 1 + 8;
/// channel_id, sequence, log_time, publish_time.
const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;
/// The play-list slot of a message that lies outside any chunk (read from the map directly).
const TOP_LEVEL: u32 = u32::MAX;

/// One channel of a capture, as its Channel and Schema records describe it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The channel id in the file.
    pub id: u16,
    /// The topic.
    pub topic: String,
    /// The message encoding (`cdr`, `json`, ...).
    pub message_encoding: String,
    /// The schema name (empty for a channel without schema).
    pub schema_name: String,
    /// The schema encoding (`ros2msg`, `jsonschema`, ...; empty without schema).
    pub schema_encoding: String,
    /// Messages on this channel, when the file's statistics or the scan say.
    pub message_count: Option<u64>,
}

impl ChannelInfo {
    fn is_image(&self) -> bool {
        self.schema_name == IMAGE_SCHEMA_NAME
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Codec {
    None,
    Lz4,
    Zstd,
}

impl Codec {
    fn name(self) -> &'static str {
        match self {
            Codec::None => "uncompressed",
            Codec::Lz4 => "lz4",
            Codec::Zstd => "zstd",
        }
    }
}

/// Where a chunk's data lies and how to unpack it.
#[derive(Debug, Clone)]
struct ChunkInfo {
    /// File offset of the chunk record (its opcode byte).
    offset: u64,
    /// The compressed records, as a range of the map.
    data: Range<usize>,
    codec: Codec,
    uncompressed_size: usize,
    uncompressed_crc: u32,
    /// From the chunk index; empty when the file has no message indexes for this chunk.
    message_index_offsets: BTreeMap<u16, u64>,
}

/// A message location found by scanning.
#[derive(Debug, Clone, Copy)]
struct ScannedMessage {
    channel: u16,
    t: u64,
    /// Index into `chunks`, or `TOP_LEVEL`.
    chunk: u32,
    /// Offset of the message record in the chunk's records (or in the file for top level).
    offset: u64,
}

/// A message of the play list.
#[derive(Debug, Clone, Copy)]
struct PlanEntry {
    t: u64,
    offset: u64,
    group: u32,
    /// Position of the message's chunk within its group, or `TOP_LEVEL`.
    slot: u32,
}

/// Messages of some channels in log-time order, with the chunks each group needs.
#[derive(Debug, Clone, Default)]
struct Plan {
    entries: Vec<PlanEntry>,
    /// For each group, a range of `group_chunks`.
    groups: Vec<Range<usize>>,
    /// Chunk indices, group after group.
    group_chunks: Vec<u32>,
}

/// An MCAP capture, memory-mapped, with its image channel chosen.
///
/// ```no_run
/// use beacon_capture::{FrameSource, McapCapture, OpenOptions};
/// let cap = McapCapture::open("run.mcap".as_ref(), &OpenOptions::default())?;
/// let mut frames = cap.frames();
/// while let Some(frame) = frames.next_frame() {
///     let frame = frame?;
///     println!("{} {}x{}", frame.t_ns, frame.width, frame.height);
/// }
/// # Ok::<(), beacon_capture::Error>(())
/// ```
#[derive(Debug)]
pub struct McapCapture {
    path: PathBuf,
    map: Mmap,
    channels: Vec<ChannelInfo>,
    chunks: Vec<ChunkInfo>,
    /// `Some` when the file was scanned (no usable summary, or truncated).
    scanned: Option<Vec<ScannedMessage>>,
    /// Where the records stop, for a truncated file opened with `allow_truncated`.
    truncated_at: Option<u64>,
    topic: String,
    image_channels: Vec<u16>,
    plan: Plan,
}

fn malformed(path: &Path, what: &'static str, offset: u64, detail: impl ToString) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        what,
        offset,
        detail: detail.to_string(),
    }
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at.checked_add(8)?)?
        .try_into()
        .ok()
        .map(u64::from_le_bytes)
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at.checked_add(4)?)?
        .try_into()
        .ok()
        .map(u32::from_le_bytes)
}

/// Walks the records of a byte range; each item is (offset of the record, opcode, body).
struct RecordWalker<'b> {
    buf: &'b [u8],
    pos: usize,
    end: usize,
}

/// A record whose length runs past the end of its buffer, at this offset.
struct CutRecord(usize);

impl<'b> Iterator for RecordWalker<'b> {
    type Item = Result<(usize, u8, &'b [u8]), CutRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.pos >= self.end {
            return None;
        }
        let at = self.pos;
        let item = (|| {
            let opcode = *self.buf.get(at)?;
            let len = usize::try_from(le_u64(self.buf, at + 1)?).ok()?;
            let start = at + RECORD_PREFIX;
            let stop = start.checked_add(len).filter(|&s| s <= self.end)?;
            Some((opcode, start..stop))
        })();
        match item {
            Some((opcode, body)) => {
                self.pos = body.end;
                Some(Ok((at, opcode, &self.buf[body])))
            }
            None => {
                self.pos = self.end;
                Some(Err(CutRecord(at)))
            }
        }
    }
}

fn walk(buf: &[u8], range: Range<usize>) -> RecordWalker<'_> {
    RecordWalker {
        buf,
        pos: range.start,
        end: range.end.min(buf.len()),
    }
}

/// A message record's channel, log time and payload; the error says what is wrong.
fn message_at(buf: &[u8], offset: usize) -> Result<(u16, u64, &[u8]), &'static str> {
    if buf.get(offset) != Some(&op::MESSAGE) {
        return Err("message index points at a record that is not a message");
    }
    let len = le_u64(buf, offset + 1).ok_or("message record cut short")?;
    let start = offset + RECORD_PREFIX;
    let body = usize::try_from(len)
        .ok()
        .and_then(|l| buf.get(start..start.checked_add(l)?))
        .ok_or("message record runs past the end of its chunk")?;
    message_body(body)
}

fn message_body(body: &[u8]) -> Result<(u16, u64, &[u8]), &'static str> {
    if body.len() < MESSAGE_HEADER_LEN {
        return Err("message record shorter than its header");
    }
    let channel = u16::from_le_bytes([body[0], body[1]]);
    let t = le_u64(body, 6).ok_or("message record shorter than its header")?;
    Ok((channel, t, &body[MESSAGE_HEADER_LEN..]))
}

/// Parses a chunk record body by hand (no allocation); `body_at` is the body's file offset.
fn parse_chunk(
    path: &Path,
    record_at: usize,
    body_at: usize,
    body: &[u8],
) -> Result<ChunkInfo, Error> {
    let bad = |d: &str| malformed(path, "chunk", record_at as u64, d);
    let uncompressed_size = le_u64(body, 16).ok_or_else(|| bad("header cut short"))?;
    let uncompressed_crc = le_u32(body, 24).ok_or_else(|| bad("header cut short"))?;
    let name_len = le_u32(body, 28).ok_or_else(|| bad("header cut short"))? as usize;
    let name = body
        .get(32..32 + name_len)
        .ok_or_else(|| bad("compression name cut short"))?;
    let size_at = 32 + name_len;
    let compressed_size = le_u64(body, size_at).ok_or_else(|| bad("header cut short"))?;
    let data_at = size_at + 8;
    let available = (body.len() - data_at.min(body.len())) as u64;
    if compressed_size > available {
        return Err(bad(&format!(
            "compressed size {compressed_size} exceeds the {available} bytes in the record"
        )));
    }
    let codec = match name {
        b"" => Codec::None,
        b"lz4" => Codec::Lz4,
        b"zstd" => Codec::Zstd,
        other => {
            return Err(Error::UnsupportedCompression {
                path: path.to_path_buf(),
                offset: record_at as u64,
                compression: String::from_utf8_lossy(other).into_owned(),
            })
        }
    };
    let uncompressed_size =
        usize::try_from(uncompressed_size).map_err(|_| bad("uncompressed size too large"))?;
    let data = body_at + data_at..body_at + data_at + compressed_size as usize;
    Ok(ChunkInfo {
        offset: record_at as u64,
        data,
        codec,
        uncompressed_size,
        uncompressed_crc,
        message_index_offsets: BTreeMap::new(),
    })
}

/// A reusable buffer for one decompressed chunk, or a range of the map for an uncompressed one.
#[derive(Debug, Default)]
struct Slot {
    buf: Vec<u8>,
    mapped: Option<Range<usize>>,
}

impl Slot {
    fn bytes<'s>(&'s self, map: &'s [u8]) -> &'s [u8] {
        match &self.mapped {
            Some(r) => &map[r.clone()],
            None => &self.buf,
        }
    }
}

/// Decompression state kept across chunks so that steady-state reading allocates nothing.
#[derive(Default)]
struct Unpacker {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

impl std::fmt::Debug for Unpacker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Unpacker")
            .field("zstd", &self.zstd.is_some())
            .finish()
    }
}

impl Unpacker {
    /// Makes `slot` hold the chunk's records and checks the chunk CRC.
    fn load(
        &mut self,
        path: &Path,
        map: &[u8],
        c: &ChunkInfo,
        slot: &mut Slot,
    ) -> Result<(), Error> {
        let packed = &map[c.data.clone()];
        let n = c.uncompressed_size;
        let fail = |detail: String| Error::Decompress {
            path: path.to_path_buf(),
            offset: c.offset,
            compression: c.codec.name(),
            detail,
        };
        // A compressed stream cannot expand beyond these ratios (lz4: one length byte per 255
        // output bytes; zstd: a 4-byte RLE block per 128 KiB), so a larger claim is corrupt and
        // must not make us allocate it.
        let plausible =
            |ratio: usize| n <= packed.len().saturating_mul(ratio).saturating_add(1 << 20);
        match c.codec {
            Codec::None => {
                if packed.len() != n {
                    return Err(malformed(
                        path,
                        "chunk",
                        c.offset,
                        format!("uncompressed chunk of {} bytes claims {n}", packed.len()),
                    ));
                }
                slot.mapped = Some(c.data.clone());
            }
            Codec::Lz4 => {
                if !plausible(256) {
                    return Err(fail(format!("implausible uncompressed size {n}")));
                }
                slot.mapped = None;
                if slot.buf.len() < n {
                    slot.buf
                        .try_reserve(n - slot.buf.len())
                        .map_err(|e| fail(format!("cannot allocate {n} bytes: {e}")))?;
                }
                slot.buf.resize(n, 0);
                lz4::decompress_frames(packed, &mut slot.buf).map_err(|d| fail(d.to_string()))?;
            }
            Codec::Zstd => {
                if !plausible(1 << 15) {
                    return Err(fail(format!("implausible uncompressed size {n}")));
                }
                slot.mapped = None;
                slot.buf.clear();
                slot.buf
                    .try_reserve(n)
                    .map_err(|e| fail(format!("cannot allocate {n} bytes: {e}")))?;
                let dctx = match &mut self.zstd {
                    Some(d) => d,
                    None => self
                        .zstd
                        .insert(zstd::bulk::Decompressor::new().map_err(|e| fail(e.to_string()))?),
                };
                let got = dctx
                    .decompress_to_buffer(packed, &mut slot.buf)
                    .map_err(|e| fail(e.to_string()))?;
                if got != n {
                    return Err(fail(format!(
                        "decompressed to {got} bytes, the chunk says {n}"
                    )));
                }
            }
        }
        if c.uncompressed_crc != 0 {
            let computed = crc32fast::hash(slot.bytes(map));
            if computed != c.uncompressed_crc {
                return Err(Error::BadCrc {
                    path: path.to_path_buf(),
                    what: "chunk",
                    offset: c.offset,
                    stored: c.uncompressed_crc,
                    computed,
                });
            }
        }
        Ok(())
    }
}

/// Schemas and channels collected while reading records.
#[derive(Default)]
struct Catalog {
    schemas: HashMap<u16, (String, String)>,
    channels: BTreeMap<u16, (u16, String, String)>,
    counts: BTreeMap<u16, u64>,
}

impl Catalog {
    /// Takes a Schema or Channel record (other opcodes are ignored).
    fn take(&mut self, path: &Path, at: u64, opcode: u8, body: &[u8]) -> Result<(), Error> {
        if opcode != op::SCHEMA && opcode != op::CHANNEL {
            return Ok(());
        }
        let what = if opcode == op::SCHEMA {
            "schema record"
        } else {
            "channel record"
        };
        match mcap::parse_record(opcode, body).map_err(|e| malformed(path, what, at, e))? {
            Record::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                self.channels
                    .insert(c.id, (c.schema_id, c.topic, c.message_encoding));
            }
            _ => {}
        }
        Ok(())
    }

    fn into_channels(self, counts_known: bool) -> Vec<ChannelInfo> {
        self.channels
            .into_iter()
            .map(|(id, (schema_id, topic, message_encoding))| {
                let (schema_name, schema_encoding) =
                    self.schemas.get(&schema_id).cloned().unwrap_or_default();
                let message_count =
                    counts_known.then(|| self.counts.get(&id).copied().unwrap_or(0));
                ChannelInfo {
                    id,
                    topic,
                    message_encoding,
                    schema_name,
                    schema_encoding,
                    message_count,
                }
            })
            .collect()
    }
}

/// What the summary section gives, if the file has a usable one.
struct SummaryInfo {
    catalog: Catalog,
    chunk_indexes: Vec<mcap::records::ChunkIndex>,
    counts_known: bool,
}

impl McapCapture {
    /// Maps `path`, reads its summary (or scans it) and selects the image topic as
    /// contracts §1 says: `opts.topic`, else `/camera/image_raw`, else the only
    /// `sensor_msgs/msg/Image` channel.
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, Error> {
        let io = |source| Error::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if len == 0 {
            return Err(Error::NotMcap {
                path: path.to_path_buf(),
            });
        }
        // SAFETY: the map is read-only and private to this process; like every mmap reader
        // (the mcap crate's own examples included) we rely on nobody truncating the file while it
        // is open. Every access below is bounds-checked against the map's length.
        #[allow(unsafe_code)]
        let map = unsafe { Mmap::map(&file) }.map_err(io)?;
        let bytes: &[u8] = &map;
        if !bytes.starts_with(MAGIC) {
            if MAGIC.starts_with(bytes) {
                return Err(Error::Truncated {
                    path: path.to_path_buf(),
                    offset: len,
                    detail: "file ends inside the leading magic".into(),
                });
            }
            return Err(Error::NotMcap {
                path: path.to_path_buf(),
            });
        }

        let mut chunks = Vec::new();
        let mut scanned = None;
        let mut truncated_at = None;
        let channels = match footer_summary_start(bytes) {
            Some(footer_at) => match read_summary(path, bytes, footer_at)? {
                Some(summary) => {
                    for ci in &summary.chunk_indexes {
                        let mut c = chunk_at(path, bytes, ci.chunk_start_offset)?;
                        c.message_index_offsets = ci.message_index_offsets.clone();
                        chunks.push(c);
                    }
                    chunks.sort_by_key(|c| c.offset);
                    summary.catalog.into_channels(summary.counts_known)
                }
                None => {
                    let (catalog, msgs, _) = scan(path, bytes, footer_at, false, &mut chunks)?;
                    scanned = Some(msgs);
                    catalog.into_channels(true)
                }
            },
            None => {
                if !opts.allow_truncated {
                    let cut = walk(bytes, MAGIC.len()..bytes.len())
                        .find_map(|r| r.err())
                        .map_or(len, |CutRecord(at)| at as u64);
                    return Err(Error::Truncated {
                        path: path.to_path_buf(),
                        offset: cut,
                        detail: if cut < len {
                            "record runs past the end of the file".into()
                        } else {
                            "no footer and closing magic at the end of the file".into()
                        },
                    });
                }
                let (catalog, msgs, cut) = scan(path, bytes, bytes.len(), true, &mut chunks)?;
                scanned = Some(msgs);
                truncated_at = Some(cut.unwrap_or(len));
                catalog.into_channels(true)
            }
        };

        let channel = select_topic(path, &channels, opts.topic.as_deref())?;
        let topic = channel.topic.clone();
        let image_channels: Vec<u16> = channels
            .iter()
            .filter(|c| c.topic == topic)
            .map(|c| c.id)
            .collect();
        let mut cap = McapCapture {
            path: path.to_path_buf(),
            map,
            channels,
            chunks,
            scanned,
            truncated_at,
            topic,
            image_channels,
            plan: Plan::default(),
        };
        cap.plan = cap.plan_for(&cap.image_channels)?;
        Ok(cap)
    }

    /// The frames of the image topic in `log_time` order.
    pub fn frames(&self) -> McapFrames<'_> {
        McapFrames {
            cursor: Cursor::new(self, &self.plan),
        }
    }

    /// How many image messages the topic has (each becomes a frame or an error).
    pub fn frame_count(&self) -> Option<usize> {
        Some(self.plan.entries.len())
    }

    /// How many chunks the file has.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// The selected image topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// All channels of the file, by channel id.
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    /// For a truncated file opened with `allow_truncated`: the byte offset where the readable
    /// records end.
    pub fn truncated_at(&self) -> Option<u64> {
        self.truncated_at
    }

    /// All messages on `topic` as (log time, text), in log-time order: for the text channels
    /// (`/irbeacon/ground_truth`). A `std_msgs/msg/String` channel (what the writer makes) gives
    /// its `data`; a JSON or other channel (files of older irbeacon versions) its payload.
    pub fn json_messages(&self, topic: &str) -> Result<Vec<(u64, String)>, Error> {
        let ros_string = self.channels.iter().any(|c| {
            c.topic == topic
                && c.schema_name == crate::schemas::STRING.name
                && c.message_encoding == "cdr"
        });
        let mut out = Vec::new();
        self.for_each_message(topic, |index, t, payload| {
            let text = if ros_string {
                crate::ros::decode_message::<crate::messages::StringMsg>(payload)
                    .map_err(|e| Error::BadMessage {
                        path: self.path.clone(),
                        topic: topic.to_string(),
                        index,
                        t_ns: t,
                        detail: e.to_string(),
                    })?
                    .data
            } else {
                std::str::from_utf8(payload)
                    .map_err(|_| Error::NotText {
                        path: self.path.clone(),
                        topic: topic.to_string(),
                        index,
                        t_ns: t,
                    })?
                    .to_string()
            };
            out.push((t, text));
            Ok(())
        })?;
        Ok(out)
    }

    /// Calls `f(index, log_time, payload)` for every message on `topic`, in log-time order
    /// (`index` counts the topic's messages from 0); stops at the first error, its own or `f`'s.
    pub fn for_each_message(
        &self,
        topic: &str,
        mut f: impl FnMut(usize, u64, &[u8]) -> Result<(), Error>,
    ) -> Result<(), Error> {
        let ids: Vec<u16> = self
            .channels
            .iter()
            .filter(|c| c.topic == topic)
            .map(|c| c.id)
            .collect();
        if ids.is_empty() {
            return Err(Error::MissingTopic {
                path: self.path.clone(),
                topic: topic.to_string(),
                topics: self.channels.iter().map(|c| c.topic.clone()).collect(),
            });
        }
        let plan = self.plan_for(&ids)?;
        let mut cursor = Cursor::new(self, &plan);
        while let Some(m) = cursor.next_message() {
            let (index, t, payload) = m?;
            f(index, t, payload)?;
        }
        Ok(())
    }

    /// Builds the play list of the channels `ids`.
    fn plan_for(&self, ids: &[u16]) -> Result<Plan, Error> {
        let mut found: Vec<ScannedMessage> = Vec::new();
        if let Some(msgs) = &self.scanned {
            found.extend(msgs.iter().filter(|m| ids.contains(&m.channel)));
        } else {
            let mut unpacker = Unpacker::default();
            let mut slot = Slot::default();
            for (k, c) in self.chunks.iter().enumerate() {
                if c.message_index_offsets.is_empty() {
                    // No message indexes for this chunk: look inside it.
                    unpacker.load(&self.path, &self.map, c, &mut slot)?;
                    let records = slot.bytes(&self.map);
                    for item in walk(records, 0..records.len()) {
                        let (at, opcode, body) = item.map_err(|_| {
                            malformed(&self.path, "chunk", c.offset, "chunk ends inside a record")
                        })?;
                        if opcode == op::MESSAGE {
                            let (channel, t, _) = message_body(body)
                                .map_err(|d| malformed(&self.path, "message", c.offset, d))?;
                            if ids.contains(&channel) {
                                found.push(ScannedMessage {
                                    channel,
                                    t,
                                    chunk: k as u32,
                                    offset: at as u64,
                                });
                            }
                        }
                    }
                    continue;
                }
                for id in ids {
                    let Some(&at) = c.message_index_offsets.get(id) else {
                        continue;
                    };
                    for e in self.message_index(at, *id)? {
                        found.push(ScannedMessage {
                            channel: *id,
                            t: e.log_time,
                            chunk: k as u32,
                            offset: e.offset,
                        });
                    }
                }
            }
        }
        Ok(self.group(found))
    }

    /// Reads the MessageIndex record at `at` (of channel `id`).
    fn message_index(
        &self,
        at: u64,
        id: u16,
    ) -> Result<Vec<mcap::records::MessageIndexEntry>, Error> {
        let bad = |d: &str| malformed(&self.path, "message index", at, d);
        let start = usize::try_from(at).map_err(|_| bad("offset out of range"))?;
        let (_, opcode, body) = walk(&self.map, start..self.map.len())
            .next()
            .ok_or_else(|| bad("offset past the end of the file"))?
            .map_err(|_| bad("record runs past the end of the file"))?;
        if opcode != op::MESSAGE_INDEX {
            return Err(bad(
                "chunk index points at a record that is not a message index",
            ));
        }
        match mcap::parse_record(opcode, body).map_err(|e| bad(&e.to_string()))? {
            Record::MessageIndex(mi) if mi.channel_id == id => Ok(mi.records),
            _ => Err(bad("message index of another channel")),
        }
    }

    /// Sorts messages by log time and groups the chunks whose time ranges overlap.
    fn group(&self, mut found: Vec<ScannedMessage>) -> Plan {
        // Items to lay on the time line: a chunk (with the time range of the messages found in
        // it) or a single top-level message.
        struct Item {
            t0: u64,
            t1: u64,
            pos: u64,
            chunk: u32,
        }
        let pos = |m: &ScannedMessage| {
            if m.chunk == TOP_LEVEL {
                m.offset
            } else {
                self.chunks[m.chunk as usize].offset
            }
        };
        let mut items: Vec<Item> = Vec::new();
        let mut per_chunk: HashMap<u32, usize> = HashMap::new();
        for m in &found {
            if m.chunk == TOP_LEVEL {
                items.push(Item {
                    t0: m.t,
                    t1: m.t,
                    pos: m.offset,
                    chunk: TOP_LEVEL,
                });
                continue;
            }
            let k = *per_chunk.entry(m.chunk).or_insert_with(|| {
                items.push(Item {
                    t0: m.t,
                    t1: m.t,
                    pos: pos(m),
                    chunk: m.chunk,
                });
                items.len() - 1
            });
            items[k].t0 = items[k].t0.min(m.t);
            items[k].t1 = items[k].t1.max(m.t);
        }
        items.sort_by_key(|i| (i.t0, i.pos));

        // Group index of each chunk, and a group's time span; an item starting at or before the
        // end of the current group joins it (so equal times stay in file order).
        let mut plan = Plan::default();
        let mut group_of_chunk: HashMap<u32, (u32, u32)> = HashMap::new();
        let mut group_end = 0u64;
        let mut group_start_of_top: Vec<(u64, u32)> = Vec::new();
        for item in &items {
            if plan.groups.is_empty() || item.t0 > group_end {
                let n = plan.group_chunks.len();
                plan.groups.push(n..n);
                group_end = item.t1;
            } else {
                group_end = group_end.max(item.t1);
            }
            let g = (plan.groups.len() - 1) as u32;
            if item.chunk == TOP_LEVEL {
                group_start_of_top.push((item.pos, g));
            } else {
                let range = plan.groups.last_mut().expect("a group was pushed above");
                group_of_chunk.insert(item.chunk, (g, (range.end - range.start) as u32));
                plan.group_chunks.push(item.chunk);
                range.end += 1;
            }
        }
        let top_group: HashMap<u64, u32> = group_start_of_top.into_iter().collect();

        found.sort_by_key(|m| (m.t, pos(m), m.offset));
        plan.entries = found
            .iter()
            .map(|m| {
                let (group, slot) = if m.chunk == TOP_LEVEL {
                    (top_group[&m.offset], TOP_LEVEL)
                } else {
                    group_of_chunk[&m.chunk]
                };
                PlanEntry {
                    t: m.t,
                    offset: m.offset,
                    group,
                    slot,
                }
            })
            .collect();
        // Entries of one group are contiguous: groups are disjoint in time and ordered.
        plan
    }
}

/// The footer's position when the file ends with a footer record and the magic.
fn footer_summary_start(bytes: &[u8]) -> Option<usize> {
    if bytes.len() < MAGIC.len() * 2 + FOOTER_RECORD_LEN || !bytes.ends_with(MAGIC) {
        return None;
    }
    let at = bytes.len() - MAGIC.len() - FOOTER_RECORD_LEN;
    (bytes[at] == op::FOOTER && le_u64(bytes, at + 1) == Some(20)).then_some(at)
}

/// Reads the summary section; `None` when the file has none usable (no chunk indexes or
/// channels), in which case the caller scans the data section.
fn read_summary(path: &Path, bytes: &[u8], footer_at: usize) -> Result<Option<SummaryInfo>, Error> {
    let body = footer_at + RECORD_PREFIX;
    let summary_start = le_u64(bytes, body).unwrap_or(0);
    let summary_crc = le_u32(bytes, body + 16).unwrap_or(0);
    if summary_start == 0 {
        return Ok(None);
    }
    let start = usize::try_from(summary_start)
        .ok()
        .filter(|&s| s >= MAGIC.len() && s <= footer_at)
        .ok_or_else(|| {
            malformed(
                path,
                "footer",
                footer_at as u64,
                format!("summary start {summary_start} out of range"),
            )
        })?;
    if summary_crc != 0 {
        // The CRC covers the summary section and the footer up to its CRC field.
        let computed = crc32fast::hash(&bytes[start..body + 16]);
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
    for item in walk(bytes, start..footer_at) {
        let (at, opcode, body) = item.map_err(|CutRecord(at)| {
            malformed(
                path,
                "summary section",
                at as u64,
                "record runs past the footer",
            )
        })?;
        match opcode {
            op::SCHEMA | op::CHANNEL => catalog.take(path, at as u64, opcode, body)?,
            op::CHUNK_INDEX | op::STATISTICS => {
                let what = if opcode == op::CHUNK_INDEX {
                    "chunk index"
                } else {
                    "statistics"
                };
                match mcap::parse_record(opcode, body)
                    .map_err(|e| malformed(path, what, at as u64, e))?
                {
                    Record::ChunkIndex(ci) => chunk_indexes.push(ci),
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
    Ok(Some(SummaryInfo {
        catalog,
        chunk_indexes,
        counts_known,
    }))
}

/// Parses the chunk record at file offset `at` (from a chunk index).
fn chunk_at(path: &Path, bytes: &[u8], at: u64) -> Result<ChunkInfo, Error> {
    let bad = |d: &str| malformed(path, "chunk index", at, d);
    let start = usize::try_from(at)
        .ok()
        .filter(|&s| s >= MAGIC.len())
        .ok_or_else(|| bad("chunk offset out of range"))?;
    let (rec, opcode, body) = walk(bytes, start..bytes.len())
        .next()
        .ok_or_else(|| bad("chunk offset past the end of the file"))?
        .map_err(|_| bad("chunk record runs past the end of the file"))?;
    if opcode != op::CHUNK {
        return Err(bad("chunk index points at a record that is not a chunk"));
    }
    parse_chunk(path, rec, rec + RECORD_PREFIX, body)
}

/// Scans the data section from the leading magic to `end` (or to the Data End record):
/// schemas, channels, chunks and every message location. With `tolerate_cut`, a record that
/// runs past the end stops the scan and its offset is returned instead of an error.
fn scan(
    path: &Path,
    bytes: &[u8],
    end: usize,
    tolerate_cut: bool,
    chunks: &mut Vec<ChunkInfo>,
) -> Result<(Catalog, Vec<ScannedMessage>, Option<u64>), Error> {
    let mut catalog = Catalog::default();
    let mut msgs = Vec::new();
    let mut unpacker = Unpacker::default();
    let mut slot = Slot::default();
    let mut cut = None;
    for item in walk(bytes, MAGIC.len()..end) {
        let (at, opcode, body) = match item {
            Ok(r) => r,
            Err(CutRecord(at)) if tolerate_cut => {
                cut = Some(at as u64);
                break;
            }
            Err(CutRecord(at)) => {
                return Err(malformed(
                    path,
                    "data section",
                    at as u64,
                    "record runs past the end of the data section",
                ))
            }
        };
        match opcode {
            op::SCHEMA | op::CHANNEL => catalog.take(path, at as u64, opcode, body)?,
            op::MESSAGE => {
                let (channel, t, _) =
                    message_body(body).map_err(|d| malformed(path, "message", at as u64, d))?;
                *catalog.counts.entry(channel).or_default() += 1;
                msgs.push(ScannedMessage {
                    channel,
                    t,
                    chunk: TOP_LEVEL,
                    offset: at as u64,
                });
            }
            op::CHUNK => {
                let c = parse_chunk(path, at, at + RECORD_PREFIX, body)?;
                unpacker.load(path, bytes, &c, &mut slot)?;
                let k = chunks.len() as u32;
                let records = slot.bytes(bytes);
                for inner in walk(records, 0..records.len()) {
                    let (off, iop, ibody) = inner.map_err(|_| {
                        malformed(path, "chunk", c.offset, "chunk ends inside a record")
                    })?;
                    match iop {
                        op::SCHEMA | op::CHANNEL => catalog.take(path, c.offset, iop, ibody)?,
                        op::MESSAGE => {
                            let (channel, t, _) = message_body(ibody)
                                .map_err(|d| malformed(path, "message", c.offset, d))?;
                            *catalog.counts.entry(channel).or_default() += 1;
                            msgs.push(ScannedMessage {
                                channel,
                                t,
                                chunk: k,
                                offset: off as u64,
                            });
                        }
                        _ => {}
                    }
                }
                chunks.push(c);
            }
            op::DATA_END | op::FOOTER => break,
            _ => {}
        }
    }
    Ok((catalog, msgs, cut))
}

/// Picks the image channel (contracts §1).
fn select_topic<'c>(
    path: &Path,
    channels: &'c [ChannelInfo],
    topic: Option<&str>,
) -> Result<&'c ChannelInfo, Error> {
    let image_topics = || {
        let mut t: Vec<String> = channels
            .iter()
            .filter(|c| c.is_image())
            .map(|c| c.topic.clone())
            .collect();
        t.dedup();
        t
    };
    let check = |c: &'c ChannelInfo| {
        if c.is_image() && c.message_encoding == "cdr" {
            Ok(c)
        } else {
            Err(Error::NotAnImageTopic {
                path: path.to_path_buf(),
                topic: c.topic.clone(),
                schema: c.schema_name.clone(),
                message_encoding: c.message_encoding.clone(),
            })
        }
    };
    if let Some(t) = topic {
        return match channels.iter().find(|c| c.topic == t) {
            Some(c) => check(c),
            None => Err(Error::UnknownTopic {
                path: path.to_path_buf(),
                topic: t.to_string(),
                image_topics: image_topics(),
            }),
        };
    }
    if let Some(c) = channels.iter().find(|c| c.topic == DEFAULT_IMAGE_TOPIC) {
        return check(c);
    }
    let candidates: Vec<&ChannelInfo> = channels.iter().filter(|c| c.is_image()).collect();
    match candidates.as_slice() {
        [] => Err(Error::NoImageTopic {
            path: path.to_path_buf(),
            channels: channels
                .iter()
                .map(|c| {
                    format!(
                        "{} ({})",
                        c.topic,
                        if c.schema_name.is_empty() {
                            "no schema"
                        } else {
                            &c.schema_name
                        }
                    )
                })
                .collect(),
        }),
        [one] => check(one),
        several if several.iter().all(|c| c.topic == several[0].topic) => check(several[0]),
        _ => Err(Error::AmbiguousTopic {
            path: path.to_path_buf(),
            candidates: image_topics(),
        }),
    }
}

/// A message found: (index in the play list, log time, payload).
type Located<'m> = (usize, u64, &'m [u8]);

/// Walks a play list, holding the current group's chunks.
#[derive(Debug)]
struct Cursor<'a> {
    cap: &'a McapCapture,
    plan: &'a Plan,
    next: usize,
    loaded: Option<u32>,
    slots: Vec<Slot>,
    unpacker: Unpacker,
    /// Set by the first error; a `Cell` so that it can be set while a message is borrowed.
    failed: std::cell::Cell<bool>,
}

impl<'a> Cursor<'a> {
    fn new(cap: &'a McapCapture, plan: &'a Plan) -> Self {
        Cursor {
            cap,
            plan,
            next: 0,
            loaded: None,
            slots: Vec::new(),
            unpacker: Unpacker::default(),
            failed: Default::default(),
        }
    }

    /// The next message as (index, log time, payload); after an error, `None`.
    fn next_message(&mut self) -> Option<Result<Located<'_>, Error>> {
        let (index, e) = match self.advance()? {
            Ok(x) => x,
            Err(err) => return Some(Err(err)),
        };
        let r = self.locate(index, e);
        if r.is_err() {
            self.failed.set(true);
        }
        Some(r)
    }

    /// Steps to the next play-list entry and makes its group's chunks available.
    fn advance(&mut self) -> Option<Result<(usize, PlanEntry), Error>> {
        if self.failed.get() {
            return None;
        }
        let index = self.next;
        let e = *self.plan.entries.get(index)?;
        self.next += 1;
        if self.loaded != Some(e.group) {
            self.loaded = None;
            let cap = self.cap;
            let chunks = &self.plan.group_chunks[self.plan.groups[e.group as usize].clone()];
            if self.slots.len() < chunks.len() {
                self.slots.resize_with(chunks.len(), Slot::default);
            }
            for (slot, &k) in self.slots.iter_mut().zip(chunks) {
                if let Err(err) =
                    self.unpacker
                        .load(&cap.path, &cap.map, &cap.chunks[k as usize], slot)
                {
                    self.failed.set(true);
                    let chunk_error = Box::new(err);
                    return Some(Err(Error::DamagedChunk {
                        index,
                        t_ns: e.t,
                        chunk_error,
                    }));
                }
            }
            self.loaded = Some(e.group);
        }
        Some(Ok((index, e)))
    }

    /// The message of entry `e`, from the loaded group.
    fn locate(&self, index: usize, e: PlanEntry) -> Result<Located<'_>, Error> {
        let cap = self.cap;
        let (buf, where_) = if e.slot == TOP_LEVEL {
            (&cap.map[..], e.offset)
        } else {
            let k =
                self.plan.group_chunks[self.plan.groups[e.group as usize].start + e.slot as usize];
            (
                self.slots[e.slot as usize].bytes(&cap.map),
                cap.chunks[k as usize].offset,
            )
        };
        let bad = |d: &str| {
            malformed(
                &cap.path,
                "message",
                where_,
                format!("message {index} (t {} ns): {d}", e.t),
            )
        };
        let offset = usize::try_from(e.offset).map_err(|_| bad("offset out of range"))?;
        let (_, t, payload) = message_at(buf, offset).map_err(bad)?;
        if t != e.t {
            return Err(bad("log time differs from the message index"));
        }
        Ok((index, t, payload))
    }
}

/// The frames of an [`McapCapture`], borrowing its map or a reused decompression buffer.
#[derive(Debug)]
pub struct McapFrames<'a> {
    cursor: Cursor<'a>,
}

impl FrameSource for McapFrames<'_> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        let (index, e) = match self.cursor.advance()? {
            Ok(x) => x,
            Err(err) => return Some(Err(err)),
        };
        let cursor = &self.cursor;
        let r = cursor
            .locate(index, e)
            .and_then(|(index, t_ns, payload)| image_frame(&cursor.cap.path, index, t_ns, payload));
        if r.is_err() {
            cursor.failed.set(true);
        }
        Some(r)
    }

    fn len_hint(&self) -> Option<usize> {
        Some(self.cursor.plan.entries.len())
    }
}

/// Turns a CDR Image payload into a frame, checking encoding and size.
fn image_frame<'p>(
    path: &Path,
    index: usize,
    t_ns: u64,
    payload: &'p [u8],
) -> Result<Frame<'p>, Error> {
    let img = cdr::parse_image(payload).map_err(|detail| Error::BadCdr {
        path: path.to_path_buf(),
        index,
        t_ns,
        detail,
    })?;
    if img.encoding != b"mono8" {
        return Err(Error::NotMono8 {
            path: path.to_path_buf(),
            index,
            t_ns,
            encoding: String::from_utf8_lossy(img.encoding).into_owned(),
        });
    }
    let need = u64::from(img.step) * u64::from(img.height);
    if (img.data.len() as u64) < need {
        return Err(Error::ShortData {
            path: path.to_path_buf(),
            index,
            t_ns,
            len: img.data.len(),
            step: img.step,
            height: img.height,
        });
    }
    if img.step < img.width {
        return Err(Error::BadCdr {
            path: path.to_path_buf(),
            index,
            t_ns,
            detail: "step smaller than width",
        });
    }
    Frame::new_checked(
        index,
        t_ns,
        img.width,
        img.height,
        img.step,
        &img.data[..need as usize],
    )
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use mcap::records::MessageHeader;
    use proptest::prelude::*;

    use super::*;
    use crate::{schemas::IMAGE_MSG_DEF, CaptureWriter, Compression, WriterOptions};

    fn pixels(k: usize, width: u32, height: u32, step: u32) -> Vec<u8> {
        (0..step * height)
            .map(|i| {
                if i % step < width {
                    (i as usize * 3 + k * 17) as u8
                } else {
                    0xEE
                }
            })
            .collect()
    }

    /// Writes `times` as 5x4 (step 8) frames with the mcap crate directly, with `opts`.
    fn write_raw(path: &Path, opts: mcap::WriteOptions, times: &[u64]) {
        let file = std::io::BufWriter::new(File::create(path).unwrap());
        let mut w = opts.create(file).unwrap();
        let schema = w
            .add_schema(IMAGE_SCHEMA_NAME, "ros2msg", IMAGE_MSG_DEF.as_bytes())
            .unwrap();
        let other = w
            .add_channel(0, "/other", "json", &BTreeMap::new())
            .unwrap();
        let ch = w
            .add_channel(schema, DEFAULT_IMAGE_TOPIC, "cdr", &BTreeMap::new())
            .unwrap();
        let mut msg = Vec::new();
        for (k, &t) in times.iter().enumerate() {
            cdr::encode_image(&mut msg, t, "cam", 4, 5, "mono8", 8, &pixels(k, 5, 4, 8));
            let h = |channel_id| MessageHeader {
                channel_id,
                sequence: k as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&h(ch), &msg).unwrap();
            w.write_to_known_channel(&h(other), b"{}").unwrap();
        }
        w.finish().unwrap();
    }

    fn read(path: &Path) -> Vec<(u64, Vec<u8>)> {
        let cap = McapCapture::open(path, &OpenOptions::default()).unwrap();
        let mut frames = cap.frames();
        let mut out = Vec::new();
        while let Some(f) = frames.next_frame() {
            let f = f.unwrap();
            out.push((f.t_ns, f.data.to_vec()));
        }
        assert_eq!(Some(out.len()), cap.frame_count());
        out
    }

    #[test]
    fn files_without_chunks_indexes_or_summary() {
        let dir = tempfile::tempdir().unwrap();
        let times = [30, 10, 20, 40];
        let expected: Vec<(u64, Vec<u8>)> = [(10, 1), (20, 2), (30, 0), (40, 3)]
            .map(|(t, k)| (t, pixels(k, 5, 4, 8)))
            .into();
        let variants: [(&str, mcap::WriteOptions); 5] = [
            ("default", mcap::WriteOptions::new()),
            ("unchunked", mcap::WriteOptions::new().use_chunks(false)),
            (
                "no message indexes",
                mcap::WriteOptions::new().emit_message_indexes(false),
            ),
            (
                "no chunk indexes",
                mcap::WriteOptions::new().emit_chunk_indexes(false),
            ),
            (
                "no summary",
                mcap::WriteOptions::new()
                    .compression(None)
                    .emit_summary_records(false)
                    .emit_chunk_indexes(false)
                    .emit_statistics(false)
                    .emit_summary_offsets(false),
            ),
        ];
        for (name, opts) in variants {
            let path = dir.path().join(format!("{name}.mcap"));
            write_raw(&path, opts.chunk_size(Some(200)), &times);
            assert_eq!(read(&path), expected, "{name}");
            let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
            let other = cap.json_messages("/other").unwrap();
            assert_eq!(
                other.iter().map(|m| m.0).collect::<Vec<_>>(),
                [10, 20, 30, 40],
                "{name}"
            );
        }
    }

    #[test]
    fn topic_rules() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        write_raw(&path, mcap::WriteOptions::new(), &[1]);
        let open = |topic: &str| {
            let o = OpenOptions {
                topic: Some(topic.into()),
                ..Default::default()
            };
            McapCapture::open(&path, &o)
        };
        assert!(matches!(open("/other"), Err(Error::NotAnImageTopic { .. })));
        match open("/missing") {
            Err(Error::UnknownTopic { image_topics, .. }) => {
                assert_eq!(image_topics, [DEFAULT_IMAGE_TOPIC])
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(open(DEFAULT_IMAGE_TOPIC).unwrap().frame_count(), Some(1));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Any geometry, compression, chunk size and write order reads back sorted by time,
        /// pixel for pixel.
        #[test]
        fn round_trip(
            width in 1u32..90,
            pad in 0u32..5,
            height in 1u32..40,
            compression in prop_oneof![
                Just(Compression::None), Just(Compression::Lz4), Just(Compression::Zstd)
            ],
            chunk_size in 1u64..20_000,
            times in proptest::collection::vec(0u64..1_000, 1..12),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("p.mcap");
            let step = width + pad;
            let opts = WriterOptions { compression, chunk_size: Some(chunk_size), ..Default::default() };
            let mut w = CaptureWriter::create(&path, &opts).unwrap();
            for (k, &t) in times.iter().enumerate() {
                w.write_frame(t, width, height, step, &pixels(k, width, height, step)).unwrap();
            }
            w.finish().unwrap();
            let mut expected: Vec<(u64, Vec<u8>)> = times
                .iter()
                .enumerate()
                .map(|(k, &t)| (t, pixels(k, width, height, step)))
                .collect();
            expected.sort_by_key(|e| e.0); // stable: equal times stay in write order
            prop_assert_eq!(read(&path), expected);
        }
    }
}
