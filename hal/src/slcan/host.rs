//! The host side: [`SlcanIo`], a [`FrameIo`] over an SLCAN adapter on a serial port.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use serialport::SerialPort;

use super::codec::{Bitrate, LineParser, SlcanCommand, SlcanItem, format_frame};
use crate::error::HalError;
use crate::frame::CanFrame;
use crate::io::{FrameIo, RxFrame};
use crate::time::Timestamp;

/// The serial baud rate used when an interface string gives none (`slcan:/dev/ttyACM0`).
/// USB CDC adapters and ptys ignore it.
pub const DEFAULT_TTY_BAUD: u32 = 115_200;
/// How long the open sequence waits for a reply to each command. Replies are not required:
/// CANable/candleLight-slcan and CANtact firmware may send none.
pub const OPEN_REPLY_WAIT: Duration = Duration::from_millis(100);
/// How long [`SlcanIo::send`] keeps trying to write a line to an adapter that does not drain.
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(500);
/// While the port is gone, [`SlcanIo`] opened by path tries to reopen it at most this often.
pub const REOPEN_INTERVAL: Duration = Duration::from_millis(200);
/// How long `Drop` tries to write `C\r`.
const CLOSE_TIMEOUT: Duration = Duration::from_millis(20);

/// How to set up the adapter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SlcanConfig {
    /// CAN bit rate (`Sn`), default 1 Mbit/s (`S8`).
    pub bitrate: Bitrate,
    /// Ask the adapter for millisecond timestamps (`Z1`).
    pub timestamps: bool,
}

/// What the host backend has seen and skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SlcanCounters {
    /// Bytes of invalid lines dropped.
    pub garbage_bytes: u64,
    /// BEL replies (the adapter refused a command or a frame).
    pub nacks: u64,
    /// `\r`, `z\r`, `Z\r` replies.
    pub acks: u64,
    /// Valid lines that are not data frames: remote frames, replies
    /// such as `V1013`, command lines from a peer that is itself a host, stale frames read
    /// before the channel was opened.
    pub ignored_lines: u64,
    /// Data frames returned by `recv` (standard and extended).
    pub frames_rx: u64,
    /// Of those, extended (29-bit, `T` lines): other traffic on the bus, handed out so a
    /// recorder logs it; the gateway skips them.
    pub extended_rx: u64,
    /// Frames written by `send`.
    pub frames_tx: u64,
    /// Times the port was reopened (and the channel set up again) after it went away.
    pub reconnects: u64,
    /// The adapter's last `Z1` millisecond stamp. It wraps every 60 s, so frames carry the
    /// host's read time instead; this is for traces and diagnostics only.
    pub last_adapter_timestamp_ms: Option<u16>,
}

/// How a wait for a command's reply ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reply {
    Ok,
    Error,
    /// No reply within [`OPEN_REPLY_WAIT`].
    Silent,
    /// A data frame arrived: the channel is open (kept for `recv`).
    Frame,
}

/// [`FrameIo`] over an SLCAN serial adapter.
///
/// `send` writes one `t` line and does not wait for the adapter's `z\r`; `recv` consumes and
/// counts acknowledgements, errors, garbage and non-frame lines, and returns data frames
/// (standard `t` and extended `T` lines), stamped with the host's time at read.
pub struct SlcanIo {
    port: Box<dyn SerialPort>,
    cfg: SlcanConfig,
    parser: LineParser,
    rx_buf: [u8; 512],
    rx_pos: usize,
    rx_len: usize,
    rx_time: Timestamp,
    pending: Option<RxFrame>,
    tx_buf: Vec<u8>,
    counters: SlcanCounters,
    /// Path and baud rate to reopen (only when opened by path).
    reopen: Option<(String, u32)>,
    /// The port went away: when we last tried to reopen it.
    broken: Option<Option<Instant>>,
}

impl std::fmt::Debug for SlcanIo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SlcanIo")
            .field("port", &self.port.name())
            .field("cfg", &self.cfg)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl SlcanIo {
    /// Open the serial port at `path` and run the open sequence (see [`SlcanIo::from_port`]).
    pub fn open(path: &str, baud: u32, cfg: SlcanConfig) -> Result<SlcanIo, HalError> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(10))
            .open_native()
            .map_err(|e| {
                HalError::io(
                    format!("opening SLCAN port {path} (is the adapter plugged in?)"),
                    io::Error::from(e),
                )
            })?;
        let mut io = Self::from_port(Box::new(port), cfg)?;
        io.reopen = Some((path.to_string(), baud));
        Ok(io)
    }

    /// The port went away (adapter unplugged, emulator restarted): until it is back, every
    /// call fails with `Disconnected`; a port opened by path is reopened — at most every
    /// [`REOPEN_INTERVAL`], following symlinks such as `/dev/serial/by-id/…` anew — and the
    /// channel set up again (counted in `reconnects`), so the caller can carry on once the
    /// adapter is back.
    fn mark_broken(&mut self, e: HalError) -> HalError {
        if self.broken.is_none() {
            tracing::warn!(port = ?self.port.name(), error = %e, "SLCAN port lost");
            self.broken = Some(None);
        }
        e
    }

    /// While broken: try to reopen (rate-limited); `Ok` once the link is back.
    fn ensure_open(&mut self) -> Result<(), HalError> {
        let Some(last_try) = self.broken else {
            return Ok(());
        };
        let gone = || {
            HalError::Disconnected(
                "SLCAN port is gone (adapter unplugged? waiting for it to come back)".into(),
            )
        };
        let Some((path, baud)) = self.reopen.clone() else {
            return Err(gone());
        };
        if last_try.is_some_and(|t| t.elapsed() < REOPEN_INTERVAL) {
            return Err(gone());
        }
        self.broken = Some(Some(Instant::now()));
        let port = match serialport::new(&path, baud)
            .timeout(Duration::from_millis(10))
            .open_native()
        {
            Ok(p) => p,
            Err(e) => {
                tracing::debug!(%path, error = %e, "SLCAN reopen failed");
                return Err(gone());
            }
        };
        self.port = Box::new(port);
        self.rx_pos = 0;
        self.rx_len = 0;
        self.parser = LineParser::new();
        self.pending = None;
        self.broken = None;
        if let Err(e) = self.open_sequence() {
            self.broken = Some(Some(Instant::now()));
            tracing::debug!(%path, error = %e, "SLCAN reopen: open sequence failed");
            return Err(gone());
        }
        self.counters.reconnects += 1;
        tracing::warn!(%path, "SLCAN port reopened");
        Ok(())
    }

    /// Take an already open port and run the open sequence: `C\r` (reply ignored), `Sn\r`,
    /// `Z1\r` if asked, `O\r`. Each waits up to [`OPEN_REPLY_WAIT`] for `\r` or BEL; silence
    /// is accepted. A BEL to `Sn` or `O` gets one retry after `C\r`; a second BEL is an
    /// error. A BEL to `Z1` only turns timestamps off.
    pub fn from_port(port: Box<dyn SerialPort>, cfg: SlcanConfig) -> Result<SlcanIo, HalError> {
        let mut io = SlcanIo {
            port,
            cfg,
            parser: LineParser::new(),
            rx_buf: [0; 512],
            rx_pos: 0,
            rx_len: 0,
            rx_time: Timestamp::now(),
            pending: None,
            tx_buf: Vec::with_capacity(32),
            counters: SlcanCounters::default(),
            reopen: None,
            broken: None,
        };
        io.open_sequence()?;
        Ok(io)
    }

    /// What was counted so far.
    pub fn counters(&self) -> SlcanCounters {
        self.counters
    }

    /// The configuration in effect (`timestamps` is false if the adapter refused `Z1`).
    pub fn config(&self) -> SlcanConfig {
        self.cfg
    }

    /// The serial port's name, if it has one.
    pub fn port_name(&self) -> Option<String> {
        self.port.name()
    }

    fn open_sequence(&mut self) -> Result<(), HalError> {
        let bitrate = SlcanCommand::Bitrate(self.cfg.bitrate);
        self.command(SlcanCommand::Close)?;
        // The channel is closed now: whatever is still buffered (by the OS, or lines an
        // adapter streamed to a previous client) is stale. Drop it, so the first frames `recv`
        // returns are ones sent after the open.
        self.discard_input();
        if self.command(bitrate)? == Reply::Error {
            self.command(SlcanCommand::Close)?;
            if self.command(bitrate)? == Reply::Error {
                return Err(HalError::InvalidInput(format!(
                    "SLCAN adapter rejected bit rate S{} ({} bit/s) twice",
                    self.cfg.bitrate.code(),
                    self.cfg.bitrate.bits_per_s()
                )));
            }
        }
        if self.cfg.timestamps && self.command(SlcanCommand::Timestamps(true))? == Reply::Error {
            tracing::warn!("SLCAN adapter refused Z1: continuing without adapter timestamps");
            self.cfg.timestamps = false;
        }
        if self.command(SlcanCommand::Open)? == Reply::Error {
            self.command(SlcanCommand::Close)?;
            if self.command(SlcanCommand::Open)? == Reply::Error {
                return Err(HalError::Other(
                    "SLCAN adapter refused to open the channel (BEL to O twice): check the \
                     adapter firmware and that no other program holds the port"
                        .into(),
                ));
            }
        }
        tracing::debug!(port = ?self.port.name(), bitrate = self.cfg.bitrate.bits_per_s(),
            timestamps = self.cfg.timestamps, "SLCAN channel open");
        Ok(())
    }

    /// Forget every byte received so far: the OS input queue, our buffer, a half line.
    fn discard_input(&mut self) {
        if let Err(e) = self.port.clear(serialport::ClearBuffer::Input) {
            tracing::debug!(error = %e, "could not flush the SLCAN input queue");
        }
        self.rx_pos = 0;
        self.rx_len = 0;
        self.parser = LineParser::new();
        self.pending = None;
    }

    fn command(&mut self, cmd: SlcanCommand) -> Result<Reply, HalError> {
        self.tx_buf.clear();
        cmd.format(&mut self.tx_buf);
        self.write_tx_buf()?;
        let expect_frames = cmd == SlcanCommand::Open;
        let reply = self.wait_reply(OPEN_REPLY_WAIT, expect_frames)?;
        tracing::trace!(?cmd, ?reply, "SLCAN command");
        Ok(reply)
    }

    /// Read until `\r`/`z`/BEL, a frame (when `keep_frames`), or the deadline.
    fn wait_reply(&mut self, wait: Duration, keep_frames: bool) -> Result<Reply, HalError> {
        let deadline = Instant::now() + wait;
        loop {
            while let Some(item) = self.next_buffered_item() {
                match item {
                    SlcanItem::Ack(_) => {
                        self.counters.acks += 1;
                        return Ok(Reply::Ok);
                    }
                    SlcanItem::Nack => {
                        self.counters.nacks += 1;
                        return Ok(Reply::Error);
                    }
                    item @ (SlcanItem::Frame { .. } | SlcanItem::Extended { .. })
                        if keep_frames =>
                    {
                        let Some((frame, timestamp_ms)) = self.data_frame(item) else {
                            continue;
                        };
                        self.note_timestamp(timestamp_ms);
                        self.pending = Some(RxFrame {
                            frame,
                            timestamp: Some(self.rx_time),
                        });
                        return Ok(Reply::Frame);
                    }
                    other => self.count_skipped(&other),
                }
            }
            if !self.fill(deadline)? {
                return Ok(Reply::Silent);
            }
        }
    }

    fn next_buffered_item(&mut self) -> Option<SlcanItem> {
        while self.rx_pos < self.rx_len {
            let b = self.rx_buf[self.rx_pos];
            self.rx_pos += 1;
            if let Some(item) = self.parser.push_byte(b) {
                return Some(item);
            }
        }
        None
    }

    /// A standard or extended data line as a frame (extended ones counted).
    fn data_frame(&mut self, item: SlcanItem) -> Option<(CanFrame, Option<u16>)> {
        match item {
            SlcanItem::Frame {
                frame,
                timestamp_ms,
            } => Some((frame, timestamp_ms)),
            SlcanItem::Extended {
                id,
                len,
                data,
                timestamp_ms,
            } => match CanFrame::new_extended(id, &data[..usize::from(len.min(8))]) {
                Ok(frame) => {
                    self.counters.extended_rx += 1;
                    Some((frame, timestamp_ms))
                }
                Err(_) => {
                    self.counters.ignored_lines += 1;
                    None
                }
            },
            other => {
                self.count_skipped(&other);
                None
            }
        }
    }

    fn count_skipped(&mut self, item: &SlcanItem) {
        match *item {
            SlcanItem::Garbage { bytes } => self.counters.garbage_bytes += bytes as u64,
            SlcanItem::Ack(_) => self.counters.acks += 1,
            SlcanItem::Nack => {
                self.counters.nacks += 1;
                tracing::debug!("SLCAN adapter answered BEL (refused a frame or command)");
            }
            _ => self.counters.ignored_lines += 1,
        }
    }

    fn note_timestamp(&mut self, timestamp_ms: Option<u16>) {
        if timestamp_ms.is_some() {
            self.counters.last_adapter_timestamp_ms = timestamp_ms;
        }
    }

    /// Read more bytes into the (drained) buffer; false when the deadline passed first.
    fn fill(&mut self, deadline: Instant) -> Result<bool, HalError> {
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            self.port
                .set_timeout(remaining)
                .map_err(|e| HalError::io("setting the SLCAN read timeout", e.into()))?;
            match self.port.read(&mut self.rx_buf) {
                Ok(0) => {
                    return Err(HalError::Disconnected(format!(
                        "SLCAN port {} reached end of file",
                        self.port.name().unwrap_or_default()
                    )));
                }
                Ok(n) => {
                    self.rx_pos = 0;
                    self.rx_len = n;
                    self.rx_time = Timestamp::now();
                    return Ok(true);
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                    ) =>
                {
                    if Instant::now() >= deadline {
                        return Ok(false);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.classify("reading from", e)),
            }
        }
    }

    fn write_tx_buf(&mut self) -> Result<(), HalError> {
        let deadline = Instant::now() + WRITE_TIMEOUT;
        let mut written = 0;
        while written < self.tx_buf.len() {
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                return Err(HalError::Timeout(WRITE_TIMEOUT));
            }
            self.port
                .set_timeout(remaining)
                .map_err(|e| HalError::io("setting the SLCAN write timeout", e.into()))?;
            match self.port.write(&self.tx_buf[written..]) {
                Ok(0) => {
                    return Err(HalError::Disconnected(format!(
                        "SLCAN port {} accepts no more bytes",
                        self.port.name().unwrap_or_default()
                    )));
                }
                Ok(n) => written += n,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(self.classify("writing to", e)),
            }
        }
        Ok(())
    }

    fn classify(&self, what: &str, e: io::Error) -> HalError {
        let name = self.port.name().unwrap_or_default();
        if is_disconnect(&e) {
            HalError::Disconnected(format!("SLCAN port {name} is gone ({e}) while {what} it"))
        } else {
            HalError::io(format!("{what} SLCAN port {name}"), e)
        }
    }
}

/// Hang-up, EOF and "device gone" errors. serialport reports poll's POLLHUP as `BrokenPipe`
/// and EIO/ENXIO/ENODEV only by their message (kind `Other`).
fn is_disconnect(e: &io::Error) -> bool {
    use io::ErrorKind as K;
    if matches!(
        e.kind(),
        K::BrokenPipe
            | K::ConnectionReset
            | K::ConnectionAborted
            | K::NotConnected
            | K::UnexpectedEof
    ) {
        return true;
    }
    if let Some(code) = e.raw_os_error() {
        return matches!(code, libc::EIO | libc::ENXIO | libc::ENODEV | libc::EPIPE);
    }
    let msg = e.to_string();
    ["I/O error", "No such device", "Broken pipe"]
        .iter()
        .any(|m| msg.contains(m))
}

impl FrameIo for SlcanIo {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        self.ensure_open()?;
        self.tx_buf.clear();
        format_frame(frame, None, &mut self.tx_buf);
        if let Err(e) = self.write_tx_buf() {
            return Err(if matches!(e, HalError::Disconnected(_)) {
                self.mark_broken(e)
            } else {
                e
            });
        }
        self.counters.frames_tx += 1;
        tracing::trace!(?frame, "SLCAN tx");
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        self.ensure_open()?;
        if let Some(rx) = self.pending.take() {
            self.counters.frames_rx += 1;
            return Ok(Some(rx));
        }
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(item) = self.next_buffered_item() {
                match item {
                    item @ (SlcanItem::Frame { .. } | SlcanItem::Extended { .. }) => {
                        let Some((frame, timestamp_ms)) = self.data_frame(item) else {
                            continue;
                        };
                        self.note_timestamp(timestamp_ms);
                        self.counters.frames_rx += 1;
                        tracing::trace!(?frame, adapter_ms = timestamp_ms, "SLCAN rx");
                        return Ok(Some(RxFrame {
                            frame,
                            timestamp: Some(self.rx_time),
                        }));
                    }
                    other => self.count_skipped(&other),
                }
            }
            match self.fill(deadline) {
                Ok(true) => {}
                Ok(false) => return Ok(None),
                Err(e @ HalError::Disconnected(_)) => return Err(self.mark_broken(e)),
                Err(e) => return Err(e),
            }
        }
    }
}

impl Drop for SlcanIo {
    fn drop(&mut self) {
        // Best effort: close the channel so the adapter stops streaming.
        if self.port.set_timeout(CLOSE_TIMEOUT).is_ok() {
            let _ = self.port.write(b"C\r");
        }
    }
}
