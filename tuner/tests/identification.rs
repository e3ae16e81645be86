//! Identification algorithms against the exact discrete test plant `α/(s+β)·e^(−sL)`
//! (`tuner::testplant`): each test asserts a number against the analytic value of the plant
//! it simulates, with the tolerance and source stated. No constant is retuned per plant.

use hal::{AxisSample, TS_S};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tuner::excitation::{Excitation, ExcitationConfig};
use tuner::fusion::{Fusion, NoiseEstimator};
use tuner::relay::{RelayConfig, RelayError, RelayEvent, RelayExperiment, RelayResult, solve_w180};
use tuner::rls::{RlsConfig, RlsError, RlsEvent, RlsExperiment, RlsResult};
use tuner::testplant::{TestPlant, TestPlantConfig};

/// Fused white-noise variance of the gyro at rest, (rad/s)² (docs/MODEL.md §5, thesis (2.38)).
const FUSED_WHITE_VAR: f64 = 8e-7;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Run the relay ramp on the plant; returns the result and the largest |angle| seen.
fn run_relay(plant: TestPlantConfig, cfg: RelayConfig, hold: bool) -> (RelayResult, f64) {
    let mut p = TestPlant::new(plant);
    let mut relay = RelayExperiment::new(cfg).expect("valid config");
    relay.set_angle_hold(hold);
    let mut max_angle: f64 = 0.0;
    for n in 0..(60 * 512) {
        let y = p.measure_rad_s();
        let angle = p.angle_rad().rem_euclid(2.0 * std::f64::consts::PI);
        let u = relay.handle_sample(n as u16, y, angle);
        p.step(u);
        max_angle = max_angle.max(p.angle_rad().abs());
        while let Some(ev) = relay.poll_event() {
            match ev {
                RelayEvent::Converged => {
                    return (
                        relay.result().expect("result after Converged").clone(),
                        max_angle,
                    );
                }
                RelayEvent::Failed(e) => panic!("relay failed: {e}"),
                RelayEvent::LevelDone(_) => {}
            }
        }
    }
    panic!("relay did not finish in 60 s");
}

/// Check the relay result against the analytic plant: f180 within 3 % of the continuous
/// −180° frequency of α/(s+β)·e^(−sL), α̂ within 3 %, L̂ within half a sample (docs/ARCHITECTURE.md A1).
fn check_relay(name: &str, plant: TestPlantConfig, r: &RelayResult) {
    let w180 = solve_w180(plant.beta, plant.delay_s);
    let f180 = w180 / (2.0 * std::f64::consts::PI);
    eprintln!(
        "{name}: f180 {:.3} Hz (true {:.3}), alpha {:.4} (true {}), L {:.3} samples (true {:.3}), \
         us {:.3} found {}, from d = {} V, A = {:.4e}, f_osc {:.3} Hz, levels {}",
        r.f180_hz,
        f180,
        r.alpha_hat,
        plant.alpha,
        r.delay_s / TS_S,
        plant.delay_s / TS_S,
        r.us_volts,
        r.us_found,
        r.d_volts,
        r.amplitude_rad_s,
        r.w_osc_rad_s / (2.0 * std::f64::consts::PI),
        r.levels.len()
    );
    assert!(
        rel(r.f180_hz, f180) < 0.03,
        "{name}: f180 {} vs {f180}",
        r.f180_hz
    );
    assert!(
        rel(r.alpha_hat, plant.alpha) < 0.03,
        "{name}: alpha {}",
        r.alpha_hat
    );
    assert!(
        (r.delay_s - plant.delay_s).abs() < 0.5 * TS_S,
        "{name}: L {}",
        r.delay_s
    );
}

#[test]
fn relay_azimuth_nominal() {
    let plant = TestPlantConfig::azimuth();
    let (r, _) = run_relay(plant, RelayConfig::default(), false);
    check_relay("az", plant, &r);
    // No PWM saturation in the plant: the ramp reaches 10 V without a drop (docs/MODEL.md §4).
    assert!(!r.us_found);
    assert_eq!(r.us_volts, 10.0);
    // Without a drop us is only bounded below, by the highest level whose gain held
    // (within the 10 % drop fraction): the ramp's last full step, 8.39 V.
    let [lo, hi] = r.us_bounds_volts.expect("bounds at the end of the ramp");
    let top = r.levels.iter().map(|l| l.d_volts).fold(0.0, f64::max);
    assert!(
        hi.is_infinite() && (lo - 0.9 * top).abs() < 1e-9,
        "[{lo}, {hi}], top {top}"
    );
}

#[test]
fn relay_elevation_nominal() {
    let plant = TestPlantConfig::elevation();
    let (r, _) = run_relay(plant, RelayConfig::default(), false);
    check_relay("el", plant, &r);
}

#[test]
fn relay_perturbed_plants_same_constants() {
    let az = TestPlantConfig::azimuth();
    for (name, plant) in [
        (
            "az alpha x0.7",
            TestPlantConfig {
                alpha: 0.7 * az.alpha,
                ..az
            },
        ),
        (
            "az L 3.5/512",
            TestPlantConfig {
                delay_s: 3.5 / 512.0,
                ..az
            },
        ),
        (
            "az L 4/512",
            TestPlantConfig {
                delay_s: 4.0 / 512.0,
                ..az
            },
        ),
        (
            "el L 4/512",
            TestPlantConfig {
                delay_s: 4.0 / 512.0,
                ..TestPlantConfig::elevation()
            },
        ),
    ] {
        let (r, _) = run_relay(plant, RelayConfig::default(), false);
        check_relay(name, plant, &r);
    }
}

/// White gyro noise at the fused level of docs/MODEL.md §5 (σ² = 8e-7) biases nothing beyond the
/// same 3 % / half-sample bounds (the correlations (4.17) are unbiased by white noise).
#[test]
fn relay_with_white_noise() {
    for (name, base) in [
        ("az noise", TestPlantConfig::azimuth()),
        ("el noise", TestPlantConfig::elevation()),
    ] {
        for seed in [1, 2, 3] {
            let plant = TestPlantConfig {
                noise_std_rad_s: FUSED_WHITE_VAR.sqrt(),
                seed,
                ..base
            };
            let cfg = RelayConfig {
                noise_var: FUSED_WHITE_VAR,
                ..RelayConfig::default()
            };
            let (r, _) = run_relay(plant, cfg, false);
            check_relay(name, plant, &r);
        }
    }
}

/// PWM saturation as an input clamp at 2 V (elevation, docs/MODEL.md §4 / Fig. 4.10): the ramp
/// stops at the first level whose α̂ drops by > 10 % and brackets us; the estimate
/// us = d·α̂(d)/α̂_linear is exact for a clamp, so within 5 % of 2 V; α̂ comes from a linear
/// level and stays within 3 %.
#[test]
fn relay_ramp_finds_input_saturation() {
    let plant = TestPlantConfig {
        input_limit_volts: 2.0,
        ..TestPlantConfig::elevation()
    };
    let (r, _) = run_relay(plant, RelayConfig::default(), false);
    check_relay("el us=2V", plant, &r);
    assert!(r.us_found);
    assert!(rel(r.us_volts, 2.0) < 0.05, "us {}", r.us_volts);
    // The ramp's own bracket: the level before the drop held (us ≥ 0.9·d), the last fell.
    let [lo, hi] = r.us_bounds_volts.expect("bounds at the end of the ramp");
    eprintln!("us {} in [{lo}, {hi}]", r.us_volts);
    assert!(lo <= 2.0 && 2.0 <= hi, "us bounds [{lo}, {hi}]");
    assert!(lo <= r.us_volts && r.us_volts <= hi);
    assert!(r.d_volts <= 2.0);
    let last = r.levels.last().expect("levels");
    assert!(last.d_volts > 2.0 && last.d_volts < 2.0 * 1.6 * 1.6);
}

/// The same 2 V clamp under gyro noise ≈ 12× the fused level of docs/MODEL.md §5 (σ = 0.011
/// rad/s), where the elevation levels' SNR a²/(2σ²) lies between 2.9 and 8 and none is
/// "reliable" (≥ 100): the gain-drop test, its allowance widened by 1.5/SNR, still finds the
/// saturation on every seed, us within 30 % (it carries both levels' ≈ 1/SNR scatter).
/// (The emulator's PWM, unlike this clamp, also shrinks the saturated levels' amplitude, to
/// SNR 2.7–3.7: `montecarlo` director 220 of seed 3 is that case, tests/e2e/montecarlo.rs.)
#[test]
fn relay_ramp_finds_input_saturation_in_heavy_noise() {
    let sigma: f64 = 0.011;
    let mut found = 0;
    for seed in 1..=6 {
        let plant = TestPlantConfig {
            input_limit_volts: 2.0,
            noise_std_rad_s: sigma,
            seed,
            ..TestPlantConfig::elevation()
        };
        let cfg = RelayConfig {
            noise_var: sigma * sigma,
            ..RelayConfig::default()
        };
        let (r, _) = run_relay(plant, cfg, false);
        let snr: Vec<String> = r.levels.iter().map(|l| format!("{:.1}", l.snr)).collect();
        eprintln!(
            "seed {seed}: us {:.2} found {} levels {} snr {snr:?}",
            r.us_volts,
            r.us_found,
            r.levels.len()
        );
        if r.us_found {
            found += 1;
            // us = d·α̂(d)/α̂_best carries both levels' scatter (≈ 1/SNR each).
            assert!(rel(r.us_volts, 2.0) < 0.3, "seed {seed}: us {}", r.us_volts);
        }
    }
    assert!(found >= 5, "{found} of 6 ramps found the saturation");
}

/// A gyro offset error ε = 2e-3 rad/s makes the plain relay drift by ≈ ε·t in angle; with
/// the angle hold (k_φ = 1/s) the excursion is bounded by ≈ ε/k_φ = 2 mrad plus the
/// oscillation itself, and the identification is unchanged (same 3 % bounds).
#[test]
fn relay_angle_hold_bounds_the_drift() {
    let plant = TestPlantConfig {
        rate_offset_rad_s: 2e-3,
        ..TestPlantConfig::elevation()
    };
    let cfg = RelayConfig {
        d_max_volts: 2.0,
        ..RelayConfig::default()
    };
    let (free, drift) = run_relay(plant, cfg, false);
    let (held, bounded) = run_relay(plant, cfg, true);
    eprintln!(
        "angle: free {drift:.4e} rad after {} levels, held {bounded:.4e} rad",
        free.levels.len()
    );
    check_relay("el hold", plant, &held);
    assert!(bounded < 0.5 * drift, "hold {bounded} vs free {drift}");
    assert!(bounded < 4e-3, "held excursion {bounded}");
}

/// App. B: weights by the other channel's variance (B.19) give the fused white variance
/// σ1²σ2²/(σ1²+σ2²) (B.20); measured at rest first, then applied to a moving signal.
#[test]
fn fusion_variance_matches_b20() {
    let (v1, v2) = (1.71e-6, 1.51e-6); // docs/MODEL.md §5 channel white variances
    let (off1, off2) = (1e-3, -2e-3);
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut noise = |v: f64| -> f64 {
        let w: f64 = StandardNormal.sample(&mut rng);
        v.sqrt() * w
    };
    let mut est = NoiseEstimator::new();
    for _ in 0..20_000 {
        est.handle_sample(&AxisSample {
            gyro_fine_rad_s: off1 + noise(v1),
            gyro_coarse_rad_s: off2 + noise(v2),
            resolver_rad: 0.0,
        });
    }
    let stats = est.finish().expect("enough samples");
    assert!(rel(stats.var_fine, v1) < 0.05 && rel(stats.var_coarse, v2) < 0.05);
    assert!((stats.mean_fine - off1).abs() < 5.0 * (v1 / 20_000.0).sqrt());
    let fusion = Fusion::from_stats(&stats).expect("valid stats");
    let n = 50_000;
    let (mut s, mut s2) = (0.0, 0.0);
    for i in 0..n {
        let rate = 0.3 * (2.0 * std::f64::consts::PI * 0.5 * i as f64 * TS_S).sin();
        let smp = AxisSample {
            gyro_fine_rad_s: rate + off1 + noise(v1),
            gyro_coarse_rad_s: rate + off2 + noise(v2),
            resolver_rad: 0.0,
        };
        let e = fusion.fuse(&smp) - rate;
        s += e;
        s2 += e * e;
    }
    let var = s2 / n as f64 - (s / n as f64).powi(2);
    let b20 = v1 * v2 / (v1 + v2);
    eprintln!(
        "fused variance {var:.4e}, (B.20) {b20:.4e}, fine weight {:.4}",
        fusion.weight_fine()
    );
    assert!(rel(var, b20) < 0.05);
    assert!(rel(fusion.fused_variance(), b20) < 0.05);
}

/// Coarse channel alone while the fine channel is saturated (|fine| ≥ 0.65·(1 − 0.005)).
#[test]
fn fusion_switches_to_coarse_on_fine_saturation() {
    let f = Fusion::new(1.71e-6, 1.51e-6).expect("valid");
    let sat = AxisSample {
        gyro_fine_rad_s: 0.65,
        gyro_coarse_rad_s: 1.2,
        resolver_rad: 0.0,
    };
    assert_eq!(f.fuse(&sat), 1.2);
    let neg = AxisSample {
        gyro_fine_rad_s: -0.6468,
        gyro_coarse_rad_s: -0.9,
        resolver_rad: 0.0,
    };
    assert_eq!(f.fuse(&neg), -0.9);
    let lin = AxisSample {
        gyro_fine_rad_s: 0.60,
        gyro_coarse_rad_s: 0.62,
        resolver_rad: 0.0,
    };
    let w = 1.51 / (1.71 + 1.51);
    assert!((f.fuse(&lin) - (w * 0.60 + (1.0 - w) * 0.62)).abs() < 1e-12);
}

/// (4.34) reference: RMS as configured (within 5 % over 200 s); its integral — the angle
/// asked of the axis — has RMS √3/(2π)·rms (analytic: ∫ω²/(ω²+a²)³ vs ∫1/(ω²+a²)³) and
/// stays small over 10 s.
#[test]
fn excitation_rms_and_bounded_angle() {
    let rms = 0.1;
    let mut exc = Excitation::new(ExcitationConfig {
        rms_rad_s: rms,
        seed: 3,
    })
    .expect("valid");
    let (mut s2, mut a2, mut angle, mut max10) = (0.0, 0.0, 0.0f64, 0.0f64);
    let n = 200 * 512;
    let skip = 5 * 512; // start-up transient from rest
    for i in 0..n {
        let r = exc.next_rad_s();
        angle += r * TS_S;
        if i < 10 * 512 {
            max10 = max10.max(angle.abs());
        }
        if i >= skip {
            s2 += r * r;
            a2 += angle * angle;
        }
    }
    let m = (n - skip) as f64;
    let (r_rms, a_rms) = ((s2 / m).sqrt(), (a2 / m).sqrt());
    let a_expect = 3f64.sqrt() / (2.0 * std::f64::consts::PI) * rms;
    eprintln!(
        "excitation: rms {r_rms:.4} (cfg {rms}), angle rms {a_rms:.4} (analytic {a_expect:.4}), \
         max |angle| over 10 s {max10:.4} rad ({:.2} deg), Kt {:.3}",
        max10.to_degrees(),
        exc.gain_kt()
    );
    assert!(rel(r_rms, rms) < 0.05);
    assert!(rel(a_rms, a_expect) < 0.25);
    assert!(max10 < 4.0 * a_expect, "angle excursion {max10}");
}

fn run_rls(plant: TestPlantConfig, relay: &RelayResult, rms: f64) -> RlsResult {
    let mut p = TestPlant::new(TestPlantConfig {
        seed: plant.seed + 100,
        ..plant
    });
    let mut cfg = RlsConfig::from_relay(
        relay,
        ExcitationConfig {
            rms_rad_s: rms,
            seed: 11,
        },
    );
    cfg.rate_deadband_rad_s = 3.0 * plant.noise_std_rad_s;
    let mut exp = RlsExperiment::new(cfg).expect("valid config");
    for n in 0..cfg.max_ticks + 10 {
        let y = p.measure_rad_s();
        let u = exp.handle_sample(n as u16, y);
        p.step(u);
        while let Some(ev) = exp.poll_event() {
            match ev {
                RlsEvent::Converged => return exp.result(),
                RlsEvent::Warning(w) => eprintln!("warning {w:?}"),
                RlsEvent::Failed(e) => panic!("rls failed: {e}; at {:?}", exp.estimates()),
            }
        }
    }
    panic!("RLS neither converged nor failed");
}

/// RLS under the P controller from the relay (K = 0.5/K180), model (4.33) and (4.31): α
/// within 3 % and u_f within 10 % of the plant's values (with and without Coulomb friction,
/// noise, input saturation); β within 30 % where (4.31) is the exact model (no friction).
#[test]
fn rls_recovers_alpha_and_coulomb_level() {
    for (name, base, uf, rms, noise) in [
        ("az no friction", TestPlantConfig::azimuth(), 0.0, 0.1, 0.0),
        (
            "el no friction",
            TestPlantConfig::elevation(),
            0.0,
            0.1,
            0.0,
        ),
        ("az", TestPlantConfig::azimuth(), 1.0, 0.1, 0.0),
        (
            "az noise",
            TestPlantConfig::azimuth(),
            1.0,
            0.1,
            FUSED_WHITE_VAR.sqrt(),
        ),
        (
            "el us=2",
            TestPlantConfig {
                input_limit_volts: 2.0,
                ..TestPlantConfig::elevation()
            },
            0.5,
            0.1,
            FUSED_WHITE_VAR.sqrt(),
        ),
    ] {
        let plant = TestPlantConfig {
            coulomb_volts: uf,
            noise_std_rad_s: noise,
            ..base
        };
        let cfg = RelayConfig {
            noise_var: noise * noise,
            ..RelayConfig::default()
        };
        let (relay, _) = run_relay(plant, cfg, false);
        let r = run_rls(plant, &relay, rms);
        eprintln!(
            "{name}: alpha {:.4} (true {}), uf {:.4} (true {uf}), beta {:.4} (true {}), \
             alpha(4.31) {:.4}, uf(4.31) {:.4}, ticks {}, relay alpha {:.4} L {:.3}, RLS L {:.3}",
            r.alpha,
            plant.alpha,
            r.uf_volts,
            r.beta,
            plant.beta,
            r.alpha_431,
            r.uf_431_volts,
            r.ticks,
            relay.alpha_hat,
            relay.delay_s / TS_S,
            r.delay_s / TS_S
        );
        assert!(r.converged);
        assert!(
            rel(r.alpha, plant.alpha) < 0.03,
            "{name}: alpha {}",
            r.alpha
        );
        // u_f within 10 % (or 0.01 V when the plant has none)
        assert!(
            (r.uf_volts - uf).abs() <= (0.1 * uf).max(0.01),
            "{name}: uf {}",
            r.uf_volts
        );
        eprintln!(
            "{name}: uf {:.4} ± {:.4} (z {:.2})",
            r.uf_volts,
            r.uf_std_volts,
            (r.uf_volts - uf) / r.uf_std_volts
        );
        // The consistency warning fires exactly when relay and RLS α differ by > 15 %
        // (on the pure-Coulomb plants the relay α̂ is held back by friction: el −13 %).
        let diff = (r.alpha - relay.alpha_hat).abs() / relay.alpha_hat;
        assert_eq!(r.warning.is_some(), diff > 0.15, "{name}: {:?}", r.warning);
        if uf == 0.0 {
            // Without friction (4.31) is the exact ZOH model of the plant: β within 30 %.
            // With friction β is not identified (the Coulomb-model mismatch near zero speed
            // outweighs β·y; see the printed numbers and the report): not asserted.
            assert!(rel(r.beta, plant.beta) < 0.30, "{name}: beta {}", r.beta);
        }
        assert!(!r.history.is_empty() && r.history.len() <= r.history.capacity());
    }
}

/// An axis that never moves (Coulomb level 20 V > d_max): every level times out, the
/// experiment ends with Failed(NoOscillation) — an event, no panic — and commands 0 after.
#[test]
fn relay_no_oscillation_is_an_event() {
    let plant = TestPlantConfig {
        coulomb_volts: 20.0,
        ..TestPlantConfig::azimuth()
    };
    let mut p = TestPlant::new(plant);
    let mut relay = RelayExperiment::new(RelayConfig::default()).expect("valid");
    let mut failed_at = None;
    for n in 0..(20 * 512u32) {
        let u = relay.handle_sample(n as u16, p.measure_rad_s(), 0.0);
        if failed_at.is_some() {
            assert_eq!(u, 0.0);
        }
        p.step(u);
        while let Some(ev) = relay.poll_event() {
            if let RelayEvent::Failed(e) = ev {
                assert!(matches!(e, RelayError::NoOscillation { .. }), "{e}");
                failed_at = Some(n);
            }
        }
    }
    // 8 levels (0.5 V · 1.6^k up to 10 V) × (512 + 1) ticks without a crossing (config).
    let n = failed_at.expect("must fail");
    assert!((8 * 512..=8 * 514).contains(&n), "failed at tick {n}");
}

/// set_max_amplitude (elevation soft limits): the relay never commands more than the limit
/// after the call, and the ramp ends there (us = limit, not found).
#[test]
fn relay_respects_max_amplitude() {
    let plant = TestPlantConfig::elevation();
    let mut p = TestPlant::new(plant);
    let mut relay = RelayExperiment::new(RelayConfig::default()).expect("valid");
    let mut limited = false;
    for n in 0..(30 * 512u32) {
        if n == 200 {
            relay.set_max_amplitude(1.0);
            limited = true;
        }
        let u = relay.handle_sample(n as u16, p.measure_rad_s(), 0.0);
        if limited {
            assert!(u.abs() <= 1.0, "u {u} above the limit");
        }
        p.step(u);
        let mut done = false;
        while let Some(ev) = relay.poll_event() {
            assert!(!matches!(ev, RelayEvent::Failed(_)), "{ev:?}");
            done |= ev == RelayEvent::Converged;
        }
        if done {
            break;
        }
    }
    let r = relay.result().expect("finished");
    assert!(
        r.d_volts <= 1.0 && !r.us_found && r.us_volts == 1.0,
        "{r:?}"
    );
    check_relay("el limited", plant, r);
}

/// A NaN rate is a Failed(NonFinite) event and the command is 0 (no panic).
#[test]
fn relay_and_rls_report_nan_as_event() {
    let mut relay = RelayExperiment::new(RelayConfig::default()).expect("valid");
    assert_eq!(relay.handle_sample(0, f64::NAN, 0.0), 0.0);
    assert_eq!(
        relay.poll_event(),
        Some(RelayEvent::Failed(RelayError::NonFinite))
    );
    let (r, _) = run_relay(TestPlantConfig::azimuth(), RelayConfig::default(), false);
    let cfg = RlsConfig::from_relay(&r, ExcitationConfig::default());
    let mut rls = RlsExperiment::new(cfg).expect("valid");
    assert_eq!(rls.handle_sample(0, f64::NAN), 0.0);
    assert_eq!(
        rls.poll_event(),
        Some(RlsEvent::Failed(RlsError::NonFinite))
    );
}

/// The relay/RLS consistency warning: a relay α 30 % above the plant's makes RLS (which
/// finds the true α) warn with rel_diff ≈ 1 − 1/1.3 = 0.23 (> 0.15 configured).
#[test]
fn rls_warns_when_relay_and_rls_disagree() {
    let plant = TestPlantConfig::azimuth();
    let (relay, _) = run_relay(plant, RelayConfig::default(), false);
    let mut cfg = RlsConfig::from_relay(
        &relay,
        ExcitationConfig {
            rms_rad_s: 0.1,
            seed: 5,
        },
    );
    cfg.relay_alpha = Some(1.3 * plant.alpha);
    let mut p = TestPlant::new(plant);
    let mut exp = RlsExperiment::new(cfg).expect("valid");
    let mut warned = None;
    for n in 0..cfg.max_ticks {
        let u = exp.handle_sample(n as u16, p.measure_rad_s());
        p.step(u);
        while let Some(ev) = exp.poll_event() {
            if let RlsEvent::Warning(w) = ev {
                warned = Some(w);
            }
        }
        if exp.is_done() {
            break;
        }
    }
    let w = warned.expect("warning expected");
    assert!((w.rel_diff - (1.0 - 1.0 / 1.3)).abs() < 0.01, "{w:?}");
    assert_eq!(exp.result().warning, Some(w));
}
