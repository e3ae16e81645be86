//! The driver: runs any [`Experiment`] against any [`Hal`] backend, one tick at a time, and
//! owns the guards that sit below the algorithm — sensor loss, tick gaps and restarts,
//! non-finite data, the sensor cross-checks of [`crate::guard`] (no single sensor is
//! trusted), the elevation soft limits with a brake that runs only on motion both sensors
//! confirm, Ctrl-C, a plant-time budget — and, before a tune, the start-up commutation probe
//! of [`crate::startup`]. Every exit path, success or error, writes zero references with
//! enable cleared on both axes, answering the newest tick seen (docs/RELIABILITY.md).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hal::error::Error as _;
use hal::{Axis, AxisSample, ErrorKind, Hal, PhaseRefs, TS_S};

use crate::commutation::Commutation;
use crate::experiment::{Control, Experiment, TuneError};
use crate::guard::{GuardConfig, SensorCheck, SensorFault, SensorGuard};
pub use crate::limits::{SoftLimits, signed_angle};
use crate::outcome::AxisOutcome;
use crate::procedure::{AxisTuning, TuneConfig};
use crate::startup::{ProbeConfig, StartupProbe};

/// How the driver runs an experiment.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    /// No complete tick for this long is a lost link (hardware: 10 ms; the in-process
    /// emulator runs in virtual time, so it gets a generous wall-clock bound).
    pub read_timeout: Duration,
    /// More than this many ticks missing between two samples aborts (5 ticks ≈ 10 ms).
    pub max_tick_gap: u16,
    /// Soft limits, applied to elevation.
    pub soft_limits: SoftLimits,
    pub commutation: Commutation,
    /// Raised by Ctrl-C.
    pub stop: Arc<AtomicBool>,
    /// Abort an experiment that runs longer than this much plant time, s.
    pub max_plant_time_s: f64,
    /// After a soft-limit trip: rate-hold gain of the brake, V per rad/s. 10 keeps the
    /// brake loop's crossover at α·K ≈ 14 rad/s (az) / 38 rad/s (el), phase margin > 75°
    /// with the 3/512 s loop delay, robust to a 3× error in α.
    pub brake_gain_v_per_rad_s: f64,
    /// Longest brake, s; it ends earlier once |rate| < `brake_rest_rad_s` for 8 ticks.
    pub brake_max_s: f64,
    pub brake_rest_rad_s: f64,
    /// The brake gives up (zero) once the resolver angle is this far beyond the band, deg.
    pub brake_band_overrun_deg: f64,
    /// Sensor cross-checks (gyro vs resolver, fine vs coarse, torque vs motion), per axis
    /// (index 0 azimuth, 1 elevation).
    pub guard: [GuardConfig; 2],
    /// This many stale or backwards ticks in a row is an I/O node restart (or a counter
    /// jump): abort. Fewer are a duplicate or an out-of-order frame and are skipped.
    pub max_stale_ticks: u32,
    /// Start-up probe of the commutation before a tune (`None`: skipped), per axis
    /// (index 0 azimuth, 1 elevation).
    pub probe: Option<[ProbeConfig; 2]>,
    /// Called first on the thread that runs an experiment's work between ticks on a link
    /// ([`Experiment::work`]). The binary's realtime mode gives that thread normal
    /// scheduling and every CPU back there: a thread inheriting the loop's SCHED_FIFO
    /// priority and CPU would keep the loop from answering its ticks until the work is done.
    pub worker_init: Option<fn()>,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            read_timeout: Duration::from_millis(10),
            max_tick_gap: 5,
            soft_limits: SoftLimits::default(),
            commutation: Commutation::default(),
            stop: Arc::new(AtomicBool::new(false)),
            max_plant_time_s: 60.0,
            brake_gain_v_per_rad_s: 10.0,
            brake_max_s: 0.5,
            brake_rest_rad_s: 0.01,
            brake_band_overrun_deg: 1.0,
            guard: [
                GuardConfig::for_axis(Axis::Az),
                GuardConfig::for_axis(Axis::El),
            ],
            max_stale_ticks: 3,
            probe: Some([
                ProbeConfig::for_axis(Axis::Az),
                ProbeConfig::for_axis(Axis::El),
            ]),
            worker_init: None,
        }
    }
}

impl DriverConfig {
    /// Allow the gyro to read up to `rad_s` more than the resolver's derivative on both axes
    /// (ship motion: the gyro sees the deck's rate, the resolver does not, docs/MODEL.md §2.7).
    pub fn with_ship_rate_allowance(mut self, rad_s: f64) -> Self {
        for g in &mut self.guard {
            g.ship_rate_allowance_rad_s = rad_s;
        }
        self
    }
}

/// What the driver saw of one tick, for progress output and traces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInfo<'a> {
    pub ticks: u64,
    pub plant_time_s: f64,
    pub phase: &'static str,
    pub tick: u16,
    pub sample: &'a AxisSample,
    pub u_volts: f64,
}

/// Counters of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RunStats {
    pub ticks: u64,
    pub plant_time_s: f64,
    pub wall_time_s: f64,
    /// Times the soft-limit guard reduced the excitation.
    pub excitation_reductions: u32,
    /// Elevation band used, rad (None for azimuth).
    pub band_rad: Option<(f64, f64)>,
    /// Extreme angle excursion from the start seen, rad.
    pub max_excursion_rad: f64,
    /// Ticks spent braking after a soft-limit trip (0 if none).
    pub brake_ticks: u32,
}

/// The other axis (held at zero while one is under test).
fn other_axis(axis: Axis) -> Axis {
    match axis {
        Axis::Az => Axis::El,
        Axis::El => Axis::Az,
    }
}

/// The tick bookkeeping of one run: the last tick answered, the newest tick seen (the zero
/// on exit answers it), and the run of stale ticks.
#[derive(Debug, Clone, Copy, Default)]
struct Ticks {
    last: Option<u16>,
    newest: Option<u16>,
    stale_run: u32,
}

/// What the driver carries through a run besides the experiment: the ticks, the sensor
/// guard, the soft band's state and the counters it returns.
#[derive(Debug)]
struct Run {
    ticks: Ticks,
    guard: SensorGuard,
    approach: Approach,
    stats: RunStats,
}

impl Run {
    fn new(cfg: &DriverConfig, axis: Axis) -> Self {
        Run {
            ticks: Ticks::default(),
            guard: SensorGuard::new(cfg.guard[axis.index()]),
            approach: Approach::default(),
            stats: RunStats::default(),
        }
    }
}

/// Write `u` (commutated) on `axis` and zero on the other one, answering `tick`; the guard
/// notes the command.
fn command<H: Hal>(
    hal: &mut H,
    cfg: &DriverConfig,
    run: &mut Run,
    axis: Axis,
    tick: u16,
    u_volts: f64,
    resolver_rad: f64,
) -> Result<(), TuneError> {
    hal.write_axis(
        tick,
        axis,
        cfg.commutation.phase_refs(u_volts, resolver_rad),
    )?;
    hal.write_axis(tick, other_axis(axis), PhaseRefs::ZERO)?;
    run.guard.handle_command(u_volts);
    Ok(())
}

/// The next tick, checked: finite values and the sensor cross-checks on `axis`.
fn next_checked<H: Hal>(
    hal: &mut H,
    cfg: &DriverConfig,
    run: &mut Run,
    axis: Axis,
) -> Result<Option<(hal::TickSample, AxisSample)>, TuneError> {
    let prev = run.ticks.last;
    let Some(tick) = next_tick(hal, cfg, &mut run.ticks)? else {
        return Ok(None);
    };
    let s = *tick.axis(axis);
    if !(s.gyro_fine_rad_s.is_finite()
        && s.gyro_coarse_rad_s.is_finite()
        && s.resolver_rad.is_finite())
    {
        return Err(TuneError::NonFinite);
    }
    let gap = prev.map_or(1, |p| tick.tick.wrapping_sub(p));
    run.guard
        .handle_sample(gap, &s)
        .map_err(TuneError::SensorFault)?;
    Ok(Some((tick, s)))
}

/// Rate-hold brake after a soft-limit trip: u = −K·ω (clamped to ±10 V; the PWM limits the
/// rest) until the axis is at rest or `brake_max_s` passed. It runs only while gyro and
/// resolver agree (every tick through the sensor guard), and gives up — the caller writes
/// zero — when the rate is not falling or the resolver angle runs beyond the band.
/// Returns the ticks braked.
fn brake<H: Hal>(
    hal: &mut H,
    axis: Axis,
    cfg: &DriverConfig,
    run: &mut Run,
    band: Option<(f64, f64)>,
) -> Result<u32, TuneError> {
    /// The rate must have fallen over this many ticks (loop delay 2.5 ticks + current rise
    /// + margin: a working brake at ≥ 5 rad/s² takes 0.08 rad/s off in 8 ticks).
    const FALL_TICKS: usize = 8;
    /// Below this |rate| "not falling" is noise and overshoot, harmless to coast from.
    const FALL_FLOOR_RAD_S: f64 = 0.05;
    let max_ticks = (cfg.brake_max_s / TS_S).ceil().max(0.0) as u32;
    let overrun = cfg.brake_band_overrun_deg.max(0.0).to_radians();
    let mut history = std::collections::VecDeque::with_capacity(FALL_TICKS + 1);
    let (mut ticks, mut still) = (0u32, 0u32);
    while ticks < max_ticks && still < 8 {
        let Some((tick, s)) = next_checked(hal, cfg, run, axis)? else {
            continue;
        };
        let rate = run.guard.rate_rad_s();
        let angle = signed_angle(s.resolver_rad);
        if let Some((lo, hi)) = band
            && (angle < lo - overrun || angle > hi + overrun)
        {
            return Err(brake_failed(format!(
                "angle {:.2}° beyond the band [{:.2}°, {:.2}°] by more than {:.1}°",
                angle.to_degrees(),
                lo.to_degrees(),
                hi.to_degrees(),
                cfg.brake_band_overrun_deg
            )));
        }
        if history.len() > FALL_TICKS {
            history.pop_front();
        }
        history.push_back(rate.abs());
        if history.len() > FALL_TICKS && rate.abs() > FALL_FLOOR_RAD_S && rate.abs() >= history[0] {
            return Err(brake_failed(format!(
                "|rate| {:.3} rad/s not below {:.3} rad/s of {FALL_TICKS} ticks before",
                rate.abs(),
                history[0]
            )));
        }
        still = if rate.abs() < cfg.brake_rest_rad_s {
            still + 1
        } else {
            0
        };
        let u = (-cfg.brake_gain_v_per_rad_s * rate).clamp(-10.0, 10.0);
        command(hal, cfg, run, axis, tick.tick, u, s.resolver_rad)?;
        ticks += 1;
    }
    tracing::warn!(ticks, "braked after the soft limit");
    Ok(ticks)
}

/// The brake's own reason; [`run_experiment`] adds the soft-limit message.
fn brake_failed(reason: String) -> TuneError {
    TuneError::BrakeFailed {
        soft_limit: String::new(),
        reason,
    }
}

fn read<H: Hal>(hal: &mut H, timeout: Duration) -> Result<hal::TickSample, TuneError> {
    let t0 = Instant::now();
    match hal.read_tick(timeout) {
        Ok(s) => Ok(s),
        Err(e) if e.kind() == ErrorKind::Timeout => {
            Err(TuneError::SensorLoss(t0.elapsed(), timeout))
        }
        Err(e) => Err(TuneError::Hal(e)),
    }
}

/// The next tick to answer: `None` for a duplicate or stale one (answered already, or one
/// frame out of order); `max_stale_ticks` of those in a row is a restart of the node's
/// counter (or a jump of more than half its range) and an error, as is a gap of more than
/// `max_tick_gap` missing ticks. Updates `ticks` (the newest tick seen is what the zero on
/// exit answers).
fn next_tick<H: Hal>(
    hal: &mut H,
    cfg: &DriverConfig,
    ticks: &mut Ticks,
) -> Result<Option<hal::TickSample>, TuneError> {
    let tick = read(hal, cfg.read_timeout)?;
    if let Some(last) = ticks.last {
        let gap = tick.tick.wrapping_sub(last);
        if gap == 0 || gap > u16::MAX / 2 {
            ticks.stale_run += 1;
            if ticks.stale_run >= cfg.max_stale_ticks.max(1) {
                ticks.newest = Some(tick.tick);
                return Err(TuneError::TickRestart {
                    last,
                    got: tick.tick,
                    count: ticks.stale_run,
                });
            }
            return Ok(None);
        }
        ticks.stale_run = 0;
        if gap > cfg.max_tick_gap + 1 {
            ticks.last = Some(tick.tick);
            ticks.newest = Some(tick.tick);
            return Err(TuneError::TickGap {
                last,
                got: tick.tick,
                max: cfg.max_tick_gap,
            });
        }
    }
    ticks.last = Some(tick.tick);
    ticks.newest = Some(tick.tick);
    Ok(Some(tick))
}

/// Run `exp` on `axis` until it is done or something aborts it; zero on every exit.
pub fn run_experiment<H: Hal, E: Experiment + Send>(
    hal: &mut H,
    axis: Axis,
    exp: &mut E,
    cfg: &DriverConfig,
    on_tick: &mut dyn FnMut(&TickInfo<'_>),
) -> Result<RunStats, TuneError> {
    let started = Instant::now();
    let mut run = Run::new(cfg, axis);
    let mut result = run_inner(hal, axis, exp, cfg, on_tick, &mut run);
    if let Err(TuneError::SoftLimit { .. }) = &result {
        // The guard tripped because the axis is moving towards an end stop (on motion both
        // sensors confirm): zero current alone lets it coast (≈2 rad/s² of friction in
        // elevation: from 0.9 rad/s that is 12°, into the +85° stop). Hold the rate at zero
        // first, for a bounded time, while it works.
        let band = run.stats.band_rad;
        match brake(hal, axis, cfg, &mut run, band) {
            Ok(ticks) => run.stats.brake_ticks = ticks,
            Err(e) => {
                tracing::warn!(error = %e, "brake after the soft limit failed");
                let soft = result.as_ref().err().map(ToString::to_string);
                result = Err(match e {
                    TuneError::BrakeFailed { reason, .. } => TuneError::BrakeFailed {
                        soft_limit: soft.unwrap_or_default(),
                        reason,
                    },
                    other => other,
                });
            }
        }
    }
    // Every exit path: zero references, enable cleared, both axes, answering the newest tick.
    if let Some(t) = run.ticks.newest
        && let Err(e) = hal.write_zero(t)
    {
        tracing::warn!(error = %e, "could not write zero references on exit");
    }
    run.stats.wall_time_s = started.elapsed().as_secs_f64();
    result.map(|()| run.stats)
}

/// The elevation soft-limit state of one run.
#[derive(Debug, Clone, Copy, Default)]
struct Approach {
    /// The resolver angle at the first tick (signed), rad.
    start: Option<f64>,
    band: Option<(f64, f64)>,
    /// The excitation was reduced in this approach to a band edge.
    reduced: bool,
}

/// The band checks on one tick of `axis` (elevation): the band from the start angle on the
/// first tick; a trip — where the axis is, or would stop on the gyro's or the resolver's
/// rate, outside the band — answered with the first brake command and returned as the
/// soft-limit error the caller's brake follows (or a sensor fault where the two disagree
/// on the motion); and whether the axis has just come near an edge (the caller reduces the
/// excitation). Also the excursion from the start.
fn check_band<H: Hal>(
    hal: &mut H,
    cfg: &DriverConfig,
    run: &mut Run,
    axis: Axis,
    tick: u16,
    s: &AxisSample,
) -> Result<bool, TuneError> {
    let angle = signed_angle(s.resolver_rad);
    let start = *run.approach.start.get_or_insert(angle);
    let stats = &mut run.stats;
    stats.max_excursion_rad = stats.max_excursion_rad.max((angle - start).abs());
    if axis != Axis::El {
        return Ok(false);
    }
    let (lo, hi) = match run.approach.band {
        Some(b) => b,
        None => {
            let b = cfg.soft_limits.band(start)?;
            stats.band_rad = Some(b);
            run.approach.band = Some(b);
            b
        }
    };
    // Where the axis would stop if the brake started now, on the gyro's rate and on the
    // resolver's: the outermost counts (a dead gyro does not hide motion).
    let decel = cfg.soft_limits.brake_decel_rad_s2.max(1e-3);
    let stop_at = |rate: f64| angle + rate * rate.abs() / (2.0 * decel);
    let gyro = run.guard.rate_rad_s();
    let stops = [
        stop_at(gyro),
        stop_at(run.guard.resolver_rate_rad_s().unwrap_or(gyro)),
    ];
    let out = |x: f64| x < lo || x > hi;
    if out(angle) || stops.iter().any(|&x| out(x)) {
        let stop = if stops[0] < lo || stops[0] > hi {
            stops[0]
        } else {
            stops[1]
        };
        if !run.guard.motion_confirmed() {
            // The sensors disagree on the motion the trip is about: braking on either could
            // drive the axis; zero current and say which.
            return Err(TuneError::SensorFault(SensorFault {
                check: SensorCheck::GyroVsResolver,
                a_name: "gyro rad/s (window)",
                a: run.guard.window_gyro_rate_rad_s().unwrap_or(gyro),
                b_name: "resolver dφ/dt rad/s",
                b: run.guard.resolver_rate_rad_s().unwrap_or(f64::NAN),
                tol: cfg.guard[axis.index()].gyro_resolver_tol_rad_s,
                ticks: 1,
            }));
        }
        // Answer the trip tick with the first brake command (lockstep waits for it).
        let u = (-cfg.brake_gain_v_per_rad_s * gyro).clamp(-10.0, 10.0);
        command(hal, cfg, run, axis, tick, u, s.resolver_rad)?;
        return Err(TuneError::SoftLimit {
            angle_deg: angle.to_degrees(),
            stop_deg: stop.to_degrees(),
            lo_deg: lo.to_degrees(),
            hi_deg: hi.to_degrees(),
        });
    }
    // Fraction of the way from the start to the nearer band edge.
    let frac = if angle >= start {
        (angle - start) / (hi - start).max(1e-9)
    } else {
        (start - angle) / (start - lo).max(1e-9)
    };
    let approach = &mut run.approach;
    let mut near = false;
    if frac > cfg.soft_limits.reduce_at_fraction {
        near = !approach.reduced;
        approach.reduced = true;
    } else if frac < cfg.soft_limits.reduce_at_fraction / 2.0 {
        approach.reduced = false;
    }
    Ok(near)
}

/// One more tick answered.
fn count_tick(stats: &mut RunStats) {
    stats.ticks += 1;
    stats.plant_time_s = stats.ticks as f64 * TS_S;
}

/// The plant-time budget.
fn check_budget(cfg: &DriverConfig, stats: &RunStats) -> Result<(), TuneError> {
    if stats.plant_time_s > cfg.max_plant_time_s {
        return Err(TuneError::TimeBudget(cfg.max_plant_time_s));
    }
    Ok(())
}

fn run_inner<H: Hal, E: Experiment + Send>(
    hal: &mut H,
    axis: Axis,
    exp: &mut E,
    cfg: &DriverConfig,
    on_tick: &mut dyn FnMut(&TickInfo<'_>),
    run: &mut Run,
) -> Result<(), TuneError> {
    loop {
        if cfg.stop.load(Ordering::Relaxed) {
            return Err(TuneError::Interrupted);
        }
        let Some((tick, s)) = next_checked(hal, cfg, run, axis)? else {
            continue;
        };
        if check_band(hal, cfg, run, axis, tick.tick, &s)? && exp.reduce_excitation() {
            run.stats.excitation_reductions += 1;
            tracing::warn!(
                angle_deg = signed_angle(s.resolver_rad).to_degrees(),
                "near the soft limit: excitation reduced"
            );
        }
        let control = exp.handle_sample(tick.tick, &s)?;
        count_tick(&mut run.stats);
        let u = match control {
            Control::Command { u_volts } if u_volts.is_finite() => u_volts,
            Control::Command { .. } => return Err(TuneError::NonFinite),
            Control::Done => {
                hal.write_zero(tick.tick)?;
                return Ok(());
            }
        };
        on_tick(&TickInfo {
            ticks: run.stats.ticks,
            plant_time_s: run.stats.plant_time_s,
            phase: exp.phase_name(),
            tick: tick.tick,
            sample: &s,
            u_volts: u,
        });
        command(hal, cfg, run, axis, tick.tick, u, s.resolver_rad)?;
        check_budget(cfg, &run.stats)?;
        if exp.has_work() {
            run_work(hal, axis, exp, cfg, on_tick, run)?;
        }
    }
}

/// The experiment's work between ticks ([`Experiment::has_work`]). Where the plant waits for
/// the tuner ([`Hal::virtual_time`]: the in-process emulator, a log replayed) it runs inline
/// and no tick passes. On a link (hardware, an emulator over a pty or CAN) it runs on a
/// thread of its own while this one answers every tick with zero current until it is done,
/// under every guard of a tick — the sensor checks, tick gaps and restarts, the soft limits,
/// Ctrl-C, the plant-time budget — at the plant's rate on the wall clock (a lockstep link,
/// which sends the next tick at once, holds as long as a real-time one). A design takes
/// 5–15 ms against the 1.95 ms tick and the I/O node's 10 ms drive watchdog: run inside a
/// tick, it left the axis unanswered that long, and the watchdog tripped. The hold is as
/// short as the work: a fixed hold of 62.5 ms at zero current before every verification
/// cost 2 % of the population's saved loops (high-friction axes, which stick).
fn run_work<H: Hal, E: Experiment + Send>(
    hal: &mut H,
    axis: Axis,
    exp: &mut E,
    cfg: &DriverConfig,
    on_tick: &mut dyn FnMut(&TickInfo<'_>),
    run: &mut Run,
) -> Result<(), TuneError> {
    let started = Instant::now();
    let virtual_time = hal.virtual_time();
    let mut hold = Hold {
        phase: exp.phase_name(),
        ticks: 0,
        started: (!virtual_time).then_some(started),
    };
    if virtual_time {
        exp.work()?;
        // A replayed log: the live run's hold, as long as it was.
        return match hal.replayed_hold(axis) {
            Some(n) if n > 0 => hold.run(hal, axis, cfg, on_tick, run, &|held| held >= n),
            _ => Ok(()),
        };
    }
    let (work, held) = std::thread::scope(|scope| {
        let worker = scope.spawn(|| {
            if let Some(init) = cfg.worker_init {
                init();
            }
            exp.work()
        });
        let held = hold.run(hal, axis, cfg, on_tick, run, &|_| worker.is_finished());
        if let Err(e) = &held
            && !matches!(e, TuneError::SoftLimit { .. })
            && let Some(t) = run.ticks.newest
        {
            // Zero at once, not after the work: the caller's zero on exit waits for it. (A
            // soft-limit trip answered its tick with the brake's first command; the brake
            // follows once the work is done.)
            let _ = hal.write_zero(t);
        }
        let work = worker
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (work, held)
    });
    tracing::debug!(
        ms = started.elapsed().as_secs_f64() * 1e3,
        held = hold.ticks,
        "work between ticks done, the axis held at zero meanwhile"
    );
    held.and(work)
}

/// The axis held at zero while work runs between ticks ([`run_work`]).
struct Hold {
    phase: &'static str,
    /// Ticks held so far.
    ticks: u32,
    /// The hold runs at the plant's rate from this instant (`None`: as the ticks come, in
    /// virtual time).
    started: Option<Instant>,
}

impl Hold {
    /// Answer ticks with zero until `done` (given the ticks held so far).
    fn run<H: Hal>(
        &mut self,
        hal: &mut H,
        axis: Axis,
        cfg: &DriverConfig,
        on_tick: &mut dyn FnMut(&TickInfo<'_>),
        run: &mut Run,
        done: &dyn Fn(u32) -> bool,
    ) -> Result<(), TuneError> {
        while !done(self.ticks) {
            if cfg.stop.load(Ordering::Relaxed) {
                return Err(TuneError::Interrupted);
            }
            let Some((tick, s)) = next_checked(hal, cfg, run, axis)? else {
                continue;
            };
            check_band(hal, cfg, run, axis, tick.tick, &s)?;
            if let Some(t0) = self.started {
                let due = t0 + Duration::from_secs_f64(f64::from(self.ticks) * TS_S);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            count_tick(&mut run.stats);
            on_tick(&TickInfo {
                ticks: run.stats.ticks,
                plant_time_s: run.stats.plant_time_s,
                phase: self.phase,
                tick: tick.tick,
                sample: &s,
                u_volts: 0.0,
            });
            command(hal, cfg, run, axis, tick.tick, 0.0, s.resolver_rad)?;
            self.ticks += 1;
            check_budget(cfg, &run.stats)?;
        }
        Ok(())
    }
}

/// One axis' tune: its outcome (also when verification failed, for the report) and whether
/// it succeeded.
#[derive(Debug)]
pub struct AxisRun {
    pub result: Result<RunStats, TuneError>,
    pub outcome: Option<AxisOutcome>,
    /// What the procedure had identified when it ended (complete once it reached the
    /// verification), also when it ended without an outcome; `None` if it never started.
    pub identified: Option<crate::outcome::Identified>,
}

/// Tune one axis through `hal`.
pub fn tune_axis<H: Hal>(
    hal: &mut H,
    axis: Axis,
    tune: &TuneConfig,
    cfg: &DriverConfig,
    on_tick: &mut dyn FnMut(&TickInfo<'_>),
) -> AxisRun {
    let started = Instant::now();
    let mut tune = *tune;
    if axis == Axis::El && tune.soft_limits.is_none() {
        // Size the RLS excitation for the band the driver enforces.
        tune.soft_limits = Some(cfg.soft_limits);
    }
    let mut proc = match AxisTuning::new(tune) {
        Ok(p) => p,
        Err(e) => {
            return AxisRun {
                result: Err(e),
                outcome: None,
                identified: None,
            };
        }
    };
    // Before any relay: does +u push the axis in + on both sensors?
    let mut probe_stats = RunStats::default();
    if let Some(probes) = cfg.probe {
        let probe = StartupProbe::new(probes[axis.index()])
            .and_then(|mut p| run_experiment(hal, axis, &mut p, cfg, on_tick).map(|st| (st, p)));
        match probe {
            Ok((st, p)) => {
                tracing::info!(
                    axis = %axis,
                    rate_rad_s = p.response.rate_rad_s,
                    angle_rad = p.response.angle_rad,
                    "start-up probe: torque sign confirmed"
                );
                probe_stats = st;
            }
            Err(e) => {
                return AxisRun {
                    result: Err(e),
                    outcome: None,
                    identified: None,
                };
            }
        }
    }
    let result = run_experiment(hal, axis, &mut proc, cfg, on_tick).map(|mut st| {
        st.ticks += probe_stats.ticks;
        st.plant_time_s += probe_stats.plant_time_s;
        st.max_excursion_rad = st.max_excursion_rad.max(probe_stats.max_excursion_rad);
        st
    });
    // A guard that stopped a resonant axis says what the identification saw of the mode.
    let result = result.map_err(|e| match (&e, proc.resonance_seen()) {
        (
            TuneError::SoftLimit { .. } | TuneError::BrakeFailed { .. } | TuneError::SensorFault(_),
            Some(note),
        ) => TuneError::Noted {
            error: Box::new(e),
            note,
        },
        _ => e,
    });
    let mut outcome = proc.take_outcome();
    if let Some(o) = outcome.as_mut() {
        o.wall_time_s = started.elapsed().as_secs_f64();
    }
    AxisRun {
        result,
        outcome,
        identified: Some(*proc.identified()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_refuses_a_nan_or_non_positive_half_width() {
        // Found by the tuner_config fuzz target: `half_width_deg = nan` gave the whole
        // stop-to-stop range [-30°, 80°] instead of an error.
        for hw in [f64::NAN, 0.0, -5.0, f64::INFINITY] {
            let lim = SoftLimits {
                half_width_deg: hw,
                ..SoftLimits::default()
            };
            assert!(
                matches!(lim.band(0.0), Err(TuneError::Config(_))),
                "half_width_deg {hw}"
            );
        }
        let lim = SoftLimits {
            end_stop_margin_deg: f64::NAN,
            ..SoftLimits::default()
        };
        assert!(matches!(lim.band(0.0), Err(TuneError::Config(_))));
        // The default: ±5° around the start, inside the stops less 5° (MODEL.md §1).
        let (lo, hi) = SoftLimits::default().band(0.0).expect("default band");
        assert!((lo + 5f64.to_radians()).abs() < 1e-12 && (hi - 5f64.to_radians()).abs() < 1e-12);
    }
}
