//! Raw-I/O recorder: a [`FrameIo`] decorator that logs every frame, both directions, in
//! candump log format.
//!
//! ```text
//!   caller ──send/recv──▶ Recorder ──send/recv──▶ inner backend
//!                            │ try_send(entry)      (never blocks)
//!                            ▼
//!                  bounded crossbeam channel ──▶ writer thread ──▶ BufWriter ──▶ file
//!                                                 (formats, flushes ≤ every 100 ms)
//! ```
//!
//! One line per frame, `(sec.usec) iface ID#DATA`, e.g.
//! `(1765630000.123456) can0 010#0102030405060708` — the format of `candump -L`, read by
//! `canplayer`, python-can's `CanutilsLogReader` and `cantools decode`. Received frames carry
//! the inner backend's receive timestamp when it has one (SocketCAN kernel time), else the time
//! `recv` returned; sent frames carry the time `send` was called.
//!
//! The control path only does a `try_send` of a small `Copy` entry: when the channel is full
//! (the disk stalls) the line is dropped and [`Recorder::dropped_lines`] counts it. The writer
//! flushes at least every [`FLUSH_INTERVAL`], when the recorder is dropped or
//! [`finish`](Recorder::finish)ed (after writing every pending line), and on
//! [`RecorderHandle::abort_flush`] (the Ctrl-C path).

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};

use crate::error::HalError;
use crate::frame::CanFrame;
use crate::io::{FrameIo, RxFrame};

/// A logged line reaches the output at most this long after it was logged (the guarantee).
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(100);

/// The writer flushes once its oldest buffered line is this old: half the guarantee, so a
/// late wake-up of the writer thread still meets [`FLUSH_INTERVAL`].
const FLUSH_AFTER: Duration = Duration::from_millis(50);

/// Default channel capacity: 8192 lines ≈ 4 s of the protocol's full traffic
/// (2 × 512 Hz sensor + 2 × 512 Hz command frames).
pub const DEFAULT_CAPACITY: usize = 8192;

#[derive(Debug, Default)]
struct Shared {
    dropped: AtomicU64,
    written: AtomicU64,
    /// Set by `abort_flush`: stop logging, write what is queued, flush, stop.
    abort: AtomicBool,
    /// Set by the writer once it has flushed for the last time.
    done: Mutex<bool>,
    done_cv: Condvar,
    /// First output error, if any (later lines are counted as dropped).
    error: Mutex<Option<String>>,
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    time: SystemTime,
    frame: CanFrame,
}

/// Counters of a recorder, also returned by [`Recorder::finish`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecorderStats {
    /// Lines flushed to the output (the count lags the traffic by at most
    /// [`FLUSH_INTERVAL`]).
    pub lines_written: u64,
    /// Lines lost because the channel was full or the output failed.
    pub dropped_lines: u64,
}

/// A cloneable, `Send` handle on a recorder's counters and its abort path, for a Ctrl-C
/// handler or a monitoring thread. It does not keep the writer alive.
#[derive(Debug, Clone)]
pub struct RecorderHandle {
    shared: Arc<Shared>,
}

impl RecorderHandle {
    /// Lines flushed to the output so far.
    pub fn lines_written(&self) -> u64 {
        self.shared.written.load(Ordering::Relaxed)
    }

    /// Lines lost so far (channel full, or output failed).
    pub fn dropped_lines(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// The counters now.
    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            lines_written: self.lines_written(),
            dropped_lines: self.dropped_lines(),
        }
    }

    /// The Ctrl-C path: stop logging, have the writer write the lines already queued and
    /// flush, and wait up to `timeout` (the writer notices within [`FLUSH_INTERVAL`]).
    /// Returns `true` once the log is flushed. Frames passing through the recorder afterwards
    /// still reach the backend but are neither logged nor counted as dropped.
    pub fn abort_flush(&self, timeout: Duration) -> bool {
        self.shared.abort.store(true, Ordering::SeqCst);
        let deadline = Instant::now() + timeout;
        let Ok(mut done) = self.shared.done.lock() else {
            return false;
        };
        while !*done {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            match self.shared.done_cv.wait_timeout(done, left) {
                Ok((guard, _)) => done = guard,
                Err(_) => return false,
            }
        }
        true
    }

    fn error(&self) -> Option<String> {
        self.shared.error.lock().ok().and_then(|e| e.clone())
    }
}

/// The writer side: owns the only `Sender`; dropping it drains, flushes and joins the writer.
#[derive(Debug)]
struct Core {
    handle: RecorderHandle,
    tx: Option<Sender<Entry>>,
    writer: Option<JoinHandle<()>>,
}

impl Core {
    fn log(&self, time: SystemTime, frame: CanFrame) {
        let shared = &self.handle.shared;
        if shared.abort.load(Ordering::Relaxed) {
            return;
        }
        let Some(tx) = &self.tx else { return };
        match tx.try_send(Entry { time, frame }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                shared.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn close(&mut self) {
        // Dropping the only sender lets the writer drain the queue, flush and return.
        self.tx = None;
        if let Some(writer) = self.writer.take()
            && writer.join().is_err()
        {
            tracing::error!("the recorder's writer thread panicked");
        }
    }
}

impl Drop for Core {
    fn drop(&mut self) {
        self.close();
    }
}

/// A [`FrameIo`] decorator that logs every frame sent and received (see the module docs).
#[derive(Debug)]
pub struct Recorder<F: FrameIo> {
    inner: F,
    core: Core,
}

impl<F: FrameIo> Recorder<F> {
    /// Wrap `inner`, logging lines naming `iface` (e.g. `can0`, `vcan0`, `slcan0`) to `writer`
    /// through a channel of `capacity` lines (at least 1; [`DEFAULT_CAPACITY`] is a good
    /// choice).
    pub fn new(
        inner: F,
        iface: &str,
        writer: impl Write + Send + 'static,
        capacity: usize,
    ) -> Result<Self, HalError> {
        if iface.is_empty() || iface.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(HalError::InvalidInput(format!(
                "{iface:?} cannot name the interface in a candump log (empty or has spaces)"
            )));
        }
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        let shared = Arc::new(Shared::default());
        let iface = iface.to_owned();
        let thread_shared = Arc::clone(&shared);
        let writer = std::thread::Builder::new()
            .name(format!("recorder-{iface}"))
            .spawn(move || write_loop(rx, writer, &iface, &thread_shared))
            .map_err(|e| HalError::io("spawning the recorder's writer thread", e))?;
        let core = Core {
            handle: RecorderHandle { shared },
            tx: Some(tx),
            writer: Some(writer),
        };
        Ok(Recorder { inner, core })
    }

    /// Wrap `inner`, logging to a new file at `path` (truncated if it exists), with
    /// [`DEFAULT_CAPACITY`].
    pub fn create(inner: F, iface: &str, path: impl AsRef<Path>) -> Result<Self, HalError> {
        let path = path.as_ref();
        let file = File::create(path)
            .map_err(|e| HalError::io(format!("creating the log file {}", path.display()), e))?;
        Self::new(inner, iface, file, DEFAULT_CAPACITY)
    }

    /// Lines flushed to the output so far (lags the traffic by at most [`FLUSH_INTERVAL`]).
    pub fn lines_written(&self) -> u64 {
        self.core.handle.lines_written()
    }

    /// Lines lost so far because the channel was full (or the output failed).
    pub fn dropped_lines(&self) -> u64 {
        self.core.handle.dropped_lines()
    }

    /// A handle for another thread (Ctrl-C handler): counters and
    /// [`abort_flush`](RecorderHandle::abort_flush).
    pub fn handle(&self) -> RecorderHandle {
        self.core.handle.clone()
    }

    /// See [`RecorderHandle::abort_flush`].
    pub fn abort_flush(&self, timeout: Duration) -> bool {
        self.core.handle.abort_flush(timeout)
    }

    /// The wrapped backend.
    pub fn inner(&self) -> &F {
        &self.inner
    }

    /// The wrapped backend, mutably (frames moved through it directly are not logged).
    pub fn inner_mut(&mut self) -> &mut F {
        &mut self.inner
    }

    /// Write every pending line, flush, stop the writer, and return the backend with the
    /// final counters — or the output error if writing the log failed at some point.
    pub fn finish(self) -> Result<(F, RecorderStats), HalError> {
        let Recorder { inner, mut core } = self;
        core.close();
        if let Some(e) = core.handle.error() {
            return Err(HalError::Other(format!(
                "writing the candump log failed: {e}"
            )));
        }
        Ok((inner, core.handle.stats()))
    }
}

impl<F: FrameIo> FrameIo for Recorder<F> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        let time = SystemTime::now();
        self.inner.send(frame)?;
        self.core.log(time, *frame);
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let rx = self.inner.recv(timeout)?;
        if let Some(rx) = &rx {
            self.core
                .log(rx.timestamp.unwrap_or_else(SystemTime::now), rx.frame);
        }
        Ok(rx)
    }
}

/// Append one candump log line, without the newline, to `out`: `(sec.usec) iface ID#DATA`
/// (ID as 3 upper-case hex digits, data as upper-case hex). Times before 1970 print as 0.
pub fn format_line(out: &mut String, time: SystemTime, iface: &str, frame: &CanFrame) {
    use std::fmt::Write as _;
    let since = time.duration_since(UNIX_EPOCH).unwrap_or_default();
    let (sec, usec) = (since.as_secs(), since.subsec_micros());
    // Writing to a String cannot fail.
    let _ = write!(out, "({sec}.{usec:06}) {iface} {:03X}#", frame.id());
    for b in frame.data() {
        let _ = write!(out, "{b:02X}");
    }
}

fn write_loop(rx: Receiver<Entry>, writer: impl Write, iface: &str, shared: &Shared) {
    let mut out = BufWriter::with_capacity(64 * 1024, writer);
    let mut line = String::with_capacity(64);
    let mut failed = false;
    // Lines in the buffer since the last flush, and when the oldest of them was written.
    let mut pending = 0u64;
    let mut dirty_since: Option<Instant> = None;
    let flush = |out: &mut BufWriter<_>, pending: &mut u64, failed: &mut bool| {
        let n = std::mem::take(pending);
        if *failed {
            shared.dropped.fetch_add(n, Ordering::Relaxed);
            return;
        }
        match out.flush() {
            Ok(()) => {
                shared.written.fetch_add(n, Ordering::Relaxed);
            }
            Err(e) => {
                shared.dropped.fetch_add(n, Ordering::Relaxed);
                record_error(shared, e, failed);
            }
        }
    };
    loop {
        let entry = if shared.abort.load(Ordering::Relaxed) {
            match rx.try_recv() {
                Ok(e) => Some(e),
                Err(_) => break,
            }
        } else {
            let wait = dirty_since.map_or(FLUSH_AFTER, |t| FLUSH_AFTER.saturating_sub(t.elapsed()));
            match rx.recv_timeout(wait) {
                Ok(e) => Some(e),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => break,
            }
        };
        if let Some(Entry { time, frame }) = entry {
            if failed {
                shared.dropped.fetch_add(1, Ordering::Relaxed);
            } else {
                line.clear();
                format_line(&mut line, time, iface, &frame);
                line.push('\n');
                match out.write_all(line.as_bytes()) {
                    Ok(()) => {
                        pending += 1;
                        dirty_since.get_or_insert_with(Instant::now);
                    }
                    Err(e) => {
                        // The buffer spilled into a failing writer: everything in it is lost.
                        shared.dropped.fetch_add(pending + 1, Ordering::Relaxed);
                        pending = 0;
                        record_error(shared, e, &mut failed);
                    }
                }
            }
        }
        if dirty_since.is_some_and(|t| t.elapsed() >= FLUSH_AFTER) {
            dirty_since = None;
            flush(&mut out, &mut pending, &mut failed);
        }
    }
    flush(&mut out, &mut pending, &mut failed);
    if let Ok(mut done) = shared.done.lock() {
        *done = true;
    }
    shared.done_cv.notify_all();
}

fn record_error(shared: &Shared, e: io::Error, failed: &mut bool) {
    tracing::error!(error = %e, "writing the candump log failed; further lines are dropped");
    if let Ok(mut slot) = shared.error.lock() {
        slot.get_or_insert_with(|| e.to_string());
    }
    *failed = true;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_format_matches_candump_log() {
        // candump -L: "(1765630000.123456) can0 010#0102030405060708" (the brief's example).
        let t = UNIX_EPOCH + Duration::new(1_765_630_000, 123_456_789);
        let f = CanFrame::new(0x010, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let mut s = String::new();
        format_line(&mut s, t, "can0", &f);
        assert_eq!(s, "(1765630000.123456) can0 010#0102030405060708");
        s.clear();
        format_line(
            &mut s,
            UNIX_EPOCH,
            "vcan0",
            &CanFrame::new(0x7FF, &[0xAB]).unwrap(),
        );
        assert_eq!(s, "(0.000000) vcan0 7FF#AB");
        s.clear();
        format_line(
            &mut s,
            UNIX_EPOCH,
            "vcan0",
            &CanFrame::new(0x101, &[]).unwrap(),
        );
        assert_eq!(s, "(0.000000) vcan0 101#");
    }
}
