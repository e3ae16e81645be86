//! Replaying a log into the live code: the logged received frames go into the project's own
//! [`Gateway`] (tick assembly, sensor check) through [`ReplayIo`], the very same sans-IO
//! experiment runs on them through the very same driver (`tuner::driver`: guards, start-up
//! probe, soft limits), and every command it sends is compared with the command the log has
//! at that place.
//!
//! A candump log written by `--log-frames` is the exact sequence of the live run's
//! `FrameIo` calls (the recorder logs each frame as `recv` returns it or `send` is called, on
//! the loop's own thread), so the replayed gateway sees the same frames in the same order and
//! the tuner — which reads no clock and draws no unseeded random number — computes the same
//! commands. Where it does (within one D/A LSB), the identified values are the live ones.

use std::cell::Cell;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use hal::gateway::{Gateway, GatewayConfig};
use hal::protocol::{CommandFrame, Message};
use hal::{Axis, CanFrame, FrameIo, HalError, RxFrame};
use serde::{Deserialize, Serialize};
use tuner::driver::{self, DriverConfig, TickInfo};
use tuner::experiment::Experiment;
use tuner::outcome::AxisOutcome;
use tuner::procedure::TuneConfig;

use super::log::Event;

/// Two commands differing by at most this many D/A counts on each reference are the same.
pub const LSB_TOLERANCE: i32 = 1;

/// Where the replayed commands first left the logged ones.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Divergence {
    pub line: usize,
    pub what: String,
}

/// How the replayed commands compared with the logged ones.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Comparison {
    /// Logged commands compared with a replayed one.
    pub commands_compared: u64,
    /// Largest difference of a phase reference, D/A counts.
    pub max_diff_lsb: i32,
    /// The first command outside [`LSB_TOLERANCE`], or the first frame out of step.
    pub divergence: Option<Divergence>,
    /// Log lines consumed by the replay.
    pub last_line: usize,
}

impl Comparison {
    pub fn reproduced(&self) -> bool {
        self.divergence.is_none() && self.commands_compared > 0
    }
}

fn is_command(e: &Event) -> bool {
    matches!(e.msg, Some(Message::Command(_)))
}

fn describe(c: &CommandFrame) -> String {
    format!(
        "CMD_{} tick {} i_r_ref {} i_s_ref {} enable {}",
        c.axis.name().to_uppercase(),
        c.tick,
        c.i_r_ref_raw,
        c.i_s_ref_raw,
        u8::from(c.enable)
    )
}

/// A [`FrameIo`] that serves the logged received frames and checks the sent ones against
/// the logged commands (see the module docs). The end of the log, or a frame out of step,
/// is `Disconnected`: the driver stops there as it would on a lost link.
#[derive(Debug)]
pub struct ReplayIo<'a> {
    events: &'a [Event],
    pos: usize,
    pub cmp: Comparison,
    /// The log line of the last frame served (shared with the driver's tick callback).
    line: Rc<Cell<usize>>,
}

impl<'a> ReplayIo<'a> {
    pub fn new(events: &'a [Event]) -> Self {
        ReplayIo {
            events,
            pos: 0,
            cmp: Comparison::default(),
            line: Rc::new(Cell::new(0)),
        }
    }

    fn diverge(&mut self, line: usize, what: String) {
        if self.cmp.divergence.is_none() {
            self.cmp.divergence = Some(Divergence { line, what });
        }
    }
}

impl FrameIo for ReplayIo<'_> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        let Ok(Message::Command(got)) = hal::protocol::decode(frame) else {
            return Ok(());
        };
        let Some(e) = self.events.get(self.pos) else {
            // Past the end of the log (the zero references on exit): nothing to compare.
            return Ok(());
        };
        let line = e.line;
        match e.msg {
            Some(Message::Command(want)) => {
                self.pos += 1;
                self.cmp.last_line = line;
                self.cmp.commands_compared += 1;
                let d = (i32::from(want.i_r_ref_raw) - i32::from(got.i_r_ref_raw))
                    .abs()
                    .max((i32::from(want.i_s_ref_raw) - i32::from(got.i_s_ref_raw)).abs());
                self.cmp.max_diff_lsb = self.cmp.max_diff_lsb.max(d);
                if want.axis != got.axis
                    || want.tick != got.tick
                    || want.enable != got.enable
                    || d > LSB_TOLERANCE
                {
                    self.diverge(
                        line,
                        format!(
                            "the log has {}, the replayed tuner sent {}",
                            describe(&want),
                            describe(&got)
                        ),
                    );
                }
            }
            _ => self.diverge(
                line,
                format!(
                    "the replayed tuner sent {} where the log has a received frame",
                    describe(&got)
                ),
            ),
        }
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let Some(e) = self.events.get(self.pos) else {
            return Err(HalError::Disconnected("end of the log".into()));
        };
        if is_command(e) {
            let what = match e.msg {
                Some(Message::Command(c)) => describe(&c),
                _ => String::new(),
            };
            let line = e.line;
            self.diverge(
                line,
                format!("the replayed tuner waited for a sensor frame where the log has {what}"),
            );
            return Err(HalError::Disconnected(format!(
                "replay out of step at line {line}"
            )));
        }
        self.pos += 1;
        self.cmp.last_line = e.line;
        self.line.set(e.line);
        Ok(Some(RxFrame {
            frame: e.frame,
            timestamp: None,
        }))
    }

    /// The log waits for the replayed tuner: work between ticks runs inline, and the driver
    /// holds the ticks the live run held ([`FrameIo::replayed_hold`]).
    fn virtual_time(&self) -> bool {
        true
    }

    /// The logged commands on `axis` from here that are zero with the drive enabled, in a
    /// row: the live run's hold while its work ran (on a link; none in virtual time, where
    /// the next command is the next phase's). A command with enable cleared (the zero on
    /// exit) ends the run.
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        let held = self
            .events
            .get(self.pos..)
            .unwrap_or_default()
            .iter()
            .filter_map(|e| match e.msg {
                Some(Message::Command(c)) if c.axis == axis => Some(c),
                _ => None,
            })
            .take_while(|c| c.enable && c.i_r_ref_raw == 0 && c.i_s_ref_raw == 0)
            .count();
        Some(u32::try_from(held).unwrap_or(u32::MAX))
    }
}

/// The gateway as the live commands opened it (sensor check on, armed).
fn gateway(events: &[Event]) -> Gateway<ReplayIo<'_>> {
    let mut gw = Gateway::new(ReplayIo::new(events), GatewayConfig { require_arm: false });
    crate::connect::configure_gateway(&mut gw);
    let _ = gw.arm();
    gw
}

/// A driver configuration for a replay: the live one, without the Ctrl-C flag.
fn replay_driver(mut drv: DriverConfig) -> DriverConfig {
    drv.stop = Arc::new(AtomicBool::new(false));
    drv
}

/// Skip what a hardware link's resync discarded: start at the sensor frames of the tick the
/// first logged command answers ([`tick_start`]; the sim's first tick is the log's first:
/// nothing skipped).
pub fn start_index(events: &[Event]) -> usize {
    let first_cmd = events.iter().enumerate().find_map(|(i, e)| match e.msg {
        Some(Message::Command(c)) => Some((i, c.tick)),
        _ => None,
    });
    let Some((at, t)) = first_cmd else { return 0 };
    tick_start(events, at, t).unwrap_or(0)
}

/// Where the tick `tick`, which the command at `cmd` answers, starts in the log: at the last
/// sensor frame of each axis for that tick before the command, the earlier of the two. A
/// lockstep node resends a tick's frames while it waits for the client (a loaded machine
/// logged tick 0 twice before the tuner's first command), and a link's resync discards
/// some: the live gateway delivered the tick on its last frames. `None` without both.
fn tick_start(events: &[Event], cmd: usize, tick: u16) -> Option<usize> {
    let before = events.get(..cmd)?;
    let last = |axis: Axis| {
        before.iter().rposition(
            |e| matches!(e.msg, Some(Message::Sensor(s)) if s.tick == tick && s.axis == axis),
        )
    };
    Some(last(Axis::Az)?.min(last(Axis::El)?))
}

/// One axis of a replayed tune.
#[derive(Debug)]
pub struct TuneReplay {
    pub axis: Axis,
    pub outcome: Option<AxisOutcome>,
    /// What the replayed procedure had identified when it ended.
    pub identified: Option<tuner::outcome::Identified>,
    pub error: Option<String>,
    /// The comparison as it stood when this axis' replay ended.
    pub cmp: Comparison,
    /// The log line of the first tick of the verification: the identification (and the
    /// design) were over by then.
    pub verify_line: Option<usize>,
}

impl TuneReplay {
    /// Whether the identification was reproduced: no divergence before the verification.
    pub fn identification_reproduced(&self) -> bool {
        self.cmp.commands_compared > 0
            && match (&self.cmp.divergence, self.verify_line) {
                (None, _) => true,
                (Some(d), Some(v)) => d.line > v,
                (Some(_), None) => false,
            }
    }
}

/// Where `axis`' part of a tune starts: the sensor frames of the tick its first enabled
/// command answers (the probe's rest sends u = 0 with the drive enabled; the other axis is
/// held with enable cleared).
pub fn axis_start(events: &[Event], axis: Axis) -> Option<usize> {
    let (at, tick) = events.iter().enumerate().find_map(|(i, e)| match e.msg {
        Some(Message::Command(c)) if c.axis == axis && c.enable => Some((i, c.tick)),
        _ => None,
    })?;
    tick_start(events, at, tick).or_else(|| {
        events
            .iter()
            .position(|e| matches!(e.msg, Some(Message::Sensor(s)) if s.tick == tick))
    })
}

/// Replay a `tune` on `axes` over `events`: each axis from its own start ([`axis_start`]),
/// in a fresh gateway (the live `tune` restarts the gateway's sequence before each axis), so
/// one axis out of step does not take the other with it.
pub fn replay_tune(
    events: &[Event],
    axes: &[Axis],
    tune: &TuneConfig,
    drv: DriverConfig,
) -> Vec<TuneReplay> {
    let drv = replay_driver(drv);
    let mut out = Vec::new();
    for &axis in axes {
        let Some(start) = axis_start(events, axis) else {
            continue;
        };
        let mut gw = gateway(&events[start..]);
        let line = Rc::clone(&gw.io_mut().line);
        let mut verify_line = None;
        let run = driver::tune_axis(&mut gw, axis, tune, &drv, &mut |t: &TickInfo<'_>| {
            if t.phase == "verify" && verify_line.is_none() {
                verify_line = Some(line.get());
            }
        });
        let cmp = std::mem::take(&mut gw.io_mut().cmp);
        out.push(TuneReplay {
            axis,
            outcome: run.outcome,
            identified: run.identified,
            error: run.result.err().map(|e| e.to_string()),
            cmp,
            verify_line,
        });
    }
    out
}

/// Replay one single experiment (`eodtune relay`, `step`, …) on `axis` over `events`; the
/// run's error (the end of the log is one) is returned beside the comparison.
pub fn replay_experiment<E: Experiment + Send>(
    events: &[Event],
    axis: Axis,
    exp: &mut E,
    drv: DriverConfig,
) -> (Comparison, Option<String>) {
    let mut drv = replay_driver(drv);
    drv.max_plant_time_s = f64::MAX;
    let mut gw = gateway(&events[start_index(events)..]);
    let r = driver::run_experiment(&mut gw, axis, exp, &drv, &mut |_: &TickInfo<'_>| {});
    let cmp = std::mem::take(&mut gw.io_mut().cmp);
    (cmp, r.err().map(|e| e.to_string()))
}
