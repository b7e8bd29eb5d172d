//! Positional reading of one capture file, without memory mapping.
//!
//! A regular file is read with `pread` (`FileExt::read_exact_at`) into buffers the caller
//! reuses, so a file that shrinks while it is read gives a short read and a clear
//! [`Error::Changed`], never the SIGBUS a mapping would raise. Its length and modification
//! time are taken at open and compared before every chunk is read. Anything else (a pipe, a
//! FIFO, a `/proc` file that reports length 0) cannot be read at offsets: its first 8 bytes
//! must be the MCAP magic (so `/dev/zero` or a stream of anything else fails at once), then it
//! is copied as the data arrives into an unnamed temporary file (in `TMPDIR`), never into
//! memory, up to [`MAX_STREAM_BYTES`](crate::limits::MAX_STREAM_BYTES), and read from there.
//!
//! A regular file that is one zstd stream (a file-compressed rosbag2 file, `.mcap.zstd` or
//! `.db3.zstd`; told by its first bytes) is decompressed as a stream into an anonymous
//! temporary file in `TMPDIR`, never whole into memory, and read from there; it may grow to
//! [`MAX_SPOOL_BYTES`](crate::limits::MAX_SPOOL_BYTES) but never so far that less than
//! [`SPOOL_RESERVE_BYTES`](crate::limits::SPOOL_RESERVE_BYTES) stay free on that disk. The
//! temporary file is removed when the source is dropped.

use std::fs::File;
use std::io::{Read, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use crate::limits::{MAX_SPOOL_BYTES, MAX_STREAM_BYTES, SPOOL_RESERVE_BYTES};
use crate::mcap_records::MAGIC;
use crate::Error;

/// Reads until `buf` is full or the stream ends; returns the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[derive(Debug)]
enum Data {
    File {
        file: File,
        modified: Option<SystemTime>,
    },
    /// A stream copied to a temporary file, which nobody else changes.
    Spooled(File),
}

/// One capture file open for positional reads.
#[derive(Debug)]
pub(crate) struct FileSource {
    path: PathBuf,
    data: Data,
    len: u64,
    /// The temporary file that holds a decompressed zstd file (removed on drop).
    spool: Option<tempfile::TempPath>,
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
            let mut magic = [0u8; 4];
            if meta.len() >= 4
                && file.read_exact_at(&mut magic, 0).is_ok()
                && crate::message_zstd::is_zstd(&magic)
            {
                return Self::decompressed(path, file, MAX_SPOOL_BYTES);
            }
            return Ok(FileSource {
                path: path.to_path_buf(),
                len: meta.len(),
                data: Data::File {
                    file,
                    modified: meta.modified().ok(),
                },
                spool: None,
            });
        }
        let mut stream = &file;
        let mut head = [0u8; MAGIC.len()];
        let got = read_up_to(&mut stream, &mut head).map_err(io)?;
        if got == MAGIC.len() && head != *MAGIC {
            return Err(Error::NotMcap {
                path: path.to_path_buf(),
            });
        }
        let mut spool = tempfile::tempfile().map_err(|source| Error::Io {
            path: std::env::temp_dir(),
            source,
        })?;
        spool.write_all(&head[..got]).map_err(io)?;
        let rest = std::io::copy(
            &mut stream.take(MAX_STREAM_BYTES + 1 - got as u64),
            &mut spool,
        )
        .map_err(io)?;
        let len = got as u64 + rest;
        if len > MAX_STREAM_BYTES {
            return Err(Error::TooLarge {
                path: path.to_path_buf(),
                what: "capture read from a pipe or special file (save it to a regular file)",
                offset: 0,
                size: len,
                max: MAX_STREAM_BYTES,
            });
        }
        Ok(FileSource {
            path: path.to_path_buf(),
            len,
            data: Data::Spooled(spool),
            spool: None,
        })
    }

    /// Decompresses the zstd stream `file` (named `path`) into a temporary file, within `max`
    /// bytes and the disk's free space, and opens that.
    fn decompressed(path: &Path, file: File, max: u64) -> Result<Self, Error> {
        let tmp = tempfile::Builder::new()
            .prefix(".irbeacon-unzstd-")
            .tempfile()
            .map_err(|source| Error::Io {
                path: std::env::temp_dir(),
                source,
            })?;
        let (out, tmp_path) = tmp.into_parts();
        let tmp_io = |source| Error::Io {
            path: tmp_path.to_path_buf(),
            source,
        };
        let free = rustix::fs::fstatvfs(&out)
            .ok()
            .map(|s| s.f_bavail.saturating_mul(s.f_frsize));
        let limit = free.map_or(max, |f| max.min(f.saturating_sub(SPOOL_RESERVE_BYTES)));
        let bad = |detail: String| Error::CompressedFile {
            path: path.to_path_buf(),
            detail,
        };
        let mut dec = zstd::stream::read::Decoder::new(file)
            .map_err(|e| bad(format!("cannot start zstd: {e}")))?;
        let mut writer = std::io::BufWriter::with_capacity(1 << 20, &out);
        let mut buf = vec![0u8; 1 << 20];
        let mut written = 0u64;
        loop {
            let n = match dec.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(bad(format!(
                        "its zstd stream cannot be decompressed after {written} bytes: {e}"
                    )))
                }
            };
            written += n as u64;
            if written > limit {
                return Err(Error::SpoolLimit {
                    path: path.to_path_buf(),
                    dir: tmp_path.parent().map(Path::to_path_buf).unwrap_or_default(),
                    limit,
                    free,
                });
            }
            writer.write_all(&buf[..n]).map_err(tmp_io)?;
        }
        writer.flush().map_err(tmp_io)?;
        drop(writer);
        let meta = out.metadata().map_err(tmp_io)?;
        Ok(FileSource {
            path: path.to_path_buf(),
            len: written,
            data: Data::File {
                file: out,
                modified: meta.modified().ok(),
            },
            spool: Some(tmp_path),
        })
    }

    /// A regular file that holds the bytes: the file itself, or the temporary file of a
    /// decompressed one; `None` for a stream spooled to an unnamed temporary file.
    pub(crate) fn disk_path(&self) -> Option<&Path> {
        match (&self.spool, &self.data) {
            (Some(tmp), _) => Some(tmp),
            (None, Data::File { .. }) => Some(&self.path),
            (None, Data::Spooled(_)) => None,
        }
    }

    /// Whether the file was a zstd stream, decompressed into a temporary file.
    pub(crate) fn was_compressed(&self) -> bool {
        self.spool.is_some()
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
        let file = match &self.data {
            Data::Spooled(f) | Data::File { file: f, .. } => f,
        };
        file.read_exact_at(buf, offset).map_err(|e| {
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
        })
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

    /// The temporary files of decompressed sources now in the temporary folder.
    fn spool_files() -> usize {
        std::fs::read_dir(std::env::temp_dir())
            .unwrap()
            .flatten()
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with(".irbeacon-unzstd-")
            })
            .count()
    }

    #[test]
    fn a_zstd_file_is_decompressed_to_a_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let data: Vec<u8> = (0..3_000_000u32).map(|i| (i / 7 % 251) as u8).collect();
        let path = dir.path().join("x.mcap.zstd");
        let mut enc = zstd::stream::write::Encoder::new(Vec::new(), 3).unwrap();
        enc.write_all(&data).unwrap();
        let packed = enc.finish().unwrap();
        std::fs::write(&path, &packed).unwrap();
        let src = FileSource::open(&path).unwrap();
        assert!(src.was_compressed());
        assert_eq!((src.path(), src.len()), (path.as_path(), data.len() as u64));
        let tmp = src.disk_path().unwrap().to_path_buf();
        assert!(tmp.is_file() && tmp != path);
        let mut buf = Vec::new();
        assert_eq!(
            src.read_into(2_000_000, 1000, &mut buf).unwrap(),
            &data[2_000_000..2_001_000]
        );
        src.check_unchanged().unwrap();
        drop(src);
        assert!(!tmp.exists(), "the temporary file is removed");
        // Past the limit: an error that names it, and no temporary file left.
        let spooled_before = spool_files();
        match FileSource::decompressed(&path, File::open(&path).unwrap(), 1_000_000) {
            Err(
                e @ Error::SpoolLimit {
                    limit: 1_000_000, ..
                },
            ) => {
                assert!(e.to_string().contains("TMPDIR"), "{e}")
            }
            other => panic!("expected SpoolLimit, got {other:?}"),
        }
        assert_eq!(spool_files(), spooled_before);
        // A cut stream is an error naming the file.
        std::fs::write(&path, &packed[..packed.len() / 2]).unwrap();
        match FileSource::open(&path) {
            Err(e @ Error::CompressedFile { .. }) => {
                assert!(e.to_string().contains("x.mcap.zstd"), "{e}")
            }
            other => panic!("expected CompressedFile, got {other:?}"),
        }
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
            std::thread::spawn(move || {
                let mut bytes = MAGIC.to_vec();
                bytes.extend_from_slice(b"hello fifo");
                std::fs::write(path, bytes).unwrap()
            })
        };
        let src = FileSource::open(&path).unwrap();
        writer.join().unwrap();
        assert_eq!(src.len(), 18);
        let mut buf = Vec::new();
        assert_eq!(src.read_into(14, 4, &mut buf).unwrap(), b"fifo");
        src.check_unchanged().unwrap();
    }

    #[test]
    fn a_stream_of_anything_else_fails_after_its_first_8_bytes() {
        // /dev/zero never ends: only the magic check can stop it.
        let t = std::time::Instant::now();
        let e = FileSource::open(Path::new("/dev/zero")).unwrap_err();
        assert!(matches!(e, Error::NotMcap { .. }), "{e}");
        assert!(t.elapsed().as_secs() < 5);
        // A short stream is read as it is (the indexer reports it).
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fifo");
        if !std::process::Command::new("mkfifo")
            .arg(&path)
            .status()
            .is_ok_and(|s| s.success())
        {
            return;
        }
        let writer = {
            let path = path.clone();
            std::thread::spawn(move || std::fs::write(path, b"\x89MC").unwrap())
        };
        let src = FileSource::open(&path).unwrap();
        writer.join().unwrap();
        assert_eq!(src.len(), 3);
    }
}
