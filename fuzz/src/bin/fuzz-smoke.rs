//! `fuzz-smoke`: the stable bounded fuzz run of CI (see the crate docs and the README).
//!
//! ```text
//! fuzz-smoke [--seconds S] [--target NAME]... [--seed N] [--hang-limit S] [--failures DIR]
//! fuzz-smoke --target NAME --replay FILE...
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use irbeacon_fuzz::smoke::Harness;
use irbeacon_fuzz::{target, Target, TARGETS};

struct Args {
    seconds: f64,
    targets: Vec<Target>,
    seed: u64,
    hang_limit: f64,
    failures: PathBuf,
    replay: Vec<PathBuf>,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        seconds: 30.0,
        targets: Vec::new(),
        seed: 1,
        hang_limit: 10.0,
        failures: PathBuf::from("target/fuzz-smoke"),
        replay: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or(format!("{name} needs a value"));
        let number = |name: &str, v: String| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or(format!("{name}: `{v}` is not a number of seconds"))
        };
        match arg.as_str() {
            "--seconds" => a.seconds = number("--seconds", value("--seconds")?)?,
            "--hang-limit" => a.hang_limit = number("--hang-limit", value("--hang-limit")?)?,
            "--seed" => {
                let v = value("--seed")?;
                a.seed = v
                    .parse()
                    .map_err(|_| format!("--seed: `{v}` is not a u64"))?;
            }
            "--failures" => a.failures = PathBuf::from(value("--failures")?),
            "--target" => {
                let v = value("--target")?;
                let names: Vec<&str> = TARGETS.iter().map(|t| t.name).collect();
                a.targets.push(target(&v).ok_or(format!(
                    "unknown target `{v}` (one of {})",
                    names.join(", ")
                ))?);
            }
            "--replay" => {
                a.replay.push(PathBuf::from(value("--replay")?));
                a.replay
                    .extend(std::iter::from_fn(|| it.next()).map(PathBuf::from));
            }
            "-h" | "--help" => {
                return Err(
                    "usage: fuzz-smoke [--seconds S] [--target NAME]... [--seed N] \
                            [--hang-limit S] [--failures DIR] | --target NAME --replay FILE..."
                        .into(),
                )
            }
            other => return Err(format!("unknown argument `{other}` (see --help)")),
        }
    }
    if a.targets.is_empty() {
        a.targets = TARGETS.to_vec();
    }
    Ok(a)
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("fuzz-smoke: {e}");
            return ExitCode::from(2);
        }
    };
    let harness = Harness::new(
        args.failures.clone(),
        Duration::from_secs_f64(args.hang_limit),
    );
    let mut failed = 0;
    if !args.replay.is_empty() {
        let [t] = args.targets.as_slice() else {
            eprintln!("fuzz-smoke: --replay needs exactly one --target");
            return ExitCode::from(2);
        };
        for p in &args.replay {
            match std::fs::read(p) {
                Ok(d) => {
                    let bad = harness.run_one(t, &d).is_some();
                    failed += usize::from(bad);
                    println!("{}: {}", p.display(), if bad { "FAILED" } else { "ok" });
                }
                Err(e) => {
                    eprintln!("fuzz-smoke: cannot read {}: {e}", p.display());
                    return ExitCode::from(2);
                }
            }
        }
    } else {
        println!(
            "fuzz-smoke: seed {}, {} s per target, hang limit {} s",
            args.seed, args.seconds, args.hang_limit
        );
        for t in &args.targets {
            let run = harness.run_target(t, Duration::from_secs_f64(args.seconds), args.seed);
            println!(
                "fuzz-smoke: {:<8} {:>8} execs in {:>5.1} s ({:>7.0}/s), {} failure(s)",
                t.name,
                run.execs,
                run.seconds,
                run.execs as f64 / run.seconds.max(1e-9),
                run.failures.len()
            );
            failed += run.failures.len();
        }
    }
    if failed > 0 {
        eprintln!(
            "fuzz-smoke: {failed} failing input(s) under {}",
            args.failures.display()
        );
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
