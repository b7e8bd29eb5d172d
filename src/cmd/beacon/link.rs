//! Reaching a beacon: the connection over its serial port or HID interface, the list of the
//! beacons plugged in, and the parsing of the values sent to it.

use std::io::Write;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use beacon_link::discover::{self, Found};
use beacon_link::{Client, HidTransport, SerialTransport, Transport};

pub(super) fn connect(
    port: Option<&str>,
    serial: Option<&str>,
    hid: bool,
    timeout_ms: u64,
    retries: u32,
) -> Result<Client<Box<dyn Transport>>> {
    let transport: Box<dyn Transport> = if hid {
        Box::new(HidTransport::open_path(&discover::hid_path(serial)?)?)
    } else {
        let path = match port {
            Some(p) => p.to_owned(),
            None => discover::serial_port(serial)?,
        };
        Box::new(SerialTransport::open(&path)?)
    };
    Ok(Client::new(transport)
        .with_timeout(Duration::from_millis(timeout_ms.max(1)))
        .with_retries(retries))
}

pub(super) fn list(out: &mut dyn Write) -> Result<()> {
    let mut found = discover::serial_ports()?;
    match discover::hid_devices() {
        Ok(h) => found.extend(h),
        Err(e) => note!("note: HID devices not listed: {e:#}"),
    }
    if found.is_empty() {
        note!(
            "no beacon found (USB {:04x}:{:04x})",
            beacon_proto::USB_VID,
            beacon_proto::USB_PID
        );
    }
    // One line a beacon interface: kind, path, USB serial number (pass it to --serial).
    for f in found {
        let kind = match f {
            Found::Serial { .. } => "serial",
            Found::Hid { .. } => "hid   ",
        };
        writeln!(
            out,
            "{kind} {} {}",
            f.path(),
            f.serial_number().unwrap_or("(no serial number)")
        )?;
    }
    Ok(())
}

pub(super) fn period_us(ms: &str) -> Result<u32> {
    let v: f64 = ms
        .trim()
        .parse()
        .with_context(|| format!("bit period '{ms}' is not a number of milliseconds"))?;
    let us = (v * 1000.0).round();
    if !us.is_finite() || us < 0.0 || us > f64::from(u32::MAX) {
        bail!("bit period '{ms}' ms is not a usable duration");
    }
    Ok(us as u32)
}

pub(super) fn parse_mask(s: &str) -> Result<u16> {
    let t = s.trim();
    let r = if let Some(h) = t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        u16::from_str_radix(&h.replace('_', ""), 16)
    } else if let Some(b) = t.strip_prefix("0b").or_else(|| t.strip_prefix("0B")) {
        u16::from_str_radix(&b.replace('_', ""), 2)
    } else {
        t.parse()
    };
    r.with_context(|| format!("mask '{s}' is not a 16-bit number (0x..., 0b... or decimal)"))
}
