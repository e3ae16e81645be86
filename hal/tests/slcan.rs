//! `SlcanIo` (host) against `SlcanDevice` (adapter) and scripted adapters over real pty pairs
//! (`serialport::TTYPort::pair()`).

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

mod common;
use common::test_frames;
use hal::error::Error as _;
use hal::slcan::{Bitrate, DeviceEvent, SlcanConfig, SlcanDevice, SlcanIo};
use hal::{CanFrame, ErrorKind, FrameIo};
use serialport::{SerialPort, TTYPort};

fn pty_pair() -> (TTYPort, TTYPort) {
    TTYPort::pair().expect("opening a pty pair (needs /dev/ptmx)")
}

fn write_all(port: &mut TTYPort, mut bytes: &[u8]) -> std::io::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(2);
    while !bytes.is_empty() {
        match port.write(bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut && Instant::now() < deadline => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// An `SlcanDevice` serving one end of a pty from its own thread.
struct DeviceThread {
    stop: Arc<AtomicBool>,
    events: mpsc::Receiver<DeviceEvent>,
    to_host: mpsc::Sender<CanFrame>,
    join: JoinHandle<(SlcanDevice, TTYPort)>,
}

impl DeviceThread {
    fn spawn(mut port: TTYPort, mut dev: SlcanDevice) -> DeviceThread {
        let stop = Arc::new(AtomicBool::new(false));
        let (ev_tx, events) = mpsc::channel();
        let (to_host, fwd_rx) = mpsc::channel::<CanFrame>();
        let stop2 = stop.clone();
        let join = std::thread::spawn(move || {
            port.set_timeout(Duration::from_millis(2))
                .expect("set timeout");
            let mut buf = [0u8; 256];
            let mut out = Vec::new();
            let mut ms: u16 = 0;
            while !stop2.load(Ordering::Relaxed) {
                match port.read(&mut buf) {
                    Ok(n) => dev.handle_bytes(&buf[..n]),
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(_) => break, // host end gone
                }
                while let Some(ev) = dev.poll_event() {
                    let _ = ev_tx.send(ev);
                }
                out.clear();
                dev.poll_output(&mut out);
                while let Ok(f) = fwd_rx.try_recv() {
                    ms = ms.wrapping_add(2);
                    dev.encode_rx_frame(&f, Some(ms), &mut out);
                }
                if write_all(&mut port, &out).is_err() {
                    break;
                }
            }
            (dev, port)
        });
        DeviceThread {
            stop,
            events,
            to_host,
            join,
        }
    }

    fn next_event(&self) -> DeviceEvent {
        self.events
            .recv_timeout(Duration::from_secs(2))
            .expect("device event within 2 s")
    }

    fn finish(self) -> (SlcanDevice, TTYPort) {
        self.stop.store(true, Ordering::Relaxed);
        self.join.join().expect("device thread")
    }
}

/// An adapter that records everything the host writes, answers each line from `script`
/// (`None`: no reply at all), and writes raw bytes it is given.
struct ScriptedAdapter {
    stop: Arc<AtomicBool>,
    raw: mpsc::Sender<Vec<u8>>,
    join: JoinHandle<(Vec<u8>, TTYPort)>,
}

impl ScriptedAdapter {
    fn spawn(
        mut port: TTYPort,
        script: Vec<Option<&'static [u8]>>,
        start_delay: Duration,
    ) -> ScriptedAdapter {
        let stop = Arc::new(AtomicBool::new(false));
        let (raw, raw_rx) = mpsc::channel::<Vec<u8>>();
        let stop2 = stop.clone();
        let join = std::thread::spawn(move || {
            std::thread::sleep(start_delay);
            port.set_timeout(Duration::from_millis(2))
                .expect("set timeout");
            let mut seen = Vec::new();
            let mut script = script.into_iter();
            let mut buf = [0u8; 4096];
            while !stop2.load(Ordering::Relaxed) {
                match port.read(&mut buf) {
                    Ok(n) => {
                        for &b in &buf[..n] {
                            seen.push(b);
                            if b == b'\r'
                                && let Some(Some(reply)) = script.next()
                            {
                                write_all(&mut port, reply).expect("adapter reply");
                            }
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(_) => break,
                }
                while let Ok(bytes) = raw_rx.try_recv() {
                    write_all(&mut port, &bytes).expect("adapter raw write");
                }
            }
            (seen, port)
        });
        ScriptedAdapter { stop, raw, join }
    }

    fn finish(self) -> (Vec<u8>, TTYPort) {
        self.stop.store(true, Ordering::Relaxed);
        self.join.join().expect("adapter thread")
    }
}

fn recv_frame(io: &mut SlcanIo) -> CanFrame {
    io.recv(Duration::from_secs(2))
        .expect("recv")
        .expect("a frame within 2 s")
        .frame
}

#[test]
fn open_sequence_is_answered_and_frames_flow_both_ways() {
    let (master, slave) = pty_pair();
    let dev = DeviceThread::spawn(slave, SlcanDevice::new());
    // A second handle on the master keeps the pty up after `io` is dropped, so the `C\r`
    // that Drop writes is not discarded by the hang-up of the last master close.
    let _keep = master.try_clone_native().expect("clone master");
    let cfg = SlcanConfig {
        bitrate: Bitrate::K500,
        timestamps: true,
    };
    let t0 = Instant::now();
    let mut io = SlcanIo::from_port(Box::new(master), cfg).expect("open sequence");
    // Every command is answered at once, so no 100 ms reply wait runs out (4 would be 400 ms).
    assert!(
        t0.elapsed() < Duration::from_millis(300),
        "open took {:?}",
        t0.elapsed()
    );
    assert_eq!(dev.next_event(), DeviceEvent::BitrateSet(Bitrate::K500));
    assert_eq!(dev.next_event(), DeviceEvent::TimestampsSet(true));
    assert_eq!(dev.next_event(), DeviceEvent::Opened);
    let c = io.counters();
    assert_eq!(
        (c.acks, c.nacks, c.garbage_bytes),
        (4, 0, 0),
        "C, S6, Z1, O each got \\r"
    );
    assert!(io.config().timestamps);

    let frames = test_frames(200);
    for f in &frames {
        io.send(f).expect("send");
    }
    for f in &frames {
        assert_eq!(
            dev.next_event(),
            DeviceEvent::Frame(*f),
            "host → device bit-exact"
        );
    }

    for f in &frames {
        dev.to_host.send(*f).expect("device thread alive");
    }
    for f in &frames {
        let rx = io
            .recv(Duration::from_secs(2))
            .expect("recv")
            .expect("frame within 2 s");
        assert_eq!(rx.frame, *f, "device → host bit-exact");
        assert!(rx.timestamp.is_some());
    }
    let c = io.counters();
    assert_eq!(c.frames_tx, 200);
    assert_eq!(c.frames_rx, 200);
    // 4 open-sequence replies + one `z\r` per transmitted frame, all consumed by recv.
    assert_eq!(c.acks, 204);
    assert_eq!((c.nacks, c.garbage_bytes, c.ignored_lines), (0, 0, 0));
    // The device stamps frame k with 2k ms (see DeviceThread): the last is 400 = 0x190.
    assert_eq!(c.last_adapter_timestamp_ms, Some(400));
    assert_eq!(io.recv(Duration::from_millis(20)).expect("recv"), None);

    drop(io); // writes C\r
    assert_eq!(dev.next_event(), DeviceEvent::Closed);
    let (device, _port) = dev.finish();
    let dc = device.counters();
    assert_eq!(
        (
            dc.frames_from_host,
            dc.frames_to_host,
            dc.errors,
            dc.garbage_bytes
        ),
        (200, 200, 0, 0)
    );
}

#[test]
fn adapter_that_never_acks() {
    let (master, slave) = pty_pair();
    let adapter = ScriptedAdapter::spawn(slave, vec![], Duration::ZERO);
    let _keep = master.try_clone_native().expect("clone master"); // see the first test
    let t0 = Instant::now();
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let took = t0.elapsed();
    // Three silent 100 ms waits (C, S8, O), none required to succeed.
    assert!(took >= Duration::from_millis(290), "open took {took:?}");
    assert!(took < Duration::from_millis(1500), "open took {took:?}");

    adapter
        .raw
        .send(b"t0203AABBCC\r".to_vec())
        .expect("adapter alive");
    assert_eq!(
        recv_frame(&mut io),
        CanFrame::new(0x020, &[0xAA, 0xBB, 0xCC]).expect("valid")
    );
    io.send(&CanFrame::new(0x010, &[1, 2]).expect("valid"))
        .expect("send");
    std::thread::sleep(Duration::from_millis(50));
    drop(io);
    std::thread::sleep(Duration::from_millis(50));
    let (seen, _port) = adapter.finish();
    assert_eq!(String::from_utf8_lossy(&seen), "C\rS8\rO\rt01020102\rC\r");
}

#[test]
fn bel_to_open_gets_one_retry_after_close() {
    let (master, slave) = pty_pair();
    let bel: &'static [u8] = b"\x07";
    let ok: &'static [u8] = b"\r";
    let script = vec![Some(ok), Some(ok), Some(bel), Some(ok), Some(ok)];
    let adapter = ScriptedAdapter::spawn(slave, script, Duration::ZERO);
    let _keep = master.try_clone_native().expect("clone master"); // see the first test
    let io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open on retry");
    let c = io.counters();
    assert_eq!((c.acks, c.nacks), (4, 1));
    drop(io);
    std::thread::sleep(Duration::from_millis(50));
    let (seen, _port) = adapter.finish();
    assert_eq!(String::from_utf8_lossy(&seen), "C\rS8\rO\rC\rO\rC\r");
}

#[test]
fn bel_to_open_twice_is_an_error() {
    let (master, slave) = pty_pair();
    let bel: &'static [u8] = b"\x07";
    let ok: &'static [u8] = b"\r";
    let script = vec![Some(ok), Some(ok), Some(bel), Some(ok), Some(bel)];
    let adapter = ScriptedAdapter::spawn(slave, script, Duration::ZERO);
    let err = SlcanIo::from_port(Box::new(master), SlcanConfig::default())
        .expect_err("adapter refuses O twice");
    assert_eq!(err.kind(), ErrorKind::Other);
    assert!(err.to_string().contains("refused to open"), "{err}");
    adapter.finish();
}

#[test]
fn garbage_and_peer_commands_are_counted_and_skipped() {
    let (master, slave) = pty_pair();
    let ok: &'static [u8] = b"\r";
    let adapter = ScriptedAdapter::spawn(slave, vec![Some(ok); 3], Duration::ZERO);
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let mut raw = b"garbage!\rt1232AABB\r".to_vec(); // 9 garbage bytes
    raw.extend_from_slice(&[b'X'; 40]); // over-long line: 41 garbage bytes with its \r
    raw.extend_from_slice(b"\r");
    // A peer that is itself a host (python-can's open sequence), a version reply and a
    // remote frame: 5 ignored lines; one empty line (ack) and one BEL. The extended frame is
    // other bus traffic: handed out (a recorder logs every frame), counted as extended.
    raw.extend_from_slice(b"C\rS8\r\rO\rV1013\rT123456781FF\rr1230\r\x07t7ff0\r");
    adapter.raw.send(raw).expect("adapter alive");
    assert_eq!(
        recv_frame(&mut io),
        CanFrame::new(0x123, &[0xAA, 0xBB]).expect("valid")
    );
    assert_eq!(
        recv_frame(&mut io),
        CanFrame::new_extended(0x1234_5678, &[0xFF]).expect("valid")
    );
    assert_eq!(
        recv_frame(&mut io),
        CanFrame::new(0x7FF, &[]).expect("valid")
    );
    let c = io.counters();
    assert_eq!(c.garbage_bytes, 50);
    assert_eq!(c.ignored_lines, 5);
    assert_eq!(c.acks, 3 + 1);
    assert_eq!(c.nacks, 1);
    assert_eq!((c.frames_rx, c.extended_rx), (3, 1));
    drop(io);
    adapter.finish();
}

#[test]
fn writes_complete_when_the_adapter_stalls() {
    // 5000 lines of 22 bytes (110 kB) overflow the pty buffer while the adapter sleeps
    // (500 ms from spawn, the open sequence takes 300 of them), so `send` sees short and
    // blocked writes and must finish each line.
    let (master, slave) = pty_pair();
    let adapter = ScriptedAdapter::spawn(slave, vec![], Duration::from_millis(500));
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let frames: Vec<CanFrame> = (0..5000u32)
        .map(|i| CanFrame::new((i % 0x800) as u16, &i.to_le_bytes().repeat(2)).expect("valid"))
        .collect();
    let mut expected = b"C\rS8\rO\r".to_vec();
    let t0 = Instant::now();
    for f in &frames {
        io.send(f).expect("send completes within WRITE_TIMEOUT");
        hal::slcan::format_frame(f, None, &mut expected);
    }
    let stalled = t0.elapsed();
    eprintln!("5000 sends took {stalled:?}");
    assert!(
        stalled >= Duration::from_millis(100),
        "writes never blocked ({stalled:?})"
    );
    std::thread::sleep(Duration::from_millis(100));
    let (seen, _port) = adapter.finish();
    assert_eq!(seen.len(), expected.len());
    assert!(seen == expected, "bytes lost or reordered");
    drop(io);
}

#[test]
fn disconnect_is_detected_when_the_adapter_end_closes() {
    // Host on the master, adapter (device) on the slave; the adapter's end is dropped.
    let (master, slave) = pty_pair();
    let dev = DeviceThread::spawn(slave, SlcanDevice::new());
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let (_device, port) = dev.finish();
    drop(port);
    let t0 = Instant::now();
    let err = io
        .recv(Duration::from_secs(2))
        .expect_err("adapter end closed");
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
    assert!(
        t0.elapsed() < Duration::from_millis(500),
        "took {:?}",
        t0.elapsed()
    );
    // And it stays an error, not a silent timeout.
    let again = io.recv(Duration::from_millis(50)).expect_err("still gone");
    assert_eq!(again.kind(), ErrorKind::Disconnected);
}

#[test]
fn disconnect_is_detected_when_the_master_closes() {
    // Host on the slave (like `slcan:/dev/pts/N` against the emulator), emulator end dropped.
    let (master, slave) = pty_pair();
    let dev = DeviceThread::spawn(master, SlcanDevice::new());
    let mut io = SlcanIo::from_port(Box::new(slave), SlcanConfig::default()).expect("open");
    let (_device, port) = dev.finish();
    drop(port);
    let err = io.recv(Duration::from_secs(2)).expect_err("master closed");
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
}

#[test]
fn open_fails_cleanly_for_a_missing_port() {
    let err = SlcanIo::open(
        "/dev/does-not-exist-eodtune",
        115_200,
        SlcanConfig::default(),
    )
    .expect_err("no such port");
    assert_eq!(err.kind(), ErrorKind::Io);
    assert!(
        err.to_string().contains("/dev/does-not-exist-eodtune"),
        "{err}"
    );
}

#[test]
fn send_to_a_vanished_adapter_is_disconnected() {
    let (master, slave) = pty_pair();
    let adapter = ScriptedAdapter::spawn(slave, vec![], Duration::ZERO);
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let (_, port) = adapter.finish();
    drop(port);
    let f = CanFrame::new(0x010, &[0; 8]).expect("valid");
    // The first write may still be buffered by the kernel; within a few it must fail.
    let err = (0..100)
        .find_map(|_| io.send(&f).err())
        .expect("writes to a closed pty fail");
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
}

#[test]
fn frames_streamed_right_after_open_are_kept() {
    // A silent adapter that starts streaming as soon as it sees `O` (no `\r` first): the
    // first frame ends the wait for O's reply and is returned by the first recv.
    let (master, slave) = pty_pair();
    let stream: &'static [u8] = b"t0202ABCD\rxx\rt0200\r";
    let adapter = ScriptedAdapter::spawn(slave, vec![None, None, Some(stream)], Duration::ZERO);
    let t0 = Instant::now();
    let mut io = SlcanIo::from_port(Box::new(master), SlcanConfig::default()).expect("open");
    let took = t0.elapsed();
    // Two silent 100 ms waits (C, S8); O's wait ends at the frame.
    assert!(took < Duration::from_millis(290), "open took {took:?}");
    assert_eq!(
        recv_frame(&mut io),
        CanFrame::new(0x020, &[0xAB, 0xCD]).expect("valid")
    );
    assert_eq!(
        recv_frame(&mut io),
        CanFrame::new(0x020, &[]).expect("valid")
    );
    let c = io.counters();
    assert_eq!((c.frames_rx, c.garbage_bytes, c.acks), (2, 3, 0), "{c:?}");
    drop(io);
    adapter.finish();
}

#[test]
fn open_by_path_and_reconnect() {
    // `slcan:/dev/pts/N` against an emulator that holds the master (and, as TTYPort::pair
    // leaves it, one slave handle, so a client's close is no hang-up): a client can open
    // the path, close, and open it again.
    let (master, slave) = pty_pair();
    let path = slave.name().expect("slave pty path");
    let dev = DeviceThread::spawn(master, SlcanDevice::new());
    for round in 0..2u8 {
        let mut io = SlcanIo::open(&path, hal::slcan::DEFAULT_TTY_BAUD, SlcanConfig::default())
            .expect("open by path");
        assert_eq!(io.port_name().as_deref(), Some(path.as_str()));
        assert_eq!(
            dev.next_event(),
            DeviceEvent::BitrateSet(Bitrate::M1),
            "round {round}"
        );
        assert_eq!(dev.next_event(), DeviceEvent::Opened, "round {round}");
        let f = CanFrame::new(0x011, &[round; 8]).expect("valid");
        io.send(&f).expect("send");
        assert_eq!(dev.next_event(), DeviceEvent::Frame(f));
        dev.to_host.send(f).expect("device alive");
        assert_eq!(recv_frame(&mut io), f);
        drop(io);
        assert_eq!(dev.next_event(), DeviceEvent::Closed, "round {round}");
    }
    drop(slave);
    dev.finish();
}
