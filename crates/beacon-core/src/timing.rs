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
    fn degenerate_timing_does_not_panic() {
        let id = Id::parse("01").unwrap();
        let code = LineCode {
            bit_period_ns: 0,
            phase_ns: u64::MAX,
        };
        let _ = symbol_at(&id, &code, u64::MAX);
        assert_eq!(code.next_edge_after(u64::MAX), u64::MAX);
    }
}
