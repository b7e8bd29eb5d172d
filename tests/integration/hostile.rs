//! Hostile inputs, round two (issue 33): decompression bombs, streams that are not captures,
//! side files without end, outputs that are devices, FIFOs, links or inputs, closed standard
//! output, interrupted runs. Each case must end cleanly in seconds and under 512 MB, and leave
//! nothing at an output path but what was asked.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::util::{irbeacon, irbeacon_measured, stderr, stdout, Measured};

/// Most resident memory any hostile case may take.
const MAX_MIB: f64 = 512.0;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn bounded(m: &Measured, what: &str) {
    assert!(
        m.peak_mib < MAX_MIB,
        "{what}: {:.0} MiB peak (limit {MAX_MIB})",
        m.peak_mib
    );
    eprintln!("{what}: {:.0} MiB, {:.1} s", m.peak_mib, m.seconds);
}

/// An MCAP file whose chunks hold all-zero 8192x8192 mono8 frames: `chunks` zstd chunks of
/// `per_chunk` frames each, chunk `c` holding the frames at times `c + chunks * j` (so every
/// chunk overlaps every other in time). A few dozen KB on disk, 64 MiB a frame unpacked.
fn zero_frame_bomb(path: &Path, chunks: u64, per_chunk: u64) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(None)
        .create(file)
        .unwrap();
    let schema = w
        .add_schema(
            beacon_capture::IMAGE_SCHEMA_NAME,
            "ros2msg",
            beacon_capture::schemas::IMAGE_MSG_DEF.as_bytes(),
        )
        .unwrap();
    let ch = w
        .add_channel(schema, "/camera/image_raw", "cdr", &BTreeMap::new())
        .unwrap();
    let side = 8192u32;
    let zeros = vec![0u8; (side * side) as usize];
    let mut msg = Vec::new();
    for c in 0..chunks {
        for j in 0..per_chunk {
            let t = 1_000_000_000 + (c + chunks * j) * 10_000_000;
            beacon_capture::encode_image(&mut msg, t, "cam", side, side, "mono8", side, &zeros)
                .unwrap();
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: (c * per_chunk + j) as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&h, &msg).unwrap();
        }
        w.flush().unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn chunk_decompression_bombs_stay_within_the_memory_budget() {
    let dir = tempfile::tempdir().unwrap();
    // Issue 33, item 3: one zstd chunk of fifteen all-zero 8192x8192 frames (960 MiB
    // unpacked), and six overlapping chunks of five such frames (320 MiB each).
    let one = dir.path().join("one-chunk.mcap");
    zero_frame_bomb(&one, 1, 15);
    let six = dir.path().join("six-chunks.mcap");
    zero_frame_bomb(&six, 6, 5);
    for (path, frames) in [(&one, 15u64), (&six, 30)] {
        let size = std::fs::metadata(path).unwrap().len();
        assert!(size < 400_000, "{size} bytes");
        for args in [
            vec!["info", "--json", p(path)],
            vec!["info", "--json", "--pixels", p(path)],
        ] {
            let m = irbeacon_measured(&args, None, 120);
            assert!(m.output.status.success(), "{args:?}: {}", stderr(&m.output));
            let v: serde_json::Value = serde_json::from_str(&stdout(&m.output)).unwrap();
            assert_eq!(v["frames"], frames, "{args:?}");
            assert_eq!(v["width"], 8192);
            if args.contains(&"--pixels") {
                assert_eq!(v["pixel_sum"], 0);
            }
            bounded(&m, &format!("{args:?} of a {size}-byte file"));
        }
    }
    // One chunk of three such frames (192 MiB unpacked) fits the budget and is held whole:
    // `info --pixels` holds it once (its header pass before the pixels, not beside them).
    let held = dir.path().join("held.mcap");
    zero_frame_bomb(&held, 1, 3);
    let m = irbeacon_measured(&["info", "--json", "--pixels", p(&held)], None, 120);
    assert!(m.output.status.success(), "{}", stderr(&m.output));
    assert!(
        m.peak_mib < 300.0,
        "{:.0} MiB: the 192 MiB chunk was held twice",
        m.peak_mib
    );
    bounded(&m, "info --pixels of one held 192 MiB chunk");
    let json = dir.path().join("r.json");
    let m = irbeacon_measured(&["decode", p(&one), "--json", p(&json), "-q"], None, 180);
    assert!(m.output.status.success(), "{}", stderr(&m.output));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(r["frames"], 15);
    bounded(&m, "decode of the one-chunk bomb");
}

/// Makes a device node or FIFO of our own in `dir` (`kind`: `full` c 1 7, `null` c 1 3,
/// `zero` c 1 5, `urandom` c 1 9, `fifo`, `block` b 7 250); `None` where this user may not.
fn node(dir: &Path, kind: &str) -> Option<PathBuf> {
    let path = dir.join(kind);
    let mut c = if kind == "fifo" {
        let mut c = std::process::Command::new("mkfifo");
        c.args(["-m", "666"]).arg(&path);
        c
    } else {
        let (t, major, minor) = match kind {
            "full" => ("c", "1", "7"),
            "null" => ("c", "1", "3"),
            "zero" => ("c", "1", "5"),
            "urandom" => ("c", "1", "9"),
            _ => ("b", "7", "250"),
        };
        let mut c = std::process::Command::new("mknod");
        c.args(["-m", "666"]).arg(&path).args([t, major, minor]);
        c
    };
    let ok = c
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!("SKIP: cannot make a {kind} node here (needs root)");
    }
    ok.then_some(path)
}

fn kind(path: &Path) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    match std::fs::symlink_metadata(path) {
        Err(_) => "missing",
        Ok(m) if m.file_type().is_symlink() => "link",
        Ok(m) if m.file_type().is_char_device() => "char device",
        Ok(m) if m.file_type().is_fifo() => "fifo",
        Ok(m) if m.file_type().is_block_device() => "block device",
        Ok(m) if m.is_file() => "file",
        Ok(_) => "other",
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A small capture of our own (the shared plain fixture, copied).
fn capture(dir: &Path) -> PathBuf {
    let c = dir.join("x.mcap");
    std::fs::copy(crate::util::shared_fixture("plain.mcap"), &c).unwrap();
    c
}

/// Reads a FIFO on a thread (so that a writer can open it) and returns what came.
fn fifo_reader(fifo: &Path) -> std::thread::JoinHandle<Vec<u8>> {
    let fifo = fifo.to_path_buf();
    std::thread::spawn(move || std::fs::read(fifo).unwrap())
}

#[test]
fn outputs_never_replace_devices_fifos_or_links_and_never_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let x = capture(d);
    let xs = p(&x);
    // Character devices: written in place, a full one is an error, both stay devices.
    if let (Some(full), Some(null)) = (node(d, "full"), node(d, "null")) {
        for opt in ["--json", "--annotate", "--events"] {
            // (The capture's decode may have no event to write: --events then writes nothing.)
            if opt != "--events" {
                let o = irbeacon(&["decode", xs, opt, p(&full), "-q"]);
                assert_eq!(o.status.code(), Some(2), "{opt} full: {}", stderr(&o));
                assert!(
                    stderr(&o).contains("No space left"),
                    "{opt}: {}",
                    stderr(&o)
                );
                assert_eq!(kind(&full), "char device", "{opt}");
            }
            let o = irbeacon(&["decode", xs, opt, p(&null), "-q"]);
            assert!(o.status.success(), "{opt} null: {}", stderr(&o));
            assert_eq!(kind(&null), "char device", "{opt}");
        }
        let o = irbeacon(&[
            "simulate",
            "standstill",
            "--seconds",
            "0.05",
            "-o",
            p(&full),
        ]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert_eq!(kind(&full), "char device");
    }
    // A FIFO behind a link (as /dev/stdout is in a pipe): the reader gets the whole output,
    // the link and the FIFO stay what they were, for every output.
    if let Some(fifo) = node(d, "fifo") {
        let link = d.join("out-link");
        std::os::unix::fs::symlink(&fifo, &link).unwrap();
        for (opt, magic) in [
            ("--annotate", &b"\x89MCAP0\r\n"[..]),
            ("--json", b"{"),
            ("--events", b""),
        ] {
            let reader = fifo_reader(&fifo);
            let o = irbeacon(&["decode", xs, opt, p(&link), "-q"]);
            assert!(o.status.success(), "{opt}: {}", stderr(&o));
            let got = reader.join().unwrap();
            assert!(
                got.starts_with(magic),
                "{opt}: {:?}",
                &got[..got.len().min(16)]
            );
            assert_eq!((kind(&link), kind(&fifo)), ("link", "fifo"), "{opt}");
        }
        let reader = fifo_reader(&fifo);
        let o = irbeacon(&[
            "simulate",
            "standstill",
            "--seconds",
            "0.05",
            "-o",
            p(&link),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let got = reader.join().unwrap();
        assert!(got.starts_with(b"\x89MCAP0\r\n") && got.ends_with(b"\x89MCAP0\r\n"));
        assert_eq!((kind(&link), kind(&fifo)), ("link", "fifo"));
    }
    if let Some(block) = node(d, "block") {
        let o = irbeacon(&["decode", xs, "--json", p(&block)]);
        assert_eq!(o.status.code(), Some(2));
        assert!(stderr(&o).contains("block device"), "{}", stderr(&o));
        assert_eq!(kind(&block), "block device");
    }
    // A link to a regular file: every output writes its target and keeps the link.
    for opt in ["--json", "--annotate", "--events"] {
        let target = d.join(format!("target{opt}"));
        let link = d.join(format!("link{opt}"));
        std::fs::write(&target, b"old").unwrap();
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let o = irbeacon(&["decode", xs, opt, p(&link), "-q"]);
        assert!(o.status.success(), "{opt}: {}", stderr(&o));
        assert_eq!(kind(&link), "link", "{opt}");
        assert_ne!(std::fs::read(&target).unwrap(), b"old", "{opt}");
    }
    // `-` is standard output only where the option says so (--events); elsewhere refused,
    // and no file named `-` appears.
    let here = tempfile::tempdir().unwrap();
    for args in [
        vec!["decode", xs, "--json", "-"],
        vec!["decode", xs, "--annotate", "-"],
        vec!["simulate", "standstill", "--seconds", "0.05", "-o", "-"],
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_irbeacon"))
            .args(&args)
            .current_dir(here.path())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            stderr(&o).contains("standard output"),
            "{args:?}: {}",
            stderr(&o)
        );
    }
    assert!(names(here.path()).is_empty(), "{:?}", names(here.path()));
    let o = irbeacon(&["decode", xs, "--events", "-", "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // An output that is an input of any kind is refused, and the input stays as it was.
    let sc = d.join("sc.toml");
    let o = irbeacon(&["simulate", "--print-scenario", "standstill"]);
    std::fs::write(&sc, &o.stdout).unwrap();
    let ids = d.join("ids.txt");
    std::fs::write(&ids, "000100110010\n").unwrap();
    let sc_link = d.join("sc-link.toml");
    std::os::unix::fs::symlink(&sc, &sc_link).unwrap();
    for (args, input) in [
        (vec!["simulate", "--scenario", p(&sc), "-o", p(&sc)], &sc),
        (
            vec!["simulate", "--scenario", p(&sc), "-o", p(&sc_link)],
            &sc,
        ),
        (
            vec!["simulate", "--scenario", p(&sc), "--calibration", p(&sc)],
            &sc,
        ),
        (
            vec!["decode", xs, "--ids-file", p(&ids), "--json", p(&ids)],
            &ids,
        ),
        (
            vec!["decode", xs, "--ids-file", p(&ids), "--events", p(&ids)],
            &ids,
        ),
        (vec!["decode", xs, "--annotate", xs], &x),
    ] {
        let before = std::fs::read(input).unwrap();
        let o = irbeacon(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains("refusing"), "{args:?}: {}", stderr(&o));
        assert_eq!(std::fs::read(input).unwrap(), before, "{args:?}");
    }
}

/// Sends `signal` to `child` (ours).
#[allow(unsafe_code)]
fn signal(child: &std::process::Child, signal: i32) {
    // SAFETY: a signal to our own child, which has not been reaped.
    let r = unsafe { libc::kill(child.id() as libc::pid_t, signal) };
    assert_eq!(r, 0);
}

/// `command` with SIGINT and SIGTERM at their default actions in the child: a shell that
/// starts the tests in the background (`cmd &` without job control) has them ignored, and an
/// ignored signal stays ignored across exec, which would test the shell, not the tool.
#[allow(unsafe_code)]
fn with_default_signals(command: &mut std::process::Command) -> &mut std::process::Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: `signal` is async-signal-safe, as `pre_exec` requires; nothing else runs
    // between fork and exec.
    unsafe {
        command.pre_exec(|| {
            for sig in [libc::SIGINT, libc::SIGTERM] {
                if libc::signal(sig, libc::SIG_DFL) == libc::SIG_ERR {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        })
    }
}

#[test]
fn interrupted_runs_leave_no_temporary_file_and_the_old_outputs_whole() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A long simulation killed while it writes: the old capture stays, nothing else appears.
    for sig in [libc::SIGKILL, libc::SIGTERM, libc::SIGINT] {
        let out = d.join("run.mcap");
        std::fs::write(&out, b"old capture").unwrap();
        let mut child = with_default_signals(&mut Command::new(env!("CARGO_BIN_EXE_irbeacon")))
            .args(["simulate", "standstill", "--seconds", "60", "-o"])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        // While it runs the capture is written where nobody sees it.
        assert_eq!(names(d), ["run.mcap"], "while running");
        signal(&child, sig);
        let status = child.wait().unwrap();
        assert!(!status.success());
        assert_eq!(names(d), ["run.mcap"], "after signal {sig}");
        assert_eq!(std::fs::read(&out).unwrap(), b"old capture", "signal {sig}");
    }
    // A live decode with an existing events file: killed, the old events stay as they were;
    // ended by SIGTERM (its normal end), the new events replace them, whole lines.
    for sig in [libc::SIGKILL, libc::SIGTERM] {
        let events = d.join("events.jsonl");
        std::fs::write(&events, b"{\"old\":1}\n").unwrap();
        let mut child = with_default_signals(&mut Command::new(env!("CARGO_BIN_EXE_irbeacon")))
            .args(["decode", "-", "--size", "64x48", "--fps", "100", "--events"])
            .arg(&events)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut stdin = child.stdin.take().unwrap();
        for _ in 0..50 {
            stdin.write_all(&[0u8; 64 * 48]).unwrap();
        }
        stdin.flush().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(800));
        assert_eq!(
            names(d).iter().filter(|n| n.contains("events")).count(),
            1,
            "{:?}",
            names(d)
        );
        signal(&child, sig);
        let status = child.wait().unwrap();
        drop(stdin);
        let text = std::fs::read_to_string(&events).unwrap();
        if sig == libc::SIGKILL {
            assert!(!status.success());
            assert_eq!(text, "{\"old\":1}\n");
        } else {
            assert!(status.success(), "{status:?}");
            assert!(!text.contains("old"), "{text}");
            for line in text.lines() {
                serde_json::from_str::<serde_json::Value>(line).unwrap();
            }
        }
        assert_eq!(names(d), ["events.jsonl", "run.mcap"], "signal {sig}");
    }
}

#[test]
fn a_closed_or_full_standard_output_ends_quietly_never_a_panic() {
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let x = capture(dir.path());
    let cases: [&[&str]; 5] = [
        &["info", "--json", p(&x)],
        &["info", p(&x)],
        &["codebook"],
        &["codebook", "--bits", "16", "--json"],
        &["simulate", "--print-scenario", "standstill"],
    ];
    for args in cases {
        // A pipe whose reader is gone before the first write: every write is EPIPE.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let o = Command::new(env!("CARGO_BIN_EXE_irbeacon"))
            .args(args)
            .stdout(Stdio::from(writer))
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(141), "{args:?}: {e}");
        assert!(e.is_empty(), "{args:?}: {e}");
        // A full standard output: an error that says so.
        if let Some(full) = node(dir.path(), "full") {
            let o = Command::new(env!("CARGO_BIN_EXE_irbeacon"))
                .args(args)
                .stdout(std::fs::OpenOptions::new().write(true).open(&full).unwrap())
                .output()
                .unwrap();
            let e = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
            assert!(
                e.contains("cannot write standard output") && !e.contains("panicked"),
                "{args:?}: {e}"
            );
            std::fs::remove_file(full).unwrap();
        }
    }
}

#[test]
fn side_files_without_end_are_refused_in_bounded_time_and_memory() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let Some(zero) = node(d, "zero") else {
        return;
    };
    let x = capture(d);
    // Links give the endless stream the names the commands expect.
    let link = |name: &str| {
        let l = d.join(name);
        std::os::unix::fs::symlink(&zero, &l).unwrap();
        l
    };
    let (map, yaml, toml, mount) = (
        link("map.geojson"),
        link("camera.yaml"),
        link("camera.toml"),
        link("mount.toml"),
    );
    let good_map = d.join("good.csv");
    std::fs::write(&good_map, "id,x,y,z\n000100110010,1,2,3\n").unwrap();
    let o = d.join("o.mcap");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["decode", p(&x), "--ids-file", p(&zero)],
            "identifier file",
        ),
        (
            vec!["simulate", "--scenario", p(&zero), "-o", p(&o)],
            "scenario",
        ),
        (vec!["localize", p(&x), "--map", p(&map)], "beacon map"),
        (
            vec![
                "localize",
                p(&x),
                "--map",
                p(&good_map),
                "--camera",
                p(&toml),
            ],
            "camera file",
        ),
        (
            vec![
                "localize",
                p(&x),
                "--map",
                p(&good_map),
                "--camera",
                p(&yaml),
                "--mount",
                p(&mount),
            ],
            "mount file",
        ),
        (
            vec!["decode", p(&x), "--reference", p(&zero)],
            "reference patch",
        ),
    ];
    for (args, what) in cases {
        let m = irbeacon_measured(&args, None, 60);
        assert_eq!(m.output.status.code(), Some(2), "{args:?}");
        let e = stderr(&m.output);
        assert!(e.contains(what), "{args:?}: {e}");
        bounded(&m, &format!("{args:?}"));
        assert!(m.seconds < 20.0, "{args:?}: {:.1} s", m.seconds);
    }
}

#[test]
fn streams_that_are_not_captures_fail_after_8_bytes_and_captures_spool_to_disk() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for k in ["zero", "urandom"] {
        let Some(n) = node(d, k) else {
            return;
        };
        for cmd in ["decode", "info"] {
            let m = irbeacon_measured(&[cmd, p(&n)], None, 30);
            assert_eq!(m.output.status.code(), Some(2));
            assert!(
                stderr(&m.output).contains("not an MCAP file"),
                "{}",
                stderr(&m.output)
            );
            bounded(&m, &format!("{cmd} {k}"));
        }
    }
    // A FIFO fed zeros without end.
    let Some(fifo) = node(d, "fifo") else {
        return;
    };
    let feeder = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut f = std::fs::OpenOptions::new().write(true).open(fifo).unwrap();
            let zeros = vec![0u8; 1 << 16];
            // Ends when the reader has gone (EPIPE).
            while f.write_all(&zeros).is_ok() {}
        })
    };
    let m = irbeacon_measured(&["decode", p(&fifo)], None, 30);
    feeder.join().unwrap();
    assert_eq!(m.output.status.code(), Some(2));
    assert!(stderr(&m.output).contains("not an MCAP file"));
    bounded(&m, "decode of a FIFO of zeros");
    // A real capture through the FIFO: 120 MB of uncompressed frames is copied to a temporary
    // file, not into memory, and read from there.
    let big = d.join("big.mcap");
    let opts = beacon_capture::WriterOptions {
        compression: beacon_capture::Compression::None,
        ..Default::default()
    };
    let mut w = beacon_capture::CaptureWriter::create(&big, &opts).unwrap();
    let px = vec![7u8; 1600 * 1200];
    for k in 0..64u64 {
        w.write_frame(1_000_000_000 + k * 10_000_000, 1600, 1200, 1600, &px)
            .unwrap();
    }
    w.finish().unwrap();
    let feeder = {
        let (fifo, big) = (fifo.clone(), big.clone());
        std::thread::spawn(move || {
            let mut f = std::fs::OpenOptions::new().write(true).open(fifo).unwrap();
            f.write_all(&std::fs::read(big).unwrap()).unwrap();
        })
    };
    let m = irbeacon_measured(&["info", "--json", p(&fifo)], None, 60);
    feeder.join().unwrap();
    assert!(m.output.status.success(), "{}", stderr(&m.output));
    let v: serde_json::Value = serde_json::from_str(&stdout(&m.output)).unwrap();
    assert_eq!(v["frames"], 64);
    assert!(
        m.peak_mib < 100.0,
        "{:.0} MiB: the stream was held in memory",
        m.peak_mib
    );
}

#[test]
fn crash_inputs_the_fuzz_campaign_found_end_cleanly_within_1_gib() {
    // Each file of fuzz/regressions/mcap made a reader fail once; under a 1 GiB address-space
    // limit (irbeacon_bounded) they must now end with a clean error. The first: a schema
    // record claiming a 4 GiB name, which the mcap crate reserved before reading it.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions/mcap");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        for cmd in ["info", "decode"] {
            let o = crate::util::irbeacon_bounded(&[cmd, "--allow-truncated", p(&path)]);
            assert!(
                o.status.code().is_some_and(|c| c == 0 || c == 2),
                "{cmd} {}: {:?} {}",
                path.display(),
                o.status,
                stderr(&o)
            );
        }
        n += 1;
    }
    assert!(n >= 1);
}

#[test]
fn a_frame_of_many_blobs_decodes_in_bounded_time_and_memory() {
    // Item 4: one 1024x1024 frame of 2x2 dots every 4 px (65 536 blobs), 1.9 KB as PNG.
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("dots");
    std::fs::create_dir(&frames).unwrap();
    let side = 1024u32;
    let img = image::GrayImage::from_fn(side, side, |x, y| {
        image::Luma([if x % 4 < 2 && y % 4 < 2 { 255 } else { 0 }])
    });
    img.save(frames.join("000000.png")).unwrap();
    for mode in ["paper", "robust"] {
        let m = irbeacon_measured(&["decode", p(&frames), "--mode", mode], None, 60);
        assert!(m.output.status.success(), "{mode}: {}", stderr(&m.output));
        bounded(&m, &format!("65 536 blobs, {mode} mode"));
        // The blobs were all seen: tracked (up to the cap) or counted.
        assert!(
            stdout(&m.output).contains("1 frames"),
            "{}",
            stdout(&m.output)
        );
    }
}
