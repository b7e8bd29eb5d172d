//! `irbeacon beacon emulate`: an emulated beacon on a pseudo terminal.

use std::io::Write;
use std::path::PathBuf;

#[cfg(unix)]
use anyhow::Context;
use anyhow::Result;

#[cfg(not(unix))]
pub(super) fn emulate(_flash: Option<PathBuf>, _trace: bool, out: &mut dyn Write) -> Result<()> {
    bail!("the emulator needs a Unix pseudo terminal and is not available on this system")
}

#[cfg(unix)]
pub(super) fn emulate(flash: Option<PathBuf>, trace: bool, out: &mut dyn Write) -> Result<()> {
    use beacon_link::emulator::Pty;
    use beacon_link::Emulator;
    use std::sync::atomic::AtomicBool;

    let pty = Pty::open().context("creating the emulator's pseudo terminal")?;
    let Pty {
        mut master,
        slave,
        path,
    } = pty;
    let mut emu = Emulator::new(flash.as_deref()).context("starting the emulated beacon")?;
    let info = emu.beacon().info(emu.now_us());
    writeln!(out, "{path}")?;
    out.flush()?;
    note!(
        "emulated beacon on {path} (id {}, store {}, flash {}); stop it with Ctrl-C",
        info.id
            .map_or_else(|| "none: unconfigured".to_owned(), |id| id.to_string()),
        info.store,
        flash
            .as_ref()
            .map_or_else(|| "in memory".to_owned(), |p| p.display().to_string())
    );
    let stop = AtomicBool::new(false);
    let trace_out: Option<&mut dyn Write> = if trace { Some(out) } else { None };
    emu.serve(&mut master, trace_out, &stop)
        .context("serving the pseudo terminal")?;
    drop(slave);
    Ok(())
}
