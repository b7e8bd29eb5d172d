//! Finding beacons: serial ports and HID devices with the beacon's USB VID/PID.

use std::path::Path;

use beacon_proto::{USB_PID, USB_VID};

use crate::Error;

/// One beacon interface found on the system.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Found {
    /// A CDC-ACM serial port.
    Serial {
        /// Device path.
        port: String,
        /// USB serial number, if reported.
        serial_number: Option<String>,
    },
    /// A vendor HID interface.
    Hid {
        /// hidapi device path.
        path: String,
        /// USB serial number, if reported.
        serial_number: Option<String>,
    },
}

/// Serial ports whose USB VID/PID are the beacon's.
pub fn serial_ports() -> Result<Vec<Found>, Error> {
    // serialport without libudev scans /sys/class/tty and cannot cope with its absence
    // (containers without sysfs): there are no USB serial ports to find then.
    if !Path::new("/sys/class/tty").is_dir() && cfg!(target_os = "linux") {
        return Ok(Vec::new());
    }
    let ports = serialport::available_ports().map_err(|source| Error::Serial {
        port: "(enumeration)".into(),
        source,
    })?;
    Ok(ports
        .into_iter()
        .filter_map(|p| match p.port_type {
            serialport::SerialPortType::UsbPort(u) if u.vid == USB_VID && u.pid == USB_PID => {
                Some(Found::Serial {
                    port: p.port_name,
                    serial_number: u.serial_number,
                })
            }
            _ => None,
        })
        .collect())
}

/// HID devices whose USB VID/PID are the beacon's.
pub fn hid_devices() -> Result<Vec<Found>, Error> {
    let api = hidapi::HidApi::new().map_err(|source| Error::Hid {
        what: "initialising hidapi".into(),
        source,
    })?;
    Ok(api
        .device_list()
        .filter(|d| d.vendor_id() == USB_VID && d.product_id() == USB_PID)
        .map(|d| Found::Hid {
            path: d.path().to_string_lossy().into_owned(),
            serial_number: d.serial_number().map(str::to_owned),
        })
        .collect())
}

impl Found {
    /// Device path (serial port or hidapi path).
    pub fn path(&self) -> &str {
        match self {
            Found::Serial { port, .. } => port,
            Found::Hid { path, .. } => path,
        }
    }

    /// USB serial number (the beacon's flash unique id), if reported.
    pub fn serial_number(&self) -> Option<&str> {
        match self {
            Found::Serial { serial_number, .. } | Found::Hid { serial_number, .. } => {
                serial_number.as_deref()
            }
        }
    }

    /// `path (serial S)`, for messages.
    pub fn describe(&self) -> String {
        format!(
            "{} (serial {})",
            self.path(),
            self.serial_number().unwrap_or("unknown")
        )
    }
}

/// The one beacon of `found` to talk to: the one whose USB serial number is `serial` (case
/// does not matter), or, without `serial`, the only one. `what` names the kind for messages.
pub fn pick(found: Vec<Found>, serial: Option<&str>, what: &'static str) -> Result<Found, Error> {
    let listed = |v: &[Found]| v.iter().map(Found::describe).collect::<Vec<_>>();
    match serial {
        Some(want) => {
            let names = listed(&found);
            let mut hits: Vec<Found> = found
                .into_iter()
                .filter(|f| {
                    f.serial_number()
                        .is_some_and(|s| s.eq_ignore_ascii_case(want))
                })
                .collect();
            match hits.len() {
                0 => Err(Error::NoSuchSerial {
                    serial: want.to_owned(),
                    found: names,
                }),
                1 => Ok(hits.remove(0)),
                _ => Err(Error::SeveralBeacons {
                    found: listed(&hits),
                }),
            }
        }
        None => match found.len() {
            0 => Err(Error::NoBeacon {
                what,
                vid: USB_VID,
                pid: USB_PID,
            }),
            1 => Ok(found.into_iter().next().ok_or(Error::NoBeacon {
                what,
                vid: USB_VID,
                pid: USB_PID,
            })?),
            _ => Err(Error::SeveralBeacons {
                found: listed(&found),
            }),
        },
    }
}

/// The serial port of the beacon with USB serial number `serial`, or of the only beacon.
pub fn serial_port(serial: Option<&str>) -> Result<String, Error> {
    Ok(pick(serial_ports()?, serial, "serial port")?
        .path()
        .to_owned())
}

/// The hidapi path of the beacon with USB serial number `serial`, or of the only beacon.
pub fn hid_path(serial: Option<&str>) -> Result<String, Error> {
    Ok(pick(hid_devices()?, serial, "HID device")?
        .path()
        .to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn port(p: &str, s: Option<&str>) -> Found {
        Found::Serial {
            port: p.into(),
            serial_number: s.map(Into::into),
        }
    }

    #[test]
    fn picks_by_serial_number_or_the_only_one() {
        let two = || {
            Vec::from([
                port("/dev/ttyACM0", Some("E6614103E72B5C2F")),
                port("/dev/ttyACM1", Some("E6614103E7395A2B")),
            ])
        };
        let e = pick(two(), None, "serial port").unwrap_err();
        assert_eq!(
            e.to_string(),
            "several beacons found (/dev/ttyACM0 (serial E6614103E72B5C2F), /dev/ttyACM1 (serial \
             E6614103E7395A2B)); pick one with --serial SERIAL (or --port PATH)"
        );
        let f = pick(two(), Some("e6614103e7395a2b"), "serial port").unwrap();
        assert_eq!(f.path(), "/dev/ttyACM1");
        let e = pick(two(), Some("0000"), "serial port").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("no beacon with serial number 0000 (found: /dev/ttyACM0"),
            "{e}"
        );
        let one = Vec::from([port("/dev/ttyACM3", None)]);
        assert_eq!(
            pick(one, None, "serial port").unwrap().path(),
            "/dev/ttyACM3"
        );
        let e = pick(Vec::new(), None, "HID device").unwrap_err();
        assert!(
            e.to_string().starts_with("no beacon found: no HID device"),
            "{e}"
        );
        let e = pick(Vec::new(), Some("AB"), "HID device").unwrap_err();
        assert_eq!(
            e.to_string(),
            "no beacon with serial number AB (found: none)"
        );
    }
}
