//! One module per subcommand group; each returns `anyhow::Result`.

pub mod analyze;
pub mod check;
pub mod experiments;
pub mod frames;
pub mod gains;
pub mod meta;
pub mod montecarlo;
pub mod replay;
pub mod report;
pub mod sim;
pub mod tune;
