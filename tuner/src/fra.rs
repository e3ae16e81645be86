//! Frequency response analyser (thesis §4.1, (4.1)–(4.8)), sans-IO.
//!
//! A sine is added to the control signal with the loop closed; the measured output y and the
//! control signal actually applied u are correlated with sin/cos over a whole number of
//! periods of each test frequency, (4.5)–(4.6), giving the amplitude (4.7) and phase (4.8) of
//! both, hence G(jω) = Y/U of the plant from the injection point (with the controller output
//! in place of y, −Y/X is the loop transfer function (4.2)).
//!
//! Each frequency is adjusted so that exactly `m` periods span exactly `n` samples; the
//! correlation over those `n` samples then rejects DC and every other harmonic of the
//! window exactly. The plan and the result vector are allocated in [`Fra::new`]; the per-tick
//! path allocates nothing.
//!
//! Tick protocol: at tick n call [`Fra::handle_sample`]`(tick, y(n), u(n−1))` where u(n−1) is
//! the total control signal sent on the previous tick (controller output plus the previous
//! injection, after any clamping); it returns the injection to add at tick n.

use nalgebra::Complex;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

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
        }
    }
}

/// One measured frequency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FraPoint {
    /// The exact test frequency (adjusted to whole periods in whole samples).
    pub freq_hz: f64,
    /// 20·log10|Y/U|.
    pub gain_db: f64,
    /// arg(Y/U), unwrapped along the list (the first point in (−180°, 180°]).
    pub phase_deg: f64,
    /// Share of the signals' variance explained by the test sinusoid (min over y and u),
    /// 1 for a clean linear response, → 0 when noise or nonlinearity dominates.
    pub coherence: f64,
    /// Y/U, real part.
    pub re: f64,
    /// Y/U, imaginary part.
    pub im: f64,
}

impl FraPoint {
    /// Y/U as a complex number.
    pub fn response(&self) -> Complex<f64> {
        Complex::new(self.re, self.im)
    }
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
    /// Periods in the window.
    m: u64,
    /// Samples in the window.
    n: u64,
    settle: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    ys: f64,
    yc: f64,
    y1: f64,
    y2: f64,
    us: f64,
    uc: f64,
    u1: f64,
    u2: f64,
    ny: u64,
    nu: u64,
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
    restarts: u64,
}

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
        if freqs_hz.is_empty() {
            return Err(FraError::InvalidConfig {
                name: "points",
                value: 0.0,
            });
        }
        let mut plan = Vec::with_capacity(freqs_hz.len());
        for &f in freqs_hz {
            if !(f.is_finite() && f > 0.0 && f < 0.45 * cfg.fs_hz) {
                return Err(FraError::InvalidConfig {
                    name: "freq_hz",
                    value: f,
                });
            }
            let m = (cfg.measure_periods.max(1) as f64).max((cfg.measure_min_s * f).ceil()) as u64;
            let n = ((m as f64) * cfg.fs_hz / f).round().max(3.0) as u64;
            let freq_hz = m as f64 * cfg.fs_hz / n as f64;
            let settle = (cfg.settle_periods * cfg.fs_hz / freq_hz)
                .max(cfg.settle_min_s * cfg.fs_hz)
                .max(1.0)
                .ceil() as u64;
            plan.push(Plan {
                freq_hz,
                m,
                n,
                settle,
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
            restarts: 0,
        })
    }

    /// All test frequencies, Hz (as adjusted).
    pub fn frequencies_hz(&self) -> impl Iterator<Item = f64> + '_ {
        self.plan.iter().map(|p| p.freq_hz)
    }

    /// Ticks the whole sweep takes without interruptions.
    pub fn total_ticks(&self) -> u64 {
        self.plan.iter().map(|p| p.settle + p.n).sum::<u64>() + 1
    }

    pub fn is_done(&self) -> bool {
        self.idx >= self.plan.len()
    }

    /// Finished points so far.
    pub fn results(&self) -> &[FraPoint] {
        &self.results
    }

    /// How often a point was restarted (tick gap or non-finite sample).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    fn phase(&self, p: &Plan, k: u64) -> f64 {
        2.0 * PI * ((p.m * (k % p.n)) % p.n) as f64 / p.n as f64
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
        if self.is_done() {
            return 0.0;
        }
        let gap = self.last_tick.is_some_and(|t| t.wrapping_add(1) != tick);
        self.last_tick = Some(tick);
        if gap || !(y.is_finite() && u_applied.is_finite()) {
            self.restart_point();
        }
        let p = self.plan[self.idx];
        let win = p.settle..p.settle + p.n;
        // u(n−1) belongs to the previous index.
        if let Some(pk) = self.prev_k {
            if win.contains(&pk) {
                let (s, c) = self.phase(&p, pk).sin_cos();
                let a = &mut self.acc;
                a.us += u_applied * s;
                a.uc += u_applied * c;
                a.u1 += u_applied;
                a.u2 += u_applied * u_applied;
                a.nu += 1;
            }
            if pk + 1 == p.settle + p.n {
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
        let (s, c) = self.phase(&p, k).sin_cos();
        if (p.settle..p.settle + p.n).contains(&k) {
            let a = &mut self.acc;
            a.ys += y * s;
            a.yc += y * c;
            a.y1 += y;
            a.y2 += y * y;
            a.ny += 1;
        }
        self.prev_k = Some(k);
        self.k += 1;
        self.cfg.amplitude_volts * s
    }

    fn finish_point(&mut self, p: &Plan) {
        // (4.5)–(4.8): x·sin and x·cos averaged over whole periods give A/2·cos φ, A/2·sin φ;
        // as a phasor X = 2/n·Σ x(k)·(sin + j·cos)(ωk), so Y/U carries gain and phase.
        let a = self.acc;
        let n = p.n as f64;
        let yph = Complex::new(a.ys, a.yc) * (2.0 / n);
        let uph = Complex::new(a.us, a.uc) * (2.0 / n);
        let g = yph / uph;
        let coh = |ph: Complex<f64>, s1: f64, s2: f64| {
            let var = s2 / n - (s1 / n) * (s1 / n);
            if var > 0.0 {
                (ph.norm_sqr() / 2.0 / var).min(1.0)
            } else {
                0.0
            }
        };
        let coherence = coh(yph, a.y1, a.y2).min(coh(uph, a.u1, a.u2));
        let mut phase = g.arg();
        if let Some(prev) = self.results.last() {
            let pr = prev.phase_deg.to_radians();
            phase = pr + crate::analysis::wrap_pi(phase - pr);
        }
        self.results.push(FraPoint {
            freq_hz: p.freq_hz,
            gain_db: 20.0 * g.norm().log10(),
            phase_deg: phase.to_degrees(),
            coherence,
            re: g.re,
            im: g.im,
        });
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
            assert!((p.m as f64 * 512.0 / p.n as f64 - p.freq_hz).abs() < 1e-12);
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
}
