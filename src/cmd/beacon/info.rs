//! `irbeacon beacon info`: a beacon's state as text or one JSON object.

use std::io::Write;

use anyhow::Result;
use beacon_proto::{Info, Mode};

fn mode_json(m: Mode) -> serde_json::Value {
    match m {
        Mode::Run => serde_json::json!("run"),
        Mode::Identify => serde_json::json!("identify"),
        Mode::Off => serde_json::json!("off"),
        Mode::Test { mask } => serde_json::json!({ "test": mask }),
    }
}

pub(super) fn print_info(port: &str, i: &Info, json: bool, out: &mut dyn Write) -> Result<()> {
    let fw = format!("{}.{}.{}", i.firmware[0], i.firmware[1], i.firmware[2]);
    let store = match i.store {
        beacon_proto::StoreStatus::Loaded => "loaded",
        beacon_proto::StoreStatus::Blank => "blank",
        beacon_proto::StoreStatus::Corrupt => "corrupt",
        beacon_proto::StoreStatus::Damaged => "damaged",
    };
    if json {
        let v = serde_json::json!({
            "port": port,
            "firmware": fw,
            "id": i.id.map(|id| id.to_string()),
            "configured": i.id.is_some(),
            "reset_reason": i.reset_reason.to_string(),
            "bit_period_us": i.bit_period_us,
            "brightness": i.brightness,
            "mode": mode_json(i.mode),
            "shown_mask": i.shown_mask,
            "bit_index": i.bit_index,
            "uptime_us": i.uptime_us,
            "config_crc": i.config_crc,
            "store": store,
            "unsaved": i.unsaved,
        });
        writeln!(out, "{v}")?;
        return Ok(());
    }
    writeln!(out, "port:        {port}")?;
    writeln!(out, "firmware:    {fw}")?;
    match i.id {
        Some(id) => writeln!(out, "id:          {id}")?,
        None => writeln!(
            out,
            "id:          none (unconfigured: shows 1,0,1,0,... until `irbeacon beacon set-id`)"
        )?,
    }
    writeln!(
        out,
        "bit period:  {:.3} ms",
        f64::from(i.bit_period_us) / 1000.0
    )?;
    writeln!(out, "brightness:  {} %", i.brightness)?;
    writeln!(
        out,
        "mode:        {} (bit {} of {}, mask 0x{:04x})",
        i.mode,
        i.bit_index,
        i.id.map_or(beacon_core::UNCONFIGURED_LOOP_BITS, |id| id.len()),
        i.shown_mask
    )?;
    writeln!(out, "uptime:      {:.3} s", i.uptime_us as f64 / 1e6)?;
    writeln!(
        out,
        "config crc:  0x{:04x}{}",
        i.config_crc,
        if i.unsaved { " (unsaved changes)" } else { "" }
    )?;
    writeln!(out, "store:       {}", i.store)?;
    writeln!(out, "last reset:  {}", i.reset_reason)?;
    Ok(())
}
