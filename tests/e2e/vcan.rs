//! The emulator and the tune over a real vcan0 (docs/ARCHITECTURE.md T2, A4 "within 2 %";
//! monitor and record, docs/GUIDE.md). Ignored in `cargo test`; `ci/vcan-tests -p eodtune` runs them, here in a
//! TCG VM where everything is 5–20× slower: lockstep, generous timeouts.

use std::time::{Duration, Instant};

use crate::util::{self, PY_IMPORTS, Proc};

const IFACE: &str = "can:vcan0";

/// `eodtune sim --iface can:vcan0 ARGS…`, once it serves.
fn spawn_vcan_sim(args: &[&str]) -> Proc {
    let mut all = vec!["sim", "--iface", IFACE];
    all.extend_from_slice(args);
    let mut p = Proc::eodtune(&all);
    let ready = p.wait_stderr("sim: serving can:vcan0", Duration::from_secs(60));
    assert!(ready && p.is_running(), "sim did not start: {}", p.stderr());
    p
}

fn stop(mut sim: Proc) -> String {
    let status = sim.terminate(Duration::from_secs(30));
    let stderr = sim.stderr();
    assert!(
        status.is_some_and(|s| s.success()),
        "sim did not stop cleanly: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_tune_over_vcan0_in_lockstep_equals_in_process() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    let cfg = util::tuner_config(dir.path(), 5000.0);
    let in_process = util::run(
        &["tune", "--json", "--seed", "3", "--plant", plant],
        Duration::from_secs(300),
    );
    assert_eq!(in_process.code, Some(0), "{}", in_process.stderr);
    let reference = util::json(&in_process.stdout);

    let sim = spawn_vcan_sim(&[
        "--mode",
        "lockstep",
        "--seed",
        "3",
        "--plant",
        plant,
        "--lockstep-timeout-ms",
        "20000",
    ]);
    let t0 = Instant::now();
    let out = util::run(
        &[
            "tune",
            "--iface",
            IFACE,
            "--arm",
            "--json",
            "--config",
            cfg.to_str().expect("utf-8"),
        ],
        Duration::from_secs(400),
    );
    let wall = t0.elapsed();
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let got = util::json(&out.stdout);
    for axis in ["az", "el"] {
        let g = util::key_numbers(&got, axis);
        let r = util::key_numbers(&reference, axis);
        eprintln!("vcan0 {axis}: {g:?} vs in-process {r:?}");
    }
    eprintln!(
        "tune over vcan0 (lockstep): {:.1} s wall",
        wall.as_secs_f64()
    );
    util::assert_same_tune(&got, &reference, 0.02);
    for axis in ["az", "el"] {
        assert_eq!(
            got["axes"][axis]["identified"], reference["axes"][axis]["identified"],
            "{axis}: lockstep with the same seed is the same run"
        );
    }
    let stderr = stop(sim);
    assert!(stderr.contains("rejected 0"), "{stderr}");
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_monitor_decodes_the_emulators_frames() {
    let sim = spawn_vcan_sim(&["--mode", "realtime"]);
    let out = util::run(
        &["monitor", "--iface", IFACE, "--count", "40"],
        Duration::from_secs(120),
    );
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert_eq!(lines.len(), 40, "{}", out.stdout);
    assert!(lines.iter().all(|l| !l.contains("??")), "{}", out.stdout);
    assert!(
        lines.iter().any(|l| l.contains("SENS_AZ tick=")),
        "{}",
        out.stdout
    );
    assert!(
        lines.iter().any(|l| l.contains("SENS_EL tick=")),
        "{}",
        out.stdout
    );
    stop(sim);
}

const READ_LOG: &str = r#"
import json
db = cantools.database.load_file(sys.argv[2])
names = {}
bad = 0
n = 0
for m in can.CanutilsLogReader(sys.argv[1]):
    n += 1
    try:
        msg = db.get_message_by_frame_id(m.arbitration_id)
        msg.decode(m.data)
        names[msg.name] = names.get(msg.name, 0) + 1
    except Exception:
        bad += 1
print(json.dumps({"frames": n, "bad": bad, "names": names}), flush=True)
"#;

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_record_writes_a_candump_log_that_python_can_and_cantools_read() {
    let sim = spawn_vcan_sim(&["--mode", "realtime"]);
    let dir = util::tempdir();
    let log = dir.path().join("vcan0.log");
    let out = util::run(
        &[
            "record",
            "--iface",
            IFACE,
            "--out",
            log.to_str().expect("utf-8"),
            "--duration",
            "1",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stdout.contains("(0 dropped by the recorder"),
        "{}",
        out.stdout
    );
    stop(sim);
    let dbc = util::repo().join("docs/protocol.dbc");
    let script = format!("{PY_IMPORTS}{READ_LOG}");
    let res = util::run_python(
        &script,
        &[log.to_str().expect("utf-8"), dbc.to_str().expect("utf-8")],
        Duration::from_secs(300),
    );
    let v = util::json(res.lines().last().unwrap_or_default());
    eprintln!("record on vcan0, 1 s: {v}");
    assert_eq!(v["bad"], 0, "{v}");
    // 1 s of the realtime emulator: 512 frames per axis nominally; the VM is slow, so only
    // ask for a healthy fraction, and both sensor frames.
    let az = v["names"]["SENS_AZ"].as_u64().unwrap_or(0);
    let el = v["names"]["SENS_EL"].as_u64().unwrap_or(0);
    assert!(az >= 50 && el >= 50, "{v}");
}
