//! The single experiments behind `eodtune step`, `triangle`, `relay`, `run` and `fra`, as
//! sans-IO [`Experiment`]s. Each starts with a short rest to measure the gyro noise and
//! offset (for the channel fusion, App. B) and records a bounded trace.

use hal::{AxisSample, TS_S};

use crate::experiment::{Control, Experiment, TuneError};
use crate::fra::{Fra, FraConfig, FraPoint};
use crate::fusion::{Fusion, NoiseEstimator, NoiseStats};
use crate::pid::{Pid, PidConfig, PidGains};
use crate::relay::{RelayConfig, RelayEvent, RelayExperiment, RelayLevel};

/// Default rest before an experiment, s.
pub const REST_S: f64 = 0.25;

/// A recorded experiment: one row per tick after the rest.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Trace {
    pub t_s: Vec<f64>,
    /// Control signal before commutation, V.
    pub u_volts: Vec<f64>,
    /// Fused gyro rate, rad/s.
    pub gyro_rad_s: Vec<f64>,
    pub resolver_rad: Vec<f64>,
    /// Reference (closed-loop experiments), rad/s.
    pub ref_rad_s: Vec<f64>,
}

impl Trace {
    fn with_capacity(n: usize) -> Self {
        Trace {
            t_s: Vec::with_capacity(n),
            u_volts: Vec::with_capacity(n),
            gyro_rad_s: Vec::with_capacity(n),
            resolver_rad: Vec::with_capacity(n),
            ref_rad_s: Vec::with_capacity(n),
        }
    }

    fn push(&mut self, t: f64, u: f64, y: f64, phi: f64, r: f64) {
        if self.t_s.len() < self.t_s.capacity() {
            self.t_s.push(t);
            self.u_volts.push(u);
            self.gyro_rad_s.push(y);
            self.resolver_rad.push(phi);
            self.ref_rad_s.push(r);
        }
    }

    /// CSV with the header `t_s,u_v,gyro_rad_s,resolver_rad,ref_rad_s`.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.t_s.len() * 64 + 64);
        s.push_str("t_s,u_v,gyro_rad_s,resolver_rad,ref_rad_s\n");
        use std::fmt::Write as _;
        for i in 0..self.t_s.len() {
            // Writing into a String cannot fail.
            let _ = writeln!(
                s,
                "{:.6},{:.6},{:.8},{:.8},{:.6}",
                self.t_s[i],
                self.u_volts[i],
                self.gyro_rad_s[i],
                self.resolver_rad[i],
                self.ref_rad_s[i]
            );
        }
        s
    }
}

fn ticks_for(seconds: f64) -> Result<u64, TuneError> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
        return Err(TuneError::Config(format!(
            "duration {seconds} s must be within (0, 3600]"
        )));
    }
    Ok((seconds / TS_S).round().max(1.0) as u64)
}

/// Zero command while measuring the gyro noise and offset; then the fusion.
#[derive(Debug, Clone)]
struct Rest {
    est: NoiseEstimator,
    ticks: u64,
    need: u64,
    fusion: Option<Fusion>,
    stats: Option<NoiseStats>,
}

impl Rest {
    fn new() -> Self {
        Rest {
            est: NoiseEstimator::new(),
            ticks: 0,
            need: (REST_S / TS_S) as u64,
            fusion: None,
            stats: None,
        }
    }

    /// `"rest"` while resting, else the experiment's own phase name.
    fn phase(&self, running: &'static str) -> &'static str {
        if self.fusion.is_none() {
            "rest"
        } else {
            running
        }
    }

    /// `Some(fused rate)` once the rest is over.
    fn fuse(&mut self, s: &AxisSample) -> Result<Option<f64>, TuneError> {
        if let Some(f) = &self.fusion {
            return Ok(Some(f.fuse(s)));
        }
        self.est.handle_sample(s);
        self.ticks += 1;
        if self.ticks >= self.need {
            let stats = self
                .est
                .finish()
                .map_err(|e| TuneError::Sensor(e.to_string()))?;
            self.fusion =
                // Weights only, no offset removal: gyro drift is removed upstream (docs/MODEL.md
                // §5), and a "rest" under ship motion would otherwise take the deck rate for
                // an offset and hold the axis at that inertial rate.
                Some(
                    Fusion::new(stats.var_fine, stats.var_coarse)
                        .map_err(|e| TuneError::Sensor(e.to_string()))?,
                );
            self.stats = Some(stats);
        }
        Ok(None)
    }
}

/// Open-loop waveform on u (thesis §3.1 triangle, §3.3 steps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Waveform {
    Step { amplitude_volts: f64 },
    Triangle { amplitude_volts: f64, period_s: f64 },
}

impl Waveform {
    fn at(&self, t: f64) -> f64 {
        match *self {
            Waveform::Step { amplitude_volts } => amplitude_volts,
            Waveform::Triangle {
                amplitude_volts,
                period_s,
            } => {
                // 0 → +A (T/4) → −A (3T/4) → 0 (T)
                let x = (t / period_s).rem_euclid(1.0);
                let tri = if x < 0.25 {
                    4.0 * x
                } else if x < 0.75 {
                    2.0 - 4.0 * x
                } else {
                    4.0 * x - 4.0
                };
                amplitude_volts * tri
            }
        }
    }
}

/// `eodtune step` / `eodtune triangle`.
#[derive(Debug, Clone)]
pub struct OpenLoop {
    rest: Rest,
    wave: Waveform,
    k: u64,
    n: u64,
    pub trace: Trace,
}

impl OpenLoop {
    pub fn new(wave: Waveform, duration_s: f64) -> Result<Self, TuneError> {
        let (a, ok) = match wave {
            Waveform::Step { amplitude_volts } => (amplitude_volts, true),
            Waveform::Triangle {
                amplitude_volts,
                period_s,
            } => (
                amplitude_volts,
                period_s.is_finite() && period_s > 4.0 * TS_S,
            ),
        };
        if !(a.is_finite() && a.abs() <= 10.0 && ok) {
            return Err(TuneError::Config(format!(
                "amplitude {a} V must be within ±10 V (and a triangle period longer than 4 ticks)"
            )));
        }
        let n = ticks_for(duration_s)?;
        Ok(OpenLoop {
            rest: Rest::new(),
            wave,
            k: 0,
            n,
            trace: Trace::with_capacity(n as usize),
        })
    }
}

impl Experiment for OpenLoop {
    fn handle_sample(&mut self, _tick: u16, s: &AxisSample) -> Result<Control, TuneError> {
        let Some(y) = self.rest.fuse(s)? else {
            return Ok(Control::Command { u_volts: 0.0 });
        };
        if self.k >= self.n {
            return Ok(Control::Done);
        }
        let t = self.k as f64 * TS_S;
        let u = self.wave.at(t);
        self.trace.push(t, u, y, s.resolver_rad, 0.0);
        self.k += 1;
        Ok(Control::Command { u_volts: u })
    }

    fn phase_name(&self) -> &'static str {
        self.rest.phase("open loop")
    }
}

/// `eodtune relay`: a relay at one fixed amplitude for a duration (no ramp).
#[derive(Debug, Clone)]
pub struct RelayOnly {
    rest: Rest,
    d: f64,
    relay: Option<RelayExperiment>,
    k: u64,
    n: u64,
    pub levels: Vec<RelayLevel>,
    pub trace: Trace,
    pub amp_est: Vec<f64>,
    pub freq_est_hz: Vec<f64>,
}

impl RelayOnly {
    pub fn new(amplitude_volts: f64, duration_s: f64) -> Result<Self, TuneError> {
        if !(amplitude_volts.is_finite() && amplitude_volts > 0.0 && amplitude_volts <= 10.0) {
            return Err(TuneError::Config(format!(
                "relay amplitude {amplitude_volts} V must be within (0, 10]"
            )));
        }
        let n = ticks_for(duration_s)?;
        Ok(RelayOnly {
            rest: Rest::new(),
            d: amplitude_volts,
            relay: None,
            k: 0,
            n,
            levels: Vec::new(),
            trace: Trace::with_capacity(n as usize),
            amp_est: Vec::with_capacity(n as usize),
            freq_est_hz: Vec::with_capacity(n as usize),
        })
    }

    /// The relay's result (the one level) if it converged.
    pub fn result(&self) -> Option<&crate::relay::RelayResult> {
        self.relay.as_ref().and_then(|r| r.result())
    }
}

impl Experiment for RelayOnly {
    fn handle_sample(&mut self, tick: u16, s: &AxisSample) -> Result<Control, TuneError> {
        let Some(y) = self.rest.fuse(s)? else {
            return Ok(Control::Command { u_volts: 0.0 });
        };
        if self.relay.is_none() {
            let var = self.rest.fusion.map_or(0.0, |f| f.fused_variance());
            let cfg = RelayConfig {
                d_start_volts: self.d,
                d_max_volts: self.d,
                noise_var: var,
                min_snr: 0.0,
                max_periods: u32::MAX / 2,
                min_periods: 8,
                ..RelayConfig::default()
            };
            let mut r = RelayExperiment::new(cfg).map_err(TuneError::Relay)?;
            r.set_angle_hold(true);
            self.relay = Some(r);
        }
        let relay = self.relay.as_mut().ok_or(TuneError::Internal("relay"))?;
        if self.k >= self.n || relay.is_done() {
            return Ok(Control::Done);
        }
        let u = relay.handle_sample(tick, y, s.resolver_rad);
        while let Some(ev) = relay.poll_event() {
            match ev {
                RelayEvent::Failed(e) => return Err(TuneError::Relay(e)),
                RelayEvent::LevelDone(l) => self.levels.push(l),
                RelayEvent::Converged => {}
            }
        }
        let (a, f) = relay.estimates();
        let t = self.k as f64 * TS_S;
        self.trace.push(t, u, y, s.resolver_rad, 0.0);
        self.amp_est.push(a);
        self.freq_est_hz.push(f);
        self.k += 1;
        Ok(Control::Command { u_volts: u })
    }

    fn reduce_excitation(&mut self) -> bool {
        if let Some(r) = self.relay.as_mut() {
            let d = r.amplitude_volts();
            if d > 0.2 {
                r.set_max_amplitude(d / 2.0);
                return true;
            }
        }
        false
    }

    fn phase_name(&self) -> &'static str {
        self.rest.phase("relay")
    }
}

/// `eodtune run`: the gyro loop closed with saved gains, following a rate reference step.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    rest: Rest,
    pid: Pid,
    reference: Reference,
    k: u64,
    n: u64,
    runaway: RunawayGuard,
    pub trace: Trace,
}

/// How long a runaway may last before the closed loop is aborted, s.
pub const RUNAWAY_S: f64 = 0.2;
/// The coarse gyro channel counts as saturated beyond this, rad/s (A/D range ±2.6 rad/s,
/// docs/MODEL.md §4).
pub const GYRO_SATURATED_RAD_S: f64 = 2.55;
/// A growing tracking error is a runaway once it exceeds both where the growth began and the
/// reference itself by this much, rad/s: the axis then turns the wrong way (or overshoots by
/// more than 100 %). Below it: a stuck or slow axis, an integrator-windup overshoot (thesis
/// Fig. 6.2: ≈ 0.54 rad/s on a 1 rad/s step), a 20 Nm torque step (Fig. 6.5: ≈ 0.1 rad/s).
pub const RUNAWAY_GROWTH_RAD_S: f64 = 0.2;
/// Noise allowance while the error keeps growing, rad/s.
const RUNAWAY_NOISE_RAD_S: f64 = 0.01;

/// Detects a closed loop that runs away (wrong sign of K, wrong commutation, gains far too
/// high): the gyro saturated for [`RUNAWAY_S`], or the tracking error growing for
/// [`RUNAWAY_S`] — never falling more than the noise allowance below its largest value since
/// the growth began — to [`RUNAWAY_GROWTH_RAD_S`] beyond both its start and the reference. A
/// reference step makes the error jump and then shrink, which ends the streak.
#[derive(Debug, Clone, Copy, Default)]
struct RunawayGuard {
    saturated_ticks: u64,
    streak_ticks: u64,
    streak_start_error: f64,
    streak_peak_error: f64,
}

impl RunawayGuard {
    fn limit_ticks() -> u64 {
        (RUNAWAY_S / TS_S).ceil() as u64
    }

    fn check(
        &mut self,
        coarse_rad_s: f64,
        reference_rad_s: f64,
        error_rad_s: f64,
    ) -> Result<(), TuneError> {
        let limit = Self::limit_ticks();
        if coarse_rad_s.abs() >= GYRO_SATURATED_RAD_S {
            self.saturated_ticks += 1;
        } else {
            self.saturated_ticks = 0;
        }
        if self.saturated_ticks >= limit {
            return Err(TuneError::Design(format!(
                "the closed loop runs away: gyro saturated (|ω| ≥ {GYRO_SATURATED_RAD_S} rad/s) \
                 for {RUNAWAY_S} s; aborted at zero current — check the sign of K and the \
                 commutation"
            )));
        }
        let e = error_rad_s.abs();
        if self.streak_ticks > 0 && e >= self.streak_peak_error - RUNAWAY_NOISE_RAD_S {
            self.streak_ticks += 1;
            self.streak_peak_error = self.streak_peak_error.max(e);
        } else {
            self.streak_ticks = 1;
            self.streak_start_error = e;
            self.streak_peak_error = e;
        }
        let grown = e >= self.streak_start_error.max(reference_rad_s.abs()) + RUNAWAY_GROWTH_RAD_S;
        if self.streak_ticks >= limit && grown {
            return Err(TuneError::Design(format!(
                "the closed loop runs away: tracking error grew from {:.3} to {e:.3} rad/s in \
                 {RUNAWAY_S} s without ever falling back; aborted at zero current — check the \
                 sign of K and the commutation",
                self.streak_start_error
            )));
        }
        Ok(())
    }
}

/// The rate reference of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// A step to this rate at t = 0, rad/s.
    Step(f64),
    /// Zero reference (disturbance rejection tests).
    Zero,
}

impl ClosedLoop {
    pub fn new(
        gains: PidGains,
        cfg: PidConfig,
        reference: Reference,
        duration_s: f64,
    ) -> Result<Self, TuneError> {
        if let Reference::Step(r) = reference
            && !(r.is_finite() && r.abs() <= 2.5)
        {
            return Err(TuneError::Config(format!(
                "reference {r} rad/s must be within ±2.5 rad/s (gyro range)"
            )));
        }
        let pid = Pid::new(gains, cfg).map_err(|e| TuneError::Config(e.to_string()))?;
        let n = ticks_for(duration_s)?;
        Ok(ClosedLoop {
            rest: Rest::new(),
            pid,
            reference,
            k: 0,
            n,
            runaway: RunawayGuard::default(),
            trace: Trace::with_capacity(n as usize),
        })
    }
}

impl Experiment for ClosedLoop {
    fn handle_sample(&mut self, _tick: u16, s: &AxisSample) -> Result<Control, TuneError> {
        let Some(y) = self.rest.fuse(s)? else {
            return Ok(Control::Command { u_volts: 0.0 });
        };
        if self.k >= self.n {
            return Ok(Control::Done);
        }
        let r = match self.reference {
            Reference::Step(r) => r,
            Reference::Zero => 0.0,
        };
        self.runaway.check(s.gyro_coarse_rad_s, r, r - y)?;
        let u = self.pid.update(r, y);
        let t = self.k as f64 * TS_S;
        self.trace.push(t, u, y, s.resolver_rad, r);
        self.k += 1;
        Ok(Control::Command { u_volts: u })
    }

    fn phase_name(&self) -> &'static str {
        self.rest.phase("closed loop")
    }
}

/// `eodtune fra`: sine injection into the control signal with the loop closed (thesis
/// §4.1, Fig. 4.1): u = C(r − y) + injection; the analyser correlates y and the applied u.
///
/// With a rate bias (docs/MODEL.md §7.6) the reference is ±bias instead of 0, so the axis
/// slides through the whole sweep and its Coulomb friction is a constant (the small-signal
/// model of a sliding axis) instead of a pre-sliding spring at every reversal. The bias
/// reverses only at the start of a point that would otherwise end more than the angle budget
/// from the starting angle, and that point then settles for [`FRA_REVERSAL_SETTLE_S`] more
/// (the pre-sliding stroke of a reversal, docs/MODEL.md §9.2). A sample with
/// u at its limit (±10 V or the PWM level `us` of the controller file) or the coarse gyro at
/// the end of its range marks its point saturated.
#[derive(Debug, Clone)]
pub struct FraRun {
    rest: Rest,
    pid: Pid,
    fra: Fra,
    u_prev: f64,
    bias_rad_s: f64,
    bias_sign: f64,
    /// Angle travelled since the rest, from the fused rate, rad.
    angle_rad: f64,
    point: Option<usize>,
    angle_budget_rad: f64,
    reversals: u32,
    u_limit_volts: f64,
    u_saturated: bool,
}

/// The largest rate bias [`FraRun::with_rate_bias`] accepts, rad/s.
pub const FRA_MAX_BIAS_RAD_S: f64 = 0.5;
/// Extra settling of a point that starts with a bias reversal, s.
pub const FRA_REVERSAL_SETTLE_S: f64 = 0.6;

impl FraRun {
    pub fn new(
        gains: PidGains,
        cfg: PidConfig,
        fra: FraConfig,
        freqs_hz: &[f64],
    ) -> Result<Self, TuneError> {
        let pid = Pid::new(gains, cfg).map_err(|e| TuneError::Config(e.to_string()))?;
        let fra = Fra::with_frequencies(fra, freqs_hz).map_err(TuneError::Fra)?;
        let u_limit_volts = cfg.u_max_volts.min(cfg.us_volts).min(10.0);
        Ok(FraRun {
            rest: Rest::new(),
            pid,
            fra,
            u_prev: 0.0,
            bias_rad_s: 0.0,
            bias_sign: 1.0,
            angle_rad: 0.0,
            point: None,
            angle_budget_rad: f64::INFINITY,
            reversals: 0,
            u_limit_volts,
            u_saturated: false,
        })
    }

    /// Run the sweep with a rate reference of ±`bias_rad_s` (0 ≤ bias ≤
    /// [`FRA_MAX_BIAS_RAD_S`]), reversed when a point would end more than
    /// `angle_budget_rad` (> 0; `INFINITY`: never) from the starting angle.
    pub fn with_rate_bias(
        mut self,
        bias_rad_s: f64,
        angle_budget_rad: f64,
    ) -> Result<Self, TuneError> {
        if !(bias_rad_s.is_finite() && (0.0..=FRA_MAX_BIAS_RAD_S).contains(&bias_rad_s)) {
            return Err(TuneError::Config(format!(
                "FRA rate bias {bias_rad_s} rad/s must be within [0, {FRA_MAX_BIAS_RAD_S}]"
            )));
        }
        if angle_budget_rad.is_nan() || angle_budget_rad <= 0.0 {
            return Err(TuneError::Config(format!(
                "FRA angle budget {angle_budget_rad} rad must be > 0"
            )));
        }
        self.bias_rad_s = bias_rad_s;
        self.angle_budget_rad = angle_budget_rad;
        Ok(self)
    }

    /// How often the rate bias was reversed.
    pub fn reversals(&self) -> u32 {
        self.reversals
    }

    /// Measured points (G from the control signal to the gyro rate).
    pub fn results(&self) -> &[FraPoint] {
        self.fra.results()
    }

    /// The analyser (to re-unwrap the phase against a model, or take the points).
    pub fn analyser_mut(&mut self) -> &mut Fra {
        &mut self.fra
    }

    /// Test frequencies as planned, Hz.
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.fra.frequencies_hz().collect()
    }

    /// Plant time the sweep takes after the rest, s.
    pub fn sweep_s(&self) -> f64 {
        self.fra.total_ticks() as f64 * TS_S
    }
}

impl Experiment for FraRun {
    fn handle_sample(&mut self, tick: u16, s: &AxisSample) -> Result<Control, TuneError> {
        let Some(y) = self.rest.fuse(s)? else {
            return Ok(Control::Command { u_volts: 0.0 });
        };
        if self.fra.is_done() {
            return Ok(Control::Done);
        }
        if y.is_finite() {
            self.angle_rad += y * TS_S;
        }
        let idx = self.fra.point_index();
        if self.point != Some(idx) {
            let first = self.point.is_none();
            self.point = Some(idx);
            let travel = self.bias_rad_s * self.fra.current_point_ticks() as f64 * TS_S;
            let end = self.angle_rad + self.bias_sign * travel;
            if !first && self.bias_rad_s > 0.0 && end.abs() > self.angle_budget_rad {
                let back = self.angle_rad - self.bias_sign * travel;
                if back.abs() < end.abs() {
                    self.bias_sign = -self.bias_sign;
                    self.reversals += 1;
                    self.fra
                        .extend_settle((FRA_REVERSAL_SETTLE_S / TS_S).round() as u64);
                }
            }
        }
        let gyro_saturated = s.gyro_coarse_rad_s.abs() >= GYRO_SATURATED_RAD_S;
        let inj = self.fra.handle_sample_flagged(
            tick,
            y,
            self.u_prev,
            gyro_saturated || self.u_saturated,
        );
        let raw = self.pid.update(self.bias_sign * self.bias_rad_s, y) + inj;
        let u = raw.clamp(-10.0, 10.0);
        self.u_saturated = raw.abs() >= self.u_limit_volts;
        self.u_prev = u;
        Ok(Control::Command { u_volts: u })
    }

    fn phase_name(&self) -> &'static str {
        self.rest.phase("fra")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testplant::{TestPlant, TestPlantConfig};

    /// Close the loop on the test plant (azimuth numbers of docs/MODEL.md §2, L = 3/512 s,
    /// ±10 V input limit, 1e-3 rad/s gyro noise) until done, an error, or `max_s`.
    fn run_closed(
        k: f64,
        reference: f64,
        coulomb_volts: f64,
        max_s: f64,
    ) -> (Result<(), TuneError>, f64) {
        let mut plant = TestPlant::new(TestPlantConfig {
            input_limit_volts: 10.0,
            noise_std_rad_s: 1e-3,
            coulomb_volts,
            ..TestPlantConfig::azimuth()
        });
        let gains = PidGains {
            k,
            ti_s: 0.042,
            td_s: 0.0,
            n: PidGains::DEFAULT_N,
        };
        let cfg = PidConfig {
            us_volts: 10.0,
            anti_windup: true,
            ..PidConfig::default()
        };
        let mut exp =
            ClosedLoop::new(gains, cfg, Reference::Step(reference), max_s).expect("valid");
        let mut t = 0.0;
        while t < max_s + 1.0 {
            let m = plant.measure_rad_s();
            let s = AxisSample {
                gyro_fine_rad_s: m.clamp(-0.65, 0.65),
                gyro_coarse_rad_s: m.clamp(-2.6, 2.6),
                resolver_rad: plant.angle_rad().rem_euclid(std::f64::consts::TAU),
            };
            match exp.handle_sample(0, &s) {
                Ok(Control::Command { u_volts }) => plant.step(u_volts.clamp(-10.0, 10.0)),
                Ok(Control::Done) => return (Ok(()), t),
                Err(e) => return (Err(e), t),
            }
            t += TS_S;
        }
        (Ok(()), t)
    }

    #[test]
    fn a_negative_gain_is_aborted_as_a_runaway_within_a_quarter_second() {
        let (r, t) = run_closed(-64.0, 0.1, 0.0, 2.0);
        let msg = r.expect_err("runaway").to_string();
        assert!(msg.contains("runs away"), "{msg}");
        // After the rest phase, the error grows from 0.1 rad/s at ≈ α·10 V = 13.6 rad/s²:
        // the 0.2 s streak ends it (plus the rest).
        let after_rest = t - REST_S;
        assert!(
            (0.19..0.25).contains(&after_rest),
            "aborted {after_rest} s after the rest"
        );
    }

    #[test]
    fn sound_gains_large_steps_and_a_stuck_axis_are_not_runaways() {
        // The margin PI of the nominal azimuth axis (K 64, Ti 42 ms): 0.1 and 2.5 rad/s steps.
        for r in [0.1, -0.1, 2.5] {
            let (res, _) = run_closed(64.0, r, 0.0, 1.0);
            assert!(res.is_ok(), "r = {r}: {res:?}");
        }
        // A gain so small that 1 V of Coulomb friction holds the axis: the error stays at
        // the reference, it does not grow.
        let (res, _) = run_closed(0.5, 0.1, 1.0, 1.0);
        assert!(res.is_ok(), "{res:?}");
    }
}
