//! Validation of the emulator against the behaviour of the real director (docs/MODEL.md §6,
//! thesis ch. 3) and against the analytic model of the same configuration.
//! Each test drives the plant like a controller: commutate from the resolver, step.
//! Run with `--nocapture` to see the measured numbers.

use hal::{Axis, FS_HZ, PhaseRefs, TS_S};
use vcan_sim::plant::experiments::{self, fused_rate_rad_s, relay, run_open_loop, slope};

use vcan_sim::{Plant, PlantConfig, commutate};

mod checks;
use checks::{assert_frequency_response, assert_pwm_onset, assert_relay_frequency, assert_steps};

fn quiet() -> PlantConfig {
    let mut cfg = PlantConfig::default();
    cfg.noise.scale = 0.0;
    cfg
}

// ---- the validation tests on the default plant ----

/// Check 1: slow azimuth triangle ±10 V, period 8 s: no motion until |u| ≈ 5 V (Fig. 3.1).
#[test]
fn triangle_breaks_away_near_5_volts() {
    let mut plant = Plant::new(&quiet(), 5).expect("valid plant");
    let rec = run_open_loop(&mut plant, Axis::Az, 8.0, |t| {
        experiments::triangle(t, 10.0, 8.0)
    });
    // Break-away: the gyro rate exceeds 0.02 rad/s (pre-sliding creep stays below ≈ 0.01).
    let up = rec
        .iter()
        .find(|r| r.rate_rad_s > 0.02)
        .expect("breaks away upward");
    // Downward: after the axis has come to rest on the falling ramp (25 ticks still).
    let mut still = 0;
    let down = rec
        .iter()
        .filter(|r| r.t_s > 2.0)
        .find(|r| {
            still = if r.rate_rad_s.abs() < 0.02 {
                still + 1
            } else {
                still.min(25)
            };
            still >= 25 && r.rate_rad_s < -0.02
        })
        .expect("breaks away downward");
    let creep = rec
        .iter()
        .filter(|r| r.t_s < up.t_s)
        .map(|r| r.rate_rad_s.abs())
        .fold(0.0, f64::max);
    eprintln!(
        "triangle: break-away up at u = {:.2} V, down at u = {:.2} V; max creep rate {creep:.4} rad/s",
        up.u_volts, down.u_volts
    );
    assert!(
        (4.5..=5.5).contains(&up.u_volts),
        "break-away at {} V",
        up.u_volts
    );
    assert!(
        (-5.5..=-4.5).contains(&down.u_volts),
        "break-away at {} V",
        down.u_volts
    );
    // Creep before break-away is bounded by fc/σ0 ≈ 10 mrad < 1° (docs/PLANT.md).
    let creep_rad = rec
        .iter()
        .filter(|r| r.t_s < up.t_s - 0.1)
        .map(|r| r.phi_true_rad.abs())
        .fold(0.0, f64::max);
    eprintln!(
        "triangle: creep angle before break-away {:.3}°",
        creep_rad.to_degrees()
    );
    assert!(creep_rad.to_degrees() < 1.0);
}

#[test]
fn steps_slopes_and_top_speed() {
    assert_steps(&quiet(), true);
}

#[test]
fn relay_frequency_default_delay() {
    let cfg = quiet();
    assert_relay_frequency(&cfg);
    // The thesis' numbers for the default delay: 256/6 or 256/7 Hz (§4.2.1).
    for axis in Axis::ALL {
        let mut plant = Plant::new(&cfg, 2).expect("valid plant");
        let r = relay(&mut plant, axis, 1.0, 1.0, 2.0).expect("relay oscillates");
        assert!(
            r.period_samples > 11.7 && r.period_samples < 14.3,
            "{axis}: {}",
            r.period_samples
        );
    }
}

/// Check 4: relay gain K180 = π·A/(4d) (3.9): elevation falls above ≈ 2 V (Figs. 3.7, 4.9,
/// PWM current limit (Umax/2)/R), azimuth stays linear up to 10 V (Fig. 3.6).
#[test]
fn relay_gain_versus_amplitude() {
    let cfg = quiet();
    let k = |axis, d| {
        let mut plant = Plant::new(&cfg, 6).expect("valid plant");
        relay(&mut plant, axis, d, 1.0, 2.0)
            .expect("relay oscillates")
            .k180
    };
    let az1 = k(Axis::Az, 1.0);
    for d in [2.0, 5.0, 10.0] {
        let kd = k(Axis::Az, d);
        eprintln!(
            "relay az d={d}: K180 {kd:.5} ({:+.2} % vs d=1 V)",
            100.0 * (kd / az1 - 1.0)
        );
    }
    let el1 = k(Axis::El, 1.0);
    for d in [1.5, 2.0, 3.0, 5.0, 10.0] {
        let kd = k(Axis::El, d);
        eprintln!(
            "relay el d={d}: K180 {kd:.5} ({:+.2} % vs d=1 V)",
            100.0 * (kd / el1 - 1.0)
        );
    }
    // Azimuth: linear within 3 % up to 2 V. (Above, the PWM saturates for the current's
    // slew time L·Δi/(Umax/2 + …) at every relay switch — ≈ 6 ms at 10 V with L = 14 mH —
    // and K180 rises: +17 % at 5 V, +30 % at 10 V. The thesis' Fig. 3.6 shows the azimuth
    // linear to 10 V; see docs/PLANT.md "Known deviations".)
    let az2 = k(Axis::Az, 2.0);
    assert!((az2 / az1 - 1.0).abs() < 0.03, "az d=2: {az2} vs {az1}");
    // Elevation: the PWM current limit (Umax/2)/R = 1.25 A ≙ u ≈ 2 V (Fig. 4.10): the gain
    // falls above ≈ 2 V (Figs. 3.7, 4.9).
    assert!((k(Axis::El, 1.5) / el1 - 1.0).abs() < 0.05);
    assert!(k(Axis::El, 3.0) / el1 < 0.85);
    assert!(k(Axis::El, 5.0) < k(Axis::El, 3.0));
    assert!(k(Axis::El, 10.0) < k(Axis::El, 5.0));
}

#[test]
fn pwm_saturation_onset() {
    assert_pwm_onset(&quiet(), true);
}

#[test]
fn frequency_response_matches_linear_model() {
    assert_frequency_response(&quiet());
}

/// Check 7a: ship motion (2.25) is in the gyro and not in the resolver.
#[test]
fn ship_motion_in_gyro_not_resolver() {
    let mut cfg = quiet();
    cfg.az.coulomb_friction_nm = 0.0;
    cfg.disturbance.ship_amplitude_rad = 0.5;
    cfg.disturbance.ship_freq_hz = 1.0 / std::f64::consts::TAU; // 0.5 rad at 1 rad/s (ch. 6)
    let mut plant = Plant::new(&cfg, 7).expect("valid plant");
    let mut max_err = 0.0_f64;
    let mut max_res = 0.0_f64;
    for _ in 0..(4.0 * FS_HZ) as usize {
        let t = plant.time_s();
        let s = plant.step(&[PhaseRefs::ZERO; 2]);
        let expected = 0.5 * (t + TS_S).cos(); // dR/dt
        max_err = max_err.max((s[0].gyro_coarse_rad_s - expected).abs());
        let r = s[0].resolver_rad;
        max_res = max_res.max(r.min(std::f64::consts::TAU - r));
    }
    eprintln!(
        "ship: max |gyro − dR/dt| {max_err:.2e} rad/s, max resolver excursion {max_res:.2e} rad"
    );
    assert!(
        max_err < 2.0 * 2.6 / 32768.0,
        "gyro misses dR/dt by {max_err}"
    );
    assert!(max_res < 1e-9, "resolver moved by {max_res}");
}

/// Check 7b: elevation driven at +5 V open loop stops at +85° with the flag set (§1).
#[test]
fn elevation_end_stop_holds() {
    let mut plant = Plant::new(&quiet(), 8).expect("valid plant");
    let _ = run_open_loop(&mut plant, Axis::El, 6.0, |_| 5.0);
    let t = plant.truth(Axis::El);
    eprintln!(
        "end stop: φ = {:.4}°, ω = {:.2e}, flag {}",
        t.phi_rad.to_degrees(),
        t.omega_rad_s,
        t.end_stop_hit
    );
    assert!((t.phi_rad.to_degrees() - 85.0).abs() < 1e-9);
    assert!(t.end_stop_hit);
    assert!(t.omega_rad_s.abs() < 1e-9);
    let s = plant.sample()[1];
    assert!((s.resolver_rad - 85f64.to_radians()).abs() < 1e-4);
}

/// Check 7c: a commutation offset ε scales the initial acceleration by cos ε (docs/MODEL.md §2.1).
#[test]
fn commutation_offset_costs_cos_epsilon() {
    let accel = |eps: f64| {
        let mut cfg = quiet();
        cfg.az.coulomb_friction_nm = 0.0;
        cfg.az.commutation_offset_rad = eps;
        let mut plant = Plant::new(&cfg, 9).expect("valid plant");
        // Initial acceleration, at low speed: the delay-induced commutation lag p·ω·delay
        // stays below 0.01 rad electrical.
        let rec = run_open_loop(&mut plant, Axis::Az, 0.06, |_| 3.0);
        slope(
            rec.iter()
                .filter(|r| r.t_s > 0.012)
                .map(|r| (r.t_s, r.omega_true_rad_s)),
        )
    };
    let a0 = accel(0.0);
    for eps in [0.3, 0.7, 1.0] {
        let ratio = accel(eps) / a0;
        eprintln!(
            "commutation ε = {eps}: acceleration ratio {ratio:.4} (cos ε = {:.4})",
            f64::cos(eps)
        );
        assert!((ratio / f64::cos(eps) - 1.0).abs() < 0.01);
    }
}

/// Check 7d: noise at rest (zero command, friction holding) matches docs/MODEL.md §5 / Table 2.1.
#[test]
fn gyro_noise_matches_table_2_1() {
    let cfg = PlantConfig::default();
    let mut plant = Plant::new(&cfg, 10).expect("valid plant");
    let n = (40.0 * FS_HZ) as usize; // 60 periods of 1.5 Hz, 1960 of 49 Hz
    let mut fine = Vec::with_capacity(n);
    let mut coarse = Vec::with_capacity(n);
    for _ in 0..n {
        let s = plant.sample()[0];
        fine.push(s.gyro_fine_rad_s);
        coarse.push(s.gyro_coarse_rad_s);
        plant.step(&[PhaseRefs::ZERO; 2]);
    }
    let amp = |x: &[f64], f: f64| {
        let w = std::f64::consts::TAU * f / FS_HZ;
        let (mut c, mut s) = (0.0, 0.0);
        for (k, v) in x.iter().enumerate() {
            c += v * (w * k as f64).cos();
            s += v * (w * k as f64).sin();
        }
        2.0 * (c * c + s * s).sqrt() / x.len() as f64
    };
    let var = |x: &[f64]| {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len() as f64
    };
    let n = &cfg.az.noise;
    for (name, x, a1, a2, wv) in [
        (
            "fine",
            &fine,
            n.fine_sine1_amp_rad_s,
            n.fine_sine2_amp_rad_s,
            n.fine_white_var_rad2_s2,
        ),
        (
            "coarse",
            &coarse,
            n.coarse_sine1_amp_rad_s,
            n.coarse_sine2_amp_rad_s,
            n.coarse_white_var_rad2_s2,
        ),
    ] {
        let m1 = amp(x, 1.5);
        let m2 = amp(x, 49.0);
        let white = var(x) - m1 * m1 / 2.0 - m2 * m2 / 2.0;
        eprintln!(
            "noise {name}: 1.5 Hz {m1:.3e} (Table 2.1 {a1:.3e}), 49 Hz {m2:.3e} ({a2:.3e}), white var {white:.3e} ({wv:.3e})"
        );
        assert!((m1 / a1 - 1.0).abs() < 0.15);
        assert!((m2 / a2 - 1.0).abs() < 0.15);
        assert!((white / wv - 1.0).abs() < 0.15);
    }
    // White parts uncorrelated between channels (2.32).
    let mf = fine.iter().sum::<f64>() / fine.len() as f64;
    let mc = coarse.iter().sum::<f64>() / coarse.len() as f64;
    let cov: f64 = fine
        .iter()
        .zip(&coarse)
        .map(|(a, b)| (a - mf) * (b - mc))
        .sum::<f64>()
        / fine.len() as f64;
    // The sinusoids are correlated (nearly in phase): Σ A1m·A2m·cos(ψm)/2.
    let sin_cov = 0.5
        * (n.fine_sine1_amp_rad_s * n.coarse_sine1_amp_rad_s * n.coarse_sine1_phase_rad.cos()
            + n.fine_sine2_amp_rad_s * n.coarse_sine2_amp_rad_s * n.coarse_sine2_phase_rad.cos());
    eprintln!("noise cross-covariance {cov:.3e}, sinusoid part {sin_cov:.3e}");
    assert!((cov - sin_cov).abs() < 0.05 * n.fine_white_var_rad2_s2);
}

/// Check 7e: the resolver noise variance (2.40) at rest.
#[test]
fn resolver_noise_matches_2_40() {
    let mut cfg = PlantConfig::default();
    cfg.az.initial_angle_rad = 1.0;
    let mut plant = Plant::new(&cfg, 11).expect("valid plant");
    let n = 20_000;
    let x: Vec<f64> = (0..n)
        .map(|_| plant.step(&[PhaseRefs::ZERO; 2])[0].resolver_rad)
        .collect();
    let m = x.iter().sum::<f64>() / n as f64;
    let v = x.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / n as f64;
    // Quantisation adds LSB²/12 (16 bit per revolution).
    let lsb = std::f64::consts::TAU / 65536.0;
    let expected = 2.9e-9 + lsb * lsb / 12.0;
    eprintln!("resolver variance {v:.3e} (2.9e-9 + LSB²/12 = {expected:.3e})");
    assert!((v / expected - 1.0).abs() < 0.15);
}

/// Check 7f: same seed ⇒ bit-identical samples; different seed ⇒ different.
#[test]
fn seeded_runs_are_reproducible() {
    let run = |seed| {
        let mut plant = Plant::new(&PlantConfig::default(), seed).expect("valid plant");
        let mut out = Vec::new();
        for k in 0..2000 {
            let s = plant.sample();
            let u = if k % 50 < 25 { 3.0 } else { -3.0 };
            let c = commutate(u, s[0].resolver_rad, 8, 0.0);
            let e = commutate(u / 3.0, s[1].resolver_rad, 8, 0.0);
            out.push(plant.step(&[c, e]));
        }
        out
    };
    assert_eq!(run(42), run(42));
    assert_ne!(run(42), run(43));
}

/// Sub-step count: the default (2 per tick) agrees with 16 per tick on a full-model run with
/// friction, saturation and resonance — the integration is exact per regime, so only the
/// regime switches and the commutation angle depend on it.
#[test]
fn substep_count_does_not_matter() {
    let run = |sub| {
        let mut cfg = quiet();
        cfg.timing.substeps_per_tick = sub;
        cfg.az.resonance.enabled = true;
        let mut plant = Plant::new(&cfg, 12).expect("valid plant");
        let rec = run_open_loop(&mut plant, Axis::Az, 1.5, |t| {
            experiments::triangle(t, 10.0, 1.0)
        });
        rec.iter().map(|r| r.omega_true_rad_s).collect::<Vec<_>>()
    };
    let a = run(2);
    let b = run(16);
    let max = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    let peak = b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    eprintln!("sub-steps 2 vs 16: max |Δω| {max:.2e} rad/s of peak {peak:.3}");
    assert!(max < 3e-3 * peak);
}

/// The gyro's fine channel saturates at ±0.65 rad/s, the coarse at ±2.6 (docs/MODEL.md §5).
#[test]
fn gyro_channels_saturate() {
    let mut plant = Plant::new(&quiet(), 13).expect("valid plant");
    let _ = run_open_loop(&mut plant, Axis::Az, 2.0, |_| 10.0);
    let s = plant.sample()[0];
    let t = plant.truth(Axis::Az);
    assert!(t.omega_rad_s > 2.6);
    assert!((s.gyro_fine_rad_s - 32767.0 * 0.65 / 32768.0).abs() < 1e-12);
    assert!((s.gyro_coarse_rad_s - 32767.0 * 2.6 / 32768.0).abs() < 1e-12);
    let _ = fused_rate_rad_s(&s);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

    /// Any command sequence (including out-of-range and non-finite references) gives finite
    /// samples on the codec count grid and within the channel ranges (docs/MODEL.md §5).
    #[test]
    fn samples_stay_on_the_codec_grid(
        refs in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0, proptest::bool::ANY, 0u8..8), 200),
        seed in 0u64..1000,
    ) {
        let mut plant = Plant::new(&PlantConfig::default(), seed).expect("valid plant");
        for (r, s, en, special) in refs {
            let r = match special { 0 => f64::NAN, 1 => f64::INFINITY, _ => r };
            let c = PhaseRefs { i_r_ref_volts: r, i_s_ref_volts: s, enable: en };
            for a in plant.step(&[c, c]) {
                let fine = a.gyro_fine_rad_s / (0.65 / 32768.0);
                let coarse = a.gyro_coarse_rad_s / (2.6 / 32768.0);
                let res = a.resolver_rad / (std::f64::consts::TAU / 65536.0);
                for (v, lo, hi) in [(fine, -32768.0, 32767.0), (coarse, -32768.0, 32767.0), (res, 0.0, 65535.0)] {
                    proptest::prop_assert!(v.is_finite() && v >= lo && v <= hi);
                    proptest::prop_assert!((v - v.round()).abs() < 1e-6);
                }
            }
            let t = plant.truth(Axis::El);
            proptest::prop_assert!(t.phi_rad <= 85f64.to_radians() + 1e-12);
            proptest::prop_assert!(t.phi_rad >= -35f64.to_radians() - 1e-12);
        }
    }
}

/// External torque (2.14): with friction off, W decelerates the axis at W/J; the configured
/// torque step adds at its time.
#[test]
fn external_torque_and_torque_step() {
    let mut cfg = quiet();
    cfg.az.coulomb_friction_nm = 0.0;
    cfg.disturbance.torque_step_nm = 3.0;
    cfg.disturbance.torque_step_time_s = 0.5;
    let mut plant = Plant::new(&cfg, 14).expect("valid plant");
    plant.set_external_torque_nm(Axis::Az, 6.0);
    let rec: Vec<(f64, f64)> = (0..512)
        .map(|_| {
            plant.step(&[PhaseRefs::ZERO; 2]);
            (plant.time_s(), plant.truth(Axis::Az).omega_rad_s)
        })
        .collect();
    let a1 = slope(rec.iter().copied().filter(|(t, _)| *t > 0.05 && *t < 0.45));
    let a2 = slope(rec.iter().copied().filter(|(t, _)| *t > 0.55));
    eprintln!("external torque: {a1:.4} rad/s² (−6/3 = −2), with step {a2:.4} (−9/3 = −3)");
    assert!((a1 / -2.0 - 1.0).abs() < 1e-3);
    assert!((a2 / -3.0 - 1.0).abs() < 1e-3);
}

/// Two-mass resonance (App. C): the gyro (load) side gains 1/(2ζ)·√(1 + 4ζ²) over the rigid
/// axis at the free–free frequency: k = ω_r²·J1·J2/J, b = 2ζ·ω_r·J1·J2/J
/// ⇒ |(b·s + k)/(J1·J2/J·s² + b·s + k)| at ω_r = √(1 + 1/(2ζ)²) = 10.05 for ζ = 0.05.
#[test]
fn resonance_peak_at_configured_frequency() {
    let mut rigid = quiet();
    rigid.az.coulomb_friction_nm = 0.0;
    let mut res = rigid.clone();
    res.az.resonance.enabled = true;
    res.az.resonance.freq_hz = 45.0;
    res.az.resonance.damping_ratio = 0.05;
    let h = |cfg: &PlantConfig| {
        let mut plant = Plant::new(cfg, 15).expect("valid plant");
        experiments::sine_response(&mut plant, Axis::Az, 45.0, 0.1, 2.0, 8.0)
    };
    let ratio = (h(&res) / h(&rigid)).norm();
    let expected = (1.0 + 1.0 / (2.0 * 0.05_f64).powi(2)).sqrt();
    eprintln!("resonance gain at 45 Hz: {ratio:.3} (analytic {expected:.3})");
    assert!((ratio / expected - 1.0).abs() < 0.05);
}
