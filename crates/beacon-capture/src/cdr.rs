//! The CDR (XCDR1) wire codec of every ROS 2 message irbeacon writes and reads: the 4-byte
//! encapsulation header, aligned writes, checked reads whose errors name the field, the byte
//! offset and what is short or wrong, the one conversion between ns since the epoch and
//! `builtin_interfaces/Time`, and the [`RosMessage`] trait that message types implement.
//!
//! The wire format is plain CDR, as ROS 2's default middleware writes it: a 4-byte
//! encapsulation header (`00 01 00 00` little endian, `00 00 00 00` big endian), then the fields
//! in definition order, each primitive aligned to its own size (1, 2, 4 or 8 bytes) counted from
//! the first byte after the header. A string is a `u32` length that counts its terminating NUL,
//! the bytes and the NUL; a sequence (`T[]`) is a `u32` element count and the elements; a fixed
//! array (`T[N]`) is just the elements. Nested messages add no alignment of their own.

use std::fmt;

use crate::schemas::MsgDef;

/// The encapsulation header irbeacon writes: plain CDR, little endian.
pub const ENCAPSULATION_LE: [u8; 4] = [0, 1, 0, 0];

const NS_PER_S: u64 = 1_000_000_000;

/// Splits ns since the epoch into whole seconds and the nanoseconds below a second.
pub fn split_ns(t_ns: u64) -> (u64, u32) {
    // The remainder is below 10^9, so it fits a u32.
    (t_ns / NS_PER_S, (t_ns % NS_PER_S) as u32)
}

/// Why a time does not convert to or from `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TimeError {
    /// The seconds do not fit the message's `int32 sec` (the time is past 2038-01-19).
    #[error("time {t_ns} ns is past 2038: does not fit int32 seconds")]
    PastInt32Seconds {
        /// The time, ns since the epoch.
        t_ns: u64,
    },
    /// The message's seconds are negative (before the epoch; irbeacon times are unsigned).
    #[error("negative time ({sec} s)")]
    Negative {
        /// The seconds read.
        sec: i32,
    },
    /// The message's `nanosec` is a second or more.
    #[error("nanosec {nanosec} is a second or more")]
    NanosecOverflow {
        /// The nanoseconds read.
        nanosec: u32,
    },
}

/// A `builtin_interfaces/msg/Time` as it is on the wire.
///
/// The one conversion rule of the crate: [`RosTime::from_ns`] refuses a time whose seconds do
/// not fit `int32` (ROS 2's own conversion throws there too) rather than wrapping or
/// saturating it, and [`RosTime::to_ns`] refuses negative seconds and a `nanosec` of a second
/// or more, so every time that converts comes back unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RosTime {
    /// `sec`.
    pub sec: i32,
    /// `nanosec`, below 10^9.
    pub nanosec: u32,
}

impl RosTime {
    /// The time `t_ns` ns after the epoch; an error past `i32::MAX` seconds.
    pub fn from_ns(t_ns: u64) -> Result<Self, TimeError> {
        let (sec, nanosec) = split_ns(t_ns);
        let sec = i32::try_from(sec).map_err(|_| TimeError::PastInt32Seconds { t_ns })?;
        Ok(RosTime { sec, nanosec })
    }

    /// Ns since the epoch; an error for negative seconds or `nanosec` of a second or more.
    pub fn to_ns(self) -> Result<u64, TimeError> {
        let sec = u64::try_from(self.sec).map_err(|_| TimeError::Negative { sec: self.sec })?;
        if u64::from(self.nanosec) >= NS_PER_S {
            return Err(TimeError::NanosecOverflow {
                nanosec: self.nanosec,
            });
        }
        // At most i32::MAX * 10^9 + 10^9 - 1, far below u64::MAX.
        Ok(sec * NS_PER_S + u64::from(self.nanosec))
    }
}

/// A type with a ROS 2 definition and a CDR encoding: a message, or a part of one.
pub trait RosMessage: Sized {
    /// The type's definition.
    const DEF: &'static MsgDef;

    /// Appends the fields to `w`.
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError>;

    /// Reads the fields from `r`.
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;

    /// `header.stamp` in ns, for types with a header: what [`read_messages`] orders by.
    fn stamp_ns(&self) -> Option<u64> {
        None
    }
}

/// What is wrong with a CDR message: the type, the field, the byte offset (after the
/// encapsulation header) and the problem.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError {
    /// The message type being encoded or decoded (set by [`encode_message`]/[`decode_message`]).
    pub msg_type: &'static str,
    /// The field (a dotted path from the outermost type that named it).
    pub field: &'static str,
    /// Byte offset in the body (after the 4-byte encapsulation header).
    pub offset: usize,
    /// What is wrong.
    pub problem: String,
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} (field `{}`, byte {} of the CDR body)",
            if self.msg_type.is_empty() {
                "CDR"
            } else {
                self.msg_type
            },
            self.problem,
            self.field,
            self.offset
        )
    }
}

impl std::error::Error for CdrError {}

pub(crate) fn cdr_err(field: &'static str, offset: usize, problem: impl Into<String>) -> CdrError {
    CdrError {
        msg_type: "",
        field,
        offset,
        problem: problem.into(),
    }
}

/// Writes little-endian CDR into a byte vector, aligning each primitive to its size.
#[derive(Debug)]
pub struct CdrWriter<'a> {
    out: &'a mut Vec<u8>,
    start: usize,
}

impl<'a> CdrWriter<'a> {
    /// A writer that appends the encapsulation header `00 01 00 00` and then the body to `out`.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        out.extend_from_slice(&ENCAPSULATION_LE);
        let start = out.len();
        CdrWriter { out, start }
    }

    fn pos(&self) -> usize {
        self.out.len() - self.start
    }

    fn aligned(&mut self, bytes: &[u8]) {
        let n = bytes.len();
        let pad = (n - self.pos() % n) % n;
        self.out.extend(std::iter::repeat_n(0, pad));
        self.out.extend_from_slice(bytes);
    }

    /// `uint8`/`byte`/`char`.
    pub fn u8(&mut self, v: u8) {
        self.out.push(v);
    }
    /// `int8`.
    pub fn i8(&mut self, v: i8) {
        self.out.push(v as u8);
    }
    /// `bool` (one byte, 0 or 1).
    pub fn bool(&mut self, v: bool) {
        self.out.push(u8::from(v));
    }
    /// `uint16`.
    pub fn u16(&mut self, v: u16) {
        self.aligned(&v.to_le_bytes());
    }
    /// `int16`.
    pub fn i16(&mut self, v: i16) {
        self.aligned(&v.to_le_bytes());
    }
    /// `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.aligned(&v.to_le_bytes());
    }
    /// `int32`.
    pub fn i32(&mut self, v: i32) {
        self.aligned(&v.to_le_bytes());
    }
    /// `uint64`.
    pub fn u64(&mut self, v: u64) {
        self.aligned(&v.to_le_bytes());
    }
    /// `int64`.
    pub fn i64(&mut self, v: i64) {
        self.aligned(&v.to_le_bytes());
    }
    /// `float32`.
    pub fn f32(&mut self, v: f32) {
        self.aligned(&v.to_le_bytes());
    }
    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.aligned(&v.to_le_bytes());
    }

    /// A fixed-size `float64[N]` array (no count).
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }

    /// A sequence count; fails if `n` does not fit a `u32`.
    pub fn seq_len(&mut self, field: &'static str, n: usize) -> Result<(), CdrError> {
        let n = u32::try_from(n)
            .map_err(|_| cdr_err(field, self.pos(), format!("{n} elements overflow u32")))?;
        self.u32(n);
        Ok(())
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, field: &'static str, v: &[f64]) -> Result<(), CdrError> {
        self.seq_len(field, v.len())?;
        self.f64_array(v);
        Ok(())
    }

    /// A `uint8[]` sequence.
    pub fn byte_seq(&mut self, field: &'static str, v: &[u8]) -> Result<(), CdrError> {
        self.seq_len(field, v.len())?;
        self.out.extend_from_slice(v);
        Ok(())
    }

    /// A `string`; fails on a NUL inside it (C readers would cut it there) or a length past
    /// `u32`.
    pub fn string(&mut self, field: &'static str, s: &str) -> Result<(), CdrError> {
        if s.as_bytes().contains(&0) {
            return Err(cdr_err(field, self.pos(), "string contains a NUL byte"));
        }
        let n = u32::try_from(s.len() + 1)
            .map_err(|_| cdr_err(field, self.pos(), "string longer than u32"))?;
        self.u32(n);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
        Ok(())
    }

    /// A `builtin_interfaces/Time` from ns since the epoch (by [`RosTime::from_ns`]: fails past
    /// 2038, `sec` is `int32`).
    pub fn time_ns(&mut self, field: &'static str, t_ns: u64) -> Result<(), CdrError> {
        let t = RosTime::from_ns(t_ns).map_err(|e| cdr_err(field, self.pos(), e.to_string()))?;
        self.i32(t.sec);
        self.u32(t.nanosec);
        Ok(())
    }

    /// A nested message or part.
    pub fn message<M: RosMessage>(&mut self, m: &M) -> Result<(), CdrError> {
        m.write_cdr(self)
    }

    /// A sequence of nested messages.
    pub fn seq<M: RosMessage>(&mut self, field: &'static str, v: &[M]) -> Result<(), CdrError> {
        self.seq_len(field, v.len())?;
        for m in v {
            m.write_cdr(self)?;
        }
        Ok(())
    }
}

/// Reads CDR of either byte order, checking every length against the bytes present.
#[derive(Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

macro_rules! read_prim {
    ($name:ident, $t:ty, $doc:literal) => {
        #[doc = $doc]
        pub fn $name(&mut self, field: &'static str) -> Result<$t, CdrError> {
            const N: usize = std::mem::size_of::<$t>();
            let b: [u8; N] = self.take_aligned::<N>(field)?;
            Ok(if self.little {
                <$t>::from_le_bytes(b)
            } else {
                <$t>::from_be_bytes(b)
            })
        }
    };
}

impl<'a> CdrReader<'a> {
    /// A reader over a whole message: checks the encapsulation header.
    pub fn new(msg: &'a [u8]) -> Result<Self, CdrError> {
        let (header, body) = msg.split_first_chunk::<4>().ok_or_else(|| {
            cdr_err(
                "(encapsulation)",
                0,
                "message shorter than the 4-byte encapsulation header",
            )
        })?;
        let little = match [header[0], header[1]] {
            [0, 0] => false,
            [0, 1] => true,
            [0, 2] | [0, 3] => {
                return Err(cdr_err(
                    "(encapsulation)",
                    0,
                    "parameter-list CDR encapsulation is not supported",
                ))
            }
            [a, b] => {
                return Err(cdr_err(
                    "(encapsulation)",
                    0,
                    format!("unknown CDR encapsulation {a:02x} {b:02x} (expected 00 01 or 00 00)"),
                ))
            }
        };
        Ok(CdrReader {
            body,
            pos: 0,
            little,
        })
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }

    /// The offset of the next byte in the body (after the encapsulation header).
    pub fn position(&self) -> usize {
        self.pos
    }

    fn take_aligned<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        let pad = (N - self.pos % N) % N;
        let at = self.pos + pad;
        let b = self
            .body
            .get(at..at + N)
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| {
                cdr_err(
                    field,
                    self.pos,
                    format!("message ends inside a {}-byte field", N),
                )
            })?;
        self.pos = at + N;
        Ok(b)
    }

    read_prim!(u16, u16, "`uint16`.");
    read_prim!(i16, i16, "`int16`.");
    read_prim!(u32, u32, "`uint32`.");
    read_prim!(i32, i32, "`int32`.");
    read_prim!(u64, u64, "`uint64`.");
    read_prim!(i64, i64, "`int64`.");
    read_prim!(f32, f32, "`float32`.");
    read_prim!(f64, f64, "`float64`.");

    /// `uint8`/`byte`/`char`.
    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take_aligned::<1>(field)?[0])
    }

    /// `int8`.
    pub fn i8(&mut self, field: &'static str) -> Result<i8, CdrError> {
        Ok(self.u8(field)? as i8)
    }

    /// `bool`: 0 or 1; anything else is an error.
    pub fn bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        let at = self.pos;
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(cdr_err(field, at, format!("bool is {v}, not 0 or 1"))),
        }
    }

    /// A fixed-size `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for x in &mut a {
            *x = self.f64(field)?;
        }
        Ok(a)
    }

    /// A sequence count, checked against the bytes left (each element takes at least
    /// `min_elem_bytes`), so that a corrupt count cannot make the caller allocate.
    pub fn seq_len(
        &mut self,
        field: &'static str,
        min_elem_bytes: usize,
    ) -> Result<usize, CdrError> {
        let at = self.pos;
        let n = self.u32(field)? as usize;
        if n.saturating_mul(min_elem_bytes.max(1)) > self.remaining() {
            return Err(cdr_err(
                field,
                at,
                format!(
                    "sequence count {n} needs more than the {} bytes left",
                    self.remaining()
                ),
            ));
        }
        Ok(n)
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.seq_len(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// A `string`'s bytes without its NUL, borrowed and not checked for UTF-8 (the length
    /// counts the NUL, which must be there).
    pub fn string_bytes(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let at = self.pos;
        let n = self.u32(field)? as usize;
        if n == 0 {
            return Err(cdr_err(
                field,
                at,
                "string of length 0 (a CDR string counts its NUL)",
            ));
        }
        let b = self
            .body
            .get(self.pos..self.pos.saturating_add(n))
            .ok_or_else(|| cdr_err(field, at, format!("string of {n} bytes runs past the end")))?;
        let Some((0, s)) = b.split_last() else {
            return Err(cdr_err(field, at, "string not terminated by NUL"));
        };
        self.pos += n;
        Ok(s)
    }

    /// A `string` (UTF-8, NUL-terminated, the length counting the NUL).
    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let at = self.pos;
        let s = self.string_bytes(field)?;
        let s = std::str::from_utf8(s).map_err(|e| {
            self.pos = at;
            cdr_err(field, at, format!("string is not UTF-8 ({e})"))
        })?;
        Ok(s.to_string())
    }

    /// A `uint8[]` sequence, borrowed; a count past the bytes present is an error.
    pub fn byte_seq(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.seq_len(field, 1)?;
        let b = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(b)
    }

    /// A `builtin_interfaces/Time` as ns since the epoch (by [`RosTime::to_ns`]: negative
    /// seconds and `nanosec` of a second or more are errors).
    pub fn time_ns(&mut self, field: &'static str) -> Result<u64, CdrError> {
        let at = self.pos;
        let t = RosTime {
            sec: self.i32(field)?,
            nanosec: self.u32(field)?,
        };
        t.to_ns().map_err(|e| cdr_err(field, at, e.to_string()))
    }

    /// A nested message or part.
    pub fn message<M: RosMessage>(&mut self) -> Result<M, CdrError> {
        M::read_cdr(self)
    }

    /// A sequence of nested messages; each element is taken to need at least
    /// `min_elem_bytes`.
    pub fn seq<M: RosMessage>(
        &mut self,
        field: &'static str,
        min_elem_bytes: usize,
    ) -> Result<Vec<M>, CdrError> {
        let n = self.seq_len(field, min_elem_bytes)?;
        (0..n).map(|_| M::read_cdr(self)).collect()
    }
}

/// Serialises `msg` as a whole CDR message (encapsulation header first) into `out` (cleared
/// first).
pub fn encode_message<M: RosMessage>(msg: &M, out: &mut Vec<u8>) -> Result<(), CdrError> {
    out.clear();
    let mut w = CdrWriter::new(out);
    msg.write_cdr(&mut w).map_err(|mut e| {
        e.msg_type = M::DEF.name;
        e
    })
}

/// Parses a whole CDR message of type `M` (either byte order). Up to 3 trailing bytes (the
/// padding some middlewares add to a multiple of 4) are allowed; more are an error.
pub fn decode_message<M: RosMessage>(bytes: &[u8]) -> Result<M, CdrError> {
    let name = M::DEF.name;
    let tag = |mut e: CdrError| {
        e.msg_type = name;
        e
    };
    let mut r = CdrReader::new(bytes).map_err(tag)?;
    let m = M::read_cdr(&mut r).map_err(tag)?;
    if r.remaining() > 3 {
        return Err(tag(cdr_err(
            "(end)",
            r.pos,
            format!("{} bytes left after the message", r.remaining()),
        )));
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writer_aligns_to_each_primitive_size_after_the_header() {
        let mut out = Vec::new();
        let mut w = CdrWriter::new(&mut out);
        w.u8(7);
        w.f64(1.0);
        w.u16(3);
        w.string("s", "ab").unwrap();
        w.i8(-1);
        w.u32(5);
        assert_eq!(
            out,
            [
                0, 1, 0, 0, // header
                7, 0, 0, 0, 0, 0, 0, 0, // u8, pad to 8
                0, 0, 0, 0, 0, 0, 0xf0, 0x3f, // 1.0
                3, 0, 0, 0, // u16, pad to 4
                3, 0, 0, 0, b'a', b'b', 0,    // "ab"
                0xff, // i8
                5, 0, 0, 0, // u32 (already aligned: body offset 28)
            ]
        );
        let mut r = CdrReader::new(&out).unwrap();
        assert_eq!(r.u8("").unwrap(), 7);
        assert_eq!(r.f64("").unwrap(), 1.0);
        assert_eq!(r.u16("").unwrap(), 3);
        assert_eq!(r.string("").unwrap(), "ab");
        assert_eq!(r.i8("").unwrap(), -1);
        assert_eq!(r.u32("").unwrap(), 5);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn reader_reads_big_endian() {
        let be = [
            0, 0, 0, 0, 0, 0, 0, 9, 0, 0, 0, 0, 0x3f, 0xf0, 0, 0, 0, 0, 0, 0,
        ];
        let mut r = CdrReader::new(&be).unwrap();
        assert_eq!(r.u32("a").unwrap(), 9);
        assert_eq!(r.f64("b").unwrap(), 1.0);
    }

    #[test]
    fn reader_errors_name_the_field_and_offset() {
        let msg = [0, 1, 0, 0, 2, 0, 0, 0];
        let mut r = CdrReader::new(&msg).unwrap();
        let e = r.f64("speed").unwrap_err();
        assert_eq!((e.field, e.offset), ("speed", 0));
        assert!(e.problem.contains("8-byte"), "{e}");

        // A count far beyond the bytes present is refused before anything is allocated.
        let msg = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f, 1, 2];
        let mut r = CdrReader::new(&msg).unwrap();
        let e = r.f64_seq("d").unwrap_err();
        assert!(e.problem.contains("sequence count"), "{e}");

        let msg = [0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', b'c'];
        let e = CdrReader::new(&msg).unwrap().string("id").unwrap_err();
        assert!(e.problem.contains("NUL"), "{e}");

        let msg = [0, 1, 0, 0, 2, 0, 0, 0, 0xc3, 0];
        let e = CdrReader::new(&msg).unwrap().string("id").unwrap_err();
        assert!(e.problem.contains("UTF-8"), "{e}");

        let msg = [0, 1, 0, 0, 2];
        let e = CdrReader::new(&msg).unwrap().bool("flag").unwrap_err();
        assert!(e.problem.contains("not 0 or 1"), "{e}");

        assert!(CdrReader::new(&[0, 2, 0, 0]).is_err());
        assert!(CdrReader::new(&[0, 1]).is_err());
    }

    #[test]
    fn times_are_checked_both_ways() {
        let mut out = Vec::new();
        let mut w = CdrWriter::new(&mut out);
        assert!(w
            .time_ns("stamp", (i32::MAX as u64 + 1) * 1_000_000_000)
            .is_err());
        w.time_ns("stamp", 1_700_000_000_123_456_789).unwrap();
        let mut r = CdrReader::new(&out).unwrap();
        assert_eq!(r.time_ns("stamp").unwrap(), 1_700_000_000_123_456_789);

        let neg = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, 0, 0, 0, 0];
        assert!(CdrReader::new(&neg).unwrap().time_ns("t").is_err());
        let big_ns = [0, 1, 0, 0, 1, 0, 0, 0, 0x00, 0xca, 0x9a, 0x3b];
        assert!(CdrReader::new(&big_ns).unwrap().time_ns("t").is_err());
    }

    #[test]
    fn ros_time_converts_exactly_or_not_at_all() {
        let last = i32::MAX as u64 * 1_000_000_000 + 999_999_999;
        let t = RosTime::from_ns(last).unwrap();
        assert_eq!((t.sec, t.nanosec), (i32::MAX, 999_999_999));
        assert_eq!(t.to_ns().unwrap(), last);
        assert_eq!(
            RosTime::from_ns(last + 1),
            Err(TimeError::PastInt32Seconds { t_ns: last + 1 })
        );
        assert_eq!(
            RosTime::from_ns(u64::MAX).unwrap_err().to_string(),
            "time 18446744073709551615 ns is past 2038: does not fit int32 seconds"
        );
        let neg = RosTime {
            sec: -1,
            nanosec: 0,
        };
        assert_eq!(neg.to_ns(), Err(TimeError::Negative { sec: -1 }));
        let big = RosTime {
            sec: 0,
            nanosec: 1_000_000_000,
        };
        assert_eq!(
            big.to_ns(),
            Err(TimeError::NanosecOverflow {
                nanosec: 1_000_000_000
            })
        );
        assert_eq!(RosTime::from_ns(0).unwrap(), RosTime::default());
    }

    #[test]
    fn writer_refuses_nul_in_strings() {
        let mut out = Vec::new();
        let mut w = CdrWriter::new(&mut out);
        assert!(w.string("frame_id", "a\0b").is_err());
    }
}
