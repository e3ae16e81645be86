//! Frequency response analyser (thesis §4.1, (4.1)–(4.8)), sans-IO.
//!
//! A sine is added to the control signal with the loop closed; the measured output y and the
//! control signal actually applied u are correlated with sin/cos over a whole number of
//! periods of each test frequency, (4.5)–(4.6), giving the amplitude (4.7) and phase (4.8) of
//! both, hence G(jω) = Y/U of the plant from the injection point (with the controller output
//! in place of y, −Y/X is the loop transfer function (4.2)).
//!
//! Each frequency is adjusted so that exactly `m` periods span exactly `n` samples; the
//! correlation over those `n` samples ([`crate::correlator`], the delay probe's too) then
//! rejects DC and every other harmonic of the window exactly. The plan and the result vector are allocated in [`Fra::new`]; the per-tick
//! path allocates nothing.
//!
//! Tick protocol: at tick n call [`Fra::handle_sample`]`(tick, y(n), u(n−1))` where u(n−1) is
//! the total control signal sent on the previous tick (controller output plus the previous
//! injection, after any clamping); it returns the injection to add at tick n. A caller that
//! knows a sample was saturated (u at its limit, the gyro at the end of its range) passes it
//! to [`Fra::handle_sample_flagged`]: the point is then marked [`FraPoint::saturated`].
//!
//! Per point, besides the whole-window estimate, each half of the window is fitted on its own
//! (sine, cosine and a constant, least squares): the two halves' responses differ by
//! [`FraPoint::half_mismatch`], and a point whose halves differ by more than the noise allows
//! has not settled ([`FraPoint::settled`], docs/MODEL.md §7.6). The phase is unwrapped along
//! frequency from the point of highest coherence outwards ([`unwrap_phase`]).

use nalgebra::Complex;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::correlator::{SineBins, SineReference};

/// FRA settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FraConfig {
    pub fs_hz: f64,
    /// Injected sine amplitude, volts of control signal.
    pub amplitude_volts: f64,
    pub f_min_hz: f64,
    /// Must be below the Nyquist frequency fs/2.
    pub f_max_hz: f64,
    /// Number of log-spaced test frequencies.
    pub points: usize,
    /// Settling before each measurement: at least this many periods …
    pub settle_periods: f64,
    /// … and at least this long.
    pub settle_min_s: f64,
    /// Correlation window: at least this many whole periods …
    pub measure_periods: u32,
    /// … and at least this long.
    pub measure_min_s: f64,
    /// If set, the injection at frequency f is cut to `max_step_volts / (2·sin(π·f/fs))`, so
    /// the sine's step from one tick to the next stays below this (V): a larger D/A step
    /// saturates the drive's current-loop reference for part of the tick and adds lag
    /// (docs/MODEL.md §7.6). `None`: the full amplitude at every frequency.
    #[serde(default)]
    pub max_step_volts: Option<f64>,
    /// If set, the amplitude rises in proportion to f above this frequency (Hz), up to
    /// `amplitude_max_volts`: the plant's gain falls as 1/f, so the output stays above the
    /// gyro noise (a constant-velocity profile).
    #[serde(default)]
    pub rise_above_hz: Option<f64>,
    #[serde(default)]
    pub amplitude_max_volts: Option<f64>,
    /// The window is also at least f·this long (s per Hz): longer windows where the signal
    /// is small (0: off).
    #[serde(default)]
    pub measure_s_per_hz: f64,
}

impl Default for FraConfig {
    fn default() -> Self {
        FraConfig {
            fs_hz: hal::FS_HZ,
            amplitude_volts: 0.5,
            f_min_hz: 1.0,
            f_max_hz: 100.0,
            points: 16,
            settle_periods: 4.0,
            settle_min_s: 0.05,
            measure_periods: 4,
            measure_min_s: 0.1,
            max_step_volts: None,
            rise_above_hz: None,
            amplitude_max_volts: None,
            measure_s_per_hz: 0.0,
        }
    }
}

/// One measured frequency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FraPoint {
    /// The exact test frequency (adjusted to whole periods in whole samples).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub freq_hz: f64,
    /// 20·log10|Y/U|.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub gain_db: f64,
    /// arg(Y/U), unwrapped along frequency from the point of highest coherence outwards, that
    /// point in (−360°, 0°] (a lag plant) unless [`unwrap_phase`] was given a reference.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub phase_deg: f64,
    /// Share of the signals' variance explained by the test sinusoid (min over y and u),
    /// 1 for a clean linear response, → 0 when noise or nonlinearity dominates.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub coherence: f64,
    /// Y/U, real part.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub re: f64,
    /// Y/U, imaginary part.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub im: f64,
    /// Injected amplitude at this point, V.
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub amplitude_volts: f64,
    /// Settling discarded before the correlation window, s, and in periods of the test
    /// frequency.
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub settle_s: f64,
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub settle_periods: f64,
    /// Correlation window, s (a whole number of periods).
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub measure_s: f64,
    /// |G₁ − G₂|/|G|: the responses fitted on the first and the second half of the window.
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub half_mismatch: f64,
    /// What the noise allows for [`half_mismatch`](Self::half_mismatch) (0.05 plus three
    /// standard deviations of the difference, estimated from the fit residuals; at most 0.3).
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub settle_tolerance: f64,
    /// The halves agree within the tolerance: the point had settled.
    #[serde(default)]
    pub settled: bool,
    /// Samples inside the window flagged saturated by the caller.
    #[serde(default)]
    pub saturated_ticks: u64,
    /// Any sample of the window was saturated: the point is not a linear response and is
    /// excluded from fits.
    #[serde(default)]
    pub saturated: bool,
    /// Relative standard error of Y/U from the whole-window fit residuals: it shrinks as
    /// the window grows, where [`coherence`](Self::coherence) (a share of variance) does not
    /// (NaN in results written before it was recorded).
    #[serde(
        default = "crate::serde_float::nan",
        deserialize_with = "crate::serde_float::nan_if_null"
    )]
    pub rel_se: f64,
}

impl FraPoint {
    /// A clean measurement of response `g` at `freq_hz` (coherence 1, settled, both window
    /// halves alike), for tests.
    #[cfg(test)]
    pub(crate) fn clean(freq_hz: f64, g: Complex<f64>) -> FraPoint {
        FraPoint {
            freq_hz,
            gain_db: 20.0 * g.norm().log10(),
            phase_deg: g.arg().to_degrees(),
            coherence: 1.0,
            re: g.re,
            im: g.im,
            amplitude_volts: 0.5,
            settle_s: 0.1,
            settle_periods: 4.0,
            measure_s: 0.5,
            half_mismatch: 0.0,
            settle_tolerance: 0.05,
            settled: true,
            saturated_ticks: 0,
            saturated: false,
            rel_se: 0.0,
        }
    }

    /// Y/U as a complex number.
    pub fn response(&self) -> Complex<f64> {
        Complex::new(self.re, self.im)
    }

    /// Coherent (≥ `min_coherence`), settled and unsaturated: fit for a model comparison.
    pub fn usable(&self, min_coherence: f64) -> bool {
        self.coherence >= min_coherence && self.settled && !self.saturated
    }
}

/// Re-unwrap the phases of `points` (ascending frequency) along the list, starting at the
/// point of highest coherence among the unsaturated ones and going outwards in both
/// directions, each point within ±180° of its neighbour towards the start. The start point's
/// branch is the one nearest `reference_deg(f)` if given (e.g. the identified model's phase),
/// else the one in (−360°, 0°] (the phase of a lag plant). Allocation-free.
pub fn unwrap_phase(points: &mut [FraPoint], reference_deg: Option<&dyn Fn(f64) -> f64>) {
    let best = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.coherence.is_finite())
        .max_by(|(_, a), (_, b)| {
            (!a.saturated, a.coherence)
                .partial_cmp(&(!b.saturated, b.coherence))
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .map(|(i, _)| i);
    let Some(b) = best else { return };
    let raw = |p: &FraPoint| p.im.atan2(p.re).to_degrees();
    let start = raw(&points[b]);
    let anchored = match reference_deg.map(|r| r(points[b].freq_hz)) {
        Some(r) if r.is_finite() => r + wrap_deg(start - r),
        _ => {
            let mut v = start;
            while v > 0.0 {
                v -= 360.0;
            }
            while v <= -360.0 {
                v += 360.0;
            }
            v
        }
    };
    points[b].phase_deg = anchored;
    for i in (b + 1)..points.len() {
        let prev = points[i - 1].phase_deg;
        points[i].phase_deg = prev + wrap_deg(raw(&points[i]) - prev);
    }
    for i in (0..b).rev() {
        let next = points[i + 1].phase_deg;
        points[i].phase_deg = next + wrap_deg(raw(&points[i]) - next);
    }
}

/// The default sweep of `eodtune fra` and `tune --fra` on one axis (docs/MODEL.md §7.6):
/// 5–100 Hz at 10 points per octave, the loop biased to slide at ±0.05 rad/s. Azimuth: 0.5 V
/// rising ∝ f above 20 Hz to 2.5 V, the D/A step per tick held to 0.8 V (0.70 V at 100 Hz),
/// windows of at least f·0.03 s (its gain is 1.36/ω, the gyro noise 0.9 mrad/s RMS);
/// elevation: 0.4 V (its PWM saturates at ≈ 2 V; larger D/A steps slew its current loop),
/// windows of at least f·0.01 s, the bias reversed before the angle leaves ±0.04 rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepDefaults {
    pub config: FraConfig,
    pub f_min_hz: f64,
    pub f_max_hz: f64,
    pub points_per_octave: f64,
    pub bias_rad_s: f64,
    pub angle_budget_rad: f64,
}

impl SweepDefaults {
    pub fn for_axis(axis: hal::Axis) -> Self {
        let base = FraConfig {
            amplitude_volts: 0.5,
            settle_periods: 4.0,
            settle_min_s: 0.1,
            measure_periods: 4,
            measure_min_s: 0.25,
            ..FraConfig::default()
        };
        let (config, budget) = match axis {
            hal::Axis::Az => (
                FraConfig {
                    rise_above_hz: Some(20.0),
                    amplitude_max_volts: Some(2.5),
                    max_step_volts: Some(0.8),
                    measure_s_per_hz: 0.03,
                    ..base
                },
                f64::INFINITY,
            ),
            hal::Axis::El => (
                FraConfig {
                    amplitude_volts: 0.4,
                    measure_s_per_hz: 0.01,
                    ..base
                },
                0.04,
            ),
        };
        SweepDefaults {
            config,
            f_min_hz: 5.0,
            f_max_hz: 100.0,
            points_per_octave: 10.0,
            bias_rad_s: 0.05,
            angle_budget_rad: budget,
        }
    }
}

/// Log-spaced test frequencies from `f_min_hz` to `f_max_hz` (both included) with at least
/// `per_octave` points per octave; empty for a non-positive or non-finite input.
pub fn log_frequencies(f_min_hz: f64, f_max_hz: f64, per_octave: f64) -> Vec<f64> {
    if !(f_min_hz > 0.0
        && f_max_hz >= f_min_hz
        && per_octave > 0.0
        && f_max_hz.is_finite()
        && per_octave.is_finite())
    {
        return Vec::new();
    }
    let octaves = (f_max_hz / f_min_hz).log2();
    let steps = (octaves * per_octave).ceil().clamp(1.0, 10_000.0) as usize;
    if octaves == 0.0 {
        return vec![f_min_hz];
    }
    (0..=steps)
        .map(|i| f_min_hz * (f_max_hz / f_min_hz).powf(i as f64 / steps as f64))
        .collect()
}

/// An angle in degrees mapped into (−180°, 180°].
fn wrap_deg(x: f64) -> f64 {
    crate::analysis::wrap_pi(x.to_radians()).to_degrees()
}

/// Errors of the configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FraError {
    #[error("invalid FRA setting {name} = {value}")]
    InvalidConfig { name: &'static str, value: f64 },
}

#[derive(Debug, Clone, Copy)]
struct Plan {
    freq_hz: f64,
    /// The window: whole periods in whole samples.
    reference: SineReference,
    settle: u64,
    amp: f64,
}

impl Plan {
    /// Samples in the window.
    fn n(&self) -> u64 {
        self.reference.samples()
    }
}

/// Least-squares fit of x ≈ a·sin + b·cos + d over part of a window.
#[derive(Debug, Clone, Copy, Default)]
struct HalfFit {
    ss: f64,
    sc: f64,
    cc: f64,
    s: f64,
    c: f64,
    n: f64,
    xs: f64,
    xc: f64,
    x: f64,
}

impl HalfFit {
    fn add(&mut self, x: f64, s: f64, c: f64) {
        self.ss += s * s;
        self.sc += s * c;
        self.cc += c * c;
        self.s += s;
        self.c += c;
        self.n += 1.0;
        self.xs += x * s;
        self.xc += x * c;
        self.x += x;
    }

    /// The phasor a + j·b (as the whole-window estimate), or `None` if singular.
    fn phasor(&self) -> Option<Complex<f64>> {
        let m = nalgebra::Matrix3::new(
            self.ss, self.sc, self.s, self.sc, self.cc, self.c, self.s, self.c, self.n,
        );
        let v = m.try_inverse()? * nalgebra::Vector3::new(self.xs, self.xc, self.x);
        (v[0].is_finite() && v[1].is_finite()).then(|| Complex::new(v[0], v[1]))
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    /// The correlation (4.5)–(4.6) of y and u.
    bins: SineBins,
    y1: f64,
    y2: f64,
    u1: f64,
    u2: f64,
    ny: u64,
    nu: u64,
    /// Half fits: y first half, y second half, u first half, u second half.
    halves: [HalfFit; 4],
    saturated: u64,
}

/// The analyser state machine.
#[derive(Debug, Clone)]
pub struct Fra {
    cfg: FraConfig,
    plan: Vec<Plan>,
    results: Vec<FraPoint>,
    idx: usize,
    k: u64,
    prev_k: Option<u64>,
    acc: Acc,
    last_tick: Option<u16>,
    /// The last rate sample, for filling in one lost tick.
    last_y: f64,
    restarts: u64,
}

/// The longest run of lost ticks a point is filled across instead of restarting.
const MAX_FILLED_GAP: u16 = 3;

impl Fra {
    /// Plan the sweep. Errors on a non-physical configuration.
    pub fn new(cfg: FraConfig) -> Result<Self, FraError> {
        let bad = |name: &'static str, value: f64| Err(FraError::InvalidConfig { name, value });
        if !(cfg.fs_hz.is_finite() && cfg.fs_hz > 0.0) {
            return bad("fs_hz", cfg.fs_hz);
        }
        if !(cfg.amplitude_volts.is_finite() && cfg.amplitude_volts > 0.0) {
            return bad("amplitude_volts", cfg.amplitude_volts);
        }
        if !(cfg.f_min_hz.is_finite() && cfg.f_min_hz > 0.0) {
            return bad("f_min_hz", cfg.f_min_hz);
        }
        if !(cfg.f_max_hz.is_finite()
            && cfg.f_max_hz >= cfg.f_min_hz
            && cfg.f_max_hz < 0.45 * cfg.fs_hz)
        {
            return bad("f_max_hz", cfg.f_max_hz);
        }
        if cfg.points == 0 || cfg.points > 10_000 {
            return bad("points", cfg.points as f64);
        }
        if cfg.measure_periods == 0 {
            return bad("measure_periods", 0.0);
        }
        for (name, v) in [
            ("settle_periods", cfg.settle_periods),
            ("settle_min_s", cfg.settle_min_s),
            ("measure_min_s", cfg.measure_min_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v);
            }
        }
        let freqs: Vec<f64> = (0..cfg.points)
            .map(|i| {
                if cfg.points == 1 {
                    cfg.f_min_hz
                } else {
                    cfg.f_min_hz
                        * (cfg.f_max_hz / cfg.f_min_hz).powf(i as f64 / (cfg.points - 1) as f64)
                }
            })
            .collect();
        Self::with_frequencies(cfg, &freqs)
    }

    /// Sweep the given frequencies (Hz, each in (0, 0.45·fs), in the given order) instead of
    /// the log-spaced list; `f_min_hz`, `f_max_hz` and `points` of `cfg` are ignored.
    pub fn with_frequencies(cfg: FraConfig, freqs_hz: &[f64]) -> Result<Self, FraError> {
        let periods = cfg.measure_periods.max(1);
        let points: Vec<(f64, u32)> = freqs_hz.iter().map(|&f| (f, periods)).collect();
        Self::with_windows(cfg, &points)
    }

    /// Like [`Fra::with_frequencies`], each frequency (Hz) with its own least number of
    /// whole periods in the correlation window (`cfg.measure_periods` is ignored; the
    /// window is still at least `measure_min_s` and `measure_s_per_hz`·f long).
    pub fn with_windows(
        cfg: FraConfig,
        points_hz_periods: &[(f64, u32)],
    ) -> Result<Self, FraError> {
        if points_hz_periods.is_empty() {
            return Err(FraError::InvalidConfig {
                name: "points",
                value: 0.0,
            });
        }
        for (name, v) in [
            ("max_step_volts", cfg.max_step_volts),
            ("rise_above_hz", cfg.rise_above_hz),
            ("amplitude_max_volts", cfg.amplitude_max_volts),
            ("measure_s_per_hz", Some(cfg.measure_s_per_hz + 1.0)),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(FraError::InvalidConfig { name, value: v });
            }
        }
        let mut plan = Vec::with_capacity(points_hz_periods.len());
        for &(f, periods) in points_hz_periods {
            if !(f.is_finite() && f > 0.0 && f < 0.45 * cfg.fs_hz) {
                return Err(FraError::InvalidConfig {
                    name: "freq_hz",
                    value: f,
                });
            }
            let min_s = cfg.measure_min_s.max(cfg.measure_s_per_hz * f);
            if periods == 0 {
                return Err(FraError::InvalidConfig {
                    name: "measure_periods",
                    value: 0.0,
                });
            }
            let m = f64::from(periods).max((min_s * f).ceil()) as u64;
            let n = ((m as f64) * cfg.fs_hz / f).round().max(3.0) as u64;
            let reference = SineReference::new(m, n).ok_or(FraError::InvalidConfig {
                name: "freq_hz",
                value: f,
            })?;
            let freq_hz = m as f64 * cfg.fs_hz / n as f64;
            let settle = (cfg.settle_periods * cfg.fs_hz / freq_hz)
                .max(cfg.settle_min_s * cfg.fs_hz)
                .max(1.0)
                .ceil() as u64;
            let mut amp = cfg.amplitude_volts;
            if let Some(f0) = cfg.rise_above_hz {
                amp *= (freq_hz / f0).max(1.0);
            }
            if let Some(a) = cfg.amplitude_max_volts {
                amp = amp.min(a.max(cfg.amplitude_volts));
            }
            if let Some(step) = cfg.max_step_volts {
                amp = amp.min(step / (2.0 * (PI * freq_hz / cfg.fs_hz).sin()));
            }
            plan.push(Plan {
                freq_hz,
                reference,
                settle,
                amp,
            });
        }
        Ok(Fra {
            cfg,
            results: Vec::with_capacity(plan.len()),
            plan,
            idx: 0,
            k: 0,
            prev_k: None,
            acc: Acc::default(),
            last_tick: None,
            last_y: f64::NAN,
            restarts: 0,
        })
    }

    /// All test frequencies, Hz (as adjusted).
    pub fn frequencies_hz(&self) -> impl Iterator<Item = f64> + '_ {
        self.plan.iter().map(|p| p.freq_hz)
    }

    /// Ticks the whole sweep takes without interruptions.
    pub fn total_ticks(&self) -> u64 {
        self.plan.iter().map(|p| p.settle + p.n()).sum::<u64>() + 1
    }

    pub fn is_done(&self) -> bool {
        self.idx >= self.plan.len()
    }

    /// Finished points so far.
    pub fn results(&self) -> &[FraPoint] {
        &self.results
    }

    /// Index of the point being measured (= the number finished).
    pub fn point_index(&self) -> usize {
        self.idx
    }

    /// Ticks the current point still takes (settling and window), 0 once done.
    pub fn current_point_ticks(&self) -> u64 {
        self.plan
            .get(self.idx)
            .map_or(0, |p| (p.settle + p.n()).saturating_sub(self.k))
    }

    /// Add `ticks` of settling to the current point if its window has not begun (a caller
    /// that has just disturbed the loop, e.g. reversed a rate bias). Returns whether it did.
    pub fn extend_settle(&mut self, ticks: u64) -> bool {
        let k = self.k;
        match self.plan.get_mut(self.idx) {
            Some(p) if k < p.settle => {
                p.settle += ticks;
                true
            }
            _ => false,
        }
    }

    /// Unwrap the finished points' phases with a reference (see [`unwrap_phase`]).
    pub fn unwrap_with(&mut self, reference_deg: &dyn Fn(f64) -> f64) {
        unwrap_phase(&mut self.results, Some(reference_deg));
    }

    /// The finished points, taken out.
    pub fn into_results(self) -> Vec<FraPoint> {
        self.results
    }

    /// How often a point was restarted (tick gap or non-finite sample).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    fn restart_point(&mut self) {
        self.k = 0;
        self.prev_k = None;
        self.acc = Acc::default();
        self.restarts += 1;
    }

    /// One tick: `y` = y(n), `u_applied` = the total control signal applied at tick n−1.
    /// Returns the injection (volts) to add to the control signal at tick n; 0 once done.
    pub fn handle_sample(&mut self, tick: u16, y: f64, u_applied: f64) -> f64 {
        self.handle_sample_flagged(tick, y, u_applied, false)
    }

    /// [`handle_sample`](Self::handle_sample) with `saturated`: y(n) or u(n−1) was at a
    /// limit (counted if either falls inside the window).
    pub fn handle_sample_flagged(
        &mut self,
        tick: u16,
        y: f64,
        u_applied: f64,
        saturated: bool,
    ) -> f64 {
        if self.is_done() {
            return 0.0;
        }
        let step = self.last_tick.map_or(1, |t| tick.wrapping_sub(t));
        self.last_tick = Some(tick);
        let finite = y.is_finite() && u_applied.is_finite();
        if finite
            && (2..=MAX_FILLED_GAP + 1).contains(&step)
            && self.prev_k.is_some()
            && self.last_y.is_finite()
        {
            // Up to MAX_FILLED_GAP lost ticks (dropped frames): the D/A held the command and
            // the rate is filled in on the line between the samples either side, so a point
            // survives them (its error is ~gap/n of one sample) instead of restarting — a
            // restart per lost frame never let a long window end, and at 2 % random loss two
            // frames in a row go missing about once in 2500 ticks: an 8 s check window
            // restarted until the tune's 60 s budget ran out.
            for j in 1..step {
                let f = f64::from(j) / f64::from(step);
                self.take(self.last_y + f * (y - self.last_y), u_applied, saturated);
                if self.is_done() {
                    return 0.0;
                }
            }
        } else if step != 1 || !finite {
            self.restart_point();
        }
        self.last_y = y;
        self.take(y, u_applied, saturated)
    }

    /// One sample into the current point (see [`Self::handle_sample_flagged`]).
    fn take(&mut self, y: f64, u_applied: f64, saturated: bool) -> f64 {
        let p = self.plan[self.idx];
        let win = p.settle..p.settle + p.n();
        let mid = p.settle + p.n() / 2;
        // u(n−1) belongs to the previous index.
        if let Some(pk) = self.prev_k {
            if win.contains(&pk) {
                let (s, c) = p.reference.sin_cos(pk);
                let a = &mut self.acc;
                a.bins.add_u(u_applied, (s, c));
                a.u1 += u_applied;
                a.u2 += u_applied * u_applied;
                a.nu += 1;
                a.halves[2 + usize::from(pk >= mid)].add(u_applied, s, c);
                if saturated {
                    a.saturated += 1;
                }
            }
            if pk + 1 == p.settle + p.n() {
                self.finish_point(&p);
                if self.is_done() {
                    return 0.0;
                }
                self.k = 0;
                self.acc = Acc::default();
            }
        }
        let p = self.plan[self.idx];
        let k = self.k;
        let (s, c) = p.reference.sin_cos(k);
        if (p.settle..p.settle + p.n()).contains(&k) {
            let a = &mut self.acc;
            a.bins.add_y(y, (s, c));
            a.y1 += y;
            a.y2 += y * y;
            a.ny += 1;
            a.halves[usize::from(k >= p.settle + p.n() / 2)].add(y, s, c);
            if saturated {
                a.saturated += 1;
            }
        }
        self.prev_k = Some(k);
        self.k += 1;
        p.amp * s
    }

    fn finish_point(&mut self, p: &Plan) {
        // (4.5)–(4.8): x·sin and x·cos averaged over whole periods give A/2·cos φ, A/2·sin φ;
        // as a phasor X = 2/n·Σ x(k)·(sin + j·cos)(ωk), so Y/U carries gain and phase.
        let a = self.acc;
        let n = p.n() as f64;
        let yph = a.bins.y() * (2.0 / n);
        let uph = a.bins.u() * (2.0 / n);
        let g = a
            .bins
            .response()
            .unwrap_or(Complex::new(f64::NAN, f64::NAN));
        let coh = |ph: Complex<f64>, s1: f64, s2: f64| {
            let var = s2 / n - (s1 / n) * (s1 / n);
            if var > 0.0 {
                (ph.norm_sqr() / 2.0 / var).min(1.0)
            } else {
                0.0
            }
        };
        let coherence = coh(yph, a.y1, a.y2).min(coh(uph, a.u1, a.u2));
        // Settling: the two halves' responses, and what the residual noise allows between
        // them (each half phasor's components have variance ≈ 2σ²/n_h, σ² the residual
        // variance of the whole-window fit).
        let resid = |ph: Complex<f64>, s1: f64, s2: f64| {
            (s2 / n - (s1 / n) * (s1 / n) - ph.norm_sqr() / 2.0).max(0.0)
        };
        let n_h = (n / 2.0).max(1.0);
        let rel = |ph: Complex<f64>, var: f64| 2.0 * var.sqrt() / (n_h.sqrt() * ph.norm());
        let rel_y = rel(yph, resid(yph, a.y1, a.y2));
        let rel_u = rel(uph, resid(uph, a.u1, a.u2));
        let tol = (0.05 + 3.0 * std::f64::consts::SQRT_2 * rel_y.hypot(rel_u)).min(0.3);
        let half = |y: &HalfFit, u: &HalfFit| Some(y.phasor()? / u.phasor()?);
        let mismatch = match (
            half(&a.halves[0], &a.halves[2]),
            half(&a.halves[1], &a.halves[3]),
        ) {
            (Some(g1), Some(g2)) => (g1 - g2).norm() / g.norm(),
            _ => f64::INFINITY,
        };
        let settled = mismatch.is_finite() && mismatch <= tol;
        let fs = self.cfg.fs_hz;
        self.results.push(FraPoint {
            freq_hz: p.freq_hz,
            gain_db: 20.0 * g.norm().log10(),
            phase_deg: g.arg().to_degrees(),
            coherence,
            re: g.re,
            im: g.im,
            amplitude_volts: p.amp,
            settle_s: p.settle as f64 / fs,
            settle_periods: p.settle as f64 * p.freq_hz / fs,
            measure_s: p.n() as f64 / fs,
            half_mismatch: mismatch,
            settle_tolerance: tol,
            settled,
            saturated_ticks: a.saturated,
            saturated: a.saturated > 0,
            // A half's relative standard deviation is `rel`; the whole window's is half of it
            // (twice the samples), for Y and U in quadrature.
            rel_se: 0.5 * rel_y.hypot(rel_u),
        });
        unwrap_phase(&mut self.results, None);
        self.idx += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_has_whole_periods_below_nyquist() {
        let fra = Fra::new(FraConfig::default()).unwrap();
        for p in &fra.plan {
            assert!(
                (p.reference.periods() as f64 * 512.0 / p.n() as f64 - p.freq_hz).abs() < 1e-12
            );
            assert!(p.freq_hz < 256.0);
        }
        let f: Vec<f64> = fra.frequencies_hz().collect();
        assert!((f[0] - 1.0).abs() < 0.01 && (f[f.len() - 1] - 100.0).abs() < 1.0);
        assert!(
            Fra::new(FraConfig {
                f_max_hz: 300.0,
                ..Default::default()
            })
            .is_err()
        );
        assert!(
            Fra::new(FraConfig {
                amplitude_volts: f64::NAN,
                ..Default::default()
            })
            .is_err()
        );
    }

    /// A tick gap or a NaN restarts the current point; the result is unaffected.
    #[test]
    fn gap_restarts_the_point() {
        let cfg = FraConfig::default();
        let mut fra = Fra::with_frequencies(cfg, &[10.0, 20.0]).unwrap();
        let (mut u_prev, mut tick, mut calls) = (0.0, 0u16, 0u64);
        while !fra.is_done() {
            if calls == 100 {
                tick = tick.wrapping_add(5); // lost frames
            }
            let y = if calls == 300 { f64::NAN } else { 0.5 * u_prev };
            u_prev = fra.handle_sample(tick, y, u_prev);
            tick = tick.wrapping_add(1);
            calls += 1;
        }
        assert_eq!(fra.restarts(), 2);
        for p in fra.results() {
            assert!((p.gain_db - 20.0 * 0.5f64.log10()).abs() < 1e-9, "{p:?}");
        }
        assert!(Fra::with_frequencies(cfg, &[300.0]).is_err());
        assert!(Fra::with_frequencies(cfg, &[]).is_err());
    }

    /// Up to three lost ticks in a row (dropped frames) do not restart the point: the held
    /// command and the rate filled in on the line between its neighbours keep a first-order
    /// plant's response within 0.5 % and 0.5° of the gap-free measurement (1 % and 1° for
    /// runs of two and three); four in a row restart it.
    #[test]
    fn lost_ticks_are_filled_in() {
        let cfg = FraConfig::default();
        let run = |lose: &[u64]| {
            let mut fra = Fra::with_frequencies(cfg, &[10.0, 40.0]).unwrap();
            // y(n) = a·y(n−1) + b·u(n−1): a low-pass, so the response has a phase.
            let (mut y, mut u, mut tick) = (0.0f64, 0.0f64, 0u16);
            let mut n = 0u64;
            while !fra.is_done() {
                y = 0.9 * y + 0.1 * u;
                if !lose.contains(&n) {
                    u = fra.handle_sample(tick, y, u);
                }
                tick = tick.wrapping_add(1);
                n += 1;
            }
            (fra.restarts(), fra.results().to_vec())
        };
        let (r0, clean) = run(&[]);
        for (lose, tol) in [
            (&[150, 400, 700][..], 0.005),
            (&[150, 151, 400, 401, 402, 700, 701][..], 0.01),
        ] {
            let (r1, lossy) = run(lose);
            assert_eq!((r0, r1), (0, 0), "{lose:?}");
            for (a, b) in clean.iter().zip(&lossy) {
                let (ga, gb) = (a.response(), b.response());
                assert!((gb.norm() / ga.norm() - 1.0).abs() < tol, "{a:?} {b:?}");
                assert!(
                    (gb.arg() - ga.arg()).abs().to_degrees() < 100.0 * tol,
                    "{a:?} {b:?}"
                );
            }
        }
        let (r4, _) = run(&[150, 151, 152, 153]);
        assert_eq!(r4, 1);
    }

    /// A pure gain y = 2·u (no controller) measures 6.02 dB, 0°, coherence 1.
    #[test]
    fn pure_gain() {
        let cfg = FraConfig {
            points: 3,
            f_min_hz: 5.0,
            f_max_hz: 50.0,
            ..Default::default()
        };
        let mut fra = Fra::new(cfg).unwrap();
        let mut u_prev = 0.0;
        let mut tick = 0u16;
        while !fra.is_done() {
            // y(n) = 2·u(n−1): a one-sample delay.
            let y = 2.0 * u_prev;
            u_prev = fra.handle_sample(tick, y, u_prev);
            tick = tick.wrapping_add(1);
        }
        for p in fra.results() {
            let w = 2.0 * PI * p.freq_hz / 512.0;
            assert!((p.gain_db - 20.0 * 2f64.log10()).abs() < 1e-9);
            assert!((p.phase_deg + w.to_degrees()).abs() < 1e-6, "{p:?}");
            assert!((p.coherence - 1.0).abs() < 1e-9);
        }
    }

    /// The old failure: a sweep from 1 Hz whose first point is noise (coherence 0.46) and
    /// wrapped by a turn. Unwrapping from the most coherent point outwards keeps every point
    /// on the lag branch; the start point's branch follows a reference when given.
    #[test]
    fn unwrap_starts_at_the_most_coherent_point() {
        let delay = 3.0 / 512.0;
        let mk = |f: f64, coh: f64| {
            let ph = -PI / 2.0 - 2.0 * PI * f * delay;
            let g = Complex::from_polar(1.356 / (2.0 * PI * f), ph);
            FraPoint {
                phase_deg: 0.0,
                coherence: coh,
                measure_s: 0.25,
                ..FraPoint::clean(f, g)
            }
        };
        let freqs = log_frequencies(1.0, 100.0, 4.0);
        let mut pts: Vec<FraPoint> = freqs
            .iter()
            .map(|&f| mk(f, if f < 1.5 { 0.46 } else { 0.95 }))
            .collect();
        // A noisy first point whose phase reads a little above +180° (−180° wrapped).
        pts[0].re = -1e-3;
        pts[0].im = -1e-4;
        pts[10].coherence = 0.99;
        unwrap_phase(&mut pts, None);
        for p in &pts[1..] {
            let want = (-PI / 2.0 - 2.0 * PI * p.freq_hz * delay).to_degrees();
            assert!(
                (p.phase_deg - want).abs() < 1e-6,
                "{} Hz: {}",
                p.freq_hz,
                p.phase_deg
            );
        }
        assert!(pts[0].phase_deg < 0.0 && pts[0].phase_deg > -360.0);
        // With a reference the start point takes the reference's branch.
        let r = |_f: f64| -700.0;
        unwrap_phase(&mut pts, Some(&r));
        assert!(pts[10].phase_deg < -540.0, "{}", pts[10].phase_deg);
    }

    /// One period of settle and `measure_periods` of window, no least durations.
    fn periods_only(measure_periods: u32) -> FraConfig {
        FraConfig {
            settle_periods: 1.0,
            settle_min_s: 0.0,
            measure_periods,
            measure_min_s: 0.0,
            ..FraConfig::default()
        }
    }

    /// Each point of `with_windows` measures at least its own number of periods (and the
    /// config's least window); a point of zero periods is refused.
    #[test]
    fn with_windows_gives_each_point_its_window() {
        let cfg = periods_only(3);
        let mut fra = Fra::with_windows(cfg, &[(16.0, 12), (32.0, 3)]).unwrap();
        let (mut u_prev, mut tick) = (0.0, 0u16);
        while !fra.is_done() {
            u_prev = fra.handle_sample(tick, 0.5 * u_prev, u_prev);
            tick = tick.wrapping_add(1);
        }
        let r = fra.results();
        assert_eq!(r.len(), 2);
        // 16 Hz at 512 Hz: 12 periods = 0.75 s; 32 Hz: 3 periods = 0.094 s.
        assert!((r[0].measure_s - 0.75).abs() < 1e-9, "{:?}", r[0]);
        assert!((r[1].measure_s - 3.0 / 32.0).abs() < 1e-9, "{:?}", r[1]);
        for p in r {
            assert!((p.gain_db - 20.0 * 0.5f64.log10()).abs() < 1e-6, "{p:?}");
        }
        // The same frequencies through `with_frequencies` take the config's 3 periods.
        let same = Fra::with_frequencies(cfg, &[16.0, 32.0]).unwrap();
        let windows = Fra::with_windows(cfg, &[(16.0, 3), (32.0, 3)]).unwrap();
        assert_eq!(same.total_ticks(), windows.total_ticks());
        assert!(matches!(
            Fra::with_windows(cfg, &[(16.0, 0)]),
            Err(FraError::InvalidConfig {
                name: "measure_periods",
                ..
            })
        ));
        assert!(Fra::with_windows(cfg, &[]).is_err());
    }

    /// A point whose response changes in the middle of its window has not settled; a
    /// flagged sample marks its point saturated; a clean point settles.
    #[test]
    fn halves_and_saturation_flags() {
        let cfg = periods_only(8);
        let mut fra = Fra::with_frequencies(cfg, &[16.0, 32.0, 64.0]).unwrap();
        let (mut u_prev, mut tick, mut k) = (0.0, 0u16, 0u64);
        while !fra.is_done() {
            let idx = fra.point_index();
            // Point 0: gain 1 then 2 halfway (plan: 32 settle + 256 window ticks).
            let gain = if idx == 0 && k >= 32 + 128 { 2.0 } else { 1.0 };
            let sat = idx == 2 && k == 20;
            let y = gain * u_prev;
            u_prev = fra.handle_sample_flagged(tick, y, u_prev, sat);
            tick = tick.wrapping_add(1);
            k = if fra.point_index() != idx { 0 } else { k + 1 };
        }
        let r = fra.results();
        assert!(!r[0].settled && r[0].half_mismatch > 0.5, "{:?}", r[0]);
        assert!(
            r[1].settled && r[1].half_mismatch < 1e-9 && !r[1].saturated,
            "{:?}",
            r[1]
        );
        assert!(r[2].saturated && r[2].saturated_ticks >= 1, "{:?}", r[2]);
        assert!(!r[2].usable(0.5) && r[1].usable(0.5));
    }

    #[test]
    fn amplitude_profile_rises_and_is_step_limited() {
        let cfg = FraConfig {
            amplitude_volts: 0.5,
            rise_above_hz: Some(20.0),
            amplitude_max_volts: Some(2.5),
            max_step_volts: Some(0.8),
            ..FraConfig::default()
        };
        let mut fra = Fra::with_frequencies(cfg, &[10.0, 40.0, 100.0]).unwrap();
        let mut amps = Vec::new();
        let (mut u_prev, mut tick) = (0.0, 0u16);
        while !fra.is_done() {
            u_prev = fra.handle_sample(tick, u_prev, u_prev);
            tick = tick.wrapping_add(1);
        }
        for p in fra.results() {
            amps.push(p.amplitude_volts);
        }
        assert!((amps[0] - 0.5).abs() < 1e-12);
        assert!((amps[1] - 0.5 * fra.results()[1].freq_hz / 20.0).abs() < 1e-9);
        let f = fra.results()[2].freq_hz;
        assert!(
            (amps[2] - 0.8 / (2.0 * (PI * f / 512.0).sin())).abs() < 1e-9,
            "{amps:?}"
        );
        assert!(
            Fra::with_frequencies(
                FraConfig {
                    max_step_volts: Some(-1.0),
                    ..FraConfig::default()
                },
                &[10.0]
            )
            .is_err()
        );
    }
}
