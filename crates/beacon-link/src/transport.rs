//! Byte-stream transports to a beacon: a serial port (CDC-ACM, pty) or the vendor HID
//! interface.

use std::io::{ErrorKind, Read, Write};
use std::time::Duration;

use beacon_proto::{HID_REPORT, USB_PID, USB_VID};

use crate::Error;

/// A byte stream to a beacon.
pub trait Transport {
    /// Port path or device description, for messages.
    fn name(&self) -> &str;
    /// Sends all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> Result<(), Error>;
    /// Waits up to `timeout` for bytes and returns how many were read (0 on timeout).
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, Error>;
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), Error> {
        (**self).send(bytes)
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, Error> {
        (**self).recv(buf, timeout)
    }
}

/// A serial port: the beacon's CDC-ACM interface or the emulator's pseudo terminal.
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
    name: String,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("name", &self.name)
            .finish()
    }
}

impl SerialTransport {
    /// Opens `path` (the baud rate is irrelevant for USB CDC and ptys).
    pub fn open(path: &str) -> Result<SerialTransport, Error> {
        let port = serialport::new(path, 115_200)
            .timeout(Duration::from_millis(100))
            .open()
            .map_err(|source| Error::Serial {
                port: path.to_owned(),
                source,
            })?;
        // Answers a previous client never read would look like answers to our requests.
        port.clear(serialport::ClearBuffer::Input)
            .map_err(|source| Error::Serial {
                port: path.to_owned(),
                source,
            })?;
        Ok(SerialTransport {
            port,
            name: path.to_owned(),
        })
    }

    /// Wraps an already open port (for example one end of `TTYPort::pair`).
    pub fn from_port(port: Box<dyn serialport::SerialPort>, name: &str) -> SerialTransport {
        SerialTransport {
            port,
            name: name.to_owned(),
        }
    }
}

impl Transport for SerialTransport {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), Error> {
        let io = |source| Error::SerialIo {
            port: self.name.clone(),
            source,
        };
        self.port.write_all(bytes).map_err(io)?;
        self.port.flush().map_err(|source| Error::SerialIo {
            port: self.name.clone(),
            source,
        })
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, Error> {
        let t = timeout.max(Duration::from_millis(1));
        self.port.set_timeout(t).map_err(|source| Error::Serial {
            port: self.name.clone(),
            source,
        })?;
        match self.port.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => Ok(0),
            Err(e) if e.kind() == ErrorKind::Interrupted => Ok(0),
            Err(source) => Err(Error::SerialIo {
                port: self.name.clone(),
                source,
            }),
        }
    }
}

/// The beacon's vendor HID interface: 64-byte reports, each a chunk of the byte stream padded
/// with zeros (which read as empty frames).
pub struct HidTransport {
    device: hidapi::HidDevice,
    name: String,
}

impl std::fmt::Debug for HidTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HidTransport")
            .field("name", &self.name)
            .finish()
    }
}

impl HidTransport {
    /// Opens the beacon HID device at hidapi path `path` (from [`crate::discover::hid_path`]).
    pub fn open_path(path: &str) -> Result<HidTransport, Error> {
        let api = hidapi::HidApi::new().map_err(|source| Error::Hid {
            what: "initialising hidapi".into(),
            source,
        })?;
        let c_path = std::ffi::CString::new(path).map_err(|_| Error::Hid {
            what: format!("opening {path:?}"),
            source: hidapi::HidError::HidApiError {
                message: "path contains a NUL byte".into(),
            },
        })?;
        let device = api.open_path(&c_path).map_err(|source| Error::Hid {
            what: format!("opening {path} ({USB_VID:04x}:{USB_PID:04x})"),
            source,
        })?;
        Ok(HidTransport {
            device,
            name: format!("HID {path}"),
        })
    }
}

impl Transport for HidTransport {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), Error> {
        for chunk in bytes.chunks(HID_REPORT) {
            // Byte 0 is the report id; the interface uses none, so it is 0.
            let mut report = [0u8; HID_REPORT + 1];
            let padded = beacon_proto::hid_report(chunk).map_err(|error| Error::Encode {
                request: "HID report",
                error,
            })?;
            report[1..].copy_from_slice(&padded);
            self.device.write(&report).map_err(|source| Error::Hid {
                what: format!("writing to {}", self.name),
                source,
            })?;
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, Error> {
        let ms = i32::try_from(timeout.as_millis())
            .unwrap_or(i32::MAX)
            .max(1);
        self.device
            .read_timeout(buf, ms)
            .map_err(|source| Error::Hid {
                what: format!("reading from {}", self.name),
                source,
            })
    }
}
