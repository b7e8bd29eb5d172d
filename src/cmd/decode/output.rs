//! What `decode` writes besides the report: the live events stream (contracts §4), warnings
//! about skipped frames, and the summary table.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use beacon_capture::outfile::OutFile;
use host_decoder::{DecodeEvent, Report};

/// The events of a decode as JSON Lines (contracts §4), each frame's events written and
/// flushed as soon as the frame is decoded, to a file or to standard output (`-`).
pub struct EventSink {
    out: BufWriter<Sink>,
    name: PathBuf,
}

/// Where an [`EventSink`] writes.
enum Sink {
    Stdout(std::io::Stdout),
    File(OutFile),
}

impl Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Sink::Stdout(s) => s.write(buf),
            Sink::File(f) => f.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Sink::Stdout(s) => s.flush(),
            Sink::File(f) => f.flush(),
        }
    }
}

impl EventSink {
    /// Takes standard output for `-`; else a new file is created at `path` and written in
    /// place (so another program can follow it, `tail -f`), a FIFO or device is written in
    /// place, and an existing file is replaced only by [`EventSink::finish`] (an interrupted
    /// run leaves the previous events file as it was).
    pub fn open(path: &Path) -> Result<EventSink> {
        let sink = if path.as_os_str() == "-" {
            Sink::Stdout(std::io::stdout())
        } else {
            Sink::File(
                OutFile::create_followed(path)
                    .with_context(|| format!("cannot create the events file {}", path.display()))?,
            )
        };
        Ok(EventSink {
            out: BufWriter::new(sink),
            name: path.to_path_buf(),
        })
    }

    /// Flushes the events and gives an events file its name (where it was not written in
    /// place).
    pub fn finish(self) -> Result<()> {
        let what = || format!("cannot write the events file {}", self.name.display());
        let sink = self
            .out
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(what)?;
        if let Sink::File(f) = sink {
            f.commit().with_context(what)?;
        }
        Ok(())
    }

    /// Writes `events`, one line each, and flushes them.
    pub fn write(&mut self, events: &[DecodeEvent]) -> Result<()> {
        if events.is_empty() {
            return Ok(());
        }
        let what = || format!("cannot write the events file {}", self.name.display());
        for e in events {
            serde_json::to_writer(&mut self.out, e).with_context(what)?;
            self.out.write_all(b"\n").with_context(what)?;
        }
        self.out.flush().with_context(what)
    }
}

/// Warnings about skipped frames on standard error: the first [`Warnings::SHOWN`] in full,
/// then one line saying that the rest are only counted (in the report).
pub struct Warnings {
    name: String,
    shown: usize,
}

impl Warnings {
    /// Warnings shown in full per capture.
    pub const SHOWN: usize = 20;

    /// Warnings for the capture `name`.
    pub fn new(name: &str) -> Warnings {
        Warnings {
            name: name.to_string(),
            shown: 0,
        }
    }

    /// Warns that frame `index` (at `t_ns`) was skipped because of `reason`.
    pub fn skipped(&mut self, index: usize, t_ns: u64, reason: &dyn std::fmt::Display) {
        self.shown += 1;
        if self.shown <= Self::SHOWN {
            note!(
                "warning: {}: skipped frame {index} (t {t_ns} ns): {reason}",
                self.name
            );
        } else if self.shown == Self::SHOWN + 1 {
            note!(
                "warning: {}: more frames skipped; they are counted in the report",
                self.name
            );
        }
    }
}

/// Prints the summary table of one report to `out`.
pub fn print_summary(rep: &Report, out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        out,
        "{}: {} frames, {} detections, {} tracks ({} mode)",
        rep.capture,
        rep.frames,
        rep.detections,
        rep.tracks.len(),
        rep.mode
    )?;
    if rep.tracks_omitted > 0 || rep.frames_skipped > 0 {
        writeln!(
            out,
            "  {} tracks that named no identifier omitted (--all-tracks keeps them), {} frames skipped",
            rep.tracks_omitted, rep.frames_skipped
        )?;
    }
    let mut any = false;
    // The listed identifiers first, then any other identifier named (no list given).
    let mut names: Vec<&str> = rep.ids.iter().map(String::as_str).collect();
    for t in &rep.tracks {
        if let Some(b) = t.beacon.as_deref() {
            if !names.contains(&b) {
                names.push(b);
            }
        }
    }
    for id in names {
        let tracks: Vec<_> = rep.tracks_of(id).collect();
        if tracks.is_empty() {
            continue;
        }
        if !any {
            writeln!(
                out,
                "  {:<14} {:>6} {:>12} {:>12} {:>6} {:>10}",
                "beacon", "tracks", "first rec s", "last rec s", "bits", "confidence"
            )?;
            any = true;
        }
        let first = tracks
            .iter()
            .filter_map(|t| t.recognitions_t_ns.first())
            .min();
        let last = tracks
            .iter()
            .filter_map(|t| t.recognitions_t_ns.last())
            .max();
        let bits: usize = tracks.iter().map(|t| t.bits.len()).sum();
        let conf = tracks.iter().map(|t| t.confidence).fold(0.0, f64::max);
        let t0 = rep.tracks.iter().map(|t| t.first_t_ns).min().unwrap_or(0);
        let s = |t: Option<&u64>| {
            t.map_or("-".to_string(), |t| {
                format!("{:.2}", (*t - t0.min(*t)) as f64 * 1e-9)
            })
        };
        writeln!(
            out,
            "  {:<14} {:>6} {:>12} {:>12} {:>6} {:>10.3}",
            id,
            tracks.len(),
            s(first),
            s(last),
            bits,
            conf
        )?;
    }
    if !any {
        writeln!(out, "  no beacon identified")?;
    }
    let unconfigured = rep.tracks.iter().filter(|t| t.unconfigured).count();
    if unconfigured > 0 {
        writeln!(
            out,
            "  {unconfigured} track(s) show the unconfigured pattern (a beacon with no identifier)"
        )?;
    }
    Ok(())
}
