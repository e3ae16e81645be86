//! `eodtune` — a thin shell: parse → validate → run → exit code.
//!
//! Exit codes: 0 success; 1 the run failed (link lost, a guard tripped, verification failed,
//! an output could not be written); 2 usage or bad input (a command-line value, interface
//! string, configuration, plant or controller file refused before anything moved; clap's own
//! usage errors also exit 2).

mod analyze;
mod cli;
mod commands;
mod connect;
mod gains;
mod montecarlo;
mod output;
mod provenance;
mod report;
mod rt;
mod signals;
mod timing;

use std::process::ExitCode;

use std::io::IsTerminal as _;

use clap::{CommandFactory as _, FromArgMatches as _};
use cli::{Cli, Command};
use hal::error::Error as _;

/// Exit code for a failed run.
const EXIT_FAILED: u8 = 1;
/// Exit code for usage errors and refused input.
const EXIT_BAD_INPUT: u8 = 2;

/// Marks an error as bad input (exit code 2): attach it with `.context(BadInput)` or return
/// `Err(BadInput::msg(..))`.
#[derive(Debug)]
pub struct BadInput(pub String);

impl BadInput {
    pub fn msg(text: impl Into<String>) -> anyhow::Error {
        anyhow::Error::new(BadInput(text.into()))
    }
}

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// `bail!` for bad input: exit code 2.
#[macro_export]
macro_rules! bad_input {
    ($($arg:tt)*) => {
        return Err($crate::BadInput::msg(format!($($arg)*)))
    };
}

/// Whether an error chain says the input was refused (rather than the run failing).
fn is_bad_input(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<BadInput>().is_some()
            || c.downcast_ref::<hal::HalError>()
                .is_some_and(|h| h.kind() == hal::ErrorKind::InvalidInput)
            || c.downcast_ref::<vcan_sim::ConfigError>().is_some()
            || c.downcast_ref::<tuner::experiment::TuneError>()
                .is_some_and(|t| matches!(t, tuner::experiment::TuneError::Config(_)))
    })
}

/// The error chain on one line, each cause once: a cause whose text is already part of the
/// message before it (an `io::Error` a wrapper printed as well) is left out.
pub fn chain_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if text.is_empty() || out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Colour on stderr only on a terminal, and never with `NO_COLOR` set (no-color.org).
fn colour_on_stderr() -> bool {
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// `--seed` seeds the built-in emulator's noise; on a hardware interface it would mean
/// nothing, so giving it there is refused (as `--plant` is) instead of being ignored.
/// `sim` itself is exempt: there the seed is the served emulator's.
fn refuse_seed_on_hardware(m: &clap::ArgMatches) -> Result<(), String> {
    let Some((name, sub)) = m.subcommand() else {
        return Ok(());
    };
    // `value_source` asserts (in debug builds) that the id exists: ask only where it does.
    let has_seed = sub.ids().any(|id| id.as_str() == "seed");
    if name == "sim"
        || !has_seed
        || sub.value_source("seed") != Some(clap::parser::ValueSource::CommandLine)
    {
        return Ok(());
    }
    match sub.try_get_one::<String>("iface") {
        Ok(Some(iface)) if iface != "sim" => Err(format!(
            "--seed only applies to --iface sim (the built-in emulator's noise), not to {iface}"
        )),
        _ => Ok(()),
    }
}

fn main() -> ExitCode {
    let matches = Cli::command().get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    if let Err(e) = refuse_seed_on_hardware(&matches) {
        eprintln!("eodtune: error: {e}");
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let filter = match tracing_subscriber::EnvFilter::try_new(&cli.log) {
        Ok(f) => f,
        Err(e) => {
            eprintln!(
                "eodtune: error: --log {:?} (or EODTUNE_LOG): not a log filter ({e}); e.g. \
                 \"info\" or \"tuner=debug\"",
                cli.log
            );
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour_on_stderr())
        .init();
    // Install the Ctrl-C handler before anything can move.
    let _ = signals::stop_flag();
    let result = match &cli.command {
        Command::Tune(a) => commands::tune::run(a),
        Command::Sim(a) => commands::sim::run(a),
        Command::Step(a) => commands::experiments::step(a),
        Command::Triangle(a) => commands::experiments::triangle(a),
        Command::Relay(a) => commands::experiments::relay(a),
        Command::Identify(a) => commands::experiments::identify(a),
        Command::Fra(a) => commands::experiments::fra(a),
        Command::Run(a) => commands::experiments::run(a),
        Command::Record(a) => commands::frames::record(a),
        Command::Monitor(a) => commands::frames::monitor(a),
        Command::Replay(a) => commands::replay::run(a),
        Command::Check(a) => commands::check::run(a),
        Command::Montecarlo(a) => commands::montecarlo::run(a),
        Command::Gains(a) => commands::gains::run(a),
        Command::Analyze(a) => commands::analyze::run(a),
        Command::Report(a) => commands::report::run(a),
        Command::Meta(a) => commands::meta::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eodtune: error: {}", chain_text(&e));
            ExitCode::from(if is_bad_input(&e) {
                EXIT_BAD_INPUT
            } else {
                EXIT_FAILED
            })
        }
    }
}
