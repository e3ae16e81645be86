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

use crate::model::{DiscreteFotd, FirstOrderDelay, Friction};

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

/// The simulated axis: the model's one simulator ([`DiscreteFotd`]) with the friction and
/// the input limit of the configuration, and the gyro's noise and offset on its rate.
#[derive(Debug, Clone)]
pub struct TestPlant {
    cfg: TestPlantConfig,
    sim: DiscreteFotd,
    rng: ChaCha8Rng,
}

impl TestPlant {
    /// A plant at rest. The delay is clamped to [Ts/2, (MAX_DELAY_SAMPLES + 0.5)·Ts]; a
    /// non-physical α or β (≤ 0, < 0, not finite) gives a plant that never moves.
    pub fn new(cfg: TestPlantConfig) -> Self {
        let model = FirstOrderDelay {
            alpha: cfg.alpha,
            beta: cfg.beta,
            delay_s: cfg.delay_s,
        };
        let friction = if cfg.coulomb_volts > 0.0 {
            Friction::Coulomb {
                uf_volts: cfg.coulomb_volts,
            }
        } else {
            Friction::None
        };
        let sim = DiscreteFotd::new_clamped(&model, TS_S)
            .unwrap_or_else(|| DiscreteFotd::still(TS_S))
            .with_input_limit(cfg.input_limit_volts)
            .with_friction(friction);
        TestPlant {
            cfg,
            sim,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        }
    }

    /// The measured rate of the current tick (true rate + offset + white noise), rad/s.
    pub fn measure_rad_s(&mut self) -> f64 {
        let w: f64 = StandardNormal.sample(&mut self.rng);
        self.sim.output() + self.cfg.rate_offset_rad_s + self.cfg.noise_std_rad_s * w
    }

    /// The true (noise-free) rate, rad/s.
    pub fn rate_rad_s(&self) -> f64 {
        self.sim.output()
    }

    /// The true angle since start, rad (not wrapped).
    pub fn angle_rad(&self) -> f64 {
        self.sim.angle_rad()
    }

    /// Apply the command computed for the current tick and advance one period.
    pub fn step(&mut self, u_volts: f64) {
        self.sim.advance(u_volts);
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
