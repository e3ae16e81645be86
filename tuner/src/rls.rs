//! Recursive least squares (4.24–4.26) and the closed-loop RLS identification experiment
//! (thesis §4.3, MODEL.md §7.2).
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
//! The relay's L̂ can be off (Coulomb friction shortens the relay's apparent delay by up to
//! a sample on a pure-Coulomb plant), and a misaligned regressor biases α low. So both
//! models run for five delay candidates L̂ + {−1, −½, 0, ½, 1} samples in parallel (still
//! recursive, fixed memory) and the candidate with the smallest running variance of the
//! (4.33) prediction error is reported, together with its delay.

use nalgebra::{SMatrix, SVector};

use crate::excitation::{Excitation, ExcitationConfig, ExcitationError};
use crate::relay::RelayResult;
use hal::{FS_HZ, TS_S};

/// Delay candidates around the relay's L̂, samples (see the module docs).
const DELAY_OFFSETS: [f64; NC] = [-1.0, -0.5, 0.0, 0.5, 1.0];
const NC: usize = 5;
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
    /// Samples with |y(n)| ≤ this are not used for the update, rad/s. Near zero speed the
    /// Coulomb regressor sgn y(n) is meaningless (noise picks the sign; a stuck axis has
    /// Δy = 0 whatever |u| ≤ u_f): using them biases α low (−7 % at u_f = 1 V on the azimuth
    /// test plant). Use ≈ 3σ of the gyro noise; 0 still skips exact zeros (stuck, noise-free).
    pub rate_deadband_rad_s: f64,
    /// Initial guess of α (from the relay), (rad/s²)/V.
    pub alpha0: f64,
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
    /// The thesis' set-up from a relay result: P gain K = 0.5/K180 (Ziegler–Nichols P,
    /// Table 5.1: 6 dB gain margin, the bandwidth to follow a 1 Hz reference, still well
    /// damped), command limit min(10, us), delay L̂, α0 = α̂.
    pub fn from_relay(relay: &RelayResult, excitation: ExcitationConfig) -> Self {
        RlsConfig {
            gain_v_per_rad_s: 0.5 / relay.k180,
            u_limit_volts: relay.us_volts.min(10.0),
            delay_s: relay.delay_s,
            offset_rad_s: 0.0,
            excitation,
            rate_deadband_rad_s: 0.0,
            alpha0: relay.alpha_hat,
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
    /// Coulomb level from model (4.33), V.
    pub uf_volts: f64,
    /// α and u_f from model (4.31).
    pub alpha_431: f64,
    pub uf_431_volts: f64,
    pub converged: bool,
    pub ticks: u64,
    /// Effective loop delay of the delay candidate that fits best, s.
    pub delay_s: f64,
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

/// The closed-loop RLS experiment, one sample per tick.
#[derive(Debug, Clone)]
pub struct RlsExperiment {
    cfg: RlsConfig,
    exc: Excitation,
    m433: [Rls<2>; NC],
    m431: [Rls<3>; NC],
    delay_whole: [usize; NC],
    delay_frac: [f64; NC],
    /// Candidate with the smallest (4.33) prediction-error variance.
    best: usize,
    u_hist: [f64; U_HIST],
    /// Number of commands issued (index of the next one).
    n: u64,
    /// Consecutive commands since the last gap.
    valid: u64,
    last_tick: Option<u16>,
    /// Regressors of the previous tick: (y, u_d per candidate, sgn y).
    prev: Option<(f64, [f64; NC], f64)>,
    err_var: [f64; NC],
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
        let exc = Excitation::new(cfg.excitation)?;
        let th1 = cfg.alpha0 * TS_S;
        let cap = (cfg.max_ticks / cfg.history_decimation as u64 + 1).min(MAX_HISTORY) as usize;
        Ok(RlsExperiment {
            cfg,
            exc,
            m433: [(); NC].map(|_| Rls::new(SVector::<f64, 2>::new(th1, 0.0), cfg.p0)),
            m431: [(); NC].map(|_| Rls::new(SVector::<f64, 3>::new(1.0, th1, 0.0), cfg.p0)),
            delay_whole: DELAY_OFFSETS.map(|o| (d + o).max(0.0).floor() as usize),
            delay_frac: DELAY_OFFSETS.map(|o| (d + o).max(0.0) - (d + o).max(0.0).floor()),
            best: NC / 2,
            u_hist: [0.0; U_HIST],
            n: 0,
            valid: 0,
            last_tick: None,
            prev: None,
            err_var: [0.0; NC],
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
        if let Some((y0, ud0, s0)) = self.prev {
            let db = self.cfg.rate_deadband_rad_s;
            // sgn y(n) must hold over the whole interval for (4.31)/(4.33) to apply
            if y0.abs() > db && y.abs() > db && (y0 > 0.0) == (y > 0.0) {
                if let Err(e) = self.update_models(y0, &ud0, s0, y) {
                    return self.fail(e);
                }
            }
        }
        let r = self.exc.next_rad_s();
        let lim = self.cfg.u_limit_volts;
        let u = (self.cfg.gain_v_per_rad_s * (r - y)).clamp(-lim, lim);
        self.u_hist[(self.n % U_HIST as u64) as usize] = u;
        self.n += 1;
        self.valid += 1;
        let m_max = self.delay_whole.iter().copied().max().unwrap_or(0) as u64;
        self.prev = if self.valid > m_max + 1 {
            let at = |k: u64| self.u_hist[((self.n - 1 - k) % U_HIST as u64) as usize];
            let mut ud = [0.0; NC];
            for (c, v) in ud.iter_mut().enumerate() {
                let (m, f) = (self.delay_whole[c] as u64, self.delay_frac[c]);
                *v = (1.0 - f) * at(m) + f * at(m + 1);
            }
            Some((y, ud, sgn(y)))
        } else {
            None
        };
        if self.n >= self.cfg.max_ticks {
            self.finish_not_converged();
            return 0.0;
        }
        u
    }

    fn update_models(
        &mut self,
        y0: f64,
        ud0: &[f64; NC],
        s0: f64,
        y1: f64,
    ) -> Result<(), RlsError> {
        // (4.33) on Δy, and (4.31) on y(n+1), for every delay candidate
        for (c, &ud) in ud0.iter().enumerate() {
            let e = self.m433[c].update(&SVector::<f64, 2>::new(ud, s0), y1 - y0)?;
            self.m431[c].update(&SVector::<f64, 3>::new(y0, ud, s0), y1)?;
            let k = self.m433[c].updates() as f64;
            self.err_var[c] += (e * e - self.err_var[c]) / k;
        }
        let mut best = 0;
        for c in 1..NC {
            if self.err_var[c] < self.err_var[best] {
                best = c;
            }
        }
        self.best = best;
        let ticks = self.m433[self.best].updates();
        if ticks % self.cfg.history_decimation as u64 == 0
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
                tracing::warn!(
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

    /// (α, u_f) from model (4.33): α = fs·θ1, u_f = −θ2/θ1.
    fn params_433(&self) -> (f64, f64) {
        let th = self.m433[self.best].theta();
        (FS_HZ * th[0], -th[1] / th[0])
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
        RlsResult {
            alpha,
            beta,
            uf_volts,
            alpha_431,
            uf_431_volts,
            converged: self.converged,
            ticks: self.m433[self.best].updates(),
            delay_s: (self.delay_whole[self.best] as f64 + self.delay_frac[self.best]) * TS_S
                + TS_S / 2.0,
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

/// A small fixed-capacity FIFO of events (no allocation per tick).
#[derive(Debug, Clone)]
pub(crate) struct EventQueue<T> {
    buf: [Option<T>; 8],
    head: usize,
    len: usize,
}

impl<T> EventQueue<T> {
    pub(crate) fn new() -> Self {
        EventQueue {
            buf: Default::default(),
            head: 0,
            len: 0,
        }
    }

    /// Push; when full the oldest event is dropped (callers poll every tick).
    pub(crate) fn push(&mut self, ev: T) {
        if self.len == self.buf.len() {
            self.pop();
        }
        let idx = (self.head + self.len) % self.buf.len();
        self.buf[idx] = Some(ev);
        self.len += 1;
    }

    pub(crate) fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let ev = self.buf[self.head].take();
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        ev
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

    #[test]
    fn event_queue_is_fifo_and_bounded() {
        let mut q = EventQueue::new();
        for i in 0..10 {
            q.push(i);
        }
        assert_eq!(q.pop(), Some(2));
        let mut rest = 0;
        while q.pop().is_some() {
            rest += 1;
        }
        assert_eq!(rest, 7);
    }
}
