//! `irbeacon beacon ...`: find, inspect and configure beacons over USB, or emulate one.

mod emulate;
mod info;
mod link;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use beacon_core::Id;

use emulate::emulate;
use info::print_info;
use link::{connect, list, parse_mask, period_us};

/// Configure a beacon over USB (serial or HID), or emulate one on a pseudo terminal.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Serial port of the beacon (default: the only USB serial port with the beacon's id).
    #[arg(long, global = true, conflicts_with_all = ["hid", "serial"])]
    port: Option<String>,
    /// Talk to the beacon with this USB serial number (`irbeacon beacon list` shows them),
    /// over its serial port or, with --hid, its HID interface.
    #[arg(long, global = true)]
    serial: Option<String>,
    /// Use the beacon's vendor HID interface instead of its serial port.
    #[arg(long, global = true)]
    hid: bool,
    /// Milliseconds to wait for each answer.
    #[arg(long, global = true, default_value_t = 500)]
    timeout_ms: u64,
    /// How often to send a request again when no answer comes.
    #[arg(long, global = true, default_value_t = 2)]
    retries: u32,
    #[command(subcommand)]
    action: Action,
}

#[derive(Debug, clap::Subcommand)]
enum Action {
    /// List serial ports and HID devices with the beacon's USB VID/PID.
    List,
    /// Show identifier, timing, mode, uptime and store status.
    Info {
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Set the identifier (12 bits, e.g. 000100110010); the loop restarts at its first bit.
    SetId {
        /// The identifier as 12 characters 0/1.
        id: String,
    },
    /// Set the bit period in milliseconds (10 to 1000; fractions allowed).
    SetPeriod {
        /// Milliseconds per bit.
        ms: String,
    },
    /// Set the brightness in percent (0 to 100).
    Brightness {
        /// Percent.
        percent: u8,
    },
    /// Blink all groups for a few seconds to find the beacon.
    Identify,
    /// Show a fixed group mask (bit 4*row + column; 0x..., 0b... or decimal).
    Test {
        /// Group mask.
        mask: String,
    },
    /// Loop the identifier again (leaves test, identify or off).
    Run,
    /// Switch all groups off.
    Off,
    /// Save identifier, bit period and brightness to the beacon's flash.
    Save,
    /// Restart the beacon (it reloads the saved configuration).
    Reset,
    /// Run the beacon firmware logic on this machine behind a pseudo terminal, print its
    /// path, and serve it until killed.
    Emulate {
        /// Keep the emulated flash (an 8 KiB image of the two configuration-log sectors) in
        /// this file, created erased if missing (default: in memory, lost on exit).
        #[arg(long)]
        flash: Option<PathBuf>,
        /// Print every change of the shown pattern: `t_us=.. id=.. bit=.. mask=0x.. mode=..`.
        #[arg(long)]
        trace: bool,
    },
}

/// Runs `irbeacon beacon`.
pub fn run(a: Args, out: &mut dyn Write) -> Result<ExitCode> {
    let connect = || {
        connect(
            a.port.as_deref(),
            a.serial.as_deref(),
            a.hid,
            a.timeout_ms,
            a.retries,
        )
    };
    match a.action {
        Action::List => list(out)?,
        Action::Info { json } => {
            let mut c = connect()?;
            let info = c.info()?;
            print_info(c.transport_mut().name(), &info, json, out)?;
        }
        Action::SetId { id } => {
            let id = Id::parse_len(&id, beacon_core::DEFAULT_BITS)
                .with_context(|| format!("identifier '{id}' is invalid"))?;
            connect()?.set_id(id)?;
            writeln!(
                out,
                "id set to {id} (not saved: run `irbeacon beacon save` to keep it)"
            )?;
        }
        Action::SetPeriod { ms } => {
            let us = period_us(&ms)?;
            connect()?.set_bit_period_us(us)?;
            writeln!(
                out,
                "bit period set to {:.3} ms (not saved)",
                f64::from(us) / 1000.0
            )?;
        }
        Action::Brightness { percent } => {
            connect()?.set_brightness(percent)?;
            writeln!(out, "brightness set to {percent} % (not saved)")?;
        }
        Action::Identify => {
            connect()?.identify()?;
            writeln!(
                out,
                "blinking for {} s",
                beacon_fw::beacon::IDENTIFY_US / 1_000_000
            )?;
        }
        Action::Test { mask } => {
            let m = parse_mask(&mask)?;
            connect()?.test(m)?;
            writeln!(out, "showing mask 0x{m:04x}")?;
        }
        Action::Run => {
            connect()?.run()?;
            writeln!(out, "looping the identifier")?;
        }
        Action::Off => {
            connect()?.off()?;
            writeln!(out, "all groups off")?;
        }
        Action::Save => {
            connect()?.save()?;
            writeln!(out, "configuration saved")?;
        }
        Action::Reset => {
            connect()?.reset()?;
            writeln!(out, "beacon restarted")?;
        }
        Action::Emulate { flash, trace } => emulate(flash, trace, out)?,
    }
    Ok(ExitCode::SUCCESS)
}
