//! Image encodings turned into 8-bit grey frames: `mono8`/`8UC1` borrowed as they are,
//! `mono16`/`16UC1` scaled to 8 bit, PNG/JPEG (`sensor_msgs/msg/CompressedImage`) decoded;
//! for cameras also 10- and 12-bit grey in 16-bit words scaled by their depth and the luma of
//! packed YUV 4:2:2 ([`grey16_to_8`], [`luma_of_yuv422`]).
//!
//! # The 16-bit rule
//! A 16-bit pixel `v` becomes `v >> s`, where `s` is the smallest shift that makes the largest
//! value seen so far in the capture (this frame included) fit in 8 bits:
//! `s = max(0, bit_length(running maximum) - 8)`. The shift is per capture and causal: it never
//! decreases, changes at most eight times over a capture (each time the running maximum needs
//! one more bit), and a frame is scaled with what was known once it was read. A 12-bit sensor
//! stored in 16 bit (values up to 4095) is shifted by 4 and a 10-bit one by 2, not by the 8 of
//! "take the high byte", which would make a faint beacon 64 counts over the background vanish
//! (it keeps 4 and 16 levels of contrast). No pixel saturates, the scale is linear (so
//! background estimation and thresholds see proportional intensities), and a capture whose
//! pixels never exceed 255 is passed through unchanged.

use std::io::Cursor;

use image::{ColorType, ImageDecoder, ImageFormat, ImageReader, Limits};

use crate::limits::{check_size, MAX_PIXELS};

/// A raw (uncompressed) pixel encoding this reader converts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RawEncoding {
    /// One byte a pixel (`mono8`, `8UC1`).
    Mono8,
    /// Two bytes a pixel (`mono16`, `16UC1`), in this byte order.
    Mono16 { big_endian: bool },
}

impl RawEncoding {
    /// The encoding named by an Image message, or `None` for one not supported.
    pub(crate) fn from_name(name: &[u8], is_bigendian: u8) -> Option<RawEncoding> {
        match name {
            b"mono8" | b"8UC1" => Some(RawEncoding::Mono8),
            b"mono16" | b"16UC1" => Some(RawEncoding::Mono16 {
                big_endian: is_bigendian != 0,
            }),
            _ => None,
        }
    }

    /// Bytes a pixel.
    pub(crate) fn bytes_per_pixel(self) -> u32 {
        match self {
            RawEncoding::Mono8 => 1,
            RawEncoding::Mono16 { .. } => 2,
        }
    }
}

/// A compressed format this reader decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum CompressedFormat {
    Png,
    Jpeg,
}

impl CompressedFormat {
    /// From a CompressedImage `format`: `png`, `jpeg`/`jpg`, or image_transport's
    /// `mono8; jpeg compressed mono8` style; `None` for anything else (`compressedDepth`
    /// included, which prefixes the PNG with a header of its own).
    pub(crate) fn from_format(format: &[u8]) -> Option<CompressedFormat> {
        let f = String::from_utf8_lossy(format).to_ascii_lowercase();
        if f.contains("compresseddepth") {
            return None;
        }
        let last = f
            .split([';', ' '])
            .filter(|w| !w.is_empty())
            .collect::<Vec<_>>();
        if last.contains(&"png") {
            Some(CompressedFormat::Png)
        } else if last.contains(&"jpeg") || last.contains(&"jpg") {
            Some(CompressedFormat::Jpeg)
        } else {
            None
        }
    }

    fn image_format(self) -> ImageFormat {
        match self {
            CompressedFormat::Png => ImageFormat::Png,
            CompressedFormat::Jpeg => ImageFormat::Jpeg,
        }
    }
}

/// The running state of the 16-bit rule (module documentation) for one pass over a capture.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Mono16Scale {
    shift: u32,
}

impl Mono16Scale {
    /// The current shift: 16-bit values are divided by `2^shift`.
    ///
    /// ```
    /// use beacon_capture::Mono16Scale;
    /// let mut s = Mono16Scale::default();
    /// let mut out = Vec::new();
    /// // Two 12-bit pixels (little endian): 200 and 4095.
    /// let px = [200u16, 4095].map(u16::to_le_bytes).concat();
    /// s.convert(&px, 2, 1, 4, false, &mut out);
    /// assert_eq!((s.shift(), &out[..2]), (4, &[12u8, 255][..]));
    /// ```
    pub fn shift(&self) -> u32 {
        self.shift
    }

    /// Converts `height` rows of `width` 16-bit pixels, `step` bytes apart, into `out` (packed,
    /// `width * height` bytes at its front; `out` only grows), updating the shift first when
    /// this frame needs a larger one. The caller has checked that `data` holds the rows.
    pub fn convert(
        &mut self,
        data: &[u8],
        width: u32,
        height: u32,
        step: u32,
        big_endian: bool,
        out: &mut Vec<u8>,
    ) {
        let (w, h, step) = (width as usize, height as usize, step as usize);
        if out.len() < w * h {
            out.resize(w * h, 0);
        }
        // One pass at the current shift that also finds the frame's bits; a second only in the
        // (at most eight) frames that raise the shift.
        let bits = self.pass(data, w, h, step, big_endian, out);
        let need = (16 - bits.leading_zeros()).saturating_sub(8);
        if need > self.shift {
            self.shift = need;
            self.pass(data, w, h, step, big_endian, out);
        }
    }

    /// Converts at the current shift; returns the OR of all pixel values (same bit length as
    /// their maximum).
    fn pass(
        &self,
        data: &[u8],
        w: usize,
        h: usize,
        step: usize,
        big_endian: bool,
        out: &mut [u8],
    ) -> u16 {
        let shift = self.shift;
        let mut bits = 0u16;
        let rows = two_byte_rows(data, w, h, step);
        for (dst, src) in out[..w * h].chunks_exact_mut(w).zip(rows) {
            if big_endian {
                for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
                    let v = u16::from_be_bytes([s[0], s[1]]);
                    bits |= v;
                    *d = (v >> shift) as u8;
                }
            } else {
                for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
                    let v = u16::from_le_bytes([s[0], s[1]]);
                    bits |= v;
                    *d = (v >> shift) as u8;
                }
            }
        }
        bits
    }
}

/// The first `2 * w` bytes of each of `h` rows `step` bytes apart: the two-byte pixels of a
/// frame without its row padding.
fn two_byte_rows(data: &[u8], w: usize, h: usize, step: usize) -> impl Iterator<Item = &[u8]> {
    (0..h).map(move |y| &data[y * step..y * step + 2 * w])
}

/// Copies the luma of packed YUV 4:2:2 rows (`YUYV`: `luma` = 0, `UYVY`: 1) of a `width` x
/// `height` frame whose rows are `step` bytes apart into `out` (packed, `width * height`
/// bytes; `out` is cleared first). The caller has checked that `data` holds the rows.
///
/// ```text
/// YUYV  Y0 U Y1 V | Y2 U Y3 V   ->  Y0 Y1 Y2 Y3
/// UYVY  U Y0 V Y1 | U Y2 V Y3   ->  Y0 Y1 Y2 Y3
/// ```
// Only camera sources read these formats.
#[cfg_attr(not(all(feature = "v4l2", target_os = "linux")), allow(dead_code))]
pub(crate) fn luma_of_yuv422(
    data: &[u8],
    width: u32,
    height: u32,
    step: u32,
    luma: usize,
    out: &mut Vec<u8>,
) {
    out.clear();
    for row in two_byte_rows(data, width as usize, height as usize, step as usize) {
        out.extend(row.iter().skip(luma).step_by(2));
    }
}

/// Converts rows of `bits`-bit grey stored in 16-bit little-endian words (V4L2 `Y10 `,
/// `Y12 `; 16 for full-range words) to 8 bit by the stated depth: `v >> (bits - 8)`, values
/// above the depth (a driver that breaks its format) clipped to 255. Unlike [`Mono16Scale`]
/// the shift is fixed: the format states the depth. Rows are `step` bytes apart; `out` is
/// cleared and gets `width * height` packed bytes. The caller has checked that `data` holds
/// the rows.
// Only camera sources read these formats.
#[cfg_attr(not(all(feature = "v4l2", target_os = "linux")), allow(dead_code))]
pub(crate) fn grey16_to_8(
    data: &[u8],
    width: u32,
    height: u32,
    step: u32,
    bits: u32,
    out: &mut Vec<u8>,
) {
    let shift = bits.clamp(8, 16) - 8;
    out.clear();
    for row in two_byte_rows(data, width as usize, height as usize, step as usize) {
        out.extend(
            row.chunks_exact(2)
                .map(|p| (u16::from_le_bytes([p[0], p[1]]) >> shift).min(255) as u8),
        );
    }
}

/// Decodes a PNG/JPEG image into `out` (8-bit grey, packed, at its front) and returns its
/// width and height; 16-bit grey goes through `scale` (`raw` holds the 16-bit pixels). Sizes
/// are checked against [`crate::limits`] from the image header before the pixels are
/// decoded. The decoder itself allocates its working state per image. The error says why the
/// image gave no frame.
pub(crate) fn decode_compressed(
    format: CompressedFormat,
    data: &[u8],
    scale: &mut Mono16Scale,
    raw: &mut Vec<u8>,
    out: &mut Vec<u8>,
) -> Result<(u32, u32), String> {
    let bad = |e: image::ImageError| format!("cannot decode {format:?}: {e}");
    let mut reader = ImageReader::with_format(Cursor::new(data), format.image_format());
    reader.limits(decode_limits());
    let dec = reader.into_decoder().map_err(bad)?;
    let (width, height) = dec.dimensions();
    check_size(width, height).map_err(|d| format!("{format:?} image {d}"))?;
    check_claim(format, width, height, dec.color_type(), data.len())?;
    let px = width as usize * height as usize;
    match dec.color_type() {
        ColorType::L8 => {
            if out.len() < px {
                out.resize(px, 0);
            }
            dec.read_image(&mut out[..px]).map_err(bad)?;
        }
        ColorType::L16 => {
            if raw.len() < 2 * px {
                raw.resize(2 * px, 0);
            }
            dec.read_image(&mut raw[..2 * px]).map_err(bad)?;
            // The decoder writes 16-bit samples in native byte order.
            let big = cfg!(target_endian = "big");
            scale.convert(&raw[..2 * px], width, height, 2 * width, big, out);
        }
        other => {
            return Err(format!(
                "{format:?} image is {other:?} ({width}x{height}), not 8- or 16-bit grey"
            ))
        }
    }
    Ok((width, height))
}

/// Deflate cannot compress better than about 1032:1, so a PNG of `len` bytes holds at most
/// about `len * MAX_PNG_EXPANSION` bytes of pixels (plus a little for tiny images): a header
/// that claims more is refused before any pixel buffer is sized. (PNM stores every pixel; JPEG
/// has no such bound and is limited by [`MAX_PIXELS`] alone.)
pub(crate) const MAX_PNG_EXPANSION: u64 = 1100;

/// The most pixel bytes a PNG (or PNM) file of `len` bytes can hold.
pub(crate) fn max_png_pixel_bytes(len: u64) -> u64 {
    len.saturating_mul(MAX_PNG_EXPANSION)
        .saturating_add(1 << 20)
}

/// Refuses a PNG header that claims more pixels than `len` bytes of PNG can hold.
pub(crate) fn check_claim(
    format: CompressedFormat,
    width: u32,
    height: u32,
    color: ColorType,
    len: usize,
) -> Result<(), String> {
    let bytes = u64::from(width) * u64::from(height) * u64::from(color.bytes_per_pixel());
    if format == CompressedFormat::Png && bytes > max_png_pixel_bytes(len as u64) {
        return Err(format!(
            "the Png header claims {width}x{height} ({bytes} bytes of pixels) but the image \
             has only {len} bytes"
        ));
    }
    Ok(())
}

/// What the image crate may allocate for one frame: the largest frame at 16 bits.
pub(crate) fn decode_limits() -> Limits {
    let mut l = Limits::default();
    l.max_image_width = Some(crate::limits::MAX_SIDE);
    l.max_image_height = Some(crate::limits::MAX_SIDE);
    l.max_alloc = Some(2 * MAX_PIXELS + (64 << 20));
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    fn le(v: &[u16]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn the_shift_follows_the_running_maximum_and_never_falls() {
        let mut s = Mono16Scale::default();
        let mut out = Vec::new();
        // 8-bit content in 16 bit passes unchanged.
        s.convert(&le(&[0, 17, 255, 3]), 2, 2, 4, false, &mut out);
        assert_eq!((s.shift(), &out[..4]), (0, &[0u8, 17, 255, 3][..]));
        // A 10-bit frame: shift 2.
        s.convert(&le(&[1000, 4, 100, 1023]), 2, 2, 4, false, &mut out);
        assert_eq!((s.shift(), &out[..4]), (2, &[250u8, 1, 25, 255][..]));
        // 12 bit: shift 4.
        s.convert(&le(&[4095, 64]), 2, 1, 4, false, &mut out);
        assert_eq!((s.shift(), &out[..2]), (4, &[255u8, 4][..]));
        // A dark frame afterwards keeps the shift (stable scale over the capture).
        s.convert(&le(&[500, 16]), 2, 1, 4, false, &mut out);
        assert_eq!((s.shift(), &out[..2]), (4, &[31u8, 1][..]));
    }

    #[test]
    fn a_faint_beacon_in_a_12_bit_frame_stays_visible() {
        // Background 100, a beacon 64 counts brighter, a bright spot at the 12-bit top.
        let mut s = Mono16Scale::default();
        let mut out = Vec::new();
        s.convert(&le(&[100, 164, 4095]), 3, 1, 6, false, &mut out);
        let (bg, beacon) = (out[0], out[1]);
        assert!(beacon >= bg + 4, "background {bg}, beacon {beacon}");
        // Taking the high byte would lose it: both become 0.
        assert_eq!((100u16 >> 8, 164u16 >> 8), (0, 0));
    }

    #[test]
    fn byte_orders_and_row_padding() {
        let mut s = Mono16Scale::default();
        let mut out = Vec::new();
        // 2x2, step 6 (2 bytes of padding a row, 0xEE), big endian, values < 256.
        let data = [0, 1, 0, 2, 0xEE, 0xEE, 0, 3, 0, 4, 0xEE, 0xEE];
        s.convert(&data, 2, 2, 6, true, &mut out);
        assert_eq!(&out[..4], &[1, 2, 3, 4]);
    }

    #[test]
    fn yuyv_and_uyvy_give_their_luma_skipping_row_padding() {
        // 2x2 pixels, rows of 4 bytes padded to 6.
        let yuyv = [1, 0x80, 2, 0x81, 0xee, 0xee, 3, 0x82, 4, 0x83, 0xee, 0xee];
        let mut out = Vec::new();
        luma_of_yuv422(&yuyv, 2, 2, 6, 0, &mut out);
        assert_eq!(out, [1, 2, 3, 4]);
        let uyvy = [0x80, 5, 0x81, 6, 0xee, 0xee, 0x82, 7, 0x83, 8, 0xee, 0xee];
        luma_of_yuv422(&uyvy, 2, 2, 6, 1, &mut out);
        assert_eq!(out, [5, 6, 7, 8]);
        // Unpadded, 4 pixels a row; `out` is reused (cleared, not appended to).
        let row = [9, 0, 10, 0, 11, 0, 12, 0];
        luma_of_yuv422(&row, 4, 1, 8, 0, &mut out);
        assert_eq!(out, [9, 10, 11, 12]);
    }

    fn le_padded(v: &[u16], pad: usize) -> Vec<u8> {
        let mut b = le(v);
        b.extend(std::iter::repeat_n(0xff, pad));
        b
    }

    #[test]
    fn ten_and_twelve_bit_grey_scale_by_their_depth() {
        let mut out = Vec::new();
        // Y10: 0, 4, 1023 (full scale), a stray 1024 clipped; rows of two pixels padded.
        let mut y10 = le_padded(&[0, 4], 2);
        y10.extend(le_padded(&[1023, 1024], 2));
        grey16_to_8(&y10, 2, 2, 6, 10, &mut out);
        assert_eq!(out, [0, 1, 255, 255]);
        // Y12: 16 -> 1, 4095 -> 255, 2048 -> 128.
        grey16_to_8(&le(&[16, 4095, 2048]), 3, 1, 6, 12, &mut out);
        assert_eq!(out, [1, 255, 128]);
        // Full 16-bit words: the high byte.
        grey16_to_8(&le(&[0x1234, 0xff00]), 2, 1, 4, 16, &mut out);
        assert_eq!(out, [0x12, 0xff]);
    }

    #[test]
    fn y16_holding_10_12_or_16_bit_data_is_scaled_by_the_running_rule() {
        // A Y16 camera filling 10, 12 or all 16 bits: the running-maximum shift is 2, 4 or 8,
        // so full scale is 255 in each case (a fixed 8-bit shift would leave a 10-bit camera
        // 4 levels); rows padded by 2 bytes.
        for (bits, shift) in [(10u32, 2u32), (12, 4), (16, 8)] {
            let full = ((1u32 << bits) - 1) as u16;
            let mut px = le_padded(&[full, 64 << (bits - 8)], 2);
            px.extend(le_padded(&[0, 1 << (bits - 8)], 2));
            let mut s = Mono16Scale::default();
            let mut out = Vec::new();
            s.convert(&px, 2, 2, 6, false, &mut out);
            assert_eq!(s.shift(), shift, "{bits} bits");
            assert_eq!(&out[..4], &[255, 64, 0, 1], "{bits} bits");
        }
    }

    #[test]
    fn formats() {
        use CompressedFormat::*;
        for (f, want) in [
            (&b"png"[..], Some(Png)),
            (b"jpeg", Some(Jpeg)),
            (b"JPG", Some(Jpeg)),
            (b"mono8; jpeg compressed mono8", Some(Jpeg)),
            (b"mono16; png compressed", Some(Png)),
            (b"16UC1; compressedDepth png", None),
            (b"webp", None),
            (b"", None),
        ] {
            assert_eq!(CompressedFormat::from_format(f), want, "{f:?}");
        }
    }

    #[test]
    fn png_grey_8_and_16_bit_and_rgb_rejected() {
        let mut png = Vec::new();
        let img = image::GrayImage::from_raw(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        img.write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        let (mut s, mut raw, mut out) = (Mono16Scale::default(), Vec::new(), Vec::new());
        let wh = decode_compressed(CompressedFormat::Png, &png, &mut s, &mut raw, &mut out);
        assert_eq!(wh.unwrap(), (3, 2));
        assert_eq!(&out[..6], &[1, 2, 3, 4, 5, 6]);

        let img16: image::ImageBuffer<image::Luma<u16>, Vec<u16>> =
            image::ImageBuffer::from_raw(2, 1, vec![4000, 160]).unwrap();
        let mut png16 = Vec::new();
        img16
            .write_to(&mut Cursor::new(&mut png16), ImageFormat::Png)
            .unwrap();
        let wh = decode_compressed(CompressedFormat::Png, &png16, &mut s, &mut raw, &mut out);
        assert_eq!(wh.unwrap(), (2, 1));
        assert_eq!((s.shift(), &out[..2]), (4, &[250u8, 10][..]));

        let mut rgb = Vec::new();
        image::RgbImage::new(2, 2)
            .write_to(&mut Cursor::new(&mut rgb), ImageFormat::Png)
            .unwrap();
        match decode_compressed(CompressedFormat::Png, &rgb, &mut s, &mut raw, &mut out) {
            Err(d) => assert!(d.contains("Rgb8"), "{d}"),
            other => panic!("{other:?}"),
        }
        assert!(
            decode_compressed(CompressedFormat::Jpeg, &png, &mut s, &mut raw, &mut out).is_err()
        );
    }
}
