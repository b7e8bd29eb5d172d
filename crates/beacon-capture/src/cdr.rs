//! ROS 2 CDR (XCDR1) encoding and decoding of `sensor_msgs/msg/Image`, borrowing the pixel data.
//!
//! Layout after the 4-byte encapsulation header (`00 01 00 00` little endian, `00 00 00 00` big
//! endian): `header.stamp.sec: i32`, `header.stamp.nanosec: u32`, `header.frame_id: string`,
//! `height: u32`, `width: u32`, `encoding: string`, `is_bigendian: u8`, `step: u32`,
//! `data: sequence<u8>`. Primitives are aligned to their size relative to the first byte after
//! the encapsulation header; a string is a `u32` length that counts its terminating NUL, then the
//! bytes and the NUL; a sequence is a `u32` element count, then the elements.

/// A parsed `sensor_msgs/msg/Image` whose strings and pixel data borrow the message bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageMsg<'a> {
    /// `header.stamp` in nanoseconds (seconds may be negative in ROS; such stamps saturate at 0).
    pub stamp_ns: u64,
    /// `header.frame_id`.
    pub frame_id: &'a [u8],
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// The pixel encoding (`mono8`, `rgb8`, ...), without its NUL.
    pub encoding: &'a [u8],
    /// `is_bigendian` (irrelevant for 8-bit data).
    pub is_bigendian: u8,
    /// Row stride in bytes.
    pub step: u32,
    /// All bytes of the `data` sequence (may be shorter than `step * height` in bad files).
    pub data: &'a [u8],
}

/// Reads CDR primitives with alignment relative to the body start.
struct Reader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Reader<'a> {
    fn align(&mut self, n: usize) -> Result<(), &'static str> {
        let pad = (n - self.pos % n) % n;
        if self.pos + pad > self.body.len() {
            return Err("message ends inside alignment padding");
        }
        self.pos += pad;
        Ok(())
    }

    fn u32(&mut self) -> Result<u32, &'static str> {
        self.align(4)?;
        let bytes: [u8; 4] = self
            .body
            .get(self.pos..self.pos + 4)
            .and_then(|b| b.try_into().ok())
            .ok_or("message ends inside a 32-bit field")?;
        self.pos += 4;
        Ok(if self.little {
            u32::from_le_bytes(bytes)
        } else {
            u32::from_be_bytes(bytes)
        })
    }

    fn u8(&mut self) -> Result<u8, &'static str> {
        let b = *self
            .body
            .get(self.pos)
            .ok_or("message ends inside an 8-bit field")?;
        self.pos += 1;
        Ok(b)
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], &'static str> {
        let end = self.pos.checked_add(n).ok_or("length overflows")?;
        let b = self
            .body
            .get(self.pos..end)
            .ok_or("message ends inside a string")?;
        self.pos = end;
        Ok(b)
    }

    fn string(&mut self) -> Result<&'a [u8], &'static str> {
        let n = self.u32()? as usize;
        if n == 0 {
            return Err("string of length 0 (a CDR string counts its NUL)");
        }
        let b = self.bytes(n)?;
        match b.split_last() {
            Some((0, s)) => Ok(s),
            _ => Err("string not terminated by NUL"),
        }
    }
}

/// Parses a CDR `sensor_msgs/msg/Image`; the error says what is malformed.
///
/// `data` is the `data` sequence as far as the message holds it: a count larger than the bytes
/// present is an error here, and `data.len() < step * height` is left to the caller to report.
pub fn parse_image(msg: &[u8]) -> Result<ImageMsg<'_>, &'static str> {
    let (header, body) = msg
        .split_first_chunk::<4>()
        .ok_or("message shorter than the 4-byte encapsulation header")?;
    let little = match header[..2] {
        [0, 0] => false,
        [0, 1] => true,
        [0, 2] | [0, 3] => return Err("parameter-list CDR encapsulation is not supported"),
        _ => return Err("unknown CDR encapsulation (expected 00 01 or 00 00)"),
    };
    let mut r = Reader {
        body,
        pos: 0,
        little,
    };
    let sec = r.u32()? as i32;
    let nanosec = r.u32()?;
    let frame_id = r.string()?;
    let height = r.u32()?;
    let width = r.u32()?;
    let encoding = r.string()?;
    let is_bigendian = r.u8()?;
    let step = r.u32()?;
    let count = r.u32()? as usize;
    let available = r.body.len() - r.pos;
    if count > available {
        return Err("data sequence count exceeds the message length");
    }
    let data = r.bytes(count)?;
    let stamp_ns = if sec < 0 {
        0
    } else {
        (sec as u64) * 1_000_000_000 + u64::from(nanosec)
    };
    Ok(ImageMsg {
        stamp_ns,
        frame_id,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data,
    })
}

/// Appends `v` to `out` after padding to `align` relative to byte 4 (the body start).
fn put_aligned(out: &mut Vec<u8>, bytes: &[u8]) {
    let align = bytes.len();
    while !(out.len() - 4).is_multiple_of(align) {
        out.push(0);
    }
    out.extend_from_slice(bytes);
}

fn put_string(out: &mut Vec<u8>, s: &str) {
    put_aligned(out, &(s.len() as u32 + 1).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
    out.push(0);
}

/// Serialises a little-endian CDR `sensor_msgs/msg/Image` into `out` (cleared first).
///
/// `pixels` must be `step * height` bytes; the caller checks that.
#[allow(clippy::too_many_arguments)]
pub fn encode_image(
    out: &mut Vec<u8>,
    stamp_ns: u64,
    frame_id: &str,
    height: u32,
    width: u32,
    encoding: &str,
    step: u32,
    pixels: &[u8],
) {
    out.clear();
    out.extend_from_slice(&[0, 1, 0, 0]);
    let sec = (stamp_ns / 1_000_000_000) as i32;
    let nanosec = (stamp_ns % 1_000_000_000) as u32;
    put_aligned(out, &sec.to_le_bytes());
    put_aligned(out, &nanosec.to_le_bytes());
    put_string(out, frame_id);
    put_aligned(out, &height.to_le_bytes());
    put_aligned(out, &width.to_le_bytes());
    put_string(out, encoding);
    out.push(0);
    put_aligned(out, &step.to_le_bytes());
    put_aligned(out, &(pixels.len() as u32).to_le_bytes());
    out.extend_from_slice(pixels);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3x2 mono8 image, step 4, stamp 1.5 s, frame_id "cam", little endian, written out by
    /// hand from the CDR rules (the padding byte after `is_bigendian` included).
    static LE_IMAGE: [u8; 56] = [
        0x00, 0x01, 0x00, 0x00, // encapsulation: CDR little endian
        0x01, 0x00, 0x00, 0x00, // sec = 1
        0x00, 0x65, 0xcd, 0x1d, // nanosec = 500_000_000
        0x04, 0x00, 0x00, 0x00, b'c', b'a', b'm', 0x00, // frame_id "cam"
        0x02, 0x00, 0x00, 0x00, // height 2
        0x03, 0x00, 0x00, 0x00, // width 3
        0x06, 0x00, 0x00, 0x00, b'm', b'o', b'n', b'o', b'8', 0x00, // encoding
        0x00, // is_bigendian
        0x00, // pad to 4 (body offset 35 -> 36)
        0x04, 0x00, 0x00, 0x00, // step 4
        0x08, 0x00, 0x00, 0x00, // data count 8
        1, 2, 3, 0, 4, 5, 6, 0,
    ];

    /// The same image, big-endian encapsulation.
    static BE_IMAGE: [u8; 56] = [
        0x00, 0x00, 0x00, 0x00, //
        0x00, 0x00, 0x00, 0x01, //
        0x1d, 0xcd, 0x65, 0x00, //
        0x00, 0x00, 0x00, 0x04, b'c', b'a', b'm', 0x00, //
        0x00, 0x00, 0x00, 0x02, //
        0x00, 0x00, 0x00, 0x03, //
        0x00, 0x00, 0x00, 0x06, b'm', b'o', b'n', b'o', b'8', 0x00, //
        0x00, 0x00, //
        0x00, 0x00, 0x00, 0x04, //
        0x00, 0x00, 0x00, 0x08, //
        1, 2, 3, 0, 4, 5, 6, 0,
    ];

    #[test]
    fn parses_both_endiannesses() {
        for bytes in [&LE_IMAGE, &BE_IMAGE] {
            let m = parse_image(bytes).unwrap();
            assert_eq!(m.stamp_ns, 1_500_000_000);
            assert_eq!(m.frame_id, b"cam");
            assert_eq!((m.width, m.height, m.step), (3, 2, 4));
            assert_eq!(m.encoding, b"mono8");
            assert_eq!(m.data, &[1, 2, 3, 0, 4, 5, 6, 0]);
        }
    }

    #[test]
    fn encoder_matches_the_hand_written_vector() {
        let mut out = Vec::new();
        encode_image(
            &mut out,
            1_500_000_000,
            "cam",
            2,
            3,
            "mono8",
            4,
            &[1, 2, 3, 0, 4, 5, 6, 0],
        );
        assert_eq!(out, LE_IMAGE);
    }

    #[test]
    fn every_truncation_is_an_error() {
        for n in 0..LE_IMAGE.len() {
            assert!(
                parse_image(&LE_IMAGE[..n]).is_err(),
                "prefix of {n} bytes parsed"
            );
        }
    }

    #[test]
    fn rejects_bad_encapsulation_and_strings() {
        let mut b = LE_IMAGE;
        b[1] = 7;
        assert!(parse_image(&b).unwrap_err().contains("encapsulation"));
        let mut b = LE_IMAGE;
        b[19] = b'x'; // frame_id loses its NUL
        assert!(parse_image(&b).unwrap_err().contains("NUL"));
        let mut b = LE_IMAGE;
        b[44] = 9; // data count 9 > 8 bytes present
        assert!(parse_image(&b).unwrap_err().contains("count"));
    }
}
