//! rosbag2 folders: which `.mcap` files make up a bag, in order, from its `metadata.yaml`.
//!
//! `ros2 bag record -s mcap` writes a folder with `metadata.yaml` and one `.mcap` file per
//! split (`--max-bag-size`, `--max-bag-duration`). The file order is the
//! `rosbag2_bagfile_information.relative_file_paths` list, else the `files[].path` list; a
//! folder without `metadata.yaml` (a recording that was killed before writing it) is read as
//! its `.mcap` files in natural name order. Listed paths must stay inside the folder; old
//! rosbag2 versions listed them with the folder name in front, which is accepted.

use std::cmp::Ordering;
use std::io::Read;
use std::path::{Component, Path, PathBuf};

use yaml_rust2::{Yaml, YamlLoader};

use crate::Error;

/// The bag description file.
const METADATA: &str = "metadata.yaml";
/// A `metadata.yaml` larger than this is not a bag description.
const MAX_METADATA_BYTES: u64 = 16 << 20;

fn is_mcap(p: &Path) -> bool {
    p.is_file()
        && p.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

fn is_frame_image(p: &Path) -> bool {
    p.is_file()
        && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
            ["png", "pgm", "pnm"]
                .iter()
                .any(|x| e.eq_ignore_ascii_case(x))
        })
}

/// Whether `dir` is a rosbag2 folder: it has `metadata.yaml`, or it has `.mcap` files and no
/// frame images.
pub(crate) fn is_bag(dir: &Path) -> bool {
    if dir.join(METADATA).is_file() {
        return true;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    let (mut mcaps, mut images) = (0, 0);
    for e in entries.flatten() {
        let p = e.path();
        if is_mcap(&p) {
            mcaps += 1;
        } else if is_frame_image(&p) {
            images += 1;
        }
    }
    mcaps > 0 && images == 0
}

/// The `.mcap` files of the bag in `dir`, in order.
pub(crate) fn bag_files(dir: &Path) -> Result<Vec<PathBuf>, Error> {
    let meta = dir.join(METADATA);
    if !meta.is_file() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|source| Error::Io {
                path: dir.to_path_buf(),
                source,
            })?
            .flatten()
            .map(|e| e.path())
            .filter(|p| is_mcap(p))
            .collect();
        if files.is_empty() {
            return Err(Error::BadBag {
                path: dir.to_path_buf(),
                detail: "no metadata.yaml and no .mcap files".into(),
            });
        }
        files.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
        return Ok(files);
    }
    let io = |source| Error::Io {
        path: meta.clone(),
        source,
    };
    let mut text = String::new();
    std::fs::File::open(&meta)
        .map_err(io)?
        .take(MAX_METADATA_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    let bad = |detail: String| Error::BadBag {
        path: meta.clone(),
        detail,
    };
    if text.len() as u64 > MAX_METADATA_BYTES {
        return Err(bad(format!("larger than {MAX_METADATA_BYTES} bytes")));
    }
    let names = listed_files(&text).map_err(bad)?;
    let mut files = Vec::with_capacity(names.len());
    for name in names {
        files.push(resolve(dir, &name).map_err(bad)?);
    }
    Ok(files)
}

/// The file names `metadata.yaml` lists, checked for a storage this reader handles.
fn listed_files(text: &str) -> Result<Vec<String>, String> {
    let docs = YamlLoader::load_from_str(text).map_err(|e| format!("not valid YAML: {e}"))?;
    let info = docs
        .first()
        .map(|d| &d["rosbag2_bagfile_information"])
        .filter(|i| !i.is_badvalue())
        .ok_or("no rosbag2_bagfile_information (not a rosbag2 metadata file)")?;
    if let Some(storage) = info["storage_identifier"].as_str() {
        if storage != "mcap" {
            return Err(format!(
                "the bag is stored with `{storage}`; only mcap bags are read \
                 (convert with `ros2 bag convert`)"
            ));
        }
    }
    if let Some(mode) = info["compression_mode"].as_str() {
        if mode.eq_ignore_ascii_case("file") {
            return Err(
                "the bag's files are compressed whole (compression_mode FILE); \
                 decompress them with `ros2 bag decompress`, or record with \
                 --compression-mode message"
                    .into(),
            );
        }
    }
    let strings = |v: &Yaml| -> Option<Vec<String>> {
        v.as_vec()?
            .iter()
            .map(|x| x.as_str().map(str::to_string))
            .collect()
    };
    let mut names = strings(&info["relative_file_paths"]).unwrap_or_default();
    if names.is_empty() {
        names = info["files"]
            .as_vec()
            .map(|fs| {
                fs.iter()
                    .filter_map(|f| f["path"].as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default();
    }
    if names.is_empty() {
        return Err("lists no files (relative_file_paths and files are empty or missing)".into());
    }
    Ok(names)
}

/// A listed file inside `dir`.
fn resolve(dir: &Path, name: &str) -> Result<PathBuf, String> {
    let rel = Path::new(name);
    if !rel.components().all(|c| matches!(c, Component::Normal(_))) {
        return Err(format!(
            "lists `{name}`, which is not a path inside the bag folder"
        ));
    }
    let direct = dir.join(rel);
    if direct.is_file() {
        return Ok(direct);
    }
    // Old rosbag2 versions wrote `bagname/bagname_0.db3`-style paths.
    if let Some(file) = rel.file_name() {
        let flat = dir.join(file);
        if flat.is_file() {
            return Ok(flat);
        }
    }
    Err(format!("lists `{name}`, which is not in the bag folder"))
}

/// Orders names with digit runs compared as numbers (`b_2` < `b_10`).
pub(crate) fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let run = |s: &[u8]| s.iter().take_while(|c| c.is_ascii_digit()).count();
                let (na, nb) = (run(a), run(b));
                let (da, db) = (&a[..na], &b[..nb]);
                let strip = |d: &'_ [u8]| -> usize { d.iter().take_while(|&&c| c == b'0').count() };
                let (ta, tb) = (&da[strip(da)..], &db[strip(db)..]);
                let ord = ta
                    .len()
                    .cmp(&tb.len())
                    .then_with(|| ta.cmp(tb))
                    .then(na.cmp(&nb));
                if ord != Ordering::Equal {
                    return ord;
                }
                a = &a[na..];
                b = &b[nb..];
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                a = &a[1..];
                b = &b[1..];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As `ros2 bag record -s mcap --max-bag-duration` (Humble) writes it, abridged.
    const ROS2_METADATA: &str = "rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  duration:
    nanoseconds: 1999000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 200
  topics_with_message_count:
    - topic_metadata:
        name: /camera/image_raw
        type: sensor_msgs/msg/Image
        serialization_format: cdr
        offered_qos_profiles: \"- history: 3\\n  depth: 0\\n\"
      message_count: 200
  compression_format: \"\"
  compression_mode: \"\"
  relative_file_paths:
    - drive_0.mcap
    - drive_1.mcap
  files:
    - path: drive_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 999000000
      message_count: 100
    - path: drive_1.mcap
      starting_time:
        nanoseconds_since_epoch: 1700000001000000000
      duration:
        nanoseconds: 999000000
      message_count: 100
";

    #[test]
    fn lists_files_in_order() {
        assert_eq!(
            listed_files(ROS2_METADATA).unwrap(),
            ["drive_0.mcap", "drive_1.mcap"]
        );
        let only_files = ROS2_METADATA.replace(
            "  relative_file_paths:\n    - drive_0.mcap\n    - drive_1.mcap\n",
            "",
        );
        assert_eq!(
            listed_files(&only_files).unwrap(),
            ["drive_0.mcap", "drive_1.mcap"]
        );
        let flow = "rosbag2_bagfile_information: {storage_identifier: mcap, relative_file_paths: ['a_0.mcap', \"a_1.mcap\"]}";
        assert_eq!(listed_files(flow).unwrap(), ["a_0.mcap", "a_1.mcap"]);
    }

    #[test]
    fn refuses_what_it_cannot_read() {
        let sqlite =
            ROS2_METADATA.replace("storage_identifier: mcap", "storage_identifier: sqlite3");
        assert!(listed_files(&sqlite).unwrap_err().contains("sqlite3"));
        let file_mode = ROS2_METADATA.replace("compression_mode: \"\"", "compression_mode: FILE");
        assert!(listed_files(&file_mode).unwrap_err().contains("decompress"));
        assert!(listed_files("a: [1, 2").unwrap_err().contains("YAML"));
        assert!(listed_files("other: 1").unwrap_err().contains("rosbag2"));
        assert!(listed_files("rosbag2_bagfile_information: {}")
            .unwrap_err()
            .contains("no files"));
        let dir = tempfile::tempdir().unwrap();
        assert!(resolve(dir.path(), "../x.mcap")
            .unwrap_err()
            .contains("inside"));
        assert!(resolve(dir.path(), "/etc/passwd")
            .unwrap_err()
            .contains("inside"));
        assert!(resolve(dir.path(), "missing.mcap")
            .unwrap_err()
            .contains("not in"));
        std::fs::write(dir.path().join("b_0.mcap"), b"x").unwrap();
        assert_eq!(
            resolve(dir.path(), "bagname/b_0.mcap").unwrap(),
            dir.path().join("b_0.mcap")
        );
    }
}
