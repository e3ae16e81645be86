//! Output files: checked before anything moves, written so a crash never leaves half a file.
//!
//! A tune on hardware takes minutes of moving axes; finding out only afterwards that
//! `--gains-out` points into a missing directory loses the result. Every command checks its
//! outputs with [`check_file`] / [`check_dir`] before it opens the interface, and writes them
//! with [`write_atomic`] (a temporary file in the same directory, then a rename).

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::BadInput;

fn parent_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A probe file in `dir`, created and removed again: proves we may create files there.
fn probe_dir(dir: &Path, what: &str, path: &Path) -> Result<()> {
    let probe = dir.join(format!(".eodtune-write-check-{}", std::process::id()));
    let made = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .and_then(|mut f| f.write_all(b"check"));
    let _ = fs::remove_file(&probe);
    made.map_err(|e| {
        BadInput::msg(format!(
            "{what} {}: cannot create files in {} ({e}); nothing was moved",
            path.display(),
            dir.display()
        ))
    })
}

/// `path` can be written as a file (`what` names the option, e.g. `--gains-out`): its
/// directory exists and accepts new files, and it is not a directory itself. The file is not
/// created or changed.
pub fn check_file(path: &Path, what: &str) -> Result<()> {
    if path.as_os_str().is_empty() {
        return Err(BadInput::msg(format!("{what}: empty path")));
    }
    if path.is_dir() {
        return Err(BadInput::msg(format!(
            "{what} {}: is a directory, expected a file path",
            path.display()
        )));
    }
    let dir = parent_of(path);
    if !dir.is_dir() {
        return Err(BadInput::msg(format!(
            "{what} {}: directory {} does not exist; nothing was moved",
            path.display(),
            dir.display()
        )));
    }
    if path.exists() {
        OpenOptions::new().append(true).open(path).map_err(|e| {
            BadInput::msg(format!(
                "{what} {}: exists and cannot be written ({e}); nothing was moved",
                path.display()
            ))
        })?;
    }
    probe_dir(&dir, what, path)
}

/// `dir` exists as a directory (created if missing) and accepts new files.
pub fn check_dir(dir: &Path, what: &str) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(BadInput::msg(format!(
            "{what} {}: exists and is not a directory",
            dir.display()
        )));
    }
    fs::create_dir_all(dir).map_err(|e| {
        BadInput::msg(format!(
            "{what} {}: cannot create the directory ({e}); nothing was moved",
            dir.display()
        ))
    })?;
    probe_dir(dir, what, dir)
}

/// Write `bytes` to `path` via a temporary file in the same directory and a rename: a reader
/// (or a crash) sees the old file or the new one, never half of one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = parent_of(path);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.with_context(|| format!("writing {}", path.display()))
}

/// Keep the file at `path`, if there is one, as a backup next to it before it is replaced:
/// `gains.toml` → `gains.<stamp>.toml` (`stamp` e.g. `2026-12-17T10-04-05Z`), and
/// `gains.<stamp>-2.toml`, `-3`, … when that name is taken. An existing file is never
/// replaced (the copy is created with `create_new`). Returns the backup's path, or None when
/// there was nothing to keep.
pub fn keep_backup(path: &Path, stamp: &str) -> Result<Option<PathBuf>> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e).with_context(|| format!("reading {} to keep a backup", path.display()));
        }
    };
    let dir = parent_of(path);
    let stem = path
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    for n in 1..10_000u32 {
        let suffix = if n == 1 {
            String::new()
        } else {
            format!("-{n}")
        };
        let backup = path.with_file_name(format!("{stem}.{stamp}{suffix}{ext}"));
        let made = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&backup);
        let mut f = match made {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(e).with_context(|| format!("creating the backup {}", backup.display()));
            }
        };
        let written = f.write_all(&bytes).and_then(|()| f.sync_all());
        if let Err(e) = written {
            let _ = fs::remove_file(&backup);
            return Err(e).with_context(|| format!("writing the backup {}", backup.display()));
        }
        return Ok(Some(backup));
    }
    anyhow::bail!(
        "{}: no free backup name for stamp {stamp} in {}",
        path.display(),
        dir.display()
    )
}

/// A UTC RFC 3339 time as a file-name stamp: `2026-12-17T10:04:05Z` → `2026-12-17T10-04-05Z`
/// (no colons, which some file systems and tools refuse).
pub fn file_stamp(utc: &str) -> String {
    utc.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_refuse_missing_dirs_directories_and_unwritable_places() {
        let dir = tempfile::tempdir().expect("tempdir");
        let ok = dir.path().join("gains.toml");
        assert!(check_file(&ok, "--gains-out").is_ok());
        assert!(!ok.exists(), "the check creates nothing");
        let missing = dir.path().join("nope/gains.toml");
        let msg = format!(
            "{:#}",
            check_file(&missing, "--gains-out").expect_err("missing")
        );
        assert!(
            msg.contains("does not exist") && msg.contains("--gains-out"),
            "{msg}"
        );
        assert!(check_file(dir.path(), "--csv").is_err());
        assert!(check_file(Path::new("/proc/x"), "--gains-out").is_err());
        let sub = dir.path().join("report");
        assert!(check_dir(&sub, "--report").is_ok() && sub.is_dir());
        assert!(check_dir(&dir.path().join("a/b"), "--report").is_ok());
        assert!(check_dir(Path::new("/proc/eodtune-report"), "--report").is_err());
    }

    #[test]
    fn backups_never_replace_a_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("gains.toml");
        assert_eq!(keep_backup(&p, "x").expect("nothing to keep"), None);
        let stamp = file_stamp("2026-12-17T10:04:05Z");
        assert_eq!(stamp, "2026-12-17T10-04-05Z");
        let mut kept = Vec::new();
        for text in ["one", "two", "three"] {
            fs::write(&p, text).expect("write");
            kept.push(keep_backup(&p, &stamp).expect("backup").expect("kept"));
        }
        let names: Vec<String> = kept
            .iter()
            .map(|b| b.file_name().expect("name").to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "gains.2026-12-17T10-04-05Z.toml",
                "gains.2026-12-17T10-04-05Z-2.toml",
                "gains.2026-12-17T10-04-05Z-3.toml"
            ]
        );
        for (b, text) in kept.iter().zip(["one", "two", "three"]) {
            assert_eq!(fs::read_to_string(b).expect("read"), text);
        }
    }

    #[test]
    fn write_atomic_replaces_the_whole_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("g.toml");
        write_atomic(&p, b"old old old").expect("write");
        write_atomic(&p, b"new").expect("write");
        assert_eq!(fs::read(&p).expect("read"), b"new");
        let left: Vec<_> = fs::read_dir(dir.path()).expect("ls").collect();
        assert_eq!(left.len(), 1, "no temporary file left behind");
    }
}
