//! Where the configuration record lives: a trait over flash, and an in-memory store.

use crate::config::RECORD_LEN;
use crate::Error;

/// A place that keeps one configuration record across resets (the last flash sector on the
/// board, memory or a file on the host).
pub trait ConfigStore {
    /// Reads the record into `buf` (an erased store reads as `0xFF` bytes).
    fn load(&mut self, buf: &mut [u8; RECORD_LEN]) -> Result<(), Error>;
    /// Replaces the record.
    fn save(&mut self, record: &[u8; RECORD_LEN]) -> Result<(), Error>;
}

/// A store in memory: starts erased, counts writes, and can be told to fail.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RamStore {
    /// The stored bytes.
    pub record: [u8; RECORD_LEN],
    /// Number of successful saves (flash wear).
    pub writes: u32,
    /// When set, every save fails with [`Error::Store`].
    pub fail_writes: bool,
}

impl Default for RamStore {
    fn default() -> Self {
        RamStore::erased()
    }
}

impl RamStore {
    /// An erased store (all `0xFF`).
    pub const fn erased() -> Self {
        RamStore {
            record: [0xFF; RECORD_LEN],
            writes: 0,
            fail_writes: false,
        }
    }
}

impl ConfigStore for RamStore {
    fn load(&mut self, buf: &mut [u8; RECORD_LEN]) -> Result<(), Error> {
        *buf = self.record;
        Ok(())
    }

    fn save(&mut self, record: &[u8; RECORD_LEN]) -> Result<(), Error> {
        if self.fail_writes {
            return Err(Error::Store);
        }
        self.record = *record;
        self.writes += 1;
        Ok(())
    }
}
