//! SLCAN (Lawicel ASCII CAN over a serial line), the portable half: the line codec both ends
//! share and the adapter emulation. The host backend over a serial port (`SlcanIo`) is the
//! `hal` crate's.
//!
//! * [`codec`]: [`format_frame`] and [`LineParser`] — no I/O, no heap, never panics.
//! * [`SlcanDevice`]: a sans-IO adapter: `handle_bytes` from the host, `poll_event`,
//!   `poll_output`, `encode_rx_frame` for frames from the bus.

pub mod codec;
pub mod device;

pub use codec::{
    AckKind, Bitrate, CommandLine, LineParser, MAX_LINE_LEN, SlcanCommand, SlcanItem, format_frame,
};
pub use device::{DeviceCounters, DeviceEvent, SlcanDevice};
