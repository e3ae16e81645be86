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
    assert_eq!(
        toml_of(&out.stdout),
        v,
        "identify prints the same configuration"
    );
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
    let merged = toml_of(&print_config(&[
        "--config",
        partial.to_str().expect("utf-8"),
    ]));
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

    let s4 = guide_section(4)
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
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

/// Seconds since the Unix epoch of a strict `YYYY-MM-DDTHH:MM:SSZ` (RFC 3339, UTC, to the
/// second, as eodtune writes it); None if it is anything else.
fn rfc3339_utc_secs(s: &str) -> Option<i64> {
    let b = s.as_bytes();
    if b.len() != 20 || b[4] != b'-' || b[7] != b'-' || b[10] != b'T' || b[13] != b':' {
        return None;
    }
    if b[16] != b':' || b[19] != b'Z' {
        return None;
    }
    let num = |r: std::ops::Range<usize>| -> Option<i64> {
        let t = s.get(r)?;
        t.bytes()
            .all(|c| c.is_ascii_digit())
            .then(|| t.parse().ok())?
    };
    let (y, m, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
    let (hh, mm, ss) = (num(11..13)?, num(14..16)?, num(17..19)?);
    if !(1..=12).contains(&m) || !(1..=31).contains(&d) || hh > 23 || mm > 59 || ss > 60 {
        return None;
    }
    // Days from civil (H. Hinnant), independent of the code under test's own conversion.
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(days * 86_400 + hh * 3600 + mm * 60 + ss)
}

fn git(args: &[&str]) -> Option<String> {
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(util::repo())
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Every key of the header, with the values they must have.
fn assert_provenance(v: &serde_json::Value, command: &str, iface: &str, seed: Option<u64>) {
    for k in [
        "schema_version",
        "eodtune_version",
        "command",
        "created_utc",
        "iface",
        "seed",
        "tuner_config",
        "plant",
    ] {
        assert!(v.get(k).is_some(), "{command}: no key {k}");
    }
    assert_eq!(v["schema_version"], 3, "{command}");
    assert_eq!(v["command"], command);
    assert_eq!(v["iface"], iface, "{command}");
    assert_eq!(v["seed"].as_u64(), seed, "{command}: seed");
    let version = v["eodtune_version"].as_str().expect("a string");
    assert!(
        version.starts_with(env!("CARGO_PKG_VERSION")),
        "{command}: {version}"
    );
    // Built from a checkout: the revision it was built from.
    if let Some(head) = git(&["rev-parse", "HEAD"]) {
        let rev = version
            .split_once("(git ")
            .and_then(|(_, r)| r.strip_suffix(')'))
            .unwrap_or_else(|| panic!("{command}: no git revision in {version:?}"));
        let rev = rev.trim_end_matches("-dirty");
        let rev = rev.rsplit_once("-g").map_or(rev, |(_, h)| h);
        assert!(
            rev.len() >= 7 && head.starts_with(rev),
            "{command}: revision {rev:?} of {version:?} is not HEAD {head}"
        );
    }
    let created = v["created_utc"].as_str().expect("a string");
    let t = rfc3339_utc_secs(created)
        .unwrap_or_else(|| panic!("{command}: created_utc {created:?} is not RFC 3339 UTC"));
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_secs() as i64;
    assert!((now - t).abs() < 600, "{command}: {created} is not now");
    // The effective tuner configuration is the printed one.
    let printed: toml::Value = toml_of(&print_config(&[]));
    let as_json = serde_json::to_value(&printed).expect("json");
    assert_eq!(v["tuner_config"], as_json, "{command}: tuner_config");
}

#[test]
fn tune_identify_and_montecarlo_json_carry_the_provenance() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    let out = eodtune(&["tune", "--json", "--plant", plant, "--seed", "3"]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = util::json(&out.stdout);
    assert_provenance(&v, "tune", "sim", Some(3));
    assert_eq!(
        v["plant"]["noise"]["scale"], 0.0,
        "the effective plant file"
    );

    let out = eodtune(&["identify", "--json", "--axis", "az", "--plant", plant]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = util::json(&out.stdout);
    assert_provenance(&v, "identify", "sim", Some(1));
    assert!(v["axes"]["az"]["identified"]["alpha"].is_number(), "{v}");

    let out = eodtune(&["montecarlo", "--n", "2", "--seed", "5", "--json"]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = util::json(&out.stdout);
    assert_provenance(&v, "montecarlo", "sim", Some(5));
}

/// Off the emulator there is no seed (the default `--seed 1` is not recorded) and no plant
/// file.
#[test]
fn no_seed_and_no_plant_on_hardware() {
    let dir = util::tempdir();
    let cfg = util::tuner_config(dir.path(), 200.0);
    let (sim, pty) = util::spawn_serial_sim(&["--mode", "lockstep"]);
    let iface = format!("slcan:{pty}");
    let out = eodtune(&[
        "identify",
        "--iface",
        &iface,
        "--arm",
        "--axis",
        "az",
        "--json",
        "--config",
        cfg.to_str().expect("utf-8"),
    ]);
    drop(sim);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = util::json(&out.stdout);
    assert!(v["seed"].is_null(), "{}", v["seed"]);
    assert!(v["plant"].is_null(), "{}", v["plant"]);
    assert_eq!(v["iface"], iface.as_str());
    assert_eq!(v["tuner_config"]["sensor_timeout_ms"], 200.0);
    assert!(rfc3339_utc_secs(v["created_utc"].as_str().expect("str")).is_some());
}

/// Merged slices keep the header; slices of another build or configuration are refused.
#[test]
fn montecarlo_merge_keeps_the_header_and_refuses_other_builds() {
    let dir = util::tempdir();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let (a, b) = (p("a.json"), p("b.json"));
    for (shard, out) in [("0/2", &a), ("1/2", &b)] {
        let o = eodtune(&["montecarlo", "--n", "4", "--shard", shard, "--out", out]);
        assert_eq!(o.code, Some(0), "{}", o.stderr);
    }
    let out = eodtune(&["montecarlo", "merge", &a, &b, "--json"]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert_provenance(&util::json(&out.stdout), "montecarlo", "sim", Some(1));
    let merged = p("merged.json");
    let out = eodtune(&["montecarlo", "merge", &a, &b, "--out", &merged]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&merged).expect("merged")).expect("json");
    assert_provenance(&m, "montecarlo", "sim", Some(1));

    let slice: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&b).expect("b")).expect("json");
    let mut other = slice.clone();
    other["eodtune_version"] = "0.0.1 (git 0000000)".into();
    let other_build = util::write(dir.path(), "c.json", &other.to_string());
    let out = eodtune(&[
        "montecarlo",
        "merge",
        &a,
        other_build.to_str().expect("utf-8"),
    ]);
    out.assert_bad_input("different eodtune versions");
    assert!(out.stderr.contains("c.json"), "{}", out.stderr);
    let mut other = slice;
    other["tuner_config"]["relay"]["d_factor"] = 1.5.into();
    let other_cfg = util::write(dir.path(), "d.json", &other.to_string());
    let out = eodtune(&[
        "montecarlo",
        "merge",
        &a,
        other_cfg.to_str().expect("utf-8"),
    ]);
    out.assert_bad_input("relay.d_factor");
}

fn tune_into(dir: &std::path::Path, gains: &str, seed: &str, name: &str) -> serde_json::Value {
    let plant = util::clean_plant(dir);
    let report = dir.join(format!("report-{seed}"));
    let out = eodtune(&[
        "tune",
        "--json",
        "--plant",
        plant.to_str().expect("utf-8"),
        "--seed",
        seed,
        "--gains-out",
        gains,
        "--report",
        report.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    util::write(dir, name, &out.stdout);
    let v = util::json(&out.stdout);
    let md = std::fs::read_to_string(report.join("report.md")).expect("report.md");
    let block = md.split("## Summary").next().expect("head");
    for needle in [
        "| Provenance | |".to_string(),
        "| command | `eodtune tune` |".to_string(),
        format!(
            "| eodtune_version | `{}` |",
            v["eodtune_version"].as_str().expect("v")
        ),
        format!(
            "| created_utc | `{}` |",
            v["created_utc"].as_str().expect("t")
        ),
        "| iface | `sim` |".to_string(),
        format!("| seed | `{seed}` |"),
        "<summary>tuner_config".to_string(),
        "<summary>plant".to_string(),
    ] {
        assert!(
            block.contains(&needle),
            "report head lacks {needle:?}:\n{block}"
        );
    }
    let _ = out.stderr;
    v
}

fn backups(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut b: Vec<_> = std::fs::read_dir(dir)
        .expect("ls")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            n.starts_with("gains.") && n.ends_with(".toml") && n != "gains.toml"
        })
        .collect();
    b.sort();
    b
}

/// Two tunes on one --gains-out path: the first file is kept as a dated backup, byte for
/// byte; a third keeps the second without touching the first backup. The new file records
/// its provenance and loads in `run`.
#[test]
fn gains_out_keeps_the_previous_file() {
    let dir = util::tempdir();
    let gains = dir.path().join("gains.toml");
    let g = gains.to_str().expect("utf-8");
    let t1 = tune_into(dir.path(), g, "1", "t1.json");
    let first = std::fs::read_to_string(&gains).expect("first gains file");
    assert!(backups(dir.path()).is_empty());
    let rec = toml_of(&first);
    let p = &rec["provenance"];
    assert_eq!(p["command"].as_str(), Some("tune"));
    assert_eq!(p["created_utc"].as_str(), t1["created_utc"].as_str());
    assert_eq!(
        p["eodtune_version"].as_str(),
        t1["eodtune_version"].as_str()
    );
    assert_eq!(p["iface"].as_str(), Some("sim"));
    assert_eq!(p["seed"].as_integer(), Some(1));
    for axis in ["az", "el"] {
        let id = &t1["axes"][axis]["identified"];
        let d = &t1["axes"][axis]["designs"]["margin_pi"];
        let r = &p[axis];
        assert_eq!(r["design"].as_str(), Some("margin_pi"));
        for (k, want) in [
            ("alpha", &id["alpha"]),
            ("beta", &id["beta"]),
            ("delay_s", &id["delay_s"]),
            ("k180", &id["k180"]),
            ("f180_hz", &id["f180_hz"]),
            ("gm_db", &d["gm_db"]),
            ("pm_deg", &d["pm_deg"]),
            ("fc_hz", &d["fc_hz"]),
            ("ms", &d["ms"]),
        ] {
            let got = r[k].as_float().unwrap_or_else(|| panic!("{axis}.{k}: {r}"));
            let want = want.as_f64().expect("number");
            assert!(
                (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                "{axis}.{k}"
            );
        }
    }

    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    let out = eodtune(&["tune", "--plant", plant, "--seed", "2", "--gains-out", g]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let kept = backups(dir.path());
    assert_eq!(kept.len(), 1, "{kept:?}");
    assert_eq!(std::fs::read_to_string(&kept[0]).expect("backup"), first);
    let stamp = t1["created_utc"].as_str().expect("t").replace(':', "-");
    assert_eq!(
        kept[0].file_name().and_then(|n| n.to_str()),
        Some(format!("gains.{stamp}.toml").as_str()),
        "named by the time the kept file was made"
    );
    assert!(
        out.stderr.contains("the previous file is kept as")
            && out.stderr.contains(&format!("gains.{stamp}.toml")),
        "{}",
        out.stderr
    );
    let second = std::fs::read_to_string(&gains).expect("second");
    assert_ne!(second, first);

    let out = eodtune(&[
        "tune",
        "--json",
        "--plant",
        plant,
        "--seed",
        "3",
        "--gains-out",
        g,
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stderr.contains("the previous file is kept as"),
        "{}",
        out.stderr
    );
    let kept = backups(dir.path());
    assert_eq!(kept.len(), 2, "{kept:?}");
    let texts: Vec<String> = kept
        .iter()
        .map(|k| std::fs::read_to_string(k).expect("read"))
        .collect();
    assert!(
        texts.contains(&first) && texts.contains(&second),
        "{kept:?}"
    );

    // The loader ignores the provenance: `run` uses the file.
    let csv = dir.path().join("run.csv");
    let out = eodtune(&[
        "run",
        "--plant",
        plant,
        "--gains",
        g,
        "--axis",
        "az",
        "--reference",
        "0.1",
        "--duration",
        "0.2",
        "--csv",
        csv.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
}

/// `gains compare OLD NEW --model`: both controllers, and margins equal to what the tune
/// that made the model reported for the same gains (0.1 dB / 0.5°).
#[test]
fn gains_compare_shows_both_with_the_tunes_margins() {
    let dir = util::tempdir();
    let gains = dir.path().join("gains.toml");
    let g = gains.to_str().expect("utf-8");
    let t1 = tune_into(dir.path(), g, "1", "t1.json");
    let t2 = tune_into(dir.path(), g, "2", "t2.json");
    let old = backups(dir.path()).pop().expect("the backup");
    let old = old.to_str().expect("utf-8");
    for (model, tune, col) in [("t1.json", &t1, 0), ("t2.json", &t2, 1)] {
        let m = dir.path().join(model);
        let m = m.to_str().expect("utf-8");
        let out = eodtune(&["gains", "compare", old, g, "--model", m, "--json"]);
        assert_eq!(out.code, Some(0), "{}", out.stderr);
        let v = util::json(&out.stdout);
        for axis in ["az", "el"] {
            let a = &v["axes"][axis];
            assert!(
                a["model"]["source"]
                    .as_str()
                    .is_some_and(|s| s.contains(model))
            );
            let c = &a["controllers"][col];
            let d = &tune["axes"][axis]["designs"]["margin_pi"];
            let f = |x: &serde_json::Value| x.as_f64().expect("number");
            assert!(
                (f(&c["k"]) - f(&d["k"])).abs() < 1e-9,
                "{axis}: the tune's gains"
            );
            assert!(
                (f(&c["gm_db"]) - f(&d["gm_db"])).abs() < 0.1,
                "{axis}: GM {c} vs {d}"
            );
            assert!(
                (f(&c["pm_deg"]) - f(&d["pm_deg"])).abs() < 0.5,
                "{axis}: PM {c} vs {d}"
            );
            assert!(
                util::rel(f(&c["fc_hz"]), f(&d["fc_hz"])) < 0.01,
                "{axis}: fc"
            );
            assert!(util::rel(f(&c["ms"]), f(&d["ms"])) < 0.01, "{axis}: Ms");
            assert!(a["controllers"][1 - col]["k"].is_number(), "both shown");
        }
    }
    // The table names both files and every row.
    let out = eodtune(&["gains", "compare", old, g]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    for needle in [
        old,
        g,
        "OLD",
        "NEW",
        "K (V per rad/s)",
        "Ti (s)",
        "Td (s)",
        "anti-windup",
        "gain margin (dB)",
        "phase margin (°)",
        "gain crossover fc (Hz)",
        "phase crossover (Hz)",
        "Ms",
        "identified model recorded in",
    ] {
        assert!(
            out.stdout.contains(needle),
            "lacks {needle:?}:\n{}",
            out.stdout
        );
    }
    // A file without provenance is judged on the NEW file's recorded model, or the nominal.
    let bare = util::write(dir.path(), "bare.toml", "[az]\nk = 60.0\nti_s = 0.04\n");
    let bare = bare.to_str().expect("utf-8");
    let out = eodtune(&["gains", "show", bare]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(out.stdout.contains("nominal model"), "{}", out.stdout);
    // Bad files: exit 2, naming the file.
    let garbage = util::write(dir.path(), "garbage.toml", "[az]\nk = -1.0\nti_s = 0.04\n");
    eodtune(&["gains", "compare", garbage.to_str().expect("utf-8"), g])
        .assert_bad_input("garbage.toml");
    eodtune(&["gains", "compare", bare, "missing.toml"]).assert_bad_input("missing.toml");
    let not_json = util::write(dir.path(), "model.json", "{\"axes\": {}}");
    eodtune(&[
        "gains",
        "compare",
        bare,
        g,
        "--model",
        not_json.to_str().expect("utf-8"),
    ])
    .assert_bad_input("model.json");
}
