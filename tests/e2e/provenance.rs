//! Where results come from: the provenance header on `tune`, `identify` and `montecarlo`
//! JSON, the report and the gains file; `--print-config` and the guide's configuration
//! block; gains files with a history (`--gains-out` backups, `gains compare`, `gains show`).

use std::time::Duration;

use crate::util::{self, Output};

const T: Duration = Duration::from_secs(120);

fn eodtune(args: &[&str]) -> Output {
    util::run(args, T)
}

fn toml_of(text: &str) -> toml::Value {
    toml::from_str(text).unwrap_or_else(|e| panic!("not TOML ({e}): {text}"))
}

/// The guide's section `## N.` up to the next `## `.
fn guide_section(n: u32) -> String {
    let text = std::fs::read_to_string(util::repo().join("docs/GUIDE.md")).expect("GUIDE.md");
    let start = text
        .find(&format!("\n## {n}. "))
        .unwrap_or_else(|| panic!("GUIDE.md has no section {n}"));
    let rest = &text[start + 1..];
    let end = rest[3..].find("\n## ").map_or(rest.len(), |e| e + 3);
    rest[..end].to_string()
}

/// The first fenced block of `lang` in `md`.
fn fenced(md: &str, lang: &str) -> String {
    let open = format!("```{lang}\n");
    let start = md.find(&open).expect("a fenced block") + open.len();
    let len = md[start..].find("```").expect("a closing fence");
    md[start..start + len].to_string()
}

fn print_config(extra: &[&str]) -> String {
    let mut args = vec!["tune", "--print-config"];
    args.extend_from_slice(extra);
    let out = eodtune(&args);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    out.stdout + "\n"
}

#[test]
fn print_config_prints_the_defaults_and_opens_nothing() {
    let text = print_config(&[]);
    let v = toml_of(&text);
    assert_eq!(v["relay"]["d_start_volts"].as_float(), Some(2f64.sqrt()));
    assert_eq!(v["sensor_timeout_ms"].as_float(), Some(10.0));
    // No interface is opened: a hardware interface that does not exist (and no --arm) is
    // never touched.
    let out = eodtune(&[
        "tune",
        "--print-config",
        "--iface",
        "slcan:/dev/eodtune-no-such-adapter",
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert_eq!(toml_of(&out.stdout), v);
    let out = eodtune(&["identify", "--print-config"]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert_eq!(toml_of(&out.stdout), v, "identify prints the same configuration");
}

/// The printed configuration loads back through --config unchanged, and a partial file is
/// merged with the defaults.
#[test]
fn print_config_round_trips_through_config() {
    let dir = util::tempdir();
    let text = print_config(&[]);
    let p = util::write(dir.path(), "tuner.toml", &text);
    let again = print_config(&["--config", p.to_str().expect("utf-8")]);
    assert_eq!(again, text, "byte for byte");

    let partial = util::write(
        dir.path(),
        "partial.toml",
        "[relay]\nd_factor = 1.5\n[soft_limits]\nhalf_width_deg = 3.0\n",
    );
    let merged = toml_of(&print_config(&["--config", partial.to_str().expect("utf-8")]));
    let mut want = toml_of(&text);
    want["relay"]["d_factor"] = toml::Value::Float(1.5);
    want["soft_limits"]["half_width_deg"] = toml::Value::Float(3.0);
    assert_eq!(merged, want);

    // A bad file is still refused (exit 2), --print-config or not.
    let bad = util::write(dir.path(), "bad.toml", "[relay]\nd_factor = 9.0\n");
    eodtune(&[
        "tune",
        "--print-config",
        "--config",
        bad.to_str().expect("utf-8"),
    ])
    .assert_bad_input("relay.d_factor");
}

/// docs/GUIDE.md §9 shows the defaults: its TOML block has the keys and values
/// `--print-config` prints; the relay levels and the excitation quoted in §4 are the ones
/// these defaults give.
#[test]
fn the_guide_quotes_the_printed_configuration() {
    let printed = toml_of(&print_config(&[]));
    let s9 = guide_section(9);
    let block = toml_of(&fenced(&s9, "toml"));
    assert_eq!(
        block, printed,
        "docs/GUIDE.md §9's block differs from `eodtune tune --print-config`"
    );

    let s4 = guide_section(4).split_whitespace().collect::<Vec<_>>().join(" ");
    let relay = &printed["relay"];
    let (d0, f) = (
        relay["d_start_volts"].as_float().expect("d_start"),
        relay["d_factor"].as_float().expect("d_factor"),
    );
    let levels = [d0, d0 * f, d0 * f * f];
    let phase_table = format!(
        "relay on the gyro rate at ±{:.1}, {:.1} and {:.1} V",
        levels[0], levels[1], levels[2]
    );
    assert!(s4.contains(&phase_table), "§4 should say {phase_table:?}");
    let ramp = format!(
        "watch `u` step up ({:.2}, {:.2}, {:.2} V",
        levels[0], levels[1], levels[2]
    );
    assert!(s4.contains(&ramp), "§4 should say {ramp:?}");
    let rms = format!(
        "up to {} rad/s RMS",
        printed["excitation"]["rms_rad_s"].as_float().expect("rms")
    );
    assert!(s4.contains(&rms), "§4 should say {rms:?}");
}
