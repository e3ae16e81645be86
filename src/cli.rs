//! Command-line arguments (clap). Parsing only: validation and work happen in `commands`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Debug, Parser)]
#[command(
    name = "eodtune",
    version = env!("EODTUNE_VERSION"),
    about = "Hardware-in-the-loop gateway and automatic tuner for the gyro loops of an electro-optical director",
    long_about = "eodtune talks to the director's I/O node over SocketCAN (can:IFNAME) or a serial SLCAN \
adapter (slcan:PATH[@BAUD]), or to its built-in emulator (sim, the default). \
Commands that move the axes on hardware need --arm."
)]
pub struct Cli {
    /// Log filter (tracing EnvFilter syntax), e.g. "info" or "tuner=debug".
    #[arg(long, global = true, default_value = "warn", env = "EODTUNE_LOG")]
    pub log: String,

    #[command(subcommand)]
    pub command: Command,
}

/// Where the samples come from and the references go.
#[derive(Debug, Clone, Args)]
pub struct IfaceArgs {
    /// Interface: `sim` (built-in emulator), `can:IFNAME` (SocketCAN), `slcan:PATH[@BAUD]` (serial SLCAN adapter).
    #[arg(long, default_value = "sim")]
    pub iface: String,
    /// Plant file (TOML) for the built-in emulator (only with --iface sim); a partial file overrides only what it names.
    #[arg(long)]
    pub plant: Option<PathBuf>,
    /// Noise seed for the built-in emulator (only with --iface sim).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Allow the drive to be enabled on hardware (can:, slcan:). Without it nothing moves.
    #[arg(long)]
    pub arm: bool,
    /// Write a candump log of every frame, both directions, to this file.
    #[arg(long)]
    pub log_frames: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AxisArg {
    Az,
    El,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AxesArg {
    Az,
    El,
    Both,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RuleArg {
    /// PI that meets the requested phase margin with the most integral gain (default).
    Margin,
    /// Ziegler–Nichols PI from the relay (Table 5.1).
    Zn,
    /// AMIGO PI for α/(s+β)·e^(−sL) (Table 5.2).
    Amigo,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Own 512 Hz clock on absolute deadlines.
    Realtime,
    /// Tick n+1 once the commands for tick n have arrived (or after a timeout): deterministic.
    Lockstep,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Tune both gyro loops (or one with --axis): relay, RLS, design, verification.
    Tune(TuneArgs),
    /// Run the plant emulator on vcan/SocketCAN or a serial pty (or print its default plant file).
    Sim(SimArgs),
    /// Open-loop step on u (thesis §3.3) and CSV of the response.
    Step(StepArgs),
    /// Open-loop triangle on u (thesis §3.1) and CSV of the response.
    Triangle(TriangleArgs),
    /// Relay-feedback experiment alone (thesis §4.2).
    Relay(RelayArgs),
    /// Relay + RLS identification without design (thesis ch. 4).
    Identify(IdentifyArgs),
    /// Frequency response analyser: sine injection in closed loop (thesis §4.1).
    Fra(FraArgs),
    /// Close the gyro loop at 512 Hz with saved gains and follow a rate reference.
    Run(RunArgs),
    /// Record every frame on an interface to a candump log.
    Record(RecordArgs),
    /// Print decoded frames live (candump with the DBC applied).
    Monitor(MonitorArgs),
    /// Tune a population of emulated directors and judge each controller on its true plant.
    Montecarlo(MontecarloArgs),
    #[command(flatten)]
    Meta(crate::commands::meta::MetaCommand),
}

#[derive(Debug, Args)]
pub struct TuneArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    #[arg(long, value_enum, default_value_t = AxesArg::Both)]
    pub axis: AxesArg,
    #[arg(long, value_enum, default_value_t = RuleArg::Margin)]
    pub rule: RuleArg,
    /// Requested phase margin for the margin rule, degrees.
    #[arg(long, default_value_t = 45.0)]
    pub pm: f64,
    /// Print one JSON object with the results (no progress output).
    #[arg(long)]
    pub json: bool,
    /// Write a Markdown report with SVG plots into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the chosen gains as a TOML controller file (for `eodtune run`).
    #[arg(long)]
    pub gains_out: Option<PathBuf>,
    /// Tuner configuration file (TOML): soft limits, experiment levels, ...
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Print the default plant file (every parameter with unit and thesis source) and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Serve on a SocketCAN interface, e.g. can:vcan0.
    #[arg(long, conflicts_with = "serial")]
    pub iface: Option<String>,
    /// Serve as an SLCAN adapter on a new pseudo-terminal; prints `SLCAN <path>`.
    #[arg(long)]
    pub serial: bool,
    #[arg(long, value_enum, default_value_t = ModeArg::Realtime)]
    pub mode: ModeArg,
    /// Lockstep: how long to wait for the commands of a tick before applying zero, ms.
    #[arg(long, default_value_t = 200)]
    pub lockstep_timeout_ms: u64,
    /// Watchdog: no valid enabled command for this long zeroes the current, ms.
    #[arg(long, default_value_t = 10.0)]
    pub watchdog_ms: f64,
    #[arg(long)]
    pub plant: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Fault injection: loss=P, silence_after=S, garbage=P (repeatable).
    #[arg(long = "fault")]
    pub faults: Vec<String>,
    /// Stop after this many seconds of plant time (default: run until killed).
    #[arg(long)]
    pub duration: Option<f64>,
}

#[derive(Debug, Args)]
pub struct StepArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Step size on u, volts.
    #[arg(long)]
    pub amplitude: f64,
    /// Duration, s.
    #[arg(long, default_value_t = 0.5)]
    pub duration: f64,
    #[arg(long)]
    pub csv: PathBuf,
}

#[derive(Debug, Args)]
pub struct TriangleArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Peak of the triangle on u, volts.
    #[arg(long)]
    pub amplitude: f64,
    /// Period, s.
    #[arg(long, default_value_t = 8.0)]
    pub period: f64,
    /// Duration, s.
    #[arg(long, default_value_t = 16.0)]
    pub duration: f64,
    #[arg(long)]
    pub csv: PathBuf,
}

#[derive(Debug, Args)]
pub struct RelayArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Relay amplitude d, volts.
    #[arg(long)]
    pub amplitude: f64,
    /// Duration, s.
    #[arg(long, default_value_t = 2.0)]
    pub duration: f64,
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct IdentifyArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    #[arg(long, value_enum, default_value_t = AxesArg::Both)]
    pub axis: AxesArg,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct FraArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Controller file (from `tune --gains-out`) closing the loop during the measurement.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Injection amplitude, volts.
    #[arg(long, default_value_t = 0.5)]
    pub amplitude: f64,
    /// Lowest and highest frequency, Hz.
    #[arg(long, default_value_t = 1.0)]
    pub f_min: f64,
    #[arg(long, default_value_t = 100.0)]
    pub f_max: f64,
    /// Number of log-spaced frequencies.
    #[arg(long, default_value_t = 12)]
    pub points: usize,
    #[arg(long)]
    pub csv: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Controller file written by `eodtune tune --gains-out`.
    #[arg(long)]
    pub gains: PathBuf,
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Rate reference, rad/s (a step at t = 0).
    #[arg(long)]
    pub reference: f64,
    /// Duration, s.
    #[arg(long, default_value_t = 1.0)]
    pub duration: f64,
    #[arg(long)]
    pub csv: PathBuf,
    /// Disable anti-windup (for comparison, thesis Fig. 6.1).
    #[arg(long)]
    pub no_anti_windup: bool,
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Interface: can:IFNAME or slcan:PATH[@BAUD].
    #[arg(long)]
    pub iface: String,
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

#[derive(Debug, Args)]
pub struct MonitorArgs {
    /// Interface: can:IFNAME or slcan:PATH[@BAUD] (or sim for a loopback demo).
    #[arg(long)]
    pub iface: String,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop after this many frames.
    #[arg(long)]
    pub count: Option<u64>,
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct MontecarloArgs {
    #[command(subcommand)]
    pub command: Option<MontecarloCommand>,
    /// Number of directors in the population.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub n: u64,
    /// Population seed: director i depends only on (seed, i).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The design every director is tuned with.
    #[arg(long, value_enum, default_value_t = RuleArg::Margin)]
    pub rule: RuleArg,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Run only the slice K/M of the population (directors i with i mod M = K); join the
    /// slices' `--out` files with `montecarlo merge`.
    #[arg(long)]
    pub shard: Option<crate::montecarlo::Shard>,
    #[command(flatten)]
    pub output: MontecarloOutput,
}

#[derive(Debug, Args)]
pub struct MontecarloOutput {
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write every director's results (JSON, the input of `montecarlo merge`) to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write a Markdown report and the plant files of the worst cases into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum MontecarloCommand {
    /// Join the `--out` files of slices of one population.
    Merge {
        /// Result files written by `montecarlo --shard K/M --out FILE`.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[command(flatten)]
        output: MontecarloOutput,
    },
}
