//! Shared helpers: child processes that are always reaped, plant and tuner files, JSON
//! comparison, python-can.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The binary under test (built by cargo together with this test).
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_eodtune")
}

/// The repository root (for docs/protocol.dbc).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A child process whose stdout lines and stderr text are collected on threads. Dropping it
/// kills the process (SIGTERM, then SIGKILL) and reaps it, on every path out of a test.
pub struct Proc {
    child: Option<Child>,
    lines: Receiver<String>,
    stdout: Arc<Mutex<Vec<String>>>,
    stderr: Arc<Mutex<String>>,
    readers: Vec<std::thread::JoinHandle<()>>,
    status: Option<ExitStatus>,
}

impl Proc {
    pub fn spawn(program: &str, args: &[&str]) -> Proc {
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {program}: {e}"));
        let out = child.stdout.take().expect("piped stdout");
        let mut err = child.stderr.take().expect("piped stderr");
        let (tx, lines) = channel();
        let stdout = Arc::new(Mutex::new(Vec::new()));
        let stderr = Arc::new(Mutex::new(String::new()));
        let all = Arc::clone(&stdout);
        let r1 = std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                all.lock().expect("lock").push(line.clone());
                let _ = tx.send(line);
            }
        });
        let e = Arc::clone(&stderr);
        let r2 = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            loop {
                match err.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => e
                        .lock()
                        .expect("lock")
                        .push_str(&String::from_utf8_lossy(&buf[..n])),
                }
            }
        });
        Proc {
            child: Some(child),
            lines,
            stdout,
            stderr,
            readers: vec![r1, r2],
            status: None,
        }
    }

    /// `eodtune ARGS…`
    pub fn eodtune(args: &[&str]) -> Proc {
        Proc::spawn(bin(), args)
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// The next stdout line, waiting at most `timeout`.
    pub fn next_line(&self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// Wait for a line on stderr containing `needle`.
    pub fn wait_stderr(&self, needle: &str, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.stderr().contains(needle) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    pub fn stderr(&self) -> String {
        self.stderr.lock().expect("lock").clone()
    }

    pub fn stdout_lines(&self) -> Vec<String> {
        self.stdout.lock().expect("lock").clone()
    }

    pub fn is_running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(c) => matches!(c.try_wait(), Ok(None)),
            None => false,
        }
    }

    /// Send a signal (by number, via `kill`) to the process.
    pub fn signal(&self, sig: &str) {
        let _ = Command::new("kill")
            .args([format!("-{sig}"), self.pid().to_string()])
            .status();
    }

    /// Wait for the process to exit by itself within `timeout`; kill it otherwise.
    /// Returns the exit status if it exited in time.
    pub fn wait(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + timeout;
        let mut child = self.child.take()?;
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if Instant::now() < end => std::thread::sleep(Duration::from_millis(10)),
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    break None;
                }
            }
        };
        for r in self.readers.drain(..) {
            let _ = r.join();
        }
        self.status = status;
        status
    }

    /// SIGTERM, and wait for a clean exit.
    pub fn terminate(&mut self, timeout: Duration) -> Option<ExitStatus> {
        if self.child.is_some() {
            self.signal("TERM");
        }
        self.wait(timeout)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .args(["-TERM".to_string(), c.id().to_string()])
                .status();
            let end = Instant::now() + Duration::from_secs(2);
            while Instant::now() < end {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The result of a finished command.
#[derive(Debug)]
pub struct Output {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

impl Output {
    /// Exit code 1 (the run failed), a message naming `needle` on stderr, and no panic.
    pub fn assert_clean_failure(&self, needle: &str) {
        self.assert_error(1, "eodtune: error:", needle);
    }

    /// Exit code 2 (usage or refused input, before anything moved), a message naming
    /// `needle` on stderr, and no panic. Our own refusals print `eodtune: error:`, clap's
    /// `error:`.
    pub fn assert_bad_input(&self, needle: &str) {
        self.assert_error(2, "error:", needle);
    }

    fn assert_error(&self, code: i32, prefix: &str, needle: &str) {
        assert_eq!(self.code, Some(code), "exit code; stderr: {}", self.stderr);
        assert!(!self.stderr.contains("panicked"), "panic: {}", self.stderr);
        assert!(
            self.stderr.contains(prefix),
            "no error line: {}",
            self.stderr
        );
        assert!(
            self.stderr.to_lowercase().contains(&needle.to_lowercase()),
            "stderr should mention {needle:?}: {}",
            self.stderr
        );
    }
}

/// Run `eodtune ARGS…` to completion (killed after `timeout`: a hang is a failure).
pub fn run(args: &[&str], timeout: Duration) -> Output {
    let mut p = Proc::eodtune(args);
    let status = p.wait(timeout);
    assert!(
        status.is_some(),
        "eodtune {args:?} did not finish within {timeout:?}; stderr: {}",
        p.stderr()
    );
    Output {
        code: status.and_then(|s| s.code()),
        stdout: p.stdout_lines().join("\n"),
        stderr: p.stderr(),
    }
}

/// The ticks the driver held at zero during each run of work between ticks, from its debug
/// log (`--log tuner::driver=debug`: "work between ticks done … held=N").
pub fn held_ticks(stderr: &str) -> Vec<u64> {
    stderr
        .lines()
        .filter(|l| l.contains("work between ticks done"))
        .filter_map(|l| l.split("held=").nth(1))
        .filter_map(|h| h.split_whitespace().next()?.parse().ok())
        .collect()
}

/// Tests that load every core (the montecarlo populations) and tests that time the
/// emulator's 512 Hz deadlines in real time never run at once in this binary: on a 2-core
/// machine a population running beside a real-time tune starved the emulator 100 ms at a
/// time (101 overruns, the latest tick 12.7 ms late, on each of five attempts). Each such
/// test holds this for its whole run. (`cargo nextest` runs each test in its own process;
/// `.config/nextest.toml` puts the same tests in one group there.)
pub fn exclusive_cores() -> std::sync::MutexGuard<'static, ()> {
    static CORES: std::sync::Mutex<()> = std::sync::Mutex::new(());
    CORES
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A scratch directory removed at the end of the test.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

/// Noise and Coulomb friction off: the plant the tune is identified on deterministically
/// (the default plant's identification is another engineer's work in progress).
pub const CLEAN_PLANT: &str = "[noise]\nscale = 0.0\n[az]\ncoulomb_friction_nm = 0.0\n\
                               [el]\ncoulomb_friction_nm = 0.0\n";

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write file");
    p
}

pub fn clean_plant(dir: &Path) -> PathBuf {
    write(dir, "clean.toml", CLEAN_PLANT)
}

/// A tuner config with a sensor-loss bound of `ms` (the hardware default is 10 ms; a busy
/// shared CI machine or a TCG VM needs more slack).
pub fn tuner_config(dir: &Path, ms: f64) -> PathBuf {
    write(dir, "tuner.toml", &format!("sensor_timeout_ms = {ms:.1}\n"))
}

/// Start `eodtune sim --serial ARGS…` and return it with the pty path it printed.
pub fn spawn_serial_sim(args: &[&str]) -> (Proc, String) {
    let mut all = vec!["sim", "--serial"];
    all.extend_from_slice(args);
    let p = Proc::eodtune(&all);
    let line = p
        .next_line(Duration::from_secs(20))
        .unwrap_or_else(|| panic!("sim printed no SLCAN line; stderr: {}", p.stderr()));
    let path = line
        .strip_prefix("SLCAN ")
        .unwrap_or_else(|| panic!("first stdout line {line:?} is not `SLCAN <path>`"))
        .to_string();
    assert!(
        path.starts_with("/dev/pts/"),
        "pty path {path:?} should be /dev/pts/N"
    );
    (p, path)
}

pub fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// Relative difference |a − b| / |b|.
pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// The numbers ARCHITECTURE.md A4 compares across transports: α, f180 and the chosen design's K, Ti.
pub fn key_numbers(v: &serde_json::Value, axis: &str) -> [(String, f64); 4] {
    let a = &v["axes"][axis];
    let chosen = a["chosen"].as_str().expect("chosen design");
    let num = |x: &serde_json::Value, what: &str| {
        x.as_f64()
            .unwrap_or_else(|| panic!("{axis}: {what} is not a number in {a}"))
    };
    [
        ("alpha".into(), num(&a["identified"]["alpha"], "alpha")),
        ("f180_hz".into(), num(&a["identified"]["f180_hz"], "f180")),
        ("K".into(), num(&a["designs"][chosen]["k"], "k")),
        ("Ti".into(), num(&a["designs"][chosen]["ti_s"], "ti_s")),
    ]
}

/// ARCHITECTURE.md A4: the same tune over another transport gives the in-process result within 2 %.
pub fn assert_same_tune(got: &serde_json::Value, reference: &serde_json::Value, tol: f64) {
    for axis in ["az", "el"] {
        let g = key_numbers(got, axis);
        let r = key_numbers(reference, axis);
        for ((name, a), (_, b)) in g.iter().zip(r.iter()) {
            assert!(
                rel(*a, *b) <= tol,
                "{axis}.{name}: {a} vs in-process {b} (tolerance {:.0} %)",
                tol * 100.0
            );
        }
    }
}

/// The python interpreter with python-can, cantools and pyserial (`EODTUNE_PYTHON`).
pub fn python() -> String {
    std::env::var("EODTUNE_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Run a python script with arguments; the script prints `NO_PYTHON_DEPS <why>` and exits
/// 3 if an import fails. Returns stdout.
pub fn run_python(script: &str, args: &[&str], timeout: Duration) -> String {
    let mut all = vec!["-c", script];
    all.extend_from_slice(args);
    let py = python();
    let mut p = Proc::spawn(&py, &all);
    let status = p.wait(timeout);
    let out = p.stdout_lines().join("\n");
    assert!(
        !out.contains("NO_PYTHON_DEPS"),
        "{out}: run `pip install -r ci/requirements.txt` (or set EODTUNE_PYTHON)"
    );
    let status = status.unwrap_or_else(|| {
        panic!(
            "python did not finish within {timeout:?}; stdout: {out}; stderr: {}",
            p.stderr()
        )
    });
    assert!(
        status.success(),
        "python failed ({status}); stdout: {out}; stderr: {}",
        p.stderr()
    );
    out
}

/// The prologue of every python script: imports with the pip hint.
pub const PY_IMPORTS: &str = r#"
import sys
try:
    import can, cantools, serial
except ImportError as e:
    print("NO_PYTHON_DEPS %s" % e, flush=True)
    sys.exit(3)
"#;
