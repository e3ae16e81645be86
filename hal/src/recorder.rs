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
//! `canplayer`, python-can's `CanutilsLogReader` and `cantools decode`. Extended (29-bit)
//! frames are logged with their 8-digit ID (`(…) can0 18FF0001#0102`).
//!
//! **Timestamps never go backwards** ([`LogClock`]):
//! * `Monotonic` (every real interface): a monotonic clock anchored to the wall time at the
//!   recorder's start. A sent frame carries the time `send` was called; a received frame the
//!   time `recv` returned, minus the age of the backend's own receive stamp when it has one
//!   (SocketCAN kernel time, the SLCAN read time), so the kernel's precision is kept. A stamp
//!   that would still fall before the previous line is raised to it (counted in
//!   [`RecorderStats::clamped_stamps`]): the wall clock being stepped (NTP) cannot reorder the
//!   log.
//! * `Plant` (the in-process emulator, whose [`FrameIo::plant_time`] is the node's tick ×
//!   1/512 s): every line is the wall time at the start plus the plant time, so 8.4 s of
//!   plant time span 8.4 s in the log and a replay runs at the plant's rate, however fast the
//!   emulation ran.
//!
//! On a wall clock the control path only does a `try_send` of a small `Copy` entry: when the
//! channel is full (the disk stalls) the line is dropped and [`Recorder::dropped_lines`]
//! counts it. On a plant-time clock (the in-process emulator, where no deadline is real) it
//! waits for room instead, up to [`VIRTUAL_CLOCK_WAIT`], so a loaded machine loses nothing. The writer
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
use crate::time::Timestamp;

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
    clamped: AtomicU64,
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

/// Which clock a recorder stamps its lines with (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogClock {
    /// Wall time at the start plus a monotonic clock: real interfaces.
    Monotonic,
    /// Wall time at the start plus the backend's plant time: the in-process emulator.
    Plant,
}

impl LogClock {
    /// `"monotonic"` or `"plant"`, as reported by `eodtune record`.
    pub fn name(self) -> &'static str {
        match self {
            LogClock::Monotonic => "monotonic",
            LogClock::Plant => "plant",
        }
    }
}

/// The stamping clock: never goes backwards.
#[derive(Debug)]
struct Stamper {
    wall0: SystemTime,
    mono0: Instant,
    last: SystemTime,
    clamped: u64,
}

impl Stamper {
    fn new() -> Stamper {
        // Anchor the monotonic clock at the middle of the wall-clock reading.
        let before = Instant::now();
        let wall0 = SystemTime::now();
        let after = Instant::now();
        Stamper {
            wall0,
            mono0: before + (after - before) / 2,
            last: wall0,
            clamped: 0,
        }
    }

    /// The time of a frame now: plant time if the backend has one, else the monotonic clock
    /// less the age of the backend's receive stamp.
    fn stamp(&mut self, plant: Option<Duration>, backend: Option<Timestamp>) -> SystemTime {
        let t = match plant {
            Some(p) => self.wall0 + p,
            None => {
                let now = self.wall0 + self.mono0.elapsed();
                // The backend stamped the frame `age` ago (on the wall clock, whose steps do
                // not matter over this short span; a stamp from the future counts as now).
                let age = backend
                    .and_then(|ts| Timestamp::now().checked_duration_since(ts))
                    .unwrap_or_default()
                    .min(Duration::from_secs(1));
                now.checked_sub(age).unwrap_or(now)
            }
        };
        if t < self.last {
            self.clamped += 1;
            return self.last;
        }
        self.last = t;
        t
    }
}

/// Counters of a recorder, also returned by [`Recorder::finish`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecorderStats {
    /// Lines flushed to the output (the count lags the traffic by at most
    /// [`FLUSH_INTERVAL`]).
    pub lines_written: u64,
    /// Lines lost because the channel was full or the output failed.
    pub dropped_lines: u64,
    /// Lines whose stamp was raised to the previous line's so the log never goes backwards
    /// (a backend stamp older than the line before it).
    pub clamped_stamps: u64,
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
            clamped_stamps: self.shared.clamped.load(Ordering::Relaxed),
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

/// How long a recorder on a virtual (plant-time) clock waits for room in its queue before it
/// drops a line: only a writer that is stuck (a dead disk) makes it drop there.
pub const VIRTUAL_CLOCK_WAIT: Duration = Duration::from_secs(2);

/// The writer side: owns the only `Sender`; dropping it drains, flushes and joins the writer.
#[derive(Debug)]
struct Core {
    handle: RecorderHandle,
    tx: Option<Sender<Entry>>,
    writer: Option<JoinHandle<()>>,
    stamper: Stamper,
}

impl Core {
    /// Queue one line. `virtual_clock`: the backend runs on plant time (the in-process
    /// emulator in lockstep), where nothing waits on the wall clock, so a full queue is waited
    /// out (up to [`VIRTUAL_CLOCK_WAIT`]) instead of dropping the line.
    fn log(&mut self, time: SystemTime, frame: CanFrame, virtual_clock: bool) {
        let shared = &self.handle.shared;
        shared
            .clamped
            .store(self.stamper.clamped, Ordering::Relaxed);
        if shared.abort.load(Ordering::Relaxed) {
            return;
        }
        let Some(tx) = &self.tx else { return };
        let sent = if virtual_clock {
            tx.send_timeout(Entry { time, frame }, VIRTUAL_CLOCK_WAIT)
                .is_ok()
        } else {
            match tx.try_send(Entry { time, frame }) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            }
        };
        if !sent {
            shared.dropped.fetch_add(1, Ordering::Relaxed);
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
            stamper: Stamper::new(),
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

    /// The clock the lines are stamped with: [`LogClock::Plant`] when the backend has a plant
    /// time (the in-process emulator), else [`LogClock::Monotonic`].
    pub fn clock(&self) -> LogClock {
        if self.inner.plant_time().is_some() {
            LogClock::Plant
        } else {
            LogClock::Monotonic
        }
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
        // Stamped before the call: a command answering plant tick n is sent at tick n (the
        // emulator may advance inside `send`).
        let time = self.core.stamper.stamp(self.inner.plant_time(), None);
        self.inner.send(frame)?;
        let virtual_clock = self.inner.plant_time().is_some();
        self.core.log(time, *frame, virtual_clock);
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let rx = self.inner.recv(timeout)?;
        if let Some(rx) = &rx {
            let time = self
                .core
                .stamper
                .stamp(self.inner.plant_time(), rx.timestamp);
            let virtual_clock = self.inner.plant_time().is_some();
            self.core.log(time, rx.frame, virtual_clock);
        }
        Ok(rx)
    }

    fn plant_time(&self) -> Option<Duration> {
        self.inner.plant_time()
    }

    fn virtual_time(&self) -> bool {
        self.inner.virtual_time()
    }
}

/// Append one candump log line, without the newline, to `out`: `(sec.usec) iface ID#DATA`
/// (ID as 3 upper-case hex digits, 8 for an extended frame; data as upper-case hex). Times
/// before 1970 print as 0.
pub fn format_line(out: &mut String, time: SystemTime, iface: &str, frame: &CanFrame) {
    use std::fmt::Write as _;
    let since = time.duration_since(UNIX_EPOCH).unwrap_or_default();
    let (sec, usec) = (since.as_secs(), since.subsec_micros());
    // Writing to a String cannot fail.
    if frame.is_extended() {
        let _ = write!(out, "({sec}.{usec:06}) {iface} {:08X}#", frame.raw_id());
    } else {
        let _ = write!(out, "({sec}.{usec:06}) {iface} {:03X}#", frame.raw_id());
    }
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

/// The sensor frames' tick counters of one axis, as [`TickAudit`] counted them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AxisTicks {
    /// Sensor frames seen.
    pub frames: u64,
    /// Ticks skipped between the first and the latest frame and not (yet) seen.
    pub missing: u64,
    /// Frames with a tick seen before (a lockstep re-send, a duplicated frame).
    pub duplicated: u64,
    /// Frames that arrived after a later tick (each was counted missing, then found).
    pub out_of_order: u64,
    /// The most ticks missing in one gap (before any late frame filled it).
    pub longest_gap: u64,
    /// Discontinuities: the counter went back by more than [`REORDER_WINDOW_TICKS`] (a node
    /// restart) or jumped ahead further than the time since the last frame explains. Ticks
    /// across one are neither missing nor duplicated.
    pub restarts: u64,
}

/// A frame up to this many ticks behind the newest one is late (out of order or a
/// duplicate); further back is a restart of the node's counter.
pub const REORDER_WINDOW_TICKS: u64 = 64;

#[derive(Debug, Clone, Copy, Default)]
struct AxisAudit {
    counts: AxisTicks,
    /// The newest tick, its arrival, and which of the 128 ticks up to it were seen (bit i:
    /// tick `head − i`).
    head: Option<(u16, Duration)>,
    seen: u128,
    /// Ticks from the first frame (or the last restart) to `head`.
    span: u64,
}

impl AxisAudit {
    fn on_tick(&mut self, tick: u16, at: Duration) {
        self.counts.frames += 1;
        let Some((head, head_at)) = self.head else {
            self.head = Some((tick, at));
            self.seen = 1;
            return;
        };
        let d = tick.wrapping_sub(head) as i16;
        if d == 0 {
            self.counts.duplicated += 1;
        } else if d > 0 {
            let ahead = d as u64;
            // A gap the time since the last frame explains (with room), or a short one, is
            // missing ticks; anything further is a jump of the node's counter.
            let elapsed_ticks = at.saturating_sub(head_at).as_secs_f64() * crate::FS_HZ;
            if ahead <= REORDER_WINDOW_TICKS || (ahead as f64) <= 1.25 * elapsed_ticks + 64.0 {
                self.counts.missing += ahead - 1;
                self.counts.longest_gap = self.counts.longest_gap.max(ahead - 1);
                self.seen = if ahead >= 128 { 0 } else { self.seen << ahead };
                self.seen |= 1;
                self.span += ahead;
            } else {
                self.restart();
            }
            self.head = Some((tick, at));
        } else {
            let back = u64::from(d.unsigned_abs());
            if back <= REORDER_WINDOW_TICKS {
                let bit = 1u128 << back;
                if self.seen & bit != 0 {
                    self.counts.duplicated += 1;
                } else {
                    self.seen |= bit;
                    self.counts.out_of_order += 1;
                    if back <= self.span {
                        self.counts.missing = self.counts.missing.saturating_sub(1);
                    }
                }
            } else {
                self.restart();
                self.head = Some((tick, at));
            }
        }
    }

    fn restart(&mut self) {
        self.counts.restarts += 1;
        self.seen = 1;
        self.span = 0;
    }
}

/// Counts missing, duplicated and out-of-order ticks per axis from the `SENS_AZ`/`SENS_EL`
/// tick signal (u16, wrapping), and restarts of the node's counter separately. It sees the
/// frames as they arrive, so it counts what the *link* lost — distinct from
/// [`RecorderStats::dropped_lines`], lines the recorder itself could not write.
///
/// A forward step of `n` ticks counts `n − 1` missing when `n ≤ 64` or when the arrival times
/// explain it (`n ≤ 1.25 × elapsed × 512 Hz + 64`); a later frame within 64 ticks of the
/// newest is out of order (and no longer missing) or a duplicate; anything else is a restart.
/// Over a log without restarts, `missing` is exactly (last − first + 1) − distinct ticks.
#[derive(Debug, Clone, Default)]
pub struct TickAudit {
    axes: [AxisAudit; 2],
    extended: u64,
    other: u64,
}

impl TickAudit {
    pub fn new() -> TickAudit {
        TickAudit::default()
    }

    /// Look at one frame that arrived `at` (any clock that does not go backwards: monotonic
    /// since the start, or plant time). Non-sensor frames are only counted.
    pub fn on_frame(&mut self, frame: &CanFrame, at: Duration) {
        if frame.is_extended() {
            self.extended += 1;
            return;
        }
        match crate::protocol::decode(frame) {
            Ok(crate::protocol::Message::Sensor(s)) => self.on_tick(s.axis, s.tick, at),
            _ => self.other += 1,
        }
    }

    /// One sensor frame of `axis` with tick field `tick`.
    pub fn on_tick(&mut self, axis: crate::Axis, tick: u16, at: Duration) {
        self.axes[axis.index()].on_tick(tick, at);
    }

    /// The counts of one axis.
    pub fn axis(&self, axis: crate::Axis) -> AxisTicks {
        self.axes[axis.index()].counts
    }

    /// Extended-ID frames seen.
    pub fn extended_frames(&self) -> u64 {
        self.extended
    }

    /// Standard frames that were not sensor frames (commands, status, stats, unknown).
    pub fn other_frames(&self) -> u64 {
        self.other
    }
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
        s.clear();
        format_line(
            &mut s,
            UNIX_EPOCH,
            "vcan0",
            &CanFrame::new_extended(0x18FF_0001, &[1, 2]).unwrap(),
        );
        assert_eq!(s, "(0.000000) vcan0 18FF0001#0102");
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn tick_audit_counts_gaps_duplicates_reordering_wrap_and_restarts() {
        use crate::Axis;
        let mut a = TickAudit::new();
        // 65533, 65534, (65535 missing), 0, 1, 1 (dup), 3, 2 (late): wraps through u16.
        for (i, t) in [65533u16, 65534, 0, 1, 1, 3, 2].into_iter().enumerate() {
            a.on_tick(Axis::Az, t, ms(2 * i as u64));
        }
        let az = a.axis(Axis::Az);
        assert_eq!(
            (
                az.frames,
                az.missing,
                az.duplicated,
                az.out_of_order,
                az.restarts
            ),
            (7, 1, 1, 1, 0),
            "{az:?}"
        );
        // A late duplicate of a tick already seen is a duplicate, not out of order.
        a.on_tick(Axis::Az, 2, ms(20));
        assert_eq!(a.axis(Axis::Az).duplicated, 2);
        // Back to 0 after 40000: a restart, not 25535 missing ticks.
        let mut r = TickAudit::new();
        r.on_tick(Axis::El, 40_000, ms(0));
        r.on_tick(Axis::El, 40_001, ms(2));
        r.on_tick(Axis::El, 0, ms(4));
        r.on_tick(Axis::El, 2, ms(8));
        let el = r.axis(Axis::El);
        assert_eq!((el.missing, el.restarts), (1, 1), "{el:?}");
        // A 1000-tick gap over 2 s of silence is missing ticks; the same jump 2 ms later is
        // a jump of the counter.
        let mut g = TickAudit::new();
        g.on_tick(Axis::Az, 10, ms(0));
        g.on_tick(Axis::Az, 1010, ms(2000));
        g.on_tick(Axis::Az, 5000, ms(2002));
        let az = g.axis(Axis::Az);
        assert_eq!((az.missing, az.restarts), (999, 1), "{az:?}");
    }

    #[test]
    fn tick_audit_missing_equals_span_minus_distinct_ticks() {
        use crate::Axis;
        // A deterministic pattern of loss, duplication and swaps over a wrap.
        let mut ticks: Vec<u16> = Vec::new();
        let mut x = 12345u64;
        for n in 0..5000u32 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let t = 63000u16.wrapping_add(n as u16);
            match x >> 60 {
                0 => {}                    // lost
                1 => ticks.extend([t, t]), // duplicated
                _ => ticks.push(t),
            }
            if x >> 58 == 8 && ticks.len() >= 2 {
                let k = ticks.len();
                ticks.swap(k - 1, k - 2); // reordered
            }
        }
        let mut a = TickAudit::new();
        for (i, &t) in ticks.iter().enumerate() {
            a.on_tick(Axis::Az, t, ms(2 * i as u64));
        }
        let unwrapped: std::collections::BTreeSet<u64> = ticks
            .iter()
            .map(|&t| (u64::from(t) + 65536 - 63000) % 65536)
            .collect();
        let span = unwrapped.last().unwrap() - unwrapped.first().unwrap() + 1;
        let az = a.axis(Axis::Az);
        assert_eq!(az.missing, span - unwrapped.len() as u64, "{az:?}");
        assert_eq!(az.frames, ticks.len() as u64);
        assert_eq!(az.restarts, 0);
    }

    #[test]
    fn stamps_never_go_backwards_and_plant_time_is_used_as_is() {
        let mut st = Stamper::new();
        let a = st.stamp(None, None);
        // A backend stamp 10 s old (the wall clock was stepped back): clamped, not earlier.
        let b = st.stamp(None, Timestamp::now().checked_sub(Duration::from_secs(10)));
        assert!(b >= a);
        let c = st.stamp(None, None);
        assert!(c >= b);
        let mut p = Stamper::new();
        let t0 = p.stamp(Some(Duration::ZERO), None);
        let t1 = p.stamp(Some(Duration::from_nanos(1_953_125 * 4300)), None);
        let span = t1.duration_since(t0).unwrap().as_secs_f64();
        assert!((span - 4300.0 / 512.0).abs() < 1e-9, "{span}");
    }
}
