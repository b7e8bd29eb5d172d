//! Ctrl-C (SIGINT) and SIGTERM end a live decode (`-`, `--device`) the way the end of its input
//! does: the handler only sets a flag, live sources wait for input in short slices and end once
//! it is set, and the outputs are written as after any other run. A second Ctrl-C exits at
//! once (status 130), for a run that does not come to an end.

#![cfg_attr(unix, allow(unsafe_code))] // poll: its use says why it is sound.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// Set once a stop is asked for (by signal-hook's handlers, which only store to it).
fn stop_flag() -> &'static Arc<AtomicBool> {
    static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    STOP.get_or_init(|| Arc::new(AtomicBool::new(false)))
}

/// How long a live source waits for input before it looks at the flag again, ms.
pub const POLL_MS: i32 = 100;

/// Whether a stop was asked for (a signal arrived).
pub fn requested() -> bool {
    stop_flag().load(Ordering::Relaxed)
}

/// The flag a signal sets, for live sources to end at.
pub fn flag() -> Arc<AtomicBool> {
    Arc::clone(stop_flag())
}

/// Installs the handlers of SIGINT and SIGTERM: each sets the stop flag; a SIGINT that finds
/// it set already exits at once with status 130.
#[cfg(unix)]
pub fn install() -> anyhow::Result<()> {
    use anyhow::Context;
    use signal_hook::consts::{SIGINT, SIGTERM};
    use signal_hook::flag;
    let stop = stop_flag();
    // The conditional exit first: it looks at the flag before the second registration of the
    // same signal sets it.
    flag::register_conditional_shutdown(SIGINT, 130, Arc::clone(stop))
        .context("cannot install the handler of SIGINT")?;
    for (sig, name) in [(SIGINT, "SIGINT"), (SIGTERM, "SIGTERM")] {
        flag::register(sig, Arc::clone(stop))
            .with_context(|| format!("cannot install the handler of {name}"))?;
    }
    Ok(())
}

/// Elsewhere Ctrl-C ends the process as before.
#[cfg(not(unix))]
pub fn install() -> anyhow::Result<()> {
    Ok(())
}

/// Waits up to `timeout_ms` for `fd` to have data (or an end, or an error: a read then tells
/// which); `false` after the timeout or a signal.
#[cfg(unix)]
pub fn wait_readable(fd: std::os::fd::BorrowedFd<'_>, timeout_ms: i32) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    let mut p = libc::pollfd {
        fd: fd.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid `pollfd`, count 1, for the duration of the call.
    let r = unsafe { libc::poll(&mut p, 1, timeout_ms) };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        if e.kind() == std::io::ErrorKind::Interrupted {
            return Ok(false);
        }
        return Err(e);
    }
    Ok(r > 0)
}

/// Standard input, unbuffered, that ends (reads nothing) once a stop is asked for: it waits
/// for data in slices of [`POLL_MS`] so that it notices.
#[derive(Debug)]
pub struct StoppableStdin {
    #[cfg(unix)]
    file: std::fs::File,
    #[cfg(not(unix))]
    stdin: std::io::Stdin,
}

impl StoppableStdin {
    /// Standard input (on Unix a duplicate of its descriptor, read without std's buffer, whose
    /// bytes `poll` could not see).
    pub fn new() -> std::io::Result<StoppableStdin> {
        #[cfg(unix)]
        {
            use std::os::fd::AsFd;
            let fd = std::io::stdin().as_fd().try_clone_to_owned()?;
            Ok(StoppableStdin {
                file: std::fs::File::from(fd),
            })
        }
        #[cfg(not(unix))]
        {
            Ok(StoppableStdin {
                stdin: std::io::stdin(),
            })
        }
    }
}

impl std::io::Read for StoppableStdin {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        #[cfg(unix)]
        {
            use std::os::fd::AsFd;
            loop {
                if requested() {
                    return Ok(0);
                }
                if wait_readable(self.file.as_fd(), POLL_MS)? {
                    return self.file.read(buf);
                }
            }
        }
        #[cfg(not(unix))]
        {
            self.stdin.read(buf)
        }
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn a_pipe_is_readable_once_written_and_at_its_end() {
        use std::io::Write;
        use std::os::fd::AsFd;
        let (r, mut w) = std::io::pipe().unwrap();
        assert!(!wait_readable(r.as_fd(), 10).unwrap());
        w.write_all(b"x").unwrap();
        assert!(wait_readable(r.as_fd(), 10).unwrap());
        drop(w);
        assert!(wait_readable(r.as_fd(), 10).unwrap());
    }
}
