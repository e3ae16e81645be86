//! A tiny exact discrete simulation of one gyro loop, `α/(s+β)·e^(−sL)`, for the unit and
//! integration tests of the identification algorithms (not the emulator: no electrics, no
//! commutation — just the model the tuner identifies, so tests can assert analytic numbers).
//!
//! Timing convention (docs/MODEL.md §3): the command `u(n)` computed from the sample of tick `n`
//! takes effect as a step at `n·Ts + D` and is held for one period, with `D = L − Ts/2`
//! (the zero-order hold contributes the remaining half period of the effective delay `L`).
//! `L = 3/512 s` thus reproduces the emulator's "2.5 samples + D/A hold".
//!
//! Options: input saturation `u_eff = clamp(u, ±us)` (the PWM saturation seen as a gain drop,
//! docs/MODEL.md §4), Coulomb friction expressed in volts of `u` (the model behind (4.30)/(4.32):
//! `dω/dt = −β·ω + α·(u − uf·sgn ω)` with sticking at ω = 0 while `|u| ≤ uf`), white
//! measurement noise (seeded) and a constant gyro offset. Integration is exact between
//! input changes and friction events (no step-size error).

use hal::TS_S;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Longest delay the plant's command ring supports, in samples.
const RING: usize = 64;

/// Parameters of the test plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestPlantConfig {
    /// Gain α, (rad/s²)/V.
    pub alpha: f64,
    /// Pole β, 1/s (≥ 0).
    pub beta: f64,
    /// Effective loop delay L, s (≥ Ts/2; D = L − Ts/2 is the step delay).
    pub delay_s: f64,
    /// Coulomb friction in volts of u (0: none).
    pub coulomb_volts: f64,
    /// Input saturation |u_eff| ≤ us, V (infinite: none).
    pub input_limit_volts: f64,
    /// Standard deviation of white gyro noise, rad/s.
    pub noise_std_rad_s: f64,
    /// Constant gyro offset added to the measurement, rad/s.
    pub rate_offset_rad_s: f64,
    pub seed: u64,
}

impl TestPlantConfig {
    /// The azimuth numbers of docs/MODEL.md §2 (full linear model) with L = 3/512 s, no friction,
    /// no saturation, no noise.
    pub fn azimuth() -> Self {
        TestPlantConfig {
            alpha: 1.36,
            beta: 0.043,
            delay_s: 3.0 / 512.0,
            coulomb_volts: 0.0,
            input_limit_volts: f64::INFINITY,
            noise_std_rad_s: 0.0,
            rate_offset_rad_s: 0.0,
            seed: 1,
        }
    }

    /// The elevation numbers of docs/MODEL.md §2 with L = 3/512 s.
    pub fn elevation() -> Self {
        TestPlantConfig {
            alpha: 3.75,
            beta: 0.20,
            ..Self::azimuth()
        }
    }
}

/// The simulated axis.
#[derive(Debug, Clone)]
pub struct TestPlant {
    cfg: TestPlantConfig,
    /// Whole samples of the step delay D.
    delay_whole: usize,
    /// Fractional part of D, in samples.
    delay_frac: f64,
    ring: [f64; RING],
    /// Index of the next command slot (command n is stored at n % RING).
    n: usize,
    rate_rad_s: f64,
    angle_rad: f64,
    rng: ChaCha8Rng,
}

impl TestPlant {
    /// A plant at rest. The delay is clamped to [Ts/2, (RING−2)·Ts].
    pub fn new(cfg: TestPlantConfig) -> Self {
        let d_samples = ((cfg.delay_s - TS_S / 2.0) / TS_S).clamp(0.0, (RING - 2) as f64);
        let delay_whole = d_samples.floor() as usize;
        TestPlant {
            cfg,
            delay_whole,
            delay_frac: d_samples - delay_whole as f64,
            ring: [0.0; RING],
            n: 0,
            rate_rad_s: 0.0,
            angle_rad: 0.0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        }
    }

    /// The measured rate of the current tick (true rate + offset + white noise), rad/s.
    pub fn measure_rad_s(&mut self) -> f64 {
        let w: f64 = StandardNormal.sample(&mut self.rng);
        self.rate_rad_s + self.cfg.rate_offset_rad_s + self.cfg.noise_std_rad_s * w
    }

    /// The true (noise-free) rate, rad/s.
    pub fn rate_rad_s(&self) -> f64 {
        self.rate_rad_s
    }

    /// The true angle since start, rad (not wrapped).
    pub fn angle_rad(&self) -> f64 {
        self.angle_rad
    }

    /// Apply the command computed for the current tick and advance one period.
    pub fn step(&mut self, u_volts: f64) {
        let n = self.n;
        self.ring[n % RING] = u_volts;
        // Interval [n·Ts, (n+1)·Ts): command n−m−1 for the first f·Ts, then command n−m.
        let m = self.delay_whole;
        let first = if n > m {
            self.ring[(n - m - 1) % RING]
        } else {
            0.0
        };
        let second = if n >= m {
            self.ring[(n - m) % RING]
        } else {
            0.0
        };
        self.advance(first, self.delay_frac * TS_S);
        self.advance(second, (1.0 - self.delay_frac) * TS_S);
        self.n += 1;
    }

    /// Exact solution of `dω/dt = −βω + α(u − uf·sgn ω)` over `tau` with constant `u`.
    fn advance(&mut self, u_volts: f64, mut tau: f64) {
        let u = u_volts.clamp(-self.cfg.input_limit_volts, self.cfg.input_limit_volts);
        let (alpha, beta, uf) = (self.cfg.alpha, self.cfg.beta, self.cfg.coulomb_volts);
        // At most: move to zero, then continue in the direction of u (no further event).
        for _ in 0..3 {
            if tau <= 0.0 {
                return;
            }
            let w0 = self.rate_rad_s;
            let dir = if w0 != 0.0 {
                w0.signum()
            } else if u.abs() > uf {
                u.signum()
            } else {
                return; // stuck: static friction holds the axis
            };
            let ue = u - uf * dir;
            // Time to reach ω = 0, if the motion decelerates through zero within tau.
            let t_zero = if w0 == 0.0 {
                f64::INFINITY
            } else if beta > 0.0 {
                let w_inf = alpha * ue / beta;
                let ratio = -w_inf / (w0 - w_inf);
                if ratio > 0.0 && ratio < 1.0 {
                    -ratio.ln() / beta
                } else {
                    f64::INFINITY
                }
            } else if ue * w0 < 0.0 {
                -w0 / (alpha * ue)
            } else {
                f64::INFINITY
            };
            let t = t_zero.min(tau);
            let (w1, dphi) = if beta > 0.0 {
                let w_inf = alpha * ue / beta;
                let e = (-beta * t).exp();
                (
                    w_inf + (w0 - w_inf) * e,
                    w_inf * t + (w0 - w_inf) * (1.0 - e) / beta,
                )
            } else {
                (w0 + alpha * ue * t, w0 * t + 0.5 * alpha * ue * t * t)
            };
            self.angle_rad += dphi;
            self.rate_rad_s = if t_zero <= tau { 0.0 } else { w1 };
            tau -= t;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant input from rest: ω(t) = α·u/β·(1 − e^{−β(t − L)}) for t > D (analytic).
    #[test]
    fn step_response_matches_first_order_solution() {
        let cfg = TestPlantConfig::elevation();
        let mut p = TestPlant::new(cfg);
        for _ in 0..512 {
            p.step(1.0);
        }
        let d = cfg.delay_s - TS_S / 2.0;
        let t = 1.0 - d;
        let expect = cfg.alpha / cfg.beta * (1.0 - (-cfg.beta * t).exp());
        assert!((p.rate_rad_s() - expect).abs() < 1e-12 * expect.max(1.0));
    }

    /// Below the Coulomb level the axis does not move; above it the net drive is u − uf.
    #[test]
    fn coulomb_friction_sticks_and_slides() {
        let cfg = TestPlantConfig {
            coulomb_volts: 0.5,
            ..TestPlantConfig::azimuth()
        };
        let mut p = TestPlant::new(cfg);
        for _ in 0..100 {
            p.step(0.4);
        }
        assert_eq!(p.rate_rad_s(), 0.0);
        let mut p = TestPlant::new(TestPlantConfig { beta: 0.0, ..cfg });
        for _ in 0..512 {
            p.step(1.5);
        }
        let t = 1.0 - (cfg.delay_s - TS_S / 2.0);
        assert!((p.rate_rad_s() - cfg.alpha * 1.0 * t).abs() < 1e-9);
    }
}
