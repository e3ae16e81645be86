//! `eodtune monitor` and `eodtune record`: raw frames on an interface.

use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, Result};
use hal::iface::Iface;
use hal::protocol::{self, Message};
use hal::recorder::{LogClock, Recorder, RecorderStats, TickAudit};
use hal::{CanFrame, FrameIo};
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::plant::Plant;
use vcan_sim::server::{self, Mode};

use crate::cli::{MonitorArgs, RecordArgs};
use crate::connect::{self, DynIo};
use crate::signals::stop_flag;

/// Open an interface for listening. `sim` is a demo: the emulator free-running in real time.
fn open_listen(
    iface: &Iface,
) -> Result<(DynIo, Option<std::thread::JoinHandle<server::ServeSummary>>)> {
    match iface {
        Iface::Sim => {
            let plant = Plant::new(&vcan_sim::config::PlantConfig::default(), 1)?;
            let node = IoNode::new(plant, NodeConfig::default());
            let (io, h) = server::spawn_in_process(node, Mode::Realtime, None)?;
            Ok((Box::new(io), Some(h)))
        }
        hw => Ok((connect::open_hw_io_listen(hw)?, None)),
    }
}

/// One decoded frame, candump style with the DBC applied.
pub fn describe(frame: &CanFrame) -> String {
    let raw = format!("{frame:?}");
    match protocol::decode(frame) {
        Ok(Message::Sensor(s)) => {
            let v = s.to_sample();
            format!(
                "{raw:<22} SENS_{} tick={} gyro_fine={:+.6} rad/s gyro_coarse={:+.6} rad/s resolver={:.5} rad",
                s.axis.name().to_uppercase(),
                s.tick,
                v.gyro_fine_rad_s,
                v.gyro_coarse_rad_s,
                v.resolver_rad
            )
        }
        Ok(Message::Command(c)) => {
            let r = c.to_refs();
            format!(
                "{raw:<22} CMD_{} tick={} i_r_ref={:+.4} V i_s_ref={:+.4} V enable={} alive={}",
                c.axis.name().to_uppercase(),
                c.tick,
                r.i_r_ref_volts,
                r.i_s_ref_volts,
                u8::from(r.enable),
                c.alive
            )
        }
        Ok(Message::Status(s)) => format!(
            "{raw:<22} NODE_STATUS state={} watchdog={} end_stop={} overrun={} rejected={} overruns={} rejects={} watchdog_trips={}",
            s.state,
            u8::from(s.fault_watchdog),
            u8::from(s.fault_end_stop),
            u8::from(s.fault_overrun),
            u8::from(s.fault_cmd_rejected),
            s.overrun_count,
            s.rejected_count,
            s.watchdog_count
        ),
        Ok(Message::Stats(s)) => format!(
            "{raw:<22} NODE_STATS sensor_drops={} garbage_bytes={} lockstep_timeouts={} commands_received={}",
            s.sensor_drops, s.garbage_bytes, s.lockstep_timeouts, s.commands_received
        ),
        Err(e) => format!("{raw:<22} ?? {e}"),
    }
}

/// Longest `--duration` of `record` / `monitor`: one week.
const MAX_LISTEN_S: f64 = 7.0 * 24.0 * 3600.0;

fn deadline(duration: Option<f64>) -> Result<Option<Instant>> {
    match duration {
        None => Ok(None),
        Some(d) if d.is_finite() && d > 0.0 && d <= MAX_LISTEN_S => Duration::try_from_secs_f64(d)
            .ok()
            .and_then(|d| Instant::now().checked_add(d))
            .map(Some)
            .ok_or_else(|| crate::BadInput::msg(format!("--duration {d}: too long"))),
        Some(d) => crate::bad_input!(
            "--duration {d}: must be a number of seconds within (0, {MAX_LISTEN_S}] (one week)"
        ),
    }
}

pub fn monitor(args: &MonitorArgs) -> Result<()> {
    let iface: Iface = args.iface.parse()?;
    let end = deadline(args.duration)?;
    let (mut io, sim) = open_listen(&iface)?;
    let stop = stop_flag();
    let t0 = SystemTime::now();
    let mut out = std::io::stdout().lock();
    let mut n = 0u64;
    while !stop.load(Ordering::Relaxed) {
        if end.is_some_and(|e| Instant::now() >= e) || args.count.is_some_and(|c| n >= c) {
            break;
        }
        if let Some(rx) = io.recv(Duration::from_millis(50))? {
            n += 1;
            let t = rx.timestamp.map_or_else(SystemTime::now, SystemTime::from);
            let rel = t.duration_since(t0).unwrap_or_default().as_secs_f64();
            if writeln!(out, "({rel:10.6}) {}", describe(&rx.frame)).is_err() {
                break; // stdout closed (e.g. piped into head)
            }
        }
    }
    drop(io);
    if let Some(h) = sim {
        let _ = h.join();
    }
    Ok(())
}

pub fn record(args: &RecordArgs) -> Result<()> {
    let iface: Iface = args.iface.parse()?;
    let end = deadline(args.duration)?;
    crate::output::check_file(&args.out, "--out")?;
    if let Some(path) = &args.timing_json {
        crate::output::check_file(path, "--timing-json")?;
    }
    crate::rt::apply(&args.rt)?;
    let (io, sim) = open_listen(&iface)?;
    let mut rec = Recorder::create(io, &connect::log_name(&iface), &args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let clock = rec.clock();
    let stop = stop_flag();
    let started = Instant::now();
    let mut frames = 0u64;
    // What the link lost, counted live from the tick signal (not what the recorder dropped).
    let mut audit = TickAudit::new();
    // Tick periods from the SENS_AZ arrivals (nothing is answered: no latency here).
    let mut timing = crate::timing::TickTiming::new();
    let mut lost = None;
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
        let rx = match rec.recv(Duration::from_millis(50)) {
            Ok(rx) => rx,
            // The source went away: what was recorded is still summarised (and the run fails).
            Err(e @ hal::HalError::Disconnected(_)) => {
                lost = Some(e);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        if let Some(rx) = rx {
            frames += 1;
            let at = rec.plant_time().unwrap_or_else(|| started.elapsed());
            audit.on_frame(&rx.frame, at);
            if let Ok(Message::Sensor(s)) = protocol::decode(&rx.frame)
                && s.axis == hal::Axis::Az
            {
                timing.on_tick(s.tick, crate::timing::arrival_of(rx.timestamp));
            }
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    // Joins the writer: everything is on disk.
    let (_, log) = rec.finish()?;
    if let Some(h) = sim {
        let _ = h.join();
    }
    tracing::info!(frames, dropped = log.dropped_lines, "record finished");
    let summary = RecordSummary {
        out: &args.out,
        frames,
        wall_s,
        clock,
        log,
        audit: &audit,
    };
    if args.json {
        // `record --iface sim` always runs the emulator's demo with seed 1.
        let v = crate::provenance::Provenance::new("record")
            .with_iface(&args.iface, 1)
            .stamp(summary.json());
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", summary.human());
    }
    if let Some(path) = &args.timing_json {
        let outcome = if log.dropped_lines > 0 {
            "log lines dropped"
        } else {
            "ok"
        };
        timing.write_periods_only(path, outcome)?;
    }
    if let Some(e) = lost {
        return Err(anyhow::Error::new(e).context(format!(
            "the link went away after {wall_s:.3} s (the log and the summary above hold what came before)"
        )));
    }
    if log.dropped_lines > 0 {
        anyhow::bail!(
            "{} log lines were dropped (disk too slow?)",
            log.dropped_lines
        );
    }
    Ok(())
}

/// What `record` prints at the end.
pub struct RecordSummary<'a> {
    pub out: &'a std::path::Path,
    pub frames: u64,
    pub wall_s: f64,
    pub clock: LogClock,
    pub log: RecorderStats,
    pub audit: &'a TickAudit,
}

impl RecordSummary<'_> {
    /// One line for the log, one per axis for the ticks.
    pub fn human(&self) -> String {
        let mut s = format!(
            "recorded {} frames to {} ({} dropped by the recorder; {} extended-ID; timestamps: {} clock)\n",
            self.frames,
            self.out.display(),
            self.log.dropped_lines,
            self.audit.extended_frames(),
            self.clock.name()
        );
        for axis in hal::Axis::ALL {
            let t = self.audit.axis(axis);
            s.push_str(&format!(
                "ticks {}: {} frames, {} missing, {} duplicated, {} out of order, {} restarts\n",
                axis.name(),
                t.frames,
                t.missing,
                t.duplicated,
                t.out_of_order,
                t.restarts
            ));
        }
        s
    }

    pub fn json(&self) -> serde_json::Value {
        let axis = |a| {
            let t: hal::recorder::AxisTicks = self.audit.axis(a);
            serde_json::json!({
                "frames": t.frames,
                "missing": t.missing,
                "duplicated": t.duplicated,
                "out_of_order": t.out_of_order,
                "restarts": t.restarts,
            })
        };
        serde_json::json!({
            "out": self.out.display().to_string(),
            "frames": self.frames,
            "extended_frames": self.audit.extended_frames(),
            "wall_s": self.wall_s,
            "log": {
                "clock": self.clock.name(),
                "lines_written": self.log.lines_written,
                "dropped_lines": self.log.dropped_lines,
                "clamped_stamps": self.log.clamped_stamps,
            },
            "ticks": { "az": axis(hal::Axis::Az), "el": axis(hal::Axis::El) },
        })
    }
}
