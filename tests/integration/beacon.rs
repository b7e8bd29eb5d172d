//! `irbeacon beacon ...` end to end against `irbeacon beacon emulate` over a real pty.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use beacon_core::{Id, Symbol};
use beacon_link::emulator::Pty;
use beacon_link::{SerialTransport, Transport};
use beacon_proto::{Deframer, Error as ProtoError, Response};

use crate::util::{irbeacon, stderr, stdout};

/// A running `irbeacon beacon emulate --trace`, killed on drop.
struct Emulated {
    child: Child,
    path: String,
    trace: Arc<Mutex<Vec<String>>>,
}

impl Emulated {
    fn start(extra: &[&str]) -> Emulated {
        let mut child = Command::new(env!("CARGO_BIN_EXE_irbeacon"))
            .args(["beacon", "emulate", "--trace"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start the emulator");
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut path = String::new();
        out.read_line(&mut path).unwrap();
        let path = path.trim().to_owned();
        assert!(
            path.starts_with("/dev/"),
            "first line is the pty path: {path:?}"
        );
        let trace = Arc::new(Mutex::new(Vec::new()));
        let sink = trace.clone();
        std::thread::spawn(move || {
            for line in out.lines().map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        Emulated { child, path, trace }
    }

    fn beacon(&self, args: &[&str]) -> std::process::Output {
        let mut all = vec!["beacon", "--port", &self.path];
        all.extend_from_slice(args);
        irbeacon(&all)
    }

    fn info(&self) -> serde_json::Value {
        let o = self.beacon(&["info", "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_str(&stdout(&o)).unwrap()
    }
}

impl Drop for Emulated {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn field<'a>(line: &'a str, key: &str) -> &'a str {
    line.split(' ')
        .find_map(|f| f.strip_prefix(key))
        .unwrap_or_else(|| panic!("{key} in {line}"))
}

#[test]
fn set_id_reads_back_and_the_emulated_scheduler_switches_to_it() {
    let emu = Emulated::start(&[]);
    let i = emu.info();
    // Never configured: no identifier (the unconfigured pattern), never a deployment id.
    assert_eq!(i["id"], serde_json::Value::Null);
    assert_eq!(i["configured"], false);
    assert_eq!(i["store"], "blank");
    assert_eq!(i["mode"], "run");
    assert_eq!(i["reset_reason"], "power-on");

    let o = emu.beacon(&["set-id", "010100100110"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let i = emu.info();
    assert_eq!(i["id"], "010100100110");
    assert_eq!(i["unsaved"], true);
    let o = emu.beacon(&["set-period", "20"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(emu.info()["bit_period_us"], 20_000);

    // Two loops of 12 bits at 20 ms.
    std::thread::sleep(Duration::from_millis(600));
    let new = Id::parse("010100100110").unwrap();
    let trace = emu.trace.lock().unwrap().clone();
    let after: Vec<&String> = trace
        .iter()
        .filter(|l| l.contains("id=010100100110"))
        .collect();
    assert!(after.len() >= 12, "{trace:#?}");
    let mut t_prev = 0u64;
    for l in &after {
        let bit: usize = field(l, "bit=").parse().unwrap();
        let mask = u16::from_str_radix(field(l, "mask=0x"), 16).unwrap();
        assert_eq!(mask, Symbol::from_bit(new.bit(bit)).mask(), "{l}");
        let t: u64 = field(l, "t_us=").parse().unwrap();
        assert!(t >= t_prev, "{l}");
        t_prev = t;
    }
    // The unconfigured pattern is not shown any more after the switch.
    let last_old = trace.iter().rposition(|l| l.contains("id=none")).unwrap();
    let first_new = trace
        .iter()
        .position(|l| l.contains("id=010100100110"))
        .unwrap();
    assert!(last_old < first_new);
}

#[test]
fn bad_requests_exit_2_with_the_reason_and_change_nothing() {
    let emu = Emulated::start(&[]);
    let o = emu.beacon(&["set-period", "5"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("out of range 10000..=1000000"),
        "{}",
        stderr(&o)
    );
    let o = emu.beacon(&["brightness", "150"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("brightness (%) 150 is out of range"),
        "{}",
        stderr(&o)
    );
    let o = emu.beacon(&["set-id", "010101010101"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("periodic"), "{}", stderr(&o));
    let o = emu.beacon(&["test", "0x1FFFF"]);
    assert_eq!(o.status.code(), Some(2));
    let i = emu.info();
    assert_eq!(
        (i["bit_period_us"].as_u64(), i["brightness"].as_u64()),
        (Some(70_000), Some(100))
    );

    let o = emu.beacon(&["test", "0b1000000000000001"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(emu.info()["mode"]["test"], 0x8001);
    assert_eq!(emu.info()["shown_mask"], 0x8001);
    let o = emu.beacon(&["run"]);
    assert!(o.status.success());
    assert_eq!(emu.info()["mode"], "run");
}

#[test]
fn garbage_and_truncated_frames_are_answered_with_errors() {
    let emu = Emulated::start(&[]);
    let mut port = SerialTransport::open(&emu.path).unwrap();
    // A truncated frame, random garbage, an over-long run, each ended by a delimiter.
    port.send(&[0x06, 0x01, 0x00]).unwrap();
    port.send(&[0x31, 0x7F, 0xC4, 0x02, 0x00]).unwrap();
    port.send(&[0x41; 200]).unwrap();
    port.send(&[0x00]).unwrap();
    let mut errors = Vec::new();
    let mut d = Deframer::new();
    let deadline = Instant::now() + Duration::from_secs(3);
    while errors.len() < 3 && Instant::now() < deadline {
        let mut buf = [0u8; 256];
        let n = port.recv(&mut buf, Duration::from_millis(100)).unwrap();
        for &b in &buf[..n] {
            if let Some(f) = d.push(b) {
                let f = f.unwrap();
                match Response::parse(&f).unwrap() {
                    Response::Error(e) => errors.push((f.seq(), e)),
                    other => panic!("{other:?}"),
                }
            }
        }
    }
    assert_eq!(errors.len(), 3, "{errors:?}");
    assert!(
        matches!(errors[0], (0, ProtoError::Cobs { .. })),
        "{errors:?}"
    );
    assert!(
        matches!(errors[2], (0, ProtoError::Oversized { len: 200, .. })),
        "{errors:?}"
    );
    drop(port);
    // Still running, state untouched.
    assert_eq!(emu.info()["id"], serde_json::Value::Null);
}

#[test]
fn saved_configuration_survives_an_emulator_restart() {
    let dir = tempfile::tempdir().unwrap();
    let flash = dir.path().join("beacon.flash");
    let flash_arg = flash.to_str().unwrap();
    {
        let emu = Emulated::start(&["--flash", flash_arg]);
        assert_eq!(emu.info()["store"], "blank");
        assert!(emu.beacon(&["set-id", "000101010100"]).status.success());
        assert!(emu.beacon(&["brightness", "40"]).status.success());
        let o = emu.beacon(&["save"]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(emu.info()["unsaved"], false);
        // Unsaved change then reset: the saved one comes back.
        assert!(emu.beacon(&["brightness", "90"]).status.success());
        let o = emu.beacon(&["reset"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let i = emu.info();
        assert_eq!(
            (i["brightness"].as_u64(), i["reset_reason"].as_str()),
            (Some(40), Some("requested"))
        );
    }
    // The flash image is the two log sectors.
    assert_eq!(std::fs::metadata(&flash).unwrap().len(), 8192);
    let emu = Emulated::start(&["--flash", flash_arg]);
    let i = emu.info();
    assert_eq!(
        (i["id"].as_str(), i["store"].as_str()),
        (Some("000101010100"), Some("loaded"))
    );
    drop(emu);
    // Nothing valid in the image: corrupt, and no deployment identifier.
    std::fs::write(&flash, vec![0x5Au8; 8192]).unwrap();
    let emu = Emulated::start(&["--flash", flash_arg]);
    let i = emu.info();
    assert_eq!(
        (i["id"].as_str(), i["store"].as_str()),
        (None, Some("corrupt"))
    );
    drop(emu);
    // A file that is no flash image: the emulator refuses it and says why.
    std::fs::write(&flash, b"not a record").unwrap();
    let o = irbeacon(&["beacon", "emulate", "--flash", flash_arg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("has 12 bytes, a flash image has 8192"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn an_unconfigured_emulator_alternates_its_symbols_every_bit() {
    let emu = Emulated::start(&[]);
    std::thread::sleep(Duration::from_millis(600));
    let trace = emu.trace.lock().unwrap().clone();
    let lines: Vec<&String> = trace.iter().filter(|l| l.contains("id=none")).collect();
    assert!(lines.len() >= 6, "{trace:#?}");
    let mut gaps = Vec::new();
    let mut t_prev = None;
    for (k, l) in lines.iter().enumerate() {
        let mask = u16::from_str_radix(field(l, "mask=0x"), 16).unwrap();
        let bit: u64 = field(l, "bit=").parse().unwrap();
        let t: u64 = field(l, "t_us=").parse().unwrap();
        assert_eq!(
            mask,
            Symbol::from_bit(beacon_core::unconfigured_bit(bit)).mask(),
            "{l}"
        );
        if k > 0 {
            // A line is written at every change: consecutive lines show the other symbol.
            assert_ne!(field(lines[k - 1], "mask=0x"), field(l, "mask=0x"), "{l}");
        }
        if let Some(tp) = t_prev {
            assert!(t > tp, "{l}");
            gaps.push(t - tp);
        }
        t_prev = Some(t);
    }
    // One change a bit period. The emulator runs on a loaded host's clock, so single wake-ups
    // may be late; the typical gap is the 70 ms bit.
    gaps.sort_unstable();
    let median = gaps[gaps.len() / 2];
    assert!((60_000..=80_000).contains(&median), "{gaps:?}");
}

/// Serves a pty with `answer(request wire bytes) -> reply bytes` until dropped.
struct FakeBeacon {
    path: String,
    stop: Arc<std::sync::atomic::AtomicBool>,
}

impl FakeBeacon {
    fn start(answer: fn(&[u8]) -> Vec<u8>) -> FakeBeacon {
        use std::io::{Read, Write};
        let pty = Pty::open().unwrap();
        let path = pty.path.clone();
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stop2 = stop.clone();
        std::thread::spawn(move || {
            let Pty {
                mut master, slave, ..
            } = pty;
            let mut buf = [0u8; 256];
            let mut frame = Vec::new();
            beacon_link::serialport::SerialPort::set_timeout(
                &mut master,
                Duration::from_millis(20),
            )
            .unwrap();
            while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
                let n = master.read(&mut buf).unwrap_or(0);
                for &b in &buf[..n] {
                    frame.push(b);
                    if b == 0 {
                        if frame.len() > 1 {
                            let _ = master.write_all(&answer(&frame));
                        }
                        frame.clear();
                    }
                }
            }
            drop(slave);
        });
        FakeBeacon { path, stop }
    }
}

impl Drop for FakeBeacon {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// A frame of protocol `version` (COBS, CRC, delimiter) with `kind` and `seq`.
fn frame(version: u8, kind: u8, seq: u8, payload: &[u8]) -> Vec<u8> {
    let mut raw = Vec::from([version, kind, seq]);
    raw.extend_from_slice(payload);
    let crc = beacon_proto::crc16(&raw).to_le_bytes();
    raw.extend_from_slice(&crc);
    let mut w = [0u8; 64];
    let n = beacon_proto::cobs::encode(&raw, &mut w).unwrap();
    let mut v = w[..n].to_vec();
    v.push(0);
    v
}

#[test]
fn a_beacon_of_another_protocol_version_is_named_as_such() {
    // A version-1 beacon (firmware 0.1) answers "done" in its own version.
    let fake = FakeBeacon::start(|_| frame(1, 0x82, 0, &[]));
    let o = irbeacon(&[
        "beacon",
        "--port",
        &fake.path,
        "--timeout-ms",
        "200",
        "info",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains(
            "speaks configuration protocol version 1, this irbeacon speaks version 2: update \
             the beacon's firmware"
        ),
        "{}",
        stderr(&o)
    );
}

#[test]
fn the_beacons_own_reason_reaches_the_user() {
    // A beacon that cannot read anything we send (its answer: a CRC error, seq 0).
    fn crc_error(_: &[u8]) -> Vec<u8> {
        let mut p = [0u8; 13];
        p[0] = 5; // BadCrc
        frame(2, 0xFF, 0, &p)
    }
    let fake = FakeBeacon::start(crc_error);
    let o = irbeacon(&[
        "beacon",
        "--port",
        &fake.path,
        "--timeout-ms",
        "200",
        "brightness",
        "20",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("could not read the brightness request (3 attempt(s)): CRC mismatch"),
        "{e}"
    );
    assert!(!e.contains("plugged in"), "{e}");
    // Reset is sent once and says so when no answer comes.
    let silent = FakeBeacon::start(|_| Vec::new());
    let o = irbeacon(&[
        "beacon",
        "--port",
        &silent.path,
        "--timeout-ms",
        "100",
        "reset",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("it was not sent again"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn silence_is_a_clear_timeout_after_retries() {
    // A pty nobody serves.
    let pty = Pty::open().unwrap();
    let path = pty.path.clone();
    let o = irbeacon(&[
        "beacon",
        "--port",
        &path,
        "--timeout-ms",
        "50",
        "--retries",
        "1",
        "info",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains(&format!(
            "no beacon answered on {path}: 2 attempt(s) of 50 ms"
        )),
        "{e}"
    );
    let o = irbeacon(&["beacon", "--port", "/dev/irbeacon-does-not-exist", "info"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/dev/irbeacon-does-not-exist"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn list_runs_without_a_beacon() {
    let o = irbeacon(&["beacon", "list"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.lines()
            .all(|l| l.starts_with("serial ") || l.starts_with("hid ")),
        "{out}"
    );
    if out.is_empty() {
        assert!(stderr(&o).contains("no beacon found"), "{}", stderr(&o));
    }
}

#[test]
fn without_a_beacon_auto_detect_and_hid_fail_clearly() {
    let o = irbeacon(&["beacon", "info"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no beacon found"), "{}", stderr(&o));
    let o = irbeacon(&["beacon", "--serial", "E6614103E72B5C2F", "info"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("no beacon with serial number E6614103E72B5C2F"),
        "{}",
        stderr(&o)
    );
    let o = irbeacon(&["beacon", "--hid", "info"]);
    assert_eq!(o.status.code(), Some(2));
    // Either hidapi cannot start here, or it finds no beacon's HID interface.
    assert!(
        stderr(&o).starts_with("error: HID") || stderr(&o).contains("no HID device"),
        "{}",
        stderr(&o)
    );
}
