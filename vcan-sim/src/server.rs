//! Transports and timing around the sans-IO [`IoNode`]: the same node served over any
//! [`FrameIo`] (SocketCAN, the SLCAN pty, in-process loopback), in lockstep or real time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use hal::error::Error as _;
use hal::{CanFrame, ErrorKind, FrameIo, HalError};

use crate::node::{IoNode, NodeCounters};

/// When the node produces the next tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Its own 512 Hz clock on absolute deadlines; sensor frames every tick; overruns counted.
    Realtime,
    /// Tick n+1 once the commands for tick n arrived for every axis, or after `timeout` with
    /// zero applied (counted). Deterministic over any transport. Until the first command
    /// arrives the node holds tick 0 (no client, no plant time), and while it waits it sends
    /// the current tick's sensor frames again every [`ServeConfig::resend`], so a client that
    /// connects (or reconnects) late gets a tick at once.
    Lockstep { timeout: Duration },
}

/// How a serve loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The configured plant-time duration elapsed.
    Duration,
    /// The stop flag was raised (Ctrl-C).
    Stopped,
    /// The peer went away (in-process client dropped).
    PeerGone,
}

#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub mode: Mode,
    /// Stop after this much plant time.
    pub duration_s: Option<f64>,
    /// Raised by the caller (e.g. on Ctrl-C) to stop the loop.
    pub stop: Arc<AtomicBool>,
    /// The serial transport's garbage-byte total, reported in `NODE_STATS`.
    pub garbage: Option<Arc<AtomicU64>>,
    /// Lockstep: while waiting for the commands of a tick, send its sensor frames again this
    /// often (a late client, a lost frame).
    pub resend: Duration,
}

/// Default [`ServeConfig::resend`]: well inside the tuner's 10 ms sensor-loss bound.
pub const DEFAULT_RESEND: Duration = Duration::from_millis(2);

impl ServeConfig {
    pub fn new(mode: Mode) -> Self {
        ServeConfig {
            mode,
            duration_s: None,
            stop: Arc::new(AtomicBool::new(false)),
            garbage: None,
            resend: DEFAULT_RESEND,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeSummary {
    pub reason: StopReason,
    pub ticks: u64,
    pub wall_s: f64,
    pub counters: NodeCounters,
    /// Realtime: the latest a tick was produced after its deadline, s (0 in lockstep).
    pub max_late_s: f64,
}

fn send_all<F: FrameIo>(io: &mut F, frames: &[CanFrame]) -> Result<(), HalError> {
    for f in frames {
        match io.send(f) {
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::Disconnected => return Err(e),
            Err(e) => tracing::debug!(error = %e, "send failed; frame dropped"),
        }
    }
    Ok(())
}

/// Receive one frame (or time out) and hand it to the node. `Err` only when the peer is gone.
fn pump<F: FrameIo>(node: &mut IoNode, io: &mut F, timeout: Duration) -> Result<(), HalError> {
    match io.recv(timeout) {
        Ok(Some(rx)) => node.handle_frame(&rx.frame),
        Ok(None) => {}
        Err(e) if e.kind() == ErrorKind::Disconnected => return Err(e),
        Err(e) if e.kind() == ErrorKind::Malformed => node.count_malformed(),
        Err(e) => {
            tracing::debug!(error = %e, "receive error");
            // Avoid a hot loop on a persistent error.
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
        }
    }
    Ok(())
}

/// Serve `node` over `io` until the duration elapses, the stop flag is raised or the peer
/// goes away.
pub fn serve<F: FrameIo>(
    node: &mut IoNode,
    io: &mut F,
    cfg: &ServeConfig,
) -> Result<ServeSummary, HalError> {
    let started = Instant::now();
    let start_tick = node.tick();
    let mut out: Vec<CanFrame> = Vec::with_capacity(8);
    let done = |node: &IoNode| cfg.duration_s.is_some_and(|d| node.time_s() >= d);
    let mut max_late = Duration::ZERO;
    let finish = |node: &IoNode, reason, max_late: Duration| ServeSummary {
        reason,
        ticks: node.tick() - start_tick,
        wall_s: started.elapsed().as_secs_f64(),
        counters: node.counters(),
        max_late_s: max_late.as_secs_f64(),
    };

    node.emit(&mut |f| out.push(f));
    if send_all(io, &out).is_err() {
        return Ok(finish(node, StopReason::PeerGone, max_late));
    }
    let period = Duration::from_secs_f64(hal::TS_S);
    let mut anchor = Instant::now();
    let mut n: u32 = 0;
    loop {
        if cfg.stop.load(Ordering::Relaxed) {
            return Ok(finish(node, StopReason::Stopped, max_late));
        }
        if done(node) {
            return Ok(finish(node, StopReason::Duration, max_late));
        }
        match cfg.mode {
            Mode::Lockstep { timeout } => {
                let waiting_since = Instant::now();
                let deadline = waiting_since + timeout;
                let resend = cfg.resend.max(Duration::from_micros(100));
                let mut next_resend = waiting_since + resend;
                while !node.commands_complete() {
                    let now = Instant::now();
                    // No client yet: hold tick 0 rather than run the plant for nobody.
                    let client_seen = node.counters().commands_received > 0;
                    if client_seen && now >= deadline {
                        node.note_lockstep_timeout();
                        break;
                    }
                    if now >= next_resend {
                        out.clear();
                        node.resend_sensors(&mut |f| out.push(f));
                        if send_all(io, &out).is_err() {
                            return Ok(finish(node, StopReason::PeerGone, max_late));
                        }
                        next_resend = now + resend;
                        continue;
                    }
                    let until = if client_seen {
                        deadline.min(next_resend)
                    } else {
                        next_resend
                    };
                    if pump(node, io, until - now).is_err() {
                        return Ok(finish(node, StopReason::PeerGone, max_late));
                    }
                    if cfg.stop.load(Ordering::Relaxed) {
                        return Ok(finish(node, StopReason::Stopped, max_late));
                    }
                }
            }
            Mode::Realtime => {
                n += 1;
                let deadline = anchor + period * n;
                loop {
                    let now = Instant::now();
                    if now >= deadline {
                        let late = now - deadline;
                        max_late = max_late.max(late);
                        if late > period / 2 {
                            node.count_overrun();
                        }
                        if late > period * 5 {
                            // Far behind (suspended, overloaded): re-anchor instead of bursting.
                            anchor = now;
                            n = 0;
                        }
                        break;
                    }
                    if pump(node, io, deadline - now).is_err() {
                        return Ok(finish(node, StopReason::PeerGone, max_late));
                    }
                }
            }
        }
        if let Some(g) = &cfg.garbage {
            node.set_garbage_bytes(g.load(Ordering::Relaxed));
        }
        out.clear();
        node.advance(&mut |f| out.push(f));
        if send_all(io, &out).is_err() {
            return Ok(finish(node, StopReason::PeerGone, max_late));
        }
    }
}

/// In-process lockstep: virtual time, waiting for the client as long as it takes (a dead
/// client is noticed by the loopback disconnecting); the timeout only bounds a client that
/// stops answering.
pub const IN_PROCESS_LOCKSTEP: Mode = Mode::Lockstep {
    timeout: Duration::from_secs(5),
};

/// The built-in emulator for the `sim` interface: the node served on a thread (normally in
/// [`IN_PROCESS_LOCKSTEP`]), joined to the caller by an in-process loopback. The thread ends when the caller drops its
/// end (or after `duration_s` of plant time, if given).
pub fn spawn_in_process(
    mut node: IoNode,
    mode: Mode,
    duration_s: Option<f64>,
) -> Result<
    (
        hal::loopback::LoopbackIo,
        std::thread::JoinHandle<ServeSummary>,
    ),
    HalError,
> {
    let (client, mut server_end) = hal::loopback::pair(64);
    let mut cfg = ServeConfig::new(mode);
    cfg.duration_s = duration_s;
    // The in-process client is there from tick 0 and never misses a frame: no resends.
    cfg.resend = Duration::from_secs(3600);
    let handle = std::thread::Builder::new()
        .name("eodtune-sim".into())
        .spawn(move || {
            serve(&mut node, &mut server_end, &cfg).unwrap_or(ServeSummary {
                reason: StopReason::PeerGone,
                ticks: 0,
                wall_s: 0.0,
                counters: NodeCounters::default(),
                max_late_s: 0.0,
            })
        })
        .map_err(|e| HalError::io("spawning the emulator thread", e))?;
    Ok((client, handle))
}
