//! The stable bounded harness: replays the committed corpus and the crash regressions through
//! every target, then mutates the corpus ([`crate::mutate`]) for a fixed time per target.
//!
//! It needs no nightly toolchain and no coverage instrumentation, so CI runs it from the normal
//! debug build. A panic fails the run; so does one input that runs longer than the hang limit
//! (a watchdog thread ends the process), and the input that did it is written to the failure
//! folder to be replayed with `fuzz-smoke --replay FILE --target NAME`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use beacon_sim::rng::SplitMix;

use crate::{mutate::mutate, seeds, Target};

/// The files of `dir` (not recursive), sorted by name; none when it does not exist.
pub fn read_dir_inputs(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .filter_map(|p| std::fs::read(&p).ok().map(|d| (p, d)))
        .collect();
    out.sort();
    out
}

/// The seeds of `target`: its committed corpus, its regressions, and the writer-made seeds.
pub fn seeds_of(target: &Target) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = Vec::new();
    for dir in [crate::corpus_dir(), crate::regressions_dir()] {
        for (p, d) in read_dir_inputs(&dir.join(target.name)) {
            out.push((p.display().to_string(), d));
        }
    }
    for (i, d) in seeds::for_target(target.name).into_iter().enumerate() {
        // The committed corpus holds copies of most (`writer-N`).
        if !out.iter().any(|(_, o)| *o == d) {
            out.push((format!("writer seed {i}"), d));
        }
    }
    out
}

/// What one target's run did.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetRun {
    /// Inputs run (seeds and mutations).
    pub execs: u64,
    /// Wall time.
    pub seconds: f64,
    /// The inputs that panicked, as written to the failure folder.
    pub failures: Vec<PathBuf>,
}

/// Shared with the watchdog: when the current input started (ms since the harness started,
/// `u64::MAX` between inputs) and the input itself.
#[derive(Debug)]
struct Watch {
    started_ms: AtomicU64,
    input: Mutex<(String, Vec<u8>)>,
}

/// The harness: failure folder, hang limit and the watchdog's view.
#[derive(Debug)]
pub struct Harness {
    failures: PathBuf,
    watch: Arc<Watch>,
    epoch: Instant,
}

impl Harness {
    /// A harness that writes failing inputs under `failures` and ends the process when one
    /// input runs longer than `hang_limit`.
    pub fn new(failures: PathBuf, hang_limit: Duration) -> Harness {
        let watch = Arc::new(Watch {
            started_ms: AtomicU64::new(u64::MAX),
            input: Mutex::new((String::new(), Vec::new())),
        });
        let epoch = Instant::now();
        let w = Arc::clone(&watch);
        let dir = failures.clone();
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(200));
            let start = w.started_ms.load(Ordering::SeqCst);
            let now = epoch.elapsed().as_millis() as u64;
            if start != u64::MAX && now.saturating_sub(start) > hang_limit.as_millis() as u64 {
                let (target, data) = w.input.lock().map(|g| g.clone()).unwrap_or_default();
                let path = save(&dir, &format!("hang-{target}"), &data);
                eprintln!(
                    "fuzz-smoke: HANG: target {target}: one input ran over {} s; written to {}",
                    hang_limit.as_secs(),
                    path.display()
                );
                std::process::exit(2);
            }
        });
        Harness {
            failures,
            watch,
            epoch,
        }
    }

    /// Runs `target` on `data`; on a panic writes the input to the failure folder and returns
    /// its path.
    pub fn run_one(&self, target: &Target, data: &[u8]) -> Option<PathBuf> {
        if let Ok(mut g) = self.watch.input.lock() {
            g.0.clear();
            g.0.push_str(target.name);
            g.1.clear();
            g.1.extend_from_slice(data);
        }
        self.watch
            .started_ms
            .store(self.epoch.elapsed().as_millis() as u64, Ordering::SeqCst);
        let r = catch_unwind(AssertUnwindSafe(|| (target.run)(data)));
        self.watch.started_ms.store(u64::MAX, Ordering::SeqCst);
        match r {
            Ok(()) => None,
            Err(_) => {
                let path = save(&self.failures, &format!("crash-{}", target.name), data);
                eprintln!(
                    "fuzz-smoke: CRASH: target {}: input written to {}",
                    target.name,
                    path.display()
                );
                Some(path)
            }
        }
    }

    /// Replays the seeds of `target`, then mutates them until `budget` is spent (from the
    /// start of the replay). Stops at the first failure.
    pub fn run_target(&self, target: &Target, budget: Duration, seed: u64) -> TargetRun {
        let start = Instant::now();
        let seeds = seeds_of(target);
        let mut run = TargetRun {
            execs: 0,
            seconds: 0.0,
            failures: Vec::new(),
        };
        for (_, d) in &seeds {
            run.execs += 1;
            if let Some(p) = self.run_one(target, d) {
                run.failures.push(p);
            }
        }
        let mut rng = SplitMix::new(seed, fnv(target.name.as_bytes()));
        let mut input = Vec::new();
        while run.failures.is_empty() && start.elapsed() < budget && !seeds.is_empty() {
            for _ in 0..16 {
                let base = &seeds[rng.below(seeds.len() as u64) as usize].1;
                let other = &seeds[rng.below(seeds.len() as u64) as usize].1;
                input.clear();
                input.extend_from_slice(base);
                // Stack a few rounds so that inputs drift further from the seeds.
                for _ in 0..=rng.below(3) {
                    mutate(&mut input, other, target.max_len, &mut rng);
                }
                run.execs += 1;
                if let Some(p) = self.run_one(target, &input) {
                    run.failures.push(p);
                    break;
                }
            }
        }
        run.seconds = start.elapsed().as_secs_f64();
        run
    }
}

/// The process's peak resident memory in MiB (`VmHWM` of `/proc/self/status`; Linux only).
pub fn peak_rss_mib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024)
}

/// FNV-1a, to name failure files by content and to tag each target's generator.
fn fnv(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn save(dir: &Path, prefix: &str, data: &[u8]) -> PathBuf {
    let _ = std::fs::create_dir_all(dir);
    let path = dir.join(format!("{prefix}-{:016x}", fnv(data)));
    if let Err(e) = std::fs::write(&path, data) {
        eprintln!("fuzz-smoke: cannot write {}: {e}", path.display());
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panicking_input_is_caught_and_written_out() {
        let dir = tempfile::tempdir().unwrap();
        let h = Harness::new(dir.path().to_path_buf(), Duration::from_secs(20));
        let t = Target {
            name: "selftest",
            run: |d| assert_ne!(d.first(), Some(&b'X'), "planted bug"),
            max_len: 16,
        };
        assert_eq!(h.run_one(&t, b"ok"), None);
        let path = h.run_one(&t, b"X marks it").expect("the panic is reported");
        assert_eq!(std::fs::read(&path).unwrap(), b"X marks it");
        // The harness goes on after a failure.
        assert_eq!(h.run_one(&t, b"fine"), None);
    }
}
