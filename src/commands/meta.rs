//! `eodtune completions SHELL` and `eodtune man`: files generated from the command line
//! itself (clap_complete, clap_mangen). They touch no interface.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{CommandFactory, Subcommand};
use clap_complete::Shell;

use crate::cli::Cli;

/// The subcommands about eodtune itself; flattened into `cli::Command` as `Command::Meta`.
#[derive(Debug, Subcommand)]
pub enum MetaCommand {
    /// Print a shell completion script to stdout.
    ///
    /// E.g. `eodtune completions bash > ~/.local/share/bash-completion/completions/eodtune`.
    Completions {
        /// The shell to complete for.
        #[arg(value_enum)]
        shell: Shell,
    },
    /// Print the man page (roff) to stdout.
    ///
    /// E.g. `eodtune man > ~/.local/share/man/man1/eodtune.1`, then `man eodtune`.
    Man {
        /// Instead, write eodtune.1 and one page per subcommand (eodtune-tune.1, …) into DIR.
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
    },
}

pub fn run(cmd: &MetaCommand) -> Result<()> {
    match cmd {
        MetaCommand::Completions { shell } => {
            let mut out = std::io::stdout().lock();
            clap_complete::generate(*shell, &mut Cli::command(), "eodtune", &mut out);
            out.flush().context("writing to stdout")
        }
        MetaCommand::Man { dir: None } => {
            let mut out = std::io::stdout().lock();
            clap_mangen::Man::new(Cli::command())
                .render(&mut out)
                .context("writing the man page to stdout")?;
            out.flush().context("writing to stdout")
        }
        MetaCommand::Man { dir: Some(dir) } => {
            anyhow::ensure!(dir.is_dir(), "man --dir {}: not a directory", dir.display());
            clap_mangen::generate_to(Cli::command(), dir)
                .with_context(|| format!("writing the man pages into {}", dir.display()))
        }
    }
}
