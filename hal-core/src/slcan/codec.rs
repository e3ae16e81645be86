//! The sans-IO SLCAN line codec shared by the host backend and the device emulation.
//!
//! SLCAN (the Lawicel CAN232/CANUSB ASCII protocol, also spoken by CANable, CANtact and
//! candleLight-slcan firmware) sends one item per line, terminated by `\r`:
//!
//! * `tIIILDD..[TTTT]` standard data frame: 3 hex digits ID, DLC `0`..`8`, 2 hex digits per
//!   byte, and, when the adapter's `Z1` timestamps are on, 4 hex digits of milliseconds
//!   (wrapping every 60 s). `TIIIIIIIILDD..` is the 29-bit form, `rIIIL` / `RIIIIIIIIL` the
//!   remote (RTR) forms.
//! * `z\r` / `Z\r`: an adapter's acknowledgement of a transmitted `t` / `T` frame.
//! * `\r` alone: OK; BEL (0x07) alone: error.
//! * commands (`C`, `O`, `L`, `Sn`, `sxxyy`, `V`, `v`, `N`, `F`, `Zn`, `M..`, `m..`, `Xn`,
//!   `Wn`, `Un`, `Qn`, `P`, `A`) and the adapter's replies to them (`V1013`, `NA123`, `F00`).
//!
//! [`LineParser`] takes arbitrary bytes and yields [`SlcanItem`]s. Its state is a fixed
//! [`MAX_LINE_LEN`]-byte buffer: it never allocates. A line longer than that is dropped as
//! [`SlcanItem::Garbage`] and the parser resynchronises at the next `\r` or BEL.
//! Hex digits are accepted in either case; [`format_frame`] writes upper case.

use alloc::string::String;
use alloc::vec::Vec;

use crate::frame::CanFrame;

/// Longest line (without its `\r`) the parser keeps. The longest valid classic line is a
/// 29-bit frame with 8 bytes and a timestamp: `T` + 8 + 1 + 16 + 4 = 30 bytes.
pub const MAX_LINE_LEN: usize = 32;

/// Largest 29-bit identifier.
pub const MAX_EXT_ID: u32 = 0x1FFF_FFFF;

const BEL: u8 = 0x07;
const CR: u8 = b'\r';
const LF: u8 = b'\n';
const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// The standard SLCAN bit rates `S0`..`S8`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Bitrate {
    /// `S0`, 10 kbit/s.
    K10,
    /// `S1`, 20 kbit/s.
    K20,
    /// `S2`, 50 kbit/s.
    K50,
    /// `S3`, 100 kbit/s.
    K100,
    /// `S4`, 125 kbit/s.
    K125,
    /// `S5`, 250 kbit/s.
    K250,
    /// `S6`, 500 kbit/s.
    K500,
    /// `S7`, 800 kbit/s on Lawicel adapters (CANable firmware and python-can call it 750 kbit/s).
    K800,
    /// `S8`, 1 Mbit/s (the default: the director's bus).
    #[default]
    M1,
}

impl Bitrate {
    const ALL: [Bitrate; 9] = [
        Bitrate::K10,
        Bitrate::K20,
        Bitrate::K50,
        Bitrate::K100,
        Bitrate::K125,
        Bitrate::K250,
        Bitrate::K500,
        Bitrate::K800,
        Bitrate::M1,
    ];

    /// The digit `n` of the `Sn` command.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The bit rate for the digit of an `Sn` command (`0..=8`).
    pub fn from_code(code: u8) -> Option<Bitrate> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// Nominal bit rate in bit/s (Lawicel table).
    pub fn bits_per_s(self) -> u32 {
        match self {
            Bitrate::K10 => 10_000,
            Bitrate::K20 => 20_000,
            Bitrate::K50 => 50_000,
            Bitrate::K100 => 100_000,
            Bitrate::K125 => 125_000,
            Bitrate::K250 => 250_000,
            Bitrate::K500 => 500_000,
            Bitrate::K800 => 800_000,
            Bitrate::M1 => 1_000_000,
        }
    }

    /// The `Sn` code for a bit rate in bit/s; 750 kbit/s is accepted as `S7`.
    pub fn from_bits_per_s(bits_per_s: u32) -> Option<Bitrate> {
        if bits_per_s == 750_000 {
            return Some(Bitrate::K800);
        }
        Self::ALL.into_iter().find(|b| b.bits_per_s() == bits_per_s)
    }
}

/// Which acknowledgement a bare line was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AckKind {
    /// `\r` alone: OK (from an adapter), or an empty command (from a host).
    Ok,
    /// `z\r`: a standard frame was queued for transmission.
    Tx,
    /// `Z\r`: an extended frame was queued for transmission.
    TxExtended,
}

/// A non-frame line (a command from a host or an adapter's reply to one), kept verbatim.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandLine {
    buf: [u8; MAX_LINE_LEN],
    len: u8,
}

impl CommandLine {
    fn new(line: &[u8]) -> CommandLine {
        let mut buf = [0u8; MAX_LINE_LEN];
        let len = line.len().min(MAX_LINE_LEN);
        buf[..len].copy_from_slice(&line[..len]);
        CommandLine {
            buf,
            len: len as u8,
        }
    }

    /// The line without its `\r`.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..usize::from(self.len)]
    }

    /// The command letter.
    pub fn letter(&self) -> u8 {
        self.buf[0]
    }

    /// The line as a strict SLCAN command, if it is one (`V1013` is a reply, not a command).
    pub fn command(&self) -> Option<SlcanCommand> {
        SlcanCommand::parse(self.as_bytes())
    }
}

impl core::fmt::Debug for CommandLine {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "CommandLine({:?})",
            String::from_utf8_lossy(self.as_bytes())
        )
    }
}

/// An SLCAN command as a host sends it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SlcanCommand {
    /// `O`: open the channel.
    Open,
    /// `L`: open the channel listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `Sn`: standard bit rate.
    Bitrate(Bitrate),
    /// `sxxyy`: SJA1000 bit-timing registers BTR0, BTR1.
    BitTiming { btr0: u8, btr1: u8 },
    /// `V`: hardware and software version.
    Version,
    /// `v`: detailed version.
    VersionDetail,
    /// `N`: serial number.
    SerialNumber,
    /// `F`: status flags.
    StatusFlags,
    /// `Z0` / `Z1`: receive timestamps off / on.
    Timestamps(bool),
    /// `Mxxxxxxxx`: acceptance code.
    AcceptanceCode(u32),
    /// `mxxxxxxxx`: acceptance mask.
    AcceptanceMask(u32),
    /// `X0` / `X1`: auto-poll off / on.
    AutoPoll(bool),
    /// `Wn`: filter mode.
    FilterMode(u8),
    /// `Un`: UART baud-rate code.
    UartBaud(u8),
    /// `Qn`: auto-startup mode.
    AutoStartup(u8),
    /// `P`: poll one frame.
    Poll,
    /// `A`: poll all frames.
    PollAll,
}

impl SlcanCommand {
    /// Parse one line (without `\r`); `None` if it is not exactly a command.
    pub fn parse(line: &[u8]) -> Option<SlcanCommand> {
        let (&letter, args) = line.split_first()?;
        let digit = || match args {
            [d @ b'0'..=b'9'] => Some(d - b'0'),
            _ => None,
        };
        let flag = || match args {
            [b'0'] => Some(false),
            [b'1'] => Some(true),
            _ => None,
        };
        let hex_u32 = || (args.len() == 8).then(|| parse_hex(args)).flatten();
        let cmd = match letter {
            b'O' if args.is_empty() => SlcanCommand::Open,
            b'L' if args.is_empty() => SlcanCommand::ListenOnly,
            b'C' if args.is_empty() => SlcanCommand::Close,
            b'S' => SlcanCommand::Bitrate(Bitrate::from_code(digit()?)?),
            b's' if args.len() == 4 => {
                let v = parse_hex(args)?;
                SlcanCommand::BitTiming {
                    btr0: (v >> 8) as u8,
                    btr1: v as u8,
                }
            }
            b'V' if args.is_empty() => SlcanCommand::Version,
            b'v' if args.is_empty() => SlcanCommand::VersionDetail,
            b'N' if args.is_empty() => SlcanCommand::SerialNumber,
            b'F' if args.is_empty() => SlcanCommand::StatusFlags,
            b'Z' => SlcanCommand::Timestamps(flag()?),
            b'M' => SlcanCommand::AcceptanceCode(hex_u32()?),
            b'm' => SlcanCommand::AcceptanceMask(hex_u32()?),
            b'X' => SlcanCommand::AutoPoll(flag()?),
            b'W' => SlcanCommand::FilterMode(digit()?),
            b'U' => SlcanCommand::UartBaud(digit()?),
            b'Q' => SlcanCommand::AutoStartup(digit()?),
            b'P' if args.is_empty() => SlcanCommand::Poll,
            b'A' if args.is_empty() => SlcanCommand::PollAll,
            _ => return None,
        };
        Some(cmd)
    }

    /// Append the command and its `\r` to `out`.
    pub fn format(&self, out: &mut Vec<u8>) {
        match *self {
            SlcanCommand::Open => out.push(b'O'),
            SlcanCommand::ListenOnly => out.push(b'L'),
            SlcanCommand::Close => out.push(b'C'),
            SlcanCommand::Bitrate(b) => out.extend_from_slice(&[b'S', b'0' + b.code()]),
            SlcanCommand::BitTiming { btr0, btr1 } => {
                out.push(b's');
                push_hex(out, u32::from(btr0), 2);
                push_hex(out, u32::from(btr1), 2);
            }
            SlcanCommand::Version => out.push(b'V'),
            SlcanCommand::VersionDetail => out.push(b'v'),
            SlcanCommand::SerialNumber => out.push(b'N'),
            SlcanCommand::StatusFlags => out.push(b'F'),
            SlcanCommand::Timestamps(on) => out.extend_from_slice(&[b'Z', b'0' + u8::from(on)]),
            SlcanCommand::AcceptanceCode(v) => {
                out.push(b'M');
                push_hex(out, v, 8);
            }
            SlcanCommand::AcceptanceMask(v) => {
                out.push(b'm');
                push_hex(out, v, 8);
            }
            SlcanCommand::AutoPoll(on) => out.extend_from_slice(&[b'X', b'0' + u8::from(on)]),
            SlcanCommand::FilterMode(n) => out.extend_from_slice(&[b'W', b'0' + n.min(9)]),
            SlcanCommand::UartBaud(n) => out.extend_from_slice(&[b'U', b'0' + n.min(9)]),
            SlcanCommand::AutoStartup(n) => out.extend_from_slice(&[b'Q', b'0' + n.min(9)]),
            SlcanCommand::Poll => out.push(b'P'),
            SlcanCommand::PollAll => out.push(b'A'),
        }
        out.push(CR);
    }
}

/// One parsed line (or BEL).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlcanItem {
    /// A standard (11-bit) data frame, with the adapter's millisecond timestamp if it sent one.
    Frame {
        frame: CanFrame,
        timestamp_ms: Option<u16>,
    },
    /// A 29-bit data frame (`T`): parsed and surfaced; this project's bus only uses 11-bit IDs.
    Extended {
        id: u32,
        len: u8,
        data: [u8; 8],
        timestamp_ms: Option<u16>,
    },
    /// A remote (RTR) frame (`r` standard, `R` extended).
    Remote {
        id: u32,
        extended: bool,
        dlc: u8,
        timestamp_ms: Option<u16>,
    },
    /// `\r` alone, `z\r` or `Z\r`.
    Ack(AckKind),
    /// BEL: the peer reports an error.
    Nack,
    /// A command or a reply to one (first byte one of `COLSsVvNFZMmXWUQPA`), verbatim.
    Command(CommandLine),
    /// Bytes that are not a valid line (including the terminating `\r`, if any), dropped.
    Garbage { bytes: usize },
}

/// Incremental SLCAN line parser with a fixed-size buffer (no heap).
#[derive(Debug, Clone)]
pub struct LineParser {
    buf: [u8; MAX_LINE_LEN],
    len: usize,
    /// Bytes of an over-long line being skipped, `None` when in sync.
    overflow: Option<usize>,
}

impl Default for LineParser {
    fn default() -> Self {
        Self::new()
    }
}

impl LineParser {
    pub fn new() -> LineParser {
        LineParser {
            buf: [0; MAX_LINE_LEN],
            len: 0,
            overflow: None,
        }
    }

    /// Bytes of an unfinished line held (at most [`MAX_LINE_LEN`]).
    pub fn buffered_len(&self) -> usize {
        self.len
    }

    /// Forget any partial line (e.g. after reopening a port).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = None;
    }

    /// Feed one byte; returns the item it completes, if any.
    ///
    /// A BEL ends the current line: alone it is [`SlcanItem::Nack`], after a partial line the
    /// partial line and the BEL are [`SlcanItem::Garbage`] (adapters write whole lines, so a
    /// BEL inside one is line noise). A `\n` at the start of a line is skipped silently
    /// (terminals send `\r\n`); anywhere else it makes the line invalid.
    pub fn push_byte(&mut self, byte: u8) -> Option<SlcanItem> {
        if let Some(skipped) = self.overflow.as_mut() {
            *skipped = skipped.saturating_add(1);
            if byte == CR || byte == BEL {
                let bytes = *skipped;
                self.overflow = None;
                return Some(SlcanItem::Garbage { bytes });
            }
            return None;
        }
        match byte {
            CR => {
                let item = parse_line(&self.buf[..self.len]);
                self.len = 0;
                Some(item)
            }
            BEL if self.len == 0 => Some(SlcanItem::Nack),
            BEL => {
                let bytes = self.len + 1;
                self.len = 0;
                Some(SlcanItem::Garbage { bytes })
            }
            LF if self.len == 0 => None,
            _ if self.len == MAX_LINE_LEN => {
                self.overflow = Some(self.len + 1);
                self.len = 0;
                None
            }
            _ => {
                self.buf[self.len] = byte;
                self.len += 1;
                None
            }
        }
    }

    /// Feed a slice: the returned iterator yields the items it completes. Bytes the iterator
    /// has not reached when it is dropped are not parsed ([`Items::remaining`] returns them).
    pub fn push<'a>(&'a mut self, bytes: &'a [u8]) -> Items<'a> {
        Items {
            parser: self,
            bytes,
        }
    }
}

/// Iterator returned by [`LineParser::push`].
#[derive(Debug)]
pub struct Items<'a> {
    parser: &'a mut LineParser,
    bytes: &'a [u8],
}

impl<'a> Items<'a> {
    /// The input not yet fed to the parser.
    pub fn remaining(&self) -> &'a [u8] {
        self.bytes
    }
}

impl Iterator for Items<'_> {
    type Item = SlcanItem;
    fn next(&mut self) -> Option<SlcanItem> {
        while let Some((&b, rest)) = self.bytes.split_first() {
            self.bytes = rest;
            if let Some(item) = self.parser.push_byte(b) {
                return Some(item);
            }
        }
        None
    }
}

/// Append `tIIILDD..[TTTT]\r` for `frame` to `out` (`TIIIIIIIILDD..[TTTT]\r` for an extended
/// frame; upper-case hex; the 4-digit millisecond timestamp only when given).
pub fn format_frame(frame: &CanFrame, timestamp_ms: Option<u16>, out: &mut Vec<u8>) {
    if frame.is_extended() {
        out.push(b'T');
        push_hex(out, frame.raw_id(), 8);
    } else {
        out.push(b't');
        push_hex(out, frame.raw_id(), 3);
    }
    out.push(b'0' + frame.dlc() as u8);
    for &b in frame.data() {
        out.push(HEX_UPPER[usize::from(b >> 4)]);
        out.push(HEX_UPPER[usize::from(b & 0xF)]);
    }
    if let Some(ts) = timestamp_ms {
        push_hex(out, u32::from(ts), 4);
    }
    out.push(CR);
}

fn push_hex(out: &mut Vec<u8>, value: u32, digits: u32) {
    for i in (0..digits).rev() {
        out.push(HEX_UPPER[((value >> (4 * i)) & 0xF) as usize]);
    }
}

/// One hex digit's value (either case). Public for the candump reader of the `hal` crate.
pub fn hex_val(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// 1..=8 hex digits (either case) as a number; `None` for no digits, more than 8, or a
/// non-hex byte. Public for the candump reader of the `hal` crate.
pub fn parse_hex(digits: &[u8]) -> Option<u32> {
    if digits.is_empty() || digits.len() > 8 {
        return None;
    }
    digits
        .iter()
        .try_fold(0u32, |acc, &c| Some((acc << 4) | u32::from(hex_val(c)?)))
}

fn parse_dlc(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'8' => Some(c - b'0'),
        _ => None,
    }
}

/// The optional 4-digit timestamp after the fixed part of a frame line.
fn parse_timestamp(rest: &[u8]) -> Option<Option<u16>> {
    match rest.len() {
        0 => Some(None),
        4 => parse_hex(rest).map(|v| Some(v as u16)),
        _ => None,
    }
}

fn parse_line(line: &[u8]) -> SlcanItem {
    let garbage = SlcanItem::Garbage {
        bytes: line.len() + 1,
    };
    let Some((&first, rest)) = line.split_first() else {
        return SlcanItem::Ack(AckKind::Ok);
    };
    let parsed = match first {
        b'z' if rest.is_empty() => Some(SlcanItem::Ack(AckKind::Tx)),
        b'Z' if rest.is_empty() => Some(SlcanItem::Ack(AckKind::TxExtended)),
        b't' => parse_data(rest, 3),
        b'T' => parse_data(rest, 8),
        b'r' => parse_remote(rest, 3),
        b'R' => parse_remote(rest, 8),
        b'C' | b'O' | b'L' | b'S' | b's' | b'V' | b'v' | b'N' | b'F' | b'Z' | b'M' | b'm'
        | b'X' | b'W' | b'U' | b'Q' | b'P' | b'A' => {
            Some(SlcanItem::Command(CommandLine::new(line)))
        }
        _ => None,
    };
    parsed.unwrap_or(garbage)
}

fn parse_data(rest: &[u8], id_digits: usize) -> Option<SlcanItem> {
    let id = parse_hex(rest.get(..id_digits)?)?;
    let dlc = parse_dlc(*rest.get(id_digits)?)?;
    let data_end = id_digits + 1 + 2 * usize::from(dlc);
    let hex = rest.get(id_digits + 1..data_end)?;
    let mut data = [0u8; 8];
    for (byte, pair) in data.iter_mut().zip(hex.chunks_exact(2)) {
        *byte = (hex_val(pair[0])? << 4) | hex_val(pair[1])?;
    }
    let timestamp_ms = parse_timestamp(rest.get(data_end..)?)?;
    let len = usize::from(dlc);
    if id_digits == 3 {
        let frame = CanFrame::new(u16::try_from(id).ok()?, &data[..len]).ok()?;
        Some(SlcanItem::Frame {
            frame,
            timestamp_ms,
        })
    } else {
        (id <= MAX_EXT_ID).then_some(SlcanItem::Extended {
            id,
            len: dlc,
            data,
            timestamp_ms,
        })
    }
}

fn parse_remote(rest: &[u8], id_digits: usize) -> Option<SlcanItem> {
    let id = parse_hex(rest.get(..id_digits)?)?;
    let dlc = parse_dlc(*rest.get(id_digits)?)?;
    let timestamp_ms = parse_timestamp(rest.get(id_digits + 1..)?)?;
    let extended = id_digits == 8;
    let max = if extended {
        MAX_EXT_ID
    } else {
        u32::from(crate::frame::MAX_STD_ID)
    };
    (id <= max).then_some(SlcanItem::Remote {
        id,
        extended,
        dlc,
        timestamp_ms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use proptest::prelude::*;

    fn parse_all(bytes: &[u8]) -> Vec<SlcanItem> {
        LineParser::new().push(bytes).collect()
    }

    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).expect("valid test frame")
    }

    #[test]
    fn formats_lawicel_examples() {
        // Lawicel CAN232 manual: "t10021133[CR]" sends ID 0x100, 2 bytes 0x11 0x33.
        let mut out = Vec::new();
        format_frame(&frame(0x100, &[0x11, 0x33]), None, &mut out);
        assert_eq!(out, b"t10021133\r");
        out.clear();
        format_frame(&frame(0x7FF, &[0xAB; 8]), Some(0xEA5F), &mut out);
        assert_eq!(out, b"t7FF8ABABABABABABABABEA5F\r");
        out.clear();
        format_frame(&frame(0x001, &[]), None, &mut out);
        assert_eq!(out, b"t0010\r");
    }

    #[test]
    fn parses_frames_case_insensitive_with_timestamp() {
        let items = parse_all(b"t1232aaBB\rt7ff0\rt0211ff1a2b\r");
        assert_eq!(
            items,
            vec![
                SlcanItem::Frame {
                    frame: frame(0x123, &[0xAA, 0xBB]),
                    timestamp_ms: None
                },
                SlcanItem::Frame {
                    frame: frame(0x7FF, &[]),
                    timestamp_ms: None
                },
                SlcanItem::Frame {
                    frame: frame(0x021, &[0xFF]),
                    timestamp_ms: Some(0x1A2B)
                },
            ]
        );
    }

    #[test]
    fn parses_extended_remote_acks_nack_commands() {
        let items = parse_all(b"T1FFFFFFF2ABCD\rr1238\rR000000010\rz\rZ\r\r\x07S8\rV1013\r");
        assert_eq!(
            items[0],
            SlcanItem::Extended {
                id: 0x1FFF_FFFF,
                len: 2,
                data: [0xAB, 0xCD, 0, 0, 0, 0, 0, 0],
                timestamp_ms: None
            }
        );
        assert_eq!(
            items[1],
            SlcanItem::Remote {
                id: 0x123,
                extended: false,
                dlc: 8,
                timestamp_ms: None
            }
        );
        assert_eq!(
            items[2],
            SlcanItem::Remote {
                id: 1,
                extended: true,
                dlc: 0,
                timestamp_ms: None
            }
        );
        assert_eq!(items[3], SlcanItem::Ack(AckKind::Tx));
        assert_eq!(items[4], SlcanItem::Ack(AckKind::TxExtended));
        assert_eq!(items[5], SlcanItem::Ack(AckKind::Ok));
        assert_eq!(items[6], SlcanItem::Nack);
        match items[7] {
            SlcanItem::Command(c) => {
                assert_eq!(c.command(), Some(SlcanCommand::Bitrate(Bitrate::M1)))
            }
            other => panic!("expected command, got {other:?}"),
        }
        match items[8] {
            SlcanItem::Command(c) => {
                assert_eq!(c.as_bytes(), b"V1013");
                assert_eq!(c.command(), None, "a version reply is not a command");
            }
            other => panic!("expected reply line, got {other:?}"),
        }
        assert_eq!(items.len(), 9);
    }

    #[test]
    fn invalid_lines_are_garbage_with_their_length() {
        for (line, n) in [
            (&b"t8000\r"[..], 6),  // ID above 0x7FF
            (b"t1239\r", 6),       // DLC 9
            (b"t1232AAB\r", 9),    // odd number of data digits
            (b"t1232AABBC\r", 11), // 1-digit trailer is no timestamp
            (b"t1232AXBB\r", 10),  // not hex
            (b"T200000000\r", 11), // ID above 29 bits
            (b"x\r", 2),           // unknown letter
            (b"t12\x07", 4),       // BEL inside a line
            (b"d1230\r", 6),       // CAN FD is not classic SLCAN
        ] {
            assert_eq!(
                parse_all(line),
                vec![SlcanItem::Garbage { bytes: n }],
                "{line:?}"
            );
        }
    }

    #[test]
    fn resyncs_after_garbage_and_overlong_lines() {
        let mut input = b"garbage \xff\x00 ... \r".to_vec();
        input.extend_from_slice(&[b'7'; 100]);
        input.extend_from_slice(b"\rt1232AABB\r");
        let items = parse_all(&input);
        assert_eq!(
            items,
            vec![
                SlcanItem::Garbage { bytes: 16 },
                SlcanItem::Garbage { bytes: 101 },
                SlcanItem::Frame {
                    frame: frame(0x123, &[0xAA, 0xBB]),
                    timestamp_ms: None
                },
            ]
        );
    }

    #[test]
    fn leading_lf_is_skipped() {
        assert_eq!(
            parse_all(b"\nt0010\r\n"),
            vec![SlcanItem::Frame {
                frame: frame(1, &[]),
                timestamp_ms: None
            }]
        );
    }

    #[test]
    fn items_remaining_returns_unparsed_bytes() {
        let mut p = LineParser::new();
        let mut it = p.push(b"z\rt0010\r");
        assert_eq!(it.next(), Some(SlcanItem::Ack(AckKind::Tx)));
        assert_eq!(it.remaining(), b"t0010\r");
    }

    #[test]
    fn bitrate_codes() {
        assert_eq!(Bitrate::default(), Bitrate::M1);
        assert_eq!(Bitrate::M1.code(), 8);
        assert_eq!(Bitrate::from_code(6), Some(Bitrate::K500));
        assert_eq!(Bitrate::from_code(9), None);
        assert_eq!(Bitrate::from_bits_per_s(125_000), Some(Bitrate::K125));
        assert_eq!(Bitrate::from_bits_per_s(750_000), Some(Bitrate::K800));
        assert_eq!(Bitrate::from_bits_per_s(83_300), None);
        for code in 0..9 {
            let b = Bitrate::from_code(code).expect("code 0..=8");
            assert_eq!(Bitrate::from_bits_per_s(b.bits_per_s()), Some(b));
        }
    }

    fn any_command() -> impl Strategy<Value = SlcanCommand> {
        prop_oneof![
            Just(SlcanCommand::Open),
            Just(SlcanCommand::ListenOnly),
            Just(SlcanCommand::Close),
            (0u8..9).prop_map(|c| SlcanCommand::Bitrate(Bitrate::from_code(c).unwrap_or_default())),
            any::<(u8, u8)>().prop_map(|(btr0, btr1)| SlcanCommand::BitTiming { btr0, btr1 }),
            Just(SlcanCommand::Version),
            Just(SlcanCommand::VersionDetail),
            Just(SlcanCommand::SerialNumber),
            Just(SlcanCommand::StatusFlags),
            any::<bool>().prop_map(SlcanCommand::Timestamps),
            any::<u32>().prop_map(SlcanCommand::AcceptanceCode),
            any::<u32>().prop_map(SlcanCommand::AcceptanceMask),
            any::<bool>().prop_map(SlcanCommand::AutoPoll),
            (0u8..10).prop_map(SlcanCommand::FilterMode),
            (0u8..10).prop_map(SlcanCommand::UartBaud),
            (0u8..10).prop_map(SlcanCommand::AutoStartup),
            Just(SlcanCommand::Poll),
            Just(SlcanCommand::PollAll),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn every_std_frame_round_trips(
            id in 0u16..=0x7FF,
            data in proptest::collection::vec(any::<u8>(), 0..=8),
            ts in proptest::option::of(any::<u16>()),
            lower in any::<bool>(),
        ) {
            let f = frame(id, &data);
            let mut out = Vec::new();
            format_frame(&f, ts, &mut out);
            prop_assert_eq!(out.len(), 6 + 2 * data.len() + if ts.is_some() { 4 } else { 0 });
            if lower {
                out[1..].make_ascii_lowercase();
            }
            prop_assert_eq!(parse_all(&out), vec![SlcanItem::Frame { frame: f, timestamp_ms: ts }]);
        }

        #[test]
        fn every_command_round_trips(cmd in any_command()) {
            let mut out = Vec::new();
            cmd.format(&mut out);
            let items = parse_all(&out);
            prop_assert_eq!(items.len(), 1);
            match items[0] {
                SlcanItem::Command(line) => prop_assert_eq!(line.command(), Some(cmd)),
                other => prop_assert!(false, "{:?} parsed as {:?}", cmd, other),
            }
        }

        #[test]
        fn arbitrary_bytes_never_panic_and_stay_bounded(
            bytes in proptest::collection::vec(any::<u8>(), 0..4096),
        ) {
            let mut p = LineParser::new();
            let mut garbage = 0usize;
            for item in p.push(&bytes) {
                if let SlcanItem::Garbage { bytes } = item {
                    garbage += bytes;
                }
                prop_assert!(p_len_ok(&item));
            }
            prop_assert!(p.buffered_len() <= MAX_LINE_LEN);
            // Garbage accounting never exceeds what was fed in.
            prop_assert!(garbage <= bytes.len());
        }

        #[test]
        fn resyncs_after_arbitrary_garbage(
            junk in proptest::collection::vec(any::<u8>(), 0..512),
            id in 0u16..=0x7FF,
            data in proptest::collection::vec(any::<u8>(), 0..=8),
        ) {
            let f = frame(id, &data);
            let mut input = junk;
            input.push(b'\r');
            format_frame(&f, None, &mut input);
            let items = parse_all(&input);
            prop_assert_eq!(
                items.last().copied(),
                Some(SlcanItem::Frame { frame: f, timestamp_ms: None })
            );
        }
    }

    fn p_len_ok(item: &SlcanItem) -> bool {
        match item {
            SlcanItem::Command(c) => c.as_bytes().len() <= MAX_LINE_LEN,
            SlcanItem::Frame { frame, .. } => frame.dlc() <= 8,
            SlcanItem::Extended { len, .. } | SlcanItem::Remote { dlc: len, .. } => *len <= 8,
            _ => true,
        }
    }

    #[test]
    fn parser_state_is_fixed_size() {
        // No heap fields: the whole state is the line buffer plus two words.
        assert!(core::mem::size_of::<LineParser>() <= MAX_LINE_LEN + 3 * 8);
    }
}
