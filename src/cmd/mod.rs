//! One module per subcommand; each has an `Args` (clap) and a `run` returning the exit code.

pub mod beacon;
pub mod codebook;
pub mod info;
pub mod simulate;

use anyhow::{bail, Context, Result};
use beacon_core::Id;

/// Parses a comma-separated identifier list (`--ids`), rejecting duplicates of one rotation
/// class, with the position of each bad entry in the message.
pub fn parse_id_list(list: &str) -> Result<Vec<Id>> {
    let mut ids: Vec<Id> = Vec::new();
    for (i, s) in list.split(',').map(str::trim).filter(|s| !s.is_empty()).enumerate() {
        let id = Id::parse_len(s, beacon_core::DEFAULT_BITS)
            .with_context(|| format!("identifier {} ('{s}') is invalid", i + 1))?;
        if let Some(prev) = ids.iter().find(|p| p.same_beacon(&id)) {
            bail!("identifiers '{prev}' and '{s}' are rotations of each other (the same beacon)");
        }
        ids.push(id);
    }
    if ids.is_empty() {
        bail!("the identifier list is empty");
    }
    Ok(ids)
}
