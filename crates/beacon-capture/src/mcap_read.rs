//! MCAP captures (one file, or the files of a rosbag2 folder) read frame by frame in
//! `log_time` order, without memory mapping.
//!
//! The files of a rosbag2 bag may also be sqlite3 storage ([`crate::sqlite`]: its messages
//! are located by rowid, as if outside chunks), compressed whole ([`crate::source`]
//! decompresses them into a temporary file) or compressed message by message
//! ([`crate::message_zstd`], undone where a payload is handed on).
//!
//! Opening reads each file's summary (or scans it: [`crate::mcap_index`]) and the message
//! indexes of the image channel, and builds a play list: every image message as (log time,
//! chunk, offset in the chunk), sorted by log time over all files. Iteration reads each chunk
//! with `pread` into a reused buffer (decompressing lz4/zstd chunks with the output growing
//! as it arrives) and yields frames that borrow that buffer; nothing is allocated per frame in
//! steady state. Chunks whose messages interleave in time are kept decompressed while they
//! fit in [`MAX_CHUNK_CACHE_BYTES`](crate::limits::MAX_CHUNK_CACHE_BYTES), which counts every
//! chunk buffer held, the one being read and its stored bytes included; past that budget the
//! chunk needed latest is dropped and read again when its turn comes (the play list says
//! exactly when each chunk is needed next), so the working set stays bounded whatever the
//! times in the file. A chunk too large for the budget on its own (a decompression bomb, or
//! a recorder's huge chunk) is never held: it is read as a stream and its messages are
//! decoded one at a time, each into one reused buffer (its CRC is checked by a first pass
//! over the stream before any of its frames is given). At most [`MAX_STREAMS`] such streams
//! are open at once, and a chunk whose messages are asked for out of order is decompressed
//! again from its start at most [`MAX_STREAM_OPENS`] times; its further frames are then
//! errors, so the time stays bounded too. A file that changes while it is read gives
//! [`Error::Changed`].
//!
//! A frame-local problem (bad CDR, unsupported encoding, short data, a damaged chunk's frames)
//! is reported for that frame and the next call goes on with the next frame
//! ([`Error::is_recoverable`]); a file-level problem ends the frames.

use std::cell::Cell;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::op;

use crate::image_msg;
use crate::limits::{check_size, MAX_CHUNK_CACHE_BYTES, MAX_RECORD_BYTES};
pub use crate::mcap_index::ChannelInfo;
use crate::mcap_index::{index_file, message_index, IndexedFile, Located, TOP_LEVEL};
use crate::mcap_records::{
    message_at, message_body, ChunkHeader, ChunkInfo, Codec, CHUNK_FIXED_LEN, MESSAGE_HEADER_LEN,
    RECORD_PREFIX,
};
use crate::message_zstd::{is_zstd, MessageZstd};
use crate::pixels::{
    check_claim, decode_compressed, decode_limits, CompressedFormat, Mono16Scale, RawEncoding,
};
use crate::source::FileSource;
use crate::unpack::{held_bytes, holdable, read_chunk_header, ChunkStream, Unpacker};
use crate::{
    Error, Frame, FrameHeader, FrameSource, OpenOptions, PixelEncoding, TimeOrder, TimeSource,
    COMPRESSED_IMAGE_SCHEMA_NAME, DEFAULT_IMAGE_TOPIC, IMAGE_SCHEMA_NAME,
};

/// No further use of a chunk.
const NEVER: u32 = u32::MAX;
/// Chunks too large to hold that a reader keeps open as streams at once (each holds its
/// decompressor's window: at most 16 MiB for zstd, 12 MiB for lz4).
pub const MAX_STREAMS: usize = 8;
/// How often a chunk too large to hold may be decompressed from its start to reach the
/// messages asked of it (its messages out of order, or more such chunks interleaved than
/// [`MAX_STREAMS`]); past that its frames are errors.
pub const MAX_STREAM_OPENS: u32 = 16;
/// How much of an image message the header pass reads from an uncompressed chunk: enough for
/// the header, frame id and encoding of any sensible message.
const HEADER_PREFIX: usize = 4096;

impl ChannelInfo {
    /// Whether the channel carries images this reader decodes (`sensor_msgs/msg/Image` or
    /// `sensor_msgs/msg/CompressedImage`).
    pub fn is_image(&self) -> bool {
        self.schema_name == IMAGE_SCHEMA_NAME || self.schema_name == COMPRESSED_IMAGE_SCHEMA_NAME
    }
}

/// Raw or compressed images.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ImageKind {
    Raw,
    Compressed,
}

/// A message of the play list.
#[derive(Debug, Clone, Copy)]
struct PlanEntry {
    t: u64,
    offset: u64,
    /// Global chunk index, or `TOP_LEVEL`.
    chunk: u32,
    file: u16,
}

/// Messages of some channels in log-time order, and when each chunk is needed next.
#[derive(Debug, Clone, Default)]
struct Plan {
    entries: Vec<PlanEntry>,
    /// For each entry, the position of the next entry in the same chunk (`NEVER` if none).
    next_use: Vec<u32>,
}

/// An MCAP capture with its image channel chosen: one file (MCAP, or rosbag2 sqlite3
/// storage), or the storage files of a rosbag2 folder read as one capture.
///
/// ```no_run
/// use beacon_capture::{FrameSource, McapCapture, OpenOptions};
/// let cap = McapCapture::open("run.mcap".as_ref(), &OpenOptions::default())?;
/// let mut frames = cap.frames();
/// while let Some(frame) = frames.next_frame() {
///     match frame {
///         Ok(f) => println!("{} {}x{}", f.t_ns, f.width, f.height),
///         Err(e) if e.is_recoverable() => eprintln!("skipped: {e}"),
///         Err(e) => return Err(e),
///     }
/// }
/// # Ok::<(), beacon_capture::Error>(())
/// ```
#[derive(Debug)]
pub struct McapCapture {
    path: PathBuf,
    files: Vec<IndexedFile>,
    /// For each file, its sqlite3 storage (`None`: MCAP).
    dbs: Vec<Option<crate::sqlite::Db3>>,
    chunks: Vec<ChunkInfo>,
    channels: Vec<ChannelInfo>,
    topic: String,
    kind: ImageKind,
    time: TimeSource,
    plan: Plan,
}

impl McapCapture {
    /// Opens one MCAP file, reads its summary (or scans it) and selects the image topic as
    /// contracts §1 says: `opts.topic`, else `/camera/image_raw`, else the only
    /// `sensor_msgs/msg/Image` channel (else the only `sensor_msgs/msg/CompressedImage` one).
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, Error> {
        Self::open_files(path, &[path.to_path_buf()], opts)
    }

    /// Opens a rosbag2 folder (`metadata.yaml` and its `.mcap` or sqlite3 `.db3` files, either
    /// compressed whole with zstd) as one capture: the files in the order `metadata.yaml` lists
    /// them (`relative_file_paths`, else `files`), their frames merged in `log_time` order. A
    /// folder without `metadata.yaml` is read as the storage files it holds, in natural name
    /// order.
    pub fn open_bag(dir: &Path, opts: &OpenOptions) -> Result<Self, Error> {
        let files = crate::bag::bag_files(dir)?;
        Self::open_files(dir, &files, opts)
    }

    /// Opens `files` as one capture named `path` (errors about the whole capture name it).
    fn open_files(path: &Path, files: &[PathBuf], opts: &OpenOptions) -> Result<Self, Error> {
        if files.len() > usize::from(u16::MAX) {
            return Err(Error::BadBag {
                path: path.to_path_buf(),
                detail: format!("{} files; at most {} are read", files.len(), u16::MAX),
            });
        }
        let mut chunks = Vec::new();
        let mut unpacker = Unpacker::default();
        let mut indexed = Vec::with_capacity(files.len());
        let mut dbs = Vec::with_capacity(files.len());
        for (i, f) in files.iter().enumerate() {
            let src = FileSource::open(f)?;
            if crate::sqlite::is_sqlite(&src)? {
                let (file, db) = crate::sqlite::open(src)?;
                indexed.push(file);
                dbs.push(Some(db));
                continue;
            }
            dbs.push(None);
            indexed.push(index_file(
                src,
                i as u16,
                opts.allow_truncated,
                &mut chunks,
                &mut unpacker,
            )?);
        }
        let channels = merge_channels(&indexed);
        let channel = select_topic(path, &channels, opts.topic.as_deref())?;
        let topic = channel.topic.clone();
        let kind = if channel.schema_name == COMPRESSED_IMAGE_SCHEMA_NAME {
            ImageKind::Compressed
        } else {
            ImageKind::Raw
        };
        let mut cap = McapCapture {
            path: path.to_path_buf(),
            files: indexed,
            dbs,
            chunks,
            channels,
            topic,
            kind,
            time: opts.time,
            plan: Plan::default(),
        };
        let schema = channel_schema(kind);
        let ids = cap.channel_ids(|c| c.topic == cap.topic && c.schema_name == schema);
        cap.plan = cap.plan_for(&ids)?;
        Ok(cap)
    }

    /// The frames of the image topic in `log_time` order.
    pub fn frames(&self) -> McapFrames<'_> {
        self.frames_from(0)
    }

    /// The frames from frame `start` on (frame indices as in [`McapCapture::frames`]), found
    /// through the message index: only the chunks of those frames are read, so a viewer can
    /// jump anywhere in a long recording. The 16-bit scaling ([`Mono16Scale`]) and the time
    /// order counts start afresh at `start`.
    pub fn frames_from(&self, start: usize) -> McapFrames<'_> {
        let mut cursor = Cursor::new(self, &self.plan);
        cursor.next = start;
        McapFrames {
            cursor,
            done: false,
            scale: Mono16Scale::default(),
            conv: Vec::new(),
            raw: Vec::new(),
            order: TimeOrder::default(),
            unzstd: MessageZstd::default(),
        }
    }

    /// The frames' headers (time, size, encoding) in `log_time` order, without reading or
    /// checking pixel data where that can be avoided: from uncompressed chunks only the start of
    /// each message is read (so chunk CRCs are not checked), compressed chunks are decompressed.
    /// Errors are those of [`McapCapture::frames`] that the headers show.
    pub fn frame_headers(&self) -> McapHeaders<'_> {
        let mut cursor = Cursor::new(self, &self.plan);
        // Headers need no CRC: a chunk too large to hold is not read whole first.
        cursor.verify = false;
        McapHeaders {
            cursor,
            order: TimeOrder::default(),
            unzstd: MessageZstd::default(),
        }
    }

    /// How many image messages the topic has (each becomes a frame or an error).
    pub fn frame_count(&self) -> Option<usize> {
        Some(self.plan.entries.len())
    }

    /// How many chunks the files have.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// The selected image topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The file, or the rosbag2 folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The files read (one, or those of a rosbag2 folder in order).
    pub fn files(&self) -> Vec<&Path> {
        self.files.iter().map(|f| f.src.path()).collect()
    }

    /// How the files are stored: `mcap`, `sqlite3` (both, comma-separated, for a bag that
    /// mixes them), with `, files compressed (zstd)` when they were decompressed to read them.
    pub fn storage(&self) -> String {
        let mut kinds: Vec<&str> = Vec::new();
        for db in &self.dbs {
            let k = if db.is_some() { "sqlite3" } else { "mcap" };
            if !kinds.contains(&k) {
                kinds.push(k);
            }
        }
        let mut s = kinds.join(", ");
        if self.files.iter().any(|f| f.src.was_compressed()) {
            s += ", files compressed (zstd)";
        }
        s
    }

    /// All channels: by channel id for one file; for a rosbag2 folder, one entry per topic,
    /// schema and encoding, with the message counts of all files added up.
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    /// For a truncated file opened with `allow_truncated`: the byte offset where the readable
    /// records end (in a rosbag2 folder, of the first truncated file).
    pub fn truncated_at(&self) -> Option<u64> {
        self.files.iter().find_map(|f| f.truncated_at)
    }

    /// All messages on `topic` as (log time, text), in log-time order: for the text channels
    /// (`/irbeacon/ground_truth`). A `std_msgs/msg/String` channel (what the writer makes) gives
    /// its `data`; a JSON or other channel (files of older irbeacon versions) its payload.
    pub fn json_messages(&self, topic: &str) -> Result<Vec<(u64, String)>, Error> {
        self.first_json_messages(topic, usize::MAX)
    }

    /// The first `n` messages on `topic` as [`McapCapture::json_messages`] gives them, reading
    /// only the chunks that hold them.
    pub fn first_json_messages(&self, topic: &str, n: usize) -> Result<Vec<(u64, String)>, Error> {
        let ros_string = self.channels.iter().any(|c| {
            c.topic == topic
                && c.schema_name == crate::schemas::STRING.name
                && c.message_encoding == "cdr"
        });
        let mut out = Vec::new();
        if n == 0 {
            return Ok(out);
        }
        self.for_each_message_while(topic, |index, t, payload| {
            let text = if ros_string {
                crate::cdr::decode_message::<crate::messages::StringMsg>(payload)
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
            Ok(out.len() < n)
        })?;
        Ok(out)
    }

    /// Calls `f(index, log_time, payload)` for every message on `topic`, in log-time order
    /// (`index` counts the topic's messages from 0, over all files of a rosbag2 folder); stops
    /// at the first error, its own or `f`'s.
    pub fn for_each_message(
        &self,
        topic: &str,
        mut f: impl FnMut(usize, u64, &[u8]) -> Result<(), Error>,
    ) -> Result<(), Error> {
        self.for_each_message_while(topic, |i, t, p| f(i, t, p).map(|()| true))
    }

    /// [`McapCapture::for_each_message`] until `f` returns `false` (chunks after that are not
    /// read).
    fn for_each_message_while(
        &self,
        topic: &str,
        mut f: impl FnMut(usize, u64, &[u8]) -> Result<bool, Error>,
    ) -> Result<(), Error> {
        let ids = self.channel_ids(|c| c.topic == topic);
        if ids.iter().all(Vec::is_empty) {
            return Err(Error::MissingTopic {
                path: self.path.clone(),
                topic: topic.to_string(),
                topics: self.channels.iter().map(|c| c.topic.clone()).collect(),
            });
        }
        let plan = self.plan_for(&ids)?;
        let mut cursor = Cursor::new(self, &plan);
        let mut unzstd = MessageZstd::default();
        while let Some((index, e)) = cursor.step() {
            let stored = cursor.payload(index, e)?;
            let payload = unzstd
                .unpack(stored)
                .map_err(|d| self.unpack_error(index, e, d))?;
            if !f(index, e.t, payload)? {
                break;
            }
        }
        Ok(())
    }

    /// The error for a message whose per-message compression cannot be undone.
    fn unpack_error(&self, index: usize, e: PlanEntry, detail: String) -> Error {
        Error::BadRecord {
            path: self.files[e.file as usize].src.path().to_path_buf(),
            index,
            t_ns: e.t,
            detail,
        }
    }

    /// For each file, the ids of its channels that satisfy `f`.
    fn channel_ids(&self, f: impl Fn(&ChannelInfo) -> bool) -> Vec<Vec<u16>> {
        self.files
            .iter()
            .map(|file| {
                file.channels
                    .values()
                    .filter(|c| f(c))
                    .map(|c| c.id)
                    .collect()
            })
            .collect()
    }

    /// Builds the play list of the channels `ids` (per file).
    fn plan_for(&self, ids: &[Vec<u16>]) -> Result<Plan, Error> {
        let mut found: Vec<(u16, Located)> = Vec::new();
        let mut buf = Vec::new();
        for (fi, (file, want)) in self.files.iter().zip(ids).enumerate() {
            if want.is_empty() {
                continue;
            }
            let fi = fi as u16;
            if let Some(db) = &self.dbs[fi as usize] {
                let mut located = Vec::new();
                db.locate(want, &mut located)?;
                found.extend(located.into_iter().map(|m| (fi, m)));
                continue;
            }
            found.extend(
                file.scanned
                    .iter()
                    .filter(|m| want.contains(&m.channel))
                    .map(|m| (fi, *m)),
            );
            for (k, c) in self.chunks.iter().enumerate().filter(|(_, c)| c.file == fi) {
                for &id in want {
                    let Some(&at) = c.message_index_offsets.get(&id) else {
                        continue;
                    };
                    for (t, offset) in message_index(&file.src, at, id, &mut buf)? {
                        found.push((
                            fi,
                            Located {
                                channel: id,
                                t,
                                chunk: k as u32,
                                offset,
                            },
                        ));
                    }
                }
            }
        }
        let pos = |(f, m): &(u16, Located)| {
            let at = if m.chunk == TOP_LEVEL {
                m.offset
            } else {
                self.chunks[m.chunk as usize].offset
            };
            (m.t, *f, at, m.offset)
        };
        found.sort_by_key(pos);
        let entries: Vec<PlanEntry> = found
            .iter()
            .map(|&(file, m)| PlanEntry {
                t: m.t,
                offset: m.offset,
                chunk: m.chunk,
                file,
            })
            .collect();
        let mut next_use = vec![NEVER; entries.len()];
        let mut later: HashMap<u32, u32> = HashMap::new();
        for (i, e) in entries.iter().enumerate().rev() {
            if e.chunk != TOP_LEVEL {
                if let Some(n) = later.insert(e.chunk, i as u32) {
                    next_use[i] = n;
                }
            }
        }
        Ok(Plan { entries, next_use })
    }
}

fn channel_schema(kind: ImageKind) -> &'static str {
    match kind {
        ImageKind::Raw => IMAGE_SCHEMA_NAME,
        ImageKind::Compressed => COMPRESSED_IMAGE_SCHEMA_NAME,
    }
}

/// The channels of all files: one file's as they are; several files' merged by topic, schema
/// and encoding, counts added.
fn merge_channels(files: &[IndexedFile]) -> Vec<ChannelInfo> {
    if let [one] = files {
        return one.channels.values().cloned().collect();
    }
    let mut out: Vec<ChannelInfo> = Vec::new();
    for f in files {
        for c in f.channels.values() {
            match out.iter_mut().find(|o| {
                o.topic == c.topic
                    && o.schema_name == c.schema_name
                    && o.message_encoding == c.message_encoding
            }) {
                Some(o) => {
                    o.message_count = o.message_count.zip(c.message_count).map(|(a, b)| a + b)
                }
                None => out.push(c.clone()),
            }
        }
    }
    out
}

/// Picks the image channel (contracts §1).
fn select_topic<'c>(
    path: &Path,
    channels: &'c [ChannelInfo],
    topic: Option<&str>,
) -> Result<&'c ChannelInfo, Error> {
    let topics_with = |schema: &str| {
        let mut t: Vec<String> = channels
            .iter()
            .filter(|c| c.schema_name == schema)
            .map(|c| c.topic.clone())
            .collect();
        t.sort();
        t.dedup();
        t
    };
    let image_topics = || {
        let mut t = topics_with(IMAGE_SCHEMA_NAME);
        t.extend(topics_with(COMPRESSED_IMAGE_SCHEMA_NAME));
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
        let on_topic: Vec<&ChannelInfo> = channels.iter().filter(|c| c.topic == t).collect();
        return match on_topic.iter().find(|c| c.is_image()).or(on_topic.first()) {
            Some(c) => check(c),
            None => Err(Error::UnknownTopic {
                path: path.to_path_buf(),
                topic: t.to_string(),
                image_topics: image_topics(),
            }),
        };
    }
    if let Some(c) = channels
        .iter()
        .filter(|c| c.topic == DEFAULT_IMAGE_TOPIC)
        .min_by_key(|c| !c.is_image())
    {
        return check(c);
    }
    let raw = topics_with(IMAGE_SCHEMA_NAME);
    let (schema, candidates) = if raw.is_empty() {
        (
            COMPRESSED_IMAGE_SCHEMA_NAME,
            topics_with(COMPRESSED_IMAGE_SCHEMA_NAME),
        )
    } else {
        (IMAGE_SCHEMA_NAME, raw)
    };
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
        [one] => check(
            channels
                .iter()
                .find(|c| &c.topic == one && c.schema_name == schema)
                .expect("a candidate is a channel"),
        ),
        _ => Err(Error::AmbiguousTopic {
            path: path.to_path_buf(),
            candidates,
        }),
    }
}

/// One decompressed (or read) chunk held by a cursor.
#[derive(Debug)]
struct Slot {
    /// The chunk, or `NEVER` when the slot is free.
    chunk: u32,
    buf: Vec<u8>,
    len: usize,
    /// Plan position at which the chunk is needed next (`NEVER`: the slot is free).
    next_use: u32,
}

/// Free slots that keep their buffer for reuse; the buffers of further free slots are dropped.
const KEEP_FREE_BUFFERS: usize = 2;

/// A chunk too large to hold, open as a stream.
#[derive(Debug)]
struct Open<'a> {
    chunk: u32,
    stream: ChunkStream<'a>,
    /// Plan position at which the chunk is needed next.
    next_use: u32,
}

/// Walks a play list, holding the chunks it still needs within the cache budget.
#[derive(Debug)]
struct Cursor<'a> {
    cap: &'a McapCapture,
    plan: &'a Plan,
    next: usize,
    slots: Vec<Slot>,
    unpacker: Unpacker,
    /// A message read outside a chunk, or the start of one (header pass).
    top: Vec<u8>,
    /// Chunks that could not be read, with why; each of their frames reports it.
    damaged: HashMap<u32, Arc<Error>>,
    /// Set by a file-level error; a `Cell` so that it can be set while a message is borrowed.
    done: Cell<bool>,
    /// Bytes of held chunks beyond the one being read (normally
    /// [`MAX_CHUNK_CACHE_BYTES`]).
    budget: u64,
    /// Chunk reads so far, and the most bytes held at once (for tests and benches).
    loads: usize,
    peak_held: u64,
    /// Whether each chunk seen so far can be held (from its header): else it is streamed.
    holdable: HashMap<u32, bool>,
    /// Chunks too large to hold, open as streams (at most [`MAX_STREAMS`]).
    streams: Vec<Open<'a>>,
    /// How often each streamed chunk was opened to read its messages.
    opens: HashMap<u32, u32>,
    /// Streamed chunks whose CRC a full pass has checked.
    verified: HashSet<u32>,
    /// Check a streamed chunk's CRC before its first frame (off for the header pass).
    verify: bool,
    /// Scratch for chunk headers.
    head: Vec<u8>,
}

fn is_fatal(e: &Error) -> bool {
    matches!(e, Error::Io { .. } | Error::Changed { .. })
}

impl<'a> Cursor<'a> {
    fn new(cap: &'a McapCapture, plan: &'a Plan) -> Self {
        Cursor {
            cap,
            plan,
            next: 0,
            slots: Vec::new(),
            unpacker: Unpacker::default(),
            top: Vec::new(),
            damaged: HashMap::new(),
            done: Cell::new(false),
            budget: MAX_CHUNK_CACHE_BYTES,
            loads: 0,
            peak_held: 0,
            // One entry per chunk at most: sized once, so reading never grows it.
            holdable: HashMap::with_capacity(cap.chunks.len()),
            streams: Vec::new(),
            opens: HashMap::new(),
            verified: HashSet::new(),
            verify: true,
            head: Vec::new(),
        }
    }

    /// Bytes held now: every chunk buffer (free ones that keep their buffer too), the stored
    /// bytes of the last chunk decompressed, and the message buffer.
    fn held(&self) -> u64 {
        let slots: u64 = self.slots.iter().map(|s| s.buf.len() as u64).sum();
        slots + self.unpacker.held() + self.top.len() as u64
    }

    /// The error `err` of chunk `e.chunk` as the frame at `index` reports it: a file-level
    /// error ends the walk; anything else damages the chunk (each of its frames says so).
    fn chunk_failed(&mut self, index: usize, e: PlanEntry, err: Error) -> Error {
        if is_fatal(&err) {
            return self.fatal(err);
        }
        let err = Arc::new(err);
        self.damaged.insert(e.chunk, Arc::clone(&err));
        self.streams.retain(|o| o.chunk != e.chunk);
        Error::DamagedChunk {
            index,
            t_ns: e.t,
            chunk_error: err,
        }
    }

    /// Whether the chunk of `e` is too large to hold (read from its header the first time).
    fn is_streamed(&mut self, index: usize, e: PlanEntry) -> Result<bool, Error> {
        if let Some(&h) = self.holdable.get(&e.chunk) {
            return Ok(!h);
        }
        if let Some(err) = self.damaged.get(&e.chunk) {
            return Err(Error::DamagedChunk {
                index,
                t_ns: e.t,
                chunk_error: Arc::clone(err),
            });
        }
        let c = &self.cap.chunks[e.chunk as usize];
        let src = &self.cap.files[e.file as usize].src;
        match read_chunk_header(src, c.offset, c.body_len, &mut self.head) {
            Ok((h, _)) => {
                let hold = holdable(&h, self.budget);
                self.holdable.insert(e.chunk, hold);
                Ok(!hold)
            }
            Err(err) => Err(self.chunk_failed(index, e, err)),
        }
    }

    /// The payload (at most `max` bytes) and full payload length of the message at `index`,
    /// in a chunk too large to hold: read from the chunk's stream into the message buffer.
    fn streamed(
        &mut self,
        index: usize,
        e: PlanEntry,
        max: usize,
    ) -> Result<(&[u8], usize), Error> {
        let k = e.chunk;
        if let Some(err) = self.damaged.get(&k) {
            return Err(Error::DamagedChunk {
                index,
                t_ns: e.t,
                chunk_error: Arc::clone(err),
            });
        }
        let cap = self.cap;
        let c = &cap.chunks[k as usize];
        let src = &cap.files[e.file as usize].src;
        src.check_unchanged().map_err(|err| self.fatal(err))?;
        if self.verify && !self.verified.contains(&k) {
            // The whole chunk once, only to check its size and CRC: no frame of a damaged
            // chunk is given.
            let checked = ChunkStream::open(src, c, &mut self.head).and_then(ChunkStream::finish);
            if let Err(err) = checked {
                return Err(self.chunk_failed(index, e, err));
            }
            self.verified.insert(k);
        }
        let next_use = self.plan.next_use[index];
        let open = self
            .streams
            .iter()
            .position(|o| o.chunk == k && o.stream.pos() <= e.offset);
        let i = match open {
            Some(i) => i,
            None => {
                self.streams.retain(|o| o.chunk != k);
                let opens = self.opens.entry(k).or_default();
                *opens += 1;
                if *opens > MAX_STREAM_OPENS {
                    let size = self.stream_size(src, c);
                    let err = Error::StreamedChunk {
                        path: src.path().to_path_buf(),
                        offset: c.offset,
                        size,
                        max: self.budget,
                        detail: format!(
                            "its messages are asked for out of order; it was decompressed \
                             from its start {MAX_STREAM_OPENS} times, its further frames are \
                             not read"
                        ),
                    };
                    return Err(self.chunk_failed(index, e, err));
                }
                let stream = match ChunkStream::open(src, c, &mut self.head) {
                    Ok(s) => s,
                    Err(err) => return Err(self.chunk_failed(index, e, err)),
                };
                if self.streams.len() >= MAX_STREAMS {
                    if let Some((j, _)) = self
                        .streams
                        .iter()
                        .enumerate()
                        .max_by_key(|(_, o)| o.next_use)
                    {
                        self.streams.swap_remove(j);
                    }
                }
                self.streams.push(Open {
                    chunk: k,
                    stream,
                    next_use,
                });
                self.loads += 1;
                self.streams.len() - 1
            }
        };
        self.streams[i].next_use = next_use;
        let read = read_streamed_message(&mut self.streams[i].stream, e, max, &mut self.top);
        let (want, full) = match read {
            Ok(Ok(got)) => got,
            Ok(Err(detail)) => return Err(self.bad_message(index, e, detail)),
            Err(err) => return Err(self.chunk_failed(index, e, err)),
        };
        if next_use == NEVER {
            // Its last message: the stream's window is freed now.
            self.streams.swap_remove(i);
        }
        self.peak_held = self.peak_held.max(self.held());
        Ok((&self.top[..want], full))
    }

    fn stream_size(&mut self, src: &FileSource, c: &ChunkInfo) -> u64 {
        read_chunk_header(src, c.offset, c.body_len, &mut self.head)
            .map_or(0, |(h, _)| h.uncompressed_size)
    }

    /// The next play-list position, unless a file-level error ended the walk.
    fn step(&mut self) -> Option<(usize, PlanEntry)> {
        if self.done.get() {
            return None;
        }
        let index = self.next;
        let e = *self.plan.entries.get(index)?;
        self.next += 1;
        Some((index, e))
    }

    /// The error for a message whose record is not where its index says.
    fn bad_message(&self, index: usize, e: PlanEntry, detail: impl ToString) -> Error {
        Error::BadRecord {
            path: self.cap.files[e.file as usize].src.path().to_path_buf(),
            index,
            t_ns: e.t,
            detail: detail.to_string(),
        }
    }

    /// Marks a file-level error.
    fn fatal(&self, e: Error) -> Error {
        self.done.set(true);
        e
    }

    /// The payload of the message at play-list position `index`.
    fn payload(&mut self, index: usize, e: PlanEntry) -> Result<&[u8], Error> {
        if e.chunk == TOP_LEVEL {
            return self.top_level(index, e, usize::MAX).map(|(p, _)| p);
        }
        if self.is_streamed(index, e)? {
            return self.streamed(index, e, usize::MAX).map(|(p, _)| p);
        }
        let s = self.chunk_slot(index, e)?;
        let slot = &self.slots[s];
        let records = &slot.buf[..slot.len];
        let offset = usize::try_from(e.offset).unwrap_or(usize::MAX);
        let (_, t, payload) = match message_at(records, offset) {
            Ok(m) => m,
            Err(d) => {
                return Err(self.bad_message(
                    index,
                    e,
                    format!("at offset {offset} of its chunk: {d}"),
                ))
            }
        };
        if t != e.t {
            return Err(self.bad_message(index, e, "log time differs from the message index"));
        }
        Ok(payload)
    }

    /// The start of the payload (up to `max` bytes) of the message at `index`, and the
    /// payload's full length: read alone from an uncompressed chunk not held already, else as
    /// [`Cursor::payload`] does.
    fn payload_start(
        &mut self,
        index: usize,
        e: PlanEntry,
        max: usize,
    ) -> Result<(&[u8], usize), Error> {
        if e.chunk == TOP_LEVEL {
            return self.top_level(index, e, max);
        }
        let c = &self.cap.chunks[e.chunk as usize];
        let held = self
            .slots
            .iter()
            .any(|s| s.chunk == e.chunk && s.next_use != NEVER);
        if c.codec != Codec::None || held || self.damaged.contains_key(&e.chunk) {
            if self.is_streamed(index, e)? {
                return self.streamed(index, e, max);
            }
            let p = self.payload(index, e)?;
            return Ok((p, p.len()));
        }
        // Records of an uncompressed chunk start right after its fixed header.
        let records_len = c.body_len.saturating_sub(CHUNK_FIXED_LEN + 8);
        let src = &self.cap.files[e.file as usize].src;
        let mut prefix = [0u8; RECORD_PREFIX as usize];
        if e.offset
            .checked_add(RECORD_PREFIX)
            .is_none_or(|end| end > records_len)
        {
            return Err(self.bad_message(index, e, "offset past the end of its chunk"));
        }
        let at = c.uncompressed_records_at() + e.offset;
        src.read_at(at, &mut prefix)
            .map_err(|err| self.fatal(err))?;
        let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
        if prefix[0] != op::MESSAGE {
            return Err(self.bad_message(
                index,
                e,
                "the message index points at a record that is not a message",
            ));
        }
        if len < MESSAGE_HEADER_LEN as u64 || len > records_len - e.offset - RECORD_PREFIX {
            return Err(self.bad_message(
                index,
                e,
                "message record runs past the end of its chunk",
            ));
        }
        let want = (len as usize).min(MESSAGE_HEADER_LEN.saturating_add(max));
        let body = src
            .read_into(at + RECORD_PREFIX, want, &mut self.top)
            .inspect_err(|err| self.done.set(is_fatal(err)))?;
        let (_, t, payload) = message_body(body).map_err(|d| Error::BadRecord {
            path: src.path().to_path_buf(),
            index,
            t_ns: e.t,
            detail: d.to_string(),
        })?;
        if t != e.t {
            return Err(Error::BadRecord {
                path: src.path().to_path_buf(),
                index,
                t_ns: e.t,
                detail: "log time differs from the message index".into(),
            });
        }
        Ok((payload, len as usize - MESSAGE_HEADER_LEN))
    }

    /// A message outside any chunk: its payload (at most `max` bytes) and full length.
    fn top_level(
        &mut self,
        index: usize,
        e: PlanEntry,
        max: usize,
    ) -> Result<(&[u8], usize), Error> {
        let src = &self.cap.files[e.file as usize].src;
        if let Some(db) = &self.cap.dbs[e.file as usize] {
            src.check_unchanged().map_err(|err| self.fatal(err))?;
            return db.read(index, e.t, e.offset, max, &mut self.top);
        }
        let bad = |d: &str| Error::BadRecord {
            path: src.path().to_path_buf(),
            index,
            t_ns: e.t,
            detail: d.to_string(),
        };
        let mut prefix = [0u8; RECORD_PREFIX as usize];
        if e.offset
            .checked_add(RECORD_PREFIX)
            .is_none_or(|end| end > src.len())
        {
            return Err(bad("offset past the end of the file"));
        }
        src.check_unchanged().map_err(|err| self.fatal(err))?;
        src.read_at(e.offset, &mut prefix)
            .map_err(|err| self.fatal(err))?;
        let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
        if prefix[0] != op::MESSAGE {
            return Err(bad("the index points at a record that is not a message"));
        }
        if len > MAX_RECORD_BYTES {
            return Err(bad(&format!(
                "message record of {len} bytes, more than the limit of {MAX_RECORD_BYTES}"
            )));
        }
        if len > src.len() - e.offset - RECORD_PREFIX {
            return Err(bad("message record runs past the end of the file"));
        }
        let want = (len as usize).min(MESSAGE_HEADER_LEN.saturating_add(max));
        let done = &self.done;
        let body = src
            .read_into(e.offset + RECORD_PREFIX, want, &mut self.top)
            .inspect_err(|err| done.set(is_fatal(err)))?;
        let (_, t, payload) = message_body(body).map_err(bad)?;
        if t != e.t {
            return Err(bad("log time differs from the message index"));
        }
        Ok((payload, len as usize - MESSAGE_HEADER_LEN))
    }

    /// The slot holding the chunk of the message at `index`, reading it if needed.
    fn chunk_slot(&mut self, index: usize, e: PlanEntry) -> Result<usize, Error> {
        let k = e.chunk;
        if let Some(err) = self.damaged.get(&k) {
            return Err(Error::DamagedChunk {
                index,
                t_ns: e.t,
                chunk_error: Arc::clone(err),
            });
        }
        let next_use = self.plan.next_use[index];
        if let Some(s) = self
            .slots
            .iter()
            .position(|s| s.chunk == k && s.next_use != NEVER)
        {
            self.slots[s].next_use = next_use;
            return Ok(s);
        }
        let cap = self.cap;
        let src = &cap.files[e.file as usize].src;
        src.check_unchanged().map_err(|err| self.fatal(err))?;
        // A free slot (its chunk is not needed again), the one with the largest buffer.
        let s = match self
            .slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.next_use == NEVER)
            .max_by_key(|(_, s)| s.buf.len())
        {
            Some((s, _)) => s,
            None => {
                self.slots.push(Slot {
                    chunk: NEVER,
                    buf: Vec::new(),
                    len: 0,
                    next_use: NEVER,
                });
                self.slots.len() - 1
            }
        };
        self.slots[s].chunk = NEVER;
        match read_chunk_header(
            src,
            cap.chunks[k as usize].offset,
            cap.chunks[k as usize].body_len,
            &mut self.head,
        ) {
            Ok((h, _)) => self.make_room(s, &h),
            Err(err) => return Err(self.chunk_failed(index, e, err)),
        }
        let slot = &mut self.slots[s];
        match self
            .unpacker
            .load(src, &cap.chunks[k as usize], &mut slot.buf)
        {
            Ok(n) => {
                slot.len = n;
                slot.chunk = k;
                slot.next_use = next_use;
                self.loads += 1;
            }
            Err(err) => return Err(self.chunk_failed(index, e, err)),
        }
        self.peak_held = self.peak_held.max(self.held());
        self.drop_surplus_buffers(s);
        Ok(s)
    }

    /// Frees memory until reading the chunk with header `h` into slot `keep` keeps everything
    /// held within the budget: first the buffers of chunks not needed again, then the held
    /// chunks needed latest (read again when their turn comes).
    fn make_room(&mut self, keep: usize, h: &ChunkHeader) {
        let records = h.uncompressed_size;
        let stored = held_bytes(h) - records;
        loop {
            let others: u64 = self
                .slots
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != keep)
                .map(|(_, s)| s.buf.len() as u64)
                .sum();
            let after = others
                + records.max(self.slots[keep].buf.len() as u64)
                + stored.max(self.unpacker.held())
                + self.top.len() as u64;
            if after <= self.budget {
                return;
            }
            let free = self
                .slots
                .iter()
                .enumerate()
                .filter(|(i, s)| *i != keep && s.next_use == NEVER && !s.buf.is_empty())
                .map(|(i, _)| i)
                .next();
            let victim = free.or_else(|| {
                self.slots
                    .iter()
                    .enumerate()
                    .filter(|(i, s)| *i != keep && s.next_use != NEVER)
                    .max_by_key(|(_, s)| s.next_use)
                    .map(|(i, _)| i)
            });
            match victim {
                Some(i) => {
                    let slot = &mut self.slots[i];
                    slot.buf = Vec::new();
                    slot.len = 0;
                    slot.chunk = NEVER;
                    slot.next_use = NEVER;
                }
                None if self.unpacker.held() > stored => self.unpacker.release(),
                None if !self.top.is_empty() => self.top = Vec::new(),
                None => return,
            }
        }
    }

    /// Drops the buffers of free slots beyond [`KEEP_FREE_BUFFERS`].
    fn drop_surplus_buffers(&mut self, keep: usize) {
        let mut free_with_buffers = 0;
        for (i, s) in self.slots.iter_mut().enumerate() {
            if i != keep && s.next_use == NEVER && !s.buf.is_empty() {
                free_with_buffers += 1;
                if free_with_buffers > KEEP_FREE_BUFFERS {
                    s.buf = Vec::new();
                    s.len = 0;
                    s.chunk = NEVER;
                }
            }
        }
    }
}

/// Reads the message of `e` from `stream` into the front of `out` (at most `max` payload
/// bytes): the bytes read and the payload's full length, or what is wrong with the record (`Ok(Err)`: this message only), or
/// the chunk's error.
fn read_streamed_message(
    stream: &mut ChunkStream<'_>,
    e: PlanEntry,
    max: usize,
    out: &mut Vec<u8>,
) -> Result<Result<(usize, usize), String>, Error> {
    let Some(ahead) = e.offset.checked_sub(stream.pos()) else {
        return Ok(Err("offset before the stream's position".into()));
    };
    if e.offset.saturating_add(RECORD_PREFIX) > stream.len() {
        return Ok(Err("offset past the end of its chunk".into()));
    }
    stream.skip(ahead)?;
    let mut prefix = [0u8; RECORD_PREFIX as usize];
    stream.read_exact(&mut prefix)?;
    if prefix[0] != op::MESSAGE {
        return Ok(Err(
            "the message index points at a record that is not a message".into(),
        ));
    }
    let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
    if len < MESSAGE_HEADER_LEN as u64 || len > stream.len() - stream.pos() {
        return Ok(Err("message record runs past the end of its chunk".into()));
    }
    let mut header = [0u8; MESSAGE_HEADER_LEN];
    stream.read_exact(&mut header)?;
    let (_, t, _) = message_body(&header).map_err(|d| Error::Malformed {
        path: PathBuf::new(),
        what: "message",
        offset: 0,
        detail: d.into(),
    })?;
    if t != e.t {
        return Ok(Err("log time differs from the message index".into()));
    }
    let full = len - MESSAGE_HEADER_LEN as u64;
    let want = full.min(max as u64);
    if want > MAX_CHUNK_CACHE_BYTES {
        return Ok(Err(format!(
            "message of {full} bytes in a chunk too large to hold, more than the \
             {MAX_CHUNK_CACHE_BYTES} bytes a message may take there"
        )));
    }
    let want = want as usize;
    // The buffer only grows (a high-water mark): no allocation or zero-fill per message.
    if out.len() < want {
        out.resize(want, 0);
    }
    stream.read_exact(&mut out[..want])?;
    Ok(Ok((want, full as usize)))
}

/// The frames of an [`McapCapture`], borrowing a reused chunk buffer or (for 16-bit and
/// compressed images) a reused conversion buffer.
///
/// After an error `e` with `e.is_recoverable()` the next call yields the next frame; after
/// any other error it returns `None`.
#[derive(Debug)]
pub struct McapFrames<'a> {
    cursor: Cursor<'a>,
    /// Set by a file-level error.
    done: bool,
    scale: Mono16Scale,
    conv: Vec<u8>,
    raw: Vec<u8>,
    order: TimeOrder,
    unzstd: MessageZstd,
}

impl McapFrames<'_> {
    /// Chunks read (and decompressed) so far.
    pub fn chunk_loads(&self) -> usize {
        self.cursor.loads
    }

    /// Backwards and repeated frame times among the frames yielded so far.
    pub fn time_order(&self) -> TimeOrder {
        self.order
    }
}

impl FrameSource for McapFrames<'_> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        if self.done {
            return None;
        }
        let (index, e) = self.cursor.step()?;
        let McapFrames {
            cursor,
            done,
            scale,
            conv,
            raw,
            order,
            unzstd,
        } = self;
        let cap = cursor.cap;
        let path = cap.files[e.file as usize].src.path();
        let r = cursor
            .payload(index, e)
            .and_then(|stored| {
                unzstd
                    .unpack(stored)
                    .map_err(|d| cap.unpack_error(index, e, d))
            })
            .and_then(|payload| {
                image_frame(
                    path, index, e.t, payload, cap.kind, cap.time, scale, conv, raw,
                )
            });
        match &r {
            Ok(f) => order.see(f.t_ns),
            Err(err) if !err.is_recoverable() => *done = true,
            Err(_) => {}
        }
        Some(r)
    }

    fn len_hint(&self) -> Option<usize> {
        Some(self.cursor.plan.entries.len())
    }
}

/// The frame headers of an [`McapCapture`] ([`McapCapture::frame_headers`]).
#[derive(Debug)]
pub struct McapHeaders<'a> {
    cursor: Cursor<'a>,
    order: TimeOrder,
    unzstd: MessageZstd,
}

impl McapHeaders<'_> {
    /// Backwards and repeated frame times among the headers yielded so far.
    pub fn time_order(&self) -> TimeOrder {
        self.order
    }
}

impl Iterator for McapHeaders<'_> {
    type Item = Result<FrameHeader, Error>;

    fn next(&mut self) -> Option<Self::Item> {
        let (index, e) = self.cursor.step()?;
        let cap = self.cursor.cap;
        let path = cap.files[e.file as usize].src.path();
        let max = match cap.kind {
            ImageKind::Raw => HEADER_PREFIX,
            ImageKind::Compressed => usize::MAX,
        };
        let r = self.cursor.payload_start(index, e, max);
        // A compressed message (rosbag2 per-message compression) is read whole and
        // decompressed; its header is in the decompressed bytes.
        let compressed = matches!(&r, Ok((p, _)) if is_zstd(p));
        let r = if compressed {
            let unzstd = &mut self.unzstd;
            self.cursor.payload(index, e).and_then(|stored| {
                unzstd
                    .unpack(stored)
                    .map_err(|d| cap.unpack_error(index, e, d))
                    .and_then(|p| image_header(path, index, e.t, p, p.len(), cap.kind, cap.time))
            })
        } else {
            r.and_then(|(p, full)| image_header(path, index, e.t, p, full, cap.kind, cap.time))
        };
        // A header longer than the prefix read (a huge frame id): read the whole message.
        let r = match r {
            Err(Error::BadCdr { .. }) if cap.kind == ImageKind::Raw && !compressed => self
                .cursor
                .payload(index, e)
                .and_then(|p| image_header(path, index, e.t, p, p.len(), cap.kind, cap.time)),
            other => other,
        };
        match &r {
            Ok(h) => self.order.see(h.t_ns),
            Err(err) if !err.is_recoverable() => self.cursor.done.set(true),
            Err(_) => {}
        }
        Some(r)
    }
}

/// The frame time by `time`: the stamp when it is non-zero (and asked for), else the log time.
fn frame_time(time: TimeSource, stamp_ns: u64, log_t: u64) -> u64 {
    match time {
        TimeSource::Stamp if stamp_ns != 0 => stamp_ns,
        _ => log_t,
    }
}

/// A raw Image's header checked as a frame: encoding, sizes, step and data length. `full` is
/// the payload's length (`payload` may be a prefix).
fn checked_raw_header<'p>(
    path: &Path,
    index: usize,
    t_ns: u64,
    payload: &'p [u8],
    full: usize,
) -> Result<(image_msg::ImageHeader<'p>, RawEncoding), Error> {
    let bad_cdr = |detail: crate::cdr::CdrError| Error::BadCdr {
        path: path.to_path_buf(),
        index,
        t_ns,
        detail: detail.to_string(),
    };
    let bad_image = |detail| Error::BadImage {
        path: path.to_path_buf(),
        index,
        t_ns,
        detail,
    };
    let h = image_msg::parse_image_header(payload).map_err(bad_cdr)?;
    let enc = RawEncoding::from_name(h.encoding, h.is_bigendian).ok_or_else(|| {
        Error::UnsupportedEncoding {
            path: path.to_path_buf(),
            index,
            t_ns,
            encoding: String::from_utf8_lossy(h.encoding).into_owned(),
        }
    })?;
    if h.data_count as usize > full.saturating_sub(h.data_at) {
        return Err(bad_cdr(image_msg::data_count_error(&h, full)));
    }
    check_size(h.width, h.height).map_err(bad_image)?;
    let row = u64::from(h.width) * u64::from(enc.bytes_per_pixel());
    if u64::from(h.step) < row {
        return Err(bad_image(format!(
            "step {} is smaller than width {} x {} bytes a pixel",
            h.step,
            h.width,
            enc.bytes_per_pixel()
        )));
    }
    if u64::from(h.data_count) < u64::from(h.step) * u64::from(h.height) {
        return Err(Error::ShortData {
            path: path.to_path_buf(),
            index,
            t_ns,
            len: h.data_count as usize,
            step: h.step,
            height: h.height,
        });
    }
    Ok((h, enc))
}

/// Turns a CDR image payload into an 8-bit frame (contracts §1 encodings).
#[allow(clippy::too_many_arguments)]
fn image_frame<'p>(
    path: &Path,
    index: usize,
    log_t: u64,
    payload: &'p [u8],
    kind: ImageKind,
    time: TimeSource,
    scale: &mut Mono16Scale,
    conv: &'p mut Vec<u8>,
    raw: &mut Vec<u8>,
) -> Result<Frame<'p>, Error> {
    match kind {
        ImageKind::Raw => {
            let (h, enc) = checked_raw_header(path, index, log_t, payload, payload.len())?;
            let t = frame_time(time, h.stamp_ns, log_t);
            let need = h.step as usize * h.height as usize;
            let data = &payload[h.data_at..h.data_at + need];
            Ok(match enc {
                RawEncoding::Mono8 => {
                    Frame::checked(index, t, log_t, h.width, h.height, h.step, data)?
                }
                RawEncoding::Mono16 { big_endian } => {
                    scale.convert(data, h.width, h.height, h.step, big_endian, conv);
                    let px = h.width as usize * h.height as usize;
                    Frame::checked(index, t, log_t, h.width, h.height, h.width, &conv[..px])?
                }
            })
        }
        ImageKind::Compressed => {
            let m = compressed(path, index, log_t, payload)?;
            let (format, data) = (m.1, m.0.data);
            let (w, h) = decode_compressed(format, data, scale, raw, conv).map_err(|detail| {
                Error::BadImage {
                    path: path.to_path_buf(),
                    index,
                    t_ns: log_t,
                    detail,
                }
            })?;
            let t = frame_time(time, m.0.stamp_ns, log_t);
            let px = w as usize * h as usize;
            Frame::checked(index, t, log_t, w, h, w, &conv[..px])
        }
    }
}

/// A CompressedImage with a format this reader decodes.
fn compressed<'p>(
    path: &Path,
    index: usize,
    t_ns: u64,
    payload: &'p [u8],
) -> Result<(image_msg::CompressedImageMsg<'p>, CompressedFormat), Error> {
    let m = image_msg::parse_compressed_image(payload).map_err(|e| Error::BadCdr {
        path: path.to_path_buf(),
        index,
        t_ns,
        detail: e.to_string(),
    })?;
    let format =
        CompressedFormat::from_format(m.format).ok_or_else(|| Error::UnsupportedEncoding {
            path: path.to_path_buf(),
            index,
            t_ns,
            encoding: String::from_utf8_lossy(m.format).into_owned(),
        })?;
    Ok((m, format))
}

/// A frame header from an image payload (or its start, `full` bytes in all).
fn image_header(
    path: &Path,
    index: usize,
    log_t: u64,
    payload: &[u8],
    full: usize,
    kind: ImageKind,
    time: TimeSource,
) -> Result<FrameHeader, Error> {
    match kind {
        ImageKind::Raw => {
            let (h, enc) = checked_raw_header(path, index, log_t, payload, full)?;
            Ok(FrameHeader {
                index,
                t_ns: frame_time(time, h.stamp_ns, log_t),
                log_time_ns: log_t,
                width: h.width,
                height: h.height,
                step: h.step,
                encoding: match enc {
                    RawEncoding::Mono8 => PixelEncoding::Mono8,
                    RawEncoding::Mono16 { big_endian } => PixelEncoding::Mono16 { big_endian },
                },
            })
        }
        ImageKind::Compressed => {
            let (m, format) = compressed(path, index, log_t, payload)?;
            let bad = |detail: String| Error::BadImage {
                path: path.to_path_buf(),
                index,
                t_ns: log_t,
                detail,
            };
            let (width, height, color) = compressed_dimensions(format, m.data).map_err(bad)?;
            check_size(width, height).map_err(bad)?;
            check_claim(format, width, height, color, m.data.len()).map_err(bad)?;
            if !matches!(color, image::ColorType::L8 | image::ColorType::L16) {
                return Err(bad(format!(
                    "{format:?} image is {color:?} ({width}x{height}), not 8- or 16-bit grey"
                )));
            }
            Ok(FrameHeader {
                index,
                t_ns: frame_time(time, m.stamp_ns, log_t),
                log_time_ns: log_t,
                width,
                height,
                step: width,
                encoding: match format {
                    CompressedFormat::Png => PixelEncoding::Png,
                    CompressedFormat::Jpeg => PixelEncoding::Jpeg,
                },
            })
        }
    }
}

/// Width, height and colour type from a PNG/JPEG header.
fn compressed_dimensions(
    format: CompressedFormat,
    data: &[u8],
) -> Result<(u32, u32, image::ColorType), String> {
    use image::ImageDecoder;
    let fmt = match format {
        CompressedFormat::Png => image::ImageFormat::Png,
        CompressedFormat::Jpeg => image::ImageFormat::Jpeg,
    };
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(data), fmt);
    reader.limits(decode_limits());
    let dec = reader
        .into_decoder()
        .map_err(|e| format!("cannot decode {format:?}: {e}"))?;
    let (w, h) = dec.dimensions();
    Ok((w, h, dec.color_type()))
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
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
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
            image_msg::encode_image(&mut msg, t, "cam", 4, 5, "mono8", 8, &pixels(k, 5, 4, 8))
                .unwrap();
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
        let variants: [(&str, mcap::WriteOptions); 8] = [
            (
                "schemas only in chunks",
                mcap::WriteOptions::new().repeat_schemas(false),
            ),
            (
                "schemas and channels only in chunks, no statistics",
                mcap::WriteOptions::new()
                    .repeat_schemas(false)
                    .repeat_channels(false)
                    .emit_statistics(false),
            ),
            (
                "no statistics",
                mcap::WriteOptions::new()
                    .emit_statistics(false)
                    .compression(Some(mcap::Compression::Lz4)),
            ),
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
            for c in cap.channels() {
                assert_eq!(c.message_count, Some(4), "{name}: {c:?}");
            }
            let image = &cap.channels()[1];
            assert_eq!(
                (image.schema_name.as_str(), image.schema_encoding.as_str()),
                (IMAGE_SCHEMA_NAME, "ros2msg"),
                "{name}"
            );
            let other = cap.json_messages("/other").unwrap();
            assert_eq!(
                other.iter().map(|m| m.0).collect::<Vec<_>>(),
                [10, 20, 30, 40],
                "{name}"
            );
        }
    }

    /// Chunk `c` of `chunks` holds the frames at times `c + chunks * j`: every chunk overlaps
    /// every other, the worst case for holding chunks.
    fn write_interleaved(path: &Path, chunks: u64, per_chunk: u64) {
        write_chunks(
            path,
            Some(mcap::Compression::Zstd),
            chunks,
            per_chunk,
            false,
        );
    }

    /// [`write_interleaved`] with a compression, and with each chunk's messages written in
    /// falling time order when `reversed` (so its play list walks the chunk backwards).
    fn write_chunks(
        path: &Path,
        compression: Option<mcap::Compression>,
        chunks: u64,
        per_chunk: u64,
        reversed: bool,
    ) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(None)
            .create(file)
            .unwrap();
        let schema = w
            .add_schema(IMAGE_SCHEMA_NAME, "ros2msg", IMAGE_MSG_DEF.as_bytes())
            .unwrap();
        let ch = w
            .add_channel(schema, DEFAULT_IMAGE_TOPIC, "cdr", &BTreeMap::new())
            .unwrap();
        let mut msg = Vec::new();
        for c in 0..chunks {
            for j in 0..per_chunk {
                let j = if reversed { per_chunk - 1 - j } else { j };
                let t = c + chunks * j;
                let px = pixels(t as usize, 5, 4, 8);
                image_msg::encode_image(&mut msg, t, "cam", 4, 5, "mono8", 8, &px).unwrap();
                let h = MessageHeader {
                    channel_id: ch,
                    sequence: t as u32,
                    log_time: t,
                    publish_time: t,
                };
                w.write_to_known_channel(&h, &msg).unwrap();
            }
            w.flush().unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn interleaved_chunks_stay_within_the_cache_budget() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("interleaved.mcap");
        let (chunks, per) = (16u64, 4u64);
        write_interleaved(&path, chunks, per);
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        assert_eq!(cap.chunk_count(), chunks as usize);
        let sizes: Vec<u64> = cap
            .chunks
            .iter()
            .map(|c| {
                let n = Unpacker::default().load(&cap.files[0].src, c, &mut Vec::new());
                n.unwrap() as u64
            })
            .collect();
        let (largest, total) = (*sizes.iter().max().unwrap(), sizes.iter().sum::<u64>());
        for (budget, max_loads) in [(u64::MAX, chunks as usize), (2 * largest, usize::MAX)] {
            let mut frames = cap.frames();
            frames.cursor.budget = budget;
            let mut t = Vec::new();
            while let Some(f) = frames.next_frame() {
                let f = f.unwrap();
                assert_eq!(f.data, pixels(f.t_ns as usize, 5, 4, 8), "t {}", f.t_ns);
                t.push(f.t_ns);
            }
            assert_eq!(t, (0..chunks * per).collect::<Vec<_>>());
            let c = &frames.cursor;
            assert!(c.loads <= max_loads, "budget {budget}: {} loads", c.loads);
            if budget < u64::MAX {
                // At most the budget, the chunk being read included; chunks were read again
                // instead.
                assert!(c.peak_held <= budget, "held {} bytes", c.peak_held);
                assert!(c.loads > chunks as usize, "{} loads", c.loads);
            } else {
                // Every chunk held at once (and the stored bytes of the one read last).
                assert!(c.peak_held >= total, "held {} of {total}", c.peak_held);
            }
        }
    }

    /// Frames and headers of `path` read with a chunk budget of `budget` bytes.
    fn read_with_budget(cap: &McapCapture, budget: u64) -> (Vec<Result<u64, Error>>, usize, u64) {
        let mut frames = cap.frames();
        frames.cursor.budget = budget;
        let mut got = Vec::new();
        while let Some(f) = frames.next_frame() {
            got.push(f.map(|f| {
                assert_eq!(f.data, pixels(f.t_ns as usize, 5, 4, 8), "t {}", f.t_ns);
                f.t_ns
            }));
        }
        (got, frames.cursor.loads, frames.cursor.peak_held)
    }

    #[test]
    fn chunks_too_large_to_hold_are_streamed_one_message_at_a_time() {
        let dir = tempfile::tempdir().unwrap();
        let codecs = [
            None,
            Some(mcap::Compression::Lz4),
            Some(mcap::Compression::Zstd),
        ];
        for (n, codec) in codecs.into_iter().enumerate() {
            let path = dir.path().join(format!("streamed-{n}.mcap"));
            let (chunks, per) = (4u64, 5u64);
            write_chunks(&path, codec, chunks, per, false);
            let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
            // A budget smaller than any chunk: every chunk is a stream, each opened once (4
            // overlapping streams fit MAX_STREAMS), and only one message is held.
            let (got, loads, peak) = read_with_budget(&cap, 64);
            let times: Vec<u64> = got.into_iter().map(Result::unwrap).collect();
            assert_eq!(times, (0..chunks * per).collect::<Vec<_>>(), "{codec:?}");
            assert_eq!(loads, chunks as usize, "{codec:?}");
            let message = (cdr_len(5, 4, 8)) as u64;
            assert!(peak <= message, "{codec:?}: held {peak} bytes");
            // Headers too.
            let mut h = cap.frame_headers();
            h.cursor.budget = 64;
            assert_eq!(h.filter(Result::is_ok).count(), (chunks * per) as usize);
        }
    }

    fn cdr_len(width: u32, height: u32, step: u32) -> usize {
        let mut msg = Vec::new();
        image_msg::encode_image(
            &mut msg,
            0,
            "cam",
            height,
            width,
            "mono8",
            step,
            &vec![0; (step * height) as usize],
        )
        .unwrap();
        msg.len()
    }

    #[test]
    fn streamed_chunks_read_out_of_order_or_damaged_give_frame_errors_in_bounded_work() {
        let dir = tempfile::tempdir().unwrap();
        // More overlapping chunks than streams: some are opened again, each at most
        // MAX_STREAM_OPENS times; every frame still comes, in order.
        let path = dir.path().join("many.mcap");
        write_chunks(&path, Some(mcap::Compression::Zstd), 12, 3, false);
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        let (got, loads, _) = read_with_budget(&cap, 64);
        assert!(got.iter().all(Result::is_ok));
        assert!(
            loads > 12 && loads <= 12 * MAX_STREAM_OPENS as usize,
            "{loads}"
        );
        // One chunk whose messages are stored in falling time order: each frame needs the
        // stream from the start again; past MAX_STREAM_OPENS its frames are errors that say
        // why, and the walk goes on.
        let path = dir.path().join("reversed.mcap");
        let per = u64::from(MAX_STREAM_OPENS) + 4;
        write_chunks(&path, Some(mcap::Compression::Lz4), 1, per, true);
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        let (got, loads, _) = read_with_budget(&cap, 64);
        assert_eq!(got.len(), per as usize);
        assert_eq!(loads, MAX_STREAM_OPENS as usize);
        let ok = got.iter().filter(|r| r.is_ok()).count();
        assert_eq!(ok, MAX_STREAM_OPENS as usize);
        let e = got.last().unwrap().as_ref().unwrap_err();
        assert!(
            e.is_recoverable() && e.to_string().contains("out of order"),
            "{e}"
        );
        // A damaged streamed chunk: its CRC pass fails before any of its frames is given.
        let path = dir.path().join("damaged.mcap");
        write_chunks(&path, None, 2, 3, false);
        let mut bytes = std::fs::read(&path).unwrap();
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        let first = cap.chunks[0].uncompressed_records_at() as usize;
        drop(cap);
        // A pixel byte of the first chunk's first message.
        bytes[first + 9 + 22 + 60] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        let (got, _, _) = read_with_budget(&cap, 64);
        let bad: Vec<bool> = got
            .iter()
            .map(|r| matches!(r, Err(Error::DamagedChunk { chunk_error, .. }) if matches!(**chunk_error, Error::BadCrc { .. })))
            .collect();
        // Chunk 0 holds the even times.
        assert_eq!(bad, [true, false, true, false, true, false]);
    }

    /// Random access: frames from any index, through the message index, reading only the
    /// chunk that holds the asked frame.
    #[test]
    fn frames_from_an_index_read_only_their_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("seek.mcap");
        let (chunks, per) = (16u64, 4u64);
        write_interleaved(&path, chunks, per);
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        let all: Vec<(usize, u64)> = {
            let mut f = cap.frames();
            let mut v = Vec::new();
            while let Some(x) = f.next_frame() {
                let x = x.unwrap();
                v.push((x.index, x.t_ns));
            }
            v
        };
        for start in [0usize, 1, 37, 63] {
            let mut f = cap.frames_from(start);
            let first = f.next_frame().unwrap().unwrap();
            assert_eq!((first.index, first.t_ns), all[start]);
            assert_eq!(first.data, pixels(first.t_ns as usize, 5, 4, 8));
            assert_eq!(f.chunk_loads(), 1, "start {start}");
            let mut n = 1;
            while let Some(x) = f.next_frame() {
                let x = x.unwrap();
                assert_eq!((x.index, x.t_ns), all[start + n]);
                n += 1;
            }
            assert_eq!(start + n, all.len());
        }
        assert!(cap.frames_from(all.len()).next_frame().is_none());
        assert!(cap.frames_from(usize::MAX).next_frame().is_none());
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
