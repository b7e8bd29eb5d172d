//! ROS 2 CDR (XCDR1) encoding and decoding of `sensor_msgs/msg/Image` and
//! `sensor_msgs/msg/CompressedImage`, borrowing the pixel data.
//!
//! Image layout after the 4-byte encapsulation header (`00 01 00 00` little endian,
//! `00 00 00 00` big endian): `header.stamp.sec: i32`, `header.stamp.nanosec: u32`,
//! `header.frame_id: string`, `height: u32`, `width: u32`, `encoding: string`,
//! `is_bigendian: u8`, `step: u32`, `data: sequence<u8>`. CompressedImage: the same header, then
//! `format: string`, `data: sequence<u8>`. Primitives are aligned to their size relative to the first byte after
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

/// The fields of an Image before its pixel data, from a message or a prefix of one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ImageHeader<'a> {
    pub stamp_ns: u64,
    pub frame_id: &'a [u8],
    pub height: u32,
    pub width: u32,
    pub encoding: &'a [u8],
    pub is_bigendian: u8,
    pub step: u32,
    /// Where the pixel data starts in the message.
    pub data_at: usize,
    /// The `data` sequence's element count as stated (not checked against the message).
    pub data_count: u32,
}

/// A reader positioned after the encapsulation header of `msg`.
fn body_reader(msg: &[u8]) -> Result<Reader<'_>, &'static str> {
    let (header, body) = msg
        .split_first_chunk::<4>()
        .ok_or("message shorter than the 4-byte encapsulation header")?;
    let little = match header[..2] {
        [0, 0] => false,
        [0, 1] => true,
        [0, 2] | [0, 3] => return Err("parameter-list CDR encapsulation is not supported"),
        _ => return Err("unknown CDR encapsulation (expected 00 01 or 00 00)"),
    };
    Ok(Reader {
        body,
        pos: 0,
        little,
    })
}

/// `std_msgs/msg/Header`: the stamp in ns (0 for negative seconds) and the frame id.
fn std_header<'a>(r: &mut Reader<'a>) -> Result<(u64, &'a [u8]), &'static str> {
    let sec = r.u32()? as i32;
    let nanosec = r.u32()?;
    let frame_id = r.string()?;
    let stamp_ns = if sec < 0 {
        0
    } else {
        (sec as u64) * 1_000_000_000 + u64::from(nanosec)
    };
    Ok((stamp_ns, frame_id))
}

/// Parses an Image's fields up to its pixel data, which need not be in `msg` (a prefix of
/// the message is enough).
pub(crate) fn parse_image_header(msg: &[u8]) -> Result<ImageHeader<'_>, &'static str> {
    let mut r = body_reader(msg)?;
    let (stamp_ns, frame_id) = std_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    let encoding = r.string()?;
    let is_bigendian = r.u8()?;
    let step = r.u32()?;
    let data_count = r.u32()?;
    Ok(ImageHeader {
        stamp_ns,
        frame_id,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data_at: 4 + r.pos,
        data_count,
    })
}

/// Parses a CDR `sensor_msgs/msg/Image`; the error says what is malformed.
///
/// `data` is the `data` sequence as far as the message holds it: a count larger than the bytes
/// present is an error here, and `data.len() < step * height` is left to the caller to report.
pub fn parse_image(msg: &[u8]) -> Result<ImageMsg<'_>, &'static str> {
    let h = parse_image_header(msg)?;
    let data = msg
        .get(h.data_at..)
        .and_then(|rest| rest.get(..h.data_count as usize))
        .ok_or("data sequence count exceeds the message length")?;
    Ok(ImageMsg {
        stamp_ns: h.stamp_ns,
        frame_id: h.frame_id,
        height: h.height,
        width: h.width,
        encoding: h.encoding,
        is_bigendian: h.is_bigendian,
        step: h.step,
        data,
    })
}

/// A parsed `sensor_msgs/msg/CompressedImage`, borrowing the message bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompressedImageMsg<'a> {
    /// `header.stamp` in nanoseconds (negative seconds saturate at 0).
    pub stamp_ns: u64,
    /// `header.frame_id`.
    pub frame_id: &'a [u8],
    /// The format (`png`, `jpeg`, or image_transport's `mono8; jpeg compressed mono8`).
    pub format: &'a [u8],
    /// The compressed image.
    pub data: &'a [u8],
}

/// Parses a CDR `sensor_msgs/msg/CompressedImage`; the error says what is malformed.
pub fn parse_compressed_image(msg: &[u8]) -> Result<CompressedImageMsg<'_>, &'static str> {
    let mut r = body_reader(msg)?;
    let (stamp_ns, frame_id) = std_header(&mut r)?;
    let format = r.string()?;
    let count = r.u32()? as usize;
    if count > r.body.len() - r.pos {
        return Err("data sequence count exceeds the message length");
    }
    let data = r.bytes(count)?;
    Ok(CompressedImageMsg {
        stamp_ns,
        frame_id,
        format,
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

    /// A CompressedImage, stamp 2 s + 7 ns, frame_id "ir", format "png", data [9, 8, 7],
    /// little endian, written out by hand.
    static LE_COMPRESSED: [u8; 31] = [
        0x00, 0x01, 0x00, 0x00, //
        0x02, 0x00, 0x00, 0x00, // sec 2
        0x07, 0x00, 0x00, 0x00, // nanosec 7
        0x03, 0x00, 0x00, 0x00, b'i', b'r', 0x00, // frame_id
        0x00, // pad to 4 (body offset 15 -> 16)
        0x04, 0x00, 0x00, 0x00, b'p', b'n', b'g', 0x00, // format
        0x03, 0x00, 0x00, // data count 3 (continues)
    ];

    #[test]
    fn compressed_image() {
        let mut bytes = LE_COMPRESSED.to_vec();
        bytes.extend_from_slice(&[0x00, 9, 8, 7]);
        let m = parse_compressed_image(&bytes).unwrap();
        assert_eq!(m.stamp_ns, 2_000_000_007);
        assert_eq!(
            (m.frame_id, m.format, m.data),
            (&b"ir"[..], &b"png"[..], &[9, 8, 7][..])
        );
        for n in 0..bytes.len() {
            assert!(parse_compressed_image(&bytes[..n]).is_err(), "prefix {n}");
        }
    }

    #[test]
    fn header_of_a_prefix() {
        let h = parse_image_header(&LE_IMAGE[..48]).unwrap();
        assert_eq!((h.width, h.height, h.step, h.data_count), (3, 2, 4, 8));
        assert_eq!(h.data_at, 48);
        assert_eq!(h.encoding, b"mono8");
        assert!(parse_image_header(&LE_IMAGE[..47]).is_err());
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
