//! Positional reading of one capture file, without memory mapping.
//!
//! A regular file is read with `pread` (`FileExt::read_exact_at`) into buffers the caller
//! reuses, so a file that shrinks while it is read gives a short read and a clear
//! [`Error::Changed`], never the SIGBUS a mapping would raise. Its length and modification
//! time are taken at open and compared before every chunk is read. Anything else (a pipe, a
//! FIFO, a `/proc` file that reports length 0) cannot be read at offsets: it is read into
//! memory as the data arrives, up to [`MAX_STREAM_BYTES`](crate::limits::MAX_STREAM_BYTES).

use std::fs::File;
use std::io::Read;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use crate::limits::MAX_STREAM_BYTES;
use crate::Error;

#[derive(Debug)]
enum Data {
    File {
        file: File,
        modified: Option<SystemTime>,
    },
    Memory(Vec<u8>),
}

/// One capture file open for positional reads.
#[derive(Debug)]
pub(crate) struct FileSource {
    path: PathBuf,
    data: Data,
    len: u64,
}

impl FileSource {
    /// Opens `path`: a non-empty regular file for positional reads, anything else read whole.
    pub(crate) fn open(path: &Path) -> Result<Self, Error> {
        let io = |source| Error::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let meta = file.metadata().map_err(io)?;
        if meta.is_file() && meta.len() > 0 {
            return Ok(FileSource {
                path: path.to_path_buf(),
                len: meta.len(),
                data: Data::File {
                    file,
                    modified: meta.modified().ok(),
                },
            });
        }
        let mut bytes = Vec::new();
        (&file)
            .take(MAX_STREAM_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(io)?;
        if bytes.len() as u64 > MAX_STREAM_BYTES {
            return Err(Error::TooLarge {
                path: path.to_path_buf(),
                what: "capture read from a pipe or special file (save it to a regular file)",
                offset: 0,
                size: bytes.len() as u64,
                max: MAX_STREAM_BYTES,
            });
        }
        Ok(FileSource {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
            data: Data::Memory(bytes),
        })
    }

    /// The file.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Its length at open.
    pub(crate) fn len(&self) -> u64 {
        self.len
    }

    /// Fills `buf` from `offset`; the range must lie within [`FileSource::len`] (the caller
    /// checks it against the sizes in the file), so a short read means the file changed.
    pub(crate) fn read_at(&self, offset: u64, buf: &mut [u8]) -> Result<(), Error> {
        let end = offset.checked_add(buf.len() as u64);
        if end.is_none_or(|e| e > self.len) {
            return Err(Error::Malformed {
                path: self.path.clone(),
                what: "record",
                offset,
                detail: format!(
                    "{} bytes at byte {offset} run past the end of the file ({} bytes)",
                    buf.len(),
                    self.len
                ),
            });
        }
        match &self.data {
            Data::Memory(bytes) => {
                let at = offset as usize;
                buf.copy_from_slice(&bytes[at..at + buf.len()]);
                Ok(())
            }
            Data::File { file, .. } => file.read_exact_at(buf, offset).map_err(|e| {
                if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    self.changed(format!(
                        "it ended before byte {} although it had {} bytes when opened",
                        offset + buf.len() as u64,
                        self.len
                    ))
                } else {
                    Error::Io {
                        path: self.path.clone(),
                        source: e,
                    }
                }
            }),
        }
    }

    /// Reads `len` bytes from `offset` into the front of `buf` and returns them. `buf` only
    /// grows (to at most `len`, which the caller has checked against the file's length), so a
    /// reused buffer allocates nothing in steady state.
    pub(crate) fn read_into<'b>(
        &self,
        offset: u64,
        len: usize,
        buf: &'b mut Vec<u8>,
    ) -> Result<&'b [u8], Error> {
        if offset.checked_add(len as u64).is_none_or(|e| e > self.len) {
            return Err(Error::Malformed {
                path: self.path.clone(),
                what: "record",
                offset,
                detail: format!(
                    "{len} bytes at byte {offset} run past the end of the file ({} bytes)",
                    self.len
                ),
            });
        }
        if buf.len() < len {
            buf.resize(len, 0);
        }
        self.read_at(offset, &mut buf[..len])?;
        Ok(&buf[..len])
    }

    /// An error unless the file still has the length and modification time it had at open.
    pub(crate) fn check_unchanged(&self) -> Result<(), Error> {
        let Data::File { file, modified } = &self.data else {
            return Ok(());
        };
        let meta = file.metadata().map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })?;
        if meta.len() != self.len {
            return Err(self.changed(format!(
                "it had {} bytes when opened and has {} now",
                self.len,
                meta.len()
            )));
        }
        if meta.modified().ok() != *modified {
            return Err(self.changed("it was modified after it was opened".into()));
        }
        Ok(())
    }

    fn changed(&self, detail: String) -> Error {
        Error::Changed {
            path: self.path.clone(),
            detail,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shrinking_file_is_an_error_not_a_signal() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.bin");
        std::fs::write(&path, vec![7u8; 10_000]).unwrap();
        let src = FileSource::open(&path).unwrap();
        let mut buf = Vec::new();
        assert_eq!(src.read_into(9_000, 1_000, &mut buf).unwrap(), &[7u8; 1000]);
        src.check_unchanged().unwrap();
        std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .unwrap()
            .set_len(5_000)
            .unwrap();
        assert!(matches!(src.check_unchanged(), Err(Error::Changed { .. })));
        match src.read_into(9_000, 1_000, &mut buf) {
            Err(Error::Changed { detail, .. }) => assert!(detail.contains("10000"), "{detail}"),
            other => panic!("expected Changed, got {other:?}"),
        }
        assert!(matches!(
            src.read_into(9_500, 1_000, &mut buf),
            Err(Error::Malformed { .. })
        ));
    }

    #[test]
    fn a_fifo_is_read_without_offsets() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fifo");
        let made = std::process::Command::new("mkfifo").arg(&path).status();
        if !made.is_ok_and(|s| s.success()) {
            eprintln!("SKIP: mkfifo is not available");
            return;
        }
        let writer = {
            let path = path.clone();
            std::thread::spawn(move || std::fs::write(path, b"hello fifo").unwrap())
        };
        let src = FileSource::open(&path).unwrap();
        writer.join().unwrap();
        assert_eq!(src.len(), 10);
        let mut buf = Vec::new();
        assert_eq!(src.read_into(6, 4, &mut buf).unwrap(), b"fifo");
        src.check_unchanged().unwrap();
    }
}
