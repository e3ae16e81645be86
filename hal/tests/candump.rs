//! The candump log reader against its two writers: our recorder (a property test on the line
//! format, and a real recorder over loopback writing a file), and python-can's
//! `CanutilsLogWriter` (an outside oracle for the can-utils format, including extended,
//! remote, error and CAN FD frames).

use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hal::candump::{self, CandumpReader, Direction, LineError, LogFrame};
use hal::loopback;
use hal::recorder::{self, Recorder};
use hal::{CanFrame, FrameIo};
use proptest::prelude::*;

const WAIT: Duration = Duration::from_secs(1);

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Any line the recorder formats parses back to the same frame, interface and time
    /// (the recorder writes whole µs).
    #[test]
    fn recorder_lines_parse_back_to_the_same_frames(
        frames in proptest::collection::vec(
            (0u16..=0x7FF, proptest::collection::vec(any::<u8>(), 0..=8), 0u64..=4_102_444_800, 0u32..1_000_000),
            1..20,
        ),
        iface in "[a-z]{1,6}[0-9]{0,2}",
    ) {
        let mut text = String::new();
        for (id, data, secs, usec) in &frames {
            let f = CanFrame::new(*id, data).expect("valid frame");
            recorder::format_line(&mut text, UNIX_EPOCH + Duration::new(*secs, usec * 1000), &iface, &f);
            text.push('\n');
        }
        let entries = candump::parse_str(&text).expect("recorder output parses");
        prop_assert_eq!(entries.len(), frames.len());
        for (i, (e, (id, data, secs, usec))) in entries.iter().zip(&frames).enumerate() {
            prop_assert_eq!(e.line, i + 1);
            prop_assert_eq!(&e.iface, &iface);
            prop_assert_eq!(e.since_epoch, Duration::new(*secs, usec * 1000));
            prop_assert_eq!(e.frame.can_frame(), Some(CanFrame::new(*id, data).expect("valid")));
            prop_assert_eq!(e.direction, None);
        }
    }
}

/// A real recorder, both directions over loopback, into a file: the reader gives back every
/// frame in order with the recorder's timestamps.
#[test]
fn recorder_file_reads_back_frame_for_frame() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("run.log");
    let (a, mut b) = loopback::pair(64);
    let mut rec = Recorder::create(a, "vcan0", &path).expect("recorder");
    let mut sent = Vec::new();
    for i in 0..100u16 {
        let len = usize::from(i % 9);
        let data: Vec<u8> = (0..len as u8)
            .map(|k| k.wrapping_mul(37) ^ i as u8)
            .collect();
        let cmd = CanFrame::new(0x010 + i % 2, &data).expect("valid");
        let t0 = SystemTime::now();
        rec.send(&cmd).expect("send");
        let t1 = SystemTime::now();
        b.recv(WAIT).expect("peer recv").expect("frame");
        sent.push((cmd, Some((t0, t1))));
        let sens = CanFrame::new(0x020 + i % 2, &[i as u8; 8]).expect("valid");
        b.send(&sens).expect("peer send");
        rec.recv(WAIT).expect("recv").expect("frame");
        sent.push((sens, None));
    }
    let (_a, stats) = rec.finish().expect("finish");
    assert_eq!(stats.lines_written, 200);

    let entries = candump::read_file(&path).expect("log parses");
    assert_eq!(entries.len(), sent.len());
    let mut last = Duration::ZERO;
    for (e, (frame, window)) in entries.iter().zip(&sent) {
        assert_eq!(e.frame, LogFrame::Standard(*frame));
        assert_eq!(e.iface, "vcan0");
        if let Some((t0, t1)) = window {
            // Sent frames carry the time `send` was called, truncated to the µs, on the
            // recorder's monotonic clock anchored to the wall clock at its start: within
            // 2 ms of the wall-clock readings around the call (the wall clock may be slewed
            // meanwhile; NTP slews at most 0.5 ms/s).
            let slack = Duration::from_millis(2);
            let t = e.time().expect("time");
            let floor = |t: SystemTime| {
                let d = t.duration_since(UNIX_EPOCH).expect("after 1970");
                UNIX_EPOCH + Duration::new(d.as_secs(), d.subsec_micros() * 1000)
            };
            assert!(floor(*t0) <= t + slack && t <= *t1 + slack, "{e:?}");
        }
        assert!(e.since_epoch >= last, "one host clock never goes back");
        last = e.since_epoch;
    }
}

/// A bad line in the middle names its line number and does not stop the reader.
#[test]
fn errors_name_the_line_and_reading_goes_on() {
    let text = "(1.000000) can0 010#00\n(2.000000) can0 010##100\n(3.000000) can0 011#01\n";
    let items: Vec<_> = CandumpReader::new(text.as_bytes()).collect();
    assert_eq!(items.len(), 3);
    let err = items[1].as_ref().expect_err("CAN FD line");
    assert_eq!(err.line(), 2);
    assert!(
        err.to_string().starts_with("candump log line 2: CAN FD"),
        "{err}"
    );
    assert!(matches!(
        err,
        hal::candump::CandumpError::Line {
            error: LineError::CanFd,
            ..
        }
    ));
    assert_eq!(items[2].as_ref().expect("line 3").line, 3);
    let hal_err: hal::HalError = candump::parse_str(text)
        .expect_err("stops at line 2")
        .into();
    assert_eq!(hal::Error::kind(&hal_err), hal::ErrorKind::Malformed);
}

/// The python interpreter with python-can (`EODTUNE_PYTHON`, default `python3`).
fn python() -> Command {
    let py = std::env::var("EODTUNE_PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = Command::new(&py).args(["-c", "import can"]).output();
    match probe {
        Ok(out) if out.status.success() => Command::new(py),
        Ok(out) => panic!(
            "{py} cannot import python-can ({}): run `pip install -r ci/requirements.txt`",
            String::from_utf8_lossy(&out.stderr).trim()
        ),
        Err(e) => panic!(
            "cannot run {py} ({e}): install python3 and `pip install -r ci/requirements.txt`"
        ),
    }
}

/// python-can's `CanutilsLogWriter` writes the can-utils format; every data and remote frame
/// it writes reads back with the same ID, data, DLC and timestamp (to the µs), and its error
/// and CAN FD lines are refused with their line numbers.
#[test]
fn python_can_log_reads_back() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("pycan.log");
    let script = r#"
import sys, can
msgs = [
    can.Message(timestamp=1700000000.123456, arbitration_id=0x123, is_extended_id=False,
                data=bytes.fromhex("DEADBEEF"), channel="can0"),
    can.Message(timestamp=1700000000.5, arbitration_id=0x1ABCDEF0, is_extended_id=True,
                data=bytes(range(8)), channel="can0"),
    can.Message(timestamp=1700000001.000001, arbitration_id=0x7FF, is_extended_id=False,
                is_remote_frame=True, dlc=4, channel="vcan1"),
    can.Message(timestamp=1700000001.25, arbitration_id=0x010, is_extended_id=False,
                data=b"", channel="can0", is_rx=False),
    can.Message(timestamp=1700000002.0, arbitration_id=0x80, is_error_frame=True,
                data=bytes(8), channel="can0"),
    can.Message(timestamp=1700000003.0, arbitration_id=0x123, is_extended_id=False,
                is_fd=True, data=bytes(range(12)), channel="can0"),
    can.Message(timestamp=1700000004.75, arbitration_id=0x021, is_extended_id=False,
                data=bytes.fromhex("0102030405060708"), channel="can0"),
]
with can.CanutilsLogWriter(sys.argv[1], channel="can0") as w:
    for m in msgs:
        w.on_message_received(m)
"#;
    let out = python()
        .args(["-c", script])
        .arg(&path)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python-can writer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&path).expect("read log");
    let items: Vec<_> = CandumpReader::new(text.as_bytes()).collect();
    assert_eq!(items.len(), 7, "{text}");

    let ok = |i: usize| {
        items[i]
            .as_ref()
            .unwrap_or_else(|e| panic!("line {}: {e}\n{text}", i + 1))
    };
    let e = ok(0);
    assert_eq!(e.since_epoch, Duration::new(1_700_000_000, 123_456_000));
    assert_eq!(
        e.frame,
        LogFrame::Standard(CanFrame::new(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).expect("valid"))
    );
    let e = ok(1);
    assert_eq!(e.since_epoch, Duration::new(1_700_000_000, 500_000_000));
    assert_eq!(
        e.frame,
        LogFrame::Extended {
            id: 0x1ABC_DEF0,
            len: 8,
            data: [0, 1, 2, 3, 4, 5, 6, 7]
        }
    );
    let e = ok(2);
    assert_eq!(e.since_epoch, Duration::new(1_700_000_001, 1_000));
    assert!(
        matches!(
            e.frame,
            LogFrame::Remote {
                id: 0x7FF,
                extended: false,
                ..
            }
        ),
        "{e:?}"
    );
    let e = ok(3);
    assert_eq!(
        e.frame,
        LogFrame::Standard(CanFrame::new(0x010, &[]).expect("valid"))
    );
    if let Some(d) = e.direction {
        assert_eq!(d, Direction::Tx, "python-can marks is_rx=False as T");
    }
    // python-can ≥ 4.x writes candump -x directions; older versions none.
    assert!(
        matches!(ok(0).direction, None | Some(Direction::Rx)),
        "{text}"
    );
    for (i, want) in [
        (4, LineError::ErrorFrame { id: 0x2000_0080 }),
        (5, LineError::CanFd),
    ] {
        match &items[i] {
            Err(hal::candump::CandumpError::Line { line, error }) => {
                assert_eq!((*line, error), (i + 1, &want), "{text}")
            }
            other => panic!("line {}: expected {want:?}, got {other:?}", i + 1),
        }
    }
    assert_eq!(
        ok(6).frame,
        LogFrame::Standard(CanFrame::new(0x021, &[1, 2, 3, 4, 5, 6, 7, 8]).expect("valid"))
    );
}
