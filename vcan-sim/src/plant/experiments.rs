//! The open-loop and relay experiments of thesis ch. 3–4, run in virtual time against a
//! [`Plant`] the way a controller would: read the sample, commutate from the resolver
//! ([`commutate`], θ0 = 0 on the controller side), [`Plant::step`]. The validation tests use
//! them to compare the emulator with docs/MODEL.md §6 and with [`crate::LinearModel`].

use hal::{Axis, AxisSample, FS_HZ, PhaseRefs, TS_S};
use nalgebra::Complex;

use super::{LinearModel, Plant, commutate};
use crate::config::PlantConfig;

/// The gyro rate a controller would use: the fine channel unless it is near saturation
/// (docs/MODEL.md §5, App. B), rad/s.
pub fn fused_rate_rad_s(s: &AxisSample) -> f64 {
    if s.gyro_fine_rad_s.abs() < 0.6 {
        s.gyro_fine_rad_s
    } else {
        s.gyro_coarse_rad_s
    }
}

/// Apply `u_volts` on `axis` (commutated from the current resolver reading), zero current
/// with the drive disabled on the other axis, and advance one tick.
pub fn step_open_loop(plant: &mut Plant, axis: Axis, u_volts: f64) -> [AxisSample; 2] {
    let s = plant.sample()[axis.index()];
    let p = plant.config().axis(axis).pole_pairs;
    let mut cmds = [PhaseRefs::ZERO; 2];
    cmds[axis.index()] = commutate(u_volts, s.resolver_rad, p, 0.0);
    plant.step(&cmds)
}

/// One tick of an open-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    pub t_s: f64,
    pub u_volts: f64,
    pub rate_rad_s: f64,
    pub omega_true_rad_s: f64,
    pub phi_true_rad: f64,
    pub pwm_saturated: bool,
}

/// Run `u(t)` open loop for `duration_s`; one [`Record`] per tick (the sample after the step).
pub fn run_open_loop(
    plant: &mut Plant,
    axis: Axis,
    duration_s: f64,
    mut u_of_t: impl FnMut(f64) -> f64,
) -> Vec<Record> {
    let n = (duration_s * FS_HZ).round() as usize;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let u = u_of_t(plant.time_s());
        let s = step_open_loop(plant, axis, u)[axis.index()];
        let truth = plant.truth(axis);
        out.push(Record {
            t_s: plant.time_s(),
            u_volts: u,
            rate_rad_s: fused_rate_rad_s(&s),
            omega_true_rad_s: truth.omega_rad_s,
            phi_true_rad: truth.phi_rad,
            pwm_saturated: truth.pwm_saturated,
        });
    }
    out
}

/// Triangle of amplitude `amp_volts` and period `period_s` starting at 0 and rising (Fig. 3.1).
pub fn triangle(t_s: f64, amp_volts: f64, period_s: f64) -> f64 {
    let x = (t_s / period_s + 0.25).rem_euclid(1.0);
    amp_volts * (1.0 - 4.0 * (x - 0.5).abs())
}

/// Least-squares slope of `y` against `t`.
pub fn slope(points: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut n, mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (t, y) in points {
        n += 1.0;
        st += t;
        sy += y;
        stt += t * t;
        sty += t * y;
    }
    (n * sty - st * sy) / (n * stt - st * st)
}

/// Result of a relay experiment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelayResult {
    /// Mean oscillation period from interpolated upward zero crossings, samples.
    pub period_samples: f64,
    /// Amplitude of the fundamental of the rate oscillation, rad/s.
    pub amplitude_rad_s: f64,
    /// π·A/(4·d) (3.9), (rad/s)/V.
    pub k180: f64,
    /// Oscillation frequency, Hz.
    pub freq_hz: f64,
}

/// Sampled relay at the gyro, reference 0: u_n = −d·sgn(y_n) (3.8). Settles for `settle_s`,
/// then measures over `measure_s`. `None` if it does not oscillate.
pub fn relay(
    plant: &mut Plant,
    axis: Axis,
    d_volts: f64,
    settle_s: f64,
    measure_s: f64,
) -> Option<RelayResult> {
    let mut y = fused_rate_rad_s(&plant.sample()[axis.index()]);
    let settle = (settle_s * FS_HZ).round() as usize;
    let n = (measure_s * FS_HZ).round() as usize;
    let mut ys = Vec::with_capacity(n);
    for k in 0..settle + n {
        let u = if y >= 0.0 { -d_volts } else { d_volts };
        y = fused_rate_rad_s(&step_open_loop(plant, axis, u)[axis.index()]);
        if k >= settle {
            ys.push(y);
        }
    }
    // Interpolated upward zero crossings (4.10).
    let mut crossings = Vec::new();
    for k in 1..ys.len() {
        if ys[k - 1] < 0.0 && ys[k] >= 0.0 {
            crossings.push((k - 1) as f64 + ys[k - 1] / (ys[k - 1] - ys[k]));
        }
    }
    if crossings.len() < 3 {
        return None;
    }
    let first = crossings[0];
    let last = *crossings.last()?;
    let periods = (crossings.len() - 1) as f64;
    let period = (last - first) / periods;
    // Fundamental over the whole periods between the first and last crossing.
    let w = std::f64::consts::TAU / period;
    let (k0, k1) = (first.ceil() as usize, last.floor() as usize);
    let mut acc = Complex::new(0.0, 0.0);
    for (k, &v) in ys.iter().enumerate().take(k1 + 1).skip(k0) {
        acc += Complex::from_polar(v, -w * k as f64);
    }
    let amp = 2.0 * acc.norm() / (k1 + 1 - k0) as f64;
    Some(RelayResult {
        period_samples: period,
        amplitude_rad_s: amp,
        k180: std::f64::consts::PI * amp / (4.0 * d_volts),
        freq_hz: FS_HZ / period,
    })
}

/// Open-loop sine injection u_n = a·cos(2π·f·n·Ts) and correlation of the rate with the
/// input over whole periods (4.1)–(4.8): returns Y/U at `f_hz` after `settle_s`.
/// Choose `f_hz·measure_s` integral (whole periods).
pub fn sine_response(
    plant: &mut Plant,
    axis: Axis,
    f_hz: f64,
    amp_volts: f64,
    settle_s: f64,
    measure_s: f64,
) -> Complex<f64> {
    let settle = (settle_s * FS_HZ).round() as usize;
    let n = (measure_s * FS_HZ).round() as usize;
    let w = std::f64::consts::TAU * f_hz * TS_S;
    let (mut cy, mut cu) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
    for k in 0..settle + n {
        // y_k is the sample of tick k; u_k answers it.
        let y = fused_rate_rad_s(&plant.sample()[axis.index()]);
        let u = amp_volts * (w * k as f64).cos();
        step_open_loop(plant, axis, u);
        if k >= settle {
            let e = Complex::from_polar(1.0, -w * k as f64);
            cy += e * y;
            cu += e * u;
        }
    }
    cy / cu
}

// ---- The validation checks as measurements (the tests in `tests/` assert on them) ----

/// One open-loop step of check 2: measured and analytic slope and top speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCheck {
    pub u_volts: f64,
    /// Least-squares slope of the fused gyro rate over [0.05, 0.3] s while below 80 % of the
    /// PWM saturation speed (3.7), rad/s².
    pub slope_rad_s2: f64,
    /// α·(u − u_f) (3.14).
    pub slope_analytic_rad_s2: f64,
    /// True rate after 4 s, rad/s.
    pub top_speed_rad_s: f64,
    /// (Umax/2 − R·fc/Kt)/Kb.
    pub top_speed_analytic_rad_s: f64,
}

/// Check 2 (Fig. 3.9, (3.14)): azimuth open-loop steps of 7.5 V and 10 V.
pub fn check_steps(cfg: &PlantConfig) -> Result<Vec<StepCheck>, crate::ConfigError> {
    let mut out = Vec::new();
    for u in [7.5, 10.0] {
        let mut plant = Plant::new(cfg, 1)?;
        let lm = plant.linear_model(Axis::Az);
        let rec = run_open_loop(&mut plant, Axis::Az, 4.0, |_| u);
        // The pre-sliding phase of the friction lasts ≈ 50 ms; "at low speed" (docs/MODEL.md §6)
        // = below 80 % of the PWM saturation speed (at 10 V ≈ 1.0 rad/s, reached at ≈ 0.15 s).
        let w_sat = 0.8 * lm.pwm_saturation_speed_rad_s(u).abs();
        let slope_rad_s2 = slope(
            rec.iter()
                .filter(|r| r.t_s > 0.05 && r.t_s <= 0.3 && r.rate_rad_s < w_sat)
                .map(|r| (r.t_s, r.rate_rad_s)),
        );
        out.push(StepCheck {
            u_volts: u,
            slope_rad_s2,
            slope_analytic_rad_s2: lm.step_acceleration_rad_s2(u),
            top_speed_rad_s: rec.last().map_or(0.0, |r| r.omega_true_rad_s),
            top_speed_analytic_rad_s: lm.pwm_top_speed_rad_s(),
        });
    }
    Ok(out)
}

/// The half-periods (samples) a sampled relay should settle to: from the −180° frequency
/// of (2.18)·e^(−s·delay), rounded, or one more (the sampled relay adds up to one sample,
/// §4.2.1). 6 or 7 for the default plant (256/6 or 256/7 Hz).
pub fn expected_relay_half_periods(lm: &LinearModel) -> [f64; 2] {
    // Unwrapped phase: arg of the rational part (between 0 and −180°) minus ω·delay.
    let phase = |f: f64| {
        let wl = std::f64::consts::TAU * f * lm.delay_s;
        (lm.response(f) * Complex::from_polar(1.0, wl)).arg() - wl
    };
    let (mut lo, mut hi) = (0.1, 250.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if phase(mid) > -std::f64::consts::PI {
            lo = mid
        } else {
            hi = mid
        }
    }
    let h = (FS_HZ / (2.0 * lo)).round();
    [h, h + 1.0]
}

/// Result of check 3 for one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelayCheck {
    pub axis: Axis,
    /// `None` if the relay did not oscillate.
    pub result: Option<RelayResult>,
    /// [`expected_relay_half_periods`] for this axis.
    pub expected_half_periods: [f64; 2],
}

/// Check 3 (§4.2.1): relay d = 1 V at the gyro, both axes.
pub fn check_relay_frequency(cfg: &PlantConfig) -> Result<Vec<RelayCheck>, crate::ConfigError> {
    let mut out = Vec::new();
    for axis in Axis::ALL {
        let mut plant = Plant::new(cfg, 2)?;
        let lm = plant.linear_model(axis);
        out.push(RelayCheck {
            axis,
            result: relay(&mut plant, axis, 1.0, 1.0, 2.0),
            expected_half_periods: expected_relay_half_periods(&lm),
        });
    }
    Ok(out)
}

/// Check 5 ((3.6)–(3.7)): azimuth u = −9 V from rest; returns (measured onset rate,
/// exact (3.7) with finite Ka, (3.7) with Ka → ∞), rad/s. `None` if it never saturates.
pub fn check_pwm_onset(cfg: &PlantConfig) -> Result<Option<(f64, f64, f64)>, crate::ConfigError> {
    let mut plant = Plant::new(cfg, 3)?;
    let lm = plant.linear_model(Axis::Az);
    let rec = run_open_loop(&mut plant, Axis::Az, 2.0, |_| -9.0);
    // Skip the current's rise at the step (the PWM saturates for a few hundred µs there).
    let onset = rec
        .iter()
        .find(|r| r.omega_true_rad_s < -0.3 && r.pwm_saturated);
    Ok(onset.map(|r| {
        (
            r.omega_true_rad_s,
            lm.pwm_saturation_speed_rad_s(-9.0),
            lm.pwm_saturation_speed_infinite_ka_rad_s(-9.0),
        )
    }))
}

/// One point of check 6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FraPoint {
    pub axis: Axis,
    pub f_hz: f64,
    pub amp_volts: f64,
    pub measured: Complex<f64>,
    /// [`LinearModel::sampled_response`].
    pub sampled: Complex<f64>,
    /// [`LinearModel::response`]: (2.18)·e^(−s·delay).
    pub continuous: Complex<f64>,
}

/// Check 6: sine injection on u (friction off — the caller's config is copied and its
/// Coulomb friction zeroed), 12 log-spaced frequencies f = m/8 Hz from 0.5 to 100 Hz,
/// 8 s windows of whole periods.
pub fn check_frequency_response(cfg: &PlantConfig) -> Result<Vec<FraPoint>, crate::ConfigError> {
    let mut cfg = cfg.clone();
    cfg.az.coulomb_friction_nm = 0.0;
    cfg.el.coulomb_friction_nm = 0.0;
    let ms = [4u32, 7, 12, 21, 36, 62, 106, 180, 310, 480, 720, 800];
    let mut out = Vec::new();
    for axis in Axis::ALL {
        for &m in &ms {
            let f = f64::from(m) / 8.0;
            let mut plant = Plant::new(&cfg, 4)?;
            let lm = plant.linear_model(axis);
            let continuous = lm.response(f);
            // Small signal: the rate stays within the fine channel, and the D/A step per tick
            // a·2π·f·Ts stays below 0.9·10/Ka = 0.15 V, so the TR-Driv reference never
            // saturates on a step (a larger step saturates the PWM for the current's slew
            // time and adds lag: a large-signal effect the linear model does not have).
            let amp = (0.2 / continuous.norm())
                .min(0.9 * 10.0 / lm.ka / (std::f64::consts::TAU * f * TS_S))
                .min(0.5 * lm.us_volts);
            let measured = sine_response(&mut plant, axis, f, amp, 1.0, 8.0);
            out.push(FraPoint {
                axis,
                f_hz: f,
                amp_volts: amp,
                measured,
                sampled: lm.sampled_response(f),
                continuous,
            });
        }
    }
    Ok(out)
}
