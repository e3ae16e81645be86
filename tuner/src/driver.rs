//! The driver: runs any [`Experiment`] against any [`Hal`] backend, one tick at a time, and
//! owns the guards that sit below the algorithm — sensor loss, tick gaps, non-finite data,
//! the elevation soft limits, Ctrl-C, a plant-time budget. Every exit path, success or error,
//! writes zero references with enable cleared on both axes.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hal::error::Error as _;
use hal::{Axis, AxisSample, ErrorKind, Hal, HalError, PhaseRefs, TS_S};

use crate::commutation::Commutation;
use crate::experiment::{Control, Experiment, TuneError};
use crate::outcome::AxisOutcome;
use crate::procedure::{AxisTuning, TuneConfig};

/// Elevation soft limits: a band around the start angle, never within a margin of the
/// mechanical end stops (+85° / −35°, MODEL.md §1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoftLimits {
    /// Allowed excursion either side of the start angle, degrees.
    pub half_width_deg: f64,
    pub end_stop_low_deg: f64,
    pub end_stop_high_deg: f64,
    /// Never come closer than this to an end stop, degrees.
    pub end_stop_margin_deg: f64,
    /// Beyond this fraction of the band the excitation is reduced (where the experiment can).
    pub reduce_at_fraction: f64,
    /// Deceleration the brake is assumed to reach, rad/s²: the guard trips as soon as the
    /// stopping point angle + ω·|ω|/(2a) would leave the band, not when the angle does.
    /// Conservative: elevation reaches α·us ≈ 7.5 rad/s² plus friction (MODEL.md §4).
    pub brake_decel_rad_s2: f64,
}

impl Default for SoftLimits {
    fn default() -> Self {
        SoftLimits {
            half_width_deg: 5.0,
            end_stop_low_deg: -35.0,
            end_stop_high_deg: 85.0,
            end_stop_margin_deg: 5.0,
            reduce_at_fraction: 0.6,
            brake_decel_rad_s2: 5.0,
        }
    }
}

impl SoftLimits {
    /// The allowed band `[lo, hi]` in rad for a start angle, or why there is none.
    pub fn band(&self, start_rad: f64) -> Result<(f64, f64), TuneError> {
        // A NaN half width would otherwise widen the band silently to the whole stop range.
        let angles = [
            self.half_width_deg,
            self.end_stop_low_deg,
            self.end_stop_high_deg,
            self.end_stop_margin_deg,
        ];
        if !(angles.iter().all(|v| v.is_finite())
            && self.half_width_deg > 0.0
            && self.end_stop_margin_deg >= 0.0)
        {
            return Err(TuneError::Config(format!(
                "soft limits: half_width_deg must be > 0, end_stop_margin_deg >= 0 and every \
                 angle finite (half_width_deg {}, end stops {} / {}, margin {})",
                self.half_width_deg,
                self.end_stop_low_deg,
                self.end_stop_high_deg,
                self.end_stop_margin_deg
            )));
        }
        let lo_stop = (self.end_stop_low_deg + self.end_stop_margin_deg).to_radians();
        let hi_stop = (self.end_stop_high_deg - self.end_stop_margin_deg).to_radians();
        if !(start_rad >= lo_stop && start_rad <= hi_stop) {
            return Err(TuneError::StartNearEndStop {
                angle_deg: start_rad.to_degrees(),
                lo_deg: lo_stop.to_degrees(),
                hi_deg: hi_stop.to_degrees(),
            });
        }
        let hw = self.half_width_deg.to_radians();
        Ok(((start_rad - hw).max(lo_stop), (start_rad + hw).min(hi_stop)))
    }
}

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
        }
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

/// The rate for the brake: the fine channel while it is in range, else the coarse one.
fn brake_rate(s: &AxisSample) -> f64 {
    if s.gyro_fine_rad_s.abs() < 0.6 {
        s.gyro_fine_rad_s
    } else {
        s.gyro_coarse_rad_s
    }
}

/// Rate-hold brake: u = −K·ω (clamped by the gateway to ±10 V; the PWM limits the rest)
/// until the axis is at rest or `brake_max_s` passed. Returns the ticks braked.
fn brake<H: Hal<Error = HalError>>(
    hal: &mut H,
    axis: Axis,
    cfg: &DriverConfig,
    last_tick: &mut Option<u16>,
) -> Result<u32, TuneError> {
    let other = match axis {
        Axis::Az => Axis::El,
        Axis::El => Axis::Az,
    };
    let max_ticks = (cfg.brake_max_s / TS_S).ceil().max(0.0) as u32;
    let (mut ticks, mut still) = (0u32, 0u32);
    while ticks < max_ticks && still < 8 {
        let Some(tick) = next_tick(hal, cfg, last_tick)? else {
            continue;
        };
        let s = *tick.axis(axis);
        let rate = brake_rate(&s);
        if !rate.is_finite() || !s.resolver_rad.is_finite() {
            return Err(TuneError::NonFinite);
        }
        still = if rate.abs() < cfg.brake_rest_rad_s {
            still + 1
        } else {
            0
        };
        let u = (-cfg.brake_gain_v_per_rad_s * rate).clamp(-10.0, 10.0);
        hal.write_axis(
            tick.tick,
            axis,
            cfg.commutation.phase_refs(u, s.resolver_rad),
        )?;
        hal.write_axis(tick.tick, other, PhaseRefs::ZERO)?;
        ticks += 1;
    }
    tracing::warn!(ticks, "braked after the soft limit");
    Ok(ticks)
}

/// The resolver angle as a signed angle in (−π, π].
pub fn signed_angle(resolver_rad: f64) -> f64 {
    let a = resolver_rad.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a - std::f64::consts::TAU
    } else {
        a
    }
}

fn read<H: Hal<Error = HalError>>(
    hal: &mut H,
    timeout: Duration,
) -> Result<hal::TickSample, TuneError> {
    let t0 = Instant::now();
    match hal.read_tick(timeout) {
        Ok(s) => Ok(s),
        Err(e) if e.kind() == ErrorKind::Timeout => {
            Err(TuneError::SensorLoss(t0.elapsed(), timeout))
        }
        Err(e) => Err(TuneError::Hal(e)),
    }
}

/// The next tick to answer: `None` for a duplicate or stale one (answered already); a gap of
/// more than `max_tick_gap` missing ticks is an error. Updates `last_tick`.
fn next_tick<H: Hal<Error = HalError>>(
    hal: &mut H,
    cfg: &DriverConfig,
    last_tick: &mut Option<u16>,
) -> Result<Option<hal::TickSample>, TuneError> {
    let tick = read(hal, cfg.read_timeout)?;
    if let Some(last) = *last_tick {
        let gap = tick.tick.wrapping_sub(last);
        if gap == 0 || gap > u16::MAX / 2 {
            return Ok(None);
        }
        if gap > cfg.max_tick_gap + 1 {
            *last_tick = Some(tick.tick);
            return Err(TuneError::TickGap {
                last,
                got: tick.tick,
                max: cfg.max_tick_gap,
            });
        }
    }
    *last_tick = Some(tick.tick);
    Ok(Some(tick))
}

/// Run `exp` on `axis` until it is done or something aborts it; zero on every exit.
pub fn run_experiment<H: Hal<Error = HalError>, E: Experiment>(
    hal: &mut H,
    axis: Axis,
    exp: &mut E,
    cfg: &DriverConfig,
    on_tick: &mut dyn FnMut(&TickInfo<'_>),
) -> Result<RunStats, TuneError> {
    let started = Instant::now();
    let mut stats = RunStats::default();
    let mut last_tick = None;
    let result = run_inner(hal, axis, exp, cfg, on_tick, &mut stats, &mut last_tick);
    if matches!(result, Err(TuneError::SoftLimit { .. })) {
        // The guard tripped because the axis is moving towards an end stop: zero current
        // alone lets it coast (≈2 rad/s² of friction in elevation: from 0.9 rad/s that is
        // 12°, into the +85° stop). Hold the rate at zero first, for a bounded time.
        match brake(hal, axis, cfg, &mut last_tick) {
            Ok(ticks) => stats.brake_ticks = ticks,
            Err(e) => tracing::warn!(error = %e, "brake after the soft limit failed"),
        }
    }
    // Every exit path: zero references, enable cleared, both axes.
    if let Some(t) = last_tick {
        if let Err(e) = hal.write_zero(t) {
            tracing::warn!(error = %e, "could not write zero references on exit");
        }
    }
    stats.wall_time_s = started.elapsed().as_secs_f64();
    result.map(|()| stats)
}

fn run_inner<H: Hal<Error = HalError>, E: Experiment>(
    hal: &mut H,
    axis: Axis,
    exp: &mut E,
    cfg: &DriverConfig,
    on_tick: &mut dyn FnMut(&TickInfo<'_>),
    stats: &mut RunStats,
    last_tick: &mut Option<u16>,
) -> Result<(), TuneError> {
    let other = match axis {
        Axis::Az => Axis::El,
        Axis::El => Axis::Az,
    };
    let mut start_angle = None;
    let mut band = None;
    let mut reduced_in_approach = false;
    loop {
        if cfg.stop.load(Ordering::Relaxed) {
            return Err(TuneError::Interrupted);
        }
        let Some(tick) = next_tick(hal, cfg, last_tick)? else {
            continue;
        };
        let s = *tick.axis(axis);
        if !(s.gyro_fine_rad_s.is_finite()
            && s.gyro_coarse_rad_s.is_finite()
            && s.resolver_rad.is_finite())
        {
            return Err(TuneError::NonFinite);
        }
        let angle = signed_angle(s.resolver_rad);
        let start = *start_angle.get_or_insert(angle);
        if axis == Axis::El {
            let (lo, hi) = match band {
                Some(b) => b,
                None => {
                    let b = cfg.soft_limits.band(start)?;
                    stats.band_rad = Some(b);
                    band = Some(b);
                    b
                }
            };
            // Where the axis would stop if the brake started now (outward motion only).
            let rate = brake_rate(&s);
            let decel = cfg.soft_limits.brake_decel_rad_s2.max(1e-3);
            let stop = angle + rate * rate.abs() / (2.0 * decel);
            if angle < lo || angle > hi || stop < lo || stop > hi {
                // Answer the trip tick with the first brake command (lockstep waits for it).
                let u = (-cfg.brake_gain_v_per_rad_s * brake_rate(&s)).clamp(-10.0, 10.0);
                hal.write_axis(
                    tick.tick,
                    axis,
                    cfg.commutation.phase_refs(u, s.resolver_rad),
                )?;
                hal.write_axis(tick.tick, other, PhaseRefs::ZERO)?;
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
            if frac > cfg.soft_limits.reduce_at_fraction {
                if !reduced_in_approach && exp.reduce_excitation() {
                    stats.excitation_reductions += 1;
                    tracing::warn!(
                        angle_deg = angle.to_degrees(),
                        "near the soft limit: excitation reduced"
                    );
                }
                reduced_in_approach = true;
            } else if frac < cfg.soft_limits.reduce_at_fraction / 2.0 {
                reduced_in_approach = false;
            }
        }
        stats.max_excursion_rad = stats.max_excursion_rad.max((angle - start).abs());
        let control = exp.handle_sample(tick.tick, &s)?;
        stats.ticks += 1;
        stats.plant_time_s = stats.ticks as f64 * TS_S;
        let u = match control {
            Control::Command { u_volts } if u_volts.is_finite() => u_volts,
            Control::Command { .. } => return Err(TuneError::NonFinite),
            Control::Done => {
                hal.write_zero(tick.tick)?;
                return Ok(());
            }
        };
        on_tick(&TickInfo {
            ticks: stats.ticks,
            plant_time_s: stats.plant_time_s,
            phase: exp.phase_name(),
            tick: tick.tick,
            sample: &s,
            u_volts: u,
        });
        let refs = cfg.commutation.phase_refs(u, s.resolver_rad);
        hal.write_axis(tick.tick, axis, refs)?;
        hal.write_axis(tick.tick, other, PhaseRefs::ZERO)?;
        if stats.plant_time_s > cfg.max_plant_time_s {
            return Err(TuneError::TimeBudget(cfg.max_plant_time_s));
        }
    }
}

/// One axis' tune: its outcome (also when verification failed, for the report) and whether
/// it succeeded.
#[derive(Debug)]
pub struct AxisRun {
    pub result: Result<RunStats, TuneError>,
    pub outcome: Option<AxisOutcome>,
}

/// Tune one axis through `hal`.
pub fn tune_axis<H: Hal<Error = HalError>>(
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
            };
        }
    };
    let result = run_experiment(hal, axis, &mut proc, cfg, on_tick);
    let mut outcome = proc.take_outcome();
    if let Some(o) = outcome.as_mut() {
        o.wall_time_s = started.elapsed().as_secs_f64();
    }
    AxisRun { result, outcome }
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
