//! Sensor cross-checks that do not trust one sensor: the gyro against the resolver's
//! derivative, the fine gyro channel against the coarse one, and both against the commanded
//! torque. Sans-IO: the driver feeds one sample per accepted tick and every command it
//! writes; a disagreement beyond noise comes back as a [`SensorFault`] naming the check.
//!
//! ```text
//!   sample ─▶ fine vs coarse (|fine| < 0.6 rad/s: equal; else coarse beyond fine's range)
//!          ─▶ window of W ticks: Hann-weighted mean gyro vs Hann-weighted dφ/dt of the
//!             resolver (plain means, trapezoid and Δφ/Δt, at twice the tolerance)
//!          ─▶ commands of W ticks, one loop delay earlier: sustained |u| ≥ u_check one way
//!             while the gyro rate changes the other way
//! ```
//!
//! Noise budget (docs/MODEL.md §5): the resolver's white noise (variance 2.9e-9 rad²) plus its
//! 16-bit-per-revolution quantisation (LSB 9.6e-5 rad, variance LSB²/12) give
//! σ(φ) ≈ 6.1e-5 rad, so Δφ over the 32-tick window (62.5 ms) has σ ≈ 8.6e-5 rad, i.e.
//! 1.4e-3 rad/s of derivative; the gyro's white noise averages down below that. The default
//! tolerance of 0.05 rad/s is ≈ 35σ. Ship motion is seen by the gyro only (§2.7): on a
//! moving deck set [`GuardConfig::ship_rate_allowance_rad_s`] to the largest deck rate.

use std::collections::VecDeque;

use hal::{AxisSample, TS_S};

/// Which cross-check found the disagreement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SensorCheck {
    /// The gyro's rate disagrees with the resolver's derivative.
    GyroVsResolver,
    /// The fine gyro channel disagrees with the coarse one.
    FineVsCoarse,
    /// Sustained large torque one way while the axis accelerates the other way (commutation
    /// sign or offset wrong, or a gyro channel lying in a way both channels share).
    TorqueVsMotion,
}

impl std::fmt::Display for SensorCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SensorCheck::GyroVsResolver => "gyro vs resolver derivative",
            SensorCheck::FineVsCoarse => "gyro fine vs coarse channel",
            SensorCheck::TorqueVsMotion => "commanded torque vs measured acceleration",
        })
    }
}

/// A disagreement between sensors beyond their noise.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "{check}: {a_name} {a:.4} vs {b_name} {b:.4} (tolerance {tol:.4}) for {ticks} ticks; \
     check the sensor wiring, the gyro and the commutation settings"
)]
pub struct SensorFault {
    pub check: SensorCheck,
    pub a_name: &'static str,
    pub a: f64,
    pub b_name: &'static str,
    pub b: f64,
    pub tol: f64,
    pub ticks: u32,
}

/// Tolerances of the cross-checks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuardConfig {
    /// Window of the gyro/resolver comparison, ticks (32 = 62.5 ms).
    pub window_ticks: u32,
    /// |mean gyro − Δφ/Δt| allowed, rad/s, plus `relative` of the rate.
    pub gyro_resolver_tol_rad_s: f64,
    pub gyro_resolver_relative: f64,
    /// Largest deck rate about this axis, rad/s (the gyro sees it, the resolver does not).
    pub ship_rate_allowance_rad_s: f64,
    /// |fine − coarse| allowed while the fine channel is in range, rad/s.
    pub fine_coarse_tol_rad_s: f64,
    /// The fine channel is trusted below this |rate| (its range is ±0.65 rad/s).
    pub fine_range_rad_s: f64,
    /// A disagreement must last this many consecutive ticks (a single corrupted sample is
    /// not a sensor fault).
    pub persist_ticks: u32,
    /// Torque check: |u| at least this for the whole window, V, and the axis driven against u
    /// beyond the pre-sliding range (friction can brake an axis coasting along u to rest and
    /// spring it back, never drive it on against u), so that neither friction nor unbalance
    /// can explain an opposite acceleration: azimuth 9.5 V (break-away near 5 V, docs/MODEL.md
    /// §2.5, and up to twice that on a stiff director: at 6 V a population with friction
    /// ×0.5–2 tripped it on healthy axes), elevation 1.5 V (u_f ≈ 0.5 V, ×2 = 1 V; the PWM
    /// limits it near 2 V, §4).
    pub torque_check_volts: f64,
    /// ... and the rate changing against u faster than this, rad/s².
    pub torque_accel_tol_rad_s2: f64,
    /// ... and the axis moved against u by more than this since the command took its sign
    /// (gyro integral), rad: the spring-back of the friction's pre-sliding deflection when
    /// friction above |u| brakes an axis to rest is at most 2·(F_c − T_u)/σ0 (the
    /// elasto-plastic friction of docs/MODEL.md §9.2): ≈ 17 mrad in azimuth with friction ×2
    /// (41 N·m against 33 N·m at 9.5 V) and the bristles half as stiff (1000 N·m/rad). A
    /// Only an axis that moved along u (faster than 0.05 rad/s) in that time has the
    /// allowance: one driven against u from rest is caught at once.
    pub torque_presliding_allowance_rad: f64,
    /// Window of the torque check, ticks.
    pub torque_window_ticks: u32,
    /// Ticks from a command to its effect on the rate (loop delay 2.5 ticks, rounded up).
    pub delay_ticks: u32,
}

impl GuardConfig {
    /// The defaults of `axis` (they differ in the torque check's level).
    pub fn for_axis(axis: hal::Axis) -> Self {
        match axis {
            hal::Axis::Az => GuardConfig::default(),
            hal::Axis::El => GuardConfig {
                torque_check_volts: 1.5,
                ..GuardConfig::default()
            },
        }
    }
}

impl Default for GuardConfig {
    /// Azimuth's.
    fn default() -> Self {
        GuardConfig {
            window_ticks: 32,
            gyro_resolver_tol_rad_s: 0.05,
            gyro_resolver_relative: 0.1,
            ship_rate_allowance_rad_s: 0.0,
            fine_coarse_tol_rad_s: 0.04,
            fine_range_rad_s: 0.6,
            persist_ticks: 4,
            torque_check_volts: 9.5,
            torque_accel_tol_rad_s2: 1.0,
            torque_presliding_allowance_rad: 0.02,
            torque_window_ticks: 16,
            delay_ticks: 3,
        }
    }
}

/// The torque check's pre-sliding allowance applies once the axis has moved along u faster
/// than this (mean of 4 samples), rad/s: 8σ of that mean at ten times Table 2.1 noise.
const TORQUE_COAST_RATE_RAD_S: f64 = 0.05;

/// Ticks over which the median fine − coarse difference is taken.
const FINE_COARSE_MEAN_TICKS: usize = 8;

/// The coarse channel's full scale, rad/s (docs/MODEL.md §5), less one count.
const COARSE_FULL_SCALE_RAD_S: f64 = 2.6 - 2.6 / 32768.0;

/// The gyro rate to use: the fine channel while it is in range, else the coarse one.
pub fn gyro_rate(s: &AxisSample, fine_range_rad_s: f64) -> f64 {
    if s.gyro_fine_rad_s.abs() < fine_range_rad_s {
        s.gyro_fine_rad_s
    } else {
        s.gyro_coarse_rad_s
    }
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    tick: u64,
    phi_rad: f64,
    rate_rad_s: f64,
}

/// Means over the window of the gyro rate and the resolver's derivative, rad/s: plain (the
/// trapezoid integral of the gyro and Δφ over the span) and weighted by a Hann window over
/// the span (each interval's trapezoid and resolver step by the window at its middle).
#[derive(Debug, Clone, Copy)]
struct WindowMeans {
    gyro: f64,
    resolver: f64,
    gyro_hann: f64,
    resolver_hann: f64,
}

/// The window's [`WindowMeans`]. Why two: on a two-mass axis the gyro sits on the load and
/// the resolver on the motor, so `ω_gyro − dφ/dt` carries the twist rate of the resonance
/// (30–60 Hz, 1.9–3.8 cycles of the 62.5 ms window) — motion, not a sensor fault. The plain
/// mean passes it with the sinc's sidelobes (6.5 % of its amplitude at 30 Hz), the Hann mean
/// with `sinc(x)/(1 − x²)` (2.6 % at 30 Hz, 0.9 % at 33 Hz, < 0.5 % from 40 Hz on). A stuck
/// or dead gyro is a step in the difference: the Hann mean reaches 79 % of it sooner than the
/// plain one (21 ticks instead of 25) but the first 10 % later (8 ticks instead of 3), so a
/// gross step is caught on the plain mean at twice the tolerance
/// ([`GROSS_TOLERANCE_FACTOR`]).
///
/// `hann` holds the weights of a full window without gaps (interval i of n at its middle,
/// `1 − cos(2π(i + ½)/n)`), computed once; any other span computes them.
fn window_means(window: &VecDeque<Entry>, hann: &[f64]) -> WindowMeans {
    let (Some(first), Some(last)) = (window.front(), window.back()) else {
        return WindowMeans {
            gyro: f64::NAN,
            resolver: f64::NAN,
            gyro_hann: f64::NAN,
            resolver_hann: f64::NAN,
        };
    };
    let n_ticks = last.tick - first.tick;
    let span = n_ticks as f64;
    let w_rad = std::f64::consts::TAU / span;
    let table = n_ticks == hann.len() as u64 && window.len() == hann.len() + 1;
    let (mut sw, mut sg, mut sr, mut integral) = (0.0, 0.0, 0.0, 0.0);
    for (i, (a, b)) in window.iter().zip(window.iter().skip(1)).enumerate() {
        let dt = (b.tick - a.tick) as f64;
        let g = 0.5 * (a.rate_rad_s + b.rate_rad_s);
        integral += g * dt;
        let w = if table {
            hann[i]
        } else {
            let mid = 0.5 * ((a.tick - first.tick) + (b.tick - first.tick)) as f64;
            (1.0 - (w_rad * mid).cos()) * dt
        };
        sw += w;
        sg += w * g;
        sr += w * (b.phi_rad - a.phi_rad) / dt;
    }
    WindowMeans {
        gyro: integral / span,
        resolver: (last.phi_rad - first.phi_rad) / (span * TS_S),
        gyro_hann: sg / sw,
        resolver_hann: sr / (sw * TS_S),
    }
}

/// The plain-mean gyro/resolver check's tolerance, in multiples of the Hann check's (see
/// [`window_means`]).
const GROSS_TOLERANCE_FACTOR: f64 = 2.0;

/// The cross-checks of one axis. Feed every accepted tick with [`SensorGuard::handle_sample`]
/// and every command written with [`SensorGuard::handle_command`].
#[derive(Debug, Clone)]
pub struct SensorGuard {
    cfg: GuardConfig,
    /// Unwrapped tick count of the last sample.
    tick: u64,
    window: VecDeque<Entry>,
    /// Hann weights of a full window ([`window_means`]).
    hann: Vec<f64>,
    commands: VecDeque<(u64, f64)>,
    fine_coarse_count: u32,
    fine_coarse_diffs: VecDeque<f64>,
    gyro_resolver_count: u32,
    torque_count: u32,
    /// Angle moved against u while the torque check's window held one sign above its
    /// level, rad (reset when it does not).
    against_u_rad: f64,
    /// Fastest motion along u since the (delayed) command last changed sign, rad/s, and that
    /// sign: kept while the command dips below the check's level (a PI leaving its limit
    /// for a few ticks while friction brakes the axis), reset when it turns.
    along_u_max_rad_s: f64,
    along_sign: f64,
    last_rate: f64,
    resolver_rate: Option<f64>,
    window_gyro_rate: Option<f64>,
    agree: bool,
}

impl SensorGuard {
    pub fn new(cfg: GuardConfig) -> Self {
        let w = cfg.window_ticks.max(2) as usize + 1;
        let c = (cfg.torque_window_ticks + cfg.delay_ticks).max(2) as usize + 2;
        SensorGuard {
            cfg,
            tick: 0,
            window: VecDeque::with_capacity(w),
            hann: (0..w - 1)
                .map(|i| 1.0 - (std::f64::consts::TAU * (i as f64 + 0.5) / (w - 1) as f64).cos())
                .collect(),
            commands: VecDeque::with_capacity(c),
            fine_coarse_count: 0,
            fine_coarse_diffs: VecDeque::with_capacity(FINE_COARSE_MEAN_TICKS),
            gyro_resolver_count: 0,
            torque_count: 0,
            against_u_rad: 0.0,
            along_u_max_rad_s: 0.0,
            along_sign: 0.0,
            last_rate: 0.0,
            resolver_rate: None,
            window_gyro_rate: None,
            agree: false,
        }
    }

    pub fn config(&self) -> &GuardConfig {
        &self.cfg
    }

    /// The resolver's derivative over the window, rad/s (None until half of it is there).
    pub fn resolver_rate_rad_s(&self) -> Option<f64> {
        self.resolver_rate
    }

    /// The gyro rate averaged over the same window, rad/s.
    pub fn window_gyro_rate_rad_s(&self) -> Option<f64> {
        self.window_gyro_rate
    }

    /// The gyro rate of the last sample (fine in range, else coarse).
    pub fn rate_rad_s(&self) -> f64 {
        self.last_rate
    }

    /// Whether gyro and resolver agree now (window full and within tolerance).
    pub fn motion_confirmed(&self) -> bool {
        self.agree
    }

    fn gyro_resolver_tol(&self, g: f64, r: f64) -> f64 {
        self.cfg.gyro_resolver_tol_rad_s
            + self.cfg.gyro_resolver_relative * g.abs().max(r.abs())
            + self.cfg.ship_rate_allowance_rad_s
    }

    /// Feed the sample of a tick `gap` ticks after the previous one (1 = none missing).
    pub fn handle_sample(&mut self, gap: u16, s: &AxisSample) -> Result<(), SensorFault> {
        self.tick += u64::from(gap.max(1));
        let range = self.cfg.fine_range_rad_s;
        let rate = gyro_rate(s, range);
        self.last_rate = rate;

        // Fine against coarse: the median difference over FINE_COARSE_MEAN_TICKS (each
        // channel's own white noise and its 49 Hz part average out; gyro noise ten times
        // Table 2.1 puts single-sample differences of 0.05 rad/s within 3σ).
        let tol = self.cfg.fine_coarse_tol_rad_s;
        let (f, c) = (s.gyro_fine_rad_s, s.gyro_coarse_rad_s);
        if self.fine_coarse_diffs.len() >= FINE_COARSE_MEAN_TICKS {
            self.fine_coarse_diffs.pop_front();
        }
        // Only samples with the fine channel in range compare the two channels' values (at
        // or beyond its full scale it reads less than the coarse one): an axis ringing
        // across the fine range must not put the saturated samples' differences in.
        self.fine_coarse_diffs
            .push_back(if f.abs() < range { f - c } else { f64::NAN });
        // The median: one corrupted sample cannot move it (a mean would carry it for the
        // whole window).
        let mut d = [0.0f64; FINE_COARSE_MEAN_TICKS];
        let mut n = 0;
        for v in self.fine_coarse_diffs.iter().filter(|v| !v.is_nan()) {
            d[n] = *v;
            n += 1;
        }
        d[..n].sort_by(f64::total_cmp);
        let median_diff = match n {
            0 => 0.0,
            _ if n % 2 == 1 => d[n / 2],
            _ => 0.5 * (d[n / 2 - 1] + d[n / 2]),
        };
        let bad = if f.abs() < range {
            median_diff.abs() > tol
        } else {
            // Fine at (or near) its full scale: coarse must be beyond its range, same sign.
            c.abs() < range - tol || c.signum() != f.signum()
        };
        self.fine_coarse_count = if bad { self.fine_coarse_count + 1 } else { 0 };
        if self.fine_coarse_count >= self.cfg.persist_ticks {
            return Err(SensorFault {
                check: SensorCheck::FineVsCoarse,
                a_name: "fine rad/s",
                a: f,
                b_name: "coarse rad/s",
                b: c,
                tol,
                ticks: self.fine_coarse_count,
            });
        }

        // Gyro against the resolver's derivative.
        let phi = match self.window.back() {
            Some(prev) => {
                let d = (s.resolver_rad - prev.phi_rad).rem_euclid(std::f64::consts::TAU);
                let d = if d > std::f64::consts::PI {
                    d - std::f64::consts::TAU
                } else {
                    d
                };
                prev.phi_rad + d
            }
            None => s.resolver_rad,
        };
        if self.window.len() > self.cfg.window_ticks.max(2) as usize {
            self.window.pop_front();
        }
        self.window.push_back(Entry {
            tick: self.tick,
            phi_rad: phi,
            rate_rad_s: rate,
        });
        // Compare from half a window on (σ of the derivative ≈ 2.8e-3 rad/s over 16 ticks),
        // so a soft-limit trip early in a run still has a confirmation to go on.
        if self.window.len() > (self.cfg.window_ticks.max(2) / 2) as usize {
            let m = window_means(&self.window, &self.hann);
            self.resolver_rate = Some(m.resolver);
            self.window_gyro_rate = Some(m.gyro);
            // A coarse sample at full scale reads less than the true rate: then only a gyro
            // faster than the resolver (same sign) is a disagreement.
            let saturated = self
                .window
                .iter()
                .any(|e| e.rate_rad_s.abs() >= COARSE_FULL_SCALE_RAD_S);
            let diff_of = |g: f64, r: f64| {
                if saturated && g.signum() == r.signum() {
                    (g.abs() - r.abs()).max(0.0)
                } else {
                    (g - r).abs()
                }
            };
            let (g, r) = (m.gyro_hann, m.resolver_hann);
            let tol = self.gyro_resolver_tol(g, r);
            let gross_tol = GROSS_TOLERANCE_FACTOR * self.gyro_resolver_tol(m.gyro, m.resolver);
            let gross = diff_of(m.gyro, m.resolver) > gross_tol;
            let (g, r, tol) = if gross {
                (m.gyro, m.resolver, gross_tol)
            } else {
                (g, r, tol)
            };
            let diff = diff_of(g, r);
            self.agree = diff <= tol;
            self.gyro_resolver_count = if diff > tol {
                self.gyro_resolver_count + 1
            } else {
                0
            };
            if self.gyro_resolver_count >= self.cfg.persist_ticks {
                return Err(SensorFault {
                    check: SensorCheck::GyroVsResolver,
                    a_name: "gyro rad/s",
                    a: g,
                    b_name: "resolver dφ/dt rad/s",
                    b: r,
                    tol,
                    ticks: self.gyro_resolver_count,
                });
            }
        }

        // Torque against motion: the commands that act on [tick − W, tick].
        self.torque_check()
    }

    fn torque_check(&mut self) -> Result<(), SensorFault> {
        let w = u64::from(self.cfg.torque_window_ticks.max(2));
        let d = u64::from(self.cfg.delay_ticks);
        let n = self.tick;
        if n < w + d {
            return Ok(());
        }
        let (from, to) = (n - w - d, n - d);
        let mut count = 0u64;
        let (mut min_abs, mut sign, mut sum) = (f64::INFINITY, 0.0f64, 0.0);
        for &(t, u) in &self.commands {
            if t >= from && t < to {
                if sign == 0.0 {
                    sign = u.signum();
                }
                if u.signum() != sign {
                    min_abs = 0.0;
                }
                min_abs = min_abs.min(u.abs());
                sum += u;
                count += 1;
            }
        }
        // The motion along the command acting now (one loop delay back), whatever its level.
        if let Some(&(_, u_now)) = self.commands.iter().rev().find(|(t, _)| *t < to) {
            let s_now = if u_now == 0.0 { 0.0 } else { u_now.signum() };
            if s_now != self.along_sign {
                self.along_sign = s_now;
                self.along_u_max_rad_s = 0.0;
            }
            let recent: f64 = self.window.iter().rev().take(4).map(|x| x.rate_rad_s).sum();
            self.along_u_max_rad_s = self.along_u_max_rad_s.max(s_now * recent / 4.0);
        }
        let since = self.window.iter().rev().find(|e| e.tick <= n - w);
        let mut slope = 0.0;
        let bad = match since {
            Some(e) if count >= w - 1 && min_abs >= self.cfg.torque_check_volts => {
                // The least-squares slope of the rate over [tick − W, tick]: its noise is
                // ≈ σ·√(12/W³)/Ts (0.13 rad/s² for W = 32 at ten times Table 2.1), where
                // the difference of two samples would be 1 rad/s².
                let pts = self.window.iter().filter(|x| x.tick >= e.tick);
                let (mut n_, mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for x in pts {
                    let t = (x.tick - e.tick) as f64 * TS_S;
                    n_ += 1.0;
                    st += t;
                    sy += x.rate_rad_s;
                    stt += t * t;
                    sty += t * x.rate_rad_s;
                }
                let den = n_ * stt - st * st;
                let accel = if n_ >= 3.0 && den > 0.0 {
                    (n_ * sty - st * sy) / den
                } else {
                    0.0
                };
                slope = accel;
                // Friction opposes the motion, so it can brake an axis that coasts along u
                // to rest (Coulomb friction above |u|: azimuth break-away reaches 12 V on a
                // population with friction ×2), and the pre-sliding spring then relaxes it
                // back against u by part of its deflection — at up to 0.07 rad/s, for tens
                // of ms — but it cannot drive it on against u beyond the pre-sliding range.
                // An axis that never moved along u (since u took its sign) was not braked: no
                // allowance, so a reversed torque from rest is caught at once. The memory
                // spans the command's dips below the check's level: a verification step on an
                // azimuth whose friction (12 V) exceeds the drive rose to 0.09 rad/s with the
                // PI at 8.4–10 V, was braked to rest at 10 V and sprang back at 0.02 rad/s;
                // with the memory reset by the dip, that read as a sensor fault.
                self.against_u_rad -= sign * self.last_rate * TS_S;
                let allowance = if self.along_sign == sign
                    && self.along_u_max_rad_s > TORQUE_COAST_RATE_RAD_S
                {
                    self.cfg.torque_presliding_allowance_rad
                } else {
                    0.0
                };
                sign * accel < -self.cfg.torque_accel_tol_rad_s2 && self.against_u_rad > allowance
            }
            _ => {
                self.against_u_rad = 0.0;
                false
            }
        };
        self.torque_count = if bad { self.torque_count + 1 } else { 0 };
        if self.torque_count >= self.cfg.persist_ticks {
            return Err(SensorFault {
                check: SensorCheck::TorqueVsMotion,
                a_name: "mean u V",
                a: sum / count.max(1) as f64,
                b_name: "gyro rate slope rad/s²",
                b: slope,
                tol: self.cfg.torque_accel_tol_rad_s2,
                ticks: self.torque_count,
            });
        }
        Ok(())
    }

    /// Note the control signal written for the last sample's tick, V (before commutation).
    pub fn handle_command(&mut self, u_volts: f64) {
        let keep = (self.cfg.torque_window_ticks + self.cfg.delay_ticks).max(2) as usize + 1;
        if self.commands.len() >= keep {
            self.commands.pop_front();
        }
        self.commands.push_back((self.tick, u_volts));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(rate: f64, phi: f64) -> AxisSample {
        AxisSample {
            gyro_fine_rad_s: rate.clamp(-0.65, 0.65),
            gyro_coarse_rad_s: rate.clamp(-2.6, 2.6),
            resolver_rad: phi.rem_euclid(std::f64::consts::TAU),
        }
    }

    /// A consistent ramp (constant acceleration, u along it) never trips, across the 2π wrap
    /// and past the coarse channel's 2.6 rad/s full scale.
    #[test]
    fn consistent_motion_passes() {
        let mut g = SensorGuard::new(GuardConfig::default());
        let (mut phi, mut w) = (6.2, -1.0);
        for _ in 0..2000 {
            w += 2.0 * TS_S;
            phi += w * TS_S;
            g.handle_sample(1, &sample(w, phi)).expect("consistent");
            g.handle_command(8.0);
        }
        assert!(g.motion_confirmed());
    }

    /// Gyro stuck at full scale with the resolver at rest trips the fine/coarse or the
    /// gyro/resolver check within the window plus the persistence.
    #[test]
    fn stuck_gyro_trips() {
        let mut g = SensorGuard::new(GuardConfig::default());
        let s = AxisSample {
            gyro_fine_rad_s: 0.65,
            gyro_coarse_rad_s: 2.6,
            resolver_rad: 0.3,
        };
        let n = (0..100).find(|_| g.handle_sample(1, &s).is_err());
        assert!(n.is_some_and(|n| n <= 32 + 4), "{n:?}");
        // Fine stuck at full scale, coarse at rest: the fine/coarse check, in 4 ticks.
        let mut g = SensorGuard::new(GuardConfig::default());
        let s = AxisSample {
            gyro_fine_rad_s: 0.65,
            gyro_coarse_rad_s: 0.0,
            resolver_rad: 0.3,
        };
        let e = (0..10)
            .find_map(|_| g.handle_sample(1, &s).err())
            .expect("trip");
        assert_eq!(e.check, SensorCheck::FineVsCoarse);
        assert_eq!(e.ticks, 4);
    }

    /// A two-mass resonance rings between the load (gyro) and the motor (resolver): the gyro
    /// reads the motor's 0.1 rad/s plus a 1 rad/s twist rate at 30–60 Hz. That is motion, not
    /// a fault (it builds up once the window is full: a run starts at rest, and a half window
    /// is a single cycle). The plain window means pass enough of it to exceed the tolerance near 30 Hz
    /// (6.5 % sidelobe, the false faults the population showed); the Hann means do not.
    #[test]
    fn resonance_twist_between_load_and_motor_passes() {
        use std::f64::consts::TAU;
        for f_hz in [30.0, 31.0, 33.0, 37.0, 45.0, 60.0] {
            let mut g = SensorGuard::new(GuardConfig::default());
            let mut plain_over = false;
            for k in 0..1024 {
                let t = k as f64 * TS_S;
                // The ringing builds up once the window is full (a run starts at rest), with
                // the time constant 1/(ζω) of a 5 %-damped mode at 30 Hz.
                let t_ring = t - 64.0 * TS_S;
                let ring = if t_ring > 0.0 {
                    (1.0 - (-t_ring / 0.1).exp()) * (TAU * f_hz * t).cos()
                } else {
                    0.0
                };
                let s = sample(0.1 + ring, 0.1 * t);
                g.handle_sample(1, &s)
                    .unwrap_or_else(|e| panic!("{f_hz} Hz, tick {k}: {e}"));
                if g.window.len() > 32 {
                    let m = window_means(&g.window, &g.hann);
                    // The precomputed weights are the window's own.
                    let c = window_means(&g.window, &[]);
                    assert!((m.gyro_hann - c.gyro_hann).abs() < 1e-12);
                    assert!((m.resolver_hann - c.resolver_hann).abs() < 1e-12);
                    plain_over |=
                        (m.gyro - m.resolver).abs() > g.gyro_resolver_tol(m.gyro, m.resolver);
                }
            }
            if f_hz <= 30.0 {
                assert!(
                    plain_over,
                    "{f_hz} Hz: the plain means alone would not have tripped"
                );
            }
        }
    }

    /// A dead gyro (0) while the resolver moves at 0.1 rad/s: the gyro/resolver check.
    #[test]
    fn dead_gyro_trips() {
        let mut g = SensorGuard::new(GuardConfig::default());
        let e = (0..200)
            .find_map(|k| {
                g.handle_sample(1, &sample(0.0, 0.1 * k as f64 * TS_S))
                    .err()
            })
            .expect("trip");
        assert_eq!(e.check, SensorCheck::GyroVsResolver);
        assert!((e.b - 0.1).abs() < 1e-3, "{e}");
    }

    /// +10 V held (above the azimuth check's 9.5 V) while the rate falls at 5 rad/s² (torque
    /// reversed): the torque check.
    #[test]
    fn reversed_torque_trips() {
        let mut g = SensorGuard::new(GuardConfig::default());
        let (mut phi, mut w) = (0.0, 0.0);
        let e = (0..200)
            .find_map(|_| {
                w -= 5.0 * TS_S;
                phi += w * TS_S;
                let r = g.handle_sample(1, &sample(w, phi)).err();
                g.handle_command(10.0);
                r
            })
            .expect("trip");
        assert_eq!(e.check, SensorCheck::TorqueVsMotion);
    }

    /// −10 V held while the axis coasts the same way and friction above 10 V (12 V, azimuth
    /// friction ×2 with the Kt tolerance) brakes it at 2 rad/s² to rest: friction, not a
    /// fault; the same acceleration driving it on against u is.
    #[test]
    fn friction_braking_an_axis_that_coasts_along_u_passes() {
        let mut g = SensorGuard::new(GuardConfig::default());
        let (mut phi, mut w) = (1.0, -0.3);
        for _ in 0..70 {
            w += 2.0 * TS_S;
            phi += w * TS_S;
            g.handle_sample(1, &sample(w, phi))
                .expect("friction explains it");
            g.handle_command(-10.0);
        }
        assert!(w < 0.0, "still coasting along u: {w}");
        // Friction brakes it to rest and holds it there (the window still sees the braking).
        for _ in 0..60 {
            w = (w + 2.0 * TS_S).min(0.0);
            phi += w * TS_S;
            g.handle_sample(1, &sample(w, phi))
                .expect("held by friction");
            g.handle_command(-10.0);
        }
        // Driven against u from rest by the same acceleration: a fault.
        let e = (0..100)
            .find_map(|_| {
                w += 2.0 * TS_S;
                phi += w * TS_S;
                let r = g.handle_sample(1, &sample(w, phi)).err();
                g.handle_command(-10.0);
                r
            })
            .expect("trip");
        assert_eq!(e.check, SensorCheck::TorqueVsMotion);
    }

    /// A verification step on an azimuth whose friction exceeds the drive: the PI at +10 V
    /// speeds the axis up to 0.09 rad/s, leaves its limit (8.5 V) for 20 ticks, returns to
    /// +10 V while friction brakes the axis to rest at 4 rad/s², and the bristles spring it
    /// back against u at 0.02 rad/s for 20 ms: friction, not a fault (the motion along u
    /// before the dip counts; with the memory reset by the dip this tripped).
    #[test]
    fn friction_braking_after_the_command_left_its_limit_passes() {
        let run = || {
            let mut g = SensorGuard::new(GuardConfig::default());
            let (mut phi, mut w) = (0.5, 0.0);
            let mut fault = None;
            let step = |g: &mut SensorGuard, w: f64, u: f64, phi: &mut f64| {
                *phi += w * TS_S;
                let r = g.handle_sample(1, &sample(w, *phi)).err();
                g.handle_command(u);
                r
            };
            for k in 0..72 {
                // Rise along u, then the dip below the check's level, then braking at 10 V
                // (to rest at tick 71; the spring-back follows within the slope's window).
                let (u, a) = match k {
                    0..40 => (10.0, 2.5),
                    40..60 => (8.5, 0.0),
                    _ => (10.0, -4.0),
                };
                w = (w + a * TS_S).max(0.0);
                fault = fault.or(step(&mut g, w, u, &mut phi));
            }
            assert!(fault.is_none(), "{fault:?}");
            // At rest at +10 V; the bristles relax it back against u for 20 ms.
            for _ in 0..10 {
                fault = fault.or(step(&mut g, -0.02, 10.0, &mut phi));
            }
            for _ in 0..40 {
                fault = fault.or(step(&mut g, 0.0, 10.0, &mut phi));
            }
            fault
        };
        assert!(run().is_none());
    }

    /// One corrupted sample is not a fault (persistence), and quantised resolver noise at
    /// rest stays far below the tolerance.
    #[test]
    fn single_spike_and_quantisation_pass() {
        let mut g = SensorGuard::new(GuardConfig::default());
        let lsb = std::f64::consts::TAU / 65536.0;
        for k in 0..500 {
            let phi = ((1.0 + if k % 2 == 0 { 0.6 } else { -0.6 } * lsb) / lsb).round() * lsb;
            let mut s = sample(0.0, phi);
            if k == 200 {
                s.gyro_fine_rad_s = 0.4;
            }
            g.handle_sample(1, &s).expect("healthy");
        }
    }
}
