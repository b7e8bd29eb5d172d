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
    assert_eq!(i["id"], "000100110010");
    assert_eq!(i["store"], "blank");
    assert_eq!(i["mode"], "run");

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
    // The old code is not shown any more after the switch.
    let last_old = trace
        .iter()
        .rposition(|l| l.contains("id=000100110010"))
        .unwrap();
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
    assert_eq!(emu.info()["id"], "000100110010");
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
        assert!(emu.beacon(&["reset"]).status.success());
        assert_eq!(emu.info()["brightness"], 40);
    }
    let emu = Emulated::start(&["--flash", flash_arg]);
    let i = emu.info();
    assert_eq!(
        (i["id"].as_str(), i["store"].as_str()),
        (Some("000101010100"), Some("loaded"))
    );
    drop(emu);
    std::fs::write(&flash, b"not a record").unwrap();
    let emu = Emulated::start(&["--flash", flash_arg]);
    let i = emu.info();
    assert_eq!(
        (i["id"].as_str(), i["store"].as_str()),
        (Some("000100110010"), Some("corrupt"))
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
    let o = irbeacon(&["beacon", "--hid", "info"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).starts_with("error: HID"), "{}", stderr(&o));
}
