//! LZ4 frame-format decompression straight into a caller-owned buffer.
//!
//! `lz4_flex::frame::FrameDecoder` decompresses into its own buffer and copies out through
//! `io::Read`; chunks of a capture are decompressed once per chunk into a reused buffer, so this
//! walks the frame format itself and lets `lz4_flex::block` write each block in place. Linked
//! blocks use the output written so far as their dictionary, which is exactly the preceding
//! bytes of the buffer. Checksums (xxHash32) are skipped: the MCAP chunk CRC covers the result.

const MAGIC: u32 = 0x184D_2204;
const SKIPPABLE_MASK: u32 = 0xFFFF_FFF0;
const SKIPPABLE: u32 = 0x184D_2A50;
/// The LZ4 match window: a block can refer back at most this far.
const WINDOW: usize = 64 * 1024;

fn u32_at(b: &[u8], at: usize) -> Result<u32, &'static str> {
    b.get(at..at + 4)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or("input ends inside a 32-bit field")
}

/// Decompresses the LZ4 frames in `input` into `out`, which must be exactly as long as the
/// decompressed data; the error says what is malformed.
pub fn decompress_frames(input: &[u8], out: &mut [u8]) -> Result<(), &'static str> {
    let mut at = 0usize;
    let mut written = 0usize;
    while at < input.len() {
        let magic = u32_at(input, at)?;
        if magic & SKIPPABLE_MASK == SKIPPABLE {
            let n = u32_at(input, at + 4)? as usize;
            at = at
                .checked_add(8 + n)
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
            if stored {
                let dst = out
                    .get_mut(written..written + len)
                    .ok_or("decompressed data longer than the chunk's uncompressed size")?;
                dst.copy_from_slice(block);
                written += len;
            } else {
                let (head, tail) = out.split_at_mut(written);
                // Output capped at the block maximum, so a corrupt block cannot write past it.
                let cap = tail.len().min(max_block);
                let n = if independent {
                    lz4_flex::block::decompress_into(block, &mut tail[..cap])
                } else {
                    let dict = &head[frame_start.max(written.saturating_sub(WINDOW))..];
                    lz4_flex::block::decompress_into_with_dict(block, &mut tail[..cap], dict)
                }
                .map_err(|_| "corrupt LZ4 block")?;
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
    if written != out.len() {
        return Err("decompressed data shorter than the chunk's uncompressed size");
    }
    Ok(())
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
        let mut out = [0u8; 184];
        decompress_frames(&PY_FRAME, &mut out).unwrap();
        let expected: Vec<u8> = b"abcabcabcabcabcabc"
            .repeat(8)
            .into_iter()
            .chain(0u8..40)
            .collect();
        assert_eq!(out.as_slice(), expected.as_slice());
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
        let mut out = [0u8; 11];
        decompress_frames(&input, &mut out).unwrap();
        assert_eq!(&out, b"hello world");
        let mut short = [0u8; 10];
        assert!(decompress_frames(&input, &mut short).is_err());
        let mut long = [0u8; 12];
        assert!(decompress_frames(&input, &mut long).is_err());
        for n in 0..input.len() {
            let mut out = [0u8; 11];
            assert!(
                decompress_frames(&input[..n], &mut out).is_err(),
                "prefix {n} accepted"
            );
        }
    }
}
