//! Writing command results safely: outputs are checked against the inputs and each other
//! before anything is written, and written whole or not at all.
//!
//! # Rules
//! - [`check_outputs`]: an output path may not resolve to an input (a capture, an identifier
//!   file, a reference patch, a map...), lie inside an input folder, or resolve to another
//!   output. Paths are resolved the way the file system will: symbolic links followed (also a
//!   link whose target does not exist yet), the parent folder canonicalised, and for files
//!   that exist the device and inode compared, so that `a.mcap`, `./a.mcap`, a hard link and a
//!   symbolic link to it are all the same file.
//! - [`AtomicFile`]: an output is written to a temporary file in the same folder (created
//!   exclusively, never replacing anything) and renamed over its name only when complete; a
//!   failed or interrupted run leaves the old file (or none), never half a file. A symbolic
//!   link as output name is written through: its target is replaced, the link stays.
//! - Streams that another program follows while they are written (`decode --events`) are
//!   the exception: they are written in place, a line at a time, so a reader never sees a
//!   partial line.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};

/// Where a path leads: its resolved location and, when the file exists, its identity.
#[derive(Debug, Clone)]
struct Place {
    /// Canonical path (for a file that does not exist: the canonical folder and the name).
    resolved: PathBuf,
    /// `(device, inode)` of an existing file.
    id: Option<(u64, u64)>,
    /// An existing folder.
    is_dir: bool,
}

impl Place {
    fn same(&self, other: &Place) -> bool {
        match (self.id, other.id) {
            (Some(a), Some(b)) => a == b,
            _ => self.resolved == other.resolved,
        }
    }

    /// Whether this place lies inside the folder `dir`.
    fn inside(&self, dir: &Place) -> bool {
        dir.is_dir && self.resolved != dir.resolved && self.resolved.starts_with(&dir.resolved)
    }
}

/// Resolves `path` as the file system will when it is opened or replaced.
fn resolve(path: &Path) -> Result<Place> {
    let mut path = path.to_path_buf();
    // Follow symbolic links by hand so that a link to a file that does not exist yet resolves
    // to where the file would be created.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&path)
                    .with_context(|| format!("cannot read the link {}", path.display()))?;
                path = match path.parent() {
                    Some(p) if target.is_relative() => p.join(target),
                    _ => target,
                };
            }
            Ok(m) => {
                let resolved = std::fs::canonicalize(&path)
                    .with_context(|| format!("cannot resolve {}", path.display()))?;
                return Ok(Place {
                    resolved,
                    id: Some((m.dev(), m.ino())),
                    is_dir: m.is_dir(),
                });
            }
            Err(_) => {
                let name = match path.components().next_back() {
                    Some(Component::Normal(n)) => n.to_os_string(),
                    _ => bail!("{} is not a file name", path.display()),
                };
                let parent = match path.parent() {
                    Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
                    _ => PathBuf::from("."),
                };
                let dir = std::fs::canonicalize(&parent).with_context(|| {
                    format!(
                        "the folder {} of {} does not exist",
                        parent.display(),
                        path.display()
                    )
                })?;
                return Ok(Place {
                    resolved: dir.join(name),
                    id: None,
                    is_dir: false,
                });
            }
        }
    }
    bail!("{}: too many levels of symbolic links", path.display())
}

/// Refuses outputs that would overwrite an input or another output.
///
/// `inputs` are `(what, path)` pairs (`"capture"`, `"--ids-file"`...), `outputs` are
/// `(option, path)` pairs; `-` (standard input or output) is never a file here.
pub fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    let dash = |p: &Path| p.as_os_str() == "-";
    let mut ins = Vec::with_capacity(inputs.len());
    for &(what, p) in inputs.iter().filter(|(_, p)| !dash(p)) {
        // An input that cannot be resolved is reported by the command that opens it.
        if let Ok(place) = resolve(p) {
            ins.push((what, p, place));
        }
    }
    let mut outs: Vec<(&str, &Path, Place)> = Vec::with_capacity(outputs.len());
    for &(opt, p) in outputs.iter().filter(|(_, p)| !dash(p)) {
        let place = resolve(p).with_context(|| format!("{opt} {}", p.display()))?;
        if place.is_dir {
            bail!("{opt} {} is a folder, not a file", p.display());
        }
        for (what, ip, ipl) in &ins {
            if place.same(ipl) {
                bail!(
                    "{opt} {} {} the {what} {}: refusing to overwrite an input",
                    p.display(),
                    how(p, ip),
                    ip.display()
                );
            }
            if place.inside(ipl) {
                bail!(
                    "{opt} {} is inside the {what} folder {}: refusing to write into an input",
                    p.display(),
                    ip.display()
                );
            }
        }
        for (other, op, opl) in &outs {
            if place.same(opl) {
                bail!(
                    "{opt} {} and {other} {} are the same file: one output would be lost",
                    p.display(),
                    op.display()
                );
            }
        }
        outs.push((opt, p, place));
    }
    Ok(())
}

/// "is" for the same spelling, "resolves to" when links or another spelling lead there.
fn how(a: &Path, b: &Path) -> &'static str {
    if a.as_os_str() == b.as_os_str() {
        "is"
    } else {
        "resolves to"
    }
}

/// A file written under a temporary name in its folder and renamed to its name by
/// [`AtomicFile::commit`]; dropped without a commit, the temporary file is removed.
#[derive(Debug)]
pub struct AtomicFile {
    dest: PathBuf,
    tmp: PathBuf,
    file: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `dest` (through a symbolic link, if it is one).
    pub fn create(dest: &Path) -> Result<AtomicFile> {
        let dest = resolve(dest)
            .with_context(|| format!("cannot write {}", dest.display()))?
            .resolved;
        let dir = dest.parent().unwrap_or(Path::new("/")).to_path_buf();
        let name = dest
            .file_name()
            .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
        let pid = std::process::id();
        for n in 0..1000u32 {
            let tmp = dir.join(format!(".{name}.{pid}.{n}.tmp"));
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&tmp)
            {
                Ok(f) => {
                    return Ok(AtomicFile {
                        dest,
                        tmp,
                        file: Some(BufWriter::new(f)),
                    })
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => {
                    return Err(e).with_context(|| format!("cannot create {}", tmp.display()))
                }
            }
        }
        bail!(
            "cannot create a temporary file for {} in {}",
            name,
            dir.display()
        )
    }

    /// The writer of the temporary file.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.file
            .as_mut()
            .expect("an AtomicFile is written before it is committed")
    }

    /// Flushes the data to disk and renames the file to its name.
    pub fn commit(mut self) -> Result<()> {
        let file = self.file.take().expect("committed once");
        let what = || format!("cannot write {}", self.dest.display());
        let file = file
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(what)?;
        file.sync_all().with_context(what)?;
        drop(file);
        std::fs::rename(&self.tmp, &self.dest).with_context(what)?;
        Ok(())
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `value` as JSON to `path` through an [`AtomicFile`], so a failure leaves no half file.
pub fn write_json_atomic(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    serde_json::to_writer(f.writer(), value)
        .with_context(|| format!("cannot write {}", path.display()))?;
    f.writer()
        .write_all(b"\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_that_resolve_to_inputs_or_each_other_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let input = d.join("a.mcap");
        std::fs::write(&input, b"capture").unwrap();
        std::os::unix::fs::symlink(&input, d.join("link.mcap")).unwrap();
        std::fs::hard_link(&input, d.join("hard.mcap")).unwrap();
        std::os::unix::fs::symlink(d.join("later.json"), d.join("dangling.json")).unwrap();
        let ins = [("capture", input.as_path())];
        let err = |outs: &[(&str, &Path)]| format!("{:#}", check_outputs(&ins, outs).unwrap_err());
        assert!(err(&[("--annotate", &input)]).contains("is the capture"));
        let dotted = d.join(".").join("a.mcap");
        assert!(err(&[("--json", &dotted)]).contains("resolves to the capture"));
        assert!(err(&[("--json", &d.join("link.mcap"))]).contains("refusing to overwrite"));
        assert!(err(&[("--json", &d.join("hard.mcap"))]).contains("refusing to overwrite"));
        let x = d.join("x");
        assert!(err(&[("--json", &x), ("--annotate", &x)]).contains("are the same file"));
        // A dangling link leads to where its target would be created.
        let later = d.join("later.json");
        assert!(
            err(&[("--json", &later), ("--events", &d.join("dangling.json"))])
                .contains("same file")
        );
        // A folder input: nothing may be written inside it.
        let frames = d.join("frames");
        std::fs::create_dir(&frames).unwrap();
        let e = check_outputs(
            &[("capture", &frames)],
            &[("--json", &frames.join("r.json"))],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("inside the capture folder"), "{e}");
        assert!(err(&[("--json", d)]).contains("is a folder"));
        assert!(err(&[("--json", &d.join("nowhere/r.json"))]).contains("does not exist"));
        // Distinct outputs beside the input, and standard output, are fine.
        check_outputs(
            &ins,
            &[
                ("--json", &d.join("r.json")),
                ("--annotate", &d.join("o.mcap")),
                ("--events", Path::new("-")),
            ],
        )
        .unwrap();
        assert_eq!(std::fs::read(&input).unwrap(), b"capture");
    }

    #[test]
    fn atomic_files_appear_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("r.json");
        std::fs::write(&out, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&out).unwrap();
            f.writer().write_all(b"half").unwrap();
            // Dropped without commit: the old file stays, no temporary is left.
        }
        assert_eq!(std::fs::read(&out).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_json_atomic(&out, &serde_json::json!({"a": 1})).unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "{\"a\":1}\n");
        // Through a link: the target is replaced, the link stays a link.
        let target = dir.path().join("target.json");
        std::os::unix::fs::symlink(&target, dir.path().join("via.json")).unwrap();
        write_json_atomic(&dir.path().join("via.json"), &1).unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "1\n");
        assert!(std::fs::symlink_metadata(dir.path().join("via.json"))
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
    }
}
