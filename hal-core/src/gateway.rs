//! The gateway: the physical-unit [`Hal`] over any raw [`FrameIo`] backend.
//!
//! ```text
//!   read_tick ◀── assemble SENS_AZ + SENS_EL of one tick ◀── decode ◀── FrameIo::recv
//!   write_axis ──▶ sanitize (NaN→0, clamp ±10 V, arm) ──▶ encode CMD_* ──▶ FrameIo::send
//! ```
//!
//! The limits that sit *below* the algorithm live here: non-finite references become zero,
//! references outside ±10 V are clamped, both counted in [`HalStats`] and never sent raw; with
//! `require_arm` (hardware backends) drive enable is refused until [`Gateway::arm`]; dropping the
//! gateway sends zero references with enable cleared on both axes.
//!
//! `read_tick(timeout)` treats `timeout` as one overall deadline: status, statistics, foreign
//! command frames and malformed frames (counted) do not extend it. A tick is delivered only
//! when both axes' sensor frames of the same tick counter have arrived; a newer tick drops an
//! incomplete older one (counted in `incomplete_ticks`).
//!
//! Corruption and restarts: each tick is assembled in its own slot, so a frame whose tick
//! field is garbage cannot displace the tick really being assembled, and it can never complete
//! a tick on its own. A complete tick within [`FORWARD_WINDOW_TICKS`] after the last one
//! continues the sequence; any other complete tick (backwards: a restarted I/O node; far
//! ahead) is a discontinuity, followed only after [`CONFIRM_TICKS`] complete ticks in a row
//! continue it (counted in `discontinuities_followed` / `discontinuities_rejected`).
//! [`Gateway::resync`] drops a stale backlog when a link is opened.

use alloc::format;
use alloc::string::String;
use core::f64::consts::{PI, TAU};
use core::time::Duration;

use crate::error::HalError;
use crate::io::{FrameIo, RxFrame};
use crate::math;
use crate::protocol::{self, CommandFrame, Message, SensorFrame, StatsFrame};
use crate::time::MonotonicClock;
use crate::types::{Axis, AxisSample, Hal, HalStats, NodeStatus, PhaseRefs, TickSample};

/// A complete tick up to this many ticks *ahead* of the last one delivered continues the
/// sequence and is delivered at once (the driver judges the gap).
pub const FORWARD_WINDOW_TICKS: i16 = 64;

/// A discontinuity — a complete tick outside the windows above, e.g. a restarted I/O node
/// whose counter starts again at 0 — is followed only once this many complete ticks in a row
/// continue the new sequence (each the same tick re-sent or at most 2 ticks after the
/// previous one). A single frame with a corrupted tick field can never complete a tick, and
/// one odd complete tick is not enough to move the gateway.
pub const CONFIRM_TICKS: u32 = 3;

/// Sensor plausibility ([`Gateway::set_sensor_check`]): while the fine gyro channel is inside
/// its range (below this, rad/s; it saturates at 0.65) it must agree with the coarse one…
pub const FINE_IN_RANGE_RAD_S: f64 = 0.6;
/// …within this, rad/s: ≈ 25σ of the channel noise and 600 coarse counts, far above any gain
/// or offset mismatch of a working gyro, far below what a hex digit hit in the top nibbles of
/// either channel does (≥ 0.3 rad/s coarse, ≥ 0.08 rad/s fine)…
pub const FINE_COARSE_TOLERANCE_RAD_S: f64 = 0.05;
/// …or, on a noisier gyro, this many standard deviations of the channels' difference as the
/// frames accepted so far measure it: at ten times the nominal noise 0.05 rad/s is 2.8σ and
/// refused ≈ 1 % of true frames.
pub const FINE_COARSE_TOLERANCE_SIGMAS: f64 = 8.0;
/// Weight of one accepted frame in the running mean square of the channels' difference
/// (≈ one second of frames).
const FINE_COARSE_EWMA: f64 = 1.0 / 512.0;
/// The resolver may move at most this fast between two frames of an axis, rad/s: the gyro's
/// ±2.6 rad/s range plus ship motion, with room (a hit in its top nibbles moves it ≥ 1.4°).
pub const MAX_RESOLVER_RATE_RAD_S: f64 = 4.0;
/// Slack on the resolver step, rad (≈ 10 counts of quantisation and noise).
const RESOLVER_SLACK_RAD: f64 = 1e-3;
/// After this many resolver jumps in a row the new angle is believed (the axis really is
/// there, e.g. after a node restart that reset the angle).
const RESOLVER_REJECTS_BEFORE_FOLLOWING: u32 = 3;

/// Ticks being assembled at once. More than two lets a frame with a garbage tick sit in its
/// own slot without evicting the tick that is really being assembled.
const ASSEMBLY_SLOTS: usize = 6;

/// Frames already queued when the deadline passes are still looked at, up to this many, so
/// `read_tick(Duration::ZERO)` can pick up a tick that is waiting; a flood cannot hold the
/// caller past the deadline for longer than that.
const MAX_FRAMES_AFTER_DEADLINE: u32 = 32;

/// [`Gateway::resync`] discards at most this many queued frames (a flood cannot hold it).
const MAX_RESYNC_FRAMES: u32 = 4096;

/// How the gateway treats drive enable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GatewayConfig {
    /// Refuse `enable` until [`Gateway::arm`]: true for the hardware backends (`can:`, `slcan:`),
    /// false for `sim`.
    pub require_arm: bool,
}

#[derive(Debug, Clone, Copy)]
struct PartialTick {
    tick: u16,
    axes: [Option<AxisSample>; 2],
    /// Insertion order, for eviction.
    seq: u64,
}

/// A discontinuity seen but not yet confirmed.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// The newest complete tick of the new sequence.
    tick: u16,
    /// Complete ticks seen continuing it.
    seen: u32,
}

/// [`Hal`] over a raw frame backend. See the module docs.
#[derive(Debug)]
pub struct Gateway<F: FrameIo> {
    io: F,
    config: GatewayConfig,
    /// What `read_tick`'s deadline is measured on.
    clock: MonotonicClock,
    armed: bool,
    alive: [u8; 2],
    stats: HalStats,
    node_status: Option<NodeStatus>,
    node_stats: Option<StatsFrame>,
    slots: [Option<PartialTick>; ASSEMBLY_SLOTS],
    next_seq: u64,
    candidate: Option<Candidate>,
    last_tick: Option<u16>,
    /// Per axis: whether the last command frame was zero with enable cleared *and* went out
    /// (None: nothing was ever sent).
    zero_out: [Option<bool>; 2],
    sensor_check: bool,
    /// Per axis: last accepted resolver angle and its tick, and jumps refused since.
    last_resolver: [Option<(u16, f64)>; 2],
    resolver_rejects: [u32; 2],
    /// Running mean square of the fine − coarse difference of the frames accepted, per
    /// axis, (rad/s)² (see [`FINE_COARSE_TOLERANCE_SIGMAS`]).
    fine_coarse_ms: [f64; 2],
    /// Why the last implausible frame was refused (for the timeout error).
    last_implausible: Option<String>,
}

/// `a − b` on the wrapping 16-bit tick counter, as a signed distance.
fn tick_diff(a: u16, b: u16) -> i16 {
    a.wrapping_sub(b) as i16
}

/// Whether `tick` continues the sequence whose last delivered tick is `last`.
fn in_forward_window(tick: u16, last: u16) -> bool {
    (1..=FORWARD_WINDOW_TICKS).contains(&tick_diff(tick, last))
}

#[cfg(feature = "std")]
impl<F: FrameIo> Gateway<F> {
    /// Take the backend by value; starts disarmed. `read_tick`'s deadline is measured on
    /// `std::time::Instant` ([`std_monotonic`](crate::time::std_monotonic)).
    pub fn new(io: F, config: GatewayConfig) -> Self {
        Self::with_clock(io, config, crate::time::std_monotonic)
    }
}

impl<F: FrameIo> Gateway<F> {
    /// Take the backend by value, with the monotonic clock `read_tick`'s deadline is measured
    /// on (without std: the target's timer); starts disarmed.
    pub fn with_clock(io: F, config: GatewayConfig, clock: MonotonicClock) -> Self {
        Gateway {
            io,
            config,
            clock,
            armed: false,
            alive: [0; 2],
            stats: HalStats::default(),
            node_status: None,
            node_stats: None,
            slots: [None; ASSEMBLY_SLOTS],
            next_seq: 0,
            candidate: None,
            last_tick: None,
            zero_out: [None; 2],
            sensor_check: false,
            last_resolver: [None; 2],
            resolver_rejects: [0; 2],
            fine_coarse_ms: [0.0; 2],
            last_implausible: None,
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

    /// The configuration the gateway was built with.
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
        let zero = !frame.enable && frame.i_r_ref_raw == 0 && frame.i_s_ref_raw == 0;
        let sent = self.io.send(&can);
        self.zero_out[frame.axis.index()] = Some(zero && sent.is_ok());
        sent?;
        self.stats.frames_sent += 1;
        Ok(())
    }

    /// Whether both axes' last command frames were zero references with enable cleared and
    /// were handed to the backend without error (true if nothing was ever sent). When false,
    /// only the I/O node's watchdog stands between the drive and the last reference sent.
    pub fn zero_sent(&self) -> bool {
        self.zero_out.iter().all(|z| z.is_none_or(|ok| ok))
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

    /// Forget the tick sequence and discard every frame already queued (up to
    /// `MAX_RESYNC_FRAMES`; status and statistics frames are still read): the next complete
    /// tick that arrives starts a new sequence. Call it when a link is (re)opened, so a backlog
    /// buffered by the OS or the adapter is never answered as if it were fresh.
    pub fn resync(&mut self) -> Result<u32, HalError> {
        self.slots = [None; ASSEMBLY_SLOTS];
        self.candidate = None;
        self.last_tick = None;
        let mut discarded = 0u32;
        while discarded < MAX_RESYNC_FRAMES {
            let Some(rx) = self.io.recv(Duration::ZERO)? else {
                break;
            };
            self.stats.frames_received += 1;
            match protocol::decode(&rx.frame) {
                Ok(Message::Sensor(_)) => {
                    self.stats.stale_frames += 1;
                    discarded += 1;
                }
                Ok(Message::Status(st)) => self.node_status = Some(st),
                Ok(Message::Stats(st)) => self.node_stats = Some(st),
                Ok(Message::Command(_)) => {}
                Err(_) if rx.frame.is_extended() => {}
                Err(_) => self.stats.malformed_frames += 1,
            }
        }
        if discarded > 0 {
            tracing::debug!(discarded, "resync: queued sensor frames discarded");
        }
        Ok(discarded)
    }

    /// Refuse sensor frames whose values cannot be true (off by default): the fine and coarse
    /// gyro channels disagreeing while the fine one is in range, or the resolver jumping
    /// faster than the axis can move. Such a frame is what a corrupted data byte on a serial
    /// line looks like; it is dropped (counted in `implausible_frames`) and its tick stays
    /// incomplete — a lockstep node re-sends it, a realtime one loses that one tick.
    pub fn set_sensor_check(&mut self, on: bool) {
        self.sensor_check = on;
    }

    /// Why `s` cannot be a true reading, if it cannot.
    fn implausible(&mut self, s: &SensorFrame) -> Option<String> {
        let v = s.to_sample();
        let i = s.axis.index();
        let (fine, coarse) = (v.gyro_fine_rad_s, v.gyro_coarse_rad_s);
        // tol² = max(floor², (kσ)²), σ² the running mean square of accepted differences
        // (no square root: `hal-core` has no float library).
        let tol2 = (FINE_COARSE_TOLERANCE_RAD_S * FINE_COARSE_TOLERANCE_RAD_S).max(
            FINE_COARSE_TOLERANCE_SIGMAS * FINE_COARSE_TOLERANCE_SIGMAS * self.fine_coarse_ms[i],
        );
        let d = fine - coarse;
        let in_range = fine.abs() < FINE_IN_RANGE_RAD_S;
        let channels_agree = if in_range {
            d * d <= tol2
        } else {
            coarse * fine > 0.0 && coarse.abs() >= FINE_IN_RANGE_RAD_S - FINE_COARSE_TOLERANCE_RAD_S
        };
        if !channels_agree {
            return Some(format!(
                "{} tick {}: fine gyro {fine:+.4} rad/s and coarse {coarse:+.4} rad/s disagree \
                 (by more than {FINE_COARSE_TOLERANCE_RAD_S} rad/s or {FINE_COARSE_TOLERANCE_SIGMAS} \
                 standard deviations of their difference)",
                s.axis, s.tick
            ));
        }
        if in_range && d.is_finite() {
            let ms = &mut self.fine_coarse_ms[i];
            *ms += FINE_COARSE_EWMA * (d * d - *ms);
        }
        if let Some((t0, a0)) = self.last_resolver[i] {
            let ticks = f64::from(tick_diff(s.tick, t0).unsigned_abs()).max(1.0);
            let step = math::rem_euclid(v.resolver_rad - a0 + PI, TAU) - PI;
            let max = MAX_RESOLVER_RATE_RAD_S * crate::types::TS_S * ticks + RESOLVER_SLACK_RAD;
            if step.abs() > max && self.resolver_rejects[i] < RESOLVER_REJECTS_BEFORE_FOLLOWING {
                self.resolver_rejects[i] += 1;
                return Some(format!(
                    "{} tick {}: resolver jumped {:+.2}° in {ticks} tick(s) (at most {:.2}°)",
                    s.axis,
                    s.tick,
                    step.to_degrees(),
                    max.to_degrees()
                ));
            }
        }
        self.resolver_rejects[i] = 0;
        self.last_resolver[i] = Some((s.tick, v.resolver_rad));
        None
    }

    /// Start a new tick sequence without discarding anything queued: the next complete tick is
    /// delivered even if it repeats the last one. Call it before handing the gateway to a new
    /// experiment: a lockstep node re-sends the tick it waits on, and if the previous reader
    /// left that tick unanswered (it aborted on it), the repeat is the tick to answer now.
    pub fn restart_sequence(&mut self) {
        self.last_tick = None;
        self.candidate = None;
    }

    /// Put one sensor frame into its tick's slot; the tick comes back out once complete.
    fn assemble(&mut self, s: &SensorFrame) -> Option<[AxisSample; 2]> {
        let idx = match self
            .slots
            .iter()
            .position(|p| p.is_some_and(|p| p.tick == s.tick))
        {
            Some(i) => i,
            None => {
                let i = self.free_slot();
                self.slots[i] = Some(PartialTick {
                    tick: s.tick,
                    axes: [None, None],
                    seq: self.next_seq,
                });
                self.next_seq += 1;
                i
            }
        };
        let slot = self.slots[idx].as_mut()?;
        // A second frame for the same axis and tick (a re-send, or a corrupted tick field
        // that happened to name this tick): the newer one wins.
        slot.axes[s.axis.index()] = Some(s.to_sample());
        match slot.axes {
            [Some(az), Some(el)] => {
                self.slots[idx] = None;
                Some([az, el])
            }
            _ => None,
        }
    }

    /// A free slot, evicting one if all are taken: first whatever lies outside the current
    /// sequence's forward window (garbage ticks, stragglers), oldest first; else the oldest.
    fn free_slot(&mut self) -> usize {
        if let Some(i) = self.slots.iter().position(Option::is_none) {
            return i;
        }
        let last = self.last_tick;
        let ahead = |p: &PartialTick| last.is_none_or(|l| in_forward_window(p.tick, l));
        let pick = |want_ahead: bool| {
            self.slots
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.map(|p| (i, p)))
                .filter(|(_, p)| ahead(p) == want_ahead)
                .min_by_key(|(_, p)| p.seq)
        };
        let Some((i, p)) = pick(false).or_else(|| pick(true)) else {
            return 0; // unreachable: every slot is taken
        };
        if ahead(&p) {
            self.stats.incomplete_ticks += 1;
            tracing::debug!(dropped = p.tick, "incomplete tick evicted");
        } else {
            self.stats.stale_frames += p.axes.iter().flatten().count() as u64;
        }
        self.slots[i] = None;
        i
    }

    /// Make `tick` the last delivered tick: partial ticks it overtakes are dropped (counted as
    /// incomplete if they were ahead of the old last tick).
    fn deliver(&mut self, tick: u16, axes: [AxisSample; 2], rx: &RxFrame) -> TickSample {
        let old = self.last_tick;
        for slot in self.slots.iter_mut() {
            let Some(p) = *slot else { continue };
            if tick_diff(p.tick, tick) > 0 && tick_diff(p.tick, tick) <= FORWARD_WINDOW_TICKS {
                continue; // still ahead: may complete later
            }
            if old.is_none_or(|l| in_forward_window(p.tick, l)) {
                self.stats.incomplete_ticks += 1;
                tracing::debug!(dropped = p.tick, new = tick, "incomplete tick dropped");
            } else {
                self.stats.stale_frames += p.axes.iter().flatten().count() as u64;
            }
            *slot = None;
        }
        self.last_tick = Some(tick);
        TickSample {
            tick,
            az: axes[0],
            el: axes[1],
            rx_time: rx.timestamp,
        }
    }

    /// Feed one sensor frame into tick assembly; a tick to deliver comes back out.
    fn accept_sensor(&mut self, s: SensorFrame, rx: &RxFrame) -> Option<TickSample> {
        if self.last_tick == Some(s.tick) {
            // The tick just delivered, again (lockstep re-sends it until answered).
            self.stats.stale_frames += 1;
            tracing::trace!(tick = s.tick, "duplicate sensor frame discarded");
            return None;
        }
        let axes = self.assemble(&s)?;
        let Some(last) = self.last_tick else {
            return Some(self.deliver(s.tick, axes, rx));
        };
        if in_forward_window(s.tick, last) {
            if let Some(c) = self.candidate.take() {
                self.stats.discontinuities_rejected += 1;
                tracing::debug!(
                    candidate = c.tick,
                    seen = c.seen,
                    "discontinuity not confirmed"
                );
            }
            return Some(self.deliver(s.tick, axes, rx));
        }
        // A complete tick outside the sequence: a restarted node, or garbage.
        let continues = |c: &Candidate| (0..=2).contains(&tick_diff(s.tick, c.tick));
        let seen = match self.candidate {
            Some(c) if continues(&c) => c.seen + 1,
            Some(c) => {
                self.stats.discontinuities_rejected += 1;
                tracing::debug!(
                    candidate = c.tick,
                    new = s.tick,
                    "discontinuity not confirmed"
                );
                1
            }
            None => 1,
        };
        if seen < CONFIRM_TICKS {
            tracing::debug!(
                tick = s.tick,
                last,
                seen,
                "tick outside the sequence held back"
            );
            self.candidate = Some(Candidate { tick: s.tick, seen });
            return None;
        }
        self.candidate = None;
        self.stats.discontinuities_followed += 1;
        tracing::warn!(
            from = last,
            to = s.tick,
            "tick counter discontinuity confirmed (I/O node restarted?): following it"
        );
        self.slots = [None; ASSEMBLY_SLOTS];
        Some(self.deliver(s.tick, axes, rx))
    }
}

impl<F: FrameIo> Gateway<F> {
    /// No tick in time: a plain timeout, unless sensor frames did come and every one was
    /// refused as implausible — then say so (a gyro wiring fault must not read as link loss).
    fn timeout_error(&mut self, timeout: Duration) -> HalError {
        match self.last_implausible.take() {
            Some(why) => HalError::Malformed(format!(
                "no plausible sensor frame for {timeout:?}; the last one refused: {why}"
            )),
            None => HalError::Timeout(timeout),
        }
    }
}

impl<F: FrameIo> Hal for Gateway<F> {
    fn read_tick(&mut self, timeout: Duration) -> Result<TickSample, HalError> {
        let now = self.clock;
        let deadline = now().saturating_add(timeout);
        let mut after_deadline = 0u32;
        loop {
            let remaining = deadline.saturating_sub(now());
            let Some(rx) = self.io.recv(remaining)? else {
                return Err(self.timeout_error(timeout));
            };
            self.stats.frames_received += 1;
            match protocol::decode(&rx.frame) {
                Ok(Message::Sensor(s)) => {
                    let refused = if self.sensor_check {
                        self.implausible(&s)
                    } else {
                        None
                    };
                    if let Some(why) = refused {
                        self.stats.implausible_frames += 1;
                        tracing::debug!(frame = ?rx.frame, "implausible sensor frame dropped: {why}");
                        self.last_implausible = Some(why);
                    } else {
                        self.last_implausible = None;
                        if let Some(tick) = self.accept_sensor(s, &rx) {
                            return Ok(tick);
                        }
                    }
                }
                Ok(Message::Status(st)) => self.node_status = Some(st),
                Ok(Message::Stats(st)) => self.node_stats = Some(st),
                // Another controller, or our own frames echoed back: not ours to act on.
                Ok(Message::Command(_)) => {}
                // Other traffic with a 29-bit ID (an SLCAN adapter or an unfiltered socket
                // hands it out): not ours, and not malformed either.
                Err(_) if rx.frame.is_extended() => {
                    tracing::trace!(frame = ?rx.frame, "extended-ID frame skipped");
                }
                Err(e) => {
                    self.stats.malformed_frames += 1;
                    tracing::debug!(frame = ?rx.frame, error = %e, "malformed frame skipped");
                }
            }
            if remaining.is_zero() {
                after_deadline += 1;
                if after_deadline >= MAX_FRAMES_AFTER_DEADLINE {
                    return Err(self.timeout_error(timeout));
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

    fn virtual_time(&self) -> bool {
        self.io.virtual_time()
    }

    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        self.io.replayed_hold(axis)
    }
}

/// The gateway's own API, beside the [`Hal`] the algorithms use.
impl<F: FrameIo> Gateway<F> {
    /// Allow drive enable (where [`GatewayConfig::require_arm`] is set, enable is refused
    /// until this is called).
    pub fn arm(&mut self) -> Result<(), HalError> {
        self.armed = true;
        Ok(())
    }

    /// Forbid drive enable and send zero references with enable cleared on both axes.
    pub fn disarm(&mut self) -> Result<(), HalError> {
        self.armed = false;
        self.zero_both()
    }

    /// The I/O node's last status frame, if one has been received.
    pub fn node_status(&self) -> Option<NodeStatus> {
        self.node_status
    }

    /// The gateway's own counters.
    pub fn stats(&self) -> HalStats {
        self.stats
    }
}

impl<F: FrameIo> Drop for Gateway<F> {
    fn drop(&mut self) {
        // Best effort: the link may already be gone.
        if let Err(e) = self.zero_both() {
            tracing::debug!(error = %e, "could not send zero references on drop");
        }
    }
}
