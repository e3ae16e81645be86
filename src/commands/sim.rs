//! `eodtune sim`: the plant emulator on SocketCAN or an SLCAN pty.

use std::io::Write;
use std::time::Duration;

use anyhow::{Context, Result};
use hal::iface::Iface;
use vcan_sim::config::DEFAULT_PLANT_TOML;
use vcan_sim::node::{Faults, IoNode, NodeConfig, watchdog_ticks_for};
use vcan_sim::plant::Plant;
use vcan_sim::pty::SlcanPty;
use vcan_sim::server::{self, Mode, ServeConfig};

use crate::cli::{ModeArg, SimArgs};
use crate::connect::load_plant;
use crate::signals::stop_flag;

pub fn run(args: &SimArgs) -> Result<()> {
    if args.print_config {
        print!("{DEFAULT_PLANT_TOML}");
        return Ok(());
    }
    let mut faults = Faults::default();
    for f in &args.faults {
        faults.apply_arg(f).map_err(crate::BadInput::msg)?;
    }
    if !(args.watchdog_ms.is_finite() && args.watchdog_ms > 0.0) {
        crate::bad_input!(
            "--watchdog-ms {}: must be a positive number of milliseconds",
            args.watchdog_ms
        );
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        crate::bad_input!("--duration {d}: must be a positive number of seconds");
    }
    let plant_cfg = load_plant(args.plant.as_deref())?;
    // The serve loop runs on this thread: realtime mode before the transport is opened.
    crate::rt::apply(&args.rt)?;
    let plant = Plant::new(&plant_cfg, args.seed).context("building the emulated plant")?;
    let node_cfg = NodeConfig {
        watchdog_ticks: watchdog_ticks_for(args.watchdog_ms / 1000.0),
        faults,
        seed: args.seed,
        ..NodeConfig::default()
    };
    let mut node = IoNode::new(plant, node_cfg);
    let mode = match args.mode {
        ModeArg::Realtime => Mode::Realtime,
        ModeArg::Lockstep => {
            if args.lockstep_timeout_ms == 0 {
                crate::bad_input!("--lockstep-timeout-ms must be at least 1");
            }
            Mode::Lockstep {
                timeout: Duration::from_millis(args.lockstep_timeout_ms),
            }
        }
    };
    let mut cfg = ServeConfig::new(mode);
    cfg.duration_s = args.duration;
    cfg.stop = stop_flag();

    let mut pty_note = String::new();
    let summary = if args.serial {
        let mut pty = SlcanPty::open(faults.garbage_probability, args.seed)?;
        cfg.garbage = Some(pty.garbage_counter());
        {
            let mut stdout = std::io::stdout().lock();
            writeln!(stdout, "SLCAN {}", pty.path())?;
            stdout.flush()?;
        }
        let summary = server::serve(&mut node, &mut pty, &cfg)?;
        pty_note = format!(
            "; pty lines dropped {} backlog discards {}",
            pty.dropped_lines(),
            pty.backlog_discards()
        );
        summary
    } else {
        let Some(iface) = &args.iface else {
            crate::bad_input!(
                "sim needs a transport: --iface can:IFNAME (e.g. can:vcan0) or --serial \
                 (every other command reaches the built-in emulator in-process with --iface sim)"
            );
        };
        let ifname = match iface.parse::<Iface>()? {
            Iface::Can { ifname } => ifname,
            other => crate::bad_input!(
                "sim --iface {other}: the emulator serves SocketCAN (can:IFNAME) or, with --serial, a pty"
            ),
        };
        if faults.garbage_probability > 0.0 {
            crate::bad_input!("--fault garbage=P applies to the serial line (--serial) only");
        }
        let mut io = hal::socketcan::SocketCanIo::open_with_filters(
            &ifname,
            &hal::socketcan::node_filters(),
        )
        .with_context(|| format!("opening SocketCAN interface {ifname}"))?;
        eprintln!("sim: serving can:{ifname} ({})", mode_name(mode));
        server::serve(&mut node, &mut io, &cfg)?
    };
    let c = summary.counters;
    let current = |a| node.plant().truth(a).current_a;
    eprintln!(
        "sim: stopped ({:?}) after {} ticks ({:.2} s plant, {:.2} s wall); commands {} rejected {} \
         malformed {} watchdog trips {} sensor drops {} lockstep timeouts {} overruns {} (latest tick {:.3} ms late) garbage bytes {}; \
         final current az {:+.4} A el {:+.4} A{}",
        summary.reason,
        summary.ticks,
        summary.ticks as f64 / hal::FS_HZ,
        summary.wall_s,
        c.commands_received,
        c.rejected,
        c.malformed,
        c.watchdog_trips,
        c.sensor_drops,
        c.lockstep_timeouts,
        c.overruns,
        summary.max_late_s * 1e3,
        c.garbage_bytes,
        current(hal::Axis::Az),
        current(hal::Axis::El),
        pty_note
    );
    Ok(())
}

fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Realtime => "realtime",
        Mode::Lockstep { .. } => "lockstep",
    }
}
