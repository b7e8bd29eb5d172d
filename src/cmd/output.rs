//! Writing command results: JSON reports written whole or not at all.

use std::path::Path;

use anyhow::{Context, Result};

/// Writes `value` as JSON to `path` through a temporary file, so a failure leaves no half file.
pub fn write_json_atomic(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string(value)?;
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
