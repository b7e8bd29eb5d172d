//! The two diagonal LED patterns and their 16-bit group masks (`contracts.md` section 2).
//!
//! Group (row `r`, column `c`), `r = 0` at the top and `c = 0` at the left as the camera sees
//! it, is bit `4*r + c` of the mask. Symbol `1` lights the band `|r - c| <= 1` (top-left to
//! bottom-right, `mu11 > 0` in image coordinates); symbol `0` its mirror `|r + c - 3| <= 1`.

/// Number of LED groups (4 x 4).
pub const GROUPS: usize = 16;

/// Groups per row and per column of the square.
pub const GRID: usize = 4;

/// Centre-to-centre pitch of the LED groups in metres: the 6 cm square holds 4 x 4 groups.
pub const GROUP_PITCH_M: f64 = 0.015;

/// Side of the beacon's LED square in metres (`GRID` pitches).
pub const BEACON_SIDE_M: f64 = GROUP_PITCH_M * GRID as f64;

/// Offset of the centre of group (row `r`, column `c`) from the centre of the square, in
/// pitches, as `[right, down]` seen by the camera: `[c - 1.5, r - 1.5]`. Multiply by the pitch
/// (in metres, or in pixels at a distance) to place the group. Any `r`, `c` is accepted; only
/// `0..GRID` are groups of the beacon.
pub const fn group_offset(r: usize, c: usize) -> [f64; 2] {
    let half = (GRID as f64 - 1.0) / 2.0;
    [c as f64 - half, r as f64 - half]
}

/// One line-code symbol: which diagonal band is lit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Symbol {
    /// Band from top-right to bottom-left (`theta < 0`).
    Zero,
    /// Band from top-left to bottom-right (`theta > 0`).
    One,
}

const fn band_mask(one: bool) -> u16 {
    let mut m = 0u16;
    let mut r = 0i32;
    while r < 4 {
        let mut c = 0i32;
        while c < 4 {
            let d = if one { r - c } else { r + c - 3 };
            if d >= -1 && d <= 1 {
                m |= 1 << (4 * r + c);
            }
            c += 1;
        }
        r += 1;
    }
    m
}

/// Group mask of symbol `1`.
pub const MASK_ONE: u16 = band_mask(true);
/// Group mask of symbol `0`.
pub const MASK_ZERO: u16 = band_mask(false);

impl Symbol {
    /// The symbol for a bit value.
    pub fn from_bit(bit: bool) -> Symbol {
        if bit {
            Symbol::One
        } else {
            Symbol::Zero
        }
    }

    /// The bit value of the symbol.
    pub fn bit(self) -> bool {
        self == Symbol::One
    }

    /// The 16-bit LED-group mask (bit `4*r + c` for group row `r`, column `c`).
    pub fn mask(self) -> u16 {
        match self {
            Symbol::One => MASK_ONE,
            Symbol::Zero => MASK_ZERO,
        }
    }

    /// The 4x4 pattern as rows of lit (`true`) groups, row 0 at the top.
    pub fn pattern(self) -> [[bool; 4]; 4] {
        pattern_of_mask(self.mask())
    }
}

/// The 4x4 view of any group mask, row 0 at the top, column 0 at the left.
pub fn pattern_of_mask(mask: u16) -> [[bool; 4]; 4] {
    let mut p = [[false; 4]; 4];
    for (r, row) in p.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            *cell = mask >> (4 * r + c) & 1 == 1;
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    // The masks written out by hand from the contract, row 0 first.
    static ONE_ROWS: [[u8; 4]; 4] = [[1, 1, 0, 0], [1, 1, 1, 0], [0, 1, 1, 1], [0, 0, 1, 1]];
    static ZERO_ROWS: [[u8; 4]; 4] = [[0, 0, 1, 1], [0, 1, 1, 1], [1, 1, 1, 0], [1, 1, 0, 0]];

    #[test]
    fn masks_match_the_contract() {
        assert_eq!(MASK_ONE, 0b1100_1110_0111_0011);
        assert_eq!(MASK_ZERO, 0b0011_0111_1110_1100);
        assert_eq!(MASK_ONE.count_ones(), 10);
        assert_eq!(MASK_ZERO.count_ones(), 10);
        for (sym, rows) in [(Symbol::One, &ONE_ROWS), (Symbol::Zero, &ZERO_ROWS)] {
            let p = sym.pattern();
            for r in 0..4 {
                for c in 0..4 {
                    assert_eq!(p[r][c], rows[r][c] == 1, "{sym:?} r{r} c{c}");
                }
            }
        }
    }

    #[test]
    fn geometry_is_a_6_cm_square_of_4_by_4() {
        assert_eq!(GRID * GRID, GROUPS);
        assert!((BEACON_SIDE_M - 0.06).abs() < 1e-15);
        assert_eq!(group_offset(0, 0), [-1.5, -1.5]);
        assert_eq!(group_offset(3, 0), [-1.5, 1.5]);
        assert_eq!(group_offset(1, 2), [0.5, -0.5]);
        // The corner groups' centres are 3 pitches apart, half a pitch inside the square.
        let span = (group_offset(0, 3)[0] - group_offset(0, 0)[0]) * GROUP_PITCH_M;
        assert!((span + GROUP_PITCH_M - BEACON_SIDE_M).abs() < 1e-15);
    }

    #[test]
    fn symbol_one_has_positive_mu11() {
        // x right, y down: mu11 of the lit group centres.
        for (sym, sign) in [(Symbol::One, 1.0f64), (Symbol::Zero, -1.0)] {
            let p = sym.pattern();
            let (mut n, mut sx, mut sy, mut sxy) = (0.0, 0.0, 0.0, 0.0);
            for (r, row) in p.iter().enumerate() {
                for (c, &on) in row.iter().enumerate() {
                    if on {
                        let (x, y) = (c as f64, r as f64);
                        n += 1.0;
                        sx += x;
                        sy += y;
                        sxy += x * y;
                    }
                }
            }
            let mu11 = sxy - sx * sy / n;
            assert!(mu11 * sign > 0.0);
        }
        assert_eq!(Symbol::from_bit(true), Symbol::One);
        assert!(!Symbol::Zero.bit());
    }
}
