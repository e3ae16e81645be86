//! End-to-end tests of the `eodtune` binary: the emulator and the tune over real transports
//! (SLCAN pty, vcan0), fault injection, and the command line. One integration-test binary
//! whose modules live in `tests/e2e/` (ripgrep style).
//!
//! Tests named `vcan_*` need a real vcan0 and are `#[ignore]`d: `ci/vcan-tests -p eodtune`
//! runs them (in a QEMU VM here).

#[path = "e2e/util.rs"]
mod util;

#[path = "e2e/analyze.rs"]
mod analyze;
#[path = "e2e/cli.rs"]
mod cli;
#[path = "e2e/conventions.rs"]
mod conventions;
#[path = "e2e/field.rs"]
mod field;
#[path = "e2e/fra.rs"]
mod fra;
#[path = "e2e/link.rs"]
mod link;
#[path = "e2e/meta.rs"]
mod meta;
#[path = "e2e/montecarlo.rs"]
mod montecarlo;
#[path = "e2e/provenance.rs"]
mod provenance;
#[path = "e2e/report.rs"]
mod report;
#[path = "e2e/serial.rs"]
mod serial;
#[path = "e2e/vcan.rs"]
mod vcan;
