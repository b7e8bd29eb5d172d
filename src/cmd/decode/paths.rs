//! Where `decode` writes: the report path of each capture, checked against the inputs and the
//! other outputs before anything is written.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use super::Args;

/// The report file of each capture: `--json` itself, or for several captures one file per
/// capture in the `--json` folder (two captures of the same name are an error, not a lost
/// report).
pub(super) fn json_outputs(a: &Args, several: bool) -> Result<Vec<Option<PathBuf>>> {
    let Some(j) = &a.json else {
        return Ok(vec![None; a.captures.len()]);
    };
    if !several {
        return Ok(vec![Some(j.clone())]);
    }
    let mut outs: Vec<Option<PathBuf>> = Vec::with_capacity(a.captures.len());
    for (i, path) in a.captures.iter().enumerate() {
        let stem = path
            .file_stem()
            .map_or("capture".into(), |s| s.to_string_lossy().into_owned());
        let out = j.join(format!("{stem}.json"));
        if let Some(k) = outs.iter().position(|o| o.as_ref() == Some(&out)) {
            bail!(
                "captures {} and {} would both write the report {}",
                a.captures[k].display(),
                a.captures[i].display(),
                out.display()
            );
        }
        outs.push(Some(out));
    }
    Ok(outs)
}

/// Refuses outputs that resolve to an input (captures, identifier file, reference patch) or
/// to each other.
pub(super) fn check_outputs(a: &Args, json_outs: &[Option<PathBuf>]) -> Result<()> {
    let mut inputs: Vec<(&str, &Path)> = a
        .captures
        .iter()
        .map(|c| ("capture", c.as_path()))
        .collect();
    if let Some(f) = &a.decoder.ids_file {
        inputs.push(("identifier file", f));
    }
    if let Some(f) = &a.decoder.reference {
        inputs.push(("reference patch", f));
    }
    let mut outputs: Vec<(&str, &Path)> = json_outs
        .iter()
        .flatten()
        .map(|p| ("--json", p.as_path()))
        .collect();
    if let Some(p) = &a.annotate {
        outputs.push(("--annotate", p));
    }
    if let Some(p) = &a.events {
        outputs.push(("--events", p));
    }
    if json_outs.len() > 1 {
        // The report folder may exist; when it does it must not be an input (or in one).
        if let Some(dir) = &a.json {
            if dir.exists() {
                let probe = dir.join(".irbeacon-report-folder");
                crate::cmd::output::check_outputs(&inputs, &[("--json", &probe)])?;
            }
        }
    }
    crate::cmd::output::check_outputs(&inputs, &outputs)
}
