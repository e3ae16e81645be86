//! The candump recorder over the in-process loopback backend: order, both directions,
//! python-can readability, the dropped-line counter, flush timing, abort and drop.

use std::io::{self, Write};
use std::path::Path;
use std::process::Command;
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use hal::loopback::{self, LoopbackIo};
use hal::recorder::{FLUSH_INTERVAL, Recorder};
use hal::{CanFrame, Error, ErrorKind, FrameIo};

const WAIT: Duration = Duration::from_secs(1);

fn frame(id: u16, seed: u8, len: usize) -> CanFrame {
    let data: Vec<u8> = (0..len as u8)
        .map(|i| seed.wrapping_mul(31).wrapping_add(i))
        .collect();
    CanFrame::new(id, &data).expect("valid frame")
}

/// One parsed candump log line.
#[derive(Debug, PartialEq)]
struct Line {
    time_us: u64,
    iface: String,
    id: u16,
    data: Vec<u8>,
}

fn parse_line(line: &str) -> Line {
    let (ts, rest) = line.split_once(") ").expect("(ts) prefix");
    let (sec, usec) = ts
        .trim_start_matches('(')
        .split_once('.')
        .expect("sec.usec");
    assert_eq!(usec.len(), 6, "{line}");
    let (iface, frame) = rest.split_once(' ').expect("iface");
    let (id, data) = frame.split_once('#').expect("ID#DATA");
    assert_eq!(id.len(), 3, "{line}");
    assert!(
        !frame.chars().any(|c| c.is_ascii_lowercase()),
        "upper-case hex: {line}"
    );
    Line {
        time_us: sec.parse::<u64>().expect("sec") * 1_000_000 + usec.parse::<u64>().expect("usec"),
        iface: iface.to_owned(),
        id: u16::from_str_radix(id, 16).expect("hex id"),
        data: (0..data.len() / 2)
            .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).expect("hex byte"))
            .collect(),
    }
}

fn read_lines(path: &Path) -> Vec<Line> {
    std::fs::read_to_string(path)
        .expect("read log")
        .lines()
        .map(parse_line)
        .collect()
}

fn micros(t: impl Into<SystemTime>) -> u64 {
    let d = t.into().duration_since(UNIX_EPOCH).expect("after 1970");
    d.as_secs() * 1_000_000 + u64::from(d.subsec_micros())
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

/// A request/answer exchange through a recorder over loopback: `n` frames each way, in order.
#[test]
fn every_frame_in_both_directions_appears_in_order_and_python_can_reads_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("loop.log");
    let (a, mut b) = loopback::pair(16);
    let mut rec = Recorder::create(a, "can0", &path).expect("recorder");
    let n = 300u16;
    let mut expected = Vec::new(); // (frame, timestamp bound)
    for i in 0..n {
        let dlc = usize::from(i % 9); // every DLC 0..=8
        let tx = frame(0x010 + (i % 2), i as u8, dlc);
        let t0 = SystemTime::now();
        rec.send(&tx).expect("send");
        let t1 = SystemTime::now();
        assert_eq!(b.recv(WAIT).expect("b recv").map(|r| r.frame), Some(tx));
        expected.push((tx, (t0, t1), None));
        let answer = frame(0x020 + (i % 2), !(i as u8), 8 - dlc);
        b.send(&answer).expect("b send");
        let rx = rec.recv(WAIT).expect("recv").expect("answer");
        assert_eq!(rx.frame, answer);
        expected.push((answer, (t0, t1), rx.timestamp));
    }
    assert_eq!(rec.dropped_lines(), 0);
    let (_a, stats) = rec.finish().expect("finish");
    assert_eq!(
        (stats.lines_written, stats.dropped_lines),
        (2 * u64::from(n), 0)
    );

    let lines = read_lines(&path);
    assert_eq!(lines.len(), expected.len());
    let mut last_us = 0;
    for (line, (f, (t0, t1), rx_ts)) in lines.iter().zip(&expected) {
        assert_eq!(
            (line.iface.as_str(), line.id, line.data.as_slice()),
            ("can0", f.id(), f.data())
        );
        // The recorder's clock is monotonic, anchored to the wall clock at its start: it
        // may differ from a wall-clock reading by the wall clock's slew since then (NTP:
        // ≤ 0.5 ms/s), so allow 2 ms either way over this sub-second test.
        const SLACK_US: u64 = 2000;
        match rx_ts {
            // RX: the backend's receive timestamp.
            Some(ts) => assert!(
                line.time_us.abs_diff(micros(*ts)) <= SLACK_US,
                "{} vs {}",
                line.time_us,
                micros(*ts)
            ),
            // TX: the time `send` was called, within [before, after] the call.
            None => assert!(
                micros(*t0) <= line.time_us + SLACK_US && line.time_us <= micros(*t1) + SLACK_US
            ),
        }
        assert!(
            line.time_us >= last_us,
            "timestamps never go back on one host clock"
        );
        last_us = line.time_us;
    }

    // python-can's reader agrees line by line (ID, DLC, data, timestamp to 1 µs).
    let script = r#"
import sys, can
for m in can.CanutilsLogReader(sys.argv[1]):
    print("%d %s %03X %s %.6f" % (m.is_extended_id, m.channel, m.arbitration_id, m.data.hex().upper(), m.timestamp))
"#;
    let out = python()
        .args(["-c", script])
        .arg(&path)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py = String::from_utf8(out.stdout).expect("utf-8");
    let py_lines: Vec<&str> = py.lines().collect();
    assert_eq!(py_lines.len(), lines.len());
    for (p, l) in py_lines.iter().zip(&lines) {
        let fields: Vec<&str> = p.split(' ').collect();
        let hex: String = l.data.iter().map(|b| format!("{b:02X}")).collect();
        assert_eq!(
            fields[..4],
            ["0", "can0", &format!("{:03X}", l.id), &hex],
            "{p}"
        );
        let t: f64 = fields[4].parse().expect("timestamp");
        assert!((t - l.time_us as f64 * 1e-6).abs() < 2e-6, "{p} vs {l:?}");
    }
}

/// A writer that blocks on its first write until released, and says when it got there.
struct GateWriter {
    entered: mpsc::Sender<()>,
    release: mpsc::Receiver<()>,
    out: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    passed: bool,
}

impl Write for GateWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if !self.passed {
            let _ = self.entered.send(());
            let _ = self.release.recv();
            self.passed = true;
        }
        self.out.lock().expect("lock").extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_stalled_writer_drops_lines_and_counts_them_without_blocking_the_control_path() {
    let (entered_tx, entered) = mpsc::channel();
    let (release, release_rx) = mpsc::channel();
    let out = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let writer = GateWriter {
        entered: entered_tx,
        release: release_rx,
        out: out.clone(),
        passed: false,
    };
    let (a, mut b) = loopback::pair(256);
    const CAPACITY: usize = 4;
    let mut rec = Recorder::new(a, "can0", writer, CAPACITY).expect("recorder");
    // First line: the writer buffers it and blocks in the flush ≤ 100 ms later.
    rec.send(&frame(0x010, 0, 8)).expect("send");
    entered
        .recv_timeout(Duration::from_secs(2))
        .expect("writer reached its first write");
    // The writer is stuck: the channel holds CAPACITY lines, the rest are dropped, and no
    // send waits for the disk.
    let t0 = Instant::now();
    for i in 1..=100u8 {
        rec.send(&frame(0x011, i, 8)).expect("send");
    }
    let took = t0.elapsed();
    assert_eq!(rec.dropped_lines(), 100 - CAPACITY as u64);
    assert!(
        took < Duration::from_millis(100),
        "100 sends with a stalled disk took {took:?}"
    );
    while b.recv(Duration::ZERO).expect("b recv").is_some() {}
    release.send(()).expect("release");
    let (_a, stats) = rec.finish().expect("finish");
    assert_eq!(
        stats,
        hal::recorder::RecorderStats {
            lines_written: 5,
            dropped_lines: 96,
            clamped_stamps: 0,
        }
    );
    let text = String::from_utf8(out.lock().expect("lock").clone()).expect("utf-8");
    let ids: Vec<u16> = text.lines().map(|l| parse_line(l).id).collect();
    assert_eq!(ids, [0x010, 0x011, 0x011, 0x011, 0x011]);
}

#[test]
fn lines_reach_the_file_within_the_flush_interval_while_the_recorder_is_alive() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("flush.log");
    let (a, _b) = loopback::pair(64);
    let mut rec = Recorder::create(a, "vcan0", &path).expect("recorder");
    let t0 = Instant::now();
    for i in 0..10 {
        rec.send(&frame(0x010, i, 8)).expect("send");
    }
    // Poll for the lines: they must show up within FLUSH_INTERVAL (the writer aims at half
    // of it, leaving the other half for scheduling).
    let mut latency = None;
    while t0.elapsed() < Duration::from_millis(250) {
        if std::fs::read_to_string(&path)
            .expect("read")
            .lines()
            .count()
            == 10
        {
            latency = Some(t0.elapsed());
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let latency = latency.expect("10 lines in the file within 250 ms");
    assert!(latency <= FLUSH_INTERVAL, "flush after {latency:?}");
    eprintln!("first flush after {latency:?}");
    // And after a 250 ms pause with the recorder still alive, a later burst is on disk too.
    std::thread::sleep(Duration::from_millis(250));
    rec.send(&frame(0x011, 99, 2)).expect("send");
    std::thread::sleep(Duration::from_millis(250));
    let lines = read_lines(&path);
    assert_eq!(lines.len(), 11);
    assert_eq!((lines[10].id, lines[10].data.len()), (0x011, 2));
    assert_eq!(rec.lines_written(), 11);
    drop(rec);
}

#[test]
fn drop_writes_every_pending_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("drop.log");
    let (a, mut b) = loopback::pair(4096);
    {
        let mut rec = Recorder::create(a, "can0", &path).expect("recorder");
        for i in 0..2000u16 {
            rec.send(&frame(0x010 + (i % 2), i as u8, 8)).expect("send");
        }
        assert_eq!(rec.dropped_lines(), 0);
    } // dropped here, well before the 100 ms flush
    let lines = read_lines(&path);
    assert_eq!(lines.len(), 2000);
    assert!(
        lines
            .iter()
            .enumerate()
            .all(|(i, l)| l.id == 0x010 + (i as u16 % 2))
    );
    assert_eq!(
        b.recv(WAIT).expect("recv").map(|r| r.frame.id()),
        Some(0x010)
    );
}

#[test]
fn abort_flush_from_another_thread_writes_what_was_logged() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("abort.log");
    let (a, mut b): (LoopbackIo, LoopbackIo) = loopback::pair(64);
    let mut rec = Recorder::create(a, "can0", &path).expect("recorder");
    for i in 0..20 {
        rec.send(&frame(0x010, i, 8)).expect("send");
    }
    let handle = rec.handle();
    let t0 = Instant::now();
    let flushed = std::thread::spawn(move || handle.abort_flush(Duration::from_secs(1)))
        .join()
        .expect("ctrl-c thread");
    assert!(flushed, "abort_flush reported the log flushed");
    assert!(
        t0.elapsed() <= FLUSH_INTERVAL + Duration::from_millis(100),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(read_lines(&path).len(), 20);
    // After the abort frames still pass, unlogged and not counted as dropped.
    rec.send(&frame(0x011, 1, 1)).expect("send after abort");
    let mut got = 0;
    while b.recv(Duration::from_millis(10)).expect("recv").is_some() {
        got += 1;
    }
    assert_eq!(got, 21);
    let (_a, stats) = rec.finish().expect("finish");
    assert_eq!((stats.lines_written, stats.dropped_lines), (20, 0));
    assert_eq!(read_lines(&path).len(), 20);
}

struct FailingWriter;

impl Write for FailingWriter {
    fn write(&mut self, _: &[u8]) -> io::Result<usize> {
        Err(io::Error::other("disk on fire"))
    }
    fn flush(&mut self) -> io::Result<()> {
        Err(io::Error::other("disk on fire"))
    }
}

#[test]
fn an_output_error_is_reported_by_finish_and_lines_count_as_dropped() {
    let (a, _b) = loopback::pair(64);
    let mut rec = Recorder::new(a, "can0", FailingWriter, 64).expect("recorder");
    for i in 0..10 {
        rec.send(&frame(0x010, i, 8)).expect("sends still work");
    }
    let handle = rec.handle();
    let err = rec.finish().unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Other);
    assert_eq!((handle.lines_written(), handle.dropped_lines()), (0, 10));
    assert!(err.to_string().contains("disk on fire"), "{err}");
}

#[test]
fn bad_interface_names_and_paths_are_typed_errors() {
    let (a, _b) = loopback::pair(1);
    let err = Recorder::new(a, "can 0", Vec::new(), 8).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidInput);
    let (a, _b) = loopback::pair(1);
    let err = Recorder::create(a, "can0", "/nonexistent-dir/x.log").unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Io);
    assert!(err.to_string().contains("/nonexistent-dir/x.log"), "{err}");
}

/// A loopback end on a virtual clock, as the in-process emulator is (plant time).
struct VirtualClock<F>(F);

impl<F: FrameIo> FrameIo for VirtualClock<F> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), hal::HalError> {
        self.0.send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<hal::RxFrame>, hal::HalError> {
        self.0.recv(timeout)
    }
    fn plant_time(&self) -> Option<Duration> {
        Some(Duration::from_millis(1))
    }
}

/// On plant time nothing waits on the wall clock: a stalled writer is waited out, and every
/// line reaches the log (a loaded machine loses nothing from an in-process tune's log).
#[test]
fn on_a_virtual_clock_a_stalled_writer_is_waited_out_and_nothing_is_dropped() {
    let (entered_tx, entered) = mpsc::channel();
    let (release, release_rx) = mpsc::channel();
    let out = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let writer = GateWriter {
        entered: entered_tx,
        release: release_rx,
        out: out.clone(),
        passed: false,
    };
    let (a, mut b) = loopback::pair(256);
    const CAPACITY: usize = 4;
    let mut rec = Recorder::new(VirtualClock(a), "sim0", writer, CAPACITY).expect("recorder");
    rec.send(&frame(0x010, 0, 8)).expect("send");
    entered
        .recv_timeout(Duration::from_secs(2))
        .expect("writer reached its first write");
    // Release the writer 200 ms from now, while the sends below wait for room.
    let releaser = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(200));
        let _ = release.send(());
    });
    for i in 1..=100u8 {
        rec.send(&frame(0x011, i, 8)).expect("send");
        while b.recv(Duration::ZERO).expect("b recv").is_some() {}
    }
    releaser.join().expect("releaser");
    let (_a, stats) = rec.finish().expect("finish");
    assert_eq!(stats.dropped_lines, 0);
    assert_eq!(stats.lines_written, 101);
    let text = String::from_utf8(out.lock().expect("lock").clone()).expect("utf-8");
    assert_eq!(text.lines().count(), 101);
}
