//! Reading a candump log for `eodtune analyze`: every line through `hal::candump`, every
//! standard frame through the project's codec (`hal::protocol`, docs/protocol.dbc), and the
//! tick continuity of each axis' sensor frames.
//!
//! Continuity, per axis, on the `tick` field of `SENS_AZ` / `SENS_EL` (a u16 that wraps at
//! 65536). Each tick is placed on an unwrapped counter relative to the newest tick seen:
//!
//! | the tick is …                                   | counted as                                 |
//! |-------------------------------------------------|--------------------------------------------|
//! | 1 … [`FORWARD_WINDOW`] after the newest          | in sequence (the ticks skipped are missing until they arrive) |
//! | already seen in this sequence                    | a duplicate                                |
//! | up to [`BACK_WINDOW`] before the newest, not seen | out of order (it is no longer missing)     |
//! | anywhere else, and ≤ [`RESTART_MAX_TICK`]         | a restart of the node: a new sequence      |
//! | anywhere else                                    | a jump: a new sequence                     |
//!
//! Missing ticks of a sequence are the ticks between its lowest and highest tick that never
//! arrived; a new sequence starts its count at its first tick (the ticks a restarted node sent
//! before the log saw it are not counted).

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use anyhow::{Context, Result};
use hal::candump::{CandumpReader, LogFrame};
use hal::protocol::{self, Message};
use hal::{CanFrame, NodeStatus};
use serde::{Deserialize, Serialize};

/// A tick up to this far ahead of the newest one continues the sequence (8 s at 512 Hz).
pub const FORWARD_WINDOW: u16 = 4096;
/// A tick up to this far behind the newest one, not seen yet, arrived out of order (125 ms).
pub const BACK_WINDOW: u16 = 64;
/// A tick outside both windows at or below this value is a restarted node (its counter starts
/// at 0; a lossy link may lose its first few ticks).
pub const RESTART_MAX_TICK: u16 = 64;
/// At most this many malformed lines are quoted (all are counted).
const MAX_QUOTED: usize = 20;
/// At most this many node status changes are kept.
const MAX_STATUS_CHANGES: usize = 200;

/// One decoded standard frame of the log, in log order.
#[derive(Debug, Clone)]
pub struct Event {
    pub line: usize,
    /// Log time since the first line, s.
    pub t_s: f64,
    pub frame: CanFrame,
    pub msg: Option<Message>,
}

/// A line the reader refused.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BadLine {
    pub line: usize,
    pub error: String,
}

/// A change of the node's state or fault bits (`NODE_STATUS`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StatusChange {
    pub line: usize,
    pub t_s: f64,
    pub state: u8,
    pub fault_watchdog: bool,
    pub fault_end_stop: bool,
    pub fault_overrun: bool,
    pub fault_cmd_rejected: bool,
    pub overrun_count: u16,
    pub rejected_count: u16,
    pub watchdog_count: u16,
}

/// A discontinuity of an axis' tick counter.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Discontinuity {
    pub line: usize,
    pub from_tick: u16,
    pub to_tick: u16,
    /// `restart` or `jump`.
    pub kind: String,
}

/// Tick continuity of one axis.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Continuity {
    pub frames: u64,
    pub missing: u64,
    pub duplicate: u64,
    pub out_of_order: u64,
    pub restarts: u64,
    pub jumps: u64,
    pub first_tick: Option<u16>,
    pub last_tick: Option<u16>,
    pub discontinuities: Vec<Discontinuity>,
}

/// The unwrapped position of the sequence being followed.
#[derive(Debug, Default)]
struct Tracker {
    c: Continuity,
    started: bool,
    max: i64,
    min: i64,
    seen: HashSet<i64>,
    distinct: u64,
    inserts: u64,
}

impl Tracker {
    fn start(&mut self, tick: u16) {
        self.started = true;
        self.max = i64::from(tick);
        self.min = self.max;
        self.seen.clear();
        self.seen.insert(self.max);
        self.distinct = 1;
    }

    fn close(&mut self) {
        if self.started {
            let span = (self.max - self.min + 1).max(0) as u64;
            self.c.missing += span.saturating_sub(self.distinct);
        }
    }

    fn insert(&mut self, abs: i64) -> bool {
        self.inserts += 1;
        if self.inserts.is_multiple_of(1024) {
            let floor = self.max - i64::from(BACK_WINDOW) - 1;
            self.seen.retain(|&a| a >= floor);
        }
        if self.seen.insert(abs) {
            self.distinct += 1;
            true
        } else {
            false
        }
    }

    /// Returns whether the tick started a new sequence.
    fn push(&mut self, line: usize, tick: u16) -> bool {
        self.c.frames += 1;
        self.c.first_tick.get_or_insert(tick);
        let prev_last = self.c.last_tick;
        self.c.last_tick = Some(tick);
        if !self.started {
            self.start(tick);
            return false;
        }
        let newest = self.max.rem_euclid(65536) as u16;
        let ahead = tick.wrapping_sub(newest);
        let behind = newest.wrapping_sub(tick);
        if ahead == 0 {
            self.c.duplicate += 1;
        } else if ahead <= FORWARD_WINDOW {
            self.max += i64::from(ahead);
            self.insert(self.max);
        } else if behind <= BACK_WINDOW {
            let abs = self.max - i64::from(behind);
            if self.insert(abs) {
                self.c.out_of_order += 1;
                self.min = self.min.min(abs);
            } else {
                self.c.duplicate += 1;
            }
        } else {
            let kind = if tick <= RESTART_MAX_TICK {
                self.c.restarts += 1;
                "restart"
            } else {
                self.c.jumps += 1;
                "jump"
            };
            self.c.discontinuities.push(Discontinuity {
                line,
                from_tick: prev_last.unwrap_or(newest),
                to_tick: tick,
                kind: kind.to_string(),
            });
            self.close();
            self.start(tick);
            return true;
        }
        false
    }
}

/// Everything read from a log.
#[derive(Debug, Default)]
pub struct Log {
    /// Interface names seen, in order of first appearance.
    pub ifaces: Vec<String>,
    pub lines: usize,
    pub events: Vec<Event>,
    pub malformed_lines: u64,
    pub malformed: Vec<BadLine>,
    /// Standard frames per ID (`0x020`; names from `hal::protocol::message_spec`).
    pub frames: BTreeMap<String, u64>,
    pub extended_frames: u64,
    pub remote_frames: u64,
    /// Standard frames the codec refused (unknown ID, wrong DLC).
    pub undecodable_frames: u64,
    /// First and last log time per ID, s.
    pub span: BTreeMap<String, (f64, f64)>,
    pub continuity: [Continuity; 2],
    /// Event indices where a new tick sequence starts (a restart or jump of either axis).
    pub sequence_starts: Vec<usize>,
    pub status_changes: Vec<StatusChange>,
    pub status_changes_dropped: u64,
    pub last_status: Option<NodeStatus>,
    pub first_stats: Option<protocol::StatsFrame>,
    pub last_stats: Option<protocol::StatsFrame>,
    pub duration_s: f64,
}

impl Log {
    /// Frame rate of an ID over the log time, Hz (`None` with fewer than two frames).
    pub fn rate_hz(&self, name: &str) -> Option<f64> {
        let n = *self.frames.get(name)?;
        let (a, b) = *self.span.get(name)?;
        (n >= 2 && b > a).then(|| (n - 1) as f64 / (b - a))
    }
}

fn same_status(a: &NodeStatus, b: &StatusChange) -> bool {
    a.state.raw() == b.state
        && a.fault_watchdog == b.fault_watchdog
        && a.fault_end_stop == b.fault_end_stop
        && a.fault_overrun == b.fault_overrun
        && a.fault_cmd_rejected == b.fault_cmd_rejected
}

/// Read and decode a candump log. A line that does not parse is counted (and the first few
/// quoted with their line number), never fatal; only an unreadable file is an error.
pub fn read(path: &Path) -> Result<Log> {
    let file = std::fs::File::open(path)
        .map_err(|e| crate::BadInput::msg(format!("opening the log {}: {e}", path.display())))?;
    let mut log = Log::default();
    let mut t0: Option<f64> = None;
    let mut trackers = [Tracker::default(), Tracker::default()];
    for item in CandumpReader::new(std::io::BufReader::new(file)) {
        let entry = match item {
            Ok(e) => e,
            Err(hal::candump::CandumpError::Io { line, source }) => {
                return Err(source)
                    .with_context(|| format!("reading the log {} at line {line}", path.display()));
            }
            Err(e) => {
                log.malformed_lines += 1;
                if log.malformed.len() < MAX_QUOTED {
                    log.malformed.push(BadLine {
                        line: e.line(),
                        error: e.to_string(),
                    });
                }
                continue;
            }
        };
        log.lines = entry.line;
        if !log.ifaces.contains(&entry.iface) {
            log.ifaces.push(entry.iface.clone());
        }
        let t_abs = entry.since_epoch.as_secs_f64();
        let t_s = t_abs - *t0.get_or_insert(t_abs);
        log.duration_s = log.duration_s.max(t_s);
        let frame = match entry.frame {
            LogFrame::Standard(f) => f,
            LogFrame::Extended { .. } => {
                log.extended_frames += 1;
                continue;
            }
            LogFrame::Remote { .. } => {
                log.remote_frames += 1;
                continue;
            }
        };
        let msg = protocol::decode(&frame).ok();
        if msg.is_none() {
            log.undecodable_frames += 1;
        }
        let name = format!("{:#05x}", frame.id());
        *log.frames.entry(name.clone()).or_default() += 1;
        let span = log.span.entry(name).or_insert((t_s, t_s));
        span.1 = t_s;
        let index = log.events.len();
        if let Some(Message::Sensor(s)) = &msg {
            let new_sequence = trackers[s.axis.index()].push(entry.line, s.tick);
            // Both axes restart together: one boundary (the first frame that shows it).
            let near = log
                .sequence_starts
                .last()
                .is_some_and(|&i| index.saturating_sub(i) <= 4);
            if new_sequence && !near {
                log.sequence_starts.push(index);
            }
        }
        match &msg {
            Some(Message::Status(st)) => {
                log.last_status = Some(*st);
                let changed = log
                    .status_changes
                    .last()
                    .is_none_or(|c| !same_status(st, c));
                if changed {
                    if log.status_changes.len() < MAX_STATUS_CHANGES {
                        log.status_changes.push(StatusChange {
                            line: entry.line,
                            t_s,
                            state: st.state.raw(),
                            fault_watchdog: st.fault_watchdog,
                            fault_end_stop: st.fault_end_stop,
                            fault_overrun: st.fault_overrun,
                            fault_cmd_rejected: st.fault_cmd_rejected,
                            overrun_count: st.overrun_count,
                            rejected_count: st.rejected_count,
                            watchdog_count: st.watchdog_count,
                        });
                    } else {
                        log.status_changes_dropped += 1;
                    }
                }
            }
            Some(Message::Stats(st)) => {
                log.first_stats.get_or_insert(*st);
                log.last_stats = Some(*st);
            }
            _ => {}
        }
        log.events.push(Event {
            line: entry.line,
            t_s,
            frame,
            msg,
        });
    }
    for (i, mut t) in trackers.into_iter().enumerate() {
        t.close();
        log.continuity[i] = t.c;
    }
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(ticks: &[u16]) -> Continuity {
        let mut t = Tracker::default();
        for (i, &k) in ticks.iter().enumerate() {
            t.push(i + 1, k);
        }
        t.close();
        t.c
    }

    #[test]
    fn gaps_duplicates_out_of_order_and_wrap() {
        // Hand-counted: 65534 65535 0 (wrap) 2 (1 missing) 2 (dup) 5 3 (3 late, 4 missing) 6.
        let c = run(&[65534, 65535, 0, 2, 2, 5, 3, 6]);
        assert_eq!(
            (c.missing, c.duplicate, c.out_of_order, c.restarts),
            (2, 1, 1, 0),
            "{c:?}"
        );
        // The late tick fills its gap: nothing missing.
        let c = run(&[10, 12, 11, 13]);
        assert_eq!((c.missing, c.out_of_order), (0, 1), "{c:?}");
    }

    #[test]
    fn a_restart_starts_a_new_sequence() {
        // 1000..1004, then the node restarts at 0 and loses tick 1.
        let c = run(&[1000, 1001, 1002, 1003, 1004, 0, 2, 3]);
        assert_eq!((c.restarts, c.missing, c.jumps), (1, 1, 0), "{c:?}");
        let c = run(&[100, 101, 30000, 30001]);
        assert_eq!((c.restarts, c.jumps, c.missing), (0, 1, 0), "{c:?}");
        // A restart across the wrap direction: 40000 → 0 is 25536 "ahead", not a gap.
        let c = run(&[40000, 40001, 0, 1]);
        assert_eq!((c.restarts, c.missing), (1, 0), "{c:?}");
    }
}
