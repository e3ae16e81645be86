//! `eodtune` — a thin shell: parse → validate → run → exit code.

mod cli;
mod commands;
mod connect;
mod gains;
mod montecarlo;
mod report;
mod signals;

use std::process::ExitCode;

use clap::Parser;
use cli::{Cli, Command};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_new(&cli.log)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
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
        Command::Montecarlo(a) => commands::montecarlo::run(a),
        Command::Meta(a) => commands::meta::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eodtune: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
