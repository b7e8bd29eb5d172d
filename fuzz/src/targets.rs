//! The fuzz target bodies: arbitrary bytes in, the parser driven as the tools drive it.
//!
//! A target returns normally for every input a parser rejects with an error; it panics only on
//! a bug. Loops over a reader's output are bounded ([`MAX_STEPS`]), so a reader that never ends
//! fails instead of hanging.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use beacon_capture::foxglove::messages as fox;
use beacon_capture::messages::{
    CameraInfo, Imu, NavSatFix, Odometry, PoseWithCovarianceStamped, StringMsg,
};
use beacon_capture::ros::{self, RosMessage};
use beacon_capture::{FolderCapture, Frame, FrameSource, McapCapture, OpenOptions, TimeSource};
use beacon_core::Id;
use beacon_proto::{Deframer, Request, Response};
use host_decoder::{Decoder, DecoderConfig, Mode};

/// Most items a reader may yield for one input; more means it does not end.
pub const MAX_STEPS: usize = 100_000;

thread_local! {
    static SCRATCH: RefCell<Option<tempfile::TempDir>> = const { RefCell::new(None) };
}

/// A per-thread scratch folder for targets that need files (kept for the thread's life).
pub(crate) fn scratch() -> PathBuf {
    SCRATCH.with(|s| {
        s.borrow_mut()
            .get_or_insert_with(|| {
                tempfile::Builder::new()
                    .prefix("irbeacon-fuzz")
                    .tempdir()
                    .expect("scratch folder")
            })
            .path()
            .to_path_buf()
    })
}

/// Reads every frame of `src` (skipping recoverable errors, as `decode` does) and touches
/// every pixel; returns the frames read.
pub(crate) fn drain(src: &mut dyn FrameSource) -> usize {
    let mut frames = 0;
    for step in 0.. {
        assert!(step < MAX_STEPS, "frame source does not end");
        match src.next_frame() {
            None => break,
            Some(Ok(f)) => {
                // The reader promised a checked frame: every row is in bounds.
                let _ = f.pixel_sum();
                assert!(f.step >= f.width && f.width > 0 && f.height > 0);
                frames += 1;
            }
            Some(Err(e)) => {
                let _ = e.to_string();
            }
        }
    }
    frames
}

/// Reads `topic` as `M` when its channel has `M`'s schema.
fn read_topic<M: RosMessage>(cap: &McapCapture) {
    for topic in ros::topics_of::<M>(cap) {
        match ros::read_messages::<M>(cap, &topic) {
            Ok(v) => assert!(v.len() <= MAX_STEPS * 16),
            Err(e) => {
                let _ = e.to_string();
            }
        }
    }
}

/// The MCAP reader over arbitrary bytes (a file in a scratch folder): opened as `decode` opens
/// it, with and without `allow_truncated` and with both time sources; every frame read, the
/// frame headers listed, the ground-truth text and the ROS sensor topics read.
pub fn mcap(data: &[u8]) {
    let path = scratch().join("input.mcap");
    std::fs::write(&path, data).expect("write scratch file");
    mcap_file(&path);
}

pub(crate) fn mcap_file(path: &Path) {
    for (allow_truncated, time) in [(false, TimeSource::Stamp), (true, TimeSource::Log)] {
        let opts = OpenOptions {
            allow_truncated,
            time,
            ..OpenOptions::default()
        };
        let cap = match McapCapture::open(path, &opts) {
            Ok(c) => c,
            Err(e) => {
                let _ = e.to_string();
                continue;
            }
        };
        let n = drain(&mut cap.frames());
        if let Some(count) = cap.frame_count() {
            assert!(n <= count, "{n} frames read of {count} listed");
        }
        for (i, h) in cap.frame_headers().enumerate() {
            assert!(i < MAX_STEPS, "frame headers do not end");
            if let Err(e) = h {
                let _ = e.to_string();
            }
        }
        let _ = cap.json_messages(beacon_capture::GROUND_TRUTH_TOPIC);
        read_topic::<Odometry>(&cap);
        read_topic::<Imu>(&cap);
        read_topic::<NavSatFix>(&cap);
        read_topic::<CameraInfo>(&cap);
        read_topic::<PoseWithCovarianceStamped>(&cap);
        read_topic::<fox::ImageAnnotations>(&cap);
    }
}

/// Decodes `bytes` as `M`; when that works, encoding it and decoding that again must give the
/// same bytes (the encoder and the decoder agree).
fn cdr_round_trip<M: RosMessage>(bytes: &[u8]) {
    let Ok(m) = ros::decode_message::<M>(bytes) else {
        return;
    };
    let mut first = Vec::new();
    if ros::encode_message(&m, &mut first).is_err() {
        return;
    }
    let again = ros::decode_message::<M>(&first)
        .unwrap_or_else(|e| panic!("{}: re-decoding the encoded message: {e}", M::DEF.name));
    let mut second = Vec::new();
    ros::encode_message(&again, &mut second).expect("encoding a decoded message");
    assert_eq!(first, second, "{}: encode/decode not stable", M::DEF.name);
}

/// The CDR parsers of `beacon-capture` over arbitrary bytes: `Image`, `CompressedImage` and
/// every ROS message type the crate reads (each decoded, and re-encoded when it decodes).
pub fn cdr(data: &[u8]) {
    if let Ok(img) = beacon_capture::parse_image(data) {
        // What the MCAP reader makes of a parsed image: a checked frame or an error.
        let _ = Frame::new_checked(0, img.stamp_ns, img.width, img.height, img.step, img.data)
            .map(|f| f.pixel_sum());
        // The writer refuses a NUL inside a string (C readers would cut it there), which the
        // reader passes through as bytes; such an image is not re-encoded.
        fn text(b: &[u8]) -> Option<&str> {
            std::str::from_utf8(b).ok().filter(|s| !s.contains('\0'))
        }
        if let Some(enc) = text(img.encoding) {
            if let Some(frame_id) = text(img.frame_id) {
                let mut out = Vec::new();
                beacon_capture::encode_image(
                    &mut out,
                    img.stamp_ns,
                    frame_id,
                    img.height,
                    img.width,
                    enc,
                    img.step,
                    img.data,
                )
                .expect("encoding a parsed image");
                let back = beacon_capture::parse_image(&out).expect("re-parsing an encoded image");
                assert_eq!(
                    (back.height, back.width, back.step, back.data, back.encoding),
                    (img.height, img.width, img.step, img.data, img.encoding)
                );
            }
        }
    }
    let _ = beacon_capture::parse_compressed_image(data);
    cdr_round_trip::<StringMsg>(data);
    cdr_round_trip::<Odometry>(data);
    cdr_round_trip::<Imu>(data);
    cdr_round_trip::<NavSatFix>(data);
    cdr_round_trip::<CameraInfo>(data);
    cdr_round_trip::<PoseWithCovarianceStamped>(data);
    cdr_round_trip::<fox::ImageAnnotations>(data);
    cdr_round_trip::<fox::PoseInFrame>(data);
    cdr_round_trip::<fox::LocationFix>(data);
}

/// Separates the files of one `folder` input.
pub const FILE_SEPARATOR: &[u8] = b"--next-file--";

/// The frame-folder reader over arbitrary frame files. The first byte picks the options (bit
/// 0: `--fps` instead of times from the names) and, in bits 1-4, each file's extension
/// (`pgm` or `png`); the rest is up to four files separated by [`FILE_SEPARATOR`], named
/// `0`, `10000000`, ... (10 ms apart).
pub fn folder(data: &[u8]) {
    let Some((&flags, rest)) = data.split_first() else {
        return;
    };
    let dir = scratch().join("folder");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    let mut files = 0;
    let mut rest = rest;
    while files < 4 {
        let (file, tail) = match find(rest, FILE_SEPARATOR) {
            Some(i) => (&rest[..i], Some(&rest[i + FILE_SEPARATOR.len()..])),
            None => (rest, None),
        };
        let ext = if flags >> (1 + files) & 1 == 0 {
            "pgm"
        } else {
            "png"
        };
        let name = format!("{}.{ext}", files as u64 * 10_000_000);
        std::fs::write(dir.join(name), file).expect("write frame file");
        files += 1;
        match tail {
            Some(t) => rest = t,
            None => break,
        }
    }
    let opts = OpenOptions {
        fps: (flags & 1 == 1).then_some(100.0),
        ..OpenOptions::default()
    };
    match FolderCapture::open(&dir, &opts) {
        Ok(cap) => {
            let n = drain(&mut cap.frames());
            assert!(n <= cap.frame_count());
            for (i, h) in cap.frame_headers().enumerate() {
                assert!(i < MAX_STEPS, "frame headers do not end");
                let _ = h.map_err(|e| e.to_string());
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Takes bytes off the front of a fuzz input.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }

    fn u64(&mut self) -> Option<u64> {
        let (head, rest) = self.0.split_first_chunk::<8>()?;
        self.0 = rest;
        Some(u64::from_le_bytes(*head))
    }
}

/// `host_decoder::Decoder::process` on a sequence of small frames with arbitrary timestamps.
///
/// Byte 0: bit 0 the mode (paper or robust), bit 1 whether the paper identifiers are known,
/// bit 2 `all_tracks`. Then frames, each: a size byte pair (width, height: 1-64 from the low 6
/// bits; a width or height byte of 0xFF gives a frame of width or height 0, and 0xFE one
/// whose data is shorter than its geometry), a padding byte (step = width + low 2 bits), a
/// time byte (0-199: that many ms after the previous frame; 200-249: that many minus 200 ms
/// back; 250-255: an absolute u64 follows), then the pixels (cycled from what is left when
/// the input runs short).
pub fn decoder(data: &[u8]) {
    let mut b = Bytes(data);
    let Some(flags) = b.u8() else {
        return;
    };
    let mode = if flags & 1 == 0 {
        Mode::Paper
    } else {
        Mode::Robust
    };
    let ids: Vec<Id> = if flags & 2 != 0 {
        beacon_core::PAPER_IDS
            .iter()
            .filter_map(|s| Id::parse(s).ok())
            .collect()
    } else {
        Vec::new()
    };
    let mut cfg = DecoderConfig::for_mode(mode);
    cfg.all_tracks = flags & 4 != 0;
    let mut dec = Decoder::new(cfg, &ids).expect("default decoder config");
    let mut t: u64 = 1_700_000_000_000_000_000;
    let mut buf = Vec::new();
    for index in 0..512 {
        let (Some(wb), Some(hb), Some(pad), Some(tb)) = (b.u8(), b.u8(), b.u8(), b.u8()) else {
            break;
        };
        t = match tb {
            0..=199 => t.saturating_add(u64::from(tb) * 1_000_000),
            200..=249 => t.saturating_sub(u64::from(tb - 200) * 1_000_000),
            _ => match b.u64() {
                Some(abs) => abs,
                None => break,
            },
        };
        let side = |v: u8| u32::from(v & 63) + 1;
        let (width, height) = (
            if wb == 0xFF { 0 } else { side(wb) },
            if hb == 0xFF { 0 } else { side(hb) },
        );
        let step = width + u32::from(pad & 3);
        let mut need = step as usize * height as usize;
        if wb == 0xFE || hb == 0xFE {
            need /= 2;
        }
        buf.clear();
        let px = b.0.get(..need.min(b.0.len())).unwrap_or_default();
        b.0 = &b.0[px.len()..];
        if px.is_empty() {
            buf.resize(need, 0);
        } else {
            buf.extend(px.iter().copied().cycle().take(need));
        }
        // A view with whatever geometry the input says: the decoder checks it itself.
        let frame = Frame {
            index,
            t_ns: t,
            log_time_ns: t,
            width,
            height,
            step,
            data: &buf,
        };
        let stats = dec.process(&frame);
        assert!(
            stats.active_tracks <= 4096,
            "{} tracks",
            stats.active_tracks
        );
        let _ = dec.events().len();
    }
    dec.finish();
    let report = dec.into_report("fuzz.mcap");
    serde_json::to_string(&report).expect("report serialises");
}

/// The beacon protocol: the stream deframer over arbitrary bytes, and the request and response
/// parsers on every frame it yields. A message that parses re-encodes to a frame that parses to
/// the same message.
pub fn proto(data: &[u8]) {
    let mut raw = [0u8; beacon_proto::MAX_FRAME];
    let _ = beacon_proto::cobs::decode(data, &mut raw);
    let _ = beacon_proto::Frame::new_checked(data);
    let _ = beacon_proto::hid_report(data);
    let mut de = Deframer::new();
    for &byte in data {
        let Some(Ok(frame)) = de.push(byte) else {
            continue;
        };
        let (seq, req, resp) = (frame.seq(), Request::parse(&frame), Response::parse(&frame));
        let mut wire = [0u8; beacon_proto::MAX_WIRE];
        if let Ok(req) = req {
            let n = req.encode(seq, &mut wire).expect("encode a parsed request");
            assert_eq!(reparse(&wire[..n], Request::parse), Some(req));
        }
        if let Ok(resp) = resp {
            let n = resp
                .encode(seq, &mut wire)
                .expect("encode a parsed response");
            assert_eq!(reparse(&wire[..n], Response::parse), Some(resp));
        }
    }
}

/// Deframes `wire` (one encoded frame) and parses it with `parse`.
fn reparse<T>(
    wire: &[u8],
    parse: fn(&beacon_proto::Frame<'_>) -> Result<T, beacon_proto::Error>,
) -> Option<T> {
    let mut de = Deframer::new();
    let mut out = None;
    for &byte in wire {
        if let Some(r) = de.push(byte) {
            let frame = r.expect("an encoded frame deframes");
            out = Some(parse(&frame).expect("an encoded message parses"));
        }
    }
    out
}
