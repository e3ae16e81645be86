//! Opening an interface string as a HAL: `sim` is the built-in emulator, stepped in-process
//! inside the HAL's own calls ([`vcan_sim::direct::DirectIo`]).

use std::path::Path;

use anyhow::{Context, Result, bail};
use hal::FrameIo;
use hal::gateway::{Gateway, GatewayConfig};
use hal::iface::Iface;
use hal::recorder::{Recorder, RecorderHandle};
use vcan_sim::config::PlantConfig;
use vcan_sim::direct::DirectIo;
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::plant::Plant;

use crate::cli::IfaceArgs;

/// Any raw-frame backend, boxed so the interface can be chosen at run time.
pub type DynIo = Box<dyn FrameIo + Send>;

/// An open interface. Dropping it zeroes the references (the gateway does).
pub struct Connection {
    pub hal: Gateway<DynIo>,
    pub iface: Iface,
    pub recorder: Option<RecorderHandle>,
}

impl std::fmt::Debug for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Connection")
            .field("iface", &self.iface)
            .finish_non_exhaustive()
    }
}

impl Connection {
    pub fn is_sim(&self) -> bool {
        self.iface == Iface::Sim
    }

    /// Close: zero both axes (gateway drop), then report what the frame log dropped.
    pub fn close(self) {
        let Connection { hal, recorder, .. } = self;
        drop(hal);
        if let Some(r) = recorder
            && r.dropped_lines() > 0
        {
            eprintln!(
                "warning: the frame log dropped {} lines (disk too slow?)",
                r.dropped_lines()
            );
        }
    }
}

/// Load the plant file for the built-in emulator (defaults when none is given).
pub fn load_plant(path: Option<&Path>) -> Result<PlantConfig> {
    match path {
        None => Ok(PlantConfig::default()),
        Some(p) => PlantConfig::from_file(p).with_context(|| format!("plant file {}", p.display())),
    }
}

/// Open the raw-frame backend of a hardware interface (`can:`, `slcan:`) for the controller.
pub fn open_hw_io(iface: &Iface) -> Result<DynIo> {
    Ok(match iface {
        Iface::Sim => bail!("`sim` is not a hardware interface"),
        Iface::Can { ifname } => Box::new(
            hal::socketcan::SocketCanIo::open_with_filters(
                ifname,
                &hal::socketcan::controller_filters(),
            )
            .with_context(|| format!("opening SocketCAN interface {ifname}"))?,
        ),
        Iface::Slcan { path, baud } => Box::new({
            // A named port that does not exist is refused like any other bad input (exit 2),
            // as SocketCAN refuses an interface that does not exist.
            let resolved = std::fs::canonicalize(path).map_err(|e| {
                crate::BadInput::msg(format!(
                    "serial port {}: {e} (is the adapter plugged in?)",
                    path.display()
                ))
            })?;
            hal::iface::check_serial_baud(&resolved, *baud)?;
            hal::slcan::SlcanIo::open(
                path.to_str()
                    .with_context(|| format!("serial path {} is not UTF-8", path.display()))?,
                *baud,
                hal::slcan::SlcanConfig::default(),
            )
            .with_context(|| format!("opening SLCAN adapter {}", path.display()))?
        }),
    })
}

/// Open a hardware interface to listen to everything on it (monitor, record): no filters.
pub fn open_hw_io_listen(iface: &Iface) -> Result<DynIo> {
    Ok(match iface {
        Iface::Can { ifname } => Box::new(
            hal::socketcan::SocketCanIo::open(ifname)
                .with_context(|| format!("opening SocketCAN interface {ifname}"))?,
        ),
        other => open_hw_io(other)?,
    })
}

/// The name a candump log uses for this interface.
pub fn log_name(iface: &Iface) -> String {
    match iface {
        Iface::Sim => "sim0".into(),
        Iface::Can { ifname } => ifname.clone(),
        Iface::Slcan { .. } => "slcan0".into(),
    }
}

/// Refuse, before anything is opened, a command that moves the axes on hardware without
/// `--arm` (`what` names the command).
pub fn require_arm_for(args: &IfaceArgs, what: &str) -> Result<()> {
    let iface: Iface = args.iface.parse()?;
    if iface.requires_arm() && !args.arm {
        crate::bad_input!("{what} moves the axes: pass --arm to enable the drive on {iface}");
    }
    Ok(())
}

/// The in-process emulator of `plant` as `--iface sim` runs it: its I/O node seeded with
/// the plant's `seed`, stepped inside the HAL's calls. `eodtune montecarlo` runs the same, so
/// a director's plant file and seed replay its tune exactly.
pub fn sim_io(plant: Plant, seed: u64) -> DirectIo {
    DirectIo::new(
        IoNode::new(
            plant,
            NodeConfig {
                seed,
                ..NodeConfig::default()
            },
        ),
        None,
    )
}

/// What every gateway of a tune checks, on any interface: a data byte hit on a serial line
/// still decodes, so readings that cannot be true are refused.
pub fn configure_gateway<F: FrameIo>(hal: &mut Gateway<F>) {
    hal.set_sensor_check(true);
}

/// Open `args.iface` as a HAL; `sim` starts the emulator with `args.plant` and `args.seed`.
/// Realtime mode (`--realtime`) is entered here, on the calling thread.
pub fn open(args: &IfaceArgs) -> Result<Connection> {
    let iface: Iface = args.iface.parse()?;
    if iface != Iface::Sim && (args.plant.is_some()) {
        crate::bad_input!("--plant only applies to --iface sim (the built-in emulator)");
    }
    if let Some(path) = &args.log_frames {
        crate::output::check_file(path, "--log-frames")?;
    }
    if let Some(path) = &args.timing_json {
        crate::output::check_file(path, "--timing-json")?;
    }
    // On this thread, which runs the 512 Hz loop, before anything is opened or moves.
    crate::rt::apply(&args.rt)?;
    let io: DynIo = match &iface {
        Iface::Sim => {
            let cfg = load_plant(args.plant.as_deref())?;
            let plant = Plant::new(&cfg, args.seed).context("building the emulated plant")?;
            Box::new(sim_io(plant, args.seed))
        }
        hw => open_hw_io(hw)?,
    };
    let mut recorder = None;
    let io: DynIo = match &args.log_frames {
        None => io,
        Some(path) => {
            let rec = Recorder::create(io, &log_name(&iface), path)
                .with_context(|| format!("frame log {}", path.display()))?;
            recorder = Some(rec.handle());
            Box::new(rec)
        }
    };
    let mut hal = Gateway::new(
        io,
        GatewayConfig {
            require_arm: iface.requires_arm(),
        },
    );
    configure_gateway(&mut hal);
    if iface != Iface::Sim {
        // Whatever is queued already (an adapter's or the kernel's backlog) is stale: the first
        // tick answered must be a fresh one. (The in-process emulator sends tick 0 once and
        // waits for its answer, so it must not be flushed.)
        hal.resync().context("resynchronising with the I/O node")?;
    }
    if args.arm || iface == Iface::Sim {
        hal.arm()?;
    }
    Ok(Connection {
        hal,
        iface,
        recorder,
    })
}
