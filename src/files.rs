//! Small helpers every layer may use (nothing here imports another module of the crate):
//! atomic file writes, the number format of every CSV file, the names of enum values as the
//! config spells them, and one-line messages.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// Shortest decimal form that parses back to the same `f64` (e.g. `0.1`, `1e-10`).
pub fn format_f64(v: f64) -> String {
    if v.is_finite() {
        ryu::Buffer::new().format_finite(v).to_string()
    } else if v.is_nan() {
        "NaN".into()
    } else if v > 0.0 {
        "inf".into()
    } else {
        "-inf".into()
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees a half-written file and a failed write leaves the old one intact.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().context("output path has no file name")?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// Whether `name` is the temporary file of an [`atomic_write`] (`.<name>.tmp-<pid>`).
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

/// Whether `name` is `<prefix><digits><suffix>`, e.g. `g00000100.ckpt`.
pub fn is_numbered(name: &str, prefix: &str, suffix: &str) -> bool {
    name.strip_prefix(prefix)
        .and_then(|n| n.strip_suffix(suffix))
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// Removes the files of the folder `dir` whose names `ours` recognises (and the temporary
/// files of atomic writes), then `dir` itself if nothing else is left in it: a folder of
/// ours may hold a user's own files, and those stay. A link is removed, never followed;
/// a missing `dir` is nothing to do.
pub fn remove_ours(dir: &Path, ours: &dyn Fn(&str) -> bool) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("cannot list {}", dir.display())),
    };
    let mut left = false;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot list {}", dir.display()))?;
        let is_file = entry.file_type().is_ok_and(|t| !t.is_dir());
        let name = entry.file_name();
        match name.to_str() {
            Some(n) if is_file && (ours(n) || is_temporary(n)) => {
                let path = entry.path();
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
            }
            _ => left = true,
        }
    }
    if !left {
        std::fs::remove_dir(dir).with_context(|| format!("cannot remove {}", dir.display()))?;
    }
    Ok(())
}

/// The path made absolute and resolved as far as it exists (so that a folder not yet created
/// still compares with others, and `a/../b` with `b`).
pub fn resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => break,
        }
    }
    let mut out = existing
        .canonicalize()
        .unwrap_or_else(|_| existing.to_path_buf());
    out.extend(rest.iter().rev());
    out
}

/// Whether two paths name one existing file (either missing: no).
pub fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(a), Ok(b)) if a == b)
}

/// The serialised name of a config enum value.
pub fn enum_name<T: serde::Serialize>(v: &T) -> String {
    toml::Value::try_from(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// Joins a multi-line message into one line.
pub fn one_line(s: &str) -> String {
    s.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Refuses an output file that is one of `inputs`, a directory, or (without `force`) an
/// existing file: an output never replaces a file it did not write unasked.
pub fn check_output(out: &Path, force: bool, inputs: &[&Path]) -> Result<(), crate::UsageError> {
    if let Some(input) = inputs.iter().find(|i| same_file(out, i)) {
        return Err(crate::UsageError(format!(
            "--out {} is the same file as the input {}; choose another --out",
            out.display(),
            input.display()
        )));
    }
    if out.is_dir() {
        return Err(crate::UsageError(format!(
            "--out {} is a directory; give a file name",
            out.display()
        )));
    }
    if out.exists() && !force {
        return Err(crate::UsageError(format!(
            "--out {} already exists; pass --force to replace it or choose another --out",
            out.display()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_round_trip_in_shortest_form() {
        for v in [
            0.1,
            1e-10,
            -0.525_671_343_136_799_5,
            1.0 / 3.0,
            5e-324,
            1e300,
            0.0,
        ] {
            let s = format_f64(v);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
        assert_eq!(format_f64(0.1), "0.1");
        assert_eq!(format_f64(2.0), "2.0");
    }

    #[test]
    fn atomic_write_replaces_whole_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        atomic_write(&p, b"one").unwrap();
        atomic_write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        // No temporary files are left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // A write into a missing folder fails and names the file.
        let err = atomic_write(&dir.path().join("no/such/b.csv"), b"x").unwrap_err();
        assert!(format!("{err:#}").contains("b.csv"));
    }
}
