//! Build script of the `eodtune` binary: the version string `eodtune --version` prints.
//!
//! Built from a git checkout, it is `<crate version> (git <describe>)`, where `<describe>` is
//! `git describe --always --dirty` (a short hash, `-dirty` when the work tree has changes).
//! Built from a packaged crate (`cargo install` from a tarball or the registry: no `.git`), it
//! falls back to the commit `cargo package` recorded in `.cargo_vcs_info.json`, and else to
//! the crate version alone. Nothing here may fail the build: every git problem is a fallback.
//! No dependencies: std only.

use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_else(|_| "0.0.0".into());
    let manifest_dir = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    println!("cargo::rerun-if-changed=build.rs");
    let rev = git_describe(&manifest_dir).or_else(|| vcs_info(&manifest_dir));
    let long = match rev {
        Some(rev) => format!("{version} (git {rev})"),
        None => version,
    };
    println!("cargo::rustc-env=EODTUNE_VERSION={long}");
}

/// Run git in `dir`; its trimmed stdout, or None on any failure.
fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!s.is_empty()).then_some(s)
}

/// `git describe --always --dirty` if `dir` is the top of a git work tree (not merely inside
/// some other repository, as an unpacked crate under a user's own checkout would be). Asks
/// cargo to rerun the script when HEAD, the branch, the index or the sources change.
fn git_describe(dir: &Path) -> Option<String> {
    let top = git(dir, &["rev-parse", "--show-toplevel"])?;
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if !same(Path::new(&top), dir) {
        return None;
    }
    // Git's own files live elsewhere in a linked work tree: ask git where.
    let mut watch = vec!["HEAD".to_string(), "index".into(), "packed-refs".into()];
    if let Some(branch) = git(dir, &["symbolic-ref", "-q", "HEAD"]) {
        watch.push(branch);
    }
    for name in &watch {
        if let Some(p) = git(dir, &["rev-parse", "--git-path", name]) {
            let p = if Path::new(&p).is_absolute() {
                PathBuf::from(p)
            } else {
                dir.join(p)
            };
            if p.exists() {
                println!("cargo::rerun-if-changed={}", p.display());
            }
        }
    }
    // An edit that is not yet staged changes no git file but makes the tree dirty.
    for src in [
        "src",
        "tests",
        "benches",
        "hal",
        "tuner",
        "vcan-sim",
        "Cargo.toml",
        "Cargo.lock",
    ] {
        if dir.join(src).exists() {
            println!("cargo::rerun-if-changed={src}");
        }
    }
    git(dir, &["describe", "--always", "--dirty"])
}

/// The commit `cargo package` wrote into `.cargo_vcs_info.json` (`"sha1": "<40 hex>"`),
/// shortened to 7 digits.
fn vcs_info(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join(".cargo_vcs_info.json")).ok()?;
    let rest = &text[text.find("\"sha1\"")? + "\"sha1\"".len()..];
    let start = rest.find('"')? + 1;
    let hash: String = rest[start..]
        .chars()
        .take_while(char::is_ascii_hexdigit)
        .collect();
    (hash.len() >= 7).then(|| hash[..7].to_string())
}
