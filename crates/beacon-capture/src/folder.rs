//! Captures stored as a folder of PNG/PGM frames (raw frame dumps).
//!
//! Frames are the folder's `.png`, `.pgm` and `.pnm` files (any letter case; other files and
//! sub-folders are ignored), 8-bit grey, all of one size. Their times come from:
//! - `fps` ([`OpenOptions::fps`]): frame `i` of the files in natural name order (`f2` before
//!   `f10`) is at `round(i * 1e9 / fps)` ns;
//! - otherwise the file names: a stem of digits only is the time in nanoseconds
//!   (`1700000000010000000.png`), a stem `digits.digits` is seconds with up to 9 decimals
//!   (`1700000000.01.pgm`). Frames are ordered by that time; any other name is an error.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use image::ImageDecoder;

use super::{Frame, FrameSource, OpenOptions};
use crate::Error;

/// A folder of frame images with their times.
#[derive(Debug, Clone)]
pub struct FolderCapture {
    path: PathBuf,
    files: Vec<(PathBuf, u64)>,
    width: u32,
    height: u32,
}

fn is_frame_file(p: &Path) -> bool {
    p.is_file()
        && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
            ["png", "pgm", "pnm"]
                .iter()
                .any(|x| e.eq_ignore_ascii_case(x))
        })
}

/// A time in ns from a file stem, per the module rule.
fn stem_time(stem: &str) -> Option<u64> {
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    match stem.split_once('.') {
        None if digits(stem) => stem.parse().ok(),
        Some((sec, frac)) if digits(sec) && digits(frac) && frac.len() <= 9 => {
            let sec: u64 = sec.parse().ok()?;
            let frac: u64 = format!("{frac:0<9}").parse().ok()?;
            sec.checked_mul(1_000_000_000)?.checked_add(frac)
        }
        _ => None,
    }
}

/// Orders names with digit runs compared as numbers (`f2` < `f10`).
fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let run = |s: &[u8]| s.iter().take_while(|c| c.is_ascii_digit()).count();
                let (na, nb) = (run(a), run(b));
                let (da, db) = (&a[..na], &b[..nb]);
                let strip = |d: &'_ [u8]| -> usize { d.iter().take_while(|&&c| c == b'0').count() };
                let (ta, tb) = (&da[strip(da)..], &db[strip(db)..]);
                let ord = ta
                    .len()
                    .cmp(&tb.len())
                    .then_with(|| ta.cmp(tb))
                    .then(na.cmp(&nb));
                if ord != Ordering::Equal {
                    return ord;
                }
                a = &a[na..];
                b = &b[nb..];
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                a = &a[1..];
                b = &b[1..];
            }
        }
    }
}

fn decoder(path: &Path) -> Result<impl ImageDecoder, Error> {
    let image_err = |source| Error::Image {
        path: path.to_path_buf(),
        source,
    };
    image::ImageReader::open(path)
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?
        .into_decoder()
        .map_err(image_err)
}

impl FolderCapture {
    /// Lists the frames of `dir` and their times (see the module documentation for the rule)
    /// and reads the first frame's size.
    pub fn open(dir: &Path, opts: &OpenOptions) -> Result<Self, Error> {
        let io = |source| Error::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut names: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .map(|e| e.map(|e| e.path()))
            .collect::<Result<_, _>>()
            .map_err(io)?;
        names.retain(|p| is_frame_file(p));
        if names.is_empty() {
            return Err(Error::EmptyFolder {
                path: dir.to_path_buf(),
            });
        }
        let name = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        let files: Vec<(PathBuf, u64)> = match opts.fps {
            Some(fps) => {
                if !(fps.is_finite() && fps > 0.0) {
                    return Err(Error::BadFps { fps });
                }
                names.sort_by(|a, b| natural_cmp(&name(a), &name(b)));
                names
                    .into_iter()
                    .enumerate()
                    .map(|(i, p)| (p, (i as f64 * 1e9 / fps).round() as u64))
                    .collect()
            }
            None => {
                let mut timed = names
                    .into_iter()
                    .map(|p| {
                        let t = p.file_stem().and_then(|s| s.to_str()).and_then(stem_time);
                        match t {
                            Some(t) => Ok((p, t)),
                            None => Err(Error::NoTimestamp { path: p }),
                        }
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                timed.sort_by_key(|(_, t)| *t);
                if let Some(w) = timed.windows(2).find(|w| w[0].1 == w[1].1) {
                    return Err(Error::DuplicateTimestamp {
                        path: w[1].0.clone(),
                        other: w[0].0.clone(),
                        t_ns: w[1].1,
                    });
                }
                timed
            }
        };
        let (width, height) = decoder(&files[0].0)?.dimensions();
        Ok(FolderCapture {
            path: dir.to_path_buf(),
            files,
            width,
            height,
        })
    }

    /// The frames in time order, decoded one at a time into a reused buffer.
    pub fn frames(&self) -> FolderFrames<'_> {
        FolderFrames {
            cap: self,
            next: 0,
            buf: Vec::new(),
            failed: false,
        }
    }

    /// The number of frame files.
    pub fn frame_count(&self) -> usize {
        self.files.len()
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The frame files with their times, in time order.
    pub fn files(&self) -> &[(PathBuf, u64)] {
        &self.files
    }

    /// Width and height of the first frame (every frame must match).
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

/// The frames of a [`FolderCapture`].
#[derive(Debug)]
pub struct FolderFrames<'a> {
    cap: &'a FolderCapture,
    next: usize,
    buf: Vec<u8>,
    failed: bool,
}

impl FolderFrames<'_> {
    fn load(&mut self, index: usize) -> Result<(), Error> {
        let (path, _) = &self.cap.files[index];
        let dec = decoder(path)?;
        let (width, height) = dec.dimensions();
        let color = dec.color_type();
        if color != image::ColorType::L8 {
            return Err(Error::NotGray8 {
                path: path.clone(),
                color: format!("{color:?}"),
                width,
                height,
            });
        }
        if (width, height) != (self.cap.width, self.cap.height) {
            return Err(Error::FrameSizeMismatch {
                path: path.clone(),
                width,
                height,
                first_width: self.cap.width,
                first_height: self.cap.height,
            });
        }
        self.buf.resize(width as usize * height as usize, 0);
        dec.read_image(&mut self.buf)
            .map_err(|source| Error::Image {
                path: path.clone(),
                source,
            })
    }
}

impl FrameSource for FolderFrames<'_> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        if self.failed || self.next >= self.cap.files.len() {
            return None;
        }
        let index = self.next;
        self.next += 1;
        if let Err(e) = self.load(index) {
            self.failed = true;
            return Some(Err(e));
        }
        let (w, h) = (self.cap.width, self.cap.height);
        Some(Frame::new_checked(
            index,
            self.cap.files[index].1,
            w,
            h,
            w,
            &self.buf,
        ))
    }

    fn len_hint(&self) -> Option<usize> {
        Some(self.cap.files.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_name_times() {
        assert_eq!(
            stem_time("1700000000010000000"),
            Some(1_700_000_000_010_000_000)
        );
        assert_eq!(stem_time("1700000000.01"), Some(1_700_000_000_010_000_000));
        assert_eq!(stem_time("12.000000001"), Some(12_000_000_001));
        assert_eq!(stem_time("1.0000000001"), None); // more than ns resolution
        assert_eq!(stem_time("frame_01"), None);
        assert_eq!(stem_time("1.2.3"), None);
        assert_eq!(stem_time(""), None);
        assert_eq!(stem_time("99999999999999999999"), None); // overflows u64
    }

    #[test]
    fn natural_order() {
        let mut v = vec!["f10.png", "f2.png", "f1.png", "f02.png", "e9.png"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["e9.png", "f1.png", "f2.png", "f02.png", "f10.png"]);
    }
}
