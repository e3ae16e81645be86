//! # vcan-sim — the eodtune plant emulator
//!
//! Stands in for the TR-Driv cards, the BLDC motors and the two-axis pedestal of the director
//! (docs/MODEL.md §1–6, thesis ch. 2–3), so the tuner can run with no hardware.
//!
//! ```text
//!   PlantConfig (TOML) ──▶ Plant::new(cfg, seed)
//!   commands (PhaseRefs per axis, answering tick n) ──▶ Plant::step ──▶ samples of tick n+1
//! ```
//!
//! * [`config`]: the plant file, every key with its unit and thesis source.
//! * [`plant`]: the sans-IO core — no clock, no I/O, seeded randomness; one call per 512 Hz tick.
// Library code returns typed errors; only tests may unwrap or expect.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod config;
pub mod direct;
pub mod node;
pub mod plant;
pub mod pty;
pub mod server;

pub use config::{ConfigError, DEFAULT_PLANT_TOML, PlantConfig};
pub use plant::{AxisTruth, LinearModel, Plant, SampledModel, commutate};
