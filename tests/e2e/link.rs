//! The link survives what a bench throws at it: an I/O node that restarts mid-stream, and a
//! serial line that corrupts bytes (so now and then a tick field).

use std::time::Duration;

use hal::gateway::{Gateway, GatewayConfig};
use hal::{Axis, Hal, PhaseRefs};
use vcan_sim::config::PlantConfig;
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::plant::Plant;
use vcan_sim::server::{self, Mode, ServeConfig};

use crate::util;

fn node(seed: u64) -> IoNode {
    let plant = Plant::new(&PlantConfig::default(), seed).expect("default plant");
    IoNode::new(
        plant,
        NodeConfig {
            seed,
            ..NodeConfig::default()
        },
    )
}

/// Answer `n` ticks with zero; return the ticks seen.
fn answer<G: Hal>(gw: &mut G, n: usize, timeout: Duration) -> Vec<u16> {
    let mut seen = Vec::with_capacity(n);
    for _ in 0..n {
        let t = gw
            .read_tick(timeout)
            .unwrap_or_else(|e| panic!("after {seen:?}: {e}"));
        gw.write_zero(t.tick).expect("write");
        seen.push(t.tick);
    }
    seen
}

/// The node restarts behind the same link (same loopback, a fresh node and counter): the
/// gateway follows the new sequence once it is confirmed — within a few lockstep re-sends —
/// and counts the discontinuity, so the driver above sees a tick counter going backwards.
#[test]
fn a_restarted_node_is_followed_after_confirmation() {
    let (client, mut server_end) = hal::loopback::pair(64);
    let mut gw = Gateway::new(client, GatewayConfig { require_arm: false });
    let lockstep = Mode::Lockstep {
        timeout: Duration::from_secs(2),
    };
    let serve_for = move |mut n: IoNode, io: &mut hal::loopback::LoopbackIo, s: f64| {
        let mut cfg = ServeConfig::new(lockstep);
        cfg.duration_s = Some(s);
        server::serve(&mut n, io, &cfg).expect("serve")
    };
    let first = std::thread::spawn(move || {
        // 300 ticks of the first node, then "power cycle": a new node on the same link.
        let a = serve_for(node(1), &mut server_end, 300.0 / hal::FS_HZ);
        let b = serve_for(node(2), &mut server_end, 200.0 / hal::FS_HZ);
        (a, b)
    });
    // Ticks 0..=300: the first node ends right after sending tick 300.
    let before = answer(&mut gw, 301, Duration::from_millis(500));
    assert_eq!((before.first(), before.last()), (Some(&0), Some(&300)));
    assert!(before.windows(2).all(|w| w[1] == w[0] + 1), "{before:?}");
    // The restarted node holds tick 0 and re-sends it every 2 ms until answered: followed
    // after CONFIRM_TICKS (3) complete copies, ≈ 4–6 ms, inside the driver's 10 ms bound.
    let started = std::time::Instant::now();
    let after = answer(&mut gw, 150, Duration::from_millis(500));
    let followed_in = started.elapsed();
    assert_eq!(after.first(), Some(&0), "{after:?}");
    assert!(after.windows(2).all(|w| w[1] == w[0] + 1), "{after:?}");
    let s = gw.stats();
    assert_eq!(s.discontinuities_followed, 1);
    assert_eq!(s.discontinuities_rejected, 0);
    eprintln!("restart followed; 150 ticks of the new node in {followed_in:?}");
    drop(gw);
    let (a, _b) = first.join().expect("server thread");
    assert_eq!(a.ticks, 300);
}

/// Heavy corruption on the serial line (1 % of bytes): in lockstep every tick must still be
/// delivered in order, none skipped, no read stalled. Before, one corrupted tick field made
/// the gateway drop the real frames after it as stragglers: a stall until the node's lockstep
/// timeout (tune: "no sensor data for 10 ms").
#[test]
fn garbage_on_the_line_never_stalls_or_skips_a_lockstep_tick() {
    let (sim, path) = util::spawn_serial_sim(&[
        "--mode",
        "lockstep",
        "--fault",
        "garbage=0.01",
        "--seed",
        "11",
    ]);
    let io = hal::slcan::SlcanIo::open(&path, 115_200, hal::slcan::SlcanConfig::default())
        .expect("open the SLCAN pty");
    let mut gw = Gateway::new(io, GatewayConfig { require_arm: true });
    gw.resync().expect("resync");
    gw.arm().expect("arm");
    // Generous per-read bound for a loaded machine; a stall lasts the node's 200 ms timeout.
    let seen = answer(&mut gw, 3000, Duration::from_millis(150));
    let gaps: Vec<_> = seen
        .windows(2)
        .filter(|w| w[1] != w[0].wrapping_add(1))
        .collect();
    assert!(gaps.is_empty(), "ticks skipped: {gaps:?}");
    let s = gw.stats();
    let garbage = gw.io_mut().counters().garbage_bytes;
    eprintln!("garbage=0.01, 3000 ticks: {garbage} garbage bytes skipped, {s:?}");
    assert!(garbage > 300, "the fault was active: {garbage}");
    assert_eq!(s.discontinuities_followed, 0, "{s:?}");
    gw.write_axis(0, Axis::Az, PhaseRefs::ZERO).ok();
    drop(gw);
    drop(sim);
}

/// `run` with a controller of the wrong sign on the emulator: the closed loop is aborted as
/// a runaway within ≈ 0.3 s and left at zero current (judged on the plant's true rate and
/// current, not on the gyro the guard reads).
#[test]
fn a_runaway_closed_loop_is_aborted_and_left_at_zero_current() {
    use tuner::driver::{DriverConfig, run_experiment};
    use tuner::experiments::{ClosedLoop, REST_S, Reference};
    use tuner::pid::{PidConfig, PidGains};

    let (client, mut server_end) = hal::loopback::pair(64);
    let server = std::thread::spawn(move || {
        let mut n = node(3);
        let cfg = ServeConfig::new(Mode::Lockstep {
            timeout: Duration::from_secs(2),
        });
        let summary = server::serve(&mut n, &mut server_end, &cfg).expect("serve");
        (n, summary)
    });
    let mut gw = Gateway::new(client, GatewayConfig { require_arm: false });
    // The margin PI of the nominal azimuth axis with its sign flipped (a controller file
    // can no longer say this: the experiment is built directly).
    let gains = PidGains {
        k: -64.0,
        ti_s: 0.042,
        td_s: 0.0,
        n: PidGains::DEFAULT_N,
    };
    let pid = PidConfig {
        us_volts: 10.0,
        anti_windup: true,
        ..PidConfig::default()
    };
    let mut exp = ClosedLoop::new(gains, pid, Reference::Step(0.1), 5.0).expect("valid");
    let drv = DriverConfig {
        read_timeout: Duration::from_secs(2),
        ..DriverConfig::default()
    };
    let err = run_experiment(&mut gw, Axis::Az, &mut exp, &drv, &mut |_| {})
        .expect_err("a runaway is aborted");
    assert!(err.to_string().contains("runs away"), "{err}");
    let ran_s = exp.trace.t_s.last().copied().unwrap_or_default();
    eprintln!("runaway aborted after {ran_s:.3} s of closed loop (+{REST_S} s rest): {err}");
    assert!(ran_s < 0.35, "ran {ran_s} s");
    // Let the zero command pass the loop delay, then stop the node and read the truth.
    for _ in 0..20 {
        let t = gw.read_tick(Duration::from_secs(2)).expect("tick");
        gw.write_zero(t.tick).expect("zero");
    }
    drop(gw);
    let (n, _) = server.join().expect("server");
    let truth = n.plant().truth(Axis::Az);
    assert!(
        truth.current_a.abs() < 1e-3,
        "current {} A",
        truth.current_a
    );
    // It never reached the gyro's range: at most 13.6 rad/s² for 0.35 s.
    assert!(
        truth.omega_rad_s.abs() < 2.6,
        "rate {} rad/s",
        truth.omega_rad_s
    );
}

/// The I/O node restarts in the middle of the azimuth tune: that axis fails with a typed
/// error (nothing is answered on a stale sequence) and the elevation tune that follows runs
/// on the restarted node and passes.
#[test]
fn a_node_restart_mid_tune_fails_that_axis_and_the_next_axis_tunes() {
    use tuner::driver::{DriverConfig, tune_axis};
    use tuner::procedure::TuneConfig;

    let (client, mut server_end) = hal::loopback::pair(64);
    let server = std::thread::spawn(move || {
        let lockstep = Mode::Lockstep {
            timeout: Duration::from_secs(2),
        };
        // 1 s of plant time (inside the azimuth relay phase), then a fresh node.
        let mut a = node(4);
        let mut cfg = ServeConfig::new(lockstep);
        cfg.duration_s = Some(1.0);
        server::serve(&mut a, &mut server_end, &cfg).expect("serve a");
        let mut b = node(5);
        let cfg = ServeConfig::new(lockstep);
        server::serve(&mut b, &mut server_end, &cfg).expect("serve b");
        b
    });
    let mut gw = Gateway::new(client, GatewayConfig { require_arm: false });
    let drv = DriverConfig {
        read_timeout: Duration::from_millis(500),
        ..DriverConfig::default()
    };
    let tune = TuneConfig::default();
    let az = tune_axis(&mut gw, Axis::Az, &tune, &drv, &mut |_| {});
    let err = az.result.expect_err("the restart ends the azimuth tune");
    eprintln!("az after the node restart: {err}");
    assert_eq!(gw.stats().discontinuities_followed, 1, "{:?}", gw.stats());
    gw.restart_sequence();
    let el = tune_axis(&mut gw, Axis::El, &tune, &drv, &mut |_| {});
    let stats = el
        .result
        .unwrap_or_else(|e| panic!("elevation on the restarted node: {e}"));
    let outcome = el.outcome.expect("outcome");
    assert!(outcome.verification.passed, "{:?}", outcome.verification);
    eprintln!(
        "el tuned on the restarted node: {:.2} s plant time",
        stats.plant_time_s
    );
    // Zero after the tune (the driver wrote it), through the loop delay.
    for _ in 0..20 {
        let t = gw.read_tick(Duration::from_secs(2)).expect("tick");
        gw.write_zero(t.tick).expect("zero");
    }
    drop(gw);
    let b = server.join().expect("server");
    for axis in Axis::ALL {
        let i = b.plant().truth(axis).current_a;
        assert!(i.abs() < 1e-3, "{axis}: {i} A");
    }
}

/// The emulator behind an SLCAN port is restarted (the port goes away and comes back under
/// the same name, as a USB adapter re-plugged under `/dev/serial/by-id/…`): reads fail with
/// `Disconnected` while it is gone, then the port is reopened, the channel set up again and
/// the restarted node's ticks are followed.
#[test]
fn an_slcan_port_that_goes_away_and_comes_back_is_reopened() {
    use hal::error::Error as _;

    let dir = util::tempdir();
    let link = dir.path().join("adapter");
    let (sim_a, pts_a) = util::spawn_serial_sim(&["--mode", "lockstep", "--seed", "21"]);
    std::os::unix::fs::symlink(&pts_a, &link).expect("symlink");
    let io = hal::slcan::SlcanIo::open(
        link.to_str().expect("utf-8"),
        115_200,
        hal::slcan::SlcanConfig::default(),
    )
    .expect("open via the link");
    let mut gw = Gateway::new(io, GatewayConfig { require_arm: false });
    gw.set_sensor_check(true);
    let before = answer(&mut gw, 100, Duration::from_millis(500));
    drop(sim_a); // SIGTERM: the emulator and its pty are gone
    let mut gone = None;
    let end = std::time::Instant::now() + Duration::from_secs(5);
    while gone.is_none() && std::time::Instant::now() < end {
        match gw.read_tick(Duration::from_millis(100)) {
            Ok(t) => {
                let _ = gw.write_zero(t.tick);
            }
            Err(e) => gone = Some(e.kind()),
        }
    }
    assert_eq!(gone, Some(hal::ErrorKind::Disconnected));
    let (sim_b, pts_b) = util::spawn_serial_sim(&["--mode", "lockstep", "--seed", "22"]);
    std::fs::remove_file(&link).expect("unlink");
    std::os::unix::fs::symlink(&pts_b, &link).expect("symlink");
    let mut back = None;
    let end = std::time::Instant::now() + Duration::from_secs(10);
    while back.is_none() && std::time::Instant::now() < end {
        match gw.read_tick(Duration::from_millis(100)) {
            Ok(t) => back = Some(t),
            Err(e) => assert!(
                matches!(
                    e.kind(),
                    hal::ErrorKind::Disconnected | hal::ErrorKind::Timeout
                ),
                "{e}"
            ),
        }
    }
    let first = back.expect("ticks again after the port came back");
    gw.write_zero(first.tick).expect("answer");
    let after = answer(&mut gw, 50, Duration::from_millis(500));
    assert_eq!(after[0], first.tick.wrapping_add(1), "{after:?}");
    assert!(
        after.windows(2).all(|w| w[1] == w[0].wrapping_add(1)),
        "{after:?}"
    );
    let c = gw.io_mut().counters();
    eprintln!(
        "reopened after {} ticks of the first node; restarted node followed at tick {} ({:?})",
        before.len(),
        first.tick,
        gw.stats()
    );
    assert_eq!(c.reconnects, 1, "{c:?}");
    assert_eq!(gw.stats().discontinuities_followed, 1, "{:?}", gw.stats());
    drop(gw);
    drop(sim_b);
}

/// `tune` over an SLCAN port whose emulator is restarted during the azimuth tune: azimuth
/// fails (link lost), the port is reopened, and elevation tunes on the restarted node.
#[test]
fn tune_survives_an_emulator_restart_between_axes() {
    // A tune over a lockstep link, timed by the driver: not beside a population on this
    // 2-core machine (`util::exclusive_cores`). What this test asks is that the restart is
    // survived, not the hardware's 10 ms sensor-loss bound (`serial.rs` tests that): with
    // it, a debug build beside the other tests' processes lost elevation's link to a 10.5 ms
    // scheduling gap on the restarted node (the old build too, 5 of 5 runs with a population
    // beside it), so the bound here is 50 ms; the restart itself is still seen at once, as
    // the port closing under azimuth.
    let _cores = util::exclusive_cores();
    let dir = util::tempdir();
    let link = dir.path().join("adapter");
    let plant = util::clean_plant(dir.path());
    let plant = plant.to_str().expect("utf-8");
    let cfg = util::tuner_config(dir.path(), 50.0);
    let cfg = cfg.to_str().expect("utf-8");
    let (sim_a, pts_a) =
        util::spawn_serial_sim(&["--mode", "lockstep", "--plant", plant, "--log", "info"]);
    std::os::unix::fs::symlink(&pts_a, &link).expect("symlink");
    let iface = format!("slcan:{}", link.display());
    let mut tune = util::Proc::eodtune(&[
        "tune", "--iface", &iface, "--arm", "--json", "--config", cfg,
    ]);
    assert!(
        sim_a.wait_stderr("opened the channel", Duration::from_secs(20)),
        "{}",
        sim_a.stderr()
    );
    // Inside the azimuth tune: it takes ≥ 4 s of plant time, which the lockstep pty runs in
    // as little as 0.15 s of wall time on a quiet machine; 20 ms after the channel opened is
    // well inside it (the start-up probe or the relay) however fast or loaded the machine is.
    std::thread::sleep(Duration::from_millis(20));
    drop(sim_a);
    let (sim_b, pts_b) = util::spawn_serial_sim(&["--mode", "lockstep", "--plant", plant]);
    std::fs::remove_file(&link).expect("unlink");
    std::os::unix::fs::symlink(&pts_b, &link).expect("symlink");
    let status = tune.wait(Duration::from_secs(120)).expect("tune finished");
    let stderr = tune.stderr();
    assert_eq!(status.code(), Some(1), "azimuth failed: {stderr}");
    let v = util::json(&tune.stdout_lines().join("\n"));
    assert!(v["errors"]["az"].is_string(), "{v}");
    assert!(v["errors"]["el"].is_null(), "elevation tuned: {v}");
    assert_eq!(v["axes"]["el"]["verification"]["passed"], true, "{v}");
    eprintln!(
        "az: {}; el tuned on the restarted emulator",
        v["errors"]["az"]
    );
    drop(sim_b);
}

/// When the link is gone the zero references cannot be sent: the tune must not claim "the
/// axes were left at zero current" then, but say that only the node's watchdog cut the drive.
#[test]
fn a_tune_that_could_not_send_zero_says_so() {
    let dir = util::tempdir();
    let plant = util::clean_plant(dir.path());
    let (sim, pts) = util::spawn_serial_sim(&[
        "--mode",
        "lockstep",
        "--plant",
        plant.to_str().expect("utf-8"),
        "--log",
        "info",
    ]);
    let iface = format!("slcan:{pts}");
    let mut tune = util::Proc::eodtune(&["tune", "--axis", "az", "--iface", &iface, "--arm"]);
    assert!(
        sim.wait_stderr("opened the channel", Duration::from_secs(20)),
        "{}",
        sim.stderr()
    );
    // Mid-tune: the azimuth tune lasts ≥ 0.15 s of wall time (see above).
    std::thread::sleep(Duration::from_millis(20));
    drop(sim); // the emulator and its pty are gone mid-tune
    let status = tune.wait(Duration::from_secs(60)).expect("tune finished");
    let stderr = tune.stderr();
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("zero references could not be sent"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("(the axes were left at zero current)"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
