//! Cyclic beacon identifiers: parsing, rotation, canonical form and cyclic distances.
//!
//! An identifier of `n` bits is shown most significant bit first and looped without a sync
//! symbol, so the camera may start watching at any bit: two words that are rotations of each
//! other are the same beacon. A word equal to one of its own non-trivial rotations (a periodic
//! word such as `010101010101`) cannot be told apart from its shifted self and is rejected.

use core::fmt;

/// Default identifier length in bits (`contracts.md` section 2).
pub const DEFAULT_BITS: u8 = 12;
/// Longest identifier the type supports.
pub const MAX_BITS: u8 = 16;

/// Why a word is not a valid identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdError {
    /// The length is outside `2..=16` or does not match the expected length.
    BadLength {
        /// Length found (characters or bits).
        found: usize,
        /// Length expected (0 when any length in `2..=16` would do).
        expected: u8,
    },
    /// A character other than `0` or `1`.
    BadChar {
        /// Zero-based character position.
        position: usize,
        /// The offending byte.
        byte: u8,
    },
    /// The word repeats itself with a period shorter than its length.
    Periodic {
        /// Smallest rotation that maps the word onto itself.
        period: u8,
    },
    /// Bits set above the identifier length.
    ExtraBits,
}

impl fmt::Display for IdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            IdError::BadLength { found, expected: 0 } => {
                write!(f, "identifier has {found} bits, must have 2 to {MAX_BITS}")
            }
            IdError::BadLength { found, expected } => {
                write!(f, "identifier has {found} bits, expected {expected}")
            }
            IdError::BadChar { position, byte } => {
                if byte.is_ascii_graphic() {
                    write!(f, "character '{}' at position {position} is not 0 or 1", byte as char)
                } else {
                    write!(f, "byte 0x{byte:02x} at position {position} is not 0 or 1")
                }
            }
            IdError::Periodic { period } => write!(
                f,
                "identifier is periodic (repeats every {period} bits), so its rotations cannot be told apart"
            ),
            IdError::ExtraBits => write!(f, "bits set above the identifier length"),
        }
    }
}

impl core::error::Error for IdError {}

/// A valid (aperiodic) cyclic identifier of 2 to 16 bits.
///
/// Bit `i` of the shown sequence (`i = 0` first, the most significant bit) is
/// `(word >> (len - 1 - i)) & 1`. Equality (`==`) compares the exact word; use
/// [`Id::same_beacon`] for rotation-invariant equality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id {
    word: u16,
    len: u8,
}

#[inline]
fn mask(len: u8) -> u16 {
    if len >= 16 {
        u16::MAX
    } else {
        (1u16 << len) - 1
    }
}

#[inline]
fn rotl(word: u16, len: u8, k: u8) -> u16 {
    let k = k % len;
    if k == 0 {
        return word;
    }
    ((word << k) | (word >> (len - k))) & mask(len)
}

/// Period of a word: the smallest `p` in `1..=len` with `rotl(word, p) == word`.
fn period_of(word: u16, len: u8) -> u8 {
    (1..len)
        .find(|&p| rotl(word, len, p) == word)
        .unwrap_or(len)
}

impl Id {
    /// An identifier from the low `len` bits of `word`.
    pub fn new(word: u16, len: u8) -> Result<Id, IdError> {
        if !(2..=MAX_BITS).contains(&len) {
            return Err(IdError::BadLength {
                found: len as usize,
                expected: 0,
            });
        }
        if word & !mask(len) != 0 {
            return Err(IdError::ExtraBits);
        }
        let p = period_of(word, len);
        if p < len {
            return Err(IdError::Periodic { period: p });
        }
        Ok(Id { word, len })
    }

    /// Parses a `0`/`1` string of any length in `2..=16` (surrounding ASCII spaces ignored).
    pub fn parse(s: &str) -> Result<Id, IdError> {
        Self::parse_bytes(
            s.trim_matches(|c: char| c.is_ascii_whitespace()).as_bytes(),
            0,
        )
    }

    /// Parses a `0`/`1` string that must have exactly `len` characters.
    pub fn parse_len(s: &str, len: u8) -> Result<Id, IdError> {
        Self::parse_bytes(
            s.trim_matches(|c: char| c.is_ascii_whitespace()).as_bytes(),
            len,
        )
    }

    fn parse_bytes(b: &[u8], expected: u8) -> Result<Id, IdError> {
        if let Some((position, &byte)) = b.iter().enumerate().find(|(_, &c)| c != b'0' && c != b'1')
        {
            return Err(IdError::BadChar { position, byte });
        }
        if (expected != 0 && b.len() != expected as usize)
            || !(2..=MAX_BITS as usize).contains(&b.len())
        {
            return Err(IdError::BadLength {
                found: b.len(),
                expected,
            });
        }
        let word = b.iter().fold(0u16, |w, &c| (w << 1) | u16::from(c == b'1'));
        Id::new(word, b.len() as u8)
    }

    /// The word, `len` low bits, first shown bit most significant.
    pub fn word(&self) -> u16 {
        self.word
    }

    /// Number of bits.
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Bit `i` of the shown sequence (taken modulo the length), `true` for `1`.
    pub fn bit(&self, i: usize) -> bool {
        let i = (i % self.len as usize) as u8;
        (self.word >> (self.len - 1 - i)) & 1 == 1
    }

    /// The identifier as seen when watching starts `k` bits later (left rotation).
    pub fn rotate(&self, k: usize) -> Id {
        Id {
            word: rotl(self.word, self.len, (k % self.len as usize) as u8),
            len: self.len,
        }
    }

    /// All `len` rotations, `rotate(0)` first.
    pub fn rotations(&self) -> impl Iterator<Item = Id> + '_ {
        (0..self.len as usize).map(move |k| self.rotate(k))
    }

    /// The least rotation (as an unsigned number): the canonical name of the beacon.
    pub fn canonical(&self) -> Id {
        self.rotations().min_by_key(|r| r.word).unwrap_or(*self)
    }

    /// How many left rotations of the canonical form give this word.
    pub fn canonical_shift(&self) -> usize {
        let c = self.canonical();
        (0..self.len as usize)
            .find(|&k| c.rotate(k).word == self.word)
            .unwrap_or(0)
    }

    /// Period of the word; always `len` for a valid identifier.
    pub fn period(&self) -> u8 {
        period_of(self.word, self.len)
    }

    /// Whether `other` is a rotation of this identifier (the same beacon).
    pub fn same_beacon(&self, other: &Id) -> bool {
        self.len == other.len && self.canonical().word == other.canonical().word
    }

    /// Number of ones.
    pub fn weight(&self) -> u32 {
        self.word.count_ones()
    }

    /// Hamming distance between two words of the same length, without rotation.
    /// Words of different lengths are at distance `max(len)`.
    pub fn hamming(&self, other: &Id) -> u32 {
        if self.len != other.len {
            return u32::from(self.len.max(other.len));
        }
        (self.word ^ other.word).count_ones()
    }

    /// Cyclic Hamming distance: the minimum over all rotations of `other` of the Hamming
    /// distance. Identifiers of different lengths are at distance `max(len)`.
    pub fn cyclic_distance(&self, other: &Id) -> u32 {
        if self.len != other.len {
            return u32::from(self.len.max(other.len));
        }
        other
            .rotations()
            .map(|r| self.hamming(&r))
            .min()
            .unwrap_or(0)
    }

    /// The rotation `k` of `other` that attains [`Id::cyclic_distance`] (smallest such `k`).
    pub fn closest_rotation(&self, other: &Id) -> usize {
        (0..other.len as usize)
            .min_by_key(|&k| self.hamming(&other.rotate(k)))
            .unwrap_or(0)
    }

    /// Self-distance: the minimum Hamming distance to a non-trivial rotation of itself. A
    /// decoder that may lose bit alignment confuses the id with its own shift when this is small.
    pub fn self_distance(&self) -> u32 {
        (1..self.len as usize)
            .map(|k| self.hamming(&self.rotate(k)))
            .min()
            .unwrap_or(0)
    }

    /// Longest run of equal bits, counted cyclically (the word is looped).
    pub fn max_run(&self) -> u8 {
        let n = self.len as usize;
        // A valid identifier is never constant, so some run starts after a change.
        let start = (0..n)
            .find(|&i| self.bit(i) != self.bit(i + n - 1))
            .unwrap_or(0);
        let (mut best, mut run) = (0u8, 0u8);
        for j in 0..n {
            let i = start + j;
            if j > 0 && self.bit(i) == self.bit(i - 1) {
                run += 1;
            } else {
                run = 1;
            }
            best = best.max(run);
        }
        best
    }

    /// Writes the `0`/`1` characters into `buf` and returns them as a `&str`.
    pub fn as_str<'b>(&self, buf: &'b mut [u8; MAX_BITS as usize]) -> &'b str {
        let n = self.len as usize;
        for (i, b) in buf.iter_mut().take(n).enumerate() {
            *b = if self.bit(i) { b'1' } else { b'0' };
        }
        core::str::from_utf8(&buf[..n]).unwrap_or("")
    }
}

impl fmt::Display for Id {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut buf = [0u8; MAX_BITS as usize];
        f.pad(self.as_str(&mut buf))
    }
}

impl core::str::FromStr for Id {
    type Err = IdError;
    fn from_str(s: &str) -> Result<Id, IdError> {
        Id::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::string::ToString;

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    #[test]
    fn parses_and_prints_the_paper_ids() {
        for s in crate::PAPER_IDS {
            let i = id(s);
            assert_eq!(i.len(), 12);
            let mut buf = [0u8; 16];
            assert_eq!(i.as_str(&mut buf), s);
        }
        assert_eq!(id("000100110010").word(), 0b000100110010);
        assert!(!id("000100110010").bit(0));
        assert!(id("000100110010").bit(3));
    }

    #[test]
    fn parse_errors_name_the_problem() {
        assert_eq!(
            Id::parse_len("00010011001", 12),
            Err(IdError::BadLength {
                found: 11,
                expected: 12
            })
        );
        assert_eq!(
            Id::parse("0001x0110010"),
            Err(IdError::BadChar {
                position: 4,
                byte: b'x'
            })
        );
        assert_eq!(
            Id::parse("010101010101"),
            Err(IdError::Periodic { period: 2 })
        );
        assert_eq!(
            Id::parse("001001001001"),
            Err(IdError::Periodic { period: 3 })
        );
        assert_eq!(
            Id::parse("000000000000"),
            Err(IdError::Periodic { period: 1 })
        );
        assert_eq!(
            Id::parse("1"),
            Err(IdError::BadLength {
                found: 1,
                expected: 0
            })
        );
        assert_eq!(
            Id::parse("00000000000000001"),
            Err(IdError::BadLength {
                found: 17,
                expected: 0
            })
        );
        assert_eq!(Id::new(0x1000, 12), Err(IdError::ExtraBits));
        assert_eq!(
            Id::new(1, 0),
            Err(IdError::BadLength {
                found: 0,
                expected: 0
            })
        );
    }

    #[test]
    fn rotation_and_canonical_form() {
        let a = id("000100110010");
        assert_eq!(a.rotate(3).to_string(), "100110010000");
        assert_eq!(a.rotate(12), a);
        assert_eq!(a.canonical().to_string(), "000010011001");
        assert_eq!(a.rotate(5).canonical(), a.canonical());
        assert_eq!(a.canonical_shift(), 1);
        assert_eq!(a.rotate(5).canonical_shift(), 6);
        assert!(a.same_beacon(&a.rotate(7)));
        assert!(!a.same_beacon(&id("010100100110")));
    }

    #[test]
    fn first_two_paper_ids_are_one_bit_apart() {
        // One bit error turns one of the paper's beacons into another: the paper's codebook
        // has no error margin between these two.
        let a = id("000100110010");
        let b = id("010100100110");
        assert_eq!(a.cyclic_distance(&b), 1);
        let k = a.closest_rotation(&b);
        let flipped = Id::new(a.word() ^ (a.word() ^ b.rotate(k).word()), 12).unwrap();
        assert!(flipped.same_beacon(&b));
        assert_eq!(a.hamming(&b.rotate(k)), 1);
        assert!(a.cyclic_distance(&id("000101010100")) >= 1);
    }

    #[test]
    fn runs_and_self_distance() {
        assert_eq!(id("000100110010").max_run(), 4); // cyclic: trailing 0 + leading 000
        assert_eq!(id("011111111110").max_run(), 10);
        assert_eq!(id("000000000001").max_run(), 11);
        assert_eq!(id("000000000001").self_distance(), 2);
        assert_eq!(id("10").max_run(), 1);
    }

    fn any_id() -> impl Strategy<Value = Id> {
        (2u8..=16).prop_flat_map(|n| {
            (0u16..=mask(n)).prop_filter_map("periodic", move |w| Id::new(w, n).ok())
        })
    }

    proptest! {
        #[test]
        fn canonical_is_rotation_invariant(a in any_id(), k in 0usize..40) {
            prop_assert_eq!(a.rotate(k).canonical(), a.canonical());
            prop_assert!(a.canonical().word() <= a.word());
            prop_assert_eq!(a.canonical().rotate(a.canonical_shift()), a);
            prop_assert_eq!(a.period(), a.len());
        }

        #[test]
        fn distance_is_symmetric_and_rotation_invariant(
            a in any_id(), w in any::<u16>(), k in 0usize..16, j in 0usize..16
        ) {
            let b = Id::new(w & mask(a.len()), a.len());
            if let Ok(b) = b {
                prop_assert_eq!(a.cyclic_distance(&b), b.cyclic_distance(&a));
                prop_assert_eq!(a.rotate(k).cyclic_distance(&b.rotate(j)), a.cyclic_distance(&b));
                prop_assert_eq!(a.cyclic_distance(&b) == 0, a.same_beacon(&b));
            }
        }

        #[test]
        fn self_distance_is_rotation_invariant(a in any_id(), k in 0usize..16) {
            prop_assert_eq!(a.rotate(k).self_distance(), a.self_distance());
            prop_assert!(a.self_distance() >= 1);
            prop_assert_eq!(a.rotate(k).max_run(), a.max_run());
        }

        #[test]
        fn parse_never_panics(s in "\\PC{0,20}") {
            let _ = Id::parse(&s);
        }

        #[test]
        fn display_round_trips(a in any_id()) {
            let mut buf = [0u8; 16];
            prop_assert_eq!(Id::parse(a.as_str(&mut buf)), Ok(a));
        }
    }
}
