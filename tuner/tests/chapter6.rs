//! Thesis chapter 6 (Figs. 6.1–6.8, docs/MODEL.md §8) as integration tests: the gyro loop closed
//! on the built-in emulator through the real path (IoNode in lockstep → loopback → Gateway →
//! `driver::run_experiment` with `experiments::ClosedLoop`), with PI gains designed on the
//! analytic model of the plant (ZN, AMIGO and the margin PI), so nothing here depends on the
//! identification. Every number asserted says where it comes from; each test prints what it
//! measured (`cargo test -p tuner --test chapter6 -- --nocapture`).

mod common;

use std::f64::consts::{PI, TAU};

use common::{closed_loop, driver_config, gains, linear_model, plant, rel};
use hal::{Axis, TS_S};
use tuner::analysis::{ControllerForm, controller_response};
use tuner::design::{PidGains, Rule};
use tuner::driver::{DriverConfig, SoftLimits};
use tuner::experiments::{REST_S, Reference, Trace};
use tuner::model::{FirstOrderDelay, FrequencyResponse, SecondOrderDelay, predict_step};
use tuner::pid::{Pid, PidConfig};
use vcan_sim::{LinearModel, PlantConfig};

const RULES: [Rule; 3] = [Rule::ZnPi, Rule::AmigoPi, Rule::MarginPi];

/// Elevation start angle for the large steps: 1 rad/s for 1.5 s moves the axis ≈ 1.5 rad,
/// so start just inside the lower end-stop margin (−35° + 5°) and let it run upwards.
const EL_LOW_START_DEG: f64 = -29.0;

/// Soft limits that leave only the end-stop margins (the large reference steps of ch. 6
/// move elevation far beyond the default ±5° tuning band; the end stops are still guarded).
fn wide_limits() -> DriverConfig {
    DriverConfig {
        soft_limits: SoftLimits {
            half_width_deg: 360.0,
            ..SoftLimits::default()
        },
        ..driver_config()
    }
}

/// Overshoot (%), 10→90 % rise time (s, interpolated) and the 5 % settling time (s, last
/// time a 10-sample mean is outside ±5 % of r) of a step response to `r`.
struct Step {
    overshoot_pct: f64,
    rise_s: f64,
    settle_s: f64,
    final_mean: f64,
}

fn step_metrics(tr: &Trace, r: f64) -> Step {
    let y = &tr.gyro_rad_s;
    let peak = y.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let cross = |level: f64| {
        let i = y.iter().position(|&v| v >= level * r)?;
        if i == 0 {
            return Some(0.0);
        }
        let (a, b) = (y[i - 1], y[i]);
        Some(tr.t_s[i - 1] + TS_S * (level * r - a) / (b - a))
    };
    let rise_s = match (cross(0.1), cross(0.9)) {
        (Some(a), Some(b)) => b - a,
        _ => f64::INFINITY,
    };
    let mut settle_s = 0.0;
    for i in 10..y.len() {
        let m = y[i - 10..i].iter().sum::<f64>() / 10.0;
        if (m - r).abs() > 0.05 * r.abs() {
            settle_s = tr.t_s[i];
        }
    }
    let tail = &y[y.len() * 4 / 5..];
    Step {
        overshoot_pct: ((peak - r) / r * 100.0).max(0.0),
        rise_s,
        settle_s,
        final_mean: tail.iter().sum::<f64>() / tail.len() as f64,
    }
}

fn el_low_start() -> PlantConfig {
    plant(&format!(
        "[el]\ninitial_angle_rad = {}\n",
        EL_LOW_START_DEG.to_radians()
    ))
}

/// Figs. 6.1/6.2 (§6.1): the 1 rad/s step saturates the control signal; without anti-windup
/// the integrator winds up and the response overshoots heavily (the thesis plots ≈ 60–70 %
/// in azimuth), with the back-calculation anti-windup (5.7)–(5.9) almost not at all, and the
/// rise time is the same (it is set by the saturated control, not by the controller).
fn large_step(axis: Axis, cfg: &PlantConfig, driver: &DriverConfig, duration_s: f64) {
    for rule in RULES {
        let g = gains(cfg, axis, rule);
        let aw = closed_loop(cfg, axis, g, true, Reference::Step(1.0), duration_s, driver);
        let no = closed_loop(
            cfg,
            axis,
            g,
            false,
            Reference::Step(1.0),
            duration_s,
            driver,
        );
        let (a, n) = (step_metrics(&aw, 1.0), step_metrics(&no, 1.0));
        eprintln!(
            "{axis} {:9} K {:6.2} Ti {:.4}: 1 rad/s step overshoot {:5.1} % with AW / {:5.1} % \
             without; rise {:.4} s / {:.4} s; settle(5 %) {:.3} s / {:.3} s",
            rule.name(),
            g.k,
            g.ti_s,
            a.overshoot_pct,
            n.overshoot_pct,
            a.rise_s,
            n.rise_s,
            a.settle_s,
            n.settle_s
        );
        assert!(
            n.overshoot_pct > 20.0,
            "{axis} {rule:?}: without anti-windup the 1 rad/s step should overshoot heavily \
             (Figs. 6.1/6.2), got {:.1} %",
            n.overshoot_pct
        );
        assert!(
            a.overshoot_pct < 0.5 * n.overshoot_pct && a.overshoot_pct < 15.0,
            "{axis} {rule:?}: anti-windup overshoot {:.1} % vs {:.1} % without",
            a.overshoot_pct,
            n.overshoot_pct
        );
        // §6.1: "without sacrificing rise time" — the control is saturated during the rise.
        assert!(
            rel(a.rise_s, n.rise_s) < 0.15,
            "{axis} {rule:?}: rise {} s with AW vs {} s without",
            a.rise_s,
            n.rise_s
        );
        assert!(
            (a.final_mean - 1.0).abs() < 0.02,
            "{axis} {rule:?}: final {}",
            a.final_mean
        );
    }
}

#[test]
fn fig_6_1_azimuth_1_rad_s_step_anti_windup() {
    let cfg = PlantConfig::default();
    large_step(Axis::Az, &cfg, &driver_config(), 1.0);
}

#[test]
fn fig_6_2_elevation_1_rad_s_step_anti_windup() {
    let cfg = el_low_start();
    // docs/MODEL.md §4: in elevation the PWM saturates at u ≈ 2 V (us of the analytic model).
    let us = linear_model(&cfg, Axis::El).us_volts;
    assert!((us - 2.0).abs() < 0.25, "elevation us {us} V");
    large_step(Axis::El, &cfg, &wide_limits(), 1.5);
}

/// Figs. 6.3/6.4: a 0.1 rad/s step is (mostly) linear; ZN is faster than AMIGO, both settle.
fn small_step(axis: Axis, cfg: &PlantConfig, driver: &DriverConfig) {
    let mut rise = Vec::new();
    for rule in RULES {
        let g = gains(cfg, axis, rule);
        let tr = closed_loop(cfg, axis, g, true, Reference::Step(0.1), 1.0, driver);
        let m = step_metrics(&tr, 0.1);
        let lm = linear_model(cfg, axis);
        let model = FirstOrderDelay {
            alpha: lm.alpha,
            beta: lm.beta,
            delay_s: lm.delay_s,
        };
        let pid = PidConfig {
            us_volts: lm.us_volts,
            ..PidConfig::default()
        };
        let p = predict_step(&model, &g, &pid, 0.1, 1.0, &mut []).expect("prediction");
        eprintln!(
            "{axis} {:9}: 0.1 rad/s step overshoot {:5.1} % (linear {:5.1} %), rise {:.4} s \
             (linear {:.4} s), settle(5 %) {:.3} s, final {:.4} rad/s",
            rule.name(),
            m.overshoot_pct,
            p.overshoot_pct,
            m.rise_s,
            p.rise_time_s,
            m.settle_s,
            m.final_mean
        );
        assert!(
            (m.final_mean - 0.1).abs() < 0.003,
            "{axis} {rule:?}: final {}",
            m.final_mean
        );
        assert!(
            m.settle_s < 0.6,
            "{axis} {rule:?}: settles at {} s",
            m.settle_s
        );
        // Against the linear prediction (tuner::model::predict_step on α/(s+β)·e^(−sL)):
        // friction (on here) slows the start a little and damps the overshoot.
        assert!(
            rel(m.rise_s, p.rise_time_s) < 0.35,
            "{axis} {rule:?}: rise {} s vs linear {} s",
            m.rise_s,
            p.rise_time_s
        );
        assert!(
            m.overshoot_pct < p.overshoot_pct + 5.0,
            "{axis} {rule:?}: overshoot {} % vs linear {} %",
            m.overshoot_pct,
            p.overshoot_pct
        );
        rise.push(m.rise_s);
    }
    assert!(
        rise[0] < 0.8 * rise[1],
        "{axis}: ZN rise {} s should be well below AMIGO's {} s (Figs. 6.3/6.4)",
        rise[0],
        rise[1]
    );
}

#[test]
fn fig_6_3_azimuth_0_1_rad_s_step_zn_faster_than_amigo() {
    small_step(Axis::Az, &PlantConfig::default(), &driver_config());
}

#[test]
fn fig_6_4_elevation_0_1_rad_s_step_zn_faster_than_amigo() {
    small_step(Axis::El, &el_low_start(), &wide_limits());
}

/// Linear prediction of the torque-step response: α/(s+β) with the disturbance W/J as an
/// acceleration (J·dω/dt = Kt·i − W with the fast current loop, (2.14)–(2.24)), the control
/// computed from the sample at tick n acting from n·T + (L − T/2) to (n+1)·T + (L − T/2)
/// (docs/MODEL.md §3), the same discrete PI with anti-windup. Integrated exactly in 64 substeps
/// per tick. Returns (peak |rate|, peak |angle|) after the step at `t_step_s`.
fn predict_torque_step(
    lm: &LinearModel,
    g: PidGains,
    w_nm: f64,
    t_step_s: f64,
    duration_s: f64,
) -> (f64, f64) {
    let pid_cfg = PidConfig {
        us_volts: lm.us_volts,
        ..PidConfig::default()
    };
    let mut pid = Pid::new(g, pid_cfg).expect("pid");
    let n = (duration_s / TS_S).round() as usize;
    let sub = 64;
    let h = TS_S / sub as f64;
    let d = lm.delay_s / TS_S - 0.5; // input delay in samples
    let u_lim = lm.us_volts.min(10.0);
    let (mut w, mut phi) = (0.0f64, 0.0f64);
    let mut us = vec![0.0; n];
    let (mut peak_w, mut peak_phi) = (0.0f64, 0.0f64);
    let a = (-lm.beta * h).exp();
    for k in 0..n {
        us[k] = pid.update(0.0, w).clamp(-u_lim, u_lim);
        for j in 0..sub {
            let t = (k as f64 + j as f64 / sub as f64) * TS_S;
            // Which command acts in this substep (its midpoint).
            let idx = ((t + 0.5 * h) / TS_S - d).floor();
            let u = if idx >= 0.0 { us[idx as usize] } else { 0.0 };
            let acc = lm.alpha * u
                - if t + 0.5 * h >= t_step_s {
                    w_nm / lm.j_kg_m2
                } else {
                    0.0
                };
            // Exact for constant input over the substep: ω' = −βω + acc.
            let w1 = a * w + acc * (1.0 - a) / lm.beta;
            phi += 0.5 * (w + w1) * h;
            w = w1;
        }
        if (k + 1) as f64 * TS_S >= t_step_s {
            peak_w = peak_w.max(w.abs());
            peak_phi = peak_phi.max(phi.abs());
        }
    }
    (peak_w, peak_phi)
}

/// Peak |rate| and peak |angle deviation| after the step at trace time `t_step`.
fn disturbance_peaks(tr: &Trace, t_step: f64) -> (f64, f64) {
    let i0 = tr
        .t_s
        .iter()
        .position(|&t| t >= t_step)
        .expect("step inside trace");
    let before = &tr.gyro_rad_s[i0 / 2..i0];
    let w0 = before.iter().sum::<f64>() / before.len() as f64;
    let phi0 = tr.resolver_rad[i0 - 1];
    let unwrap = |p: f64| (p - phi0 + PI).rem_euclid(TAU) - PI;
    let peak_w = tr.gyro_rad_s[i0..]
        .iter()
        .map(|y| (y - w0).abs())
        .fold(0.0, f64::max);
    let peak_phi = tr.resolver_rad[i0..]
        .iter()
        .map(|&p| unwrap(p).abs())
        .fold(0.0, f64::max);
    (peak_w, peak_phi)
}

/// Figs. 6.5/6.6 (§6.2): a torque step with zero reference; ZN rejects it better than AMIGO.
/// Two runs per design: friction and sensor noise off, against the linear prediction (30 %;
/// noise would bias a peak of a 10⁻⁴ rad signal upwards) and the thesis' plotted magnitudes
/// (factor 2); and the default plant (friction and noise on), where the elasto-plastic
/// friction's pre-sliding spring holds part of the torque, so the deviations are smaller.
fn torque_step(axis: Axis, w_nm: f64, thesis_amigo: (f64, f64)) {
    let t_step = 1.0; // trace time, s
    let duration = 3.0;
    let name = axis.name();
    let dist = format!(
        "[disturbance]\ntorque_step_axis = \"{name}\"\ntorque_step_time_s = {}\n\
         torque_step_nm = {w_nm}\n",
        REST_S + t_step
    );
    let default_plant = plant(&dist);
    let linear_plant = plant(&format!(
        "{dist}[noise]\nscale = 0.0\n[{name}]\ncoulomb_friction_nm = 0.0\n"
    ));
    let lm = linear_model(&linear_plant, axis);
    let drv = driver_config();
    let mut peaks = Vec::new();
    for rule in RULES {
        let g = gains(&linear_plant, axis, rule);
        let (pw, pp) = predict_torque_step(&lm, g, w_nm, t_step, duration);
        let tr = closed_loop(
            &linear_plant,
            axis,
            g,
            true,
            Reference::Zero,
            duration,
            &drv,
        );
        let (mw, mp) = disturbance_peaks(&tr, t_step);
        let tr_f = closed_loop(
            &default_plant,
            axis,
            g,
            true,
            Reference::Zero,
            duration,
            &drv,
        );
        let (fw, fp) = disturbance_peaks(&tr_f, t_step);
        eprintln!(
            "{name} {:9} {w_nm} Nm step: peak rate {:.4} rad/s (linear {:.4}; default plant \
             {:.4}), peak angle {:.3e} rad (linear {:.3e}; default plant {:.3e})",
            rule.name(),
            mw,
            pw,
            fw,
            mp,
            pp,
            fp
        );
        assert!(
            rel(mw, pw) < 0.3,
            "{name} {rule:?}: peak rate {mw} vs linear {pw}"
        );
        assert!(
            rel(mp, pp) < 0.3,
            "{name} {rule:?}: peak angle {mp} vs linear {pp}"
        );
        peaks.push(((mw, mp), (fw, fp)));
    }
    let (zn, amigo) = (peaks[0], peaks[1]);
    // §6.2: "the Ziegler–Nichols tuned controller outperforms the AMIGO tuned controller".
    for (label, z, a) in [("linear", zn.0, amigo.0), ("default", zn.1, amigo.1)] {
        assert!(
            z.0 < a.0 && z.1 < a.1,
            "{name} {label}: ZN {z:?} vs AMIGO {a:?}"
        );
    }
    // The thesis' AMIGO curves (read off Figs. 6.5/6.6), within a factor of 2.
    let (tw, tp) = thesis_amigo;
    let (w, p) = amigo.0;
    eprintln!(
        "{name} AMIGO: peak rate {w:.4} rad/s vs thesis ≈{tw}, angle {p:.3e} rad vs ≈{tp:.1e} \
         (default plant: {:.4}, {:.3e})",
        amigo.1.0, amigo.1.1
    );
    assert!(
        w > tw / 2.0 && w < tw * 2.0,
        "{name}: peak rate {w} vs thesis {tw}"
    );
    assert!(
        p > tp / 2.0 && p < tp * 2.0,
        "{name}: angle {p} vs thesis {tp}"
    );
}

/// Fig. 6.5: azimuth, 20 Nm; AMIGO peaks at ≈ 0.1 rad/s and ≈ 14·10⁻³ rad (plot scales).
#[test]
fn fig_6_5_azimuth_20_nm_torque_step() {
    torque_step(Axis::Az, 20.0, (0.1, 14e-3));
}

/// Fig. 6.6: elevation, 5 Nm; AMIGO peaks at ≈ 0.04 rad/s and ≈ 5·10⁻³ rad (plot scales).
#[test]
fn fig_6_6_elevation_5_nm_torque_step() {
    torque_step(Axis::El, 5.0, (0.04, 5e-3));
}

/// Amplitude of the ω component of `y` over the last `periods` whole periods.
fn fundamental(tr: &Trace, w: f64, periods: f64) -> f64 {
    let n = (periods * TAU / w / TS_S).round() as usize;
    let y = &tr.gyro_rad_s[tr.gyro_rad_s.len() - n..];
    let t = &tr.t_s[tr.t_s.len() - n..];
    let (mut s, mut c) = (0.0, 0.0);
    for (yi, ti) in y.iter().zip(t) {
        s += yi * (w * ti).sin();
        c += yi * (w * ti).cos();
    }
    2.0 / n as f64 * s.hypot(c)
}

/// Figs. 6.7/6.8 (§6.2): ship motion R = 0.5·sin(t) rad with zero reference, friction and
/// sensor noise off. Suppression = ship rate amplitude / residual gyro rate amplitude; the
/// linear prediction is |1 + C·G(j·1)| with G the full second-order model (2.18) of the true
/// plant with its delay and C the discrete PI. The thesis reports ≈ 7000 (ZN), ≈ 1000
/// (AMIGO) for its own model numbers.
fn ship_motion(axis: Axis) {
    let name = axis.name();
    let w = 1.0;
    // With noise on, the gyro noise floor (≈1.5·10⁻³ rad/s) dwarfs the ≈10⁻⁴ rad/s residual.
    let cfg = plant(&format!(
        "[noise]\nscale = 0.0\n[{name}]\ncoulomb_friction_nm = 0.0\nend_stops = false\n\
         [disturbance]\nship_axis = \"{name}\"\nship_amplitude_rad = 0.5\nship_freq_hz = {}\n",
        w / TAU
    ));
    // The deck swings ±0.5 rad under the axis: no band (end stops off for this plant).
    let driver = DriverConfig {
        soft_limits: SoftLimits {
            half_width_deg: 1e4,
            end_stop_low_deg: -1e4,
            end_stop_high_deg: 1e4,
            ..SoftLimits::default()
        },
        ..driver_config()
    }
    // The gyro sees the deck's 0.5 rad/s, the resolver does not (guard cross-check).
    .with_ship_rate_allowance(0.55);
    let lm = linear_model(&cfg, axis);
    let g2 = SecondOrderDelay {
        num: lm.numerator,
        a2: lm.denominator[0],
        a1: lm.denominator[1],
        a0: lm.denominator[2],
        delay_s: lm.delay_s,
    };
    let thesis = [7000.0, 1000.0, f64::NAN];
    let mut factors = Vec::new();
    for (rule, th) in RULES.into_iter().zip(thesis) {
        let g = gains(&cfg, axis, rule);
        let l = controller_response(&g, ControllerForm::Discrete { ts_s: TS_S }, w)
            * g2.freq_response(w);
        let predicted = (l + 1.0).norm();
        let tr = closed_loop(
            &cfg,
            axis,
            g,
            true,
            Reference::Zero,
            3.0 + 2.0 * TAU,
            &driver,
        );
        let residual = fundamental(&tr, w, 2.0);
        let factor = 0.5 * w / residual;
        // The 0.25 s rest takes the ship rate at t = 0 (0.5 rad/s) for a gyro offset, so
        // the loop holds that inertial rate: the axis drifts against the deck at ≈ 0.5 rad/s.
        let drift = tr
            .resolver_rad
            .windows(2)
            .map(|p| (p[1] - p[0] + PI).rem_euclid(TAU) - PI);
        let drift_rad_s = drift.sum::<f64>() / (tr.t_s[tr.t_s.len() - 1] - tr.t_s[0]);
        eprintln!(
            "{name} {:9}: ship-motion suppression {factor:7.0} (linear {predicted:7.0}, thesis \
             {th}), residual {residual:.3e} rad/s, mean drift vs deck {drift_rad_s:.3} rad/s",
            rule.name()
        );
        assert!(
            rel(factor, predicted) < 0.2,
            "{name} {rule:?}: suppression {factor} vs linear {predicted}"
        );
        factors.push(factor);
    }
    assert!(
        factors[0] > factors[1],
        "{name}: ZN {} vs AMIGO {}",
        factors[0],
        factors[1]
    );
}

#[test]
fn fig_6_7_azimuth_ship_motion_suppression() {
    ship_motion(Axis::Az);
}

#[test]
fn fig_6_8_elevation_ship_motion_suppression() {
    ship_motion(Axis::El);
}
