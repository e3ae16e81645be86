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
// Library code returns typed errors; only tests may unwrap or expect.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod error;
pub mod frame;
pub mod io;
pub mod types;

pub mod candump;
pub mod fault;
pub mod gateway;
pub mod iface;
pub mod loopback;
pub mod protocol;
pub mod recorder;
pub mod slcan;
pub mod socketcan;

pub use error::{Error, ErrorKind, HalError};
pub use frame::CanFrame;
pub use io::{FrameIo, RxFrame};
pub use types::{
    Axis, AxisSample, FS_HZ, Hal, HalStats, NodeState, NodeStatus, PhaseRefs, TS_S, TickSample,
};
