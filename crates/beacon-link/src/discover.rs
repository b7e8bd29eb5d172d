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

/// The one serial port of a beacon, when exactly one is plugged in.
pub fn only_serial_port() -> Result<String, Error> {
    let ports: Vec<String> = serial_ports()?
        .into_iter()
        .filter_map(|f| match f {
            Found::Serial { port, .. } => Some(port),
            Found::Hid { .. } => None,
        })
        .collect();
    match ports.len() {
        0 => Err(Error::NoBeacon {
            vid: USB_VID,
            pid: USB_PID,
        }),
        1 => Ok(ports.into_iter().next().unwrap_or_default()),
        _ => Err(Error::SeveralBeacons { ports }),
    }
}
