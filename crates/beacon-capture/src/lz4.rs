//! LZ4 frame-format decompression straight into a caller-owned, growing buffer.
//!
//! `lz4_flex::frame::FrameDecoder` decompresses into its own buffer and copies out through
//! `io::Read`; chunks of a capture are decompressed once per chunk into a reused buffer, so this
//! walks the frame format itself and lets `lz4_flex::block` write each block in place. Linked
//! blocks use the output written so far as their dictionary, which is exactly the preceding
//! bytes of the buffer. The buffer grows block by block, by no more than a block's input can
//! expand to (an LZ4 block cannot expand beyond 255 times its size), so a chunk that claims a
//! huge size but holds a few bytes never makes it grow. Checksums (xxHash32) are skipped: the
//! MCAP chunk CRC covers the result.

const MAGIC: u32 = 0x184D_2204;
const SKIPPABLE_MASK: u32 = 0xFFFF_FFF0;
const SKIPPABLE: u32 = 0x184D_2A50;
/// The LZ4 match window: a block can refer back at most this far.
const WINDOW: usize = 64 * 1024;

fn u32_at(b: &[u8], at: usize) -> Result<u32, &'static str> {
    b.get(
        at..at
            .checked_add(4)
            .ok_or("input ends inside a 32-bit field")?,
    )
    .and_then(|s| s.try_into().ok())
    .map(u32::from_le_bytes)
    .ok_or("input ends inside a 32-bit field")
}

// The block decoders get functions of their own: inlined into the frame walk, LLVM stopped
// inlining lz4_flex's short fixed-size match copies (a memmove call per match, 38% slower).
#[inline(never)]
fn block_into(block: &[u8], out: &mut [u8]) -> Result<usize, lz4_flex::block::DecompressError> {
    lz4_flex::block::decompress_into(block, out)
}

#[inline(never)]
fn block_into_with_dict(
    block: &[u8],
    out: &mut [u8],
    dict: &[u8],
) -> Result<usize, lz4_flex::block::DecompressError> {
    lz4_flex::block::decompress_into_with_dict(block, out, dict)
}

/// Decompresses the LZ4 frames in `input` into `out`, producing at most `limit` bytes, and
/// returns how many were written to the front of `out`. `out` only grows (its length is kept
/// as a high-water mark, so a reused buffer is not zero-filled again); the error says what is
/// malformed.
pub fn decompress_frames(
    input: &[u8],
    out: &mut Vec<u8>,
    limit: usize,
) -> Result<usize, &'static str> {
    let mut at = 0usize;
    let mut written = 0usize;
    while at < input.len() {
        let magic = u32_at(input, at)?;
        if magic & SKIPPABLE_MASK == SKIPPABLE {
            let n = u32_at(input, at + 4)? as usize;
            at = at
                .checked_add(8)
                .and_then(|a| a.checked_add(n))
                .ok_or("skippable frame length overflows")?;
            if at > input.len() {
                return Err("input ends inside a skippable frame");
            }
            continue;
        }
        if magic != MAGIC {
            return Err("bad LZ4 frame magic");
        }
        at += 4;
        let flg = *input
            .get(at)
            .ok_or("input ends inside the frame descriptor")?;
        let bd = *input
            .get(at + 1)
            .ok_or("input ends inside the frame descriptor")?;
        if flg >> 6 != 1 {
            return Err("unsupported LZ4 frame version");
        }
        let independent = flg & 0x20 != 0;
        let block_checksum = flg & 0x10 != 0;
        let content_size = flg & 0x08 != 0;
        let content_checksum = flg & 0x04 != 0;
        let dict_id = flg & 0x01 != 0;
        let max_block = match (bd >> 4) & 0x7 {
            4 => 64 * 1024,
            5 => 256 * 1024,
            6 => 1024 * 1024,
            7 => 4 * 1024 * 1024,
            _ => return Err("bad LZ4 block maximum size"),
        };
        if dict_id {
            return Err("LZ4 frames with a dictionary id are not supported");
        }
        // FLG, BD, optional content size, header checksum byte.
        at += 2 + if content_size { 8 } else { 0 } + 1;
        if at > input.len() {
            return Err("input ends inside the frame descriptor");
        }
        let frame_start = written;
        loop {
            let word = u32_at(input, at)?;
            at += 4;
            if word == 0 {
                break;
            }
            let stored = word & 0x8000_0000 != 0;
            let len = (word & 0x7FFF_FFFF) as usize;
            if len > max_block {
                return Err("LZ4 block larger than the frame's maximum block size");
            }
            let block = input.get(at..at + len).ok_or("input ends inside a block")?;
            at += len + if block_checksum { 4 } else { 0 };
            let room = limit - written;
            // What this block can produce at most: its own bytes when stored, else no more
            // than the block maximum, the chunk's claimed size, or 255 bytes per input byte.
            let cap = if stored {
                len
            } else {
                max_block
                    .min(room)
                    .min(len.saturating_mul(255).saturating_add(64))
            };
            if stored && len > room {
                return Err("decompressed data longer than the chunk's uncompressed size");
            }
            if out.len() < written + cap {
                out.resize(written + cap, 0);
            }
            if stored {
                out[written..written + len].copy_from_slice(block);
                written += len;
            } else {
                let (head, tail) = out.split_at_mut(written);
                let n = if independent {
                    block_into(block, &mut tail[..cap])
                } else {
                    let dict = &head[frame_start.max(written.saturating_sub(WINDOW))..];
                    block_into_with_dict(block, &mut tail[..cap], dict)
                }
                .map_err(|_| {
                    if cap == room {
                        "corrupt LZ4 block, or decompressed data longer than the chunk's uncompressed size"
                    } else {
                        "corrupt LZ4 block"
                    }
                })?;
                written += n;
            }
        }
        if content_checksum {
            at += 4;
        }
        if at > input.len() {
            return Err("input ends inside a checksum");
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `lz4.frame.compress(b"abcabcabcabcabcabc" * 8 + bytes(range(40)), content_checksum=True,
    /// block_size=BLOCKSIZE_MAX64KB)` from the Python `lz4` package (4.x): content size and
    /// content checksum present, one compressed block.
    static PY_FRAME: [u8; 76] = [
        0x04, 0x22, 0x4d, 0x18, 0x6c, 0x40, 0xb8, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xc8,
        0x31, 0x00, 0x00, 0x00, 0x3f, 0x61, 0x62, 0x63, 0x03, 0x00, 0x7a, 0xf0, 0x19, 0x00, 0x01,
        0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0a, 0x0b, 0x0c, 0x0d, 0x0e, 0x0f, 0x10,
        0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x1b, 0x1c, 0x1d, 0x1e, 0x1f,
        0x20, 0x21, 0x22, 0x23, 0x24, 0x25, 0x26, 0x27, 0x00, 0x00, 0x00, 0x00, 0xbc, 0xba, 0x00,
        0x8e,
    ];

    #[test]
    fn decodes_a_frame_written_by_another_implementation() {
        let mut out = Vec::new();
        assert_eq!(decompress_frames(&PY_FRAME, &mut out, 1000).unwrap(), 184);
        let expected: Vec<u8> = b"abcabcabcabcabcabc"
            .repeat(8)
            .into_iter()
            .chain(0u8..40)
            .collect();
        assert_eq!(&out[..184], expected.as_slice());
        // A claimed size smaller than the data is an error, and the buffer stays small.
        let mut small = Vec::new();
        assert!(decompress_frames(&PY_FRAME, &mut small, 100).is_err());
        assert!(small.len() <= 100, "{}", small.len());
    }

    #[test]
    fn stored_blocks_and_concatenated_frames() {
        // Two frames, each one uncompressed block (high bit set), no checksums.
        let frame = |payload: &[u8]| {
            let mut f = vec![0x04, 0x22, 0x4d, 0x18, 0x60, 0x40, 0x00];
            f.extend_from_slice(&(payload.len() as u32 | 0x8000_0000).to_le_bytes());
            f.extend_from_slice(payload);
            f.extend_from_slice(&[0, 0, 0, 0]);
            f
        };
        let input = [frame(b"hello "), frame(b"world")].concat();
        let mut out = vec![9u8; 40];
        assert_eq!(decompress_frames(&input, &mut out, 11).unwrap(), 11);
        assert_eq!(&out[..11], b"hello world");
        assert_eq!(out.len(), 40, "a larger buffer is reused as it is");
        assert!(decompress_frames(&input, &mut out, 10).is_err());
        assert_eq!(decompress_frames(&input, &mut out, 12), Ok(11));
        for n in 0..input.len() {
            let r = decompress_frames(&input[..n], &mut Vec::new(), 11);
            assert!(r.is_err() || r.is_ok_and(|w| w < 11), "prefix {n} accepted");
        }
    }

    #[test]
    fn a_huge_claimed_size_does_not_grow_the_buffer() {
        // One compressed block of 8 bytes in a frame with 4 MiB blocks, claimed 1 GiB.
        let mut f = vec![0x04, 0x22, 0x4d, 0x18, 0x60, 0x70, 0x00];
        f.extend_from_slice(&8u32.to_le_bytes());
        f.extend_from_slice(&[0x10, b'a', 0x01, 0x00, 0xff, 0xff, 0xff, 0x00]);
        f.extend_from_slice(&[0, 0, 0, 0]);
        let mut out = Vec::new();
        let r = decompress_frames(&f, &mut out, 1 << 30);
        assert!(out.len() <= 8 * 255 + 64, "grew to {}", out.len());
        assert!(r.is_err() || r.is_ok_and(|n| n <= out.len()));
    }
}
