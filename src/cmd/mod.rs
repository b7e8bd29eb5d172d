//! One module per subcommand; each has an `Args` (clap) and a `run` returning the exit code.
//! Options shared by several commands are in [`args`], result writing in [`output`]; the
//! work itself is in the libraries (`beacon_eval` for evaluation, localization and benches).
//!
//! Standard output is the `out` writer each `run` gets: every line goes through it and a
//! failed write (a closed pipe, a full disk) is an error that ends the command, never a panic
//! (`main` ends quietly with status 141 for a closed pipe, as a process killed by `SIGPIPE`
//! does). Messages for a person go to standard error through [`note!`], which ignores a
//! standard error that cannot be written.

/// Writes a line to standard error, like `eprintln!` but without its panic when standard
/// error is closed or full: these lines are for a person, and the exit status still says how
/// the command ended.
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// [`note!`] without the line end.
#[allow(unused_macros)]
macro_rules! note_part {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr(), $($arg)*);
    }};
}

pub mod args;
pub mod beacon;
pub mod bench;
pub mod codebook;
pub mod decode;
pub mod demo;
pub mod eval;
pub mod eval_snr;
pub mod info;
pub mod localize;
pub mod output;
pub mod simulate;
pub mod view;

use anyhow::{bail, Context, Result};

/// Largest scenario file read (`simulate --scenario`): 16 MiB.
pub const MAX_SCENARIO_BYTES: u64 = 16 << 20;

/// Reads the text file `path` (`what` it is) of at most `max` bytes. A larger file, or a
/// stream that does not end (`/dev/zero`, a FIFO), is an error once `max + 1` bytes have
/// come, never read whole.
pub fn read_side_file(path: &std::path::Path, what: &str, max: u64) -> Result<String> {
    use std::io::Read;
    let file = std::fs::File::open(path)
        .with_context(|| format!("cannot read the {what} {}", path.display()))?;
    let mut bytes = Vec::new();
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read the {what} {}", path.display()))?;
    if bytes.len() as u64 > max {
        bail!(
            "the {what} {} is larger than {max} bytes, the most one may have",
            path.display()
        );
    }
    String::from_utf8(bytes)
        .with_context(|| format!("the {what} {} is not UTF-8 text", path.display()))
}

/// A progress bar on stderr for `len` frames (a spinner when the length is unknown).
pub fn progress_bar(len: Option<usize>, name: &str) -> indicatif::ProgressBar {
    let bar = match len {
        Some(n) => indicatif::ProgressBar::new(n as u64),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = indicatif::ProgressStyle::with_template(
        "{msg:>20} [{bar:30}] {pos}/{len} frames ({per_sec}, eta {eta})",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
    .progress_chars("=> ");
    bar.set_style(style);
    let short: String = name
        .chars()
        .rev()
        .take(20)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    bar.set_message(short);
    bar
}
