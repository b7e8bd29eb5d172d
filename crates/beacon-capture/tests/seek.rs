//! Random access (issue 14, the viewer's seeks): frames read from any index through the chunk
//! and message indexes are the sequential reader's frames byte for byte, and an index that
//! points where it must not gives an error naming it, never a panic or a huge allocation.

use std::path::Path;

use beacon_capture::{
    open_capture, CaptureWriter, Compression, FrameSource, OpenOptions, WriterOptions,
};

const W: u32 = 7;
const H: u32 = 5;
const N: usize = 60;

fn pixels(i: usize) -> Vec<u8> {
    (0..(W * H) as usize)
        .map(|k| (i * 31 + k * 7) as u8)
        .collect()
}

/// `N` frames in chunks of about four frames.
fn write(path: &Path, compression: Compression) {
    let opts = WriterOptions {
        compression,
        chunk_size: Some(160),
        ..WriterOptions::default()
    };
    let mut w = CaptureWriter::create(path, &opts).unwrap();
    for i in 0..N {
        w.write_frame(1_000 + i as u64 * 10_000_000, W, H, W, &pixels(i))
            .unwrap();
    }
    w.finish().unwrap();
}

fn owned(f: &beacon_capture::Frame<'_>) -> (usize, u64, Vec<u8>) {
    let mut px = Vec::new();
    for r in f.rows() {
        px.extend_from_slice(r);
    }
    (f.index, f.t_ns, px)
}

#[test]
fn frames_from_any_index_are_the_sequential_frames() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        write(&path, compression);
        let cap = open_capture(&path, &OpenOptions::default()).unwrap();
        let mut all = Vec::new();
        let mut f = cap.frames();
        while let Some(x) = f.next_frame() {
            all.push(owned(&x.unwrap()));
        }
        assert_eq!(all.len(), N);
        for (i, a) in all.iter().enumerate() {
            assert_eq!(a.2, pixels(i), "{compression:?} frame {i}");
        }
        // Every start, read alone, and a few frames on from it.
        for start in 0..N {
            let mut f = cap.frames_from(start);
            for want in all.iter().skip(start).take(3) {
                let x = f.next_frame().unwrap().unwrap();
                assert_eq!(&owned(&x), want, "{compression:?} from {start}");
            }
        }
        assert!(cap.frames_from(N).next_frame().is_none());
    }
}

fn le_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// The byte offsets of the chunk index records' bodies in the summary (the footer's summary
/// CRC is zeroed, so that the patched summary is read rather than refused for its CRC).
fn chunk_index_bodies(bytes: &mut [u8]) -> Vec<usize> {
    const MAGIC: usize = 8;
    let footer = bytes.len() - MAGIC - (1 + 8 + 20);
    assert_eq!(bytes[footer], 0x02, "footer opcode");
    let summary = le_u64(bytes, footer + 9) as usize;
    bytes[footer + 9 + 16..footer + 9 + 20].fill(0);
    let mut at = summary;
    let mut out = Vec::new();
    while at < footer {
        let (op, len) = (bytes[at], le_u64(bytes, at + 1) as usize);
        if op == 0x08 {
            out.push(at + 9);
        }
        at += 9 + len;
    }
    assert!(out.len() > 4, "{} chunk indexes", out.len());
    out
}

/// Opens the patched file and reads from frame 20 and from the start: each must be an error
/// (at open or while reading), never a panic.
fn first_error(path: &Path) -> String {
    let cap = match open_capture(path, &OpenOptions::default()) {
        Ok(c) => c,
        Err(e) => return format!("{e:#}: {}", source_chain(&e)),
    };
    for start in [20, 0] {
        let mut f = cap.frames_from(start);
        while let Some(x) = f.next_frame() {
            if let Err(e) = x {
                return format!("{e:#}: {}", source_chain(&e));
            }
        }
    }
    panic!(
        "{}: the patched index was read without an error",
        path.display()
    );
}

fn source_chain(e: &dyn std::error::Error) -> String {
    let mut s = String::new();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(&c.to_string());
        s.push_str("; ");
        cur = c.source();
    }
    s
}

#[test]
fn a_chunk_index_pointing_outside_the_file_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let clean = dir.path().join("clean.mcap");
    write(&clean, Compression::Zstd);
    let original = std::fs::read(&clean).unwrap();
    let len = original.len() as u64;
    // (what is patched, body offset in the chunk index, value)
    let cases: [(&str, usize, u64); 4] = [
        ("chunk start past the end of the file", 16, len + 4096),
        ("chunk start near u64::MAX", 16, u64::MAX - 8),
        ("chunk length past the end of the file", 24, 1 << 40),
        // The first entry of the message index offsets map (after its u32 byte length and
        // the u16 channel id).
        (
            "message index past the end of the file",
            32 + 4 + 2,
            len + 100,
        ),
    ];
    for (name, field, value) in cases {
        let mut bytes = original.clone();
        let bodies = chunk_index_bodies(&mut bytes);
        // A chunk in the middle, where a seek to frame 20 goes.
        let body = bodies[bodies.len() / 2];
        bytes[body + field..body + field + 8].copy_from_slice(&value.to_le_bytes());
        let path = dir.path().join(format!("{}.mcap", name.replace(' ', "-")));
        std::fs::write(&path, &bytes).unwrap();
        let e = first_error(&path);
        assert!(
            e.contains("chunk index") || e.contains("message index") || e.contains("past the end"),
            "{name}: {e}"
        );
    }
}

#[test]
fn a_chunk_index_pointing_at_another_record_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let clean = dir.path().join("clean.mcap");
    write(&clean, Compression::Lz4);
    let mut bytes = std::fs::read(&clean).unwrap();
    let bodies = chunk_index_bodies(&mut bytes);
    // The middle chunk's start moved onto the header record, just after the magic: inside
    // the data section, but not a chunk.
    let mid = bodies[bodies.len() / 2];
    bytes[mid + 16..mid + 24].copy_from_slice(&8u64.to_le_bytes());
    let path = dir.path().join("moved.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let e = first_error(&path);
    assert!(e.contains("chunk"), "{e}");
}
