//! Band-pass filtered white noise, the reference of the closed-loop RLS experiment (4.34).
//!
//! `G(s) = Kt·s/(s + 2π)³` filters seeded Gaussian white noise (held over each sample),
//! discretised exactly for a zero-order-hold input at 512 Hz. The zero at s = 0 survives the
//! ZOH discretisation exactly (G(z) = (1 − z⁻¹)·Z{Kt/(s+2π)³}), so the integral of the
//! reference — the angle the axis is asked to travel — is a stationary, bounded signal with
//! RMS `√3/(2π)·rms_rad_s` (keeps elevation away from its end stops). `Kt` is chosen so the
//! stationary reference RMS equals the configured value.

use hal::TS_S;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Pole of (4.34), rad/s.
pub const POLE_RAD_S: f64 = 2.0 * std::f64::consts::PI;

/// Angle RMS per reference RMS of (4.34) with the triple pole at `pole_rad_s`: √3/pole, s
/// (0.2757 s for the thesis' 2π; from ∫ω²/(ω²+a²)³ vs ∫ω⁴/(ω²+a²)³).
pub fn angle_rms_per_rate_rms_s(pole_rad_s: f64) -> f64 {
    3f64.sqrt() / pole_rad_s
}

/// Errors of the excitation generator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExcitationError {
    #[error(
        "reference RMS must be finite, > 0 and at most {RMS_MAX_RAD_S} rad/s (the coarse gyro's range), got {0} rad/s"
    )]
    BadRms(f64),
    #[error("excitation pole must be finite, > 0 and well below fs, got {0} rad/s")]
    BadPole(f64),
}

/// The largest reference RMS accepted: the coarse gyro channel's full scale (docs/MODEL.md §5).
/// A reference the gyro cannot measure identifies nothing, and a larger one would overflow the
/// filter's arithmetic (a 1e306 rad/s RMS gave NaN samples).
pub const RMS_MAX_RAD_S: f64 = 32768.0 * hal::protocol::GYRO_COARSE_RAD_S_PER_COUNT;

/// Configuration of the reference signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationConfig {
    /// Stationary RMS of the reference rate, rad/s.
    pub rms_rad_s: f64,
    pub seed: u64,
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        ExcitationConfig {
            rms_rad_s: 0.1,
            seed: 0x5EED,
        }
    }
}

/// The seeded reference generator: one sample per tick, no allocation.
#[derive(Debug, Clone)]
pub struct Excitation {
    /// Transition matrix of the Jordan chain x1 → x2 → x3 (each 1/(s+a)), row-major.
    phi: [[f64; 3]; 3],
    gamma: [f64; 3],
    /// Output row: r = Kt·(x2 − a·x3) = Kt·d(x3)/dt.
    c: [f64; 3],
    x: [f64; 3],
    kt: f64,
    rng: ChaCha8Rng,
}

impl Excitation {
    /// The generator at rest (state zero), scaled for the configured stationary RMS.
    pub fn new(cfg: ExcitationConfig) -> Result<Self, ExcitationError> {
        Self::with_pole(cfg, POLE_RAD_S)
    }

    /// (4.34) with the triple pole at `pole_rad_s` instead of 2π: the same shape, time
    /// scaled. The angle RMS is `√3/pole·rms` and the acceleration RMS grows with the pole,
    /// so a faster pole buys excitation (input power) for a given angle budget.
    pub fn with_pole(cfg: ExcitationConfig, pole_rad_s: f64) -> Result<Self, ExcitationError> {
        // (4.34): G(s) = Kt·s/(s+a)³; ZOH-exact: Φ = e^{AT}, Γ = ∫₀ᵀ e^{Aτ}dτ·e1
        if !(cfg.rms_rad_s.is_finite() && cfg.rms_rad_s > 0.0 && cfg.rms_rad_s <= RMS_MAX_RAD_S) {
            return Err(ExcitationError::BadRms(cfg.rms_rad_s));
        }
        if !(pole_rad_s.is_finite() && pole_rad_s > 0.0 && pole_rad_s * TS_S < 1.0) {
            return Err(ExcitationError::BadPole(pole_rad_s));
        }
        let (a, t) = (pole_rad_s, TS_S);
        let e = (-a * t).exp();
        let phi = [[e, 0.0, 0.0], [t * e, e, 0.0], [0.5 * t * t * e, t * e, e]];
        let at = a * t;
        let gamma = [
            (1.0 - e) / a,
            (1.0 - e * (1.0 + at)) / (a * a),
            (1.0 - e * (1.0 + at + 0.5 * at * at)) / (a * a * a),
        ];
        let c1 = [0.0, 1.0, -a];
        // Stationary state covariance of x(n+1) = Φx + Γw, w ~ N(0,1), by doubling:
        // P = Σ Φᵏ ΓΓᵀ Φᵏᵀ.
        let mut p = [[0.0; 3]; 3];
        for (i, row) in p.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = gamma[i] * gamma[j];
            }
        }
        let mut ak = phi;
        for _ in 0..40 {
            let apa = mat_mul(&mat_mul(&ak, &p), &transpose(&ak));
            for i in 0..3 {
                for j in 0..3 {
                    p[i][j] += apa[i][j];
                }
            }
            ak = mat_mul(&ak, &ak);
        }
        let mut var1 = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                var1 += c1[i] * p[i][j] * c1[j];
            }
        }
        let kt = cfg.rms_rad_s / var1.sqrt();
        Ok(Excitation {
            phi,
            gamma,
            c: [0.0, kt, -a * kt],
            x: [0.0; 3],
            kt,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        })
    }

    /// The filter gain Kt of (4.34) that gives the configured RMS.
    pub fn gain_kt(&self) -> f64 {
        self.kt
    }

    /// The reference of the current tick, rad/s; then advance one period.
    pub fn next_rad_s(&mut self) -> f64 {
        let x = self.x;
        let r = self.c[1] * x[1] + self.c[2] * x[2];
        let w: f64 = StandardNormal.sample(&mut self.rng);
        let p = &self.phi;
        self.x = [
            p[0][0] * x[0] + self.gamma[0] * w,
            p[1][0] * x[0] + p[1][1] * x[1] + self.gamma[1] * w,
            p[2][0] * x[0] + p[2][1] * x[1] + p[2][2] * x[2] + self.gamma[2] * w,
        ];
        r
    }
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn transpose(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut t = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            t[i][j] = a[j][i];
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_rms() {
        assert!(
            Excitation::new(ExcitationConfig {
                rms_rad_s: 0.0,
                seed: 1
            })
            .is_err()
        );
        assert!(
            Excitation::new(ExcitationConfig {
                rms_rad_s: f64::NAN,
                seed: 1
            })
            .is_err()
        );
        // Beyond the coarse gyro's ±2.6 rad/s; 5.1e306 (found by the fuzzer) gave NaN samples.
        for rms_rad_s in [RMS_MAX_RAD_S * 1.001, 5.1e306, f64::INFINITY] {
            assert!(Excitation::new(ExcitationConfig { rms_rad_s, seed: 1 }).is_err());
        }
        let mut e = Excitation::new(ExcitationConfig {
            rms_rad_s: RMS_MAX_RAD_S,
            seed: 24301,
        })
        .expect("the full scale is accepted");
        for _ in 0..10_000 {
            assert!(e.next_rad_s().is_finite());
        }
    }

    /// Same seed, same sequence (the experiments must be reproducible).
    #[test]
    fn seeded_and_deterministic() {
        let cfg = ExcitationConfig {
            rms_rad_s: 0.2,
            seed: 7,
        };
        let (mut a, mut b) = (Excitation::new(cfg).unwrap(), Excitation::new(cfg).unwrap());
        for _ in 0..1000 {
            assert_eq!(a.next_rad_s().to_bits(), b.next_rad_s().to_bits());
        }
    }
}
