//! Timing of the 512 Hz loop as the client sees it (`--timing-json FILE`): the tick-period
//! error (arrival of tick n − arrival of tick n−1 − 1953.125 µs), the sensor-to-command
//! latency (arrival of a tick's data at the client − the last command frame answering it
//! written), missed deadlines, and the resident set size at start and end. Percentiles come
//! from hdrhistogram (3 significant digits).
//!
//! "Arrival" is when the backend read the tick's last sensor frame (`TickSample::rx_time`:
//! the SLCAN host stamps the read that returned its bytes), on the monotonic clock.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Result;
use hal::gateway::Gateway;
use hal::{Axis, FrameIo, Hal, HalError, NodeStatus, PhaseRefs, TickSample, Timestamp};
use hdrhistogram::Histogram;
use serde::Serialize;

/// The nominal tick period, ns (1/512 s).
pub const NOMINAL_PERIOD_NS: u64 = 1_953_125;
/// Longest value a histogram holds, ns (60 s); longer ones are clamped to it.
const MAX_NS: u64 = 60_000_000_000;

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds")
}

/// The command answering a tick, not yet complete.
#[derive(Debug, Clone, Copy)]
struct Pending {
    tick: u16,
    arrival: Instant,
    last_write: Option<Instant>,
}

/// Everything measured of one run.
#[derive(Debug)]
pub struct TickTiming {
    started: Instant,
    rss_start_kb: Option<u64>,
    /// |actual period − nominal|, ns, for consecutive ticks.
    period_error_ns: Histogram<u64>,
    period_ns: Histogram<u64>,
    latency_ns: Histogram<u64>,
    prev: Option<(u16, Instant)>,
    pending: Option<Pending>,
    ticks: u64,
    /// Ticks that arrived more than one period later than the one before.
    late_ticks: u64,
    /// Commands written more than one period after their tick's data arrived.
    late_commands: u64,
    /// Ticks never seen (a gap in the counter).
    skipped_ticks: u64,
    /// Ticks read but not answered by any command.
    unanswered_ticks: u64,
    /// The I/O node's last status frame (its own overrun and watchdog counters).
    node: Option<NodeStatus>,
}

impl Default for TickTiming {
    fn default() -> Self {
        Self::new()
    }
}

/// The arrival of a tick on the monotonic clock: its receive time where the backend knows
/// it, else now.
pub fn arrival_of(rx_time: Option<Timestamp>) -> Instant {
    let now = Instant::now();
    let age = rx_time
        .and_then(|t| Timestamp::now().checked_duration_since(t))
        .filter(|age| *age < Duration::from_secs(1));
    age.and_then(|a| now.checked_sub(a)).unwrap_or(now)
}

impl TickTiming {
    pub fn new() -> Self {
        TickTiming {
            started: Instant::now(),
            rss_start_kb: crate::rt::vm_rss_kb(),
            period_error_ns: histogram(),
            period_ns: histogram(),
            latency_ns: histogram(),
            prev: None,
            pending: None,
            ticks: 0,
            late_ticks: 0,
            late_commands: 0,
            skipped_ticks: 0,
            unanswered_ticks: 0,
            node: None,
        }
    }

    fn close_pending(&mut self) {
        if let Some(p) = self.pending.take() {
            match p.last_write {
                Some(w) => {
                    let ns = w.saturating_duration_since(p.arrival).as_nanos() as u64;
                    self.latency_ns.saturating_record(ns.max(1));
                    if ns > NOMINAL_PERIOD_NS {
                        self.late_commands += 1;
                    }
                }
                None => self.unanswered_ticks += 1,
            }
        }
    }

    /// A complete tick arrived.
    pub fn on_tick(&mut self, tick: u16, arrival: Instant) {
        if let Some((last, last_at)) = self.prev {
            let gap = tick.wrapping_sub(last);
            if gap == 0 || gap > u16::MAX / 2 {
                return; // a duplicate or a stale tick: not a new period
            }
            if gap == 1 {
                let ns = arrival.saturating_duration_since(last_at).as_nanos() as u64;
                self.period_ns.saturating_record(ns.max(1));
                self.period_error_ns
                    .saturating_record(ns.abs_diff(NOMINAL_PERIOD_NS).max(1));
                if ns > 2 * NOMINAL_PERIOD_NS {
                    self.late_ticks += 1;
                }
            } else {
                self.skipped_ticks += u64::from(gap - 1);
            }
        }
        self.close_pending();
        self.prev = Some((tick, arrival));
        self.pending = Some(Pending {
            tick,
            arrival,
            last_write: None,
        });
        self.ticks += 1;
    }

    /// A read ended without a tick (timeout, error): what follows is the driver's exit zero,
    /// answering a tick long past its deadline, not a command of the loop; it is not timed.
    pub fn on_read_failed(&mut self) {
        self.close_pending();
    }

    /// A command frame answering `tick` was written.
    pub fn on_write(&mut self, tick: u16) {
        if let Some(p) = self.pending.as_mut()
            && p.tick == tick
        {
            p.last_write = Some(Instant::now());
        }
    }

    /// The summary; `outcome` is `"ok"` or the error that ended the run.
    pub fn summary(&mut self, outcome: &str) -> TimingSummary {
        self.close_pending();
        let us = |h: &Histogram<u64>| Percentiles::of(h);
        TimingSummary {
            outcome: outcome.to_string(),
            nominal_period_us: NOMINAL_PERIOD_NS as f64 / 1e3,
            wall_s: self.started.elapsed().as_secs_f64(),
            ticks: self.ticks,
            period_error_us: us(&self.period_error_ns),
            period_us: us(&self.period_ns),
            latency_us: us(&self.latency_ns),
            missed_deadlines: MissedDeadlines {
                late_ticks: self.late_ticks,
                late_commands: self.late_commands,
                skipped_ticks: self.skipped_ticks,
                total: self.late_ticks + self.late_commands + self.skipped_ticks,
            },
            unanswered_ticks: self.unanswered_ticks,
            vm_rss_kb: Rss {
                start: self.rss_start_kb,
                end: crate::rt::vm_rss_kb(),
            },
            realtime: crate::rt::state(),
            node: self.node.map(|n| NodeCounters {
                overruns: n.overrun_count,
                rejected: n.rejected_count,
                watchdog_trips: n.watchdog_count,
            }),
            histograms: Histograms {
                period_error_ns: buckets(&self.period_error_ns),
                latency_ns: buckets(&self.latency_ns),
            },
        }
    }

    /// Write the summary of a listener that answers nothing (`record`): no latency, and
    /// no tick counts as unanswered.
    pub fn write_periods_only(&mut self, path: &Path, outcome: &str) -> Result<()> {
        self.pending = None;
        let mut s = self.summary(outcome);
        s.unanswered_ticks = 0;
        let text = serde_json::to_string_pretty(&s)? + "\n";
        crate::output::write_atomic(path, text.as_bytes())
    }

    /// Write the summary to `path` (atomically).
    pub fn write(&mut self, path: &Path, outcome: &str) -> Result<()> {
        let s = self.summary(outcome);
        let text = serde_json::to_string_pretty(&s)? + "\n";
        crate::output::write_atomic(path, text.as_bytes())
    }
}

/// Percentiles of one histogram, µs (`null` fields when nothing was recorded).
#[derive(Debug, Clone, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub min: Option<f64>,
    pub mean: Option<f64>,
    pub p50: Option<f64>,
    pub p90: Option<f64>,
    pub p99: Option<f64>,
    pub p99_9: Option<f64>,
    pub p99_99: Option<f64>,
    pub max: Option<f64>,
}

impl Percentiles {
    fn of(h: &Histogram<u64>) -> Self {
        let n = h.len();
        let at = |q: f64| (n > 0).then(|| h.value_at_quantile(q) as f64 / 1e3);
        Percentiles {
            count: n,
            min: (n > 0).then(|| h.min() as f64 / 1e3),
            mean: (n > 0).then(|| h.mean() / 1e3),
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            p99_9: at(0.999),
            p99_99: at(0.9999),
            max: (n > 0).then(|| h.max() as f64 / 1e3),
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct MissedDeadlines {
    /// A tick that arrived more than one period after the one before it.
    pub late_ticks: u64,
    /// A command written more than one period after its tick's data arrived.
    pub late_commands: u64,
    /// Ticks that never arrived (a gap in the counter).
    pub skipped_ticks: u64,
    pub total: u64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Rss {
    pub start: Option<u64>,
    pub end: Option<u64>,
}

/// The `--timing-json` file.
#[derive(Debug, Clone, Serialize)]
pub struct TimingSummary {
    pub outcome: String,
    pub nominal_period_us: f64,
    pub wall_s: f64,
    pub ticks: u64,
    /// |actual period − nominal|, consecutive ticks.
    pub period_error_us: Percentiles,
    pub period_us: Percentiles,
    /// Tick arrival → last command frame for it written.
    pub latency_us: Percentiles,
    pub missed_deadlines: MissedDeadlines,
    pub unanswered_ticks: u64,
    pub vm_rss_kb: Rss,
    /// What `--realtime` achieved (`null` without it).
    pub realtime: Option<crate::rt::RtState>,
    /// The I/O node's own counters from its last NODE_STATUS (`null` if none was seen).
    pub node: Option<NodeCounters>,
    /// The histograms themselves, to merge several runs: `[value_ns, count]` per recorded
    /// bucket (the bucket's highest value, as the percentiles above report it).
    pub histograms: Histograms,
}

#[derive(Debug, Clone, Serialize)]
pub struct Histograms {
    pub period_error_ns: Vec<[u64; 2]>,
    pub latency_ns: Vec<[u64; 2]>,
}

fn buckets(h: &Histogram<u64>) -> Vec<[u64; 2]> {
    h.iter_recorded()
        .map(|v| [v.value_iterated_to(), v.count_at_value()])
        .collect()
}

/// The I/O node's counters (its NODE_STATUS frame; 16 bits, saturating at the node).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct NodeCounters {
    /// Ticks the node produced more than half a period late on its own clock.
    pub overruns: u16,
    pub rejected: u16,
    pub watchdog_trips: u16,
}

/// A [`Hal`] over a gateway that times the loop running through it (and keeps the node's
/// last status for the timing summary).
#[derive(Debug)]
pub struct Timed<'t, F: FrameIo> {
    pub inner: &'t mut Gateway<F>,
    pub timing: &'t mut TickTiming,
}

impl<F: FrameIo> Hal for Timed<'_, F> {
    fn read_tick(&mut self, timeout: Duration) -> Result<TickSample, HalError> {
        let s = self.inner.read_tick(timeout).inspect_err(|_| {
            self.timing.on_read_failed();
        })?;
        self.timing.on_tick(s.tick, arrival_of(s.rx_time));
        self.timing.node = self.inner.node_status();
        Ok(s)
    }
    fn write_axis(&mut self, tick: u16, axis: Axis, refs: PhaseRefs) -> Result<(), HalError> {
        let r = self.inner.write_axis(tick, axis, refs);
        self.timing.on_write(tick);
        r
    }
    fn virtual_time(&self) -> bool {
        self.inner.virtual_time()
    }
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        self.inner.replayed_hold(axis)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periods_latencies_and_missed_deadlines_are_counted() {
        let mut t = TickTiming::new();
        let t0 = Instant::now();
        let period = Duration::from_nanos(NOMINAL_PERIOD_NS);
        // ticks 0..=3 on time, each answered 100 µs after arrival (written "now" ≥ arrival)
        for n in 0..4u16 {
            t.on_tick(n, t0 + period * u32::from(n));
            t.on_write(n);
        }
        // tick 4 arrives 2.5 periods after tick 3: late; tick 5 is skipped; tick 6 unanswered
        t.on_tick(4, t0 + period * 3 + period * 5 / 2);
        t.on_write(4);
        t.on_tick(6, t0 + period * 7);
        t.on_tick(6, t0 + period * 7); // duplicate: ignored
        t.on_read_failed(); // tick 6 never answered; the exit zero after it is not timed
        t.on_write(6);
        let s = t.summary("ok");
        assert_eq!(s.ticks, 6);
        assert_eq!(s.period_us.count, 4);
        assert_eq!(s.missed_deadlines.late_ticks, 1);
        assert_eq!(s.missed_deadlines.skipped_ticks, 1);
        assert_eq!(s.unanswered_ticks, 1);
        assert_eq!(s.latency_us.count, 5);
        let p50 = s.period_error_us.p50.expect("recorded");
        assert!(p50 < 5.0, "{p50}");
        let max = s.period_error_us.max.expect("recorded");
        assert!((max - 1.5 * 1953.125).abs() < 5.0, "{max}");
        let n: u64 = s.histograms.period_error_ns.iter().map(|b| b[1]).sum();
        assert_eq!(n, 4);
    }
}
