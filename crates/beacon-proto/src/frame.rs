//! Frames: the checked view over one decoded frame, the encoder, and the stream deframer.

use crate::{cobs, Error, HID_REPORT, MAX_FRAME, MAX_PAYLOAD, MAX_WIRE, VERSION};

const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/IBM-3740 (CCITT-FALSE: poly 0x1021, init 0xFFFF) of `data`.
pub fn crc16(data: &[u8]) -> u16 {
    CRC.checksum(data)
}

/// A checked view of one decoded frame (after COBS, with the CRC verified).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    kind: u8,
    seq: u8,
    payload: &'a [u8],
}

impl<'a> Frame<'a> {
    /// Checks length, CRC and version of a decoded frame, in that order.
    pub fn new_checked(raw: &'a [u8]) -> Result<Frame<'a>, Error> {
        if raw.len() < 5 {
            return Err(Error::TooShort { len: raw.len() });
        }
        if raw.len() > MAX_FRAME {
            return Err(Error::Oversized {
                len: raw.len(),
                max: MAX_FRAME,
            });
        }
        let (body, tail) = raw.split_at(raw.len() - 2);
        let found = u16::from_le_bytes([tail[0], tail[1]]);
        let computed = crc16(body);
        if found != computed {
            return Err(Error::BadCrc { found, computed });
        }
        if body[0] != VERSION {
            return Err(Error::BadVersion { found: body[0] });
        }
        Ok(Frame {
            kind: body[1],
            seq: body[2],
            payload: &body[3..],
        })
    }

    /// Message kind.
    pub fn kind(&self) -> u8 {
        self.kind
    }

    /// Sequence number (echoed by responses; 0 for errors about unreadable frames).
    pub fn seq(&self) -> u8 {
        self.seq
    }

    /// Payload bytes.
    pub fn payload(&self) -> &'a [u8] {
        self.payload
    }
}

/// Encodes one frame, COBS and delimiter included, into `out`; returns the bytes written.
pub fn encode_frame(kind: u8, seq: u8, payload: &[u8], out: &mut [u8]) -> Result<usize, Error> {
    if payload.len() > MAX_PAYLOAD {
        return Err(Error::Oversized {
            len: payload.len() + 5,
            max: MAX_FRAME,
        });
    }
    let mut raw = [0u8; MAX_FRAME];
    raw[0] = VERSION;
    raw[1] = kind;
    raw[2] = seq;
    raw[3..3 + payload.len()].copy_from_slice(payload);
    let n = 3 + payload.len();
    let crc = crc16(&raw[..n]);
    raw[n..n + 2].copy_from_slice(&crc.to_le_bytes());
    let enc = cobs::encode(&raw[..n + 2], out)?;
    match out.get_mut(enc) {
        Some(b) => *b = 0,
        None => {
            return Err(Error::BufferTooSmall {
                needed: enc + 1,
                capacity: out.len(),
            })
        }
    }
    Ok(enc + 1)
}

/// One HID report carrying `chunk` of the byte stream, zero padded to [`HID_REPORT`] bytes.
/// The padding reads as empty frames, which [`Deframer`] skips, so reports can be
/// concatenated back into the stream as they are.
pub fn hid_report(chunk: &[u8]) -> Result<[u8; HID_REPORT], Error> {
    let mut report = [0u8; HID_REPORT];
    report
        .get_mut(..chunk.len())
        .ok_or(Error::BufferTooSmall {
            needed: chunk.len(),
            capacity: HID_REPORT,
        })?
        .copy_from_slice(chunk);
    Ok(report)
}

/// Cuts a byte stream into frames at `0x00` delimiters, with fixed buffers.
///
/// Oversized input is dropped up to the next delimiter and reported once as
/// [`Error::Oversized`]; the stream resynchronises on the next delimiter.
#[derive(Debug, Clone)]
pub struct Deframer {
    wire: [u8; MAX_WIRE],
    len: usize,
    overflow: usize,
    raw: [u8; MAX_FRAME],
}

impl Default for Deframer {
    fn default() -> Self {
        Deframer::new()
    }
}

impl Deframer {
    /// An empty deframer.
    pub const fn new() -> Self {
        Deframer {
            wire: [0; MAX_WIRE],
            len: 0,
            overflow: 0,
            raw: [0; MAX_FRAME],
        }
    }

    /// Discards any partial frame.
    pub fn clear(&mut self) {
        self.len = 0;
        self.overflow = 0;
    }

    /// Whether bytes of an unfinished frame are buffered.
    pub fn is_pending(&self) -> bool {
        self.len > 0 || self.overflow > 0
    }

    /// Feeds one byte; at a delimiter that ends a non-empty frame, returns the checked frame or
    /// why it is not one.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame<'_>, Error>> {
        if byte != 0 {
            if self.overflow > 0 || self.len == MAX_WIRE - 1 {
                self.overflow = self.overflow.max(self.len) + 1;
                self.len = 0;
            } else {
                self.wire[self.len] = byte;
                self.len += 1;
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.clear();
        if overflow > 0 {
            return Some(Err(Error::Oversized {
                len: overflow,
                max: MAX_WIRE - 1,
            }));
        }
        if len == 0 {
            return None;
        }
        Some(match cobs::decode(&self.wire[..len], &mut self.raw) {
            Ok(n) => Frame::new_checked(&self.raw[..n]),
            Err(Error::BufferTooSmall { .. }) => Err(Error::Oversized {
                len,
                max: MAX_WIRE - 1,
            }),
            Err(e) => Err(e),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec::Vec;

    // GetInfo (kind 0x01), seq 7: version 2, kind 1, seq 7, CRC-16/IBM-3740 of [02 01 07] LE.
    static GET_INFO_SEQ7: [u8; 7] = [0x06, 0x02, 0x01, 0x07, 0x2A, 0xE1, 0x00];
    // The same request as protocol version 1 sent it.
    static GET_INFO_SEQ7_V1: [u8; 7] = [0x06, 0x01, 0x01, 0x07, 0x7A, 0xB8, 0x00];

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn encodes_the_reference_frame() {
        assert_eq!(crc16(&[2, 1, 7]), 0xE12A);
        assert_eq!(crc16(&[1, 1, 7]), 0xB87A);
        let mut out = [0u8; MAX_WIRE];
        let n = encode_frame(0x01, 7, &[], &mut out).unwrap();
        assert_eq!(&out[..n], &GET_INFO_SEQ7);
    }

    type Parsed = Result<(u8, u8, Vec<u8>), Error>;

    fn frames(bytes: &[u8]) -> Vec<Parsed> {
        let mut d = Deframer::new();
        let mut v = Vec::new();
        for &b in bytes {
            if let Some(r) = d.push(b) {
                v.push(r.map(|f| (f.kind(), f.seq(), f.payload().to_vec())));
            }
        }
        v
    }

    #[test]
    fn deframer_finds_frames_and_skips_padding() {
        let mut s = Vec::from(&[0u8, 0, 0][..]);
        s.extend_from_slice(&GET_INFO_SEQ7);
        s.extend_from_slice(&[0, 0]);
        let mut out = [0u8; MAX_WIRE];
        let n = encode_frame(0x06, 9, &[0x00, 0xFF], &mut out).unwrap();
        s.extend_from_slice(&out[..n]);
        assert_eq!(
            frames(&s),
            [
                Ok((1, 7, Vec::new())),
                Ok((6, 9, Vec::from(&[0x00, 0xFF][..])))
            ]
        );
    }

    #[test]
    fn another_version_is_named_not_misread() {
        assert_eq!(
            frames(&GET_INFO_SEQ7_V1),
            [Err(Error::BadVersion { found: 1 })]
        );
    }

    #[test]
    fn deframer_reports_each_kind_of_damage() {
        // Flipped payload bit -> CRC error.
        let mut bad = GET_INFO_SEQ7;
        bad[3] ^= 0x10;
        assert!(matches!(frames(&bad)[..], [Err(Error::BadCrc { .. })]));
        // Truncated: two bytes of a frame then a delimiter.
        assert!(matches!(
            frames(&[0x06, 0x01, 0x00])[..],
            [Err(Error::Cobs { offset: 0 })]
        ));
        // Decodes, but too short for header + CRC.
        assert_eq!(
            frames(&[0x03, 0x01, 0x01, 0x00]),
            [Err(Error::TooShort { len: 2 })]
        );
        // Version 3 with a correct CRC.
        let body = [3u8, 1, 7];
        let c = crc16(&body).to_le_bytes();
        let mut enc = [0u8; 16];
        let n = cobs::encode(&[3, 1, 7, c[0], c[1]], &mut enc).unwrap();
        let mut s = Vec::from(&enc[..n]);
        s.push(0);
        assert_eq!(frames(&s), [Err(Error::BadVersion { found: 3 })]);
        // Too long, then a good frame: resynchronises.
        let mut s = Vec::from(&[0x55u8; 200][..]);
        s.push(0);
        s.extend_from_slice(&GET_INFO_SEQ7);
        let got = frames(&s);
        assert!(
            matches!(got[0], Err(Error::Oversized { len: 200, .. })),
            "{got:?}"
        );
        assert_eq!(got[1], Ok((1, 7, Vec::new())));
        assert_eq!(got.len(), 2);
    }

    proptest::proptest! {
        #[test]
        fn frames_survive_being_cut_into_padded_hid_reports(
            payloads in proptest::collection::vec(
                proptest::collection::vec(proptest::num::u8::ANY, 0..=MAX_PAYLOAD), 1..8),
        ) {
            let mut stream = Vec::new();
            for (i, p) in payloads.iter().enumerate() {
                let mut w = [0u8; MAX_WIRE];
                let n = encode_frame(0x81, i as u8, p, &mut w).unwrap();
                stream.extend_from_slice(&w[..n]);
            }
            let mut reports = Vec::new();
            for chunk in stream.chunks(HID_REPORT) {
                reports.extend_from_slice(&hid_report(chunk).unwrap());
            }
            let got = frames(&reports);
            proptest::prop_assert_eq!(got.len(), payloads.len());
            for (i, (g, p)) in got.iter().zip(&payloads).enumerate() {
                proptest::prop_assert_eq!(g, &Ok((0x81, i as u8, p.clone())));
            }
        }
    }

    #[test]
    fn hid_report_refuses_long_chunks() {
        assert_eq!(hid_report(&[7; 3]).unwrap()[..4], [7, 7, 7, 0]);
        assert!(matches!(
            hid_report(&[1; HID_REPORT + 1]),
            Err(Error::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn oversized_payload_is_refused() {
        let mut out = [0u8; 128];
        assert!(encode_frame(1, 1, &[1; MAX_PAYLOAD], &mut out).is_ok());
        assert!(matches!(
            encode_frame(1, 1, &[1; MAX_PAYLOAD + 1], &mut out),
            Err(Error::Oversized { .. })
        ));
        let mut small = [0u8; 4];
        assert!(matches!(
            encode_frame(1, 1, &[], &mut small),
            Err(Error::BufferTooSmall { .. })
        ));
    }
}
