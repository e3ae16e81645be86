//! The emulator as a serial SLCAN adapter on a pseudo-terminal: the node sits behind an
//! [`SlcanDevice`] on the master end; a client opens the slave path like any USB-serial
//! CAN adapter (`slcan:/dev/pts/N`). We keep our own handle on the slave so a client can
//! disconnect and reconnect without the master seeing a hang-up.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use hal::slcan::{DeviceEvent, SlcanDevice};
use hal::{CanFrame, FrameIo, HalError, RxFrame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serialport::{SerialPort, TTYPort};

/// How long a write to the pty may block before the line is dropped (client not reading).
const WRITE_TIMEOUT: Duration = Duration::from_millis(20);
/// Unread bytes in the slave's input queue beyond which the client is taken as gone (killed
/// without closing the channel) and the backlog is discarded: ~70 ticks of sensor lines.
/// Without this the queue fills (Linux: 4 KiB) and every write blocks for `WRITE_TIMEOUT`.
const BACKLOG_LIMIT_BYTES: u32 = 3072;
/// The backlog is looked at once every this long, not on every write: the query (`TIOCINQ`)
/// takes the slave's termios lock for writing, which waits for the kernel worker that moves
/// bytes into the slave (a normal-priority thread that a loaded machine delays by
/// milliseconds), and while it waits the client's reads wait too. A client that stopped
/// reading is still noticed within this time.
const BACKLOG_CHECK_INTERVAL: Duration = Duration::from_millis(100);

/// The adapter side of an SLCAN pty, as a [`FrameIo`] for the serve loop.
pub struct SlcanPty {
    master: TTYPort,
    slave: TTYPort,
    path: String,
    device: SlcanDevice,
    rx: VecDeque<CanFrame>,
    out: Vec<u8>,
    buf: [u8; 1024],
    started: Instant,
    garbage_probability: f64,
    rng: ChaCha8Rng,
    garbage: Arc<AtomicU64>,
    dropped_lines: u64,
    backlog_discards: u64,
    next_backlog_check: Instant,
}

impl std::fmt::Debug for SlcanPty {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SlcanPty")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl SlcanPty {
    /// Create the pty pair. `garbage_probability` corrupts each byte sent to the client.
    pub fn open(garbage_probability: f64, seed: u64) -> Result<SlcanPty, HalError> {
        let (master, slave) = TTYPort::pair()
            .map_err(|e| HalError::io("creating a pseudo-terminal pair", e.into()))?;
        let path = slave
            .name()
            .ok_or_else(|| HalError::Other("the pseudo-terminal has no slave path".into()))?;
        Ok(SlcanPty {
            master,
            slave,
            path,
            device: SlcanDevice::new(),
            rx: VecDeque::with_capacity(64),
            out: Vec::with_capacity(256),
            buf: [0; 1024],
            started: Instant::now(),
            garbage_probability,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x9a7b_a6e0),
            garbage: Arc::new(AtomicU64::new(0)),
            dropped_lines: 0,
            backlog_discards: 0,
            next_backlog_check: Instant::now(),
        })
    }

    /// The path a client opens (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Bytes corrupted by fault injection plus garbage received from the client so far.
    pub fn garbage_counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.garbage)
    }

    /// Whether a client has opened the channel (`O`/`L`): bus frames reach it only then.
    pub fn client_open(&self) -> bool {
        self.device.is_open()
    }

    /// Lines dropped because the client was not reading.
    pub fn dropped_lines(&self) -> u64 {
        self.dropped_lines
    }

    fn write_out(&mut self) {
        if self.out.is_empty() {
            return;
        }
        let now = Instant::now();
        if now >= self.next_backlog_check {
            self.next_backlog_check = now + BACKLOG_CHECK_INTERVAL;
            if self
                .slave
                .bytes_to_read()
                .is_ok_and(|n| n > BACKLOG_LIMIT_BYTES)
            {
                self.discard_backlog();
            }
        }
        if self.master.set_timeout(WRITE_TIMEOUT).is_err() {
            self.out.clear();
            return;
        }
        if self.master.write_all(&self.out).is_err() {
            self.dropped_lines += 1;
            self.discard_backlog();
        }
        self.out.clear();
    }

    /// Nobody reads the slave: drop what is queued for it, so the stream does not block and
    /// the next client does not start on stale ticks.
    fn discard_backlog(&mut self) {
        if self.slave.clear(serialport::ClearBuffer::Input).is_ok() {
            self.backlog_discards += 1;
            tracing::debug!(path = %self.path, "SLCAN client not reading: backlog discarded");
        }
    }

    /// Times the unread backlog was discarded because no client was reading.
    pub fn backlog_discards(&self) -> u64 {
        self.backlog_discards
    }

    fn drain_device(&mut self) {
        let before = self.device.counters().garbage_bytes;
        self.device.poll_output(&mut self.out);
        self.write_out();
        while let Some(ev) = self.device.poll_event() {
            match ev {
                DeviceEvent::Frame(f) => self.rx.push_back(f),
                DeviceEvent::Opened => {
                    tracing::info!(path = %self.path, "SLCAN client opened the channel")
                }
                DeviceEvent::Closed => {
                    tracing::info!(path = %self.path, "SLCAN client closed the channel")
                }
                other => tracing::debug!(?other, "SLCAN device event"),
            }
        }
        let after = self.device.counters().garbage_bytes;
        if after > before {
            self.garbage.fetch_add(after - before, Ordering::Relaxed);
        }
    }
}

impl FrameIo for SlcanPty {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        let ms = (self.started.elapsed().as_millis() % 60_000) as u16;
        self.out.clear();
        if !self.device.encode_rx_frame(frame, Some(ms), &mut self.out) {
            return Ok(()); // channel closed: an adapter drops bus traffic
        }
        if self.garbage_probability > 0.0 {
            let mut corrupted = 0;
            for b in self.out.iter_mut() {
                if self.rng.random::<f64>() < self.garbage_probability {
                    *b = self.rng.random::<u8>();
                    corrupted += 1;
                }
            }
            self.garbage.fetch_add(corrupted, Ordering::Relaxed);
        }
        self.write_out();
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(frame) = self.rx.pop_front() {
                return Ok(Some(RxFrame {
                    frame,
                    timestamp: Some(hal::Timestamp::now()),
                }));
            }
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                return Ok(None);
            }
            self.master
                .set_timeout(remaining)
                .map_err(|e| HalError::io("setting the pty timeout", e.into()))?;
            match self.master.read(&mut self.buf) {
                Ok(0) => std::thread::sleep(remaining.min(Duration::from_millis(1))),
                Ok(n) => {
                    self.device.handle_bytes(&self.buf[..n]);
                    self.drain_device();
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    // EIO while no client holds the slave open: wait for one.
                    tracing::trace!(error = %e, "pty read");
                    std::thread::sleep(remaining.min(Duration::from_millis(1)));
                }
            }
        }
    }
}
