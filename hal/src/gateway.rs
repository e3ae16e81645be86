//! The gateway: the physical-unit [`Hal`] over any raw [`FrameIo`] backend.
//!
//! ```text
//!   read_tick ◀── assemble SENS_AZ + SENS_EL of one tick ◀── decode ◀── FrameIo::recv
//!   write_axis ──▶ sanitize (NaN→0, clamp ±10 V, arm) ──▶ encode CMD_* ──▶ FrameIo::send
//! ```
//!
//! The limits that sit *below* the algorithm live here: non-finite references become zero,
//! references outside ±10 V are clamped, both counted in [`HalStats`] and never sent raw; with
//! `require_arm` (hardware backends) drive enable is refused until [`Hal::arm`]; dropping the
//! gateway sends zero references with enable cleared on both axes.
//!
//! `read_tick(timeout)` treats `timeout` as one overall deadline: status, statistics, foreign
//! command frames and malformed frames (counted) do not extend it. A tick is delivered only
//! when both axes' sensor frames of the same tick counter have arrived; a newer tick drops an
//! incomplete older one (counted in `incomplete_ticks`).

use std::time::{Duration, Instant};

use crate::error::{ErrorType, HalError};
use crate::io::{FrameIo, RxFrame};
use crate::protocol::{self, CommandFrame, Message, SensorFrame, StatsFrame};
use crate::types::{Axis, AxisSample, Hal, HalStats, NodeStatus, PhaseRefs, TickSample};

/// A sensor frame up to this many ticks older than the tick being assembled (or the last one
/// delivered) is a stale straggler and is discarded; anything further away is taken as the
/// I/O node having restarted its counter, and assembly starts over at the new tick.
const STALE_WINDOW_TICKS: i16 = 64;

/// Frames already queued when the deadline passes are still looked at, up to this many, so
/// `read_tick(Duration::ZERO)` can pick up a tick that is waiting; a flood cannot hold the
/// caller past the deadline for longer than that.
const MAX_FRAMES_AFTER_DEADLINE: u32 = 32;

/// How the gateway treats drive enable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GatewayConfig {
    /// Refuse `enable` until [`Hal::arm`]: true for the hardware backends (`can:`, `slcan:`),
    /// false for `sim`.
    pub require_arm: bool,
}

#[derive(Debug, Clone, Copy)]
struct PartialTick {
    tick: u16,
    axes: [Option<AxisSample>; 2],
}

/// [`Hal`] over a raw frame backend. See the module docs.
#[derive(Debug)]
pub struct Gateway<F: FrameIo<Error = HalError>> {
    io: F,
    config: GatewayConfig,
    armed: bool,
    alive: [u8; 2],
    stats: HalStats,
    node_status: Option<NodeStatus>,
    node_stats: Option<StatsFrame>,
    partial: Option<PartialTick>,
    last_tick: Option<u16>,
}

/// `a − b` on the wrapping 16-bit tick counter, as a signed distance.
fn tick_diff(a: u16, b: u16) -> i16 {
    a.wrapping_sub(b) as i16
}

fn is_stale(tick: u16, reference: u16) -> bool {
    let d = tick_diff(tick, reference);
    (-STALE_WINDOW_TICKS..0).contains(&d)
}

impl<F: FrameIo<Error = HalError>> Gateway<F> {
    /// Take the backend by value; starts disarmed.
    pub fn new(io: F, config: GatewayConfig) -> Self {
        Gateway {
            io,
            config,
            armed: false,
            alive: [0; 2],
            stats: HalStats::default(),
            node_status: None,
            node_stats: None,
            partial: None,
            last_tick: None,
        }
    }

    /// The I/O node's last statistics frame, if one has been received.
    pub fn node_stats(&self) -> Option<StatsFrame> {
        self.node_stats
    }

    /// Whether drive enable is currently allowed.
    pub fn is_armed(&self) -> bool {
        self.armed || !self.config.require_arm
    }

    /// The configuration given to [`new`](Gateway::new).
    pub fn config(&self) -> GatewayConfig {
        self.config
    }

    /// The backend (e.g. for a recorder's counters). The gateway cannot be unwrapped: dropping
    /// it must always zero the references.
    pub fn io_mut(&mut self) -> &mut F {
        &mut self.io
    }

    /// The last tick delivered by [`read_tick`](Hal::read_tick).
    pub fn last_tick(&self) -> Option<u16> {
        self.last_tick
    }

    fn send_command(&mut self, frame: CommandFrame) -> Result<(), HalError> {
        let can = protocol::encode(&Message::Command(frame));
        self.io.send(&can)?;
        self.stats.frames_sent += 1;
        Ok(())
    }

    fn send_zero(&mut self, tick: u16, axis: Axis) -> Result<(), HalError> {
        let alive = self.next_alive(axis);
        let (frame, _) = CommandFrame::from_refs(axis, tick, &PhaseRefs::ZERO, alive);
        self.send_command(frame)
    }

    fn next_alive(&mut self, axis: Axis) -> u8 {
        let a = &mut self.alive[axis.index()];
        let value = *a;
        *a = a.wrapping_add(1);
        value
    }

    fn zero_both(&mut self) -> Result<(), HalError> {
        let tick = self.last_tick.unwrap_or(0);
        let az = self.send_zero(tick, Axis::Az);
        let el = self.send_zero(tick, Axis::El);
        az.and(el)
    }

    /// Feed one sensor frame into tick assembly; a complete tick comes back out.
    fn accept_sensor(&mut self, s: SensorFrame, rx: &RxFrame) -> Option<TickSample> {
        if let Some(last) = self.last_tick
            && (s.tick == last || is_stale(s.tick, last))
        {
            tracing::trace!(tick = s.tick, last, "stale sensor frame discarded");
            return None;
        }
        let mut partial = match self.partial.take() {
            Some(p) if p.tick == s.tick => p,
            Some(p) if is_stale(s.tick, p.tick) => {
                tracing::trace!(
                    tick = s.tick,
                    assembling = p.tick,
                    "stale sensor frame discarded"
                );
                self.partial = Some(p);
                return None;
            }
            Some(p) => {
                self.stats.incomplete_ticks += 1;
                tracing::debug!(dropped = p.tick, new = s.tick, "incomplete tick dropped");
                PartialTick {
                    tick: s.tick,
                    axes: [None, None],
                }
            }
            None => PartialTick {
                tick: s.tick,
                axes: [None, None],
            },
        };
        partial.axes[s.axis.index()] = Some(s.to_sample());
        match partial.axes {
            [Some(az), Some(el)] => {
                self.last_tick = Some(partial.tick);
                Some(TickSample {
                    tick: partial.tick,
                    az,
                    el,
                    rx_time: rx.timestamp,
                })
            }
            _ => {
                self.partial = Some(partial);
                None
            }
        }
    }
}

impl<F: FrameIo<Error = HalError>> ErrorType for Gateway<F> {
    type Error = HalError;
}

impl<F: FrameIo<Error = HalError>> Hal for Gateway<F> {
    fn read_tick(&mut self, timeout: Duration) -> Result<TickSample, HalError> {
        let deadline = Instant::now() + timeout;
        let mut after_deadline = 0u32;
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            let Some(rx) = self.io.recv(remaining)? else {
                return Err(HalError::Timeout(timeout));
            };
            self.stats.frames_received += 1;
            match protocol::decode(&rx.frame) {
                Ok(Message::Sensor(s)) => {
                    if let Some(tick) = self.accept_sensor(s, &rx) {
                        return Ok(tick);
                    }
                }
                Ok(Message::Status(st)) => self.node_status = Some(st),
                Ok(Message::Stats(st)) => self.node_stats = Some(st),
                // Another controller, or our own frames echoed back: not ours to act on.
                Ok(Message::Command(_)) => {}
                Err(e) => {
                    self.stats.malformed_frames += 1;
                    tracing::debug!(frame = ?rx.frame, error = %e, "malformed frame skipped");
                }
            }
            if remaining.is_zero() {
                after_deadline += 1;
                if after_deadline >= MAX_FRAMES_AFTER_DEADLINE {
                    return Err(HalError::Timeout(timeout));
                }
            }
        }
    }

    fn write_axis(&mut self, tick: u16, axis: Axis, refs: PhaseRefs) -> Result<(), HalError> {
        let mut refs = refs;
        for v in [&mut refs.i_r_ref_volts, &mut refs.i_s_ref_volts] {
            if !v.is_finite() {
                *v = 0.0;
                self.stats.non_finite_refs += 1;
            } else if v.abs() > protocol::FULL_SCALE_VOLTS {
                *v = v.clamp(-protocol::FULL_SCALE_VOLTS, protocol::FULL_SCALE_VOLTS);
                self.stats.clamped_refs += 1;
            }
        }
        if refs.enable && !self.is_armed() {
            self.send_zero(tick, axis)?;
            return Err(HalError::NotArmed);
        }
        let alive = self.next_alive(axis);
        let (frame, _) = CommandFrame::from_refs(axis, tick, &refs, alive);
        self.send_command(frame)
    }

    fn arm(&mut self) -> Result<(), HalError> {
        self.armed = true;
        Ok(())
    }

    fn disarm(&mut self) -> Result<(), HalError> {
        self.armed = false;
        self.zero_both()
    }

    fn node_status(&self) -> Option<NodeStatus> {
        self.node_status
    }

    fn stats(&self) -> HalStats {
        self.stats
    }
}

impl<F: FrameIo<Error = HalError>> Drop for Gateway<F> {
    fn drop(&mut self) {
        // Best effort: the link may already be gone.
        if let Err(e) = self.zero_both() {
            tracing::debug!(error = %e, "could not send zero references on drop");
        }
    }
}
