//! `eodtune --version` (crate version plus the git revision of a checkout), `eodtune
//! completions SHELL` and `eodtune man`.

use std::process::Command;
use std::time::Duration;

use crate::util::{self, Output};

const T: Duration = Duration::from_secs(60);

fn eodtune(args: &[&str]) -> Output {
    util::run(args, T)
}

fn ok(args: &[&str]) -> String {
    let out = eodtune(args);
    assert_eq!(
        out.code,
        Some(0),
        "eodtune {args:?}; stderr: {}",
        out.stderr
    );
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    out.stdout
}

/// The short hash of HEAD when the sources are a git checkout with git on PATH.
fn git_head() -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(util::repo())
        .args(["rev-parse", "--short=7", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

#[test]
fn version_names_the_crate_version_and_the_git_revision() {
    let v = ok(&["--version"]);
    let prefix = concat!("eodtune ", env!("CARGO_PKG_VERSION"));
    assert!(v.starts_with(prefix), "{v:?}");
    assert_eq!(v.lines().count(), 1, "{v:?}");
    match git_head() {
        // `git describe --always` gives the short hash (or tag-N-g<hash>): it names HEAD.
        Some(head) => {
            let rest = v[prefix.len()..].trim();
            assert!(
                rest.starts_with("(git ") && rest.ends_with(')'),
                "want `{prefix} (git REV)`, got {v:?}"
            );
            let head7 = &head[..7.min(head.len())];
            assert!(rest.contains(head7), "{v:?} should name HEAD {head}");
        }
        None => assert!(v.trim() == prefix || v.contains("(git "), "{v:?}"),
    }
    // -V says the same.
    assert_eq!(ok(&["-V"]), v);
}

#[test]
fn bash_completion_loads_and_knows_the_subcommands() {
    let script = ok(&["completions", "bash"]);
    for sub in ["tune", "sim", "fra", "monitor", "completions", "man"] {
        assert!(script.contains(sub), "no {sub} in the bash completion");
    }
    let dir = util::tempdir();
    let path = util::write(dir.path(), "eodtune.bash", &script);
    // The script is valid bash and registers a completion function for eodtune.
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "source '{}' && complete -p eodtune",
            path.display()
        ))
        .output()
        .expect("run bash");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("-F _eodtune eodtune"), "{text}");
}

#[test]
fn completions_for_every_shell_and_a_clear_error_otherwise() {
    assert!(ok(&["completions", "zsh"]).starts_with("#compdef eodtune"));
    assert!(ok(&["completions", "fish"]).contains("complete -c eodtune"));
    assert!(!ok(&["completions", "elvish"]).is_empty());
    assert!(!ok(&["completions", "powershell"]).is_empty());
    // A usage error (clap: exit 2) naming the accepted shells, not a panic.
    let out = eodtune(&["completions", "tcsh"]);
    assert_eq!(out.code, Some(2), "{}", out.stderr);
    assert!(out.stderr.contains("possible values"), "{}", out.stderr);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
}

#[test]
fn man_page_is_roff_for_eodtune_with_every_subcommand() {
    let page = ok(&["man"]);
    let version = ok(&["--version"]);
    assert!(
        page.contains(".TH eodtune 1"),
        "{}",
        &page[..page.len().min(400)]
    );
    // The title line carries the same version string as --version.
    assert!(page.contains(version.trim()), "{version}");
    for section in [".SH NAME", ".SH SYNOPSIS", ".SH OPTIONS", ".SH SUBCOMMANDS"] {
        assert!(page.contains(section), "no {section}");
    }
    for sub in [
        "tune", "sim", "step", "relay", "identify", "fra", "run", "record", "monitor",
    ] {
        assert!(page.contains(&format!("eodtune\\-{sub}(1)")), "no {sub}");
    }
}

#[test]
fn man_dir_writes_one_page_per_subcommand() {
    let dir = util::tempdir();
    let d = dir.path().to_str().expect("utf-8");
    let out = ok(&["man", "--dir", d]);
    assert!(out.is_empty(), "{out}");
    for page in [
        "eodtune.1",
        "eodtune-tune.1",
        "eodtune-sim.1",
        "eodtune-completions.1",
    ] {
        let text = std::fs::read_to_string(dir.path().join(page))
            .unwrap_or_else(|e| panic!("{page}: {e}"));
        assert!(text.contains(".TH eodtune"), "{page}");
    }
    let missing = dir.path().join("nope");
    let out = eodtune(&["man", "--dir", missing.to_str().expect("utf-8")]);
    out.assert_clean_failure("not a directory");
}
