//! Commutation (thesis (2.10), docs/MODEL.md §2.1): the controller turns its one control signal u
//! into the two phase current references TR-Driv expects, from the rotor's electrical angle.

use hal::PhaseRefs;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Electrical angle θe = p·φ + θ0 from the resolver angle φ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Commutation {
    pub pole_pairs: u32,
    pub offset_rad: f64,
}

impl Default for Commutation {
    /// p = 8, θ0 = 0 (docs/MODEL.md §2.1 **Assume**).
    fn default() -> Self {
        Commutation {
            pole_pairs: 8,
            offset_rad: 0.0,
        }
    }
}

impl Commutation {
    /// θe in [0, 2π).
    pub fn electrical_angle_rad(&self, resolver_rad: f64) -> f64 {
        (self.pole_pairs as f64 * resolver_rad + self.offset_rad).rem_euclid(2.0 * PI)
    }

    /// (2.10): iR = u·sin(−θe), iS = u·sin(2π/3 − θe), drive enabled (TR-Driv makes
    /// iT = −iR − iS). A non-finite `u_volts` or angle gives zero references with the drive
    /// disabled.
    pub fn phase_refs(&self, u_volts: f64, resolver_rad: f64) -> PhaseRefs {
        let th = self.electrical_angle_rad(resolver_rad);
        if !(u_volts.is_finite() && th.is_finite()) {
            return PhaseRefs::ZERO;
        }
        PhaseRefs {
            i_r_ref_volts: u_volts * (-th).sin(),
            i_s_ref_volts: u_volts * (2.0 * PI / 3.0 - th).sin(),
            enable: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TR-Driv's single-phase equivalent (2/3)·Σ i_k·sin(a_k − θe), a = 0, 2π/3, 4π/3 with
    /// iT = −iR − iS, recovers u for any angle (Σ sin² over three phases = 3/2).
    #[test]
    fn single_phase_equivalent_recovers_u() {
        let c = Commutation {
            pole_pairs: 8,
            offset_rad: 0.3,
        };
        for i in 0..200 {
            let phi = i as f64 * 0.0317;
            for u in [-10.0, -2.5, 0.0, 1.0, 7.3] {
                let r = c.phase_refs(u, phi);
                let th = c.electrical_angle_rad(phi);
                let it = -r.i_r_ref_volts - r.i_s_ref_volts;
                let eq = 2.0 / 3.0
                    * (r.i_r_ref_volts * (-th).sin()
                        + r.i_s_ref_volts * (2.0 * PI / 3.0 - th).sin()
                        + it * (4.0 * PI / 3.0 - th).sin());
                assert!((eq - u).abs() < 1e-12, "u {u} phi {phi} eq {eq}");
                assert!(r.enable);
                assert!(r.i_r_ref_volts.abs() <= u.abs() + 1e-12);
            }
        }
        assert_eq!(c.phase_refs(f64::NAN, 0.0), PhaseRefs::ZERO);
        assert_eq!(c.phase_refs(1.0, f64::INFINITY), PhaseRefs::ZERO);
    }

    /// θe = p·φ + θ0: a quarter electrical turn at φ = π/(2p).
    #[test]
    fn electrical_angle() {
        let c = Commutation::default();
        assert!((c.electrical_angle_rad(PI / 16.0) - PI / 2.0).abs() < 1e-12);
        let r = c.phase_refs(2.0, PI / 16.0);
        assert!((r.i_r_ref_volts + 2.0).abs() < 1e-12);
    }
}
