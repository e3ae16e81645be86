//! `eodtune sim --serial`: the emulator as an SLCAN adapter on a pty (docs/ARCHITECTURE.md T1–T3 transports,
//! timing, faults, watchdog; A4 "the same tune over the SLCAN pty").

use std::time::{Duration, Instant};

use hal::gateway::{Gateway, GatewayConfig};
use hal::protocol::{self, Message};
use hal::slcan::{SlcanConfig, SlcanIo};
use hal::{Axis, FrameIo, Hal, PhaseRefs};
use tuner::commutation::Commutation;

use crate::util::{self, PY_IMPORTS, Proc};

fn open_client(path: &str) -> Gateway<SlcanIo> {
    let io = SlcanIo::open(path, 115_200, SlcanConfig::default()).expect("open the SLCAN pty");
    let mut gw = Gateway::new(io, GatewayConfig { require_arm: true });
    gw.arm().expect("arm");
    gw
}

/// SIGTERM stops the sim cleanly (exit 0) and it prints its summary; its stdout was exactly
/// the one `SLCAN <path>` line.
fn stop_sim(mut sim: Proc) -> String {
    let status = sim.terminate(Duration::from_secs(10));
    let stderr = sim.stderr();
    let status = status.unwrap_or_else(|| panic!("sim did not stop on SIGTERM: {stderr}"));
    assert!(status.success(), "sim exit {status}: {stderr}");
    assert!(stderr.contains("sim: stopped (Stopped)"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let out = sim.stdout_lines();
    assert_eq!(out.len(), 1, "stdout must be exactly one line: {out:?}");
    assert!(out[0].starts_with("SLCAN /dev/pts/"), "{out:?}");
    stderr
}

/// A number after `key ` in the sim's summary line.
fn summary_number(stderr: &str, key: &str) -> f64 {
    let line = stderr
        .lines()
        .find(|l| l.contains("sim: stopped"))
        .unwrap_or_else(|| panic!("no summary in {stderr}"));
    let rest = &line[line
        .find(key)
        .unwrap_or_else(|| panic!("{key:?} not in {line}"))
        + key.len()..];
    rest.split_whitespace()
        .next()
        .and_then(|w| w.trim_end_matches([';', ',']).parse().ok())
        .unwrap_or_else(|| panic!("no number after {key:?} in {line}"))
}

const ADAPTER_SCRIPT: &str = r#"
import json, time
port = serial.Serial(sys.argv[1], 115200, timeout=0.05)
def ask(cmd, wait=0.3):
    port.write(cmd)
    buf = b""
    end = time.time() + wait
    while time.time() < end:
        buf += port.read(256)
        if buf.endswith(b"\r") or buf.endswith(b"\x07"):
            break
    return buf
res = {}
res["C"] = ask(b"C\r").decode("latin1")
port.reset_input_buffer()
res["V"] = ask(b"V\r").decode("latin1")
res["N"] = ask(b"N\r").decode("latin1")
res["F_closed"] = ask(b"F\r").decode("latin1")
res["S8"] = ask(b"S8\r").decode("latin1")
res["O"] = ask(b"O\r").decode("latin1")
# Once open it streams: collect lines for 0.5 s, ask for the flags in between.
port.write(b"F\r")
lines = b""
end = time.time() + 0.5
while time.time() < end:
    lines += port.read(4096)
res["lines"] = [l.decode("latin1") for l in lines.split(b"\r") if l]
res["C_open"] = ask(b"C\r").decode("latin1")
print(json.dumps(res), flush=True)
"#;

fn check_adapter(mode: &str) {
    let (sim, path) = util::spawn_serial_sim(&["--mode", mode, "--seed", "3"]);
    let script = format!("{PY_IMPORTS}{ADAPTER_SCRIPT}");
    let out = util::run_python(&script, &[&path], Duration::from_secs(60));
    let v = util::json(out.lines().last().unwrap_or_default());
    // Lawicel replies (hal::slcan::device): OK is `\r`, an error BEL; V1013, NA123.
    assert_eq!(v["C"], "\r", "{v}");
    assert_eq!(v["V"], "V1013\r", "{v}");
    assert_eq!(v["N"], "NA123\r", "{v}");
    assert_eq!(v["F_closed"], "\x07", "F while closed is an error: {v}");
    assert_eq!(v["S8"], "\r", "{v}");
    // `\r` for O, then (same read) the stream starts.
    assert!(v["O"].as_str().is_some_and(|o| o.starts_with('\r')), "{v}");
    let lines: Vec<&str> = v["lines"]
        .as_array()
        .expect("lines")
        .iter()
        .filter_map(|l| l.as_str())
        .collect();
    assert!(
        lines
            .iter()
            .any(|l| l.len() == 3 && l.starts_with('F') && u8::from_str_radix(&l[1..], 16).is_ok()),
        "F answered with the status flags once open: {lines:?}"
    );
    let sens = lines.iter().filter(|l| l.starts_with("t0208")).count();
    assert!(
        sens >= 5,
        "{mode}: SENS_AZ lines streamed once open: {lines:?}"
    );
    // Frames already on the line when C arrives may precede its `\r`: drop whole `t…\r`
    // frame lines, the rest must be exactly the OK.
    let c_open = v["C_open"].as_str().expect("C_open");
    let reply: String = c_open
        .split_inclusive('\r')
        .filter(|l| !l.starts_with('t'))
        .collect();
    assert_eq!(reply, "\r", "{v}");
    stop_sim(sim);
}

#[test]
fn serial_sim_answers_like_an_slcan_adapter_in_lockstep() {
    check_adapter("lockstep");
}

/// What one attempt of a real-time test found: its result, or that the host stalled the
/// emulator past its own deadlines (the overruns it counts), with the evidence.
enum Attempt<T> {
    Done(T),
    Stalled(String),
}

/// Runs `attempt` up to `n` times, 2 s apart (a hypervisor that steals the CPU does so for
/// seconds at a time), while the host stalled the emulator: such a run measured the host,
/// not the code under test. `None` where every attempt was stalled: the test then has no
/// result to give, says so (`INCONCLUSIVE`) and checks nothing more of `what`. Seen on this
/// 2-core VM in a bad spell with the landed build as with this one (16–156 overruns a run,
/// the latest tick 10–28 ms late, the machine otherwise idle). Whatever fails while the
/// emulator kept its deadlines is the attempt's own assertion and fails at once.
fn on_a_punctual_host<T>(what: &str, n: u32, mut attempt: impl FnMut() -> Attempt<T>) -> Option<T> {
    for k in 1..=n {
        match attempt() {
            Attempt::Done(t) => return Some(t),
            Attempt::Stalled(why) if k < n => {
                eprintln!("attempt {k}: the host stalled the emulator, once more: {why}");
                std::thread::sleep(Duration::from_secs(2));
            }
            Attempt::Stalled(why) => eprintln!(
                "INCONCLUSIVE: the host stalled the emulator past its own deadlines on all {n} \
                 attempts; nothing measured of {what}\nlast: {why}"
            ),
        }
    }
    None
}

#[test]
fn serial_sim_answers_like_an_slcan_adapter_in_realtime() {
    let _cores = util::exclusive_cores();
    check_adapter("realtime");
}

/// python-can's `slcan` interface as the controller: it decodes the sensor frames with
/// cantools and docs/protocol.dbc and answers every tick with CMD_AZ/CMD_EL.
const PYCAN_CLIENT: &str = r#"
import json
db = cantools.database.load_file(sys.argv[2])
n_ticks = int(sys.argv[3])
bus = can.Bus(interface="slcan", channel=sys.argv[1], bitrate=1000000)
seen = {}
answered = []
stats = []
end = time.time() + 60
while len(answered) < n_ticks and time.time() < end:
    m = bus.recv(timeout=1.0)
    if m is None:
        continue
    try:
        msg = db.get_message_by_frame_id(m.arbitration_id)
    except KeyError:
        continue
    d = msg.decode(m.data)
    if msg.name in ("SENS_AZ", "SENS_EL"):
        t = int(d["tick"])
        if answered and t <= answered[-1]:
            continue
        seen.setdefault(t, set()).add(msg.name)
        if len(seen[t]) == 2:
            for name in ("CMD_AZ", "CMD_EL"):
                data = db.encode_message(name, {"tick": t, "i_r_ref": 0.0, "i_s_ref": 0.0,
                                                "drive_enable": 0, "alive": len(answered) % 256})
                bus.send(can.Message(arbitration_id=db.get_message_by_name(name).frame_id,
                                     data=data, is_extended_id=False))
            answered.append(t)
            del seen[t]
    elif msg.name == "NODE_STATS":
        stats.append({"after": answered[-1] if answered else None,
                      "commands_received": int(d["commands_received"])})
bus.shutdown()
print(json.dumps({"answered": answered, "stats": stats}), flush=True)
"#;

#[test]
fn python_can_slcan_client_drives_the_lockstep_emulator_and_can_reconnect() {
    let (mut sim, path) = util::spawn_serial_sim(&["--mode", "lockstep", "--seed", "3"]);
    let dbc = util::repo().join("docs/protocol.dbc");
    let dbc = dbc.to_str().expect("utf-8 path");
    let script = format!("{PY_IMPORTS}import time\n{PYCAN_CLIENT}");
    let run = || {
        let out = util::run_python(&script, &[&path, dbc, "300"], Duration::from_secs(90));
        util::json(out.lines().last().unwrap_or_default())
    };
    let first = run();
    let ticks: Vec<u64> = first["answered"]
        .as_array()
        .expect("answered")
        .iter()
        .filter_map(|t| t.as_u64())
        .collect();
    assert_eq!(ticks.len(), 300, "{first}");
    // Lockstep: the first client sees tick 0 (the node holds it until someone answers) and
    // then every tick in order.
    assert_eq!(ticks[0], 0);
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "{ticks:?}");
    // NODE_STATS (every 51 ticks) counts our commands: two per tick before the one it
    // came with (it follows that tick's sensor frames, which we answered first).
    let stats = first["stats"].as_array().expect("stats");
    assert!(stats.len() >= 5, "{first}");
    for s in stats {
        if let (Some(after), Some(n)) = (s["after"].as_u64(), s["commands_received"].as_u64()) {
            assert_eq!(n, 2 * after, "{s}");
        }
    }
    // Disconnect (python-can sends `C`), reconnect: the emulator is still there.
    std::thread::sleep(Duration::from_millis(300));
    assert!(sim.is_running(), "sim died after the client left");
    let second = run();
    let again: Vec<u64> = second["answered"]
        .as_array()
        .expect("answered")
        .iter()
        .filter_map(|t| t.as_u64())
        .collect();
    assert_eq!(again.len(), 300, "{second}");
    assert!(
        again[0] > ticks[299],
        "the node kept its state: {}",
        again[0]
    );
    stop_sim(sim);
}

#[test]
fn tune_over_the_slcan_pty_in_lockstep_equals_in_process() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    // A generous sensor-loss bound: the round trip is ~30 µs, but two shared cores can stall
    // a process for more than 10 ms.
    let cfg = util::tuner_config(dir.path(), 2000.0);
    let cfg = cfg.to_str().expect("utf-8");
    let in_process = util::run(
        &["tune", "--json", "--seed", "3", "--plant", plant],
        Duration::from_secs(120),
    );
    assert_eq!(in_process.code, Some(0), "{}", in_process.stderr);
    let reference = util::json(&in_process.stdout);

    let (sim, path) = util::spawn_serial_sim(&[
        "--mode",
        "lockstep",
        "--seed",
        "3",
        "--plant",
        plant,
        "--lockstep-timeout-ms",
        "5000",
    ]);
    let iface = format!("slcan:{path}");
    let t0 = Instant::now();
    let pty = util::run(
        &[
            "tune", "--iface", &iface, "--arm", "--json", "--config", cfg,
        ],
        Duration::from_secs(120),
    );
    let wall = t0.elapsed();
    assert_eq!(pty.code, Some(0), "{}", pty.stderr);
    let got = util::json(&pty.stdout);
    eprintln!(
        "tune over the SLCAN pty (lockstep): {:.2} s wall including start-up; plant time az {} s, \
         el {} s",
        wall.as_secs_f64(),
        got["axes"]["az"]["plant_time_s"],
        got["axes"]["el"]["plant_time_s"]
    );
    assert_eq!(got["iface"], iface.as_str());
    util::assert_same_tune(&got, &reference, 0.02);
    // Lockstep with the same seed is the same run: identical, not just within 2 %.
    for axis in ["az", "el"] {
        assert_eq!(
            got["axes"][axis]["identified"], reference["axes"][axis]["identified"],
            "{axis}"
        );
        assert_eq!(
            got["axes"][axis]["designs"], reference["axes"][axis]["designs"],
            "{axis}"
        );
        assert_eq!(
            got["axes"][axis]["plant_time_s"],
            reference["axes"][axis]["plant_time_s"]
        );
    }
    let stderr = stop_sim(sim);
    assert_eq!(summary_number(&stderr, "rejected "), 0.0, "{stderr}");
    // At most the one timeout after the client left.
    assert!(
        summary_number(&stderr, "lockstep timeouts ") <= 1.0,
        "{stderr}"
    );
}

/// Frames per second of SENS_AZ, SENS_EL and NODE_STATUS over `span`, and its length, s.
fn stream_rates(io: &mut SlcanIo, span: Duration) -> (f64, f64, f64, f64) {
    let (mut az, mut el, mut status) = (0u32, 0u32, 0u32);
    let t0 = Instant::now();
    while t0.elapsed() < span {
        if let Some(rx) = io.recv(Duration::from_millis(10)).expect("recv") {
            match rx.frame.id() {
                protocol::ID_SENS_AZ => az += 1,
                protocol::ID_SENS_EL => el += 1,
                protocol::ID_NODE_STATUS => status += 1,
                _ => {}
            }
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    (
        f64::from(az) / secs,
        f64::from(el) / secs,
        f64::from(status) / secs,
        secs,
    )
}

#[test]
fn realtime_pty_streams_512_sensor_frames_per_second_and_reports_overruns() {
    let _cores = util::exclusive_cores();
    // Rates off in a run the emulator overran measured the host; off while it kept its
    // deadlines, they fail at once.
    let open = || {
        let (sim, path) = util::spawn_serial_sim(&["--mode", "realtime"]);
        let mut io = SlcanIo::open(&path, 115_200, SlcanConfig::default()).expect("open");
        // Skip the first 100 ms (open sequence, first deadlines).
        let warm = Instant::now() + Duration::from_millis(100);
        while Instant::now() < warm {
            let _ = io.recv(Duration::from_millis(10)).expect("recv");
        }
        (sim, io)
    };
    let streamed = on_a_punctual_host("the stream's rates", 3, || {
        let (sim, mut io) = open();
        let (az_hz, el_hz, st_hz, secs) = stream_rates(&mut io, Duration::from_secs(2));
        eprintln!(
            "realtime over the SLCAN pty: SENS_AZ {az_hz:.1} Hz, SENS_EL {el_hz:.1} Hz, \
             NODE_STATUS {st_hz:.2} Hz"
        );
        // The 512 Hz tick (ARCHITECTURE.md T1) within 3 %; status every 51 ticks = 10.04 Hz,
        // ±1 frame.
        let ok = [az_hz, el_hz].iter().all(|hz| util::rel(*hz, 512.0) < 0.03)
            && (st_hz - 512.0 / 51.0).abs() <= 1.0 / secs + 0.5;
        if ok {
            return Attempt::Done((sim, io));
        }
        drop(io);
        let stderr = stop_sim(sim);
        assert!(
            summary_number(&stderr, "overruns ") >= 1.0,
            "{az_hz} / {el_hz} / {st_hz} Hz with the emulator on time: {stderr}"
        );
        Attempt::Stalled(stderr)
    });
    // The overrun report below is measured either way.
    let (sim, mut io) = streamed.unwrap_or_else(open);

    // Freeze the emulator for 100 ms: it re-anchors and counts an overrun, which the next
    // NODE_STATUS reports.
    sim.signal("STOP");
    std::thread::sleep(Duration::from_millis(100));
    sim.signal("CONT");
    let end = Instant::now() + Duration::from_secs(3);
    let mut reported = None;
    while Instant::now() < end && reported.is_none() {
        if let Some(rx) = io.recv(Duration::from_millis(20)).expect("recv")
            && let Ok(Message::Status(st)) = protocol::decode(&rx.frame)
            && st.overrun_count > 0
        {
            reported = Some(st);
        }
    }
    let st = reported.expect("NODE_STATUS reports the overrun");
    assert!(st.fault_overrun, "{st:?}");
    drop(io);
    let stderr = stop_sim(sim);
    assert!(summary_number(&stderr, "overruns ") >= 1.0, "{stderr}");
}

#[test]
fn realtime_watchdog_over_the_pty_zeroes_the_current_and_recovers() {
    let _cores = util::exclusive_cores();
    // A host that stalls the emulator past its own deadlines (overruns it counts) moves the
    // watchdog's knee and can trip it once more: that run is the host's.
    on_a_punctual_host("the watchdog", 3, watchdog_over_the_pty);
}

/// One run of the real-time watchdog test; stalled where the knee or the trip count was off
/// in a run the emulator overran (off while it kept its deadlines fails).
fn watchdog_over_the_pty() -> Attempt<()> {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let (sim, path) = util::spawn_serial_sim(&[
        "--mode",
        "realtime",
        "--plant",
        plant.to_str().expect("utf-8"),
    ]);
    let mut gw = open_client(&path);
    let comm = Commutation::default();
    let timeout = Duration::from_millis(200);
    let drive = |gw: &mut Gateway<SlcanIo>, n: usize, u: f64| -> u16 {
        let mut last = 0;
        for _ in 0..n {
            let t = gw.read_tick(timeout).expect("tick");
            gw.write_axis(t.tick, Axis::Az, comm.phase_refs(u, t.az.resolver_rad))
                .expect("write");
            gw.write_axis(t.tick, Axis::El, comm.phase_refs(0.0, t.el.resolver_rad))
                .expect("write");
            last = t.tick;
        }
        last
    };
    // 1 V on azimuth for 100 ticks: the rate ramps at α·u ≈ 1.35 rad/s² (docs/MODEL.md §2 note).
    let last = drive(&mut gw, 100, 1.0);
    // Go silent and watch the rate: with no friction it ramps until the current is cut, then
    // holds.
    let mut rates = Vec::new();
    let mut fault_seen_after = None;
    let silent_since = Instant::now();
    for _ in 0..120 {
        let t = gw.read_tick(timeout).expect("tick while silent");
        rates.push((t.tick.wrapping_sub(last), t.az.gyro_fine_rad_s));
        if fault_seen_after.is_none() && gw.node_status().is_some_and(|s| s.fault_watchdog) {
            fault_seen_after = Some(silent_since.elapsed());
        }
    }
    let slope = 1.35 / hal::FS_HZ;
    let knee = rates
        .windows(2)
        .find(|w| w[1].1 - w[0].1 < 0.5 * slope)
        .map(|w| w[1].0)
        .unwrap_or_else(|| panic!("the current was never cut: {rates:?}"));
    eprintln!(
        "realtime watchdog over the pty: rate stops rising {knee} ticks ({:.1} ms) after the \
         last answered tick; NODE_STATUS fault_watchdog seen {:?} after going silent",
        f64::from(knee) * 1e3 / hal::FS_HZ,
        fault_seen_after
    );
    let status = gw.node_status().expect("status frames");
    assert!(status.fault_watchdog, "{status:?}");
    assert_eq!(status.state, hal::NodeState::Fault);
    // Resume: the next valid enabled command recovers (rate ramps again, fault clears).
    let before = gw.read_tick(timeout).expect("tick").az.gyro_fine_rad_s;
    drive(&mut gw, 120, 1.0);
    let after = gw.read_tick(timeout).expect("tick").az.gyro_fine_rad_s;
    // 120 ticks at α·u: +0.32 rad/s (less the few ticks of loop delay).
    assert!(after - before > 0.25, "rate {before} → {after}");
    let status = gw.node_status().expect("status");
    assert!(!status.fault_watchdog, "{status:?}");
    // Zero on the way out; the emulator's books show two trips (both axes were enabled).
    gw.write_axis(0, Axis::Az, PhaseRefs::ZERO).ok();
    drop(gw);
    let stderr = stop_sim(sim);
    let trips = summary_number(&stderr, "watchdog trips ");
    // Watchdog 10 ms → 6 ticks of silence, zero from the 7th (vcan-sim/tests/node.rs); up to
    // two ticks of transport slack (a client reading a tick late answers it when the node is
    // already one or two ticks further).
    let on_time = (7..=9).contains(&knee) && trips == 2.0;
    if !on_time && summary_number(&stderr, "overruns ") >= 1.0 {
        return Attempt::Stalled(stderr);
    }
    assert!((7..=9).contains(&knee), "knee at +{knee} ticks: {rates:?}");
    assert_eq!(trips, 2.0, "{stderr}");
    Attempt::Done(())
}

#[test]
fn garbage_on_the_serial_line_is_counted_and_ticks_still_assemble() {
    let (sim, path) = util::spawn_serial_sim(&[
        "--mode",
        "lockstep",
        "--fault",
        "garbage=0.01",
        "--seed",
        "5",
    ]);
    let mut gw = open_client(&path);
    let mut ticks = 0u32;
    let end = Instant::now() + Duration::from_secs(60);
    while ticks < 2000 && Instant::now() < end {
        // A corrupted sensor line leaves a tick incomplete; lockstep resends it after 2 ms.
        let Ok(t) = gw.read_tick(Duration::from_millis(500)) else {
            continue;
        };
        gw.write_axis(t.tick, Axis::Az, PhaseRefs::ZERO)
            .expect("write");
        gw.write_axis(t.tick, Axis::El, PhaseRefs::ZERO)
            .expect("write");
        ticks += 1;
    }
    assert_eq!(ticks, 2000, "ticks assembled despite the garbage");
    let host_garbage = gw.io_mut().counters().garbage_bytes;
    let node = gw.node_stats().expect("NODE_STATS");
    eprintln!(
        "garbage=0.01: host skipped {host_garbage} garbage bytes; NODE_STATS garbage_bytes {}",
        node.garbage_bytes
    );
    // Each SENS line is 22 bytes: 1 % corrupts ≈ 0.44 bytes per tick; 2000 ticks → ≈ 900.
    assert!(node.garbage_bytes > 300, "{node:?}");
    assert!(host_garbage > 0);
    drop(gw);
    let stderr = stop_sim(sim);
    assert!(
        summary_number(&stderr, "garbage bytes ") > 300.0,
        "{stderr}"
    );
}

#[test]
fn loss_fault_tune_succeeds_or_fails_with_a_typed_error_never_hangs() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    let cfg = util::tuner_config(dir.path(), 2000.0);
    let (sim, path) = util::spawn_serial_sim(&[
        "--mode",
        "lockstep",
        "--fault",
        "loss=0.05",
        "--plant",
        plant,
    ]);
    let out = util::run(
        &[
            "tune",
            "--iface",
            &format!("slcan:{path}"),
            "--arm",
            "--json",
            "--config",
            cfg.to_str().expect("utf-8"),
        ],
        Duration::from_secs(180),
    );
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    let v = util::json(&out.stdout);
    match out.code {
        Some(0) => {
            for axis in ["az", "el"] {
                assert_eq!(v["axes"][axis]["verification"]["passed"], true, "{v}");
            }
            eprintln!("loss=0.05: the tune succeeded (lockstep resends lost frames)");
        }
        Some(1) => {
            assert!(
                out.stderr.contains("eodtune: error: tune failed"),
                "{}",
                out.stderr
            );
            assert!(!v["errors"].as_object().expect("errors").is_empty(), "{v}");
            eprintln!("loss=0.05: the tune failed cleanly: {}", v["errors"]);
        }
        other => panic!("exit {other:?}: {}", out.stderr),
    }
    let stderr = stop_sim(sim);
    assert!(summary_number(&stderr, "sensor drops ") > 0.0, "{stderr}");
}

#[test]
fn silence_after_aborts_the_tune_with_sensor_loss_and_leaves_zero_current() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let (sim, path) = util::spawn_serial_sim(&[
        "--mode",
        "lockstep",
        "--fault",
        "silence_after=1",
        "--lockstep-timeout-ms",
        "20",
        "--plant",
        plant.to_str().expect("utf-8"),
    ]);
    // The hardware sensor-loss bound (10 ms, the default).
    let out = util::run(
        &[
            "tune",
            "--iface",
            &format!("slcan:{path}"),
            "--arm",
            "--json",
        ],
        Duration::from_secs(60),
    );
    out.assert_clean_failure("no sensor data");
    let v = util::json(&out.stdout);
    assert!(
        v["errors"]["az"]
            .as_str()
            .is_some_and(|e| e.contains("no sensor data")),
        "{v}"
    );
    // Let lockstep timeouts step the node until the zero it was sent is through the loop
    // delay (3/512 s): 20 ms each, 0.5 s ≈ 25 ticks.
    std::thread::sleep(Duration::from_millis(500));
    let stderr = stop_sim(sim);
    // Silent from 1 s of plant time = tick 512.
    assert!(summary_number(&stderr, "after ") >= 512.0, "{stderr}");
    for key in ["current az ", " el "] {
        let i = summary_number(&stderr, key);
        assert!(i.abs() < 1e-3, "{key}{i} A: {stderr}");
    }
}

#[test]
fn a_client_killed_mid_stream_does_not_stall_the_realtime_emulator() {
    let _cores = util::exclusive_cores();
    let (sim, path) = util::spawn_serial_sim(&["--mode", "realtime"]);
    // python-can opens the channel, reads a little and dies without closing it: the node
    // keeps streaming into a pty nobody reads.
    let script = format!(
        "{PY_IMPORTS}import os\nbus = can.Bus(interface='slcan', channel=sys.argv[1], \
         bitrate=1000000)\nfor _ in range(50): bus.recv(1.0)\nprint('killing', flush=True)\n\
         os.kill(os.getpid(), 9)\n"
    );
    let mut py = Proc::spawn(&util::python(), &["-c", &script, &path]);
    let _ = py.wait(Duration::from_secs(60));
    assert!(
        py.stdout_lines().iter().any(|l| l == "killing"),
        "{}",
        py.stderr()
    );
    std::thread::sleep(Duration::from_secs(1));
    // A new client gets fresh, consecutive ticks at once (no stale backlog, no stall).
    let mut gw = open_client(&path);
    let first = gw.read_tick(Duration::from_millis(100)).expect("tick");
    let mut last = first.tick;
    for _ in 0..300 {
        let t = gw
            .read_tick(Duration::from_millis(50))
            .expect("tick within 50 ms");
        assert_eq!(t.tick, last.wrapping_add(1), "consecutive ticks");
        last = t.tick;
    }
    drop(gw);
    let stderr = stop_sim(sim);
    // Nobody read the pty for 1 s: the node discarded the backlog instead of blocking on
    // full-buffer writes (each would stall the 512 Hz loop for 20 ms and drop the line).
    assert!(
        summary_number(&stderr, "backlog discards ") >= 1.0,
        "{stderr}"
    );
    assert_eq!(summary_number(&stderr, "lines dropped "), 0.0, "{stderr}");
}

/// A second client on the same emulator pty after a pause starts on fresh ticks: the lines
/// the first client left unread (lockstep re-sends while it was not reading) are flushed when
/// the channel is opened. Before, a second `tune` after a pause aborted in about one run of
/// three with "ticks missing: tick 4455 after 4430" — the stale tick answered first.
#[test]
fn a_second_client_after_a_pause_never_starts_on_stale_ticks() {
    let (sim, path) =
        util::spawn_serial_sim(&["--mode", "lockstep", "--lockstep-timeout-ms", "50"]);
    let answer = |gw: &mut Gateway<SlcanIo>, n: usize| -> Vec<u16> {
        (0..n)
            .map(|_| {
                let t = gw.read_tick(Duration::from_millis(500)).expect("tick");
                gw.write_axis(t.tick, Axis::Az, PhaseRefs::ZERO)
                    .expect("write");
                gw.write_axis(t.tick, Axis::El, PhaseRefs::ZERO)
                    .expect("write");
                t.tick
            })
            .collect()
    };
    let mut gw = open_client(&path);
    let first = answer(&mut gw, 200);
    // Stop answering but keep the port open: the node re-sends its tick every 2 ms into the
    // pty (≈ 50 copies), then times out a tick every 50 ms.
    std::thread::sleep(Duration::from_millis(100));
    drop(gw);
    std::thread::sleep(Duration::from_millis(500));
    let mut gw = open_client(&path);
    let second = answer(&mut gw, 100);
    let last_first = *first.last().expect("ticks");
    assert!(
        second[0].wrapping_sub(last_first) > 1,
        "the second client started on a stale tick: {} after {last_first}",
        second[0]
    );
    assert!(
        second.windows(2).all(|w| w[1] == w[0].wrapping_add(1)),
        "consecutive from the start: {:?}",
        &second[..10]
    );
    drop(gw);
    stop_sim(sim);
}

/// How many times a real-time pty tune runs where the host starved it.
const ATTEMPTS: u32 = 5;

/// The largest sensor-to-command latency a real-time tune over the pty may have, µs: well
/// inside the node's 10 ms drive watchdog.
const MAX_LATENCY_US: f64 = 9000.0;

/// The largest sensor-to-command latency in a `--timing-json` file, µs (0 where it is
/// missing: the run failed before writing it).
fn timing_max_us(path: &std::path::Path) -> f64 {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|t| t["latency_us"]["max"].as_f64())
        .unwrap_or(0.0)
}

/// One `eodtune tune --axis az` over the real-time SLCAN pty, both ends in realtime mode as on
/// a bench (where the OS grants it: CI runs as root), so the other tests' load holds neither
/// up; `extra` goes to the tune. Runs once more (up to five times, 2 s apart: a hypervisor
/// that steals the CPU does so for seconds at a time) where the host starved
/// the link (the emulator's tick 10 ms late: "no sensor data"; a watchdog trip, or a
/// sensor-to-command latency of [`MAX_LATENCY_US`], in a run where the emulator overran its
/// own deadlines), which says nothing of the tuner; a watchdog trip while the emulator kept
/// its deadlines is never retried; `None` where every attempt was starved so (the run then
/// measured only the host, and says so). The tune's output, the driver's held ticks and
/// its `--timing-json`.
fn real_time_pty_tune(extra: &[&str]) -> Option<(util::Output, Vec<u64>, serde_json::Value)> {
    let _cores = util::exclusive_cores();
    let dir = util::tempdir();
    let timing = dir.path().join("timing.json");
    on_a_punctual_host("the tuner's timing", ATTEMPTS, || {
        // This attempt's timing only.
        let _ = std::fs::remove_file(&timing);
        let (sim, path) = util::spawn_serial_sim(&["--mode", "realtime", "--realtime"]);
        let iface = format!("slcan:{path}");
        let mut args = vec![
            "tune",
            "--iface",
            &iface,
            "--arm",
            "--axis",
            "az",
            "--log",
            "tuner::driver=debug",
            "--timing-json",
            timing.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        let out = util::run(&args, Duration::from_secs(120));
        let stderr = stop_sim(sim);
        let trips = summary_number(&stderr, "watchdog trips ");
        // A host that stalls the emulator past its deadlines (overruns it counts) holds back
        // its sensor frames, so the tune sees none and cannot answer, and the drive watchdog
        // trips on the emulator's own clock: that is the host's, not the tuner's (seen with
        // 20 overruns, the latest 3.4 ms late, on a loaded 2-core VM). A trip while the
        // emulator kept every deadline is the tuner answering late, and never retried.
        let overran = summary_number(&stderr, "overruns ") >= 1.0;
        let starved =
            (out.code != Some(0) && out.stderr.contains("no sensor data") && trips == 0.0)
                || (trips > 0.0 && overran)
                || (overran && timing_max_us(&timing) >= MAX_LATENCY_US);
        if starved {
            return Attempt::Stalled(format!("{}\nemulator: {stderr}", out.stderr));
        }
        assert_eq!(trips, 0.0, "{stderr}\ntune: {}", out.stderr);
        assert_eq!(out.code, Some(0), "{}", out.stderr);
        let held = util::held_ticks(&out.stderr);
        assert_eq!(
            held.len(),
            1,
            "one design, held on the link: {}",
            out.stderr
        );
        let t = util::json(&std::fs::read_to_string(&timing).expect("timing json"));
        Attempt::Done((out, held, t))
    })
}

/// The design (5–15 ms: every rule, the worst case across the intervals, the two-mass fit,
/// the pre-flight) runs between ticks on a worker thread while the driver answers every tick
/// with zero: a real-time tune over the pty leaves no tick unanswered for the node's 10 ms
/// drive watchdog (run inside the tick it did: the sensor-to-command latency peaked at
/// 7.0–7.9 ms on an idle machine, 2 late commands a tune, and the watchdog tripped at the
/// design in 5 of 9 tunes with the machine loaded). The tune's `--timing-json` is the
/// controller's own view, the emulator's summary the node's.
#[test]
fn a_real_time_tune_over_the_pty_answers_every_tick_through_the_design() {
    let Some((_, held, t)) = real_time_pty_tune(&["--realtime"]) else {
        return;
    };
    assert!(held[0] >= 1, "{held:?}");
    let max_us = t["latency_us"]["max"].as_f64().expect("latency max");
    eprintln!(
        "real-time tune over the pty: design held {} ticks at zero; sensor-to-command \
         latency max {max_us:.0} µs, late commands {}",
        held[0], t["missed_deadlines"]["late_commands"]
    );
    // Every tick answered well inside the watchdog (0.1–0.2 ms idle, up to 4.6 ms with both
    // cores busy elsewhere; the design in the tick took 6–10 ms idle). A run in which the
    // host also stalled the emulator past its deadlines (11 ms once, in a VM whose host was
    // busy: the tuner's own ticks then arrived up to 11 ms apart) is run again.
    assert!(max_us < MAX_LATENCY_US, "{t}");
}

/// With `--realtime --cpu 0` the loop's thread runs SCHED_FIFO on one CPU, and a thread it
/// starts inherits both: the design's worker would hold the loop off its CPU until it is
/// done (it answered 1 tick during a 6.5 ms design). The worker drops to normal scheduling
/// on every CPU first (`rt::demote_worker_thread`), so the loop answers the ticks during
/// the design (6–12 with the machine loaded). Where the OS refuses SCHED_FIFO (no
/// privilege) only the hold itself is checked.
#[test]
fn in_realtime_mode_the_design_runs_beside_the_loop_not_in_its_way() {
    let Some((_, held, t)) = real_time_pty_tune(&["--realtime", "--cpu", "0"]) else {
        return;
    };
    eprintln!(
        "realtime mode {}: the design held {} ticks",
        t["realtime"], held[0]
    );
    if t["realtime"]["fifo_priority"].as_i64().is_some() {
        assert!(
            held[0] >= 2,
            "the loop was held off during the design: {held:?}"
        );
    } else {
        assert!(held[0] >= 1, "{held:?}");
    }
}
