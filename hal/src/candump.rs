//! Reading candump log files: the lines [`crate::recorder`] writes and those of can-utils'
//! `candump -l` / `-L` (also read and written by python-can's `CanutilsLogReader`/`Writer`).
//!
//! ```text
//!   file / any BufRead ──CandumpReader (bounded lines)──▶ parse_line ──▶ LogEntry
//!                                                             └──▶ CandumpError { line, .. }
//! ```
//!
//! One line per frame, `(seconds.fraction) iface FRAME [R|T]`:
//!
//! | `FRAME`                 | meaning                                                      |
//! |-------------------------|--------------------------------------------------------------|
//! | `123#DEADBEEF`          | standard (11-bit) data frame, 0–8 bytes (`.` between bytes ok) |
//! | `1ABCDEF0#0102`         | extended (29-bit) data frame: 8 hex digits of ID             |
//! | `123#R`, `123#R4`       | remote frame, with its DLC when not 0 (`R8_D`: raw DLC 13)    |
//! | `…#1122334455667788_D`  | 8 bytes with a raw DLC 9–15 (accepted; the raw DLC is dropped) |
//! | `123##1…`               | CAN FD: refused ([`LineError::CanFd`]), the bus is classic CAN |
//! | `20000080#…`            | error frame (ID with `CAN_ERR_FLAG`): refused               |
//!
//! The optional last token is candump `-x`'s direction, `R` (received) or `T` (sent). Hex is
//! accepted in either case; runs of spaces or tabs separate tokens (candump pads interface
//! names); blank lines are skipped; a `\r` before the newline is ignored.
//!
//! Nothing here panics on any input, and the reader never holds more than
//! [`MAX_LINE_LEN`] bytes of a line: a longer line is skipped to its newline and reported as
//! [`LineError::TooLong`]. Every error carries the 1-based line number. A bad line does not
//! stop the [`CandumpReader`]: the caller decides whether to skip it ([`Iterator::flatten`]
//! style) or stop ([`read_file`], [`parse_str`] stop at the first error).
//!
//! [`format_entry`] writes the canonical form back; for a standard frame with a whole-µs
//! timestamp and no direction it is byte-for-byte [`crate::recorder::format_line`].

use std::fmt::Write as _;
use std::io::{self, BufRead};
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::error::HalError;
use crate::frame::{CanFrame, MAX_STD_ID};
use crate::slcan::codec::{hex_val, parse_hex};

/// Longest line (without its newline) the reader keeps. The longest classic line is far
/// shorter: 22 bytes of timestamp with nanoseconds, a 16-byte interface name, an 8-digit ID,
/// 23 bytes of dotted data, a raw DLC and a direction, with their separators: about 80 bytes.
pub const MAX_LINE_LEN: usize = 256;

/// Largest 29-bit identifier.
pub const MAX_EXT_ID: u32 = 0x1FFF_FFFF;

/// Linux `CAN_ERR_FLAG`: an 8-digit ID with this bit is an error frame.
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// Longest interface name accepted (Linux allows 15 bytes; python-can channel names such as
/// `PCAN_USBBUS1` are longer). Keeps every canonical line well under [`MAX_LINE_LEN`].
pub const MAX_IFACE_LEN: usize = 64;

/// Longest excerpt of a bad token quoted in an error.
const EXCERPT_LEN: usize = 32;

/// Which way a frame went, where the log says (candump `-x`: `R` received, `T` sent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    Rx,
    Tx,
}

/// The frame of one log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LogFrame {
    /// A standard (11-bit) data frame: what the eodtune protocol uses.
    Standard(CanFrame),
    /// A 29-bit data frame (other traffic on the bus).
    Extended { id: u32, len: u8, data: [u8; 8] },
    /// A remote (RTR) frame.
    Remote { id: u32, extended: bool, dlc: u8 },
}

impl LogFrame {
    /// The identifier (11 or 29 bits).
    pub fn id(&self) -> u32 {
        match self {
            LogFrame::Standard(f) => f.raw_id(),
            LogFrame::Extended { id, .. } | LogFrame::Remote { id, .. } => *id,
        }
    }

    /// Whether the identifier is a 29-bit one.
    pub fn is_extended(&self) -> bool {
        match self {
            LogFrame::Standard(f) => f.is_extended(),
            LogFrame::Extended { .. } => true,
            LogFrame::Remote { extended, .. } => *extended,
        }
    }

    /// The payload (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        match self {
            LogFrame::Standard(f) => f.data(),
            LogFrame::Extended { len, data, .. } => &data[..usize::from(*len)],
            LogFrame::Remote { .. } => &[],
        }
    }

    /// The frame as the rest of the HAL sees frames: standard data frames only.
    pub fn can_frame(&self) -> Option<CanFrame> {
        match self {
            LogFrame::Standard(f) => Some(*f),
            _ => None,
        }
    }

    /// Any data frame, standard or extended, as a [`CanFrame`] (`None` for a remote frame).
    pub fn data_frame(&self) -> Option<CanFrame> {
        match self {
            LogFrame::Standard(f) => Some(*f),
            LogFrame::Extended { id, len, data } => {
                CanFrame::new_extended(*id, &data[..usize::from(*len).min(8)]).ok()
            }
            LogFrame::Remote { .. } => None,
        }
    }
}

/// One parsed log line.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LogEntry {
    /// 1-based line number in the log.
    pub line: usize,
    /// Time since the Unix epoch, as logged (candump writes µs; up to ns is kept).
    pub since_epoch: Duration,
    /// Interface name (`can0`, `vcan0`, `slcan0`, …).
    pub iface: String,
    pub frame: LogFrame,
    /// `R`/`T` when the log has candump `-x` directions.
    pub direction: Option<Direction>,
}

impl LogEntry {
    /// The timestamp as a `SystemTime` (`None` only if it does not fit one).
    pub fn time(&self) -> Option<SystemTime> {
        UNIX_EPOCH.checked_add(self.since_epoch)
    }
}

/// What is wrong with one line.
#[derive(Debug, Clone, PartialEq, Eq, Hash, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    #[error("line is longer than {max} bytes ({len_bytes}); is this a candump log?", max = MAX_LINE_LEN)]
    TooLong { len_bytes: usize },
    #[error(
        "expected a timestamp `(seconds.fraction)` such as `(1700000000.123456)`, found `{found}`"
    )]
    Timestamp { found: String },
    #[error(
        "expected an interface name (printable ASCII, at most {max} bytes) after the timestamp, found `{found}`",
        max = MAX_IFACE_LEN
    )]
    Interface { found: String },
    #[error("no frame after the interface name: expected `ID#DATA`")]
    MissingFrame,
    #[error("expected a frame `ID#DATA`, found `{found}` (no `#`)")]
    NoHash { found: String },
    #[error("CAN ID `{found}`: expected 3 hex digits (standard) or 8 (extended)")]
    Id { found: String },
    #[error("CAN ID {id:#x} does not fit its {bits}-bit format")]
    IdRange { id: u32, bits: u8 },
    #[error("error frame (ID {id:#010x}): only data and remote frames are read")]
    ErrorFrame { id: u32 },
    #[error("CAN FD frame (`##`): only classic CAN frames are read")]
    CanFd,
    #[error("remote frame `{found}`: expected `R`, `R` + a DLC 0–8, or `R8_` + a raw DLC 9–F")]
    Remote { found: String },
    #[error(
        "data `{found}`: expected pairs of hex digits, at most 8 bytes, optionally `_` + a raw DLC 9–F after 8 bytes"
    )]
    Data { found: String },
    #[error("unexpected `{found}` after the frame (only a direction `R` or `T` may follow)")]
    Trailing { found: String },
}

/// Why reading a log failed, with the 1-based line number.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CandumpError {
    #[error("candump log line {line}: {error}")]
    Line {
        line: usize,
        #[source]
        error: LineError,
    },
    #[error("reading the candump log at line {line}: {source}")]
    Io {
        line: usize,
        #[source]
        source: io::Error,
    },
}

impl CandumpError {
    /// The 1-based line number the error is about.
    pub fn line(&self) -> usize {
        match self {
            CandumpError::Line { line, .. } | CandumpError::Io { line, .. } => *line,
        }
    }
}

impl From<CandumpError> for HalError {
    fn from(e: CandumpError) -> Self {
        match e {
            CandumpError::Line { .. } => HalError::Malformed(e.to_string()),
            CandumpError::Io { line, source } => {
                HalError::io(format!("reading a candump log at line {line}"), source)
            }
        }
    }
}

fn excerpt(bytes: &[u8]) -> String {
    let cut = &bytes[..bytes.len().min(EXCERPT_LEN)];
    let mut s = String::from_utf8_lossy(cut).into_owned();
    if bytes.len() > EXCERPT_LEN {
        s.push('…');
    }
    s
}

/// `(seconds.fraction)`: 1–20 digits of seconds (fitting a u64), 1–9 digits of fraction.
fn parse_timestamp(token: &[u8]) -> Option<Duration> {
    let inner = token.strip_prefix(b"(")?.strip_suffix(b")")?;
    let dot = inner.iter().position(|&c| c == b'.')?;
    let (sec, frac) = (&inner[..dot], &inner[dot + 1..]);
    let digits =
        |d: &[u8], max: usize| !d.is_empty() && d.len() <= max && d.iter().all(u8::is_ascii_digit);
    if !digits(sec, 20) || !digits(frac, 9) {
        return None;
    }
    let secs = sec.iter().try_fold(0u64, |acc, &c| {
        acc.checked_mul(10)?.checked_add(u64::from(c - b'0'))
    })?;
    let mut nanos = frac
        .iter()
        .fold(0u32, |acc, &c| acc * 10 + u32::from(c - b'0'));
    for _ in frac.len()..9 {
        nanos *= 10;
    }
    Some(Duration::new(secs, nanos))
}

/// A raw DLC digit 9..=F after `_`.
fn parse_raw_dlc(suffix: &[u8]) -> Option<u8> {
    match suffix {
        [b'_', c] => hex_val(*c).filter(|v| (9..=15).contains(v)),
        _ => None,
    }
}

fn parse_remote(id: u32, extended: bool, rest: &[u8]) -> Result<LogFrame, LineError> {
    let bad = || LineError::Remote {
        found: excerpt(rest),
    };
    // `rest` starts after the `R`.
    let dlc = match rest {
        [] => 0,
        [d @ b'0'..=b'8'] => d - b'0',
        [b'8', raw @ ..] if parse_raw_dlc(raw).is_some() => 8,
        _ => return Err(bad()),
    };
    Ok(LogFrame::Remote { id, extended, dlc })
}

fn parse_data(rest: &[u8]) -> Result<([u8; 8], usize), LineError> {
    let bad = || LineError::Data {
        found: excerpt(rest),
    };
    let mut data = [0u8; 8];
    let mut len = 0usize;
    let mut i = 0usize;
    while i < rest.len() {
        match rest[i] {
            b'.' => i += 1,
            b'_' if len == 8 => {
                parse_raw_dlc(&rest[i..]).ok_or_else(bad)?;
                break;
            }
            hi => {
                let lo = *rest.get(i + 1).ok_or_else(bad)?;
                let byte = (hex_val(hi).ok_or_else(bad)? << 4) | hex_val(lo).ok_or_else(bad)?;
                *data.get_mut(len).ok_or_else(bad)? = byte;
                len += 1;
                i += 2;
            }
        }
    }
    Ok((data, len))
}

fn parse_frame(token: &[u8]) -> Result<LogFrame, LineError> {
    let Some(hash) = token.iter().position(|&c| c == b'#') else {
        return Err(LineError::NoHash {
            found: excerpt(token),
        });
    };
    let (id_digits, rest) = (&token[..hash], &token[hash + 1..]);
    let bad_id = || LineError::Id {
        found: excerpt(id_digits),
    };
    let id = parse_hex(id_digits).ok_or_else(bad_id)?;
    let extended = match id_digits.len() {
        3 => false,
        8 => true,
        _ => return Err(bad_id()),
    };
    if extended && id & CAN_ERR_FLAG != 0 {
        return Err(LineError::ErrorFrame { id });
    }
    let max = if extended {
        MAX_EXT_ID
    } else {
        u32::from(MAX_STD_ID)
    };
    if id > max {
        return Err(LineError::IdRange {
            id,
            bits: if extended { 29 } else { 11 },
        });
    }
    match rest.first() {
        Some(b'#') => return Err(LineError::CanFd),
        Some(b'R' | b'r') => return parse_remote(id, extended, &rest[1..]),
        _ => {}
    }
    let (data, len) = parse_data(rest)?;
    if extended {
        Ok(LogFrame::Extended {
            id,
            len: len as u8,
            data,
        })
    } else {
        let frame = CanFrame::new(id as u16, &data[..len]).map_err(|_| bad_id())?;
        Ok(LogFrame::Standard(frame))
    }
}

/// Parse one line (without its newline) numbered `line`; `Ok(None)` for a blank line.
pub fn parse_line(line: usize, bytes: &[u8]) -> Result<Option<LogEntry>, CandumpError> {
    parse_fields(bytes)
        .map_err(|error| CandumpError::Line { line, error })
        .map(|fields| {
            fields.map(|(since_epoch, iface, frame, direction)| LogEntry {
                line,
                since_epoch,
                iface,
                frame,
                direction,
            })
        })
}

type Fields = (Duration, String, LogFrame, Option<Direction>);

fn parse_fields(bytes: &[u8]) -> Result<Option<Fields>, LineError> {
    if bytes.len() > MAX_LINE_LEN {
        return Err(LineError::TooLong {
            len_bytes: bytes.len(),
        });
    }
    let bytes = bytes.strip_suffix(b"\r").unwrap_or(bytes);
    let mut tokens = bytes
        .split(|&c| c == b' ' || c == b'\t')
        .filter(|t| !t.is_empty());
    let Some(ts) = tokens.next() else {
        return Ok(None);
    };
    let since_epoch =
        parse_timestamp(ts).ok_or_else(|| LineError::Timestamp { found: excerpt(ts) })?;
    let iface = match tokens.next() {
        Some(t)
            if t.len() <= MAX_IFACE_LEN
                && t.iter().all(u8::is_ascii_graphic)
                && !t.contains(&b'#') =>
        {
            String::from_utf8_lossy(t).into_owned()
        }
        other => {
            return Err(LineError::Interface {
                found: excerpt(other.unwrap_or_default()),
            });
        }
    };
    let frame = parse_frame(tokens.next().ok_or(LineError::MissingFrame)?)?;
    let direction = match tokens.next() {
        None => None,
        Some(b"R") => Some(Direction::Rx),
        Some(b"T") => Some(Direction::Tx),
        Some(other) => {
            return Err(LineError::Trailing {
                found: excerpt(other),
            });
        }
    };
    if let Some(extra) = tokens.next() {
        return Err(LineError::Trailing {
            found: excerpt(extra),
        });
    }
    Ok(Some((since_epoch, iface, frame, direction)))
}

/// Append the canonical line for `entry`, without the newline: `(sec.usec) iface FRAME`
/// (9 fraction digits when the time is not whole µs), upper-case hex, ` R`/` T` when the
/// entry has a direction. [`parse_line`] reads it back to an equal entry.
pub fn format_entry(out: &mut String, entry: &LogEntry) {
    let t = entry.since_epoch;
    // Writing to a String cannot fail.
    if t.subsec_nanos().is_multiple_of(1000) {
        let _ = write!(out, "({}.{:06}) ", t.as_secs(), t.subsec_micros());
    } else {
        let _ = write!(out, "({}.{:09}) ", t.as_secs(), t.subsec_nanos());
    }
    out.push_str(&entry.iface);
    out.push(' ');
    let f = &entry.frame;
    if f.is_extended() {
        let _ = write!(out, "{:08X}#", f.id());
    } else {
        let _ = write!(out, "{:03X}#", f.id());
    }
    match f {
        LogFrame::Remote { dlc, .. } => {
            out.push('R');
            if *dlc > 0 {
                let _ = write!(out, "{dlc}");
            }
        }
        _ => {
            for b in f.data() {
                let _ = write!(out, "{b:02X}");
            }
        }
    }
    match entry.direction {
        Some(Direction::Rx) => out.push_str(" R"),
        Some(Direction::Tx) => out.push_str(" T"),
        None => {}
    }
}

/// Reads a candump log line by line from any `BufRead`, holding at most [`MAX_LINE_LEN`]
/// bytes of a line. Yields one item per non-blank line: the entry or the line's error; a read
/// error ends the iteration after it is yielded.
#[derive(Debug)]
pub struct CandumpReader<R> {
    inner: R,
    line: usize,
    buf: Vec<u8>,
    done: bool,
}

impl<R: BufRead> CandumpReader<R> {
    pub fn new(inner: R) -> Self {
        CandumpReader {
            inner,
            line: 0,
            buf: Vec::with_capacity(128),
            done: false,
        }
    }

    /// Lines read so far (the number of the last line read).
    pub fn lines_read(&self) -> usize {
        self.line
    }

    /// Read the next line into `buf` (at most `MAX_LINE_LEN + 1` bytes kept); returns the
    /// line's full length, or `None` at the end of the input.
    fn next_line(&mut self) -> io::Result<Option<usize>> {
        self.buf.clear();
        let mut len = 0usize;
        let mut any = false;
        loop {
            let chunk = match self.inner.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if chunk.is_empty() {
                return Ok(any.then_some(len));
            }
            any = true;
            let (part, used, end) = match chunk.iter().position(|&c| c == b'\n') {
                Some(i) => (&chunk[..i], i + 1, true),
                None => (chunk, chunk.len(), false),
            };
            let room = (MAX_LINE_LEN + 1).saturating_sub(self.buf.len());
            self.buf.extend_from_slice(&part[..part.len().min(room)]);
            len = len.saturating_add(part.len());
            self.inner.consume(used);
            if end {
                return Ok(Some(len));
            }
        }
    }
}

impl<R: BufRead> Iterator for CandumpReader<R> {
    type Item = Result<LogEntry, CandumpError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let len = match self.next_line() {
                Ok(Some(len)) => len,
                Ok(None) => {
                    self.done = true;
                    return None;
                }
                Err(source) => {
                    self.done = true;
                    return Some(Err(CandumpError::Io {
                        line: self.line + 1,
                        source,
                    }));
                }
            };
            self.line += 1;
            if len > MAX_LINE_LEN {
                return Some(Err(CandumpError::Line {
                    line: self.line,
                    error: LineError::TooLong { len_bytes: len },
                }));
            }
            match parse_line(self.line, &self.buf) {
                Ok(Some(entry)) => return Some(Ok(entry)),
                Ok(None) => {}
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}

/// Every entry of a log held in memory; stops at the first bad line.
pub fn parse_str(text: &str) -> Result<Vec<LogEntry>, CandumpError> {
    CandumpReader::new(text.as_bytes()).collect()
}

/// Every entry of a log file; stops at the first bad line.
pub fn read_file(path: impl AsRef<Path>) -> Result<Vec<LogEntry>, HalError> {
    let path = path.as_ref();
    let file = std::fs::File::open(path)
        .map_err(|e| HalError::io(format!("opening the candump log {}", path.display()), e))?;
    CandumpReader::new(io::BufReader::new(file))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| match e {
            CandumpError::Line { .. } => HalError::Malformed(format!("{}: {e}", path.display())),
            CandumpError::Io { line, source } => HalError::io(
                format!("reading the candump log {} at line {line}", path.display()),
                source,
            ),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(line: &str) -> Result<LogEntry, LineError> {
        match parse_line(7, line.as_bytes()) {
            Ok(Some(e)) => Ok(e),
            Ok(None) => panic!("{line:?} is blank"),
            Err(CandumpError::Line { line: 7, error }) => Err(error),
            Err(e) => panic!("unexpected {e}"),
        }
    }

    fn std_frame(id: u16, data: &[u8]) -> LogFrame {
        LogFrame::Standard(CanFrame::new(id, data).expect("valid test frame"))
    }

    #[test]
    fn parses_the_can_utils_examples() {
        // can-utils candump -l: `(1700000000.123456) can0 123#DEADBEEF`.
        let e = one("(1700000000.123456) can0 123#DEADBEEF").expect("parses");
        assert_eq!(e.line, 7);
        assert_eq!(e.since_epoch, Duration::new(1_700_000_000, 123_456_000));
        assert_eq!(e.iface, "can0");
        assert_eq!(e.frame, std_frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]));
        assert_eq!(e.direction, None);

        let e = one("(0000000001.000001)  vcan0 1ABCDEF0#0102 T").expect("parses");
        assert_eq!(e.since_epoch, Duration::new(1, 1_000));
        assert_eq!(
            e.frame,
            LogFrame::Extended {
                id: 0x1ABC_DEF0,
                len: 2,
                data: [1, 2, 0, 0, 0, 0, 0, 0]
            }
        );
        assert_eq!(e.direction, Some(Direction::Tx));

        for (line, id, extended, dlc) in [
            ("(1.5) can0 7FF#R", 0x7FF, false, 0),
            ("(1.5) can0 010#r4", 0x010, false, 4),
            ("(1.5) can0 00000001#R8_D", 1, true, 8),
        ] {
            assert_eq!(
                one(line).expect(line).frame,
                LogFrame::Remote { id, extended, dlc },
                "{line}"
            );
        }
        // Dotted data, lower-case hex, raw DLC after 8 bytes, CR LF, empty data.
        assert_eq!(
            one("(2.0) can1 021#01.02.03.04.05.06.07.ff_F\r")
                .expect("parses")
                .frame,
            std_frame(0x021, &[1, 2, 3, 4, 5, 6, 7, 0xFF])
        );
        assert_eq!(
            one("(2.0) can1 101#").expect("parses").frame,
            std_frame(0x101, &[])
        );
    }

    #[test]
    fn every_bad_line_is_a_typed_error() {
        use LineError as E;
        let long = format!("(1.0) can0 123#{}", "0".repeat(MAX_LINE_LEN));
        let long_iface = format!("(1.0) {} 123#", "c".repeat(MAX_IFACE_LEN + 1));
        type Check = fn(&LineError) -> bool;
        let cases: Vec<(&str, Check)> = vec![
            ("1700000000.1 can0 123#", |e| {
                matches!(e, E::Timestamp { .. })
            }),
            ("(1700000000) can0 123#", |e| {
                matches!(e, E::Timestamp { .. })
            }),
            ("(99999999999999999999.0) can0 123#", |e| {
                matches!(e, E::Timestamp { .. })
            }),
            ("(1.0123456789) can0 123#", |e| {
                matches!(e, E::Timestamp { .. })
            }),
            ("(1.0)", |e| matches!(e, E::Interface { .. })),
            ("(1.0) 123#00", |e| matches!(e, E::Interface { .. })),
            (&long_iface, |e| matches!(e, E::Interface { .. })),
            ("(1.0) can0", |e| *e == E::MissingFrame),
            ("(1.0) can0 12300", |e| matches!(e, E::NoHash { .. })),
            ("(1.0) can0 1234#00", |e| matches!(e, E::Id { .. })),
            ("(1.0) can0 12G#00", |e| matches!(e, E::Id { .. })),
            ("(1.0) can0 800#00", |e| {
                *e == E::IdRange {
                    id: 0x800,
                    bits: 11,
                }
            }),
            ("(1.0) can0 40000000#00", |e| {
                matches!(e, E::IdRange { bits: 29, .. })
            }),
            ("(1.0) can0 20000080#0000000000000000", |e| {
                *e == E::ErrorFrame { id: 0x2000_0080 }
            }),
            ("(1.0) can0 123##1DEADBEEF", |e| *e == E::CanFd),
            ("(1.0) can0 123#R9", |e| matches!(e, E::Remote { .. })),
            ("(1.0) can0 123#R4_D", |e| matches!(e, E::Remote { .. })),
            ("(1.0) can0 123#ABC", |e| matches!(e, E::Data { .. })),
            ("(1.0) can0 123#0102030405060708AA", |e| {
                matches!(e, E::Data { .. })
            }),
            ("(1.0) can0 123#0102_D", |e| matches!(e, E::Data { .. })),
            ("(1.0) can0 123#0102030405060708_8", |e| {
                matches!(e, E::Data { .. })
            }),
            ("(1.0) can0 123#00 X", |e| matches!(e, E::Trailing { .. })),
            ("(1.0) can0 123#00 R extra", |e| {
                matches!(e, E::Trailing { .. })
            }),
            (&long, |e| matches!(e, E::TooLong { .. })),
        ];
        for (line, ok) in cases {
            let err = one(line).expect_err(line);
            assert!(ok(&err), "{line:?}: {err:?}");
            assert!(err.to_string().len() < 200, "{err}");
        }
    }

    #[test]
    fn reader_numbers_lines_skips_blanks_and_bounds_long_lines() {
        let mut text = String::from("(1.0) can0 010#00\n\n   \n(2.0) can0 oops\n");
        text.push_str(&"x".repeat(10 * MAX_LINE_LEN));
        text.push_str("\n(3.0) can0 011#\n(4.0) can0 020#01");
        let items: Vec<_> = CandumpReader::new(text.as_bytes()).collect();
        let lines: Vec<(usize, bool)> = items
            .iter()
            .map(|r| match r {
                Ok(e) => (e.line, true),
                Err(e) => (e.line(), false),
            })
            .collect();
        assert_eq!(
            lines,
            [(1, true), (4, false), (5, false), (6, true), (7, true)]
        );
        match &items[2] {
            Err(CandumpError::Line {
                error: LineError::TooLong { len_bytes },
                ..
            }) => assert_eq!(*len_bytes, 10 * MAX_LINE_LEN),
            other => panic!("{other:?}"),
        }
        assert!(parse_str(&text).is_err());
    }

    #[test]
    fn format_entry_is_the_recorder_line_and_round_trips() {
        let f = CanFrame::new(0x010, &[1, 2, 3, 4, 5, 6, 7, 8]).expect("valid");
        let t = Duration::new(1_765_630_000, 123_456_000);
        let mut rec = String::new();
        crate::recorder::format_line(&mut rec, UNIX_EPOCH + t, "can0", &f);
        let entry = one(&rec).expect("recorder line parses");
        let mut out = String::new();
        format_entry(&mut out, &entry);
        assert_eq!(out, rec);

        for line in [
            "(1.000000001) can0 1FFFFFFF#0102 R",
            "(0.000000) x 7FF#R8 T",
            "(18446744073709551615.999999999) slcan0 00000000#",
        ] {
            let e = one(line).expect(line);
            let mut out = String::new();
            format_entry(&mut out, &e);
            assert_eq!(out, line);
        }
    }
}
