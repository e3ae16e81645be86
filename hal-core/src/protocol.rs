//! The frame codec for `docs/protocol.dbc` — the only place in the workspace where raw counts
//! exist.
//!
//! The layout is written down twice on purpose: once in the DBC (for standard tools such as
//! cantools and SavvyCAN) and once here as the [`MESSAGES`] table, which the codec itself is
//! written against: every signal is packed and unpacked through its [`SignalSpec`]. The test
//! `hal/tests/dbc.rs` parses the DBC and checks that both agree for every message and signal.
//!
//! All frames are classic CAN, 11-bit IDs, DLC 8, Intel (little-endian) byte order, start bits
//! counted from the LSB of byte 0 (DBC `@1`).
//!
//! ```text
//!   AxisSample ──SensorFrame::from_sample──▶ SensorFrame ──encode──▶ CanFrame
//!   AxisSample ◀──SensorFrame::to_sample─── SensorFrame ◀──decode─── CanFrame
//! ```
//!
//! Reserved bits (`CMD_*` bits 49–55, `NODE_STATUS` bits 12–15) are written as zero and
//! **accepted and ignored** on decode, so a newer peer may use them without breaking this one.
//! Unknown IDs and DLCs other than 8 are [`HalError::Malformed`].

use alloc::format;
use core::f64::consts::TAU;

use crate::error::HalError;
use crate::frame::CanFrame;
use crate::math;
use crate::types::{Axis, AxisSample, NodeState, NodeStatus, PhaseRefs};

/// Azimuth command frame (controller → I/O node). Lowest IDs: commands win arbitration.
pub const ID_CMD_AZ: u16 = 0x010;
/// Elevation command frame (controller → I/O node).
pub const ID_CMD_EL: u16 = 0x011;
/// Azimuth sensor frame (I/O node → controller, every 512 Hz tick).
pub const ID_SENS_AZ: u16 = 0x020;
/// Elevation sensor frame (I/O node → controller, every 512 Hz tick).
pub const ID_SENS_EL: u16 = 0x021;
/// I/O node status (10 Hz).
pub const ID_NODE_STATUS: u16 = 0x100;
/// I/O node statistics (10 Hz).
pub const ID_NODE_STATS: u16 = 0x101;

/// Every frame of the protocol carries 8 bytes.
pub const DLC: usize = 8;

/// D/A and A/D full scale, V.
pub const FULL_SCALE_VOLTS: f64 = 10.0;
/// Current reference scaling: ±10 V over i16 (+10 V saturates at 32767).
pub const VOLTS_PER_COUNT: f64 = 10.0 / 32768.0;
/// Fine gyro channel (×4 gain, already ÷4): ±0.65 rad/s over i16.
pub const GYRO_FINE_RAD_S_PER_COUNT: f64 = 0.65 / 32768.0;
/// Coarse gyro channel: ±2.6 rad/s over i16 (1 V ≈ 0.26 rad/s, docs/MODEL.md §5).
pub const GYRO_COARSE_RAD_S_PER_COUNT: f64 = 2.6 / 32768.0;
/// Resolver: one revolution over u16.
pub const RESOLVER_RAD_PER_COUNT: f64 = TAU / 65536.0;

/// Who sends a message (DBC `BU_` nodes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    /// The eodtune controller.
    Ctrl,
    /// The I/O node in front of TR-Driv (or the emulator standing in for it).
    IoNode,
}

impl Node {
    /// The node name used in the DBC.
    pub fn dbc_name(self) -> &'static str {
        match self {
            Node::Ctrl => "CTRL",
            Node::IoNode => "IONODE",
        }
    }
}

/// One signal's layout, exactly as in the DBC: Intel byte order, LSB-based start bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalSpec {
    pub name: &'static str,
    pub start_bit: u8,
    pub len: u8,
    pub signed: bool,
    pub factor: f64,
    pub offset: f64,
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
}

impl SignalSpec {
    const fn raw(name: &'static str, start_bit: u8, len: u8, signed: bool) -> SignalSpec {
        let max = if signed {
            ((1u64 << (len - 1)) - 1) as f64
        } else {
            ((1u64 << len) - 1) as f64
        };
        let min = if signed {
            -((1u64 << (len - 1)) as f64)
        } else {
            0.0
        };
        SignalSpec {
            name,
            start_bit,
            len,
            signed,
            factor: 1.0,
            offset: 0.0,
            min,
            max,
            unit: "",
        }
    }

    fn mask(&self) -> u64 {
        if self.len >= 64 {
            u64::MAX
        } else {
            (1u64 << self.len) - 1
        }
    }

    /// The signal's raw bits (unsigned, not sign-extended) out of a little-endian payload.
    pub fn extract(&self, payload: u64) -> u64 {
        (payload >> self.start_bit) & self.mask()
    }

    /// The signal's raw value, sign-extended when the signal is signed.
    pub fn extract_i64(&self, payload: u64) -> i64 {
        let bits = self.extract(payload);
        if self.signed && self.len < 64 && bits & (1u64 << (self.len - 1)) != 0 {
            (bits | !self.mask()) as i64
        } else {
            bits as i64
        }
    }

    /// Write `raw` (two's complement for signed signals, truncated to `len` bits).
    pub fn insert(&self, payload: &mut u64, raw: i64) {
        let m = self.mask() << self.start_bit;
        *payload = (*payload & !m) | (((raw as u64) << self.start_bit) & m);
    }

    /// Physical value of a raw value: `raw · factor + offset`.
    pub fn to_physical(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }
}

/// One message's layout, exactly as in the DBC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageSpec {
    pub name: &'static str,
    pub id: u16,
    pub dlc: u8,
    pub sender: Node,
    /// `GenMsgCycleTime` in ms; `None` for event-driven messages (commands answer ticks).
    pub cycle_time_ms: Option<u32>,
    pub signals: &'static [SignalSpec],
}

impl MessageSpec {
    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&'static SignalSpec> {
        self.signals.iter().find(|s| s.name == name)
    }
}

// --- signal layouts -----------------------------------------------------------------------

const SIG_TICK: SignalSpec = SignalSpec::raw("tick", 0, 16, false);

const SIG_I_R_REF: SignalSpec = SignalSpec {
    name: "i_r_ref",
    start_bit: 16,
    len: 16,
    signed: true,
    factor: VOLTS_PER_COUNT,
    offset: 0.0,
    min: -10.0,
    max: 10.0,
    unit: "V",
};
const SIG_I_S_REF: SignalSpec = SignalSpec {
    name: "i_s_ref",
    start_bit: 32,
    ..SIG_I_R_REF
};
const SIG_DRIVE_ENABLE: SignalSpec = SignalSpec::raw("drive_enable", 48, 1, false);
const SIG_ALIVE: SignalSpec = SignalSpec::raw("alive", 56, 8, false);

const SIG_GYRO_FINE: SignalSpec = SignalSpec {
    name: "gyro_fine",
    start_bit: 16,
    len: 16,
    signed: true,
    factor: GYRO_FINE_RAD_S_PER_COUNT,
    offset: 0.0,
    min: -0.65,
    max: 0.65,
    unit: "rad/s",
};
const SIG_GYRO_COARSE: SignalSpec = SignalSpec {
    name: "gyro_coarse",
    start_bit: 32,
    factor: GYRO_COARSE_RAD_S_PER_COUNT,
    min: -2.6,
    max: 2.6,
    ..SIG_GYRO_FINE
};
const SIG_RESOLVER: SignalSpec = SignalSpec {
    name: "resolver",
    start_bit: 48,
    len: 16,
    signed: false,
    factor: RESOLVER_RAD_PER_COUNT,
    offset: 0.0,
    min: 0.0,
    max: TAU,
    unit: "rad",
};

const SIG_STATE: SignalSpec = SignalSpec::raw("state", 0, 8, false);
const SIG_FAULT_WATCHDOG: SignalSpec = SignalSpec::raw("fault_watchdog", 8, 1, false);
const SIG_FAULT_END_STOP: SignalSpec = SignalSpec::raw("fault_end_stop", 9, 1, false);
const SIG_FAULT_OVERRUN: SignalSpec = SignalSpec::raw("fault_overrun", 10, 1, false);
const SIG_FAULT_CMD_REJECTED: SignalSpec = SignalSpec::raw("fault_cmd_rejected", 11, 1, false);
const SIG_OVERRUN_COUNT: SignalSpec = SignalSpec::raw("overrun_count", 16, 16, false);
const SIG_REJECTED_COUNT: SignalSpec = SignalSpec::raw("rejected_count", 32, 16, false);
const SIG_WATCHDOG_COUNT: SignalSpec = SignalSpec::raw("watchdog_count", 48, 16, false);

const SIG_SENSOR_DROPS: SignalSpec = SignalSpec::raw("sensor_drops", 0, 16, false);
const SIG_GARBAGE_BYTES: SignalSpec = SignalSpec::raw("garbage_bytes", 16, 16, false);
const SIG_LOCKSTEP_TIMEOUTS: SignalSpec = SignalSpec::raw("lockstep_timeouts", 32, 16, false);
const SIG_COMMANDS_RECEIVED: SignalSpec = SignalSpec::raw("commands_received", 48, 16, false);

const CMD_SIGNALS: &[SignalSpec] = &[
    SIG_TICK,
    SIG_I_R_REF,
    SIG_I_S_REF,
    SIG_DRIVE_ENABLE,
    SIG_ALIVE,
];
const SENS_SIGNALS: &[SignalSpec] = &[SIG_TICK, SIG_GYRO_FINE, SIG_GYRO_COARSE, SIG_RESOLVER];
const STATUS_SIGNALS: &[SignalSpec] = &[
    SIG_STATE,
    SIG_FAULT_WATCHDOG,
    SIG_FAULT_END_STOP,
    SIG_FAULT_OVERRUN,
    SIG_FAULT_CMD_REJECTED,
    SIG_OVERRUN_COUNT,
    SIG_REJECTED_COUNT,
    SIG_WATCHDOG_COUNT,
];
const STATS_SIGNALS: &[SignalSpec] = &[
    SIG_SENSOR_DROPS,
    SIG_GARBAGE_BYTES,
    SIG_LOCKSTEP_TIMEOUTS,
    SIG_COMMANDS_RECEIVED,
];

/// Every message of the protocol, in ID order; the codec is written against this table and
/// `hal/tests/dbc.rs` checks it against `docs/protocol.dbc`.
pub const MESSAGES: &[MessageSpec] = &[
    MessageSpec {
        name: "CMD_AZ",
        id: ID_CMD_AZ,
        dlc: 8,
        sender: Node::Ctrl,
        cycle_time_ms: None,
        signals: CMD_SIGNALS,
    },
    MessageSpec {
        name: "CMD_EL",
        id: ID_CMD_EL,
        dlc: 8,
        sender: Node::Ctrl,
        cycle_time_ms: None,
        signals: CMD_SIGNALS,
    },
    MessageSpec {
        name: "SENS_AZ",
        id: ID_SENS_AZ,
        dlc: 8,
        sender: Node::IoNode,
        cycle_time_ms: Some(2),
        signals: SENS_SIGNALS,
    },
    MessageSpec {
        name: "SENS_EL",
        id: ID_SENS_EL,
        dlc: 8,
        sender: Node::IoNode,
        cycle_time_ms: Some(2),
        signals: SENS_SIGNALS,
    },
    MessageSpec {
        name: "NODE_STATUS",
        id: ID_NODE_STATUS,
        dlc: 8,
        sender: Node::IoNode,
        cycle_time_ms: Some(100),
        signals: STATUS_SIGNALS,
    },
    MessageSpec {
        name: "NODE_STATS",
        id: ID_NODE_STATS,
        dlc: 8,
        sender: Node::IoNode,
        cycle_time_ms: Some(100),
        signals: STATS_SIGNALS,
    },
];

/// The layout of the message with this ID, if it belongs to the protocol.
pub fn message_spec(id: u16) -> Option<&'static MessageSpec> {
    MESSAGES.iter().find(|m| m.id == id)
}

/// All the IDs of the protocol (for kernel receive filters).
pub fn all_ids() -> impl Iterator<Item = u16> {
    MESSAGES.iter().map(|m| m.id)
}

// --- scaling helpers ----------------------------------------------------------------------

/// Round `value / per_count` to the nearest count and saturate to `[min, max]`; NaN → 0.
fn to_counts(value: f64, per_count: f64, min: i64, max: i64) -> (i64, bool) {
    if value.is_nan() {
        return (0, false);
    }
    let counts = math::round(value / per_count);
    if counts > max as f64 {
        (max, true)
    } else if counts < min as f64 {
        (min, true)
    } else {
        (counts as i64, false)
    }
}

/// Volts → D/A counts, rounded to nearest and saturated to ±10 V (+10 V → 32767). Returns
/// `(raw, clamped)`: `clamped` is true when `volts` lay outside ±10 V. Non-finite input gives
/// `(0, false)`: the caller must count and replace those before (the gateway does).
pub fn volts_to_raw(volts: f64) -> (i16, bool) {
    if !volts.is_finite() {
        return (0, false);
    }
    let clamped = volts.abs() > FULL_SCALE_VOLTS;
    let (raw, _) = to_counts(volts, VOLTS_PER_COUNT, i16::MIN.into(), i16::MAX.into());
    (raw as i16, clamped)
}

/// D/A counts → volts.
pub fn raw_to_volts(raw: i16) -> f64 {
    f64::from(raw) * VOLTS_PER_COUNT
}

/// Fine gyro channel rad/s → counts, rounded and saturated to ±0.65 rad/s; NaN → 0.
pub fn gyro_fine_to_raw(rate_rad_s: f64) -> i16 {
    to_counts(
        rate_rad_s,
        GYRO_FINE_RAD_S_PER_COUNT,
        i16::MIN.into(),
        i16::MAX.into(),
    )
    .0 as i16
}

/// Coarse gyro channel rad/s → counts, rounded and saturated to ±2.6 rad/s; NaN → 0.
pub fn gyro_coarse_to_raw(rate_rad_s: f64) -> i16 {
    to_counts(
        rate_rad_s,
        GYRO_COARSE_RAD_S_PER_COUNT,
        i16::MIN.into(),
        i16::MAX.into(),
    )
    .0 as i16
}

/// Resolver angle → counts: the angle is wrapped into [0, 2π) and rounded to the nearest
/// count (modulo 65536, so just below 2π rounds to 0); non-finite → 0.
pub fn resolver_to_raw(angle_rad: f64) -> u16 {
    if !angle_rad.is_finite() {
        return 0;
    }
    let counts = math::round(math::rem_euclid(angle_rad, TAU) / RESOLVER_RAD_PER_COUNT);
    // counts ∈ [0, 65536]; 65536 is the same angle as 0.
    ((counts as u32) & 0xFFFF) as u16
}

// --- messages -----------------------------------------------------------------------------

/// One axis' sensor frame (`SENS_AZ` / `SENS_EL`), raw counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SensorFrame {
    pub axis: Axis,
    pub tick: u16,
    pub gyro_fine_raw: i16,
    pub gyro_coarse_raw: i16,
    pub resolver_raw: u16,
}

impl SensorFrame {
    /// Physical units.
    pub fn to_sample(&self) -> AxisSample {
        AxisSample {
            gyro_fine_rad_s: f64::from(self.gyro_fine_raw) * GYRO_FINE_RAD_S_PER_COUNT,
            gyro_coarse_rad_s: f64::from(self.gyro_coarse_raw) * GYRO_COARSE_RAD_S_PER_COUNT,
            resolver_rad: f64::from(self.resolver_raw) * RESOLVER_RAD_PER_COUNT,
        }
    }

    /// Quantise a sample: rounds to the nearest count, saturates the gyro channels to their
    /// ranges (fine ±0.65, coarse ±2.6 rad/s), wraps the resolver angle into [0, 2π).
    pub fn from_sample(axis: Axis, tick: u16, sample: &AxisSample) -> SensorFrame {
        SensorFrame {
            axis,
            tick,
            gyro_fine_raw: gyro_fine_to_raw(sample.gyro_fine_rad_s),
            gyro_coarse_raw: gyro_coarse_to_raw(sample.gyro_coarse_rad_s),
            resolver_raw: resolver_to_raw(sample.resolver_rad),
        }
    }
}

/// One axis' command frame (`CMD_AZ` / `CMD_EL`), raw counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandFrame {
    pub axis: Axis,
    /// The sensor tick this command answers.
    pub tick: u16,
    pub i_r_ref_raw: i16,
    pub i_s_ref_raw: i16,
    pub enable: bool,
    /// Increments with every command frame of this axis.
    pub alive: u8,
}

impl CommandFrame {
    /// Physical units.
    pub fn to_refs(&self) -> PhaseRefs {
        PhaseRefs {
            i_r_ref_volts: raw_to_volts(self.i_r_ref_raw),
            i_s_ref_volts: raw_to_volts(self.i_s_ref_raw),
            enable: self.enable,
        }
    }

    /// Quantise references: rounds to the nearest count and clamps to ±10 V; the `bool` is
    /// true when either reference was clamped. Non-finite references become 0 (not reported
    /// here: the caller counts them).
    pub fn from_refs(axis: Axis, tick: u16, refs: &PhaseRefs, alive: u8) -> (CommandFrame, bool) {
        let (i_r_ref_raw, clamped_r) = volts_to_raw(refs.i_r_ref_volts);
        let (i_s_ref_raw, clamped_s) = volts_to_raw(refs.i_s_ref_volts);
        let frame = CommandFrame {
            axis,
            tick,
            i_r_ref_raw,
            i_s_ref_raw,
            enable: refs.enable,
            alive,
        };
        (frame, clamped_r || clamped_s)
    }
}

/// The I/O node's statistics frame (`NODE_STATS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct StatsFrame {
    /// Sensor frames dropped on purpose (fault injection).
    pub sensor_drops: u16,
    /// Serial garbage bytes seen or injected.
    pub garbage_bytes: u16,
    /// Lockstep waits that ended in a timeout.
    pub lockstep_timeouts: u16,
    /// Command frames received.
    pub commands_received: u16,
}

/// Any frame of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    Sensor(SensorFrame),
    Command(CommandFrame),
    Status(NodeStatus),
    Stats(StatsFrame),
}

impl Message {
    /// The CAN ID this message is sent with.
    pub fn id(&self) -> u16 {
        match self {
            Message::Sensor(s) => sensor_id(s.axis),
            Message::Command(c) => command_id(c.axis),
            Message::Status(_) => ID_NODE_STATUS,
            Message::Stats(_) => ID_NODE_STATS,
        }
    }

    /// The DBC name of this message (`SENS_AZ`, …).
    pub fn name(&self) -> &'static str {
        message_spec(self.id()).map_or("?", |m| m.name)
    }
}

/// The command frame ID of an axis.
pub fn command_id(axis: Axis) -> u16 {
    match axis {
        Axis::Az => ID_CMD_AZ,
        Axis::El => ID_CMD_EL,
    }
}

/// The sensor frame ID of an axis.
pub fn sensor_id(axis: Axis) -> u16 {
    match axis {
        Axis::Az => ID_SENS_AZ,
        Axis::El => ID_SENS_EL,
    }
}

fn get_u16(payload: u64, s: &SignalSpec) -> u16 {
    s.extract(payload) as u16
}

fn get_i16(payload: u64, s: &SignalSpec) -> i16 {
    s.extract_i64(payload) as i16
}

fn get_bool(payload: u64, s: &SignalSpec) -> bool {
    s.extract(payload) != 0
}

/// Decode a frame. Never panics: unknown IDs and DLCs other than 8 are
/// [`HalError::Malformed`] naming the ID and DLC; reserved bits are ignored.
pub fn decode(frame: &CanFrame) -> Result<Message, HalError> {
    if frame.is_extended() {
        return Err(HalError::Malformed(format!(
            "extended CAN ID {:#010x} (DLC {}): docs/protocol.dbc uses 11-bit IDs only",
            frame.raw_id(),
            frame.dlc()
        )));
    }
    let id = frame.id();
    let Some(spec) = message_spec(id) else {
        return Err(HalError::Malformed(format!(
            "unknown CAN ID {id:#05x} (DLC {}): not a message of docs/protocol.dbc",
            frame.dlc()
        )));
    };
    let data = frame.data();
    let Ok(bytes) = <[u8; DLC]>::try_from(data) else {
        return Err(HalError::Malformed(format!(
            "{} (ID {id:#05x}) with DLC {}: expected DLC {}",
            spec.name,
            frame.dlc(),
            spec.dlc
        )));
    };
    let p = u64::from_le_bytes(bytes);
    let msg = match id {
        ID_CMD_AZ | ID_CMD_EL => Message::Command(CommandFrame {
            axis: if id == ID_CMD_AZ { Axis::Az } else { Axis::El },
            tick: get_u16(p, &SIG_TICK),
            i_r_ref_raw: get_i16(p, &SIG_I_R_REF),
            i_s_ref_raw: get_i16(p, &SIG_I_S_REF),
            enable: get_bool(p, &SIG_DRIVE_ENABLE),
            alive: SIG_ALIVE.extract(p) as u8,
        }),
        ID_SENS_AZ | ID_SENS_EL => Message::Sensor(SensorFrame {
            axis: if id == ID_SENS_AZ { Axis::Az } else { Axis::El },
            tick: get_u16(p, &SIG_TICK),
            gyro_fine_raw: get_i16(p, &SIG_GYRO_FINE),
            gyro_coarse_raw: get_i16(p, &SIG_GYRO_COARSE),
            resolver_raw: get_u16(p, &SIG_RESOLVER),
        }),
        ID_NODE_STATUS => Message::Status(NodeStatus {
            state: NodeState::from_raw(SIG_STATE.extract(p) as u8),
            fault_watchdog: get_bool(p, &SIG_FAULT_WATCHDOG),
            fault_end_stop: get_bool(p, &SIG_FAULT_END_STOP),
            fault_overrun: get_bool(p, &SIG_FAULT_OVERRUN),
            fault_cmd_rejected: get_bool(p, &SIG_FAULT_CMD_REJECTED),
            overrun_count: get_u16(p, &SIG_OVERRUN_COUNT),
            rejected_count: get_u16(p, &SIG_REJECTED_COUNT),
            watchdog_count: get_u16(p, &SIG_WATCHDOG_COUNT),
        }),
        ID_NODE_STATS => Message::Stats(StatsFrame {
            sensor_drops: get_u16(p, &SIG_SENSOR_DROPS),
            garbage_bytes: get_u16(p, &SIG_GARBAGE_BYTES),
            lockstep_timeouts: get_u16(p, &SIG_LOCKSTEP_TIMEOUTS),
            commands_received: get_u16(p, &SIG_COMMANDS_RECEIVED),
        }),
        // `message_spec` only knows the IDs matched above.
        _ => {
            return Err(HalError::Malformed(format!(
                "CAN ID {id:#05x} (DLC {}) has no decoder",
                frame.dlc()
            )));
        }
    };
    Ok(msg)
}

/// Encode a message into its 8-byte frame (reserved bits zero).
pub fn encode(msg: &Message) -> CanFrame {
    let mut p = 0u64;
    match msg {
        Message::Command(c) => {
            SIG_TICK.insert(&mut p, c.tick.into());
            SIG_I_R_REF.insert(&mut p, c.i_r_ref_raw.into());
            SIG_I_S_REF.insert(&mut p, c.i_s_ref_raw.into());
            SIG_DRIVE_ENABLE.insert(&mut p, c.enable.into());
            SIG_ALIVE.insert(&mut p, c.alive.into());
        }
        Message::Sensor(s) => {
            SIG_TICK.insert(&mut p, s.tick.into());
            SIG_GYRO_FINE.insert(&mut p, s.gyro_fine_raw.into());
            SIG_GYRO_COARSE.insert(&mut p, s.gyro_coarse_raw.into());
            SIG_RESOLVER.insert(&mut p, s.resolver_raw.into());
        }
        Message::Status(st) => {
            SIG_STATE.insert(&mut p, st.state.raw().into());
            SIG_FAULT_WATCHDOG.insert(&mut p, st.fault_watchdog.into());
            SIG_FAULT_END_STOP.insert(&mut p, st.fault_end_stop.into());
            SIG_FAULT_OVERRUN.insert(&mut p, st.fault_overrun.into());
            SIG_FAULT_CMD_REJECTED.insert(&mut p, st.fault_cmd_rejected.into());
            SIG_OVERRUN_COUNT.insert(&mut p, st.overrun_count.into());
            SIG_REJECTED_COUNT.insert(&mut p, st.rejected_count.into());
            SIG_WATCHDOG_COUNT.insert(&mut p, st.watchdog_count.into());
        }
        Message::Stats(s) => {
            SIG_SENSOR_DROPS.insert(&mut p, s.sensor_drops.into());
            SIG_GARBAGE_BYTES.insert(&mut p, s.garbage_bytes.into());
            SIG_LOCKSTEP_TIMEOUTS.insert(&mut p, s.lockstep_timeouts.into());
            SIG_COMMANDS_RECEIVED.insert(&mut p, s.commands_received.into());
        }
    }
    // Protocol IDs are 11-bit constants and every payload is 8 bytes.
    CanFrame::std8(msg.id(), p.to_le_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::string::ToString;

    #[test]
    fn plus_ten_volts_saturates_at_32767_and_minus_ten_is_exact() {
        // Protocol definition: factor 10/32768 V/count, +10 V saturates at 32767.
        assert_eq!(volts_to_raw(10.0), (32767, false));
        assert_eq!(volts_to_raw(-10.0), (-32768, false));
        assert_eq!(volts_to_raw(10.5), (32767, true));
        assert_eq!(volts_to_raw(-1e300), (-32768, true));
        assert_eq!(volts_to_raw(f64::NAN), (0, false));
        assert!((raw_to_volts(-32768) + 10.0).abs() < 1e-12);
    }

    #[test]
    fn resolver_wraps_into_one_revolution() {
        assert_eq!(resolver_to_raw(0.0), 0);
        assert_eq!(resolver_to_raw(TAU), 0);
        assert_eq!(resolver_to_raw(-RESOLVER_RAD_PER_COUNT), 65535);
        assert_eq!(resolver_to_raw(core::f64::consts::PI), 32768);
        assert_eq!(resolver_to_raw(TAU - 0.4 * RESOLVER_RAD_PER_COUNT), 0);
        assert_eq!(resolver_to_raw(f64::INFINITY), 0);
    }

    #[test]
    fn known_sensor_frame_bytes() {
        // Hand-packed little-endian layout of docs/protocol.dbc SENS_AZ.
        let f = SensorFrame {
            axis: Axis::Az,
            tick: 0x0201,
            gyro_fine_raw: -2,
            gyro_coarse_raw: 0x0403,
            resolver_raw: 0x8006,
        };
        let frame = encode(&Message::Sensor(f));
        assert_eq!(frame.id(), 0x020);
        assert_eq!(
            frame.data(),
            &[0x01, 0x02, 0xFE, 0xFF, 0x03, 0x04, 0x06, 0x80]
        );
        assert_eq!(decode(&frame).ok(), Some(Message::Sensor(f)));
    }

    #[test]
    fn known_command_frame_bytes() {
        let c = CommandFrame {
            axis: Axis::El,
            tick: 7,
            i_r_ref_raw: 32767,
            i_s_ref_raw: -32768,
            enable: true,
            alive: 0xAB,
        };
        let frame = encode(&Message::Command(c));
        assert_eq!(frame.id(), 0x011);
        assert_eq!(
            frame.data(),
            &[0x07, 0x00, 0xFF, 0x7F, 0x00, 0x80, 0x01, 0xAB]
        );
    }

    #[test]
    fn reserved_bits_are_ignored() {
        let mut data = encode(&Message::Command(CommandFrame {
            axis: Axis::Az,
            tick: 1,
            i_r_ref_raw: 0,
            i_s_ref_raw: 0,
            enable: false,
            alive: 0,
        }))
        .data()
        .to_vec();
        data[6] |= 0xFE; // bits 49..55
        let frame = CanFrame::new(ID_CMD_AZ, &data).expect("valid frame");
        match decode(&frame) {
            Ok(Message::Command(c)) => assert!(!c.enable),
            other => panic!("expected a command, got {other:?}"),
        }
    }

    #[test]
    fn malformed_names_id_and_dlc() {
        let frame = CanFrame::new(ID_SENS_EL, &[0; 5]).expect("valid frame");
        let msg = decode(&frame).expect_err("wrong DLC").to_string();
        assert!(msg.contains("0x021") && msg.contains("DLC 5"), "{msg}");
        let frame = CanFrame::new(0x7FF, &[0; 8]).expect("valid frame");
        let msg = decode(&frame).expect_err("unknown id").to_string();
        assert!(msg.contains("0x7ff") && msg.contains("DLC 8"), "{msg}");
    }
}
