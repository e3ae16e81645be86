//! Relay feedback identification (thesis §3.3, §4.2; docs/MODEL.md §7.1).
//!
//! [`RelayEstimator`] estimates the oscillation's amplitude and frequency recursively from
//! the lag-1 and lag-2 autocorrelations (4.15)–(4.18). [`RelayExperiment`] runs the sampled
//! relay `u = −d·sgn(y)` (3.8) on the fused gyro rate with an amplitude ramp (§4.2.4):
//! each level is held until the estimates converge, `α̂ = K180·ω` (3.9, 3.13) is recorded,
//! and `d` is raised geometrically until α̂ falls by more than a threshold (the PWM
//! saturation level `us`, elevation ≈ 2 V) or `d_max` is reached.
//!
//! **Delay and f180.** A sampled relay switches up to one sample late; with the step delay
//! `D` of the loop the oscillation of an integrator-like plant has period `4·(D + δ̄)`, with
//! `δ̄` the mean lag between the (interpolated, (4.10)) zero crossing and the sample that
//! detects it. The loop's own effective delay is `L = D + Ts/2` (the D/A hold), so
//! `L̂ = L_osc − δ̄ + Ts/2` with `L_osc = (π − atan(ω_osc/β))/ω_osc`, and `ω180` solves
//! `atan(ω/β) + ω·L̂ = π`. This removes the 256/6 Hz vs 256/7 Hz ambiguity (§4.2.1).
//! `α̂ = K180,osc·√(ω_osc² + β²)` is measured at the oscillation itself; `k180` is reported
//! at the corrected ω180 (`α̂/√(ω180² + β²)`), the value the ZN rules (Table 5.1) expect.
//! (The automatic tune measures L with [`DelayProbe`] instead, after the ramp: the relay's
//! L̂ grows with d where the current slews, and is an extrapolation there.)
//!
//! **Angle hold** (`set_angle_hold(true)`): a relay on the rate alone lets the angle random-
//! walk (gyro offset error, friction asymmetry). With the hold on, the relay switches on
//! `y_b = y + k_φ·Δφ` (Δφ: unwrapped resolver angle since the start), the bias clamped to
//! ±¼ of the current amplitude estimate so the oscillation stays symmetric enough to
//! measure. A bias shifts the switching instants, so the duty cycle — the mean of u — turns
//! against the drift: an integral (angle) loop of bandwidth k_φ around the limit cycle. A
//! rate offset ε then leaves a bounded angle error ε/k_φ instead of ε·t.

use crate::correlator::{SineBins, SineReference};
use crate::events::EventQueue;
use crate::model::{FirstOrderDelay, SampledFotd};
use hal::{FS_HZ, TS_S};
use nalgebra::Complex;
use std::f64::consts::{FRAC_PI_2, PI};

/// Periods after which a level whose SNR is below `min_snr` is ended (it is recorded but
/// never used, so its estimates need not settle).
const UNRELIABLE_PERIODS: u32 = 6;

/// Relative uncertainty of the us estimate (see `finish`).
const US_TOLERANCE: f64 = 0.02;
/// Levels below `min_snr` still take part in the gain-drop test (§4.2.4) from this SNR on,
/// with the drop they must show widened by [`DROP_NOISE_ALLOWANCE`]/SNR: with gyro noise
/// ten times Table 2.1 no elevation level reaches `min_snr` (the PWM caps the oscillation
/// near 0.07 rad/s), yet the saturated level's gain is half the linear one. From SNR 2 (every
/// level that counts as an oscillation): in elevation the PWM also shrinks the saturated
/// levels' amplitude, and a population elevation at noise ×1.6 had its saturated levels at
/// SNR 2.7 and 3.7 (α̂ 0.24 and 0.16 of the best); from SNR 4 on its ramp ran to 10 V with us
/// "not reached", and its delay probe then ran deep in the saturation. At SNR 2 the allowance
/// is 0.85: only a gain that falls to 15 % counts.
const DROP_MIN_SNR: f64 = 2.0;
/// The α̂ scatter of a short level at SNR s is ≈ 1/s (measured: 9 % at SNR 8).
const DROP_NOISE_ALLOWANCE: f64 = 1.5;

/// Errors of the relay experiment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RelayError {
    #[error("no sustained oscillation at relay amplitude {d_volts} V (axis stuck or sensor dead?)")]
    NoOscillation { d_volts: f64 },
    #[error("relay estimates did not converge within {periods} periods at {d_volts} V")]
    NotConverged { d_volts: f64, periods: u32 },
    #[error("non-finite value in the relay experiment (sensor NaN or estimator domain)")]
    NonFinite,
    #[error("invalid relay amplitude limit {0} V (must be finite and > 0)")]
    InvalidAmplitude(f64),
    #[error("invalid relay configuration: {0}")]
    InvalidConfig(&'static str),
}

/// Recursive amplitude/frequency estimator of a sinusoid in white noise, (4.15)–(4.18).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RelayEstimator {
    y1: Option<f64>,
    y2: Option<f64>,
    c0: u64,
    c1: u64,
    c2: u64,
    mean: f64,
    r1: f64,
    r2: f64,
}

impl RelayEstimator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Forget everything (new relay level).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Forget the lag memory only (a tick gap): the running means are kept.
    pub fn break_lags(&mut self) {
        self.y1 = None;
        self.y2 = None;
    }

    /// Add one sample.
    pub fn handle_sample(&mut self, y: f64) {
        // (4.18): r̂(k)_n = (1 − 1/(N−k))·r̂(k)_{n−1} + y(n)·y(n−k)/(N−k)
        self.c0 += 1;
        self.mean += (y - self.mean) / self.c0 as f64;
        if let Some(y1) = self.y1 {
            self.c1 += 1;
            self.r1 += (y * y1 - self.r1) / self.c1 as f64;
        }
        if let Some(y2) = self.y2 {
            self.c2 += 1;
            self.r2 += (y * y2 - self.r2) / self.c2 as f64;
        }
        self.y2 = self.y1;
        self.y1 = Some(y);
    }

    /// Lag-1 and lag-2 autocorrelation estimates (4.17) of the signal about its running
    /// mean. (4.11) assumes a zero-mean signal; a relay limit cycle of an integrator-like
    /// plant carries a slowly decaying offset after every amplitude change, and m² added to
    /// r1 and r2 would inflate A (up to +5 % per level on the test plant without this).
    pub fn correlations(&self) -> (f64, f64) {
        let m2 = self.mean * self.mean;
        (self.r1 - m2, self.r2 - m2)
    }

    /// Amplitude, `A = sqrt(sqrt(r2² + 8·r1²) − r2)` (4.15); 0 before two lags exist.
    pub fn amplitude(&self) -> f64 {
        // (4.15)
        if self.c2 == 0 {
            return 0.0;
        }
        let (r1, r2) = self.correlations();
        let a2 = (r2 * r2 + 8.0 * r1 * r1).sqrt() - r2;
        a2.max(0.0).sqrt()
    }

    /// Frequency, `f = fs/(2π)·acos(2·r1/A²)` (4.16). `None` outside the acos domain
    /// (|2r1/A²| > 1 happens when r2 > |r1|, i.e. no oscillation near fs/4 or below) or
    /// before any estimate.
    pub fn frequency_hz(&self) -> Option<f64> {
        // (4.16)
        let a = self.amplitude();
        if a <= 0.0 {
            return None;
        }
        let c = 2.0 * self.correlations().0 / (a * a);
        if !c.is_finite() || c.abs() > 1.0 + 1e-12 {
            return None;
        }
        Some(FS_HZ / (2.0 * PI) * c.clamp(-1.0, 1.0).acos())
    }
}

/// Configuration of the relay experiment. All amplitudes in volts of u.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelayConfig {
    /// First relay amplitude.
    pub d_start_volts: f64,
    /// Geometric factor between levels (> 1).
    pub d_factor: f64,
    /// Largest relay amplitude (D/A range by default).
    pub d_max_volts: f64,
    /// A level whose α̂ (∝ A·f/d) is this fraction below the best level found so far marks
    /// the PWM saturation.
    pub drop_fraction: f64,
    /// Gyro offset subtracted from the rate, rad/s.
    pub offset_rad_s: f64,
    /// β used to map the oscillation to α̂, L̂ and ω180 (0 until RLS supplies it).
    pub beta_rad_s: f64,
    /// Periods skipped after each level change before estimating.
    pub settle_periods: u32,
    /// Least periods averaged per level.
    pub min_periods: u32,
    /// Most periods per level before giving up.
    pub max_periods: u32,
    /// Relative change of A and of the period between two periods counted as converged.
    pub tol: f64,
    /// No accepted zero crossing for this many ticks: no oscillation.
    pub no_oscillation_ticks: u32,
    /// Amplitudes below this are noise, not an oscillation, rad/s.
    pub min_amplitude_rad_s: f64,
    /// Gain k_φ of the angle hold, 1/s.
    pub angle_hold_gain_per_s: f64,
    /// White-noise variance of the rate at rest (from [`crate::fusion`]), (rad/s)²; 0: none.
    pub noise_var: f64,
    /// Levels with a signal-to-noise ratio A²/(2σ²) below this are recorded but neither
    /// used as the gain reference nor for the result (low SNR biases α̂ by several percent:
    /// +9 % at SNR 8 on the azimuth test plant).
    pub min_snr: f64,
}

impl Default for RelayConfig {
    fn default() -> Self {
        RelayConfig {
            d_start_volts: 0.5,
            d_factor: 1.6,
            d_max_volts: 10.0,
            drop_fraction: 0.10,
            offset_rad_s: 0.0,
            beta_rad_s: 0.0,
            settle_periods: 3,
            min_periods: 8,
            max_periods: 80,
            tol: 0.005,
            no_oscillation_ticks: 512,
            min_amplitude_rad_s: 2e-4,
            angle_hold_gain_per_s: 1.0,
            noise_var: 0.0,
            min_snr: 100.0,
        }
    }
}

/// The result of one relay level.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RelayLevel {
    pub d_volts: f64,
    /// Oscillation amplitude (4.15), rad/s.
    pub amplitude_rad_s: f64,
    /// Oscillation frequency from the interpolated zero crossings (4.10), Hz.
    pub f_osc_hz: f64,
    /// Oscillation frequency from the correlations (4.16), Hz (NaN if out of domain).
    pub f_corr_hz: f64,
    /// π·A/(4d) at the oscillation frequency (3.9).
    pub k180_osc: f64,
    /// α̂ of this level, `K180,osc·ω_osc` (β = 0) (3.13).
    pub alpha_hat: f64,
    /// Mean lag between the interpolated crossing and the detecting sample, s.
    pub detect_lag_s: f64,
    pub periods: u32,
    pub ticks: u32,
    /// Signal-to-noise ratio A²/(2σ²) (infinite without a noise variance).
    pub snr: f64,
    /// SNR ≥ min_snr: used for the gain reference and the result.
    pub reliable: bool,
    /// Effective delay L̂ from this level alone (β = config β), s.
    pub delay_s: f64,
    /// Part of the result (reliable, and within the linear range).
    pub used: bool,
}

/// The relay experiment's result.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RelayResult {
    /// Ultimate gain at the corrected −180° frequency.
    pub k180: f64,
    pub f180_hz: f64,
    pub w180_rad_s: f64,
    /// α̂ (3.13), (rad/s²)/V.
    pub alpha_hat: f64,
    /// Estimated effective loop delay L, s.
    pub delay_s: f64,
    /// Control level at which the PWM saturates (d_max if not reached), V.
    pub us_volts: f64,
    pub us_found: bool,
    /// Bounds on us from the ramp itself, V: a level whose gain held has
    /// us ≥ (1 − drop fraction)·d, the level whose gain fell has us < d (for a clamp the
    /// oscillation is that of d = us); without a drop, [(1 − drop fraction)·d_max, ∞).
    /// `None` until the ramp ends.
    pub us_bounds_volts: Option<[f64; 2]>,
    /// Every level run, in order.
    pub levels: Vec<RelayLevel>,
    /// Amplitude of the level the result comes from, rad/s.
    pub amplitude_rad_s: f64,
    /// Relay amplitude of that level, V.
    pub d_volts: f64,
    pub periods: u32,
    pub converged: bool,
    /// β used for the mapping, 1/s.
    pub beta_rad_s: f64,
    /// ω_osc and δ̄ of the largest level used.
    pub w_osc_rad_s: f64,
    pub detect_lag_s: f64,
    /// Growth of the effective delay with relay amplitude, s/V (see `from_levels`).
    pub delay_slope_s_per_volt: f64,
}

impl RelayResult {
    /// The result of a single level (see [`from_levels`](Self::from_levels)).
    pub fn from_level(level: &RelayLevel, beta_rad_s: f64) -> RelayResult {
        let one = [RelayLevel {
            used: true,
            ..*level
        }];
        Self::from_levels(&one, beta_rad_s).unwrap_or_else(|| unreachable!("one used level"))
    }

    /// Combine the levels marked `used` (the reliable levels of the linear range) for a
    /// given β (β ≤ 0: integrator). `None` if no level is marked.
    ///
    /// α̂ is the mean of the levels' `K180,osc·√(ω_osc² + β²)` (3.13). The delay is the
    /// intercept at d → 0 of a least-squares line through the levels' L̂(d) (slope ≥ 0; one
    /// level: its own L̂): the current loop is slew-rate limited by the PWM voltage (thesis
    /// Fig. 4.10), so the torque of a relay step of 2d ramps instead of stepping and the
    /// effective delay grows linearly with d. On the noise-free emulator: azimuth 3.06
    /// samples at 0.5 V to 3.98 at 10 V (slope ≈ 0.1 sample/V, intercept 3.01); elevation
    /// 3.23 at 0.5 V, 3.55 at 1.28 V (intercept 3.03). The small-amplitude limit is the delay
    /// of the linear loop. (Pure Coulomb friction, −u_f·sgn ω, acts the other way — a
    /// second relay in phase with the rate that shortens the apparent delay, 2.26 instead of
    /// 3 samples with u_f = 1 V on the test plant — but the thesis found friction nearly
    /// absent from small relay oscillations (§3.1), which the emulator reproduces.)
    pub fn from_levels(levels: &[RelayLevel], beta_rad_s: f64) -> Option<RelayResult> {
        let beta = if beta_rad_s.is_finite() {
            beta_rad_s.max(0.0)
        } else {
            0.0
        };
        let mut pts = [(0.0, 0.0); 64];
        let (mut n, mut sa) = (0usize, 0.0);
        let mut top: Option<&RelayLevel> = None;
        for l in levels.iter().filter(|l| l.used).take(pts.len()) {
            let (alpha, delay) = level_map(l, beta);
            pts[n] = (l.d_volts, delay);
            n += 1;
            sa += alpha;
            if top.is_none_or(|t| l.d_volts > t.d_volts) {
                top = Some(l);
            }
        }
        let top = top?;
        let alpha_hat = sa / n as f64;
        let (delay_fit, slope) = fit_delay(&pts[..n]);
        let delay_s = delay_fit.max(TS_S / 2.0);
        let w180 = solve_w180(beta, delay_s);
        Some(RelayResult {
            k180: alpha_hat / (w180 * w180 + beta * beta).sqrt(),
            f180_hz: w180 / (2.0 * PI),
            w180_rad_s: w180,
            alpha_hat,
            delay_s,
            us_volts: 0.0,
            us_found: false,
            us_bounds_volts: None,
            levels: Vec::new(),
            amplitude_rad_s: top.amplitude_rad_s,
            d_volts: top.d_volts,
            periods: top.periods,
            converged: true,
            beta_rad_s: beta,
            w_osc_rad_s: 2.0 * PI * top.f_osc_hz,
            detect_lag_s: top.detect_lag_s,
            delay_slope_s_per_volt: slope,
        })
    }

    /// The same result remapped with a β from RLS (keeps levels and us).
    pub fn with_beta(&self, beta_rad_s: f64) -> RelayResult {
        match Self::from_levels(&self.levels, beta_rad_s) {
            Some(r) => RelayResult {
                us_volts: self.us_volts,
                us_found: self.us_found,
                us_bounds_volts: self.us_bounds_volts,
                levels: self.levels.clone(),
                converged: self.converged,
                ..r
            },
            None => self.clone(),
        }
    }
}

/// Least squares `L(d) = c0 + a·d` with a ≥ 0 (see `from_levels`); returns (c0, a).
/// One point (or equal amplitudes): the mean, a = 0.
fn fit_delay(pts: &[(f64, f64)]) -> (f64, f64) {
    let n = pts.len().max(1) as f64;
    let md = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let ml = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sdd: f64 = pts.iter().map(|p| (p.0 - md).powi(2)).sum();
    let sdl: f64 = pts.iter().map(|p| (p.0 - md) * (p.1 - ml)).sum();
    let a = if pts.len() >= 2 && sdd > 1e-12 {
        (sdl / sdd).max(0.0)
    } else {
        0.0
    };
    (ml - a * md, a)
}

/// One level's (α̂, L̂) for a given β: `α̂ = K180,osc·√(ω_osc² + β²)`,
/// `L̂ = (π − atan(ω_osc/β))/ω_osc − δ̄ + Ts/2` (module docs).
fn level_map(level: &RelayLevel, beta: f64) -> (f64, f64) {
    let w_osc = 2.0 * PI * level.f_osc_hz;
    let alpha = level.k180_osc * (w_osc * w_osc + beta * beta).sqrt();
    let phase_lag = if beta > 0.0 {
        (w_osc / beta).atan()
    } else {
        FRAC_PI_2
    };
    let l_osc = (PI - phase_lag) / w_osc;
    (alpha, l_osc - level.detect_lag_s + TS_S / 2.0)
}

/// The continuous −180° frequency of α/(s+β)·e^{−sL}: `atan(ω/β) + ω·L = π`.
pub fn solve_w180(beta_rad_s: f64, delay_s: f64) -> f64 {
    if beta_rad_s <= 0.0 {
        return FRAC_PI_2 / delay_s;
    }
    // f(ω) increases from −π (ω→0) to > 0 at ω = π/L: bisection.
    let (mut lo, mut hi) = (0.0, PI / delay_s);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if (mid / beta_rad_s).atan() + mid * delay_s > PI {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Events of the relay experiment.
#[derive(Debug, Clone, PartialEq)]
pub enum RelayEvent {
    LevelDone(RelayLevel),
    /// The ramp finished; [`RelayExperiment::result`] holds the result.
    Converged,
    Failed(RelayError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Running,
    Done,
    Failed,
}

/// The sampled relay with amplitude ramp, one sample per tick.
#[derive(Debug, Clone)]
pub struct RelayExperiment {
    cfg: RelayConfig,
    d_max: f64,
    d: f64,
    est: RelayEstimator,
    // zero-crossing tracking (on the relay input y_b)
    k: u64,
    y_prev: Option<f64>,
    last_cross_dir: i8,
    last_cross_t: f64,
    last_up_t: Option<f64>,
    // per level
    level_start_k: u64,
    up_crossings: u32,
    accumulating: bool,
    period_sum: f64,
    period_n: u32,
    lag_sum: f64,
    lag_n: u32,
    last_check: Option<(f64, f64)>,
    stable: u32,
    // angle hold
    hold: bool,
    phi0: Option<f64>,
    phi_prev: f64,
    dphi: f64,
    amp_ref: f64,
    // ramp
    levels: Vec<RelayLevel>,
    best_alpha: f64,
    /// The highest α̂ of any level with SNR ≥ [`DROP_MIN_SNR`], and that level's SNR.
    best_any: Option<(f64, f64)>,
    last_tick: Option<u16>,
    phase: Phase,
    result: Option<RelayResult>,
    events: EventQueue<RelayEvent>,
}

impl RelayExperiment {
    pub fn new(cfg: RelayConfig) -> Result<Self, RelayError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(cfg.d_start_volts) || !pos(cfg.d_max_volts) || cfg.d_start_volts > cfg.d_max_volts {
            return Err(RelayError::InvalidConfig("need 0 < d_start ≤ d_max"));
        }
        if !(cfg.d_factor.is_finite() && cfg.d_factor > 1.0) {
            return Err(RelayError::InvalidConfig("d_factor must be > 1"));
        }
        let drop_ok = pos(cfg.drop_fraction) && cfg.drop_fraction < 1.0;
        if !drop_ok || !pos(cfg.tol) {
            return Err(RelayError::InvalidConfig(
                "drop_fraction in (0,1) and tol > 0",
            ));
        }
        if cfg.min_periods == 0 || cfg.max_periods < cfg.min_periods {
            return Err(RelayError::InvalidConfig(
                "need 0 < min_periods ≤ max_periods",
            ));
        }
        let n_levels = ((cfg.d_max_volts / cfg.d_start_volts).ln() / cfg.d_factor.ln()).ceil();
        let cap = (n_levels.max(0.0) as usize).min(64) + 2;
        Ok(RelayExperiment {
            cfg,
            d_max: cfg.d_max_volts,
            d: cfg.d_start_volts,
            est: RelayEstimator::new(),
            k: 0,
            y_prev: None,
            last_cross_dir: 0,
            last_cross_t: f64::NEG_INFINITY,
            last_up_t: None,
            level_start_k: 0,
            up_crossings: 0,
            accumulating: false,
            period_sum: 0.0,
            period_n: 0,
            lag_sum: 0.0,
            lag_n: 0,
            last_check: None,
            stable: 0,
            hold: false,
            phi0: None,
            phi_prev: 0.0,
            dphi: 0.0,
            amp_ref: 0.0,
            levels: Vec::with_capacity(cap),
            best_alpha: 0.0,
            best_any: None,
            last_tick: None,
            phase: Phase::Running,
            result: None,
            events: EventQueue::new(),
        })
    }

    /// Bias the relay on the angle since the start (see the module docs).
    pub fn set_angle_hold(&mut self, on: bool) {
        self.hold = on;
    }

    /// Limit the relay amplitude from now on (e.g. elevation soft limits). A lower limit than
    /// the current level restarts that level at the limit, and it becomes the last level.
    pub fn set_max_amplitude(&mut self, d_volts: f64) {
        if !(d_volts.is_finite() && d_volts > 0.0) {
            self.fail(RelayError::InvalidAmplitude(d_volts));
            return;
        }
        self.d_max = self.d_max.min(d_volts);
        if self.d > self.d_max {
            self.d = self.d_max;
            self.start_level();
        }
    }

    /// The relay amplitude now in use, V.
    pub fn amplitude_volts(&self) -> f64 {
        self.d
    }

    /// The current level's (A rad/s, f Hz) estimates (4.15)–(4.16), for traces (0 if none).
    pub fn estimates(&self) -> (f64, f64) {
        (self.est.amplitude(), self.est.frequency_hz().unwrap_or(0.0))
    }

    pub fn poll_event(&mut self) -> Option<RelayEvent> {
        self.events.pop()
    }

    pub fn is_done(&self) -> bool {
        self.phase != Phase::Running
    }

    /// The result once [`RelayEvent::Converged`] has been emitted.
    pub fn result(&self) -> Option<&RelayResult> {
        self.result.as_ref()
    }

    /// The levels completed so far.
    pub fn levels(&self) -> &[RelayLevel] {
        &self.levels
    }

    /// Feed the fused gyro rate and resolver angle of `tick`; returns the command, V.
    pub fn handle_sample(&mut self, tick: u16, rate_rad_s: f64, angle_rad: f64) -> f64 {
        // (3.8) u = −d·sgn(y_b), zero crossings (4.10), estimator (4.15)–(4.18)
        if self.phase != Phase::Running {
            return 0.0;
        }
        if !rate_rad_s.is_finite() || (self.hold && !angle_rad.is_finite()) {
            self.fail(RelayError::NonFinite);
            return 0.0;
        }
        if self.last_tick.is_some_and(|t| tick != t.wrapping_add(1)) {
            self.est.break_lags();
            self.y_prev = None;
        }
        self.last_tick = Some(tick);
        let y = rate_rad_s - self.cfg.offset_rad_s + self.angle_bias(angle_rad);
        self.k += 1;
        let k = self.k as f64;
        if let Some(yp) = self.y_prev {
            let up = yp < 0.0 && y >= 0.0;
            let down = yp >= 0.0 && y < 0.0;
            if up || down {
                // (4.10): the crossing lies |y(n−1)|/|y(n) − y(n−1)| samples after n−1
                let frac = yp.abs() / (y - yp).abs();
                let t_c = k - 1.0 + frac;
                self.on_crossing(if up { 1 } else { -1 }, t_c, 1.0 - frac);
            }
        }
        self.y_prev = Some(y);
        if self.accumulating {
            self.est.handle_sample(y);
        }
        if self.phase == Phase::Running
            && k - self.last_cross_t.max(self.level_start_k as f64)
                > self.cfg.no_oscillation_ticks as f64
        {
            self.no_oscillation();
        }
        if self.phase != Phase::Running {
            return 0.0;
        }
        if y >= 0.0 { -self.d } else { self.d }
    }

    fn angle_bias(&mut self, angle_rad: f64) -> f64 {
        if !self.hold {
            return 0.0;
        }
        match self.phi0 {
            None => {
                self.phi0 = Some(angle_rad);
                self.phi_prev = angle_rad;
            }
            Some(_) => {
                let mut step = angle_rad - self.phi_prev;
                step -= (step / (2.0 * PI)).round() * 2.0 * PI;
                self.dphi += step;
                self.phi_prev = angle_rad;
            }
        }
        let a = self.est.amplitude().max(self.amp_ref);
        let lim = 0.25 * a;
        (self.cfg.angle_hold_gain_per_s * self.dphi).clamp(-lim, lim)
    }

    fn on_crossing(&mut self, dir: i8, t_c: f64, lag: f64) {
        let half = if self.period_n > 0 {
            0.5 * self.period_sum / self.period_n as f64
        } else {
            4.0
        };
        let min_gap = (0.3 * half).max(2.0);
        if dir == self.last_cross_dir || t_c - self.last_cross_t < min_gap {
            return; // noise chatter around a crossing
        }
        self.last_cross_dir = dir;
        self.last_cross_t = t_c;
        if self.accumulating {
            self.lag_sum += lag;
            self.lag_n += 1;
        }
        if dir < 0 {
            return;
        }
        if let (true, Some(t0)) = (self.accumulating, self.last_up_t) {
            self.period_sum += t_c - t0;
            self.period_n += 1;
        }
        self.last_up_t = Some(t_c);
        self.up_crossings += 1;
        if !self.accumulating {
            if self.up_crossings >= self.cfg.settle_periods {
                self.accumulating = true;
                self.est.reset();
            }
            return;
        }
        self.check_level();
    }

    fn check_level(&mut self) {
        if self.period_n == 0 {
            return;
        }
        let a = self.est.amplitude();
        let t = self.period_sum / self.period_n as f64;
        let small = match self.last_check {
            Some((a0, t0)) => {
                (a - a0).abs() <= self.cfg.tol * a && (t - t0).abs() <= self.cfg.tol * t
            }
            None => false,
        };
        self.last_check = Some((a, t));
        self.stable = if small { self.stable + 1 } else { 0 };
        let snr = if self.cfg.noise_var > 0.0 {
            a * a / (2.0 * self.cfg.noise_var)
        } else {
            f64::INFINITY
        };
        let fast_skip = snr < self.cfg.min_snr && self.period_n >= UNRELIABLE_PERIODS;
        // A level whose gain has already fallen by twice the drop threshold is the PWM
        // saturation beyond doubt (elevation at 4 V: α̂ half the linear value): no need to
        // average it further (us carries the ≈ 2 % of a level's α̂ anyway).
        let alpha_now = PI * a / (4.0 * self.d) * FS_HZ / t * 2.0 * PI;
        let clear_drop = self.best_alpha > 0.0
            && self.period_n >= UNRELIABLE_PERIODS
            && snr >= self.cfg.min_snr
            && alpha_now < (1.0 - 2.0 * self.cfg.drop_fraction) * self.best_alpha;
        // Past 1.5·min_periods the running means have settled to well within the 0.5 %
        // stability test's scatter (the test restarts on every noisy period): stop there.
        let enough = self.period_n >= self.cfg.min_periods
            && (self.stable >= 2 || 2 * self.period_n >= 3 * self.cfg.min_periods);
        if enough || fast_skip || clear_drop {
            // A level below min_snr is recorded (unreliable) but never used for the gain
            // reference or the result: no need to wait for its estimates to settle.
            self.level_done(a, t);
        } else if self.period_n >= self.cfg.max_periods {
            let snr = if self.cfg.noise_var > 0.0 {
                a * a / (2.0 * self.cfg.noise_var)
            } else {
                f64::INFINITY
            };
            if snr < self.cfg.min_snr || a < self.cfg.min_amplitude_rad_s {
                // noise crossings of an axis that does not move (yet): raise d
                self.no_oscillation();
            } else {
                self.fail(RelayError::NotConverged {
                    d_volts: self.d,
                    periods: self.period_n,
                });
            }
        }
    }

    /// No oscillation at this level (e.g. held by static friction): try the next level.
    fn no_oscillation(&mut self) {
        if self.d >= self.d_max {
            self.finish_or_fail();
            return;
        }
        tracing::debug!(d = self.d, "no oscillation at this relay level; raising d");
        self.next_level();
    }

    fn next_level(&mut self) {
        self.d = (self.d * self.cfg.d_factor).min(self.d_max);
        self.start_level();
    }

    /// The ramp ended at d_max: a result if any level oscillated, else NoOscillation.
    fn finish_or_fail(&mut self) {
        if self.levels.is_empty() {
            self.fail(RelayError::NoOscillation { d_volts: self.d });
        } else {
            self.finish(self.d_max, false);
        }
    }

    fn level_done(&mut self, a: f64, period_samples: f64) {
        let snr = if self.cfg.noise_var > 0.0 {
            a * a / (2.0 * self.cfg.noise_var)
        } else {
            f64::INFINITY
        };
        if a < self.cfg.min_amplitude_rad_s || snr < 2.0 {
            self.no_oscillation();
            return;
        }
        let f_osc = FS_HZ / period_samples;
        let k180_osc = PI * a / (4.0 * self.d);
        let level = RelayLevel {
            d_volts: self.d,
            amplitude_rad_s: a,
            f_osc_hz: f_osc,
            f_corr_hz: self.est.frequency_hz().unwrap_or(f64::NAN),
            k180_osc,
            alpha_hat: k180_osc * 2.0 * PI * f_osc,
            detect_lag_s: self.lag_sum / self.lag_n.max(1) as f64 * TS_S,
            periods: self.period_n,
            ticks: (self.k - self.level_start_k) as u32,
            snr,
            reliable: snr >= self.cfg.min_snr,
            delay_s: 0.0,
            used: false,
        };
        let level = RelayLevel {
            delay_s: level_map(&level, self.cfg.beta_rad_s).1,
            ..level
        };
        if !(level.alpha_hat.is_finite() && level.detect_lag_s.is_finite()) {
            self.fail(RelayError::NonFinite);
            return;
        }
        tracing::debug!(
            d = level.d_volts,
            a = level.amplitude_rad_s,
            f = level.f_osc_hz,
            alpha = level.alpha_hat,
            snr = level.snr,
            reliable = level.reliable,
            "relay level done"
        );
        if self.levels.len() < self.levels.capacity() {
            self.levels.push(level);
        }
        self.events.push(RelayEvent::LevelDone(level));
        // §4.2.4: a gain drop marks the PWM saturation; for u_eff = clamp(u, ±us) the
        // oscillation is that of d = us, so us ≈ d·α̂(d)/α̂_linear.
        if level.reliable {
            if self.best_alpha > 0.0
                && level.alpha_hat < (1.0 - self.cfg.drop_fraction) * self.best_alpha
            {
                let us = self.d * level.alpha_hat / self.best_alpha;
                self.finish(us, true);
                return;
            }
            self.best_alpha = self.best_alpha.max(level.alpha_hat);
        }
        if level.snr >= DROP_MIN_SNR {
            if let Some((best, best_snr)) = self.best_any {
                let allowance = if level.reliable && best_snr >= self.cfg.min_snr {
                    self.cfg.drop_fraction
                } else {
                    self.cfg.drop_fraction + DROP_NOISE_ALLOWANCE / level.snr.min(best_snr)
                };
                if level.alpha_hat < (1.0 - allowance.min(0.9)) * best {
                    let us = self.d * level.alpha_hat / best;
                    self.finish(us, true);
                    return;
                }
            }
            if self.best_any.is_none_or(|(b, _)| level.alpha_hat > b) {
                self.best_any = Some((level.alpha_hat, level.snr));
            }
        }
        // The last step of the ramp is clipped at d_max; a clipped step (10 V after 5.7 V or
        // 8 V) is less than a full ramp step, adds little and costs ≈ 0.35 s of plant time.
        let next = (self.d * self.cfg.d_factor).min(self.d_max);
        if self.d >= self.d_max
            || (level.reliable && next < self.d * self.cfg.d_factor * (1.0 - 1e-9))
        {
            self.finish(self.d_max, false);
            return;
        }
        self.amp_ref = a * self.cfg.d_factor;
        self.next_level();
    }

    fn start_level(&mut self) {
        self.est.reset();
        self.level_start_k = self.k;
        self.up_crossings = 0;
        self.accumulating = false;
        self.period_sum = 0.0;
        self.period_n = 0;
        self.lag_sum = 0.0;
        self.lag_n = 0;
        self.last_check = None;
        self.stable = 0;
        self.last_up_t = None;
    }

    fn finish(&mut self, us_volts: f64, us_found: bool) {
        // Every reliable level of the linear range (below the drop and us, gain within
        // drop_fraction of the best); without one, the level with the highest SNR.
        let n_lin = if us_found {
            self.levels.len().saturating_sub(1)
        } else {
            self.levels.len()
        };
        // Linear range also means a gain within drop_fraction of the best (levels held back
        // by friction at small d, or saturating, are left out).
        let floor = (1.0 - self.cfg.drop_fraction) * self.best_alpha;
        let mut any = false;
        // us = d·α̂/α̂_best carries the ≈ 2 % uncertainty of a level's α̂; a level within
        // that of us is still linear. (Elevation: us came out 1.9997 V for the 2 V level,
        // which the delay fit needs — the current-slew delay grows ≈ 0.45 samples/V there,
        // so the 1 V level alone puts L̂ 0.4 samples long.)
        let us_lin = us_volts * (1.0 + US_TOLERANCE);
        for l in &mut self.levels[..n_lin] {
            l.used = l.reliable && (!us_found || l.d_volts <= us_lin) && l.alpha_hat >= floor;
            any |= l.used;
        }
        if !any
            && let Some(best) = self
                .levels
                .iter_mut()
                .max_by(|a, b| a.snr.total_cmp(&b.snr))
        {
            best.used = true;
        }
        let Some(mut r) = RelayResult::from_levels(&self.levels, self.cfg.beta_rad_s) else {
            self.fail(RelayError::NoOscillation { d_volts: self.d });
            return;
        };
        r.us_volts = us_volts;
        r.us_found = us_found;
        r.us_bounds_volts = Some(self.us_bounds(us_volts, us_found));
        r.levels = std::mem::take(&mut self.levels);
        self.result = Some(r);
        self.phase = Phase::Done;
        self.events.push(RelayEvent::Converged);
    }

    /// The bracket of us the ramp measured (`RelayResult::us_bounds_volts`), widened to
    /// hold the point estimate `us_volts`. With a drop, the last level is the one that fell
    /// and the one before it held; the held level's allowance is the drop fraction (plus
    /// the noise allowance of a level below the SNR floor).
    fn us_bounds(&self, us_volts: f64, us_found: bool) -> [f64; 2] {
        let held = |l: &RelayLevel| {
            let allowance = if l.reliable {
                self.cfg.drop_fraction
            } else {
                self.cfg.drop_fraction + DROP_NOISE_ALLOWANCE / l.snr.max(1e-9)
            };
            (1.0 - allowance.min(0.9)) * l.d_volts
        };
        if us_found {
            let n = self.levels.len();
            let hi = self.levels.last().map_or(self.d, |l| l.d_volts);
            let lo = n
                .checked_sub(2)
                .and_then(|i| self.levels.get(i))
                .map_or(0.0, held);
            [lo.min(us_volts), hi.max(us_volts)]
        } else {
            let lo = self.levels.iter().map(held).fold(0.0, f64::max);
            [lo.min(us_volts), f64::INFINITY]
        }
    }

    fn fail(&mut self, e: RelayError) {
        if self.phase == Phase::Running {
            tracing::warn!(error = %e, "relay experiment failed");
            self.phase = Phase::Failed;
            self.events.push(RelayEvent::Failed(e));
        }
    }
}

/// Configuration of the [`DelayProbe`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeConfig {
    /// Amplitude of the sine added to the command, V.
    pub amplitude_volts: f64,
    /// Its period, whole samples (≥ 4; see [`probe_period_for`]).
    pub period_samples: u32,
    /// Gain of the rate-hold P controller around it, V/(rad/s).
    pub gain_v_per_rad_s: f64,
    /// Command limit, V.
    pub u_limit_volts: f64,
    /// Gyro offset subtracted from the rate, rad/s.
    pub offset_rad_s: f64,
    /// Periods skipped after the start (the P loop takes over from the relay).
    pub settle_periods: u32,
    /// Periods correlated.
    pub periods: u32,
}

/// The probe period for an expected −180° frequency: the nearest whole number of samples
/// within [6, 32] (16–85 Hz).
pub fn probe_period_for(f180_hz: f64) -> u32 {
    if f180_hz.is_finite() && f180_hz > 0.0 {
        (FS_HZ / f180_hz).round().clamp(6.0, 32.0) as u32
    } else {
        12
    }
}

/// The loop delay from the phase of a small sine near f180, with the axis held at rest by a
/// P controller on the rate: the frequency response analyser of thesis §4.1 ((4.1)–(4.8))
/// at one frequency, run right after the relay ramp.
///
/// Why not the relay's own L̂: in elevation the current slews at every relay switch
/// (PWM-limited, Fig. 4.10), so the relay's apparent delay grows ≈ 0.4–0.5 samples per volt,
/// and at the small levels where the slew is small the gyro noise dithers the relay and
/// shortens the apparent delay (−0.13 samples at 0.5 V, −0.05 at 0.7 V on the elevation
/// emulator, mean of ten seeds); extrapolating L̂(d) to d → 0 from the levels below the PWM
/// limit amplifies both (L̂ 0.05–0.15 samples short, f180 up to +4 %). A sine does not
/// switch: its phase is the plant's own, `arg G(e^{jωTs}) = −atan(ω/β) − ω·L` for
/// α/(s+β)·e^{−sL} behind the D/A hold (exact for the ZOH-sampled integrator with a whole or
/// half-sample step delay, see the unit test), including the loop's fast dynamics — the
/// electrical pole of (2.18) adds 0.018 samples in azimuth and 0.081 in elevation at
/// 42.7 Hz: the effective delay the thesis means (§3.2). The amplitude must stay small:
/// each step of the D/A staircase (a·2 sin(π/P) per sample) slews the current loop too; on
/// the noise-free, frictionless emulator the azimuth probe reads 3.020 samples at 0.5 V,
/// 3.038 at 1 V, 3.065 at 2 V, 3.132 at 4 V (true 3 + 0.018). The tune uses
/// 0.25·min(us, 6 V): 0.5 V in elevation, 1.5 V in azimuth. At rest the motion
/// (≈ 3·10⁻⁵ rad) stays deep inside the friction's pre-sliding range, like the relay's
/// small oscillation (§3.1): the bristle damping leads by ≈ 0.04 samples.
///
/// Both rate and command are differenced (Δy, Δu: the same factor 1 − z⁻¹, so the ratio is
/// unchanged; it removes the slow drift of the rate from the bin), and G is the ratio of the
/// bins summed over whole periods, ΣY_p / ΣU_p ([`crate::correlator`], the FRA's correlator):
/// over whole periods every other harmonic of the probe cancels. The command includes the P controller's reaction, so the ratio is the
/// plant's, open loop. Summing the bins — correlating both with the periodic reference
/// rather than y with u — is what makes it unbiased in closed loop: with U = (A − K·N)/(1 + KG)
/// and Y = G·U + N, the cross-spectrum ΣY_p·conj(U_p)/Σ|U_p|² carries the noise's own power
/// −conj(K/(1+KG))·E|N|²/E|U|² as a bias (real at f180, so |G| read high, +5.5 % median on
/// the elevation population at gyro noise ×7–10), while in ΣY/ΣU the noise averages out
/// against the reference, which adds up coherently.
///
/// **The low sine** ([`with_low_component`](Self::with_low_component)): a second sine at a
/// third (or half) of the probe's frequency, correlated over the same window, reads the
/// plant where the friction's spring at rest lifts the gain nine (four) times as much as at
/// f180 — the spring the probe's α is corrected for, measured in the same window at no
/// cost in plant time (docs/ROBUSTNESS.md). The window and its batches are whole low
/// periods, so each sine cancels in the other's bins. On low-friction elevations, whose
/// probe alone slipped the bristles in part of each period and read L 1.6–2.2 samples
/// short, the low sine slides the axis through the friction at its peaks and the probe's
/// sine rides on the sliding axis (a dither).
#[derive(Debug, Clone)]
pub struct DelayProbe {
    cfg: ProbeConfig,
    /// One period of the probe sine.
    reference: SineReference,
    k: u32,
    periods_seen: u32,
    prev: Option<(f64, f64)>,
    /// This period's bins of Δy and Δu.
    cur: SineBins,
    /// The period under way started after a gap or during the settling: not used.
    skip: bool,
    /// ΣY_p and ΣU_p over the periods used.
    sum: SineBins,
    used: u32,
    last_tick: Option<u16>,
    phase: Phase,
    error: Option<RelayError>,
    /// Batch means for the standard error: periods per batch, the batch under way
    /// (ΣY and ΣU, periods) and the batches' G = ΣY/ΣU (preallocated, `max_batches`).
    batch_periods: u32,
    batch: (SineBins, u32),
    batches: Vec<Complex<f64>>,
    /// Stop once the relative standard error of |G| is at most this (after `periods`)...
    target_rel_se: f64,
    /// ...or at this many periods.
    max_periods: u32,
    /// The second sine below the probe's (see [`DelayProbe::with_low_component`]).
    low: Option<LowComponent>,
}

/// A second sine at 1/`divisor` of the probe's frequency, of `ratio` times its amplitude,
/// correlated over the same window: a point well below f180 where the friction's spring at
/// rest lifts the gain `divisor²` times as much as at the probe's own frequency.
#[derive(Debug, Clone)]
struct LowComponent {
    divisor: u32,
    ratio: f64,
    reference: SineReference,
    /// This low period's bins, and whether it is usable (no gap, past the settling).
    cur: SineBins,
    skip: bool,
    sum: SineBins,
    used: u32,
    /// Low periods per batch (the probe's batches), the batch under way (its bins, low
    /// periods) and the batches' G.
    batch_periods: u32,
    batch: (SineBins, u32),
    batches: Vec<Complex<f64>>,
}

/// The relative standard error of |G| from batch means (NaN with fewer than
/// [`PROBE_MIN_BATCHES`]): the complex scatter of the batches' G about their mean, per
/// component, over √B, relative to |mean|.
fn batch_rel_se(batches: &[Complex<f64>]) -> f64 {
    let n = batches.len();
    if n < PROBE_MIN_BATCHES {
        return f64::NAN;
    }
    let nf = n as f64;
    let mean = batches.iter().sum::<Complex<f64>>() / nf;
    let ss: f64 = batches.iter().map(|g| (g - mean).norm_sqr()).sum();
    let var_component = ss / (2.0 * (nf - 1.0));
    (var_component / nf).sqrt() / mean.norm()
}

/// Samples per batch of the probe's batch-means standard error: 64 (an eighth of a second)
/// or the next whole period; the default 256-sample probe has four to five batches.
const PROBE_BATCH_SAMPLES: u32 = 64;
/// Fewest batches a standard error is computed from.
const PROBE_MIN_BATCHES: usize = 4;

/// The probe's result.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ProbeResult {
    /// Probe frequency, rad/s.
    pub w_rad_s: f64,
    /// Phase lag of the plant there, −arg G in (0, 2π), rad.
    pub phase_lag_rad: f64,
    /// |G|, rad/s per V (α/ω for an integrator).
    pub gain: f64,
    pub periods: u32,
    pub amplitude_volts: f64,
    /// Relative standard error of `gain` (equal to the standard error of the phase in rad)
    /// from the scatter of the batch means; NaN with fewer than four batches.
    pub rel_se: f64,
    /// Batches it comes from.
    pub batches: u32,
    /// Amplitude of the plant's input at the probe frequency (the injection less the P
    /// hold's feedback), V: what the friction is to be compared with.
    pub input_amplitude_volts: f64,
    /// The low sine's point, where the probe ran one ([`DelayProbe::with_low_component`]).
    pub low: Option<LowPoint>,
}

/// The response at the probe's low sine.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LowPoint {
    /// Its frequency, rad/s.
    pub w_rad_s: f64,
    /// |G|, rad/s per V, and the phase lag −arg G, rad.
    pub gain: f64,
    pub phase_lag_rad: f64,
    /// Relative standard error of `gain` from its batch means (NaN with fewer than four).
    pub rel_se: f64,
    pub batches: u32,
}

impl ProbeResult {
    /// The factor from `rel_se` to a 95 % interval's half-width: Student's t with one degree
    /// of freedom fewer than the batches (the standard error is itself estimated from them:
    /// 1.96 would cover 85 % of the truths on the population, not 95 %).
    pub fn ci95_factor(&self) -> f64 {
        student_t95(f64::from(self.batches) - 1.0)
    }

    /// The effective delay L of α/(s+β)·e^(−sL) sampled behind the D/A hold whose phase lag
    /// at the probe frequency is the measured one (`SampledFotd::delay_for_phase`), s; NaN if
    /// no delay in the supported range has it. For a whole number of samples plus the hold's
    /// half this is `(lag − π/2)/ω` with β = 0; in between it is not: the delay reaches the
    /// samples as an interpolation of two commands, whose phase is not linear in ω.
    pub fn delay_s(&self, beta_rad_s: f64) -> f64 {
        SampledFotd::delay_for_phase(beta_rad_s.max(0.0), self.w_rad_s, self.phase_lag_rad, TS_S)
            .unwrap_or(f64::NAN)
    }

    /// The α of α/(s+β)·e^(−sL) sampled behind the D/A hold whose gain at the probe
    /// frequency is the measured one: |G| over the sampled model's gain with α = 1. NaN for a
    /// delay outside the supported range.
    pub fn alpha(&self, beta_rad_s: f64, delay_s: f64) -> f64 {
        unit_sampled_gain(beta_rad_s, delay_s, self.w_rad_s).map_or(f64::NAN, |g| self.gain / g)
    }
}

/// The two-sided 95 % quantile of Student's t with `dof` degrees of freedom (1.96 as
/// dof → ∞), by the Cornish–Fisher expansion to 1/dof³: within 0.8 % of the tables from
/// 3 degrees of freedom on (3.159 against 3.182 at 3, 2.2619 against 2.2622 at 9); NaN below 1.
pub fn student_t95(dof: f64) -> f64 {
    if dof.is_nan() || dof < 1.0 {
        return f64::NAN;
    }
    let z: f64 = 1.959_963_984_540_054;
    let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
    z + (z3 + z) / (4.0 * dof)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * dof * dof)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * dof.powi(3))
}

/// |G| at `w_rad_s` of 1/(s+β)·e^(−sL) sampled behind the D/A hold (α = 1).
pub fn unit_sampled_gain(beta_rad_s: f64, delay_s: f64, w_rad_s: f64) -> Option<f64> {
    let m = FirstOrderDelay {
        alpha: 1.0,
        beta: beta_rad_s.max(0.0),
        delay_s,
    };
    SampledFotd::new(&m, TS_S).ok().map(|s| s.gain(w_rad_s))
}

impl DelayProbe {
    pub fn new(cfg: ProbeConfig) -> Result<Self, RelayError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(cfg.amplitude_volts) || !pos(cfg.u_limit_volts) {
            return Err(RelayError::InvalidConfig(
                "probe amplitude and command limit must be > 0",
            ));
        }
        if !(cfg.gain_v_per_rad_s.is_finite() && cfg.gain_v_per_rad_s >= 0.0) {
            return Err(RelayError::InvalidConfig(
                "probe gain must be finite and ≥ 0",
            ));
        }
        let reference = SineReference::period(cfg.period_samples)
            .filter(|_| cfg.period_samples >= 4 && cfg.periods > 0 && cfg.offset_rad_s.is_finite())
            .ok_or(RelayError::InvalidConfig(
                "probe period ≥ 4 samples, at least one period, finite offset",
            ))?;
        Ok(DelayProbe {
            cfg,
            reference,
            k: 0,
            periods_seen: 0,
            prev: None,
            cur: SineBins::default(),
            skip: true,
            sum: SineBins::default(),
            used: 0,
            last_tick: None,
            phase: Phase::Running,
            error: None,
            batch_periods: PROBE_BATCH_SAMPLES.div_ceil(cfg.period_samples),
            batch: (SineBins::default(), 0),
            batches: Vec::with_capacity(
                cfg.periods
                    .div_ceil(PROBE_BATCH_SAMPLES.div_ceil(cfg.period_samples))
                    .min(4096) as usize
                    + 1,
            ),
            target_rel_se: 0.0,
            max_periods: cfg.periods,
            low: None,
        })
    }

    /// Add a sine at 1/`divisor` of the probe frequency (`divisor` 2–4), `ratio` (0–1] of the
    /// probe's amplitude, measured over the probe's window: the low sine's phase starts
    /// where the settling ends, the probe's batches are whole low periods (the number nearest
    /// to 64 samples) and the probe ends on one (up to `divisor` − 1 periods more). Call after
    /// [`extend_until`](Self::extend_until).
    pub fn with_low_component(mut self, divisor: u32, ratio: f64) -> Result<Self, RelayError> {
        let reference =
            SineReference::new(1, u64::from(divisor) * u64::from(self.cfg.period_samples))
                .filter(|_| {
                    (2..=4).contains(&divisor) && ratio.is_finite() && ratio > 0.0 && ratio <= 1.0
                })
                .ok_or(RelayError::InvalidConfig(
                    "low component: divisor 2–4 and amplitude ratio in (0, 1]",
                ))?;
        // The probe's batches hold whole low periods too (the low sine cancels in each): the
        // whole number of low periods nearest to the 64 samples of a batch, at least one; the
        // low sine's batches are the same stretches of the window.
        let low_samples = f64::from(divisor * self.cfg.period_samples);
        let batch_periods = ((f64::from(PROBE_BATCH_SAMPLES) / low_samples).round() as u32).max(1);
        self.batch_periods = batch_periods * divisor;
        let want = self.max_periods.div_ceil(self.batch_periods).min(4096) as usize + 1;
        self.batches
            .reserve_exact(want.saturating_sub(self.batches.len()));
        let cap = (self.max_periods / divisor)
            .div_ceil(batch_periods)
            .min(4096) as usize
            + 1;
        self.low = Some(LowComponent {
            divisor,
            ratio,
            reference,
            batch_periods,
            cur: SineBins::default(),
            skip: true,
            sum: SineBins::default(),
            used: 0,
            batch: (SineBins::default(), 0),
            batches: Vec::with_capacity(cap),
        });
        Ok(self)
    }

    /// Run past `periods` until the relative standard error of |G| (batch means) is at
    /// most `target_rel_se`, or `max_periods` periods are used: noise costs time, not
    /// accuracy. Allocates the batch store once, here.
    pub fn extend_until(mut self, target_rel_se: f64, max_periods: u32) -> Self {
        self.target_rel_se = if target_rel_se.is_finite() {
            target_rel_se.max(0.0)
        } else {
            0.0
        };
        self.max_periods = max_periods.max(self.cfg.periods);
        let want = self.max_periods.div_ceil(self.batch_periods).min(4096) as usize + 1;
        self.batches
            .reserve_exact(want.saturating_sub(self.batches.len()));
        self
    }

    /// A fresh probe with this one's configuration (period, hold, settle, extension) but
    /// the injection `amplitude_volts`.
    pub fn restarted_at(&self, amplitude_volts: f64) -> Result<DelayProbe, RelayError> {
        let p = DelayProbe::new(ProbeConfig {
            amplitude_volts,
            ..self.cfg
        })?
        .extend_until(self.target_rel_se, self.max_periods);
        match &self.low {
            Some(l) => p.with_low_component(l.divisor, l.ratio),
            None => Ok(p),
        }
    }

    /// Relative standard error of |G| from the batch means so far (NaN with fewer than
    /// [`PROBE_MIN_BATCHES`]): the complex scatter of the batches' G about their mean, per
    /// component, over √B, relative to |mean|.
    fn rel_se(&self) -> f64 {
        batch_rel_se(&self.batches)
    }

    pub fn is_done(&self) -> bool {
        self.phase != Phase::Running
    }

    /// Why the probe stopped early (non-finite input).
    pub fn error(&self) -> Option<&RelayError> {
        self.error.as_ref()
    }

    /// Feed the fused gyro rate of `tick`; returns the command, V.
    pub fn handle_sample(&mut self, tick: u16, rate_rad_s: f64) -> f64 {
        // (4.1)–(4.8) at one frequency, on Δy and Δu
        if self.phase != Phase::Running {
            return 0.0;
        }
        if !rate_rad_s.is_finite() {
            self.error = Some(RelayError::NonFinite);
            self.phase = Phase::Failed;
            return 0.0;
        }
        if self.last_tick.is_some_and(|t| tick != t.wrapping_add(1)) {
            self.prev = None;
            self.skip = true;
        }
        self.last_tick = Some(tick);
        let y = rate_rad_s - self.cfg.offset_rad_s;
        let (s, c) = self.reference.sin_cos(u64::from(self.k));
        let lim = self.cfg.u_limit_volts;
        // The low sine's sample, its phase zero where the settling ends (so its whole periods
        // and the probe's window start together).
        let at = self.low.as_ref().map_or(0, |l| {
            let p = u64::from(self.cfg.period_samples);
            let n = u64::from(l.divisor) * p;
            let lead = n - u64::from(self.cfg.settle_periods) % u64::from(l.divisor) * p;
            u64::from(self.periods_seen) * p + u64::from(self.k) + lead
        });
        let low_sc = self.low.as_ref().map(|l| l.reference.sin_cos(at));
        let low_u = self
            .low
            .as_ref()
            .zip(low_sc)
            .map_or(0.0, |(l, (s2, _))| l.ratio * self.cfg.amplitude_volts * s2);
        let u = (-self.cfg.gain_v_per_rad_s * y + self.cfg.amplitude_volts * s + low_u)
            .clamp(-lim, lim);
        match self.prev {
            Some((y0, u0)) => {
                self.cur.add_y(y - y0, (s, c));
                self.cur.add_u(u - u0, (s, c));
                if let (Some(l), Some(sc)) = (self.low.as_mut(), low_sc) {
                    l.cur.add_y(y - y0, sc);
                    l.cur.add_u(u - u0, sc);
                }
            }
            None => {
                self.skip = true;
                if let Some(l) = self.low.as_mut() {
                    l.skip = true;
                }
            }
        }
        self.prev = Some((y, u));
        self.k += 1;
        if self.k == self.cfg.period_samples {
            self.k = 0;
            self.periods_seen += 1;
            let settle = self.cfg.settle_periods;
            if let Some(l) = self.low.as_mut()
                && self.periods_seen.abs_diff(settle).is_multiple_of(l.divisor)
            {
                // A whole low period: used if it had no gap and began after the settling.
                if !l.skip && self.periods_seen >= settle + l.divisor {
                    l.sum += l.cur;
                    l.used += 1;
                    l.batch.0 += l.cur;
                    l.batch.1 += 1;
                    if l.batch.1 == l.batch_periods {
                        if let Some(g) = l.batch.0.response()
                            && l.batches.len() < l.batches.capacity()
                        {
                            l.batches.push(g);
                        }
                        l.batch = (SineBins::default(), 0);
                    }
                }
                l.cur = SineBins::default();
                l.skip = false;
            }

            if !self.skip && self.periods_seen > self.cfg.settle_periods {
                self.sum += self.cur;
                self.used += 1;
                let b = &mut self.batch;
                b.0 += self.cur;
                b.1 += 1;
                if b.1 == self.batch_periods {
                    // Never grows in the loop: the store was sized for max_periods.
                    if let Some(g) = b.0.response()
                        && self.batches.len() < self.batches.capacity()
                    {
                        self.batches.push(g);
                    }
                    self.batch = (SineBins::default(), 0);
                }
            }
            self.cur = SineBins::default();
            self.skip = false;
            // The probe's window is whole low periods, so that the two sines do not leak
            // into each other's bins.
            let low_boundary = self.low.as_ref().is_none_or(|l| {
                self.periods_seen
                    .saturating_sub(self.cfg.settle_periods)
                    .is_multiple_of(l.divisor)
            });
            if self.used >= self.cfg.periods && low_boundary {
                let se = self.rel_se();
                // Without a standard error yet (too few batches) an extended probe goes on.
                let precise = if se.is_nan() {
                    self.max_periods <= self.cfg.periods
                } else {
                    se <= self.target_rel_se
                };
                if precise || self.used >= self.max_periods {
                    self.phase = Phase::Done;
                }
            }
        }
        u
    }

    /// The phase and gain over the periods used (`None` before the first one).
    pub fn result(&self) -> Option<ProbeResult> {
        if self.used == 0 {
            return None;
        }
        let g = self.sum.response()?;
        let (gr, gi) = (g.re, g.im);
        let phase_lag_rad = (-gi.atan2(gr)).rem_euclid(2.0 * PI);
        let gain = gr.hypot(gi);
        // Σ Δu·(sin + j·cos) over n samples of u = U·sin(ωk) has modulus n·U·sin(ω/2).
        let w = self.reference.w_rad_per_sample();
        let n = f64::from(self.used) * f64::from(self.cfg.period_samples);
        let input_amplitude_volts = self.sum.u().norm() / (n * (0.5 * w).sin());
        (phase_lag_rad.is_finite() && gain.is_finite()).then_some(ProbeResult {
            w_rad_s: w * FS_HZ,
            phase_lag_rad,
            gain,
            periods: self.used,
            amplitude_volts: self.cfg.amplitude_volts,
            rel_se: self.rel_se(),
            batches: self.batches.len() as u32,
            input_amplitude_volts,
            low: self.low.as_ref().and_then(|l| {
                let g = l.sum.response()?;
                let w_low = l.reference.w_rad_per_sample();
                (l.used > 0 && g.re.is_finite() && g.im.is_finite()).then(|| LowPoint {
                    w_rad_s: w_low * FS_HZ,
                    gain: g.norm(),
                    phase_lag_rad: (-g.arg()).rem_euclid(2.0 * PI),
                    rel_se: batch_rel_se(&l.batches),
                    batches: l.batches.len() as u32,
                })
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Student's t 95 % quantiles against the tables (Abramowitz & Stegun 26.10).
    #[test]
    fn student_t95_matches_the_tables() {
        for (dof, t) in [
            (3.0, 3.182),
            (4.0, 2.776),
            (9.0, 2.262),
            (30.0, 2.042),
            (1e9, 1.960),
        ] {
            let got = student_t95(dof);
            assert!((got / t - 1.0).abs() < 0.008, "dof {dof}: {got} vs {t}");
        }
        assert!(student_t95(0.5).is_nan());
    }

    /// A pure sampled sinusoid: (4.15)–(4.16) return its amplitude and frequency (4.12–4.14).
    #[test]
    fn estimator_recovers_a_sinusoid() {
        let mut e = RelayEstimator::new();
        let (a, f) = (0.02, 40.0);
        for n in 0..5120 {
            e.handle_sample(a * (2.0 * PI * f / FS_HZ * n as f64 + 0.3).sin());
        }
        assert!((e.amplitude() - a).abs() < 1e-3 * a);
        let fh = e.frequency_hz().expect("in domain");
        assert!((fh - f).abs() < 0.05, "{fh}"); // finite-N bias of (4.17): 0.013 Hz measured
    }

    #[test]
    fn estimator_domain_is_guarded() {
        let mut e = RelayEstimator::new();
        assert_eq!(e.frequency_hz(), None);
        // fs/2 tone plus a slow one: r2 > |r1| → acos argument outside [−1, 1] → None
        for n in 0..2000 {
            let y = if n % 2 == 0 { 1.0 } else { -1.0 } + 0.3 * (n as f64 * 0.03).sin();
            e.handle_sample(y);
        }
        let (r1, r2) = e.correlations();
        assert!(r2 > r1.abs(), "r1 {r1} r2 {r2}");
        assert_eq!(e.frequency_hz(), None);
        // DC: r1 = r2, acos(1) = 0 Hz; never outside [0, fs/2]
        e.reset();
        for _ in 0..100 {
            e.handle_sample(1.0);
        }
        assert!(e.frequency_hz().is_none_or(|f| (0.0..1e-3).contains(&f)));
    }

    /// Integrator: ω180 = π/(2L); with β, atan(ω/β) + ωL = π holds at the root.
    #[test]
    fn w180_solves_the_phase_equation() {
        let l = 3.0 / 512.0;
        assert!((solve_w180(0.0, l) - FRAC_PI_2 / l).abs() < 1e-9);
        let w = solve_w180(0.2, l);
        assert!(((w / 0.2).atan() + w * l - PI).abs() < 1e-9);
    }

    #[test]
    fn bad_config_is_rejected() {
        let bad = RelayConfig {
            d_factor: 1.0,
            ..RelayConfig::default()
        };
        assert!(RelayExperiment::new(bad).is_err());
        let bad = RelayConfig {
            d_start_volts: 20.0,
            ..RelayConfig::default()
        };
        assert!(RelayExperiment::new(bad).is_err());
    }

    /// The probe the sampled-integrator tests run: 0.8 V at 12 samples per period.
    const INTEGRATOR_PROBE: ProbeConfig = ProbeConfig {
        amplitude_volts: 0.8,
        period_samples: 12,
        gain_v_per_rad_s: 18.0,
        u_limit_volts: 2.0,
        offset_rad_s: 0.0,
        settle_periods: 6,
        periods: 16,
    };

    /// Run `probe` to its end on y(n+1) = y(n) + α·Ts·(u(n−2) + u(n−3))/2 (below); the ticks
    /// it took.
    fn on_the_sampled_integrator(probe: &mut DelayProbe, alpha: f64) -> u32 {
        let (mut y, mut u_hist) = (0.0, [0.0f64; 4]);
        let mut tick = 0u16;
        let mut n = 0u32;
        while !probe.is_done() {
            let u = probe.handle_sample(tick, y);
            u_hist = [u, u_hist[0], u_hist[1], u_hist[2]];
            y += alpha * TS_S * 0.5 * (u_hist[2] + u_hist[3]);
            tick = tick.wrapping_add(1);
            n += 1;
        }
        n
    }

    /// The ZOH-sampled integrator with a 2.5-sample step delay behind the D/A hold, the
    /// emulator's loop (docs/MODEL.md §3): y(n+1) = y(n) + α·Ts·(u(n−2) + u(n−3))/2, whose phase is
    /// exactly −π/2 − 3ω per sample, i.e. L = 3 samples. The probe returns it to rounding.
    #[test]
    fn probe_measures_the_delay_of_a_sampled_integrator() {
        let alpha = 3.75;
        let cfg = INTEGRATOR_PROBE;
        let mut probe = DelayProbe::new(cfg).unwrap();
        on_the_sampled_integrator(&mut probe, alpha);
        let r = probe.result().unwrap();
        let l = r.delay_s(0.0) / TS_S;
        assert!((l - 3.0).abs() < 1e-6, "L = {l} samples");
        // |G| = α·Ts·cos(ω/2)/(2·sin(ω/2)) for the ZOH integrator with the half-sample delay
        // split (0.977·α/ω at 12 samples per period).
        let w = 2.0 * PI / 12.0;
        let g = alpha * TS_S * (w / 2.0).cos() / (2.0 * (w / 2.0).sin());
        assert!((r.gain / g - 1.0).abs() < 1e-6, "gain {} vs {g}", r.gain);
        assert_eq!(r.periods, 16);
        // The plant's input is the injection through the P hold's sensitivity 1/(1 + K·G),
        // G = g·e^(−j(π/2 + 3ω)).
        let gc = nalgebra::Complex::from_polar(g, -(FRAC_PI_2 + 3.0 * w));
        let u = 0.8 / (gc * cfg.gain_v_per_rad_s + 1.0).norm();
        assert!(
            (r.input_amplitude_volts / u - 1.0).abs() < 1e-6,
            "input {} V vs {u} V",
            r.input_amplitude_volts
        );
        // The probe's α inverts the sampled gain: exact here, where |G|·ω·sin(x)/x (the
        // hold alone, x = ωTs/2) would read α·cos x, 3.4 % low.
        assert!((r.alpha(0.0, r.delay_s(0.0)) / alpha - 1.0).abs() < 1e-6);
        // With β > 0 the plant's own lag is taken out: close to atan(β/ω)/ω less for the
        // continuous pole, exactly the sampled model's phase.
        let wr = r.w_rad_s;
        let l2 = r.delay_s(0.2);
        let d = l2 - r.delay_s(0.0);
        assert!((d - (0.2 / wr).atan() / wr).abs() < 1e-3 * TS_S, "{d}");
        let m = FirstOrderDelay::new(1.0, 0.2, l2).unwrap();
        let lag = -SampledFotd::new(&m, TS_S).unwrap().phase_rad(wr);
        assert!(
            (lag - r.phase_lag_rad).abs() < 1e-9,
            "{lag} vs {}",
            r.phase_lag_rad
        );
    }

    /// The same plant with the low sine at a third of the probe's frequency, at half its
    /// amplitude: the linear plant maps each sine alone, and over whole periods of each the
    /// two correlations do not see each other — the probe's point is the one above to
    /// rounding, the low point the sampled integrator's at 14.2 Hz (|G| =
    /// α·Ts·cos(ω/2)/(2·sin(ω/2)), phase −π/2 − 3ω).
    #[test]
    fn a_low_sine_reads_the_plant_at_a_third_of_the_probe_frequency() {
        let alpha = 3.75;
        let cfg = ProbeConfig {
            u_limit_volts: 4.0,
            settle_periods: 5,
            ..INTEGRATOR_PROBE
        };
        let mut probe = DelayProbe::new(cfg)
            .unwrap()
            .extend_until(0.0, 16)
            .with_low_component(3, 0.5)
            .unwrap();
        let n = on_the_sampled_integrator(&mut probe, alpha);
        let r = probe.result().unwrap();
        // 5 periods of settling, 16 rounded up to 18 (six low periods).
        assert_eq!((r.periods, n), (18, 23 * 12));
        let sampled_integrator = |w: f64| alpha * TS_S * (w / 2.0).cos() / (2.0 * (w / 2.0).sin());
        let w = 2.0 * PI / 12.0;
        assert!((r.gain / sampled_integrator(w) - 1.0).abs() < 1e-6, "{r:?}");
        assert!((r.delay_s(0.0) / TS_S - 3.0).abs() < 1e-6, "{r:?}");
        let low = r.low.expect("a low point");
        let w2 = w / 3.0;
        assert!((low.w_rad_s / (w2 * FS_HZ) - 1.0).abs() < 1e-12);
        assert!(
            (low.gain / sampled_integrator(w2) - 1.0).abs() < 1e-6,
            "{low:?}"
        );
        assert!(
            (low.phase_lag_rad - (FRAC_PI_2 + 3.0 * w2)).abs() < 1e-6,
            "{low:?}"
        );
        // Batches of two low periods (72 samples): three of them, too few for a standard error.
        assert_eq!(low.batches, 3);
        assert!(low.rel_se.is_nan());
        assert!(
            DelayProbe::new(cfg)
                .unwrap()
                .with_low_component(5, 0.5)
                .is_err()
        );
        assert!(
            DelayProbe::new(cfg)
                .unwrap()
                .with_low_component(2, 1.5)
                .is_err()
        );
    }

    #[test]
    fn probe_rejects_bad_config_and_stops_on_nan() {
        let ok = ProbeConfig {
            amplitude_volts: 0.5,
            period_samples: 12,
            gain_v_per_rad_s: 10.0,
            u_limit_volts: 2.0,
            offset_rad_s: 0.0,
            settle_periods: 3,
            periods: 4,
        };
        for bad in [
            ProbeConfig {
                amplitude_volts: 0.0,
                ..ok
            },
            ProbeConfig {
                period_samples: 3,
                ..ok
            },
            ProbeConfig {
                gain_v_per_rad_s: f64::NAN,
                ..ok
            },
            ProbeConfig { periods: 0, ..ok },
        ] {
            assert!(DelayProbe::new(bad).is_err(), "{bad:?}");
        }
        // A restart refuses the same bad amplitudes and keeps the rest of the configuration.
        let first = DelayProbe::new(ok).unwrap().extend_until(0.01, 40);
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(first.restarted_at(bad).is_err(), "{bad}");
        }
        let again = first.restarted_at(0.2).unwrap();
        assert_eq!(
            again.cfg,
            ProbeConfig {
                amplitude_volts: 0.2,
                ..ok
            }
        );
        assert_eq!((again.target_rel_se, again.max_periods), (0.01, 40));
        assert!(!again.is_done());
        let mut p = DelayProbe::new(ok).unwrap();
        assert!(p.handle_sample(0, 0.0).abs() <= 2.0);
        assert_eq!(p.handle_sample(1, f64::NAN), 0.0);
        assert!(p.is_done());
        assert_eq!(p.error(), Some(&RelayError::NonFinite));
        assert!(p.result().is_none());
    }

    /// The command never exceeds its limit, and a tick gap drops the period under way.
    #[test]
    fn probe_respects_the_limit_and_skips_gaps() {
        let cfg = ProbeConfig {
            amplitude_volts: 5.0,
            period_samples: 8,
            gain_v_per_rad_s: 100.0,
            u_limit_volts: 1.0,
            offset_rad_s: 0.0,
            settle_periods: 0,
            periods: 3,
        };
        let mut p = DelayProbe::new(cfg).unwrap();
        let mut tick = 0u16;
        let mut n = 0;
        while !p.is_done() {
            let u = p.handle_sample(tick, 0.01 * (n as f64 * 0.3).sin());
            assert!(u.abs() <= 1.0);
            // one gap in the second period
            tick = tick.wrapping_add(if n == 10 { 3 } else { 1 });
            n += 1;
        }
        // 3 periods used, 1 dropped, the first one has no difference for its first sample
        // (it is dropped too): 5 periods of 8 samples.
        assert_eq!(n, 5 * 8);
    }
}
