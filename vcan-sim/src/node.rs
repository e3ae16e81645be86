//! The I/O node in front of TR-Driv, as a sans-IO state machine: frames in, frames out.
//!
//! It owns the [`Plant`] and speaks the protocol of `docs/protocol.dbc`: every tick it emits
//! one `SENS_*` frame per axis, it takes `CMD_*` frames, applies the drive watchdog, injects
//! the configured faults and reports itself in `NODE_STATUS`/`NODE_STATS` at 10 Hz. Time is
//! the tick counter; randomness (frame loss) is seeded. The transports in [`crate::server`]
//! decide *when* [`IoNode::advance`] is called (lockstep or real time).

use hal::protocol::{self, CommandFrame, Message, SensorFrame, StatsFrame};
use hal::{Axis, CanFrame, NodeState, NodeStatus, PhaseRefs};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::plant::Plant;

/// Faults to inject, for reliability tests (`--fault`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Drop each sensor frame with this probability.
    pub loss_probability: f64,
    /// Go quiet (send nothing) after this much plant time, s.
    pub silence_after_s: Option<f64>,
    /// Corrupt each byte on the serial line with this probability (serial transport only).
    pub garbage_probability: f64,
}

impl Faults {
    /// Parse one `--fault` argument (`loss=P`, `silence_after=S`, `garbage=P`) into `self`.
    pub fn apply_arg(&mut self, arg: &str) -> Result<(), String> {
        let (key, value) = arg.split_once('=').ok_or_else(|| {
            format!("fault {arg:?}: expected KEY=VALUE (loss=P, silence_after=S, garbage=P)")
        })?;
        let v: f64 = value
            .trim()
            .parse()
            .map_err(|_| format!("fault {arg:?}: {value:?} is not a number"))?;
        let prob = |v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(v)
            } else {
                Err(format!("fault {arg:?}: probability must be within 0..=1"))
            }
        };
        match key.trim() {
            "loss" => self.loss_probability = prob(v)?,
            "garbage" => self.garbage_probability = prob(v)?,
            "silence_after" => {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("fault {arg:?}: silence_after must be ≥ 0 s"));
                }
                self.silence_after_s = Some(v);
            }
            other => {
                return Err(format!(
                    "unknown fault {other:?} (known: loss=P, silence_after=S, garbage=P)"
                ));
            }
        }
        Ok(())
    }
}

/// Node behaviour that is not the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeConfig {
    /// No valid enabled command for this many ticks zeroes the current (10 ms ≈ 6 ticks).
    pub watchdog_ticks: u64,
    /// Status and stats frames every this many ticks (51 ≈ 10 Hz).
    pub status_period_ticks: u64,
    /// A command answering a tick older than this many ticks is rejected.
    pub max_command_age_ticks: u16,
    pub faults: Faults,
    /// Seed for fault injection.
    pub seed: u64,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            watchdog_ticks: watchdog_ticks_for(0.010),
            status_period_ticks: 51,
            max_command_age_ticks: 4,
            faults: Faults::default(),
            seed: 0,
        }
    }
}

/// Ticks of silence that trip a watchdog of `seconds`.
pub fn watchdog_ticks_for(seconds: f64) -> u64 {
    (seconds * hal::FS_HZ).ceil().max(1.0) as u64
}

/// Counters the node reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeCounters {
    pub commands_received: u64,
    pub rejected: u64,
    pub malformed: u64,
    pub watchdog_trips: u64,
    pub sensor_drops: u64,
    pub garbage_bytes: u64,
    pub lockstep_timeouts: u64,
    pub overruns: u64,
}

/// The I/O node: plant + protocol + watchdog + faults.
#[derive(Debug)]
pub struct IoNode {
    plant: Plant,
    cfg: NodeConfig,
    rng: ChaCha8Rng,
    /// The tick whose sensor frames were last emitted (the one commands should answer).
    tick: u64,
    /// Latest accepted command per axis, and the tick it answered.
    cmd: [PhaseRefs; 2],
    cmd_tick: [Option<u64>; 2],
    /// Last tick at which a valid enabled command arrived, per axis.
    last_enabled_cmd: [Option<u64>; 2],
    watchdog_tripped: [bool; 2],
    /// Lockstep: the commands of the current tick did not all arrive in time.
    timed_out: bool,
    counters: NodeCounters,
}

impl IoNode {
    pub fn new(plant: Plant, cfg: NodeConfig) -> Self {
        IoNode {
            plant,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed_f417),
            cfg,
            tick: 0,
            cmd: [PhaseRefs::ZERO; 2],
            cmd_tick: [None; 2],
            last_enabled_cmd: [None; 2],
            watchdog_tripped: [false; 2],
            timed_out: false,
            counters: NodeCounters::default(),
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    pub fn config(&self) -> &NodeConfig {
        &self.cfg
    }

    pub fn counters(&self) -> NodeCounters {
        self.counters
    }

    /// The tick whose sensor frames were emitted last.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn time_s(&self) -> f64 {
        self.tick as f64 / hal::FS_HZ
    }

    /// True once the configured `silence_after` has passed: the node sends nothing.
    pub fn silenced(&self) -> bool {
        self.cfg
            .faults
            .silence_after_s
            .is_some_and(|s| self.time_s() >= s)
    }

    /// Report the serial transport's running total of garbage bytes (corrupted by fault
    /// injection or received from the client).
    pub fn set_garbage_bytes(&mut self, total: u64) {
        self.counters.garbage_bytes = total;
    }

    /// Count a realtime deadline overrun (by the realtime transport).
    pub fn count_overrun(&mut self) {
        self.counters.overruns += 1;
    }

    /// Count an undecodable frame or line seen by the transport.
    pub fn count_malformed(&mut self) {
        self.counters.malformed += 1;
    }

    /// Feed one received frame. Commands for the current tick (or a few ticks old) are
    /// accepted; anything else is counted and ignored.
    pub fn handle_frame(&mut self, frame: &CanFrame) {
        match protocol::decode(frame) {
            Ok(Message::Command(c)) => self.handle_command(&c),
            Ok(_) => {} // our own frame types echoed back, or another node: ignore
            Err(_) => self.counters.malformed += 1,
        }
    }

    fn handle_command(&mut self, c: &CommandFrame) {
        self.counters.commands_received += 1;
        let i = c.axis.index();
        // The tick field is the low 16 bits of the node tick the controller answers.
        let age = (self.tick as u16).wrapping_sub(c.tick);
        let refs = c.to_refs();
        let finite = refs.i_r_ref_volts.is_finite() && refs.i_s_ref_volts.is_finite();
        if age > self.cfg.max_command_age_ticks || !finite {
            self.counters.rejected += 1;
            return;
        }
        let answered = self.tick - u64::from(age);
        if self.cmd_tick[i].is_some_and(|t| t > answered) {
            self.counters.rejected += 1; // older than what we already have
            return;
        }
        self.cmd[i] = refs;
        self.cmd_tick[i] = Some(answered);
        if refs.enable {
            self.last_enabled_cmd[i] = Some(self.tick);
            self.watchdog_tripped[i] = false;
        }
    }

    /// Lockstep: have both axes answered the current tick?
    pub fn commands_complete(&self) -> bool {
        self.cmd_tick.iter().all(|t| *t == Some(self.tick))
    }

    /// Lockstep: the commands for the current tick did not all arrive in time. An axis
    /// whose command for this tick is missing gets zero for it.
    pub fn note_lockstep_timeout(&mut self) {
        self.counters.lockstep_timeouts += 1;
        self.timed_out = true;
    }

    /// The references applied to the plant for the current tick, after the watchdog.
    fn applied(&mut self, axis: Axis) -> PhaseRefs {
        let i = axis.index();
        let refs = self.cmd[i];
        if !refs.enable {
            return PhaseRefs::ZERO;
        }
        let quiet_for = self.last_enabled_cmd[i].map_or(u64::MAX, |t| self.tick - t);
        if quiet_for >= self.cfg.watchdog_ticks {
            if !self.watchdog_tripped[i] {
                self.watchdog_tripped[i] = true;
                self.counters.watchdog_trips += 1;
                self.plant.inhibit_drive(axis);
                tracing::warn!(axis = %axis, tick = self.tick, "drive watchdog tripped: current zeroed");
            }
            return PhaseRefs::ZERO;
        }
        if self.timed_out && self.cmd_tick[i] != Some(self.tick) {
            return PhaseRefs::ZERO;
        }
        // A missing command holds the last one (the D/A holds) until the watchdog trips.
        refs
    }

    /// Emit the frames of the current tick (sensor frames, and status every ~100 ms).
    pub fn emit(&mut self, out: &mut impl FnMut(CanFrame)) {
        if self.silenced() {
            return;
        }
        self.emit_sensors(out);
        if self.tick.is_multiple_of(self.cfg.status_period_ticks) {
            out(protocol::encode(&Message::Status(self.status())));
            out(protocol::encode(&Message::Stats(self.stats_frame())));
        }
    }

    /// Send the current tick's sensor frames again (lockstep, while waiting for a client).
    /// Loss injection and silence apply as to any sensor frame; status frames are not
    /// repeated.
    pub fn resend_sensors(&mut self, out: &mut impl FnMut(CanFrame)) {
        if self.silenced() {
            return;
        }
        self.emit_sensors(out);
    }

    fn emit_sensors(&mut self, out: &mut impl FnMut(CanFrame)) {
        let samples = self.plant.sample();
        for axis in Axis::ALL {
            if self.cfg.faults.loss_probability > 0.0
                && self.rng.random::<f64>() < self.cfg.faults.loss_probability
            {
                self.counters.sensor_drops += 1;
                continue;
            }
            let f = SensorFrame::from_sample(axis, self.tick as u16, &samples[axis.index()]);
            out(protocol::encode(&Message::Sensor(f)));
        }
    }

    /// Step the plant one tick with the commands answering the current tick, then emit the
    /// new tick's frames.
    pub fn advance(&mut self, out: &mut impl FnMut(CanFrame)) {
        let cmds = [self.applied(Axis::Az), self.applied(Axis::El)];
        self.timed_out = false;
        self.plant.step(&cmds);
        self.tick += 1;
        self.emit(out);
    }

    pub fn status(&self) -> NodeStatus {
        let enabled = self.cmd.iter().any(|c| c.enable);
        let watchdog = self.watchdog_tripped.iter().any(|&t| t);
        let end_stop = Axis::ALL.iter().any(|&a| self.plant.truth(a).end_stop_hit);
        let sat = |v: u64| v.min(u64::from(u16::MAX)) as u16;
        NodeStatus {
            state: if watchdog || end_stop {
                NodeState::Fault
            } else if enabled {
                NodeState::Running
            } else {
                NodeState::Idle
            },
            fault_watchdog: watchdog,
            fault_end_stop: end_stop,
            fault_overrun: self.counters.overruns > 0,
            fault_cmd_rejected: self.counters.rejected > 0,
            overrun_count: sat(self.counters.overruns),
            rejected_count: sat(self.counters.rejected),
            watchdog_count: sat(self.counters.watchdog_trips),
        }
    }

    pub fn stats_frame(&self) -> StatsFrame {
        let sat = |v: u64| v.min(u64::from(u16::MAX)) as u16;
        StatsFrame {
            sensor_drops: sat(self.counters.sensor_drops),
            garbage_bytes: sat(self.counters.garbage_bytes),
            lockstep_timeouts: sat(self.counters.lockstep_timeouts),
            commands_received: sat(self.counters.commands_received),
        }
    }

    /// True while the axis' drive is held at zero by the watchdog.
    pub fn watchdog_tripped(&self, axis: Axis) -> bool {
        self.watchdog_tripped[axis.index()]
    }
}
