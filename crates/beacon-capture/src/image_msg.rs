//! ROS 2 CDR (XCDR1) encoding and decoding of `sensor_msgs/msg/Image` and
//! `sensor_msgs/msg/CompressedImage`, borrowing the pixel data.
//!
//! Image layout after the 4-byte encapsulation header (`00 01 00 00` little endian,
//! `00 00 00 00` big endian): `header.stamp.sec: i32`, `header.stamp.nanosec: u32`,
//! `header.frame_id: string`, `height: u32`, `width: u32`, `encoding: string`,
//! `is_bigendian: u8`, `step: u32`, `data: sequence<u8>`. CompressedImage: the same header, then
//! `format: string`, `data: sequence<u8>`. Primitives are aligned to their size relative to the first byte after
//! the encapsulation header; a string is a `u32` length that counts its terminating NUL, then the
//! bytes and the NUL; a sequence is a `u32` element count, then the elements. The codec is
//! [`crate::cdr`]'s, which borrows strings and pixels here instead of copying them.

use crate::cdr::{cdr_err, CdrError, CdrReader, CdrWriter, ENCAPSULATION_LE};

/// A parsed `sensor_msgs/msg/Image` whose strings and pixel data borrow the message bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageMsg<'a> {
    /// `header.stamp` in nanoseconds (a negative stamp is an error: [`crate::ros::RosTime`]).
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

/// `std_msgs/msg/Header`: the stamp in ns and the frame id.
fn std_header<'a>(r: &mut CdrReader<'a>) -> Result<(u64, &'a [u8]), CdrError> {
    let stamp_ns = r.time_ns("header.stamp")?;
    let frame_id = r.string_bytes("header.frame_id")?;
    Ok((stamp_ns, frame_id))
}

/// Parses an Image's fields up to its pixel data, which need not be in `msg` (a prefix of
/// the message is enough).
pub(crate) fn parse_image_header(msg: &[u8]) -> Result<ImageHeader<'_>, CdrError> {
    let mut r = CdrReader::new(msg)?;
    let (stamp_ns, frame_id) = std_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string_bytes("encoding")?;
    let is_bigendian = r.u8("is_bigendian")?;
    let step = r.u32("step")?;
    let data_count = r.u32("data")?;
    Ok(ImageHeader {
        stamp_ns,
        frame_id,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data_at: ENCAPSULATION_LE.len() + r.position(),
        data_count,
    })
}

/// Parses a CDR `sensor_msgs/msg/Image`; the error says what is malformed.
///
/// `data` is the `data` sequence as far as the message holds it: a count larger than the bytes
/// present is an error here, and `data.len() < step * height` is left to the caller to report.
pub fn parse_image(msg: &[u8]) -> Result<ImageMsg<'_>, CdrError> {
    let h = parse_image_header(msg)?;
    let data = msg
        .get(h.data_at..)
        .and_then(|rest| rest.get(..h.data_count as usize))
        .ok_or_else(|| data_count_error(&h, msg.len()))?;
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
    /// `header.stamp` in nanoseconds (a negative stamp is an error: [`crate::ros::RosTime`]).
    pub stamp_ns: u64,
    /// `header.frame_id`.
    pub frame_id: &'a [u8],
    /// The format (`png`, `jpeg`, or image_transport's `mono8; jpeg compressed mono8`).
    pub format: &'a [u8],
    /// The compressed image.
    pub data: &'a [u8],
}

/// Parses a CDR `sensor_msgs/msg/CompressedImage`; the error says what is malformed.
pub fn parse_compressed_image(msg: &[u8]) -> Result<CompressedImageMsg<'_>, CdrError> {
    let mut r = CdrReader::new(msg)?;
    let (stamp_ns, frame_id) = std_header(&mut r)?;
    let format = r.string_bytes("format")?;
    let data = r.byte_seq("data")?;
    Ok(CompressedImageMsg {
        stamp_ns,
        frame_id,
        format,
        data,
    })
}

/// The error for an Image whose `data` count runs past the message (`len` bytes).
pub(crate) fn data_count_error(h: &ImageHeader<'_>, len: usize) -> CdrError {
    let at = h.data_at - ENCAPSULATION_LE.len() - 4;
    cdr_err(
        "data",
        at,
        format!(
            "data sequence count {} exceeds the {} bytes left in the message",
            h.data_count,
            len.saturating_sub(h.data_at)
        ),
    )
}

/// Serialises a little-endian CDR `sensor_msgs/msg/Image` into `out` (cleared first).
///
/// `pixels` should be `step * height` bytes (the caller checks that). A stamp past 2038, a
/// string with a NUL or a field longer than `u32` is an error, and `out` then holds no valid
/// message.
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
) -> Result<(), CdrError> {
    out.clear();
    let mut w = CdrWriter::new(out);
    w.time_ns("header.stamp", stamp_ns)?;
    w.string("header.frame_id", frame_id)?;
    w.u32(height);
    w.u32(width);
    w.string("encoding", encoding)?;
    w.u8(0);
    w.u32(step);
    w.byte_seq("data", pixels)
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
        )
        .unwrap();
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
        assert!(parse_image(&b)
            .unwrap_err()
            .to_string()
            .contains("encapsulation"));
        let mut b = LE_IMAGE;
        b[19] = b'x'; // frame_id loses its NUL
        assert!(parse_image(&b).unwrap_err().to_string().contains("NUL"));
        let mut b = LE_IMAGE;
        b[7] = 0x80; // sec negative: no time since the epoch, refused rather than clamped
        let e = parse_image(&b).unwrap_err();
        assert_eq!((e.field, e.offset), ("header.stamp", 0));
        assert!(e.problem.contains("negative"), "{e}");
        let mut out = Vec::new();
        let past_2038 = (i32::MAX as u64 + 1) * 1_000_000_000;
        let e = encode_image(&mut out, past_2038, "cam", 2, 3, "mono8", 4, &[0; 8]).unwrap_err();
        assert_eq!(e.field, "header.stamp");
        let mut b = LE_IMAGE;
        b[44] = 9; // data count 9 > 8 bytes present
        assert!(parse_image(&b).unwrap_err().to_string().contains("count"));
    }
}
