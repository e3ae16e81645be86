//! The plant file loader, `vcan_sim::PlantConfig::from_toml_str`, on arbitrary text.
//!
//! Invariants:
//! * never panics; a refusal is a typed `ConfigError` with a message;
//! * an accepted file validates, serialises back to TOML that loads to the same config;
//! * an accepted file builds a `Plant` (`Plant::new` refuses only an axis too stiff to
//!   discretise at 512 Hz, with a typed error, never hangs), and 32 ticks at full-scale alternating references with the drive enabled
//!   give finite samples inside the sensor ranges and a finite true state.
#![no_main]

use std::f64::consts::TAU;
use std::hash::{Hash, Hasher};

use hal::{Axis, PhaseRefs};
use libfuzzer_sys::fuzz_target;
use vcan_sim::{ConfigError, Plant, PlantConfig};

const TICKS: u32 = 32;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let cfg = match PlantConfig::from_toml_str(text) {
        Ok(cfg) => cfg,
        Err(e) => {
            assert!(!e.to_string().is_empty());
            return;
        }
    };
    cfg.validate().expect("an accepted plant file validates");
    let again = toml::to_string(&cfg).expect("a config serialises");
    let back = PlantConfig::from_toml_str(&again)
        .unwrap_or_else(|e| panic!("re-serialised config refused: {e}\n{again}"));
    assert_eq!(back, cfg, "TOML round trip\n{again}");

    let mut h = std::collections::hash_map::DefaultHasher::new();
    data.hash(&mut h);
    let mut plant = match Plant::new(&cfg, h.finish()) {
        Ok(p) => p,
        // An axis too stiff to discretise is refused here (it needs the sub-step length).
        Err(ConfigError::Invalid { reason, .. }) if reason.contains("too stiff") => return,
        Err(e) => panic!("accepted by the loader, refused by Plant::new: {e}"),
    };
    for n in 0..TICKS {
        let u = if n % 8 < 4 { 10.0 } else { -10.0 };
        let cmd = PhaseRefs {
            i_r_ref_volts: u,
            i_s_ref_volts: -u,
            enable: true,
        };
        let samples = plant.step(&[cmd, cmd]);
        for (axis, s) in Axis::ALL.into_iter().zip(samples) {
            assert!(
                s.gyro_fine_rad_s.abs() <= 0.66 && s.gyro_coarse_rad_s.abs() <= 2.61,
                "tick {n} {axis}: {s:?}"
            );
            assert!(
                (0.0..TAU).contains(&s.resolver_rad),
                "tick {n} {axis}: {s:?}"
            );
            let t = plant.truth(axis);
            for (name, v) in [
                ("omega_rad_s", t.omega_rad_s),
                ("motor_omega_rad_s", t.motor_omega_rad_s),
                ("gyro_rate_rad_s", t.gyro_rate_rad_s),
                ("phi_rad", t.phi_rad),
                ("ship_angle_rad", t.ship_angle_rad),
                ("current_a", t.current_a),
                ("u_eff_volts", t.u_eff_volts),
                ("friction_nm", t.friction_nm),
            ] {
                assert!(v.is_finite(), "tick {n} {axis}: {name} = {v}\n{again}");
            }
        }
    }
});
