//! `eodtune replay LOG`: put a candump log's I/O-node frames back on a bus with their original
//! timing (canplayer-like), for exercising monitors, recorders and other tools.
//!
//! The frames sent are the node's (`SENS_AZ`, `SENS_EL`, `NODE_STATUS`, `NODE_STATS`); the
//! controller's command frames (`CMD_AZ`, `CMD_EL`) only with `--include-commands --arm`,
//! and then both axes get zero references with enable cleared at the end, on every path out.
//! Frame `i` goes out at `start + (tᵢ − t₀) / speed` on an absolute schedule (no drift); a
//! stamp earlier than the one before it (an old log) is sent at once and counted.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use hal::candump::{self, LogEntry};
use hal::iface::Iface;
use hal::protocol::{self, CommandFrame, Message};
use hal::{Axis, CanFrame, FrameIo, HalError, PhaseRefs};

use crate::cli::ReplayArgs;
use crate::connect::DynIo;
use crate::signals::stop_flag;

/// Fastest replay: a 10 s log in 10 ms.
pub const MAX_SPEED: f64 = 1000.0;

/// What the log holds, by what replay does with it.
#[derive(Debug, Default, Clone, Copy)]
struct Selection {
    sensor: u64,
    status: u64,
    stats: u64,
    commands: u64,
    /// Command frames left out (no `--include-commands`).
    commands_skipped: u64,
    /// Extended, remote, unknown-ID frames: not the node's, left out.
    other_skipped: u64,
}

fn select(entries: &[LogEntry], commands: bool) -> (Vec<(Duration, CanFrame)>, Selection) {
    let mut sel = Selection::default();
    let mut out = Vec::with_capacity(entries.len());
    for e in entries {
        let Some(frame) = e.frame.can_frame() else {
            sel.other_skipped += 1;
            continue;
        };
        let keep = match protocol::decode(&frame) {
            Ok(Message::Sensor(_)) => {
                sel.sensor += 1;
                true
            }
            Ok(Message::Status(_)) => {
                sel.status += 1;
                true
            }
            Ok(Message::Stats(_)) => {
                sel.stats += 1;
                true
            }
            Ok(Message::Command(_)) if commands => {
                sel.commands += 1;
                true
            }
            Ok(Message::Command(_)) => {
                sel.commands_skipped += 1;
                false
            }
            Err(_) => {
                sel.other_skipped += 1;
                false
            }
        };
        if keep {
            out.push((e.since_epoch, frame));
        }
    }
    (out, sel)
}

/// Where the frames go.
enum Target {
    Io(DynIo),
    Pty(Box<vcan_sim::pty::SlcanPty>),
}

impl Target {
    fn io(&mut self) -> &mut dyn FrameIo {
        match self {
            Target::Io(io) => io.as_mut(),
            Target::Pty(p) => p.as_mut(),
        }
    }

    /// Wait until `due`, reading (and dropping) whatever arrives meanwhile: an adapter's bus
    /// traffic, or the pty client's commands (which keeps its channel state current).
    fn wait_until(&mut self, due: Instant) -> Result<()> {
        loop {
            let now = Instant::now();
            if now >= due {
                return Ok(());
            }
            match self.io().recv(due - now) {
                Ok(_) => {}
                Err(e @ HalError::Disconnected(_)) => return Err(e.into()),
                Err(e) => tracing::debug!(error = %e, "replay: receive error ignored"),
            }
        }
    }
}

/// Zero references with enable cleared on both axes when dropped, after command frames were
/// replayed (the log's commands may have left the drive enabled).
struct ZeroOnExit<'a> {
    target: &'a mut Target,
    /// The last replayed command's tick and alive counter per axis, once one was sent.
    last: [Option<(u16, u8)>; 2],
}

impl ZeroOnExit<'_> {
    fn zero(&mut self) -> Result<(), HalError> {
        if self.last.iter().all(Option::is_none) {
            return Ok(());
        }
        let tick = self.last.iter().flatten().map(|l| l.0).max().unwrap_or(0);
        for axis in Axis::ALL {
            let alive = self.last[axis.index()].map_or(0, |l| l.1.wrapping_add(1));
            let (frame, _) = CommandFrame::from_refs(axis, tick, &PhaseRefs::ZERO, alive);
            self.target
                .io()
                .send(&protocol::encode(&Message::Command(frame)))?;
        }
        self.last = [None; 2];
        Ok(())
    }
}

impl Drop for ZeroOnExit<'_> {
    fn drop(&mut self) {
        if let Err(e) = self.zero() {
            eprintln!("eodtune: warning: could not send zero references after the replay: {e}");
        }
    }
}

fn open_target(args: &ReplayArgs) -> Result<(Target, String)> {
    if args.serial {
        let pty = vcan_sim::pty::SlcanPty::open(0.0, 0)?;
        let name = format!("pty:{}", pty.path());
        return Ok((Target::Pty(Box::new(pty)), name));
    }
    let Some(text) = &args.iface else {
        crate::bad_input!(
            "replay needs a bus: --iface can:IFNAME, --iface slcan:PATH[@BAUD], or --serial (an \
             emulated SLCAN adapter on a new pty)"
        );
    };
    let iface: Iface = text.parse()?;
    let io: DynIo = match &iface {
        Iface::Sim => crate::bad_input!(
            "replay --iface sim: the built-in emulator is not a bus; use can:IFNAME, \
             slcan:PATH[@BAUD] or --serial"
        ),
        // Send-only: a socket that receives nothing (no filters match).
        Iface::Can { ifname } => Box::new(
            hal::socketcan::SocketCanIo::open_with_filters(ifname, &[])
                .with_context(|| format!("opening SocketCAN interface {ifname}"))?,
        ),
        hw => crate::connect::open_hw_io(hw)?,
    };
    Ok((Target::Io(io), iface.to_string()))
}

pub fn run(args: &ReplayArgs) -> Result<()> {
    let speed = args.speed;
    if !(speed.is_finite() && speed > 0.0 && speed <= MAX_SPEED) {
        crate::bad_input!("--speed {speed}: must be a number within (0, {MAX_SPEED}]");
    }
    if args.include_commands && !args.arm {
        crate::bad_input!(
            "--include-commands replays CMD_AZ/CMD_EL, which move the axes: pass --arm as well \
             (nothing was sent)"
        );
    }
    if args.arm && !args.include_commands {
        crate::bad_input!("--arm only applies with --include-commands (nothing was sent)");
    }
    let entries = candump::read_file(&args.file)
        .map_err(|e| crate::BadInput::msg(format!("{}: {e}", args.file.display())))?;
    let (frames, sel) = select(&entries, args.include_commands);
    if frames.is_empty() {
        crate::bad_input!(
            "{}: no I/O-node frames to replay ({} lines; {} command frames, {} other)",
            args.file.display(),
            entries.len(),
            sel.commands_skipped,
            sel.other_skipped
        );
    }
    let (mut target, name) = open_target(args)?;
    let stop = stop_flag();
    if let Target::Pty(pty) = &target {
        let mut out = std::io::stdout().lock();
        use std::io::Write as _;
        writeln!(out, "SLCAN {}", pty.path())?;
        out.flush()?;
        eprintln!(
            "replay: waiting for a client to open the channel on {}",
            pty.path()
        );
    }
    // An emulated adapter passes bus frames on only once its client opened the channel.
    loop {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            anyhow::bail!("stopped before a client opened the channel (nothing was sent)");
        }
        match &mut target {
            Target::Pty(p) if !p.client_open() => {
                let _ = p.recv(Duration::from_millis(20));
            }
            _ => break,
        }
    }
    let t0 = frames[0].0;
    let mut sent = 0u64;
    let mut backwards = 0u64;
    let mut prev = t0;
    let started = Instant::now();
    let mut guard = ZeroOnExit {
        target: &mut target,
        last: [None; 2],
    };
    let mut stopped = false;
    for (t, frame) in &frames {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            stopped = true;
            break;
        }
        if *t < prev {
            backwards += 1;
        } else {
            prev = *t;
        }
        let due = started + (prev - t0).div_f64(speed);
        guard.target.wait_until(due)?;
        if let Ok(Message::Command(c)) = protocol::decode(frame) {
            guard.last[c.axis.index()] = Some((c.tick, c.alive));
        }
        guard
            .target
            .io()
            .send(frame)
            .with_context(|| format!("sending {frame:?} to {name}"))?;
        sent += 1;
    }
    guard.zero()?;
    drop(guard);
    let wall_s = started.elapsed().as_secs_f64();
    // Let a pty client read the last lines and close the channel before the pty goes away
    // (at most 5 s, or Ctrl-C).
    if let Target::Pty(p) = &mut target {
        let until = Instant::now() + Duration::from_secs(5);
        while p.client_open()
            && Instant::now() < until
            && !stop.load(std::sync::atomic::Ordering::Relaxed)
        {
            let _ = p.recv(Duration::from_millis(20));
        }
    }
    let span_s = (prev - t0).as_secs_f64();
    if args.json {
        let v = crate::provenance::Provenance::new("replay")
            .with_iface(&name, 0)
            .stamp(serde_json::json!({
                "log": args.file.display().to_string(),
                "target": name,
                "speed": speed,
                "frames_sent": sent,
                "sensor": sel.sensor,
                "status": sel.status,
                "stats": sel.stats,
                "commands": sel.commands,
                "commands_skipped": sel.commands_skipped,
                "other_skipped": sel.other_skipped,
                "stamps_backwards": backwards,
                "log_span_s": span_s,
                "wall_s": wall_s,
                "stopped": stopped,
            }));
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "replayed {sent} frames to {name} ({} sensor, {} status, {} stats, {} commands; \
             skipped {} commands, {} other) over {wall_s:.3} s: log span {span_s:.3} s at speed {speed}{}",
            sel.sensor,
            sel.status,
            sel.stats,
            sel.commands,
            sel.commands_skipped,
            sel.other_skipped,
            if backwards > 0 {
                format!("; {backwards} stamps went backwards (sent at once)")
            } else {
                String::new()
            }
        );
    }
    if stopped {
        eprintln!(
            "replay: stopped (Ctrl-C) after {sent} of {} frames",
            frames.len()
        );
    }
    Ok(())
}
