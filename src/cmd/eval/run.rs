//! Running each experiment of `irbeacon eval`: progress, the library's experiment, its table
//! on standard output and the JSON or plot asked for.

use std::io::Write;
use std::process::ExitCode;

use anyhow::Result;
use beacon_eval::experiments;
use beacon_eval::runner::parallel_map;
use beacon_eval::{plot, stress, tables};
use beacon_sim::Lighting;
use host_decoder::Mode;

use super::{AblationArgs, DriveArgs, RangeArgs, StandstillArgs, StressArgs};
use crate::cmd::output::write_json_atomic;

pub(super) fn standstill(a: StandstillArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let c = &a.common;
    let bar = crate::cmd::progress_bar(Some(a.distances.len()), "standstill");
    let rows = experiments::standstill(&a.distances, a.seconds, &c.setup()?, &|| bar.inc(1))?;
    bar.finish_and_clear();
    write!(
        out,
        "{}",
        tables::standstill(&rows, c.lighting(), a.seconds, c.seed)
    )?;
    c.write_json(&rows)?;
    Ok(ExitCode::SUCCESS)
}

pub(super) fn drive(a: DriveArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let c = &a.common;
    let lights = if a.both {
        vec![Lighting::Day, Lighting::Night]
    } else {
        vec![c.lighting()]
    };
    let bar = crate::cmd::progress_bar(Some(lights.len() * a.runs as usize), "drive runs");
    let rows = experiments::drive(a.runs, &lights, &c.setup()?, &|| bar.inc(1))?;
    bar.finish_and_clear();
    writeln!(
        out,
        "Table II (drive, {} runs from seed {})",
        a.runs, c.seed
    )?;
    write!(out, "{}", tables::drive(&rows))?;
    c.write_json(&rows)?;
    Ok(ExitCode::SUCCESS)
}

pub(super) fn range(a: RangeArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let c = &a.common;
    if let Some(p) = &a.plot {
        crate::cmd::output::check_outputs(&[], &[("--plot", p)])?;
    }
    let distances = experiments::distances(a.from, a.to, a.step)?;
    let bar = crate::cmd::progress_bar(Some(distances.len()), "range");
    let rows = experiments::range(&distances, a.seconds, &c.setup()?, &|| bar.inc(1))?;
    bar.finish_and_clear();
    write!(
        out,
        "{}",
        tables::range(&rows, c.lighting(), a.seconds, c.seed)
    )?;
    if let Some(p) = &a.plot {
        plot::range_plot(p, &rows, a.seconds)?;
        note!("plot written to {}", p.display());
    }
    c.write_json(&rows)?;
    Ok(ExitCode::SUCCESS)
}

pub(super) fn ablation(a: AblationArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let c = &a.common;
    let bar = crate::cmd::progress_bar(Some(a.distances.len() + a.runs as usize), "ablation");
    let result =
        experiments::ablation(&a.distances, a.seconds, a.runs, &c.setup()?, &|| bar.inc(1))?;
    bar.finish_and_clear();
    write!(out, "{}", tables::ablation(&result, c.lighting(), c.seed))?;
    c.write_json(&result)?;
    Ok(ExitCode::SUCCESS)
}

pub(super) fn stress(a: StressArgs, out: &mut dyn Write) -> Result<ExitCode> {
    if let Some(j) = &a.json {
        crate::cmd::output::check_outputs(&[], &[("--json", j)])?;
    }
    let mut cases = beacon_sim::stress::cases();
    if a.list {
        for c in &cases {
            writeln!(out, "{:<28} {}", c.name, c.description)?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(name) = a
        .cases
        .iter()
        .find(|n| !cases.iter().any(|c| &c.name == *n))
    {
        anyhow::bail!("no stress case named '{name}' (see `irbeacon eval stress --list`)");
    }
    if !a.cases.is_empty() {
        cases.retain(|c| a.cases.contains(&c.name));
    }
    if let Some(s) = a.max_seconds {
        anyhow::ensure!(s > 0.0, "--max-seconds {s} must be positive");
        for c in &mut cases {
            c.scenario.duration_s = c.scenario.duration_s.min(s);
        }
    }
    let modes = match a.mode.as_str() {
        "paper" => vec![Mode::Paper],
        "robust" => vec![Mode::Robust],
        _ => vec![Mode::Paper, Mode::Robust],
    };
    let bar = crate::cmd::progress_bar(Some(cases.len()), "stress cases");
    let runs = parallel_map(&cases, |c| {
        let r = stress::run_case(c, &modes);
        bar.inc(1);
        r
    });
    bar.finish_and_clear();
    let outcomes: Vec<_> = runs
        .into_iter()
        .collect::<beacon_eval::Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    write!(out, "{}", stress::table(&outcomes))?;
    if let Some(j) = &a.json {
        write_json_atomic(j, &outcomes)?;
    }
    Ok(ExitCode::SUCCESS)
}
