//! SLCAN (Lawicel ASCII CAN over a serial line): the host backend and the adapter emulation.
//!
//! ```text
//!   SlcanIo (FrameIo) ──serial port / pty──▶ adapter: a real CANable/CANtact, or SlcanDevice
//!        │                                      (the emulator's end of a pty)
//!        └── both sides share the sans-IO line codec: format_frame, LineParser
//! ```
//!
//! * [`codec`]: [`format_frame`] and [`LineParser`] — no I/O, no heap, never panics.
//! * [`SlcanIo`]: opens a port, runs `C`, `Sn`, optional `Z1`, `O` without requiring
//!   acknowledgements, sends `t` lines, and returns received standard frames stamped with the
//!   host's read time (adapter `Z1` stamps wrap every 60 s: they appear only in
//!   [`SlcanCounters::last_adapter_timestamp_ms`] and traces).
//! * [`SlcanDevice`]: a sans-IO adapter: `handle_bytes` from the host, `poll_event`,
//!   `poll_output`, `encode_rx_frame` for frames from the bus.
//!
//! [`codec`] and [`device`] are `hal_core::slcan`'s (portable, `no_std`), re-exported here;
//! [`host`] needs a serial port.

pub use hal_core::slcan::{codec, device};
pub mod host;

pub use codec::{
    AckKind, Bitrate, CommandLine, LineParser, MAX_LINE_LEN, SlcanCommand, SlcanItem, format_frame,
};
pub use device::{DeviceCounters, DeviceEvent, SlcanDevice};
pub use host::{DEFAULT_TTY_BAUD, SlcanConfig, SlcanCounters, SlcanIo};
