//! # tuner — automatic tuning of the director's gyro loops
//!
//! Every algorithm is a sans-IO state machine fed one sample per 512 Hz tick
//! (`handle_sample(tick, …)`), answering with a command and events: no I/O, no clock, no
//! allocation per tick, bounded memory (docs/MODEL.md §7, thesis ch. 4–5). The [`driver`] runs
//! them against any [`hal::Hal`] backend and owns the safety guards.
//!
//! ```text
//!   AxisSample ─▶ fusion ─▶ procedure: rest → relay → rls → design → verify ─▶ u_volts
//!                                                                        │
//!   driver: start-up probe; guards (sensor cross-checks, soft limits + brake, gaps,
//!           restarts, NaN, Ctrl-C) ─ commutation ─▶ Hal::write_axis
//! ```
// Library code returns typed errors; only tests may unwrap or expect.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod analysis;
pub mod commutation;
pub mod correlator;
pub mod design;
pub mod driver;
mod events;
pub mod excitation;
pub mod experiment;
pub mod experiments;
pub mod fra;
pub mod fusion;
pub mod guard;
pub mod limits;
pub mod model;
pub mod outcome;
pub mod pid;
pub mod procedure;
pub mod relay;
pub mod resonance;
pub mod rls;
pub mod serde_float;
pub mod startup;
#[doc(hidden)]
pub mod testplant;
pub mod twomass;
pub mod validate;
