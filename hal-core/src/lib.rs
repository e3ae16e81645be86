//! # hal-core — the portable core of the eodtune HAL
//!
//! Everything of the HAL that needs no operating system, built `#![no_std]` with `alloc`:
//!
//! * [`types`]: the physical-unit [`Hal`] trait and the values it moves ([`TickSample`],
//!   [`PhaseRefs`], [`NodeStatus`], ...).
//! * [`frame`]: [`CanFrame`], a classic CAN frame as a plain value.
//! * [`error`]: [`HalError`], the one error type of every backend, and its [`ErrorKind`].
//! * [`io`]: the [`FrameIo`] trait every backend implements, and [`RxFrame`].
//! * [`time`]: [`Timestamp`] (a receive time on the wall clock, as time since the UNIX
//!   epoch) and [`MonotonicClock`] (the gateway's deadline clock).
//! * [`protocol`]: the codec for `docs/protocol.dbc`: raw counts live only there.
//! * [`slcan`]: the sans-IO SLCAN line codec and the adapter emulation.
//! * [`gateway`]: [`Gateway`](gateway::Gateway), the [`Hal`] over any [`FrameIo`].
//!
//! The operating-system backends (SocketCAN, SLCAN over a serial port, the in-process
//! loopback, the recorder, the candump reader) live in the `hal` crate, which re-exports this
//! one at the same paths (`hal::protocol`, `hal::gateway::Gateway`, `hal::slcan::LineParser`,
//! ...).
//!
//! ## Features
//!
//! * `std` (default): conversions from and to std's clocks and errors — `Timestamp::now`,
//!   `From<std::time::SystemTime>` and back, `HalError::io` over `std::io::Error`,
//!   `time::std_monotonic` (a [`MonotonicClock`] on `std::time::Instant`) and `Gateway::new`
//!   on it. It only adds items: without it the crate has the same types, and a gateway is built
//!   with [`Gateway::with_clock`](gateway::Gateway::with_clock) on the target's own monotonic
//!   clock. (With it the codec rounds with std's `f64::round`; without it with its own exact
//!   rounding, checked bit for bit against std's.)
#![no_std]
// Library code returns typed errors; only tests may unwrap or expect.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

extern crate alloc;
#[cfg(any(feature = "std", test))]
extern crate std;

pub mod error;
pub mod frame;
pub mod gateway;
pub mod io;
mod math;
pub mod protocol;
pub mod slcan;
pub mod time;
pub mod types;

pub use error::{Error, ErrorKind, HalError};
pub use frame::CanFrame;
pub use io::{FrameIo, RxFrame};
pub use time::{MonotonicClock, Timestamp};
pub use types::{
    Axis, AxisSample, FS_HZ, Hal, HalStats, NodeState, NodeStatus, PhaseRefs, TS_S, TickSample,
};
