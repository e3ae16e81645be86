//! The physical-unit HAL trait the tuner runs against.

use alloc::format;
use alloc::string::String;
use core::time::Duration;

use crate::error::HalError;
use crate::time::Timestamp;

/// Controller rate, Hz (docs/MODEL.md §1).
pub const FS_HZ: f64 = 512.0;
/// Controller period, s.
pub const TS_S: f64 = 1.0 / FS_HZ;

/// One of the two pedestal axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Axis {
    Az,
    El,
}

impl Axis {
    pub const ALL: [Axis; 2] = [Axis::Az, Axis::El];

    /// 0 for azimuth, 1 for elevation.
    pub fn index(self) -> usize {
        match self {
            Axis::Az => 0,
            Axis::El => 1,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Axis::Az => "az",
            Axis::El => "el",
        }
    }
}

impl core::fmt::Display for Axis {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

impl core::str::FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "az" | "azimuth" => Ok(Axis::Az),
            "el" | "elevation" => Ok(Axis::El),
            other => Err(format!("unknown axis {other:?} (expected az or el)")),
        }
    }
}

/// One axis' sensor readings at one tick, in physical units.
///
/// `gyro_fine_rad_s` is the fine A/D channel already divided by its gain of 4, so both gyro
/// fields estimate the same inertial rate (docs/MODEL.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisSample {
    pub gyro_fine_rad_s: f64,
    pub gyro_coarse_rad_s: f64,
    /// Resolver angle relative to the deck, in [0, 2π).
    pub resolver_rad: f64,
}

/// Both axes' readings of one 512 Hz tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    /// The I/O node's tick counter (wraps at 65536).
    pub tick: u16,
    pub az: AxisSample,
    pub el: AxisSample,
    /// Receive time of the tick's last frame, where the backend knows it.
    pub rx_time: Option<Timestamp>,
}

impl TickSample {
    pub fn axis(&self, axis: Axis) -> &AxisSample {
        match axis {
            Axis::Az => &self.az,
            Axis::El => &self.el,
        }
    }
}

/// One axis' phase current references (commutated), in volts over the ±10 V D/A range.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseRefs {
    pub i_r_ref_volts: f64,
    pub i_s_ref_volts: f64,
    /// Drive enable (flag bit 0 in the command frame).
    pub enable: bool,
}

impl PhaseRefs {
    /// Zero current, drive disabled.
    pub const ZERO: PhaseRefs = PhaseRefs {
        i_r_ref_volts: 0.0,
        i_s_ref_volts: 0.0,
        enable: false,
    };
}

/// `NODE_STATUS.state`, from the value table of `docs/protocol.dbc`
/// (`VAL_ 256 state 0 "idle" 1 "running" 2 "fault"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum NodeState {
    /// Drive disabled, no fault.
    #[default]
    Idle,
    /// Drive enabled.
    Running,
    /// A fault latched (watchdog trip, end stop).
    Fault,
    /// A value the DBC does not define (a newer node, a corrupted frame): kept, not guessed.
    Other(u8),
}

impl NodeState {
    /// The signal's raw value.
    pub const fn raw(self) -> u8 {
        match self {
            NodeState::Idle => 0,
            NodeState::Running => 1,
            NodeState::Fault => 2,
            NodeState::Other(v) => v,
        }
    }

    /// The state a raw value stands for.
    pub const fn from_raw(v: u8) -> Self {
        match v {
            0 => NodeState::Idle,
            1 => NodeState::Running,
            2 => NodeState::Fault,
            v => NodeState::Other(v),
        }
    }

    /// The DBC's name of the state (`idle`, `running`, `fault`; `undefined` otherwise).
    pub const fn name(self) -> &'static str {
        match self {
            NodeState::Idle => "idle",
            NodeState::Running => "running",
            NodeState::Fault => "fault",
            NodeState::Other(_) => "undefined",
        }
    }
}

impl core::fmt::Display for NodeState {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            NodeState::Other(v) => write!(f, "undefined ({v})"),
            s => f.write_str(s.name()),
        }
    }
}

/// The I/O node's last status frame, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeStatus {
    pub state: NodeState,
    pub fault_watchdog: bool,
    pub fault_end_stop: bool,
    pub fault_overrun: bool,
    pub fault_cmd_rejected: bool,
    pub overrun_count: u16,
    pub rejected_count: u16,
    pub watchdog_count: u16,
}

/// Counters kept by the gateway below the algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HalStats {
    /// References outside ±10 V that were clamped before sending.
    pub clamped_refs: u64,
    /// Non-finite references replaced by zero before sending.
    pub non_finite_refs: u64,
    /// Frames received that did not decode (unknown ID, wrong DLC).
    pub malformed_frames: u64,
    /// Ticks abandoned because one axis' sensor frame never arrived.
    pub incomplete_ticks: u64,
    /// Sensor frames refused as implausible (gyro channels disagreeing, resolver jumping):
    /// corrupted on the line. Only with `Gateway::set_sensor_check`.
    pub implausible_frames: u64,
    /// Sensor frames discarded as duplicates of the tick just delivered, stragglers, or
    /// backlog flushed by a resync.
    pub stale_frames: u64,
    /// Tick-counter discontinuities (e.g. a restarted I/O node) confirmed and followed.
    pub discontinuities_followed: u64,
    /// Complete ticks outside the sequence that were not confirmed and were discarded
    /// (corruption that happened to complete a tick, a single odd tick).
    pub discontinuities_rejected: u64,
    pub frames_sent: u64,
    pub frames_received: u64,
}

/// What the tuner needs of the I/O node: read a tick, write an axis, write zero.
///
/// Implementations must clamp references to ±10 V, refuse `enable` where the backend drives
/// hardware and has not been armed, and leave zero current with enable cleared when dropped.
/// Arming, the node's status and the link statistics are the gateway's own API
/// ([`Gateway::arm`](crate::gateway::Gateway::arm), ...): the algorithms never arm anything.
pub trait Hal {
    /// Block until the next complete tick (both axes' sensor frames) or `timeout`
    /// (error of kind `Timeout`).
    fn read_tick(&mut self, timeout: Duration) -> Result<TickSample, HalError>;

    /// Send one axis' phase references answering `tick`.
    fn write_axis(&mut self, tick: u16, axis: Axis, refs: PhaseRefs) -> Result<(), HalError>;

    /// Zero references with enable cleared on both axes (provided).
    fn write_zero(&mut self, tick: u16) -> Result<(), HalError> {
        self.write_axis(tick, Axis::Az, PhaseRefs::ZERO)?;
        self.write_axis(tick, Axis::El, PhaseRefs::ZERO)
    }

    /// The plant's time advances only as ticks are read: the in-process emulator, in virtual
    /// time, or a log replayed. The driver does work between ticks inline there; elsewhere
    /// (hardware, an emulator on a link) time runs on, and it runs the work on a thread of
    /// its own while it answers the ticks. `false` (provided).
    fn virtual_time(&self) -> bool {
        false
    }

    /// A log replayed: how many ticks, from here, the live run answered on `axis` with zero
    /// while its work ran between ticks (the driver holds as many). `None` (provided): not a
    /// replay.
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        let _ = axis;
        None
    }
}

impl<T: Hal + ?Sized> Hal for &mut T {
    fn read_tick(&mut self, timeout: Duration) -> Result<TickSample, HalError> {
        T::read_tick(self, timeout)
    }
    fn write_axis(&mut self, tick: u16, axis: Axis, refs: PhaseRefs) -> Result<(), HalError> {
        T::write_axis(self, tick, axis, refs)
    }
    fn write_zero(&mut self, tick: u16) -> Result<(), HalError> {
        T::write_zero(self, tick)
    }
    fn virtual_time(&self) -> bool {
        T::virtual_time(self)
    }
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        T::replayed_hold(self, axis)
    }
}

#[cfg(test)]
mod node_state_tests {
    use super::NodeState;
    use alloc::string::ToString;

    /// The value table of docs/protocol.dbc, and every other raw value kept as it came.
    #[test]
    fn raw_values_round_trip_and_follow_the_dbc_value_table() {
        assert_eq!(NodeState::from_raw(0), NodeState::Idle);
        assert_eq!(NodeState::from_raw(1), NodeState::Running);
        assert_eq!(NodeState::from_raw(2), NodeState::Fault);
        assert_eq!(NodeState::from_raw(7), NodeState::Other(7));
        for v in 0..=u8::MAX {
            assert_eq!(NodeState::from_raw(v).raw(), v);
        }
        assert_eq!(NodeState::Fault.to_string(), "fault");
        assert_eq!(NodeState::Other(9).to_string(), "undefined (9)");
    }
}
