//! The line code in time: which symbol a beacon shows at a given instant.
//!
//! The firmware shows exactly what [`symbol_at`] says and the simulator renders exactly what
//! it says, so neither can drift from the other.

use crate::id::Id;
use crate::symbol::Symbol;

/// Default bit period: 70 ms (`contracts.md` section 2).
pub const DEFAULT_BIT_PERIOD_NS: u64 = 70_000_000;

/// Timing of a looped identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LineCode {
    /// Duration of one bit in nanoseconds (0 is treated as 1).
    pub bit_period_ns: u64,
    /// Loop phase: at `t = 0` the beacon is `phase_ns` into its loop.
    pub phase_ns: u64,
}

impl Default for LineCode {
    fn default() -> Self {
        LineCode {
            bit_period_ns: DEFAULT_BIT_PERIOD_NS,
            phase_ns: 0,
        }
    }
}

impl LineCode {
    /// Duration of one loop of `id`.
    pub fn loop_ns(&self, id: &Id) -> u64 {
        self.period().saturating_mul(u64::from(id.len()))
    }

    fn period(&self) -> u64 {
        self.bit_period_ns.max(1)
    }

    /// Index (into the shown sequence, `0..len`) of the bit shown at time `t_ns`.
    pub fn bit_index_at(&self, id: &Id, t_ns: u64) -> usize {
        let elapsed = t_ns.wrapping_add(self.phase_ns) % self.loop_ns(id).max(1);
        (elapsed / self.period()) as usize
    }

    /// Time of the next symbol edge strictly after `t_ns` (saturating at `u64::MAX`).
    pub fn next_edge_after(&self, t_ns: u64) -> u64 {
        let p = self.period();
        let into = t_ns.wrapping_add(self.phase_ns) % p;
        t_ns.saturating_add(p - into)
    }
}

/// The symbol that `id` shows at time `t_ns` under `code`.
pub fn symbol_at(id: &Id, code: &LineCode, t_ns: u64) -> Symbol {
    Symbol::from_bit(id.bit(code.bit_index_at(id, t_ns)))
}

/// Bits in one loop of the unconfigured pattern: the word `10`, looped.
pub const UNCONFIGURED_LOOP_BITS: u8 = 2;

/// Bit `index` (counted from a loop start) of the unconfigured pattern: `1, 0, 1, 0, ...`.
pub const fn unconfigured_bit(index: u64) -> bool {
    index.is_multiple_of(2)
}

/// The symbol that a beacon with no stored identifier shows at time `t_ns` under `code`.
///
/// An unconfigured beacon alternates the two symbols every bit period, starting with symbol
/// `1` at each loop start: the periodic 2-bit word `10` looped (`contracts.md` section 2 and
/// PLAN.md decision 4). Periodic words are never valid identifiers, so no configured beacon
/// can show this pattern, and a decoder can name it "unconfigured" instead of an identifier.
/// The loop is [`UNCONFIGURED_LOOP_BITS`] bits long, so `code.phase_ns` is taken modulo two
/// bit periods.
pub fn unconfigured_symbol_at(code: &LineCode, t_ns: u64) -> Symbol {
    let p = code.period();
    let loop_ns = p.saturating_mul(u64::from(UNCONFIGURED_LOOP_BITS));
    let elapsed = t_ns.wrapping_add(code.phase_ns) % loop_ns;
    Symbol::from_bit(unconfigured_bit(elapsed / p))
}

/// Whether the newest `len` bits of `word` (bit `len - 1` the oldest, as in [`Id::word`])
/// alternate, as a window onto the unconfigured pattern does (`1010...` or `0101...`).
///
/// Windows of fewer than 2 bits (or more than 64) are never unconfigured: they cannot tell.
pub const fn is_unconfigured_word(word: u64, len: u8) -> bool {
    if len < 2 || len > 64 {
        return false;
    }
    let mask = if len == 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    };
    let w = word & mask;
    // Alternating bits: every neighbouring pair differs, so w ^ (w >> 1) has the low len-1
    // bits set.
    let pairs = mask >> 1;
    (w ^ (w >> 1)) & pairs == pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shows_the_id_msb_first_and_loops() {
        let id = Id::parse("000100110010").unwrap();
        let code = LineCode::default();
        let shown: [bool; 24] = core::array::from_fn(|i| {
            symbol_at(&id, &code, i as u64 * 70_000_000 + 35_000_000).bit()
        });
        for (i, &b) in shown.iter().enumerate() {
            assert_eq!(b, id.bit(i % 12), "bit {i}");
        }
        assert_eq!(code.loop_ns(&id), 840_000_000);
    }

    #[test]
    fn phase_shifts_the_loop() {
        let id = Id::parse("000100110010").unwrap();
        let code = LineCode {
            bit_period_ns: 70_000_000,
            phase_ns: 3 * 70_000_000,
        };
        assert_eq!(code.bit_index_at(&id, 0), 3);
        assert_eq!(symbol_at(&id, &code, 0), Symbol::One);
        assert_eq!(code.next_edge_after(0), 70_000_000);
        assert_eq!(code.next_edge_after(69_999_999), 70_000_000);
        assert_eq!(code.next_edge_after(70_000_000), 140_000_000);
    }

    #[test]
    fn unconfigured_alternates_every_bit_from_one() {
        let code = LineCode::default();
        let shown: [bool; 8] = core::array::from_fn(|i| {
            unconfigured_symbol_at(&code, i as u64 * 70_000_000 + 35_000_000).bit()
        });
        assert_eq!(shown, [true, false, true, false, true, false, true, false]);
        // Edges every bit period, exactly at the bit boundaries.
        assert_eq!(unconfigured_symbol_at(&code, 69_999_999), Symbol::One);
        assert_eq!(unconfigured_symbol_at(&code, 70_000_000), Symbol::Zero);
        assert_eq!(unconfigured_symbol_at(&code, 140_000_000), Symbol::One);
        // A phase of one bit swaps the symbols; a phase of two bits is a whole loop.
        let one_bit = LineCode {
            phase_ns: 70_000_000,
            ..code
        };
        assert_eq!(unconfigured_symbol_at(&one_bit, 0), Symbol::Zero);
        let two_bits = LineCode {
            phase_ns: 140_000_000,
            ..code
        };
        assert_eq!(unconfigured_symbol_at(&two_bits, 0), Symbol::One);
        assert_eq!(u64::from(UNCONFIGURED_LOOP_BITS), 2);
        assert!(unconfigured_bit(0) && !unconfigured_bit(1) && unconfigured_bit(2));
    }

    #[test]
    fn unconfigured_pattern_is_no_identifier() {
        // The 12-bit windows onto the pattern are periodic, so never valid identifiers.
        for w in [0b1010_1010_1010u16, 0b0101_0101_0101] {
            assert!(is_unconfigured_word(u64::from(w), 12));
            assert_eq!(Id::new(w, 12), Err(crate::IdError::Periodic { period: 2 }));
        }
        for s in crate::PAPER_IDS {
            let id = Id::parse(s).unwrap();
            assert!(!is_unconfigured_word(u64::from(id.word()), 12), "{s}");
        }
        assert!(is_unconfigured_word(0b10, 2));
        assert!(is_unconfigured_word(0b01, 2));
        assert!(!is_unconfigured_word(0b11, 2));
        assert!(!is_unconfigured_word(0b1011_0101_0101, 12));
        // Only the newest `len` bits count.
        assert!(is_unconfigured_word(0xF00 | 0b1010_1010, 8));
        assert!(is_unconfigured_word(0xAAAA_AAAA_AAAA_AAAA, 64));
        assert!(!is_unconfigured_word(0b1, 1));
        assert!(!is_unconfigured_word(0b10, 0));
        assert!(!is_unconfigured_word(0b10, 65));
    }

    #[test]
    fn degenerate_timing_does_not_panic() {
        let id = Id::parse("01").unwrap();
        let code = LineCode {
            bit_period_ns: 0,
            phase_ns: u64::MAX,
        };
        let _ = symbol_at(&id, &code, u64::MAX);
        let _ = unconfigured_symbol_at(&code, u64::MAX);
        let huge = LineCode {
            bit_period_ns: u64::MAX,
            phase_ns: u64::MAX,
        };
        let _ = unconfigured_symbol_at(&huge, u64::MAX);
        assert_eq!(code.next_edge_after(u64::MAX), u64::MAX);
    }
}
