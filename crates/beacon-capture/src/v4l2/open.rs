//! Opening a V4L2 device: what the path is, the device's capabilities, the pixel format, size
//! and rate negotiated, streaming started.

use std::io;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};

use linuxvideo::format::{Format, PixFormat, PixelFormat};
use linuxvideo::{BufType, CapabilityFlags, Device, Fract, VideoCaptureDevice};

use super::frames::DeviceFrames;
use super::ioctl::{self, MmapStream};
use super::{choose_format, fourcc_text, Geometry, Notes, Pixels, Request, BUFFERS};
use crate::Error;

impl DeviceFrames {
    /// Opens `path`, negotiates the format and rate, starts streaming, and tells `notes` what
    /// the driver granted (and where it granted other than `req` asked).
    pub fn open(path: &Path, req: &Request, mut notes: Notes) -> Result<DeviceFrames, Error> {
        let dev = open_device(path)?;
        check_capabilities(path, &dev)?;
        let (cap, geometry) = set_format(path, dev, req, &mut notes)?;
        let rate = match req.fps {
            Some(fps) => set_rate(path, &cap, fps, &mut notes)?,
            None => "the driver's current rate".into(),
        };
        let card = match ioctl::names(std::os::fd::AsFd::as_fd(&cap)) {
            Ok((driver, card)) => format!(" ({card}, driver {driver})"),
            Err(_) => String::new(),
        };
        let stream = MmapStream::start(cap, BUFFERS)
            .map_err(|e| busy_or(path, e, "cannot start streaming"))?;
        let Geometry {
            pixels,
            width,
            height,
            bytes_per_line,
        } = geometry;
        notes(&format!(
            "{}{card}: {width}x{height} {} (row stride {bytes_per_line}) at {rate}, {} mmap \
             buffers",
            path.display(),
            fourcc_text(pixels.fourcc()),
            stream.buffers()
        ));
        Ok(DeviceFrames::new(path, stream, geometry).with_notes(notes))
    }
}

fn unusable(path: &Path, detail: impl Into<String>) -> Error {
    Error::DeviceUnusable {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

/// Refuses a device that is no single-planar streaming video capture device.
fn check_capabilities(path: &Path, dev: &Device) -> Result<(), Error> {
    let caps = dev
        .capabilities()
        .map_err(|cause| Error::DeviceIo {
            path: path.to_path_buf(),
            what: "VIDIOC_QUERYCAP",
            cause,
        })?
        .device_capabilities();
    if !caps.contains(CapabilityFlags::VIDEO_CAPTURE) {
        if caps.contains(CapabilityFlags::VIDEO_CAPTURE_MPLANE) {
            return Err(unusable(
                path,
                "a multi-planar capture device, which decode does not read; pipe it through \
                 ffmpeg into `decode -` instead",
            ));
        }
        return Err(unusable(
            path,
            format!("a V4L2 device but not a video capture device (capabilities: {caps:?})"),
        ));
    }
    if !caps.contains(CapabilityFlags::STREAMING) {
        return Err(unusable(
            path,
            "the device cannot stream (no V4L2 streaming I/O); pipe it through ffmpeg into \
             `decode -` instead",
        ));
    }
    Ok(())
}

/// Chooses the pixel format, asks for the size and checks what the driver granted.
fn set_format(
    path: &Path,
    dev: Device,
    req: &Request,
    notes: &mut Notes,
) -> Result<(VideoCaptureDevice, Geometry), Error> {
    let offered = dev
        .formats(BufType::VIDEO_CAPTURE)
        .map(|f| f.map(|f| f.pixel_format().as_fourcc()))
        .collect::<io::Result<Vec<_>>>()
        .map_err(|cause| Error::DeviceIo {
            path: path.to_path_buf(),
            what: "cannot list the device's formats",
            cause,
        })?;
    let Some(pixels) = choose_format(&offered) else {
        return Err(Error::NoPixelFormat {
            path: path.to_path_buf(),
            offered,
            readable: Pixels::PREFERENCE.iter().map(|p| p.fourcc()).collect(),
        });
    };
    let format = PixelFormat::from_fourcc(pixels.fourcc());
    let (w, h) = match req.size {
        Some(s) => s,
        None => match dev.format(BufType::VIDEO_CAPTURE) {
            Ok(Format::VideoCapture(f)) => (f.width(), f.height()),
            Ok(_) | Err(_) => {
                return Err(unusable(
                    path,
                    "the device does not say its current frame size; give --size WxH",
                ))
            }
        },
    };
    let cap = dev
        .video_capture(PixFormat::new(w, h, format))
        .map_err(|e| busy_or(path, e, "cannot set the capture format"))?;
    let got = cap.format();
    if got.pixel_format() != format {
        return Err(unusable(
            path,
            format!(
                "asked for {} and the driver switched to {}",
                fourcc_text(pixels.fourcc()),
                fourcc_text(got.pixel_format().as_fourcc())
            ),
        ));
    }
    let (width, height) = (got.width(), got.height());
    // Frame views check this per frame too; a size no frame can have is refused here.
    let pixels_of = u64::from(width) * u64::from(height);
    let side = crate::limits::MAX_SIDE;
    if pixels_of == 0 || pixels_of > crate::limits::MAX_PIXELS || width.max(height) > side {
        return Err(unusable(
            path,
            format!(
                "the driver granted {width}x{height}, outside 1 to {} pixels and {side} a side",
                crate::limits::MAX_PIXELS
            ),
        ));
    }
    let row = width * pixels.bytes_per_pixel();
    let bytes_per_line = match got.bytes_per_line() {
        0 => row,
        b if b < row => {
            return Err(unusable(
                path,
                format!("the driver's row stride {b} is shorter than a {width}-pixel row"),
            ))
        }
        b => b,
    };
    if req.size.is_some_and(|s| s != (width, height)) {
        notes(&format!(
            "note: {}: asked for {w}x{h}, the driver granted {width}x{height}",
            path.display()
        ));
    }
    let geometry = Geometry {
        pixels,
        width,
        height,
        bytes_per_line,
    };
    Ok((cap, geometry))
}

/// Asks for `fps` frames a second; says what rate the device then runs at.
fn set_rate(
    path: &Path,
    cap: &VideoCaptureDevice,
    fps: f64,
    notes: &mut Notes,
) -> Result<String, Error> {
    let interval = frame_interval(fps).ok_or_else(|| Error::DeviceFps {
        path: path.to_path_buf(),
        fps,
    })?;
    Ok(match cap.set_frame_interval(interval) {
        Ok(got) if got.numerator() > 0 && got.denominator() > 0 => {
            let granted = f64::from(got.denominator()) / f64::from(got.numerator());
            if (granted - fps).abs() > 1e-3 * fps {
                notes(&format!(
                    "note: {}: asked for {fps} fps, the driver granted {granted:.3}",
                    path.display()
                ));
            }
            format!("{granted:.3} fps")
        }
        Ok(_) => "a rate the driver does not state".into(),
        Err(e) => {
            notes(&format!(
                "warning: {}: the driver does not set the frame rate ({e}); it runs at its own",
                path.display()
            ));
            "the driver's own rate".into()
        }
    })
}

/// Opens `path` as a V4L2 device, with an error that says what `path` is when it is none.
fn open_device(path: &Path) -> Result<Device, Error> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Err(Error::NoDevice {
                path: path.to_path_buf(),
                present: video_devices_here(),
            })
        }
        Err(cause) => {
            return Err(Error::DeviceIo {
                path: path.to_path_buf(),
                what: "cannot open the device",
                cause,
            })
        }
    };
    let ft = meta.file_type();
    if !ft.is_char_device() {
        let what = if ft.is_dir() {
            "a folder"
        } else if ft.is_file() {
            "a regular file"
        } else if ft.is_block_device() {
            "a block device"
        } else {
            "not a character device"
        };
        return Err(Error::NotACharDevice {
            path: path.to_path_buf(),
            what,
            present: video_devices_here(),
        });
    }
    Device::open(path).map_err(|cause| {
        let path = path.to_path_buf();
        if cause.kind() == io::ErrorKind::PermissionDenied {
            Error::DevicePermission { path }
        } else if matches!(cause.raw_os_error(), Some(libc::ENOTTY | libc::EINVAL)) {
            Error::NotV4l2 { path, cause }
        } else {
            Error::DeviceIo {
                path,
                what: "cannot open the device",
                cause,
            }
        }
    })
}

/// The video devices of this machine, for messages.
fn video_devices_here() -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir("/dev")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("video"))
        .map(|e| e.path())
        .collect();
    found.sort();
    found
}

/// The frame interval (seconds a frame, as a fraction) of `fps` frames a second; `None`
/// outside 0.001 to 10000 fps.
fn frame_interval(fps: f64) -> Option<Fract> {
    if !(fps.is_finite() && (0.001..=10_000.0).contains(&fps)) {
        return None;
    }
    let den = (fps * 1000.0).round() as u32;
    let g = gcd(1000, den);
    Some(Fract::new(1000 / g, den / g))
}

fn gcd(a: u32, b: u32) -> u32 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// An error of format setting or streaming, saying so when another program holds the device.
fn busy_or(path: &Path, cause: io::Error, what: &'static str) -> Error {
    let path = path.to_path_buf();
    if cause.raw_os_error() == Some(libc::EBUSY) {
        Error::DeviceBusy { path, what }
    } else {
        Error::DeviceIo { path, what, cause }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unsupported_device_error_lists_what_it_offers() {
        let e = |offered: Vec<[u8; 4]>| Error::NoPixelFormat {
            path: "/dev/video4".into(),
            offered,
            readable: Pixels::PREFERENCE.iter().map(|p| p.fourcc()).collect(),
        };
        let m = e(vec![*b"MJPG", *b"RGB3", *b"Y41P"]).to_string();
        assert!(m.contains("it offers: MJPG, RGB3, Y41P."), "{m}");
        assert!(m.contains("(GREY, Y16, Y12, Y10, YUYV, UYVY)"), "{m}");
        assert!(m.contains("ffmpeg -f v4l2 -i /dev/video4 "), "{m}");
        assert!(e(vec![]).to_string().contains("no format at all"));
    }

    #[test]
    fn frame_rates_become_reduced_intervals() {
        let i = frame_interval(100.0).unwrap();
        assert_eq!((i.numerator(), i.denominator()), (1, 100));
        let i = frame_interval(29.97).unwrap();
        assert_eq!((i.numerator(), i.denominator()), (100, 2997));
        assert!(frame_interval(0.0).is_none());
        assert!(frame_interval(f64::NAN).is_none());
        assert!(frame_interval(1e6).is_none());
    }

    #[test]
    fn paths_that_are_not_devices_say_what_they_are() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("frames.raw");
        std::fs::write(&file, b"x").unwrap();
        let e = open_device(&file).unwrap_err();
        assert!(
            matches!(
                e,
                Error::NotACharDevice {
                    what: "a regular file",
                    ..
                }
            ),
            "{e}"
        );
        let m = e.to_string();
        assert!(
            m.contains("frames.raw: not a V4L2 device: it is a regular file"),
            "{m}"
        );
        let e = open_device(dir.path()).unwrap_err().to_string();
        assert!(e.contains("it is a folder"), "{e}");
        let e = open_device(&dir.path().join("video9"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("video9: no such device ("), "{e}");
        let e = open_device(Path::new("/dev/null")).unwrap_err().to_string();
        assert!(
            e.starts_with("/dev/null: not a V4L2 device (it does not answer VIDIOC_QUERYCAP"),
            "{e}"
        );
    }
}
