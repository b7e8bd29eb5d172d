//! The fuzz targets in the normal test run: every committed corpus input, crash regression and
//! writer-made seed passes its target; and (ignored by default, run by `.ci/run`) the bounded
//! mutation run of [`irbeacon_fuzz::smoke`].

use std::time::Duration;

use irbeacon_fuzz::smoke::{seeds_of, Harness};
use irbeacon_fuzz::TARGETS;

fn harness() -> Harness {
    let failures = std::env::temp_dir().join("irbeacon-fuzz-failures");
    Harness::new(failures, Duration::from_secs(20))
}

#[test]
fn every_seed_and_regression_passes_its_target() {
    let h = harness();
    for t in &TARGETS {
        let seeds = seeds_of(t);
        assert!(seeds.len() >= 2, "target {} has {} seeds", t.name, seeds.len());
        for (name, data) in &seeds {
            assert!(h.run_one(t, data).is_none(), "{}: {name} fails", t.name);
        }
    }
}

/// `IRBEACON_FUZZ_SECONDS` per target (default 30), seed `IRBEACON_FUZZ_SEED` (default 1).
#[test]
#[ignore = "a timed mutation run: .ci/run runs it with --ignored"]
fn bounded_mutation_run() {
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(d)
    };
    let seconds = env("IRBEACON_FUZZ_SECONDS", 30.0);
    let seed = env("IRBEACON_FUZZ_SEED", 1.0) as u64;
    let h = harness();
    let mut failures = Vec::new();
    for t in &TARGETS {
        let run = h.run_target(t, Duration::from_secs_f64(seconds), seed);
        println!(
            "fuzz {:<8} {:>8} execs in {:>5.1} s ({:>7.0}/s), {} failure(s)",
            t.name,
            run.execs,
            run.seconds,
            run.execs as f64 / run.seconds.max(1e-9),
            run.failures.len()
        );
        failures.extend(run.failures);
    }
    assert!(failures.is_empty(), "failing inputs: {failures:?}");
}
