//! `eodtune analyze LOG`: offline re-identification and tick continuity from candump logs
//! (docs/GUIDE.md §8, *Analysing a log*).

use std::path::Path;
use std::time::Duration;

use hal::Axis;
use vcan_sim::config::PlantConfig;
use vcan_sim::plant::Plant;

use crate::util::{self, PY_IMPORTS};

const LONG: Duration = Duration::from_secs(120);

fn eod(args: &[&str]) -> util::Output {
    util::run(args, LONG)
}

/// `eodtune ARGS… --log-frames LOG`, which must succeed with a complete log.
fn logged(args: &[&str], log: &Path) -> util::Output {
    let mut all: Vec<&str> = args.to_vec();
    all.extend(["--log-frames", log.to_str().expect("utf-8 path")]);
    let out = eod(&all);
    assert_eq!(out.code, Some(0), "{all:?}: {}", out.stderr);
    assert!(
        !out.stderr.contains("frame log dropped"),
        "the recorder dropped lines (machine too loaded for the log to be complete): {}",
        out.stderr
    );
    out
}

fn analyze_json(log: &Path) -> serde_json::Value {
    let out = eod(&["analyze", log.to_str().expect("utf-8 path"), "--json"]);
    assert_eq!(out.code, Some(0), "analyze: {}", out.stderr);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    util::json(&out.stdout)
}

/// The emulator's default plant: its linear model (docs/MODEL.md §2, the linear model) and
/// friction level u_f = fc/(J·α) (§11).
fn truth(axis: Axis) -> (f64, f64) {
    let cfg = PlantConfig::default();
    let plant = Plant::new(&cfg, 1).expect("default plant");
    let lin = plant.linear_model(axis);
    let ax = match axis {
        Axis::Az => &cfg.az,
        Axis::El => &cfg.el,
    };
    (lin.alpha, ax.coulomb_friction_nm / (ax.j_kg_m2 * lin.alpha))
}

fn has_unidentified(axis: &serde_json::Value, key: &str) -> bool {
    axis["unidentified"]
        .as_array()
        .expect("unidentified list")
        .iter()
        .any(|u| u["key"] == key && u["reason"].as_str().is_some_and(|r| r.len() > 20))
}

/// A tune over a link (the emulator behind an SLCAN pty, lockstep) runs its design between
/// ticks on a worker thread and answers the ticks meanwhile with zero; the replay runs it
/// inline and holds the ticks the log shows held, so the whole tune — verification too —
/// is reproduced.
#[test]
fn analyze_reproduces_a_tune_over_a_link_through_the_hold_of_its_design() {
    // The driver times the link (10 ms without sensor data is a lost link): a population
    // beside it on this 2-core machine starved it 37 ms once, and with one beside it the
    // 10 ms bound failed 2 runs of 5 (a scheduling gap, not the link); what this test asks
    // is the replay of the hold, so its bound is 50 ms.
    let _cores = util::exclusive_cores();
    let dir = util::tempdir();
    let log = dir.path().join("tune.log");
    let cfg = util::tuner_config(dir.path(), 50.0);
    let (mut sim, path) = util::spawn_serial_sim(&["--mode", "lockstep"]);
    let out = logged(
        &[
            "tune",
            "--iface",
            &format!("slcan:{path}"),
            "--arm",
            "--config",
            cfg.to_str().expect("utf-8"),
            "--axis",
            "az",
            "--log",
            "tuner::driver=debug",
        ],
        &log,
    );
    sim.terminate(Duration::from_secs(10));
    let held = util::held_ticks(&out.stderr);
    assert!(
        held.len() == 1 && held[0] >= 1,
        "the design held the link: {}",
        out.stderr
    );
    let v = analyze_json(&log);
    let run = &v["axes"]["az"]["runs"][0];
    assert_eq!(run["experiment"], "tune", "{run}");
    assert_eq!(run["reproduced"], true, "held {held:?}: {run}");
    assert!(run["comparison"]["commands_compared"].as_u64().expect("n") > 1000);
}

#[test]
fn analyze_reproduces_the_live_tune_from_its_frame_log() {
    let dir = util::tempdir();
    let log = dir.path().join("tune.log");
    let live = util::json(&logged(&["tune", "--json"], &log).stdout);
    let v = analyze_json(&log);
    assert_eq!(v["command"], "analyze", "provenance header");
    assert!(v["schema_version"].is_u64() && v["eodtune_version"].is_string());
    assert_eq!(v["iface"], "sim0");
    for axis in ["az", "el"] {
        assert_eq!(v["missing_ticks"][axis], 0, "{axis}");
        assert_eq!(v["duplicate_ticks"][axis], 0, "{axis}");
        assert_eq!(v["restarts"][axis], 0, "{axis}");
        let a = &v["axes"][axis];
        let run = &a["runs"][0];
        assert_eq!(run["experiment"], "tune", "{axis}: {run}");
        assert_eq!(run["reproduced"], true, "{axis}: {run}");
        assert!(run["comparison"]["max_diff_lsb"].as_i64().expect("lsb") <= 1);
        // The brief's bound: the live identified values within 1 % (the replay is exact).
        for key in [
            "alpha",
            "k180",
            "f180_hz",
            "delay_s",
            "beta",
            "alpha_relay",
            "us_volts",
        ] {
            let got = a["identified"][key].as_f64().expect(key);
            let want = live["axes"][axis]["identified"][key].as_f64().expect(key);
            assert!(
                util::rel(got, want) <= 0.01,
                "{axis}.{key}: analyze {got} vs live {want}"
            );
        }
        // The designs follow: the chosen gains are the live ones.
        let chosen = live["axes"][axis]["chosen"].as_str().expect("chosen");
        assert_eq!(run["details"]["chosen"], chosen);
        let (k, want) = (
            run["details"]["gains"]["k"].as_f64().expect("k"),
            live["axes"][axis]["gains"]["k"].as_f64().expect("k"),
        );
        assert!(util::rel(k, want) <= 0.01, "{axis}.K {k} vs {want}");
    }
    // Every frame is counted by ID, and nothing was malformed.
    assert_eq!(v["malformed_lines"], 0);
    assert!(
        v["frames"]["0x020"].as_u64().expect("SENS_AZ") > 4000,
        "{}",
        v["frames"]
    );

    // Told another phase margin than the live tune used, the replay diverges only in the
    // verification: the identification is still the live one, and analyze says where.
    let other = eod(&[
        "analyze",
        log.to_str().expect("path"),
        "--json",
        "--pm",
        "60",
    ]);
    let other = util::json(&other.stdout);
    for axis in ["az", "el"] {
        let run = &other["axes"][axis]["runs"][0];
        assert_eq!(run["reproduced"], false, "{axis}: {run}");
        assert_eq!(run["details"]["identification_reproduced"], true, "{axis}");
        assert!(
            run["comparison"]["divergence"]["line"].as_u64().is_some(),
            "{run}"
        );
        let got = other["axes"][axis]["identified"]["alpha"]
            .as_f64()
            .expect("alpha");
        let want = live["axes"][axis]["identified"]["alpha"]
            .as_f64()
            .expect("alpha");
        assert!(util::rel(got, want) <= 0.01, "{axis}: {got} vs {want}");
    }

    // A log with lines lost (every 500th): no replay reproduces it, so analyze falls back to
    // the relay levels it can segment, claims only α̂ and says why the rest is not claimed.
    let text = std::fs::read_to_string(&log).expect("log");
    let holed: String = text
        .lines()
        .enumerate()
        .filter(|(i, _)| (i + 1) % 500 != 0)
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let v = analyze_json(&util::write(dir.path(), "holes.log", &holed));
    for axis in ["az", "el"] {
        let a = &v["axes"][axis];
        assert_eq!(
            a["runs"][0]["experiment"], "segments",
            "{axis}: {}",
            a["runs"][0]
        );
        assert!(
            a["runs"][0]["method"]
                .as_str()
                .expect("method")
                .contains("diverged at line")
        );
        let got = a["identified"]["alpha_relay"]
            .as_f64()
            .expect("alpha_relay");
        let want = live["axes"][axis]["identified"]["alpha_relay"]
            .as_f64()
            .expect("alpha_relay");
        // The uncorrected level estimate (no crossing interpolation): within 5 %.
        assert!(
            util::rel(got, want) <= 0.05,
            "{axis}: α̂ {got} vs live {want}"
        );
        assert!(has_unidentified(a, "alpha") && has_unidentified(a, "f180_hz"));
    }
}

#[test]
fn analyze_identifies_alpha_and_friction_from_two_open_loop_steps() {
    // docs/MODEL.md §6: azimuth steps at 7.5 V and 10 V slide at α·(u − u_f); two levels
    // separate α from u_f. Two runs in one log (the node restarts in between).
    let dir = util::tempdir();
    let mut text = String::new();
    for (i, amp) in ["7.5", "10"].iter().enumerate() {
        let log = dir.path().join(format!("step{i}.log"));
        let csv = dir.path().join(format!("step{i}.csv"));
        logged(
            &[
                "step",
                "--axis",
                "az",
                "--amplitude",
                amp,
                "--csv",
                csv.to_str().expect("path"),
            ],
            &log,
        );
        text.push_str(&std::fs::read_to_string(&log).expect("read log"));
    }
    let both = util::write(dir.path(), "steps.log", &text);
    let v = analyze_json(&both);
    let (alpha, uf) = truth(Axis::Az);
    let a = &v["axes"]["az"];
    assert_eq!(v["restarts"]["az"], 1, "{}", v["continuity"]);
    let runs = a["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 2);
    for r in runs {
        assert_eq!(r["experiment"], "step", "{r}");
        assert_eq!(r["reproduced"], true, "{r}");
    }
    let got = a["identified"]["alpha"].as_f64().expect("alpha");
    assert!(util::rel(got, alpha) <= 0.05, "α {got} vs true {alpha}");
    let got_uf = a["identified"]["uf_volts"].as_f64().expect("uf");
    assert!(util::rel(got_uf, uf) <= 0.05, "u_f {got_uf} vs true {uf}");
    assert!(has_unidentified(a, "delay_s") && has_unidentified(a, "k180"));

    // One step alone: α is not identified, and the reason says why.
    let one = analyze_json(&dir.path().join("step0.log"));
    let a = &one["axes"]["az"];
    assert!(a["identified"].get("alpha").is_none(), "{a}");
    assert!(has_unidentified(a, "alpha"), "{a}");
    assert_eq!(a["runs"][0]["reproduced"], true);
}

#[test]
fn analyze_reruns_the_relay_estimators_of_a_relay_log() {
    let dir = util::tempdir();
    let log = dir.path().join("relay.log");
    let live = util::json(
        &logged(
            &["relay", "--axis", "az", "--amplitude", "2", "--json"],
            &log,
        )
        .stdout,
    );
    let v = analyze_json(&log);
    let a = &v["axes"]["az"];
    let run = &a["runs"][0];
    assert_eq!(run["experiment"], "relay", "{run}");
    assert_eq!(run["reproduced"], true, "{run}");
    // The same RelayExperiment on the same samples: `relay --json`'s numbers.
    let pairs = [
        (&a["identified"]["f180_hz"], &live["f180_hz"], "f180_hz"),
        (&a["identified"]["delay_s"], &live["delay_s"], "delay_s"),
        (
            &a["identified"]["alpha_relay"],
            &live["alpha_hat"],
            "alpha_hat",
        ),
        (&run["details"]["k180_osc"], &live["k180"], "k180"),
    ];
    for (got, want, what) in pairs {
        let (g, w) = (got.as_f64().expect(what), want.as_f64().expect(what));
        assert!(util::rel(g, w) <= 1e-9, "{what}: analyze {g} vs relay {w}");
    }
    for key in ["alpha", "beta", "uf_volts", "us_volts"] {
        assert!(has_unidentified(a, key), "{key}: {a}");
    }
    // Elevation was held at zero: nothing identified, and said so.
    assert!(has_unidentified(&v["axes"]["el"], "alpha"));
}

#[test]
fn analyze_finds_the_break_away_of_a_triangle() {
    // docs/MODEL.md §2.5: the azimuth breaks away near u_f = 5.06 V in a slow triangle.
    let dir = util::tempdir();
    let log = dir.path().join("tri.log");
    let csv = dir.path().join("tri.csv");
    logged(
        &[
            "triangle",
            "--axis",
            "az",
            "--amplitude",
            "8",
            "--period",
            "4",
            "--duration",
            "4",
            "--csv",
            csv.to_str().expect("path"),
        ],
        &log,
    );
    let v = analyze_json(&log);
    let a = &v["axes"]["az"];
    assert_eq!(a["runs"][0]["experiment"], "triangle");
    assert_eq!(a["runs"][0]["reproduced"], true, "{}", a["runs"][0]);
    let (_, uf) = truth(Axis::Az);
    let got = a["identified"]["uf_volts"].as_f64().expect("uf");
    assert!(util::rel(got, uf) <= 0.05, "u_f {got} vs true {uf}");
    assert!(has_unidentified(a, "alpha"));
}

#[test]
fn analyze_csv_report_and_bad_lines() {
    let dir = util::tempdir();
    let log = dir.path().join("relay.log");
    logged(
        &[
            "relay",
            "--axis",
            "el",
            "--amplitude",
            "1",
            "--duration",
            "1",
        ],
        &log,
    );
    // Damage the log: a garbage line, an extended frame, an unknown ID, a truncated frame.
    let mut text = std::fs::read_to_string(&log).expect("read");
    let lines_before = text.lines().count();
    text.push_str("this is not a candump line\n");
    text.push_str("(1.000000) sim0 1ABCDEF0#0102\n");
    text.push_str("(1.000000) sim0 7FF#0000000000000000\n");
    text.push_str("(1.000000) sim0 020#0102\n");
    let bad = util::write(dir.path(), "bad.log", &text);
    let csv = dir.path().join("samples.csv");
    let report = dir.path().join("report");
    let out = eod(&[
        "analyze",
        bad.to_str().expect("path"),
        "--json",
        "--csv",
        csv.to_str().expect("path"),
        "--report",
        report.to_str().expect("path"),
    ]);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = util::json(&out.stdout);
    assert_eq!(v["malformed_lines"], 1);
    assert_eq!(
        v["malformed"][0]["line"],
        lines_before + 1,
        "{}",
        v["malformed"]
    );
    assert_eq!(v["extended_frames"], 1);
    assert_eq!(v["undecodable_frames"], 2);
    assert_eq!(v["frames"]["0x7ff"], 1);
    // The CSV: units in the header, and u is the relay's ±1 V recovered from the phase refs.
    let text = std::fs::read_to_string(&csv).expect("csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    for col in [
        "time_s",
        "tick",
        "axis",
        "gyro_fine_rad_s",
        "gyro_coarse_rad_s",
        "fused_rate_rad_s",
        "resolver_rad",
        "i_r_ref_v",
        "i_s_ref_v",
        "u_v",
        "enable",
        "node_state",
    ] {
        assert!(header.contains(&col), "{col} not in {header:?}");
    }
    let ui = header.iter().position(|c| *c == "u_v").expect("u_v");
    let ai = header.iter().position(|c| *c == "axis").expect("axis");
    let us: Vec<f64> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[ai] == "el")
        .filter_map(|f| f[ui].parse::<f64>().ok())
        .filter(|u| u.abs() > 0.5)
        .collect();
    assert!(us.len() > 100, "{} relay samples", us.len());
    // One D/A count is 3.05e-4 V on each phase: u within 1 mV of ±1 V.
    assert!(us.iter().all(|u| (u.abs() - 1.0).abs() < 1e-3), "{us:?}");
    let md = std::fs::read_to_string(report.join("analyze.md")).expect("report");
    assert!(
        md.contains("Tick continuity") && md.contains("| el |"),
        "{md}"
    );
    assert!(md.contains("`f180_hz`"), "{md}");

    // A log that does not exist is bad input; so is an unwritable CSV path.
    eod(&["analyze", "/nonexistent/x.log"]).assert_bad_input("/nonexistent/x.log");
    eod(&[
        "analyze",
        bad.to_str().expect("path"),
        "--csv",
        "/nonexistent/dir/x.csv",
    ])
    .assert_bad_input("--csv");
}

const PY_COUNT: &str = r#"
db = cantools.database.load_file(sys.argv[2])
prev, missing, frames = {}, {"az": 0, "el": 0}, {"az": 0, "el": 0}
for msg in can.io.CanutilsLogReader(sys.argv[1]):
    if msg.is_extended_id or msg.arbitration_id not in (0x020, 0x021):
        continue
    axis = "az" if msg.arbitration_id == 0x020 else "el"
    tick = int(db.decode_message(msg.arbitration_id, msg.data)["tick"])
    frames[axis] += 1
    if axis in prev:
        missing[axis] += (tick - prev[axis]) % 65536 - 1
    prev[axis] = tick
print(json.dumps({"missing": missing, "frames": frames}))
"#;

#[test]
fn analyze_counts_the_missing_ticks_of_a_lossy_realtime_capture_like_python_can() {
    let _cores = util::exclusive_cores();
    // The emulator in real time, losing 5 % of its frames (docs/ARCHITECTURE.md T2), recorded
    // over its SLCAN pty for 2 s.
    let (sim, path) = util::spawn_serial_sim(&["--mode", "realtime", "--fault", "loss=0.05"]);
    let dir = util::tempdir();
    let log = dir.path().join("lossy.log");
    let rec = eod(&[
        "record",
        "--iface",
        &format!("slcan:{path}"),
        "--out",
        log.to_str().expect("path"),
        "--duration",
        "2",
    ]);
    drop(sim);
    assert_eq!(rec.code, Some(0), "record: {}", rec.stderr);
    let v = analyze_json(&log);
    let dbc = util::repo().join("docs/protocol.dbc");
    let script = format!("{PY_IMPORTS}import json\n{PY_COUNT}");
    let out = util::run_python(
        &script,
        &[log.to_str().expect("path"), dbc.to_str().expect("path")],
        Duration::from_secs(60),
    );
    let py = util::json(out.lines().last().unwrap_or_default());
    let mut total = 0;
    for axis in ["az", "el"] {
        let ours = v["missing_ticks"][axis].as_u64().expect("missing");
        let theirs = py["missing"][axis].as_u64().expect("python missing");
        eprintln!("{axis}: analyze {ours} missing ticks, python-can {theirs}");
        assert_eq!(ours, theirs, "{axis}: {v} vs {py}");
        assert_eq!(
            v["continuity"][axis]["frames"], py["frames"][axis],
            "{axis}: frames"
        );
        // No restarts or reordering in this capture, so the counts are comparable.
        assert_eq!(v["duplicate_ticks"][axis], 0);
        assert_eq!(v["out_of_order_ticks"][axis], 0);
        assert_eq!(v["restarts"][axis], 0);
        total += ours;
    }
    // 5 % of ≈ 1024 frames per axis: the loss is there to be counted.
    assert!(total > 20, "{total} missing ticks in a 5 % loss capture");
}
