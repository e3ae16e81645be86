//! Field diagnostics (docs/GUIDE.md §8): `record` that tells the truth (tick audit, extended
//! IDs, monotonic or plant-time stamps), `replay` (the node's frames back on a bus with their
//! timing) and `check` (a no-motion GO / NO-GO health check).

use std::path::Path;
use std::time::{Duration, Instant};

use hal::candump::{self, LogEntry};
use hal::{CanFrame, FrameIo};

use crate::util::{self, PY_IMPORTS, Proc};

/// python-can reads a candump log and counts, independently of eodtune, the frames and the
/// missing ticks of each axis ((last − first + 1) − distinct ticks, the u16 counter
/// unwrapped), the extended frames, and the stamps that go backwards.
const COUNT_LOG: &str = r#"
import json
ticks = {0x020: [], 0x021: []}
stamps = []
extended = []
for m in can.CanutilsLogReader(sys.argv[1]):
    stamps.append(m.timestamp)
    if m.is_extended_id:
        extended.append("%08X#%s" % (m.arbitration_id, bytes(m.data).hex().upper()))
    elif m.arbitration_id in ticks:
        ticks[m.arbitration_id].append(m.data[0] | (m.data[1] << 8))
res = {"frames": len(stamps), "extended": extended,
       "backwards": sum(1 for a, b in zip(stamps, stamps[1:]) if b < a),
       "span_s": (stamps[-1] - stamps[0]) if stamps else 0.0}
for ident, name in ((0x020, "az"), (0x021, "el")):
    un, base, prev = [], 0, None
    for x in ticks[ident]:
        if prev is not None and prev - x > 32768:
            base += 65536
        un.append(base + x)
        prev = x
    s = set(un)
    res[name] = {"frames": len(un), "missing": (max(s) - min(s) + 1 - len(s)) if s else 0}
print(json.dumps(res), flush=True)
"#;

fn python_count(log: &Path) -> serde_json::Value {
    let out = util::run_python(
        &format!("{PY_IMPORTS}{COUNT_LOG}"),
        &[log.to_str().expect("utf-8")],
        Duration::from_secs(120),
    );
    util::json(out.lines().last().unwrap_or_default())
}

fn record_json(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["record", "--json"];
    all.extend_from_slice(args);
    let out = util::run(&all, Duration::from_secs(120));
    assert_eq!(out.code, Some(0), "record {args:?}: {}", out.stderr);
    util::json(&out.stdout)
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

fn read_log(path: &Path) -> Vec<LogEntry> {
    candump::read_file(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Record the SLCAN pty of `eodtune sim --serial --fault loss=0.05` (realtime) for 1.5 s:
/// the missing ticks `record` reports per axis equal python-can's count from the log,
/// exactly; the loss shows (≈ 5 % of 768 ticks per axis); nothing was dropped by the
/// recorder and no stamp goes backwards.
#[test]
fn field_record_reports_the_missing_ticks_python_can_counts_in_its_log() {
    let (sim, path) = util::spawn_serial_sim(&["--fault", "loss=0.05", "--seed", "3"]);
    let dir = util::tempdir();
    let log = dir.path().join("loss.log");
    let v = record_json(&[
        "--iface",
        &format!("slcan:{path}"),
        "--out",
        log.to_str().expect("utf-8"),
        "--duration",
        "1.5",
    ]);
    drop(sim);
    assert_eq!(v["command"], "record", "{v}");
    assert_eq!(u(&v["log"]["dropped_lines"]), 0, "{v}");
    assert_eq!(v["log"]["clock"], "monotonic", "{v}");
    let py = python_count(&log);
    eprintln!("record: {}\npython-can: {py}", v["ticks"]);
    assert_eq!(u(&py["frames"]), u(&v["frames"]), "frames: {py} vs {v}");
    assert_eq!(u(&py["backwards"]), 0, "{py}");
    for axis in ["az", "el"] {
        let t = &v["ticks"][axis];
        assert_eq!(
            u(&t["missing"]),
            u(&py[axis]["missing"]),
            "{axis}: {t} vs {py}"
        );
        assert_eq!(
            u(&t["frames"]),
            u(&py[axis]["frames"]),
            "{axis}: {t} vs {py}"
        );
        assert_eq!(u(&t["restarts"]), 0, "{axis}: {t}");
        // 5 % loss: expected 0.05 × ticks; at least 1 %, at most 10 % (binomial, ≈ 700 ticks).
        let ticks = (u(&t["frames"]) + u(&t["missing"])) as f64;
        let frac = u(&t["missing"]) as f64 / ticks;
        assert!((0.01..=0.10).contains(&frac), "{axis}: {frac} of {ticks}");
    }
}

/// Open the emulator's SLCAN adapter emulation on a new pty and wait until `record` (started
/// on it) has opened the channel.
fn adapter_with_client(record_args: &[&str]) -> (vcan_sim::pty::SlcanPty, Proc) {
    let mut pty = vcan_sim::pty::SlcanPty::open(0.0, 0).expect("pty");
    let iface = format!("slcan:{}", pty.path());
    let mut args = vec!["record", "--json", "--iface", &iface];
    args.extend_from_slice(record_args);
    let rec = Proc::eodtune(&args);
    let until = Instant::now() + Duration::from_secs(20);
    while !pty.client_open() {
        assert!(
            Instant::now() < until,
            "record did not open the channel: {}",
            rec.stderr()
        );
        let _ = pty.recv(Duration::from_millis(20));
    }
    (pty, rec)
}

/// A bus frame with a 29-bit ID reaches `record` as an SLCAN `T` line from the adapter side
/// (the emulator's adapter emulation, as a real adapter forwards other traffic) and is in the
/// log, with its 8-digit ID, beside the standard frames; python-can reads it back as extended.
#[test]
fn field_record_logs_extended_id_frames() {
    let dir = util::tempdir();
    let log = dir.path().join("ext.log");
    let (mut pty, mut rec) =
        adapter_with_client(&["--out", log.to_str().expect("utf-8"), "--duration", "1"]);
    let ext = CanFrame::new_extended(0x18FF_0001, &[0xDE, 0xAD, 0xBE, 0xEF]).expect("frame");
    let std_frame = CanFrame::new(0x123, &[1, 2, 3]).expect("frame");
    for f in [std_frame, ext, std_frame] {
        pty.send(&f).expect("send");
    }
    let status = rec.wait(Duration::from_secs(30)).expect("record finishes");
    assert!(status.success(), "{}", rec.stderr());
    let v = util::json(&rec.stdout_lines().join("\n"));
    assert_eq!(u(&v["frames"]), 3, "{v}");
    assert_eq!(u(&v["extended_frames"]), 1, "{v}");
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(text.contains(" slcan0 18FF0001#DEADBEEF\n"), "{text}");
    let entries = read_log(&log);
    assert_eq!(entries.len(), 3);
    assert!(entries[1].frame.is_extended() && entries[1].frame.id() == 0x18FF_0001);
    let py = python_count(&log);
    assert_eq!(
        py["extended"],
        serde_json::json!(["18FF0001#DEADBEEF"]),
        "{py}"
    );
}

/// `--iface sim --log-frames` of a tune is stamped in plant time: strictly non-decreasing,
/// and the stamps span the plant time the log's own tick counter covers within 1 %
/// (before, 8.4 s of plant time spanned 0.165 s of wall time).
#[test]
fn field_sim_log_frames_of_a_tune_are_stamped_in_plant_time() {
    let dir = util::tempdir();
    let log = dir.path().join("tune.log");
    let out = util::run(
        &[
            "tune",
            "--json",
            "--log-frames",
            log.to_str().expect("utf-8"),
        ],
        Duration::from_secs(600),
    );
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let entries = read_log(&log);
    assert!(entries.len() > 4000, "{}", entries.len());
    let backwards = entries
        .windows(2)
        .filter(|w| w[1].since_epoch < w[0].since_epoch)
        .count();
    assert_eq!(backwards, 0);
    let ticks: Vec<(Duration, u16)> = entries
        .iter()
        .filter_map(|e| match hal::protocol::decode(&e.frame.can_frame()?) {
            Ok(hal::protocol::Message::Sensor(s)) => Some((e.since_epoch, s.tick)),
            _ => None,
        })
        .collect();
    let (first, last) = (ticks[0], ticks[ticks.len() - 1]);
    assert!(last.1 > 2000, "a tune is seconds of plant time: {last:?}");
    let plant_s = f64::from(last.1 - first.1) / hal::FS_HZ;
    let span_s = (last.0 - first.0).as_secs_f64();
    eprintln!(
        "tune log: {} lines, span {span_s:.4} s, plant {plant_s:.4} s",
        entries.len()
    );
    assert!(util::rel(span_s, plant_s) <= 0.01, "{span_s} vs {plant_s}");
}

/// Start `eodtune replay LOG --serial ARGS…` and return it with its pty path.
fn spawn_replay(log: &Path, args: &[&str]) -> (Proc, String) {
    let mut all = vec!["replay", log.to_str().expect("utf-8"), "--serial"];
    all.extend_from_slice(args);
    let p = Proc::eodtune(&all);
    let line = p
        .next_line(Duration::from_secs(20))
        .unwrap_or_else(|| panic!("replay printed no SLCAN line; stderr: {}", p.stderr()));
    let path = line
        .strip_prefix("SLCAN ")
        .unwrap_or_else(|| panic!("{line:?} is not `SLCAN <path>`"))
        .to_string();
    (p, path)
}

/// Replay `log` at `speed` on a pty and record it: returns record's JSON and the new log.
fn replay_and_record(log: &Path, speed: &str, secs: &str, out: &Path) -> serde_json::Value {
    let (mut replay, path) = spawn_replay(log, &["--speed", speed]);
    let v = record_json(&[
        "--iface",
        &format!("slcan:{path}"),
        "--out",
        out.to_str().expect("utf-8"),
        "--duration",
        secs,
    ]);
    let status = replay.wait(Duration::from_secs(30));
    assert!(
        status.is_some_and(|s| s.success()),
        "replay: {}",
        replay.stderr()
    );
    v
}

/// The span from the first to the last sensor frame, s.
fn sensor_span(entries: &[LogEntry]) -> f64 {
    let t: Vec<Duration> = entries
        .iter()
        .filter(|e| matches!(e.frame.can_frame().map(|f| f.id()), Some(0x020 | 0x021)))
        .map(|e| e.since_epoch)
        .collect();
    (t[t.len() - 1] - t[0]).as_secs_f64()
}

/// `eodtune replay --serial` of a log with 5 % loss, read back by `eodtune record` on the
/// pty: the same frames, the same missing ticks per axis as the original, and the original
/// timing — the span of the replayed sensor frames within 10 % of the original's (≥ 1 s) at
/// speed 1, and a tenth of it (within 20 %) at speed 10.
#[test]
fn field_replay_puts_the_log_back_with_its_timing_and_its_missing_ticks() {
    let dir = util::tempdir();
    let orig = dir.path().join("orig.log");
    let (sim, path) = util::spawn_serial_sim(&["--fault", "loss=0.05", "--seed", "5"]);
    let v0 = record_json(&[
        "--iface",
        &format!("slcan:{path}"),
        "--out",
        orig.to_str().expect("utf-8"),
        "--duration",
        "1.5",
    ]);
    drop(sim);
    let orig_entries = read_log(&orig);
    let orig_span = sensor_span(&orig_entries);
    assert!(orig_span >= 1.0, "{orig_span}");

    let back = dir.path().join("back.log");
    let v1 = replay_and_record(&orig, "1", "3", &back);
    eprintln!("original: {}\nreplayed: {}", v0["ticks"], v1["ticks"]);
    assert_eq!(u(&v1["frames"]), orig_entries.len() as u64, "{v1}");
    for axis in ["az", "el"] {
        for key in ["frames", "missing", "duplicated", "out_of_order"] {
            assert_eq!(
                v1["ticks"][axis][key], v0["ticks"][axis][key],
                "{axis}.{key}: {v1} vs {v0}"
            );
        }
    }
    let span1 = sensor_span(&read_log(&back));
    eprintln!("span: original {orig_span:.4} s, replayed at 1x {span1:.4} s");
    assert!(
        util::rel(span1, orig_span) <= 0.10,
        "{span1} vs {orig_span}"
    );

    let fast = dir.path().join("fast.log");
    let v10 = replay_and_record(&orig, "10", "1.5", &fast);
    assert_eq!(u(&v10["frames"]), orig_entries.len() as u64, "{v10}");
    let span10 = sensor_span(&read_log(&fast));
    eprintln!("replayed at 10x: {span10:.4} s");
    assert!(
        util::rel(span10, orig_span / 10.0) <= 0.20,
        "{span10} vs {orig_span}/10"
    );
}

/// Refusals before anything is sent (exit 2): bad speeds, commands without --arm, the
/// emulator or an unknown interface as a bus, a malformed log (with its line number), a
/// missing log.
#[test]
fn field_replay_refuses_bad_input_before_sending() {
    let dir = util::tempdir();
    let good = util::write(
        dir.path(),
        "good.log",
        "(1.000000) can0 020#0000000000000000\n(1.001953) can0 010#0000000000000000\n",
    );
    let bad = util::write(
        dir.path(),
        "bad.log",
        "(1.000000) can0 020#0000000000000000\n(1.001953) can0 021#0000\nnot a line\n",
    );
    let g = good.to_str().expect("utf-8");
    let run = |args: &[&str]| util::run(args, Duration::from_secs(60));
    for speed in ["0", "-1", "nan", "inf", "1e9"] {
        let out = run(&["replay", g, "--serial", "--speed", speed]);
        out.assert_bad_input("--speed");
        assert!(
            out.stdout.is_empty(),
            "{speed}: nothing opened: {}",
            out.stdout
        );
    }
    let out = run(&["replay", g, "--serial", "--include-commands"]);
    out.assert_bad_input("--arm");
    assert!(out.stdout.is_empty(), "{}", out.stdout);
    run(&["replay", g, "--iface", "sim"]).assert_bad_input("not a bus");
    run(&["replay", g, "--iface", "bogus:x"]).assert_bad_input("bogus:x");
    run(&["replay", g]).assert_bad_input("--serial");
    let out = run(&["replay", bad.to_str().expect("utf-8"), "--serial"]);
    out.assert_bad_input("line 3");
    run(&["replay", "/nonexistent/x.log", "--serial"]).assert_bad_input("x.log");
}

fn check(args: &[&str]) -> (util::Output, serde_json::Value) {
    let mut all = vec!["check", "--json"];
    all.extend_from_slice(args);
    let out = util::run(&all, Duration::from_secs(120));
    let v = util::json(&out.stdout);
    (out, v)
}

fn verdicts(v: &serde_json::Value) -> Vec<(String, String)> {
    v["items"]
        .as_array()
        .expect("items")
        .iter()
        .map(|i| {
            (
                i["item"].as_str().unwrap_or_default().to_string(),
                i["verdict"].as_str().unwrap_or_default().to_string(),
            )
        })
        .collect()
}

fn no_go(v: &serde_json::Value) -> Vec<String> {
    verdicts(v)
        .into_iter()
        .filter(|(_, g)| g != "GO")
        .map(|(n, _)| n)
        .collect()
}

/// The default emulator is GO on every item (exit 0), with each measured value and its
/// limit in the JSON, and the provenance header; the gyro noise is Table 2.1's within 10 %
/// (2 s at 512 Hz: the sample std of ≈ 1000 samples).
#[test]
fn field_check_is_go_on_the_default_emulator() {
    let (out, v) = check(&[]);
    assert_eq!(out.code, Some(0), "{}\n{}", out.stdout, out.stderr);
    assert_eq!(v["verdict"], "GO", "{v}");
    assert_eq!(v["command"], "check");
    assert_eq!(v["iface"], "sim");
    assert!(no_go(&v).is_empty(), "{:?}", no_go(&v));
    let names: Vec<String> = verdicts(&v).into_iter().map(|(n, _)| n).collect();
    for want in [
        "link",
        "rate SENS_AZ",
        "rate NODE_STATUS",
        "ticks az",
        "noise az fine",
        "noise el coarse",
        "agreement az",
        "offset el",
        "resolver el",
        "node",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
    }
    for i in v["items"].as_array().expect("items") {
        if i["item"].as_str().is_some_and(|n| n.starts_with("noise")) {
            let m = &i["measured"];
            let (std, nominal) = (
                m["std_rad_s"].as_f64().expect("std"),
                m["nominal_rad_s"].as_f64().expect("nominal"),
            );
            assert!(util::rel(std, nominal) <= 0.10, "{i}");
        }
    }
}

/// NO-GO naming the cause (exit 1): a dead fine channel, 5 % frame loss, gyro noise ten times
/// Table 2.1's.
#[test]
fn field_check_is_no_go_naming_the_cause() {
    let (out, v) = check(&["--fault", "fine_dead=az"]);
    out.assert_clean_failure("noise az fine");
    assert_eq!(v["verdict"], "NO-GO");
    assert_eq!(no_go(&v), ["noise az fine"], "{v}");

    let (out, v) = check(&["--fault", "loss=0.05"]);
    out.assert_clean_failure("ticks az");
    let bad = no_go(&v);
    for want in ["ticks az", "ticks el", "rate SENS_AZ", "rate SENS_EL"] {
        assert!(bad.iter().any(|n| n == want), "{want}: {bad:?}");
    }
    assert!(!bad.iter().any(|n| n.starts_with("noise")), "{bad:?}");

    let dir = util::tempdir();
    let plant = util::write(dir.path(), "noisy.toml", "[noise]\nscale = 10.0\n");
    let (out, v) = check(&["--plant", plant.to_str().expect("utf-8")]);
    out.assert_clean_failure("noise az fine");
    let bad = no_go(&v);
    for want in [
        "noise az fine",
        "noise az coarse",
        "noise el fine",
        "noise el coarse",
    ] {
        assert!(bad.iter().any(|n| n == want), "{want}: {bad:?}");
    }
    let item = v["items"]
        .as_array()
        .expect("items")
        .iter()
        .find(|i| i["item"] == "noise az fine")
        .expect("item");
    let ratio = item["measured"]["std_rad_s"].as_f64().expect("std")
        / item["measured"]["nominal_rad_s"].as_f64().expect("nominal");
    assert!((9.0..=11.0).contains(&ratio), "{item}");
}

/// Usage errors exit 2: --arm (check never enables the drive), an unknown fault, a fault on
/// hardware.
#[test]
fn field_check_refuses_bad_input() {
    let run = |args: &[&str]| util::run(args, Duration::from_secs(60));
    run(&["check", "--arm"]).assert_bad_input("--arm");
    run(&["check", "--fault", "melt=1"]).assert_bad_input("melt");
    run(&["check", "--fault", "fine_dead=xy"]).assert_bad_input("axis");
    run(&["check", "--iface", "slcan:/dev/null", "--fault", "loss=0.1"])
        .assert_bad_input("--iface sim");
}

/// A synthetic log: 1 s of sensor frames of both axes at 512 Hz with every 50th azimuth tick
/// and every 70th elevation tick missing, status frames every 51 ticks, a command frame and
/// an extended frame (neither is replayed by default). Returns the log and the missing
/// ticks (az, el).
fn synthetic_log(dir: &Path) -> (std::path::PathBuf, u64, u64) {
    let mut text = String::new();
    let (mut miss_az, mut miss_el) = (0, 0);
    for tick in 0u16..512 {
        let t = 1_700_000_000.0 + f64::from(tick) / hal::FS_HZ;
        let [lo, hi] = tick.to_le_bytes();
        if tick % 50 == 25 {
            miss_az += 1;
        } else {
            text.push_str(&format!("({t:.6}) can0 020#{lo:02X}{hi:02X}000000000000\n"));
        }
        if tick % 70 == 35 {
            miss_el += 1;
        } else {
            text.push_str(&format!("({t:.6}) can0 021#{lo:02X}{hi:02X}000000000000\n"));
        }
        if tick % 51 == 0 {
            text.push_str(&format!("({t:.6}) can0 100#0000000000000000\n"));
            text.push_str(&format!("({t:.6}) can0 101#0000000000000000\n"));
        }
        if tick == 100 {
            text.push_str(&format!("({t:.6}) can0 010#6400000000000100\n"));
            text.push_str(&format!("({t:.6}) can0 18FF0001#0102\n"));
        }
    }
    (util::write(dir, "synthetic.log", &text), miss_az, miss_el)
}

/// `eodtune replay --iface can:vcan0` while `eodtune record` listens on vcan0: the node's
/// frames arrive, command and extended frames stay out, and record counts the log's missing
/// ticks per axis.
#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_replay_to_socketcan_is_recorded_with_the_logs_missing_ticks() {
    let dir = util::tempdir();
    let (log, miss_az, miss_el) = synthetic_log(dir.path());
    let out = dir.path().join("vcan-replay.log");
    let mut rec = Proc::eodtune(&[
        "record",
        "--json",
        "--iface",
        "can:vcan0",
        "--out",
        out.to_str().expect("utf-8"),
        "--duration",
        "4",
    ]);
    std::thread::sleep(Duration::from_millis(500));
    let r = util::run(
        &[
            "replay",
            log.to_str().expect("utf-8"),
            "--iface",
            "can:vcan0",
        ],
        Duration::from_secs(60),
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let status = rec.wait(Duration::from_secs(60)).expect("record finishes");
    assert!(status.success(), "{}", rec.stderr());
    let v = util::json(&rec.stdout_lines().join("\n"));
    assert_eq!(u(&v["ticks"]["az"]["missing"]), miss_az, "{v}");
    assert_eq!(u(&v["ticks"]["el"]["missing"]), miss_el, "{v}");
    assert_eq!(u(&v["extended_frames"]), 0, "{v}");
    // 2 × 512 − missing sensor frames, 2 × 11 status/stats frames.
    assert_eq!(u(&v["frames"]), 1024 - miss_az - miss_el + 22, "{v}");
}

/// The same synthetic log over the pty: the command frame and the extended frame stay out,
/// the missing ticks are the log's.
#[test]
fn field_replay_sends_only_the_nodes_frames() {
    let dir = util::tempdir();
    let (log, miss_az, miss_el) = synthetic_log(dir.path());
    let out = dir.path().join("synthetic-back.log");
    let v = replay_and_record(&log, "4", "1.5", &out);
    assert_eq!(u(&v["ticks"]["az"]["missing"]), miss_az, "{v}");
    assert_eq!(u(&v["ticks"]["el"]["missing"]), miss_el, "{v}");
    assert_eq!(u(&v["extended_frames"]), 0, "{v}");
    assert_eq!(u(&v["frames"]), 1024 - miss_az - miss_el + 22, "{v}");
    let back = read_log(&out);
    assert!(
        back.iter()
            .all(|e| !matches!(e.frame.can_frame().map(|f| f.id()), Some(0x010 | 0x011)))
    );
}
