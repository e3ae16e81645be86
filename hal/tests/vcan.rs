//! SocketCAN backend on a real `vcan0` (kernel CAN stack). Every test is `vcan_*` and ignored
//! in a plain `cargo test`; `ci/vcan-tests` runs them natively or in a VM (docs/VCAN.md).
//! They share the bus, so `ci/vcan-tests` runs them one at a time.

use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use hal::protocol::{self, CommandFrame, Message, SensorFrame, StatsFrame};
use hal::recorder::Recorder;
use hal::socketcan::{SocketCanIo, controller_filters, node_filters};
use hal::{Axis, CanFrame, Error, ErrorKind, FrameIo, NodeStatus};
use socketcan::{CanDataFrame, CanRemoteFrame, EmbeddedFrame, ExtendedId, Socket, StandardId};

const IFACE: &str = "vcan0";
const WAIT: Duration = Duration::from_secs(1);

fn open(ids: Option<&[u16]>) -> SocketCanIo {
    let io = match ids {
        Some(ids) => SocketCanIo::open_with_filters(IFACE, ids),
        None => SocketCanIo::open(IFACE),
    };
    io.unwrap_or_else(|e| panic!("opening {IFACE}: {e}"))
}

/// Every protocol message, with edge values of every field.
fn all_messages() -> Vec<Message> {
    let mut v = Vec::new();
    for axis in Axis::ALL {
        for (tick, fine, coarse, res) in [(0, 0, 0, 0), (65535, i16::MAX, i16::MIN, u16::MAX)] {
            v.push(Message::Sensor(SensorFrame {
                axis,
                tick,
                gyro_fine_raw: fine,
                gyro_coarse_raw: coarse,
                resolver_raw: res,
            }));
        }
        for (tick, r, s, enable, alive) in
            [(1, -1, 1, true, 0), (65535, i16::MIN, i16::MAX, false, 255)]
        {
            v.push(Message::Command(CommandFrame {
                axis,
                tick,
                i_r_ref_raw: r,
                i_s_ref_raw: s,
                enable,
                alive,
            }));
        }
    }
    v.push(Message::Status(NodeStatus {
        state: hal::NodeState::from_raw(2),
        fault_watchdog: true,
        fault_end_stop: false,
        fault_overrun: true,
        fault_cmd_rejected: true,
        overrun_count: 65535,
        rejected_count: 1,
        watchdog_count: 258,
    }));
    v.push(Message::Status(NodeStatus::default()));
    v.push(Message::Stats(StatsFrame {
        sensor_drops: 1,
        garbage_bytes: 65535,
        lockstep_timeouts: 0x1234,
        commands_received: 0xABCD,
    }));
    v
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_round_trip_of_every_protocol_message() {
    let mut a = open(None);
    let mut b = open(None);
    assert!(
        a.has_kernel_timestamps() && b.has_kernel_timestamps(),
        "SO_TIMESTAMPNS on vcan0"
    );
    for (dir, msg) in all_messages().iter().enumerate() {
        let (tx, rx) = if dir % 2 == 0 {
            (&mut a, &mut b)
        } else {
            (&mut b, &mut a)
        };
        let before = SystemTime::now();
        tx.send(&protocol::encode(msg)).expect("send");
        let got = rx.recv(WAIT).expect("recv").expect("frame within 1 s");
        let after = SystemTime::now();
        assert_eq!(protocol::decode(&got.frame).expect("decode"), *msg);
        // The kernel receive timestamp lies between the send call and the recv return
        // (1 ms slack for clock granularity).
        let ts = SystemTime::from(got.timestamp.expect("kernel timestamp"));
        let slack = Duration::from_millis(1);
        assert!(
            ts + slack >= before && ts <= after + slack,
            "{ts:?} not in [{before:?}, {after:?}]"
        );
    }
    // Neither socket reads back its own frames (CAN_RAW_RECV_OWN_MSGS off).
    assert!(a.recv(Duration::from_millis(20)).expect("recv").is_none());
    assert!(b.recv(Duration::from_millis(20)).expect("recv").is_none());
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_kernel_filters_split_controller_and_node_traffic() {
    let mut controller = open(Some(&controller_filters()));
    let mut node = open(Some(&node_filters()));
    let mut all = open(None);
    let mut tx = open(Some(&[])); // send-only: drops everything it would receive
    let raw = socketcan::CanSocket::open(IFACE).expect("raw socket");

    let ids = [0x010u16, 0x011, 0x020, 0x021, 0x100, 0x101, 0x123, 0x7FF];
    for (i, id) in ids.iter().enumerate() {
        tx.send(&CanFrame::new(*id, &[i as u8; 8]).expect("frame"))
            .expect("send");
    }
    // Frames the standard-ID filters must not let through: an extended frame whose low bits
    // are 0x020 and an RTR frame with ID 0x010.
    let ext = CanDataFrame::new(ExtendedId::new(0x020).expect("id"), &[1]).expect("frame");
    raw.write_frame(&ext).expect("send extended");
    let rtr = CanRemoteFrame::new_remote(StandardId::new(0x010).expect("id"), 0).expect("frame");
    raw.write_frame(&rtr).expect("send rtr");

    let drain = |io: &mut SocketCanIo| -> Vec<u16> {
        let mut got = Vec::new();
        while let Some(rx) = io.recv(Duration::from_millis(100)).expect("recv") {
            got.push(rx.frame.id());
        }
        got
    };
    assert_eq!(drain(&mut controller), vec![0x020, 0x021, 0x100, 0x101]);
    assert_eq!(drain(&mut node), vec![0x010, 0x011]);
    // The unfiltered socket hands out the extended frame too (its 29-bit ID matches no
    // protocol ID: `id()` is NO_STD_ID) and skips the RTR frame.
    let mut want = ids.to_vec();
    want.push(hal::frame::NO_STD_ID);
    assert_eq!(drain(&mut all), want);
    assert_eq!(drain(&mut tx), Vec::<u16>::new());
    let skipped = all.skipped();
    assert_eq!(
        (skipped.extended, skipped.remote, skipped.error),
        (0, 1, 0),
        "{skipped:?}"
    );
    assert_eq!(controller.skipped().total() + node.skipped().total(), 0);
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_read_timeouts() {
    let mut io = open(Some(&controller_filters()));
    // Slack for a loaded CI machine or a TCG guest.
    let slack = Duration::from_millis(60);
    for ms in [0u64, 5, 50, 200] {
        let timeout = Duration::from_millis(ms);
        let t0 = Instant::now();
        assert!(io.recv(timeout).expect("recv").is_none());
        let took = t0.elapsed();
        assert!(
            took >= timeout && took <= timeout + slack,
            "recv({ms} ms) took {took:?}"
        );
    }

    // A frame arriving 30 ms into a 2 s wait is returned then, not at the deadline.
    let sender = std::thread::spawn(|| {
        let mut tx = open(Some(&[]));
        std::thread::sleep(Duration::from_millis(30));
        tx.send(&CanFrame::new(0x020, &[0; 8]).expect("frame"))
            .expect("send");
    });
    let t0 = Instant::now();
    let got = io
        .recv(Duration::from_secs(2))
        .expect("recv")
        .expect("frame");
    let took = t0.elapsed();
    assert_eq!(got.frame.id(), 0x020);
    assert!(
        took >= Duration::from_millis(25) && took <= Duration::from_millis(30) + slack,
        "{took:?}"
    );
    sender.join().expect("sender");

    // Skipped frames do not extend the deadline: remote frames (which the backend skips;
    // extended data frames are handed up since the recorder logs every frame) every 5 ms
    // during a 100 ms wait on an unfiltered socket.
    let mut all = open(None);
    let spam = std::thread::spawn(|| {
        let raw = socketcan::CanSocket::open(IFACE).expect("raw socket");
        let rtr = CanRemoteFrame::new_remote(StandardId::new(0x123).expect("id"), 0)
            .expect("remote frame");
        for _ in 0..40 {
            raw.write_frame(&rtr).expect("send");
            std::thread::sleep(Duration::from_millis(5));
        }
    });
    let t0 = Instant::now();
    assert!(
        all.recv(Duration::from_millis(100))
            .expect("recv")
            .is_none()
    );
    let took = t0.elapsed();
    assert!(took <= Duration::from_millis(100) + slack, "{took:?}");
    assert!(all.skipped().remote >= 5, "{:?}", all.skipped());
    spam.join().expect("spam");
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_recorder_logs_both_directions_with_kernel_timestamps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("vcan0.log");
    let mut rec = Recorder::create(open(Some(&controller_filters())), IFACE, &path).expect("rec");
    let mut node = open(Some(&node_filters()));
    let mut expected = Vec::new(); // (id, data, timestamp if rx)
    for tick in 0..5u16 {
        let s = protocol::encode(&Message::Sensor(SensorFrame {
            axis: Axis::Az,
            tick,
            gyro_fine_raw: 100 * tick as i16,
            gyro_coarse_raw: -(tick as i16),
            resolver_raw: 7,
        }));
        node.send(&s).expect("node send");
        let rx = rec.recv(WAIT).expect("recv").expect("sensor frame");
        assert_eq!(rx.frame, s);
        expected.push((s, rx.timestamp));
        let (c, _) = CommandFrame::from_refs(Axis::Az, tick, &hal::PhaseRefs::ZERO, tick as u8);
        let c = protocol::encode(&Message::Command(c));
        rec.send(&c).expect("send");
        assert_eq!(
            node.recv(WAIT).expect("node recv").map(|r| r.frame),
            Some(c)
        );
        expected.push((c, None));
    }
    let (_io, stats) = rec.finish().expect("finish");
    assert_eq!((stats.lines_written, stats.dropped_lines), (10, 0));

    let mut text = String::new();
    std::fs::File::open(&path)
        .and_then(|mut f| f.read_to_string(&mut text))
        .expect("read log");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), expected.len(), "{text}");
    for (line, (frame, rx_ts)) in lines.iter().zip(&expected) {
        let hex: String = frame.data().iter().map(|b| format!("{b:02X}")).collect();
        let tail = format!(" {IFACE} {:03X}#{hex}", frame.id());
        assert!(line.ends_with(&tail), "{line:?} vs {tail:?}");
        if let Some(ts) = rx_ts {
            // RX lines carry the kernel timestamp, carried onto the recorder's monotonic
            // clock (its age at the read): within 2 ms (the VM's clock reads are slow).
            let d = SystemTime::from(*ts)
                .duration_since(UNIX_EPOCH)
                .expect("after 1970");
            let stamp: f64 = line[1..line.find(')').expect("stamp")]
                .parse()
                .expect("stamp seconds");
            let off_s = (stamp - d.as_secs_f64()).abs();
            assert!(off_s < 2e-3, "{line:?} vs kernel {d:?}: {off_s} s apart");
        }
    }
}

fn peer_exe() -> PathBuf {
    if let Some(p) = std::env::var_os("EODTUNE_VCAN_PEER") {
        return PathBuf::from(p);
    }
    // target/<profile>/deps/vcan-<hash> → target/<profile>/examples/vcan_peer
    let exe = std::env::current_exe().expect("current_exe");
    let profile_dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>");
    let peer = profile_dir.join("examples").join("vcan_peer");
    assert!(
        peer.is_file(),
        "{} not found: build it with `cargo build -p hal --example vcan_peer` \
         (ci/vcan-tests does, via cargo test --no-run) or set EODTUNE_VCAN_PEER",
        peer.display()
    );
    peer
}

/// Kills the peer if the test panics before waiting for it.
struct KillOnDrop(Option<std::process::Child>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(child) = &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_backend_talks_to_a_second_process() {
    const TICKS: u16 = 200;
    let mut io = open(Some(&controller_filters()));
    let child = Command::new(peer_exe())
        .args([IFACE, &TICKS.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn vcan_peer");
    let mut child = KillOnDrop(Some(child));
    let t0 = Instant::now();
    let mut answered = 0u32;
    let mut status = None;
    let mut stats = None;
    let mut last_tick = None;
    while stats.is_none() && t0.elapsed() < Duration::from_secs(60) {
        let Some(rx) = io.recv(Duration::from_secs(5)).expect("recv") else {
            break;
        };
        match protocol::decode(&rx.frame).expect("decode") {
            Message::Sensor(s) => {
                // Echo as the peer expects (see hal/examples/vcan_peer.rs).
                let c = CommandFrame {
                    axis: s.axis,
                    tick: s.tick,
                    i_r_ref_raw: s.gyro_fine_raw,
                    i_s_ref_raw: s.gyro_coarse_raw,
                    enable: s.tick % 2 == 1,
                    alive: answered as u8,
                };
                io.send(&protocol::encode(&Message::Command(c)))
                    .expect("send");
                answered += 1;
                last_tick = Some(s.tick);
            }
            Message::Status(st) => status = Some(st),
            Message::Stats(st) => stats = Some(st),
            Message::Command(c) => panic!("controller filter let a command through: {c:?}"),
        }
    }
    let out = child
        .0
        .take()
        .expect("child")
        .wait_with_output()
        .expect("wait for vcan_peer");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "vcan_peer failed ({}): {stdout}",
        out.status
    );
    let want = format!(
        "vcan_peer: ticks={TICKS} commands={} mismatches=0 timeouts=0",
        2 * TICKS
    );
    assert_eq!(stdout.trim(), want);
    assert_eq!(answered, 2 * u32::from(TICKS));
    assert_eq!(last_tick, Some(TICKS - 1));
    assert_eq!(
        status.map(|s| (s.state, s.overrun_count)),
        Some((hal::NodeState::Running, 7))
    );
    let stats = stats.expect("NODE_STATS from the peer");
    assert_eq!(
        (stats.commands_received, stats.lockstep_timeouts),
        (2 * TICKS, 0)
    );
    eprintln!("vcan peer: {TICKS} lockstep ticks in {:?}", t0.elapsed());
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_interface_down_is_disconnected() {
    // A private interface so the shared vcan0 stays up.
    let name = "vcaneodtest0";
    let ip = |args: &[&str]| {
        let st = Command::new("ip")
            .args(args)
            .status()
            .expect("run ip (iproute2)");
        assert!(st.success(), "ip {args:?} failed");
    };
    let _ = Command::new("ip")
        .args(["link", "del", name])
        .stderr(Stdio::null())
        .status();
    ip(&["link", "add", "dev", name, "type", "vcan"]);
    ip(&["link", "set", "up", name]);
    let mut io = SocketCanIo::open(name).expect("open");
    io.send(&CanFrame::new(0x010, &[0; 8]).expect("frame"))
        .expect("send while up");
    ip(&["link", "set", "down", name]);
    let err = io
        .send(&CanFrame::new(0x010, &[0; 8]).expect("frame"))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
    assert!(err.to_string().contains(name), "{err}");
    ip(&["link", "del", name]);
    let err = SocketCanIo::open(name).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidInput, "{err}");
    assert!(
        err.to_string().contains("ip link add dev vcan0 type vcan"),
        "{err}"
    );
}

/// The python interpreter for python-can (`EODTUNE_PYTHON`, default `python3`). Not probed
/// separately: under TCG every interpreter start costs seconds, so the script itself reports
/// a missing python-can.
fn python() -> Command {
    Command::new(std::env::var("EODTUNE_PYTHON").unwrap_or_else(|_| "python3".into()))
}

#[test]
#[ignore = "needs vcan0: run ci/vcan-tests"]
fn vcan_python_can_socketcan_peer_exchanges_frames() {
    use std::io::BufRead;
    // python-can's own socketcan interface as the node: it receives three command frames
    // and answers each with a SENS_AZ frame carrying the payload reversed.
    let script = r#"
import sys
try:
    import can
except ImportError as e:
    print("NO_PYTHON_CAN %s" % e, flush=True)
    sys.exit(3)
bus = can.Bus(interface="socketcan", channel=sys.argv[1], receive_own_messages=False,
              can_filters=[{"can_id": 0x010, "can_mask": 0x7FF, "extended": False}])
print("ready", flush=True)
got = []
while len(got) < 3:
    m = bus.recv(timeout=20)
    if m is None:
        sys.exit("python-can peer: no frame within 20 s")
    got.append(m)
for m in got:
    print("%03X %s" % (m.arbitration_id, m.data.hex().upper()), flush=True)
    bus.send(can.Message(arbitration_id=0x020, data=bytes(reversed(m.data)), is_extended_id=False))
bus.shutdown()
"#;
    let mut io = open(Some(&controller_filters()));
    let child = python()
        .args(["-c", script, IFACE])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot run python ({e}): install python3 and set EODTUNE_PYTHON")
        });
    let mut child = KillOnDrop(Some(child));
    let stdout = child
        .0
        .as_mut()
        .and_then(|c| c.stdout.take())
        .expect("stdout");
    let mut lines = std::io::BufReader::new(stdout).lines();
    let ready = lines.next().expect("a line from python").expect("read");
    assert!(
        !ready.starts_with("NO_PYTHON_CAN"),
        "{ready}: run `pip install -r ci/requirements.txt` (or set EODTUNE_PYTHON)"
    );
    assert_eq!(ready, "ready");
    let sent: Vec<CanFrame> = (0..3u8)
        .map(|i| CanFrame::new(0x010, &[i, 1, 2, 3, 4, 5, 6, 0xF0 | i]).expect("frame"))
        .collect();
    for f in &sent {
        io.send(f).expect("send");
    }
    for f in &sent {
        let rx = io
            .recv(Duration::from_secs(20))
            .expect("recv")
            .expect("answer from python-can");
        let reversed: Vec<u8> = f.data().iter().rev().copied().collect();
        assert_eq!(
            (rx.frame.id(), rx.frame.data()),
            (0x020, reversed.as_slice())
        );
    }
    let echoed: Vec<String> = lines.map(|l| l.expect("read")).collect();
    let want: Vec<String> = sent
        .iter()
        .map(|f| {
            format!(
                "010 {}",
                f.data()
                    .iter()
                    .map(|b| format!("{b:02X}"))
                    .collect::<String>()
            )
        })
        .collect();
    assert_eq!(echoed, want);
    let status = child.0.take().expect("child").wait().expect("wait");
    assert!(status.success(), "python-can peer exited with {status}");
}
