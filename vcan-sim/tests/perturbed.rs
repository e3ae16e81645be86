//! The same checks as `validation.rs` (2: steps, 3: relay frequency, 5: PWM onset, 6:
//! frequency response) on `plants/perturbed.toml` (J +40 %, Kt −10 %, R, L, Kb, friction
//! changed, delay 3.5/512 s), against the analytic values of THAT plant (from
//! `Plant::linear_model`) — no constant retuned.

mod checks;

use checks::{assert_frequency_response, assert_pwm_onset, assert_relay_frequency, assert_steps};
use vcan_sim::PlantConfig;

fn perturbed() -> PlantConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/plants/perturbed.toml");
    let mut cfg = PlantConfig::from_file(path).expect("plants/perturbed.toml is valid");
    cfg.noise.scale = 0.0;
    cfg
}

#[test]
fn perturbed_file_differs_from_defaults() {
    let cfg = perturbed();
    let d = PlantConfig::default();
    assert!((cfg.az.j_kg_m2 - 1.4 * d.az.j_kg_m2).abs() < 1e-12);
    assert!((cfg.el.kt_nm_per_a - 0.9 * d.el.kt_nm_per_a).abs() < 1e-12);
    assert_eq!(cfg.timing.delay_s, 3.5 / 512.0);
    assert_eq!(cfg.el.l_henry, d.el.l_henry); // not named in the file: default kept
}

#[test]
fn perturbed_steps() {
    assert_steps(&perturbed(), false);
}

#[test]
fn perturbed_relay_frequency() {
    assert_relay_frequency(&perturbed());
}

#[test]
fn perturbed_pwm_onset() {
    assert_pwm_onset(&perturbed(), false);
}

#[test]
fn perturbed_frequency_response() {
    assert_frequency_response(&perturbed());
}
