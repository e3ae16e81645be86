//! Command-line conventions shared by every command: colour only on a terminal and never
//! with `NO_COLOR`; emulator-only options refused on hardware interfaces.

use std::process::Command;
use std::time::Duration;

use crate::util::{bin, run};

const T: Duration = Duration::from_secs(120);

/// An SGR colour sequence (`ESC [ … m` with a colour or dim attribute), as tracing writes
/// around levels and timestamps. Cursor control (`ESC [2K`, the progress line) is not colour.
fn has_colour(text: &str) -> bool {
    [
        "\x1b[2m", "\x1b[32m", "\x1b[34m", "\x1b[33m", "\x1b[31m", "\x1b[35m", "\x1b[1m",
    ]
    .iter()
    .any(|sgr| text.contains(sgr))
}

#[test]
fn seed_is_refused_on_a_hardware_interface_before_anything_opens() {
    let o = run(&["tune", "--iface", "can:vcan0", "--arm", "--seed", "5"], T);
    assert_eq!(o.code, Some(2), "stderr: {}", o.stderr);
    assert!(
        o.stderr.contains("--seed only applies to --iface sim"),
        "{}",
        o.stderr
    );
    // Refused before the interface was opened: no SocketCAN error.
    assert!(!o.stderr.contains("SocketCAN"), "{}", o.stderr);
    // Without --seed the same command gets as far as opening the interface.
    let o = run(&["tune", "--iface", "can:vcan0", "--arm"], T);
    assert!(!o.stderr.contains("--seed"), "{}", o.stderr);
    // The seed stays legal where it means something: the emulator and montecarlo.
    let dir = crate::util::tempdir();
    let csv = dir.path().join("step.csv");
    let csv = csv.to_str().expect("utf-8 temp path");
    let o = run(
        &[
            "step",
            "--seed",
            "3",
            "--axis",
            "az",
            "--amplitude",
            "1",
            "--duration",
            "0.1",
            "--csv",
            csv,
        ],
        T,
    );
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
}

#[test]
fn no_colour_codes_on_a_redirected_stderr() {
    let o = run(&["--log", "debug", "tune", "--axis", "az"], T);
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
    assert!(
        o.stderr.contains("tuner::procedure"),
        "debug log expected: {}",
        o.stderr
    );
    assert!(
        !o.stderr.contains('\x1b'),
        "escape codes in a redirected stderr"
    );
}

/// On a terminal (a pty made by util-linux `script`): colour by default, none with NO_COLOR.
#[test]
fn colour_on_a_terminal_only_without_no_color() {
    let on_tty = |no_color: bool| -> String {
        let cmd = format!("{} --log debug tune --axis az", bin());
        let mut c = Command::new("script");
        c.args(["-qec", &cmd, "/dev/null"]).env_remove("NO_COLOR");
        if no_color {
            c.env("NO_COLOR", "1");
        }
        let out = c.output().expect("util-linux script (bsdutils) runs");
        assert!(out.status.success(), "script: {:?}", out.status);
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let plain = on_tty(true);
    assert!(plain.contains("tuner::procedure"), "{plain}");
    assert!(!has_colour(&plain), "colour despite NO_COLOR");
    let coloured = on_tty(false);
    assert!(
        has_colour(&coloured),
        "no colour on a terminal: the test would prove nothing"
    );
}

#[test]
fn results_on_stdout_diagnostics_on_stderr() {
    let o = run(&["tune", "--axis", "az"], T);
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
    assert!(
        o.stdout.contains("az: α = "),
        "tune's summary on stdout: {}",
        o.stdout
    );
    assert!(o.stdout.contains("verification PASSED"), "{}", o.stdout);
    assert!(
        !o.stderr.contains("α = "),
        "results on stderr: {}",
        o.stderr
    );
    assert!(
        o.stderr.contains("tuning the built-in emulator"),
        "the sim notice is a diagnostic: {}",
        o.stderr
    );
    let dir = crate::util::tempdir();
    let csv = dir.path().join("s.csv");
    let csv = csv.to_str().expect("utf-8 temp path");
    let o = run(
        &[
            "step",
            "--axis",
            "az",
            "--amplitude",
            "1",
            "--duration",
            "0.1",
            "--csv",
            csv,
        ],
        T,
    );
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
    assert!(o.stdout.contains("samples to"), "{}", o.stdout);
}

/// `--iface sim` is the default on the listening commands too, as everywhere else.
#[test]
fn monitor_and_record_default_to_the_built_in_emulator() {
    let o = run(&["monitor", "--count", "3"], T);
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
    assert_eq!(o.stdout.lines().count(), 3, "{}", o.stdout);
    let dir = crate::util::tempdir();
    let log = dir.path().join("r.log");
    let log = log.to_str().expect("utf-8 temp path");
    let o = run(&["record", "--out", log, "--duration", "0.1"], T);
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
    assert!(o.stdout.contains("recorded"), "{}", o.stdout);
}

/// Every command that moves an axis takes the tuner file (`--config`) and honours it: a bad
/// file is refused before anything opens (exit 2, naming the field), and its soft limits are
/// the ones the guard enforces — not only on `tune`.
#[test]
fn every_moving_command_takes_and_honours_the_tuner_config() {
    let dir = crate::util::tempdir();
    let p = |name: &str| dir.path().join(name).to_str().expect("utf-8").to_string();
    let bad = crate::util::write(
        dir.path(),
        "bad.toml",
        "[soft_limits]\nhalf_width_deg = nan\n",
    );
    let bad = bad.to_str().expect("utf-8");
    let gains = crate::util::write(dir.path(), "gains.toml", "[az]\nk = 40.0\nti_s = 0.05\n");
    let gains = gains.to_str().expect("utf-8");
    let csv = p("out.csv");
    let commands: [Vec<&str>; 7] = [
        vec!["step", "--axis", "az", "--amplitude", "1", "--csv", &csv],
        vec![
            "triangle",
            "--axis",
            "az",
            "--amplitude",
            "1",
            "--csv",
            &csv,
        ],
        vec!["relay", "--axis", "az", "--amplitude", "1"],
        vec!["fra", "--axis", "az", "--gains", gains],
        vec![
            "run",
            "--axis",
            "az",
            "--gains",
            gains,
            "--reference",
            "0.1",
            "--csv",
            &csv,
        ],
        vec!["identify", "--axis", "az"],
        vec!["tune", "--axis", "az"],
    ];
    for c in &commands {
        let mut args = c.clone();
        args.extend(["--config", bad]);
        let o = run(&args, T);
        assert_eq!(o.code, Some(2), "{c:?}: {}", o.stderr);
        assert!(
            o.stderr.contains("soft_limits.half_width_deg = NaN"),
            "{c:?}: {}",
            o.stderr
        );
        assert!(!std::path::Path::new(&csv).exists(), "{c:?} wrote output");
    }
    // The band the guard enforces is the file's: ±0.5° instead of the default ±5°.
    let narrow = crate::util::write(
        dir.path(),
        "narrow.toml",
        "[soft_limits]\nhalf_width_deg = 0.5\n",
    );
    let step = [
        "step",
        "--axis",
        "el",
        "--amplitude",
        "1",
        "--duration",
        "1",
        "--csv",
        &csv,
    ];
    let o = run(&step, T);
    assert_eq!(o.code, Some(1), "{}", o.stderr);
    assert!(o.stderr.contains("band [-5.00°, 5.00°]"), "{}", o.stderr);
    let mut with = step.to_vec();
    with.extend(["--config", narrow.to_str().expect("utf-8")]);
    let o = run(&with, T);
    assert_eq!(o.code, Some(1), "{}", o.stderr);
    assert!(o.stderr.contains("band [-0.50°, 0.50°]"), "{}", o.stderr);
}

/// The subcommands `eodtune --help` lists (without `help`).
fn subcommands() -> Vec<String> {
    let o = run(&["--help"], T);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    o.stdout
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect()
}

/// Every command: an unknown flag is a usage error (exit 2) with the usage on stderr and
/// nothing on stdout; `--help` is a result (exit 0, on stdout).
#[test]
fn every_command_refuses_an_unknown_flag_with_exit_2_and_prints_help_on_stdout() {
    let cmds = subcommands();
    assert!(cmds.len() >= 18, "{cmds:?}");
    for c in &cmds {
        let o = run(&[c, "--no-such-flag"], T);
        assert_eq!(o.code, Some(2), "{c}: {}", o.stderr);
        assert!(o.stdout.is_empty(), "{c}: stdout {:?}", o.stdout);
        assert!(o.stderr.contains("Usage: eodtune"), "{c}: {}", o.stderr);
        let o = run(&[c, "--help"], T);
        assert_eq!(o.code, Some(0), "{c} --help: {}", o.stderr);
        assert!(
            o.stdout.contains("Usage: eodtune"),
            "{c} --help: {}",
            o.stdout
        );
    }
}

/// Every command with `--json` prints exactly one JSON object on stdout (nothing else there),
/// stamped with the provenance header naming that command; diagnostics stay on stderr.
#[test]
fn every_json_result_is_one_stamped_object_on_stdout() {
    let dir = crate::util::tempdir();
    let p = |name: &str| dir.path().join(name).to_str().expect("utf-8").to_string();
    let (gains, log, rec) = (p("gains.toml"), p("tune.log"), p("rec.log"));
    let o = run(
        &[
            "tune",
            "--axis",
            "az",
            "--gains-out",
            &gains,
            "--log-frames",
            &log,
        ],
        T,
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let cases: Vec<(&str, Vec<&str>)> = vec![
        ("tune", vec!["tune", "--axis", "az", "--json"]),
        ("identify", vec!["identify", "--axis", "az", "--json"]),
        (
            "relay",
            vec!["relay", "--axis", "az", "--amplitude", "1", "--json"],
        ),
        (
            "fra",
            vec![
                "fra", "--axis", "az", "--gains", &gains, "--points", "4", "--json",
            ],
        ),
        ("check", vec!["check", "--duration", "0.5", "--json"]),
        (
            "record",
            vec!["record", "--out", &rec, "--duration", "0.1", "--json"],
        ),
        ("analyze", vec!["analyze", &log, "--json"]),
        ("montecarlo", vec!["montecarlo", "--n", "1", "--json"]),
        ("gains show", vec!["gains", "show", &gains, "--json"]),
    ];
    for (command, args) in cases {
        let o = run(&args, T);
        assert_eq!(o.code, Some(0), "{args:?}: {}", o.stderr);
        let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap_or_else(|e| {
            panic!("{args:?}: stdout is not one JSON value ({e}): {}", o.stdout)
        });
        assert!(v.is_object(), "{args:?}");
        assert_eq!(v["command"], command, "{args:?}: command");
        assert!(v["schema_version"].is_u64(), "{args:?}: schema_version");
        assert!(
            v["eodtune_version"].as_str().is_some_and(|s| !s.is_empty()),
            "{args:?}: eodtune_version"
        );
        assert!(
            !o.stderr.contains("\"schema_version\""),
            "{args:?}: JSON on stderr"
        );
    }
}
