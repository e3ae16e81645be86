//! Checks 2, 3, 5 and 6 of the validation, shared by `validation.rs` (default plant, also
//! against the thesis' numbers) and `perturbed.rs` (a perturbed plant file, against the
//! analytic values of that plant only). The measurements live in
//! `vcan_sim::plant::experiments`; the tolerances live here.

use vcan_sim::PlantConfig;
use vcan_sim::plant::experiments;

fn db(x: f64) -> f64 {
    20.0 * x.log10()
}

/// Check 2: open-loop steps — slope "at low speed" ≈ α·(u − u_f) (3.14) within 10 % and a
/// common top speed (Umax/2 − R·fc/Kt)/Kb within 5 % (back-EMF vs Umax, Fig. 3.9).
pub fn assert_steps(cfg: &PlantConfig, thesis: bool) {
    for c in experiments::check_steps(cfg).expect("valid plant") {
        eprintln!(
            "step {} V: slope {:.3} rad/s² (analytic {:.3}), top speed {:.3} rad/s (analytic {:.3})",
            c.u_volts,
            c.slope_rad_s2,
            c.slope_analytic_rad_s2,
            c.top_speed_rad_s,
            c.top_speed_analytic_rad_s
        );
        assert!(
            (c.slope_rad_s2 / c.slope_analytic_rad_s2 - 1.0).abs() < 0.10,
            "{c:?}"
        );
        assert!(
            (c.top_speed_rad_s / c.top_speed_analytic_rad_s - 1.0).abs() < 0.05,
            "{c:?}"
        );
        if thesis {
            let t = if c.u_volts == 7.5 { 3.4 } else { 6.8 }; // (3.14)
            assert!(
                (c.slope_rad_s2 / t - 1.0).abs() < 0.10,
                "{c:?} vs thesis {t}"
            );
        }
    }
}

/// Check 3: sampled relay, d = 1 V: half-period = the analytic −180° half-period (rounded)
/// or one sample more (§4.2.1; 6 or 7 samples for the default delay).
pub fn assert_relay_frequency(cfg: &PlantConfig) {
    for c in experiments::check_relay_frequency(cfg).expect("valid plant") {
        let (axis, [h0, h1]) = (c.axis, c.expected_half_periods);
        let r = c
            .result
            .unwrap_or_else(|| panic!("{axis}: relay does not oscillate"));
        let half = r.period_samples / 2.0;
        eprintln!(
            "relay {axis} d=1 V: period {:.3} samples ({:.2} Hz), expected half-period {h0} or {h1}; K180 {:.5}",
            r.period_samples, r.freq_hz, r.k180
        );
        assert!(
            half > h0 - 0.15 && half < h1 + 0.15,
            "{axis}: half-period {half}, expected {h0}..{h1}"
        );
    }
}

/// Check 5: PWM saturation onset at u = −9 V, exact (3.7) with finite Ka within 2 %.
pub fn assert_pwm_onset(cfg: &PlantConfig, thesis: bool) {
    let (onset, exact, inf) = experiments::check_pwm_onset(cfg)
        .expect("valid plant")
        .expect("PWM saturates");
    eprintln!("PWM onset at u=-9 V: {onset:.4} rad/s, exact (3.7) {exact:.4}, Ka→∞ {inf:.4}");
    assert!(
        (onset / exact - 1.0).abs() < 0.02,
        "onset {onset} vs exact {exact}"
    );
    if thesis {
        assert!(
            (onset / -1.38 - 1.0).abs() < 0.07,
            "onset {onset} vs thesis -1.38"
        ); // (3.7)
    }
}

/// Check 6: small-signal frequency response by sine injection (4.1)–(4.8), friction off.
/// Against the exactly sampled (2.18) with the loop delay: 0.05 dB / 0.3° from 0.5 to 100 Hz.
/// Against the continuous (2.18)·e^(−s·delay): 3° everywhere, 0.5 dB up to 60 Hz; above,
/// the D/A hold with a fractional delay costs x/tan(x), x = π·f/fs (−0.95 dB at 90 Hz,
/// −1.2 dB at 100 Hz), which the sampled model contains and the continuous one does not.
pub fn assert_frequency_response(cfg: &PlantConfig) {
    for p in experiments::check_frequency_response(cfg).expect("valid plant") {
        let d_s = db(p.measured.norm() / p.sampled.norm());
        let ph_s = (p.measured / p.sampled).arg().to_degrees();
        let d_c = db(p.measured.norm() / p.continuous.norm());
        let ph_c = (p.measured / p.continuous).arg().to_degrees();
        eprintln!(
            "FRA {} {:7.3} Hz (a = {:.3} V): |H| {:8.3} dB ∠{:8.2}°; vs sampled {d_s:+.4} dB {ph_s:+.3}°; vs (2.18)e^-sL {d_c:+.3} dB {ph_c:+.3}°",
            p.axis,
            p.f_hz,
            p.amp_volts,
            db(p.measured.norm()),
            p.measured.arg().to_degrees()
        );
        assert!(
            d_s.abs() < 0.05 && ph_s.abs() < 0.3,
            "{} {} Hz vs sampled model",
            p.axis,
            p.f_hz
        );
        assert!(ph_c.abs() < 3.0, "{} {} Hz phase vs (2.18)", p.axis, p.f_hz);
        if p.f_hz <= 60.0 {
            assert!(d_c.abs() < 0.5, "{} {} Hz gain vs (2.18)", p.axis, p.f_hz);
        }
    }
}
