//! What every experiment is to the driver: a sans-IO state machine fed one axis sample per
//! tick, answering with a command or "done"; and the errors a tune can end with.

use hal::AxisSample;

use crate::fra::FraError;
use crate::relay::RelayError;
use crate::rls::RlsError;

/// An experiment's answer to one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Apply this control signal (volts of u, before commutation) for the tick.
    Command { u_volts: f64 },
    /// Finished: the driver writes zero and stops.
    Done,
}

/// A sans-IO experiment on one axis.
pub trait Experiment {
    /// Feed the sample of `tick` (the axis under test); returns the command for that tick.
    fn handle_sample(&mut self, tick: u16, sample: &AxisSample) -> Result<Control, TuneError>;

    /// The soft limit is near: reduce the excitation if this experiment can. Returns false
    /// when it cannot (the driver then aborts at the limit).
    fn reduce_excitation(&mut self) -> bool {
        false
    }

    /// A short name of the current phase, for progress output.
    fn phase_name(&self) -> &'static str;

    /// The experiment has work to do before its next tick that is too long for a tick (a
    /// design: milliseconds to tens of them, against 1.95 ms). The driver then calls
    /// [`Experiment::work`] between ticks: inline where the plant waits for the tuner (the
    /// in-process emulator), on a worker thread elsewhere, answering every tick meanwhile
    /// with zero current under its guards. An experiment whose work nobody runs does it at
    /// its next tick.
    fn has_work(&self) -> bool {
        false
    }

    /// Do the work [`Experiment::has_work`] announced; an error ends the experiment.
    fn work(&mut self) -> Result<(), TuneError> {
        Ok(())
    }
}

impl<E: Experiment + ?Sized> Experiment for &mut E {
    fn handle_sample(&mut self, tick: u16, sample: &AxisSample) -> Result<Control, TuneError> {
        E::handle_sample(self, tick, sample)
    }
    fn reduce_excitation(&mut self) -> bool {
        E::reduce_excitation(self)
    }
    fn phase_name(&self) -> &'static str {
        E::phase_name(self)
    }
    fn has_work(&self) -> bool {
        E::has_work(self)
    }
    fn work(&mut self) -> Result<(), TuneError> {
        E::work(self)
    }
}

/// Why a tune or experiment stopped early. Every one of these leaves zero current.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TuneError {
    #[error("bad configuration: {0}")]
    Config(String),
    #[error("sensor check failed: {0}")]
    Sensor(String),
    #[error("no sensor data for {0:?} (limit {1:?}): link lost or I/O node stopped")]
    SensorLoss(std::time::Duration, std::time::Duration),
    #[error("ticks missing: tick {got} after {last} (more than {max} ticks lost)")]
    TickGap { last: u16, got: u16, max: u16 },
    #[error(
        "tick counter went backwards: tick {got} after {last}, {count} ticks in a row \
         (I/O node restarted or its counter jumped); zero current"
    )]
    TickRestart { last: u16, got: u16, count: u32 },
    #[error("sensor fault, {0}; zero current")]
    SensorFault(crate::guard::SensorFault),
    /// A guard's error (soft limit, brake, sensor fault) on an axis whose identification saw
    /// a resonance, with what it saw: on a two-mass axis the gyro on the load and the resolver
    /// on the motor part, and a loop near its mode overshoots.
    #[error("{error} (the identification saw a resonance: {note})")]
    Noted { error: Box<TuneError>, note: String },
    #[error("start-up probe: {0}; nothing tuned, zero current")]
    StartupProbe(crate::startup::ProbeFault),
    #[error("{soft_limit}; the brake gave up ({reason}), zero current")]
    BrakeFailed { soft_limit: String, reason: String },
    #[error("non-finite sensor value on the axis under test")]
    NonFinite,
    #[error(
        "soft limit: elevation at {angle_deg:.2}° (braking to a stop near {stop_deg:.2}°) \
         would leave the allowed band [{lo_deg:.2}°, {hi_deg:.2}°]; braked, then zero current"
    )]
    SoftLimit {
        angle_deg: f64,
        /// Predicted stopping angle at the assumed brake deceleration.
        stop_deg: f64,
        lo_deg: f64,
        hi_deg: f64,
    },
    #[error(
        "start angle {angle_deg:.2}° is within the end-stop margin: allowed start range is \
         [{lo_deg:.2}°, {hi_deg:.2}°]; move the axis away from the end stop first"
    )]
    StartNearEndStop {
        angle_deg: f64,
        lo_deg: f64,
        hi_deg: f64,
    },
    #[error("relay experiment: {0}")]
    Relay(RelayError),
    #[error("RLS identification: {0}")]
    Rls(RlsError),
    #[error("frequency response analyser: {0}")]
    Fra(FraError),
    #[error("design: {0}")]
    Design(String),
    #[error("verification failed: {0}")]
    VerificationFailed(String),
    #[error("interrupted (Ctrl-C)")]
    Interrupted,
    #[error("experiment exceeded its time budget of {0} s of plant time")]
    TimeBudget(f64),
    #[error("HAL: {0}")]
    Hal(#[from] hal::HalError),
    #[error("internal error: {0}")]
    Internal(&'static str),
}
