//! The persistent configuration: identifier (or none), bit period, brightness, their bounds
//! and their byte layout inside a store record.

use beacon_core::Id;
use beacon_proto::{crc16, Error as ProtoError, Field};

/// Shortest allowed bit period: 10 ms (a 100 Hz camera sees each bit at least once).
pub const MIN_BIT_PERIOD_US: u32 = 10_000;
/// Longest allowed bit period: 1 s.
pub const MAX_BIT_PERIOD_US: u32 = 1_000_000;
/// Default bit period: 70 ms (`contracts.md` section 2).
pub const DEFAULT_BIT_PERIOD_US: u32 = 70_000;
/// Size of the configuration's bytes inside a store record.
pub const CONFIG_LEN: usize = 12;

/// What a beacon shows and how, as saved in its store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Config {
    /// Identifier (12 bits, aperiodic), or `None` for a beacon that has none: it then shows
    /// the unconfigured pattern (`beacon_core::unconfigured_symbol_at`), never an identifier.
    pub id: Option<Id>,
    /// Microseconds per bit, within [`MIN_BIT_PERIOD_US`]`..=`[`MAX_BIT_PERIOD_US`].
    pub bit_period_us: u32,
    /// Brightness in percent (0..=100).
    pub brightness: u8,
}

impl Default for Config {
    fn default() -> Self {
        Config::unconfigured()
    }
}

impl Config {
    /// What a beacon uses when its store holds no valid configuration: no identifier (the
    /// unconfigured pattern), 70 ms a bit, full brightness. A blank or corrupt store must
    /// never make a beacon show a deployment identifier.
    pub const fn unconfigured() -> Config {
        Config {
            id: None,
            bit_period_us: DEFAULT_BIT_PERIOD_US,
            brightness: 100,
        }
    }

    /// Checks a bit period against the bounds.
    pub fn check_bit_period(us: u32) -> Result<u32, ProtoError> {
        if (MIN_BIT_PERIOD_US..=MAX_BIT_PERIOD_US).contains(&us) {
            Ok(us)
        } else {
            Err(ProtoError::OutOfRange {
                field: Field::BitPeriod,
                value: us,
                min: MIN_BIT_PERIOD_US,
                max: MAX_BIT_PERIOD_US,
            })
        }
    }

    /// Checks a brightness against `0..=100`.
    pub fn check_brightness(percent: u8) -> Result<u8, ProtoError> {
        if percent <= 100 {
            Ok(percent)
        } else {
            Err(ProtoError::OutOfRange {
                field: Field::Brightness,
                value: u32::from(percent),
                min: 0,
                max: 100,
            })
        }
    }

    /// The configuration's bytes: id length (0 = none), id word, period, brightness,
    /// three reserved zero bytes. Little-endian.
    pub fn to_bytes(&self) -> [u8; CONFIG_LEN] {
        let mut r = [0u8; CONFIG_LEN];
        let (len, word) = self.id.map_or((0, 0), |id| (id.len(), id.word()));
        r[0] = len;
        r[1..3].copy_from_slice(&word.to_le_bytes());
        r[3..7].copy_from_slice(&self.bit_period_us.to_le_bytes());
        r[7] = self.brightness;
        r
    }

    /// Reads [`to_bytes`](Self::to_bytes) back, checking every value (`None` when any is not
    /// one a beacon could have saved).
    pub fn from_bytes(r: &[u8; CONFIG_LEN]) -> Option<Config> {
        let word = u16::from_le_bytes([r[1], r[2]]);
        let id = match r[0] {
            0 if word == 0 => None,
            len if len == beacon_core::DEFAULT_BITS => Some(Id::new(word, len).ok()?),
            _ => return None,
        };
        if r[8..] != [0; 4] {
            return None;
        }
        let bit_period_us =
            Config::check_bit_period(u32::from_le_bytes([r[3], r[4], r[5], r[6]])).ok()?;
        let brightness = Config::check_brightness(r[7]).ok()?;
        Some(Config {
            id,
            bit_period_us,
            brightness,
        })
    }

    /// CRC-16 of the configuration's bytes (what `GetInfo` reports as the configuration
    /// CRC, so a host can compare two beacons or check a save).
    pub fn crc(&self) -> u16 {
        crc16(&self.to_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // 000101010100, 50 ms, 40 %, written out by hand.
    static CONFIG_BYTES: [u8; CONFIG_LEN] =
        [12, 0x54, 0x01, 0x50, 0xC3, 0x00, 0x00, 40, 0, 0, 0, 0];

    #[test]
    fn layout_and_round_trip() {
        let c = Config {
            id: Some(Id::parse("000101010100").unwrap()),
            bit_period_us: 50_000,
            brightness: 40,
        };
        assert_eq!(c.to_bytes(), CONFIG_BYTES);
        assert_eq!(Config::from_bytes(&CONFIG_BYTES), Some(c));
        assert_eq!(c.crc(), crc16(&CONFIG_BYTES));
        let u = Config::unconfigured();
        assert_eq!(u.id, None);
        assert_eq!(u.to_bytes()[..3], [0, 0, 0]);
        assert_eq!(Config::from_bytes(&u.to_bytes()), Some(u));
        assert_ne!(u.crc(), c.crc());
    }

    #[test]
    fn impossible_values_are_rejected() {
        let mut bad = CONFIG_BYTES;
        bad[0] = 8; // an 8-bit id is no beacon id
        assert_eq!(Config::from_bytes(&bad), None);
        let mut bad = CONFIG_BYTES;
        bad[1] = 0x55;
        bad[2] = 0x05; // 010101010101 is periodic
        assert_eq!(Config::from_bytes(&bad), None);
        let mut bad = CONFIG_BYTES;
        bad[0] = 0; // "no id" with a word
        assert_eq!(Config::from_bytes(&bad), None);
        let mut bad = CONFIG_BYTES;
        bad[3..7].copy_from_slice(&5u32.to_le_bytes());
        assert_eq!(Config::from_bytes(&bad), None);
        let mut bad = CONFIG_BYTES;
        bad[7] = 101;
        assert_eq!(Config::from_bytes(&bad), None);
        let mut bad = CONFIG_BYTES;
        bad[11] = 1;
        assert_eq!(Config::from_bytes(&bad), None);
    }

    #[test]
    fn bounds() {
        assert!(Config::check_bit_period(MIN_BIT_PERIOD_US).is_ok());
        assert!(Config::check_bit_period(MAX_BIT_PERIOD_US).is_ok());
        assert!(Config::check_bit_period(MIN_BIT_PERIOD_US - 1).is_err());
        assert!(Config::check_bit_period(MAX_BIT_PERIOD_US + 1).is_err());
        assert!(Config::check_brightness(100).is_ok());
        assert!(Config::check_brightness(101).is_err());
    }
}
