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
    #[command(flatten)]
    pub rt: RtArgs,
    /// Write the 512 Hz loop's timing as JSON to this file (tick-period error and
    /// sensor-to-command latency percentiles, missed deadlines, memory), also after an abort.
    #[arg(long, value_name = "FILE")]
    pub timing_json: Option<PathBuf>,
}

/// `--realtime=MODE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RealtimeArg {
    /// Warn about what the OS refuses and run without it (plain `--realtime`).
    Try,
    /// Refuse to start (exit 2) unless every step succeeds.
    Require,
}

/// Realtime mode for the thread that runs the 512 Hz loop (docs/GUIDE.md, *Realtime mode*).
#[derive(Debug, Clone, Args)]
pub struct RtArgs {
    /// Realtime mode before anything moves: lock memory (mlockall), SCHED_FIFO at
    /// --rt-priority, pin to --cpu. `--realtime` warns once about a step the OS refuses (no
    /// CAP_SYS_NICE / RLIMIT_RTPRIO / memlock limit) and continues without it;
    /// `--realtime=require` refuses to start instead.
    #[arg(
        long,
        value_enum,
        value_name = "MODE",
        num_args = 0..=1,
        require_equals = true,
        default_missing_value = "try"
    )]
    pub realtime: Option<RealtimeArg>,
    /// SCHED_FIFO priority of the 512 Hz thread with --realtime (1..=99).
    #[arg(
        long,
        value_name = "N",
        default_value_t = crate::rt::DEFAULT_PRIORITY,
        value_parser = clap::value_parser!(i32).range(1..=99),
        requires = "realtime"
    )]
    pub rt_priority: i32,
    /// Pin the 512 Hz thread to this CPU with --realtime (default: not pinned).
    #[arg(long, value_name = "N", requires = "realtime")]
    pub cpu: Option<usize>,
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
    /// Put a candump log's I/O-node frames back on a bus with their original timing.
    Replay(ReplayArgs),
    /// No-motion health check: link, frame rates, tick gaps, gyro noise and offsets,
    /// resolvers, node status; GO / NO-GO.
    Check(CheckArgs),
    /// Tune a population of emulated directors and judge each controller on its true plant.
    Montecarlo(MontecarloArgs),
    /// Controller files: compare two side by side with their margins, or show one.
    Gains(crate::commands::gains::GainsArgs),
    /// Analyse a candump log offline: tick continuity, node status, and re-identification.
    Analyze(AnalyzeArgs),
    /// Redraw the report of a saved result (tune, fra, analyze, montecarlo) into a directory.
    Report(ReportArgs),
    #[command(flatten)]
    Meta(crate::commands::meta::MetaCommand),
}

#[derive(Debug, Args)]
pub struct TuneArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Axes to tune: both (default), az or el.
    #[arg(long, value_enum, default_value_t = AxesArg::Both)]
    pub axis: AxesArg,
    /// Design rule of the controller that is run and saved (margin by default).
    #[arg(long, value_enum, default_value_t = RuleArg::Margin)]
    pub rule: RuleArg,
    /// Requested phase margin for the margin rule, degrees (0 < pm < 90).
    #[arg(long, default_value_t = 45.0, value_parser = phase_margin_deg)]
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
    /// Print the effective tuner configuration (defaults, or --config merged with them) as
    /// TOML and exit; nothing is opened.
    #[arg(long)]
    pub print_config: bool,
    /// After the tune, an FRA sweep of each passed axis with its new gains (the default
    /// sweep of `eodtune fra`), in the JSON and the report.
    #[arg(long)]
    pub fra: bool,
}

#[derive(Debug, Args)]
pub struct AnalyzeArgs {
    /// The candump log (`eodtune record --out`, `--log-frames`, or can-utils `candump -l`).
    #[arg(value_name = "LOG")]
    pub log_file: PathBuf,
    /// Axes to analyse: both (default), az or el.
    #[arg(long, value_enum, default_value_t = AxesArg::Both)]
    pub axis: AxesArg,
    /// Print one JSON object with the results.
    #[arg(long)]
    pub json: bool,
    /// Write the decoded samples of both axes as CSV to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write a Markdown report into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// The tuner configuration file the logged tune ran with (default: none).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The design rule the logged tune ran with (default: margin).
    #[arg(long, value_enum)]
    pub rule: Option<RuleArg>,
    /// The phase margin the logged tune asked for, degrees.
    #[arg(long, default_value_t = 45.0, value_parser = phase_margin_deg)]
    pub pm: f64,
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
    /// Clock: realtime (own 512 Hz clock) or lockstep (a tick per answered tick).
    #[arg(long, value_enum, default_value_t = ModeArg::Realtime)]
    pub mode: ModeArg,
    /// Lockstep: how long to wait for the commands of a tick before applying zero, ms (1..=60000).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub lockstep_timeout_ms: u64,
    /// Watchdog: no valid enabled command for this long zeroes the current, ms (2..=1000).
    #[arg(long, default_value_t = 10.0, value_parser = watchdog_ms)]
    pub watchdog_ms: f64,
    /// Plant file (TOML) to emulate; a partial file overrides only what it names.
    #[arg(long)]
    pub plant: Option<PathBuf>,
    /// Noise seed of the emulated sensors and disturbances.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Fault injection: loss=P, silence_after=S, garbage=P (repeatable).
    #[arg(long = "fault")]
    pub faults: Vec<String>,
    /// Stop after this many seconds of plant time (default: run until killed; at most a week).
    #[arg(long, value_parser = listen_s)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub rt: RtArgs,
}

#[derive(Debug, Args)]
pub struct StepArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Axis: az or el.
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Step size on u, volts (−10..=10).
    #[arg(long, allow_negative_numbers = true, value_parser = signed_volts)]
    pub amplitude: f64,
    /// Duration, s (0 < d ≤ 600).
    #[arg(long, default_value_t = 0.5, value_parser = experiment_s)]
    pub duration: f64,
    /// Write the response (time, rates, angle, u) as CSV to this file.
    #[arg(long)]
    pub csv: PathBuf,
    /// Tuner configuration file (TOML), as for `tune --config`: its soft limits, commutation
    /// and sensor timeout hold for this command too.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct TriangleArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Axis: az or el.
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Peak of the triangle on u, volts (0 < a ≤ 10).
    #[arg(long, value_parser = positive_volts)]
    pub amplitude: f64,
    /// Period, s (0 < T ≤ 600).
    #[arg(long, default_value_t = 8.0, value_parser = experiment_s)]
    pub period: f64,
    /// Duration, s (0 < d ≤ 600).
    #[arg(long, default_value_t = 16.0, value_parser = experiment_s)]
    pub duration: f64,
    /// Write the response (time, rates, angle, u) as CSV to this file.
    #[arg(long)]
    pub csv: PathBuf,
    /// Tuner configuration file (TOML), as for `tune --config`: its soft limits, commutation
    /// and sensor timeout hold for this command too.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RelayArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Axis: az or el.
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Relay amplitude d, volts (0 < d ≤ 10).
    #[arg(long, value_parser = positive_volts)]
    pub amplitude: f64,
    /// Duration, s (0 < d ≤ 600).
    #[arg(long, default_value_t = 2.0, value_parser = experiment_s)]
    pub duration: f64,
    /// Print one JSON object with the results.
    #[arg(long)]
    pub json: bool,
    /// Write the trace (time, rate, u) as CSV to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Tuner configuration file (TOML), as for `tune --config`: its soft limits, commutation
    /// and sensor timeout hold for this command too.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct IdentifyArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Axes to identify: both (default), az or el.
    #[arg(long, value_enum, default_value_t = AxesArg::Both)]
    pub axis: AxesArg,
    /// Print one JSON object with the results (no progress output).
    #[arg(long)]
    pub json: bool,
    /// Tuner configuration file (TOML), as for `tune --config`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the effective tuner configuration as TOML and exit; nothing is opened.
    #[arg(long)]
    pub print_config: bool,
}

#[derive(Debug, Args)]
pub struct FraArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Axis: az or el.
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Controller file (from `tune --gains-out`) closing the loop during the measurement.
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Injection amplitude, volts (0 < a ≤ 10; default per axis: 0.5 V azimuth, rising with
    /// f above 20 Hz, 0.4 V elevation; docs/MODEL.md §7.6).
    #[arg(long, value_parser = positive_volts)]
    pub amplitude: Option<f64>,
    /// Lowest and highest frequency, Hz (0 < f < 256, the Nyquist frequency at 512 Hz).
    #[arg(long, default_value_t = 5.0, value_parser = frequency_hz)]
    pub f_min: f64,
    /// Highest frequency, Hz (see --f-min).
    #[arg(long, default_value_t = 100.0, value_parser = frequency_hz)]
    pub f_max: f64,
    /// Log-spaced points per octave (1..=48).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u16).range(1..=48))]
    pub points_per_octave: u16,
    /// Number of log-spaced frequencies instead (2..=200).
    #[arg(long, value_parser = clap::value_parser!(u16).range(2..=200))]
    pub points: Option<u16>,
    /// Rate bias during the sweep, rad/s (0..=0.5; 0 = none): the axis slides, so friction
    /// is a constant rather than a pre-sliding spring (docs/MODEL.md §7.6).
    #[arg(long, default_value_t = 0.05, value_parser = bias_rad_s)]
    pub bias: f64,
    /// The identified model α/(s+β)·e^(−sL) the sweep is compared with (from `tune --json`
    /// or `identify`): α in (rad/s²)/V; without it a model is fitted to the sweep's lowest
    /// third.
    #[arg(long, requires = "delay_ms")]
    pub alpha: Option<f64>,
    /// β of the model, 1/s (default 0).
    #[arg(long, requires = "alpha")]
    pub beta: Option<f64>,
    /// L of the model, ms.
    #[arg(long, requires = "alpha")]
    pub delay_ms: Option<f64>,
    /// Write a Markdown report (fra.md) with the Bode plot into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write one row per frequency (plant and open loop, coherence, flags) as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Print one JSON object with the results.
    #[arg(long)]
    pub json: bool,
    /// Tuner configuration file (TOML), as for `tune --config`: its soft limits, commutation
    /// and sensor timeout hold for this command too.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// Controller file written by `eodtune tune --gains-out`.
    #[arg(long)]
    pub gains: PathBuf,
    /// Axis: az or el.
    #[arg(long, value_enum)]
    pub axis: AxisArg,
    /// Rate reference, rad/s (a step at t = 0; within ±2.5, inside the gyro's range).
    #[arg(long, allow_negative_numbers = true, value_parser = rate_rad_s)]
    pub reference: f64,
    /// Duration, s (0 < d ≤ 600).
    #[arg(long, default_value_t = 1.0, value_parser = experiment_s)]
    pub duration: f64,
    /// Write the trace (time, reference, rate, u) as CSV to this file.
    #[arg(long)]
    pub csv: PathBuf,
    /// Disable anti-windup (for comparison, thesis Fig. 6.1).
    #[arg(long)]
    pub no_anti_windup: bool,
    /// Tuner configuration file (TOML), as for `tune --config`: its soft limits, commutation
    /// and sensor timeout hold for this command too.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Interface: `can:IFNAME`, `slcan:PATH[@BAUD]`, or `sim` (the built-in emulator,
    /// free-running: a demo), the default as on every other command.
    #[arg(long, default_value = "sim")]
    pub iface: String,
    /// The candump log to write (a new file; checked before anything is opened).
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many seconds (default: until Ctrl-C; at most a week).
    #[arg(long, value_parser = listen_s)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub rt: RtArgs,
    /// Write the tick-period timing (from the SENS_AZ arrivals) as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub timing_json: Option<PathBuf>,
    /// Print the summary (frames, dropped lines, missing/duplicated/out-of-order ticks per
    /// axis, node restarts) as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The candump log (from `record`, `--log-frames`, `candump -l`).
    #[arg(value_name = "LOG")]
    pub file: PathBuf,
    /// Bus: `can:IFNAME` (SocketCAN) or `slcan:PATH[@BAUD]` (an SLCAN adapter).
    #[arg(long, conflicts_with = "serial")]
    pub iface: Option<String>,
    /// Serve the replay as an emulated SLCAN adapter on a new pseudo-terminal (prints
    /// `SLCAN <path>`; starts when a client opens the channel).
    #[arg(long)]
    pub serial: bool,
    /// Playback speed: 1 is the original timing, 10 ten times faster (0 < X ≤ 1000).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub speed: f64,
    /// Also replay the controller's command frames (CMD_AZ, CMD_EL): needs --arm.
    #[arg(long)]
    pub include_commands: bool,
    /// Allow replayed command frames to enable the drive (only with --include-commands).
    #[arg(long)]
    pub arm: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The result document: the `outcome.json` a `--report DIR` wrote, the file of
    /// `montecarlo --out`, or the JSON of `analyze --json`.
    pub file: PathBuf,
    /// Directory to draw the report into (created if needed; its files are replaced).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    #[command(flatten)]
    pub iface: IfaceArgs,
    /// How long to listen, s (0 < d ≤ 600).
    #[arg(long, default_value_t = 2.0, value_parser = experiment_s)]
    pub duration: f64,
    /// Fault injection on the built-in emulator (only with --iface sim): loss=P,
    /// silence_after=S (as `eodtune sim`), fine_dead=AXIS, coarse_dead=AXIS,
    /// gyro_stuck=AXIS, resolver_stuck=AXIS (repeatable).
    #[arg(long = "fault")]
    pub faults: Vec<String>,
    /// Print every measured value, its limit and its verdict as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct MonitorArgs {
    /// Interface: `can:IFNAME`, `slcan:PATH[@BAUD]`, or `sim` (the built-in emulator, a demo),
    /// the default as on every other command.
    #[arg(long, default_value = "sim")]
    pub iface: String,
    /// Stop after this many seconds (default: until Ctrl-C; at most a week).
    #[arg(long, value_parser = listen_s)]
    pub duration: Option<f64>,
    /// Stop after this many frames (≥ 1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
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
    /// Population file (TOML): any field of the distribution (docs/ROBUSTNESS.md), the
    /// others at their defaults; e.g. `gyro_noise = [1.0, 1.0]` for Table 2.1 noise only.
    #[arg(long)]
    pub distribution: Option<PathBuf>,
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

// Range-checked numbers: each refusal names the value and the allowed range (clap adds the
// option name), and exits with code 2 before anything is opened.

/// Longest single experiment, s of plant time: the driver's budget is raised to match it.
pub const MAX_EXPERIMENT_S: f64 = 600.0;
/// Longest `record` / `monitor` / `sim --duration`, s: one week.
pub const MAX_LISTEN_S: f64 = 7.0 * 24.0 * 3600.0;

/// Parse a finite number within `lo < v ≤ hi` (`lo_open`) or `lo ≤ v ≤ hi`.
fn number_in(
    s: &str,
    lo: f64,
    lo_open: bool,
    hi: f64,
    hi_open: bool,
    unit: &str,
) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    let ok_lo = if lo_open { v > lo } else { v >= lo };
    let ok_hi = if hi_open { v < hi } else { v <= hi };
    if ok_lo && ok_hi {
        return Ok(v);
    }
    let (a, b) = (
        if lo_open { '(' } else { '[' },
        if hi_open { ')' } else { ']' },
    );
    Err(format!(
        "{v} is outside the allowed range {a}{lo}, {hi}{b} {unit}"
    ))
}

fn experiment_s(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, true, MAX_EXPERIMENT_S, false, "s")
}

fn listen_s(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, true, MAX_LISTEN_S, false, "s (one week at most)")
}

fn positive_volts(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, true, 10.0, false, "V (the ±10 V D/A range)")
}

fn signed_volts(s: &str) -> Result<f64, String> {
    number_in(s, -10.0, false, 10.0, false, "V (the ±10 V D/A range)")
}

fn rate_rad_s(s: &str) -> Result<f64, String> {
    number_in(
        s,
        -2.5,
        false,
        2.5,
        false,
        "rad/s (inside the gyro's ±2.6 rad/s range)",
    )
}

fn bias_rad_s(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, false, 0.5, false, "rad/s")
}

fn frequency_hz(s: &str) -> Result<f64, String> {
    number_in(
        s,
        0.0,
        true,
        hal::FS_HZ / 2.0,
        true,
        "Hz (below the 256 Hz Nyquist frequency)",
    )
}

fn phase_margin_deg(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, true, 90.0, true, "degrees").map_err(|e| format!("phase margin {e}"))
}

fn watchdog_ms(s: &str) -> Result<f64, String> {
    number_in(s, 2.0, false, 1000.0, false, "ms")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_outside_their_range_are_refused_with_the_range() {
        assert_eq!(experiment_s("600"), Ok(600.0));
        let e = experiment_s("601").expect_err("too long");
        assert!(e.contains("(0, 600] s"), "{e}");
        for bad in ["0", "-1", "nan", "inf", "1e19", "x"] {
            assert!(experiment_s(bad).is_err(), "{bad}");
            assert!(listen_s(bad).is_err(), "{bad}");
        }
        assert!(signed_volts("-10").is_ok() && signed_volts("10.5").is_err());
        assert!(positive_volts("0").is_err() && positive_volts("10").is_ok());
        assert!(frequency_hz("256").is_err() && frequency_hz("255.9").is_ok());
        assert!(rate_rad_s("-2.5").is_ok() && rate_rad_s("2.6").is_err());
        assert!(phase_margin_deg("90").is_err() && watchdog_ms("1").is_err());
    }
}

#[cfg(test)]
mod help_tests {
    use clap::CommandFactory as _;

    /// Every flag of every command says what it does (`--help`, the man pages, completions).
    #[test]
    fn every_argument_has_help_text() {
        let mut missing = Vec::new();
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for a in cmd.get_arguments() {
                let id = a.get_id().as_str();
                if id == "help" || id == "version" {
                    continue;
                }
                if a.get_help().is_none() && a.get_long_help().is_none() {
                    missing.push(format!("{path} --{id}"));
                }
            }
            for s in cmd.get_subcommands() {
                walk(s, &format!("{path} {}", s.get_name()), missing);
            }
        }
        let cmd = super::Cli::command();
        walk(&cmd, "eodtune", &mut missing);
        assert!(
            missing.is_empty(),
            "arguments without help:\n{}",
            missing.join("\n")
        );
    }
}
