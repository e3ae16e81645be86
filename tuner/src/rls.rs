//! Recursive least squares (4.24–4.26) and the closed-loop RLS identification experiment
//! (thesis §4.3, docs/MODEL.md §7.2).
//!
//! [`Rls`] is a generic fixed-size estimator on nalgebra static matrices (no heap).
//! [`RlsExperiment`] closes the loop with a P controller from the relay result, drives the
//! reference with band-pass filtered white noise (4.34) and fits, in parallel,
//!
//! * model (4.33): `y(n+1) = y(n) + θ1·u_d(n) + θ2·sgn y(n)` → `α = fs·θ1`, `u_f = −θ2/θ1`;
//! * model (4.31): `y(n+1) = θ1·y(n) + θ2·u_d(n) + θ3·sgn y(n)` → ZOH-exact
//!   `θ1 = e^{−β·Ts}`, `θ2 = α/β·(1 − e^{−β·Ts})`, `θ3 = −θ2·u_f`, so `β = −fs·ln θ1`,
//!   `α = β·θ2/(1 − θ1)`, `u_f = −θ3/θ2`.
//!
//! `u_d(n)` is the command that acts on the interval [n·Ts, (n+1)·Ts): with the step delay
//! `D = L̂ − Ts/2 = (m + f)·Ts` (L̂ from the relay, the D/A hold being the other half sample)
//! it is `(1 − f)·u(n − m) + f·u(n − m − 1)`, the exact interval average of the held command.
//! This is the "delay in whole samples k" of the thesis generalised to a fractional delay:
//! with the emulator's D = 2.5 samples a whole-sample k is a tie between 2 and 3 and either
//! choice puts half of the regressor in the wrong interval.
//!
//! The delay it is given can be off by a fraction of a sample (the relay's L̂: in elevation
//! the current slew makes the relay's delay grow with its amplitude, ≈ 0.45 samples/V, and
//! L̂ is an extrapolation to d → 0; the tune passes the probe's, see
//! [`crate::relay::DelayProbe`]), and a misaligned regressor biases α (≈ 5 % per sample in
//! elevation). So both
//! models run for three delay candidates L̂ + {−½, 0, ½} samples in parallel (still
//! recursive, fixed memory). Within the chosen gate a parabola through the three
//! prediction-error variances locates the delay (its minimum, kept within ±½ sample), and α
//! and u_f are interpolated (quadratically) to it: [`RlsResult::delay_s`], refined when the
//! parabola is convex.
//!
//! **Sliding gate.** (4.33) describes an axis that *slides*: the friction is ±u_f. The
//! thesis found that at small displacements friction is not Coulomb but a displacement
//! (pre-sliding, Dahl/LuGre) torque (§3.1, ref. \[5\]): after every stop or reversal the axis
//! first moves through a pre-sliding range in which the friction torque grows from its old
//! value through zero to ±u_f — a spring, not a relay. On the emulator that range is
//! 2·fc/σ0 = 21 mrad in azimuth and 5.7 mrad in elevation; samples taken inside it are
//! explained by (4.33) with errors up to 2·α·u_f·Ts per sample (0.027 rad/s in azimuth,
//! twenty times the gyro noise) and bias α by tens of percent (α even came out negative at
//! a 0.1 rad/s reference in azimuth, where the axis barely leaves pre-sliding). The range is
//! a property of the bearing that the tuner cannot know. So every candidate is also run for
//! six *stroke gates*: a sample is used only once the axis has moved at least
//! {0, 2, 4, 8, 16, 32} mrad (integrated gyro rate) since it last stopped (|y| inside the
//! deadband) or reversed. Too small a gate leaves pre-sliding samples in, which raises the
//! running variance of the (4.33) prediction error far above the noise floor; once the gate
//! exceeds the range the variance settles on the noise floor. The reported candidate is the
//! smallest gate whose error variance is within `GATE_VAR_RATIO` of the lowest one (and that
//! has enough samples), and within it the delay with the lowest error variance. A plant with
//! pure Coulomb friction (no pre-sliding) keeps gate 0 and all of its data.
//!
//! **Angle hold.** The P loop on the rate lets the angle random-walk (the rate error under
//! friction integrates); an outer angle loop of bandwidth `angle_hold_gain_per_s` adds
//! `k_φ·(∫r − ∫y)` to the reference, so the axis follows the integral of (4.34) — a
//! stationary angle with RMS √3/(2π)·rms (see [`crate::excitation`]) — and the excitation
//! can be sized for the elevation soft band. It changes the reference only; the regression
//! (on u and y) is unaffected.
//!
//! **Friction fed forward** ([`RlsConfig::friction_feedforward`], on in the tune). Under the
//! P controller alone an axis whose friction is a large part of what the drive can give
//! sticks for most of the excitation, and its short strokes stay inside the pre-sliding
//! range, where the friction torque is still below u_f: the gates long enough to leave it
//! get too few samples to be chosen, and u_f reads low (−17 % in azimuth, −33 % in
//! elevation, medians over emulated axes with friction ×1.6–2). So the chosen candidate's
//! running u_f is added to the command in the direction of the excitation's rate (ramped
//! in over a tenth of its RMS, smoothed over ≈ 20 ms, at most 0.8 of the command limit): the
//! axis then slides along the excitation and the gates fill. The regression is on the
//! command as issued, so the feed-forward is part of u_d; it depends on the excitation and
//! on the estimate only, never directly on the measured rate.

use nalgebra::{SMatrix, SVector};

use crate::events::EventQueue;
use crate::excitation::{Excitation, ExcitationConfig, ExcitationError};
use crate::relay::RelayResult;
use hal::{FS_HZ, TS_S};

/// Delay candidates around the relay's L̂, samples (see the module docs).
const DELAY_OFFSETS: [f64; ND] = [-0.5, 0.0, 0.5];
const ND: usize = 3;
/// Stroke gates, rad: least displacement since the last stop or reversal (module docs).
const GATES_RAD: [f64; NG] = [0.0, 0.002, 0.004, 0.008, 0.016, 0.032];
const NG: usize = 6;
/// Candidates: gate-major, `g·ND + d`.
const NC: usize = ND * NG;
/// A larger gate is preferred only if it lowers the prediction-error variance by more than
/// this ratio. Pre-sliding samples raise the variance by factors when many are left in, but
/// by only ≈ 8 % in elevation at a 2 mrad gate, which still biased α by +2 %: so any
/// lower variance wins, and among (nearly) clean gates the choice only trades variance.
const GATE_VAR_RATIO: f64 = 1.02;
/// A gate's candidates need this many updates (and this fraction of the gate-0 updates)
/// before they can be chosen. The variance of N white residuals scatters by √(2/N), 18 % at
/// 64. (With elevation friction ×1.5 the 8 mrad gate had 94 updates in 2 s and a variance
/// 140× below the 2 mrad gate's: α +1 % there, +59 % at 2 mrad, which 96 chose.)
const GATE_MIN_UPDATES: u64 = 64;
const GATE_MIN_FRACTION: f64 = 0.25;
/// How far the curvature of the delay parabola must exceed the scatter of the variances.
const REFINE_MIN_CURVATURE: f64 = 4.0;
/// The first updates of a candidate carry the start-up error of θ0; left out of its error
/// variance.
const ERR_WARMUP: u64 = 32;
/// The friction feed-forward is at most this fraction of the command limit.
const FF_MAX_FRACTION: f64 = 0.8;
/// The feed-forward's first-order smoothing per tick (τ ≈ 20 ms).
const FF_SMOOTHING: f64 = 0.1;
/// The feed-forward ramps in over this fraction of the excitation's RMS rate.
const FF_RAMP_FRACTION: f64 = 0.1;
/// Longest step delay the experiment's command history supports, in samples.
const U_HIST: usize = 32;
/// Most history points kept (the history stops filling beyond).
const MAX_HISTORY: u64 = 4096;
/// Trace of the covariance above which the estimator is declared divergent.
const MAX_TRACE: f64 = 1e12;

/// Errors of the RLS estimator and experiment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RlsError {
    #[error("RLS produced a non-finite value (bad sample or regressor); rerun the experiment")]
    NonFinite,
    #[error("RLS covariance diverged (trace {0:e}); the data does not excite the model")]
    Diverged(f64),
    #[error("bad RLS configuration: {0}")]
    InvalidConfig(&'static str),
    #[error("RLS did not converge within {0} ticks; raise the excitation or the time limit")]
    NotConverged(u64),
    #[error(transparent)]
    Excitation(#[from] ExcitationError),
}

/// Recursive least squares for `y = φᵀθ + e`, N parameters.
#[derive(Debug, Clone)]
pub struct Rls<const N: usize> {
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    lambda: f64,
    updates: u64,
}

impl<const N: usize> Rls<N> {
    /// Start from `theta0` with covariance `p0·I` and no forgetting (λ = 1, as the thesis).
    pub fn new(theta0: SVector<f64, N>, p0: f64) -> Self {
        Rls {
            theta: theta0,
            p: SMatrix::identity() * p0,
            lambda: 1.0,
            updates: 0,
        }
    }

    /// Exponential forgetting λ in (0, 1]; other values are rejected.
    pub fn with_forgetting(mut self, lambda: f64) -> Result<Self, RlsError> {
        if !(lambda > 0.0 && lambda <= 1.0) {
            return Err(RlsError::InvalidConfig(
                "forgetting factor must be in (0, 1]",
            ));
        }
        self.lambda = lambda;
        Ok(self)
    }

    /// One update; returns the a-priori prediction error `y − φᵀθ(m−1)`.
    pub fn update(&mut self, phi: &SVector<f64, N>, y: f64) -> Result<f64, RlsError> {
        // (4.24)–(4.26), with forgetting λ (λ = 1: exactly the thesis' form)
        let e = y - phi.dot(&self.theta);
        let pphi = self.p * phi;
        let denom = self.lambda + phi.dot(&pphi);
        if !(e.is_finite() && denom.is_finite() && denom > 0.0) {
            return Err(RlsError::NonFinite);
        }
        let k = pphi / denom;
        self.theta += k * e;
        self.p = (self.p - k * pphi.transpose()) / self.lambda;
        // keep P symmetric against rounding
        self.p = (self.p + self.p.transpose()) * 0.5;
        let tr = self.p.trace();
        if !(tr.is_finite() && self.theta.iter().all(|v| v.is_finite())) {
            return Err(RlsError::NonFinite);
        }
        if tr > MAX_TRACE {
            return Err(RlsError::Diverged(tr));
        }
        self.updates += 1;
        Ok(e)
    }

    /// One recursive instrumental-variable update (RIV, Söderström & Stoica): the gain uses
    /// the instrument `zeta` (correlated with `phi`, uncorrelated with the equation error)
    /// instead of `phi`; with `zeta = phi` this is exactly [`update`](Self::update) without
    /// the symmetrisation (P of RIV is not symmetric). Returns the a-priori error.
    pub fn update_iv(
        &mut self,
        phi: &SVector<f64, N>,
        zeta: &SVector<f64, N>,
        y: f64,
    ) -> Result<f64, RlsError> {
        let e = y - phi.dot(&self.theta);
        let pz = self.p * zeta;
        let denom = self.lambda + phi.dot(&pz);
        if !(e.is_finite() && denom.is_finite() && denom.abs() > 1e-300) {
            return Err(RlsError::NonFinite);
        }
        let k = pz / denom;
        self.theta += k * e;
        self.p = (self.p - k * (phi.transpose() * self.p)) / self.lambda;
        let tr = self.p.trace();
        if !(tr.is_finite() && self.theta.iter().all(|v| v.is_finite())) {
            return Err(RlsError::NonFinite);
        }
        if tr.abs() > MAX_TRACE {
            return Err(RlsError::Diverged(tr));
        }
        self.updates += 1;
        Ok(e)
    }

    pub fn theta(&self) -> &SVector<f64, N> {
        &self.theta
    }

    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    pub fn updates(&self) -> u64 {
        self.updates
    }
}

/// Configuration of the closed-loop RLS experiment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RlsConfig {
    /// P-controller gain, V/(rad/s).
    pub gain_v_per_rad_s: f64,
    /// Command limit, V (min(10, us): stay below the PWM saturation, thesis Fig. 4.19).
    pub u_limit_volts: f64,
    /// Effective loop delay L̂ from the relay, s.
    pub delay_s: f64,
    /// Gyro offset subtracted from the rate, rad/s.
    pub offset_rad_s: f64,
    pub excitation: ExcitationConfig,
    /// Triple pole of the (4.34) reference filter, rad/s (the thesis: 2π).
    pub excitation_pole_rad_s: f64,
    /// Samples with |y(n)| ≤ this are not used for the update, rad/s. Near zero speed the
    /// Coulomb regressor sgn y(n) is meaningless (noise picks the sign; a stuck axis has
    /// Δy = 0 whatever |u| ≤ u_f): using them biases α low (−7 % at u_f = 1 V on the azimuth
    /// test plant). Use ≈ 3σ of the gyro noise; 0 still skips exact zeros (stuck, noise-free).
    pub rate_deadband_rad_s: f64,
    /// Initial guess of α (from the relay), (rad/s²)/V.
    pub alpha0: f64,
    /// Feed the running u_f estimate forward in the excitation's direction (module docs).
    pub friction_feedforward: bool,
    /// Gain of the outer angle loop k_φ, 1/s (0: off; module docs).
    pub angle_hold_gain_per_s: f64,
    /// Initial covariance diagonal.
    pub p0: f64,
    /// Convergence is checked every `window_ticks`.
    pub window_ticks: u32,
    /// Relative change of α and u_f per window (and relative std of θ1) below this.
    pub tol: f64,
    pub min_ticks: u64,
    pub max_ticks: u64,
    /// One history point every this many ticks.
    pub history_decimation: u32,
    /// α from the relay, for the consistency warning.
    pub relay_alpha: Option<f64>,
    /// Warn when |α_rls − α_relay|/α_relay exceeds this.
    pub warn_fraction: f64,
}

impl RlsConfig {
    /// The set-up of the automatic tune: [`from_relay`](Self::from_relay) with half the
    /// gain, K = 0.25/K180, and a 2 s budget (convergence checked every 0.25 s after
    /// 0.75 s of used samples).
    ///
    /// The thesis' 0.5/K180 (6 dB gain margin) rings at ≈ 35 Hz after every stick/slip
    /// transition and feeds the gyro noise back with twice the gain, so u carries fast
    /// components the regression can only explain with a perfect delay, and noise that
    /// correlates with the equation error. With 12 dB (crossover ≈ 10 Hz, still ten times
    /// the excitation's band) the elevation α of the emulator improved from +1.9 % to
    /// −0.6 % (noise on) and from −3.0 % to −2.3 % (noise off). The budget: both axes,
    /// including relay, probe and verification, in ≤ 9.5 s of plant time (docs/ARCHITECTURE.md P1: 10 s);
    /// azimuth converges in ≈ 1.6–1.9 s, elevation uses the whole 2 s (α within ±2 % over
    /// seeds 1–10 on the emulator, `tuner/tests/emulator.rs`).
    pub fn for_tuning(relay: &RelayResult, excitation: ExcitationConfig) -> Self {
        RlsConfig {
            gain_v_per_rad_s: 0.25 / relay.k180,
            friction_feedforward: true,
            window_ticks: 128,
            min_ticks: 384,
            max_ticks: 8 * 128,
            ..Self::from_relay(relay, excitation)
        }
    }

    /// The thesis' set-up from a relay result: P gain K = 0.5/K180 (Ziegler–Nichols P,
    /// Table 5.1: 6 dB gain margin), command limit min(10, us), delay L̂, α0 = α̂, up to
    /// 10 s. (The tuning procedure uses [`for_tuning`](Self::for_tuning).)
    pub fn from_relay(relay: &RelayResult, excitation: ExcitationConfig) -> Self {
        RlsConfig {
            gain_v_per_rad_s: 0.5 / relay.k180,
            u_limit_volts: relay.us_volts.min(10.0),
            delay_s: relay.delay_s,
            offset_rad_s: 0.0,
            excitation,
            excitation_pole_rad_s: crate::excitation::POLE_RAD_S,
            rate_deadband_rad_s: 0.0,
            alpha0: relay.alpha_hat,
            friction_feedforward: false,
            angle_hold_gain_per_s: 2.0,
            p0: 1e3,
            window_ticks: 256,
            tol: 0.01,
            min_ticks: 1024,
            max_ticks: 10 * 512,
            history_decimation: 16,
            relay_alpha: Some(relay.alpha_hat),
            warn_fraction: 0.15,
        }
    }
}

/// α from relay and RLS disagree by more than the configured fraction.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AlphaMismatch {
    pub relay_alpha: f64,
    pub rls_alpha: f64,
    pub rel_diff: f64,
}

/// One decimated point of the parameter history (for the report's convergence plot).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RlsPoint {
    pub tick: u64,
    pub alpha: f64,
    pub uf_volts: f64,
    pub beta: f64,
}

/// The identified model.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RlsResult {
    /// α from model (4.33), (rad/s²)/V.
    pub alpha: f64,
    /// β from model (4.31), 1/s (small and poorly excited; may be off by tens of percent).
    pub beta: f64,
    /// Standard deviation of that β, 1/s: fs·σ(θ1) of (4.31), from the prediction-error
    /// variance and the (instrumental-variable) P matrix.
    pub beta_std: f64,
    /// Coulomb level from model (4.33), V.
    pub uf_volts: f64,
    /// Standard deviation of that u_f, V: the delta method on u_f = −θ2/θ1 of (4.33) with
    /// the prediction-error variance times the P matrix as θ's covariance (statistical
    /// only: friction the gate lets through biases u_f beyond it).
    pub uf_std_volts: f64,
    /// α and u_f from model (4.31).
    pub alpha_431: f64,
    pub uf_431_volts: f64,
    pub converged: bool,
    pub ticks: u64,
    /// Effective loop delay, s: the relay's L̂ refined by the prediction-error variances of
    /// the delay candidates (module docs), or the best candidate's when not `delay_refined`.
    pub delay_s: f64,
    pub delay_refined: bool,
    pub warning: Option<AlphaMismatch>,
    /// Decimated history (preallocated, at most min(max_ticks/decimation + 1, 4096) points).
    pub history: Vec<RlsPoint>,
}

/// Events of the RLS experiment.
#[derive(Debug, Clone, PartialEq)]
pub enum RlsEvent {
    Converged,
    Warning(AlphaMismatch),
    Failed(RlsError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Running,
    Done,
}

/// What one tick contributes to the next tick's update: regressors of (4.31)/(4.33) and
/// their instruments.
#[derive(Debug, Clone, Copy)]
struct Regressors {
    y: f64,
    /// u_d per delay candidate.
    ud: [f64; ND],
    sgn_y: f64,
    /// Displacement since the last stop or reversal, rad.
    stroke_rad: f64,
    /// Instrument for y: the reference r.
    r: f64,
    /// Instrument for u_d per delay candidate: ṙ/α0.
    zu: [f64; ND],
}

/// The closed-loop RLS experiment, one sample per tick.
#[derive(Debug, Clone)]
pub struct RlsExperiment {
    cfg: RlsConfig,
    exc: Excitation,
    m433: [Rls<2>; NC],
    m431: [Rls<3>; NC],
    delay_whole: [usize; ND],
    delay_frac: [f64; ND],
    /// The reported candidate (module docs: smallest adequate gate, best delay within it).
    best: usize,
    u_hist: [f64; U_HIST],
    /// Scale of the excitation (the driver's soft-limit guard halves it).
    exc_scale: f64,
    /// Reference history (the excitation without the angle hold), rad/s.
    r_hist: [f64; U_HIST],
    /// Number of commands issued (index of the next one).
    n: u64,
    /// Consecutive commands since the last gap.
    valid: u64,
    last_tick: Option<u16>,
    /// Regressors and instruments of the previous tick.
    prev: Option<Regressors>,
    /// Running mean of the squared (4.33) a-priori error, after `ERR_WARMUP` updates.
    err_var: [f64; NC],
    err_n: [u64; NC],
    /// Displacement since the last stop or reversal, rad, and the sign of that motion.
    stroke_rad: f64,
    stroke_sign: f64,
    /// The friction feed-forward as commanded (smoothed), V.
    ff_volts: f64,
    /// ∫r and ∫y since the start, rad (outer angle loop).
    ref_angle_rad: f64,
    angle_rad: f64,
    window_count: u32,
    last_check: Option<(f64, f64)>,
    stable_windows: u32,
    history: Vec<RlsPoint>,
    phase: Phase,
    converged: bool,
    warning: Option<AlphaMismatch>,
    events: EventQueue<RlsEvent>,
}

impl RlsExperiment {
    pub fn new(cfg: RlsConfig) -> Result<Self, RlsError> {
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        if !finite_pos(cfg.gain_v_per_rad_s) || !finite_pos(cfg.u_limit_volts) {
            return Err(RlsError::InvalidConfig(
                "gain and command limit must be finite and > 0",
            ));
        }
        if !finite_pos(cfg.alpha0) || !finite_pos(cfg.p0) {
            return Err(RlsError::InvalidConfig(
                "alpha0 and p0 must be finite and > 0",
            ));
        }
        let d = (cfg.delay_s - TS_S / 2.0) / TS_S;
        if !(d.is_finite() && d >= 0.0 && d < (U_HIST - 4) as f64) {
            return Err(RlsError::InvalidConfig(
                "delay must be in [Ts/2, 30 samples]",
            ));
        }
        if !(cfg.angle_hold_gain_per_s.is_finite() && cfg.angle_hold_gain_per_s >= 0.0) {
            return Err(RlsError::InvalidConfig(
                "angle hold gain must be finite and ≥ 0",
            ));
        }
        if !(cfg.rate_deadband_rad_s.is_finite() && cfg.rate_deadband_rad_s >= 0.0) {
            return Err(RlsError::InvalidConfig(
                "rate deadband must be finite and ≥ 0",
            ));
        }
        if cfg.window_ticks == 0 || cfg.history_decimation == 0 || !finite_pos(cfg.tol) {
            return Err(RlsError::InvalidConfig(
                "window, decimation and tol must be > 0",
            ));
        }
        let exc = Excitation::with_pole(cfg.excitation, cfg.excitation_pole_rad_s)?;
        let th1 = cfg.alpha0 * TS_S;
        let cap = (cfg.max_ticks / cfg.history_decimation as u64 + 1).min(MAX_HISTORY) as usize;
        Ok(RlsExperiment {
            cfg,
            exc,
            m433: [(); NC].map(|_| Rls::new(SVector::<f64, 2>::new(th1, 0.0), cfg.p0)),
            m431: [(); NC].map(|_| Rls::new(SVector::<f64, 3>::new(1.0, th1, 0.0), cfg.p0)),
            delay_whole: DELAY_OFFSETS.map(|o| (d + o).max(0.0).floor() as usize),
            delay_frac: DELAY_OFFSETS.map(|o| (d + o).max(0.0) - (d + o).max(0.0).floor()),
            best: ND / 2,
            u_hist: [0.0; U_HIST],
            r_hist: [0.0; U_HIST],
            exc_scale: 1.0,
            n: 0,
            valid: 0,
            last_tick: None,
            prev: None,
            err_var: [0.0; NC],
            err_n: [0; NC],
            stroke_rad: 0.0,
            stroke_sign: 0.0,
            ff_volts: 0.0,
            ref_angle_rad: 0.0,
            angle_rad: 0.0,
            window_count: 0,
            last_check: None,
            stable_windows: 0,
            history: Vec::with_capacity(cap),
            phase: Phase::Running,
            converged: false,
            warning: None,
            events: EventQueue::new(),
        })
    }

    /// Feed the fused gyro rate of `tick`; returns the command for this tick, V.
    pub fn handle_sample(&mut self, tick: u16, rate_rad_s: f64) -> f64 {
        if self.phase == Phase::Done {
            return 0.0;
        }
        if self
            .last_tick
            .is_some_and(|last| tick != last.wrapping_add(1))
        {
            // A tick gap: the regressors of the missing interval are unknown.
            self.valid = 0;
            self.prev = None;
        }
        self.last_tick = Some(tick);
        let y = rate_rad_s - self.cfg.offset_rad_s;
        if !y.is_finite() {
            return self.fail(RlsError::NonFinite);
        }
        let db = self.cfg.rate_deadband_rad_s;
        if let Some(p) = self.prev {
            // sgn y(n) must hold over the whole interval for (4.31)/(4.33) to apply
            if p.y.abs() > db
                && y.abs() > db
                && (p.y > 0.0) == (y > 0.0)
                && let Err(e) = self.update_models(&p, y)
            {
                return self.fail(e);
            }
        }
        // Stroke since the last stop (|y| in the deadband) or reversal (module docs).
        let sy = sgn(y);
        if y.abs() <= db || sy != self.stroke_sign {
            self.stroke_rad = 0.0;
            self.stroke_sign = if y.abs() <= db { 0.0 } else { sy };
        } else {
            self.stroke_rad += y.abs() * TS_S;
        }
        let r = self.exc_scale * self.exc.next_rad_s();
        let r_hold = r + self.cfg.angle_hold_gain_per_s * (self.ref_angle_rad - self.angle_rad);
        self.ref_angle_rad += r * TS_S;
        self.angle_rad += y * TS_S;
        let lim = self.cfg.u_limit_volts;
        let ff_target = self.friction_feedforward_volts(r);
        self.ff_volts += FF_SMOOTHING * (ff_target - self.ff_volts);
        let ff = self.ff_volts;
        let u = (self.cfg.gain_v_per_rad_s * (r_hold - y) + ff).clamp(-lim, lim);
        self.u_hist[(self.n % U_HIST as u64) as usize] = u;
        self.r_hist[(self.n % U_HIST as u64) as usize] = r;
        self.n += 1;
        self.valid += 1;
        let m_max = self.delay_whole.iter().copied().max().unwrap_or(0) as u64;
        self.prev = if self.valid > m_max + 2 {
            let at = |k: u64| self.u_hist[((self.n - 1 - k) % U_HIST as u64) as usize];
            let rat = |k: u64| self.r_hist[((self.n - 1 - k) % U_HIST as u64) as usize];
            // ζ_u: the command a noise-free loop would have given, ṙ/α0 (module docs)
            let dr = |k: u64| (rat(k) - rat(k + 1)) / (self.cfg.alpha0 * TS_S);
            let mut ud = [0.0; ND];
            let mut zu = [0.0; ND];
            for c in 0..ND {
                let (m, f) = (self.delay_whole[c] as u64, self.delay_frac[c]);
                ud[c] = (1.0 - f) * at(m) + f * at(m + 1);
                zu[c] = (1.0 - f) * dr(m) + f * dr(m + 1);
            }
            Some(Regressors {
                y,
                ud,
                sgn_y: sy,
                stroke_rad: self.stroke_rad,
                r: rat(0),
                zu,
            })
        } else {
            None
        };
        if self.n >= self.cfg.max_ticks {
            self.finish_not_converged();
            return 0.0;
        }
        u
    }

    /// The friction feed-forward for the excitation's rate `r` (without the angle hold), V:
    /// the chosen candidate's u_f once it has `GATE_MIN_UPDATES` updates (at most
    /// `FF_MAX_FRACTION` of the command limit), in the excitation's direction, ramped over
    /// `FF_RAMP_FRACTION` of its RMS. It is a pure feed-forward: nothing measured on the
    /// axis enters it but through u_f, so it closes no loop. (The caller smooths it with
    /// `FF_SMOOTHING`: the unsmoothed swing of 2·u_f at the excitation's zero crossings rang
    /// a resonant azimuth's load on its shaft at 17 Hz, the motor held by friction, until the
    /// gyro/resolver guard stopped it.)
    fn friction_feedforward_volts(&self, r: f64) -> f64 {
        if !self.cfg.friction_feedforward || self.m433[self.best].updates() < GATE_MIN_UPDATES {
            return 0.0;
        }
        let (_, uf) = self.params_433();
        if !uf.is_finite() || uf <= 0.0 {
            return 0.0;
        }
        let r0 = (FF_RAMP_FRACTION * self.exc_scale * self.cfg.excitation.rms_rad_s).max(1e-6);
        uf.min(FF_MAX_FRACTION * self.cfg.u_limit_volts) * (r / r0).clamp(-1.0, 1.0)
    }

    fn update_models(&mut self, p: &Regressors, y1: f64) -> Result<(), RlsError> {
        let (y0, s0, r0) = (p.y, p.sgn_y, p.r);
        // (4.33) on Δy, and (4.31) on y(n+1), for every gate the stroke passes and every
        // delay candidate
        for (g, &gate) in GATES_RAD.iter().enumerate() {
            if p.stroke_rad < gate {
                break;
            }
            for (d, &ud) in p.ud.iter().enumerate() {
                let c = g * ND + d;
                let e = self.m433[c].update_iv(
                    &SVector::<f64, 2>::new(ud, s0),
                    &SVector::<f64, 2>::new(p.zu[d], s0),
                    y1 - y0,
                )?;
                self.m431[c].update_iv(
                    &SVector::<f64, 3>::new(y0, ud, s0),
                    &SVector::<f64, 3>::new(r0, p.zu[d], s0),
                    y1,
                )?;
                if self.m433[c].updates() > ERR_WARMUP {
                    self.err_n[c] += 1;
                    self.err_var[c] += (e * e - self.err_var[c]) / self.err_n[c] as f64;
                }
            }
        }
        self.best = self.choose();
        let ticks = self.m433[self.best].updates();
        if ticks.is_multiple_of(self.cfg.history_decimation as u64)
            && self.history.len() < self.history.capacity()
        {
            let (alpha, uf) = self.params_433();
            let (_, beta, _) = self.params_431();
            self.history.push(RlsPoint {
                tick: ticks,
                alpha,
                uf_volts: uf,
                beta,
            });
        }
        self.window_count += 1;
        if self.window_count >= self.cfg.window_ticks {
            self.window_count = 0;
            self.check_convergence();
        }
        Ok(())
    }

    /// The smallest gate whose best delay's error variance is within `GATE_VAR_RATIO` of
    /// the lowest among the gates with enough data; the best delay within it.
    fn choose(&self) -> usize {
        let best_delay = |g: usize| {
            (0..ND)
                .map(|d| g * ND + d)
                .min_by(|&a, &b| self.err_var[a].total_cmp(&self.err_var[b]))
                .unwrap_or(g * ND)
        };
        let n0 = self.err_n[..ND].iter().copied().max().unwrap_or(0);
        let enough = |g: usize| {
            let n = self.err_n[g * ND..(g + 1) * ND]
                .iter()
                .copied()
                .min()
                .unwrap_or(0);
            g == 0 || (n >= GATE_MIN_UPDATES && n as f64 >= GATE_MIN_FRACTION * n0 as f64)
        };
        let mut vmin = f64::INFINITY;
        for g in (0..NG).filter(|&g| enough(g)) {
            vmin = vmin.min(self.err_var[best_delay(g)]);
        }
        (0..NG)
            .filter(|&g| enough(g))
            .find(|&g| self.err_var[best_delay(g)] <= GATE_VAR_RATIO * vmin)
            .map_or(best_delay(0), best_delay)
    }

    fn check_convergence(&mut self) {
        let (alpha, uf) = self.params_433();
        let tol = self.cfg.tol;
        let th1 = self.m433[self.best].theta()[0];
        let rel_std = (self.err_var[self.best] * self.m433[self.best].covariance()[(0, 0)]).sqrt()
            / th1.abs();
        let small = match self.last_check {
            Some((a0, u0)) => {
                (alpha - a0).abs() <= tol * alpha.abs()
                    && (uf - u0).abs() <= tol * uf.abs().max(0.1)
                    && rel_std <= tol
            }
            None => false,
        };
        self.last_check = Some((alpha, uf));
        self.stable_windows = if small { self.stable_windows + 1 } else { 0 };
        if self.stable_windows >= 2 && self.m433[self.best].updates() >= self.cfg.min_ticks {
            self.converged = true;
            self.phase = Phase::Done;
            self.check_warning(alpha);
            self.events.push(RlsEvent::Converged);
        }
    }

    fn check_warning(&mut self, alpha: f64) {
        if let Some(ra) = self.cfg.relay_alpha {
            let rel = (alpha - ra).abs() / ra.abs();
            if rel > self.cfg.warn_fraction {
                let w = AlphaMismatch {
                    relay_alpha: ra,
                    rls_alpha: alpha,
                    rel_diff: rel,
                };
                // The warning reaches the user as an event (the procedure words it in the
                // outcome's warnings); a log line per tune would repeat it, and flood a
                // population run's terminal.
                tracing::debug!(
                    relay_alpha = ra,
                    rls_alpha = alpha,
                    "relay and RLS disagree on alpha"
                );
                self.warning = Some(w);
                self.events.push(RlsEvent::Warning(w));
            }
        }
    }

    fn finish_not_converged(&mut self) {
        self.phase = Phase::Done;
        let (alpha, _) = self.params_433();
        self.check_warning(alpha);
        self.events
            .push(RlsEvent::Failed(RlsError::NotConverged(self.n)));
    }

    fn fail(&mut self, e: RlsError) -> f64 {
        self.phase = Phase::Done;
        self.events.push(RlsEvent::Failed(e));
        0.0
    }

    /// (α, u_f) from model (4.33): α = fs·θ1, u_f = −θ2/θ1, interpolated to the refined
    /// delay (module docs).
    fn params_433(&self) -> (f64, f64) {
        let (t, ok) = self.refined_offset();
        let g = self.best / ND;
        let p = |d: usize| {
            let th = self.m433[g * ND + d].theta();
            (FS_HZ * th[0], -th[1] / th[0])
        };
        if !ok {
            return p(self.best % ND);
        }
        // Lagrange weights at t ∈ [−1, 1] for the candidates at −½, 0, +½ samples.
        let w = [0.5 * t * (t - 1.0), 1.0 - t * t, 0.5 * t * (t + 1.0)];
        let (mut a, mut uf) = (0.0, 0.0);
        for (d, wd) in w.iter().enumerate() {
            let (ad, ud) = p(d);
            a += wd * ad;
            uf += wd * ud;
        }
        (a, uf)
    }

    /// Minimum of the parabola through the chosen gate's error variances, in units of the
    /// candidate spacing (½ sample), clamped to [−1, 1]; `false` if not convex.
    fn refined_offset(&self) -> (f64, bool) {
        let g = self.best / ND;
        let v = [
            self.err_var[g * ND],
            self.err_var[g * ND + 1],
            self.err_var[g * ND + 2],
        ];
        let n = self.err_n[g * ND..(g + 1) * ND]
            .iter()
            .copied()
            .min()
            .unwrap_or(0);
        let curv = v[0] - 2.0 * v[1] + v[2];
        // The variances of N samples scatter by ≈ √(2/N) relative (white residuals); the
        // curvature must stand out of that by `REFINE_MIN_CURVATURE`,
        // and the minimum must lie between the outer candidates, else the refinement is
        // not trusted (elevation with little sliding data: the parabola was flat).
        let scatter = v[1] * (2.0 / n.max(1) as f64).sqrt();
        if n < GATE_MIN_UPDATES
            || curv.partial_cmp(&(REFINE_MIN_CURVATURE * scatter))
                != Some(std::cmp::Ordering::Greater)
            || !v.iter().all(|x| x.is_finite())
        {
            return (0.0, false);
        }
        let t = 0.5 * (v[0] - v[2]) / curv;
        if t.abs() >= 1.0 {
            return (0.0, false);
        }
        (t, true)
    }

    /// (α, β, u_f) from model (4.31).
    fn params_431(&self) -> (f64, f64, f64) {
        let th = self.m431[self.best].theta();
        let beta = -FS_HZ * th[0].ln();
        let one_minus = 1.0 - th[0];
        let alpha = if one_minus.abs() > 1e-12 {
            beta * th[1] / one_minus
        } else {
            FS_HZ * th[1]
        };
        (alpha, beta, -th[2] / th[1])
    }

    fn refined_delay_s(&self) -> f64 {
        let (t, ok) = self.refined_offset();
        let (mid, spacing) = (1, DELAY_OFFSETS[1] - DELAY_OFFSETS[0]);
        let d = if ok {
            self.delay_whole[mid] as f64 + self.delay_frac[mid] + t * spacing
        } else {
            let c = self.best % ND;
            self.delay_whole[c] as f64 + self.delay_frac[c]
        };
        d * TS_S + TS_S / 2.0
    }

    pub fn poll_event(&mut self) -> Option<RlsEvent> {
        self.events.pop()
    }

    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// The current reference would-be estimate (α, u_f, β) — for live traces.
    pub fn estimates(&self) -> (f64, f64, f64) {
        let (a, uf) = self.params_433();
        let (_, b, _) = self.params_431();
        (a, uf, b)
    }

    /// Halve the excitation (e.g. near the elevation soft limits); `false` once it is below
    /// 1/8 of the configured RMS (nothing sensible left to identify with).
    pub fn reduce_excitation(&mut self) -> bool {
        if self.exc_scale <= 0.125 {
            return false;
        }
        self.exc_scale *= 0.5;
        true
    }

    /// Every candidate as (gate rad, step delay samples, α (4.33), u_f (4.33), error
    /// variance, updates) — for diagnostics.
    pub fn candidates(&self) -> [(f64, f64, f64, f64, f64, u64); NC] {
        std::array::from_fn(|c| {
            let (g, d) = (c / ND, c % ND);
            let th = self.m433[c].theta();
            (
                GATES_RAD[g],
                self.delay_whole[d] as f64 + self.delay_frac[d],
                FS_HZ * th[0],
                -th[1] / th[0],
                self.err_var[c],
                self.err_n[c],
            )
        })
    }

    pub fn rls_433(&self) -> &Rls<2> {
        &self.m433[self.best]
    }

    pub fn rls_431(&self) -> &Rls<3> {
        &self.m431[self.best]
    }

    /// The identified model so far (converged or not).
    pub fn result(&self) -> RlsResult {
        let (alpha, uf_volts) = self.params_433();
        let (alpha_431, beta, uf_431_volts) = self.params_431();
        let c = self.best;
        let beta_std = FS_HZ * (self.err_var[c] * self.m431[c].covariance()[(0, 0)].abs()).sqrt();
        let uf_std_volts = {
            let th = self.m433[c].theta();
            let g = SVector::<f64, 2>::new(th[1] / (th[0] * th[0]), -1.0 / th[0]);
            let var = self.err_var[c] * (g.transpose() * self.m433[c].covariance() * g)[(0, 0)];
            var.abs().sqrt()
        };
        RlsResult {
            alpha,
            beta,
            beta_std,
            uf_volts,
            uf_std_volts,
            alpha_431,
            uf_431_volts,
            converged: self.converged,
            ticks: self.m433[self.best].updates(),
            delay_s: self.refined_delay_s(),
            delay_refined: self.refined_offset().1,
            warning: self.warning,
            history: self.history.clone(),
        }
    }
}

fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact data from y = 2·x1 − 0.5·x2: RLS recovers θ to rounding (least squares identity).
    #[test]
    fn rls_recovers_exact_linear_model() {
        let mut rls = Rls::<2>::new(SVector::zeros(), 1e6);
        for i in 0..200 {
            let x1 = (i as f64 * 0.37).sin();
            let x2 = (i as f64 * 0.11).cos();
            let _ = rls
                .update(&SVector::<f64, 2>::new(x1, x2), 2.0 * x1 - 0.5 * x2)
                .unwrap();
        }
        assert!((rls.theta()[0] - 2.0).abs() < 1e-6);
        assert!((rls.theta()[1] + 0.5).abs() < 1e-6);
    }

    #[test]
    fn rls_reports_non_finite_data() {
        let mut rls = Rls::<2>::new(SVector::zeros(), 1.0);
        let r = rls.update(&SVector::<f64, 2>::new(f64::NAN, 1.0), 1.0);
        assert_eq!(r, Err(RlsError::NonFinite));
        assert!(
            Rls::<2>::new(SVector::zeros(), 1.0)
                .with_forgetting(1.5)
                .is_err()
        );
    }
}
