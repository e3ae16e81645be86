//! The command line end to end: bad input gives a clear message and exit code 2 before
//! anything moves, a failed run exit code 1, never a panic; nothing measured is lost; the tune's JSON, report and gains files; `sim --print-config`; `monitor`.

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
        out.assert_bad_input("can:<ifname>");
    }
    let out = eodtune(&["monitor", "--iface", "socketcan:can0", "--count", "1"]);
    out.assert_bad_input("slcan:<path>");
}

#[test]
fn plant_file_problems_are_clear_errors() {
    let dir = util::tempdir();
    let missing = dir.path().join("nope.toml");
    let out = eodtune(&["tune", "--plant", missing.to_str().expect("utf-8")]);
    out.assert_bad_input("nope.toml");

    let garbage = util::write(dir.path(), "garbage.toml", "this is = = not toml [[[\n");
    let out = eodtune(&["tune", "--plant", garbage.to_str().expect("utf-8")]);
    out.assert_bad_input("garbage.toml");

    let unknown = util::write(dir.path(), "unknown.toml", "[az]\nr_ohmm = 5.0\n");
    let out = eodtune(&["tune", "--plant", unknown.to_str().expect("utf-8")]);
    out.assert_bad_input("r_ohmm");

    // The emulator refuses it too, before printing its pty.
    let out = eodtune(&[
        "sim",
        "--serial",
        "--plant",
        unknown.to_str().expect("utf-8"),
    ]);
    out.assert_bad_input("r_ohmm");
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
    out.assert_bad_input("--plant only applies");
}

#[test]
fn bad_numbers_are_clear_errors() {
    eodtune(&["tune", "--pm", "120"]).assert_bad_input("phase margin");
    eodtune(&["tune", "--pm", "nan"]).assert_bad_input("phase margin");
    eodtune(&["sim", "--serial", "--watchdog-ms", "0"]).assert_bad_input("watchdog");
    eodtune(&["sim", "--serial", "--fault", "loss=2"]).assert_bad_input("probability");
    eodtune(&["sim", "--serial", "--fault", "jitter=1"]).assert_bad_input("unknown fault");
    eodtune(&["sim"]).assert_bad_input("needs a transport");
    eodtune(&["sim", "--iface", "sim"]).assert_bad_input("can:IFNAME");
    eodtune(&["monitor", "--iface", "sim", "--duration=-1"]).assert_bad_input("duration");
}

#[test]
fn hardware_paths_that_do_not_exist_are_clear_errors() {
    let out = eodtune(&["tune", "--iface", "slcan:/dev/does-not-exist", "--arm"]);
    out.assert_bad_input("/dev/does-not-exist");
    let out = eodtune(&[
        "monitor",
        "--iface",
        "slcan:/dev/does-not-exist",
        "--count",
        "1",
    ]);
    out.assert_bad_input("/dev/does-not-exist");
    // No CAN in this kernel (or no such interface on a CAN-capable one): it says which. A
    // named port or interface that does not exist is refused as bad input (exit 2).
    let out = eodtune(&["tune", "--iface", "can:nonexistent0", "--arm"]);
    out.assert_bad_input("nonexistent0");
    let out = eodtune(&["sim", "--iface", "can:nonexistent0"]);
    out.assert_bad_input("nonexistent0");
    let out = eodtune(&[
        "record",
        "--iface",
        "can:nonexistent0",
        "--out",
        "/dev/null",
    ]);
    out.assert_bad_input("nonexistent0");
}

#[test]
fn tune_on_hardware_needs_arm() {
    let (sim, path) = util::spawn_serial_sim(&["--mode", "lockstep"]);
    let out = eodtune(&["tune", "--iface", &format!("slcan:{path}")]);
    out.assert_bad_input("--arm");
    drop(sim);
}

/// The JSON keys of `tune --json` (ARCHITECTURE.md A5), on the noise- and friction-free plant (the default plant's accuracy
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
            for k in ["k", "ti_s", "gm_db", "pm_deg", "fc_hz", "ms"] {
                let x = &a["designs"][d][k];
                // gm_db may be null (infinite gain margin).
                assert!(
                    x.is_number() || (k == "gm_db" && x.is_null()),
                    "{axis}.designs.{d}.{k}: {x}"
                );
            }
        }
        for d in ["zn_pid", "amigo_pid"] {
            assert!(a["designs"][d]["td_s"].is_number(), "{axis}.{d}.td_s");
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
    // Relay, RLS and Bode and verification plots for each axis: 8 SVGs (ARCHITECTURE.md A5).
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

/// Every number of the tuner configuration is range-checked before anything opens: the
/// message names the field, the value and the range. Before, NaN half widths and negative
/// margins were taken (band silently [−30°, 80°]), 1e9 ms meant link loss was never
/// detected, and 1e300 ms panicked.
#[test]
fn tuner_config_values_out_of_range_are_refused_with_field_value_and_range() {
    let dir = util::tempdir();
    for (text, needle) in [
        (
            "[soft_limits]\nhalf_width_deg = nan\n",
            "soft_limits.half_width_deg = NaN: must be within (0, 60]",
        ),
        (
            "[soft_limits]\nend_stop_margin_deg = -50\n",
            "soft_limits.end_stop_margin_deg = -50: must be within [0, 30]",
        ),
        (
            "sensor_timeout_ms = 1e9\n",
            "sensor_timeout_ms = 1e9: must be within [2, 5000] ms",
        ),
        ("sensor_timeout_ms = 1e300\n", "sensor_timeout_ms = 1e300"),
        (
            "[verify]\nmax_rise_time_ratio = 0\n",
            "verify.max_rise_time_ratio = 0",
        ),
        ("[relay]\nd_factor = 1.0\n", "relay.d_factor = 1"),
        (
            "[commutation]\npole_pairs = 0\n",
            "commutation.pole_pairs = 0",
        ),
        (
            "[excitation]\nrms_rad_s = -1\n",
            "excitation.rms_rad_s = -1",
        ),
    ] {
        let cfg = util::write(dir.path(), "tuner.toml", text);
        let out = eodtune(&["tune", "--config", cfg.to_str().expect("utf-8")]);
        out.assert_bad_input(needle);
        assert!(
            !out.stderr.contains("relay ramp"),
            "nothing ran: {}",
            out.stderr
        );
    }
}

/// Command-line numbers are checked by the parser: field, value and range in the message,
/// exit 2, no panic (`--duration 1e19` used to overflow `Instant` and panic).
#[test]
fn command_line_numbers_are_range_checked() {
    let csv = util::tempdir();
    let csv = csv.path().join("x.csv");
    let csv = csv.to_str().expect("utf-8");
    for args in [
        vec![
            "record",
            "--iface",
            "sim",
            "--out",
            "/dev/null",
            "--duration",
            "1e19",
        ],
        vec!["monitor", "--iface", "sim", "--duration", "1e19"],
        vec!["monitor", "--iface", "sim", "--duration", "nan"],
        vec!["monitor", "--iface", "sim", "--count", "0"],
        vec![
            "step",
            "--axis",
            "az",
            "--amplitude",
            "1",
            "--duration",
            "601",
            "--csv",
            csv,
        ],
        vec!["step", "--axis", "az", "--amplitude", "11", "--csv", csv],
        vec!["triangle", "--axis", "az", "--amplitude", "0", "--csv", csv],
        vec!["relay", "--axis", "az", "--amplitude=-1"],
        vec!["fra", "--axis", "az", "--f-max", "300"],
        vec!["fra", "--axis", "az", "--points", "1"],
        vec![
            "run",
            "--gains",
            "g.toml",
            "--axis",
            "az",
            "--reference",
            "5",
            "--csv",
            csv,
        ],
        vec!["sim", "--serial", "--lockstep-timeout-ms", "0"],
    ] {
        let out = eodtune(&args);
        // clap names the option and the value; our parsers add the range (clap's integer
        // ranges say "is not in 1..").
        out.assert_bad_input("invalid value");
        assert!(
            out.stderr.contains("allowed range") || out.stderr.contains("is not in"),
            "{args:?}: {}",
            out.stderr
        );
    }
}

/// A duration that is accepted is honoured: before, `step --duration 600` was accepted and
/// then aborted at 60 s of plant time ("exceeded its time budget").
#[test]
fn an_accepted_duration_is_not_cut_short_by_the_time_budget() {
    let dir = util::tempdir();
    let csv = dir.path().join("step.csv");
    // 0.02 V on azimuth barely moves it against friction: 70 s of plant time.
    let out = eodtune(&[
        "step",
        "--axis",
        "az",
        "--amplitude",
        "0.02",
        "--duration",
        "70",
        "--csv",
        csv.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let rows = std::fs::read_to_string(&csv).expect("csv").lines().count() - 1;
    // 70 s at 512 Hz = 35840 samples (± the last tick).
    assert!((35_830..=35_850).contains(&rows), "{rows} rows");
}

/// Outputs are checked before anything moves: before, `--gains-out /proc/x` failed only
/// after the whole tune, and the results were lost.
#[test]
fn unwritable_outputs_are_refused_before_anything_moves() {
    let started = std::time::Instant::now();
    for args in [
        vec!["tune", "--gains-out", "/proc/x/gains.toml", "--json"],
        vec!["tune", "--report", "/proc/eodtune-report"],
        vec!["tune", "--log-frames", "/nonexistent-dir/frames.log"],
        vec![
            "step",
            "--axis",
            "az",
            "--amplitude",
            "1",
            "--csv",
            "/nonexistent-dir/s.csv",
        ],
        vec![
            "record",
            "--iface",
            "sim",
            "--out",
            "/nonexistent-dir/r.log",
            "--duration",
            "1",
        ],
    ] {
        let out = eodtune(&args);
        out.assert_bad_input("nothing was moved");
        assert!(out.stdout.is_empty(), "{args:?}: {}", out.stdout);
    }
    // Five refusals, no tune: well under the seconds a tune takes.
    assert!(
        started.elapsed() < Duration::from_secs(20),
        "{:?}",
        started.elapsed()
    );
}

/// An axis that fails still appears in the JSON and the report, with the reason and what
/// was measured; gains that failed verification are never written.
#[test]
fn a_failed_axis_is_reported_with_its_reason_and_measurements() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    // A verification no step response can pass: 0.01 % RMS error.
    let cfg = util::write(
        dir.path(),
        "tuner.toml",
        "[verify]\nmax_rms_error_fraction = 0.0001\n",
    );
    let report = dir.path().join("report");
    let gains = dir.path().join("gains.toml");
    let out = eodtune(&[
        "tune",
        "--axis",
        "az",
        "--json",
        "--plant",
        plant.to_str().expect("utf-8"),
        "--config",
        cfg.to_str().expect("utf-8"),
        "--report",
        report.to_str().expect("utf-8"),
        "--gains-out",
        gains.to_str().expect("utf-8"),
    ]);
    out.assert_clean_failure("tune failed (the axes were left at zero current)");
    let v = util::json(&out.stdout);
    assert!(
        v["errors"]["az"].as_str().is_some_and(|e| !e.is_empty()),
        "{v}"
    );
    assert_eq!(v["axes"]["az"]["verification"]["passed"], false, "{v}");
    assert!(v["axes"]["az"]["identified"]["alpha"].is_number(), "{v}");
    assert_eq!(v["zero_sent"], true, "{v}");
    let md = std::fs::read_to_string(report.join("report.md")).expect("report.md");
    assert!(
        md.contains("## Failed axes") && md.contains("**az**"),
        "{md}"
    );
    assert!(
        !gains.exists(),
        "gains that failed verification are not saved"
    );
}

/// Each cause of an error is printed once (before: "…: No such file or directory (os error
/// 2): No such file or directory (os error 2)").
#[test]
fn error_causes_are_printed_once() {
    let dir = util::tempdir();
    let missing = dir.path().join("missing-gains.toml");
    let out = eodtune(&[
        "run",
        "--gains",
        missing.to_str().expect("utf-8"),
        "--axis",
        "az",
        "--reference",
        "0.1",
        "--csv",
        dir.path().join("r.csv").to_str().expect("utf-8"),
    ]);
    out.assert_bad_input("missing-gains.toml");
    assert_eq!(
        out.stderr.matches("No such file or directory").count(),
        1,
        "{}",
        out.stderr
    );
    let out = eodtune(&["tune", "--plant", missing.to_str().expect("utf-8")]);
    out.assert_bad_input("missing-gains.toml");
    assert_eq!(
        out.stderr.matches("No such file or directory").count(),
        1,
        "{}",
        out.stderr
    );
}

/// A controller file with a negative or absurd gain is refused: before, K < 0 drove
/// azimuth at −10 V with the gyro saturated for the whole run and exited 0.
#[test]
fn absurd_controller_files_are_refused() {
    let dir = util::tempdir();
    let csv = dir.path().join("r.csv");
    for (text, needle) in [
        (
            "[az]\nk = -5\nti_s = 0.04\n",
            "k = -5: must be within (0, 394]",
        ),
        ("[az]\nk = 1e6\nti_s = 0.04\n", "k = 1e6"),
        ("[az]\nk = nan\nti_s = 0.04\n", "k = NaN"),
        ("[az]\nk = 60\nti_s = -1\n", "ti_s = -1"),
        (
            "[az]\nk = 60\nti_s = 0.04\nus_volts = 50\n",
            "us_volts = 50",
        ),
        (
            "[el]\nk = 200\nti_s = 0.04\n",
            "k = 200: must be within (0, 143]",
        ),
    ] {
        let g = util::write(dir.path(), "g.toml", text);
        let axis = if text.starts_with("[el]") { "el" } else { "az" };
        let out = eodtune(&[
            "run",
            "--gains",
            g.to_str().expect("utf-8"),
            "--axis",
            axis,
            "--reference",
            "0.1",
            "--csv",
            csv.to_str().expect("utf-8"),
        ]);
        out.assert_bad_input(needle);
        assert!(!csv.exists(), "nothing ran");
    }
}

/// A real UART at 115200 baud cannot carry the 512 Hz stream; USB CDC adapters and ptys
/// ignore the baud rate (hal::iface::check_serial_baud has the per-path cases).
#[test]
fn a_uart_too_slow_for_the_stream_is_refused() {
    if !std::path::Path::new("/dev/ttyS0").exists() {
        eprintln!("no /dev/ttyS0 here: the per-path cases are unit tests in hal::iface");
        return;
    }
    let out = eodtune(&["tune", "--iface", "slcan:/dev/ttyS0@115200", "--arm"]);
    out.assert_bad_input("use @460800 or faster");
}

/// A log filter that does not parse is refused (before, it fell back to "warn" silently).
#[test]
fn a_bad_log_filter_is_refused() {
    let out = eodtune(&[
        "--log", "a=b=c[", "monitor", "--iface", "sim", "--count", "1",
    ]);
    out.assert_bad_input("not a log filter");
}

/// Realtime mode: a request that can never work is bad input before anything moves; a
/// working one writes the timing summary (`--timing-json`) with the mode it achieved.
#[test]
fn realtime_requests_are_checked_and_timing_is_written() {
    let dir = util::tempdir();
    let csv = dir.path().join("step.csv");
    let timing = dir.path().join("timing.json");
    let step = |extra: &[&str]| {
        let mut args = vec![
            "step",
            "--axis",
            "az",
            "--amplitude",
            "1",
            "--duration",
            "0.2",
            "--csv",
            csv.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        eodtune(&args)
    };
    let out = step(&["--realtime", "--cpu", "100000"]);
    out.assert_bad_input("--cpu 100000");
    assert!(out.stderr.contains("may run on CPUs"), "{}", out.stderr);
    let out = step(&["--rt-priority", "10"]);
    assert_eq!(
        out.code,
        Some(2),
        "--rt-priority needs --realtime: {}",
        out.stderr
    );
    let out = step(&["--timing-json", timing.to_str().expect("utf-8")]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&timing).expect("timing")).expect("json");
    assert_eq!(v["outcome"], "ok");
    assert!(v["ticks"].as_u64().is_some_and(|t| t >= 100), "{v}");
    assert!(v["latency_us"]["p99"].as_f64().is_some(), "{v}");
    assert!(v["realtime"].is_null(), "no --realtime: {v}");
}
