//! # hal — the eodtune hardware abstraction layer
//!
//! What the tuner sees of the director: read the next 512 Hz tick of samples (gyro fine and
//! coarse channel in rad/s, resolver angle in rad, both axes), write an axis's two phase
//! current references in volts, arm/disarm the drive, read the I/O node's status.
//!
//! Data flows in two layers:
//!
//! ```text
//!   tuner ──Hal──▶ Gateway ──FrameIo──▶ backend (SocketCAN | SLCAN serial | loopback)
//!                  (codec, clamp,        └─ optionally wrapped in Recorder (candump log)
//!                   arm, zero on drop)
//! ```
//!
//! * [`io::FrameIo`] moves raw CAN frames ([`frame::CanFrame`]); every backend implements it.
//! * [`protocol`] is the codec for `docs/protocol.dbc`: raw counts live only there.
//! * [`candump`] reads candump logs (the recorder's and can-utils') back into frames.
//! * [`gateway::Gateway`] implements the physical-unit [`Hal`] trait over any `FrameIo`,
//!   and enforces the limits that sit *below* the algorithm: references clamped to ±10 V
//!   (and counted), drive enable refused until armed, zero current with enable cleared when
//!   dropped.
//!
//! ## Two crates
//!
//! ```text
//!   hal       SocketCAN · SLCAN serial host · loopback · Recorder · candump · fault · iface
//!    └─ hal-core (#![no_std] + alloc, re-exported here at the same paths)
//!         types · frame · error · io · time · protocol · slcan::{codec, device} · gateway
//! ```
//!
//! The modules [`types`], [`frame`], [`error`], [`io`], [`time`], [`protocol`], [`gateway`]
//! and [`slcan::codec`] / [`slcan::device`] are `hal_core`'s, re-exported: a `hal::HalError` is
//! a `hal_core::HalError`, and code written against `hal` needs nothing else. This crate adds
//! what needs the operating system. Receive times are [`Timestamp`]s (time since the UNIX
//! epoch); `Timestamp::now()`, `SystemTime::from(timestamp)` and `Timestamp::from(system_time)`
//! convert. [`Gateway::new`](gateway::Gateway::new) measures `read_tick`'s deadline on
//! `std::time::Instant`.
// Library code returns typed errors; only tests may unwrap or expect.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

// The portable core, at the paths it always had here.
pub use hal_core::{error, frame, gateway, io, protocol, time, types};

pub mod candump;
pub mod fault;
pub mod iface;
pub mod loopback;
pub mod recorder;
pub mod slcan;
pub mod socketcan;

pub use error::{Error, ErrorKind, HalError};
pub use frame::CanFrame;
pub use io::{FrameIo, RxFrame};
pub use time::{MonotonicClock, Timestamp};
pub use types::{
    Axis, AxisSample, FS_HZ, Hal, HalStats, NodeState, NodeStatus, PhaseRefs, TS_S, TickSample,
};
