//! python-can's `slcan` interface (`ci/py/slcan_peer.py`) on the other end of a pty pair, in
//! both directions: against our `SlcanIo` host backend, and as the host of our `SlcanDevice`.
//!
//! Needs python-can and pyserial: `pip install -r ci/requirements.txt`. The interpreter is
//! `$EODTUNE_PYTHON` (default `python3`).

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

mod common;
use common::test_frames;
use hal::slcan::{Bitrate, DeviceEvent, SlcanConfig, SlcanDevice, SlcanIo};
use hal::{CanFrame, FrameIo};
use serialport::{SerialPort, TTYPort};

const N_FRAMES: usize = 300;
const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../ci/py/slcan_peer.py");

fn python() -> String {
    std::env::var("EODTUNE_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn require_python_can() -> String {
    let py = python();
    match Command::new(&py)
        .args(["-c", "import can, can.interfaces.slcan, serial"])
        .output()
    {
        Ok(out) if out.status.success() => py,
        Ok(out) => panic!(
            "python-can/pyserial are not importable with {py}: {}\n\
             run `pip install -r ci/requirements.txt` (or set EODTUNE_PYTHON)",
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(e) => panic!(
            "cannot run {py} ({e}): set EODTUNE_PYTHON to a Python 3 with \
             `pip install -r ci/requirements.txt` done"
        ),
    }
}

fn frames_file(frames: &[CanFrame]) -> tempfile::NamedTempFile {
    let mut f = tempfile::NamedTempFile::new().expect("temp file");
    for fr in frames {
        writeln!(f, "{fr:?}").expect("write frames file"); // Debug is `III#DDDD`
    }
    f.flush().expect("flush frames file");
    f
}

/// The python peer, its stdout lines on a channel.
struct Peer {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Peer {
    fn spawn(role: &str, port: &str, frames: &tempfile::NamedTempFile) -> Peer {
        let py = require_python_can();
        let mut child = Command::new(py)
            .arg(SCRIPT)
            .arg(role)
            .args(["--port", port, "--deadline", "60", "--recv-timeout", "15"])
            .arg("--frames")
            .arg(frames.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn python peer");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Peer { child, lines }
    }

    fn stderr(&mut self) -> String {
        let mut s = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut s);
        }
        s
    }

    fn expect_line(&mut self, prefix: &str, timeout: Duration) -> String {
        match self.lines.recv_timeout(timeout) {
            Ok(line) if line.starts_with(prefix) => line,
            Ok(line) => panic!("python peer said {line:?}, expected {prefix}…"),
            Err(_) => {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "python peer did not say {prefix} within {timeout:?}: {}",
                    self.stderr()
                )
            }
        }
    }

    /// Wait for a successful exit (bounded), killing the peer on timeout.
    fn finish(mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.try_wait().expect("wait for python peer") {
                Some(status) => {
                    let err = self.stderr();
                    assert!(status.success(), "python peer failed ({status}): {err}");
                    return;
                }
                None if Instant::now() >= deadline => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    panic!(
                        "python peer still running after {timeout:?}: {}",
                        self.stderr()
                    );
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

/// (a) python-can ↔ our host backend `SlcanIo`: two hosts on one line, each ignores the
/// other's command lines.
#[test]
fn python_can_and_slcanio_exchange_frames_both_ways() {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("slave pty has a path");
    // Our slave handle stays open (unread) so the pty never hangs up while python opens and
    // closes the same path.
    let _slave = slave;
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let frames = test_frames(N_FRAMES);
    let file = frames_file(&frames);
    let mut peer = Peer::spawn("peer", &path, &file);
    peer.expect_line("READY", Duration::from_secs(20));

    for (i, f) in frames.iter().enumerate() {
        match io.recv(Duration::from_secs(10)) {
            Ok(Some(rx)) => assert_eq!(rx.frame, *f, "frame {i} python → Rust"),
            Ok(None) => panic!("frame {i} from python-can not received: {}", peer.stderr()),
            Err(e) => panic!("recv: {e}"),
        }
    }
    let c = io.counters();
    // python-can's open (slcan.py, bitrate=1000000): `C`, `S8`, `` (empty), `O`, `O`:
    // four command lines ignored and the empty line counted as an ack.
    assert_eq!(c.ignored_lines, 4, "{c:?}");
    assert_eq!(c.acks, 1, "{c:?}");
    assert_eq!(
        (c.garbage_bytes, c.nacks, c.frames_rx),
        (0, 0, N_FRAMES as u64),
        "{c:?}"
    );

    for f in &frames {
        io.send(f).expect("send");
    }
    let ok = peer.expect_line("OK", Duration::from_secs(20));
    assert_eq!(ok, format!("OK peer sent {N_FRAMES} received {N_FRAMES}"));
    peer.finish(Duration::from_secs(10));
}

/// (b) python-can as the host of our adapter emulation `SlcanDevice`.
#[test]
fn python_can_drives_the_slcan_device() {
    require_python_can(); // fail with the install hint before any thread starts
    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("slave pty has a path");
    let _slave = slave; // see test (a)
    let frames = test_frames(N_FRAMES);
    let file = frames_file(&frames);

    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let expected = frames.clone();
    let device = std::thread::spawn(move || {
        let mut dev = SlcanDevice::new();
        let mut events = Vec::new();
        let mut received = 0usize;
        let mut forwarded = false;
        let mut buf = [0u8; 512];
        let mut out = Vec::new();
        master
            .set_timeout(Duration::from_millis(2))
            .expect("set timeout");
        while !stop2.load(Ordering::Relaxed) {
            match master.read(&mut buf) {
                Ok(n) => dev.handle_bytes(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => panic!("device read: {e}"),
            }
            while let Some(ev) = dev.poll_event() {
                if matches!(ev, DeviceEvent::Frame(_)) {
                    received += 1;
                }
                events.push(ev);
            }
            out.clear();
            dev.poll_output(&mut out);
            if received == expected.len() && !forwarded {
                forwarded = true;
                for f in &expected {
                    assert!(dev.encode_rx_frame(f, None, &mut out), "channel open");
                }
            }
            let mut rest = &out[..];
            let deadline = Instant::now() + Duration::from_secs(5);
            while !rest.is_empty() && Instant::now() < deadline {
                match master.write(rest) {
                    Ok(n) => rest = &rest[n..],
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(e) => panic!("device write: {e}"),
                }
            }
        }
        (dev, events)
    });

    let mut peer = Peer::spawn("device", &path, &file);
    peer.expect_line("READY", Duration::from_secs(20));
    let ok = peer.expect_line("OK", Duration::from_secs(30));
    assert_eq!(ok, format!("OK device sent {N_FRAMES} received {N_FRAMES}"));
    peer.finish(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(50)); // let the device read python's final `C`
    stop.store(true, Ordering::Relaxed);
    let (dev, events) = device.join().expect("device thread");

    // python-can: `C` (already closed: no event), `S8`, ``, `O`, `O` (refused with BEL),
    // `V`, `N`, the frames, and `C` at shutdown.
    let mut want = vec![DeviceEvent::BitrateSet(Bitrate::M1), DeviceEvent::Opened];
    want.extend(frames.iter().map(|f| DeviceEvent::Frame(*f)));
    want.push(DeviceEvent::Closed);
    assert_eq!(events.len(), want.len());
    for (i, (got, want)) in events.iter().zip(&want).enumerate() {
        assert_eq!(got, want, "device event {i}");
    }
    let c = dev.counters();
    assert_eq!(c.errors, 1, "only the second O is refused: {c:?}");
    assert_eq!(c.garbage_bytes, 0);
    assert_eq!(
        (c.frames_from_host, c.frames_to_host),
        (N_FRAMES as u64, N_FRAMES as u64)
    );
}
