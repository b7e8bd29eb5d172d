//! Consistent Overhead Byte Stuffing: frames without zero bytes, so `0x00` can delimit them.
//!
//! Written here rather than taken from the `cobs` crate because its current release needs a
//! newer Rust than the workspace's `rust-version`, and the firmware wants an encoder and decoder
//! that report a short buffer as an error instead of panicking.

use crate::Error;

/// Largest encoded length of `n` input bytes (without the delimiter).
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// Encodes `src` into `dst` (no trailing delimiter) and returns the encoded length.
pub fn encode(src: &[u8], dst: &mut [u8]) -> Result<usize, Error> {
    let needed = max_encoded_len(src.len());
    if dst.len() < needed {
        return Err(Error::BufferTooSmall {
            needed,
            capacity: dst.len(),
        });
    }
    let mut code_at = 0;
    let mut out = 1;
    let mut code = 1u8;
    for &b in src {
        if b == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            dst[out] = b;
            out += 1;
            code += 1;
            if code == 0xFF {
                dst[code_at] = code;
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    Ok(out)
}

/// Decodes one COBS block (without its delimiter) from `src` into `dst`; returns the length.
///
/// A zero byte inside `src` or a code byte that points past its end is
/// [`Error::Cobs`] with the offset of the offending byte.
pub fn decode(src: &[u8], dst: &mut [u8]) -> Result<usize, Error> {
    let mut i = 0;
    let mut out = 0;
    while i < src.len() {
        let code = src[i];
        if code == 0 {
            return Err(Error::Cobs { offset: i });
        }
        let run = code as usize - 1;
        if i + 1 + run > src.len() {
            return Err(Error::Cobs { offset: i });
        }
        if out + run > dst.len() {
            return Err(Error::BufferTooSmall {
                needed: out + run,
                capacity: dst.len(),
            });
        }
        for (k, &b) in src[i + 1..i + 1 + run].iter().enumerate() {
            if b == 0 {
                return Err(Error::Cobs { offset: i + 1 + k });
            }
            dst[out] = b;
            out += 1;
        }
        i += 1 + run;
        // A full block (0xFF) carries no implied zero; the last block carries none either.
        if code != 0xFF && i < src.len() {
            if out >= dst.len() {
                return Err(Error::BufferTooSmall {
                    needed: out + 1,
                    capacity: dst.len(),
                });
            }
            dst[out] = 0;
            out += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Vectors from the COBS paper / common reference examples: (decoded, encoded).
    static VECTORS: &[(&[u8], &[u8])] = &[
        (&[], &[0x01]),
        (&[0x00], &[0x01, 0x01]),
        (&[0x00, 0x00], &[0x01, 0x01, 0x01]),
        (&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]),
        (&[0x11, 0x22, 0x33, 0x44], &[0x05, 0x11, 0x22, 0x33, 0x44]),
        (&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]),
    ];

    #[test]
    fn reference_vectors() {
        for (plain, enc) in VECTORS {
            let mut buf = [0u8; 16];
            let n = encode(plain, &mut buf).unwrap();
            assert_eq!(&buf[..n], *enc, "encode {plain:02x?}");
            let mut back = [0u8; 16];
            let m = decode(enc, &mut back).unwrap();
            assert_eq!(&back[..m], *plain, "decode {enc:02x?}");
        }
    }

    #[test]
    fn long_runs_split_at_254() {
        let plain: [u8; 300] = core::array::from_fn(|i| (i % 255 + 1) as u8);
        let mut enc = [0u8; 310];
        let n = encode(&plain, &mut enc).unwrap();
        assert_eq!(enc[0], 0xFF);
        assert!(enc[..n].iter().all(|&b| b != 0));
        let mut back = [0u8; 300];
        assert_eq!(decode(&enc[..n], &mut back).unwrap(), 300);
        assert_eq!(back, plain);
    }

    #[test]
    fn malformed_input_is_an_error() {
        let mut out = [0u8; 8];
        assert_eq!(
            decode(&[0x05, 0x11], &mut out),
            Err(Error::Cobs { offset: 0 })
        );
        assert_eq!(
            decode(&[0x03, 0x11, 0x00], &mut out),
            Err(Error::Cobs { offset: 2 })
        );
        assert_eq!(decode(&[0x00], &mut out), Err(Error::Cobs { offset: 0 }));
        let mut tiny = [0u8; 1];
        assert!(matches!(
            decode(&[0x03, 1, 2], &mut tiny),
            Err(Error::BufferTooSmall { .. })
        ));
        assert!(matches!(
            encode(&[1, 2, 3], &mut tiny),
            Err(Error::BufferTooSmall { .. })
        ));
    }

    proptest::proptest! {
        #[test]
        fn round_trip(data in proptest::collection::vec(proptest::num::u8::ANY, 0..600)) {
            let mut enc = [0u8; 700];
            let n = encode(&data, &mut enc).unwrap();
            proptest::prop_assert!(enc[..n].iter().all(|&b| b != 0));
            let mut back = [0u8; 700];
            let m = decode(&enc[..n], &mut back).unwrap();
            proptest::prop_assert_eq!(&back[..m], &data[..]);
        }

        #[test]
        fn decode_never_panics(data in proptest::collection::vec(proptest::num::u8::ANY, 0..80)) {
            let mut out = [0u8; 40];
            let _ = decode(&data, &mut out);
        }
    }
}
