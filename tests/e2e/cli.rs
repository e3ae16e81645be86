//! The command line end to end: bad input gives a clear message and exit code 1, never a
//! panic; the tune's JSON, report and gains files; `sim --print-config`; `monitor`.

use std::time::Duration;

use crate::util::{self, Output};

const T: Duration = Duration::from_secs(120);

fn eodtune(args: &[&str]) -> Output {
    util::run(args, T)
}

#[test]
fn bad_iface_strings_are_clear_errors() {
    for bad in [
        "bogus",
        "",
        "can:",
        "slcan:",
        "slcan:/dev/ttyACM0@fast",
        "vcan0",
    ] {
        let out = eodtune(&["tune", "--iface", bad, "--arm"]);
        // hal::iface lists the accepted forms.
        out.assert_clean_failure("can:<ifname>");
    }
    let out = eodtune(&["monitor", "--iface", "socketcan:can0", "--count", "1"]);
    out.assert_clean_failure("slcan:<path>");
}

#[test]
fn plant_file_problems_are_clear_errors() {
    let dir = util::tempdir();
    let missing = dir.path().join("nope.toml");
    let out = eodtune(&["tune", "--plant", missing.to_str().expect("utf-8")]);
    out.assert_clean_failure("nope.toml");

    let garbage = util::write(dir.path(), "garbage.toml", "this is = = not toml [[[\n");
    let out = eodtune(&["tune", "--plant", garbage.to_str().expect("utf-8")]);
    out.assert_clean_failure("garbage.toml");

    let unknown = util::write(dir.path(), "unknown.toml", "[az]\nr_ohmm = 5.0\n");
    let out = eodtune(&["tune", "--plant", unknown.to_str().expect("utf-8")]);
    out.assert_clean_failure("r_ohmm");

    // The emulator refuses it too, before printing its pty.
    let out = eodtune(&[
        "sim",
        "--serial",
        "--plant",
        unknown.to_str().expect("utf-8"),
    ]);
    out.assert_clean_failure("r_ohmm");
    assert!(!out.stdout.contains("SLCAN"), "{}", out.stdout);

    // --plant is for the built-in emulator only.
    let out = eodtune(&[
        "tune",
        "--iface",
        "slcan:/dev/null",
        "--arm",
        "--plant",
        garbage.to_str().expect("utf-8"),
    ]);
    out.assert_clean_failure("--plant only applies");
}

#[test]
fn bad_numbers_are_clear_errors() {
    eodtune(&["tune", "--pm", "120"]).assert_clean_failure("phase margin");
    eodtune(&["tune", "--pm", "nan"]).assert_clean_failure("phase margin");
    eodtune(&["sim", "--serial", "--watchdog-ms", "0"]).assert_clean_failure("watchdog");
    eodtune(&["sim", "--serial", "--fault", "loss=2"]).assert_clean_failure("probability");
    eodtune(&["sim", "--serial", "--fault", "jitter=1"]).assert_clean_failure("unknown fault");
    eodtune(&["sim"]).assert_clean_failure("needs a transport");
    eodtune(&["sim", "--iface", "sim"]).assert_clean_failure("can:IFNAME");
    eodtune(&["monitor", "--iface", "sim", "--duration=-1"]).assert_clean_failure("duration");
}

#[test]
fn hardware_paths_that_do_not_exist_are_clear_errors() {
    let out = eodtune(&["tune", "--iface", "slcan:/dev/does-not-exist", "--arm"]);
    out.assert_clean_failure("/dev/does-not-exist");
    let out = eodtune(&[
        "monitor",
        "--iface",
        "slcan:/dev/does-not-exist",
        "--count",
        "1",
    ]);
    out.assert_clean_failure("/dev/does-not-exist");
    // No CAN in this kernel (or no such interface on a CAN-capable one): it says which.
    let out = eodtune(&["tune", "--iface", "can:nonexistent0", "--arm"]);
    out.assert_clean_failure("nonexistent0");
    let out = eodtune(&["sim", "--iface", "can:nonexistent0"]);
    out.assert_clean_failure("nonexistent0");
    let out = eodtune(&[
        "record",
        "--iface",
        "can:nonexistent0",
        "--out",
        "/dev/null",
    ]);
    out.assert_clean_failure("nonexistent0");
}

#[test]
fn tune_on_hardware_needs_arm() {
    let (sim, path) = util::spawn_serial_sim(&["--mode", "lockstep"]);
    let out = eodtune(&["tune", "--iface", &format!("slcan:{path}")]);
    out.assert_clean_failure("--arm");
    drop(sim);
}

/// Issue 4's JSON keys, on the noise- and friction-free plant (the default plant's accuracy
/// is being worked on elsewhere; this checks the shape and the basic sanity of the numbers).
#[test]
fn tune_json_has_the_keys_of_issue_4() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let out = eodtune(&["tune", "--json", "--plant", plant.to_str().expect("utf-8")]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = util::json(&out.stdout);
    assert!(v["wall_time_s"].as_f64().is_some_and(|t| t > 0.0), "{v}");
    for axis in ["az", "el"] {
        let a = &v["axes"][axis];
        for k in [
            "alpha",
            "beta",
            "delay_s",
            "k180",
            "f180_hz",
            "uf_volts",
            "us_volts",
            "noise_var_fine",
            "noise_var_coarse",
        ] {
            assert!(a["identified"][k].is_number(), "{axis}.identified.{k}: {a}");
        }
        for d in ["zn_pi", "amigo_pi", "margin_pi", "zn_pid", "amigo_pid"] {
            for k in ["K", "Ti", "gm_db", "pm_deg", "fc_hz", "ms"] {
                let x = &a["designs"][d][k];
                // gm_db may be null (infinite gain margin).
                assert!(
                    x.is_number() || (k == "gm_db" && x.is_null()),
                    "{axis}.designs.{d}.{k}: {x}"
                );
            }
        }
        for d in ["zn_pid", "amigo_pid"] {
            assert!(a["designs"][d]["Td"].is_number(), "{axis}.{d}.Td");
        }
        assert_eq!(a["chosen"], "margin_pi");
        assert_eq!(a["verification"]["passed"], true, "{a}");
        for k in ["overshoot_pct", "rise_time_s", "settling_time_s"] {
            assert!(a["verification"][k].is_number(), "{axis}.verification.{k}");
        }
        assert!(a["plant_time_s"].as_f64().is_some_and(|t| t > 0.0));
        assert!(a["wall_time_s"].as_f64().is_some_and(|t| t > 0.0));
        // The default margin rule meets the requested 45° within the design tolerance.
        let pm = a["designs"]["margin_pi"]["pm_deg"].as_f64().expect("pm");
        assert!((pm - 45.0).abs() < 1.0, "{axis}: PM {pm}°");
    }
    assert!(v["errors"].as_object().is_some_and(|e| e.is_empty()), "{v}");
}

#[test]
fn tune_report_gains_out_and_run() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    let report = dir.path().join("report");
    let gains = dir.path().join("gains.toml");
    let out = eodtune(&[
        "tune",
        "--plant",
        plant,
        "--report",
        report.to_str().expect("utf-8"),
        "--gains-out",
        gains.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stderr.contains("built-in emulator"),
        "says it tunes the emulator"
    );
    let md = std::fs::read_to_string(report.join("report.md")).expect("report.md");
    let svgs: Vec<_> = std::fs::read_dir(&report)
        .expect("report dir")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "svg"))
        .collect();
    // Relay, RLS and Bode and verification plots for each axis: 8 SVGs (issue 4).
    assert_eq!(svgs.len(), 8, "{svgs:?}");
    for svg in &svgs {
        let text = std::fs::read_to_string(svg).expect("svg");
        assert!(text.contains("<svg"), "{}", svg.display());
        let name = svg.file_name().and_then(|n| n.to_str()).expect("name");
        assert!(md.contains(name), "report.md links {name}");
    }
    let g = std::fs::read_to_string(&gains).expect("gains file");
    let parsed: toml::Value = toml::from_str(&g).expect("gains file is TOML");
    assert!(
        parsed.get("az").is_some() && parsed.get("el").is_some(),
        "{g}"
    );

    let csv = dir.path().join("run.csv");
    let out = eodtune(&[
        "run",
        "--plant",
        plant,
        "--gains",
        gains.to_str().expect("utf-8"),
        "--axis",
        "az",
        "--reference",
        "0.1",
        "--duration",
        "0.5",
        "--csv",
        csv.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let text = std::fs::read_to_string(&csv).expect("csv");
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    let cols: Vec<&str> = header.split(',').collect();
    let gyro = cols
        .iter()
        .position(|c| c.starts_with("gyro"))
        .unwrap_or_else(|| panic!("no gyro column in {header}"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    // 0.5 s at 512 Hz.
    assert!((250..=260).contains(&rows.len()), "{} rows", rows.len());
    // The loop with the verified gains settles on the 0.1 rad/s reference (verification
    // criterion: within 5 % at the end).
    let tail: Vec<f64> = rows[rows.len() - 50..].iter().map(|r| r[gyro]).collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    assert!(util::rel(mean, 0.1) < 0.05, "settled at {mean} rad/s");
}

#[test]
fn print_config_parses_back_as_the_default_plant() {
    let out = eodtune(&["sim", "--print-config"]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let dir = util::tempdir();
    let p = util::write(dir.path(), "plant.toml", &(out.stdout + "\n"));
    let cfg = vcan_sim::PlantConfig::from_file(&p).expect("the printed config parses");
    assert_eq!(cfg, vcan_sim::PlantConfig::default());
}

#[test]
fn monitor_sim_prints_decoded_lines() {
    let out = util::run(&["monitor", "--iface", "sim", "--count", "20"], T);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert_eq!(lines.len(), 20, "{}", out.stdout);
    for l in &lines {
        assert!(
            [
                "SENS_AZ tick=",
                "SENS_EL tick=",
                "NODE_STATUS state=",
                "NODE_STATS "
            ]
            .iter()
            .any(|k| l.contains(k)),
            "undecoded line {l:?}"
        );
    }
    assert!(
        lines.iter().any(|l| l.contains("SENS_EL")),
        "{}",
        out.stdout
    );
}
