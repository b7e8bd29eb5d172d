//! The persistent configuration and its store record (magic, layout version, CRC-16).

use beacon_core::Id;
use beacon_proto::{crc16, Error as ProtoError, Field, StoreStatus};

/// Shortest allowed bit period: 10 ms (a 100 Hz camera sees each bit at least once).
pub const MIN_BIT_PERIOD_US: u32 = 10_000;
/// Longest allowed bit period: 1 s.
pub const MAX_BIT_PERIOD_US: u32 = 1_000_000;
/// Default bit period: 70 ms (`contracts.md` section 2).
pub const DEFAULT_BIT_PERIOD_US: u32 = 70_000;
/// Size of the store record.
pub const RECORD_LEN: usize = 16;
const MAGIC: [u8; 4] = *b"IRBC";
const LAYOUT: u8 = 1;

/// What a beacon shows and how, as saved in its store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Config {
    /// Identifier (12 bits, aperiodic).
    pub id: Id,
    /// Microseconds per bit, within [`MIN_BIT_PERIOD_US`]`..=`[`MAX_BIT_PERIOD_US`].
    pub bit_period_us: u32,
    /// Brightness in percent (0..=100).
    pub brightness: u8,
}

impl Config {
    /// The safe defaults used when the store is blank or corrupt: the first identifier of the
    /// paper's deployment, 70 ms a bit, full brightness.
    pub fn defaults() -> Config {
        Config {
            id: default_id(),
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

    /// The store record: magic `IRBC`, layout, id length and word, period, brightness, CRC.
    pub fn to_record(&self) -> [u8; RECORD_LEN] {
        let mut r = [0u8; RECORD_LEN];
        r[0..4].copy_from_slice(&MAGIC);
        r[4] = LAYOUT;
        r[5] = self.id.len();
        r[6..8].copy_from_slice(&self.id.word().to_le_bytes());
        r[8..12].copy_from_slice(&self.bit_period_us.to_le_bytes());
        r[12] = self.brightness;
        r[13] = 0;
        let crc = crc16(&r[..14]);
        r[14..16].copy_from_slice(&crc.to_le_bytes());
        r
    }

    /// CRC-16 of the record (what `GetInfo` reports as the configuration CRC).
    pub fn crc(&self) -> u16 {
        let r = self.to_record();
        u16::from_le_bytes([r[14], r[15]])
    }

    /// Reads a record: a blank (erased, all `0xFF`, or all zero) store is
    /// [`StoreStatus::Blank`]; a bad magic, layout, CRC or value is [`StoreStatus::Corrupt`].
    pub fn from_record(r: &[u8; RECORD_LEN]) -> Result<Config, StoreStatus> {
        if r.iter().all(|&b| b == 0xFF) || r.iter().all(|&b| b == 0) {
            return Err(StoreStatus::Blank);
        }
        if r[0..4] != MAGIC || r[4] != LAYOUT {
            return Err(StoreStatus::Corrupt);
        }
        if crc16(&r[..14]) != u16::from_le_bytes([r[14], r[15]]) {
            return Err(StoreStatus::Corrupt);
        }
        let id = Id::new(u16::from_le_bytes([r[6], r[7]]), r[5])
            .ok()
            .filter(|id| id.len() == beacon_core::DEFAULT_BITS)
            .ok_or(StoreStatus::Corrupt)?;
        let bit_period_us =
            Config::check_bit_period(u32::from_le_bytes([r[8], r[9], r[10], r[11]]))
                .map_err(|_| StoreStatus::Corrupt)?;
        let brightness = Config::check_brightness(r[12]).map_err(|_| StoreStatus::Corrupt)?;
        Ok(Config {
            id,
            bit_period_us,
            brightness,
        })
    }
}

/// `000100110010`, the first identifier of the paper's deployment (`PAPER_IDS[0]`).
fn default_id() -> Id {
    match Id::new(0b0001_0011_0010, 12) {
        Ok(id) => id,
        // The word is a constant aperiodic 12-bit identifier (tested below), so this arm is
        // never taken; it is the crate's only panic site.
        Err(_) => unreachable!("default identifier is valid"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_core::PAPER_IDS;

    // The default configuration's record, written out by hand.
    static DEFAULT_RECORD_HEAD: [u8; 14] = [
        b'I', b'R', b'B', b'C', 1, 12, 0x32, 0x01, 0x70, 0x11, 0x01, 0x00, 100, 0,
    ];

    #[test]
    fn record_layout_and_round_trip() {
        let c = Config::defaults();
        assert_eq!(std::format!("{}", c.id), PAPER_IDS[0]);
        let r = c.to_record();
        assert_eq!(r[..14], DEFAULT_RECORD_HEAD);
        assert_eq!(Config::from_record(&r), Ok(c));
        assert_eq!(c.crc(), crc16(&DEFAULT_RECORD_HEAD));
    }

    #[test]
    fn blank_and_corrupt_records() {
        assert_eq!(
            Config::from_record(&[0xFF; RECORD_LEN]),
            Err(StoreStatus::Blank)
        );
        assert_eq!(
            Config::from_record(&[0; RECORD_LEN]),
            Err(StoreStatus::Blank)
        );
        let good = Config::defaults().to_record();
        for i in 0..RECORD_LEN {
            let mut r = good;
            r[i] ^= 0x04;
            assert_eq!(
                Config::from_record(&r),
                Err(StoreStatus::Corrupt),
                "byte {i}"
            );
        }
        // Valid CRC over an out-of-range period is still corrupt.
        let mut c = Config::defaults();
        c.bit_period_us = 5;
        assert_eq!(
            Config::from_record(&c.to_record()),
            Err(StoreStatus::Corrupt)
        );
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
