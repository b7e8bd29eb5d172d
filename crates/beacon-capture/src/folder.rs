//! Captures stored as a folder of PNG/PGM frames (raw frame dumps).
//!
//! Frames are the folder's `.png`, `.pgm` and `.pnm` files (any letter case; other files and
//! sub-folders are ignored), 8-bit grey (16-bit grey is scaled as [`crate::Mono16Scale`]
//! says), all of one size. A file that cannot be used (undecodable, another size or colour
//! type, a header that claims more pixels than [`crate::limits`] allow or than the file's bytes
//! can hold) is a recoverable [`Error::FrameFile`]: the next frame follows. Their times come
//! from:
//! - `fps` ([`OpenOptions::fps`]): frame `i` of the files in natural name order (`f2` before
//!   `f10`) is at `round(i * 1e9 / fps)` ns;
//! - otherwise the file names: a stem of digits only is the time in nanoseconds
//!   (`1700000000010000000.png`), a stem `digits.digits` is seconds with up to 9 decimals
//!   (`1700000000.01.pgm`). Frames are ordered by that time; any other name is an error.

use std::path::{Path, PathBuf};

use image::{ColorType, ImageDecoder};

use super::{Frame, FrameSource, OpenOptions};
use crate::bag::natural_cmp;
use crate::limits::check_size;
use crate::pixels::{decode_limits, max_png_pixel_bytes};
use crate::{Error, FrameHeader, Mono16Scale, PixelEncoding, TimeOrder};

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

/// A frame file's decoder, its size and colour type, checked against the limits and the
/// file's length before any pixel is decoded; the error says what is wrong.
fn decoder(path: &Path) -> Result<(impl ImageDecoder, u32, u32, ColorType), String> {
    let file_len = std::fs::metadata(path)
        .map_err(|e| format!("cannot read: {e}"))?
        .len();
    let mut reader = image::ImageReader::open(path).map_err(|e| format!("cannot read: {e}"))?;
    reader.limits(decode_limits());
    let dec = reader
        .into_decoder()
        .map_err(|e| format!("cannot decode: {e}"))?;
    let (width, height) = dec.dimensions();
    let color = dec.color_type();
    check_size(width, height)?;
    let bytes = u64::from(width) * u64::from(height) * u64::from(color.bytes_per_pixel());
    // Deflate cannot compress better than about 1032:1 and raw PNM stores every pixel.
    if bytes > max_png_pixel_bytes(file_len) {
        return Err(format!(
            "the header claims {width}x{height} ({bytes} bytes of pixels) but the file has only \
             {file_len} bytes"
        ));
    }
    if !matches!(color, ColorType::L8 | ColorType::L16) {
        return Err(format!(
            "frame is {color:?} ({width}x{height}), not 8-bit grey (L8) or 16-bit grey (L16)"
        ));
    }
    Ok((dec, width, height, color))
}

fn encoding_of(path: &Path) -> PixelEncoding {
    let png = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if png {
        PixelEncoding::Png
    } else {
        PixelEncoding::Pnm
    }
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
        // The folder's size is the first usable frame's; with none usable, the first file's
        // problem is the error.
        let (width, height) = files
            .iter()
            .find_map(|(p, _)| decoder(p).ok().map(|(_, w, h, _)| (w, h)))
            .ok_or_else(|| {
                let detail = decoder(&files[0].0).err().unwrap_or_default();
                Error::FrameFile {
                    path: files[0].0.clone(),
                    index: 0,
                    t_ns: files[0].1,
                    detail: format!("{detail} (no frame of the folder is usable)"),
                }
            })?;
        Ok(FolderCapture {
            path: dir.to_path_buf(),
            files,
            width,
            height,
        })
    }

    /// The frames in time order, decoded one at a time into a reused buffer.
    pub fn frames(&self) -> FolderFrames<'_> {
        self.frames_from(0)
    }

    /// The frames from frame `start` on (indices as in [`FolderCapture::frames`]).
    pub fn frames_from(&self, start: usize) -> FolderFrames<'_> {
        FolderFrames {
            cap: self,
            next: start,
            buf: Vec::new(),
            raw: Vec::new(),
            scale: Mono16Scale::default(),
            order: TimeOrder::default(),
        }
    }

    /// The frames' headers in time order: each file's header is read, no pixel decoded.
    pub fn frame_headers(&self) -> FolderHeaders<'_> {
        FolderHeaders { cap: self, next: 0 }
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
    raw: Vec<u8>,
    scale: Mono16Scale,
    order: TimeOrder,
}

impl FolderCapture {
    /// Checks frame file `index` and returns its decoder, or what is wrong with it.
    fn usable(&self, index: usize) -> Result<(impl ImageDecoder, ColorType), String> {
        let (path, _) = &self.files[index];
        let (dec, width, height, color) = decoder(path)?;
        if (width, height) != (self.width, self.height) {
            return Err(format!(
                "frame is {width}x{height}, the folder's first frame is {}x{}",
                self.width, self.height
            ));
        }
        Ok((dec, color))
    }

    fn frame_error(&self, index: usize, detail: String) -> Error {
        let (path, t_ns) = &self.files[index];
        Error::FrameFile {
            path: path.clone(),
            index,
            t_ns: *t_ns,
            detail,
        }
    }
}

impl FolderFrames<'_> {
    /// Backwards and repeated frame times among the frames yielded so far (never, for a
    /// folder: its frames are sorted by time and times are distinct).
    pub fn time_order(&self) -> TimeOrder {
        self.order
    }

    fn load(&mut self, index: usize) -> Result<(), String> {
        let (dec, color) = self.cap.usable(index)?;
        let (w, h) = (self.cap.width, self.cap.height);
        let px = w as usize * h as usize;
        let decode_err = |e: image::ImageError| format!("cannot decode: {e}");
        if color == ColorType::L16 {
            if self.raw.len() < 2 * px {
                self.raw.resize(2 * px, 0);
            }
            dec.read_image(&mut self.raw[..2 * px])
                .map_err(decode_err)?;
            let big = cfg!(target_endian = "big");
            self.scale
                .convert(&self.raw[..2 * px], w, h, 2 * w, big, &mut self.buf);
        } else {
            if self.buf.len() < px {
                self.buf.resize(px, 0);
            }
            dec.read_image(&mut self.buf[..px]).map_err(decode_err)?;
        }
        Ok(())
    }
}

impl FrameSource for FolderFrames<'_> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        if self.next >= self.cap.files.len() {
            return None;
        }
        let index = self.next;
        self.next += 1;
        if let Err(detail) = self.load(index) {
            return Some(Err(self.cap.frame_error(index, detail)));
        }
        let (w, h) = (self.cap.width, self.cap.height);
        let t = self.cap.files[index].1;
        self.order.see(t);
        Some(Frame::new_checked(
            index,
            t,
            w,
            h,
            w,
            &self.buf[..w as usize * h as usize],
        ))
    }

    fn len_hint(&self) -> Option<usize> {
        Some(self.cap.files.len())
    }
}

/// The frame headers of a [`FolderCapture`] ([`FolderCapture::frame_headers`]).
#[derive(Debug)]
pub struct FolderHeaders<'a> {
    cap: &'a FolderCapture,
    next: usize,
}

impl Iterator for FolderHeaders<'_> {
    type Item = Result<FrameHeader, Error>;

    fn next(&mut self) -> Option<Self::Item> {
        let index = self.next;
        let (path, t_ns) = self.cap.files.get(index)?;
        self.next += 1;
        Some(match self.cap.usable(index) {
            Ok(_) => Ok(FrameHeader {
                index,
                t_ns: *t_ns,
                log_time_ns: *t_ns,
                width: self.cap.width,
                height: self.cap.height,
                step: self.cap.width,
                encoding: encoding_of(path),
            }),
            Err(detail) => Err(self.cap.frame_error(index, detail)),
        })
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
