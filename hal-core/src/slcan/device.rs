//! The adapter side of SLCAN, sans-IO: what a CANable/Lawicel adapter with the I/O node behind
//! it does with the bytes a host writes. The emulator runs it on its end of a pty.
//!
//! ```text
//!   host bytes ──handle_bytes──▶ SlcanDevice ──poll_event──▶ Opened / Closed / Frame / ...
//!                                     │
//!                                     └──poll_output──▶ replies (`\r`, BEL, `z\r`, `V1013\r`)
//!   bus frames ──encode_rx_frame──▶ `tIIIL..\r` lines for the host (only while open)
//! ```
//!
//! Replies follow the Lawicel CAN232 manual: `\r` for OK, BEL for an error (`O` when already
//! open, a frame while closed, `S`/`s`/`Z`/`M`/`m` while open, a bad line), `z\r` for every
//! accepted `t` frame (as CANable firmware does), `V1013\r`, `vSTA1013\r`, `NA123\r`, `Fxx\r`.

use alloc::collections::VecDeque;
use alloc::vec::Vec;

use super::codec::{AckKind, Bitrate, LineParser, SlcanCommand, SlcanItem, format_frame};
use crate::frame::CanFrame;

const BEL: u8 = 0x07;
/// Reply bytes held for the caller at most; beyond that replies are dropped and the
/// data-overrun status flag is set.
pub const MAX_OUTPUT_BYTES: usize = 4096;
/// Events held for the caller at most; beyond that events are dropped and counted.
pub const MAX_EVENTS: usize = 1024;

/// `F` status flag bit 3 (Lawicel): data overrun.
const FLAG_DATA_OVERRUN: u8 = 0x08;

/// What the host did, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceEvent {
    /// The channel was opened (`O`, or listen-only `L`: see [`SlcanDevice::is_listen_only`]).
    Opened,
    /// The channel was closed (`C` while open).
    Closed,
    /// The host transmitted a standard frame.
    Frame(CanFrame),
    /// The host chose a standard bit rate (`Sn`).
    BitrateSet(Bitrate),
    /// The host set the bit-timing registers (`sxxyy`).
    BitTimingSet { btr0: u8, btr1: u8 },
    /// The host switched receive timestamps (`Z0`/`Z1`).
    TimestampsSet(bool),
}

/// What the device has counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeviceCounters {
    /// Bytes of invalid lines from the host.
    pub garbage_bytes: u64,
    /// BEL replies sent.
    pub errors: u64,
    /// Standard frames accepted from the host.
    pub frames_from_host: u64,
    /// Frames forwarded to the host by [`SlcanDevice::encode_rx_frame`].
    pub frames_to_host: u64,
    /// Extended and remote frames from the host, acknowledged and not forwarded (the
    /// director's bus uses 11-bit data frames only).
    pub ignored_frames: u64,
    /// Events dropped because the caller did not poll them ([`MAX_EVENTS`]).
    pub events_dropped: u64,
    /// Reply bytes dropped because the caller did not poll them ([`MAX_OUTPUT_BYTES`]).
    pub output_dropped_bytes: u64,
}

/// A sans-IO SLCAN adapter.
#[derive(Debug, Clone)]
pub struct SlcanDevice {
    parser: LineParser,
    open: bool,
    listen_only: bool,
    timestamps: bool,
    bitrate: Bitrate,
    status_flags: u8,
    output: Vec<u8>,
    events: VecDeque<DeviceEvent>,
    counters: DeviceCounters,
    version: [u8; 4],
    serial: [u8; 4],
}

impl Default for SlcanDevice {
    fn default() -> Self {
        Self::new()
    }
}

impl SlcanDevice {
    /// A closed adapter at 1 Mbit/s, timestamps off, version `1013`, serial `A123`.
    pub fn new() -> SlcanDevice {
        SlcanDevice {
            parser: LineParser::new(),
            open: false,
            listen_only: false,
            timestamps: false,
            bitrate: Bitrate::default(),
            status_flags: 0,
            output: Vec::new(),
            events: VecDeque::new(),
            counters: DeviceCounters::default(),
            version: *b"1013",
            serial: *b"A123",
        }
    }

    /// Set what `V` (`V` + 4 digits, hardware then software version) and `N` (`N` + 4
    /// characters) report. Non-alphanumeric characters are replaced by `0`.
    pub fn with_identity(mut self, version: [u8; 4], serial: [u8; 4]) -> SlcanDevice {
        let clean = |c: u8| if c.is_ascii_alphanumeric() { c } else { b'0' };
        self.version = version.map(clean);
        self.serial = serial.map(clean);
        self
    }

    pub fn is_open(&self) -> bool {
        self.open
    }

    pub fn is_listen_only(&self) -> bool {
        self.open && self.listen_only
    }

    pub fn timestamps(&self) -> bool {
        self.timestamps
    }

    pub fn bitrate(&self) -> Bitrate {
        self.bitrate
    }

    pub fn counters(&self) -> DeviceCounters {
        self.counters
    }

    /// Feed bytes the host wrote.
    pub fn handle_bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if let Some(item) = self.parser.push_byte(b) {
                self.handle_item(item);
            }
        }
    }

    /// The next thing the host did.
    pub fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.events.pop_front()
    }

    /// Append the pending reply bytes to `out`; returns how many.
    pub fn poll_output(&mut self, out: &mut Vec<u8>) -> usize {
        let n = self.output.len();
        out.append(&mut self.output);
        n
    }

    /// Append the line for a frame received from the bus to `out` — only while the channel is
    /// open (returns false and writes nothing when closed). With timestamps on (`Z1`) the line
    /// carries `timestamp_ms` modulo 60 000 (Lawicel range 0..=0xEA5F), 0 if none was given.
    pub fn encode_rx_frame(
        &mut self,
        frame: &CanFrame,
        timestamp_ms: Option<u16>,
        out: &mut Vec<u8>,
    ) -> bool {
        if !self.open {
            return false;
        }
        let ts = self.timestamps.then(|| timestamp_ms.unwrap_or(0) % 60_000);
        format_frame(frame, ts, out);
        self.counters.frames_to_host += 1;
        true
    }

    fn handle_item(&mut self, item: SlcanItem) {
        match item {
            SlcanItem::Frame { frame, .. } => {
                if self.open && !self.listen_only {
                    self.counters.frames_from_host += 1;
                    self.event(DeviceEvent::Frame(frame));
                    self.reply(b"z\r");
                } else {
                    self.error();
                }
            }
            SlcanItem::Extended { .. } | SlcanItem::Remote { .. } => {
                if self.open && !self.listen_only {
                    self.counters.ignored_frames += 1;
                    let extended = matches!(
                        item,
                        SlcanItem::Extended { .. } | SlcanItem::Remote { extended: true, .. }
                    );
                    self.reply(if extended { b"Z\r" } else { b"z\r" });
                } else {
                    self.error();
                }
            }
            // An empty line: Lawicel adapters answer OK (hosts use it to clear the buffer).
            SlcanItem::Ack(AckKind::Ok) => self.reply(b"\r"),
            // `z`/`Z` or BEL make no sense from a host.
            SlcanItem::Ack(_) => {
                self.counters.garbage_bytes += 2;
                self.error();
            }
            SlcanItem::Nack => {
                self.counters.garbage_bytes += 1;
                self.error();
            }
            SlcanItem::Garbage { bytes } => {
                self.counters.garbage_bytes += bytes as u64;
                self.error();
            }
            SlcanItem::Command(line) => match line.command() {
                Some(cmd) => self.handle_command(cmd),
                None => {
                    self.counters.garbage_bytes += line.as_bytes().len() as u64 + 1;
                    self.error();
                }
            },
        }
    }

    fn handle_command(&mut self, cmd: SlcanCommand) {
        match cmd {
            SlcanCommand::Open | SlcanCommand::ListenOnly => {
                if self.open {
                    self.error();
                } else {
                    self.open = true;
                    self.listen_only = cmd == SlcanCommand::ListenOnly;
                    self.event(DeviceEvent::Opened);
                    self.ok();
                }
            }
            SlcanCommand::Close => {
                // Idempotent: hosts send `C` first to reset an adapter in unknown state.
                if self.open {
                    self.open = false;
                    self.listen_only = false;
                    self.event(DeviceEvent::Closed);
                }
                self.ok();
            }
            SlcanCommand::Bitrate(b) if !self.open => {
                self.bitrate = b;
                self.event(DeviceEvent::BitrateSet(b));
                self.ok();
            }
            SlcanCommand::BitTiming { btr0, btr1 } if !self.open => {
                self.event(DeviceEvent::BitTimingSet { btr0, btr1 });
                self.ok();
            }
            SlcanCommand::Timestamps(on) if !self.open => {
                self.timestamps = on;
                self.event(DeviceEvent::TimestampsSet(on));
                self.ok();
            }
            SlcanCommand::AcceptanceCode(_) | SlcanCommand::AcceptanceMask(_) if !self.open => {
                self.ok()
            }
            SlcanCommand::Bitrate(_)
            | SlcanCommand::BitTiming { .. }
            | SlcanCommand::Timestamps(_)
            | SlcanCommand::AcceptanceCode(_)
            | SlcanCommand::AcceptanceMask(_) => self.error(),
            SlcanCommand::Version => {
                let mut line = [b'V', 0, 0, 0, 0, b'\r'];
                line[1..5].copy_from_slice(&self.version);
                self.reply(&line);
            }
            SlcanCommand::VersionDetail => {
                let mut line = *b"vSTA0000\r";
                line[4..8].copy_from_slice(&self.version);
                self.reply(&line);
            }
            SlcanCommand::SerialNumber => {
                let mut line = [b'N', 0, 0, 0, 0, b'\r'];
                line[1..5].copy_from_slice(&self.serial);
                self.reply(&line);
            }
            SlcanCommand::StatusFlags => {
                if self.open {
                    // Lawicel: reading the flags clears them.
                    let flags = core::mem::take(&mut self.status_flags);
                    let hex = b"0123456789ABCDEF";
                    let line = [
                        b'F',
                        hex[usize::from(flags >> 4)],
                        hex[usize::from(flags & 0xF)],
                        b'\r',
                    ];
                    self.reply(&line);
                } else {
                    self.error();
                }
            }
            // Always auto-polling; other settings are accepted and have no effect here.
            SlcanCommand::AutoPoll(_)
            | SlcanCommand::FilterMode(_)
            | SlcanCommand::UartBaud(_)
            | SlcanCommand::AutoStartup(_) => self.ok(),
            // Polling is only valid with auto-poll off, which this adapter never is.
            SlcanCommand::Poll | SlcanCommand::PollAll => self.error(),
        }
    }

    fn event(&mut self, event: DeviceEvent) {
        if self.events.len() >= MAX_EVENTS {
            self.counters.events_dropped += 1;
        } else {
            self.events.push_back(event);
        }
    }

    fn ok(&mut self) {
        self.reply(b"\r");
    }

    fn error(&mut self) {
        self.counters.errors += 1;
        self.reply(&[BEL]);
    }

    fn reply(&mut self, bytes: &[u8]) {
        if self.output.len() + bytes.len() > MAX_OUTPUT_BYTES {
            self.counters.output_dropped_bytes += bytes.len() as u64;
            self.status_flags |= FLAG_DATA_OVERRUN;
        } else {
            self.output.extend_from_slice(bytes);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    fn output(dev: &mut SlcanDevice) -> Vec<u8> {
        let mut out = Vec::new();
        dev.poll_output(&mut out);
        out
    }

    fn events(dev: &mut SlcanDevice) -> Vec<DeviceEvent> {
        core::iter::from_fn(|| dev.poll_event()).collect()
    }

    #[test]
    fn answers_the_standard_open_sequence() {
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"C\rS6\rZ1\rO\r");
        assert_eq!(output(&mut dev), b"\r\r\r\r");
        assert_eq!(
            events(&mut dev),
            vec![
                DeviceEvent::BitrateSet(Bitrate::K500),
                DeviceEvent::TimestampsSet(true),
                DeviceEvent::Opened
            ]
        );
        assert!(dev.is_open() && dev.timestamps());
        assert_eq!(dev.bitrate(), Bitrate::K500);
        assert_eq!(dev.counters().errors, 0);
    }

    #[test]
    fn frames_only_while_open_and_acked_with_z() {
        let f = CanFrame::new(0x010, &[1, 2, 3]).expect("valid frame");
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"t0103010203\r");
        assert_eq!(output(&mut dev), [BEL]);
        let mut out = Vec::new();
        assert!(!dev.encode_rx_frame(&f, None, &mut out));
        assert!(out.is_empty());

        dev.handle_bytes(b"O\rt0103010203\r");
        assert_eq!(output(&mut dev), b"\rz\r");
        assert_eq!(
            events(&mut dev),
            vec![DeviceEvent::Opened, DeviceEvent::Frame(f)]
        );
        assert!(dev.encode_rx_frame(&f, Some(61_234), &mut out));
        assert_eq!(out, b"t0103010203\r", "no timestamp while Z0");
        let c = dev.counters();
        assert_eq!((c.frames_from_host, c.frames_to_host, c.errors), (1, 1, 1));
    }

    #[test]
    fn timestamps_wrap_at_60_s() {
        let f = CanFrame::new(0x020, &[]).expect("valid frame");
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"Z1\rO\r");
        let mut out = Vec::new();
        // Lawicel: timestamp in ms, 0..=0xEA5F (59 999); 61 234 ms → 1 234 = 0x04D2.
        dev.encode_rx_frame(&f, Some(61_234), &mut out);
        assert_eq!(out, b"t020004D2\r");
    }

    #[test]
    fn errors_answer_bel() {
        let mut dev = SlcanDevice::new();
        // F while closed, P (auto-poll always on), junk, bad S digit, z from a host.
        dev.handle_bytes(b"F\rP\rjunk\rS9\rz\r");
        assert_eq!(output(&mut dev), [BEL; 5]);
        dev.handle_bytes(b"O\rO\rS4\rZ0\rL\r");
        assert_eq!(output(&mut dev), [b'\r', BEL, BEL, BEL, BEL]);
        assert_eq!(dev.counters().errors, 9);
        assert_eq!(dev.bitrate(), Bitrate::M1, "S refused while open");
    }

    #[test]
    fn identity_and_status_replies() {
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"V\rv\rN\rO\rF\r\r");
        assert_eq!(output(&mut dev), b"V1013\rvSTA1013\rNA123\r\rF00\r\r");
        let mut dev = SlcanDevice::new().with_identity(*b"0207", *b"E-01");
        dev.handle_bytes(b"V\rN\r");
        assert_eq!(output(&mut dev), b"V0207\rNE001\r");
    }

    #[test]
    fn listen_only_refuses_transmit() {
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"L\rt0010\r");
        assert_eq!(output(&mut dev), [b'\r', BEL]);
        assert!(dev.is_listen_only());
        let mut out = Vec::new();
        assert!(dev.encode_rx_frame(&CanFrame::new(1, &[]).expect("valid"), None, &mut out));
    }

    #[test]
    fn extended_and_remote_frames_are_acked_and_ignored() {
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"O\rT123456780\rr1230\r");
        assert_eq!(output(&mut dev), b"\rZ\rz\r");
        assert_eq!(events(&mut dev), vec![DeviceEvent::Opened]);
        assert_eq!(dev.counters().ignored_frames, 2);
    }

    #[test]
    fn output_and_events_are_bounded_when_not_polled() {
        let mut dev = SlcanDevice::new();
        dev.handle_bytes(b"O\r");
        let burst = b"t0010\r".repeat(5000);
        dev.handle_bytes(&burst);
        let c = dev.counters();
        // 1 `\r` + 5000 `z\r` = 10 001 bytes offered, 4096 kept.
        assert_eq!(c.output_dropped_bytes, 10_001 - 4096 + 1);
        assert_eq!(c.events_dropped, 5001 - MAX_EVENTS as u64);
        assert_eq!(output(&mut dev).len(), 4095);
        dev.handle_bytes(b"F\r");
        assert_eq!(
            output(&mut dev),
            b"F08\r",
            "data-overrun flag (Lawicel bit 3)"
        );
        dev.handle_bytes(b"F\r");
        assert_eq!(output(&mut dev), b"F00\r", "flags clear on read");
    }
}
