//! Gyro (two A/D channels) and resolver: noise (2.32), (2.39), (2.40), saturation and 16-bit
//! quantisation onto exactly the counts of the wire codec.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::NoiseAxisConfig;

/// LSB of the fine gyro channel (already ÷4), rad/s: 0.65/32768.
pub const GYRO_FINE_LSB_RAD_S: f64 = 0.65 / 32768.0;
/// LSB of the coarse gyro channel, rad/s: 2.6/32768.
pub const GYRO_COARSE_LSB_RAD_S: f64 = 2.6 / 32768.0;
/// LSB of the resolver, rad: 2π/65536.
pub const RESOLVER_LSB_RAD: f64 = std::f64::consts::TAU / 65536.0;

/// Quantise a signed reading to a 16-bit count (saturating at −32768…32767) and back.
/// The saturation of the channel is the end of the count range: fine = clamp(4·r, ±2.6)/4.
pub fn quantise_i16(value: f64, lsb: f64) -> f64 {
    (value / lsb).round().clamp(-32768.0, 32767.0) * lsb
}

/// Wrap an angle to [0, 2π) and quantise it to a 16-bit count per revolution.
pub fn quantise_angle(angle_rad: f64) -> f64 {
    let counts = (angle_rad / RESOLVER_LSB_RAD).round().rem_euclid(65536.0);
    counts * RESOLVER_LSB_RAD
}

/// A unit phasor advanced by a fixed angle per tick (no `sin()` per tick).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Phasor {
    pub(crate) c: f64,
    pub(crate) s: f64,
    rc: f64,
    rs: f64,
}

impl Phasor {
    pub(crate) fn new(step_rad: f64) -> Phasor {
        let (rs, rc) = step_rad.sin_cos();
        Phasor {
            c: 1.0,
            s: 0.0,
            rc,
            rs,
        }
    }

    pub(crate) fn advance(&mut self) {
        let c = self.c * self.rc - self.s * self.rs;
        let s = self.s * self.rc + self.c * self.rs;
        // First-order renormalisation keeps |phasor| = 1 to rounding over any run length.
        let g = 1.5 - 0.5 * (c * c + s * s);
        self.c = c * g;
        self.s = s * g;
    }
}

/// Noise generator of one axis.
#[derive(Debug, Clone)]
pub(crate) struct AxisNoise {
    p1: Phasor,
    p2: Phasor,
    /// fine = a·sin θ1 + b·sin θ2; coarse = Σ amp·sin(θ + ψ) = amp·(sin θ cos ψ + cos θ sin ψ).
    fine_amp: [f64; 2],
    coarse_sin: [f64; 2],
    coarse_cos: [f64; 2],
    fine_sd: f64,
    coarse_sd: f64,
    resolver_sd: f64,
    enabled: bool,
}

impl AxisNoise {
    pub(crate) fn new(n: &NoiseAxisConfig, scale: f64) -> AxisNoise {
        let tau_ts = std::f64::consts::TAU * hal::TS_S;
        let (s1, c1) = n.coarse_sine1_phase_rad.sin_cos();
        let (s2, c2) = n.coarse_sine2_phase_rad.sin_cos();
        AxisNoise {
            p1: Phasor::new(tau_ts * n.sine1_freq_hz),
            p2: Phasor::new(tau_ts * n.sine2_freq_hz),
            fine_amp: [
                scale * n.fine_sine1_amp_rad_s,
                scale * n.fine_sine2_amp_rad_s,
            ],
            coarse_sin: [
                scale * n.coarse_sine1_amp_rad_s * c1,
                scale * n.coarse_sine2_amp_rad_s * c2,
            ],
            coarse_cos: [
                scale * n.coarse_sine1_amp_rad_s * s1,
                scale * n.coarse_sine2_amp_rad_s * s2,
            ],
            fine_sd: scale * n.fine_white_var_rad2_s2.sqrt(),
            coarse_sd: scale * n.coarse_white_var_rad2_s2.sqrt(),
            resolver_sd: scale * n.resolver_white_var_rad2.sqrt(),
            enabled: scale > 0.0,
        }
    }

    /// `[fine, coarse, resolver]` noise for the current tick; advances the oscillators.
    pub(crate) fn draw(&mut self, rng: &mut ChaCha8Rng) -> [f64; 3] {
        if !self.enabled {
            return [0.0; 3];
        }
        let (p1, p2) = (self.p1, self.p2);
        let w: [f64; 3] = [
            rng.sample(StandardNormal),
            rng.sample(StandardNormal),
            rng.sample(StandardNormal),
        ];
        let fine = self.fine_amp[0] * p1.s + self.fine_amp[1] * p2.s + self.fine_sd * w[0];
        let coarse = self.coarse_sin[0] * p1.s
            + self.coarse_cos[0] * p1.c
            + self.coarse_sin[1] * p2.s
            + self.coarse_cos[1] * p2.c
            + self.coarse_sd * w[1];
        self.p1.advance();
        self.p2.advance();
        [fine, coarse, self.resolver_sd * w[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fine_channel_saturates_at_0_65() {
        // docs/MODEL.md §5: fine = clamp(4·r, ±2.6)/4 → ±0.65 rad/s, top count 32767.
        assert_eq!(
            quantise_i16(1.0, GYRO_FINE_LSB_RAD_S),
            32767.0 * GYRO_FINE_LSB_RAD_S
        );
        assert_eq!(quantise_i16(-1.0, GYRO_FINE_LSB_RAD_S), -0.65);
        assert_eq!(quantise_i16(-3.0, GYRO_COARSE_LSB_RAD_S), -2.6);
    }

    #[test]
    fn resolver_wraps_into_one_revolution() {
        let a = quantise_angle(-0.001);
        assert!((0.0..std::f64::consts::TAU).contains(&a));
        assert!((a - (std::f64::consts::TAU - 0.001)).abs() <= RESOLVER_LSB_RAD);
        assert_eq!(quantise_angle(std::f64::consts::TAU - 1e-9), 0.0);
    }

    #[test]
    fn phasor_tracks_sine() {
        let mut p = Phasor::new(0.01);
        for _ in 0..100_000 {
            p.advance();
        }
        let exact = (0.01_f64 * 100_000.0).sin();
        assert!((p.s - exact).abs() < 1e-9, "{} vs {exact}", p.s);
    }
}
